"""mink as a streaming controller: one differential-IK QP per control cycle, on MuJoCo's model.

The same configuration as :mod:`peers.pink_peer`: a ``FrameTask`` on the tip body (costs 1), a
``PostureTask`` (cost 1e-3) towards the start configuration, ``ConfigurationLimit`` (gain 0.5) and
``VelocityLimit`` from the URDF's speed limits, ``solve_ik(..., solver="daqp", damping=1e-12)``, the
velocity integrated over the period. MuJoCo compiles the URDF after it is stripped of meshes, with
the joints off the chain made fixed and static bodies kept (so the tip link stays a body).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from robustik import Robot

FloatArray = np.ndarray


def _mujoco_urdf(path: Path, keep: set[str]) -> str:
    """The URDF text MuJoCo can compile: no meshes, joints off the chain fixed, static bodies kept."""
    root = ET.parse(path).getroot()
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for child in link.findall(tag):
                link.remove(child)
        if link.find("inertial") is None:  # MuJoCo needs mass on moving bodies
            inertial = ET.SubElement(link, "inertial")
            ET.SubElement(inertial, "mass", value="0.01")
            ET.SubElement(inertial, "inertia", ixx="1e-5", iyy="1e-5", izz="1e-5", ixy="0", ixz="0", iyz="0")
    for joint in root.iter("joint"):
        if joint.get("name") not in keep and joint.get("type") != "fixed":
            joint.set("type", "fixed")
            for child in list(joint):
                if child.tag in ("limit", "mimic", "dynamics", "safety_controller", "calibration", "axis"):
                    joint.remove(child)
    mj = ET.SubElement(root, "mujoco")
    ET.SubElement(mj, "compiler", discardvisual="true", fusestatic="false", balanceinertia="true")
    return ET.tostring(root, encoding="unicode")


class MinkTracker:
    """mink on the chain ``robot`` of the URDF at ``path`` (see the module docstring).

    Args:
        path: The URDF.
        robot: The robustik model of the same chain.
        base: The chain's base link (``None``: the URDF's root).
        tip: The tip link.
        rate_hz: Control rate [Hz].
        posture: Whether to add the posture task.
        orientation_cost: The frame task's orientation cost: 1, 0 (position only) or one per axis
            of the tip frame (``(1, 1, 0)``: the roll about its z axis free).
    """

    def __init__(
        self,
        path: Path,
        robot: Robot,
        base: str | None,
        tip: str,
        rate_hz: float,
        posture: bool,
        orientation_cost: float | tuple[float, float, float] = 1.0,
    ) -> None:
        self.orientation_cost = orientation_cost
        import mink
        import mujoco

        self._mink = mink
        self.model = mujoco.MjModel.from_xml_string(_mujoco_urdf(path, set(robot.joint_names)))
        self.tip = tip
        self.dt = 1.0 / rate_hz
        self.posture = posture
        self.failures = 0
        self._robot = robot
        self._slots = []
        for name in robot.joint_names:
            jid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid < 0:
                raise RuntimeError(f"MuJoCo's model of {path.name} has no joint {name!r}")
            self._slots.append(int(self.model.jnt_qposadr[jid]))
        speeds = {name: float(v) for name, v in zip(robot.joint_names, robot.max_speed, strict=True)}
        self._limits = [
            mink.ConfigurationLimit(self.model, gain=0.5),
            mink.VelocityLimit(self.model, speeds),
        ]
        self._T_world_base = np.eye(4)
        self.reset(np.zeros(robot.n))
        if base is not None:
            bid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, base)
            data = self._configuration.data
            self._T_world_base[:3, :3] = data.xmat[bid].reshape(3, 3)
            self._T_world_base[:3, 3] = data.xpos[bid]
        q_test = robot.mid_q() + 0.1
        q_test = np.where(np.isfinite(q_test), q_test, 0.3)
        self.reset(q_test)
        T = (
            np.linalg.inv(self._T_world_base)
            @ self._configuration.get_transform_frame_to_world(tip, "body").as_matrix()
        )
        if not np.allclose(T, robot.fk(q_test), atol=1e-6):
            raise RuntimeError(f"MuJoCo's model of {path.name} does not match robustik's chain")

    def reset(self, q0: FloatArray) -> None:
        """Start at rest from ``q0``."""
        mink = self._mink
        qpos = np.zeros(self.model.nq)
        qpos[self._slots] = q0
        self._configuration = mink.Configuration(self.model, qpos)
        self._task = mink.FrameTask(
            self.tip, "body", position_cost=1.0, orientation_cost=self.orientation_cost
        )
        self._tasks = [self._task]
        if self.posture:
            posture = mink.PostureTask(self.model, cost=1e-3)
            posture.set_target(qpos.copy())
            self._tasks.append(posture)

    def step(self, target: FloatArray) -> FloatArray:
        """One QP step towards ``target`` (base frame); the joint command."""
        mink = self._mink
        T = self._T_world_base @ target
        self._task.set_target(mink.SE3.from_matrix(T))
        try:
            v = mink.solve_ik(
                self._configuration, self._tasks, self.dt, solver="daqp", damping=1e-12, limits=self._limits
            )
            self._configuration.integrate_inplace(v, self.dt)
        except mink.NoSolutionFound:
            self.failures += 1
        return np.array(self._configuration.q[self._slots])
