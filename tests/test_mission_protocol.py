"""The vehicle's side of the mission protocol under misuse and loss, as PX4 does it (docs/reliability.md,
"Mission protocol"; notes/px4-gcs.md section 10): one upload at a time, the final ACK re-sent, stale items
ignored and re-requested on a timer, a silent or stuck transfer timed out, bad items refused with an ACK,
MISSION_ITEM_REACHED repeated.  Driven by bare pymavlink against a live in-process vehicle.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import pytest
from vehicle_helpers import Gcs, live_vehicle, wait_for

from mavlink_bridge import mavlink as M
from mavlink_bridge.services.missions import PROTOCOL_TIMEOUT_S, RETRY_S
from missions.vehicle_loop import VehicleLoop

LAT, LON = 473977420, 85455940  # PX4 SITL's home, 1e7 degrees
REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
MISSION = M.MAV_MISSION_TYPE_MISSION


@pytest.fixture()
def vehicle() -> Iterator[tuple[VehicleLoop, Gcs]]:
    with live_vehicle(speed=2.0) as loop:
        gcs = Gcs(loop.gcs_port)
        try:
            gcs.wait("HEARTBEAT")
            yield loop, gcs
        finally:
            gcs.close()


def send_item(gcs: Gcs, seq: int, north_e7: int = 0) -> None:
    gcs.mav.mission_item_int_send(1, 1, seq, REL, M.MAV_CMD_NAV_WAYPOINT, int(seq == 0), 1, 0, 0.5, 0, math.nan,
                                  LAT + north_e7 + 100 * seq, LON, 3.0, MISSION)  # fmt: skip


def request_or_ack(gcs: Gcs, timeout_s: float = 5.0) -> Any:
    return gcs.wait(["MISSION_REQUEST_INT", "MISSION_ACK"], timeout_s)


def test_a_second_ground_station_cannot_take_over_an_upload_in_progress(vehicle: tuple[VehicleLoop, Gcs]) -> None:
    loop, first = vehicle
    local = loop.endpoint.addresses()["gcs"][1]
    second = Gcs(0, sysid=254, device=f"udpout:127.0.0.1:{local}")  # another station on the same link
    try:
        second.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)
        second.wait("HEARTBEAT")
        first.mav.mission_count_send(1, 1, 3, MISSION)
        assert request_or_ack(first).seq == 0
        send_item(first, 0)
        msg = request_or_ack(first)
        while msg.get_type() == "MISSION_REQUEST_INT" and msg.seq == 0:  # a timer re-request of item 0 in flight
            msg = request_or_ack(first)
        assert msg.get_type() == "MISSION_REQUEST_INT" and msg.seq == 1
        second.mav.mission_count_send(1, 1, 2, MISSION)  # the other station starts its own upload
        ack = second.wait("MISSION_ACK", 5, lambda m: m.target_system == 254)
        assert ack.type == M.MAV_MISSION_ERROR
        for seq in (1, 2):
            send_item(first, seq)
            msg = request_or_ack(first)
            while msg.get_type() == "MISSION_REQUEST_INT" and msg.seq == seq:  # a timer re-request in flight
                msg = request_or_ack(first)
        assert msg.get_type() == "MISSION_ACK" and msg.type == M.MAV_MISSION_ACCEPTED and msg.target_system == 255
        wait_for(lambda: len(loop.vehicle.mission.items) == 3, 5, "the first station's mission")
    finally:
        second.close()


def upload(gcs: Gcs, n: int) -> None:
    gcs.mav.mission_count_send(1, 1, n, MISSION)
    while True:
        msg = request_or_ack(gcs)
        if msg.get_type() == "MISSION_ACK":
            assert msg.type == M.MAV_MISSION_ACCEPTED
            return
        send_item(gcs, msg.seq)


def test_the_last_item_sent_again_after_a_lost_final_ack_is_acked_again(vehicle: tuple[VehicleLoop, Gcs]) -> None:
    loop, gcs = vehicle
    upload(gcs, 2)
    mission = loop.vehicle.mission
    send_item(gcs, 1)  # as a station does that never saw the final MISSION_ACK
    ack = gcs.wait("MISSION_ACK", 5)
    assert ack.type == M.MAV_MISSION_ACCEPTED
    assert loop.vehicle.mission is mission  # acknowledged, not uploaded again


def test_a_station_answering_with_stale_items_is_re_requested_on_the_timer_then_timed_out(
    vehicle: tuple[VehicleLoop, Gcs],
) -> None:
    loop, gcs = vehicle
    gcs.mav.mission_count_send(1, 1, 3, MISSION)
    requests = 0
    while True:
        msg = request_or_ack(gcs, 10)
        if msg.get_type() == "MISSION_ACK":
            break
        requests += 1
        send_item(gcs, 0)  # always the first item: stale from the second request on
    assert msg.type == M.MAV_MISSION_OPERATION_CANCELLED
    # Re-requests come from the retry timer only (not one per stale item): a bounded number before the timeout.
    assert requests <= PROTOCOL_TIMEOUT_S / RETRY_S + 5
    assert loop.vehicle.mission.items == ()


@pytest.mark.parametrize("latitude", [math.nan, math.inf, -math.inf])
def test_a_legacy_mission_item_with_a_non_finite_latitude_is_refused_with_an_error_ack(
    vehicle: tuple[VehicleLoop, Gcs], latitude: float
) -> None:
    loop, gcs = vehicle
    gcs.mav.mission_count_send(1, 1, 1, MISSION)
    assert request_or_ack(gcs).seq == 0
    gcs.mav.mission_item_send(1, 1, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_WAYPOINT, 1, 1, 0, 0.5, 0,
                              math.nan, latitude, LON * 1e-7, 3.0, MISSION)  # fmt: skip
    ack = gcs.wait("MISSION_ACK", 5)
    assert ack.type not in (M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_OPERATION_CANCELLED)
    assert loop.vehicle.mission.items == ()


@pytest.mark.parametrize(
    ("mission_type", "result"),
    [
        (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_ACCEPTED),
        (M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_ACCEPTED),
        (M.MAV_MISSION_TYPE_RALLY, M.MAV_MISSION_ACCEPTED),
        (M.MAV_MISSION_TYPE_ALL, M.MAV_MISSION_ACCEPTED),
        (200, M.MAV_MISSION_UNSUPPORTED),
    ],
)
def test_clearing_answers_by_mission_type(vehicle: tuple[VehicleLoop, Gcs], mission_type: int, result: int) -> None:
    loop, gcs = vehicle
    gcs.mav.mission_clear_all_send(1, 1, mission_type)
    assert gcs.wait("MISSION_ACK", 5).type == result


def test_mission_item_reached_is_repeated(vehicle: tuple[VehicleLoop, Gcs]) -> None:
    """A station that lost the one MISSION_ITEM_REACHED still hears it: it is sent again, as PX4 does."""
    loop, gcs = vehicle
    upload(gcs, 1)
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    assert gcs.command(M.MAV_CMD_MISSION_START, 0, 0).result == M.MAV_RESULT_ACCEPTED
    gcs.wait("MISSION_ITEM_REACHED", 60, lambda m: m.seq == 0)
    repeats = [m for m in gcs.collect(3.0) if m.get_type() == "MISSION_ITEM_REACHED" and m.seq == 0]
    assert len(repeats) >= 3
