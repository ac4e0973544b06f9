"""The teleoperation wire protocol: the one place that knows the packet layout (see docs/protocol.md).

Every packet is a single UDP datagram, little-endian, of a fixed size for its type (the reply, the
welcome and a sync end with the ``n`` joint values, ``n`` fixed for a server). Every packet starts
with the same 8-byte prefix: the magic ``b"RKTP"``, the version (1 or 2), the message type and two
reserved zero bytes.

Client to server: ``HELLO`` (start a session), ``COMMAND`` (a master pose), ``BYE`` (end the session);
in version 2 also ``MASKED`` (a pose and the task's six row weights), ``TWIST`` (a velocity held over
one period, in the tool, base or aligned frame), ``SYNC`` (the arm's measured joints) and ``HOLD``
(decelerate). Server to client: ``WELCOME`` (the session is yours: rates, timeouts, the arm's pose
and q), ``REPLY`` (the next joint command and the status of the step; in version 2 also the joint
velocity command) and ``REFUSED`` (a hello or command that belongs to no session of yours).

**Versions.** The server answers each packet in that packet's version, with that version's layout:
a version-1 client is served exactly as before version 2 existed. The new command kinds exist only
in version 2 (sent as version 1 they are ``BAD_TYPE``); a client that says ``HELLO`` in version 2
gets a version-2 ``WELCOME``, which states that the server speaks it (a server of version 1 only
drops the hello as ``BAD_VERSION``).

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
from robustik.masks import mask_is_valid
from robustik.spatial import FloatArray, validate_pose

__all__ = [
    "BYE",
    "COMMAND",
    "FRAMES",
    "HELLO",
    "HOLD",
    "LATEST_VERSION",
    "MAGIC",
    "MASKED",
    "MAX_JOINTS",
    "NO_REGION",
    "PREFIX",
    "QUATERNION_TOL",
    "REFUSED",
    "REPLY_HEAD",
    "SYNC_HEAD",
    "TWIST",
    "VERSION",
    "VERSIONS",
    "WELCOME_HEAD",
    "Bye",
    "Command",
    "CommandInputs",
    "Hello",
    "Hold",
    "MaskedCommand",
    "Message",
    "MessageType",
    "ProtocolError",
    "Reason",
    "Refused",
    "Reply",
    "ReplyWriter",
    "Status",
    "Sync",
    "Twist",
    "Welcome",
    "check_pose_or_raise",
    "command_header",
    "decode",
    "mask_reason",
    "matrix_to_pose",
    "parse_datagram",
    "parse_datagram_v2",
    "pose_reason",
    "pose_to_matrix_into",
    "refused_datagram",
    "reply_size",
    "sync_size",
    "welcome_size",
]

MAGIC = b"RKTP"
VERSION = 1
"""The first version: HELLO, COMMAND and BYE, and their answers."""
LATEST_VERSION = 2
"""The version with the command kinds MASKED, TWIST, SYNC and HOLD, and the velocity in the reply."""
VERSIONS = (1, 2)
"""The versions a server speaks; it answers each packet in the packet's version."""
FRAMES = ("tool", "base", "aligned")
"""The frame of a TWIST by its code (0, 1, 2): see :meth:`robustik.controller.Controller.step_twist`."""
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
    MASKED = 0x04
    """A pose and the task's row weights (version 2)."""
    TWIST = 0x05
    """A twist held over one period (version 2)."""
    SYNC = 0x06
    """The arm's measured joints (version 2)."""
    HOLD = 0x07
    """Decelerate within the acceleration limits (version 2)."""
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
    HELD = 64
    """The step was a hold: the arm decelerates within its acceleration limits (a HOLD command, or
    the server's own steps while the watchdog holds). Version 2 replies only."""
    SYNCED = 128
    """The joint command was set to the measured joints of a SYNC (a re-seed, not a step). Version 2
    replies only."""


class Reason(enum.IntEnum):
    """Why a datagram was not executed; the server counts every datagram it drops by reason.

    1-7 and 17 are dropped silently (no answer), 8-9 are answered with ``REFUSED`` (a ``BYE`` is
    never answered), 10-16 and 18-20 with a ``REPLY`` that has :attr:`Status.REJECTED` set and the
    unchanged q.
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
    """NaN or inf in the pose (or the twist, or the measured joints of a sync)."""
    NOT_UNIT_QUATERNION = 13
    OUT_OF_RANGE = 14
    """The position is farther from the base than the server's ``max_position`` (for a twist: the
    commanded position moved by it could be, or it turns by more than half a turn in one period)."""
    RATE_LIMITED = 15
    """Commands arrive faster than the control rate (beyond the burst allowance)."""
    INVALID_POSE = 16
    """The controller refused the pose (it should not happen once the checks above pass)."""
    SUPERSEDED = 17
    """A newer command of the same session and sender was already waiting behind it: only the
    newest of the commands that queued up while the server was busy is executed."""
    BAD_FRAME = 18
    """A twist's frame code is not one of :data:`FRAMES`."""
    BAD_MASK = 19
    """A task mask that breaks the controller's rule (:func:`robustik.masks.mask_is_valid`)."""
    OUTSIDE_LIMITS = 20
    """A sync's measured joints are further outside the joint limits than the server's tolerance."""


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
(u32), region (u8), 3 pad bytes, damping, distance; then n doubles q (version 1: 56 + 8 n bytes),
and in version 2 n doubles more, the joint velocity command (56 + 16 n bytes)."""
MASKED = struct.Struct("<4sBBHIIQQ7d6d")
"""Version 2: a COMMAND's fields, then the task's six row weights (position rows first): 136 bytes."""
TWIST = struct.Struct("<4sBBHIBBHQQ6d")
"""Version 2: prefix, session, frame (u8, an index into :data:`FRAMES`), reserved (u8, 0), reserved
(u16, 0), seq, timestamp, vx vy vz [m/s] wx wy wz [rad/s]: 80 bytes."""
SYNC_HEAD = struct.Struct("<4sBBHIBBHQQ")
"""Version 2: prefix, session, n (u8), reserved (u8, 0), reserved (u16, 0), seq, timestamp; then n
doubles, the measured joints [rad or m]: 32 + 8 n bytes."""
HOLD = struct.Struct("<4sBBHIIQQ")
"""Version 2: prefix, session, reserved (u32, 0), seq, timestamp: 32 bytes."""


def reply_size(n: int, version: int = VERSION) -> int:
    """Size of a reply for n joints in ``version`` [bytes]."""
    return REPLY_HEAD.size + (16 if version >= 2 else 8) * n


def sync_size(n: int) -> int:
    """Size of a SYNC for n joints [bytes]."""
    return SYNC_HEAD.size + 8 * n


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


def mask_reason(w0: float, w1: float, w2: float, w3: float, w4: float, w5: float) -> Reason:
    """Check a task mask by the controller's rule (:func:`robustik.masks.mask_is_valid`).

    Returns:
        :attr:`Reason.OK` or :attr:`Reason.BAD_MASK`.
    """
    return Reason.OK if mask_is_valid((w0, w1, w2, w3, w4, w5)) else Reason.BAD_MASK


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
    version: int = VERSION
    """The version the client speaks; the welcome comes in it."""

    def encode(self) -> bytes:
        """The datagram."""
        return HELLO.pack(MAGIC, self.version, MessageType.HELLO, 0, self.session, 0, self.timestamp_ns)


@dataclass(frozen=True)
class Bye:
    """End the session (client to server; not answered)."""

    session: int
    timestamp_ns: int
    version: int = VERSION

    def encode(self) -> bytes:
        """The datagram."""
        return BYE.pack(MAGIC, self.version, MessageType.BYE, 0, self.session, 0, self.timestamp_ns)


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
    version: int = VERSION

    def encode(self) -> bytes:
        """The datagram (the pose is not checked: the server does that)."""
        return COMMAND.pack(
            MAGIC,
            self.version,
            MessageType.COMMAND,
            0,
            self.session,
            0,
            self.seq,
            self.timestamp_ns,
            *self.pose,
        )


Weights = tuple[float, float, float, float, float, float]


@dataclass(frozen=True)
class MaskedCommand:
    """A master pose with the task's row weights for this command (client to server, version 2).

    Attributes:
        session: The session id of the welcome.
        seq: Sequence number (shared by every command kind of the session).
        timestamp_ns: The sender's clock when the pose was sampled [ns], non-decreasing.
        pose: (x, y, z, qx, qy, qz, qw), as :class:`Command`'s.
        mask: (6,) row weights, position rows first: finite, >= 0, one > 0 (e.g. ``(1, 1, 1, 0,
            0, 0)``: position only). See the controller's ``task_mask``.
    """

    session: int
    seq: int
    timestamp_ns: int
    pose: Pose
    mask: Weights

    def encode(self) -> bytes:
        """The datagram (nothing is checked: the server does that)."""
        return MASKED.pack(
            MAGIC,
            LATEST_VERSION,
            MessageType.MASKED,
            0,
            self.session,
            0,
            self.seq,
            self.timestamp_ns,
            *self.pose,
            *self.mask,
        )


@dataclass(frozen=True)
class Twist:
    """A twist held over one control period (client to server, version 2).

    Attributes:
        session: The session id of the welcome.
        seq: Sequence number.
        timestamp_ns: The sender's clock when the twist was sampled [ns].
        twist: (vx, vy, vz, wx, wy, wz) [m/s, rad/s]: integrated on the commanded pose.
        frame: An index into :data:`FRAMES`: 0 tool, 1 base, 2 aligned.
    """

    session: int
    seq: int
    timestamp_ns: int
    twist: Weights
    frame: int

    def encode(self) -> bytes:
        """The datagram (nothing is checked: the server does that)."""
        return TWIST.pack(
            MAGIC,
            LATEST_VERSION,
            MessageType.TWIST,
            0,
            self.session,
            self.frame,
            0,
            0,
            self.seq,
            self.timestamp_ns,
            *self.twist,
        )


@dataclass(frozen=True)
class Sync:
    """The arm's measured joints: re-seed the controller from them (client to server, version 2).

    Attributes:
        session: The session id of the welcome.
        seq: Sequence number.
        timestamp_ns: The sender's clock when the joints were measured [ns].
        q: (n,) the measured joints [rad or m]; n must be the server's.
    """

    session: int
    seq: int
    timestamp_ns: int
    q: FloatArray

    def encode(self) -> bytes:
        """The datagram (nothing is checked: the server does that)."""
        n = int(self.q.shape[0])
        _check_n(n)
        head = SYNC_HEAD.pack(
            MAGIC, LATEST_VERSION, MessageType.SYNC, 0, self.session, n, 0, 0, self.seq, self.timestamp_ns
        )
        return head + np.ascontiguousarray(self.q, dtype="<f8").tobytes()


@dataclass(frozen=True)
class Hold:
    """One cycle that decelerates the arm within its acceleration limits (client to server, version 2)."""

    session: int
    seq: int
    timestamp_ns: int

    def encode(self) -> bytes:
        """The datagram."""
        return HOLD.pack(
            MAGIC, LATEST_VERSION, MessageType.HOLD, 0, self.session, 0, self.seq, self.timestamp_ns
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
    version: int = VERSION

    def encode(self) -> bytes:
        """The datagram."""
        return REFUSED.pack(MAGIC, self.version, MessageType.REFUSED, 0, self.session, self.reason, self.seq)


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
        version: The hello's version, which the server speaks: the session's replies come in it.
    """

    session: int
    rate_hz: float
    watchdog_s: float
    session_timeout_s: float
    max_age_s: float
    regions: int
    pose: Pose
    q: FloatArray
    version: int = VERSION

    def encode(self) -> bytes:
        """The datagram."""
        n = int(self.q.shape[0])
        _check_n(n)
        head = WELCOME_HEAD.pack(
            MAGIC,
            self.version,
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
        version: The version of the command answered.
        velocity: (n,) the joint velocity command ``dq / dt`` [rad/s or m/s] of the last step
            (version 2; ``None`` in version 1).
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
    version: int = VERSION
    velocity: FloatArray | None = None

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
            self.version,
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
        tail = np.ascontiguousarray(self.q, dtype="<f8").tobytes()
        if self.version >= 2:
            v = np.zeros(n) if self.velocity is None else self.velocity
            tail += np.ascontiguousarray(v, dtype="<f8").reshape(n).tobytes()
        return head + tail


Message = Union[  # noqa: UP007 - a runtime alias on 3.10
    Hello, Bye, Command, MaskedCommand, Twist, Sync, Hold, Refused, Welcome, Reply
]

_FIXED = {
    MessageType.HELLO: HELLO.size,
    MessageType.BYE: BYE.size,
    MessageType.COMMAND: COMMAND.size,
    MessageType.REFUSED: REFUSED.size,
}
_FIXED_V2 = {
    **_FIXED,
    MessageType.MASKED: MASKED.size,
    MessageType.TWIST: TWIST.size,
    MessageType.HOLD: HOLD.size,
}
_V2_ONLY = frozenset((MessageType.MASKED, MessageType.TWIST, MessageType.SYNC, MessageType.HOLD))


def _prefix(data: bytes | bytearray | memoryview, nbytes: int) -> tuple[MessageType, Reason, int]:
    """Check the prefix; returns the type, :attr:`Reason.OK` (or a header reason) and the version."""
    if nbytes < PREFIX.size:
        return MessageType.HELLO, Reason.BAD_SIZE, 0
    magic, version, kind, reserved = PREFIX.unpack_from(data)
    if magic != MAGIC:
        return MessageType.HELLO, Reason.BAD_MAGIC, 0
    if version not in VERSIONS:
        return MessageType.HELLO, Reason.BAD_VERSION, 0
    try:
        mtype = MessageType(kind)
    except ValueError:
        return MessageType.HELLO, Reason.BAD_TYPE, 0
    if version < LATEST_VERSION and mtype in _V2_ONLY:
        return MessageType.HELLO, Reason.BAD_TYPE, 0
    if reserved != 0:
        return mtype, Reason.BAD_HEADER, version
    return mtype, Reason.OK, version


def decode(data: bytes | bytearray | memoryview) -> Message:
    """Decode any packet (both directions, both versions).

    Raises:
        ProtocolError: a size, magic, version, type or header field that is wrong (``reason`` says
            which). The payload of a command (pose, mask, twist and frame, measured joints) is not
            checked (see :func:`pose_reason`, :func:`mask_reason` and the server).
    """
    nbytes = len(data)
    mtype, reason, version = _prefix(data, nbytes)
    if reason != Reason.OK:
        raise ProtocolError(reason, f"not a packet: {reason.name.lower()}")
    fixed = _FIXED_V2 if version >= 2 else _FIXED
    if mtype in fixed:
        if nbytes != fixed[mtype]:
            raise ProtocolError(Reason.BAD_SIZE, f"a {mtype.name} has {fixed[mtype]} bytes, got {nbytes}")
        if mtype in (MessageType.HELLO, MessageType.BYE):
            _, _, _, _, session, reserved, ts = HELLO.unpack_from(data)
            _check_session(session, reserved)
            return (Hello if mtype == MessageType.HELLO else Bye)(session, ts, version)
        if mtype == MessageType.COMMAND:
            _, _, _, _, session, reserved, seq, ts, *pose = COMMAND.unpack_from(data)
            _check_session(session, reserved)
            return Command(session, seq, ts, tuple(pose), version)
        if mtype == MessageType.MASKED:
            _, _, _, _, session, reserved, seq, ts, *fields = MASKED.unpack_from(data)
            _check_session(session, reserved)
            return MaskedCommand(session, seq, ts, tuple(fields[:7]), tuple(fields[7:]))
        if mtype == MessageType.TWIST:
            _, _, _, _, session, frame, r1, r2, seq, ts, *twist = TWIST.unpack_from(data)
            _check_session(session, r1 | r2)
            return Twist(session, seq, ts, tuple(twist), frame)
        if mtype == MessageType.HOLD:
            _, _, _, _, session, reserved, seq, ts = HOLD.unpack_from(data)
            _check_session(session, reserved)
            return Hold(session, seq, ts)
        _, _, _, _, session, code, seq = REFUSED.unpack_from(data)
        return Refused(session, seq, _reason(code), version)
    if mtype == MessageType.SYNC:
        if nbytes < SYNC_HEAD.size:
            raise ProtocolError(Reason.BAD_SIZE, f"a SYNC has at least {SYNC_HEAD.size} bytes")
        _, _, _, _, session, n, r1, r2, seq, ts = SYNC_HEAD.unpack_from(data)
        _check_session(session, r1 | r2)
        _check_n(n)
        if nbytes != sync_size(n):
            raise ProtocolError(Reason.BAD_SIZE, f"a SYNC for {n} joints has {sync_size(n)} bytes")
        q = np.frombuffer(data, dtype="<f8", count=n, offset=SYNC_HEAD.size).astype(float)
        return Sync(session, seq, ts, q)
    if mtype == MessageType.WELCOME:
        if nbytes < WELCOME_HEAD.size:
            raise ProtocolError(Reason.BAD_SIZE, f"a WELCOME has at least {WELCOME_HEAD.size} bytes")
        f = WELCOME_HEAD.unpack_from(data)
        session, n, regions, reserved = f[4:8]
        _check_n(n)
        if nbytes != welcome_size(n):
            raise ProtocolError(Reason.BAD_SIZE, f"a WELCOME for {n} joints has {welcome_size(n)} bytes")
        q = np.frombuffer(data, dtype="<f8", count=n, offset=WELCOME_HEAD.size).astype(float)
        return Welcome(session, f[8], f[9], f[10], f[11], regions, tuple(f[12:19]), q, version)
    if nbytes < REPLY_HEAD.size:
        raise ProtocolError(Reason.BAD_SIZE, f"a REPLY has at least {REPLY_HEAD.size} bytes")
    _, _, _, _, session, flags, code, n, seq, ts, server_ns, region, damping, distance = (
        REPLY_HEAD.unpack_from(data)
    )
    _check_n(n)
    if nbytes != reply_size(n, version):
        raise ProtocolError(
            Reason.BAD_SIZE, f"a version-{version} REPLY for {n} joints has {reply_size(n, version)} bytes"
        )
    q = np.frombuffer(data, dtype="<f8", count=n, offset=REPLY_HEAD.size).astype(float)
    velocity = None
    if version >= 2:
        velocity = np.frombuffer(data, dtype="<f8", count=n, offset=REPLY_HEAD.size + 8 * n).astype(float)
    return Reply(
        session,
        seq,
        ts,
        Status(flags),
        _reason(code),
        server_ns,
        region,
        damping,
        distance,
        q,
        version,
        velocity,
    )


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
_MASKED = int(MessageType.MASKED)
_TWIST = int(MessageType.TWIST)
_SYNC = int(MessageType.SYNC)
_HOLD = int(MessageType.HOLD)
_COMMAND_SIZE = COMMAND.size
_MASKED_SIZE = MASKED.size
_COMMAND_HEAD = struct.Struct(COMMAND.format[:9])  # the command's fields up to seq
_CLIENT_TYPES = frozenset((_HELLO, _CMD, _BYE))
_CLIENT_TYPES_V2 = _CLIENT_TYPES | {_MASKED, _TWIST, _SYNC, _HOLD}
_SERVER_TYPES = frozenset(int(t) for t in MessageType) - _CLIENT_TYPES_V2
_V2_SIZES = {_HELLO: HELLO.size, _BYE: BYE.size, _CMD: COMMAND.size, _MASKED: MASKED.size}
_V2_SIZES.update({_TWIST: TWIST.size, _HOLD: HOLD.size})


def parse_datagram(
    data: bytearray | memoryview, nbytes: int, T: FloatArray, max_position: float
) -> tuple[int, int, int, int, int]:
    """Check a datagram received by the server; write a command's pose into ``T``.

    This is the path of version 1 (a datagram of another version gets :attr:`Reason.BAD_VERSION`:
    the server hands version 2 to :func:`parse_datagram_v2`).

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


class CommandInputs:
    """The buffers :func:`parse_datagram_v2` writes a version-2 command's payload into.

    Args:
        n: The server's number of joints (the size of a SYNC).
    """

    def __init__(self, n: int) -> None:
        _check_n(n)
        self.T: FloatArray = np.eye(4)
        """(4, 4) the pose of a COMMAND or MASKED."""
        self.mask: FloatArray = np.ones(6)
        """(6,) the row weights of a MASKED."""
        self.twist: FloatArray = np.zeros(6)
        """(6,) the twist of a TWIST [m/s, rad/s]."""
        self.frame = 0
        """The frame code of a TWIST (an index into :data:`FRAMES`)."""
        self.q: FloatArray = np.zeros(n)
        """(n,) the measured joints of a SYNC."""


def parse_datagram_v2(
    data: bytearray | memoryview, nbytes: int, inputs: CommandInputs, max_position: float
) -> tuple[int, int, int, int, int]:
    """Check a version-2 datagram received by the server; write a command's payload into ``inputs``.

    Args:
        data: The receive buffer (at least ``nbytes`` long).
        nbytes: The datagram's size.
        inputs: Receives the payload of a command whose payload passed its checks (each buffer
            untouched otherwise): the pose (:func:`pose_reason`), the mask (:func:`mask_reason`),
            the twist (finite) and its frame (one of :data:`FRAMES`), the measured joints (finite;
            the server checks the limits).
        max_position: See :func:`pose_reason` [m].

    Returns:
        As :func:`parse_datagram`: ``(type, reason, session, seq, timestamp_ns)``; for a command the
        reason of its payload (0, 12, 13, 14, 18 or 19), reported once the session and sequence
        checks pass. A SYNC whose ``n`` is not the server's is ``BAD_SIZE``.
    """
    if nbytes < 8:
        return 0, Reason.BAD_SIZE, 0, 0, 0
    magic, version, kind, reserved = PREFIX.unpack_from(data)
    if magic != MAGIC:
        return 0, Reason.BAD_MAGIC, 0, 0, 0
    if version != LATEST_VERSION:
        return 0, Reason.BAD_VERSION, 0, 0, 0
    if kind in _SERVER_TYPES or kind not in _CLIENT_TYPES_V2:
        return 0, Reason.BAD_TYPE, 0, 0, 0
    n = inputs.q.shape[0]
    if nbytes != (SYNC_HEAD.size + 8 * n if kind == _SYNC else _V2_SIZES[kind]):
        return kind, Reason.BAD_SIZE, 0, 0, 0
    if kind == _HELLO or kind == _BYE:
        _, _, _, _, session, reserved2, ts = HELLO.unpack_from(data)
        if reserved or reserved2 or not session:
            return kind, Reason.BAD_HEADER, 0, 0, 0
        return kind, Reason.OK, session, 0, ts
    if kind == _CMD or kind == _MASKED:
        fields = (MASKED if kind == _MASKED else COMMAND).unpack_from(data)
        session, reserved2, seq, ts = fields[4:8]
        if reserved or reserved2 or not session:
            return kind, Reason.BAD_HEADER, 0, 0, 0
        x, y, z, qx, qy, qz, qw = fields[8:15]
        reason = pose_reason(x, y, z, qx, qy, qz, qw, max_position)
        if not reason and kind == _MASKED:
            reason = mask_reason(*fields[15:21])
        if not reason:
            pose_to_matrix_into(inputs.T, x, y, z, qx, qy, qz, qw)
            if kind == _MASKED:
                inputs.mask[:] = fields[15:21]
        return kind, reason, session, seq, ts
    if kind == _TWIST:
        _, _, _, _, session, frame, r1, r2, seq, ts, *twist = TWIST.unpack_from(data)
        if reserved or r1 or r2 or not session:
            return kind, Reason.BAD_HEADER, 0, 0, 0
        if not all(math.isfinite(v) for v in twist):
            return kind, Reason.NONFINITE, session, seq, ts
        if frame >= len(FRAMES):
            return kind, Reason.BAD_FRAME, session, seq, ts
        inputs.twist[:] = twist
        inputs.frame = frame
        return kind, Reason.OK, session, seq, ts
    if kind == _SYNC:
        _, _, _, _, session, count, r1, r2, seq, ts = SYNC_HEAD.unpack_from(data)
        if count != n:
            return kind, Reason.BAD_SIZE, 0, 0, 0
        if reserved or r1 or r2 or not session:
            return kind, Reason.BAD_HEADER, 0, 0, 0
        q = np.frombuffer(data, dtype="<f8", count=n, offset=SYNC_HEAD.size)
        if not np.all(np.isfinite(q)):
            return kind, Reason.NONFINITE, session, seq, ts
        inputs.q[:] = q
        return kind, Reason.OK, session, seq, ts
    _, _, _, _, session, reserved2, seq, ts = HOLD.unpack_from(data)
    if reserved or reserved2 or not session:
        return kind, Reason.BAD_HEADER, 0, 0, 0
    return kind, Reason.OK, session, seq, ts


def command_header(data: bytearray | memoryview, nbytes: int) -> tuple[int, int]:
    """``(session, seq)`` of a datagram that looks like a pose command, else ``(0, 0)``.

    A pose command is a COMMAND (version 1 or 2) or a MASKED (version 2): their size, prefix and
    type are checked, and only these fields read (the server's look-ahead over the datagrams
    waiting in its socket, to supersede stale poses); :func:`parse_datagram` checks the rest.
    Twists, syncs and holds are never superseded (each one counts).
    """
    if nbytes != _COMMAND_SIZE and nbytes != _MASKED_SIZE:
        return 0, 0
    magic, version, kind, _, session, _, seq = _COMMAND_HEAD.unpack_from(data)
    if magic != MAGIC:
        return 0, 0
    if nbytes == _COMMAND_SIZE:
        if kind != _CMD or version not in VERSIONS:
            return 0, 0
    elif kind != _MASKED or version != LATEST_VERSION:
        return 0, 0
    return session, seq


class ReplyWriter:
    """A preallocated reply datagram for n joints: :attr:`q` (and :attr:`velocity`) are views into it.

    Args:
        n: The number of joints.
        version: The version of the replies (2 carries the joint velocity command).
    """

    def __init__(self, n: int, version: int = VERSION) -> None:
        _check_n(n)
        if version not in VERSIONS:
            raise ProtocolError(Reason.BAD_VERSION, f"no version {version}: {VERSIONS}")
        self.n = n
        self.version = version
        self.buffer = bytearray(reply_size(n, version))
        self.view = memoryview(self.buffer)
        self.q: FloatArray = np.frombuffer(self.buffer, dtype="<f8", count=n, offset=REPLY_HEAD.size)
        """(n,) the joint values sent; write them in place."""
        self.velocity: FloatArray | None = None
        """(n,) the joint velocity command sent (version 2; ``None`` in version 1)."""
        if version >= 2:
            self.velocity = np.frombuffer(self.buffer, dtype="<f8", count=n, offset=REPLY_HEAD.size + 8 * n)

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
            self.version,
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


def refused_datagram(session: int, seq: int, reason: Reason, version: int = VERSION) -> bytes:
    """A ``REFUSED`` datagram (see :class:`Refused`)."""
    return REFUSED.pack(MAGIC, version, MessageType.REFUSED, 0, session, reason, seq)


def check_pose_or_raise(pose: Pose, max_position: float = math.inf) -> None:
    """Raise :class:`~robustik.errors.InvalidInput` unless the wire pose passes :func:`pose_reason`."""
    reason = pose_reason(*pose, max_position)
    if reason != Reason.OK:
        raise InvalidInput(f"the pose {pose} is not valid: {reason.name.lower()}")
