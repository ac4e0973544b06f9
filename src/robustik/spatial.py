"""SE(3) and SO(3) helpers: elementary transforms, pose validation, the log map and the pose error.

Poses are (4, 4) homogeneous matrices; rotation vectors are (3,) axis times angle [rad]. The pose
error used by every solver is the 6-vector ``[p_target - p; log(R_target R^T)]``, both parts in the
base frame, position rows first (the convention of the paper's task weighting, equation (30)).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
import numpy.typing as npt

from robustik.errors import InvalidInput

FloatArray = npt.NDArray[np.float64]

__all__ = [
    "POSE_BOTTOM_ROW",
    "POSE_NONFINITE",
    "POSE_NOT_ROTATION",
    "POSE_OK",
    "FloatArray",
    "check_pose_code",
    "orthonormalized",
    "pose_error",
    "pose_error_into",
    "quat_to_matrix",
    "rotation_angle",
    "rotx",
    "roty",
    "rotz",
    "rpy_to_matrix",
    "se3_exp",
    "so3_exp",
    "so3_log",
    "transform",
    "transl",
    "validate_pose",
]

# Tolerance on ||R^T R - I|| (max abs entry) and |det R - 1| for a pose to count as a rotation.
ROTATION_TOL = 1e-6


def rotx(angle: float) -> FloatArray:
    """Homogeneous rotation about x by ``angle`` [rad]."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]], dtype=float)


def roty(angle: float) -> FloatArray:
    """Homogeneous rotation about y by ``angle`` [rad]."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1]], dtype=float)


def rotz(angle: float) -> FloatArray:
    """Homogeneous rotation about z by ``angle`` [rad]."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)


def transl(x: float, y: float, z: float) -> FloatArray:
    """Homogeneous translation by (x, y, z) [m]."""
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def rpy_to_matrix(roll: float, pitch: float, yaw: float) -> FloatArray:
    """Rotation matrix of URDF roll-pitch-yaw angles: ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``."""
    return (rotz(yaw) @ roty(pitch) @ rotx(roll))[:3, :3]


def quat_to_matrix(quat: npt.ArrayLike, *, tol: float = 1e-6) -> FloatArray:
    """Rotation matrix of a unit quaternion given as (x, y, z, w).

    Raises:
        InvalidInput: not 4 finite numbers, or a norm that differs from 1 by more than ``tol``.
    """
    qa = np.asarray(quat, dtype=float)
    if qa.shape != (4,) or not np.all(np.isfinite(qa)):
        raise InvalidInput(f"a quaternion is 4 finite numbers (x, y, z, w), got {quat!r}")
    norm = float(np.linalg.norm(qa))
    if abs(norm - 1.0) > tol:
        raise InvalidInput(f"quaternion {qa.tolist()} is not unit (norm {norm:.9g})")
    x, y, z, w = qa / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def transform(rotation: npt.ArrayLike, translation: npt.ArrayLike) -> FloatArray:
    """Homogeneous matrix from a (3, 3) rotation and a (3,) translation."""
    T = np.eye(4)
    T[:3, :3] = rotation
    T[:3, 3] = translation
    return T


def validate_pose(pose: npt.ArrayLike, name: str = "pose", tol: float = ROTATION_TOL) -> FloatArray:
    """Return ``pose`` as a float (4, 4) array, or raise if it is not a rigid transform.

    Raises:
        InvalidInput: wrong shape, NaN or inf, a bottom row other than (0, 0, 0, 1), or a rotation
            block that is not orthonormal with determinant +1 (within ``tol``).
    """
    try:
        T = np.asarray(pose, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"{name} is not a numeric (4, 4) array: {exc}") from None
    if T.shape != (4, 4):
        raise InvalidInput(f"{name} must have shape (4, 4), got {T.shape}")
    if not np.all(np.isfinite(T)):
        raise InvalidInput(f"{name} contains NaN or inf")
    if np.max(np.abs(T[3] - (0.0, 0.0, 0.0, 1.0))) > tol:
        raise InvalidInput(f"{name} bottom row must be (0, 0, 0, 1), got {T[3].tolist()}")
    R = T[:3, :3]
    ortho = float(np.max(np.abs(R.T @ R - np.eye(3))))
    det = float(np.linalg.det(R))
    if ortho > tol or abs(det - 1.0) > tol:
        raise InvalidInput(
            f"{name} rotation block is not a rotation (max |R^T R - I| = {ortho:.3g}, det = {det:.6g})"
        )
    return T


@nb.njit(cache=True)
def _log_rotation(
    r00: float,
    r01: float,
    r02: float,
    r10: float,
    r11: float,
    r12: float,
    r20: float,
    r21: float,
    r22: float,
) -> tuple[float, float, float]:
    """Rotation vector of a rotation matrix given by its entries (robust at 0 and near pi)."""
    c = 0.5 * (r00 + r11 + r22 - 1.0)
    c = min(1.0, max(-1.0, c))
    wx = 0.5 * (r21 - r12)
    wy = 0.5 * (r02 - r20)
    wz = 0.5 * (r10 - r01)
    s = math.sqrt(wx * wx + wy * wy + wz * wz)  # sin(theta)
    theta = math.atan2(s, c)
    if c > -0.99:
        # theta / sin(theta), with its series near 0 (relative error below 1e-16 for theta < 1e-4).
        k = 1.0 + theta * theta / 6.0 if theta < 1e-4 else theta / s
        return k * wx, k * wy, k * wz
    # Near pi the antisymmetric part vanishes: read the axis off the symmetric part,
    # (R + R^T) / 2 - c I = (1 - c) a a^T, from its largest diagonal entry.
    one_c = 1.0 - c
    b00 = r00 - c
    b11 = r11 - c
    b22 = r22 - c
    if b00 >= b11 and b00 >= b22:
        ax = math.sqrt(max(b00, 0.0) / one_c)
        ay = 0.5 * (r01 + r10) / (one_c * ax)
        az = 0.5 * (r02 + r20) / (one_c * ax)
    elif b11 >= b22:
        ay = math.sqrt(max(b11, 0.0) / one_c)
        ax = 0.5 * (r01 + r10) / (one_c * ay)
        az = 0.5 * (r12 + r21) / (one_c * ay)
    else:
        az = math.sqrt(max(b22, 0.0) / one_c)
        ax = 0.5 * (r02 + r20) / (one_c * az)
        ay = 0.5 * (r12 + r21) / (one_c * az)
    norm = math.sqrt(ax * ax + ay * ay + az * az)
    ax /= norm
    ay /= norm
    az /= norm
    if ax * wx + ay * wy + az * wz < 0.0:  # w = sin(theta) a fixes the sign of the axis
        ax, ay, az = -ax, -ay, -az
    return theta * ax, theta * ay, theta * az


# Codes of :func:`check_pose_code`.
POSE_OK = 0
POSE_NONFINITE = 1
POSE_BOTTOM_ROW = 2
POSE_NOT_ROTATION = 3


@nb.njit(cache=True)
def check_pose_code(T: FloatArray, tol: float) -> int:
    """The checks of :func:`validate_pose` on a (4, 4) float array, for compiled callers.

    Returns:
        :data:`POSE_OK`, or the first failure: :data:`POSE_NONFINITE`, :data:`POSE_BOTTOM_ROW`,
        :data:`POSE_NOT_ROTATION` (``max |R^T R - I| > tol`` or ``|det R - 1| > tol``).
    """
    for i in range(4):
        for j in range(4):
            if not math.isfinite(T[i, j]):
                return POSE_NONFINITE
    if abs(T[3, 0]) > tol or abs(T[3, 1]) > tol or abs(T[3, 2]) > tol or abs(T[3, 3] - 1.0) > tol:
        return POSE_BOTTOM_ROW
    for i in range(3):
        for j in range(3):
            dot = T[0, i] * T[0, j] + T[1, i] * T[1, j] + T[2, i] * T[2, j]
            if abs(dot - (1.0 if i == j else 0.0)) > tol:
                return POSE_NOT_ROTATION
    det = (
        T[0, 0] * (T[1, 1] * T[2, 2] - T[1, 2] * T[2, 1])
        - T[0, 1] * (T[1, 0] * T[2, 2] - T[1, 2] * T[2, 0])
        + T[0, 2] * (T[1, 0] * T[2, 1] - T[1, 1] * T[2, 0])
    )
    if abs(det - 1.0) > tol:
        return POSE_NOT_ROTATION
    return POSE_OK


@nb.njit(cache=True)
def pose_error_into(T_target: FloatArray, T: FloatArray, e: FloatArray) -> None:
    """``e = [p_target - p; log(R_target R^T)]`` for (4, 4) poses, into ``e`` (6,); for compiled callers."""
    for i in range(3):
        e[i] = T_target[i, 3] - T[i, 3]

    def dot(i: int, j: int) -> float:  # entry (i, j) of R_target R^T
        entry: float = T_target[i, 0] * T[j, 0] + T_target[i, 1] * T[j, 1] + T_target[i, 2] * T[j, 2]
        return entry

    x, y, z = _log_rotation(
        dot(0, 0), dot(0, 1), dot(0, 2), dot(1, 0), dot(1, 1), dot(1, 2), dot(2, 0), dot(2, 1), dot(2, 2)
    )
    e[3] = x
    e[4] = y
    e[5] = z


@nb.njit(cache=True)
def _so3_log_batch(R: FloatArray, out: FloatArray) -> None:
    for b in range(R.shape[0]):
        x, y, z = _log_rotation(
            R[b, 0, 0],
            R[b, 0, 1],
            R[b, 0, 2],
            R[b, 1, 0],
            R[b, 1, 1],
            R[b, 1, 2],
            R[b, 2, 0],
            R[b, 2, 1],
            R[b, 2, 2],
        )
        out[b, 0] = x
        out[b, 1] = y
        out[b, 2] = z


@nb.njit(cache=True)
def _pose_error_batch(T_target: FloatArray, T: FloatArray, out: FloatArray) -> None:
    for b in range(T.shape[0]):
        pose_error_into(T_target[b], T[b], out[b])


def so3_log(R: npt.ArrayLike) -> FloatArray:
    """Rotation vector (axis times angle, angle in [0, pi]) of rotation matrices of shape (..., 3, 3)."""
    Ra = np.ascontiguousarray(R, dtype=float)
    if Ra.shape[-2:] != (3, 3):
        raise InvalidInput(f"rotation matrices have shape (..., 3, 3), got {Ra.shape}")
    flat = Ra.reshape(-1, 3, 3)
    out = np.empty((flat.shape[0], 3))
    _so3_log_batch(flat, out)
    return out.reshape((*Ra.shape[:-2], 3))


def so3_exp(rotvec: npt.ArrayLike) -> FloatArray:
    """Rotation matrix of a rotation vector (Rodrigues' formula); inverse of :func:`so3_log`."""
    w = np.asarray(rotvec, dtype=float)
    if w.shape != (3,):
        raise InvalidInput(f"a rotation vector has shape (3,), got {w.shape}")
    theta = float(np.linalg.norm(w))
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    R: FloatArray
    if theta < 1e-8:
        R = np.eye(3) + K + 0.5 * K @ K
    else:
        R = np.eye(3) + math.sin(theta) / theta * K + (1 - math.cos(theta)) / theta**2 * K @ K
    return np.asarray(R, dtype=np.float64)


def se3_exp(twist: npt.ArrayLike) -> FloatArray:
    """The rigid motion (4, 4) of a twist ``[v; w]`` held for unit time: the exponential of se(3).

    ``T exp(xi)`` moves a pose by a twist given in its own frame (v the velocity of its origin in
    its axes, w its angular velocity); ``exp(xi) T`` by one given in the base frame (v the velocity
    of the point at the base origin).
    """
    xi = np.asarray(twist, dtype=float)
    if xi.shape != (6,):
        raise InvalidInput(f"a twist has shape (6,), got {xi.shape}")
    v, w = xi[:3], xi[3:]
    theta = float(np.linalg.norm(w))
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    K2 = K @ K
    if theta < 1e-4:  # series, exact to rounding at this size
        t2 = theta * theta
        a, b, c = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0
    else:
        a = math.sin(theta) / theta
        b = (1.0 - math.cos(theta)) / theta**2
        c = (theta - math.sin(theta)) / theta**3
    T = np.eye(4)
    T[:3, :3] += a * K + b * K2
    T[:3, 3] = (np.eye(3) + b * K + c * K2) @ v
    return T


def orthonormalized(T: npt.ArrayLike) -> FloatArray:
    """The pose ``T`` (4, 4) with its rotation block made orthonormal again (Gram-Schmidt on x, y).

    For poses built by many products, whose rounding would otherwise accumulate.
    """
    out = np.array(T, dtype=float)
    x = out[:3, 0] / np.linalg.norm(out[:3, 0])
    y = out[:3, 1] - (x @ out[:3, 1]) * x
    y /= np.linalg.norm(y)
    out[:3, 0], out[:3, 1] = x, y
    out[:3, 2] = np.array([x[1] * y[2] - x[2] * y[1], x[2] * y[0] - x[0] * y[2], x[0] * y[1] - x[1] * y[0]])
    out[3] = (0.0, 0.0, 0.0, 1.0)
    return out


def rotation_angle(R: npt.ArrayLike) -> FloatArray:
    """Angle [rad] of rotation matrices of shape (..., 3, 3)."""
    angle: FloatArray = np.linalg.norm(so3_log(R), axis=-1)
    return angle


def pose_error(T_target: npt.ArrayLike, T: npt.ArrayLike) -> FloatArray:
    """The 6-vector ``[p_target - p; log(R_target R^T)]`` in the base frame, for (..., 4, 4) poses.

    For a small error it is the twist that moves ``T`` onto ``T_target`` in unit time, in the same
    convention as the geometric Jacobian (linear velocity of the tip origin; angular velocity).
    """
    Ta = np.ascontiguousarray(T_target, dtype=float)
    Tb = np.ascontiguousarray(T, dtype=float)
    if Ta.shape[-2:] != (4, 4) or Tb.shape[-2:] != (4, 4):
        raise InvalidInput(f"poses have shape (..., 4, 4), got {Ta.shape} and {Tb.shape}")
    Ta, Tb = np.broadcast_arrays(Ta, Tb)
    shape = Ta.shape[:-2]
    fa = np.ascontiguousarray(Ta.reshape(-1, 4, 4))
    fb = np.ascontiguousarray(Tb.reshape(-1, 4, 4))
    out = np.empty((fa.shape[0], 6))
    _pose_error_batch(fa, fb, out)
    return out.reshape((*shape, 6))
