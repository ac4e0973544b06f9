r"""The damping schemes of the paper's section 6.2, and two baselines.

These set the damping only: their joint weights are all 1 (no dynamic weighting), and none of them
knows the joint limits. Each reports the measure that drives it in ``distances`` (one entry).

* :class:`NakamuraHanafusa`, equation (19): damping from Yoshikawa's manipulability.
* :class:`Mayorga`, equation (20): damping from a bound on the condition number of P.
* :class:`ChanLawrence`, equation (21): damping from the size of the task error.
* :class:`Constant`: a fixed damping (plain damped least squares).
* :class:`Undamped`: no damping (the pseudoinverse).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from robustik.errors import InvalidInput, InvalidParameter
from robustik.model import Robot
from robustik.schemes.base import UnitWeightScheme, check_damping, check_positive
from robustik.schemes.kernel import CONDITION, CONSTANT, ERROR, MANIPULABILITY, P_EDGE, P_EXTRA
from robustik.spatial import FloatArray
from robustik.wdls import wdls_work_size

__all__ = ["ChanLawrence", "Constant", "Mayorga", "NakamuraHanafusa", "Undamped", "manipulability"]

# Configurations sampled (with a fixed seed) for a robot's typical manipulability.
_SAMPLES = 256
_SEED = 0


def manipulability(J: npt.ArrayLike) -> float:
    r"""Yoshikawa's manipulability :math:`w = \sqrt{\det(J J^T)}`, the measure of equation (19).

    Computed as the product of the singular values of J, which equals :math:`\sqrt{\det(J J^T)}` for
    k <= n. For k > n (fewer joints than task rows) :math:`\det(J J^T)` is 0 for every configuration;
    the product is then :math:`\sqrt{\det(J^T J)}`, which vanishes only where the columns become
    dependent, and is what this function returns.

    Args:
        J: (k, n) Jacobian.

    Returns:
        w >= 0, in the units of the product of J's singular values (m^3 for a 6 x 6 geometric
        Jacobian with three position rows in metres).
    """
    Ja = np.asarray(J, dtype=float)
    if Ja.ndim != 2:
        raise InvalidInput(f"J must be a 2-D array, got shape {Ja.shape}")
    return float(np.prod(np.linalg.svd(Ja, compute_uv=False)))


def _typical_manipulability(robot: Robot) -> tuple[float, float]:
    """Medians over seeded random configurations of w and of sigma_min / sigma_max."""
    rng = np.random.default_rng(_SEED)
    J = robot.jacobian(robot.random_q(rng, _SAMPLES))
    s = np.linalg.svd(J, compute_uv=False)
    return float(np.median(np.prod(s, axis=-1))), float(np.median(s[:, -1] / s[:, 0]))


@dataclass(frozen=True, eq=False)
class NakamuraHanafusa(UnitWeightScheme):
    r"""Equation (19): damping from the manipulability (Nakamura and Hanafusa).

    .. math::

        \alpha = \alpha_0 (1 - w / w_0)^2 \text{ if } w < w_0, \text{ else } 0,
        \qquad w = \sqrt{\det(J J^T)}

    with w from the plain (unweighted) Jacobian the controller passes, as in the paper (see
    :func:`manipulability` for k > n).

    Attributes:
        robot: The robot.
        damping_max: alpha_0 >= 0, the damping at w = 0 (units of the weighted task, as for
            :class:`~robustik.schemes.Paper`; default 0.02, the same reasoning).
        manipulability_edge: w_0 > 0 in the units of w; ``None`` (default): half the median
            manipulability over 256 seeded random configurations, so that roughly the worst third of
            the workspace is damped (for the Puma 560, 0.016 m^3). The paper leaves w_0 to experiment.
        task_weights: (k,) task weights (keyword only); not used by the damping, only passed on.

    Raises:
        InvalidParameter: damping_max < 0 or w_0 <= 0.
    """

    damping_max: float = 0.02
    manipulability_edge: float | None = None
    _kind = MANIPULABILITY

    def _configure(self, params: FloatArray) -> None:
        params[0] = check_damping(self.damping_max, "damping_max")
        if self.manipulability_edge is None:
            w, ratio = _typical_manipulability(self.robot)
            if not ratio > 1e-9:
                raise InvalidParameter(
                    f"the Jacobian of {self.robot.name!r} is rank deficient in most configurations "
                    "(its manipulability is typically 0); give manipulability_edge"
                )
            w0 = 0.5 * w
        else:
            w0 = check_positive(self.manipulability_edge, "manipulability_edge")
        self._set("manipulability_edge", w0)
        params[P_EDGE] = w0

    def _measure_names(self) -> tuple[str, ...]:
        return ("manipulability",)

    def _work_size(self) -> int:
        return int(self._wx.shape[0] * self.robot.n)

    def update(
        self,
        q: npt.ArrayLike,
        J: npt.ArrayLike,
        dx: npt.ArrayLike | None = None,
        dq_prev: npt.ArrayLike | None = None,
        *,
        error: npt.ArrayLike | None = None,
    ) -> tuple[float, FloatArray]:
        """The damping of (19) and unit joint weights.

        Args:
            q: (n,) joint positions (checked, otherwise unused).
            J: (k, n) task Jacobian.
            dx: Not used.
            dq_prev: Not used.
            error: Not used.

        Returns:
            ``(damping, ones)``.

        Raises:
            InvalidInput: wrong shapes, NaN or inf.
        """
        return self._measured(self._run(self._q(q), self._zeros, J=self._J(J)))


@dataclass(frozen=True, eq=False)
class Mayorga(UnitWeightScheme):
    r"""Equation (20): damping from a bound on the condition number of P (Mayorga et al.).

    .. math::

        \alpha_{i+1} = \alpha_0 (1 - \ell / \ell_0)^2 \text{ if } \ell > \ell_0, \text{ else } 0,
        \qquad \ell = m \zeta^4 d_g / d_s

    where :math:`P = J_w J_w^T + \alpha_i I = L D L^T` (with :math:`J_w = W_x J`, unit joint weights,
    and :math:`\alpha_i` the damping this scheme returned at the previous update), :math:`\zeta =
    \|L\|_\infty`, and :math:`d_g, d_s` the largest and smallest entries of D
    (:func:`robustik.wdls.ldl_measures`). The paper computes them as by-products of the previous
    step's factorisation; here they come from the current J with the previous damping, one step
    fresher, at the cost of one extra factorisation.

    The printed formula is odd: :math:`(1 - \ell/\ell_0)^2` is 0 at :math:`\ell = \ell_0` and grows
    without bound as :math:`\ell` grows (to :math:`\alpha_0` at :math:`2\ell_0`, to 81
    :math:`\alpha_0` at :math:`10\ell_0`, and to infinity at an exact singularity, where
    :math:`d_s = 0`), so :math:`\alpha_0` would not be the upper limit the paper's nomenclature calls
    it. **This implementation clips the damping to** :math:`\alpha_0`: it follows the printed formula
    from :math:`\ell_0` to :math:`2\ell_0` and stays at :math:`\alpha_0` beyond. (The reading
    :math:`(1 - \ell_0/\ell)^2`, which tends to 1, would be the other repair; it is not used.)
    Because the damping feeds back into P, the scheme can alternate between 0 and :math:`\alpha_0`
    from one step to the next near a singularity: the damped P is well conditioned, which switches
    the damping off, which makes P ill conditioned again. That is the scheme's own behaviour.

    Attributes:
        robot: The robot.
        damping_max: alpha_0 >= 0 (default 0.02, as for :class:`~robustik.schemes.Paper`).
        condition_bound: l_0 > 0, dimensionless. Default 1e5: l overestimates the condition number
            of P (by about 100 at random configurations of the built-in 6- and 7-axis arms, whose
            median l is 1e4-2e4 at alpha = 0), so l_0 = 1e5 starts damping around a weighted
            condition number of P of 1e3, i.e. a smallest singular value about 3 % of the largest.
        bound_factor: m > 0, the paper's constant; ``None`` (default) for the number of task rows k
            (m = 6 for the 6-d task), the dimension in the condition-number bound.
        task_weights: (k,) task weights (keyword only); ``None`` for (30).

    Raises:
        InvalidParameter: a parameter out of its domain.
    """

    damping_max: float = 0.02
    condition_bound: float = 1e5
    bound_factor: float | None = None
    _kind = CONDITION

    def _configure(self, params: FloatArray) -> None:
        params[0] = check_damping(self.damping_max, "damping_max")
        params[P_EDGE] = check_positive(self.condition_bound, "condition_bound")
        m = float(self._wx.shape[0]) if self.bound_factor is None else self.bound_factor
        self._set("bound_factor", check_positive(m, "bound_factor"))
        params[P_EXTRA] = self.bound_factor

    def _measure_names(self) -> tuple[str, ...]:
        return ("condition_bound",)

    def _work_size(self) -> int:
        n = self.robot.n
        return n + 3 + int(wdls_work_size(self._wx.shape[0], n))

    def update(
        self,
        q: npt.ArrayLike,
        J: npt.ArrayLike,
        dx: npt.ArrayLike | None = None,
        dq_prev: npt.ArrayLike | None = None,
        *,
        error: npt.ArrayLike | None = None,
    ) -> tuple[float, FloatArray]:
        """The damping of (20), from P factored with the previous damping; unit joint weights.

        Args:
            q: (n,) joint positions (checked, otherwise unused).
            J: (k, n) task Jacobian.
            dx: Not used.
            dq_prev: Not used.
            error: Not used.

        Returns:
            ``(damping, ones)``.

        Raises:
            InvalidInput: wrong shapes, NaN or inf.
        """
        return self._measured(self._run(self._q(q), self._zeros, J=self._J(J)))


@dataclass(frozen=True, eq=False)
class ChanLawrence(UnitWeightScheme):
    r"""Equation (21): damping from the size of the task error (Chan and Lawrence).

    .. math::

        \alpha = \alpha_0 \, \| W_x \delta x_e \|^2

    The error is the full task error the controller passes as ``error`` (target minus current pose,
    position rows first; not the bounded step ``dx``, which for a far command is much shorter),
    *weighted* by W_x: unweighted, metres and radians would be added, and the damping would depend
    on the length unit; weighted, the error and the damping are in the units of the weighted problem
    that the solver damps. There is no upper bound: a large error (an unreachable command) gives a
    large damping, which is the scheme's answer to workspace boundaries.

    Attributes:
        robot: The robot.
        damping_gain: alpha_0 >= 0, per squared weighted error. Default 1.0: a weighted error of 0.14
            (about 4.5 cm of a 1 m arm, or 8 degrees) gives the damping 0.02 of the other schemes'
            maximum; small tracking errors give almost none.
        task_weights: (k,) task weights (keyword only); ``None`` for (30).

    Raises:
        InvalidParameter: damping_gain < 0.
    """

    damping_gain: float = 1.0
    _kind = ERROR

    def _configure(self, params: FloatArray) -> None:
        params[0] = check_damping(self.damping_gain, "damping_gain")

    def _measure_names(self) -> tuple[str, ...]:
        return ("weighted_error",)

    def update(
        self,
        q: npt.ArrayLike,
        J: npt.ArrayLike | None,
        dx: npt.ArrayLike,
        dq_prev: npt.ArrayLike | None = None,
        *,
        error: npt.ArrayLike | None = None,
    ) -> tuple[float, FloatArray]:
        """The damping of (21) and unit joint weights.

        Args:
            q: (n,) joint positions (checked, otherwise unused).
            J: Not used.
            dx: (k,) the bounded task step; the error when ``error`` is not given.
            dq_prev: Not used.
            error: (k,) the task error, target minus current.

        Returns:
            ``(damping, ones)``.

        Raises:
            InvalidInput: an error of the wrong shape, NaN or inf.
        """
        qa = self._q(q)
        wx = self._wx
        name, value = ("dx", dx) if error is None else ("error", error)
        try:
            ea = np.ascontiguousarray(value, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InvalidInput(f"{name} must be numeric, got {type(value).__name__}: {exc}") from None
        if ea.shape != wx.shape:
            raise InvalidInput(f"{name} must have shape {wx.shape}, got {ea.shape}")
        alpha = self._run(qa, self._zeros, e=ea)
        if not alpha >= 0.0:
            raise InvalidInput(f"{name} contains NaN or inf")
        return alpha, self._ones


@dataclass(frozen=True, eq=False)
class Constant(UnitWeightScheme):
    """A fixed damping and unit joint weights: plain damped least squares.

    Attributes:
        robot: The robot.
        damping: alpha >= 0 in the units of the weighted task. Default 0.01: a common choice for
            ``lambda^2`` with a dimensionless task; exact solutions are lost everywhere.
        task_weights: (k,) task weights (keyword only); ``None`` for (30).

    Raises:
        InvalidParameter: damping < 0.
    """

    damping: float = 0.01
    _kind = CONSTANT

    def _configure(self, params: FloatArray) -> None:
        params[0] = check_damping(self.damping, "damping")

    def update(
        self,
        q: npt.ArrayLike,
        J: npt.ArrayLike | None = None,
        dx: npt.ArrayLike | None = None,
        dq_prev: npt.ArrayLike | None = None,
        *,
        error: npt.ArrayLike | None = None,
    ) -> tuple[float, FloatArray]:
        """``(damping, ones)``; q is checked, the rest unused."""
        alpha = self._run(self._q(q), self._zeros)
        return alpha, self._ones


@dataclass(frozen=True, eq=False)
class Undamped(UnitWeightScheme):
    """No damping and unit joint weights: the (weighted) pseudoinverse, exact everywhere it exists.

    At an exact singularity (or with fewer joints than task rows) P = J_w J_w^T is singular; the
    solver (:func:`robustik.wdls.wdls`) then raises the damping to its floor, 1e-12 times
    ``max(1, max P_ii)``, and returns that finite solution. Along the lost direction it is of the
    order of the weighted task step divided by ``2 sqrt(floor)``, i.e. up to 5e5 times it: the joint
    rates blow up, which is the behaviour that the other schemes exist to avoid. Near (not at) a
    singularity the rates grow as 1 / sigma_min without any bound.

    Attributes:
        robot: The robot.
        task_weights: (k,) task weights (keyword only); ``None`` for (30).
    """

    _kind = CONSTANT

    def _configure(self, params: FloatArray) -> None:
        params[0] = 0.0

    def update(
        self,
        q: npt.ArrayLike,
        J: npt.ArrayLike | None = None,
        dx: npt.ArrayLike | None = None,
        dq_prev: npt.ArrayLike | None = None,
        *,
        error: npt.ArrayLike | None = None,
    ) -> tuple[float, FloatArray]:
        """``(0.0, ones)``; q is checked, the rest unused."""
        alpha = self._run(self._q(q), self._zeros)
        return alpha, self._ones
