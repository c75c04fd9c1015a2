"""The control link's codecs (mavlink_bridge.codec) and address parsing (mavlink_bridge.link).

The fast path (FastFramer, decode_state, decode_command) must produce and
accept exactly what pymavlink does, and Float32Wire must be exactly the value
round trip of the wire: that is what makes an in-process run with the wire
bit-identical to a lockstep two-process run (tests/test_two_process.py).
"""

from __future__ import annotations

import io
import math
import random
import struct

import pytest

from dscquad.types import MotorCommand, VehicleState
from mavlink_bridge import codec, mavlink
from mavlink_bridge.link import (
    AUTOPILOT_COMPID,
    AUTOPILOT_SYSID,
    SIM_COMPID,
    SIM_SYSID,
    UdpLink,
    parse_address,
)

FULL_SCALE = 1000.0  # rad/s, an arbitrary full scale for the command codec
ODO = mavlink.MAVLink_odometry_message
HIL = mavlink.MAVLink_hil_actuator_controls_message


def random_state(rng: random.Random) -> VehicleState:
    """A state inside the codec's range: roll and yaw in (-180, 180) deg, pitch in (-90, 90) deg."""

    def u(lo: float, hi: float) -> float:
        return rng.uniform(lo, hi)

    return VehicleState(
        rng.randrange(0, 2**40),
        u(-100, 100),
        u(-100, 100),
        u(-100, 100),
        u(-math.pi, math.pi),
        u(-0.499 * math.pi, 0.499 * math.pi),
        u(-math.pi, math.pi),
        u(-20, 20),
        u(-20, 20),
        u(-20, 20),
        u(-10, 10),
        u(-10, 10),
        u(-10, 10),
    )


def random_command(rng: random.Random) -> MotorCommand:
    speeds = [rng.choice((0.0, FULL_SCALE, rng.uniform(0.0, 1.2 * FULL_SCALE))) for _ in range(4)]
    return MotorCommand(rng.randrange(0, 2**40), *speeds)


def states(n: int = 200, seed: int = 1) -> list[VehicleState]:
    rng = random.Random(seed)
    out = [VehicleState(0, *([0.0] * 12)), VehicleState(2**64 - 1, *([1e-30] * 12))]
    return out + [random_state(rng) for _ in range(n)]


def commands(n: int = 200, seed: int = 2) -> list[MotorCommand]:
    rng = random.Random(seed)
    fixed = [
        MotorCommand(0, 0.0, 0.0, 0.0, 0.0),  # disarmed: the payload is truncated to 16 bytes
        MotorCommand(7, 0.0, 0.0, 0.0, 1.0),  # only the last motor spins
        MotorCommand(2**64 - 1, FULL_SCALE, FULL_SCALE, FULL_SCALE, FULL_SCALE),
    ]
    return fixed + [random_command(rng) for _ in range(n)]


def pymavlink_sender(sysid: int, compid: int, seq: int) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq
    return mav


def pymavlink_decode(data: bytes) -> mavlink.MAVLink_message:
    return mavlink.MAVLink(None).decode(bytearray(data))


def odometry_frame(seq: int = 0, **overrides: object) -> bytes:
    """A valid ODOMETRY frame packed by pymavlink, with some fields overridden."""
    msg = codec.state_message(states(1)[2])
    for name, value in overrides.items():
        setattr(msg, name, value)
    frame: bytes = msg.pack(pymavlink_sender(SIM_SYSID, SIM_COMPID, seq))
    return frame


def command_frame() -> bytes:
    cmd = MotorCommand(123_456, 100.0, 200.0, 300.0, 400.0)
    sender = pymavlink_sender(AUTOPILOT_SYSID, AUTOPILOT_COMPID, 0)
    frame: bytes = codec.CommandCodec(FULL_SCALE).message(cmd).pack(sender)
    return frame


def with_crc(frame: bytearray, extra: int) -> bytes:
    """Recompute the MAVLink 2 checksum of an (edited, unsigned) frame."""
    n = frame[1]
    crc = mavlink.x25crc(bytes(frame[1 : 10 + n]))
    crc.accumulate(bytes((extra,)))
    frame[10 + n : 12 + n] = struct.pack("<H", crc.crc)
    return bytes(frame)


# -- the fast path is byte-identical to pymavlink ----------------------------


def test_fast_state_frames_are_byte_identical_to_pymavlink():
    framer = codec.FastFramer(SIM_SYSID, SIM_COMPID)
    for i, s in enumerate(states()):
        seq = (i * 37) % 256
        framer.seq = seq
        expected = codec.state_message(s).pack(pymavlink_sender(SIM_SYSID, SIM_COMPID, seq))
        assert framer.state(s) == expected, s
        assert framer.seq == (seq + 1) % 256


def test_fast_command_frames_are_byte_identical_to_pymavlink():
    framer = codec.FastFramer(AUTOPILOT_SYSID, AUTOPILOT_COMPID)
    cc = codec.CommandCodec(FULL_SCALE)
    for i, c in enumerate(commands()):
        seq = (i * 53 + 255) % 256
        framer.seq = seq
        expected = cc.message(c).pack(pymavlink_sender(AUTOPILOT_SYSID, AUTOPILOT_COMPID, seq))
        assert framer.command(c, FULL_SCALE) == expected, c


def test_the_sequence_number_wraps_like_pymavlink():
    """300 frames in a row: the same stream as pymavlink's MAVLink.send (which advances seq mod 256)."""
    framer = codec.FastFramer(SIM_SYSID, SIM_COMPID)
    out = io.BytesIO()
    mav = mavlink.MAVLink(out, srcSystem=SIM_SYSID, srcComponent=SIM_COMPID)
    stream = b""
    for s in states(300):
        stream += framer.state(s)
        mav.send(codec.state_message(s))
    assert stream == out.getvalue()
    assert framer.seq == mav.seq == 302 % 256


def test_frame_msgid():
    assert codec.frame_msgid(odometry_frame()) == codec.ODOMETRY_ID == 331
    assert codec.frame_msgid(command_frame()) == codec.HIL_ACTUATOR_CONTROLS_ID == 93
    assert codec.frame_msgid(b"") == -1
    assert codec.frame_msgid(b"\xfd" * 11) == -1
    assert codec.frame_msgid(b"\xfe" + odometry_frame()[1:]) == -1  # not a MAVLink 2 frame


# -- decoding agrees with pymavlink ---------------------------------------------


def test_decode_state_agrees_with_pymavlink_and_state_from_message():
    framer = codec.FastFramer(SIM_SYSID, SIM_COMPID)
    for s in states():
        data = framer.state(s)
        msg = pymavlink_decode(data)
        assert msg.get_msgId() == codec.ODOMETRY_ID
        assert msg.time_usec == s.time_us
        assert (msg.frame_id, msg.child_frame_id) == (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_NED)
        assert math.isnan(msg.pose_covariance[0]) and math.isnan(msg.velocity_covariance[0])
        assert codec.decode_state(data) == codec.state_from_message(msg)


def test_decode_command_agrees_with_pymavlink_and_the_command_codec():
    framer = codec.FastFramer(AUTOPILOT_SYSID, AUTOPILOT_COMPID)
    cc = codec.CommandCodec(FULL_SCALE)
    for c in commands():
        data = framer.command(c, FULL_SCALE)
        msg = pymavlink_decode(data)
        assert msg.get_msgId() == codec.HIL_ACTUATOR_CONTROLS_ID
        assert codec.decode_command(data, FULL_SCALE) == cc.command(msg)


def test_command_normalisation_is_omega_over_full_scale():
    """controls[i] = omega_i / full_scale for motors 1..4, channels 5..16 zero, ARMED when a motor spins."""
    cc = codec.CommandCodec(FULL_SCALE)
    c = MotorCommand(4_000, 250.0, 500.0, 750.0, 1000.0)
    msg = pymavlink_decode(codec.FastFramer(1, 1).command(c, FULL_SCALE))
    assert msg.time_usec == 4_000  # echoes the time of the state it answers
    assert list(msg.controls[:4]) == [0.25, 0.5, 0.75, 1.0]
    assert list(msg.controls[4:]) == [0.0] * 12
    assert msg.mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert cc.command(msg) == c
    stopped = pymavlink_decode(codec.FastFramer(1, 1).command(MotorCommand(6_000, 0.0, 0.0, 0.0, 0.0), FULL_SCALE))
    assert stopped.mode == 0 and list(stopped.controls) == [0.0] * 16


# -- Float32Wire is the wire's value round trip ----------------------------------


def test_float32_wire_state_equals_a_real_round_trip():
    wire = codec.Float32Wire(FULL_SCALE)
    framer = codec.FastFramer(SIM_SYSID, SIM_COMPID)
    for s in states():
        via_pymavlink = codec.state_from_message(
            pymavlink_decode(codec.state_message(s).pack(pymavlink_sender(SIM_SYSID, SIM_COMPID, 0)))
        )
        assert wire.state(s) == via_pymavlink == codec.decode_state(framer.state(s))


def test_float32_wire_command_equals_a_real_round_trip():
    wire = codec.Float32Wire(FULL_SCALE)
    cc = codec.CommandCodec(FULL_SCALE)
    framer = codec.FastFramer(AUTOPILOT_SYSID, AUTOPILOT_COMPID)
    for c in commands():
        via_pymavlink = cc.command(pymavlink_decode(cc.message(c).pack(pymavlink_sender(1, 1, 0))))
        assert wire.command(c) == via_pymavlink == codec.decode_command(framer.command(c, FULL_SCALE), FULL_SCALE)


def test_the_wire_really_quantises_to_float32():
    s = VehicleState(2_000, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)
    q = codec.Float32Wire(FULL_SCALE).state(s)
    assert q != s
    assert q.north_m == codec.f32(0.1) != 0.1
    assert abs(q.roll_rad - s.roll_rad) < 1e-6


def test_a_udp_round_trip_counts_and_drops_junk():
    """Over a real loopback socket: junk is counted as malformed, the valid packet comes through unchanged."""
    with UdpLink(("127.0.0.1", 0), SIM_SYSID, SIM_COMPID) as a, UdpLink(("127.0.0.1", 0), 1, 1) as b:
        b.set_wait_timeout(2.0)
        s = states(1)[2]
        data = codec.FastFramer(SIM_SYSID, SIM_COMPID).state(s)
        for junk in (b"", b"\xfd", data[:-1], bytes([0xFD, 0, 0]) + bytes(9), b"hello world!!"):
            a.send_bytes(junk, [b.address])
        a.send_bytes(data, [b.address])
        got = b.recv(wait=True)
        assert got is not None
        msg, addr = got
        assert addr == a.address
        assert b.stats.malformed == 5 and b.stats.received == 1
        assert codec.state_from_message(msg) == codec.decode_state(data) == codec.Float32Wire(1.0).state(s)


# -- quaternions ------------------------------------------------------------------


def wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def rotation(roll: float, pitch: float, yaw: float) -> list[list[float]]:
    """R_B->W = Rz(yaw) Ry(pitch) Rx(roll), the matrix printed under the paper's eq. 2."""
    cr, sr, cp, sp, cy, sy = (
        math.cos(roll),
        math.sin(roll),
        math.cos(pitch),
        math.sin(pitch),
        math.cos(yaw),
        math.sin(yaw),
    )
    return [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]


def quaternion_matrix(w: float, x: float, y: float, z: float) -> list[list[float]]:
    return [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]


ANGLES_DEG = [
    (0.0, 0.0, 0.0),
    (30.0, -20.0, 45.0),
    (-179.0, 10.0, 179.0),
    (179.9, -45.0, -179.9),
    (90.0, 0.0, -90.0),
    (10.0, 60.0, 120.0),
    (-60.0, -75.0, -150.0),
    (5.0, 89.0, 30.0),  # the model's tilt limit (MAX_TILT_RAD)
    (-5.0, -89.0, -30.0),
    (20.0, 89.9, -60.0),
    (-20.0, -89.9, 60.0),
    (1.0, 89.99, 2.0),
    (-1.0, -89.99, -2.0),
]


@pytest.mark.parametrize(("roll", "pitch", "yaw"), ANGLES_DEG)
def test_quaternion_round_trip(roll, pitch, yaw):
    r, p, y = math.radians(roll), math.radians(pitch), math.radians(yaw)
    q = codec.euler_to_quaternion(r, p, y)
    assert math.fsum(v * v for v in q) == pytest.approx(1.0, abs=1e-15)
    # The quaternion is R_B->W of the Z-Y-X angles.
    for row_q, row_r in zip(quaternion_matrix(*q), rotation(r, p, y)):
        assert row_q == pytest.approx(row_r, abs=1e-14)
    r2, p2, y2 = codec.quaternion_to_euler(*q)
    # Near +-90 deg pitch (gimbal lock) the recovered angles lose accuracy like 1/cos(pitch).
    tol = 1e-12 / max(math.cos(p), 1e-6)
    assert abs(p2 - p) <= tol
    assert abs(wrap(r2 - r)) <= tol
    assert abs(wrap(y2 - y)) <= tol
    # And through the float32 wire the attitude is kept to float32 accuracy (rotation matrices agree).
    qf = [codec.f32(v) for v in q]
    for row_q, row_r in zip(
        quaternion_matrix(*codec.euler_to_quaternion(*codec.quaternion_to_euler(*qf))), rotation(r, p, y)
    ):
        assert row_q == pytest.approx(row_r, abs=1e-6)


@pytest.mark.parametrize("pitch", [90.0, -90.0])
def test_quaternion_at_exactly_90_deg_pitch_keeps_the_rotation(pitch):
    """At gimbal lock roll and yaw are not unique, but the rotation survives the round trip."""
    q = codec.euler_to_quaternion(math.radians(15.0), math.radians(pitch), math.radians(40.0))
    r2, p2, y2 = codec.quaternion_to_euler(*q)
    assert p2 == pytest.approx(math.radians(pitch), abs=1e-7)
    for row_a, row_b in zip(quaternion_matrix(*codec.euler_to_quaternion(r2, p2, y2)), quaternion_matrix(*q)):
        assert row_a == pytest.approx(row_b, abs=1e-7)


def test_quaternion_to_euler_normalises_and_rejects_degenerate_quaternions():
    q = codec.euler_to_quaternion(0.1, 0.2, 0.3)
    assert codec.quaternion_to_euler(*(2.5 * v for v in q)) == pytest.approx((0.1, 0.2, 0.3), abs=1e-14)
    for bad in ((0.0, 0.0, 0.0, 0.0), (math.nan, 0.0, 0.0, 0.0)):
        with pytest.raises(codec.CodecError):
            codec.quaternion_to_euler(*bad)


# -- malformed frames -------------------------------------------------------------


def _malformed(frame: bytes, extra: int) -> dict[str, bytes]:
    signed = bytearray(frame)
    signed[2] = mavlink.MAVLINK_IFLAG_SIGNED
    long_len, short_len = bytearray(frame), bytearray(frame)
    long_len[1] += 1
    short_len[1] -= 1
    rng = random.Random(3)
    v1 = codec.heartbeat(mavlink.MAV_STATE_ACTIVE).pack(pymavlink_sender(1, 1, 0), force_mavlink1=True)
    v1_same_payload = bytearray(frame[:1] + frame[1:2] + frame[4:7] + frame[7:8] + frame[10:])
    v1_same_payload[0] = mavlink.PROTOCOL_MARKER_V1
    return {
        "truncated by one": frame[:-1],
        "truncated to the header": frame[:12],
        "truncated half": frame[: len(frame) // 2],
        "one byte more": frame + b"\x00",
        "flipped CRC byte": frame[:-1] + bytes([frame[-1] ^ 0x01]),
        "flipped payload byte": frame[:20] + bytes([frame[20] ^ 0x80]) + frame[21:],
        "length byte + 1": bytes(long_len),
        "length byte - 1": bytes(short_len),
        "length byte - 1, CRC fixed": with_crc(bytearray(short_len), extra),
        "MAVLink 1 heartbeat": v1,
        "MAVLink 1 framing of the payload": bytes(v1_same_payload),
        "signed flag, no signature": bytes(signed),
        "signed flag, CRC fixed, signature appended": with_crc(bytearray(signed), extra) + bytes(13),
        "other message": codec.heartbeat(mavlink.MAV_STATE_ACTIVE).pack(pymavlink_sender(1, 1, 0)),
        "random bytes": bytes(rng.randrange(256) for _ in range(len(frame))),
        "random bytes after a v2 header": frame[:10] + bytes(rng.randrange(256) for _ in range(len(frame) - 10)),
        "zeros": bytes(len(frame)),
    }


ODO_CASES = _malformed(odometry_frame(), ODO.crc_extra)
HIL_CASES = _malformed(command_frame(), HIL.crc_extra)


def test_the_valid_frames_used_below_decode():
    assert codec.decode_state(odometry_frame()) is not None
    assert codec.decode_command(command_frame(), FULL_SCALE) is not None


@pytest.mark.parametrize("case", sorted(ODO_CASES))
def test_malformed_state_frames_decode_to_none(case):
    assert codec.decode_state(ODO_CASES[case]) is None


@pytest.mark.parametrize("case", sorted(HIL_CASES))
def test_malformed_command_frames_decode_to_none(case):
    assert codec.decode_command(HIL_CASES[case], FULL_SCALE) is None


def test_one_message_is_not_taken_for_the_other():
    assert codec.decode_state(command_frame()) is None
    assert codec.decode_command(odometry_frame(), FULL_SCALE) is None


def test_random_datagrams_decode_to_none():
    rng = random.Random(4)
    for _ in range(2000):
        n = rng.randrange(3, 300)
        data = bytes(rng.randrange(256) for _ in range(n))
        if rng.random() < 0.5:  # make it look like a MAVLink 2 frame of the right length
            data = bytes([0xFD, max(n - 12, 0) % 256, 0]) + data[3:]
        assert codec.decode_state(data) is None
        assert codec.decode_command(data, FULL_SCALE) is None


@pytest.mark.parametrize("data", [b"", b"\xfd", b"\xfd\x00"], ids=["empty", "1 byte", "2 bytes"])
def test_very_short_datagrams_decode_to_none(data):
    assert codec.decode_state(data) is None
    assert codec.decode_command(data, FULL_SCALE) is None


def _restamped(frame: bytes, extra: int, stx: int | None = None, msgid: int | None = None) -> bytes:
    f = bytearray(frame)
    if stx is not None:
        f[0] = stx
    if msgid is not None:
        f[7:10] = msgid.to_bytes(3, "little")
        return with_crc(f, extra)
    return bytes(f)


@pytest.mark.parametrize("what", ["start byte 0xFE", "message id ATTITUDE"])
def test_frames_that_are_not_the_message_decode_to_none(what):
    if what == "start byte 0xFE":
        odo = _restamped(odometry_frame(), ODO.crc_extra, stx=mavlink.PROTOCOL_MARKER_V1)
        hil = _restamped(command_frame(), HIL.crc_extra, stx=mavlink.PROTOCOL_MARKER_V1)
    else:
        odo = _restamped(odometry_frame(), ODO.crc_extra, msgid=mavlink.MAVLINK_MSG_ID_ATTITUDE)
        hil = _restamped(command_frame(), HIL.crc_extra, msgid=mavlink.MAVLINK_MSG_ID_ATTITUDE)
    assert codec.decode_state(odo) is None
    assert codec.decode_command(hil, FULL_SCALE) is None


@pytest.mark.parametrize(
    ("frame_id", "child_frame_id"),
    [
        (mavlink.MAV_FRAME_BODY_FRD, mavlink.MAV_FRAME_LOCAL_NED),
        (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD),
        (mavlink.MAV_FRAME_LOCAL_FRD, mavlink.MAV_FRAME_LOCAL_FRD),
        (0, 0),
    ],
)
def test_wrong_frame_ids_in_a_valid_odometry_raise_codec_error(frame_id, child_frame_id):
    data = odometry_frame(frame_id=frame_id, child_frame_id=child_frame_id)
    msg = pymavlink_decode(data)  # a perfectly valid MAVLink packet...
    assert (msg.frame_id, msg.child_frame_id) == (frame_id, child_frame_id)
    with pytest.raises(codec.CodecError, match="frame_id"):  # ...that does not fit the link
        codec.decode_state(data)
    with pytest.raises(codec.CodecError, match="frame_id"):
        codec.state_from_message(msg)


# -- addresses --------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("127.0.0.1:14550", ("127.0.0.1", 14550)),
        ("udp:127.0.0.1:14550", ("127.0.0.1", 14550)),
        ("localhost:1", ("127.0.0.1", 1)),
        ("127.0.0.5:65535", ("127.0.0.5", 65535)),
    ],
)
def test_parse_address(text, expected):
    assert parse_address(text) == expected


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "expected HOST:PORT"),
        ("127.0.0.1", "expected HOST:PORT"),
        (":14550", "expected HOST:PORT"),
        ("udp::14550", "expected HOST:PORT"),
        ("127.0.0.1:", "is not a number"),
        ("127.0.0.1:abc", "is not a number"),
        ("127.0.0.1:14550.5", "is not a number"),
        ("127.0.0.1:0", "out of range"),
        ("127.0.0.1:-1", "out of range"),
        ("127.0.0.1:65536", "out of range"),
        ("10.0.0.2:65535", "not a loopback address"),
        ("example.org:14550", "not an IPv4 address"),
    ],
)
def test_parse_address_errors(text, message):
    with pytest.raises(ValueError, match=message):
        parse_address(text)


def test_ports_follow_px4():
    from mavlink_bridge import link

    assert (link.SIM_PORT, link.GCS_PORT, link.API_PORT, link.DEFAULT_HOST) == (4560, 14550, 14540, "127.0.0.1")


@pytest.mark.parametrize("text", ["192.168.1.10:14550", "10.0.0.1:1", "0.0.0.0:14550", "example.org:14550"])
def test_mirror_outputs_must_be_loopback(text: str) -> None:
    with pytest.raises(ValueError, match="loopback|IPv4"):
        parse_address(text)
    assert parse_address("localhost:14550") == ("127.0.0.1", 14550)
    assert parse_address("127.0.0.2:14550") == ("127.0.0.2", 14550)
