"""The decorator of the closed loops' hot, allocation-free compiled functions.

Every block and family function that runs inside the step loop is compiled with
:data:`njit_norc`; it lives here, below every block, so that all of them share one set of
options (docs/performance.md, "What made it fast").
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from numba import njit

__all__ = ["njit_norc"]


def _make_njit_norc() -> Callable[[Any], Any]:
    """``njit(cache=True)`` without NRT reference counting and force-inlined, if possible.

    Each array argument or view costs compiled code two atomic reference-count operations;
    in the closed loops they were more than half the run time.  The functions decorated with
    :data:`njit_norc` never allocate and return no view (numba refuses both without NRT), and
    every array they touch is owned by the caller for the whole call, so the counting is not
    needed.  ``forceinline`` lets LLVM inline them into their callers: an array argument is
    seven machine words, so the calls cost more than the arithmetic they carried.  ``_nrt`` is
    an internal numba option: without it the decorator falls back to plain
    ``njit(cache=True)`` (slower, same results).
    """
    try:
        return njit(cache=True, forceinline=True, _nrt=False)
    except (KeyError, TypeError, ValueError):  # pragma: no cover - numba without the option
        return njit(cache=True)


#: Decorator of the hot, allocation-free functions of the closed loops.
njit_norc = _make_njit_norc()
