"""MAVLink 2 message signing for the vehicle's links: the key file, the rule for unsigned messages, the check.

Signing timestamps are in 10 microsecond units since :data:`SIGNING_EPOCH_S`
(the MAVLink 2 signing epoch, 2015-01-01) and need a wall clock, which the
caller passes in.

Incoming signatures are checked by :class:`SignatureChecker` (a pymavlink
``MAVLink`` whose ``check_signature`` is replaced), as the signing guide
says (https://mavlink.io/en/guide/message_signing.html, "Accepting signed
packets"): the signature is compared first, and only a correctly signed
message may advance its stream's timestamp (pymavlink 2.4.50 stores the
timestamp before it compares the signature, so a forged frame with a
timestamp far ahead would block the real sender).  The stream table, keyed
by (link id, system id, component id), is shared by every link of the
vehicle (:func:`share_replay_state`): a message replayed on another link is
as old there as where it was captured.
"""

from __future__ import annotations

import hashlib
import struct
from pathlib import Path
from typing import Any

from mavlink_bridge import mavlink

M = mavlink
SIGNING_EPOCH_S = 1420070400.0  # 2015-01-01, the MAVLink 2 signing epoch


class SigningKeyError(ValueError):
    """A signing key file is missing or not a key."""


def load_signing_key(path: str | Path) -> bytes:
    """A 32-byte key from a file holding 64 hex digits (or 32 raw bytes)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"{p}: cannot read signing key: {exc}") from None
    text = data.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    if len(data) == 32:
        return data
    raise SigningKeyError(f"{p}: expected 64 hexadecimal digits or 32 raw bytes, got {len(data)} bytes")


def vehicle_key(key: bytes, sysid: int) -> bytes:
    """The signing key of vehicle ``sysid`` in a fleet keyed with ``key``: SHA-256(key, "dscquad vehicle", sysid).

    ``dscquad fly --count N --signing-key FILE`` gives each vehicle its own (unless ``--shared-signing-key``),
    so that a message signed by one vehicle or for it is worth nothing to another (a relayed HEARTBEAT of
    vehicle A no longer passes for vehicle B, nor an ARM for B for one for A).
    """
    if not 1 <= sysid <= 255:
        raise ValueError(f"sysid = {sysid!r}: expected 1..255")
    return hashlib.sha256(key + b"dscquad vehicle" + bytes([sysid])).digest()


def refuse_unsigned(mav: mavlink.MAVLink, msg_id: int) -> bool:
    """With signing on, only RADIO_STATUS may come unsigned (the MAVLink signing guide)."""
    return bool(msg_id == M.MAVLINK_MSG_ID_RADIO_STATUS)


#: A new stream's first timestamp may be this far behind ours (10 us units: one minute), the signing guide's rule.
NEW_STREAM_WINDOW = 6_000_000
_TIMESTAMP = struct.Struct("<IH")


class _SignatureFirst:
    """Mixed into a dialect's parser: the signature is checked before any replay state changes."""

    signing: Any

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        signing = self.signing
        key = signing.secret_key
        if key is None:
            return False
        if hashlib.sha256(key + bytes(msgbuf[:-6])).digest()[:6] != bytes(msgbuf[-6:]):
            return False
        low, high = _TIMESTAMP.unpack_from(msgbuf, len(msgbuf) - 12)
        timestamp = low + (high << 32)
        stream = (msgbuf[-13], srcSystem, srcComponent)
        last = signing.stream_timestamps.get(stream)
        if last is not None:
            if timestamp <= last:  # as old as (or older than) one already accepted: a replay
                return False
        elif timestamp + NEW_STREAM_WINDOW < signing.timestamp:
            return False  # a new stream more than a minute behind us
        signing.stream_timestamps[stream] = timestamp
        if timestamp > signing.timestamp:
            signing.timestamp = timestamp
        return True


_CHECKERS: dict[str, type[Any]] = {}


def signature_checker(module: Any) -> type[Any]:
    """The parser class of a pymavlink dialect module (common, ardupilotmega) that checks signatures first."""
    cls = _CHECKERS.get(module.__name__)
    if cls is None:
        cls = type("SignatureChecker", (_SignatureFirst, module.MAVLink), {})
        _CHECKERS[module.__name__] = cls
    return cls


SignatureChecker = signature_checker(mavlink)
"""The common dialect's parser that checks signatures first."""


def share_replay_state(links: list[mavlink.MAVLink]) -> None:
    """Give every link the same stream table: replay state per (link id, system, component) for the vehicle."""
    if links:
        table = links[0].signing.stream_timestamps
        for mav in links[1:]:
            mav.signing.stream_timestamps = table
