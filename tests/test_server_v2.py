"""Version 2 of the teleoperation protocol over real sockets: masked targets, twists, sync, hold.

Hostile packets of each new kind never reach the controller (its state is unchanged bit for bit),
each lands in its counter; version-1 clients are served as before; the watchdog's hold brings the
arm to rest within the acceleration limits. Every loop is bounded; every socket has a timeout.
"""

from __future__ import annotations

import math
import struct
import time

import numpy as np
import pytest

from robustik import InvalidInput
from robustik.client import CommandRejected, TeleopClient, TeleopError
from robustik.controller import Controller
from robustik.protocol import (
    HOLD,
    LATEST_VERSION,
    MASKED,
    SYNC_HEAD,
    TWIST,
    Command,
    Hello,
    Hold,
    MaskedCommand,
    MessageType,
    Reason,
    Reply,
    Status,
    Sync,
    Twist,
    Welcome,
    decode,
    matrix_to_pose,
    reply_size,
    welcome_size,
)
from robustik.server import TeleopServer
from robustik.spatial import se3_exp
from test_server import POSE0, Q0, ROBOT, T0, Raw, _assert_counters_add_up, _wait_for, running

N = ROBOT.n
FAR = T0.copy()
FAR[:3, 3] += (-0.15, 0.1, 0.05)  # reachable, far enough that the arm runs at its limits


def _state(server: TeleopServer) -> tuple[bytes, ...]:
    """What a rejected packet must leave as it was, as bytes (a bit-for-bit comparison)."""
    st = server.controller.state()
    command = b"" if st.command is None else st.command.tobytes()
    return (st.q.tobytes(), st.dq.tobytes(), st.dq_requested.tobytes(), command, st.ramps.tobytes())


class Raw2(Raw):
    """A bare socket speaking version 2 by hand."""

    seq = 0

    def hello2(self) -> Welcome:
        self.send(Hello(self.session, time.perf_counter_ns(), LATEST_VERSION).encode())
        msg = self.recv()
        assert isinstance(msg, Welcome) and msg.version == LATEST_VERSION, msg
        return msg

    def next(self) -> tuple[int, int]:
        self.seq += 1
        return self.seq, time.perf_counter_ns()

    def exchange(self, data: bytes) -> Reply:
        self.send(data)
        msg = self.recv()
        assert isinstance(msg, Reply), msg
        return msg


def _moving(raw: Raw2, count: int = 30) -> None:
    """A few executed commands towards FAR: the arm moves (dq != 0) when the hostile packets come."""
    for _ in range(count):
        seq, ts = raw.next()
        reply = raw.exchange(Command(raw.session, seq, ts, matrix_to_pose(FAR), LATEST_VERSION).encode())
        assert not reply.rejected, reply
        time.sleep(0.0012)  # under the rate limit


def _twist(raw: Raw2, twist: tuple[float, ...], frame: int = 0) -> bytes:
    seq, ts = raw.next()
    return Twist(raw.session, seq, ts, twist, frame).encode()  # type: ignore[arg-type]


def _masked(raw: Raw2, mask: tuple[float, ...], pose: tuple[float, ...] = POSE0) -> bytes:
    seq, ts = raw.next()
    return MaskedCommand(raw.session, seq, ts, pose, mask).encode()  # type: ignore[arg-type]


def _sync(raw: Raw2, q: np.ndarray) -> bytes:
    seq, ts = raw.next()
    return Sync(raw.session, seq, ts, np.asarray(q, dtype=float)).encode()


def _hostile(raw: Raw2) -> list[tuple[bytes, str, bool]]:
    """(datagram, the counter it must land in, whether it is answered) for each new kind."""
    nan, inf = math.nan, math.inf
    cases: list[tuple[bytes, str, bool]] = []
    # TWIST
    cases.append((_twist(raw, (nan, 0, 0, 0, 0, 0)), "nonfinite", True))
    cases.append((_twist(raw, (0, 0, 0, 0, -inf, 0)), "nonfinite", True))
    cases.append((_twist(raw, (0.01, 0, 0, 0, 0, 0), frame=3), "bad_frame", True))
    cases.append((_twist(raw, (0.01, 0, 0, 0, 0, 0), frame=255), "bad_frame", True))
    cases.append((_twist(raw, (1e300, 0, 0, 0, 0, 0)), "out_of_range", True))
    cases.append((_twist(raw, (0, 0, 0, 0, 0, 1e4)), "out_of_range", True))  # > half a turn per ms
    good = _twist(raw, (0.01, 0, 0, 0, 0, 0))
    cases.append((good[:-1], "bad_size", False))
    cases.append((good + b"\x00", "bad_size", False))
    bad = bytearray(good)
    bad[13] = 1  # the reserved byte after the frame
    cases.append((bytes(bad), "bad_header", False))
    # MASKED
    for mask in ((0, 0, 0, 0, 0, 0), (1, 1, 1, -1, 0, 0), (nan, 1, 1, 1, 1, 1), (1, 1, 1, inf, 0, 0)):
        cases.append((_masked(raw, mask), "bad_mask", True))
    cases.append((_masked(raw, (1, 1, 1, 0, 0, 0), (nan, *POSE0[1:])), "nonfinite", True))
    cases.append(
        (_masked(raw, (1, 1, 1, 0, 0, 0), (*POSE0[:3], 0.0, 0.0, 0.0, 2.0)), "not_unit_quaternion", True)
    )
    cases.append((_masked(raw, (1, 1, 1, 0, 0, 0), (1e7, *POSE0[1:])), "out_of_range", True))
    good = _masked(raw, (1, 1, 1, 0, 0, 0))
    cases.append((good[:-8], "bad_size", False))
    cases.append((good + bytes(8), "bad_size", False))
    # SYNC
    q = Q0.copy()
    q[2] = math.nan
    cases.append((_sync(raw, q), "nonfinite", True))
    q = Q0.copy()
    q[0] = ROBOT.upper[0] + 0.5  # beyond the tolerance (0.02 rad)
    cases.append((_sync(raw, q), "outside_limits", True))
    q = Q0.copy()
    q[5] = ROBOT.lower[5] - 0.03
    cases.append((_sync(raw, q), "outside_limits", True))
    cases.append((_sync(raw, Q0[:5]), "bad_size", False))  # n = 5 for a 6-joint server
    good = _sync(raw, Q0)
    cases.append((good[:-8], "bad_size", False))  # n says 6, five values follow
    short = bytearray(good[:-8])
    short[12] = 5  # n says 5, five values follow: not the server's n
    cases.append((bytes(short), "bad_size", False))
    # HOLD
    seq, ts = raw.next()
    good = Hold(raw.session, seq, ts).encode()
    cases.append((good[:-1], "bad_size", False))
    bad = bytearray(good)
    bad[12] = 9
    cases.append((bytes(bad), "bad_header", False))
    # The new kinds in version 1: unknown types there.
    for data in (_twist(raw, (0.01, 0, 0, 0, 0, 0)), _masked(raw, (1, 1, 1, 0, 0, 0)), _sync(raw, Q0)):
        old = bytearray(data)
        old[4] = 1
        cases.append((bytes(old), "bad_type", False))
    seq, ts = raw.next()
    old = bytearray(Hold(raw.session, seq, ts).encode())
    old[4] = 1
    cases.append((bytes(old), "bad_type", False))
    return cases


def test_layouts():
    assert (MASKED.size, TWIST.size, SYNC_HEAD.size, HOLD.size) == (136, 80, 32, 32)
    assert reply_size(6, 2) == 56 + 96 and reply_size(6) == 104
    for msg in (
        MaskedCommand(5, 2, 3, POSE0, (1.0, 1.0, 1.0, 0.0, 0.0, 0.5)),  # type: ignore[arg-type]
        Twist(5, 2, 3, (0.1, 0.0, 0.0, 0.0, 0.2, 0.0), 2),
        Sync(5, 2, 3, Q0),
        Hold(5, 2, 3),
        Command(5, 2, 3, POSE0, LATEST_VERSION),  # type: ignore[arg-type]
        Hello(5, 3, LATEST_VERSION),
    ):
        data = msg.encode()
        assert decode(data).encode() == data
    reply = Reply(5, 2, 3, Status.HELD, Reason.OK, 4, 255, 0.0, math.nan, Q0, 2, Q0 * 2.0)
    back = decode(reply.encode())
    assert isinstance(back, Reply) and back.version == 2 and back.velocity is not None
    np.testing.assert_array_equal(back.velocity, Q0 * 2.0)


def test_hostile_packets_of_the_new_kinds_change_nothing():
    # No age check: the packets are built (and time-stamped) before they are sent.
    with running(watchdog=5.0, session_timeout=10.0, max_age=0.0) as server:
        raw = Raw2(server)
        try:
            raw.hello2()
            _moving(raw)
            before = _state(server)
            assert np.any(server.controller.state().dq != 0.0)  # the arm is moving
            expected: dict[str, int] = {}
            for data, counter, answered in _hostile(raw):
                count = server.counters[counter]
                raw.send(data)
                if answered:
                    reply = raw.recv()
                    assert isinstance(reply, Reply) and reply.rejected, (counter, reply)
                    assert reply.reason.name.lower() == counter and reply.version == LATEST_VERSION
                    np.testing.assert_array_equal(reply.q, np.frombuffer(before[0]))
                    assert reply.velocity is not None
                else:
                    assert _wait_for(lambda c=counter, k=count: server.counters[c] > k), counter
                    assert raw.no_answer(0.02), counter
                assert server.counters[counter] == count + 1, counter
                assert _state(server) == before, counter  # bit for bit
                expected[counter] = expected.get(counter, 0) + 1
            counters = server.counters
        finally:
            raw.close()
    _assert_counters_add_up(counters)
    assert counters["accepted"] == 30
    for counter in ("bad_frame", "bad_mask", "outside_limits"):
        assert counters[counter] == expected[counter]


def test_version_1_is_served_as_before_and_version_2_carries_the_velocity():
    with running(watchdog=5.0, session_timeout=10.0) as server:
        old, new = Raw(server, session=5), Raw2(server, session=6)
        try:
            old.send(Hello(5, time.perf_counter_ns()).encode())
            data = old.sock.recv(4096)
            assert len(data) == welcome_size(N) and data[4] == 1
            old.send(old.command(1))
            data = old.sock.recv(4096)
            assert len(data) == reply_size(N) and data[4] == 1  # today's layout
            reply = decode(data)
            assert isinstance(reply, Reply) and reply.velocity is None and not reply.rejected
            old.send(Command(5, 2, time.perf_counter_ns(), POSE0).encode()[:20])
            # A version-2 hello from another sender is refused in version 2 while the session is busy.
            new.send(Hello(6, time.perf_counter_ns(), LATEST_VERSION).encode())
            refused = new.sock.recv(4096)
            assert refused[4] == LATEST_VERSION and decode(refused).reason == Reason.BUSY  # type: ignore[union-attr]
            old.send(struct.pack("<4sBBHIIQ", b"RKTP", 1, MessageType.BYE, 0, 5, 0, 0))
            assert _wait_for(lambda: server.status().session == 0)
            time.sleep(0.01)
            new.hello2()
            q_before = server.controller.q
            time.sleep(0.002)
            seq, ts = new.next()
            reply = new.exchange(Command(6, seq, ts, matrix_to_pose(FAR), LATEST_VERSION).encode())
            assert reply.version == LATEST_VERSION and reply.velocity is not None
            rate = server.controller.rate_hz
            np.testing.assert_allclose(reply.velocity, (reply.q - q_before) * rate, rtol=1e-9, atol=1e-9)
            assert np.any(reply.velocity != 0.0)
        finally:
            old.close()
            new.close()


def test_each_new_kind_does_what_the_controller_does():
    ctrl = Controller(ROBOT, rate_hz=1000.0)
    with running(controller=ctrl, watchdog=5.0, session_timeout=10.0) as server:
        with TeleopClient(*server.address, timeout=1.0) as client:
            assert client.hello().version == LATEST_VERSION
            # A masked target: position only; the record says which rows were active.
            mask = (1.0, 1.0, 1.0, 0.0, 0.0, 0.0)
            reply = client.send(FAR, mask=mask)
            assert not reply.rejected
            np.testing.assert_array_equal(server.controller.last.task_mask, mask)
            time.sleep(0.002)
            client.send(FAR)  # the next command without a mask has the controller's
            np.testing.assert_array_equal(server.controller.last.task_mask, ctrl.task_mask)
            # Sync: the command becomes the measured joints (inside the tolerance beyond a limit too).
            q = server.controller.q + 0.01
            reply = client.sync(q)
            assert reply.flags & Status.SYNCED
            np.testing.assert_array_equal(reply.q, q)
            np.testing.assert_array_equal(server.controller.q, q)
            # Holds decelerate to rest within the acceleration bound.
            dq = [server.controller.state().dq]
            for _ in range(400):
                time.sleep(0.0011)
                reply = client.hold()
                assert reply.flags & Status.HELD
                dq.append(server.controller.state().dq)
                if not np.any(dq[-1]):
                    break
            change = np.abs(np.diff(np.array(dq), axis=0))
            assert np.all(change <= ctrl.max_acceleration * ctrl.dt**2 * (1 + 1e-9))
            assert not np.any(dq[-1])  # at rest
            # A tool-frame twist: the commanded pose is T exp(xi dt) per executed twist.
            start = server.controller.commanded_pose()
            xi = np.array([0.02, -0.01, 0.0, 0.0, 0.0, 0.1])
            for _ in range(50):
                time.sleep(0.0011)
                reply = client.send_twist(xi, "tool")
            np.testing.assert_allclose(
                server.controller.commanded_pose(), start @ se3_exp(50 * ctrl.dt * xi), atol=1e-12
            )
            np.testing.assert_allclose(reply.velocity, server.controller.velocity)
            counters = client.counters
        assert server.counters["accepted"] == counters["answered"]
    assert counters["answered"] == counters["sent"]


def test_the_client_checks_the_new_kinds_before_sending():
    with running(watchdog=5.0, session_timeout=10.0) as server:
        with TeleopClient(*server.address, timeout=1.0) as client:
            client.hello()
            for call in (
                lambda: client.send(T0, mask=(0, 0, 0, 0, 0, 0)),
                lambda: client.send(T0, mask=(1, 1, 1)),
                lambda: client.send(T0, mask=(1, 1, 1, -1, 0, 0)),
                lambda: client.send_twist([math.nan, 0, 0, 0, 0, 0]),
                lambda: client.send_twist([0, 0, 0, 0, 0]),
                lambda: client.send_twist([0, 0, 0, 0, 0, 0], "world"),
                lambda: client.sync(Q0[:5]),
                lambda: client.sync(np.full(N, math.inf)),
            ):
                with pytest.raises(InvalidInput):
                    call()
            assert client.counters["sent"] == 0
            q = Q0.copy()
            q[0] = ROBOT.upper[0] + 1.0
            with pytest.raises(CommandRejected) as info:
                client.sync(q)
            assert info.value.reply.reason == Reason.OUTSIDE_LIMITS
        with TeleopClient(*server.address, timeout=1.0, version=1) as old:
            assert old.hello().version == 1
            assert old.send(T0).velocity is None
            for call in (
                lambda: old.send(T0, mask=(1, 1, 1, 0, 0, 0)),
                lambda: old.send_twist([0, 0, 0, 0, 0, 0]),
                lambda: old.sync(Q0),
                lambda: old.hold(),
            ):
                with pytest.raises(TeleopError):
                    call()
        with pytest.raises(InvalidInput):
            TeleopClient(*server.address, version=3)


def test_the_watchdog_brings_the_arm_to_rest_within_the_acceleration_limits():
    ctrl = Controller(ROBOT, rate_hz=1000.0)
    steps: list[tuple[np.ndarray, int]] = []

    def on_step(q: np.ndarray, flags: int) -> None:
        steps.append((q.copy(), flags))

    with running(controller=ctrl, watchdog=0.05, session_timeout=5.0, on_step=on_step) as server:
        with TeleopClient(*server.address, timeout=0.5) as client:
            client.hello()
            for _ in range(150):  # towards a far target: the joints run at speed
                client.send(FAR)
                time.sleep(0.001)
            assert np.any(ctrl.state().dq != 0.0)
            commanded = len(steps)
            assert _wait_for(lambda: server.holding and not server.braking, timeout=5.0)
            status = server.status()
    assert status.counters["watchdog_holds"] == 1
    held = steps[commanded:]
    assert len(held) == status.counters["hold_steps"] >= 2
    assert all(flags == Status.WATCHDOG_HOLD | Status.HELD for _, flags in held)
    q = np.array([steps[commanded - 2][0], steps[commanded - 1][0]] + [s for s, _ in held])
    dq = np.diff(q, axis=0)
    bound = ctrl.max_acceleration * ctrl.dt**2 * (1 + 1e-9) + 1e-15
    assert np.all(np.abs(np.diff(dq, axis=0)) <= bound)  # from the last command on
    assert np.all(np.abs(dq) <= ctrl.max_speed * ctrl.dt * (1 + 1e-12))
    assert not np.any(dq[-1]) and np.any(dq[0])  # it was moving; it came to rest
    np.testing.assert_array_equal(status.q, q[-1])
    assert ROBOT.within_limits(q[-1])
