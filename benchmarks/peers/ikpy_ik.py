"""ikpy as a peer of the IK benchmark.

``Chain.inverse_kinematics_frame(orientation_mode="all")`` with its default optimiser (SciPy least
squares with bounds); it cannot be stopped at a time budget. It is slow (tens of ms per solve), so
the benchmark gives it the first ``--slow-targets`` targets of the same set.
"""

from __future__ import annotations

import warnings

import numpy as np

from peers.ik_base import BenchRobot, FloatArray, Peer, chain_elements, not_installed


def peer(br: BenchRobot, budget: float, tol: float) -> Peer:
    try:
        import ikpy
        from ikpy.chain import Chain
    except ImportError:
        raise not_installed("ikpy") from None
    elements = chain_elements(br.urdf, br.base, br.tip)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        probe = Chain.from_urdf_file(
            str(br.urdf), base_elements=elements, symbolic=False, jax_precompile=False
        )
        names = [link.name for link in probe.links]
        mask = [n in br.robot.joint_names for n in names]
        chain = Chain.from_urdf_file(
            str(br.urdf), base_elements=elements, active_links_mask=mask, symbolic=False, jax_precompile=False
        )
    active = [names.index(j) for j in br.robot.joint_names]

    def solve(T: FloatArray, q0: FloatArray) -> FloatArray:
        init = np.zeros(len(names))
        init[active] = q0
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sol = chain.inverse_kinematics_frame(T, initial_position=init, orientation_mode="all")
        return np.asarray(sol)[active]

    def fk(q: FloatArray) -> FloatArray:
        full = np.zeros(len(names))
        full[active] = q
        return np.asarray(chain.forward_kinematics(full))

    return Peer(
        "ikpy",
        ikpy.__version__,
        "inverse_kinematics_frame(orientation_mode='all'), default optimiser (scipy least_squares, bounds)",
        solve,
        fk,
        slow=True,
    )
