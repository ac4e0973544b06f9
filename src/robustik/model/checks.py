"""Numerical checks of a model: the Jacobian against central finite differences of FK."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from robustik.model.robot import Robot
from robustik.spatial import FloatArray, so3_log

__all__ = ["finite_difference_jacobian"]


def finite_difference_jacobian(robot: Robot, q: npt.ArrayLike, h: float = 1e-6) -> FloatArray:
    """Central differences of forward kinematics, independent of :meth:`Robot.jacobian`.

    Position rows: ``(p(q + h e_i) - p(q - h e_i)) / 2h``; orientation rows:
    ``log(R(q + h e_i) R(q - h e_i)^T) / 2h``, the base-frame angular velocity. The error is
    O(h^2) from truncation plus O(eps / h) from rounding: about 1e-10 for h = 1e-6 on arms of a
    metre.

    Args:
        robot: The model.
        q: (n,) configuration.
        h: Step [rad or m].

    Returns:
        (6, n) Jacobian estimate.
    """
    qa = np.asarray(q, dtype=float)
    steps = h * np.eye(robot.n)
    # One configuration at a time: 2n single calls cost microseconds, and a first start compiles only
    # the single-configuration kernel, not the batched one as well.
    Tp = np.stack([robot.fk(qa + step) for step in steps])  # (n, 4, 4)
    Tm = np.stack([robot.fk(qa - step) for step in steps])
    J = np.empty((6, robot.n))
    J[:3] = ((Tp[:, :3, 3] - Tm[:, :3, 3]) / (2 * h)).T
    J[3:] = (so3_log(Tp[:, :3, :3] @ np.swapaxes(Tm[:, :3, :3], 1, 2)) / (2 * h)).T
    return J
