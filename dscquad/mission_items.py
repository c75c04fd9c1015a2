"""Mission items as plain data (no MAVLink): what the vehicle flies in Mission mode.

Positions are in the local NED frame of :mod:`dscquad.conventions` (metres from
the origin, ``down_m`` negative above it).  NaN means "not given": the vehicle
uses its current value (position, yaw) or its parameter (acceptance radius).
``mavlink_bridge`` converts MISSION_ITEM_INT to and from these.

Item kinds and what completes ("reaches") them:

=================== ===================================================
item                reached when
=================== ===================================================
:class:`Waypoint`   within the acceptance radii, then ``hold_s`` passed
:class:`Takeoff`    at the takeoff altitude (taking off first if landed)
:class:`Land`       landed (the vehicle then disarms by itself)
:class:`ReturnToLaunch` landed at home
:class:`LoiterTime` at the position, then ``duration_s`` passed
:class:`Delay`      ``duration_s`` passed, holding position
:class:`ChangeSpeed` at once (it sets the speed of the following legs)
=================== ===================================================
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

NAN = math.nan


class MissionError(ValueError):
    """A mission item is invalid; the message says which and why."""


def _finite_or_nan(name: str, value: float) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or math.isinf(value):
        raise MissionError(f"{name} = {value!r}: expected a finite number or NaN")


def _finite(name: str, value: float, lo: float = -math.inf) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) or value < lo:
        raise MissionError(f"{name} = {value!r}: expected a finite number >= {lo:g}")


@dataclass(frozen=True)
class Waypoint:
    north_m: float
    east_m: float
    down_m: float
    hold_s: float = 0.0
    acceptance_radius_m: float = NAN
    yaw_rad: float = NAN
    """NaN: face the direction of travel (PX4's default yaw mode)."""

    def __post_init__(self) -> None:
        for n in ("north_m", "east_m", "down_m"):
            _finite(n, getattr(self, n))
        _finite("hold_s", self.hold_s, 0.0)
        _finite_or_nan("acceptance_radius_m", self.acceptance_radius_m)
        if self.acceptance_radius_m == self.acceptance_radius_m and self.acceptance_radius_m <= 0.0:
            raise MissionError(f"acceptance_radius_m = {self.acceptance_radius_m}: expected > 0 or NaN")
        _finite_or_nan("yaw_rad", self.yaw_rad)


@dataclass(frozen=True)
class Takeoff:
    down_m: float
    """Target altitude as a down coordinate (NED)."""
    north_m: float = NAN
    east_m: float = NAN
    yaw_rad: float = NAN

    def __post_init__(self) -> None:
        _finite("down_m", self.down_m)
        for n in ("north_m", "east_m", "yaw_rad"):
            _finite_or_nan(n, getattr(self, n))


@dataclass(frozen=True)
class Land:
    north_m: float = NAN
    east_m: float = NAN
    yaw_rad: float = NAN

    def __post_init__(self) -> None:
        for n in ("north_m", "east_m", "yaw_rad"):
            _finite_or_nan(n, getattr(self, n))


@dataclass(frozen=True)
class ReturnToLaunch:
    pass


@dataclass(frozen=True)
class LoiterTime:
    duration_s: float
    north_m: float = NAN
    east_m: float = NAN
    down_m: float = NAN
    yaw_rad: float = NAN

    def __post_init__(self) -> None:
        _finite("duration_s", self.duration_s, 0.0)
        for n in ("north_m", "east_m", "down_m", "yaw_rad"):
            _finite_or_nan(n, getattr(self, n))


@dataclass(frozen=True)
class Delay:
    duration_s: float

    def __post_init__(self) -> None:
        _finite("duration_s", self.duration_s, 0.0)


class SpeedKind(enum.Enum):
    AIR = 0
    GROUND = 1
    CLIMB = 2
    DESCENT = 3


@dataclass(frozen=True)
class ChangeSpeed:
    speed_m_s: float
    """> 0: the new speed; -1: no change; -2 (or any other negative): back to the parameter."""
    kind: SpeedKind = SpeedKind.GROUND

    def __post_init__(self) -> None:
        _finite("speed_m_s", self.speed_m_s)
        if self.speed_m_s == 0.0:
            raise MissionError("speed_m_s = 0: expected > 0, -1 (no change) or -2 (default)")


MissionItem = Waypoint | Takeoff | Land | ReturnToLaunch | LoiterTime | Delay | ChangeSpeed
NAV_ITEMS = (Waypoint, Takeoff, Land, ReturnToLaunch, LoiterTime, Delay)


@dataclass(frozen=True)
class Mission:
    items: tuple[MissionItem, ...] = field(default_factory=tuple)
    start_index: int = 0

    def __post_init__(self) -> None:
        for i, item in enumerate(self.items):
            if not isinstance(item, (Waypoint, Takeoff, Land, ReturnToLaunch, LoiterTime, Delay, ChangeSpeed)):
                raise MissionError(f"item {i}: {item!r} is not a mission item")
        if self.items and not 0 <= self.start_index < len(self.items):
            raise MissionError(f"start_index = {self.start_index}: expected 0..{len(self.items) - 1}")

    def __len__(self) -> int:
        return len(self.items)

    def first_altitude_down(self) -> float:
        """The down coordinate of the first item that has one (NaN if none)."""
        for item in self.items:
            if isinstance(item, (Waypoint, Takeoff)):
                return item.down_m
            if isinstance(item, LoiterTime) and item.down_m == item.down_m:
                return item.down_m
        return NAN
