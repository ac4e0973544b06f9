"""Fuzz target: the targets file of ``robustik solve --targets`` (``commands.solve.read_targets``).

The first byte picks the format (even: ``.csv``, odd: ``.npy``); the rest is the file. Promise: a
typed project error (:class:`~robustik.errors.RobustikError`), or an (N, 4, 4) array of finite rigid
transforms, N >= 1.
"""

from __future__ import annotations

import atexit
import shutil
import sys
import tempfile
from pathlib import Path

import common

with common.instrumented(__name__ == "__main__"):
    import numpy as np

    from robustik import RobustikError
    from robustik.commands.solve import read_targets
    from robustik.spatial import validate_pose

_DIR = Path(tempfile.mkdtemp(prefix="robustik-fuzz-"))
atexit.register(shutil.rmtree, _DIR, ignore_errors=True)


def check(data: bytes) -> None:
    """Read ``data`` as a targets file and check the result."""
    path = _DIR / ("targets.npy" if data[:1] and data[0] & 1 else "targets.csv")
    path.write_bytes(data[1:])
    try:
        targets = read_targets(path)
    except RobustikError:
        return
    assert isinstance(targets, np.ndarray) and targets.dtype == np.float64, targets
    assert targets.ndim == 3 and targets.shape[0] >= 1 and targets.shape[1:] == (4, 4), targets.shape
    for T in targets:
        validate_pose(T)  # a finite rigid transform, or InvalidInput (not a valid result)


if __name__ == "__main__":
    common.fuzz(check)
    sys.exit(0)
