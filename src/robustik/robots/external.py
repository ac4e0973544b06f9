"""Real arms by name: the URDFs (and meshes) that the ``example-robot-data`` package ships.

The package's wheel installs its files under ``cmeel.prefix/share/example-robot-data/robots``; its mesh
paths read ``package://example-robot-data/robots/...`` and resolve against that ``share`` folder
(:func:`resolve_package_uri`). Nothing is downloaded: ``pip install example-robot-data`` (in the
``bench`` and ``test`` extras) brings every file.

:data:`ARMS` names each arm with the base and tool frames a user of that arm expects (the flange or the
tool centre point). :func:`robustik.robots.get` finds these names too; where a name is also a built-in
DH model (``panda``, ``ur5``), ``get`` gives the built-in and ``get("urdf:panda")`` the package's URDF.
"""

from __future__ import annotations

import importlib.metadata
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from robustik.errors import ModelError

if TYPE_CHECKING:
    from robustik.model import Robot

__all__ = [
    "ARMS",
    "URDF_PREFIX",
    "Arm",
    "example_robot_data_urdf",
    "load_arm",
    "resolve_package_uri",
]

URDF_PREFIX = "urdf:"
"""``get("urdf:NAME")`` always loads the package's URDF of :data:`ARMS` ``[NAME]``."""

_PACKAGE = "example-robot-data"


def _distribution() -> importlib.metadata.Distribution:
    try:
        return importlib.metadata.distribution(_PACKAGE)
    except importlib.metadata.PackageNotFoundError:
        raise ModelError(
            "the example-robot-data package is not installed; pip install 'robustik[bench]' "
            "(or pip install example-robot-data)"
        ) from None


def example_robot_data_urdf(relative: str) -> Path:
    """A file below the ``robots`` folder of the ``example-robot-data`` package.

    For example ``"panda_description/urdf/panda.urdf"``. The file is found through the installed
    distribution's file list, wherever the package put it.

    Raises:
        ModelError: the package is not installed (the message names the extra), or the file is not
            part of it.
    """
    dist = _distribution()
    suffix = f"{_PACKAGE}/robots/" + relative
    for file in dist.files or ():
        if file.as_posix().endswith(suffix):
            path = Path(str(dist.locate_file(file)))
            if path.is_file():
                return path
    raise ModelError(f"example-robot-data {dist.version} has no file {relative!r}")


def resolve_package_uri(uri: str) -> Path:
    """The file of a ``package://example-robot-data/...`` URI (a mesh of one of the package's URDFs).

    Raises:
        ModelError: another package's URI, the package is not installed, or no such file.
    """
    head = f"package://{_PACKAGE}/robots/"
    if not uri.startswith(head):
        raise ModelError(f"{uri!r} is not a file of the {_PACKAGE} package (expected {head}...)")
    return example_robot_data_urdf(uri[len(head) :])


@dataclass(frozen=True)
class Arm:
    """One arm of :data:`ARMS`.

    Attributes:
        urdf: The URDF, relative to the package's ``robots`` folder.
        base: The base link (``None``: the URDF's root).
        tip: The tool link.
        joints: The number of joints of the chain.
        description: What the arm and its frames are.
    """

    urdf: str
    base: str | None
    tip: str
    joints: int
    description: str

    def path(self) -> Path:
        """The URDF file (raises :class:`~robustik.errors.ModelError` without the package)."""
        return example_robot_data_urdf(self.urdf)


ARMS: dict[str, Arm] = {
    "panda": Arm(
        "panda_description/urdf/panda.urdf", None, "panda_hand_tcp", 7, "Franka Emika Panda, hand TCP"
    ),
    "ur3": Arm("ur_description/urdf/ur3_robot.urdf", None, "tool0", 6, "Universal Robots UR3, flange"),
    "ur5": Arm("ur_description/urdf/ur5_robot.urdf", None, "tool0", 6, "Universal Robots UR5, flange"),
    "ur10": Arm("ur_description/urdf/ur10_robot.urdf", None, "tool0", 6, "Universal Robots UR10, flange"),
    "xarm7": Arm("xarm_description/urdf/xarm7.urdf", None, "link_eef", 7, "UFactory xArm7, flange"),
    "kinova_j2s6s200": Arm(
        "kinova_description/robots/kinova.urdf",
        None,
        "j2s6s200_end_effector",
        6,
        "Kinova Jaco 2 (j2s6s200), end effector",
    ),
    "z1": Arm("z1_description/urdf/z1.urdf", None, "link06", 6, "Unitree Z1, last link"),
    "so101": Arm(
        "so_arm_description/urdf/so101.urdf", None, "gripper_frame_link", 5, "SO-101 arm, gripper frame"
    ),
    "talos_left_arm": Arm(
        "talos_data/robots/talos_left_arm.urdf",
        None,
        "gripper_left_base_link",
        6,
        "PAL TALOS left arm from the shoulder link, gripper base",
    ),
    "tiago_arm": Arm(
        "tiago_description/robots/tiago.urdf",
        "torso_lift_link",
        "arm_tool_link",
        7,
        "PAL TIAGo arm from the torso lift, tool link",
    ),
    "baxter_left": Arm(
        "baxter_description/urdf/baxter.urdf", "torso", "left_gripper", 7, "Rethink Baxter left arm, gripper"
    ),
    "baxter_right": Arm(
        "baxter_description/urdf/baxter.urdf",
        "torso",
        "right_gripper",
        7,
        "Rethink Baxter right arm, gripper",
    ),
}
"""Arms of ``example-robot-data`` by name, with their base and tool frames."""


def load_arm(name: str) -> Robot:
    """The arm :data:`ARMS` ``[name]`` (``"urdf:"`` in front of the name is accepted), from its URDF.

    Raises:
        ModelError: an unknown name (the message lists the known ones), or the package is missing.
    """
    from robustik.model import Robot

    key = name[len(URDF_PREFIX) :] if name.startswith(URDF_PREFIX) else name
    arm = ARMS.get(key)
    if arm is None:
        raise ModelError(f"unknown arm {name!r}; arms of example-robot-data: {sorted(ARMS)}")
    return Robot.from_urdf(arm.path(), base=arm.base, tip=arm.tip)
