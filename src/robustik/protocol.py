"""The teleoperation wire protocol: the one place that knows the packet layout (see docs/protocol.md).

Every packet is a single UDP datagram, little-endian, of a fixed size for its type (the reply and the
welcome end with the ``n`` joint values, ``n`` fixed for a server). Every packet starts with the same
8-byte prefix: the magic ``b"RKTP"``, the version (1), the message type and two reserved zero bytes.

Client to server: ``HELLO`` (start a session), ``COMMAND`` (a master pose), ``BYE`` (end the session).
Server to client: ``WELCOME`` (the session is yours: rates, timeouts, the arm's pose and q), ``REPLY``
(the next joint command and the status of the step) and ``REFUSED`` (a hello or command that belongs
to no session of yours).

The pose is the tip position (x, y, z) [m] and a unit quaternion (qx, qy, qz, qw), both in the
robot's base frame; the quaternion order is that of :func:`robustik.spatial.quat_to_matrix`.

Two levels of API: message dataclasses with ``encode()`` and :func:`decode` (clients, tests), and the
allocation-light pieces of the server's per-packet path (:func:`parse_datagram`,
:class:`ReplyWriter`), built on the same :class:`struct.Struct` layouts.
"""

from __future__ import annotations

import enum
import math
import struct
from dataclasses import dataclass
from typing import Union

import numpy as np
import numpy.typing as npt

from robustik.errors import InvalidInput, RobustikError
from robustik.spatial import FloatArray, validate_pose

__all__ = [
    "BYE",
    "COMMAND",
    "HELLO",
    "MAGIC",
    "MAX_JOINTS",
    "NO_REGION",
    "PREFIX",
    "QUATERNION_TOL",
    "REFUSED",
    "REPLY_HEAD",
    "VERSION",
    "WELCOME_HEAD",
    "Bye",
    "Command",
    "Hello",
    "Message",
    "MessageType",
    "ProtocolError",
    "Reason",
    "Refused",
    "Reply",
    "ReplyWriter",
    "Status",
    "Welcome",
    "check_pose_or_raise",
    "command_header",
    "decode",
    "matrix_to_pose",
    "parse_datagram",
    "pose_reason",
    "pose_to_matrix_into",
    "refused_datagram",
    "reply_size",
    "welcome_size",
]

MAGIC = b"RKTP"
VERSION = 1
MAX_JOINTS = 64
"""The most joints a reply can carry (the field is one byte; 64 keeps a reply under 600 bytes)."""
NO_REGION = 255
"""The region index of a reply when the scheme has no singularity regions with edges."""
QUATERNION_TOL = 1e-3
"""A command's quaternion is accepted when ``| ||q|| - 1 | <= QUATERNION_TOL``, then normalised."""


class MessageType(enum.IntEnum):
    """The type byte of the prefix."""

    HELLO = 0x01
    COMMAND = 0x02
    BYE = 0x03
    WELCOME = 0x81
    REPLY = 0x82
    REFUSED = 0x83


class Status(enum.IntFlag):
    """Bits of a reply's ``flags``."""

    SPEED_LIMITED = 1
    """The step was scaled down (direction kept) to the joint speed limits."""
    LIMIT_CLAMPED = 2
    """A joint was clipped at a position limit."""
    SINGULAR = 4
    """The arm is inside a singularity region (normalised distance < 1): damping may act."""
    REJECTED = 8
    """The command was not executed (``reason`` says why); q is the unchanged last command."""
    WATCHDOG_HOLD = 16
    """The server was holding (no valid command for the watchdog time) when this command arrived:
    on an executed command, this is the step that resumed; on a rejected one, the hold goes on."""
    TASK_BOUNDED = 32
    """The task step was shortened: the command is far or unreachable, the arm is catching up."""


class Reason(enum.IntEnum):
    """Why a datagram was not executed; the server counts every datagram it drops by reason.

    1-7 and 17 are dropped silently (no answer), 8-9 are answered with ``REFUSED`` (a ``BYE`` is
    never answered), 10-16 with a ``REPLY`` that has :attr:`Status.REJECTED` set and the unchanged q.
    """

    OK = 0
    BAD_SIZE = 1
    """The datagram's size is not that of its type (or it is shorter than the prefix)."""
    BAD_MAGIC = 2
    BAD_VERSION = 3
    BAD_TYPE = 4
    """An unknown type, or a server-to-client type sent to the server."""
    BAD_HEADER = 5
    """A reserved field that is not zero, or session id 0."""
    DUPLICATE = 6
    """The sequence number equals the last one seen in the session."""
    OUT_OF_ORDER = 7
    """The sequence number is below the last one seen in the session."""
    NO_SESSION = 8
    """A command for a session that is not the active one (none is, or it has ended)."""
    BUSY = 9
    """A hello or command from another sender while a session is active."""
    LATE = 10
    """The command is older than ``max_age`` (one-way delay beyond the fastest one seen)."""
    TIME_REGRESSED = 11
    """The sender's timestamp is earlier than that of a previous command of the session."""
    NONFINITE = 12
    """NaN or inf in the pose."""
    NOT_UNIT_QUATERNION = 13
    OUT_OF_RANGE = 14
    """The position is farther from the base than the server's ``max_position``."""
    RATE_LIMITED = 15
    """Commands arrive faster than the control rate (beyond the burst allowance)."""
    INVALID_POSE = 16
    """The controller refused the pose (it should not happen once the checks above pass)."""
    SUPERSEDED = 17
    """A newer command of the same session and sender was already waiting behind it: only the
    newest of the commands that queued up while the server was busy is executed."""


class ProtocolError(RobustikError, ValueError):
    """A datagram that is not a valid packet.

    Attributes:
        reason: The :class:`Reason` (one of the header reasons).
    """

    def __init__(self, reason: Reason, message: str) -> None:
        self.reason = reason
        super().__init__(message)


# --- layouts ----------------------------------------------------------------------------------

PREFIX = struct.Struct("<4sBBH")
"""magic, version, type, reserved (0): 8 bytes."""
HELLO = struct.Struct("<4sBBHIIQ")
"""prefix, session (u32, != 0), reserved (u32, 0), timestamp (u64, ns): 24 bytes. BYE has it too."""
BYE = HELLO
COMMAND = struct.Struct("<4sBBHIIQQ7d")
"""prefix, session, reserved (u32, 0), seq (u64), timestamp (u64, ns), x y z qx qy qz qw: 88 bytes."""
REFUSED = struct.Struct("<4sBBHIB3xQ")
"""prefix, session (of the refused packet), reason (u8), 3 pad bytes, seq (u64, 0 for a hello): 24."""
WELCOME_HEAD = struct.Struct("<4sBBHIBBH4d7d")
"""prefix, session, n (u8), regions (u8), reserved (u16), rate_hz, watchdog_s, session_timeout_s,
max_age_s, the tip pose x y z qx qy qz qw; then n doubles q: 104 + 8 n bytes."""
REPLY_HEAD = struct.Struct("<4sBBHIHBBQQIB3xdd")
"""prefix, session, flags (u16), reason (u8), n (u8), seq (u64), timestamp (u64, echoed), server_ns
(u32), region (u8), 3 pad bytes, damping, distance; then n doubles q: 56 + 8 n bytes."""


def reply_size(n: int) -> int:
    """Size of a reply for n joints [bytes]."""
    return REPLY_HEAD.size + 8 * n


def welcome_size(n: int) -> int:
    """Size of a welcome for n joints [bytes]."""
    return WELCOME_HEAD.size + 8 * n


def _check_n(n: int) -> None:
    if not 1 <= n <= MAX_JOINTS:
        raise ProtocolError(Reason.BAD_HEADER, f"the number of joints must be in [1, {MAX_JOINTS}], got {n}")


# --- poses ------------------------------------------------------------------------------------


def pose_reason(
    x: float, y: float, z: float, qx: float, qy: float, qz: float, qw: float, max_position: float
) -> Reason:
    """Check a wire pose: finite, a unit quaternion (within :data:`QUATERNION_TOL`), in range.

    Args:
        x: Position [m] (and ``y``, ``z``).
        y: See ``x``.
        z: See ``x``.
        qx: Quaternion (and ``qy``, ``qz``, ``qw``).
        qy: See ``qx``.
        qz: See ``qx``.
        qw: See ``qx``.
        max_position: Largest accepted distance of the position from the base origin [m].

    Returns:
        :attr:`Reason.OK`, :attr:`Reason.NONFINITE`, :attr:`Reason.NOT_UNIT_QUATERNION` or
        :attr:`Reason.OUT_OF_RANGE`.
    """
    # Sums of squares overflow to inf for huge finite values, so test finiteness value by value.
    if not (
        math.isfinite(x)
        and math.isfinite(y)
        and math.isfinite(z)
        and math.isfinite(qx)
        and math.isfinite(qy)
        and math.isfinite(qz)
        and math.isfinite(qw)
    ):
        return Reason.NONFINITE
    if not (abs(qx) <= 2.0 and abs(qy) <= 2.0 and abs(qz) <= 2.0 and abs(qw) <= 2.0):
        return Reason.NOT_UNIT_QUATERNION  # before squaring: no overflow
    if abs(math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw) - 1.0) > QUATERNION_TOL:
        return Reason.NOT_UNIT_QUATERNION
    if not (abs(x) <= max_position and abs(y) <= max_position and abs(z) <= max_position):
        return Reason.OUT_OF_RANGE
    if math.sqrt(x * x + y * y + z * z) > max_position:
        return Reason.OUT_OF_RANGE
    return Reason.OK


def pose_to_matrix_into(
    T: FloatArray, x: float, y: float, z: float, qx: float, qy: float, qz: float, qw: float
) -> None:
    """Write the homogeneous matrix of a checked wire pose into ``T`` (4, 4), C-contiguous.

    The quaternion is normalised first, so the rotation block is orthonormal to rounding.
    """
    s = 1.0 / math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    qx *= s
    qy *= s
    qz *= s
    qw *= s
    T.reshape(16)[:12] = (
        1.0 - 2.0 * (qy * qy + qz * qz),
        2.0 * (qx * qy - qz * qw),
        2.0 * (qx * qz + qy * qw),
        x,
        2.0 * (qx * qy + qz * qw),
        1.0 - 2.0 * (qx * qx + qz * qz),
        2.0 * (qy * qz - qx * qw),
        y,
        2.0 * (qx * qz - qy * qw),
        2.0 * (qy * qz + qx * qw),
        1.0 - 2.0 * (qx * qx + qy * qy),
        z,
    )
    T[3] = (0.0, 0.0, 0.0, 1.0)


def matrix_to_pose(T: npt.ArrayLike) -> tuple[float, float, float, float, float, float, float]:
    """The wire pose (x, y, z, qx, qy, qz, qw) of a (4, 4) rigid transform, with qw >= 0.

    Raises:
        InvalidInput: not a finite rigid transform (see :func:`robustik.spatial.validate_pose`).
    """
    M = validate_pose(T, "the pose").tolist()
    r00, r01, r02 = M[0][:3]
    r10, r11, r12 = M[1][:3]
    r20, r21, r22 = M[2][:3]
    # Shepperd's method: divide by the largest of the four candidates (no cancellation).
    trace = r00 + r11 + r22
    if trace >= r00 and trace >= r11 and trace >= r22:
        w = 0.5 * math.sqrt(max(1.0 + trace, 0.0))
        f = 0.25 / w
        qx, qy, qz, qw = (r21 - r12) * f, (r02 - r20) * f, (r10 - r01) * f, w
    elif r00 >= r11 and r00 >= r22:
        x = 0.5 * math.sqrt(max(1.0 + r00 - r11 - r22, 0.0))
        f = 0.25 / x
        qx, qy, qz, qw = x, (r01 + r10) * f, (r02 + r20) * f, (r21 - r12) * f
    elif r11 >= r22:
        y = 0.5 * math.sqrt(max(1.0 - r00 + r11 - r22, 0.0))
        f = 0.25 / y
        qx, qy, qz, qw = (r01 + r10) * f, y, (r12 + r21) * f, (r02 - r20) * f
    else:
        zz = 0.5 * math.sqrt(max(1.0 - r00 - r11 + r22, 0.0))
        f = 0.25 / zz
        qx, qy, qz, qw = (r02 + r20) * f, (r12 + r21) * f, zz, (r10 - r01) * f
    if qw < 0.0:
        qx, qy, qz, qw = -qx, -qy, -qz, -qw
    norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    return (M[0][3], M[1][3], M[2][3], qx / norm, qy / norm, qz / norm, qw / norm)


# --- messages ---------------------------------------------------------------------------------

Pose = tuple[float, float, float, float, float, float, float]


@dataclass(frozen=True)
class Hello:
    """Start a session (client to server).

    Attributes:
        session: The session id chosen by the client, != 0 (random, so that replies of an older
            session are told apart).
        timestamp_ns: The sender's clock [ns] (any epoch; only differences are used).
    """

    session: int
    timestamp_ns: int

    def encode(self) -> bytes:
        """The datagram."""
        return HELLO.pack(MAGIC, VERSION, MessageType.HELLO, 0, self.session, 0, self.timestamp_ns)


@dataclass(frozen=True)
class Bye:
    """End the session (client to server; not answered)."""

    session: int
    timestamp_ns: int

    def encode(self) -> bytes:
        """The datagram."""
        return BYE.pack(MAGIC, VERSION, MessageType.BYE, 0, self.session, 0, self.timestamp_ns)


@dataclass(frozen=True)
class Command:
    """A master pose (client to server).

    Attributes:
        session: The session id of the welcome.
        seq: Sequence number, strictly increasing within the session (starts at 1).
        timestamp_ns: The sender's clock when the pose was sampled [ns], non-decreasing.
        pose: (x, y, z, qx, qy, qz, qw): position [m] and unit quaternion, base frame.
    """

    session: int
    seq: int
    timestamp_ns: int
    pose: Pose

    def encode(self) -> bytes:
        """The datagram (the pose is not checked: the server does that)."""
        return COMMAND.pack(
            MAGIC, VERSION, MessageType.COMMAND, 0, self.session, 0, self.seq, self.timestamp_ns, *self.pose
        )


@dataclass(frozen=True)
class Refused:
    """A hello or command that the server does not serve (server to client).

    Attributes:
        session: The session id of the refused packet.
        seq: Its sequence number (0 for a hello).
        reason: :attr:`Reason.BUSY` or :attr:`Reason.NO_SESSION`.
    """

    session: int
    seq: int
    reason: Reason

    def encode(self) -> bytes:
        """The datagram."""
        return REFUSED.pack(MAGIC, VERSION, MessageType.REFUSED, 0, self.session, self.reason, self.seq)


@dataclass(frozen=True)
class Welcome:
    """The session is the client's (server to client).

    Attributes:
        session: The session id of the hello.
        rate_hz: The control rate [Hz]: send commands at this rate (on average) or slower.
        watchdog_s: The server holds the arm after this long without a valid command [s].
        session_timeout_s: The session ends after this long without a valid command [s].
        max_age_s: Commands older than this are rejected as late [s] (0: no age check).
        regions: The number of singularity regions (the index order is the scheme's
            ``region_names``).
        pose: The tip pose at the current q, (x, y, z, qx, qy, qz, qw): start the master here.
        q: (n,) the current joint command.
    """

    session: int
    rate_hz: float
    watchdog_s: float
    session_timeout_s: float
    max_age_s: float
    regions: int
    pose: Pose
    q: FloatArray

    def encode(self) -> bytes:
        """The datagram."""
        n = int(self.q.shape[0])
        _check_n(n)
        head = WELCOME_HEAD.pack(
            MAGIC,
            VERSION,
            MessageType.WELCOME,
            0,
            self.session,
            n,
            self.regions,
            0,
            self.rate_hz,
            self.watchdog_s,
            self.session_timeout_s,
            self.max_age_s,
            *self.pose,
        )
        return head + np.ascontiguousarray(self.q, dtype="<f8").tobytes()


@dataclass(frozen=True)
class Reply:
    """The next joint command and what the step did (server to client).

    Attributes:
        session: The session id.
        seq: The sequence number of the command answered.
        timestamp_ns: The command's timestamp, echoed (the round trip is ``now - timestamp_ns``).
        flags: :class:`Status` bits.
        reason: :attr:`Reason.OK`, or why the command was rejected (with ``Status.REJECTED``).
        server_ns: Time the server spent on the command, from receipt to reply [ns].
        region: Index of the nearest singularity region, :data:`NO_REGION` if none.
        damping: The damping alpha of the last executed step.
        distance: The smallest singularity distance of the last executed step divided by its
            region's edge: 1 at the edge, 0 at the singularity, NaN if no region or no step yet.
        q: (n,) the joint command [rad or m]: the new one, or the unchanged one when rejected.
    """

    session: int
    seq: int
    timestamp_ns: int
    flags: Status
    reason: Reason
    server_ns: int
    region: int
    damping: float
    distance: float
    q: FloatArray

    @property
    def rejected(self) -> bool:
        """Whether the command was not executed."""
        return bool(self.flags & Status.REJECTED)

    @property
    def holding(self) -> bool:
        """Whether the watchdog hold was on when the command arrived."""
        return bool(self.flags & Status.WATCHDOG_HOLD)

    def encode(self) -> bytes:
        """The datagram."""
        n = int(self.q.shape[0])
        _check_n(n)
        head = REPLY_HEAD.pack(
            MAGIC,
            VERSION,
            MessageType.REPLY,
            0,
            self.session,
            int(self.flags),
            int(self.reason),
            n,
            self.seq,
            self.timestamp_ns,
            self.server_ns,
            self.region,
            self.damping,
            self.distance,
        )
        return head + np.ascontiguousarray(self.q, dtype="<f8").tobytes()


Message = Union[Hello, Bye, Command, Refused, Welcome, Reply]  # noqa: UP007 - a runtime alias on 3.10

_FIXED = {
    MessageType.HELLO: HELLO.size,
    MessageType.BYE: BYE.size,
    MessageType.COMMAND: COMMAND.size,
    MessageType.REFUSED: REFUSED.size,
}


def _prefix(data: bytes | bytearray | memoryview, nbytes: int) -> tuple[MessageType, Reason]:
    """Check the prefix; returns the type and :attr:`Reason.OK`, or a header reason."""
    if nbytes < PREFIX.size:
        return MessageType.HELLO, Reason.BAD_SIZE
    magic, version, kind, reserved = PREFIX.unpack_from(data)
    if magic != MAGIC:
        return MessageType.HELLO, Reason.BAD_MAGIC
    if version != VERSION:
        return MessageType.HELLO, Reason.BAD_VERSION
    try:
        mtype = MessageType(kind)
    except ValueError:
        return MessageType.HELLO, Reason.BAD_TYPE
    if reserved != 0:
        return mtype, Reason.BAD_HEADER
    return mtype, Reason.OK


def decode(data: bytes | bytearray | memoryview) -> Message:
    """Decode any packet (both directions).

    Raises:
        ProtocolError: a size, magic, version, type or header field that is wrong (``reason`` says
            which). The pose of a command is not checked (see :func:`pose_reason`).
    """
    nbytes = len(data)
    mtype, reason = _prefix(data, nbytes)
    if reason != Reason.OK:
        raise ProtocolError(reason, f"not a packet: {reason.name.lower()}")
    if mtype in _FIXED:
        if nbytes != _FIXED[mtype]:
            raise ProtocolError(Reason.BAD_SIZE, f"a {mtype.name} has {_FIXED[mtype]} bytes, got {nbytes}")
        if mtype in (MessageType.HELLO, MessageType.BYE):
            _, _, _, _, session, reserved, ts = HELLO.unpack_from(data)
            _check_session(session, reserved)
            return (Hello if mtype == MessageType.HELLO else Bye)(session, ts)
        if mtype == MessageType.COMMAND:
            _, _, _, _, session, reserved, seq, ts, *pose = COMMAND.unpack_from(data)
            _check_session(session, reserved)
            return Command(session, seq, ts, tuple(pose))
        _, _, _, _, session, code, seq = REFUSED.unpack_from(data)
        return Refused(session, seq, _reason(code))
    if mtype == MessageType.WELCOME:
        if nbytes < WELCOME_HEAD.size:
            raise ProtocolError(Reason.BAD_SIZE, f"a WELCOME has at least {WELCOME_HEAD.size} bytes")
        f = WELCOME_HEAD.unpack_from(data)
        session, n, regions, reserved = f[4:8]
        _check_n(n)
        if nbytes != welcome_size(n):
            raise ProtocolError(Reason.BAD_SIZE, f"a WELCOME for {n} joints has {welcome_size(n)} bytes")
        q = np.frombuffer(data, dtype="<f8", count=n, offset=WELCOME_HEAD.size).astype(float)
        return Welcome(session, f[8], f[9], f[10], f[11], regions, tuple(f[12:19]), q)
    if nbytes < REPLY_HEAD.size:
        raise ProtocolError(Reason.BAD_SIZE, f"a REPLY has at least {REPLY_HEAD.size} bytes")
    _, _, _, _, session, flags, code, n, seq, ts, server_ns, region, damping, distance = (
        REPLY_HEAD.unpack_from(data)
    )
    _check_n(n)
    if nbytes != reply_size(n):
        raise ProtocolError(Reason.BAD_SIZE, f"a REPLY for {n} joints has {reply_size(n)} bytes")
    q = np.frombuffer(data, dtype="<f8", count=n, offset=REPLY_HEAD.size).astype(float)
    return Reply(session, seq, ts, Status(flags), _reason(code), server_ns, region, damping, distance, q)


def _check_session(session: int, reserved: int) -> None:
    if session == 0 or reserved != 0:
        raise ProtocolError(Reason.BAD_HEADER, "session 0 or a reserved field that is not zero")


def _reason(code: int) -> Reason:
    try:
        return Reason(code)
    except ValueError:
        raise ProtocolError(Reason.BAD_HEADER, f"unknown reason code {code}") from None


# --- the server's per-packet path -------------------------------------------------------------


_CMD = int(MessageType.COMMAND)
_HELLO = int(MessageType.HELLO)
_BYE = int(MessageType.BYE)
_COMMAND_SIZE = COMMAND.size
_COMMAND_HEAD = struct.Struct(COMMAND.format[:9])  # the command's fields up to seq
_CLIENT_TYPES = frozenset((_HELLO, _CMD, _BYE))
_SERVER_TYPES = frozenset(int(t) for t in MessageType) - _CLIENT_TYPES


def parse_datagram(
    data: bytearray | memoryview, nbytes: int, T: FloatArray, max_position: float
) -> tuple[int, int, int, int, int]:
    """Check a datagram received by the server; write a command's pose into ``T``.

    Args:
        data: The receive buffer (at least ``nbytes`` long).
        nbytes: The datagram's size.
        T: (4, 4) C-contiguous, receives the pose of a command whose pose passed
            :func:`pose_reason` (untouched otherwise).
        max_position: See :func:`pose_reason` [m].

    Returns:
        ``(type, reason, session, seq, timestamp_ns)`` as ints: for a header fault the reason (1-5)
        and zeros; for a hello or bye ``seq = 0``; for a command the reason of its pose (0, 12, 13
        or 14), which the server reports only once the session and sequence checks pass.
    """
    if nbytes == _COMMAND_SIZE:  # the common case, in one unpack
        magic, version, kind, reserved, session, reserved2, seq, ts, x, y, z, qx, qy, qz, qw = (
            COMMAND.unpack_from(data)
        )
        if magic == MAGIC and version == VERSION and kind == _CMD:
            if reserved or reserved2 or not session:
                return _CMD, Reason.BAD_HEADER, 0, 0, 0
            reason = pose_reason(x, y, z, qx, qy, qz, qw, max_position)
            if not reason:
                pose_to_matrix_into(T, x, y, z, qx, qy, qz, qw)
            return _CMD, reason, session, seq, ts
    if nbytes < 8:
        return 0, Reason.BAD_SIZE, 0, 0, 0
    magic, version, kind, reserved = PREFIX.unpack_from(data)
    if magic != MAGIC:
        return 0, Reason.BAD_MAGIC, 0, 0, 0
    if version != VERSION:
        return 0, Reason.BAD_VERSION, 0, 0, 0
    if kind in _SERVER_TYPES or kind not in _CLIENT_TYPES:
        return 0, Reason.BAD_TYPE, 0, 0, 0
    if nbytes != (COMMAND.size if kind == _CMD else HELLO.size):
        return kind, Reason.BAD_SIZE, 0, 0, 0
    _, _, _, _, session, reserved2, ts = HELLO.unpack_from(data)
    if reserved or reserved2 or not session:
        return kind, Reason.BAD_HEADER, 0, 0, 0
    return kind, Reason.OK, session, 0, ts


def command_header(data: bytearray | memoryview, nbytes: int) -> tuple[int, int]:
    """``(session, seq)`` of a datagram whose size, prefix and type are those of a command, else ``(0, 0)``.

    Only these fields are read (the server's look-ahead over the datagrams waiting in its socket);
    :func:`parse_datagram` checks the rest.
    """
    if nbytes != _COMMAND_SIZE:
        return 0, 0
    magic, version, kind, _, session, _, seq = _COMMAND_HEAD.unpack_from(data)
    if magic != MAGIC or version != VERSION or kind != _CMD:
        return 0, 0
    return session, seq


class ReplyWriter:
    """A preallocated reply datagram for n joints: :attr:`q` is a view into it.

    Args:
        n: The number of joints.
    """

    def __init__(self, n: int) -> None:
        _check_n(n)
        self.n = n
        self.buffer = bytearray(reply_size(n))
        self.view = memoryview(self.buffer)
        self.q: FloatArray = np.frombuffer(self.buffer, dtype="<f8", count=n, offset=REPLY_HEAD.size)
        """(n,) the joint values sent; write them in place."""

    def pack(
        self,
        session: int,
        seq: int,
        timestamp_ns: int,
        flags: int,
        reason: int,
        server_ns: int,
        region: int,
        damping: float,
        distance: float,
    ) -> memoryview:
        """Fill in the head (``q`` as it stands) and return the datagram (a view of the buffer)."""
        REPLY_HEAD.pack_into(
            self.buffer,
            0,
            MAGIC,
            VERSION,
            MessageType.REPLY,
            0,
            session,
            flags,
            reason,
            self.n,
            seq,
            timestamp_ns,
            min(server_ns, 0xFFFFFFFF),
            region,
            damping,
            distance,
        )
        return self.view


def refused_datagram(session: int, seq: int, reason: Reason) -> bytes:
    """A ``REFUSED`` datagram (see :class:`Refused`)."""
    return REFUSED.pack(MAGIC, VERSION, MessageType.REFUSED, 0, session, reason, seq)


def check_pose_or_raise(pose: Pose, max_position: float = math.inf) -> None:
    """Raise :class:`~robustik.errors.InvalidInput` unless the wire pose passes :func:`pose_reason`."""
    reason = pose_reason(*pose, max_position)
    if reason != Reason.OK:
        raise InvalidInput(f"the pose {pose} is not valid: {reason.name.lower()}")
