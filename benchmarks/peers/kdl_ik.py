"""KDL (PyKDL) as a peer of the IK benchmark: reported, not run.

Its PyPI package (pykdl 1.4.0) does not build, so it is reported as not installable; an importable
PyKDL has no tested adapter here and is reported as skipped.
"""

from __future__ import annotations

from peers.ik_base import BenchRobot, Peer, Unavailable


def peer(br: BenchRobot, budget: float, tol: float) -> Peer:
    try:
        import PyKDL  # noqa: F401
    except ImportError:
        raise Unavailable(
            "PyKDL is not installable from PyPI (the pykdl 1.4.0 sdist fails to build); skipped"
        ) from None
    raise Unavailable("PyKDL imports, but this benchmark has no tested adapter for it; skipped")
