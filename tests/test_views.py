"""The compiled matrix views against numpy's reshape of the same buffers; the arrays at an address."""

from __future__ import annotations

import numba as nb
import numpy as np
import pytest

from robustik._views import array_at, matrix_view


@nb.njit
def _view_copy(buffer, start, rows, cols):
    return matrix_view(buffer[start : start + rows * cols], rows, cols).copy()


@nb.njit
def _write(buffer, start, rows, cols, i, j, value):
    view = matrix_view(buffer[start : start + rows * cols], rows, cols)
    view[i, j] = value


@nb.njit(_nrt=False)
def _uncounted_sum(buffer, start, rows, cols, strides):
    # (as the controller's step calls it: compiled without reference counting)
    view = matrix_view(buffer[start : start + rows * cols], rows, cols)
    strides[0], strides[1] = view.strides[0], view.strides[1]
    total = 0.0
    for i in range(rows):
        for j in range(cols):
            total += view[i, j] * (i + 1) * (j + 2)
    return total


@pytest.mark.parametrize("rows, cols", [(4, 4), (6, 7), (7, 6), (1, 5), (5, 1), (0, 3)])
def test_a_view_is_the_reshape_of_its_slice(rows, cols, rng):
    buffer = rng.normal(size=64)
    start = 3
    expected = buffer[start : start + rows * cols].reshape((rows, cols))
    got = _view_copy(buffer, start, rows, cols)
    assert got.shape == (rows, cols) and np.array_equal(got, expected)
    strides = np.zeros(2, dtype=np.int64)
    weights = np.outer(np.arange(1, rows + 1), np.arange(2, cols + 2))
    assert _uncounted_sum(buffer, start, rows, cols, strides) == pytest.approx(np.sum(expected * weights))
    if rows and cols:
        assert tuple(strides) == expected.strides
    if rows and cols:  # a view, not a copy: a write lands in the buffer
        _write(buffer, start, rows, cols, rows - 1, cols - 1, 123.0)
        assert buffer[start + rows * cols - 1] == 123.0


def test_a_slice_of_the_wrong_size_is_refused_as_reshape_refuses_it():
    buffer = np.zeros(20)
    with pytest.raises(ValueError):
        _view_copy(buffer, 10, 4, 4)  # only 10 entries left


def test_integer_and_read_only_buffers():
    ints = np.arange(12, dtype=np.int64)
    assert np.array_equal(_view_copy(ints, 0, 3, 4), ints.reshape(3, 4))
    frozen = np.arange(16.0)
    frozen.setflags(write=False)
    assert np.array_equal(_view_copy(frozen, 0, 4, 4), frozen.reshape(4, 4))


def test_without_the_compiler_a_view_is_numpys_reshape():
    # NUMBA_DISABLE_JIT=1 (debugging) runs the compiled functions as Python: the view is reshape's.
    import os
    import subprocess
    import sys

    code = (
        "import numpy as np; from robustik._views import matrix_view; "
        "a = np.arange(12.0); v = matrix_view(a, 3, 4); v[2, 3] = -1.0; "
        "assert v.shape == (3, 4) and a[11] == -1.0; print('ok')"
    )
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ok"


_F64 = np.zeros(0)
_I64 = np.zeros(0, dtype=np.int64)


@nb.njit(_nrt=False)
def _at(floats_address, floats_size, ints_address, ints_size, out):
    a = array_at(floats_address, floats_size, _F64)
    b = array_at(ints_address, ints_size, _I64)
    total = 0.0
    for i in range(a.shape[0]):
        total += a[i] * (i + 1)
    for i in range(b.shape[0]):
        total += b[i] * (i + 3)
    if a.shape[0] > 2:
        a[2] = -5.0  # a write lands in the memory at the address
    if b.shape[0] > 1:
        b[1] = 77
    out[0], out[1] = a.shape[0], b.shape[0]
    out[2], out[3] = a.strides[0], b.strides[0]
    return total


@pytest.mark.parametrize("size", [0, 1, 7, 40])
def test_an_array_at_an_address_is_the_array_there(size, rng):
    floats = rng.normal(size=size + 5)[2:]  # (an address inside a larger array)
    ints = rng.integers(-100, 100, size=size + 1)
    expected = np.sum(floats[:size] * np.arange(1, size + 1)) + np.sum(ints * np.arange(3, size + 4))
    out = np.zeros(4, dtype=np.int64)
    before_f, before_i = floats.copy(), ints.copy()
    total = _at(floats.ctypes.data, size, ints.ctypes.data, size + 1, out)
    assert total == pytest.approx(expected, rel=1e-12, abs=1e-12)
    assert list(out) == [size, size + 1, 8, 8]
    if size > 2:
        assert floats[2] == -5.0 and np.array_equal(np.delete(floats, 2), np.delete(before_f, 2))
    if size + 1 > 1:
        assert ints[1] == 77 and np.array_equal(np.delete(ints, 1), np.delete(before_i, 1))
