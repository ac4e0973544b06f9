"""``robustik demo``: a quick run writes the report, plots, GIFs and metrics; errors are reported."""

from __future__ import annotations

import base64
import importlib.util
import json
import re
import sys

import pytest

from robustik import cli


def test_demo_quick_writes_the_report(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("MPLCONFIGDIR", str(tmp_path / "matplotlib"))  # a fresh font cache stays here
    assert cli.main(["demo", "--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "Paper" in out and "Undamped" in out and "report.html" in out
    html = (tmp_path / "report.html").read_text(encoding="utf-8")
    pngs = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', html)
    gifs = re.findall(r'src="data:image/gif;base64,([A-Za-z0-9+/=]+)"', html)
    assert len(pngs) == 24 and len(gifs) == 4
    assert "Sensitivity" in html  # the paper's scheme with other parameters
    assert base64.b64decode(pngs[0])[:8] == b"\x89PNG\r\n\x1a\n"
    assert base64.b64decode(gifs[0])[:6] in (b"GIF87a", b"GIF89a")
    assert 'src="http' not in html and "<script src" not in html  # self-contained, nothing to fetch
    assert html.count("class='robustik-replay'") == 6  # a 3D replay per scenario (played in test_viz_browser)
    assert html.count("<span class='verdict ") == 8  # every claim with its verdict
    assert "<span class='verdict holds'>holds</span> exact" in html
    for scenario in ("track", "wrist", "elbow", "unreachable", "limit", "wander"):
        for quantity in ("speeds", "damping", "weights", "errors"):
            assert (tmp_path / f"{scenario}_{quantity}.png").stat().st_size > 1000
    for scenario in ("wrist", "elbow", "unreachable", "limit"):
        assert (tmp_path / f"{scenario}.gif").read_bytes()[:3] == b"GIF"
    data = json.loads((tmp_path / "metrics.json").read_text())
    assert len(data["runs"]) == 6 * 8  # seven schemes in the paper's method, and the controller's default
    assert {r["scheme"] for r in data["runs"]} == {
        "Paper",
        "Undamped",
        "Constant",
        "NakamuraHanafusa",
        "Mayorga",
        "ChanLawrence",
        "SingularValues",
        "Controller (bounded)",
    }
    bounded = [r for r in data["runs"] if r["scheme"] == "Controller (bounded)"]
    assert all(max(r["speed_ratio"], r["speed_ratio_requested"]) <= 1.0 + 1e-9 for r in bounded)
    assert all(r["limit_violations"] == 0 and r["nonfinite"] == 0 for r in data["runs"])
    assert {c["key"] for c in data["claims"]} >= {"exact", "rates", "unreachable", "limit"}
    assert len(data["variants"]) == 6 * 6
    if importlib.util.find_spec("mujoco") is not None:  # the physics slave, beside the ideal one
        assert len(data["physics"]) == 6 * 8
        assert all(0 < t["lag"] < 0.2 and t["pos_max"] > 0 for t in data["physics"])
        assert "stand-in" in data["meta"]["physics slave"]
        assert "Physics slave" in (tmp_path / "report.html").read_text()


def test_demo_one_scenario_for_a_robot_from_urdf(tmp_path, capsys):
    from robustik.errors import ModelError
    from robustik.robots.external import example_robot_data_urdf

    try:
        path = example_robot_data_urdf("ur_description/urdf/ur5_robot.urdf")
    except ModelError:
        pytest.skip("example-robot-data is not installed")
    argv = ["demo", "--quick", "--no-gif", "--out", str(tmp_path), "--scenario", "track"]
    argv += ["--robot", str(path), "--base", "base_link", "--tip", "tool0"]
    assert cli.main(argv) == 0
    # Without hand-derived regions the paper's scheme runs on singular-value regions.
    assert "ours: SingularValues" in capsys.readouterr().out
    data = json.loads((tmp_path / "metrics.json").read_text())
    assert {r["scenario"] for r in data["runs"]} == {"track"}
    assert "Paper" not in {r["scheme"] for r in data["runs"]}
    assert not list(tmp_path.glob("*.gif"))
    if importlib.util.find_spec("mujoco") is not None:
        assert "model: ur5_robot.urdf" in data["meta"]["physics slave"]
        assert [t["scenario"] for t in data["physics"]] == ["track"] * 7


def test_demo_without_matplotlib_says_what_to_install(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    assert cli.main(["demo", "--quick", "--out", str(tmp_path)]) == 2
    assert "robustik[viz]" in capsys.readouterr().err


def test_demo_rejects_an_unknown_scenario(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["demo", "--scenario", "moonwalk"])
    assert exc.value.code == 2
    assert "wrist" in capsys.readouterr().err
