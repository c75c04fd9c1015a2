"""Choosing a controller: [controller] in scenarios, --controller, controllers that fail, gains as parameters.

The in-process and pure-vehicle tests here are fast; the two-process and
`dscquad fly` ones are marked slow.  Faulty controllers are loaded by file
(tests/faulty_controllers.py), as a user's would be.
"""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from vehicle_helpers import Bench

from autopilot.control.backstepping import BacksteppingController, BacksteppingGains
from autopilot.control.dsc import DscController, DscGains
from autopilot.control.pid import PidController, PidGains
from autopilot.control.registry import ControllerStepError, StepFailure, checked_step, label
from autopilot.trajectory import Limits, Trajectory
from autopilot.vehicle import StatusText, Vehicle
from autopilot.vehicle.gain_params import gain_params, prefix_for
from autopilot.vehicle.param_registry import RESERVED_NAMES, SPECS, ParamRangeError, VehicleParams
from autopilot.waypoint_reference import TimedWaypoint, WaypointTrajectory
from dscquad.parameters import ParamError
from dscquad.types import RunOutcome
from dscquad.vehicle_types import FlightMode, Severity
from missions import build
from missions.controller_choice import ControllerChoiceError
from missions.runner import run_in_process
from missions.scenario import Scenario, ScenarioError, builtin_names, load_scenario, parse, with_controller
from missions.sweep.batch import batch_key
from missions.sweep.spec import loads_spec

ROOT = Path(__file__).resolve().parent.parent
TESTS = Path(__file__).resolve().parent
FAULTY = f"python:{TESTS / 'faulty_controllers.py'}"
NOT_FITTING = f"python:{TESTS / 'controller_examples.py'}"
MINE = f"python:{ROOT / 'examples' / 'my_controller.py'}:MyController"


def _doc(extra: str) -> dict[str, Any]:
    head = '[scenario]\nname = "t"\nduration_s = 1.0\n[reference]\nkind = "hold"\ndown_m = -1.0\n'
    return tomllib.loads(head + extra)


def short(kind: str | None = None, seconds: float = 1.0, scenario: str = "nominal") -> Scenario:
    sc = with_controller(load_scenario(scenario), kind)
    return dataclasses.replace(sc, run=dataclasses.replace(sc.run, duration_s=seconds))


# ----------------------------------------------------------------------------- [controller] in scenarios


@pytest.mark.parametrize("name", builtin_names())
def test_a_scenario_without_controller_section_is_flown_by_dsc_with_its_gains(name: str) -> None:
    sc = load_scenario(name)
    assert sc.controller.kind == "dsc" and sc.controller.gains_table is None
    ctl = build.controller(sc)
    assert type(ctl) is DscController and ctl.gains == sc.gains and ctl.model == sc.nominal


@pytest.mark.parametrize(
    "extra, cls, check",
    [
        (
            '[controller]\nkind = "pid"\n[controller.gains]\npos_xy_p = 2.0\n',
            PidController,
            lambda g: g == dataclasses.replace(PidGains(), pos_xy_p=2.0),
        ),
        ('[controller]\nkind = "backstepping"\n', BacksteppingController, lambda g: g == BacksteppingGains()),
        (
            '[controller]\nkind = "dsc"\n[controller.gains]\ntau_theta_s = 0.2\n',
            DscController,
            lambda g: g.tau_theta_s == 0.2 and g.tau_phi_s == 0.1,
        ),
        ('[controller]\nkind = "dsc"\n', DscController, lambda g: g == DscGains()),
        ("[gains]\ntau_phi_s = 0.3\n", DscController, lambda g: g.tau_phi_s == 0.3),
        (
            '[controller]\nkind = "backstepping"\npreset = "eq16"\n[controller.gains.y]\nlam = 2.5\n',
            BacksteppingController,
            lambda g: g.x == DscGains().x and g.y == dataclasses.replace(DscGains().y, lam=2.5),
        ),
    ],  # fmt: skip
    ids=[
        "pid-with-gains",
        "backstepping-defaults",
        "dsc-gains-in-controller-section",
        "dsc-explicit",
        "gains-only",
        "backstepping-preset-with-a-key-over-it",
    ],  # fmt: skip
)
def test_the_controller_section_chooses_the_class_and_its_gains(
    extra: str, cls: type, check: Callable[[Any], bool]
) -> None:
    sc = parse(_doc(extra), "t.toml")
    ctl = build.controller(sc)
    assert type(ctl) is cls
    assert check(ctl.gains)


def test_a_file_kind_in_a_scenario_is_relative_to_the_scenario_file() -> None:
    sc = load_scenario(ROOT / "examples" / "scenarios" / "my-controller.toml")
    assert sc.controller.kind == MINE
    ctl = build.controller(sc)
    assert type(ctl).__name__ == "MyController" and ctl.gains.pos_p == 4.0


@pytest.mark.parametrize(
    "extra, says",
    [
        ('[controller]\nkind = "lqr"\n', "[controller] kind: controller 'lqr': unknown kind"),
        (f'[controller]\nkind = "{NOT_FITTING}:NoStep"\n', "missing method step(self, state, ref)"),
        (f'[controller]\nkind = "{NOT_FITTING}:GainsNotFrozen"\n', "is a dataclass but not frozen=True"),
        ('[controller]\nkind = "python:no_such_module_here:X"\n', "cannot import module 'no_such_module_here'"),
        (
            '[controller]\nkind = "pid"\n[controller.gains]\npos_xy_pp = 1.0\n',
            "[controller.gains]: unknown key 'pos_xy_pp'",
        ),
        ('[controller]\nkind = "pid"\n[controller.gains]\npos_xy_p = -1.0\n', "pos_xy_p = -1.0"),
        (
            '[controller]\nkind = "dsc"\n[controller.gains]\ntau_phi_s = 0.2\n[gains]\ntau_phi_s = 0.3\n',
            "the DSC gains are given twice",
        ),
        ('[controller]\nkind = "pid"\nfoo = 1\n', "[controller]: unknown key 'foo'"),
        ("[controller]\nkind = 3\n", "[controller] kind: expected a string"),
        (
            '[controller]\nkind = "backstepping"\npreset = "fast"\n',
            "[controller] preset: 'fast' is not a preset of 'backstepping'; expected one of ['dsc-bandwidth', 'eq16']",
        ),
    ],  # fmt: skip
)
def test_a_controller_section_that_cannot_be_used_is_refused_naming_what_is_wrong(extra: str, says: str) -> None:
    with pytest.raises(ScenarioError) as err:
        parse(_doc(extra), "t.toml")
    assert str(err.value).startswith("t.toml: ") and says in str(err.value)


def test_with_controller_keeps_the_gains_of_the_same_kind_and_records_the_override() -> None:
    sc = parse(_doc('[controller]\nkind = "pid"\n[controller.gains]\npos_xy_p = 2.0\n'), "t.toml")
    assert with_controller(sc, "pid") is sc and with_controller(sc, None) is sc
    dsc = with_controller(sc, "dsc")
    assert build.controller(dsc).gains == sc.gains  # DSC flies the scenario's [gains]
    assert dsc.raw["controller"] == {"kind": "dsc"} and "controller" in sc.raw
    assert build.controller(with_controller(load_scenario("nominal"), "pid")).gains == PidGains()
    with pytest.raises(ControllerChoiceError, match=r"--controller: controller .*missing method step"):
        with_controller(sc, f"{NOT_FITTING}:NoStep")


# ----------------------------------------------------------------------------- command lines


@pytest.mark.parametrize(
    "argv",
    [
        ["run", "nominal", "--in-process", "--out", "{tmp}"],
        ["run", "nominal", "--out", "{tmp}"],
        ["autopilot", "nominal"],
        ["replay", "nominal", "--out", "{tmp}", "--quiet"],
        ["sweep", "ci-small", "--dry-run"],
        ["fly", "--duration", "1"],
        ["fly", "--in-process", "--duration", "1"],
        ["compare", "nominal", "--out", "{tmp}"],
    ],
    ids=lambda a: "-".join(x for x in a if not x.startswith(("{", "-")))[:30],
)
def test_a_controller_class_that_does_not_fit_is_a_one_line_error_with_exit_code_2(
    argv: list[str], tmp_path: Path
) -> None:
    args = [a.replace("{tmp}", str(tmp_path / "out")) for a in argv]
    proc = subprocess.run(
        [sys.executable, "-m", "missions.cli", *args, "--controller", f"{NOT_FITTING}:StepWrongArity"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "StepWrongArity" in lines[0] and "cannot be called as step(self, state, ref)" in lines[0]


def test_run_flies_the_chosen_controller_in_process(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "missions.cli", "run", "nominal", "--in-process", "--out", str(tmp_path),
         "--controller", "pid"],
        capture_output=True, text=True, timeout=120, cwd=ROOT,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "max |e|" in proc.stdout


# ----------------------------------------------------------------------------- a controller that fails


@pytest.mark.parametrize(
    "cls, says",
    [("RaisesAt", "raised: ZeroDivisionError"), ("NanAt", "non_finite_command: omega_2_rad_s = nan")],
)
def test_a_controller_that_raises_or_answers_nan_ends_the_in_process_run_failed_keeping_the_log(
    cls: str, says: str
) -> None:
    rec = run_in_process(load_scenario("nominal"), controller=f"{FAULTY}:{cls}")
    assert rec.outcome is RunOutcome.FAILED
    assert f"controller 'python:faulty_controllers.py:{cls}'" in rec.detail and says in rec.detail
    assert "t = 0.500000 s" in rec.detail
    assert rec.table.shape[0] == 250 and np.isfinite(rec.table).all()  # every step before the fault


def test_a_controller_slower_than_the_step_ends_the_in_process_run_when_it_has_a_budget() -> None:
    sc = short(f"{FAULTY}:SlowFrom", 1.0)
    assert run_in_process(sc).outcome is RunOutcome.COMPLETED  # no budget: slow is allowed
    rec = run_in_process(sc, step_budget_s=0.002)
    assert rec.outcome is RunOutcome.FAILED
    assert "slow-from" not in rec.detail and "SlowFrom" in rec.detail
    assert "10 control steps in a row took longer than the 2 ms step" in rec.detail and "(real time)" in rec.detail
    # The tenth slow step in a row ends it.  A loaded machine may also overrun a fast step just before step 250
    # (which joins the row) or anywhere earlier (which adds to the count): the bounds allow that, no more.
    assert 250 <= rec.table.shape[0] <= 250 + 9
    assert rec.extra["controller_timing"]["ctl_overruns"] >= 10


def test_a_builtin_controller_that_answers_nan_is_caught_too() -> None:
    ctl = build.controller(load_scenario("nominal"))
    step = checked_step(ctl, "dsc")
    state = load_scenario("nominal").initial.to_state()._replace(roll_rad=math.nan)
    with pytest.raises(ControllerStepError) as err:
        step(state, load_scenario("nominal").reference.sample(0.0))
    assert err.value.failure is StepFailure.NON_FINITE_COMMAND and err.value.controller == "dsc"


def _vehicle_bench(kind: str) -> Bench:
    b = Bench.__new__(Bench)
    sc = with_controller(load_scenario("nominal"), kind)
    from sitl.simulator import Simulator

    b.sim = Simulator(sc.plant, sc.run.dt_s, sc.initial.to_state(), sc.wind, sc.noise, ground_down_m=0.0)
    b.vehicle = build.vehicle(sc)
    b.events, b.refs = [], []
    b.step()
    return b


def _critical(b: Bench) -> list[str]:
    return [e.text for e in b.events if isinstance(e, StatusText) and e.severity is Severity.CRITICAL]


@pytest.mark.parametrize("cls", ["RaisesAt", "NanAt"])
def test_a_vehicle_whose_controller_fails_terminates_the_flight_and_says_why(cls: str) -> None:
    b = _vehicle_bench(f"{FAULTY}:{cls}")
    v = b.vehicle
    v.params.set("FAULTY_FAIL_AT", 3.0)  # fly for a second first
    assert v.arm().ok and v.takeoff().ok
    b.run(2.0)
    assert not v.landed and v.armed
    assert b.run(2.0, lambda: not v.armed)
    texts = _critical(b)
    assert len(texts) == 1 and f"python:faulty_controllers.py:{cls}" in texts[0] and "flight termination" in texts[0]
    b.step()
    assert b.vehicle.last_output is not None and b.vehicle.last_output.command.speeds() == (0.0, 0.0, 0.0, 0.0)
    assert not v.arm().ok and "failed" in v.arm().reason
    assert any("controller" in r and "failed" in r for r in v.prearm_failures())


def test_a_vehicle_told_of_an_overrun_terminates_the_flight() -> None:
    b = _vehicle_bench("pid")
    v = b.vehicle
    assert v.arm().ok and v.takeoff().ok
    b.run(2.0)
    v.controller_overrun("10 control steps in a row took longer than the 2 ms step (the last 5 ms)")
    b.step()
    assert not v.armed and "controller 'pid': 10 control steps" in _critical(b)[0]


def test_a_vehicle_flown_by_backstepping_warns_that_offboard_setpoints_have_no_jerk() -> None:
    from dscquad.vehicle_types import OffboardSetpoint

    b = _vehicle_bench("backstepping")
    v = b.vehicle
    assert v.arm().ok and v.takeoff().ok
    b.run(4.0)
    sp = OffboardSetpoint(north_m=0.5, east_m=0.0, down_m=-2.5, yaw_rad=0.0)
    v.offboard_setpoint(sp)
    b.step()
    assert v.set_mode(FlightMode.OFFBOARD).ok
    for _ in range(20):
        v.offboard_setpoint(sp)
        b.step()
    assert any("no jerk or snap: backstepping" in t for t in b.texts())


# ----------------------------------------------------------------------------- every controller is a vehicle


@pytest.mark.parametrize("kind", ["dsc", "backstepping", "pid", MINE])
def test_every_controller_flies_the_vehicle_up_across_and_down(kind: str) -> None:
    b = _vehicle_bench(kind)
    v = b.vehicle
    assert v.arm().ok and v.takeoff().ok
    assert b.run(15.0, lambda: v.landed_state.name == "IN_AIR" and v.trajectory_finished())
    assert v.reposition(4.0, 2.0, -3.0).ok
    assert b.run(20.0, lambda: v.trajectory_finished())
    b.run(2.0)
    assert math.dist((b.truth.north_m, b.truth.east_m, b.truth.down_m), (4.0, 2.0, -3.0)) < 0.05
    assert v.land().ok
    assert b.run(30.0, lambda: not v.armed)
    assert b.truth.down_m == 0.0 and not _critical(b)


def test_the_dsc_vehicle_has_the_parameters_it_always_had() -> None:
    axes = ("X", "Y", "Z", "ROLL", "PITCH", "YAW")
    old = [f"DSC_{a}_{g}" for a in axes for g in ("LAM", "ETA1", "ETA2", "C")]
    old += ["DSC_TAU_THETA", "DSC_TAU_PHI", "DSC_MAX_TILT"]
    assert [s.name for s in SPECS[: len(old)]] == old
    assert VehicleParams().names() == VehicleParams.names() == [s.name for s in SPECS]
    assert SPECS[0].doc == "x axis: sliding surface slope lambda (eq. 3)" and SPECS[0].unit == "1/s"


def test_pid_gains_are_vehicle_parameters_with_their_px4_names_units_and_ranges() -> None:
    p = VehicleParams(None, PidGains(), prefix=prefix_for(PidController))
    names = p.gain_names
    assert {"MPC_XY_P", "MPC_XY_VEL_P_ACC", "MC_ROLLRATE_P", "MC_RR_INT_LIM", "IMU_DGYRO_CUTOFF"} <= set(names)
    assert "MPC_ACC_DECOUPLE" in names and p.spec("MPC_ACC_DECOUPLE").integer
    # The flight parameter MPC_XY_VEL_MAX keeps its name; the PID's own horizontal speed limit gets its prefix.
    assert "PID_VEL_XY_MAX" in names and p["MPC_XY_VEL_MAX"] == 5.0 and p["PID_VEL_XY_MAX"] == 12.0
    s = p.spec("MC_ROLLRATE_P")
    assert (s.unit, s.lo, s.hi, s.default) == ("1/s", 0.0, 2000.0, PidGains().rate_roll_p)
    assert all(len(n) <= 16 for n in p.names()) and len(set(p.names())) == len(p)
    assert not set(names) & set(RESERVED_NAMES)


@pytest.mark.parametrize(
    "gains, prefix, first",
    [(BacksteppingGains(), "BS", "BS_X_LAM"), (DscGains(), "DSC", "DSC_X_LAM")],
)
def test_gain_parameters_follow_the_gains_dataclass(gains: Any, prefix: str, first: str) -> None:
    gains_type: type = type(gains)
    gps = gain_params(gains_type, prefix, RESERVED_NAMES)
    assert gps[0].name == first and gps[-1].name == f"{prefix}_MAX_TILT"
    x = gains.x  # eq. 16's for DSC; scaled to DSC's bandwidth for backstepping (docs/controllers.md)
    assert [g.default for g in gps[:4]] == [x.lam, x.eta1, x.eta2, x.c]


def test_a_gain_set_from_a_ground_station_reaches_the_controller_on_the_next_step() -> None:
    b = _vehicle_bench("pid")
    v = b.vehicle
    assert v.params.set("MC_ROLLRATE_P", 50.0) == 50.0
    assert v.params.set("MPC_ACC_DECOUPLE", 0) == 0.0
    b.step()
    assert v.controller.gains.rate_roll_p == 50.0 and v.controller.gains.acc_decouple is False
    with pytest.raises(ParamRangeError, match="out of range"):
        v.params.set("MC_ROLLRATE_P", -1.0)
    with pytest.raises(ParamRangeError, match="whole number"):
        v.params.set("MPC_ACC_DECOUPLE", 0.5)
    mine = _vehicle_bench(MINE).vehicle
    assert mine.params.gain_names == ["MY_PD_POS_P", "MY_PD_POS_D", "MY_PD_ATT_P", "MY_PD_ATT_D"]
    mine.params.set("MY_PD_POS_P", 3.0)
    assert mine.params.gains.pos_p == 3.0


def test_the_old_vehicle_signature_still_builds_the_dsc_cascade() -> None:
    sc = load_scenario("nominal")
    v = Vehicle(sc.nominal, sc.gains)
    assert type(v.controller) is DscController and v.params.names() == VehicleParams.names()


# ----------------------------------------------------------------------------- references and sweeps


def test_the_vehicle_legs_give_their_jerk_exactly() -> None:
    tr = Trajectory(0.0, (0.0, 0.0, 0.0), 0.0)
    tr.go_to(0.0, (5.0, 3.0, -2.0), Limits())
    h = 1e-5
    for t in np.linspace(0.05, 6.0, 40):
        fd = (tr.sample(t + h).a_north_m_s2 - tr.sample(t - h).a_north_m_s2) / (2 * h)
        j = tr.sample(t)
        if abs(fd - j.j_north_m_s3) > 1e-3:  # a switching instant inside [t - h, t + h]
            continue
        assert j.snap_north_m_s4 == 0.0
    assert max(abs(tr.sample(t).j_north_m_s3) for t in np.linspace(0, 6, 200)) > 1.0


def test_the_waypoint_reference_gives_jerk_and_snap_of_its_quintics() -> None:
    w = WaypointTrajectory([TimedWaypoint(0, 0, 0, 0), TimedWaypoint(3, 1, 2, -1), TimedWaypoint(6, 0, 0, -1)])
    h = 1e-5
    for t in (0.5, 1.7, 2.9, 4.0, 5.5):
        r, rp, rm = w.sample(t), w.sample(t + h), w.sample(t - h)
        for a in ("north", "east", "down"):
            acc = (getattr(rp, f"a_{a}_m_s2") - getattr(rm, f"a_{a}_m_s2")) / (2 * h)
            jerk = (getattr(rp, f"j_{a}_m_s3") - getattr(rm, f"j_{a}_m_s3")) / (2 * h)
            assert getattr(r, f"j_{a}_m_s3") == pytest.approx(acc, abs=1e-6)
            assert getattr(r, f"snap_{a}_m_s4") == pytest.approx(jerk, abs=1e-5)


_SPEC = """
[sweep]
name = "t"
base = "nominal"
[fixed]
scenario.duration_s = 0.5
[[axis]]
param = "plant.mass_scale"
values = [1.0, 1.2]
"""


def test_a_sweep_flown_by_another_controller_has_other_run_ids_and_never_joins_a_batch() -> None:
    dsc, pid = loads_spec(_SPEC), loads_spec(_SPEC, controller="pid")
    assert pid.base.controller.kind == "pid" and all(t.scenario.controller.kind == "pid" for t in pid.runs)
    assert {t.run_id for t in dsc.runs}.isdisjoint({t.run_id for t in pid.runs})
    assert all(batch_key(t) is not None for t in dsc.runs) and all(batch_key(t) is None for t in pid.runs)
    assert [t.run_id for t in loads_spec(_SPEC, controller="dsc").runs] == [t.run_id for t in dsc.runs]


def test_a_sweep_of_dsc_gains_is_refused_for_another_controller() -> None:
    text = _SPEC.replace('param = "plant.mass_scale"', 'param = "gains.tau_s"').replace("1.0, 1.2", "0.1, 0.2")
    loads_spec(text)
    with pytest.raises(ParamError, match=r"'gains.tau_s' varies the DSC gains .* flown by 'backstepping'"):
        loads_spec(text, controller="backstepping")


def test_the_label_of_a_file_kind_is_its_file_name() -> None:
    assert label(MINE) == "python:my_controller.py:MyController"


def test_the_step_timer_counts_overruns_in_a_row_and_folds_a_long_flight(monkeypatch: pytest.MonkeyPatch) -> None:
    import dscquad.step_timer as st

    t = st.StepTimer(budget_s=0.001)
    calls = [2_000_000] * (st.OVERRUNS_TO_FAIL - 1) + [10] + [2_000_000] * (st.OVERRUNS_TO_FAIL - 1)
    assert not any(t.add(x) for x in calls)  # a fast call in between resets the count
    assert t.add(2_000_000) and t.overruns == 2 * st.OVERRUNS_TO_FAIL - 1
    monkeypatch.setattr(st, "MAX_SAMPLES", 4)
    u = st.StepTimer()
    for x in (1, 2, 3, 4, 5, 6):
        assert not u.add(x * 1000)
    s = u.stats()
    assert (s["ctl_steps_timed"], s["ctl_step_mean_ns"], s["ctl_step_max_ns"], s["ctl_budget_ns"]) == (6, 3500, 6000, 0)
    assert s["ctl_step_median_ns"] == 6000 and len(u.samples) == 2  # of the calls since the fold


def test_the_in_process_vehicle_loop_fails_safe_when_its_controller_is_slower_than_real_time() -> None:
    from vehicle_helpers import free_udp_port

    from missions.vehicle_loop import VehicleLoop

    sc = with_controller(load_scenario("nominal"), f"{FAULTY}:SlowFrom")
    loop = VehicleLoop(
        sc, step_budget_s=0.002, gcs_port=free_udp_port(), api_port=free_udp_port(), gcs_local_port=0, api_local_port=0
    )
    try:
        v = loop.vehicle
        loop.step()
        v.params.set("FAULTY_FAIL_AT", 0.0)
        v.params.set("FAULTY_SLOW", 0.003)
        assert v.arm().ok and v.takeoff().ok
        for _ in range(30):
            loop.step()
        assert not v.armed and "took longer than the 2 ms step" in v.controller_failure
        assert "SlowFrom" in v.controller_failure  # the endpoint sent it as STATUSTEXT (tested over MAVLink)
    finally:
        loop.stop()


def test_replay_with_another_controller_says_so_in_its_report(tmp_path: Path) -> None:
    from missions.replay.flights import in_process_transport, replay

    report = replay(["nominal"], tmp_path, in_process_transport(), progress=False, controller="pid")
    sc = report.runs[0].scenario
    assert report.runs[0].ok and sc is not None and type(build.controller(sc)) is PidController
    assert "Controller: every scenario flown by `pid`" in (tmp_path / "report.md").read_text()
