"""Keep the compiled-kernel caches consistent with the sources.

numba keys a cached kernel on its own source file only. A kernel that inlines a function of another
module (the controller step inlines the chain walk of :mod:`robustik.model.kinematics`, the IK inner
loop too) would keep running the old code after only that other module changed, as happens in a
working tree after an edit or a ``git pull``. So the package's caches are dropped together whenever
any module with compiled kernels changes: a stamp (a hash of those modules' sources) is kept beside
them and checked once per process, before anything is compiled.

An installed copy replaces all its files at once, which numba notices by itself; a read-only install
or a cache moved elsewhere (``NUMBA_CACHE_DIR``) is left alone.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent
STAMP_NAME = "kernel-sources.sha1"


def sources_digest(package: Path) -> str:
    """A hash of the package's modules that define compiled kernels (path and content)."""
    digest = hashlib.sha1()
    for path in sorted(package.rglob("*.py")):
        data = path.read_bytes()
        if b"njit" in data:
            digest.update(path.relative_to(package).as_posix().encode())
            digest.update(b"\0")
            digest.update(data)
    return digest.hexdigest()


def refresh(package: Path = _PACKAGE) -> bool:
    """Drop the package's cached kernels if their sources changed since the stamp; whether it did."""
    stamp = package / "__pycache__" / STAMP_NAME
    try:
        current = sources_digest(package)
        if stamp.is_file() and stamp.read_text() == current:
            return False
        for pattern in ("*.nbi", "*.nbc"):
            for cached in package.rglob(pattern):
                cached.unlink(missing_ok=True)
        stamp.parent.mkdir(exist_ok=True)
        stamp.write_text(current)
    except OSError:  # read-only: an install, whose files change only all together
        return False
    return True
