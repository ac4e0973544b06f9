r"""What every scheme looks like, the task weights of equation (30), and the shared plumbing.

A scheme sets the damping :math:`\alpha` and the joint weights :math:`w_q` of each control step; the
controller calls ``scheme.update(q, J, dx, dq_prev, error=e)`` once per step and passes the result, with the
scheme's task weights ``wx``, to :func:`robustik.wdls.wdls`. Joint weights follow the paper: 1 is a
free joint, a small weight holds the joint back.

Every scheme keeps its parameters and state in two flat buffers (``scheme.kernel``, laid out as
:mod:`robustik.schemes.kernel` describes), and its ``update`` is one call of the compiled
:func:`~robustik.schemes.kernel.scheme_update_into`, the same call the controller's compiled step
makes: one implementation of each scheme.

Returned arrays (``wq`` and the diagnostics) are read-only views of buffers that the scheme owns and
overwrites at the next ``update``: no allocation per step. Copy them to keep them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from robustik.errors import InvalidInput, InvalidParameter
from robustik.model import Robot
from robustik.schemes.equations import (
    DAMPING,
    DISTANCE,
    JOINT_WEIGHT,
    LIMIT_DAMPING,
    LIMIT_WEIGHT,
    PREVIOUS,
    RAMP,
    SINGULAR_RAMP,
    WEIGHTS,
)
from robustik.schemes.kernel import (
    HEADER,
    P_CONDITIONING,
    P_DAMPING,
    P_DEFERRED,
    P_DEFERRED_MEMORY,
    P_MEMORY,
    PARAMS,
    SchemeViews,
    allocate,
    scheme_update_into,
)
from robustik.spatial import FloatArray

__all__ = ["CONDITIONING_RATIO", "Scheme", "default_task_weights"]

_F64 = np.dtype(np.float64)


@runtime_checkable
class Scheme(Protocol):
    """The shape shared by all schemes: ``reset``, ``update`` and read-only diagnostics.

    The diagnostics (what a controller records each step) are views that the next ``update``
    overwrites.
    """

    @property
    def robot(self) -> Robot:
        """The robot the scheme is built for."""
        ...

    @property
    def wx(self) -> FloatArray:
        """(k,) task weights, the diagonal of W_x (equation (30) by default)."""
        ...

    @property
    def region_names(self) -> tuple[str, ...]:
        """Names of the regions (or measures) in ``distances`` and ``region_damping``, one per entry."""
        ...

    @property
    def distances(self) -> FloatArray:
        """(R,) each region's distance at the last update (a classic scheme's measure: w, l, error)."""
        ...

    @property
    def region_damping(self) -> FloatArray:
        """(R,) damping of each region at the last update."""
        ...

    @property
    def ramps(self) -> FloatArray:
        """(n,) each joint's limit ramp u (ones for a scheme without ramps)."""
        ...

    @property
    def damping(self) -> float:
        """The damping alpha of the last update."""
        ...

    @property
    def joint_weights(self) -> FloatArray:
        """(n,) the joint weights w_q of the last update."""
        ...

    def reset(self, q: npt.ArrayLike | None = None) -> None:
        """Forget the state of previous steps (ramps back to 1, remembered damping to 0)."""
        ...

    def update(
        self,
        q: npt.ArrayLike,
        J: npt.ArrayLike,
        dx: npt.ArrayLike,
        dq_prev: npt.ArrayLike | None = None,
        *,
        error: npt.ArrayLike | None = None,
    ) -> tuple[float, FloatArray]:
        """The damping and joint weights of this step.

        Args:
            q: (n,) joint positions [rad or m].
            J: (k, n) task Jacobian at q (rows [linear; angular] for the 6-d task).
            dx: (k,) the task-space step the solver will be given (bounded by the controller).
            dq_prev: (n,) the previous step's joint step; ``None`` on the first step (read as zeros).
            error: (k,) the full task error, target minus current (the controller passes it; it
                may be much larger than ``dx``, e.g. for a far or unreachable command); ``None``:
                ``dx`` is the error.

        Returns:
            ``(damping, wq)``: alpha >= 0 and the (n,) joint weights in (0, 1] (a read-only view,
            overwritten by the next update).
        """
        ...


CONDITIONING_RATIO = 0.005
"""The damping of the controller's default schemes starts where the weighted Jacobian's smallest
singular value falls below this fraction of the robot's typical largest one: a condition number
above 200. Below it the undamped step amplifies a task step by more than 1 / sigma_0 along the lost
direction; the damping ``sigma_0^2`` at the singularity keeps that gain below ``1 / (2 sigma_0)``
everywhere. Tuned on the tuning set of the tracking evaluation (``benchmarks/arms.py``; the figures
are in ``docs/method.md``)."""


_TINY_REACH = 1e-9  # [m]


def default_task_weights(robot: Robot) -> FloatArray:
    """Equation (30): ``wx = (NORM, NORM, NORM, 1, 1, 1)``, NORM = pi / reach [1/m].

    A position error of one reach then weighs as much as a rotation error of pi: the weighted task
    is dimensionless. A chain that reaches less than a nanometre (its tip on its axes) weighs its
    position rows 1 [1/m] (pi / reach would overflow, or its square, for a subnormal reach).
    """
    norm = math.pi / robot.reach if robot.reach > _TINY_REACH else 1.0
    return np.array([norm, norm, norm, 1.0, 1.0, 1.0])


# Configurations sampled (with a fixed seed) for a robot's typical joint stiffness.
_STIFFNESS_SAMPLES = 256
_STIFFNESS_SEED = 0


def typical_joint_stiffness(robot: Robot, wx: FloatArray) -> float:
    r"""The median over joints and 256 seeded random configurations of :math:`c_{\perp}^2`.

    :math:`c_{\perp,i}` is the length of the part of joint i's weighted column of :math:`W_x J` that
    the other joints cannot produce (its distance from their span): :math:`c_{\perp,i}^2 =
    1 / (H^{-1})_{ii}` with :math:`H = J^T W_x^2 J`. It is the task's stiffness against holding joint
    i back: with joint i penalised by p (the term ``alpha / w_i^2`` of the cost (16)) and the others
    free, the damped solution moves joint i at about ``c^2 / (c^2 + p)`` of its exact rate.

    Args:
        robot: The robot.
        wx: (6,) task weights.

    Returns:
        The median, dimensionless with the weights of (30); 0 for a redundant robot (n > 6: the other
        joints can take over any joint's motion) and where the configurations are singular.
    """
    n = robot.n
    if n > wx.shape[0]:
        return 0.0
    Q = robot.random_q(np.random.default_rng(_STIFFNESS_SEED), _STIFFNESS_SAMPLES)
    G = wx[None, :, None] * robot.jacobian(Q)
    _, s, Vt = np.linalg.svd(G, full_matrices=False)
    tiny = s <= 1e-12 * np.maximum(s[:, :1], 1e-300)
    with np.errstate(divide="ignore"):
        inv_s2 = np.where(tiny, np.inf, 1.0 / np.where(tiny, 1.0, s) ** 2)
        h_inv = np.einsum("bkj,bk->bj", Vt * Vt, inv_s2)  # diag of H^-1 (inf where singular)
        c2 = np.where(np.isfinite(h_inv) & (h_inv > 0), 1.0 / h_inv, 0.0)
    return float(np.median(c2))


def _readonly(a: FloatArray) -> FloatArray:
    view: FloatArray = a.view()
    view.setflags(write=False)
    return view


def check_fraction(value: float, what: str) -> float:
    """A weight in (0, 1]."""
    v = float(value)
    if not (0.0 < v <= 1.0):
        raise InvalidParameter(f"{what} must be in (0, 1], got {value}")
    return v


def check_positive(value: float, what: str) -> float:
    """A finite value > 0."""
    v = float(value)
    if not (v > 0.0 and math.isfinite(v)):
        raise InvalidParameter(f"{what} must be finite and > 0, got {value}")
    return v


def check_damping(value: float, what: str) -> float:
    """A finite damping >= 0."""
    v = float(value)
    if not (v >= 0.0 and math.isfinite(v)):
        raise InvalidParameter(f"{what} must be finite and >= 0, got {value}")
    return v


@dataclass(frozen=True, eq=False)
class SchemeBase:
    """Fields and plumbing shared by every scheme (not a scheme itself).

    Attributes:
        robot: The robot.
        task_weights: (k,) task weights (keyword only); ``None`` for equation (30).
    """

    robot: Robot
    task_weights: npt.ArrayLike | None = field(default=None, kw_only=True, repr=False)
    _wx: FloatArray = field(init=False, repr=False)
    _wx_view: FloatArray = field(init=False, repr=False)
    _zeros: FloatArray = field(init=False, repr=False)
    _no_J: FloatArray = field(init=False, repr=False)
    _no_A: FloatArray = field(init=False, repr=False)
    _no_e: FloatArray = field(init=False, repr=False)
    _no_tip: FloatArray = field(init=False, repr=False)
    _ints: npt.NDArray[np.int64] = field(init=False, repr=False)
    _floats: FloatArray = field(init=False, repr=False)
    _views: SchemeViews = field(init=False, repr=False)
    _kind: ClassVar[int]

    def __post_init__(self) -> None:
        if not isinstance(self.robot, Robot):
            raise InvalidParameter(f"a scheme needs a Robot, got {type(self.robot).__name__}")
        if self.task_weights is None:
            wx = default_task_weights(self.robot)
        else:
            wx = np.array(self.task_weights, dtype=float)
            if wx.ndim != 1 or wx.size == 0 or not np.all(np.isfinite(wx)) or not np.all(wx > 0):
                raise InvalidParameter(f"task_weights must be a 1-D array of finite values > 0, got {wx}")
        n = self.robot.n
        self._set("_wx", wx)
        self._set("_wx_view", _readonly(wx))
        self._set("_zeros", np.zeros(n))
        self._set("_no_J", np.zeros((wx.shape[0], n)))
        self._set("_no_A", np.zeros((n, 6)))
        self._set("_no_e", np.zeros(wx.shape[0]))
        self._set("_no_tip", np.zeros(3))

    def _set(self, name: str, value: object) -> None:
        object.__setattr__(self, name, value)

    def _allocate(self, regions: int, work: int) -> SchemeViews:
        """Allocate the scheme's buffers (see :mod:`robustik.schemes.kernel`); their named views."""
        n = self.robot.n
        ints, floats = allocate(self._kind, n, self._wx.shape[0], regions, work)
        o = PARAMS
        parts = []
        for size, shape in (
            (3 * n, (3, n)),
            (4 * n, (4, n)),
            (regions * (1 + n), (regions, 1 + n)),
            (regions * (4 + n), (regions, 4 + n)),
        ):
            parts.append(floats[o : o + size].reshape(shape))
            o += size
        views = SchemeViews(floats[:PARAMS], parts[0], parts[1], parts[2], parts[3], floats[o : o + work])
        views.joint_state[:] = 1.0
        views.joint_state[LIMIT_DAMPING] = 0.0
        self._set("_ints", ints)
        self._set("_floats", floats)
        self._set("_views", views)
        return views

    @property
    def kernel(self) -> tuple[npt.NDArray[np.int64], FloatArray]:
        """``(ints, floats)``: the buffers a compiled caller passes to ``scheme_update_into``."""
        return self._ints, self._floats

    @property
    def geometry(self) -> npt.NDArray[np.int64]:
        """(R, 4) the encoded regions (rows of zeros for a scheme without geometric regions)."""
        R = int(self._ints[2])
        return self._ints[HEADER : HEADER + 4 * R].reshape((R, 4))

    @property
    def wx(self) -> FloatArray:
        """(k,) task weights, the diagonal of W_x (read-only)."""
        return self._wx_view

    @property
    def damping(self) -> float:
        """The damping alpha of the last update."""
        return float(self._views.params[P_DAMPING])

    @property
    def conditioning_damping(self) -> float:
        """The damping of the last update without the joint-limit damping (27) of the ramps."""
        return float(self._views.params[P_CONDITIONING])

    def _run(
        self,
        q: FloatArray,
        dq: FloatArray,
        J: FloatArray | None = None,
        A: FloatArray | None = None,
        tip: FloatArray | None = None,
        e: FloatArray | None = None,
    ) -> float:
        """One compiled update; the damping (NaN when an input it reads is not finite)."""
        return float(
            scheme_update_into(
                self._ints,
                self._floats,
                q,
                self._no_J if J is None else J,
                self._no_A if A is None else A,
                self._no_tip if tip is None else tip,
                self._no_e if e is None else e,
                self._wx,
                dq,
            )
        )

    def _q(self, q: npt.ArrayLike) -> FloatArray:
        n = self.robot.n
        if type(q) is np.ndarray and q.dtype is _F64 and q.shape == (n,):
            return q
        try:
            qa = np.asarray(q, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InvalidInput(f"q must be numeric, got {type(q).__name__}: {exc}") from None
        if qa.shape != (n,):
            raise InvalidInput(f"q must have shape ({n},) for {self.robot.name}, got {qa.shape}")
        return np.ascontiguousarray(qa)

    def _dq(self, dq_prev: npt.ArrayLike | None) -> FloatArray:
        if dq_prev is None:
            return self._zeros
        n = self.robot.n
        if type(dq_prev) is np.ndarray and dq_prev.dtype is _F64 and dq_prev.shape == (n,):
            return dq_prev
        try:
            da = np.asarray(dq_prev, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InvalidInput(f"dq_prev must be numeric, got {type(dq_prev).__name__}: {exc}") from None
        if da.shape != (n,):
            raise InvalidInput(f"dq_prev must have shape ({n},), got {da.shape}")
        return np.ascontiguousarray(da)

    def _J(self, J: npt.ArrayLike, check_finite: bool = True) -> FloatArray:
        if type(J) is np.ndarray and J.dtype is _F64 and J.ndim == 2:
            Ja = J
        else:
            try:
                Ja = np.asarray(J, dtype=np.float64)
            except (TypeError, ValueError) as exc:
                raise InvalidInput(f"J must be numeric, got {type(J).__name__}: {exc}") from None
        k = self._wx.shape[0]
        if Ja.shape != (k, self.robot.n):
            raise InvalidInput(
                f"J must have shape ({k}, {self.robot.n}) (task weights x joints), got {Ja.shape}"
            )
        if check_finite and not np.all(np.isfinite(Ja)):
            raise InvalidInput("J contains NaN or inf")
        return np.ascontiguousarray(Ja)


@dataclass(frozen=True, eq=False)
class UnitWeightScheme(SchemeBase):
    """Plumbing of the schemes that only set the damping (unit joint weights, no ramps).

    A scheme with a measure reports it in ``distances`` (one entry) and its damping in
    ``region_damping``.
    """

    _ones: FloatArray = field(init=False, repr=False)
    _measures_view: FloatArray = field(init=False, repr=False)
    _measure_damping_view: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        views = self._allocate(len(self._measure_names()), self._work_size())
        self._set("_ones", _readonly(views.joint_state[JOINT_WEIGHT]))
        self._set("_measures_view", _readonly(views.region_state[:, DISTANCE]))
        self._set("_measure_damping_view", _readonly(views.region_state[:, DAMPING]))
        self._configure(views.params)
        self.reset()

    def _measure_names(self) -> tuple[str, ...]:
        return ()

    def _work_size(self) -> int:
        return 0

    def _configure(self, params: FloatArray) -> None:
        """Write the scheme's constants into its parameter slots."""
        raise NotImplementedError

    def _measured(self, alpha: float) -> tuple[float, FloatArray]:
        if not alpha >= 0.0:  # pragma: no cover - the inputs are checked before the update
            raise InvalidInput("the update's inputs contain NaN or inf")
        return alpha, self._ones

    @property
    def region_names(self) -> tuple[str, ...]:
        """The measure reported in ``distances`` (empty when the scheme has none)."""
        return self._measure_names()

    @property
    def distances(self) -> FloatArray:
        """(0,) or (1,): the scheme's measure at the last update (NaN before the first)."""
        return self._measures_view

    @property
    def region_damping(self) -> FloatArray:
        """(0,) or (1,): the damping the measure gave at the last update."""
        return self._measure_damping_view

    @property
    def ramps(self) -> FloatArray:
        """(n,) ones: these schemes have no joint-limit ramps."""
        return self._ones

    @property
    def joint_weights(self) -> FloatArray:
        """(n,) ones."""
        return self._ones

    def reset(self, q: npt.ArrayLike | None = None) -> None:
        """Forget previous steps.

        Args:
            q: Ignored (accepted for the common shape; checked when given).
        """
        if q is not None:
            self._q(q)
        views = self._views
        views.region_state[:, DISTANCE] = np.nan
        views.region_state[:, DAMPING] = 0.0
        views.params[[P_DAMPING, P_CONDITIONING, P_MEMORY]] = 0.0


@dataclass(frozen=True, eq=False)
class RampedScheme(SchemeBase):
    """Plumbing of the schemes with singularity regions and the paper's joint-limit ramps (24)-(29).

    The fields (``damping_max``, ``weight_min_singular``, ``weight_min_limit``, ``limit_region``,
    ``ramp_step``, ``ramp_rise``, ``directional_weights``, ``limit_damping_max``; keyword only) and
    their defaults are documented on :class:`~robustik.schemes.Paper`. ``limit_damping_max`` holds
    the derived value after construction.
    """

    damping_max: float = field(default=0.02, kw_only=True)
    weight_min_singular: float = field(default=0.1, kw_only=True)
    weight_min_limit: float = field(default=0.01, kw_only=True)
    limit_region: float | tuple[float, ...] = field(default=math.radians(10.0), kw_only=True)
    ramp_step: float = field(default=0.05, kw_only=True)
    ramp_rise: float = field(default=0.5, kw_only=True)
    directional_weights: bool = field(default=True, kw_only=True)
    limit_damping_max: float | None = field(default=None, kw_only=True)
    _region_names: tuple[str, ...] = field(init=False, repr=False)
    _wq_view: FloatArray = field(init=False, repr=False)
    _ramps_view: FloatArray = field(init=False, repr=False)
    _distances_view: FloatArray = field(init=False, repr=False)
    _region_damping_view: FloatArray = field(init=False, repr=False)
    _region_weights_view: FloatArray = field(init=False, repr=False)
    _region_ramps_view: FloatArray = field(init=False, repr=False)
    _limit_damping_view: FloatArray = field(init=False, repr=False)
    _limit_weights_view: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        n = self.robot.n
        alpha0 = check_damping(self.damping_max, "damping_max")
        wq0s = check_fraction(self.weight_min_singular, "weight_min_singular")
        wq0l = check_fraction(self.weight_min_limit, "weight_min_limit")
        if self.limit_damping_max is None:
            alpha0l = alpha0
            if self._wx.shape[0] == 6:
                alpha0l = max(alpha0, typical_joint_stiffness(self.robot, self._wx) / 3.0)
            self._set("limit_damping_max", alpha0l)
        else:
            alpha0l = check_damping(self.limit_damping_max, "limit_damping_max")
        du = check_positive(self.ramp_step, "ramp_step")
        if du > 1.0:
            raise InvalidParameter(f"ramp_step must be in (0, 1], got {self.ramp_step}")
        rise = check_fraction(self.ramp_rise, "ramp_rise")
        d0l = np.array(self.limit_region, dtype=float).reshape(-1)
        if d0l.size == 1:
            d0l = np.full(n, d0l[0])
        if d0l.shape != (n,):
            raise InvalidParameter(f"limit_region must be one value or {n} values, got {d0l.size}")
        if not np.all(np.isfinite(d0l)) or not np.all(d0l > 0):
            raise InvalidParameter(f"limit_region must be finite and > 0, got {d0l.tolist()}")
        names = self._prepare_regions()
        self._set("_region_names", names)
        views = self._allocate(len(names), self._work_size())
        views.joint_limits[0] = self.robot.lower
        views.joint_limits[1] = self.robot.upper
        views.joint_limits[2] = d0l
        directional = 1.0 if self.directional_weights else 0.0
        views.params[:7] = (alpha0, wq0s, wq0l, du, directional, alpha0l, du * rise)
        self._fill(views)
        js, rs = views.joint_state, views.region_state
        self._set("_wq_view", _readonly(js[JOINT_WEIGHT]))
        self._set("_ramps_view", _readonly(js[RAMP]))
        self._set("_distances_view", _readonly(rs[:, DISTANCE]))
        self._set("_region_damping_view", _readonly(rs[:, DAMPING]))
        self._set("_region_weights_view", _readonly(rs[:, WEIGHTS:]))
        self._set("_region_ramps_view", _readonly(rs[:, SINGULAR_RAMP]))
        self._set("_limit_damping_view", _readonly(js[LIMIT_DAMPING]))
        self._set("_limit_weights_view", _readonly(js[LIMIT_WEIGHT]))
        self.reset()

    def _prepare_regions(self) -> tuple[str, ...]:
        """Check the subclass's regions (the robot is checked by then); return their names."""
        raise NotImplementedError

    def _work_size(self) -> int:
        return 0

    def _fill(self, views: SchemeViews) -> None:
        """Write the subclass's geometry, table and constants into the new buffers."""

    @property
    def region_names(self) -> tuple[str, ...]:
        """Names of the regions, one per row of ``distances``."""
        return self._region_names

    def reset(self, q: npt.ArrayLike | None = None) -> None:
        """Ramps back to u = 1 (free joints); diagnostics cleared (distances NaN until an update).

        Args:
            q: Checked when given; the paper starts every ramp at 1 whatever q is.
        """
        if q is not None:
            self._q(q)
        views = self._views
        js = views.joint_state
        js[RAMP] = 1.0
        js[LIMIT_DAMPING] = 0.0
        js[LIMIT_WEIGHT] = 1.0
        js[JOINT_WEIGHT] = 1.0
        rs = views.region_state
        rs[:, DISTANCE] = np.nan
        rs[:, DAMPING] = 0.0
        rs[:, SINGULAR_RAMP] = 1.0
        rs[:, PREVIOUS] = np.nan
        rs[:, WEIGHTS:] = 1.0
        views.params[[P_DAMPING, P_CONDITIONING, P_MEMORY, P_DEFERRED, P_DEFERRED_MEMORY]] = 0.0

    @property
    def distances(self) -> FloatArray:
        """(R,) each region's distance d_s at the last update, in its unit (NaN before the first)."""
        return self._distances_view

    @property
    def region_damping(self) -> FloatArray:
        """(R,) each region's damping alpha_s of (22) at the last update."""
        return self._region_damping_view

    @property
    def region_weights(self) -> FloatArray:
        """(R, n) each region's joint weights w_qs of (23) at the last update."""
        return self._region_weights_view

    @property
    def region_ramps(self) -> FloatArray:
        """(R,) each region's ratio the weights (23) were computed from at the last update.

        The direction-aware ramp u_s (:func:`~robustik.schemes.equations.singular_ramp`), or
        ``min(d_s / d_0s, 1)`` with ``directional_weights=False``; 1 before the first update.
        """
        return self._region_ramps_view

    @property
    def ramps(self) -> FloatArray:
        """(n,) each joint's ramp u of (25) (1: free; 0: at the limit it moves towards)."""
        return self._ramps_view

    @property
    def limit_damping(self) -> FloatArray:
        """(n,) each joint's damping alpha_l of (27) at the last update."""
        return self._limit_damping_view

    @property
    def limit_weights(self) -> FloatArray:
        """(n,) each joint's weight w_ql of (26) at the last update."""
        return self._limit_weights_view

    @property
    def joint_weights(self) -> FloatArray:
        """(n,) w_q of (29) at the last update."""
        return self._wq_view
