"""The closed loop: drive a :class:`~robustik.Controller` through a scenario and record every step."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import numpy.typing as npt

from robustik.controller import Controller
from robustik.errors import InvalidParameter
from robustik.model import Robot
from robustik.schemes import Scheme
from robustik.sim.scenarios import Scenario
from robustik.spatial import FloatArray, pose_error

__all__ = ["Run", "Slave", "run_scenario", "scheme_name"]

BoolArray = npt.NDArray[np.bool_]


class Slave(Protocol):
    """An arm that follows the joint commands (:class:`robustik.sim.physics.PhysicsSlave`)."""

    def reset(self, q0: FloatArray) -> None:
        """Put the arm at rest at ``q0``."""

    def follow(self, q_command: FloatArray) -> FloatArray:
        """Take one command for one control period; return the measured joint positions."""


def scheme_name(scheme: Scheme) -> str:
    """The scheme's class name (``Paper``, ``Undamped``, ...)."""
    return type(scheme).__name__


@dataclass(frozen=True, eq=False)
class Run:
    """Everything one run recorded, one row per control step.

    Attributes:
        scenario: The scenario that was run.
        scheme: The scheme's name.
        region_names: Names of the scheme's ``distances`` columns.
        max_speed: (n,) the controller's joint speed limits [rad/s or m/s].
        lower: (n,) lower joint limits.
        upper: (n,) upper joint limits.
        task_weights: (6,) the scheme's task weights (the diagonal of W_x).
        q: (N, n) the joint command after each step.
        dq: (N, n) the step applied (after the safety layer).
        dq_requested: (N, n) the solver's step before the safety layer.
        damping: (N,) the damping alpha used.
        joint_weights: (N, n) the joint weights used.
        distances: (N, R) the scheme's singularity distances (or its measure).
        ramps: (N, n) the joint-limit ramps u.
        speed_limited: (N,) the safety layer scaled the step to the speed limits.
        limit_clamped: (N,) a joint was clipped at a limit.
        task_bounded: (N,) the task step was shortened (command far or unreachable).
        refined: (N,) Newton refinements within the step.
        pos_error: (N,) position error [m] after the step, against that step's command.
        rot_error: (N,) rotation error [rad] after the step.
        safety_pos: (N,) tip motion [m] the safety layer removed, ``|J_v (dq* - dq)|`` (first order).
        safety_rot: (N,) rotation [rad] the safety layer removed, ``|J_w (dq* - dq)|``.
        step_ns: (N,) wall time of each ``Controller.step`` [ns] (perf_counter_ns).
        q_measured: (N, n) the slave's measured joint positions after each step, or ``None`` (ideal).
    """

    scenario: Scenario
    scheme: str
    region_names: tuple[str, ...]
    max_speed: FloatArray
    lower: FloatArray
    upper: FloatArray
    task_weights: FloatArray
    q: FloatArray = field(repr=False)
    dq: FloatArray = field(repr=False)
    dq_requested: FloatArray = field(repr=False)
    damping: FloatArray = field(repr=False)
    joint_weights: FloatArray = field(repr=False)
    distances: FloatArray = field(repr=False)
    ramps: FloatArray = field(repr=False)
    speed_limited: BoolArray = field(repr=False)
    limit_clamped: BoolArray = field(repr=False)
    task_bounded: BoolArray = field(repr=False)
    refined: npt.NDArray[np.int64] = field(repr=False)
    pos_error: FloatArray = field(repr=False)
    rot_error: FloatArray = field(repr=False)
    safety_pos: FloatArray = field(repr=False)
    safety_rot: FloatArray = field(repr=False)
    step_ns: npt.NDArray[np.int64] = field(repr=False)
    q_measured: FloatArray | None = field(repr=False, default=None)

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return self.scenario.dt

    @property
    def time(self) -> FloatArray:
        """(N,) time of each step [s]."""
        return self.scenario.time

    @property
    def speed(self) -> FloatArray:
        """(N, n) applied joint speeds [rad/s or m/s]."""
        return self.dq / self.dt

    @property
    def speed_requested(self) -> FloatArray:
        """(N, n) joint speeds the solver asked for, before the safety layer."""
        return self.dq_requested / self.dt

    @property
    def acceleration(self) -> FloatArray:
        """(N, n) joint accelerations [rad/s^2 or m/s^2] (the arm starts at rest)."""
        v = self.speed
        return np.diff(v, axis=0, prepend=np.zeros((1, v.shape[1]))) / self.dt


def run_scenario(
    robot: Robot,
    scheme: Scheme | type | None,
    scenario: Scenario,
    slave: Slave | None = None,
    label: str | None = None,
    resync: float = 0.05,
    **controller_options: object,
) -> Run:
    """Run a scenario in closed loop and record every step.

    Args:
        robot: The robot the scenario was built for.
        scheme: A scheme instance, a scheme class (built with the robot), or ``None`` for the
            controller's default.
        scenario: The commands.
        slave: An arm that follows the commands (a physics simulation); its measured positions are
            recorded, and handed to the controller's ``sync`` (where the controller has one) when
            they are further than ``resync`` from the command.
        label: The run's name in tables (``Run.scheme``); default the scheme's class name.
        resync: The departure from the command, in rad or m at any joint, beyond which the measured
            arm re-seeds the controller (a blocked or disturbed arm). A servo's ordinary lag stays
            below it: a position servo's commands must lead it, and re-seeding every cycle from a
            lagging arm would make the commands lag too.
        **controller_options: Passed on to :class:`~robustik.Controller` (``solve``,
            ``max_speed``, ``max_acceleration``, ``max_linear_speed``, ``correction_budget``,
            ``redundancy``, ...); the rate is the scenario's.

    Returns:
        The :class:`Run`.

    Raises:
        InvalidParameter: a scenario built for another number of joints, or a ``resync`` that is
            not a positive number.
    """
    if not (isinstance(resync, (int, float)) and resync > 0.0):  # NaN fails too
        raise InvalidParameter(f"resync must be a positive number, got {resync!r}")
    if scenario.q0.shape != (robot.n,):
        raise InvalidParameter(
            f"scenario {scenario.name!r} has {scenario.q0.size} joints, {robot.name} {robot.n}"
        )
    if isinstance(scheme, type):
        scheme = scheme(robot)
    ctrl = Controller(robot, scheme, rate_hz=scenario.rate_hz, **controller_options)  # type: ignore[arg-type]
    # One warm-up step (compiled code loaded, caches filled), then the real start.
    ctrl.reset(scenario.q0)
    ctrl.step(scenario.targets[0])
    ctrl.reset(scenario.q0)
    N, n = scenario.steps, robot.n
    R = len(ctrl.scheme.region_names)
    q = np.empty((N, n))
    dq = np.empty((N, n))
    dq_req = np.empty((N, n))
    damping = np.empty(N)
    weights = np.empty((N, n))
    distances = np.empty((N, R))
    ramps = np.empty((N, n))
    flags = np.empty((N, 3), dtype=bool)
    refined = np.empty(N, dtype=np.int64)
    step_ns = np.empty(N, dtype=np.int64)
    clock = time.perf_counter_ns
    step = ctrl.step
    targets = scenario.targets
    measured = None if slave is None else np.empty((N, n))
    sync = getattr(ctrl, "sync", None) if slave is not None else None
    if slave is not None:
        slave.reset(scenario.q0)
    for i in range(N):
        T = targets[i]
        t0 = clock()
        step(T)
        t1 = clock()
        rec = ctrl.last
        if measured is not None:
            measured[i] = slave.follow(rec.q)  # type: ignore[union-attr]
            if sync is not None and float(np.max(np.abs(measured[i] - rec.q))) > resync:
                sync(measured[i])  # the arm departed from the command: carry on from where it is
        step_ns[i] = t1 - t0
        q[i] = rec.q
        dq[i] = rec.dq
        dq_req[i] = rec.dq_requested
        damping[i] = rec.damping
        weights[i] = rec.joint_weights
        distances[i] = rec.distances
        ramps[i] = rec.ramps
        flags[i] = (rec.speed_limited, rec.limit_clamped, rec.task_bounded)
        refined[i] = rec.refined
    err = pose_error(targets, robot.fk(q))
    q_prev = np.concatenate([scenario.q0[None], q[:-1]], axis=0)
    J = robot.jacobian(q_prev)
    removed = np.einsum("tkn,tn->tk", J, np.nan_to_num(dq_req - dq))
    return Run(
        scenario=scenario,
        scheme=scheme_name(ctrl.scheme) if label is None else label,
        region_names=tuple(ctrl.scheme.region_names),
        max_speed=np.array(ctrl.max_speed),
        lower=np.array(robot.lower),
        upper=np.array(robot.upper),
        task_weights=np.array(ctrl.scheme.wx, dtype=float),
        q=q,
        dq=dq,
        dq_requested=dq_req,
        damping=damping,
        joint_weights=weights,
        distances=distances,
        ramps=ramps,
        speed_limited=flags[:, 0].copy(),
        limit_clamped=flags[:, 1].copy(),
        task_bounded=flags[:, 2].copy(),
        refined=refined,
        pos_error=np.linalg.norm(err[:, :3], axis=1),
        rot_error=np.linalg.norm(err[:, 3:], axis=1),
        safety_pos=np.linalg.norm(removed[:, :3], axis=1),
        safety_rot=np.linalg.norm(removed[:, 3:], axis=1),
        step_ns=step_ns,
        q_measured=measured,
    )
