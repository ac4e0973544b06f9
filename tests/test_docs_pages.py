"""The pages the demo and the benchmarks write for the docs site carry their date, machine and versions."""

from __future__ import annotations

import datetime
import sys
from pathlib import Path

import pytest

from robustik import cli

ROOT = Path(__file__).resolve().parent.parent


def test_demo_writes_its_figures_page(tmp_path: Path, capsys) -> None:
    pytest.importorskip("matplotlib")
    page = tmp_path / "demo.md"
    argv = ["demo", "--quick", "--no-gif", "--no-replay", "--scenario", "wrist", "--out", str(tmp_path)]
    assert cli.main([*argv, "--markdown", str(page)]) == 0
    text = page.read_text()
    assert text.startswith("# The demo's figures: puma560")
    assert f"Measured on {datetime.date.today().isoformat()}" in text and "numba " in text
    assert "| **wrist** | **Paper** |" in text and "| wrist | Undamped |" in text
    assert "## The paper's claims" in text


def test_startup_page_gives_the_machine_and_each_figure_cold_and_warm() -> None:
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import bench_startup
    from machine import header, versions

    median = {"cold/import": 0.5, "warm/import": 0.4, "cold/first_step": 90.0, "warm/first_step": 1.2}
    report = {"repeat": 3, "median_s": median, "versions": versions(), "machine": header(short=True)}
    text = bench_startup._markdown(report)
    assert f"Measured on {datetime.date.today().isoformat()}" in text and "numba " in text
    assert "| `import robustik` | 0.50 | 0.40 |" in text
    assert "| import + first `Controller.step` (Puma 560) | 90.00 | 1.20 |" in text
