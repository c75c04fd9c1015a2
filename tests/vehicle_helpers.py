"""Shared helpers for the vehicle and ground-station tests (not a test module)."""

from __future__ import annotations

import contextlib
import math
import socket
import time
from collections.abc import Callable, Iterator
from typing import Any

from autopilot.vehicle import Vehicle
from dscquad.types import VehicleState
from missions.scenario import load_scenario
from missions.vehicle_loop import VehicleLoop
from sitl.simulator import Simulator


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def free_instance() -> int:
    """An instance N (5..94) whose simulator ports 4560 + N, 4660 + N and ground-station local ports are free now."""
    from mavlink_bridge.gcs import API_LOCAL_PORT, GCS_LOCAL_PORT
    from mavlink_bridge.link import SIM_PORT, default_sitl_port

    for _ in range(100):
        n = free_udp_port() % 90 + 5
        with contextlib.ExitStack() as stack:
            try:
                for port in (SIM_PORT + n, default_sitl_port(SIM_PORT + n), GCS_LOCAL_PORT + n, API_LOCAL_PORT + n):
                    s = stack.enter_context(socket.socket(socket.AF_INET, socket.SOCK_DGRAM))
                    s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return n
    raise RuntimeError("no free instance")


@contextlib.contextmanager
def live_vehicle(
    speed: float = 1.0, *, api_port: int | None = None, gcs_port: int | None = None, **kw: Any
) -> Iterator[VehicleLoop]:
    """A running VehicleLoop on free loopback ports; ``loop.gcs_port`` is where to connect."""
    loop = VehicleLoop(
        kw.pop("scenario", "nominal"),
        speed=speed,
        gcs_port=gcs_port if gcs_port is not None else free_udp_port(),
        api_port=api_port if api_port is not None else free_udp_port(),
        gcs_local_port=0,
        api_local_port=0,
        **kw,
    )
    loop.start()
    try:
        yield loop
    finally:
        loop.stop()
    if loop.error is not None:
        raise loop.error


class Bench:
    """Simulator with ground + Vehicle stepped in this thread (pure tests, faster than real time)."""

    def __init__(self, scenario: str = "nominal", **vehicle_kw: Any) -> None:
        sc = load_scenario(scenario)
        self.sim = Simulator(sc.plant, sc.run.dt_s, sc.initial.to_state(), sc.wind, sc.noise, ground_down_m=0.0)
        self.vehicle = Vehicle(sc.nominal, sc.gains, **vehicle_kw)
        self.events: list[Any] = []
        self.refs: list[Any] = []
        self.step()

    @property
    def t(self) -> float:
        return self.sim.time_us * 1e-6

    @property
    def truth(self) -> VehicleState:
        return self.sim.truth

    def step(self) -> None:
        ref, out = self.vehicle.control(self.sim.observe())
        self.refs.append((self.t, ref))
        self.sim.advance(out.command)
        self.events.extend(self.vehicle.drain_events())

    def run(self, seconds: float, until: Callable[[], bool] | None = None) -> bool:
        """Step for up to ``seconds``; True if ``until`` became true."""
        for _ in range(int(round(seconds / self.sim.model.dt_s))):
            self.step()
            if until is not None and until():
                return True
        return until is None

    def texts(self) -> list[str]:
        return [e.text for e in self.events if hasattr(e, "text")]


def wait_for(pred: Callable[[], bool], timeout_s: float, what: str, poll_s: float = 0.05) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(poll_s)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


async def sim_sleep(loop: VehicleLoop, seconds: float, timeout_s: float = 60.0) -> None:
    """``asyncio.sleep`` for ``seconds`` of the loop's simulation time (bounded by ``timeout_s`` of wall time): a
    loaded machine runs a VehicleLoop slower than its speed, and a wall-clock wait then flies less than it means."""
    import asyncio

    deadline, until = time.monotonic() + timeout_s, loop.sim_time_s + seconds
    while loop.sim_time_s < until:
        if time.monotonic() > deadline:
            raise AssertionError(f"the vehicle's clock did not run {seconds} s within {timeout_s} s")
        await asyncio.sleep(0.02)


def deg_offset(lat_deg: float, north_m: float, east_m: float) -> tuple[float, float]:
    """Small (dlat, dlon) in degrees for a metric offset."""
    return north_m / 111194.9, east_m / (111194.9 * math.cos(math.radians(lat_deg)))


#: A test station's receive buffer (the kernel caps it at net.core.rmem_max, 4 MiB on the CI machine).
RCVBUF_BYTES = 4 << 20


class Gcs:
    """A bare pymavlink ground station on a udpin port, with bounded waits."""

    def __init__(self, port: int, sysid: int = 255, compid: int = 190, *, device: str | None = None, **kw: Any) -> None:
        """Listen on ``port`` (``udpin``), or talk to ``device`` (e.g. ``udpout:127.0.0.1:PORT``) if given."""
        from mavlink_bridge import mavutil

        self.m = mavutil.mavlink_connection(
            device or f"udpin:127.0.0.1:{port}", source_system=sysid, source_component=compid, **kw
        )
        # A test that watches the vehicle (not this socket) for seconds at 3x must not lose the ACK it then
        # waits for: the default 208 KiB hold about 200 datagrams, under a second of a 3x vehicle's streams.
        self.m.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        self.mav = self.m.mav

    def close(self) -> None:
        self.m.close()

    def wait(self, type_: str | list[str], timeout_s: float = 5.0, cond: Callable[[Any], bool] | None = None) -> Any:
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"no {type_} within {timeout_s} s")
            msg = self.m.recv_match(type=type_, blocking=True, timeout=min(left, 0.5))
            if msg is not None and (cond is None or cond(msg)):
                return msg

    def collect(self, seconds: float) -> list[Any]:
        out = []
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            msg = self.m.recv_match(blocking=True, timeout=0.1)
            if msg is not None:
                out.append(msg)
        return out

    def command(self, cmd: int, *params: float, timeout_s: float = 5.0) -> Any:
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.command_long_send(1, 1, cmd, 0, *p)
        return self.wait("COMMAND_ACK", timeout_s, lambda a: a.command == cmd)

    def command_int(self, cmd: int, frame: int, p1: float = 0, p2: float = 0, p3: float = 0, p4: float = 0,
                    x: int = 0, y: int = 0, z: float = 0, timeout_s: float = 5.0) -> Any:  # fmt: skip
        self.mav.command_int_send(1, 1, frame, cmd, 0, 0, p1, p2, p3, p4, x, y, z)
        return self.wait("COMMAND_ACK", timeout_s, lambda a: a.command == cmd)


def upload_waypoints(gcs: Gcs, home: Any, offsets_ne_m: list[tuple[float, float]], alt_m: float = 3.0) -> list:
    """Upload NAV_WAYPOINTs at (north, east) metre offsets from HOME_POSITION; returns their (lat, lon) e7."""
    from mavlink_bridge import mavlink as M

    lat0, lon0 = home.latitude * 1e-7, home.longitude * 1e-7
    wps = []
    for dn, de in offsets_ne_m:
        dlat, dlon = deg_offset(lat0, dn, de)
        wps.append((int((lat0 + dlat) * 1e7), int((lon0 + dlon) * 1e7)))
    gcs.mav.mission_count_send(1, 1, len(wps), M.MAV_MISSION_TYPE_MISSION)
    while True:
        msg = gcs.wait(["MISSION_REQUEST_INT", "MISSION_ACK"], 10)
        if msg.get_type() == "MISSION_ACK":
            assert msg.type == M.MAV_MISSION_ACCEPTED
            return wps
        x, y = wps[msg.seq]
        gcs.mav.mission_item_int_send(1, 1, msg.seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT,
                                      int(msg.seq == 0), 1, 0, 0.5, 0, math.nan, x, y, alt_m,
                                      M.MAV_MISSION_TYPE_MISSION)  # fmt: skip


async def mavsdk_take_off(drone: Any, above_m: float = 2.2) -> None:
    """MAVSDK: wait until armable, arm, take off and wait until ``above_m`` above home."""
    async for health in drone.telemetry.health():
        if health.is_armable and health.is_home_position_ok:
            break
    await drone.action.arm()
    await drone.action.takeoff()
    async for pos in drone.telemetry.position():
        if pos.relative_altitude_m > above_m:
            break
