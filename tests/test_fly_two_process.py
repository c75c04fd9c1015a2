"""`dscquad fly` as two processes (SITL with ground + autopilot with --gcs), flown by pymavlink and MAVSDK.

The same flights as tests/test_gcs_clients.py, but against the real split:
the vehicle's control loop runs in `python -m autopilot --gcs`, the physics in
`python -m sitl --ground`, and the clients see only the autopilot's MAVLink.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from vehicle_helpers import Gcs, free_udp_port, upload_waypoints

from mavlink_bridge import mavlink as M
from mavlink_bridge.px4 import AutoSubMode, MainMode

pytestmark = pytest.mark.slow


def _free_instance() -> int:
    """An instance N whose simulator port 4560+N and PX4 local ports are free right now."""
    import socket

    for _ in range(50):
        n = free_udp_port() % 90 + 5
        try:
            for port in (4560 + n, 18570 + n, 14580 + n):
                with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                    s.bind(("127.0.0.1", port))
            return n
        except OSError:
            continue
    raise RuntimeError("no free instance")


@contextlib.contextmanager
def fly(tmp_path: Path, *extra: str, api_port: int | None = None) -> Iterator[tuple[subprocess.Popen[bytes], int]]:
    gcs_port = free_udp_port()
    api = api_port if api_port is not None else free_udp_port()
    n = _free_instance()
    cmd = [sys.executable, "-m", "missions.fly", "--instance", str(n), "--gcs-port", str(gcs_port)]
    cmd += ["--api-port", str(api - n), "--sysid", "1", *extra]
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        yield proc, gcs_port
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)
        if proc.stdout is not None:
            proc.stdout.close()


def test_pymavlink_flies_the_two_process_vehicle(tmp_path: Path) -> None:
    with fly(tmp_path, "--speed", "2") as (proc, gcs_port):
        gcs = Gcs(gcs_port)
        try:
            hb = gcs.wait("HEARTBEAT", 20)
            assert hb.autopilot == M.MAV_AUTOPILOT_PX4 and hb.type == M.MAV_TYPE_QUADROTOR
            gcs.wait("SYS_STATUS", 10)
            # The state stream from the SITL reaches the vehicle: position is reported, on the ground.
            gcs.wait("EXTENDED_SYS_STATE", 10, lambda m: m.landed_state == M.MAV_LANDED_STATE_ON_GROUND)
            deadline = time.monotonic() + 20
            while True:
                ack = gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                if ack.result == M.MAV_RESULT_ACCEPTED or time.monotonic() > deadline:
                    break
                time.sleep(0.5)  # pre-arm checks may need the first telemetry
            assert ack.result == M.MAV_RESULT_ACCEPTED
            nan = math.nan
            assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, nan).result == M.MAV_RESULT_ACCEPTED
            gcs.wait("GLOBAL_POSITION_INT", 30, lambda m: m.relative_alt > 2300)
            home = gcs.wait("HOME_POSITION", 20)
            wps = upload_waypoints(gcs, home, [(4.0, 0.0), (4.0, 4.0)])
            ack = gcs.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MainMode.AUTO,
                              AutoSubMode.MISSION)  # fmt: skip
            assert ack.result == M.MAV_RESULT_ACCEPTED
            assert gcs.wait("MISSION_ITEM_REACHED", 60, lambda m: m.seq == len(wps) - 1).seq == 1
            assert gcs.command(M.MAV_CMD_NAV_LAND).result == M.MAV_RESULT_ACCEPTED
            gcs.wait("EXTENDED_SYS_STATE", 40, lambda m: m.landed_state == M.MAV_LANDED_STATE_ON_GROUND)
            gcs.wait("HEARTBEAT", 20, lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            g = gcs.wait("GLOBAL_POSITION_INT", 5)
            assert abs(g.relative_alt) < 100  # on the ground plane, not through it
        finally:
            gcs.close()
        assert proc.poll() is None, "fly stopped by itself"
    assert proc.returncode == 0


def test_mavsdk_flies_the_two_process_vehicle(tmp_path: Path) -> None:
    mavsdk = pytest.importorskip("mavsdk", reason="MAVSDK-Python not installed (pip install -e '.[clients]')")
    api = free_udp_port()
    grpc_port = free_udp_port()
    seen: list[str] = []

    async def script() -> None:
        drone = mavsdk.System(port=grpc_port)
        await drone.connect(system_address=f"udpin://127.0.0.1:{api}")
        try:
            await fly_and_land(drone)
        finally:
            drone._stop_mavsdk_server()

    async def fly_and_land(drone: Any) -> None:
        async for st in drone.core.connection_state():
            if st.is_connected:
                break
        async for health in drone.telemetry.health():
            if health.is_global_position_ok and health.is_home_position_ok and health.is_armable:
                break
        seen.append("healthy")
        await drone.action.arm()
        await drone.action.takeoff()
        async for pos in drone.telemetry.position():
            if pos.relative_altitude_m > 2.2:
                break
        seen.append("took off")
        await drone.action.land()
        async for in_air in drone.telemetry.in_air():
            if not in_air:
                break
        async for armed in drone.telemetry.armed():
            if not armed:
                break
        seen.append("landed and disarmed")

    with fly(tmp_path, "--speed", "2", api_port=api):
        asyncio.run(asyncio.wait_for(script(), timeout=120))
    assert seen == ["healthy", "took off", "landed and disarmed"]
