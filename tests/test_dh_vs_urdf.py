"""The built-in DH robots against the URDF of the same robot in example-robot-data.

For each pair the constant transforms A (base) and B (tool) in ``T_urdf(q) = A · T_dh(q) · B`` are
found numerically once, by linear least squares over a few configurations, and then checked to be
constant over 100 random configurations and equal to a simple documented expression:

* ``panda()`` and ``panda_link8`` (the flange): A = B = identity.
* ``panda(tool=PANDA_HAND_TCP)`` and ``panda_hand_tcp``: A = B = identity.
* ``ur5()`` and ``base_link`` -> ``tool0`` of the ROS-Industrial description: A = Rz(pi) (the URDF's
  ``base_link`` is turned half a turn about z from the DH base, which is the URDF's ``base`` frame) and
  B = identity (the DH flange is ``tool0``).

example-robot-data ships no Puma 560 URDF: ``puma560()`` is compared with the product of the DH
matrices of its published table instead.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from robustik import ModelError, Robot, robots
from robustik.robots import external

TOLERANCE = 1e-10


def example_robot_data_urdf(relative: str) -> Path:
    """The example-robot-data file, or a skip when the package or the file is missing."""
    try:
        return external.example_robot_data_urdf(relative)
    except ModelError as exc:
        pytest.skip(str(exc))


def rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])


def fit_fixed_transforms(T_urdf: np.ndarray, T_dh: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Constant A and B with ``T_urdf[k] = A @ T_dh[k] @ B`` for every sample k, by least squares.

    With X = B^-1 the equations ``T_urdf X = A T_dh`` are linear: first the rotations
    ``R_u R_X = R_A R_d`` (a null vector of a stacked Kronecker system, scaled to det R_A = 1), then
    the translations ``R_u x + p_u = R_A p_d + a``.
    """
    eye = np.eye(3)
    rows = []
    for Tu, Td in zip(T_urdf, T_dh, strict=True):
        # Column-major vec: vec(R_u R_X) = (I kron R_u) vec(R_X), vec(R_A R_d) = (R_d^T kron I) vec(R_A).
        rows.append(np.hstack([np.kron(eye, Tu[:3, :3]), -np.kron(Td[:3, :3].T, eye)]))
    _, sv, vt = np.linalg.svd(np.vstack(rows))
    assert sv[-2] > 1e-3, "the samples do not determine the fixed transforms uniquely"
    R_X = vt[-1, :9].reshape(3, 3, order="F")
    R_A = vt[-1, 9:].reshape(3, 3, order="F")
    scale = np.cbrt(np.linalg.det(R_A))
    R_X, R_A = R_X / scale, R_A / scale
    lhs = np.vstack([np.hstack([Tu[:3, :3], -eye]) for Tu in T_urdf])
    rhs = np.concatenate([R_A @ Td[:3, 3] - Tu[:3, 3] for Tu, Td in zip(T_urdf, T_dh, strict=True)])
    solution = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    X, A = np.eye(4), np.eye(4)
    X[:3, :3], X[:3, 3] = R_X, solution[:3]
    A[:3, :3], A[:3, 3] = R_A, solution[3:]
    return A, np.linalg.inv(X)


PAIRS = {
    # name: (DH robot, URDF, URDF base, URDF tip, documented A, documented B)
    "panda_flange": (
        robots.panda,
        "panda_description/urdf/panda.urdf",
        "panda_link0",
        "panda_link8",
        np.eye(4),
        np.eye(4),
    ),
    "panda_hand_tcp": (
        lambda: robots.panda(tool=robots.PANDA_HAND_TCP),
        "panda_description/urdf/panda.urdf",
        "panda_link0",
        "panda_hand_tcp",
        np.eye(4),
        np.eye(4),
    ),
    "ur5_tool0": (
        robots.ur5,
        "ur_description/urdf/ur5_robot.urdf",
        "base_link",
        "tool0",
        rot_z(math.pi),
        np.eye(4),
    ),
}


@pytest.mark.parametrize("name", sorted(PAIRS))
def test_dh_and_urdf_frames_differ_by_documented_constants(name, rng):
    make_dh, relative, base, tip, A_doc, B_doc = PAIRS[name]
    dh = make_dh()
    urdf = Robot.from_urdf(example_robot_data_urdf(relative), base=base, tip=tip)
    assert dh.joint_names == urdf.joint_names
    qs = dh.random_q(rng, 100)
    T_dh, T_urdf = dh.fk(qs), urdf.fk(qs)
    A, B = fit_fixed_transforms(T_urdf[:8], T_dh[:8])  # found once, from a few configurations
    np.testing.assert_allclose(A, A_doc, atol=1e-9)
    np.testing.assert_allclose(B, B_doc, atol=1e-9)
    # Constant over all configurations, with the documented expressions themselves.
    np.testing.assert_allclose(A_doc @ T_dh @ B_doc, T_urdf, atol=TOLERANCE)
    # B = I, so the tips coincide and the Jacobians differ only by A's rotation of both halves.
    R = A_doc[:3, :3]
    J_dh, J_urdf = dh.jacobian(qs), urdf.jacobian(qs)
    np.testing.assert_allclose(R @ J_dh[:, :3], J_urdf[:, :3], atol=TOLERANCE)
    np.testing.assert_allclose(R @ J_dh[:, 3:], J_urdf[:, 3:], atol=TOLERANCE)


def test_fit_recovers_known_transforms(rng):
    # The fit itself, on a made-up pair: A and B arbitrary rigid transforms.
    dh = robots.puma560()
    A = rot_z(0.7) @ np.array([[1, 0, 0, 0.1], [0, 0, -1, -0.2], [0, 1, 0, 0.3], [0, 0, 0, 1.0]])
    B = np.array([[0, 1, 0, 0.05], [-1, 0, 0, 0.0], [0, 0, 1, 0.12], [0, 0, 0, 1.0]])
    T_dh = dh.fk(dh.random_q(rng, 8))
    A_fit, B_fit = fit_fixed_transforms(A @ T_dh @ B, T_dh)
    np.testing.assert_allclose(A_fit, A, atol=1e-10)
    np.testing.assert_allclose(B_fit, B, atol=1e-10)


def test_panda_limits_and_speeds_agree():
    dh = robots.panda()
    urdf = Robot.from_urdf(example_robot_data_urdf("panda_description/urdf/panda.urdf"), tip="panda_link8")
    np.testing.assert_array_equal(dh.lower, urdf.lower)
    np.testing.assert_array_equal(dh.upper, urdf.upper)
    np.testing.assert_array_equal(dh.max_speed, urdf.max_speed)


# ROS-Industrial limits the UR5 elbow to +-pi (self-collision); UR's specification and ur5() give
# every joint +-2 pi.
UR5_URDF_STRICTER = {"elbow_joint": (-math.pi, math.pi)}


def test_ur5_limits_agree_where_the_urdf_states_them():
    dh = robots.ur5()
    urdf = Robot.from_urdf(example_robot_data_urdf("ur_description/urdf/ur5_robot.urdf"), tip="tool0")
    for i, name in enumerate(dh.joint_names):
        if name in UR5_URDF_STRICTER:
            np.testing.assert_allclose((urdf.lower[i], urdf.upper[i]), UR5_URDF_STRICTER[name], atol=1e-11)
            assert dh.lower[i] <= urdf.lower[i] < urdf.upper[i] <= dh.upper[i]
        else:
            np.testing.assert_allclose(urdf.lower[i], dh.lower[i], atol=1e-11)
            np.testing.assert_allclose(urdf.upper[i], dh.upper[i], atol=1e-11)
    # Speeds: the URDF rounds UR's 180 deg/s up to 3.15 rad/s (3.2 at the wrist); ur5() keeps pi.
    np.testing.assert_array_equal(urdf.max_speed, [3.15, 3.15, 3.15, 3.2, 3.2, 3.2])
    assert np.all(dh.max_speed <= urdf.max_speed)
    np.testing.assert_allclose(dh.max_speed, urdf.max_speed, rtol=0.02)


# The Puma 560's table as published (Corke and Armstrong-Helouvry 1994, standard DH): example-robot-data
# ships no Puma 560 URDF, so puma560() is checked against the product of its DH matrices instead.
PUMA_A = (0.0, 0.4318, 0.0203, 0.0, 0.0, 0.0)
PUMA_D = (0.0, 0.0, 0.15005, 0.4318, 0.0, 0.0)
PUMA_ALPHA_DEG = (90, 0, -90, 90, -90, 0)
PUMA_LIMITS_DEG = ((-160, 160), (-45, 225), (-225, 45), (-110, 170), (-100, 100), (-266, 266))


def _standard_dh(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    """Rz(theta) Tz(d) Tx(a) Rx(alpha), written out."""
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    return np.array(
        [[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0, sa, ca, d], [0, 0, 0, 1]]
    )


def test_puma560_matches_its_published_dh_table(rng):
    robot = robots.puma560()
    np.testing.assert_array_equal(robot.lower, np.radians([lo for lo, _ in PUMA_LIMITS_DEG]))
    np.testing.assert_array_equal(robot.upper, np.radians([hi for _, hi in PUMA_LIMITS_DEG]))
    for q in robot.random_q(rng, 100):
        T = np.eye(4)
        for i in range(6):
            T = T @ _standard_dh(q[i], PUMA_D[i], PUMA_A[i], math.radians(PUMA_ALPHA_DEG[i]))
        # Two ways of rounding six products of 4 x 4 matrices whose entries are at most ~1 (m or
        # unitless): a few ulps apart.
        np.testing.assert_allclose(robot.fk(q), T, rtol=0, atol=5e-15)
