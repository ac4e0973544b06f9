"""Built-in robots, each from published parameters (the source is cited in each docstring), and real arms.

The real arms are the URDFs of the ``example-robot-data`` package, by name: see
:mod:`robustik.robots.external` and :func:`get`.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from robustik.errors import ModelError
from robustik.model import Robot
from robustik.spatial import FloatArray, rotz, transl

__all__ = ["PANDA_HAND_TCP", "ROBOTS", "get", "names", "panda", "planar", "puma560", "ur5"]

_DEG = math.pi / 180.0

# Flange to the tool centre point of the Franka Hand: -45 degrees about z, then 0.1034 m along z
# (the ``panda_hand`` and ``panda_hand_tcp`` frames of Franka's description).
PANDA_HAND_TCP: FloatArray = rotz(-math.pi / 4) @ transl(0.0, 0.0, 0.1034)
PANDA_HAND_TCP.setflags(write=False)


def puma560(tool: npt.ArrayLike | None = None) -> Robot:
    """The Unimation Puma 560, standard DH, joint limits as in the literature.

    Kinematics and limits from P. Corke and B. Armstrong-Helouvry, "A search for consensus among
    model parameters reported for the PUMA 560 robot", ICRA 1994, as used by the Robotics Toolbox:
    a = (0, 0.4318, 0.0203, 0, 0, 0) m, d = (0, 0, 0.15005, 0.4318, 0, 0) m,
    alpha = (90, 0, -90, 90, -90, 0) degrees, and limits [-160, 160], [-45, 225], [-225, 45],
    [-110, 170], [-100, 100], [-266, 266] degrees. The tip is the wrist centre frame of joint 6
    (no tool); speed limits are not part of the source and are left unknown.

    Args:
        tool: Optional (4, 4) transform from the last DH frame to a tool.
    """
    return Robot.from_dh(
        a=[0.0, 0.4318, 0.0203, 0.0, 0.0, 0.0],
        d=[0.0, 0.0, 0.15005, 0.4318, 0.0, 0.0],
        alpha=[math.pi / 2, 0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, 0.0],
        lower=[x * _DEG for x in (-160, -45, -225, -110, -100, -266)],
        upper=[x * _DEG for x in (160, 225, 45, 170, 100, 266)],
        tool=tool,
        name="puma560",
    )


def ur5(tool: npt.ArrayLike | None = None) -> Robot:
    """The Universal Robots UR5 (CB3), standard DH.

    Parameters from Universal Robots' published DH table for the UR5: d1 = 0.089159, a2 = -0.425,
    a3 = -0.39225, d4 = 0.10915, d5 = 0.09465, d6 = 0.0823 m, alpha = (90, 0, 0, 90, -90, 0) degrees.
    Every joint ranges over +-360 degrees at up to 180 degrees/s (UR5 technical specifications).
    The tip is the tool flange (``tool0`` of the ROS-Industrial description, whose base frame is
    rotated 180 degrees about z from the DH base; see the tests).

    Args:
        tool: Optional (4, 4) transform from the flange to a tool.
    """
    return Robot.from_dh(
        a=[0.0, -0.425, -0.39225, 0.0, 0.0, 0.0],
        d=[0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823],
        alpha=[math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0],
        lower=[-2 * math.pi] * 6,
        upper=[2 * math.pi] * 6,
        max_speed=[math.pi] * 6,
        tool=tool,
        joint_names=[
            "shoulder_pan_joint",
            "shoulder_lift_joint",
            "elbow_joint",
            "wrist_1_joint",
            "wrist_2_joint",
            "wrist_3_joint",
        ],
        name="ur5",
    )


def panda(tool: npt.ArrayLike | None = None) -> Robot:
    """The Franka Emika Panda (FR3's predecessor), modified (Craig) DH, 7 joints.

    Parameters, limits and speed limits from Franka's documentation ("Robot and interface
    specifications"): a = (0, 0, 0, 0.0825, -0.0825, 0, 0.088) m, d = (0.333, 0, 0.316, 0, 0.384, 0, 0)
    m, alpha = (0, -90, 90, 90, -90, 90, 90) degrees, flange 0.107 m along z of frame 7; limits
    q_min = (-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973) rad, q_max = (2.8973,
    1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973) rad; speeds (2.175 x 4, 2.61 x 3) rad/s.
    The tip is the flange (``panda_link8``); pass ``tool=PANDA_HAND_TCP`` for the hand's TCP.

    Args:
        tool: Optional (4, 4) transform from the flange to a tool.
    """
    flange = transl(0.0, 0.0, 0.107)
    return Robot.from_dh(
        a=[0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088],
        d=[0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0],
        alpha=[0.0, -math.pi / 2, math.pi / 2, math.pi / 2, -math.pi / 2, math.pi / 2, math.pi / 2],
        lower=[-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973],
        upper=[2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973],
        max_speed=[2.175] * 4 + [2.61] * 3,
        convention="modified",
        tool=flange if tool is None else flange @ np.asarray(tool, dtype=float),
        joint_names=[f"panda_joint{i}" for i in range(1, 8)],
        name="panda",
    )


def planar(lengths: tuple[float, ...] = (1.0, 1.0), limit: float = math.pi) -> Robot:
    """A planar arm of revolute joints about z with the given link lengths [m] along x.

    Its closed form is ``x = sum l_i cos(q_1 + ... + q_i)``, ``y = sum l_i sin(...)``; useful for
    tests and examples.
    """
    k = len(lengths)
    return Robot.from_dh(
        a=list(lengths),
        d=[0.0] * k,
        alpha=[0.0] * k,
        lower=[-limit] * k,
        upper=[limit] * k,
        name=f"planar_{k}r",
    )


ROBOTS: dict[str, Callable[[], Robot]] = {"puma560": puma560, "ur5": ur5, "panda": panda}


def names() -> list[str]:
    """Every name :func:`get` knows: the built-ins, then the arms of example-robot-data."""
    from robustik.robots.external import ARMS, URDF_PREFIX

    return [*sorted(ROBOTS), *(URDF_PREFIX + a if a in ROBOTS else a for a in sorted(ARMS))]


def get(name: str) -> Robot:
    """A robot by name: a built-in DH model, or a real arm's URDF from example-robot-data.

    The built-ins (:data:`ROBOTS`) come first: ``get("panda")`` is the DH model, ``get("urdf:panda")``
    the Panda's URDF (hand TCP); names that are not built-ins (``"ur10"``, ``"xarm7"``, ...) load the
    URDF of :data:`robustik.robots.external.ARMS` with its base and tool frames.

    Raises:
        ModelError: an unknown name (the message lists the known ones), or the example-robot-data
            package is missing (the message names the extra).
    """
    from robustik.robots.external import ARMS, URDF_PREFIX, load_arm

    if name in ROBOTS:
        return ROBOTS[name]()
    if name in ARMS or (name.startswith(URDF_PREFIX) and name[len(URDF_PREFIX) :] in ARMS):
        return load_arm(name)
    arms = [a for a in names() if a not in ROBOTS]
    raise ModelError(
        f"unknown robot {name!r}; built-in robots: {sorted(ROBOTS)}; arms of example-robot-data: {arms}"
    )
