"""The realism ladder: what flight hardware costs the paper's cascade (``dscquad replay --realism``).

The paper's ``nominal`` and ``noise`` scenarios are flown up a ladder of
rungs, each adding to the last (:data:`RUNGS`):

1. **ideal state**: the paper's run as it is (state level; ``noise`` with its white noise on the 12 states);
2. **+ motor lag**: first-order motors, PX4 Gazebo x500's time constants;
3. **+ IMU, estimator, motion capture**: sensor level; the cascade flies the error-state EKF's estimate;
4. **RTK instead of motion capture**, and, as a side branch that the ladder does not climb on from,
   **GPS instead of RTK**;
5. **+ control-link delay** (on rung 4, RTK).

At sensor level ``nominal`` has noise-free sensors (their rates and latencies
kept: the cost of sampling, latency and estimation alone) and ``noise`` the
sensors' default errors (docs/sensors.md; its state-level ``[noise]`` is not
used there).  Each rung is a scenario file written into the output folder,
flown through the replay's transport (two MAVLink processes by default), and
swept over the DSC time constant tau (``gains.tau_s``) with ``dscquad sweep``
on the scalar in-process engine, so that where a rung breaks the paper's
gains the report shows the best tau for it, and whether any tau restores the
paper's tracking.  Output, in ``OUT/realism/``::

    scenarios/<rung>.toml  sweeps/<rung>.toml  sweeps/<rung>/results.csv
    <rung>/timeseries.csv, metrics.json, telemetry.tlog
    figures/realism-*.png  report.md  report.html

"Breaks" is the replay's own test for "almost perfect tracking" (the zero-IC
claim, missions/replay/claims.py): the largest |e_X| or |e_Y| over
t >= 3 s above 1 % of the reference's peak-to-peak, or a diverged run.
"""

from __future__ import annotations

import math
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from dscquad.tomlfile import dumps
from missions.judge import Bounds, judge_run
from missions.replay.claims import NEAR_PERFECT_FRACTION
from missions.replay.flights import Transport, run_scenario
from missions.replay.realism_figures import FIGURES
from missions.replay.realism_report import report_blocks
from missions.replay.realism_rungs import (
    BASES,
    REALISM_DIR,
    SWEEP_DIVERGED_M,
    TAU_RANGE_S,
    RungResult,
    TauSweep,
    Twin,
    rung_bounds,
    rung_documents,
    state_twin,
)
from missions.report import write_document
from missions.runner import run_in_process
from missions.scenario import parse


@dataclass
class Ladder:
    results: list[RungResult]
    md_path: Path
    html_path: Path
    figures: list[tuple[str, str, str]]
    """(title, path relative to the folder or "", caption or error)."""
    wall_s: float

    @property
    def complete(self) -> bool:
        return all(r.run.ok for r in self.results) and all(p for _, p, _ in self.figures)

    def summary(self) -> list[str]:
        out = []
        for r in self.results:
            if not r.run.ok:
                out.append(f"{r.key}: FAILED ({r.run.why()})")
                continue
            b = r.sweep.best() if r.sweep is not None else None
            best = f"; best tau {b[0]:.3g} s: max {b[1]:.3g} m" if b else ""
            verdict = f"FAILS the paper's gains ({r.why()})" if r.breaks else "holds"
            out.append(f"{r.key}: max |e_xy| {r.max_xy_m():.3g} m, {verdict}{best}")
        return out


def _tau_spec(name: str, scenario_rel: str, n: int, bounds: Bounds) -> str:
    lo, hi = TAU_RANGE_S
    return (
        f"# The realism ladder's tau sweep of rung {name} (dscquad replay --realism): rerun with\n"
        f"#   dscquad sweep THIS_FILE --out DIR\n"
        f'[sweep]\nname = "{name}-tau"\ndescription = "tau_theta = tau_phi over the rung {name}"\n'
        f'base = "{scenario_rel}"\ntrace_hz = 0.0\n\n'
        f"# the rung's bounds (missions.judge, docs/judging.md): {bounds.basis}\n"
        f"[criteria]\npass_max_error_xy_m = {bounds.tracking_xy_m!r}\n"
        f"pass_max_error_z_m = {bounds.tracking_z_m!r}\n"
        f"pass_max_yaw_error_deg = {bounds.tracking_yaw_deg!r}\n"
        f"pass_max_clipped_fraction = {bounds.clipped_fraction!r}\n"
        f"pass_max_effort_fraction = {bounds.effort_fraction!r}\n"
        "pass_no_limit_cycle = true\n"
        f"diverged_error_m = {SWEEP_DIVERGED_M!r}\n\n"
        f'[[axis]]\nparam = "gains.tau_s"\nstart = {lo!r}\nstop = {hi!r}\nnum = {n}\nspacing = "log"\n'
    )


def _fly_twin(doc: dict[str, Any], res: RungResult) -> Twin | None:
    """A sensor-level rung with a limit cycle: its actuators flown on the ideal state, in process, and judged."""
    twin = state_twin(doc)
    if twin is None or res.cycle_hz() is None or res.verdict is None:
        return None
    sc = parse(twin, f"{res.key} (state-level twin)")
    a = sc.actuators
    what = f"motors {a.motor_time_constant_up_s * 1e3:g} / {a.motor_time_constant_down_s * 1e3:g} ms" + (
        f", link delay {a.link_delay_steps} steps" if a.link_delay_steps else ""
    )
    return Twin(judge_run(run_in_process(sc), res.verdict.bounds), what)


def _run_tau_sweep(spec_path: Path, out_dir: Path, progress: bool, executor: Any) -> TauSweep:
    from missions.sweep.execute import run_sweep
    from missions.sweep.spec import load_spec
    from missions.sweep.store import read_results

    result = TauSweep(spec_path=str(spec_path))
    try:
        spec = load_spec(spec_path)
        run_sweep(spec, out_dir, progress=progress, executor=executor)
        for row in read_results(out_dir, {p: spec.info(p) for p in spec.params}):
            tau = row.param("gains.tau_s")
            if not isinstance(tau, float):
                continue
            result.taus.append(tau)
            result.max_xy_m.append(row.metrics.max_xy_m)
            rx, ry = row.metrics.rms_x_m, row.metrics.rms_y_m
            result.rms_xy_m.append(math.hypot(rx, ry) if rx is not None and ry is not None else None)
            result.outcomes.append(row.outcome)
            result.passed.append(row.passed)
            result.failed.append("; ".join(c.value for c in row.failed))
    except Exception as exc:  # noqa: BLE001 - a failed sweep is reported; the ladder's runs stand
        result.error = f"{type(exc).__name__}: {exc}"
    return result


def run_ladder(
    out_dir: str | Path,
    transport: Transport,
    *,
    taus: int = 13,
    bases: Sequence[str] = BASES,
    progress: bool = True,
    command: str = "",
) -> Ladder:
    """Fly every rung of every base, sweep tau per rung (``taus`` values; 0: none), write OUT/realism/."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=".realism-", dir=out))
    started = datetime.now(UTC).strftime("%Y-%m-%d %H:%M:%S")
    t0 = time.perf_counter()
    executor = None
    if taus > 0:
        from missions.sweep.execute import make_executor

        executor = make_executor()
    try:
        (stage / "scenarios").mkdir()
        (stage / "sweeps").mkdir()
        results: list[RungResult] = []
        for base in bases:
            for rung, doc in rung_documents(base):
                key = f"{base}-{rung.key}"
                path = stage / "scenarios" / f"{key}.toml"
                path.write_text(
                    f"# realism ladder rung {rung.key} of {base}: {rung.title}\n# adds: {rung.adds}\n" + dumps(doc),
                    encoding="utf-8",
                )
                run = run_scenario(key, str(path), transport, stage / key, stage)
                res = RungResult(base, rung, run)
                bounds = Bounds(tracking_xy_m=NEAR_PERFECT_FRACTION * 2.0)
                if run.ok:
                    res.threshold_m = NEAR_PERFECT_FRACTION * float(np.ptp(run.col("x_d")[res.window()]))
                    bounds = rung_bounds(res)
                    res.verdict = judge_run(run, bounds)
                    res.twin = _fly_twin(doc, res)
                if progress:
                    print(f"  {key}: {run.status} in {run.wall_s:.1f} s: {res.word} {res.why()}", file=sys.stderr)
                if taus > 0:
                    spec = stage / "sweeps" / f"{key}.toml"
                    spec.write_text(_tau_spec(key, f"../scenarios/{key}.toml", taus, bounds), encoding="utf-8")
                    res.sweep = _run_tau_sweep(spec, stage / "sweeps" / key, progress, executor)
                results.append(res)
        figures = []
        for title, caption, draw in FIGURES:
            try:
                figures.append((title, draw(results, stage), caption))
            except Exception as exc:  # noqa: BLE001 - a plotting bug must not lose the runs
                figures.append((title, "", f"{type(exc).__name__}: {exc}"))
        wall = time.perf_counter() - t0
        blocks = report_blocks(results, figures, command, started, wall, transport.name)
        write_document(blocks, stage, "dscquad realism ladder")
        final = out / REALISM_DIR
        if final.exists():
            old = Path(tempfile.mkdtemp(prefix=".realism-old-", dir=out))
            os.replace(final, old / REALISM_DIR)
            shutil.rmtree(old, ignore_errors=True)
        os.replace(stage, final)
    finally:
        if executor is not None:
            executor.close()
        shutil.rmtree(stage, ignore_errors=True)
    return Ladder(results, final / "report.md", final / "report.html", figures, wall)
