"""The ``robustik`` command.

Each subcommand lives in its own module of :mod:`robustik.commands` and builds the same objects a
library user builds. ``main(argv)`` returns an exit code and never lets a project error escape as a
traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from robustik import __version__
from robustik.commands.common import load_robot
from robustik.errors import RobustikError

__all__ = ["COMMANDS", "build_parser", "load_robot", "main"]

# Modules of robustik.commands, in the order `robustik --help` lists them.
COMMANDS = ("info", "solve", "bench", "serve", "demo", "teleop", "view")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``robustik`` command."""
    parser = argparse.ArgumentParser(
        prog="robustik",
        description="Robust inverse kinematics by weighted damped least squares with dynamic weighting.",
    )
    parser.add_argument("--version", action="version", version=f"robustik {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMANDS:
        importlib.import_module(f"robustik.commands.{name}").add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code (2 for a usage or input error)."""
    parser = build_parser()
    args, rest = parser.parse_known_args(argv)
    if getattr(args, "passthrough", False):
        args.rest = rest  # a program of its own parses them (robustik bench)
    elif rest:
        parser.error(f"unrecognized arguments: {' '.join(rest)}")
    try:
        return int(args.func(args))
    except RobustikError as exc:
        print(f"robustik: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("robustik: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
