r"""One control step, compiled, in named stages over named state.

:func:`control_cycle` is the whole step in one compiled call, for every scheme:

1. **command**: check the commanded pose (:func:`~robustik.controller.task.check_command`);
2. **kinematics**: the tip pose, the Jacobian and the joint axes at q, in one walk of the chain;
3. **task**: the pose error and the bounded task step (:func:`~robustik.controller.task.task_step`),
   and the estimate of the command's velocity;
4. **scheme**: the damping and the joint weights
   (:func:`~robustik.schemes.kernel.scheme_update_into`);
5. **bounds**: each joint's interval for its step (:mod:`robustik.controller.bounds`);
6. **solve**: the weighted cost (17) minimised over the box (:mod:`robustik.controller.lsq`),
   aimed at the task step less its predicted bend (:func:`_bend_stage`),
   with the correction of an old error budgeted and braked first; or, for the paper's literal
   method, (17) solved once and scaled uniformly to the speed limits;
7. **redundancy**: a secondary objective in the null space of the free joints
   (:mod:`robustik.controller.redundancy`);
8. **refine**: more Newton steps within the same cycle while the step is exact (undamped and no
   joint held at a bound), towards the command or the cycle's intermediate reference;
9. **guard**: the command is clipped into the limits (rounding only: the bounds already keep it
   there) and never NaN;
10. **commit**: q, the steps and the command become the state; a rejected command commits nothing.

The three buffers are named views (:class:`State`, :class:`Scratch`, :class:`Params`) over flat
arrays the controller owns: the state is what one cycle carries to the next, the scratch is the
cycle's work (never read by the next), the parameters are constants.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple, TypeVar, cast

import numba as nb
import numpy as np
import numpy.typing as npt

from robustik._views import array_at, matrix_view
from robustik.controller.bounds import RELAXED_ACCELERATION, braking_step, step_bounds_into
from robustik.controller.foresight import (
    FORESIGHT,
    P_BEST_S,
    P_BEST_SCORE,
    P_NEAR,
    P_PHASE,
    P_SLOPE,
    PROBE,
    SLOPE_STEP,
    foresight_work_size,
    null_direction_into,
    probe_step,
    project_factored,
    score_into,
)
from robustik.controller.lsq import AT_LOWER, AT_UPPER, FIXED, FREE, bounded_lsq_into, lsq_work_size
from robustik.controller.redundancy import (
    _ROOM,
    LIMIT_BARRIER,
    NO_OBJECTIVE,
    null_work_size,
    objective_gradient_into,
    project_null_into,
)
from robustik.controller.task import (
    NONFINITE_STATE,
    OK,
    bounded_motion_into,
    budget_and_brake,
    check_command,
    command_motion_into,
    free_axis_error_into,
    from_task_frame_into,
    pack_jacobian_into,
    pack_rows_into,
    reference_into,
    task_rows_into,
    task_step,
    to_task_frame_into,
    unpack_rows_into,
)
from robustik.model.kinematics import _chain
from robustik.schemes.equations import JOINT_WEIGHT
from robustik.schemes.kernel import P_CONDITIONING, REGIONS, scheme_update_into, scheme_views
from robustik.spatial import FloatArray, pose_error_into
from robustik.wdls import wdls_into, wdls_work_size

__all__ = [
    "ACCEL_LIMITED",
    "HELD",
    "LIMIT_CLAMPED",
    "RECOVERING",
    "SETTINGS",
    "SOLVER_FLOOR",
    "SPEED_LIMITED",
    "STUCK",
    "TASK_BOUNDED",
    "Params",
    "Scratch",
    "State",
    "address_table",
    "control_cycle",
    "control_cycle_at",
    "int_scratch_size",
    "params_size",
    "params_views",
    "scratch_size",
    "scratch_views",
    "solve_states_of",
    "state_size",
    "state_views",
]

IntArray = npt.NDArray[np.int64]

# Flags of a step (bits of the record's ``flags``).
SPEED_LIMITED = 1
"""A joint's step was held at its speed bound (or, literal method, the step was scaled to it)."""
LIMIT_CLAMPED = 2
"""A joint's step was held by its limit (the braking bound), or clipped at it."""
TASK_BOUNDED = 4
"""The task step was shortened: by the task-speed bounds, or the correction's budget or braking."""
SOLVER_FLOOR = 8
"""A factorisation fell back to the damping floor (exactly singular)."""
HELD = 16
"""Nothing finite came out of the solve: the arm held its position."""
ACCEL_LIMITED = 32
"""A joint's step was held at its acceleration bound."""
STUCK = 64
"""The arm has made no progress towards a still command for a while, held at a limit: the
controller looks for another configuration that reaches it (:meth:`Controller.step`)."""
RECOVERING = 128
"""The step moved the arm towards a recovery configuration instead of along the task."""

# Which bound an interval's end came from (int scratch ``which``), by joint and side.
_BY_SPEED = 1
_BY_ACCELERATION = 2
_BY_LIMIT = 3

# Stop refining where the task error's norm is below this [m and rad together]: a nanometre, four
# orders below any arm's repeatability (0.03-0.1 mm), and what the evaluation counts as exact
# (robustik.sim.EXACT_TOL, for the position and the rotation error each). One Newton step from the
# linear step's error (1e-6 to 1e-5 after a step at 300 Hz) usually gets there (1e-12 to 1e-9),
# where a second would cost a kinematics pass and a solve (about 1 µs) for nothing a servo resolves.
_REFINE_TOL = 1e-9
_ROUNDING_STEP = 1e-12  # of a joint's speed bound: rounding at the end of its interval

# --- settings: constants of the controller, by slot --------------------------------------------
S_MAX_POS = 0  # [m] the task step's position bound per cycle
S_MAX_ROT = 1  # [rad] its rotation bound per cycle
S_REFINE = 2  # Newton steps allowed after the solve
S_BUDGET = 3  # the correction budget, a fraction of the speed limits (0: none)
S_BRAKE = 4  # 2 dt / brake_time (0: no braking)
S_BOUNDED = 5  # 1: the bounded solve; 0: the paper's literal solve and uniform scaling
S_OBJECTIVE = 6  # the redundancy objective (robustik.controller.redundancy)
S_GAIN = 7  # its gain times dt
S_MARGIN = 8  # the limit barrier's width [rad or m]
S_VELOCITY_FILTER = 9  # dt / tau of the command velocity's low-pass filter
S_RATE = 10  # [Hz] the control rate, 1 / dt
S_FORESIGHT = 11  # foresight: gamma, lambda, D, margin, slope gain * dt, mu, recovery gain * dt
S_STUCK_STEPS = 18  # cycles without progress, held at a limit, before STUCK (0: never)
S_TASK_FRAME = 19  # 1: the task's rows in the frame of the controlled link's pose now; 0: the base's
S_CURVATURE = 20  # 1: the bounded solve adds the curvature its model misses (see _curvature_stage)
SETTINGS = 21
"""Entries of ``Params.settings``."""

# --- out: what the last cycle did, by slot ------------------------------------------------------
O_DAMPING = 0
O_REFINED = 1
O_FLAGS = 2
O_SPLIT = 3
O_SOLVES = 4
O_NULL = 5
O_HERE = 6  # the foresight's score of the current configuration
O_BEST = 7  # the best point's distance along the self-motion
O_ROWS = 8  # k, the task's active rows
O_CONVERGED = 9  # 1: the refinement's check found the step exact (within _REFINE_TOL of its target)
O_WEIGHTS = 10  # (4,) the probe's weights (scratch)
O_CURVATURE = 14  # the curvature along the last step that the model misses (see _curvature_stage)
OUT = 15

# --- memory: scalars carried from one cycle to the next ----------------------------------------
M_HAS_COMMAND = 0
M_LEFT_ERROR = 1
M_STUCK = 2  # cycles of the current stuck window (see _stuck_stage)
M_STUCK_ERROR = 3  # the error at the window's start
M_RECOVERING = 4  # 1 while the arm moves to a recovery configuration
M_JACOBIAN = 5  # the rows' signature (_row_signature) when ``State.jacobian`` holds the last step's, else 0
M_BENDS = 6  # how many of ``State.bend``'s two are those of the last steps (0, 1 or 2; see _bend_stage)
M_BEND_ROWS = 7  # the rows' signature they were measured with
MEMORY = 8


class State(NamedTuple):
    """What one cycle carries to the next (written only when a step commits).

    Attributes:
        q: (n,) the joint command.
        dq: (n,) the step applied.
        dq_requested: (n,) the solve's step before the guard (the ramps read its signs).
        command: (4, 4) the previous command.
        memory: (MEMORY,) scalars by slot (``M_*``): whether there is a previous command, whether
            the last step left an error, the stuck watch, the recovery, the Jacobian's rows.
        posture: (n,) the posture objective's reference (the configuration of the last reset).
        velocity: (6,) the command's velocity estimate [m/s; rad/s], low-pass filtered.
        direction: (n,) the self-motion direction of the last cycle (foresight; zeros at first).
        probe: (n + PROBE,) the foresight's probe: its configuration, then its memory
            (:mod:`robustik.controller.foresight`).
        probe_direction: (n,) the probe's self-motion direction.
        anchor: (n,) the configuration after the last step that left no error (foresight: while
            the arm cannot follow the command, its self-motion is pulled back towards it).
        recovery: (n,) the configuration the arm moves to while recovering (memory M_RECOVERING).
        jacobian: (6, n) the task's packed Jacobian at the last step's start (memory M_JACOBIAN).
        bend: (2, 6) what the task's motion of the last two refined steps added to its linear
            model (the last step's first; packed rows, memory M_BENDS): see :func:`_bend_stage`.
    """

    q: FloatArray
    dq: FloatArray
    dq_requested: FloatArray
    command: FloatArray
    memory: FloatArray
    posture: FloatArray
    velocity: FloatArray
    direction: FloatArray
    probe: FloatArray
    probe_direction: FloatArray
    anchor: FloatArray
    recovery: FloatArray
    jacobian: FloatArray
    bend: FloatArray


class Scratch(NamedTuple):
    """The work of one cycle (never read by the next, but for the kinematics at ``q_kin``)."""

    T: FloatArray  # (4, 4) the tip pose at q
    J: FloatArray  # (6, n) the Jacobian at q
    A: FloatArray  # (n, 6) the joint origins and axes at q
    e: FloatArray  # (6,) the pose error
    f: FloatArray  # (6,) the command's motion over the cycle
    fb: FloatArray  # (6,) f bounded (when the task step is split)
    dx: FloatArray  # (6,) the task step
    dq_f: FloatArray  # (n,) the joint step of f' alone
    q_next: FloatArray  # (n,) the new q before it commits
    dq: FloatArray  # (n,) the new step
    dq_requested: FloatArray  # (n,) the solve's step
    lo: FloatArray  # (n,) the step bounds
    hi: FloatArray
    zlo: FloatArray  # (n,) the bounds of the scaled step z = dq / wq
    zhi: FloatArray
    z: FloatArray
    G: FloatArray  # (7, n) the weighted Jacobian Wx J Wq (and the curvature row, see _bounded_solve)
    b: FloatArray  # (7,) Wx dx (and 0)
    grad: FloatArray  # (n,) the redundancy objective's gradient
    direction: FloatArray  # (n,) the null-space step
    extra: FloatArray  # (n,) a refinement step
    Tr: FloatArray  # (4, 4) the cycle's intermediate reference pose
    e2: FloatArray  # (6,) the refinement's error
    out: FloatArray  # (OUT,) what the cycle did
    wdls_work: FloatArray
    lsq_work: FloatArray
    null_work: FloatArray
    candidate: FloatArray  # (n,) a configuration the foresight scores
    T2: FloatArray  # (4, 4) and (6, n): its pose and Jacobian
    J2: FloatArray
    unit: FloatArray  # (n,)
    foresight_work: FloatArray
    # The task's k active rows, packed (first k rows or entries; see robustik.controller.task):
    Jt: FloatArray  # (6, n) the task Jacobian (in the task frame)
    J2t: FloatArray  # (6, n) that of the foresight's configuration, then of the refinement's
    wk: FloatArray  # (6,) the rows' weights
    ek: FloatArray  # (6,) the task error
    dxk: FloatArray  # (6,) the task step
    fbk: FloatArray  # (6,) the bounded command motion
    vk: FloatArray  # (6,) the command's velocity estimate in the task frame
    v2k: FloatArray  # (6,) the same at the foresight's configuration
    e2k: FloatArray  # (6,) the refinement's error (before it, the bend's prediction)
    rows: FloatArray  # (6,) the rows' indices among the six
    # Six-entry vectors in the task frame, zeros in the inactive rows:
    et: FloatArray  # (6,) the task error
    ft: FloatArray  # (6,) the command's motion
    dxb: FloatArray  # (6,) the task step in the base frame (the reference pose)
    # T, J and A are the kinematics at this configuration (NaN: at none). The refinement's last
    # evaluation is usually at the configuration the step commits to: the next cycle starts from it.
    q_kin: FloatArray  # (n,)
    qd: FloatArray  # (n,) the committed step as a joint velocity, dq * rate (read by step_into)


class Params(NamedTuple):
    """The controller's constants."""

    lower: FloatArray  # (n,) joint limits
    upper: FloatArray
    max_step: FloatArray  # (n,) speed limits times dt
    max_change: FloatArray  # (n,) acceleration limits times dt^2 (inf: none)
    wx: FloatArray  # (6,) task weights
    settings: FloatArray  # (SETTINGS,)
    ones: FloatArray  # (n,) ones
    mask: FloatArray  # (6,) the task's row weights (0: not part of the task)


_TASK_VECTORS = 11  # the six-entry vectors of the task at the end of the scratch


@nb.njit(cache=True)
def state_size(n: int) -> int:
    """Length of the state buffer for n joints."""
    return 15 * n + 16 + MEMORY + 6 + PROBE + 12


@nb.njit(cache=True)
def scratch_size(n: int) -> int:
    """Length of the scratch buffer for n joints."""
    work = wdls_work_size(6, n) + lsq_work_size(7, n) + null_work_size(6, n) + foresight_work_size(n)
    return 16 * 3 + 6 * n * 4 + n + 6 * 6 + 1 + 16 * n + OUT + work + 12 * n + _TASK_VECTORS * 6


def params_size(n: int) -> int:
    """Length of the parameter buffer for n joints."""
    return 5 * n + 12 + SETTINGS


def int_scratch_size(n: int) -> int:
    """Length of the int64 scratch: states, an index, the bounds' makers, zeros, the last solve's states.

    The solve's states, an index, which bound made each end of each joint's interval, zeros (every
    variable free), and the states the last cycle's bounded solve ended with (the next one's warm
    start).
    """
    return 6 * n


def solve_states_of(iscratch: IntArray) -> IntArray:
    """The view of the int scratch that holds the states the last cycle's bounded solve ended with."""
    n = iscratch.shape[0] // 6
    return iscratch[5 * n :]


@nb.njit(cache=True, inline="always")
def state_views(buffer: FloatArray, n: int) -> State:
    """The named views of a state buffer."""
    o = 0
    q = buffer[o : o + n]
    dq = buffer[o + n : o + 2 * n]
    dq_req = buffer[o + 2 * n : o + 3 * n]
    o += 3 * n
    command = matrix_view(buffer[o : o + 16], 4, 4)
    o += 16
    memory = buffer[o : o + MEMORY]
    o += MEMORY
    posture = buffer[o : o + n]
    o += n
    velocity = buffer[o : o + 6]
    o += 6
    direction = buffer[o : o + n]
    o += n
    probe = buffer[o : o + n + PROBE]
    o += n + PROBE
    probe_direction = buffer[o : o + n]
    o += n
    anchor = buffer[o : o + n]
    o += n
    recovery = buffer[o : o + n]
    o += n
    jacobian = matrix_view(buffer[o : o + 6 * n], 6, n)
    o += 6 * n
    bend = matrix_view(buffer[o : o + 12], 2, 6)
    return State(
        q,
        dq,
        dq_req,
        command,
        memory,
        posture,
        velocity,
        direction,
        probe,
        probe_direction,
        anchor,
        recovery,
        jacobian,
        bend,
    )


@nb.njit(cache=True, inline="always")
def scratch_views(buffer: FloatArray, n: int) -> Scratch:
    """The named views of a scratch buffer."""
    o = 0
    T = matrix_view(buffer[o : o + 16], 4, 4)
    o += 16
    Tr = matrix_view(buffer[o : o + 16], 4, 4)
    o += 16
    J = matrix_view(buffer[o : o + 6 * n], 6, n)
    o += 6 * n
    A = matrix_view(buffer[o : o + 6 * n], n, 6)
    o += 6 * n
    G = matrix_view(buffer[o : o + 7 * n], 7, n)
    o += 7 * n
    e = buffer[o : o + 6]
    f = buffer[o + 6 : o + 12]
    fb = buffer[o + 12 : o + 18]
    dx = buffer[o + 18 : o + 24]
    b = buffer[o + 24 : o + 31]
    e2 = buffer[o + 31 : o + 37]
    o += 37
    vecs = matrix_view(buffer[o : o + 16 * n], 16, n)
    o += 16 * n
    T2 = matrix_view(buffer[o : o + 16], 4, 4)
    o += 16
    J2 = matrix_view(buffer[o : o + 6 * n], 6, n)
    o += 6 * n
    out = buffer[o : o + OUT]
    o += OUT
    w1 = wdls_work_size(6, n)
    w2 = lsq_work_size(7, n)
    wdls_work = buffer[o : o + w1]
    lsq_work = buffer[o + w1 : o + w1 + w2]
    w3 = null_work_size(6, n)
    null_work = buffer[o + w1 + w2 : o + w1 + w2 + w3]
    w4 = foresight_work_size(n)
    foresight_work = buffer[o + w1 + w2 + w3 : o + w1 + w2 + w3 + w4]
    o += w1 + w2 + w3 + w4
    Jt = matrix_view(buffer[o : o + 6 * n], 6, n)
    J2t = matrix_view(buffer[o + 6 * n : o + 12 * n], 6, n)
    o += 12 * n
    t = matrix_view(buffer[o : o + _TASK_VECTORS * 6], _TASK_VECTORS, 6)
    return Scratch(
        T, J, A, e, f, fb, dx, vecs[0], vecs[1], vecs[2], vecs[3], vecs[4], vecs[5], vecs[6], vecs[7],
        vecs[8], G, b, vecs[9], vecs[10], vecs[11], Tr, e2, out, wdls_work, lsq_work, null_work,
        vecs[12], T2, J2, vecs[13], foresight_work,
        Jt, J2t, t[0], t[1], t[2], t[3], t[4], t[5], t[6], t[7], t[8], t[9], t[10], vecs[14],
        vecs[15],
    )  # fmt: skip


@nb.njit(cache=True, inline="always")
def params_views(buffer: FloatArray, n: int) -> Params:
    """The named views of a parameter buffer."""
    return Params(
        buffer[:n], buffer[n : 2 * n], buffer[2 * n : 3 * n], buffer[3 * n : 4 * n],
        buffer[4 * n : 4 * n + 6], buffer[4 * n + 6 : 4 * n + 6 + SETTINGS],
        buffer[4 * n + 6 + SETTINGS : 5 * n + 6 + SETTINGS],
        buffer[5 * n + 6 + SETTINGS : 5 * n + 12 + SETTINGS],
    )  # fmt: skip


# --- stages ---------------------------------------------------------------------------------------


@nb.njit(cache=True, inline="always")
def _task_stage(Tt: FloatArray, st: State, sc: Scratch, pr: Params) -> int:
    """Pose error, command motion, the task's rows, task step; the flags so far.

    ``sc.e`` and ``sc.f`` are the full pose error and the command's motion in the base frame;
    ``sc.et``, ``sc.ft``, ``sc.fb`` and ``sc.dx`` the same in the task frame with zeros in the
    inactive rows; the k active rows (``sc.out[O_ROWS]``) are packed into ``sc.Jt``, ``sc.wk``,
    ``sc.ek``, ``sc.dxk``, ``sc.fbk`` and ``sc.vk`` (the command's velocity estimate).
    """
    pose_error_into(Tt, sc.T, sc.e)
    has = st.memory[M_HAS_COMMAND] != 0.0
    command_motion_into(Tt, st.command, has, sc.f)
    s = pr.settings
    tool = s[S_TASK_FRAME] != 0.0
    k = task_rows_into(pr.mask, pr.wx, sc.rows, sc.wk)
    sc.out[O_ROWS] = k
    to_task_frame_into(sc.T, tool, pr.mask, sc.e, sc.et)
    free_axis_error_into(sc.T, Tt, tool, pr.mask, sc.et)
    to_task_frame_into(sc.T, tool, pr.mask, sc.f, sc.ft)
    shortened, split = task_step(
        sc.et, sc.ft, st.memory[M_LEFT_ERROR] != 0.0, s[S_MAX_POS], s[S_MAX_ROT], sc.fb, sc.dx
    )
    sc.out[O_SPLIT] = 1.0 if split else 0.0
    pack_jacobian_into(sc.T, tool, sc.J, sc.rows, k, sc.Jt)
    pack_rows_into(sc.et, sc.rows, k, sc.ek)
    pack_rows_into(sc.dx, sc.rows, k, sc.dxk)
    pack_rows_into(sc.fb, sc.rows, k, sc.fbk)
    to_task_frame_into(sc.T, tool, pr.mask, st.velocity, sc.e2)  # (e2: scratch until the refinement)
    pack_rows_into(sc.e2, sc.rows, k, sc.vk)
    return TASK_BOUNDED if shortened else 0


@nb.njit(cache=True, inline="always")
def _bounds_stage(st: State, sc: Scratch, pr: Params, which: IntArray) -> int:
    """Each joint's step interval, and which bound made each end (``which``: lower ends, then upper)."""
    n = st.q.shape[0]
    flags = step_bounds_into(st.q, st.dq, pr.lower, pr.upper, pr.max_step, pr.max_change, sc.lo, sc.hi)
    for i in range(n):
        v = pr.max_step[i]
        a = pr.max_change[i]
        which[i] = (
            _BY_SPEED if sc.lo[i] <= -v else (_BY_ACCELERATION if sc.lo[i] <= st.dq[i] - a else _BY_LIMIT)
        )
        which[n + i] = (
            _BY_SPEED if sc.hi[i] >= v else (_BY_ACCELERATION if sc.hi[i] >= st.dq[i] + a else _BY_LIMIT)
        )
    return ACCEL_LIMITED if flags & RELAXED_ACCELERATION else 0


@nb.njit(cache=True, inline="always")
def _unbounded_solve(sc: Scratch, pr: Params, wq: FloatArray, damping: float, st: State) -> int:
    """(17) without bounds into ``sc.dq_requested``, the correction budgeted and braked; flags."""
    flags = 0
    n = wq.shape[0]
    k = int(sc.out[O_ROWS])
    Jk, wk, dxk = sc.Jt[:k], sc.wk[:k], sc.dxk[:k]
    code = wdls_into(Jk, dxk, wk, wq, damping, sc.extra, False, sc.dq_requested, sc.wdls_work)
    if code < 0:
        for i in range(n):
            sc.dq_requested[i] = math.nan
        return HELD
    if code == 1:
        flags |= SOLVER_FLOOR
    s = pr.settings
    budget = s[S_BUDGET]
    split = sc.out[O_SPLIT] != 0.0
    brake = s[S_BRAKE] if split else 0.0  # braking acts on an error left from before
    over = brake > 0.0
    for i in range(n):
        if budget > 0.0 and abs(sc.dq_requested[i]) > budget * pr.max_step[i]:
            over = True
    if over:
        if not split:  # the command's motion, bounded, for the budget to leave alone
            bounded_motion_into(sc.ft, sc.fb, s[S_MAX_POS], s[S_MAX_ROT])
            pack_rows_into(sc.fb, sc.rows, k, sc.fbk)
        if budget_and_brake(
            sc.ek[:k], dxk, sc.fbk[:k], sc.dq_f, wk, wq, sc.dq_requested, pr.max_step, sc.wdls_work,
            budget, brake,
        ):  # fmt: skip
            flags |= TASK_BOUNDED
            unpack_rows_into(dxk, sc.rows, k, sc.dx)
    return flags


@nb.njit(cache=True, inline="always")
def _bounded_solve(
    sc: Scratch,
    pr: Params,
    wq: FloatArray,
    damping: float,
    state: IntArray,
    index: IntArray,
    reference: FloatArray,
    previous: FloatArray,
    factored: bool,
    warm: IntArray,
) -> int:
    """The weighted cost (17) minimised over the box, into ``sc.z`` and ``sc.dq_requested``; flags.

    Where the model misses curvature along the last step ``previous`` (``sc.out[O_CURVATURE]``
    > 0, :func:`_curvature_stage`), the cost gains that curvature along it: one more row.

    With a reference ``v`` (the previous step's motion along the self-motion, foresight; zeros
    otherwise) the form (18): ``z = v + z'`` with the least ``z'``, so that a motion along the
    self-motion continues from one cycle to the next instead of being dropped by the least-norm
    solution (which would ask the joints for that motion's change within one cycle).

    ``factored``: the foresight's direction was found this cycle on the factor of the same task
    rows (:func:`~robustik.controller.foresight.null_direction_into`), ``G G^T`` with these
    weights: undamped and without the curvature's row, the solve's first factorization is that one.

    ``warm``: the states the last cycle's solve ended with; the search starts from them where the
    unconstrained minimiser is outside the box (:func:`~robustik.controller.lsq.bounded_lsq_into`),
    and they are replaced by this solve's.
    """
    n = wq.shape[0]
    k = int(sc.out[O_ROWS])
    for i in range(k):
        w = sc.wk[i]
        s = sc.dxk[i]
        for j in range(n):
            sc.G[i, j] = w * sc.Jt[i, j] * wq[j]
            s -= sc.Jt[i, j] * wq[j] * reference[j]
        sc.b[i] = w * s
    for j in range(n):
        sc.zlo[j] = sc.lo[j] / wq[j] - reference[j]
        sc.zhi[j] = sc.hi[j] / wq[j] - reference[j]
    rows = k
    m = sc.out[O_CURVATURE]
    if m > 0.0:  # the curvature the model misses along the last step d: the row sqrt(m) d^T / |d|
        norm = 0.0
        for j in range(n):
            norm += previous[j] * previous[j]
        c = math.sqrt(m / norm)
        s = 0.0
        for j in range(n):
            sc.G[k, j] = c * previous[j] * wq[j]
            s -= sc.G[k, j] * reference[j]
        sc.b[k] = s
        rows = k + 1
    G, b = sc.G[:rows], sc.b[:rows]
    shared = factored and damping == 0.0 and rows == k  # (factored: a redundant arm, n > k)
    if shared:  # (the same sums in the same order: bit for bit the factor the solve would form)
        m = max(k, n)
        for i in range(k * k):
            sc.lsq_work[m * m + i] = sc.foresight_work[k * n + k * k + i]
    solves = bounded_lsq_into(G, b, damping, sc.zlo, sc.zhi, sc.z, state, index, sc.lsq_work, shared, warm)
    sc.out[O_SOLVES] = solves
    for j in range(n):
        warm[j] = state[j] if solves > 0 else FREE
    for j in range(n):
        sc.z[j] += reference[j]
        sc.zlo[j] += reference[j]
        sc.zhi[j] += reference[j]
    if solves < 0:
        for j in range(n):
            sc.dq_requested[j] = math.nan
        return HELD
    for j in range(n):
        sc.dq_requested[j] = wq[j] * sc.z[j]
    return 0


@nb.njit(cache=True, inline="always")
def _self_motion_stage(
    st: State, sc: Scratch, pr: Params, wq: FloatArray, every: IntArray, index: IntArray, redundant: bool
) -> None:
    """The self-motion the solve continues, ``sc.dq_f``, and the foresight's direction ``sc.direction``.

    ``sc.dq_f`` (scaled variables) is the previous step's part in the null space of the task now
    (zero unless ``redundant``); ``sc.direction`` the unit joint-space self-motion direction, kept
    continuous from cycle to cycle (foresight only; zero otherwise).
    """
    n = wq.shape[0]
    k = int(sc.out[O_ROWS])
    for j in range(n):
        sc.dq_f[j] = 0.0
        sc.direction[j] = 0.0
    if not redundant:
        return
    if int(pr.settings[S_OBJECTIVE]) != FORESIGHT:
        for i in range(k):
            for j in range(n):
                sc.G[i, j] = sc.wk[i] * sc.Jt[i, j] * wq[j]
        for j in range(n):
            sc.unit[j] = st.dq[j] / wq[j]
        # (the factor stays in null_work for the objective's projection in _redundancy_stage: the
        # bounded solve writes the same task rows of G again, and every variable is free in both)
        project_null_into(sc.G[:k], every, sc.unit, sc.dq_f, index, sc.null_work)
        return
    # Foresight: the direction and the previous step's part along the null space, on one factor.
    found = null_direction_into(
        sc.Jt[:k], sc.wk[:k], wq, st.direction, sc.direction, sc.unit, sc.foresight_work
    )
    for j in range(n):
        sc.unit[j] = st.dq[j] / wq[j]
    project_factored(k, n, sc.foresight_work, sc.unit, sc.dq_f)
    if not found:
        for j in range(n):
            sc.direction[j] = 0.0
        return
    norm = 0.0
    for j in range(n):
        st.direction[j] = sc.direction[j]  # (state, but only a direction: kept even if rejected)
        sc.direction[j] *= wq[j]
        norm += sc.direction[j] * sc.direction[j]
    norm = math.sqrt(norm)
    for j in range(n):
        sc.direction[j] /= norm


@nb.njit(cache=True, inline="always")
def _redundancy_stage(
    frames: FloatArray,
    Tt: FloatArray,
    st: State,
    sc: Scratch,
    pr: Params,
    wq: FloatArray,
    every: IntArray,
    index: IntArray,
) -> None:
    """The secondary objective's step along the self-motion (bounded solve only).

    The objective asks for a motion ``u`` in the null space of the task (gradient objectives: the
    projected gradient at ``gain``; foresight: a speed along its direction). The solve has already
    continued the previous step's self-motion ``v`` (``sc.dq_f``); the step adds the change
    ``u - v``, shortened so that no joint's part of it exceeds the acceleration limit, and then so
    that the whole step stays in the box.
    """
    s = pr.settings
    kind = int(s[S_OBJECTIVE])
    sc.out[O_NULL] = 0.0
    n = wq.shape[0]
    k = int(sc.out[O_ROWS])
    if kind == NO_OBJECTIVE or n <= k:
        return
    u = sc.grad  # (n,) the wanted self-motion, scaled variables
    if kind == FORESIGHT:
        speed = _foresight_stage(frames, Tt, st, sc, pr, wq)
        for j in range(n):
            u[j] = speed * sc.direction[j] / wq[j]
    else:
        objective_gradient_into(kind, st.q, st.posture, pr.lower, pr.upper, s[S_MARGIN], sc.candidate)
        for j in range(n):
            sc.candidate[j] *= -s[S_GAIN] * wq[j]
        # (G's task rows and the free set are those the self-motion stage factored: see there)
        if project_null_into(sc.G[:k], every, sc.candidate, u, index, sc.null_work, True) <= k:
            return
    change = sc.candidate
    f = 1.0
    for j in range(n):
        change[j] = u[j] - sc.dq_f[j]
        c = abs(change[j]) * wq[j]
        if c > pr.max_change[j]:
            f = min(f, pr.max_change[j] / c)
    t = 1.0
    for j in range(n):
        d = f * change[j]
        change[j] = d
        if d > 0.0 and sc.z[j] + d > sc.zhi[j]:
            t = min(t, max(sc.zhi[j] - sc.z[j], 0.0) / d)
        elif d < 0.0 and sc.z[j] + d < sc.zlo[j]:
            t = min(t, max(sc.z[j] - sc.zlo[j], 0.0) / -d)
    if t < 1.0:
        t *= _ROOM  # leave the refinement some room
    speed = 0.0
    for j in range(n):
        sc.z[j] = min(max(sc.z[j] + t * change[j], sc.zlo[j]), sc.zhi[j])
        sc.dq_requested[j] = wq[j] * sc.z[j]
        speed += (wq[j] * (sc.dq_f[j] + t * change[j])) ** 2
    sc.out[O_NULL] = math.sqrt(speed) * s[S_RATE]  # the self-motion's speed [rad/s]


_SLOPE_CYCLES = 4
"""The foresight's local slope scores one of ``q +- h n`` every this many cycles, the two in turn (a
score costs a walk of the chain and a factorization, about 1 us of a 7-joint step), and the slope in
use ramps to each new estimate over the cycles until the next, instead of jumping to it: the
self-motion's speed then changes linearly between scores, which keeps the step's bend predictable
(:func:`_bend_stage`). On the tuning set's 7-joint arms (120 exact paths, 20 per arm and seed, with
the bend's prediction) every second cycle without the ramp and every fourth with it failed the same
number of paths, arm by arm and seed by seed: 20 of 120 above 1 mm for the full pose, 8 of 100 for
the position and axis and 27 of 100 for the position alone (with the UR arms). Of the exact steps of
the tuning set's Panda, TIAGo and Baxter arms (five paths each), every second without the ramp let
2.5-4.1 % skip their Newton step, every fourth with it 36-57 %."""


@nb.njit(cache=True, inline="always")
def _foresight_stage(
    frames: FloatArray, Tt: FloatArray, st: State, sc: Scratch, pr: Params, wq: FloatArray
) -> float:
    """The speed [rad per step] the foresight wants along the self-motion direction ``sc.direction``.

    Down the local slope of the score (``slope_gain``), and, with the probe (``gain`` > 0), towards
    the best point it found when that point beats the current configuration by the margin; while
    the last step left an error, back towards the anchor and away from the limits instead.
    """
    n = st.q.shape[0]
    s = pr.settings
    norm = 0.0
    for j in range(n):
        norm += sc.direction[j] * sc.direction[j]
    if norm == 0.0:
        return 0.0
    vmax = sc.extra  # (n,) the speed and acceleration limits, from the step bounds
    amax = sc.grad
    rate = s[S_RATE]
    for j in range(n):
        vmax[j] = pr.max_step[j] * rate
        amax[j] = pr.max_change[j] * rate * rate
    weights = s[S_FORESIGHT : S_FORESIGHT + 3]
    margin = s[S_FORESIGHT + 3]
    probe_weights = sc.out[O_WEIGHTS : O_WEIGHTS + 4]
    for i in range(3):
        probe_weights[i] = weights[i]
    probe_weights[3] = s[S_FORESIGHT + 5]
    A0 = sc.A[:0]
    mem = st.probe[n:]
    k = int(sc.out[O_ROWS])
    tool = s[S_TASK_FRAME] != 0.0
    # The probe walks the full pose's self-motion: not for a task of fewer rows or in the tool frame.
    far = s[S_GAIN] > 0.0 and k == 6 and not tool
    here = math.nan  # the current configuration's score: the probe's steering needs it
    if far:
        # The self-motion stage left the factor of these rows with the joint weights in the work;
        # with every weight 1 it is the score's own (the same sums in the same order).
        unweighted = True
        for j in range(n):
            if wq[j] != 1.0:
                unweighted = False
        here = score_into(
            st.q, sc.Jt[:k], sc.vk[:k], sc.wk[:k], pr.lower, pr.upper, vmax, amax, weights, pr.ones,
            sc.foresight_work, unweighted,
        )  # fmt: skip
    if far:
        probe_step(
            frames, Tt, st.q, st.direction, st.probe, st.velocity, sc.wk, pr.lower, pr.upper, vmax, amax,
            probe_weights, pr.ones, sc.T2, sc.J2, A0, sc.e2, st.probe_direction, sc.unit, sc.foresight_work,
        )  # fmt: skip
    # The local slope: one of q +- h n scored every _SLOPE_CYCLES cycles, in turn (the other kept).
    count = int(mem[P_PHASE])
    fresh = count % _SLOPE_CYCLES == 0
    scored = not fresh  # (a cycle that scores uses the slope only if its score came out)
    if fresh:
        phase = count // _SLOPE_CYCLES
        side = 1.0 if phase == 0 else -1.0
        for j in range(n):
            sc.candidate[j] = st.q[j] + side * SLOPE_STEP * sc.direction[j]
        if not _chain(frames, sc.candidate, sc.T2, sc.J2, A0):
            pack_jacobian_into(sc.T2, tool, sc.J2, sc.rows, k, sc.J2t)
            to_task_frame_into(sc.T2, tool, pr.mask, st.velocity, sc.v2k)
            pack_rows_into(sc.v2k, sc.rows, k, sc.v2k)  # (in place: rows only move forwards)
            mem[P_NEAR + phase] = score_into(
                sc.candidate, sc.J2t[:k], sc.v2k[:k], sc.wk[:k], pr.lower, pr.upper, vmax, amax, weights,
                pr.ones, sc.foresight_work, False,
            )  # fmt: skip
            scored = True
    local = 0.0
    plus, minus = mem[P_NEAR], mem[P_NEAR + 1]
    if scored and math.isfinite(plus) and math.isfinite(minus):
        local = -(plus - minus) / (2.0 * SLOPE_STEP)  # -dS/ds
    if fresh:  # (a ramp to the new estimate over the cycles until the next one)
        mem[P_SLOPE + 1] = (local - mem[P_SLOPE]) / _SLOPE_CYCLES
    mem[P_SLOPE] += mem[P_SLOPE + 1]
    local = mem[P_SLOPE]
    mem[P_PHASE] = float((count + 1) % (2 * _SLOPE_CYCLES))
    best = 0 if mem[P_BEST_SCORE] <= mem[P_BEST_SCORE + 1] else 1
    best_score = mem[P_BEST_SCORE + best]
    target = mem[P_BEST_S + best]
    sc.out[O_HERE] = here
    sc.out[O_BEST] = local
    steer = far and best_score < here * (1.0 - margin) - 1e-3 and target != 0.0
    # [rad per step along n]: towards the best far point, and down the local slope; while the arm
    # does not follow the command (an error left from before), back towards the anchor instead.
    if st.memory[M_LEFT_ERROR] != 0.0:
        # Towards the anchor, and away from the limits (a barrier of the foresight's width D).
        barrier = sc.unit
        objective_gradient_into(LIMIT_BARRIER, st.q, st.posture, pr.lower, pr.upper, weights[2], barrier)
        offset = 0.0
        push = 0.0
        for j in range(n):
            offset += sc.direction[j] * (st.q[j] - st.anchor[j])
            push += sc.direction[j] * barrier[j]
        return float(-s[S_FORESIGHT + 6] * (offset + weights[2] * weights[2] * push))
    return float((s[S_GAIN] * target if steer else 0.0) + s[S_FORESIGHT + 4] * local)


_STILL_LINEAR = 0.01  # [m/s] a command slower than this (and than _STILL_ANGULAR) counts as still
_STILL_ANGULAR = 0.05  # [rad/s]
_STUCK_POS = 1e-4  # [m] errors below these are not stuck
_STUCK_ROT = 1e-3  # [rad]
_STUCK_PROGRESS = 0.9  # an error that falls below this fraction of the window's start is progress
_ARRIVED = 1e-4  # [rad or m] the recovery is done within this of its configuration


@nb.njit(cache=True, inline="always")
def _row_signature(sc: Scratch, k: int) -> float:
    """A number > 0 that tells the task's active rows apart (1 plus a bit per row)."""
    s = 1
    for i in range(k):
        s += 2 << int(sc.rows[i])  # (a shift: a power of two costs tens of ns)
    return float(s)


@nb.njit(cache=True, inline="always")
def _curvature_stage(st: State, sc: Scratch, k: int) -> float:
    """The curvature along the last step that the Gauss-Newton model leaves out, where it is positive.

    The cost ``||W_x e(q)||^2 / 2`` has the Hessian ``J^T W_x^2 J - sum_i (W_x^2 e)_i H_i`` (``H_i``
    the second derivative of task row i); the solve keeps the first term only, which misses the
    second where the error is large (an unreachable command: there the model's curvature vanishes
    at the stretched configuration while the cost's does not, and the steps overshoot it back and
    forth). Along the last step ``d`` (from the last q to this one) ``H_i [d, d]`` is
    ``((J - J_last) d)_i`` to second order, so the missing curvature per unit step is
    ``-(W_x^2 e)^T (J - J_last) d / |d|^2``, with e the error the last step left. Returns it when
    positive (the model too flat there: the solve adds what it misses along d), else 0.
    """
    n = st.q.shape[0]
    dd = 0.0
    for j in range(n):
        dd += st.dq[j] * st.dq[j]
    if not dd > 0.0:
        return 0.0
    m = 0.0
    for i in range(k):
        r = int(sc.rows[i])
        w = sc.wk[i]
        s = 0.0
        for j in range(n):
            s += (sc.Jt[i, j] - st.jacobian[i, j]) * st.dq[j]
        m -= w * w * (sc.et[r] - sc.ft[r]) * s
    m /= dd
    return m if 0.0 < m < math.inf else 0.0  # (an overflow adds nothing: the box still holds)


@nb.njit(cache=True, inline="always")
def _still(sc: Scratch, pr: Params) -> bool:
    """Whether the command's motion over this cycle is slower than the still thresholds."""
    f = sc.ft  # the task's part of the command's motion
    rate = pr.settings[S_RATE]
    lin = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]) * rate
    ang = math.sqrt(f[3] * f[3] + f[4] * f[4] + f[5] * f[5]) * rate
    return bool(lin < _STILL_LINEAR and ang < _STILL_ANGULAR)


@nb.njit(cache=True, inline="always")
def _recovery_stage(st: State, sc: Scratch, pr: Params) -> int:
    """Move each joint towards the recovery configuration within its bounds, braking to arrive; flags.

    Each joint treats the recovery value as a limit to stop at (:func:`braking_step`), so it
    arrives at rest.
    """
    n = st.q.shape[0]
    for i in range(n):
        d = st.recovery[i] - st.q[i]
        step = braking_step(abs(d), pr.max_change[i])
        step = step if d >= 0.0 else -step
        sc.dq_requested[i] = min(max(step, sc.lo[i]), sc.hi[i])
        sc.dq[i] = sc.dq_requested[i]
    return RECOVERING


@nb.njit(cache=True, inline="always")
def _stuck_stage(st: State, sc: Scratch, pr: Params, flags: int) -> int:
    """Watch for a still command the arm does not reach, held at a limit without progress; flags.

    Over windows of ``S_STUCK_STEPS`` cycles: when the command is still, the pose error above
    0.1 mm or 1 mrad, a joint held by its limit and the error at the window's end not below 90 %
    of its start (slower than an exponential convergence with a time constant of about ten
    windows), the flag STUCK is raised (once per window). The recovery ends when the arm is at
    its configuration, or when the command moves.
    """
    n = st.q.shape[0]
    mem = st.memory
    if mem[M_RECOVERING] != 0.0:
        arrived = True
        for i in range(n):
            if abs(sc.q_next[i] - st.recovery[i]) > _ARRIVED:
                arrived = False
        if arrived or not _still(sc, pr):
            mem[M_RECOVERING] = 0.0
        return 0
    steps = pr.settings[S_STUCK_STEPS]
    e = sc.et  # the task's error (zeros in its inactive rows)
    pos = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
    rot = math.sqrt(e[3] * e[3] + e[4] * e[4] + e[5] * e[5])
    err = pos + rot
    watching = steps > 0.0 and (flags & LIMIT_CLAMPED) != 0 and (pos > _STUCK_POS or rot > _STUCK_ROT)
    if not watching or not _still(sc, pr):
        mem[M_STUCK] = 0.0
        return 0
    if mem[M_STUCK] == 0.0:
        mem[M_STUCK_ERROR] = err
    mem[M_STUCK] += 1.0
    if mem[M_STUCK] < steps:
        return 0
    mem[M_STUCK] = 0.0
    return STUCK if err > _STUCK_PROGRESS * mem[M_STUCK_ERROR] else 0


@nb.njit(cache=True, inline="always")
def _scale_stage(st: State, sc: Scratch, pr: Params) -> int:
    """The paper's literal safety: the step scaled uniformly to the speed limits; flags."""
    n = st.q.shape[0]
    scale = 1.0
    for i in range(n):
        ratio = abs(sc.dq_requested[i]) / pr.max_step[i]
        if ratio > scale:
            scale = ratio
    for i in range(n):
        sc.dq[i] = sc.dq_requested[i] / scale
    return SPEED_LIMITED if scale > 1.0 else 0


_BEND_MAX = 1e-4
"""[m and rad together] The largest prediction of :func:`_bend_stage` that is used: a step's bend is
about half its square times the arm's curvature (1e-6 to 1e-5 at 300 Hz); one larger than this
comes from an unusual step, and the next step's is not predicted from it."""


@nb.njit(cache=True, inline="always")
def _bend_stage(st: State, sc: Scratch, k: int) -> bool:
    """Take the predicted bend of the step out of its task step ``sc.dxk``; whether it did.

    The task's motion over a step is not its linear model ``J dq``: it is ``J dq + p`` with the bend
    ``p`` about half ``dq``'s square times the curvature (1e-6 to 1e-5 after a step at 300 Hz),
    which the refinement's Newton step removes at the cost of a kinematics pass and a solve. Along
    a smooth command the bend changes little from one step to the next, so the last two refined
    steps' (:func:`_commit_stage`) extrapolate to this one's: the solve aims at ``dx - p`` instead,
    and where the prediction is within the refinement's tolerance the first check finds the step
    exact, with no Newton step. A poor prediction costs nothing but that Newton step, which
    corrects it as it corrects the linear model's error.
    """
    count = int(st.memory[M_BENDS])
    if count == 0 or st.memory[M_BEND_ROWS] != _row_signature(sc, k):
        return False
    norm = 0.0
    for i in range(k):
        p = st.bend[0, i]
        if count > 1:
            p += st.bend[0, i] - st.bend[1, i]  # (linear in time: the bend's change continues)
        sc.e2k[i] = p
        norm += p * p
    if not norm <= _BEND_MAX * _BEND_MAX:
        return False
    for i in range(k):
        sc.dxk[i] -= sc.e2k[i]
    return True


@nb.njit(cache=True, inline="always")
def _refine_stage(
    frames: FloatArray,
    Tt: FloatArray,
    st: State,
    sc: Scratch,
    pr: Params,
    wq: FloatArray,
    state: IntArray,
    index: IntArray,
    A: FloatArray,
) -> int:
    """Newton steps within the cycle while the step is exact; the number taken.

    ``sc.dq`` is the step so far. The bounded solve's refinement is itself bounded: the least
    correction within what the box leaves of each joint's interval (so a step at the edge of its
    acceleration bound is still refined, along the joints that have room); the literal method's
    is kept only when the whole step stays within the speed limits and inside the joint limits.
    """
    n = st.q.shape[0]
    refine = int(pr.settings[S_REFINE])
    if refine <= 0:
        return 0
    tool = pr.settings[S_TASK_FRAME] != 0.0
    k = int(sc.out[O_ROWS])
    target = Tt
    if sc.out[O_SPLIT] != 0.0 or int(sc.out[O_FLAGS]) & TASK_BOUNDED:
        from_task_frame_into(sc.T, tool, sc.dx, sc.dxb)
        reference_into(sc.T, sc.dxb, sc.Tr)
        target = sc.Tr
    bounded = pr.settings[S_BOUNDED] != 0.0
    refined = 0
    for i in range(n):
        sc.q_next[i] = st.q[i] + sc.dq[i]
    while refined < refine:
        # (the joint axes A only where the scheme reads them, for the next cycle: see Scratch.q_kin)
        sc.q_kin[0] = math.nan
        if _chain(frames, sc.q_next, sc.T, sc.J, A):
            break
        for i in range(n):
            sc.q_kin[i] = sc.q_next[i]
        pose_error_into(target, sc.T, sc.e2)
        to_task_frame_into(sc.T, tool, pr.mask, sc.e2, sc.e2)
        free_axis_error_into(sc.T, target, tool, pr.mask, sc.e2)
        pack_rows_into(sc.e2, sc.rows, k, sc.e2k)
        err2 = 0.0
        for i in range(k):
            err2 += sc.e2k[i] * sc.e2k[i]
        if err2 < _REFINE_TOL * _REFINE_TOL:
            sc.out[O_CONVERGED] = 1.0
            break
        Jr = sc.J2t  # (Jt stays the Jacobian at the step's start, for the next step's curvature)
        pack_jacobian_into(sc.T, tool, sc.J, sc.rows, k, Jr)
        if bounded:
            for i in range(k):
                w = sc.wk[i]
                for j in range(n):
                    sc.G[i, j] = w * Jr[i, j] * wq[j]
                sc.b[i] = w * sc.e2k[i]
            for j in range(n):  # what the box leaves (a step at an end to rounding has no room there)
                sc.zlo[j] = min((sc.lo[j] - sc.dq[j]) / wq[j], 0.0)
                sc.zhi[j] = max((sc.hi[j] - sc.dq[j]) / wq[j], 0.0)
            G, b = sc.G[:k], sc.b[:k]
            if bounded_lsq_into(G, b, 0.0, sc.zlo, sc.zhi, sc.extra, state, index, sc.lsq_work) < 0:
                break
            for j in range(n):
                sc.extra[j] *= wq[j]
        elif wdls_into(Jr[:k], sc.e2k[:k], sc.wk[:k], wq, 0.0, sc.extra, False, sc.extra, sc.wdls_work):
            break
        ok = True
        for i in range(n):
            total = sc.dq[i] + sc.extra[i]
            if bounded:  # within the box by construction, but for rounding at an end
                lo = min(sc.lo[i], sc.dq[i]) - _ROUNDING_STEP * pr.max_step[i]
                hi = max(sc.hi[i], sc.dq[i]) + _ROUNDING_STEP * pr.max_step[i]
            else:
                lo = -pr.max_step[i]
                hi = pr.max_step[i]
            if not (lo <= total <= hi and pr.lower[i] <= st.q[i] + total <= pr.upper[i]):
                ok = False
        if not ok:
            break
        for i in range(n):
            sc.dq[i] += sc.extra[i]
            sc.q_next[i] = st.q[i] + sc.dq[i]
        refined += 1
    return refined


@nb.njit(cache=True, inline="always")
def _guard_stage(st: State, sc: Scratch, pr: Params) -> int:
    """The command clipped into the limits and never NaN: ``sc.q_next``, ``sc.dq``; flags."""
    n = st.q.shape[0]
    flags = 0
    for i in range(n):
        if not math.isfinite(sc.dq[i]):
            for k in range(n):
                sc.q_next[k] = st.q[k]
                sc.dq[k] = 0.0
                sc.dq_requested[k] = 0.0  # nothing finite was requested; the ramps must not read NaN
            return HELD
    for i in range(n):
        target = st.q[i] + sc.dq[i]
        if target > pr.upper[i]:
            target = pr.upper[i]
            flags |= LIMIT_CLAMPED
        elif target < pr.lower[i]:
            target = pr.lower[i]
            flags |= LIMIT_CLAMPED
        sc.q_next[i] = target
        sc.dq[i] = target - st.q[i]
    return flags


@nb.njit(cache=True, inline="always")
def _held_flags(state: IntArray, which: IntArray, n: int) -> int:
    """Flags of the joints held at a bound, by the kind of bound that holds them."""
    flags = 0
    for i in range(n):
        side = -1
        if state[i] == AT_LOWER:
            side = which[i]
        elif state[i] == AT_UPPER or state[i] == FIXED:
            side = which[n + i]
        if side == _BY_SPEED:
            flags |= SPEED_LIMITED
        elif side == _BY_ACCELERATION:
            flags |= ACCEL_LIMITED
        elif side == _BY_LIMIT:
            flags |= LIMIT_CLAMPED
    return flags


@nb.njit(cache=True, inline="always")
def _commit_stage(Tt: FloatArray, st: State, sc: Scratch, pr: Params, wq: FloatArray, flags: int) -> None:
    """The new q, steps, command and velocity estimate become the state."""
    n = st.q.shape[0]
    rate = pr.settings[S_RATE]
    for i in range(n):
        st.q[i] = sc.q_next[i]
        st.dq[i] = sc.dq[i]
        st.dq_requested[i] = sc.dq_requested[i]
        sc.qd[i] = sc.dq[i] * rate
    beta = pr.settings[S_VELOCITY_FILTER]
    if st.memory[M_HAS_COMMAND] != 0.0:
        for i in range(6):
            st.velocity[i] += beta * (sc.f[i] * rate - st.velocity[i])
    for i in range(4):
        for j in range(4):
            st.command[i, j] = Tt[i, j]
    st.memory[M_HAS_COMMAND] = 1.0
    # The task's Jacobian at this step's start, for the next step's curvature (with the option on):
    # only after a step that the refinement did not find exact (a refined step is exact to its
    # reference by Newton steps, or by the bend's prediction, which account for the curvature along it).
    k = int(sc.out[O_ROWS])
    if pr.settings[S_CURVATURE] != 0.0 and sc.out[O_REFINED] == 0.0 and sc.out[O_CONVERGED] == 0.0:
        for i in range(k):
            for j in range(n):
                st.jacobian[i, j] = sc.Jt[i, j]
        st.memory[M_JACOBIAN] = _row_signature(sc, k)
    else:
        st.memory[M_JACOBIAN] = 0.0
    # The step's bend, after a refined step towards the command itself (see _bend_stage).
    towards_command = sc.out[O_SPLIT] == 0.0 and not flags & (TASK_BOUNDED | RECOVERING)
    if sc.out[O_CONVERGED] != 0.0 and towards_command and pr.settings[S_BOUNDED] != 0.0:
        signature = _row_signature(sc, k)
        same = st.memory[M_BENDS] > 0.0 and st.memory[M_BEND_ROWS] == signature
        for i in range(k):
            p = sc.ek[i] - sc.e2k[i]
            for j in range(n):
                p -= sc.Jt[i, j] * sc.dq[j]
            st.bend[1, i] = st.bend[0, i]
            st.bend[0, i] = p
        st.memory[M_BENDS] = 2.0 if same else 1.0
        st.memory[M_BEND_ROWS] = signature
    else:
        st.memory[M_BENDS] = 0.0
    # Whether this step left an error for the next to split off, budget and brake: a shortened,
    # scaled, clipped, held or weighted step. Damping alone does not count: inside a singularity
    # region each damped step leaves part of its error, which the next step's e takes up at once.
    if flags == 0:
        for i in range(n):
            st.anchor[i] = st.q[i]
    clean = flags == 0
    for i in range(n):
        if wq[i] != 1.0:
            clean = False
    st.memory[M_LEFT_ERROR] = 0.0 if clean else 1.0


# Without the reference counting of numba's runtime (``_nrt=False``): the step allocates nothing,
# and the counts that each view and call would otherwise take and drop cost more than the whole
# computation (UR10, one cycle in a compiled loop: 2.4 us with them, 0.37 us without).
_UNCOUNTED: dict[str, Any] = {"_nrt": False}
_F = TypeVar("_F", bound=Callable[..., Any])


def _compiled_uncounted(function: _F) -> _F:
    return cast(_F, nb.njit(cache=True, **_UNCOUNTED)(function))


@_compiled_uncounted
def control_cycle(
    frames: FloatArray,
    Tt: FloatArray,
    buffer: FloatArray,
    iscratch: IntArray,
    ints: IntArray,
    floats: FloatArray,
) -> int:
    """One control step towards the command ``Tt``; the flags, or ``-code`` for a rejected command.

    Args:
        frames: The robot's normalised chain (``Robot._frames``).
        Tt: (4, 4) the command.
        buffer: The state (:class:`State`, :func:`state_size` entries; updated when the step
            commits), the scratch (:class:`Scratch`, :func:`scratch_size`) and the parameters
            (:class:`Params`), one after the other: one array for the three, since each array
            argument costs the call about 65 ns to unpack.
        iscratch: The int64 scratch (:func:`int_scratch_size`).
        ints: The scheme's int buffer.
        floats: The scheme's float buffer (its state is updated).

    Returns:
        The step's flags (>= 0), or minus a code of :mod:`robustik.controller.task` (nothing changed).
    """
    n = iscratch.shape[0] // 6  # the chain's variables (fewer than its joints with mimic joints)
    a = state_size(n)
    b = a + scratch_size(n)
    st = state_views(buffer[:a], n)
    sc = scratch_views(buffer[a:b], n)
    pr = params_views(buffer[b:], n)
    vstate = iscratch[:n]
    index = iscratch[n : 2 * n]
    which = iscratch[2 * n : 4 * n]
    every = iscratch[4 * n : 5 * n]  # all zeros: every variable FREE (the null space of all joints)
    warm = iscratch[5 * n : 6 * n]  # the states the last cycle's bounded solve ended with
    # 1. command
    code = check_command(Tt)
    if code != OK:
        return -code
    # 2. kinematics: those of the last refinement when it left them at q (bit for bit), else new;
    # the joint axes only for the scheme that reads them (the paper's regions)
    A = sc.A if ints[0] == REGIONS else sc.A[:0]
    kept = sc.T[3, 3] == 1.0  # (a scratch of zeros keeps nothing)
    for i in range(n):
        if not sc.q_kin[i] == st.q[i]:  # (NaN: none kept)
            kept = False
    if not kept:
        sc.q_kin[0] = math.nan
        if _chain(frames, st.q, sc.T, sc.J, A):
            return -NONFINITE_STATE
        for i in range(n):
            sc.q_kin[i] = st.q[i]
    # 3. task
    flags = _task_stage(Tt, st, sc, pr)
    # 4. scheme (the ramps read the previous requested step)
    k = int(sc.out[O_ROWS])
    alpha = scheme_update_into(
        ints, floats, st.q, sc.Jt[:k], sc.A, sc.T[:3, 3], sc.ek[:k], sc.wk[:k], st.dq_requested
    )
    sv = scheme_views(ints, floats)
    wq = sv.joint_state[JOINT_WEIGHT]
    bounded = pr.settings[S_BOUNDED] != 0.0
    if not alpha >= 0.0:
        alpha = math.nan
    damping = sv.params[P_CONDITIONING] if bounded else alpha  # conditioning only: the bounds do the limiting
    curved = (
        bounded
        and pr.settings[S_CURVATURE] != 0.0
        and st.memory[M_LEFT_ERROR] != 0.0
        and st.memory[M_JACOBIAN] == _row_signature(sc, k)
    )
    sc.out[O_CURVATURE] = _curvature_stage(st, sc, k) if curved else 0.0
    sc.out[O_DAMPING] = damping
    sc.out[O_SOLVES] = 0.0
    sc.out[O_NULL] = 0.0
    sc.out[O_CONVERGED] = 0.0
    if not damping >= 0.0:
        for i in range(n):
            sc.dq_requested[i] = math.nan
            sc.dq[i] = math.nan
        flags |= HELD
    else:
        if bounded:
            # 5. bounds
            flags |= _bounds_stage(st, sc, pr, which)
            # 6. solve: the correction budgeted and braked on the unbounded solution first
            if st.memory[M_RECOVERING] != 0.0:
                flags |= _recovery_stage(st, sc, pr)
            elif sc.out[O_SPLIT] != 0.0:
                flags |= _unbounded_solve(sc, pr, wq, damping, st) & ~HELD
            if not flags & RECOVERING:
                if sc.out[O_SPLIT] == 0.0 and not flags & TASK_BOUNDED:
                    _bend_stage(st, sc, k)
                redundant = int(pr.settings[S_OBJECTIVE]) != NO_OBJECTIVE and n > k
                _self_motion_stage(st, sc, pr, wq, every, index, redundant)
                factored = redundant and int(pr.settings[S_OBJECTIVE]) == FORESIGHT
                flags |= _bounded_solve(sc, pr, wq, damping, vstate, index, sc.dq_f, st.dq, factored, warm)
                if not flags & HELD:
                    # 7. redundancy
                    _redundancy_stage(frames, Tt, st, sc, pr, wq, every, index)
                    flags |= _held_flags(vstate, which, n)
                for i in range(n):
                    sc.dq[i] = sc.dq_requested[i]
        else:
            flags |= _unbounded_solve(sc, pr, wq, damping, st)
            flags |= _scale_stage(st, sc, pr)
        sc.out[O_FLAGS] = flags
        # 8. refine: undamped steps; the literal method's only when nothing was scaled or clipped (the
        # bounded solve's refinement keeps within the box, so a joint held at a bound is no obstacle)
        held = HELD | SOLVER_FLOOR | RECOVERING
        if not bounded:
            held |= SPEED_LIMITED | LIMIT_CLAMPED | ACCEL_LIMITED
        exact = damping == 0.0 and (flags & held) == 0
        if not bounded:
            for i in range(n):
                if wq[i] != 1.0:
                    exact = False
        sc.out[O_REFINED] = _refine_stage(frames, Tt, st, sc, pr, wq, vstate, index, A) if exact else 0
    # 9. guard
    flags |= _guard_stage(st, sc, pr)
    if bounded:
        flags |= _stuck_stage(st, sc, pr, flags)
    sc.out[O_FLAGS] = flags
    # 10. commit
    _commit_stage(Tt, st, sc, pr, wq, flags)
    return flags


# control_cycle_at's table of addresses: the frames' address, rows and columns, then the address and
# length of each buffer (the state, scratch and parameters; the int scratch; the scheme's ints and
# floats).
TABLE = 11
_FLOATS = np.zeros(0)  # (the dtype of array_at's views)
_INTS = np.zeros(0, dtype=np.int64)


def address_table(frames: FloatArray, buffers: tuple[npt.NDArray[Any], ...]) -> npt.NDArray[np.int64]:
    """The table of addresses that :func:`control_cycle_at` takes for ``control_cycle(frames, Tt, *buffers)``.

    The arrays must outlive every call with the table (it keeps no reference to them), and are
    checked here: C-contiguous, of float64 (frames; the first and last buffers) or int64 (the others).

    Raises:
        TypeError: an array of another layout or dtype.
    """
    kinds = (np.float64, np.int64, np.int64, np.float64)
    if len(buffers) != 4 or frames.ndim != 2 or frames.dtype != np.float64 or not frames.flags.c_contiguous:
        raise TypeError("frames must be a C-contiguous 2-D float64 array, with four buffers")
    table = [frames.ctypes.data, frames.shape[0], frames.shape[1]]
    for buffer, kind in zip(buffers, kinds, strict=True):
        if buffer.ndim != 1 or buffer.dtype != kind or not buffer.flags.c_contiguous:
            raise TypeError(f"each buffer must be a C-contiguous 1-D {np.dtype(kind)} array")
        table += [buffer.ctypes.data, buffer.shape[0]]
    return np.array(table, dtype=np.int64)


@_compiled_uncounted
def control_cycle_at(Tt: FloatArray, table: int) -> int:
    """:func:`control_cycle` with every array but the command given by one address, ``table``'s.

    ``table`` is the address of :func:`address_table`'s array. This is the controller's own call:
    numba unpacks each array argument at about 60 ns and an integer at a few, so the five arrays
    that never change cost each step as arguments (measured on replayed exact paths, paired with
    the call that takes them: 0.06-0.18 µs). Nothing is checked here (a stale table reads freed
    memory): the controller keeps the arrays and the table.
    """
    t = array_at(table, TABLE, _INTS)
    frames = matrix_view(array_at(t[0], t[1] * t[2], _FLOATS), t[1], t[2])
    buffer = array_at(t[3], t[4], _FLOATS)
    iscratch = array_at(t[5], t[6], _INTS)
    ints = array_at(t[7], t[8], _INTS)
    floats = array_at(t[9], t[10], _FLOATS)
    return control_cycle(frames, Tt, buffer, iscratch, ints, floats)
