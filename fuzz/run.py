"""Run the fuzz targets with atheris (libFuzzer), each in its own process, for a time budget each.

``python fuzz/run.py [TARGET ...] --seconds 600 --work .fuzz``: each target starts from its seed
corpus and regression cases (read only) and writes what it learns to ``WORK/<target>/corpus`` (kept
between runs) and what breaks a promise to ``WORK/<target>/crash-*`` (turn each into a regression
case under ``regressions/<target>/`` once fixed). Prints each target's executions, coverage and
findings; the exit status is 1 if any target found something.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import time
from pathlib import Path

from common import CORPUS, FUZZ, REGRESSIONS

TARGETS = ("packet", "server", "targets", "urdf", "chain", "mjcf")
# libFuzzer's options per target: inputs of the loaders are larger documents.
OPTIONS = {"urdf": ["-max_len=16384"], "mjcf": ["-max_len=16384"], "server": ["-max_len=2048"]}


def run(target: str, seconds: float, work: Path) -> dict[str, object]:
    """Fuzz one target; its executions, coverage, findings and time."""
    out = work / target
    corpus = out / "corpus"
    corpus.mkdir(parents=True, exist_ok=True)
    seeds = [str(d) for d in (CORPUS / target, REGRESSIONS / target) if d.is_dir()]
    before = set(out.glob("crash-*")) | set(out.glob("timeout-*")) | set(out.glob("oom-*"))
    dictionary = FUZZ / f"{target}.dict"
    cmd = [
        sys.executable,
        str(FUZZ / f"fuzz_{target}.py"),
        f"-max_total_time={max(1, round(seconds))}",
        "-timeout=20",
        "-rss_limit_mb=4096",
        f"-artifact_prefix={out}/",
        *([f"-dict={dictionary}"] if dictionary.is_file() else []),
        *OPTIONS.get(target, []),
        str(corpus),
        *seeds,
    ]
    start = time.monotonic()
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=out, check=False)
    elapsed = time.monotonic() - start
    log = proc.stderr
    (out / "last.log").write_text(log)
    runs = re.search(r"Done (\d+) runs in", log)
    cov = re.findall(r"cov: (\d+) ft: (\d+)", log)
    found = sorted((set(out.glob("crash-*")) | set(out.glob("timeout-*")) | set(out.glob("oom-*"))) - before)
    if proc.returncode != 0 and not found:
        found = [out / "last.log"]  # it stopped without an artifact (e.g. it could not start)
    return {
        "target": target,
        "runs": int(runs.group(1)) if runs else int(re.findall(r"#(\d+)", log)[-1]) if "#" in log else 0,
        "cov": int(cov[-1][0]) if cov else 0,
        "corpus": sum(1 for _ in corpus.iterdir()),
        "seconds": elapsed,
        "found": found,
    }


def main() -> int:
    """Fuzz the targets named (default all) and print a table."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("targets", nargs="*", help=f"targets to run (default all: {' '.join(TARGETS)})")
    parser.add_argument("--seconds", type=float, default=600.0, help="time budget per target [s]")
    parser.add_argument("--work", type=Path, default=FUZZ.parent / ".fuzz", help="corpora and findings")
    args = parser.parse_args()
    unknown = sorted(set(args.targets) - set(TARGETS))
    if unknown:
        parser.error(f"unknown targets {unknown}; the targets are {', '.join(TARGETS)}")
    results = [run(t, args.seconds, args.work) for t in (args.targets or TARGETS)]
    print(f"{'target':<8} {'executions':>11} {'exec/s':>7} {'coverage':>8} {'corpus':>6}  findings")
    for r in results:
        found = ", ".join(str(p) for p in r["found"]) or "none"  # type: ignore[attr-defined]
        rate = r["runs"] / max(r["seconds"], 1e-9)  # type: ignore[operator]
        print(f"{r['target']:<8} {r['runs']:>11,} {rate:>7,.0f} {r['cov']:>8} {r['corpus']:>6}  {found}")
    return 1 if any(r["found"] for r in results) else 0


if __name__ == "__main__":
    sys.exit(main())
