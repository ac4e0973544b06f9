"""The held-out tracking evaluation's cases and scoring (robustik.sim.tracking)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robustik import InvalidParameter, Joint, Robot, robots
from robustik.sim.tracking import (
    CaseRun,
    TrackingCase,
    default_acceleration_limits,
    default_speed_limits,
    exact_paths,
    hard_run,
    run_case,
    summarise,
    task_case,
    time_warp,
)
from robustik.spatial import pose_error, so3_log


def _continuous_arm() -> Robot:
    """A 3-joint arm whose first joint has no limits."""
    arm = robots.puma560()
    joints = list(arm.joints[:3])
    j = joints[0]
    joints[0] = Joint(j.name, "continuous", j.origin, j.axis, max_speed=1.5)
    return Robot(joints, tip=np.eye(4), name="continuous")


@pytest.mark.parametrize("make", [robots.panda, robots.ur5, _continuous_arm])
def test_exact_paths_stay_inside_the_limits_at_the_stated_speed_and_start_at_rest(make):
    robot = make()
    cases = exact_paths(robot, 3, seconds=4.0, seed=1)
    speed = default_speed_limits(robot)
    for case in cases:
        Q = np.concatenate([case.q0[None], case.q_reference])
        assert np.all(Q >= robot.lower) and np.all(Q <= robot.upper)
        v = np.diff(Q, axis=0) * case.rate_hz
        assert np.max(np.abs(v) / speed) == pytest.approx(0.6, rel=1e-6)
        # From rest: the first step's speed is a small fraction of the limits, and no step needs a
        # large acceleration (the warp's is about 3 / 0.5 s times the path's speed).
        assert np.max(np.abs(v[0]) / speed) < 1e-4
        a = np.diff(np.concatenate([np.zeros((1, robot.n)), v]), axis=0) * case.rate_hz
        assert np.max(np.abs(a) / speed) < 10.0
        np.testing.assert_allclose(case.targets, robot.fk(case.q_reference), atol=1e-15)
        assert case.steps == 1200 and case.kind == "exact"
    # Seeded: the same paths again, other paths for another seed.
    again = exact_paths(robot, 3, seconds=4.0, seed=1)
    np.testing.assert_array_equal(again[2].q_reference, cases[2].q_reference)
    other = exact_paths(robot, 1, seconds=4.0, seed=2)[0]
    assert np.max(np.abs(other.q_reference - cases[0].q_reference)) > 0.1


def test_exact_paths_validate_their_parameters():
    for bad in ({"count": 0}, {"seconds": 0.0}, {"speed_fraction": 1.5}, {"warp_time": -1.0}):
        with pytest.raises(InvalidParameter):
            exact_paths(robots.ur5(), **bad)


def test_time_warp_starts_at_rest_and_joins_smoothly():
    Tw = 0.5
    t = np.linspace(0.0, 2.0, 20001)
    tau = time_warp(t, Tw)
    rate = np.gradient(tau, t)
    assert tau[0] == 0.0 and rate[0] == pytest.approx(0.0, abs=1e-3)
    np.testing.assert_allclose(tau[t > Tw], t[t > Tw] - Tw / 2, atol=1e-15)
    # tau' rises monotonically from 0 to 1; tau'' is continuous (no jump larger than one step's worth).
    assert np.all(np.diff(rate) >= -1e-9) and rate[-1] == pytest.approx(1.0)
    accel = np.gradient(rate, t)
    assert np.max(np.abs(np.diff(accel))) < 1e-2 and np.max(accel) == pytest.approx(1.5 / Tw, rel=1e-3)


def test_hard_run_goes_out_and_back_then_twists_about_the_roll_axis_and_holds():
    robot = robots.ur5()
    q0 = np.radians([30, -70, 80, -60, 60, 20])
    case = hard_run(robot, q0)
    T0 = robot.fk(q0)
    assert case.steps == 2700 and case.hold_start == 2100
    radial = case.targets[:1800]
    ratio = np.linalg.norm(radial[:, :3, 3], axis=1) / np.linalg.norm(T0[:3, 3])
    assert np.max(ratio) == pytest.approx(1.5, abs=1e-4) and ratio[-1] == pytest.approx(1.0)
    np.testing.assert_allclose(radial[:, :3, :3], np.broadcast_to(T0[:3, :3], (1800, 3, 3)), atol=1e-15)
    # The twist: about the last joint's axis (in the tool frame), by 2.5 rad, at the start position.
    final = case.targets[-1]
    w = so3_log(T0[:3, :3].T @ final[:3, :3])
    axis = T0[:3, :3].T @ robot.jacobian(q0)[3:, -1]
    np.testing.assert_allclose(w, 2.5 * axis, atol=1e-12)
    np.testing.assert_allclose(final[:3, 3], T0[:3, 3], atol=1e-15)
    np.testing.assert_array_equal(case.targets[2100:], np.broadcast_to(final, (600, 4, 4)))
    # The roll axis is where the last joint turns the tool: that joint alone reaches the final pose.
    q_end = q0.copy()
    q_end[-1] += 2.5 * np.sign(axis @ (T0[:3, :3].T @ robot.jacobian(q0)[3:, -1]))
    np.testing.assert_allclose(robot.fk(q_end), final, atol=1e-12)


class Replay:
    """A tracker that returns prescribed joint commands (and counts failures when told)."""

    def __init__(self, Q, fail_every=0):
        self.Q, self.k, self.fail_every, self.failures = Q, 0, fail_every, 0

    def reset(self, q0):
        self.k = 0

    def step(self, target):
        q = self.Q[self.k]
        self.k += 1
        if self.fail_every and self.k % self.fail_every == 0:
            self.failures += 1
        return q


def test_summary_of_a_perfect_tracker_and_of_planted_violations():
    robot = robots.ur5()
    case = exact_paths(robot, 1, seconds=2.0)[0]
    perfect = summarise(robot, [run_case(Replay(case.q_reference), case)])
    assert perfect.pos_worst < 1e-12 and perfect.rot_worst < 1e-12
    assert (perfect.limit_violations, perfect.speed_violations, perfect.accel_violations) == (0, 0, 0)
    assert perfect.nonfinite == 0 and perfect.failures == 0 and perfect.steps == 600
    accel = default_acceleration_limits(robot)
    assert perfect.peak_acceleration_ratio < 1.0
    # Planted: one joint beyond its limit (a limit violation, and the jump there is over speed and
    # over acceleration, twice each: going and coming back), one NaN, failures every 100 steps.
    Q = case.q_reference.copy()
    Q[300, 2] = robot.upper[2] + 1e-6
    Q[400, 0] = math.nan
    run = run_case(Replay(Q, fail_every=100), case)
    assert run.failures == 6
    s = summarise(robot, [run])
    assert s.limit_violations == 2  # the planted one and the NaN
    assert s.nonfinite == 1 and s.failures == 6
    jump = abs(Q[300, 2] - Q[299, 2]) * case.rate_hz
    assert jump > default_speed_limits(robot)[2]
    assert s.speed_violations == 3  # to and from the planted value, and the NaN
    assert s.accel_violations >= 3
    assert s.peak_acceleration > accel[2]
    # Errors: the planted step's error is its FK's; the NaN counts as an infinite error.
    assert s.pos_worst == math.inf
    err = pose_error(case.targets[300], robot.fk(Q[300]))
    assert np.linalg.norm(err[:3]) > 1e-4


def test_summary_counts_an_over_acceleration_exactly():
    robot = robots.ur5()
    accel = default_acceleration_limits(robot)
    rate = 300.0
    dt = 1.0 / rate
    q0 = robot.mid_q()
    # Joint 0 steps from rest to 1.2 x the acceleration limit for one cycle, then holds its speed.
    v = 1.2 * accel[0] * dt
    Q = q0 + np.outer(np.arange(1, 11) * v * dt, np.eye(robot.n)[0])
    case = TrackingCase("a", "exact", robot.fk(Q), q0, rate)
    s = summarise(robot, [CaseRun(case, Q, np.zeros(10, dtype=np.int64))])
    assert s.accel_violations == 1 and s.speed_violations == 0
    assert s.peak_acceleration == pytest.approx(1.2 * accel[0], rel=1e-9)
    assert s.peak_acceleration_ratio == pytest.approx(1.2, rel=1e-9)


def test_task_cases_keep_their_task_part_and_are_scored_on_it():
    robot = robots.ur5()
    case = exact_paths(robot, 1, seconds=1.0)[0]
    exact = robot.fk(case.q_reference)
    position = task_case(case, "position", seed=3)
    axis = task_case(case, "axis", seed=3)
    assert task_case(case, "pose") is case
    for other in (position, axis):  # the positions are the path's own
        np.testing.assert_array_equal(other.targets[:, :3, 3], case.targets[:, :3, 3])
    # position: one orientation for the whole path, not the path's
    R = position.targets[:, :3, :3]
    np.testing.assert_array_equal(R, np.broadcast_to(R[0], R.shape))
    assert np.linalg.norm(so3_log(R[0] @ exact[0, :3, :3].T)) > 1e-3
    # axis: the path's z axes, rolled about them by one angle
    np.testing.assert_allclose(axis.targets[:, :3, 2], exact[:, :3, 2], atol=1e-12)
    roll = np.einsum("kij,kjl->kil", exact[:, :3, :3].transpose(0, 2, 1), axis.targets[:, :3, :3])
    np.testing.assert_allclose(roll, np.broadcast_to(roll[0], roll.shape), atol=1e-12)
    assert abs(math.atan2(roll[0, 1, 0], roll[0, 0, 0])) > 1e-3
    # The reference path is exact for either task by its own score, and not as a full pose.
    for task, other in (("position", position), ("axis", axis)):
        run = run_case(Replay(case.q_reference), other)
        scored = summarise(robot, [run], task=task)
        assert scored.pos_worst < 1e-12 and scored.rot_worst < 1e-7
        assert summarise(robot, [run]).rot_worst > 1e-3
    with pytest.raises(InvalidParameter, match="unknown task"):
        task_case(case, "elbow")  # type: ignore[arg-type]


def test_summarise_needs_runs():
    with pytest.raises(InvalidParameter):
        summarise(robots.ur5(), [])
