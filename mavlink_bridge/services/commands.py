"""The command protocol: every COMMAND_LONG and COMMAND_INT gets one COMMAND_ACK.

Supported (PX4 semantics):

=============================== ==============================================
command                         what it does
=============================== ==============================================
COMPONENT_ARM_DISARM (400)      p1 1 arm / 0 disarm; p2 21196 forces
NAV_TAKEOFF (22)                p7 altitude AMSL, NaN: MIS_TAKEOFF_ALT; p4 yaw
NAV_LAND (21)                   land here, or at p5/p6; p4 yaw
NAV_RETURN_TO_LAUNCH (20)       Return mode
NAV_LOITER_UNLIM (17)           hold here, or at p5/p6/p7
DO_SET_MODE (176)               p1 with CUSTOM_MODE_ENABLED, p2 main, p3 sub
DO_REPOSITION (192)             p1 speed, p2 flags, p4 yaw rad, p5-p7 where
DO_CHANGE_SPEED (178)           p1 kind 0-3, p2 speed (-1 keep, -2 default)
DO_SET_HOME (179)               p1 1: here, else p5-p7
MISSION_START (300)             Mission mode from item p1
DO_SET_MISSION_CURRENT (224)    p1 item
DO_PAUSE_CONTINUE (193)         p1 0 pause (Hold), 1 continue
DO_FLIGHTTERMINATION (185)      p1 1: stop the motors
SET_MESSAGE_INTERVAL (511)      p1 message id, p2 interval us (-1 off, 0 default)
GET_MESSAGE_INTERVAL (510)      answers MESSAGE_INTERVAL
REQUEST_MESSAGE (512)           p1 message id: sends it once (300: PROTOCOL_VERSION)
REQUEST_PROTOCOL_VERSION (519)  PROTOCOL_VERSION
REQUEST_AUTOPILOT_CAPABILITIES  AUTOPILOT_VERSION
GET_HOME_POSITION (410)         HOME_POSITION
=============================== ==============================================

REQUEST_MESSAGE also answers COMPONENT_METADATA and COMPONENT_INFORMATION
(the ``mftp://`` URI of the general metadata; UNSUPPORTED in a dialect without
metadata) and AVAILABLE_MODES (p2 0: all, else that 1-based index).
Anything else: MAV_RESULT_UNSUPPORTED, and so is a REQUEST_MESSAGE for a
message this vehicle never sends (QGroundControl and MAVSDK move on at once,
without a warning).  Arguments out of their domain: MAV_RESULT_DENIED.  A refusal by the
vehicle: MAV_RESULT_DENIED (or TEMPORARILY_REJECTED) with its reason in a
STATUSTEXT; the dialect may map results (ArduPilot answers FAILED).  Mode
numbers, the force-arm magic number and the takeoff altitude's reference come
from the dialect (:mod:`mavlink_bridge.dialect`).

A retry is answered, not executed again: a COMMAND_LONG with ``confirmation``
> 0 that repeats the last command of the same station (same command, same
parameters) within :data:`RETRY_WINDOW_S` gets the first one's COMMAND_ACK
again (its ACK was lost on the way back; executing a TAKEOFF or a mode change
twice could give another answer).  The MAVLink command protocol has the
sender count ``confirmation`` up on each retry for exactly this.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import development

from dscquad.mission_items import SpeedKind
from dscquad.vehicle_types import ACCEPTED, CommandResult, FlightMode, Result, denied
from mavlink_bridge import mavlink
from mavlink_bridge.component_metadata import GENERAL_PATH, general_uri
from mavlink_bridge.dialect import ModeError
from mavlink_bridge.services import telemetry
from mavlink_bridge.wip_messages import (
    COMPONENT_INFORMATION_ID,
    COMPONENT_METADATA_ID,
    PROTOCOL_VERSION_ID,
    ComponentInformationMessage,
    ComponentMetadataMessage,
    ProtocolVersionMessage,
)

if TYPE_CHECKING:
    from mavlink_bridge.endpoint import Endpoint
    from mavlink_bridge.gcs_link import Link, Peer

M = mavlink
INT32_MAX = 2**31 - 1
AVAILABLE_MODES_ID = development.MAVLINK_MSG_ID_AVAILABLE_MODES
#: How long (endpoint time, s) a command's result is kept to answer its retries.
RETRY_WINDOW_S = 30.0


@dataclass(frozen=True)
class Command:
    """COMMAND_LONG or COMMAND_INT, normalised: positions as lat/lon degrees + frame."""

    command: int
    p1: float
    p2: float
    p3: float
    p4: float
    lat: float
    lon: float
    alt: float
    frame: int
    is_int: bool


def from_message(msg: mavlink.MAVLink_message) -> Command:
    if msg.get_type() == "COMMAND_INT":
        frame = msg.frame
        if frame == M.MAV_FRAME_LOCAL_NED:
            lat = msg.x * 1e-4 if msg.x != INT32_MAX else math.nan
            lon = msg.y * 1e-4 if msg.y != INT32_MAX else math.nan
        else:
            lat = msg.x * 1e-7 if msg.x != INT32_MAX else math.nan
            lon = msg.y * 1e-7 if msg.y != INT32_MAX else math.nan
        return Command(msg.command, msg.param1, msg.param2, msg.param3, msg.param4, lat, lon, msg.z, frame, True)
    return Command(
        msg.command, msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7,
        M.MAV_FRAME_GLOBAL, False,
    )  # fmt: skip


class BadArgument(ValueError):
    """An argument out of its domain: answered with MAV_RESULT_DENIED."""


def _command_name(command: int) -> str:
    entry = M.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else f"command {command}"


def _finite(x: float) -> bool:
    return x == x and not math.isinf(x)


class CommandService:
    def __init__(self, ep: Endpoint) -> None:
        self.ep = ep
        self._deferred: list[mavlink.MAVLink_message] = []
        self._deferring = False
        #: The last command of each station: (station, command) -> (its parameters, MAV_RESULT, when).
        self._last: dict[tuple[object, int], tuple[tuple[str, ...], int, float]] = {}

    def handle(self, link: Link, peer: Peer, msg: mavlink.MAVLink_message, now_s: float) -> None:
        cmd = from_message(msg)
        self.ep.stats.commands += 1
        key = (peer.key, cmd.command)
        args = tuple(repr(x) for x in (cmd.p1, cmd.p2, cmd.p3, cmd.p4, cmd.lat, cmd.lon, cmd.alt, cmd.frame))
        last = self._last.get(key)
        if (
            getattr(msg, "confirmation", 0) > 0
            and last is not None
            and last[0] == args
            and 0.0 <= now_s - last[2] <= RETRY_WINDOW_S
        ):
            self.ep.stats.command_retries += 1
            link.send(M.MAVLink_command_ack_message(cmd.command, last[1], 0, 0, peer.sysid, peer.compid), peer)
            return
        self._deferred = []
        self._deferring = True
        try:
            result = self.execute(link, peer, cmd, now_s)
        except BadArgument as exc:
            result = denied(str(exc))
        except (OverflowError, ValueError) as exc:  # a parameter no handler can use (e.g. +-inf where an int goes)
            name = _command_name(cmd.command)
            result = denied(f"{name}: a parameter is out of range ({type(exc).__name__}: {exc})")
        finally:
            self._deferring = False
        code = self.ep.dialect.result_code(result.result)
        if len(self._last) > 64:
            self._last = {k: v for k, v in self._last.items() if now_s - v[2] <= RETRY_WINDOW_S}
        self._last[key] = (args, code, now_s)
        link.send(M.MAVLink_command_ack_message(cmd.command, code, 0, 0, peer.sysid, peer.compid), peer)
        if result.result is Result.UNSUPPORTED:
            self.ep.stats.unsupported_commands += 1
        elif not result.ok and result.reason:
            self.ep.statustext_result(result)
        for reply in self._deferred:  # the protocol: COMMAND_ACK first, then the requested message
            link.send(reply, peer)
        self._deferred = []

    def _reply(self, link: Link, peer: Peer, msg: mavlink.MAVLink_message) -> None:
        if self._deferring:
            self._deferred.append(msg)
        else:
            link.send(msg, peer)

    # -- helpers -------------------------------------------------------------
    def _where(self, cmd: Command) -> tuple[float, float, float]:
        """(north, east, down) of the command's position, NaN where not given."""
        v, o = self.ep.vehicle, self.ep.origin
        home_d = v.home.down_m if v.home is not None else 0.0
        lat, lon, alt = cmd.lat, cmd.lon, cmd.alt
        if cmd.frame == M.MAV_FRAME_LOCAL_NED:
            return _bounded(lat, lon, alt if _finite(alt) else math.nan, home_d)
        if cmd.frame not in (
            M.MAV_FRAME_GLOBAL,
            M.MAV_FRAME_GLOBAL_INT,
            M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
            M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        ):
            raise BadArgument(f"frame {cmd.frame} is not supported")
        if _finite(lat) and _finite(lon) and not (lat == 0.0 and lon == 0.0):  # 0, 0: not given
            if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
                raise BadArgument(f"latitude/longitude {lat}, {lon} out of range")
            n, e = o.to_local(lat, lon)
        else:
            n = e = math.nan
        if _finite(alt):
            relative = cmd.frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
            d = home_d - alt if relative else o.alt_amsl_m - alt
        else:
            d = math.nan
        return _bounded(n, e, d, home_d)

    def execute(self, link: Link, peer: Peer, cmd: Command, now_s: float) -> CommandResult:
        """Run ``cmd`` through its handler (:data:`_HANDLERS`, keyed on MAV_CMD); UNSUPPORTED without one."""
        handler = _HANDLERS.get(cmd.command)
        if handler is None:
            return CommandResult(Result.UNSUPPORTED)
        return handler(self, link, peer, cmd, now_s)

    # -- the handlers, one per MAV_CMD (same signature: see _Handler) ----------
    def _arm_disarm(self, link: Link, peer: Peer, cmd: Command, now_s: float) -> CommandResult:
        v, dialect = self.ep.vehicle, self.ep.dialect
        if cmd.p1 not in (0.0, 1.0):
            raise BadArgument(f"Arm/disarm: param1 = {cmd.p1}: expected 0 or 1")
        force = cmd.p2 in (dialect.force_arm_magic, 21196.0)
        if cmd.p1 == 1.0 and not force and not v.armed:
            why = dialect.arm_refusal(v)
            if why:
                return denied(why)
        return v.arm(force) if cmd.p1 == 1.0 else v.disarm(force)

    def _takeoff(self, link: Link, peer: Peer, cmd: Command, now_s: float) -> CommandResult:
        v = self.ep.vehicle
        why = self.ep.dialect.takeoff_refusal(v)
        if why:
            return denied(why)
        if self.ep.dialect.takeoff_alt_relative and not cmd.is_int:
            cmd = replace(cmd, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT)
        _, _, d = self._where(cmd)
        return v.takeoff(d, _yaw_rad(cmd.p4))

    def _land(self, link: Link, peer: Peer, cmd: Command, now_s: float) -> CommandResult:
        n, e, _ = self._where(cmd)
        return self.ep.vehicle.land(n, e, _yaw_rad(cmd.p4))

    def _return_to_launch(self, link: Link, peer: Peer, cmd: Command, now_s: float) -> CommandResult:
        return self.ep.vehicle.return_to_launch()

    def _loiter_unlimited(self, link: Link, peer: Peer, cmd: Command, now_s: float) -> CommandResult:
        v = self.ep.vehicle
        n, e, d = self._where(cmd)
        if any(_finite(x) for x in (n, e, d)) and v.armed and not v.landed:
            return v.reposition(n, e, d)
        return v.set_mode(FlightMode.HOLD)

    def _set_mode(self, link: Link, peer: Peer, cmd: Command, now_s: float) -> CommandResult:
        v = self.ep.vehicle
        base = int(cmd.p1) if _finite(cmd.p1) else 0
        try:
            mode = self.ep.dialect.mode_request(v, base, cmd.p2, cmd.p3)
        except ModeError as exc:
            raise BadArgument(str(exc)) from None
        if mode is None:
            return ACCEPTED
        result = v.set_mode(mode)
        if result.ok:
            self.ep.dialect.mode_accepted()
        return result

    def _reposition(self, link: Link, peer: Peer, cmd: Command, now_s: float) -> CommandResult:
        v = self.ep.vehicle
        n, e, d = self._where(cmd)
        d = _above_ground(d, v.home.down_m if v.home is not None else 0.0)
        flags = int(cmd.p2) if _finite(cmd.p2) else 0
        if v.mode is not FlightMode.HOLD and not flags & M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE:
            return denied("Reposition denied: not in Hold and MAV_DO_REPOSITION_FLAGS_CHANGE_MODE not set")
        speed = cmd.p1 if _finite(cmd.p1) else -1.0
        yaw = cmd.p4 if _finite(cmd.p4) else math.nan
        return v.reposition(n, e, d, yaw, speed)

    def _change_speed(self, link: Link, peer: Peer, cmd: Command, now_s: float) -> CommandResult:
        kind = int(cmd.p1) if _finite(cmd.p1) else -1
        if kind not in (0, 1, 2, 3):
            raise BadArgument(f"Change speed: speed type {cmd.p1}: expected 0..3")
        speed = cmd.p2
        if not (_finite(speed) and (speed > 0.0 or speed in (-1.0, -2.0))):
            raise BadArgument(f"Change speed: speed {speed}: expected > 0, -1 or -2")
        return self.ep.vehicle.change_speed(SpeedKind(kind), speed)

    def _set_home(self, link: Link, peer: Peer, cmd: Command, now_s: float) -> CommandResult:
        v = self.ep.vehicle
        if cmd.p1 == 1.0:
            return v.set_home()
        n, e, d = self._where(cmd)
        if not all(_finite(x) for x in (n, e, d)):
            raise BadArgument("Set home: position not given")
        return v.set_home(n, e, d)

    def _mission_start(self, link: Link, peer: Peer, cmd: Command, now_s: float) -> CommandResult:
        off = self.ep.dialect.mission_seq_offset
        first = int(cmd.p1) - off if _finite(cmd.p1) and cmd.p1 >= off else 0
        return self.ep.vehicle.start_mission(first)

    def _set_mission_current(self, link: Link, peer: Peer, cmd: Command, now_s: float) -> CommandResult:
        v = self.ep.vehicle
        if not _finite(cmd.p1) or cmd.p1 < -1:
            raise BadArgument(f"Set mission current: item {cmd.p1}")
        seq = v.mission_current if cmd.p1 == -1 else int(cmd.p1) - self.ep.dialect.mission_seq_offset
        return v.set_mission_current(max(seq, 0))

    def _pause_continue(self, link: Link, peer: Peer, cmd: Command, now_s: float) -> CommandResult:
        if cmd.p1 == 0.0:
            return self.ep.vehicle.pause_mission()
        if cmd.p1 == 1.0:
            return self.ep.vehicle.continue_mission()
        raise BadArgument(f"Pause/continue: param1 = {cmd.p1}: expected 0 or 1")

    def _flight_termination(self, link: Link, peer: Peer, cmd: Command, now_s: float) -> CommandResult:
        return self.ep.vehicle.kill() if cmd.p1 > 0.5 else ACCEPTED

    def _get_interval(self, link: Link, peer: Peer, cmd: Command, now_s: float) -> CommandResult:
        msg_id = int(cmd.p1) if _finite(cmd.p1) else -1
        if msg_id not in self._streamable():
            raise BadArgument(f"message {cmd.p1} is not streamed")
        interval = link.interval_s(msg_id)
        us = -1 if interval is None else round(interval * 1e6)
        self._reply(link, peer, M.MAVLink_message_interval_message(msg_id, us))
        return ACCEPTED

    def _request_message_cmd(self, link: Link, peer: Peer, cmd: Command, now_s: float) -> CommandResult:
        msg_id = int(cmd.p1) if _finite(cmd.p1) else -1
        return self._request_message(link, peer, msg_id, cmd, now_s)

    def _protocol_version(self, link: Link, peer: Peer, cmd: Command, now_s: float) -> CommandResult:
        self._reply(link, peer, ProtocolVersionMessage())
        return ACCEPTED

    def _autopilot_capabilities(self, link: Link, peer: Peer, cmd: Command, now_s: float) -> CommandResult:
        self._reply(link, peer, telemetry.autopilot_version(self.ep))
        return ACCEPTED

    def _home_position(self, link: Link, peer: Peer, cmd: Command, now_s: float) -> CommandResult:
        return self._request_message(link, peer, M.MAVLINK_MSG_ID_HOME_POSITION, cmd, now_s)

    def _streamable(self) -> frozenset[int]:
        return telemetry.STREAMABLE | frozenset(self.ep.dialect.default_rates())

    def _set_interval(self, link: Link, peer: Peer, cmd: Command, now_s: float) -> CommandResult:
        msg_id = int(cmd.p1) if _finite(cmd.p1) else -1
        if msg_id not in self._streamable():
            raise BadArgument(f"Set message interval: message {cmd.p1} is not streamed")
        us = cmd.p2
        if not _finite(us) or (us < 0 and us != -1):
            raise BadArgument(f"Set message interval: interval {us} us: expected > 0, 0 (default) or -1 (off)")
        if us == -1:
            link.set_interval(msg_id, None)
        elif us == 0:
            link.reset_interval(msg_id)
        else:
            link.set_interval(msg_id, max(us * 1e-6, 1.0 / telemetry.MAX_RATE_HZ))
        return ACCEPTED

    def _request_message(self, link: Link, peer: Peer, msg_id: int, cmd: Command, now_s: float) -> CommandResult:
        if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self._reply(link, peer, telemetry.autopilot_version(self.ep))
            return ACCEPTED
        if msg_id == M.MAVLINK_MSG_ID_MESSAGE_INTERVAL:
            other = int(cmd.p2) if _finite(cmd.p2) else -1
            if other not in self._streamable():
                raise BadArgument(f"Request message interval: message {cmd.p2} is not streamed")
            interval = link.interval_s(other)
            self._reply(
                link, peer, M.MAVLink_message_interval_message(other, -1 if interval is None else round(interval * 1e6))
            )
            return ACCEPTED
        if msg_id == PROTOCOL_VERSION_ID:
            self._reply(link, peer, ProtocolVersionMessage())
            return ACCEPTED
        if msg_id in (COMPONENT_METADATA_ID, COMPONENT_INFORMATION_ID, AVAILABLE_MODES_ID):
            return self._metadata(link, peer, msg_id, cmd)
        if msg_id not in self._streamable():
            # A message this vehicle never sends: UNSUPPORTED at once, as QGroundControl and MAVSDK expect
            # (they move on without retrying or warning); no STATUSTEXT.
            return CommandResult(Result.UNSUPPORTED)
        msg = telemetry.build(self.ep, msg_id, self.ep.vehicle.last_state, now_s)
        if msg is None:
            return CommandResult(Result.TEMPORARILY_REJECTED, f"Request message: message {msg_id} has no data yet")
        self._reply(link, peer, msg)
        return ACCEPTED

    def _metadata(self, link: Link, peer: Peer, msg_id: int, cmd: Command) -> CommandResult:
        """COMPONENT_METADATA / COMPONENT_INFORMATION (the general metadata's mftp:// URI) and AVAILABLE_MODES."""
        ep = self.ep
        now = ep.vehicle.now_us
        t_ms = (now // 1000) & 0xFFFFFFFF if now is not None else 0
        if msg_id == AVAILABLE_MODES_ID:
            modes = ep.dialect.available_modes()
            index = int(cmd.p2) if _finite(cmd.p2) else 0
            if not modes or not 0 <= index <= len(modes):
                return CommandResult(Result.UNSUPPORTED) if not modes else denied(f"no mode {index}")
            for i, m in enumerate(modes, start=1):
                if index in (0, i):
                    self._reply(link, peer, development.MAVLink_available_modes_message(
                        len(modes), i, m.standard_mode, m.custom_mode, m.properties, m.name.encode()))  # fmt: skip
            return ACCEPTED
        if not ep.metadata:
            return CommandResult(Result.UNSUPPORTED)  # ArduPilot serves no component metadata
        crc = zlib.crc32(ep.metadata[GENERAL_PATH])
        kind = ComponentMetadataMessage if msg_id == COMPONENT_METADATA_ID else ComponentInformationMessage
        self._reply(link, peer, kind(t_ms, crc, general_uri()))
        return ACCEPTED


#: A command's handler: the service, the link and station it came from, the command, the endpoint time (s).
_Handler = Callable[[CommandService, "Link", "Peer", Command, float], CommandResult]

#: Every supported MAV_CMD and its handler (the module docstring's table); anything else is UNSUPPORTED.
_HANDLERS: dict[int, _Handler] = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: CommandService._arm_disarm,
    M.MAV_CMD_NAV_TAKEOFF: CommandService._takeoff,
    M.MAV_CMD_NAV_LAND: CommandService._land,
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: CommandService._return_to_launch,
    M.MAV_CMD_NAV_LOITER_UNLIM: CommandService._loiter_unlimited,
    M.MAV_CMD_DO_SET_MODE: CommandService._set_mode,
    M.MAV_CMD_DO_REPOSITION: CommandService._reposition,
    M.MAV_CMD_DO_CHANGE_SPEED: CommandService._change_speed,
    M.MAV_CMD_DO_SET_HOME: CommandService._set_home,
    M.MAV_CMD_MISSION_START: CommandService._mission_start,
    M.MAV_CMD_DO_SET_MISSION_CURRENT: CommandService._set_mission_current,
    M.MAV_CMD_DO_PAUSE_CONTINUE: CommandService._pause_continue,
    M.MAV_CMD_DO_FLIGHTTERMINATION: CommandService._flight_termination,
    M.MAV_CMD_SET_MESSAGE_INTERVAL: CommandService._set_interval,
    M.MAV_CMD_GET_MESSAGE_INTERVAL: CommandService._get_interval,
    M.MAV_CMD_REQUEST_MESSAGE: CommandService._request_message_cmd,
    M.MAV_CMD_REQUEST_PROTOCOL_VERSION: CommandService._protocol_version,
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: CommandService._autopilot_capabilities,
    M.MAV_CMD_GET_HOME_POSITION: CommandService._home_position,
}


def _yaw_rad(p4_deg: float) -> float:
    """A command's param4 yaw, degrees, in radians; NaN (not given) when it is not finite."""
    return math.radians(p4_deg) if _finite(p4_deg) else math.nan


#: How far from home a commanded position may be (horizontally, and in altitude).
MAX_DISTANCE_M = 20000.0
MAX_ALTITUDE_M = 10000.0
#: The deepest a position target may lie below home: ArduPilot's FENCE_ALT_MIN default (-10 m).  The ground of
#: ``dscquad fly`` is at home; a target 10 km below it used to be accepted and flown into the ground.
MAX_BELOW_HOME_M = 10.0


def _above_ground(d: float, home_d: float) -> float:
    """A target's down ``d`` unless it is more than :data:`MAX_BELOW_HOME_M` below home (BadArgument)."""
    if d == d and d - home_d > MAX_BELOW_HOME_M:
        below = f"below the ground (-{MAX_BELOW_HOME_M:g} m)"
        raise BadArgument(f"altitude {-(d - home_d):.0f} m relative to home is {below}")
    return d


def _bounded(n: float, e: float, d: float, home_d: float) -> tuple[float, float, float]:
    """The position if it is within reach of home (NaN components are "not given"), else BadArgument."""
    if (n == n and abs(n) > MAX_DISTANCE_M) or (e == e and abs(e) > MAX_DISTANCE_M):
        raise BadArgument("position more than 20 km from home")
    if d == d and abs(d - home_d) > MAX_ALTITUDE_M:
        raise BadArgument(f"altitude {-(d - home_d):.0f} m relative to home is beyond +-{MAX_ALTITUDE_M:.0f} m")
    return n, e, d
