"""``robustik demo``: every scenario with the paper's scheme and the baselines, plots, GIFs and a report.

Writes to ``--out`` (default ``out/``): ``report.html`` (self-contained), one PNG per scenario and
quantity, animated GIFs of the arm for the singular and unreachable scenarios, and
``metrics.json``. Always headless (matplotlib's Agg backend); matplotlib comes with the ``viz``
extra.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from robustik.commands.common import add_robot_arguments, robot_from_args
from robustik.errors import RobustikError

__all__ = ["ANIMATED", "add_parser", "markdown_page", "run"]

ANIMATED = ("wrist", "elbow", "unreachable", "limit")
"""Scenarios that get an animated GIF (ours beside Undamped)."""


def add_parser(sub: Any) -> None:
    """Add ``demo`` to the subcommands."""
    from robustik.sim.scenarios import SCENARIOS

    demo = sub.add_parser(
        "demo",
        help="run every scenario with the paper's scheme and the baselines; write plots, GIFs and a report",
        description=(
            "Runs the scripted master scenarios with the paper's scheme and, side by side, Undamped, "
            "Constant, NakamuraHanafusa, Mayorga, ChanLawrence and SingularValues, then writes "
            "report.html, PNG plots, GIFs and metrics.json."
        ),
    )
    add_robot_arguments(demo)
    demo.add_argument(
        "--scenario",
        action="append",
        choices=list(SCENARIOS),
        help="a scenario to run (repeat for several; default: all)",
    )
    demo.add_argument("--out", type=Path, default=Path("out"), help="output folder (default: out)")
    demo.add_argument("--quick", action="store_true", help="short scripts and few GIF frames (smoke test)")
    demo.add_argument(
        "--headless", action="store_true", help="accepted for scripts; the demo never opens a window"
    )
    demo.add_argument("--seed", type=int, default=0, help="seed of the random master motion (wander)")
    demo.add_argument("--no-gif", action="store_true", help="skip the animations")
    demo.add_argument("--no-replay", action="store_true", help="skip the 3D replays in the report")
    demo.add_argument(
        "--markdown", type=Path, help="also write the table and the verdicts as a docs page (Markdown)"
    )
    demo.set_defaults(func=run)


PAPER_METHOD: dict[str, Any] = {"solve": "scaled"}
"""The schemes are compared in the paper's method: one solve per cycle, scaled to the speed limits
(with the controller's correction budget, braking and refinement; the sensitivity variants take
those back)."""
BOUNDED = "Controller (bounded)"
"""The label of the controller's default: the bounded solve with its conditioning scheme."""


def _schemes(robot: Any, builtin: bool) -> tuple[str, list[Any]]:
    from robustik.schemes import (
        ChanLawrence,
        Constant,
        Mayorga,
        NakamuraHanafusa,
        Paper,
        SingularValues,
        Undamped,
    )
    from robustik.sim.workspace import has_builtin_regions

    baselines = [Undamped, Constant, NakamuraHanafusa, Mayorga, ChanLawrence, SingularValues]
    if builtin and has_builtin_regions(robot):
        return "Paper", [Paper(robot)] + [cls(robot) for cls in baselines]
    # No hand-derived singularity regions: the paper's (22)-(29) on singular-value regions stands in.
    return "SingularValues", [cls(robot) for cls in baselines]


def _variants(robot: Any) -> list[tuple[str, Any, dict[str, Any]]]:
    """The paper's scheme with other settings than the defaults, for the report's sensitivity table.

    Each takes back one default that goes beyond the paper's literal text (see docs/method.md): the
    direction-aware weights of (23), the separate damping at joint limits, the slower rise of the
    limit ramps, the controller's correction budget and its braking; the last is all of them at once,
    with the previous 10-degree elbow regions.
    Returns ``(label, scheme, controller options)``.
    """
    from robustik.robots.singularities import BUILTIN_REGIONS
    from robustik.schemes import Paper

    regions = BUILTIN_REGIONS[robot.name]
    ten = {"puma560": 0.075, "ur5": 0.07}.get(robot.name)
    literal: dict[str, Any] = {"directional_weights": False, "limit_damping_max": 0.02, "ramp_rise": 1.0}
    as_printed = Paper(robot, regions(elbow_edge=ten), **literal) if ten else Paper(robot, **literal)
    return [
        ("Paper (23) as printed (directional_weights=False)", Paper(robot, directional_weights=False), {}),
        ("Paper one alpha_0 (limit_damping_max=0.02)", Paper(robot, limit_damping_max=0.02), {}),
        ("Paper (25) as printed (ramp_rise=1)", Paper(robot, ramp_rise=1.0), {}),
        ("Paper no correction budget (correction_budget=None)", Paper(robot), {"correction_budget": None}),
        ("Paper no braking (correction_brake_time=None)", Paper(robot), {"correction_brake_time": None}),
        (
            "Paper as printed (all five; 10-degree elbow regions)",
            as_printed,
            {"correction_budget": None, "correction_brake_time": None},
        ),
    ]


PHYSICS_COLUMNS = (
    "scenario",
    "scheme",
    "ideal max err [mm]",
    "physics max err [mm]",
    "physics rms err [mm]",
    "lag [ms]",
    "overshoot [deg]",
    "saturated %",
    "peak torque / limit",
)
"""Columns of the physics slave's table (errors over the reachable steps)."""


def _physics_slave(robot: Any, spec: str, rate_hz: float) -> tuple[Any, str]:
    """The MuJoCo slave of the demo's robot and a note on its model, or ``(None, why not)``."""
    from robustik import robots
    from robustik.errors import ModelError
    from robustik.robots.external import ARMS, URDF_PREFIX

    try:
        from robustik.sim.physics import PhysicsSlave

        key = spec[len(URDF_PREFIX) :] if spec.startswith(URDF_PREFIX) else spec
        if spec in robots.ROBOTS:
            description = None
        elif key in ARMS:
            description = ARMS[key].path()
        else:
            description = Path(spec)
        slave = PhysicsSlave(robot, description, rate_hz=rate_hz)
    except ModelError as exc:
        return None, f"physics slave skipped: {exc}"
    s = slave.settings
    model = (
        "a stand-in of the chain (aluminium capsule links)" if description is None else str(description.name)
    )
    limits = np.array2string(slave.torque_limit, precision=0)
    return slave, (
        f"MuJoCo {slave.mujoco_version}, model: {model}; position servos at {s.bandwidth_hz:g} Hz, "
        f"damping ratio {s.damping_ratio:g}, gravity compensated, torque limits {limits} N m; physics at "
        f"{slave.physics_hz:g} Hz, the controller at {rate_hz:g} Hz"
    )


def _physics_row(t: Any) -> tuple[str, ...]:
    return (
        t.scenario,
        t.scheme,
        f"{1000 * t.ideal_pos_max:.3g}",
        f"{1000 * t.pos_max:.3g}",
        f"{1000 * t.pos_rms:.3g}",
        f"{1000 * t.lag:.3g}",
        f"{math.degrees(t.overshoot):.3g}",
        f"{100 * t.saturation:.1f}",
        f"{t.peak_torque_ratio:.2f}",
    )


def run(args: argparse.Namespace) -> int:
    """Run the demo; returns 0 (the verdicts are in the report, not in the exit code)."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
    from rich.table import Table

    from robustik import robots
    from robustik.sim import plots
    from robustik.sim.claims import evaluate_claims, where_others_win
    from robustik.sim.metrics import compute_metrics
    from robustik.sim.report import TABLE_COLUMNS, ScenarioFigures, table_rows, write_html, write_metrics_json
    from robustik.sim.runner import run_scenario
    from robustik.sim.scenarios import SCENARIOS, build_scenario
    from robustik.sim.workspace import Workspace

    start = time.perf_counter()
    plots.require_matplotlib()  # fail before the work, with the install hint
    robot = robot_from_args(args)
    builtin = args.robot in robots.ROBOTS
    ours, schemes = _schemes(robot, builtin)
    names = list(dict.fromkeys(args.scenario)) if args.scenario else list(SCENARIOS)
    out: Path = args.out
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RobustikError(f"cannot create the output folder {out}: {exc}") from None
    animated = [] if args.no_gif else [s for s in names if s in ANIMATED]
    variants = _variants(robot) if ours == "Paper" else []
    frames = 24 if args.quick else 80
    console = Console()
    console.print(
        f"[bold]robustik demo[/bold]: {robot.name} ({robot.n} joints), {len(names)} scenarios x "
        f"{len(schemes)} schemes, ours: [bold]{ours}[/bold] -> {out}/"
    )
    ws = Workspace(robot, seed=args.seed, builtin_regions=None if builtin else False)
    total = len(names) * (3 + len(schemes) + len(variants) + 4) + len(animated) + 1
    slave: Any = None
    physics_note = ""
    physics = []
    metrics = []
    variant_metrics = []
    figures = []
    with Progress(
        TextColumn("{task.description:<34}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TimeElapsedColumn(),
        console=console,
    ) as progress:
        task = progress.add_task("scenarios", total=total)
        for name in names:
            progress.update(task, description=f"{name}: building the script")
            sc = build_scenario(ws, name, quick=args.quick, seed=args.seed)
            progress.advance(task)
            runs = []
            for scheme in schemes:
                progress.update(task, description=f"{name}: {type(scheme).__name__}")
                run_ = run_scenario(robot, scheme, sc, **PAPER_METHOD)
                runs.append(run_)
                metrics.append(compute_metrics(run_))
                progress.advance(task)
            # The controller as it runs by default: the bounded solve with its own scheme.
            progress.update(task, description=f"{name}: {BOUNDED}")
            bounded = run_scenario(robot, None, sc, label=BOUNDED)
            runs.append(bounded)
            metrics.append(compute_metrics(bounded))
            progress.advance(task)
            # The same commands into a MuJoCo simulation of the arm (a physics slave): how it tracks.
            progress.update(task, description=f"{name}: physics slave")
            if slave is None and not physics_note:
                slave, physics_note = _physics_slave(robot, args.robot, sc.rate_hz)
            if slave is not None and abs(slave.rate_hz - sc.rate_hz) < 1e-9:
                from robustik.sim.physics import run_with_physics

                for scheme in schemes:
                    physics.append(run_with_physics(robot, scheme, sc, slave, **PAPER_METHOD)[1])
                physics.append(run_with_physics(robot, None, sc, slave, label=BOUNDED)[1])
            progress.advance(task)
            for label, scheme, options in variants:
                progress.update(task, description=f"{name}: {label[:24]}")
                m = compute_metrics(run_scenario(robot, scheme, sc, **PAPER_METHOD, **options))
                variant_metrics.append(dataclasses.replace(m, scheme=label))
                progress.advance(task)
            fig = ScenarioFigures(sc)
            for quantity, plot in (
                ("speeds", plots.plot_speeds),
                ("damping", plots.plot_damping),
                ("weights", plots.plot_weights),
                ("errors", plots.plot_errors),
            ):
                progress.update(task, description=f"{name}: plotting {quantity}")
                fig.images.append(plot(runs, out / f"{name}_{quantity}.png"))
                progress.advance(task)
            pair = [r for r in runs if r.scheme in (ours, "Undamped")]
            if not args.no_replay:
                from robustik.viz.replay import replay_block

                fig.replay = replay_block(robot, pair)
            if name in animated:
                progress.update(task, description=f"{name}: animating")
                fig.animation = plots.animate(robot, pair, out / f"{name}.gif", frames=frames)
                progress.advance(task)
            figures.append(fig)
        progress.update(task, description="report")
        table: dict[str, dict[str, Any]] = {}
        for m in metrics:
            table.setdefault(m.scenario, {})[m.scheme] = m
        claims = evaluate_claims(table, ours)
        wins = where_others_win(table, ours)
        elapsed = time.perf_counter() - start
        meta = {
            "robot": robot.name,
            "ours": ours,
            "scenarios": ", ".join(names),
            "quick": args.quick,
            "seed": args.seed,
            "rate [Hz]": figures[0].scenario.rate_hz if figures else None,
            "compute time before the report [s]": round(elapsed, 2),
        }
        meta["physics slave"] = physics_note
        physics_table = (PHYSICS_COLUMNS, [_physics_row(t) for t in physics])
        write_metrics_json(
            out / "metrics.json", metrics, claims, meta, variant_metrics, [t.to_dict() for t in physics]
        )
        write_html(
            out / "report.html",
            robot_name=robot.name,
            ours=ours,
            metrics=metrics,
            claims=claims,
            others_win=wins,
            figures=figures,
            meta=meta,
            variants=variant_metrics,
            physics=physics_table,
        )
        progress.advance(task)

    tab = Table(title=f"{robot.name}: {ours} against the baselines (errors over reachable steps)")
    for col in TABLE_COLUMNS:
        tab.add_column(col, justify="left" if col in ("scenario", "scheme") else "right")
    previous = None
    for m, row in zip(metrics, table_rows(metrics), strict=True):
        if previous is not None and m.scenario != previous:
            tab.add_section()
        previous = m.scenario
        style = "bold" if m.scheme == ours else None
        tab.add_row(*row, style=style)
    # A table this wide is cut at 80 columns when the output is not a terminal: print it wide.
    Console(width=max(console.width, 170)).print(tab)
    if physics:
        ptab = Table(title=f"{robot.name}: physics slave (MuJoCo) against the ideal one ({physics_note})")
        for col in PHYSICS_COLUMNS:
            ptab.add_column(col, justify="left" if col in ("scenario", "scheme") else "right")
        for t in physics:
            ptab.add_row(*_physics_row(t), style="bold" if t.scheme == ours else None)
        Console(width=max(console.width, 170)).print(ptab)
    else:
        console.print(physics_note)
    colours = {"holds": "green", "partly": "yellow", "fails": "red", "not run": "dim"}
    for c in claims:
        console.print(f"[{colours[c.verdict]}]{c.verdict:>7}[/] {c.key}: {c.evidence[0]}")
    if args.markdown is not None:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(markdown_page(robot.name, ours, metrics, claims, table_rows(metrics), meta))
        console.print(f"wrote {args.markdown}")
    console.print(
        f"wrote {out / 'report.html'}, {out / 'metrics.json'}, {sum(len(f.images) for f in figures)} "
        f"plots and {sum(f.animation is not None for f in figures)} GIFs in "
        f"{time.perf_counter() - start:.1f} s"
    )
    return 0


def markdown_page(
    robot: str,
    ours: str,
    metrics: Any,
    claims: Any,
    rows: list[tuple[str, ...]],
    meta: dict[str, Any],
) -> str:
    """The demo's figures as a docs page: the date, machine and versions, the table, the verdicts."""
    import datetime
    import importlib.metadata
    import os
    import platform

    from robustik.commands.bench import cpu_name
    from robustik.sim.report import TABLE_COLUMNS

    found = [f"Python {platform.python_version()}"]
    for name in ("robustik", "numpy", "numba", "mujoco"):
        try:
            found.append(f"{name} {importlib.metadata.version(name)}")
        except importlib.metadata.PackageNotFoundError:
            continue
    lines = [
        f"# The demo's figures: {robot}",
        "",
        "<!-- Generated by robustik demo --markdown: do not edit by hand. -->",
        "",
        f"Measured on {datetime.date.today().isoformat()}, {cpu_name()}, {os.cpu_count()} cores, "
        f"{platform.system()} {platform.release()}; {', '.join(found)}. Scenarios: {meta['scenarios']}; "
        f"{meta['rate [Hz]']} Hz; seed {meta['seed']}{'; --quick' if meta['quick'] else ''}. "
        f"{ours} in bold; errors over the reachable steps.",
        "",
        "| " + " | ".join(TABLE_COLUMNS) + " |",
        "|" + "---|" * len(TABLE_COLUMNS),
    ]
    for m, row in zip(metrics, rows, strict=True):
        cells = [f"**{c}**" if m.scheme == ours else c for c in row]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "## The paper's claims", ""]
    for c in claims:
        lines.append(f"- **{c.verdict}**, {c.key}: {' '.join(c.evidence)}")
    return "\n".join(lines) + "\n"
