"""Pieces shared by the subcommands: choosing a robot."""

from __future__ import annotations

import argparse
from pathlib import Path

from robustik import robots
from robustik.errors import RobustikError
from robustik.model import Robot

__all__ = ["add_robot_arguments", "load_robot", "robot_from_args"]


def load_robot(spec: str, base: str | None = None, tip: str | None = None) -> Robot:
    """A robot by name (:func:`robustik.robots.get`), or from a URDF or MJCF file (optional base and tip).

    A ``.urdf`` file is read as URDF; a ``.xml`` or ``.mjcf`` file whose root element is ``<mujoco>`` as
    MJCF (compiled by MuJoCo), any other ``.xml`` as URDF.
    """
    if spec in robots.names() or spec in robots.ROBOTS:
        if base is not None or tip is not None:
            raise RobustikError("--base and --tip apply to URDF and MJCF files, not to robots by name")
        return robots.get(spec)
    if spec.endswith((".urdf", ".xml", ".mjcf")) or Path(spec).exists():
        if not spec.endswith(".urdf") and _is_mjcf(Path(spec)):
            return Robot.from_mjcf(spec, base=base, tip=tip)
        return Robot.from_urdf(spec, base=base, tip=tip)
    return robots.get(spec)  # raises with the list of known names


def _is_mjcf(path: Path) -> bool:
    """Whether ``<mujoco`` comes before any ``<robot`` in the file's first 4 kB."""
    try:
        with path.open("rb") as handle:
            head = handle.read(4096)
    except OSError:
        return False
    mujoco, robot = head.find(b"<mujoco"), head.find(b"<robot")
    return mujoco >= 0 and (robot < 0 or mujoco < robot)


def add_robot_arguments(parser: argparse.ArgumentParser, positional: bool = False) -> None:
    """Add the robot choice: a built-in name or a URDF path, with ``--base`` and ``--tip``."""
    help_text = f"a robot by name ({', '.join(robots.names())}) or a URDF or MJCF file"
    if positional:
        parser.add_argument("robot", nargs="?", default="puma560", help=help_text)
    else:
        parser.add_argument("--robot", default="puma560", help=help_text)
    parser.add_argument("--base", help="base link (URDF) or body (MJCF) of a file (default: the root)")
    parser.add_argument(
        "--tip", help="tip link (URDF), body or site (MJCF) of a file (default: the single leaf)"
    )


def robot_from_args(args: argparse.Namespace) -> Robot:
    """The robot chosen by :func:`add_robot_arguments`."""
    return load_robot(args.robot, args.base, args.tip)
