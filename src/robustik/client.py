"""A teleoperation client: send master poses to a :class:`~robustik.server.TeleopServer`, get q back.

::

    from robustik.client import TeleopClient

    with TeleopClient("127.0.0.1", 9870) as client:
        welcome = client.hello()          # the arm's current pose: start the master there
        reply = client.send(T)            # T: (4, 4) target pose, or (x, y, z, qx, qy, qz, qw)
        reply.q, reply.flags, reply.distance, reply.velocity
        client.send(T, mask=(1, 1, 1, 0, 0, 0))          # position only, this command
        client.send_twist([0.05, 0, 0, 0, 0, 0], "tool")  # 5 cm/s along the tool's x, one period
        client.sync(q_measured)                           # the arm's measured joints
        client.hold()                                     # one decelerating cycle

One command is in flight at a time: :meth:`TeleopClient.send` waits for its reply (up to
``timeout``) and discards replies to older commands. Errors are typed (:class:`TeleopError` and its
subclasses). :attr:`TeleopClient.counters` counts what became of every command sent, so that a
loss is never silent: together with the server's counters it says where each one went.

The client speaks version 2 of the protocol by default (every command kind, the joint velocity in
the reply); ``TeleopClient(..., version=1)`` talks to a server that only knows version 1 (poses
only: the other kinds raise :class:`TeleopError`).
"""

from __future__ import annotations

import math
import secrets
import socket
import time

import numpy as np
import numpy.typing as npt

from robustik.errors import InvalidInput, RobustikError
from robustik.protocol import (
    COMMAND,
    FRAMES,
    LATEST_VERSION,
    MAGIC,
    VERSIONS,
    Bye,
    Hello,
    Hold,
    MaskedCommand,
    MessageType,
    Pose,
    ProtocolError,
    Reason,
    Refused,
    Reply,
    Sync,
    Twist,
    Welcome,
    check_pose_or_raise,
    decode,
    mask_reason,
    matrix_to_pose,
)

__all__ = [
    "COUNTERS",
    "CommandRejected",
    "SessionLost",
    "SessionRefused",
    "TeleopClient",
    "TeleopError",
    "TeleopTimeout",
]


COUNTERS = ("sent", "answered", "rejected", "refused", "timeouts", "send_errors", "late_replies", "ignored")
"""The client's counters: commands ``sent``, each of which ends as exactly one of ``answered``
(executed), ``rejected`` (answered, not executed), ``refused`` (no session), ``timeouts`` (no answer
in time) or ``send_errors`` (the socket refused it); and the datagrams that answered nothing being
waited for: ``late_replies`` (to commands that had timed out) and ``ignored`` (anything else)."""


class TeleopError(RobustikError):
    """Base class of the client's errors."""


class TeleopTimeout(TeleopError, TimeoutError):
    """No answer within the timeout (the server is down, or dropped the packet)."""


class SessionRefused(TeleopError):
    """The server serves another sender (``BUSY``) or refused the hello.

    Attributes:
        reason: The server's :class:`~robustik.protocol.Reason`.
    """

    def __init__(self, reason: Reason, message: str) -> None:
        self.reason = reason
        super().__init__(message)


class SessionLost(SessionRefused):
    """The server no longer knows this session (it timed out or the server restarted): hello again."""


class CommandRejected(TeleopError):
    """The server answered but did not execute the command.

    Attributes:
        reply: The reply (``reply.reason`` says why; ``reply.q`` is the unchanged command).
    """

    def __init__(self, reply: Reply) -> None:
        self.reply = reply
        super().__init__(f"the server rejected command {reply.seq}: {reply.reason.name.lower()}")


class TeleopClient:
    """A UDP client of the teleoperation server.

    Args:
        host: The server's address.
        port: The server's port.
        timeout: How long :meth:`send` and :meth:`hello` wait for an answer [s].
        session: The session id (random when ``None``), != 0.
        version: The protocol version spoken (:data:`~robustik.protocol.VERSIONS`); 1 for a
            server that knows only version 1.

    Raises:
        InvalidInput: timeout not finite and > 0, session out of range, or an unknown version.
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 9870,
        *,
        timeout: float = 0.1,  # [s]
        session: int | None = None,
        version: int = LATEST_VERSION,
    ) -> None:
        if not (math.isfinite(timeout) and timeout > 0):
            raise InvalidInput(f"timeout must be finite and > 0, got {timeout}")
        if version not in VERSIONS:
            raise InvalidInput(f"version must be one of {VERSIONS}, got {version!r}")
        self.version = int(version)
        self.session = (secrets.randbits(32) or 1) if session is None else int(session)
        if not 0 < self.session < 2**32:
            raise InvalidInput(f"session must be in [1, 2**32), got {session}")
        self.timeout = float(timeout)
        self.seq = 0
        self.welcome: Welcome | None = None
        self.last_rtt_ns = 0
        """Round trip of the last :meth:`send` [ns]."""
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        self._sock.connect((host, port))  # receive from the server only
        self._sock.settimeout(self.timeout)
        self._rx = bytearray(2048)
        self._tx = bytearray(COMMAND.size)
        self.counters = dict.fromkeys(COUNTERS, 0)
        """What became of the commands sent (see :data:`COUNTERS`); ``sent`` is the sum of the
        first five."""

    def drain(self) -> int:
        """Read the datagrams already waiting, without waiting for more; the late replies among them.

        Late replies are those to commands that :meth:`send` gave up on (counted in
        ``counters["late_replies"]``); :meth:`close` drains first, so its counts are final.
        """
        late = self.counters["late_replies"]
        self._sock.setblocking(False)
        try:
            while True:
                try:
                    nbytes = self._sock.recv_into(self._rx)
                except OSError:  # nothing more (BlockingIOError), or an ICMP error: done
                    break
                try:
                    msg = decode(memoryview(self._rx)[:nbytes])
                except ProtocolError:
                    self.counters["ignored"] += 1
                    continue
                self._count_stray(msg)
        finally:
            self._sock.settimeout(self.timeout)
        return self.counters["late_replies"] - late

    def _count_stray(self, msg: object) -> None:
        """Count a datagram that answers nothing being waited for."""
        if isinstance(msg, Reply) and msg.session == self.session and msg.seq < self.seq:
            self.counters["late_replies"] += 1
        elif not isinstance(msg, Welcome) or msg.session != self.session:  # a repeated welcome is no news
            self.counters["ignored"] += 1

    def close(self) -> None:
        """Say bye (if in a session) and close the socket."""
        self.drain()
        if self.welcome is not None:
            try:
                self._sock.send(Bye(self.session, time.perf_counter_ns(), self.version).encode())
            except OSError:
                pass
            self.welcome = None
        self._sock.close()

    def __enter__(self) -> TeleopClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def hello(self, *, retries: int = 3) -> Welcome:
        """Start (or restart) the session; returns the server's welcome.

        Args:
            retries: Hellos sent before giving up, one per timeout.

        Raises:
            SessionRefused: another sender holds the session.
            TeleopTimeout: no answer.
        """
        packet = Hello(self.session, time.perf_counter_ns(), self.version).encode()
        for _ in range(max(1, retries)):
            self._sock_send(packet)
            deadline = time.perf_counter() + self.timeout
            while True:
                msg = self._receive(deadline)
                if msg is None:
                    break
                if isinstance(msg, Welcome) and msg.session == self.session and msg.version == self.version:
                    self.welcome = msg
                    self.seq = 0
                    return msg
                if isinstance(msg, Refused) and msg.session == self.session and msg.seq == 0:
                    raise SessionRefused(
                        msg.reason, f"the server refused the session: {msg.reason.name.lower()}"
                    )
                self._count_stray(msg)
        raise TeleopTimeout(f"no welcome from the server within {retries} x {self.timeout} s")

    def send(
        self, pose: npt.ArrayLike, *, mask: npt.ArrayLike | None = None, timestamp_ns: int | None = None
    ) -> Reply:
        """Send one command and wait for its reply.

        Args:
            pose: A (4, 4) rigid transform, or the 7 numbers (x, y, z, qx, qy, qz, qw), in the
                robot's base frame [m].
            mask: (6,) the task's row weights for this command (position rows first; finite, >= 0,
                one > 0), sent as a MASKED command (version 2); default the server's mask.
            timestamp_ns: The sampling time of the pose on the sender's clock [ns]; default now
                (``time.perf_counter_ns``).

        Returns:
            The executed command's reply.

        Raises:
            InvalidInput: the pose is not finite, not a rigid transform or not a unit quaternion,
                or a bad mask (nothing is sent).
            TeleopError: a mask in version 1.
            CommandRejected: the server answered without executing it.
            SessionLost: the server does not know the session (call :meth:`hello`).
            SessionRefused: another sender holds the session.
            TeleopTimeout: no reply within the timeout.
        """
        fields = _pose_fields(pose)
        weights = None if mask is None else _mask_fields(mask)
        if weights is not None:
            self._require_version(2, "a masked command")
        if self.welcome is None:
            self.hello()
        seq = self.seq + 1
        ts = time.perf_counter_ns() if timestamp_ns is None else int(timestamp_ns)
        if weights is None:
            COMMAND.pack_into(
                self._tx, 0, MAGIC, self.version, MessageType.COMMAND, 0, self.session, 0, seq, ts, *fields
            )
            return self._exchange(self._tx, seq)
        return self._exchange(MaskedCommand(self.session, seq, ts, fields, weights).encode(), seq)

    def send_twist(
        self,
        twist: npt.ArrayLike,
        frame: str = "tool",
        *,
        timestamp_ns: int | None = None,
    ) -> Reply:
        """Send a twist (version 2): the commanded pose moves by it over one control period.

        Args:
            twist: (6,) ``[v; w]`` [m/s; rad/s].
            frame: ``"tool"``, ``"base"`` or ``"aligned"`` (see
                :meth:`robustik.controller.Controller.step_twist`).
            timestamp_ns: As :meth:`send`.

        Returns:
            The executed command's reply.

        Raises:
            InvalidInput: not six finite numbers, or an unknown frame (nothing is sent).
            TeleopError: in version 1. And the errors of :meth:`send`.
        """
        try:
            xi = np.asarray(twist, dtype=float).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise InvalidInput(f"a twist is 6 numbers: {exc}") from None
        if xi.shape != (6,) or not np.all(np.isfinite(xi)):
            raise InvalidInput(f"a twist is 6 finite numbers, got {twist!r}")
        if frame not in FRAMES:
            raise InvalidInput(f"frame must be one of {FRAMES}, got {frame!r}")
        self._require_version(2, "a twist")
        if self.welcome is None:
            self.hello()
        seq = self.seq + 1
        ts = time.perf_counter_ns() if timestamp_ns is None else int(timestamp_ns)
        values: tuple[float, float, float, float, float, float] = tuple(xi.tolist())
        return self._exchange(Twist(self.session, seq, ts, values, FRAMES.index(frame)).encode(), seq)

    def sync(self, q_measured: npt.ArrayLike, *, timestamp_ns: int | None = None) -> Reply:
        """Re-seed the server's controller from the arm's measured joints (version 2).

        Args:
            q_measured: (n,) the measured joints [rad or m]; the server accepts them up to its
                ``sync_tolerance`` outside the limits.
            timestamp_ns: When they were measured, on the sender's clock [ns]; default now.

        Returns:
            The reply: ``q`` is the measured q, the new joint command.

        Raises:
            InvalidInput: not n finite numbers (nothing is sent).
            TeleopError: in version 1. And the errors of :meth:`send`.
        """
        self._require_version(2, "a sync")
        if self.welcome is None:
            self.hello()
        assert self.welcome is not None
        n = int(self.welcome.q.shape[0])
        try:
            q = np.asarray(q_measured, dtype=float).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise InvalidInput(f"q_measured is {n} numbers: {exc}") from None
        if q.shape != (n,) or not np.all(np.isfinite(q)):
            raise InvalidInput(f"q_measured is {n} finite numbers, got {q_measured!r}")
        seq = self.seq + 1
        ts = time.perf_counter_ns() if timestamp_ns is None else int(timestamp_ns)
        return self._exchange(Sync(self.session, seq, ts, q).encode(), seq)

    def hold(self, *, timestamp_ns: int | None = None) -> Reply:
        """One control cycle that decelerates the arm within its acceleration limits (version 2).

        Raises:
            TeleopError: in version 1. And the errors of :meth:`send`.
        """
        self._require_version(2, "a hold")
        if self.welcome is None:
            self.hello()
        seq = self.seq + 1
        ts = time.perf_counter_ns() if timestamp_ns is None else int(timestamp_ns)
        return self._exchange(Hold(self.session, seq, ts).encode(), seq)

    def _require_version(self, version: int, what: str) -> None:
        if self.version < version:
            raise TeleopError(f"{what} needs protocol version {version}; this client speaks {self.version}")

    def _exchange(self, packet: bytes | bytearray, seq: int) -> Reply:
        """Send command ``seq`` and wait for its reply (see :meth:`send`)."""
        self.seq = seq
        counters = self.counters
        counters["sent"] += 1
        sent = time.perf_counter_ns()
        try:
            self._sock_send(packet)
        except TeleopTimeout:
            counters["send_errors"] += 1
            raise
        deadline = time.perf_counter() + self.timeout
        while True:
            msg = self._receive(deadline)
            if msg is None:
                counters["timeouts"] += 1
                raise TeleopTimeout(f"no reply to command {seq} within {self.timeout} s")
            if isinstance(msg, Reply) and msg.session == self.session and msg.seq == seq:
                self.last_rtt_ns = time.perf_counter_ns() - sent
                if msg.rejected:
                    counters["rejected"] += 1
                    raise CommandRejected(msg)
                counters["answered"] += 1
                return msg
            if isinstance(msg, Refused) and msg.session == self.session and msg.seq == seq:
                counters["refused"] += 1
                self.welcome = None
                if msg.reason == Reason.NO_SESSION:
                    raise SessionLost(msg.reason, "the server does not know this session; hello again")
                raise SessionRefused(msg.reason, f"the server refused the command: {msg.reason.name.lower()}")
            # A reply to an older command (it timed out), another session's, or a repeated welcome.
            self._count_stray(msg)

    def _sock_send(self, data: bytes | bytearray) -> None:
        try:
            self._sock.send(data)
        except OSError as exc:
            raise TeleopTimeout(f"cannot reach the server: {exc}") from None

    def _receive(self, deadline: float) -> Reply | Refused | Welcome | None:
        """The next valid packet from the server, or None at the deadline."""
        while True:
            left = deadline - time.perf_counter()
            if left <= 0:
                return None
            self._sock.settimeout(left)
            try:
                nbytes = self._sock.recv_into(self._rx)
            except TimeoutError:
                return None
            except ConnectionRefusedError:  # ICMP port unreachable: nobody listens (yet)
                time.sleep(min(left, 0.005))
                continue
            try:
                msg = decode(memoryview(self._rx)[:nbytes])
            except ProtocolError:
                self.counters["ignored"] += 1  # not from a server of this protocol
                continue
            if isinstance(msg, (Reply, Refused, Welcome)):
                return msg
            self.counters["ignored"] += 1


def _pose_fields(pose: npt.ArrayLike) -> Pose:
    if isinstance(pose, np.ndarray) and pose.shape == (4, 4):
        return matrix_to_pose(pose)
    try:
        arr = np.asarray(pose, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"a pose is numeric, got {type(pose).__name__}: {exc}") from None
    if arr.shape == (4, 4):
        return matrix_to_pose(arr)
    if arr.shape != (7,):
        raise InvalidInput(
            f"a pose is a (4, 4) transform or 7 numbers (x, y, z, qx, qy, qz, qw), got {arr.shape}"
        )
    fields: Pose = tuple(float(v) for v in arr)  # type: ignore[assignment]
    check_pose_or_raise(fields)
    return fields


def _mask_fields(mask: npt.ArrayLike) -> tuple[float, float, float, float, float, float]:
    try:
        arr = np.asarray(mask, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"a task mask is 6 numbers: {exc}") from None
    if arr.shape != (6,) or mask_reason(*arr.tolist()) != Reason.OK:
        raise InvalidInput(
            f"a task mask is 6 weights, each 0 or in [1e-06, 1e+06], one of them > 0, got {mask!r}"
        )
    fields: tuple[float, float, float, float, float, float] = tuple(arr.tolist())
    return fields
