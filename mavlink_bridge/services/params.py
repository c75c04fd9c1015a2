"""The parameter protocol: PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET -> PARAM_VALUE / PARAM_ERROR.

The parameters are the dialect's table (:class:`mavlink_bridge.dialect.ParamTable`):
the vehicle's parameters under the dialect's names and units, and the
dialect's read-only constants.  Integer parameters travel with their own
MAV_PARAM_TYPE (PX4: INT32, bytewise; ArduPilot: INT8/16/32, C-cast).

* PARAM_REQUEST_LIST: every parameter; PX4 first sends ``_HASH_CHECK``
  (param_type UINT32, index -1, the CRC-32 of the whole list as PX4 computes
  it) so that QGroundControl can load its cache instead.
* PARAM_SET: ``param_value`` is read as the message's own ``param_type``
  says (an INT32 set to a bytewise dialect carries the integer's bytes).
  Accepted: PARAM_VALUE with the new value on every link, as PX4 does.
  Refused (out of range, not a whole number, read-only, a type that is not a
  number): PARAM_ERROR (id 345) to the sender with MAV_PARAM_ERROR
  VALUE_OUT_OF_RANGE or READ_ONLY, then PARAM_VALUE with the unchanged value,
  and one STATUSTEXT that says why.  ``_HASH_CHECK`` set by QGroundControl
  (it loaded its cache) is taken silently, as PX4 takes it.
* An unknown name or index: PARAM_ERROR DOES_NOT_EXIST (PX4's current reply).
"""

from __future__ import annotations

import struct
from typing import TYPE_CHECKING

from autopilot.vehicle.param_registry import ParamRangeError, UnknownParamError
from mavlink_bridge import mavlink
from mavlink_bridge.dialect import ParamTable, ReadOnlyParamError, decode_value, encode_raw, param_value_bytes

if TYPE_CHECKING:
    from mavlink_bridge.endpoint import Endpoint
    from mavlink_bridge.gcs_link import Link, Peer

M = mavlink
HASH_CHECK = "_HASH_CHECK"


def _name(raw: bytes | str) -> str:
    if isinstance(raw, bytes):
        raw = raw.split(b"\x00", 1)[0].decode("ascii", errors="replace")
    return raw.split("\x00", 1)[0]


class ParamValueMessage(mavlink.MAVLink_param_value_message):
    """PARAM_VALUE whose value goes out as the 4 bytes given: a bytewise integer is never read as a float
    on the way (pymavlink would quiet a signalling-NaN bit pattern)."""

    def __init__(self, name: str, raw4: bytes, param_type: int, count: int, index: int) -> None:
        super().__init__(name.encode("ascii"), struct.unpack("<f", raw4)[0], param_type, count, index)
        self._raw4 = raw4
        self._id = name.encode("ascii")

    def pack(self, mav: mavlink.MAVLink, force_mavlink1: bool = False) -> bytes:
        rest = struct.pack("<HH16sB", self.param_count, self.param_index, self._id, self.param_type)
        packed: bytes = self._pack(mav, self.crc_extra, self._raw4 + rest, force_mavlink1)
        return packed


class ParamService:
    def __init__(self, ep: Endpoint) -> None:
        self.ep = ep

    @property
    def table(self) -> ParamTable:
        return self.ep.dialect.table

    def value_message(self, index: int) -> mavlink.MAVLink_message:
        t = self.table
        row = t.row(index)
        raw = encode_raw(t.value(index), row.param_type, self.ep.dialect.param_encoding)
        return ParamValueMessage(row.name, raw, row.param_type, len(t), index)

    def hash_message(self) -> mavlink.MAVLink_message:
        h = self.table.hash_check(self.ep.dialect.param_encoding)
        return ParamValueMessage(HASH_CHECK, struct.pack("<I", h), M.MAV_PARAM_TYPE_UINT32, len(self.table), 65535)

    def _error(self, link: Link, peer: Peer, name: str, index: int, error: int) -> None:
        link.send(M.MAVLink_param_error_message(peer.sysid, peer.compid, name.encode("ascii"), index, error), peer)

    def handle(self, link: Link, peer: Peer, msg: mavlink.MAVLink_message) -> None:
        t = msg.get_type()
        if t == "PARAM_REQUEST_LIST":
            if self.ep.dialect.param_hash:
                link.send(self.hash_message(), peer)
            for i in range(len(self.table)):
                link.send(self.value_message(i), peer)
        elif t == "PARAM_REQUEST_READ":
            name = _name(msg.param_id)
            if msg.param_index < 0 and name == HASH_CHECK and self.ep.dialect.param_hash:
                link.send(self.hash_message(), peer)
                return
            try:
                index = msg.param_index if msg.param_index >= 0 else self.table.index(name)
                self.table.row(index)
            except UnknownParamError:
                self.ep.stats.unknown_params += 1
                self._error(link, peer, name, msg.param_index, M.MAV_PARAM_ERROR_DOES_NOT_EXIST)
                return
            link.send(self.value_message(index), peer)
        elif t == "PARAM_SET":
            self._set(link, peer, msg)

    def _set(self, link: Link, peer: Peer, msg: mavlink.MAVLink_message) -> None:
        name = _name(msg.param_id)
        if name == HASH_CHECK and self.ep.dialect.param_hash:
            return  # QGroundControl loaded its cache: nothing to stream, nothing to echo (as PX4)
        try:
            index = self.table.index(name)
        except UnknownParamError:
            self.ep.stats.unknown_params += 1
            self._error(link, peer, name, -1, M.MAV_PARAM_ERROR_DOES_NOT_EXIST)
            self.ep.statustext(M.MAV_SEVERITY_WARNING, f"Param {name} does not exist")
            return
        try:
            value = decode_value(param_value_bytes(msg), msg.param_type, self.ep.dialect.param_encoding)
            self.table.set(index, value)
        except ParamRangeError as exc:
            self.ep.stats.params_refused += 1
            code = M.MAV_PARAM_ERROR_READ_ONLY if isinstance(exc, ReadOnlyParamError) else None
            self._error(link, peer, name, -1, code if code is not None else M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE)
            link.send(self.value_message(index), peer)
            self.ep.statustext(M.MAV_SEVERITY_WARNING, f"Param refused: {exc}")
            return
        self.ep.broadcast(self.value_message(index))
