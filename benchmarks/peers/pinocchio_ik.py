"""Pinocchio's CLIK loop, as in its documentation, as a peer of the IK benchmark.

A damped pseudoinverse with ``damp = 1e-12``, ``DT = 0.1``, ``IT_MAX = 1000``, Jlog6 and
``pin.integrate`` on the tip frame, stopping at ``||log6|| < tol`` or the budget; no joint limits and
no restarts, as in the docs.
"""

from __future__ import annotations

import time

import numpy as np

from peers.ik_base import BenchRobot, FloatArray, Peer, Unavailable, not_installed


def peer(br: BenchRobot, budget: float, tol: float) -> Peer:
    try:
        import pinocchio as pin
    except ImportError:
        raise not_installed("pinocchio, from pin") from None
    full = pin.buildModelFromUrdf(str(br.urdf))
    names = br.robot.joint_names
    lock = [full.getJointId(n) for n in list(full.names)[1:] if n not in names]
    model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
    if model.nq != br.robot.n:
        raise Unavailable(f"the reduced model has nq = {model.nq} (continuous joints?), not {br.robot.n}")
    data = model.createData()
    fid = model.getFrameId(br.tip)
    idx = [model.idx_qs[model.getJointId(j)] for j in names]
    eps, it_max, dt, damp = tol, 1000, 1e-1, 1e-12

    def solve(T: FloatArray, q0: FloatArray) -> FloatArray:
        t0 = time.perf_counter()
        oMdes = pin.SE3(np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]))
        q = np.zeros(model.nq)
        q[idx] = q0
        for _ in range(it_max):
            pin.framesForwardKinematics(model, data, q)
            iMd = data.oMf[fid].actInv(oMdes)
            err = pin.log(iMd).vector
            if np.linalg.norm(err) < eps or time.perf_counter() - t0 > budget:
                break
            J = pin.computeFrameJacobian(model, data, q, fid)  # in the frame (LOCAL)
            J = -np.dot(pin.Jlog6(iMd.inverse()), J)
            v = -J.T.dot(np.linalg.solve(J.dot(J.T) + damp * np.eye(6), err))
            q = pin.integrate(model, q, v * dt)
        return np.asarray(q[idx])

    def fk(qr: FloatArray) -> FloatArray:
        q = np.zeros(model.nq)
        q[idx] = qr
        pin.framesForwardKinematics(model, data, q)
        return np.asarray(data.oMf[fid].homogeneous)

    return Peer(
        "pinocchio",
        pin.__version__,
        f"CLIK of the docs: damp={damp:g}, DT={dt:g}, IT_MAX={it_max}, "
        f"stop at ||log6|| < {eps:g} or the budget",
        solve,
        fk,
    )
