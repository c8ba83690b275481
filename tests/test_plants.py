"""Plants: the arm's canonical coordinates (P1 eq. 69) against numerical derivatives."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from dynsurf.blocks.plants import (
    CANONICAL_LINEAR,
    FLEXIBLE_JOINT,
    SPRING_MASS_DAMPER,
    flexible_joint_a1_b1,
    plant_canonical,
    plant_deriv,
)

ARM = np.array([5.0, 1.0, 1.0, 40.0])  # MgL, I, J, K (spec §2.2)


def _v(t):
    return 3.0 * math.sin(2.0 * t) + 1.0


def _arm_trajectory():
    dx = np.empty(4)

    def f(t, x):
        plant_deriv(FLEXIBLE_JOINT, t, x, _v(t), ARM, dx)
        return dx.copy()

    t = np.linspace(0.0, 3.0, 3001)
    sol = solve_ivp(f, (0, 3), [0.3, -0.2, 0.1, 0.4], t_eval=t, rtol=1e-12, atol=1e-12,
                    method="DOP853")
    z = np.empty((t.size, 4))
    for i in range(t.size):
        plant_canonical(FLEXIBLE_JOINT, np.ascontiguousarray(sol.y[:, i]), ARM, z[i])
    return t, sol.y.T, z


def test_arm_z_chain_matches_numerical_derivatives():
    t, x, z = _arm_trajectory()
    h = t[1] - t[0]
    for i in range(3):  # ż_i = z_{i+1}
        dz = np.gradient(z[:, i], h, edge_order=2)
        assert np.max(np.abs(dz[2:-2] - z[2:-2, i + 1])) < 1e-4 * (1 + np.max(np.abs(z[:, i + 1])))
    # ż_4 = a_1(z) + b_1 v (eq. 69)
    dz4 = np.gradient(z[:, 3], h, edge_order=2)
    pred = np.array([sum(flexible_joint_a1_b1(z[k], *ARM) * np.array([1.0, _v(t[k])]))
                     for k in range(t.size)])
    assert np.max(np.abs(dz4[2:-2] - pred[2:-2])) < 1e-3 * (1 + np.max(np.abs(pred)))
    # z_1 = q, z_2 = q̇
    assert np.array_equal(z[:, 0], x[:, 0]) and np.array_equal(z[:, 1], x[:, 1])


def test_smd_hand_values():
    pp = np.array([0.5, 2.0, 8.0, 0.1, 2 * math.pi])
    dx = np.empty(2)
    plant_deriv(SPRING_MASS_DAMPER, 0.25, np.array([0.1, -0.3]), 4.0, pp, dx)
    assert dx[0] == -0.3
    # (−k x1 − c x2 + v)/m + E(t) = (−0.8 + 0.6 + 4)/0.5 + 0.1 sin(π/2)
    assert dx[1] == pytest.approx(7.6 + 0.1, abs=1e-14)


def test_canonical_linear_any_order():
    pp = np.array([3.0, 2.0, 1.0, 3.0, 3.0])  # n=3, b=2, a=(1,3,3)
    dx = np.empty(3)
    plant_deriv(CANONICAL_LINEAR, 0.0, np.array([1.0, 2.0, 3.0]), 0.5, pp, dx)
    assert dx.tolist() == [2.0, 3.0, 2.0 * 0.5 - (1.0 + 6.0 + 9.0)]
