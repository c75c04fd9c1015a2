"""Airframes (dscquad/airframe.py): motor positions and spins, eq. 1 and its inverse, one allocation for all."""

from __future__ import annotations

import dataclasses
import itertools
import math

import pytest

from autopilot.control.base import allocate
from dscquad.airframe import Airframe, CommandKind, Geometry, MotorOrder
from dscquad.quadrotor import QuadrotorParams
from dscquad.types import MotorCommand
from missions.metrics import compute_metrics
from missions.runner import run_in_process
from missions.scenario import ScenarioError, load_scenario, parse, with_controller
from sitl.model import read_motors

LAYOUTS = [Airframe(g, o) for g, o in itertools.product(Geometry, MotorOrder)]


@pytest.mark.parametrize("airframe", LAYOUTS, ids=lambda a: a.describe())
def test_allocation_inverts_the_plants_eq1_on_every_layout(airframe: Airframe) -> None:
    airframe.check_orthogonal()
    p = QuadrotorParams(airframe=airframe)
    u = (p.mass_kg * p.g_m_s2 * 1.1, 0.4, -0.3, 0.02)
    speeds, clipped = allocate(p, *u)
    assert not clipped
    got = read_motors(p, MotorCommand(0, *speeds))
    assert (got.u1_n, got.u2_n, got.u3_n, got.u4_nm) == pytest.approx(u, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize(
    ("airframe", "name", "x_sign", "y_sign", "ccw"),
    [
        (Airframe(Geometry.PLUS, MotorOrder.PAPER), "front", 1, 0, True),  # paper eq. 1: U3 = k_f (w1^2 - w3^2)
        (Airframe(Geometry.X, MotorOrder.PX4), "front-right", 1, 1, True),  # PX4 quad X CA_ROTOR0
        (Airframe(Geometry.X, MotorOrder.ARDUPILOT), "front-right", 1, 1, True),  # AP_MotorsMatrix quad X motor 1
        (Airframe(Geometry.PLUS, MotorOrder.PX4), "right", 0, 1, True),  # PX4 quad + motor 1
    ],
)
def test_motor_1_alone_pushes_where_its_position_says(
    airframe: Airframe, name: str, x_sign: int, y_sign: int, ccw: bool
) -> None:
    p = QuadrotorParams(airframe=airframe, omega_min_rad_s=1.0)
    m = read_motors(p, MotorCommand(0, 500.0, 0.0, 0.0, 0.0))
    assert airframe.rotors[0].name == name
    # thrust along -z_B at (x, y) gives tau_x = -y T (U2 = tau_x / l) and tau_y = x T (U3)
    assert math.copysign(1, m.u3_n) == x_sign or (x_sign == 0 and abs(m.u3_n) < 1e-12)
    assert math.copysign(1, -m.u2_n) == y_sign or (y_sign == 0 and abs(m.u2_n) < 1e-12)
    assert (m.u4_nm > 0) is ccw  # a ccw rotor's drag turns the body clockwise seen from above: +z_B
    assert (m.rotor_sum_rad_s < 0) is ccw  # and it spins about -z_B


def test_normalized_commands_map_to_speed_or_thrust() -> None:
    speed, thrust = Airframe(), Airframe(command=CommandKind.THRUST)
    assert speed.speed_from_normalized(0.7, 1000.0) == pytest.approx(700.0)
    k_f, w_max = 1e-5, 1000.0
    t = k_f * thrust.speed_from_normalized(0.3, w_max) ** 2  # T = u T_max (PX4 SIH)
    assert t == pytest.approx(0.3 * k_f * w_max**2)
    for af in (speed, thrust):
        assert af.normalized_from_speed(af.speed_from_normalized(0.42, w_max), w_max) == pytest.approx(0.42)
        assert af.normalized_from_speed(2 * w_max, w_max) == 1.0 and af.normalized_from_speed(-5.0, w_max) == 0.0


@pytest.mark.parametrize("controller", ["dsc", "pid", "backstepping"])
def test_every_controller_flies_eq15_alike_on_a_px4_quad_x(controller: str) -> None:
    base = with_controller(load_scenario("nominal"), controller)
    x = dataclasses.replace(
        base, nominal=dataclasses.replace(base.nominal, airframe=Airframe(Geometry.X, MotorOrder.PX4))
    )
    paper, quad_x = (compute_metrics(run_in_process(s)).core for s in (base, x))
    assert paper is not None and paper.tracking is not None and quad_x is not None and quad_x.tracking is not None
    for axis in ("x", "y", "z"):  # the same U on a matching plant: the same flight, to rounding
        got, want = getattr(quad_x.tracking.max_error_m, axis), getattr(paper.tracking.max_error_m, axis)
        assert got == pytest.approx(want, rel=1e-6, abs=1e-9)


def test_a_scenario_names_its_airframe_and_bad_values_are_refused() -> None:
    doc = {"scenario": {"name": "t", "duration_s": 1.0}, "reference": {"kind": "hold"}}
    sc = parse({**doc, "airframe": {"geometry": "x", "motor_order": "px4", "command": "thrust"}}, "t.toml")
    assert sc.nominal.airframe == Airframe(Geometry.X, MotorOrder.PX4, CommandKind.THRUST)
    assert sc.plant.airframe == sc.nominal.airframe
    assert parse(doc, "t.toml").nominal.airframe.is_paper
    with pytest.raises(ScenarioError, match=r"\[airframe\] geometry: expected one of \['plus', 'x'\]"):
        parse({**doc, "airframe": {"geometry": "hexa"}}, "t.toml")
    with pytest.raises(ScenarioError, match=r"\[nominal\] airframe"):
        parse({**doc, "nominal": {"airframe": {"geometry": "x"}}}, "t.toml")
