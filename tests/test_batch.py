"""The vectorised batch stepper against the scalar path (issue 6, stretch)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from missions.metrics import compute_metrics
from missions.runner import COLUMNS, run_in_process
from missions.scenario import InitialState, PlantUncertainty, Scenario, load_scenario
from sitl.batch import BatchStepper
from sitl.wind import WindParams

TOL = 1e-9


def _scenarios() -> list[Scenario]:
    base = load_scenario("noise")
    base = dataclasses.replace(base, run=dataclasses.replace(base.run, duration_s=4.0))
    quiet = dataclasses.replace(base.noise, enabled=False)
    r = dataclasses.replace
    return [
        base,
        r(base, plant_uncertainty=PlantUncertainty(1.35, 1.15)),
        r(base, noise=quiet, gains=r(base.gains, tau_theta_s=0.3, tau_phi_s=0.05)),
        r(base, wind=WindParams(kind="step", north_m_s=5.0, east_m_s=-3.0, down_m_s=2.0, onset_s=2.0)),
        r(
            base,
            noise=r(base.noise, seed=5),
            wind=WindParams(kind="gust", north_m_s=5.0, east_m_s=-3.0, down_m_s=2.0, onset_s=1.0, gust_duration_s=2.0),
        ),
        r(base, noise=quiet, initial=InitialState(north_m=0.5, east_m=-0.5, pitch_deg=10.0, yaw_deg=20.0)),
        r(base, noise=quiet, initial=InitialState(yaw_deg=-170.0, omega_z_deg_s=-400.0)),  # yaw error wraps at 180 deg
        r(base, initial=InitialState(pitch_deg=60.0, omega_y_deg_s=1000.0)),  # diverges at t = 0.05 s
        r(base, noise=quiet, plant_uncertainty=PlantUncertainty(2.0, 0.7)),  # thrust saturates
        r(base, gains=r(base.gains, x=r(base.gains.x, lam=3.0), pitch=r(base.gains.pitch, eta2=80.0))),
    ]


@pytest.fixture(scope="module")
def batch() -> tuple[list[Scenario], BatchStepper]:
    scs = _scenarios()
    stepper = BatchStepper.from_scenarios(scs, record=range(len(scs)))
    stepper.run(scs[0].steps)
    return scs, stepper


def test_batch_matches_the_scalar_path(batch: tuple[list[Scenario], BatchStepper]) -> None:
    scs, stepper = batch
    traces = stepper.traces()
    m = stepper.metrics()
    truth_cols = [COLUMNS.index(c) for c in ("x", "y", "z", "phi", "theta", "psi", "vx", "vy", "vz", "p", "q", "r")]
    worst = 0.0
    for i, sc in enumerate(scs):
        rec = run_in_process(sc)
        truth = rec.table[:, truth_cols]
        n = truth.shape[0]
        assert m.steps[i] == n, sc
        assert bool(m.diverged[i]) == (rec.outcome.value == "diverged"), i
        diff = float(np.max(np.abs(traces[i][:n] - truth)))
        worst = max(worst, diff)
        assert diff <= TOL, (i, diff)
        if rec.outcome.value == "completed":
            ref = compute_metrics(rec)
            for k, axis in enumerate("xyz"):
                assert m.max_abs_error_m[k, i] == pytest.approx(ref["max_error_m"][axis], abs=TOL)
                assert m.rms_error_m[k, i] == pytest.approx(ref["rms_error_m"][axis], abs=TOL)
                assert m.mean_abs_error_m[k, i] == pytest.approx(ref["mean_abs_error_m"][axis], abs=TOL)
            assert m.clipped_fraction[i] == pytest.approx(ref["clipped_fraction"], abs=TOL)
    assert worst <= TOL
    assert m.diverged.sum() == 1 and m.max_abs_error_m[2, 8] > 0.1  # the heavy one sinks


def test_batch_refuses_mixed_steps() -> None:
    a = load_scenario("nominal")
    b = dataclasses.replace(a, run=dataclasses.replace(a.run, dt_s=0.001))
    with pytest.raises(ValueError, match="share dt and reference"):
        BatchStepper.from_scenarios([a, b])
