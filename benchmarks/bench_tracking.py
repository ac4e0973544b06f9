"""Held-out tracking evaluation: robustik's Controller beside pink (and mink) on real arms, one run.

Cases (``robustik.sim.tracking``): five exact paths per arm (FK of smooth joint paths inside the
limits, the fastest joint at 60 % of its URDF speed limit, 10 s at 300 Hz, starting at rest) and the
hard run (out to 1.5x the tip's distance and back over 6 s, a 2.5 rad tool twist over 1 s, a 2 s
hold). Trackers: ``Controller(robot, rate_hz=300)`` with its defaults; pink 4.x with a posture task
(cost 1e-3) and without; mink with a posture task (``--peers``). Every tracker is scored by the same
code from the joint commands it returns.

Sets (``benchmarks/arms.py``): defaults are tuned on ``--set tuning``; the figures to report are
``--set evaluation`` (the default), which nothing was tuned on.

Run: ``python benchmarks/bench_tracking.py [--set evaluation|tuning|all] [--arms A,B]
[--peers pink,mink] [--markdown docs/tracking.md] [--json out/tracking.json] [--quick]``.
``--option NAME=VALUE`` (repeatable) passes a Controller option (a Python literal). Prints figures;
asserts nothing.
"""

from __future__ import annotations

import argparse
import ast
import datetime
import importlib.metadata
import json
import platform
import sys
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import arms as arm_sets
import robustik
from robustik import Controller, Robot
from robustik.commands.bench import cpu_name
from robustik.sim.tracking import (
    DEFAULT_ACCELERATION_TIME,
    TASKS,
    Summary,
    Tracker,
    TrackingCase,
    exact_paths,
    hard_run,
    run_case,
    summarise,
    task_case,
)

RATE_HZ = 300.0
PEERS = ("pink", "pink-noposture", "mink")


def _versions() -> str:
    names = ["numpy", "numba", "pin", "pin-pink", "mink", "mujoco", "daqp"]
    found = []
    for name in names:
        try:
            found.append(f"{name} {importlib.metadata.version(name)}")
        except importlib.metadata.PackageNotFoundError:
            pass
    return f"robustik {robustik.__version__}, " + ", ".join(found) + f", Python {platform.python_version()}"


_PEER_ORIENTATION = {"pose": 1.0, "position": 0.0, "axis": (1.0, 1.0, 0.0)}  # the peers' frame task


def trackers_for(
    arm: arm_sets.Arm, robot: Robot, peers: list[str], options: dict[str, object], task: str = "pose"
) -> dict[str, Callable[[], Tracker]]:
    """Factories of the trackers to run on one arm (peers that cannot load are reported and skipped)."""
    mask, frame = TASKS[task]
    out: dict[str, Callable[[], Tracker]] = {
        "robustik": lambda: Controller(  # type: ignore[misc]
            robot,
            rate_hz=RATE_HZ,
            task_mask=mask,
            task_frame=frame,
            **options,  # type: ignore[arg-type]
        )
    }
    cost = _PEER_ORIENTATION[task]
    if arm.urdf is None:
        return out  # the peers need a URDF
    for peer in peers:
        if peer.startswith("pink"):
            from peers.pink_peer import PinkTracker

            posture = peer == "pink"
            out[peer] = lambda posture=posture: PinkTracker(  # type: ignore[misc]
                arm.path(), robot, arm.base, arm.tip, RATE_HZ, posture, cost
            )
        elif peer == "mink":
            from peers.mink_peer import MinkTracker

            out[peer] = lambda: MinkTracker(arm.path(), robot, arm.base, arm.tip, RATE_HZ, True, cost)
    return out


def evaluate_arm(
    arm: arm_sets.Arm,
    peers: list[str],
    options: dict[str, object],
    paths: int,
    seconds: float,
    seed: int,
    task: str = "pose",
) -> dict[str, object]:
    """Every tracker on the arm's exact paths and hard run (as commands of ``task``)."""
    robot = arm.robot()
    cases = exact_paths(robot, paths, seed=seed, seconds=seconds, rate_hz=RATE_HZ)
    hard = hard_run(robot, cases[0].q0, rate_hz=RATE_HZ)
    # (a pose reachable as a whole is reachable as any of its tasks)
    final = robustik.ik(robot, hard.targets[-1], q0=cases[0].q0, seed=seed)
    cases = [task_case(c, task, seed) for c in cases]  # type: ignore[arg-type]
    hard = task_case(hard, task, seed)  # type: ignore[arg-type]
    result: dict[str, object] = {
        "arm": arm.name,
        "joints": robot.n,
        "reachable": bool(final.success),
        "task": task,
    }
    rows = {}
    for label, factory in trackers_for(arm, robot, peers, options, task).items():
        try:
            tracker = factory()
        except (ImportError, RuntimeError) as exc:
            print(f"  {arm.name}: {label} skipped ({exc})")
            continue
        warm = TrackingCase("warm", "exact", cases[0].targets[:30], cases[0].q0, RATE_HZ)
        run_case(tracker, warm)  # compiled code loaded, caches filled
        exact = summarise(robot, [run_case(tracker, c) for c in cases], task=task)  # type: ignore[arg-type]
        hard_summary = summarise(robot, [run_case(tracker, hard)], task=task)  # type: ignore[arg-type]
        rows[label] = {"exact": asdict(exact), "hard": asdict(hard_summary)}
        print_row(arm.name if len(rows) == 1 else "", label, exact, hard_summary, final.success)
    result["trackers"] = rows
    return result


HEADER = (
    f"{'arm':16} {'tracker':15} {'pos worst':>9} {'median':>8} {'rot worst':>9} {'median':>8} "
    f"{'lim/spd/acc':>11} {'peak acc':>8} {'p50':>6} {'p99':>6} | {'hard end':>16} {'rev':>4} {'spd':>4} "
    f"{'fail':>5}"
)
UNITS = (
    f"{'':16} {'':15} {'[mm]':>9} {'[mm]':>8} {'[mrad]':>9} {'[mrad]':>8} {'[steps]':>11} {'[/s2]':>8} "
    f"{'[us]':>6} {'[us]':>6} | {'[mm, mrad]':>16}"
)


def print_row(arm: str, label: str, exact: Summary, hard: Summary, reachable: bool) -> None:
    """One line of the printed table."""
    viol = f"{exact.limit_violations}/{exact.speed_violations}/{exact.accel_violations}"
    end = f"{hard.end_pos * 1e3:.3g}, {hard.end_rot * 1e3:.3g}" + ("" if reachable else " (u)")
    print(
        f"{arm:16} {label:15} {exact.pos_worst * 1e3:9.3g} {exact.pos_median * 1e3:8.2g} "
        f"{exact.rot_worst * 1e3:9.3g} {exact.rot_median * 1e3:8.2g} {viol:>11} "
        f"{exact.peak_acceleration:8.3g} {exact.step_p50:6.1f} {exact.step_p99:6.1f} | {end:>16} "
        f"{hard.reversals:4d} {hard.speed_violations:4d} {exact.failures + hard.failures:5d}",
        flush=True,
    )


def markdown(results: list[dict[str, object]], header: str) -> str:
    """The results as a Markdown page."""
    lines = [
        "# Held-out tracking evaluation",
        "",
        "Generated by `benchmarks/bench_tracking.py` (do not edit by hand). " + header,
        "",
        "Exact paths: five per arm, FK of smooth joint paths inside the limits, the fastest joint at 60 % "
        "of its URDF speed limit, 10 s at 300 Hz, from rest. Errors are after each step against that "
        "step's command. Violations count steps (limits, URDF speed limits, acceleration limits of "
        f"speed limit / {DEFAULT_ACCELERATION_TIME} s). Hard run: out to 1.5x the tip's distance and "
        "back over 6 s, a 2.5 rad tool twist over 1 s, a 2 s hold; the error at the end of the hold "
        "(\u2020: the final pose is not reachable by `robustik.ik` with restarts), and its joint speed "
        "reversals (a joint moving faster than 20 % of its limit one way, then the other: the command "
        "itself reverses each joint about twice; a tracker that swings back and forth at the "
        "unreachable command adds one per swing).",
        "",
        "| arm | tracker | worst pos [mm] | median pos [mm] | worst rot [mrad] | median rot [mrad] "
        "| violations lim/speed/acc | peak acc [rad/s\u00b2] | step p50 / p99 [\u00b5s] "
        "| hard: end error [mm, mrad] | hard: reversals | hard: over-speed steps | QP failures |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for res in results:
        name = f"{res['arm']} ({res['joints']})"
        for label, row in res["trackers"].items():  # type: ignore[attr-defined]
            e, h = row["exact"], row["hard"]
            mark = "" if res["reachable"] else " \u2020"
            lines.append(
                f"| {name} | {label} "
                f"| {e['pos_worst'] * 1e3:.3g} | {e['pos_median'] * 1e3:.2g} | {e['rot_worst'] * 1e3:.3g} "
                f"| {e['rot_median'] * 1e3:.2g} "
                f"| {e['limit_violations']}/{e['speed_violations']}/{e['accel_violations']} "
                f"| {e['peak_acceleration']:.3g} | {e['step_p50']:.1f} / {e['step_p99']:.1f} "
                f"| {h['end_pos'] * 1e3:.3g}, {h['end_rot'] * 1e3:.3g}{mark} | {h['reversals']} "
                f"| {h['speed_violations']} "
                f"| {e['failures'] + h['failures']} |"
            )
            name = ""
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--set", choices=("evaluation", "tuning", "all"), default="evaluation")
    parser.add_argument("--arms", default="", help="comma-separated arm names (overrides --set)")
    parser.add_argument("--peers", default="pink,pink-noposture", help=f"comma-separated, of {PEERS}")
    parser.add_argument("--paths", type=int, default=5)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--task",
        choices=sorted(TASKS),
        default="pose",
        help="the task: the full pose, the position alone, or the position and the tool's z axis",
    )
    parser.add_argument("--option", action="append", default=[], help="Controller option NAME=VALUE")
    parser.add_argument("--quick", action="store_true", help="one 1 s path per arm (a smoke test)")
    parser.add_argument("--markdown", type=Path, help="write the table as a Markdown page")
    parser.add_argument("--json", type=Path, help="write every figure as JSON")
    args = parser.parse_args(argv)
    if args.arms:
        arms = [arm_sets.load(name) for name in args.arms.split(",")]
    else:
        arms = {
            "evaluation": list(arm_sets.EVALUATION),
            "tuning": list(arm_sets.TUNING),
            "all": list(arm_sets.TUNING + arm_sets.EVALUATION),
        }[args.set]
    peers = [p for p in args.peers.split(",") if p]
    for p in peers:
        if p not in PEERS:
            parser.error(f"unknown peer {p!r}; known: {', '.join(PEERS)}")
    options = {}
    for item in args.option:
        name, _, value = item.partition("=")
        options[name] = ast.literal_eval(value)
    paths, seconds = (1, 1.0) if args.quick else (args.paths, args.seconds)
    stamp = datetime.date.today().isoformat()
    header = f"{stamp}; {cpu_name()}; {_versions()}."
    if args.task != "pose":
        what = "the position alone" if args.task == "position" else "the position and the tool's z axis"
        header += f" Task: {what} (the commands' other rows at random; rotation figures: " + (
            "none)." if args.task == "position" else "the angle between the z axes)."
        )
    if options:
        header += f" Controller options: {options}."
    print(header)
    print(HEADER)
    print(UNITS)
    t0 = time.perf_counter()
    results = [evaluate_arm(arm, peers, options, paths, seconds, args.seed, args.task) for arm in arms]
    print(f"({time.perf_counter() - t0:.0f} s; (u): the hard run's final pose is not reachable)")
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(markdown(results, header))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"header": header, "results": results}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
