"""GcsEndpoint on loopback, spoken to by bare pymavlink: identity, streams, commands, params,
missions, malformed input, signing and offboard."""

from __future__ import annotations

import math
import socket
import statistics
import time
from collections.abc import Sequence
from typing import Any

import pytest
from vehicle_helpers import Gcs, live_vehicle, wait_for

from dscquad.vehicle_types import FlightMode
from mavlink_bridge import mavlink as M
from mavlink_bridge.px4 import AutoSubMode, MainMode, decode_custom_mode


@pytest.fixture()
def vehicle():
    with live_vehicle(speed=2.0) as loop:
        gcs = Gcs(loop.gcs_port)
        try:
            yield loop, gcs
        finally:
            gcs.close()


def median_interval_ms(gcs: Gcs, msg_type: str, n: int, timeout_s: float = 30.0) -> float:
    """The median spacing of the next ``n`` messages' own time stamps (simulation ms), however loaded the machine.

    A rate counted against the wall clock depends on how fast a busy machine
    runs the simulation; the vehicle's stamps do not.
    """
    stamps: list[int] = []
    deadline = time.monotonic() + timeout_s
    mark = None
    while len(stamps) < n:
        left = deadline - time.monotonic()
        assert left > 0, f"only {len(stamps)} {msg_type} within {timeout_s} s"
        msg = gcs.wait(msg_type, left)
        if mark is None or msg.time_boot_ms != mark:
            stamps.append(int(msg.time_boot_ms))
            mark = msg.time_boot_ms
    return float(statistics.median(b - a for a, b in zip(stamps, stamps[1:])))


def test_identity_and_streams(vehicle) -> None:
    loop, gcs = vehicle
    hb = gcs.wait("HEARTBEAT")
    assert hb.type == M.MAV_TYPE_QUADROTOR and hb.autopilot == M.MAV_AUTOPILOT_PX4
    assert decode_custom_mode(hb.custom_mode) == (MainMode.AUTO, AutoSubMode.LOITER)
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == M.MAV_STATE_STANDBY
    st = gcs.wait("SYS_STATUS")
    for bit in (M.MAV_SYS_STATUS_SENSOR_3D_GYRO, M.MAV_SYS_STATUS_SENSOR_GPS, M.MAV_SYS_STATUS_PREARM_CHECK):
        assert st.onboard_control_sensors_present & bit and st.onboard_control_sensors_health & bit
    home = gcs.wait("HOME_POSITION", 20)
    assert home.latitude == pytest.approx(47.397742e7, abs=2) and home.altitude == 488000
    g = gcs.wait("GLOBAL_POSITION_INT")
    assert g.lat == pytest.approx(47.397742e7, abs=2) and g.relative_alt == 0 and g.alt == 488000
    assert gcs.wait("EXTENDED_SYS_STATE").landed_state == M.MAV_LANDED_STATE_ON_GROUND
    gcs.wait("ATTITUDE")
    gcs.wait("LOCAL_POSITION_NED")
    assert median_interval_ms(gcs, "ATTITUDE", 12) == pytest.approx(50, abs=2)  # 20 Hz of simulation time


def test_commands_always_acked(vehicle) -> None:
    loop, gcs = vehicle
    gcs.wait("HEARTBEAT")
    assert gcs.command(M.MAV_CMD_DO_DIGICAM_CONTROL).result == M.MAV_RESULT_UNSUPPORTED
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 5).result == M.MAV_RESULT_DENIED
    assert gcs.command(M.MAV_CMD_DO_SET_MODE, 1, 1, 0).result == M.MAV_RESULT_DENIED  # MANUAL: no sticks yet
    assert gcs.command(M.MAV_CMD_DO_SET_MODE, 1, MainMode.ACRO, 0).result == M.MAV_RESULT_DENIED  # not flown
    assert gcs.command(M.MAV_CMD_DO_SET_MODE, 1, MainMode.AUTO, AutoSubMode.LAND).result == M.MAV_RESULT_ACCEPTED
    ack = gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == M.MAV_RESULT_DENIED
    text = gcs.wait("STATUSTEXT", 3, lambda m: "Arming denied" in m.text)
    assert "Land mode" in text.text
    ack = gcs.command_int(M.MAV_CMD_DO_SET_MODE, M.MAV_FRAME_GLOBAL, 1, MainMode.AUTO, AutoSubMode.LOITER)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert gcs.command_int(M.MAV_CMD_DO_ORBIT, M.MAV_FRAME_GLOBAL_INT).result == M.MAV_RESULT_UNSUPPORTED
    assert gcs.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.nan, math.nan, math.nan, 500).result == (
        M.MAV_RESULT_DENIED
    )
    ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    ver = gcs.wait("AUTOPILOT_VERSION", 2)
    assert ver.capabilities & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert ver.capabilities & M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    assert gcs.command(M.MAV_CMD_REQUEST_MESSAGE, 99999).result == M.MAV_RESULT_UNSUPPORTED
    assert loop.endpoint.stats.unsupported_commands >= 2


def test_message_interval(vehicle) -> None:
    loop, gcs = vehicle
    gcs.wait("HEARTBEAT")
    ack = gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 200_000)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    ack = gcs.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert gcs.wait("MESSAGE_INTERVAL", 2).interval_us == 200_000
    assert median_interval_ms(gcs, "ATTITUDE", 6) == pytest.approx(200, abs=2)  # 5 Hz of simulation time
    assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1).result == M.MAV_RESULT_ACCEPTED
    time.sleep(0.3)
    msgs = gcs.collect(0.8)
    assert not any(m.get_type() == "ATTITUDE" for m in msgs)
    assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 12345, 1000).result == M.MAV_RESULT_DENIED


def test_parameter_protocol(vehicle) -> None:
    loop, gcs = vehicle
    gcs.wait("HEARTBEAT")
    gcs.mav.param_request_list_send(1, 1)
    seen: dict[str, float] = {}
    deadline = time.monotonic() + 10
    total = None
    while time.monotonic() < deadline and (total is None or len(seen) < total + 1):  # + _HASH_CHECK
        pv = gcs.wait("PARAM_VALUE", 5)
        total = pv.param_count
        seen[pv.param_id] = pv.param_value
    assert total == len(loop.endpoint.dialect.table) == len(seen) - 1
    from mavlink_bridge.px4 import ARDUPILOT_ONLY  # the battery failsafe's ArduCopter actions: not PX4's

    assert set(loop.vehicle.params.names()) - ARDUPILOT_ONLY <= set(seen) and not ARDUPILOT_ONLY & set(seen)
    assert seen["MIS_TAKEOFF_ALT"] == 2.5 and seen["DSC_X_LAM"] == 2.0
    gcs.mav.param_request_read_send(1, 1, b"DSC_Z_ETA1", -1)
    assert gcs.wait("PARAM_VALUE", 3, lambda m: m.param_id == "DSC_Z_ETA1").param_value == 4.0
    gcs.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 3.5, M.MAV_PARAM_TYPE_REAL32)
    assert gcs.wait("PARAM_VALUE", 3, lambda m: m.param_id == "MIS_TAKEOFF_ALT").param_value == 3.5
    gcs.mav.param_set_send(1, 1, b"DSC_X_LAM", -3.0, M.MAV_PARAM_TYPE_REAL32)
    echo = gcs.wait("PARAM_VALUE", 3, lambda m: m.param_id == "DSC_X_LAM")
    assert echo.param_value == 2.0
    assert "out of range" in gcs.wait("STATUSTEXT", 3, lambda m: "DSC_X_LAM" in m.text).text
    wait_for(lambda: loop.vehicle.params["MIS_TAKEOFF_ALT"] == 3.5, 2, "param applied")
    assert loop.vehicle.params["DSC_X_LAM"] == 2.0


def _upload(gcs: Gcs, items: Sequence[tuple[Any, ...]]) -> int:
    gcs.mav.mission_count_send(1, 1, len(items), M.MAV_MISSION_TYPE_MISSION)
    while True:
        msg = gcs.wait(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], 5)
        if msg.get_type() == "MISSION_ACK":
            return int(msg.type)
        frame, cmd, cur, p1, p2, p3, p4, x, y, z = items[msg.seq]
        gcs.mav.mission_item_int_send(1, 1, msg.seq, frame, cmd, cur, 1, p1, p2, p3, p4, x, y, z, 0)


def test_mission_upload_download_clear(vehicle) -> None:
    loop, gcs = vehicle
    gcs.wait("HEARTBEAT")
    lat, lon = 473977420, 85455940
    rel = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    items = [
        (rel, M.MAV_CMD_NAV_TAKEOFF, 1, 0, 0, 0, math.nan, 0, 0, 3.0),
        (rel, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 1.0, 0, math.nan, lat + 300, lon, 3.0),
        (M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, 0, 1, 1.5, -1, 0, 0, 0, 0.0),
        (rel, M.MAV_CMD_NAV_LOITER_TIME, 0, 2.0, 0, 0, math.nan, lat + 300, lon + 300, 3.0),
        (rel, M.MAV_CMD_NAV_LAND, 0, 0, 0, 0, math.nan, 0, 0, 0.0),
    ]
    assert _upload(gcs, items) == M.MAV_MISSION_ACCEPTED
    wait_for(lambda: len(loop.vehicle.mission.items) == 5, 2, "mission stored")
    gcs.mav.mission_request_list_send(1, 1, M.MAV_MISSION_TYPE_MISSION)
    assert gcs.wait("MISSION_COUNT", 3).count == 5
    for seq, item in enumerate(items):
        gcs.mav.mission_request_int_send(1, 1, seq, M.MAV_MISSION_TYPE_MISSION)
        got = gcs.wait("MISSION_ITEM_INT", 3, lambda m, s=seq: m.seq == s)
        assert (got.frame, got.command, got.x, got.y) == (item[0], item[1], item[7], item[8])
        assert got.z == pytest.approx(item[9])
    gcs.mav.mission_ack_send(1, 1, M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_MISSION)
    gcs.mav.mission_set_current_send(1, 1, 2)
    assert gcs.wait("MISSION_CURRENT", 3, lambda m: m.seq == 2).total == 5
    bad = [(rel, M.MAV_CMD_DO_DIGICAM_CONTROL, 1, 0, 0, 0, 0, 0, 0, 0.0)]
    assert _upload(gcs, bad) == M.MAV_MISSION_UNSUPPORTED
    assert len(loop.vehicle.mission.items) == 5  # unchanged
    frame_bad = [(M.MAV_FRAME_GLOBAL_TERRAIN_ALT, M.MAV_CMD_NAV_WAYPOINT, 1, 0, 0, 0, 0, lat, lon, 5.0)]
    assert _upload(gcs, frame_bad) == M.MAV_MISSION_UNSUPPORTED_FRAME
    gcs.mav.mission_clear_all_send(1, 1, M.MAV_MISSION_TYPE_MISSION)
    assert gcs.wait("MISSION_ACK", 3).type == M.MAV_MISSION_ACCEPTED
    gcs.mav.mission_request_list_send(1, 1, M.MAV_MISSION_TYPE_MISSION)
    assert gcs.wait("MISSION_COUNT", 3).count == 0
    gcs.mav.mission_count_send(1, 1, 2, M.MAV_MISSION_TYPE_FENCE)  # a fence upload now starts (tests/test_geofence)
    assert gcs.wait("MISSION_REQUEST_INT", 3).mission_type == M.MAV_MISSION_TYPE_FENCE
    gcs.mav.mission_count_send(1, 1, 1, 7)  # the partner changes its mind, to a mission type that does not exist
    assert gcs.wait("MISSION_ACK", 3).type == M.MAV_MISSION_UNSUPPORTED


def test_malformed_packets_counted_and_dropped(vehicle) -> None:
    loop, gcs = vehicle
    gcs.wait("HEARTBEAT")
    port = loop.endpoint.addresses()["gcs"][1]
    good = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
    packed = good.pack(M.MAVLink(None, 255, 190))
    bad_crc = bytes(packed[:-1]) + bytes([packed[-1] ^ 0xFF])
    junk = [b"\x00\x01\x02garbage", packed[:-3], bytes([0xFD, 9, 0xFF]) + b"\x00" * 20, bad_crc]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for j in junk:
            s.sendto(bytes(j), ("127.0.0.1", port))
    wait_for(lambda: loop.endpoint.stats.malformed >= 4, 3, "malformed packets counted")
    assert loop.running
    assert gcs.command(M.MAV_CMD_REQUEST_MESSAGE, 148).result == M.MAV_RESULT_ACCEPTED


def test_signing_rejects_unsigned_and_bad_signatures() -> None:
    key = bytes(range(32))
    with live_vehicle(speed=2.0, signing_key=key, signing_clock=time.time) as loop:
        plain = Gcs(loop.gcs_port)
        try:
            hb = plain.wait("HEARTBEAT")  # telemetry flows to a client without the key
            assert hb.autopilot == M.MAV_AUTOPILOT_PX4
            plain.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            with pytest.raises(AssertionError):
                plain.wait("COMMAND_ACK", 1.0)
            assert loop.endpoint.stats.unsigned_rejected >= 1
            assert not loop.vehicle.armed
            plain.m.setup_signing(bytes(32), sign_outgoing=True)  # the wrong key
            plain.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            wait_for(lambda: loop.endpoint.stats.bad_signature_rejected >= 1, 2, "bad signature counted")
            plain.m.setup_signing(key, sign_outgoing=True)
            ack = plain.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            assert ack.result == M.MAV_RESULT_ACCEPTED
            assert plain.wait("HEARTBEAT", 3, lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        finally:
            plain.close()


def test_offboard_rules_over_mavlink() -> None:
    with live_vehicle(speed=3.0) as loop:
        gcs = Gcs(loop.gcs_port)
        try:
            gcs.wait("HEARTBEAT")
            ack = gcs.command(M.MAV_CMD_DO_SET_MODE, 1, MainMode.OFFBOARD, 0)
            assert ack.result == M.MAV_RESULT_DENIED
            assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
            assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan).result == 0
            gcs.wait("EXTENDED_SYS_STATE", 30, lambda m: m.landed_state == M.MAV_LANDED_STATE_IN_AIR)
            wait_for(lambda: loop.vehicle.mode is FlightMode.HOLD, 30, "takeoff done")
            mask = 0b0000_1111_1111_1000  # position only, yaw and yaw rate ignored
            deadline = time.monotonic() + 30.0  # generous: a loaded machine runs the simulation slower
            sent_mode = False
            while time.monotonic() < deadline:
                gcs.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, 1.5, 0.5, -3.0,
                                                           0, 0, 0, 0, 0, 0, 0, 0)  # fmt: skip
                if not sent_mode:
                    time.sleep(0.1)
                    assert gcs.command(M.MAV_CMD_DO_SET_MODE, 1, MainMode.OFFBOARD, 0).result == M.MAV_RESULT_ACCEPTED
                    sent_mode = True
                s = loop.vehicle.last_state
                if s is not None and math.dist((s.north_m, s.east_m, s.down_m), (1.5, 0.5, -3.0)) < 0.1:
                    break
                time.sleep(0.05)
            s = loop.vehicle.last_state
            assert s is not None
            assert math.dist((s.north_m, s.east_m, s.down_m), (1.5, 0.5, -3.0)) < 0.1
            assert loop.endpoint.stats.setpoints > 10
            # Stop streaming: PX4's rule, Hold after COM_OF_LOSS_T.
            wait_for(lambda: loop.vehicle.mode is FlightMode.HOLD, 15, "offboard loss -> Hold")
        finally:
            gcs.close()


def test_mission_upload_retries_then_cancels(vehicle) -> None:
    loop, gcs = vehicle
    gcs.wait("HEARTBEAT")
    gcs.mav.mission_count_send(1, 1, 2, M.MAV_MISSION_TYPE_MISSION)
    requests = 0
    while True:
        msg = gcs.wait(["MISSION_REQUEST_INT", "MISSION_ACK"], 5)
        if msg.get_type() == "MISSION_ACK":
            break
        assert msg.seq == 0
        requests += 1
    assert msg.type == M.MAV_MISSION_OPERATION_CANCELLED
    assert requests >= 4  # the first request and its retries


def test_link_watchdogs_without_thread() -> None:
    """Driven by hand (no thread, no wall clock): data-link and state-telemetry loss."""
    from vehicle_helpers import free_udp_port

    from missions.vehicle_loop import VehicleLoop

    loop = VehicleLoop(speed=1.0, gcs_port=free_udp_port(), api_port=free_udp_port(), gcs_local_port=0,
                       api_local_port=0)  # fmt: skip
    try:
        ep, v = loop.endpoint, loop.vehicle
        for _ in range(10):
            loop.step()
        assert v.telemetry_ok and v.datalink_ok
        hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3).pack(
            M.MAVLink(None, 255, 190)
        )
        gcs_sock = ep.links[0].sock
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.sendto(hb, ep.addresses()["gcs"])
            time.sleep(0.1)
        ep.on_readable(gcs_sock, loop.sim_time_s)
        assert ep.stats.by_type.get("HEARTBEAT") == 1
        t = loop.sim_time_s
        ep.tick(t + v.params["COM_DL_LOSS_T"] + 1.0, None)
        assert not v.datalink_ok
        # No new state for longer than DSC_TEL_LOSS_T of endpoint time: telemetry lost, not armable.
        ep.tick(t + v.params["COM_DL_LOSS_T"] + 2.0, None)
        assert not v.telemetry_ok
        assert "no state telemetry" in v.prearm_failures()
        loop.step()  # a state arrives again
        assert v.telemetry_ok
    finally:
        loop.stop()


def test_absurd_altitudes_are_refused(vehicle) -> None:
    """Review regression: NAV_TAKEOFF / DO_REPOSITION / a waypoint at 1e30 m used to be accepted and flown."""
    loop, gcs = vehicle
    gcs.wait("HEARTBEAT")
    nan = math.nan
    assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, 1e30).result == M.MAV_RESULT_DENIED
    ack = gcs.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, nan, nan, nan, 3.4e38)
    assert ack.result == M.MAV_RESULT_DENIED
    lat, lon = 473977420, 85455940
    rel = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    result = _upload(gcs, [(rel, M.MAV_CMD_NAV_WAYPOINT, 1, 0, 1.0, 0, nan, lat, lon, 3.4e38)])
    assert result == M.MAV_MISSION_INVALID_PARAM7


def test_timesync_requests_are_answered(vehicle) -> None:
    """Found by the fault campaign's fuzzer: the reply was built with fields this dialect's TIMESYNC lacks."""
    loop, gcs = vehicle
    gcs.wait("HEARTBEAT")
    gcs.mav.timesync_send(0, 123456789)
    reply = gcs.wait("TIMESYNC", 5, lambda m: m.ts1 == 123456789)
    assert reply.tc1 > 0


def test_global_setpoints_are_converted_through_the_origin() -> None:
    """Found by the fault campaign's fuzzer: SET_POSITION_TARGET_GLOBAL_INT was read as if it had x/y/z."""
    from vehicle_helpers import deg_offset, free_udp_port

    from mavlink_bridge.services.offboard import decode
    from missions.vehicle_loop import VehicleLoop

    loop = VehicleLoop(speed=1.0, gcs_port=free_udp_port(), api_port=free_udp_port(), gcs_local_port=0,
                       api_local_port=0)  # fmt: skip
    try:
        loop.step()
        o = loop.endpoint.origin
        dlat, dlon = deg_offset(o.lat_deg, 4.0, -3.0)
        mask = 0b0000_1111_1111_1000  # position only
        msg = M.MAVLink_set_position_target_global_int_message(
            0, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mask, round((o.lat_deg + dlat) * 1e7),
            round((o.lon_deg + dlon) * 1e7), 2.5, 0, 0, 0, 0, 0, 0, 0, 0,
        )  # fmt: skip
        sp = decode(loop.endpoint, msg)
        assert (sp.north_m, sp.east_m, sp.down_m) == pytest.approx((4.0, -3.0, -2.5), abs=0.02)
        assert math.isnan(sp.v_north_m_s) and math.isnan(sp.yaw_rad)
    finally:
        loop.stop()
