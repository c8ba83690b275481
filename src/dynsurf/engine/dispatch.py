"""Family dispatch: the engine calls these, they call the family's closed-loop functions.

Numba cannot cache a compiled function that receives other compiled functions as arguments,
so families are selected by the integer ``ip[IP_FAMILY]`` here.  Adding a family means adding
one branch to each function below.  :mod:`dynsurf.engine.python_plant` builds interpreted
copies of these functions (same code objects, different globals) for plants written in
plain Python.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from dynsurf.engine.layout import FAMILY_CHEN2016, FAMILY_LIU2016, IP_FAMILY
from dynsurf.loops import chen2016 as chen
from dynsurf.loops import liu2016 as liu


@njit(cache=True)
def fam_init(t: float, x: np.ndarray, m: np.ndarray, p: np.ndarray, ip: np.ndarray,
             w: np.ndarray, info: np.ndarray) -> int:
    """Complete the initial state and memory (filters, estimators) at ``t``."""
    f = ip[IP_FAMILY]
    if f == FAMILY_CHEN2016:
        return chen.init(t, x, m, p, ip, w, info)
    elif f == FAMILY_LIU2016:
        return liu.init(t, x, m, p, ip, w, info)
    return chen.init(t, x, m, p, ip, w, info)


@njit(cache=True)
def fam_rhs(t: float, x: np.ndarray, m: np.ndarray, p: np.ndarray, ip: np.ndarray,
            dx: np.ndarray, w: np.ndarray, use_held: bool, info: np.ndarray) -> int:
    """Closed-loop derivative."""
    f = ip[IP_FAMILY]
    if f == FAMILY_CHEN2016:
        return chen.rhs(t, x, m, p, ip, dx, w, use_held, info)
    elif f == FAMILY_LIU2016:
        return liu.rhs(t, x, m, p, ip, dx, w, use_held, info)
    return chen.rhs(t, x, m, p, ip, dx, w, use_held, info)


@njit(cache=True)
def fam_control(t: float, x: np.ndarray, m: np.ndarray, p: np.ndarray, ip: np.ndarray,
                w: np.ndarray, info: np.ndarray) -> int:
    """Sampled timing: compute and hold the control at a sample instant."""
    f = ip[IP_FAMILY]
    if f == FAMILY_CHEN2016:
        return chen.control(t, x, m, p, ip, w, info)
    elif f == FAMILY_LIU2016:
        return liu.control(t, x, m, p, ip, w, info)
    return chen.control(t, x, m, p, ip, w, info)


@njit(cache=True)
def fam_step_end(t: float, x: np.ndarray, m: np.ndarray, p: np.ndarray, ip: np.ndarray,
                 w: np.ndarray, use_held: bool, info: np.ndarray) -> int:
    """Update the step memory after an accepted step ending at ``t``."""
    f = ip[IP_FAMILY]
    if f == FAMILY_CHEN2016:
        return chen.step_end(t, x, m, p, ip, w, use_held, info)
    elif f == FAMILY_LIU2016:
        return liu.step_end(t, x, m, p, ip, w, use_held, info)
    return chen.step_end(t, x, m, p, ip, w, use_held, info)


@njit(cache=True)
def fam_signals(t: float, x: np.ndarray, m: np.ndarray, p: np.ndarray, ip: np.ndarray,
                sig: np.ndarray, w: np.ndarray, use_held: bool, info: np.ndarray) -> int:
    """Recorded signals at an accepted step."""
    f = ip[IP_FAMILY]
    if f == FAMILY_CHEN2016:
        return chen.signals(t, x, m, p, ip, sig, w, use_held, info)
    elif f == FAMILY_LIU2016:
        return liu.signals(t, x, m, p, ip, sig, w, use_held, info)
    return chen.signals(t, x, m, p, ip, sig, w, use_held, info)
