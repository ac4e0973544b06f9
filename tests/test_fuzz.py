"""The fuzz targets (fuzz/): every seed and regression case replayed, then each target fuzzed briefly.

The replay runs the targets' checks in this process, without atheris; the bounded run needs atheris
(Linux on x86_64) and runs ``fuzz/run.py`` for a few seconds per target, on a copy of the corpora.
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

FUZZ = Path(__file__).resolve().parent.parent / "fuzz"
sys.path.insert(0, str(FUZZ))

import common  # noqa: E402
from run import TARGETS  # noqa: E402

# Seconds of fuzzing per target in the bounded run (make fuzz runs long).
SECONDS = float(os.environ.get("ROBUSTIK_FUZZ_SECONDS", "5"))


def test_every_target_has_seeds_and_a_check():
    for name in TARGETS:
        assert (FUZZ / f"fuzz_{name}.py").is_file()
        assert len(list((common.CORPUS / name).iterdir())) >= 2, name
    assert {p.stem.removeprefix("fuzz_") for p in FUZZ.glob("fuzz_*.py")} == set(TARGETS)


@pytest.mark.parametrize("name", TARGETS)
def test_corpus_and_regressions_replay(name):
    if name == "mjcf":
        pytest.importorskip("mujoco")
    target = importlib.import_module(f"fuzz_{name}")
    cases = common.cases(name)
    assert cases
    for path in cases:
        target.check(path.read_bytes())  # raises on a broken promise


def test_bounded_fuzzing_finds_nothing(tmp_path):
    pytest.importorskip("atheris")
    result = subprocess.run(
        [sys.executable, str(FUZZ / "run.py"), "--seconds", str(SECONDS), "--work", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=60 + 10 * SECONDS * len(TARGETS),
        check=False,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    rows = {line.split()[0]: line.split() for line in result.stdout.splitlines()[1:]}
    assert set(rows) == set(TARGETS)
    for name, row in rows.items():
        assert int(row[1].replace(",", "")) > 0, name  # it ran
        assert row[-1] == "none", row
