"""The Robotics Toolbox for Python's C++ ``ETS.ik_LM`` as a peer of the IK benchmark.

Its defaults (Chan's damping ``k = 1``, ``ilimit = 30`` iterations per search, ``slimit = 100``
searches with random restarts, ``joint_limits = True``) except ``tol`` on its residual
E = ½ eᵀe: ``5e-11`` for the benchmark's 1e-5, the largest value that implies |e_p| and |e_r| <= 1e-5.
"""

from __future__ import annotations

import warnings

import numpy as np

from peers.ik_base import BenchRobot, FloatArray, Peer, not_installed

_RTB_TOL = 5e-11  # E = 0.5 (|e_p|^2 + |e_r|^2) <= 5e-11 implies |e_p|, |e_r| <= 1e-5


def peer(br: BenchRobot, budget: float, tol: float) -> Peer:
    try:
        import roboticstoolbox as rtb
    except ImportError as exc:
        raise not_installed(f"{exc.name}, from roboticstoolbox-python") from None
    if br.package_root is not None:
        from xacrodoc import packages

        packages.update_package_cache({"example-robot-data": str(br.package_root)})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = rtb.Robot.URDF(str(br.urdf))
    ets = model.ets(start=br.base, end=br.tip)
    e_tol = _RTB_TOL * (tol / 1e-5) ** 2

    def solve(T: FloatArray, q0: FloatArray) -> FloatArray:
        return np.asarray(ets.ik_LM(T, q0=q0, tol=e_tol).q, dtype=float)

    return Peer(
        "rtb",
        rtb.__version__,
        "ETS.ik_LM (C++): method='chan', k=1.0, ilimit=30, slimit=100, joint_limits=True, "
        f"tol={e_tol:.3g} (on E)",
        solve,
        lambda q: np.asarray(ets.fkine(q).A),
    )
