"""Codecs between dscquad's named values and MAVLink messages on the SITL link.

Control path (SITL <-> autopilot), one MAVLink 2 packet per UDP datagram:

* **state**, SITL -> autopilot: ``ODOMETRY`` every step.  ``time_usec`` is the
  simulation time in integer microseconds (ATTITUDE/LOCAL_POSITION_NED carry
  only 1 ms ``time_boot_ms``, too coarse).  ``frame_id`` = ``child_frame_id`` =
  MAV_FRAME_LOCAL_NED: position *and* velocity are NED (world), the
  quaternion is body FRD -> NED built from the Z-Y-X Euler angles, and the
  rates are body-frame omega.  Covariances are unknown (first element NaN).
  (PX4 sends its twist in MAV_FRAME_BODY_FRD; we keep the velocity in NED,
  the paper's state, so that it crosses the link without a rotation, and say
  so with child_frame_id.  The rates are body rates either way.)
* **command**, autopilot -> SITL: ``HIL_ACTUATOR_CONTROLS``, as PX4 sends to
  its simulators.  ``time_usec`` echoes the state it answers;
  ``controls[i] = omega_i / full_scale_rad_s`` for motors 1..4 (so 0 is a
  stopped motor and 1 is ``full_scale_rad_s``, the nominal omega_max);
  channels 5..16 are zero.  ``mode`` carries MAV_MODE_FLAG_SAFETY_ARMED when
  any motor is commanded to spin.
* **end of run**: a ``HEARTBEAT`` with ``system_status = MAV_STATE_POWEROFF``
  from either side means "I am stopping".

Both messages carry float32 fields.  :class:`Float32Wire` applies exactly the
same round trip without a socket, so an in-process run can be made
bit-identical to a lockstep two-process run.
"""

from __future__ import annotations

import math
import struct
from typing import NamedTuple

from dscquad.conventions import euler_to_quaternion
from dscquad.types import MotorCommand, VehicleState
from mavlink_bridge import mavlink

_NAN = float("nan")
_COV_UNKNOWN = [_NAN] + [0.0] * 20
_ZERO12 = [0.0] * 12
_F32 = struct.Struct("<f")

MAV_FRAME_LOCAL_NED = mavlink.MAV_FRAME_LOCAL_NED
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED


class CodecError(ValueError):
    """A message that decodes but does not make sense on this link (e.g. wrong frame)."""


def f32(x: float) -> float:
    """Round a float to float32 and back, as the wire does."""
    value: float = _F32.unpack(_F32.pack(x))[0]
    return value


def quaternion_to_euler(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """The inverse of :func:`euler_to_quaternion` (pitch in [-90, 90] deg)."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not n > 0.0:
        raise CodecError("quaternion of zero or non-finite norm")
    w, x, y, z = w / n, x / n, y / n, z / n
    s = 2.0 * (w * y - z * x)
    if abs(s) >= 1.0 - 1e-12:  # gimbal lock at pitch +-90 deg: only roll -+ yaw is defined; put it in yaw
        pitch = math.copysign(0.5 * math.pi, s)
        return 0.0, pitch, -2.0 * math.copysign(1.0, s) * math.atan2(x, w)
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(s)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def state_message(state: VehicleState) -> mavlink.MAVLink_odometry_message:
    q = euler_to_quaternion(state.roll_rad, state.pitch_rad, state.yaw_rad)
    return mavlink.MAVLink_odometry_message(
        state.time_us,
        MAV_FRAME_LOCAL_NED,
        MAV_FRAME_LOCAL_NED,
        state.north_m,
        state.east_m,
        state.down_m,
        q,
        state.v_north_m_s,
        state.v_east_m_s,
        state.v_down_m_s,
        state.omega_x_rad_s,
        state.omega_y_rad_s,
        state.omega_z_rad_s,
        _COV_UNKNOWN,
        _COV_UNKNOWN,
        0,
        mavlink.MAV_ESTIMATOR_TYPE_NAIVE,
        100,
    )


def state_from_message(msg: mavlink.MAVLink_odometry_message) -> VehicleState:
    if msg.frame_id != MAV_FRAME_LOCAL_NED or msg.child_frame_id != MAV_FRAME_LOCAL_NED:
        raise CodecError(
            f"ODOMETRY frame_id={msg.frame_id} child_frame_id={msg.child_frame_id}: "
            "expected MAV_FRAME_LOCAL_NED (1) for both"
        )
    roll, pitch, yaw = quaternion_to_euler(*msg.q)
    return VehicleState(
        msg.time_usec,
        msg.x,
        msg.y,
        msg.z,
        roll,
        pitch,
        yaw,
        msg.vx,
        msg.vy,
        msg.vz,
        msg.rollspeed,
        msg.pitchspeed,
        msg.yawspeed,
    )


class CommandCodec(NamedTuple):
    """Motor-speed normalisation: ``controls[i] = omega_i / full_scale_rad_s``."""

    full_scale_rad_s: float

    def message(self, command: MotorCommand) -> mavlink.MAVLink_hil_actuator_controls_message:
        k = 1.0 / self.full_scale_rad_s
        speeds = command.speeds()
        controls = [w * k for w in speeds] + _ZERO12
        mode = ARMED if any(w > 0.0 for w in speeds) else 0
        return mavlink.MAVLink_hil_actuator_controls_message(command.time_us, controls, mode, 0)

    def command(self, msg: mavlink.MAVLink_hil_actuator_controls_message) -> MotorCommand:
        c = msg.controls
        s = self.full_scale_rad_s
        return MotorCommand(msg.time_usec, c[0] * s, c[1] * s, c[2] * s, c[3] * s)


class Float32Wire:
    """The control link's value round trip, without a socket (for in-process runs)."""

    def __init__(self, full_scale_rad_s: float) -> None:
        self.codec = CommandCodec(full_scale_rad_s)

    def state(self, state: VehicleState) -> VehicleState:
        q = [f32(v) for v in euler_to_quaternion(state.roll_rad, state.pitch_rad, state.yaw_rad)]
        roll, pitch, yaw = quaternion_to_euler(*q)
        return VehicleState(
            state.time_us,
            f32(state.north_m),
            f32(state.east_m),
            f32(state.down_m),
            roll,
            pitch,
            yaw,
            f32(state.v_north_m_s),
            f32(state.v_east_m_s),
            f32(state.v_down_m_s),
            f32(state.omega_x_rad_s),
            f32(state.omega_y_rad_s),
            f32(state.omega_z_rad_s),
        )

    def command(self, command: MotorCommand) -> MotorCommand:
        s = self.codec.full_scale_rad_s
        k = 1.0 / s
        return MotorCommand(command.time_us, *[f32(w * k) * s for w in command.speeds()])


def heartbeat(system_status: int, mav_type: int = mavlink.MAV_TYPE_GENERIC) -> mavlink.MAVLink_heartbeat_message:
    return mavlink.MAVLink_heartbeat_message(mav_type, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, system_status, 3)


def gcs_view(state: VehicleState) -> list[mavlink.MAVLink_message]:
    """ATTITUDE and LOCAL_POSITION_NED of a state, for ground stations watching the stream."""
    t_ms = (state.time_us // 1000) & 0xFFFFFFFF
    return [
        mavlink.MAVLink_attitude_message(
            t_ms,
            state.roll_rad,
            state.pitch_rad,
            state.yaw_rad,
            state.omega_x_rad_s,
            state.omega_y_rad_s,
            state.omega_z_rad_s,
        ),
        mavlink.MAVLink_local_position_ned_message(
            t_ms, state.north_m, state.east_m, state.down_m, state.v_north_m_s, state.v_east_m_s, state.v_down_m_s
        ),
    ]


# -- The 500 Hz fast path ---------------------------------------------------
# pymavlink spends ~10 us encoding and ~15 us decoding a message, mostly in
# generic Python.  The two messages of the control loop are framed here with
# struct and pymavlink's own CRC (fastcrc), byte-identical to pymavlink's
# output (tests/test_codec.py checks both directions against pymavlink).

_ODO = mavlink.MAVLink_odometry_message
_HIL = mavlink.MAVLink_hil_actuator_controls_message
ODOMETRY_ID = _ODO.id
HIL_ACTUATOR_CONTROLS_ID = _HIL.id
_ODO_STRUCT = struct.Struct(_ODO.unpacker.format)  # "<Qfff4fffffff21f21fBBBBb"
_HIL_STRUCT = struct.Struct(_HIL.unpacker.format)  # "<QQ16fB"
_HDR = struct.Struct("<BBBBBBBHB")  # stx, len, incompat, compat, seq, sys, comp, msgid lo16, msgid hi8
_CRC = struct.Struct("<H")
_crc16 = mavlink.x25crc


def _crc(body: bytes, extra: int) -> int:
    c = _crc16(body)
    c.accumulate(bytes((extra,)))
    return int(c.crc)


class FastFramer:
    """MAVLink 2 framing (unsigned) for the control link's two messages."""

    def __init__(self, sysid: int, compid: int) -> None:
        self.sysid, self.compid = sysid, compid
        self.seq = 0

    def _frame(self, msgid: int, extra: int, payload: bytes) -> bytes:
        n = len(payload)
        while n > 1 and payload[n - 1] == 0:  # MAVLink 2 trailing-zero truncation
            n -= 1
        head = _HDR.pack(0xFD, n, 0, 0, self.seq, self.sysid, self.compid, msgid & 0xFFFF, msgid >> 16)
        self.seq = (self.seq + 1) & 0xFF
        body = head[1:] + payload[:n]
        return head[:1] + body + _CRC.pack(_crc(body, extra))

    def state(self, state: VehicleState) -> bytes:
        """ODOMETRY of :func:`state_message`, framed."""
        w, x, y, z = euler_to_quaternion(state.roll_rad, state.pitch_rad, state.yaw_rad)
        payload = _ODO_STRUCT.pack(
            state.time_us,
            state.north_m,
            state.east_m,
            state.down_m,
            w,
            x,
            y,
            z,
            state.v_north_m_s,
            state.v_east_m_s,
            state.v_down_m_s,
            state.omega_x_rad_s,
            state.omega_y_rad_s,
            state.omega_z_rad_s,
            *_COV_UNKNOWN,
            *_COV_UNKNOWN,
            MAV_FRAME_LOCAL_NED,
            MAV_FRAME_LOCAL_NED,
            0,
            mavlink.MAV_ESTIMATOR_TYPE_NAIVE,
            100,
        )
        return self._frame(ODOMETRY_ID, _ODO.crc_extra, payload)

    def command(self, command: MotorCommand, full_scale_rad_s: float) -> bytes:
        """HIL_ACTUATOR_CONTROLS of :meth:`CommandCodec.message`, framed."""
        k = 1.0 / full_scale_rad_s
        speeds = command.speeds()
        mode = ARMED if (speeds[0] > 0.0 or speeds[1] > 0.0 or speeds[2] > 0.0 or speeds[3] > 0.0) else 0
        payload = _HIL_STRUCT.pack(command.time_us, 0, *[w * k for w in speeds], *_ZERO12, mode)
        return self._frame(HIL_ACTUATOR_CONTROLS_ID, _HIL.crc_extra, payload)


def frame_msgid(data: bytes) -> int:
    """The message id of a MAVLink 2 frame (no validation), or -1."""
    if len(data) < 12 or data[0] != 0xFD:
        return -1
    return data[7] | (data[8] << 8) | (data[9] << 16)


def _checked_payload(data: bytes, msgid: int, extra: int, size: int) -> bytes | None:
    """The zero-padded payload of an unsigned MAVLink 2 frame of ``msgid``, or None."""
    if len(data) < 12 or data[0] != 0xFD:
        return None
    n = data[1]
    if data[2] != 0 or len(data) != 12 + n or n > size:  # signed or wrong length: not on this link
        return None
    if (data[7] | (data[8] << 8) | (data[9] << 16)) != msgid:
        return None
    if _CRC.unpack_from(data, 10 + n)[0] != _crc(data[1 : 10 + n], extra):
        return None
    payload = data[10 : 10 + n]
    return payload + bytes(size - n) if n < size else payload


def decode_state(data: bytes) -> VehicleState | None:
    """A framed ODOMETRY back to the state, or None if the frame is invalid.

    Raises :class:`CodecError` for a valid frame whose content does not fit the link.
    """
    p = _checked_payload(data, ODOMETRY_ID, _ODO.crc_extra, _ODO_STRUCT.size)
    if p is None:
        return None
    v = _ODO_STRUCT.unpack(p)
    if v[56] != MAV_FRAME_LOCAL_NED or v[57] != MAV_FRAME_LOCAL_NED:
        raise CodecError(f"ODOMETRY frame_id={v[56]} child_frame_id={v[57]}: expected MAV_FRAME_LOCAL_NED (1) for both")
    roll, pitch, yaw = quaternion_to_euler(v[4], v[5], v[6], v[7])
    return VehicleState(v[0], v[1], v[2], v[3], roll, pitch, yaw, v[8], v[9], v[10], v[11], v[12], v[13])


def decode_command(data: bytes, full_scale_rad_s: float) -> MotorCommand | None:
    """A framed HIL_ACTUATOR_CONTROLS back to the command, or None if invalid."""
    p = _checked_payload(data, HIL_ACTUATOR_CONTROLS_ID, _HIL.crc_extra, _HIL_STRUCT.size)
    if p is None:
        return None
    v = _HIL_STRUCT.unpack(p)
    s = full_scale_rad_s
    return MotorCommand(v[0], v[2] * s, v[3] * s, v[4] * s, v[5] * s)
