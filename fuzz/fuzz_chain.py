"""Fuzz target: URDF chains built from the input's numbers, for the numeric edge cases of the loader.

Byte mutations of a URDF rarely reach the numbers that break arithmetic (1e308, subnormals, -0, NaN
spelled out). Here the input is read as a chain: one to eight joints, each with a type, an origin
(xyz, rpy), an axis, limits, a speed and perhaps a mimic of the joint before it; every number is
one of :data:`SPECIAL` (a byte below 128) or the next eight bytes as a double. The document goes
through :meth:`robustik.Robot.from_urdf`. Promise: a typed project error, or a robot that keeps
the promises of :func:`common.check_robot`.
"""

from __future__ import annotations

import math
import struct
import sys
from collections.abc import Iterator

import common

with common.instrumented(__name__ == "__main__", "yourdfpy"):
    from robustik import Robot

SPECIAL = (
    *(0.0, -0.0, 1.0, -1.0, 0.5, 0.1, 0.3, -0.2, math.pi, -math.pi, 2 * math.pi, 1e-9, 1e-12),
    *(5e-324, 1e-300, 1e-154, 1e5, 1e9, 1e154, 1e200, 1e300, 1.7976931348623157e308, -1e308),
    *(math.inf, -math.inf, math.nan),
)
TYPES = ("revolute", "continuous", "prismatic", "fixed")


class _Numbers:
    """Values read off the input (see the module docstring); zeros once it is used up."""

    def __init__(self, data: bytes) -> None:
        self._bytes: Iterator[int] = iter(data)
        self._data = data
        self._at = 0

    def byte(self) -> int:
        self._at += 1
        return self._data[self._at - 1] if self._at <= len(self._data) else 0

    def value(self) -> float:
        b = self.byte()
        if b < 128:
            return SPECIAL[b % len(SPECIAL)]
        raw = bytes(self.byte() for _ in range(8))
        return float(struct.unpack("<d", raw)[0])

    def text(self, count: int) -> str:
        return " ".join(repr(self.value()) for _ in range(count))


def document(data: bytes) -> str:
    """The URDF document of a chain read off ``data``."""
    nums = _Numbers(data)
    joints = 1 + nums.byte() % 8
    parts = ['<robot name="fuzz">', '<link name="l0"/>']
    for i in range(joints):
        kind = TYPES[nums.byte() % len(TYPES)]
        parts.append(f'<link name="l{i + 1}"/>')
        body = [
            f'<parent link="l{i}"/><child link="l{i + 1}"/>',
            f'<origin xyz="{nums.text(3)}" rpy="{nums.text(3)}"/>',
            f'<axis xyz="{nums.text(3)}"/>',
            f'<limit lower="{nums.text(1)}" upper="{nums.text(1)}" velocity="{nums.text(1)}" effort="1"/>',
        ]
        if i > 0 and nums.byte() % 4 == 0:
            body.append(f'<mimic joint="j{i - 1}" multiplier="{nums.text(1)}" offset="{nums.text(1)}"/>')
        parts.append(f'<joint name="j{i}" type="{kind}">{"".join(body)}</joint>')
    parts.append("</robot>")
    return "".join(parts)


def check(data: bytes) -> None:
    """Load the chain of ``data`` and check the result."""
    common.check_loader(lambda: Robot.from_urdf(document(data)), data)


if __name__ == "__main__":
    common.fuzz(check)
    sys.exit(0)
