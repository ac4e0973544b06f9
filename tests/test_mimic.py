"""Mimic joints against Pinocchio (built with ``mimic=True``) and finite differences.

Every root-to-leaf chain with at least three moving joints of every URDF that the
``example-robot-data`` package ships is loaded and compared with Pinocchio's frame placement and
``LOCAL_WORLD_ALIGNED`` frame Jacobian, single and batched; hand-written chains cover what those
files lack (multipliers other than 1, offsets, a prismatic joint that follows a revolute one, a mimic
of a mimic, a master off the chain).
"""

from __future__ import annotations

import importlib.metadata
import math
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from robustik import ModelError, Robot, URDFError, ik
from robustik.model import Joint, Mimic
from robustik.model.checks import finite_difference_jacobian

pin = pytest.importorskip("pinocchio")

TOLERANCE = 1e-9
CONFIGURATIONS = 8


def example_robot_data_urdfs() -> list[Path]:
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        return []
    files = {
        Path(str(dist.locate_file(f)))
        for f in dist.files or ()
        if f.as_posix().endswith(".urdf") and "example-robot-data/robots/" in f.as_posix()
    }
    return sorted(files)


def chains(path: Path, min_moving: int = 3) -> list[tuple[str, str, int]]:
    """``(root, leaf, moving joints)`` of each root-to-leaf path with ``min_moving`` moving joints or more."""
    root = ET.parse(path).getroot()
    above = {}
    for j in root.findall("joint"):
        above[j.find("child").get("link")] = (j.get("type"), j.find("parent").get("link"))
    parents = {p for _, p in above.values()}
    out = []
    for leaf in above:
        if leaf in parents:
            continue
        cur, moving = leaf, 0
        while cur in above:
            kind, cur = above[cur]
            moving += kind != "fixed"
        if moving >= min_moving:
            out.append((cur, leaf, moving))
    return sorted(out)


def xml_mimics(path_or_xml: Path | str) -> dict[str, tuple[str, float, float]]:
    """``joint -> (master, multiplier, offset)`` as the URDF's ``<mimic>`` elements state them."""
    root = ET.parse(path_or_xml).getroot() if isinstance(path_or_xml, Path) else ET.fromstring(path_or_xml)
    names = {j.get("name") for j in root.findall("joint")}
    out = {}
    for j in root.findall("joint"):
        m = j.find("mimic")
        # A mimic of a joint that the file does not declare is ignored (with a warning, by the loader).
        if m is not None and j.get("type") != "fixed" and m.get("joint") in names:
            out[j.get("name")] = (m.get("joint"), float(m.get("multiplier", 1)), float(m.get("offset", 0)))
    return out


def pin_model(path_or_xml: Path | str) -> tuple[Any, bool]:
    """Pinocchio's model with mimic joints, or without them (``False``) where Pinocchio refuses them.

    Pinocchio (4.1) builds no mimic joint whose master comes later in the tree (the Psyonic hands,
    Romeo, TALOS v2); those files are compared joint by joint, each chain joint driven by the position
    its ``<mimic>`` element gives.
    """
    build = pin.buildModelFromUrdf if isinstance(path_or_xml, Path) else pin.buildModelFromXML
    try:
        return build(str(path_or_xml), mimic=True), True
    except ValueError:
        return build(str(path_or_xml)), False


def set_pin(model: Any, q_pin: np.ndarray, name: str, value: float) -> None:
    joint = model.joints[model.getJointId(name)]
    if joint.nq == 2:  # continuous: cos and sin
        q_pin[joint.idx_q : joint.idx_q + 2] = (math.cos(value), math.sin(value))
    elif joint.nq == 1:
        q_pin[joint.idx_q] = value


def largest_differences(
    model: Any, robot: Robot, qs: np.ndarray, with_mimic: bool, mimics: dict[str, tuple[str, float, float]]
) -> tuple[float, float]:
    """Largest pose and Jacobian differences over ``qs`` (tip relative to base, in the base frame).

    With Pinocchio's mimic joints, our variables are set by name and the Jacobian columns are the
    masters'. Without, every chain joint is set from the URDF's ``<mimic>`` (``a q_master + b``,
    followed to the master that mimics none) and the Jacobian is Pinocchio's joint columns times the
    (m, n) matrix of multipliers.
    """
    data = model.createData()
    base_id, tip_id = model.getFrameId(robot.links[0]), model.getFrameId(robot.links[-1])
    chain = [j.name for j in robot.joints]
    coupling = []  # per chain joint: (variable index, a, b), from the XML
    for name in chain:
        a, b, cur = 1.0, 0.0, name
        while cur in mimics:
            cur, mult, off = mimics[cur]
            a, b = a * mult, a * off + b
        coupling.append((robot.joint_names.index(cur), a, b))
    S = np.zeros((len(chain), robot.n))
    for k, (v, a, _) in enumerate(coupling):
        S[k, v] = a
    names = robot.joint_names if with_mimic else chain
    columns = [model.joints[model.getJointId(name)].idx_v for name in names]
    T_batch, J_batch = robot.fk_jacobian(qs)
    pose = jac = 0.0
    for q, Tb, Jb in zip(qs, T_batch, J_batch, strict=True):
        q_pin = pin.neutral(model)
        if with_mimic:
            for name, value in zip(robot.joint_names, q, strict=True):
                set_pin(model, q_pin, name, value)
        else:
            for name, (v, a, b) in zip(chain, coupling, strict=True):
                set_pin(model, q_pin, name, a * q[v] + b)
        pin.forwardKinematics(model, data, q_pin)
        pin.updateFramePlacements(model, data)
        oMb, oMt = data.oMf[base_id], data.oMf[tip_id]
        T_ref = (oMb.inverse() * oMt).homogeneous
        J_world = pin.computeFrameJacobian(model, data, q_pin, tip_id, pin.LOCAL_WORLD_ALIGNED)[:, columns]
        if not with_mimic:
            J_world = J_world @ S
        R = oMb.rotation.T  # world to base
        J_ref = np.vstack([R @ J_world[:3], R @ J_world[3:]])
        T, J = robot.fk_jacobian(q)
        pose = max(pose, float(np.max(np.abs(T - T_ref))), float(np.max(np.abs(Tb - T))))
        jac = max(jac, float(np.max(np.abs(J - J_ref))), float(np.max(np.abs(Jb - J))))
    return pose, jac


URDFS = example_robot_data_urdfs()


@pytest.mark.skipif(not URDFS, reason="example-robot-data is not installed")
def test_every_example_robot_data_chain_loads_and_matches_pinocchio(rng):
    compared = with_mimic = with_pin_mimic = coupled = warned = 0
    for path in URDFS:
        found = chains(path)
        if not found:  # ur3.urdf, which Pinocchio refuses (its <robot> has no name), has no chain of 3
            continue
        model, pin_mimic = pin_model(path)
        mimics = xml_mimics(path)
        for base, tip, moving in found:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                robot = Robot.from_urdf(path, base=base, tip=tip)
            for w in caught:  # the Psyonic hands' fingers mimic "index_q1" for "Left_index_q1"
                assert path.name == "alex_psyonic_hands.urdf", str(w.message)
                assert "which is not a joint of the URDF; it moves as a joint of its own" in str(w.message)
                warned += 1
            assert len(robot.joints) == moving
            coupled += robot.n < len(robot.joints)
            qs = robot.random_q(rng, CONFIGURATIONS)
            pose, jac = largest_differences(model, robot, qs, pin_mimic, mimics)
            on_chain = any(j.mimic is not None for j in robot.joints)
            with_mimic += on_chain
            with_pin_mimic += on_chain and pin_mimic
            assert pose <= TOLERANCE, (path.name, tip, pose)
            assert jac <= TOLERANCE, (path.name, tip, jac)
            compared += 1
    # 494 chains in example-robot-data 6.0; 42 with a mimic joint (grippers, hands; 18 compared with
    # Pinocchio's mimic joints), 28 with a variable that drives two joints or more; 8 fingers of the
    # Psyonic hands mimic a missing joint.
    assert compared >= 249
    assert with_mimic >= 40
    assert with_pin_mimic >= 18  # the others are in files Pinocchio builds without mimic joints only
    assert coupled >= 20
    assert warned >= 4


@pytest.mark.skipif(not URDFS, reason="example-robot-data is not installed")
def test_variables_and_limits_follow_the_masters_as_in_pinocchio():
    path = next(p for p in URDFS if p.name == "panda.urdf")
    model = pin.buildModelFromUrdf(str(path), mimic=True)
    robot = Robot.from_urdf(path, tip="panda_rightfinger")  # finger_joint2 mimics finger_joint1
    assert robot.joints[-1].name == "panda_finger_joint2"
    assert robot.joints[-1].mimic == Mimic("panda_finger_joint1", 1.0, 0.0)
    assert robot.joint_names[-1] == "panda_finger_joint1"  # the master off the chain is the variable
    for i, name in enumerate(robot.joint_names):
        joint = model.joints[model.getJointId(name)]
        assert robot.lower[i] == model.lowerPositionLimit[joint.idx_q]
        assert robot.upper[i] == model.upperPositionLimit[joint.idx_q]


def link(name: str) -> str:
    return f'<link name="{name}"/>'


def joint(name, parent, child, kind, xyz, rpy, axis, extra="", limit='lower="-1.2" upper="0.9"'):
    body = f'<origin xyz="{xyz}" rpy="{rpy}"/>'
    if kind != "fixed":
        body += f'<axis xyz="{axis}"/>'
        if kind != "continuous":
            body += f'<limit {limit} effort="1" velocity="2"/>'
    return (
        f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
        f"{body}{extra}</joint>"
    )


# A chain whose joints j3, j4 and j6 follow others: j3 = -2 j1 + 0.3 (revolute), j4 = 0.05 j2 - 0.01
# (prismatic after revolute), j6 = 1.5 j3 - 0.2 (a mimic of a mimic: -3 j1 + 0.25); j5 follows "m",
# a joint off the chain (a branch), which becomes a variable.
M3 = '<mimic joint="j1" multiplier="-2" offset="0.3"/>'
M4 = '<mimic joint="j2" multiplier="0.05" offset="-0.01"/>'
M5 = '<mimic joint="m" multiplier="0.5"/>'
M6 = '<mimic joint="j3" multiplier="1.5" offset="-0.2"/>'
COUPLED = (
    '<robot name="coupled">'
    + "".join(link(f"l{i}") for i in range(8))
    + link("side")
    + joint("j1", "l0", "l1", "revolute", "0.1 0 0.2", "0.3 -0.2 0.1", "0 0 1")
    + joint("j2", "l1", "l2", "continuous", "0 0.3 0", "0 0.5 0", "0.6 0 0.8")
    + joint("m", "l2", "side", "revolute", "0.1 0.1 0", "0 0 0", "1 0 0", limit='lower="-0.4" upper="0.7"')
    + joint("j3", "l2", "l3", "revolute", "0.25 0 0.1", "0.1 0 0", "0 1 0", M3)
    + joint("j4", "l3", "l4", "prismatic", "0 0 0.2", "0 0 0.4", "1 1 0", M4)
    + joint("f", "l4", "l5", "fixed", "0.05 0 0", "0 0 1.1", "")
    + joint("j5", "l5", "l6", "revolute", "0 0.2 0", "0.7 0 0", "0 0 1", M5)
    + joint("j6", "l6", "l7", "revolute", "0.15 0 0", "0 0 0", "1 0 0", M6)
    + "</robot>"
)  # fmt: skip


def test_coupled_chain_matches_pinocchio_and_finite_differences(rng):
    robot = Robot.from_urdf(COUPLED, tip="l7")
    assert robot.joint_names == ("j1", "j2", "m")
    assert robot.joint_types == ("revolute", "continuous", "revolute")
    assert robot.joint_variables == (0, 1, 0, 1, 2, 0)
    np.testing.assert_array_equal(robot.lower, [-1.2, -np.inf, -0.4])
    q = np.array([0.4, -1.1, 0.6])
    np.testing.assert_allclose(
        robot.chain_q(q), [0.4, -1.1, -2 * 0.4 + 0.3, 0.05 * -1.1 - 0.01, 0.3, 1.5 * (-0.5) - 0.2], atol=1e-15
    )
    model, pin_mimic = pin_model(COUPLED)
    qs = robot.random_q(rng, 50)
    pose, jac = largest_differences(model, robot, qs, pin_mimic, xml_mimics(COUPLED))
    assert pose <= TOLERANCE
    assert jac <= TOLERANCE
    for q in qs[:10]:
        np.testing.assert_allclose(robot.jacobian(q), finite_difference_jacobian(robot, q), atol=1e-8)


def test_coupled_chain_equals_the_chain_of_its_joint_positions(rng):
    # The same chain without <mimic>, driven by chain_q(q): the poses agree exactly in meaning.
    robot = Robot.from_urdf(COUPLED, tip="l7")
    free = Robot([Joint(j.name, j.type, j.origin, j.axis, -9, 9) for j in robot.joints], robot.tip)
    for q in robot.random_q(rng, 20):
        np.testing.assert_allclose(robot.fk(q), free.fk(robot.chain_q(q)), atol=1e-13)
        # J = J_free S, S the (m, n) matrix of multipliers.
        S = np.zeros((len(robot.joints), robot.n))
        for k, v in enumerate(robot.joint_variables):
            S[k, v] = robot._coupling[0][k]
        np.testing.assert_allclose(robot.jacobian(q), free.jacobian(robot.chain_q(q)) @ S, atol=1e-13)


def test_position_ik_and_joint_axes_on_a_coupled_chain(rng):
    robot = Robot.from_urdf(COUPLED, tip="l7")
    origins, axes = robot.joint_axes(robot.mid_q())
    assert origins.shape == axes.shape == (3, 3)
    np.testing.assert_allclose(np.linalg.norm(axes, axis=1), 1.0)
    for q in robot.random_q(rng, 5):
        target = robot.fk(q)
        res = ik(robot, target, seed=0, tol_pos=1e-6, tol_rot=1e-2)
        assert res.pos_error <= 1e-6
        assert robot.within_limits(res.q)


def test_hand_built_mimic_joints_and_their_errors():
    j1 = Joint("a")
    with pytest.raises(ModelError, match="neither on the chain nor among the masters"):
        Robot([j1, Joint("b", mimic=Mimic("ghost"))])
    with pytest.raises(ModelError, match="cycle"):
        Robot([Joint("b", mimic=Mimic("c")), Joint("c", mimic=Mimic("b"))])
    with pytest.raises(ModelError, match="drive no joint"):
        Robot([j1], masters=[Joint("unused")])
    with pytest.raises(ModelError, match="finite"):
        Mimic("a", multiplier=math.nan)
    with pytest.raises(ModelError, match="master joint's name"):
        Mimic("")
    with pytest.raises(ModelError, match="must be a Mimic"):
        Joint("b", mimic="a")  # type: ignore[arg-type]
    robot = Robot([j1, Joint("b", mimic=Mimic("a", -1.0))])
    assert robot.n == 1


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ('<mimic joint="f"/>', "mimics joint 'f', which is fixed"),
        ('<mimic joint="j1" multiplier="inf"/>', "multiplier is inf"),
    ],
)
def test_bad_mimic_in_urdf_names_the_file(extra, message):
    xml = (
        '<robot name="r">'
        + "".join(link(f"l{i}") for i in range(3))
        + link("x")
        + joint("j1", "l0", "l1", "revolute", "0 0 0.1", "0 0 0", "0 0 1")
        + joint("f", "l1", "x", "fixed", "0 0 0", "0 0 0", "")
        + joint("j2", "l1", "l2", "revolute", "0 0 0.1", "0 0 0", "0 1 0", extra)
        + "</robot>"
    )
    with pytest.raises(URDFError, match=message) as info:
        Robot.from_urdf(xml, tip="l2")
    assert info.value.source == "<string>"


def test_mimic_of_a_missing_joint_moves_on_its_own_with_a_warning():
    xml = (
        '<robot name="r">'
        + "".join(link(f"l{i}") for i in range(3))
        + joint("j1", "l0", "l1", "revolute", "0 0 0.1", "0 0 0", "0 0 1")
        + joint("j2", "l1", "l2", "revolute", "0 0 0.1", "0 0 0", "0 1 0", '<mimic joint="ghost"/>')
        + "</robot>"
    )
    with pytest.warns(UserWarning, match="<string>: joint 'j2' mimics 'ghost', which is not a joint of"):
        robot = Robot.from_urdf(xml)
    assert robot.joint_names == ("j1", "j2")
