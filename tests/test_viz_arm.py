"""What the console draws: link frames against the model's FK, URDF meshes in their frames, quaternions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robustik import InvalidInput, Robot, robots
from robustik.viz import MissingExtra, arm, require


@pytest.mark.parametrize("name", ["puma560", "ur5", "panda"])
def test_the_last_link_frame_and_the_tip_transform_are_the_models_fk(name):
    robot = robots.get(name)
    rng = np.random.default_rng(0)
    for q in robot.random_q(rng, 20):
        F = arm.link_frames(robot, q)
        assert F.shape == (robot.n + 1, 4, 4)
        np.testing.assert_allclose(F[-1] @ robot.tip, robot.fk(q), atol=1e-12)
        origins, _ = robot.joint_axes(q)
        # Joint i's origin is the origin of its moving frame (revolute joints).
        np.testing.assert_allclose(F[1:, :3, 3], origins, atol=1e-12)


def test_link_frames_refuses_bad_q():
    robot = robots.get("puma560")
    with pytest.raises(InvalidInput):
        arm.link_frames(robot, [0.0, 1.0])
    with pytest.raises(InvalidInput):
        arm.link_frames(robot, [math.nan] * 6)


def test_quaternions_round_trip_including_half_turns():
    rng = np.random.default_rng(1)
    rotations = [np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])]
    for _ in range(50):
        a, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        rotations.append(a * np.sign(np.linalg.det(a)))
    for R in rotations:
        q = arm.wxyz_from_matrix(R)
        assert q[0] >= 0 and abs(np.linalg.norm(q) - 1) < 1e-12
        T = arm.pose_from_wxyz(q, [1.0, 2.0, 3.0])
        np.testing.assert_allclose(T[:3, :3], R, atol=1e-12)
        np.testing.assert_allclose(T[:3, 3], [1.0, 2.0, 3.0])


def test_simple_shapes_join_every_joint_to_the_next_and_the_tip():
    robot = robots.get("puma560")
    parts = arm.simple_parts(robot)
    links = [p for p in parts if (p.kind == "cylinder" and p.joint is None and p.frame > 0) or p.frame == 0]
    assert {p.joint for p in parts if p.joint is not None} == set(range(robot.n))
    q = robot.mid_q()
    F = arm.link_frames(robot, q)
    ends = [np.zeros(3), *robot.joint_axes(q)[0], robot.fk(q)[:3, 3]]
    # Every link cylinder's two end points are consecutive points of the chain.
    for p in links:
        if p.joint is not None or p.size[1] < 0.02:
            continue
        T = F[p.frame] @ p.pose
        a = T[:3, 3] - 0.5 * p.size[1] * T[:3, 2]
        b = T[:3, 3] + 0.5 * p.size[1] * T[:3, 2]
        assert any(
            np.allclose(a, ends[k], atol=1e-9) and np.allclose(b, ends[k + 1], atol=1e-9)
            for k in range(len(ends) - 1)
        )


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_a_builtin_robot_is_drawn_with_the_meshes_of_its_description_at_the_same_pose(name):
    robot = robots.get(name)
    visual = arm.arm_visual(robot)
    assert visual.source.startswith("meshes of "), visual.source
    meshes = [p for p in visual.parts if p.kind == "mesh"]
    assert len(meshes) >= robot.n
    rng = np.random.default_rng(2)
    for q in robot.random_q(rng, 5):
        # The drawn chain's flange is the controlled robot's tip, in the controlled robot's base frame.
        np.testing.assert_allclose(visual.frames(q)[-1] @ visual.robot.tip, robot.fk(q), atol=1e-8)
    # Each link's mesh lies along its link: within 0.2 m (about the hand's width) of the segment
    # from its frame's origin to the next one's.
    q = robot.mid_q()
    F = visual.frames(q)
    ends = [*F[:, :3, 3], (F[-1] @ visual.robot.tip)[:3, 3]]
    for p in meshes:
        centre = (F[p.frame] @ p.pose @ np.append(p.mesh.bounds.mean(axis=0), 1.0))[:3]
        a, b = ends[p.frame], ends[min(p.frame + 1, len(ends) - 1)]
        t = np.clip((centre - a) @ (b - a) / max((b - a) @ (b - a), 1e-12), 0.0, 1.0)
        assert np.linalg.norm(centre - (a + t * (b - a))) < 0.2


def test_a_urdf_with_a_missing_mesh_falls_back_to_what_it_can_draw(tmp_path):
    urdf = """<robot name="two">
      <link name="base"><visual><geometry><box size="0.1 0.1 0.1"/></geometry></visual></link>
      <link name="l1">
        <visual><geometry><mesh filename="package://nowhere/l1.stl"/></geometry></visual>
        <visual><origin xyz="0 0 0.25"/><geometry><cylinder radius="0.02" length="0.5"/></geometry></visual>
      </link>
      <link name="l2"><visual><geometry><sphere radius="0.05"/></geometry></visual></link>
      <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
        <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
      <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.5"/>
        <axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
    </robot>"""
    path = tmp_path / "two.urdf"
    path.write_text(urdf)
    robot = Robot.from_urdf(path)
    parts = arm.urdf_parts(robot, path)
    assert [(p.frame, p.kind) for p in parts] == [(0, "mesh"), (1, "cylinder"), (2, "sphere")]
    np.testing.assert_allclose(parts[1].pose[:3, 3], [0.0, 0.0, 0.25])
    assert arm.arm_visual(robot, path).source == "meshes of two.urdf"
    assert arm.arm_visual(robot, path, meshes=False).source == "simple shapes"


def test_package_uris_are_found_near_the_urdf(tmp_path):
    (tmp_path / "share" / "pkg" / "meshes").mkdir(parents=True)
    mesh = tmp_path / "share" / "pkg" / "meshes" / "a.stl"
    mesh.write_text("solid a\nendsolid a\n")
    urdf = tmp_path / "share" / "pkg" / "urdf" / "r.urdf"
    urdf.parent.mkdir()
    assert arm._resolve("package://pkg/meshes/a.stl", urdf) == mesh
    assert arm._resolve("meshes/a.stl", tmp_path / "share" / "pkg" / "r.urdf") == mesh
    assert arm._resolve("package://pkg/meshes/b.stl", urdf) is None


def test_a_missing_extra_is_named():
    with pytest.raises(MissingExtra, match=r"pip install 'robustik\[view\]'"):
        require("robustik_no_such_module", "view")
