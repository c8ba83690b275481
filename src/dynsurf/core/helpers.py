"""Compile-time helpers of the compiled closed loops (each a plain function when interpreted).

``borrowed`` (an array without reference count), ``view`` (a slice without bound
normalisation), ``small_index`` (a layout value declared non-negative, so no negative-index
wraparound) and ``runtime_flag`` (a constant flag typed as ``bool``, so numba does not compile
a copy per constant).  Each is a plain Python function (the identity or a slice) with a numba
``overload`` that compiles it to a few instructions; docs/performance.md says why each exists.
The step loop (:mod:`dynsurf.engine.kernel`) and every family use them.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic, overload

__all__ = ["borrowed", "runtime_flag", "small_index", "view"]


def borrowed(a: np.ndarray) -> np.ndarray:
    """The same array without reference counting (compiled code); ``a`` itself in Python.

    The result must not outlive ``a``: the kernel only passes it down to functions that
    return before it does.  Interpreted copies of the kernel (Python plants) call this
    Python function, which returns its argument.
    """
    return a


@intrinsic
def _borrow(typingctx: Any, arr: types.Type) -> Any:
    """An array struct with the data, shape and strides of ``arr`` and no meminfo."""
    if not isinstance(arr, types.Array):
        return None

    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        src = context.make_array(sig.args[0])(context, builder, args[0])
        out = context.make_array(sig.return_type)(context, builder)
        out.meminfo = cgutils.get_null_value(out.meminfo.type)
        out.parent = cgutils.get_null_value(out.parent.type)
        out.nitems = src.nitems
        out.itemsize = src.itemsize
        out.data = src.data
        out.shape = src.shape
        out.strides = src.strides
        return out._getvalue()

    return arr(arr), codegen


@overload(borrowed, inline="always")
def _borrowed_ol(a):  # no annotations: numba compares them with the implementation's
    if isinstance(a, types.Array):
        return lambda a: _borrow(a)
    return None


def view(a: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """``a[lo:hi]`` of a 1-D contiguous array, borrowed; an ordinary slice in Python.

    Compiled, the view is built directly (data pointer ``+ lo``, size ``hi − lo``, no meminfo
    like :func:`borrowed`), without numba's normalisation of the two bounds (wraparound of
    negative values, clamping to ``[0, a.size]``), which the family functions would otherwise
    pay for each of the ~15 views of every law evaluation.  The caller guarantees
    ``0 ≤ lo ≤ hi ≤ a.size`` (the family functions take the bounds from the packed layout,
    which the packer sizes), and the view must not outlive ``a``.
    """
    return a[lo:hi]


@intrinsic
def _view(typingctx: Any, arr: types.Type, lo: types.Type, hi: types.Type) -> Any:
    """The view ``arr[lo:hi]`` of a 1-D C-contiguous array (see :func:`view`)."""
    if not (isinstance(arr, types.Array) and arr.ndim == 1 and arr.layout == "C"
            and isinstance(lo, types.Integer) and isinstance(hi, types.Integer)):
        return None

    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        src = context.make_array(sig.args[0])(context, builder, args[0])
        start = context.cast(builder, args[1], sig.args[1], types.intp)
        stop = context.cast(builder, args[2], sig.args[2], types.intp)
        size = builder.sub(stop, start)
        out = context.make_array(sig.return_type)(context, builder)
        context.populate_array(out, data=builder.gep(src.data, [start]),
                               shape=cgutils.pack_array(builder, [size]),
                               strides=src.strides, itemsize=src.itemsize, meminfo=None)
        return out._getvalue()

    return arr(arr, lo, hi), codegen


@overload(view, inline="always", jit_options={"_nrt": True})
def _view_ol(a, lo, hi):  # no annotations: numba compares them with the implementation's
    if isinstance(a, types.Array) and a.ndim == 1 and a.layout == "C":
        return lambda a, lo, hi: _view(a, lo, hi)
    return None


def small_index(i: int) -> int:
    """A packed size or offset, declared to lie in ``[0, 2**31)``; ``i`` itself in Python.

    numba cannot know that an integer read from ``ip`` at run time is non-negative, so every
    array access indexed by it (or by a sum of such values) carries a negative-index
    wraparound, and every slice bounded by it a normalisation of both bounds.  Compiled, this
    returns ``i & (2**31 - 1)`` (one ``and``; no effect on the packer's sizes and offsets,
    which are far smaller), from which LLVM knows the sign bit of everything derived from it
    by additions and small multiples and drops those checks.  The family functions apply it
    once per evaluation, where they read their layout from ``ip``.
    """
    return i


@intrinsic
def _small_index(typingctx: Any, i: types.Type) -> Any:
    """``i & (2**31 - 1)`` for a 64-bit integer ``i`` (see :func:`small_index`)."""
    if not isinstance(i, types.Integer) or i.bitwidth != 64:
        return None

    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        return builder.and_(args[0], args[0].type(2**31 - 1))

    return i(i), codegen


@overload(small_index, inline="always")
def _small_index_ol(i):  # no annotations: numba compares them with the implementation's
    if isinstance(i, types.Integer) and i.bitwidth == 64:
        return lambda i: _small_index(i)
    return None


def runtime_flag(b: bool) -> bool:
    """``b`` as a run-time boolean for numba's typing; ``b`` itself in Python.

    numba compiles a separate copy of a function for every *literal* argument it is called
    with (``f(x, False)`` and ``f(x, True)`` are two compilations of ``f`` and of everything
    it calls), which doubled or tripled the compile time of the family functions.  Passing
    ``runtime_flag(False)`` types the argument as a plain ``bool``: one compilation, while
    LLVM still folds the constant once the call is inlined, so the machine code is the same.
    """
    return b


@intrinsic
def _runtime_flag(typingctx: Any, b: types.Type) -> Any:
    if not isinstance(types.unliteral(b), types.Boolean):
        return None

    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        return context.cast(builder, args[0], sig.args[0], types.boolean)

    return types.boolean(b), codegen


@overload(runtime_flag, inline="always")
def _runtime_flag_ol(b):  # no annotations: numba compares them with the implementation's
    if isinstance(types.unliteral(b), types.Boolean):
        return lambda b: _runtime_flag(b)
    return None
