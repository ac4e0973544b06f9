"""The date, machine and versions a benchmark prints and puts at the top of the docs page it writes."""

from __future__ import annotations

import datetime
import importlib.metadata
import os
import platform

from robustik.commands.bench import cpu_name

__all__ = ["header", "markdown_header", "versions"]

# Distributions whose versions a figure depends on; those not installed are left out.
_DISTRIBUTIONS = ("robustik", "numpy", "numba", "llvmlite", "pin", "mujoco")


def versions() -> dict[str, str]:
    """Python's version and those of the installed distributions the figures depend on."""
    out = {"python": platform.python_version()}
    for name in _DISTRIBUTIONS:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            continue
    return out


def header(short: bool = False) -> str:
    """One line: the date, the processor, its cores and the OS (and the versions unless ``short``)."""
    today = datetime.date.today().isoformat()
    line = f"{today}, {cpu_name()}, {os.cpu_count()} cores, {platform.system()} {platform.release()}"
    if short:
        return line
    return line + "; " + ", ".join(f"{k} {v}" for k, v in versions().items())


def markdown_header(found: dict[str, str], machine: str) -> str:
    """The provenance paragraph of a generated docs page."""
    listed = ", ".join(f"{k} {v}" for k, v in found.items())
    return f"Measured on {machine}; {listed}."
