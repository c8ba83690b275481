"""MIMO plants of P2 (eq. 1 with arbitrary coupling, eq. 60): hand values and cross-checks."""

import math

import numpy as np
import pytest

from dynsurf.blocks.plants_mimo import (
    COUPLED_TERMS,
    LIU2016_EQ60,
    eq60_as_terms,
    eq60_block,
    mimo_deriv,
    mimo_f,
    mimo_gd,
    pack_terms,
    var_code,
)

RNG = np.random.default_rng(3)


def _deriv(kind, pp, t, x, u):
    nx = x.size
    g, d, f, dx = np.zeros(nx), np.zeros(nx), np.zeros(nx), np.zeros(nx)
    mimo_gd(kind, t, x, pp, g, d)
    mimo_deriv(kind, t, x, u, pp, g, d, f, dx)
    return dx, g, d, f


def test_eq60_hand_values():
    # eq. 60 at x11 = π/2, x21 = π/6, x31 = 0, x_j2 = (0.1, 0.2, 0.3), u = (1, 2, 3):
    x = np.array([math.pi / 2, 0.1, math.pi / 6, 0.2, 0.0, 0.3])
    u = np.array([1.0, 2.0, 3.0])
    dx, g, d, _ = _deriv(LIU2016_EQ60, eq60_block(), 0.0, x, u)
    s2, c2 = 0.5, math.sqrt(3) / 2
    f12 = 20 * 1 - 8 * 1 * 0 + 8 * s2 * c2
    f22 = 20 * s2 - 10.6 * s2 * c2 + 5.3 * 0 + 5.3 * 0
    f32 = 0 - 0 + 5.3 * s2 * c2
    assert dx[0] == pytest.approx(0.1)  # ẋ11 = x12 (f = 0, g = 1)
    assert dx[1] == pytest.approx(f12 + 0.1 * 1.0 + 1.0 * 1.0)
    assert dx[2] == pytest.approx(0.2)
    assert dx[3] == pytest.approx(f22 + 0.5 * s2 + 0.7 * 2.0)
    assert dx[4] == pytest.approx(0.3)
    assert dx[5] == pytest.approx(f32 + 0.0 + 1.2 * 3.0)
    np.testing.assert_array_equal(g, [1, 1, 1, 0.7, 1, 1.2])
    np.testing.assert_allclose(d, [0, 0.1, 0, 0.5 * s2, 0, 0.0], atol=1e-15)


def test_eq60_builtin_equals_its_term_form():
    orders, f, g, d = eq60_as_terms()
    pp_terms = pack_terms(orders, f, g, d)
    pp_eq60 = eq60_block()
    for _ in range(20):
        x = RNG.uniform(-3, 3, 6)
        u = RNG.uniform(-5, 5, 3)
        t = RNG.uniform(0, 15)
        a = _deriv(LIU2016_EQ60, pp_eq60, t, x, u)
        b = _deriv(COUPLED_TERMS, pp_terms, t, x, u)
        for ya, yb in zip(a, b, strict=True):
            np.testing.assert_allclose(ya, yb, rtol=1e-13, atol=1e-13)


def test_term_factors_and_powers():
    # one subsystem of order 1 with ẋ = 2 t² x − 0.5 tanh(3u + 1)·|x| + exp(−x) , g = cos x
    orders = [1]
    f = [[(2.0, [("id", "t", 1.0, 0.0, 2), ("id", "x1_1", 1.0, 0.0, 1)]),
          (-0.5, [("tanh", "u1", 3.0, 1.0, 1), ("abs", "x1_1", 1.0, 0.0, 1)]),
          (1.0, [("exp", "x1_1", -1.0, 0.0, 1)])]]
    g = [[(1.0, [("cos", "x1_1", 1.0, 0.0, 1)])]]
    d = [[]]
    pp = pack_terms(orders, f, g, d)
    t, xv, uv = 0.7, -0.4, 0.3
    dx, gg, dd, ff = _deriv(COUPLED_TERMS, pp, t, np.array([xv]), np.array([uv]))
    f_hand = 2 * t ** 2 * xv - 0.5 * math.tanh(3 * uv + 1) * abs(xv) + math.exp(-xv)
    assert ff[0] == pytest.approx(f_hand, rel=1e-14)
    assert gg[0] == pytest.approx(math.cos(xv)) and dd[0] == 0.0
    assert dx[0] == pytest.approx(f_hand + math.cos(xv) * uv, rel=1e-14)  # last state: g·u


def test_state_layout_and_chain_structure():
    # m = 2, orders (3, 1): ẋ_{1,1} = g x_{1,2}, ẋ_{1,2} = g x_{1,3}, ẋ_{1,3} = g u_1, ẋ_2 = g u_2
    orders = [3, 1]
    gains = [[(2.0, [])], [(3.0, [])], [(4.0, [])], [(5.0, [])]]
    pp = pack_terms(orders, [[], [], [], []], gains, [[], [], [], []])
    x = np.array([1.0, 2.0, 3.0, 4.0])
    u = np.array([10.0, 20.0])
    dx, *_ = _deriv(COUPLED_TERMS, pp, 0.0, x, u)
    np.testing.assert_array_equal(dx, [2 * 2.0, 3 * 3.0, 4 * 10.0, 5 * 20.0])
    # a longer array (the closed-loop state) may be passed: only x[0:nx] is read
    xl = np.r_[x, 99.0, 98.0]
    f = np.zeros(4)
    mimo_f(COUPLED_TERMS, 0.0, xl, u, pp, f)
    np.testing.assert_array_equal(f, 0.0)


def test_var_codes():
    assert var_code("t", [2, 3]) == -1
    assert var_code("x1_2", [2, 3]) == 1
    assert var_code("x2_3", [2, 3]) == 4
    assert var_code("u2", [2, 3]) == 6
    for bad in ("x3_1", "x1_3", "u3", "y1", "x1", "x_1"):
        with pytest.raises(ValueError, match="unknown variable"):
            var_code(bad, [2, 3])


def test_pack_terms_refusals():
    with pytest.raises(ValueError, match="g and d may depend on t and x only"):
        pack_terms([1], [[]], [[(1.0, [("id", "u1", 1.0, 0.0, 1)])]], [[]])
    with pytest.raises(ValueError, match="fn must be one of"):
        pack_terms([1], [[(1.0, [("log", "x1_1", 1.0, 0.0, 1)])]], [[(1.0, [])]], [[]])
    with pytest.raises(ValueError, match="power must be"):
        pack_terms([1], [[(1.0, [("id", "x1_1", 1.0, 0.0, 0)])]], [[(1.0, [])]], [[]])
    with pytest.raises(ValueError, match="one term list per state"):
        pack_terms([2], [[]], [[], []], [[], []])
    with pytest.raises(ValueError, match="plant.coefficients"):
        eq60_block(coefficients=[1.0] * 9)
