r"""Foresight for a redundant arm: look along the self-motion for where the commanded motion stays feasible.

A local objective (a posture, the middle of the ranges) lets a 7-joint arm's self-motion drift, over a
few seconds of tracking, to where the command's velocity needs more than the joints' speed limits, or
against a limit: the task is then lost although another point of the same self-motion would have
followed it with room to spare. This objective looks along the self-motion instead.

A probe walks the self-motion of the current command, one step of :data:`PROBE_STEP` per control
cycle: from the arm's configuration out to :data:`PROBE_RANGE` along the self-motion direction n (the
unit null vector of :math:`W_x J`, kept continuous), then the same on the other side, each step
corrected back onto the command's pose by a Newton step. It stops early at a joint limit. At every
point it passes it computes the score

.. math::

    S(q) = \max_i \frac{|\dot q_i|}{v^{\text{eff}}_i}
         + \gamma \max_i \frac{\rho_i \, \max(\|W_x \dot x\|, s_0)}{v_i}
         + \lambda \sum_i \max\left(0, 1 - \frac{d_i}{D}\right)^2,

where :math:`\dot q = (W_x J)^+ W_x \dot x` is the joint velocity that the command's estimated
velocity :math:`\dot x` needs there, :math:`v^{\text{eff}}_i = \min(v_i, \sqrt{2 a_i d_i^\to})` the
speed joint i can still use towards the limit it moves to (:math:`d_i^\to` away, braking at
:math:`a_i`), :math:`\rho_i` the norm of row i of :math:`(W_x J)^+` (joint i's speed for a unit task
velocity in the worst direction: this keeps the arm where a turn of the command would still be
feasible), and :math:`d_i` the distance to the nearer limit. A full sweep of both sides takes
``2 * PROBE_RANGE / PROBE_STEP`` cycles (0.1 s at 300 Hz). The arm moves along n towards the best
point found, at ``gain`` times its distance along the self-motion, when its score beats the current
configuration's by a margin; otherwise it does not move along the self-motion at all.
"""

from __future__ import annotations

import math

import numba as nb

from robustik._views import matrix_view
from robustik.controller.lsq import factor_floored
from robustik.model.kinematics import _chain
from robustik.spatial import FloatArray, pose_error_into
from robustik.wdls import substitute

__all__ = [
    "FORESIGHT",
    "PROBE",
    "PROBE_RANGE",
    "PROBE_STEP",
    "SLOPE_STEP",
    "foresight_work_size",
    "null_direction_into",
    "probe_step",
    "project_factored",
    "score_into",
]

FORESIGHT = 4
"""The objective's kind (see :mod:`robustik.controller.redundancy`)."""

PROBE_STEP = 0.2
"""[rad] The probe's step along the self-motion per cycle (joint-space length)."""
PROBE_RANGE = 3.0
"""[rad] How far along the self-motion the probe walks on each side."""
SLOPE_STEP = 0.05
"""[rad] h: the local slope of the score along the self-motion is taken between q + h n and q - h n."""

# The probe's memory (the state's ``probe`` vector after its n joint values), by slot.
P_ACTIVE = 0  # 1 while a sweep is under way
P_SIDE = 1  # +1 or -1: the side being swept
P_S = 2  # the distance walked along the self-motion
P_SWEEP_SCORE = 3  # the best score of the sweep so far
P_SWEEP_S = 4  # and where it was
P_BEST_SCORE = 5  # the best score of the last finished sweep on the + side, then the - side
P_BEST_S = 7  # and where, signed
P_NEAR = 9  # the scores at q + h n and q - h n (the local slope along the self-motion)
P_PHASE = 11  # the cycle count of the slope's turns (which of the two is refreshed, and when)
P_SLOPE = 12  # the local slope in use, and its change per cycle (a ramp to the latest: see the controller)
PROBE = 14
"""Entries of the probe's memory after the joint values."""

_SPEED_FLOOR = 0.05  # s_0, the weighted task speed below which the worst-direction term is held


@nb.njit(cache=True)
def foresight_work_size(n: int) -> int:
    """Length of the work buffer of :func:`score_into`, :func:`null_direction_into` (6-row tasks)."""
    return 6 * n + 2 * 36 + 2 * 6 + 2 * n + 6 * (n + 1)


@nb.njit(cache=True)
def _factor_rows(J: FloatArray, wx: FloatArray, wq: FloatArray, work: FloatArray) -> None:
    """``Gw = Wx J Wq`` into ``work`` and the Cholesky factor of ``Gw Gw^T`` (damping floor) after it."""
    k, n = J.shape
    Gw = matrix_view(work[: k * n], k, n)
    M = work[k * n : k * n + k * k]
    C = work[k * n + k * k : k * n + 2 * k * k]
    for i in range(k):
        for j in range(n):
            Gw[i, j] = wx[i] * J[i, j] * wq[j]
    for i in range(k):
        for p in range(i + 1):
            s = 0.0
            for j in range(n):
                s += Gw[i, j] * Gw[p, j]
            M[i * k + p] = s
            M[p * k + i] = s
    factor_floored(M, C, k)


@nb.njit(cache=True)
def project_factored(k: int, n: int, work: FloatArray, v: FloatArray, out: FloatArray) -> float:
    """``out = v - Gw^T (Gw Gw^T)^-1 Gw v`` with the factor of :func:`_factor_rows`; its norm."""
    Gw = matrix_view(work[: k * n], k, n)
    C = work[k * n + k * k : k * n + 2 * k * k]
    y = work[k * n + 2 * k * k : k * n + 2 * k * k + k]
    for i in range(k):
        s = 0.0
        for j in range(n):
            s += Gw[i, j] * v[j]
        y[i] = s
    substitute(C, k, y)
    norm = 0.0
    for j in range(n):
        s = v[j]
        for i in range(k):
            s -= Gw[i, j] * y[i]
        out[j] = s
        norm += s * s
    return math.sqrt(norm)


@nb.njit(cache=True)
def null_direction_into(
    J: FloatArray,
    wx: FloatArray,
    wq: FloatArray,
    previous: FloatArray,
    out: FloatArray,
    unit: FloatArray,
    work: FloatArray,
) -> bool:
    """The unit null vector of ``Wx J Wq`` nearest ``previous`` (its projection, normalised), into ``out``.

    Projecting the previous cycle's direction keeps the direction (and its sign) continuous. When
    ``previous`` is (nearly) in the row space, or zero after a reset, the projection of the unit
    vector of the joint with the largest one is taken instead. With joint weights ``wq`` the vector
    is in the scaled variables ``z = dq / wq``: a joint held back by a small weight takes little part
    in the self-motion. ``unit`` (n,) is scratch; the factor is left in ``work`` (for
    :func:`score_into` with ``factored``, when ``wq`` is all ones). Returns whether a direction was
    found (a task of full row rank with more joints than rows has one).
    """
    k, n = J.shape
    _factor_rows(J, wx, wq, work)
    norm = project_factored(k, n, work, previous, out)
    if not norm > 0.5:  # the previous direction is lost: start from the best unit vector
        best = 0.0
        pick = -1
        for j in range(n):
            for c in range(n):
                unit[c] = 1.0 if c == j else 0.0
            m = project_factored(k, n, work, unit, out)
            if m > best:
                best, pick = m, j
        if pick < 0 or not best > 1e-6:
            return False
        for c in range(n):
            unit[c] = 1.0 if c == pick else 0.0
        norm = project_factored(k, n, work, unit, out)
    scale = 1.0 / norm
    for j in range(n):
        out[j] *= scale
    return True


@nb.njit(cache=True)
def _substitute_columns(C: FloatArray, m: int, Y: FloatArray) -> None:
    """Solve ``C C^T X = Y`` in place for every column of the (m, c) ``Y`` (C as in ``substitute``).

    Each column gets :func:`~robustik.controller.lsq.substitute`'s operations in the same order
    (the same result bit for bit); the columns are the inner loop, so that their chains of
    dependent divisions overlap instead of running one after the other.
    """
    c = Y.shape[1]
    for i in range(m):
        for p in range(i):
            f = C[i * m + p]
            for j in range(c):
                Y[i, j] -= f * Y[p, j]
        d = C[i * m + i]
        for j in range(c):
            Y[i, j] /= d
    for i in range(m - 1, -1, -1):
        for p in range(i + 1, m):
            f = C[p * m + i]
            for j in range(c):
                Y[i, j] -= f * Y[p, j]
        d = C[i * m + i]
        for j in range(c):
            Y[i, j] /= d


@nb.njit(cache=True)
def score_into(
    q: FloatArray,
    J: FloatArray,
    velocity: FloatArray,
    wx: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    max_speed: FloatArray,
    max_accel: FloatArray,
    weights: FloatArray,
    ones: FloatArray,
    work: FloatArray,
    factored: bool,
) -> float:
    """The score S(q) of the module docstring (lower is better).

    Args:
        q: (n,) the configuration.
        J: (6, n) its Jacobian.
        velocity: (6,) the command's velocity estimate [m/s; rad/s].
        wx: (6,) task weights.
        lower: (n,) lower limits.
        upper: (n,) upper limits.
        max_speed: (n,) speed limits.
        max_accel: (n,) acceleration limits.
        weights: (3,) gamma, lambda and D of the score.
        ones: (n,) ones.
        work: :func:`foresight_work_size` entries.
        factored: Whether ``work`` already holds the factor of ``Wx J`` (from
            :func:`null_direction_into` on the same J).
    """
    k, n = J.shape
    if not factored:
        _factor_rows(J, wx, ones, work)
    Gw = matrix_view(work[: k * n], k, n)
    C = work[k * n + k * k : k * n + 2 * k * k]
    base = 8 * n + 2 * 36 + 2 * 6  # (after the parts of the largest task)
    # (Gw Gw^T)^-1 [Gw, Wx v], all n + 1 columns in one pass of the substitutions
    P = matrix_view(work[base : base + k * (n + 1)], k, n + 1)
    speed2 = 0.0
    for i in range(k):
        for j in range(n):
            P[i, j] = Gw[i, j]
        P[i, n] = wx[i] * velocity[i]
        speed2 += P[i, n] * P[i, n]
    _substitute_columns(C, k, P)
    task_speed = max(math.sqrt(speed2), _SPEED_FLOOR)
    need = 0.0
    worst = 0.0
    barrier = 0.0
    for j in range(n):
        qd = 0.0
        for i in range(k):
            qd += Gw[i, j] * P[i, n]
        up = upper[j] - q[j]
        down = q[j] - lower[j]
        towards = up if qd >= 0.0 else down
        v_eff = min(max_speed[j], math.sqrt(2.0 * max_accel[j] * max(towards, 0.0)))
        if qd != 0.0:
            need = max(need, abs(qd) / v_eff if v_eff > 0.0 else math.inf)
        # rho_j = |(Gw Gw^T)^-1 Gw_j|: the norm of row j of the pseudoinverse Gw^T (Gw Gw^T)^-1.
        rho2 = 0.0
        for i in range(k):
            rho2 += P[i, j] * P[i, j]
        worst = max(worst, math.sqrt(rho2) * task_speed / max_speed[j])
        d = min(up, down)
        if d < weights[2]:
            b = 1.0 - max(d, 0.0) / weights[2]
            barrier += b * b
    return float(need + weights[0] * worst + weights[1] * barrier)


@nb.njit(cache=True)
def probe_step(
    frames: FloatArray,
    Tt: FloatArray,
    q: FloatArray,
    direction: FloatArray,
    probe: FloatArray,
    velocity: FloatArray,
    wx: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    max_speed: FloatArray,
    max_accel: FloatArray,
    weights: FloatArray,
    ones: FloatArray,
    T: FloatArray,
    J: FloatArray,
    A0: FloatArray,
    e: FloatArray,
    dirp: FloatArray,
    unit: FloatArray,
    work: FloatArray,
) -> None:
    """One step of the probe along the self-motion of the command ``Tt`` (see the module docstring).

    Args:
        frames: The robot's normalised chain.
        Tt: (4, 4) the command.
        q: (n,) the arm's configuration (a sweep starts there).
        direction: (n,) the arm's self-motion direction (a sweep starts along it).
        probe: (n + PROBE,) the probe's configuration, then its memory (updated).
        velocity: (6,) the command's velocity estimate.
        wx: (6,) task weights.
        lower: (n,) lower limits.
        upper: (n,) upper limits.
        max_speed: (n,) speed limits.
        max_accel: (n,) acceleration limits.
        weights: (4,) the score's weights (:func:`score_into`), then mu, the cost per radian of a
            point's distance along the self-motion.
        ones: (n,) ones.
        T: (4, 4) scratch.
        J: (6, n) scratch.
        A0: A (0, 6) array.
        e: (6,) scratch.
        dirp: (n,) the probe's own direction (kept between cycles: scratch of the caller's state).
        unit: (n,) scratch.
        work: :func:`foresight_work_size` entries.
    """
    n = q.shape[0]
    qp = probe[:n]
    mem = probe[n:]
    if mem[P_ACTIVE] == 0.0:
        side = -mem[P_SIDE] if mem[P_SIDE] != 0.0 else 1.0
        for j in range(n):
            qp[j] = q[j]
            dirp[j] = side * direction[j]
        mem[P_ACTIVE] = 1.0
        mem[P_SIDE] = side
        mem[P_S] = 0.0
        mem[P_SWEEP_SCORE] = math.inf
        mem[P_SWEEP_S] = 0.0
    done = False
    if _chain(frames, qp, T, J, A0):
        done = True
    elif not null_direction_into(J, wx, ones, dirp, dirp, unit, work):
        done = True
    else:
        # The score, plus a cost of the distance: a far point must be better by more to be chosen.
        s = score_into(qp, J, velocity, wx, lower, upper, max_speed, max_accel, weights, ones, work, True)
        s += weights[3] * mem[P_S]
        if mem[P_S] > 0.0 and s < mem[P_SWEEP_SCORE]:
            mem[P_SWEEP_SCORE] = s
            mem[P_SWEEP_S] = mem[P_S]
        # Step along the self-motion, and back onto the command's pose (a Newton step).
        pose_error_into(Tt, T, e)
        k = J.shape[0]
        Gw = matrix_view(work[: k * n], k, n)
        C = work[k * n + k * k : k * n + 2 * k * k]
        y = work[k * n + 2 * k * k : k * n + 2 * k * k + k]
        for i in range(k):
            y[i] = wx[i] * e[i]
        substitute(C, k, y)
        for j in range(n):
            s2 = 0.0
            for i in range(k):
                s2 += Gw[i, j] * y[i]
            qp[j] += PROBE_STEP * dirp[j] + s2
            if not (lower[j] <= qp[j] <= upper[j]):
                done = True
        mem[P_S] += PROBE_STEP
        if mem[P_S] > PROBE_RANGE:
            done = True
    if done:
        slot = 0 if mem[P_SIDE] > 0.0 else 1
        mem[P_BEST_SCORE + slot] = mem[P_SWEEP_SCORE]
        mem[P_BEST_S + slot] = mem[P_SIDE] * mem[P_SWEEP_S]
        mem[P_ACTIVE] = 0.0
