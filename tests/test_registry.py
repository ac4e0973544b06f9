"""Real arms by name: example-robot-data's URDFs with their base and tool frames, against Pinocchio."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from robustik import ModelError, cli, robots
from robustik.robots import external
from robustik.robots.external import ARMS, URDF_PREFIX, resolve_package_uri

pin = pytest.importorskip("pinocchio")

try:
    external.example_robot_data_urdf(ARMS["panda"].urdf)
except ModelError:
    pytest.skip("example-robot-data is not installed", allow_module_level=True)


@pytest.mark.parametrize("name", sorted(ARMS))
def test_arm_loads_with_its_frames_and_matches_pinocchio(name, rng):
    arm = ARMS[name]
    robot = robots.get(URDF_PREFIX + name)
    assert robot.n == len(robot.joints) == arm.joints
    assert robot.links[-1] == arm.tip
    if arm.base is not None:
        assert robot.links[0] == arm.base
    model = pin.buildModelFromUrdf(str(arm.path()), mimic=True)
    data = model.createData()
    base_id, tip_id = model.getFrameId(robot.links[0]), model.getFrameId(arm.tip)
    for q in robot.random_q(rng, 10):
        q_pin = pin.neutral(model)
        for joint_name, value in zip(robot.joint_names, q, strict=True):
            joint = model.joints[model.getJointId(joint_name)]
            q_pin[joint.idx_q : joint.idx_q + joint.nq] = (
                value if joint.nq == 1 else (np.cos(value), np.sin(value))
            )
        pin.framesForwardKinematics(model, data, q_pin)
        expected = (data.oMf[base_id].inverse() * data.oMf[tip_id]).homogeneous
        np.testing.assert_allclose(robot.fk(q), expected, atol=1e-10)


def test_names_keep_the_builtins_first():
    assert robots.get("panda").joint_types == robots.panda().joint_types
    assert robots.get("panda").links == robots.panda().links  # the DH model
    assert robots.get("urdf:panda").links[-1] == "panda_hand_tcp"
    assert robots.get("ur10").name == "ur10"
    names = robots.names()
    assert names[:3] == sorted(robots.ROBOTS)
    assert "urdf:ur5" in names and "ur10" in names and "ur5" in names
    with pytest.raises(
        ModelError, match=r"unknown robot 'ur11'; built-in robots: .*; arms of example-robot-data: \[.*'ur10'"
    ):
        robots.get("ur11")
    with pytest.raises(ModelError, match="unknown arm 'urdf:puma560'"):
        external.load_arm("urdf:puma560")


def test_meshes_resolve_in_the_installed_package():
    root = ET.parse(ARMS["panda"].path()).getroot()
    uris = {m.get("filename") for m in root.iter("mesh")}
    assert uris and all(u.startswith("package://example-robot-data/robots/") for u in uris)
    for uri in uris:
        assert resolve_package_uri(uri).is_file()
    with pytest.raises(ModelError, match="is not a file of the example-robot-data package"):
        resolve_package_uri("package://other/robots/x.stl")


def test_missing_package_names_the_extra(monkeypatch):
    import importlib.metadata

    def missing(name: str):
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(external.importlib.metadata, "distribution", missing)
    with pytest.raises(ModelError, match=r"pip install 'robustik\[bench\]'"):
        robots.get("ur10")


def test_cli_takes_arms_by_name_and_mjcf_files(tmp_path, capsys):
    assert cli.main(["info", "ur10", "--json"]) == 0
    assert '"robot": "ur10"' in capsys.readouterr().out
    assert cli.main(["info", "urdf:panda", "--json"]) == 0
    assert '"n": 7' in capsys.readouterr().out
    pytest.importorskip("mujoco")
    path = tmp_path / "arm.xml"
    path.write_text(
        '<mujoco model="two"><worldbody><body name="a"><joint name="j1" range="-1 1"/><geom size="0.1"/>'
        '<body name="b" pos="0 0 0.5"><joint name="j2" axis="1 0 0" range="-1 1"/><geom size="0.1"/>'
        "</body></body></worldbody></mujoco>"
    )
    assert cli.main(["info", str(path), "--tip", "b", "--json"]) == 0
    assert '"robot": "two"' in capsys.readouterr().out
