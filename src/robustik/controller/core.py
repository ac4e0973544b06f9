r"""The teleoperation slave: one resolved-rate step from a commanded pose to the next joint command.

One step (:meth:`Controller.step`):

1. validate the command ``T*`` (shape, finite, a rigid transform): a rejected command raises
   :class:`~robustik.errors.InvalidInput` and leaves the controller exactly as it was;
2. forward kinematics, the Jacobian and the joint axes at the current ``q`` in one pass;
3. the pose error ``e = [p* - p; log(R* R^T)]`` (base frame), and the task step ``dx``: ``e`` itself
   while its position part is within ``max_linear_speed * dt`` and its rotation part within
   ``max_angular_speed * dt`` and the previous step was not shortened, scaled, clipped or weighted
   (the common case); otherwise the command's own motion over the cycle,
   ``f = [p*_k - p*_{k-1}; log(R*_k R*_{k-1}^T)]``, plus the error left from before, ``r = e - f``,
   each shortened to those bounds, so that the linearisation holds when the command is far away or
   unreachable and the operator's motion is not held back by an old error;
4. the scheme's damping and joint weights (:mod:`robustik.schemes`);
5. the weighted damped least-squares solve (:func:`robustik.wdls.wdls_into`), with the scheme's task
   weights: the requested joint step ``dq*``;
6. the correction budget (``correction_budget``): when a joint's request exceeds that fraction of its
   speed limit, the solution is split (it is linear in ``dx``) into the command's motion and the
   correction of ``r``, and the correction alone is scaled down until every request is within the
   budget, or within what the motion alone asks where that is more. An error built up where the
   arm could not follow (inside a singularity region, at a limit, out of reach) is then corrected
   as fast as the joints' speed allows, not at the task-step bound, which near a singularity costs
   rates of that bound over the smallest singular value. The correction is also braked
   (``correction_brake_time``): as the error runs out, its joint steps follow the profile of a
   deceleration of ``max_speed / brake_time`` that comes to rest exactly when the error is gone,
   instead of stopping from the budget's speed in one cycle;
7. safety, always: ``dq*`` is scaled uniformly (its direction kept) so that no joint exceeds its speed
   limit, and ``q + dq`` is clipped into ``[lower, upper]``; NaN never leaves the controller;
8. optionally (``refine``) a few more Newton steps inside the same cycle when the solution is exact
   (damping 0, all weights 1, nothing scaled by the safety layer or clipped): the linearisation
   error of one step is O(|dq|^2); the refinement brings the pose error of a reachable command to
   numerical precision. A step whose task step was shortened (by the bounds or the budget) is
   refined towards the cycle's intermediate reference pose, ``T`` moved by ``dx``, so that it too
   lands exactly where it aimed and no linearisation error accumulates while the error is being
   corrected. ``refine=0`` is the paper's one solve per cycle.

For the paper's scheme with compiled distances the whole step is one compiled call; other schemes run
their ``update`` in Python between two compiled calls built from the same pieces.

The scheme's joint-limit ramps (24) read the sign of the previous *requested* step ``dq*``: a joint
held at its limit by the clipping still "moves towards" it, so its weight stays low until the solution
points away (no sticking, no chatter).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numba as nb
import numpy as np
import numpy.typing as npt

from robustik.errors import InvalidInput, InvalidParameter
from robustik.model import Robot
from robustik.model.kinematics import _chain
from robustik.schemes import Paper, Scheme, SingularValues, paper_update_into
from robustik.spatial import (
    POSE_BOTTOM_ROW,
    POSE_NONFINITE,
    POSE_NOT_ROTATION,
    FloatArray,
    check_pose_code,
    pose_error_into,
)
from robustik.wdls import wdls_into, wdls_resolve_into, wdls_work_size

__all__ = ["DEFAULT_MAX_SPEED", "Controller", "StepRecord"]

DEFAULT_MAX_SPEED = (2.0, 0.5)
"""Speed limits [rad/s, m/s] for revolute and prismatic joints whose model gives none: a conservative
fallback so that the safety layer always bounds the rates, not a property of any robot."""

# Return codes of the compiled step.
_OK = 0
_BAD_SHAPE = 1
_NONFINITE = 2
_BOTTOM_ROW = 3
_NOT_ROTATION = 4
_TOO_FAR = 5
_NONFINITE_STATE = 6

_MESSAGES = {
    _BAD_SHAPE: "the command must be a (4, 4) homogeneous transform",
    _NONFINITE: "the command contains NaN or inf",
    _BOTTOM_ROW: "the command's bottom row must be (0, 0, 0, 1)",
    _NOT_ROTATION: "the command's rotation block is not a rotation (orthonormal, det +1)",
    _TOO_FAR: "the command's position is beyond 1e6 m",
}

# Flags of a step (bits of the record's ``flags``).
SPEED_LIMITED = 1
LIMIT_CLAMPED = 2
TASK_BOUNDED = 4
SOLVER_FLOOR = 8
HELD = 16

_ROTATION_TOL = 1e-6  # on max |R^T R - I| and |det R - 1|
_MAX_POSITION = 1e6  # [m]
_REFINE_TOL = 1e-14  # stop refining below this pose error [m or rad]
_F64 = np.dtype(np.float64)
_NEGLIGIBLE_SHARE = 1e-9  # a correction below this fraction of a step's bound is not budgeted


@dataclass(frozen=True)
class StepRecord:
    """What one step did (copies; safe to keep).

    Attributes:
        q: (n,) the joint command sent [rad or m].
        dq: (n,) the step applied, after the safety layer.
        dq_requested: (n,) the solver's step before the safety layer (what the scheme asked for).
        dx: (6,) the bounded task step that was solved for.
        error: (6,) the full pose error before the step, ``[p* - p; log(R* R^T)]``.
        pos_error: Norm of the position error before the step [m].
        rot_error: Norm of the rotation error before the step [rad].
        damping: The damping used (alpha; the solver's floor where that applied).
        joint_weights: (n,) the joint weights used.
        distances: The scheme's singularity distances (one per region; empty if it has none).
        region_damping: The damping of each region.
        ramps: (n,) the joint-limit ramps u (ones for schemes without ramps).
        speed_limited: Whether the step was scaled down to the speed limits.
        limit_clamped: Whether a joint was clipped at a limit.
        task_bounded: Whether the task step was shortened: by the bounds (command far or unreachable)
            or by the correction budget or its braking (the arm catching up on an error left from
            before).
        refined: Newton steps added by ``refine``.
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
    speed_limited: bool
    limit_clamped: bool
    task_bounded: bool
    refined: int


# --- compiled pieces --------------------------------------------------------------------------


@nb.njit(cache=True, inline="always")
def _check_command(Tt: FloatArray) -> int:
    """The command's check: :func:`robustik.spatial.check_pose_code`, plus the shape and the range."""
    if Tt.shape[0] != 4 or Tt.shape[1] != 4:
        return _BAD_SHAPE
    code = check_pose_code(Tt, _ROTATION_TOL)
    if code == POSE_NONFINITE:
        return _NONFINITE
    if code == POSE_BOTTOM_ROW:
        return _BOTTOM_ROW
    if code == POSE_NOT_ROTATION:
        return _NOT_ROTATION
    if abs(Tt[0, 3]) > _MAX_POSITION or abs(Tt[1, 3]) > _MAX_POSITION or abs(Tt[2, 3]) > _MAX_POSITION:
        return _TOO_FAR
    return _OK


@nb.njit(cache=True, inline="always")
def _bounded(e: FloatArray, dx: FloatArray, max_pos: float, max_rot: float) -> bool:
    """Dx = e with its position and rotation parts shortened to max_pos and max_rot."""
    p = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
    r = math.sqrt(e[3] * e[3] + e[4] * e[4] + e[5] * e[5])
    sp = max_pos / p if p > max_pos else 1.0
    sr = max_rot / r if r > max_rot else 1.0
    for i in range(3):
        dx[i] = sp * e[i]
        dx[3 + i] = sr * e[3 + i]
    return sp < 1.0 or sr < 1.0


@nb.njit(cache=True)
def _motion_into(Tt: FloatArray, cmd: FloatArray, f: FloatArray, max_pos: float, max_rot: float) -> bool:
    """The command's motion over the cycle, ``f = [p*_k - p*_{k-1}; log(R*_k R*_{k-1}^T)]``, bounded.

    Written into ``f`` as f' (the bounds as for the task step); zero on the first step after a reset
    (``cmd`` holds no previous command). Returns whether the bounds shortened it.
    """
    if cmd[4, 0] != 0.0:
        pose_error_into(Tt, cmd, f)
        return _bounded(f, f, max_pos, max_rot)
    for i in range(6):
        f[i] = 0.0
    return False


@nb.njit(cache=True, inline="always")
def _task_step(
    Tt: FloatArray,
    T: FloatArray,
    cmd: FloatArray,
    e: FloatArray,
    f: FloatArray,
    dx: FloatArray,
    out: FloatArray,
    bounds: FloatArray,
) -> bool:
    """The task step ``dx``: the pose error, or the command's motion plus the remaining error, bounded.

    ``e`` (written) is the full pose error. When the previous step left no error to split off
    (``cmd[4, 1]`` is 0: nothing shortened, scaled, clipped or weighted) and the error's position
    and rotation parts are within the bounds (``max_linear_speed * dt``, ``max_angular_speed * dt``),
    ``dx = e`` exactly (the common case: nothing else is computed). Otherwise ``f`` receives f',
    the command's own motion over the cycle bounded (``out[3]`` = 1 says so), and ``dx = f' + r'``
    with r' the remaining error ``e - f'`` bounded: the operator's motion is not held back by an
    error left from before (a far command, or one the arm could not follow near a singularity or a
    limit), and the correction of that error is split off for the budget and the braking
    (:func:`_budget`, :func:`_brake`). Returns whether the step was shortened.
    """
    pose_error_into(Tt, T, e)
    out[3] = 0.0
    p2 = e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
    r2 = e[3] * e[3] + e[4] * e[4] + e[5] * e[5]
    if cmd[4, 1] == 0.0 and p2 <= bounds[0] * bounds[0] and r2 <= bounds[1] * bounds[1]:
        for i in range(6):
            dx[i] = e[i]
        return False
    shortened = _motion_into(Tt, cmd, f, bounds[0], bounds[1])
    out[3] = 1.0
    for i in range(6):
        dx[i] = e[i] - f[i]  # r, from the bounded f' (the part of f beyond the bound counts as error)
    if _bounded(dx, dx, bounds[0], bounds[1]):
        shortened = True
    for i in range(6):
        dx[i] += f[i]
    return shortened


@nb.njit(cache=True, inline="always")
def _scale_correction(dq_req: FloatArray, dq_f: FloatArray, dx: FloatArray, f: FloatArray, s: float) -> None:
    """Scale the correction's share by s: ``dq_req = dq_f + s (dq_req - dq_f)``, ``dx = f' + s (dx - f')``.

    The solution is linear in dx, so both stay consistent.
    """
    for i in range(dq_req.shape[0]):
        dq_req[i] = dq_f[i] + s * (dq_req[i] - dq_f[i])
    for i in range(6):
        dx[i] = f[i] + s * (dx[i] - f[i])


@nb.njit(cache=True)
def _budget(
    dq_req: FloatArray,
    dq_f: FloatArray,
    dx: FloatArray,
    f: FloatArray,
    max_step: FloatArray,
    budget: float,
) -> bool:
    """Scale the correction's share of the requested step so that the request keeps within the budget.

    ``dq_req`` solves ``dx`` and ``dq_f`` the command's motion f' alone; the correction's share
    ``dq_req - dq_f`` is scaled by the largest s in [0, 1] for which every joint's request stays
    within ``max(budget * max_step, |dq_f|)`` (no budget when ``budget`` is 0): the correction may
    use the speed the command's motion leaves below the budget, and never makes a joint faster than
    the motion alone where that already exceeds it. The solution is linear in dx, so ``dx`` becomes
    ``f' + s (dx - f')``. Both are updated; returns whether s < 1.
    """
    n = dq_req.shape[0]
    s = 1.0
    share = 0.0  # the correction's largest share, relative to the step bound
    for i in range(n):
        a = dq_f[i]
        b = dq_req[i] - a
        share = max(share, abs(b) / max_step[i])
        if budget > 0.0:
            lim = max(budget * max_step[i], abs(a))
            if b > 0.0 and a + b > lim:
                s = min(s, (lim - a) / b)
            elif b < 0.0 and a + b < -lim:
                s = min(s, (lim + a) / -b)
    # A share at rounding level (the residual of an exact step) is left alone.
    if s >= 1.0 or share <= _NEGLIGIBLE_SHARE:
        return False
    _scale_correction(dq_req, dq_f, dx, f, max(s, 0.0))
    return True


@nb.njit(cache=True)
def _brake(
    e: FloatArray,
    dx: FloatArray,
    f: FloatArray,
    dq_req: FloatArray,
    dq_f: FloatArray,
    wx: FloatArray,
    max_step: FloatArray,
    brake: float,
) -> bool:
    """Brake the correction so that the joints come to rest smoothly as the error is gone.

    The step's correction ``r' = dx - f'`` moves the joints by ``c = dq_req - dq_f``. The whole
    remaining error ``e - f'`` is ``rho`` >= 1 times as long (task-weighted lengths), so joint i has
    about ``rho |c_i|`` left to go. The correction is scaled by the largest s in [0, 1] for which
    every joint's step stays within ``sqrt(brake * max_step * rho |c_i|)``: the step of a joint that
    decelerates at ``max_speed / brake_time`` (``brake = 2 dt / brake_time``) and comes to rest
    exactly as the error is gone, instead of stopping from full speed in one cycle. Far from the end
    the profile allows more than the bounds and does nothing; a joint motion below
    ``brake * max_step`` is made in one step, and a joint the correction hardly moves is not braked.
    ``dq_req`` and ``dx`` are updated; returns whether s < 1.

    The estimate of what is left is one figure for the whole correction: where its position and
    rotation parts end at different times, the one that ends first is braked less than it should be.
    """
    whole = 0.0
    step = 0.0
    for i in range(6):
        whole += (wx[i] * (e[i] - f[i])) ** 2
        step += (wx[i] * (dx[i] - f[i])) ** 2
    if step == 0.0:
        return False
    rho = max(1.0, math.sqrt(whole / step))
    s = 1.0
    for i in range(dq_req.shape[0]):
        c = abs(dq_req[i] - dq_f[i])
        if c > 0.0:
            cap = math.sqrt(brake * max_step[i] * rho * c)
            if c > cap:
                s = min(s, cap / c)
    if s >= 1.0:
        return False
    _scale_correction(dq_req, dq_f, dx, f, s)
    return True


@nb.njit(cache=True)
def _budget_into(
    Tt: FloatArray,
    cmd: FloatArray,
    e: FloatArray,
    dx: FloatArray,
    f: FloatArray,
    dq_f: FloatArray,
    out: FloatArray,
    bounds: FloatArray,
    wx: FloatArray,
    wq: FloatArray,
    dq_req: FloatArray,
    max_step: FloatArray,
    work: FloatArray,
    brake: float,
) -> bool:
    """The correction's braking (:func:`_brake`) and budget (:func:`_budget`); whether they scaled it.

    Splits off the command's motion f' (into ``f`` unless the task step already did) and solves for
    it alone (into ``dq_f``).
    """
    if out[3] == 0.0:
        _motion_into(Tt, cmd, f, bounds[0], bounds[1])
    moving = False
    for i in range(6):
        if f[i] != 0.0:
            moving = True
    if moving:
        wdls_resolve_into(f, wx, wq, dq_f, work)
    else:
        for i in range(dq_f.shape[0]):
            dq_f[i] = 0.0
    braked = brake > 0.0 and _brake(e, dx, f, dq_req, dq_f, wx, max_step, brake)
    return _budget(dq_req, dq_f, dx, f, max_step, bounds[3]) or braked


@nb.njit(cache=True)
def _reference_into(T: FloatArray, dx: FloatArray, Tr: FloatArray) -> None:
    """The cycle's intermediate reference pose: T moved by the task step, ``[p + dx_p; exp(dx_r) R]``."""
    x, y, z = dx[3], dx[4], dx[5]
    t2 = x * x + y * y + z * z
    t = math.sqrt(t2)
    if t < 1e-4:  # series of sin(t) / t and (1 - cos(t)) / t^2, exact to rounding
        a = 1.0 - t2 / 6.0
        b = 0.5 - t2 / 24.0
    else:
        a = math.sin(t) / t
        b = (1.0 - math.cos(t)) / t2
    # exp([w]) = I + a [w] + b [w]^2 (Rodrigues)
    E00 = 1.0 - b * (y * y + z * z)
    E01 = -a * z + b * x * y
    E02 = a * y + b * x * z
    E10 = a * z + b * x * y
    E11 = 1.0 - b * (x * x + z * z)
    E12 = -a * x + b * y * z
    E20 = -a * y + b * x * z
    E21 = a * x + b * y * z
    E22 = 1.0 - b * (x * x + y * y)
    for j in range(3):
        r0, r1, r2 = T[0, j], T[1, j], T[2, j]
        Tr[0, j] = E00 * r0 + E01 * r1 + E02 * r2
        Tr[1, j] = E10 * r0 + E11 * r1 + E12 * r2
        Tr[2, j] = E20 * r0 + E21 * r1 + E22 * r2
    for i in range(3):
        Tr[i, 3] = T[i, 3] + dx[i]
        Tr[3, i] = 0.0
    Tr[3, 3] = 1.0


def workspace_size(n: int) -> int:
    """Length of the controller's scratch buffer for n joints (see :func:`_views`)."""
    return 16 + 6 * n + 6 * n + 18 + n + 9 + 3 * n + 3 * n + 6 + 16 + 20 + wdls_work_size(6, n)


@nb.njit(cache=True, inline="always")
def _views(ws: FloatArray, n: int):  # type: ignore[no-untyped-def]
    """Views into the scratch buffer: one array argument instead of a dozen keeps the call cheap.

    Returns T (4, 4), J (6, n), A (n, 6), e (6,), dx (6,), e2 (6,), extra (n,), out (4,): damping
    used / refinements done / flags / whether e2 holds the command's motion, bounds (5,): max
    position step, max rotation step, refinements allowed, correction budget (0: none), braking
    2 dt / brake_time (0: none), limits (3, n): lower, upper, max joint step, nxt (3, n): the new q,
    dq and requested dq before they are committed, wx (6,), Tr (4, 4): the cycle's intermediate
    reference pose, cmd (5, 4): the previous command (rows 0-3), a 1 in ``cmd[4, 0]`` once there is
    one and in ``cmd[4, 1]`` when that step left an error to split off, work (the solver's).

    ``cmd`` is the one piece of state in the buffer: it is written only when a step commits (with q)
    and cleared by a reset, so a rejected command leaves it as it was.
    """
    o = 0
    T = ws[o : o + 16].reshape((4, 4))
    o += 16
    J = ws[o : o + 6 * n].reshape((6, n))
    o += 6 * n
    A = ws[o : o + 6 * n].reshape((n, 6))
    o += 6 * n
    e = ws[o : o + 6]
    dx = ws[o + 6 : o + 12]
    e2 = ws[o + 12 : o + 18]
    o += 18
    extra = ws[o : o + n]
    o += n
    out = ws[o : o + 4]
    bounds = ws[o + 4 : o + 9]
    o += 9
    limits = ws[o : o + 3 * n].reshape((3, n))
    o += 3 * n
    nxt = ws[o : o + 3 * n].reshape((3, n))
    o += 3 * n
    wx = ws[o : o + 6]
    o += 6
    Tr = ws[o : o + 16].reshape((4, 4))
    o += 16
    cmd = ws[o : o + 20].reshape((5, 4))
    o += 20
    work = ws[o:]
    return T, J, A, e, dx, e2, extra, out, bounds, limits, nxt, wx, Tr, cmd, work


@nb.njit(cache=True, inline="always")
def _prepare_into(
    frames: FloatArray,
    q: FloatArray,
    Tt: FloatArray,
    T: FloatArray,
    J: FloatArray,
    A: FloatArray,
    e: FloatArray,
    dx: FloatArray,
    e2: FloatArray,
    out: FloatArray,
    bounds: FloatArray,
    cmd: FloatArray,
) -> int:
    """Check the command, walk the chain, and form the bounded task step (flags into ``out[2]``).

    Nothing but scratch is written.
    """
    code = _check_command(Tt)
    if code != _OK:
        return code
    if _chain(frames, q, T, J, A):
        return _NONFINITE_STATE
    out[2] = TASK_BOUNDED if _task_step(Tt, T, cmd, e, e2, dx, out, bounds) else 0
    return _OK


@nb.njit(cache=True, inline="always")
def _guard(
    q: FloatArray,
    dq_req: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    max_step: FloatArray,
    q_next: FloatArray,
    dq: FloatArray,
) -> int:
    """Scale ``dq_req`` uniformly to the speed limits, clip ``q + dq`` into the limits; flags."""
    n = q.shape[0]
    flags = 0
    scale = 1.0
    for i in range(n):
        if not math.isfinite(dq_req[i]):
            for k in range(n):
                q_next[k] = q[k]
                dq[k] = 0.0
            return HELD
        ratio = abs(dq_req[i]) / max_step[i]
        if ratio > scale:
            scale = ratio
    if scale > 1.0:
        flags |= SPEED_LIMITED
    for i in range(n):
        target = q[i] + dq_req[i] / scale
        if target > upper[i]:
            target = upper[i]
            flags |= LIMIT_CLAMPED
        elif target < lower[i]:
            target = lower[i]
            flags |= LIMIT_CLAMPED
        q_next[i] = target
        dq[i] = target - q[i]
    return flags


@nb.njit(cache=True, inline="always")
def _finish_into(
    frames: FloatArray,
    state: FloatArray,
    cmd: FloatArray,
    Tt: FloatArray,
    wq: FloatArray,
    damping: float,
    T: FloatArray,
    J: FloatArray,
    A: FloatArray,
    e: FloatArray,
    dx: FloatArray,
    e2: FloatArray,
    extra: FloatArray,
    out: FloatArray,
    bounds: FloatArray,
    limits: FloatArray,
    nxt: FloatArray,
    wx: FloatArray,
    Tr: FloatArray,
    work: FloatArray,
) -> int:
    """Solve, budget and brake the correction, guard, (when exact) refine, and commit; returns the flags.

    ``state`` (3, n) holds q, the applied step dq and the requested step, and ``cmd`` (5, 4) the
    previous command (rows 0-3) and a 1 in ``cmd[4, 0]`` once it holds one; both are overwritten
    only here, at the end. ``out`` receives the damping used, the refinements done and the flags.
    """
    q = state[0]
    n = q.shape[0]
    q_next = nxt[0]
    dq = nxt[1]
    dq_req = nxt[2]
    lower = limits[0]
    upper = limits[1]
    max_step = limits[2]
    flags = int(out[2])
    code = wdls_into(J, dx, wx, wq, damping, extra, False, dq_req, work)
    if code < 0:
        for i in range(n):
            dq_req[i] = math.nan  # the guard turns this into a hold
    out[0] = work[work.shape[0] - 1] if code >= 0 else damping
    budget = bounds[3]
    # Braking acts while an error left from before is being corrected (the task step split it off).
    brake = bounds[4] if out[3] != 0.0 else 0.0
    if code >= 0 and (budget > 0.0 or brake > 0.0):
        over = brake > 0.0
        for i in range(n):
            if budget > 0.0 and abs(dq_req[i]) > budget * max_step[i]:
                over = True
        if over and _budget_into(
            Tt, cmd, e, dx, e2, extra, out, bounds, wx, wq, dq_req, max_step, work, brake
        ):
            flags |= TASK_BOUNDED
    if code == 1:
        flags |= SOLVER_FLOOR
    flags |= _guard(q, dq_req, lower, upper, max_step, q_next, dq)
    if flags & HELD:
        for i in range(n):
            dq_req[i] = 0.0  # nothing finite was requested; the ramps must not read NaN
    refined = 0
    refine = int(bounds[2])
    # Exact: undamped, unweighted, nothing scaled or clipped. A shortened task step is refined
    # towards the cycle's intermediate reference pose (T moved by dx), any other towards T*.
    exact = damping == 0.0 and (flags & ~TASK_BOUNDED) == 0 and refine > 0
    if exact:
        for i in range(n):
            if wq[i] != 1.0:
                exact = False
    target = Tt
    if exact and flags & TASK_BOUNDED:
        _reference_into(T, dx, Tr)
        target = Tr
    A0 = A[:0]  # the refinement needs no joint axes
    while exact and refined < refine:
        # One more Newton step from q_next towards the same target.
        if _chain(frames, q_next, T, J, A0):
            break
        pose_error_into(target, T, e2)
        err = 0.0
        for i in range(6):
            err = max(err, abs(e2[i]))
        if err < _REFINE_TOL:
            break
        if wdls_into(J, e2, wx, wq, 0.0, extra, False, extra, work) != 0:
            break
        ok = True
        for i in range(n):
            total = q_next[i] + extra[i] - q[i]
            if not (abs(total) <= max_step[i] and lower[i] <= q_next[i] + extra[i] <= upper[i]):
                ok = False
        if not ok:
            break
        for i in range(n):
            q_next[i] += extra[i]
            dq[i] = q_next[i] - q[i]
        refined += 1
    out[1] = refined
    out[2] = flags
    for i in range(n):
        state[0, i] = q_next[i]
        state[1, i] = dq[i]
        state[2, i] = dq_req[i]
    for i in range(3):
        cmd[i, 0] = Tt[i, 0]
        cmd[i, 1] = Tt[i, 1]
        cmd[i, 2] = Tt[i, 2]
        cmd[i, 3] = Tt[i, 3]
    cmd[4, 0] = 1.0  # (row 3 of a checked command is 0 0 0 1 and is never read)
    # Whether this step left an error for the next to split off, budget and brake: a shortened,
    # scaled, clipped or weighted step. Damping alone does not count: inside a singularity region
    # each damped step leaves part of its error, which the next step's e takes up at once, as
    # without braking; braking it there only let a larger error build up, braked again on the way
    # out (UR5 elbow pass: 1.2 against 0.7 mm, 59 against 14 rad/s^2).
    clean = flags == 0
    for i in range(n):
        if wq[i] != 1.0:
            clean = False
    cmd[4, 1] = 0.0 if clean else 1.0
    return flags


@nb.njit(cache=True)
def _prepare(frames: FloatArray, ws: FloatArray, q: FloatArray, Tt: FloatArray) -> int:
    """:func:`_prepare_into` on the scratch buffer (for the path that runs a scheme in Python)."""
    T, J, A, e, dx, e2, _, out, bounds, _, _, _, _, cmd, _ = _views(ws, q.shape[0])
    return _prepare_into(frames, q, Tt, T, J, A, e, dx, e2, out, bounds, cmd)


@nb.njit(cache=True)
def _finish(
    frames: FloatArray, ws: FloatArray, state: FloatArray, Tt: FloatArray, wq: FloatArray, damping: float
) -> int:
    """:func:`_finish_into` on the scratch buffer (for the path that runs a scheme in Python)."""
    T, J, A, e, dx, e2, extra, out, bounds, limits, nxt, wx, Tr, cmd, work = _views(ws, state.shape[1])
    return _finish_into(
        frames, state, cmd, Tt, wq, damping, T, J, A, e, dx, e2, extra, out, bounds, limits, nxt, wx, Tr, work
    )


@nb.njit(cache=True)
def _paper_cycle(
    frames: FloatArray,
    ws: FloatArray,
    state: FloatArray,
    Tt: FloatArray,
    geometry: npt.NDArray[np.int64],
    region_table: FloatArray,
    region_state: FloatArray,
    joint_limits: FloatArray,
    joint_state: FloatArray,
    params: FloatArray,
) -> int:
    """The whole step for the paper's scheme in one call; returns -code on a rejected command."""
    q = state[0]
    T, J, A, e, dx, e2, extra, out, bounds, limits, nxt, wx, Tr, cmd, work = _views(ws, q.shape[0])
    code = _prepare_into(frames, q, Tt, T, J, A, e, dx, e2, out, bounds, cmd)
    if code != _OK:
        return -code
    # The ramps read the previous requested step, state[2].
    damping = paper_update_into(
        A, T[:3, 3], q, state[2], geometry, region_table, region_state, joint_limits, joint_state, params
    )
    wq = joint_state[3]
    return _finish_into(
        frames, state, cmd, Tt, wq, damping, T, J, A, e, dx, e2, extra, out, bounds, limits, nxt, wx, Tr, work
    )


# --- the controller ---------------------------------------------------------------------------


def _is_real(value: object) -> bool:
    """Whether ``value`` is a real number (a bool is not)."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def _positive_finite(value: object) -> bool:
    """Whether ``value`` is a real number, finite and > 0."""
    return _is_real(value) and math.isfinite(value) and value > 0  # type: ignore[arg-type]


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


def _default_scheme(robot: Robot) -> Scheme:
    from robustik.robots.singularities import has_builtin_regions

    if has_builtin_regions(robot):
        return Paper(robot)
    return SingularValues(robot)


class Controller:
    """A real-time resolved-rate controller: commanded poses in, safe joint commands out.

    Args:
        robot: The arm.
        scheme: The damping and weighting scheme; default :class:`~robustik.schemes.Paper` for a
            robot with built-in singularity regions, :class:`~robustik.schemes.SingularValues`
            otherwise. The scheme's task weights ``wx`` are used.
        rate_hz: Control rate [Hz]; ``dt = 1 / rate_hz``.
        max_speed: (n,) joint speed limits [rad/s or m/s]; default the robot's, with
            :data:`DEFAULT_MAX_SPEED` where the robot gives none.
        max_linear_speed: Bound of the commanded tip speed [m/s] (the task step's position part; the
            command's motion and the correction of an older error are each bounded by it).
        max_angular_speed: Bound of the commanded tip angular speed [rad/s] (likewise).
        correction_budget: The fraction of each joint's speed limit that the correction of an error
            left from previous cycles may bring a request up to, in (0, 1], or ``None`` for no
            budget (the correction then goes at the task-step bounds, and the safety layer scales
            what exceeds the limits). Default 0.9: the paper's claim that joint rates stay within
            safe bounds then holds for the correction by construction, with a tenth of each
            joint's speed left as headroom for its servo; the command's own motion is never slowed
            by it. Measured on the wrist pass (Puma 560): the requests peak at 0.9 x the limits,
            against about 7 x without a budget, where the orientation error built up in the wrist
            region is corrected at the 2 rad/s bound with the rolls' rates about
            2 / sin(10 deg) = 12 rad/s. A smaller budget corrects errors more slowly: the mean
            wander error over eight scripts is 10.4 mm at 0.9 (10.3 mm without a budget), 12.2 mm
            at 0.8, 9.2 mm at 1.0 (Puma 560).
        correction_brake_time: The time in which the braking of a correction may bring a joint from
            its speed limit to rest [s]: a deceleration of ``max_speed / correction_brake_time``,
            up to twice that in the last cycle, which makes a remaining motion below ``2 a dt^2``
            at once (measured 1.4-2.0 x). ``None``: no braking (the correction then stops within a
            cycle when the error is gone, the largest joint accelerations of a run). Default 0.1 s;
            measured peak joint accelerations with it / without it (Puma 560, the demo's
            scenarios): wrist pass 40 / 314 rad/s^2, unreachable command 102 / 301, joint limit
            35 / 58, wander 73 / 316; UR5 wrist 69 / 610, unreachable 173 / 710, wander 146 / 608.
            The price: corrections end about 0.04 s later (recovery from the unreachable command
            0.60 vs 0.56 s) and an error left by a weighted step is corrected a little more slowly
            (largest Puma 560 elbow-pass error 1.5 vs 0.6 mm). Only the correction is braked; the
            command's own motion never is.
        refine: Extra Newton steps per cycle while the solution is exact (0: the paper's one solve).

    Raises:
        InvalidParameter: a rate, speed, bound or brake time that is not finite and > 0, or
            ``refine < 0``.
    """

    def __init__(
        self,
        robot: Robot,
        scheme: Scheme | None = None,
        rate_hz: float = 300.0,
        max_speed: npt.ArrayLike | None = None,
        *,
        max_linear_speed: float = 1.0,  # [m/s]
        max_angular_speed: float = 2.0,  # [rad/s]
        correction_budget: float | None = 0.9,
        correction_brake_time: float | None = 0.1,  # [s]
        refine: int = 2,
    ) -> None:
        for name, value in (
            ("rate_hz", rate_hz),
            ("max_linear_speed", max_linear_speed),
            ("max_angular_speed", max_angular_speed),
            ("correction_brake_time", 1.0 if correction_brake_time is None else correction_brake_time),
        ):
            if not _positive_finite(value):
                none = " or None" if name == "correction_brake_time" else ""
                raise InvalidParameter(f"{name} must be finite and > 0{none}, got {value!r}")
        budget_ok = _is_real(correction_budget) and 0.0 < correction_budget <= 1.0  # type: ignore[operator]
        if correction_budget is not None and not budget_ok:
            raise InvalidParameter(f"correction_budget must be in (0, 1] or None, got {correction_budget!r}")
        if not (_is_real(refine) and math.isfinite(refine) and int(refine) == refine and refine >= 0):
            raise InvalidParameter(f"refine must be an integer >= 0, got {refine!r}")
        self.robot = robot
        self.scheme: Scheme = _default_scheme(robot) if scheme is None else scheme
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
            speed = np.array(max_speed, dtype=float).reshape(-1)
            if speed.size == 1:
                speed = np.full(n, float(speed[0]))
            if speed.shape != (n,) or not np.all(np.isfinite(speed)) or not np.all(speed > 0):
                raise InvalidParameter(f"max_speed must be {n} finite values > 0, got {max_speed}")
        self.max_speed = speed
        self.max_speed.setflags(write=False)
        wx = np.ascontiguousarray(self.scheme.wx, dtype=float)
        if wx.shape != (6,):
            raise InvalidParameter(f"the scheme's task weights must have shape (6,), got {wx.shape}")
        self._frames = robot._frames
        # Scratch of one step (never state), and views of the parts Python reads or sets once.
        self._ws = np.zeros(workspace_size(n))
        views = _views(self._ws, n)
        self._J, self._e, self._dx, self._out = views[1], views[3], views[4], views[7]
        views[8][:] = (
            max_linear_speed * self.dt,
            max_angular_speed * self.dt,
            refine,
            0.0 if correction_budget is None else correction_budget,
            0.0 if correction_brake_time is None else 2.0 * self.dt / correction_brake_time,
        )
        self.correction_budget = correction_budget
        self.correction_brake_time = correction_brake_time
        views[9][:] = (robot.lower, robot.upper, speed * self.dt)
        views[11][:] = wx
        # State: q, the applied step and the requested step (rows), written only by a committed step
        # (as is the previous command, kept in the scratch buffer: views[13]).
        self._state = np.zeros((3, n))
        self._cmd = views[13]
        self._q = self._state[0]
        self._dq = self._state[1]
        self._dq_req = self._state[2]
        self._ready = False
        paper = isinstance(self.scheme, Paper) and self.scheme.compiled_only
        self._paper_arrays = self.scheme.arrays if paper else None

    # --- state ------------------------------------------------------------------------------

    def reset(self, q0: npt.ArrayLike) -> None:
        """Start from ``q0`` (within the limits), at rest, with the scheme reset.

        Raises:
            InvalidInput: wrong shape, NaN or inf, or outside the joint limits.
        """
        q = np.array(q0, dtype=float).reshape(-1) if not isinstance(q0, np.ndarray) else q0.astype(float)
        n = self.robot.n
        if q.shape != (n,):
            raise InvalidInput(f"q0 must have shape ({n},), got {np.shape(q0)}")
        if not np.all(np.isfinite(q)):
            raise InvalidInput("q0 contains NaN or inf")
        if np.any(q < self.robot.lower) or np.any(q > self.robot.upper):
            bad = [
                self.robot.joint_names[i]
                for i in np.flatnonzero((q < self.robot.lower) | (q > self.robot.upper))
            ]
            raise InvalidInput(f"q0 is outside the joint limits at {bad}")
        self.scheme.reset(q)
        self._state[:] = 0.0
        self._cmd[:] = 0.0
        self._q[:] = q
        self._out[:] = 0.0
        self._ready = True

    @property
    def q(self) -> FloatArray:
        """The current joint command (a copy)."""
        self._require_ready()
        return self._q.copy()

    def _require_ready(self) -> None:
        if not self._ready:
            raise InvalidInput("call reset(q0) before using the controller")

    # --- the step ---------------------------------------------------------------------------

    def step(self, target_pose: npt.ArrayLike) -> FloatArray:
        """One control cycle towards ``target_pose`` (4, 4); returns the next joint command (a copy).

        Raises:
            InvalidInput: a command that is not a finite rigid transform; the state is unchanged.
        """
        if not self._ready:
            self._require_ready()
        Tt = target_pose
        # A C-contiguous float64 array with 4 columns has strides (32, 8) (cheaper than .flags).
        if not (type(Tt) is np.ndarray and Tt.dtype is _F64 and Tt.strides == (32, 8)):
            Tt = self._coerce(target_pose)
        pa = self._paper_arrays
        if pa is not None:
            flags = _paper_cycle(self._frames, self._ws, self._state, Tt, *pa)
            if flags < 0:
                self._reject(-flags)
        else:
            code = _prepare(self._frames, self._ws, self._q, Tt)
            if code != _OK:
                self._reject(code)
            damping, wq = self.scheme.update(self._q, self._J, self._dx, self._dq_req, error=self._e)
            _finish(
                self._frames,
                self._ws,
                self._state,
                Tt,
                np.ascontiguousarray(wq, dtype=float),
                float(damping),
            )
        return self._q.copy()

    def _coerce(self, target: npt.ArrayLike) -> FloatArray:
        try:
            Tt = np.ascontiguousarray(target, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InvalidInput(f"the command is not a numeric (4, 4) array: {exc}") from None
        if Tt.shape != (4, 4):
            raise InvalidInput(f"the command must have shape (4, 4), got {Tt.shape}")
        return Tt

    def _reject(self, code: int) -> None:
        if code == _NONFINITE_STATE:  # pragma: no cover - the state is checked on every commit
            raise InvalidInput("the controller state is not finite")
        raise InvalidInput(_MESSAGES.get(code, f"the command was rejected (code {code})"))

    # --- the record -------------------------------------------------------------------------

    @property
    def last(self) -> StepRecord:
        """A record of the last step (copies)."""
        self._require_ready()
        s = self.scheme
        e = self._e
        flags = self.flags
        return StepRecord(
            q=self._q.copy(),
            dq=self._dq.copy(),
            dq_requested=self._dq_req.copy(),
            dx=self._dx.copy(),
            error=e.copy(),
            pos_error=float(np.linalg.norm(e[:3])),
            rot_error=float(np.linalg.norm(e[3:])),
            damping=float(self._out[0]),
            joint_weights=np.array(s.joint_weights, dtype=float),
            distances=np.array(s.distances, dtype=float),
            region_damping=np.array(s.region_damping, dtype=float),
            ramps=np.array(s.ramps, dtype=float),
            speed_limited=bool(flags & SPEED_LIMITED),
            limit_clamped=bool(flags & LIMIT_CLAMPED),
            task_bounded=bool(flags & TASK_BOUNDED),
            refined=int(self._out[1]),
        )

    @property
    def damping(self) -> float:
        """The damping used by the last step (cheap: no record is built)."""
        return float(self._out[0])

    @property
    def flags(self) -> int:
        """Bits of the last step: SPEED_LIMITED, LIMIT_CLAMPED, TASK_BOUNDED, SOLVER_FLOOR, HELD."""
        return int(self._out[2])
