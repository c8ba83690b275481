"""Reference signals with exact first and second derivatives.

Every reference is described by an integer *kind* and a flat float64 parameter block, so the
compiled closed loop can evaluate it without Python objects.  The Python classes at the bottom
build those blocks from readable arguments and offer a convenience :meth:`evaluate`.

Kinds
-----
``SINUSOIDS`` (0)
    ``y = offset + Σ_k a_k sin(ω_k t + φ_k)``; block ``[offset, n, a_1, ω_1, φ_1, …]``.
    P1 case 1 (``−0.2 cos 3πt + 0.2``), P1 case 2 (``0.5(sin t + sin 0.5t)``) and the three
    references of P2 (§3.6) are all of this kind.
``STEP`` (1)
    ``y = y0`` for ``t < t0`` and ``y = amplitude`` for ``t ≥ t0``; block ``[amplitude, t0, y0]``.
``PIECEWISE_LINEAR`` (2)
    Linear interpolation through breakpoints, constant outside; block
    ``[n, t_1..t_n, y_1..y_n]``.  ``ẏ`` is the right-hand slope at inner corners, the last
    piece's slope at ``t_n`` (the last piece is closed) and ``0`` after it; ``ÿ = 0`` (the
    corners have no second derivative).  P1's trapezoid (eq. 71) is :func:`chen2016_trapezoid`.
``EXPR`` (3)
    An expression of ``t`` written by the user (``y_d = "0.5*(sin(t) + sin(0.5*t))"``), with
    ``ẏ`` and ``ÿ`` derived symbolically (:mod:`dynsurf.plants.analysis`); it is compiled
    like a plant (:mod:`dynsurf.plants.codegen`) and called by address
    (:func:`reference_at`); block: the expression's parameter values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dynsurf.core.fnptr import REF, call_plant
from dynsurf.core.hot import njit_norc

SINUSOIDS = 0
STEP = 1
PIECEWISE_LINEAR = 2
EXPR = 3


# Hot path of the closed loops: inlined by LLVM (forceinline) and compiled without reference
# counting (_nrt=False; numba then refuses allocations and returned views), see
# docs/performance.md.
@njit_norc
def reference_eval(kind: int, t: float, rp: np.ndarray, out: np.ndarray) -> None:
    """Write ``y_d(t)``, ``ẏ_d(t)`` and ``ÿ_d(t)`` into ``out[0:3]``.

    Parameters
    ----------
    kind : int
        One of :data:`SINUSOIDS`, :data:`STEP`, :data:`PIECEWISE_LINEAR`.
    t : float
        Time in seconds.
    rp : ndarray
        The reference's parameter block (see the module docstring).
    out : ndarray
        At least three entries; receives ``(y, ẏ, ÿ)``.
    """
    if kind == SINUSOIDS:
        y = rp[0]
        y1 = 0.0
        y2 = 0.0
        n = int(rp[1])
        for k in range(n):
            a = rp[2 + 3 * k]
            w = rp[3 + 3 * k]
            ph = rp[4 + 3 * k]
            arg = w * t + ph
            sn = math.sin(arg)
            y += a * sn
            y1 += a * w * math.cos(arg)
            y2 -= a * w * w * sn
        out[0] = y
        out[1] = y1
        out[2] = y2
    elif kind == STEP:
        out[0] = rp[0] if t >= rp[1] else rp[2]
        out[1] = 0.0
        out[2] = 0.0
    else:  # PIECEWISE_LINEAR
        n = int(rp[0])
        ts = rp[1 : 1 + n]
        ys = rp[1 + n : 1 + 2 * n]
        out[2] = 0.0
        if t < ts[0]:
            out[0] = ys[0]
            out[1] = 0.0
            return
        if t > ts[n - 1]:
            out[0] = ys[n - 1]
            out[1] = 0.0
            return
        # the last piece is closed at its right end (P1 eq. 71 defines y_d on [0, 20] s):
        # at t = t_n the slope is the last piece's, not the constant continuation's 0
        i = 0
        while i < n - 2 and t >= ts[i + 1]:
            i += 1
        slope = (ys[i + 1] - ys[i]) / (ts[i + 1] - ts[i])
        out[0] = ys[i] + slope * (t - ts[i])
        out[1] = slope


@njit_norc
def reference_at(kind: int, fn: int, t: float, rp: np.ndarray, out: np.ndarray) -> None:
    """``(y_d, ẏ_d, ÿ_d)`` at ``t`` into ``out[0:3]``; ``fn`` is the address of an ``EXPR``."""
    if kind == EXPR:
        call_plant(fn, REF, t, rp, rp, rp, out)
    else:
        reference_eval(kind, t, rp, out)


class Reference:
    """Base class: a reference knows its kind code and its parameter block."""

    kind: int = -1

    def block(self) -> np.ndarray:
        """Return the flat float64 parameter block the compiled code reads."""
        raise NotImplementedError

    #: The compiled function of an ``EXPR`` reference (``None`` for the built-in kinds).
    function: object = None

    def function_address(self) -> int:
        """Address of :attr:`function` (0 for the built-in kinds)."""
        return int(getattr(self.function, "address", 0))

    def evaluate(self, t: float | np.ndarray) -> np.ndarray:
        """Evaluate ``(y, ẏ, ÿ)`` at one time or an array of times.

        Returns
        -------
        ndarray
            Shape ``(3,)`` for a scalar ``t``, ``(3, len(t))`` for an array.
        """
        rp = self.block()
        ts = np.atleast_1d(np.asarray(t, dtype=float))
        res = np.empty((3, ts.size))
        buf = np.empty(3)
        fn = self.function_address()
        for i, ti in enumerate(ts):
            reference_at(self.kind, fn, float(ti), rp, buf)
            res[:, i] = buf
        return res[:, 0] if np.ndim(t) == 0 else res


@dataclass(frozen=True)
class Sinusoids(Reference):
    """Sum of sinusoids ``offset + Σ a sin(ω t + φ)``.

    Parameters
    ----------
    terms : list of (amplitude, omega, phase)
        ``omega`` in rad/s, ``phase`` in rad.  A cosine is a sine with phase ``π/2``.
    offset : float
        Constant added to the sum.

    Examples
    --------
    >>> ref = Sinusoids([(-0.2, 3 * math.pi, math.pi / 2)], offset=0.2)  # P1 case 1
    >>> round(float(ref.evaluate(0.0)[0]), 12)
    0.0
    """

    terms: list[tuple[float, float, float]] = field(default_factory=list)
    offset: float = 0.0
    kind: int = SINUSOIDS

    def block(self) -> np.ndarray:
        vals = [self.offset, float(len(self.terms))]
        for a, w, ph in self.terms:
            vals += [a, w, ph]
        return np.asarray(vals, dtype=float)


@dataclass(frozen=True)
class Step(Reference):
    """Step from ``y0`` to ``amplitude`` at ``t0`` (``y = amplitude`` for ``t ≥ t0``)."""

    amplitude: float = 1.0
    t0: float = 0.0
    y0: float = 0.0
    kind: int = STEP

    def block(self) -> np.ndarray:
        return np.array([self.amplitude, self.t0, self.y0], dtype=float)


@dataclass(frozen=True)
class PiecewiseLinear(Reference):
    """Piecewise-linear reference through ``(times[i], values[i])``, constant outside.

    Raises
    ------
    ValueError
        If fewer than two points are given, the lengths differ or the times do not increase.
    """

    times: tuple[float, ...] = (0.0, 1.0)
    values: tuple[float, ...] = (0.0, 0.0)
    kind: int = PIECEWISE_LINEAR

    def __post_init__(self) -> None:
        if len(self.times) != len(self.values):
            raise ValueError(
                f"reference.times and reference.values must have the same length "
                f"(got {len(self.times)} and {len(self.values)})"
            )
        if len(self.times) < 2:
            raise ValueError("reference.times needs at least 2 breakpoints")
        if any(b <= a for a, b in zip(self.times, self.times[1:], strict=False)):
            raise ValueError("reference.times must be strictly increasing")

    def block(self) -> np.ndarray:
        return np.asarray([len(self.times), *self.times, *self.values], dtype=float)


def chen2016_trapezoid() -> PiecewiseLinear:
    """P1's trapezoidal wave (eq. 71) on [0, 20] s, peak ±10 rad, slopes ±5 rad/s.

    The breakpoints are those of spec §2.2; continuity at every corner is what made the
    reconstruction of the garbled cases unambiguous.
    """
    return PiecewiseLinear(
        times=(0.0, 2.0, 4.0, 6.0, 10.0, 12.0, 16.0, 18.0, 20.0),
        values=(0.0, 0.0, 10.0, 10.0, -10.0, -10.0, 10.0, 10.0, 0.0),
    )


@dataclass(frozen=True)
class ExprReference(Reference):
    """A reference written as an expression of ``t`` (kind :data:`EXPR`).

    Parameters
    ----------
    function : CompiledPlant
        The compiled ``(y, ẏ, ÿ)`` of the expression (:func:`dynsurf.plants.analysis
        .compiled_reference`).
    values : tuple of float
        The expression's parameter values (its block).
    """

    function: object = None
    values: tuple[float, ...] = ()
    kind: int = EXPR

    def block(self) -> np.ndarray:
        return np.asarray(self.values if self.values else [0.0], dtype=float)
