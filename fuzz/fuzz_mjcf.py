"""Fuzz target: the MJCF loader, :meth:`robustik.Robot.from_mjcf` on the bytes of a document.

MuJoCo's own parser and compiler are C++ (not instrumented, but a crash in them is a finding too).
Promise: a typed project error (:class:`~robustik.errors.RobustikError`), or a robot that keeps the
promises of :func:`common.check_robot`.
"""

from __future__ import annotations

import sys

import common

with common.instrumented(__name__ == "__main__"):
    from robustik import Robot


def check(data: bytes) -> None:
    """Load ``data`` as an MJCF document and check the result."""
    common.check_loader(lambda: Robot.from_mjcf(data), data)


if __name__ == "__main__":
    common.fuzz(check)
    sys.exit(0)
