r"""Equations (22) and (23) for any robot, with the weighted Jacobian's singular values as distances.

Beyond the paper, and the default for robots whose singularities are not known in closed form (for
instance robots loaded from URDF): every singular value :math:`\sigma_r` of :math:`W_x J` is the
distance from a singularity (the configuration where it is 0), its right singular vector
:math:`v_r` tells which joints move in the motion that degenerates, and the paper's joint-limit ramps
(24)-(27) and combination (28)-(29) are applied unchanged (the same compiled code as
:class:`~robustik.schemes.Paper`). One update is one compiled call, the SVD included (one-sided
Jacobi, :func:`jacobi_svd_into`, accurate for the small singular values that matter here).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba as nb
import numpy as np
import numpy.typing as npt

from robustik.errors import InvalidInput, InvalidParameter
from robustik.model import Robot
from robustik.schemes.base import RampedScheme, check_positive
from robustik.schemes.equations import all_finite, combine_into, limit_ramps_into, singular_region_into
from robustik.spatial import FloatArray

__all__ = [
    "SingularValues",
    "jacobi_svd_into",
    "singular_values_update_into",
    "singular_values_work_size",
    "typical_singular_values",
]

# Configurations sampled (with a fixed seed) for the robot's typical singular values.
_SAMPLES = 256
_SEED = 0
# One-sided Jacobi: a pair of columns counts as orthogonal below this relative inner product, and
# the sweeps stop after this many (a 6 x 7 matrix needs 5 to 8).
_ORTHOGONAL = 1e-15
_MAX_SWEEPS = 40
# Relative to ||G||_F^2, the squared norm of a column that is zero to working precision (eps^2 / 100).
_NEGLIGIBLE = 1e-34


@nb.njit(cache=True, inline="always")
def jacobi_svd_into(G: FloatArray, V: FloatArray, s: FloatArray) -> int:
    """Singular values and right singular vectors of G (k, n) by one-sided Jacobi; no allocation.

    Plane rotations applied on the right make the columns of ``G V`` mutually orthogonal (Hestenes'
    method); their norms are then the singular values and V holds the right singular vectors. The
    method is accurate to a small multiple of the unit roundoff relative to each singular value, small
    ones included, which is what a distance from a singularity needs.

    Args:
        G: (k, n) matrix, overwritten by ``G V`` (columns ``sigma_j u_j``).
        V: (n, n) receives the right singular vectors as columns.
        s: (n,) receives the column norms ``sigma_j``, unsorted (n - k of them are 0 when n > k).

    Returns:
        The number of sweeps (``_MAX_SWEEPS + 1`` if it did not converge, which does not happen for
        finite input).
    """
    k, n = G.shape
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
    sweeps = 0
    while sweeps <= _MAX_SWEEPS:
        sweeps += 1
        rotated = False
        for p in range(n - 1):
            for r in range(p + 1, n):
                a = 0.0
                b = 0.0
                g = 0.0
                for i in range(k):
                    a += G[i, p] * G[i, p]
                    b += G[i, r] * G[i, r]
                    g += G[i, p] * G[i, r]
                if a <= negligible or b <= negligible or abs(g) <= _ORTHOGONAL * math.sqrt(a) * math.sqrt(b):
                    continue
                rotated = True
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
        if not rotated:
            break
    for j in range(n):
        a = 0.0
        for i in range(k):
            a += G[i, j] * G[i, j]
        s[j] = math.sqrt(a)
    return sweeps


@nb.njit(cache=True)
def singular_values_work_size(k: int, n: int) -> int:
    """Length of the ``work`` buffer of :func:`singular_values_update_into`: ``k n + n n + 2 n``."""
    return k * n + n * n + 2 * n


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

    Args:
        J: (k, n) task Jacobian.
        wx: (k,) task weights.
        q: (n,) joint positions.
        dq_prev: (n,) previous joint step.
        edge: sigma_0, the edge of every region.
        threshold: The component threshold t: joint i belongs to region r with membership
            ``clip(2 |v_ri| / t - 1, 0, 1)`` (0 up to t/2, 1 from t on).
        work: At least :func:`singular_values_work_size` ``(k, n)`` float64 entries.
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
    G = work[: k * n].reshape((k, n))
    V = work[k * n : k * n + n * n].reshape((n, n))
    s = work[k * n + n * n : k * n + n * n + n]
    membership = work[k * n + n * n + n : k * n + n * n + 2 * n]
    for i in range(k):
        for j in range(n):
            x = wx[i] * J[i, j]
            if not math.isfinite(x):
                return math.nan
            G[i, j] = x
    jacobi_svd_into(G, V, s)
    # Region r takes the r-th largest singular value; a used column is marked with -1.
    for r in range(region_state.shape[0]):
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


def typical_singular_values(robot: Robot, wx: FloatArray) -> FloatArray:
    """The median over 256 seeded random in-limit configurations of each singular value of W_x J.

    Args:
        robot: The :class:`~robustik.model.Robot`.
        wx: (6,) task weights.

    Returns:
        (min(6, n),) medians, largest first.
    """
    rng = np.random.default_rng(_SEED)
    J = robot.jacobian(robot.random_q(rng, _SAMPLES))
    s = np.linalg.svd(wx[None, :, None] * J, compute_uv=False)
    return np.asarray(np.median(s, axis=0))


@dataclass(frozen=True, eq=False)
class SingularValues(RampedScheme):
    r"""Singular-value regions (22)-(23) plus the paper's limit ramps (24)-(29), for any robot.

    Each of the R = min(k, n) singular values :math:`\sigma_r` of the weighted Jacobian
    :math:`W_x J` is a region with distance :math:`\sigma_r` and edge :math:`\sigma_0`: inside
    (:math:`\sigma_r < \sigma_0`) it damps with :math:`\alpha_0 (1 - (\sigma_r/\sigma_0)^2)` (22)
    and holds back the joints of its right singular vector :math:`v_r` by (23). Joint i's membership
    of the set is ``m = clip(2 |v_ri| / t - 1, 0, 1)``: none up to ``|v_ri| = t/2``, full from t
    on, linear in between, and its weight is ``1 - m (1 - W(sigma_r))`` (exactly (23) for m = 0 or 1).
    The soft edge keeps the weights continuous while a component crosses the threshold. Where two
    small singular values nearly coincide their vectors may rotate quickly within their plane, and
    so may the joint sets (the damping, which depends on the values only, stays continuous).

    Thresholds
        ``edge`` sigma_0 (default ``None``: ``edge_ratio`` times the median largest singular value of
        W_x J over 256 seeded random configurations, e.g. 0.05 x 2.97 = 0.15 for the Puma 560). A
        singular value below 5 % of the robot's typical largest one means a weighted condition
        number above 20 (with the weights of (30)): joint rates then exceed 20 times the weighted
        task rate along that direction, the point where damping is worth its task error. It is
        also close to ``sqrt(damping_max)`` = 0.14, below which the damping changes the solution
        noticeably.

        ``component_threshold`` t = 0.3: a unit vector spread evenly over 6 joints has components of
        0.41, the two wrist rolls of a wrist singularity 0.71 each; joints with at least 0.3 carry a
        good share (9 % or more) of the degenerate motion and are held back; joints below 0.15 (2 %
        or less) are left free.

    Attributes:
        robot: The robot.
        edge: sigma_0 > 0 (weighted-Jacobian units, dimensionless with (30)), or ``None``.
        edge_ratio: The ratio of the default edge to the typical largest singular value, > 0.
        component_threshold: t in (0, 1].
        damping_max: As for :class:`~robustik.schemes.Paper` (keyword only).
        weight_min_singular: As for :class:`~robustik.schemes.Paper` (keyword only).
        weight_min_limit: As for :class:`~robustik.schemes.Paper` (keyword only).
        limit_region: As for :class:`~robustik.schemes.Paper` (keyword only).
        ramp_step: As for :class:`~robustik.schemes.Paper` (keyword only).
        limit_damping_max: As for :class:`~robustik.schemes.Paper` (keyword only).
        directional_weights: As for :class:`~robustik.schemes.Paper` (keyword only): here the
            distance of a region is its singular value.
        task_weights: (k,) task weights (keyword only); ``None`` for (30). With k != 6 give ``edge``.

    Raises:
        InvalidParameter: a parameter out of its domain.
    """

    edge: float | None = None
    edge_ratio: float = 0.05
    component_threshold: float = 0.3
    _work: FloatArray = field(init=False, repr=False)
    _edge: float = field(init=False, repr=False)

    def _prepare_regions(self) -> tuple[str, ...]:
        k = self._wx.shape[0]
        n = self.robot.n
        if self.edge is None:
            ratio = check_positive(self.edge_ratio, "edge_ratio")
            if k != 6:
                raise InvalidParameter(f"with {k} task weights (not 6) the edge must be given")
            edge = ratio * float(typical_singular_values(self.robot, self._wx)[0])
        else:
            edge = check_positive(self.edge, "edge")
        t = float(self.component_threshold)
        if not (0.0 < t <= 1.0):
            raise InvalidParameter(f"component_threshold must be in (0, 1], got {self.component_threshold}")
        self._set("edge", edge)
        self._set("_edge", edge)
        self._set("_work", np.empty(singular_values_work_size(k, n)))
        return tuple(f"sigma_{r + 1}" for r in range(min(k, n)))

    def update(
        self,
        q: npt.ArrayLike,
        J: npt.ArrayLike,
        dx: npt.ArrayLike | None = None,
        dq_prev: npt.ArrayLike | None = None,
        *,
        error: npt.ArrayLike | None = None,
    ) -> tuple[float, FloatArray]:
        """The damping and joint weights of this step.

        Args:
            q: (n,) joint positions.
            J: (k, n) task Jacobian at q (k = len(wx)).
            dx: Not used.
            dq_prev: (n,) previous joint step; ``None`` on the first step.
            error: Not used.

        Returns:
            ``(damping, wq)`` (wq a read-only view, overwritten by the next update).

        Raises:
            InvalidInput: wrong shapes, NaN or inf.
        """
        qa = self._q(q)
        dqa = self._dq(dq_prev)
        Ja = self._J(J, check_finite=False)  # the kernel checks
        alpha = singular_values_update_into(
            Ja,
            self._wx,
            qa,
            dqa,
            self._edge,
            self.component_threshold,
            self._work,
            self._region_state,
            self._limits,
            self._joint_state,
            self._params,
        )
        if not alpha >= 0.0:
            bad = [name for name, a in (("q", qa), ("dq_prev", dqa), ("J", Ja)) if not np.all(np.isfinite(a))]
            raise InvalidInput(f"{', '.join(bad)} contains NaN or inf")
        return alpha, self._wq_view
