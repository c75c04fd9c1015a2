"""Telemetry streams: which messages go out, how often, and how they are filled.

Each link has its own interval per message (PX4 keeps one table per MAVLink
instance); MAV_CMD_SET_MESSAGE_INTERVAL changes the table of the link the
command came in on.  Defaults are PX4-like: the ground-station link at ground
station rates (tens of Hz at most), the API link a little faster.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from autopilot.vehicle.battery_monitor import BatteryLevel
from dscquad.conventions import euler_to_quaternion, wrap_pi
from dscquad.sensor_types import BatteryReading
from dscquad.types import VehicleState
from dscquad.vehicle_types import FlightMode
from mavlink_bridge import mavlink
from mavlink_bridge.battery_codec import battery_status
from mavlink_bridge.dialect import DEFAULT_RATES_HZ

if TYPE_CHECKING:
    from autopilot.vehicle import Vehicle
    from mavlink_bridge.endpoint import Endpoint

M = mavlink


#: Messages a client may ask for with REQUEST_MESSAGE or stream with SET_MESSAGE_INTERVAL.
STREAMABLE = frozenset(DEFAULT_RATES_HZ) | {M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN}

#: The highest rate a client may ask for, Hz (the control loop runs at 500 Hz).
MAX_RATE_HZ = 100.0

SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_AHRS
)
CONTROL = (
    M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
)


def _i32(x: float) -> int:
    """``x`` rounded and clamped to int32; NaN (which has no integer) as 0 (telemetry never encodes it)."""
    if x != x:
        return 0
    return max(-(2**31), min(2**31 - 1, int(round(x)))) if x - x == 0.0 else (2**31 - 1 if x > 0 else -(2**31))


def _u16(x: float) -> int:
    return max(0, min(65534, int(round(x))))


def _i16(x: float) -> int:
    if x != x:
        return 0
    return max(-32768, min(32767, int(round(x)))) if x - x == 0.0 else (32767 if x > 0 else -32768)


def build(ep: Endpoint, msg_id: int, state: VehicleState | None, now_s: float) -> mavlink.MAVLink_message | None:
    """The message ``msg_id`` as it stands now, or None when there is nothing to say yet."""
    if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
        return ep.dialect.heartbeat(ep.vehicle)
    if state is not None and not all(map(math.isfinite, state[1:])):
        state = None  # a state with a non-finite field is never put on the wire: no state message this time
    special = ep.dialect.build(ep.vehicle, msg_id, state)
    if special is not None:
        return special
    status = _STATUS_BUILDERS.get(msg_id)
    if status is not None:
        return status(ep, state, now_s)
    if state is None:
        return None
    of_state = _STATE_BUILDERS.get(msg_id)
    return of_state(ep, state) if of_state is not None else None


# -- the vehicle's status: sent with or without a state ------------------------------------------------------------
def _sys_status(ep: Endpoint, state: VehicleState | None, now_s: float) -> mavlink.MAVLink_message:
    v = ep.vehicle
    healthy = v.telemetry_ok and state is not None
    health = (SENSORS | CONTROL) if healthy else 0
    if not v.position_ok:  # sensor level: no position fix fused (a GPS outage), as PX4 clears it
        health &= ~M.MAV_SYS_STATUS_SENSOR_GPS
    if v.geofence_breach is None:
        health |= M.MAV_SYS_STATUS_GEOFENCE  # unhealthy while in breach (PX4's geofence_result)
    if not v.prearm_failures():
        health |= M.MAV_SYS_STATUS_PREARM_CHECK
    fenced = M.MAV_SYS_STATUS_GEOFENCE if (len(v.geofence) or v.params["GF_MAX_HOR_DIST"] > 0.0
                                           or v.params["GF_MAX_VER_DIST"] > 0.0) else 0  # fmt: skip
    enabled = SENSORS | M.MAV_SYS_STATUS_PREARM_CHECK | (CONTROL if v.armed else 0) | fenced
    present = SENSORS | CONTROL | M.MAV_SYS_STATUS_PREARM_CHECK | fenced
    b = v.battery
    if b.measured:  # the power module's reading; without a battery the old constants (as before)
        present |= M.MAV_SYS_STATUS_SENSOR_BATTERY
        enabled |= M.MAV_SYS_STATUS_SENSOR_BATTERY
        if b.level < BatteryLevel.CRITICAL:
            health |= M.MAV_SYS_STATUS_SENSOR_BATTERY
        mv, ca, pct = _u16(b.voltage_v * 1000.0), _i16(b.current_a * 100.0), max(0, min(100, round(100 * b.remaining)))
    else:
        mv, ca, pct = 16200, -1, 100
    return M.MAVLink_sys_status_message(
        present, enabled, health, 100, mv, ca, pct, 0, ep.stats.malformed & 0xFFFF, 0, 0, 0, 0
    )


def _battery_status(ep: Endpoint, state: VehicleState | None, now_s: float) -> mavlink.MAVLink_message | None:
    b = ep.vehicle.battery
    if not b.measured:
        return None
    reading = BatteryReading(0, b.voltage_v, b.current_a, b.discharged_mah, b.remaining)
    return battery_status(reading, charge_state=int(b.level))


def _gps_global_origin(ep: Endpoint, state: VehicleState | None, now_s: float) -> mavlink.MAVLink_message:
    o = ep.origin
    return M.MAVLink_gps_global_origin_message(
        _i32(o.lat_deg * 1e7), _i32(o.lon_deg * 1e7), _i32(o.alt_amsl_m * 1000), 0
    )


def _mission_state(v: Vehicle) -> int:
    """MISSION_CURRENT's mission_state (MISSION_STATE) of the vehicle's mission."""
    if not v.mission.items:
        return int(M.MISSION_STATE_NO_MISSION)
    if v.mission_finished:
        return int(M.MISSION_STATE_COMPLETE)
    if v.mode is FlightMode.MISSION:
        return int(M.MISSION_STATE_ACTIVE if v.armed else M.MISSION_STATE_NOT_STARTED)
    return int(M.MISSION_STATE_PAUSED if v.mission_current > 0 else M.MISSION_STATE_NOT_STARTED)


def _mission_current(ep: Endpoint, state: VehicleState | None, now_s: float) -> mavlink.MAVLink_message:
    v = ep.vehicle
    n = len(v.mission.items)
    seq = v.mission_current + ep.dialect.mission_seq_offset if n else 0
    return M.MAVLink_mission_current_message(seq, n, _mission_state(v), 1 if v.mode is FlightMode.MISSION else 0)


def _home_position(ep: Endpoint, state: VehicleState | None, now_s: float) -> mavlink.MAVLink_message | None:
    h = ep.vehicle.home
    if h is None:
        return None
    lat, lon = ep.origin.to_global(h.north_m, h.east_m)
    q = euler_to_quaternion(0.0, 0.0, h.yaw_rad)
    return M.MAVLink_home_position_message(
        _i32(lat * 1e7),
        _i32(lon * 1e7),
        _i32((ep.origin.alt_amsl_m - h.down_m) * 1000),
        h.north_m,
        h.east_m,
        h.down_m,
        q,
        0.0,
        0.0,
        0.0,
        int(now_s * 1e6),
    )


def _rc_channels(ep: Endpoint, state: VehicleState | None, now_s: float) -> mavlink.MAVLink_message:
    t_boot_ms = (state.time_us // 1000) & 0xFFFFFFFF if state is not None else 0
    return ep.sticks.rc_channels(t_boot_ms)


def _extended_sys_state(ep: Endpoint, state: VehicleState | None, now_s: float) -> mavlink.MAVLink_message:
    return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, int(ep.vehicle.landed_state))


# -- the state: sent only with a (finite) state ----------------------------------------------------------------------
def _t_ms(s: VehicleState) -> int:
    return (s.time_us // 1000) & 0xFFFFFFFF


def _attitude(ep: Endpoint, s: VehicleState) -> mavlink.MAVLink_message:
    return M.MAVLink_attitude_message(
        _t_ms(s), s.roll_rad, s.pitch_rad, wrap_pi(s.yaw_rad), s.omega_x_rad_s, s.omega_y_rad_s, s.omega_z_rad_s
    )


def _attitude_quaternion(ep: Endpoint, s: VehicleState) -> mavlink.MAVLink_message:
    q = euler_to_quaternion(s.roll_rad, s.pitch_rad, s.yaw_rad)
    return M.MAVLink_attitude_quaternion_message(
        _t_ms(s), q[0], q[1], q[2], q[3], s.omega_x_rad_s, s.omega_y_rad_s, s.omega_z_rad_s, [0.0] * 4
    )


def _local_position_ned(ep: Endpoint, s: VehicleState) -> mavlink.MAVLink_message:
    return M.MAVLink_local_position_ned_message(
        _t_ms(s), s.north_m, s.east_m, s.down_m, s.v_north_m_s, s.v_east_m_s, s.v_down_m_s
    )


def _global_position_int(ep: Endpoint, s: VehicleState) -> mavlink.MAVLink_message:
    v = ep.vehicle
    home_d = v.home.down_m if v.home is not None else 0.0
    lat, lon = ep.origin.to_global(s.north_m, s.east_m)
    alt_amsl = ep.origin.alt_amsl_m - s.down_m
    hdg_deg = math.degrees(s.yaw_rad) % 360.0
    return M.MAVLink_global_position_int_message(
        _t_ms(s),
        _i32(lat * 1e7),
        _i32(lon * 1e7),
        _i32(alt_amsl * 1000),
        _i32((home_d - s.down_m) * 1000),
        _i16(s.v_north_m_s * 100),
        _i16(s.v_east_m_s * 100),
        _i16(s.v_down_m_s * 100),
        int(round(hdg_deg * 100)) % 36000,
    )


def _vfr_hud(ep: Endpoint, s: VehicleState) -> mavlink.MAVLink_message:
    v = ep.vehicle
    alt_amsl = ep.origin.alt_amsl_m - s.down_m
    hdg_deg = math.degrees(s.yaw_rad) % 360.0
    ground_speed = math.hypot(s.v_north_m_s, s.v_east_m_s)
    out = v.last_output
    m = v.params.nominal
    u1_max = 4.0 * m.k_f_n_s2 * m.omega_max_rad_s**2
    throttle = 0 if (out is None or not v.armed) else int(max(0.0, min(100.0, 100.0 * out.u1_n / u1_max)))
    return M.MAVLink_vfr_hud_message(ground_speed, ground_speed, int(hdg_deg) % 360, throttle, alt_amsl, -s.v_down_m_s)


def _gps_raw_int(ep: Endpoint, s: VehicleState) -> mavlink.MAVLink_message:
    lat, lon = ep.origin.to_global(s.north_m, s.east_m)
    alt_amsl = ep.origin.alt_amsl_m - s.down_m
    ground_speed = math.hypot(s.v_north_m_s, s.v_east_m_s)
    cog = int(round(math.degrees(math.atan2(s.v_east_m_s, s.v_north_m_s)) % 360.0 * 100)) % 36000
    return M.MAVLink_gps_raw_int_message(
        s.time_us,
        M.GPS_FIX_TYPE_3D_FIX if ep.vehicle.position_ok else M.GPS_FIX_TYPE_NO_FIX,  # sensor level: no fix fused
        _i32(lat * 1e7),
        _i32(lon * 1e7),
        _i32(alt_amsl * 1000),
        80,
        120,
        int(ground_speed * 100) & 0xFFFF,
        cog,
        12,
    )


_StatusBuilder = Callable[["Endpoint", "VehicleState | None", float], "mavlink.MAVLink_message | None"]
_StateBuilder = Callable[["Endpoint", VehicleState], mavlink.MAVLink_message]

#: The messages of the vehicle's status, built with or without a state.
_STATUS_BUILDERS: dict[int, _StatusBuilder] = {
    M.MAVLINK_MSG_ID_SYS_STATUS: _sys_status,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: _battery_status,
    M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: _gps_global_origin,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: _mission_current,
    M.MAVLINK_MSG_ID_HOME_POSITION: _home_position,
    M.MAVLINK_MSG_ID_RC_CHANNELS: _rc_channels,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: _extended_sys_state,
}

#: The messages of the state itself, built only from a finite state.
_STATE_BUILDERS: dict[int, _StateBuilder] = {
    M.MAVLINK_MSG_ID_ATTITUDE: _attitude,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: _attitude_quaternion,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: _local_position_ned,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: _global_position_int,
    M.MAVLINK_MSG_ID_VFR_HUD: _vfr_hud,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: _gps_raw_int,
}


def autopilot_version(ep: Endpoint) -> mavlink.MAVLink_message:
    return ep.dialect.autopilot_version()
