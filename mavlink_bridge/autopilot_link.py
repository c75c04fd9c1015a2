"""The autopilot's side of dscquad's private MAVLink link: :class:`autopilot.loop.StateLink` over UDP.

It listens on the simulator port (127.0.0.1:4560 + instance, as PX4 SITL does) and decodes what arrives
for :class:`autopilot.loop.AutopilotLoop`: ODOMETRY (state level), HIL_SENSOR with the position source's
messages held until the tick of their step (sensor level, :mod:`mavlink_bridge.sensor_codec`),
BATTERY_STATUS, and the simulator's HEARTBEAT saying it stopped.  A simulator at the other level is refused
at its first message (the run ends FAILED, naming both levels).  The answer is HIL_ACTUATOR_CONTROLS.

Who may feed the controller (docs/reliability.md, "The control link"): with ``sitl`` (what the launchers
pass) only the simulator bound to that port; without it, the first one heard.  Datagrams from anyone else
are counted ``foreign`` and never decoded; the first few senders are named once (:attr:`AutopilotLink.on_foreign`).
The kernel guarantees that no other unprivileged process can send from a port the simulator holds bound, so
a forger can neither capture the autopilot before the simulator starts nor take it over later.

Between states it serves its :class:`Service` objects (ground stations, logs, a viewer), selecting on their
sockets together with the simulator's.
"""

from __future__ import annotations

import functools
import select
import socket
from collections.abc import Callable
from typing import Protocol

from autopilot.loop import BatteryHeard, Heard, PeerStopped, Refused, SensorTick
from dscquad.sensor_types import SensorSamples
from dscquad.types import ClockMode, MotorCommand, RunOutcome, SensorLevel, VehicleState
from mavlink_bridge import codec, sensor_codec
from mavlink_bridge.battery_codec import BATTERY_STATUS_ID, reading_from
from mavlink_bridge.link import AUTOPILOT_COMPID, AUTOPILOT_SYSID, Address, UdpLink
from mavlink_bridge.link import mavlink as _mav

HEARTBEAT = _mav.MAVLINK_MSG_ID_HEARTBEAT
POWEROFF = _mav.MAV_STATE_POWEROFF
#: Distinct foreign senders the autopilot names in its output (each once); the rest are only counted.
MAX_FOREIGN_NAMED = 8


class Service(Protocol):
    """Something else the autopilot serves between states (e.g. ground stations).

    The loop serves it (:meth:`tick`) after every state it answers and in every pass that answered none,
    whatever arrived on any socket; :meth:`on_readable` must bound its own work per call (see ``GcsEndpoint``).
    """

    def sockets(self) -> list[socket.socket]: ...

    def on_readable(self, sock: socket.socket, now_s: float) -> None: ...

    def tick(self, now_s: float, measured: VehicleState | None) -> None: ...

    def farewell(self, reason: str) -> None:
        """The process is stopping (``reason``): say so to whoever is served."""

    def close(self) -> None: ...


def newest_state(
    link: UdpLink, got: tuple[bytes, Address] | None, backlog: list[tuple[bytes, Address]]
) -> tuple[bytes, Address] | None:
    """Real time: of the states already queued behind ``got``, the newest from the same sender.

    After a stall the socket may hold a burst of states; a controller that
    runs on arrival acts on the latest one, as a flight controller would.  The
    older states are counted stale; other datagrams go to ``backlog``, in order,
    to be handled after this state.
    """
    if got is None or codec.frame_msgid(got[0]) != codec.ODOMETRY_ID:
        return got
    while (nxt := link.recv_raw()) is not None:
        if codec.frame_msgid(nxt[0]) == codec.ODOMETRY_ID and nxt[1] == got[1]:
            link.stats.stale += 1
            got = nxt
        else:
            backlog.append(nxt)
    return got


class AutopilotLink:
    """The autopilot's link to dscquad's simulator (a :class:`autopilot.loop.StateLink`)."""

    def __init__(
        self,
        link: UdpLink,
        codec_cmd: codec.CommandCodec,
        clock: ClockMode,
        level: SensorLevel,
        services_now: Callable[[], float],
        services: list[Service] | None = None,
        *,
        sitl: Address | None = None,
        spin_s: float = 0.0005,
    ) -> None:
        """``sitl``: the only address states are accepted from (the simulator's bound port); None: the first heard.

        ``services_now``: the services' clock (:class:`autopilot.loop.ServicesClock`), for their reads.
        """
        self.link = link
        self.port = link.address[1]
        self.level = level
        self.clock = clock
        self.services = services or []
        self.spin_s = spin_s
        self.peer: Address | None = sitl  # pinned by the launcher, or locked onto the first simulator heard
        #: Foreign senders already named (each once, at most MAX_FOREIGN_NAMED: a spoofer of many ports cannot
        #: grow the set or flood the log), and how they are named (the process prints a line).
        self.foreign_named: set[Address] = set()
        self.on_foreign: Callable[[Address, Address], None] = lambda addr, peer: None
        self.assembler = sensor_codec.SensorAssembler()
        self.framer = codec.FastFramer(AUTOPILOT_SYSID, AUTOPILOT_COMPID)
        self._scale = codec_cmd.full_scale_rad_s
        self._last_reply = b""
        self._backlog: list[tuple[bytes, Address]] = []
        self._services_now = services_now
        self._sim_sock = link.sock
        self._owner = {id(s): svc for svc in self.services for s in svc.sockets()}
        self._watch = [link.sock, *(s for svc in self.services for s in svc.sockets())]
        link.set_wait_timeout(0.05 if clock is ClockMode.REALTIME else 0.2)

    def peer_name(self) -> str | None:
        return f"{self.peer[0]}:{self.peer[1]}" if self.peer is not None else None

    # -- receiving -----------------------------------------------------------
    def receive(self) -> Heard | None:
        link = self.link
        if self.services:
            ready, _, _ = select.select(self._watch, [], [], 0.02)
            for sock in ready:
                if sock is not self._sim_sock:
                    self._owner[id(sock)].on_readable(sock, self._services_now())
            got = link.recv_raw() if self._sim_sock in ready else None
        elif self.clock is ClockMode.LOCKSTEP:
            got = link.recv_raw_spin(self.spin_s)
        elif self._backlog:
            got = self._backlog.pop(0)
        else:
            got = newest_state(link, link.recv_raw(wait=True), self._backlog)
        return self._dispatch(*got) if got is not None else None

    def _foreign(self, addr: Address) -> bool:
        """A sender that is not the simulator we locked onto: counted (named once), never decoded."""
        peer = self.peer
        if peer is None or addr == peer:
            return False
        self.link.stats.foreign += 1  # only the simulator we locked onto may feed the controller
        if len(self.foreign_named) < MAX_FOREIGN_NAMED and addr not in self.foreign_named:
            self.foreign_named.add(addr)
            self.on_foreign(addr, peer)
        return True

    def _dispatch(self, data: bytes, addr: Address) -> Heard | None:
        """One datagram: what it says to the loop (None: nothing; junk is counted)."""
        if self._foreign(addr):
            return None
        msgid = codec.frame_msgid(data)
        if msgid == BATTERY_STATUS_ID:
            return self._battery(data)
        if self.level is SensorLevel.HIL:
            if msgid == sensor_codec.HIL_SENSOR_ID:
                return self._tick(data, addr)
            if msgid in sensor_codec.AIDING_IDS:
                self._aiding(msgid, data)
                return None
            if msgid == codec.ODOMETRY_ID and codec.decode_state(data) is not None:
                self.peer = addr  # it hears why we stop
                return Refused(self._level_mismatch(SensorLevel.STATE))
        elif msgid == sensor_codec.HIL_SENSOR_ID and sensor_codec.decode_hil_sensor(data) is not None:
            self.peer = addr
            return Refused(self._level_mismatch(SensorLevel.HIL))
        if msgid == codec.ODOMETRY_ID:
            return self._state(data, addr)
        return self._other(data, addr)

    def _state(self, data: bytes, addr: Address) -> VehicleState | None:
        link = self.link
        try:
            state = codec.decode_state(data)
        except codec.CodecError:
            link.count_unexpected()
            return None
        if state is None:
            link.stats.malformed += 1
            return None
        link.record(data)
        self.peer = addr
        return state

    def _other(self, data: bytes, addr: Address) -> PeerStopped | None:
        """Anything else: the simulator's HEARTBEAT (POWEROFF: it stopped); the rest is counted."""
        link = self.link
        msg = link.decode(data)
        if msg is None:
            link.stats.malformed += 1
        elif msg.get_msgId() == HEARTBEAT:
            link.record(data)
            if msg.system_status == POWEROFF and addr == self.peer:
                return PeerStopped(RunOutcome.from_wire_code(msg.custom_mode))
        else:
            link.count_unexpected()
        return None

    def _battery(self, data: bytes) -> BatteryHeard | None:
        msg = self.link.decode(data)
        if msg is None or msg.get_msgId() != BATTERY_STATUS_ID:
            self.link.stats.malformed += 1
            return None
        self.link.record(data)
        return BatteryHeard(functools.partial(reading_from, msg))

    def _aiding(self, msgid: int, data: bytes) -> None:
        """Sensor level: a position source's message, held until the HIL_SENSOR tick of its step."""
        link = self.link
        try:
            ok = self.assembler.add(msgid, data)
        except codec.CodecError:
            link.count_unexpected()
            return
        if ok:
            link.record(data)
        else:
            link.stats.malformed += 1

    def _tick(self, data: bytes, addr: Address) -> SensorTick | None:
        link = self.link
        try:
            hil = sensor_codec.decode_hil_sensor(data)
        except codec.CodecError:
            link.count_unexpected()
            return None
        if hil is None:
            link.stats.malformed += 1
            return None
        link.record(data)
        self.peer = addr
        return SensorTick(hil.time_us, hil)

    def samples(self, tick: SensorTick) -> SensorSamples:
        assert isinstance(tick.message, sensor_codec.HilSensor)
        return self.assembler.tick(tick.message)

    def _level_mismatch(self, theirs: SensorLevel) -> str:
        return (
            f"the simulator sends {theirs} level ({'ODOMETRY' if theirs is SensorLevel.STATE else 'HIL_SENSOR'}) "
            f"but this autopilot runs --sensors {self.level}: start both processes with the same --sensors"
        )

    # -- answering -------------------------------------------------------------
    def answer(self, command: MotorCommand) -> None:
        link = self.link
        link.tlog_time_us = command.time_us
        self._last_reply = self.framer.command(command, self._scale)
        assert self.peer is not None
        link.send_bytes(self._last_reply, (self.peer,))

    def hold(self, command: MotorCommand) -> None:
        assert self.peer is not None
        self.link.send_bytes(self.framer.command(command, self._scale), (self.peer,))

    def resend(self) -> None:
        assert self.peer is not None
        self.link.send_bytes(self._last_reply, (self.peer,))

    def serve(self, now_s: Callable[[], float], measured: VehicleState | None) -> None:
        for svc in self.services:
            svc.tick(now_s(), measured)

    def new_session(self) -> None:
        self.assembler = sensor_codec.SensorAssembler()

    def count_stale(self) -> None:
        self.link.stats.stale += 1

    # -- the end -------------------------------------------------------------
    def goodbye(self, outcome: RunOutcome) -> None:
        if self.peer is not None:
            hb = codec.heartbeat(POWEROFF)
            hb.custom_mode = outcome.wire_code
            for _ in range(3):
                self.link.send(hb, self.peer)

    def stats(self) -> dict[str, int]:
        return self.link.stats.report()

    def sensor_stats(self) -> dict[str, int]:
        return {"duplicate_samples": self.assembler.duplicates} if self.level is SensorLevel.HIL else {}

    def farewell(self, reason: str) -> None:
        """The process stops (``reason``): every service says so (ground stations hear why the vehicle went)."""
        for svc in self.services:
            svc.farewell(reason)

    def close_services(self) -> None:
        for svc in self.services:
            svc.close()
