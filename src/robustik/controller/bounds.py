r"""The bounds of one control step: per joint, an interval for its step from speed, acceleration and limits.

For joint i with speed limit :math:`v_i`, acceleration limit :math:`a_i`, control period
:math:`\Delta t`, previous step :math:`s^-` and distances :math:`d^+, d^-` to its upper and lower
limits, the step :math:`s` of this cycle must satisfy

.. math::

    |s| \le v_i \Delta t, \qquad |s - s^-| \le \delta_i = a_i \Delta t^2, \qquad
    -B(d^-) \le s \le B(d^+),

where :math:`B(d)` (:func:`braking_step`) is the largest step after which the joint can still stop
before the limit, decelerating by at most :math:`\delta_i` per cycle: the steps
:math:`s, s - \delta, s - 2\delta, \ldots` sum to at most d. It is the exact discrete form of
:math:`\Delta t \sqrt{2 a_i d}`: :math:`B(d) = d / (m + 1) + m \delta / 2` with
:math:`m = \lfloor (\sqrt{1 + 8 d / \delta} - 1) / 2 \rfloor`, so :math:`B(0) = 0` (a joint may rest
at its limit) and :math:`B(d) \le d` (the position limit follows).

Because B is exact, a step within these bounds leaves the next cycle's bounds non-empty: after a
step s within :math:`B(d)` the step :math:`s - \delta` is within :math:`B(d - s)` (it brakes along
the same profile), the joint is still within its limits (so :math:`-B(d^-) \le 0 \le B(d^+)`), and
every other pair of bounds is compatible by construction. The intervals are empty only
when the state itself breaks them (a joint outside its limits after a re-seed, or a previous step
faster than the limits allow): then the acceleration bound gives way first and the speed bound
second, and the position limit always holds, so that the command returns inside the limits.
"""

from __future__ import annotations

import math

import numba as nb

from robustik.spatial import FloatArray

__all__ = ["RELAXED_ACCELERATION", "RELAXED_SPEED", "braking_step", "step_bounds_into"]

_ROUNDING = 1e-9  # an interval empty by less than this fraction of the speed step is a point

RELAXED_ACCELERATION = 1
"""A joint's interval was empty and its acceleration bound was dropped (flag)."""
RELAXED_SPEED = 2
"""Its speed bound was dropped too: the joint returns inside its limits faster (flag)."""


_EXACT_M = 2.0**40  # the largest 2 m + 1 counted in integers (its square, times delta, stays exact)


@nb.njit(cache=True)
def braking_step(d: float, delta: float) -> float:
    r"""The largest step s >= 0 from which steps falling by ``delta`` per cycle stop within ``d``.

    .. math::

        B(d) = \frac{d}{m + 1} + \frac{m \delta}{2}, \qquad
        m = \left\lfloor \frac{\sqrt{1 + 8 d / \delta} - 1}{2} \right\rfloor

    Args:
        d: The distance to the limit, >= 0 (``inf`` for none).
        delta: The largest change of the step per cycle, > 0 (``inf``: no acceleration limit).

    Returns:
        B(d), in [0, d]; ``d`` itself without an acceleration limit.
    """
    if not d > 0.0:
        return 0.0
    if not math.isfinite(d) or not math.isfinite(delta):
        return d
    if not delta > 0.0:  # (an underflow of a tiny limit) the step cannot change: it stays at rest
        return 0.0
    x = math.sqrt(1.0 + 8.0 * (d / delta))
    if not x < _EXACT_M:
        # m beyond what a float counts exactly (or d / delta overflowed): B = sqrt(2 d delta) to the
        # first order in 1 / m, kept below it by more than the rounding of the formula.
        return min(math.sqrt(2.0) * math.sqrt(d) * math.sqrt(delta) * (1.0 - 1e-9), d)
    m = math.floor((x - 1.0) * 0.5)
    # Rounding may put d just outside [m (m + 1), (m + 1) (m + 2)) delta / 2: move m to its interval.
    while m > 0 and 0.5 * m * (m + 1) * delta > d:
        m -= 1
    while 0.5 * (m + 1) * (m + 2) * delta <= d:
        m += 1
    return min(d / (m + 1) + 0.5 * m * delta, d)


@nb.njit(cache=True)
def step_bounds_into(
    q: FloatArray,
    dq_prev: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    max_step: FloatArray,
    max_change: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
) -> int:
    """Each joint's interval ``[lo_i, hi_i]`` for this cycle's step (see the module docstring).

    Args:
        q: (n,) joint positions now.
        dq_prev: (n,) the previous cycle's step (zeros from rest).
        lower: (n,) lower limits (``-inf`` for none).
        upper: (n,) upper limits (``+inf`` for none).
        max_step: (n,) speed limits times the period, > 0.
        max_change: (n,) acceleration limits times the period squared, > 0 (``inf`` for none).
        lo: (n,) receives the lower ends.
        hi: (n,) receives the upper ends.

    Returns:
        The flags of the joints whose bounds gave way: :data:`RELAXED_ACCELERATION`,
        :data:`RELAXED_SPEED` (0 in normal operation).
    """
    flags = 0
    for i in range(q.shape[0]):
        v = max_step[i]
        delta = max_change[i]
        up = upper[i] - q[i]
        down = q[i] - lower[i]
        # Far from a limit its braking bound is above the speed bound: B(d) >= v from d = D(v), the
        # distance that steps v, v - delta, ... take to stop, which is below v (v / delta + 1); from
        # twice that on B(d) is not computed (the min below is the same without it).
        far = 2.0 * v * (v / delta + 1.0) if delta > 0.0 else math.inf
        top = v if up >= far else (braking_step(up, delta) if up >= 0.0 else up)  # outside: back inside
        bottom = -v if down >= far else (-braking_step(down, delta) if down >= 0.0 else -down)
        h = min(v, dq_prev[i] + delta, top)
        low = max(-v, dq_prev[i] - delta, bottom)
        if low > h and low - h <= _ROUNDING * v:
            low = h  # a braking profile followed exactly meets the acceleration bound to rounding
        if low > h:
            flags |= RELAXED_ACCELERATION
            h = min(v, top)
            low = max(-v, bottom)
            if low > h:
                flags |= RELAXED_SPEED
                # The position limit holds: the nearest end of the interval it allows.
                if top < -v:
                    low = h = top
                else:
                    low = h = bottom
        lo[i] = low
        hi[i] = h
    return flags
