"""The compiled-kernel caches are dropped together when a module with kernels changes."""

from __future__ import annotations

from pathlib import Path

from robustik import _kernel_cache


def _fake_cache(pkg: Path) -> list[Path]:
    files = [pkg / "__pycache__" / "a.kernel-1.py311.nbi", pkg / "sub" / "__pycache__" / "b.k-2.py311.1.nbc"]
    for f in files:
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_bytes(b"cached")
    return files


def test_caches_follow_the_kernel_sources(tmp_path):
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "a.py").write_text("@nb.njit\ndef f(): pass\n")
    (pkg / "sub" / "b.py").write_text("@nb.njit(cache=True)\ndef g(): pass\n")
    (pkg / "plain.py").write_text("x = 1\n")
    files = _fake_cache(pkg)
    assert _kernel_cache.refresh(pkg)  # no stamp yet: dropped, stamp written
    assert not any(f.exists() for f in files)
    assert (pkg / "__pycache__" / _kernel_cache.STAMP_NAME).read_text() == _kernel_cache.sources_digest(pkg)
    files = _fake_cache(pkg)
    assert not _kernel_cache.refresh(pkg)  # nothing changed: kept
    assert all(f.exists() for f in files)
    (pkg / "plain.py").write_text("x = 2\n")  # a module without kernels: kept
    assert not _kernel_cache.refresh(pkg) and all(f.exists() for f in files)
    (pkg / "sub" / "b.py").write_text("@nb.njit(cache=True)\ndef g(): return 1\n")  # a kernel module
    assert _kernel_cache.refresh(pkg)
    assert not any(f.exists() for f in files)


def test_the_package_stamp_matches_its_sources():
    # Importing robustik refreshed the real package: its stamp is current.
    package = Path(_kernel_cache.__file__).parent
    stamp = package / "__pycache__" / _kernel_cache.STAMP_NAME
    assert stamp.read_text() == _kernel_cache.sources_digest(package)
