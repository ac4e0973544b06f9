"""Property tests of the compiled parts, on random robots and random or hostile values (hypothesis).

atheris cannot see inside numba's kernels; these tests drive them instead. ``make test`` runs this
file with ``NUMBA_BOUNDSCHECK=1`` (every array access of every kernel checked; the compiled-kernel
cache keeps those kernels apart, see ``robustik._kernel_cache``), the rest of the suite without it.

The promises checked: a typed project error or a valid result, never NaN, joint commands inside the
limits and within the speed limits per step, a rejected input leaves the controller's state bit for
bit unchanged (and a twin controller that never saw it stays bit-identical), the solver's step is the
exact minimiser of the stated cost for a slightly perturbed problem and as close to the exact step
of (17)/(18) as the conditioning allows (tests/oracles.py), FK and the Jacobian agree with finite
differences, and the spatial maps round-trip.
"""

from __future__ import annotations

import dataclasses
import math
import os

import numba
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from oracles import U, wdls_backward_error, wdls_exact, wdls_forward_bound
from robustik import (
    ChanLawrence,
    Constant,
    Controller,
    InvalidInput,
    InvalidParameter,
    Joint,
    Mayorga,
    NakamuraHanafusa,
    Robot,
    SingularValues,
    Undamped,
    ik,
    robots,
    wdls_info,
)
from robustik.ik import REASONS
from robustik.model.robot import Mimic
from robustik.protocol import matrix_to_pose, pose_to_matrix_into
from robustik.spatial import pose_error, so3_exp, so3_log, transform, validate_pose

pytestmark = pytest.mark.compiled

PROPERTY = settings(
    max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large]
)
KINDS = ("revolute", "revolute", "continuous", "prismatic")


# --- random robots --------------------------------------------------------------------------------


def random_robot(rng: np.random.Generator, n: int, mimic: bool = False) -> Robot:
    """A chain of n joints with random frames, axes, types, limits and speeds (and perhaps a mimic)."""
    joints = []
    for i in range(n):
        kind = KINDS[int(rng.integers(0, len(KINDS)))]
        origin = transform(so3_exp(rng.normal(size=3)), rng.uniform(-0.4, 0.4, 3))
        axis = rng.normal(size=3)
        axis /= max(np.linalg.norm(axis), 1e-3)
        if kind == "prismatic":
            lower, upper = rng.uniform(-0.3, -0.02), rng.uniform(0.02, 0.3)
        else:
            lower, upper = rng.uniform(-3.0, -0.2), rng.uniform(0.2, 3.0)
        follows = None
        if mimic and i > 0 and rng.random() < 0.3 and joints[i - 1].mimic is None:
            follows = Mimic(joints[i - 1].name, float(rng.uniform(-2, 2)), float(rng.uniform(-0.2, 0.2)))
            kind = "revolute" if joints[i - 1].type != "prismatic" else "prismatic"
        joints.append(Joint(f"j{i}", kind, origin, axis, lower, upper, rng.uniform(0.3, 4.0), mimic=follows))
    tip = transform(so3_exp(rng.normal(size=3)), rng.uniform(-0.2, 0.2, 3))
    return Robot(joints, tip, name=f"random{n}")


@st.composite
def robots_(draw: st.DrawFn, mimic: bool = True) -> tuple[Robot, int]:
    n = draw(st.integers(1, 7))
    seed = draw(st.integers(0, 2**32 - 1))
    return random_robot(np.random.default_rng(seed), n, mimic=mimic), seed


# --- the solver -------------------------------------------------------------------------------------


@st.composite
def problems(draw: st.DrawFn) -> tuple[np.ndarray, ...]:
    m, n = draw(st.integers(1, 6)), draw(st.integers(1, 8))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    J = rng.standard_normal((m, n)) * 10.0 ** draw(st.floats(-4, 4))
    if draw(st.booleans()) and min(m, n) > 1:  # rank deficient
        rank = draw(st.integers(1, min(m, n) - 1))
        J = rng.standard_normal((m, rank)) @ rng.standard_normal((rank, n))
    if draw(st.booleans()):
        J[:, draw(st.integers(0, n - 1))] = 0.0  # a joint that does nothing
    dx = rng.standard_normal(m) * 10.0 ** draw(st.floats(-3, 3))
    wx = rng.uniform(0.05, 5.0, m)
    wq = rng.uniform(0.02, 1.0, n)
    damping = draw(st.sampled_from([0.0, 1e-12, 1e-6, 1e-3, 0.1, 10.0, 1e4]))
    if damping == 0.0 and n < m:
        damping = 1e-12  # an open finding: test_wdls.py's OPEN_N_BELOW_M (the floor can be missed)
    if draw(st.booleans()):
        wq[draw(st.integers(0, n - 1))] = 0.0
        damping = max(damping, 1e-9)  # a zero weight needs damping
    v = rng.standard_normal(n) * 10.0 ** draw(st.floats(-3, 3)) if draw(st.booleans()) else None
    return J, dx, wx, wq, damping, v


@PROPERTY
@given(problems())
def test_wdls_step_is_the_exact_minimiser_of_a_nearby_problem(problem):
    J, dx, wx, wq, damping, v = problem
    info = wdls_info(J, dx, wx, wq, damping, v)
    assert np.all(np.isfinite(info.dq))
    assert info.damping_used >= damping and (info.floored or info.damping_used == damping)
    # The residual of the normal equations of the stated cost, in units of (m + n) u: a few at most.
    assert wdls_backward_error(J, dx, wx, wq, info.damping_used, info.dq, v) <= 4.0
    # And against the exact step for these data (rational arithmetic), to the accuracy that this
    # backward error and the conditioning of P give.
    err = np.linalg.norm(info.dq - wdls_exact(J, dx, wx, wq, info.damping_used, v))
    assert err <= wdls_forward_bound(J, dx, wx, wq, info.damping_used, info.dq, v)


@PROPERTY
@given(problems(), st.sampled_from(["nan", "inf", "shape", "negative damping", "negative weight"]))
def test_wdls_refuses_bad_input_with_a_typed_error(problem, fault):
    J, dx, wx, wq, damping, v = problem
    J = J.copy()
    if fault == "nan":
        J[0, 0] = math.nan
    elif fault == "inf":
        dx = dx.copy()
        dx[-1] = -math.inf
    elif fault == "shape":
        dx = np.append(dx, 1.0)
    elif fault == "negative damping":
        damping = -1e-3
    else:
        wq = wq.copy()
        wq[0] = -0.5
    with pytest.raises((InvalidInput, InvalidParameter)):
        wdls_info(J, dx, wx, wq, damping, v)


# --- kinematics ------------------------------------------------------------------------------------


@PROPERTY
@given(robots_(), st.integers(0, 2**32 - 1))
def test_fk_and_jacobian_match_central_differences(robot_seed, seed):
    robot, _ = robot_seed
    rng = np.random.default_rng(seed)
    q = robot.random_q(rng)
    T, J = robot.fk_jacobian(q)
    validate_pose(T)
    np.testing.assert_array_equal(robot.fk(q), T)
    np.testing.assert_array_equal(robot.jacobian(q), J)
    # Central differences: truncation h^2 / 6 |f'''| (each derivative of the chain brings a lever of
    # at most the reach) plus rounding u |f| / h.
    h = 1e-5
    scale = max(1.0, robot.reach)
    tol = (h * h / 6 * robot.n**3 + 8 * U / h) * scale**3
    for i in range(robot.n):
        e = np.zeros(robot.n)
        e[i] = h
        Tp, Tm = robot.fk(q + e), robot.fk(q - e)
        np.testing.assert_allclose(J[:3, i], (Tp[:3, 3] - Tm[:3, 3]) / (2 * h), atol=tol)
        np.testing.assert_allclose(J[3:, i], so3_log(Tp[:3, :3] @ Tm[:3, :3].T) / (2 * h), atol=tol)


@PROPERTY
@given(st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3), st.floats(0.0, math.pi))
def test_rotations_round_trip(direction, angle):
    d = np.array(direction)
    assume(np.linalg.norm(d) > 1e-3)
    w = angle * d / np.linalg.norm(d)
    R = so3_exp(w)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=4 * U * 3)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
    np.testing.assert_allclose(so3_exp(so3_log(R)), R, atol=1e-14)  # any angle, pi included
    if angle < math.pi - 1e-6:  # log is ill-conditioned at pi (the axis' sign): error ~ u / (pi - angle)
        np.testing.assert_allclose(so3_log(R), w, atol=1e-14 + 8 * U / (math.pi - angle))
    T = transform(R, 0.3 * d)
    np.testing.assert_array_equal(pose_error(T, T), np.zeros(6))
    offset = np.array([0.01, -0.02, 0.03])
    moved = transform(R, 0.3 * d + offset)
    np.testing.assert_allclose(pose_error(moved, T), [*offset, 0, 0, 0], atol=1e-15)
    # The wire pose (x, y, z, quaternion) and back.
    back = np.empty((4, 4))
    pose_to_matrix_into(back, *matrix_to_pose(T))
    np.testing.assert_allclose(back, T, atol=1e-15)


# --- position IK -----------------------------------------------------------------------------------


@settings(PROPERTY, max_examples=200)
@given(robots_(), st.integers(0, 2**32 - 1), st.sampled_from(["reachable", "far", "nan", "mirror", "q0"]))
def test_ik_gives_a_typed_error_or_a_valid_result(robot_seed, seed, kind):
    robot, _ = robot_seed
    rng = np.random.default_rng(seed)
    target = robot.fk(robot.random_q(rng))
    q0 = None
    if kind == "far":
        target[:3, 3] += 10 * max(robot.reach, 0.1)
    elif kind == "nan":
        target[1, 2] = math.nan
    elif kind == "mirror":
        target[:3, 0] *= -1
    elif kind == "q0":
        q0 = robot.random_q(rng)
        q0[0] = math.inf
    try:
        res = ik(robot, target, q0=q0, seed=seed % 1000, max_iter=300)
    except InvalidInput:
        assert kind in ("nan", "mirror", "q0")
        return
    assert kind in ("reachable", "far")
    assert res.reason in REASONS and res.iterations <= 300
    assert np.all(np.isfinite(res.q)) and robot.within_limits(res.q)
    e = pose_error(target, robot.fk(res.q))
    np.testing.assert_allclose(
        [np.linalg.norm(e[:3]), np.linalg.norm(e[3:])], [res.pos_error, res.rot_error], rtol=1e-9, atol=1e-14
    )
    if res.success:
        assert res.pos_error <= 1e-5 + 1e-12 and res.rot_error <= 1e-5 + 1e-12
    if kind == "far":
        assert not res.success


# --- the controller ---------------------------------------------------------------------------------


SCHEMES = {
    "default": None,
    "constant": Constant,
    "undamped": Undamped,
    "nakamura-hanafusa": NakamuraHanafusa,
    "chan-lawrence": ChanLawrence,
    "mayorga": Mayorga,
    "singular-values": SingularValues,
}

# Commands: what a master may send, valid or not. Each is built from the rng and the robot.
COMMANDS = ("reachable", "near", "far", "huge", "nan", "inf", "scaled", "mirror", "skew", "shape", "text")
RESETS = ("within", "nan", "inf", "outside", "length")


def _command(kind: str, robot: Robot, rng: np.random.Generator) -> object:
    T = robot.fk(robot.random_q(rng))
    if kind == "near":
        T[:3, 3] += rng.normal(0, 0.02, 3)
    elif kind == "far":
        T[:3, 3] *= 1.0 + 10 * rng.random()
        T[:3, 3] += rng.normal(0, 1.0, 3)
    elif kind == "huge":
        T[:3, 3] = rng.choice([-1, 1], 3) * 10.0 ** rng.uniform(5, 300, 3)
    elif kind == "nan":
        T[rng.integers(0, 3), rng.integers(0, 4)] = math.nan
    elif kind == "inf":
        T[rng.integers(0, 3), 3] = rng.choice([-math.inf, math.inf])
    elif kind == "scaled":
        T[:3, :3] *= 1.0 + 10.0 ** rng.uniform(-5, 1)
    elif kind == "mirror":
        T[:3, 0] *= -1
    elif kind == "skew":
        T[3, rng.integers(0, 3)] = 0.5
    elif kind == "shape":
        return T[:3] if rng.random() < 0.5 else T.ravel()
    elif kind == "text":
        return "home"
    if rng.random() < 0.2:  # the same pose in another layout: Fortran order, float32, read-only
        layout = rng.integers(0, 3)
        with np.errstate(over="ignore"):  # a huge position is inf in float32
            T = np.asfortranarray(T) if layout == 0 else T.astype(np.float32) if layout == 1 else T.copy()
        T.setflags(write=layout != 2)
    return T


def _reset_value(kind: str, robot: Robot, rng: np.random.Generator) -> object:
    q = robot.random_q(rng)
    if kind == "nan":
        q[rng.integers(0, robot.n)] = math.nan
    elif kind == "inf":
        q[rng.integers(0, robot.n)] = math.inf
    elif kind == "outside":
        i = int(np.argmax(np.isfinite(robot.upper)))
        if not np.isfinite(robot.upper[i]):
            return q, True  # every joint continuous: nothing is outside
        q[i] = robot.upper[i] + 0.1 + rng.random()
    elif kind == "length":
        return np.append(q, 0.0), False
    return q, kind == "within"


def _snapshot(ctrl: Controller) -> tuple[bytes, ...]:
    """The controller's state, bit for bit (every field of state(), and q)."""
    st = ctrl.state()
    fields = [getattr(st, f.name) for f in dataclasses.fields(st)]
    return (ctrl.q.tobytes(), *(b"None" if x is None else np.asarray(x).tobytes() for x in fields))


@st.composite
def episodes(draw: st.DrawFn) -> tuple[Robot, str, float, list[tuple[str, str]]]:
    robot, _ = draw(robots_())
    scheme = draw(st.sampled_from(sorted(SCHEMES)))
    rate = draw(st.sampled_from([100.0, 300.0, 1000.0]))
    steps = draw(
        st.lists(
            st.one_of(
                st.tuples(st.just("step"), st.sampled_from(COMMANDS)),
                st.tuples(st.just("reset"), st.sampled_from(RESETS)),
            ),
            min_size=4,
            max_size=16,
        )
    )
    return robot, scheme, rate, steps


@settings(PROPERTY, max_examples=1000)
@given(episodes(), st.integers(0, 2**32 - 1))
def test_controller_is_safe_and_a_rejection_changes_nothing(episode, seed):
    robot, scheme_name, rate, steps = episode
    rng = np.random.default_rng(seed)
    make = SCHEMES[scheme_name]

    def controller() -> Controller:
        return Controller(robot, scheme=None if make is None else make(robot), rate_hz=rate)

    try:
        ctrl, twin = controller(), controller()  # the twin sees only what the first accepts
    except InvalidParameter:  # a typed refusal (a scheme that needs a full-rank arm, say)
        return
    q0 = robot.random_q(rng)
    ctrl.reset(q0)
    twin.reset(q0)
    bound = ctrl.max_speed * ctrl.dt * (1 + 1e-12)
    for action, kind in steps:
        before = _snapshot(ctrl)
        q_before = ctrl.q
        if action == "reset":
            value, valid = _reset_value(kind, robot, rng)
            try:
                ctrl.reset(value)  # type: ignore[arg-type]
            except InvalidInput:
                assert not valid, kind
                assert _snapshot(ctrl) == before, f"a rejected reset ({kind}) changed the state"
                continue
            assert valid, kind
            twin.reset(value)  # type: ignore[arg-type]
            np.testing.assert_array_equal(ctrl.q, np.asarray(value, dtype=float))
            continue
        command = _command(kind, robot, rng)
        try:
            q = ctrl.step(command)  # type: ignore[arg-type]
        except InvalidInput:
            assert kind not in ("reachable", "near", "far"), kind  # "huge": beyond 1e6 m is refused
            assert _snapshot(ctrl) == before, f"a rejected command ({kind}) changed the state"
            continue
        assert kind in ("reachable", "near", "far", "huge"), kind
        assert np.all(np.isfinite(q)), q
        assert robot.within_limits(q), (q, robot.lower, robot.upper)
        assert np.all(np.abs(q - q_before) <= bound), (q - q_before, bound)
        np.testing.assert_array_equal(ctrl.q, q)
        assert math.isfinite(ctrl.damping) and ctrl.damping >= 0.0
        # Bit for bit what a controller that never saw the rejected inputs does.
        np.testing.assert_array_equal(twin.step(command), q)  # type: ignore[arg-type]


@settings(PROPERTY, max_examples=100)
@given(st.sampled_from(sorted(robots.ROBOTS)), st.integers(0, 2**32 - 1))
def test_builtin_arms_track_random_paths_within_their_limits(name, seed):
    # The built-ins with their own scheme (the paper's regions): random walks of the command, with
    # jumps, never leave the limits or the speed bounds.
    robot = robots.get(name)
    rng = np.random.default_rng(seed)
    ctrl = Controller(robot)
    ctrl.reset(robot.random_q(rng))
    q = ctrl.q
    target = robot.fk(robot.random_q(rng))
    bound = ctrl.max_speed * ctrl.dt * (1 + 1e-12)
    for i in range(60):
        if i % 20 == 19:
            target = robot.fk(robot.random_q(rng))  # a jump
        target[:3, 3] += rng.normal(0, 0.003, 3)
        nxt = ctrl.step(target)
        assert np.all(np.isfinite(nxt)) and robot.within_limits(nxt)
        assert np.all(np.abs(nxt - q) <= bound)
        q = nxt


@settings(PROPERTY, max_examples=200)
@given(robots_(mimic=False), st.integers(0, 2**32 - 1))
def test_scaled_steps_stay_within_the_limits(robot_seed, seed):
    # The paper's method as printed (Controller.literal): one solve scaled to the speed limits, then
    # clipped at the position limits. Commands beyond the limits: the clip is what holds the arm.
    robot, _ = robot_seed
    rng = np.random.default_rng(seed)
    ctrl = Controller.literal(robot, rate_hz=100.0)
    ctrl.reset(robot.random_q(rng))
    bound = ctrl.max_speed * ctrl.dt * (1 + 1e-12)
    q = ctrl.q
    target = robot.fk(robot.random_q(rng) * 1.5)  # the pose of a q with joints past their limits
    for _ in range(40):
        nxt = ctrl.step(target)
        assert np.all(np.isfinite(nxt)) and robot.within_limits(nxt), (nxt, robot.lower, robot.upper)
        assert np.all(np.abs(nxt - q) <= bound)
        q = nxt


def test_bounds_are_checked_when_asked():
    # The dedicated run sets NUMBA_BOUNDSCHECK=1: then an access out of bounds in a kernel raises.
    if os.environ.get("NUMBA_BOUNDSCHECK") != "1":
        pytest.skip("NUMBA_BOUNDSCHECK is not set: the kernels are compiled without bounds checks")

    @numba.njit
    def read(a: np.ndarray, i: int) -> float:
        return a[i]  # type: ignore[no-any-return]

    with pytest.raises(IndexError):
        read(np.zeros(3), 3)
    from robustik import _kernel_cache

    assert _kernel_cache.directory is not None
    assert numba.config.BOUNDSCHECK == 1  # and so the package's kernels have a cache of their own
