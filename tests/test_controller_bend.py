"""The step's bend: the task motion beyond its linear model, measured and predicted.

Oracles: the kinematics at the two ends of each step (``Robot.fk``, ``Robot.jacobian``), and the
error of each command after its step measured by those kinematics, not by the controller.
"""

from __future__ import annotations

import numpy as np

from robustik import robots
from robustik.controller import Controller
from robustik.spatial import so3_log

Q0 = np.radians([30, -70, 80, -60, 60, 20])  # a UR5 well away from its singularities and limits
TOL = 1e-9  # the refinement's tolerance [m and rad]


def _smooth_path(robot, q0: np.ndarray, steps: int = 600, rate: float = 300.0) -> np.ndarray:
    """FK of a slow joint-space wiggle from rest (2 s at 300 Hz), exactly reachable."""
    t = np.arange(steps) / rate
    Q = q0 + 0.15 * np.sin(np.pi * 0.25 * t**2)[:, None] * np.array([1, -0.5, 0.7, 1, -1, 0.5])
    return robot.fk(Q)


def _part_way(steps: int) -> tuple[Controller, np.ndarray]:
    """A UR5's controller after the first ``steps`` commands of the smooth path, and the path."""
    robot = robots.ur5()
    ctrl = Controller(robot)
    ctrl.reset(Q0)
    targets = _smooth_path(robot, Q0)
    for T in targets[:steps]:
        ctrl.step(T)
    return ctrl, targets


def test_the_bend_is_the_task_motion_beyond_its_linear_model():
    robot = robots.ur5()
    ctrl = Controller(robot)
    ctrl.reset(Q0)
    measured = 0
    for T in _smooth_path(robot, Q0):
        q0 = ctrl.q.copy()
        ctrl.step(T)
        bend = ctrl.state().bend
        if bend is None:
            continue
        measured += 1
        dq = ctrl.q - q0
        T0, T1 = robot.fk(q0), robot.fk(ctrl.q)
        motion = np.concatenate([T1[:3, 3] - T0[:3, 3], so3_log(T1[:3, :3] @ T0[:3, :3].T)])
        expected = motion - robot.jacobian(q0) @ dq
        # The bend is measured against the command, which the step reaches to within TOL.
        np.testing.assert_allclose(bend, expected, rtol=0, atol=2 * TOL)
        # Second order: far below the step's own motion (about |dq|^2 times the curvature).
        if np.linalg.norm(motion) > 1e-6:
            assert np.linalg.norm(bend) < 0.1 * np.linalg.norm(motion)
    assert measured > 500  # every exact step but the first ones (the path starts from rest)


def test_on_a_smooth_command_the_predicted_bend_spares_the_newton_step():
    robot = robots.ur5()
    ctrl = Controller(robot)
    ctrl.reset(Q0)
    spared = exact = 0
    for T in _smooth_path(robot, Q0):
        q = ctrl.step(T)
        rec = ctrl.last
        if rec.converged:
            exact += 1
            spared += rec.refined == 0
        # Where the step says it converged, the kinematics agree: within TOL of the command.
        if rec.converged:
            Tq = robot.fk(q)
            assert np.linalg.norm(Tq[:3, 3] - T[:3, 3]) < TOL
            assert np.linalg.norm(so3_log(T[:3, :3] @ Tq[:3, :3].T)) < TOL
    assert exact > 550
    # Without the prediction a step from the linear model errs 1e-6 to 1e-5 and needs a Newton
    # step; with it most of this path's steps need none.
    assert spared > 0.5 * exact


def test_the_first_step_of_new_rows_is_not_predicted_from_other_rows():
    ctrl, targets = _part_way(300)
    assert ctrl.state().bend is not None and ctrl.state().bend.shape == (6,)
    position = [1, 1, 1, 0, 0, 0]
    ctrl.step(targets[300], mask=position)
    # A bend of the six rows is not one of the three: this step is the linear model's, refined.
    assert ctrl.last.converged and ctrl.last.refined >= 1
    assert ctrl.state().bend.shape == (3,)
    spared = 0
    for T in targets[301:400]:
        ctrl.step(T, mask=position)
        spared += ctrl.last.converged and ctrl.last.refined == 0
    assert spared > 50  # and from the next steps on, the three rows' own bends are


def test_a_reset_a_sync_and_a_hold_forget_the_bend():
    ctrl, targets = _part_way(200)
    assert ctrl.state().bend is not None
    ctrl.reset(Q0)
    assert ctrl.state().bend is None
    ctrl, targets = _part_way(200)
    ctrl.sync(ctrl.q + 0.01)
    assert ctrl.state().bend is None
    ctrl.step(targets[200])  # after a sync the error is split off: no bend of a step to the command
    assert ctrl.state().bend is None
    ctrl, targets = _part_way(200)
    assert ctrl.state().bend is not None
    ctrl.hold()
    assert ctrl.state().bend is None


def test_a_bend_of_other_rows_is_not_applied():
    # Two controllers in lockstep; at the change of rows one of them has its bends cleared: the
    # other's stale six-row bend must change nothing, bit for bit.
    from robustik.controller import step as kernel

    (a, targets), (b, _) = _part_way(300), _part_way(300)
    assert a.state().bend is not None
    b._st.memory[kernel.M_BENDS] = 0.0
    position = [1, 1, 1, 0, 0, 0]
    np.testing.assert_array_equal(a.step(targets[300], mask=position), b.step(targets[300], mask=position))


def test_a_step_not_aimed_at_the_command_itself_forgets_the_bend():
    ctrl, targets = _part_way(300)
    assert ctrl.state().bend is not None
    far = targets[300].copy()
    far[:3, 3] += (0.3, 0.0, 0.0)  # far beyond one step: the task step is shortened
    ctrl.step(far)
    assert ctrl.last.task_bounded
    assert ctrl.state().bend is None


def test_the_foresight_slope_ramps_between_its_scores():
    # A redundant arm: the slope in use changes by the same amount every cycle between two scores
    # (a ramp to each new estimate), so the self-motion's speed changes linearly between them.
    from robustik.controller import step as kernel
    from robustik.controller.foresight import P_PHASE

    robot = robots.panda()
    q0 = np.array([0.1, -0.4, 0.2, -2.0, 0.1, 1.8, 0.6])
    ctrl = Controller(robot)
    ctrl.reset(q0)
    t = np.arange(600) / 300.0
    Q = q0 + 0.2 * np.sin(np.pi * 0.25 * t**2)[:, None] * np.array([1, -0.5, 0.7, 1, -1, 0.5, 0.8])
    slopes, fresh = [], []
    for T in robot.fk(Q):
        count = int(ctrl._st.probe[robot.n + P_PHASE])
        ctrl.step(T)
        fresh.append(count % kernel._SLOPE_CYCLES == 0)
        slopes.append(ctrl._sc.out[kernel.O_BEST])
    change = np.diff(slopes)
    scale = np.max(np.abs(change))
    assert scale > 0.0  # the slope moves
    bent = [abs(change[i] - change[i - 1]) > 1e-12 * scale for i in range(1, len(change))]
    kept = [not b for i, b in enumerate(bent) if not fresh[i + 2]]
    assert all(kept) and len(kept) > 400
    turned = sum(b for i, b in enumerate(bent) if fresh[i + 2])
    assert turned > 50  # and each score sets a new ramp
