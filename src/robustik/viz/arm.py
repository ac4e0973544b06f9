"""What the console draws of an arm: rigid parts attached to the chain's frames.

Frame 0 is the base, frame i (1..n) the moving frame of joint i: ``F_i = F_{i-1} origin_i M_i(q_i)``
with ``M_i`` the joint's motion (a rotation about its axis, or a slide along it), and the tip is
``F_n tip``. For a robot read from a URDF, frame i is the child link of moving joint i, so the
URDF's visuals (meshes, boxes, cylinders, spheres) become parts at fixed poses in those frames.
Where no visuals can be read, the arm is drawn as the GIFs of the demo draw it: a cylinder from each
joint to the next and to the tip, plus a short housing along each joint's axis.

Meshes need trimesh (it comes with the ``view`` extra) and, for URDFs, yourdfpy (``urdf`` extra).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from robustik.errors import ModelError, RobustikError
from robustik.model import Robot
from robustik.spatial import FloatArray

__all__ = [
    "ArmVisual",
    "Part",
    "arm_visual",
    "builtin_description",
    "link_frames",
    "pose_from_wxyz",
    "simple_parts",
    "urdf_parts",
    "wxyz_from_matrix",
]

# Built-in robots whose description ships with example-robot-data: the file, its base and the link
# that is the built-in robot's tip (the flange), so that T_urdf(q) = A T_builtin(q) for one constant A.
_DESCRIPTIONS = {
    "panda": ("panda_description/urdf/panda.urdf", "panda_link0", "panda_link8"),
    "ur5": ("ur_description/urdf/ur5_robot.urdf", "base_link", "tool0"),
}
_GREY = (95, 105, 120)
_ORANGE = (225, 105, 20)


@dataclass(frozen=True, eq=False)
class Part:
    """One rigid piece of the drawing.

    Attributes:
        frame: The chain frame it is fixed in (0 base, i after joint i).
        pose: (4, 4) its pose in that frame.
        kind: ``"mesh"`` (``mesh`` holds a trimesh mesh), ``"cylinder"`` (along its z, centred) or
            ``"sphere"``.
        size: (radius, length) of a cylinder [m], (radius, 0) of a sphere; unused for a mesh.
        color: RGB, 0-255 (a mesh's own colours are kept when it has them).
        mesh: The trimesh mesh of a ``"mesh"`` part.
        joint: For a joint's housing (simple shapes), the joint's index: the console colours it.
    """

    frame: int
    pose: FloatArray
    kind: Literal["mesh", "cylinder", "sphere"]
    size: tuple[float, float] = (0.0, 0.0)
    color: tuple[int, int, int] = _GREY
    mesh: Any = None
    joint: int | None = None


@dataclass(frozen=True, eq=False)
class ArmVisual:
    """The parts of an arm and where its drawing sits in the controlled robot's base frame.

    Attributes:
        robot: The robot whose frames the parts are fixed in (for a built-in robot drawn from a
            URDF, that URDF's chain, with the same joint values).
        parts: The parts.
        base: (4, 4) pose of ``robot``'s base in the controlled robot's base frame.
        source: What was drawn, in words (``"meshes of panda.urdf"``, ``"simple shapes"``).
    """

    robot: Robot
    parts: tuple[Part, ...]
    base: FloatArray
    source: str

    def frames(self, q: npt.ArrayLike) -> FloatArray:
        """(n + 1, 4, 4) the frames of the drawing at ``q``, in the controlled robot's base frame."""
        return self.base @ link_frames(self.robot, q)


def _motion(axis: FloatArray, kind: str, value: float) -> FloatArray:
    """(4, 4) the motion of a joint: a rotation by ``value`` about ``axis`` or a slide along it."""
    M = np.eye(4)
    if kind == "prismatic":
        M[:3, 3] = axis * value
        return M
    x, y, z = axis
    c, s = math.cos(value), math.sin(value)
    C = 1.0 - c
    M[:3, :3] = (
        (c + x * x * C, x * y * C - z * s, x * z * C + y * s),
        (y * x * C + z * s, c + y * y * C, y * z * C - x * s),
        (z * x * C - y * s, z * y * C + x * s, c + z * z * C),
    )
    return M


def link_frames(robot: Robot, q: npt.ArrayLike) -> FloatArray:
    """(n + 1, 4, 4) the base frame and the moving frame of each joint at ``q`` (base frame).

    ``link_frames(robot, q)[-1] @ robot.tip`` is ``robot.fk(q)``.

    Raises:
        InvalidInput: ``q`` is not n finite values (as :meth:`Robot.fk`).
    """
    qa = np.asarray(robot._check_q(q), dtype=float)
    robot.fk(qa)  # the same checks and errors as the model's own kinematics
    F = np.empty((robot.n + 1, 4, 4))
    F[0] = np.eye(4)
    for i, joint in enumerate(robot.joints):
        F[i + 1] = F[i] @ joint.origin @ _motion(joint.axis, joint.type, float(qa[i]))
    return F


def _along(start: FloatArray, end: FloatArray) -> FloatArray:
    """(4, 4) a pose whose z runs from ``start`` to ``end``, centred between them."""
    d = end - start
    z = d / np.linalg.norm(d)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = x, np.cross(z, x), z
    T[:3, 3] = 0.5 * (start + end)
    return T


def simple_parts(robot: Robot) -> tuple[Part, ...]:
    """Cylinders from each joint to the next and to the tip, and a housing along each joint axis.

    The sizes follow the robot's reach: links 2.5% of it in radius, housings 4%.
    """
    r = 0.025 * robot.reach
    parts: list[Part] = []
    ends = [j.origin[:3, 3] for j in robot.joints[1:]] + [robot.tip[:3, 3]]
    # The base: from the base origin to joint 1, in frame 0.
    starts = [(0, np.zeros(3), robot.joints[0].origin[:3, 3])]
    starts += [(i + 1, np.zeros(3), end) for i, end in enumerate(ends)]
    for frame, a, b in starts:
        length = float(np.linalg.norm(b - a))
        if length > 1e-6:
            parts.append(Part(frame, _along(a, b), "cylinder", (r, length), _GREY))
    parts.append(Part(0, np.eye(4), "cylinder", (2.5 * r, 0.6 * r), (50, 55, 65)))
    for i, joint in enumerate(robot.joints):
        housing = _along(-0.8 * r * joint.axis, 0.8 * r * joint.axis)
        parts.append(Part(i + 1, housing, "cylinder", (1.6 * r, 3.2 * r), _ORANGE, joint=i))
    return tuple(parts)


def _resolve(filename: str, urdf_path: Path) -> Path | None:
    """A mesh file of a URDF: a path, ``file://`` or ``package://PKG/REST``, found near the URDF.

    ``package://PKG/REST`` is looked for as ``A/REST`` for an ancestor folder ``A`` named ``PKG``
    and as ``A/PKG/REST`` for any ancestor (the layout of ROS workspaces and of example-robot-data).
    """
    if filename.startswith("file://"):
        filename = filename[len("file://") :]
    if not filename.startswith("package://"):
        path = Path(filename)
        path = path if path.is_absolute() else urdf_path.parent / path
        return path if path.is_file() else None
    package, _, rest = filename[len("package://") :].partition("/")
    for ancestor in urdf_path.resolve().parents:
        for candidate in (ancestor / rest if ancestor.name == package else None, ancestor / package / rest):
            if candidate is not None and candidate.is_file():
                return candidate
    return None


def _load_meshes(path: Path, scale: npt.ArrayLike | None) -> list[tuple[FloatArray, Any]]:
    """The meshes of one file with their poses in the file's frame (kept apart: each has its colour)."""
    import trimesh

    loaded = trimesh.load(str(path))
    geometries: list[tuple[FloatArray, Any]] = []
    if isinstance(loaded, trimesh.Scene):
        for node in loaded.graph.nodes_geometry:
            T, name = loaded.graph[node]
            geometries.append((np.asarray(T, dtype=float), loaded.geometry[name]))
    else:
        geometries.append((np.eye(4), loaded))
    if scale is not None:
        S = np.diag([*np.broadcast_to(np.asarray(scale, dtype=float), (3,)), 1.0])
        geometries = [(S @ T, mesh) for T, mesh in geometries]
    return [(T, mesh) for T, mesh in geometries if isinstance(mesh, trimesh.Trimesh) and len(mesh.faces)]


def _rgb(material: Any) -> tuple[int, int, int] | None:
    rgba = getattr(getattr(material, "color", None), "rgba", None)
    if rgba is None:
        return None
    return (int(255 * rgba[0]), int(255 * rgba[1]), int(255 * rgba[2]))


def urdf_parts(robot: Robot, urdf_path: str | Path) -> tuple[Part, ...]:
    """The visuals of a URDF as parts in ``robot``'s frames (``robot`` read from that URDF).

    A link below moving joint i (through fixed joints, or through joints off the chain, drawn at
    0) is fixed in frame i; the others in frame 0. A mesh file that cannot be found or read is
    left out.

    Raises:
        RobustikError: trimesh or yourdfpy is missing (with the extra to install).
        ModelError: the file cannot be read as a URDF, or its joints are not ``robot``'s.
    """
    from robustik.viz import require

    require("trimesh", "view")
    yourdfpy = require("yourdfpy", "urdf")
    import trimesh

    path = Path(urdf_path)
    try:
        urdf = yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)
    except Exception as exc:  # yourdfpy raises whatever its parser raises
        raise ModelError(f"{path}: cannot read the URDF's visuals: {exc}") from None
    missing = [name for name in robot.joint_names if name not in urdf.joint_map]
    if missing:
        raise ModelError(f"{path}: the URDF has no joints {missing} of {robot.name}")
    children = {urdf.joint_map[name].child: i + 1 for i, name in enumerate(robot.joint_names)}
    parent_of = {j.child: j.parent for j in urdf.robot.joints}
    # The chain's base link (fixed joints between it and joint 1 are folded into joint 1's origin).
    base = robot.links[0] if robot.links[0] in urdf.link_map else urdf.joint_map[robot.joint_names[0]].parent

    def anchor(link: str) -> tuple[int, str]:
        cur = link
        while True:
            if cur in children:
                return children[cur], cur
            if cur not in parent_of:
                return 0, base
            cur = parent_of[cur]

    parts: list[Part] = []
    for link in urdf.robot.links:
        if not link.visuals:
            continue
        frame, frame_link = anchor(link.name)
        T_frame_link = np.asarray(urdf.get_transform(frame_to=link.name, frame_from=frame_link), dtype=float)
        for visual in link.visuals:
            origin = np.eye(4) if visual.origin is None else np.asarray(visual.origin, dtype=float)
            T = T_frame_link @ origin
            color = _rgb(visual.material) or _GREY
            g = visual.geometry
            if g.mesh is not None:
                file = _resolve(g.mesh.filename, path)
                if file is None:
                    continue
                try:
                    meshes = _load_meshes(file, g.mesh.scale)
                except Exception:  # a broken mesh file is left out, the rest is drawn
                    continue
                parts += [Part(frame, T @ T_mesh, "mesh", color=color, mesh=m) for T_mesh, m in meshes]
            elif g.box is not None:
                box = trimesh.creation.box(extents=np.asarray(g.box.size, dtype=float))
                parts.append(Part(frame, T, "mesh", color=color, mesh=box))
            elif g.cylinder is not None:
                parts.append(Part(frame, T, "cylinder", (g.cylinder.radius, g.cylinder.length), color))
            elif g.sphere is not None:
                parts.append(Part(frame, T, "sphere", (g.sphere.radius, 0.0), color))
    return tuple(parts)


def builtin_description(name: str) -> tuple[Path, str, str] | None:
    """The example-robot-data URDF of a built-in robot (file, base, flange link), if installed."""
    if name not in _DESCRIPTIONS:
        return None
    from robustik.robots.external import example_robot_data_urdf

    relative, base, tip = _DESCRIPTIONS[name]
    try:
        return example_robot_data_urdf(relative), base, tip
    except ModelError:
        return None


def _placement(robot: Robot, drawn: Robot, rng: np.random.Generator) -> FloatArray | None:
    """A with ``drawn.fk(q) = A robot.fk(q)`` for all q (checked at two configurations), or None."""
    q1, q2 = robot.random_q(rng), robot.random_q(rng)
    A = drawn.fk(q1) @ np.linalg.inv(robot.fk(q1))
    if np.max(np.abs(A @ robot.fk(q2) - drawn.fk(q2))) > 1e-6:
        return None
    return np.linalg.inv(A)


def arm_visual(robot: Robot, urdf: str | Path | None = None, *, meshes: bool = True) -> ArmVisual:
    """The drawing of ``robot``: the URDF's visuals when they can be read, else simple shapes.

    Args:
        robot: The controlled robot.
        urdf: The URDF ``robot`` was read from. For a built-in robot (``panda``, ``ur5``) the
            description of example-robot-data is used when that package is installed: drawn with
            the same joint values, placed by the constant transform between the two chains.
        meshes: False draws simple shapes whatever is available.
    """
    simple = ArmVisual(robot, simple_parts(robot), np.eye(4), "simple shapes")
    if not meshes:
        return simple
    try:
        if urdf is not None:
            parts = urdf_parts(robot, urdf)
            return ArmVisual(robot, parts, np.eye(4), f"meshes of {Path(urdf).name}") if parts else simple
        found = builtin_description(robot.name)
        if found is None:
            return simple
        path, base, tip = found
        drawn = Robot.from_urdf(path, base=base, tip=tip)
        if drawn.n != robot.n:
            return simple
        placement = _placement(robot, drawn, np.random.default_rng(0))
        if placement is None:  # not the same arm after all
            return simple
        parts = urdf_parts(drawn, path)
        return ArmVisual(drawn, parts, placement, f"meshes of {path.name}") if parts else simple
    except RobustikError:
        return simple


def wxyz_from_matrix(R: npt.ArrayLike) -> FloatArray:
    """(4,) the unit quaternion (w, x, y, z), w >= 0, of a (3, 3) rotation (or a (4, 4) pose's)."""
    M = np.asarray(R, dtype=float)[:3, :3]
    trace = M[0, 0] + M[1, 1] + M[2, 2]
    if trace > 0.0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = np.array([0.25 * s, (M[2, 1] - M[1, 2]) / s, (M[0, 2] - M[2, 0]) / s, (M[1, 0] - M[0, 1]) / s])
    else:
        i = int(np.argmax(np.diag(M)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + M[i, i] - M[j, j] - M[k, k], 1e-300))
        q = np.empty(4)
        q[0] = (M[k, j] - M[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (M[j, i] + M[i, j]) / s
        q[1 + k] = (M[k, i] + M[i, k]) / s
    q /= np.linalg.norm(q)
    return -q if q[0] < 0.0 else q


def pose_from_wxyz(wxyz: npt.ArrayLike, position: npt.ArrayLike) -> FloatArray:
    """(4, 4) the pose of a unit quaternion (w, x, y, z) (normalised here) and a position."""
    w, x, y, z = np.asarray(wxyz, dtype=float) / np.linalg.norm(np.asarray(wxyz, dtype=float))
    T = np.eye(4)
    T[:3, :3] = (
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )
    T[:3, 3] = np.asarray(position, dtype=float)
    return T
