"""The controller: exact tracking, safety (limits, speeds, accelerations, NaN), rejected commands.

The bounded solve (the default) and the paper's scaled method (``solve="scaled"``) are both covered;
the stages have their own tests (test_controller_lsq, test_controller_bounds,
test_controller_redundancy).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from robustik import InvalidInput, InvalidParameter, Joint, Robot, robots
from robustik.controller import RECOVERING, Controller
from robustik.controller.core import MIN_RATE
from robustik.schemes import Constant, Paper, SingularValues, Undamped
from robustik.spatial import rotz, so3_exp, transl


def _interpolate(T0: np.ndarray, T1: np.ndarray, s: float) -> np.ndarray:
    from robustik.spatial import so3_log

    T = np.eye(4)
    T[:3, 3] = (1 - s) * T0[:3, 3] + s * T1[:3, 3]
    w = so3_log(T1[:3, :3] @ T0[:3, :3].T)
    T[:3, :3] = so3_exp(s * w) @ T0[:3, :3]
    return T


# Configurations well away from every singularity region and joint limit of each robot.
NOMINAL = {
    "puma560": np.radians([10, 30, -60, 10, 45, 10]),
    "ur5": np.radians([30, -70, 80, -60, 60, 20]),
}


# The paper's method (one solve scaled to the speed limits), for the tests of its scaling, budget and
# braking.
SCALED = {"solve": "scaled"}


@pytest.mark.parametrize("solve", ["bounded", "scaled"])
@pytest.mark.parametrize("name", sorted(NOMINAL))
def test_exact_tracking_away_from_singularities(name, solve):
    robot = robots.get(name)
    ctrl = Controller(robot, scheme=Paper(robot), solve=solve)
    q0 = NOMINAL[name]
    ctrl.reset(q0)
    # A smooth path from rest: FK of a slow joint-space wiggle, 2 s at 300 Hz.
    t = np.arange(600) / 300.0
    Q = q0 + 0.15 * np.sin(np.pi * 0.25 * t**2)[:, None] * np.array([1, -0.5, 0.7, 1, -1, 0.5])
    targets = robot.fk(Q)
    for T in targets:
        q = ctrl.step(T)
        rec = ctrl.last
        assert rec.damping == 0.0
        np.testing.assert_array_equal(rec.joint_weights, np.ones(robot.n))
        assert not (rec.speed_limited or rec.limit_clamped or rec.task_bounded)
        # Exact to the refinement's tolerance (1e-9 m and rad), the step's own check of its end
        # (the bounded solve's steps predict their bend, which may leave them anywhere below it;
        # the literal method's are refined by Newton steps alone, to rounding).
        if solve == "bounded":
            np.testing.assert_allclose(robot.fk(q), T, rtol=0, atol=1e-9)
        else:
            np.testing.assert_allclose(robot.fk(q), T, atol=1e-12)


def test_single_solve_is_exact_without_refinement():
    robot = robots.puma560()
    ctrl = Controller(robot, refine=0, **SCALED)
    q0 = NOMINAL["puma560"]
    ctrl.reset(q0)
    T = robot.fk(q0 + 1e-3)
    ctrl.step(T)
    rec = ctrl.last
    # One linearised solve: J dq = dx exactly, the pose error is second order.
    J = robot.jacobian(q0)
    np.testing.assert_allclose(J @ rec.dq, rec.dx, atol=1e-12)
    assert rec.refined == 0


@pytest.mark.parametrize(
    "bad",
    [
        np.full((4, 4), np.nan),
        np.eye(3),
        np.eye(4)[:3],
        np.diag([1.0, 1.0, 2.0, 1.0]),
        np.diag([1.0, 1.0, -1.0, 1.0]),
        np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0.1, 0, 0, 1.0]]),
        transl(1e7, 0, 0),
        [[1, 0, 0, math.inf], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
        "not a pose",
        None,
    ],
)
def test_rejected_command_leaves_state_unchanged(bad):
    robot = robots.puma560()
    ctrl = Controller(robot)
    ctrl.reset(NOMINAL["puma560"])
    T = robot.fk(NOMINAL["puma560"] + 0.01)
    ctrl.step(T)
    before = ctrl.last
    ramps = np.array(ctrl.scheme.ramps)
    with pytest.raises(InvalidInput):
        ctrl.step(bad)
    after = ctrl.last
    for field in ("q", "dq", "dq_requested", "dx", "error", "joint_weights", "ramps"):
        np.testing.assert_array_equal(getattr(before, field), getattr(after, field))
    np.testing.assert_array_equal(ramps, ctrl.scheme.ramps)


def test_step_returns_a_copy_and_requires_reset():
    robot = robots.ur5()
    ctrl = Controller(robot)
    with pytest.raises(InvalidInput, match="reset"):
        ctrl.step(np.eye(4))
    ctrl.reset(NOMINAL["ur5"])
    q = ctrl.step(robot.fk(NOMINAL["ur5"]))
    q[:] = 100.0
    assert np.all(ctrl.q < 10.0)


def test_reset_validates():
    robot = robots.puma560()
    ctrl = Controller(robot)
    with pytest.raises(InvalidInput, match="shape"):
        ctrl.reset(np.zeros(5))
    with pytest.raises(InvalidInput, match="NaN"):
        ctrl.reset([0, 0, 0, math.nan, 0, 0])
    with pytest.raises(InvalidInput, match="limits"):
        ctrl.reset(np.radians([170, 0, 0, 0, 0, 0]))


def test_parameters_are_validated():
    robot = robots.puma560()
    with pytest.raises(InvalidParameter):
        Controller(robot, rate_hz=0)
    with pytest.raises(InvalidParameter):
        Controller(robot, max_speed=[1, 2, 3])
    with pytest.raises(InvalidParameter):
        Controller(robot, refine=-1)
    with pytest.raises(InvalidParameter):
        Controller(robot, max_linear_speed=math.nan)
    for budget in (0.0, -0.5, 1.5, math.nan, "0.9", True):
        with pytest.raises(InvalidParameter):
            Controller(robot, correction_budget=budget)
    # Not a number: the project's error, not a TypeError from deep inside. (None is the default of
    # the tip-speed bounds and means no braking for correction_brake_time.)
    for option in ("rate_hz", "max_linear_speed", "max_angular_speed", "correction_brake_time", "refine"):
        nullable = option in ("max_linear_speed", "max_angular_speed", "correction_brake_time")
        for bad in ("fast", "0.1" if nullable else None, True):
            with pytest.raises(InvalidParameter, match=option):
                Controller(robot, **{option: bad})
    for bad in (0.0, -1.0, math.nan, [1.0, 2.0], "fast"):
        with pytest.raises(InvalidParameter, match="max_acceleration"):
            Controller(robot, max_acceleration=bad)
    with pytest.raises(InvalidParameter, match="max_speed"):
        Controller(robot, max_speed="fast")
    with pytest.raises(InvalidParameter, match="solve"):
        Controller(robot, solve="fast")  # type: ignore[arg-type]
    with pytest.raises(InvalidParameter, match="redundancy"):
        Controller(robot, redundancy="posture")  # type: ignore[arg-type]
    for bad in (math.inf, math.nan, 1.5):
        with pytest.raises(InvalidParameter, match="refine"):
            Controller(robot, refine=bad)


def test_correction_budget_keeps_the_request_within_the_limits():
    robot = robots.ur5()
    q0 = NOMINAL["ur5"]
    far = robot.fk(q0 + 0.5)  # an error to correct, not the command's motion (no previous command)
    # Only the budget bounds the step.
    wide = {"max_linear_speed": 100.0, "max_angular_speed": 100.0, **SCALED}
    free = Controller(robot, scheme=Constant(robot, 0.0), correction_budget=None, **wide)
    free.reset(q0)
    free.step(far)
    ratio = np.max(np.abs(free.last.dq_requested) / (free.max_speed * free.dt))
    assert ratio > 1.0 and free.last.speed_limited  # without the budget the safety layer scales it
    for budget in (0.9, 0.3):
        ctrl = Controller(robot, scheme=Constant(robot, 0.0), correction_budget=budget, **wide)
        ctrl.reset(q0)
        ctrl.step(far)
        rec = ctrl.last
        ratio = np.abs(rec.dq_requested) / (ctrl.max_speed * ctrl.dt)
        assert np.max(ratio) == pytest.approx(budget, rel=1e-12)  # the binding joint at the budget
        assert rec.task_bounded and not rec.speed_limited
        # The correction is the same direction, shortened in task space: dx = s * (the bounded error).
        s = np.linalg.norm(rec.dx) / np.linalg.norm(free.last.dx)
        np.testing.assert_allclose(rec.dx, s * free.last.dx, atol=1e-15)
        assert 0.0 < s < 1.0
        np.testing.assert_allclose(robot.jacobian(q0) @ rec.dq_requested, rec.dx, atol=1e-12)
        # Refined within the cycle onto its intermediate reference pose: T moved by dx exactly.
        assert rec.refined >= 1
        T0 = robot.fk(q0)
        reference = np.eye(4)
        reference[:3, :3] = so3_exp(rec.dx[3:]) @ T0[:3, :3]
        reference[:3, 3] = T0[:3, 3] + rec.dx[:3]
        np.testing.assert_allclose(robot.fk(rec.q), reference, atol=1e-12)
        assert np.all(np.abs(rec.dq) <= ctrl.max_speed * ctrl.dt * (1 + 1e-12))


def test_command_motion_is_fed_forward_and_the_correction_budgeted():
    robot = robots.ur5()
    q0 = NOMINAL["ur5"]
    wide = {"max_linear_speed": 100.0, "max_angular_speed": 100.0, **SCALED}  # only the budget bounds it
    ctrl = Controller(robot, scheme=Constant(robot, 0.0), correction_budget=0.5, **wide)
    ctrl.reset(q0)
    T1 = transl(0.1, 0.0, 0.0) @ robot.fk(q0)  # 0.1 m away: a large error after the first step
    ctrl.step(T1)
    T2 = transl(0.0, 0.0, 0.5 * ctrl.dt) @ T1  # the command moves at 0.5 m/s along z
    ctrl.step(T2)
    rec = ctrl.last
    f = np.array([0.0, 0.0, 0.5 * ctrl.dt, 0.0, 0.0, 0.0])  # the command's motion over the cycle
    r = rec.error - f  # what was left from before
    s = (rec.dx - f) @ r / (r @ r)
    np.testing.assert_allclose(rec.dx, f + s * r, atol=1e-15)  # the motion in full, r scaled
    assert 0.0 < s < 1.0 and rec.task_bounded
    assert np.max(np.abs(rec.dq_requested) / (ctrl.max_speed * ctrl.dt)) == pytest.approx(0.5, rel=1e-12)
    # A reset forgets the previous command: the same command after a reset is all correction.
    ctrl.reset(q0)
    ctrl.step(T2)
    np.testing.assert_allclose(robot.jacobian(q0) @ ctrl.last.dq_requested, ctrl.last.dx, atol=1e-12)
    assert np.linalg.norm(ctrl.last.dx[:3]) < np.linalg.norm(rec.dx[:3])


def test_budget_never_slows_the_command_motion_itself():
    # A command moving faster than the joints allow: the budget takes nothing from the motion (the
    # safety layer scales it, as without a budget), only the correction is held back.
    robot = robots.puma560()
    q0 = NOMINAL["puma560"]
    requested = []
    for budget in (None, 0.9):
        ctrl = Controller(
            robot,
            scheme=Constant(robot, 0.0),
            correction_budget=budget,
            max_linear_speed=100.0,
            max_angular_speed=100.0,
            **SCALED,
        )
        ctrl.reset(q0)
        ctrl.step(robot.fk(q0))
        ctrl.step(robot.fk(q0 + 3.0 * ctrl.max_speed * ctrl.dt))  # three times the speed limits
        rec = ctrl.last
        assert rec.speed_limited and not rec.task_bounded
        requested.append(rec.dq_requested)
    np.testing.assert_array_equal(requested[0], requested[1])
    assert np.all(np.abs(requested[1]) > 2.5 * ctrl.max_speed * ctrl.dt)


def test_far_command_is_speed_limited_with_direction_kept():
    robot = robots.ur5()
    ctrl = Controller(
        robot,
        scheme=Constant(robot, 0.0),
        max_linear_speed=100.0,
        max_angular_speed=100.0,
        correction_budget=None,
        **SCALED,
    )
    ctrl.reset(NOMINAL["ur5"])
    ctrl.step(robot.fk(NOMINAL["ur5"] + 0.5))
    rec = ctrl.last
    assert rec.speed_limited
    speed = np.abs(rec.dq) / ctrl.dt
    assert np.max(speed / ctrl.max_speed) == pytest.approx(1.0)
    cos = rec.dq @ rec.dq_requested / np.linalg.norm(rec.dq) / np.linalg.norm(rec.dq_requested)
    assert cos == pytest.approx(1.0, abs=1e-12)


def test_task_step_is_bounded():
    robot = robots.puma560()
    ctrl = Controller(robot, max_linear_speed=0.3, correction_budget=None, **SCALED)
    q0 = NOMINAL["puma560"]
    ctrl.reset(q0)
    T = robot.fk(q0)
    ctrl.step(transl(0.5, 0, 0) @ T)
    rec = ctrl.last
    assert rec.task_bounded
    assert np.linalg.norm(rec.dx[:3]) == pytest.approx(0.3 * ctrl.dt)
    assert rec.pos_error == pytest.approx(0.5)


def test_scheme_diagnostics_are_current_after_a_step():
    robot = robots.puma560()
    ctrl = Controller(robot, scheme=Paper(robot))
    q0 = np.radians([0, 45, -40, 5, 3, 0])  # inside the wrist region
    ctrl.reset(q0)
    ctrl.step(robot.fk(q0))
    assert ctrl.damping > 0.0
    assert ctrl.scheme.damping == ctrl.damping == ctrl.last.damping
    assert ctrl.last.distances[0] == pytest.approx(math.radians(3.0), abs=1e-9)


def test_continuous_joint_never_jumps():
    robot = Robot(
        [
            Joint("spin", "continuous", np.eye(4), np.array([0, 0, 1.0]), max_speed=3.0),
            Joint("lift", "revolute", transl(0, 0, 0.3), np.array([0, 1.0, 0]), -2, 2, max_speed=3.0),
        ],
        tip=transl(0.5, 0, 0),
    )
    ctrl = Controller(robot, scheme=Constant(robot, 1e-4), rate_hz=100)
    ctrl.reset([0.0, 0.3])
    T0 = robot.fk([0.0, 0.3])
    previous = ctrl.q
    for k in range(1, 1500):  # three turns of the command about z
        q = ctrl.step(rotz(k * 3 * 2 * math.pi / 1500) @ T0)
        assert np.all(np.abs(q - previous) <= 3.0 * ctrl.dt + 1e-12)
        previous = q
    assert previous[0] > 5 * math.pi  # unwrapped, not folded back into [-pi, pi]


ROBOT_NAMES = sorted(robots.ROBOTS)
_CONTROLLERS: dict[str, Controller] = {}


def _controller(name: str) -> Controller:
    if name not in _CONTROLLERS:
        _CONTROLLERS[name] = Controller(robots.get(name))
    return _CONTROLLERS[name]


def _command(draw: st.DrawFn, robot: Robot, rng: np.random.Generator) -> object:
    kind = draw(st.sampled_from(["reachable", "far", "near", "nan", "inf", "scaled", "shape", "mirror"]))
    T = robot.fk(robot.random_q(rng))
    if kind == "far":
        T[:3, 3] *= draw(st.floats(1.5, 1e5))
    elif kind == "near":
        T[:3, 3] += rng.normal(0, 0.05, 3)
    elif kind == "nan":
        T[draw(st.integers(0, 3)), draw(st.integers(0, 3))] = math.nan
    elif kind == "inf":
        T[draw(st.integers(0, 2)), 3] = -math.inf
    elif kind == "scaled":
        T[:3, :3] *= draw(st.floats(1.01, 3.0))
    elif kind == "shape":
        return T[:3]
    elif kind == "mirror":
        T[:3, 0] *= -1
    return T


@st.composite
def _episode(draw: st.DrawFn) -> tuple[str, int, list[object]]:
    name = draw(st.sampled_from(ROBOT_NAMES))
    seed = draw(st.integers(0, 2**32 - 1))
    robot = _controller(name).robot
    rng = np.random.default_rng(seed)
    commands = [_command(draw, robot, rng) for _ in range(8)]
    return name, seed, commands


@settings(max_examples=1300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_episode())
def test_property_outputs_are_safe_and_rejections_change_nothing(episode):
    # 1300 episodes x 8 commands: over 10,000 commands per run, valid and invalid mixed.
    name, seed, commands = episode
    ctrl = _controller(name)
    robot = ctrl.robot
    rng = np.random.default_rng(seed)
    ctrl.reset(robot.random_q(rng))
    previous = np.zeros(robot.n)
    for T in commands:
        before = ctrl.q
        ramps = np.array(ctrl.scheme.ramps)
        try:
            q = ctrl.step(T)
        except InvalidInput:
            np.testing.assert_array_equal(ctrl.q, before)
            np.testing.assert_array_equal(ctrl.scheme.ramps, ramps)
            previous = ctrl.state().dq
            continue
        assert np.all(np.isfinite(q))
        assert np.all(q >= robot.lower) and np.all(q <= robot.upper)
        assert np.all(np.abs(q - before) <= ctrl.max_speed * ctrl.dt * (1 + 1e-12))
        step = q - before
        assert np.all(np.abs(step - previous) <= ctrl.max_acceleration * ctrl.dt**2 * (1 + 1e-9) + 1e-15)
        previous = step


def test_default_scheme_damps_for_conditioning_only():
    for robot in (robots.puma560(), robots.planar((1.0, 0.5))):
        scheme = Controller(robot).scheme
        assert isinstance(scheme, SingularValues)
        assert scheme.damping_max == pytest.approx(scheme.edge**2)
        assert scheme.weight_min_singular == 1.0


def test_undamped_at_exact_singularity_stays_finite():
    robot = robots.puma560()
    ctrl = Controller(robot, scheme=Undamped(robot))
    q0 = np.radians([0, 45, -40, 10, 0.0, 0])  # q5 = 0: wrist singular
    ctrl.reset(q0)
    q = ctrl.step(robot.fk(q0 + np.radians([0, 0, 0, 5, 1, 0])))
    assert np.all(np.isfinite(q)) and robot.within_limits(q)


@pytest.mark.parametrize("offset", ["position", "rotation"])
@pytest.mark.parametrize("name", sorted(NOMINAL))
def test_correction_comes_to_rest_with_bounded_deceleration(name, offset):
    # A command held 6 cm (or 0.4 rad) from the arm: the correction runs at the bounds and the
    # budget, then brakes. With braking every joint slows at most about max_speed / brake_time
    # (twice that in the last cycle, which makes a remaining motion below 2 a dt^2 at once); without
    # it the joints stop from their correction speed within a cycle.
    robot = robots.get(name)
    q0 = NOMINAL[name]
    T0 = robot.fk(q0)
    target = T0.copy()
    if offset == "position":
        target[:3, 3] += (-0.06, 0.02, -0.01)  # inwards, away from the stretched arm
    else:
        target[:3, :3] = T0[:3, :3] @ so3_exp(np.array([0.0, 0.4, 0.1]))
    peaks = {}
    for brake_time in (0.1, None):
        ctrl = Controller(robot, correction_brake_time=brake_time, **SCALED)
        ctrl.reset(q0)
        ctrl.step(T0)  # at rest on the spot: the held command is then all correction
        qs = [ctrl.q]
        for _ in range(300):
            qs.append(ctrl.step(target))
        v = np.diff(np.array(qs), axis=0) / ctrl.dt
        a = np.diff(v, axis=0) / ctrl.dt
        # The first step is the command's jump (fed forward, speed-scaled); the correction follows.
        fastest = 2 + int(np.argmax(np.max(np.abs(v[2:]) / ctrl.max_speed, axis=1)))
        decel = -a[fastest:] * np.sign(v[fastest:-1])  # > 0 where a joint slows
        peaks[brake_time] = float(np.max(decel / ctrl.max_speed))  # [1/s]
        np.testing.assert_allclose(robot.fk(qs[-1]), target, atol=1e-9)  # the error is gone
        assert np.max(np.abs(v[-20:])) < 1e-9  # and the arm at rest
    assert peaks[0.1] <= 2.0 / 0.1 * 1.05  # measured 15.3-20.0 / s
    assert peaks[None] > 3 * peaks[0.1]  # measured 103-234 / s


def test_correction_brake_time_is_validated():
    robot = robots.puma560()
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(InvalidParameter, match="correction_brake_time"):
            Controller(robot, correction_brake_time=bad)


def test_reset_forgets_an_error_left_to_correct():
    # A held far command leaves an error (and the flag that the next step must split it off); after
    # a reset the controller runs bit for bit like a fresh one.
    robot = robots.puma560()
    q0 = NOMINAL["puma560"]
    path = [robot.fk(q0 + 0.002 * k * np.ones(6)) for k in range(50)]
    used = Controller(robot)
    used.reset(q0)
    for _ in range(5):
        used.step(transl(0.2, 0.0, 0.0) @ robot.fk(q0))
    assert used.state().left_error
    used.reset(q0)
    fresh = Controller(robot)
    fresh.reset(q0)
    for T in path:
        np.testing.assert_array_equal(used.step(T), fresh.step(T))
        assert used.flags == fresh.flags


def test_reset_forgets_the_last_solves_states():
    # Each bounded solve starts its search from the states the last cycle's ended with; after a
    # reset the first one starts cold, so that the controller runs bit for bit like a fresh one
    # along a run that holds joints at their bounds.
    from robustik.controller import step as kernel
    from robustik.sim.tracking import hard_run

    robot = robots.ur5()
    q0 = NOMINAL["ur5"]
    run = hard_run(robot, q0)
    used = Controller(robot)
    used.reset(q0)
    for i, T in enumerate(run.targets):
        used.step(T)
        if i > 100 and (used.last.speed_limited or used.last.accel_limited):
            break  # (with joints held at their bounds)
    assert i < len(run.targets) - 1
    assert np.any(np.isin(used.state().solve_states, (-1, 1)))
    used.reset(q0)
    assert not np.any(used.state().solve_states)
    fresh = Controller(robot)
    fresh.reset(q0)
    held = 0
    far = transl(0.05, -0.03, 0.02) @ robot.fk(q0)  # (the first step's search: from rest, bounded)
    for T in [far] * 30 + list(run.targets):
        np.testing.assert_array_equal(used.step(T), fresh.step(T))
        # (the same search, not only its end: a start from other states takes other free solves)
        assert used._sc.out[kernel.O_SOLVES] == fresh._sc.out[kernel.O_SOLVES]
        held += used.last.speed_limited or used.last.accel_limited
    assert held > 50


def test_only_an_error_left_by_a_shortened_or_weighted_step_is_split_off():
    # The state's left_error says that the next step splits off the command's motion. A damped step
    # leaves its residual to the next step's dx = e (the fast path); a shortened one (here: a far
    # command) makes the next step split and brake.
    robot = robots.puma560()
    q0 = NOMINAL["puma560"]
    T0 = robot.fk(q0)
    ctrl = Controller(robot, scheme=Constant(robot, 1e-3), **SCALED)
    ctrl.reset(q0)
    target = transl(0.0003, 0.0, 0.0) @ T0  # 0.3 mm: within the bounds and the budget
    ctrl.step(target)
    assert ctrl.last.damping > 0.0 and ctrl.flags == 0
    assert np.linalg.norm(robot.fk(ctrl.q)[:3, 3] - target[:3, 3]) > 1e-9  # the damped step's residual
    assert not ctrl.state().left_error
    ctrl.step(transl(0.0006, 0.0, 0.0) @ T0)
    assert not ctrl.state().left_error  # the fast path, dx = e
    ctrl.step(transl(0.1, 0.0, 0.0) @ T0)  # far: shortened
    assert ctrl.last.task_bounded and ctrl.state().left_error


# --- defects found by review ----------------------------------------------------------------------


def test_a_scheme_built_for_another_robot_is_refused():
    # Same joint count, another arm: refused (it was accepted when only the count was compared).
    with pytest.raises(InvalidParameter, match="another robot"):
        Controller(robots.ur5(), scheme=Paper(robots.puma560()))
    # Another instance of the same model: accepted.
    ctrl = Controller(robots.ur5(), scheme=Paper(robots.ur5()))
    ctrl.reset(NOMINAL["ur5"])
    # Other limits on the same geometry: refused (the scheme's ramps would use the wrong ones).
    arm = robots.ur5()
    narrower = Robot(
        [
            Joint(j.name, j.type, j.origin, j.axis, lower=j.lower + 0.1, upper=j.upper - 0.1)
            for j in arm.joints
        ],
        tip=arm.tip,
        name=arm.name,
    )
    with pytest.raises(InvalidParameter, match="another robot"):
        Controller(narrower, scheme=Paper(arm))


def test_chan_lawrence_damps_by_the_whole_error_not_the_bounded_step():
    from robustik.schemes import ChanLawrence
    from robustik.spatial import pose_error

    robot = robots.puma560()
    q0 = NOMINAL["puma560"]
    scheme = ChanLawrence(robot)
    ctrl = Controller(robot, scheme=scheme, max_linear_speed=1.0)
    ctrl.reset(q0)
    target = transl(0.3, 0.0, 0.0) @ robot.fk(q0)  # 0.3 m away: the task step is bounded to 3.3 mm
    ctrl.step(target)
    e = pose_error(target, robot.fk(q0))
    expected = scheme.damping_gain * float(np.sum((scheme.wx * e) ** 2))
    assert ctrl.damping == pytest.approx(expected, rel=1e-12)
    assert np.linalg.norm(ctrl.last.dx[:3]) < 0.02 * np.linalg.norm(e[:3])  # the step was bounded


@pytest.mark.parametrize("scheme_name", ["Paper", "SingularValues"])
def test_jitter_of_a_still_command_by_a_singularity_does_not_flip_the_weights(scheme_name):
    from robustik.schemes import SingularValues

    robot = robots.ur5()
    scheme = Paper(robot) if scheme_name == "Paper" else SingularValues(robot)
    ctrl = Controller(robot, scheme=scheme)
    q0 = NOMINAL["ur5"].copy()
    q0[4] = math.radians(3.0)  # inside the wrist region (and the smallest singular value's)
    ctrl.reset(q0)
    T0 = robot.fk(q0)
    rng = np.random.default_rng(0)
    weights = []
    for _ in range(500):
        T = T0.copy()
        T[:3, 3] += rng.uniform(-1e-15, 1e-15, 3)
        ctrl.step(T)
        weights.append(ctrl.last.joint_weights)
    assert np.min(weights) < 1.0  # the region's joints were held back at the start
    changed = np.any(np.diff(np.array(weights), axis=0) != 0.0, axis=1)
    # The ramps may settle over the first few dozen steps; after that the weights are constant.
    assert np.count_nonzero(changed[100:]) == 0
    assert np.count_nonzero(changed) <= 50


# --- the bounded solve, end to end -----------------------------------------------------------------


def test_a_bounded_step_minimises_the_cost_over_the_step_bounds():
    from scipy.optimize import lsq_linear

    robot = robots.ur5()
    q0 = NOMINAL["ur5"]
    alpha = 1e-3
    ctrl = Controller(robot, scheme=Constant(robot, alpha), refine=0, correction_budget=None)
    ctrl.reset(q0)
    rng = np.random.default_rng(3)
    for _ in range(6):
        T = robot.fk(ctrl.q + rng.normal(0, 0.2, 6))  # far: several joints at their bounds
        J = robot.jacobian(ctrl.q)
        ctrl.step(T)
        rec = ctrl.last
        lo, hi = rec.step_bounds
        wx = ctrl.scheme.wx
        A = np.vstack([wx[:, None] * J, math.sqrt(alpha) * np.eye(6)])
        b = np.concatenate([wx * rec.dx, np.zeros(6)])
        ref = lsq_linear(A, b, bounds=(lo, hi), method="bvls", tol=1e-15)
        np.testing.assert_allclose(rec.dq_requested, ref.x, atol=1e-12)
        assert rec.speed_limited or rec.accel_limited


def test_steps_start_from_rest_within_the_acceleration_limits_and_brake_before_a_limit():
    robot = robots.puma560()
    q0 = NOMINAL["puma560"].copy()
    ctrl = Controller(robot, recovery_time=None)  # (with it, the arm would go round the other way)
    ctrl.reset(q0)
    # A command that turns the arm about the base at 1.5 rad/s (after a smooth start) until joint 1
    # would be 1 rad beyond its upper limit, then holds: no other joint turns the arm about z.
    t = np.arange(1, 901) / ctrl.rate_hz
    q1 = q0[0] + 1.5 * np.where(t < 0.5, t**2, t - 0.25)
    q1 = np.minimum(q1, robot.upper[0] + 1.0)
    qs = [q0]
    for value in q1:
        q_cmd = q0.copy()
        q_cmd[0] = value
        qs.append(ctrl.step(robot.fk(q_cmd)))
    Q = np.array(qs)
    v = np.diff(Q, axis=0) / ctrl.dt
    a = np.diff(np.concatenate([np.zeros((1, 6)), v]), axis=0) / ctrl.dt
    assert np.all(Q <= robot.upper) and np.all(Q >= robot.lower)
    assert np.all(np.abs(v) <= ctrl.max_speed * (1 + 1e-9))
    assert np.all(np.abs(a) <= ctrl.max_acceleration * (1 + 1e-6))
    assert Q[-1, 0] == pytest.approx(robot.upper[0], abs=1e-9)  # it got there and stopped
    assert np.max(np.abs(v[-50:, 0])) < 1e-9


def test_the_literal_method_is_the_paper_as_printed():
    robot = robots.puma560()
    ctrl = Controller.literal(robot)
    assert ctrl.solve == "scaled" and ctrl.refine == 0 and ctrl.redundancy is None
    assert ctrl.correction_budget is None and ctrl.correction_brake_time is None
    scheme = ctrl.scheme
    assert isinstance(scheme, Paper) and not scheme.directional_weights and scheme.ramp_rise == 1.0
    assert scheme.limit_damping_max == scheme.damping_max == 0.02
    # A far command: one solve scaled uniformly (direction kept), so the step is not the bounded one.
    ctrl.reset(NOMINAL["puma560"])
    ctrl.step(transl(0.3, 0.0, 0.0) @ robot.fk(NOMINAL["puma560"]))
    rec = ctrl.last
    cos = rec.dq @ rec.dq_requested / np.linalg.norm(rec.dq) / np.linalg.norm(rec.dq_requested)
    assert cos == pytest.approx(1.0, abs=1e-12)


def test_state_is_what_a_cycle_carries_to_the_next():
    robot = robots.ur5()
    ctrl = Controller(robot)
    q0 = NOMINAL["ur5"]
    ctrl.reset(q0)
    state = ctrl.state()
    assert state.command is None and not state.left_error
    np.testing.assert_array_equal(state.q, q0)
    np.testing.assert_array_equal(state.posture, q0)
    T = robot.fk(q0 + 1e-3)
    ctrl.step(T)
    state = ctrl.state()
    np.testing.assert_array_equal(state.command, T)
    np.testing.assert_array_equal(state.q, ctrl.q)
    np.testing.assert_array_equal(state.dq, ctrl.last.dq)
    state.q[:] = 0.0  # a copy
    assert np.all(ctrl.q != 0.0)


def test_a_redundant_arm_moves_in_the_null_space_towards_its_posture():
    from robustik.controller import Posture

    robot = robots.panda()
    q0 = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8])
    ctrl = Controller(robot, redundancy=Posture(gain=2.0))
    ctrl.reset(q0)
    # Start elsewhere on the self-motion of q0's pose, with q0 as the posture to return to (the
    # posture is the reset configuration: set it afterwards, white box).
    from robustik import ik

    T0 = robot.fk(q0)
    other = ik(robot, T0, q0=q0 + np.array([0.4, 0.0, -0.4, 0.0, 0.3, 0.0, 0.0]), seed=0, secondary="q0")
    assert other.success and np.linalg.norm(other.q - q0) > 0.1
    target = robot.fk(other.q)
    ctrl.reset(other.q)
    ctrl._st.posture[:] = q0
    distances = []
    for _ in range(900):
        q = ctrl.step(target)
        err = np.abs(robot.fk(q) - target).max()
        assert err < 1e-6, err  # the task is kept
        distances.append(np.linalg.norm(q - q0))
    assert distances[-1] < 0.5 * distances[0]


def test_a_still_command_blocked_by_a_limit_is_reached_the_other_way_round():
    # The command turns the arm about the base to 1 rad beyond joint 1's upper limit and holds: the
    # pose is reachable (joint 1 at upper + 1 - 2 pi, or another branch). Tracking stops at the limit;
    # held there without progress, the arm recovers to a configuration that reaches it, and ends exact.
    robot = robots.puma560()
    q0 = NOMINAL["puma560"].copy()
    ctrl = Controller(robot)
    ctrl.reset(q0)
    q_cmd = q0.copy()
    q_cmd[0] = robot.upper[0] + 1.0
    target = robot.fk(q_cmd)
    flags = 0
    qs = [q0]
    for _ in range(1500):
        qs.append(ctrl.step(target))
        flags |= ctrl.flags
    assert flags & RECOVERING and ctrl.recoveries == 1
    np.testing.assert_allclose(robot.fk(qs[-1]), target, atol=1e-9)
    Q = np.array(qs)
    v = np.diff(Q, axis=0) / ctrl.dt
    a = np.diff(np.concatenate([np.zeros((1, 6)), v]), axis=0) / ctrl.dt
    assert np.all(Q <= robot.upper) and np.all(Q >= robot.lower)
    assert np.all(np.abs(v) <= ctrl.max_speed * (1 + 1e-9))
    assert np.all(np.abs(a) <= ctrl.max_acceleration * (1 + 1e-6))


_DEGENERATE_CHAINS = {
    # One joint whose speed limit is 5e-299 rad/s (its acceleration step underflows).
    "tiny speed limit": '<joint name="j0" type="revolute"><parent link="l0"/><child link="l1"/>'
    '<origin xyz="0 0 0" rpy="0 1e154 0"/><axis xyz="0 0 1"/>'
    '<limit lower="-1" upper="-0.0" velocity="5.073449878487756e-299" effort="1"/></joint>',
    # A range of 1e308 rad: the distance to the limit over the acceleration step overflows.
    "huge joint range": '<joint name="j0" type="revolute"><parent link="l0"/><child link="l1"/>'
    '<origin xyz="0.5 1 0" rpy="0 0 0"/><axis xyz="1 0 0"/>'
    '<limit lower="-1e308" upper="0" velocity="1" effort="1"/></joint>',
    # A tip 2e-318 m off the axis: pi / reach overflows.
    "subnormal reach": '<joint name="j0" type="revolute"><parent link="l0"/><child link="l1"/>'
    '<origin xyz="2.27432e-318 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>'
    '<limit lower="-1" upper="1" velocity="1e200" effort="1"/></joint>',
}


@pytest.mark.parametrize("name", sorted(_DEGENERATE_CHAINS))
def test_degenerate_chains_step_within_their_limits(name):
    # Fuzz findings: the step never returned (the braking bound's count of cycles overflowed), or
    # the task weight overflowed. Each step now returns a command within the limits and the bounds;
    # a speed limit below MIN_RATE is refused (its steps are lost in rounding), and the least one
    # accepted steps.
    urdf = f'<robot name="d"><link name="l0"/><link name="l1"/>{_DEGENERATE_CHAINS[name]}</robot>'
    robot = Robot.from_urdf(urdf)
    if name == "tiny speed limit":
        with pytest.raises(InvalidParameter, match="speed limits of \\['j0'\\] are below"):
            Controller(robot)
        with pytest.raises(InvalidParameter, match="acceleration limits"):
            Controller(robot, max_speed=[1.0], max_acceleration=[1e-300])
        ctrl = Controller(robot, max_speed=[MIN_RATE])
    else:
        ctrl = Controller(robot)
    q = robot.mid_q()
    ctrl.reset(q)
    target = robot.fk(np.clip(q + 0.5, robot.lower, robot.upper))
    for _ in range(5):
        out = ctrl.step(target)
        assert np.all(np.isfinite(out)) and robot.within_limits(out)
        assert np.all(np.abs(out - q) <= ctrl.max_speed / ctrl.rate_hz * (1 + 1e-9) + 1e-300)
        q = out


class _AlwaysCycle(Controller):
    """A controller whose steps never take the plain path (the reference of the test below)."""

    @property  # type: ignore[override]
    def _plain(self) -> bool:
        return False

    @_plain.setter
    def _plain(self, value: bool) -> None:
        pass


def test_the_plain_step_commands_what_the_general_one_does():
    """step and step_into skip _cycle's Python while nothing but the command is in play (see
    Controller.__setattr__); through a clutch, per-command masks, twists, a sync, a hold, a
    rejected command and the SO-101's hard run with its recovery searches, the commands are those
    of a controller that always goes through _cycle, bit for bit, and the plain path was taken."""
    from robustik.sim.tracking import exact_paths, hard_run

    def counting(ctrl, calls):
        cycle = ctrl._cycle

        def counted(*args, **kw):
            calls.append(ctrl.robot.name)
            return cycle(*args, **kw)

        ctrl._cycle = counted
        return ctrl

    def scenario(cls, calls):
        robot = robots.get("ur5")
        path = exact_paths(robot, 1, seconds=1.5, seed=3)[0]
        ctrl = counting(cls(robot), calls)
        ctrl.reset(path.q0)
        out, velocity = np.empty(6), np.empty(6)
        Q = []
        for i, T in enumerate(path.targets):
            if i == 60:
                ctrl.clutch(False)
            if i == 90:
                ctrl.clutch(True)
            device = T.copy()
            device[:3, 3] += 0.02 * (i >= 60)  # the device moved while the clutch was free
            if i % 50 == 7:
                Q.append(ctrl.step(device, mask=[1, 1, 1, 0, 0, 0]))
            elif i % 2:
                ctrl.step_into(device, out, velocity)
                Q.append(np.concatenate([out, velocity]))
            else:
                Q.append(ctrl.step(device))
        for _ in range(20):
            Q.append(ctrl.step_twist(np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.2]), frame="tool"))
        ctrl.sync(ctrl.q + 0.01)
        with pytest.raises(InvalidInput):
            ctrl.step(np.full((4, 4), np.nan))
        Q += [ctrl.step(path.targets[-1]) for _ in range(10)]
        Q += [ctrl.hold() for _ in range(10)]
        so101 = robots.get("so101")
        hard = hard_run(so101, exact_paths(so101, 4, seed=0)[0].q0)
        arm = counting(cls(so101), calls)
        arm.reset(hard.q0)
        Q += [arm.step(T) for T in hard.targets]
        assert arm.recoveries > 0
        return np.concatenate([np.ravel(q) for q in Q])

    plain_calls, general_calls = [], []
    plain = scenario(Controller, plain_calls)
    general = scenario(_AlwaysCycle, general_calls)
    assert np.array_equal(plain, general)
    # Each _cycle call is tagged with the step's arm (UR5 first): the UR5's steps before the clutch,
    # half of them step_into, and most of the SO-101's took the plain path.
    ur5 = sum(1 for c in plain_calls if c == "ur5"), sum(1 for c in general_calls if c == "ur5")
    so101 = len(plain_calls) - ur5[0], len(general_calls) - ur5[1]
    assert ur5[0] <= ur5[1] - 50 and so101[0] < so101[1] / 2, (ur5, so101)
