r"""Where the compiled kernels are cached, and why a cached kernel never runs old code.

numba keys a cached kernel on its own source file and bytecode only. A kernel that inlines a
function of another module (the controller step and the IK inline the chain walk of
:mod:`robustik.model.kinematics`) would keep running the old code after only that other module
changed, and numba's key ignores the settings that change the generated code
(``NUMBA_BOUNDSCHECK``, ``NUMBA_OPT``, ``NUMBA_DEBUGINFO``). So the package keeps its kernels in a
directory of their own, named by a hash of every module that defines kernels and of those settings::

    <cache root>/kernels/<digest>/      (numba adds a folder per source folder inside)

The cache root is the first of:

1. ``ROBUSTIK_CACHE_DIR``, if set;
2. ``NUMBA_CACHE_DIR/robustik``, if numba's own setting is set;
3. the platform's user cache folder: ``%LOCALAPPDATA%\robustik\Cache`` (Windows),
   ``~/Library/Caches/robustik`` (macOS), ``$XDG_CACHE_HOME/robustik`` or ``~/.cache/robustik``;
4. ``<temporary directory>/robustik-cache-<user>``, if the chosen root cannot be written.

Consequences:

* Nothing is written inside the installed package, so a read-only site-packages works.
* A changed kernel module (an edit, a pull, another version) gets a new directory. Nothing is
  deleted at import, so processes that import the package together (Dask workers) never remove
  files that another one is loading; numba itself writes each cache file under a temporary name
  and renames it into place.
* Old directories are removed at import when unused for :data:`MAX_IDLE_S`, or when unused for
  :data:`GRACE_S` and not among the :data:`KEEP` most recently used.

The setting applies to the kernels of this package only: numba picks a kernel's cache folder when
the kernel is defined, and :func:`caching` sets numba's ``CACHE_DIR`` only while the package's
modules are imported (``robustik/__init__.py``), then restores it.
"""

from __future__ import annotations

import contextlib
import getpass
import hashlib
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numba

__all__ = ["ENV", "GRACE_S", "KEEP", "MAX_IDLE_S", "cache_root", "caching", "kernel_directory", "prune"]

_PACKAGE = Path(__file__).resolve().parent
ENV = "ROBUSTIK_CACHE_DIR"
KEEP = 8
"""The most recently used kernel directories that outlive :data:`GRACE_S` of idleness."""
GRACE_S = 3600.0
"""A directory used within this time is never removed [s]."""
MAX_IDLE_S = 7 * 86400.0
"""A directory unused for this long is removed [s]."""
_USED = "last-used"  # a file in each kernel directory, touched at each import

directory: Path | None = None
"""The kernel directory of this process (set when the package is imported)."""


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


def _settings() -> bytes:
    """The numba settings that change the generated code but not numba's cache key."""
    cfg: Any = numba.config  # its settings are set from the environment at import: untyped
    return repr((cfg.BOUNDSCHECK, cfg.OPT, cfg.DEBUGINFO_DEFAULT)).encode()


def cache_root() -> Path:
    """The cache root (see the module docstring), before any check that it can be written."""
    own = os.environ.get(ENV)
    if own:
        return Path(own)
    numba_dir = os.environ.get("NUMBA_CACHE_DIR")
    if numba_dir:
        return Path(numba_dir) / "robustik"
    if sys.platform == "win32":
        base = os.environ.get("LOCALAPPDATA") or str(Path.home() / "AppData" / "Local")
        return Path(base) / "robustik" / "Cache"
    if sys.platform == "darwin":
        return Path.home() / "Library" / "Caches" / "robustik"
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "robustik"


def _fallback_root() -> Path:
    try:
        user = getpass.getuser()
    except (OSError, KeyError, ImportError):  # no user name in the environment or the passwd database
        user = "user"
    return Path(tempfile.gettempdir()) / f"robustik-cache-{user}"


def _usable(path: Path) -> bool:
    """Create ``path`` and mark it used now; whether that worked (it can then be written)."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        (path / _USED).touch()
    except OSError:
        return False
    return True


def kernel_directory(package: Path = _PACKAGE, root: Path | None = None) -> Path | None:
    """The kernel directory for ``package``'s current sources and numba settings, created.

    Args:
        package: The package whose kernel modules are hashed.
        root: The cache root; default :func:`cache_root`, then the fallback in the temporary
            directory if that cannot be written.

    Returns:
        The directory, or ``None`` if none can be written (numba then applies its own rules).
    """
    digest = hashlib.sha1(sources_digest(package).encode() + _settings()).hexdigest()[:16]
    for base in (cache_root() if root is None else root, _fallback_root()):
        path = base / "kernels" / digest
        if _usable(path):
            return path
    return None


def prune(current: Path, now: float | None = None) -> list[Path]:
    """Remove the kernel directories beside ``current`` that are no longer used (see the module).

    Args:
        current: This process's kernel directory; never removed.
        now: The time [s since the epoch]; default the clock.

    Returns:
        The directories removed (errors, e.g. a file held open on Windows, leave one in place).
    """
    now = time.time() if now is None else now
    used: list[tuple[float, Path]] = []
    try:
        for path in current.parent.iterdir():
            if path != current and path.is_dir():
                marker = path / _USED
                used.append(((marker if marker.exists() else path).stat().st_mtime, path))
    except OSError:
        return []
    used.sort(reverse=True)
    removed = []
    for rank, (mtime, path) in enumerate(used, start=1):  # rank 0 is the current directory
        idle = now - mtime
        if idle > MAX_IDLE_S or (idle > GRACE_S and rank >= KEEP):
            shutil.rmtree(path, ignore_errors=True)
            removed.append(path)
    return removed


@contextlib.contextmanager
def caching(path: Path | None = None) -> Iterator[Path | None]:
    """Cache the kernels defined inside the block in ``path`` (default :func:`kernel_directory`).

    Also prunes the old kernel directories, and sets the module's :data:`directory`.

    Yields:
        The kernel directory, or ``None`` where none can be written (numba's defaults then apply).
    """
    global directory
    path = kernel_directory() if path is None else path
    directory = path
    if path is None:
        yield None
        return
    prune(path)
    cfg: Any = numba.config
    previous = cfg.CACHE_DIR
    cfg.CACHE_DIR = str(path)
    try:
        yield path
    finally:
        cfg.CACHE_DIR = previous
