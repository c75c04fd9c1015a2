"""The controller registry and the two baselines (integrator backstepping, PX4-style PID).

Closed loops are flown like missions/runner.py's run_in_process does it: the
SITL :class:`~sitl.simulator.Simulator` (wind and noise off unless a test says
otherwise) and the controller's guarded step.  Bounds are documented in
docs/controllers.md with the figures measured when they were set.
"""

from __future__ import annotations

import dataclasses
import doctest
import importlib
import math
import sys
from pathlib import Path
from typing import Any, NamedTuple, cast

import numpy as np
import pytest
from conftest import hover_speed, make_state

import autopilot.control.registry as registry_module
from autopilot.control.backstepping import (
    DSC_BANDWIDTH_SCALE,
    TERM_COUNTS,
    BacksteppingController,
    BacksteppingGains,
    horizontal_scaled,
)
from autopilot.control.base import Controller, ControlOutput
from autopilot.control.cf_backstepping import CfBacksteppingController
from autopilot.control.dsc import DscController, DscGains
from autopilot.control.pid import PidController, PidGains
from autopilot.control.pid_tuning import MARGIN_SCALES, TUNED_BANDWIDTH_SCALE, bandwidth_scaled, px4_defaults
from autopilot.control.registry import (
    KINDS,
    ControllerInterfaceError,
    ControllerKindError,
    ControllerStepError,
    StepFailure,
    build_controller,
    check_controller_class,
    guard_step,
    resolve,
)
from autopilot.references import HoldReference, PaperTrajectory
from dscquad.parameters import ParamError, load
from dscquad.quadrotor import QuadrotorParams
from dscquad.types import MotorCommand, Reference, VehicleState
from missions.scenario import load_scenario
from sitl.model import ModelDiverged
from sitl.sensors import NoiseParams
from sitl.simulator import Simulator
from sitl.wind import WindParams

ROOT = Path(__file__).resolve().parent.parent
DT_S = 0.002
CLASSES: dict[str, type[Controller]] = {
    "dsc": DscController,
    "backstepping": BacksteppingController,
    "cf-backstepping": CfBacksteppingController,
    "pid": PidController,
}


class Flight(NamedTuple):
    t: np.ndarray
    truth: np.ndarray  # rows: steps, columns: the 12 states
    ref: np.ndarray  # rows: steps, columns: north, east, down, yaw
    clipped: np.ndarray
    outputs: list[ControlOutput]
    diverged: bool


def fly(
    ctl: Controller,
    reference: Any,
    duration_s: float,
    plant: QuadrotorParams | None = None,
    initial: VehicleState | None = None,
    noise: NoiseParams | None = None,
    dt_s: float = DT_S,
) -> Flight:
    """The closed loop of run_in_process: truth -> sensors -> guarded controller -> plant."""
    sim = Simulator(plant or QuadrotorParams(), dt_s, initial or make_state(0), WindParams(), noise or NoiseParams())
    step = guard_step(ctl)
    t, truth, refs, clipped, outs = [], [], [], [], []
    diverged = False
    try:
        for _ in range(round(duration_s / dt_s)):
            s = sim.truth
            ref = reference.sample(s.time_s)
            out = step(sim.sensors.measure(s), ref)
            sim.advance(out.command)
            t.append(s.time_s)
            truth.append(s.values())
            refs.append((ref.north_m, ref.east_m, ref.down_m, ref.yaw_rad))
            clipped.append(out.allocation_clipped)
            outs.append(out)
    except ModelDiverged:
        diverged = True
    return Flight(np.array(t), np.array(truth), np.array(refs), np.array(clipped), outs, diverged)


def tracking_errors(f: Flight, start_s: float = 3.0) -> tuple[float, float]:
    """Max horizontal (max of |e_X|, |e_Y|) and vertical error over [start_s, end]."""
    w = f.t >= start_s - 1e-9
    e = f.truth[:, :3] - f.ref[:, :3]
    return float(np.max(np.abs(e[w, :2]))), float(np.max(np.abs(e[w, 2])))


def step_metrics(f: Flight, target_m: float = 1.0, band_m: float = 0.02) -> tuple[float, float]:
    """Overshoot (m) of the north position past the target and the time it last leaves +-band_m of it."""
    x = f.truth[:, 0]
    outside = np.nonzero(np.abs(x - target_m) > band_m)[0]
    settle = float(f.t[outside[-1] + 1]) if len(outside) else 0.0
    return float(max(x.max() - target_m, 0.0)), settle


# --------------------------------------------------------------------------- eq. 15's jerk and snap


@pytest.mark.parametrize("t", [0.2, 0.7, 1.0, 1.3, 2.1, 4.0, 9.5, 17.3])
@pytest.mark.parametrize(
    "traj",
    [PaperTrajectory(), PaperTrajectory(amplitude_north_m=2.0, amplitude_east_m=-0.5, climb_m=3.0, omega_rad_s=2.5)],
    ids=["paper", "other"],
)
def test_eq15_jerk_and_snap_match_finite_differences_of_the_analytic_derivatives(traj, t):
    h = 1e-6
    a, b, ref = traj.sample(t - h), traj.sample(t + h), traj.sample(t)
    for acc, jerk, snap in (
        ("a_north_m_s2", "j_north_m_s3", "snap_north_m_s4"),
        ("a_east_m_s2", "j_east_m_s3", "snap_east_m_s4"),
        ("a_down_m_s2", "j_down_m_s3", "snap_down_m_s4"),
    ):
        scale = 1.0 + abs(getattr(ref, snap))
        assert getattr(ref, jerk) == pytest.approx((getattr(b, acc) - getattr(a, acc)) / (2 * h), abs=1e-6 * scale)
        assert getattr(ref, snap) == pytest.approx((getattr(b, jerk) - getattr(a, jerk)) / (2 * h), abs=1e-6 * scale)


def test_eq15_jerk_starts_at_its_one_sided_value_and_is_zero_before():
    """f = 1 - exp(-t^3) ~ t^3, so f3 = 6 at t = 0+: Y_d jerk = 6 A_y and Z_d jerk = -6 A_z there; 0 before."""
    traj = PaperTrajectory()
    at0, before = traj.sample(0.0), traj.sample(-0.1)
    assert (at0.j_north_m_s3, at0.j_east_m_s3, at0.j_down_m_s3) == (0.0, 6.0, -6.0)
    assert at0.snap_north_m_s4 == pytest.approx(4.0 * 6.0)  # 4 w f3 cos(0)
    assert max(abs(v) for v in before[12:]) == 0.0
    assert HoldReference(north_m=3.0).sample(1.0)[12:] == (0.0,) * 6


# --------------------------------------------------------------------------- registry


@pytest.mark.parametrize("kind", KINDS)
def test_registry_builds_each_builtin_kind_with_its_default_gains(kind):
    model = QuadrotorParams()
    ctl = build_controller(kind, model)
    cls = CLASSES[kind]
    assert type(ctl) is cls and ctl.kind == kind
    assert ctl.model is model
    assert ctl.gains == cls.Gains()
    assert isinstance(ctl, Controller)  # the runtime-checkable protocol of base.py


@pytest.mark.parametrize(
    "kind, table, attr, value",
    [
        ("dsc", {"tau_theta_s": 0.2, "x": {"lam": 2.5, "eta1": 3.0, "eta2": 1.0, "c": 5.0}}, "tau_theta_s", 0.2),
        ("backstepping", {"max_tilt_rad": 0.5}, "max_tilt_rad", 0.5),
        ("pid", {"pos_xy_p": 2.0, "acc_decouple": False}, "pos_xy_p", 2.0),
    ],
)
def test_a_gains_table_is_loaded_into_the_controllers_gains_type(kind, table, attr, value):
    ctl = build_controller(kind, QuadrotorParams(), table)
    assert getattr(ctl.gains, attr) == value
    assert ctl.gains == load(CLASSES[kind].Gains, table, "t")


@pytest.mark.parametrize(
    "kind, table, names",
    [
        ("pid", {"pos_xy_pp": 1.0}, "pos_xy_pp"),
        ("pid", {"pos_xy_p": -1.0}, "pos_xy_p"),
        ("pid", {"acc_decouple": 1}, "acc_decouple"),
        ("dsc", {"x": {"lam": 2.0}}, "eta1"),
        ("backstepping", {"tau_theta_s": 0.1}, "tau_theta_s"),
    ],
    ids=["unknown-key", "out-of-range", "not-a-bool", "missing-nested-key", "dsc-only-key"],
)
def test_a_bad_gains_table_is_refused_naming_the_key(kind, table, names):
    with pytest.raises(ParamError, match=names) as info:
        build_controller(kind, QuadrotorParams(), table, source="scenario.toml [controller.gains]")
    assert "scenario.toml [controller.gains]" in str(info.value)


@pytest.mark.parametrize(
    "kind, says",
    [
        ("lqr", "unknown kind"),
        ("python:nomodule_xyz:Thing", "cannot import module 'nomodule_xyz'"),
        ("python:controller_examples:Missing", "has no attribute 'Missing'"),
        ("python:controller_examples", "expected 'python:package.module:Class'"),
    ],
)
def test_an_unknown_kind_is_refused(kind, says):
    with pytest.raises(ControllerKindError, match=says) as info:
        resolve(kind)
    assert info.value.controller == kind


def test_a_users_class_loads_from_a_python_kind():
    ctl = build_controller("python:controller_examples:TinyHover", QuadrotorParams(), {"thrust_scale": 0.5})
    out = guard_step(ctl)(make_state(0), HoldReference().sample(0.0))
    assert out.u1_n == pytest.approx(0.5 * 2.0 * 9.81, rel=1e-12)
    assert out.signals == (0.5,)


@pytest.mark.parametrize(
    "name, says",
    [
        ("NoStep", r"missing method step\(self, state, ref\)"),
        ("NoGains", "missing class attribute 'Gains'"),
        ("GainsNotFrozen", "not frozen=True"),
        ("GainsNotDataclass", "is not a dataclass"),
        ("StepWrongArity", r"step\(self, state\) cannot be called as step\(self, state, ref\): too many"),
        ("NoKind", "missing class attribute 'kind'"),
        ("SignalNamesList", "'signal_names' \\(a tuple"),
        ("SignalNamesRepeated", r"'signal_names' repeats \['a'\]"),
        ("InitWithoutGains", r"cannot be called as __init__\(self, model, gains\)"),
        ("not_a_class", "is a int, not a class"),
    ],
)
def test_a_class_that_does_not_fit_is_refused_at_start_up_saying_what_is_missing(name, says):
    kind = f"python:controller_examples:{name}"
    with pytest.raises(ControllerInterfaceError, match=says) as info:
        build_controller(kind, QuadrotorParams())
    assert info.value.controller == kind
    assert kind in str(info.value)


def test_gains_without_defaults_need_a_table():
    kind = "python:controller_examples:GainsWithoutDefaults"
    with pytest.raises(ControllerInterfaceError, match=r"no defaults for every field.*give a \[controller.gains\]"):
        build_controller(kind, QuadrotorParams())
    assert build_controller(kind, QuadrotorParams(), {"k": 0.5}).gains.k == 0.5


@pytest.mark.parametrize("cls", [DscController, BacksteppingController, CfBacksteppingController, PidController])
def test_the_builtin_classes_fit_the_interface(cls):
    check_controller_class(cls)


def test_the_documented_example_controller_loads_and_holds_a_setpoint(monkeypatch):
    """examples/my_controller.py, as docs/controllers.md tells a user to load it: 0.5 m step north, settled in 4 s."""
    monkeypatch.syspath_prepend(str(ROOT / "examples"))
    ctl = build_controller("python:my_controller:MyController", QuadrotorParams())
    f = fly(ctl, HoldReference(north_m=0.5, down_m=-1.0), 4.0)
    assert not f.diverged
    err = f.truth[-1, :3] - (0.5, 0.0, -1.0)
    assert np.max(np.abs(err)) < 0.01


def test_the_example_in_the_docs_is_the_example_file():
    """docs/controllers.md shows examples/my_controller.py's classes verbatim."""
    doc = (ROOT / "docs" / "controllers.md").read_text(encoding="utf-8")
    block = doc.split("### An example to copy", 1)[1].split("```python\n", 1)[1].split("```", 1)[0]
    assert "class MyController:" in block
    assert block in (ROOT / "examples" / "my_controller.py").read_text(encoding="utf-8")


def test_the_registry_docstring_examples_run():
    result = doctest.testmod(registry_module, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0


# --------------------------------------------------------------------------- guarded step


class Broken:
    """Returns whatever ``make`` builds from a good output (or raises), to exercise the guard."""

    kind = "broken"
    signal_names = ("a",)

    def __init__(self, make: Any) -> None:
        self.make = make
        self.good = TinyOut.make

    def step(self, state: VehicleState, ref: Reference) -> Any:
        return self.make(self.good(state))


class TinyOut:
    @staticmethod
    def make(state: VehicleState) -> ControlOutput:
        return ControlOutput(
            MotorCommand(state.time_us, 700.0, 700.0, 700.0, 700.0), 19.6, 0, 0, 0, 0, 0, 0, 0, False, (1.0,)
        )


def _raise(out: ControlOutput) -> ControlOutput:
    raise ZeroDivisionError("boom")


@pytest.mark.parametrize(
    "make, failure, says",
    [
        (_raise, StepFailure.RAISED, "ZeroDivisionError: boom"),
        (lambda o: o._replace(command=o.command._replace(omega_3_rad_s=math.nan)), StepFailure.NON_FINITE_COMMAND,
         "omega_3_rad_s = nan"),
        (lambda o: o._replace(u2_n=math.inf), StepFailure.NON_FINITE_COMMAND, "u2_n = inf"),
        (lambda o: o._replace(theta_d_rad=math.nan), StepFailure.NON_FINITE_SIGNAL, "theta_d_rad = nan"),
        (lambda o: o._replace(signals=(math.nan,)), StepFailure.NON_FINITE_SIGNAL, r"signals\[0\] = nan"),
        (lambda o: o._replace(signals=()), StepFailure.BAD_OUTPUT, "0 signals for 1 signal_names"),
        (lambda o: o._replace(command=o.command._replace(time_us=7)), StepFailure.BAD_OUTPUT, "echoes time_us 7"),
        (lambda o: tuple(o), StepFailure.BAD_OUTPUT, "returned tuple"),
    ],
    ids=["raises", "nan-speed", "inf-u2", "nan-theta-d", "nan-signal", "signal-count", "time-echo", "not-output"],
)  # fmt: skip
def test_the_step_guard_turns_failures_into_a_typed_error_naming_the_controller(make, failure, says):
    step = guard_step(cast(Controller, Broken(make)), name="my-ctl")
    with pytest.raises(ControllerStepError, match=says) as info:
        step(make_state(4000), HoldReference().sample(0.0))
    err = info.value
    assert err.failure is failure and err.controller == "my-ctl" and err.time_us == 4000
    assert str(err).startswith("controller 'my-ctl': step at t = 0.004000 s")


def test_the_step_guard_passes_a_good_output_through_unchanged():
    ctl = DscController(QuadrotorParams(), DscGains())
    state, ref = make_state(0, north_m=0.3), HoldReference().sample(0.0)
    direct = DscController(QuadrotorParams(), DscGains()).step(state, ref)
    assert guard_step(ctl)(state, ref) == direct


# --------------------------------------------------------------------------- DSC through the registry


@pytest.mark.parametrize(
    "table", [None, {"tau_theta_s": 0.05, "yaw": {"lam": 8.0, "eta1": 9.0, "eta2": 10.0, "c": 10.0}}]
)
def test_dsc_built_through_the_registry_commands_bit_identically_to_dsc_built_directly(table):
    model = QuadrotorParams()
    gains = DscGains() if table is None else load(DscGains, table, "t")
    direct = DscController(model, gains)
    built = build_controller("dsc", model, table)
    step = guard_step(built)
    sim = Simulator(model, DT_S, make_state(0, north_m=0.4), WindParams(), NoiseParams())
    traj = PaperTrajectory()
    for _ in range(1500):
        s = sim.truth
        ref = traj.sample(s.time_s)
        a, b = direct.step(s, ref), step(s, ref)
        assert a == b  # every float equal, not approximately
        sim.advance(a.command)


# --------------------------------------------------------------------------- every controller


@pytest.mark.parametrize("kind", KINDS)
def test_reset_returns_a_controller_to_its_state_at_construction(kind):
    """After reset, the same states give the same outputs as a fresh controller (filters, integrators, Omega)."""
    model = QuadrotorParams()
    ctl = build_controller(kind, model)
    states = [make_state(k * 2000, north_m=0.3, east_m=-0.2, yaw_rad=0.1 * k) for k in range(40)]
    ref = HoldReference().sample(0.0)
    first = [ctl.step(s, ref) for s in states]
    ctl.reset()
    again = [ctl.step(s, ref) for s in states]
    fresh = build_controller(kind, model)
    assert again == first == [fresh.step(s, ref) for s in states]


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("yaw", [0.0, 0.9, -2.5])
def test_hover_needs_u1_equal_to_the_weight_and_no_torque(kind, yaw):
    """At the hover equilibrium every controller asks U1 = m g, U2 = U3 = U4 = 0: four equal motors."""
    plant = QuadrotorParams()
    ctl = build_controller(kind, plant)
    st = make_state(0, north_m=1.0, east_m=-2.0, down_m=-3.0, yaw_rad=yaw)
    ref = HoldReference(north_m=1.0, east_m=-2.0, down_m=-3.0, yaw_deg=math.degrees(yaw)).sample(0.0)
    out = guard_step(ctl)(st, ref)
    assert out.u1_n == pytest.approx(plant.mass_kg * plant.g_m_s2, rel=1e-14)
    assert max(abs(out.u2_n), abs(out.u3_n), abs(out.u4_nm)) < 1e-12
    np.testing.assert_allclose(out.command.speeds(), [hover_speed(plant)] * 4, rtol=1e-13)
    assert not out.allocation_clipped


@pytest.mark.parametrize("kind", KINDS)
def test_hovering_from_rest_stays_put(kind):
    """From rest on the hold reference, 4 s of closed loop leave the vehicle where it was (to 1e-9 m)."""
    f = fly(
        build_controller(kind, QuadrotorParams()), HoldReference(down_m=-2.0), 4.0, initial=make_state(0, down_m=-2.0)
    )
    assert not f.diverged
    assert np.max(np.abs(f.truth[:, :3] - (0.0, 0.0, -2.0))) < 1e-9


#: 1 m step north from hover (docs/controllers.md, "Step response"): (max overshoot m, settling time to 2 cm s).
#: Measured when set: dsc 0 / 2.34 s, backstepping 0 / 3.99 s (eq16 preset: 0 / 2.30 s), cf-backstepping
#: 0 / 2.29 s, pid 0.041 m / 2.77 s (preset eq15-k2.75: 0.1125 m / 2.63 s).
STEP_BOUNDS = {"dsc": (0.01, 2.6), "backstepping": (0.01, 4.3), "cf-backstepping": (0.01, 2.6), "pid": (0.15, 3.0)}


@pytest.mark.parametrize("kind", KINDS)
def test_a_1_m_step_north_settles_within_the_documented_bounds(kind):
    f = fly(build_controller(kind, QuadrotorParams()), HoldReference(north_m=1.0), 8.0)
    assert not f.diverged
    overshoot, settle = step_metrics(f)
    max_overshoot, max_settle = STEP_BOUNDS[kind]
    print(f"{kind}: overshoot {overshoot:.4f} m, settles to 2 cm at {settle:.3f} s")
    assert overshoot <= max_overshoot and settle <= max_settle
    # It moved north only: east stays within 1 mm, altitude within 5 cm (PID dips while tilted 40 deg).
    assert np.max(np.abs(f.truth[:, 1])) < 1e-3 and np.max(np.abs(f.truth[:, 2])) < 0.05


#: Eq. 15 on the nominal plant over [3, 20] s: (max |e_X|, |e_Y| m, max |e_Z| m) (docs/controllers.md).
#: Measured when set: dsc 9.60 mm / 0.17 um, backstepping 21.2 um / 0.19 um (eq16 preset: 2.9 um),
#: cf-backstepping 7.96 mm / 0.17 um,
#: pid 21.7 mm / 0.24 mm (margin tuning; preset eq15-k2.75: 15.5 mm / 0.19 mm).
TRACKING_BOUNDS = {
    "dsc": (0.015, 1e-3),
    "backstepping": (1e-4, 1e-4),
    "cf-backstepping": (0.012, 1e-3),
    "pid": (0.025, 1e-3),
}


@pytest.mark.slow
@pytest.mark.parametrize("kind", KINDS)
def test_eq15_is_tracked_within_the_documented_bounds(kind):
    f = fly(build_controller(kind, QuadrotorParams()), PaperTrajectory(), 20.0)
    assert not f.diverged and not f.clipped.any()
    eh, ev = tracking_errors(f)
    print(f"{kind}: max horizontal {eh:.3e} m, max vertical {ev:.3e} m over [3, 20] s")
    max_h, max_v = TRACKING_BOUNDS[kind]
    assert eh <= max_h and ev <= max_v


@pytest.mark.slow
def test_differentiating_noisy_states_makes_backstepping_saturate_where_dsc_filters():
    """The paper's noise case (our N1 levels): backstepping's analytic theta_bar'' amplifies the noise.

    Measured when set: allocation saturated on 54.0 % of the steps for backstepping (79.9 % with the
    eq16 preset's faster horizontal gains),
    6.2 % for DSC, 3.0 % for command-filtered backstepping, 0 for the margin-tuned PID (0.8 % with
    preset eq15-k2.75, whose tuning criterion it was; docs/controllers.md).
    """
    noise = load_scenario("noise").noise
    sat = {}
    for kind in KINDS:
        f = fly(build_controller(kind, QuadrotorParams()), PaperTrajectory(), 20.0, noise=noise)
        assert not f.diverged
        sat[kind] = float(np.mean(f.clipped))
    print(f"allocation saturated: {sat}")
    assert sat["backstepping"] > 0.4
    assert sat["dsc"] < 0.1 and sat["pid"] <= sat["dsc"]
    assert sat["cf-backstepping"] < 0.1  # its command filter smooths the noise as DSC's does


# --------------------------------------------------------------------------- backstepping


def _random_state_and_reference(rng: np.random.Generator, time_us: int) -> tuple[VehicleState, Reference]:
    st = make_state(
        time_us,
        north_m=rng.uniform(-1, 1),
        east_m=rng.uniform(-1, 1),
        down_m=rng.uniform(-1.5, -0.5),
        roll_rad=rng.uniform(-0.3, 0.3),
        pitch_rad=rng.uniform(-0.3, 0.3),
        yaw_rad=rng.uniform(-3, 3),
        v_north_m_s=rng.uniform(-1, 1),
        v_east_m_s=rng.uniform(-1, 1),
        v_down_m_s=rng.uniform(-0.5, 0.5),
        omega_x_rad_s=rng.uniform(-2, 2),
        omega_y_rad_s=rng.uniform(-2, 2),
        omega_z_rad_s=rng.uniform(-2, 2),
    )
    near = rng.uniform(-0.05, 0.05, 7)  # errors of centimetres: no tilt limit, U1 inside eq. 1
    ref = Reference(
        st.north_m + near[0], st.east_m + near[1], st.down_m + near[2], st.yaw_rad + near[3],
        st.v_north_m_s + near[4], st.v_east_m_s + near[5], st.v_down_m_s + near[6],
        *rng.uniform(-0.5, 0.5, 11),
    )  # fmt: skip
    return st, ref


@pytest.mark.parametrize("seed", range(6))
def test_backstepping_altitude_and_yaw_are_eq5_exactly_as_dsc(seed):
    """Both controllers evaluate eq. 5 (D2, D3) the same way: U1 and U4 equal bit for bit."""
    rng = np.random.default_rng(seed)
    st, ref = _random_state_and_reference(rng, 0)
    model = QuadrotorParams()
    a = DscController(model, DscGains()).step(st, ref)
    b = BacksteppingController(model, BacksteppingGains()).step(st, ref)
    assert (a.u1_n, a.u4_nm) == (b.u1_n, b.u4_nm)


def _virtual_control_history(dt_s: float, yaw_deg: float) -> tuple[np.ndarray, np.ndarray]:
    traj = PaperTrajectory(amplitude_yaw_deg=yaw_deg)
    f = fly(BacksteppingController(QuadrotorParams(), BacksteppingGains()), traj, 8.0, dt_s=dt_s)
    assert not f.diverged
    sig = np.array([(o.theta_bar_rad, *o.signals[:2], o.phi_bar_rad, *o.signals[2:]) for o in f.outputs])
    return f.t, sig


@pytest.mark.parametrize("yaw_deg", [30.0, 0.0])
def test_backstepping_virtual_control_derivatives_match_finite_differences_in_flight(yaw_deg):
    """Along an eq. 15 flight (t >= 3 s), theta_bar' and phi_bar' equal the central difference of
    theta_bar, phi_bar to O(dt^2) (16x smaller at dt/4), and theta_bar'', phi_bar'' that of the first
    derivatives to 2 % of their range: the residual is eq. 4's psi'' ~ omega_z', not dt."""
    worst1 = {}
    for dt in (0.002, 0.0005):
        t, sig = _virtual_control_history(dt, yaw_deg)
        late = t[1:-1] >= 3.0
        for value, d1, d2 in ((0, 1, 2), (3, 4, 5)):
            fd1 = (sig[2:, value] - sig[:-2, value]) / (2 * dt)
            fd2 = (sig[2:, d1] - sig[:-2, d1]) / (2 * dt)
            e1 = np.max(np.abs(fd1 - sig[1:-1, d1])[late])
            e2 = np.max(np.abs(fd2 - sig[1:-1, d2])[late])
            scale1, scale2 = np.ptp(sig[1:-1, d1][late]), np.ptp(sig[1:-1, d2][late])
            assert e1 < 1e-5 * scale1 and e2 < 0.02 * scale2
            worst1[(dt, value)] = e1
    for value in (0, 3):
        assert worst1[(0.0005, value)] < worst1[(0.002, value)] / 10.0


def test_backstepping_virtual_controls_equal_the_symbolic_derivation():
    """theta_bar and its two derivatives equal docs/controller_terms.py's sympy expressions (skips without sympy)."""
    pytest.importorskip("sympy")
    sys.path.insert(0, str(ROOT / "docs"))
    try:
        controller_terms = importlib.import_module("controller_terms")
    finally:
        sys.path.remove(str(ROOT / "docs"))
    symbolic = controller_terms.implemented_functions()
    rng = np.random.default_rng(7)
    model, gains = QuadrotorParams(), BacksteppingGains()
    for k in range(20):
        st, ref = _random_state_and_reference(rng, k * 2000)
        out = BacksteppingController(model, gains).step(st, ref)
        want = symbolic(st.values(), ref, model, gains)
        got = (out.theta_bar_rad, out.signals[0], out.signals[1])
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)


def test_backstepping_term_counts_are_the_symbolic_derivations():
    """TERM_COUNTS (quoted in docs/controllers.md) are what docs/controller_terms.py derives (skips without sympy)."""
    pytest.importorskip("sympy")
    sys.path.insert(0, str(ROOT / "docs"))
    try:
        controller_terms = importlib.import_module("controller_terms")
    finally:
        sys.path.remove(str(ROOT / "docs"))
    assert controller_terms.term_counts() == TERM_COUNTS
    # The fast expander counts as sympy.expand does, where sympy.expand takes seconds, not minutes.
    dsc, impl = controller_terms.dsc_expressions(), controller_terms.implemented_expressions()
    for expr in (dsc["theta_bar"], dsc["theta_d_dot"], impl["nu1"], impl["nu1_dot"]):
        assert controller_terms.terms(expr) == controller_terms.terms_by_sympy_expand(expr)


def _docs_module(name: str) -> Any:
    sys.path.insert(0, str(ROOT / "docs"))
    try:
        return importlib.import_module(name)
    finally:
        sys.path.remove(str(ROOT / "docs"))


def test_backstepping_defaults_are_eq16_scaled_to_dscs_sensitivity_bandwidth():
    """docs/match_backstepping.py's omega_B matching gives DSC_BANDWIDTH_SCALE (4 digits); the default X/Y
    gains are eq. 16's scaled by it (4 digits), the attitude and altitude gains eq. 16's as printed."""
    scale, w_dsc, w_bs = _docs_module("match_backstepping").matched_scale()
    assert round(scale, 4) == DSC_BANDWIDTH_SCALE
    assert w_dsc == pytest.approx(4.885, abs=1e-3) and w_bs == pytest.approx(8.937, abs=1e-3)
    eq16, g = DscGains(), BacksteppingGains()
    want = horizontal_scaled(eq16.x, DSC_BANDWIDTH_SCALE)
    for axis in (g.x, g.y):
        for name in ("lam", "eta1", "eta2", "c"):
            assert getattr(axis, name) == pytest.approx(getattr(want, name), rel=5e-4)
    assert (g.z, g.roll, g.pitch, g.yaw) == (eq16.z, eq16.roll, eq16.pitch, eq16.yaw)
    assert BacksteppingController.presets["eq16"] == BacksteppingGains(x=eq16.x, y=eq16.y)
    assert BacksteppingController.presets["dsc-bandwidth"] == g


@pytest.mark.parametrize("preset, slow_pole", [("dsc-bandwidth", 1.0933), ("eq16", 2.0)])
def test_backstepping_small_step_decays_at_its_designed_slow_pole(preset, slow_pole):
    """A 2 cm step north (eq. 13 linear): the error decays as e^{-lambda t} once the fast pole has died,
    lambda the designed slow pole of each preset (the matched one 0.5466 times eq. 16's)."""
    gains = BacksteppingController.presets[preset]
    f = fly(BacksteppingController(QuadrotorParams(), gains), HoldReference(north_m=0.02), 8.0)
    err = np.abs(f.truth[:, 0] - 0.02)
    t0, t1 = (np.searchsorted(f.t, x) for x in (3.0, 6.0))
    rate = math.log(err[t0] / err[t1]) / (f.t[t1] - f.t[t0])
    assert rate == pytest.approx(slow_pole, rel=0.02)


def test_backstepping_virtual_controls_are_limited_with_zero_derivatives():
    """C1: 100 m off target: theta_bar, phi_bar stop at max_tilt_rad, and the attitude loop gets no feed-forward."""
    gains = BacksteppingGains()
    out = BacksteppingController(QuadrotorParams(), gains).step(
        make_state(0, north_m=100.0, east_m=-100.0), HoldReference().sample(0.0)
    )
    assert (out.theta_bar_rad, out.phi_bar_rad) == (gains.max_tilt_rad, gains.max_tilt_rad)
    assert out.theta_d_rad == out.theta_bar_rad and out.signals == (0.0, 0.0, 0.0, 0.0)


# --------------------------------------------------------------------------- PID


def test_pid_preset_eq15_k2_75_is_px4s_scaled_by_the_first_tunings_bandwidth():
    """The first tuning, kept as a preset: bandwidth_scaled(px4_defaults(), 2.75) to 4 digits, without the
    gyro filter and the hover-thrust estimator, with a first-order D-term filter."""
    old = PidController.presets["eq15-k2.75"]
    want = dataclasses.replace(
        bandwidth_scaled(px4_defaults(), TUNED_BANDWIDTH_SCALE),
        gyro_cutoff_hz=0.0,
        use_hte=False,
        dgyro_butterworth=False,
    )
    for f in dataclasses.fields(PidGains):
        assert getattr(old, f.name) == pytest.approx(getattr(want, f.name), rel=1e-3), f.name


def test_pid_defaults_are_the_margin_tuning():
    """PidGains() is what docs/tune_pid_margins.py's inside-out tuning gives, to 4 digits, with PX4's
    filters (IMU_GYRO_CUTOFF 40 Hz, IMU_DGYRO_CUTOFF 30 Hz 2nd order, MPC_VELD_LP 5 Hz) and MPC_USE_HTE on."""
    pytest.importorskip("numpy")
    tuned, scales = _docs_module("tune_pid_margins").tune()
    assert scales == MARGIN_SCALES
    g = PidGains()
    for f in dataclasses.fields(PidGains):
        assert getattr(g, f.name) == pytest.approx(getattr(tuned, f.name), rel=5e-4), f.name
    assert (g.gyro_cutoff_hz, g.rate_deriv_lp_hz, g.vel_deriv_lp_hz) == (40.0, 30.0, 5.0)
    assert g.use_hte and g.dgyro_butterworth and PidController.presets["margins"] == g


@pytest.mark.parametrize("plant", ["ideal", "realistic"])
def test_pid_default_loops_keep_45_deg_and_6_db_where_the_first_tuning_did_not(plant):
    """Every loop of the default gains has >= 45 deg phase margin and >= 6 dB gain margin on the ideal and
    the realistic (25 ms motor lag) plant; the first tuning (k = 2.75) loses them on the realistic one
    (roll rate 39 deg, attitude 5.6 dB with PX4's filters; docs/controllers.md)."""
    t = _docs_module("tune_pid_margins")
    tau = t.PLANTS[plant]
    for name, loop in t.loops(PidGains(), tau).items():
        pm, gm = t.margins(loop)
        assert pm >= 45.0 and gm >= 6.0, (name, pm, gm)
    first = dataclasses.replace(PidController.presets["eq15-k2.75"], gyro_cutoff_hz=40.0)
    worst = min(t.margins(loop)[0] for loop in t.loops(first, tau).values())
    assert (worst < 45.0) == (plant == "realistic")


def test_px4_rate_gains_are_scaled_by_this_airframes_angular_acceleration_authority():
    """MC_ROLLRATE_P = 0.15 per rad/s of full torque; full torque l k_f w_max^2 = 2 N m on I_x = 0.012416 kg m^2."""
    g = px4_defaults(QuadrotorParams())
    assert g.rate_roll_p == pytest.approx(0.15 * 2.0 / 1.2416e-2, rel=1e-12)
    assert g.rate_yaw_p == pytest.approx(0.2 * 2.0 / 2.4832e-2, rel=1e-12)
    assert (g.pos_xy_p, g.vel_xy_p, g.vel_xy_i, g.vel_xy_d, g.att_roll_p) == (0.95, 1.8, 0.4, 0.2, 6.5)


@pytest.mark.parametrize("a_north", [0.5, 2.0, -1.0])
def test_pid_turns_an_acceleration_feed_forward_into_the_tilt_and_thrust_it_needs(a_north):
    """At rest on the reference with a_d = (a, 0, 0): theta_d = -atan(a / g) (nose down to go north) and,
    with PX4's decoupled tilt, U1 = m g / cos(theta_d)."""
    plant = QuadrotorParams()
    out = PidController(plant, PidGains()).step(make_state(0), Reference(0.0, 0.0, 0.0, 0.0, a_north_m_s2=a_north))
    theta = -math.atan(a_north / plant.g_m_s2)
    assert out.theta_d_rad == pytest.approx(theta, abs=1e-12) and out.phi_d_rad == pytest.approx(0.0, abs=1e-12)
    assert out.u1_n == pytest.approx(plant.mass_kg * plant.g_m_s2 / math.cos(theta), rel=1e-12)


@pytest.mark.parametrize(
    "axis, state, gain", [(0, {"roll_rad": 0.02}, "att_roll_p"), (1, {"pitch_rad": -0.03}, "att_pitch_p")]
)
def test_pid_attitude_error_gives_a_proportional_rate_setpoint_back_toward_level(axis, state, gain):
    """Level setpoint, small tilt e: rate setpoint = -K 2 sin(e/2) about that axis (AttitudeControl's law)."""
    g = PidGains()
    out = PidController(QuadrotorParams(), g).step(make_state(0, **state), HoldReference().sample(0.0))
    err = next(iter(state.values()))
    rates = out.signals[6:9]
    assert rates[axis] == pytest.approx(-getattr(g, gain) * 2.0 * math.sin(err / 2.0), rel=1e-9)
    assert abs(rates[1 - axis]) < 1e-12 and abs(rates[2]) < 1e-12


def test_pid_yaw_error_is_weighted_as_px4s_yaw_weight():
    """Pure yaw error d: rate_z = (K_yaw / w) 2 sin(w d / 2), about K_yaw d for small d."""
    g = PidGains()
    d = 0.1
    out = PidController(QuadrotorParams(), g).step(make_state(0), Reference(0.0, 0.0, 0.0, d))
    w = g.att_yaw_weight
    assert out.signals[8] == pytest.approx(g.att_yaw_p / w * 2.0 * math.sin(w * d / 2.0), rel=1e-9)


def test_pid_tilt_limit_caps_the_setpoint_but_not_the_raw_demand():
    g = PidGains()
    out = PidController(QuadrotorParams(), g).step(make_state(0, north_m=-20.0), HoldReference().sample(0.0))
    assert out.theta_d_rad == pytest.approx(-g.tilt_max_rad, rel=1e-12)  # nose down toward the target
    assert out.theta_bar_rad < -g.tilt_max_rad - 0.1


def _steps(ctl: PidController, state: VehicleState, n: int) -> list[ControlOutput]:
    ref = HoldReference().sample(0.0)
    return [ctl.step(state._replace(time_us=k * 2000), ref) for k in range(n)]


def test_pid_vertical_integrator_does_not_wind_while_the_thrust_is_at_its_maximum():
    """Sinking at 0.5 m/s: the z integrator winds up, unless the thrust is at MPC_THR_MAX (PX4's anti-windup)."""
    sinking = make_state(0, v_down_m_s=0.5)
    free = _steps(PidController(QuadrotorParams(), PidGains()), sinking, 50)
    weak = _steps(PidController(QuadrotorParams(), PidGains(thrust_max_frac=0.45)), sinking, 50)
    assert free[-1].signals[11] < -0.1  # vel_int_down: more upward acceleration asked for
    assert weak[-1].u1_n == pytest.approx(0.45 * 40.0, rel=1e-12)  # saturated at the maximum
    assert all(o.signals[11] == 0.0 for o in weak)


def test_pid_rate_integrator_does_not_wind_into_allocation_saturation():
    """Rolled left: a small error winds the roll-rate integrator up; one beyond the motors' torque, which
    the allocation clips, does not wind it at all (RateControl::updateIntegral's saturation flags)."""
    small = _steps(PidController(QuadrotorParams(), PidGains()), make_state(0, roll_rad=-0.02), 30)
    large = _steps(PidController(QuadrotorParams(), PidGains()), make_state(0, roll_rad=-1.0), 30)
    assert not any(o.allocation_clipped for o in small) and all(o.allocation_clipped for o in large)
    assert small[-1].signals[12] > 0.1  # rate_int_x, rad/s^2
    assert all(o.signals[12] == 0.0 for o in large)


@pytest.mark.parametrize("kind", ["pid", "cf-backstepping"])
def test_a_repeated_state_does_not_advance_integrators_or_filters(kind):
    ctl = build_controller(kind, QuadrotorParams())
    ref = HoldReference().sample(0.0)
    s0, s1 = make_state(0, north_m=0.2, v_east_m_s=0.1), make_state(2000, north_m=0.2, v_east_m_s=0.2)
    ctl.step(s0, ref)
    a = ctl.step(s1, ref)
    assert ctl.step(s1, ref) == a == ctl.step(s1, ref)
    assert ctl.step(s0, ref) != a  # an older state is answered, but not integrated either
    assert ctl.step(s1, ref) == a
