"""The decorators of the closed loops' hot, allocation-free compiled functions.

Every block and family function that runs inside the step loop is compiled with
:data:`njit_norc`, or with :data:`njit_outline` where one out-of-line copy is cheaper to
compile than an inlined copy at every call site; they live here, below every block, so that
all of them share one set of options (docs/performance.md, "What made it fast" and "Compile
time").
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

from numba import njit

__all__ = ["keep_out_of_line", "njit_norc", "njit_outline", "out_of_line_names"]

#: ``(module, qualified name)`` of the Python functions compiled out of line.
_OUT_OF_LINE: set[tuple[str, str]] = set()


def _make_njit_norc() -> Callable[[Any], Any]:
    """``njit(cache=True)`` without NRT reference counting and force-inlined, if possible.

    Each array argument or view costs compiled code two atomic reference-count operations;
    in the closed loops they were more than half the run time.  The functions decorated with
    :data:`njit_norc` never allocate and return no view (numba refuses both without NRT), and
    every array they touch is owned by the caller for the whole call, so the counting is not
    needed.  ``forceinline`` lets LLVM inline them into their callers: an array argument is
    seven machine words, so the calls cost more than the arithmetic they carried.  No C
    callback wrapper is built (``no_cfunc_wrapper``): nothing takes these functions' addresses,
    and building it is part of every such compile.  ``_nrt`` is an internal numba
    option: without it the decorator falls back to plain ``njit(cache=True)`` (slower, same
    results).
    """
    return _hot_jit(forceinline=True)


def _hot_jit(**extra: Any) -> Callable[[Any], Any]:
    """``njit(cache=True, _nrt=False, no_cfunc_wrapper=True, **extra)``, or plain
    ``njit(cache=True)`` for a numba without those options."""
    try:
        return njit(cache=True, _nrt=False, no_cfunc_wrapper=True, **extra)
    except (KeyError, TypeError, ValueError):  # pragma: no cover - numba without the option
        return njit(cache=True)


def _install_noinline() -> bool:
    """Make numba declare the functions registered by :func:`keep_out_of_line` ``noinline``.

    numba has no option for it: left to itself, LLVM inlines a family's law evaluation at
    each of its six call sites in the step loop (initial point, sample instant, RK4 stages,
    step end, recorded point), and the LLVM optimisation and code generation of those copies
    dominated the P2 kernel's cold compile.  The hook wraps ``BaseContext.declare_function``
    (numba.core.base), which declares every compiled function in every module; a function
    whose ``(module, qualified name)`` is registered gets LLVM's ``noinline`` attribute.  If
    the hook cannot be installed (a numba without that method) nothing changes but compile
    time: the machine code is the same operations either way, so results are bit-identical.
    """
    try:
        from numba.core import base
        original = base.BaseContext.declare_function
    except (ImportError, AttributeError):  # pragma: no cover - numba internals moved
        warnings.warn("dynsurf: numba's declare_function not found; the family laws are "
                      "inlined (longer first compile, same results)", stacklevel=2)
        return False
    if getattr(original, "_dynsurf_noinline", False):
        return True

    def declare_function(self: Any, module: Any, fndesc: Any) -> Any:
        fn = original(self, module, fndesc)
        if (getattr(fndesc, "modname", None), getattr(fndesc, "qualname", None)) in _OUT_OF_LINE:
            fn.attributes.discard("alwaysinline")
            fn.attributes.add("noinline")
        return fn

    declare_function._dynsurf_noinline = True  # type: ignore[attr-defined]
    base.BaseContext.declare_function = declare_function
    return True


_install_noinline()


def keep_out_of_line(py: Callable[..., Any]) -> Callable[..., Any]:
    """Register the Python function ``py`` to be compiled as a real (never inlined) call."""
    _OUT_OF_LINE.add((py.__module__, py.__qualname__))
    return py


def out_of_line_names() -> list[str]:
    """``module.qualname`` of the functions compiled out of line (for tests and docs)."""
    return sorted(f"{m}.{q}" for m, q in _OUT_OF_LINE)


#: Decorator of the hot, allocation-free functions of the closed loops.
njit_norc = _make_njit_norc()


def njit_outline(py: Callable[..., Any]) -> Any:
    """:data:`njit_norc`'s options, but compiled as one out-of-line function (``noinline``).

    For a family's law evaluation: a few hundred to a few thousand machine instructions,
    called once per RK4 stage, so a call costs well under 1 % of it, while six inlined copies
    dominated the kernel's compile time (docs/performance.md, "Compile time").
    """
    return _hot_jit()(keep_out_of_line(py))
