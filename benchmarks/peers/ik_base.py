"""What every IK peer of ``benchmarks/bench_ik.py`` shares: the robot as the peers see it, the adapter type.

Each adapter module (``rtb_ik``, ``pinocchio_ik``, ``ikpy_ik``, ``tracik_ik``, ``kdl_ik``) has one
function ``peer(robot, budget, tol) -> Peer`` that imports its library, loads the robot's URDF, and
raises :class:`Unavailable` when it cannot run here. Their libraries come with the ``bench`` extra
(``pip install -e '.[bench]'`` in a source checkout).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robustik import Robot

__all__ = ["INSTALL", "BenchRobot", "Peer", "Unavailable", "chain_elements", "not_installed", "robot_urdf"]

FloatArray = np.ndarray

INSTALL = "pip install 'robustik[bench]'"
"""How to install every peer: the bench extra."""


def _rpy(R: FloatArray) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw of a rotation matrix (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if math.hypot(R[0, 0], R[1, 0]) < 1e-12:  # gimbal lock: put everything in yaw
        return 0.0, pitch, math.atan2(-R[0, 1], R[1, 1])
    return math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])


def robot_urdf(robot: Robot) -> str:
    """A URDF document of a serial :class:`~robustik.model.Robot` (links ``link0`` .. ``tip``)."""
    lines = [f'<robot name="{robot.name}">', '  <link name="link0"/>']
    for i, j in enumerate(robot.joints):
        kind = j.type
        xyz = " ".join(repr(float(x)) for x in j.origin[:3, 3])
        rpy = " ".join(repr(x) for x in _rpy(j.origin[:3, :3]))
        axis = " ".join(repr(float(x)) for x in j.axis)
        speed = j.max_speed if math.isfinite(j.max_speed) else 10.0
        lines.append(f'  <link name="link{i + 1}"/>')
        lines.append(f'  <joint name="{j.name}" type="{kind}">')
        lines.append(f'    <parent link="link{i}"/><child link="link{i + 1}"/>')
        lines.append(f'    <origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>')
        if kind != "continuous":
            lines.append(
                f'    <limit lower="{j.lower!r}" upper="{j.upper!r}" effort="100" velocity="{speed!r}"/>'
            )
        lines.append("  </joint>")
    xyz = " ".join(repr(float(x)) for x in robot.tip[:3, 3])
    rpy = " ".join(repr(x) for x in _rpy(robot.tip[:3, :3]))
    lines.append('  <link name="tip"/>')
    lines.append('  <joint name="tip_joint" type="fixed">')
    lines.append(f'    <parent link="link{robot.n}"/><child link="tip"/><origin xyz="{xyz}" rpy="{rpy}"/>')
    lines.append("  </joint>")
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


@dataclass
class BenchRobot:
    """One robot of the benchmark: robustik's model and the URDF the peers load."""

    name: str
    robot: Robot
    urdf: Path
    base: str
    tip: str
    package_root: Path | None = None  # where package://example-robot-data/ points


def chain_elements(urdf: Path, base: str, tip: str) -> list[str]:
    """Alternating link and joint names from ``base`` to ``tip`` (what ikpy's base_elements take)."""
    root = ET.parse(urdf).getroot()
    parent: dict[str, tuple[str, str]] = {}
    for joint in root.findall("joint"):
        child = joint.find("child")
        par = joint.find("parent")
        if child is not None and par is not None:
            parent[child.get("link", "")] = (joint.get("name", ""), par.get("link", ""))
    elements = [tip]
    link = tip
    while link != base:
        name, link = parent[link]
        elements += [name, link]
    return elements[::-1]


@dataclass
class Peer:
    """A solver adapter: ``solve(T, q0) -> q`` for one target, after ``check`` of its FK."""

    name: str
    version: str
    settings: str
    solve: Callable[[FloatArray, FloatArray], FloatArray]
    fk: Callable[[FloatArray], FloatArray]
    slow: bool = False


class Unavailable(Exception):
    """A peer that cannot run here (not installed, or it does not load the robot)."""


def not_installed(what: str) -> Unavailable:
    """The :class:`Unavailable` of a peer whose library is missing, naming the extra that brings it."""
    return Unavailable(f"not installed ({what}); {INSTALL}")
