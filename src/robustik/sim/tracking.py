r"""The held-out tracking evaluation: exact paths and the hard run, for any streaming controller.

Two kinds of case, both built from the robot alone with a fixed seed:

``exact``
    The forward kinematics of a smooth joint path inside the limits whose fastest joint reaches
    ``speed_fraction`` (60 %) of its speed limit: a pose path the arm can follow exactly. It starts
    at rest: the path's time runs through a smooth warp over the first ``warp_time`` seconds
    (:func:`time_warp`), so no controller needs an infinite acceleration at the first step.
``hard``
    From a start configuration: a radial move of the tip out to 1.5 times its distance from the
    base origin and back over 6 s (unreachable on the way for most arms), then a 2.5 rad twist of
    the tool about its own z axis over 1 s, then a 2 s hold. The figure of merit is the error at the
    end of the hold, where the final pose is reachable (``robustik.ik`` with restarts solves it).

Both can be run as another task than the full pose (:data:`TASKS`, :func:`task_case`): ``position``,
the position alone, each path's commands given one random orientation that the task ignores; and
``axis``, the position and the tool's z axis with the roll about it free, each path's commands rolled
by one random angle. The rotation figures are then the angle between the z axes (``axis``) or not
scored (``position``).

A controller enters through the :class:`Tracker` protocol (``reset(q0)``, ``step(T) -> q``), so
the library's :class:`~robustik.Controller` and any peer (pink, mink, ...) run the same commands and
are scored by the same code, :func:`summarise`, from the joint commands they return: the
after-step pose error against each step's command (by this library's forward kinematics), the
joint-limit, speed and acceleration violations, the peak joint acceleration and the step times.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np
import numpy.typing as npt

from robustik.errors import InvalidParameter
from robustik.model import Robot
from robustik.spatial import FloatArray, pose_error, so3_exp

__all__ = [
    "DEFAULT_ACCELERATION_TIME",
    "REVERSAL_SPEED",
    "TASKS",
    "CaseRun",
    "Summary",
    "Tracker",
    "TrackingCase",
    "default_acceleration_limits",
    "default_speed_limits",
    "exact_paths",
    "hard_run",
    "run_case",
    "speed_reversals",
    "summarise",
    "task_case",
    "time_warp",
]

Task = Literal["pose", "position", "axis"]
TASKS: dict[str, tuple[tuple[float, ...], Literal["base", "tool"]]] = {
    "pose": ((1.0, 1.0, 1.0, 1.0, 1.0, 1.0), "base"),
    "position": ((1.0, 1.0, 1.0, 0.0, 0.0, 0.0), "base"),
    "axis": ((1.0, 1.0, 1.0, 1.0, 1.0, 0.0), "tool"),
}
"""The task kinds of the evaluation: the controller's ``task_mask`` and ``task_frame`` for each."""

DEFAULT_ACCELERATION_TIME = 0.1
"""[s] The evaluation's acceleration limit of a joint is its speed limit over this time (a joint
reaches full speed from rest in 0.1 s); URDF models give no acceleration limits."""

_CONTINUOUS_SPAN = math.pi  # half-width [rad] of an exact path's range for a joint without limits
_MARGIN = 0.05  # an exact path keeps this fraction of each joint's range (at least 0.05 rad) clear
_LIMIT_TOL = 1e-9  # [rad or m] a joint beyond its limit by more than this violates it
_RATE_TOL = 1e-6  # relative: a speed or acceleration above its limit by more than this violates it


@dataclass(frozen=True, eq=False)
class TrackingCase:
    """One case of the evaluation: commands at the control rate and the start configuration.

    Attributes:
        name: ``exact-1`` ... ``exact-5``, or ``hard``.
        kind: ``"exact"`` or ``"hard"``.
        targets: (N, 4, 4) the commanded tip poses, one per control step (the start pose not
            included: it is ``robot.fk(q0)``).
        q0: (n,) the start configuration, at rest.
        rate_hz: Control rate [Hz].
        q_reference: (N, n) the joint path whose FK are the targets (exact paths), else ``None``.
        hold_start: The first step of the final hold (hard run), else ``None``.
    """

    name: str
    kind: Literal["exact", "hard"]
    targets: FloatArray = field(repr=False)
    q0: FloatArray = field(repr=False)
    rate_hz: float
    q_reference: FloatArray | None = field(default=None, repr=False)
    hold_start: int | None = None

    @property
    def steps(self) -> int:
        """Number of commands N."""
        return int(self.targets.shape[0])

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return 1.0 / self.rate_hz


def default_speed_limits(robot: Robot) -> FloatArray:
    """(n,) the robot's speed limits, with the controller's fallback where the model gives none."""
    from robustik.controller import DEFAULT_MAX_SPEED

    prismatic = np.array(robot.joint_types) == "prismatic"
    fallback = np.where(prismatic, DEFAULT_MAX_SPEED[1], DEFAULT_MAX_SPEED[0])
    return np.where(np.isfinite(robot.max_speed), robot.max_speed, fallback)


def default_acceleration_limits(robot: Robot) -> FloatArray:
    """(n,) the evaluation's acceleration limits: speed limit / :data:`DEFAULT_ACCELERATION_TIME`."""
    return default_speed_limits(robot) / DEFAULT_ACCELERATION_TIME


def time_warp(t: FloatArray, warp_time: float) -> FloatArray:
    r"""The path time of a start from rest: :math:`\tau' = s(t / T_w)` up to :math:`T_w`, then 1.

    :math:`s(x) = 3x^2 - 2x^3` is the smoothstep.
    :math:`\tau`, :math:`\tau'` and :math:`\tau''` are continuous, :math:`\tau'(0) = \tau''(0) = 0`:
    the commanded speed and acceleration both start at 0. After the warp,
    :math:`\tau = t - T_w / 2`.

    Args:
        t: Times [s], >= 0.
        warp_time: T_w [s], > 0.

    Returns:
        tau, the same shape as ``t``.
    """
    x = np.clip(t / warp_time, 0.0, 1.0)
    inside = warp_time * (x**3 - 0.5 * x**4)
    return np.where(t < warp_time, inside, t - 0.5 * warp_time)


def _finite_interval(robot: Robot, rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
    """Each joint's usable interval: its limits less a margin; a window of +-pi where it has none."""
    lo = np.array(robot.lower, dtype=float)
    hi = np.array(robot.upper, dtype=float)
    centre = rng.uniform(-math.pi, math.pi, robot.n)
    free = ~(np.isfinite(lo) & np.isfinite(hi))
    lo = np.where(free, centre - _CONTINUOUS_SPAN, lo)
    hi = np.where(free, centre + _CONTINUOUS_SPAN, hi)
    margin = np.maximum(_MARGIN * (hi - lo), 0.05)
    return lo + margin, hi - margin


def _joint_path(
    tau: FloatArray,
    c: float,
    centre: FloatArray,
    amplitude: FloatArray,
    freqs: FloatArray,
    phases: FloatArray,
    weights: FloatArray,
) -> FloatArray:
    """(T, n) the joint path at time scale c; |deviation| < amplitude (each joint's weights sum to 1)."""
    arg = 2.0 * math.pi * freqs[:, None, :] * (c * tau)[None, :, None] + phases[:, None, :]
    return np.asarray(centre + amplitude * np.sum(weights[:, None, :] * np.sin(arg), axis=0))


def exact_paths(
    robot: Robot,
    count: int = 5,
    *,
    seed: int = 0,
    seconds: float = 10.0,
    rate_hz: float = 300.0,
    speed_fraction: float = 0.6,
    warp_time: float = 0.5,
    max_speed: npt.ArrayLike | None = None,
) -> list[TrackingCase]:
    """Exact paths: FK of smooth joint paths inside the limits, the fastest joint at a fraction of its limit.

    Each joint moves by a sum of three sinusoids (frequencies 0.05-0.25 Hz before time scaling,
    random phases) around a random centre, over +-30-50 % of the half-width of its usable range
    (the limits less 5 %, or +-pi for a joint without limits). The path's time, warped at the start
    (:func:`time_warp`), is scaled so that the largest ratio of a joint's speed (per control step) to
    its limit over the path is ``speed_fraction``.

    Args:
        robot: The arm.
        count: Number of paths.
        seed: Seed of the paths (the same seed gives the same paths).
        seconds: Duration of each path [s].
        rate_hz: Control rate [Hz].
        speed_fraction: The fastest joint's peak speed as a fraction of its limit, in (0, 1].
        warp_time: Duration of the start from rest [s], > 0.
        max_speed: (n,) speed limits; default the robot's (with the controller's fallback).

    Returns:
        ``count`` cases ``exact-1`` ... of ``seconds * rate_hz`` steps each.

    Raises:
        InvalidParameter: a count, duration, rate, fraction or warp out of its domain.
    """
    if count < 1 or not (seconds > 0 and rate_hz > 0 and warp_time > 0 and 0 < speed_fraction <= 1):
        raise InvalidParameter("count >= 1, seconds, rate_hz, warp_time > 0 and speed_fraction in (0, 1]")
    speed = default_speed_limits(robot) if max_speed is None else np.broadcast_to(max_speed, (robot.n,))
    rng = np.random.default_rng(seed)
    steps = round(seconds * rate_hz)
    t = np.arange(steps + 1) / rate_hz  # t = 0 is the start configuration
    tau = time_warp(t, warp_time)
    cases = []
    for k in range(count):
        lo, hi = _finite_interval(robot, rng)
        freqs = rng.uniform(0.05, 0.25, (3, robot.n))
        phases = rng.uniform(0.0, 2.0 * math.pi, (3, robot.n))
        weights = rng.uniform(0.3, 1.0, (3, robot.n))
        weights /= weights.sum(axis=0)
        amplitude = rng.uniform(0.3, 0.5, robot.n) * 0.5 * (hi - lo)
        centre = rng.uniform(lo + amplitude, hi - amplitude)

        def path(
            c: float, args: tuple[FloatArray, ...] = (centre, amplitude, freqs, phases, weights)
        ) -> FloatArray:
            return _joint_path(tau, c, *args)

        def fastest(c: float) -> float:
            """The largest ratio of a joint's speed (per control step) to its limit, at scale c."""
            return float(np.max(np.abs(np.diff(path(c), axis=0)) * rate_hz / speed))

        # The ratio grows with the time scale (faster, and over a longer span of the sinusoids):
        # bisection on log c.
        lo_c, hi_c = 1e-3, 1.0
        while fastest(hi_c) < speed_fraction:
            lo_c, hi_c = hi_c, 2.0 * hi_c
        for _ in range(60):
            c = math.sqrt(lo_c * hi_c)
            lo_c, hi_c = (c, hi_c) if fastest(c) < speed_fraction else (lo_c, c)
        c = lo_c
        q = path(c)
        cases.append(
            TrackingCase(
                name=f"exact-{k + 1}",
                kind="exact",
                targets=robot.fk(q[1:]),
                q0=q[0].copy(),
                rate_hz=rate_hz,
                q_reference=q[1:].copy(),
            )
        )
    return cases


def task_case(case: TrackingCase, task: Task, seed: int = 0) -> TrackingCase:
    """``case`` as commands of another task (see the module docstring); ``pose`` returns it as it is.

    ``position``: every command gets one random orientation (seeded); ``axis``: every command is
    rolled about its own z axis by one random angle in (-pi, pi]. Either way the task's part of
    each command is unchanged, so a path the arm follows exactly stays one.
    """
    if task not in TASKS:
        raise InvalidParameter(f"unknown task {task!r}; tasks: {sorted(TASKS)}")
    if task == "pose":
        return case
    rng = np.random.default_rng([seed, _name_seed(case.name)])
    targets = case.targets.copy()
    if task == "position":
        axis = rng.normal(size=3)
        R = so3_exp(rng.uniform(0.0, math.pi) * axis / np.linalg.norm(axis))
        targets[:, :3, :3] = R
    else:
        roll = so3_exp([0.0, 0.0, rng.uniform(-math.pi, math.pi)])
        targets[:, :3, :3] = targets[:, :3, :3] @ roll
    return TrackingCase(
        f"{case.name}-{task}", case.kind, targets, case.q0, case.rate_hz, case.q_reference, case.hold_start
    )


def _name_seed(text: str) -> int:
    """A stable seed from a name (Python's own hash of a str changes from run to run)."""
    import zlib

    return zlib.crc32(text.encode())


def _smooth(count: int) -> FloatArray:
    """(count,) the minimum-jerk profile at 1/count ... 1."""
    s = (np.arange(count) + 1.0) / count
    return np.asarray(s * s * s * (10.0 - 15.0 * s + 6.0 * s * s), dtype=np.float64)


def hard_run(
    robot: Robot,
    q0: npt.ArrayLike,
    *,
    rate_hz: float = 300.0,
    stretch: float = 1.5,
    radial_time: float = 6.0,
    twist: float = 2.5,
    twist_time: float = 1.0,
    hold_time: float = 2.0,
) -> TrackingCase:
    """The hard run: out to ``stretch`` times the tip's distance and back, a tool twist, a hold.

    The radial move scales the tip's position (from the base origin) by ``1 + (stretch - 1)
    sin^2(pi t / radial_time)`` at constant orientation; the twist turns the tool by ``twist`` about
    the roll axis of the wrist (the last joint's axis, expressed in the tool frame at ``q0``: the
    tool's z axis for most arms), with a minimum-jerk profile; the hold repeats the final pose.

    Args:
        robot: The arm.
        q0: (n,) start configuration (at rest).
        rate_hz: Control rate [Hz].
        stretch: The farthest tip distance relative to the start's, > 1.
        radial_time: Duration of the move out and back [s].
        twist: The tool twist [rad].
        twist_time: Its duration [s].
        hold_time: Duration of the final hold [s].

    Returns:
        The case ``hard`` (``hold_start`` marks the hold).
    """
    q0a = np.array(q0, dtype=float)
    T0, J0 = robot.fk_jacobian(q0a)
    roll = T0[:3, :3].T @ J0[3:, -1]  # the last joint's unit axis in the tool frame
    n_radial = round(radial_time * rate_hz)
    n_twist = round(twist_time * rate_hz)
    n_hold = round(hold_time * rate_hz)
    t = (np.arange(n_radial) + 1.0) / rate_hz
    factor = 1.0 + (stretch - 1.0) * np.sin(math.pi * t / radial_time) ** 2
    radial = np.repeat(T0[None], n_radial, axis=0)
    radial[:, :3, 3] = factor[:, None] * T0[:3, 3]
    turn = np.repeat(T0[None], n_twist, axis=0)
    for k, s in enumerate(_smooth(n_twist)):
        turn[k, :3, :3] = T0[:3, :3] @ so3_exp(twist * s * roll)
    hold = np.repeat(turn[-1:], n_hold, axis=0)
    return TrackingCase(
        name="hard",
        kind="hard",
        targets=np.concatenate([radial, turn, hold]),
        q0=q0a,
        rate_hz=rate_hz,
        hold_start=n_radial + n_twist,
    )


class Tracker(Protocol):
    """A streaming controller under test: one joint command per commanded pose."""

    def reset(self, q0: FloatArray) -> None:
        """Start at rest from ``q0``."""
        ...

    def step(self, target: FloatArray) -> FloatArray:
        """One control cycle towards the (4, 4) ``target``; the (n,) joint command, in the robot's order."""
        ...


@dataclass(frozen=True, eq=False)
class CaseRun:
    """The joint commands a tracker returned for one case, and the time each step took.

    Attributes:
        case: The case.
        q: (N, n) the joint command after each step.
        step_ns: (N,) wall time of each step [ns].
        failures: Steps the tracker reported as failed (a peer's solver giving no solution; the
            tracker then holds).
    """

    case: TrackingCase
    q: FloatArray = field(repr=False)
    step_ns: npt.NDArray[np.int64] = field(repr=False)
    failures: int = 0


def run_case(tracker: Tracker, case: TrackingCase) -> CaseRun:
    """Reset the tracker to the case's start and stream every command into it.

    A tracker with a ``failures`` attribute (a count it keeps) has the count of this run recorded.
    """
    N = case.steps
    n = case.q0.shape[0]
    q = np.empty((N, n))
    step_ns = np.empty(N, dtype=np.int64)
    tracker.reset(case.q0.copy())
    before = int(getattr(tracker, "failures", 0))
    clock = time.perf_counter_ns
    step = tracker.step
    targets = case.targets
    for i in range(N):
        t0 = clock()
        qi = step(targets[i])
        step_ns[i] = clock() - t0
        q[i] = qi
    failures = int(getattr(tracker, "failures", 0)) - before
    return CaseRun(case=case, q=q, step_ns=step_ns, failures=failures)


@dataclass(frozen=True)
class Summary:
    """The figures of one tracker on a set of cases (all of one arm).

    Errors are after each step, against that step's command; counts are of steps in which at
    least one joint violates. NaN in a joint command counts as a violation of every kind.

    Attributes:
        pos_worst: Largest position error [m].
        pos_median: Median position error over every step of every case [m].
        rot_worst: Largest rotation error [rad].
        rot_median: Median rotation error [rad].
        limit_violations: Steps with a joint beyond its limit (by more than 1e-9).
        speed_violations: Steps with a joint faster than its speed limit.
        accel_violations: Steps with a joint accelerating beyond its acceleration limit.
        peak_acceleration: Largest |joint acceleration| [rad/s^2 or m/s^2] (from rest at the start).
        peak_acceleration_ratio: Largest ratio of a joint's acceleration to its limit.
        step_p50: Median step time [us].
        step_p99: 99th percentile step time [us].
        end_pos: Position error at the last step of the last case [m].
        end_rot: Rotation error at the last step of the last case [rad].
        reversals: Joint speed reversals (:func:`speed_reversals`), summed over the runs.
        failures: Steps the tracker reported as failed.
        nonfinite: Steps with NaN or inf in the joint command.
        steps: Steps in all.
    """

    pos_worst: float
    pos_median: float
    rot_worst: float
    rot_median: float
    limit_violations: int
    speed_violations: int
    accel_violations: int
    peak_acceleration: float
    peak_acceleration_ratio: float
    step_p50: float
    step_p99: float
    end_pos: float
    end_rot: float
    reversals: int
    failures: int
    nonfinite: int
    steps: int


def _wrapped_steps(robot: Robot, q0: FloatArray, q: FloatArray) -> FloatArray:
    """(N, n) joint steps from the start at rest; continuous joints' steps wrapped to (-pi, pi]."""
    dq = np.diff(np.concatenate([q0[None], q]), axis=0)
    free = ~(np.isfinite(robot.lower) & np.isfinite(robot.upper))
    if np.any(free):
        dq[:, free] = (dq[:, free] + math.pi) % (2.0 * math.pi) - math.pi
    return dq


def _hold_nonfinite(q: FloatArray, finite: npt.NDArray[np.bool_], q0: FloatArray) -> FloatArray:
    """``q`` with each row that is not finite replaced by the last finite one (``q0`` before any)."""
    if np.all(finite):
        return q
    last = np.maximum.accumulate(np.where(finite, np.arange(len(q)), -1))
    held = np.concatenate([q0[None], q])[last + 1]
    return np.asarray(held)


REVERSAL_SPEED = 0.2
"""The fraction of a joint's speed limit above which a step counts as fast for :func:`speed_reversals`."""


def speed_reversals(speeds: npt.ArrayLike, limits: npt.ArrayLike) -> int:
    """How often a joint moved fast one way and then fast the other, summed over the joints.

    A step is fast for a joint when its speed exceeds :data:`REVERSAL_SPEED` times the joint's
    limit; a reversal is a fast step whose sign differs from the joint's previous fast step (slow
    steps between them do not count). A smooth command reverses a joint where its own motion does;
    a tracker that overshoots back and forth (at an unreachable command, for instance) adds a
    reversal at every swing.

    Args:
        speeds: (N, n) signed joint speeds [rad/s or m/s], one row per step.
        limits: (n,) the speed limits.

    Returns:
        The count.
    """
    v = np.asarray(speeds, dtype=float)
    fast = np.abs(v) > REVERSAL_SPEED * np.asarray(limits, dtype=float)
    count = 0
    for j in range(v.shape[1]):
        signs = np.sign(v[fast[:, j], j])
        count += int(np.count_nonzero(signs[1:] != signs[:-1]))
    return count


def summarise(
    robot: Robot,
    runs: Sequence[CaseRun],
    max_speed: npt.ArrayLike | None = None,
    max_acceleration: npt.ArrayLike | None = None,
    task: Task = "pose",
) -> Summary:
    """Score a tracker's runs (one arm) by the joint commands it returned.

    Args:
        robot: The arm (its FK scores every tracker alike).
        runs: The runs, one per case.
        max_speed: (n,) speed limits; default the robot's (:func:`default_speed_limits`).
        max_acceleration: (n,) acceleration limits; default :func:`default_acceleration_limits`.
        task: The task the commands were for: ``axis`` scores the rotation as the angle between
            the commanded and the reached z axes, ``position`` scores no rotation (0).

    Returns:
        The :class:`Summary`.
    """
    if not runs:
        raise InvalidParameter("no runs to summarise")
    speed = default_speed_limits(robot) if max_speed is None else np.broadcast_to(max_speed, (robot.n,))
    accel = (
        default_acceleration_limits(robot)
        if max_acceleration is None
        else np.broadcast_to(max_acceleration, (robot.n,))
    )
    pos, rot, times = [], [], []
    limit = over_speed = over_accel = failures = nonfinite = steps = reversals = 0
    peak = peak_ratio = 0.0
    for run in runs:
        dt = run.case.dt
        q = run.q
        finite = np.all(np.isfinite(q), axis=1)
        nonfinite += int(np.count_nonzero(~finite))
        qf = _hold_nonfinite(q, finite, run.case.q0)
        reached = robot.fk(qf)
        err = pose_error(run.case.targets, reached)
        p = np.linalg.norm(err[:, :3], axis=1)
        if task == "axis":
            cosine = np.einsum("ij,ij->i", run.case.targets[:, :3, 2], reached[:, :3, 2])
            r = np.arccos(np.clip(cosine, -1.0, 1.0))
        elif task == "position":
            r = np.zeros_like(p)
        else:
            r = np.linalg.norm(err[:, 3:], axis=1)
        pos.append(np.where(finite, p, np.inf))
        rot.append(np.where(finite, r, np.inf))
        outside = np.any((q < robot.lower - _LIMIT_TOL) | (q > robot.upper + _LIMIT_TOL), axis=1)
        limit += int(np.count_nonzero(outside | ~finite))
        dq = _wrapped_steps(robot, run.case.q0, qf)
        v = np.abs(dq) / dt
        over_speed += int(np.count_nonzero(np.any(v > speed * (1.0 + _RATE_TOL), axis=1) | ~finite))
        a = np.abs(np.diff(np.concatenate([np.zeros((1, robot.n)), dq]), axis=0)) / (dt * dt)
        over_accel += int(np.count_nonzero(np.any(a > accel * (1.0 + _RATE_TOL), axis=1) | ~finite))
        reversals += speed_reversals(dq / dt, speed)
        peak = max(peak, float(np.max(a)))
        peak_ratio = max(peak_ratio, float(np.max(a / accel)))
        times.append(run.step_ns)
        failures += run.failures
        steps += run.case.steps
    all_pos = np.concatenate(pos)
    all_rot = np.concatenate(rot)
    ns = np.concatenate(times) / 1e3
    return Summary(
        pos_worst=float(np.max(all_pos)),
        pos_median=float(np.median(all_pos)),
        rot_worst=float(np.max(all_rot)),
        rot_median=float(np.median(all_rot)),
        limit_violations=limit,
        speed_violations=over_speed,
        accel_violations=over_accel,
        peak_acceleration=peak,
        peak_acceleration_ratio=peak_ratio,
        step_p50=float(np.percentile(ns, 50)),
        step_p99=float(np.percentile(ns, 99)),
        end_pos=float(pos[-1][-1]),
        end_rot=float(rot[-1][-1]),
        reversals=reversals,
        failures=failures,
        nonfinite=nonfinite,
        steps=steps,
    )
