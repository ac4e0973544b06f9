r"""Every scheme as one compiled update: a kind code, an int buffer and a float buffer.

A scheme's whole state and parameters live in two flat arrays that the scheme object owns and
exposes through named views, so that a compiled caller (the controller's step) runs any scheme's
update inside its own single compiled call with :func:`scheme_update_into`, and the scheme's
Python ``update`` runs the very same code.

Layout
    ``ints`` (int64): ``[kind, n, R, k, W]`` then the region geometry, R rows of 4
    (:mod:`robustik.schemes.regions`).

    ``floats`` (float64), in order (see :func:`scheme_views`): ``params`` (:data:`PARAMS` entries,
    slots below), ``joint_limits`` (3, n), ``joint_state`` (4, n), ``table`` (R, 1 + n),
    ``region_state`` (R, 4 + n) and ``work`` (W). The rows of ``joint_state`` and the columns of
    ``region_state`` are those of :mod:`robustik.schemes.equations`. A scheme without regions or
    ramps (the classic ones) reports its measure in ``region_state[0]`` (distance and damping) and
    keeps unit weights and ramps.

Parameter slots
    0-6 are those of :func:`robustik.schemes.equations.singular_region_into` and
    :func:`~robustik.schemes.equations.limit_ramps_into` (``alpha_0, w_q0s, w_q0l, delta u,
    directional, alpha_0l, delta u_+``); for the classic kinds slot 0 is their alpha_0 (or the
    constant damping, or the gain). :data:`P_EDGE` and :data:`P_EXTRA` hold a kind's own constants
    (the edge sigma_0 and the component threshold of
    :class:`~robustik.schemes.SingularValues`, w_0 of (19), l_0 and m of (20)); :data:`P_MEMORY` the
    damping that (20) carries from one update to the next, or whether the SVD of
    :class:`~robustik.schemes.SingularValues` has vectors to start from; :data:`P_DEFERRED` the rows
    of the task whose distances an update left to be computed when read, :data:`P_DEFERRED_MEMORY`
    whether that computation has vectors to start from; :data:`P_DAMPING` and
    :data:`P_CONDITIONING` receive the damping of the last update: all of (28), and the part that
    conditions the solve (without the joint-limit damping (27), which a controller that bounds the
    joints' steps by their limits does not need).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba as nb
import numpy as np
import numpy.typing as npt

from robustik._views import matrix_view
from robustik.schemes.equations import (
    DAMPING,
    DISTANCE,
    LIMIT_DAMPING,
    PREVIOUS,
    SINGULAR_RAMP,
    WEIGHTS,
    all_finite,
    combine_into,
    limit_ramps_into,
    singular_damping,
    singular_region_into,
)
from robustik.schemes.regions import GIVEN, region_distance
from robustik.spatial import FloatArray
from robustik.wdls import cholesky_in_place, ldl_measures_into, substitute

__all__ = [
    "CONDITION",
    "CONSTANT",
    "ERROR",
    "HEADER",
    "MANIPULABILITY",
    "PARAMS",
    "P_CONDITIONING",
    "P_DAMPING",
    "P_DEFERRED",
    "P_DEFERRED_MEMORY",
    "P_EDGE",
    "P_EXTRA",
    "P_MEMORY",
    "REGIONS",
    "SINGULAR_VALUES",
    "SchemeViews",
    "allocate",
    "deferred_distances_into",
    "gram_root",
    "jacobi_svd_into",
    "limit_damping_of",
    "paper_update_into",
    "scheme_update_into",
    "scheme_views",
    "singular_values_above",
    "singular_values_update_into",
    "singular_values_work_size",
]

IntArray = npt.NDArray[np.int64]

# Kinds.
CONSTANT = 0
"""A fixed damping (:class:`~robustik.schemes.Constant`, :class:`~robustik.schemes.Undamped`)."""
MANIPULABILITY = 1
"""Equation (19) (:class:`~robustik.schemes.NakamuraHanafusa`)."""
CONDITION = 2
"""Equation (20) (:class:`~robustik.schemes.Mayorga`)."""
ERROR = 3
"""Equation (21) (:class:`~robustik.schemes.ChanLawrence`)."""
REGIONS = 4
"""Equations (22)-(29) with geometric regions (:class:`~robustik.schemes.Paper`)."""
SINGULAR_VALUES = 5
"""Equations (22)-(29) with singular values as distances (:class:`~robustik.schemes.SingularValues`)."""

HEADER = 5
"""Entries of ``ints`` before the geometry: kind, n, R, k, W."""
PARAMS = 16
"""Entries of ``params``."""
P_EDGE = 7
P_EXTRA = 8
P_MEMORY = 9
P_DEFERRED = 10
P_DEFERRED_MEMORY = 11
P_DAMPING = 14
P_CONDITIONING = 15


class SchemeViews(NamedTuple):
    """Named views of a scheme's float buffer (see the module docstring)."""

    params: FloatArray
    joint_limits: FloatArray
    joint_state: FloatArray
    table: FloatArray
    region_state: FloatArray
    work: FloatArray


@nb.njit(cache=True, inline="always")
def scheme_views(ints: IntArray, floats: FloatArray) -> SchemeViews:
    """The named views of ``floats`` (no copy)."""
    n = ints[1]
    R = ints[2]
    W = ints[4]
    o = 0
    params = floats[o : o + PARAMS]
    o += PARAMS
    joint_limits = matrix_view(floats[o : o + 3 * n], 3, n)
    o += 3 * n
    joint_state = matrix_view(floats[o : o + 4 * n], 4, n)
    o += 4 * n
    table = matrix_view(floats[o : o + R * (1 + n)], R, 1 + n)
    o += R * (1 + n)
    region_state = matrix_view(floats[o : o + R * (4 + n)], R, 4 + n)
    o += R * (4 + n)
    work = floats[o : o + W]
    return SchemeViews(params, joint_limits, joint_state, table, region_state, work)


def allocate(kind: int, n: int, k: int, regions: int, work: int) -> tuple[IntArray, FloatArray]:
    """A scheme's zeroed buffers: ``(ints, floats)`` with the header set and no geometry yet."""
    ints = np.zeros(HEADER + 4 * regions, dtype=np.int64)
    ints[:HEADER] = (kind, n, regions, k, work)
    floats = np.zeros(PARAMS + 7 * n + regions * (5 + 2 * n) + work)
    return ints, floats


@nb.njit(cache=True)
def paper_update_into(
    A: FloatArray,
    tip: FloatArray,
    q: FloatArray,
    dq_prev: FloatArray,
    geometry: IntArray,
    region_table: FloatArray,
    region_state: FloatArray,
    joint_limits: FloatArray,
    joint_state: FloatArray,
    params: FloatArray,
) -> float:
    """One update of the paper's scheme, (22)-(29), from the joint origins and axes; no allocation.

    Args:
        A: (n, 6) each joint's origin and unit axis in the base frame (the kinematics kernel's ``A``).
        tip: (3,) the tip's origin in the base frame.
        q: (n,) joint positions.
        dq_prev: (n,) previous joint step (zeros on the first step).
        geometry: (R, 4) int64 region encoding (see :mod:`robustik.schemes.regions`).
        region_table: (R, 1 + n) edges and joint sets.
        region_state: (R, 4 + n) written: distances, damping, the weights' ramps, the previous
            distances and the weights (see :mod:`robustik.schemes.equations`); the distance of a
            :data:`~robustik.schemes.regions.GIVEN` region is read from it.
        joint_limits: (3, n) lower, upper, d0l.
        joint_state: (4, n) ramps (read and written), limit damping and weights, and the joint
            weights w_q (written).
        params: (6,) alpha_0, w_q0s, w_q0l, delta u, directional (1.0 or 0.0), alpha_0 at a limit.

    Returns:
        alpha of (28), or NaN (nothing meaningful written) when q or dq_prev holds NaN or inf.
    """
    if not all_finite(q) or not all_finite(dq_prev):
        return math.nan
    for r in range(geometry.shape[0]):
        if geometry[r, 0] == GIVEN:
            d = region_state[r, DISTANCE]
        else:
            d = region_distance(geometry[r], A, tip)
        singular_region_into(d, region_table[r, 0], region_table[r, 1:], params, region_state[r])
    limit_ramps_into(q, dq_prev, joint_limits, joint_state, params[5], params[2], params[3], params[6])
    return combine_into(region_state, joint_state)


# One-sided Jacobi: a pair of columns counts as orthogonal below this relative inner product, and
# the sweeps stop after this many (a 6 x 7 matrix needs 5 to 8).
_ORTHOGONAL = 1e-15
_MAX_SWEEPS = 40
# The control cycle's SVD stops after a sweep in which no pair's relative inner product (the cosine
# of its columns) was above this: the cyclic method converges quadratically, so the pairs it leaves
# are at about its square (1e-4), and the singular values are within about 1e-8 of themselves of
# their limits (1e-4 when two are close; along a random walk of 6 x 6 and 6 x 7 Jacobians at most
# 1.5e-6 against numpy): ample for a damping schedule, and the next cycle starts from these vectors
# and goes on converging. With a warm start a control cycle then takes one sweep, rarely two,
# instead of three or four.
_SETTLED = 1e-2
# Columns below this, relative to ||G||_F^2 (singular values under 1e-10 of ||G||: rounding noise,
# whose cosines stay at random), or below the caller's ``floor``, or among the n - k shortest when
# n > k (the null space's, such as the seventh column of a 6 x 7 Jacobian), are rotated but do not
# hold the sweeps up.
_TINY = 1e-20
# Relative to ||G||_F^2, the squared norm of a column that is zero to working precision (eps^2 / 100).
_NEGLIGIBLE = 1e-34


@nb.njit(cache=True)
def jacobi_svd_into(
    G: FloatArray,
    V: FloatArray,
    s: FloatArray,
    warm: bool = False,
    floor: float = 0.0,
    settled: float = 0.0,
) -> int:
    """Singular values and right singular vectors of G (k, n) by one-sided Jacobi; no allocation.

    Plane rotations applied on the right make the columns of ``G V`` mutually orthogonal (Hestenes'
    method); their norms are then the singular values and V holds the right singular vectors. The
    method is accurate to a small multiple of the unit roundoff relative to each singular value, small
    ones included, which is what a distance from a singularity needs; with ``settled`` > 0 the sweeps
    stop earlier (see ``_SETTLED``), and below ``floor`` a singular value is accurate to about
    ``floor`` only.

    With ``warm`` the rotations start from the orthogonal V given (the previous control cycle's,
    for a Jacobian that has changed little): G is first replaced by ``G V``, and one or two sweeps
    then suffice instead of five to eight from the identity.

    Args:
        G: (k, n) matrix, overwritten by ``G V`` (columns ``sigma_j u_j``).
        V: (n, n) receives the right singular vectors as columns (with ``warm``: read first).
        s: (n,) receives the column norms ``sigma_j``, unsorted (n - k of them are 0 when n > k).
        warm: Whether to start from the V given.
        floor: Singular values below this need not converge (relatively) for the sweeps to stop.
        settled: The sweeps stop after one whose largest cosine between two columns (of those that
            count) was at most this; 0: after one that rotated none of them.

    Returns:
        The number of sweeps (``_MAX_SWEEPS + 1`` if it did not converge, which does not happen for
        finite input).
    """
    k, n = G.shape
    if warm:
        for i in range(k):
            for j in range(n):
                acc = 0.0
                for p in range(n):
                    acc += G[i, p] * V[p, j]
                s[j] = acc
            for j in range(n):
                G[i, j] = s[j]
    else:
        for i in range(n):
            for j in range(n):
                V[i, j] = 0.0
            V[i, i] = 1.0
    # A column whose squared norm is below this is zero to working precision: leave it alone (else
    # the rotations of an exact null column chase denormals).
    frob2 = 0.0
    for i in range(k):
        for j in range(n):
            frob2 += G[i, j] * G[i, j]
    negligible = _NEGLIGIBLE * frob2
    small = max(_TINY * frob2, floor * floor)
    sweeps = 0
    while sweeps <= _MAX_SWEEPS:
        sweeps += 1
        largest = 0.0  # the largest relative inner product of the sweep
        # The n - k shortest columns (n > k) tend to the null space: their cosines say nothing.
        for j in range(n):
            a = 0.0
            for i in range(k):
                a += G[i, j] * G[i, j]
            s[j] = a
        for _ in range(n - k):
            shortest = -1
            for j in range(n):
                if s[j] >= 0.0 and (shortest < 0 or s[j] < s[shortest]):
                    shortest = j
            s[shortest] = -1.0
        for p in range(n - 1):
            for r in range(p + 1, n):
                a = 0.0
                b = 0.0
                g = 0.0
                for i in range(k):
                    a += G[i, p] * G[i, p]
                    b += G[i, r] * G[i, r]
                    g += G[i, p] * G[i, r]
                if a <= negligible or b <= negligible:
                    continue
                ratio = abs(g) / (math.sqrt(a) * math.sqrt(b))
                if ratio <= _ORTHOGONAL:
                    continue
                if a > small and b > small and s[p] >= 0.0 and s[r] >= 0.0:
                    largest = max(largest, ratio)
                zeta = (b - a) / (2.0 * g)
                t = (1.0 if zeta >= 0.0 else -1.0) / (abs(zeta) + math.hypot(1.0, zeta))
                c = 1.0 / math.sqrt(1.0 + t * t)
                sn = c * t
                for i in range(k):
                    x = G[i, p]
                    y = G[i, r]
                    G[i, p] = c * x - sn * y
                    G[i, r] = sn * x + c * y
                for i in range(n):
                    x = V[i, p]
                    y = V[i, r]
                    V[i, p] = c * x - sn * y
                    V[i, r] = sn * x + c * y
        if largest <= settled:
            break
    for j in range(n):
        a = 0.0
        for i in range(k):
            a += G[i, j] * G[i, j]
        s[j] = math.sqrt(a)
    return sweeps


# Below this fraction of the edge a singular value needs no relative accuracy: the damping of (22) is
# then within 2e-3 alpha_0 of its value at 0.
_FLOOR = 1e-3
# The update skips the SVD where every watched singular value is certified to be at least this
# multiple of the edge (outside every region, where (22)-(23) give no damping and unit weights). Any
# value >= 1 + 2 SINGULAR_DEADBAND keeps the ramps' next decision that of the full update (see
# :func:`singular_values_update_into`); a little more leaves the SVD to the cycles near the edge.
_CERTIFIED = 1.01
# Rounding margin of the certificate, relative to the trace of the Gram matrix: the Gram product and
# its Cholesky factorization (m <= 7) each perturb its eigenvalues by at most about (m + n) eps times
# the trace, some 3e-15 here.
_GRAM_ROUNDING = 1e-12
# The anchor of the certificate, at the end of the work: the weighted Jacobian G_a of the last
# update whose certificate was computed (its k n entries before the last _ANCHOR), a certified lower
# bound on its smallest singular value, and its rows (0: none).
_ANCHOR = 2
_A_BOUND = 0
_A_ROWS = 1
# The lower bound from the certificate's factor is taken this much smaller than computed. (The
# guard that matters is the certificate's rounding margin, left out of the bound: the error of
# 1 / ||L^-1||_F^2 is at most about m eps ||L||^2 <= m eps trace, far below that margin.)
_ANCHOR_SAFETY = 1e-6


@nb.njit(cache=True)
def singular_values_work_size(k: int, n: int) -> int:
    """Length of the ``work`` buffer of :func:`singular_values_update_into`.

    ``2 n n`` for the right singular vectors (the update's and :func:`deferred_distances_into`'s),
    ``3 n`` for two sets of singular values and the memberships, ``k n`` for the weighted Jacobian,
    ``m m`` (``m = min(k, n)``) for its Gram matrix, and at the end the anchor of the certificate
    (``k n`` and :data:`_ANCHOR`: see :func:`singular_values_update_into`).
    """
    m = min(k, n)
    return 2 * n * n + 3 * n + k * n + m * m + k * n + _ANCHOR


@nb.njit(cache=True, inline="always")
def _work_views(work: FloatArray, k: int, n: int) -> tuple[FloatArray, ...]:
    # The parts kept from one update to the next (the vectors of the warm starts) come first, so
    # that a task with fewer rows (a masked command) finds them where the last update left them.
    V = matrix_view(work[: n * n], n, n)
    o = n * n
    V_deferred = matrix_view(work[o : o + n * n], n, n)
    o += n * n
    s = work[o : o + n]
    o += n
    s_deferred = work[o : o + n]
    o += n
    membership = work[o : o + n]
    o += n
    G = matrix_view(work[o : o + k * n], k, n)
    o += k * n
    m = min(k, n)
    M = work[o : o + m * m]
    return V, V_deferred, s, s_deferred, membership, G, M


@nb.njit(cache=True, inline="always")
def _gram_into(G: FloatArray, M: FloatArray) -> float:
    """The smaller Gram matrix of G (``G G^T`` or ``G^T G``, m x m, row-major) into ``M``; its trace.

    Only the lower triangle is written (what :func:`~robustik.wdls.cholesky_in_place` reads).
    """
    k, n = G.shape
    m = min(k, n)
    trace = 0.0
    if k <= n:
        for i in range(k):
            for j in range(i + 1):
                acc = 0.0
                for p in range(n):
                    acc += G[i, p] * G[j, p]
                M[i * m + j] = acc
            trace += M[i * m + i]
    else:
        for i in range(n):
            for j in range(i + 1):
                acc = 0.0
                for p in range(k):
                    acc += G[p, i] * G[p, j]
                M[i * m + j] = acc
            trace += M[i * m + i]
    return trace


@nb.njit(cache=True)
def singular_values_above(G: FloatArray, bound: float, M: FloatArray) -> bool:
    r"""Whether every singular value of G (k, n) is certainly at least ``bound``; no allocation.

    The Cholesky factorization of the smaller Gram matrix (:math:`G G^T` or :math:`G^T G`, m x m)
    less :math:`\text{bound}^2 I` exists exactly when its smallest eigenvalue, the smallest singular
    value squared, is above :math:`\text{bound}^2`; the shift includes a rounding margin
    (:data:`_GRAM_ROUNDING` times the trace), so that a factorization that completes in floating
    point proves the bound. About m^2 (n + m / 3) flops, a quarter of one Jacobi sweep's (the warm
    SVD it stands in for takes a product with the previous vectors and one or two sweeps).

    Args:
        G: (k, n) matrix.
        bound: >= 0.
        M: (m m,) work, m = min(k, n); receives the factor (row-major).

    Returns:
        True only if the smallest of the min(k, n) singular values is >= ``bound`` (False may also
        mean that it is within the rounding margin of it, or that G holds NaN).
    """
    m = min(G.shape[0], G.shape[1])
    trace = _gram_into(G, M)
    shift = bound * bound + _GRAM_ROUNDING * trace
    for i in range(m):
        M[i * m + i] -= shift
    return cholesky_in_place(M, m)


@nb.njit(cache=True, inline="always")
def _inverse_square_sum(L: FloatArray, m: int, x: FloatArray) -> float:
    """``||L^-1||_F^2`` for the lower triangular row-major m x m factor L (``x``: m entries of scratch).

    Column c of ``L^-1`` by forward substitution (its entries above c are 0); the sum of its squares.
    This is ``trace((L L^T)^-1)``, the sum of the inverse eigenvalues of ``L L^T``: its inverse is a
    lower bound on the smallest eigenvalue (within a factor m of it, and close to it where the
    smallest is well below the next).
    """
    total = 0.0
    for c in range(m):
        for i in range(c, m):
            acc = 1.0 if i == c else 0.0
            for p in range(c, i):
                acc -= L[i * m + p] * x[p]
            x[i] = acc / L[i * m + i]
            total += x[i] * x[i]
    return total


# Inverse iteration for the smallest singular value: it stops when the residual of the iterate is
# below this fraction of the Rayleigh quotient (the quotient is then accurate to about its square
# over the relative gap to the next eigenvalue), after at most _INVERSE_STEPS solves.
_INVERSE_RESIDUAL = 1e-5
_INVERSE_STEPS = 8
# The certificate of the result: the Gram matrix less the estimate, less this fraction of it (or
# the rounding margin, if larger), must factor.
_INVERSE_CERTIFIED = 1e-6


@nb.njit(cache=True)
def smallest_singular_value(
    G: FloatArray, M: FloatArray, gram: FloatArray, x: FloatArray, y: FloatArray
) -> float:
    r"""The smallest of the min(k, n) singular values of G (k, n), its square certified; -1 where not found.

    :math:`\lambda = \sigma_{\min}^2` is the smallest eigenvalue of the smaller Gram matrix (as
    :func:`singular_values_above`). Inverse iteration: each step solves :math:`M y = x` with the
    Cholesky factor of M and takes the Rayleigh quotient :math:`1 / x^T y` (unit x), an upper bound
    of :math:`\lambda` that converges by about :math:`(\sigma_{\min} / \sigma_{\text{next}})^4` a
    step: two to four solves near a singularity, where it is used, from the last call's vector
    (``x``: the start, with a fixed vector of no special direction added, so that it is not
    orthogonal to the one sought by construction; the proof below covers an iteration that settles
    on another eigenvalue all the same). A Cholesky factorization of M less the estimate less
    :math:`\delta = \max(10^{-6} \lambda, \mu)` (:math:`\mu` the rounding margin,
    :data:`_GRAM_ROUNDING` times the trace) then proves that no eigenvalue lies lower: :math:`\lambda`
    is certain to within :math:`\delta + \mu` below the estimate. That is an absolute accuracy in
    :math:`\sigma^2`, which is what a damping needs: (22) is linear in it. (The Gram matrix squares
    the condition number, so a :math:`\sigma_{\min}` far below :math:`10^{-3}` of the largest is
    not resolved relatively; an estimate below :math:`\mu` is returned as it is.) Where the
    iteration has not settled in :data:`_INVERSE_STEPS` (the next singular value close above) or
    the certificate fails (it settled on another eigenvalue, or rounding) the result is -1, and
    the caller takes a full SVD. No allocation.

    Args:
        G: (k, n) matrix (finite).
        M: (m m,) work, m = min(k, n).
        gram: (m m,) work (the Gram matrix, kept for the certificate).
        x: (>= m,) the start vector (read) and the last iterate (written).
        y: (>= m,) work.

    Returns:
        sigma_min >= 0 (0 where the Gram matrix is singular to rounding), or -1.
    """
    m = min(G.shape[0], G.shape[1])
    margin = _GRAM_ROUNDING * _gram_into(G, M)
    for i in range(m * m):
        gram[i] = M[i]
    if not cholesky_in_place(M, m):
        return 0.0  # sigma_min^2 is within the rounding of the Gram matrix
    norm = 0.0
    for i in range(m):
        xi = x[i] if math.isfinite(x[i]) else 0.0
        x[i] = xi + 1e-3 * (1.0 + 0.61803398875 * i) / m
        norm += x[i] * x[i]
    scale = 1.0 / math.sqrt(norm)
    for i in range(m):
        x[i] *= scale
    estimate = math.inf
    settled = False
    for _ in range(_INVERSE_STEPS):
        for i in range(m):
            y[i] = x[i]
        substitute(M, m, y)  # y = M^-1 x
        quotient = 0.0
        norm = 0.0
        for i in range(m):
            quotient += x[i] * y[i]
            norm += y[i] * y[i]
        if not (quotient > 0.0 and math.isfinite(norm)):
            return -1.0
        residual = 0.0
        for i in range(m):
            residual += (y[i] - quotient * x[i]) ** 2
        estimate = 1.0 / quotient
        scale = 1.0 / math.sqrt(norm)
        for i in range(m):
            x[i] = y[i] * scale
        if residual <= (_INVERSE_RESIDUAL * quotient) ** 2:
            settled = True
            break
    if estimate <= margin:
        return math.sqrt(estimate)  # (an upper bound within the rounding of 0)
    if not settled:
        return -1.0
    shift = estimate - max(_INVERSE_CERTIFIED * estimate, margin)
    for i in range(m * m):
        M[i] = gram[i]
    for i in range(m):
        M[i * m + i] -= shift
    if not cholesky_in_place(M, m):
        return -1.0
    return math.sqrt(estimate)


@nb.njit(cache=True, inline="always")
def _rows_left_out(rows: FloatArray, previous: float) -> None:
    """Regions whose distance is not computed now: no damping, unit ramp and weights, ``previous``."""
    for r in range(rows.shape[0]):
        row = rows[r]
        row[DISTANCE] = math.nan
        row[DAMPING] = 0.0
        row[SINGULAR_RAMP] = 1.0
        row[PREVIOUS] = previous
        for i in range(WEIGHTS, row.shape[0]):
            row[i] = 1.0


@nb.njit(cache=True)
def singular_values_update_into(
    J: FloatArray,
    wx: FloatArray,
    q: FloatArray,
    dq_prev: FloatArray,
    edge: float,
    threshold: float,
    work: FloatArray,
    region_state: FloatArray,
    joint_limits: FloatArray,
    joint_state: FloatArray,
    params: FloatArray,
) -> float:
    """One update of :class:`SingularValues`: the SVD of W_x J, (22)-(23) per singular value, (24)-(29).

    Allocates nothing: the SVD (:func:`jacobi_svd_into`) works in ``work``. Region r (row r of
    ``region_state``) is the r-th largest singular value.

    Where every watched singular value is certified to be at least :data:`_CERTIFIED` times the
    edge (:func:`singular_values_above`, a fraction of the SVD's cost), every region lies outside
    its edge: no damping, unit weights, ramps at 1, which is what the SVD would give. The SVD is
    then left out; the distances are computed only when they are read
    (:func:`deferred_distances_into`; their row holds NaN meanwhile and ``params[P_DEFERRED]`` the
    task's rows), and each region's previous distance is set to the certified bound. That bound is
    below the true distance, but both are at least the edge plus the ramps' deadband, so the ramp's
    next decision (approaching when the distance falls below the previous one less the deadband) is
    the same for any distance below the edge, and outside the edge the ramp is 1 either way.

    Most updates need not factor anything for that certificate. An update that factors it keeps G
    as an anchor, with a lower bound on its smallest singular value from the factor (the square root
    of the edge's bound squared plus the inverse of ``||L^-1||_F^2``: the shift without its rounding
    margin, which covers the rounding). By Weyl's inequality a later G's smallest singular
    value is at least that bound less ``||G - G_a||_F``: where that clears the certificate's shift
    with four times its rounding margin, the factorization would succeed, and it is left out. On
    exact paths this leaves out the factorization in 60-95 % of the certified updates, each about
    0.2 µs.

    Where no region weights a joint (``w_q0s = 1``, the controller's conditioning default), the
    damping (28) is that of the smallest singular value alone: below the certificate, that one is
    computed by inverse iteration (:func:`smallest_singular_value`) and the others are deferred in
    the same way; their rows hold damping 0 meanwhile, and a read gives each its own.

    A compiled caller with buffers of its own gets the distances of a skipped update from
    :func:`deferred_distances_into`, which needs the scheme's ``(ints, floats)``; damping and weights
    need nothing more.

    Args:
        J: (k, n) task Jacobian.
        wx: (k,) task weights.
        q: (n,) joint positions.
        dq_prev: (n,) previous joint step.
        edge: sigma_0, the edge of every region.
        threshold: The component threshold t: joint i belongs to region r with membership
            ``clip(2 |v_ri| / t - 1, 0, 1)`` (0 up to t/2, 1 from t on).
        work: At least :func:`singular_values_work_size` ``(K, n)`` float64 entries, K >= k the
            most rows a task has (the layout keeps the warm start's vectors in place when k
            changes between updates).
        region_state: (min(k, n), 4 + n) written (see :mod:`robustik.schemes.equations`).
        joint_limits: (3, n) lower, upper, d0l.
        joint_state: (4, n) ramps (read and written), limit terms and w_q (written).
        params: (6,) alpha_0, w_q0s, w_q0l, delta u, directional (1.0 or 0.0), alpha_0 at a limit.

    Returns:
        alpha of (28), or NaN when J, q or dq_prev holds NaN or inf (nothing meaningful written).
    """
    if not all_finite(q) or not all_finite(dq_prev):
        return math.nan
    k, n = J.shape
    V, _, s, _, membership, G, M = _work_views(work, k, n)
    for i in range(k):  # checked before G is written: a refused update leaves the last one's G
        for j in range(n):
            if not math.isfinite(wx[i] * J[i, j]):
                return math.nan
    end = work.shape[0] - _ANCHOR
    anchor = work[end:]
    Ga = matrix_view(work[end - k * n : end], k, n)
    drift = 0.0  # ||G - G_a||_F^2
    trace = 0.0  # ||G||_F^2, the Gram matrix's trace
    for i in range(k):
        for j in range(n):
            g = wx[i] * J[i, j]
            G[i, j] = g
            trace += g * g
            d = g - Ga[i, j]
            drift += d * d
    # Region r takes the r-th largest singular value; a used column is marked with -1. A task of
    # fewer rows than the scheme's regions (a masked task) leaves the others out.
    used = min(region_state.shape[0], k, n)
    _rows_left_out(region_state[used:], math.nan)
    bound = _CERTIFIED * edge
    certified = False
    if used == min(k, n):
        # Weyl: each singular value of G is within ||G - G_a||_2 <= ||G - G_a||_F of G_a's, so the
        # anchor's bound less the drift bounds G's smallest from below. Where that clears the
        # certificate's shift with room for its rounding, the certificate would pass: it is left
        # out (the same outcome, bit for bit).
        if anchor[_A_ROWS] == k and k > 0:
            left = anchor[_A_BOUND] - math.sqrt(drift) * (1.0 + 1e-9)
            certified = left > 0.0 and left * left >= bound * bound + 4.0 * _GRAM_ROUNDING * trace
        if not certified and singular_values_above(G, bound, M):
            certified = True
            # A new anchor: the factor L of G G^T less (bound^2 + rounding margin) I bounds the
            # smallest eigenvalue from below by bound^2 + 1 / ||L^-1||_F^2 (the margin covers the
            # rounding of the product and the factorization).
            m = min(k, n)
            total = _inverse_square_sum(M, m, membership)
            if total > 0.0 and math.isfinite(total):
                for i in range(k):
                    for j in range(n):
                        Ga[i, j] = G[i, j]
                anchor[_A_BOUND] = math.sqrt(bound * bound + (1.0 - _ANCHOR_SAFETY) / total)
                anchor[_A_ROWS] = k
            else:
                anchor[_A_ROWS] = 0.0
    if certified:
        params[P_DEFERRED] = k  # G is kept for the deferred distances
        _rows_left_out(region_state[:used], bound)
    else:
        # No region weights a joint (w_q0s = 1: the controller's conditioning default), so (28)
        # needs only the largest damping of (22), that of the smallest singular value: computed
        # alone (certified inverse iteration, from the last one's vector in s; V holds the Gram
        # matrix meanwhile), the others deferred to a read as above. The ramps of (23) move no
        # weight; they start afresh should a full update follow, and so does its SVD.
        fast = used == min(k, n) and params[1] == 1.0
        d = smallest_singular_value(G, M, work[: n * n], s, membership) if fast else -1.0
        if fast:
            params[P_MEMORY] = 0.0  # (V is not the vectors of an SVD any more)
        if d >= 0.0:
            params[P_DEFERRED] = k
            _rows_left_out(region_state[:used], math.nan)
            region_state[used - 1, DAMPING] = singular_damping(d, edge, params[0])
        else:
            params[P_DEFERRED] = 0.0
            warm = params[P_MEMORY] != 0.0  # V holds an earlier update's vectors
            jacobi_svd_into(G, V, s, warm, _FLOOR * edge, _SETTLED if warm else 0.0)  # a cold start converges
            params[P_MEMORY] = 1.0
            for r in range(used):
                best = 0
                for j in range(1, n):
                    if s[j] > s[best]:
                        best = j
                for i in range(n):
                    membership[i] = min(1.0, max(0.0, 2.0 * abs(V[i, best]) / threshold - 1.0))
                singular_region_into(s[best], edge, membership, params, region_state[r])
                s[best] = -1.0
    limit_ramps_into(q, dq_prev, joint_limits, joint_state, params[5], params[2], params[3], params[6])
    return combine_into(region_state, joint_state)


@nb.njit(cache=True)
def deferred_distances_into(ints: IntArray, floats: FloatArray) -> None:
    """The distances that an update of :class:`SingularValues` left out, into ``region_state``.

    The singular values of the weighted Jacobian that update kept, by an SVD of its own (warm from the
    last such call's vectors: a read costs about one Jacobi sweep); the largest first. Nothing
    when the last update computed them (``params[P_DEFERRED]`` 0).
    """
    v = scheme_views(ints, floats)
    p = v.params
    k = int(p[P_DEFERRED])
    if k == 0:
        return
    n = ints[1]
    _, V, _, s, _, G, _ = _work_views(v.work, k, n)  # G as the update left it (worked on here)
    warm = p[P_DEFERRED_MEMORY] != 0.0
    jacobi_svd_into(G, V, s, warm, _FLOOR * p[P_EDGE], _SETTLED if warm else 0.0)
    p[P_DEFERRED_MEMORY] = 1.0
    rs = v.region_state
    used = min(rs.shape[0], k, n)
    for r in range(used):
        best = 0
        for j in range(1, n):
            if s[j] > s[best]:
                best = j
        rs[r, DISTANCE] = s[best]
        rs[r, DAMPING] = singular_damping(s[best], p[P_EDGE], p[0])  # (0 where the SVD was certified away)
        s[best] = -1.0
    p[P_DEFERRED] = 0.0


@nb.njit(cache=True)
def gram_root(J: FloatArray, work: FloatArray) -> float:
    r"""Yoshikawa's :math:`w = \sqrt{\det(J J^T)}` (k <= n), else :math:`\sqrt{\det(J^T J)}`.

    The product of the diagonal of R in a Householder QR of :math:`J^T` (of J when k > n): backward
    stable, so w is accurate to about eps ||J||^m absolutely, down to 0 at a singularity (a
    Cholesky factor of the Gram matrix would lose half the digits there). ``work`` needs
    ``k n`` entries.
    """
    k, n = J.shape
    rows = max(k, n)
    cols = min(k, n)
    for i in range(rows):
        for j in range(cols):
            work[i * cols + j] = J[j, i] if k <= n else J[i, j]
    w = 1.0
    for j in range(cols):
        norm2 = 0.0
        for i in range(j, rows):
            norm2 += work[i * cols + j] ** 2
        norm = math.sqrt(norm2)
        if norm == 0.0:
            return 0.0
        x0 = work[j * cols + j]
        alpha = -norm if x0 >= 0.0 else norm
        w *= norm
        # Reflector v = x - alpha e_1 (stored in place of the column), v^T v = 2 norm (norm + |x0|).
        work[j * cols + j] = x0 - alpha
        vv = 2.0 * norm * (norm + abs(x0))
        for c in range(j + 1, cols):
            dot = 0.0
            for i in range(j, rows):
                dot += work[i * cols + j] * work[i * cols + c]
            f = 2.0 * dot / vv
            for i in range(j, rows):
                work[i * cols + c] -= f * work[i * cols + j]
    return w


@nb.njit(cache=True)
def scheme_update_into(
    ints: IntArray,
    floats: FloatArray,
    q: FloatArray,
    J: FloatArray,
    A: FloatArray,
    tip: FloatArray,
    e: FloatArray,
    wx: FloatArray,
    dq_prev: FloatArray,
) -> float:
    """One update of the scheme in ``(ints, floats)``: its damping and joint weights; no allocation.

    Args:
        ints: The scheme's int buffer.
        floats: The scheme's float buffer (its state is read and written).
        q: (n,) joint positions.
        J: (k, n) task Jacobian at q (read by the kinds that use it).
        A: (n, 6) joint origins and axes at q (read by :data:`REGIONS`).
        tip: (3,) the tip's origin at q (read by :data:`REGIONS`).
        e: (k,) the task error (read by :data:`ERROR`).
        wx: (k,) task weights.
        dq_prev: (n,) the previous joint step.

    Returns:
        The damping of (28) (``params[P_DAMPING]``; ``params[P_CONDITIONING]`` receives it without
        the joint-limit damping), the weights in ``joint_state[JOINT_WEIGHT]``; NaN when an input
        that the kind reads is not finite (then nothing meaningful is written).
    """
    kind = ints[0]
    v = scheme_views(ints, floats)
    p = v.params
    rs = v.region_state
    if not all_finite(q) or not all_finite(dq_prev):
        return math.nan
    alpha = 0.0
    conditioning = 0.0
    if kind == REGIONS or kind == SINGULAR_VALUES:
        if kind == REGIONS:
            R = ints[2]
            geometry = matrix_view(ints[HEADER : HEADER + 4 * R], R, 4)
            alpha = paper_update_into(
                A, tip, q, dq_prev, geometry, v.table, rs, v.joint_limits, v.joint_state, p
            )
        else:
            alpha = singular_values_update_into(
                J, wx, q, dq_prev, p[P_EDGE], p[P_EXTRA], v.work, rs, v.joint_limits, v.joint_state, p
            )
        if not alpha >= 0.0:
            return math.nan
        for r in range(rs.shape[0]):
            conditioning = max(conditioning, rs[r, DAMPING])
    elif kind == CONSTANT:
        alpha = p[0]
        conditioning = alpha
    else:
        if kind == ERROR:
            s = 0.0
            for i in range(e.shape[0]):
                s += (wx[i] * e[i]) ** 2
            measure = math.sqrt(s)
            if not math.isfinite(measure):
                return math.nan
            alpha = p[0] * measure * measure
        else:
            k, n = J.shape
            for i in range(k):
                for j in range(n):
                    if not math.isfinite(J[i, j]):
                        return math.nan
            if kind == MANIPULABILITY:
                measure = gram_root(J, v.work)
                w0 = p[P_EDGE]
                alpha = 0.0 if measure >= w0 else p[0] * (1.0 - measure / w0) ** 2
            else:  # CONDITION
                W = v.work
                wq = W[:n]
                out = W[n : n + 3]
                for j in range(n):
                    wq[j] = 1.0
                ldl_measures_into(J, wx, wq, p[P_MEMORY], W[n + 3 :], out)
                zeta, d_g, d_s = out[0], out[1], out[2]
                measure = p[P_EXTRA] * zeta**4 * d_g / d_s if d_s > 0.0 else math.inf
                l0 = p[P_EDGE]
                alpha = 0.0 if measure <= l0 else p[0] * min(1.0, (1.0 - measure / l0) ** 2)
                p[P_MEMORY] = alpha
        rs[0, DISTANCE] = measure
        rs[0, DAMPING] = alpha
        conditioning = alpha
    p[P_DAMPING] = alpha
    p[P_CONDITIONING] = conditioning
    return alpha


@nb.njit(cache=True)
def limit_damping_of(ints: IntArray, floats: FloatArray) -> float:
    """The largest joint-limit damping (27) of the last update (0 for the kinds without ramps)."""
    v = scheme_views(ints, floats)
    alpha = 0.0
    for i in range(v.joint_state.shape[1]):
        alpha = max(alpha, v.joint_state[LIMIT_DAMPING, i])
    return alpha
