r"""The command and task stages of a control step: the command's check, the pose error, the task step.

The task step ``dx`` is the pose error ``e = [p* - p; log(R* R^T)]`` itself while its position part
is within ``max_linear_speed * dt`` and its rotation part within ``max_angular_speed * dt`` and the
previous step left no error (the common case); otherwise the command's own motion over the cycle,
``f = [p*_k - p*_{k-1}; log(R*_k R*_{k-1}^T)]``, plus the error left from before, ``r = e - f``,
each shortened to those bounds, so that the linearisation holds when the command is far away or
unreachable and the operator's motion is not held back by an old error.

The task's rows (:func:`task_rows_into`): the six rows of the pose, position first, in the base frame
or in the frame of the controlled link's pose now (``task_frame="tool"``), each with a weight of the
task mask; a row of weight 0 is not part of the task (the arm may move freely along it). The solves see
only the active rows, packed (:func:`pack_jacobian_into`, :func:`pack_rows_into`); the six-entry
vectors (error, motion, task step) keep zeros in the inactive rows.

The correction of such an error is budgeted and braked (:func:`_budget`, :func:`_brake`): its
share of the requested joint step keeps within ``correction_budget`` of each joint's speed limit,
and its joint steps follow a deceleration of ``max_speed / correction_brake_time`` that comes to
rest as the error is gone, so that the arm settles on the command instead of overshooting it.
"""

from __future__ import annotations

import math

import numba as nb

from robustik.spatial import (
    POSE_BOTTOM_ROW,
    POSE_NONFINITE,
    POSE_NOT_ROTATION,
    FloatArray,
    check_pose_code,
    pose_error_into,
)
from robustik.wdls import wdls_resolve_into

# Return codes of the command's check.
OK = 0
BAD_SHAPE = 1
NONFINITE = 2
BOTTOM_ROW = 3
NOT_ROTATION = 4
TOO_FAR = 5
NONFINITE_STATE = 6

MESSAGES = {
    BAD_SHAPE: "the command must be a (4, 4) homogeneous transform",
    NONFINITE: "the command contains NaN or inf",
    BOTTOM_ROW: "the command's bottom row must be (0, 0, 0, 1)",
    NOT_ROTATION: "the command's rotation block is not a rotation (orthonormal, det +1)",
    TOO_FAR: "the command's position is beyond 1e6 m",
}
"""What a rejected command is told, by code."""

_ROTATION_TOL = 1e-6  # on max |R^T R - I| and |det R - 1|
_MAX_POSITION = 1e6  # [m]
_NEGLIGIBLE_SHARE = 1e-9  # a correction below this fraction of a step's bound is not budgeted


@nb.njit(cache=True)
def check_command(Tt: FloatArray) -> int:
    """The command's check: :func:`robustik.spatial.check_pose_code`, plus the shape and the range."""
    if Tt.shape[0] != 4 or Tt.shape[1] != 4:
        return BAD_SHAPE
    code = check_pose_code(Tt, _ROTATION_TOL)
    if code == POSE_NONFINITE:
        return NONFINITE
    if code == POSE_BOTTOM_ROW:
        return BOTTOM_ROW
    if code == POSE_NOT_ROTATION:
        return NOT_ROTATION
    if abs(Tt[0, 3]) > _MAX_POSITION or abs(Tt[1, 3]) > _MAX_POSITION or abs(Tt[2, 3]) > _MAX_POSITION:
        return TOO_FAR
    return OK


@nb.njit(cache=True)
def task_rows_into(mask: FloatArray, wx: FloatArray, rows: FloatArray, wk: FloatArray) -> int:
    """The active rows (``mask > 0``) in ``rows`` (their indices, as floats) and their weights in ``wk``.

    ``wk[r] = wx[row] * mask[row]``: the task weight times the mask's weight. Returns k, the number of
    active rows.
    """
    k = 0
    for i in range(6):
        if mask[i] > 0.0:
            rows[k] = i
            wk[k] = wx[i] * mask[i]
            k += 1
    return k


@nb.njit(cache=True)
def to_task_frame_into(T: FloatArray, tool: bool, mask: FloatArray, v: FloatArray, out: FloatArray) -> None:
    """``out``: the base-frame 6-vector ``v`` in the task frame, inactive rows 0 (``out`` may be ``v``).

    In the tool frame both parts are turned by ``R^T`` (R the rotation of ``T``).
    """
    for part in (0, 3):
        x, y, z = v[part], v[part + 1], v[part + 2]
        if tool:
            for r in range(3):
                out[part + r] = T[0, r] * x + T[1, r] * y + T[2, r] * z
        else:
            out[part], out[part + 1], out[part + 2] = x, y, z
    for i in range(6):
        if not mask[i] > 0.0:
            out[i] = 0.0


@nb.njit(cache=True)
def free_axis_error_into(T: FloatArray, Tt: FloatArray, tool: bool, mask: FloatArray, et: FloatArray) -> None:
    """The rotation rows of ``et`` as the swing error when the task leaves one rotation axis free.

    Of the error rotation ``E`` (``R^T R*`` in the tool frame, ``R* R^T`` in the base frame) the
    task asks for the part that is not a turn about the free axis ``a``: ``E = S Tw_a`` (tool; ``Tw_a S``
    in the base frame), ``S`` the least rotation that brings ``a`` where ``E`` brings it. Its
    rotation vector is ``theta w / |w|``, ``w = a x E a`` (``E^T a x a`` in the base frame),
    ``theta`` the angle between the two: perpendicular to ``a`` by construction, it points the
    correction at the axis itself. The rows of ``log(E)`` would not: for a turn of ``phi`` about
    ``a`` on top of a tilt, they turn the tilt's correction by about ``phi / 2`` (a quarter turn at
    ``phi = pi``), and the arm spirals onto its axis. Other masks leave ``et`` as it is.
    """
    free = -1
    for i in range(3, 6):
        if not mask[i] > 0.0:
            if free >= 0:
                return  # two or three rotation rows free: log(E)'s rows as they are
            free = i - 3
    if free < 0:
        return
    # v = E a (tool: R^T R*[:, a]) or E^T a (base: R R*[a, :]); w = a x v (tool) or v x a (base).
    v0, v1, v2 = 0.0, 0.0, 0.0
    for r in range(3):
        if tool:
            x = T[0, r] * Tt[0, free] + T[1, r] * Tt[1, free] + T[2, r] * Tt[2, free]
        else:
            x = T[r, 0] * Tt[free, 0] + T[r, 1] * Tt[free, 1] + T[r, 2] * Tt[free, 2]
        if r == 0:
            v0 = x
        elif r == 1:
            v1 = x
        else:
            v2 = x
    sign = 1.0 if tool else -1.0
    if free == 0:
        w0, w1, w2, c = 0.0, -v2, v1, v0
    elif free == 1:
        w0, w1, w2, c = v2, 0.0, -v0, v1
    else:
        w0, w1, w2, c = -v1, v0, 0.0, v2
    sn = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    angle = math.atan2(sn, c)
    if sn > 1e-300:
        g = sign * angle / sn
        et[3], et[4], et[5] = g * w0, g * w1, g * w2
    elif c < 0.0:  # the axis turned over: half a turn about any perpendicular axis
        other = (free + 1) % 3
        for r in range(3):
            et[3 + r] = math.pi if r == other else 0.0
    else:
        et[3], et[4], et[5] = 0.0, 0.0, 0.0


@nb.njit(cache=True)
def from_task_frame_into(T: FloatArray, tool: bool, v: FloatArray, out: FloatArray) -> None:
    """``out``: the task-frame ``v`` (6,) in the base frame (turned by R in the tool frame)."""
    for part in (0, 3):
        x, y, z = v[part], v[part + 1], v[part + 2]
        if tool:
            for r in range(3):
                out[part + r] = T[r, 0] * x + T[r, 1] * y + T[r, 2] * z
        else:
            out[part], out[part + 1], out[part + 2] = x, y, z


@nb.njit(cache=True)
def pack_rows_into(v: FloatArray, rows: FloatArray, k: int, out: FloatArray) -> None:
    """``out[r] = v[rows[r]]`` for the k active rows."""
    for r in range(k):
        out[r] = v[int(rows[r])]


@nb.njit(cache=True)
def unpack_rows_into(vk: FloatArray, rows: FloatArray, k: int, out: FloatArray) -> None:
    """``out`` (6,): ``vk`` in its rows, zeros elsewhere."""
    for i in range(6):
        out[i] = 0.0
    for r in range(k):
        out[int(rows[r])] = vk[r]


@nb.njit(cache=True)
def pack_jacobian_into(
    T: FloatArray, tool: bool, J: FloatArray, rows: FloatArray, k: int, out: FloatArray
) -> None:
    """``out[:k]``: the active rows of the (6, n) base-frame Jacobian ``J`` in the task frame."""
    n = J.shape[1]
    for r in range(k):
        row = int(rows[r])
        if tool:
            part = 0 if row < 3 else 3
            c = row - part  # the row of R^T: column c of R
            for j in range(n):
                out[r, j] = T[0, c] * J[part, j] + T[1, c] * J[part + 1, j] + T[2, c] * J[part + 2, j]
        else:
            for j in range(n):
                out[r, j] = J[row, j]


@nb.njit(cache=True)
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
def command_motion_into(Tt: FloatArray, command: FloatArray, has_command: bool, f: FloatArray) -> None:
    """The command's motion over the cycle, ``f = [p*_k - p*_{k-1}; log(R*_k R*_{k-1}^T)]``.

    Zero on the first step after a reset (no previous command).
    """
    if has_command:
        pose_error_into(Tt, command, f)
    else:
        for i in range(6):
            f[i] = 0.0


@nb.njit(cache=True)
def bounded_motion_into(f: FloatArray, fb: FloatArray, max_pos: float, max_rot: float) -> bool:
    """``fb``: the command's motion ``f`` with its position and rotation parts bounded; whether shortened."""
    for i in range(6):
        fb[i] = f[i]
    return _bounded(fb, fb, max_pos, max_rot)


@nb.njit(cache=True)
def task_step(
    e: FloatArray,
    f: FloatArray,
    left_error: bool,
    max_pos: float,
    max_rot: float,
    fb: FloatArray,
    dx: FloatArray,
) -> tuple[bool, bool]:
    """The task step ``dx``: the pose error, or the command's motion plus the remaining error, bounded.

    When the previous step left no error to split off and the error's position and rotation parts
    are within the bounds (``max_linear_speed * dt``, ``max_angular_speed * dt``), ``dx = e``
    exactly (the common case). Otherwise ``fb`` receives f', the command's motion ``f`` bounded, and
    ``dx = f' + r'`` with r' the remaining error ``e - f'`` bounded: the operator's motion is not held
    back by an error left from before (a far command, or one the arm could not follow near a
    singularity or a limit), and the correction of that error is split off for the budget and the
    braking (:func:`budget_and_brake`).

    Returns:
        ``(shortened, split)``: whether the bounds shortened the step, and whether it was split.
    """
    p2 = e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
    r2 = e[3] * e[3] + e[4] * e[4] + e[5] * e[5]
    if not left_error and p2 <= max_pos * max_pos and r2 <= max_rot * max_rot:
        for i in range(6):
            dx[i] = e[i]
        return False, False
    shortened = bounded_motion_into(f, fb, max_pos, max_rot)
    for i in range(6):
        dx[i] = e[i] - fb[i]  # r, from the bounded f' (the part of f beyond the bound counts as error)
    if _bounded(dx, dx, max_pos, max_rot):
        shortened = True
    for i in range(6):
        dx[i] += fb[i]
    return shortened, True


@nb.njit(cache=True)
def _scale_correction(dq_req: FloatArray, dq_f: FloatArray, dx: FloatArray, f: FloatArray, s: float) -> None:
    """Scale the correction's share by s: ``dq_req = dq_f + s (dq_req - dq_f)``, ``dx = f' + s (dx - f')``.

    The solution is linear in dx, so both stay consistent.
    """
    for i in range(dq_req.shape[0]):
        dq_req[i] = dq_f[i] + s * (dq_req[i] - dq_f[i])
    for i in range(dx.shape[0]):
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
    for i in range(e.shape[0]):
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
def budget_and_brake(
    e: FloatArray,
    dx: FloatArray,
    fb: FloatArray,
    dq_f: FloatArray,
    wx: FloatArray,
    wq: FloatArray,
    dq_req: FloatArray,
    max_step: FloatArray,
    work: FloatArray,
    budget: float,
    brake: float,
) -> bool:
    """The correction's braking (:func:`_brake`) and budget (:func:`_budget`); whether they scaled it.

    ``dq_req`` is the unbounded solution for ``dx`` whose factor :func:`robustik.wdls.wdls_into` left
    in ``work``; the command's motion f' (``fb``) is solved alone with the same factor (into
    ``dq_f``). ``dx`` and ``dq_req`` are scaled together (the solution is linear in dx).
    """
    moving = False
    for i in range(fb.shape[0]):
        if fb[i] != 0.0:
            moving = True
    if moving:
        wdls_resolve_into(fb, wx, wq, dq_f, work)
    else:
        for i in range(dq_f.shape[0]):
            dq_f[i] = 0.0
    braked = brake > 0.0 and _brake(e, dx, fb, dq_req, dq_f, wx, max_step, brake)
    return _budget(dq_req, dq_f, dx, fb, max_step, budget) or braked


@nb.njit(cache=True)
def reference_into(T: FloatArray, dx: FloatArray, Tr: FloatArray) -> None:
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
