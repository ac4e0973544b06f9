"""Smoke test of the IK benchmark: a handful of targets, the peers that are installed, files written."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

from robustik import cli
from robustik.commands import bench
from robustik.errors import ModelError
from robustik.robots.external import example_robot_data_urdf

BENCHMARKS = Path(__file__).parent.parent / "benchmarks"
SCRIPT = BENCHMARKS / "bench_ik.py"
sys.path.insert(0, str(BENCHMARKS))

from bench_ik import SOLVERS, _judge, load_robots  # noqa: E402
from peers.ik_base import robot_urdf  # noqa: E402

MODULES = {
    "tracik": "trac_ik",
    "rtb": "roboticstoolbox",
    "pinocchio": "pinocchio",
    "ikpy": "ikpy",
    "kdl": "PyKDL",
}


def installed(solver: str) -> bool:
    return solver == "robustik" or importlib.util.find_spec(MODULES[solver]) is not None


def test_benchmark_script_runs_with_the_installed_peers(tmp_path: Path) -> None:
    try:
        example_robot_data_urdf("panda_description/urdf/panda.urdf")
    except ModelError:
        pytest.skip("the benchmark loads example-robot-data URDFs")
    result = subprocess.run(
        [
            sys.executable,
            str(SCRIPT),
            "--targets",
            "3",
            "--slow-targets",
            "1",
            "--out-dir",
            str(tmp_path),
            "--markdown",
            str(tmp_path / "ik.md"),
            "--robots",
            "panda",
            "ur5",
            "puma560",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert "robustik" in result.stdout and "goal" in result.stdout
    report = json.loads((tmp_path / "bench_ik.json").read_text())
    ran = {(r["robot"], r["solver"]) for r in report["results"]}
    skipped = {(s["robot"], s["solver"]): s["reason"] for s in report["skipped"]}
    for robot in ("panda", "ur5", "puma560"):
        assert (robot, "robustik") in ran
        for solver in SOLVERS:
            if not installed(solver):
                assert (robot, solver) in skipped
            elif solver != "kdl":  # an importable PyKDL has no adapter: reported as skipped
                assert (robot, solver) in ran, skipped.get((robot, solver))
    for r in report["results"]:
        assert 0.0 <= r["success"] <= r["solved"] <= 1.0
        assert r["median_ms"] > 0 and r["throughput"] > 0
        if r["solver"] == "robustik":
            assert r["success"] == 1.0  # three targets each: any failure is a real regression
    if importlib.util.find_spec("matplotlib") is not None:
        assert (tmp_path / "bench_ik.png").stat().st_size > 1000
    page = (tmp_path / "ik.md").read_text()
    assert page.startswith("# Position IK") and "Measured on " in page and "numba " in page
    assert page.count("| robustik |") == 3


def test_bench_subcommand(tmp_path: Path, capsys) -> None:
    argv = ["bench", "ik", "--targets", "2", "--robots", "puma560", "--solvers", "robustik", "kdl"]
    assert cli.main([*argv, "--out-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "puma560" in out and "kdl" in out
    assert cli.main(["bench", "ik", "--targets", "0", "--out-dir", str(tmp_path)]) == 2


def test_bench_names_the_extra_when_peers_are_missing(tmp_path: Path, capsys, monkeypatch) -> None:
    monkeypatch.setattr(bench, "PEER_MODULES", ("no_such_peer_module",))
    argv = ["bench", "ik", "--targets", "1", "--robots", "puma560", "--solvers", "robustik"]
    assert cli.main([*argv, "--out-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "no_such_peer_module" in out and "robustik[bench]" in out


def test_bench_outside_a_source_checkout_says_how_to_get_one(capsys, monkeypatch) -> None:
    monkeypatch.setattr(bench, "benchmarks_folder", lambda: None)
    assert cli.main(["bench", "ik", "--quick"]) == 2
    err = capsys.readouterr().err
    assert "source checkout" in err and ".[bench]" in err


def test_unknown_arguments_of_other_commands_are_refused(capsys) -> None:
    with pytest.raises(SystemExit):
        cli.main(["info", "puma560", "--no-such-option"])
    assert "unrecognized arguments" in capsys.readouterr().err


def test_urdf_export_round_trips(tmp_path: Path) -> None:
    import numpy as np

    from robustik import Robot, robots

    for robot in (robots.puma560(), robots.panda(), robots.ur5()):
        path = tmp_path / f"{robot.name}.urdf"
        path.write_text(robot_urdf(robot))
        again = Robot.from_urdf(path, base="link0", tip="tip")
        q = robot.random_q(np.random.default_rng(0), 20)
        np.testing.assert_allclose(again.fk(q), robot.fk(q), atol=1e-12)
        np.testing.assert_array_equal(again.lower, robot.lower)


def test_tracik_adapter_sets_the_panda_limits_it_misreads(tmp_path: Path) -> None:
    import numpy as np

    pytest.importorskip("trac_ik")
    from peers.tracik_ik import peer as tracik_peer

    try:
        (br,) = load_robots(["panda"], tmp_path)
    except ModelError:
        pytest.skip("the benchmark loads example-robot-data URDFs")
    peer = tracik_peer(br, 0.05, 1e-5)  # a generous timeout: this checks answers, not speed
    # The wheel reads the <safety_controller> soft limits as 0: the ranges collapse to [0, 0].
    assert "limits read as [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]" in peer.settings
    robot = br.robot
    rng = np.random.default_rng(3)
    for q in robot.random_q(rng, 3):
        np.testing.assert_allclose(peer.fk(q), robot.fk(q), atol=1e-12)
    targets = robot.fk(robot.random_q(rng, 20))
    seeds = robot.random_q(rng, 20)
    q = np.array([peer.solve(T, q0) for T, q0 in zip(targets, seeds, strict=True)])
    _, solved, inside = _judge(robot, targets, q, np.zeros(20), 1e-5, 1.0)
    assert solved >= 0.9 and inside == solved  # every answer it gives lies within the limits


def test_bench_runs_the_controller_benchmarks_too(tmp_path: Path, capsys) -> None:
    argv = ["bench", "tracking", "--quick", "--arms", "ur5_urdf", "--peers", ""]
    assert cli.main([*argv, "--json", str(tmp_path / "t.json")]) == 0
    assert "ur5_urdf" in capsys.readouterr().out and (tmp_path / "t.json").is_file()
    assert cli.main(["bench", "step", "--steps", "300", "--peer-steps", "30", "--arms", "puma560"]) == 0
    assert "puma560 (6 joints" in capsys.readouterr().out
