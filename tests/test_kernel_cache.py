"""The compiled-kernel cache: outside the package, named by the kernel sources, safe for many processes."""

from __future__ import annotations

import importlib
import json
import os
import shutil
import stat
import subprocess
import sys
import time
from pathlib import Path

import numba

import robustik
from robustik import _kernel_cache, spatial

PACKAGE = Path(robustik.__file__).parent


def _fake_package(root: Path) -> Path:
    pkg = root / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "a.py").write_text("@nb.njit\ndef f(): pass\n")
    (pkg / "sub" / "b.py").write_text("@nb.njit(cache=True)\ndef g(): pass\n")
    (pkg / "plain.py").write_text("x = 1\n")
    return pkg


def test_the_directory_follows_the_kernel_sources(tmp_path):
    pkg = _fake_package(tmp_path)
    root = tmp_path / "cache"
    first = _kernel_cache.kernel_directory(pkg, root)
    assert first is not None and first.parent == root / "kernels"
    assert (first / "last-used").is_file()
    assert _kernel_cache.kernel_directory(pkg, root) == first
    (pkg / "plain.py").write_text("x = 2\n")  # a module without kernels: the same directory
    assert _kernel_cache.kernel_directory(pkg, root) == first
    (pkg / "sub" / "b.py").write_text("@nb.njit(cache=True)\ndef g(): return 1\n")  # a kernel module
    second = _kernel_cache.kernel_directory(pkg, root)
    assert second is not None and second != first and second.parent == first.parent
    assert first.is_dir()  # nothing is deleted at import: another process may be loading from it


def test_numba_settings_that_change_the_code_change_the_directory(tmp_path, monkeypatch):
    # numba's own key ignores NUMBA_BOUNDSCHECK: without this, a checked run would load unchecked kernels.
    pkg = _fake_package(tmp_path)
    plain = _kernel_cache.kernel_directory(pkg, tmp_path)
    monkeypatch.setattr(numba.config, "BOUNDSCHECK", 1)
    checked = _kernel_cache.kernel_directory(pkg, tmp_path)
    assert checked != plain
    monkeypatch.setattr(numba.config, "BOUNDSCHECK", 0)
    assert _kernel_cache.kernel_directory(pkg, tmp_path) not in (plain, checked)


def test_cache_root_order(tmp_path, monkeypatch):
    monkeypatch.setenv("ROBUSTIK_CACHE_DIR", str(tmp_path / "own"))
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "numba"))
    assert _kernel_cache.cache_root() == tmp_path / "own"
    monkeypatch.delenv("ROBUSTIK_CACHE_DIR")
    assert _kernel_cache.cache_root() == tmp_path / "numba" / "robustik"
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.setenv("LOCALAPPDATA", str(tmp_path / "local"))
    for platform, want in (
        ("linux", tmp_path / "xdg" / "robustik"),
        ("win32", tmp_path / "local" / "robustik" / "Cache"),
        ("darwin", tmp_path / "home" / "Library" / "Caches" / "robustik"),
    ):
        monkeypatch.setattr(sys, "platform", platform)
        assert _kernel_cache.cache_root() == want
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert _kernel_cache.cache_root() == tmp_path / "home" / ".cache" / "robustik"


def test_a_root_that_cannot_be_written_falls_back_to_the_temporary_directory(tmp_path, monkeypatch):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setattr(_kernel_cache.tempfile, "gettempdir", lambda: str(tmp_path / "tmp"))
    path = _kernel_cache.kernel_directory(_fake_package(tmp_path), blocker / "cache")
    assert path is not None and path.is_relative_to(tmp_path / "tmp")
    assert path.parent.name == "kernels" and path.parent.parent.name.startswith("robustik-cache-")


def test_prune_keeps_the_recent_directories(tmp_path):
    kernels = tmp_path / "kernels"
    now = 1e9
    idle = {  # name: idle time [s]
        "current": 0.0,
        **{f"recent{i}": 60.0 * i for i in range(1, 10)},  # all within the grace time
        **{f"hour{i}": 2 * 3600.0 + i for i in range(3)},  # past the grace time
        "week": _kernel_cache.MAX_IDLE_S + 1,
    }
    for name, age in idle.items():
        (kernels / name).mkdir(parents=True)
        marker = kernels / name / "last-used"
        marker.touch()
        os.utime(marker, (now - age, now - age))
    removed = _kernel_cache.prune(kernels / "current", now=now)
    # Within the grace time all stay; past it only the KEEP most recent (current included) stay,
    # and beyond MAX_IDLE_S none does.
    assert sorted(p.name for p in removed) == ["hour0", "hour1", "hour2", "week"]
    left = sorted(p.name for p in kernels.iterdir())
    assert left == sorted(["current", *(f"recent{i}" for i in range(1, 10))])
    assert _kernel_cache.prune(kernels / "missing" / "current", now=now) == []


def test_every_kernel_of_the_package_is_cached_in_its_directory():
    # numba picks the folder when a kernel is defined: a module with kernels imported only later
    # (outside robustik/__init__.py's block) would cache elsewhere, and this test would name it.
    assert _kernel_cache.directory is not None
    count = 0
    for path in sorted(PACKAGE.rglob("*.py")):
        if b"njit" not in path.read_bytes() or path.name == "_kernel_cache.py":
            continue
        name = ".".join(("robustik", *path.relative_to(PACKAGE).with_suffix("").parts))
        module = importlib.import_module(name.removesuffix(".__init__"))
        for attr, value in vars(module).items():
            if isinstance(value, numba.core.dispatcher.Dispatcher) and value.__module__ == module.__name__:
                cache_path = Path(value.stats.cache_path)
                assert cache_path.is_relative_to(_kernel_cache.directory), (name, attr, cache_path)
                count += 1
    assert count > 50
    # numba's own setting is left as it was, for other packages' kernels.
    assert numba.config.CACHE_DIR == os.environ.get("NUMBA_CACHE_DIR", "")


_WORKER = """
import json, sys, time
from pathlib import Path
go = Path(sys.argv[1])
while not go.exists():
    time.sleep(0.001)
import numpy as np
import robustik
from robustik import _kernel_cache, spatial
e = spatial.pose_error(spatial.transl(0.1, 0.2, 0.3) @ spatial.rotx(2.0), spatial.rotz(0.5))
w = spatial.so3_log(spatial.roty(3.0)[:3, :3])
stats = [v.stats for v in vars(spatial).values() if isinstance(v, type(spatial.pose_error_into))]
print(json.dumps({
    "directory": str(_kernel_cache.directory),
    "e": e.tobytes().hex(), "w": w.tobytes().hex(),
    "hits": sum(sum(s.cache_hits.values()) for s in stats),
    "misses": sum(sum(s.cache_misses.values()) for s in stats),
    "package": robustik.__file__,
}))
"""


def test_eight_processes_import_together_on_an_empty_cache(tmp_path):
    # A copy of the package, made read-only, and an empty cache: 8 processes start at the same
    # moment, import the package and compile two kernels (small ones: the test is of the cache, not
    # of the compiler), then a ninth loads them from the cache.
    site = tmp_path / "site"
    shutil.copytree(PACKAGE, site / "robustik", ignore=shutil.ignore_patterns("__pycache__"))
    for path in (site / "robustik").rglob("*"):
        path.chmod(path.stat().st_mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))
    before = sorted(p.relative_to(site) for p in site.rglob("*"))
    env = {
        **os.environ,
        "PYTHONPATH": str(site),
        "PYTHONDONTWRITEBYTECODE": "1",
        "ROBUSTIK_CACHE_DIR": str(tmp_path / "cache"),
    }
    go = tmp_path / "go"

    def start() -> subprocess.Popen[str]:
        return subprocess.Popen(
            [sys.executable, "-c", _WORKER, str(go)],
            env=env,
            cwd=tmp_path,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )

    try:
        workers = [start() for _ in range(8)]
        time.sleep(0.5)  # every interpreter is up and polling
        go.touch()
        outs = [w.communicate(timeout=600) for w in workers]
        for w, (_, err) in zip(workers, outs, strict=True):
            assert w.returncode == 0, err
        results = [json.loads(out) for out, _ in outs]
        last = start()
        out, err = last.communicate(timeout=300)
        assert last.returncode == 0, err
        ninth = json.loads(out)
    finally:
        for path in site.rglob("*"):
            path.chmod(path.stat().st_mode | stat.S_IWUSR)
    assert {r["package"] for r in results} == {str(site / "robustik" / "__init__.py")}
    directory = Path(results[0]["directory"])
    assert directory.is_relative_to(tmp_path / "cache")
    assert {r["directory"] for r in [*results, ninth]} == {str(directory)}
    # The same answers everywhere, and those of this process (the same kernels compiled here).
    e = spatial.pose_error(spatial.transl(0.1, 0.2, 0.3) @ spatial.rotx(2.0), spatial.rotz(0.5))
    w = spatial.so3_log(spatial.roty(3.0)[:3, :3])
    for r in [*results, ninth]:
        assert (r["e"], r["w"]) == (e.tobytes().hex(), w.tobytes().hex())
    # The ninth compiled nothing: the cache the eight wrote together is whole and loads.
    assert ninth["misses"] == 0 and ninth["hits"] >= 2
    assert list(directory.rglob("*.nbi")) and list(directory.rglob("*.nbc"))
    assert not list(directory.rglob("*.tmp.*"))  # no half-written file left behind
    # Nothing was written inside the package (a read-only install works).
    assert sorted(p.relative_to(site) for p in site.rglob("*")) == before
