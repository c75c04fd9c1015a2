"""Robustness margins of each controller from two small sweeps (``dscquad sweep`` with ``--controller``).

* ``compare-mass`` (missions/sweeps/compare-mass.toml): the plant's mass 0.25 to
  1.9 times the nominal model's, eq. 15, no noise;
* ``compare-noise`` (missions/sweeps/compare-noise.toml): the noise scenario's
  SDs times 0.25 to 16.

A point passes when the flight completes and holds on every criterion of the
spec's ``[criteria]`` (missions.judge, docs/judging.md): max |e_X|, |e_Y| and
|e_Z| over t >= 3 s within 5 cm, yaw within 5 deg, at most 5 % of steps clipped,
no limit cycle (and, on the mass sweep, the motor-command effort).  The margin
is the contiguous range of tested values around nominal (1.0) that pass
(:func:`missions.sweep.report.margin`).  Limit cycles need the per-step table,
so every controller's runs fly on the sweep's scalar engine.
"""

from __future__ import annotations

import math
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from autopilot.control.registry import label
from dscquad.types import RunOutcome
from missions.sweep.execute import run_sweep
from missions.sweep.report import Margin, margin, pass_rule
from missions.sweep.spec import load_spec
from missions.sweep.store import read_results

SWEEPS = ("compare-mass", "compare-noise")


@dataclass
class SweepOutcome:
    """One sweep flown by one controller: the points, what passed, the margin."""

    spec: str
    controller: str
    param: str
    out_dir: Path
    command: str
    values: list[float] = field(default_factory=list)
    max_xy_m: list[float] = field(default_factory=list)
    outcomes: list[RunOutcome] = field(default_factory=list)
    passed: list[bool] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    """The failed criteria of each point ('' when it passed)."""
    rule: str = ""
    """The pass rule in words (missions.sweep.report.pass_rule)."""
    criterion_m: float = math.nan
    margin: Margin | None = None
    error: str = ""

    def margin_text(self) -> str:
        if self.error:
            return f"not measured ({self.error})"
        unit = "x the noise scenario's SDs" if self.param == "noise.scale" else "x nominal"
        return self.margin.text(unit) if self.margin is not None else "not measured"


def folder_name(controller: str) -> str:
    """A folder name for a controller kind (a file kind shortened to its file and class)."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", label(controller))


def run_robustness(
    controllers: list[str], out_dir: Path, *, workers: int = 1, progress: bool = False
) -> list[SweepOutcome]:
    """Fly :data:`SWEEPS` with each controller into ``out_dir/<spec>-<controller>/`` (replacing older ones)."""
    out: list[SweepOutcome] = []
    for name in SWEEPS:
        for kind in controllers:
            folder = out_dir / f"{name}-{folder_name(kind)}"
            res = SweepOutcome(name, kind, "", folder, f"dscquad sweep {name} --controller {label(kind)}")
            out.append(res)
            try:
                spec = load_spec(name, kind)
                res.param = spec.params[0]
                res.criterion_m = spec.criteria.pass_max_error_xy_m
                res.rule = pass_rule(spec.criteria)
                if folder.exists():
                    shutil.rmtree(folder)
                run_sweep(spec, folder, workers=workers, progress=progress)
                rows = read_results(folder, {p: spec.info(p) for p in spec.params})
            except Exception as exc:  # noqa: BLE001 - a sweep that cannot run is reported, the comparison goes on
                res.error = f"{type(exc).__name__}: {exc}"
                continue
            rows.sort(key=lambda r: float(r[res.param]))
            res.values = [float(r[res.param]) for r in rows]
            res.max_xy_m = [math.nan if r["max_xy_m"] is None else float(r["max_xy_m"]) for r in rows]
            res.outcomes = [r.outcome for r in rows]
            res.passed = [bool(r["passed"]) for r in rows]
            res.failed = [str(r.get("failed") or "") for r in rows]
            res.margin = margin(spec, rows, res.param, lambda r: bool(r["passed"]))
    return out
