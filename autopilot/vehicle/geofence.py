"""Geofence and rally points as PX4 keeps them: the geometry and the breach check (pure, no MAVLink).

A :class:`Geofence` is what a ground station uploads as MISSION_TYPE_FENCE:
inclusion and exclusion polygons (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION /
_EXCLUSION) and circles (MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION / _EXCLUSION), in
the local NED frame of :mod:`dscquad.conventions`.  Rally points
(MISSION_TYPE_RALLY, MAV_CMD_NAV_RALLY_POINT) are :class:`RallyPoint`.

The breach rule is PX4's (``Geofence::checkPolygons``, src/modules/navigator/geofence.cpp):
the position is inside when it lies inside at least one inclusion zone (if there
is any inclusion zone) and inside no exclusion zone.  On top of the uploaded
zones PX4 checks two parameters: ``GF_MAX_HOR_DIST`` (horizontal distance from
home, 0: off) and ``GF_MAX_VER_DIST`` (height above home, 0: off).

:func:`check` answers with a :class:`Breach` naming the violated rule, or None.
:class:`GeofenceMonitor` turns the check into edges (entering a breach, and
leaving it), which the commander acts on with ``GF_ACTION`` (:class:`GeofenceAction`).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

from dscquad.vehicle_types import Home


class GeofenceError(ValueError):
    """An invalid fence or rally point; the message says which and why."""


class GeofenceAction(enum.IntEnum):
    """PX4's ``GF_ACTION`` numbering (msg/GeofenceResult.msg: GF_ACTION_*)."""

    NONE = 0
    WARN = 1
    HOLD = 2
    RETURN = 3
    TERMINATE = 4
    LAND = 5


def _finite(name: str, x: float) -> None:
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise GeofenceError(f"{name} = {x!r}: expected a finite number")


@dataclass(frozen=True)
class FencePolygon:
    """A polygon of (north_m, east_m) vertices, in order (either winding); at least 3."""

    vertices: tuple[tuple[float, float], ...]
    inclusion: bool = True

    def __post_init__(self) -> None:
        if len(self.vertices) < 3:
            raise GeofenceError(f"a fence polygon needs at least 3 vertices, got {len(self.vertices)}")
        for i, (n, e) in enumerate(self.vertices):
            _finite(f"vertex {i} north_m", n)
            _finite(f"vertex {i} east_m", e)

    def contains(self, north_m: float, east_m: float) -> bool:
        """Even-odd ray casting (PX4's ``insidePolygon``, W. Randolph Franklin's pnpoly)."""
        inside = False
        v = self.vertices
        j = len(v) - 1
        for i in range(len(v)):
            ni, ei = v[i]
            nj, ej = v[j]
            if (ei > east_m) != (ej > east_m) and north_m < (nj - ni) * (east_m - ei) / (ej - ei) + ni:
                inside = not inside
            j = i
        return inside


@dataclass(frozen=True)
class FenceCircle:
    north_m: float
    east_m: float
    radius_m: float
    inclusion: bool = True

    def __post_init__(self) -> None:
        _finite("north_m", self.north_m)
        _finite("east_m", self.east_m)
        _finite("radius_m", self.radius_m)
        if self.radius_m <= 0.0:
            raise GeofenceError(f"radius_m = {self.radius_m}: expected > 0")

    def contains(self, north_m: float, east_m: float) -> bool:
        return math.hypot(north_m - self.north_m, east_m - self.east_m) <= self.radius_m


Zone = FencePolygon | FenceCircle


@dataclass(frozen=True)
class Geofence:
    zones: tuple[Zone, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        for i, z in enumerate(self.zones):
            if not isinstance(z, (FencePolygon, FenceCircle)):
                raise GeofenceError(f"zone {i}: {z!r} is not a fence polygon or circle")

    def __len__(self) -> int:
        return len(self.zones)

    def inside(self, north_m: float, east_m: float) -> bool:
        """Inside one inclusion zone (when there are any) and no exclusion zone (PX4's rule)."""
        inclusions = [z for z in self.zones if z.inclusion]
        if inclusions and not any(z.contains(north_m, east_m) for z in inclusions):
            return False
        return not any(z.contains(north_m, east_m) for z in self.zones if not z.inclusion)


@dataclass(frozen=True)
class RallyPoint:
    north_m: float
    east_m: float
    down_m: float

    def __post_init__(self) -> None:
        for n in ("north_m", "east_m", "down_m"):
            _finite(n, getattr(self, n))


class BreachKind(enum.Enum):
    FENCE = "outside the geofence"
    MAX_HORIZONTAL = "beyond GF_MAX_HOR_DIST from home"
    MAX_VERTICAL = "above GF_MAX_VER_DIST over home"


@dataclass(frozen=True)
class Breach:
    kind: BreachKind
    detail: str

    @property
    def text(self) -> str:
        return f"Geofence breached: {self.kind.value} ({self.detail})"


def check(
    fence: Geofence, north_m: float, east_m: float, down_m: float, home: Home | None, max_hor_m: float, max_ver_m: float
) -> Breach | None:
    """The rule the position breaks (None: inside).  The distance limits need home; 0 turns one off."""
    if home is not None:
        if max_hor_m > 0.0:
            dist = math.hypot(north_m - home.north_m, east_m - home.east_m)
            if dist > max_hor_m:
                return Breach(BreachKind.MAX_HORIZONTAL, f"{dist:.1f} m > {max_hor_m:g} m")
        if max_ver_m > 0.0:
            height = home.down_m - down_m
            if height > max_ver_m:
                return Breach(BreachKind.MAX_VERTICAL, f"{height:.1f} m > {max_ver_m:g} m")
    if fence.zones and not fence.inside(north_m, east_m):
        return Breach(BreachKind.FENCE, f"at {north_m:.1f} m N, {east_m:.1f} m E")
    return None


class GeofenceMonitor:
    """Breach edges: :meth:`update` returns the breach when the vehicle enters one, else None."""

    def __init__(self) -> None:
        self.fence = Geofence()
        self.rally: tuple[RallyPoint, ...] = ()
        self.breached: Breach | None = None

    def update(
        self, north_m: float, east_m: float, down_m: float, home: Home | None, max_hor_m: float, max_ver_m: float
    ) -> Breach | None:
        now = check(self.fence, north_m, east_m, down_m, home, max_hor_m, max_ver_m)
        was = self.breached
        self.breached = now
        if now is not None and was is None:
            return now
        return None
