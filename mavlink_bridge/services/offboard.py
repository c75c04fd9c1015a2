"""Offboard setpoints: SET_POSITION_TARGET_LOCAL_NED and SET_POSITION_TARGET_GLOBAL_INT.

The type mask (POSITION_TARGET_TYPEMASK) says which fields to use; the ignored
ones become NaN in :class:`dscquad.vehicle_types.OffboardSetpoint`.  Frames:
LOCAL_NED as is; LOCAL_OFFSET_NED relative to the current position; BODY_NED
and BODY_OFFSET_NED with x/y (and velocities, accelerations) rotated by the
current yaw and positions relative to the current position (as PX4).  Global
setpoints are converted through the origin.  Setpoints in other frames are
dropped and counted.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from dscquad.vehicle_types import OffboardSetpoint
from mavlink_bridge import mavlink

if TYPE_CHECKING:
    from mavlink_bridge.endpoint import Endpoint

M = mavlink
NAN = math.nan
IGNORE = (
    (M.POSITION_TARGET_TYPEMASK_X_IGNORE, "x"),
    (M.POSITION_TARGET_TYPEMASK_Y_IGNORE, "y"),
    (M.POSITION_TARGET_TYPEMASK_Z_IGNORE, "z"),
    (M.POSITION_TARGET_TYPEMASK_VX_IGNORE, "vx"),
    (M.POSITION_TARGET_TYPEMASK_VY_IGNORE, "vy"),
    (M.POSITION_TARGET_TYPEMASK_VZ_IGNORE, "vz"),
    (M.POSITION_TARGET_TYPEMASK_AX_IGNORE, "afx"),
    (M.POSITION_TARGET_TYPEMASK_AY_IGNORE, "afy"),
    (M.POSITION_TARGET_TYPEMASK_AZ_IGNORE, "afz"),
    (M.POSITION_TARGET_TYPEMASK_YAW_IGNORE, "yaw"),
    (M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE, "yaw_rate"),
)


class SetpointError(ValueError):
    """A setpoint this vehicle cannot use."""


#: SET_POSITION_TARGET_GLOBAL_INT carries its position in these fields (the mask bits are the same).
GLOBAL_FIELDS = {"x": "lat_int", "y": "lon_int", "z": "alt"}


def _fields(msg: mavlink.MAVLink_message) -> dict[str, float]:
    mask = msg.type_mask
    renamed = GLOBAL_FIELDS if msg.get_type() == "SET_POSITION_TARGET_GLOBAL_INT" else {}
    out: dict[str, float] = {}
    for bit, name in IGNORE:
        value = float(getattr(msg, renamed.get(name, name)))
        out[name] = NAN if (mask & bit or not math.isfinite(value)) else value
    return out


def decode(ep: Endpoint, msg: mavlink.MAVLink_message) -> OffboardSetpoint:
    f = _fields(msg)
    v = ep.vehicle
    s = v.last_state
    frame = msg.coordinate_frame
    if msg.get_type() == "SET_POSITION_TARGET_GLOBAL_INT":
        if frame not in (
            M.MAV_FRAME_GLOBAL,
            M.MAV_FRAME_GLOBAL_INT,
            M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
            M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        ):
            raise SetpointError(f"frame {frame} is not supported for global setpoints")
        lat, lon = msg.lat_int * 1e-7, msg.lon_int * 1e-7
        n = e = NAN
        if f["x"] == f["x"] and f["y"] == f["y"]:
            if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
                raise SetpointError(f"latitude/longitude {lat}, {lon} out of range")
            n, e = ep.origin.to_local(lat, lon)
        d = NAN
        if f["z"] == f["z"]:
            relative = frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
            home_d = v.home.down_m if v.home is not None else 0.0
            d = home_d - msg.alt if relative else ep.origin.alt_amsl_m - msg.alt
        pos = (n, e, d)
        vel = (f["vx"], f["vy"], f["vz"])
        acc = (f["afx"], f["afy"], f["afz"])
        return OffboardSetpoint(*pos, *vel, *acc, f["yaw"], f["yaw_rate"])
    pos = (f["x"], f["y"], f["z"])
    vel = (f["vx"], f["vy"], f["vz"])
    acc = (f["afx"], f["afy"], f["afz"])
    if frame == M.MAV_FRAME_LOCAL_NED:
        pass
    elif frame in (M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED):
        if s is None:
            raise SetpointError("no state yet for a relative setpoint")
        if frame != M.MAV_FRAME_LOCAL_OFFSET_NED:
            c, sn = math.cos(s.yaw_rad), math.sin(s.yaw_rad)

            def rot(x: tuple[float, float, float]) -> tuple[float, float, float]:
                return (c * x[0] - sn * x[1], sn * x[0] + c * x[1], x[2])

            pos, vel, acc = rot(pos), rot(vel), rot(acc)
        pos = (pos[0] + s.north_m, pos[1] + s.east_m, pos[2] + s.down_m)
    else:
        raise SetpointError(f"frame {frame} is not supported for local setpoints")
    return OffboardSetpoint(*pos, *vel, *acc, f["yaw"], f["yaw_rate"])
