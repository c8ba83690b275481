"""Performance metrics as pure functions of sampled signals.

All integrals use trapezoidal quadrature over the samples (spec §1.5).  They are computed by
one accumulator, :func:`acc_update`, which the compiled engine also calls at every accepted
step; the functions below run the same accumulator over stored arrays, so a metric computed
online during a batch and one computed afterwards from a result agree to the last bit.

Definitions (P1 §Simulations, spec §1.5), over ``[0, T]``::

    IAE  = ∫|e| dt          ISDE = ∫(e − ē)² dt,  ē = (1/T)∫e dt
    IAV  = ∫|v| dt          ISDV = ∫(v − v̄)² dt,  v̄ = (1/T)∫v dt
    ISE  = ∫e² dt           ITAE = ∫t|e| dt       RMS = sqrt(ISE/T)

``ISDE`` and ``ISDV`` use ``∫(x − x̄)² = ∫x² − T x̄²``, exact for the trapezoid rule because it
is linear and integrates constants exactly.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from dynsurf.core.layout import (
    ACC_ABS,
    ACC_INT,
    ACC_MAX,
    ACC_SIZE,
    ACC_SQ,
    ACC_TABS,
    ACC_WIN_LEN,
    ACC_WIN_SQ,
)


@njit(cache=True)
def acc_start(acc: np.ndarray, x0: float) -> None:
    """Reset one accumulator row for a signal starting at ``x0``."""
    for c in range(acc.size):
        acc[c] = 0.0
    acc[ACC_MAX] = abs(x0)


@njit(cache=True)
def acc_update(acc: np.ndarray, t0: float, x0: float, t1: float, x1: float,
               t_window: float) -> None:
    """Add the trapezoid over ``[t0, t1]`` of a signal going from ``x0`` to ``x1``."""
    h = t1 - t0
    acc[ACC_INT] += 0.5 * h * (x0 + x1)
    acc[ACC_ABS] += 0.5 * h * (abs(x0) + abs(x1))
    sq = 0.5 * h * (x0 * x0 + x1 * x1)
    acc[ACC_SQ] += sq
    acc[ACC_TABS] += 0.5 * h * (t0 * abs(x0) + t1 * abs(x1))
    a1 = abs(x1)
    if a1 > acc[ACC_MAX]:
        acc[ACC_MAX] = a1
    if t0 >= t_window:
        acc[ACC_WIN_SQ] += sq
        acc[ACC_WIN_LEN] += h


@njit(cache=True)
def acc_series(t: np.ndarray, x: np.ndarray, t_window: float, acc: np.ndarray) -> None:
    """Run :func:`acc_update` over a whole sampled signal."""
    acc_start(acc, x[0])
    for i in range(t.size - 1):
        acc_update(acc, t[i], x[i], t[i + 1], x[i + 1], t_window)


def accumulate(t: np.ndarray, x: np.ndarray, t_window: float = math.inf) -> np.ndarray:
    """Return the accumulator row of signal ``x`` sampled at times ``t``."""
    t = np.ascontiguousarray(t, dtype=float)
    x = np.ascontiguousarray(x, dtype=float)
    if t.shape != x.shape or t.ndim != 1 or t.size < 2:
        raise ValueError(f"metrics need two 1-D arrays of equal length ≥ 2 (got {t.shape}, "
                         f"{x.shape})")
    acc = np.zeros(ACC_SIZE)
    acc_series(t, x, t_window, acc)
    return acc


def _duration(t: np.ndarray) -> float:
    return float(t[-1] - t[0])


def from_acc(acc: np.ndarray, duration: float) -> dict[str, float]:
    """Turn an accumulator row into named metrics of one signal."""
    mean = acc[ACC_INT] / duration
    out = {
        "int": float(acc[ACC_INT]),
        "iabs": float(acc[ACC_ABS]),
        "isq": float(acc[ACC_SQ]),
        "isd": float(acc[ACC_SQ] - duration * mean * mean),
        "itabs": float(acc[ACC_TABS]),
        "max_abs": float(acc[ACC_MAX]),
        "rms": float(math.sqrt(max(acc[ACC_SQ], 0.0) / duration)),
    }
    wl = acc[ACC_WIN_LEN]
    out["rms_window"] = float(math.sqrt(acc[ACC_WIN_SQ] / wl)) if wl > 0 else math.nan
    return out


def tracking_metrics(acc_e: np.ndarray, acc_v: np.ndarray, duration: float) -> dict[str, float]:
    """The P1 metric set from accumulators of the error ``e`` and the applied input ``v``."""
    me = from_acc(acc_e, duration)
    mv = from_acc(acc_v, duration)
    return {
        "IAE": me["iabs"],
        "ISDE": me["isd"],
        "IAV": mv["iabs"],
        "ISDV": mv["isd"],
        "ISE": me["isq"],
        "ITAE": me["itabs"],
        "max_abs_e": me["max_abs"],
        "RMS_e": me["rms"],
        "max_abs_v": mv["max_abs"],
    }


def iae(t: np.ndarray, e: np.ndarray) -> float:
    """Integrated absolute error ``∫|e| dt``."""
    return from_acc(accumulate(t, e), _duration(t))["iabs"]


def isde(t: np.ndarray, e: np.ndarray) -> float:
    """Integrated square deviation of the error, ``∫(e − ē)² dt`` (mean removed)."""
    return from_acc(accumulate(t, e), _duration(t))["isd"]


def iav(t: np.ndarray, v: np.ndarray) -> float:
    """Integrated absolute (saturated) input ``∫|v| dt``."""
    return iae(t, v)


def isdv(t: np.ndarray, v: np.ndarray) -> float:
    """Integrated square deviation of the input, ``∫(v − v̄)² dt`` (mean removed)."""
    return isde(t, v)


def ise(t: np.ndarray, e: np.ndarray) -> float:
    """Integrated square error ``∫e² dt``."""
    return from_acc(accumulate(t, e), _duration(t))["isq"]


def itae(t: np.ndarray, e: np.ndarray) -> float:
    """Integrated time-weighted absolute error ``∫t|e| dt``."""
    return from_acc(accumulate(t, e), _duration(t))["itabs"]


def max_abs(x: np.ndarray) -> float:
    """``max |x|``."""
    return float(np.max(np.abs(x)))


def rms(t: np.ndarray, e: np.ndarray, t_start: float | None = None) -> float:
    """Root mean square ``sqrt(∫e²/T)``, over ``t ≥ t_start`` if given."""
    if t_start is None:
        return from_acc(accumulate(t, e), _duration(t))["rms"]
    return from_acc(accumulate(t, e, t_start), _duration(t))["rms_window"]
