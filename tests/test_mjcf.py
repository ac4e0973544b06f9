"""MJCF models against MuJoCo's own kinematics (``mj_kinematics``, ``mj_jacBody``, ``mj_jacSite``).

The arm fixtures are written by MuJoCo itself from the example-robot-data URDFs (MuJoCo compiles the
URDF, without its meshes, and ``mj_saveLastXML`` writes the MJCF); small hand-written documents cover
what that route never produces: angles in degrees, ``default`` classes, ``childclass``, sites, ``ref``,
Euler angles, joint ``range`` without ``limited``, several joints in one body, slide joints.
"""

from __future__ import annotations

import math
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from robustik import MJCFError, ModelError, Robot, UnknownLinkError
from robustik.model.checks import finite_difference_jacobian
from robustik.robots.external import example_robot_data_urdf

mujoco = pytest.importorskip("mujoco")
etree = pytest.importorskip("lxml.etree")

TOLERANCE = 1e-9
# mj_saveLastXML writes 6 significant digits (a quaternion 0.707107): against the URDF, the poses of
# an arm of a metre agree to about 1e-6 m.
SAVED_DIGITS = 1e-5

ARMS = {
    "panda": ("panda_description/urdf/panda.urdf", None, "panda_hand_tcp"),
    "ur10": ("ur_description/urdf/ur10_robot.urdf", None, "tool0"),
    "xarm7": ("xarm_description/urdf/xarm7.urdf", None, "link_eef"),
    "kinova": ("kinova_description/robots/kinova.urdf", None, "j2s6s200_end_effector"),
    "z1": ("z1_description/urdf/z1.urdf", None, "link06"),
    "so101": ("so_arm_description/urdf/so101.urdf", None, "gripper_frame_link"),
    "baxter_left": ("baxter_description/urdf/baxter.urdf", "torso", "left_gripper"),
    "talos_left_arm": ("talos_data/robots/talos_left_arm.urdf", None, "gripper_left_base_link"),
}


def urdf_path(relative: str) -> Path:
    try:
        return example_robot_data_urdf(relative)
    except ModelError as exc:
        pytest.skip(str(exc))


def mjcf_from_urdf(urdf: Path, out: Path) -> Path:
    """MuJoCo's MJCF of a URDF: compiled by MuJoCo (meshes dropped, massless links kept), then saved."""
    root = etree.parse(str(urdf)).getroot()
    for element in list(root.iter("visual", "collision")):
        element.getparent().remove(element)
    extension = etree.SubElement(root, "mujoco")
    etree.SubElement(
        extension,
        "compiler",
        fusestatic="false",
        discardvisual="true",
        boundmass="1e-6",
        boundinertia="1e-12",
    )
    model = mujoco.MjModel.from_xml_string(etree.tostring(root).decode())
    mujoco.mj_saveLastXML(str(out), model)
    return out


@pytest.fixture(scope="module")
def arm_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("mjcf")
    return {
        name: mjcf_from_urdf(urdf_path(rel), folder / f"{name}.xml") for name, (rel, _, _) in ARMS.items()
    }


def mujoco_pose_jacobian(model: Any, robot: Robot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo's pose and Jacobian of our tip relative to our base body, for our joints set to ``q``."""
    data = mujoco.MjData(model)
    data.qpos[:] = model.qpos0
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in robot.joint_names]
    for i, value in zip(ids, q, strict=True):
        data.qpos[model.jnt_qposadr[i]] = value
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    base = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, robot.links[0])
    jp, jr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, robot.links[-1])
    if site >= 0:
        p, R = data.site_xpos[site], data.site_xmat[site].reshape(3, 3)
        mujoco.mj_jacSite(model, data, jp, jr, site)
    else:
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, robot.links[-1])
        p, R = data.xpos[body], data.xmat[body].reshape(3, 3)
        mujoco.mj_jacBody(model, data, jp, jr, body)
    Rb, pb = data.xmat[base].reshape(3, 3), data.xpos[base]
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = Rb.T @ R, Rb.T @ (p - pb)
    columns = [model.jnt_dofadr[i] for i in ids]
    return T, np.vstack([Rb.T @ jp[:, columns], Rb.T @ jr[:, columns]])


def assert_matches_mujoco(model: Any, robot: Robot, qs: np.ndarray) -> None:
    T_batch, J_batch = robot.fk_jacobian(qs)
    for q, Tb, Jb in zip(qs, T_batch, J_batch, strict=True):
        T_ref, J_ref = mujoco_pose_jacobian(model, robot, q)
        np.testing.assert_allclose(Tb, T_ref, rtol=0, atol=TOLERANCE)
        np.testing.assert_allclose(Jb, J_ref, rtol=0, atol=TOLERANCE)


@pytest.mark.parametrize("name", sorted(ARMS))
def test_arms_match_mujoco_and_their_urdf(name, arm_files, rng):
    rel, base, tip = ARMS[name]
    path = arm_files[name]
    robot = Robot.from_mjcf(path, base=base, tip=tip)
    model = mujoco.MjModel.from_xml_path(str(path))
    assert_matches_mujoco(model, robot, robot.random_q(rng, 20))
    urdf = Robot.from_urdf(urdf_path(rel), base=base, tip=tip)
    assert robot.joint_names == urdf.joint_names
    np.testing.assert_allclose(robot.lower, urdf.lower, atol=SAVED_DIGITS)
    np.testing.assert_allclose(robot.upper, urdf.upper, atol=SAVED_DIGITS)
    qs = urdf.random_q(rng, 50)
    np.testing.assert_allclose(robot.fk(qs), urdf.fk(qs), atol=SAVED_DIGITS)
    np.testing.assert_allclose(robot.jacobian(qs), urdf.jacobian(qs), atol=SAVED_DIGITS)


# Degrees, default classes (with childclass), a site tip with its own orientation, ref on a hinge and
# a slide, range without limited (autolimits), an unlimited hinge, two joints in one body, Euler angles.
HAND_WRITTEN = """
<mujoco model="hand_written">
  <compiler angle="degree" eulerseq="zyx"/>
  <default>
    <joint type="hinge" axis="0 1 0" damping="0.1"/>
    <geom size="0.02" mass="0.3"/>
    <default class="wrist"><joint axis="1 0 0" range="-120 120"/></default>
  </default>
  <worldbody>
    <body name="pedestal" pos="0.1 -0.2 0.3" euler="30 10 -5">
      <geom/>
      <body name="upper" pos="0 0 0.4" quat="0.9 0.1 0.3 0.2">
        <joint name="shoulder" axis="0 0 1" range="-170 170" ref="20"/>
        <joint name="shoulder_b" pos="0.05 0 0.02" range="-80 95"/>
        <geom/>
        <body name="fore" pos="0.35 0.02 0" childclass="wrist">
          <joint name="slide" type="slide" axis="1 1 0" range="-0.1 0.2" ref="0.05" pos="0.1 0 0"/>
          <joint name="elbow" pos="0 0.03 0"/>
          <geom/>
          <body name="hand" pos="0.2 0 0.01" euler="0 90 0">
            <joint name="roll" axis="0.3 0.4 0.87" limited="false"/>
            <geom/>
            <site name="tcp" pos="0.01 0.02 0.12" euler="45 0 15"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def test_hand_written_features_match_mujoco(rng):
    robot = Robot.from_mjcf(HAND_WRITTEN, tip="tcp")
    assert robot.name == "hand_written"
    assert robot.joint_names == ("shoulder", "shoulder_b", "slide", "elbow", "roll")
    assert robot.joint_types == ("revolute", "revolute", "prismatic", "revolute", "continuous")
    np.testing.assert_allclose(
        robot.lower[:4], np.radians([-170, -80, 0, -120]) + np.array([0, 0, -0.1, 0]), atol=1e-15
    )
    np.testing.assert_allclose(
        robot.upper[:4], np.radians([170, 95, 0, 120]) + np.array([0, 0, 0.2, 0]), atol=1e-15
    )
    assert robot.links == ("world", "pedestal", "upper", "fore", "hand", "tcp")
    model = mujoco.MjModel.from_xml_string(HAND_WRITTEN)
    qs = robot.random_q(rng, 30)
    assert_matches_mujoco(model, robot, qs)
    for q in qs[:5]:
        np.testing.assert_allclose(robot.jacobian(q), finite_difference_jacobian(robot, q), atol=1e-8)
    # At q = qpos0 (the refs), the bodies sit as written: MuJoCo's own placement of the site.
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    T = robot.fk(model.qpos0)
    np.testing.assert_allclose(T[:3, 3], data.site_xpos[0], atol=TOLERANCE)


def test_base_body_and_body_tip(rng):
    robot = Robot.from_mjcf(HAND_WRITTEN, base="upper", tip="hand")
    assert robot.joint_names == ("slide", "elbow", "roll")  # the base body's own joints are not on the chain
    assert_matches_mujoco(mujoco.MjModel.from_xml_string(HAND_WRITTEN), robot, robot.random_q(rng, 10))


def test_default_tip_is_the_single_leaf(tmp_path):
    path = tmp_path / "hand.xml"
    path.write_text(HAND_WRITTEN)
    assert Robot.from_mjcf(path).links[-1] == "hand"


BALL = """<mujoco><worldbody><body name="a"><joint name="j" type="{kind}" {extra}/><geom size="0.1"/>
<body name="b" pos="0 0 0.3"><joint name="k"/><geom size="0.1"/></body></body></worldbody></mujoco>"""


HAND = BALL.format(kind="hinge", extra="").replace('name="b"', 'name="hand"')


@pytest.mark.parametrize(
    ("source", "base", "tip", "error", "message"),
    [
        (BALL.format(kind="ball", extra=""), None, None, MJCFError, "joint 'j' (body 'a') is a ball joint"),
        (BALL.format(kind="free", extra=""), None, None, MJCFError, "is a free joint; only hinge and slide"),
        (
            BALL.format(kind="slide", extra=""),
            None,
            None,
            MJCFError,
            "a slide joint on the chain needs a range",
        ),
        ("<mujoco><worldbody><body><joint/></body></worldbody></mujoco>", None, None, MJCFError, "mass and"),
        ("<mujoco><worldbody>", None, None, MJCFError, "not well-formed XML"),
        ("<robot name='r'/>", None, None, MJCFError, "the root element must be <mujoco>, got <robot>"),
        ("", None, None, MJCFError, "the document is empty"),
        ('<!DOCTYPE m [<!ENTITY a "aaaa">]><mujoco/>', None, None, MJCFError, "declares XML entities"),
        (
            '<mujoco><include file="other.xml"/></mujoco>',
            None,
            None,
            MJCFError,
            "<include> needs a file source",
        ),
        (HAND, None, "hnad", UnknownLinkError, "tip 'hnad' is not in the model (did you mean 'hand'"),
        (
            HAND,
            "hand",
            "a",
            ModelError,
            "base body 'hand' is not an ancestor of tip 'a'; it is the other way",
        ),
        (HAND, "a", "a", ModelError, "base and tip are the same body 'a'"),
    ],
)
def test_bad_documents_get_typed_errors(source, base, tip, error, message):
    with pytest.raises(error, match=re.escape(message)) as info:
        Robot.from_mjcf(source, base=base, tip=tip)
    if error is MJCFError:
        assert info.value.source == "<string>"


def test_file_errors_name_the_file(tmp_path):
    path = tmp_path / "broken.xml"
    path.write_text("<mujoco><worldbody><body><joint/></body></worldbody></mujoco>")
    with pytest.raises(MJCFError) as info:
        Robot.from_mjcf(path)
    assert info.value.source == str(path)
    assert "MuJoCo cannot compile the model" in info.value.reason
    with pytest.raises(MJCFError, match="no such file"):
        Robot.from_mjcf(tmp_path / "missing.xml")
    with pytest.raises(MJCFError, match="exceeds the limit of 100"):
        Robot.from_mjcf(HAND_WRITTEN, max_bytes=100)
    hostile = tmp_path / "hostile.xml"
    hostile.write_text('<mujoco><include file="/dev/zero"/></mujoco>')
    with pytest.raises(MJCFError, match="not a regular file"):
        Robot.from_mjcf(hostile)


def test_includes_and_missing_meshes(tmp_path, rng):
    # A scene that includes the arm (as MuJoCo Menagerie's scene.xml does), whose mesh file is absent.
    arm = HAND_WRITTEN.replace(
        "<worldbody>", '<asset><mesh name="shell" file="shell.stl"/></asset><worldbody>'
    ).replace('<site name="tcp"', '<geom type="mesh" mesh="shell"/><site name="tcp"')
    (tmp_path / "arm.xml").write_text(arm)
    (tmp_path / "scene.xml").write_text('<mujoco model="scene"><include file="arm.xml"/></mujoco>')
    robot = Robot.from_mjcf(tmp_path / "scene.xml", tip="tcp")
    reference = Robot.from_mjcf(HAND_WRITTEN, tip="tcp")
    qs = robot.random_q(rng, 10)
    np.testing.assert_array_equal(robot.fk(qs), reference.fk(qs))


def test_missing_mujoco_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)
    with pytest.raises(ModelError, match=r"pip install 'robustik\[mjcf\]'"):
        Robot.from_mjcf(HAND_WRITTEN)


def test_degrees_are_converted_once():
    robot = Robot.from_mjcf(HAND_WRITTEN, tip="tcp")
    assert math.isclose(robot.upper[0], math.radians(170), rel_tol=0, abs_tol=1e-15)
