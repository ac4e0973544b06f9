"""The controller's tasks, inputs and outputs: masked rows, the tool frame, any link, twists and the
clutch, sync and hold, velocity output and the allocation-free step.

Oracles: least-squares solves of the masked problem (numpy), scipy's matrix exponential for the
twist, Pinocchio's frame placements for a link of a URDF arm, the step bounds recomputed here.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from robustik import InvalidInput, InvalidParameter, robots
from robustik.controller import Controller
from robustik.spatial import pose_error, rotz, se3_exp, so3_exp, so3_log

POSITION = [1, 1, 1, 0, 0, 0]
POSITION_AXIS = [1, 1, 1, 1, 1, 0]  # tool frame: position and the tool's z axis, roll free
FREE = {"max_acceleration": np.inf, "redundancy": None}  # one step solves the linear problem


@pytest.fixture
def ur5():
    return robots.ur5()


Q_UR5 = np.radians([30, -70, 80, -60, 60, 20])


def _hat(xi):
    v, w = xi[:3], xi[3:]
    X = np.zeros((4, 4))
    X[:3, :3] = [[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]
    X[:3, 3] = v
    return X


def test_se3_exp_matches_the_matrix_exponential(rng):
    for scale in (1e-9, 1e-5, 0.3, 2.0):
        xi = scale * rng.normal(size=6)
        np.testing.assert_allclose(se3_exp(xi), scipy.linalg.expm(_hat(xi)), atol=1e-13)


def test_position_only_step_is_the_least_norm_solution_of_the_position_rows(ur5):
    """With refine=0 and no acceleration bound, one step solves J_p dq = e_p with least |dq|."""
    ctrl = Controller(ur5, task_mask=POSITION, refine=0, **FREE)
    ctrl.reset(Q_UR5)
    T0 = ur5.fk(Q_UR5)
    target = T0.copy()
    target[:3, 3] += [0.002, -0.001, 0.0015]
    target[:3, :3] = so3_exp([0.3, -0.2, 0.5]) @ T0[:3, :3]  # an orientation the task ignores
    q = ctrl.step(target)
    J = ur5.jacobian(Q_UR5)
    oracle = np.linalg.lstsq(J[:3], target[:3, 3] - T0[:3, 3], rcond=None)[0]
    np.testing.assert_allclose(q - Q_UR5, oracle, atol=1e-12)
    rec = ctrl.last
    np.testing.assert_array_equal(rec.task_mask, POSITION)
    np.testing.assert_array_equal(rec.task_error[3:], 0.0)
    np.testing.assert_allclose(rec.task_error[:3], target[:3, 3] - T0[:3, 3], atol=1e-15)


def test_weighted_rows_of_an_overdetermined_task_solve_the_weighted_least_squares():
    """A 5-joint arm and all six rows: the row weights set the compromise (numpy lstsq of W J, W e)."""
    robot = robots.get("so101")
    q0 = robot.mid_q() + 0.2
    mask = np.array([1.0, 1.0, 1.0, 0.3, 2.0, 0.7])
    ctrl = Controller(robot, task_mask=mask, refine=0, **FREE)
    ctrl.reset(q0)
    T0 = robot.fk(q0)
    target = T0 @ se3_exp([0.001, 0.002, -0.001, 0.003, -0.002, 0.004])
    q = ctrl.step(target)
    w = ctrl.scheme.wx * mask
    J = robot.jacobian(q0)
    e = pose_error(target, T0)
    oracle = np.linalg.lstsq(w[:, None] * J, w * e, rcond=None)[0]
    assert ctrl.last.damping == 0.0
    np.testing.assert_allclose(q - q0, oracle, atol=1e-10)


def test_position_and_tool_axis_leave_the_roll_free(ur5):
    """Tool frame, rows 0-4: the position and the tool's z axis converge; the roll is not touched."""
    ctrl = Controller(ur5, task_mask=POSITION_AXIS, task_frame="tool")
    ctrl.reset(Q_UR5)
    T0 = ur5.fk(Q_UR5)
    target = T0 @ rotz(0.4)  # the same position and z axis, rolled
    target[:3, 3] += [0.01, 0.0, -0.01]
    for _ in range(300):
        q = ctrl.step(target)
    T = ur5.fk(q)
    assert np.linalg.norm(T[:3, 3] - target[:3, 3]) < 1e-9
    assert math.acos(min(1.0, T[:3, 2] @ target[:3, 2])) < 1e-7
    roll = so3_log(T0[:3, :3].T @ T[:3, :3])[2]
    assert abs(roll) < 0.05  # the roll of 0.4 rad is not followed


@pytest.mark.parametrize("tool", [True, False])
@pytest.mark.parametrize("free", [0, 1, 2])
def test_a_free_rotation_axis_is_corrected_by_the_least_rotation(rng, tool, free):
    """The rotation error of a task with one rotation axis free: the least rotation (found by a
    search over the free turn, scipy) that brings the arm onto the target's family of poses."""
    from scipy.optimize import minimize_scalar

    from robustik.controller.task import free_axis_error_into

    mask = np.ones(6)
    mask[3 + free] = 0.0
    a = np.eye(3)[free]
    for trial in range(20):
        R = so3_exp(rng.normal(size=3))
        tilt = 3.0 if trial == 0 else rng.uniform(0.0, 2.5)  # (first: nearly turned over)
        Rt = so3_exp(rng.normal(size=3)) if trial % 2 else R @ so3_exp(tilt * np.cross(a, rng.normal(size=3)))
        T, Tt = np.eye(4), np.eye(4)
        T[:3, :3], Tt[:3, :3] = R, Rt

        def candidate(phi, R=R, Rt=Rt):  # the correction to the target turned by phi about the free axis
            turn = so3_exp(phi * a)
            return so3_log(R.T @ Rt @ turn) if tool else so3_log(turn @ Rt @ R.T)

        best = min(
            (
                minimize_scalar(
                    lambda p: np.linalg.norm(candidate(p)),
                    bounds=(c - 1.0, c + 1.0),
                    method="bounded",
                    options={"xatol": 1e-12},
                )
                for c in np.linspace(-math.pi, math.pi, 7)
            ),
            key=lambda r: r.fun,
        )
        et = np.full(6, 7.0)
        free_axis_error_into(T, Tt, tool, mask, et)
        np.testing.assert_allclose(et[3:], candidate(best.x), atol=1e-6)
        assert abs(et[3 + free]) < 1e-12 and np.all(et[:3] == 7.0)  # (the position rows untouched)
    # Two rotation rows free: log(E)'s rows as they were.
    et = np.full(6, 7.0)
    free_axis_error_into(T, Tt, tool, np.array([1, 1, 1, 0, 0, 1.0]), et)
    assert np.all(et == 7.0)


def test_the_roll_of_an_axis_task_does_not_slow_its_tracking(ur5):
    """Position and tool z axis along an exact path, the commands rolled by 3 rad: as exact as the
    same path unrolled (the roll in log(E)'s rows would turn each axis correction by 1.5 rad)."""
    q_path = Q_UR5 + np.outer(np.sin(np.linspace(0.0, 2 * math.pi, 300)), [0.3, -0.2, 0.25, 0.3, -0.3, 0.2])
    worst = {}
    for roll in (0.0, 3.0):
        ctrl = Controller(ur5, task_mask=POSITION_AXIS, task_frame="tool")
        ctrl.reset(q_path[0])
        err = []
        for q in q_path:
            target = ur5.fk(q) @ rotz(roll)
            T = ur5.fk(ctrl.step(target))
            err.append(
                max(np.linalg.norm(T[:3, 3] - target[:3, 3]), math.acos(min(1.0, T[:3, 2] @ target[:3, 2])))
            )
        worst[roll] = max(err)
    assert worst[3.0] <= 2 * worst[0.0] + 1e-9


def test_the_tool_frame_with_every_row_is_the_base_frame_task(ur5):
    a, b = Controller(ur5), Controller(ur5, task_frame="tool")
    a.reset(Q_UR5)
    b.reset(Q_UR5)
    T0 = ur5.fk(Q_UR5)
    for i in range(200):
        T = T0 @ se3_exp(0.05 * np.sin(0.02 * i) * np.array([1, -1, 0.5, 2, 1, -1]))
        np.testing.assert_allclose(a.step(T), b.step(T), atol=1e-12)


def test_a_mask_per_command_applies_to_that_command_only(ur5):
    ctrl = Controller(ur5)
    ctrl.reset(Q_UR5)
    T = ur5.fk(Q_UR5) @ se3_exp([0.001, 0, 0, 0, 0, 0.01])
    ctrl.step(T, mask=POSITION)
    np.testing.assert_array_equal(ctrl.last.task_mask, POSITION)
    ctrl.step(T)
    np.testing.assert_array_equal(ctrl.last.task_mask, np.ones(6))
    before = ctrl.state()
    huge, tiny = [1, 1, 1, 0, 0, 5.5e303], [1, 1, 1, 1e-9, 0, 0]  # beyond MASK_RANGE (a fuzz finding)
    for bad in ([1, 1, 1], [0] * 6, [1, 1, 1, -1, 0, 0], [1, 1, np.nan, 0, 0, 0], "position", huge, tiny):
        with pytest.raises(InvalidInput):
            ctrl.step(T, mask=bad)
        np.testing.assert_array_equal(ctrl.state().q, before.q)
    ctrl.step(T)
    np.testing.assert_array_equal(ctrl.last.task_mask, np.ones(6))


@pytest.mark.parametrize("edge", [None, 100.0])
def test_the_singular_values_follow_a_mask_that_changes_from_command_to_command(ur5, edge):
    """The conditioning scheme's singular values are those of the rows in the task at each step,
    also after a command with fewer rows (a regression: the SVD's warm start read its vectors
    from where a task of another size had left them, and stayed wrong). With the default edge the
    updates prove every value outside it and leave the SVD to the read; with an edge above them
    all, every update runs it."""
    from robustik.schemes import SingularValues

    if edge is None:
        scheme = SingularValues.conditioning(ur5)
    else:
        scheme = SingularValues(ur5, edge=edge, damping_max=1e-4, weight_min_singular=1.0)
    ctrl = Controller(ur5, scheme)
    ctrl.reset(Q_UR5)
    T0 = ur5.fk(Q_UR5)
    masks = [None] * 5 + [POSITION] * 5 + [None] * 5 + [[1, 1, 1, 1, 1, 0]] * 5 + [None] * 5
    for i, mask in enumerate(masks):
        q = ctrl.state().q.copy()
        T = T0 @ se3_exp(0.02 * np.sin(0.3 * i) * np.array([1, -1, 0.5, 2, 1, -1]))
        ctrl.step(T, mask=mask)
        rows = np.flatnonzero(np.ones(6) if mask is None else mask)
        expected = np.linalg.svd((scheme.wx[:, None] * ur5.jacobian(q))[rows], compute_uv=False)
        np.testing.assert_allclose(ctrl.last.distances[: rows.size], expected, rtol=1e-6)
        assert np.all(np.isnan(ctrl.last.distances[rows.size :]))


@pytest.mark.parametrize("bad", [[1, 1, 1], [0] * 6, [1, -1, 1, 1, 1, 1], [np.inf] * 6, [2e6] * 6])
def test_a_bad_task_mask_or_frame_or_link_is_refused(ur5, bad):
    with pytest.raises(InvalidParameter):
        Controller(ur5, task_mask=bad)
    with pytest.raises(InvalidParameter):
        Controller(ur5, task_frame="world")  # type: ignore[arg-type]
    with pytest.raises(InvalidParameter):
        Controller(ur5, link="no such link")


# --- any link ---------------------------------------------------------------------------------


def test_link_poses_match_pinocchio():
    pinocchio = pytest.importorskip("pinocchio")
    from robustik.robots.external import ARMS, example_robot_data_urdf

    path = example_robot_data_urdf(ARMS["panda"].urdf)
    robot = robots.get("urdf:panda")
    model = pinocchio.buildModelFromUrdf(str(path))
    data = model.createData()
    rng = np.random.default_rng(4)
    offset = np.eye(4)
    offset[:3, 3] = [0.02, -0.01, 0.05]
    for _ in range(5):
        q = robot.random_q(rng)
        full = np.zeros(model.nq)
        full[: robot.n] = q
        pinocchio.forwardKinematics(model, data, full)
        pinocchio.updateFramePlacements(model, data)
        for link in ("panda_link3", "panda_link5", "panda_link8", "panda_hand"):
            M = data.oMf[model.getFrameId(link)].homogeneous
            np.testing.assert_allclose(robot.link_pose(link, q), M, atol=1e-12)
            np.testing.assert_allclose(robot.link_pose(link, q, offset), M @ offset, atol=1e-12)


def test_link_jacobian_matches_finite_differences(ur5, rng):
    q = Q_UR5
    _, J = ur5.link_pose_jacobian("wrist_1_joint", q)
    assert np.all(J[:, 4:] == 0.0)  # the joints after the link do not move it
    h = 1e-6
    for j in range(ur5.n):
        dq = np.zeros(ur5.n)
        dq[j] = h
        plus, minus = ur5.link_pose("wrist_1_joint", q + dq), ur5.link_pose("wrist_1_joint", q - dq)
        fd = pose_error(plus, minus) / (2 * h)
        np.testing.assert_allclose(J[:, j], fd, atol=1e-8)


def test_a_link_of_the_chain_follows_its_command(ur5):
    ctrl = Controller(ur5, link="wrist_1_joint", task_mask=POSITION)
    ctrl.reset(Q_UR5)
    target = ur5.link_pose("wrist_1_joint", Q_UR5)
    target[:3, 3] += [0.03, -0.02, 0.01]
    for _ in range(300):
        q = ctrl.step(target)
    np.testing.assert_allclose(ur5.link_pose("wrist_1_joint", q)[:3, 3], target[:3, 3], atol=1e-9)
    assert np.all(np.abs(q - Q_UR5)[4:] < 1e-12)  # wrist joints untouched by a link before them


# --- twists and the clutch ---------------------------------------------------------------------


@pytest.mark.parametrize("frame", ["tool", "base", "aligned"])
def test_a_constant_twist_for_two_seconds_ends_at_its_exponential(ur5, frame):
    ctrl = Controller(ur5)
    ctrl.reset(Q_UR5)
    T0 = ur5.fk(Q_UR5)
    xi = np.array([0.02, -0.01, 0.015, 0.1, -0.05, 0.2])
    for _ in range(int(2 * ctrl.rate_hz)):
        q = ctrl.step_twist(xi, frame)
    if frame == "tool":
        expected = T0 @ scipy.linalg.expm(2 * _hat(xi))
    elif frame == "base":
        expected = scipy.linalg.expm(2 * _hat(xi)) @ T0
    else:
        expected = np.eye(4)
        expected[:3, :3] = so3_exp(2 * xi[3:]) @ T0[:3, :3]
        expected[:3, 3] = T0[:3, 3] + 2 * xi[:3]
    np.testing.assert_allclose(ctrl.commanded_pose(), expected, atol=1e-10)
    e = pose_error(expected, ur5.fk(q))
    assert np.linalg.norm(e[:3]) < 1e-4 and np.linalg.norm(e[3:]) < 1e-3


def test_a_bad_twist_is_refused_and_changes_nothing(ur5):
    ctrl = Controller(ur5)
    ctrl.reset(Q_UR5)
    for bad in ([1, 2, 3], [np.nan] * 6, "fast"):
        with pytest.raises(InvalidInput):
            ctrl.step_twist(bad)
    with pytest.raises(InvalidInput):
        ctrl.step_twist(np.zeros(6), "world")  # type: ignore[arg-type]
    np.testing.assert_array_equal(ctrl.q, Q_UR5)


def test_the_clutch_holds_and_resumes_without_a_jump(ur5):
    ctrl = Controller(ur5)
    ctrl.reset(Q_UR5)
    T0 = ur5.fk(Q_UR5)
    step_bound = ctrl.max_speed / ctrl.rate_hz
    device = T0.copy()
    qs = [Q_UR5]

    def move(dx, n):
        for _ in range(n):
            device[:3, 3] += dx
            qs.append(ctrl.step(device))

    move([1e-4, 0, 0], 100)  # following
    held = ctrl.commanded_pose()
    ctrl.clutch(False)
    move([0, 2e-3, 0], 100)  # the operator moves the device back 0.2 m: ignored
    np.testing.assert_allclose(ctrl.commanded_pose(), held, atol=1e-15)
    ctrl.clutch(True)
    move([0, 0, 1e-4], 100)  # resumes from where it was held
    expected = held.copy()
    expected[:3, 3] += [0, 0, 99e-4]  # the first command after engaging is the anchor
    np.testing.assert_allclose(ctrl.commanded_pose(), expected, atol=1e-12)
    steps = np.abs(np.diff(np.array(qs), axis=0))
    assert np.all(steps <= step_bound * (1 + 1e-9))


# --- sync and hold -----------------------------------------------------------------------------


def test_sync_keeps_the_state_and_the_first_step_is_within_the_bounds(ur5):
    ctrl = Controller(ur5)
    ctrl.reset(Q_UR5)
    T0 = ur5.fk(Q_UR5)
    for i in range(60):
        ctrl.step(T0 @ se3_exp(1e-4 * i * np.array([1, 0, 0, 0, 0, 1])))
    target = ctrl.commanded_pose()
    before = ctrl.state()
    ramps = np.array(ctrl.scheme.ramps)
    measured = before.q + 0.05
    ctrl.sync(measured)
    after = ctrl.state()
    np.testing.assert_array_equal(after.q, measured)
    np.testing.assert_array_equal(after.dq, before.dq)
    np.testing.assert_array_equal(np.array(ctrl.scheme.ramps), ramps)
    q = ctrl.step(target)
    dt = 1.0 / ctrl.rate_hz
    step = q - measured
    assert np.all(np.abs(step) <= ctrl.max_speed * dt * (1 + 1e-9))
    assert np.all(np.abs(step - before.dq) <= ctrl.max_acceleration * dt * dt * (1 + 1e-9))
    for _ in range(600):
        q = ctrl.step(target)
    e = pose_error(target, ur5.fk(q))
    assert np.linalg.norm(e) < 1e-9


def test_sync_accepts_a_joint_a_hair_outside_its_limits_and_the_command_goes_back_in(ur5):
    ctrl = Controller(ur5)
    q0 = np.array(ur5.mid_q())
    q0[1] = ur5.upper[1] - 0.001
    ctrl.reset(q0)
    outside = q0.copy()
    outside[1] = ur5.upper[1] + 0.01
    ctrl.sync(outside)
    q = ctrl.step(ur5.fk(q0))
    assert np.all(q <= ur5.upper) and np.all(q >= ur5.lower)
    outside[1] = ur5.upper[1] + 0.5
    with pytest.raises(InvalidInput):
        ctrl.sync(outside)
    for bad in ([0.0] * 3, [np.nan] * 6):
        with pytest.raises(InvalidInput):
            ctrl.sync(bad)


def test_hold_decelerates_within_the_acceleration_limits(ur5):
    ctrl = Controller(ur5)
    ctrl.reset(Q_UR5)
    T0 = ur5.fk(Q_UR5)
    for i in range(150):  # up to speed
        ctrl.step(T0 @ se3_exp(np.array([0.2, 0, 0.1, 0, 0, 0.8]) * i / 300.0))
    dt = 1.0 / ctrl.rate_hz
    delta = ctrl.max_acceleration * dt * dt
    dq = ctrl.state().dq
    assert np.max(np.abs(dq)) > 5 * np.max(delta)  # moving well above one cycle's change
    cycles, least = 0, int(np.max(np.abs(dq) / delta))  # the cycles the most loaded joint needs
    for _ in range(200):
        q = ctrl.hold()
        new = ctrl.state().dq
        assert np.all(np.abs(new - dq) <= delta * (1 + 1e-9))
        assert np.all(np.abs(new) <= np.abs(dq) + 1e-15)
        assert np.all((q >= ur5.lower) & (q <= ur5.upper))
        # The motion keeps its direction: each step is the last one scaled by one factor, and some
        # joint brakes at its full acceleration bound (the quickest such stop).
        if np.any(new != 0.0):
            f = np.dot(new, dq) / np.dot(dq, dq)
            np.testing.assert_allclose(new, f * dq, rtol=0.0, atol=1e-15)
            assert np.max(np.abs(new - dq) / delta) > 1.0 - 1e-9
            cycles += 1
        dq = new
    np.testing.assert_array_equal(dq, 0.0)
    assert cycles >= least
    np.testing.assert_allclose(ctrl.commanded_pose(), ur5.fk(q), atol=1e-12)


# --- outputs -----------------------------------------------------------------------------------


def test_step_into_matches_step_and_gives_the_velocity(ur5):
    a, b = Controller(ur5), Controller(ur5)
    a.reset(Q_UR5)
    b.reset(Q_UR5)
    out, vel = np.empty(ur5.n), np.empty(ur5.n)
    T0 = ur5.fk(Q_UR5)
    for i in range(50):
        T = T0 @ se3_exp(1e-3 * i * np.array([1, 0, 0, 0, 1, 0]))
        q = a.step(T)
        b.step_into(T, out, vel)
        np.testing.assert_array_equal(out, q)
        np.testing.assert_allclose(vel, a.state().dq * a.rate_hz, rtol=1e-15)
        np.testing.assert_allclose(a.velocity, vel, rtol=1e-15)
    for bad in (np.empty(ur5.n, dtype=np.float32), np.empty(ur5.n + 1), np.empty((ur5.n, 1))):
        with pytest.raises(InvalidInput):
            b.step_into(T0, bad)


def test_the_direct_call_of_the_compiled_step_matches_numbas_dispatch(ur5):
    """The controller calls its compiled step's entry point with its buffers' addresses; numba's
    dispatcher of the step that takes the arrays themselves is the reference."""
    from robustik.controller.step import control_cycle, control_cycle_at

    a, b = Controller(ur5), Controller(ur5)
    assert a._control_cycle is not control_cycle_at  # (the compiled version itself, not the dispatcher)

    def reference_step(T, address):
        return control_cycle(b._frames, T, *b._buffers)

    b._control_cycle = reference_step
    a.reset(Q_UR5)
    b.reset(Q_UR5)
    T0 = ur5.fk(Q_UR5)
    for i in range(60):
        T = T0 @ se3_exp(4e-3 * i * np.array([1, 0, -1, 0, 1, 0.5]))
        reference = T.copy()  # writable: a read-only one would compile the whole step a second time
        if i % 2:
            T.flags.writeable = False  # a read-only command: the step only reads it
        np.testing.assert_array_equal(a.step(T), b.step(reference))
        np.testing.assert_array_equal(a.state().dq_requested, b.state().dq_requested)
    with pytest.raises(InvalidInput):
        a.step(np.asfortranarray(T0 + 1.0))  # still checked before the call: not a rigid transform
    np.testing.assert_array_equal(a.q, b.q)


def _addresses(controller):
    # (each array from where it lives, not from the tuple the table was built from)
    ints, floats = controller.scheme.kernel
    frames = controller._frames
    table = [frames.ctypes.data, *frames.shape]
    for a in (controller._floats, controller._iscratch, ints, floats):
        table += [a.ctypes.data, a.shape[0]]
    return table


def test_the_step_finds_its_buffers_where_the_table_says_after_every_kind_of_input(ur5):
    """The compiled step takes its buffers by address: no input may replace one of them."""
    from robustik import schemes

    for scheme in (None, schemes.Paper(ur5)):
        c = Controller(ur5, scheme=scheme, task_mask=[1, 1, 1, 1, 1, 0.5])
        table = c._table.copy()
        assert list(table) == _addresses(c)
        c.reset(Q_UR5)
        T0 = ur5.fk(Q_UR5)
        c.step(T0)
        c.step(T0, mask=[1, 1, 1, 0, 0, 0])
        c.step_twist(np.array([0.01, 0, 0, 0, 0, 0.1]))
        c.clutch(False)
        c.step(T0)
        c.clutch(True)
        c.step(T0)
        c.sync(Q_UR5 + 0.01)
        c.hold()
        with pytest.raises(InvalidInput):
            c.step(np.full((4, 4), np.nan))
        c.reset(Q_UR5)
        c.step(T0)
        assert list(c._table) == list(table) == _addresses(c)


def test_the_address_table_refuses_arrays_the_step_cannot_read():
    from robustik.controller.step import address_table

    frames = np.zeros((3, 16))
    good = (np.zeros(5), np.zeros(4, dtype=np.int64), np.zeros(3, dtype=np.int64), np.zeros(2))
    table = address_table(frames, good)
    assert list(table[:3]) == [frames.ctypes.data, 3, 16]
    assert list(table[3:]) == [v for a in good for v in (a.ctypes.data, a.shape[0])]
    for bad_frames in (np.zeros((16, 3)).T, np.zeros((3, 16), dtype=np.float32), np.zeros(16)):
        with pytest.raises(TypeError):
            address_table(bad_frames, good)
    for i, bad in enumerate((np.zeros(10)[::2], np.zeros(4), np.zeros(3, dtype=np.int32), np.zeros((2, 1)))):
        buffers = list(good)
        buffers[i] = bad
        with pytest.raises(TypeError):
            address_table(frames, tuple(buffers))
    with pytest.raises(TypeError):
        address_table(frames, good[:3])


def test_without_the_compiler_the_controller_steps_as_compiled(ur5):
    """NUMBA_DISABLE_JIT=1 (debugging): the step runs as Python with its arrays, not their addresses."""
    import os
    import subprocess
    import sys

    q = ", ".join(repr(float(v)) for v in Q_UR5)
    code = (
        "import numpy as np; from robustik import robots, Controller; from robustik.spatial import se3_exp; "
        f"r = robots.ur5(); c = Controller(r); q0 = np.array([{q}]); c.reset(q0); T0 = r.fk(q0); "
        "out = [c.step(T0 @ se3_exp(0.01 * (i + 1) * np.array([1, 0, 0, 0, 0, 1.0]))) for i in range(3)]; "
        "print(repr(np.array(out).tolist()))"
    )
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    got = np.array(eval(done.stdout.strip()))
    c = Controller(ur5)
    c.reset(Q_UR5)
    T0 = ur5.fk(Q_UR5)
    expected = [c.step(T0 @ se3_exp(0.01 * (i + 1) * np.array([1, 0, 0, 0, 0, 1.0]))) for i in range(3)]
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
    assert not np.array_equal(expected[0], Q_UR5)


@pytest.mark.parametrize("scheme", ["default", "paper"])
def test_a_step_from_the_kept_kinematics_equals_one_from_new_kinematics(ur5, scheme):
    """The refinement's last evaluation, kept for the next cycle, gives the step that new ones give.

    The reference forgets the kept kinematics before every step (``q_kin`` NaN); the paper's scheme
    reads the joint axes too, which the refinement must then keep as well.
    """
    from robustik import schemes

    def build():
        return Controller(ur5, scheme=schemes.Paper(ur5)) if scheme == "paper" else Controller(ur5)

    a, b = build(), build()
    a.reset(Q_UR5)
    b.reset(Q_UR5)
    T0 = ur5.fk(Q_UR5)
    kept = 0
    for i in range(240):
        T = T0 @ se3_exp(0.05 * np.sin(0.005 * i * np.array([1, 2, 3, 4, 5, 6])))
        kept += np.array_equal(a._sc.q_kin, a.q)
        b._sc.q_kin[:] = np.nan
        if i == 100:
            np.testing.assert_array_equal(a.hold(), b.hold())
        elif i == 150:
            a.reset(a.q)  # the same configuration: what was kept is still right
            b.reset(b.q)
        else:
            np.testing.assert_array_equal(a.step(T), b.step(T))
            np.testing.assert_array_equal(a.state().dq_requested, b.state().dq_requested)
            np.testing.assert_array_equal(a.scheme.distances, b.scheme.distances)
    assert kept > 120  # (else this compares the new kinematics with themselves)


def test_a_controller_is_neither_copied_nor_pickled(ur5):
    """A copy would hold its state's views apart from its buffers (before: it stepped without moving)."""
    import copy
    import pickle

    c = Controller(ur5)
    c.reset(Q_UR5)
    for attempt in (pickle.dumps, copy.copy, copy.deepcopy):
        with pytest.raises(TypeError, match="cannot be copied or pickled"):
            attempt(c)
    q = c.step(ur5.fk(Q_UR5 + 0.01))  # the controller itself is untouched
    assert np.max(np.abs(q - Q_UR5)) > 0.0


def _locked(robot, j):
    """``robot`` with joint j fixed at 0 (its origin folded into the next joint's)."""
    import dataclasses

    from robustik import Robot

    js = list(robot.joints)
    js[j + 1] = dataclasses.replace(js[j + 1], origin=js[j].origin @ js[j + 1].origin)
    del js[j]
    return Robot(js, tip=robot.tip, name=f"{robot.name}-locked")


def test_a_structural_zero_of_the_task_is_not_watched(rng):
    """A 5-joint arm whose last joint rolls about the tool's z axis: in a task of the position and
    that axis its column is zero at every configuration. The default scheme watches the other four
    singular values (numpy's SVD of the tool-frame rows is the oracle), and along an exact path the
    step is undamped and exact."""
    arm = _locked(robots.ur5(), 3)
    ctrl = Controller(arm, task_mask=POSITION_AXIS, task_frame="tool")
    assert len(ctrl.scheme.region_names) == 4
    assert len(Controller(arm).scheme.region_names) == 5  # the full pose has no structural zero
    from robustik.schemes import SingularValues

    for bad in (0, 6, 2.5, "4", True):
        with pytest.raises(InvalidParameter, match="regions"):
            SingularValues(arm, edge=0.1, regions=bad)
    for q in arm.random_q(rng, 5):
        T, J = arm.fk_jacobian(q)
        R = T[:3, :3]
        s = np.linalg.svd(np.vstack([R.T @ J[:3], R.T @ J[3 : 5 + 1]])[:5], compute_uv=False)
        assert s[4] < 1e-12 * s[0] and s[3] > 1e-6 * s[0]
    q0 = arm.mid_q() + 0.3
    path = q0 + np.outer(0.5 - 0.5 * np.cos(np.linspace(0.0, 2 * math.pi, 600)), [0.2, -0.15, 0.2, 0.2, 0.3])
    ctrl.reset(path[0])
    for q in path:
        target = arm.fk(q) @ rotz(0.7)
        T = arm.fk(ctrl.step(target))
        assert ctrl.last.damping == 0.0
        assert np.linalg.norm(T[:3, 3] - target[:3, 3]) < 1e-9
