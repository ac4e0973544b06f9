r"""The paper's scheme, equations (22)-(29): geometric singularity regions and joint-limit ramps.

Two defaults go beyond the paper's literal text, each a field that restores the text: the weights
of (23) are direction-aware (``directional_weights``, see :mod:`robustik.schemes.equations`), and
the damping at a joint limit (27) has its own alpha_0 (``limit_damping_max``), derived from the
robot.

One update walks the chain for each joint's origin and axis, then
:func:`~robustik.schemes.kernel.paper_update_into` evaluates every region's distance from them,
applies (22) and (23) per region, advances the limit ramps (24)-(27) and combines everything by
(28) and (29), writing into the scheme's own buffers (:mod:`robustik.schemes.kernel`). The
controller's compiled step, which has the joint axes from its own walk of the chain, makes the same
call on ``scheme.kernel``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from robustik.errors import InvalidInput, InvalidParameter
from robustik.model import Robot
from robustik.model.kinematics import chain_single
from robustik.schemes.base import CONDITIONING_RATIO, RampedScheme, check_positive, default_task_weights
from robustik.schemes.equations import DISTANCE
from robustik.schemes.kernel import HEADER, REGIONS, SchemeViews, paper_update_into
from robustik.schemes.regions import SingularityRegion, call_distance, encode_regions
from robustik.spatial import FloatArray

__all__ = ["Paper", "conditioning_edges", "paper_update_into"]

# Configurations sampled (seeded) to relate a region's distance to the smallest singular value.
_EDGE_SAMPLES = 1024
_EDGE_SEED = 0


def conditioning_edges(
    robot: Robot, regions: Sequence[SingularityRegion], sigma0: float
) -> tuple[SingularityRegion, ...]:
    """The regions with each edge where the weighted Jacobian's smallest singular value reaches sigma0.

    Near a singularity the smallest singular value of ``W_x J`` grows about linearly with the
    region's distance. Over 1024 seeded configurations within the limits, those inside a region (by
    its given edge) and nearer to it than to any other (relative to the edges) give the median of
    ``sigma_min / d``; the new edge is ``sigma0`` over that median. A region with no such sample
    keeps its edge.

    Args:
        robot: The robot.
        regions: Its regions (compiled distances or callables).
        sigma0: The singular value at which damping is to start (weighted units, > 0).

    Returns:
        The regions, narrowed (or widened) to the conditioning edges.
    """
    from robustik.schemes.regions import region_distances

    rng = np.random.default_rng(_EDGE_SEED)
    Q = robot.random_q(rng, _EDGE_SAMPLES)
    wx = default_task_weights(robot)
    sigma = np.linalg.svd(wx[None, :, None] * robot.jacobian(Q), compute_uv=False)[:, -1]
    edges = np.array([r.edge for r in regions])
    d = np.array([region_distances(robot, regions, q) for q in Q])
    nearest = np.argmin(d / edges, axis=1)
    out = []
    for j, region in enumerate(regions):
        mine = (d[:, j] < edges[j]) & (nearest == j) & (d[:, j] > 0)
        edge = region.edge
        if np.any(mine):
            edge = sigma0 / float(np.median(sigma[mine] / d[mine, j]))
        out.append(SingularityRegion(region.name, region.distance, edge, region.joints))
    return tuple(out)


@dataclass(frozen=True, eq=False)
class Paper(RampedScheme):
    r"""The paper's scheme (section 6.3, equations (22)-(29)) for a robot with known singularities.

    For each singularity region j with distance :math:`d_{s_j}` and edge :math:`d_{0s_j}`:

    .. math::

        \alpha_{s_j} = \alpha_0 \left(1 - (d_{s_j}/d_{0s_j})^2\right), \quad
        w_{qs_{ij}} = w_{q0s} + (1 - w_{q0s})\, d_{s_j}/d_{0s_j} \ (i \in J_j)
        \quad \text{inside } (d_{s_j} < d_{0s_j}); \quad 0 \text{ and } 1 \text{ outside} \quad (22, 23)

    (by default the weights use the direction-aware ramp :math:`u_{s_j} \ge d_{s_j}/d_{0s_j}` in
    place of :math:`d_{s_j}/d_{0s_j}`: see ``directional_weights``)

    and for each joint i a ramp :math:`u_i` (1 at the start) driven by the distance to the limit the
    joint moved towards in the previous step (judged by the sign of ``dq_prev``):

    .. math::

        d_{l_i} = \text{hilim}_i - q_i \ (\delta q_{i,\text{old}} \ge 0), \ q_i - \text{lolim}_i
        \ \text{(else)}; \quad
        u_i \leftarrow \max(u_i - \delta u, d_{l_i}/d_{0l}) \text{ inside, }
        \min(u_i + \delta u, 1) \text{ outside} \quad (24, 25)

    .. math::

        w_{ql_i} = w_{q0l} + (1 - w_{q0l}) u_i, \quad \alpha_{l_i} = \alpha_{0l} (1 - u_i^2)
        \quad (26, 27); \qquad
        \alpha = \max(\alpha_s, \alpha_l), \quad w_{q_i} = \min_j(w_{qs_{ij}}, w_{ql_i}) \quad (28, 29)

    with :math:`\alpha_{0l}` = ``limit_damping_max`` (the paper's :math:`\alpha_0`).

    Away from every region and limit the damping is exactly 0 and every weight exactly 1, so the
    solver returns the exact solution. A continuous joint (infinite limits) has no ramp. A joint
    beyond the limit it moves towards counts as at it. Note that (25), applied as printed, lets u
    jump *up* to ``d_l / d0l`` when a joint that had ramped down turns towards a limit that is
    farther than where its ramp stands.

    Distances that are geometric primitives are computed inside the one compiled call; a region
    whose distance is a Python callable is evaluated in Python just before it (the slow path: one
    Python call per such region and step, and :attr:`compiled_only` is then False, so a fused
    compiled controller step falls back to calling :meth:`update`).

    Attributes:
        robot: The robot.
        regions: The singularity regions; ``None`` (the default) takes the built-in regions of a
            built-in robot (:func:`robustik.robots.singularities.builtin_regions`); ``()`` for joint
            limits only.
        damping_max: alpha_0, the damping at a singularity, in the units of the weighted task (a
            squared singular value of W_x J W_q; dimensionless with the weights of (30)). Default
            0.02: the damped solution amplifies a weighted task step by at most
            ``1 / (2 sqrt(alpha_0))`` = 3.5 along a lost direction, while ``sqrt(alpha_0)`` = 0.14 is
            below the typical smallest weighted singular value of a 6-axis arm (0.2-0.3), so the
            damping is felt only near singularities. The paper found "a small value sufficient". A
            larger value damps every joint near every singularity (figures:
            ``docs/benchmarks/recorded.md``).
        limit_damping_max: alpha_0 of (27), the damping at a joint limit (keyword only). The paper
            uses alpha_0 for both; here it is a field of its own, because a joint's limit weight
            acts through the penalty ``alpha / w^2`` that (16) puts on the joint, and with 0.02 that
            penalty only exceeds the task's stiffness against holding the joint back in the last
            degree of the 10-degree region, and a joint reaches its limit nearly at full speed.
            Default ``None``: ``max(damping_max, c^2 / 3)`` with ``c^2`` the median squared
            stiffness (:func:`~robustik.schemes.base.typical_joint_stiffness`): halfway into the
            limit region (u = 1/2, w = 1/2, ``alpha / w^2`` = 3 ``alpha_0``) a typical joint then
            runs at half its exact rate, so it slows down over the whole region. For a redundant
            arm, whose other joints can take over any joint's motion, it is ``damping_max``.
            (Figures: ``docs/benchmarks/recorded.md``.)
        directional_weights: Beyond the paper (keyword only; default True): the weights of (23)
            use a direction-aware ramp u_s in place of ``d_s / d_0s``, the analogue of the paper's
            own rule (24)-(25) for the limits: u_s follows ``d_s / d_0s`` down while the distance
            decreases, and rises by ``ramp_step`` per update back to 1 while it does not (the arm
            recedes or stands still), never below ``d_s / d_0s``; the damping (22) is unchanged.
            With the weights of (23) set from the distance alone, an arm that has converged onto a
            singularity (an unreachable command held at the workspace boundary) keeps its joint
            set held back when the command comes back within reach, and stays there (figures:
            ``docs/benchmarks/recorded.md``). False: (23) as printed.
        weight_min_singular: w_q0s in (0, 1], the weight of a joint of a singularity's set at the
            singularity. Default 0.1: its rate is held back tenfold but the joint stays usable (the
            paper only wants to "control the rate" there).
        weight_min_limit: w_q0l in (0, 1], the weight of a joint at its limit. Default 0.01: small
            enough to take the joint out of the solution, not zero so that the joint can leave the
            limit when the exact solution points away (the paper's "no sticking").
        limit_region: d_0l > 0, the width of the limit region, [rad] for revolute joints and [m] for
            prismatic ones: one value for all joints or one per joint (give one per joint for a
            robot with prismatic joints). Default 10 degrees: wide enough for a smooth transition
            (the paper: small edges make the manipulator "jerk").
        ramp_step: delta u in (0, 1], the change of a ramp per update. Default 0.05: a ramp goes
            from 1 to 0 in 20 updates (67 ms at 300 Hz, 20 ms at 1 kHz), so a joint that turns back
            from its limit is free again after at most 20 updates.
        ramp_rise: Beyond the paper (keyword only; default 0.5): a limit ramp rises by
            ``ramp_rise * ramp_step`` per update while the joint moves away from its limit, and
            falls by ``ramp_step`` while it moves towards it; the paper's (25) uses ``ramp_step``
            for both (``ramp_rise=1``). With equal steps a joint next to its limit whose solution
            points towards and away from it on alternate cycles keeps its ramp, weight and the
            limit damping (27) swinging every cycle, and the swing of the damping, which acts on
            the whole arm, rocks it (figures: ``docs/benchmarks/recorded.md``). With a slower rise
            such a ramp drifts down and settles the joint on the damped side; a joint that really
            turns back is free after 40 updates instead of 20 (0.13 s at 300 Hz).
        task_weights: (k,) task weights (keyword only); ``None`` for equation (30).

    Raises:
        InvalidParameter: a parameter out of its domain, a region's joint index out of range, or
            ``regions=None`` for a robot without built-in regions.
    """

    regions: Sequence[SingularityRegion] | None = None
    _encoded: tuple[npt.NDArray[np.int64], FloatArray] = field(init=False, repr=False)
    _callables: tuple[tuple[int, SingularityRegion], ...] = field(init=False, repr=False)
    _T: FloatArray = field(init=False, repr=False)
    _A: FloatArray = field(init=False, repr=False)
    _frames: FloatArray = field(init=False, repr=False)
    _kind = REGIONS

    def _prepare_regions(self) -> tuple[str, ...]:
        regions = self.regions
        if regions is None:
            from robustik.robots.singularities import builtin_regions

            regions = builtin_regions(self.robot)
        regions = tuple(regions)
        for region in regions:
            if not isinstance(region, SingularityRegion):
                raise InvalidParameter(
                    f"regions must be SingularityRegion objects, got {type(region).__name__}"
                )
        names = [r.name for r in regions]
        if len(set(names)) != len(names):
            raise InvalidParameter(f"region names must be unique, got {names}")
        self._set("_encoded", encode_regions(regions, self.robot.n))
        self._set("regions", regions)
        self._set("_callables", tuple((r, reg) for r, reg in enumerate(regions) if not reg.compiled))
        self._set("_T", np.empty((4, 4)))
        self._set("_A", np.empty((self.robot.n, 6)))
        self._set("_frames", self.robot._frames)
        return tuple(names)

    @classmethod
    def conditioning(
        cls,
        robot: Robot,
        regions: Sequence[SingularityRegion] | None = None,
        *,
        ratio: float = CONDITIONING_RATIO,
    ) -> Paper:
        """The controller's default for a robot with singularity regions: damping for conditioning only.

        Each region's edge becomes the distance at which the weighted Jacobian's smallest singular
        value typically reaches sigma_0 = ``ratio`` times the typical largest one
        (:func:`conditioning_edges`; the criterion is :data:`~robustik.schemes.base.CONDITIONING_RATIO`):
        for the Puma 560 the wrist's 10 degrees become 1.5 degrees, the elbow's 0.112 m 12 mm. The
        damping at a singularity is sigma_0 squared, and no joint is held back by (23)
        (``weight_min_singular=1``), as for :meth:`SingularValues.conditioning
        <robustik.schemes.SingularValues.conditioning>`.

        Args:
            robot: The robot.
            regions: Its regions; ``None`` for the built-in ones.
            ratio: sigma_0's fraction of the typical largest singular value, > 0.
        """
        from robustik.schemes.singular_values import typical_singular_values

        if regions is None:
            from robustik.robots.singularities import builtin_regions

            regions = builtin_regions(robot)
        sigma0 = check_positive(ratio, "ratio") * float(
            typical_singular_values(robot, default_task_weights(robot))[0]
        )
        narrowed = conditioning_edges(robot, regions, sigma0)
        return cls(robot, narrowed, damping_max=sigma0 * sigma0, weight_min_singular=1.0)

    def _fill(self, views: SchemeViews) -> None:
        geometry, table = self._encoded
        self._ints[HEADER:] = geometry.reshape(-1)
        views.table[:] = table

    @property
    def callables(self) -> tuple[tuple[int, SingularityRegion], ...]:
        """The regions whose distance is a Python callable, with their row: ``(r, region)``.

        A compiled caller of the update stores ``region.distance(q)`` in ``region_state[r, 0]``
        before each call (see :func:`robustik.schemes.regions.call_distance`).
        """
        return self._callables

    def set_callable_distances(self, q: FloatArray) -> None:
        """Evaluate the Python-callable regions at ``q`` into the state (before a compiled update)."""
        rs = self._views.region_state
        for r, region in self._callables:
            rs[r, DISTANCE] = call_distance(region, q)

    def update(
        self,
        q: npt.ArrayLike,
        J: npt.ArrayLike | None = None,
        dx: npt.ArrayLike | None = None,
        dq_prev: npt.ArrayLike | None = None,
        *,
        error: npt.ArrayLike | None = None,
    ) -> tuple[float, FloatArray]:
        """The damping and joint weights of this step, equations (22)-(29).

        Args:
            q: (n,) joint positions [rad or m].
            J: Not used: the distances come from the geometry at ``q`` (accepted for the common
                shape of schemes, not checked).
            dx: Not used (as ``J``).
            dq_prev: (n,) the previous step's joint step, whose signs pick the limit of (24);
                ``None`` on the first step (zeros: every joint counts as moving up).
            error: Not used.

        Returns:
            ``(damping, wq)``: alpha and the (n,) joint weights (a read-only view, overwritten by the
            next update).

        Raises:
            InvalidInput: q or dq_prev of the wrong shape or with NaN or inf, or a callable distance
                that returns a value that is not finite and >= 0.
        """
        qa = self._q(q)
        dqa = self._dq(dq_prev)
        self.set_callable_distances(qa)
        T, A = self._T, self._A
        alpha = float("nan")
        if not chain_single(self._frames, qa, T, T[:, :0], A):  # a (4, 0) J: no Jacobian
            alpha = self._run(qa, dqa, A=A, tip=T[:3, 3])
        if not alpha >= 0.0:
            what = "q" if not np.all(np.isfinite(qa)) else "dq_prev"
            raise InvalidInput(f"{what} contains NaN or inf")
        return alpha, self._wq_view
