"""Plants are data: see :mod:`dynsurf.plants` (expression plants, compiled by address).

The spring–mass–damper (P1 eqs. 65–66) and the flexible joint (P1 eqs. 67–69) are
expression plants in the scenario files ``chen2016/*.toml``; P2's eq. 60 plant is the
strict-feedback expression plant of ``liu2016/mimo3.toml``.  This module only keeps the
closed form of the flexible joint's ``ż_4 = a_1(z) + b_1 v`` (P1 eq. 69), used by the tests
of the Lie-derivative coordinates.
"""

from __future__ import annotations

import math

import numpy as np


def flexible_joint_a1_b1(z: np.ndarray, mgl: float, inertia: float, jm: float,
                         kj: float) -> tuple[float, float]:
    """``a_1(z)`` and ``b_1`` of P1 eq. 69 (``ż_4 = a_1 + b_1 v``), for tests and analysis."""
    a1 = (mgl / inertia) * math.sin(z[0]) * (z[1] ** 2 - kj / jm) - (
        (mgl / inertia) * math.cos(z[0]) + kj / jm + kj / inertia
    ) * z[2]
    return a1, kj / (inertia * jm)
