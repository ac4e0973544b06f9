"""Every script of examples/ runs as it is, in a fresh interpreter, and the docs show every one."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = sorted((ROOT / "examples").glob("[0-9][0-9]_*.py"))


def test_there_are_numbered_examples_and_the_docs_include_each():
    assert len(EXAMPLES) >= 5
    page = (ROOT / "docs" / "examples.md").read_text()
    for path in EXAMPLES:
        assert f'--8<-- "examples/{path.name}"' in page, path.name


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_runs(path: Path, tmp_path: Path):
    result = subprocess.run(
        [sys.executable, str(path)], cwd=tmp_path, capture_output=True, text=True, timeout=600, check=False
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip(), "an example prints what it shows"
