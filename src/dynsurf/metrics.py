"""Performance metrics as pure functions of sampled signals.

Three quadrature rules feed the same accumulator row (``ACC_*`` in :mod:`dynsurf.core.layout`)
and the same metric definitions (:func:`from_acc`, :func:`tracking_metrics`):

* **online** (:func:`acc_step`), what the compiled engine accumulates at every accepted step:
  the step's integrals of the quadratic through the signal's values at the RK4 stages (start,
  mean of the two midpoint stages, end stage), i.e. the RK4 weights applied to the integrands
  as extra quadrature states (fourth order, like the states).  ``|x|`` and ``t|x|`` are
  integrated exactly piecewise between the quadratic's roots inside the step, so a sign change
  of ``x`` (a kink of ``|x|``) does not lower the order (docs/performance.md, B1);
* **adaptive** (:func:`integrands`, :func:`acc_add`): the compiled Dormand–Prince solver
  integrates the integrands as extra states under its error control;
* **offline** (:func:`acc_update`, :func:`acc_series`), for stored samples only (adaptive
  oracle, results without online accumulators): the trapezoid rule over the samples
  (spec §1.5), second order.

A metric of a recorded run is the online one (``Result.metrics``); recomputing it from the
stored series with the functions below gives the trapezoid value, which differs by the
trapezoid's error (O(dt²)).

Definitions (P1 §Simulations, spec §1.5), over ``[0, T]``::

    IAE  = ∫|e| dt          ISDE = ∫(e − ē)² dt,  ē = (1/T)∫e dt
    IAV  = ∫|v| dt          ISDV = ∫(v − v̄)² dt,  v̄ = (1/T)∫v dt
    ISE  = ∫e² dt           ITAE = ∫t|e| dt       RMS = sqrt(ISE/T)

``ISDE`` and ``ISDV`` use ``∫(x − x̄)² = ∫x² − T x̄²``, exact for both rules because they
are linear and integrate constants exactly.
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
def _abs_quad(a: float, b: float, c: float, t0: float, h: float) -> tuple[float, float]:
    """``(∫₀¹ |p| ds, ∫₀¹ (t0 + h s)|p| ds)`` of ``p(s) = a + b s + c s²``, exactly.

    The interval is split at the roots of ``p`` inside ``(0, 1)``; on each piece the
    antiderivatives ``F = ∫p`` and ``G = ∫(t0 + h s) p`` are evaluated in closed form.
    """
    r1 = 2.0  # roots inside (0, 1), in increasing order; 2.0 = none
    r2 = 2.0
    if c == 0.0 or abs(c) <= 1e-14 * (abs(a) + abs(b)):
        if b != 0.0:
            r = -a / b
            if 0.0 < r < 1.0:
                r1 = r
    else:
        disc = b * b - 4.0 * a * c
        if disc > 0.0:
            sq = math.sqrt(disc)
            qq = -0.5 * (b + sq) if b >= 0.0 else -0.5 * (b - sq)  # no cancellation
            ra = qq / c
            rb = a / qq if qq != 0.0 else 2.0
            lo = min(ra, rb)
            hi = max(ra, rb)
            if 0.0 < lo < 1.0:
                r1 = lo
                if 0.0 < hi < 1.0:
                    r2 = hi
            elif 0.0 < hi < 1.0:
                r1 = hi
    iabs = 0.0
    itabs = 0.0
    f0 = 0.0
    g0 = 0.0
    for k in range(3):
        s1 = r1 if k == 0 else (r2 if k == 1 else 1.0)
        if s1 > 1.0:
            continue
        f1 = s1 * (a + s1 * (b / 2.0 + s1 * c / 3.0))
        g1 = t0 * f1 + h * s1 * s1 * (a / 2.0 + s1 * (b / 3.0 + s1 * c / 4.0))
        iabs += abs(f1 - f0)
        itabs += abs(g1 - g0)
        f0 = f1
        g0 = g1
    return iabs, itabs


@njit(cache=True)
def acc_step(acc: np.ndarray, t0: float, t1: float, x0: float, xm: float, x1: float,
             xa: float, t_window: float) -> None:
    """Add one step ``[t0, t1]`` from the signal's values at the RK4 stages (online rule).

    ``x0``, ``xm``, ``x1`` are the values at the step's start, its midpoint (the mean of the
    two midpoint stages) and its end stage; ``xa`` is the value at the accepted end point
    (for ``max |x|``).  ``∫x`` and ``∫x²`` get the RK4 weights ``(1, 4, 1)/6`` (Simpson);
    ``∫|x|`` and ``∫t|x|`` are the exact integrals of ``|p|`` and ``t|p|``, ``p`` the quadratic
    through the three values — the same weights when ``p`` keeps its sign over the step, and
    a split at its roots when it does not (a kink of ``|x|``), which keeps the fourth order.
    """
    h = t1 - t0
    acc[ACC_INT] += h / 6.0 * (x0 + 4.0 * xm + x1)
    sq = h / 6.0 * (x0 * x0 + 4.0 * xm * xm + x1 * x1)
    acc[ACC_SQ] += sq
    a0 = abs(x0)
    am = abs(xm)
    a1 = abs(x1)
    tm = t0 + 0.5 * h
    # p(s) = x0 + b s + c s², s = (t − t0)/h, through (0, x0), (1/2, xm), (1, x1)
    b = 4.0 * xm - 3.0 * x0 - x1
    c = 2.0 * (x0 + x1) - 4.0 * xm
    same = (x0 > 0.0 and xm > 0.0 and x1 > 0.0) or (x0 < 0.0 and xm < 0.0 and x1 < 0.0)
    if same and c != 0.0:
        sv = -b / (2.0 * c)  # vertex of p: a sign change needs it inside and beyond zero
        if 0.0 < sv < 1.0 and (x0 + 0.5 * b * sv > 0.0) != (x0 > 0.0):
            same = False
    if same or (x0 == 0.0 and xm == 0.0 and x1 == 0.0):
        acc[ACC_ABS] += h / 6.0 * (a0 + 4.0 * am + a1)
        acc[ACC_TABS] += h / 6.0 * (t0 * a0 + 4.0 * tm * am + t1 * a1)
    else:
        iabs, itabs = _abs_quad(x0, b, c, t0, h)
        acc[ACC_ABS] += h * iabs
        acc[ACC_TABS] += h * itabs
    aa = abs(xa)
    if aa > acc[ACC_MAX]:
        acc[ACC_MAX] = aa
    if t0 >= t_window:
        acc[ACC_WIN_SQ] += sq
        acc[ACC_WIN_LEN] += h


#: Number of metric integrands per signal in :func:`integrands` (adaptive solver).
N_INTEGRANDS = 4


@njit(cache=True)
def integrands(t: float, x: float, out: np.ndarray, o: int) -> None:
    """The metric integrands ``x, |x|, x², t|x|`` of a signal value at ``t``, in ``out[o:o+4]``.

    The compiled adaptive solver (:mod:`dynsurf.engine.dopri`) integrates them as extra states
    with error control; :func:`acc_add` turns a step's increments into the accumulator row.
    """
    a = abs(x)
    out[o] = x
    out[o + 1] = a
    out[o + 2] = x * x
    out[o + 3] = t * a


@njit(cache=True)
def acc_add(acc: np.ndarray, q0: np.ndarray, q1: np.ndarray, o: int, t0: float, t1: float,
            xa: float, t_window: float) -> None:
    """Add one step of the integrals of :func:`integrands` (``q1[o:o+4] − q0[o:o+4]``).

    ``xa`` is the signal at the accepted end point (``max |x|``); the window counts the steps
    that start at or after ``t_window`` (the adaptive solver ends a step at ``t_window``).
    """
    acc[ACC_INT] += q1[o] - q0[o]
    acc[ACC_ABS] += q1[o + 1] - q0[o + 1]
    sq = q1[o + 2] - q0[o + 2]
    acc[ACC_SQ] += sq
    acc[ACC_TABS] += q1[o + 3] - q0[o + 3]
    aa = abs(xa)
    if aa > acc[ACC_MAX]:
        acc[ACC_MAX] = aa
    if t0 >= t_window:
        acc[ACC_WIN_SQ] += sq
        acc[ACC_WIN_LEN] += t1 - t0


@njit(cache=True)
def acc_series(t: np.ndarray, x: np.ndarray, t_window: float, acc: np.ndarray) -> None:
    """Run :func:`acc_update` (the trapezoid rule) over a whole sampled signal."""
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
