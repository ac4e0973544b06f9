r"""The bounded solve: the paper's weighted cost (17) minimised over a box, by a primal active set.

In the scaled variables :math:`z = W_q^{-1} \delta q` the step of one control cycle is

.. math::

    \min_z \; \| b - G z \|^2 + \alpha \| z \|^2 \quad \text{subject to} \quad l \le z \le u,
    \qquad G = W_x J W_q, \; b = W_x \delta x,

the cost (16) of the paper (with :math:`\alpha`, not :math:`\alpha^2`, see :mod:`robustik.wdls`)
with per-joint box bounds. Without active bounds its solution is (17); with them it is what a
bounded least squares keeps and a uniform scaling of (17) afterwards loses.

The method (Lawson and Hanson's, for a box): start from the unconstrained solution clipped into the
box, with the clipped variables fixed at their bounds; solve for the free variables with the fixed
ones held (:func:`_solve_free`); if that point is inside the box, release the fixed variable whose
Lagrange multiplier has the wrong sign (the cost decreases by moving it into the box), else move
towards it as far as the box allows and fix the variable that blocks. Every iterate is feasible,
the cost never increases, and for n <= 7 variables it ends in a few iterations (``iterations``).

The free solve uses the k x k form (17) when more than k variables are free (with
:math:`\alpha = 0` it returns the least-norm solution, so a redundant arm's task step has no
self-motion in it) and the n_F x n_F normal equations otherwise (the least-squares solution of a
square or over-determined task). The normal equations stay accurate where G_F is rank deficient and
``b`` has a part outside its range: the k x k form would amplify that part by the inverse of the
damping floor before ``G_F^T`` cancels it, leaving rounding errors of about ``eps / floor``. Either
factorisation falls back to the solver's damping floor (:data:`robustik.wdls.DAMPING_FLOOR_REL`)
when it is not positive definite.
Nothing is allocated: ``work`` and ``index`` are the caller's.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
import numpy.typing as npt

from robustik.errors import InvalidInput
from robustik.spatial import FloatArray
from robustik.wdls import DAMPING_FLOOR_REL, cholesky_in_place, substitute

__all__ = [
    "AT_LOWER",
    "AT_UPPER",
    "FIXED",
    "FREE",
    "bounded_lsq",
    "bounded_lsq_into",
    "factor_floored",
    "lsq_work_size",
    "substitute",
]

FREE = 0
"""A variable strictly inside its bounds (state code)."""
AT_LOWER = -1
"""A variable held at its lower bound."""
AT_UPPER = 1
"""A variable held at its upper bound."""
FIXED = 2
"""A variable whose bounds coincide."""

_FEASIBLE_REL = 1e-12  # a candidate beyond a bound by less than this fraction of the box is inside
_MULTIPLIER_REL = 1e-12  # a multiplier smaller than this (relative) has no sign


@nb.njit(cache=True)
def lsq_work_size(k: int, n: int) -> int:
    """Length of the ``work`` buffer of :func:`bounded_lsq_into` for G of shape (k, n)."""
    m = max(k, n)
    return 2 * m * m + 3 * m + k + n  # M, C (m x m), y (m), cand (n), r (k), rho (m)


@nb.njit(cache=True)
def factor_floored(M: FloatArray, C: FloatArray, m: int) -> None:
    """Factor the m x m matrix in ``M`` (kept) into ``C``; with the damping floor if it is not PD.

    A pivot counts as zero when it is not above ``DAMPING_FLOOR_REL * max(1, max_i M_ii)``: the
    floor is then added to the diagonal (as :func:`robustik.wdls.wdls_into` does), and again ten
    thousand times larger should rounding defeat it.
    """
    big = 1.0
    for i in range(m):
        big = max(big, M[i * m + i])
    floor = DAMPING_FLOOR_REL * big
    add = 0.0
    for _ in range(4):
        for i in range(m * m):
            C[i] = M[i]
        for i in range(m):
            C[i * m + i] += add
        ok = cholesky_in_place(C, m)
        if ok:
            for j in range(m):
                if C[j * m + j] * C[j * m + j] <= floor and add == 0.0:
                    ok = False
        if ok:
            return
        add = floor if add == 0.0 else add * 1e4


@nb.njit(cache=True)
def gram_free_rows_into(G: FloatArray, index: npt.NDArray[np.int64], nf: int, M: FloatArray) -> None:
    """``M`` (k x k, row-major): ``G_F G_F^T`` of the free columns ``index[:nf]`` of the (k, n) ``G``."""
    k = G.shape[0]
    for i in range(k):
        for p in range(i + 1):
            s = 0.0
            for a in range(nf):
                j = index[a]
                s += G[i, j] * G[p, j]
            M[i * k + p] = s
            M[p * k + i] = s


@nb.njit(cache=True)
def _solve_free(
    G: FloatArray,
    b: FloatArray,
    alpha: float,
    z: FloatArray,
    state: npt.NDArray[np.int64],
    cand: FloatArray,
    index: npt.NDArray[np.int64],
    work: FloatArray,
    factored: bool,
) -> None:
    """``cand``: the minimiser over the free variables with the others held at ``z``; held ones copied.

    ``factored``: ``work`` already holds the factor of ``G G^T + alpha I`` (every variable free).
    """
    k, n = G.shape
    m = max(k, n)
    M = work[: m * m]
    C = work[m * m : 2 * m * m]
    y = work[2 * m * m : 2 * m * m + m]
    r = work[2 * m * m + m + n : 2 * m * m + m + n + k]
    nf = 0
    for j in range(n):
        cand[j] = z[j]
        if state[j] == FREE:
            index[nf] = j
            nf += 1
    if nf == 0:
        return
    for i in range(k):
        s = b[i]
        for j in range(n):
            if state[j] != FREE:
                s -= G[i, j] * z[j]
        r[i] = s
    if nf > k:
        # (17) on the free columns: P = G_F G_F^T + alpha I, y = P^-1 r, z_F = G_F^T y.
        if not (factored and nf == n):
            gram_free_rows_into(G, index, nf, M)
            for i in range(k):
                M[i * k + i] += alpha
            factor_floored(M, C, k)
        for i in range(k):
            y[i] = r[i]
        substitute(C, k, y)
        for a in range(nf):
            j = index[a]
            s = 0.0
            for i in range(k):
                s += G[i, j] * y[i]
            cand[j] = s
    else:
        # The normal equations of the free columns: (G_F^T G_F + alpha I) z_F = G_F^T r.
        for a in range(nf):
            ja = index[a]
            for c in range(a + 1):
                jc = index[c]
                s = 0.0
                for i in range(k):
                    s += G[i, ja] * G[i, jc]
                M[a * nf + c] = s
                M[c * nf + a] = s
            M[a * nf + a] += alpha
            s = 0.0
            for i in range(k):
                s += G[i, ja] * r[i]
            y[a] = s
        factor_floored(M, C, nf)
        substitute(C, nf, y)
        for a in range(nf):
            cand[index[a]] = y[a]


@nb.njit(cache=True)
def bounded_lsq_into(
    G: FloatArray,
    b: FloatArray,
    alpha: float,
    lo: FloatArray,
    hi: FloatArray,
    z: FloatArray,
    state: npt.NDArray[np.int64],
    index: npt.NDArray[np.int64],
    work: FloatArray,
    factored: bool = False,
    warm: npt.NDArray[np.int64] | None = None,
) -> int:
    r"""Minimise ``||b - G z||^2 + alpha ||z||^2`` over ``lo <= z <= hi``; no allocation.

    Args:
        G: (k, n) the weighted Jacobian :math:`W_x J W_q`.
        b: (k,) the weighted task step :math:`W_x \delta x`.
        alpha: The damping, >= 0.
        lo: (n,) lower bounds (finite).
        hi: (n,) upper bounds, ``lo <= hi``.
        z: (n,) receives the minimiser (always within the box).
        state: (n,) receives each variable's state: :data:`FREE`, :data:`AT_LOWER`,
            :data:`AT_UPPER` or :data:`FIXED`.
        index: (n,) int64 scratch.
        work: At least :func:`lsq_work_size` ``(k, n)`` entries.
        factored: Whether ``work[m*m : m*m + k*k]`` (``m = max(k, n)``) already holds the lower
            Cholesky factor of ``G G^T + alpha I`` as :func:`factor_floored` leaves it, for a G of
            more columns than rows (the first solve, every variable free, then takes it).
        warm: (n,) states of a similar problem's solution (the previous control cycle's), or
            ``None``. Where the unconstrained minimiser is outside the box, the search holds, of
            the variables that minimiser puts beyond a bound, only those that ``warm`` holds at the
            same bound, and starts the others free at the bound (instead of holding all of them
            and releasing them one free solve at a time); where ``warm`` holds none of them, the
            start is the same as without it. The minimum is the same. Where the minimiser is
            unique (damped, or the solution's free columns of full column rank, at most k of them)
            it is the same point, but for the last bits of the search's path; where it is not
            (undamped, more free variables than rows), another point of the minimising set may
            come out.

    Returns:
        The number of free solves (>= 1); ``-1`` for inconsistent shapes, an empty box or NaN.
    """
    k, n = G.shape
    if (
        b.shape[0] != k
        or lo.shape[0] != n
        or hi.shape[0] != n
        or z.shape[0] != n
        or state.shape[0] != n
        or index.shape[0] < n
        or work.shape[0] < lsq_work_size(k, n)
        or (warm is not None and warm.shape[0] != n)
    ):
        return -1
    for j in range(n):
        if not (lo[j] <= hi[j]) or not math.isfinite(lo[j]) or not math.isfinite(hi[j]):
            return -1
    m = max(k, n)
    cand = work[2 * m * m + m : 2 * m * m + m + n]
    rho = work[2 * m * m + m + n + k : 2 * m * m + 2 * m + n + k]  # the residual
    # Start: the unconstrained minimiser (every variable free), clipped into the box.
    for j in range(n):
        z[j] = 0.0
        state[j] = FIXED if lo[j] == hi[j] else FREE
        if state[j] == FIXED:
            z[j] = lo[j]
    _solve_free(G, b, alpha, z, state, cand, index, work, factored)
    solves = 1
    for j in range(n):
        if state[j] == FREE:
            if cand[j] <= lo[j]:
                z[j] = lo[j]
                state[j] = AT_LOWER
            elif cand[j] >= hi[j]:
                z[j] = hi[j]
                state[j] = AT_UPPER
            else:
                z[j] = cand[j]
        if not math.isfinite(cand[j]):
            return -1
    held = False
    for j in range(n):
        if state[j] == AT_LOWER or state[j] == AT_UPPER:
            held = True
    if not held:
        return solves  # the unconstrained minimiser is inside the box
    if warm is not None:
        # Hold only the clipped variables that the similar problem's solution also held at the same
        # end; the other clipped ones start free at their bound (still a feasible point). Where
        # none of them was held there, the start is the cold one.
        same = False
        for j in range(n):
            if (state[j] == AT_LOWER or state[j] == AT_UPPER) and warm[j] == state[j]:
                same = True
        if same:
            for j in range(n):
                if (state[j] == AT_LOWER or state[j] == AT_UPPER) and warm[j] != state[j]:
                    state[j] = FREE
    scale = 0.0
    for i in range(k):
        scale = max(scale, abs(b[i]))
    limit = 4 * n + 4
    while solves < limit:
        _solve_free(G, b, alpha, z, state, cand, index, work, False)
        solves += 1
        # The largest step towards the candidate that the box allows, and the variable that blocks.
        t = 1.0
        block = -1
        for j in range(n):
            if state[j] != FREE:
                continue
            tol = _FEASIBLE_REL * (hi[j] - lo[j])
            d = cand[j] - z[j]
            if cand[j] > hi[j] + tol and d > 0.0:
                tj = (hi[j] - z[j]) / d
                if tj < t:
                    t, block = tj, j
            elif cand[j] < lo[j] - tol and d < 0.0:
                tj = (lo[j] - z[j]) / d
                if tj < t:
                    t, block = tj, j
        for j in range(n):
            if state[j] == FREE:
                z[j] = min(max(z[j] + t * (cand[j] - z[j]), lo[j]), hi[j])
        if block >= 0:
            if cand[block] > hi[block]:
                z[block] = hi[block]
                state[block] = AT_UPPER
            else:
                z[block] = lo[block]
                state[block] = AT_LOWER
            continue
        # Inside the box: release the held variable whose multiplier says the cost falls inwards.
        for i in range(k):
            s = b[i]
            for j in range(n):
                s -= G[i, j] * z[j]
            rho[i] = s
        worst = 0.0
        release = -1
        for j in range(n):
            if state[j] != AT_LOWER and state[j] != AT_UPPER:
                continue
            g = alpha * z[j]
            col = 0.0
            for i in range(k):
                g -= G[i, j] * rho[i]
                col += G[i, j] * G[i, j]
            tol = _MULTIPLIER_REL * (math.sqrt(col) * scale + alpha * abs(z[j])) + 1e-300
            # At the lower bound the cost must not fall as z_j grows (g >= 0), at the upper as it
            # shrinks (g <= 0).
            violation = -g if state[j] == AT_LOWER else g
            if violation > tol and violation > worst:
                worst, release = violation, j
        if release < 0:
            break
        state[release] = FREE
    return solves


def bounded_lsq(
    G: npt.ArrayLike,
    b: npt.ArrayLike,
    alpha: float,
    lo: npt.ArrayLike,
    hi: npt.ArrayLike,
    warm: npt.ArrayLike | None = None,
) -> tuple[FloatArray, npt.NDArray[np.int64], int]:
    """:func:`bounded_lsq_into` for Python callers: ``(z, state, solves)``.

    ``warm``: (n,) states to start the search from (:data:`AT_LOWER`, :data:`FREE`,
    :data:`AT_UPPER` or :data:`FIXED`, as ``state`` returns them), or ``None``.

    Raises:
        InvalidInput: inconsistent shapes, an empty or infinite box, NaN, or a ``warm`` that is
            not n states.
    """
    Ga = np.ascontiguousarray(G, dtype=float)
    if Ga.ndim != 2:
        raise InvalidInput(f"G must be a 2-D array, got shape {Ga.shape}")
    k, n = Ga.shape
    ba, la, ha = (np.ascontiguousarray(a, dtype=float).reshape(-1) for a in (b, lo, hi))
    wa = None
    if warm is not None:
        wa = np.asarray(warm)
        states = (AT_LOWER, FREE, AT_UPPER, FIXED)
        if wa.shape != (n,) or wa.dtype.kind not in "iu" or not np.all(np.isin(wa, states)):
            raise InvalidInput(f"warm must be {n} states among {states}, got {warm!r}")
        wa = np.ascontiguousarray(wa, dtype=np.int64)
    z = np.empty(n)
    state = np.empty(n, dtype=np.int64)
    index = np.empty(n, dtype=np.int64)
    work = np.empty(lsq_work_size(k, n))
    solves = bounded_lsq_into(Ga, ba, float(alpha), la, ha, z, state, index, work, False, wa)
    if solves < 0:
        raise InvalidInput("bounded_lsq: inconsistent shapes, an empty or infinite box, or NaN")
    return z, state, solves
