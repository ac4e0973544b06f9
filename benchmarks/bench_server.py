"""Round trips through the teleoperation server: sustained command rate and latency on loopback.

The server runs in its own process (``robustik serve``, the Puma 560 with the paper's scheme, from
its safe default q0); this process is the master: a :class:`robustik.client.TeleopClient` that sends
a smooth seeded motion (FK of slow joint sinusoids around the welcome q) and waits for each reply.

- ``300 Hz`` and ``1 kHz``: the master sends one command per period (sleep, then spin for the last
  0.2 ms) and never catches up after a late period, as a sampling master does; the server runs at
  the same ``--rate``.
- ``1kHz+2``: as ``1kHz``, with two busy processes (a pure-Python loop each) started beside the
  server and the master, so that on a machine with few cores both contend for the CPU.
- ``max``: commands back to back, each sent when the previous reply is in. The server runs with
  ``--rate 100000`` so that its rate limiter (one control step per ``1 / rate``) does not bite: this
  row measures the server's throughput, not a control rate to use.

Per row: commands sent, answered in time, rejected, and the fate of the others: ``lost`` (no reply
within the client's 0.1 s), of which ``late`` (the reply came after the client gave up: the client's
count), ``supsd`` (superseded by a newer command that queued up behind it: the server's count) and
``gaps`` (never received: the server's sequence gaps); ``unrep`` is what neither side accounts for
(lost - late - supsd - gaps, expected 0). Then the achieved rate, the round trip (send to reply, on
the master's clock) p50 / p99 / max, and the server's own time per command (from receipt to reply,
reported in each reply) p50 / p99. The goal is a p99 round trip under 1 ms at 1 kHz. Prints figures;
asserts nothing.

Run: ``python benchmarks/bench_server.py [--seconds 10] [--fast-seconds 5] [--busy 2]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import signal
import subprocess
import sys
import time

import numpy as np

import robustik
from robustik import robots
from robustik.client import CommandRejected, TeleopClient, TeleopTimeout
from robustik.commands.bench import cpu_name


def start_server(rate: float, *options: str) -> tuple[subprocess.Popen[str], tuple[str, int]]:
    """``robustik serve`` on a free port with ``options``; returns the process and its address."""
    cmd = [sys.executable, "-m", "robustik", "serve", "--port", "0", "--rate", str(rate), *options]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        m = re.search(r"listening on udp://([\d.]+):(\d+)", line)
        if m:
            return proc, (m.group(1), int(m.group(2)))
        if not line:
            break
    proc.kill()
    raise SystemExit(f"robustik serve did not start: {proc.communicate()[1]}")


def stop_server(proc: subprocess.Popen[str]) -> dict[str, int]:
    """Stop the server with SIGINT; its counters as it printed them."""
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=30)
    if proc.returncode != 0:
        print(err, file=sys.stderr)
    return {k: int(v) for k, v in re.findall(r"^\s+(\w+)\s+(\d+)$", out, re.M)}


def motion(q0: np.ndarray, count: int, rate: float, seed: int = 0) -> np.ndarray:
    robot = robots.puma560()
    rng = np.random.default_rng(seed)
    t = np.arange(count) / rate
    freqs = rng.uniform(0.05, 0.3, robot.n)
    amps = rng.uniform(0.05, 0.2, robot.n)
    Q = q0 + amps * np.sin(2 * np.pi * freqs * t[:, None])
    return robot.fk(np.clip(Q, robot.lower + 0.05, robot.upper - 0.05))


def busy_processes(count: int) -> list[subprocess.Popen[bytes]]:
    """``count`` processes that each keep a core busy until killed."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(count)]


def run(label: str, server_rate: float, send_rate: float | None, seconds: float, busy: int = 0) -> None:
    proc, address = start_server(server_rate)
    loaders = busy_processes(busy)
    try:
        client = TeleopClient(*address, timeout=0.1)
        welcome = client.hello()
        count = int(seconds * (send_rate or 40_000))
        targets = motion(welcome.q, count, send_rate or 1000.0)
        rtt = np.zeros(count, dtype=np.int64)
        server_ns = np.zeros(count, dtype=np.int64)
        answered = 0
        period = 0.0 if send_rate is None else 1.0 / send_rate
        clock = time.perf_counter
        start = next_at = clock()
        end = start + seconds
        for T in targets:
            if period:
                while (wait := next_at - clock()) > 0:
                    if wait > 3e-4:
                        time.sleep(wait - 2e-4)
                next_at = max(next_at + period, clock())
            if clock() >= end:
                break
            try:
                reply = client.send(T)
            except TeleopTimeout:
                continue
            except CommandRejected as exc:
                reply = exc.reply
            rtt[answered] = client.last_rtt_ns
            server_ns[answered] = reply.server_ns
            answered += 1
        elapsed = clock() - start
        time.sleep(0.2)  # the replies still on their way, counted by close()
        client.close()
    finally:
        for loader in loaders:
            loader.kill()
            loader.wait()
        counters = stop_server(proc)
    c = client.counters
    supsd, gaps = counters.get("superseded", 0), counters.get("sequence_gaps", -1)
    unreported = c["timeouts"] - c["late_replies"] - supsd - gaps
    us = rtt[:answered] / 1e3
    srv = server_ns[:answered] / 1e3
    p = np.percentile
    print(
        f"{label:>7} | {c['sent']:6d} {c['answered']:6d} {c['rejected']:4d} | {c['timeouts']:4d} "
        f"{c['late_replies']:4d} {supsd:5d} {gaps:4d} {unreported:5d} | {answered / elapsed:6.0f} | "
        f"{p(us, 50):6.1f} {p(us, 99):7.1f} {us.max():8.1f} | {p(srv, 50):5.1f} {p(srv, 99):6.1f}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="length of the 300 Hz and 1 kHz runs [s]")
    parser.add_argument("--fast-seconds", type=float, default=5.0, help="length of the back-to-back run [s]")
    parser.add_argument("--busy", type=int, default=2, help="busy processes of the loaded row")
    args = parser.parse_args()
    print(__doc__.split("\n")[0])
    print(
        f"robustik {robustik.__version__}, Python {platform.python_version()}, numpy {np.__version__}, "
        f"{platform.system()} {platform.release()}, {cpu_name()}, {os.cpu_count()} CPUs, "
        f"load average {os.getloadavg()[0]:.1f}, {time.strftime('%Y-%m-%d %H:%M')}"
    )
    print("server: robustik serve --robot puma560 (separate process); client: TeleopClient; loopback")
    print()
    print(
        f"{'rate':>7} | {'sent':>6} {'answer':>6} {'rej':>4} | {'lost':>4} {'late':>4} {'supsd':>5} "
        f"{'gaps':>4} {'unrep':>5} | {'cmd/s':>6} | {'round trip [us]':<24}| server [us]"
    )
    print(f"{'':7} | {'':18} | {'':26} | {'':6} | {'p50':>6} {'p99':>7} {'max':>8} | {'p50':>5} {'p99':>6}")
    run("300Hz", 300.0, 300.0, args.seconds)
    run("1kHz", 1000.0, 1000.0, args.seconds)
    run(f"1kHz+{args.busy}", 1000.0, 1000.0, args.seconds, busy=args.busy)
    run("max", 100_000.0, None, args.fast_seconds)


if __name__ == "__main__":
    main()
