"""dscquad's plant as ArduPilot's JSON SITL physics (libraries/SITL/SIM_JSON.cpp; ``sim_vehicle.py -f JSON``).

ArduPilot (``arducopter --model JSON:127.0.0.1``) sends binary servo packets to UDP 9002 (+10 per instance),
little-endian::

    uint16 magic = 18458, uint16 frame_rate, uint32 frame_count, uint16 pwm[16]    (40 bytes)
    uint16 magic = 29569, uint16 frame_rate, uint32 frame_count, uint16 pwm[32]    (72 bytes, SERVO_32_ENABLE)

The physics answers each *new* frame_count, to the address the packet came from, with one JSON line
(preceded and ended by "\\n"): ``timestamp`` (s of physics time), ``imu.gyro`` (body FRD rad/s),
``imu.accel_body`` (body FRD specific force m/s^2, (0, 0, -g) at rest), ``position`` and ``velocity`` (NED m,
m/s from the origin), ``quaternion`` (w, x, y, z, body->NED).  A repeated frame_count gets the last line again
and does not step the physics (ArduPilot re-sends a frame after 10 s without an answer).

PWM 1000-2000 us is u 0-1 (MOT_PWM_MIN/MAX), channels 1-4 the motors in the airframe's order (ArduPilot's
for ``motor_order = "ardupilot"``); the airframe's ``command`` turns u into rotor speed.  A packet that is not
40 or 72 bytes, has another magic, or a motor PWM outside [1000, 2000] (0, an output that is off, is u = 0) is
refused and counted; the run goes on with the last good command.
"""

from __future__ import annotations

import json
import math
import select
import socket
import struct
import time
from collections.abc import Callable

from dscquad.conventions import euler_to_quaternion
from dscquad.geo import GeoOrigin
from dscquad.types import MotorCommand
from mavlink_bridge.px4_sim.simulator_side import SimulatorRun
from sitl.loop import PeerLost, TruthLog, run_steps, step_plant, unit_speeds
from sitl.model import ModelDiverged
from sitl.simulator import Simulator

MAGIC_16, MAGIC_32 = 18458, 29569
_HEAD = struct.Struct("<HHI")
PACKET_16 = struct.Struct("<HHI16H")
PACKET_32 = struct.Struct("<HHI32H")
PWM_MIN_US, PWM_MAX_US = 1000, 2000


class ServoPacket:
    """One decoded servo packet."""

    __slots__ = ("frame_rate_hz", "frame_count", "pwm_us")

    def __init__(self, frame_rate_hz: int, frame_count: int, pwm_us: tuple[int, ...]) -> None:
        self.frame_rate_hz = frame_rate_hz
        self.frame_count = frame_count
        self.pwm_us = pwm_us


class BadServoPacket(ValueError):
    """Why a datagram is not a servo packet; its ``kind`` is the counter it goes to."""

    def __init__(self, kind: str, text: str) -> None:
        super().__init__(text)
        self.kind = kind


def decode_servo_packet(data: bytes) -> ServoPacket:
    """A servo packet, or BadServoPacket (``malformed``: wrong size; ``wrong_magic``).

    >>> p = decode_servo_packet(PACKET_16.pack(MAGIC_16, 400, 7, *([1500] * 16)))
    >>> p.frame_rate_hz, p.frame_count, p.pwm_us[:2]
    (400, 7, (1500, 1500))
    """
    if len(data) < _HEAD.size:
        raise BadServoPacket("malformed", f"{len(data)} bytes: shorter than a servo packet's header")
    magic, rate, count = _HEAD.unpack_from(data)
    if magic == MAGIC_16:
        layout = PACKET_16
    elif magic == MAGIC_32:
        layout = PACKET_32
    else:
        raise BadServoPacket("wrong_magic", f"magic {magic}: expected {MAGIC_16} (16 channels) or {MAGIC_32} (32)")
    if len(data) != layout.size:
        raise BadServoPacket("malformed", f"{len(data)} bytes with magic {magic}: expected {layout.size}")
    v = layout.unpack(data)
    return ServoPacket(v[1], v[2], tuple(v[3:]))


def pwm_to_unit(pwm_us: int) -> float | None:
    """u in [0, 1] of a motor's PWM (0: the output is off, u = 0); None outside [1000, 2000] us."""
    if pwm_us == 0:
        return 0.0
    if PWM_MIN_US <= pwm_us <= PWM_MAX_US:
        return (pwm_us - PWM_MIN_US) / (PWM_MAX_US - PWM_MIN_US)
    return None


def physics_line(time_s: float, gyro: tuple[float, ...], accel: tuple[float, ...], sim: Simulator) -> bytes:
    """The JSON answer to one frame (SIM_JSON's mandatory fields, attitude as a quaternion)."""
    t = sim.truth
    q = euler_to_quaternion(t.roll_rad, t.pitch_rad, t.yaw_rad)
    doc = {
        "timestamp": time_s,
        "imu": {"gyro": list(gyro), "accel_body": list(accel)},
        "position": [t.north_m, t.east_m, t.down_m],
        "velocity": [t.v_north_m_s, t.v_east_m_s, t.v_down_m_s],
        "quaternion": list(q),
    }
    return ("\n" + json.dumps(doc, separators=(",", ":"), allow_nan=False) + "\n").encode()


class ArdupilotJsonPhysics:
    """The physics side of SIM_JSON over UDP; the loop is :func:`sitl.loop.run_steps`, one frame a step."""

    def __init__(
        self,
        sim: Simulator,
        sock: socket.socket,
        origin: GeoOrigin,
        steps: int | None,
        *,
        timeout_s: float = 10.0,
        connect_timeout_s: float = 120.0,
        should_stop: Callable[[], bool] = lambda: False,
        record: bool = True,
    ) -> None:
        self.sim = sim
        self.sock = sock
        self.origin = origin
        self.steps = steps
        self.timeout_s = timeout_s
        self.connect_timeout_s = connect_timeout_s
        self.should_stop = should_stop
        self.command: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self.peer: tuple[str, int] | None = None
        self.last_count: int | None = None
        self.last_line = b""
        self.stats = {
            "frames": 0,
            "repeated": 0,
            "malformed": 0,
            "wrong_magic": 0,
            "refused_pwm": 0,
            "restarted": 0,
            "foreign": 0,
            "rate_mismatch": 0,
        }
        self.log = TruthLog(record)
        self.rows = self.log.rows
        self._rate_hz = round(1.0 / sim.model.dt_s)
        self._heard = 0.0

    def run(self) -> SimulatorRun:
        self._heard = time.monotonic()
        outcome, detail, k = run_steps(self.steps, self.should_stop, self._next)
        return SimulatorRun(outcome, detail, k, dict(self.stats))

    def _next(self, k: int) -> bool:
        """Wait (a little) for the next servo packet and answer it; True if it stepped the physics."""
        wait = self.connect_timeout_s if self.peer is None else self.timeout_s
        if not select.select([self.sock], [], [], 0.2)[0]:
            if time.monotonic() - self._heard > wait:
                who = "ArduPilot never sent a servo packet" if self.peer is None else "ArduPilot went silent"
                raise PeerLost(f"{who} for {wait:g} s (step {k})")
            return False
        data, addr = self.sock.recvfrom(65535)
        if self.peer is not None and addr != self.peer:
            self.stats["foreign"] += 1
            return False
        self._heard = time.monotonic()
        return self._frame(data, addr)

    def _frame(self, data: bytes, addr: tuple[str, int]) -> bool:
        """Handle one datagram; True if it stepped the physics."""
        try:
            pkt = decode_servo_packet(data)
        except BadServoPacket as exc:
            self.stats[exc.kind] += 1
            return False
        self.peer = addr
        if self.last_count is not None and pkt.frame_count == self.last_count:
            self.stats["repeated"] += 1  # the same frame again: the same answer, no step
            self.sock.sendto(self.last_line, addr)
            return False
        if self.last_count is not None and pkt.frame_count < self.last_count:
            self.stats["restarted"] += 1  # ArduPilot restarted its count (SITL restarted)
        self.last_count = pkt.frame_count
        self.stats["frames"] += 1
        if pkt.frame_rate_hz != self._rate_hz:
            self.stats["rate_mismatch"] += 1  # the physics steps its own dt (SIM_RATE_HZ should match: docs)
        units = [pwm_to_unit(p) for p in pkt.pwm_us[:4]]
        if any(u is None for u in units):
            self.stats["refused_pwm"] += 1
        else:
            self.command = unit_speeds(self.sim, [u for u in units if u is not None])
        sim = self.sim
        step_plant(sim, MotorCommand(sim.truth.time_us, *self.command), self.log)
        samples = sim.sample() if sim.suite is not None else None
        if samples is not None and samples.imu is not None:
            gyro, accel = samples.imu.gyro_rad_s(), samples.imu.accel_m_s2()
        else:
            t = sim.truth
            gyro, accel = (t.omega_x_rad_s, t.omega_y_rad_s, t.omega_z_rad_s), sim.model.specific_force_body()
        if not all(math.isfinite(v) for v in (*gyro, *accel)):
            raise ModelDiverged(f"non-finite IMU at t = {sim.time_us * 1e-6:.3f} s")
        self.last_line = physics_line(sim.time_us * 1e-6, gyro, accel, sim)
        self.sock.sendto(self.last_line, addr)
        return True
