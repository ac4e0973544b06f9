"""Position IK against its peers on the same targets, the same tolerance and budget (``robustik bench ik``).

Targets are the forward kinematics of random configurations within the limits (seeded), of the Panda
(example-robot-data URDF, tip ``panda_hand_tcp``), the UR5 (example-robot-data URDF, tip ``tool0``),
the built-in Puma 560, and the UR10, xArm7, Kinova Jaco 2 and Unitree Z1 of example-robot-data
(:data:`robustik.robots.external.ARMS`); every solver starts from the same random configuration within
the limits for each target. Each answer is judged by robustik's own forward kinematics, not by the solver's
word: a solve *succeeds* when the pose of the joint vector it returns is within ``--tol`` in
position [m] and in rotation angle [rad], the vector is within the joint limits, and the solve took
no longer than ``--budget``. *Solved* relaxes the last two conditions.

Solvers:
- ``tracik``: TRAC-IK (``pytracik``, imported as ``trac_ik``), its ``Speed`` solver with the budget as
  its timeout and ``epsilon = tol / sqrt(3)`` on each error component; the joint limits it reads are
  checked against the URDF's and set again where they differ (see :func:`_tracik_peer`).
- ``robustik``: :func:`robustik.ik` per target (``timeout`` = budget), and :func:`robustik.ik_batch`
  on the whole set for the throughput (all cores).
- ``rtb``: the Robotics Toolbox for Python's C++ ``ETS.ik_LM`` with its defaults (Chan's damping
  ``k = 1``, ``ilimit = 30`` iterations per search, ``slimit = 100`` searches with random restarts,
  ``joint_limits = True``) except ``tol = 5e-11`` on its residual E = ½ eᵀe, the largest value
  that implies |e_p| and |e_r| <= 1e-5.
- ``pinocchio``: the CLIK loop of Pinocchio's documentation (damped pseudoinverse with
  ``damp = 1e-12``, ``DT = 0.1``, ``IT_MAX = 1000``, Jlog6, ``pin.integrate``) on the tip frame,
  stopping at ``||log6|| < tol`` or the budget; no joint limits, no restarts, as in the docs.
- ``ikpy``: ``Chain.inverse_kinematics_frame(orientation_mode="all")`` with its default optimiser
  (SciPy least squares with bounds); it cannot be stopped at a time budget. It is slow (tens of ms
  per solve), so it gets the first ``--slow-targets`` targets of the same set.
- ``kdl``: PyKDL, when it can be imported. Its PyPI package (pykdl 1.4.0) does not build, so it is
  reported as not installable.

The adapters are in :mod:`peers` (``peers/*_ik.py``); their libraries come with the ``bench`` extra.
Prints the hardware, the versions and the figures, and writes ``bench_ik.json`` and ``bench_ik.png``
(matplotlib) into ``--out-dir``; ``--markdown`` also writes the figures as a docs page. Peers that are
not installed are skipped with a note.

Run: ``python benchmarks/bench_ik.py`` (several minutes), ``--quick`` or ``--targets N`` for a smoke
run; ``robustik bench ik`` is the same program.

The Puma 560 has no URDF of its own: the peers load a URDF written from the built-in model, and
every peer's forward kinematics is checked against robustik's before it is timed.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from peers import ikpy_ik, kdl_ik, pinocchio_ik, rtb_ik, tracik_ik
from peers.ik_base import BenchRobot, Peer, Unavailable, robot_urdf
from robustik.commands.bench import cpu_name
from robustik.errors import RobustikError
from robustik.model import Robot
from robustik.robots.external import ARMS
from robustik.spatial import FloatArray

# name -> (example-robot-data URDF, base link, tip link); None: the built-in model. After the first
# three (whose targets stay as they were), the arms of robustik.robots.external.ARMS.
ROBOTS: dict[str, tuple[str, str | None, str] | None] = {
    "panda": ("panda_description/urdf/panda.urdf", "panda_link0", "panda_hand_tcp"),
    "ur5": ("ur_description/urdf/ur5_robot.urdf", "base_link", "tool0"),
    "puma560": None,
    **{
        name: (ARMS[name].urdf, ARMS[name].base, ARMS[name].tip)
        for name in ("ur10", "xarm7", "kinova_j2s6s200", "z1")
    },
}

PEERS: dict[str, Callable[[BenchRobot, float, float], Peer]] = {
    "tracik": tracik_ik.peer,
    "rtb": rtb_ik.peer,
    "pinocchio": pinocchio_ik.peer,
    "ikpy": ikpy_ik.peer,
    "kdl": kdl_ik.peer,
}
SOLVERS = ("robustik", *PEERS)
_LIMIT_SLACK = 1e-9  # [rad or m] a joint this close outside a limit counts as within it


def load_robots(names: Sequence[str], workdir: Path) -> list[BenchRobot]:
    """The benchmark's robots (example-robot-data must be installed for the Panda and the UR5)."""
    from robustik import robots
    from robustik.robots.external import example_robot_data_urdf

    out = []
    for name in names:
        spec = ROBOTS[name]
        if spec is None:
            robot = robots.get(name)
            path = workdir / f"{name}.urdf"
            path.write_text(robot_urdf(robot))
            out.append(BenchRobot(name, robot, path, "link0", "tip"))
        else:
            rel, base, tip = spec
            path = example_robot_data_urdf(rel)
            robot = Robot.from_urdf(path, base=base, tip=tip)
            out.append(BenchRobot(name, robot, path, robot.links[0], tip, package_root=path.parents[3]))
    return out


# --- measuring -------------------------------------------------------------------------------------------


@dataclass
class Row:
    """The figures of one solver on one robot."""

    robot: str
    solver: str
    targets: int
    success: float = math.nan
    solved: float = math.nan
    within_limits: float = math.nan
    mean_ms: float = math.nan
    median_ms: float = math.nan
    p99_ms: float = math.nan
    throughput: float = math.nan
    note: str = ""
    times_ms: list[float] = field(default_factory=list, repr=False)


def _judge(
    robot: Robot, targets: FloatArray, q: FloatArray, seconds: FloatArray, tol: float, budget: float
) -> tuple[float, float, float]:
    """(success, solved, within limits) fractions, by robustik's FK."""
    from robustik.spatial import pose_error

    finite = np.all(np.isfinite(q), axis=1)
    qs = np.where(finite[:, None], q, 0.0)
    e = pose_error(targets, robot.fk(qs))
    pos = np.linalg.norm(e[:, :3], axis=1)
    rot = np.linalg.norm(e[:, 3:], axis=1)
    solved = finite & (pos <= tol) & (rot <= tol)
    inside = finite & np.all((q >= robot.lower - _LIMIT_SLACK) & (q <= robot.upper + _LIMIT_SLACK), axis=1)
    ok = solved & inside & (seconds <= budget)
    return float(ok.mean()), float(solved.mean()), float(inside.mean())


def _timing(row: Row, seconds: FloatArray) -> None:
    ms = seconds * 1e3
    row.mean_ms = float(ms.mean())
    row.median_ms = float(np.median(ms))
    row.p99_ms = float(np.percentile(ms, 99))
    row.throughput = float(len(seconds) / seconds.sum())
    row.times_ms = ms.tolist()


def _bench_ours(br: BenchRobot, targets: FloatArray, seeds: FloatArray, tol: float, budget: float) -> Row:
    from robustik.ik import ik, ik_batch

    robot = br.robot
    N = len(targets)
    ik(robot, targets[0], seeds[0], seed=0, tol_pos=tol, tol_rot=tol, timeout=budget)  # compile / load
    ik_batch(robot, targets[:4], seeds[:4], seed=0, tol_pos=tol, tol_rot=tol, timeout=budget)
    q = np.empty((N, robot.n))
    seconds = np.empty(N)
    clock = time.perf_counter
    for i in range(N):
        t0 = clock()
        res = ik(robot, targets[i], seeds[i], seed=i, tol_pos=tol, tol_rot=tol, timeout=budget)
        seconds[i] = clock() - t0
        q[i] = res.q
    row = Row(br.name, "robustik", N)
    row.success, row.solved, row.within_limits = _judge(robot, targets, q, seconds, tol, budget)
    _timing(row, seconds)
    # The batch: all targets in one call on every core; the best of 3 calls (a shared machine is noisy).
    runs = []
    for _ in range(3):
        t0 = clock()
        batch = ik_batch(robot, targets, seeds, seed=0, tol_pos=tol, tol_rot=tol, timeout=budget)
        runs.append(clock() - t0)
    ok, _, _ = _judge(robot, targets, batch.q, np.zeros(N), tol, budget)
    row.throughput = N / min(runs)
    row.note = (
        f"single: ik() per target; throughput: ik_batch on {_threads()} threads, best of 3 calls "
        f"(median {N / float(np.median(runs)):,.0f}/s; batch success {ok:.2%})"
    )
    return row


def _bench_peer(
    peer: Peer, br: BenchRobot, targets: FloatArray, seeds: FloatArray, tol: float, budget: float
) -> Row:
    robot = br.robot
    rng = np.random.default_rng(99)
    for q in robot.random_q(rng, 5):
        err = float(np.max(np.abs(peer.fk(q) - robot.fk(q))))
        if err > 1e-9:
            raise Unavailable(f"its forward kinematics differs from robustik's by {err:.3g}")
    peer.solve(targets[0], seeds[0])  # warm-up
    N = len(targets)
    q = np.empty((N, robot.n))
    seconds = np.empty(N)
    clock = time.perf_counter
    for i in range(N):
        t0 = clock()
        qi = peer.solve(targets[i], seeds[i])
        seconds[i] = clock() - t0
        q[i] = qi
    row = Row(br.name, peer.name, N, note=peer.settings)
    row.success, row.solved, row.within_limits = _judge(robot, targets, q, seconds, tol, budget)
    _timing(row, seconds)
    return row


def _threads() -> int:
    import numba

    return int(numba.get_num_threads())


def _versions() -> dict[str, str]:
    import numba

    import robustik

    out = {
        "robustik": robustik.__version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
    }
    modules = (
        ("trac_ik", "tracik"),
        ("roboticstoolbox", "rtb"),
        ("pinocchio", "pinocchio"),
        ("ikpy", "ikpy"),
    )
    for module, name in modules:
        try:
            out[name] = __import__(module).__version__
        except ImportError:
            out[name] = "not installed"
    return out


def benchmark_ik(
    robots: Sequence[str] = tuple(ROBOTS),
    solvers: Sequence[str] = SOLVERS,
    *,
    targets: int = 10_000,
    slow_targets: int = 500,
    tol: float = 1e-5,
    budget: float = 5e-3,
    seed: int = 0,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Run the benchmark; returns the JSON-ready report (see the module docstring)."""
    rows: list[Row] = []
    skipped: list[dict[str, str]] = []
    peer_info: dict[str, dict[str, str]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for br in load_robots(robots, Path(tmp)):
            robot = br.robot
            rng = np.random.default_rng([seed, list(ROBOTS).index(br.name)])
            T = robot.fk(robot.random_q(rng, targets))
            Q0 = robot.random_q(rng, targets)
            for name in solvers:
                t0 = time.perf_counter()
                try:
                    if name == "robustik":
                        row = _bench_ours(br, T, Q0, tol, budget)
                    else:
                        peer = PEERS[name](br, budget, tol)
                        peer_info[name] = {"version": peer.version, "settings": peer.settings}
                        k = min(targets, slow_targets) if peer.slow else targets
                        row = _bench_peer(peer, br, T[:k], Q0[:k], tol, budget)
                except Unavailable as exc:
                    skipped.append({"robot": br.name, "solver": name, "reason": str(exc)})
                    log(f"  {br.name:8} {name:10} skipped: {exc}")
                    continue
                rows.append(row)
                log(
                    f"  {br.name:8} {name:10} {row.targets:6d} targets, success {row.success:8.3%}, "
                    f"median {row.median_ms:.4f} ms ({time.perf_counter() - t0:.1f} s)"
                )
    return {
        "benchmark": "position IK",
        "date": datetime.date.today().isoformat(),
        "machine": {
            "cpu": cpu_name(),
            "cores": os.cpu_count(),
            "numba_threads": _threads(),
            "os": platform.platform(),
        },
        "versions": _versions(),
        "settings": {
            "targets": targets,
            "slow_targets": slow_targets,
            "tol_pos_m": tol,
            "tol_rot_rad": tol,
            "budget_s": budget,
            "seed": seed,
            "targets_from": "FK of random configurations within the limits; seeds random within the limits",
            "success": "robustik FK within tol (position and angle), within limits, time <= budget",
        },
        "peers": peer_info,
        "skipped": skipped,
        "results": [{k: v for k, v in row.__dict__.items() if k != "times_ms"} for row in rows],
        "times_ms": {f"{row.robot}/{row.solver}": row.times_ms for row in rows},
        "goals": _goals(rows),
    }


def _goals(rows: list[Row]) -> list[dict[str, Any]]:
    goals: list[dict[str, Any]] = []
    ours = {r.robot: r for r in rows if r.solver == "robustik"}
    rtb = {r.robot: r for r in rows if r.solver == "rtb"}
    tracik = {r.robot: r for r in rows if r.solver == "tracik"}
    for robot, r in ours.items():
        goals.append({"goal": f"{robot}: success >= 99.9%", "value": r.success, "met": r.success >= 0.999})
        if robot in tracik:
            t = tracik[robot]
            goals.append(
                {
                    "goal": f"{robot}: median per solve <= 1/10 of TRAC-IK's",
                    "value": f"median {r.median_ms:.4f} vs {t.median_ms:.4f} ms",
                    "met": r.median_ms <= 0.1 * t.median_ms,
                }
            )
        if robot in rtb:
            p = rtb[robot]
            goals.append(
                {
                    "goal": f"{robot}: mean and median per solve <= RTB ik_LM's",
                    "value": f"mean {r.mean_ms:.4f} vs {p.mean_ms:.4f} ms, median {r.median_ms:.4f} vs "
                    f"{p.median_ms:.4f} ms",
                    "met": r.mean_ms <= p.mean_ms and r.median_ms <= p.median_ms,
                }
            )
        goals.append(
            {
                "goal": f"{robot}: batch throughput >= 50,000 solves/s",
                "value": r.throughput,
                "met": r.throughput >= 50_000,
            }
        )
    return goals


# --- output ----------------------------------------------------------------------------------------------


def _print_report(report: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console(width=None if sys.stdout.isatty() else 132)
    s = report["settings"]
    table = Table(
        title=f"Position IK: tol {s['tol_pos_m']:g} m / {s['tol_rot_rad']:g} rad, "
        f"budget {s['budget_s'] * 1e3:g} ms"
    )
    for col in (
        "robot",
        "solver",
        "targets",
        "success",
        "solved",
        "in limits",
        "mean ms",
        "median ms",
        "p99 ms",
    ):
        table.add_column(col, justify="left" if col in ("robot", "solver") else "right")
    table.add_column("solves/s", justify="right")
    for r in report["results"]:
        table.add_row(
            r["robot"],
            r["solver"],
            str(r["targets"]),
            f"{r['success']:.2%}",
            f"{r['solved']:.2%}",
            f"{r['within_limits']:.2%}",
            f"{r['mean_ms']:.4f}",
            f"{r['median_ms']:.4f}",
            f"{r['p99_ms']:.4f}",
            f"{r['throughput']:,.0f}",
        )
    console.print(table)
    console.print(
        "success: robustik's FK within tol, within limits and within the budget; solved: within tol only. "
        "solves/s: robustik's is ik_batch on all cores (best of 3 calls), the peers' a loop of single solves."
    )
    for r in report["results"]:
        if r["solver"] == "robustik":
            console.print(f"  robustik on {r['robot']}: {r['note']}")
    for name, info in report["peers"].items():
        console.print(f"  {name} {info['version']}: {info['settings']}")
    for item in report["skipped"]:
        console.print(f"  skipped {item['solver']} on {item['robot']}: {item['reason']}")
    for g in report["goals"]:
        value = g["value"] if isinstance(g["value"], str) else f"{g['value']:,.4g}"
        console.print(f"  goal {'met' if g['met'] else 'NOT met'}: {g['goal']} ({value})")


def _plot(report: dict[str, Any], path: Path) -> bool:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    results = report["results"]
    robots = list(dict.fromkeys(r["robot"] for r in results))
    solvers = list(dict.fromkeys(r["solver"] for r in results))
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(13, 4.8))
    width = 0.8 / max(1, len(solvers))
    for k, solver in enumerate(solvers):
        xs, ys = [], []
        for i, robot in enumerate(robots):
            for r in results:
                if r["robot"] == robot and r["solver"] == solver:
                    xs.append(i + (k - (len(solvers) - 1) / 2) * width)
                    ys.append(100 * r["success"])
        ax1.bar(xs, ys, width, label=solver)
    ax1.set_xticks(range(len(robots)), robots)
    ax1.set_ylabel("success [%] (FK-checked, in limits, within budget)")
    ax1.set_ylim(0, 105)
    ax1.legend(fontsize=8)
    ax1.set_title("Success rate")
    data, labels = [], []
    for robot in robots:
        for solver in solvers:
            times = report["times_ms"].get(f"{robot}/{solver}")
            if times:
                data.append(times)
                labels.append(f"{robot}\n{solver}")
    ax2.boxplot(data, whis=(1, 99), showfliers=False)
    ax2.set_xticks(range(1, len(labels) + 1), labels, fontsize=7, rotation=60)
    ax2.set_yscale("log")
    ax2.set_ylabel("time per solve [ms] (box: quartiles, whiskers: p1-p99)")
    ax2.axhline(1e3 * report["settings"]["budget_s"], color="grey", linestyle="--", linewidth=0.8)
    ax2.set_title("Time per single solve")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def markdown(report: dict[str, Any]) -> str:
    """The report as a docs page: the date, machine and versions, the settings, then the table."""
    s = report["settings"]
    m = report["machine"]
    versions = ", ".join(f"{k} {v}" for k, v in report["versions"].items())
    lines = [
        "# Position IK against its peers",
        "",
        "<!-- Generated by benchmarks/bench_ik.py --markdown: do not edit by hand. -->",
        "",
        f"Measured on {report['date']}, {m['cpu']}, {m['cores']} cores ({m['numba_threads']} numba "
        f"threads), {m['os']}; {versions}.",
        "",
        f"{s['targets']} targets per robot ({s['slow_targets']} for slow peers), seed {s['seed']}: "
        f"{s['targets_from']}. Tolerance {s['tol_pos_m']:g} m and {s['tol_rot_rad']:g} rad, budget "
        f"{s['budget_s'] * 1e3:g} ms per solve. *Success*: {s['success']}; *solved*: within tolerance only. "
        "robustik's solves/s is `ik_batch` on all cores (best of 3 calls), the peers' a loop of "
        "single solves.",
        "",
        "| robot | solver | targets | success | solved | in limits | mean ms | median ms | p99 ms "
        "| solves/s |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in report["results"]:
        lines.append(
            f"| {r['robot']} | {r['solver']} | {r['targets']} | {r['success']:.2%} | {r['solved']:.2%} | "
            f"{r['within_limits']:.2%} | {r['mean_ms']:.4f} | {r['median_ms']:.4f} | {r['p99_ms']:.4f} | "
            f"{r['throughput']:,.0f} |"
        )
    lines.append("")
    for name, info in report["peers"].items():
        lines.append(f"- {name} {info['version']}: {info['settings']}")
    for item in report["skipped"]:
        lines.append(f"- skipped {item['solver']} on {item['robot']}: {item['reason']}")
    return "\n".join(lines) + "\n"


# --- command line ----------------------------------------------------------------------------------------


def _ik_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--targets", type=int, default=None, help="targets per robot (default 10000, --quick 50)")
    p.add_argument(
        "--slow-targets", type=int, default=None, help="targets for slow peers (ikpy; default 500, --quick 5)"
    )
    p.add_argument("--quick", action="store_true", help="a smoke run of a few seconds")
    p.add_argument("--robots", nargs="+", choices=list(ROBOTS), default=list(ROBOTS))
    p.add_argument("--solvers", nargs="+", choices=SOLVERS, default=list(SOLVERS))
    p.add_argument("--tol", type=float, default=1e-5, help="position [m] and rotation [rad] tolerance")
    p.add_argument("--budget", type=float, default=5e-3, help="time budget per solve [s]")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out-dir", type=Path, default=Path("."), help="where bench_ik.json and bench_ik.png go")
    p.add_argument(
        "--markdown", type=Path, help="also write the figures as a docs page (docs/benchmarks/ik.md)"
    )


def run_ik(args: argparse.Namespace) -> int:
    """Run ``bench ik`` and write its JSON and PNG; prints the figures."""
    targets = args.targets if args.targets is not None else (50 if args.quick else 10_000)
    slow = args.slow_targets if args.slow_targets is not None else (5 if args.quick else 500)
    if targets < 1 or slow < 1:
        raise RobustikError("--targets and --slow-targets must be >= 1")
    if not (args.tol > 0 and args.budget > 0):
        raise RobustikError("--tol and --budget must be > 0")
    versions = _versions()
    print(
        f"robustik bench ik: {cpu_name()}, {os.cpu_count()} cores, numba threads {_threads()}; "
        + ", ".join(f"{k} {v}" for k, v in versions.items())
    )
    print(f"{targets} targets per robot ({slow} for slow peers), seed {args.seed}")
    report = benchmark_ik(
        args.robots,
        args.solvers,
        targets=targets,
        slow_targets=slow,
        tol=args.tol,
        budget=args.budget,
        seed=args.seed,
    )
    _print_report(report)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    json_path = args.out_dir / "bench_ik.json"
    json_path.write_text(json.dumps(report, indent=1))
    png_path = args.out_dir / "bench_ik.png"
    plotted = _plot(report, png_path)
    print(
        f"wrote {json_path}" + (f" and {png_path}" if plotted else " (no plot: matplotlib is not installed)")
    )
    if args.markdown is not None:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(markdown(report))
        print(f"wrote {args.markdown}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """The benchmark as a program (also ``robustik bench ik``); returns the exit code."""
    parser = argparse.ArgumentParser(
        prog="bench_ik", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    _ik_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run_ik(args)
    except RobustikError as exc:
        print(f"bench_ik: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
