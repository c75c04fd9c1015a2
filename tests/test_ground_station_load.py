"""The ground-station services keep going under load on any socket (docs/reliability.md, "Ground stations").

The autopilot serves ground stations between simulator datagrams.  Junk arriving on the simulator port
(with the simulator silent), or a flood on a ground-station port, must not stop the vehicle's HEARTBEAT
and telemetry.  Each assertion is a bounded wait for the next message, not a rate counted against the
wall clock: the nominal HEARTBEAT period is 1 s, the bound several times that.
"""

from __future__ import annotations

import contextlib
import random
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from vehicle_helpers import Gcs, free_instance, free_udp_port

from mavlink_bridge import mavlink as M
from mavlink_bridge.link import SIM_PORT

pytestmark = pytest.mark.slow
HOST = "127.0.0.1"
#: The longest a HEARTBEAT may take to follow the previous one (nominal 1 s) on a loaded 2-core machine.
HEARTBEAT_BOUND_S = 4.0


class Flood(threading.Thread):
    """``rate_hz`` datagrams a second of seeded junk (random bytes and broken MAVLink frames) to ``port``."""

    def __init__(self, port: int, rate_hz: float, seed: int) -> None:
        super().__init__(daemon=True)
        self.port, self.rate_hz = port, rate_hz
        self.rng = random.Random(seed)
        self.sent = 0
        self.stop = threading.Event()

    def junk(self) -> bytes:
        r = self.rng
        if r.random() < 0.5:
            return r.randbytes(r.randrange(1, 300))
        frame = bytearray(M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(M.MAVLink(None, 255, 190)))
        frame[r.randrange(len(frame))] ^= 1 << r.randrange(8)  # one bit off: a bad CRC (or worse)
        return bytes(frame)

    def run(self) -> None:
        batch = max(1, int(self.rate_hz / 100))
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            while not self.stop.is_set():
                for _ in range(batch):
                    try:
                        s.sendto(self.junk(), (HOST, self.port))
                        self.sent += 1
                    except OSError:
                        pass
                time.sleep(0.01)


@contextlib.contextmanager
def flooding(port: int, rate_hz: float, seed: int) -> Iterator[Flood]:
    f = Flood(port, rate_hz, seed)
    f.start()
    try:
        yield f
    finally:
        f.stop.set()
        f.join(5)


def heartbeats_keep_coming(gcs: Gcs, n: int) -> None:
    gcs.wait("HEARTBEAT", 20)
    for _ in range(n):
        gcs.wait("HEARTBEAT", HEARTBEAT_BOUND_S)  # AssertionError names the gap if one is missing


def test_junk_on_the_simulator_port_does_not_starve_the_ground_station(tmp_path: Path) -> None:
    """Issue 10 item 2: the simulator is silent and 2,000 junk datagrams/s arrive on its port."""
    n = free_instance()
    gcs_port = free_udp_port()
    err = tmp_path / "autopilot.stderr"
    with open(err, "wb") as fh:
        ap = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "autopilot",
                "nominal",
                "--gcs",
                "--instance",
                str(n),
                "--gcs-port",
                str(gcs_port),
                "--api-port",
                str(free_udp_port() - n),
                "--connect-timeout",
                "120",
            ],  # fmt: skip
            cwd=tmp_path,
            stderr=fh,
        )
    gcs = Gcs(gcs_port)
    try:
        gcs.wait("HEARTBEAT", 30)
        with flooding(SIM_PORT + n, 2000.0, seed=2) as flood:
            heartbeats_keep_coming(gcs, 5)
            gcs.wait("SYS_STATUS", HEARTBEAT_BOUND_S)
        assert flood.sent > 1000
        assert ap.poll() is None, err.read_text()
    finally:
        gcs.close()
        ap.terminate()
        ap.wait(15)


def test_a_flood_on_a_ground_station_port_does_not_stop_the_other_link_or_the_simulation() -> None:
    from vehicle_helpers import live_vehicle

    with live_vehicle(speed=1.0) as loop:
        gcs = Gcs(loop.gcs_port)
        try:
            gcs.wait("HEARTBEAT", 20)
            api = loop.endpoint.addresses()["api"][1]
            gcs_local = loop.endpoint.addresses()["gcs"][1]
            t0 = loop.sim_time_s
            with flooding(api, 5000.0, seed=3), flooding(gcs_local, 5000.0, seed=4):
                # The loop shares this process (and its GIL) with both floods: it runs slower than 1x, so the
                # heartbeats are counted in its own time, where none may be missing (1 Hz), not in wall time.
                gcs.wait("HEARTBEAT", 20)
                first_s = loop.sim_time_s
                for _ in range(5):
                    gcs.wait("HEARTBEAT", 20)
                span_s = loop.sim_time_s - first_s
                assert gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION).result == 0
            assert span_s < 6.5, span_s  # five more at 1 Hz: 4 to 5 s of the vehicle's time, none lost
            assert loop.sim_time_s - t0 > 4.0  # the simulation went on
            assert loop.running
        finally:
            gcs.close()
