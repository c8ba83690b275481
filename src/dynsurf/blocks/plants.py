"""SISO plants of P1 and a general canonical-form plant, as compiled functions.

A SISO plant here has a state ``x`` (size ``nx``), takes the actuator output ``v`` and exposes
its canonical coordinates ``z = (z_1 … z_n)`` with ``z_1 = y`` and ``z_{i+1} = ż_i`` (P1
eqs. 7–12), which is what the controller of P1 feeds back.

Kinds and parameter blocks
--------------------------
``SPRING_MASS_DAMPER`` (0), P1 eqs. 65–66, ``nx = n = 2``: ``[m, c, k, E_amp, E_omega]``,
    ``ẍ = (−k x − c ẋ + v)/m + E(t)`` with ``E(t) = E_amp sin(E_omega t)``.
``FLEXIBLE_JOINT`` (1), P1 eqs. 67–69, ``nx = n = 4``: ``[MgL, I, J, K]``.
``CANONICAL_LINEAR`` (2), any order: ``[n, b, a_1..a_n]``,
    ``z^(n) = −Σ a_i z_i + b v`` — a chain of integrators for tests and user studies.

A plant written in plain Python is supported by :mod:`dynsurf.engine.python_plant`, which
runs the same closed-loop code with these two functions replaced.
"""

from __future__ import annotations

import math

import numpy as np

from dynsurf.blocks.hot import njit_norc

SPRING_MASS_DAMPER = 0
FLEXIBLE_JOINT = 1
CANONICAL_LINEAR = 2


# Hot path of the closed loops: inlined by LLVM (forceinline) and compiled without reference
# counting (_nrt=False; numba then refuses allocations and returned views), see
# docs/performance.md.
@njit_norc
def plant_deriv(kind: int, t: float, x: np.ndarray, v: float, pp: np.ndarray,
                dx: np.ndarray) -> None:
    """Write ``ẋ = f(t, x, v)`` into ``dx``.

    Parameters
    ----------
    kind : int
        Plant kind code (module docstring).
    t : float
        Time.
    x : ndarray
        Plant state.
    v : float
        Actuator output applied to the plant.
    pp : ndarray
        Plant parameter block.
    dx : ndarray
        Receives the derivative.
    """
    if kind == SPRING_MASS_DAMPER:
        m = pp[0]
        c = pp[1]
        k = pp[2]
        dx[0] = x[1]  # P1 eq. 65
        dx[1] = (-k * x[0] - c * x[1] + v) / m + pp[3] * math.sin(pp[4] * t)  # P1 eq. 65
    elif kind == FLEXIBLE_JOINT:
        mgl = pp[0]
        inertia = pp[1]
        jm = pp[2]
        kj = pp[3]
        dx[0] = x[1]  # P1 eq. 68
        dx[1] = -(mgl / inertia) * math.sin(x[0]) - (kj / inertia) * (x[0] - x[2])
        dx[2] = x[3]
        dx[3] = v / jm + (kj / jm) * (x[0] - x[2])
    else:  # CANONICAL_LINEAR
        n = int(pp[0])
        acc = pp[1] * v
        for i in range(n - 1):
            dx[i] = x[i + 1]
        for i in range(n):
            acc -= pp[2 + i] * x[i]
        dx[n - 1] = acc


@njit_norc
def plant_canonical(kind: int, x: np.ndarray, pp: np.ndarray, z: np.ndarray) -> None:
    """Write the canonical coordinates ``z_1..z_n`` of state ``x`` into ``z``."""
    if kind == FLEXIBLE_JOINT:
        mgl = pp[0]
        inertia = pp[1]
        kj = pp[3]
        z[0] = x[0]  # P1 eq. 69
        z[1] = x[1]
        z[2] = -(mgl / inertia) * math.sin(x[0]) - (kj / inertia) * (x[0] - x[2])
        z[3] = -(mgl / inertia) * x[1] * math.cos(x[0]) - (kj / inertia) * (x[1] - x[3])
    else:  # spring-mass-damper and canonical plants are already in z-coordinates
        for i in range(z.size):
            z[i] = x[i]


def flexible_joint_a1_b1(z: np.ndarray, mgl: float, inertia: float, jm: float,
                         kj: float) -> tuple[float, float]:
    """``a_1(z)`` and ``b_1`` of P1 eq. 69 (``ż_4 = a_1 + b_1 v``), for tests and analysis."""
    a1 = (mgl / inertia) * math.sin(z[0]) * (z[1] ** 2 - kj / jm) - (
        (mgl / inertia) * math.cos(z[0]) + kj / jm + kj / inertia
    ) * z[2]
    return a1, kj / (inertia * jm)
