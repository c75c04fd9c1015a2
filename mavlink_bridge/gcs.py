"""The vehicle as ground stations and APIs see it: PX4 SITL's two MAVLink links.

As PX4 SITL does, :class:`GcsEndpoint` binds two UDP sockets on 127.0.0.1 and
sends to the ground-station port (14550) and to the API port (14540 +
instance, where MAVSDK listens), and answers whoever talks to it on either.
It reads no clock: the caller passes ``now_s`` (sim time in lockstep, wall
time in real time) to :meth:`on_readable` and :meth:`tick`.  The autopilot
loop selects on :meth:`sockets`, calls :meth:`on_readable` for each readable
one and :meth:`tick` after each control step (or at least at 50 Hz).

Identity, modes and parameter names come from the dialect
(:mod:`mavlink_bridge.dialect`): PX4 by default (:mod:`mavlink_bridge.px4`),
ArduCopter with ``dialect="ardupilot"`` (:mod:`mavlink_bridge.ardupilot`).  The
system id is ``instance + 1`` unless given, as PX4 SITL's ``MAV_SYS_ID``.
Services: :mod:`mavlink_bridge.services`.

Optional MAVLink 2 signing (``signing_key``, 32 bytes, e.g. from
:func:`load_signing_key`): outgoing messages are signed, incoming ones that
are unsigned or badly signed are dropped and counted; telemetry keeps
flowing.  Signing timestamps need a wall clock, which the caller passes as
``signing_clock`` (e.g. ``time.time``).  Malformed datagrams are counted and
dropped; nothing a peer sends can raise out of :meth:`on_readable`.
"""

from __future__ import annotations

import math
import socket
import struct
from collections.abc import Callable

from autopilot.vehicle import CurrentItem, HomeChanged, ItemReached, StatusText, Vehicle
from dscquad.geo import GeoOrigin
from dscquad.types import VehicleState
from dscquad.vehicle_types import CommandResult
from mavlink_bridge import mavlink
from mavlink_bridge.component_metadata import metadata_files
from mavlink_bridge.dialect import Dialect
from mavlink_bridge.dialects import make_dialect
from mavlink_bridge.gcs_link import EndpointStats, Link, Peer
from mavlink_bridge.link import LinkError
from mavlink_bridge.services import telemetry
from mavlink_bridge.services.commands import BadArgument, Command, CommandService
from mavlink_bridge.services.ftp import FtpService
from mavlink_bridge.services.missions import MissionService
from mavlink_bridge.services.offboard import SetpointError
from mavlink_bridge.services.offboard import decode as decode_setpoint
from mavlink_bridge.services.params import ParamService
from mavlink_bridge.services.sticks import StickService
from mavlink_bridge.signing import (
    SIGNING_EPOCH_S,
    refuse_unsigned,
    share_replay_state,
    signature_checker,
)

M = mavlink
GCS_LOCAL_PORT = 18570
API_LOCAL_PORT = 14580


def api_port_problem(api_port: int, instance: int) -> str:
    """Why instance ``instance`` cannot send its API link to ``api_port + instance`` ('' when it can).

    The port must exist, and must not be a port some instance's own endpoint binds: with the default 14540,
    instance i >= 40 would send to 14580 + (i - 40), instance i - 40's API socket (PX4's map has the same
    overlap; here it is refused, naming it)."""
    remote = api_port + instance
    if not 1 <= remote <= 65535:
        return f"--api-port {api_port} + --instance {instance} = {remote}: not a UDP port (1..65535)"
    for base, name in ((API_LOCAL_PORT, "API"), (GCS_LOCAL_PORT, "ground-station")):
        if base <= remote < base + 100:
            return (
                f"--api-port {api_port} + --instance {instance} = {remote} is instance {remote - base}'s own "
                f"{name} port ({base} + instance): choose another --api-port or instance"
            )
    return ""


#: Datagrams one :meth:`GcsEndpoint.on_readable` call reads at most: a flood on one link delays the control
#: step and the other link by at most this many datagrams' work (the rest waits in the socket, or is dropped
#: by the kernel when the socket buffer is full).
MAX_DATAGRAMS_PER_CALL = 32
#: MISSION_ITEM_REACHED is sent again this many times, this often (PX4 sends it "another 10 times" on its
#: slow rate tick, notes/px4-gcs.md section 10): a station that lost it on a lossy link still hears it.
REACHED_REPEATS = 10
REACHED_REPEAT_S = 0.2


class GcsEndpoint:
    """MAVLink for ground stations (14550) and APIs (14540), around a :class:`Vehicle`."""

    def __init__(
        self,
        vehicle: Vehicle,
        *,
        bind_host: str = "127.0.0.1",
        gcs_port: int = 14550,
        api_port: int = 14540,
        instance: int = 0,
        sysid: int | None = None,
        compid: int = 1,
        dialect: str = "px4",
        signing_key: bytes | None = None,
        signing_clock: Callable[[], float] | None = None,
        origin: GeoOrigin | None = None,
        gcs_local_port: int | None = None,
        api_local_port: int | None = None,
    ) -> None:
        sysid = _checked_sysid(bind_host, api_port, instance, sysid, signing_key, signing_clock, api_local_port)
        self.vehicle = vehicle
        self.sysid, self.compid = sysid, compid
        self.dialect: Dialect = make_dialect(dialect, vehicle.params, sysid)
        self.instance = instance
        self.origin = origin if origin is not None else GeoOrigin()
        self.stats = EndpointStats()
        self._signing_key = signing_key
        self._signing_clock = signing_clock
        self._closed = False
        self.links: list[Link] = []
        specs = (
            ("gcs", GCS_LOCAL_PORT + instance if gcs_local_port is None else gcs_local_port, gcs_port, 0),
            ("api", API_LOCAL_PORT + instance if api_local_port is None else api_local_port, api_port + instance, 1),
        )
        try:
            for link_id, (name, local, remote, column) in enumerate(specs):
                self.links.append(self._open_link(link_id, name, bind_host, local, remote, column))
        except OSError:
            self.close()
            raise
        share_replay_state([link.mav for link in self.links])  # one replay table for the vehicle, all its links
        self.commands = CommandService(self)
        self.params = ParamService(self)
        self.missions = MissionService(self)
        self.sticks = StickService(self)
        self.metadata = metadata_files(self.dialect, vehicle.controller_name) if self.dialect.component_metadata else {}
        """QGroundControl's component metadata files (path -> bytes), served read-only over MAVLink FTP."""
        self.ftp = FtpService(self.metadata)
        self._last_gcs_heartbeat_s: float | None = None
        self._last_state_us: int | None = None
        self._last_state_change_s: float | None = None
        self._announced: tuple[bool, object] | None = None
        self._statustext_id = 0
        self._pending: list[mavlink.MAVLink_message] = []
        self._reached: tuple[int, int, float] | None = None  # (seq, repeats left, next at) of MISSION_ITEM_REACHED

    def _open_link(self, link_id: int, name: str, host: str, local: int, remote: int, column: int) -> Link:
        """The link ``name``: a non-blocking UDP socket bound to ``host:local`` that sends to ``remote``."""
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setblocking(False)
            sock.bind((host, local))
        except OSError as exc:
            sock.close()
            raise LinkError(exc.errno, f"cannot bind UDP {host}:{local} (the {name} link): {exc.strerror}") from None
        mav = self.dialect.module.MAVLink(None, srcSystem=self.sysid, srcComponent=self.compid)
        if self._signing_key is not None:
            mav.signing.secret_key = self._signing_key
            mav.signing.sign_outgoing = True
            mav.signing.link_id = link_id
            mav.signing.allow_unsigned_callback = refuse_unsigned
        return Link(name, sock, ("127.0.0.1", remote), mav, column, self.stats, self.dialect.default_rates())

    # -- the loop's interface -------------------------------------------------
    def sockets(self) -> list[socket.socket]:
        return [link.sock for link in self.links]

    def addresses(self) -> dict[str, tuple[str, int]]:
        """Where each link is bound (name -> (host, port))."""
        return {link.name: link.sock.getsockname() for link in self.links}

    def on_readable(self, sock: socket.socket, now_s: float) -> None:
        """Read every datagram waiting on ``sock`` and serve it."""
        link = next((lk for lk in self.links if lk.sock is sock), None)
        if link is None or self._closed:
            return
        self._update_signing_time(link)
        for _ in range(MAX_DATAGRAMS_PER_CALL):
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                # ICMP port unreachable from an earlier send surfaces here on Linux: harmless.
                continue
            self.stats.datagrams += 1
            self._datagram(link, data, addr, now_s)

    def tick(self, now_s: float, measured: VehicleState | None) -> None:
        """Send what is due, forward the vehicle's events, run the protocol timeouts."""
        if self._closed:
            return
        v = self.vehicle
        state = measured if measured is not None else v.last_state
        self._watch_links(now_s)
        for link in self.links:
            self._update_signing_time(link)
            link.expire(now_s)
        self._forward_events(now_s)
        self._repeat_reached(now_s)
        announce = (v.armed, v.mode)
        extra_heartbeat = announce != self._announced
        self._announced = announce
        for link in self.links:
            due = link.due(now_s)
            if extra_heartbeat and M.MAVLINK_MSG_ID_HEARTBEAT not in due:
                due.insert(0, M.MAVLINK_MSG_ID_HEARTBEAT)
            for msg_id in due:
                msg = telemetry.build(self, msg_id, state, now_s)
                if msg is not None:
                    link.send(msg)
        self.missions.tick(now_s)

    def farewell(self, reason: str) -> None:
        """Tell every ground station the vehicle is going away: STATUSTEXT (CRITICAL), then a POWEROFF HEARTBEAT."""
        if self._closed:
            return
        self.statustext(M.MAV_SEVERITY_CRITICAL, f"Autopilot stopped: {reason}")
        hb = telemetry.build(self, M.MAVLINK_MSG_ID_HEARTBEAT, self.vehicle.last_state, 0.0)
        if hb is not None:
            hb.system_status = M.MAV_STATE_POWEROFF
            self.broadcast(hb)

    def close(self) -> None:
        self._closed = True
        for link in self.links:
            link.sock.close()

    def __enter__(self) -> GcsEndpoint:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- outgoing helpers -------------------------------------------------------
    def broadcast(self, msg: mavlink.MAVLink_message) -> None:
        for link in self.links:
            link.send(msg)

    def statustext(self, severity: int, text: str) -> None:
        """STATUSTEXT on every link, in 50-character chunks when longer."""
        data = text.encode("ascii", errors="replace")
        if len(data) <= 50:
            self.broadcast(M.MAVLink_statustext_message(severity, data, 0, 0))
            return
        self._statustext_id = self._statustext_id % 65535 + 1
        chunks = [data[i : i + 50] for i in range(0, len(data), 50)]
        if len(chunks[-1]) == 50:
            chunks.append(b"")
        for k, chunk in enumerate(chunks[:256]):
            self.broadcast(M.MAVLink_statustext_message(severity, chunk, self._statustext_id, k))

    def statustext_result(self, result: CommandResult) -> None:
        if result.reason:
            self.statustext(M.MAV_SEVERITY_WARNING if not result.ok else M.MAV_SEVERITY_INFO, result.reason)

    # -- incoming -----------------------------------------------------------------
    def _datagram(self, link: Link, data: bytes, addr: tuple[str, int], now_s: float) -> None:
        parser = signature_checker(self.dialect.module)(None, srcSystem=self.sysid, srcComponent=self.compid)
        parser.robust_parsing = True
        parser.signing = link.mav.signing  # shared stream timestamps when signing
        mod = self.dialect.module  # its own MAVError, bad-data and unknown classes
        errors = (mavlink.MAVError, mod.MAVError)
        try:
            msgs = parser.parse_buffer(data) or []
        except (*errors, struct.error, ValueError, IndexError, TypeError, UnicodeDecodeError):
            self.stats.malformed += 1
            return
        if parser.buf_len() > 0:
            self.stats.malformed += 1  # a truncated packet at the end
        for msg in msgs:
            if isinstance(msg, (mavlink.MAVLink_bad_data, mod.MAVLink_bad_data)):
                self._bad(msg)
                continue
            if isinstance(msg, (mavlink.MAVLink_unknown, mod.MAVLink_unknown)):
                self.stats.received += 1
                continue
            self.stats.received += 1
            t = msg.get_type()
            self.stats.by_type[t] = self.stats.by_type.get(t, 0) + 1
            peer = link.heard(addr, msg.get_srcSystem(), msg.get_srcComponent(), now_s)
            try:
                self._dispatch(link, peer, msg, now_s)
            except (ValueError, TypeError, AttributeError, OverflowError, struct.error, *errors) as exc:
                # A message whose fields make no sense (NaN where an int goes...): drop, count, tell.
                self.stats.malformed += 1
                self.stats.last_error = f"{t}: {type(exc).__name__}: {exc}"
                self.statustext(M.MAV_SEVERITY_WARNING, f"Dropped {t}: {type(exc).__name__}")

    def _bad(self, msg: mavlink.MAVLink_bad_data) -> None:
        if "signature" in str(msg.reason).lower():
            data = bytes(msg.data)
            signed = len(data) > 2 and data[0] == 0xFD and data[2] & 0x01
            if signed:
                self.stats.bad_signature_rejected += 1
            else:
                self.stats.unsigned_rejected += 1
            return
        self.stats.malformed += 1

    def _for_us(self, msg: mavlink.MAVLink_message) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.sysid) and tc in (0, self.compid)

    def _dispatch(self, link: Link, peer: Peer, msg: mavlink.MAVLink_message, now_s: float) -> None:
        t = msg.get_type()
        if t == "HEARTBEAT":
            if msg.type == M.MAV_TYPE_GCS or peer.compid in (M.MAV_COMP_ID_MISSIONPLANNER, 190):
                self._last_gcs_heartbeat_s = now_s
                self.vehicle.datalink_regained()
            return
        if not self._for_us(msg):
            self.stats.not_for_us += 1
            return
        handler = _HANDLERS.get(t) or _HANDLERS_BY_PREFIX.get(t.partition("_")[0])
        if handler is not None:
            handler(self, link, peer, msg, now_s)

    # -- the handlers, one per message type (or family: PARAM_*, MISSION_*) -------------
    def _on_command(self, link: Link, peer: Peer, msg: mavlink.MAVLink_message, now_s: float) -> None:
        self.commands.handle(link, peer, msg, now_s)

    def _on_param(self, link: Link, peer: Peer, msg: mavlink.MAVLink_message, now_s: float) -> None:
        self.params.handle(link, peer, msg)

    def _on_mission(self, link: Link, peer: Peer, msg: mavlink.MAVLink_message, now_s: float) -> None:
        self.missions.handle(link, peer, msg, now_s)

    def _on_setpoint(self, link: Link, peer: Peer, msg: mavlink.MAVLink_message, now_s: float) -> None:
        if not self.dialect.accepts_setpoints(self.vehicle):
            self.stats.setpoints_dropped += 1  # ArduPilot: used in GUIDED only, silently ignored otherwise
            return
        try:
            sp = decode_setpoint(self, msg)
        except SetpointError:
            self.stats.setpoints_dropped += 1
            return
        self.stats.setpoints += 1
        self.vehicle.offboard_setpoint(sp)
        self.dialect.setpoint_received(self.vehicle)

    def _on_sticks(self, link: Link, peer: Peer, msg: mavlink.MAVLink_message, now_s: float) -> None:
        self.sticks.handle(self.sysid, msg)

    def _on_request_data_stream(self, link: Link, peer: Peer, msg: mavlink.MAVLink_message, now_s: float) -> None:
        self.dialect.request_data_stream(link, msg.req_stream_id, msg.req_message_rate, msg.start_stop)

    def _on_set_mode(self, link: Link, peer: Peer, msg: mavlink.MAVLink_message, now_s: float) -> None:
        try:
            result = self.commands.execute(link, peer, self._set_mode_command(msg), now_s)
        except BadArgument as exc:
            self.statustext(M.MAV_SEVERITY_WARNING, str(exc))
            return
        if not result.ok:
            self.statustext_result(result)

    def _on_ftp(self, link: Link, peer: Peer, msg: mavlink.MAVLink_message, now_s: float) -> None:
        for reply in self.ftp.handle(msg, peer):
            link.send(reply, peer)

    def _on_ping(self, link: Link, peer: Peer, msg: mavlink.MAVLink_message, now_s: float) -> None:
        if msg.target_system == 0:  # a ping request: answer it (the ping protocol)
            link.send(M.MAVLink_ping_message(msg.time_usec, msg.seq, peer.sysid, peer.compid), peer)

    def _on_timesync(self, link: Link, peer: Peer, msg: mavlink.MAVLink_message, now_s: float) -> None:
        if msg.tc1 == 0:  # a request: answer with our time (target fields only where the dialect has them)
            targets = (peer.sysid, peer.compid) if "target_system" in M.MAVLink_timesync_message.fieldnames else ()
            link.send(M.MAVLink_timesync_message(int(now_s * 1e9), msg.ts1, *targets), peer)

    # -- links and events ------------------------------------------------------------
    def _watch_links(self, now_s: float) -> None:
        v = self.vehicle
        if v.last_state is not None:
            if v.last_state.time_us != self._last_state_us:
                self._last_state_us = v.last_state.time_us
                self._last_state_change_s = now_s
            elif self._last_state_change_s is not None:
                if now_s - self._last_state_change_s > v.params["DSC_TEL_LOSS_T"]:
                    v.telemetry_lost()
        if self._last_gcs_heartbeat_s is not None:
            if now_s - self._last_gcs_heartbeat_s > v.params["COM_DL_LOSS_T"]:
                v.datalink_lost()

    def _forward_events(self, now_s: float) -> None:
        for event in self.vehicle.drain_events():
            if isinstance(event, StatusText):
                self.statustext(int(event.severity), event.text)
            elif isinstance(event, ItemReached):
                seq = event.seq + self.dialect.mission_seq_offset
                self.broadcast(M.MAVLink_mission_item_reached_message(seq))
                self._reached = (seq, REACHED_REPEATS, now_s + REACHED_REPEAT_S)
            elif isinstance(event, CurrentItem):
                msg = telemetry.build(self, M.MAVLINK_MSG_ID_MISSION_CURRENT, None, now_s)
                if msg is not None:
                    self.broadcast(msg)
            elif isinstance(event, HomeChanged):
                msg = telemetry.build(self, M.MAVLINK_MSG_ID_HOME_POSITION, None, now_s)
                if msg is not None:
                    self.broadcast(msg)

    def _set_mode_command(self, msg: mavlink.MAVLink_message) -> Command:
        """The legacy SET_MODE message as the equivalent MAV_CMD_DO_SET_MODE."""
        p2, p3 = self.dialect.set_mode_params(msg.custom_mode)
        return Command(M.MAV_CMD_DO_SET_MODE, float(msg.base_mode), p2, p3, 0.0,
                       math.nan, math.nan, math.nan, M.MAV_FRAME_GLOBAL, False)  # fmt: skip

    def _repeat_reached(self, now_s: float) -> None:
        r = self._reached
        if r is None or now_s < r[2]:
            return
        seq, left, _ = r
        self.broadcast(M.MAVLink_mission_item_reached_message(seq))
        self._reached = (seq, left - 1, now_s + REACHED_REPEAT_S) if left > 1 else None

    def _update_signing_time(self, link: Link) -> None:
        if self._signing_clock is None:
            return
        wall = int((self._signing_clock() - SIGNING_EPOCH_S) * 1e5)
        if wall > link.mav.signing.timestamp:
            link.mav.signing.timestamp = wall


def _checked_sysid(
    bind_host: str,
    api_port: int,
    instance: int,
    sysid: int | None,
    signing_key: bytes | None,
    signing_clock: Callable[[], float] | None,
    api_local_port: int | None,
) -> int:
    """The endpoint's system id (``instance + 1`` unless given), or ValueError naming the argument out of range."""
    if bind_host != "127.0.0.1":
        raise ValueError(f"bind_host = {bind_host!r}: this endpoint binds 127.0.0.1 only")
    if not 0 <= instance < 100:
        raise ValueError(f"instance = {instance!r}: expected 0..99")
    if api_local_port is None and (problem := api_port_problem(api_port, instance)):
        raise ValueError(problem)
    if sysid is None:
        sysid = instance + 1  # PX4 SITL: MAV_SYS_ID = px4_instance + 1 (rcS)
    if not 1 <= sysid <= 255:
        raise ValueError(f"sysid = {sysid!r}: expected 1..255")
    if signing_key is not None:
        if len(signing_key) != 32:
            raise ValueError(f"signing_key: expected 32 bytes, got {len(signing_key)}")
        if signing_clock is None:
            raise ValueError("signing_key needs signing_clock (a wall clock such as time.time) for timestamps")
    return sysid


_Handler = Callable[[GcsEndpoint, Link, Peer, mavlink.MAVLink_message, float], None]

#: Every message type served (besides HEARTBEAT, which any component may send) and its handler.
_HANDLERS: dict[str, _Handler] = {
    "COMMAND_LONG": GcsEndpoint._on_command,
    "COMMAND_INT": GcsEndpoint._on_command,
    "SET_POSITION_TARGET_LOCAL_NED": GcsEndpoint._on_setpoint,
    "SET_POSITION_TARGET_GLOBAL_INT": GcsEndpoint._on_setpoint,
    "MANUAL_CONTROL": GcsEndpoint._on_sticks,
    "RC_CHANNELS_OVERRIDE": GcsEndpoint._on_sticks,
    "REQUEST_DATA_STREAM": GcsEndpoint._on_request_data_stream,
    "SET_MODE": GcsEndpoint._on_set_mode,
    "FILE_TRANSFER_PROTOCOL": GcsEndpoint._on_ftp,
    "PING": GcsEndpoint._on_ping,
    "TIMESYNC": GcsEndpoint._on_timesync,
}
#: The families of messages a service takes whole, by the type name's first word: PARAM_* and MISSION_*.
_HANDLERS_BY_PREFIX: dict[str, _Handler] = {"PARAM": GcsEndpoint._on_param, "MISSION": GcsEndpoint._on_mission}
