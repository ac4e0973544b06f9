"""Smoke test of the held-out tracking benchmark: one short path per arm, peers where installed."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).parent.parent / "benchmarks" / "bench_tracking.py"


def test_benchmark_runs_and_writes_its_table(tmp_path: Path) -> None:
    peers = [p for p, module in (("pink", "pink"), ("mink", "mink")) if importlib.util.find_spec(module)]
    result = subprocess.run(
        [
            sys.executable,
            str(SCRIPT),
            "--quick",
            "--arms",
            "ur5_urdf,panda",
            "--peers",
            ",".join(peers),
            "--markdown",
            str(tmp_path / "tracking.md"),
            "--json",
            str(tmp_path / "tracking.json"),
        ],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    report = json.loads((tmp_path / "tracking.json").read_text())
    by_arm = {r["arm"]: r for r in report["results"]}
    assert set(by_arm) == {"ur5_urdf", "panda"}
    # The URDF arm runs every installed peer; the built-in (no URDF) runs robustik alone.
    assert set(by_arm["ur5_urdf"]["trackers"]) == {"robustik", *peers}
    assert set(by_arm["panda"]["trackers"]) == {"robustik"}
    for res in report["results"]:
        for row in res["trackers"].values():
            exact = row["exact"]
            # A feasible one-second path from rest: every tracker follows it to well under 1 mm,
            # within the limits.
            assert exact["pos_worst"] < 1e-3
            assert exact["limit_violations"] == 0 and exact["nonfinite"] == 0
            assert exact["steps"] == 300 and row["hard"]["steps"] == 2700
    page = (tmp_path / "tracking.md").read_text()
    assert page.count("| ur5_urdf (6) |") == 1 and "| robustik |" in page


def test_benchmark_runs_a_masked_task(tmp_path: Path) -> None:
    # The position and the tool's z axis: the peers get the same task (pink's orientation cost per axis).
    peers = ["pink"] if importlib.util.find_spec("pink") else []
    args = ["--quick", "--arms", "ur5_urdf", "--peers", ",".join(peers), "--task", "axis"]
    result = subprocess.run(
        [sys.executable, str(SCRIPT), *args, "--json", str(tmp_path / "axis.json")],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert "the position and the tool's z axis" in result.stdout
    (res,) = json.loads((tmp_path / "axis.json").read_text())["results"]
    assert res["task"] == "axis" and set(res["trackers"]) == {"robustik", *peers}
    for row in res["trackers"].values():
        assert row["exact"]["pos_worst"] < 1e-3 and row["exact"]["rot_worst"] < 1e-2
