"""TRAC-IK (``pytracik``, imported as ``trac_ik``) as a peer of the IK benchmark."""

from __future__ import annotations

import math
import warnings

import numpy as np

from peers.ik_base import BenchRobot, FloatArray, Peer, Unavailable, not_installed


def peer(br: BenchRobot, budget: float, tol: float) -> Peer:
    """TRAC-IK's ``Speed`` solver with the budget as its timeout.

    Its epsilon bounds each component of the pose error (KDL's ``Equal``), so ``tol / sqrt(3)`` implies
    ``|e_p|, |e_r| <= tol``. The joint limits it reads are checked against the URDF's: the pytracik
    wheel reads the soft limits of a ``<safety_controller>`` as 0 and clamps every range with them
    (the Panda's become [0, 0], joint 4's [0, -0.07]: nothing is solved, and the answers lie outside
    the limits), so the URDF's hard limits are set again through its ``joint_limits``.
    """
    try:
        import trac_ik
    except ImportError:
        raise not_installed("trac_ik, from pytracik") from None
    robot = br.robot
    epsilon = tol / math.sqrt(3.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        solver = trac_ik.TracIK(
            br.base, br.tip, str(br.urdf), timeout=budget, epsilon=epsilon, solver_type="Speed"
        )
    if solver.dof != robot.n:
        raise Unavailable(f"its chain has {solver.dof} joints, not {robot.n}")
    lower, upper = solver.joint_limits
    limits = "the URDF's limits as read"
    # A float32 copy of the limits differs by ~1e-7; a limit read as 0 by far more.
    if np.max(np.abs(lower - robot.lower)) > 1e-6 or np.max(np.abs(upper - robot.upper)) > 1e-6:
        solver.joint_limits = (list(robot.lower), list(robot.upper))
        read = f"{np.round(lower, 4).tolist()} .. {np.round(upper, 4).tolist()}"
        limits = f"limits read as {read}, set to the URDF's"
        lower, upper = solver.joint_limits
        if np.max(np.abs(lower - robot.lower)) > 1e-6 or np.max(np.abs(upper - robot.upper)) > 1e-6:
            raise Unavailable("its joint limits cannot be set to the URDF's")
    nan = np.full(robot.n, np.nan)

    def solve(T: FloatArray, q0: FloatArray) -> FloatArray:
        q = solver.ik(np.ascontiguousarray(T[:3, 3]), np.ascontiguousarray(T[:3, :3]), q0)
        return nan if q is None else np.asarray(q, dtype=float)

    def fk(q: FloatArray) -> FloatArray:
        p, R = solver.fk(np.asarray(q, dtype=float))
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, p
        return T

    return Peer(
        "tracik",
        str(getattr(trac_ik, "__version__", "?")),
        f"TracIK(solver_type='Speed', timeout=budget, epsilon={epsilon:.3g} per component); {limits}",
        solve,
        fk,
    )
