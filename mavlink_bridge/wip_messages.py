"""Messages the vehicle sends that pymavlink's dialects lack, framed by pymavlink's own packer.

PROTOCOL_VERSION (id 300) is in mavlink's ``minimal.xml`` (marked work in
progress) but not in pymavlink 2.4.50's generated dialects.  QGroundControl
asks for it with MAV_CMD_REQUEST_MESSAGE(300) on connect and treats any
refusal as a MAVLink 1 vehicle (``_mavlinkProtocolRequestMaxProtoVersion =
100``, QGC ``InitialConnectStateMachine``), so the vehicle answers it.  The
payload is ``<HHH8s8s`` (22 bytes: version, min_version, max_version,
spec_version_hash, library_version_hash), CRC extra 217; PX4 sends version
200, min 100, max 200 (``Mavlink::send_protocol_version``).  It always goes
out as a MAVLink 2 frame, signed when the link signs, like every other
message, through :meth:`MAVLink_message._pack`.
"""

from __future__ import annotations

import struct

from mavlink_bridge import mavlink

PROTOCOL_VERSION_ID = 300
PROTOCOL_VERSION_CRC_EXTRA = 217
PROTOCOL_VERSION_FORMAT = struct.Struct("<HHH8s8s")


class ProtocolVersionMessage(mavlink.MAVLink_message):
    """PROTOCOL_VERSION as PX4 fills it: MAVLink 2 now, 1 to 2 supported, hashes unknown (zero)."""

    id = PROTOCOL_VERSION_ID
    msgname = "PROTOCOL_VERSION"
    fieldnames = ["version", "min_version", "max_version", "spec_version_hash", "library_version_hash"]
    crc_extra = PROTOCOL_VERSION_CRC_EXTRA

    def __init__(
        self,
        version: int = 200,
        min_version: int = 100,
        max_version: int = 200,
        spec_version_hash: bytes = bytes(8),
        library_version_hash: bytes = bytes(8),
    ) -> None:
        super().__init__(PROTOCOL_VERSION_ID, self.msgname)
        self._fieldnames = list(self.fieldnames)
        self.version, self.min_version, self.max_version = version, min_version, max_version
        self.spec_version_hash, self.library_version_hash = spec_version_hash, library_version_hash

    def pack(self, mav: mavlink.MAVLink, force_mavlink1: bool = False) -> bytes:
        payload = PROTOCOL_VERSION_FORMAT.pack(
            self.version, self.min_version, self.max_version, self.spec_version_hash, self.library_version_hash
        )
        frame: bytes = self._pack(mav, PROTOCOL_VERSION_CRC_EXTRA, payload, force_mavlink1=False)  # MAVLink 2 only
        return frame


#: COMPONENT_METADATA (397, development.xml) and COMPONENT_INFORMATION (395, common.xml, deprecated): not in
#: pymavlink's common dialect.  CRC extras from their XML definitions (182 and 0, as mavlink's generated C headers).
COMPONENT_METADATA_ID = 397
COMPONENT_METADATA_CRC_EXTRA = 182
COMPONENT_INFORMATION_ID = 395
COMPONENT_INFORMATION_CRC_EXTRA = 0
CRC_EXTRAS = {
    PROTOCOL_VERSION_ID: PROTOCOL_VERSION_CRC_EXTRA,
    COMPONENT_METADATA_ID: COMPONENT_METADATA_CRC_EXTRA,
    COMPONENT_INFORMATION_ID: COMPONENT_INFORMATION_CRC_EXTRA,
}


class ComponentMetadataMessage(mavlink.MAVLink_message):
    """COMPONENT_METADATA: where the general metadata file is (an ``mftp://`` URI) and its CRC-32."""

    id = COMPONENT_METADATA_ID
    msgname = "COMPONENT_METADATA"
    fieldnames = ["time_boot_ms", "file_crc", "uri"]
    crc_extra = COMPONENT_METADATA_CRC_EXTRA

    def __init__(self, time_boot_ms: int, file_crc: int, uri: str) -> None:
        super().__init__(COMPONENT_METADATA_ID, self.msgname)
        self._fieldnames = list(self.fieldnames)
        self.time_boot_ms, self.file_crc, self.uri = time_boot_ms, file_crc, uri

    def pack(self, mav: mavlink.MAVLink, force_mavlink1: bool = False) -> bytes:
        payload = struct.pack("<II100s", self.time_boot_ms, self.file_crc, self.uri.encode("ascii"))
        frame: bytes = self._pack(mav, COMPONENT_METADATA_CRC_EXTRA, payload, force_mavlink1=False)
        return frame


class ComponentInformationMessage(mavlink.MAVLink_message):
    """COMPONENT_INFORMATION (deprecated for COMPONENT_METADATA): the general metadata URI, no peripherals."""

    id = COMPONENT_INFORMATION_ID
    msgname = "COMPONENT_INFORMATION"
    fieldnames = ["time_boot_ms", "general_metadata_file_crc", "general_metadata_uri"]
    crc_extra = COMPONENT_INFORMATION_CRC_EXTRA

    def __init__(self, time_boot_ms: int, file_crc: int, uri: str) -> None:
        super().__init__(COMPONENT_INFORMATION_ID, self.msgname)
        self._fieldnames = list(self.fieldnames)
        self.time_boot_ms, self.general_metadata_file_crc, self.general_metadata_uri = time_boot_ms, file_crc, uri

    def pack(self, mav: mavlink.MAVLink, force_mavlink1: bool = False) -> bytes:
        uri = self.general_metadata_uri.encode("ascii")
        payload = struct.pack("<III100s100s", self.time_boot_ms, self.general_metadata_file_crc, 0, uri, b"")
        frame: bytes = self._pack(mav, COMPONENT_INFORMATION_CRC_EXTRA, payload, force_mavlink1=False)
        return frame


def x25(data: bytes, crc: int = 0xFFFF) -> int:
    """The MAVLink checksum (CRC-16/MCRF4XX), written out: an independent check of the frames.

    >>> hex(x25(b"123456789"))
    '0x6f91'
    """
    for b in data:
        t = b ^ (crc & 0xFF)
        t = (t ^ (t << 4)) & 0xFF
        crc = ((crc >> 8) ^ (t << 8) ^ (t << 3) ^ (t >> 4)) & 0xFFFF
    return crc


def parse_v2_frames(data: bytes) -> list[tuple[int, int, int, bytes]]:
    """(msgid, sysid, compid, payload zero-filled to 255 bytes) of each checksum-valid MAVLink 2 frame in ``data``.

    CRC extras are known for the messages of :data:`CRC_EXTRAS` only; other frames are skipped.  For tests and
    tools that must read a message pymavlink cannot decode.
    """
    out = []
    i = 0
    while i + 12 <= len(data):
        if data[i] != 0xFD:
            i += 1
            continue
        n, incompat = data[i + 1], data[i + 2]
        end = i + 10 + n + 2 + (13 if incompat & 1 else 0)
        if end > len(data):
            break
        msgid = int.from_bytes(data[i + 7 : i + 10], "little")
        body = data[i + 1 : i + 10 + n]
        if msgid in CRC_EXTRAS:
            crc = int.from_bytes(data[i + 10 + n : i + 12 + n], "little")
            if x25(body + bytes([CRC_EXTRAS[msgid]])) == crc:
                out.append((msgid, data[i + 5], data[i + 6], data[i + 10 : i + 10 + n].ljust(255, b"\0")))
        i = end
    return out
