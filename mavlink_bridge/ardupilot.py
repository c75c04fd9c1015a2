"""The ArduPilot (ArduCopter) dialect: ``dscquad fly --dialect ardupilot``, for DroneKit and MAVProxy.

A thin mapping of the one vehicle (docs/vehicle.md, "ArduPilot dialect"):

* identity: MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_TYPE_QUADROTOR, ArduCopter 4.5.7
  in AUTOPILOT_VERSION, the ardupilotmega message set (EKF_STATUS_REPORT);
* modes: ArduCopter's custom mode numbers (ArduCopter/mode.h).  GUIDED and
  BRAKE are the vehicle's Hold (GUIDED also flies its takeoff, gotos and
  streamed setpoints), LOITER and POSHOLD its Position, ALT_HOLD its Altitude,
  STABILIZE its Stabilized (the stick modes, docs/sticks.md), AUTO its Mission,
  RTL its Return, LAND its Land.  The other pilot modes (ACRO, SPORT, DRIFT...)
  are refused with the reason.  The heartbeat shows the ArduCopter
  mode the user chose for as long as the vehicle is in a mode it covers;
* commands: DO_SET_MODE param2 = the mode number; NAV_TAKEOFF param7 above
  home, in GUIDED (or LOITER), armed and on the ground; arming refused in AUTO
  ("Mode not armable", as ArduCopter without AUTO_OPTIONS); refusals answered
  MAV_RESULT_FAILED; the force magic numbers 2989 (arm) and 21196 (disarm);
* guided gotos: MISSION_ITEM(_INT) with current = 2 in GUIDED (DroneKit's
  ``simple_goto``), answered by MISSION_ACK; SET_POSITION_TARGET_* used in
  GUIDED only;
* missions: home at seq 0 (sent on every download, replaced on every upload),
  the vehicle's items from seq 1; uploads requested with MISSION_REQUEST;
* parameters: ArduPilot's names and units where ArduCopter has the same
  parameter (:data:`NAMES`: WPNAV_SPEED in cm/s for MPC_XY_CRUISE...), the
  others under the vehicle's names; C-cast encoding with INT8/16/32 types;
* streams: REQUEST_DATA_STREAM sets the rates of ArduCopter's stream groups.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega

from autopilot.vehicle import Vehicle
from autopilot.vehicle.param_registry import ParamRangeError, VehicleParams
from dscquad.vehicle_types import FlightMode, Result
from mavlink_bridge import mavlink
from mavlink_bridge.dialect import DEFAULT_RATES_HZ, AvailableMode, Dialect, ModeError, ParamEncoding, WireParam

if TYPE_CHECKING:
    from dscquad.types import VehicleState
    from mavlink_bridge.gcs_link import Link

M = mavlink
A = ardupilotmega

#: ArduCopter's mode numbers (ArduCopter/mode.h ``enum class Number``; pymavlink's ``mode_mapping_acm``).
MODES = {
    "STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "CIRCLE": 7,
    "LAND": 9, "DRIFT": 11, "SPORT": 13, "FLIP": 14, "AUTOTUNE": 15, "POSHOLD": 16, "BRAKE": 17, "THROW": 18,
    "AVOID_ADSB": 19, "GUIDED_NOGPS": 20, "SMART_RTL": 21, "FLOWHOLD": 22, "FOLLOW": 23, "ZIGZAG": 24,
    "SYSTEMID": 25, "AUTOROTATE": 26, "AUTO_RTL": 27, "TURTLE": 28,
}  # fmt: skip
NAMES_BY_NUMBER = {n: name for name, n in MODES.items()}
GUIDED, LOITER, AUTO, RTL, LAND, POSHOLD, BRAKE = (MODES[k] for k in ("GUIDED", "LOITER", "AUTO", "RTL", "LAND",
                                                                       "POSHOLD", "BRAKE"))  # fmt: skip
STABILIZE, ALT_HOLD = MODES["STABILIZE"], MODES["ALT_HOLD"]

#: ArduCopter mode -> the vehicle mode it is, and the vehicle modes it goes on showing while the vehicle is in them.
FLOWN: dict[int, tuple[FlightMode, frozenset[FlightMode]]] = {
    GUIDED: (FlightMode.HOLD, frozenset({FlightMode.HOLD, FlightMode.TAKEOFF, FlightMode.OFFBOARD})),
    LOITER: (FlightMode.POSITION, frozenset({FlightMode.POSITION, FlightMode.HOLD, FlightMode.TAKEOFF})),
    BRAKE: (FlightMode.HOLD, frozenset({FlightMode.HOLD})),
    POSHOLD: (FlightMode.POSITION, frozenset({FlightMode.POSITION})),
    ALT_HOLD: (FlightMode.ALTITUDE, frozenset({FlightMode.ALTITUDE})),
    STABILIZE: (FlightMode.STABILIZED, frozenset({FlightMode.STABILIZED})),
    AUTO: (FlightMode.MISSION, frozenset({FlightMode.MISSION})),
    RTL: (FlightMode.RETURN, frozenset({FlightMode.RETURN})),
    LAND: (FlightMode.LAND, frozenset({FlightMode.LAND})),
}
#: The ArduCopter mode shown for a vehicle mode the user did not choose by an ArduCopter name.
SHOWN_BY_DEFAULT = {
    FlightMode.HOLD: LOITER,
    FlightMode.POSITION: POSHOLD,
    FlightMode.TAKEOFF: GUIDED,
    FlightMode.LAND: LAND,
    FlightMode.RETURN: RTL,
    FlightMode.MISSION: AUTO,
    FlightMode.OFFBOARD: GUIDED,
    FlightMode.ALTITUDE: ALT_HOLD,
    FlightMode.STABILIZED: STABILIZE,
}
#: HEARTBEAT.base_mode gets MAV_MODE_FLAG_GUIDED_ENABLED in these (GCS_MAVLINK_Copter::base_mode).
GUIDED_FLAG_MODES = frozenset({AUTO, RTL, LOITER, GUIDED, POSHOLD, BRAKE})

#: ArduCopter 4.5.7, official (``major << 24 | minor << 16 | patch << 8 | FIRMWARE_VERSION_TYPE``).
FLIGHT_SW_VERSION = (4 << 24) | (5 << 16) | (7 << 8) | M.FIRMWARE_VERSION_TYPE_OFFICIAL
#: GCS_MAVLINK_Copter::capabilities(), less terrain and compass calibration, which this vehicle does not have.
CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | M.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
    | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
)

#: EKF_STATUS_REPORT.flags of a healthy GPS-aided copter: attitude, velocities, positions (relative,
#: absolute, vertical) and their predictions (AP_NavEKF3 ``send_status_report``); DroneKit's is_armable
#: needs EKF_PRED_POS_HORIZ_ABS.
EKF_HEALTHY = (
    A.EKF_ATTITUDE
    | A.EKF_VELOCITY_HORIZ
    | A.EKF_VELOCITY_VERT
    | A.EKF_POS_HORIZ_REL
    | A.EKF_POS_HORIZ_ABS
    | A.EKF_POS_VERT_ABS
    | A.EKF_PRED_POS_HORIZ_REL
    | A.EKF_PRED_POS_HORIZ_ABS
)

UID_BASE = 0x0A9C_0000_0000_0000

_I8, _I16, _I32, _F = M.MAV_PARAM_TYPE_INT8, M.MAV_PARAM_TYPE_INT16, M.MAV_PARAM_TYPE_INT32, M.MAV_PARAM_TYPE_REAL32

#: ArduCopter's name, its wire type, the scale from the vehicle parameter's unit and ArduCopter's unit (said in
#: refusals: "WPNAV_SPEED = 5000: out of range [10, 1000] cm/s"), for each vehicle parameter
#: that has an ArduCopter counterpart (units from the ``@Units`` tags of ArduCopter/Parameters.cpp, AC_WPNav).
NAMES: dict[str, tuple[str, int, float, str]] = {
    "MPC_XY_CRUISE": ("WPNAV_SPEED", _F, 100.0, "cm/s"),  # m/s -> cm/s
    "MPC_Z_V_AUTO_UP": ("WPNAV_SPEED_UP", _F, 100.0, "cm/s"),
    "MPC_Z_V_AUTO_DN": ("WPNAV_SPEED_DN", _F, 100.0, "cm/s"),
    "MPC_ACC_HOR": ("WPNAV_ACCEL", _F, 100.0, "cm/s/s"),  # m/s^2 -> cm/s/s
    "NAV_ACC_RAD": ("WPNAV_RADIUS", _F, 100.0, "cm"),  # m -> cm
    "RTL_RETURN_ALT": ("RTL_ALT", _I32, 100.0, "cm"),  # m -> cm
    "MPC_LAND_SPEED": ("LAND_SPEED", _I16, 100.0, "cm/s"),  # m/s -> cm/s
    "MIS_TAKEOFF_ALT": ("PILOT_TKOFF_ALT", _F, 100.0, "cm"),  # m -> cm
    "COM_DL_LOSS_T": ("FS_GCS_TIMEOUT", _F, 1.0, "s"),  # s
    "DSC_MAX_TILT": ("ANGLE_MAX", _I16, 18000.0 / math.pi, "cdeg"),  # rad -> centidegrees
    "GF_MAX_HOR_DIST": ("FENCE_RADIUS", _F, 1.0, "m"),  # m (AC_Fence)
    "GF_MAX_VER_DIST": ("FENCE_ALT_MAX", _F, 1.0, "m"),  # m
    "MPC_VEL_MANUAL": ("LOIT_SPEED", _F, 100.0, "cm/s"),  # m/s -> cm/s (AC_Loiter)
    "MPC_ACC_HOR_MAX": ("LOIT_ACC_MAX", _F, 100.0, "cm/s/s"),  # m/s^2 -> cm/s/s
    "MPC_Z_VEL_MAX_UP": ("PILOT_SPEED_UP", _I16, 100.0, "cm/s"),  # m/s -> cm/s
    "MPC_Z_VEL_MAX_DN": ("PILOT_SPEED_DN", _I16, 100.0, "cm/s"),
    "MPC_MAN_Y_MAX": ("PILOT_Y_RATE", _F, 1.0, "deg/s"),  # deg/s
    "COM_RC_LOSS_T": ("RC_OVERRIDE_TIME", _F, 1.0, "s"),  # s: overrides older than this are gone (RC_Channels)
}

#: Vehicle parameters with PX4's meaning and no ArduCopter counterpart to show them under: not shown (the battery
#: failsafe's actions are BATT_FS_LOW_ACT and BATT_FS_CRT_ACT here).
PX4_ONLY = frozenset({"COM_LOW_BAT_ACT", "GF_ACTION", "NAV_RCL_ACT"})  # FENCE_ENABLE/_ACTION; FS_THR_ENABLE

#: ArduCopter's stick defaults, set on the vehicle's parameters by this dialect (ArduCopter 4.5 @Param defaults):
#: LOIT_SPEED 1250 cm/s, LOIT_ACC_MAX 500 cm/s/s, PILOT_SPEED_UP 250 cm/s, PILOT_SPEED_DN 0 (= PILOT_SPEED_UP),
#: PILOT_Y_RATE 202.5 deg/s, ANGLE_MAX 3000 cdeg (the manual tilt), RC_OVERRIDE_TIME 3 s; no expo and no
#: normalised dead zone (ArduCopter's dead bands are in PWM: rc_deadband_pwm).
STICK_DEFAULTS = {
    "MPC_VEL_MANUAL": 12.5, "MPC_ACC_HOR_MAX": 5.0, "MPC_Z_VEL_MAX_UP": 2.5, "MPC_Z_VEL_MAX_DN": 2.5,
    "MPC_MAN_Y_MAX": 202.5, "MPC_MAN_TILT_MAX": 30.0, "COM_RC_LOSS_T": 3.0, "MAN_DEADZONE": 0.0,
    "MPC_XY_MAN_EXPO": 0.0, "MPC_Z_MAN_EXPO": 0.0, "MPC_YAW_EXPO": 0.0,
}  # fmt: skip
#: FS_THR_ENABLE (ArduCopter/Parameters.cpp @Values) -> NAV_RCL_ACT: 0 off, 1 RTL, 2 continue the mission
#: in AUTO else RTL (-> Return), 3 land, 4 SmartRTL or RTL (-> Return), 5 SmartRTL or land (-> Land), 6 DO_LAND_START
#: or RTL (-> Return), 7 brake or land (-> Hold).
FS_THR_ACTIONS = {0: 0, 1: 2, 2: 2, 3: 3, 4: 2, 5: 3, 6: 2, 7: 1}

#: ArduCopter's FENCE_ACTION (AC_Fence.cpp ``@Values``) -> the vehicle's GF_ACTION (PX4's numbering): 0 report
#: only -> warn, 1 RTL or land -> Return, 2 always land -> Land, 3 SmartRTL or RTL -> Return (no SmartRTL here),
#: 4 brake or land -> Hold, 5 SmartRTL or land -> Return.
FENCE_ACTIONS = {0: 1, 1: 3, 2: 5, 3: 3, 4: 2, 5: 3}
#: ArduCopter's fence defaults (AC_Fence.cpp): off, RTL, a 150 m circle and a 100 m ceiling once enabled.
FENCE_DEFAULTS = {"FENCE_ENABLE": 0, "FENCE_ACTION": 1, "GF_MAX_HOR_DIST": 150.0, "GF_MAX_VER_DIST": 100.0}


class FenceSettings:
    """FENCE_ENABLE and FENCE_ACTION over the vehicle's one GF_ACTION: enabled, GF_ACTION is FENCE_ACTION's
    counterpart (:data:`FENCE_ACTIONS`); disabled, it is 0 (none) and FENCE_ACTION is remembered."""

    def __init__(self, params: VehicleParams) -> None:
        self.enabled = bool(FENCE_DEFAULTS["FENCE_ENABLE"])
        self.action = int(FENCE_DEFAULTS["FENCE_ACTION"])
        for name in ("GF_MAX_HOR_DIST", "GF_MAX_VER_DIST"):
            params.set(name, FENCE_DEFAULTS[name])
        self._apply(params)

    def _apply(self, params: VehicleParams) -> None:
        params.set("GF_ACTION", FENCE_ACTIONS[self.action] if self.enabled else 0)

    def field(self, name: str) -> _FenceField:
        return _FenceField(self, name)


class MappedEnum:
    """An ArduCopter enum over one vehicle enum (FS_THR_ENABLE over NAV_RCL_ACT): the wire value is kept."""

    def __init__(self, name: str, source: str, mapping: dict[int, int], default: int, params: VehicleParams) -> None:
        self.name, self.source, self.mapping = name, source, mapping
        self.wire = default
        params.set(source, mapping[default])

    def read(self, params: VehicleParams) -> float:
        return float(self.wire)

    def write(self, params: VehicleParams, wire_value: float) -> None:
        if wire_value not in self.mapping:
            raise ParamRangeError(f"{self.name} = {wire_value:g}: expected one of {', '.join(map(str, self.mapping))}")
        params.set(self.source, self.mapping[int(wire_value)])
        self.wire = int(wire_value)


class _FenceField:
    def __init__(self, settings: FenceSettings, name: str) -> None:
        self.settings, self.name = settings, name

    def read(self, params: VehicleParams) -> float:
        return float(self.settings.enabled if self.name == "FENCE_ENABLE" else self.settings.action)

    def write(self, params: VehicleParams, wire_value: float) -> None:
        allowed = (0, 1) if self.name == "FENCE_ENABLE" else tuple(FENCE_ACTIONS)
        if wire_value not in allowed:
            raise ParamRangeError(f"{self.name} = {wire_value:g}: expected one of {', '.join(map(str, allowed))}")
        if self.name == "FENCE_ENABLE":
            self.settings.enabled = bool(wire_value)
        else:
            self.settings.action = int(wire_value)
        self.settings._apply(params)


#: Read-only constants DroneKit and MAVProxy users look for: the GCS id, the frame (quad, X) and the arming
#: checks (all on: MAVProxy's arm module says "Arming checks disabled" without it).
CONSTANTS = (("SYSID_MYGCS", _I16, 255), ("FRAME_CLASS", _I8, 1), ("FRAME_TYPE", _I8, 1), ("ARMING_CHECK", _I32, 1))
#: The RC dead bands (PWM) the dialect applies to RC_CHANNELS_OVERRIDE, shown read-only under ArduCopter's names.
RC_DEADBANDS = (("RC1_DZ", 0), ("RC2_DZ", 1), ("THR_DZ", 2), ("RC4_DZ", 3))

#: REQUEST_DATA_STREAM's stream ids -> the messages of ArduCopter's groups this vehicle sends (GCS_Mavlink.cpp).
STREAMS: dict[int, tuple[int, ...]] = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (
        M.MAVLINK_MSG_ID_SYS_STATUS,
        M.MAVLINK_MSG_ID_MISSION_CURRENT,
        M.MAVLINK_MSG_ID_GPS_RAW_INT,
        M.MAVLINK_MSG_ID_BATTERY_STATUS,
    ),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
    M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_VFR_HUD,),
    M.MAV_DATA_STREAM_EXTRA3: (A.MAVLINK_MSG_ID_EKF_STATUS_REPORT,),
}


class ArduCopterDialect(Dialect):
    """ArduCopter SITL as DroneKit and MAVProxy know it."""

    name = "ardupilot"
    autopilot = M.MAV_AUTOPILOT_ARDUPILOTMEGA
    param_encoding = ParamEncoding.C_CAST
    param_hash = False
    mission_seq_offset = 1
    legacy_mission_requests = True
    guided_items = True
    takeoff_alt_relative = True
    force_arm_magic = 2989.0
    rc_pitch_forward_low = True  # ArduCopter: pitch stick forward is low PWM on channel 2
    #: RC1_DZ, RC2_DZ, RC4_DZ 20 us (RC_Channel.cpp) and THR_DZ 100 on throttle (ArduCopter/Parameters.cpp).
    rc_deadband_pwm = (20, 20, 100, 20)
    module = ardupilotmega

    def __init__(self, params: VehicleParams, sysid: int) -> None:
        super().__init__(params, sysid)
        self._shown: dict[FlightMode, int] = dict(SHOWN_BY_DEFAULT)
        self._pending: tuple[int, frozenset[FlightMode]] | None = None

    # -- identity ----------------------------------------------------------------------
    def shown_mode(self, vehicle: Vehicle) -> int:
        """The ArduCopter mode number the heartbeat shows for the vehicle's mode now."""
        return self._shown[vehicle.mode]

    def heartbeat(self, vehicle: Vehicle) -> mavlink.MAVLink_message:
        shown = self.shown_mode(vehicle)
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        base |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if shown in GUIDED_FLAG_MODES:
            base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        if vehicle.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        if vehicle.last_state is None:
            status = M.MAV_STATE_BOOT
        elif vehicle.failsafe:
            status = M.MAV_STATE_CRITICAL
        elif vehicle.landed:
            status = M.MAV_STATE_STANDBY
        else:
            status = M.MAV_STATE_ACTIVE
        return M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, shown, status, 3)

    def autopilot_version(self) -> mavlink.MAVLink_message:
        return M.MAVLink_autopilot_version_message(
            CAPABILITIES,
            FLIGHT_SW_VERSION,
            0,
            0,
            0,
            [0] * 8,
            [0] * 8,
            [0] * 8,
            0,
            0,
            0x0A9C_0000_0000_0000 + self.sysid,
        )

    def default_rates(self) -> dict[int, tuple[float, float]]:
        rates = dict(DEFAULT_RATES_HZ)
        rates[A.MAVLINK_MSG_ID_EKF_STATUS_REPORT] = (1.0, 1.0)
        return rates

    def build(self, vehicle: Vehicle, msg_id: int, state: VehicleState | None) -> mavlink.MAVLink_message | None:
        if msg_id == A.MAVLINK_MSG_ID_EKF_STATUS_REPORT:
            v = vehicle
            ok = v.telemetry_ok and v.last_state is not None
            return A.MAVLink_ekf_status_report_message(EKF_HEALTHY if ok else 0, 0.05, 0.05, 0.05, 0.05, 0.0)
        return None

    # -- modes and commands ----------------------------------------------------------
    def mode_request(self, vehicle: Vehicle, base_mode: int, main: float, sub: float) -> FlightMode | None:
        if not base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            raise ModeError("only ArduCopter custom modes (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) are supported")
        number = int(main) if main == main else -1
        if number not in FLOWN:
            name = NAMES_BY_NUMBER.get(number, str(number))
            if number in NAMES_BY_NUMBER:
                raise ModeError(f"Mode change to {name} failed: this vehicle does not fly it")
            raise ModeError(f"Mode change to {name} failed: no such mode")
        mode, covers = FLOWN[number]
        if self.shown_mode(vehicle) == number and (vehicle.mode is mode or vehicle.mode is FlightMode.TAKEOFF
                                                   or number != LOITER):  # fmt: skip
            return None  # already in it: as ArduCopter, nothing changes (LOITER shown at boot is still Hold)
        if vehicle.mode in covers and mode is FlightMode.HOLD:
            self._show(number, covers)
            return None  # GUIDED <-> LOITER while holding or taking off: the same flight, another name
        if mode is FlightMode.MISSION and not vehicle.mission.items:
            raise ModeError("Mode change to AUTO failed: no mission")
        self._pending = (number, covers)
        return mode

    def mode_accepted(self) -> None:
        if self._pending is not None:
            self._show(*self._pending)
            self._pending = None

    def _show(self, number: int, covers: frozenset[FlightMode]) -> None:
        for mode in covers:
            self._shown[mode] = number

    def set_mode_params(self, custom_mode: int) -> tuple[float, float]:
        return float(custom_mode), 0.0

    def available_modes(self) -> list[AvailableMode]:
        """The ArduCopter modes this vehicle flies, by number, with their standard modes (as ArduCopter 4.6)."""
        std = {LOITER: M.MAV_STANDARD_MODE_POSITION_HOLD, POSHOLD: M.MAV_STANDARD_MODE_POSITION_HOLD,
               ALT_HOLD: M.MAV_STANDARD_MODE_ALTITUDE_HOLD, RTL: M.MAV_STANDARD_MODE_SAFE_RECOVERY,
               AUTO: M.MAV_STANDARD_MODE_MISSION, LAND: M.MAV_STANDARD_MODE_LAND}  # fmt: skip
        return [AvailableMode(NAMES_BY_NUMBER[n], n, std.get(n, 0)) for n in sorted(FLOWN)]

    def result_code(self, result: Result) -> int:
        if result in (Result.DENIED, Result.TEMPORARILY_REJECTED):
            return int(M.MAV_RESULT_FAILED)  # ArduCopter: a refused arm, takeoff or mode change is FAILED
        return super().result_code(result)

    def arm_refusal(self, vehicle: Vehicle) -> str:
        if self.shown_mode(vehicle) == AUTO:
            return "Arm: Mode not armable"  # ModeAuto::allows_arming without AUTO_OPTIONS
        return ""

    def takeoff_refusal(self, vehicle: Vehicle) -> str:
        if not vehicle.armed:
            return "Takeoff: vehicle not armed"
        if not vehicle.landed:
            return "Takeoff: already flying"
        if self.shown_mode(vehicle) not in (GUIDED, LOITER):
            return f"Takeoff: {NAMES_BY_NUMBER[self.shown_mode(vehicle)]} has no user takeoff"
        return ""

    def guided(self, vehicle: Vehicle) -> bool:
        return self.shown_mode(vehicle) == GUIDED

    def setpoint_received(self, vehicle: Vehicle) -> None:
        """In GUIDED and flying, a setpoint is flown at once (the vehicle's Offboard, still shown as GUIDED)."""
        if vehicle.mode is not FlightMode.OFFBOARD and vehicle.armed and not vehicle.landed:
            vehicle.set_mode(FlightMode.OFFBOARD, user=False)  # after a disarm: back to GUIDED's Hold

    def request_data_stream(self, link: Link, stream_id: int, rate_hz: int, start: int) -> None:
        groups = list(STREAMS) if stream_id == M.MAV_DATA_STREAM_ALL else [stream_id]
        for g in groups:
            for msg_id in STREAMS.get(g, ()):
                if start and rate_hz > 0:
                    link.set_interval(msg_id, 1.0 / min(float(rate_hz), 50.0))
                else:
                    link.set_interval(msg_id, None)

    def accepts_setpoints(self, vehicle: Vehicle) -> bool:
        return self.guided(vehicle)

    # -- parameters ----------------------------------------------------------------
    def param_rows(self, params: VehicleParams, sysid: int) -> list[WireParam]:
        rows = []
        fence = FenceSettings(params)
        rows += [WireParam(n, _I8, derived=fence.field(n)) for n in ("FENCE_ENABLE", "FENCE_ACTION")]
        for name, value in STICK_DEFAULTS.items():
            params.set(name, value)
        rows.append(WireParam("FS_THR_ENABLE", _I8, derived=MappedEnum("FS_THR_ENABLE", "NAV_RCL_ACT",
                                                                         FS_THR_ACTIONS, 1, params)))  # fmt: skip
        for name in params.names():
            spec = params.spec(name)
            if name in PX4_ONLY:
                continue
            if name in NAMES:
                wire, kind, scale, unit = NAMES[name]
                rows.append(WireParam(wire, kind, name, scale, unit=unit))
            else:
                rows.append(WireParam(name, _I32 if spec.integer else _F, name))
        rows += [WireParam(name, kind, value=value) for name, kind, value in CONSTANTS]
        rows += [WireParam(name, _I16, value=self.rc_deadband_pwm[ch]) for name, ch in RC_DEADBANDS]
        rows.append(WireParam("SYSID_THISMAV", _I16, value=sysid))
        return rows
