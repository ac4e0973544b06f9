r"""Equations (22) and (23) for any robot, with the weighted Jacobian's singular values as distances.

Beyond the paper, and the default for robots whose singularities are not known in closed form (for
instance robots loaded from URDF): every singular value :math:`\sigma_r` of :math:`W_x J` is the
distance from a singularity (the configuration where it is 0), its right singular vector
:math:`v_r` tells which joints move in the motion that degenerates, and the paper's joint-limit ramps
(24)-(27) and combination (28)-(29) are applied unchanged (the same compiled code as
:class:`~robustik.schemes.Paper`). One update is one compiled call, the SVD included (one-sided
Jacobi, :func:`jacobi_svd_into`, accurate for the small singular values that matter here). Away from
every region the SVD is left out: a Cholesky factorization of the Gram matrix less the edge squared
proves that every singular value is outside it (no damping, unit weights), for a fraction of the cost;
the distances are then computed only when read.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from robustik.errors import InvalidInput, InvalidParameter
from robustik.model import Robot
from robustik.model.kinematics import chain_single
from robustik.schemes.base import CONDITIONING_RATIO, RampedScheme, check_positive, default_task_weights
from robustik.schemes.kernel import (
    P_EDGE,
    P_EXTRA,
    SINGULAR_VALUES,
    SchemeViews,
    deferred_distances_into,
    jacobi_svd_into,
    singular_values_update_into,
    singular_values_work_size,
)
from robustik.spatial import FloatArray

# Configurations sampled (with a fixed seed) for the robot's typical singular values.
_SAMPLES = 256
_SEED = 0

__all__ = [
    "SingularValues",
    "jacobi_svd_into",
    "singular_values_update_into",
    "singular_values_work_size",
    "typical_singular_values",
]


_NO_AXES = np.empty((0, 6))
_STRUCTURAL_ZERO = 1e-9  # a typical singular value below this fraction of the largest is a structural zero


def typical_singular_values(
    robot: Robot,
    wx: FloatArray,
    frames: FloatArray | None = None,
    task_frame: Literal["base", "tool"] = "base",
) -> FloatArray:
    """The median over 256 seeded random in-limit configurations of each singular value of W_x J.

    Args:
        robot: The :class:`~robustik.model.Robot`.
        wx: (6,) task weights (a row of weight 0 is left out of the task).
        frames: The chain of another frame than the tip (:meth:`Robot.link_chain
            <robustik.model.Robot.link_chain>`), whose Jacobian is meant.
        task_frame: The rows' frame: the base's, or the controlled frame's own axes (``"tool"``:
            both parts of J turned by R^T, as the controller's ``task_frame``).

    Returns:
        (min(6, n),) medians, largest first.
    """
    rng = np.random.default_rng(_SEED)
    Q = robot.random_q(rng, _SAMPLES)
    if frames is None:
        T, J = robot.fk_jacobian(Q)
    else:
        J = np.empty((_SAMPLES, 6, robot.n))
        T = np.empty((_SAMPLES, 4, 4))
        for i in range(_SAMPLES):
            chain_single(frames, Q[i], T[i], J[i], _NO_AXES)
    if task_frame == "tool":
        Rt = np.swapaxes(T[:, :3, :3], 1, 2)
        J = np.concatenate([Rt @ J[:, :3], Rt @ J[:, 3:]], axis=1)
    elif task_frame != "base":
        raise InvalidParameter(f"task_frame must be 'base' or 'tool', got {task_frame!r}")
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
        regions: How many singular values are watched, the largest first (default ``min(k, n)``):
            fewer for a task whose weighted Jacobian is rank deficient at every configuration (a
            structural zero, such as a 5-joint arm's roll in a task of its position and roll axis),
            which no damping conditions.

    Raises:
        InvalidParameter: a parameter out of its domain.
    """

    edge: float | None = None
    edge_ratio: float = 0.05
    component_threshold: float = 0.3
    regions: int | None = None
    _kind = SINGULAR_VALUES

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
        self._set("component_threshold", t)
        count = min(k, n)
        if self.regions is not None:
            whole = isinstance(self.regions, (int, np.integer)) and not isinstance(self.regions, bool)
            if not (whole and 1 <= self.regions <= count):
                raise InvalidParameter(f"regions must be an integer in [1, {count}], got {self.regions!r}")
            count = int(self.regions)
        return tuple(f"sigma_{r + 1}" for r in range(count))

    @classmethod
    def conditioning(
        cls,
        robot: Robot,
        *,
        ratio: float = CONDITIONING_RATIO,
        task_mask: npt.ArrayLike | None = None,
        frames: FloatArray | None = None,
        task_frame: Literal["base", "tool"] = "base",
    ) -> SingularValues:
        """The controller's default for robots without built-in regions: damping for conditioning only.

        The edge is ``ratio`` times the typical largest singular value (see
        :data:`~robustik.schemes.base.CONDITIONING_RATIO` for the criterion), the damping at a
        singularity the edge squared, and no joint is held back by (23) (``weight_min_singular=1``):
        with each joint's step bounded by its speed, acceleration and limits, holding a region's
        joints back only adds lag (measured on the tuning set: ``docs/method.md``).

        Args:
            robot: The robot.
            ratio: The edge's fraction of the typical largest singular value, > 0.
            task_mask: (6,) the task's row weights (the controller's ``task_mask``): the typical
                singular value is that of the rows in the task.
            frames: The chain of the controlled frame when it is not the tip (the controller's
                ``link``; :meth:`Robot.link_chain <robustik.model.Robot.link_chain>`).
            task_frame: The frame of the mask's rows (the controller's ``task_frame``).

        The singular values that are zero at every configuration (a median over the samples below
        1e-9 of the largest's: a structural rank deficiency of the task) are not watched
        (``regions``): no damping conditions them, and watching them would damp every step.
        """
        wx = default_task_weights(robot)
        if task_mask is not None:
            wx = wx * np.asarray(task_mask, dtype=float)
        typical = typical_singular_values(robot, wx, frames, task_frame)
        edge = check_positive(ratio, "ratio") * float(typical[0])
        # The task's rank: its structural zeros (a rank deficiency at every configuration) are not
        # watched; they would damp every step.
        rank = max(1, int(np.count_nonzero(typical > _STRUCTURAL_ZERO * typical[0])))
        return cls(robot, edge=edge, damping_max=edge * edge, weight_min_singular=1.0, regions=rank)

    def _work_size(self) -> int:
        return int(singular_values_work_size(self._wx.shape[0], self.robot.n))

    def _fill(self, views: SchemeViews) -> None:
        views.params[P_EDGE] = self.edge
        views.params[P_EXTRA] = self.component_threshold

    @property
    def distances(self) -> FloatArray:
        """(R,) the watched singular values of ``W_x J`` at the last update, largest first (NaN before one).

        An update where all of them are certainly outside the edge leaves out the SVD (nothing of
        the damping or the weights depends on their values there); so does one near the edge when
        no region weights a joint (``weight_min_singular=1``: the damping is that of the smallest
        alone, computed by itself). They are then computed here, at the first read after that
        update, for the same matrix.
        """
        deferred_distances_into(self._ints, self._floats)
        return super().distances

    @property
    def region_damping(self) -> FloatArray:
        """(R,) each region's damping alpha_s of (22) at the last update (deferred ones: when read)."""
        deferred_distances_into(self._ints, self._floats)
        return super().region_damping

    @property
    def region_ramps(self) -> FloatArray:
        """(R,) each region's ratio the weights (23) were computed from at the last update.

        The direction-aware ramp u_s (:func:`~robustik.schemes.equations.singular_ramp`), or
        ``min(d_s / d_0s, 1)`` with ``directional_weights=False``; 1 before the first update, and
        1 after an update that left out the SVD with no region weighting a joint
        (``weight_min_singular=1``), where the ramps weight nothing and are not followed.
        """
        return super().region_ramps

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
        alpha = self._run(qa, dqa, J=Ja)
        if not alpha >= 0.0:
            bad = [name for name, a in (("q", qa), ("dq_prev", dqa), ("J", Ja)) if not np.all(np.isfinite(a))]
            raise InvalidInput(f"{', '.join(bad)} contains NaN or inf")
        return alpha, self._wq_view
