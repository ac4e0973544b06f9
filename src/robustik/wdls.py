r"""The solver: weighted damped least squares by Cholesky, the paper's equations (15), (17) and (18).

Given a task Jacobian ``J`` (m, n), a task-space step ``dx`` (m,), the diagonals ``wx`` (m,) of
:math:`W_x` and ``wq`` (n,) of :math:`W_q`, and the damping :math:`\alpha` (``damping``), the solver
returns the joint step

.. math::

    \delta q = W_q J_w^T (J_w J_w^T + \alpha I)^{-1} W_x \delta x,
    \qquad J_w = W_x J W_q \qquad \text{(15), (17)}

which minimises

.. math::

    \| W_x (\delta x - J \delta q) \|^2 + \alpha \, \| W_q^{-1} \delta q \|^2 .

The paper prints :math:`\alpha^2` in front of the second term in (9) and (16); with
:math:`P_w = J_w J_w^T + \alpha I` as in (13) and (17) the minimiser is that of the cost with
:math:`\alpha` itself, so ``damping`` plays the part of the squared damping :math:`\lambda^2`.
With a joint-space vector ``v`` (n,) the general solution (18) is

.. math::

    y = P_w^{-1} W_x (\delta x - J v), \qquad \delta q = W_q J_w^T y + v,

which minimises :math:`\| W_x (\delta x - J \delta q) \|^2 + \alpha \| W_q^{-1} (\delta q - v) \|^2`.

The algorithm is the paper's five steps (17): form :math:`\delta x_w = W_x \delta x` and :math:`J_w`
(the weights are vectors, so this is a row and column scaling), form the lower triangle of the
symmetric m x m matrix :math:`P_w`, factor it by Cholesky, solve :math:`P_w y = \delta x_w` by two
triangular substitutions, and form :math:`\delta q = W_q J_w^T y`. Nothing is inverted. It works for
n > m (redundant), n = m and n < m (fewer joints than task rows).

Matrices that are not positive definite
    :math:`P_w` is positive definite when :math:`\alpha > 0` or :math:`J_w` has full row rank. It is
    not at an exact singularity with ``damping = 0``, nor when n < m with ``damping = 0``. The solver
    then applies a *damping floor*: when a Cholesky pivot is not above
    ``DAMPING_FLOOR_REL * max(1, max_i P_ii)`` (the *floor*), it forms :math:`P_w` again with the
    damping raised to the floor, factors that, and returns the floor-damped solution, which is finite
    and is the minimiser of the cost above with :math:`\alpha` = floor. For n < m, where
    :math:`P_w` is singular by construction, the damping is raised to the floor at once (a pivot
    test can pass the rounding residue of an ill-conditioned block): the step is then the weighted
    least-squares one to the floor's bias and to the rounding of :math:`J_w^T y` along the lost
    direction (about ``u sigma_max |r| / floor``, r the residual). The kernels report this with the
    return code :data:`WDLS_FLOORED` and the damping actually used; :func:`wdls_info` exposes both.
    A zero joint weight is allowed only with ``damping > 0`` (the paper's rule), so that a joint with
    weight 0 gets exactly ``dq_i = 0`` (or ``v_i`` in the form (18)).

Compiled kernels for other compiled code
    :func:`wdls_into` solves one problem, writing into caller-owned arrays and allocating nothing; it
    is a ``numba.njit`` function meant to be called from the controller's and the batch IK's own
    compiled loops::

        work = np.empty(wdls_work_size(m, n))       # once, outside the loop
        code = wdls_into(J, dx, wx, wq, damping, v, use_v, dq, work)
        if code < 0: ...                            # invalid input; dq holds zeros
        damping_used = work[wdls_work_size(m, n) - 1]

    It validates its inputs itself (shapes, NaN and inf, the weight and damping domains) and returns
    a code instead of raising; on an error code ``out`` is all zeros, never NaN. After a successful
    call ``work`` holds the Cholesky factor, from which :func:`factor_measures` reads the L D L^T
    figures of equation (20) at no extra factorisation. :func:`wdls_batch_into` is the parallel loop
    over a batch that calls :func:`wdls_into` for each item. The Python functions :func:`wdls`,
    :func:`wdls_info` and :func:`ldl_measures` only check the array types and dispatch, and turn an
    error code into an exception from :mod:`robustik.errors`. The package re-exports the function
    as ``robustik.wdls``, which hides this module as an attribute of the package: import the kernels
    with ``from robustik.wdls import wdls_into, wdls_work_size``.

Layout of ``work`` (float64, at least ``wdls_work_size(m, n) = m n + m^2 + m + 1`` entries):
``[0, m n)`` holds :math:`J_w` row-major; ``[m n, m n + m^2)`` the Cholesky factor C of
:math:`P_w` in its lower triangle, row-major (the strict upper triangle is not used); the next m
entries the vector y; the last entry the damping actually used.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba as nb
import numpy as np
import numpy.typing as npt

from robustik.errors import InvalidInput, InvalidParameter, SolverError
from robustik.spatial import FloatArray

__all__ = [
    "DAMPING_FLOOR_REL",
    "WDLS_BAD_INPUT",
    "WDLS_BAD_PARAMETER",
    "WDLS_BAD_SHAPE",
    "WDLS_FAILED",
    "WDLS_FLOORED",
    "WDLS_OK",
    "WdlsInfo",
    "cholesky_in_place",
    "factor_measures",
    "ldl_measures",
    "ldl_measures_into",
    "wdls",
    "wdls_batch_into",
    "wdls_info",
    "wdls_into",
    "wdls_resolve_into",
    "wdls_work_size",
]

# Return codes of the kernels. Non-negative: a solution was written; negative: ``out`` is zeros.
WDLS_OK = 0
"""The solve succeeded with the damping given."""
WDLS_FLOORED = 1
"""P was not positive definite: the solution is the one with the damping raised to the floor."""
WDLS_BAD_SHAPE = -1
"""The array shapes do not agree (or ``work`` is too small)."""
WDLS_BAD_PARAMETER = -2
"""A damping or weight outside its domain: damping < 0, wx <= 0, wq < 0, NaN or inf, or wq_i = 0
with damping = 0."""
WDLS_BAD_INPUT = -3
"""NaN or inf in J, dx or v."""
WDLS_FAILED = -4
"""The factorisation failed even with the damping floor (values so large that P overflows)."""

DAMPING_FLOOR_REL = 1e-12
"""The damping floor relative to ``max(1, max_i P_ii)``: a Cholesky pivot not above it counts as zero."""

# Raise the floor by this factor on the (never observed) occasion that rounding defeats the first one.
_FLOOR_RETRY_FACTOR = 1e4
_FLOOR_RETRIES = 4
# Items per task of the parallel batch loop; each task allocates one work buffer.
_BATCH_CHUNK = 64


# --- compiled kernels --------------------------------------------------------------------------


@nb.njit(cache=True)
def wdls_work_size(m: int, n: int) -> int:
    """Length of the ``work`` buffer for an (m, n) problem: ``m * n + m * m + m + 1``.

    Args:
        m: Task rows (rows of J).
        n: Joints (columns of J).

    Returns:
        The number of float64 entries :func:`wdls_into` and :func:`ldl_measures_into` need.
    """
    return m * n + m * m + m + 1


@nb.njit(cache=True)
def _check_parameters(wx: FloatArray, wq: FloatArray, damping: float) -> bool:
    """True when damping >= 0, wx > 0, wq >= 0, all finite, and wq_i = 0 only with damping > 0."""
    if not (damping >= 0.0) or not math.isfinite(damping):
        return False
    for i in range(wx.shape[0]):
        if not (wx[i] > 0.0) or not math.isfinite(wx[i]):
            return False
    for k in range(wq.shape[0]):
        w = wq[k]
        if not (w >= 0.0) or not math.isfinite(w) or (w == 0.0 and damping == 0.0):
            return False
    return True


@nb.njit(cache=True)
def _all_finite_2d(a: FloatArray) -> bool:
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            if not math.isfinite(a[i, j]):
                return False
    return True


@nb.njit(cache=True)
def _all_finite_1d(a: FloatArray) -> bool:
    for i in range(a.shape[0]):
        if not math.isfinite(a[i]):
            return False
    return True


@nb.njit(cache=True)
def _form_jw(J: FloatArray, wx: FloatArray, wq: FloatArray, work: FloatArray) -> None:
    """Step 2 of (17): ``Jw = Wx J Wq`` into ``work[0 : m n]``, row-major."""
    m, n = J.shape
    for i in range(m):
        wi = wx[i]
        base = i * n
        for k in range(n):
            work[base + k] = wi * J[i, k] * wq[k]


@nb.njit(cache=True)
def _factor(
    m: int, n: int, damping: float, work: FloatArray, accept: float, at_least_floor: bool = False
) -> tuple[bool, float]:
    """Steps 3 and 4a of (17): form the lower triangle of ``P = Jw Jw^T + damping I`` and factor it.

    ``P`` is formed from ``Jw`` in ``work[0 : m n]`` and overwritten by its Cholesky factor C in
    ``work[m n : m n + m m]``. Returns ``(ok, floor)`` with ``floor`` equal to
    ``DAMPING_FLOOR_REL * max(1, max_i P_ii)``; ``ok`` is False when a pivot is not above
    ``accept * floor`` (the factor is then incomplete). With ``at_least_floor`` the damping is
    raised to the floor before the factorisation (P is singular by construction).
    """
    c0 = m * n
    # P, lower triangle only (symmetry): P_ij = sum_k Jw_ik Jw_jk (+ damping on the diagonal).
    pmax = 1.0
    for i in range(m):
        bi = i * n
        for j in range(i + 1):
            bj = j * n
            s = 0.0
            for k in range(n):
                s += work[bi + k] * work[bj + k]
            if i == j:
                s += damping
                if s > pmax:
                    pmax = s
            work[c0 + i * m + j] = s
    floor = DAMPING_FLOOR_REL * pmax
    if not math.isfinite(floor):
        return False, floor
    if at_least_floor and damping < floor:
        for i in range(m):
            work[c0 + i * m + i] += floor - damping
    tol = accept * floor
    # Cholesky-Banachiewicz, row by row, in place: C_ij overwrites P_ij once P_ij has been read.
    for i in range(m):
        ri = c0 + i * m
        for j in range(i + 1):
            rj = c0 + j * m
            s = work[ri + j]
            for k in range(j):
                s -= work[ri + k] * work[rj + k]
            if i == j:
                if not (s > tol):  # also catches NaN
                    return False, floor
                work[ri + i] = math.sqrt(s)
            else:
                work[ri + j] = s / work[rj + j]
    return True, floor


@nb.njit(cache=True)
def cholesky_in_place(M: FloatArray, m: int) -> bool:
    """In place, the lower Cholesky factor of the m x m row-major matrix in ``M``; False if not PD."""
    for j in range(m):
        s = M[j * m + j]
        for p in range(j):
            s -= M[j * m + p] * M[j * m + p]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        M[j * m + j] = d
        for i in range(j + 1, m):
            t = M[i * m + j]
            for p in range(j):
                t -= M[i * m + p] * M[j * m + p]
            M[i * m + j] = t / d
    return True


@nb.njit(cache=True)
def substitute(C: FloatArray, m: int, y: FloatArray) -> None:
    """Solve ``C C^T x = y`` in place (C lower triangular, row-major m x m: :func:`cholesky_in_place`'s)."""
    for i in range(m):
        s = y[i]
        for p in range(i):
            s -= C[i * m + p] * y[p]
        y[i] = s / C[i * m + i]
    for i in range(m - 1, -1, -1):
        s = y[i]
        for p in range(i + 1, m):
            s -= C[p * m + i] * y[p]
        y[i] = s / C[i * m + i]


@nb.njit(cache=True)
def _factor_floored(m: int, n: int, damping: float, work: FloatArray) -> int:
    """Factor ``P`` with ``damping``, or with the damping raised to the floor; record the damping used.

    Returns :data:`WDLS_OK`, :data:`WDLS_FLOORED` or :data:`WDLS_FAILED`.
    """
    last = m * n + m * m + m
    if m > n:
        # Fewer joints than rows: P is singular by construction, and a factor that passes the pivot
        # test only passes it by rounding (an ill-conditioned leading block leaves a residue above
        # the floor, and the step is then far from the least-squares one): take the floor at once.
        ok, floor = _factor(m, n, damping, work, 1e-3, True)
        if ok:
            work[last] = max(damping, floor)
            return WDLS_OK if damping >= floor else WDLS_FLOORED
    else:
        ok, floor = _factor(m, n, damping, work, 1.0)
        if ok:
            work[last] = damping
            return WDLS_OK
    if not math.isfinite(floor):
        return WDLS_FAILED
    used = max(damping, floor)
    for _ in range(_FLOOR_RETRIES):
        # With the damping at the floor every exact pivot is >= floor; rounding may leave one a hair
        # below it, so the refactor accepts pivots above a thousandth of the floor.
        ok, _floor = _factor(m, n, used, work, 1e-3)
        if ok:
            work[last] = used
            return WDLS_FLOORED
        used *= _FLOOR_RETRY_FACTOR
    return WDLS_FAILED


@nb.njit(cache=True)
def _substitute(
    m: int, n: int, wq: FloatArray, v: FloatArray, use_v: bool, out: FloatArray, work: FloatArray
) -> None:
    """Steps 4b and 5 of (17): C C^T y = z in place (z in y's slot of ``work``); dq = Wq Jw^T y (+ v)."""
    y0 = m * n + m * m
    c0 = m * n
    for i in range(m):
        ri = c0 + i * m
        s = work[y0 + i]
        for k in range(i):
            s -= work[ri + k] * work[y0 + k]
        work[y0 + i] = s / work[ri + i]
    for i in range(m - 1, -1, -1):
        s = work[y0 + i]
        for k in range(i + 1, m):
            s -= work[c0 + k * m + i] * work[y0 + k]
        work[y0 + i] = s / work[c0 + i * m + i]
    for k in range(n):
        s = 0.0
        for i in range(m):
            s += work[i * n + k] * work[y0 + i]
        out[k] = wq[k] * s
        if use_v:
            out[k] += v[k]


@nb.njit(cache=True)
def wdls_into(
    J: FloatArray,
    dx: FloatArray,
    wx: FloatArray,
    wq: FloatArray,
    damping: float,
    v: FloatArray,
    use_v: bool,
    out: FloatArray,
    work: FloatArray,
) -> int:
    r"""One weighted damped least-squares solve, equations (17) or (18), into ``out``; no allocation.

    .. math::

        \delta q = W_q J_w^T y + v, \qquad (J_w J_w^T + \alpha I)\, y = W_x (\delta x - J v)

    with :math:`v = 0` unless ``use_v``. Callable from Python and from other ``numba.njit`` code.

    Args:
        J: (m, n) task Jacobian, float64.
        dx: (m,) task-space step.
        wx: (m,) task weights, the diagonal of :math:`W_x`; each > 0.
        wq: (n,) joint weights, the diagonal of :math:`W_q`; each >= 0 (0 only with damping > 0).
        damping: The paper's :math:`\alpha` (the squared damping), >= 0.
        v: (n,) joint-space vector of the general solution (18); read only when ``use_v``, so any
            float64 1-D array (even of length 0) may be passed otherwise.
        use_v: Whether to use ``v``.
        out: (n,) receives the joint step :math:`\delta q`; zeros on an error code.
        work: float64 1-D buffer of at least :func:`wdls_work_size` ``(m, n)`` entries (layout in the
            module docstring); its last used entry receives the damping actually used.

    Returns:
        :data:`WDLS_OK`, :data:`WDLS_FLOORED` (solved with the damping raised to the floor), or a
        negative code: :data:`WDLS_BAD_SHAPE`, :data:`WDLS_BAD_PARAMETER`, :data:`WDLS_BAD_INPUT`,
        :data:`WDLS_FAILED`.
    """
    m, n = J.shape
    if out.shape[0] != n:
        return WDLS_BAD_SHAPE
    out[:] = 0.0
    if (
        dx.shape[0] != m
        or wx.shape[0] != m
        or wq.shape[0] != n
        or (use_v and v.shape[0] != n)
        or work.shape[0] < m * n + m * m + m + 1
    ):
        return WDLS_BAD_SHAPE
    if not _check_parameters(wx, wq, damping):
        return WDLS_BAD_PARAMETER
    if not _all_finite_2d(J) or not _all_finite_1d(dx) or (use_v and not _all_finite_1d(v)):
        return WDLS_BAD_INPUT
    _form_jw(J, wx, wq, work)
    code = _factor_floored(m, n, damping, work)
    if code < 0:
        return code
    # Right-hand side z = Wx (dx - J v), into y's slot.
    y0 = m * n + m * m
    for i in range(m):
        s = dx[i]
        if use_v:
            for k in range(n):
                s -= J[i, k] * v[k]
        work[y0 + i] = wx[i] * s
    _substitute(m, n, wq, v, use_v, out, work)
    for k in range(n):
        if not math.isfinite(out[k]):
            out[:] = 0.0
            return WDLS_FAILED
    return code


@nb.njit(cache=True)
def wdls_resolve_into(
    dx: FloatArray, wx: FloatArray, wq: FloatArray, out: FloatArray, work: FloatArray
) -> None:
    """Solve again for another ``dx`` with the factor a successful :func:`wdls_into` left in ``work``.

    The same J, weights and damping; only steps 4 and 5 of (17) run (two triangular substitutions
    and ``dq = Wq Jw^T y``), without the form (18). For compiled callers; nothing is checked.
    """
    m = dx.shape[0]
    n = out.shape[0]
    y0 = m * n + m * m
    for i in range(m):
        work[y0 + i] = wx[i] * dx[i]
    _substitute(m, n, wq, out, False, out, work)


@nb.njit(cache=True, parallel=True)
def wdls_batch_into(
    J: FloatArray,
    dx: FloatArray,
    wx: FloatArray,
    wq: FloatArray,
    damping: FloatArray,
    v: FloatArray,
    use_v: bool,
    out: FloatArray,
    codes: npt.NDArray[np.int64],
    damping_used: FloatArray,
) -> int:
    """A batch of N solves by :func:`wdls_into`, in parallel; item b of each input is its row b.

    Every input has a leading batch axis of length N or 1 (one row shared by all items), so a shared
    Jacobian, shared weights or one damping need not be copied N times.

    Args:
        J: (N or 1, m, n).
        dx: (N or 1, m).
        wx: (N or 1, m).
        wq: (N or 1, n).
        damping: (N or 1,).
        v: (N or 1, n) when ``use_v``; otherwise any (k, 0) float64 array.
        use_v: Whether to use ``v``.
        out: (N, n) receives the joint steps.
        codes: (N,) int64 receives each item's return code of :func:`wdls_into`.
        damping_used: (N,) receives each item's damping actually used.

    Returns:
        0, or :data:`WDLS_BAD_SHAPE` (and nothing written) when a leading axis is neither N nor 1.
    """
    N = out.shape[0]
    m = J.shape[1]
    n = J.shape[2]
    for a in (J.shape[0], dx.shape[0], wx.shape[0], wq.shape[0], damping.shape[0]):
        if a != N and a != 1:
            return WDLS_BAD_SHAPE
    if (use_v and v.shape[0] != N and v.shape[0] != 1) or codes.shape[0] != N or damping_used.shape[0] != N:
        return WDLS_BAD_SHAPE
    size = wdls_work_size(m, n)
    last = size - 1
    nchunks = (N + _BATCH_CHUNK - 1) // _BATCH_CHUNK
    for c in nb.prange(nchunks):
        work = np.empty(size)  # one buffer per chunk, reused by its items
        for b in range(c * _BATCH_CHUNK, min(N, (c + 1) * _BATCH_CHUNK)):
            vb = v[b if v.shape[0] > 1 else 0]
            codes[b] = wdls_into(
                J[b if J.shape[0] > 1 else 0],
                dx[b if dx.shape[0] > 1 else 0],
                wx[b if wx.shape[0] > 1 else 0],
                wq[b if wq.shape[0] > 1 else 0],
                damping[b if damping.shape[0] > 1 else 0],
                vb,
                use_v,
                out[b],
                work,
            )
            damping_used[b] = work[last] if codes[b] >= 0 else np.nan
    return 0


@nb.njit(cache=True)
def factor_measures(work: FloatArray, m: int, n: int, out: FloatArray) -> None:
    r"""The L D L^T figures of equation (20) from the Cholesky factor left in ``work``.

    With :math:`P_w = C C^T` (C lower triangular), :math:`D_{ii} = C_{ii}^2` and
    :math:`L = C \operatorname{diag}(C)^{-1}` (unit lower triangular) give :math:`P_w = L D L^T`.

    Args:
        work: The buffer of a successful :func:`wdls_into` or :func:`ldl_measures_into` call.
        m: Task rows of that call.
        n: Joints of that call.
        out: (3,) receives :math:`\zeta = \|L\|_\infty` (largest absolute row sum), :math:`d_g` and
            :math:`d_s`, the largest and smallest entries of D.
    """
    c0 = m * n
    zeta = 0.0
    dg = 0.0
    ds = math.inf
    for i in range(m):
        ri = c0 + i * m
        cii = work[ri + i]
        d = cii * cii
        dg = max(dg, d)
        ds = min(ds, d)
        row = 1.0  # the unit diagonal of L
        for j in range(i):
            row += abs(work[ri + j] / work[c0 + j * m + j])
        zeta = max(zeta, row)
    out[0] = zeta
    out[1] = dg
    out[2] = ds


@nb.njit(cache=True)
def ldl_measures_into(
    J: FloatArray, wx: FloatArray, wq: FloatArray, damping: float, work: FloatArray, out: FloatArray
) -> int:
    r"""Factor :math:`P_w = J_w J_w^T + \alpha I` and write the figures of (20) into ``out``.

    The same factorisation as :func:`wdls_into` (damping floor included), without a right-hand side.

    Args:
        J: (m, n) task Jacobian.
        wx: (m,) task weights, each > 0.
        wq: (n,) joint weights, each >= 0 (0 only with damping > 0).
        damping: :math:`\alpha` >= 0.
        work: At least :func:`wdls_work_size` ``(m, n)`` entries; receives the factor.
        out: (3,) receives :math:`(\zeta, d_g, d_s)` (see :func:`factor_measures`); zeros on an error.

    Returns:
        The codes of :func:`wdls_into`.
    """
    m, n = J.shape
    if out.shape[0] != 3:
        return WDLS_BAD_SHAPE
    out[:] = 0.0
    if wx.shape[0] != m or wq.shape[0] != n or work.shape[0] < m * n + m * m + m + 1:
        return WDLS_BAD_SHAPE
    if not _check_parameters(wx, wq, damping):
        return WDLS_BAD_PARAMETER
    if not _all_finite_2d(J):
        return WDLS_BAD_INPUT
    _form_jw(J, wx, wq, work)
    code = _factor_floored(m, n, damping, work)
    if code >= 0:
        factor_measures(work, m, n, out)
    return code


# --- Python API ----------------------------------------------------------------------------------

_F64 = np.dtype(np.float64)
_NO_V = np.zeros(0)
_NO_V_BATCH = np.zeros((1, 0))


class WdlsInfo(NamedTuple):
    """What :func:`wdls_info` returns.

    Attributes:
        dq: (n,) or (..., n) joint step.
        floored: Whether the damping floor was used (P was not positive definite with the damping
            given); a bool, or a bool array of the batch shape.
        damping_used: The damping of the solution returned: the one given, or the floor; a float, or
            an array of the batch shape.
    """

    dq: FloatArray
    floored: bool | npt.NDArray[np.bool_]
    damping_used: float | FloatArray


def _as_float(a: npt.ArrayLike, name: str) -> FloatArray:
    try:
        return np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"{name} must be a numeric array, got {type(a).__name__}: {exc}") from None


def _first_bad(mask: npt.NDArray[np.bool_]) -> tuple[int, ...]:
    return tuple(int(i) for i in np.argwhere(mask)[0])


def _diagnose(
    J: FloatArray,
    dx: FloatArray | None,
    wx: FloatArray,
    wq: FloatArray,
    damping: FloatArray,
    v: FloatArray | None,
    code: int,
) -> Exception:
    """The exception for a negative kernel code, with the offending entry named (slow path only)."""
    if code == WDLS_BAD_SHAPE:
        shapes = f"J {J.shape}" + (f", dx {dx.shape}" if dx is not None else "")
        shapes += f", wx {wx.shape}, wq {wq.shape}" + (f", v {v.shape}" if v is not None else "")
        return InvalidInput(f"array shapes do not agree: {shapes}")
    if code == WDLS_BAD_PARAMETER:
        if not np.all(np.isfinite(damping)) or np.any(damping < 0):
            return InvalidParameter(f"damping must be finite and >= 0, got {damping.tolist()}")
        bad = ~np.isfinite(wx) | ~(wx > 0)
        if np.any(bad):
            return InvalidParameter(
                f"task weights wx must be finite and > 0, got {wx[_first_bad(bad)]!r} at {_first_bad(bad)}"
            )
        bad = ~np.isfinite(wq) | ~(wq >= 0)
        if np.any(bad):
            return InvalidParameter(
                f"joint weights wq must be finite and >= 0, got {wq[_first_bad(bad)]!r} at {_first_bad(bad)}"
            )
        d = np.broadcast_to(damping[..., None], np.broadcast_shapes((*damping.shape, 1), wq.shape))
        bad = np.broadcast_to(wq, d.shape) == 0
        bad &= d == 0
        if np.any(bad):
            return InvalidParameter(
                f"a zero joint weight needs damping > 0 (wq is 0 at {_first_bad(bad)} with damping 0)"
            )
    if code == WDLS_BAD_INPUT:
        for name, a in (("J", J), ("dx", dx), ("v", v)):
            if a is not None and not np.all(np.isfinite(a)):
                return InvalidInput(f"{name} contains NaN or inf (at index {_first_bad(~np.isfinite(a))})")
    return SolverError(
        "the Cholesky factorisation failed even with the damping floor (inputs so large that "
        f"J_w J_w^T overflows?), code {code}"
    )


def _solve(
    J: npt.ArrayLike,
    dx: npt.ArrayLike,
    wx: npt.ArrayLike,
    wq: npt.ArrayLike,
    damping: float | npt.ArrayLike,
    v: npt.ArrayLike | None,
) -> tuple[FloatArray, int | npt.NDArray[np.int64], float | FloatArray]:
    """Validate, dispatch, and raise on a negative code; returns (dq, code(s), damping used)."""
    # Fast path: one problem given as float64 C-contiguous arrays; the kernel checks the rest.
    if (
        type(J) is np.ndarray
        and type(dx) is np.ndarray
        and type(wx) is np.ndarray
        and type(wq) is np.ndarray
        and J.dtype is _F64
        and dx.dtype is _F64
        and wx.dtype is _F64
        and wq.dtype is _F64
        and J.ndim == 2
        and dx.ndim == 1
        and wx.ndim == 1
        and wq.ndim == 1
        and (
            v is None or (type(v) is np.ndarray and v.dtype is _F64 and v.ndim == 1 and v.flags.c_contiguous)
        )
        and isinstance(damping, (float, int))
        and J.flags.c_contiguous
        and dx.flags.c_contiguous
        and wx.flags.c_contiguous
        and wq.flags.c_contiguous
    ):
        # Contiguity keeps to one compiled specialisation; anything else takes the general path.
        n = J.shape[1]
        out = np.empty(n)
        work = np.empty(J.shape[0] * (n + J.shape[0] + 1) + 1)
        d = float(damping)
        if v is None:
            code = wdls_into(J, dx, wx, wq, d, _NO_V, False, out, work)
        else:
            code = wdls_into(J, dx, wx, wq, d, v, True, out, work)
        if code >= 0:
            return out, code, float(work[-1])
    return _solve_general(J, dx, wx, wq, damping, v)


def _solve_general(
    J: npt.ArrayLike,
    dx: npt.ArrayLike,
    wx: npt.ArrayLike,
    wq: npt.ArrayLike,
    damping: float | npt.ArrayLike,
    v: npt.ArrayLike | None,
) -> tuple[FloatArray, int | npt.NDArray[np.int64], float | FloatArray]:
    Ja = _as_float(J, "J")
    dxa = _as_float(dx, "dx")
    wxa = _as_float(wx, "wx")
    wqa = _as_float(wq, "wq")
    da = _as_float(damping, "damping")
    va = None if v is None else _as_float(v, "v")
    if Ja.ndim < 2:
        raise InvalidInput(f"J must have shape (m, n) or (..., m, n), got {Ja.shape}")
    m, n = Ja.shape[-2:]
    for name, a, size, what in (
        ("dx", dxa, m, "m"),
        ("wx", wxa, m, "m"),
        ("wq", wqa, n, "n"),
        ("v", va, n, "n"),
    ):
        if a is not None and (a.ndim == 0 or a.shape[-1] != size):
            raise InvalidInput(
                f"{name} must have shape (..., {what}) = (..., {size}) for J of shape {Ja.shape}, "
                f"got {a.shape}"
            )
    lead = [Ja.shape[:-2], dxa.shape[:-1], wxa.shape[:-1], wqa.shape[:-1], da.shape]
    if va is not None:
        lead.append(va.shape[:-1])
    try:
        batch = np.broadcast_shapes(*lead)
    except ValueError:
        raise InvalidInput(
            f"batch shapes do not broadcast: J {Ja.shape}, dx {dxa.shape}, wx {wxa.shape}, "
            f"wq {wqa.shape}, damping {da.shape}" + ("" if va is None else f", v {va.shape}")
        ) from None

    if batch == ():
        Jc = np.ascontiguousarray(Ja)
        out = np.empty(n)
        work = np.empty(m * (n + m + 1) + 1)
        vc = _NO_V if va is None else np.ascontiguousarray(va)
        code = wdls_into(
            Jc,
            np.ascontiguousarray(dxa),
            np.ascontiguousarray(wxa),
            np.ascontiguousarray(wqa),
            float(da),
            vc,
            va is not None,
            out,
            work,
        )
        if code < 0:
            raise _diagnose(Ja, dxa, wxa, wqa, da, va, code)
        return out, code, float(work[-1])

    N = math.prod(batch)

    def rows(a: FloatArray, tail: tuple[int, ...]) -> FloatArray:
        # (N or 1, *tail), C-contiguous: an input with no batch axes is shared, not copied.
        if a.shape[: a.ndim - len(tail)] in ((), (1,) * (a.ndim - len(tail))):
            return np.ascontiguousarray(a.reshape((1, *tail)))
        return np.ascontiguousarray(np.broadcast_to(a, (*batch, *tail)).reshape((N, *tail)))

    out = np.empty((N, n))
    codes = np.empty(N, dtype=np.int64)
    used = np.empty(N)
    if N:
        status = wdls_batch_into(
            rows(Ja, (m, n)),
            rows(dxa, (m,)),
            rows(wxa, (m,)),
            rows(wqa, (n,)),
            rows(da, ()),
            _NO_V_BATCH if va is None else rows(va, (n,)),
            va is not None,
            out,
            codes,
            used,
        )
        if status < 0:  # pragma: no cover - the shapes were made to agree above
            raise SolverError(f"batch kernel rejected the shapes (code {status})")
        if np.any(codes < 0):
            b = int(np.argmax(codes < 0))
            idx = np.unravel_index(b, batch)

            def item(a: FloatArray | None, tail: int) -> FloatArray | None:
                if a is None:
                    return None
                full = np.broadcast_to(a, (*batch, *a.shape[a.ndim - tail :]))
                return np.asarray(full[idx])

            exc = _diagnose(
                item(Ja, 2),  # type: ignore[arg-type]
                item(dxa, 1),
                item(wxa, 1),  # type: ignore[arg-type]
                item(wqa, 1),  # type: ignore[arg-type]
                item(da, 0),  # type: ignore[arg-type]
                item(va, 1),
                int(codes[b]),
            )
            raise type(exc)(f"batch item {tuple(int(i) for i in idx)}: {exc}")
    return out.reshape((*batch, n)), codes.reshape(batch), used.reshape(batch)


def wdls(
    J: npt.ArrayLike,
    dx: npt.ArrayLike,
    wx: npt.ArrayLike,
    wq: npt.ArrayLike,
    damping: float | npt.ArrayLike,
    v: npt.ArrayLike | None = None,
) -> FloatArray:
    r"""Weighted damped least-squares joint step, the paper's equations (17) and (18).

    .. math::

        \delta q = \arg\min_{\delta q} \| W_x (\delta x - J \delta q) \|^2
                   + \alpha \| W_q^{-1} (\delta q - v) \|^2
                 = W_q J_w^T (J_w J_w^T + \alpha I)^{-1} W_x (\delta x - J v) + v

    with :math:`J_w = W_x J W_q` and :math:`v = 0` when not given (note :math:`\alpha`, not the
    :math:`\alpha^2` printed in (16)). Solved by Cholesky of the m x m matrix; nothing is inverted.
    When that matrix is not positive definite (``damping = 0`` at an exact singularity, or n < m) the
    damping is raised to a tiny floor (see the module docstring and :func:`wdls_info`).

    One problem, or a batch: every argument may have leading batch axes, which broadcast together.

    Args:
        J: (m, n) or (..., m, n) task Jacobian; any n (n > m, n = m or n < m).
        dx: (m,) or (..., m) task-space step (position rows in [m], rotation rows in [rad]).
        wx: (m,) or (..., m) task weights, the diagonal of :math:`W_x`; each > 0.
        wq: (n,) or (..., n) joint weights, the diagonal of :math:`W_q`; each >= 0, and 0 only when
            ``damping > 0`` (a joint with weight 1 is free, a small weight holds it back).
        damping: The paper's :math:`\alpha` >= 0 (the squared damping); a scalar or (...,).
        v: Optional (n,) or (..., n) joint-space vector of the general solution (18).

    Returns:
        (n,) joint step, or (..., n) for a batch.

    Raises:
        InvalidInput: wrong or disagreeing shapes (the message names them), or NaN or inf in J, dx
            or v.
        InvalidParameter: damping < 0, a task weight <= 0, a joint weight < 0, a NaN or inf weight
            or damping, or a zero joint weight with damping 0.
        SolverError: the factorisation failed even with the floor (P overflows float64).
    """
    return _solve(J, dx, wx, wq, damping, v)[0]


def wdls_info(
    J: npt.ArrayLike,
    dx: npt.ArrayLike,
    wx: npt.ArrayLike,
    wq: npt.ArrayLike,
    damping: float | npt.ArrayLike,
    v: npt.ArrayLike | None = None,
) -> WdlsInfo:
    """:func:`wdls`, also reporting whether the damping floor was used and the damping used.

    Args:
        J: As for :func:`wdls`.
        dx: As for :func:`wdls`.
        wx: As for :func:`wdls`.
        wq: As for :func:`wdls`.
        damping: As for :func:`wdls`.
        v: As for :func:`wdls`.

    Returns:
        ``WdlsInfo(dq, floored, damping_used)``.

    Raises:
        InvalidInput: As for :func:`wdls`.
        InvalidParameter: As for :func:`wdls`.
        SolverError: As for :func:`wdls`.
    """
    dq, code, used = _solve(J, dx, wx, wq, damping, v)
    if isinstance(code, np.ndarray):
        return WdlsInfo(dq, code == WDLS_FLOORED, used)
    return WdlsInfo(dq, code == WDLS_FLOORED, float(used))


def ldl_measures(
    J: npt.ArrayLike, wx: npt.ArrayLike, wq: npt.ArrayLike, damping: float
) -> tuple[float, float, float]:
    r"""The figures of Mayorga's damping, equation (20), from :math:`P_w = L D L^T`.

    :math:`P_w = J_w J_w^T + \alpha I` with :math:`J_w = W_x J W_q` (the matrix :func:`wdls` factors;
    with unit weights it is the paper's :math:`J J^T + \alpha I`), L unit lower triangular and D
    diagonal, both from the Cholesky factor C: :math:`D_{ii} = C_{ii}^2`,
    :math:`L = C \operatorname{diag}(C)^{-1}`. The scheme uses :math:`\ell = m \zeta^4 d_g / d_s`.
    When :math:`P_w` is not positive definite the figures are those of the floor-damped matrix, so
    :math:`d_s` is tiny but positive.

    Args:
        J: (m, n) task Jacobian.
        wx: (m,) task weights, each > 0.
        wq: (n,) joint weights, each >= 0 (0 only with damping > 0).
        damping: :math:`\alpha` >= 0.

    Returns:
        ``(zeta, d_g, d_s)``: :math:`\|L\|_\infty` (the largest absolute row sum), and the largest
        and smallest entries of D.

    Raises:
        InvalidInput: wrong shapes, or NaN or inf in J.
        InvalidParameter: as for :func:`wdls`.
        SolverError: the factorisation failed even with the floor.
    """
    Ja = np.ascontiguousarray(_as_float(J, "J"))
    wxa = np.ascontiguousarray(_as_float(wx, "wx"))
    wqa = np.ascontiguousarray(_as_float(wq, "wq"))
    da = _as_float(damping, "damping")
    if Ja.ndim != 2 or wxa.shape != Ja.shape[:1] or wqa.shape != Ja.shape[1:] or da.ndim != 0:
        raise InvalidInput(
            "ldl_measures takes J (m, n), wx (m,), wq (n,) and a scalar damping, got "
            f"J {Ja.shape}, wx {wxa.shape}, wq {wqa.shape}, damping {da.shape}"
        )
    m, n = Ja.shape
    work = np.empty(m * (n + m + 1) + 1)
    out = np.empty(3)
    code = ldl_measures_into(Ja, wxa, wqa, float(da), work, out)
    if code < 0:
        raise _diagnose(Ja, None, wxa, wqa, da, None, code)
    return float(out[0]), float(out[1]), float(out[2])
