"""What the fuzz targets share: instrumented imports, the atheris entry point, the corpus folders.

A target is a module ``fuzz_<name>.py`` with a function ``check(data: bytes) -> None`` that feeds
``data`` to the code under test and raises ``AssertionError`` when one of its promises is broken (a
typed project error is a valid answer; any other exception escapes and is a finding as well). Run as
a script it fuzzes ``check`` with atheris; the tests import it and call ``check`` on every file of
its seed corpus (``corpus/<name>/``) and of its regression cases (``regressions/<name>/``, the
findings, each kept once fixed). Findings not fixed yet wait in ``open/<name>/`` (not replayed:
they break a promise), each described in docs/reliability.md.

The package's modules that define compiled kernels are never instrumented: atheris rewrites the
bytecode of every function of a module it instruments, and numba compiles from that bytecode.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

FUZZ = Path(__file__).resolve().parent
CORPUS = FUZZ / "corpus"
REGRESSIONS = FUZZ / "regressions"
OPEN = FUZZ / "open"
_SRC = FUZZ.parent / "src" / "robustik"


def open_finding(robot: object) -> str | None:
    """Why :func:`check_robot` does not drive ``robot`` with a controller, if it meets an open finding.

    Each is a finding not fixed yet, kept in ``open/chain/`` and described in docs/reliability.md;
    the fuzzers skip them (a fuzzer that meets a hang stops there) and go on looking for others.
    """
    del robot  # none open now: the controller's hangs and the overflows of findings before were fixed
    return None


def _kernel_modules() -> list[str]:
    """The package's modules with compiled kernels (names), found as its kernel cache finds them."""
    import importlib.util

    spec = importlib.util.find_spec("robustik")
    root = Path(spec.origin).parent if spec is not None and spec.origin else _SRC
    names = []
    for path in sorted(root.rglob("*.py")):
        if b"njit" in path.read_bytes():
            parts = path.relative_to(root).with_suffix("").parts
            names.append(".".join(("robustik", *parts)).removesuffix(".__init__"))
    return names


@contextlib.contextmanager
def instrumented(active: bool, *packages: str) -> Iterator[None]:
    """Instrument ``packages`` (and robustik) imported inside the block, when ``active`` (fuzzing)."""
    if not active:
        yield
        return
    import atheris

    with atheris.instrument_imports(include=["robustik", *packages], exclude=_kernel_modules()):
        yield


def fuzz(check: Callable[[bytes], None]) -> None:
    """The atheris entry point of a target (libFuzzer's options and corpus folders from argv)."""
    import atheris

    atheris.Setup(sys.argv, check)
    atheris.Fuzz()


def cases(name: str) -> list[Path]:
    """The seed corpus and the regression cases of target ``name``."""
    folders = [d for d in (CORPUS / name, REGRESSIONS / name) if d.is_dir()]
    return sorted(p for d in folders for p in d.iterdir() if p.is_file())


def check_loader(load: Callable[[], object], seed: bytes) -> None:
    """A loader's promise: a typed project error, or a robot that keeps :func:`check_robot`'s."""
    from robustik import RobustikError

    try:
        robot = load()
    except RobustikError:
        return
    check_robot(robot, seed)


def check_robot(robot: object, seed: bytes) -> None:
    """The promises of a loaded model: a consistent chain that a controller drives safely.

    Args:
        robot: The :class:`~robustik.model.Robot` a loader returned.
        seed: Bytes that pick the configurations (the fuzz input: the same input, the same check).
    """
    import math

    import numpy as np

    from robustik import Controller, InvalidInput, InvalidParameter, Robot
    from robustik.spatial import validate_pose

    assert isinstance(robot, Robot)
    n = robot.n
    assert n >= 1 and len(robot.joint_names) == len(set(robot.joint_names)) == n
    lower, upper, speed = robot.lower, robot.upper, robot.max_speed
    assert lower.shape == upper.shape == speed.shape == (n,)
    assert not np.isnan(lower).any() and not np.isnan(upper).any() and np.all(lower <= upper)
    assert np.all(speed > 0), speed
    assert math.isfinite(robot.reach) and robot.reach >= 0.0, robot.reach
    if open_finding(robot):
        return
    rng = np.random.default_rng(list(seed[:32]))
    q = robot.mid_q()
    assert robot.within_limits(q)
    T, J = robot.fk_jacobian(q)
    assert np.all(np.isfinite(J)), J
    validate_pose(T)  # a finite rigid transform, or InvalidInput (not a valid result)
    assert math.hypot(*T[:3, 3].tolist()) <= robot.reach * (1 + 1e-9) + 1e-9
    try:
        ctrl = Controller(robot)
    except InvalidParameter:  # a typed refusal of a model it cannot drive
        return
    ctrl.reset(q)
    target = robot.fk(robot.random_q(rng))
    for _ in range(3):
        try:
            out = ctrl.step(target)
        except InvalidInput:
            break
        assert np.all(np.isfinite(out)) and robot.within_limits(out), out
