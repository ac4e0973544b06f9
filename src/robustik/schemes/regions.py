r"""Singularity regions: a distance d_s(q) from a singularity, the region's edge d_0s and its joint set J_j.

The distance of a region (equations (22) and (23)) is either one of two geometric primitives,
evaluated by a compiled kernel from the joint origins and axes in the base frame (what the
kinematics kernel writes, see :meth:`robustik.model.Robot.joint_axes`), or any Python callable
``d_s(q) -> float`` for robots whose singularities the primitives cannot express (slower: one
Python call per region and step, and a fused compiled controller step cannot call it).

Primitives
    :class:`AxisAngle` ``(i, j)``: the angle [rad] between the axes of joints i and j, as lines, in
    [0, pi/2]: ``atan2(|z_i x z_j|, |z_i . z_j|)`` (accurate near 0, unlike ``acos``). It is 0 when
    the axes are parallel.

    :class:`PlaneDistance` ``(point, joint, axis=k | towards=c)``: the distance [m] of a point (a
    joint's origin, or the tip) from the plane that contains the axis of ``joint`` and is spanned by
    that axis and a second direction: the axis of joint k, or the vector from ``joint``'s origin to
    the origin of c (a joint, or the tip). It is 0 when the point lies in that plane. When the
    two directions are parallel the plane is undefined and the distance is 0: the point, the axis and
    the second direction are then degenerate in the same way as the singularity itself.

Encoding (what the compiled kernels read; see :func:`encode_regions`)
    ``geometry`` int64 (R, 4): ``[kind, a, b, c]`` per region, with the kinds
    :data:`AXIS_ANGLE` (a, b the joints), :data:`PLANE_AXIS` (a the point, b the plane's joint, c the
    joint of the second axis), :data:`PLANE_POINT` (a the point, b the plane's joint, c the second
    point) and :data:`GIVEN` (the distance is computed outside the kernel, by a Python callable, and
    stored in ``region_state[r, DISTANCE]`` before the call). A point index n (the number of joints)
    means the tip.

    ``region_table`` float64 (R, 1 + n): ``[d_0s, m_1, ..., m_n]``: the edge and the joint set as a
    0/1 membership per joint.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numba as nb
import numpy as np
import numpy.typing as npt

from robustik.errors import InvalidInput, InvalidParameter
from robustik.model.kinematics import chain_single
from robustik.spatial import FloatArray

if TYPE_CHECKING:
    from robustik.model import Robot

__all__ = [
    "AXIS_ANGLE",
    "GIVEN",
    "PLANE_AXIS",
    "PLANE_POINT",
    "TIP",
    "AxisAngle",
    "PlaneDistance",
    "SingularityRegion",
    "encode_regions",
    "region_distance",
    "region_distances",
    "region_distances_into",
]

AXIS_ANGLE = 0
PLANE_AXIS = 1
PLANE_POINT = 2
GIVEN = 3

TIP: Literal["tip"] = "tip"
"""Names the tip's origin as the point of a :class:`PlaneDistance`."""

# |z x s|^2 below this makes the plane of a PlaneDistance undefined (directions parallel).
_DEGENERATE = 1e-24

Point = int | Literal["tip"]


def _check_index(value: object, what: str) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise InvalidParameter(f"{what} must be a joint index (an int >= 0), got {value!r}")


def _check_point(value: object, what: str) -> None:
    if value != TIP:
        _check_index(value, what + " (or 'tip')")


@dataclass(frozen=True)
class AxisAngle:
    """The angle [rad] between the axes of joints ``i`` and ``j`` (0-based), folded into [0, pi/2].

    Attributes:
        i: First joint.
        j: Second joint, different from ``i``.
    """

    i: int
    j: int

    def __post_init__(self) -> None:
        _check_index(self.i, "AxisAngle.i")
        _check_index(self.j, "AxisAngle.j")
        if self.i == self.j:
            raise InvalidParameter(f"AxisAngle needs two different joints, got {self.i} twice")


@dataclass(frozen=True)
class PlaneDistance:
    """The distance [m] of a point from a plane that contains the axis of ``joint``.

    The plane passes through ``joint``'s origin and is spanned by its axis and either the axis of
    joint ``axis`` or the vector to the origin of ``towards``; give exactly one of the two.

    Attributes:
        point: The joint whose origin is the point, or :data:`TIP`.
        joint: The joint whose axis lies in the plane.
        axis: The joint whose axis gives the plane's second direction.
        towards: The joint (or :data:`TIP`) whose origin gives the second direction.
    """

    point: Point
    joint: int
    axis: int | None = None
    towards: Point | None = None

    def __post_init__(self) -> None:
        _check_point(self.point, "PlaneDistance.point")
        _check_index(self.joint, "PlaneDistance.joint")
        if (self.axis is None) == (self.towards is None):
            raise InvalidParameter("PlaneDistance takes exactly one of 'axis' and 'towards'")
        if self.axis is not None:
            _check_index(self.axis, "PlaneDistance.axis")
            if self.axis == self.joint:
                raise InvalidParameter("PlaneDistance: 'axis' must differ from 'joint'")
        else:
            _check_point(self.towards, "PlaneDistance.towards")
            if self.towards == self.joint:
                raise InvalidParameter("PlaneDistance: 'towards' must differ from 'joint'")


Distance = AxisAngle | PlaneDistance | Callable[[FloatArray], float]


@dataclass(frozen=True)
class SingularityRegion:
    """One singularity of a robot, for equations (22) and (23).

    Attributes:
        name: A name for diagnostics (e.g. ``"wrist"``).
        distance: d_s: an :class:`AxisAngle` [rad], a :class:`PlaneDistance` [m], or a Python
            callable ``d_s(q) -> float`` returning a finite value >= 0 (the slow path, see the module
            docstring).
        edge: d_0s, the edge of the region, in the unit of the distance, > 0.
        joints: J_j, the 0-based joints whose weights fall to w_q0s at the singularity (those whose
            rates grow without bound as d_s goes to 0). May be empty (damping only).
    """

    name: str
    distance: Distance
    edge: float
    joints: tuple[int, ...]

    def __post_init__(self) -> None:
        if not isinstance(self.distance, (AxisAngle, PlaneDistance)) and not callable(self.distance):
            raise InvalidParameter(
                f"region {self.name!r}: distance must be an AxisAngle, a PlaneDistance or a callable, "
                f"got {type(self.distance).__name__}"
            )
        edge = float(self.edge)
        if not (edge > 0.0 and math.isfinite(edge)):
            raise InvalidParameter(f"region {self.name!r}: the edge must be finite and > 0, got {self.edge}")
        joints = tuple(self.joints)
        for j in joints:
            _check_index(j, f"region {self.name!r}: a joint of the set")
        if len(set(joints)) != len(joints):
            raise InvalidParameter(f"region {self.name!r}: repeated joints in {joints}")
        object.__setattr__(self, "edge", edge)
        object.__setattr__(self, "joints", tuple(int(j) for j in joints))

    @property
    def compiled(self) -> bool:
        """Whether the distance is a primitive evaluated by the compiled kernel."""
        return isinstance(self.distance, (AxisAngle, PlaneDistance))


def encode_regions(regions: Sequence[SingularityRegion], n: int) -> tuple[npt.NDArray[np.int64], FloatArray]:
    """The ``geometry`` (R, 4) and ``region_table`` (R, 1 + n) arrays of the module docstring.

    Args:
        regions: The regions.
        n: The robot's number of joints (joint indices must be < n).

    Returns:
        ``(geometry, region_table)``.

    Raises:
        InvalidParameter: a joint index >= n.
    """
    R = len(regions)
    geometry = np.full((R, 4), -1, dtype=np.int64)
    table = np.zeros((R, 1 + n))

    def joint(value: int, what: str, name: str) -> int:
        if value >= n:
            raise InvalidParameter(f"region {name!r}: {what} {value} is out of range for {n} joints")
        return int(value)

    def point(value: Point, what: str, name: str) -> int:
        return n if value == TIP else joint(value, what, name)

    for r, region in enumerate(regions):
        dist = region.distance
        if isinstance(dist, AxisAngle):
            geometry[r] = (
                AXIS_ANGLE,
                joint(dist.i, "joint", region.name),
                joint(dist.j, "joint", region.name),
                -1,
            )
        elif isinstance(dist, PlaneDistance):
            p = point(dist.point, "point", region.name)
            b = joint(dist.joint, "joint", region.name)
            if dist.axis is not None:
                geometry[r] = (PLANE_AXIS, p, b, joint(dist.axis, "axis", region.name))
            else:
                geometry[r] = (PLANE_POINT, p, b, point(dist.towards, "towards", region.name))  # type: ignore[arg-type]
        else:
            geometry[r, 0] = GIVEN
        table[r, 0] = region.edge
        for j in region.joints:
            table[r, 1 + joint(j, "joint of the set", region.name)] = 1.0
    return geometry, table


@nb.njit(cache=True)
def _point(A: FloatArray, tip: FloatArray, k: int) -> tuple[float, float, float]:
    if k == A.shape[0]:
        return tip[0], tip[1], tip[2]
    return A[k, 0], A[k, 1], A[k, 2]


@nb.njit(cache=True)
def region_distance(code: npt.NDArray[np.int64], A: FloatArray, tip: FloatArray) -> float:
    """The distance of one compiled region from the joint origins and axes.

    Args:
        code: (4,) a row of ``geometry``; its kind must not be :data:`GIVEN`.
        A: (n, 6) each joint's origin and unit axis in the base frame (the kinematics kernel's output).
        tip: (3,) the tip's origin in the base frame.

    Returns:
        The angle [rad] or length [m].
    """
    kind = code[0]
    if kind == AXIS_ANGLE:
        i, j = code[1], code[2]
        ax, ay, az = A[i, 3], A[i, 4], A[i, 5]
        bx, by, bz = A[j, 3], A[j, 4], A[j, 5]
        cx = ay * bz - az * by
        cy = az * bx - ax * bz
        cz = ax * by - ay * bx
        return math.atan2(math.sqrt(cx * cx + cy * cy + cz * cz), abs(ax * bx + ay * by + az * bz))
    # A plane through joint b's origin o, spanned by its axis z and s.
    b = code[2]
    ox, oy, oz = A[b, 0], A[b, 1], A[b, 2]
    zx, zy, zz = A[b, 3], A[b, 4], A[b, 5]
    if kind == PLANE_AXIS:
        c = code[3]
        sx, sy, sz = A[c, 3], A[c, 4], A[c, 5]
    else:
        px, py, pz = _point(A, tip, code[3])
        sx, sy, sz = px - ox, py - oy, pz - oz
    nx = zy * sz - zz * sy
    ny = zz * sx - zx * sz
    nz = zx * sy - zy * sx
    nn = nx * nx + ny * ny + nz * nz
    if nn <= _DEGENERATE:
        return 0.0
    px, py, pz = _point(A, tip, code[1])
    return float(abs(nx * (px - ox) + ny * (py - oy) + nz * (pz - oz)) / math.sqrt(nn))


@nb.njit(cache=True)
def region_distances_into(
    geometry: npt.NDArray[np.int64], A: FloatArray, tip: FloatArray, out: FloatArray
) -> None:
    """The distance of every compiled region into ``out`` (R,); :data:`GIVEN` rows are left alone."""
    for r in range(geometry.shape[0]):
        if geometry[r, 0] != GIVEN:
            out[r] = region_distance(geometry[r], A, tip)


def region_distances(robot: Robot, regions: Sequence[SingularityRegion], q: npt.ArrayLike) -> FloatArray:
    """The distance d_s(q) of each region at one configuration (for analysis and tests).

    Args:
        robot: The robot the regions describe.
        regions: The regions.
        q: (n,) configuration.

    Returns:
        (R,) distances, in each region's unit.

    Raises:
        InvalidInput: a wrong q, or a callable that returns a value that is not finite and >= 0.
        InvalidParameter: a region index out of range for the robot.
    """
    qa = np.ascontiguousarray(robot._check_q(q), dtype=np.float64)
    if qa.shape != (robot.n,):
        raise InvalidInput(f"q must have shape ({robot.n},), got {qa.shape}")
    geometry, _ = encode_regions(regions, robot.n)
    T = np.empty((4, 4))
    A = np.empty((robot.n, 6))
    if chain_single(robot._frames, qa, T, np.empty((6, 0)), A):
        raise InvalidInput("q contains NaN or inf")
    out = np.zeros(len(regions))
    region_distances_into(geometry, A, np.ascontiguousarray(T[:3, 3]), out)
    for r, region in enumerate(regions):
        if not region.compiled:
            out[r] = call_distance(region, qa)
    return out


def call_distance(region: SingularityRegion, q: FloatArray) -> float:
    """Evaluate a region's Python callable distance and check its value.

    Raises:
        InvalidInput: the value is not a finite number >= 0.
    """
    fn = region.distance
    value = float(fn(q))  # type: ignore[operator]
    if not (value >= 0.0 and math.isfinite(value)):
        raise InvalidInput(f"region {region.name!r}: the distance must be finite and >= 0, got {value}")
    return value
