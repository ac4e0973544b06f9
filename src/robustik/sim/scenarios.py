r"""Scripted master commands: the situations of the paper's section 7, built from the robot's workspace.

A :class:`Scenario` is a sequence of commanded tip poses at the controller's rate (a master arm
moved by a person, as in the paper's telemanipulator), a start configuration, and per-step labels:
whether each command is reachable, whether it lies away from every singularity and limit region
(where the paper promises an exact solution), the named phases of the script and, for the limit
scenario, the limited joint and the steps in which the command asks it to leave its limit.

Every scenario is built from the robot itself (:class:`~robustik.sim.workspace.Workspace`), so the
same builders serve the built-in robots and a robot loaded from URDF:

``track``
    FK of a slow joint-space wiggle around the nominal configuration, away from every singularity
    and limit: the exact-tracking case.
``wrist``
    A straight line at constant orientation past the wrist singularity, missing it by 2.5 degrees
    of orientation: the exact solution must swing the two wrist rolls by about 180 degrees within a
    fraction of a second (the classic wrist flip).
``elbow``
    A straight reach from a bent arm out to 2 degrees short of the stretched arm (the elbow
    singularity, at the workspace boundary) and back.
``unreachable``
    The command leaves the workspace to 1.3 reach from the base, is held there, and comes back to
    the start pose.
``limit``
    FK of a joint path that drives one joint 15 degrees beyond its limit, holds, and reverses.
``wander``
    A long, smooth, random (seeded) master motion around the wrist-singular pose that wanders in and
    out of reach and near the singularities.

Commands are FK of smooth joint paths where exactness matters (``track``, ``limit``), smooth
Cartesian paths otherwise (position interpolated linearly, rotation along the geodesic with
:func:`~robustik.spatial.so3_log` / :func:`~robustik.spatial.so3_exp`), all timed with minimum-jerk
profiles.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from robustik.errors import InvalidParameter
from robustik.model import Robot
from robustik.sim.workspace import BoolArray, Workspace
from robustik.spatial import FloatArray, so3_exp, so3_log

__all__ = [
    "SCENARIOS",
    "Phase",
    "Scenario",
    "build_scenario",
    "build_scenarios",
    "interpolate_poses",
    "minimum_jerk",
]

_LIMIT_REGION = math.radians(10.0)  # the default d_0l of the schemes, for the ``free`` label [rad]
_MISS = math.radians(2.5)  # the wrist scenario's orientation offset from the singular pose [rad]


@dataclass(frozen=True)
class Phase:
    """A named span of steps ``[start, stop)`` of a scenario's script."""

    name: str
    start: int
    stop: int


@dataclass(frozen=True, eq=False)
class Scenario:
    """One scripted master command.

    Attributes:
        name: Short name (``wrist``, ``limit``, ...).
        description: What it shows, one or two sentences.
        robot_name: The robot it was built for.
        targets: (N, 4, 4) commanded tip poses, one per control step.
        q0: (n,) start configuration (within the limits; the first command is its pose or near it).
        rate_hz: Control rate [Hz] the commands are timed for.
        reachable: (N,) whether each command is reachable (by IK within the limits; for joint-path
            scenarios, whether the path's configuration is within the limits).
        free: (N,) reachable, and its configuration outside every singularity region and at least
            10 degrees from every limit: where the paper promises the exact solution.
        phases: The script's named spans, covering all steps in order.
        limit_joint: The joint driven into its limit (``limit`` scenario), else ``None``.
        limit_side: +1 for the upper limit, -1 for the lower, 0 if none.
        leave: (N,) the steps in which the command asks ``limit_joint`` to leave its limit (the
            command's configuration is back within the range, moving away from the limit).
        q_reference: (N, n) a joint path whose FK are the targets, where the scenario has one.
    """

    name: str
    description: str
    robot_name: str
    targets: FloatArray
    q0: FloatArray
    rate_hz: float
    reachable: BoolArray
    free: BoolArray
    phases: tuple[Phase, ...]
    limit_joint: int | None = None
    limit_side: int = 0
    leave: BoolArray | None = None
    q_reference: FloatArray | None = field(default=None, repr=False)

    @property
    def steps(self) -> int:
        """Number of commands N."""
        return int(self.targets.shape[0])

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return 1.0 / self.rate_hz

    @property
    def time(self) -> FloatArray:
        """(N,) time of each command [s] (the first at dt: a command is applied after one period)."""
        return np.asarray((np.arange(self.steps) + 1.0) / self.rate_hz, dtype=float)

    @property
    def duration(self) -> float:
        """Length of the script [s]."""
        return self.steps / self.rate_hz

    def phase_mask(self, name: str) -> BoolArray:
        """(N,) the steps of the phases called ``name``."""
        mask = np.zeros(self.steps, dtype=bool)
        for phase in self.phases:
            if phase.name == name:
                mask[phase.start : phase.stop] = True
        return mask

    def returns(self) -> list[int]:
        """Steps at which the command comes back into reach after an unreachable stretch."""
        r = self.reachable
        return [int(i) for i in np.flatnonzero(r[1:] & ~r[:-1]) + 1]


# --- paths ------------------------------------------------------------------------------------------


def minimum_jerk(count: int) -> FloatArray:
    """(count,) the minimum-jerk profile 10 s^3 - 15 s^4 + 6 s^5 at s = 1/count ... 1."""
    s = (np.arange(count) + 1.0) / count
    return np.asarray(s * s * s * (10.0 - 15.0 * s + 6.0 * s * s), dtype=np.float64)


def interpolate_poses(T0: FloatArray, T1: FloatArray, s: FloatArray) -> FloatArray:
    """Poses from T0 (s = 0) to T1 (s = 1): position lerp, rotation along the geodesic (slerp).

    Args:
        T0: (4, 4) start pose.
        T1: (4, 4) end pose.
        s: (K,) path parameters.

    Returns:
        (K, 4, 4).
    """
    w = so3_log(T1[:3, :3] @ T0[:3, :3].T)
    out = np.repeat(np.eye(4)[None], s.shape[0], axis=0)
    for k, sk in enumerate(s):
        out[k, :3, :3] = so3_exp(sk * w) @ T0[:3, :3]
    out[:, :3, 3] = (1.0 - s)[:, None] * T0[:3, 3] + s[:, None] * T1[:3, 3]
    return out


def _hold(T: FloatArray, count: int) -> FloatArray:
    return np.repeat(T[None], count, axis=0)


def _moves(scale: float) -> float:
    """The time scale of the moves: shortened less than the holds, so a quick script stays humane."""
    return max(scale, 0.6)


def _steps(seconds: float, rate_hz: float) -> int:
    return max(2, round(seconds * rate_hz))


class _Script:
    """Builds a command sequence segment by segment and records the phases."""

    def __init__(self) -> None:
        self.parts: list[FloatArray] = []
        self.phases: list[Phase] = []
        self.count = 0

    def add(self, name: str, poses: FloatArray) -> None:
        self.parts.append(poses)
        self.phases.append(Phase(name, self.count, self.count + poses.shape[0]))
        self.count += poses.shape[0]

    def targets(self) -> FloatArray:
        return np.ascontiguousarray(np.concatenate(self.parts, axis=0))


def _labels(
    ws: Workspace, targets: FloatArray, q_guess: FloatArray, Q_path: FloatArray | None = None
) -> tuple[BoolArray, BoolArray]:
    """The ``reachable`` and ``free`` labels of a sequence of commands.

    With ``Q_path`` (the joint path whose FK are the targets) a command is reachable when its
    configuration is within the limits; otherwise IK decides.
    """
    robot = ws.robot
    if Q_path is not None:
        reachable = np.all((Q_path >= robot.lower) & (Q_path <= robot.upper), axis=1)
        Q = Q_path
    else:
        reachable, Q = ws.reachable(targets, q_guess)
    free = reachable & (ws.measure(Q) >= 1.0) & (ws.limit_margin(Q) >= _LIMIT_REGION)
    return reachable, free


# --- the scenarios ----------------------------------------------------------------------------------


def build_track(ws: Workspace, rate_hz: float = 300.0, scale: float = 1.0) -> Scenario:
    """FK of a slow joint-space wiggle around the nominal configuration (exact tracking).

    Every joint follows ``A sin(2 pi f_i t)`` under a smooth start envelope, with frequencies from
    0.25 to 0.5 Hz; the amplitude (at most 0.2 rad) is halved until the whole path stays outside
    every singularity region, 10 degrees from every limit and below 0.6 of each speed bound.
    """
    robot = ws.robot
    q_nom = ws.nominal_q
    N = _steps(4.0 * scale, rate_hz)
    t = np.arange(N) / rate_hz  # the first command is the start pose
    freq = 0.25 + 0.25 * ((np.arange(robot.n) * 0.618) % 1.0)  # [Hz], spread over the joints
    sign = np.where(np.arange(robot.n) % 2 == 0, 1.0, -1.0)
    envelope = np.clip(t / 0.5, 0.0, 1.0)
    envelope = envelope * envelope * (3.0 - 2.0 * envelope)
    wave = envelope[:, None] * np.sin(2.0 * np.pi * freq[None, :] * t[:, None]) * sign
    speed = _speed_limits(robot)
    amplitude = 0.2
    for _ in range(8):
        Q = q_nom + amplitude * wave
        T = robot.fk(Q)
        dq = np.abs(np.diff(Q, axis=0)) * rate_hz
        v, w = _tip_speeds(T, rate_hz)
        ok = (
            np.all(ws.measure(Q) >= 1.2)
            and np.all(ws.limit_margin(Q) >= 1.5 * _LIMIT_REGION)
            and np.all(dq <= 0.6 * speed)
            and v.max() <= 0.6
            and w.max() <= 1.2
        )
        if ok:
            break
        amplitude *= 0.5
    Q = np.ascontiguousarray(Q)
    targets = np.ascontiguousarray(robot.fk(Q))
    reachable, free = _labels(ws, targets, q_nom, Q)
    return Scenario(
        name="track",
        description=(
            "A slow joint-space wiggle around a well-conditioned configuration (targets are FK of the "
            f"joint path, amplitude {amplitude:.3g} rad): away from singularities and limits, where the "
            "paper promises the exact solution."
        ),
        robot_name=robot.name,
        targets=targets,
        q0=q_nom.copy(),
        rate_hz=rate_hz,
        reachable=reachable,
        free=free,
        phases=(Phase("track", 0, N),),
        q_reference=Q,
    )


def build_wrist(ws: Workspace, rate_hz: float = 300.0, scale: float = 1.0) -> Scenario:
    """A straight line at constant orientation past the wrist singularity (the wrist flip).

    The line runs through the wrist-singular configuration's tip along one of the arm joints' tip
    directions (or a sum or difference of two); of those whose whole line is reachable, the one
    that takes the wrist farthest from the singularity (up to 2.5 region edges at each end), then
    the shortest. The orientation is the singular configuration's turned by 2.5 degrees about the
    axis (a base axis or the lost rotation) that makes the line miss the singularity most.
    """
    robot = ws.robot
    sing = ws.wrist
    q_s = sing.q
    T_s = robot.fk(q_s)
    R = T_s[:3, :3].copy()  # untilted while the line is chosen
    J = robot.jacobian(q_s)
    p_s = T_s[:3, 3]
    columns = [
        J[:3, j] / np.linalg.norm(J[:3, j]) for j in range(min(3, robot.n)) if np.linalg.norm(J[:3, j]) > 1e-6
    ]
    candidates = columns + [a + b for k, a in enumerate(columns) for b in columns[k + 1 :]]
    candidates += [a - b for k, a in enumerate(columns) for b in columns[k + 1 :]]

    def line(d: FloatArray, half: float, count: int) -> FloatArray:
        T = np.repeat(np.eye(4)[None], count, axis=0)
        T[:, :3, :3] = R
        T[:, :3, 3] = p_s + np.linspace(-half, half, count)[:, None] * d
        return T

    probe = 0.1  # [m]
    best: tuple[float, float, FloatArray, float] | None = None
    for c in candidates:
        if np.linalg.norm(c) < 1e-6:
            continue
        d = c / np.linalg.norm(c)
        ok, Q = ws.reachable(line(d, probe, 2), q_s)
        if not np.all(ok):
            continue
        m = float(np.min(ws.measure(Q)))
        half = float(np.clip(probe * 2.5 / max(m, 1e-3), 0.05, 0.35))  # [m]
        for _ in range(6):  # shorten until the whole line is reachable
            ok, Q = ws.reachable(line(d, half, 13), q_s)
            if np.all(ok):
                break
            half *= 0.8
        else:
            continue
        m_end = float(np.min(ws.measure(Q[[0, -1]])))
        key = (min(m_end, 2.5), -half)
        if best is None or key > best[:2]:
            best = (*key, d, half)
    if best is None:  # pragma: no cover - no direction is reachable both ways
        best = (1.0, -0.1, np.array([0.0, 0.0, 1.0]), 0.1)
    d, half = best[2], best[3]
    # The tilt that makes the line miss the singularity most (by about the tilt angle).
    lost = ws.lost_direction(q_s)[3:]
    axes = [np.eye(3)[k] for k in range(3)] + (
        [lost / np.linalg.norm(lost)] if np.linalg.norm(lost) > 1e-6 else []
    )
    R_s = T_s[:3, :3]
    best_tilt: tuple[float, FloatArray] | None = None
    for axis in axes:
        R = so3_exp(_MISS * axis) @ R_s
        ok, Q = ws.reachable(line(d, half, 25), q_s)
        if not np.all(ok):
            continue
        m_min = float(np.min(ws.measure(Q)))
        if best_tilt is None or m_min > best_tilt[0]:
            best_tilt = (m_min, R)
    R = R_s if best_tilt is None else best_tilt[1]
    start, end = line(d, half, 2)
    script = _Script()
    script.add("start", _hold(start, _steps(0.4 * scale, rate_hz)))
    move = _steps(max(1.5, 2.0 * half / 0.2) * _moves(scale), rate_hz)  # about 0.2 m/s on average
    script.add("pass", interpolate_poses(start, end, minimum_jerk(move)))
    script.add("after", _hold(end, _steps(1.2 * scale, rate_hz)))
    targets = script.targets()
    q0 = ws.solve(start, q_s)
    reachable, free = _labels(ws, targets, q0)
    return Scenario(
        name="wrist",
        description=(
            f"A straight line of {2 * half:.2f} m at constant orientation past the wrist singularity "
            f"(joint {sing.joint + 1} crosses it), missing it by 2.5 degrees: the exact solution swings "
            "the wrist rolls by about 180 degrees in a fraction of a second."
        ),
        robot_name=robot.name,
        targets=targets,
        q0=q0,
        rate_hz=rate_hz,
        reachable=reachable,
        free=free,
        phases=tuple(script.phases),
    )


def build_elbow(ws: Workspace, rate_hz: float = 300.0, scale: float = 1.0) -> Scenario:
    """A straight reach from a bent arm to 2 degrees short of the stretched arm, and back.

    The stretched configuration is :attr:`Workspace.elbow`; the start bends the elbow joint by 45
    degrees (towards the nominal configuration's side, within the limits). Both ends are FK of
    configurations; in between the pose is interpolated in Cartesian space.
    """
    robot = ws.robot
    sing = ws.elbow
    j = sing.joint
    side = 1.0 if ws.nominal_q[j] >= sing.q[j] else -1.0

    def bent(angle: float, sign: float) -> FloatArray:
        q: FloatArray = sing.q.copy()
        q[j] += sign * angle
        return q

    if not robot.within_limits(bent(math.radians(45.0), side)):
        side = -side
    q_start = np.clip(bent(math.radians(45.0), side), robot.lower, robot.upper)
    q_end = np.clip(bent(math.radians(2.0), side), robot.lower, robot.upper)
    T0, T1 = robot.fk(q_start), robot.fk(q_end)
    distance = float(np.linalg.norm(T1[:3, 3] - T0[:3, 3]))
    move = _steps(max(1.2, distance / 0.15) * _moves(scale), rate_hz)  # about 0.15 m/s on average
    script = _Script()
    script.add("start", _hold(T0, _steps(0.3 * scale, rate_hz)))
    script.add("reach", interpolate_poses(T0, T1, minimum_jerk(move)))
    script.add("stretched", _hold(T1, _steps(0.6 * scale, rate_hz)))
    script.add("back", interpolate_poses(T1, T0, minimum_jerk(move)))
    script.add("after", _hold(T0, _steps(0.6 * scale, rate_hz)))
    targets = script.targets()
    reachable, free = _labels(ws, targets, q_start)
    return Scenario(
        name="elbow",
        description=(
            f"A {distance:.2f} m straight reach out to 2 degrees short of the stretched arm (the elbow "
            f"singularity at the workspace boundary; joint {j + 1} straightens), held, and back."
        ),
        robot_name=robot.name,
        targets=targets,
        q0=q_start,
        rate_hz=rate_hz,
        reachable=reachable,
        free=free,
        phases=tuple(script.phases),
    )


def build_unreachable(ws: Workspace, rate_hz: float = 300.0, scale: float = 1.0) -> Scenario:
    """The command leaves the workspace (1.3 reach from the base), is held there, and comes back.

    The command moves from the nominal pose along the line from the shoulder (joint 1's origin)
    through the tip, at constant orientation, at about 0.5 m/s on average.
    """
    robot = ws.robot
    q_nom = ws.nominal_q
    T0 = robot.fk(q_nom)
    origins, _ = robot.joint_axes(q_nom)
    o = origins[min(1, robot.n - 1)]
    u = T0[:3, 3] - o
    u = u / np.linalg.norm(u) if np.linalg.norm(u) > 1e-9 else np.array([1.0, 0.0, 0.0])
    # |o + t u| = 1.3 reach, the positive root.
    far = 1.3 * robot.reach
    b = float(o @ u)
    t = -b + math.sqrt(max(b * b - float(o @ o) + far * far, 0.0))
    T1 = T0.copy()
    T1[:3, 3] = o + t * u
    distance = float(np.linalg.norm(T1[:3, 3] - T0[:3, 3]))
    move = _steps(max(1.5, distance / 0.5) * _moves(scale), rate_hz)
    script = _Script()
    script.add("start", _hold(T0, _steps(0.3 * scale, rate_hz)))
    script.add("out", interpolate_poses(T0, T1, minimum_jerk(move)))
    script.add("hold", _hold(T1, _steps(1.5 * scale, rate_hz)))
    script.add("back", interpolate_poses(T1, T0, minimum_jerk(move)))
    script.add("settle", _hold(T0, _steps(1.0 * scale, rate_hz)))
    targets = script.targets()
    reachable, free = _labels(ws, targets, q_nom)
    return Scenario(
        name="unreachable",
        description=(
            f"The command moves {distance:.2f} m out of the workspace (to 1.3 reach from the base), is "
            "held there, then comes back to its start: the arm should settle at the nearest reachable "
            "pose without oscillating, and track again once the command is back within reach."
        ),
        robot_name=robot.name,
        targets=targets,
        q0=q_nom.copy(),
        rate_hz=rate_hz,
        reachable=reachable,
        free=free,
        phases=tuple(script.phases),
    )


def build_limit(ws: Workspace, rate_hz: float = 300.0, scale: float = 1.0) -> Scenario:
    """FK of a joint path that drives one joint 15 degrees beyond its upper limit, holds, reverses.

    The joint is the first with finite limits (the base joint of the built-ins); the path starts 30
    degrees inside the limit, all other joints at the nominal configuration.
    """
    robot = ws.robot
    finite = [i for i in range(robot.n) if math.isfinite(robot.lower[i]) and math.isfinite(robot.upper[i])]
    if not finite:
        raise InvalidParameter(f"{robot.name} has no joint with finite limits: no limit scenario")
    j = finite[0]
    inside = min(math.radians(30.0), 0.4 * (robot.upper[j] - robot.lower[j]))
    beyond = math.radians(15.0)
    q_start = ws.nominal_q.copy()
    q_start[j] = robot.upper[j] - inside
    parts: list[FloatArray] = []
    phases: list[Phase] = []

    def add(name: str, values: FloatArray) -> None:
        start = sum(p.shape[0] for p in parts)
        Q = np.repeat(q_start[None], values.shape[0], axis=0)
        Q[:, j] = values
        parts.append(Q)
        phases.append(Phase(name, start, start + values.shape[0]))

    lo_val, hi_val = robot.upper[j] - inside, robot.upper[j] + beyond
    move = _steps(2.0 * _moves(scale), rate_hz)
    add("start", np.full(_steps(0.3 * scale, rate_hz), lo_val))
    add("into", lo_val + (hi_val - lo_val) * minimum_jerk(move))
    add("beyond", np.full(_steps(0.6 * scale, rate_hz), hi_val))
    add("back", hi_val + (lo_val - hi_val) * minimum_jerk(move))
    add("settle", np.full(_steps(0.6 * scale, rate_hz), lo_val))
    Q = np.ascontiguousarray(np.concatenate(parts, axis=0))
    targets = np.ascontiguousarray(robot.fk(Q))
    reachable, free = _labels(ws, targets, q_start, Q)
    back = np.zeros(Q.shape[0], dtype=bool)
    for phase in phases:
        if phase.name in ("back", "settle"):
            back[phase.start : phase.stop] = True
    leave = back & (Q[:, j] < robot.upper[j])
    return Scenario(
        name="limit",
        description=(
            f"Joint {j + 1} ({robot.joint_names[j]}) is commanded from 30 degrees inside its upper limit to "
            "15 degrees beyond it, held, then back (targets are FK of the joint path): the joint should "
            "stop before its limit and leave it as soon as the command comes back within the range."
        ),
        robot_name=robot.name,
        targets=targets,
        q0=q_start,
        rate_hz=rate_hz,
        reachable=reachable,
        free=free,
        phases=tuple(phases),
        limit_joint=j,
        limit_side=1,
        leave=leave,
        q_reference=Q,
    )


def build_wander(
    ws: Workspace, rate_hz: float = 300.0, scale: float = 1.0, seed: int = 0, seconds: float = 20.0
) -> Scenario:
    """A long, smooth, random master motion around the wrist-singular pose, in and out of reach.

    Position: the sum of three random sinusoids per axis (0.04 to 0.2 Hz), 0.45 reach in amplitude;
    orientation: a random rotation vector of the same kind, 0.7 rad in amplitude, about the
    orientation of the wrist-singular configuration; both fade in from the nominal pose over 2 s.
    """
    robot = ws.robot
    rng = np.random.default_rng(seed)
    N = _steps(seconds * scale, rate_hz)
    t = np.arange(N) / rate_hz  # the first command is the start pose
    T_nom = robot.fk(ws.nominal_q)
    T_c = robot.fk(ws.wrist.q)

    def wave(amplitude: float) -> FloatArray:
        f = rng.uniform(0.04, 0.2, size=(3, 3))  # [Hz] (component, axis)
        phase = rng.uniform(0.0, 2.0 * np.pi, size=(3, 3))
        a = rng.uniform(0.5, 1.0, size=(3, 3))
        a = a / a.sum(axis=0) * amplitude
        waves = np.sin(2 * np.pi * f[None] * t[:, None, None] + phase[None])
        return np.asarray(np.einsum("ka,tka->ta", a, waves), dtype=float)

    offset = wave(0.45 * robot.reach)
    rotation = wave(0.7)
    fade = np.clip(t / 2.0, 0.0, 1.0)
    fade = fade * fade * (3.0 - 2.0 * fade)
    w_c = so3_log(T_c[:3, :3] @ T_nom[:3, :3].T)
    targets = np.repeat(np.eye(4)[None], N, axis=0)
    for k in range(N):
        R_c = so3_exp(fade[k] * w_c) @ T_nom[:3, :3]
        targets[k, :3, :3] = so3_exp(fade[k] * rotation[k]) @ R_c
    targets[:, :3, 3] = (1.0 - fade)[:, None] * T_nom[:3, 3] + fade[:, None] * (T_c[:3, 3] + offset)
    targets = np.ascontiguousarray(targets)
    reachable, free = _labels(ws, targets, ws.nominal_q)
    phases: list[Phase] = []
    start = 0
    for k in range(1, N + 1):
        if k == N or reachable[k] != reachable[start]:
            phases.append(Phase("reachable" if reachable[start] else "unreachable", start, k))
            start = k
    return Scenario(
        name="wander",
        description=(
            f"{N / rate_hz:.0f} s of smooth random master motion (seed {seed}) around the wrist-singular "
            "pose, wandering in and out of reach and near the singularities, as an operator would."
        ),
        robot_name=robot.name,
        targets=targets,
        q0=ws.nominal_q.copy(),
        rate_hz=rate_hz,
        reachable=reachable,
        free=free,
        phases=tuple(phases),
    )


def _speed_limits(robot: Robot) -> FloatArray:
    from robustik.controller import DEFAULT_MAX_SPEED

    fallback = np.where(
        np.array(robot.joint_types) == "prismatic", DEFAULT_MAX_SPEED[1], DEFAULT_MAX_SPEED[0]
    )
    return np.where(np.isfinite(robot.max_speed), robot.max_speed, fallback)


def _tip_speeds(T: FloatArray, rate_hz: float) -> tuple[FloatArray, FloatArray]:
    """Linear [m/s] and angular [rad/s] speed between consecutive poses."""
    v = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1) * rate_hz
    R = T[:, :3, :3]
    w = np.linalg.norm(so3_log(R[1:] @ np.transpose(R[:-1], (0, 2, 1))), axis=1) * rate_hz
    return v, w


SCENARIOS: dict[str, Callable[..., Scenario]] = {
    "track": build_track,
    "wrist": build_wrist,
    "elbow": build_elbow,
    "unreachable": build_unreachable,
    "limit": build_limit,
    "wander": build_wander,
}
"""The scenario builders by name, in the order the demo runs them."""


def build_scenario(
    robot: Robot | Workspace, name: str, *, rate_hz: float = 300.0, quick: bool = False, seed: int = 0
) -> Scenario:
    """One scenario by name.

    Args:
        robot: The robot, or its :class:`Workspace` (to share the analysis between scenarios).
        name: A key of :data:`SCENARIOS`.
        rate_hz: Control rate [Hz].
        quick: A shortened script (holds at 0.3 and moves at 0.6 of their durations; ``wander``
            4 s) for smoke runs.
        seed: Seed of the random master motion of ``wander``.

    Raises:
        InvalidParameter: an unknown name (the message lists the known ones).
    """
    if name not in SCENARIOS:
        raise InvalidParameter(f"unknown scenario {name!r}; known: {list(SCENARIOS)}")
    ws = robot if isinstance(robot, Workspace) else Workspace(robot)
    scale = 0.3 if quick else 1.0
    if name == "wander":
        return build_wander(ws, rate_hz, 1.0, seed=seed, seconds=4.0 if quick else 20.0)
    return SCENARIOS[name](ws, rate_hz, scale)


def build_scenarios(
    robot: Robot | Workspace,
    names: Sequence[str] | None = None,
    *,
    rate_hz: float = 300.0,
    quick: bool = False,
    seed: int = 0,
) -> list[Scenario]:
    """Several scenarios sharing one workspace analysis (all of :data:`SCENARIOS` by default)."""
    ws = robot if isinstance(robot, Workspace) else Workspace(robot)
    names = list(SCENARIOS) if names is None else list(names)
    return [build_scenario(ws, name, rate_hz=rate_hz, quick=quick, seed=seed) for name in names]
