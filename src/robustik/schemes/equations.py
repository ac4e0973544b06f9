r"""The compiled equations shared by every scheme: the paper's (22)-(29), each written once.

(22) is :func:`singular_damping`, (23) :func:`singular_weight` (its ratio from
:func:`singular_ramp`, the extension below, or the distance), both applied per region by
:func:`singular_region_into`; (24)-(27) are :func:`limit_ramps_into`; (28)-(29)
:func:`combine_into`.

Every scheme that damps near singularities and ramps near joint limits (:class:`~robustik.schemes.Paper`,
:class:`~robustik.schemes.SingularValues`) calls these ``numba.njit`` functions, and they are meant to
be called from other compiled code too (a fused controller step). They write into arrays the caller
owns and allocate nothing.

Beyond the paper: direction-aware singular weights
    The paper sets a joint-limit weight from the distance *and the direction of motion* ((24) and
    (25)) because "setting a joint weight based solely on the distance ... the joint will tend to
    stay at the limit". Its singularity weights (23) use the distance alone, and they show the same
    trap: an arm that has converged onto a singularity (an unreachable command held at the
    workspace boundary) keeps the low weights of its joint set, and when the command comes back
    within reach the held-back joints hardly move, so the arm stays there. :func:`singular_ramp` is
    the analogue of (25) for a singularity region: a ramp ``u_s`` that follows ``d_s / d_0s`` down
    while the distance decreases (approaching) and rises by ``delta u`` per update back to 1 while it
    does not (receding or standing still). The weights (23) use ``u_s`` in place of
    ``d_s / d_0s``; the damping (22) stays a function of the distance. ``u_s`` is never below
    ``d_s / d_0s``, so these weights are never below the literal (23), and they are exactly 1 outside
    the region. With ``directional = False`` the weights are the paper's literal (23).

    The direction has a deadband (:data:`SINGULAR_DEADBAND`): the distance must fall by more than
    ``1e-9 d_0s`` in one update to count as approaching. Without it, rounding-level jitter of a
    command held still near a singularity (1e-15 m on the position) moves the distance up and down
    by a few 1e-15 and flipped the ramp between falling and rising at nearly every step (the UR5 at
    rest 3 degrees from its wrist singularity: the weights changed at 390 of steps 100-500); with
    it, such an arm counts as standing still, its ramp settles within 20 steps, and the weights
    stop changing. Any real approach
    (faster than ``1e-9 d_0s`` per cycle, e.g. 5e-8 rad/s at 300 Hz for a 10-degree wrist region) is
    still seen as one, so the joint set is held back while the arm moves in.

State layout (float64, written in place)
    ``region_state`` (R, 4 + n), one row per singularity region j:
    ``[d_sj, alpha_sj, u_sj, d_sj_prev, w_qs_1j, ..., w_qs_nj]``: the distance (:data:`DISTANCE`),
    the damping of (22) (:data:`DAMPING`), the ratio the weights of (23) are computed from
    (:data:`SINGULAR_RAMP`: ``u_s``, or ``min(d_s / d_0s, 1)`` for the literal weights), the
    distance at the previous update (:data:`PREVIOUS`, NaN after a reset) and the joint weights
    of (23) (from column :data:`WEIGHTS`).

    ``joint_limits`` (3, n): rows ``lower``, ``upper`` [rad or m] (``-inf``/``+inf`` for continuous
    joints) and ``d0l``, the width of each joint's limit region (same unit as the joint).

    ``joint_state`` (4, n): rows ``u`` (the ramp of (25), the only state carried from one step to
    the next; :data:`RAMP`), ``alpha_l`` of (27) (:data:`LIMIT_DAMPING`), ``w_ql`` of (26)
    (:data:`LIMIT_WEIGHT`) and the combined joint weights ``w_q`` of (29) (:data:`JOINT_WEIGHT`).
    Each row is contiguous, so ``joint_state[JOINT_WEIGHT]`` can go to the solver as it is.
"""

from __future__ import annotations

import math

import numba as nb

from robustik.spatial import FloatArray

__all__ = [
    "DAMPING",
    "DISTANCE",
    "JOINT_WEIGHT",
    "LIMIT_DAMPING",
    "LIMIT_WEIGHT",
    "PREVIOUS",
    "RAMP",
    "SINGULAR_DEADBAND",
    "SINGULAR_RAMP",
    "WEIGHTS",
    "combine_into",
    "limit_ramps_into",
    "singular_damping",
    "singular_ramp",
    "singular_region_into",
    "singular_weight",
]

# Columns of region_state.
DISTANCE = 0
DAMPING = 1
SINGULAR_RAMP = 2
PREVIOUS = 3
WEIGHTS = 4
SINGULAR_DEADBAND = 1e-9
"""A region's distance must fall by more than this fraction of its edge in one update to count as
approaching (:func:`singular_ramp`): rounding-level jitter of a still arm is standing still."""
# Rows of joint_state.
RAMP = 0
LIMIT_DAMPING = 1
LIMIT_WEIGHT = 2
JOINT_WEIGHT = 3


@nb.njit(cache=True)
def singular_damping(d: float, edge: float, damping_max: float) -> float:
    r"""Equation (22): the damping of one singularity region.

    .. math::

        \alpha_{s_j} = \alpha_0 \left(1 - (d_{s_j} / d_{0s_j})^2\right) \text{ if } d_{s_j} < d_{0s_j},
        \text{ else } 0

    Args:
        d: Distance d_s from the singularity (>= 0), a length [m] or an angle [rad].
        edge: Edge d_0s of the region, same unit, > 0.
        damping_max: alpha_0.

    Returns:
        alpha_s in [0, alpha_0], continuous in ``d`` (0 at the edge).
    """
    if d >= edge:
        return 0.0
    r = d / edge
    return damping_max * (1.0 - r * r)


@nb.njit(cache=True)
def singular_weight(ratio: float, weight_min: float) -> float:
    r"""Equation (23): the weight of a joint of the region's set J_j, from the ratio ``d_s / d_0s``.

    .. math::

        W(d_{s_j}) = w_{q0s} + (1 - w_{q0s})\, d_{s_j} / d_{0s_j} \text{ if } d_{s_j} < d_{0s_j},
        \text{ else } 1

    Args:
        ratio: ``d_s / d_0s`` for the literal (23), or the direction-aware ramp u_s of
            :func:`singular_ramp`; >= 0.
        weight_min: w_q0s in (0, 1].

    Returns:
        The weight in [w_q0s, 1], exactly 1 for a ratio >= 1 (outside the region).
    """
    if ratio >= 1.0:
        return 1.0
    return weight_min + (1.0 - weight_min) * ratio


@nb.njit(cache=True)
def singular_ramp(d: float, d_prev: float, edge: float, u: float, ramp_step: float) -> float:
    r"""Beyond the paper: the direction-aware ramp u_s of one singularity region, the analogue of (25).

    .. math::

        r = \min(d_s / d_{0s}, 1), \quad
        u_s \leftarrow \begin{cases} \max\{u_s - \delta u,\ r\} & d_s < d_{s,\text{prev}} - \epsilon
        d_{0s} \text{ (approaching)} \\ \max\{\min\{u_s + \delta u,\ 1\},\ r\} & \text{else
        (receding or standing still)} \end{cases}

    with the deadband :math:`\epsilon` = :data:`SINGULAR_DEADBAND` (see the module docstring).

    On the first update after a reset (``d_prev`` NaN) ``u_s = r``, the literal (23). ``u_s`` is
    never below ``r``, so the weight :func:`singular_weight` gives is never below the literal one,
    and it is exactly 1 outside the region (``r = 1``).

    Args:
        d: Distance d_s now (>= 0).
        d_prev: Distance at the previous update, or NaN.
        edge: Edge d_0s, > 0.
        u: The ramp's value after the previous update.
        ramp_step: delta u in (0, 1].

    Returns:
        The new u_s in [r, 1].
    """
    r = d / edge if d < edge else 1.0
    if not math.isfinite(d_prev):
        return r
    if d < d_prev - SINGULAR_DEADBAND * edge:
        return max(u - ramp_step, r)
    return max(min(u + ramp_step, 1.0), r)


@nb.njit(cache=True)
def singular_region_into(
    d: float,
    edge: float,
    membership: FloatArray,
    params: FloatArray,
    row: FloatArray,
) -> None:
    """Equations (22) and (23) for one region: update ``row`` = ``[d, alpha_s, u_s, d_prev, w_qs...]``.

    The weights use the direction-aware ramp of :func:`singular_ramp` when ``params[4]`` is 1, the
    literal ratio ``d / d0s`` of (23) when it is 0. ``row[PREVIOUS]`` (the distance of the previous
    update) is read before it is overwritten with ``d``.

    A joint's membership m_i in J_j is 1 (in the set: weight W), 0 (not in it: weight 1) or, for
    :class:`~robustik.schemes.SingularValues`, in between: weight ``1 - m_i (1 - W)``, which keeps the
    weight continuous while a joint enters or leaves the set.

    Args:
        d: Distance d_s (>= 0).
        edge: Edge d_0s, > 0.
        membership: (n,) m_i in [0, 1].
        params: The scheme's parameters: ``[alpha_0, w_q0s, w_q0l, delta u, directional, ...]``.
        row: (4 + n,) a row of ``region_state``.
    """
    row[DISTANCE] = d
    row[DAMPING] = singular_damping(d, edge, params[0])
    if params[4] != 0.0:
        u = singular_ramp(d, row[PREVIOUS], edge, row[SINGULAR_RAMP], params[3])
    else:
        u = d / edge if d < edge else 1.0
    row[SINGULAR_RAMP] = u
    row[PREVIOUS] = d
    w = singular_weight(u, params[1])
    for i in range(membership.shape[0]):
        m = membership[i]
        if m >= 1.0:
            row[WEIGHTS + i] = w
        elif m <= 0.0:
            row[WEIGHTS + i] = 1.0
        else:
            row[WEIGHTS + i] = 1.0 - m * (1.0 - w)


@nb.njit(cache=True)
def limit_ramps_into(
    q: FloatArray,
    dq_prev: FloatArray,
    joint_limits: FloatArray,
    joint_state: FloatArray,
    damping_max: float,
    weight_min: float,
    ramp_step: float,
    rise_step: float,
) -> None:
    r"""Equations (24)-(27): advance each joint's limit ramp u by one step, in ``joint_state``.

    .. math::

        d_{l_i} &= \text{hilim}_i - q_i \text{ if } \delta q_{i,\text{old}} \ge 0,
            \text{ else } q_i - \text{lolim}_i \quad (24) \\
        u_{l_i} &\leftarrow \max\{u_{l_i} - \delta u,\ d_{l_i}/d_{0l}\} \text{ if } d_{l_i} < d_{0l},
            \text{ else } \min\{u_{l_i} + \delta u_+,\ 1\} \quad (25) \\
        w_{ql_i} &= w_{q0l} + (1 - w_{q0l})\, u_{l_i} \quad (26), \qquad
        \alpha_{l_i} = \alpha_0 (1 - u_{l_i}^2) \quad (27)

    The paper's (25) rises by the same delta u it falls by; here the rise ``delta u_+`` is its own
    parameter (``rise_step``; :class:`~robustik.schemes.Paper`'s ``ramp_rise``), because with equal
    steps a joint next to its limit whose solution points towards it and away from it on alternate
    cycles keeps its ramp, weight and damping alternating too, and the damping's swing rocks the
    whole arm (figures: ``docs/benchmarks/recorded.md``). With a slower rise such a ramp
    drifts down and settles the joint on the damped side. A joint beyond the limit it moves towards
    (``d_l < 0``) counts as at it (``d_l = 0``), so u stays in [0, 1]. An infinite limit gives
    ``d_l = inf``: a continuous joint's ramp stays at 1 (no ramp).
    With u = 1 the weight is exactly 1 and the damping exactly 0.

    Args:
        q: (n,) joint positions.
        dq_prev: (n,) the previous step's joint step (its signs choose the limit of (24)).
        joint_limits: (3, n) rows lower, upper, d0l.
        joint_state: (4, n); reads and writes row :data:`RAMP`, writes :data:`LIMIT_DAMPING` and
            :data:`LIMIT_WEIGHT`.
        damping_max: alpha_0.
        weight_min: w_q0l in (0, 1].
        ramp_step: delta u in (0, 1], the fall per step.
        rise_step: delta u_+ in (0, 1], the rise per step (the paper's: ``ramp_step``).
    """
    for i in range(q.shape[0]):
        if dq_prev[i] >= 0.0:
            dl = joint_limits[1, i] - q[i]
        else:
            dl = q[i] - joint_limits[0, i]
        dl = max(dl, 0.0)
        d0 = joint_limits[2, i]
        u = joint_state[RAMP, i]
        if dl < d0:
            u = max(u - ramp_step, dl / d0)
        else:
            u = min(u + rise_step, 1.0)
        joint_state[RAMP, i] = u
        if u >= 1.0:
            joint_state[LIMIT_WEIGHT, i] = 1.0
            joint_state[LIMIT_DAMPING, i] = 0.0
        else:
            joint_state[LIMIT_WEIGHT, i] = weight_min + (1.0 - weight_min) * u
            joint_state[LIMIT_DAMPING, i] = damping_max * (1.0 - u * u)


@nb.njit(cache=True)
def combine_into(region_state: FloatArray, joint_state: FloatArray) -> float:
    r"""Equations (28) and (29): the step's damping and joint weights from all regions and ramps.

    .. math::

        \alpha = \max\{\max_j \alpha_{s_j},\ \max_i \alpha_{l_i}\} \quad (28), \qquad
        w_{q_i} = \min\{\min_j w_{qs_{ij}},\ w_{ql_i}\} \quad (29)

    Args:
        region_state: (R, 4 + n) rows ``[d, alpha_s, u_s, d_prev, w_qs...]`` (R may be 0).
        joint_state: (4, n); reads :data:`LIMIT_DAMPING` and :data:`LIMIT_WEIGHT`, writes
            :data:`JOINT_WEIGHT`.

    Returns:
        alpha.
    """
    n = joint_state.shape[1]
    alpha = 0.0
    for i in range(n):
        alpha = max(alpha, joint_state[LIMIT_DAMPING, i])
        joint_state[JOINT_WEIGHT, i] = joint_state[LIMIT_WEIGHT, i]
    for r in range(region_state.shape[0]):
        alpha = max(alpha, region_state[r, DAMPING])
        for i in range(n):
            joint_state[JOINT_WEIGHT, i] = min(joint_state[JOINT_WEIGHT, i], region_state[r, WEIGHTS + i])
    return alpha


@nb.njit(cache=True)
def all_finite(a: FloatArray) -> bool:
    """Whether every entry of the 1-D array ``a`` is finite."""
    for i in range(a.shape[0]):
        if not math.isfinite(a[i]):
            return False
    return True
