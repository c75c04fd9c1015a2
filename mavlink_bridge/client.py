"""A synchronous MAVLink link to one vehicle, as a ground station holds it (under :mod:`.vehicle_client`).

One background thread reads the link and keeps the latest message of each
type; another sends a GCS HEARTBEAT at 1 Hz (the vehicle's data-link check
hears it).  Every call that waits takes a timeout and raises
:class:`ClientTimeout` when it passes.  The vehicle's system id is learnt from
its first HEARTBEAT unless given (a fleet's vehicles are systems 1, 2, ...);
parameter values are read as their ``param_type`` says (PX4's bytewise
integers).

Every request is sent again every :data:`RETRY_S` until its answer comes or
its timeout passes, so that one lost datagram (either way) costs a retry, not
the call (docs/reliability.md, "Lossy links"): commands (``confirmation``
counting up, so the vehicle answers a retry without executing it twice),
parameter reads and writes, MISSION_COUNT until the first request, the last
mission item until the final MISSION_ACK (the vehicle acknowledges it again),
and every step of a mission download.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

from mavlink_bridge import mavlink, mavutil
from mavlink_bridge.dialect import ParamEncoding, decode_value, param_value_bytes
from mavlink_bridge.mission_codec import RawItem
from mavlink_bridge.signing import refuse_unsigned, signature_checker

M = mavlink

#: How long one attempt waits for its answer before the request is sent again (s).
RETRY_S = 0.5


class ClientError(RuntimeError):
    """The link failed or was closed."""


class ClientTimeout(ClientError, TimeoutError):
    """Nothing (or not the awaited message) arrived in time."""


class ParamRefused(ClientError):
    """The vehicle answered PARAM_ERROR: ``error`` is the MAV_PARAM_ERROR name without its prefix."""

    def __init__(self, name: str, error: str) -> None:
        super().__init__(f"{name}: {error}")
        self.name = name
        self.error = error


def _param_answer(name: str, msg: mavlink.MAVLink_message) -> float:
    """PARAM_VALUE's number; PARAM_ERROR raises :class:`ParamRefused` at once, naming the error."""
    if msg.get_type() == "PARAM_ERROR":
        entry = M.enums["MAV_PARAM_ERROR"].get(int(msg.error))
        label = entry.name.removeprefix("MAV_PARAM_ERROR_") if entry is not None else f"error {msg.error}"
        raise ParamRefused(name, label)
    return _param_value(msg)


def _param_value(msg: mavlink.MAVLink_message) -> float:
    """PARAM_VALUE's number as its type says (the PX4 vehicle sends integers bytewise)."""
    return decode_value(param_value_bytes(msg), msg.param_type, ParamEncoding.BYTEWISE)


_PARAM_ANSWERS = ("PARAM_VALUE", "PARAM_ERROR")


class VehicleLink:
    def __init__(
        self,
        address: str = "udpin:127.0.0.1:14550",
        *,
        sysid: int = 255,
        compid: int = 190,
        signing_key: bytes | None = None,
        target_system: int | None = None,
        target_component: int = 1,
    ) -> None:
        host_port = address.replace("udpin://", "udpin:").replace("udp://", "udpin:")
        if not host_port.startswith("udpin:127.0.0.1:"):
            raise ValueError(f"address {address!r}: expected udpin:127.0.0.1:PORT (loopback only)")
        self.conn = mavutil.mavlink_connection(host_port, source_system=sysid, source_component=compid)
        if signing_key is not None:
            self.conn.setup_signing(signing_key, sign_outgoing=True, allow_unsigned_callback=refuse_unsigned)
            # The signature is checked before a stream's timestamp may move, as the vehicle does: pymavlink's
            # own check stores the timestamp first, so one forged frame stamped 2^48 - 2 blinded the client.
            mav = self.conn.mav
            mav.__class__ = signature_checker(sys.modules[type(mav).__module__])
        self._learn_target = target_system is None
        self.target = (1 if target_system is None else target_system, target_component)
        self._peer: tuple[str, int] | None = None
        """The vehicle's address, pinned at its first HEARTBEAT: commands go there only."""
        self.foreign = 0
        """Messages dropped because they came from another system or address than the vehicle's."""
        self._sender: tuple[str, int] | None = None
        self._pin_socket()
        self._lock = threading.Condition()
        self._send_lock = threading.Lock()
        self._latest: dict[str, Any] = {}
        self._history: deque[tuple[int, Any]] = deque(maxlen=4000)
        self._n = 0
        self.statustexts: deque[str] = deque(maxlen=200)
        self._texts_heard = 0
        """STATUSTEXTs ever collected (the deque keeps the last 200): what :meth:`text_mark` counts."""
        self._chunks: dict[int, list[str]] = {}
        self._closed = False
        self._error: BaseException | None = None
        self._reader = threading.Thread(target=self._read, name="mavlink-client-reader", daemon=True)
        self._beater = threading.Thread(target=self._beat, name="mavlink-client-heartbeat", daemon=True)
        self._reader.start()
        self._beater.start()

    # -- threads ---------------------------------------------------------------
    def _read(self) -> None:
        try:
            while not self._closed:
                msg = self.conn.recv_match(blocking=True, timeout=0.2)
                if msg is None:
                    continue
                t = msg.get_type()
                if t == "BAD_DATA":
                    continue
                if not self._from_vehicle(msg, t):
                    self.foreign += 1
                    continue
                with self._lock:
                    self._latest[t] = msg
                    self._n += 1
                    self._history.append((self._n, msg))
                    if t == "STATUSTEXT":
                        self._statustext(msg)
                    self._lock.notify_all()
        except (OSError, ValueError) as exc:  # the socket closed under us
            if not self._closed:
                self._error = exc

    def _from_vehicle(self, msg: Any, t: str) -> bool:
        """The vehicle this link commands: the given system id, or the first autopilot HEARTBEAT's (signed, when
        signing is on); its address is pinned then.  Anything else is not the vehicle's and is dropped."""
        if self._peer is None:
            is_autopilot = t == "HEARTBEAT" and msg.autopilot != M.MAV_AUTOPILOT_INVALID
            if not is_autopilot or (not self._learn_target and msg.get_srcSystem() != self.target[0]):
                return False
            self.target = (msg.get_srcSystem(), self.target[1])  # the vehicle we hear is the one we fly
            self._learn_target = False
            self._peer = self._sender  # the sender of the datagram just parsed: commands go there only
            return True
        return msg.get_srcSystem() == self.target[0] and self._sender == self._peer

    def _pin_socket(self) -> None:
        """Replace mavutil's udpin send and receive: it sends every message to every address that ever sent it
        a datagram (anyone could add itself), and does not say who sent what."""
        sock = self.conn.port

        def recv(n: int | None = None) -> bytes:
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError, ConnectionRefusedError):
                return b""
            self._sender = addr
            return bytes(data)

        def write(buf: bytes) -> None:
            if self._peer is not None:  # nothing goes out before the vehicle is known
                try:
                    sock.sendto(buf, self._peer)
                except OSError:
                    pass

        self.conn.recv = recv
        self.conn.write = write

    def _statustext(self, msg: Any) -> None:
        """Collect STATUSTEXT, joining MAVLink 2 chunks (same id, 50 characters each) into one text."""
        text = msg.text if isinstance(msg.text, str) else msg.text.decode("ascii", errors="replace")
        chunk_id = getattr(msg, "id", 0)
        if not chunk_id:
            self._text(text)
            return
        parts = self._chunks.setdefault(chunk_id, [])
        parts.append(text)
        if len(text) < 50 or len(parts) >= 256:
            self._text("".join(self._chunks.pop(chunk_id)))

    def _text(self, text: str) -> None:
        self.statustexts.append(text)
        self._texts_heard += 1

    def text_mark(self) -> int:
        """How many STATUSTEXTs have been heard so far (for :meth:`texts_after`)."""
        with self._lock:
            return self._texts_heard

    def texts_after(self, mark: int, timeout_s: float) -> list[str]:
        """The STATUSTEXTs heard since :meth:`text_mark` said ``mark``, waiting up to ``timeout_s`` for the first
        (a refusal's reason trails its COMMAND_ACK or PARAM_ERROR; a reader thread short of CPU may parse it
        late).  Empty if none came."""
        deadline = time.monotonic() + timeout_s
        with self._lock:
            while self._texts_heard <= mark:
                left = deadline - time.monotonic()
                if left <= 0 or self._error is not None or self._closed:
                    return []
                self._lock.wait(min(left, 0.2))
            n = min(self._texts_heard - mark, len(self.statustexts))
            return list(self.statustexts)[len(self.statustexts) - n :]

    def _beat(self) -> None:
        while not self._closed:
            try:
                self.send(
                    M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE, 3)
                )
            except (OSError, ClientError):
                return
            for _ in range(10):
                if self._closed:
                    return
                time.sleep(0.1)

    def close(self) -> None:
        self._closed = True
        for t in (self._reader, self._beater):
            if t.is_alive() and t is not threading.current_thread():
                t.join(2.0)
        self.conn.close()

    # -- messages ----------------------------------------------------------------
    def send(self, msg: mavlink.MAVLink_message) -> None:
        if self._closed:
            raise ClientError("link closed")
        with self._send_lock:
            self.conn.mav.send(msg)

    def latest(self, type_: str) -> Any:
        with self._lock:
            return self._latest.get(type_)

    def wait(
        self,
        types: str | Sequence[str],
        timeout_s: float,
        cond: Callable[[Any], bool] | None = None,
        *,
        fresh: bool = True,
        since: int | None = None,
    ) -> Any:
        """The next message of ``types`` (satisfying ``cond``); with ``fresh=False`` the latest one counts.

        ``since`` (from :meth:`mark`, taken before sending a request) also counts the
        messages that arrived between the mark and this call.
        """
        names = {types} if isinstance(types, str) else set(types)
        deadline = time.monotonic() + timeout_s
        with self._lock:
            if not fresh:
                for name in names:
                    msg = self._latest.get(name)
                    if msg is not None and (cond is None or cond(msg)):
                        return msg
            checked = self._n if since is None else since
            while True:
                if self._error is not None:
                    raise ClientError(f"link failed: {self._error}")
                if self._n > checked:
                    for n, msg in self._history:
                        if n > checked and msg.get_type() in names and (cond is None or cond(msg)):
                            return msg
                    checked = self._n
                left = deadline - time.monotonic()
                if left <= 0:
                    raise ClientTimeout(f"no {'/'.join(sorted(names))} within {timeout_s:g} s")
                self._lock.wait(min(left, 0.2))

    def mark(self) -> int:
        """Where the message history stands now (for :meth:`wait`'s ``since``)."""
        with self._lock:
            return self._n

    def wait_after(
        self, types: str | Sequence[str], timeout_s: float, since: int, cond: Callable[[Any], bool] | None = None
    ) -> tuple[int, Any]:
        """The first message of ``types`` after history position ``since``, and its position (to wait after it)."""
        names = {types} if isinstance(types, str) else set(types)
        deadline = time.monotonic() + timeout_s
        with self._lock:
            while True:
                if self._error is not None:
                    raise ClientError(f"link failed: {self._error}")
                for n, msg in self._history:
                    if n > since and msg.get_type() in names and (cond is None or cond(msg)):
                        return n, msg
                left = deadline - time.monotonic()
                if left <= 0:
                    raise ClientTimeout(f"no {'/'.join(sorted(names))} within {timeout_s:g} s")
                self._lock.wait(min(left, 0.2))

    def _for_me(self, msg: Any) -> bool:
        return int(getattr(msg, "target_system", 0)) in (0, self.conn.mav.srcSystem)

    # -- commands ------------------------------------------------------------------
    def _until_answered(
        self, send: Callable[[int], None], types: str | Sequence[str], cond: Callable[[Any], bool], timeout_s: float
    ) -> Any:
        """``send(attempt)`` every RETRY_S until a message of ``types`` satisfying ``cond`` arrives (or timeout)."""
        deadline = time.monotonic() + timeout_s
        attempt = 0
        while True:
            mark = self.mark()
            send(attempt)
            left = deadline - time.monotonic()
            try:
                return self.wait_after(types, max(min(RETRY_S, left), 0.0), mark, cond)[1]
            except ClientTimeout:
                if time.monotonic() >= deadline:
                    raise
            attempt += 1

    def command(self, command: int, params: Sequence[float] = (), *, timeout_s: float = 5.0) -> int:
        """COMMAND_LONG until its COMMAND_ACK (``confirmation`` counts the retries); returns the MAV_RESULT."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))

        def send(attempt: int) -> None:
            self.send(M.MAVLink_command_long_message(*self.target, command, min(attempt, 255), *p))

        try:
            ack = self._until_answered(send, "COMMAND_ACK", lambda a: a.command == command, timeout_s)
        except ClientTimeout:
            raise ClientTimeout(f"no COMMAND_ACK for command {command} within {timeout_s:g} s") from None
        return int(ack.result)

    def command_int(
        self, command: int, frame: int, params: Sequence[float], x: int, y: int, z: float, *, timeout_s: float = 5.0
    ) -> int:
        p = [float(v) for v in params] + [0.0] * (4 - len(params))

        def send(attempt: int) -> None:
            self.send(M.MAVLink_command_int_message(*self.target, frame, command, 0, 0, *p, x, y, z))

        try:
            ack = self._until_answered(send, "COMMAND_ACK", lambda a: a.command == command, timeout_s)
        except ClientTimeout:
            raise ClientTimeout(f"no COMMAND_ACK for command {command} within {timeout_s:g} s") from None
        return int(ack.result)

    # -- parameters ----------------------------------------------------------------
    def get_param(self, name: str, timeout_s: float = 5.0) -> float:
        """PARAM_REQUEST_READ; the value, or :class:`ParamRefused` as soon as a PARAM_ERROR answers."""

        def send(attempt: int) -> None:
            self.send(M.MAVLink_param_request_read_message(*self.target, name.encode("ascii"), -1))

        try:
            msg = self._until_answered(send, _PARAM_ANSWERS, lambda m: m.param_id == name, timeout_s)
        except ClientTimeout:
            raise ClientTimeout(f"no PARAM_VALUE for {name} within {timeout_s:g} s") from None
        return _param_answer(name, msg)

    def set_param(self, name: str, value: float, timeout_s: float = 5.0) -> float:
        """PARAM_SET; returns the value the vehicle now holds; :class:`ParamRefused` at once on PARAM_ERROR."""

        def send(attempt: int) -> None:
            self.send(M.MAVLink_param_set_message(*self.target, name.encode("ascii"), value, M.MAV_PARAM_TYPE_REAL32))

        try:
            msg = self._until_answered(send, _PARAM_ANSWERS, lambda m: m.param_id == name, timeout_s)
        except ClientTimeout:
            raise ClientTimeout(f"no PARAM_VALUE for {name} within {timeout_s:g} s") from None
        return _param_answer(name, msg)

    # -- missions ------------------------------------------------------------------
    def upload_mission(self, items: Sequence[RawItem], timeout_s: float = 5.0) -> int:
        """The mission protocol's upload; returns the MAV_MISSION_RESULT of the final MISSION_ACK.

        ``timeout_s`` bounds the wait for progress (the vehicle's next request or its ACK), as the vehicle's
        own protocol timeout does.  MISSION_COUNT is sent again until the first request arrives; the last item
        again until the ACK arrives; lost requests are the vehicle's to repeat (it does, every 250 ms).
        """
        names = ["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"]
        count = M.MAVLink_mission_count_message(*self.target, len(items), M.MAV_MISSION_TYPE_MISSION)
        mark = self.mark()
        self.send(count)
        progress_by = time.monotonic() + timeout_s
        last_sent: int | None = None  # the seq of the item sent last
        while True:
            try:
                n, msg = self.wait_after(names, RETRY_S, mark, self._for_me)
            except ClientTimeout:
                if time.monotonic() >= progress_by:
                    raise ClientTimeout(f"mission upload: no answer from the vehicle for {timeout_s:g} s") from None
                if last_sent is None:
                    self.send(count)  # MISSION_COUNT (or the first request) was lost
                elif last_sent == len(items) - 1:
                    self._send_item(items, last_sent)  # the final MISSION_ACK was lost: it is sent again
                continue
            mark = n
            if msg.get_type() == "MISSION_ACK":
                return int(msg.type)
            if not 0 <= msg.seq < len(items):
                return int(M.MAV_MISSION_INVALID_SEQUENCE)
            if last_sent is None or msg.seq > last_sent:
                progress_by = time.monotonic() + timeout_s
            self._send_item(items, msg.seq)
            last_sent = msg.seq

    def _send_item(self, items: Sequence[RawItem], seq: int) -> None:
        r = items[seq]
        self.send(
            M.MAVLink_mission_item_int_message(
                *self.target, seq, r.frame, r.command, r.current, r.autocontinue,
                r.param1, r.param2, r.param3, r.param4, r.x, r.y, r.z, M.MAV_MISSION_TYPE_MISSION,
            )
        )  # fmt: skip

    def download_mission(self, timeout_s: float = 5.0) -> list[RawItem]:
        mission = M.MAV_MISSION_TYPE_MISSION

        def ask_list(attempt: int) -> None:
            self.send(M.MAVLink_mission_request_list_message(*self.target, mission))

        count = self._until_answered(ask_list, "MISSION_COUNT", self._for_me, timeout_s).count
        out = []
        for seq in range(count):

            def ask(attempt: int, seq: int = seq) -> None:
                self.send(M.MAVLink_mission_request_int_message(*self.target, seq, mission))

            m = self._until_answered(ask, "MISSION_ITEM_INT", _seq_is(seq), timeout_s)
            out.append(
                RawItem(
                    m.seq,
                    m.frame,
                    m.command,
                    m.current,
                    m.autocontinue,
                    m.param1,
                    m.param2,
                    m.param3,
                    m.param4,
                    m.x,
                    m.y,
                    m.z,
                )  # fmt: skip
            )
        self.send(M.MAVLink_mission_ack_message(*self.target, M.MAV_MISSION_ACCEPTED, mission))
        return out

    # -- offboard ------------------------------------------------------------------
    def position_target(
        self,
        time_boot_ms: int,
        pos: Sequence[float],
        vel: Sequence[float] = (math.nan,) * 3,
        acc: Sequence[float] = (math.nan,) * 3,
        yaw: float = math.nan,
        yaw_rate: float = math.nan,
    ) -> None:
        """SET_POSITION_TARGET_LOCAL_NED; NaN fields are flagged ignored in the type mask."""
        bits = (
            M.POSITION_TARGET_TYPEMASK_X_IGNORE,
            M.POSITION_TARGET_TYPEMASK_Y_IGNORE,
            M.POSITION_TARGET_TYPEMASK_Z_IGNORE,
            M.POSITION_TARGET_TYPEMASK_VX_IGNORE,
            M.POSITION_TARGET_TYPEMASK_VY_IGNORE,
            M.POSITION_TARGET_TYPEMASK_VZ_IGNORE,
            M.POSITION_TARGET_TYPEMASK_AX_IGNORE,
            M.POSITION_TARGET_TYPEMASK_AY_IGNORE,
            M.POSITION_TARGET_TYPEMASK_AZ_IGNORE,
            M.POSITION_TARGET_TYPEMASK_YAW_IGNORE,
            M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE,
        )
        values = [*pos, *vel, *acc, yaw, yaw_rate]
        mask = 0
        for bit, value in zip(bits, values):
            if not math.isfinite(value):
                mask |= bit
        v = [x if math.isfinite(x) else 0.0 for x in values]
        self.send(
            M.MAVLink_set_position_target_local_ned_message(
                time_boot_ms & 0xFFFFFFFF, *self.target, M.MAV_FRAME_LOCAL_NED, mask, *v
            )
        )


def _seq_is(seq: int) -> Callable[[Any], bool]:
    """A message filter: the message's ``seq`` is ``seq``."""
    return lambda msg: bool(msg.seq == seq)
