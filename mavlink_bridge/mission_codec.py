"""Mission items <-> MISSION_ITEM_INT fields: one codec for the vehicle's mission service and for clients.

Positions go out as MAV_FRAME_GLOBAL_RELATIVE_ALT_INT (lat/lon 1e7, altitude
above home); come in as global (AMSL or relative) or local NED.  An item the
vehicle cannot fly is an :class:`ItemError` carrying the MAV_MISSION_RESULT
to answer with.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

from dscquad.geo import GeoOrigin
from dscquad.mission_items import (
    ChangeSpeed,
    Delay,
    Land,
    LoiterTime,
    MissionError,
    MissionItem,
    ReturnToLaunch,
    SpeedKind,
    Takeoff,
    Waypoint,
)
from dscquad.vehicle_types import Home
from mavlink_bridge import mavlink

M = mavlink
#: How far from home an item may be (horizontally, and in altitude).
MAX_DISTANCE_M = 20000.0
MAX_ALTITUDE_M = 10000.0
INT32_MAX = 2**31 - 1


class RawItem(NamedTuple):
    """The fields of one MISSION_ITEM_INT."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float


class ItemError(ValueError):
    """An item the vehicle cannot fly: ``result`` is the MAV_MISSION_RESULT to answer with."""

    def __init__(self, result: int, text: str) -> None:
        super().__init__(text)
        self.result = result


GLOBAL_AMSL = (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT)
GLOBAL_RELATIVE = (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
LOCAL = (M.MAV_FRAME_LOCAL_NED,)


def _nan_if(x: float) -> float:
    return math.nan if (x != x or math.isinf(x)) else x


def position(
    frame: int, x: int, y: int, z: float, origin: GeoOrigin, home: Home | None, *, optional: bool
) -> tuple[float, float, float]:
    """(north, east, down) of an item position; NaN where not given (``optional`` items only)."""
    home_d = home.down_m if home is not None else 0.0
    if frame in GLOBAL_AMSL or frame in GLOBAL_RELATIVE:
        if (x == 0 and y == 0 and optional) or x == INT32_MAX or y == INT32_MAX:
            n = e = math.nan
        else:
            lat, lon = x * 1e-7, y * 1e-7
            if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
                raise ItemError(M.MAV_MISSION_INVALID_PARAM5_X, f"latitude/longitude {lat}, {lon} out of range")
            n, e = origin.to_local(lat, lon)
        if z != z:
            d = math.nan
        elif frame in GLOBAL_AMSL:
            d = origin.alt_amsl_m - z
        else:
            d = home_d - z
    elif frame in LOCAL:
        n, e, d = x * 1e-4, y * 1e-4, z
    else:
        raise ItemError(M.MAV_MISSION_UNSUPPORTED_FRAME, f"frame {frame} is not supported")
    if (n == n and abs(n) > MAX_DISTANCE_M) or (e == e and abs(e) > MAX_DISTANCE_M):
        raise ItemError(M.MAV_MISSION_INVALID_PARAM5_X, f"position {n:.0f} m N, {e:.0f} m E is too far from home")
    if d == d and abs(d - home_d) > MAX_ALTITUDE_M:
        raise ItemError(M.MAV_MISSION_INVALID_PARAM7, f"altitude {home_d - d:.0f} m relative to home is out of range")
    if not optional and (n != n or e != e or d != d):
        raise ItemError(M.MAV_MISSION_INVALID_PARAM5_X, "position not given")
    return n, e, d


def decode(raw: RawItem, origin: GeoOrigin, home: Home | None) -> MissionItem:
    """A mission item from MISSION_ITEM_INT fields, or ItemError."""
    decoder = _DECODERS.get(raw.command)
    if decoder is None:
        raise ItemError(M.MAV_MISSION_UNSUPPORTED, f"command {raw.command} is not supported in missions")
    p4 = raw.param4
    yaw = math.radians(p4) if p4 == p4 and math.isfinite(p4) else math.nan
    try:
        return decoder(raw, origin, home, yaw)
    except MissionError as exc:
        raise ItemError(M.MAV_MISSION_INVALID, str(exc)) from None


# -- one decoder per MAV_CMD a mission may hold: (fields, origin, home, param4's yaw in rad) -> the item --------
def _waypoint(raw: RawItem, origin: GeoOrigin, home: Home | None, yaw: float) -> MissionItem:
    p1, p2 = raw.param1, raw.param2
    n, e, d = position(raw.frame, raw.x, raw.y, raw.z, origin, home, optional=False)
    hold = p1 if p1 == p1 and p1 > 0.0 else 0.0
    acc = p2 if p2 == p2 and p2 > 0.0 else math.nan
    return Waypoint(n, e, d, hold, acc, yaw)


def _takeoff(raw: RawItem, origin: GeoOrigin, home: Home | None, yaw: float) -> MissionItem:
    n, e, d = position(raw.frame, raw.x, raw.y, raw.z, origin, home, optional=True)
    if d != d:
        raise ItemError(M.MAV_MISSION_INVALID_PARAM7, "takeoff altitude not given")
    return Takeoff(d, n, e, yaw)


def _land(raw: RawItem, origin: GeoOrigin, home: Home | None, yaw: float) -> MissionItem:
    n, e, _ = position(raw.frame, raw.x, raw.y, raw.z, origin, home, optional=True)
    return Land(n, e, yaw)


def _return_to_launch(raw: RawItem, origin: GeoOrigin, home: Home | None, yaw: float) -> MissionItem:
    return ReturnToLaunch()


def _loiter_time(raw: RawItem, origin: GeoOrigin, home: Home | None, yaw: float) -> MissionItem:
    p1 = raw.param1
    if not (p1 == p1 and p1 >= 0.0):
        raise ItemError(M.MAV_MISSION_INVALID_PARAM1, f"loiter time {p1} s: expected >= 0")
    n, e, d = position(raw.frame, raw.x, raw.y, raw.z, origin, home, optional=True)
    return LoiterTime(p1, n, e, d, yaw)


def _delay(raw: RawItem, origin: GeoOrigin, home: Home | None, yaw: float) -> MissionItem:
    p1 = raw.param1
    if not (p1 == p1 and p1 >= 0.0):
        raise ItemError(M.MAV_MISSION_INVALID_PARAM1, "NAV_DELAY by time of day is not supported")
    return Delay(p1)


def _change_speed(raw: RawItem, origin: GeoOrigin, home: Home | None, yaw: float) -> MissionItem:
    p1, p2 = raw.param1, raw.param2
    kind = int(p1) if p1 == p1 else 1
    if kind not in (0, 1, 2, 3):
        raise ItemError(M.MAV_MISSION_INVALID_PARAM1, f"speed type {p1}: expected 0..3")
    if not (p2 == p2 and (p2 > 0.0 or p2 in (-1.0, -2.0))):
        raise ItemError(M.MAV_MISSION_INVALID_PARAM2, f"speed {p2}: expected > 0, -1 or -2")
    return ChangeSpeed(p2, SpeedKind(kind))


#: Every MAV_CMD a mission may hold and its decoder; anything else is MAV_MISSION_UNSUPPORTED.
_DECODERS: dict[int, Callable[[RawItem, GeoOrigin, Home | None, float], MissionItem]] = {
    M.MAV_CMD_NAV_WAYPOINT: _waypoint,
    M.MAV_CMD_NAV_TAKEOFF: _takeoff,
    M.MAV_CMD_NAV_LAND: _land,
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: _return_to_launch,
    M.MAV_CMD_NAV_LOITER_TIME: _loiter_time,
    M.MAV_CMD_NAV_DELAY: _delay,
    M.MAV_CMD_DO_CHANGE_SPEED: _change_speed,
}


def encode(seq: int, item: MissionItem, origin: GeoOrigin, home: Home | None) -> RawItem:
    """MISSION_ITEM_INT fields for an item (positions as GLOBAL_RELATIVE_ALT_INT)."""
    home_d = home.down_m if home is not None else 0.0
    rel = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT

    def ll(n: float, e: float) -> tuple[int, int]:
        if n != n or e != e:
            return 0, 0
        lat, lon = origin.to_global(n, e)
        return int(round(lat * 1e7)), int(round(lon * 1e7))

    def deg(y: float) -> float:
        return math.degrees(y) if y == y else math.nan

    cur = 1 if seq == 0 else 0
    if isinstance(item, Waypoint):
        x, y = ll(item.north_m, item.east_m)
        return RawItem(
            seq, rel, M.MAV_CMD_NAV_WAYPOINT, cur, 1, item.hold_s, item.acceptance_radius_m, 0.0,
            deg(item.yaw_rad), x, y, home_d - item.down_m,
        )  # fmt: skip
    if isinstance(item, Takeoff):
        x, y = ll(item.north_m, item.east_m)
        return RawItem(
            seq, rel, M.MAV_CMD_NAV_TAKEOFF, cur, 1, 0.0, 0.0, 0.0, deg(item.yaw_rad), x, y, home_d - item.down_m
        )
    if isinstance(item, Land):
        x, y = ll(item.north_m, item.east_m)
        return RawItem(seq, rel, M.MAV_CMD_NAV_LAND, cur, 1, 0.0, 0.0, 0.0, deg(item.yaw_rad), x, y, 0.0)
    if isinstance(item, ReturnToLaunch):
        return RawItem(seq, M.MAV_FRAME_MISSION, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, cur, 1, 0, 0, 0, 0, 0, 0, 0.0)
    if isinstance(item, LoiterTime):
        x, y = ll(item.north_m, item.east_m)
        z = home_d - item.down_m if item.down_m == item.down_m else math.nan
        return RawItem(
            seq, rel, M.MAV_CMD_NAV_LOITER_TIME, cur, 1, item.duration_s, 0.0, 0.0, deg(item.yaw_rad), x, y, z
        )
    if isinstance(item, Delay):
        return RawItem(seq, M.MAV_FRAME_MISSION, M.MAV_CMD_NAV_DELAY, cur, 1, item.duration_s, -1, -1, -1, 0, 0, 0.0)
    if isinstance(item, ChangeSpeed):
        return RawItem(
            seq, M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, cur, 1, float(item.kind.value), item.speed_m_s,
            -1.0, 0.0, 0, 0, 0.0,
        )  # fmt: skip
    raise AssertionError(f"unknown item {item!r}")  # pragma: no cover


def home_item(origin: GeoOrigin, home: Home | None) -> RawItem:
    """ArduPilot's seq 0: home as a NAV_WAYPOINT in MAV_FRAME_GLOBAL (altitude AMSL), as AP_Mission reads index 0."""
    n, e, d = (home.north_m, home.east_m, home.down_m) if home is not None else (0.0, 0.0, 0.0)
    lat, lon = origin.to_global(n, e)
    x, y = int(round(lat * 1e7)), int(round(lon * 1e7))
    return RawItem(0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0, x, y, origin.alt_amsl_m - d)


def _scaled(value: float, scale: float, result: int, what: str) -> int:
    """A legacy float coordinate as MISSION_ITEM_INT's integer; NaN means "not given" (INT32_MAX)."""
    if value != value:
        return INT32_MAX
    if math.isinf(value):
        raise ItemError(result, f"{what} {value} is not finite")
    return int(round(value * scale))


def raw_from_message(msg: mavlink.MAVLink_message) -> RawItem:
    """RawItem from MISSION_ITEM_INT or legacy MISSION_ITEM (float lat/lon or local metres); ItemError if unusable."""
    if msg.get_type() == "MISSION_ITEM_INT":
        x, y = int(msg.x), int(msg.y)
    else:
        scale = 1e4 if msg.frame in LOCAL else 1e7
        x = _scaled(msg.x, scale, M.MAV_MISSION_INVALID_PARAM5_X, "x (latitude)")
        y = _scaled(msg.y, scale, M.MAV_MISSION_INVALID_PARAM6_Y, "y (longitude)")
    return RawItem(
        msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue,
        _nan_if(msg.param1), _nan_if(msg.param2), _nan_if(msg.param3), _nan_if(msg.param4), x, y, msg.z,
    )  # fmt: skip
