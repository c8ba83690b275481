"""Linearly parameterised approximators.

P1 uses one sigmoid network with no hidden layer (eq. 20, Remark 1): each input signal
``X_k`` passes through ``φ(X_k) = r1/(r2 + exp(−X_k/r3)) + r4`` and the network output is
``Ŵᵀφ(X)``.  The Gaussian RBF networks of P2 are in :mod:`dynsurf.blocks.rbf`.
"""

from __future__ import annotations

import math

import numpy as np

from dynsurf.core.hot import njit_norc


# Hot path of the closed loops: inlined by LLVM (forceinline) and compiled without reference
# counting (_nrt=False; numba then refuses allocations and returned views), see
# docs/performance.md.
@njit_norc
def sigmoid_basis(x: float, r1: float, r2: float, r3: float, r4: float) -> float:
    """One sigmoid basis value ``r1/(r2 + exp(−x/r3)) + r4`` (P1 eq. 20).

    The minus sign in the exponent is not legible in the paper; the standard sigmoid form is
    used (spec §1.3, tagged inferred).  The exponent is clipped at 700 so that a huge negative
    ``x`` gives the limit ``r4`` rather than an overflow.
    """
    a = -x / r3
    if a > 700.0:
        return r4
    return r1 / (r2 + math.exp(a)) + r4


@njit_norc
def sigmoid_features(xs: np.ndarray, r: np.ndarray, out: np.ndarray) -> None:
    """Apply :func:`sigmoid_basis` elementwise: ``out[k] = φ(xs[k])`` with ``r = (r1..r4)``."""
    for k in range(xs.size):
        out[k] = sigmoid_basis(xs[k], r[0], r[1], r[2], r[3])


@njit_norc
def linear_output(w: np.ndarray, phi: np.ndarray) -> float:
    """Network output ``Ŵᵀφ``."""
    acc = 0.0
    for k in range(w.size):
        acc += w[k] * phi[k]
    return acc
