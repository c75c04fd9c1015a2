"""A scripted simulator for the control link: states (ODOMETRY) or sensor ticks (HIL_SENSOR) as a test says.

It binds its own port (what the autopilot's ``--sitl-port`` pins), sends each step to the autopilot's
simulator port, and keeps the times the autopilot answered.  Unlike ``dscquad sitl`` it can lie: non-finite
values, stale time stamps, a clock that starts again.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from dscquad.sensor_types import ImuSample, SensorSamples
from dscquad.types import VehicleState
from mavlink_bridge import codec, sensor_codec

HOST = "127.0.0.1"
DT_US = 2000
REST = VehicleState(0, *([0.0] * 12))
GRAVITY_M_S2 = 9.80665


class FakeSimulator:
    """States or HIL_SENSOR ticks of a vehicle at rest to ``127.0.0.1:ap_port``; answers counted."""

    def __init__(self, ap_port: int, *, hil: bool = False) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((HOST, 0))
        self.sock.setblocking(False)
        self.port = int(self.sock.getsockname()[1])
        self.ap = (HOST, ap_port)
        self.hil = hil
        self.framer = sensor_codec.SensorFramer(1, 51)
        self.time_us = 0
        self.answered: set[int] = set()

    def frame(self, time_us: int, **override: Any) -> bytes:
        """The step at ``time_us``: a state at rest, or an IMU tick at rest; ``override`` sets fields."""
        if not self.hil:
            return self.framer.state(REST._replace(time_us=time_us, **override))
        imu = ImuSample(time_us, 0.0, 0.0, 0.0, 0.0, 0.0, -GRAVITY_M_S2)._replace(**override)
        return self.framer.hil_sensor(time_us, SensorSamples(imu=imu))

    def send(self, n: int, *, stamped_us: int | None = None, **override: Any) -> None:
        """``n`` steps, one apart from the last (or all at ``stamped_us``), about 1 ms of wall time each."""
        for _ in range(n):
            if stamped_us is None:
                self.time_us += DT_US
            self.sock.sendto(self.frame(self.time_us if stamped_us is None else stamped_us, **override), self.ap)
            self.drain(0.001)

    def drain(self, seconds: float) -> None:
        """Read the answers that came, then wait out ``seconds``."""
        deadline = time.monotonic() + seconds
        while True:
            try:
                data, _ = self.sock.recvfrom(4096)
            except (TimeoutError, BlockingIOError):
                left = deadline - time.monotonic()
                if left <= 0:
                    return
                time.sleep(left)
                continue
            if codec.frame_msgid(data) == codec.HIL_ACTUATOR_CONTROLS_ID:
                msg = codec.decode_command(data, 1.0)
                if msg is not None:
                    self.answered.add(msg.time_us)

    def wait_answered(self, time_us: int, timeout_s: float = 10.0) -> bool:
        """Read answers until the step at ``time_us`` is answered (True) or ``timeout_s`` has passed (False): an
        autopilot process short of CPU may answer the last of 2,000 frames well after it was sent."""
        deadline = time.monotonic() + timeout_s
        while time_us not in self.answered:
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            self.drain(min(left, 0.05))
        return True

    def close(self) -> None:
        self.sock.close()


def start_autopilot(tmp_path: Path, sim: FakeSimulator, *args: str) -> tuple[subprocess.Popen[bytes], Path]:
    """``python -m autopilot nominal`` pinned to ``sim`` (its log in tmp_path/autopilot.npz), once it listens."""
    err = tmp_path / "autopilot.err"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    with err.open("wb") as f:
        proc = subprocess.Popen(
            [sys.executable, "-m", "autopilot", "nominal", "--sitl-port", str(sim.port), "--timeout", "10",
             "--log", str(tmp_path / "autopilot.npz"), *args],
            stdout=subprocess.DEVNULL, stderr=f, env=env,
        )  # fmt: skip
    deadline = time.monotonic() + 60
    while "listening on" not in err.read_text():
        assert proc.poll() is None and time.monotonic() < deadline, err.read_text()
        time.sleep(0.05)
    return proc, err


def log_stats(tmp_path: Path) -> dict[str, float]:
    with np.load(tmp_path / "autopilot.npz") as log:
        return dict(zip(log["stats_keys"].tolist(), log["stats"].tolist()))


def stop(proc: subprocess.Popen[bytes]) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        return proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)


def vehicle_options(instance: int, gcs_port: int, api_port: int) -> list[str]:
    """The autopilot's options to be a vehicle (system id 1) on ``instance`` talking to these two ports."""
    return ["--gcs", "--instance", str(instance), "--gcs-port", str(gcs_port), "--api-port", str(api_port - instance),
            "--sysid", "1"]  # fmt: skip
