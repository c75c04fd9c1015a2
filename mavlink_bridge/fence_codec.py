"""Fence and rally items <-> MISSION_ITEM_INT fields (MISSION_TYPE_FENCE and MISSION_TYPE_RALLY).

The items as the MAVLink mission protocol defines them (common.xml, and as PX4's
``mavlink_mission.cpp`` stores them):

======================================== ===========================================================
command                                  fields
======================================== ===========================================================
NAV_FENCE_POLYGON_VERTEX_INCLUSION 5001  param1 vertex count, param2 inclusion group, x/y lat/lon
NAV_FENCE_POLYGON_VERTEX_EXCLUSION 5002  param1 vertex count, x/y lat/lon
NAV_FENCE_CIRCLE_INCLUSION 5003          param1 radius (m), param2 inclusion group, x/y centre
NAV_FENCE_CIRCLE_EXCLUSION 5004          param1 radius (m), x/y centre
NAV_FENCE_RETURN_POINT 5000              kept and sent back, not used (PX4 1.15 ignores it too)
NAV_RALLY_POINT 5100                     x/y/z in the item's frame
======================================== ===========================================================

A polygon is the run of consecutive vertex items of one kind whose count
(param1) they all carry.  An item or a list the vehicle cannot keep is an
:class:`~mavlink_bridge.mission_codec.ItemError` with its MAV_MISSION_RESULT.
"""

from __future__ import annotations

from collections.abc import Sequence

from autopilot.vehicle.geofence import FenceCircle, FencePolygon, Geofence, GeofenceError, RallyPoint, Zone
from dscquad.geo import GeoOrigin
from dscquad.vehicle_types import Home
from mavlink_bridge import mavlink
from mavlink_bridge.mission_codec import INT32_MAX, LOCAL, ItemError, RawItem, position

M = mavlink
POLYGON_INCLUSION = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
POLYGON_EXCLUSION = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
CIRCLE_INCLUSION = M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
CIRCLE_EXCLUSION = M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
RETURN_POINT = M.MAV_CMD_NAV_FENCE_RETURN_POINT
FENCE_COMMANDS = (POLYGON_INCLUSION, POLYGON_EXCLUSION, CIRCLE_INCLUSION, CIRCLE_EXCLUSION, RETURN_POINT)
#: Polygons PX4 keeps at most (its dataman fence storage holds 64 items; DM_KEY_FENCE_POINTS_MAX).
MAX_FENCE_ITEMS = 64
MAX_RALLY_ITEMS = 8


def _north_east(raw: RawItem, origin: GeoOrigin) -> tuple[float, float]:
    if raw.frame in LOCAL:
        return raw.x * 1e-4, raw.y * 1e-4
    if raw.x == INT32_MAX or raw.y == INT32_MAX:
        raise ItemError(M.MAV_MISSION_INVALID_PARAM5_X, "fence position not given")
    lat, lon = raw.x * 1e-7, raw.y * 1e-7
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        raise ItemError(M.MAV_MISSION_INVALID_PARAM5_X, f"latitude/longitude {lat}, {lon} out of range")
    return origin.to_local(lat, lon)


def check_fence_item(raw: RawItem) -> None:
    """ItemError unless ``raw`` is a fence item with a usable count or radius (checked as each item arrives)."""
    if raw.command not in FENCE_COMMANDS:
        raise ItemError(M.MAV_MISSION_UNSUPPORTED, f"command {raw.command} is not a fence item")
    if raw.command in (POLYGON_INCLUSION, POLYGON_EXCLUSION):
        if not (raw.param1 == raw.param1 and raw.param1 >= 3 and raw.param1 == int(raw.param1)):
            raise ItemError(M.MAV_MISSION_INVALID_PARAM1, f"polygon vertex count {raw.param1}: expected 3 or more")
    elif raw.command in (CIRCLE_INCLUSION, CIRCLE_EXCLUSION):
        if not (raw.param1 == raw.param1 and raw.param1 > 0.0):
            raise ItemError(M.MAV_MISSION_INVALID_PARAM1, f"circle radius {raw.param1} m: expected > 0")


def decode_fence(items: Sequence[RawItem], origin: GeoOrigin) -> Geofence:
    """The fence the items describe, or ItemError (a polygon cut short, a bad vertex...)."""
    zones: list[Zone] = []
    i = 0
    try:
        while i < len(items):
            raw = items[i]
            check_fence_item(raw)
            if raw.command in (CIRCLE_INCLUSION, CIRCLE_EXCLUSION):
                n, e = _north_east(raw, origin)
                zones.append(FenceCircle(n, e, raw.param1, raw.command == CIRCLE_INCLUSION))
                i += 1
            elif raw.command == RETURN_POINT:
                i += 1
            else:
                count = int(raw.param1)
                run = items[i : i + count]
                if len(run) < count or any(r.command != raw.command or r.param1 != raw.param1 for r in run):
                    raise ItemError(M.MAV_MISSION_INVALID_SEQUENCE, f"polygon at item {i}: expected {count} vertices")
                vertices = tuple(_north_east(r, origin) for r in run)
                zones.append(FencePolygon(vertices, raw.command == POLYGON_INCLUSION))
                i += count
        return Geofence(tuple(zones))
    except GeofenceError as exc:
        raise ItemError(M.MAV_MISSION_INVALID, str(exc)) from None


def decode_rally(items: Sequence[RawItem], origin: GeoOrigin, home: Home | None) -> tuple[RallyPoint, ...]:
    out = []
    for raw in items:
        if raw.command != M.MAV_CMD_NAV_RALLY_POINT:
            raise ItemError(M.MAV_MISSION_UNSUPPORTED, f"command {raw.command} is not a rally point")
        n, e, d = position(raw.frame, raw.x, raw.y, raw.z, origin, home, optional=False)
        out.append(RallyPoint(n, e, d))
    return tuple(out)
