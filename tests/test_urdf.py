"""Robot.from_urdf: chains built in XML against an independent numpy FK, and hostile documents.

Every hostile document must raise one of the project's typed errors quickly; the kinematics of
accepted documents are checked against forward kinematics written here from scratch (URDF's
roll-pitch-yaw and Rodrigues' rotation formula), not with robustik's helpers.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from robustik import ModelError, Robot, RobustikError, UnknownLinkError, URDFError
from robustik.model.urdf import MAX_URDF_BYTES

# Imported here, once, so that the timed calls below do not include importing yourdfpy (and trimesh).
pytest.importorskip("yourdfpy")

# --- building documents ---------------------------------------------------------------------------

LIMIT = '<limit lower="-1.5" upper="1.5" effort="10" velocity="2"/>'
Z_AXIS = '<axis xyz="0 0 1"/>'


def link(name: str, body: str = "") -> str:
    return f'<link name="{name}">{body}</link>'


def joint(
    name: str,
    parent: str,
    child: str,
    jtype: str = "revolute",
    *,
    origin: str = '<origin xyz="0 0 0.1" rpy="0 0 0"/>',
    axis: str = Z_AXIS,
    limit: str = LIMIT,
    extra: str = "",
) -> str:
    return (
        f'<joint name="{name}" type="{jtype}"><parent link="{parent}"/><child link="{child}"/>'
        f"{origin}{axis}{limit}{extra}</joint>"
    )


def robot(*parts: str, name: str = "test_robot", head: str = '<?xml version="1.0"?>\n') -> str:
    return f'{head}<robot name="{name}">{"".join(parts)}</robot>'


def arm(**second: Any) -> str:
    """base -> l1 -> l2 with two revolute joints; ``second`` overrides parts of joint ``j2``."""
    return robot(
        link("base"),
        link("l1"),
        link("l2"),
        joint("j1", "base", "l1"),
        joint("j2", "l1", "l2", **second),
    )


# --- an independent forward kinematics ------------------------------------------------------------


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF: fixed-axis rotations about x, then y, then z."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def rodrigues(axis: np.ndarray, angle: float) -> np.ndarray:
    k = axis / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def homogeneous(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def reference_fk(chain: list[dict[str, Any]], q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pose of the last link and the geometric Jacobian [v; w] in the base frame."""
    T = np.eye(4)
    axes, origins, kinds = [], [], []
    i = 0
    for j in chain:
        T = T @ homogeneous(rpy_matrix(*j["rpy"]), np.asarray(j["xyz"], dtype=float))
        if j["type"] == "fixed":
            continue
        axis = np.asarray(j["axis"], dtype=float)
        axis = axis / np.linalg.norm(axis)
        axes.append(T[:3, :3] @ axis)
        origins.append(T[:3, 3].copy())
        kinds.append(j["type"])
        if j["type"] == "prismatic":
            T = T @ homogeneous(np.eye(3), axis * q[i])
        else:
            T = T @ homogeneous(rodrigues(axis, q[i]), np.zeros(3))
        i += 1
    J = np.zeros((6, i))
    for c, (z, o, kind) in enumerate(zip(axes, origins, kinds, strict=True)):
        if kind == "prismatic":
            J[:3, c] = z
        else:
            J[:3, c] = np.cross(z, T[:3, 3] - o)
            J[3:, c] = z
    return T, J


def random_chain(rng: np.random.Generator, n_moving: int) -> list[dict[str, Any]]:
    """Joints with arbitrary origins, rpy and (unnormalised) axes, with fixed joints in between."""
    chain = []
    kinds = ["revolute", "continuous", "prismatic"]
    for i in range(n_moving):
        if i % 2 == 1:
            chain.append(
                {"type": "fixed", "xyz": rng.uniform(-0.3, 0.3, 3), "rpy": rng.uniform(-math.pi, math.pi, 3)}
            )
        chain.append(
            {
                "type": kinds[i % 3],
                "xyz": rng.uniform(-0.5, 0.5, 3),
                "rpy": rng.uniform(-math.pi, math.pi, 3),
                "axis": rng.normal(size=3) * rng.uniform(0.2, 3.0),
                "lower": -1.2 - i * 0.1,
                "upper": 0.9 + i * 0.1,
                "velocity": 1.0 + i,
            }
        )
    return chain


def chain_xml(chain: list[dict[str, Any]], name: str = "random") -> str:
    def nums(v: np.ndarray) -> str:
        return " ".join(repr(float(x)) for x in v)

    parts = [link("link0")]
    for i, j in enumerate(chain):
        parts.append(link(f"link{i + 1}"))
        body = f'<origin xyz="{nums(j["xyz"])}" rpy="{nums(j["rpy"])}"/>'
        if j["type"] != "fixed":
            body += f'<axis xyz="{nums(j["axis"])}"/>'
            body += (
                f'<limit lower="{j["lower"]}" upper="{j["upper"]}" effort="5" velocity="{j["velocity"]}"/>'
            )
        parts.append(
            f'<joint name="joint{i + 1}" type="{j["type"]}"><parent link="link{i}"/>'
            f'<child link="link{i + 1}"/>{body}</joint>'
        )
    return robot(*parts, name=name)


# --- accepted documents ---------------------------------------------------------------------------


def test_arbitrary_axes_and_rpy_match_independent_fk(rng):
    chain = random_chain(rng, 7)
    model = Robot.from_urdf(chain_xml(chain))
    moving = [j for j in chain if j["type"] != "fixed"]
    assert model.n == len(moving) == 7
    assert model.name == "random"
    assert model.joint_types == tuple(j["type"] for j in moving)
    for q in model.random_q(rng, 50):
        T_ref, J_ref = reference_fk(chain, q)
        T, J = model.fk_jacobian(q)
        np.testing.assert_allclose(T, T_ref, atol=1e-12)
        np.testing.assert_allclose(J, J_ref, atol=1e-12)


def test_fixed_joints_are_folded(rng):
    chain = random_chain(rng, 4)
    chain.append({"type": "fixed", "xyz": np.array([0.1, -0.2, 0.3]), "rpy": np.array([0.3, -0.2, 1.0])})
    model = Robot.from_urdf(chain_xml(chain))
    assert model.n == 4
    assert model.joint_names == ("joint1", "joint3", "joint4", "joint6")
    # The links of the chain include those behind fixed joints, base to tip.
    assert model.links == tuple(f"link{i}" for i in range(len(chain) + 1))
    q = model.random_q(rng)
    np.testing.assert_allclose(model.fk(q), reference_fk(chain, q)[0], atol=1e-12)


def test_default_axis_is_x_and_default_origin_identity():
    xml = robot(link("a"), link("b"), joint("j", "a", "b", origin="", axis=""))
    model = Robot.from_urdf(xml)
    np.testing.assert_allclose(model.joints[0].axis, [1.0, 0.0, 0.0])
    T = model.fk([0.5])
    np.testing.assert_allclose(T[:3, 3], 0.0, atol=1e-15)
    np.testing.assert_allclose(T[:3, :3], rodrigues(np.array([1.0, 0, 0]), 0.5), atol=1e-15)


def test_branches_are_ignored_even_when_broken(rng):
    chain = random_chain(rng, 3)
    xml = chain_xml(chain)
    # Side branches off the chain: a floating joint, a mimic joint, NaN, infinity, a zero axis and a
    # revolute joint without <limit> (values yourdfpy can read, but a chain could not use).
    side = "".join(
        [
            link("float_body"),
            link("finger"),
            link("junk"),
            '<joint name="free" type="floating"><parent link="link0"/><child link="float_body"/></joint>',
            joint("finger_joint", "link2", "finger", "prismatic", extra='<mimic joint="joint1"/>'),
            joint(
                "junk_joint",
                "link1",
                "junk",
                origin='<origin xyz="nan 0 0" rpy="0 inf 0 1"/>',
                axis='<axis xyz="0 0 0"/>',
                limit="",
            ),
        ]
    )
    xml = xml.replace("</robot>", side + "</robot>")
    tip = f"link{len(chain)}"
    model = Robot.from_urdf(xml, tip=tip)
    assert model.joint_names == ("joint1", "joint3", "joint4")
    q = model.random_q(rng)
    np.testing.assert_allclose(model.fk(q), reference_fk(chain, q)[0], atol=1e-12)
    # Without tip= the branching is reported with the candidate leaves.
    with pytest.raises(ModelError, match="choose tip=") as info:
        Robot.from_urdf(xml)
    for leaf in ("finger", "float_body", "junk", tip):
        assert repr(leaf) in str(info.value)


def test_unreadable_values_off_the_chain_are_refused():
    # yourdfpy reads every element, so text where it expects a number is an error anywhere.
    side = link("junk") + joint("junk_joint", "l1", "junk", origin='<origin xyz="0 0 0" rpy="x 0 0"/>')
    with pytest.raises(URDFError, match=r"yourdfpy cannot read the document .*'x'") as info:
        Robot.from_urdf(arm().replace("</robot>", side + "</robot>"), tip="l2")
    assert info.value.source == "<string>"
    # Too few numbers in an <origin> off the chain: the joint is named.
    side = link("junk") + joint("junk_joint", "l1", "junk", origin='<origin xyz="0 0"/>')
    with pytest.raises(URDFError, match="joint 'junk_joint': <origin xyz> must be 3 numbers"):
        Robot.from_urdf(arm().replace("</robot>", side + "</robot>"), tip="l2")
    broken_inertia = link("l2", '<inertial><mass value="heavy"/></inertial>')
    with pytest.raises(URDFError, match="'heavy'"):
        Robot.from_urdf(arm().replace(link("l2"), broken_inertia))
    empty_geometry = link("l2", "<visual><geometry/></visual>")
    with pytest.raises(URDFError, match=r"yourdfpy cannot read the document \(IndexError"):
        Robot.from_urdf(arm().replace(link("l2"), empty_geometry))


def test_loading_logs_and_warns_nothing(caplog, recwarn):
    caplog.set_level(logging.DEBUG)
    assert Robot.from_urdf(arm()).n == 2
    for bad in (arm(origin='<origin rpy="inf 0 0"/>'), arm(axis='<axis xyz="a b c"/>')):
        with pytest.raises(URDFError):
            Robot.from_urdf(bad)
    assert caplog.records == []
    assert len(recwarn) == 0


def test_meshes_and_package_uris_are_never_opened(tmp_path):
    visual = (
        '<visual><geometry><mesh filename="package://no_such_package/meshes/arm.dae" scale="1 1 1"/>'
        '</geometry></visual><collision><geometry><mesh filename="file:///no/such/dir/arm.stl"/>'
        '</geometry></collision><visual><geometry><mesh filename="meshes/missing.obj"/></geometry></visual>'
        '<inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>'
    )
    xml = robot(
        link("base", visual),
        link("tool", visual),
        joint("j", "base", "tool"),
        '<material name="grey"><texture filename="package://nowhere/t.png"/></material>',
        '<gazebo reference="tool"><material>Gazebo/Grey</material></gazebo>',
        '<transmission name="t"><type>x</type><joint name="j"><hardwareInterface>E</hardwareInterface>'
        '</joint><joint name="ghost"/></transmission>',
    )
    path = tmp_path / "robot.urdf"
    path.write_text(xml, encoding="utf-8")
    for source in (path, str(path), xml, xml.encode("utf-8")):
        model = Robot.from_urdf(source)
        assert model.joint_names == ("j",)
        assert model.links == ("base", "tool")


def test_continuous_limits_are_infinite_and_velocity_is_max_speed():
    xml = robot(
        link("a"),
        link("b"),
        link("c"),
        link("d"),
        link("e"),
        joint(
            "spin", "a", "b", "continuous", limit='<limit lower="-1" upper="1" effort="1" velocity="3.5"/>'
        ),
        joint("free_spin", "b", "c", "continuous", limit=""),
        joint(
            "slide",
            "c",
            "d",
            "prismatic",
            limit='<limit lower="-0.2" upper="0.4" effort="1" velocity="0.25"/>',
        ),
        joint("zero_speed", "d", "e", limit='<limit lower="-1" upper="2" effort="1" velocity="0"/>'),
    )
    model = Robot.from_urdf(xml)
    assert model.joint_types == ("continuous", "continuous", "prismatic", "revolute")
    np.testing.assert_array_equal(model.lower, [-math.inf, -math.inf, -0.2, -1.0])
    np.testing.assert_array_equal(model.upper, [math.inf, math.inf, 0.4, 2.0])
    # velocity="0" and a missing <limit> both mean "unknown".
    np.testing.assert_array_equal(model.max_speed, [3.5, math.inf, 0.25, math.inf])


def test_limit_without_lower_or_upper_defaults_to_zero():
    # The URDF specification: lower and upper are optional and default to 0.
    model = Robot.from_urdf(arm(limit='<limit upper="0.7" effort="1" velocity="1"/>'))
    assert model.lower[1] == 0.0
    assert model.upper[1] == 0.7


def test_base_and_tip_in_the_middle_of_the_tree(rng):
    chain = random_chain(rng, 6)
    xml = chain_xml(chain)
    full = Robot.from_urdf(xml)
    assert full.n == 6
    # link3 sits after joint3 (the second moving joint); link7 after joint7 (the fifth).
    to_base = Robot.from_urdf(xml, tip="link3")
    to_tip = Robot.from_urdf(xml, tip="link7")
    middle = Robot.from_urdf(xml, base="link3", tip="link7")
    assert middle.joint_names == ("joint4", "joint6", "joint7")
    assert middle.links[0] == "link3"
    assert middle.links[-1] == "link7"
    for q in full.random_q(rng, 20):
        expected = np.linalg.inv(to_base.fk(q[:2])) @ to_tip.fk(q[:5])
        np.testing.assert_allclose(middle.fk(q[2:5]), expected, atol=1e-12)
    # A base given alone: the tip is the single leaf below it.
    assert Robot.from_urdf(xml, base="link5").joint_names == ("joint6", "joint7", "joint9")


def test_non_unit_axis_is_normalised_and_negative_axis_kept():
    model = Robot.from_urdf(arm(axis='<axis xyz="0 0 -2.5"/>'))
    np.testing.assert_allclose(model.joints[1].axis, [0.0, 0.0, -1.0])
    T = model.fk([0.0, 0.3])
    np.testing.assert_allclose(T[:3, :3], rodrigues(np.array([0, 0, -1.0]), 0.3), atol=1e-15)


def test_text_with_leading_space_bom_bare_doctype_and_default_namespace():
    xml = arm()
    assert Robot.from_urdf("\ufeff  \n" + xml).n == 2
    body = xml.split("\n", 1)[1]
    assert Robot.from_urdf('<?xml version="1.0"?>\n<!DOCTYPE robot>\n' + body).n == 2
    namespaced = body.replace('<robot name="test_robot">', '<robot xmlns="http://example.com/urdf" name="x">')
    assert Robot.from_urdf(namespaced).joint_names == ("j1", "j2")
    # A URDF keeps the xacro namespace declaration after expansion; that is fine.
    with_ns = body.replace("<robot ", '<robot xmlns:xacro="http://www.ros.org/wiki/xacro" ')
    assert Robot.from_urdf(with_ns).n == 2
    assert Robot.from_urdf(xml.encode("utf-16")).n == 2
    assert Robot.from_urdf(body.replace(' name="test_robot"', "")).name == "urdf_robot"


# --- errors a user can act on ---------------------------------------------------------------------


def test_unknown_link_lists_the_links_and_suggests():
    with pytest.raises(UnknownLinkError) as info:
        Robot.from_urdf(arm(), tip="l22")
    message = str(info.value)
    assert "tip link 'l22' is not in the URDF (did you mean 'l2'" in message
    assert "its 3 links are: ['base', 'l1', 'l2']" in message
    with pytest.raises(UnknownLinkError, match="base link 'bse' is not in the URDF \\(did you mean 'base'"):
        Robot.from_urdf(arm(), base="bse")
    assert issubclass(UnknownLinkError, ModelError)


def test_base_not_an_ancestor_of_tip():
    xml = robot(link("root"), link("a"), link("b"), joint("ja", "root", "a"), joint("jb", "root", "b"))
    with pytest.raises(ModelError, match="base link 'a' is not an ancestor of tip link 'b'") as info:
        Robot.from_urdf(xml, base="a", tip="b")
    assert not isinstance(info.value, UnknownLinkError)
    with pytest.raises(ModelError, match="swap base and tip"):
        Robot.from_urdf(xml, base="a", tip="root")


def test_branching_without_tip_lists_candidates():
    xml = robot(link("root"), link("a"), link("b"), joint("ja", "root", "a"), joint("jb", "root", "b"))
    with pytest.raises(
        ModelError, match=r"branches below 'root' into 2 leaves; choose tip= among \['a', 'b'\]"
    ):
        Robot.from_urdf(xml)


def test_urdf_error_names_the_file_and_reason(tmp_path):
    path = tmp_path / "bad_limits.urdf"
    path.write_text(arm(limit='<limit lower="2" upper="1" effort="1" velocity="1"/>'), encoding="utf-8")
    with pytest.raises(URDFError) as info:
        Robot.from_urdf(path)
    err = info.value
    assert err.source == str(path)
    assert err.reason == "joint 'j2': lower limit 2.0 is greater than upper limit 1.0"
    assert str(err) == f"{path}: {err.reason}"


def test_mimic_joint_on_chain_follows_its_master():
    # More in test_mimic.py: j2 = 2 j1 leaves one variable, whose Jacobian column sums both joints'.
    robot = Robot.from_urdf(arm(extra='<mimic joint="j1" multiplier="2"/>'))
    assert robot.n == 1
    assert robot.joint_names == ("j1",)
    assert robot.joints[1].mimic is not None and robot.joints[1].mimic.multiplier == 2.0


def test_string_sources_are_labelled():
    with pytest.raises(URDFError) as info:
        Robot.from_urdf(arm(origin='<origin xyz="1 2"/>'))
    assert info.value.source == "<string>"
    assert "joint 'j2': <origin xyz> must be 3 numbers separated by spaces, got 2: '1 2'" in str(info.value)
    with pytest.raises(URDFError) as info:
        Robot.from_urdf(b"<robot")
    assert info.value.source == "<bytes>"


# --- hostile documents ----------------------------------------------------------------------------

SECRET = "TOP-SECRET-3141"

Case = Callable[[Path], tuple[Any, dict[str, Any]]]


def text(xml: str, **kwargs: Any) -> Case:
    return lambda _tmp: (xml, kwargs)


def in_file(content: str | bytes, name: str = "robot.urdf") -> Case:
    def make(tmp: Path) -> tuple[Any, dict[str, Any]]:
        path = tmp / name
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content, encoding="utf-8")
        return path, {}

    return make


def with_secret(template: str) -> Case:
    """A document that refers to a secret file next to it (``{secret}`` is its path)."""

    def make(tmp: Path) -> tuple[Any, dict[str, Any]]:
        secret = tmp / "secret.txt"
        secret.write_text(SECRET, encoding="utf-8")
        included = tmp / "included.xml"
        included.write_text('<link name="from_include"/>', encoding="utf-8")
        path = tmp / "hostile.urdf"
        path.write_text(template.format(secret=secret.as_uri(), included=included), encoding="utf-8")
        return path, {}

    return make


def billion_laughs() -> str:
    entities = ['<!ENTITY lol0 "lol">'] + [f'<!ENTITY lol{i} "{f"&lol{i - 1};" * 10}">' for i in range(1, 10)]
    return (
        f'<?xml version="1.0"?><!DOCTYPE robot [{"".join(entities)}]>'
        '<robot name="&lol9;"><link name="&lol9;"/></robot>'
    )


def quadratic_blowup() -> str:
    return (
        f'<?xml version="1.0"?><!DOCTYPE robot [<!ENTITY a "{"x" * 50_000}">]>'
        f'<robot name="r"><link name="{"&a;" * 2_000}"/></robot>'
    )


def over_cap_file(tmp: Path) -> tuple[Any, dict[str, Any]]:
    path = tmp / "huge.urdf"
    with path.open("w", encoding="utf-8") as handle:
        handle.write(robot(link("a"), link("b"), joint("j", "a", "b")).replace("</robot>", "<!--"))
        chunk = "x" * (1024 * 1024)
        for _ in range(MAX_URDF_BYTES // len(chunk) + 1):
            handle.write(chunk)
        handle.write("--></robot>")
    return path, {}


def star(n: int) -> str:
    """A root link with n children: many links, and many candidate tips."""
    parts = [link("root")]
    for i in range(n):
        parts.append(
            f'<link name="leaf{i}"/><joint name="j{i}" type="fixed"><parent link="root"/>'
            f'<child link="leaf{i}"/></joint>'
        )
    return robot(*parts)


def deep_chain(n: int, tail: str) -> str:
    """A chain of n fixed joints, then ``tail`` (which makes the document bad)."""
    parts = [link("c0")]
    for i in range(1, n + 1):
        parts.append(
            f'<link name="c{i}"/><joint name="j{i}" type="fixed"><parent link="c{i - 1}"/>'
            f'<child link="c{i}"/></joint>'
        )
    return robot(*parts, tail)


def random_bytes(size: int) -> bytes:
    return np.random.default_rng(7).integers(0, 256, size=size, dtype=np.uint8).tobytes()


# (case, expected error type, text the message must contain)
HOSTILE: dict[str, tuple[Case, type[RobustikError], str]] = {
    "empty_string": (text(""), URDFError, "empty"),
    "whitespace_string": (text("  \n\t "), URDFError, "empty"),
    "empty_file": (in_file(""), URDFError, "empty"),
    "empty_bytes": (lambda _t: (b"", {}), URDFError, "empty"),
    "truncated_xml": (text(arm()[: len(arm()) // 2]), URDFError, "not well-formed XML"),
    "unclosed_tag": (text('<robot name="a"><link name="x"'), URDFError, "not well-formed XML"),
    "not_xml_text": (text("<<<>>>"), URDFError, "not well-formed XML"),
    "two_root_elements": (text('<robot name="a"/><robot name="b"/>'), URDFError, "Extra content"),
    "binary_garbage_bytes": (lambda _t: (random_bytes(4096), {}), URDFError, "XML"),
    "binary_garbage_file": (in_file(random_bytes(4096), "garbage.urdf"), URDFError, "XML"),
    "nul_in_attribute": (text('<robot name="a\x00"/>'), URDFError, "not well-formed XML"),
    "wrong_encoding_declaration": (
        lambda _t: (arm().replace('version="1.0"', 'version="1.0" encoding="UTF-16"').encode(), {}),
        URDFError,
        "XML",
    ),
    "wrong_root_tag": (
        text(arm().replace("robot", "robt")),
        URDFError,
        "root element must be <robot>, got <robt>",
    ),
    "sdf_root": (text('<sdf version="1.6"><model name="m"/></sdf>'), URDFError, "got <sdf>"),
    "no_links": (text('<robot name="empty"/>'), URDFError, "declares no <link>"),
    "link_without_name": (text(robot("<link/>", link("b"))), URDFError, "<link> (line 2) has no name"),
    "joint_without_name": (
        text(robot(link("a"), link("b"), joint("", "a", "b"))),
        URDFError,
        "<joint> (line 2) has no name",
    ),
    "missing_parent": (
        text(robot(link("a"), link("b"), '<joint name="j" type="fixed"><child link="b"/></joint>')),
        URDFError,
        "joint 'j': missing <parent link=",
    ),
    "missing_child": (
        text(robot(link("a"), link("b"), '<joint name="j" type="fixed"><parent link="a"/></joint>')),
        URDFError,
        "joint 'j': missing <child link=",
    ),
    "undeclared_child_link": (
        text(robot(link("a"), joint("j", "a", "ghost"))),
        URDFError,
        "child link 'ghost' is not declared",
    ),
    "two_parent_elements": (
        text(robot(link("a"), link("b"), link("c"), joint("j", "a", "b", extra='<parent link="c"/>'))),
        URDFError,
        "2 <parent> elements",
    ),
    "cycle": (
        text(
            robot(
                link("a"),
                link("b"),
                link("c"),
                joint("ab", "a", "b"),
                joint("bc", "b", "c"),
                joint("ca", "c", "a"),
            )
        ),
        URDFError,
        "the joints form a cycle",
    ),
    "cycle_beside_a_tree": (
        text(
            robot(
                link("r"),
                link("a"),
                link("b"),
                joint("ra", "r", "a", "fixed"),
                joint("ab", "a", "b"),
                link("x"),
                link("y"),
                joint("xy", "x", "y"),
                joint("yx", "y", "x"),
            )
        ),
        URDFError,
        "cycle",
    ),
    "self_loop_joint": (
        text(robot(link("a"), link("b"), joint("j", "a", "b"), joint("loop", "b", "b"))),
        URDFError,
        "joint 'loop' connects link 'b' to itself",
    ),
    "link_with_two_parents": (
        text(robot(link("a"), link("b"), link("c"), joint("ac", "a", "c"), joint("bc", "b", "c"))),
        URDFError,
        "link 'c' is the child of two joints ('ac' and 'bc')",
    ),
    "duplicate_link_names": (
        text(robot(link("a"), link("b"), link("a"), joint("j", "a", "b"))),
        URDFError,
        "duplicate link names: ['a']",
    ),
    "duplicate_joint_names": (
        text(robot(link("a"), link("b"), link("c"), joint("j", "a", "b"), joint("j", "b", "c"))),
        URDFError,
        "duplicate joint names: ['j']",
    ),
    "unknown_joint_type": (text(arm(jtype="hinge")), URDFError, "unknown type 'hinge'"),
    "missing_joint_type": (
        text(robot(link("a"), link("b"), '<joint name="j"><parent link="a"/><child link="b"/></joint>')),
        URDFError,
        "joint 'j' has no type",
    ),
    "several_roots": (
        text(robot(link("a"), link("b"), link("c"), joint("j", "a", "b"))),
        URDFError,
        "2 separate trees with roots ['a', 'c']; choose one with base=",
    ),
    "nan_in_origin": (
        text(arm(origin='<origin xyz="0 nan 0"/>')),
        URDFError,
        "joint 'j2': the <origin> is not finite",
    ),
    "text_in_origin": (
        text(arm(origin='<origin rpy="roll 0 0"/>')),
        URDFError,
        "yourdfpy cannot read the document (ValueError: could not convert string to float: 'roll')",
    ),
    "inf_in_origin": (text(arm(origin='<origin xyz="inf 0 0"/>')), URDFError, "<origin> is not finite"),
    "overflow_in_origin": (text(arm(origin='<origin xyz="1e400 0 0"/>')), URDFError, "out of range"),
    "comma_separated_xyz": (text(arm(origin='<origin xyz="0,0,1"/>')), URDFError, "must be 3 numbers"),
    "xyz_with_two_numbers": (text(arm(origin='<origin xyz="0 1"/>')), URDFError, "got 2"),
    "rpy_with_four_numbers": (
        text(arm(origin='<origin rpy="0 0 0 1"/>')),
        URDFError,
        "<origin rpy> must be 3",
    ),
    "rpy_with_two_numbers": (text(arm(origin='<origin rpy="0 1"/>')), URDFError, "<origin rpy> must be 3"),
    "axis_with_two_numbers": (
        text(arm(axis='<axis xyz="0 1"/>')),
        URDFError,
        "joint 'j2': <axis xyz> must be 3 numbers separated by spaces, got 2",
    ),
    "two_limits": (text(arm(extra=LIMIT)), URDFError, "joint 'j2': 2 <limit> elements"),
    "inf_velocity": (
        text(arm(limit='<limit lower="-1" upper="1" velocity="inf"/>')),
        URDFError,
        "<limit> velocity is inf, not a finite number",
    ),
    "two_origins": (
        text(arm(extra='<origin xyz="1 0 0"/>')),
        URDFError,
        "joint 'j2': 2 <origin> elements",
    ),
    "zero_axis": (
        text(arm(axis='<axis xyz="0 0 0"/>')),
        URDFError,
        "joint 'j2': the axis [0.0, 0.0, 0.0] has zero length",
    ),
    "tiny_axis": (text(arm(axis='<axis xyz="1e-300 0 0"/>')), URDFError, "zero length"),
    "text_in_axis": (text(arm(axis='<axis xyz="x y z"/>')), URDFError, "float: 'x'"),
    "nan_in_limit": (
        text(arm(limit='<limit lower="nan" upper="1" velocity="1"/>')),
        URDFError,
        "<limit> lower",
    ),
    "text_in_limit": (
        text(arm(limit='<limit lower="-1" upper="one" velocity="1"/>')),
        URDFError,
        "float: 'one'",
    ),
    "inf_limit_on_revolute": (
        text(arm(limit='<limit lower="-inf" upper="inf" velocity="1"/>')),
        URDFError,
        "joint 'j2': <limit> lower is -inf, not a finite number",
    ),
    "lower_above_upper": (
        text(arm(limit='<limit lower="1" upper="-1" velocity="1"/>')),
        URDFError,
        "lower limit 1.0 is greater than upper limit -1.0",
    ),
    "negative_velocity": (
        text(arm(limit='<limit lower="-1" upper="1" velocity="-3"/>')),
        URDFError,
        "velocity limit must be >= 0, got -3.0",
    ),
    "nan_velocity": (text(arm(limit='<limit lower="-1" upper="1" velocity="NaN"/>')), URDFError, "velocity"),
    "revolute_without_limit": (text(arm(limit="")), URDFError, "a revolute joint needs <limit"),
    "prismatic_without_limit": (text(arm(jtype="prismatic", limit="")), URDFError, "a prismatic joint needs"),
    "floating_joint_on_chain": (
        text(arm(jtype="floating")),
        URDFError,
        "joint 'j2' (from 'l1' to 'l2') is floating",
    ),
    "planar_joint_on_chain": (text(arm(jtype="planar")), URDFError, "is planar; only revolute"),
    "mimic_of_a_mimic_cycle": (
        text(
            robot(
                link("base"),
                link("l1"),
                link("l2"),
                joint("j1", "base", "l1", extra='<mimic joint="j2"/>'),
                joint("j2", "l1", "l2", extra='<mimic joint="j1"/>'),
            )
        ),
        URDFError,
        "mimic joints form a cycle: j1 -> j2 -> j1",
    ),
    "only_fixed_joints": (
        text(robot(link("a"), link("b"), joint("j", "a", "b", "fixed"))),
        ModelError,
        "only fixed joints between 'a' and 'b'",
    ),
    "no_joint_below_base": (
        text(robot(link("alone"))),
        ModelError,
        "no joint hangs below the base link 'alone'",
    ),
    "unknown_tip": (text(arm(), tip="hand"), UnknownLinkError, "['base', 'l1', 'l2']"),
    "tip_is_not_a_string": (text(arm(), tip=3), UnknownLinkError, "tip link '3' is not in the URDF"),
    "base_equals_tip": (text(arm(), base="l1", tip="l1"), ModelError, "same link 'l1'"),
    "unexpanded_xacro": (
        text(robot('<xacro:macro xmlns:xacro="http://www.ros.org/wiki/xacro" name="m"/>', link("a"))),
        URDFError,
        "unexpanded xacro",
    ),
    "billion_laughs": (text(billion_laughs()), URDFError, "declares XML entities"),
    "billion_laughs_in_file": (in_file(billion_laughs()), URDFError, "declares XML entities"),
    "quadratic_blowup": (text(quadratic_blowup()), URDFError, "declares XML entities"),
    "utf16_billion_laughs": (
        lambda _t: (
            billion_laughs().replace('version="1.0"', 'version="1.0" encoding="UTF-16"').encode("utf-16"),
            {},
        ),
        URDFError,
        "declares XML entities",
    ),
    "utf16_entities_without_bom": (
        lambda _t: (
            quadratic_blowup()
            .replace('version="1.0"', 'version="1.0" encoding="UTF-16BE"')
            .encode("utf-16-be"),
            {},
        ),
        URDFError,
        "declares XML entities",
    ),
    "external_entity_in_text": (
        with_secret(
            '<?xml version="1.0"?><!DOCTYPE robot [<!ENTITY s SYSTEM "{secret}">]>'
            '<robot name="r"><link name="a">&s;</link></robot>'
        ),
        URDFError,
        "declares XML entities",
    ),
    "external_entity_as_link_name": (
        with_secret(
            '<?xml version="1.0"?><!DOCTYPE robot [<!ENTITY s SYSTEM "{secret}">]>'
            '<robot name="r"><link name="&s;"/></robot>'
        ),
        URDFError,
        "declares XML entities",
    ),
    "external_parameter_entity": (
        with_secret(
            '<?xml version="1.0"?><!DOCTYPE robot [<!ENTITY % s SYSTEM "{secret}"> %s;]><robot name="r"/>'
        ),
        URDFError,
        "declares XML entities",
    ),
    "external_dtd": (
        with_secret(
            '<?xml version="1.0"?><!DOCTYPE robot SYSTEM "{secret}"><robot name="r"><link name="a"/></robot>'
        ),
        URDFError,
        "external DTD",
    ),
    "network_dtd": (
        text(
            '<!DOCTYPE robot PUBLIC "-//x//y" "http://127.0.0.1:9/robot.dtd">'
            '<robot name="r"><link name="a"/></robot>'
        ),
        URDFError,
        "external DTD",
    ),
    "xinclude": (
        # Were the include processed, it would declare the missing child link.
        with_secret(
            '<robot name="r" xmlns:xi="http://www.w3.org/2001/XInclude"><link name="a"/>'
            '<xi:include href="{included}"/><xi:include href="{secret}" parse="text"/>'
            '<joint name="j" type="revolute"><parent link="a"/><child link="from_include"/></joint></robot>'
        ),
        URDFError,
        "child link 'from_include' is not declared as a <link>",
    ),
    "string_over_size_cap": (
        lambda _t: ("<robot>" + " " * (MAX_URDF_BYTES + 1) + "</robot>", {}),
        URDFError,
        f"exceeds the limit of {MAX_URDF_BYTES}",
    ),
    "file_over_size_cap": (over_cap_file, URDFError, f"exceeds the limit of {MAX_URDF_BYTES} bytes"),
    "large_star_of_links": (text(star(20_000)), ModelError, "into 20000 leaves; choose tip= among"),
    "large_chain_with_cycle": (
        text(deep_chain(20_000, link("x") + link("y") + joint("xy", "x", "y") + joint("yx", "y", "x"))),
        URDFError,
        "cycle",
    ),
    "large_chain_with_duplicate_link": (
        text(deep_chain(20_000, link("c17"))),
        URDFError,
        "duplicate link names: ['c17']",
    ),
    "no_such_file": (lambda t: (t / "missing.urdf", {}), URDFError, "no such file"),
    "directory": (lambda t: (t, {}), URDFError, "is a directory"),
    "nul_in_path": (text("robot\x00.urdf"), URDFError, "cannot open the file"),
    "path_too_long": (text("x" * 100_000), URDFError, "cannot open the file"),
    "not_a_source": (lambda _t: (42, {}), URDFError, "expected a file path or the URDF text"),
}


@pytest.mark.parametrize("name", sorted(HOSTILE))
def test_hostile_documents_raise_typed_errors_fast(name, tmp_path):
    make, expected, needle = HOSTILE[name]
    source, kwargs = make(tmp_path)
    start = time.perf_counter()
    with pytest.raises(RobustikError) as info:
        Robot.from_urdf(source, **kwargs)
    elapsed = time.perf_counter() - start
    err = info.value
    assert isinstance(err, expected), f"{type(err).__name__}: {err}"
    # The project's own type, never one leaked from lxml or a bare ValueError.
    assert type(err).__module__ == "robustik.errors"
    assert needle in str(err)
    assert SECRET not in str(err)
    assert len(str(err)) < 6000  # names are listed, but huge documents do not flood the message
    # No pathological work on a hostile document (quadratic parsing of these takes minutes): a bound
    # loose enough for a loaded machine, where the suite and the compiled tests share two cores.
    assert elapsed < 5.0


def test_large_star_message_is_cut():
    with pytest.raises(ModelError) as info:
        Robot.from_urdf(star(1000))
    assert "... and 960 more" in str(info.value)


def test_large_document_under_the_cap_is_accepted():
    # 30000 links joined by fixed joints, then one moving joint: parsed in time linear in its size.
    xml = deep_chain(30_000, link("end") + joint("last", "c30000", "end"))
    assert len(xml) < MAX_URDF_BYTES
    model = Robot.from_urdf(xml)
    assert model.joint_names == ("last",)
    np.testing.assert_allclose(model.fk([0.0])[:3, 3], [0.0, 0.0, 0.1])


def test_max_bytes_is_honoured():
    with pytest.raises(URDFError, match="exceeds the limit of 100"):
        Robot.from_urdf(arm(), max_bytes=100)
    assert Robot.from_urdf(arm(), max_bytes=len(arm())).n == 2
