"""The teleoperation server over real UDP sockets on loopback: hostile input, rate, watchdog, sessions.

Every loop is bounded in count and in time; every socket has a timeout.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from robustik import InvalidInput, InvalidParameter, robots
from robustik.client import CommandRejected, SessionLost, SessionRefused, TeleopClient, TeleopTimeout
from robustik.commands.serve import default_q0
from robustik.controller import Controller
from robustik.protocol import (
    MAGIC,
    Bye,
    Command,
    Hello,
    MessageType,
    Reason,
    Refused,
    Reply,
    Status,
    Welcome,
    decode,
    matrix_to_pose,
    pose_to_matrix_into,
)
from robustik.server import TeleopServer
from robustik.spatial import so3_exp

ROBOT = robots.puma560()
Q0 = np.radians([0.0, 30.0, -60.0, 0.0, 45.0, 0.0])
T0 = ROBOT.fk(Q0)
POSE0 = matrix_to_pose(T0)
SRC = Path(__file__).resolve().parent.parent / "src"


@contextmanager
def running(
    rate_hz: float = 1000.0,
    q0: np.ndarray = Q0,
    controller: Controller | None = None,
    port: int = 0,
    **kwargs: object,
) -> Iterator[TeleopServer]:
    """A server on loopback (a free port by default), served by a thread, stopped and closed afterwards."""
    ctrl = Controller(ROBOT, rate_hz=rate_hz) if controller is None else controller
    server = TeleopServer(ctrl, "127.0.0.1", port, q0=q0, **kwargs)  # type: ignore[arg-type]
    thread = threading.Thread(target=server.serve_forever, kwargs={"duration": 60.0}, daemon=True)
    thread.start()
    try:
        yield server
    finally:
        server.stop()
        thread.join(timeout=5.0)
        server.close()
        assert not thread.is_alive()


class Raw:
    """A bare UDP socket speaking the protocol by hand (to send what a client never would)."""

    def __init__(self, server: TeleopServer, session: int = 77) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.connect(server.address)
        self.sock.settimeout(2.0)
        self.session = session

    def close(self) -> None:
        self.sock.close()

    def send(self, data: bytes) -> None:
        self.sock.send(data)

    def recv(self) -> Reply | Refused | Welcome:
        msg = decode(self.sock.recv(2048))
        assert isinstance(msg, (Reply, Refused, Welcome))
        return msg

    def hello(self) -> Welcome:
        self.send(Hello(self.session, time.perf_counter_ns()).encode())
        msg = self.recv()
        assert isinstance(msg, Welcome), msg
        return msg

    def command(self, seq: int, pose: tuple[float, ...] = POSE0, ts: int | None = None) -> bytes:
        ts = time.perf_counter_ns() if ts is None else ts
        return Command(self.session, seq, ts, pose).encode()  # type: ignore[arg-type]

    def no_answer(self, wait: float = 0.05) -> bool:
        self.sock.settimeout(wait)
        try:
            self.sock.recv(2048)
        except TimeoutError:
            return True
        finally:
            self.sock.settimeout(2.0)
        return False


def _moved(T: np.ndarray, s: float) -> np.ndarray:
    """T moved along a smooth path, clear of the singularity regions: s in [0, 1] gives 4 cm, 0.2 rad."""
    out = T.copy()
    out[:3, 3] += (-0.03 * s, 0.02 * math.sin(2 * math.pi * s), 0.02 * s)
    out[:3, :3] = so3_exp(0.2 * s * np.array([0.0, 0.6, 0.8])) @ T[:3, :3]
    return out


def _wait_for(predicate: object, timeout: float = 2.0) -> bool:
    """Poll ``predicate()`` until it holds (the server thread works asynchronously)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():  # type: ignore[operator]
            return True
        time.sleep(0.002)
    return False


def _assert_counters_add_up(counters: dict[str, int]) -> None:
    events = {
        "watchdog_holds",
        "hold_steps",
        "sessions_expired",
        "sequence_gaps",
        "socket_errors",
        "received",
    }
    assert counters["received"] == sum(v for k, v in counters.items() if k not in events)


# --- hostile input ----------------------------------------------------------------------------


def _malformed(
    rng: np.random.Generator, raw: Raw, seq: int, valid_pose: tuple[float, ...]
) -> tuple[bytes, str]:
    """One bad datagram and the counter it must land in (``seq`` is the next unused number)."""
    good = bytearray(raw.command(seq, valid_pose))
    kind = int(rng.integers(0, 15))
    if kind == 0:  # random bytes, not starting with the magic
        data = bytearray(rng.bytes(int(rng.integers(0, 200))))
        if len(data) >= 8:
            data[0] = ord("X")
        return bytes(data), "bad_size" if len(data) < 8 else "bad_magic"
    if kind == 1:  # truncated or padded
        n = int(rng.integers(0, 88)) if rng.random() < 0.7 else int(rng.integers(89, 300))
        return (bytes(good[:n]) if n < 88 else bytes(good) + rng.bytes(n - 88)), "bad_size"
    if kind == 2:
        good[int(rng.integers(0, 4))] ^= 0xFF
        return bytes(good), "bad_magic"
    if kind == 3:
        good[4] = int(rng.choice([0, 3, 4, 255]))  # version 2 is served (tests/test_server_v2.py)
        return bytes(good), "bad_version"
    if kind == 4:
        good[5] = int(rng.choice([0, 4, 0x7F, 0x81, 0x82, 0x83, 0xFF]))
        return bytes(good), "bad_type"
    if kind == 5:
        good[int(rng.choice([6, 7, 12, 13, 14, 15]))] = int(rng.integers(1, 256))
        return bytes(good), "bad_header"
    if kind == 6:
        good[8:12] = bytes(4)
        return bytes(good), "bad_header"
    if kind == 7:  # NaN or inf in a pose field
        pose = list(valid_pose)
        pose[int(rng.integers(0, 7))] = float(rng.choice([math.nan, math.inf, -math.inf]))
        return raw.command(seq, tuple(pose)), "nonfinite"
    if kind == 8:  # a quaternion that is not unit
        pose = list(valid_pose)
        quat = rng.normal(size=4)
        pose[3:] = list(quat / np.linalg.norm(quat) * float(rng.choice([0.0, 0.5, 0.99, 1.01, 2.0, 1e9])))
        return raw.command(seq, tuple(pose)), "not_unit_quaternion"
    if kind == 9:  # huge position
        pose = list(valid_pose)
        pose[int(rng.integers(0, 3))] = float(rng.choice([1e300, -1e300, 1e7, 11.0]))
        return raw.command(seq, tuple(pose)), "out_of_range"
    if kind == 10:
        return raw.command(seq - 1, valid_pose), "duplicate"
    if kind == 11:
        older = max(0, seq - 1 - int(rng.integers(1, 50)))
        return raw.command(older, valid_pose), "out_of_order"
    if kind == 12:
        return Command(raw.session + 1, seq, time.perf_counter_ns(), valid_pose).encode(), "no_session"  # type: ignore[arg-type]
    if kind == 13:
        return raw.command(seq, valid_pose, ts=1), "time_regressed"
    return Hello(raw.session, 0).encode()[:20], "bad_size"


def test_hostile_input_never_moves_the_arm_and_every_valid_command_is_answered():
    rng = np.random.default_rng(0)
    n_bad, n_good = 10_000, 1_000
    # No rate or age limit: sent in bursts. No watchdog either: at 1 MHz its hold would bring the
    # arm to rest over 1e5 cycles of hold(), one per pass of the server's loop, which slows this
    # test twentyfold (the hold is tested in tests/test_server_v2.py).
    with running(rate_hz=1e6, max_age=0.0, watchdog=30.0, session_timeout=60.0) as server:
        raw = Raw(server)
        intruder = Raw(server, session=99)
        assert raw.hello().session == raw.session
        twin = Controller(ROBOT, rate_hz=1e6)  # fed the valid commands only
        twin.reset(Q0)
        T_wire = np.eye(4)
        pose_to_matrix_into(T_wire, *POSE0)
        raw.send(raw.command(1))  # a first command sets the session's time
        q_last = raw.recv().q  # type: ignore[union-attr]
        np.testing.assert_array_equal(q_last, twin.step(T_wire))
        expected: Counter[str] = Counter()
        seq = 2
        per_good = n_bad // n_good
        start = time.perf_counter()
        for i in range(n_good):
            target = _moved(T0, i / n_good)
            pose = matrix_to_pose(target)
            replies_due = 0
            for _ in range(per_good):
                if rng.random() < 0.05:  # a second sender
                    intruder.send(intruder.command(seq, pose))
                    expected["busy"] += 1
                    msg = intruder.recv()
                    assert isinstance(msg, Refused) and msg.reason == Reason.BUSY
                    continue
                data, counter = _malformed(rng, raw, seq, pose)
                raw.send(data)
                expected[counter] += 1
                if counter in ("nonfinite", "not_unit_quaternion", "out_of_range", "time_regressed"):
                    seq += 1  # a fresh sequence number is used up, and the rejection answered
                    replies_due += 1
                elif counter == "no_session":
                    replies_due += 1
            raw.send(raw.command(seq, pose))
            seq += 1
            # The answers due, then the valid command's reply. A rejection may be missing: a bad
            # command that the server read together with a newer one behind it is superseded.
            while True:
                msg = raw.recv()
                if isinstance(msg, Refused):
                    assert msg.reason == Reason.NO_SESSION
                    replies_due -= 1
                    continue
                assert isinstance(msg, Reply), msg
                if not msg.rejected:
                    break
                np.testing.assert_array_equal(msg.q, q_last)  # a rejected command never moves
                replies_due -= 1
            assert replies_due >= 0 and msg.seq == seq - 1
            pose_to_matrix_into(T_wire, *pose)  # the server's matrix of the wire pose
            np.testing.assert_array_equal(msg.q, twin.step(T_wire))  # bit for bit: no bad step
            q_last = msg.q
        elapsed = time.perf_counter() - start
        assert raw.no_answer()
        counters = server.counters
        raw.close()
        intruder.close()
    assert elapsed < 30.0
    assert sum(expected.values()) >= n_bad
    assert counters["accepted"] == n_good + 1 and counters["hello"] == 1
    answered = ("nonfinite", "not_unit_quaternion", "out_of_range", "time_regressed")
    for name, count in expected.items():
        assert counters[name] == count or (name in answered and counters[name] <= count), name
    assert sum(counters[k] for k in answered) + counters["superseded"] == sum(expected[k] for k in answered)
    assert counters["received"] == n_good + 2 + sum(expected.values())
    _assert_counters_add_up(counters)


def test_late_rate_limited_and_invalid_pose_are_rejected():
    with running(rate_hz=1000.0, max_age=0.05, max_position=1e7) as server:
        raw = Raw(server)
        raw.hello()
        t = time.perf_counter_ns()
        raw.send(raw.command(1, ts=t))
        assert not raw.recv().rejected  # type: ignore[union-attr]
        time.sleep(0.12)
        raw.send(raw.command(2, ts=t + 1))  # sampled 1 ns after the first, arrives 120 ms later
        msg = raw.recv()
        assert isinstance(msg, Reply) and msg.reason == Reason.LATE and msg.rejected
        # Far beyond the controller's 1e6 m but within this server's max_position.
        raw.send(raw.command(3, (5e6, *POSE0[1:])))
        msg = raw.recv()
        assert isinstance(msg, Reply) and msg.reason == Reason.INVALID_POSE
        # 100 commands, each sent when the answer to the previous one is in (not all at once: a
        # backlog would be superseded), faster than the rate: the burst allowance (10 ms at 1 kHz)
        # passes, then one command per millisecond, and the rest is limited.
        reasons: Counter[Reason] = Counter()
        start = time.perf_counter()
        for seq in range(4, 104):
            raw.send(raw.command(seq))
            reasons[raw.recv().reason] += 1  # type: ignore[union-attr]
        elapsed = time.perf_counter() - start
        assert reasons[Reason.OK] + reasons[Reason.RATE_LIMITED] == 100
        assert 10 <= reasons[Reason.OK] <= 10 + 1000.0 * elapsed + 1
        counters = server.counters
        raw.close()
    assert counters["late"] == 1 and counters["invalid_pose"] == 1
    assert counters["rate_limited"] == reasons[Reason.RATE_LIMITED]
    _assert_counters_add_up(counters)


def test_stray_byes_and_hellos_of_strangers():
    with running() as server:
        raw = Raw(server)
        other = Raw(server, session=5)
        raw.send(Bye(raw.session, 0).encode())  # no session: not answered
        assert raw.no_answer()
        raw.hello()
        other.send(Hello(5, 0).encode())
        msg = other.recv()
        assert isinstance(msg, Refused) and msg.reason == Reason.BUSY and msg.seq == 0
        other.send(Bye(raw.session, 0).encode())  # someone else's bye does not end the session
        assert other.no_answer()
        raw.send(raw.command(1))
        assert isinstance(raw.recv(), Reply)
        raw.send(Bye(raw.session, 0).encode())
        assert raw.no_answer()
        assert other.hello().session == 5
        counters = server.counters
        raw.close()
        other.close()
    assert counters["bye"] == 1 and counters["busy"] == 2 and counters["no_session"] == 1
    _assert_counters_add_up(counters)


# --- rate and latency -------------------------------------------------------------------------


def _paced(client: TeleopClient, targets: np.ndarray, rate_hz: float) -> tuple[list[Reply], list[int]]:
    """Send at most one command per period (a master samples at its rate; it never catches up)."""
    period = 1.0 / rate_hz
    replies: list[Reply] = []
    rtts: list[int] = []
    next_at = time.perf_counter()
    for T in targets:
        while (wait := next_at - time.perf_counter()) > 0:
            if wait > 3e-4:
                time.sleep(wait - 2e-4)
        next_at = max(next_at + period, time.perf_counter())
        replies.append(client.send(T))
        rtts.append(client.last_rtt_ns)
    return replies, rtts


def test_one_kilohertz_for_two_seconds_loses_nothing():
    n = 2000
    targets = np.stack([_moved(T0, i / n) for i in range(n)])
    steps: list[int] = []
    ctrl = Controller(ROBOT, rate_hz=1000.0)
    # A generous max age: a stall of this process on a loaded CI runner must not count as a loss.
    with running(controller=ctrl, max_age=1.0, on_step=lambda q, flags: steps.append(flags)) as server:
        with TeleopClient(*server.address, timeout=0.5) as client:
            welcome = client.hello()
            np.testing.assert_array_equal(welcome.q, Q0)
            replies, rtts = _paced(client, targets, 1000.0)
        assert _wait_for(lambda: server.counters["bye"] == 1 and not server.braking)
        counters = server.counters
    assert [r.seq for r in replies] == list(range(1, n + 1))
    assert not any(r.rejected for r in replies)
    held = [f for f in steps if f & Status.HELD]  # after the bye, the arm is brought to rest
    assert len(held) == counters["hold_steps"]
    assert counters["accepted"] == n and counters["sequence_gaps"] == 0 and len(steps) - len(held) == n
    assert counters["received"] == n + 2  # the hello and the bye
    regions = len(ctrl.scheme.region_names)
    assert all(0 <= r.region < regions and r.distance > 1.0 and r.damping == 0.0 for r in replies)
    # Away from singularities and limits the arm tracks the slow path exactly (refined steps).
    np.testing.assert_allclose(ROBOT.fk(replies[-1].q), targets[-1], atol=1e-9)
    assert len(rtts) == n and min(rtts) > 0


# --- overload: stale commands are superseded, every loss is counted ---------------------------


def _stalling(seconds: float) -> tuple[threading.Event, object]:
    """An on_step callback that stalls the server once, after the step, while the event is set."""
    armed = threading.Event()

    def on_step(q: np.ndarray, flags: int) -> None:
        if armed.is_set():
            armed.clear()
            time.sleep(seconds)

    return armed, on_step


def test_commands_that_queue_up_are_superseded_by_the_newest():
    armed, on_step = _stalling(0.2)
    # No age check: the point is the queue, not the LATE rule (which would reject the stale ones too).
    with running(max_age=0.0, on_step=on_step) as server:  # type: ignore[arg-type]
        raw, stranger = Raw(server, session=31), Raw(server, session=32)
        raw.hello()
        poses = [matrix_to_pose(_moved(T0, i / 10)) for i in range(8)]
        armed.set()
        raw.send(raw.command(1, poses[1]))
        time.sleep(0.05)  # the server is inside the stall: what follows queues up in its socket
        for seq in (2, 3, 4):
            raw.send(raw.command(seq, poses[seq]))
        stranger.send(stranger.command(1, poses[0]))  # another sender's datagram in between
        for seq in (5, 6):
            raw.send(raw.command(seq, poses[seq]))
        first, newest = raw.recv(), raw.recv()
        busy = stranger.recv()
        assert raw.no_answer(0.1)
        counters = server.counters
        raw.close()
        stranger.close()
    assert isinstance(first, Reply) and isinstance(newest, Reply)
    assert (first.seq, newest.seq) == (1, 6) and not newest.rejected
    assert isinstance(busy, Refused) and busy.reason == Reason.BUSY
    # Only the newest of the queued commands ran, one bounded step from the first.
    assert counters["superseded"] == 4 and counters["accepted"] == 2 and counters["busy"] == 1
    assert counters["sequence_gaps"] == 0  # superseded commands were received, not lost
    assert np.all(np.abs(newest.q - first.q) <= Controller(ROBOT, rate_hz=1000.0).max_speed * 1e-3 + 1e-12)
    _assert_counters_add_up(counters)


def test_superseding_needs_a_newer_command_right_behind():
    armed, on_step = _stalling(0.2)
    with running(max_age=0.0, on_step=on_step) as server:  # type: ignore[arg-type]
        raw = Raw(server, session=41)
        raw.hello()
        armed.set()
        raw.send(raw.command(1))
        time.sleep(0.05)
        # 5 then 3 (older, a replay): 5 is not superseded by it; then a bye ends the run, and a
        # command after the bye finds no session.
        for data in (raw.command(5), raw.command(3), Bye(raw.session, 0).encode(), raw.command(6)):
            raw.send(data)
        replies = [raw.recv() for _ in range(3)]
        counters = server.counters
        raw.close()
    assert [(type(r).__name__, r.seq) for r in replies] == [("Reply", 1), ("Reply", 5), ("Refused", 6)]
    assert counters["superseded"] == 0 and counters["out_of_order"] == 1 and counters["bye"] == 1
    _assert_counters_add_up(counters)


def test_the_client_counts_what_became_of_every_command():
    armed, on_step = _stalling(0.3)
    with running(on_step=on_step) as server:  # type: ignore[arg-type]
        with TeleopClient(*server.address, timeout=0.1) as client:
            client.hello()
            client.send(T0)
            with pytest.raises(CommandRejected):
                client.send((1e7, *POSE0[1:]))  # out of range: answered, not executed
            with pytest.raises(InvalidInput):
                client.send(np.full((4, 4), np.nan))  # refused by the client: nothing is sent
            armed.set()
            with pytest.raises(TeleopTimeout):
                client.send(T0)  # executed, but its reply comes after the stall: late
            time.sleep(0.3)
            reply = client.send(T0)  # reads the late reply on the way
            counters = dict(client.counters)
            client.drain()
        assert not reply.rejected
        assert _wait_for(lambda: server.counters["bye"] == 1)
    assert counters == {
        "sent": 4,
        "answered": 2,
        "rejected": 1,
        "refused": 0,
        "timeouts": 1,
        "send_errors": 0,
        "late_replies": 1,
        "ignored": 0,
    }
    assert counters["sent"] == sum(counters[k] for k in ("answered", "rejected", "refused", "timeouts"))


# --- watchdog ---------------------------------------------------------------------------------


def test_watchdog_holds_and_resumes_without_a_jump():
    ctrl = Controller(ROBOT, rate_hz=1000.0, max_linear_speed=1.0, max_angular_speed=2.0)
    max_step = ctrl.max_speed * ctrl.dt
    # 50 ms: long enough that a loaded machine's scheduling hiccup between paced commands does not
    # trip it, short against the 250 ms of silence below.
    # A generous max age: under load a paced command can sit in the socket for 50 ms (seen in make
    # test with a load average of 6), and this test is about the watchdog, not the age check.
    with running(controller=ctrl, watchdog=0.05, max_age=1.0) as server:
        with TeleopClient(*server.address, timeout=0.5) as client:
            client.hello()
            assert server.holding  # nothing commanded yet
            n = 60
            replies, _ = _paced(client, np.stack([_moved(T0, 0.2 * i / n) for i in range(n)]), 1000.0)
            assert replies[0].holding and not any(r.holding for r in replies[1:])
            assert not server.holding
            time.sleep(0.25)  # the master goes silent for 250 ms
            status = server.status()
            assert status.holding and status.counters["watchdog_holds"] == 1
            # Held where it came to rest: within the acceleration limits from where it was (the
            # deceleration itself: tests/test_server_v2.py).
            # Every joint slows by one factor, so all stop in the cycles the most loaded one needs.
            speed = np.abs(replies[-1].q - replies[-2].q)  # the last step
            braking = speed * (np.max(speed / (ctrl.max_acceleration * ctrl.dt**2)) + 2.0)
            assert np.all(np.abs(status.q - replies[-1].q) <= braking * (1 + 1e-9))
            # Meanwhile the master moved on: the next command is 5 cm and 0.15 rad away.
            far = _moved(T0, 0.2)
            far[:3, 3] += (-0.05, 0.0, 0.0)
            far[:3, :3] = so3_exp(np.array([0.15, 0.0, 0.0])) @ far[:3, :3]
            resumed, _ = _paced(client, np.stack([far] * 500), 1000.0)
        counters = server.counters
    assert resumed[0].holding and not any(r.holding for r in resumed[1:])
    q = np.stack([status.q] + [r.q for r in resumed])
    steps = np.abs(np.diff(q, axis=0))
    assert np.all(steps <= max_step * (1 + 1e-12))  # no jump at the resumption, nor after it
    assert resumed[0].flags & Status.TASK_BOUNDED  # the far command is approached in bounded steps
    tip = ROBOT.fk(q)[:, :3, 3]
    assert np.max(np.linalg.norm(np.diff(tip, axis=0), axis=1)) <= ctrl.dt * 1.0 * 1.01  # 1 m/s
    assert np.linalg.norm(ROBOT.fk(resumed[-1].q)[:3, 3] - far[:3, 3]) < 1e-6  # and it gets there
    assert counters["watchdog_holds"] == 1


# --- sessions ---------------------------------------------------------------------------------


def test_a_second_sender_is_refused_until_the_session_times_out():
    with running(session_timeout=0.3) as server:
        a = TeleopClient(*server.address)
        b = TeleopClient(*server.address)
        a.hello()
        a.send(T0)
        with pytest.raises(SessionRefused) as info:
            b.hello()
        assert info.value.reason == Reason.BUSY
        with pytest.raises(SessionRefused):
            b.send(T0)  # the hello inside send is refused too
        a.send(T0)  # the owner carries on
        time.sleep(0.4)  # a falls silent beyond the session timeout
        assert b.hello().session == b.session
        b.send(T0)
        with pytest.raises(SessionRefused) as info:
            a.send(T0)  # b owns the session now
        assert info.value.reason == Reason.BUSY
        counters = server.counters
        a.close()
        b.close()
    assert counters["sessions_expired"] == 1 and counters["hello"] == 2
    assert counters["busy"] == 3
    _assert_counters_add_up(counters)


def test_a_restarted_server_starts_from_the_state_it_is_given():
    ctrl = Controller(ROBOT, rate_hz=1000.0)
    with running(controller=ctrl) as server:
        port = server.address[1]
        with TeleopClient("127.0.0.1", port, timeout=0.5) as client:
            client.hello()
            replies, _ = _paced(client, np.stack([_moved(T0, i / 100) for i in range(100)]), 1000.0)
            stale = replies[-1].q
            assert np.max(np.abs(stale - Q0)) > 0.01
            # The server restarts on the same port from a new state q1, with the same controller.
            server.stop()
            time.sleep(0.1)
            server.close()
            q1 = Q0 + np.radians([5.0, -5.0, 5.0, 5.0, -5.0, 5.0])
            with running(controller=ctrl, q0=q1, port=port) as server2:
                with pytest.raises(SessionLost):
                    client.send(T0)  # the new server does not know the old session
                with TeleopClient(*server2.address, timeout=0.5) as fresh:
                    welcome = fresh.hello()
                    np.testing.assert_array_equal(welcome.q, q1)
                    np.testing.assert_allclose(welcome.pose[:3], ROBOT.fk(q1)[:3, 3], atol=1e-15)
                    reply = fresh.send(ROBOT.fk(q1))
                    np.testing.assert_allclose(reply.q, q1, atol=1e-12)  # holds q1, not the stale q


def test_server_rejects_bad_configuration():
    ctrl = Controller(ROBOT)
    with pytest.raises(InvalidInput):
        TeleopServer(ctrl, port=0)  # never reset, no q0
    with pytest.raises(InvalidInput):
        TeleopServer(ctrl, port=0, q0=[0.0] * 5)
    for kwargs in ({"watchdog": 0.0}, {"watchdog": 0.1, "session_timeout": 0.05}, {"max_age": -1.0}):
        with pytest.raises(InvalidParameter):
            TeleopServer(ctrl, port=0, q0=Q0, **kwargs)  # type: ignore[arg-type]


def test_client_errors_are_typed():
    with running() as server:
        with TeleopClient(*server.address) as client:
            with pytest.raises(InvalidInput):
                client.send(np.full((4, 4), np.nan))  # never sent
            with pytest.raises(InvalidInput):
                client.send((*POSE0[:3], 0.0, 0.0, 0.0, 3.0))
            with pytest.raises(InvalidInput):
                client.send("not a pose")
            reply = client.send(POSE0)
            assert reply.seq == 1 and not reply.rejected
            with pytest.raises(CommandRejected) as info:
                client.send(POSE0, timestamp_ns=1)  # earlier than the first command's timestamp
            assert info.value.reply.reason == Reason.TIME_REGRESSED
            np.testing.assert_array_equal(info.value.reply.q, reply.q)
        port = server.address[1]
    with TeleopClient("127.0.0.1", port, timeout=0.05) as client:
        with pytest.raises(TeleopTimeout):
            client.hello(retries=2)  # nobody listens any more
    with pytest.raises(InvalidInput):
        TeleopClient(timeout=0.0)


def test_default_q0_is_safe():
    for name in ("puma560", "ur5", "panda"):
        robot = robots.get(name)
        ctrl = Controller(robot)
        q0 = default_q0(robot)
        ctrl.reset(q0)
        ctrl.step(robot.fk(q0))
        rec = ctrl.last
        assert rec.damping == 0.0 and np.all(rec.joint_weights == 1.0), name
    planar = robots.planar((1.0, 0.5))
    np.testing.assert_array_equal(default_q0(planar), planar.mid_q())


# --- the command line -------------------------------------------------------------------------


def _start_serve(*args: str) -> tuple[subprocess.Popen[str], tuple[str, int]]:
    env = dict(os.environ, PYTHONPATH=str(SRC) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen(
        [sys.executable, "-m", "robustik", "serve", "--port", "0", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    deadline = time.monotonic() + 120.0
    assert proc.stdout is not None
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        m = re.search(r"listening on udp://([\d.]+):(\d+)", line)
        if m:
            return proc, (m.group(1), int(m.group(2)))
    proc.kill()
    raise AssertionError(f"robustik serve did not start: {proc.communicate(timeout=10)}")


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_serve_stops_cleanly_on_a_signal(signum):
    proc, address = _start_serve("--rate", "1000")
    try:
        with TeleopClient(*address, timeout=1.0) as client:
            client.hello()
            for _ in range(5):
                client.send(T0)
                time.sleep(0.002)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.sendto(MAGIC + b"garbage", address)
        time.sleep(0.05)
        proc.send_signal(signum)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "Traceback" not in out
    counts = dict(re.findall(r"^\s+(\w+)\s+(\d+)$", out, re.M))
    assert counts["received"] == "8" and counts["accepted"] == "5" and counts["bad_version"] == "1"
    assert counts["hello"] == "1" and counts["bye"] == "1" and counts["rejected"] == "1"


def test_serve_reports_usage_errors(capsys):
    from robustik import cli

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = str(taken.getsockname()[1])
        assert cli.main(["serve", "--port", port, "--duration", "0.1"]) == 2
        assert "cannot serve on udp://127.0.0.1:" in capsys.readouterr().err
    for argv, message in [
        (["--q0", "0", "0"], "needs 6 values"),
        (["--q0", "0", "0", "0", "0", "0", "1000", "--degrees"], "outside the joint limits"),
        (["--rate", "0"], "rate_hz"),
        (["--watchdog", "-1"], "watchdog"),
        (["--duration", "0"], "--duration"),
    ]:
        assert cli.main(["serve", "--port", "0", *argv]) == 2, argv
        assert message in capsys.readouterr().err, argv


def test_serve_stops_after_its_duration_and_packet_count():
    proc, _ = _start_serve("--duration", "0.3")
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert "counters:" in out
    proc, address = _start_serve("--max-packets", "3")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for _ in range(3):
            s.sendto(b"x", address)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert re.search(r"received\s+3", out) and re.search(r"bad_size\s+3", out)


def test_every_reason_is_exercised_by_these_tests():
    here = Path(__file__).parent
    source = "".join(
        (here / name).read_text() for name in ("test_server.py", "test_protocol.py", "test_server_v2.py")
    )
    for reason in Reason:
        if reason != Reason.OK:
            assert reason.name.lower() in source or f"Reason.{reason.name}" in source, reason
    assert {m.name for m in MessageType} == {
        *("HELLO", "COMMAND", "BYE", "WELCOME", "REPLY", "REFUSED"),
        *("MASKED", "TWIST", "SYNC", "HOLD"),  # version 2
    }


def test_benchmark_script_runs():
    script = Path(__file__).resolve().parent.parent / "benchmarks" / "bench_server.py"
    result = subprocess.run(
        [sys.executable, str(script), "--seconds", "0.2", "--fast-seconds", "0.2", "--busy", "1"],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    rows = [line for line in result.stdout.splitlines() if re.match(r"\s*(300Hz|1kHz|1kHz\+1|max) \|", line)]
    assert len(rows) == 4
    for row in rows:  # sent = answered + rejected + lost, and no loss that neither side counted
        sent, answered, rejected = map(int, row.split("|")[1].split())
        lost, _, _, _, unreported = map(int, row.split("|")[2].split())
        assert sent == answered + rejected + lost and unreported == 0, row


def test_soak_script_runs_and_its_checks_pass():
    script = Path(__file__).resolve().parent.parent / "benchmarks" / "soak_server.py"
    result = subprocess.run(
        [sys.executable, str(script), "--seconds", "3"],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert "- Checks: all passed; the server exited with 0 on SIGINT" in result.stdout
    counts = dict(re.findall(r"^- ([a-z ()_]+): ([\d,]+)$", result.stdout, re.M))
    assert int(counts["hostile sent"].replace(",", "")) > 100  # 10 % of about 3000


def test_teleop_drives_a_server_through_a_scenario(capsys):
    scenarios = pytest.importorskip("robustik.sim.scenarios")
    from robustik import cli

    q0 = scenarios.build_scenario(ROBOT, "track", rate_hz=300.0, quick=True).q0
    with running(rate_hz=300.0, q0=q0) as server:  # the scenario's own start: no approach
        argv = ["teleop", "--scenario", "track", "--quick", "--port", str(server.address[1]), "--json"]
        assert cli.main(argv) == 0
        figures = json.loads(capsys.readouterr().out)
        assert _wait_for(lambda: server.counters["bye"] == 1)
        counters = server.counters
    assert figures["scenario"] == "track" and figures["lost"] == 0, figures
    assert figures["rejected"] == 0, figures["rejected_by_reason"]
    assert figures["answered"] == figures["steps"] > 0 and figures["approach_steps"] == 0
    assert figures["pos_error_mm"]["max"] < 1e-6 and figures["rot_error_deg"]["max"] < 1e-6  # exact
    assert figures["round_trip_us"]["p50"] > 0 and figures["singular"] == 0.0
    assert counters["accepted"] == figures["steps"]
    with running(rate_hz=300.0) as server:  # elsewhere: an approach first, then the same scenario
        argv = ["teleop", "--scenario", "track", "--quick", "--port", str(server.address[1])]
        assert cli.main(argv) == 0
        out = capsys.readouterr().out
        assert re.search(r"\(\d+ approach commands before them", out) and "tracking, position" in out
        assert cli.main(["teleop", "--scenario", "nope", "--port", str(server.address[1])]) == 2
