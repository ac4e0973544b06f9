"""Build the sdist and the wheel, install the wheel into a fresh venv outside the tree, run the CLI from it.

Steps: ``python -m build`` (sdist and wheel) into a temporary folder, ``twine check``, a new virtual
environment there with the wheel and its ``viz`` extra, then ``robustik --version``, ``info``,
``solve`` and ``demo --quick`` from an empty working folder, each timed (the first with an empty
kernel cache: cold; ``info`` again: warm). Run as root, the commands run as ``nobody`` (``setpriv``),
for whom the installed package is read-only, with a home folder of their own: the compiled kernels
must then be cached in a user-writable place, and the check fails if any cache file lands inside the
installed package. Prints the times; exit code 0 when every check passes.

Run: ``python tools/check_wheel.py [--keep]`` (``make wheel``); a few minutes, most of it the cold
compilation of the demo's kernels.
"""

from __future__ import annotations

import argparse
import glob
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_startup import SOLVE  # noqa: E402


def _run(cmd: list[str], **kw: object) -> subprocess.CompletedProcess[str]:
    print("+", " ".join(cmd), flush=True)
    return subprocess.run(cmd, check=True, text=True, **kw)  # type: ignore[call-overload, no-any-return]


def _version() -> str:
    for line in (ROOT / "src" / "robustik" / "__init__.py").read_text().splitlines():
        if line.startswith("__version__"):
            return line.split("=", 1)[1].strip().strip('"')
    raise SystemExit("no __version__ in src/robustik/__init__.py")


def main(argv: list[str] | None = None) -> int:
    """Run the checks; the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--keep", action="store_true", help="keep the temporary folder")
    args = parser.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="robustik-wheel-"))
    os.chmod(tmp, 0o755)
    try:
        dist = tmp / "dist"
        _run([sys.executable, "-m", "build", "--sdist", "--wheel", "--outdir", str(dist), str(ROOT)])
        wheels = glob.glob(str(dist / "*.whl"))
        sdists = glob.glob(str(dist / "*.tar.gz"))
        version = _version()
        if len(wheels) != 1 or len(sdists) != 1 or f"robustik-{version}-" not in wheels[0]:
            raise SystemExit(f"expected one wheel and one sdist of version {version}, got {wheels + sdists}")
        _run([sys.executable, "-m", "twine", "check", "--strict", *wheels, *sdists])
        venv = tmp / "venv"
        _run([sys.executable, "-m", "venv", str(venv)])
        python = venv / "bin" / "python"
        _run([str(python), "-m", "pip", "install", "--quiet", f"{wheels[0]}[viz]"])
        where = "import robustik, pathlib; print(pathlib.Path(robustik.__file__).parent)"
        site = Path(_run([str(python), "-c", where], capture_output=True, cwd=tmp).stdout.strip())
        if ROOT in site.parents:
            raise SystemExit(f"robustik imported from the source tree ({site}), not from the wheel")

        home, work = tmp / "home", tmp / "work"
        home.mkdir()
        work.mkdir()
        env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "ROBUSTIK_", "XDG_"))}
        env.update(HOME=str(home), MPLBACKEND="Agg")
        env.pop("PYTHONPATH", None)
        prefix: list[str] = []
        if os.geteuid() == 0 and shutil.which("setpriv"):
            for path in (home, work):
                shutil.chown(path, "nobody", "nogroup")
            prefix = ["setpriv", "--reuid=nobody", "--regid=nogroup", "--clear-groups"]
        robustik = [*prefix, str(venv / "bin" / "robustik")]
        commands = {
            "robustik --version": ["--version"],
            "robustik info puma560 (cold)": ["info", "puma560"],
            "robustik solve --robot panda (cold)": SOLVE,
            "robustik demo --quick (cold)": ["demo", "--quick", "--out", str(work / "out")],
            "robustik info puma560 (warm)": ["info", "puma560"],
        }
        times: dict[str, float] = {}
        for label, cli in commands.items():
            t0 = time.perf_counter()
            out = _run([*robustik, *cli], cwd=work, env=env, capture_output=True)
            times[label] = time.perf_counter() - t0
            if label == "robustik --version" and version not in out.stdout:
                raise SystemExit(f"robustik --version says {out.stdout!r}, not {version}")
        if not (work / "out" / "report.html").is_file():
            raise SystemExit("demo --quick wrote no report.html")
        inside = [p for pattern in ("*.nbi", "*.nbc") for p in site.rglob(pattern)]
        if inside:
            raise SystemExit(f"compiled kernels cached inside the installed package: {inside[:3]}")
        cached = [p for pattern in ("*.nbi", "*.nbc") for p in home.rglob(pattern)]
        if not cached:
            raise SystemExit(f"no compiled kernel was cached under the user's home ({home})")
        print(f"wheel {Path(wheels[0]).name} and sdist {Path(sdists[0]).name}: twine check passed")
        print(f"installed in {site}; {len(cached)} cache files under the user's home, none in the package")
        for label, seconds in times.items():
            print(f"  {label:40} {seconds:7.1f} s")
        return 0
    finally:
        if args.keep:
            print(f"kept {tmp}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    raise SystemExit(main())
