"""The arms of the held-out tracking evaluation: a tuning set and an evaluation set.

Every threshold and default of the controller is tuned on the **tuning set** (the built-in DH arms,
and UR3, UR5, the TIAGo arm and both Baxter arms from the example-robot-data package); figures are
reported on the **evaluation set** (Panda, UR10, xArm7, Kinova j2s6s200, Unitree Z1, SO-101, TALOS left
arm), which no default was tuned on. (The tuning set's DH ``panda`` is Franka's published model of the
same arm as the evaluation set's URDF Panda, with another tool frame; it is kept because the built-ins
are what the demo runs.)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from robustik import Robot, robots
from robustik.robots.external import example_robot_data_urdf

__all__ = ["EVALUATION", "TUNING", "Arm", "arm_names", "load"]


@dataclass(frozen=True)
class Arm:
    """One arm: a built-in model, or an example-robot-data URDF with the chain's base and tip links."""

    name: str
    urdf: str | None = None  # path below example-robot-data's ``robots`` folder; None: built-in
    base: str | None = None
    tip: str | None = None

    def robot(self) -> Robot:
        """The robustik model."""
        if self.urdf is None:
            return robots.get(self.name)
        return Robot.from_urdf(self.path(), base=self.base, tip=self.tip)

    def path(self) -> Path:
        """The URDF file (example-robot-data must be installed)."""
        if self.urdf is None:
            raise ValueError(f"{self.name} is a built-in model, not a URDF")
        return example_robot_data_urdf(self.urdf)


TUNING = (
    Arm("puma560"),
    Arm("ur5"),
    Arm("panda"),
    Arm("ur3_urdf", "ur_description/urdf/ur3_robot.urdf", None, "tool0"),
    Arm("ur5_urdf", "ur_description/urdf/ur5_robot.urdf", None, "tool0"),
    Arm("tiago_arm", "tiago_description/robots/tiago.urdf", "torso_lift_link", "arm_tool_link"),
    Arm("baxter_left", "baxter_description/urdf/baxter.urdf", "torso", "left_gripper"),
    Arm("baxter_right", "baxter_description/urdf/baxter.urdf", "torso", "right_gripper"),
)
"""Arms every default is tuned on."""

EVALUATION = (
    Arm("panda_urdf", "panda_description/urdf/panda.urdf", None, "panda_hand_tcp"),
    Arm("ur10", "ur_description/urdf/ur10_robot.urdf", None, "tool0"),
    Arm("xarm7", "xarm_description/urdf/xarm7.urdf", None, "link_eef"),
    Arm("kinova_j2s6s200", "kinova_description/robots/kinova.urdf", None, "j2s6s200_end_effector"),
    Arm("z1", "z1_description/urdf/z1.urdf", None, "link06"),
    Arm("so101", "so_arm_description/urdf/so101.urdf", None, "gripper_frame_link"),
    Arm("talos_left_arm", "talos_data/robots/talos_left_arm.urdf", None, "gripper_left_base_link"),
)
"""Arms the figures are reported on (held out: nothing is tuned on them)."""


def arm_names(arms: tuple[Arm, ...]) -> list[str]:
    """The names of a set."""
    return [a.name for a in arms]


def load(name: str) -> Arm:
    """The arm of either set by name."""
    for arm in TUNING + EVALUATION:
        if arm.name == name:
            return arm
    known = ", ".join(arm_names(TUNING + EVALUATION))
    raise KeyError(f"unknown arm {name!r}; known: {known}")
