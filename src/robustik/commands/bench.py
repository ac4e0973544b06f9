"""``robustik bench``: the benchmarks against peers, run from a source checkout.

The benchmarks and the peers' adapters live in the ``benchmarks/`` folder of a source checkout
(``benchmarks/bench_ik.py``, ``benchmarks/peers/``), never in the library: the wheel carries no peer
code and the library imports no peer. This command finds that folder (``ROBUSTIK_BENCHMARKS``, else
the checkout the package was installed from in editable mode, else ``./benchmarks``) and runs the
benchmark's own ``main`` with the remaining arguments (``robustik bench ik --help`` lists them). The
peers' libraries come with the ``bench`` extra; a peer that is not installed is skipped with a note
that names it.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import platform
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

from robustik.errors import RobustikError

__all__ = ["BENCHMARKS", "PEER_MODULES", "add_parser", "benchmarks_folder", "cpu_name", "run"]

BENCHMARKS = {
    "ik": ("bench_ik.py", "position IK against TRAC-IK, RTB, Pinocchio, ikpy and KDL"),
    "tracking": ("bench_tracking.py", "the held-out exact-path tracking evaluation beside pink and mink"),
    "step": ("bench_step.py", "the control step's time beside pink, numpy and Pinocchio"),
}
"""Subcommand -> (script in the benchmarks folder, one-line help)."""

PEER_MODULES = ("trac_ik", "roboticstoolbox", "pinocchio", "ikpy")
"""The IK benchmark's peers' modules (of the ``bench`` extra), checked before a run to say what is missing."""

_CONTROLLER_PEERS = ("pink", "mink", "pinocchio")  # the tracking and step benchmarks' peers' modules

_EXTRA = "pip install 'robustik[bench]' (in a source checkout: pip install -e '.[bench]')"


def cpu_name() -> str:
    """The processor's model name (from /proc/cpuinfo where there is one), for benchmark headers."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def benchmarks_folder() -> Path | None:
    """The ``benchmarks/`` folder of a source checkout, or None where there is none."""
    env = os.environ.get("ROBUSTIK_BENCHMARKS")
    # src/robustik/commands/bench.py -> the checkout's root, for an editable install.
    candidates = [Path(env)] if env else []
    candidates += [Path(__file__).resolve().parents[3] / "benchmarks", Path.cwd() / "benchmarks"]
    for folder in candidates:
        if (folder / "peers" / "__init__.py").is_file():
            return folder
    return None


def _load(folder: Path, script: str) -> ModuleType:
    """Import ``folder/script`` as a module, with ``folder`` first on the path (for ``peers``)."""
    path = folder / script
    if not path.is_file():
        raise RobustikError(f"{path} is missing")
    if str(folder) not in sys.path:
        sys.path.insert(0, str(folder))
    return importlib.import_module(path.stem)


def run(args: argparse.Namespace) -> int:
    """Run the chosen benchmark with the arguments that follow its name; returns its exit code."""
    folder = benchmarks_folder()
    if folder is None:
        raise RobustikError(
            "robustik bench runs the benchmarks of a source checkout (its benchmarks/ folder), and "
            "this installation has none: clone the repository, run pip install -e '.[bench]' there "
            "and run robustik bench from it, or set ROBUSTIK_BENCHMARKS to the folder"
        )
    peers = PEER_MODULES if args.bench == "ik" else _CONTROLLER_PEERS
    missing = [m for m in peers if importlib.util.find_spec(m) is None]
    if missing and "-h" not in args.rest and "--help" not in args.rest:
        print(f"robustik bench: peers not installed ({', '.join(missing)}), skipped; {_EXTRA}")
    module = _load(folder, BENCHMARKS[args.bench][0])
    return int(module.main(args.rest))


def add_parser(sub: Any) -> None:
    """Add ``bench`` (with ``bench ik``, ``bench tracking`` and ``bench step``) to the subcommands."""
    bench = sub.add_parser(
        "bench",
        help="benchmarks against peers (from a source checkout, with the bench extra)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    kinds = bench.add_subparsers(dest="bench", required=True)
    for name, (script, help_text) in BENCHMARKS.items():
        p = kinds.add_parser(
            name, help=help_text, add_help=False, description=f"benchmarks/{script}; --help lists its options"
        )
        p.set_defaults(func=run, rest=[], passthrough=True)
