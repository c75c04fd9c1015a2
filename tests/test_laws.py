"""One copy of each law (issue 18 section 2): the batch twins against the scalar code, bit for bit.

Property tests over random models, gains, states, commands, winds and noise (seeded, one
case per parameter, so a failure names its seed): the plant of eq. 1-2
(:class:`sitl.batch.BatchSimulator` against :class:`sitl.model.QuadrotorModel`), the wind
and the noise, the cascade (:class:`autopilot.control.dsc_batch.DscBatchController`
against :class:`autopilot.control.dsc.DscController`) and the allocation (the scalar
:attr:`Allocation.speeds` against :meth:`Allocation.speeds_batch` and the airframe's own
inverse); and the batch engine's declared set of modelled scenario fields.
"""

from __future__ import annotations

import dataclasses
import math
import random

import numpy as np
import pytest

from autopilot.control.allocation import Allocation
from autopilot.control.base import allocate
from autopilot.control.dsc import AxisGains, DscConstants, DscController, DscGains
from autopilot.control.dsc_batch import DscBatchController
from dscquad.airframe import Airframe, Geometry, MotorOrder
from dscquad.quadrotor import QuadrotorParams
from dscquad.types import MotorCommand, Reference, VehicleState
from missions.scenario import Scenario, load_scenario
from missions.sweep import loads_spec
from missions.sweep.batch import (
    MODELLED_FIELDS,
    NOT_MODELLED,
    UNDECLARED_FIELDS,
    UNDECLARED_MEMBERS,
    batch_key,
    batch_refusal,
    undeclared_members,
)
from missions.sweep.spec import RunTask
from sitl.batch import BatchSimulator
from sitl.model import QuadrotorModel
from sitl.sensors import NoiseParams, Sensors
from sitl.wind import WindKind, WindParams

SEEDS = range(12)
N = 6  # vehicles per random batch


def _model(rng: random.Random) -> QuadrotorParams:
    """A random paper-'+' quadrotor (every constant of eq. 14 varied, the motor limits too)."""
    u = rng.uniform
    lo = u(0.0, 300.0)
    return QuadrotorParams(
        mass_kg=u(0.3, 8.0),
        ixx_kg_m2=u(2e-3, 0.1),
        iyy_kg_m2=u(2e-3, 0.1),
        izz_kg_m2=u(4e-3, 0.2),
        k_f_n_s2=u(3e-6, 3e-5),
        k_m_nm_s2=u(1e-7, 3e-6),
        c_t_n_s_m=u(0.0, 0.1),
        c_r_nm_s2=u(0.0, 0.1),
        arm_m=u(0.1, 0.5),
        rotor_inertia_kg_m2=u(0.0, 1e-4),
        omega_min_rad_s=lo,
        omega_max_rad_s=u(lo + 400.0, 2500.0),
        g_m_s2=u(9.7, 9.9),
    )


def _axis(rng: random.Random, scale: float) -> AxisGains:
    u = rng.uniform
    return AxisGains(lam=u(0.5, 3.0) * scale, eta1=u(0.0, 5.0) * scale, eta2=u(0.0, 5.0) * scale, c=u(1.0, 80.0))


def _gains(rng: random.Random) -> DscGains:
    return DscGains(
        x=_axis(rng, 1.0),
        y=_axis(rng, 1.0),
        z=_axis(rng, 2.0),
        roll=_axis(rng, 20.0),
        pitch=_axis(rng, 20.0),
        yaw=_axis(rng, 5.0),
        tau_theta_s=rng.uniform(0.002, 1.0),
        tau_phi_s=rng.uniform(0.002, 1.0),
        max_tilt_rad=rng.uniform(0.1, 1.2),
    )


def _state(rng: random.Random, time_us: int = 0) -> VehicleState:
    """A random state: positions, angles up to 80 deg (yaw all round), speeds and fast rates."""
    u = rng.uniform
    a = math.radians(80.0)
    return VehicleState(
        time_us,
        u(-5, 5),
        u(-5, 5),
        u(-5, 5),
        u(-a, a),
        u(-a, a),
        u(-4.0, 4.0),
        u(-5, 5),
        u(-5, 5),
        u(-5, 5),
        u(-8, 8),
        u(-8, 8),
        u(-8, 8),
    )


def _reference(rng: random.Random) -> Reference:
    u = rng.uniform
    return Reference(*(u(-3.0, 3.0) for _ in range(12)))


def _wind(rng: random.Random) -> WindParams:
    kind = rng.choice(list(WindKind))
    u = rng.uniform
    return WindParams(
        kind=kind,
        north_m_s=u(-10, 10),
        east_m_s=u(-10, 10),
        down_m_s=u(-2, 2),
        onset_s=u(0.0, 0.2),
        gust_duration_s=u(0.05, 0.3),
    )


def _noise(rng: random.Random) -> NoiseParams:
    sds = [rng.choice([0.0, rng.uniform(0.0, 0.1)]) for _ in range(12)]
    return NoiseParams(rng.random() < 0.7, rng.randrange(10**6), *sds)


@pytest.mark.parametrize("seed", SEEDS)
def test_the_batch_plant_wind_and_noise_give_the_scalar_bits_for_random_plants_states_and_commands(seed: int) -> None:
    # Eq. 1-2 (read_motors, forces_and_torques, RK4), the wind and the noise are written twice, once on floats and
    # once on (N,) arrays; this pins the twin to the scalar code bit for bit (no ulp allowed).
    rng = random.Random(seed)
    plants = [_model(rng) for _ in range(N)]
    initials = [_state(rng) for _ in range(N)]
    winds = [_wind(rng) for _ in range(N)]
    noises = [_noise(rng) for _ in range(N)]
    dt = rng.choice([0.001, 0.002, 0.004])
    batch = BatchSimulator(plants, dt, initials, winds, noises)
    scalars = [QuadrotorModel(p, dt, s) for p, s in zip(plants, initials)]
    sensors = [Sensors(nz) for nz in noises]
    for _ in range(150):
        measured = batch.observe()
        for i, (model, sens) in enumerate(zip(scalars, sensors)):
            assert list(sens.measure(model.state).values()) == measured[:, i].tolist(), f"noise, vehicle {i}"
        # Commands inside, below, above the motor limits, stopped motors and a NaN now and then.
        speeds = np.array([[rng.uniform(-50.0, p.omega_max_rad_s * 1.2) for p in plants] for _ in range(4)])
        if rng.random() < 0.05:
            speeds[rng.randrange(4), rng.randrange(N)] = math.nan
        t_s = batch.time_us * 1e-6
        wind = batch.wind_at(t_s)
        for i, w in enumerate(winds):
            expected = w.at(t_s)
            got = (0.0, 0.0, 0.0) if wind is None else tuple(wind[:, i].tolist())
            assert got == expected and [math.copysign(1.0, v) for v in got] == [math.copysign(1.0, v) for v in expected]
        inputs, faults = batch.advance(speeds)
        assert not faults
        for i, model in enumerate(scalars):
            mi = model.step(MotorCommand(model.time_us, *speeds[:, i].tolist()), winds[i].at(t_s))
            assert [mi.u1_n, mi.u2_n, mi.u3_n, mi.u4_nm] == inputs.u_n[:, i].tolist(), f"eq. 1, vehicle {i}"
            assert mi.rotor_sum_rad_s == float(inputs.rotor_sum_rad_s[i]) and mi.clipped == bool(inputs.clipped[i])
            assert list(model.state.values()) == batch.x[:, i].tolist(), f"eq. 2, vehicle {i}"


@pytest.mark.parametrize("seed", SEEDS)
def test_the_batch_cascade_gives_the_scalar_cascades_bits_for_random_models_gains_and_states(seed: int) -> None:
    rng = random.Random(1000 + seed)
    models = [_model(rng) for _ in range(N)]
    gains = [_gains(rng) for _ in range(N)]
    batch = DscBatchController(models, gains)
    scalars = [DscController(m, g) for m, g in zip(models, gains)]
    t_us = 0
    for k in range(80):
        # The clock advances by varied steps, and now and then not at all (the filters must not advance then).
        t_us += rng.choice([2000, 2000, 1000, 4000, 0]) if k else 0
        states = [_state(rng, t_us) for _ in range(N)]
        ref = _reference(rng)
        out = batch.step(t_us, np.array([s.values() for s in states]).T, ref)
        assert not out.faults
        for i, (ctl, s) in enumerate(zip(scalars, states)):
            o = ctl.step(s, ref)
            assert list(o.command.speeds()) == out.speeds_rad_s[:, i].tolist(), f"speeds, vehicle {i}, step {k}"
            assert [o.u1_n, o.u2_n, o.u3_n, o.u4_nm] == out.u_n[:, i].tolist()
            assert [o.phi_bar_rad, o.theta_bar_rad] == out.tilt_bar_rad[:, i].tolist()
            assert [o.phi_d_rad, o.theta_d_rad] == out.tilt_d_rad[:, i].tolist()
            assert o.allocation_clipped == bool(out.allocation_clipped[i])


def test_both_cascades_read_one_constants_object() -> None:
    rng = random.Random(7)
    models, gains = [_model(rng) for _ in range(3)], [_gains(rng) for _ in range(3)]
    batch = DscBatchController(models, gains)
    consts = [DscConstants.of(m, g) for m, g in zip(models, gains)]
    for m, g, c in zip(models, gains, consts):
        own = DscController(m, g).constants
        assert own[1:] == c[1:] and own.model[:-1] == c.model[:-1]
        assert own.model.allocation[:-1] == c.model.allocation[:-1]  # the last field is its scalar law (a closure)
    assert batch.k_u1.tolist() == [c.model.k_u1 for c in consts]
    assert batch.att_gyro[1].tolist() == [c.model.k_gyro3 for c in consts]
    assert batch.half_c_b[0].tolist() == [c.roll.half_c for c in consts]
    assert batch.allocation.kf4.tolist() == [c.model.allocation.kf4 for c in consts]  # type: ignore[union-attr]


_AIRFRAMES = [Airframe()] + [Airframe(g, o) for g in Geometry for o in (MotorOrder.PX4, MotorOrder.ARDUPILOT)]


@pytest.mark.parametrize("seed", SEEDS)
def test_the_scalar_and_batch_allocations_agree_bit_for_bit(seed: int) -> None:
    rng = random.Random(2000 + seed)
    models = [_model(rng) for _ in range(N)]
    allocs = [Allocation.of(m) for m in models]
    stacked = Allocation.stack(allocs)
    for _ in range(200):
        u = np.array(
            [
                [rng.uniform(-5.0, 4.0 * m.k_f_n_s2 * m.omega_max_rad_s**2 * 1.3) for m in models],
                *([rng.uniform(-20.0, 20.0) for _ in models] for _ in range(2)),
                [rng.uniform(-2.0, 2.0) for _ in models],
            ]
        )
        speeds, clipped = stacked.speeds_batch(u)
        for i, (m, al) in enumerate(zip(models, allocs)):
            w, c = al.speeds(*u[:, i].tolist())
            assert list(w) == speeds[:, i].tolist() and c == bool(clipped[i])
            assert al.squared(*u[:, i].tolist()) == tuple(float(v[i]) for v in stacked.squared(u[0], u[1], u[2], u[3]))
            assert allocate(m, *u[:, i].tolist()) == (w, c)  # every controller's allocate is the same law


@pytest.mark.parametrize("airframe", _AIRFRAMES, ids=lambda a: a.describe())
def test_the_allocation_inverts_each_airframes_eq_1(airframe: Airframe) -> None:
    m = dataclasses.replace(QuadrotorParams(), airframe=airframe)
    al = Allocation.of(m)
    u = (21.0, 0.4, -0.3, 0.02)
    speeds, clipped = al.speeds(*u)
    assert not clipped
    mix = airframe.mix(m.k_f_n_s2, m.k_m_nm_s2, speeds)
    assert [mix.u1_n, mix.u2_n, mix.u3_n, mix.u4_nm] == pytest.approx(u, rel=1e-12, abs=1e-12)
    if airframe.is_paper:
        assert al.squared(*u) == airframe.squared_speeds(m.k_f_n_s2, m.k_m_nm_s2, *u)
    else:
        with pytest.raises(ValueError, match="paper's"):
            Allocation.stack([al])


def test_a_stacked_allocation_has_no_scalar_speeds() -> None:
    stacked = Allocation.stack([Allocation.of(QuadrotorParams())])
    with pytest.raises(TypeError, match="speeds_batch"):
        stacked.speeds(1.0, 0.0, 0.0, 0.0)


# -- the batch engine's declared fields -------------------------------------------------------------------------


def _task(sc: Scenario) -> RunTask:
    spec = (
        "[sweep]\nname = 't'\nbase = 'nominal'\nsamples = 1\n\n[[axis]]\nparam = 'plant.mass_scale'\nvalues = [1.0]\n"
    )
    return dataclasses.replace(loads_spec(spec, "t").runs[0], scenario=sc)


def test_every_scenario_field_is_declared_modelled_or_not_modelled_by_the_batch_twin() -> None:
    # A new Scenario field must be declared (missions/sweep/batch.py) before the batch engine flies it: the realism
    # ladder's tau sweeps flew the ideal plant because a field the twin does not model was not excluded (6f63d50).
    names = {f.name for f in dataclasses.fields(Scenario)}
    assert not UNDECLARED_FIELDS
    assert MODELLED_FIELDS | NOT_MODELLED.keys() == names
    assert not MODELLED_FIELDS & NOT_MODELLED.keys()


def _changed(field: str, sc: Scenario) -> Scenario:
    """``sc`` with ``field`` at a value the batch twin does not model."""
    r = dataclasses.replace
    if field == "battery":
        return r(sc, battery=r(sc.battery, enabled=True))
    if field == "actuators":
        return r(sc, actuators=r(sc.actuators, link_delay_steps=2))
    if field == "sensors":
        return sc.with_level("hil")
    return r(sc, nominal=r(sc.nominal, airframe=_AIRFRAMES[1]))


@pytest.mark.parametrize("field", ["battery", "actuators", "sensors", "nominal.airframe"])
def test_a_field_the_batch_twin_does_not_model_is_refused_by_name(field: str) -> None:
    base = load_scenario("nominal")
    assert batch_refusal(_task(base)) is None and batch_key(_task(base)) is not None
    changed = _task(_changed(field, base))
    why = batch_refusal(changed)
    assert why is not None and why.startswith("the batch twin does not model: ") and f"{field} (" in why
    assert batch_key(changed) is None


def test_an_undeclared_scenario_field_refuses_every_run_by_name(monkeypatch: pytest.MonkeyPatch) -> None:
    import missions.sweep.batch as engine

    monkeypatch.setattr(engine, "UNDECLARED_FIELDS", frozenset({"rotor_drag"}))
    task = _task(load_scenario("nominal"))
    assert engine.batch_key(task) is None
    assert "rotor_drag (not declared to the batch twin)" in str(engine.batch_refusal(task))


def test_a_plant_term_added_inside_a_modelled_field_is_refused_by_name_until_declared(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # The batch twin flies ``nominal`` (and the wind, noise, uncertainty, gains) as a whole: a new member of one of
    # them, a rotor-drag coefficient say, must not pass the field-level guard and silently fly without the term.
    import typing

    import missions.sweep.batch as engine
    from dscquad.quadrotor import QuadrotorParams

    assert not UNDECLARED_MEMBERS

    @dataclasses.dataclass(frozen=True)
    class WithDrag(QuadrotorParams):
        rotor_drag_n_s2_m_rad: float = 0.0

    types = dict(typing.get_type_hints(Scenario), nominal=WithDrag)
    found = undeclared_members(types)
    assert found == {"nominal.rotor_drag_n_s2_m_rad"}
    monkeypatch.setattr(engine, "UNDECLARED_MEMBERS", found)
    task = _task(load_scenario("nominal"))
    assert engine.batch_key(task) is None
    assert "nominal.rotor_drag_n_s2_m_rad (not declared to the batch twin)" in str(engine.batch_refusal(task))
