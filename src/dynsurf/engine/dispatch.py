"""The registry of closed-loop families and their compiled kernels.

numba cannot cache a compiled function that receives other compiled functions as arguments,
and one kernel that branches over every family would compile every family's code on first
use.  So each family gets its own kernel, compiled lazily from the single step-loop source
(:func:`dynsurf.engine.kernel.make_kernel`): adding a family means adding its module to
:data:`FAMILIES`.
"""

from __future__ import annotations

import functools
import importlib
from types import ModuleType
from typing import Any

import numpy as np

from dynsurf.core.layout import FAMILY_CHEN2016, FAMILY_LIU2016, IP_FAMILY, IP_NSW
from dynsurf.engine.kernel import make_kernel

#: family code → (tag, module with init, rhs, control, step_end, signals)
FAMILIES: dict[int, tuple[str, str]] = {
    FAMILY_CHEN2016: ("chen2016", "dynsurf.loops.chen2016"),
    FAMILY_LIU2016: ("liu2016", "dynsurf.loops.liu2016"),
}


def _code(ip: np.ndarray | int) -> int:
    code = int(ip if np.ndim(ip) == 0 else ip[IP_FAMILY])
    if code not in FAMILIES:
        raise ValueError(f"unknown closed-loop family {code} (known: {sorted(FAMILIES)})")
    return code


def family(ip: np.ndarray | int) -> ModuleType:
    """The family module of a packed layout (or of a family code)."""
    return _module(_code(ip))


@functools.cache
def _module(code: int) -> ModuleType:
    return importlib.import_module(FAMILIES[code][1])


def tag(ip: np.ndarray | int) -> str:
    """Short name of the family (used in compiled-function names)."""
    return FAMILIES[_code(ip)][0]


def _kernel(code: int, kinks: bool = False) -> Any:
    return _compiled_kernel(int(code), bool(kinks))


@functools.cache
def _compiled_kernel(code: int, kinks: bool) -> Any:
    return make_kernel(FAMILIES[code][0], family(code), kinks)


def kernel_for(ip: np.ndarray | int) -> Any:
    """The compiled step loop of the family of ``ip`` (compiled on first call, then cached).

    A layout with switching functions to locate (``ip[IP_NSW] > 0``, set by the packer for
    ``simulation.locate_kinks``) gets the kink-locating variant of the loop; a family code
    alone, or any other layout, the plain one.
    """
    kinks = np.ndim(ip) != 0 and int(np.asarray(ip)[IP_NSW]) > 0
    return _kernel(_code(ip), kinks)


def run_kernel(x0: np.ndarray, m0: np.ndarray, p: np.ndarray, ip: np.ndarray,
               *args: Any) -> int:
    """Run the family's compiled kernel; same arguments as the step-loop source."""
    return kernel_for(ip)(x0, m0, p, ip, *args)


# Python-level conveniences (adaptive solver, tests, benchmarks): call a family function of
# the layout ``ip``.  Compiled code never goes through these.
def fam_init(t: float, x: np.ndarray, m: np.ndarray, p: np.ndarray, ip: np.ndarray,
             w: np.ndarray, info: np.ndarray) -> int:
    """The family's ``init``."""
    return family(ip).init(t, x, m, p, ip, w, info)


def fam_rhs(t: float, x: np.ndarray, m: np.ndarray, p: np.ndarray, ip: np.ndarray,
            dx: np.ndarray, w: np.ndarray, use_held: bool, info: np.ndarray) -> int:
    """The family's ``rhs``."""
    return family(ip).rhs(t, x, m, p, ip, dx, w, use_held, info)


def fam_signals(t: float, x: np.ndarray, m: np.ndarray, p: np.ndarray, ip: np.ndarray,
                sig: np.ndarray, w: np.ndarray, use_held: bool, info: np.ndarray) -> int:
    """The family's ``signals``."""
    return family(ip).signals(t, x, m, p, ip, sig, w, use_held, info)
