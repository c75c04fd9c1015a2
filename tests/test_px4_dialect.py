"""The PX4 dialect as QGroundControl and MAVSDK meet it on connect: system id, PROTOCOL_VERSION,
AUTOPILOT_VERSION, the parameters they read, ``_HASH_CHECK``, parameter types and refused sets.

Spoken to by a bare socket and pymavlink's codec (PROTOCOL_VERSION, which
pymavlink lacks, is checked with an independent frame parser).
"""

from __future__ import annotations

import socket
import struct
import time
from typing import Any

import pytest
from vehicle_helpers import live_vehicle

from mavlink_bridge import mavlink as M
from mavlink_bridge.wip_messages import PROTOCOL_VERSION_ID, parse_v2_frames


class RawGcs:
    """A ground station on its own socket that talks to the vehicle's ground-station link and reads replies."""

    def __init__(self, vehicle_addr: tuple[str, int], sysid: int = 255, compid: int = 190) -> None:
        self.addr = vehicle_addr
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.mav = M.MAVLink(None, sysid, compid)
        self.parser = M.MAVLink(None, sysid, compid)
        self.parser.robust_parsing = True

    def close(self) -> None:
        self.sock.close()

    def send(self, msg: Any) -> None:
        self.sock.sendto(msg.pack(self.mav), self.addr)
        self.mav.seq = (self.mav.seq + 1) % 256

    def command(self, cmd: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.send(M.MAVLink_command_long_message(1, 1, cmd, 0, *p))

    def datagrams(self, seconds: float, until: Any = None) -> list[bytes]:
        out: list[bytes] = []
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            try:
                data, _ = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            out.append(data)
            if until is not None and until(out):
                break
        return out

    def exchange(self, done: Any, timeout_s: float = 10.0, then_s: float = 0.3) -> list[bytes]:
        """Datagrams until their messages satisfy ``done`` (bounded by ``timeout_s``), then ``then_s`` more (what
        trails the answers: a warning would): a fixed window could end before a loaded vehicle answered."""
        msgs: list[Any] = []

        def until(out: list[bytes]) -> bool:  # each datagram parsed once, as it comes
            msgs.extend(self.messages(out[-1:]))
            return bool(done(msgs))

        return self.datagrams(timeout_s, until) + self.datagrams(then_s)

    def messages(self, datagrams: list[bytes]) -> list[Any]:
        out = []
        for d in datagrams:
            for m in self.parser.parse_buffer(d) or []:
                if not isinstance(m, (M.MAVLink_bad_data, M.MAVLink_unknown)):
                    out.append(m)
        return out


@pytest.fixture()
def raw():
    with live_vehicle(speed=2.0) as loop:
        gcs = RawGcs(loop.endpoint.addresses()["gcs"])
        try:
            gcs.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
            yield loop, gcs
        finally:
            gcs.close()


def _of(msgs: list[Any], type_: str) -> list[Any]:
    return [m for m in msgs if m.get_type() == type_]


def _acks(gcs: RawGcs, data: list[bytes], command: int) -> list[Any]:
    return [m for m in gcs.messages(data) if m.get_type() == "COMMAND_ACK" and m.command == command]


# -- system id --------------------------------------------------------------------------------------
@pytest.mark.parametrize(("instance", "sysid", "expected"), [(0, None, 1), (2, None, 3), (2, 42, 42)])
def test_system_id_is_instance_plus_one_unless_given(instance: int, sysid: int | None, expected: int) -> None:
    kw: dict[str, Any] = {"instance": instance} | ({"sysid": sysid} if sysid is not None else {})
    with live_vehicle(speed=2.0, **kw) as loop:
        gcs = RawGcs(loop.endpoint.addresses()["gcs"])
        try:
            gcs.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
            gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HEARTBEAT)
            data = gcs.datagrams(3, lambda d: any(m.get_type() == "HEARTBEAT" for m in gcs.messages(d)))
            hb = next(m for m in gcs.messages(data) if m.get_type() == "HEARTBEAT")
            assert hb.get_srcSystem() == expected
            gcs.send(M.MAVLink_param_request_read_message(expected, 1, b"MAV_SYS_ID", -1))
            data = gcs.datagrams(3, lambda d: any(m.get_type() == "PARAM_VALUE" for m in gcs.messages(d)))
            pv = next(m for m in gcs.messages(data) if m.get_type() == "PARAM_VALUE")
            assert pv.param_type == M.MAV_PARAM_TYPE_INT32
            assert struct.unpack("<i", pv.get_msgbuf()[10:14])[0] == expected
        finally:
            gcs.close()


# -- PROTOCOL_VERSION ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "request_args",
    [(M.MAV_CMD_REQUEST_MESSAGE, PROTOCOL_VERSION_ID), (M.MAV_CMD_REQUEST_PROTOCOL_VERSION, 1)],
    ids=["REQUEST_MESSAGE(300)", "REQUEST_PROTOCOL_VERSION"],
)
def test_protocol_version_is_answered_as_a_mavlink2_frame(raw, request_args: tuple[int, float]) -> None:
    loop, gcs = raw
    gcs.command(*request_args)
    data = gcs.datagrams(3, lambda d: any(parse_v2_frames(x) for x in d) and _acks(gcs, d, request_args[0]))
    assert _acks(gcs, data, request_args[0])[0].result == M.MAV_RESULT_ACCEPTED
    frames = [f for d in data for f in parse_v2_frames(d)]
    assert len(frames) == 1
    msgid, sysid, compid, payload = frames[0]
    assert (msgid, sysid, compid) == (300, 1, 1)
    version, lo, hi, _, _ = struct.unpack_from("<HHH8s8s", payload)
    assert (version, lo, hi) == (200, 100, 200)


# -- AUTOPILOT_VERSION --------------------------------------------------------------------------------
def test_autopilot_version_is_a_release_qgc_accepts(raw) -> None:
    loop, gcs = raw
    gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    data = gcs.datagrams(3, lambda d: any(m.get_type() == "AUTOPILOT_VERSION" for m in gcs.messages(d)))
    ver = next(m for m in gcs.messages(data) if m.get_type() == "AUTOPILOT_VERSION")
    v = ver.flight_sw_version
    major, minor, patch, kind = v >> 24, (v >> 16) & 0xFF, (v >> 8) & 0xFF, v & 0xFF
    assert (major, minor, patch) >= (1, 4, 1)  # QGC's PX4 plugin warns below 1.4.1
    assert (major, minor, patch) == (1, 15, 4) and kind == M.FIRMWARE_VERSION_TYPE_OFFICIAL
    caps = ver.capabilities
    for bit in (
        M.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
        M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
        M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
        M.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
    ):
        assert caps & bit
    assert not caps & M.MAV_PROTOCOL_CAPABILITY_FTP  # FTP serves the metadata only: MAVProxy must not try params
    assert not caps & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST


# -- connect-time requests for messages the vehicle never sends -------------------------------------
def test_requests_for_messages_never_sent_are_unsupported_at_once_without_warnings(raw) -> None:
    loop, gcs = raw
    asked = (266, 12901)  # LOGGING_DATA, OPEN_DRONE_ID_LOCATION: never sent (395, 397, 435: test_component_metadata)
    for msg_id in asked:
        gcs.command(M.MAV_CMD_REQUEST_MESSAGE, msg_id, 1)
    data = gcs.exchange(lambda ms: len(_of(ms, "COMMAND_ACK")) >= len(asked), then_s=0.5)
    acks = _acks(gcs, data, M.MAV_CMD_REQUEST_MESSAGE)
    assert [a.result for a in acks] == [M.MAV_RESULT_UNSUPPORTED] * len(asked)
    texts = [m.text for m in gcs.messages(data) if m.get_type() == "STATUSTEXT"]
    assert not [t for t in texts if "not available" in t or "message" in t.lower()]


# -- parameters -----------------------------------------------------------------------------------------
def _param_list(gcs: RawGcs, timeout_s: float = 5.0) -> list[Any]:
    gcs.send(M.MAVLink_param_request_list_message(1, 1))

    def done(d: list[bytes]) -> bool:
        pvs = [m for m in gcs.messages(d) if m.get_type() == "PARAM_VALUE"]
        return bool(pvs) and len(pvs) >= pvs[0].param_count + 1

    return [m for m in gcs.messages(gcs.datagrams(timeout_s, done)) if m.get_type() == "PARAM_VALUE"]


def _raw(pv: Any) -> bytes:
    return bytes(pv.get_msgbuf()[10:14])


def test_parameters_qgc_and_mavsdk_read_on_connect_are_there_with_px4_types(raw) -> None:
    loop, gcs = raw
    pvs = _param_list(gcs)
    first, rest = pvs[0], pvs[1:]
    assert first.param_id == "_HASH_CHECK" and first.param_type == M.MAV_PARAM_TYPE_UINT32
    assert len(rest) == first.param_count and sorted(p.param_index for p in rest) == list(range(len(rest)))
    by = {p.param_id: p for p in rest}
    ints = {name: struct.unpack("<i", _raw(p))[0] for name, p in by.items() if p.param_type == M.MAV_PARAM_TYPE_INT32}
    for name in ("SYS_AUTOSTART", "MAV_SYS_ID", "BAT1_N_CELLS", "COM_RC_IN_MODE", "CAL_ACC0_ID", "CAL_GYRO0_ID",
                 "CAL_MAG0_ID", "SYS_HITL", "NAV_DLL_ACT", "COM_DL_LOSS_T"):  # fmt: skip
        assert name in ints, f"{name} missing or not INT32"
    assert ints["MAV_SYS_ID"] == 1 and ints["NAV_DLL_ACT"] == 0 and ints["COM_DL_LOSS_T"] == 10
    assert ints["CAL_ACC0_ID"] != 0 and ints["CAL_GYRO0_ID"] != 0 and ints["CAL_MAG0_ID"] != 0
    assert by["MIS_TAKEOFF_ALT"].param_type == M.MAV_PARAM_TYPE_REAL32 and by["MIS_TAKEOFF_ALT"].param_value == 2.5
    assert "COM_DL_LOSS_EN" not in by and "SENS_GYRO_XOFF" not in by  # old QGC took these for a bad param version


def _qgc_crc32(data: bytes, state: int) -> int:
    """QGC::crc32 (QGC.cc): the reflected CRC-32 by table, no inversions, written out independently."""
    table = []
    for n in range(256):
        c = n
        for _ in range(8):
            c = (c >> 1) ^ 0xEDB88320 if c & 1 else c >> 1
        table.append(c)
    for b in data:
        state = table[(state ^ b) & 0xFF] ^ (state >> 8)
    return state


def test_hash_check_is_what_qgc_computes_over_the_list_and_setting_it_is_silent(raw) -> None:
    loop, gcs = raw
    pvs = _param_list(gcs)
    h = 0
    for pv in sorted(pvs[1:], key=lambda p: p.param_id):  # QGC's cache is a name-ordered map
        h = _qgc_crc32(pv.param_id.encode(), h)
        h = _qgc_crc32(_raw(pv), h)
    assert struct.unpack("<I", _raw(pvs[0]))[0] == h
    # A change changes the hash.
    loop_params = loop.vehicle.params
    gcs.send(M.MAVLink_param_set_message(1, 1, b"MIS_TAKEOFF_ALT", 3.0, M.MAV_PARAM_TYPE_REAL32))
    gcs.exchange(lambda ms: any(m.param_id == "MIS_TAKEOFF_ALT" for m in _of(ms, "PARAM_VALUE")), then_s=0.0)
    assert loop_params["MIS_TAKEOFF_ALT"] == 3.0
    assert struct.unpack("<I", _raw(_param_list(gcs)[0]))[0] != h
    # QGC, having loaded its cache, sets _HASH_CHECK: PX4 takes it without a reply.
    gcs.send(M.MAVLink_param_set_message(1, 1, b"_HASH_CHECK", 0.0, M.MAV_PARAM_TYPE_UINT32))
    data = gcs.datagrams(1.0)
    assert not [m for m in gcs.messages(data) if m.get_type() in ("PARAM_VALUE", "PARAM_ERROR")]


def _set(gcs: RawGcs, name: str, raw4: bytes, param_type: int) -> list[Any]:
    value = struct.unpack("<f", raw4)[0]
    gcs.send(M.MAVLink_param_set_message(1, 1, name.encode(), value, param_type))
    wanted = ("PARAM_VALUE", "PARAM_ERROR", "STATUSTEXT")

    def done(d: list[bytes]) -> bool:
        return any(m.get_type() == "PARAM_VALUE" and m.param_id == name for m in gcs.messages(d))

    data = gcs.datagrams(3, done) + gcs.datagrams(0.5)  # and whatever follows the echo
    return [m for m in gcs.messages(data) if m.get_type() in wanted]


@pytest.mark.parametrize(
    ("name", "raw4", "param_type", "expected"),
    [
        ("NAV_DLL_ACT", struct.pack("<i", 2), M.MAV_PARAM_TYPE_INT32, 2.0),  # bytewise, as MAVSDK sends it
        ("NAV_DLL_ACT", struct.pack("<f", 3.0), M.MAV_PARAM_TYPE_REAL32, 3.0),  # a float that is a whole number
        ("MIS_TAKEOFF_ALT", struct.pack("<i", 4), M.MAV_PARAM_TYPE_INT32, 4.0),
        ("MIS_TAKEOFF_ALT", struct.pack("<f", 3.25), M.MAV_PARAM_TYPE_REAL32, 3.25),
        ("COM_DL_LOSS_T", struct.pack("<h", 30).ljust(4, b"\0"), M.MAV_PARAM_TYPE_INT16, 30.0),
    ],
)
def test_param_set_value_is_read_as_its_param_type_says(
    raw, name: str, raw4: bytes, param_type: int, expected: float
) -> None:
    loop, gcs = raw
    replies = _set(gcs, name, raw4, param_type)
    assert not [m for m in replies if m.get_type() == "PARAM_ERROR"]
    assert loop.vehicle.params[name] == expected
    echo = next(m for m in replies if m.get_type() == "PARAM_VALUE")
    if echo.param_type == M.MAV_PARAM_TYPE_INT32:
        assert struct.unpack("<i", _raw(echo))[0] == expected
    else:
        assert echo.param_value == expected


@pytest.mark.parametrize(
    ("name", "raw4", "param_type", "error"),
    [
        ("DSC_X_LAM", struct.pack("<f", -3.0), M.MAV_PARAM_TYPE_REAL32, M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE),
        ("NAV_DLL_ACT", struct.pack("<i", 7), M.MAV_PARAM_TYPE_INT32, M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE),
        ("NAV_DLL_ACT", struct.pack("<f", 1.5), M.MAV_PARAM_TYPE_REAL32, M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE),
        ("SYS_AUTOSTART", struct.pack("<i", 4001), M.MAV_PARAM_TYPE_INT32, M.MAV_PARAM_ERROR_READ_ONLY),
    ],
)
def test_refused_param_set_is_a_param_error_then_the_unchanged_value(
    raw, name: str, raw4: bytes, param_type: int, error: int
) -> None:
    loop, gcs = raw
    before = loop.endpoint.dialect.table.value(loop.endpoint.dialect.table.index(name))
    replies = _set(gcs, name, raw4, param_type)
    kinds = [m.get_type() for m in replies]
    assert kinds.index("PARAM_ERROR") < kinds.index("PARAM_VALUE")  # the error first, then a resync
    err = next(m for m in replies if m.get_type() == "PARAM_ERROR")
    assert (err.param_id, err.error, err.target_system, err.target_component) == (name, error, 255, 190)
    assert loop.endpoint.dialect.table.value(loop.endpoint.dialect.table.index(name)) == before
    texts = [m.text for m in replies if m.get_type() == "STATUSTEXT"]
    assert sum("Param refused" in t for t in texts) == 1  # said once (it may run over two chunks)


def test_unknown_parameter_is_a_param_error(raw) -> None:
    loop, gcs = raw
    gcs.send(M.MAVLink_param_request_read_message(1, 1, b"NO_SUCH_PARAM", -1))
    data = gcs.datagrams(2, lambda d: any(m.get_type() == "PARAM_ERROR" for m in gcs.messages(d)))
    err = next(m for m in gcs.messages(data) if m.get_type() == "PARAM_ERROR")
    assert err.param_id == "NO_SUCH_PARAM" and err.error == M.MAV_PARAM_ERROR_DOES_NOT_EXIST


def test_qgc_connect_sequence_is_answered_at_once_without_warnings(raw) -> None:
    """QGC's InitialConnectStateMachine: AUTOPILOT_VERSION, PROTOCOL_VERSION, AVAILABLE_MODES, COMPONENT_METADATA,
    COMPONENT_INFORMATION, the parameters, then mission, fence and rally lists: every step answered, none refused
    in a way that costs QGC a timeout or shows its user a warning."""
    loop, gcs = raw
    for msg_id, p2 in ((148, 0), (300, 0), (435, 1), (397, 0), (395, 0)):
        gcs.command(M.MAV_CMD_REQUEST_MESSAGE, msg_id, p2)
    gcs.send(M.MAVLink_param_request_list_message(1, 1))
    for mission_type in (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY):
        gcs.send(M.MAVLink_mission_request_list_message(1, 1, mission_type))

    def answered(ms: list[Any]) -> bool:
        pvs = _of(ms, "PARAM_VALUE")
        params_done = bool(pvs) and len(pvs) >= pvs[0].param_count + 1
        return len(_of(ms, "COMMAND_ACK")) >= 5 and params_done and len(_of(ms, "MISSION_COUNT")) >= 3

    data = gcs.exchange(answered, then_s=0.5)
    msgs = gcs.messages(data)
    acks = [(m.result) for m in msgs if m.get_type() == "COMMAND_ACK"]
    assert acks == [M.MAV_RESULT_ACCEPTED] * 5
    assert any(m.get_type() == "AUTOPILOT_VERSION" for m in msgs)
    assert [f[0] for d in data for f in parse_v2_frames(d)] == [300, 397, 395]
    pvs = [m for m in msgs if m.get_type() == "PARAM_VALUE"]
    assert pvs[0].param_id == "_HASH_CHECK" and len(pvs) == pvs[0].param_count + 1
    counts = {m.mission_type: m.count for m in msgs if m.get_type() == "MISSION_COUNT"}
    assert counts == {M.MAV_MISSION_TYPE_MISSION: 0, M.MAV_MISSION_TYPE_FENCE: 0, M.MAV_MISSION_TYPE_RALLY: 0}
    assert [m.text for m in msgs if m.get_type() == "STATUSTEXT" and m.severity <= M.MAV_SEVERITY_WARNING] == []
