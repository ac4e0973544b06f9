"""Fuzz target: the URDF loader, :meth:`robustik.Robot.from_urdf` on the bytes of a document.

Promise: a typed project error (:class:`~robustik.errors.RobustikError`), or a robot that keeps the
promises of :func:`common.check_robot` (a consistent chain that a controller drives safely).
"""

from __future__ import annotations

import sys

import common

with common.instrumented(__name__ == "__main__", "yourdfpy"):
    from robustik import Robot


def check(data: bytes) -> None:
    """Load ``data`` as a URDF document and check the result."""
    common.check_loader(lambda: Robot.from_urdf(data), data)


if __name__ == "__main__":
    common.fuzz(check)
    sys.exit(0)
