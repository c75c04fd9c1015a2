"""What a MAVLink dialect maps, and the one interface the ground-station services use for it.

The vehicle (:class:`autopilot.vehicle.Vehicle`), its missions and its
parameters (:mod:`autopilot.vehicle.param_registry`) exist once.  A dialect is
a thin mapping of them onto what one autopilot family's ground stations
expect: the identity (HEARTBEAT, AUTOPILOT_VERSION), the custom mode numbers,
the parameter names, units and wire types, where a mission starts (PX4 at seq
0, ArduPilot after its home item at seq 0) and a few command conventions.

Two dialects exist: :class:`mavlink_bridge.px4.Px4Dialect` (the default, PX4
SITL) and :class:`mavlink_bridge.ardupilot.ArduCopterDialect`
(``dscquad fly --dialect ardupilot``).  Services call the methods below and
never import either module; :func:`mavlink_bridge.dialects.make_dialect` picks one by name.

Parameters on the wire are a :class:`ParamTable`: each row names a vehicle
parameter (with a scale from the vehicle's unit to the wire's, e.g. m/s to
cm/s) or is a constant of the dialect (read-only, e.g. PX4's ``SYS_AUTOSTART``).
"""

from __future__ import annotations

import enum
import math
import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from dscquad.parameters import ParamRangeError, UnknownParamError
from dscquad.vehicle_types import FlightMode, Result
from mavlink_bridge import mavlink

if TYPE_CHECKING:  # the vehicle's types, for annotations only: a ground station's client imports this module
    from autopilot.vehicle import Vehicle
    from autopilot.vehicle.param_registry import ParamSpec, VehicleParams
    from dscquad.types import VehicleState
    from mavlink_bridge.gcs_link import Link

M = mavlink

#: Default telemetry rates in Hz, (ground-station link, API link): PX4-like, a dialect may add its own.
DEFAULT_RATES_HZ: dict[int, tuple[float, float]] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: (1.0, 1.0),
    M.MAVLINK_MSG_ID_SYS_STATUS: (2.0, 5.0),
    M.MAVLINK_MSG_ID_ATTITUDE: (20.0, 50.0),
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: (10.0, 50.0),
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: (20.0, 30.0),
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: (10.0, 30.0),
    M.MAVLINK_MSG_ID_HOME_POSITION: (0.5, 0.5),
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: (2.0, 5.0),
    M.MAVLINK_MSG_ID_VFR_HUD: (4.0, 10.0),
    M.MAVLINK_MSG_ID_GPS_RAW_INT: (2.0, 5.0),
    M.MAVLINK_MSG_ID_MISSION_CURRENT: (1.0, 1.0),
    M.MAVLINK_MSG_ID_BATTERY_STATUS: (0.5, 0.5),  # PX4's "normal" and "onboard" streams; only with a battery
    M.MAVLINK_MSG_ID_RC_CHANNELS: (5.0, 5.0),  # PX4's normal and onboard stream rates (mavlink_main.cpp)
}

#: The MAV_RESULT of each of the vehicle's command results (a dialect may map them otherwise).
RESULTS = {
    Result.ACCEPTED: M.MAV_RESULT_ACCEPTED,
    Result.TEMPORARILY_REJECTED: M.MAV_RESULT_TEMPORARILY_REJECTED,
    Result.DENIED: M.MAV_RESULT_DENIED,
    Result.UNSUPPORTED: M.MAV_RESULT_UNSUPPORTED,
    Result.FAILED: M.MAV_RESULT_FAILED,
}


@dataclass(frozen=True)
class AvailableMode:
    """One entry of AVAILABLE_MODES: the dialect's name and custom mode, MAV_STANDARD_MODE, MAV_MODE_PROPERTY."""

    name: str
    custom_mode: int
    standard_mode: int = 0
    properties: int = 0


class ModeError(ValueError):
    """A requested mode that is not one this vehicle flies; the message says why."""


class ParamEncoding(enum.Enum):
    """How an integer parameter's value travels in PARAM_VALUE.param_value (a float field)."""

    BYTEWISE = "bytewise"
    """PX4: the integer's 4 bytes copied into the float (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)."""
    C_CAST = "c-cast"
    """ArduPilot: the integer converted to a float (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)."""


#: MAV_PARAM_TYPE -> (struct format of its bytes in the 4-byte field, lowest, highest); REAL32 is the float.
INT_TYPES: dict[int, tuple[str, int, int]] = {
    M.MAV_PARAM_TYPE_UINT8: ("<B", 0, 2**8 - 1),
    M.MAV_PARAM_TYPE_INT8: ("<b", -(2**7), 2**7 - 1),
    M.MAV_PARAM_TYPE_UINT16: ("<H", 0, 2**16 - 1),
    M.MAV_PARAM_TYPE_INT16: ("<h", -(2**15), 2**15 - 1),
    M.MAV_PARAM_TYPE_UINT32: ("<I", 0, 2**32 - 1),
    M.MAV_PARAM_TYPE_INT32: ("<i", -(2**31), 2**31 - 1),
}


def encode_raw(value: float, param_type: int, encoding: ParamEncoding) -> bytes:
    """The 4 bytes of PARAM_VALUE.param_value for ``value`` of ``param_type``.

    >>> encode_raw(3.0, M.MAV_PARAM_TYPE_INT32, ParamEncoding.BYTEWISE) == struct.pack("<i", 3)
    True
    >>> encode_raw(3.0, M.MAV_PARAM_TYPE_INT32, ParamEncoding.C_CAST) == struct.pack("<f", 3.0)
    True
    """
    if param_type == M.MAV_PARAM_TYPE_REAL32 or encoding is ParamEncoding.C_CAST:
        return struct.pack("<f", value)
    fmt, lo, hi = INT_TYPES[param_type]
    return struct.pack(fmt, max(lo, min(hi, int(round(value))))).ljust(4, b"\0")


def param_value_bytes(msg: mavlink.MAVLink_message) -> bytes:
    """The 4 bytes of a PARAM_SET's or PARAM_VALUE's ``param_value`` as sent (first in both payloads), not through
    a Python float, so that a NaN bit pattern survives."""
    buf = bytes(msg.get_msgbuf())
    start = 10 if buf[:1] == b"\xfd" else 6
    raw = buf[start : start + 4]
    return raw if len(raw) == 4 else struct.pack("<f", msg.param_value)


def decode_value(raw4: bytes, param_type: int, encoding: ParamEncoding) -> float:
    """The number a PARAM_SET carries in its 4 value bytes, read as its own ``param_type`` says.

    >>> decode_value(struct.pack("<i", 2), M.MAV_PARAM_TYPE_INT32, ParamEncoding.BYTEWISE)
    2.0
    >>> decode_value(struct.pack("<f", 2.0), M.MAV_PARAM_TYPE_INT32, ParamEncoding.C_CAST)
    2.0
    >>> decode_value(struct.pack("<f", 2.5), M.MAV_PARAM_TYPE_REAL32, ParamEncoding.BYTEWISE)
    2.5
    """
    if param_type == M.MAV_PARAM_TYPE_REAL32 or encoding is ParamEncoding.C_CAST:
        return float(struct.unpack("<f", raw4)[0])
    if param_type not in INT_TYPES:
        raise ParamRangeError(f"parameter type {param_type} is not supported (only 8/16/32-bit integers and REAL32)")
    fmt, _, _ = INT_TYPES[param_type]
    return float(struct.unpack_from(fmt, raw4)[0])


class DerivedParam(Protocol):
    """A wire parameter computed from vehicle parameters, not a scaled copy of one (ArduPilot's FENCE_ENABLE)."""

    def read(self, params: VehicleParams) -> float: ...

    def write(self, params: VehicleParams, wire_value: float) -> None:
        """Set the vehicle parameters it stands for; ParamRangeError (unchanged) when refused."""
        ...


@dataclass(frozen=True)
class WireParam:
    """One parameter as a dialect names it: a vehicle parameter (scaled) or a constant of the dialect."""

    name: str
    param_type: int = M.MAV_PARAM_TYPE_REAL32
    source: str = ""
    """The vehicle parameter it shows ("" for a constant)."""
    scale: float = 1.0
    """Wire value = vehicle value * scale (e.g. 100 for m/s shown as cm/s)."""
    value: float = 0.0
    """A constant's value."""
    unit: str = ""
    """The wire value's unit when it is not the vehicle parameter's (a scaled or renamed parameter)."""
    derived: DerivedParam | None = None
    """Computed from (and written to) vehicle parameters by a rule of the dialect."""

    @property
    def constant(self) -> bool:
        return not self.source and self.derived is None


class ReadOnlyParamError(ParamRangeError):
    """A constant of the dialect: it cannot be set."""


class ParamTable:
    """The parameters as one dialect serves them: names, wire types, values in wire units; sorted by name."""

    def __init__(self, rows: Sequence[WireParam], params: VehicleParams) -> None:
        self.rows = tuple(sorted(rows, key=lambda r: r.name))
        self.params = params
        self._index = {r.name: i for i, r in enumerate(self.rows)}
        if len(self._index) != len(self.rows):  # pragma: no cover - a programming error
            raise AssertionError("duplicate parameter names in a dialect's table")
        for r in self.rows:
            if len(r.name) > 16:  # pragma: no cover - a programming error
                raise AssertionError(f"parameter name {r.name!r} is longer than 16 characters")

    def __len__(self) -> int:
        return len(self.rows)

    def index(self, name: str) -> int:
        try:
            return self._index[name]
        except KeyError:
            raise UnknownParamError(name) from None

    def row(self, index: int) -> WireParam:
        if not 0 <= index < len(self.rows):
            raise UnknownParamError(index)
        return self.rows[index]

    def value(self, index: int) -> float:
        """The value in wire units."""
        r = self.row(index)
        if r.derived is not None:
            return r.derived.read(self.params)
        if r.constant:
            return r.value
        v = self.params.get(r.source) * r.scale
        return float(round(v)) if r.param_type != M.MAV_PARAM_TYPE_REAL32 else v

    def set(self, index: int, wire_value: float) -> None:
        """Set from a value in wire units; ParamRangeError (unchanged) when refused."""
        r = self.row(index)
        if r.constant:
            raise ReadOnlyParamError(f"{r.name} is read-only")
        if r.derived is not None:
            r.derived.write(self.params, wire_value)
            return
        if r.param_type != M.MAV_PARAM_TYPE_REAL32 and wire_value != round(wire_value):
            raise ParamRangeError(f"{r.name} = {wire_value:g}: expected a whole number")
        value = wire_value / r.scale
        spec = self.params.spec(r.source)
        if r.name != r.source or r.scale != 1.0:
            self._check_wire(r, spec, wire_value)
        if spec.integer:
            value = float(round(value))
        try:
            self.params.set(r.source, value)
        except ParamRangeError as exc:  # say it in the dialect's name: "SOURCE = x: why" -> "NAME = wire: why"
            head = f"{r.source} = "
            text = str(exc)
            if r.name == r.source or not text.startswith(head) or ": " not in text:
                raise
            raise ParamRangeError(f"{r.name} = {wire_value:g}: {text.split(': ', 1)[1]}") from None

    @staticmethod
    def _check_wire(r: WireParam, spec: ParamSpec, wire_value: float) -> None:
        """The vehicle parameter's range in the dialect's name and units (ArduPilot: cm/s, cm, cdeg)."""
        lo, hi = spec.lo * r.scale, spec.hi * r.scale
        low_bad = wire_value <= lo if spec.lo_open else wire_value < lo
        if not math.isfinite(wire_value) or low_bad or wire_value > hi:
            bracket = "(" if spec.lo_open else "["
            unit = r.unit or spec.unit
            raise ParamRangeError(f"{r.name} = {wire_value:g}: out of range {bracket}{lo:g}, {hi:g}] {unit}")

    def hash_check(self, encoding: ParamEncoding) -> int:
        """PX4's ``_HASH_CHECK``: CRC-32 chained over each name's bytes and its 4 value bytes, sorted by name.

        As PX4's ``param_hash_check()`` (src/lib/parameters/parameters.cpp) with ``crc32part``: the
        reflected CRC-32 with no initial or final inversion, seeded with 0; QGroundControl recomputes it
        over its cache in name order (docs/vehicle.md).
        """
        h = 0
        for i, r in enumerate(self.rows):
            h = crc32part(r.name.encode("ascii"), h)
            h = crc32part(encode_raw(self.value(i), r.param_type, encoding), h)
        return h


def crc32part(data: bytes, crc: int) -> int:
    """PX4's ``crc32part``: the table CRC-32 (0xEDB88320) without zlib's inversions.

    >>> crc32part(b"", 0)
    0
    >>> crc32part(b"123456789", 0xFFFFFFFF) ^ 0xFFFFFFFF == zlib.crc32(b"123456789")
    True
    """
    return zlib.crc32(data, crc ^ 0xFFFFFFFF) ^ 0xFFFFFFFF


class Dialect:
    """The mapping one autopilot family's ground stations expect; subclassed by PX4 and ArduCopter.

    One instance per endpoint (a dialect may remember which of its modes the user chose).
    """

    name = "generic"
    autopilot = M.MAV_AUTOPILOT_GENERIC
    param_encoding = ParamEncoding.BYTEWISE
    #: PX4 announces ``_HASH_CHECK`` first in a parameter list (QGroundControl's cache check).
    param_hash = False
    #: Missions: ArduPilot keeps home at seq 0 and flies from seq 1.
    mission_seq_offset = 0
    #: Upload requests as legacy MISSION_REQUEST (ArduPilot; DroneKit answers nothing else).
    legacy_mission_requests = False
    #: MISSION_ITEM(_INT) with current = 2 is a guided goto (ArduPilot).
    guided_items = False
    #: NAV_TAKEOFF param7 is above home (ArduPilot) rather than AMSL (PX4).
    takeoff_alt_relative = False
    #: COMPONENT_ARM_DISARM param2 that skips the checks.
    force_arm_magic = 21196.0
    #: Serves QGroundControl's component metadata (COMPONENT_METADATA, MAVLink FTP): PX4 does, ArduPilot not.
    component_metadata = False
    #: RC_CHANNELS_OVERRIDE: pitch stick forward is low PWM on channel 2 (ArduPilot), else high (PX4).
    rc_pitch_forward_low = False
    #: PWM dead band of channels 1-4 about 1500 (PX4's RC1..4_DZ default 10 us).
    rc_deadband_pwm: tuple[int, int, int, int] = (10, 10, 10, 10)
    #: The MAVLink module to parse incoming messages with.
    module = mavlink

    def __init__(self, params: VehicleParams, sysid: int) -> None:
        self.sysid = sysid
        self.table = ParamTable(self.param_rows(params, sysid), params)

    # -- identity ----------------------------------------------------------------------
    def heartbeat(self, vehicle: Vehicle) -> mavlink.MAVLink_message:
        raise NotImplementedError

    def autopilot_version(self) -> mavlink.MAVLink_message:
        raise NotImplementedError

    def default_rates(self) -> dict[int, tuple[float, float]]:
        return DEFAULT_RATES_HZ

    def build(self, vehicle: Vehicle, msg_id: int, state: VehicleState | None) -> mavlink.MAVLink_message | None:
        """A message only this dialect has (None: not one of them)."""
        return None

    # -- modes and commands ----------------------------------------------------------
    def mode_request(self, vehicle: Vehicle, base_mode: int, main: float, sub: float) -> FlightMode | None:
        """The vehicle mode for DO_SET_MODE's params (ModeError when refused; None: already in it)."""
        raise NotImplementedError

    def mode_accepted(self) -> None:
        """The vehicle took the mode of the last :meth:`mode_request` (a dialect may show it by name)."""

    def set_mode_params(self, custom_mode: int) -> tuple[float, float]:
        """SET_MODE.custom_mode as DO_SET_MODE's (param2, param3)."""
        raise NotImplementedError

    def result_code(self, result: Result) -> int:
        """The MAV_RESULT for a vehicle's result."""
        return int(RESULTS[result])

    def arm_refusal(self, vehicle: Vehicle) -> str:
        """Why this dialect refuses arming where the vehicle would not ("" : no reason)."""
        return ""

    def takeoff_refusal(self, vehicle: Vehicle) -> str:
        return ""

    def accepts_setpoints(self, vehicle: Vehicle) -> bool:
        """Whether SET_POSITION_TARGET_* is used now (PX4: always, ArduPilot: in GUIDED)."""
        return True

    def setpoint_received(self, vehicle: Vehicle) -> None:
        """A setpoint was given to the vehicle (ArduPilot flies it at once in GUIDED)."""

    def request_data_stream(self, link: Link, stream_id: int, rate_hz: int, start: int) -> None:
        """REQUEST_DATA_STREAM (ArduPilot's stream groups); PX4 ignores it."""

    def guided(self, vehicle: Vehicle) -> bool:
        """In the dialect's guided mode (where guided gotos and streamed setpoints fly)."""
        return False

    def available_modes(self) -> list[AvailableMode]:
        """The modes AVAILABLE_MODES lists, in order."""
        return []

    # -- parameters ----------------------------------------------------------------
    def param_rows(self, params: VehicleParams, sysid: int) -> list[WireParam]:
        """The vehicle's parameters (its controller's gains among them) under their own names, integers as INT32."""
        return [
            WireParam(s.name, M.MAV_PARAM_TYPE_INT32 if s.integer else M.MAV_PARAM_TYPE_REAL32, s.name)
            for s in (params.spec(n) for n in params.names())
        ]
