r"""A redundant arm's spare motion: a secondary objective inside the null space of the task.

After the bounded task solve (:mod:`robustik.controller.lsq`) the joints held at a bound are fixed;
the free ones F can move along the null space of their weighted Jacobian :math:`G_F = W_x J_F W_q`
without changing the task to first order. For a 7-joint arm and a 6-row task that space is one
direction; with a joint held at a bound it is usually empty (the step is then left as it is). The
step adds

.. math::

    \delta z = -K \Delta t \, N_F \nabla_z \phi, \qquad
    N_F = I - G_F^T (G_F G_F^T)^{-1} G_F,

the projected gradient of an objective :math:`\phi(q)` at gain K [1/s], shortened so that the step
stays inside the box. This is a true null-space projection, unlike the term of the paper's (18)
with damping > 0, which changes the task and moves a weighted-down joint by its v_i in full (see
``docs/method.md``).

The objectives (:func:`objective_gradient_into`) are local: the distance from a posture, from the
middle of the joint ranges, a barrier at the joint limits. The controller's default looks further
(:mod:`robustik.controller.foresight`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numba as nb
import numpy as np
import numpy.typing as npt

from robustik.controller.lsq import FREE, factor_floored, gram_free_rows_into
from robustik.spatial import FloatArray
from robustik.wdls import substitute

__all__ = [
    "LIMIT_BARRIER",
    "MID_RANGE",
    "NO_OBJECTIVE",
    "POSTURE",
    "Foresight",
    "LimitBarrier",
    "MidRange",
    "Objective",
    "Posture",
    "null_space_step_into",
    "null_work_size",
    "objective_gradient_into",
    "project_null_into",
]

NO_OBJECTIVE = 0
POSTURE = 1
MID_RANGE = 2
LIMIT_BARRIER = 3
FORESIGHT_KIND = 4  # robustik.controller.foresight.FORESIGHT

_CONTINUOUS_HALF_RANGE = math.pi  # [rad] a joint without limits weighs as one with a range of 2 pi
_ROOM = 0.9  # a null-space step shortened by the box takes this fraction of the room it has


@nb.njit(cache=True)
def null_work_size(k: int, n: int) -> int:
    """Length of the work buffer of :func:`project_null_into`."""
    return 2 * k * k + k


@nb.njit(cache=True)
def _half_range(lower: float, upper: float) -> float:
    if math.isfinite(lower) and math.isfinite(upper) and upper > lower:
        return 0.5 * (upper - lower)
    return _CONTINUOUS_HALF_RANGE


@nb.njit(cache=True)
def objective_gradient_into(
    kind: int,
    q: FloatArray,
    reference: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    margin: float,
    grad: FloatArray,
) -> None:
    r"""The gradient of a local objective with respect to q, into ``grad``.

    With :math:`h_i` half of joint i's range (pi for a joint without limits):

    * :data:`POSTURE`: :math:`\phi = \tfrac12 \sum_i (q_i - q^{ref}_i)^2`, the reference a posture
      (the controller's: the configuration of the last reset);
    * :data:`MID_RANGE`: :math:`\phi = \tfrac12 \sum_i ((q_i - m_i) / h_i)^2` with :math:`m_i` the
      middle of each range (a joint counts relative to its range);
    * :data:`LIMIT_BARRIER`: :math:`\phi = \tfrac12 \sum_i (1 - d_i / m)^2` over the joints within
      m (``margin``) of a limit, :math:`d_i` the distance to the nearer limit: zero away from the
      limits, rising to 1/2 at a limit.

    Args:
        kind: The objective.
        q: (n,) joint positions.
        reference: (n,) the posture (read by :data:`POSTURE`).
        lower: (n,) lower limits.
        upper: (n,) upper limits.
        margin: The barrier's width m [rad or m], > 0.
        grad: (n,) receives the gradient.
    """
    for i in range(q.shape[0]):
        g = 0.0
        if kind == POSTURE:
            g = q[i] - reference[i]
        elif kind == MID_RANGE:
            h = _half_range(lower[i], upper[i])
            if math.isfinite(lower[i]) and math.isfinite(upper[i]):
                g = (q[i] - 0.5 * (lower[i] + upper[i])) / (h * h)  # (a joint without limits: no pull)
        elif kind == LIMIT_BARRIER:
            up = upper[i] - q[i]
            down = q[i] - lower[i]
            if up < down and up < margin:
                g = (1.0 - max(up, 0.0) / margin) / margin  # pushes down
            elif down <= up and down < margin:
                g = -(1.0 - max(down, 0.0) / margin) / margin
        grad[i] = g


@nb.njit(cache=True)
def project_null_into(
    G: FloatArray,
    state: npt.NDArray[np.int64],
    v: FloatArray,
    out: FloatArray,
    index: npt.NDArray[np.int64],
    work: FloatArray,
    factored: bool = False,
) -> int:
    r"""``out``: :math:`N_F v` on the free variables (state FREE), 0 on the others.

    Args:
        G: (k, n) the weighted Jacobian.
        state: (n,) the variables' states from the bounded solve.
        v: (n,) the vector to project.
        out: (n,) receives the projection.
        index: (n,) int64 scratch.
        work: :func:`null_work_size` entries.
        factored: Whether ``work`` already holds the factor of the same ``G`` and free set (left
            by a call before on them): it is used as it is instead of being formed again.

    Returns:
        The number of free variables; when it is not above k there is no null space (generically)
        and ``out`` is zero.
    """
    k, n = G.shape
    nf = 0
    for j in range(n):
        out[j] = 0.0
        if state[j] == FREE:
            index[nf] = j
            nf += 1
    if nf <= k:
        return nf
    M = work[: k * k]
    C = work[k * k : 2 * k * k]
    y = work[2 * k * k : 2 * k * k + k]
    if not factored:
        gram_free_rows_into(G, index, nf, M)
        factor_floored(M, C, k)
    for i in range(k):
        s = 0.0
        for a in range(nf):
            j = index[a]
            s += G[i, j] * v[j]
        y[i] = s
    substitute(C, k, y)
    for a in range(nf):
        j = index[a]
        s = v[j]
        for i in range(k):
            s -= G[i, j] * y[i]
        out[j] = s
    return nf


@nb.njit(cache=True)
def null_space_step_into(
    G: FloatArray,
    state: npt.NDArray[np.int64],
    grad_z: FloatArray,
    scale: float,
    z: FloatArray,
    zlo: FloatArray,
    zhi: FloatArray,
    direction: FloatArray,
    index: npt.NDArray[np.int64],
    work: FloatArray,
) -> float:
    """Add ``-scale N_F grad_z`` to ``z``, shortened to stay in ``[zlo, zhi]``; the fraction taken.

    Args:
        G: (k, n) the weighted Jacobian.
        state: (n,) the bounded solve's variable states.
        grad_z: (n,) the objective's gradient in the scaled variables (``wq * dphi/dq``).
        scale: ``gain * dt``, >= 0.
        z: (n,) the task step (scaled variables), updated.
        zlo: (n,) lower bounds of z.
        zhi: (n,) upper bounds of z.
        direction: (n,) receives the unshortened null-space step.
        index: (n,) int64 scratch.
        work: :func:`null_work_size` entries.

    Returns:
        The fraction t in [0, 1] of the step that the box allowed (0 without a null space).
    """
    k, n = G.shape
    if scale <= 0.0 or project_null_into(G, state, grad_z, direction, index, work) <= k:
        return 0.0
    t = 1.0
    for j in range(n):
        d = -scale * direction[j]
        direction[j] = d
        if d > 0.0 and z[j] + d > zhi[j]:
            t = min(t, max(zhi[j] - z[j], 0.0) / d)
        elif d < 0.0 and z[j] + d < zlo[j]:
            t = min(t, max(z[j] - zlo[j], 0.0) / -d)
    if t < 1.0:
        t *= _ROOM  # leave the refinement some room
    for j in range(n):
        z[j] = min(max(z[j] + t * direction[j], zlo[j]), zhi[j])
    return t


# --- the objectives as a user builds them ---------------------------------------------------------


def _check_gain(gain: float) -> None:
    from robustik.errors import InvalidParameter

    if not (
        isinstance(gain, (int, float)) and not isinstance(gain, bool) and math.isfinite(gain) and gain >= 0
    ):
        raise InvalidParameter(f"an objective's gain must be finite and >= 0, got {gain!r}")


@dataclass(frozen=True)
class Posture:
    """Stay near a posture: the configuration of the controller's last reset.

    Attributes:
        gain: K [1/s]: the part of the distance from the posture that the self-motion can remove
            falls as ``exp(-K t)``.
    """

    gain: float = 1.0

    def __post_init__(self) -> None:
        _check_gain(self.gain)

    kind: ClassVar[int] = POSTURE
    margin: ClassVar[float] = 0.0


@dataclass(frozen=True)
class MidRange:
    """Stay near the middle of the joint ranges (each joint's distance relative to its half range).

    Attributes:
        gain: K [1/s]: a joint's distance from the middle falls at about ``K / h^2`` (h its half
            range [rad or m]) along the self-motion.
    """

    gain: float = 1.0

    def __post_init__(self) -> None:
        _check_gain(self.gain)

    kind: ClassVar[int] = MID_RANGE
    margin: ClassVar[float] = 0.0


@dataclass(frozen=True)
class LimitBarrier:
    """Keep away from the joint limits: a quadratic barrier within ``margin`` of each limit.

    Attributes:
        gain: K [1/s].
        margin: The barrier's width [rad or m], > 0.
    """

    gain: float = 1.0
    margin: float = math.radians(20.0)

    def __post_init__(self) -> None:
        from robustik.errors import InvalidParameter

        _check_gain(self.gain)
        if not (math.isfinite(self.margin) and self.margin > 0):
            raise InvalidParameter(f"margin must be finite and > 0, got {self.margin!r}")

    kind: ClassVar[int] = LIMIT_BARRIER


@dataclass(frozen=True)
class Foresight:
    """Keep the arm where the commanded motion stays feasible (:mod:`robustik.controller.foresight`).

    Attributes:
        gain: K [1/s]: the arm moves along its self-motion at K times the distance of the best
            point the probe found (0: no probe).
        slope_gain: K_s [rad^2/s]: and at ``-K_s dS/ds``, down the local slope of the score.
        distance_cost: mu [1/rad]: a point of the self-motion at distance s scores ``S + mu s``, so
            a far point must be better by more to be steered to.
        recovery_gain: K_r [1/s]: while the arm cannot follow the command (a step left an error:
            out of reach, at a bound), its self-motion returns towards the configuration of the last
            step that left none at ``K_r`` times the distance, so that it comes back on the branch
            it left.
        turn_weight: gamma, the weight of the speed needed for the worst direction of the task.
        limit_weight: lambda, the weight of the limit barrier.
        limit_width: D [rad or m], the barrier's width.
        margin: The fraction by which the best point's score must beat the current one's.
    """

    gain: float = 0.0
    slope_gain: float = 0.3
    distance_cost: float = 0.0
    recovery_gain: float = 5.0
    turn_weight: float = 0.01
    limit_weight: float = 1.0
    limit_width: float = 0.3
    margin: float = 0.05

    def __post_init__(self) -> None:
        from robustik.errors import InvalidParameter

        _check_gain(self.gain)
        for name in ("slope_gain", "distance_cost", "recovery_gain", "turn_weight", "limit_weight", "margin"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise InvalidParameter(f"{name} must be finite and >= 0, got {value!r}")
        if not (math.isfinite(self.limit_width) and self.limit_width > 0):
            raise InvalidParameter(f"limit_width must be finite and > 0, got {self.limit_width!r}")

    kind: ClassVar[int] = FORESIGHT_KIND


Objective = Posture | MidRange | LimitBarrier | Foresight
"""A redundancy objective (the controller's ``redundancy``)."""
