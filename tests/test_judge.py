"""The judging room: the limit-cycle detector on synthetic signals and on the ladder's real cases, the criteria."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from dscquad.parameters import ParamError
from missions.judge import Bounds, Criterion, OscillationSettings, bounds_for, detect_oscillation, judge_run
from missions.metrics import Axes, CoreMetrics, JudgeMeasures, Oscillation, Tilt, Tracking
from missions.replay.realism_rungs import rung_documents
from missions.runner import run_in_process
from missions.scenario import load_scenario, parse

DT = 0.002
T = np.arange(0.0, 20.0, DT)


@pytest.mark.parametrize("f_hz, amplitude", [(7.3, 30.0), (19.0, 80.0), (45.4, 12.0), (78.9, 6.0)])
def test_a_sine_in_noise_is_found_within_a_bin_and_its_amplitude_within_ten_percent(f_hz: float, amplitude: float):
    rng = np.random.default_rng(7)
    x = 700.0 + amplitude * np.sin(2 * np.pi * f_hz * T + 0.3) + rng.normal(0.0, amplitude / 2, T.size)
    osc = detect_oscillation(T, {"omega1": x})
    assert osc.detected
    assert abs(osc.frequency_hz - f_hz) <= osc.bin_hz
    assert osc.amplitude == pytest.approx(amplitude, rel=0.1)
    # the high-passed RMS holds the sine's A / sqrt(2) and the noise's A / 2
    omega1 = osc.signal("omega1")
    assert omega1 is not None
    assert omega1.highpass_rms == pytest.approx(math.hypot(amplitude / math.sqrt(2), amplitude / 2),
                                                              rel=0.05)  # fmt: skip


@pytest.mark.parametrize("seed", range(5))
def test_white_noise_is_not_a_limit_cycle_however_loud(seed: int):
    rng = np.random.default_rng(seed)
    osc = detect_oscillation(T, {"omega1": 700 + rng.normal(0.0, 200.0, T.size), "u2": rng.normal(0, 5, T.size)})
    assert not osc.detected
    assert all(s.prominence < OscillationSettings().min_prominence for s in osc.signals)


def test_a_smooth_trajectory_and_a_random_walk_are_not_limit_cycles():
    rng = np.random.default_rng(3)
    smooth = 0.3 * np.sin(T) + 0.05 * np.cos(0.5 * T)  # eq. 15's 1 rad/s and slower
    walk = np.cumsum(rng.normal(0.0, 0.01, T.size))
    osc = detect_oscillation(T, {"phi": smooth, "theta": walk, "omega1": 700 + 100 * smooth})
    assert not osc.detected


def test_a_sine_below_its_floor_is_not_called_a_cycle():
    osc = detect_oscillation(T, {"omega1": 700.0 + 1.0 * np.sin(2 * np.pi * 19.0 * T)})
    assert not osc.detected
    assert osc.frequency_hz == pytest.approx(19.0, abs=osc.bin_hz)


def test_the_transient_is_left_out():
    x = np.where(T < 2.5, 50.0 * np.sin(2 * np.pi * 19.0 * T), 0.0) + 700.0
    assert not detect_oscillation(T, {"omega1": x}).detected


def _columns(**over: np.ndarray) -> dict[str, Any]:
    zero = np.zeros_like(T)
    cols: dict[str, Any] = {"t": T, "clipped": zero, "alloc_clipped": zero}
    cols.update({n: zero for n in ("phi", "theta", "u2", "u3")})
    cols.update({f"{a}{s}": zero for a in ("x", "y", "z", "psi") for s in ("", "_d")})
    cols.update({f"omega{i}": np.full_like(T, 700.0) for i in range(1, 5)})
    cols.update(over)
    return cols


def test_a_clean_run_holds_on_every_criterion():
    v = judge_run(_columns(), Bounds())
    assert v.holds and v.why() == ""
    assert {c.criterion for c in v.checks} == set(Criterion)


@pytest.mark.parametrize(
    "over, failed",
    [
        ({"z": np.full_like(T, 0.06)}, [Criterion.TRACKING_Z]),
        ({"x": np.full_like(T, -0.06), "y": np.full_like(T, 0.06)}, [Criterion.TRACKING_X, Criterion.TRACKING_Y]),
        ({"psi": np.full_like(T, math.radians(6.0))}, [Criterion.TRACKING_YAW]),
        ({"alloc_clipped": (np.arange(T.size) % 10 == 0).astype(float)}, [Criterion.SATURATION]),
    ],
)
def test_the_verdict_names_the_failed_criterion_with_its_number_and_bound(over: dict[str, Any], failed: list[Any]):
    v = judge_run(_columns(**over), Bounds())
    assert not v.holds
    assert [c.criterion for c in v.failed] == failed
    assert all(c.text() in v.why() for c in v.failed)
    assert all(f"> {c.bound:.3g}" in c.text() or "%" in c.text() for c in v.failed)


def test_broadband_motor_activity_fails_effort_but_not_oscillation():
    rng = np.random.default_rng(1)
    v = judge_run(_columns(omega1=700 + rng.normal(0, 200, T.size)), Bounds())
    assert [c.criterion for c in v.failed] == [Criterion.EFFORT]
    effort = v.check(Criterion.EFFORT)
    assert effort is not None
    assert effort.measured == pytest.approx(200 / 700 / 2, rel=0.05)  # one of four motors


def test_a_run_that_did_not_complete_fails_on_that_whatever_else():
    v = judge_run(_columns(), Bounds(), completed=False, detail="diverged")
    assert [c.criterion for c in v.failed] == [Criterion.COMPLETED]
    assert "diverged" in v.why()


def test_bounds_out_of_range_are_refused():
    with pytest.raises(ParamError, match="clipped_fraction"):
        Bounds(clipped_fraction=1.5)


def test_a_gps_rung_is_judged_against_gps_stated_accuracy_and_says_so():
    docs = dict(rung_documents("noise"))
    by_key = {r.key: d for r, d in docs.items()}
    gps = bounds_for(parse(by_key["4b-gps"], "gps"))
    assert gps.tracking_xy_m == pytest.approx(3.0) and gps.tracking_z_m == pytest.approx(6.0)
    assert "GPS" in gps.basis and "sitl.gnss" in gps.basis
    rtk = bounds_for(parse(by_key["4-rtk"], "rtk"), Bounds(tracking_xy_m=0.02))
    assert rtk.tracking_xy_m == pytest.approx(0.03)
    # noise-free sensors (the nominal ladder) and state level keep the base bounds
    nominal_gps = {r.key: d for r, d in rung_documents("nominal")}["4b-gps"]
    nominal = bounds_for(parse(nominal_gps, "gps"))
    assert (nominal.tracking_xy_m, nominal.tracking_z_m, nominal.basis) == (0.05, 0.05, Bounds().basis)
    assert nominal.oscillation.forcing_hz == (5.0,)  # the GPS's fix rate: a forced tone, not a cycle
    assert bounds_for(load_scenario("noise")) == Bounds()


def test_a_tone_at_the_position_sources_rate_is_forced_not_a_cycle():
    x = 700.0 + 20.0 * np.sin(2 * np.pi * 10.0 * T)
    assert detect_oscillation(T, {"omega1": x}).detected
    forced = detect_oscillation(T, {"omega1": x}, OscillationSettings(forcing_hz=(10.0,)))
    assert not forced.detected
    # a cycle 0.7 Hz away from the forcing (the link-delay rung's 10.7 Hz beside RTK's 10 Hz) is still found
    near = detect_oscillation(
        T, {"omega1": x + 80 * np.sin(2 * np.pi * 10.7 * T)}, OscillationSettings(forcing_hz=(10.0,))
    )
    assert near.detected and near.frequency_hz == pytest.approx(10.7, abs=near.bin_hz)


def _rung(base: str, key: str) -> Any:
    doc = {r.key: d for r, d in rung_documents(base)}[key]
    return run_in_process(parse(doc, f"{base}-{key}"))


def test_the_motor_lag_rung_is_a_19_hz_limit_cycle_and_the_ideal_rung_is_not():
    lag = judge_run(_rung("nominal", "2-motor-lag"), Bounds(tracking_xy_m=0.02))
    assert lag.oscillation.detected
    assert lag.oscillation.frequency_hz == pytest.approx(19.0, abs=1.0)
    omega1 = lag.oscillation.signal("omega1")
    assert omega1 is not None and omega1.detected and omega1.highpass_rms > 50.0
    assert [c.criterion for c in lag.failed] == [Criterion.OSCILLATION]
    assert "19" in lag.why()
    ideal = judge_run(_rung("nominal", "1-state"), Bounds(tracking_xy_m=0.02))
    assert ideal.holds, ideal.why()
    still = ideal.oscillation.signal("omega1")
    assert still is not None and still.highpass_rms < 0.1


def test_the_replay_flight_checks_judge_every_run_and_leave_a_failed_run_unjudged():
    from dscquad.types import RunOutcome
    from missions.replay.claims import FLIGHT_CHECK_HEADERS, flight_test_checks
    from missions.replay.runs import NotFlown, ScenarioRun

    rec = run_in_process(load_scenario("nominal"))
    data = {c: rec.column(c) for c in rec.columns}
    ok = ScenarioRun("nominal", "nominal", rec.scenario, RunOutcome.COMPLETED, data=data)
    bad = ScenarioRun("noise", "noise", outcome=NotFlown.ERROR, detail="boom")
    good, failed = flight_test_checks([ok, bad])
    assert good.verdict is not None and good.verdict.holds and good.row()[1] == "holds"
    assert len(good.row()) == len(FLIGHT_CHECK_HEADERS)
    assert failed.verdict is None and "boom" in failed.row()[2]


def _point(max_z_m: float, clipped: float, cycle: bool | None) -> tuple[CoreMetrics, JudgeMeasures | None]:
    """A sweep point's metrics: 1 cm in x and y, 1 deg of yaw; ``cycle`` None: no limit-cycle answer (batch)."""
    err = Axes(0.01, 0.01, max_z_m)
    core = CoreMetrics(Tracking(err, err, err, 1.0), 1.0, clipped, Tilt(0.0, 0.0))
    osc = None if cycle is None else JudgeMeasures(0.01, Oscillation(cycle, 2.0, "omega1", 1.0, 1.0, ""))
    return core, osc


@pytest.mark.parametrize(
    "point, expected",
    [
        ((0.01, 0.0, False), []),
        ((0.224, 0.92, True), [Criterion.TRACKING_Z, Criterion.SATURATION, Criterion.OSCILLATION]),
        ((0.01, 0.0, None), [Criterion.OSCILLATION]),  # not looked for (the batch engine): not passed
    ],
)
def test_a_sweep_point_passes_only_on_every_criterion(
    point: tuple[float, float, bool | None], expected: list[Criterion]
) -> None:
    from missions.sweep.rows import failed_criteria, metric_values
    from missions.sweep.spec import Criteria

    core, judge = _point(*point)
    crit = Criteria(pass_max_error_xy_m=0.05, pass_no_limit_cycle=True)
    assert failed_criteria(crit, metric_values(core, judge), judge) == expected
