"""A soak of the teleoperation server: 1 kHz for minutes, 10 % hostile packets, clients that restart.

The server runs in its own process (``robustik serve``, the Puma 560 with the paper's scheme, from
its safe default q0, ``--session-timeout 0.5``). This process is the master, speaking the protocol
by hand (:mod:`robustik.protocol`) so that it can also send what no client would:

- One valid command per period at 1 kHz (FK of slow seeded joint sinusoids around the welcome q),
  each waited for up to 0.1 s.
- Before about one in nine of them a hostile datagram (10 % of all sent): random bytes, truncated
  or padded commands, a wrong magic, version, type or reserved field, session 0, NaN or inf poses, a
  quaternion that is not unit, a position out of range, duplicates, replays of old commands, an
  earlier timestamp, another session id, a datagram larger than the receive buffer, a stray bye;
  and, from a second socket, commands, hellos and byes of an intruder.
- Every 10-30 s the master restarts: a new socket and session, after a bye (clean) or without one
  (abrupt: the new master is refused as busy until the old session times out).

Checked and reported: the server never exits; a rejected command's reply carries the unchanged q
(bit for bit); every executed step stays within the joint speed limits; the server executed no
more steps than the valid commands it was sent, and no reply carried the sequence number of a
hostile datagram that was not rejected (so no hostile datagram moved the arm); the
server's resident memory every 10 s (flat: its growth after the first minute); the round trip
percentiles, overall and per minute; the server's counters and the master's. Exit status 1 if a
check failed. Prints figures (``--markdown`` also writes them as a page).

Run: ``python benchmarks/soak_server.py [--minutes 10] [--markdown docs/soak.md]``.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import socket
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import robustik
from bench_server import motion, start_server, stop_server
from robustik import robots
from robustik.commands.bench import cpu_name
from robustik.commands.serve import default_q0
from robustik.controller import Controller
from robustik.protocol import (
    Bye,
    Command,
    Hello,
    ProtocolError,
    Refused,
    Reply,
    Welcome,
    decode,
    matrix_to_pose,
)

RATE = 1000.0  # [Hz]
TIMEOUT = 0.1  # [s] the master's wait for a reply
SESSION_TIMEOUT = 0.5  # [s]
HEADER_FAULTS = ("bad_size", "bad_magic", "bad_version", "bad_type", "bad_header")


def rss_kib(pid: int) -> int:
    """Resident memory of a process [KiB] (Linux), or -1."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        pass
    return -1


class Peer:
    """A UDP socket speaking the protocol by hand, with a session of its own."""

    def __init__(self, address: tuple[str, int], session: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.connect(address)
        self.session = session
        self.seq = 0
        self.sent: list[bytes] = []  # a few valid command datagrams, to replay
        self.hostile: dict[int, str] = {}  # the sequence numbers that hostile datagrams used up

    def close(self) -> None:
        """Close the socket (no bye)."""
        self.sock.close()

    def send(self, data: bytes) -> None:
        """Send a datagram."""
        self.sock.send(data)

    def command(self, pose: tuple[float, ...], ts: int | None = None) -> bytes:
        """The next command of the session (its sequence number used up), stamped now or ``ts``."""
        self.seq += 1
        ts = time.perf_counter_ns() if ts is None else ts
        return Command(self.session, self.seq, ts, pose).encode()  # type: ignore[arg-type]

    def recv(self, deadline: float) -> Reply | Refused | Welcome | None:
        """The next server packet, or ``None`` at the deadline (``time.perf_counter``)."""
        while (left := deadline - time.perf_counter()) > 0:
            self.sock.settimeout(left)
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                return None
            except ConnectionRefusedError:
                time.sleep(0.001)
                continue
            try:
                msg = decode(data)
            except ProtocolError:
                continue
            if isinstance(msg, (Reply, Refused, Welcome)):
                return msg
        return None


def hostile(rng: np.random.Generator, master: Peer, intruder: Peer, pose: tuple[float, ...]) -> str:
    """Send one hostile datagram; returns its kind."""
    good = bytearray(Command(master.session, master.seq + 1, time.perf_counter_ns(), pose).encode())  # type: ignore[arg-type]
    kind = int(rng.integers(0, 19))
    if kind == 0:
        master.send(rng.bytes(int(rng.integers(0, 300))))
        return "random bytes"
    if kind == 1:
        n = int(rng.integers(0, 88)) if rng.random() < 0.7 else int(rng.integers(89, 400))
        master.send(bytes(good[:n]) if n < 88 else bytes(good) + rng.bytes(n - 88))
        return "truncated or padded"
    if kind in (2, 3, 4, 5, 6):
        offset, values = {
            2: (0, [ord("X")]),
            3: (4, [0, 3, 255]),  # version 2 is served
            4: (5, [0, 4, 0x81, 0x82, 0x83, 0xFF]),
            5: (int(rng.choice([6, 7, 12, 13])), list(range(1, 256))),
            6: (8, [0]),
        }[kind]
        good[offset] = int(rng.choice(values))
        if kind == 6:
            good[8:12] = bytes(4)
        master.send(bytes(good))
        return ("magic", "version", "type", "reserved field", "session 0")[kind - 2]
    if kind in (7, 8, 9):
        bad = list(pose)
        if kind == 7:
            bad[int(rng.integers(0, 7))] = float(rng.choice([math.nan, math.inf, -math.inf]))
        elif kind == 8:
            # One factor for the whole quaternion, so its norm is the factor: never unit. (A factor
            # drawn per component made a unit quaternion about once in 3,000, which was executed.)
            factor = float(rng.choice([0.0, 0.5, 1.01, 1e9]))
            bad[3:] = [v * factor for v in bad[3:]]
        else:
            bad[int(rng.integers(0, 3))] = float(rng.choice([1e300, -1e7, 100.0]))
        master.send(master.command(tuple(bad)))
        master.hostile[master.seq] = ("nan or inf pose", "not a unit quaternion", "out of range")[kind - 7]
        return master.hostile[master.seq]
    if kind == 10:
        master.send(Command(master.session, master.seq, time.perf_counter_ns(), pose).encode())  # type: ignore[arg-type]
        return "duplicate"
    if kind == 11 and master.sent:
        master.send(master.sent[int(rng.integers(0, len(master.sent)))])
        return "replay"
    if kind == 12:
        master.send(Command(master.session ^ 0x5A5A, 2**63, 0, pose).encode())  # type: ignore[arg-type]
        return "other session"
    if kind == 13 and master.seq:  # the session's first command sets its clock: any stamp is valid
        master.send(master.command(pose, ts=1))
        master.hostile[master.seq] = "earlier timestamp"
        return "earlier timestamp"
    if kind == 14:
        master.send(bytes(good) + bytes(5000))
        return "oversized"
    if kind == 15:
        master.send(Bye(master.session ^ 0xFFFF, 0).encode())
        return "stray bye"
    intruder.seq += 1
    data = (
        Command(intruder.session, intruder.seq, time.perf_counter_ns(), pose).encode(),  # type: ignore[arg-type]
        Hello(intruder.session, 0).encode(),
        Bye(master.session, 0).encode(),  # the owner's session id, from another address
    )[int(rng.integers(0, 3))]
    intruder.send(data)
    return "intruder"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--minutes", type=float, default=10.0, help="length of the soak [min]")
    parser.add_argument("--seconds", type=float, help="length in seconds instead (a smoke test)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--markdown", type=Path, help="also write the figures to this page")
    args = parser.parse_args()
    seconds = args.seconds if args.seconds is not None else 60.0 * args.minutes
    rng = np.random.default_rng(args.seed)
    robot = robots.puma560()
    limits = Controller(robot, rate_hz=RATE)
    max_step = limits.max_speed * limits.dt
    q0 = default_q0(robot)
    # Two minutes of motion (less for a shorter soak), played forwards and backwards.
    poses = [matrix_to_pose(T) for T in motion(q0, int(min(seconds, 120.0) * RATE), RATE, seed=args.seed)]
    poses += poses[-2:0:-1]

    proc, address = start_server(RATE, "--session-timeout", str(SESSION_TIMEOUT))
    started = time.strftime("%Y-%m-%d %H:%M")
    counts: Counter[str] = Counter()
    kinds: Counter[str] = Counter()
    failures: list[str] = []
    rtt = np.zeros(int(seconds * RATE) + 10, dtype=np.int64)
    rtt_at = np.zeros_like(rtt)
    answered = 0
    memory: list[tuple[float, int]] = []
    intruder = Peer(address, session=0xBAD)
    master = Peer(address, session=int(rng.integers(1, 2**32)))
    q_last: np.ndarray | None = None
    uncertain = True  # an executed step may have gone unseen since q_last (a timeout, a restart)
    welcomed = False
    clock = time.perf_counter
    start = next_at = clock()
    end = start + seconds
    next_memory = start
    next_restart = start + rng.uniform(10, 30)
    i = 0
    try:
        while (now := clock()) < end:
            if now >= next_memory:
                memory.append((now - start, rss_kib(proc.pid)))
                next_memory += 10.0
                if proc.poll() is not None:
                    failures.append(f"the server exited with {proc.returncode}")
                    break
            if not welcomed or now >= next_restart:  # (re)start: hello until welcomed
                if welcomed:
                    counts["restarts"] += 1
                    if rng.random() < 0.5:
                        master.send(Bye(master.session, 0).encode())
                        counts["clean restarts"] += 1
                    master.close()
                    master = Peer(address, session=int(rng.integers(1, 2**32)))
                    next_restart = now + rng.uniform(10, 30)
                give_up = clock() + 5.0
                while clock() < give_up:
                    master.send(Hello(master.session, time.perf_counter_ns()).encode())
                    msg = master.recv(clock() + 0.05)
                    if isinstance(msg, Welcome) and msg.session == master.session:
                        q_last, uncertain, welcomed = msg.q, False, True
                        break
                    if isinstance(msg, Refused):
                        counts["hello refused (busy)"] += 1
                        time.sleep(0.02)
                else:
                    failures.append("no welcome within 5 s")
                    break
                next_at = clock()
            while (wait := next_at - clock()) > 0:
                if wait > 3e-4:
                    time.sleep(wait - 2e-4)
            next_at = max(next_at + 1.0 / RATE, clock())
            pose = poses[i % len(poses)]
            i += 1
            # A hostile datagram before the command (read with it, it may be superseded) or after
            # its reply (alone: a bad pose is answered as rejected, read in the next period).
            hostile_now = rng.random() < 1 / 9
            hostile_after = hostile_now and rng.random() < 0.5
            if hostile_now and not hostile_after:
                kinds[hostile(rng, master, intruder, pose)] += 1
                counts["hostile sent"] += 1
            data = master.command(pose)
            if master.seq % 97 == 0:
                master.sent = [*master.sent[-9:], data]
            sent_at = time.perf_counter_ns()
            master.send(data)
            counts["valid sent"] += 1
            deadline = clock() + TIMEOUT
            while True:
                msg = master.recv(deadline)
                if msg is None:
                    counts["timeouts"] += 1
                    uncertain = True
                    break
                if isinstance(msg, Refused):
                    if msg.session == master.session and msg.seq == master.seq:
                        counts["valid refused"] += 1  # the session was lost: hello again
                        welcomed = False
                        break
                    counts[f"hostile refused ({msg.reason.name.lower()})"] += 1
                    continue
                if not isinstance(msg, Reply) or msg.session != master.session:
                    continue
                if msg.rejected:
                    if q_last is not None and not uncertain and not np.array_equal(msg.q, q_last):
                        failures.append(f"a rejected command ({msg.reason.name}) moved the arm")
                    counts["valid rejected" if msg.seq == master.seq else "hostile rejected"] += 1
                    if msg.seq == master.seq:
                        break
                    continue
                if (
                    q_last is not None
                    and not uncertain
                    and np.any(np.abs(msg.q - q_last) > max_step * (1 + 1e-9))
                ):
                    failures.append("a step beyond the speed limits")
                q_last = msg.q
                if msg.seq != master.seq:
                    counts["late replies"] += 1
                    what = master.hostile.get(msg.seq)
                    if what is not None:
                        failures.append(f"a hostile datagram ({what}) was executed")
                    continue
                counts["executed"] += 1
                uncertain = False
                rtt[answered] = time.perf_counter_ns() - sent_at
                rtt_at[answered] = int((clock() - start) * 1e3)
                answered += 1
                break
            if hostile_after:
                kinds[hostile(rng, master, intruder, pose)] += 1
                counts["hostile sent"] += 1
        elapsed = clock() - start
        memory.append((elapsed, rss_kib(proc.pid)))
        master.send(Bye(master.session, 0).encode())
        time.sleep(0.2)
    finally:
        master.close()
        intruder.close()
        alive = proc.poll() is None
        counters = stop_server(proc)
    if not alive:
        failures.append("the server was not running at the end")
    if proc.returncode != 0:
        failures.append(f"the server exited with {proc.returncode} on SIGINT")
    # Every executed step came from a valid command: no more steps than the valid commands that were
    # not answered as rejected or refused, and at least those whose reply arrived (in time or late).
    # Without timeouts the two bounds meet.
    executed_seen = counts["executed"] + counts["late replies"]
    most = counts["valid sent"] - counts["valid rejected"] - counts["valid refused"]
    if not executed_seen <= counters.get("accepted", -1) <= most:
        failures.append(
            f"the server executed {counters.get('accepted')} steps; valid commands not rejected {most}, "
            f"executions seen {executed_seen}"
        )
    header_faults = sum(counters.get(k, 0) for k in HEADER_FAULTS)

    us = rtt[:answered] / 1e3
    pct = (50, 99, 99.9)
    lines = [
        f"Soak of `robustik serve` ({started}, {elapsed / 60:.1f} min): robustik {robustik.__version__}, "
        f"Python {platform.python_version()}, numpy {np.__version__}, {platform.system()} "
        f"{platform.release()}, {cpu_name()}, {os.cpu_count()} CPUs, load average at the end "
        f"{os.getloadavg()[0]:.1f}.",
        "",
        f"- Checks: {'all passed' if not failures else '; '.join(sorted(set(failures)))}; the server "
        f"exited with {proc.returncode} on SIGINT (0 crashes).",
        f"- Datagrams: {counts['valid sent']:,} valid commands, {counts['hostile sent']:,} hostile "
        f"({100 * counts['hostile sent'] / max(1, counts['valid sent'] + counts['hostile sent']):.1f} %), "
        f"{counts['restarts']} master restarts ({counts['clean restarts']} with a bye).",
        f"- Valid commands: {counts['executed']:,} executed and answered in time, "
        f"{counts['valid rejected']:,} rejected (late or rate limited after a stall), "
        f"{counts['timeouts']:,} not answered within {TIMEOUT * 1e3:g} ms "
        f"({counts['late replies']:,} answered later, {counters.get('superseded', 0):,} superseded, "
        f"{counters.get('sequence_gaps', 0):,} never received); the server executed "
        f"{counters.get('accepted', 0):,} steps.",
        "- Round trip of the executed commands [µs]: "
        + ", ".join(f"p{p:g} {np.percentile(us, p):,.0f}" for p in pct)
        + f", max {us.max():,.0f}.",
        f"- Server memory (resident, KiB) every 10 s: first {memory[0][1]:,}, after 1 min "
        f"{next((m for t, m in memory if t >= 60.0), memory[-1][1]):,}, last {memory[-1][1]:,}, "
        f"max {max(m for _, m in memory):,}.",
        f"- Header faults counted by the server: {header_faults:,}.",
        "",
        "| minute | executed | round trip p50 / p99 / max [µs] | server memory [KiB] |",
        "|---|---|---|---|",
    ]
    minute = rtt_at[:answered] // 60_000
    for m in range(int(minute.max()) + 1 if answered else 0):
        sel = us[minute == m]
        mem = [kib for t, kib in memory if m * 60 <= t < (m + 1) * 60]
        if sel.size:
            lines.append(
                f"| {m + 1} | {sel.size:,} | {np.percentile(sel, 50):,.0f} / {np.percentile(sel, 99):,.0f} / "
                f"{sel.max():,.0f} | {mem[-1] if mem else memory[-1][1]:,} |"
            )
    lines += ["", "Hostile datagrams sent, by kind:", ""]
    lines += [f"- {k}: {v:,}" for k, v in sorted(kinds.items())]
    lines += ["", "The server's counters at the end:", ""]
    lines += [f"- {k}: {v:,}" for k, v in counters.items()]
    lines += ["", "The master's counts:", ""]
    lines += [f"- {k}: {v:,}" for k, v in sorted(counts.items())]
    text = "\n".join(lines)
    print(text)
    if args.markdown:
        args.markdown.write_text(
            "# Soak of the teleoperation server\n\nGenerated by `make soak` "
            "(`python benchmarks/soak_server.py --markdown docs/soak.md`); see "
            "[reliability.md](reliability.md).\n\n" + text + "\n"
        )
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
