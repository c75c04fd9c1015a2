"""The client side of signing holds as the vehicle side does (docs/reliability.md, "Client signing").

The campaign's attacks, with no key: one HEARTBEAT with the vehicle's sysid, link 1, a wrong key and the
timestamp 2^48 - 2 stopped the signed client (pymavlink's check stores the timestamp before it checks the
signature); across a fleet sharing one key, vehicle A's signed HEARTBEAT relayed to B's API port made the
operator's client for B learn A, and its arm() armed A.
"""

from __future__ import annotations

import time

import pytest
from vehicle_helpers import free_udp_port, live_vehicle, wait_for

from faults.proxy import Faults, LossyProxy
from mavlink_bridge import mavlink as M
from mavlink_bridge.signing import vehicle_key
from missions.api import ConnectTimeout, Drone
from missions.fly import _commands, build_parser
from missions.scenario import load_scenario

KEY = bytes(range(32))


def _forged_heartbeat(sysid: int, link_id: int, timestamp: int) -> bytes:
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=1)
    mav.signing.secret_key = bytes(32)  # not the key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = timestamp
    hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, M.MAV_STATE_ACTIVE, 3)
    return bytes(hb.pack(mav))


def _received_in(drone: Drone, seconds: float) -> int:
    link = drone.client.link
    before = link._n
    time.sleep(seconds)
    return link._n - before


def test_one_forged_frame_stamped_far_ahead_does_not_blind_the_signed_client() -> None:
    api = free_udp_port()
    with live_vehicle(speed=1.0, api_port=api, signing_key=KEY, signing_clock=time.time) as loop:
        drone = Drone.connect(f"udpin:127.0.0.1:{api}", signing_key=KEY, timeout_s=20)
        try:
            assert _received_in(drone, 1.0) > 10
            import socket

            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                s.sendto(_forged_heartbeat(loop.endpoint.sysid, 1, 2**48 - 2), ("127.0.0.1", api))
            assert _received_in(drone, 2.0) > 20  # 0 before: every genuine message was "older" than the forgery
            assert drone.get_param("MPC_XY_VEL_MAX") > 0  # and it still commands
        finally:
            drone.close()


@pytest.mark.parametrize("how", ["sysid", "per-vehicle key"])
def test_a_client_for_vehicle_b_neither_learns_nor_commands_vehicle_a_relayed_to_its_port(how: str) -> None:
    """The relay needs no key: it forwards A's signed traffic to B's API port and back."""
    client_port = free_udp_port()
    key_a = KEY if how == "sysid" else vehicle_key(KEY, 1)
    key_b = KEY if how == "sysid" else vehicle_key(KEY, 2)
    with (
        LossyProxy(client_port, Faults(), seed=1) as relay,
        live_vehicle(
            speed=1.0, api_port=relay.vehicle_port, signing_key=key_a, signing_clock=time.time, sysid=1
        ) as vehicle_a,
    ):
        with pytest.raises(ConnectTimeout):
            Drone.connect(f"udpin:127.0.0.1:{client_port}", signing_key=key_b, timeout_s=3.0,
                          sysid=2 if how == "sysid" else None)  # fmt: skip
        assert relay.stats.to_client.received > 0  # A's traffic did reach the client's port
        assert not vehicle_a.vehicle.armed


def test_a_client_pins_its_vehicle_and_drops_a_second_one_on_its_port() -> None:
    """Two vehicles send to one client port: the client commands the first it heard, and only it."""
    api = free_udp_port()
    with live_vehicle(speed=1.0, api_port=api, sysid=1) as first:
        drone = Drone.connect(f"udpin:127.0.0.1:{api}", timeout_s=20)
        try:
            drone.wait_ready(20)
            # Instance 1 sends its API link to api_port + 1: api - 1 puts it on this client's port too.
            with live_vehicle(speed=1.0, api_port=api - 1, sysid=2, instance=1) as second:
                before = drone.client.link.foreign
                wait_for(lambda: drone.client.link.foreign > before + 20, 20, "the second vehicle's messages")
                assert drone.client.link.target[0] == 1  # the second one's messages, dropped: still the first
                drone.arm()  # the client's command goes to the first vehicle, and only to it
                assert first.vehicle.armed
                second_armed = second.vehicle.armed
            assert not second_armed
            assert first.vehicle.params.get("MPC_XY_VEL_MAX") == drone.get_param("MPC_XY_VEL_MAX")
        finally:
            drone.close()


@pytest.mark.parametrize(("extra", "per_vehicle"), [([], True), (["--shared-signing-key"], False)])
def test_fly_count_n_gives_each_vehicle_its_own_key_unless_asked_to_share(extra: list[str], per_vehicle: bool) -> None:
    args = build_parser().parse_args(["nominal", "--count", "2", "--signing-key", "k.key", *extra])
    scenario = load_scenario("nominal")
    from dscquad.geo import GeoOrigin

    ap_cmd, _ = _commands(args, scenario, 1, GeoOrigin(), None, 40000)
    assert ("--key-per-vehicle" in ap_cmd) is per_vehicle
    assert vehicle_key(KEY, 1) != vehicle_key(KEY, 2) != KEY
