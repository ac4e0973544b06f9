"""The curvature the Gauss-Newton model misses, added along the last step (``Controller(curvature=...)``)."""

from __future__ import annotations

import numpy as np
import pytest

from robustik import InvalidParameter, robots
from robustik.controller import Controller
from robustik.controller import step as kernel
from robustik.sim.tracking import hard_run, run_case, speed_reversals, summarise


def _missing_curvature(robot, target, q, d, w, h=1e-5):
    """The oracle: sum_i w_i^2 e_i e_i'' along the unit d (position rows), by central differences."""
    u = d / np.linalg.norm(d)

    def e(t):
        return target[:3, 3] - robot.fk(q + t * u)[:3, 3]

    second = (e(h) - 2.0 * e(0.0) + e(-h)) / (h * h)
    return float(np.sum(w * w * e(0.0) * second))


def test_the_missing_curvature_matches_finite_differences_of_the_cost():
    # A position task towards a still command far out of reach: every step leaves an error, and
    # near the stretched arm the model misses much of the cost's curvature.
    robot = robots.ur5()
    mask = (1.0, 1.0, 1.0, 0.0, 0.0, 0.0)
    # refine=0: every step unrefined, so the curvature is estimated on every one
    ctrl = Controller(robot, task_mask=mask, redundancy=None, refine=0, curvature=True)
    q0 = np.array([0.3, -1.2, 1.4, -0.4, 1.2, 0.0])
    ctrl.reset(q0)
    target = robot.fk(q0)
    target[:3, 3] *= 3.0  # three times the start's distance from the base: out of reach
    w = np.asarray(ctrl.scheme.wx)[:3]
    history = [ctrl.q]
    compared = positive = 0
    for _ in range(400):
        ctrl.step(target)
        history.append(ctrl.q)
        m = float(ctrl._sc.out[kernel.O_CURVATURE])
        if len(history) < 3:
            continue
        q_prev, q = history[-3], history[-2]  # the step's start and the one before it
        d = q - q_prev
        if np.linalg.norm(d) < 1e-4:
            continue
        oracle = _missing_curvature(robot, target, q, d, w)
        compared += 1
        if oracle > 1e-3:
            positive += 1
            # A backward difference over the last step: first-order in its length.
            assert m == pytest.approx(oracle, rel=20 * np.linalg.norm(d) + 1e-6)
        elif oracle < -1e-3:
            assert m == 0.0
    assert compared > 100 and positive > 20


def test_curvature_keeps_the_arm_from_swinging_at_a_command_out_of_reach():
    # The hard run on a tuning-set arm: out to 1.5x the reach and back, a tool twist, a hold.
    robot = robots.ur5()
    q0 = np.array([0.3, -1.2, 1.4, -0.4, 1.2, 0.0])
    case = hard_run(robot, q0)
    counts = {}
    for curvature in (False, True):
        run = run_case(Controller(robot, curvature=curvature), case)
        s = summarise(robot, [run])
        assert s.limit_violations == s.speed_violations == s.accel_violations == 0
        assert s.end_pos < 1e-9 and s.end_rot < 1e-9  # exact again at the end either way
        counts[curvature] = s.reversals
    assert counts[True] * 2 < counts[False]


def test_curvature_changes_nothing_where_every_step_is_exact():
    robot = robots.puma560()
    q0 = np.array([0.1, -0.6, 0.4, 0.2, 0.7, -0.3])
    with_, without = Controller(robot, curvature=True), Controller(robot, curvature=False)
    with_.reset(q0)
    without.reset(q0)
    for t in np.linspace(0.0, 1.0, 200):  # from rest, within the speed and acceleration limits
        q = q0 + 0.1 * (1.0 - np.cos(np.pi * t)) * np.array([1.0, -0.5, 0.8, 0.3, -0.6, 0.9])
        T = robot.fk(q)
        a, b = with_.step(T), without.step(T)
        assert not with_.flags  # a clean, exact step
        # (to the refinement's nanometre: the curvature of a residual below it moves nothing a servo sees)
        np.testing.assert_allclose(a, b, rtol=0.0, atol=1e-12)


def test_curvature_must_be_a_bool():
    with pytest.raises(InvalidParameter, match="curvature"):
        Controller(robots.ur5(), curvature="yes")  # type: ignore[arg-type]
    assert Controller(robots.ur5()).curvature is False  # off by default
    assert Controller.literal(robots.ur5()).curvature is False


def test_speed_reversals_count_fast_swings_only():
    limits = np.array([1.0, 1.0])
    t = np.linspace(0.0, 4.0 * np.pi, 4001)
    v = np.stack([0.9 * np.sin(t), 0.1 * np.sin(5 * t)], axis=1)  # joint 1 never fast
    assert speed_reversals(v, limits) == 3  # joint 0: + - + - over two periods
    v[1000:1500, 0] = 0.0  # a rest between two fast steps of the same sign is no reversal
    assert speed_reversals(v, limits) == 3
    assert speed_reversals(v, 5.0 * limits) == 0  # nothing is fast against limits five times higher
