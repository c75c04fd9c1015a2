"""The PX4 identity this vehicle speaks: MAV_AUTOPILOT_PX4 and PX4's custom modes.

PX4 packs its mode into HEARTBEAT.custom_mode as ``main_mode << 16 |
sub_mode << 24`` (px4_custom_mode.h) and takes it back in MAV_CMD_DO_SET_MODE
as param2 = main mode, param3 = sub mode, with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
in param1.  MAVSDK, QGroundControl, MAVProxy and pymavlink all decode these
numbers when the autopilot is MAV_AUTOPILOT_PX4.
"""

from __future__ import annotations

import enum

from autopilot.vehicle import FlightMode
from mavlink_bridge import mavlink


class MainMode(enum.IntEnum):
    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7
    RATTITUDE = 8
    SIMPLE = 9
    TERMINATION = 10


class AutoSubMode(enum.IntEnum):
    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6
    RESERVED = 7
    FOLLOW_TARGET = 8
    PRECLAND = 9
    VTOL_TAKEOFF = 10


#: Our modes as (main, sub).
MODE_TO_PX4: dict[FlightMode, tuple[int, int]] = {
    FlightMode.HOLD: (MainMode.AUTO, AutoSubMode.LOITER),
    FlightMode.POSITION: (MainMode.POSCTL, 0),
    FlightMode.TAKEOFF: (MainMode.AUTO, AutoSubMode.TAKEOFF),
    FlightMode.LAND: (MainMode.AUTO, AutoSubMode.LAND),
    FlightMode.RETURN: (MainMode.AUTO, AutoSubMode.RTL),
    FlightMode.MISSION: (MainMode.AUTO, AutoSubMode.MISSION),
    FlightMode.OFFBOARD: (MainMode.OFFBOARD, 0),
}

#: PX4 modes that need a pilot on sticks: refused (no RC on this vehicle).
MANUAL_MAIN_MODES = (MainMode.MANUAL, MainMode.ALTCTL, MainMode.ACRO, MainMode.STABILIZED, MainMode.RATTITUDE)


class ModeError(ValueError):
    """A (main, sub) pair that is not a PX4 mode this vehicle flies; the message says why."""


def custom_mode(mode: FlightMode) -> int:
    main, sub = MODE_TO_PX4[mode]
    return (int(main) << 16) | (int(sub) << 24)


def decode_custom_mode(value: int) -> tuple[int, int]:
    return (value >> 16) & 0xFF, (value >> 24) & 0xFF


def mode_from_px4(main: int, sub: int) -> FlightMode:
    """Our mode for a PX4 (main, sub) pair, or ModeError."""
    if main == MainMode.AUTO:
        for mode, (m, s) in MODE_TO_PX4.items():
            if m == MainMode.AUTO and s == sub:
                return mode
        if sub == AutoSubMode.READY:
            return FlightMode.HOLD
        raise ModeError(f"AUTO sub mode {sub} is not supported here")
    if main == MainMode.POSCTL:
        return FlightMode.POSITION
    if main == MainMode.OFFBOARD:
        return FlightMode.OFFBOARD
    if main in set(int(m) for m in MANUAL_MAIN_MODES):
        raise ModeError(f"{MainMode(main).name} needs manual control input, and this vehicle has no RC")
    raise ModeError(f"main mode {main} is not supported here")


def base_mode(mode: FlightMode, armed: bool) -> int:
    """HEARTBEAT.base_mode as PX4 fills it."""
    flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if armed:
        flags |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    if mode is FlightMode.POSITION:
        flags |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        flags |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    elif mode is FlightMode.OFFBOARD:
        flags |= mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    else:
        flags |= mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        flags |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED
    return flags
