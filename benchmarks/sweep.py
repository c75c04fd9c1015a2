"""Sweep throughput on this machine (issue 6).

Prints:

1. runs/hour on one core: 20 s flights through the sweep worker (run_in_process + metrics);
2. the same with 2 local worker processes, and the speed-up against ideal (2x);
3. the vectorised batch stepper (sitl/batch.py): aggregate simulated seconds per
   wall-clock second for one process and for 2 processes, and its cross-check
   against the scalar path (max |state difference| over whole flights).

Usage: python benchmarks/sweep.py [--runs 12] [--batch 2048] [--quick]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from missions.runner import COLUMNS, run_in_process  # noqa: E402
from missions.scenario import PlantUncertainty, Scenario, load_scenario  # noqa: E402
from missions.sweep.execute import LocalExecutor, auto_chunk_size, chunked  # noqa: E402
from missions.sweep.spec import Criteria, RunTask  # noqa: E402
from missions.sweep.worker import run_chunk  # noqa: E402
from sitl.batch import BatchStepper  # noqa: E402


class Steal:
    """CPU time stolen by the hypervisor while the block runs (a shared host makes 2 cores less than 2)."""

    def __enter__(self) -> Steal:
        self._t0 = self._read()
        return self

    def __exit__(self, *exc: object) -> None:
        t1 = self._read()
        total = sum(t1) - sum(self._t0)
        self.fraction = (t1[7] - self._t0[7]) / total if total > 0 and len(t1) > 7 else 0.0

    @staticmethod
    def _read() -> list[int]:
        try:
            with open("/proc/stat", encoding="ascii") as fh:
                return [int(v) for v in fh.readline().split()[1:9]]
        except OSError:
            return [0] * 8


def busy_fraction(seconds: float = 1.0) -> float:
    """How busy the machine's CPUs are before we start (other people's processes skew every figure)."""
    a = Steal._read()
    time.sleep(seconds)
    b = Steal._read()
    total = sum(b) - sum(a)
    idle = (b[3] - a[3]) + (b[4] - a[4])
    return 1.0 - idle / total if total > 0 else 0.0


def _scenarios(n: int, duration_s: float, base_name: str = "noise") -> list[Scenario]:
    """n variants of the base scenario: mass/inertia spread and a noise seed each (as a campaign's runs)."""
    base = load_scenario(base_name)
    base = dataclasses.replace(base, run=dataclasses.replace(base.run, duration_s=duration_s))
    rng = np.random.default_rng(6)
    out = []
    for _ in range(n):
        m, inertia = (float(v) for v in rng.uniform([0.8, 0.9], [1.3, 1.2]))
        out.append(
            dataclasses.replace(
                base,
                plant_uncertainty=PlantUncertainty(m, inertia),
                noise=dataclasses.replace(base.noise, seed=int(rng.integers(0, 2**32))),
            )
        )
    return out


def _tasks(scenarios: list[Scenario]) -> list[RunTask]:
    return [RunTask(i, f"{i:06d}-bench", 0, (), sc, Criteria(), 0) for i, sc in enumerate(scenarios)]


def bench_one_core(runs: int, duration_s: float) -> float:
    tasks = _tasks(_scenarios(runs, duration_s))
    run_chunk(tasks[:1])  # warm caches and imports
    t0 = time.perf_counter()
    run_chunk(tasks)
    return runs / (time.perf_counter() - t0) * 3600.0


def bench_two_workers(runs: int, duration_s: float) -> float:
    tasks = _tasks(_scenarios(runs, duration_s))
    ex = LocalExecutor(2)
    try:
        list(ex.map_chunks([tasks[:1], tasks[1:2]]))  # start both workers before the clock
        size = auto_chunk_size(len(tasks), 2, tasks[0].scenario.steps)
        t0 = time.perf_counter()
        n = sum(len(c) for c in ex.map_chunks(chunked(tasks, size)))
        wall = time.perf_counter() - t0
    finally:
        ex.close()
    return n / wall * 3600.0


def _batch_job(args: tuple[int, int, float]) -> tuple[float, int, int]:
    """Run one batch of n vehicles for `steps` steps in this process; return (wall seconds of stepping, n, steps)."""
    n, steps, duration_s = args
    stepper = BatchStepper.from_scenarios(_scenarios(n, duration_s))
    t0 = time.perf_counter()
    stepper.run(steps)
    return time.perf_counter() - t0, n, steps


def bench_batch(n: int, duration_s: float, processes: int) -> tuple[float, float]:
    """(aggregate sim-s per wall-s, wall seconds) for `processes` processes with n vehicles each."""
    steps = round(duration_s / 0.002)
    if processes == 1:
        wall, _, _ = _batch_job((n, steps, duration_s))
        return n * steps * 0.002 / wall, wall
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(processes, mp_context=ctx) as pool:
        list(pool.map(_batch_job, [(8, 10, 0.02)] * processes))  # start the processes before the clock
        t0 = time.perf_counter()
        results = list(pool.map(_batch_job, [(n, steps, duration_s)] * processes))
        wall = time.perf_counter() - t0
    return sum(r[1] * r[2] * 0.002 for r in results) / wall, wall


def cross_check(n: int, duration_s: float) -> float:
    """Max |state difference| between the batch and the scalar path over whole flights."""
    scs = _scenarios(n, duration_s)
    stepper = BatchStepper.from_scenarios(scs, record=range(n))
    stepper.run(scs[0].steps)
    traces = stepper.traces()
    cols = [COLUMNS.index(c) for c in ("x", "y", "z", "phi", "theta", "psi", "vx", "vy", "vz", "p", "q", "r")]
    worst = 0.0
    for i, sc in enumerate(scs):
        truth = run_in_process(sc).table[:, cols]
        worst = max(worst, float(np.max(np.abs(traces[i][: truth.shape[0]] - truth))))
    return worst


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=12, help="20 s flights per throughput measurement (default 12)")
    ap.add_argument("--batch", type=int, default=2048, help="vehicles per batch process (default 2048)")
    ap.add_argument("--batch-duration", type=float, default=20.0, help="simulated seconds per batch (default 20)")
    ap.add_argument("--repeat", type=int, default=3, help="best of this many for the scalar measurements")
    ap.add_argument("--quick", action="store_true", help="fewer runs and shorter batches (a smoke test)")
    ap.add_argument("--json", help="also write the figures to this JSON file")
    args = ap.parse_args(argv)
    runs, dur, bdur, nb = args.runs, 20.0, args.batch_duration, args.batch
    if args.quick:
        runs, bdur, nb = 4, 2.0, 256
    print(f"machine: {os.cpu_count()} cores; flights of {dur:g} s at dt = 2 ms (the noise scenario, varied plants)")
    busy = busy_fraction()
    if busy > 0.1:
        print(f"warning: the CPUs were {busy:.0%} busy with other processes before the start; figures are low")

    rep = 1 if args.quick else args.repeat
    with Steal() as s1:
        one = max(bench_one_core(runs, dur) for _ in range(rep))
    print(
        f"one core      : {one:10,.0f} runs/hour  ({one * dur / 3600:.0f}x real time; "
        f"best of {rep}, steal {s1.fraction:.0%})"
    )
    with Steal() as s2:
        two = max(bench_two_workers(2 * runs, dur) for _ in range(rep))
    speed = two / one
    print(
        f"2 workers     : {two:10,.0f} runs/hour  speed-up {speed:.2f}x of ideal 2.00x "
        f"({speed / 2:.0%} efficiency; best of {rep}, steal {s2.fraction:.0%})"
    )

    with Steal() as s3:
        b1, w1 = bench_batch(nb, bdur, 1)
    print(
        f"batch, 1 proc : {b1:10,.0f}x real time  ({nb} vehicles x {bdur:g} s in {w1:.1f} s; steal {s3.fraction:.0%})"
    )
    with Steal() as s4:
        b2, w2 = bench_batch(nb, bdur, 2)
    print(
        f"batch, 2 procs: {b2:10,.0f}x real time  (2 x {nb} vehicles x {bdur:g} s in {w2:.1f} s; "
        f"steal {s4.fraction:.0%}); goal >= 2,000x"
    )
    print(
        f"              = {b2 / dur * 3600:10,.0f} runs/hour equivalent "
        f"({b2 / (two * dur / 3600):.0f}x the 2-worker scalar path)"
    )
    err = cross_check(4, dur if not args.quick else 4.0)
    print(f"cross-check   : max |batch - scalar| state difference {err:.2e} over 4 whole flights (required <= 1e-9)")
    if args.json:
        Path(args.json).write_text(
            json.dumps(
                {
                    "runs_per_hour_one_core": one,
                    "runs_per_hour_two_workers": two,
                    "speedup_two_workers": speed,
                    "batch_x_real_time_one_process": b1,
                    "batch_x_real_time_two_processes": b2,
                    "batch_vehicles_per_process": nb,
                    "batch_cross_check_max_abs": err,
                    "cpu_busy_before_start": busy,
                    "cpu_steal_fraction": [s1.fraction, s2.fraction, s3.fraction, s4.fraction],
                },
                indent=2,
            )
            + "\n",
            encoding="utf-8",
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
