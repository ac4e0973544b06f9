"""The teleoperation server: master poses in over UDP, joint commands out, safe under bad input.

:class:`TeleopServer` runs a :class:`~robustik.controller.Controller` behind a UDP socket and answers
each valid command (:mod:`robustik.protocol`) with the next joint command. The rules (the protocol
and the reasons are documented in docs/protocol.md):

* **Sessions.** A client starts a session with ``HELLO`` and gets ``WELCOME`` (the arm's current q
  and pose). One session at a time: a hello or a command from another sender is refused with
  ``REFUSED(BUSY)`` until the session ends, by ``BYE`` or after ``session_timeout`` without a valid
  command. A new session starts from the arm's current q, never from a remembered target.
* **Order and staleness.** Within a session the sequence numbers must increase: a duplicate or an
  older one is dropped without an answer. The sender's timestamps must not decrease
  (``TIME_REGRESSED``), and a command whose one-way delay exceeds the smallest one seen in the
  session by more than ``max_age`` is rejected as ``LATE`` (the smallest delay is tracked with a
  slow upward leak of 100 ppm, so clock drift between the machines is tolerated). Commands that
  queued up in the socket while the server was busy (a stall of its process) are read together,
  and of a run of the owner's commands only the newest is executed: the others are
  ``SUPERSEDED`` (counted, not answered), so a stall never leaves a backlog of stale commands.
* **Bad poses** (NaN, inf, a quaternion that is not unit, a position beyond ``max_position``) are
  rejected with a reply that carries the unchanged q and ``Status.REJECTED``; the arm never moves
  on them.
* **Rate.** Each executed command is one control step of ``dt = 1 / rate_hz``, so commands beyond
  the rate would move the arm faster than its speed limits: a token bucket (``rate_hz`` per second,
  a burst of 10 ms worth, at least 2) rejects the excess as ``RATE_LIMITED``.
* **Watchdog.** When no valid command has arrived for ``watchdog`` seconds the server holds: it
  brings the arm to rest within the acceleration limits by the controller's
  :meth:`~robustik.controller.Controller.hold`, one cycle per control period (each handed to
  ``on_step``), and sets ``Status.WATCHDOG_HOLD`` in its replies until the next executed command,
  which resumes from where the arm stopped through the controller's bounded task step and speed
  limits (no jump). A session that ends (bye or timeout) brings the arm to rest the same way.
* **Versions.** Each packet is answered in its own version (docs/protocol.md): version 1 as it
  always was; version 2 adds the command kinds MASKED, TWIST, SYNC and HOLD, checked as strictly
  (a bad mask, frame, twist or measured q never reaches the controller), and the joint velocity
  command in the reply.

Every datagram is counted once: ``received = accepted + hello + bye + the rejections by reason``
(:attr:`TeleopServer.counters`).
"""

from __future__ import annotations

import math
import select
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from robustik.controller import LIMIT_CLAMPED, SPEED_LIMITED, TASK_BOUNDED, Controller
from robustik.controller.core import SYNC_TOLERANCE
from robustik.errors import InvalidInput, InvalidParameter
from robustik.protocol import (
    FRAMES,
    LATEST_VERSION,
    NO_REGION,
    CommandInputs,
    MessageType,
    Reason,
    ReplyWriter,
    Status,
    Welcome,
    command_header,
    matrix_to_pose,
    parse_datagram,
    parse_datagram_v2,
    refused_datagram,
)
from robustik.schemes import NakamuraHanafusa, Paper, Scheme, SingularValues
from robustik.spatial import FloatArray

__all__ = ["DEFAULT_PORT", "ServerStatus", "TeleopServer", "region_edges"]

DEFAULT_PORT = 9870

_LEAK = 1e-4  # upward leak of the smallest one-way delay [s/s]: tolerates 100 ppm of clock drift
_IDLE_POLL_S = 0.05  # longest wait in poll(): bounds the reaction to stop() [s]
_BURST_S = 0.01  # the rate limiter's burst allowance [s of commands]
_BATCH = 64  # the most datagrams read in one go (those that queued up while the server was busy)

_COMMAND = int(MessageType.COMMAND)
_HELLO = int(MessageType.HELLO)
_BYE = int(MessageType.BYE)
_MASKED = int(MessageType.MASKED)
_TWIST = int(MessageType.TWIST)
_SYNC = int(MessageType.SYNC)
_HOLD_KIND = int(MessageType.HOLD)
_HELD = int(Status.HELD)
_SYNCED = int(Status.SYNCED)
_FIRST_REFUSED = int(Reason.NO_SESSION)  # header reasons are below this
_REJECTED = int(Status.REJECTED)
_HOLD = int(Status.WATCHDOG_HOLD)
_SINGULAR = int(Status.SINGULAR)
_TASK = int(Status.TASK_BOUNDED)
_CONTROLLER_BITS = SPEED_LIMITED | LIMIT_CLAMPED  # the same bits in Status


def region_edges(scheme: Scheme) -> FloatArray | None:
    """The edge of each of the scheme's regions (one per entry of ``distances``), or ``None``.

    :class:`~robustik.schemes.Paper`: each region's ``edge``; :class:`~robustik.schemes.SingularValues`:
    its ``edge`` for every singular value; :class:`~robustik.schemes.NakamuraHanafusa`: ``w_0``. Other
    schemes have no singularity regions with an edge (their measures are not distances).
    """
    if isinstance(scheme, Paper) and scheme.regions:
        return np.array([r.edge for r in scheme.regions], dtype=float)
    if isinstance(scheme, SingularValues) and scheme.region_names:
        assert scheme.edge is not None  # set by the scheme's construction
        return np.full(len(scheme.region_names), float(scheme.edge))
    if isinstance(scheme, NakamuraHanafusa):
        assert scheme.manipulability_edge is not None
        return np.array([float(scheme.manipulability_edge)])
    return None


@dataclass(frozen=True)
class ServerStatus:
    """A snapshot of the server.

    Attributes:
        session: The active session id, 0 when none.
        owner: The active session's sender ``(host, port)``, ``None`` when none.
        holding: Whether the arm is held (watchdog, no session, or no command yet).
        q: (n,) the current joint command.
        counters: See :attr:`TeleopServer.counters`.
    """

    session: int
    owner: tuple[str, int] | None
    holding: bool
    q: FloatArray
    counters: dict[str, int]


class TeleopServer:
    """A UDP teleoperation server around a controller (see the module docstring for the rules).

    Args:
        controller: The controller; its ``rate_hz`` is the control rate.
        host: Address to bind; loopback by default. Anything else exposes an unauthenticated arm
            to the network.
        port: UDP port; 0 picks a free one (see :attr:`address`).
        q0: (n,) the initial joint command: the controller is reset to it. ``None`` keeps the
            controller's current state (it must have been reset).
        watchdog: Hold after this long without a valid command [s], > 0.
        session_timeout: End the session after this long without a valid command [s],
            >= watchdog.
        max_age: Reject commands delayed by more than this beyond the fastest one seen [s];
            0 disables the check.
        max_position: Reject positions farther than this from the base origin [m]; default
            ``max(10 * reach, 1)``.
        on_step: Called as ``on_step(q, flags)`` after each executed step, before the reply (e.g.
            to forward q to a drive), and for each step of a watchdog hold (``flags`` with
            ``Status.WATCHDOG_HOLD | Status.HELD``) and each sync (``Status.SYNCED``: q is the
            measured q); q is the reply's buffer, copy it to keep it. An exception from it stops
            the server: :meth:`serve_forever` raises it.
        sync_tolerance: How far outside the joint limits a SYNC's measured joints may be
            (:meth:`~robustik.controller.Controller.sync`) [rad or m], >= 0.

    Raises:
        InvalidParameter: a timing parameter out of its domain.
        InvalidInput: a q0 that the controller refuses, or no q0 for a controller never reset.
        OSError: the address cannot be bound.
    """

    def __init__(
        self,
        controller: Controller,
        host: str = "127.0.0.1",
        port: int = DEFAULT_PORT,
        *,
        q0: npt.ArrayLike | None = None,
        watchdog: float = 0.02,  # [s]
        session_timeout: float = 1.0,  # [s]
        max_age: float = 0.05,  # [s]
        max_position: float | None = None,  # [m]
        on_step: Callable[[FloatArray, int], None] | None = None,
        sync_tolerance: float = SYNC_TOLERANCE,  # [rad or m]
    ) -> None:
        if not (math.isfinite(watchdog) and watchdog > 0):
            raise InvalidParameter(f"watchdog must be finite and > 0, got {watchdog}")
        if not (math.isfinite(session_timeout) and session_timeout >= watchdog):
            raise InvalidParameter(f"session_timeout must be finite and >= watchdog, got {session_timeout}")
        if not (math.isfinite(max_age) and max_age >= 0):
            raise InvalidParameter(f"max_age must be finite and >= 0, got {max_age}")
        if not (math.isfinite(sync_tolerance) and sync_tolerance >= 0):
            raise InvalidParameter(f"sync_tolerance must be finite and >= 0, got {sync_tolerance}")
        robot = controller.robot
        if max_position is None:
            max_position = max(10.0 * robot.reach, 1.0)
        if not (math.isfinite(max_position) and max_position > 0):
            raise InvalidParameter(f"max_position must be finite and > 0, got {max_position}")
        if q0 is not None:
            # One step and a reset to the same q0: the compiled kernels are loaded now, not on the
            # first command, and the state is exactly that of a fresh reset(q0).
            controller.reset(q0)
            controller.step(controller.robot.fk(controller.q))
            controller.reset(q0)
        self.controller = controller
        self.watchdog = float(watchdog)
        self.session_timeout = float(session_timeout)
        self.max_age = float(max_age)
        self.max_position = float(max_position)
        self._on_step = on_step
        self.sync_tolerance = float(sync_tolerance)
        self._sync_lower = robot.lower - self.sync_tolerance
        self._sync_upper = robot.upper + self.sync_tolerance
        self._period_ns = round(1e9 / controller.rate_hz)
        self._watchdog_ns = int(self.watchdog * 1e9)
        self._timeout_ns = int(self.session_timeout * 1e9)
        self._max_age_ns = int(self.max_age * 1e9) if max_age > 0 else None
        self._tokens_per_ns = controller.rate_hz * 1e-9
        self._burst = max(2.0, math.ceil(_BURST_S * controller.rate_hz))

        n = robot.n
        self._writer = ReplyWriter(n)
        self._writer.q[:] = controller.q  # raises InvalidInput if the controller was never reset
        self._writer2 = ReplyWriter(n, LATEST_VERSION)
        self._writer2.q[:] = self._writer.q
        velocity = self._writer2.velocity
        assert velocity is not None  # a version-2 writer has one
        self._velocity: FloatArray = velocity
        self._velocity[:] = controller.velocity
        self._T = np.eye(4)
        self._inputs = CommandInputs(n)
        # Receive buffers, larger than any valid packet (a longer datagram is truncated), for a
        # batch of datagrams that queued up while the server was busy; their sizes and senders.
        self._rxs = [bytearray(2048) for _ in range(_BATCH)]
        self._sizes = [0] * _BATCH
        self._senders: list[tuple[str, int]] = [("", 0)] * _BATCH
        self._newer = [False] * _BATCH
        edges = region_edges(controller.scheme)
        self._inv_edges = None if edges is None else (1.0 / edges).tolist()
        self._region = NO_REGION
        self._distance = math.nan
        self._damping = 0.0
        self._singular = 0

        # Counters, one per reason code, and the outcomes that are not rejections.
        self._counts = [0] * (max(Reason) + 1)
        self._received = 0
        self._accepted = 0
        self._hellos = 0
        self._byes = 0
        self._holds = 0
        self._hold_steps = 0
        self._expired = 0
        self._gaps = 0
        self._socket_errors = 0

        # Session state.
        self._session = 0
        self._owner: tuple[str, int] | None = None
        self._last_seq = 0
        self._last_ts = 0
        self._offset: int | None = None  # smallest (receive time - sender timestamp) [ns]
        self._offset_at = 0
        self._tokens = self._burst
        self._tokens_at = 0
        self._last_valid = 0
        self._holding = True
        self._braking = False  # holding, and the arm not at rest yet: one hold() per period
        self._next_brake = 0

        self._stop = threading.Event()
        self._lock = threading.Lock()  # guards the snapshot in status()
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            self._sock.bind((host, port))
        except OSError:
            self._sock.close()
            raise
        self._sock.setblocking(False)

    # --- public state -----------------------------------------------------------------------

    @property
    def address(self) -> tuple[str, int]:
        """The bound ``(host, port)``."""
        host, port = self._sock.getsockname()[:2]
        return str(host), int(port)

    @property
    def counters(self) -> dict[str, int]:
        """Datagram counts, and events.

        ``received``, ``accepted``, ``hello``, ``bye``, one count per rejection reason (lower-case
        :class:`~robustik.protocol.Reason` names), and the events ``watchdog_holds``,
        ``hold_steps`` (the server's own decelerating steps while it holds), ``sessions_expired``,
        ``sequence_gaps`` (commands never received) and ``socket_errors``.
        ``received`` is the sum of ``accepted``, ``hello``, ``bye`` and the reasons.
        """
        out = {
            "received": self._received,
            "accepted": self._accepted,
            "hello": self._hellos,
            "bye": self._byes,
        }
        for reason in Reason:
            if reason != Reason.OK:
                out[reason.name.lower()] = self._counts[reason]
        out["watchdog_holds"] = self._holds
        out["hold_steps"] = self._hold_steps
        out["sessions_expired"] = self._expired
        out["sequence_gaps"] = self._gaps
        out["socket_errors"] = self._socket_errors
        return out

    @property
    def holding(self) -> bool:
        """Whether the arm is held: no valid command within the watchdog time (or none yet)."""
        return self._holding

    @property
    def braking(self) -> bool:
        """Whether the server is bringing the arm to rest (holding, and the arm still moving)."""
        return self._braking

    def status(self) -> ServerStatus:
        """A snapshot (safe to call from another thread)."""
        with self._lock:
            return ServerStatus(self._session, self._owner, self._holding, self.controller.q, self.counters)

    # --- running ----------------------------------------------------------------------------

    def stop(self) -> None:
        """Make :meth:`serve_forever` return (within 50 ms); safe from a thread or signal handler.

        A stop requested before :meth:`serve_forever` starts is honoured when it starts.
        """
        self._stop.set()

    def close(self) -> None:
        """Close the socket."""
        self._sock.close()

    def __enter__(self) -> TeleopServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def serve_forever(self, duration: float | None = None, max_packets: int | None = None) -> None:
        """Serve until :meth:`stop`, or ``duration`` seconds, or ``max_packets`` datagrams.

        Args:
            duration: Stop after this long [s]; ``None`` for no limit.
            max_packets: Stop after this many datagrams; ``None`` for no limit.
        """
        clock = time.perf_counter_ns
        sock = self._sock
        rxs, sizes, senders = self._rxs, self._sizes, self._senders
        rx = rxs[0]
        poller = select.poll()
        poller.register(sock, select.POLLIN)
        start = clock()
        end = None if duration is None else start + int(duration * 1e9)
        limit = math.inf if max_packets is None else max_packets
        stop = self._stop
        while not stop.is_set() and self._received < limit:
            try:
                nbytes, addr = sock.recvfrom_into(rx)
            except BlockingIOError:
                now = clock()
                with self._lock:
                    self._check_timers(now)
                if end is not None and now >= end:
                    break
                wait = _IDLE_POLL_S * 1e3
                if self._session and not self._holding:
                    wait = min(wait, (self._last_valid + self._watchdog_ns - now) * 1e-6)
                if self._braking:
                    wait = min(wait, (self._next_brake - now) * 1e-6 - 0.05)
                if end is not None:
                    wait = min(wait, (end - now) * 1e-6)
                poller.poll(max(0.0, wait) + 0.05)  # [ms]; a little late rather than early
                continue
            except OSError:  # e.g. an ICMP error surfaced by the OS; nothing to answer
                self._socket_errors += 1
                continue
            now = clock()
            # What else waits in the socket queued up while this process was busy: read it too, so
            # that of the owner's commands only the newest is executed (see _handle_batch).
            count = 1
            while count < _BATCH and self._received + count < limit:
                try:
                    sizes[count], senders[count] = sock.recvfrom_into(rxs[count])
                except BlockingIOError:
                    break
                except OSError:
                    self._socket_errors += 1
                    break
                count += 1
            with self._lock:
                self._check_timers(now)  # first: a command after a gap finds the hold or expiry
                if count == 1:
                    self._handle(rx, nbytes, addr, now)
                else:
                    sizes[0], senders[0] = nbytes, addr
                    self._handle_batch(count, now)
            if end is not None and now >= end:
                break
        stop.clear()  # the server can serve again

    # --- the per-packet path ----------------------------------------------------------------

    def _check_timers(self, now: int) -> None:
        if self._session:
            idle = now - self._last_valid
            if not self._holding and idle > self._watchdog_ns:
                self._start_hold(now)
                self._holds += 1
            if idle > self._timeout_ns:
                self._end_session()
                self._expired += 1
        if self._braking and now >= self._next_brake:
            self._brake(now)

    def _start_hold(self, now: int) -> None:
        """Hold: from now on the arm decelerates, one :meth:`Controller.hold` per period, to rest."""
        if not self._holding:
            self._holding = True
            self._braking = bool(np.any(self.controller.velocity != 0.0))
            self._next_brake = now

    def _brake(self, now: int) -> None:
        """One decelerating step of the hold (within the acceleration limits); stop braking at rest."""
        ctrl = self.controller
        q = ctrl.hold()
        self._commit(q)
        self._hold_steps += 1
        # One step per period; after a stall, the next one a period from now (never a burst).
        self._next_brake = max(self._next_brake + self._period_ns, now + self._period_ns // 2)
        self._braking = bool(np.any(ctrl.velocity != 0.0))
        if self._on_step is not None:
            self._on_step(self._writer.q, _HOLD | _HELD)

    def _commit(self, q: FloatArray) -> None:
        """The new joint command (and velocity) into both versions' replies."""
        self._writer.q[:] = q
        self._writer2.q[:] = q
        self._velocity[:] = self.controller.velocity

    def _end_session(self) -> None:
        self._session = 0
        self._owner = None
        self._start_hold(time.perf_counter_ns())

    def _handle_batch(self, count: int, now: int) -> None:
        """Handle ``count`` datagrams that queued up while the server was busy, oldest first.

        A command of the active session is superseded (counted, neither executed nor answered) when
        the next datagram from its owner in the batch is a newer command of the same session: only
        the newest of a run of commands is executed, and none waits behind stale ones.
        """
        rxs, sizes, senders, newer = self._rxs, self._sizes, self._senders, self._newer
        following: dict[tuple[str, int], tuple[int, int]] = {}  # sender: its next (session, seq)
        for i in range(count - 1, -1, -1):
            session, seq = header = command_header(rxs[i], sizes[i])
            after = following.get(senders[i])
            newer[i] = session != 0 and after is not None and after[0] == session and after[1] > seq
            following[senders[i]] = header
        for i in range(count):
            if newer[i] and senders[i] == self._owner:
                session, seq = command_header(rxs[i], sizes[i])
                if session == self._session and seq > self._last_seq:
                    self._received += 1
                    self._counts[Reason.SUPERSEDED] += 1
                    self._gaps += seq - self._last_seq - 1
                    self._last_seq = seq
                    continue
            self._handle(rxs[i], sizes[i], senders[i], now)

    def _handle(self, rx: bytearray, nbytes: int, addr: tuple[str, int], now: int) -> None:
        self._received += 1
        if nbytes > 4 and rx[4] == LATEST_VERSION:
            version = LATEST_VERSION
            mtype, reason, session, seq, ts = parse_datagram_v2(rx, nbytes, self._inputs, self.max_position)
        else:
            version = 1
            mtype, reason, session, seq, ts = parse_datagram(rx, nbytes, self._T, self.max_position)
        if reason and reason < _FIRST_REFUSED:
            self._counts[reason] += 1
        elif mtype == _HELLO:
            self._hello(addr, session, now, version)
        elif mtype == _BYE:
            self._bye(addr, session)
        else:
            self._command(addr, session, seq, ts, reason, now, mtype, version)

    def _refuse(self, addr: tuple[str, int], session: int, seq: int, reason: Reason, version: int) -> None:
        self._counts[reason] += 1
        self._send(refused_datagram(session, seq, reason, version), addr)

    def _send(self, data: bytes | memoryview, addr: tuple[str, int]) -> None:
        try:
            self._sock.sendto(data, addr)
        except OSError:  # a full buffer or an unreachable sender: the command still stands
            self._socket_errors += 1

    def _hello(self, addr: tuple[str, int], session: int, now: int, version: int) -> None:
        if self._session and addr != self._owner:
            self._refuse(addr, session, 0, Reason.BUSY, version)
            return
        self._hellos += 1
        if session != self._session:  # a new session (a repeated hello keeps the sequence state)
            self._session = session
            self._owner = addr
            self._last_seq = 0
            self._last_ts = 0
            self._offset = None
            self._tokens = self._burst
            self._tokens_at = now
        self._last_valid = now
        ctrl = self.controller
        q = ctrl.q
        welcome = Welcome(
            session,
            ctrl.rate_hz,
            self.watchdog,
            self.session_timeout,
            self.max_age,
            0 if self._inv_edges is None else len(self._inv_edges),
            matrix_to_pose(ctrl.robot.fk(q)),
            q,
            version,
        )
        self._send(welcome.encode(), addr)

    def _bye(self, addr: tuple[str, int], session: int) -> None:
        # A bye that ends nothing is not answered: there is nothing to tell.
        if not self._session or session != self._session:
            self._counts[Reason.NO_SESSION] += 1
        elif addr != self._owner:
            self._counts[Reason.BUSY] += 1
        else:
            self._byes += 1
            self._end_session()

    def _command(
        self,
        addr: tuple[str, int],
        session: int,
        seq: int,
        ts: int,
        payload: int,
        now: int,
        kind: int = _COMMAND,
        version: int = 1,
    ) -> None:
        """A command of any kind: the session, order, age and payload checks, then its execution.

        ``payload`` is the parser's reason for the payload (0 when it passed). The order of the
        checks is the same for every kind (docs/protocol.md); a rejection changes nothing.
        """
        if not self._session:
            self._refuse(addr, session, seq, Reason.NO_SESSION, version)
            return
        if addr != self._owner:
            self._refuse(addr, session, seq, Reason.BUSY, version)
            return
        if session != self._session:
            self._refuse(addr, session, seq, Reason.NO_SESSION, version)
            return
        last = self._last_seq
        if seq <= last:
            self._counts[Reason.DUPLICATE if seq == last else Reason.OUT_OF_ORDER] += 1
            return
        self._gaps += seq - last - 1
        self._last_seq = seq
        if ts < self._last_ts:
            self._reject(addr, seq, ts, Reason.TIME_REGRESSED, now, version)
            return
        self._last_ts = ts
        if self._max_age_ns is not None:
            delay = now - ts  # one-way delay plus the clocks' offset [ns]
            offset = self._offset
            if offset is None:
                offset = delay
            else:
                offset = min(offset + int((now - self._offset_at) * _LEAK), delay)
            self._offset = offset
            self._offset_at = now
            if delay - offset > self._max_age_ns:
                self._reject(addr, seq, ts, Reason.LATE, now, version)
                return
        if payload:
            self._reject(addr, seq, ts, Reason(payload), now, version)
            return
        ctrl = self.controller
        if kind == _SYNC:
            self._sync(addr, seq, ts, now)
            return
        if kind == _TWIST and not self._twist_in_range():
            self._reject(addr, seq, ts, Reason.OUT_OF_RANGE, now, version)
            return
        tokens = min(self._burst, self._tokens + (now - self._tokens_at) * self._tokens_per_ns)
        self._tokens_at = now
        if tokens < 1.0:
            self._tokens = tokens
            self._reject(addr, seq, ts, Reason.RATE_LIMITED, now, version)
            return
        self._tokens = tokens - 1.0
        held = 0
        try:
            if kind == _COMMAND:
                q = ctrl.step(self._T if version == 1 else self._inputs.T)
            elif kind == _MASKED:
                q = ctrl.step(self._inputs.T, mask=self._inputs.mask)
            elif kind == _TWIST:
                q = ctrl.step_twist(self._inputs.twist, FRAMES[self._inputs.frame])  # type: ignore[arg-type]
            else:
                q = ctrl.hold()
                held = _HELD
        except InvalidInput:
            self._reject(addr, seq, ts, Reason.INVALID_POSE, now, version)
            return
        self._commit(q)
        w = self._writer if version == 1 else self._writer2
        flags = held
        if not held:
            cflags = ctrl.flags
            self._damping = ctrl.damping
            inv = self._inv_edges
            if inv is not None:
                best = math.inf
                j = 0
                for i, d in enumerate(ctrl.scheme.distances.tolist()):
                    d *= inv[i]
                    if d < best:
                        best = d
                        j = i
                if best < math.inf:  # NaN distances (no update yet) leave the last values
                    self._region = j
                    self._distance = best
                    self._singular = _SINGULAR if best < 1.0 else 0
            flags = cflags & _CONTROLLER_BITS
            if cflags & TASK_BOUNDED:
                flags |= _TASK
        flags |= self._singular
        if self._holding:
            flags |= _HOLD
            self._holding = False
            self._braking = False
        self._last_valid = now
        self._accepted += 1
        self._answer(w, addr, seq, ts, flags, now)

    def _answer(self, w: ReplyWriter, addr: tuple[str, int], seq: int, ts: int, flags: int, now: int) -> None:
        """Reply to an executed command (or a sync) with the writer ``w`` whose q is the new command."""
        if self._on_step is not None:
            self._on_step(w.q, flags)
        data = w.pack(
            self._session,
            seq,
            ts,
            flags,
            0,
            time.perf_counter_ns() - now,
            self._region,
            self._damping,
            self._distance,
        )
        self._send(data, addr)

    def _twist_in_range(self) -> bool:
        """Whether the commanded position moved by the twist stays within ``max_position``.

        Each frame's integration moves the position by at most ``|v| dt`` beyond a rotation about
        the base origin (which keeps its distance), so ``|p| + |v| dt`` bounds the new distance. A
        turn of more than half a turn in one period is no device's velocity.
        """
        ctrl = self.controller
        xi = self._inputs.twist
        dt = ctrl.dt
        reach = float(np.linalg.norm(ctrl.commanded_pose()[:3, 3])) + math.hypot(*xi[:3].tolist()) * dt
        return reach <= self.max_position and math.hypot(*xi[3:].tolist()) * dt <= math.pi

    def _sync(self, addr: tuple[str, int], seq: int, ts: int, now: int) -> None:
        """Re-seed the controller from the measured joints (no step, no token of the rate limit)."""
        ctrl = self.controller
        q_measured = self._inputs.q
        if np.any(q_measured < self._sync_lower) or np.any(q_measured > self._sync_upper):
            self._reject(addr, seq, ts, Reason.OUTSIDE_LIMITS, now, LATEST_VERSION)
            return
        try:
            ctrl.sync(q_measured, tolerance=self.sync_tolerance)
        except InvalidInput:  # pragma: no cover - the checks above are the controller's
            self._reject(addr, seq, ts, Reason.OUTSIDE_LIMITS, now, LATEST_VERSION)
            return
        self._commit(ctrl.q)
        self._last_valid = now  # the session is alive; a hold (if any) goes on from the measured q
        self._accepted += 1
        w = self._writer2
        flags = _SYNCED | self._singular | (_HOLD if self._holding else 0)
        self._answer(w, addr, seq, ts, flags, now)

    def _reject(
        self, addr: tuple[str, int], seq: int, ts: int, reason: Reason, now: int, version: int = 1
    ) -> None:
        self._counts[reason] += 1
        flags = _REJECTED | self._singular | (_HOLD if self._holding else 0)
        data = (self._writer if version == 1 else self._writer2).pack(
            self._session,
            seq,
            ts,
            flags,
            reason,
            time.perf_counter_ns() - now,
            self._region,
            self._damping,
            self._distance,
        )
        self._send(data, addr)
