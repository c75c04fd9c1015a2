"""The Vehicle on its own: arming, modes, takeoff, land, missions, offboard, failsafes, parameters."""

from __future__ import annotations

import math

import pytest
from vehicle_helpers import Bench

from autopilot.vehicle import CurrentItem, ItemReached, Vehicle
from autopilot.vehicle.param_registry import ParamRangeError, UnknownParamError, VehicleParams
from dscquad.mission_items import (
    ChangeSpeed,
    Delay,
    Land,
    LoiterTime,
    Mission,
    ReturnToLaunch,
    SpeedKind,
    Takeoff,
    Waypoint,
)
from dscquad.vehicle_types import FlightMode, LandedState, OffboardSetpoint, Result
from missions.scenario import load_scenario


def flying(b: Bench, alt: float = 2.5) -> None:
    assert b.vehicle.arm().ok
    assert b.vehicle.takeoff().ok
    assert b.run(15, lambda: b.vehicle.mode is FlightMode.HOLD)
    assert abs(-b.truth.down_m - alt) < 0.3


def test_no_state_no_arming() -> None:
    sc = load_scenario("nominal")
    v = Vehicle(sc.nominal, sc.gains)
    r = v.arm()
    assert r.result is Result.DENIED and "no state telemetry" in r.reason
    assert v.prearm_failures() == ["no state telemetry"]


def test_disarmed_motors_stopped_armed_on_ground_idles() -> None:
    b = Bench()
    _, out = b.vehicle.control(b.sim.observe())
    assert out.command.speeds() == (0.0, 0.0, 0.0, 0.0)
    assert b.vehicle.landed_state is LandedState.ON_GROUND
    assert b.vehicle.arm().ok
    _, out = b.vehicle.control(b.sim.observe())
    w = b.vehicle.params.nominal.omega_min_rad_s
    assert out.command.speeds() == (w, w, w, w)


def test_prearm_checks_give_reasons() -> None:
    b = Bench()
    v = b.vehicle
    assert v.set_mode(FlightMode.LAND).ok
    r = v.arm()
    assert r.result is Result.DENIED and "Land mode does not allow arming" in r.reason
    assert v.set_mode(FlightMode.HOLD).ok
    r = v.set_mode(FlightMode.MISSION)
    assert r.result is Result.DENIED and "no mission" in r.reason
    r = v.set_mode(FlightMode.OFFBOARD)
    assert r.result is Result.DENIED and "not streaming" in r.reason
    assert v.arm().ok
    assert v.arm().ok  # already armed: accepted


def test_force_arm_skips_checks() -> None:
    b = Bench()
    b.vehicle.set_mode(FlightMode.LAND)
    assert not b.vehicle.arm().ok
    assert b.vehicle.arm(force=True).ok


def test_takeoff_reaches_parameter_altitude_then_holds() -> None:
    b = Bench()
    flying(b)
    assert b.vehicle.landed_state is LandedState.IN_AIR
    assert "Takeoff detected" in b.texts()
    r = b.vehicle.disarm()
    assert r.result is Result.DENIED and "not landed" in r.reason


def test_takeoff_altitude_from_parameter_and_explicit() -> None:
    b = Bench()
    b.vehicle.params.set("MIS_TAKEOFF_ALT", 4.0)
    flying(b, 4.0)
    assert b.vehicle.takeoff(-6.0).ok  # already flying: climbs to the new altitude
    assert b.run(15, lambda: b.vehicle.mode is FlightMode.HOLD)
    assert abs(-b.truth.down_m - 6.0) < 0.3


def test_takeoff_too_low_denied() -> None:
    b = Bench()
    r = b.vehicle.takeoff(-0.2)
    assert r.result is Result.DENIED and "0.5 m" in r.reason


def test_takeoff_while_disarmed_waits_for_arming() -> None:
    b = Bench()
    assert b.vehicle.takeoff().ok
    assert b.vehicle.mode is FlightMode.TAKEOFF
    b.run(1.0)
    assert b.truth.down_m == 0.0
    assert b.vehicle.arm().ok
    assert b.run(15, lambda: b.vehicle.mode is FlightMode.HOLD)
    assert abs(-b.truth.down_m - 2.5) < 0.3


def test_land_ends_landed_then_auto_disarms() -> None:
    b = Bench()
    flying(b)
    assert b.vehicle.land().ok
    assert b.run(5, lambda: b.vehicle.landed_state is LandedState.LANDING)
    assert b.run(20, lambda: b.vehicle.landed)
    assert b.truth.down_m == 0.0
    assert b.vehicle.landed_state is LandedState.ON_GROUND
    assert b.vehicle.armed
    assert b.run(b.vehicle.params["COM_DISARM_LAND"] + 0.5, lambda: not b.vehicle.armed)
    assert "Landing detected" in b.texts()
    assert any("auto disarm" in t for t in b.texts())
    _, out = b.vehicle.control(b.sim.observe())
    assert out.command.speeds() == (0.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("selected", [FlightMode.HOLD, FlightMode.POSITION])
def test_explicit_disarm_after_landing_returns_to_the_selected_mode_and_arms_again(selected: FlightMode) -> None:
    """PX4's UserModeIntention: any disarm goes back to the last user-selected armable mode (not Land)."""
    b = Bench()
    b.vehicle.params.set("COM_DISARM_LAND", -1.0)  # never by itself: the user disarms
    assert b.vehicle.set_mode(selected).ok
    for _ in range(2):  # fly twice
        flying(b)
        assert b.vehicle.land().ok
        assert b.run(20, lambda: b.vehicle.landed)
        assert b.vehicle.mode is FlightMode.LAND and b.vehicle.armed
        assert b.vehicle.disarm().ok
        assert b.vehicle.mode is selected
        assert b.vehicle.prearm_failures() == []


def test_disarm_never_returns_to_takeoff_land_or_return() -> None:
    b = Bench()
    assert b.vehicle.set_mode(FlightMode.POSITION).ok
    flying(b)  # a takeoff is not a mode to come back to
    assert b.vehicle.return_to_launch().ok
    assert b.run(40, lambda: not b.vehicle.armed)  # lands at home and disarms by itself
    assert b.vehicle.mode is FlightMode.POSITION


def test_auto_disarm_without_takeoff() -> None:
    b = Bench()
    b.vehicle.params.set("COM_DISARM_PRFLT", 1.0)
    assert b.vehicle.arm().ok
    assert b.run(1.5, lambda: not b.vehicle.armed)
    assert any("no takeoff" in t for t in b.texts())


def test_mission_reached_events_in_order() -> None:
    b = Bench()
    items = (
        Waypoint(3.0, 0.0, -3.0),
        ChangeSpeed(1.0, SpeedKind.GROUND),
        Waypoint(3.0, 3.0, -3.0, hold_s=0.5),
        LoiterTime(0.5),
        Delay(0.2),
        Land(),
    )
    assert b.vehicle.set_mission(Mission(items)).ok
    assert b.vehicle.set_mode(FlightMode.MISSION).ok
    assert b.vehicle.arm().ok  # armed on the ground in Mission: takes off first
    assert b.run(60, lambda: not b.vehicle.armed)
    reached = [e.seq for e in b.events if isinstance(e, ItemReached)]
    assert reached == [0, 1, 2, 3, 4, 5]
    current = [e.seq for e in b.events if isinstance(e, CurrentItem)]
    assert current[-5:] == [1, 2, 3, 4, 5]
    assert b.vehicle.mission_finished
    assert abs(b.truth.north_m - 3.0) < 0.5 and abs(b.truth.east_m - 3.0) < 0.5
    assert b.truth.down_m == 0.0


def test_mission_takeoff_item_and_return() -> None:
    b = Bench()
    items = (Takeoff(-2.0), Waypoint(4.0, 0.0, -2.0), ReturnToLaunch())
    b.vehicle.set_mission(Mission(items))
    assert b.vehicle.arm().ok
    assert b.vehicle.start_mission().ok
    assert b.run(80, lambda: not b.vehicle.armed)
    assert [e.seq for e in b.events if isinstance(e, ItemReached)] == [0, 1, 2]
    assert math.hypot(b.truth.north_m, b.truth.east_m) < 0.5


def test_return_to_launch_climbs_flies_home_and_lands() -> None:
    b = Bench()
    flying(b)
    assert b.vehicle.reposition(5.0, 5.0, math.nan).ok
    assert b.run(20, lambda: b.vehicle.trajectory_finished())
    assert b.vehicle.return_to_launch().ok
    top = 0.0
    for _ in range(60 * 500):
        b.step()
        top = max(top, -b.truth.down_m)
        if not b.vehicle.armed:
            break
    assert not b.vehicle.armed
    assert top >= b.vehicle.params["RTL_RETURN_ALT"] - 0.3
    assert math.hypot(b.truth.north_m, b.truth.east_m) < 0.5


def test_reposition_needs_flight_and_change_speed_bounds() -> None:
    b = Bench()
    assert b.vehicle.reposition(1.0, 1.0, -2.0).result is Result.DENIED
    flying(b)
    assert b.vehicle.change_speed(SpeedKind.GROUND, 50.0).result is Result.DENIED
    assert b.vehicle.change_speed(SpeedKind.GROUND, 1.0).ok
    assert b.vehicle.reposition(4.0, 0.0, -3.0).ok
    top = 0.0
    for _ in range(15 * 500):
        b.step()
        top = max(top, math.hypot(b.refs[-1][1].v_north_m_s, b.refs[-1][1].v_east_m_s))
    assert top <= 1.0 + 1e-6
    assert abs(b.truth.north_m - 4.0) < 0.2 and abs(b.truth.down_m + 3.0) < 0.2


def test_offboard_needs_stream_follows_and_falls_back_to_hold() -> None:
    b = Bench()
    flying(b)
    assert b.vehicle.set_mode(FlightMode.OFFBOARD).result is Result.DENIED
    sp = OffboardSetpoint(north_m=1.0, east_m=-1.0, down_m=-3.0, yaw_rad=0.3)
    for _ in range(5 * 500):
        if b.sim.steps % 25 == 0:
            b.vehicle.offboard_setpoint(sp)
            if b.vehicle.mode is not FlightMode.OFFBOARD:
                assert b.vehicle.set_mode(FlightMode.OFFBOARD).ok
        b.step()
    s = b.truth
    assert abs(s.north_m - 1.0) < 0.15 and abs(s.east_m + 1.0) < 0.15 and abs(s.down_m + 3.0) < 0.15
    assert abs(s.yaw_rad - 0.3) < 0.05
    # Setpoints stop: after COM_OF_LOSS_T the vehicle holds.
    assert b.run(b.vehicle.params["COM_OF_LOSS_T"] + 0.2, lambda: b.vehicle.mode is FlightMode.HOLD)
    assert any("offboard" in t.lower() for t in b.texts())


def test_offboard_velocity_setpoints_integrate() -> None:
    b = Bench()
    flying(b)
    sp = OffboardSetpoint(v_north_m_s=0.5, v_east_m_s=0.0, v_down_m_s=0.0, yaw_rate_rad_s=0.0)
    b.vehicle.offboard_setpoint(sp)
    assert b.vehicle.set_mode(FlightMode.OFFBOARD).ok
    n0 = b.truth.north_m
    for _ in range(4 * 500):
        if b.sim.steps % 25 == 0:
            b.vehicle.offboard_setpoint(sp)
        b.step()
    assert 1.6 < b.truth.north_m - n0 < 2.3
    assert abs(b.truth.down_m + 2.5) < 0.2


def test_state_telemetry_gap_lands() -> None:
    b = Bench()
    flying(b)
    s = b.sim.observe()
    later = s._replace(time_us=s.time_us + 2_000_000)
    b.vehicle.control(later)
    assert b.vehicle.mode is FlightMode.LAND
    assert b.vehicle.failsafe


def test_datalink_loss_action() -> None:
    b = Bench()
    flying(b)
    b.vehicle.params.set("NAV_DLL_ACT", 2)
    b.vehicle.datalink_lost()
    assert b.vehicle.mode is FlightMode.RETURN


def test_param_ranges_and_effect_next_step() -> None:
    b = Bench()
    p = b.vehicle.params
    assert len(p) == len(VehicleParams.names()) > 40
    assert all(len(n) <= 16 for n in p.names())
    with pytest.raises(ParamRangeError):
        p.set("DSC_X_LAM", -1.0)
    assert p["DSC_X_LAM"] == 2.0
    with pytest.raises(ParamRangeError):
        p.set("NOM_OMEGA_MIN", 2000.0)  # above omega_max: the model refuses it
    assert p["NOM_OMEGA_MIN"] == 100.0
    with pytest.raises(ParamRangeError):
        p.set("NAV_DLL_ACT", 1.5)
    with pytest.raises(UnknownParamError):
        p.set("NO_SUCH", 1.0)
    assert p.set("DSC_Z_ETA2", 7.0) == 7.0
    assert b.vehicle.controller.gains.z.eta2 == 5.0
    b.step()
    assert b.vehicle.controller.gains.z.eta2 == 7.0
    p.set("NOM_MASS", 2.2)
    b.step()
    assert b.vehicle.controller.model.mass_kg == 2.2


def test_reference_is_continuous_across_mode_changes() -> None:
    b = Bench()
    flying(b)
    b.refs.clear()
    b.vehicle.reposition(6.0, 2.0, -4.0)
    b.run(2.0)
    b.vehicle.reposition(-3.0, 1.0, -3.0)  # re-targeted mid-leg
    b.run(1.5)
    b.vehicle.hold()
    b.run(2.0)
    b.vehicle.return_to_launch()
    b.run(3.0)
    b.vehicle.land()
    b.run(3.0)
    lim = b.vehicle.limits()
    dt = b.sim.model.dt_s
    for (_, r0), (_, r1) in zip(b.refs, b.refs[1:]):
        dv = math.dist((r0.v_north_m_s, r0.v_east_m_s, r0.v_down_m_s), (r1.v_north_m_s, r1.v_east_m_s, r1.v_down_m_s))
        da = math.dist(
            (r0.a_north_m_s2, r0.a_east_m_s2, r0.a_down_m_s2), (r1.a_north_m_s2, r1.a_east_m_s2, r1.a_down_m_s2)
        )
        dp = math.dist((r0.north_m, r0.east_m, r0.down_m), (r1.north_m, r1.east_m, r1.down_m))
        assert dp <= 3.0 * dt * 1.01 + 1e-9
        assert dv <= max(lim.a_h_m_s2, lim.a_up_m_s2) * 1.5 * dt + 1e-9
        assert da <= lim.jerk_m_s3 * 1.8 * dt + 1e-9
        assert math.hypot(r1.v_north_m_s, r1.v_east_m_s) <= lim.v_h_m_s * 1.001 + 1e-9
