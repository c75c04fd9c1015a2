"""Conformance of ``dscquad sitl --protocol ardupilot-json`` with ArduPilot's SIM_JSON physics backend.

The flight stack's side (ArduPilot's servo packets, libraries/SITL/SIM_JSON.cpp) is played over UDP on
127.0.0.1: one JSON line per new frame_count, a repeated frame does not step, units and frames of the
answer, where motor 1 of ArduPilot's quad-X is, and bad packets refused with a count.
"""

from __future__ import annotations

import json
import math
import socket
import threading
from collections.abc import Iterator
from typing import Any

import pytest

from dscquad.geo import GeoOrigin
from dscquad.types import RunOutcome
from mavlink_bridge.ardupilot_json import MAGIC_16, MAGIC_32, PACKET_16, PACKET_32, ArdupilotJsonPhysics
from mavlink_bridge.px4_sim.simulator_side import SimulatorRun
from mavlink_bridge.px4_sim.stream import Listener
from missions.interop_sitl import sensor_simulator
from missions.scenario import parse

DT_S = 0.002
HOVER_PWM = 1000 + round(1000 * math.sqrt(2.0 * 9.81 / (4 * 1e-5)) / 1000.0)  # the paper's plant, u = w / w_max


class ArduPilot:
    """The physics in a thread; this side sends servo packets as ArduPilot does."""

    def __init__(self, steps: int = 1000, timeout_s: float = 1.5) -> None:
        doc = {
            "scenario": {"name": "json", "duration_s": 2.0, "dt_s": DT_S},
            "reference": {"kind": "hold"},
            "airframe": {"geometry": "x", "motor_order": "ardupilot"},
        }
        self.listener = Listener("udp:127.0.0.1:0", 1, 1)
        sim = sensor_simulator(parse(doc, "json.toml"), False, GeoOrigin())
        self.physics = ArdupilotJsonPhysics(
            sim, self.listener.sock, GeoOrigin(), steps, timeout_s=timeout_s, connect_timeout_s=timeout_s
        )
        self.result: SimulatorRun | None = None
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(3.0)
        self.count = 0

    def _serve(self) -> None:
        self.result = self.physics.run()

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.listener.address)

    def frame(self, pwm: tuple[int, ...] = (HOVER_PWM,) * 4, *, repeat: bool = False) -> dict[str, Any]:
        if not repeat:
            self.count += 1
        self.send(PACKET_16.pack(MAGIC_16, 500, self.count, *pwm, *([0] * (16 - len(pwm)))))
        data, _ = self.sock.recvfrom(65535)
        text = data.decode()
        assert text.startswith("\n") and text.endswith("\n") and text.count("\n") == 2
        doc: dict[str, Any] = json.loads(text)
        return doc

    def silent(self, timeout_s: float = 0.3) -> bool:
        self.sock.settimeout(timeout_s)
        try:
            self.sock.recvfrom(65535)
            return False
        except TimeoutError:
            return True
        finally:
            self.sock.settimeout(3.0)

    def close(self) -> SimulatorRun:
        self.thread.join(10.0)
        assert not self.thread.is_alive()
        self.sock.close()
        self.listener.close()
        assert self.result is not None
        return self.result


@pytest.fixture
def ap() -> Iterator[ArduPilot]:
    a = ArduPilot()
    yield a
    a.close()


def test_each_new_frame_steps_once_and_a_repeated_frame_does_not(ap: ArduPilot) -> None:
    a = ap.frame()
    b = ap.frame()
    assert b["timestamp"] - a["timestamp"] == pytest.approx(DT_S)
    again = ap.frame(repeat=True)
    assert again == b  # the same answer, no step
    c = ap.frame()
    assert c["timestamp"] - b["timestamp"] == pytest.approx(DT_S)
    assert ap.physics.stats["repeated"] == 1 and ap.physics.stats["frames"] == 3


def test_the_answer_carries_units_and_frames_of_sim_json(ap: ArduPilot) -> None:
    for _ in range(50):
        doc = ap.frame()
    assert set(doc) == {"timestamp", "imu", "position", "velocity", "quaternion"}
    assert doc["imu"]["accel_body"][2] == pytest.approx(-9.81, abs=0.05)  # FRD specific force at hover, m/s^2
    assert doc["quaternion"] == pytest.approx([1.0, 0.0, 0.0, 0.0])  # body->NED, level, nose north
    pwm = 1000 + round(1.1 * (HOVER_PWM - 1000))
    for _ in range(100):  # 0.2 s at (1.1 w_hover)^2 climbs: NED velocity and position go negative in down
        doc = ap.frame((pwm,) * 4)
    assert doc["velocity"][2] == pytest.approx(-0.21 * 9.81 * 0.2, rel=0.1)  # m/s
    assert doc["position"][2] < -0.03  # m, up is negative


def test_motor_1_of_an_ardupilot_quad_x_is_front_right_and_spins_ccw(ap: ArduPilot) -> None:
    ap.frame()
    for _ in range(40):
        doc = ap.frame((HOVER_PWM + 30, HOVER_PWM, HOVER_PWM, HOVER_PWM))
    p, q, r = doc["imu"]["gyro"]
    assert p < 0 and q > 0 and r > 0  # right side up, nose up, clockwise seen from above


def test_bad_packets_are_refused_with_a_count_and_the_run_goes_on(ap: ArduPilot) -> None:
    ap.frame()
    ap.send(b"\x01\x02\x03")  # too short
    ap.send(PACKET_16.pack(12345, 500, 99, *([1500] * 16)))  # wrong magic
    ap.send(PACKET_16.pack(MAGIC_16, 500, 100, *([1500] * 16))[:-2])  # 16-channel magic, 38 bytes
    assert ap.silent()
    doc = ap.frame((2500, HOVER_PWM, HOVER_PWM, HOVER_PWM))  # out of [1000, 2000]: answered, not applied
    assert "timestamp" in doc
    ap.count += 1
    ap.send(PACKET_32.pack(MAGIC_32, 500, ap.count, *([HOVER_PWM] * 4), *([0] * 28)))  # 32 channels are fine
    ap.sock.recvfrom(65535)
    s = ap.physics.stats
    assert (s["malformed"], s["wrong_magic"], s["refused_pwm"], s["frames"]) == (2, 1, 1, 3)


def test_a_silent_ardupilot_ends_the_run_naming_it() -> None:
    a = ArduPilot(timeout_s=0.5)
    a.frame()
    result = a.close()
    assert result.outcome is RunOutcome.PEER_LOST and "ArduPilot went silent" in result.detail
