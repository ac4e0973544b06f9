"""The controller's per-joint step bounds against brute force."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robustik.controller.bounds import RELAXED_ACCELERATION, RELAXED_SPEED, braking_step, step_bounds_into


def _stops_within(s: float, d: float, delta: float, slack: float = 1e-15) -> bool:
    """Brute force: the steps s, s - delta, ... (while positive) sum to at most d."""
    total = 0.0
    while s > 0.0:
        total += s
        s -= delta
    return total <= d * (1 + 1e-12) + slack


@pytest.mark.parametrize("delta", [1e-4, 3e-3, 0.05])
def test_braking_step_is_the_largest_step_that_can_stop(delta, rng):
    for d in np.concatenate(
        [[0.0, delta / 3, delta, 1.5 * delta, 3 * delta], rng.uniform(0, 200 * delta, 200)]
    ):
        b = braking_step(d, delta)
        assert 0.0 <= b <= d
        assert _stops_within(b, d, delta)
        assert not _stops_within(b * (1 + 1e-9) + 1e-15, d, delta, slack=0.0)  # nothing larger stops in time
    # Continuous and increasing in d; about sqrt(2 delta d) far from the limit.
    ds = np.linspace(0.0, 50 * delta, 5001)
    bs = np.array([braking_step(d, delta) for d in ds])
    assert np.all(np.diff(bs) >= -1e-15) and np.max(np.abs(np.diff(bs))) < 2 * delta * 0.02
    assert braking_step(1e4 * delta, delta) == pytest.approx(math.sqrt(2e4) * delta, rel=1e-2)
    assert braking_step(0.3, math.inf) == 0.3 and braking_step(math.inf, delta) == math.inf


@pytest.mark.parametrize(
    "d, delta",
    [
        (1e308, 1e-4),
        (1.7e308, 5e-324),
        (1.0, 1e-301),
        (1e-3, 1e-40),
        (1e30, 1.0),
        (1.0, 0.0),
        (5e-324, 5e-324),
    ],
)
def test_braking_step_far_from_any_integer_count(d, delta):
    # d / delta beyond what a float counts (or overflowing): the step returns, within [0, d], and
    # within sqrt(2 d delta), which the braking sum s + (s - delta) + ... >= s^2 / (2 delta) needs.
    b = braking_step(d, delta)
    assert 0.0 <= b <= d
    root = math.sqrt(2.0) * math.sqrt(d) * math.sqrt(delta)
    if delta > 0.0:
        assert b <= root and b >= 0.99 * min(root, d) - delta
    else:
        assert b == 0.0


def test_bounds_hold_and_are_never_empty_along_random_motions(rng):
    n = 5
    lower, upper = -np.ones(n), np.ones(n)
    lower[4], upper[4] = -np.inf, np.inf  # a joint without limits
    max_step = np.full(n, 0.01)
    max_change = np.full(n, 4e-4)
    lo, hi = np.empty(n), np.empty(n)
    for _ in range(20):
        q = rng.uniform(-1, 1, n)
        dq = np.zeros(n)
        for _ in range(400):
            flags = step_bounds_into(q, dq, lower, upper, max_step, max_change, lo, hi)
            assert flags == 0 and np.all(lo <= hi)
            # The bounds are the intersection of speed, acceleration and braking.
            assert np.all(hi <= max_step) and np.all(lo >= -max_step)
            assert np.all(hi <= dq + max_change + 1e-15) and np.all(lo >= dq - max_change - 1e-15)
            # Drive hard towards a limit half the time: the bounds brake the joint in time.
            pick = rng.random(n)
            dq = np.where(pick < 0.5, hi, lo + (hi - lo) * rng.random(n))
            q = q + dq
            assert np.all(q <= upper + 1e-15) and np.all(q >= lower - 1e-15)
            for i in range(4):
                assert _stops_within(dq[i], upper[i] - q[i] + dq[i], max_change[i])


def test_outside_the_limits_the_position_comes_first():
    lower, upper = -np.ones(2), np.ones(2)
    max_step, max_change = np.full(2, 0.01), np.full(2, 1e-4)
    lo, hi = np.empty(2), np.empty(2)
    # Slightly outside (a re-seed to a measured arm), at rest: back inside, faster than the
    # acceleration bound would allow.
    q = np.array([1.0 + 0.002, -1.0 - 0.002])
    flags = step_bounds_into(q, np.zeros(2), lower, upper, max_step, max_change, lo, hi)
    assert flags == RELAXED_ACCELERATION
    assert hi[0] == pytest.approx(-0.002) and lo[1] == pytest.approx(0.002)
    # Far outside: back inside in one step, beyond the speed limit.
    q = np.array([1.05, 0.0])
    flags = step_bounds_into(q, np.zeros(2), lower, upper, max_step, max_change, lo, hi)
    assert flags == RELAXED_ACCELERATION | RELAXED_SPEED
    assert lo[0] == hi[0] == pytest.approx(-0.05)
    # A previous step faster than the speed limit (a re-seed in motion) is braked at the limit rate.
    flags = step_bounds_into(np.zeros(2), np.array([0.02, 0.0]), lower, upper, max_step, max_change, lo, hi)
    assert flags == RELAXED_ACCELERATION and hi[0] == 0.01


def _bounds_by_definition(q, dq, lower, upper, max_step, max_change):
    """The intervals of the module docstring, B(d) computed for every joint (no shortcut), with the
    same order of giving way: a rounding-thin empty interval is a point, then the acceleration bound
    goes, then the speed bound."""
    lo, hi = np.empty(len(q)), np.empty(len(q))
    for i in range(len(q)):
        v, delta = max_step[i], max_change[i]
        up, down = upper[i] - q[i], q[i] - lower[i]
        top = braking_step(up, delta) if up >= 0.0 else up
        bottom = -braking_step(down, delta) if down >= 0.0 else -down
        h, low = min(v, dq[i] + delta, top), max(-v, dq[i] - delta, bottom)
        if low > h and low - h <= 1e-9 * v:
            low = h
        if low > h:
            h, low = min(v, top), max(-v, bottom)
            if low > h:
                low = h = top if top < -v else bottom
        lo[i], hi[i] = low, h
    return lo, hi


@pytest.mark.parametrize("delta_per_v", [1e-6, 0.01, 0.033, 0.5, 1.0, math.inf])
def test_far_from_its_limits_a_joint_is_bounded_by_speed_and_acceleration(delta_per_v, rng):
    # The bounds leave out B(d) from d = 2 v (v / delta + 1) on; there B(d) is above v, so the
    # intervals are those of the definition bit for bit, at every distance from the limits.
    n = 6
    for _ in range(200):
        max_step = rng.uniform(1e-4, 0.05, n)
        max_change = max_step * delta_per_v
        far = 2.0 * max_step * (max_step / max_change + 1.0)
        for i in range(n):
            assert braking_step(far[i], max_change[i]) >= max_step[i]
        # Each limit at a distance around the one from which B(d) is left out (or none at all).
        scale = np.array([0.0, 0.05, 0.1, 0.2, 0.5, 0.999, 1.0, 1.001, 2.0, 10.0, np.inf])
        q = rng.uniform(-1.0, 1.0, n)
        upper = q + far * rng.choice(scale, n)
        lower = q - far * rng.choice(scale, n)
        dq = rng.uniform(-1.2, 1.2, n) * max_step  # (some beyond the speed bound: a re-seed)
        lo, hi = np.empty(n), np.empty(n)
        step_bounds_into(q, dq, lower, upper, max_step, max_change, lo, hi)
        expect_lo, expect_hi = _bounds_by_definition(q, dq, lower, upper, max_step, max_change)
        assert np.array_equal(lo, expect_lo) and np.array_equal(hi, expect_hi)


def test_an_acceleration_limit_that_underflows_holds_the_joint():
    # max_change of 0 (a limit too small for a float at this rate): no division by it; the joint
    # keeps its previous step (here rest), as braking_step's own zero case says.
    lo, hi = np.empty(2), np.empty(2)
    flags = step_bounds_into(
        np.zeros(2), np.zeros(2), -np.ones(2), np.ones(2), np.full(2, 0.01), np.zeros(2), lo, hi
    )
    assert flags == 0 and np.all(lo == 0.0) and np.all(hi == 0.0)
