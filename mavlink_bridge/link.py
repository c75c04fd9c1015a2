"""UDP MAVLink links: one socket, one MAVLink 2 packet per datagram, counted drops.

A :class:`UdpLink` never raises on bad input from the network: a datagram that
is not exactly one valid MAVLink packet (truncated, wrong CRC, junk, or a
MAVLink 1 frame where 2 is expected) is counted in :attr:`LinkStats.malformed`
and dropped.  Message ids the caller does not want are counted by the caller
(``unexpected``) via :meth:`UdpLink.count_unexpected`.
"""

from __future__ import annotations

import errno
import ipaddress
import socket
from dataclasses import dataclass
from os import sched_yield
from struct import error as struct_error
from struct import pack as struct_pack
from time import perf_counter
from typing import BinaryIO

from mavlink_bridge import mavlink

#: Ports, as PX4 SITL uses them; ``--instance N`` adds N to each.
SIM_PORT = 4560
GCS_PORT = 14550
API_PORT = 14540
DEFAULT_HOST = "127.0.0.1"
#: The simulator's own (sending) port, by default: the autopilot's simulator port + 100, so 4660 + instance
#: with the default ports. It pins processes started by hand as the launchers pin theirs (docs/reliability.md,
#: "The control link"): 4660..4759 is no other port of any instance (4560 + i simulator link, 14540 + i API,
#: 14550 ground station, 14580 + i and 18570 + i the vehicle's own API and ground-station ends).
SIM_LOCAL_OFFSET = 100


def default_sitl_port(autopilot_port: int) -> int:
    """The port a simulator sends from unless told otherwise (``--bind-port`` / ``--sitl-port``).

    >>> default_sitl_port(SIM_PORT)
    4660
    >>> default_sitl_port(65500)
    Traceback (most recent call last):
    ...
    ValueError: the simulator's default port 65500 + 100 = 65600 is not a UDP port: give --bind-port / --sitl-port
    """
    p = autopilot_port + SIM_LOCAL_OFFSET
    if not 1 <= p <= 65535:
        raise ValueError(
            f"the simulator's default port {autopilot_port} + {SIM_LOCAL_OFFSET} = {p} is not a UDP port: "
            "give --bind-port / --sitl-port"
        )
    return p


#: Identities on the control link.  The autopilot is system 1 component 1
#: (MAV_COMP_ID_AUTOPILOT1); the simulator is the same system's peripheral.
AUTOPILOT_SYSID, AUTOPILOT_COMPID = 1, mavlink.MAV_COMP_ID_AUTOPILOT1
SIM_SYSID, SIM_COMPID = 1, mavlink.MAV_COMP_ID_PERIPHERAL

Address = tuple[str, int]


class LinkError(OSError):
    """A socket could not be opened or used (e.g. the port is taken)."""


@dataclass
class LinkStats:
    received: int = 0
    malformed: int = 0
    unexpected: int = 0
    stale: int = 0
    foreign: int = 0
    sent: int = 0
    send_errors: int = 0

    def report(self) -> dict[str, int]:
        """The counters a process's result reports, in the order it prints them (send errors are not)."""
        return {
            "received": self.received,
            "malformed": self.malformed,
            "unexpected": self.unexpected,
            "stale": self.stale,
            "foreign": self.foreign,
            "sent": self.sent,
        }


def parse_address(text: str, loopback_only: bool = True) -> Address:
    """``HOST:PORT`` (as MAVProxy's ``--out``) to an address tuple.

    With ``loopback_only`` (the default, as every socket here binds 127.0.0.1)
    HOST must be ``localhost`` or an IPv4 address in 127.0.0.0/8.
    """
    if text.startswith("udp:"):
        text = text[4:]
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise ValueError(f"{text!r}: expected HOST:PORT")
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"{text!r}: port {port!r} is not a number") from None
    if not 0 < p < 65536:
        raise ValueError(f"{text!r}: port {p} out of range 1..65535")
    if host == "localhost":
        host = "127.0.0.1"
    try:
        ip = ipaddress.IPv4Address(host)
    except ValueError:
        raise ValueError(f"{text!r}: host {host!r} is not an IPv4 address (or localhost)") from None
    if loopback_only and not ip.is_loopback:
        raise ValueError(f"{text!r}: {host} is not a loopback address; this link binds 127.0.0.1 and sends only there")
    return host, p


def bound_udp_socket(host: str = DEFAULT_HOST) -> socket.socket:
    """A UDP socket bound now to a free port of ``host``, for a launcher to hand to a child (``pass_fds``).

    Choosing a free port, closing it and telling the child to bind it left a window in which any local process
    could take the port (docs/reliability.md, "The bind race"); a socket bound here and inherited has none.
    """
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((host, 0))
    sock.set_inheritable(True)
    return sock


def adopt_bound_socket(fd: int, bind: Address) -> socket.socket:
    """The inherited descriptor ``fd`` as a socket, if it is a UDP socket bound to ``bind`` (port 0: any)."""
    try:
        sock = socket.socket(fileno=fd)
    except OSError as exc:
        raise LinkError(exc.errno, f"--bind-fd {fd}: not an open socket ({exc.strerror})") from None
    try:
        name = sock.getsockname()
    except OSError as exc:
        sock.close()
        raise LinkError(exc.errno, f"--bind-fd {fd}: {exc.strerror}") from None
    if (
        sock.family != socket.AF_INET
        or sock.type != socket.SOCK_DGRAM
        or name[0] != bind[0]
        or (bind[1] and name[1] != bind[1])
    ):
        sock.close()
        raise LinkError(0, f"--bind-fd {fd}: not a UDP socket bound to {bind[0]}:{bind[1] or 'any'} ({name})")
    return sock


class UdpLink:
    """A bound UDP socket that speaks MAVLink 2."""

    def __init__(
        self,
        bind: Address,
        sysid: int,
        compid: int,
        tlog: BinaryIO | None = None,
        *,
        bound_fd: int | None = None,
    ) -> None:
        """``bound_fd``: a UDP socket already bound to ``bind`` (a launcher's, inherited), used as it is."""
        if bound_fd is not None:
            self.sock = adopt_bound_socket(bound_fd, bind)
        else:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                self.sock.bind(bind)
            except OSError as exc:
                self.sock.close()
                raise LinkError(exc.errno, f"cannot bind UDP {bind[0]}:{bind[1]}: {exc.strerror}") from None
        self.address: Address = self.sock.getsockname()
        self._wait_s = -1.0
        self.set_wait_timeout(0.05)
        self._mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._mav.robust_parsing = False
        self._decoder = mavlink.MAVLink(None)
        self.stats = LinkStats()
        self._tlog = tlog
        self.tlog_time_us = 0

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> UdpLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def pack(self, msg: mavlink.MAVLink_message) -> bytes:
        frame: bytes = msg.pack(self._mav)
        return frame

    def send_bytes(self, data: bytes, addresses: list[Address] | tuple[Address, ...]) -> None:
        for addr in addresses:
            try:
                self.sock.sendto(data, addr)
                self.stats.sent += 1
            except OSError as exc:
                # A peer not (yet) listening, or a full buffer: UDP is lossy, the protocol retries.
                if exc.errno not in (errno.ECONNREFUSED, errno.EAGAIN, errno.ENOBUFS, errno.EHOSTUNREACH):
                    raise
                self.stats.send_errors += 1
        if self._tlog is not None:
            self._tlog.write(self.tlog_time_us.to_bytes(8, "big") + data)

    def send(self, msg: mavlink.MAVLink_message, *addresses: Address) -> bytes:
        data: bytes = msg.pack(self._mav)
        self.send_bytes(data, addresses)
        return data

    def set_wait_timeout(self, timeout_s: float) -> None:
        """How long :meth:`recv_raw` with ``wait=True`` blocks (kernel SO_RCVTIMEO: one syscall a wait)."""
        if timeout_s != self._wait_s:
            sec = int(timeout_s)
            usec = max(int((timeout_s - sec) * 1e6), 1 if sec == 0 else 0)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO, struct_pack("ll", sec, usec))
            self._wait_s = timeout_s

    def recv_raw(self, wait: bool = False) -> tuple[bytes, Address] | None:
        """The next datagram, unvalidated; None when none arrived (within the wait timeout)."""
        while True:
            try:
                if wait:
                    return self.sock.recvfrom(4096)
                return self.sock.recvfrom(4096, socket.MSG_DONTWAIT)
            except (BlockingIOError, InterruptedError, TimeoutError):
                return None
            except ConnectionRefusedError:
                continue  # ICMP from an earlier send to a peer not yet up

    def recv_raw_spin(self, spin_s: float) -> tuple[bytes, Address] | None:
        """Poll without blocking for up to ``spin_s``, then block up to the wait timeout.

        In lockstep the answer usually comes within ~0.1 ms; spinning that
        long avoids the scheduler's wake-up latency of a blocking receive.
        """
        if spin_s > 0.0:
            recvfrom, flag, clock = self.sock.recvfrom, socket.MSG_DONTWAIT, perf_counter
            end = clock() + spin_s
            while True:
                try:
                    return recvfrom(4096, flag)
                except (BlockingIOError, InterruptedError):
                    if clock() >= end:
                        break
                    sched_yield()  # a busy machine: let the peer have this core
                except ConnectionRefusedError:
                    pass
        return self.recv_raw(wait=True)

    def record(self, data: bytes) -> None:
        """Log a received, validated packet to the tlog (if any)."""
        self.stats.received += 1
        if self._tlog is not None:
            self._tlog.write(self.tlog_time_us.to_bytes(8, "big") + data)

    def recv(self, wait: bool = False) -> tuple[mavlink.MAVLink_message, Address] | None:
        """The next valid message, decoded by pymavlink; None if none is waiting.

        Invalid datagrams are counted and skipped.
        """
        while True:
            got = self.recv_raw(wait)
            if got is None:
                return None
            data, addr = got
            msg = self.decode(data)
            if msg is None:
                self.stats.malformed += 1
                continue
            self.record(data)
            return msg, addr

    def decode(self, data: bytes) -> mavlink.MAVLink_message | None:
        """Exactly one MAVLink 2 packet, or None."""
        if len(data) < 12 or data[0] != mavlink.PROTOCOL_MARKER_V2:
            return None
        payload_len = data[1]
        signed = data[2] & mavlink.MAVLINK_IFLAG_SIGNED
        if len(data) != 12 + payload_len + (13 if signed else 0):
            return None
        try:
            return self._decoder.decode(bytearray(data))
        except (mavlink.MAVError, struct_error, IndexError, ValueError, TypeError, KeyError):
            return None

    def count_unexpected(self) -> None:
        self.stats.unexpected += 1
