"""pink as a streaming controller: one differential-IK QP per control cycle.

Configured as a pink user would for teleoperation: a ``FrameTask`` on the tip (position and
orientation cost 1), optionally a ``PostureTask`` (cost 1e-3) towards the start configuration,
``ConfigurationLimit`` (gain 0.5) and ``VelocityLimit`` from the URDF, ``solve_ik(...,
solver="daqp", damping=1e-12)``, and the velocity integrated over the period. A QP that finds no
solution counts as a failure and the arm holds for that cycle.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np

from robustik import Robot

FloatArray = np.ndarray


class PinkTracker:
    """pink on the chain ``robot`` of the URDF at ``path`` (see the module docstring).

    Args:
        path: The URDF.
        robot: The robustik model of the same chain (joint names, base link, tip link).
        base: The chain's base link (``None``: the URDF's root).
        tip: The tip link (a frame of the pinocchio model).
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
        import pinocchio as pin
        from pink.limits import ConfigurationLimit, VelocityLimit

        logging.getLogger().setLevel(logging.ERROR)  # pink logs every out-of-limit check
        full = pin.buildModelFromUrdf(str(path))
        keep = set(robot.joint_names)
        lock = [full.getJointId(name) for name in full.names[1:] if name not in keep]
        model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
        self._pin = pin
        self.model = model
        self.data = model.createData()
        self.tip = tip
        self.dt = 1.0 / rate_hz
        self.posture = posture
        self.orientation_cost = orientation_cost
        self.failures = 0
        self._robot = robot
        self._slots = []  # (index in q, continuous?) per robustik joint
        for name in robot.joint_names:
            joint = model.joints[model.getJointId(name)]
            self._slots.append((joint.idx_q, joint.nq == 2))
        pin.framesForwardKinematics(model, self.data, pin.neutral(model))
        if base is None:
            self._T_world_base = np.eye(4)
        else:
            self._T_world_base = self.data.oMf[model.getFrameId(base)].homogeneous.copy()
        self._limits = [ConfigurationLimit(model, config_limit_gain=0.5), VelocityLimit(model)]
        self._configuration = None
        self._task = None
        self._posture = None
        self._q_prev = np.zeros(robot.n)
        q_test = robot.mid_q() + 0.1
        q_test = np.where(np.isfinite(q_test), q_test, 0.3)
        self.reset(q_test)
        T = (
            np.linalg.inv(self._T_world_base)
            @ self._configuration.get_transform_frame_to_world(tip).homogeneous
        )
        if not np.allclose(T, robot.fk(q_test), atol=1e-9):
            raise RuntimeError(f"pink's model of {path.name} does not match robustik's chain")

    def _to_pin(self, q: FloatArray) -> FloatArray:
        qp = self._pin.neutral(self.model)
        for qi, (k, continuous) in zip(q, self._slots, strict=True):
            if continuous:
                qp[k], qp[k + 1] = math.cos(qi), math.sin(qi)
            else:
                qp[k] = qi
        return qp

    def _from_pin(self, qp: FloatArray) -> FloatArray:
        q = np.empty(len(self._slots))
        for i, (k, continuous) in enumerate(self._slots):
            if continuous:
                a = math.atan2(qp[k + 1], qp[k])
                prev = self._q_prev[i]
                q[i] = prev + (a - prev + math.pi) % (2.0 * math.pi) - math.pi  # unwrapped
            else:
                q[i] = qp[k]
        return q

    def reset(self, q0: FloatArray) -> None:
        """Start at rest from ``q0``."""
        from pink import Configuration
        from pink.tasks import FrameTask, PostureTask

        qp = self._to_pin(q0)
        self._configuration = Configuration(self.model, self.data, qp)
        self._task = FrameTask(self.tip, position_cost=1.0, orientation_cost=self.orientation_cost)
        self._tasks = [self._task]
        if self.posture:
            self._posture = PostureTask(cost=1e-3)
            self._posture.set_target(qp.copy())
            self._tasks.append(self._posture)
        self._q_prev = np.array(q0, dtype=float)

    def step(self, target: FloatArray) -> FloatArray:
        """One QP step towards ``target`` (base frame); the joint command."""
        from pink import solve_ik
        from pink.exceptions import NoSolutionFound

        pin = self._pin
        T = self._T_world_base @ target
        self._task.set_target(pin.SE3(T[:3, :3].copy(), T[:3, 3].copy()))
        try:
            v = solve_ik(
                self._configuration,
                self._tasks,
                self.dt,
                solver="daqp",
                damping=1e-12,
                limits=self._limits,
                safety_break=False,
            )
            self._configuration.integrate_inplace(v, self.dt)
        except NoSolutionFound:
            self.failures += 1
        q = self._from_pin(self._configuration.q)
        self._q_prev = q
        return q
