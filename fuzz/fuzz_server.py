"""Fuzz target: the server's per-packet path, datagrams through real sockets on loopback.

The input is a sequence of datagrams, each ``[sender: u8][length: u16 LE][bytes]``, sent from the
first (even sender byte) or the second of two sockets to a fresh :class:`~robustik.server.TeleopServer`
(Puma 560, 1 kHz, from the safe q0), which then serves them all (read in batches as they queued up).
Promises checked:

- the server never raises, and its counters add up (each datagram counted once);
- the joint command stays finite and within the limits (a sync's measured q may be up to the
  server's tolerance outside them: the step after it does not leave them further), and each step
  (executed, or the watchdog hold's) within the joint speed limits;
- a rejected command's reply carries a joint command that stood (the arm did not move for it);
- the server executes no more commands than the datagrams that are valid commands of any kind
  (version 1 or 2) with valid payloads.
"""

from __future__ import annotations

import atexit
import socket
import struct
import sys

import common

with common.instrumented(__name__ == "__main__"):
    import numpy as np

    from robustik import protocol, robots
    from robustik.commands.serve import default_q0
    from robustik.controller import Controller
    from robustik.server import TeleopServer

MAX_DATAGRAMS = 64
ROBOT = robots.puma560()
Q0 = default_q0(ROBOT)
CONTROLLER = Controller(ROBOT, rate_hz=1000.0)
MAX_STEP = CONTROLLER.max_speed * CONTROLLER.dt * (1 + 1e-12)
_SENDERS: list[socket.socket] = []


def datagrams(data: bytes) -> list[tuple[int, bytes]]:
    """Split the input into ``(sender, datagram)`` pairs (see the module docstring)."""
    out = []
    i = 0
    while i + 3 <= len(data) and len(out) < MAX_DATAGRAMS:
        sender = data[i] & 1
        (length,) = struct.unpack_from("<H", data, i + 1)
        length = min(length, 4096)
        out.append((sender, data[i + 3 : i + 3 + length]))
        i += 3 + length
    return out


def _valid_command(payload: bytes, max_position: float) -> bool:
    try:
        msg = protocol.decode(payload)
    except protocol.ProtocolError:
        return False
    if isinstance(msg, (protocol.Command, protocol.MaskedCommand)):
        ok = protocol.pose_reason(*msg.pose, max_position) == 0
        return ok and (not isinstance(msg, protocol.MaskedCommand) or protocol.mask_reason(*msg.mask) == 0)
    if isinstance(msg, protocol.Twist):
        return all(np.isfinite(msg.twist)) and msg.frame < len(protocol.FRAMES)
    if isinstance(msg, protocol.Sync):
        return msg.q.size == ROBOT.n and bool(np.all(np.isfinite(msg.q)))
    return isinstance(msg, protocol.Hold)


def check(data: bytes) -> None:
    """Serve the datagrams of ``data`` and check the promises (see the module docstring)."""
    packets = datagrams(data)
    executed = [Q0]  # the joint command, and each executed step's (and each sync's, each hold step's)
    kinds = [0]  # their flags

    def on_step(q: np.ndarray, flags: int) -> None:
        executed.append(q.copy())
        kinds.append(flags)

    server = TeleopServer(CONTROLLER, "127.0.0.1", 0, q0=Q0, on_step=on_step)
    try:
        if not _SENDERS:
            for _ in range(2):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                s.setblocking(False)
                _SENDERS.append(s)
            atexit.register(lambda: [s.close() for s in _SENDERS])
        for s in _SENDERS:
            s.connect(server.address)
        sent = 0
        for sender, payload in packets:
            try:
                _SENDERS[sender].send(payload)
                sent += 1
            except OSError:  # e.g. larger than the socket's buffer: never delivered
                pass
        server.serve_forever(duration=0.5, max_packets=sent)
        counters = server.counters
    finally:
        server.close()
    events = {
        "received",
        "watchdog_holds",
        "hold_steps",
        "sessions_expired",
        "sequence_gaps",
        "socket_errors",
    }
    assert counters["received"] == sum(v for k, v in counters.items() if k not in events), counters
    tol = server.sync_tolerance
    for q in executed:
        assert np.all(np.isfinite(q)) and np.all(q >= ROBOT.lower - tol) and np.all(q <= ROBOT.upper + tol), q
    valid = sum(1 for _, p in packets if _valid_command(p, server.max_position))
    brakes = counters["hold_steps"]  # the watchdog hold's own steps
    assert sum(1 for f in kinds if f & protocol.Status.HELD and f & protocol.Status.WATCHDOG_HOLD) >= brakes
    assert counters["accepted"] == len(executed) - 1 - brakes <= valid, (counters, valid)
    synced = np.array([bool(f & protocol.Status.SYNCED) for f in kinds[1:]], dtype=bool)
    steps = np.abs(np.diff(np.array(executed), axis=0))[~synced]
    assert np.all(steps <= MAX_STEP), steps
    for before, after, flags in zip(executed[:-1], executed[1:], kinds[1:], strict=True):
        if not flags & protocol.Status.SYNCED and ROBOT.within_limits(before):
            assert ROBOT.within_limits(after), (before, after)
    # Each sender's replies, in order: the executed ones are the steps above, in that order, and a
    # rejection carries the joint command that stood (one of them).
    stood = {q.tobytes() for q in executed}
    for s in _SENDERS:
        ok = []
        while True:
            try:
                answer = s.recv(4096)
            except OSError:
                break
            msg = protocol.decode(answer)
            if isinstance(msg, protocol.Reply):
                assert msg.q.tobytes() in stood, msg
                if not msg.rejected:
                    ok.append(msg.q.tobytes())
        it = iter(q.tobytes() for q in executed[1:])
        assert all(q in it for q in ok)  # a subsequence


if __name__ == "__main__":
    common.fuzz(check)
    sys.exit(0)
