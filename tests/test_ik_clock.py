"""The IK's compiled clock (its timeout) on both of its code paths: POSIX, and Windows' counter."""

from __future__ import annotations

import importlib
import subprocess
import sys
import textwrap
import time

import numba as nb

# robustik.ik the module (the package's attribute of that name is the function).
ik_module = importlib.import_module("robustik.ik")


@nb.njit
def _now() -> int:
    return ik_module._monotonic_ns()  # type: ignore[call-arg, no-any-return]


def test_the_clock_is_the_monotonic_clock():
    assert ik_module._CLOCK == ("qpc" if sys.platform == "win32" else "posix")
    before = time.monotonic_ns()
    compiled = _now()
    after = time.monotonic_ns()
    if ik_module._CLOCK == "posix":  # the same clock as Python's: between the two readings
        assert before <= compiled <= after
    t0 = _now()
    time.sleep(0.05)
    assert 0.05e9 <= _now() - t0 < 1e9


# Windows' path, run here: the two counter calls are registered with LLVM by name, as ik.py does on
# Windows, but backed by Python callbacks that count 100 ns ticks (Windows' usual 10 MHz) of
# perf_counter_ns, plus an offset that makes the counter large (c * 1e9 would overflow int64).
_QPC_CHECK = """
import ctypes, importlib, time
import numba as nb
from llvmlite import binding as llvm
ik = importlib.import_module("robustik.ik")

TICK_NS, OFFSET = 100, 10**15
PROTO = ctypes.CFUNCTYPE(ctypes.c_int32, ctypes.POINTER(ctypes.c_int64))

@PROTO
def counter(out):
    out[0] = OFFSET + time.perf_counter_ns() // TICK_NS
    return 1

@PROTO
def frequency(out):
    out[0] = 10**9 // TICK_NS
    return 1

for name, fn in zip(ik._QPC_NAMES, (counter, frequency)):
    llvm.add_symbol(name, ctypes.cast(fn, ctypes.c_void_p).value)
ik._CLOCK = "qpc"

@nb.njit
def now():
    return ik._monotonic_ns()

a = time.perf_counter_ns()
c = now()
b = time.perf_counter_ns()
expect = lambda t: (OFFSET + t // TICK_NS) * TICK_NS  # exact: the frequency divides 1e9
assert expect(a) <= c <= expect(b), (a, c, b)
t0 = now()
time.sleep(0.05)
assert 0.05e9 - TICK_NS <= now() - t0 < 1e9
print("ok")
"""


def test_the_windows_counter_path():
    out = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(_QPC_CHECK)], capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"
