"""Missions survive lossy links (docs/reliability.md, "Lossy links"): the scripting API (missions.api.Drone)
and MAVSDK fly a whole mission through :class:`faults.proxy.LossyProxy` at 5 % and 20 % loss each way (plus
a little duplication and reordering), against the live in-process vehicle.  Seeds are fixed: a failure
names the seed that reproduces the proxy's decisions.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Awaitable, Callable

import pytest
from vehicle_helpers import deg_offset, free_udp_port, live_vehicle

from faults.proxy import Faults, LossyProxy
from mavlink_bridge.services.missions import PROTOCOL_TIMEOUT_S
from missions.api import Drone, Land, LandedState, Waypoint

pytestmark = pytest.mark.slow

#: How many times the MAVSDK script calls an action or an upload that timed out (each call is MAVSDK's 3 tries).
MAVSDK_ATTEMPTS = 5

#: (loss each way, seed): the campaign of docs/reliability.md.
CAMPAIGN = [(0.05, 1), (0.20, 2), (0.20, 3), (0.20, 4)]


def faults(loss: float) -> Faults:
    return Faults(loss=loss, duplicate=0.02, reorder=0.02, jitter_s=0.002)


@pytest.mark.parametrize(("loss", "seed"), CAMPAIGN, ids=[f"loss{int(p * 100)}-seed{s}" for p, s in CAMPAIGN])
def test_the_scripting_api_flies_a_mission_through_a_lossy_link(loss: float, seed: int) -> None:
    client = free_udp_port()
    with LossyProxy(client, faults(loss), seed) as proxy, live_vehicle(speed=3.0, gcs_port=proxy.vehicle_port) as loop:
        with Drone.connect(f"udpin:127.0.0.1:{client}", timeout_s=30) as drone:
            drone.wait_ready(60)
            drone.arm()
            drone.takeoff(3.0, timeout_s=60)
            drone.run_mission([Waypoint(3.0, 0.0, -3.0), Waypoint(3.0, 3.0, -3.0), Land()], timeout_s=120)
            t = drone.wait_landed(60)
        retries = loop.endpoint.stats.command_retries
        print(f"Drone through {loss:.0%} loss, seed {seed}: {proxy.stats}; {retries} command retries answered")
        assert t.landed_state is LandedState.ON_GROUND and not t.armed
        assert math.hypot(t.north_m - 3.0, t.east_m - 3.0) < 0.5
        assert not loop.vehicle.armed
        # The link really was lossy (the vehicle's side sends thousands of datagrams: its loss rate is measurable).
        down = proxy.stats.to_client
        assert down.dropped / down.received == pytest.approx(loss, abs=0.02)
        assert proxy.stats.to_vehicle.received > 0


@pytest.mark.parametrize("loss", [0.05, 0.20], ids=["loss5", "loss20"])
def test_mavsdk_flies_a_mission_through_a_lossy_link(loss: float) -> None:
    mavsdk = pytest.importorskip("mavsdk", reason="MAVSDK-Python not installed (pip install -e '.[clients]')")
    from mavsdk.mission import MissionItem, MissionPlan

    client, grpc_port = free_udp_port(), free_udp_port()
    log: list[str] = []

    async def again_on_timeout(what: str, call: Callable[[], Awaitable[object]], pause_s: float = 0.0) -> None:
        # MAVSDK sends a command three times, 0.5 s apart, then gives up with TIMEOUT: at 20 % loss each way a
        # round trip fails 36 % of the time, so about 1 command in 21 times out however the vehicle behaves.
        # A script for a lossy link calls again, as this one does (the vehicle answers a repeat as the first);
        # an upload again after the vehicle has dropped the stale one (as PX4, it refuses a second MISSION_COUNT
        # in the middle of a transfer, and times the transfer out after PROTOCOL_TIMEOUT_S).
        for attempt in range(1, MAVSDK_ATTEMPTS + 1):
            try:
                await call()
                return
            except (mavsdk.action.ActionError, mavsdk.mission.MissionError) as exc:
                if not str(exc).startswith("TIMEOUT") or attempt == MAVSDK_ATTEMPTS:
                    raise
                log.append(f"{what} timed out, called again")
                await asyncio.sleep(pause_s)

    async def fly() -> None:
        drone = mavsdk.System(port=grpc_port)
        await drone.connect(system_address=f"udpin://127.0.0.1:{client}")
        try:
            async for st in drone.core.connection_state():
                if st.is_connected:
                    break
            async for health in drone.telemetry.health():
                if health.is_global_position_ok and health.is_home_position_ok and health.is_armable:
                    break
            await again_on_timeout("arm", drone.action.arm)
            await again_on_timeout("takeoff", drone.action.takeoff)
            async for pos in drone.telemetry.position():
                if pos.relative_altitude_m > 2.2:
                    break
            log.append("took off")
            home = None
            async for h in drone.telemetry.home():
                home = h
                break
            assert home is not None
            items = []
            for dn, de in ((3.0, 0.0), (3.0, 3.0)):
                dlat, dlon = deg_offset(home.latitude_deg, dn, de)
                items.append(MissionItem(home.latitude_deg + dlat, home.longitude_deg + dlon, 3.0, 2.0, False,
                                         math.nan, math.nan, MissionItem.CameraAction.NONE, math.nan, math.nan,
                                         math.nan, math.nan, math.nan, MissionItem.VehicleAction.NONE))  # fmt: skip
            plan = MissionPlan(items)
            await again_on_timeout("upload", lambda: drone.mission.upload_mission(plan), PROTOCOL_TIMEOUT_S + 1)
            log.append("uploaded")
            await again_on_timeout("start", drone.mission.start_mission)
            async for progress in drone.mission.mission_progress():
                if progress.current == progress.total == 2:
                    break
            log.append("mission finished")
            await again_on_timeout("land", drone.action.land)
            async for armed in drone.telemetry.armed():
                if not armed:
                    break
            log.append("landed and disarmed")
        finally:
            drone._stop_mavsdk_server()

    with LossyProxy(client, faults(loss), seed=7) as proxy, live_vehicle(speed=2.0, api_port=proxy.vehicle_port):
        try:
            asyncio.run(asyncio.wait_for(fly(), 180))
        except TimeoutError:
            pytest.fail(f"MAVSDK flight at {loss:.0%} loss timed out after {log}")
        print(f"MAVSDK through {loss:.0%} loss, seed 7: {proxy.stats}; {log}")
        assert log[-1] == "landed and disarmed"
        assert proxy.stats.to_client.dropped > 0 and proxy.stats.to_vehicle.dropped > 0
