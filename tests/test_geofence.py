"""Geofence and rally points: PX4's inside rule, GF_ACTION at a breach, Return to the closest safe point, and
the fence and rally protocol (MISSION_TYPE_FENCE / _RALLY) through the mission service."""

from __future__ import annotations

import math

import pytest
from vehicle_helpers import Bench, Gcs, deg_offset, live_vehicle

from autopilot.vehicle.geofence import (
    BreachKind,
    FenceCircle,
    FencePolygon,
    Geofence,
    GeofenceError,
    RallyPoint,
    check,
)
from dscquad.vehicle_types import FlightMode, Home, OffboardSetpoint
from mavlink_bridge import mavlink as M

SQUARE = FencePolygon(((-10.0, -10.0), (-10.0, 10.0), (10.0, 10.0), (10.0, -10.0)))
#: An L: the square's north-east quarter cut away (concave).
ELL = FencePolygon(((-10.0, -10.0), (-10.0, 10.0), (0.0, 10.0), (0.0, 0.0), (10.0, 0.0), (10.0, -10.0)))
HOME = Home(0.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize(
    ("zone", "point", "inside"),
    [
        (SQUARE, (0.0, 0.0), True),
        (SQUARE, (9.9, -9.9), True),
        (SQUARE, (10.1, 0.0), False),
        (SQUARE, (0.0, -10.1), False),
        (ELL, (5.0, -5.0), True),
        (ELL, (-5.0, 5.0), True),
        (ELL, (5.0, 5.0), False),  # the notch
        (FenceCircle(3.0, 4.0, 5.0), (0.0, 0.0), True),  # exactly on the circle (distance 5)
        (FenceCircle(3.0, 4.0, 5.0), (-0.1, 0.0), False),
    ],
)
def test_zone_contains_point_as_pnpoly_and_circle_distance(
    zone: FencePolygon | FenceCircle, point: tuple[float, float], inside: bool
) -> None:
    assert zone.contains(*point) is inside


def test_inside_one_inclusion_and_no_exclusion_as_px4() -> None:
    two_islands = Geofence((SQUARE, FenceCircle(100.0, 0.0, 5.0)))
    assert two_islands.inside(0.0, 0.0) and two_islands.inside(100.0, 3.0)
    assert not two_islands.inside(50.0, 0.0)  # between the inclusion zones
    holed = Geofence((SQUARE, FenceCircle(0.0, 0.0, 2.0, inclusion=False)))
    assert holed.inside(5.0, 5.0) and not holed.inside(1.0, 1.0)
    only_exclusion = Geofence((FenceCircle(0.0, 0.0, 2.0, inclusion=False),))
    assert only_exclusion.inside(1000.0, 0.0) and not only_exclusion.inside(0.0, 0.0)


def test_distance_limits_from_home_and_zero_turns_them_off() -> None:
    empty = Geofence()
    assert check(empty, 30.0, 40.0, -10.0, HOME, 0.0, 0.0) is None
    b = check(empty, 30.0, 40.0, -10.0, HOME, 49.0, 0.0)
    assert b is not None and b.kind is BreachKind.MAX_HORIZONTAL and "50.0 m > 49 m" in b.detail
    v = check(empty, 0.0, 0.0, -10.5, HOME, 0.0, 10.0)
    assert v is not None and v.kind is BreachKind.MAX_VERTICAL
    assert check(empty, 0.0, 0.0, -9.5, HOME, 0.0, 10.0) is None


@pytest.mark.parametrize(
    "make",
    [
        lambda: FencePolygon(((0.0, 0.0), (1.0, 1.0))),
        lambda: FencePolygon(((0.0, 0.0), (1.0, math.nan), (2.0, 0.0))),
        lambda: FenceCircle(0.0, 0.0, 0.0),
        lambda: RallyPoint(0.0, math.inf, 0.0),
    ],
)
def test_invalid_fences_are_refused(make: object) -> None:
    with pytest.raises(GeofenceError):
        make()  # type: ignore[operator]


def _hovering_in(fence: Geofence) -> Bench:
    b = Bench()
    b.vehicle.set_geofence(fence)
    b.run(0.1)
    assert b.vehicle.arm().ok and b.vehicle.takeoff().ok
    assert b.run(15, lambda: b.vehicle.mode is FlightMode.HOLD)
    return b


def _flying_towards_north(b: Bench, speed: float) -> None:
    sp = OffboardSetpoint(v_north_m_s=speed, v_east_m_s=0.0, v_down_m_s=0.0, yaw_rate_rad_s=0.0)
    b.vehicle.offboard_setpoint(sp)
    assert b.vehicle.set_mode(FlightMode.OFFBOARD).ok
    for _ in range(20 * 500):
        if b.sim.steps % 25 == 0:
            b.vehicle.offboard_setpoint(sp)
        b.step()
        if b.vehicle.mode is not FlightMode.OFFBOARD:
            return


def test_breach_in_offboard_holds_just_past_the_fence_with_a_statustext() -> None:
    b = _hovering_in(Geofence((SQUARE,)))
    _flying_towards_north(b, 2.0)
    assert b.vehicle.mode is FlightMode.HOLD
    assert any(t.startswith("Geofence breached: outside the geofence") for t in b.texts())
    assert 10.0 <= b.truth.north_m < 10.3  # detected within a step or two of the boundary
    b.run(6)
    assert b.vehicle.mode is FlightMode.HOLD and b.vehicle.armed
    # Braking from 2 m/s within the jerk-limited reference (MPC_ACC_HOR 2, MPC_JERK_AUTO 4): under 2.5 m past.
    assert 10.0 < b.truth.north_m < 12.5
    assert abs(b.truth.v_north_m_s) < 0.1


def test_reposition_outside_the_fence_is_denied_unless_gf_action_only_warns() -> None:
    b = _hovering_in(Geofence((SQUARE,)))
    r = b.vehicle.reposition(30.0, 0.0, -2.5)
    assert not r.ok and "outside the geofence" in r.reason
    assert b.vehicle.reposition(5.0, 0.0, -2.5).ok
    b.vehicle.params.set("GF_ACTION", 1)
    assert b.vehicle.reposition(15.0, 0.0, -2.5).ok
    assert b.run(20, lambda: b.vehicle.geofence_breach is not None)
    b.run(8)
    assert abs(b.truth.north_m - 15.0) < 0.5 and b.vehicle.mode is FlightMode.HOLD  # warned, flew on
    assert any("Geofence breached" in t for t in b.texts())


@pytest.mark.parametrize(("action", "mode"), [(3, FlightMode.RETURN), (5, FlightMode.LAND)])
def test_gf_action_return_and_land(action: int, mode: FlightMode) -> None:
    b = Bench()
    b.vehicle.params.set("GF_ACTION", action)
    b.vehicle.params.set("GF_MAX_VER_DIST", 4.0)
    assert b.vehicle.arm().ok and b.vehicle.takeoff().ok
    assert b.run(15, lambda: b.vehicle.mode is FlightMode.HOLD)
    assert b.vehicle.reposition(math.nan, math.nan, -4.5).ok is False  # above GF_MAX_VER_DIST: refused
    b.vehicle.params.set("GF_ACTION", 1)
    assert b.vehicle.reposition(math.nan, math.nan, -4.5).ok
    b.vehicle.params.set("GF_ACTION", action)
    assert b.run(10, lambda: b.vehicle.mode is mode)
    assert any("above GF_MAX_VER_DIST" in t for t in b.texts())


def test_arming_outside_the_fence_is_refused_as_px4() -> None:
    b = Bench()
    b.vehicle.set_geofence(Geofence((FenceCircle(50.0, 0.0, 10.0),)))  # home is 40 m outside it
    b.run(0.1)
    r = b.vehicle.arm()
    assert not r.ok and "vehicle outside the geofence" in r.reason
    b.vehicle.params.set("GF_ACTION", 1)  # warn only: arming allowed, as PX4
    assert b.vehicle.arm().ok


def test_gf_action_terminate_stops_the_motors() -> None:
    b = Bench()
    b.vehicle.params.set("GF_ACTION", 4)
    b.vehicle.params.set("GF_MAX_VER_DIST", 2.0)
    assert b.vehicle.arm().ok and b.vehicle.takeoff().ok
    assert b.run(10, lambda: not b.vehicle.armed)
    assert 2.0 < -b.truth.down_m < 2.3


def test_return_lands_at_the_closest_safe_point_a_rally_point_when_nearer_than_home() -> None:
    b = Bench()
    b.vehicle.set_rally_points((RallyPoint(12.0, 0.0, -3.0), RallyPoint(-30.0, 0.0, -3.0)))
    assert b.vehicle.arm().ok and b.vehicle.takeoff().ok
    assert b.run(15, lambda: b.vehicle.mode is FlightMode.HOLD)
    assert b.vehicle.reposition(8.0, 0.0, -2.5).ok
    b.run(8)
    assert b.vehicle.return_to_launch().ok
    assert b.run(40, lambda: not b.vehicle.armed)
    assert math.hypot(b.truth.north_m - 12.0, b.truth.east_m) < 0.5  # the rally point at 4 m, not home at 8 m


def _upload(gcs: Gcs, mission_type: int, items: list[tuple[int, float, int, int, float]]) -> int:
    """Upload (command, param1, lat e7, lon e7, z) items of ``mission_type``; the final MISSION_ACK's type."""
    gcs.mav.mission_count_send(1, 1, len(items), mission_type)
    while True:
        msg = gcs.wait(["MISSION_REQUEST_INT", "MISSION_ACK"], 10)
        if msg.get_type() == "MISSION_ACK":
            assert msg.mission_type == mission_type
            return int(msg.type)
        assert msg.mission_type == mission_type
        c, p1, x, y, z = items[msg.seq]
        gcs.mav.mission_item_int_send(1, 1, msg.seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, c, 0, 1, p1, 0, 0, 0,
                                      x, y, z, mission_type)  # fmt: skip


def _download(gcs: Gcs, mission_type: int) -> list:
    gcs.mav.mission_request_list_send(1, 1, mission_type)
    n = gcs.wait("MISSION_COUNT", 5, lambda m: m.mission_type == mission_type).count
    out = []
    for seq in range(n):
        gcs.mav.mission_request_int_send(1, 1, seq, mission_type)

        def this(m: object, s: int = seq) -> bool:
            return getattr(m, "seq", -1) == s and getattr(m, "mission_type", -1) == mission_type

        out.append(gcs.wait("MISSION_ITEM_INT", 5, this))
    gcs.mav.mission_ack_send(1, 1, M.MAV_MISSION_ACCEPTED, mission_type)
    return out


def test_fence_and_rally_upload_download_and_clear_over_mavlink() -> None:
    with live_vehicle(speed=4.0) as loop:
        gcs = Gcs(loop.gcs_port)
        try:
            home = gcs.wait("HOME_POSITION", 20)
            lat0, lon0 = home.latitude * 1e-7, home.longitude * 1e-7

            def at(n: float, e: float) -> tuple[int, int]:
                dlat, dlon = deg_offset(lat0, n, e)
                return int((lat0 + dlat) * 1e7), int((lon0 + dlon) * 1e7)

            v = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
            corners = [at(-20, -20), at(-20, 20), at(20, 20), at(20, -20)]
            fence = [(v, 4.0, x, y, 0.0) for x, y in corners]
            fence.append((M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 3.0, *at(5, 5), 0.0))
            assert _upload(gcs, M.MAV_MISSION_TYPE_FENCE, fence) == M.MAV_MISSION_ACCEPTED
            got = loop.vehicle.geofence
            assert len(got) == 2 and got.inside(0.0, 0.0) and not got.inside(5.0, 5.0) and not got.inside(25.0, 0.0)
            back = _download(gcs, M.MAV_MISSION_TYPE_FENCE)
            assert [(m.command, m.param1, m.x, m.y) for m in back] == [(c, p1, x, y) for c, p1, x, y, _ in fence]
            # A polygon cut short is refused whole and the fence stays as it was.
            bad = [(v, 4.0, x, y, 0.0) for x, y in corners[:3]]
            assert _upload(gcs, M.MAV_MISSION_TYPE_FENCE, bad) == M.MAV_MISSION_INVALID_SEQUENCE
            assert len(loop.vehicle.geofence) == 2
            rally = [(M.MAV_CMD_NAV_RALLY_POINT, 0.0, *at(10, 0), 5.0)]
            assert _upload(gcs, M.MAV_MISSION_TYPE_RALLY, rally) == M.MAV_MISSION_ACCEPTED
            (rp,) = loop.vehicle.rally_points
            assert abs(rp.north_m - 10.0) < 0.05 and abs(rp.east_m) < 0.05 and abs(rp.down_m + 5.0) < 0.01
            gcs.mav.mission_clear_all_send(1, 1, M.MAV_MISSION_TYPE_FENCE)
            assert gcs.wait("MISSION_ACK", 5, lambda m: m.mission_type == M.MAV_MISSION_TYPE_FENCE).type == 0
            assert len(loop.vehicle.geofence) == 0 and len(loop.vehicle.rally_points) == 1
        finally:
            gcs.close()


@pytest.mark.slow
def test_mavsdk_uploads_a_geofence_and_a_goto_beyond_it_is_stopped_by_the_fence() -> None:
    """MAVSDK's ``geofence.upload_geofence``; a goto beyond is refused; flown out in offboard, the fence holds it."""
    mavsdk = pytest.importorskip("mavsdk", reason="MAVSDK-Python not installed")
    import asyncio

    from mavsdk.action import ActionError
    from mavsdk.geofence import FenceType, GeofenceData, Point, Polygon
    from mavsdk.offboard import VelocityNedYaw
    from vehicle_helpers import free_udp_port, mavsdk_take_off, sim_sleep

    api_port = free_udp_port()
    log: list[str] = []
    stop: dict[str, float] = {}

    async def fly() -> None:
        drone = mavsdk.System(port=free_udp_port())
        await drone.connect(system_address=f"udpin://127.0.0.1:{api_port}")
        try:
            async for health in drone.telemetry.health():
                if health.is_armable and health.is_home_position_ok:
                    break
            home = await anext(aiter(drone.telemetry.home()))
            lat0, lon0 = home.latitude_deg, home.longitude_deg

            def point(n: float, e: float) -> Point:
                dlat, dlon = deg_offset(lat0, n, e)
                return Point(lat0 + dlat, lon0 + dlon)

            square = [point(-10, -10), point(-10, 10), point(10, 10), point(10, -10)]
            await drone.geofence.upload_geofence(GeofenceData([Polygon(square, FenceType.INCLUSION)], []))
            log.append("fence uploaded")
            await mavsdk_take_off(drone)
            beyond = point(30, 0)
            with pytest.raises(ActionError):
                await drone.action.goto_location(beyond.latitude_deg, beyond.longitude_deg,
                                                 home.absolute_altitude_m + 2.5, 0.0)  # fmt: skip
            log.append("goto refused")
            await drone.offboard.set_velocity_ned(VelocityNedYaw(2.0, 0.0, 0.0, 0.0))
            await drone.offboard.start()
            async for mode in drone.telemetry.flight_mode():
                if mode == mavsdk.telemetry.FlightMode.HOLD:
                    break
            log.append("held at the fence")
            await sim_sleep(loop, 8.0)  # 4 s at 2x
            async for pv in drone.telemetry.position_velocity_ned():
                stop["north_m"] = pv.position.north_m
                stop["v_m_s"] = math.hypot(pv.velocity.north_m_s, pv.velocity.east_m_s)
                break
            await drone.action.land()
            async for armed in drone.telemetry.armed():
                if not armed:
                    break
            log.append("landed")
        finally:
            drone._stop_mavsdk_server()

    with live_vehicle(speed=2.0, api_port=api_port) as loop:
        try:
            asyncio.run(asyncio.wait_for(fly(), 120))
        except TimeoutError:
            pytest.fail(f"MAVSDK geofence flight timed out after {log}")
        assert log[-1] == "landed"
        assert len(loop.vehicle.geofence) == 1
        assert 10.0 < stop["north_m"] < 12.5 and stop["v_m_s"] < 0.2, stop


def test_ardupilot_fence_enable_and_action_drive_gf_action_radius_and_ceiling_are_gf_limits() -> None:
    from autopilot.vehicle.param_registry import ParamRangeError, VehicleParams
    from mavlink_bridge.ardupilot import ArduCopterDialect

    params = VehicleParams()
    table = ArduCopterDialect(params, 1).table

    def wire(name: str) -> float:
        return table.value(table.index(name))

    def put(name: str, value: float) -> None:
        table.set(table.index(name), value)

    assert "GF_ACTION" not in [r.name for r in table.rows]
    assert (wire("FENCE_ENABLE"), wire("FENCE_ACTION"), wire("FENCE_RADIUS"), wire("FENCE_ALT_MAX")) == (0, 1, 150, 100)
    assert params["GF_ACTION"] == 0  # ArduCopter's default: the fence is off
    put("FENCE_ENABLE", 1)
    assert params["GF_ACTION"] == 3  # FENCE_ACTION 1: RTL
    put("FENCE_ACTION", 4)
    assert params["GF_ACTION"] == 2  # brake: Hold
    put("FENCE_ENABLE", 0)
    assert params["GF_ACTION"] == 0 and wire("FENCE_ACTION") == 4
    put("FENCE_RADIUS", 80)
    assert params["GF_MAX_HOR_DIST"] == 80.0
    with pytest.raises(ParamRangeError, match="FENCE_ACTION = 9"):
        put("FENCE_ACTION", 9)
