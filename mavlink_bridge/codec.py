"""Codecs between dscquad's named values and MAVLink messages on the SITL link.

Control path (SITL <-> autopilot), one MAVLink 2 packet per UDP datagram:

* **state**, SITL -> autopilot: ``ODOMETRY`` every step.  ``time_usec`` is the
  simulation time in integer microseconds (ATTITUDE/LOCAL_POSITION_NED carry
  only 1 ms ``time_boot_ms``, too coarse).  ``frame_id`` = ``child_frame_id`` =
  MAV_FRAME_LOCAL_NED: position *and* velocity are NED (world), the
  quaternion is body FRD -> NED built from the Z-Y-X Euler angles, and the
  rates are body-frame omega.  Covariances are unknown (first element NaN).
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
    return _F32.unpack(_F32.pack(x))[0]


def euler_to_quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """Z-Y-X Euler angles to the quaternion (w, x, y, z) of R_B->W."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def quaternion_to_euler(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """The inverse of :func:`euler_to_quaternion` (pitch in [-90, 90] deg)."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not n > 0.0:
        raise CodecError("quaternion of zero or non-finite norm")
    w, x, y, z = w / n, x / n, y / n, z / n
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = 2.0 * (w * y - z * x)
    pitch = math.asin(1.0 if s > 1.0 else -1.0 if s < -1.0 else s)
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
