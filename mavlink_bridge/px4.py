"""The PX4 dialect (the default): MAV_AUTOPILOT_PX4, PX4's custom modes, identity and parameters.

PX4 packs its mode into HEARTBEAT.custom_mode as ``main_mode << 16 |
sub_mode << 24`` (px4_custom_mode.h) and takes it back in MAV_CMD_DO_SET_MODE
as param2 = main mode, param3 = sub mode, with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
in param1.  MAVSDK, QGroundControl, MAVProxy and pymavlink all decode these
numbers when the autopilot is MAV_AUTOPILOT_PX4.

Identity (docs/vehicle.md): AUTOPILOT_VERSION says PX4 v1.15.4 official, which
clears QGroundControl's "please upgrade" check (below 1.4.1) and its ``>= 1.14``
branches.  Parameters: the vehicle's own (integers as INT32, bytewise, as PX4
sends them), plus the constants QGroundControl and MAVSDK read on connect
(:data:`IDENTITY_PARAMS`), read-only; ``_HASH_CHECK`` opens each list.
"""

from __future__ import annotations

import enum
from typing import TYPE_CHECKING

from dscquad.vehicle_types import FlightMode
from mavlink_bridge import mavlink
from mavlink_bridge.dialect import AvailableMode, Dialect, ModeError, ParamEncoding, WireParam

if TYPE_CHECKING:  # annotations only: a ground station's client imports the mode numbers from here
    from autopilot.vehicle import Vehicle
    from autopilot.vehicle.param_registry import VehicleParams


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
    FlightMode.ALTITUDE: (MainMode.ALTCTL, 0),
    FlightMode.STABILIZED: (MainMode.STABILIZED, 0),
}

#: PX4 modes for a pilot on sticks that this vehicle does not fly (rates, not attitudes: docs/sticks.md).
MANUAL_MAIN_MODES = (MainMode.ACRO, MainMode.RATTITUDE)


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
    if main == MainMode.ALTCTL:
        return FlightMode.ALTITUDE
    if main in (MainMode.STABILIZED, MainMode.MANUAL):  # a multicopter's Manual is Stabilized (PX4)
        return FlightMode.STABILIZED
    if main in set(int(m) for m in MANUAL_MAIN_MODES):
        raise ModeError(f"{MainMode(main).name} (rate control) is not flown by this vehicle's cascade")
    raise ModeError(f"main mode {main} is not supported here")


def base_mode(mode: FlightMode, armed: bool) -> int:
    """HEARTBEAT.base_mode as PX4 fills it."""
    flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if armed:
        flags |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    if mode is FlightMode.POSITION:
        flags |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        flags |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    elif mode in (FlightMode.ALTITUDE, FlightMode.STABILIZED):
        flags |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
    elif mode is FlightMode.OFFBOARD:
        flags |= mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    else:
        flags |= mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        flags |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED
    return int(flags)


#: PX4 v1.15.4, an official release: ``major << 24 | minor << 16 | patch << 8 | FIRMWARE_VERSION_TYPE``,
#: as PX4's ``px4_firmware_version()`` and QGroundControl's decoding (docs/vehicle.md).
FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (4 << 8) | mavlink.FIRMWARE_VERSION_TYPE_OFFICIAL

#: What PX4 advertises (``Mavlink::send_autopilot_capabilities``) less what this vehicle does not serve:
#: FTP (it serves only the component metadata: MAVProxy would try its parameter file), SET_ATTITUDE_TARGET and
#: SET_ACTUATOR_TARGET.
CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)

_I, _F = mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_REAL32

#: Read-only constants: what QGroundControl and MAVSDK read from a PX4 vehicle on connect, with PX4 SITL's
#: values.  PX4's own list of "parameters QGC can't tolerate not finding" (mavlink_parameters.cpp,
#: MavlinkParametersManager::send), QGC's COM_RC_IN_MODE (1: no RC needed, PX4AutoPilotPlugin) and
#: SYS_AUTOSTART (10040: PX4's SIH quadrotor X airframe), the sensor ids of PX4 SITL's rcS (so that QGC
#: shows the sensors calibrated), MAVSDK's SYS_HITL, and MAV_SYS_ID (the system id; set it with --sysid).
#: Vehicle parameters with ArduCopter's names and meaning (the battery failsafe's actions): the PX4 dialect
#: does not show them (PX4's is COM_LOW_BAT_ACT).
ARDUPILOT_ONLY = frozenset({"BATT_FS_LOW_ACT", "BATT_FS_CRT_ACT"})

IDENTITY_PARAMS: tuple[tuple[str, int, float], ...] = (
    ("BAT1_N_CELLS", _I, 4),
    ("CAL_ACC0_ID", _I, 1310988),
    ("CAL_GYRO0_ID", _I, 1310988),
    ("CAL_MAG0_ID", _I, 197388),
    ("CAL_MAG0_ROT", _I, -1),
    ("CAL_MAG1_ID", _I, 0),
    ("CAL_MAG1_ROT", _I, -1),
    ("CAL_MAG2_ID", _I, 0),
    ("CAL_MAG2_ROT", _I, -1),
    ("CAL_MAG3_ID", _I, 0),
    ("CAL_MAG3_ROT", _I, -1),
    ("COM_RC_IN_MODE", _I, 1),
    ("SENS_BOARD_ROT", _I, 0),
    ("SENS_BOARD_X_OFF", _F, 0.0),
    ("SENS_BOARD_Y_OFF", _F, 0.0),
    ("SENS_BOARD_Z_OFF", _F, 0.0),
    ("SENS_DPRES_OFF", _F, 0.0),
    ("SYS_AUTOCONFIG", _I, 0),
    ("SYS_AUTOSTART", _I, 10040),
    ("SYS_HAS_MAG", _I, 1),
    ("SYS_HITL", _I, 0),
    ("SYS_PARAM_VER", _I, 1),
    ("TRIG_MODE", _I, 0),
    ("UAVCAN_ENABLE", _I, 0),
)


class Px4Dialect(Dialect):
    """PX4 SITL as MAVSDK and QGroundControl know it."""

    name = "px4"
    autopilot = mavlink.MAV_AUTOPILOT_PX4
    param_encoding = ParamEncoding.BYTEWISE
    param_hash = True
    component_metadata = True

    def available_modes(self) -> list[AvailableMode]:
        """PX4's names (``mode_util::getModeName``) and MAV_STANDARD_MODE of the modes this vehicle flies."""
        std = {
            FlightMode.POSITION: mavlink.MAV_STANDARD_MODE_POSITION_HOLD,
            FlightMode.ALTITUDE: mavlink.MAV_STANDARD_MODE_ALTITUDE_HOLD,
            FlightMode.RETURN: mavlink.MAV_STANDARD_MODE_SAFE_RECOVERY,
            FlightMode.MISSION: mavlink.MAV_STANDARD_MODE_MISSION,
            FlightMode.LAND: mavlink.MAV_STANDARD_MODE_LAND,
            FlightMode.TAKEOFF: mavlink.MAV_STANDARD_MODE_TAKEOFF,
        }
        advanced = 1  # MAV_MODE_PROPERTY_ADVANCED
        return [
            AvailableMode(m.value, custom_mode(m), std.get(m, 0), advanced if m is FlightMode.OFFBOARD else 0)
            for m in MODE_TO_PX4
        ]

    def heartbeat(self, vehicle: Vehicle) -> mavlink.MAVLink_message:
        if vehicle.last_state is None:
            status = mavlink.MAV_STATE_UNINIT
        elif vehicle.failsafe:
            status = mavlink.MAV_STATE_CRITICAL
        elif vehicle.armed:
            status = mavlink.MAV_STATE_ACTIVE
        else:
            status = mavlink.MAV_STATE_STANDBY
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR,
            mavlink.MAV_AUTOPILOT_PX4,
            base_mode(vehicle.mode, vehicle.armed),
            custom_mode(vehicle.mode),
            status,
            3,
        )

    def autopilot_version(self) -> mavlink.MAVLink_message:
        # PX4 SITL offsets the uid by sysid - 1 so that instances differ (Mavlink::send_autopilot_capabilities).
        uid = 0x0D5C_0000_0000_0000 + self.sysid - 1
        return mavlink.MAVLink_autopilot_version_message(
            CAPABILITIES, FLIGHT_SW_VERSION, FLIGHT_SW_VERSION, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, uid
        )

    def mode_request(self, vehicle: Vehicle, base_mode: int, main: float, sub: float) -> FlightMode | None:
        if not base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            raise ModeError("Mode change: only PX4 custom modes (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) are supported")
        main_i = int(main) if main == main else 0
        sub_i = int(sub) if sub == sub else 0
        try:
            return mode_from_px4(main_i, sub_i)
        except ModeError as exc:
            raise ModeError(f"Mode change denied: {exc}") from None

    def set_mode_params(self, custom_mode: int) -> tuple[float, float]:
        main, sub = decode_custom_mode(custom_mode)
        return float(main), float(sub)

    def param_rows(self, params: VehicleParams, sysid: int) -> list[WireParam]:
        rows = [r for r in super().param_rows(params, sysid) if r.name not in ARDUPILOT_ONLY]
        rows += [WireParam(name, kind, value=value) for name, kind, value in IDENTITY_PARAMS]
        rows.append(WireParam("MAV_SYS_ID", _I, value=sysid))
        return rows
