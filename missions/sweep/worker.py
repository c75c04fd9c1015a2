"""What a worker process (local or Dask) executes: chunks of runs, on the batch or the scalar engine.

The scalar engine is :func:`run_one`: :func:`missions.runner.run_in_process`
followed by :func:`missions.metrics.compute_metrics`, one run at a time.  The
batch engine (:mod:`missions.sweep.batch`, the default) flies the runs of a
chunk that can share a batch together, with the same numbers.  Either way a
row depends only on its task, never on the worker, the wall clock, the order of
execution or the other runs of the chunk: that is what makes local and Dask
results identical.

A run that diverges is a row with ``outcome = diverged``; so is a completed
run whose tracking error after 3 s exceeds ``[criteria] diverged_error_m``
(a vehicle that flew away without tripping the model's sanity bounds).  A run
that raises an arithmetic error is a row with ``outcome = failed``.  Any other
exception is a bug and propagates.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import importlib.util
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from dscquad.log_schema import COLUMNS
from missions.metrics import WINDOW_START_S, compute_metrics
from missions.runner import RunRecord, run_in_process
from missions.sweep import batch
from missions.sweep.rows import (
    HEAD_COLUMNS,
    METRIC_COLUMNS,
    TRACE_SERIES,
    EncodedResult,
    Row,
    RunResult,
    Trace,
    columns,
    encode,
    failed_row,
    make_row,
    make_trace,
)
from missions.sweep.spec import Engine, RunTask


def _runaway(record: RunRecord, bound: float) -> tuple[float, float] | None:
    """(time, |error|) of the first sample after 3 s with a tracking error beyond ``bound``."""
    tab = record.table
    if tab.shape[0] == 0:
        return None
    c = COLUMNS.index
    t = tab[:, c("t")]
    err = np.abs(tab[:, [c("x"), c("y"), c("z")]] - tab[:, [c("x_d"), c("y_d"), c("z_d")]]).max(axis=1)
    bad = np.flatnonzero((t >= WINDOW_START_S - 1e-9) & ~(err <= bound))
    if bad.size == 0:
        return None
    i = int(bad[0])
    return float(t[i]), float(err[i])


def _trace(task: RunTask, record: RunRecord) -> Trace | None:
    if task.trace_every <= 0 or record.table.shape[0] == 0:
        return None
    c = COLUMNS.index
    tab = record.table[:: task.trace_every]
    series = {
        "x": tab[:, c("x")],
        "y": tab[:, c("y")],
        "z": tab[:, c("z")],
        "ex": tab[:, c("x")] - tab[:, c("x_d")],
        "ey": tab[:, c("y")] - tab[:, c("y_d")],
        "ez": tab[:, c("z")] - tab[:, c("z_d")],
    }
    return make_trace(task, float(tab[0, c("t")]), {k: v.tolist() for k, v in series.items()})


def run_one(task: RunTask) -> RunResult:
    """Fly one run of the sweep on the scalar path and return its row (and trajectory)."""
    try:
        record = run_in_process(task.scenario)
    except (ArithmeticError, ValueError) as exc:
        return failed_row(task, exc), None
    tab = record.table
    rows = int(tab.shape[0])
    metrics = compute_metrics(record)
    row = make_row(
        task,
        record.outcome,
        record.detail,
        metrics.core,
        metrics.table.judge if metrics.table is not None else None,
        rows,
        float(tab[-1, 0]) if rows else 0.0,
        _runaway(record, task.criteria.diverged_error_m),
    )
    return row, _trace(task, record)


def run_tasks(tasks: Sequence[RunTask], engine: Engine = Engine.BATCH) -> list[RunResult]:
    """Several runs, in the order given: their rows and traces.

    With the batch engine, the runs that can share a batch (:func:`missions.sweep.batch.batch_key`) fly
    together; the others, and every run with ``Engine.SCALAR``, fly one by one on the scalar path.  Which
    engine flies a run depends on the run alone, so its row does not depend on the other runs it came with.
    """
    if engine is Engine.SCALAR:
        return [run_one(t) for t in tasks]
    out: list[RunResult | None] = [None] * len(tasks)
    for group in batch.group_tasks(tasks):
        if group.key is None:
            for i in group.indices:
                out[i] = run_one(tasks[i])
        else:
            for i, result in zip(group.indices, batch.run_batch([tasks[i] for i in group.indices])):
                out[i] = result
    assert all(r is not None for r in out)
    return [r for r in out if r is not None]


def run_chunk(tasks: Sequence[RunTask], engine: Engine = Engine.BATCH) -> list[EncodedResult]:
    """One task of the process pool or of Dask: :func:`run_tasks`, traces encoded for traces.jsonl."""
    return encode(run_tasks(tasks, engine))


#: Modules whose code decides the numbers of a row: the engines; the fingerprint follows their imports.
_ROOTS = ("missions.sweep.worker", "missions.sweep.spec")
_PACKAGES = ("dscquad", "sitl", "autopilot", "missions", "mavlink_bridge")


def _is_module(name: str) -> bool:
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):  # a name inside a module, not a module
        return False
    return spec is not None and spec.origin is not None and spec.origin.endswith(".py")


def _imports(path: Path, module: str) -> set[str]:
    """Project modules that ``path`` (module ``module``) imports anywhere, including inside functions."""
    tree = ast.parse(path.read_bytes(), str(path))
    found: set[str] = set()
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1] + ([base] if base else []))
            for a in node.names:
                # `from package import module` needs the module, `from module import name` the module.
                found.add(f"{base}.{a.name}" if _is_module(f"{base}.{a.name}") else base)
    return {m for m in found if m.split(".")[0] in _PACKAGES and _is_module(m)}


@functools.lru_cache(maxsize=1)
def _source_files() -> tuple[tuple[str, Path], ...]:
    """(module, file) for every project module the engines import, transitively (found from the sources)."""
    seen: dict[str, Path] = {}
    todo = list(_ROOTS)
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        spec = importlib.util.find_spec(name)
        assert spec is not None and spec.origin is not None
        path = Path(spec.origin)
        seen[name] = path
        todo.extend(sorted(_imports(path, name) - set(seen)))
    return tuple(sorted(seen.items()))


def code_fingerprint() -> dict[str, str]:
    """What a worker computes with: a digest of the simulation code and the numpy version.

    The files are those of the modules the engines import (transitively, read from the sources), so the
    digest follows the code when files move.  The Dask executor compares every worker's fingerprint to the
    client's, so that a cluster with another version of the code cannot silently give other results.
    """
    h = hashlib.sha256()
    for name, path in _source_files():
        h.update(name.encode())
        h.update(path.read_bytes())
    return {"code": h.hexdigest()[:16], "numpy": np.__version__}


__all__ = [
    "HEAD_COLUMNS",
    "METRIC_COLUMNS",
    "TRACE_SERIES",
    "Row",
    "RunResult",
    "Trace",
    "code_fingerprint",
    "columns",
    "run_chunk",
    "run_one",
    "run_tasks",
]
