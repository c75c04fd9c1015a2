"""MAVLink FTP, read-only: the component metadata files, and a refusal at once for everything else.

The FTP microservice (mavlink.io "File Transfer Protocol"): each
FILE_TRANSFER_PROTOCOL payload is a 12-byte header (seq u16, session u8,
opcode u8, size u8, req_opcode u8, burst_complete u8, padding u8, offset u32)
and up to 239 data bytes; every request is answered with ACK (128) or NAK
(129, the error in the first data byte), its seq one more than the request's.

Served, over the files it is given (path -> bytes; :mod:`mavlink_bridge.component_metadata`
for the PX4 dialect, none for ArduPilot's): OpenFileRO (4), ReadFile (5),
BurstReadFile (15, up to :data:`BURST_PACKETS` packets a request, the last
with ``burst_complete``), CalcFileCRC32 (14), ListDirectory (3),
TerminateSession (1) and ResetSessions (2).  A path may come with or without
its leading ``/``.  A path that is not there gets FileNotFound (10); the
writing commands (CreateFile, WriteFile, RemoveFile, CreateDirectory,
RemoveDirectory, OpenFileWO, TruncateFile, Rename) FileProtected (9); anything
else UnknownCommand (7).  Without an answer clients wait for a time-out
before falling back (MAVProxy's parameter download tries
``@PARAM/param.pck`` first).
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable
from typing import TYPE_CHECKING

from mavlink_bridge import mavlink

if TYPE_CHECKING:
    from mavlink_bridge.gcs_link import Peer

M = mavlink

FTP_ACK, FTP_NAK = 128, 129
OP_TERMINATE, OP_RESET, OP_LIST, OP_OPEN_RO, OP_READ, OP_CRC32, OP_BURST = 1, 2, 3, 4, 5, 14, 15
WRITING_OPS = (6, 7, 8, 9, 10, 11, 12, 13)
ERR_FAIL, ERR_INVALID_SESSION, ERR_NO_SESSIONS, ERR_EOF = 1, 4, 5, 6
ERR_UNKNOWN_COMMAND, ERR_FILE_PROTECTED, ERR_FILE_NOT_FOUND = 7, 9, 10
HEADER = struct.Struct("<HBBBBBBI")
MAX_DATA = 239
MAX_SESSIONS = 4
#: Packets one BurstReadFile request is answered with at most (the client asks again from where it got).
BURST_PACKETS = 32
Reply = Callable[..., mavlink.MAVLink_message]


class FtpService:
    def __init__(self, files: dict[str, bytes] | None = None) -> None:
        self.files = {p.lstrip("/"): data for p, data in (files or {}).items()}
        self._sessions: dict[int, str] = {}
        self._last: tuple[tuple[int, int, int], list[mavlink.MAVLink_message]] | None = None
        """The last request (seq, opcode, session) and its replies: a retry of it gets them again (PX4's
        MavlinkFTP resends its last reply for a repeated sequence number) instead of a second open."""

    def _path(self, data: bytes) -> str:
        return data.split(b"\0", 1)[0].decode("utf-8", errors="replace").lstrip("/")

    def handle(self, msg: mavlink.MAVLink_message, peer: Peer) -> list[mavlink.MAVLink_message]:
        """The replies to one FILE_TRANSFER_PROTOCOL request (none for a reply or a runt)."""
        payload = bytes(msg.payload)
        if len(payload) < HEADER.size:
            return []
        seq, session, opcode, *_ = HEADER.unpack_from(payload, 0)
        if opcode >= FTP_ACK:
            return []  # a reply, not a request
        key = (seq, opcode, session)
        if self._last is not None and self._last[0] == key:
            return self._last[1]
        replies = self._serve(payload, peer)
        self._last = (key, replies)
        return replies

    def _serve(self, payload: bytes, peer: Peer) -> list[mavlink.MAVLink_message]:
        seq, session, opcode, size, _, _, _, offset = HEADER.unpack_from(payload, 0)
        data = payload[HEADER.size : HEADER.size + min(size, MAX_DATA)]

        def reply(
            ok: bool, body: bytes = b"", at: int = 0, sess: int = session, burst_done: int = 0, n: int = 1
        ) -> mavlink.MAVLink_message:
            out = bytearray(251)
            code = FTP_ACK if ok else FTP_NAK
            HEADER.pack_into(out, 0, (seq + n) & 0xFFFF, sess, code, len(body), opcode, burst_done, 0, at)
            out[HEADER.size : HEADER.size + len(body)] = body
            return M.MAVLink_file_transfer_protocol_message(0, peer.sysid, peer.compid, list(out))

        def nak(err: int) -> list[mavlink.MAVLink_message]:
            return [reply(False, bytes([err]))]

        if opcode == OP_TERMINATE:
            self._sessions.pop(session, None)
            return [reply(True)]
        if opcode == OP_RESET:
            self._sessions.clear()
            return [reply(True)]
        if opcode in (OP_OPEN_RO, OP_CRC32):
            return self._open(opcode, self._path(data), reply)
        if opcode in (OP_READ, OP_BURST):
            return self._read(opcode, session, offset, size, reply)
        if opcode == OP_LIST:
            return self._list(self._path(data), offset, reply)
        if opcode in WRITING_OPS:
            return nak(ERR_FILE_PROTECTED)
        return nak(ERR_UNKNOWN_COMMAND)

    def _open(self, opcode: int, path: str, reply: Reply) -> list[mavlink.MAVLink_message]:
        """OpenFileRO (a session on ``path``, its size) or CalcFileCRC32 (its CRC-32)."""
        if path not in self.files:
            return [reply(False, bytes([ERR_FILE_NOT_FOUND]))]
        content = self.files[path]
        if opcode == OP_CRC32:
            return [reply(True, struct.pack("<I", zlib.crc32(content)))]
        if len(self._sessions) >= MAX_SESSIONS:
            return [reply(False, bytes([ERR_NO_SESSIONS]))]
        sess = next(i for i in range(256) if i not in self._sessions)
        self._sessions[sess] = path
        return [reply(True, struct.pack("<I", len(content)), sess=sess)]

    def _read(self, opcode: int, session: int, offset: int, size: int, reply: Reply) -> list[mavlink.MAVLink_message]:
        """ReadFile (one packet from ``offset``) or BurstReadFile (up to :data:`BURST_PACKETS`) of a session."""
        if session not in self._sessions:
            return [reply(False, bytes([ERR_INVALID_SESSION]))]
        content = self.files[self._sessions[session]]
        if offset >= len(content):
            return [reply(False, bytes([ERR_EOF]))]
        if opcode == OP_READ:
            return [reply(True, content[offset : offset + min(size or MAX_DATA, MAX_DATA)], at=offset)]
        out = []
        for k in range(BURST_PACKETS):
            at = offset + k * MAX_DATA
            chunk = content[at : at + MAX_DATA]
            last = at + MAX_DATA >= len(content) or k == BURST_PACKETS - 1
            out.append(reply(True, chunk, at=at, burst_done=int(last), n=k + 1))
            if last:
                break
        return out

    def _list(self, directory: str, offset: int, reply: Reply) -> list[mavlink.MAVLink_message]:
        """ListDirectory: entries ``F<name>\\t<size>`` and ``D<name>`` NUL-separated, from entry ``offset``."""
        prefix = directory.rstrip("/") + "/" if directory.strip("/") else ""
        entries: dict[str, str] = {}
        for path, content in self.files.items():
            if not path.startswith(prefix):
                continue
            rest = path[len(prefix) :]
            head, sep, _ = rest.partition("/")
            entries[head] = f"D{head}" if sep else f"F{head}\t{len(content)}"
        names = sorted(entries)
        if not names and prefix:
            return [reply(False, bytes([ERR_FILE_NOT_FOUND]))]
        if offset >= len(names):
            return [reply(False, bytes([ERR_EOF]))]
        body = b""
        for name in names[offset:]:
            item = entries[name].encode() + b"\0"
            if len(body) + len(item) > MAX_DATA:
                break
            body += item
        return [reply(True, body, at=offset)]
