"""A physics slave: the controller's joint commands drive a MuJoCo simulation of the same arm.

The ideal runner integrates commands perfectly; a real slave is an arm with servos. Here each joint of
the arm's MuJoCo model gets a position servo (MuJoCo's ``position`` actuator, added through its model
editing API, :class:`mujoco.MjSpec`): torque ``kp (q_cmd - q) - kv dq`` plus gravity compensation,
clipped to the joint's torque limit. The gains follow from the stated bandwidth and damping ratio and
the joint-space inertia at a nominal configuration (``kp = m w^2``, ``kv = 2 zeta m w``, ``m`` the
diagonal of the inertia plus the rotor inertia), so every joint has about the same response. Physics
runs at a whole multiple of the control rate, 1 kHz or more, with MuJoCo's ``implicitfast`` integrator
and contacts off; the measured joint positions are read back after each control period.

The arm's model: its URDF or MJCF compiled by MuJoCo (meshes dropped: the inertias come from the
``<inertial>`` elements; torque limits from URDF ``effort`` / MJCF ``actuatorfrcrange``), or, for a
chain without a description (the DH built-ins), a stated stand-in: each link a solid aluminium capsule
from its joint to the next (:attr:`ServoSettings.link_radius`, density 2700 kg/m^3) and the torque limit
:attr:`ServoSettings.default_torque`. Joints of the model that are not on the chain (fingers, the other
arm) are held at their reference position by servos of the same kind.

:func:`run_with_physics` runs a scenario through :func:`robustik.sim.runner.run_scenario` with the slave
in the loop and returns the run and its :class:`Tracking`: tip error of the simulated arm (by the
chain's forward kinematics of the measured positions) beside the ideal one, lag, overshoot and
actuator saturation.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from robustik.errors import InvalidParameter, ModelError
from robustik.model import Robot
from robustik.spatial import FloatArray, pose_error

__all__ = ["PhysicsSlave", "ServoSettings", "Tracking", "run_with_physics", "tracking"]

_DENSITY = 2700.0  # [kg/m^3] aluminium, for the stand-in links


@dataclass(frozen=True)
class ServoSettings:
    """The simulated servos and physics.

    Attributes:
        bandwidth_hz: Natural frequency of every joint's position loop [Hz].
        damping_ratio: Of every joint's position loop (1: critically damped).
        physics_hz: Lowest physics rate [Hz]; the rate used is the control rate times the smallest
            whole number that reaches it.
        armature: Rotor inertia added to every joint [kg m^2] (or [kg] for a slide).
        gravity_compensation: The servos cancel gravity (counted against the torque limits).
        default_torque: Torque limit [N m] (force [N] for a slide) of joints whose model states none.
        link_radius: Radius [m] of the stand-in links of a chain without a description.
    """

    bandwidth_hz: float = 8.0
    damping_ratio: float = 1.0
    physics_hz: float = 1000.0
    armature: float = 0.01
    gravity_compensation: bool = True
    default_torque: float = 100.0
    link_radius: float = 0.04

    def __post_init__(self) -> None:
        for name in ("bandwidth_hz", "damping_ratio", "physics_hz", "default_torque", "link_radius"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (0 < value < math.inf):
                raise InvalidParameter(
                    f"ServoSettings.{name} must be a positive finite number, got {value!r}"
                )
        if not (isinstance(self.armature, (int, float)) and 0 <= self.armature < math.inf):
            raise InvalidParameter(f"ServoSettings.armature must be >= 0 and finite, got {self.armature!r}")


def _quat(R: FloatArray) -> FloatArray:
    import mujoco

    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).ravel())
    return q


def _stand_in(mujoco: Any, robot: Robot, settings: ServoSettings) -> Any:
    """An MjSpec of the chain itself: capsule links of aluminium, one body per joint."""
    if robot.n != len(robot.joints):
        raise ModelError(
            f"{robot.name}: a chain with mimic joints needs its URDF or MJCF for the physics slave"
        )
    spec = mujoco.MjSpec()
    spec.modelname = robot.name
    spec.compiler.degree = False  # the ranges below are in radians
    parent = spec.worldbody
    r = settings.link_radius
    for k, j in enumerate(robot.joints):
        body = parent.add_body(name=f"link{k + 1}", pos=j.origin[:3, 3], quat=_quat(j.origin[:3, :3]))
        joint = body.add_joint(name=j.name, axis=j.axis)
        joint.type = mujoco.mjtJoint.mjJNT_SLIDE if j.type == "prismatic" else mujoco.mjtJoint.mjJNT_HINGE
        if math.isfinite(j.lower) and math.isfinite(j.upper):
            joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
            joint.range = [j.lower, j.upper]
        joint.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
        joint.actfrcrange = [-settings.default_torque, settings.default_torque]
        end = robot.joints[k + 1].origin[:3, 3] if k + 1 < len(robot.joints) else robot.tip[:3, 3]
        if np.linalg.norm(end) > 1e-6:
            body.add_geom(
                type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0, *end], size=[r, 0, 0], density=_DENSITY
            )
        else:
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[r, 0, 0], density=_DENSITY)
        parent = body
    return spec


def _from_description(mujoco: Any, source: Path) -> Any:
    """An MjSpec of a URDF (without its visual and collision elements) or an MJCF file."""
    text = source.read_bytes()
    if b"<robot" in text[:4096] and b"<mujoco" not in text[:4096]:
        from lxml import etree

        root = etree.fromstring(text, etree.XMLParser(resolve_entities=False, no_network=True))
        for element in list(root.iter("visual", "collision")):
            element.getparent().remove(element)
        extension = etree.SubElement(root, "mujoco")
        etree.SubElement(extension, "compiler", fusestatic="false", boundmass="1e-6", boundinertia="1e-12")
        return mujoco.MjSpec.from_string(etree.tostring(root).decode())
    return mujoco.MjSpec.from_file(str(source))


class PhysicsSlave:
    """A MuJoCo simulation of the arm whose joints follow the controller's commands through servos.

    Args:
        robot: The chain the controller drives; its variables are matched to the model's joints by name.
        description: The arm's URDF or MJCF file; ``None`` builds the stand-in of the chain itself.
        rate_hz: The control rate [Hz]: :meth:`follow` advances the physics by one control period.
        settings: Gains, rates and the stand-in's parameters.
        q_nominal: (n,) where the inertia that sets the gains is taken; default the middle of the ranges.

    Raises:
        ModelError: MuJoCo is not installed (the message names the extra), the model lacks a joint of
            the chain, or a stand-in is asked for a chain with mimic joints.
        InvalidParameter: a rate that is not positive.
    """

    def __init__(
        self,
        robot: Robot,
        description: str | os.PathLike[str] | None = None,
        *,
        rate_hz: float,
        settings: ServoSettings | None = None,
        q_nominal: npt.ArrayLike | None = None,
    ) -> None:
        from robustik.model.mjcf import import_mujoco

        mujoco = import_mujoco()
        if not (isinstance(rate_hz, (int, float)) and 0 < rate_hz < math.inf):
            raise InvalidParameter(f"rate_hz must be a positive finite number, got {rate_hz!r}")
        self.robot = robot
        self.settings = settings = settings or ServoSettings()
        self.rate_hz = float(rate_hz)
        self.substeps = max(1, math.ceil(settings.physics_hz / rate_hz - 1e-9))
        self.description = None if description is None else Path(description)
        spec = (
            _stand_in(mujoco, robot, settings)
            if description is None
            else _from_description(mujoco, Path(description))
        )
        spec.option.timestep = 1.0 / (self.rate_hz * self.substeps)
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        moving = [
            j for j in spec.joints if j.type in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE)
        ]
        by_name = {j.name: j for j in moving}
        missing = [name for name in robot.joint_names if name not in by_name]
        if missing:
            raise ModelError(
                f"{robot.name}: the MuJoCo model has no joint {missing} (joints: {sorted(by_name)})"
            )
        for j in moving:
            j.armature = max(j.armature, settings.armature)
            if not (j.actfrclimited != mujoco.mjtLimited.mjLIMITED_FALSE and j.actfrcrange[1] > 0):
                j.actfrcrange = [-settings.default_torque, settings.default_torque]
            j.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
            j.actgravcomp = settings.gravity_compensation
        if settings.gravity_compensation:
            for body in spec.bodies:
                body.gravcomp = 1.0
        model = spec.compile()
        # Gains from the joint-space inertia at the nominal configuration.
        data = mujoco.MjData(model)
        names = [j.name for j in moving]
        qadr = np.array(
            [model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in names]
        )
        dadr = np.array(
            [model.jnt_dofadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in names]
        )
        chain = [names.index(n) for n in robot.joint_names]
        data.qpos[:] = model.qpos0
        data.qpos[qadr[chain]] = robot.mid_q() if q_nominal is None else np.asarray(q_nominal, dtype=float)
        mujoco.mj_forward(model, data)
        M = np.zeros((model.nv, model.nv))
        try:
            mujoco.mj_fullM(model, data, M)  # MuJoCo 4
        except TypeError:
            mujoco.mj_fullM(model, M, data.qM)  # MuJoCo 3
        w = 2.0 * math.pi * settings.bandwidth_hz
        inertia = np.diag(M)[dadr]  # includes the armature
        self.kp = inertia * w * w
        self.kv = 2.0 * settings.damping_ratio * inertia * w
        for i, j in enumerate(moving):
            act = spec.add_actuator(name=f"servo_{j.name}", target=j.name)
            act.trntype = mujoco.mjtTrn.mjTRN_JOINT
            act.set_to_position(kp=float(self.kp[i]), kv=float(self.kv[i]))
        self._mujoco = mujoco
        self.mujoco_version: str = mujoco.__version__
        self.model = model = spec.compile()
        self.data = mujoco.MjData(model)
        self._qadr = qadr
        self._dadr = dadr
        self._chain = np.array(chain)
        self._hold = model.qpos0[qadr].copy()  # the other joints' commands
        self.torque_limit = np.array([model.jnt_actfrcrange[model.dof_jntid[d], 1] for d in dadr])[
            self._chain
        ]
        self.log_torque: list[FloatArray] = []
        self.log_saturated: list[bool] = []

    @property
    def physics_hz(self) -> float:
        """The physics rate [Hz]."""
        return self.rate_hz * self.substeps

    def reset(self, q0: npt.ArrayLike) -> None:
        """Put the arm at rest at ``q0`` (n,), the other joints at their reference; clear the log."""
        q = np.asarray(q0, dtype=float)
        if q.shape != (self.robot.n,):
            raise InvalidParameter(f"q0 must have shape ({self.robot.n},), got {q.shape}")
        self._mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self._qadr[self._chain]] = q
        ctrl = self._hold.copy()
        ctrl[self._chain] = q
        self.data.ctrl[:] = ctrl
        self._mujoco.mj_forward(self.model, self.data)
        self.log_torque = []
        self.log_saturated = []

    def follow(self, q_command: npt.ArrayLike) -> FloatArray:
        """Command ``q_command`` (n,) for one control period; return the measured joint positions (n,)."""
        ctrl = self._hold.copy()
        ctrl[self._chain] = q_command
        self.data.ctrl[:] = ctrl
        mujoco, model, data = self._mujoco, self.model, self.data
        dofs = self._dadr[self._chain]
        saturated = False
        peak = np.zeros(self.robot.n)
        for _ in range(self.substeps):
            mujoco.mj_step(model, data)
            tau = data.qfrc_actuator[dofs]
            peak = np.maximum(peak, np.abs(tau))
            saturated = saturated or bool(np.any(np.abs(tau) >= self.torque_limit * (1.0 - 1e-9)))
        self.log_torque.append(peak)
        self.log_saturated.append(saturated)
        return np.array(data.qpos[self._qadr[self._chain]])


@dataclass(frozen=True)
class Tracking:
    """How the simulated arm followed the commands of one run (errors over the reachable steps).

    Attributes:
        scenario: The scenario's name.
        scheme: The scheme's name.
        ideal_pos_max: Largest tip error [m] of the ideal slave (the commands themselves).
        pos_max: Largest tip error [m] of the simulated arm (forward kinematics of the measured q).
        pos_rms: RMS tip error [m] of the simulated arm.
        rot_max: Largest tip rotation error [rad] of the simulated arm.
        lag: The delay [s] that best aligns the measured joints with the commands (least squares, in
            steps of the control period, up to 0.5 s).
        overshoot: Largest distance [rad or m] a joint ran ahead of its command, along the command's
            last motion.
        saturation: Fraction of control periods with a joint at its torque limit.
        peak_torque_ratio: Largest |torque| / limit over the run and the joints.
    """

    scenario: str
    scheme: str
    ideal_pos_max: float
    pos_max: float
    pos_rms: float
    rot_max: float
    lag: float
    overshoot: float
    saturation: float
    peak_torque_ratio: float
    q_measured: FloatArray = field(repr=False, default_factory=lambda: np.zeros((0, 0)))

    def to_dict(self) -> dict[str, Any]:
        """The figures as plain numbers (without the measured positions)."""
        return {k: v for k, v in self.__dict__.items() if k != "q_measured"}


def tracking(run: Any, robot: Robot, slave: PhysicsSlave) -> Tracking:
    """The :class:`Tracking` of a run made with ``slave`` in the loop (``run.q_measured`` set)."""
    if run.q_measured is None:
        raise InvalidParameter("the run has no measured positions: run it with slave=")
    sc = run.scenario
    qm, qc = run.q_measured, run.q
    reach = np.asarray(sc.reachable, dtype=bool)
    err = pose_error(sc.targets, robot.fk(qm))
    pos = np.linalg.norm(err[:, :3], axis=1)
    rot = np.linalg.norm(err[:, 3:], axis=1)
    ideal = run.pos_error
    mask = reach if reach.any() else np.ones_like(reach)
    # Lag: the shift of the commands that best explains the measurements.
    shifts = range(min(len(qc) - 1, round(0.5 * sc.rate_hz)) + 1)
    cost = [float(np.mean((qm[s:] - qc[: len(qc) - s]) ** 2)) for s in shifts]
    lag = int(np.argmin(cost)) / sc.rate_hz
    # Overshoot: measured ahead of the command along the command's last direction of motion.
    dq = np.diff(np.vstack([sc.q0[None], qc]), axis=0)
    direction = np.zeros_like(qc)
    last = np.zeros(qc.shape[1])
    for i in range(len(qc)):
        moving = np.abs(dq[i]) > 1e-9
        last = np.where(moving, np.sign(dq[i]), last)
        direction[i] = last
    overshoot = float(max(0.0, np.max(direction * (qm - qc)))) if len(qc) else 0.0
    torque = np.array(slave.log_torque)
    return Tracking(
        scenario=sc.name,
        scheme=run.scheme,
        ideal_pos_max=float(np.max(ideal[mask])),
        pos_max=float(np.max(pos[mask])),
        pos_rms=float(np.sqrt(np.mean(pos[mask] ** 2))),
        rot_max=float(np.max(rot[mask])),
        lag=lag,
        overshoot=overshoot,
        saturation=float(np.mean(slave.log_saturated)) if slave.log_saturated else 0.0,
        peak_torque_ratio=float(np.max(torque / slave.torque_limit)) if len(torque) else 0.0,
        q_measured=qm,
    )


def run_with_physics(
    robot: Robot, scheme: Any, scenario: Any, slave: PhysicsSlave, **controller_options: Any
) -> tuple[Any, Tracking]:
    """Run ``scenario`` with ``slave`` in the loop; returns the run and its :class:`Tracking`."""
    from robustik.sim.runner import run_scenario

    if abs(slave.rate_hz - scenario.rate_hz) > 1e-9 * scenario.rate_hz:
        raise InvalidParameter(f"the slave runs at {slave.rate_hz} Hz, the scenario at {scenario.rate_hz} Hz")
    run = run_scenario(robot, scheme, scenario, slave=slave, **controller_options)
    return run, tracking(run, robot, slave)
