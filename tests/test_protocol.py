"""The wire protocol: sizes, encode/decode round trips, every header and pose rejection reason."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from robustik import InvalidInput
from robustik.protocol import (
    BYE,
    COMMAND,
    HELLO,
    MAGIC,
    NO_REGION,
    PREFIX,
    QUATERNION_TOL,
    REFUSED,
    REPLY_HEAD,
    VERSION,
    WELCOME_HEAD,
    Bye,
    Command,
    Hello,
    MessageType,
    ProtocolError,
    Reason,
    Refused,
    Reply,
    ReplyWriter,
    Status,
    Welcome,
    decode,
    matrix_to_pose,
    parse_datagram,
    pose_reason,
    reply_size,
    welcome_size,
)
from robustik.spatial import quat_to_matrix, so3_exp, transform

POSE = (0.4, -0.1, 0.5, 0.0, 0.0, math.sin(0.3), math.cos(0.3))


def test_sizes_are_fixed_and_little_endian():
    assert PREFIX.size == 8
    assert HELLO.size == BYE.size == REFUSED.size == 24
    assert COMMAND.size == 88
    assert REPLY_HEAD.size == 56 and reply_size(6) == 104
    assert WELCOME_HEAD.size == 104 and welcome_size(7) == 160
    for s in (PREFIX, HELLO, COMMAND, REFUSED, REPLY_HEAD, WELCOME_HEAD):
        assert s.format.startswith("<")
    data = Command(0x01020304, 5, 6, POSE).encode()
    assert data[:4] == MAGIC and data[4] == VERSION and data[5] == MessageType.COMMAND
    assert data[8:12] == bytes([4, 3, 2, 1])  # the session, little-endian
    assert struct.unpack_from("<d", data, 32)[0] == POSE[0]


@pytest.mark.parametrize(
    "msg",
    [
        Hello(1, 123456789),
        Bye(2**32 - 1, 0),
        Command(7, 2**64 - 1, 2**63, POSE),
        *[Refused(9, 4, reason) for reason in (Reason.BUSY, Reason.NO_SESSION)],
    ],
)
def test_fixed_messages_round_trip(msg):
    assert decode(msg.encode()) == msg


def test_welcome_round_trip():
    q = np.array([0.1, -0.2, 0.3, 0.4, -0.5, 0.6, 0.7])
    msg = Welcome(42, 1000.0, 0.02, 1.0, 0.05, 6, POSE, q)
    out = decode(msg.encode())
    assert isinstance(out, Welcome)
    assert (out.session, out.rate_hz, out.watchdog_s, out.session_timeout_s, out.max_age_s, out.regions) == (
        42,
        1000.0,
        0.02,
        1.0,
        0.05,
        6,
    )
    assert out.pose == POSE
    np.testing.assert_array_equal(out.q, q)


@pytest.mark.parametrize("flags", [Status(0), Status.REJECTED | Status.WATCHDOG_HOLD, Status(63)])
@pytest.mark.parametrize("reason", list(Reason))
def test_reply_round_trip(flags, reason):
    q = np.linspace(-1, 1, 6)
    msg = Reply(3, 17, 99, flags, reason, 12345, 2, 0.015, 0.4, q)
    out = decode(msg.encode())
    assert isinstance(out, Reply)
    assert (out.session, out.seq, out.timestamp_ns, out.flags, out.reason) == (3, 17, 99, flags, reason)
    assert (out.server_ns, out.region, out.damping, out.distance) == (12345, 2, 0.015, 0.4)
    assert out.rejected == bool(flags & Status.REJECTED)
    assert out.holding == bool(flags & Status.WATCHDOG_HOLD)
    np.testing.assert_array_equal(out.q, q)


def test_reply_writer_matches_reply_encode():
    w = ReplyWriter(6)
    w.q[:] = np.arange(6.0)
    data = bytes(w.pack(3, 17, 99, 5, 0, 2**40, NO_REGION, 0.0, math.nan))  # server_ns saturates
    out = decode(data)
    assert isinstance(out, Reply) and out.server_ns == 2**32 - 1 and out.region == NO_REGION
    assert math.isnan(out.distance)
    np.testing.assert_array_equal(out.q, np.arange(6.0))
    assert data == Reply(3, 17, 99, Status(5), Reason.OK, 2**32 - 1, NO_REGION, 0.0, math.nan, w.q).encode()


def _bad_header(kind: int = MessageType.COMMAND, **fields: int) -> bytes:
    b = bytearray(Command(7, 1, 1, POSE).encode())
    if kind != MessageType.COMMAND:
        b = bytearray(Hello(7, 1).encode())
    b[5] = kind
    for name, value in fields.items():
        if name == "magic":
            b[0] = value
        elif name == "version":
            b[4] = value
        elif name == "reserved":
            b[6] = value
        elif name == "reserved2":
            b[12] = value
        elif name == "session":
            b[8:12] = value.to_bytes(4, "little")
    return bytes(b)


HEADER_CASES = [
    (b"", Reason.BAD_SIZE),
    (MAGIC + b"\x01\x02", Reason.BAD_SIZE),
    (Command(7, 1, 1, POSE).encode()[:87], Reason.BAD_SIZE),
    (Command(7, 1, 1, POSE).encode() + b"\x00", Reason.BAD_SIZE),
    (Hello(7, 1).encode()[:23], Reason.BAD_SIZE),
    (_bad_header(magic=ord("X")), Reason.BAD_MAGIC),
    (_bad_header(version=3), Reason.BAD_VERSION),
    (_bad_header(version=0), Reason.BAD_VERSION),
    (_bad_header(kind=0x7F), Reason.BAD_TYPE),
    (_bad_header(reserved=1), Reason.BAD_HEADER),
    (_bad_header(reserved2=1), Reason.BAD_HEADER),
    (_bad_header(session=0), Reason.BAD_HEADER),
    (_bad_header(kind=MessageType.HELLO, session=0), Reason.BAD_HEADER),
    (_bad_header(kind=MessageType.BYE, reserved=3), Reason.BAD_HEADER),
]


@pytest.mark.parametrize("data, reason", HEADER_CASES)
def test_header_faults(data, reason):
    T = np.full((4, 4), 7.0)
    buf = bytearray(256)
    buf[: len(data)] = data
    assert parse_datagram(buf, len(data), T, 10.0)[1] == reason
    assert np.all(T == 7.0)  # nothing written
    with pytest.raises(ProtocolError) as info:
        decode(data)
    assert info.value.reason == reason


@pytest.mark.parametrize("kind", [MessageType.WELCOME, MessageType.REPLY, MessageType.REFUSED])
def test_server_types_sent_to_the_server_are_bad_type(kind):
    data = bytearray(Command(7, 1, 1, POSE).encode())
    data[5] = kind
    assert parse_datagram(data, len(data), np.eye(4), 10.0)[1] == Reason.BAD_TYPE


def test_decode_checks_the_variable_sizes():
    reply = Reply(3, 1, 1, Status(0), Reason.OK, 0, 0, 0.0, 0.0, np.zeros(6)).encode()
    for data in (reply[:-8], reply + b"\x00" * 8, reply[:40]):
        with pytest.raises(ProtocolError, match="REPLY"):
            decode(data)
    zero_joints = bytearray(reply[:56])
    zero_joints[15] = 0
    with pytest.raises(ProtocolError, match="joints"):
        decode(bytes(zero_joints))
    welcome = Welcome(1, 1.0, 1.0, 1.0, 0.0, 0, POSE, np.zeros(6)).encode()
    with pytest.raises(ProtocolError, match="WELCOME"):
        decode(welcome[:-1])
    bad_reason = bytearray(Refused(1, 1, Reason.BUSY).encode())
    bad_reason[12] = 200
    with pytest.raises(ProtocolError, match="reason"):
        decode(bytes(bad_reason))


@pytest.mark.parametrize(
    "pose, reason",
    [
        (POSE, Reason.OK),
        ((math.nan, *POSE[1:]), Reason.NONFINITE),
        ((*POSE[:2], math.inf, *POSE[3:]), Reason.NONFINITE),
        ((*POSE[:6], -math.inf), Reason.NONFINITE),
        ((*POSE[:4], math.nan, *POSE[5:]), Reason.NONFINITE),
        ((*POSE[:3], 0.0, 0.0, 0.0, 0.0), Reason.NOT_UNIT_QUATERNION),
        ((*POSE[:3], 0.0, 0.0, 0.0, 2.0), Reason.NOT_UNIT_QUATERNION),
        ((*POSE[:3], 0.5, 0.5, 0.5, 0.5 + 2.1 * QUATERNION_TOL), Reason.NOT_UNIT_QUATERNION),
        ((*POSE[:3], 0.5, 0.5, 0.5, 0.5 + 1.9 * QUATERNION_TOL), Reason.OK),
        ((*POSE[:3], 1e300, 0.0, 0.0, 1.0), Reason.NOT_UNIT_QUATERNION),
        ((1e300, *POSE[1:]), Reason.OUT_OF_RANGE),
        ((-1e300, 1e300, 1e300, *POSE[3:]), Reason.OUT_OF_RANGE),
        ((10.5, *POSE[1:]), Reason.OUT_OF_RANGE),
        ((6.0, 6.0, 6.0, *POSE[3:]), Reason.OUT_OF_RANGE),  # each below 10, the norm above
        ((9.9, *POSE[1:]), Reason.OK),
    ],
)
def test_pose_reasons(pose, reason):
    assert pose_reason(*pose, 10.0) == reason
    data = Command(7, 1, 1, pose).encode()
    T = np.full((4, 4), 7.0)
    kind, got, session, seq, ts = parse_datagram(bytearray(data), len(data), T, 10.0)
    assert (kind, got, session, seq, ts) == (MessageType.COMMAND, reason, 7, 1, 1)
    if reason == Reason.OK:
        R = quat_to_matrix(np.array(pose[3:]) / np.linalg.norm(pose[3:]))
        np.testing.assert_allclose(T, transform(R, pose[:3]), atol=1e-15)
        np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-15)
    else:
        assert np.all(T == 7.0)


def test_hello_and_bye_parse():
    for kind, msg in ((MessageType.HELLO, Hello(5, 77)), (MessageType.BYE, Bye(6, 78))):
        data = bytearray(msg.encode())
        assert parse_datagram(data, len(data), np.eye(4), 1.0) == (kind, 0, msg.session, 0, msg.timestamp_ns)


def test_matrix_to_pose_round_trip(rng):
    angles = [0.0, 1e-9, 0.5, math.pi - 1e-7, math.pi]
    for angle in angles:
        for _ in range(50):
            axis = rng.normal(size=3)
            axis /= np.linalg.norm(axis)
            T = transform(so3_exp(angle * axis), rng.normal(size=3))
            pose = matrix_to_pose(T)
            assert pose[6] >= 0.0
            assert abs(np.linalg.norm(pose[3:]) - 1.0) < 1e-15
            np.testing.assert_allclose(quat_to_matrix(pose[3:]), T[:3, :3], atol=1e-12)
            np.testing.assert_array_equal(pose[:3], T[:3, 3])


def test_matrix_to_pose_rejects_non_rigid():
    with pytest.raises(InvalidInput):
        matrix_to_pose(np.diag([1.0, 1.0, 2.0, 1.0]))
    with pytest.raises(InvalidInput):
        matrix_to_pose(np.full((4, 4), np.nan))
