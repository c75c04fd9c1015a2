"""The types a ground station's client and the vehicle share: modes, landed states, severities, command results,
offboard setpoints, home.

Plain data with no behaviour, in the kernel so that a ground station's side
(:mod:`mavlink_bridge.vehicle_client`, :mod:`missions.api`) speaks them without
importing flight code; the vehicle (:mod:`autopilot.vehicle`) answers in them.
The MAVLink side (``mavlink_bridge``) maps them onto its messages; nothing here
knows MAVLink.  Mission items are :mod:`dscquad.mission_items`.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import NamedTuple

NAN = math.nan


class FlightMode(enum.Enum):
    """The vehicle's modes (PX4's names; docs/vehicle.md)."""

    HOLD = "Hold"
    POSITION = "Position"
    TAKEOFF = "Takeoff"
    LAND = "Land"
    RETURN = "Return"
    MISSION = "Mission"
    OFFBOARD = "Offboard"
    ALTITUDE = "Altitude"
    STABILIZED = "Stabilized"


class LandedState(enum.IntEnum):
    """Numbered as MAV_LANDED_STATE."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class Severity(enum.IntEnum):
    """Numbered as syslog / MAV_SEVERITY."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


class Result(enum.Enum):
    ACCEPTED = "accepted"
    TEMPORARILY_REJECTED = "temporarily rejected"
    DENIED = "denied"
    UNSUPPORTED = "unsupported"
    FAILED = "failed"


@dataclass(frozen=True)
class CommandResult:
    """What a command to the vehicle came to, and why (the reason a ground station shows)."""

    result: Result
    reason: str = ""

    @property
    def ok(self) -> bool:
        return self.result is Result.ACCEPTED


ACCEPTED = CommandResult(Result.ACCEPTED)


def denied(reason: str) -> CommandResult:
    return CommandResult(Result.DENIED, reason)


class OffboardSetpoint(NamedTuple):
    """A setpoint in the local NED frame; NaN fields are ignored (the type mask)."""

    north_m: float = NAN
    east_m: float = NAN
    down_m: float = NAN
    v_north_m_s: float = NAN
    v_east_m_s: float = NAN
    v_down_m_s: float = NAN
    a_north_m_s2: float = NAN
    a_east_m_s2: float = NAN
    a_down_m_s2: float = NAN
    yaw_rad: float = NAN
    yaw_rate_rad_s: float = NAN


class Home(NamedTuple):
    north_m: float
    east_m: float
    down_m: float
    yaw_rad: float
