# mypy: disable-error-code="no-untyped-call"
"""A 2-D view of a contiguous 1-D array for compiled code, without the cost of ``reshape``.

Each compiled step names the parts of its buffers as views (``robustik.controller.step``,
``robustik.schemes.kernel``): about 25 matrices a cycle. numba's ``reshape`` works for any layout
and calls a helper of its runtime to find the strides, about 26 ns a call here (a 1-D slice costs
1 ns), so the views alone took some 0.6-0.8 µs of a 4-6 µs step. A slice of a C-contiguous 1-D
array is C-contiguous, and its (rows, cols) view needs nothing but the shape and strides:
:func:`matrix_view` builds it directly. And :func:`array_at` makes a 1-D array from an address and a
size, so that a compiled entry can take buffers that never change as one integer instead of as
arrays (numba unpacks each array argument at about 60 ns).
"""

from __future__ import annotations

from typing import Any

import numba as nb
import numpy.typing as npt
from numba.core import cgutils, types
from numba.core.imputils import impl_ret_borrowed
from numba.extending import intrinsic
from numba.np.arrayobj import make_array, populate_array

__all__ = ["array_at", "matrix_view"]


@intrinsic
def _as_matrix(typingctx: Any, a: Any, rows: Any, cols: Any) -> Any:
    """The (rows, cols) C-contiguous view of the C-contiguous 1-D ``a`` (no check: see matrix_view)."""
    if not (isinstance(a, types.Array) and a.ndim == 1 and a.layout == "C"):
        return None
    if not (isinstance(rows, types.Integer) and isinstance(cols, types.Integer)):
        return None
    matrix = types.Array(a.dtype, 2, "C", readonly=not a.mutable, aligned=a.aligned)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        array, r, c = args
        source = make_array(signature.args[0])(context, builder, value=array)
        view = make_array(signature.return_type)(context, builder)
        r = context.cast(builder, r, signature.args[1], types.intp)
        c = context.cast(builder, c, signature.args[2], types.intp)
        itemsize = source.itemsize
        populate_array(
            view,
            data=source.data,
            shape=cgutils.pack_array(builder, [r, c]),
            strides=cgutils.pack_array(builder, [builder.mul(c, itemsize), itemsize]),
            itemsize=itemsize,
            meminfo=source.meminfo,
            parent=source.parent,
        )
        return impl_ret_borrowed(context, builder, signature.return_type, view._getvalue())

    return matrix(a, rows, cols), codegen


def _array_type(marker: Any) -> Any:
    """The C-contiguous 1-D array type of the marker's dtype (a 1-D array of that dtype), or None."""
    if isinstance(marker, types.Array) and marker.ndim == 1 and marker.dtype in (types.float64, types.int64):
        return types.Array(marker.dtype, 1, "C")
    return None


@intrinsic
def _array_at(typingctx: Any, address: Any, size: Any, marker: Any) -> Any:
    """The 1-D array of ``size`` entries at ``address``, of ``marker``'s dtype (no check: see array_at)."""
    if not (isinstance(address, types.Integer) and isinstance(size, types.Integer)):
        return None
    array_type = _array_type(marker)
    if array_type is None:
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        address, size, _ = args
        view = make_array(signature.return_type)(context, builder)
        dtype = context.get_data_type(signature.return_type.dtype)
        start = context.cast(builder, address, signature.args[0], types.intp)
        data = builder.inttoptr(start, dtype.as_pointer())
        n = context.cast(builder, size, signature.args[1], types.intp)
        itemsize = context.get_constant(types.intp, context.get_abi_sizeof(dtype))
        populate_array(
            view,
            data=data,
            shape=cgutils.pack_array(builder, [n]),
            strides=cgutils.pack_array(builder, [itemsize]),
            itemsize=itemsize,
            meminfo=None,
        )
        return view._getvalue()

    return array_type(address, size, marker), codegen


def _array_at_impl(address: int, size: int, marker: npt.NDArray[Any]) -> npt.NDArray[Any]:
    """The 1-D array of ``size`` entries of ``marker``'s dtype whose data is at ``address``; a view.

    For a compiled entry that takes its buffers as one address instead of as arrays: numba unpacks
    each array argument (about 60 ns: its type, its memory's record) and an integer for much less.
    Nothing is checked: the memory must hold ``size`` entries of that dtype and outlive the view,
    which keeps no reference to it (the caller keeps the arrays).
    """
    return _array_at(address, size, marker)  # type: ignore[call-arg]


def _matrix_view(a: npt.NDArray[Any], rows: int, cols: int) -> npt.NDArray[Any]:
    """``a.reshape((rows, cols))`` for a C-contiguous 1-D ``a`` of ``rows * cols`` entries (a view).

    Any other size goes to ``reshape`` itself, which refuses it as usual.
    """
    if rows < 0 or cols < 0 or a.shape[0] != rows * cols:
        return a.reshape((rows, cols))
    return _as_matrix(a, rows, cols)  # type: ignore[call-arg]


def _reshaped(a: npt.NDArray[Any], rows: int, cols: int) -> npt.NDArray[Any]:
    """Without the compiler (``NUMBA_DISABLE_JIT=1``, for debugging) the view is numpy's reshape."""
    return a.reshape((rows, cols))


_CONFIG: Any = nb.config  # (set from the environment at import: untyped)
matrix_view = _reshaped if _CONFIG.DISABLE_JIT else nb.njit(cache=True, inline="always")(_matrix_view)
# (no Python version: without the compiler the controller passes its arrays instead)
array_at = nb.njit(cache=True, inline="always")(_array_at_impl)
