"""Run a sweep: skip what the table has, fly the rest on local cores or on Dask.

Three executors, one contract: each takes chunks of :class:`RunTask` and
yields, as chunks finish, the rows :func:`missions.sweep.worker.run_chunk`
returns.  The rows depend only on the tasks, so every executor gives the same
rows; once a sweep is complete the table is rewritten in run order, so the
file itself is the same whichever executor (or mix of executors, across
resumes) produced it.

With the batch engine (the default) a chunk is a batch: its runs fly together
in one worker, as numpy arrays (missions.sweep.batch); chunks are then as large
as :data:`missions.sweep.batch.MAX_BATCH` allows, and a multiple of the worker
count, so that each core flies one big batch at a time.

* ``serial``: this process (``workers = 1``);
* ``local``: a :class:`concurrent.futures.ProcessPoolExecutor` (default, all cores);
* ``dask``: a ``distributed`` client, to ``tcp://HOST:PORT`` or a LocalCluster
  on 127.0.0.1 (``dask = "local"``).  Needs the ``cluster`` extra.
"""

from __future__ import annotations

import json
import logging
import math
import multiprocessing
import os
import signal
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from dscquad.types import RunOutcome
from missions.sweep.batch import MAX_BATCH
from missions.sweep.rows import EncodedResult, columns
from missions.sweep.spec import Engine, RunTask, SweepSpec
from missions.sweep.store import ResultsError, ResultsTable
from missions.sweep.worker import code_fingerprint, run_chunk

ChunkResult = list[EncodedResult]

#: Rough cost of one 2 ms step of the in-process runner on this machine (seconds).
STEP_COST_S = 2.5e-5
#: Rough cost of one vehicle-step of the batch engine on this machine (seconds; benchmarks/sweep.py).
BATCH_STEP_COST_S = 1.5e-6
#: Aim for chunks of about this much work: long enough that the per-task overhead
#: (pickling, scheduling: ~1 ms locally, a few ms on Dask) is under 1 %, short
#: enough that a kill loses little and the progress bar moves.
TARGET_CHUNK_S = 1.0
#: A batch of this many vehicles at least, however long the flights (below it numpy's per-call cost dominates) ...
MIN_BATCH = 256
#: ... and otherwise about this much work per batch, so that a kill loses little.
TARGET_BATCH_S = 120.0
#: At least this many chunks per worker, so that the last chunks do not leave cores idle.
CHUNKS_PER_WORKER = 4
#: Chunks in flight per worker: the next is queued while one runs.
WINDOW_PER_WORKER = 2


class SweepError(RuntimeError):
    """The sweep cannot run as asked (e.g. --dask without the extra, or a mismatched cluster)."""


class SweepInterrupted(RuntimeError):
    """Stopped by Ctrl-C; the finished runs are in the table and a rerun resumes."""

    def __init__(self, done: int, total: int, out_dir: Path) -> None:
        super().__init__(f"interrupted: {done} of {total} runs are in {out_dir / 'results.csv'}; run again to resume")
        self.done, self.total, self.out_dir = done, total, out_dir


@dataclass(frozen=True)
class SweepResult:
    out_dir: Path
    total: int
    skipped: int
    """Runs already in the table when the sweep started (not recomputed)."""
    computed: int
    diverged: int
    """Of the computed runs."""
    failed: int
    wall_s: float
    executor: str
    workers: int
    chunk_size: int
    engine: Engine = Engine.BATCH


def auto_chunk_size(n_runs: int, workers: int, steps: int, engine: Engine = Engine.BATCH) -> int:
    """Runs per task.

    Scalar engine: about TARGET_CHUNK_S of work, but at least CHUNKS_PER_WORKER tasks per worker.
    Batch engine: batches as large as MAX_BATCH (and TARGET_BATCH_S of work, but at least MIN_BATCH) allow,
    as many of them as a multiple of the workers, of equal size, so that no core idles at the end.
    """
    w = max(workers, 1)
    if engine is Engine.SCALAR:
        by_time = max(1, round(TARGET_CHUNK_S / max(steps * STEP_COST_S, 1e-9)))
        by_balance = max(1, n_runs // (w * CHUNKS_PER_WORKER))
        return max(1, min(by_time, by_balance))
    by_time = round(TARGET_BATCH_S / max(steps * BATCH_STEP_COST_S, 1e-12))
    largest = min(MAX_BATCH, max(MIN_BATCH, by_time))
    n_chunks = math.ceil(max(n_runs, 1) / largest)
    n_chunks = math.ceil(n_chunks / w) * w
    return max(1, math.ceil(n_runs / n_chunks))


def chunked(tasks: Sequence[RunTask], size: int) -> list[list[RunTask]]:
    return [list(tasks[i : i + size]) for i in range(0, len(tasks), size)]


# -- executors ------------------------------------------------------------------------------------------------------


class Executor:
    name = "executor"
    workers = 1

    def map_chunks(self, chunks: Sequence[list[RunTask]], engine: Engine = Engine.BATCH) -> Iterator[ChunkResult]:
        raise NotImplementedError

    def close(self) -> None:
        """Release the executor's resources."""

    def abort(self) -> None:
        """Release the resources without waiting for work in flight (after Ctrl-C)."""
        self.close()


class SerialExecutor(Executor):
    name = "serial"

    def map_chunks(self, chunks: Sequence[list[RunTask]], engine: Engine = Engine.BATCH) -> Iterator[ChunkResult]:
        for chunk in chunks:
            yield run_chunk(chunk, engine)


def _ignore_sigint() -> None:
    # Ctrl-C reaches the whole process group: let the parent alone decide to stop.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class LocalExecutor(Executor):
    """A process pool on this machine (spawned workers: no state inherited from the parent)."""

    name = "local"

    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers or os.cpu_count() or 1
        ctx = multiprocessing.get_context("spawn")
        self._pool = ProcessPoolExecutor(self.workers, mp_context=ctx, initializer=_ignore_sigint)

    def map_chunks(self, chunks: Sequence[list[RunTask]], engine: Engine = Engine.BATCH) -> Iterator[ChunkResult]:
        pending: set[Future[ChunkResult]] = set()
        todo = iter(chunks)
        window = self.workers * WINDOW_PER_WORKER

        def fill() -> None:
            while len(pending) < window:
                chunk = next(todo, None)
                if chunk is None:
                    return
                pending.add(self._pool.submit(run_chunk, chunk, engine))

        fill()
        try:
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    pending.discard(fut)
                    yield fut.result()
                fill()
        except BrokenProcessPool as exc:
            raise SweepError(
                f"a worker process died ({exc}); the finished runs are in the table: run again to resume"
            ) from None
        finally:
            for fut in pending:
                fut.cancel()

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)

    def abort(self) -> None:
        """Stop now (Ctrl-C): the chunks in flight would be thrown away anyway, so do not wait for them."""
        workers = list(getattr(self._pool, "_processes", {}).values())  # our own spawned workers
        self._pool.shutdown(wait=False, cancel_futures=True)
        for proc in workers:
            proc.terminate()
        for proc in workers:
            proc.join(timeout=5.0)


class DaskExecutor(Executor):
    """A Dask distributed cluster: ``tcp://HOST:PORT``, or ``local`` for a LocalCluster on 127.0.0.1."""

    name = "dask"

    def __init__(self, address: str, workers: int | None = None) -> None:
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise SweepError(
                "--dask needs Dask distributed, the optional extra: pip install 'dscquad[cluster]'"
            ) from None
        self._cluster: Any = None
        if address == "local":
            self._cluster = LocalCluster(
                n_workers=workers or os.cpu_count() or 1,
                threads_per_worker=1,  # the runs are pure Python: threads would share one GIL
                processes=True,
                host="127.0.0.1",
                dashboard_address="127.0.0.1:0",  # its HTTP endpoint on loopback, any free port
                silence_logs=logging.ERROR,
            )
            target: Any = self._cluster
        elif "://" in address:
            target = address
        else:
            raise SweepError(f"--dask {address!r}: expected 'local' or an address such as tcp://HOST:8786")
        try:
            self._client: Any = Client(target, timeout="20s")
        except (OSError, TimeoutError) as exc:
            self._close_cluster()
            raise SweepError(f"--dask {address}: cannot connect: {exc}") from None
        self.address = address
        nthreads = self._client.nthreads()
        self.workers = sum(nthreads.values()) or 1
        self._check_workers()

    def _check_workers(self) -> None:
        mine = code_fingerprint()
        theirs = self._client.run(code_fingerprint)
        bad = {w: fp for w, fp in theirs.items() if fp["code"] != mine["code"]}
        if bad:
            worker, fp = next(iter(bad.items()))
            self.close()
            raise SweepError(
                f"Dask worker {worker} runs other simulation code (fingerprint {fp['code']}, here {mine['code']}); "
                "install the same dscquad on the workers so that the results match a local run"
            )
        numpy_bad = {w: fp["numpy"] for w, fp in theirs.items() if fp["numpy"] != mine["numpy"]}
        if numpy_bad:
            logging.getLogger(__name__).warning(
                "Dask workers have numpy %s (here %s): noise draws may differ", numpy_bad, mine["numpy"]
            )

    def map_chunks(self, chunks: Sequence[list[RunTask]], engine: Engine = Engine.BATCH) -> Iterator[ChunkResult]:
        from distributed import as_completed

        todo = iter(chunks)
        window = self.workers * WINDOW_PER_WORKER
        ac = as_completed()
        pending: set[Any] = set()

        def submit() -> bool:
            chunk = next(todo, None)
            if chunk is None:
                return False
            fut = self._client.submit(run_chunk, chunk, engine, pure=False)
            pending.add(fut)
            ac.add(fut)
            return True

        for _ in range(window):
            if not submit():
                break
        try:
            for fut in ac:
                result: ChunkResult = fut.result()
                pending.discard(fut)
                fut.release()
                yield result
                submit()
        finally:
            if pending:
                self._client.cancel(list(pending))

    def _close_cluster(self) -> None:
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    def close(self) -> None:
        client = getattr(self, "_client", None)
        if client is not None:
            client.close()
            self._client = None
        self._close_cluster()


def make_executor(workers: int | None = None, dask: str | None = None) -> Executor:
    if workers is not None and workers < 1:
        raise SweepError(f"--workers {workers}: expected at least 1")
    if dask is not None:
        return DaskExecutor(dask, workers)
    n = workers or os.cpu_count() or 1
    return SerialExecutor() if n == 1 else LocalExecutor(n)


# -- the sweep ------------------------------------------------------------------------------------------------------


def _write_manifest(spec: SweepSpec, out_dir: Path, executor: Executor, engine: Engine) -> None:
    spec_copy = out_dir / "spec.toml"
    if spec.text and not spec_copy.exists():
        spec_copy.write_text(spec.text, encoding="utf-8")
    manifest = {
        "name": spec.name,
        "source": spec.source,
        "runs": len(spec.runs),
        "params": list(spec.params),
        "code": code_fingerprint(),
        "engine": engine.value,
        "last_executor": executor.name,
        "last_workers": executor.workers,
    }
    tmp = out_dir / ".sweep.json.tmp"
    try:
        tmp.write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")
        os.replace(tmp, out_dir / "sweep.json")
    except BaseException:
        tmp.unlink(missing_ok=True)  # a full disk leaves no .sweep.json.tmp behind
        raise


def _check_code(out_dir: Path, engine: Engine) -> None:
    manifest = out_dir / "sweep.json"
    if not manifest.is_file():
        return
    try:
        doc = json.loads(manifest.read_text(encoding="utf-8"))
        theirs, their_engine = doc.get("code", {}).get("code"), doc.get("engine")
    except (OSError, ValueError, AttributeError):
        return
    mine = code_fingerprint()["code"]
    if theirs and theirs != mine:
        raise ResultsError(
            f"{out_dir / 'results.csv'}: its rows were computed by other simulation code (fingerprint {theirs}, "
            f"now {mine}); expected the same code to resume. Use another --out, delete the table to recompute, "
            "or pass --allow-code-change to keep the old rows"
        )
    if their_engine and their_engine != engine.value:
        # The engines agree to 1e-9, not to the last bit of every sum: one table, one engine.
        raise ResultsError(
            f"{out_dir / 'results.csv'}: its rows were computed by the {their_engine} engine, now {engine.value}; "
            f"expected the same engine to resume (--engine {their_engine}). Use another --out, or pass "
            "--allow-code-change to keep the old rows"
        )


def run_sweep(
    spec: SweepSpec,
    out_dir: str | Path,
    *,
    workers: int | None = None,
    dask: str | None = None,
    chunk_size: int | None = None,
    progress: bool = True,
    executor: Executor | None = None,
    on_chunk: Callable[[int], None] | None = None,
    allow_code_change: bool = False,
    engine: Engine | None = None,
) -> SweepResult:
    """Run every run of ``spec`` that ``DIR/results.csv`` does not have yet.

    ``engine`` (default: the spec's, batch unless it says otherwise) flies the runs.

    A table made by other simulation code (see :func:`code_fingerprint`) is refused
    unless ``allow_code_change``: its rows would silently mix two versions.
    ``executor`` overrides ``workers``/``dask`` (and is then not closed here).
    ``on_chunk(n_done)`` is called after each finished chunk (tests use it).
    Raises :class:`SweepInterrupted` on Ctrl-C, after closing the executor.
    """
    out = Path(out_dir)
    t0 = time.perf_counter()
    eng = engine if engine is not None else spec.engine
    table = _open_table(spec, out, eng, allow_code_change)
    todo = [t for t in spec.runs if t.run_id not in table.done]
    skipped = len(spec.runs) - len(todo)
    own = executor is None
    ex = executor
    counts = _Counts()
    interrupted = False
    bar = None
    size = 0
    try:
        if todo and ex is None:
            ex = make_executor(workers, dask)
        used = ex if ex is not None else SerialExecutor()
        _write_manifest(spec, out, used, eng)
        size = chunk_size or auto_chunk_size(len(todo), used.workers, spec.base.steps, eng)
        bar = tqdm(
            total=len(spec.runs),
            initial=skipped,
            unit="run",
            desc=spec.name,
            disable=not progress,
            dynamic_ncols=True,
            smoothing=0.05,
        )
        if todo:
            for result in used.map_chunks(chunked(todo, size), eng):
                counts.add(table, result, bar)
                if on_chunk is not None:
                    on_chunk(counts.computed)
        if len(table.done & {t.run_id for t in spec.runs}) == len(spec.runs):
            table.sort()
    except KeyboardInterrupt:
        interrupted = True
        raise SweepInterrupted(skipped + counts.computed, len(spec.runs), out) from None
    finally:
        if bar is not None:
            bar.close()
        table.close()
        if own and ex is not None:
            if interrupted:
                ex.abort()
            else:
                ex.close()
    return SweepResult(
        out,
        len(spec.runs),
        skipped,
        counts.computed,
        counts.diverged,
        counts.failed,
        time.perf_counter() - t0,
        ex.name if ex is not None else "none",
        ex.workers if ex is not None else 0,
        size,
        eng,
    )


def _open_table(spec: SweepSpec, out: Path, engine: Engine, allow_code_change: bool) -> ResultsTable:
    """The sweep's results table, refused (and closed) if its rows came from other code or another engine."""
    table = ResultsTable(out, columns(spec.params))
    if table.done and not allow_code_change:
        try:
            _check_code(out, engine)
        except ResultsError:
            table.close()
            raise
    return table


@dataclass
class _Counts:
    """The runs a sweep computed, and how many of them diverged or failed."""

    computed: int = 0
    diverged: int = 0
    failed: int = 0

    def add(self, table: ResultsTable, result: ChunkResult, bar: tqdm[object]) -> None:
        """A finished chunk into the table (the runs it does not hold yet), the counts and the progress bar."""
        new = [(row, trace) for row, trace in result if row.run_id not in table.done]
        table.append_many(new)
        for row, _ in new:
            self.computed += 1
            self.diverged += row.outcome is RunOutcome.DIVERGED
            self.failed += row.outcome is RunOutcome.FAILED
        bar.update(len(result))
        if self.diverged or self.failed:
            bar.set_postfix(diverged=self.diverged, failed=self.failed, refresh=False)


def runs_per_hour(result: SweepResult) -> float:
    return math.nan if result.wall_s <= 0 or not result.computed else result.computed / result.wall_s * 3600.0
