"""dscquad compare: its measures, its verdicts on the paper's claims, and the command end to end."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dscquad.log_schema import COLUMNS
from dscquad.types import RunOutcome
from missions.compare.measures import Measures, measure, rms_step_change
from missions.compare.robustness import SweepOutcome, run_robustness
from missions.compare.verdicts import all_verdicts, verdict_noise
from missions.replay.runs import ScenarioRun
from missions.scenario import SCENARIO_DIR
from missions.sweep.report import Margin

ROOT = Path(__file__).resolve().parent.parent


def _run(n: int = 2001, dt: float = 0.002) -> ScenarioRun:
    data: dict[str, np.ndarray] = {c: np.zeros(n) for c in COLUMNS}
    data["t"] = np.arange(n) * dt
    data["u1_applied"] = np.full(n, 2.0)
    data["u2_applied"] = np.full(n, 3.0)
    data["x"] = np.full(n, 0.01)
    data["theta_d"] = np.where(np.arange(n) % 2 == 0, 0.0, math.radians(1.0))  # +-1 deg every step
    data["omega1"] = np.arange(n) * 2.0  # +2 rad/s every step
    return ScenarioRun("nominal", "nominal", outcome=RunOutcome.COMPLETED, data=data, metrics={})


def test_measures_are_the_integrals_and_step_changes_they_say() -> None:
    m = measure(_run(), "dsc")
    window_s = (2001 - 1500) * 0.002  # t >= 3 s: steps 1500..2000
    assert m.effort["u1_n2s"] == pytest.approx(4.0 * window_s)
    assert m.effort["u23_n2s"] == pytest.approx(9.0 * window_s)
    assert m.max_m["x"] == pytest.approx(0.01) and m.rms_m["y"] == 0.0
    # theta_d flips by 1 deg every step, phi_d never changes: RMS over both = 1/sqrt(2) deg.
    assert m.d_att_sp_rms_deg == pytest.approx(1.0 / math.sqrt(2.0))
    # omega1 rises 2 rad/s per step, the other three are still: RMS over the four = 1 rad/s.
    assert m.d_motor_rms_rad_s == pytest.approx(1.0)
    assert rms_step_change(np.array([1.0])) != rms_step_change(np.array([1.0]))  # nan: no step


def _m(kind: str, scenario: str, **kw: float) -> Measures:
    m = Measures(kind, scenario, True)
    m.max_m = {"x": kw.get("e", 0.01), "y": kw.get("e", 0.01), "z": 0.0}
    m.d_att_raw_rms_deg, m.d_motor_rms_rad_s = kw.get("att", 1.0), kw.get("motor", 1.0)
    m.clipped_fraction = kw.get("clip", 0.0)
    return m


def _noise_margin(kind: str, hi: float) -> SweepOutcome:
    s = SweepOutcome("compare-noise", kind, "noise.scale", Path("."), "")
    s.margin = Margin("noise.scale", 0.25, hi, None, None, 5)
    return s


@pytest.mark.parametrize(
    "dsc, other, hi, word",
    [
        ({"e": 0.01, "att": 0.1, "motor": 1.0}, {"e": 0.02, "att": 1.0, "motor": 2.0}, (8.0, 4.0), "holds"),
        (
            {"e": 0.02, "att": 1.0, "motor": 2.0, "clip": 0.1},
            {"e": 0.01, "att": 0.1, "motor": 1.0},
            (4.0, 8.0),
            "does not hold",
        ),
        ({"e": 0.01, "att": 0.1, "motor": 2.0}, {"e": 0.02, "att": 1.0, "motor": 1.0}, (8.0, 8.0), "in part"),
    ],
)
def test_a_claim_holds_only_when_dsc_is_at_least_as_good_on_every_criterion(
    dsc: dict[str, float], other: dict[str, float], hi: tuple[float, float], word: str
) -> None:
    measures = [_m("dsc", "noise", **dsc), _m("pid", "noise", **other)]
    sweeps = [_noise_margin("dsc", hi[0]), _noise_margin("pid", hi[1])]
    v = verdict_noise(measures, sweeps, "pid")
    assert v.word == word
    assert "DSC 10 mm" in v.summary or "DSC 20 mm" in v.summary


def test_the_claims_are_judged_against_every_baseline_and_terms_only_with_backstepping() -> None:
    kinds = ["dsc", "backstepping", "pid"]
    vs = all_verdicts([_m(k, "noise") for k in kinds], [], kinds)
    assert [(v.claim, v.baseline) for v in vs] == [
        ("terms", "backstepping"),
        ("uncertainty", "backstepping"),
        ("uncertainty", "pid"),
        ("noise", "backstepping"),
        ("noise", "pid"),
    ]
    assert vs[0].word == "holds" and "17,096" in vs[0].summary and "19 terms" in vs[0].summary
    assert all_verdicts([], [], ["pid"]) == [] and [v.claim for v in all_verdicts([], [], ["dsc", "pid"])] == [
        "uncertainty",
        "noise",
    ]


@pytest.mark.slow
def test_the_pid_margins_come_from_sweeps_on_the_scalar_engine(tmp_path: Path) -> None:
    (mass, noise) = run_robustness(["pid"], tmp_path)
    assert (mass.spec, noise.spec) == ("compare-mass", "compare-noise") and not mass.error and not noise.error
    assert mass.values == [0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 1.9] and mass.passed[3]
    m = mass.margin
    assert m is not None and m.lo is not None and m.hi is not None and m.lo <= 1.0 <= m.hi
    manifest = json.loads((tmp_path / "compare-mass-pid" / "sweep.json").read_text())
    assert manifest["runs"] == 8
    assert mass.command == "dscquad sweep compare-mass --controller pid"


@pytest.mark.slow
def test_compare_flies_each_scenario_with_each_controller_through_the_two_processes(tmp_path: Path) -> None:
    scen = tmp_path / "scenarios"
    scen.mkdir()
    for name in ("nominal", "noise"):  # the Section V files, 4 s long
        text = (SCENARIO_DIR / f"{name}.toml").read_text().replace("duration_s = 20.0", "duration_s = 4.0")
        assert "duration_s = 4.0" in text
        (scen / f"{name}.toml").write_text(text)
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "missions.cli", "compare", str(scen / "nominal.toml"), str(scen / "noise.toml"),
         "--controller", "dsc", "--controller", "pid", "--out", str(out), "--no-sweeps", "--quiet"],
        capture_output=True, text=True, timeout=300, cwd=ROOT,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr + proc.stdout
    for kind in ("dsc", "pid"):
        for name in ("nominal", "noise"):
            assert (out / kind / name / "timeseries.csv").is_file() and (out / kind / name / "telemetry.tlog").is_file()
    doc = json.loads((out / "comparison.json").read_text())
    assert doc["complete"] and len(doc["flights"]) == 4
    assert all(f["timed_in"] == "autopilot process" and f["step_median_us"] > 0 for f in doc["flights"])
    assert [v["claim"] for v in doc["verdicts"]] == ["uncertainty", "noise"]
    md = (out / "report.md").read_text()
    assert md.startswith("# dscquad compare") and "**COMPLETE**" in md
    assert "| dsc | " in md and "| pid | " in md and "claims against the baselines" in md
    for fig in ("tracking-nominal", "tracking-noise", "fig5-controllers", "motors-noise", "summary"):
        assert (out / "figures" / f"{fig}.png").is_file(), fig
    assert "robustness: not drawn: no robustness sweep completed" in md.lower() or "Robustness margins" in md
    assert (out / "report.html").read_text().count("data:image/png;base64,") == 5
