r"""The teleoperation slave: one control step from a commanded pose to the next joint command.

A step (:meth:`Controller.step`) is one compiled call for every scheme (:mod:`robustik.controller.step`
lists its stages): the command is checked (a rejected one raises
:class:`~robustik.errors.InvalidInput` and leaves the controller exactly as it was), the pose error
and a bounded task step are formed, the scheme sets the damping and the joint weights, each joint's
step gets an interval from its speed and acceleration limits and from the distance to its position
limits (braking in time), and the paper's weighted cost (17) is minimised over that box. A redundant
arm's spare motion goes to a secondary objective in the null space of the free joints. While the
step is exact (undamped, no joint held at a bound) a few more Newton steps within the cycle bring the
pose error of a reachable command to numerical precision. The command never leaves the joint limits
and never holds NaN.

Damping conditions the solve; it does not limit: the bounds do. So the step uses the scheme's
damping near singularities (22), and not the damping (27) of the joint-limit ramps, which the
braking bound makes unnecessary; the ramps' weights (26) still shift a redundant arm's motion away
from a joint near its limit. ``solve="scaled"`` is the paper's own method instead: one solve with
all of (28), the step scaled uniformly to the speed limits and clipped at the position limits
(:meth:`Controller.literal` builds it as printed).

The scheme's joint-limit ramps (24) read the sign of the previous *requested* step: a joint held at
its limit still "moves towards" it, so its weight stays low until the solution points away.
"""

from __future__ import annotations

import math
import numbers
import os
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Literal, NoReturn, cast

import numpy as np
import numpy.typing as npt

from robustik.controller import step as kernel
from robustik.controller.bounds import step_bounds_into
from robustik.controller.foresight import P_BEST_SCORE as PROBE_BEST
from robustik.controller.foresight import P_NEAR as PROBE_NEAR
from robustik.controller.redundancy import NO_OBJECTIVE, Foresight, Objective
from robustik.controller.step import (
    ACCEL_LIMITED,
    HELD,
    LIMIT_CLAMPED,
    M_RECOVERING,
    RECOVERING,
    SOLVER_FLOOR,
    SPEED_LIMITED,
    STUCK,
    TASK_BOUNDED,
    control_cycle,
    control_cycle_at,
)
from robustik.controller.task import (
    MESSAGES,
    NONFINITE_STATE,
    check_command,
    free_axis_error_into,
    to_task_frame_into,
)
from robustik.errors import InvalidInput, InvalidParameter, RobustikError
from robustik.masks import MASK_RANGE, mask_is_valid
from robustik.model import Robot
from robustik.model.kinematics import chain_single
from robustik.schemes import Paper, Scheme, SingularValues
from robustik.spatial import FloatArray, orthonormalized, pose_error_into, se3_exp, so3_exp

__all__ = [
    "ACCEL_LIMITED",
    "DEFAULT_ACCELERATION_TIME",
    "DEFAULT_MAX_SPEED",
    "HELD",
    "LIMIT_CLAMPED",
    "MIN_RATE",
    "RECOVERING",
    "SOLVER_FLOOR",
    "SPEED_LIMITED",
    "STUCK",
    "SYNC_TOLERANCE",
    "TASK_BOUNDED",
    "Controller",
    "ControllerState",
    "StepRecord",
    "default_scheme",
]

DEFAULT_MAX_SPEED = (2.0, 0.5)
"""Speed limits [rad/s, m/s] for revolute and prismatic joints whose model gives none: a conservative
fallback so that the bounds always limit the rates, not a property of any robot."""

DEFAULT_ACCELERATION_TIME = 0.1
"""[s] The default acceleration limit of a joint is its speed limit over this time: from rest to full
speed in 0.1 s. Robot descriptions (URDF, DH) carry no acceleration limits; this one is several
times what smooth teleoperated motion needs, of the order of real arms' limits, and the same as the
correction's braking (``correction_brake_time``); ``docs/method.md`` gives the figures."""

DEFAULT_REDUNDANCY = Foresight()
"""The default secondary objective of a redundant arm."""

_F64 = np.dtype(np.float64)
# The state that takes a step off its plain path (see Controller._plain): any assignment to one of
# these recomputes it.
_PLAIN_STATE = frozenset(
    ("_ready", "_engaged", "_anchor", "_reanchor", "_mask_overridden", "_callables", "_pending")
)
# [m/s, rad/s] The tip-speed bounds of the scaled (paper's) method, whose one unbounded solve needs
# a short task step for its linearisation to hold.
_SCALED_TIP_SPEEDS = (1.0, 2.0)
_VELOCITY_TIME = 0.1  # [s] the time constant of the command velocity's estimate
_RECOVERY_ATTEMPTS = 6  # the poses of a command's family that the recovery solves for (free rows)
# For the full task, after the solve from the arm's configuration, this many more from starts drawn
# around it (a quarter of each joint's range as the deviation), with fewer iterations each: a
# redundant arm's solve from where it is lands on the nearest point of the self-motion, which is
# rarely the one the joints reach soonest.
_RECOVERY_RESTARTS = 12
_RECOVERY_ITERATIONS = (400, 100)  # IK iterations from the configuration, from a drawn start
# A configuration that does not reach the command is moved to only when its weighted squared error
# is at most this fraction of the current one (the error's norm at most half).
_RECOVERY_GAIN = 0.25
# A command within these of the last one searched for is the same command [m, rad]: its searches
# back off (the windows skipped double after each search that found nothing, up to the last value).
_SEARCH_SAME = (1e-3, 1e-2)
_SEARCH_WAIT_MAX = 64
# [s] A recovery search runs beside the control loop (a worker thread: the IK releases the GIL); its
# result is applied this long after it started, whenever the search ends (the cycle then waits for
# it if it is late), so that the motion does not depend on the machine's timing.
_SEARCH_DELAY = 0.01
# The worker, made on first use and shared, with the process it belongs to: a process forked from
# this one has no worker thread (only its copy of the executor) and makes its own.
_SEARCHER: list[tuple[int, ThreadPoolExecutor]] = []
# [m, rad] A recovery solution within these of the command in the task's rows reaches it.
_REACHED = (1e-5, 1e-5)

MIN_RATE = 1e-6
"""The least speed [rad/s or m/s] and acceleration [rad/s^2 or m/s^2] limit a controller accepts:
below it a joint's step per cycle is lost in rounding (and underflows for subnormal limits)."""

SYNC_TOLERANCE = 0.02
"""[rad or m] How far outside its limits :meth:`Controller.sync` accepts a measured joint: encoder
noise and a servo's overshoot at a limit, not a configuration the arm should be in."""


@dataclass(frozen=True)
class StepRecord:
    """What one step did (copies; safe to keep).

    Attributes:
        q: (n,) the joint command sent [rad or m].
        dq: (n,) the step applied.
        dq_requested: (n,) the solve's step before the guard.
        dx: (6,) the bounded task step (in the task frame; 0 in free rows); the solve aims at it
            less the step's predicted bend where there is one (``ControllerState.bend``).
        error: (6,) the full pose error before the step, ``[p* - p; log(R* R^T)]``.
        pos_error: Norm of the position error before the step [m].
        rot_error: Norm of the rotation error before the step [rad].
        damping: The damping used (alpha): the scheme's conditioning damping (bounded solve) or
            all of (28) (literal method).
        joint_weights: (n,) the joint weights used.
        distances: The scheme's singularity distances (one per region; empty if it has none).
        region_damping: The damping of each region.
        ramps: (n,) the joint-limit ramps u (ones for schemes without ramps).
        step_bounds: (2, n) each joint's interval for the step (bounded solve; the speed limits
            for the literal method).
        speed_limited: Whether a joint was held at its speed bound (literal: the step was scaled).
        accel_limited: Whether a joint was held at its acceleration bound.
        limit_clamped: Whether a joint was held by its limit (braking in time), or clipped at it.
        task_bounded: Whether the task step was shortened: by the task-speed bounds (command far
            or unreachable) or by the correction's budget or braking.
        refined: Newton steps added within the cycle.
        converged: Whether the kinematics at the new configuration found the step within the
            refinement's tolerance (1e-9 m and rad) of its target, after ``refined`` Newton steps
            (none where the predicted bend of the step already brought it there). False also after
            a step that took all ``refine`` Newton steps: the check of its end is then the next
            step's kinematics, and no bend is recorded from it.
        task_mask: (6,) the row weights of the step's task (0: a row it left free).
        task_error: (6,) the error in the task's frame, zeros in the rows it left free.
    """

    q: FloatArray
    dq: FloatArray
    dq_requested: FloatArray
    dx: FloatArray
    error: FloatArray
    pos_error: float
    rot_error: float
    damping: float
    joint_weights: FloatArray
    distances: FloatArray
    region_damping: FloatArray
    ramps: FloatArray
    step_bounds: FloatArray
    speed_limited: bool
    accel_limited: bool
    limit_clamped: bool
    task_bounded: bool
    refined: int
    converged: bool
    task_mask: FloatArray
    task_error: FloatArray


@dataclass(frozen=True)
class ControllerState:
    """What the controller carries from one cycle to the next (copies).

    Attributes:
        q: (n,) the joint command.
        dq: (n,) the last step applied.
        dq_requested: (n,) the last step the solve asked for.
        command: (4, 4) the last command, or ``None`` before the first step after a reset.
        left_error: Whether the last step left an error that the next splits off and corrects.
        posture: (n,) the posture objective's reference.
        command_velocity: (6,) the estimate of the command's velocity [m/s; rad/s].
        ramps: (n,) the scheme's joint-limit ramps.
        solve_states: (n,) the state of each joint's variable at the end of the last cycle's
            bounded solve of the step (``robustik.controller.lsq``: 0 free, -1 at its lower bound,
            1 at its upper, 2 fixed; not the refinement's; kept through a cycle without a bounded
            solve, all free after one that failed), where the next one's search starts; all free
            after a reset.
        bend: (k,) what the task's motion over the last step added to its linear model ``J dq``
            (the step's k task rows, in the task frame), measured by the kinematics at its end;
            ``None`` where none was recorded (after a step not found exact towards the command
            itself, a reset, a sync or a hold). Where the next step aims at the command itself
            with the same rows, its linear model aims at the error less the bend extrapolated
            from the last two (unless that is above 1e-4), so that on a smooth command it is
            exact without a Newton step.
    """

    q: FloatArray
    dq: FloatArray
    dq_requested: FloatArray
    command: FloatArray | None
    left_error: bool
    posture: FloatArray
    command_velocity: FloatArray
    ramps: FloatArray
    solve_states: npt.NDArray[np.int64]
    bend: FloatArray | None


def _is_real(value: object) -> bool:
    """Whether ``value`` is a real number (a bool is not)."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def _positive_finite(value: object) -> bool:
    """Whether ``value`` is a real number, finite and > 0."""
    return _is_real(value) and math.isfinite(cast(float, value)) and cast(float, value) > 0


_GEOMETRY_SAMPLES = 5  # seeded configurations at which two models' kinematics are compared
_GEOMETRY_TOL = 1e-9  # [m, rad] agreement of their poses and Jacobians


def _same_geometry(a: Robot, b: Robot) -> bool:
    """Whether two models describe the same chain: joint types, limits, poses and Jacobians.

    Poses and Jacobians are compared at a few seeded configurations within the limits (to 1e-9),
    so another instance of the same model (another ``ur5()``) agrees and another arm does not.
    """
    if a is b:
        return True
    if a.n != b.n or a.joint_types != b.joint_types:
        return False
    if not (np.array_equal(a.lower, b.lower) and np.array_equal(a.upper, b.upper)):
        return False
    Q = a.random_q(np.random.default_rng(0), _GEOMETRY_SAMPLES)
    Ta, Ja = a.fk_jacobian(Q)
    Tb, Jb = b.fk_jacobian(Q)
    tol = _GEOMETRY_TOL
    return bool(np.allclose(Ta, Tb, rtol=0.0, atol=tol) and np.allclose(Ja, Jb, rtol=0.0, atol=tol))


def default_scheme(
    robot: Robot,
    *,
    task_mask: npt.ArrayLike | None = None,
    frames: FloatArray | None = None,
    task_frame: Literal["base", "tool"] = "base",
) -> Scheme:
    """The controller's default scheme: damping for conditioning only (the bounds do the limiting).

    :meth:`SingularValues.conditioning <robustik.schemes.SingularValues.conditioning>`, for every
    robot: its regions are the singular values themselves, so it damps near every singularity, also
    those that a robot's hand-derived regions leave out. (:meth:`Paper.conditioning
    <robustik.schemes.Paper.conditioning>`, the paper's geometric regions narrowed to the same
    criterion, did as well on the Puma 560 and missed a singularity of the UR5 that its regions do
    not describe: ``docs/method.md``.) With a task mask, or another controlled frame than the tip
    (``frames``), the edge is set from the singular values of that task (its rows in the frame
    ``task_frame``), and a singular value that is zero at every configuration is not watched.
    """
    return SingularValues.conditioning(robot, task_mask=task_mask, frames=frames, task_frame=task_frame)


def _task_mask(value: npt.ArrayLike, error: type[Exception]) -> FloatArray:
    """(6,) row weights from ``value``: each 0 or within :data:`~robustik.masks.MASK_RANGE`, one > 0."""
    try:
        mask = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise error(f"the task mask must be 6 numbers, got {value!r}: {exc}") from None
    if not mask_is_valid(mask.tolist()):
        lo, hi = MASK_RANGE
        raise error(
            f"the task mask must be 6 weights, each 0 or in [{lo:g}, {hi:g}], one of them > 0, got {value!r}"
        )
    return mask


def _task_error(T: FloatArray, target: FloatArray, mask: FloatArray, tool: bool) -> FloatArray:
    """The (6,) error of the pose ``T`` at ``target`` in a task's rows, by the step's own stages.

    ``[p* - p; log(R* R^T)]`` in the task's frame, its inactive rows 0, with one rotation axis free
    the swing error instead of the rotation rows (:mod:`robustik.controller.task`).
    """
    e = np.empty(6)
    pose_error_into(target, T, e)
    to_task_frame_into(T, tool, mask, e, e)
    free_axis_error_into(T, target, tool, mask, e)
    return e


def _same_command(a: FloatArray, b: FloatArray, mask: FloatArray, tool: bool) -> bool:
    """Whether the commands ``a`` and ``b`` are within :data:`_SEARCH_SAME` in the task's rows."""
    e = _task_error(a, b, mask, tool)
    return bool(np.linalg.norm(e[:3]) <= _SEARCH_SAME[0] and np.linalg.norm(e[3:]) <= _SEARCH_SAME[1])


def _compiled_step(frames: FloatArray, buffers: tuple[npt.NDArray[np.generic], ...]) -> Callable[..., int]:
    """The compiled step, called as ``step(Tt, address)`` (``address`` that of the buffers' table).

    The step takes its buffers by address (:func:`~robustik.controller.step.control_cycle_at`): they
    never change, and numba unpacks an array argument at about 60 ns, an integer at a few. And the
    version compiled for these argument types is called directly, without the dispatcher, which
    would find it on every call: a command reaches the call only as a C-contiguous 2-d float64
    array (anything else is converted first; the step refuses a shape other than (4, 4), and only
    reads the command, so a read-only one is as good). Without the compiler
    (``NUMBA_DISABLE_JIT=1``, for debugging) it is :func:`~robustik.controller.step.control_cycle`
    with the arrays; where numba does not expose the compiled version, the dispatcher.
    """
    import numba

    if cast(Any, numba.config).DISABLE_JIT:

        def step(Tt: FloatArray, address: int) -> int:
            return int(cast(Any, control_cycle)(frames, Tt, *buffers))

        return step
    try:
        typeof = cast("Callable[[object], object]", numba.typeof)
        entry: Callable[..., int] = (
            cast(Any, control_cycle_at).overloads[(typeof(np.eye(4)), typeof(0))].entry_point
        )
    except (AttributeError, KeyError, TypeError):  # pragma: no cover - another numba
        return cast("Callable[..., int]", control_cycle_at)
    return entry


def _searcher() -> ThreadPoolExecutor:
    """The recovery searches' worker thread of this process (made on first use)."""
    pid = os.getpid()
    if not _SEARCHER or _SEARCHER[0][0] != pid:
        _SEARCHER[:] = [(pid, ThreadPoolExecutor(max_workers=1, thread_name_prefix="robustik-recovery"))]
    return _SEARCHER[0][1]


def _joint_values(value: npt.ArrayLike, n: int, what: str) -> FloatArray:
    """(n,) floats from one value or n; InvalidParameter if they are not numbers (bools are not)."""
    if isinstance(value, (bool, np.bool_, str, bytes)):
        raise InvalidParameter(f"{what} must be numbers, got {value!r}")
    try:
        arr = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise InvalidParameter(f"{what} must be numbers, got {value!r}: {exc}") from None
    if arr.size == 1:
        arr = np.full(n, float(arr[0]))
    return arr


class Controller:
    """A real-time resolved-rate controller: commanded poses in, safe joint commands out.

    Args:
        robot: The arm.
        scheme: The damping and weighting scheme; default :func:`default_scheme` (damping for
            conditioning only). The scheme's task weights ``wx`` are used.
        rate_hz: Control rate [Hz]; ``dt = 1 / rate_hz``.
        max_speed: (n,) joint speed limits [rad/s or m/s] (or one value for all); default the
            robot's, with :data:`DEFAULT_MAX_SPEED` where the robot gives none.
        max_acceleration: (n,) joint acceleration limits [rad/s^2 or m/s^2] (or one value); default
            ``max_speed / DEFAULT_ACCELERATION_TIME`` (see there for the number and why); ``inf``
            for none. Not used by the literal method.
        max_linear_speed: Bound of the tip speed a step asks for [m/s] (the task step's position
            part; the command's motion and the correction of an older error are each bounded by
            it). Default ``None``: the largest speed the joints' speed limits can give the tip (the
            sum over revolute joints of the speed limit times the reach, plus the prismatic joints'
            speed limits), so that no motion the arm can follow is shortened; 1 m/s for the scaled
            method, whose one unbounded solve needs a short task step. Give a smaller value to limit
            the tip's speed.
        max_angular_speed: Bound of the tip's angular speed a step asks for [rad/s] (likewise).
            Default ``None``: the sum of the revolute joints' speed limits; 2 rad/s for the scaled
            method.
        correction_budget: The fraction of each joint's speed limit, in (0, 1], that the correction
            of an error left from previous cycles may bring a joint's step up to (the command's own
            motion is never slowed by it), or ``None`` for no budget. Default 0.9: a tenth of each
            joint's speed is left as headroom for its servo (figures: ``docs/method.md``).
        correction_brake_time: The time in which the braking of such a correction may bring a
            joint from its speed limit to rest [s]: its joint steps follow a deceleration of
            ``max_speed / correction_brake_time`` that ends as the error is gone, so that the arm
            settles on the command; ``None`` for no braking. Default 0.1 s (figures:
            ``docs/method.md``).
        refine: Extra Newton steps per cycle while the step is exact (0: the paper's one solve).
        curvature: Whether the bounded solve, while a step leaves an error, adds the curvature of
            the cost that its Gauss-Newton model misses along the last step (where it is positive):
            steadier at commands out of reach, where the model's curvature vanishes at the
            stretched configuration and the steps swing across it (``docs/method.md``; figures both
            ways in ``docs/benchmarks/curvature.md``). Default off: it slows the catch-up once the
            command is back within reach (``docs/method.md``).
        solve: ``"bounded"`` (default): the weighted cost minimised over each joint's interval of
            speed, acceleration and limits; ``"scaled"``: the paper's method, one solve scaled
            uniformly to the speed limits and clipped at the position limits.
        recovery_time: How long [s] the arm may make no progress towards a still command while a
            joint is held at its limit (a local minimum of the error within the limits, e.g. a
            wrist roll stopped at its limit that the other way round would reach) before the
            controller looks for another configuration that reaches the command in the task's
            rows (position IK from the current one, for poses of the command's family when rows
            are free), or, out of reach, one with at most a quarter of the weighted squared error,
            and moves there joint by joint within the bounds, then tracks again (searches for a
            held command back off); ``None``: never (bounded solve only).
        redundancy: The secondary objective of an arm with more joints than task rows, run in
            the null space of the task (bounded solve only):
            :class:`~robustik.controller.redundancy.Foresight` (default: where the commanded motion
            stays feasible), :class:`~robustik.controller.redundancy.Posture` (towards the
            configuration of the last reset), :class:`~robustik.controller.redundancy.MidRange`,
            :class:`~robustik.controller.redundancy.LimitBarrier`, or ``None``.
        task_mask: (6,) the task's row weights, position rows first: 1 (or any weight > 0) keeps a
            row in the task, 0 leaves the arm free along it (position only: ``(1, 1, 1, 0, 0, 0)``;
            with ``task_frame="tool"``, position and the tool's z axis, roll free:
            ``(1, 1, 1, 1, 1, 0)``). Default all six. A step may pass its own (:meth:`step`).
        task_frame: ``"base"`` (default): the rows are the base frame's axes; ``"tool"``: those of
            the controlled frame's pose now (its linear and angular velocity in its own axes).
        link: The controlled frame: a link of ``robot.links`` (default the tip, tool included),
            times ``link_offset``; the joints after it move nothing of it.
        link_offset: (4, 4) a rigid transform after ``link`` (default the identity).

    Raises:
        InvalidParameter: a rate, speed, acceleration, bound or brake time that is not finite and
            > 0, a speed or acceleration limit below :data:`MIN_RATE`, ``refine < 0``, a scheme
            built for another robot, an unknown ``solve``, a mask that is not six finite weights
            >= 0 with one > 0, an unknown ``task_frame`` or ``link``.
    """

    _plain: bool = False  # (see __setattr__)

    def __init__(
        self,
        robot: Robot,
        scheme: Scheme | None = None,
        rate_hz: float = 300.0,
        max_speed: npt.ArrayLike | None = None,
        *,
        max_acceleration: npt.ArrayLike | None = None,
        max_linear_speed: float | None = None,  # [m/s]
        max_angular_speed: float | None = None,  # [rad/s]
        correction_budget: float | None = 0.9,
        correction_brake_time: float | None = 0.1,  # [s]
        refine: int = 2,
        curvature: bool = False,
        solve: Literal["bounded", "scaled"] = "bounded",
        recovery_time: float | None = 0.1,  # [s]
        redundancy: Objective | None = DEFAULT_REDUNDANCY,
        task_mask: npt.ArrayLike | None = None,
        task_frame: Literal["base", "tool"] = "base",
        link: str | None = None,
        link_offset: npt.ArrayLike | None = None,
    ) -> None:
        for name, value in (
            ("rate_hz", rate_hz),
            ("max_linear_speed", 1.0 if max_linear_speed is None else max_linear_speed),
            ("max_angular_speed", 1.0 if max_angular_speed is None else max_angular_speed),
            ("correction_brake_time", 1.0 if correction_brake_time is None else correction_brake_time),
            ("recovery_time", 1.0 if recovery_time is None else recovery_time),
        ):
            if not _positive_finite(value):
                none = " or None" if name in ("correction_brake_time", "recovery_time") else ""
                raise InvalidParameter(f"{name} must be finite and > 0{none}, got {value!r}")
        budget_ok = _is_real(correction_budget) and 0.0 < correction_budget <= 1.0  # type: ignore[operator]
        if correction_budget is not None and not budget_ok:
            raise InvalidParameter(f"correction_budget must be in (0, 1] or None, got {correction_budget!r}")
        if not (_is_real(refine) and math.isfinite(refine) and int(refine) == refine and refine >= 0):
            raise InvalidParameter(f"refine must be an integer >= 0, got {refine!r}")
        if not isinstance(curvature, (bool, np.bool_)):
            raise InvalidParameter(f"curvature must be True or False, got {curvature!r}")
        if solve not in ("bounded", "scaled"):
            raise InvalidParameter(f"solve must be 'bounded' or 'scaled', got {solve!r}")
        if redundancy is not None and not hasattr(redundancy, "kind"):
            raise InvalidParameter(f"redundancy must be an objective or None, got {redundancy!r}")
        if task_frame not in ("base", "tool"):
            raise InvalidParameter(f"task_frame must be 'base' or 'tool', got {task_frame!r}")
        mask = np.ones(6) if task_mask is None else _task_mask(task_mask, InvalidParameter)
        self.robot = robot
        if link is None and link_offset is None:
            frames = robot._frames
        else:
            frames = robot.link_chain(robot.links[-1] if link is None else link, link_offset)
        self.task_mask = mask
        self.task_mask.setflags(write=False)
        self.task_frame = task_frame
        self.link = link
        self.scheme: Scheme = (
            default_scheme(
                robot,
                task_mask=mask,
                frames=None if frames is robot._frames else frames,
                task_frame=task_frame,
            )
            if scheme is None
            else scheme
        )
        if not _same_geometry(self.scheme.robot, robot):
            raise InvalidParameter(
                f"the scheme was built for another robot ({self.scheme.robot.name!r}, whose joints, "
                f"limits or geometry differ from those of {robot.name!r})"
            )
        n = robot.n
        self.rate_hz = float(rate_hz)
        self.dt = 1.0 / self.rate_hz
        if max_speed is None:
            fallback = np.where(
                np.array(robot.joint_types) == "prismatic", DEFAULT_MAX_SPEED[1], DEFAULT_MAX_SPEED[0]
            )
            speed = np.where(np.isfinite(robot.max_speed), robot.max_speed, fallback)
        else:
            speed = _joint_values(max_speed, n, "max_speed")
            if speed.shape != (n,) or not np.all(np.isfinite(speed)) or not np.all(speed > 0):
                raise InvalidParameter(f"max_speed must be {n} finite values > 0, got {max_speed}")
        if max_acceleration is None:
            with np.errstate(over="ignore"):  # a speed limit near the largest double: no bound
                accel = speed / DEFAULT_ACCELERATION_TIME
        else:
            accel = _joint_values(max_acceleration, n, "max_acceleration")
            if accel.shape != (n,) or np.any(np.isnan(accel)) or not np.all(accel > 0):
                raise InvalidParameter(
                    f"max_acceleration must be {n} values > 0 (inf: none), got {max_acceleration}"
                )
        for name, values in (("speed", speed), ("acceleration", accel)):
            slow = values < MIN_RATE
            if np.any(slow):
                joints = [robot.joint_names[i] for i in np.flatnonzero(slow)]
                raise InvalidParameter(
                    f"the {name} limits of {joints} are below {MIN_RATE:g} (rad or m, per s or s^2): "
                    f"a step that small is lost in rounding; give max_{name}="
                )
        self.max_speed = speed
        self.max_speed.setflags(write=False)
        self.max_acceleration = accel
        self.max_acceleration.setflags(write=False)
        wx = np.ascontiguousarray(self.scheme.wx, dtype=float)
        if wx.shape != (6,):
            raise InvalidParameter(f"the scheme's task weights must have shape (6,), got {wx.shape}")
        self.correction_budget = correction_budget
        self.correction_brake_time = correction_brake_time
        self.refine = int(refine)
        self.curvature = bool(curvature)
        self.solve = solve
        self.redundancy = redundancy
        self._frames = frames
        self._kernel = self.scheme.kernel  # type: ignore[attr-defined]
        self._callables = isinstance(self.scheme, Paper) and bool(self.scheme.callables)
        # The buffers of the compiled step, and their named views.
        # The state, the scratch and the parameters in one array (the compiled step's one argument
        # for the three), each a view of its part.
        a = kernel.state_size(n)
        b = a + kernel.scratch_size(n)
        self._floats = np.zeros(b + kernel.params_size(n))
        self._state, self._scratch, self._params = self._floats[:a], self._floats[a:b], self._floats[b:]
        self._iscratch = np.zeros(kernel.int_scratch_size(n), dtype=np.int64)
        pr = kernel.params_views(self._params, n)
        pr.lower[:] = robot.lower
        pr.upper[:] = robot.upper
        pr.max_step[:] = speed * self.dt
        pr.max_change[:] = accel * self.dt * self.dt
        pr.wx[:] = wx
        pr.ones[:] = 1.0
        pr.mask[:] = mask
        self._mask_overridden = False
        revolute = np.array(robot.joint_types) != "prismatic"
        if max_linear_speed is None:
            with np.errstate(over="ignore"):  # (inf: no bound)
                tip_speed = float(robot.reach * speed[revolute].sum() + speed[~revolute].sum())
            max_linear_speed = tip_speed if solve == "bounded" else _SCALED_TIP_SPEEDS[0]
        if max_angular_speed is None:
            max_angular_speed = (
                (float(speed[revolute].sum()) if np.any(revolute) else 1.0)
                if solve == "bounded"
                else _SCALED_TIP_SPEEDS[1]
            )
        self.max_linear_speed = float(max_linear_speed)
        self.max_angular_speed = float(max_angular_speed)
        s = pr.settings
        s[kernel.S_MAX_POS] = max_linear_speed * self.dt
        s[kernel.S_MAX_ROT] = max_angular_speed * self.dt
        s[kernel.S_REFINE] = refine
        s[kernel.S_CURVATURE] = 1.0 if curvature else 0.0
        s[kernel.S_BUDGET] = 0.0 if correction_budget is None else correction_budget
        s[kernel.S_BRAKE] = 0.0 if correction_brake_time is None else 2.0 * self.dt / correction_brake_time
        s[kernel.S_BOUNDED] = 1.0 if solve == "bounded" else 0.0
        s[kernel.S_OBJECTIVE] = NO_OBJECTIVE if redundancy is None else redundancy.kind
        s[kernel.S_GAIN] = 0.0 if redundancy is None else redundancy.gain * self.dt
        s[kernel.S_MARGIN] = getattr(redundancy, "margin", 0.0) or 1.0
        if isinstance(redundancy, Foresight):
            f = redundancy
            s[kernel.S_FORESIGHT : kernel.S_FORESIGHT + 7] = (
                f.turn_weight,
                f.limit_weight,
                f.limit_width,
                f.margin,
                f.slope_gain * self.dt,
                f.distance_cost,
                f.recovery_gain * self.dt,
            )
        s[kernel.S_VELOCITY_FILTER] = min(1.0, self.dt / _VELOCITY_TIME)
        self.recovery_time = recovery_time
        s[kernel.S_STUCK_STEPS] = (
            0.0 if recovery_time is None else max(1.0, round(recovery_time * self.rate_hz))
        )
        self.recoveries = 0
        self._searched: FloatArray | None = None  # the command of the last recovery search
        self._search_wait = 0  # stuck windows to wait after the next search that finds nothing / 2
        self._search_skip = 0  # stuck windows still to skip before searching again for it
        # The search under way: its future, the cycles left before its result is applied, the
        # task's mask it searched with, and the process that started it.
        self._pending: tuple[Future[FloatArray | None], int, FloatArray, int] | None = None
        self._search_cycles = max(1, math.ceil(_SEARCH_DELAY * self.rate_hz - 1e-9))
        s[kernel.S_RATE] = self.rate_hz
        s[kernel.S_TASK_FRAME] = 1.0 if task_frame == "tool" else 0.0
        self._command = np.eye(4)  # the commanded pose of step_twist and the clutch
        self._has_command = False
        self._engaged = True
        self._anchor: tuple[FloatArray, FloatArray] | None = None  # the clutch's (device, command)
        self._reanchor = False
        self._st: kernel.State = kernel.state_views(self._state, n)
        self._q = self._st.q  # (the command, read after every step)
        self._sc: kernel.Scratch = kernel.scratch_views(self._scratch, n)
        self._sc.q_kin[:] = np.nan  # no kinematics kept from a cycle before (see Scratch.q_kin)
        self._pr = pr
        self._ready = False
        # The compiled step's arguments after the command, and the step itself (see _compiled_step).
        self._buffers = (self._floats, self._iscratch, *self._kernel)
        # Their addresses, as the compiled step takes them (the buffers are never replaced).
        self._table = kernel.address_table(frames, self._buffers)
        self._address = int(self._table.ctypes.data)
        self._warm_up()
        self._control_cycle = _compiled_step(self._frames, self._buffers)

    def __setattr__(self, name: str, value: object) -> None:
        object.__setattr__(self, name, value)
        if name in _PLAIN_STATE:
            # Whether a step is plain: ready, the clutch engaged and nothing to re-anchor, the
            # controller's own mask, no distances to set from Python, no search under way. Such a
            # step is the compiled call alone (step, step_into); any other goes through _cycle.
            get = self.__dict__.get
            plain = (
                get("_ready", False)
                and get("_engaged", False)
                and get("_anchor") is None
                and not get("_reanchor", True)
                and not get("_mask_overridden", True)
                and not get("_callables", True)
                and get("_pending") is None
            )
            object.__setattr__(self, "_plain", plain)

    def __reduce_ex__(self, protocol: object) -> NoReturn:
        """A controller is not copied or pickled: build a new one with the same arguments.

        Its named state and scratch are views of its buffers, and those of its scheme; a copy (pickle,
        ``copy.copy``, ``copy.deepcopy``) would hold the views apart from the buffers the compiled step
        writes, and step without moving.
        """
        raise TypeError("a Controller cannot be copied or pickled: build a new one (Controller(robot, ...))")

    @classmethod
    def literal(
        cls, robot: Robot, rate_hz: float = 300.0, max_speed: npt.ArrayLike | None = None
    ) -> Controller:
        """The paper's method as printed: its scheme literally, one solve, uniform scaling, no extras.

        :class:`~robustik.schemes.Paper` with the weights of (23) from the distance alone, the
        limit ramps rising as fast as they fall, and the damping at a limit equal to alpha_0; one
        solve per cycle, scaled uniformly to the speed limits and clipped at the position limits; no
        correction budget or braking, no acceleration limit, no refinement, no redundancy objective.
        A robot without built-in regions gets the ramps alone (``regions=()``).
        """
        from robustik.robots.singularities import has_builtin_regions

        regions = None if has_builtin_regions(robot) else ()
        scheme = Paper(robot, regions, directional_weights=False, ramp_rise=1.0, limit_damping_max=0.02)
        return cls(
            robot,
            scheme,
            rate_hz,
            max_speed,
            correction_budget=None,
            correction_brake_time=None,
            refine=0,
            curvature=False,
            solve="scaled",
            redundancy=None,
        )

    # --- state ------------------------------------------------------------------------------

    def reset(self, q0: npt.ArrayLike) -> None:
        """Start from ``q0`` (within the limits), at rest, with the scheme reset; ``q0`` is the posture.

        Raises:
            InvalidInput: wrong shape, NaN or inf, or outside the joint limits.
        """
        q = self._joint_vector(q0, "q0")
        if np.any(q < self.robot.lower) or np.any(q > self.robot.upper):
            bad = [
                self.robot.joint_names[i]
                for i in np.flatnonzero((q < self.robot.lower) | (q > self.robot.upper))
            ]
            raise InvalidInput(f"q0 is outside the joint limits at {bad}")
        self.scheme.reset(q)
        self._state[:] = 0.0
        self._iscratch[:] = 0  # (FREE: no warm start from before the reset)
        memory = self._st.probe[self.robot.n :]
        memory[PROBE_BEST : PROBE_BEST + 2] = np.inf
        memory[PROBE_NEAR : PROBE_NEAR + 2] = np.nan
        self._st.q[:] = q
        self._st.posture[:] = q
        self._st.anchor[:] = q
        self._sc.out[:] = 0.0
        self._pr.mask[:] = self.task_mask
        self._mask_overridden = False
        self._engaged, self._anchor, self._reanchor = True, None, False
        self._searched, self._search_wait, self._search_skip = None, 0, 0
        self._pending = None
        self._ready = True

    def _joint_vector(self, value: npt.ArrayLike, name: str) -> FloatArray:
        try:
            q = np.array(value, dtype=float).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise InvalidInput(f"{name} must be numeric: {exc}") from None
        n = self.robot.n
        if q.shape != (n,):
            raise InvalidInput(f"{name} must have shape ({n},), got {np.shape(value)}")
        if not np.all(np.isfinite(q)):
            raise InvalidInput(f"{name} contains NaN or inf")
        return q

    @property
    def q(self) -> FloatArray:
        """The current joint command (a copy)."""
        self._require_ready()
        q: FloatArray = self._st.q.copy()
        return q

    def state(self) -> ControllerState:
        """What the controller carries from one cycle to the next (copies)."""
        self._require_ready()
        st = self._st
        has = st.memory[kernel.M_HAS_COMMAND] != 0.0
        return ControllerState(
            q=st.q.copy(),
            dq=st.dq.copy(),
            dq_requested=st.dq_requested.copy(),
            command=st.command.copy() if has else None,
            left_error=bool(st.memory[kernel.M_LEFT_ERROR] != 0.0),
            posture=st.posture.copy(),
            command_velocity=st.velocity.copy(),
            ramps=np.array(self.scheme.ramps, dtype=float),
            solve_states=kernel.solve_states_of(self._iscratch).copy(),
            bend=st.bend[0, : int(self._sc.out[kernel.O_ROWS])].copy() if st.memory[kernel.M_BENDS] else None,
        )

    def _require_ready(self) -> None:
        if not self._ready:
            raise InvalidInput("call reset(q0) before using the controller")

    # --- the step ---------------------------------------------------------------------------

    def step(self, target_pose: npt.ArrayLike, *, mask: npt.ArrayLike | None = None) -> FloatArray:
        """One control cycle towards ``target_pose`` (4, 4); returns the next joint command (a copy).

        Args:
            target_pose: The commanded pose of the controlled frame in the base frame. While the
                clutch is disengaged it is ignored (the last command is held); after the clutch
                has been used, it is the device's pose, applied relative to where it was when the
                clutch engaged (:meth:`clutch`).
            mask: (6,) the task's row weights for this command only (see ``task_mask``); default
                the controller's.

        Raises:
            InvalidInput: a command that is not a finite rigid transform, or a bad mask; the state
                is unchanged.
        """
        T = target_pose
        # The plain step (see __setattr__): a C-contiguous float64 array with 4 columns has strides
        # (32, 8), cheaper to read than its flags; the compiled step refuses another shape.
        plain = self._plain and mask is None
        if plain and type(T) is np.ndarray and T.dtype is _F64 and T.strides == (32, 8):
            flags = self._control_cycle(T, self._address)
            if flags < 0 or flags & STUCK:
                self._settle(T, flags, None)
        else:
            self._cycle(target_pose, mask)
        q: FloatArray = self._q.copy()
        return q

    def step_into(
        self,
        target_pose: npt.ArrayLike,
        out: FloatArray,
        velocity: FloatArray | None = None,
        *,
        mask: npt.ArrayLike | None = None,
    ) -> None:
        """:meth:`step` into buffers the caller owns; allocates no array.

        The joint command goes into ``out`` (n,), and the joint velocity command ``dq / dt`` into
        ``velocity`` (n,) when it is given.

        Raises:
            InvalidInput: as :meth:`step`, or an ``out`` or ``velocity`` that is not a writable
                float64 array of shape (n,).
        """
        n = self.robot.n
        if not (type(out) is np.ndarray and out.dtype is _F64 and out.shape == (n,) and out.flags.writeable):
            raise InvalidInput(f"out must be a writable float64 array of shape ({n},)")
        if velocity is not None and not (
            type(velocity) is np.ndarray
            and velocity.dtype is _F64
            and velocity.shape == (n,)
            and velocity.flags.writeable
        ):
            raise InvalidInput(f"velocity must be a writable float64 array of shape ({n},)")
        T = target_pose
        plain = self._plain and mask is None
        if plain and type(T) is np.ndarray and T.dtype is _F64 and T.strides == (32, 8):
            flags = self._control_cycle(T, self._address)  # the plain step (see step)
            if flags < 0 or flags & STUCK:
                self._settle(T, flags, None)
        else:
            self._cycle(target_pose, mask)
        # (an assignment, not np.copyto or np.multiply: those cost 0.6 us each here)
        out[...] = self._q
        if velocity is not None:
            velocity[...] = self._sc.qd  # dq * rate, from the step

    def _cycle(self, target_pose: npt.ArrayLike, mask: npt.ArrayLike | None) -> None:
        if not self._ready:
            self._require_ready()
        Tt = target_pose
        # A C-contiguous float64 array with 4 columns has strides (32, 8) (cheaper than .flags).
        if not (type(Tt) is np.ndarray and Tt.dtype is _F64 and Tt.strides == (32, 8)):
            Tt = self._coerce(target_pose)
        if not self._engaged or self._anchor is not None or self._reanchor:
            Tt = self._clutched(Tt)
        if mask is not None:
            self._pr.mask[:] = _task_mask(mask, InvalidInput)
            self._mask_overridden = True
        elif self._mask_overridden:
            self._pr.mask[:] = self.task_mask
            self._mask_overridden = False
        if self._callables:
            self.scheme.set_callable_distances(self._st.q)  # type: ignore[attr-defined]
        self._settle(Tt, self._control_cycle(Tt, self._address), mask)

    def _settle(self, Tt: FloatArray, flags: int, mask: npt.ArrayLike | None) -> None:
        """After the compiled step: a rejected command raises, a search finishes or starts."""
        if flags < 0:
            if mask is not None:  # a rejected command changes nothing
                self._pr.mask[:] = self.task_mask
                self._mask_overridden = False
            self._reject(-flags)
        if self._pending is not None:
            self._finish_search()
        elif flags & STUCK:
            self._recover(Tt)

    @property
    def velocity(self) -> FloatArray:
        """(n,) the last joint velocity command, ``dq / dt`` [rad/s or m/s] (a copy)."""
        self._require_ready()
        v: FloatArray = self._st.dq * self.rate_hz
        return v

    # --- other inputs -------------------------------------------------------------------------

    def commanded_pose(self) -> FloatArray:
        """(4, 4) the last commanded pose, or the controlled frame's pose at q before the first command."""
        self._require_ready()
        if self._st.memory[kernel.M_HAS_COMMAND] != 0.0:
            T: FloatArray = self._st.command.copy()
            return T
        T = np.empty((4, 4))
        chain_single(self._frames, self._st.q, T, self.robot._no_j, self.robot._no_a)
        return T

    def step_twist(
        self,
        twist: npt.ArrayLike,
        frame: Literal["tool", "base", "aligned"] = "tool",
        *,
        mask: npt.ArrayLike | None = None,
    ) -> FloatArray:
        """One cycle with the commanded pose moved by a twist held over dt; returns the joint command.

        The twist ``[v; w]`` (6,) [m/s; rad/s] integrates on the *commanded* pose, not the arm's, so
        no integration error accumulates: ``T <- T exp(xi dt)`` in the ``"tool"`` frame (v the tool
        origin's velocity in the tool's axes, w its angular velocity in them); ``T <- exp(xi dt) T``
        in the ``"base"`` frame (a spatial twist: v is the velocity of the point at the base
        origin); ``"aligned"``: v the tool origin's velocity and w its angular velocity, both in the
        base axes (``p <- p + v dt``, ``R <- exp(w dt) R``), as a spacemouse is usually read.
        The first command starts from the controlled frame's pose at q. While the clutch is
        disengaged the twist is ignored.

        Raises:
            InvalidInput: a twist that is not six finite numbers, an unknown frame, a bad mask.
        """
        try:
            xi = np.array(twist, dtype=float).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise InvalidInput(f"the twist must be 6 numbers: {exc}") from None
        if xi.shape != (6,) or not np.all(np.isfinite(xi)):
            raise InvalidInput(f"the twist must be 6 finite numbers, got {twist!r}")
        if frame not in ("tool", "base", "aligned"):
            raise InvalidInput(f"frame must be 'tool', 'base' or 'aligned', got {frame!r}")
        T = self.commanded_pose()
        if self._engaged:
            step = xi * self.dt
            if frame == "tool":
                T = T @ se3_exp(step)
            elif frame == "base":
                T = se3_exp(step) @ T
            else:
                T[:3, :3] = so3_exp(step[3:]) @ T[:3, :3]
                T[:3, 3] += step[:3]
            T = orthonormalized(T)
        engaged, anchor = self._engaged, self._anchor
        self._engaged, self._anchor = True, None  # the twist's pose is the command itself
        try:
            return self.step(T, mask=mask)
        finally:
            self._engaged, self._anchor = engaged, anchor

    def clutch(self, engaged: bool) -> None:
        """Disengage (``False``) or engage (``True``) the master: the operator's re-anchoring.

        While disengaged, :meth:`step` and :meth:`step_twist` hold the last commanded pose (the arm
        settles on it) and their commands are ignored. On engaging, the next :meth:`step` takes the
        device's pose then as its anchor: from there on the command is the held pose moved by the
        device's motion since, its translation in the base frame and its rotation about the
        controlled frame's origin in the base axes (``p = p_held + p_dev - p_dev0``,
        ``R = R_dev R_dev0^T R_held``), so the arm resumes without a jump.
        """
        self._require_ready()
        engaged = bool(engaged)
        if engaged and not self._engaged:
            self._anchor = None
            self._reanchor = True
        self._engaged = engaged

    def _clutched(self, device: FloatArray) -> FloatArray:
        held = self.commanded_pose()
        if not self._engaged:
            return held
        if self._reanchor:
            code = check_command(device)
            if code != 0:
                self._reject(code)
            self._anchor = (device.copy(), held)
            self._reanchor = False
        assert self._anchor is not None
        dev0, held0 = self._anchor
        T = np.eye(4)
        T[:3, :3] = device[:3, :3] @ dev0[:3, :3].T @ held0[:3, :3]
        T[:3, 3] = held0[:3, 3] + device[:3, 3] - dev0[:3, 3]
        return orthonormalized(T)

    def sync(self, q_measured: npt.ArrayLike, *, tolerance: float = SYNC_TOLERANCE) -> None:
        """Re-seed from the arm's measured joints, keeping the scheme's and the step's state.

        The command becomes ``q_measured``; the previous step (the acceleration bound), the
        scheme's ramps, the last command and the foresight's memory are kept, so the next step
        moves from the measured joints by at most one bounded step towards the command. A joint up
        to ``tolerance`` outside its limits is accepted (it is the arm's truth): the next command
        brings it back inside.

        Raises:
            InvalidInput: wrong shape, NaN or inf, or further than ``tolerance`` outside the limits.
        """
        self._require_ready()
        q = self._joint_vector(q_measured, "q_measured")
        if not (_is_real(tolerance) and tolerance >= 0.0 and math.isfinite(tolerance)):
            raise InvalidInput(f"tolerance must be finite and >= 0, got {tolerance!r}")
        out = (q < self.robot.lower - tolerance) | (q > self.robot.upper + tolerance)
        if np.any(out):
            bad = [self.robot.joint_names[i] for i in np.flatnonzero(out)]
            raise InvalidInput(f"q_measured is more than {tolerance} outside the joint limits at {bad}")
        self._st.q[:] = q
        self._st.memory[kernel.M_LEFT_ERROR] = 1.0  # the command may be off: split the correction
        self._st.memory[M_RECOVERING] = 0.0
        self._pending = None  # a search from another configuration
        self._st.memory[kernel.M_JACOBIAN] = 0.0  # the last step's Jacobian is not of this q's step
        self._st.memory[kernel.M_BENDS] = 0.0  # nor its bend

    def hold(self) -> FloatArray:
        """One cycle that brings the arm to rest within the acceleration limits; returns the command.

        Every joint's step shrinks by the same factor, the smallest one that keeps each within its
        acceleration bound (the quickest stop that keeps the motion's direction), then within its step
        interval (the braking bound keeps it inside the limits). The command pose is then the
        controlled frame's pose where the arm stops (:meth:`commanded_pose`).
        """
        self._require_ready()
        self._pending = None  # the command becomes where the arm stops
        st, sc, pr = self._st, self._sc, self._pr
        step_bounds_into(st.q, st.dq, pr.lower, pr.upper, pr.max_step, pr.max_change, sc.lo, sc.hi)
        speed = np.abs(st.dq)
        moving = speed > 0.0
        factor = 1.0
        if np.any(moving):
            # f s_i >= s_i - a_i for every joint: f >= max_i (1 - a_i / s_i)
            factor = float(np.max(np.maximum(speed[moving] - pr.max_change[moving], 0.0) / speed[moving]))
        dq = np.clip(factor * st.dq, sc.lo, sc.hi)
        q = np.clip(st.q + dq, pr.lower, pr.upper)
        dq = q - st.q
        st.q[:] = q
        st.dq[:] = dq
        st.dq_requested[:] = dq
        sc.dq[:] = dq
        sc.out[kernel.O_FLAGS] = HELD
        sc.out[kernel.O_REFINED] = 0.0
        sc.out[kernel.O_CONVERGED] = 0.0
        T = np.empty((4, 4))
        chain_single(self._frames, st.q, T, self.robot._no_j, self.robot._no_a)
        st.command[:] = T
        st.memory[kernel.M_HAS_COMMAND] = 1.0
        st.memory[kernel.M_LEFT_ERROR] = 1.0
        st.memory[kernel.M_JACOBIAN] = 0.0
        st.memory[kernel.M_BENDS] = 0.0
        st.velocity[:] = 0.0
        out: FloatArray = q.copy()
        return out

    def _warm_up(self) -> None:
        """Load the compiled step, the kernels read between cycles and the recovery's IK and worker now.

        The first call of a compiled function in a process loads it from the cache (tens of ms):
        done here, on copies of the buffers, it does not delay the first control cycle or the first
        recovery of a real-time loop.
        """
        if not getattr(control_cycle_at, "signatures", True):  # (a numba dispatcher: its loaded types)
            copies = tuple(np.copy(b) for b in self._buffers)
            frames = np.copy(self._frames)
            table = kernel.address_table(frames, copies)
            control_cycle_at(np.eye(4), int(table.ctypes.data))  # (on copies, which outlive the call)
        # The scheme's distances as the server reads them for every reply (for SingularValues, the
        # kernel that computes the singular values an update left out): loaded now, not in a reply.
        _ = self.scheme.distances
        # And the bounds that hold() computes between cycles (on scratch copies).
        pr, n = self._pr, self.robot.n
        q, lo, hi = np.clip(np.zeros(n), pr.lower, pr.upper), np.empty(n), np.empty(n)
        step_bounds_into(q, np.zeros(n), pr.lower, pr.upper, pr.max_step, pr.max_change, lo, hi)
        if self._frames is self.robot._frames and self.recovery_time is not None:
            from robustik.ik import _ik_single, ik

            if not getattr(_ik_single, "signatures", True):
                q = np.clip(np.zeros(self.robot.n), self.robot.lower, self.robot.upper)
                T = self.robot.fk(q)
                ik(self.robot, T, q0=q, seed=0, max_iter=1)
                _task_error(T, T, np.ones(6), False)  # (the error's compiled stages, and the turns')
                so3_exp(np.zeros(3))
            _searcher().submit(int).result()  # the worker thread, started now rather than by a search

    def _nearest_turn(self, solution: FloatArray, q: FloatArray) -> FloatArray:
        """``solution`` with each revolute joint turned by whole turns to be nearest ``q``, within limits."""
        out: FloatArray = solution.copy()
        revolute = np.array(self.robot.joint_types) != "prismatic"
        turns = np.round((q - solution) / (2.0 * math.pi))
        for k in (turns, turns - 1.0, turns + 1.0):
            shifted = solution + 2.0 * math.pi * k
            ok = revolute & (shifted >= self.robot.lower) & (shifted <= self.robot.upper)
            better = ok & (np.abs(shifted - q) < np.abs(out - q))
            out[better] = shifted[better]
        return out

    def _recover(self, target: FloatArray) -> None:
        """Start a search for configurations that reach the still command ``target``, or come nearer.

        Position-IK solves for the command itself or, for a task with rotations free, for poses of
        the command's family (:meth:`_search_poses`): one for each pose from the current
        configuration, and for the full task (one pose) :data:`_RECOVERY_RESTARTS` more from starts
        drawn around it (normal, a quarter of each joint's range as the deviation, clipped to the
        limits), with fewer iterations each (:data:`_RECOVERY_ITERATIONS`); of the solutions that
        reach the command in the task's rows, the one the joints reach soonest (the largest
        ``|dq_i| / max_speed_i`` is least) wins. When none
        reaches it (a command out of reach, or one the restarts missed), the configuration of least
        weighted task error found wins if its squared error is at most :data:`_RECOVERY_GAIN` of
        the current one: the arm leaves a local minimum of the error for a much lower one. The
        search runs in a worker thread; :meth:`_finish_search` applies its result
        :data:`_SEARCH_DELAY` later. Searches for the same command back off: after one that moved
        nothing, the next waits one stuck window, then 2, 4, ... up to :data:`_SEARCH_WAIT_MAX` (a
        held command out of reach would otherwise cost one every window).
        """
        mask = self._pr.mask.copy()
        tool = self.task_frame == "tool"
        if self._searched is not None and _same_command(self._searched, target, mask, tool):
            if self._search_skip > 0:
                self._search_skip -= 1
                return
        else:
            self._search_wait = 0
        q = self._st.q.copy()
        poses = self._search_poses(target, q, mask, tool)
        if not poses:
            return
        seed = (_RECOVERY_ATTEMPTS + _RECOVERY_RESTARTS) * self.recoveries
        self.recoveries += 1
        self._searched = target.copy()
        weights = mask * self._pr.wx
        future = _searcher().submit(self._search, target.copy(), q, poses, mask, weights, tool, seed)
        self._pending = (future, self._search_cycles, mask, os.getpid())

    def _finish_search(self) -> None:
        """Count down the search under way; at its cycle, move to what it found (waiting if need be)."""
        if self._pending is None:
            return
        future, left, mask, pid = self._pending
        if left > 1:
            self._pending = (future, left - 1, mask, pid)
            return
        self._pending = None
        best = None
        if pid == os.getpid():  # (a search of the process this one was forked from never ends here)
            try:
                best = future.result()
            except RobustikError:  # a pose the IK refuses: the search found nothing, the loop goes on
                best = None
        st = self._st
        tool = self.task_frame == "tool"
        same = (
            self._searched is not None
            and np.array_equal(mask, self._pr.mask)
            and _same_command(self._searched, st.command, mask, tool)
        )
        if best is not None and same and st.memory[M_RECOVERING] == 0.0:
            st.recovery[:] = best
            st.memory[M_RECOVERING] = 1.0
            self._search_wait = self._search_skip = 0
        else:
            self._search_wait = min(max(1, 2 * self._search_wait), _SEARCH_WAIT_MAX)
            self._search_skip = self._search_wait

    def _search(
        self,
        target: FloatArray,
        q: FloatArray,
        poses: list[FloatArray],
        mask: FloatArray,
        wk: FloatArray,
        tool: bool,
        seed: int,
    ) -> FloatArray | None:
        """The recovery's search (:meth:`_recover`) on inputs of its own; where to go, or None.

        ``wk`` (6,) the task's row weights (mask times the task weights). Runs in the worker
        thread: besides its arguments it reads only ``robot`` and the speed limits, which do not
        change.
        """
        from robustik.ik import ik

        secondary: Literal["q0", "none"] = "q0" if self.robot.n > 6 else "none"  # near q on the self-motion
        best, soonest = None, math.inf
        nearer, least = None, math.inf
        attempts = [(pose, q, _RECOVERY_ITERATIONS[0]) for pose in poses]
        if len(poses) == 1:  # drawn starts for the full task only: a task with rows free solves for
            # six poses of the command's family already, and the starts changed none of its recoveries
            lower, upper = self.robot.lower, self.robot.upper
            spread = np.where(np.isfinite(upper - lower), 0.25 * (upper - lower), 0.5 * math.pi)
            draw = np.random.default_rng(seed)
            for _ in range(_RECOVERY_RESTARTS):
                start = np.clip(q + spread * draw.standard_normal(q.shape[0]), lower, upper)
                attempts.append((poses[0], start, _RECOVERY_ITERATIONS[1]))
        for attempt, (pose, start, iterations) in enumerate(attempts):
            result = ik(
                self.robot, pose, q0=start, seed=seed + attempt, max_iter=iterations, secondary=secondary
            )
            candidate = self._nearest_turn(result.q, q)
            e = _task_error(self.robot.fk(candidate), target, mask, tool)
            if np.linalg.norm(e[:3]) <= _REACHED[0] and np.linalg.norm(e[3:]) <= _REACHED[1]:
                time = float(np.max(np.abs(candidate - q) / self.max_speed))
                if time < soonest:
                    best, soonest = candidate, time
            elif best is None:
                cost = float(np.sum((wk * e) ** 2))
                if cost < least:
                    nearer, least = candidate, cost
        if best is None and nearer is not None:
            now = float(np.sum((wk * _task_error(self.robot.fk(q), target, mask, tool)) ** 2))
            if least <= _RECOVERY_GAIN * now:
                best = nearer
        if best is not None and np.max(np.abs(best - q)) > 1e-3:
            return best
        return None

    def _search_poses(
        self, target: FloatArray, q: FloatArray, mask: FloatArray, tool: bool
    ) -> list[FloatArray]:
        """The full poses the recovery's IK solves for (none: no search).

        The full task: the command itself. One rotation axis free (:data:`_RECOVERY_ATTEMPTS` poses):
        the command turned about that axis (in the task's frame) by the turn nearest the arm's own,
        then by equal steps round the circle. The rotation free: the command's position with the
        arm's orientation, then with that orientation turned at random (seeded). A task with a
        position row free, two rotation rows free, or of another link than the chain's tip (the IK
        solves for the tip) gets no search.
        """
        if self._frames is not self.robot._frames or not np.all(mask[:3] > 0.0):
            return []
        free = [i for i in range(3) if not mask[3 + i] > 0.0]
        count = _RECOVERY_ATTEMPTS
        if not free:
            return [target]
        R = self.robot.fk(q)[:3, :3]
        Rs = target[:3, :3]
        poses = []
        if len(free) == 1:
            a = free[0]
            b, c = (a + 1) % 3, (a + 2) % 3
            M = Rs.T @ R if tool else R @ Rs.T  # a turn about axis a, for a pose of the family
            nearest = math.atan2(M[c, b] - M[b, c], M[b, b] + M[c, c])
            for j in range(count):
                turn = np.zeros(3)
                turn[a] = nearest + 2.0 * math.pi * j / count
                pose = target.copy()
                pose[:3, :3] = Rs @ so3_exp(turn) if tool else so3_exp(turn) @ Rs
                poses.append(pose)
            return poses
        if len(free) == 3:
            rng = np.random.default_rng(self.recoveries)
            for j in range(count):
                pose = target.copy()
                if j == 0:
                    pose[:3, :3] = R
                else:
                    axis = rng.normal(size=3)
                    pose[:3, :3] = R @ so3_exp(rng.uniform(0.0, math.pi) * axis / np.linalg.norm(axis))
                poses.append(pose)
            return poses
        return []

    def _coerce(self, target: npt.ArrayLike) -> FloatArray:
        try:
            Tt = np.ascontiguousarray(target, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InvalidInput(f"the command is not a numeric (4, 4) array: {exc}") from None
        if Tt.shape != (4, 4):
            raise InvalidInput(f"the command must have shape (4, 4), got {Tt.shape}")
        return Tt

    def _reject(self, code: int) -> None:
        if code == NONFINITE_STATE:  # pragma: no cover - the state is checked on every commit
            raise InvalidInput("the controller state is not finite")
        raise InvalidInput(MESSAGES.get(code, f"the command was rejected (code {code})"))

    # --- the record -------------------------------------------------------------------------

    @property
    def last(self) -> StepRecord:
        """A record of the last step (copies)."""
        self._require_ready()
        s = self.scheme
        sc, st = self._sc, self._st
        e = sc.e
        flags = self.flags
        return StepRecord(
            q=st.q.copy(),
            dq=st.dq.copy(),
            dq_requested=st.dq_requested.copy(),
            dx=sc.dx.copy(),
            error=e.copy(),
            pos_error=float(np.linalg.norm(e[:3])),
            rot_error=float(np.linalg.norm(e[3:])),
            damping=float(sc.out[kernel.O_DAMPING]),
            joint_weights=np.array(s.joint_weights, dtype=float),
            distances=np.array(s.distances, dtype=float),
            region_damping=np.array(s.region_damping, dtype=float),
            ramps=np.array(s.ramps, dtype=float),
            step_bounds=self.step_bounds,
            speed_limited=bool(flags & SPEED_LIMITED),
            accel_limited=bool(flags & ACCEL_LIMITED),
            limit_clamped=bool(flags & LIMIT_CLAMPED),
            task_bounded=bool(flags & TASK_BOUNDED),
            refined=int(sc.out[kernel.O_REFINED]),
            converged=bool(sc.out[kernel.O_CONVERGED] != 0.0),
            task_mask=self._pr.mask.copy(),
            task_error=sc.et.copy(),
        )

    @property
    def step_bounds(self) -> FloatArray:
        """(2, n) each joint's interval for the last step (the speed limits for the literal method)."""
        if self.solve == "bounded":
            return np.stack([self._sc.lo, self._sc.hi])
        step = self._pr.max_step
        return np.stack([-step, step])

    @property
    def damping(self) -> float:
        """The damping used by the last step (cheap: no record is built)."""
        return float(self._sc.out[kernel.O_DAMPING])

    @property
    def flags(self) -> int:
        """The last step's flags: SPEED_LIMITED, ACCEL_LIMITED, LIMIT_CLAMPED, TASK_BOUNDED, HELD, ..."""
        return int(self._sc.out[kernel.O_FLAGS])
