"""Planted faults: each one applied to a scratch copy of the project, and the tests that must catch it run.

``python faults/plant.py [NAME ...]`` (``make faults``): copies ``src/``, ``tests/``, ``fuzz/``,
``benchmarks/`` and ``pyproject.toml`` to ``.faults/tree`` (always that path, so that the compiled
kernels of the unchanged sources are reused from ``.faults/cache`` between runs), runs every fault's
tests once on the unchanged copy (they must pass: a failure there would be no proof), then for each
fault applies its edits and runs its tests again: the fault is caught when a test fails.

Each edit is a search and replace that must match exactly once: a refactor that moves the code
makes the fault fail loudly ("not found") instead of silently passing as caught. A fault in a
module with compiled kernels changes the kernel digest, so its run compiles those kernels afresh
(about a minute for the controller's step); full mutation testing is impractical for that reason.
Exit status 1 if any fault is not caught or cannot be applied.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
WORK = ROOT / ".faults"
COPIED = ("src", "tests", "fuzz", "benchmarks", "pyproject.toml")


@dataclass(frozen=True)
class Fault:
    """A deliberate defect: its edits (path, search, replace) and the tests that must catch it."""

    name: str
    what: str
    edits: tuple[tuple[str, str, str], ...]
    tests: tuple[str, ...]


PROPS = "tests/test_properties.py::"
STEP = "src/robustik/controller/step.py"

FAULTS = (
    Fault(
        "dropped-clip",
        "the controller's guard no longer clips the command into the position limits",
        ((STEP, "        if target > pr.upper[i]:\n", "        if target > pr.upper[i] + 1e300:\n"),),
        (PROPS + "test_controller_is_safe_and_a_rejection_changes_nothing",
         PROPS + "test_scaled_steps_stay_within_the_limits"),
    ),
    Fault(
        "pose-error-sign",
        "the pose error's position part has its sign flipped (current minus target)",
        (("src/robustik/spatial.py", "e[i] = T_target[i, 3] - T[i, 3]", "e[i] = T[i, 3] - T_target[i, 3]"),),
        ("tests/test_kinematics.py", PROPS + "test_rotations_round_trip"),
    ),
    Fault(
        "rejection-commits-state",
        "a rejected command sets the controller's left-error flag before it is refused",
        ((STEP, "    if code != OK:\n        return -code",
          "    if code != OK:\n        st.memory[M_LEFT_ERROR] = 1.0\n        return -code"),),
        (PROPS + "test_controller_is_safe_and_a_rejection_changes_nothing",),
    ),
    Fault(
        "damping-squared",
        "the solver adds alpha^2 to the diagonal of P instead of alpha (the paper's misprint)",
        (("src/robustik/wdls.py", "            if i == j:\n                s += damping\n",
          "            if i == j:\n                s += damping * damping\n"),),
        ("tests/test_wdls.py", PROPS + "test_wdls_step_is_the_exact_minimiser_of_a_nearby_problem"),
    ),
    Fault(
        "chain-off-by-one",
        "the chain walk applies each joint's predecessor's constant frame",
        (("src/robustik/model/kinematics.py", "        F = _then(F, frames[i + 1])\n    _store_pose(F, T)",
          "        F = _then(F, frames[i])\n    _store_pose(F, T)"),),
        ("tests/test_kinematics.py", "tests/test_pinocchio_oracle.py"),
    ),
    Fault(
        "skipped-packet-check",
        "the server's parser no longer checks a command's reserved fields",
        (("src/robustik/protocol.py", "if reserved or reserved2 or not session:\n                return _CMD",
          "if not session:\n                return _CMD"),),
        ("tests/test_protocol.py", "tests/test_fuzz.py::test_corpus_and_regressions_replay"),
    ),
    Fault(
        "superseded-uncounted",
        "a superseded command does not use up its sequence number (a replay of it would run later)",
        (("src/robustik/server.py",
          "self._gaps += seq - self._last_seq - 1\n                    self._last_seq = seq\n", "pass\n"),),
        ("tests/test_server.py::test_commands_that_queue_up_are_superseded_by_the_newest",),
    ),
    Fault(
        "reach-without-tip",
        "the reach leaves out the tip's offset (no longer an upper bound)",
        (("src/robustik/model/robot.py", "        reach += math.hypot(*self.tip[:3, 3].tolist())\n", ""),),
        ("tests/test_kinematics.py",),
    ),
    Fault(
        "clock-returns-zero",
        "the IK's compiled clock returns 0 (as it did on Windows): the timeout never fires",
        (("src/robustik/ik.py", "        return builder.add(builder.mul(sec, billion), nsec)",
          "        return ir.Constant(i64, 0)"),),
        ("tests/test_ik_clock.py", "tests/test_ik.py::test_timeout_stops_the_solve"),
    ),
    Fault(
        "cache-ignores-boundscheck",
        "the kernel cache's key leaves out numba's bounds-check setting (checked runs get unchecked kernels)",
        (("src/robustik/_kernel_cache.py", "repr((cfg.BOUNDSCHECK, cfg.OPT, cfg.DEBUGINFO_DEFAULT))",
          "repr((cfg.OPT, cfg.DEBUGINFO_DEFAULT))"),),
        ("tests/test_kernel_cache.py::test_numba_settings_that_change_the_code_change_the_directory",),
    ),
)  # fmt: skip


def _copy_tree() -> Path:
    tree = WORK / "tree"
    for name in COPIED:
        target = tree / name
        if target.is_dir():
            shutil.rmtree(target)
        source = ROOT / name
        if source.is_dir():
            shutil.copytree(source, target, ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
        else:
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, target)
    return tree


def _apply(tree: Path, fault: Fault) -> None:
    for relative, search, replace in fault.edits:
        path = tree / relative
        text = path.read_text()
        count = text.count(search)
        if count != 1:
            raise SystemExit(
                f"fault {fault.name!r}: its search string occurs {count} times in {relative} (expected "
                "once): the code has changed; update the fault"
            )
        path.write_text(text.replace(search, replace))


def _pytest(tree: Path, tests: tuple[str, ...]) -> tuple[int, str, float]:
    env = {
        **os.environ,
        "PYTHONPATH": str(tree / "src"),
        "ROBUSTIK_CACHE_DIR": str(WORK / "cache"),
        "ROBUSTIK_FUZZ_SECONDS": "0",
    }
    env.pop("NUMBA_BOUNDSCHECK", None)
    start = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    return proc.returncode, proc.stdout + proc.stderr, time.monotonic() - start


def _imports_the_copy(tree: Path) -> bool:
    env = {**os.environ, "PYTHONPATH": str(tree / "src"), "ROBUSTIK_CACHE_DIR": str(WORK / "cache")}
    out = subprocess.run(
        [sys.executable, "-c", "import robustik; print(robustik.__file__)"],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    return out.stdout.strip().startswith(str(tree / "src"))


def main() -> int:
    """Run the faults named (default all) and print a table; see the module docstring."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "names", nargs="*", help=f"faults to plant (default all: {' '.join(f.name for f in FAULTS)})"
    )
    args = parser.parse_args()
    unknown = sorted(set(args.names) - {f.name for f in FAULTS})
    if unknown:
        parser.error(f"unknown faults {unknown}")
    faults = [f for f in FAULTS if not args.names or f.name in args.names]
    tree = _copy_tree()
    if not _imports_the_copy(tree):
        raise SystemExit(f"the tests would not import the copy in {tree} (check PYTHONPATH and the install)")
    baseline = tuple(dict.fromkeys(t for f in faults for t in f.tests))
    code, out, seconds = _pytest(tree, baseline)
    if code != 0:
        print(out[-4000:])
        raise SystemExit(f"the unchanged copy fails the faults' tests (exit {code}): no fault can be judged")
    print(f"baseline: the faults' tests pass on the unchanged copy ({seconds:.0f} s)")
    missed = 0
    print(f"{'fault':<26} {'caught':<7} {'time':>6}  by")
    for fault in faults:
        tree = _copy_tree()
        _apply(tree, fault)
        code, out, seconds = _pytest(tree, fault.tests)
        failed = re.findall(r"^FAILED (\S+)", out, re.M)
        caught = code == 1 and bool(failed)
        if not caught:
            missed += 1
            print(out[-3000:])
        by = failed[0][:100] if failed else f"(pytest exit {code})"
        print(f"{fault.name:<26} {'yes' if caught else 'NO':<7} {seconds:>5.0f}s  {by}")
    _copy_tree()  # leave the copy unchanged
    return 1 if missed else 0


if __name__ == "__main__":
    sys.exit(main())
