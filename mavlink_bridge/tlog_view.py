"""The vehicle's ground-station telemetry, written into a telemetry log beside the simulator link's messages.

A tlog that holds only the simulator link (ODOMETRY, HIL_ACTUATOR_CONTROLS)
gives log tools nothing to graph: MAVExplorer's and mavgraph's stock graphs
read ATTITUDE, LOCAL_POSITION_NED, GLOBAL_POSITION_INT and VFR_HUD.  So the
simulator, when it writes a tlog, also records what a PX4 vehicle would send a
ground station for each measured state (:class:`GcsTlogRecorder`):

* HEARTBEAT at 1 Hz with the vehicle's identity: MAV_TYPE_QUADROTOR,
  MAV_AUTOPILOT_PX4, armed, PX4's Offboard mode (the replay's reference comes
  from outside the vehicle's navigator), MAV_STATE_ACTIVE;
* ATTITUDE, LOCAL_POSITION_NED, GLOBAL_POSITION_INT and VFR_HUD at
  :data:`RATE_HZ` (PX4 SITL streams these at 50 Hz on its ground-station
  link), framed as from system 1, component 1 (the autopilot).

Time base: every record's tlog stamp (8 bytes, big-endian microseconds) and
every ``time_boot_ms`` is the run's own simulation time, from 0 at the first
step; the simulator link's records use the same stamps.  Positions are the
measured state's, through the origin (PX4 SITL's home unless given).
"""

from __future__ import annotations

import math
from typing import BinaryIO

from dscquad.conventions import wrap_pi
from dscquad.geo import GeoOrigin
from dscquad.types import VehicleState
from dscquad.vehicle_types import FlightMode
from mavlink_bridge import mavlink
from mavlink_bridge.px4 import base_mode, custom_mode

M = mavlink
#: Telemetry rate in the tlog, Hz of simulation time (PX4 SITL's 50 Hz ground-station streams).
RATE_HZ = 50.0
VEHICLE_SYSID, VEHICLE_COMPID = 1, M.MAV_COMP_ID_AUTOPILOT1


def _i32(x: float) -> int:
    return max(-(2**31), min(2**31 - 1, int(round(x))))


def _i16(x: float) -> int:
    return max(-32768, min(32767, int(round(x))))


def gcs_messages(state: VehicleState, origin: GeoOrigin, throttle_pct: int = 0) -> list[mavlink.MAVLink_message]:
    """ATTITUDE, LOCAL_POSITION_NED, GLOBAL_POSITION_INT and VFR_HUD of one measured state (home at the origin)."""
    s = state
    t_ms = (s.time_us // 1000) & 0xFFFFFFFF
    yaw = wrap_pi(s.yaw_rad)
    lat, lon = origin.to_global(s.north_m, s.east_m)
    alt_amsl = origin.alt_amsl_m - s.down_m
    hdg_deg = math.degrees(s.yaw_rad) % 360.0
    ground = math.hypot(s.v_north_m_s, s.v_east_m_s)
    return [
        M.MAVLink_attitude_message(
            t_ms, s.roll_rad, s.pitch_rad, yaw, s.omega_x_rad_s, s.omega_y_rad_s, s.omega_z_rad_s
        ),  # fmt: skip
        M.MAVLink_local_position_ned_message(
            t_ms, s.north_m, s.east_m, s.down_m, s.v_north_m_s, s.v_east_m_s, s.v_down_m_s
        ),  # fmt: skip
        M.MAVLink_global_position_int_message(
            t_ms,
            _i32(lat * 1e7),
            _i32(lon * 1e7),
            _i32(alt_amsl * 1000),
            _i32(-s.down_m * 1000),
            _i16(s.v_north_m_s * 100),
            _i16(s.v_east_m_s * 100),
            _i16(s.v_down_m_s * 100),
            int(round(hdg_deg * 100)) % 36000,
        ),  # fmt: skip
        M.MAVLink_vfr_hud_message(ground, ground, int(hdg_deg) % 360, throttle_pct, alt_amsl, -s.v_down_m_s),
    ]


def vehicle_heartbeat() -> mavlink.MAVLink_message:
    """The replayed vehicle's HEARTBEAT: a PX4 quadrotor, armed, in Offboard."""
    mode = FlightMode.OFFBOARD
    return M.MAVLink_heartbeat_message(
        M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base_mode(mode, True), custom_mode(mode), M.MAV_STATE_ACTIVE, 3
    )


class GcsTlogRecorder:
    """Writes the ground-station view of the measured states into an open tlog, at :data:`RATE_HZ`."""

    def __init__(self, tlog: BinaryIO, origin: GeoOrigin | None = None, rate_hz: float = RATE_HZ) -> None:
        self._tlog = tlog
        self.origin = origin if origin is not None else GeoOrigin()
        self._period_us = round(1e6 / rate_hz)
        self._mav = mavlink.MAVLink(None, srcSystem=VEHICLE_SYSID, srcComponent=VEHICLE_COMPID)
        self._next_us: int | None = None
        self._next_heartbeat_us: int | None = None
        self.records = 0

    def _write(self, time_us: int, msg: mavlink.MAVLink_message) -> None:
        data = msg.pack(self._mav)
        self._mav.seq = (self._mav.seq + 1) % 256
        self._tlog.write(max(time_us, 0).to_bytes(8, "big") + data)
        self.records += 1

    def record(self, measured: VehicleState, throttle_pct: int = 0) -> None:
        """Record ``measured`` if a telemetry period has passed (in its own simulation time)."""
        t = measured.time_us
        if self._next_heartbeat_us is None or t >= self._next_heartbeat_us:
            self._write(t, vehicle_heartbeat())
            self._next_heartbeat_us = t + 1_000_000
        if self._next_us is not None and t < self._next_us:
            return
        self._next_us = t + self._period_us
        if not all(math.isfinite(x) for x in measured[1:]):
            return
        for msg in gcs_messages(measured, self.origin, throttle_pct):
            self._write(t, msg)
