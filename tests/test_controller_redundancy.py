"""The controller's redundancy stage: the null-space projection, the objectives, the foresight score."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robustik import robots
from robustik.controller.foresight import foresight_work_size, null_direction_into, score_into
from robustik.controller.lsq import AT_LOWER, AT_UPPER, FREE
from robustik.controller.redundancy import (
    LIMIT_BARRIER,
    MID_RANGE,
    POSTURE,
    null_space_step_into,
    null_work_size,
    objective_gradient_into,
    project_null_into,
)
from robustik.schemes import default_task_weights


def _dense_null_projection(G, free):
    """The projector onto the null space of the free columns, by SVD (zero rows and columns elsewhere)."""
    n = G.shape[1]
    P = np.zeros((n, n))
    idx = np.flatnonzero(free)
    GF = G[:, idx]
    _, s, Vt = np.linalg.svd(GF)
    rank = int(np.sum(s > 1e-12 * s[0]))
    N = Vt[rank:].T
    P[np.ix_(idx, idx)] = N @ N.T
    return P


@pytest.mark.parametrize("n", [7, 8, 9])
def test_the_projection_is_the_dense_null_space_projector(n, rng):
    for _ in range(50):
        G = rng.normal(size=(6, n))
        state = np.full(n, FREE, dtype=np.int64)
        held = rng.choice(n, size=rng.integers(0, n - 6), replace=False)
        state[held] = rng.choice([AT_LOWER, AT_UPPER], size=held.size)
        v = rng.normal(size=n)
        out = np.empty(n)
        free = project_null_into(
            G, state, v, out, np.empty(n, dtype=np.int64), np.empty(null_work_size(6, n))
        )
        assert free == n - held.size
        expected = _dense_null_projection(G, state == FREE) @ v
        np.testing.assert_allclose(out, expected, atol=1e-12)
        np.testing.assert_allclose(G @ out, 0.0, atol=1e-12)  # the task is not moved
        assert np.all(out[state != FREE] == 0.0)


def test_a_projection_on_the_kept_factor_is_the_dense_projection_of_its_vector(rng):
    # The controller projects two vectors on the null space of the same rows in a cycle (the last
    # step's self-motion, then the objective's gradient) and factors once: the second call on the
    # factor the first left gives the dense projection of its own vector.
    n = 7
    for _ in range(20):
        G = rng.normal(size=(6, n))
        state = np.full(n, FREE, dtype=np.int64)
        index, work = np.empty(n, dtype=np.int64), np.empty(null_work_size(6, n))
        out = np.empty(n)
        project_null_into(G, state, rng.normal(size=n), out, index, work)
        v = rng.normal(size=n)
        assert project_null_into(G, state, v, out, index, work, True) == n
        np.testing.assert_allclose(out, _dense_null_projection(G, state == FREE) @ v, atol=1e-12)


def test_no_null_space_without_more_free_joints_than_rows(rng):
    G = rng.normal(size=(6, 7))
    state = np.full(7, FREE, dtype=np.int64)
    state[2] = AT_UPPER
    out = np.full(7, np.nan)
    assert project_null_into(G, state, np.ones(7), out, np.empty(7, dtype=np.int64), np.empty(80)) == 6
    assert np.all(out == 0.0)


def test_a_null_space_step_stays_in_the_box_and_leaves_the_task(rng):
    n = 7
    for _ in range(50):
        G = rng.normal(size=(6, n))
        z = rng.uniform(-0.5, 0.5, n)
        zlo, zhi = z - rng.uniform(0.0, 0.3, n), z + rng.uniform(0.0, 0.3, n)
        state = np.full(n, FREE, dtype=np.int64)
        before = z.copy()
        direction = np.empty(n)
        grad = rng.normal(size=n)
        t = null_space_step_into(
            G,
            state,
            grad,
            0.5,
            z,
            zlo,
            zhi,
            direction,
            np.empty(n, dtype=np.int64),
            np.empty(null_work_size(6, n)),
        )
        assert 0.0 <= t <= 1.0
        assert np.all(z >= zlo) and np.all(z <= zhi)
        np.testing.assert_allclose(G @ (z - before), 0.0, atol=1e-12)
        # Downhill: the step's inner product with the gradient is not positive.
        assert grad @ (z - before) <= 1e-15


def _objective(kind, q, ref, lo, hi, margin):
    h = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (hi - lo), math.pi)
    if kind == POSTURE:
        return 0.5 * np.sum((q - ref) ** 2)
    if kind == MID_RANGE:
        return 0.5 * np.sum(((q - 0.5 * (lo + hi)) / h) ** 2)
    d = np.minimum(hi - q, q - lo)
    return 0.5 * np.sum(np.where(d < margin, (1 - np.maximum(d, 0) / margin) ** 2, 0.0))


@pytest.mark.parametrize("kind", [POSTURE, MID_RANGE, LIMIT_BARRIER])
def test_objective_gradients_match_finite_differences(kind, rng):
    robot = robots.panda()
    lo, hi = np.array(robot.lower), np.array(robot.upper)
    margin = 0.4
    grad = np.empty(robot.n)
    for _ in range(30):
        q = rng.uniform(lo + 0.01, hi - 0.01)
        q[0] = hi[0] - rng.uniform(0.01, 0.3)  # within the barrier of one limit
        ref = robot.random_q(rng)
        objective_gradient_into(kind, q, ref, lo, hi, margin, grad)
        h = 1e-6
        fd = np.array(
            [
                (
                    _objective(kind, q + h * e, ref, lo, hi, margin)
                    - _objective(kind, q - h * e, ref, lo, hi, margin)
                )
                / (2 * h)
                for e in np.eye(robot.n)
            ]
        )
        np.testing.assert_allclose(grad, fd, atol=1e-7)


def test_the_null_direction_is_unit_null_and_continuous(rng):
    robot = robots.panda()
    wx = default_task_weights(robot)
    n = robot.n
    work = np.empty(foresight_work_size(n))
    previous = np.zeros(n)  # after a reset: no direction yet
    out = np.empty(n)
    q = robot.mid_q() + 0.2
    for k in range(50):
        J = robot.jacobian(q)
        wq = rng.uniform(0.5, 1.0, n)
        assert null_direction_into(J, wx, wq, previous, out, np.empty(n), work)
        assert np.linalg.norm(out) == pytest.approx(1.0)
        np.testing.assert_allclose((wx[:, None] * J * wq) @ out, 0.0, atol=1e-12)
        if k > 0:
            assert out @ previous > 0.9  # the same direction and sign as the cycle before
        previous[:] = out
        q = q + 0.01 * rng.normal(size=n)


def _score(robot, q, velocity, wx, speed, accel, gamma, lam, width):
    """The foresight score of the module docstring, plainly."""
    G = wx[:, None] * robot.jacobian(q)
    pinv = np.linalg.pinv(G)
    qd = pinv @ (wx * velocity)
    towards = np.where(qd >= 0, robot.upper - q, q - robot.lower)
    v_eff = np.minimum(speed, np.sqrt(2 * accel * np.maximum(towards, 0)))
    need = np.max(np.abs(qd) / v_eff)
    task_speed = max(np.linalg.norm(wx * velocity), 0.05)
    worst = np.max(np.linalg.norm(pinv, axis=1) * task_speed / speed)
    d = np.minimum(robot.upper - q, q - robot.lower)
    barrier = np.sum(np.where(d < width, (1 - np.maximum(d, 0) / width) ** 2, 0.0))
    return need + gamma * worst + lam * barrier


def test_the_foresight_score_matches_its_definition(rng):
    robot = robots.panda()
    wx = default_task_weights(robot)
    speed = np.array(robot.max_speed)
    accel = speed / 0.1
    weights = np.array([0.25, 1.0, 0.3])
    work = np.empty(foresight_work_size(robot.n))
    for _ in range(30):
        q = robot.random_q(rng)
        velocity = rng.normal(size=6) * [0.2, 0.2, 0.2, 0.5, 0.5, 0.5]
        got = score_into(
            q, robot.jacobian(q), velocity, wx, robot.lower, robot.upper, speed, accel, weights,
            np.ones(robot.n), work, False,
        )  # fmt: skip
        assert got == pytest.approx(_score(robot, q, velocity, wx, speed, accel, 0.25, 1.0, 0.3), rel=1e-9)


def test_the_score_on_the_null_directions_factor_is_the_one_it_forms(rng):
    # With the probe the controller scores its configuration on the factor that the self-motion
    # stage's null_direction_into left in the work, where every joint weight is 1: bit for bit the
    # score that forms its own factor. With other weights that factor is another matrix's.
    robot = robots.panda()
    n = robot.n
    wx = default_task_weights(robot)
    speed = np.array(robot.max_speed)
    accel = speed / 0.1
    weights = np.array([0.25, 1.0, 0.3])
    ones = np.ones(n)
    differs = 0
    for trial in range(40):
        q = robot.random_q(rng)
        J = robot.jacobian(q)
        velocity = rng.normal(size=6) * [0.2, 0.2, 0.2, 0.5, 0.5, 0.5]
        args = (q, J, velocity, wx, robot.lower, robot.upper, speed, accel, weights, ones)
        own = score_into(*args, np.empty(foresight_work_size(n)), False)
        wq = ones if trial % 2 == 0 else rng.uniform(0.2, 1.0, n)
        work = np.empty(foresight_work_size(n))
        out = np.empty(n)
        assert null_direction_into(J, wx, wq, rng.normal(size=n), out, np.empty(n), work)
        shared = score_into(*args, work, True)
        if trial % 2 == 0:
            assert shared == own
        else:
            differs += shared != own
    assert differs == 20


@pytest.mark.parametrize("objective", ["posture", "mid"])
def test_a_controllers_objective_moves_the_arm_in_the_null_space_of_its_task(objective):
    # Without refinement an undamped step inside its box is the bounded task step plus the
    # objective's motion: J dq must equal the task step dx, so the objective's part is in the null
    # space of the task's Jacobian at the step's start. (Its projection reuses the factor that the
    # self-motion stage formed in the same cycle: a factor of other rows would move the task.)
    from robustik import Controller
    from robustik.controller.redundancy import MidRange, Posture

    robot = robots.get("panda")
    redundancy = Posture(gain=5.0) if objective == "posture" else MidRange(gain=5.0)
    ctrl = Controller(robot, redundancy=redundancy, refine=0)
    q0 = np.array([0.3, -0.4, 0.2, -1.9, 0.1, 1.6, 0.5])
    ctrl.reset(q0)
    T0 = robot.fk(q0)
    checked = moved = 0
    for i in range(300):
        T = T0.copy()
        a = 0.003 * i
        T[:3, 3] += 0.12 * np.array([math.sin(a), 1.0 - math.cos(a), 0.3 * math.sin(0.5 * a)])
        q_before = ctrl.q
        ctrl.step(T)
        record = ctrl.last
        if ctrl.flags or record.damping != 0.0:
            continue
        _, J = robot.fk_jacobian(q_before)
        np.testing.assert_allclose(J @ record.dq, record.dx, atol=1e-12)
        checked += 1
        moved += bool(np.linalg.norm(record.dq - np.linalg.pinv(J) @ record.dx) > 1e-6)
    assert checked > 200 and moved > 100, (checked, moved)
