"""The serial chain: joints, limits, reach, forward kinematics and the geometric Jacobian."""

from __future__ import annotations

import math
import os
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt

from robustik.errors import InvalidInput, InvalidParameter, ModelError
from robustik.model.kinematics import COUPLED, PLAIN, PRISMATIC, REVOLUTE, chain_batch, chain_single
from robustik.spatial import FloatArray

__all__ = ["MAX_MIMIC_RATIO", "MAX_REACH", "Joint", "JointType", "Mimic", "Robot"]

JointType = Literal["revolute", "prismatic", "continuous"]
_HALF_MAX = 0.5 * np.finfo(float).max  # limits up to this have a finite difference
MAX_REACH = 1e150
"""The largest reach of a chain [m]: the squares of its lengths (in J J^T, say) stay finite."""
MAX_MIMIC_RATIO = 1e6
"""The largest magnitude of a mimic joint's multiplier (a transmission ratio)."""
_JOINT_TYPES = ("revolute", "prismatic", "continuous")


def _as_transform(value: npt.ArrayLike | None, what: str) -> FloatArray:
    if value is None:
        return np.eye(4)
    from robustik.spatial import validate_pose

    try:
        return validate_pose(value, what)
    except InvalidInput as exc:
        raise ModelError(str(exc)) from None


@dataclass(frozen=True)
class Mimic:
    """A joint that follows another: ``q_joint = multiplier * q_master + offset`` (URDF ``<mimic>``).

    Attributes:
        joint: The master joint's name.
        multiplier: [rad/rad], [m/m], [m/rad] or [rad/m] by the two joints' types; at most
            :data:`MAX_MIMIC_RATIO` in magnitude.
        offset: [rad] or [m], by the mimic joint's type.
    """

    joint: str
    multiplier: float = 1.0
    offset: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.joint, str) or not self.joint:
            raise ModelError(f"a mimic needs the master joint's name, got {self.joint!r}")
        for what in ("multiplier", "offset"):
            value = getattr(self, what)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ModelError(f"mimic of {self.joint!r}: {what} must be a finite number, got {value!r}")
            object.__setattr__(self, what, float(value))
        if abs(self.multiplier) > MAX_MIMIC_RATIO:
            raise ModelError(
                f"mimic of {self.joint!r}: the multiplier {self.multiplier} exceeds {MAX_MIMIC_RATIO:g} "
                "in magnitude (the Jacobian's column would overflow)"
            )


@dataclass(frozen=True)
class Joint:
    """One moving joint of a serial chain.

    Attributes:
        name: Unique name.
        type: ``"revolute"``, ``"prismatic"`` or ``"continuous"`` (a revolute joint without limits).
        origin: (4, 4) transform from the previous joint's moving frame (or the base) to this joint's
            frame at q = 0.
        axis: (3,) direction of motion in this joint's frame; normalised on construction.
        lower: Lower limit [rad] or [m]; ``-inf`` for a continuous joint.
        upper: Upper limit [rad] or [m]; ``+inf`` for a continuous joint.
        max_speed: Speed limit [rad/s] or [m/s], ``inf`` when unknown.
        mimic: When set, the joint is no variable of its own: it follows its master (see
            :class:`Mimic`), and the master's limits and speed apply (its own are kept, unused).
    """

    name: str
    type: JointType = "revolute"
    origin: FloatArray = field(default_factory=lambda: np.eye(4))
    axis: FloatArray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    lower: float = -math.inf
    upper: float = math.inf
    max_speed: float = math.inf
    mimic: Mimic | None = None

    def __post_init__(self) -> None:
        if self.mimic is not None and not isinstance(self.mimic, Mimic):
            raise ModelError(f"joint {self.name!r}: mimic must be a Mimic, got {type(self.mimic).__name__}")
        if self.type not in _JOINT_TYPES:
            raise ModelError(f"joint {self.name!r}: unknown type {self.type!r}; known types: {_JOINT_TYPES}")
        origin = _as_transform(self.origin, f"joint {self.name!r} origin")
        axis = np.asarray(self.axis, dtype=float)
        if axis.shape != (3,) or not np.all(np.isfinite(axis)):
            raise ModelError(f"joint {self.name!r}: the axis must be 3 finite numbers, got {axis}")
        norm = math.hypot(*axis.tolist())  # scaled: no overflow for large components
        if norm < 1e-9:
            raise ModelError(f"joint {self.name!r}: the axis {axis.tolist()} has zero length")
        lower, upper = float(self.lower) + 0.0, float(self.upper) + 0.0  # + 0.0: no -0.0 limit
        if self.type == "continuous":
            lower, upper = -math.inf, math.inf
        if math.isnan(lower) or math.isnan(upper):
            raise ModelError(f"joint {self.name!r}: a limit is NaN")
        if lower > upper:
            raise InvalidParameter(
                f"joint {self.name!r}: lower limit {lower} is greater than upper limit {upper}"
            )
        if self.type == "prismatic" and not (math.isfinite(lower) and math.isfinite(upper)):
            raise ModelError(f"joint {self.name!r}: a prismatic joint needs finite limits")
        speed = float(self.max_speed)
        if not speed > 0.0:  # also refuses NaN
            raise ModelError(f"joint {self.name!r}: max_speed must be > 0, got {self.max_speed}")
        origin.setflags(write=False)
        unit = axis / norm
        unit.setflags(write=False)
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "axis", unit)
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)
        object.__setattr__(self, "max_speed", speed)


def _rotation_to_z(axis: FloatArray) -> FloatArray:
    """A (4, 4) rotation C with C e_z = axis (exactly the identity for +z)."""
    C = np.eye(4)
    if np.array_equal(axis, (0.0, 0.0, 1.0)):
        return C
    if np.array_equal(axis, (0.0, 0.0, -1.0)):
        C[1, 1] = C[2, 2] = -1.0
        return C
    z = axis
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = helper - z * float(helper @ z)
    x /= np.linalg.norm(x)
    y = np.array([z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2], z[0] * x[1] - z[1] * x[0]])
    C[:3, 0], C[:3, 1], C[:3, 2] = x, y, z
    return C


def _rotation_z(angle: float) -> FloatArray:
    c, s = math.cos(angle), math.sin(angle)
    R = np.eye(4)
    R[0, 0], R[0, 1], R[1, 0], R[1, 1] = c, -s, s, c
    return R


def _translation_z(d: float) -> FloatArray:
    T = np.eye(4)
    T[2, 3] = d
    return T


def _resolve_mimics(
    joints: tuple[Joint, ...], masters: tuple[Joint, ...]
) -> list[tuple[Joint, float, float]]:
    """For each chain joint, ``(variable, a, b)``: its position is ``a * q[variable] + b``.

    A mimic of a mimic composes (``a2 (a1 q + b1) + b2``); a master that is neither on the chain nor
    in ``masters``, a cycle of mimics, or a master in ``masters`` that nothing mimics is an error.
    """
    by_name = {j.name: j for j in (*joints, *masters)}
    out = []
    used: set[str] = set()
    for j in joints:
        a, b, cur, seen = 1.0, 0.0, j, [j.name]
        while cur.mimic is not None:
            master = by_name.get(cur.mimic.joint)
            if master is None:
                raise ModelError(
                    f"joint {cur.name!r} mimics {cur.mimic.joint!r}, which is neither on the chain nor among "
                    "the masters given"
                )
            a, b = a * cur.mimic.multiplier, a * cur.mimic.offset + b
            if master.name in seen:
                raise ModelError(f"mimic joints form a cycle: {' -> '.join([*seen, master.name])}")
            seen.append(master.name)
            cur = master
        used.update(seen)
        out.append((cur, a, b))
    unused = [m.name for m in masters if m.name not in used]
    if unused:
        raise ModelError(f"masters {unused} drive no joint of the chain")
    return out


class Robot:
    """A serial chain of revolute, prismatic and continuous joints, some of which may mimic others.

    Build one with :meth:`from_dh`, :meth:`from_urdf`, :meth:`from_mjcf` or a function of
    :mod:`robustik.robots`, or directly from a list of :class:`Joint`.

    Args:
        joints: The moving joints, base to tip; a joint with a :class:`Mimic` follows its master.
        tip: (4, 4) transform from the last joint's moving frame to the tip frame.
        name: A name for messages and reports.
        links: Names of the chain's links, base to tip (for messages); defaults to generic names.
        masters: Joints off the chain that a joint of the chain mimics (a gripper's master finger):
            each becomes a variable of the chain; only its name, type, limits and speed matter.
        link_anchors: Where each of ``links`` is on the chain: ``(m, F)`` per link, m the number of
            moving joints before it and F (4, 4) its pose in the moving frame of joint m - 1 (in
            the base frame for m = 0). Defaults to the base, each joint's moving frame, and the tip
            (which needs ``links`` to have ``len(joints) + 2`` names, or none).

    The chain's variables are its joints that mimic none, and the masters of the others, in the order
    of the first joint each drives (as in Pinocchio's mimic joints): ``q`` has one entry per variable,
    a mimic joint moves by ``multiplier * q[master] + offset``, and its Jacobian column adds to its
    master's (times the multiplier). Without mimic joints the variables are the joints.

    Attributes:
        n: Number of variables (of joints, without mimic joints).
        joints: Every moving joint of the chain, base to tip, mimic joints included.
        joint_names: Variable names, base to tip.
        joint_types: Variable types, base to tip.
        joint_variables: For each of ``joints``, the index of the variable that drives it.
        lower: (n,) lower limits, ``-inf`` for continuous joints (read-only).
        upper: (n,) upper limits, ``+inf`` for continuous joints (read-only).
        max_speed: (n,) speed limits [rad/s or m/s], ``inf`` where unknown (read-only).
        reach: An upper bound [m] of the distance from the base origin to the tip origin over all
            configurations within the limits: the sum of the lengths of the constant translations
            along the chain plus the largest travel of each prismatic joint (of a mimic joint, over its
            master's range; for a slide that follows a continuous joint, over one turn of it within
            [-pi, pi]: no bound holds for all turns); at most :data:`MAX_REACH`. Used for the task
            weighting NORM = pi / reach of the paper's equation (30).
    """

    def __init__(
        self,
        joints: Sequence[Joint],
        tip: npt.ArrayLike | None = None,
        *,
        name: str = "robot",
        links: Sequence[str] | None = None,
        masters: Sequence[Joint] = (),
        link_anchors: Sequence[tuple[int, npt.ArrayLike]] | None = None,
    ) -> None:
        joints = tuple(joints)
        masters = tuple(masters)
        if not joints:
            raise ModelError("a robot needs at least one moving joint")
        for j in (*joints, *masters):
            if not isinstance(j, Joint):
                raise ModelError(f"expected Joint objects, got {type(j).__name__}")
        names = [j.name for j in (*joints, *masters)]
        duplicates = sorted(name for name, count in Counter(names).items() if count > 1)
        if duplicates:
            raise ModelError(f"joint names must be unique; repeated: {duplicates}")
        drives = _resolve_mimics(joints, masters)
        variables: list[Joint] = []
        index: dict[str, int] = {}
        first = []
        for master, _, _ in drives:
            first.append(master.name not in index)
            if first[-1]:
                index[master.name] = len(variables)
                variables.append(master)
        n = len(variables)
        self.name = name
        self.joints = joints
        self.n = n
        self.joint_names = tuple(v.name for v in variables)
        self.joint_types: tuple[JointType, ...] = tuple(v.type for v in variables)
        self.joint_variables = tuple(index[master.name] for master, _, _ in drives)
        self.links = tuple(links) if links is not None else ("base", *(j.name for j in joints), "tip")
        self.tip = _as_transform(tip, "tip transform")
        self.tip.setflags(write=False)
        self._link_anchors = self._anchors(link_anchors, len(joints))
        self.lower = self._frozen([v.lower for v in variables])
        self.upper = self._frozen([v.upper for v in variables])
        self.max_speed = self._frozen([v.max_speed for v in variables])

        # Normalised chain (see robustik.model.kinematics): every axis brought to z, offsets folded in.
        m = len(joints)
        frames = np.zeros((m + 1, 16))
        previous_c_inv = np.eye(4)
        reach = 0.0
        plain = n == m
        for k, (j, (master, a, b)) in enumerate(zip(joints, drives, strict=True)):
            if not (math.isfinite(a) and math.isfinite(b)):
                raise ModelError(
                    f"joint {j.name!r}: its mimic's composed multiplier {a:g} and offset {b:g} overflow"
                )
            C = _rotation_to_z(j.axis)
            F = previous_c_inv @ j.origin @ C
            if b != 0.0:
                F = F @ (_translation_z(b) if j.type == "prismatic" else _rotation_z(b))
            frames[k, :9] = F[:3, :3].ravel()
            frames[k, 9:12] = F[:3, 3]
            frames[k, 12] = PRISMATIC if j.type == "prismatic" else REVOLUTE
            frames[k, 13] = self.joint_variables[k]
            frames[k, 14] = a
            frames[k, 15] = 1.0 if first[k] else 0.0
            plain = plain and self.joint_variables[k] == k and a == 1.0 and b == 0.0
            if a != 1.0 or b != 0.0:
                # The mimic joint's position over its master's range must be a number (a huge range
                # times a multiplier overflows, and the kinematics would be NaN there).
                lo, hi = (master.lower, master.upper) if master.type != "continuous" else (-math.pi, math.pi)
                finite = math.isfinite(lo) and math.isfinite(hi)
                if finite and not (math.isfinite(a * lo + b) and math.isfinite(a * hi + b)):
                    raise ModelError(
                        f"joint {j.name!r} ({a:g} x {master.name!r} + {b:g}) overflows over its master's "
                        f"range [{lo:g}, {hi:g}]"
                    )
            reach += math.hypot(*j.origin[:3, 3].tolist())  # scaled: no overflow
            if j.type == "prismatic":
                # Over the master's range (its own limits do not hold a mimic joint); a continuous
                # master, over one turn (within [-pi, pi], as random_q draws it).
                lo, hi = (master.lower, master.upper) if master.type != "continuous" else (-math.pi, math.pi)
                reach += abs(b) if a == 0.0 else max(abs(a * lo + b), abs(a * hi + b))
            previous_c_inv = C.T
        F = previous_c_inv @ self.tip
        frames[m, :9] = F[:3, :3].ravel()
        frames[m, 9:12] = F[:3, 3]
        frames[m, 12] = PLAIN if plain else COUPLED
        reach += math.hypot(*self.tip[:3, 3].tolist())
        if not reach <= MAX_REACH:
            raise ModelError(
                f"the chain's reach {reach} m exceeds {MAX_REACH:g} m: its offsets or travels are too large "
                "for the arithmetic of its kinematics"
            )
        self.reach = reach
        self._coupling = (self._frozen([a for _, a, _ in drives]), self._frozen([b for _, _, b in drives]))
        frames.setflags(write=False)
        self._frames = frames
        # Placeholders for outputs that a call does not want.
        self._no_j = np.empty((6, 0))
        self._no_a = np.empty((0, 6))
        self._no_j_batch = np.empty((1, 6, 0))
        self._no_a_batch = np.empty((1, 0, 6))

    def _anchors(
        self, given: Sequence[tuple[int, npt.ArrayLike]] | None, m: int
    ) -> tuple[tuple[int, FloatArray], ...]:
        if given is None:
            if len(self.links) != m + 2:
                return ()  # links named without anchors: no link but the tip can be controlled
            return ((0, np.eye(4)), *((i + 1, np.eye(4)) for i in range(m)), (m, self.tip))
        if len(given) != len(self.links):
            raise ModelError(f"link_anchors needs one (m, F) per link: {len(self.links)}, got {len(given)}")
        out = []
        for count, F in given:
            if not (isinstance(count, (int, np.integer)) and 0 <= count <= m):
                raise ModelError(f"a link anchor's joint count must be in [0, {m}], got {count!r}")
            out.append((int(count), _as_transform(F, "link anchor")))
        return tuple(out)

    def link_chain(self, link: str, offset: npt.ArrayLike | None = None) -> FloatArray:
        """The normalised chain (see :mod:`robustik.model.kinematics`) from the base to a link's frame.

        The frame is ``link``'s pose times ``offset`` (4, 4); the chain takes the robot's n
        variables, and those that move nothing before the link have zero Jacobian columns. Used by
        :class:`~robustik.controller.Controller` (``link=``) and :meth:`link_pose`.

        Raises:
            InvalidParameter: an unknown link, or an offset that is not a rigid transform.
        """
        if link not in self.links or not self._link_anchors:
            known = ", ".join(self.links) if self._link_anchors else "none (this model gives no link poses)"
            raise InvalidParameter(f"unknown link {link!r} of {self.name}; links: {known}")
        m, F = self._link_anchors[self.links.index(link)]
        try:
            extra = _as_transform(offset, "link offset")
        except ModelError as exc:
            raise InvalidParameter(str(exc)) from None
        if m == 0:
            raise InvalidParameter(f"link {link!r} is before the first moving joint: no joint moves it")
        frames = np.array(self._frames[: m + 1])
        # The moving frame of joint m - 1 in normalised form is the original one times C: undo C.
        C = _rotation_to_z(self.joints[m - 1].axis)
        pose = C.T @ F @ extra
        frames[m, :9] = pose[:3, :3].ravel()
        frames[m, 9:12] = pose[:3, 3]
        frames[m, 12:16] = 0.0
        frames[m, 12] = COUPLED  # n variables for the chain's first m joints
        for k in range(m):
            frames[k, 13] = self.joint_variables[k]
            frames[k, 14] = self._coupling[0][k]
        frames.setflags(write=False)
        return frames

    def link_pose(self, link: str, q: npt.ArrayLike, offset: npt.ArrayLike | None = None) -> FloatArray:
        """Pose (4, 4) of a link's frame (times ``offset``) in the base frame at the (n,) ``q``."""
        return self.link_pose_jacobian(link, q, offset)[0]

    def link_pose_jacobian(
        self, link: str, q: npt.ArrayLike, offset: npt.ArrayLike | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """Pose (4, 4) and geometric Jacobian (6, n) of a link's frame (times ``offset``) at ``q`` (n,)."""
        frames = self.link_chain(link, offset)
        qa = self._check_q(q)
        if qa.ndim != 1:
            raise InvalidInput(f"q must have shape ({self.n},) here, got {qa.shape}")
        T = np.empty((4, 4))
        J = np.empty((6, self.n))
        if chain_single(frames, qa, T, J, self._no_a):
            raise self._nonfinite(qa)
        return T, J

    def chain_q(self, q: npt.ArrayLike) -> FloatArray:
        """The position of every joint of :attr:`joints` (mimic joints included) for variables ``q``.

        Args:
            q: (..., n) variables.

        Returns:
            (..., m) joint positions, ``multiplier * q[master] + offset`` for a mimic joint.
        """
        qa = self._check_q(q)
        a, b = self._coupling
        return a * qa[..., list(self.joint_variables)] + b

    @staticmethod
    def _frozen(values: Sequence[float]) -> FloatArray:
        arr = np.array(values, dtype=float)
        arr.setflags(write=False)
        return arr

    # --- constructors -------------------------------------------------------------------------

    @classmethod
    def from_dh(
        cls,
        *,
        a: Sequence[float],
        d: Sequence[float],
        alpha: Sequence[float],
        offset: Sequence[float] | None = None,
        theta: Sequence[float] | None = None,
        joint_types: Sequence[JointType] | None = None,
        lower: Sequence[float] | None = None,
        upper: Sequence[float] | None = None,
        max_speed: Sequence[float] | None = None,
        convention: Literal["standard", "modified"] = "standard",
        base: npt.ArrayLike | None = None,
        tool: npt.ArrayLike | None = None,
        joint_names: Sequence[str] | None = None,
        name: str = "dh_robot",
    ) -> Robot:
        """A robot from a Denavit-Hartenberg table; see :func:`robustik.model.dh.robot_from_dh`."""
        from robustik.model.dh import robot_from_dh

        return robot_from_dh(
            a=a,
            d=d,
            alpha=alpha,
            offset=offset,
            theta=theta,
            joint_types=joint_types,
            lower=lower,
            upper=upper,
            max_speed=max_speed,
            convention=convention,
            base=base,
            tool=tool,
            joint_names=joint_names,
            name=name,
        )

    @classmethod
    def from_urdf(
        cls,
        source: str | bytes | os.PathLike[str],
        base: str | None = None,
        tip: str | None = None,
        *,
        max_bytes: int | None = None,
    ) -> Robot:
        """A robot from a URDF file or XML text; see :func:`robustik.model.urdf.robot_from_urdf`."""
        from robustik.model.urdf import MAX_URDF_BYTES, robot_from_urdf

        return robot_from_urdf(
            source, base=base, tip=tip, max_bytes=MAX_URDF_BYTES if max_bytes is None else max_bytes
        )

    @classmethod
    def from_mjcf(
        cls,
        source: str | bytes | os.PathLike[str],
        base: str | None = None,
        tip: str | None = None,
        *,
        max_bytes: int | None = None,
    ) -> Robot:
        """A robot from an MJCF file or XML text; see :func:`robustik.model.mjcf.robot_from_mjcf`."""
        from robustik.model.mjcf import MAX_MJCF_BYTES, robot_from_mjcf

        return robot_from_mjcf(
            source, base=base, tip=tip, max_bytes=MAX_MJCF_BYTES if max_bytes is None else max_bytes
        )

    # --- kinematics ---------------------------------------------------------------------------

    def _check_q(self, q: npt.ArrayLike) -> FloatArray:
        if type(q) is np.ndarray and q.dtype == np.float64 and q.shape == (self.n,):
            return q
        try:
            qa = np.asarray(q, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InvalidInput(f"q must be numeric, got {type(q).__name__}: {exc}") from None
        if qa.ndim == 0 or qa.shape[-1] != self.n:
            raise InvalidInput(
                f"q must have shape (..., {self.n}) for {self.name} ({self.n} joints), got shape {qa.shape}"
            )
        return qa

    def _batch(self, qa: FloatArray, want_j: bool, want_a: bool) -> tuple[FloatArray, FloatArray, FloatArray]:
        if not np.all(np.isfinite(qa)):
            bad = np.argwhere(~np.isfinite(qa.reshape(-1, self.n)))[0]
            raise InvalidInput(f"q contains NaN or inf (configuration {bad[0]}, joint {bad[1]})")
        Q = np.ascontiguousarray(qa.reshape(-1, self.n))
        N = Q.shape[0]
        T = np.empty((N, 4, 4))
        J = np.empty((N, 6, self.n)) if want_j else self._no_j_batch
        A = np.empty((N, self.n, 6)) if want_a else self._no_a_batch
        if N:
            chain_batch(self._frames, Q, T, J, A)
        return T, J, A

    def _nonfinite(self, q: FloatArray) -> InvalidInput:
        bad = [self.joint_names[i] for i in range(self.n) if not math.isfinite(q[i])]
        return InvalidInput(f"q contains NaN or inf at joint(s) {bad}")

    def fk(self, q: npt.ArrayLike) -> FloatArray:
        """Pose of the tip in the base frame.

        Args:
            q: (n,) or (..., n) joint positions [rad or m].

        Returns:
            (4, 4) or (..., 4, 4) homogeneous transforms.

        Raises:
            InvalidInput: wrong length, or NaN or inf.
        """
        qa = self._check_q(q)
        if qa.ndim == 1:
            T = np.empty((4, 4))
            if chain_single(self._frames, qa, T, self._no_j, self._no_a):
                raise self._nonfinite(qa)
            return T
        return self._batch(qa, False, False)[0].reshape((*qa.shape[:-1], 4, 4))

    def jacobian(self, q: npt.ArrayLike) -> FloatArray:
        """Geometric Jacobian: rows [linear velocity of the tip origin; angular velocity], base frame.

        Args:
            q: (n,) or (..., n) joint positions.

        Returns:
            (6, n) or (..., 6, n).

        Raises:
            InvalidInput: wrong length, or NaN or inf.
        """
        return self.fk_jacobian(q)[1]

    def fk_jacobian(self, q: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Pose and Jacobian in one pass over the chain (cheaper than :meth:`fk` then :meth:`jacobian`).

        Returns:
            ``(T, J)`` with shapes (..., 4, 4) and (..., 6, n).
        """
        qa = self._check_q(q)
        if qa.ndim == 1:
            T = np.empty((4, 4))
            J = np.empty((6, self.n))
            if chain_single(self._frames, qa, T, J, self._no_a):
                raise self._nonfinite(qa)
            return T, J
        T, J, _ = self._batch(qa, True, False)
        lead = qa.shape[:-1]
        return T.reshape((*lead, 4, 4)), J.reshape((*lead, 6, self.n))

    def joint_axes(self, q: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Origin and unit axis of every joint in the base frame.

        Returns:
            ``(origins, axes)``, each (..., n, 3).
        """
        qa = self._check_q(q)
        A: FloatArray
        if qa.ndim == 1:
            T = np.empty((4, 4))
            A = np.empty((self.n, 6))
            if chain_single(self._frames, qa, T, self._no_j, A):
                raise self._nonfinite(qa)
        else:
            A = self._batch(qa, False, True)[2].reshape((*qa.shape[:-1], self.n, 6))
        return A[..., :3], A[..., 3:]

    # --- configurations -----------------------------------------------------------------------

    def random_q(self, rng: np.random.Generator, size: int | None = None) -> FloatArray:
        """Configurations drawn uniformly within the limits (continuous joints within [-pi, pi]).

        Args:
            rng: The random generator (seed it for repeatable draws).
            size: Number of configurations; ``None`` for a single (n,) vector.
        """
        lo = np.where(np.isfinite(self.lower), self.lower, -math.pi)
        hi = np.where(np.isfinite(self.upper), self.upper, math.pi)
        shape = (self.n,) if size is None else (size, self.n)
        if np.all(np.abs(lo) <= _HALF_MAX) and np.all(np.abs(hi) <= _HALF_MAX):
            return rng.uniform(lo, hi, size=shape)
        u = rng.random(shape)  # a range too wide for hi - lo: the same law without the difference
        return np.clip((1.0 - u) * lo + u * hi, lo, hi)

    def mid_q(self) -> FloatArray:
        """The middle of each joint range (0 for continuous joints)."""
        lo = np.where(np.isfinite(self.lower), self.lower, 0.0)
        hi = np.where(np.isfinite(self.upper), self.upper, 0.0)
        # No overflow; clipped, as halving a subnormal can round it out of the range.
        return np.clip(0.5 * lo + 0.5 * hi, lo, hi)

    def within_limits(self, q: npt.ArrayLike, tol: float = 0.0) -> bool:
        """Whether every joint of ``q`` (..., n) lies within [lower - tol, upper + tol]."""
        qa = self._check_q(q)
        return bool(np.all(qa >= self.lower - tol) and np.all(qa <= self.upper + tol))

    def __repr__(self) -> str:
        return f"Robot(name={self.name!r}, n={self.n}, joints={list(self.joint_names)})"
