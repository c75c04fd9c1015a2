"""The batch engine against the scalar path: the twins' bits, the sweep rows, the failures (issue 9)."""

from __future__ import annotations

import dataclasses
import math
from typing import Any, cast

import numpy as np
import pytest

from autopilot.control.dsc import DscController
from autopilot.control.dsc_batch import DscBatchController
from autopilot.flight import FlightCore
from autopilot.references import PaperTrajectory
from dscquad import vecmath
from dscquad.types import MotorCommand, RunOutcome, VehicleState
from missions.build import simulator as make_simulator
from missions.scenario import InitialState, PlantUncertainty, Scenario, load_scenario
from missions.sweep import loads_spec
from missions.sweep.batch import batch_key, group_tasks, run_batch
from missions.sweep.rows import TABLE_ONLY_COLUMNS, RunResult
from missions.sweep.spec import RunTask
from missions.sweep.worker import run_one
from sitl.batch import BatchSimulator
from sitl.model import ModelDiverged, QuadrotorModel
from sitl.simulator import Simulator
from sitl.wind import WindKind, WindParams

TOL = 1e-9

#: A varied Monte Carlo: plants, tau, noise on and off with its seeds, every wind kind (gusts included), offset
#: starts, a tumbling start in a few runs (the model's bounds trip) and heavy plants that sink (the runaway rule).
VARIED = """
[sweep]
name = "varied"
base = "noise"
seed = 11
samples = 40
trace_hz = 10.0

[fixed]
scenario.duration_s = 4.0

[criteria]
diverged_error_m = 2.0

[[axis]]
param = "plant.mass_scale"
dist = "uniform"
low = 0.5
high = 2.6

[[axis]]
param = "plant.inertia_scale"
dist = "uniform"
low = 0.5
high = 3.0

[[axis]]
param = "gains.tau_s"
dist = "loguniform"
low = 0.002
high = 1.0

[[axis]]
param = "noise.seed"
dist = "integers"
low = 0
high = 100000

[[axis]]
param = "noise.enabled"
dist = "choice"
values = [true, true, false]

[[axis]]
param = "wind.kind"
dist = "choice"
values = ["none", "constant", "step", "gust"]

[[axis]]
param = "wind.speed_m_s"
dist = "uniform"
low = 0.0
high = 20.0

[[axis]]
param = "wind.direction_deg"
dist = "uniform"
low = 0.0
high = 360.0

[[axis]]
param = "wind.onset_s"
dist = "uniform"
low = 0.2
high = 3.0

[[axis]]
param = "wind.gust_duration_s"
dist = "uniform"
low = 0.3
high = 2.0

[[axis]]
param = "initial.offset_m"
dist = "uniform"
low = 0.0
high = 1.0

[[axis]]
param = "initial.pitch_deg"
dist = "choice"
values = [0.0, 0.0, 0.0, 60.0]

[[axis]]
param = "initial.omega_y_deg_s"
dist = "choice"
values = [0.0, 0.0, 1000.0]
"""


def _scenarios() -> list[Scenario]:
    base = load_scenario("noise")
    base = dataclasses.replace(base, run=dataclasses.replace(base.run, duration_s=4.0))
    quiet = dataclasses.replace(base.noise, enabled=False)
    r = dataclasses.replace
    return [
        base,
        r(base, plant_uncertainty=PlantUncertainty(1.35, 1.15)),
        r(base, noise=quiet, gains=r(base.gains, tau_theta_s=0.3, tau_phi_s=0.05)),
        r(base, wind=WindParams(kind=WindKind.STEP, north_m_s=5.0, east_m_s=-3.0, down_m_s=2.0, onset_s=2.0)),
        r(
            base,
            noise=r(base.noise, seed=5),
            wind=WindParams(
                kind=WindKind.GUST, north_m_s=5.0, east_m_s=-3.0, down_m_s=2.0, onset_s=1.0, gust_duration_s=2.0
            ),
        ),
        r(base, noise=quiet, initial=InitialState(north_m=0.5, east_m=-0.5, pitch_deg=10.0, yaw_deg=20.0)),
        r(base, noise=quiet, initial=InitialState(yaw_deg=-170.0, omega_z_deg_s=-400.0)),  # yaw error wraps at 180 deg
        r(base, noise=quiet, plant_uncertainty=PlantUncertainty(2.0, 0.7)),  # thrust saturates
        r(base, plant_uncertainty=PlantUncertainty(0.3, 3.0)),  # light and sluggish: chaotic
        r(base, gains=r(base.gains, x=r(base.gains.x, lam=3.0), pitch=r(base.gains.pitch, eta2=80.0))),
    ]


def test_batch_twins_give_the_scalar_cores_bits() -> None:
    """BatchSimulator + DscBatchController in run_in_process's loop: every state and output equals the scalar's."""
    scs = _scenarios()
    sim = BatchSimulator(
        [s.plant for s in scs],
        scs[0].run.dt_s,
        [s.initial.to_state() for s in scs],
        [s.wind for s in scs],
        [s.noise for s in scs],
    )
    ctrl = DscBatchController([s.nominal for s in scs], [s.gains for s in scs])
    sims = [make_simulator(s) for s in scs]
    flights = [FlightCore(s.nominal, s.gains, s.reference) for s in scs]
    for _ in range(scs[0].steps):
        t_us = sim.time_us
        ref = scs[0].reference.sample(t_us * 1e-6)
        meas = sim.observe()
        out = ctrl.step(t_us, meas, ref)
        inputs, faults = sim.advance(out.speeds_rad_s)
        assert not out.faults and not faults
        for i, (s, f) in enumerate(zip(sims, flights)):
            measured = s.sensors.measure(s.truth)
            assert measured[1:] == tuple(meas[:, i].tolist())
            _, o = f.control(measured)
            assert o.command.speeds() == tuple(out.speeds_rad_s[:, i].tolist())
            assert (o.u1_n, o.u2_n, o.u3_n, o.u4_nm) == tuple(out.u_n[:, i].tolist())
            assert (o.phi_bar_rad, o.theta_bar_rad) == tuple(out.tilt_bar_rad[:, i].tolist())
            assert (o.phi_d_rad, o.theta_d_rad) == tuple(out.tilt_d_rad[:, i].tolist())
            assert o.allocation_clipped == bool(out.allocation_clipped[i])
            applied = s.advance(o.command)
            assert applied.clipped == bool(inputs.clipped[i])
            assert s.truth[1:] == tuple(sim.x[:, i].tolist())


def _assert_rows_equal(batch: RunResult, scalar: RunResult) -> float:
    (row_b, tb), (row_s, ts) = batch, scalar
    rb, rs = row_b.cells(), row_s.cells()
    assert rb.keys() == rs.keys()
    worst = 0.0
    for key, expected in rs.items():
        got = rb[key]
        if key in TABLE_ONLY_COLUMNS:  # the judge's effort and limit cycle need the per-step table
            assert got is None, (rs["run_id"], key)
        elif isinstance(expected, float) and isinstance(got, float):
            assert got == pytest.approx(expected, rel=TOL, abs=TOL), (rs["run_id"], key)
            worst = max(worst, abs(got - expected))
        else:
            assert got == expected and type(got) is type(expected), (rs["run_id"], key)
    assert tb == ts, rs["run_id"]
    return worst


def test_a_varied_sweep_gives_the_same_rows_on_both_engines() -> None:
    tasks = list(loads_spec(VARIED, "varied").runs)
    batch = run_batch(tasks)
    scalar = [run_one(t) for t in tasks]
    worst = max(_assert_rows_equal(b, s) for b, s in zip(batch, scalar))
    assert worst < TOL
    details = [row.detail for row, _ in scalar]
    # The sweep covers what it claims: the model's bounds, the runaway rule, completed runs, every wind kind.
    assert any(d.startswith("pitch beyond 89 deg") for d in details)
    assert any(d.startswith("tracking error") and "diverged_error_m = 2 m" in d for d in details)
    assert sum(row.outcome is RunOutcome.COMPLETED for row, _ in scalar) >= 10
    assert {t.scenario.wind.kind for t in tasks} == {"none", "constant", "step", "gust"}


def test_a_row_does_not_depend_on_its_batch_mates() -> None:
    tasks = list(loads_spec(VARIED, "varied").runs)[:6]
    together = run_batch(tasks)
    alone = run_batch(tasks[3:4])
    reversed_ = run_batch(tasks[::-1])[::-1]
    assert together[3] == alone[0]
    assert [repr(r) for r in together] == [repr(r) for r in reversed_]  # the same bits, not just close


def _task(sc: Scenario, index: int = 0) -> RunTask:
    spec_task = loads_spec(VARIED, "varied").runs[0]
    return dataclasses.replace(spec_task, index=index, run_id=f"{index:06d}-test", scenario=sc)


def test_runs_share_a_batch_only_with_the_same_step_duration_and_reference() -> None:
    base = load_scenario("nominal")
    r = dataclasses.replace
    other_dt = r(base, run=r(base.run, dt_s=0.001))
    other_duration = r(base, run=r(base.run, duration_s=10.0))
    other_ref = r(base, reference=PaperTrajectory(omega_rad_s=2.0))

    class Impure:  # a reference the batch cannot know to be a pure function of time
        def sample(self, time_s: float) -> object:
            return base.reference.sample(time_s)

    unknown = r(base, reference=cast(Any, Impure()))
    tasks = [_task(s, i) for i, s in enumerate([base, other_dt, base, other_duration, other_ref, unknown, base])]
    groups = group_tasks(tasks)
    assert [g.indices for g in groups] == [[0, 2, 6], [1], [3], [4], [5]]
    assert batch_key(tasks[5]) is None and groups[-1].key is None


def test_an_infinite_angle_fails_as_the_scalar_controller_raises() -> None:
    sc = load_scenario("nominal")
    state = VehicleState(0, 0.0, 0.0, 0.0, 0.0, math.inf, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError) as scalar:
        DscController(sc.nominal, sc.gains).step(state, sc.reference.sample(0.0))
    ok = VehicleState(0, *([0.0] * 12))
    x = np.array([ok.values(), state.values()]).T
    out = DscBatchController([sc.nominal] * 2, [sc.gains] * 2).step(0, x, sc.reference.sample(0.0))
    assert list(out.faults) == [1]
    assert str(out.faults[1]) == str(scalar.value) and type(out.faults[1]) is type(scalar.value)


def test_an_rk4_stage_with_an_infinite_angle_fails_as_the_scalar_model_raises() -> None:
    sc = load_scenario("nominal")
    # Pitch at 90 deg (cos = 6e-17) and a huge yaw rate: psi_dot overflows in the first stage, so the scalar
    # model's math.sin raises in the second one; numpy would give NaN.
    blow = VehicleState(0, 0.0, 0.0, 0.0, 0.0, math.pi / 2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1e300)
    ok = VehicleState(0, *([0.0] * 12))
    command = MotorCommand(0, 500.0, 500.0, 500.0, 500.0)
    with pytest.raises(ValueError) as scalar:
        Simulator(sc.plant, 0.002, blow, sc.wind, sc.noise).advance(command)
    sim = BatchSimulator([sc.plant] * 2, 0.002, [ok, blow], [sc.wind] * 2, [sc.noise] * 2)
    _, faults = sim.advance(np.full((4, 2), 500.0))
    assert list(faults) == [1]
    assert str(faults[1]) == str(scalar.value) and type(faults[1]) is type(scalar.value)


@pytest.mark.parametrize(
    "values",
    [
        (math.nan, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        (2e4, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -2e3, 0.0, 0.0, 0.0, 0.0),
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 5e3),
        (0.0, 0.0, 0.0, 0.0, 1.56, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    ],
)
def test_model_divergence_reads_as_the_scalar_models(values: tuple[float, ...]) -> None:
    sc = load_scenario("nominal")
    state = VehicleState(123_000, *values)
    with pytest.raises(ModelDiverged) as scalar:
        QuadrotorModel(sc.plant, 0.002, state).check_sane()
    ok = VehicleState(123_000, *([0.0] * 12))
    sim = BatchSimulator([sc.plant] * 3, 0.002, [ok, state, ok], [sc.wind] * 3, [sc.noise] * 3)
    faults = sim.check_sane()
    assert list(faults) == [1] and str(faults[1]) == str(scalar.value)


def test_keep_removes_vehicles_and_the_rest_fly_on() -> None:
    scs = _scenarios()[:4]
    args = ([s.plant for s in scs], 0.002, [s.initial.to_state() for s in scs], [s.wind for s in scs])
    full = BatchSimulator(*args, [s.noise for s in scs])
    part = BatchSimulator(*args, [s.noise for s in scs])
    speeds = np.full((4, 4), 520.0)
    for k in range(300):
        full.observe()
        part.observe()
        full.advance(speeds)
        part.advance(speeds[:, : part.n])
        if k == 100:
            part.keep(np.array([True, False, True, False]))
    assert np.array_equal(part.x, full.x[:, [0, 2]])
    assert np.array_equal(part.observe(), full.observe()[:, [0, 2]])


def test_the_batch_refuses_vehicles_that_do_not_share_the_clock() -> None:
    sc = load_scenario("nominal")
    late = sc.initial.to_state()._replace(time_us=1000)
    with pytest.raises(ValueError, match="start at the same time"):
        BatchSimulator([sc.plant] * 2, 0.002, [sc.initial.to_state(), late], [sc.wind] * 2, [sc.noise] * 2)


def test_vecmath_gives_maths_bits() -> None:
    x = np.random.default_rng(0).uniform(-30.0, 30.0, 5000)
    for name in ("sin", "cos", "tan", "tanh"):
        fn = getattr(math, name)
        assert getattr(vecmath, name)(x).tolist() == [fn(v) for v in x.tolist()], name


def _short(sc: Scenario) -> Scenario:
    return dataclasses.replace(sc, run=dataclasses.replace(sc.run, duration_s=4.0))


def _unmodelled(change: str) -> Scenario:
    """The nominal scenario with one thing the batch twin does not model."""
    base = _short(load_scenario("nominal"))
    a = base.actuators
    if change == "motor lag":
        return dataclasses.replace(
            base, actuators=dataclasses.replace(a, motor_time_constant_up_s=0.05, motor_time_constant_down_s=0.05)
        )
    if change == "link delay":
        return dataclasses.replace(base, actuators=dataclasses.replace(a, link_delay_steps=3))
    return base.with_level("hil")


@pytest.mark.parametrize("change", ["motor lag", "link delay", "sensor level"])
def test_a_run_the_batch_twin_does_not_model_flies_on_the_scalar_path(change: str) -> None:
    # The batch twin flies the 12 states with ideal motors: a run with lagged or delayed motors, or at sensor
    # level, must not be flown by it as if those sections were absent (the realism ladder's tau sweeps were).
    ideal, changed = _task(_short(load_scenario("nominal")), 0), _task(_unmodelled(change), 1)
    assert batch_key(ideal) is not None and batch_key(changed) is None
    from missions.sweep.worker import run_tasks

    by_engine = run_tasks([ideal, changed])
    assert repr(by_engine[1]) == repr(run_one(changed))
    assert by_engine[1][0].metrics.max_xy_m != by_engine[0][0].metrics.max_xy_m
