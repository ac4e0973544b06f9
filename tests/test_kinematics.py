"""Forward kinematics and the geometric Jacobian against closed forms and finite differences."""

from __future__ import annotations

import math

import numba as nb
import numpy as np
import pytest

from robustik import InvalidInput, InvalidParameter, Joint, ModelError, Robot, RobustikError, robots
from robustik.model.checks import finite_difference_jacobian
from robustik.model.kinematics import SINCOS_MAX, sincos
from robustik.spatial import pose_error, rotx, roty, rotz, so3_exp, so3_log, transl


def test_planar_2r_closed_form(planar_2r, rng):
    l1, l2 = 1.0, 0.7
    for q in planar_2r.random_q(rng, 50):
        T = planar_2r.fk(q)
        s1, c1 = math.sin(q[0]), math.cos(q[0])
        s12, c12 = math.sin(q[0] + q[1]), math.cos(q[0] + q[1])
        np.testing.assert_allclose(T[:3, 3], [l1 * c1 + l2 * c12, l1 * s1 + l2 * s12, 0], atol=1e-14)
        np.testing.assert_allclose(T[:3, :3], rotz(q[0] + q[1])[:3, :3], atol=1e-14)
        J = planar_2r.jacobian(q)
        expected = np.array(
            [
                [-l1 * s1 - l2 * s12, -l2 * s12],
                [l1 * c1 + l2 * c12, l2 * c12],
                [0, 0],
                [0, 0],
                [0, 0],
                [1, 1],
            ]
        )
        np.testing.assert_allclose(J, expected, atol=1e-14)
        # Manipulability of the position rows is l1 l2 |sin q2|.
        Jp = J[:2]
        assert abs(np.linalg.det(Jp)) == pytest.approx(l1 * l2 * abs(math.sin(q[1])), abs=1e-12)


def test_planar_3r_closed_form(planar_3r, rng):
    lengths = (1.0, 0.7, 0.4)
    for q in planar_3r.random_q(rng, 50):
        angles = np.cumsum(q)
        x = sum(li * math.cos(a) for li, a in zip(lengths, angles, strict=True))
        y = sum(li * math.sin(a) for li, a in zip(lengths, angles, strict=True))
        np.testing.assert_allclose(planar_3r.fk(q)[:2, 3], [x, y], atol=1e-14)
    assert planar_3r.reach == pytest.approx(2.1)


def test_jacobian_matches_finite_differences(builtin, rng):
    h = 1e-6
    for q in builtin.random_q(rng, 30):
        # Central differences: truncation O(h^2) and rounding O(eps / h), both ~1e-10 here.
        np.testing.assert_allclose(builtin.jacobian(q), finite_difference_jacobian(builtin, q, h), atol=1e-8)


def test_jacobian_of_prismatic_and_oblique_axes_matches_finite_differences(rng):
    origin = transl(0.1, -0.2, 0.3) @ rotx(0.4) @ roty(-0.7)
    robot = Robot(
        [
            Joint("a", "revolute", origin, np.array([1.0, 2.0, -0.5]), -3, 3),
            Joint("b", "prismatic", transl(0.3, 0, 0.1), np.array([0.0, 1.0, 1.0]), -0.5, 0.5),
            Joint("c", "continuous", rotz(0.3) @ transl(0, 0.2, 0), np.array([0.0, 0.0, -1.0])),
            Joint("d", "revolute", transl(0, 0, 0.4), np.array([0.3, -0.1, 0.9]), -2, 2),
        ],
        tip=transl(0.05, 0.0, 0.1) @ rotx(1.0),
    )
    for q in robot.random_q(rng, 30):
        np.testing.assert_allclose(robot.jacobian(q), finite_difference_jacobian(robot, q), atol=1e-8)


def test_oblique_axis_fk_matches_rodrigues(rng):
    axis = np.array([1.0, 2.0, -0.5])
    origin = transl(0.1, -0.2, 0.3) @ rotx(0.4)
    tip = transl(0.2, 0.1, 0.0)
    robot = Robot([Joint("a", "revolute", origin, axis, -3, 3)], tip=tip)
    for q in robot.random_q(rng, 20):
        motion = np.eye(4)
        motion[:3, :3] = so3_exp(axis / np.linalg.norm(axis) * q[0])
        np.testing.assert_allclose(robot.fk(q), origin @ motion @ tip, atol=1e-14)


def test_prismatic_joint_moves_along_its_axis():
    robot = Robot([Joint("p", "prismatic", np.eye(4), np.array([0.0, 3.0, 4.0]), -1.0, 1.0)])
    np.testing.assert_allclose(robot.fk([0.5])[:3, 3], [0.0, 0.3, 0.4], atol=1e-15)
    np.testing.assert_allclose(robot.jacobian([0.5])[:, 0], [0, 0.6, 0.8, 0, 0, 0], atol=1e-15)
    assert robot.reach == pytest.approx(1.0)


def test_batch_matches_single(builtin, rng):
    Q = builtin.random_q(rng, 24).reshape(2, 3, 4, builtin.n)
    T, J = builtin.fk_jacobian(Q)
    assert T.shape == (2, 3, 4, 4, 4) and J.shape == (2, 3, 4, 6, builtin.n)
    np.testing.assert_array_equal(builtin.fk(Q), T)
    np.testing.assert_array_equal(builtin.jacobian(Q), J)
    for idx in np.ndindex(2, 3, 4):
        np.testing.assert_allclose(builtin.fk(Q[idx]), T[idx], atol=1e-15)
        np.testing.assert_allclose(builtin.jacobian(Q[idx]), J[idx], atol=1e-15)
    origins, axes = builtin.joint_axes(Q)
    o1, a1 = builtin.joint_axes(Q[1, 2, 3])
    np.testing.assert_allclose(origins[1, 2, 3], o1, atol=1e-15)
    np.testing.assert_allclose(axes[1, 2, 3], a1, atol=1e-15)
    assert builtin.fk(np.empty((0, builtin.n))).shape == (0, 4, 4)


def test_joint_axes_are_jacobian_angular_columns(builtin, rng):
    q = builtin.random_q(rng)
    origins, axes = builtin.joint_axes(q)
    J = builtin.jacobian(q)
    p = builtin.fk(q)[:3, 3]
    np.testing.assert_allclose(axes.T, J[3:], atol=1e-14)
    np.testing.assert_allclose(np.cross(axes, p - origins).T, J[:3], atol=1e-14)


def test_reach_bounds_sampled_distance(builtin, rng):
    dist = np.linalg.norm(builtin.fk(builtin.random_q(rng, 20000))[:, :3, 3], axis=1)
    assert dist.max() <= builtin.reach
    # Honest but not absurdly loose: sampled reach within 25% of the bound.
    assert dist.max() >= 0.75 * builtin.reach


def test_builtin_reference_poses():
    # Puma 560 at q = 0 (Corke's qz): tip at (a2 + a3, -d3, d4).
    np.testing.assert_allclose(
        robots.puma560().fk(np.zeros(6))[:3, 3], [0.4521, -0.15005, 0.4318], atol=1e-12
    )
    # Panda at q = 0: flange at x = a7, z = d1 + d3 + d5 - d_flange; tool pointing down.
    T = robots.panda().fk(np.zeros(7))
    np.testing.assert_allclose(T[:3, 3], [0.088, 0.0, 0.926], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3], np.diag([1.0, -1.0, -1.0]), atol=1e-12)
    # UR5 at q = 0: arm stretched along -x.
    np.testing.assert_allclose(
        robots.ur5().fk(np.zeros(6))[:3, 3], [-0.81725, -0.19145, -0.005491], atol=1e-12
    )


def test_modified_and_standard_dh_agree_on_the_same_arm(rng):
    # The planar 2R in Craig's convention: link lengths move one row down.
    std = Robot.from_dh(a=[1.0, 0.7], d=[0, 0], alpha=[0, 0])
    mod = Robot.from_dh(a=[0.0, 1.0], d=[0, 0], alpha=[0, 0], convention="modified", tool=transl(0.7, 0, 0))
    for q in rng.uniform(-3, 3, (20, 2)):
        np.testing.assert_allclose(std.fk(q), mod.fk(q), atol=1e-14)


def test_dh_offsets_base_tool_and_prismatic(rng):
    base = transl(0.1, 0.2, 0.3) @ rotz(0.5)
    tool = transl(0, 0, 0.2)
    robot = Robot.from_dh(
        a=[0.3, 0.0],
        d=[0.1, 0.05],
        alpha=[math.pi / 2, 0.0],
        offset=[0.2, 0.1],
        theta=[0.0, 0.4],
        joint_types=["revolute", "prismatic"],
        lower=[-2, 0],
        upper=[2, 0.5],
        base=base,
        tool=tool,
    )

    def link(theta, d, a, alpha):
        return rotz(theta) @ transl(0, 0, d) @ transl(a, 0, 0) @ rotx(alpha)

    for q in robot.random_q(rng, 20):
        expected = base @ link(q[0] + 0.2, 0.1, 0.3, math.pi / 2) @ link(0.4, 0.05 + 0.1 + q[1], 0, 0) @ tool
        np.testing.assert_allclose(robot.fk(q), expected, atol=1e-14)


def test_continuous_joints_have_infinite_limits():
    robot = Robot.from_dh(a=[1.0], d=[0], alpha=[0], joint_types=["continuous"])
    assert robot.lower[0] == -math.inf and robot.upper[0] == math.inf
    assert robot.random_q(np.random.default_rng(1)).shape == (1,)


@pytest.mark.parametrize(
    "q",
    [np.zeros(5), np.zeros(7), [[0.0] * 5], np.array([0.0, 0, 0, math.nan, 0, 0]), [0, 0, 0, 0, 0, math.inf]],
)
def test_bad_q_raises(q):
    robot = robots.puma560()
    with pytest.raises(InvalidInput) as info:
        robot.fk(q)
    with pytest.raises(InvalidInput):
        robot.jacobian(q)
    assert "6" in str(info.value) or "NaN" in str(info.value)


def test_bad_q_in_batch_names_the_configuration():
    Q = np.zeros((5, 6))
    Q[3, 2] = math.nan
    with pytest.raises(InvalidInput, match="configuration 3, joint 2"):
        robots.puma560().fk(Q)
    with pytest.raises(InvalidInput):
        robots.puma560().fk("abc")


def test_model_errors():
    with pytest.raises(InvalidParameter, match="lower limit"):
        Robot.from_dh(a=[1.0], d=[0], alpha=[0], lower=[1.0], upper=[0.0])
    with pytest.raises(ModelError, match="zero length"):
        Joint("j", axis=np.zeros(3))
    with pytest.raises(ModelError, match="unknown type"):
        Joint("j", type="spherical")  # type: ignore[arg-type]
    with pytest.raises(ModelError, match="finite limits"):
        Joint("j", type="prismatic")
    with pytest.raises(ModelError, match="unique"):
        Robot([Joint("j"), Joint("j")])
    with pytest.raises(ModelError, match="rotation"):
        Joint("j", origin=np.diag([1.0, 1.0, 2.0, 1.0]))
    with pytest.raises(ModelError, match="entries"):
        Robot.from_dh(a=[1.0, 2.0], d=[0], alpha=[0, 0])
    with pytest.raises(ModelError, match="convention"):
        Robot.from_dh(a=[1.0], d=[0], alpha=[0], convention="craig")  # type: ignore[arg-type]
    with pytest.raises(ModelError, match="built-in robots"):
        robots.get("r2d2")
    for exc in (InvalidInput, InvalidParameter, ModelError):
        assert issubclass(exc, RobustikError) and issubclass(exc, ValueError)


def test_outputs_are_fresh_arrays(rng):
    robot = robots.ur5()
    q = robot.random_q(rng)
    T1, T2 = robot.fk(q), robot.fk(q)
    T1[0, 0] = 123.0
    assert T2[0, 0] != 123.0
    assert not robot.lower.flags.writeable and not robot.upper.flags.writeable


def test_pose_error_is_the_twist_to_the_target(rng):
    robot = robots.panda()
    q = robot.random_q(rng)
    T = robot.fk(q)
    dq = 1e-6 * rng.standard_normal(robot.n)
    e = pose_error(robot.fk(q + dq), T)
    np.testing.assert_allclose(e, robot.jacobian(q) @ dq, atol=1e-11)
    np.testing.assert_array_equal(pose_error(T, T), np.zeros(6))


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-5, 0.3, 2.0, math.pi - 1e-3, math.pi - 1e-7, math.pi])
def test_so3_log_inverts_exp(angle, rng):
    for _ in range(20):
        axis = rng.standard_normal(3)
        axis /= np.linalg.norm(axis)
        w = so3_log(so3_exp(angle * axis))
        assert np.linalg.norm(w) == pytest.approx(angle, abs=1e-9)
        np.testing.assert_allclose(so3_exp(w), so3_exp(angle * axis), atol=1e-9)


def test_sincos_matches_the_math_library():
    # The kernels' own sine and cosine (vectorisable) against libm, over every range a joint sees,
    # the quadrant boundaries, zeros and tiny angles, and the fallback beyond SINCOS_MAX.
    rng = np.random.default_rng(7)
    x = np.concatenate(
        [
            rng.uniform(-4.0, 4.0, 20000),
            rng.uniform(-SINCOS_MAX, SINCOS_MAX, 20000),
            np.arange(-400, 401) * (math.pi / 4),
            np.nextafter(np.arange(-400, 401) * (math.pi / 4), math.inf),
            [0.0, -0.0, 1e-300, 5e-324, SINCOS_MAX, -SINCOS_MAX, np.nextafter(SINCOS_MAX, math.inf), 1e300],
        ]
    )
    s, c = sincos_many(x)
    ms, mc = np.sin(x), np.cos(x)
    # Within 3 units in the last place of libm's value (measured 2.0 against glibc; ours is within
    # 2.1 of the exact value and a libm within 0.5-1, so 3 holds whatever the platform's libm).
    assert np.all(np.abs(s - ms) <= 3 * np.spacing(np.abs(ms)))
    assert np.all(np.abs(c - mc) <= 3 * np.spacing(np.abs(mc)))
    # The same inside the compiled kernels (compiled with fast-math flags that must not reorder the
    # reduction): a single revolute joint about z, whose pose is Rz(q), single and batched.
    turn = Robot([Joint("z", "continuous", np.eye(4), np.array([0.0, 0.0, 1.0]))])
    T = turn.fk(x[:, None])
    for k in rng.integers(0, x.size, 300):
        np.testing.assert_array_equal(turn.fk(x[k : k + 1])[:2, 0], T[k, :2, 0])
    for got, want in ((T[:, 1, 0], ms), (T[:, 0, 0], mc), (-T[:, 0, 1], ms)):
        assert np.all(np.abs(got - want) <= 3 * np.spacing(np.abs(want)))


@nb.njit(cache=False)
def sincos_many(x):
    s = np.empty_like(x)
    c = np.empty_like(x)
    for i in range(x.size):
        s[i], c[i] = sincos(x[i])
    return s, c


@pytest.mark.parametrize("count", [1, 31, 32, 33, 70])
def test_batch_blocks_match_single_with_prismatic_and_oblique_axes(count, rng):
    # The batch walks blocks of LANES configurations together; partial blocks, a prismatic joint,
    # oblique axes and a continuous joint many turns out (beyond SINCOS_MAX) must not change a bit of
    # the answer beyond rounding.
    robot = Robot(
        [
            Joint("a", "revolute", transl(0.1, -0.2, 0.3) @ rotx(0.4), np.array([1.0, 2.0, -0.5]), -3, 3),
            Joint("b", "prismatic", transl(0.3, 0, 0.1), np.array([0.0, 1.0, 1.0]), -0.5, 0.5),
            Joint("c", "continuous", rotz(0.3) @ transl(0, 0.2, 0), np.array([0.0, 0.0, -1.0])),
            Joint("d", "revolute", transl(0, 0, 0.4), np.array([0.3, -0.1, 0.9]), -2, 2),
        ],
        tip=transl(0.05, 0.0, 0.1) @ rotx(1.0),
    )
    Q = robot.random_q(rng, count)
    Q[::3, 2] += 2 * math.pi * 40000  # about 2.5e5 rad: the library fallback
    T, J = robot.fk_jacobian(Q)
    origins, axes = robot.joint_axes(Q)
    for k, q in enumerate(Q):
        Tk, Jk = robot.fk_jacobian(q)
        np.testing.assert_allclose(T[k], Tk, atol=1e-14)
        np.testing.assert_allclose(J[k], Jk, atol=1e-14)
        ok, ak = robot.joint_axes(q)
        np.testing.assert_allclose(origins[k], ok, atol=1e-14)
        np.testing.assert_allclose(axes[k], ak, atol=1e-14)
    wrapped = Q.copy()
    wrapped[:, 2] = np.remainder(wrapped[:, 2], 2 * math.pi)
    np.testing.assert_allclose(robot.fk(wrapped), T, atol=1e-9)  # 2.5e5 rad carries ~3e-11 rad of rounding


_BATCH_SCRIPT = """
import sys
import numpy as np
from robustik import robots
robot = robots.get("panda")
Q = np.random.default_rng(0).uniform(robot.lower, robot.upper, (500, robot.n))
T, J = robot.fk_jacobian(Q)
np.savez(sys.argv[1], T=T, J=J)
"""


def test_a_batch_is_the_same_bit_for_bit_whether_its_kernel_was_compiled_or_loaded(tmp_path):
    # numba optimises a parallel kernel compiled in the process otherwise than the same kernel loaded
    # from its cache; with reassociation allowed the batch's last bits then depended on which (221 of
    # 8,000 pose entries and 1,233 of 21,000 Jacobian entries of this batch differed). The first
    # process compiles into an empty cache, the second loads it.
    import os
    import subprocess
    import sys

    env = dict(os.environ, ROBUSTIK_CACHE_DIR=str(tmp_path / "cache"))
    for name in ("compiled", "loaded"):
        subprocess.run(
            [sys.executable, "-c", _BATCH_SCRIPT, str(tmp_path / f"{name}.npz")], env=env, check=True
        )
    compiled, loaded = np.load(tmp_path / "compiled.npz"), np.load(tmp_path / "loaded.npz")
    np.testing.assert_array_equal(compiled["T"], loaded["T"])
    np.testing.assert_array_equal(compiled["J"], loaded["J"])
    # and the batch agrees with the kinematics of each configuration to rounding
    robot = robots.get("panda")
    Q = np.random.default_rng(0).uniform(robot.lower, robot.upper, (500, robot.n))
    for i in (0, 249, 499):
        T, J = robot.fk_jacobian(Q[i])
        np.testing.assert_allclose(loaded["T"][i], T, atol=1e-14)
        np.testing.assert_allclose(loaded["J"][i], J, atol=1e-14)
