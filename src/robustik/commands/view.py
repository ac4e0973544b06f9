"""``robustik view``: the operator's console in the browser (viser), on an in-process controller or a server.

Serves a page (print its URL, open it in a browser) with the arm drawn from its description, a
transform gizmo at the tool as the master device, live plots of the scheme's quantities and the
operator's controls (deadman, e-stop, one owner at a time). The controller runs at its rate in a
background thread, whatever the browser's frame rate. With ``--connect HOST:PORT`` the console
drives a running ``robustik serve`` over the UDP protocol instead and shows its replies'
diagnostics. Needs the ``view`` extra: ``pip install 'robustik[view]'``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from robustik.commands.common import add_robot_arguments, robot_from_args
from robustik.errors import RobustikError

__all__ = ["add_parser", "build_console", "run"]


def add_parser(sub: Any) -> None:
    """Add ``view`` to the subcommands."""
    p = sub.add_parser(
        "view",
        help="the operator's console in the browser: drag a gizmo, watch the arm and the scheme live",
        description=__doc__.split("\n\n")[1] if __doc__ else None,
    )
    add_robot_arguments(p, positional=True)
    p.add_argument("--host", default="127.0.0.1", help="address to serve the page on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8080, help="port of the page (default 8080; 0: any free one)")
    p.add_argument(
        "--scheme",
        help="the scheme (default: the controller's, damping for conditioning, built for the task)",
    )
    p.add_argument("--rate", type=float, default=300.0, help="control rate [Hz] (default 300)")
    p.add_argument(
        "--task",
        choices=("pose", "position", "axis"),
        help="the task at start-up: the full pose (default), the position only, or the position and the "
        "tool's z axis (roll free)",
    )
    p.add_argument(
        "--redundancy",
        metavar="NAME",
        help="the objective of the arm's spare motion at start-up, where it has more joints than the task "
        "has rows: foresight (default), posture, mid-range, limit-barrier or none",
    )
    p.add_argument("--connect", metavar="HOST:PORT", help="drive a running `robustik serve` instead")
    p.add_argument("--no-meshes", action="store_true", help="draw simple shapes even where meshes exist")
    p.add_argument("--duration", type=float, help="stop after this many seconds (default: until Ctrl-C)")
    p.set_defaults(func=run)


def build_console(args: argparse.Namespace) -> Any:
    """The console the arguments describe (not started)."""
    from robustik.sim.workspace import Workspace
    from robustik.viz import arm
    from robustik.viz.console import Console
    from robustik.viz.teleop import LocalBackend, ServerBackend, TeleopLoop

    robot = robot_from_args(args)
    urdf = Path(args.robot) if args.robot.endswith(".urdf") else None
    visual = arm.arm_visual(robot, urdf, meshes=not args.no_meshes)
    if args.connect:
        host, _, port = args.connect.rpartition(":")
        if not host or not port.isdigit():
            raise RobustikError(f"--connect takes HOST:PORT, got {args.connect!r}")
        given = [f"--{name}" for name in ("scheme", "task", "redundancy") if getattr(args, name) is not None]
        if given:
            raise RobustikError(f"{', '.join(given)}: with --connect the server's settings are its own")
        backend: Any = ServerBackend(robot, host, int(port))
    else:
        backend = LocalBackend(
            robot,
            args.scheme,
            rate_hz=args.rate,
            task=args.task or "pose",
            redundancy=args.redundancy or "Foresight",
        )
    q0 = None if args.connect else Workspace(robot).nominal_q  # far from singularities and limits
    return Console(TeleopLoop(backend, q0), visual, host=args.host, port=args.port)


def run(args: argparse.Namespace) -> int:
    """Serve the console until interrupted (or for ``--duration`` seconds)."""
    if args.duration is not None and not args.duration > 0:
        raise RobustikError(f"--duration must be > 0, got {args.duration}")
    console = build_console(args)
    console.start()
    print(f"robustik view: {console.robot.name} ({console.visual.source}) at {console.url}", flush=True)
    try:
        if args.duration is None:  # pragma: no cover - interactive
            while True:
                time.sleep(1.0)
        time.sleep(args.duration)
    finally:
        timing = console.loop.timing()
        console.close()
        print(f"control thread: {timing.text()}", flush=True)
    return 0
