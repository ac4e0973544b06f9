"""The console's control loop: a controller thread at its own rate, fed by an operator's device.

:class:`TeleopLoop` knows nothing of the browser. It runs a :class:`Backend` (an in-process
:class:`~robustik.Controller`, or a running ``robustik serve`` over UDP) at the backend's rate in a
background thread and keeps a history of what each cycle did, for plots. Each cycle sends one
command, chosen in this order:

1. e-stop: nothing is sent (an in-process controller is not stepped, the server's watchdog holds
   the arm); only an explicit release ends it, and the arm then holds where it stopped;
2. the scenario player, when playing: the next pose of the script;
3. the operator's device pose, while the deadman is engaged (the device is held, or the operator's
   toggle is on);
4. otherwise, hold: the tip pose the arm had when it last stopped following.

One client commands at a time (the owner, a client id given by the caller); the others may watch,
and may press the e-stop, which anyone may press as on a real teach pendant. Commands from a
client that does not own the arm raise :class:`ControlRefused` and change nothing.
"""

from __future__ import annotations

import math
import os
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal, Protocol

import numpy as np
import numpy.typing as npt

from robustik.errors import InvalidInput, InvalidParameter, RobustikError
from robustik.model import Robot
from robustik.spatial import FloatArray, pose_error, validate_pose

__all__ = [
    "DEFAULT_SCHEME",
    "REDUNDANCY",
    "SCHEMES",
    "TASKS",
    "Backend",
    "ControlRefused",
    "Cycle",
    "History",
    "LocalBackend",
    "ServerBackend",
    "TaskPreset",
    "TeleopLoop",
    "Timing",
    "redundancy_name",
]

DEFAULT_SCHEME = "Default"
"""The controller's default scheme: damping for conditioning only, built for the task's rows
(:func:`~robustik.controller.default_scheme`)."""

SCHEMES = (
    DEFAULT_SCHEME,
    "Paper",
    "SingularValues",
    "Undamped",
    "Constant",
    "NakamuraHanafusa",
    "Mayorga",
    "ChanLawrence",
)
"""Schemes the console offers (``Paper`` only for robots with built-in singularity regions)."""

REDUNDANCY = ("Foresight", "Posture", "Mid-range", "Limit barrier", "None")
"""The redundancy objectives the console offers (:mod:`robustik.controller.redundancy`, at their
default gains; Foresight is the controller's default). They act only where the arm has more joints
than the task has rows."""


@dataclass(frozen=True)
class TaskPreset:
    """A task the console offers: the controller's ``task_mask`` and ``task_frame``.

    Attributes:
        label: What the console shows.
        mask: (6,) the row weights, position rows first (0: a row left free).
        frame: The frame of the rows: ``"base"`` or ``"tool"``.
    """

    label: str
    mask: tuple[float, float, float, float, float, float]
    frame: Literal["base", "tool"]

    @property
    def rows(self) -> int:
        """How many rows the task keeps."""
        return sum(1 for w in self.mask if w > 0.0)

    @property
    def rotation(self) -> bool:
        """Whether any rotation row is in the task."""
        return any(w > 0.0 for w in self.mask[3:])


TASKS: dict[str, TaskPreset] = {
    "pose": TaskPreset("Full pose", (1.0, 1.0, 1.0, 1.0, 1.0, 1.0), "base"),
    "position": TaskPreset("Position only", (1.0, 1.0, 1.0, 0.0, 0.0, 0.0), "base"),
    "axis": TaskPreset("Position + tool z axis (roll free)", (1.0, 1.0, 1.0, 1.0, 1.0, 0.0), "tool"),
}
"""The tasks the console offers, by the name ``robustik view --task`` takes."""

Mode = Literal["hold", "follow", "play", "estop"]

# Flags of a cycle, as the console shows them (the controller's bits, and the server's SINGULAR).
SPEED_LIMITED = 1
LIMIT_CLAMPED = 2
TASK_BOUNDED = 4
SINGULAR = 8
REJECTED = 16


class ControlRefused(RobustikError):
    """A command from a client that does not own the arm, or that the arm's state forbids."""


@dataclass
class Cycle:
    """What one cycle did, written by the backend into preallocated arrays (no allocation).

    Attributes:
        q: (n,) the joint command after the cycle.
        dq: (n,) the step applied.
        damping: The damping alpha used.
        joint_weights: (n,) the joint weights used (NaN where the backend does not report them).
        distances: (R,) the singularity distances (the server reports one: the nearest,
            normalised by its region's edge).
        flags: Bits :data:`SPEED_LIMITED`, :data:`LIMIT_CLAMPED`, :data:`TASK_BOUNDED`,
            :data:`SINGULAR`, :data:`REJECTED`.
        pos_error: The position error of the task's rows [m]: before the step for a controller
            (its record's ``task_error``), after the reply for a server (the full pose: its task is
            its own).
        rot_error: The rotation error of the task's rows [rad], likewise (0 for a task that leaves
            the rotation free).
    """

    q: FloatArray
    dq: FloatArray
    damping: float
    joint_weights: FloatArray
    distances: FloatArray
    flags: int = 0
    pos_error: float = 0.0
    rot_error: float = 0.0


class Backend(Protocol):
    """What the loop drives: a controller in this process, or one behind the UDP protocol."""

    robot: Robot
    configurable: bool

    @property
    def rate_hz(self) -> float:
        """The control rate [Hz]."""

    @property
    def max_speed(self) -> FloatArray:
        """(n,) the joint speed limits [rad/s or m/s] (for the speed use)."""

    @property
    def region_names(self) -> tuple[str, ...]:
        """Names of the singularity distances a cycle reports."""

    def start(self, q0: FloatArray | None) -> FloatArray:
        """Start at ``q0`` (None: where the arm is); returns the joint command."""

    def step(self, T: FloatArray, out: Cycle) -> None:
        """One cycle towards ``T``; writes ``out``."""

    def close(self) -> None:
        """Release what the backend holds."""


def _scheme(robot: Robot, name: str) -> Any:
    """The scheme ``name`` of :data:`SCHEMES` for ``robot`` (None: the controller's default)."""
    from robustik import schemes
    from robustik.robots.singularities import has_builtin_regions

    if name not in SCHEMES:
        raise InvalidParameter(f"unknown scheme {name!r}; known: {list(SCHEMES)}")
    if name == DEFAULT_SCHEME:
        return None
    if name == "Paper" and not has_builtin_regions(robot):
        raise InvalidParameter(f"{robot.name} has no built-in singularity regions: choose SingularValues")
    return getattr(schemes, name)(robot)


def redundancy_name(name: str) -> str:
    """The name of :data:`REDUNDANCY` that ``name`` spells (any case; ``-`` or ``_`` for a space).

    Raises:
        InvalidParameter: no such objective.
    """

    def spelled(text: str) -> str:
        return text.lower().replace("-", " ").replace("_", " ")

    for known in REDUNDANCY:
        if spelled(known) == spelled(str(name)):
            return known
    raise InvalidParameter(f"unknown redundancy objective {name!r}; known: {list(REDUNDANCY)}")


def _objective(name: str) -> Any:
    """The controller's objective of this name of :data:`REDUNDANCY`, at its default gain."""
    from robustik.controller import Foresight, LimitBarrier, MidRange, Posture

    made = {"Foresight": Foresight, "Posture": Posture, "Mid-range": MidRange, "Limit barrier": LimitBarrier}
    return None if name == "None" else made[name]()


def _task(name: str) -> TaskPreset:
    if name not in TASKS:
        raise InvalidParameter(f"unknown task {name!r}; known: {list(TASKS)}")
    return TASKS[name]


@dataclass(frozen=True)
class _Settings:
    """A controller the backend built, and the settings it was built with."""

    controller: Any
    scheme: str
    speed_scale: float
    refine: int
    task: str
    redundancy: str


class LocalBackend:
    """A :class:`~robustik.Controller` in this process, rebuilt when its settings change.

    Args:
        robot: The arm.
        scheme: A name of :data:`SCHEMES`; default :data:`DEFAULT_SCHEME`, the controller's
            default (damping for conditioning only, built for the task).
        rate_hz: Control rate [Hz].
        speed_scale: The joint speed limits as a fraction of the robot's, in (0, 1].
        refine: Newton refinements per cycle (see :class:`~robustik.Controller`).
        task: A name of :data:`TASKS`: the task's rows and their frame.
        redundancy: A name of :data:`REDUNDANCY` (see :func:`redundancy_name`): the objective of
            the arm's spare motion, where it has more joints than the task has rows.

    Raises:
        InvalidParameter: an unknown scheme, task or objective, a rate or speed scale out of range.
    """

    configurable = True

    def __init__(
        self,
        robot: Robot,
        scheme: str | None = None,
        rate_hz: float = 300.0,
        speed_scale: float = 1.0,
        refine: int = 2,
        task: str = "pose",
        redundancy: str = "Foresight",
    ) -> None:
        self.robot = robot
        self._pending: _Settings | None = None
        self._use(
            self._make(
                DEFAULT_SCHEME if scheme is None else scheme, rate_hz, speed_scale, refine, task, redundancy
            )
        )

    def _use(self, made: _Settings) -> None:
        self._ctrl = made.controller
        self.scheme_name = made.scheme
        self.speed_scale = made.speed_scale
        self.refine = made.refine
        self.task = made.task
        self.redundancy = made.redundancy

    def _make(
        self, scheme: str, rate_hz: float, scale: float, refine: int, task: str, redundancy: str
    ) -> _Settings:
        """A controller with these settings."""
        from robustik.controller import Controller

        if not (isinstance(scale, (int, float)) and 0.0 < scale <= 1.0):
            raise InvalidParameter(f"speed_scale must be in (0, 1], got {scale!r}")
        preset = _task(task)
        name = redundancy_name(redundancy)
        objective = _objective(name)
        mask, frame = np.array(preset.mask), preset.frame
        # The default scheme is built for the task's rows; the robot's speed limits from it.
        base = Controller(self.robot, _scheme(self.robot, scheme), rate_hz, task_mask=mask, task_frame=frame)
        ctrl = Controller(
            self.robot,
            base.scheme,
            rate_hz,
            base.max_speed * scale,
            refine=refine,
            redundancy=objective,
            task_mask=mask,
            task_frame=frame,
        )
        return _Settings(ctrl, scheme, float(scale), int(refine), task, name)

    @property
    def task_preset(self) -> TaskPreset:
        """The task being run."""
        return TASKS[self.task]

    @property
    def redundant(self) -> bool:
        """Whether the arm has more joints than the task has rows (the objective acts)."""
        return self.robot.n > self.task_preset.rows

    @property
    def rate_hz(self) -> float:
        """The controller's rate [Hz]."""
        return float(self._ctrl.rate_hz)

    @property
    def max_speed(self) -> FloatArray:
        """(n,) the controller's joint speed limits."""
        return np.asarray(self._ctrl.max_speed)

    @property
    def region_names(self) -> tuple[str, ...]:
        """The scheme's singularity regions (columns of ``distances``)."""
        return tuple(self._ctrl.scheme.region_names)

    @property
    def controller(self) -> Any:
        """The controller being run."""
        return self._ctrl

    def prepare(
        self,
        scheme: str | None = None,
        rate_hz: float | None = None,
        speed_scale: float | None = None,
        refine: int | None = None,
        task: str | None = None,
        redundancy: str | None = None,
    ) -> Any:
        """A new controller with these settings (the others kept), compiled and warmed up.

        Built outside the control thread (building and the first step can take a while);
        :meth:`swap` puts it in place between two cycles.
        """
        made = self._make(
            self.scheme_name if scheme is None else scheme,
            self.rate_hz if rate_hz is None else rate_hz,
            self.speed_scale if speed_scale is None else speed_scale,
            self.refine if refine is None else refine,
            self.task if task is None else task,
            self.redundancy if redundancy is None else redundancy,
        )
        ctrl = made.controller
        q = self._ctrl.q
        ctrl.reset(q)
        ctrl.step(self.robot.fk(q))  # compiled code loaded now, not in a cycle
        self._pending = made
        return ctrl

    def swap(self) -> bool:
        """Put the prepared controller in place at the current q (call between cycles)."""
        pending = self._pending
        if pending is None:
            return False
        self._pending = None
        pending.controller.reset(self._ctrl.q)
        self._use(pending)
        return True

    def start(self, q0: FloatArray | None) -> FloatArray:
        """Reset the controller at ``q0`` (None: the middle of the ranges), warmed up."""
        q = self.robot.mid_q() if q0 is None else np.asarray(q0, dtype=float)
        ctrl = self._ctrl
        ctrl.reset(q)
        ctrl.step(self.robot.fk(q))
        ctrl.reset(q)
        return np.asarray(ctrl.q, dtype=float)

    def step(self, T: FloatArray, out: Cycle) -> None:
        """One controller step."""
        ctrl = self._ctrl
        ctrl.step(T)
        rec = ctrl.last
        out.q[:] = rec.q
        out.dq[:] = rec.dq
        out.damping = rec.damping
        out.joint_weights[:] = rec.joint_weights
        if out.distances.shape == rec.distances.shape:
            out.distances[:] = rec.distances
        e = rec.task_error  # zeros in the rows the task leaves free
        out.pos_error = math.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2)
        out.rot_error = math.sqrt(e[3] ** 2 + e[4] ** 2 + e[5] ** 2)
        out.flags = (
            (SPEED_LIMITED if rec.speed_limited else 0)
            | (LIMIT_CLAMPED if rec.limit_clamped else 0)
            | (TASK_BOUNDED if rec.task_bounded else 0)
        )

    def close(self) -> None:
        """Nothing to release."""


class ServerBackend:
    """A running ``robustik serve``, driven over the UDP protocol (:mod:`robustik.client`).

    The server's rate and scheme are its own: the console cannot change them. Its reply packets
    carry q, the flags, the damping and the nearest singularity distance (normalised by its
    region's edge); joint weights are not part of them (shown as missing).

    Args:
        robot: The server's robot (checked against its welcome: same joints, same tip pose).
        host: The server's address.
        port: The server's port.
        timeout: How long to wait for each reply [s].

    Raises:
        RobustikError: no welcome, or a welcome that does not match ``robot``.
    """

    configurable = False

    def __init__(
        self, robot: Robot, host: str = "127.0.0.1", port: int = 9870, timeout: float = 0.05
    ) -> None:
        from robustik import client, protocol
        from robustik.controller import Controller

        self._errors = (client.TeleopTimeout, client.SessionLost, client.CommandRejected)
        self._status = protocol.Status
        self.robot = robot
        self._client = client.TeleopClient(host, port, timeout=timeout)
        self.address = f"{host}:{port}"
        welcome = self._hello()
        self.rate_hz = float(welcome.rate_hz)
        self.region_names = ("nearest region (of its edge)",)
        # For the speed use: the robot's limits, with the controller's fallback where it gives none.
        self.max_speed = np.asarray(Controller(robot).max_speed)
        self.lost = 0
        self.rejected = 0
        self._q = welcome.q.copy()

    def _hello(self) -> Any:
        welcome = self._client.hello()
        if welcome.q.shape != (self.robot.n,):
            raise RobustikError(
                f"the server's robot has {welcome.q.size} joints, {self.robot.name} {self.robot.n}"
            )
        if np.max(np.abs(self.robot.fk(welcome.q)[:3, 3] - np.asarray(welcome.pose[:3]))) > 1e-9:
            raise RobustikError(f"the server's robot is not {self.robot.name}: its tip pose at q differs")
        return welcome

    def start(self, q0: FloatArray | None) -> FloatArray:
        """Start (or restart) the session; the arm stays where the server has it (``q0`` unused)."""
        self._q = self._hello().q.copy()
        return np.array(self._q)

    def step(self, T: FloatArray, out: Cycle) -> None:
        """Send one command and read the reply."""
        TeleopTimeout, SessionLost, CommandRejected = self._errors
        Status = self._status
        try:
            reply = self._client.send(T)
        except TeleopTimeout:
            self.lost += 1
            out.dq[:] = 0.0
            out.flags = REJECTED
            return
        except SessionLost:
            self.start(None)
            out.dq[:] = 0.0
            out.flags = REJECTED
            return
        except CommandRejected as exc:
            self.rejected += 1
            reply = exc.reply
        out.dq[:] = reply.q - self._q
        self._q[:] = reply.q
        out.q[:] = reply.q
        out.damping = reply.damping
        out.joint_weights[:] = math.nan
        out.distances[:] = reply.distance
        e = pose_error(T, self.robot.fk(reply.q))
        out.pos_error = math.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2)
        out.rot_error = math.sqrt(e[3] ** 2 + e[4] ** 2 + e[5] ** 2)
        f = reply.flags
        out.flags = (
            (SPEED_LIMITED if f & Status.SPEED_LIMITED else 0)
            | (LIMIT_CLAMPED if f & Status.LIMIT_CLAMPED else 0)
            | (TASK_BOUNDED if f & Status.TASK_BOUNDED else 0)
            | (SINGULAR if f & Status.SINGULAR else 0)
            | (REJECTED if f & Status.REJECTED else 0)
        )

    def close(self) -> None:
        """End the session."""
        self._client.close()


@dataclass(frozen=True)
class Timing:
    """The control thread's period over the recent cycles [ms] (measured, never asserted).

    Attributes:
        nominal_ms: 1000 / rate.
        p50_ms: Median period.
        p99_ms: 99th percentile.
        max_ms: Largest period.
        step_p99_ms: 99th percentile of the time a cycle's work took.
        cycles: How many periods these figures are over.
    """

    nominal_ms: float
    p50_ms: float
    p99_ms: float
    max_ms: float
    step_p99_ms: float
    cycles: int

    def text(self) -> str:
        """One line for the console."""
        if not self.cycles:
            return f"period: no cycles yet (nominal {self.nominal_ms:.3f} ms)"
        return (
            f"period p50 {self.p50_ms:.3f} ms, p99 {self.p99_ms:.3f} ms, max {self.max_ms:.2f} ms "
            f"(nominal {self.nominal_ms:.3f} ms; p99 - nominal {self.p99_ms - self.nominal_ms:+.3f} ms); "
            f"cycle work p99 {self.step_p99_ms:.3f} ms, over {self.cycles} cycles"
        )


class History:
    """A ring of the last cycles: time, q, damping, weights, distances, errors, speed use, flags.

    Args:
        capacity: Cycles kept.
        n: Joints.
        regions: Singularity distances per cycle.
    """

    def __init__(self, capacity: int, n: int, regions: int) -> None:
        self.capacity = int(capacity)
        self.t = np.zeros(capacity)
        self.q = np.zeros((capacity, n))
        self.damping = np.zeros(capacity)
        self.joint_weights = np.zeros((capacity, n))
        self.distances = np.zeros((capacity, regions))
        self.pos_error = np.zeros(capacity)
        self.rot_error = np.zeros(capacity)
        self.speed_use = np.zeros((capacity, n))
        self.flags = np.zeros(capacity, dtype=np.int64)
        self.period_ns = np.zeros(capacity, dtype=np.int64)
        self.work_ns = np.zeros(capacity, dtype=np.int64)
        self.count = 0  # cycles written so far (the next row is count % capacity)

    def last(self, k: int) -> dict[str, np.ndarray]:
        """Copies of the last ``k`` cycles (fewer if fewer were run), oldest first."""
        k = min(k, self.count, self.capacity)
        idx = (np.arange(self.count - k, self.count)) % self.capacity
        names = (
            "t",
            "q",
            "damping",
            "joint_weights",
            "distances",
            "pos_error",
            "rot_error",
            "speed_use",
            "flags",
        )
        return {name: getattr(self, name)[idx] for name in names}


def _realtime_priority() -> bool:
    """Give the calling thread a real-time (FIFO) priority where the system allows it.

    Linux applies ``sched_setscheduler(0, ...)`` to the calling thread only: the browser, the page
    updates and everything else keep their ordinary priority, and a busy machine delays the control
    thread only while another thread holds the interpreter. Returns whether it worked (it needs
    root or CAP_SYS_NICE; without it the thread runs at the ordinary priority).
    """
    if not hasattr(os, "sched_setscheduler"):  # pragma: no cover - not Linux
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
    except OSError:
        return False
    return True


def _set_switch_interval(seconds: float) -> float:
    old = sys.getswitchinterval()
    sys.setswitchinterval(seconds)
    return old


class TeleopLoop:
    """The control thread and the operator's state (see the module docstring).

    Args:
        backend: What to drive.
        q0: The start configuration (None: the backend's default).
        history_s: Seconds of history kept for the plots.
        on_cycle: Called in the control thread after every cycle (for tests; keep it short).

    Attributes:
        owner: The client id that commands the arm, or None.
        deadman: The operator's deadman toggle (follow the device without holding it).
    """

    def __init__(
        self,
        backend: Backend,
        q0: npt.ArrayLike | None = None,
        history_s: float = 10.0,
        on_cycle: Callable[[TeleopLoop], None] | None = None,
    ) -> None:
        self.backend = backend
        robot = backend.robot
        self.robot = robot
        self._lock = threading.RLock()
        q = backend.start(None if q0 is None else np.asarray(q0, dtype=float))
        self._q: FloatArray = np.array(q, dtype=float)
        self._new_history()
        self._cycle = Cycle(
            np.array(q, dtype=float),
            np.zeros(robot.n),
            0.0,
            np.ones(robot.n),
            np.zeros(len(backend.region_names)),
        )
        self._hold_pose: FloatArray = robot.fk(self._q)
        self._device: FloatArray = self._hold_pose.copy()
        self._mode: Mode = "hold"
        self._script: FloatArray | None = None
        self._script_name = ""
        self._script_index = 0
        self.owner: int | None = None
        self.deadman = False
        self._dragging = False
        self._on_cycle = on_cycle
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._old_switch: float | None = None
        self._t0 = time.perf_counter_ns()
        self.realtime = False  # whether the control thread got a real-time priority

    def _new_history(self) -> None:
        b = self.backend
        self.history = History(max(64, round(10.0 * b.rate_hz)), self.robot.n, len(b.region_names))

    # --- the thread ---------------------------------------------------------------------------

    def start(self) -> None:
        """Start the control thread.

        The interpreter's thread switch interval is set to 0.2 ms while it runs (default 5 ms), so
        that the thread gets the interpreter within a fraction of its period.
        """
        if self._thread is not None:
            return
        self._old_switch = _set_switch_interval(2e-4)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="robustik-control", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the control thread and release the backend."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._old_switch is not None:
            sys.setswitchinterval(self._old_switch)
            self._old_switch = None
        self.backend.close()

    @property
    def running(self) -> bool:
        """Whether the control thread runs."""
        return self._thread is not None and self._thread.is_alive()

    def _run(self) -> None:
        self.realtime = _realtime_priority()
        clock = time.perf_counter_ns
        sleep = time.sleep
        period = round(1e9 / self.backend.rate_hz)
        next_at = clock()
        last = 0  # no period before the first cycle
        while not self._stop.is_set():
            next_at += period
            wait = next_at - clock()
            if wait > 400_000:
                sleep((wait - 300_000) * 1e-9)
            while clock() < next_at:  # the last 0.3 ms: sleep() overshoots by about 0.1 ms
                pass
            start = clock()
            if start - next_at > period:  # late by a whole period: do not catch up in a burst
                next_at = start
            self._once(start, start - last if last else 0)
            last = start
            if self._on_cycle is not None:
                self._on_cycle(self)
            new_period = round(1e9 / self.backend.rate_hz)
            if new_period != period:
                period = new_period
                next_at = clock()

    def _once(self, start: int, period_ns: int) -> None:
        b = self.backend
        h = self.history
        with self._lock:
            if isinstance(b, LocalBackend):
                b.swap()  # a controller prepared by configure(), if any
            mode = self._mode
            if mode == "estop":
                T = None
            elif mode == "play" and self._script is not None:
                T = self._script[self._script_index]
                self._script_index += 1
                if self._script_index >= self._script.shape[0]:
                    self._mode = "hold"
                    self._hold_pose = T.copy()
                    self._device = T.copy()
                    self._script = None
            elif mode == "follow" or (mode == "hold" and self._following()):
                T = self._device
            else:
                T = self._hold_pose
            c = self._cycle
            if T is not None:
                b.step(T, c)
                self._q[:] = c.q
            else:
                c.dq[:] = 0.0
            row = h.count % h.capacity
            h.t[row] = (start - self._t0) * 1e-9
            h.q[row] = self._q
            h.damping[row] = c.damping
            h.joint_weights[row] = c.joint_weights
            if h.distances.shape[1] == c.distances.shape[0]:
                h.distances[row] = c.distances
            h.pos_error[row] = c.pos_error
            h.rot_error[row] = c.rot_error
            h.speed_use[row] = np.abs(c.dq) * (b.rate_hz / b.max_speed)
            h.flags[row] = c.flags
            h.period_ns[row] = period_ns
            h.work_ns[row] = time.perf_counter_ns() - start
            h.count += 1

    def _following(self) -> bool:
        return self.owner is not None and (self._dragging or self.deadman)

    # --- what the console reads ---------------------------------------------------------------

    @property
    def q(self) -> FloatArray:
        """The joint command (a copy)."""
        with self._lock:
            return np.array(self._q)

    @property
    def mode(self) -> str:
        """``"estop"``, ``"play"``, ``"follow"`` (the deadman is engaged) or ``"hold"``."""
        with self._lock:
            if self._mode == "hold" and self._following():
                return "follow"
            return self._mode

    @property
    def device_pose(self) -> FloatArray:
        """(4, 4) the pose the arm follows while the deadman is engaged (a copy)."""
        with self._lock:
            return np.array(self._device)

    @property
    def command_pose(self) -> FloatArray:
        """(4, 4) what the arm is commanded to now: the device, the script or the hold pose."""
        with self._lock:
            if self._mode == "play" and self._script is not None:
                return np.array(self._script[max(0, self._script_index - 1)])
            if self._following():
                return np.array(self._device)
            return np.array(self._hold_pose)

    @property
    def script(self) -> tuple[str, int, int]:
        """The scenario being played: (name, next step, steps); ("", 0, 0) when none."""
        with self._lock:
            if self._script is None:
                return ("", 0, 0)
            return (self._script_name, self._script_index, int(self._script.shape[0]))

    def timing(self, cycles: int | None = None) -> Timing:
        """The period figures over the last ``cycles`` (default: the whole history)."""
        h = self.history
        with self._lock:
            k = min(h.count - 1, h.capacity) if cycles is None else min(cycles, h.count - 1, h.capacity)
            idx = np.arange(h.count - k, h.count) % h.capacity
            keep = h.period_ns[idx] > 0
            period = h.period_ns[idx][keep] * 1e-6
            work = h.work_ns[idx][keep] * 1e-6
            k = int(keep.sum())
        nominal = 1e3 / self.backend.rate_hz
        if k <= 0:
            return Timing(nominal, math.nan, math.nan, math.nan, math.nan, 0)
        return Timing(
            nominal,
            float(np.percentile(period, 50)),
            float(np.percentile(period, 99)),
            float(period.max()),
            float(np.percentile(work, 99)),
            int(k),
        )

    # --- what the operator does ---------------------------------------------------------------

    def require_owner(self, client: int | None, what: str) -> None:
        """Raise :class:`ControlRefused` unless ``client`` has control (``what``: for the message)."""
        if self.owner is None or client != self.owner:
            who = "nobody" if self.owner is None else f"client {self.owner}"
            raise ControlRefused(f"{what}: client {client} does not have control ({who} has it)")

    def _require_live(self, what: str) -> None:
        if self._mode == "estop":
            raise ControlRefused(f"{what}: the e-stop is pressed; release it first")

    def take_control(self, client: int) -> bool:
        """Give ``client`` control if nobody has it; returns whether ``client`` has it now."""
        with self._lock:
            if self.owner is None:
                self.owner = client
                self._stop_following()
            return self.owner == client

    def hand_over(self, client: int) -> None:
        """The owner gives control up (the arm holds; the next client to ask gets it)."""
        with self._lock:
            self.require_owner(client, "hand over")
            self._stop_following()
            self.owner = None
            self.deadman = False

    def disconnect(self, client: int) -> None:
        """A client left: if it owned the arm, the arm holds and nobody owns it."""
        with self._lock:
            if self.owner == client:
                self._stop_following()
                self.owner = None
                self.deadman = False

    def set_device(self, client: int | None, T: npt.ArrayLike) -> None:
        """The owner's device pose (the gizmo): followed while the deadman is engaged.

        Raises:
            ControlRefused: ``client`` is not the owner.
            InvalidInput: not a rigid transform.
        """
        pose = validate_pose(T, "device pose")
        with self._lock:
            self.require_owner(client, "move the device")
            self._device = pose

    def grab(self, client: int | None, held: bool) -> None:
        """The owner grabs (True) or releases (False) the device; released, the arm holds."""
        with self._lock:
            self.require_owner(client, "grab the device")
            if held:
                self._dragging = True
            else:
                self._dragging = False
                if not self.deadman:
                    self._stop_following()

    def set_deadman(self, client: int | None, on: bool) -> None:
        """The owner's deadman toggle: follow the device without holding it."""
        with self._lock:
            self.require_owner(client, "switch the deadman")
            self.deadman = bool(on)
            if not on and not self._dragging:
                self._stop_following()

    def _stop_following(self) -> None:
        """Hold where the arm is (called under the lock)."""
        if self._mode in ("follow", "hold"):
            self._mode = "hold"
            self._hold_pose = self.robot.fk(self._q)
            self._device = self._hold_pose.copy()

    def hold(self, client: int | None) -> None:
        """The owner stops whatever commands the arm (device or script): it holds where it is."""
        with self._lock:
            self.require_owner(client, "hold")
            self._require_live("hold")
            self._script = None
            self._mode = "hold"
            self._dragging = False
            self.deadman = False
            self._stop_following()

    def estop(self) -> None:
        """Anyone stops the arm: nothing is commanded until :meth:`release_estop`."""
        with self._lock:
            self._mode = "estop"
            self._script = None
            self._dragging = False
            self.deadman = False

    def release_estop(self, client: int | None) -> None:
        """The owner releases the e-stop; the arm holds where it stopped."""
        with self._lock:
            self.require_owner(client, "release the e-stop")
            if self._mode != "estop":
                return
            if isinstance(self.backend, ServerBackend):
                self._q[:] = self.backend.start(None)
            self._mode = "hold"
            self._stop_following()

    def reset(self, client: int | None, q0: npt.ArrayLike) -> None:
        """The owner puts the arm at ``q0`` (an in-process controller only), holding there.

        Raises:
            ControlRefused: not the owner, the e-stop is pressed, or the arm is a server's.
            InvalidInput: ``q0`` outside the limits or malformed.
        """
        with self._lock:
            self.require_owner(client, "reset")
            self._require_live("reset")
            if not isinstance(self.backend, LocalBackend):
                raise ControlRefused("reset: the server's arm cannot be moved to a posture from here")
            q = self.backend.start(np.asarray(q0, dtype=float))
            self._q[:] = q
            self._script = None
            self._mode = "hold"
            self._dragging = False
            self.deadman = False
            self._stop_following()

    def play(self, client: int | None, name: str, targets: npt.ArrayLike) -> None:
        """The owner plays a script of poses, one per cycle; then the arm holds at its last pose.

        Raises:
            ControlRefused: not the owner, or the e-stop is pressed.
            InvalidInput: not an (N, 4, 4) array of poses.
        """
        script = np.ascontiguousarray(targets, dtype=float)
        if script.ndim != 3 or script.shape[1:] != (4, 4) or script.shape[0] == 0:
            raise InvalidInput(f"a script is an (N, 4, 4) array of poses, got shape {script.shape}")
        if not np.all(np.isfinite(script)):
            raise InvalidInput("the script contains NaN or inf")
        with self._lock:
            self.require_owner(client, "play")
            self._require_live("play")
            self._script = script
            self._script_name = name
            self._script_index = 0
            self._dragging = False
            self.deadman = False
            self._mode = "play"

    def configure(self, client: int | None, **settings: Any) -> None:
        """The owner changes the controller's settings (see :meth:`LocalBackend.prepare`).

        ``scheme``, ``rate_hz``, ``speed_scale``, ``refine``, ``task`` (a name of :data:`TASKS`)
        and ``redundancy`` (of :data:`REDUNDANCY`); the others are kept. The new controller is
        built and warmed up here, outside the control thread, and put in place between two cycles.

        Raises:
            ControlRefused: not the owner, or the backend is a server (its settings are its own).
            InvalidParameter: a setting out of its domain.
        """
        with self._lock:
            self.require_owner(client, "configure")
        backend = self.backend
        if not isinstance(backend, LocalBackend):
            raise ControlRefused("configure: the server's controller settings are its own")
        backend.prepare(**settings)
        with self._lock:
            rate_changed = settings.get("rate_hz") not in (None, backend.rate_hz)
            backend.swap()
            if rate_changed:
                self._new_history()


def postures(robot: Robot) -> dict[str, FloatArray]:
    """Named configurations to reset the arm to: the nominal one, the singular ones, mid-range."""
    from robustik.sim.workspace import Workspace

    ws = Workspace(robot, builtin_regions=None)
    found: dict[str, FloatArray] = {"nominal": ws.nominal_q, "mid-range": robot.mid_q()}
    for name in ("wrist", "elbow"):
        try:
            singular = getattr(ws, name)
        except RobustikError:
            singular = None
        if singular is not None:
            found[f"{name} singular"] = singular.q
    zero = np.zeros(robot.n)
    if robot.within_limits(zero):
        found["zero"] = zero
    return found


def scenario_script(robot: Robot, name: str, q_now: FloatArray, rate_hz: float) -> FloatArray:
    """The demo's scenario ``name`` at ``rate_hz``, after an approach from ``q_now`` to its start."""
    from robustik.commands.teleop import approach_path
    from robustik.sim.scenarios import build_scenario

    sc = build_scenario(robot, name, rate_hz=rate_hz)
    lead = (
        approach_path(robot, q_now, sc.q0, rate_hz)
        if np.max(np.abs(q_now - sc.q0)) > 1e-9
        else np.empty((0, 4, 4))
    )
    return np.concatenate([lead, sc.targets])


def format_flags(flags: int) -> str:
    """The flags in words."""
    words = [
        name
        for bit, name in (
            (SPEED_LIMITED, "speed-limited"),
            (LIMIT_CLAMPED, "limit-clamped"),
            (TASK_BOUNDED, "task-bounded"),
            (SINGULAR, "singular"),
            (REJECTED, "rejected"),
        )
        if flags & bit
    ]
    return ", ".join(words) or "exact"


def limit_nearness(robot: Robot, q: FloatArray, margin: float = math.radians(10.0)) -> FloatArray:
    """(n,) how near each joint is to its nearer limit: 0 beyond 2 ``margin``, 1 at the limit.

    ``margin`` is the limit region of the schemes' ramps (10 degrees); continuous joints are 0.
    """
    d = np.minimum(q - robot.lower, robot.upper - q)
    near = np.clip(1.0 - d / (2.0 * margin), 0.0, 1.0)
    return np.where(np.isfinite(d), near, 0.0)
