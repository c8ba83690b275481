"""Property tests (hypothesis) of the blocks' invariants: hysteresis, PPC, saturation models.

Each property follows from the closed forms of the spec (P1 eqs. 2, 13-15; P2 eqs. 3, 5-13)
and would fail for a sign, a factor or a branch written wrongly.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from dynsurf.blocks.actuators import (
    saturation,
    saturation_model_bound,
    smooth_saturation,
)
from dynsurf.blocks.hysteresis import backlash_step, hysteresis_bound
from dynsurf.blocks.performance import (
    PPC_INSIDE,
    ppc_r,
    ppc_S,
    ppc_transform,
)

fin = st.floats(-50.0, 50.0, allow_nan=False, allow_infinity=False)
pos = st.floats(0.05, 20.0, allow_nan=False, allow_infinity=False)
SET = settings(max_examples=200, deadline=None, derandomize=True)


def _hyst_params(b_lo: float = -1.0):
    # P2's class: c > 0, ξ > 0, B < c (spec §3.2); B = c·q with q in [b_lo, 0.999]
    return st.tuples(pos, pos, st.floats(b_lo, 0.999)).map(lambda p: (p[0], p[1], p[0] * p[2]))


# ----------------------------------------------------------------- backlash hysteresis
@SET
@given(_hyst_params(), fin, fin, fin)
def test_backlash_closed_form_is_exact_under_step_splitting(par, u0, v0, v1):
    # the closed form is the exact solution over a monotone move: v0 → v1 in one step must
    # equal v0 → vm → v1 through any intermediate point (P2 eq. 3, spec §3.9)
    c, xi, b = par
    one = backlash_step(u0, v0, v1, c, xi, b)
    for frac in (0.1, 0.5, 0.93):
        vm = v0 + frac * (v1 - v0)
        two = backlash_step(backlash_step(u0, v0, vm, c, xi, b), vm, v1, c, xi, b)
        assert math.isclose(one, two, rel_tol=1e-9, abs_tol=1e-9 * (1 + abs(c * v1)))


@SET
@given(_hyst_params(), st.lists(fin, min_size=2, max_size=30))
def test_backlash_stays_within_its_bound_of_c_v(par, vs):
    # |u − c v| ≤ max(|u0 − c v0|, (c − B)/ξ) for every input sequence (spec §3.2)
    c, xi, b = par
    u, v = c * vs[0], vs[0]
    bound = max(abs(u - c * v), hysteresis_bound(c, xi, b)) * (1 + 1e-12) + 1e-12
    for v1 in vs[1:]:
        u = backlash_step(u, v, v1, c, xi, b)
        v = v1
        assert abs(u - c * v) <= bound * (1 + 1e-9) + 1e-9


@SET
@given(_hyst_params(), fin, fin, st.floats(0.01, 10.0), st.booleans())
def test_backlash_approaches_its_branch_monotonically(par, u0, v0, dv, up):
    # over a monotone move w = u − c v goes monotonically from w0 towards w* = s(B − c)/ξ
    c, xi, b = par
    s_ = 1.0 if up else -1.0
    w_star = s_ * (b - c) / xi
    prev = abs((u0 - c * v0) - w_star)
    for k in range(1, 6):
        v = v0 + s_ * k * dv
        w = backlash_step(u0, v0, v, c, xi, b) - c * v
        gap = abs(w - w_star)
        assert gap <= prev * (1 + 1e-9) + 1e-9 * (1 + abs(c * v))
        prev = gap


@SET
@given(_hyst_params(b_lo=0.5), st.floats(-1.0, 1.0), fin,
       st.floats(0.01, 10.0))
def test_backlash_output_is_monotone_from_inside_its_band(par, where, v0, dv):
    # inside the band |u − c v| ≤ (c − B)/ξ, du/dv = 2B − c ≥ 0 at worst: with B ≥ c/2 the
    # output never moves against the input (B < c/2 does: spec §3.2, docs/plants.md)
    c, xi, b = par
    u0 = c * v0 + where * hysteresis_bound(c, xi, b)
    for s_ in (1.0, -1.0):
        ua = backlash_step(u0, v0, v0 + s_ * dv, c, xi, b)
        ub = backlash_step(u0, v0, v0 + 2 * s_ * dv, c, xi, b)
        tol = 1e-9 * (1 + abs(ua) + abs(u0))
        assert s_ * (ua - u0) >= -tol and s_ * (ub - ua) >= -tol


# ----------------------------------------------------------------- prescribed performance
@SET
@given(st.floats(0.05, 10.0), st.floats(0.05, 0.99), st.booleans(),
       st.floats(0.001, 0.999))
def test_ppc_transform_inverts_S_inside_the_bounds(rho, delta, positive, frac):
    # S(z(e)) = e/ς strictly inside (P2 eqs. 7, 9), and r = ∂z/∂e (eq. 12)
    m_lo, m_hi = (-delta, 1.0) if positive else (-1.0, delta)
    e = rho * (m_lo + frac * (m_hi - m_lo))
    out = np.zeros(3)
    assert ppc_transform(e, rho, m_lo, m_hi, out) == PPC_INSIDE
    z = out[0]
    assert math.isclose(ppc_S(z, m_lo, m_hi), e / rho, rel_tol=1e-9, abs_tol=1e-12)
    h = 1e-7 * rho
    assume(m_lo * rho < e - h and e + h < m_hi * rho)
    zp, zm = np.zeros(3), np.zeros(3)
    ppc_transform(e + h, rho, m_lo, m_hi, zp)
    ppc_transform(e - h, rho, m_lo, m_hi, zm)
    dz = (zp[0] - zm[0]) / (2 * h)
    assert math.isclose(ppc_r(e, rho, m_lo, m_hi), dz, rel_tol=1e-4)
    assert out[1] > 0 and out[2] > 0


@SET
@given(st.floats(-60.0, 60.0), st.floats(-0.99, 0.0), st.floats(0.01, 1.0))
def test_ppc_S_is_increasing_and_bounded(z, m_lo, m_hi):
    s0, s1 = ppc_S(z, m_lo, m_hi), ppc_S(z + 0.5, m_lo, m_hi)
    assert m_lo <= s0 <= m_hi and s1 >= s0


@SET
@given(st.floats(0.05, 10.0), st.floats(0.05, 0.99), st.floats(0.0, 5.0))
def test_ppc_transform_flags_errors_on_or_outside_a_bound(rho, delta, beyond):
    out = np.zeros(3)
    m_lo, m_hi = -delta, 1.0
    assert ppc_transform(rho * m_hi + beyond, rho, m_lo, m_hi, out) != PPC_INSIDE
    assert out[2] <= 0
    assert ppc_transform(rho * m_lo - beyond, rho, m_lo, m_hi, out) != PPC_INSIDE
    assert out[2] <= 0


# ----------------------------------------------------------------- saturation models
@SET
@given(fin, fin, pos)
def test_saturations_are_bounded_monotone_and_odd(u, du, vmax):
    a, b = saturation(u, vmax), saturation(u + abs(du), vmax)
    assert -vmax <= a <= vmax and b >= a
    assert saturation(-u, vmax) == -a
    g, gb = smooth_saturation(u, vmax), smooth_saturation(u + abs(du), vmax)
    assert -vmax <= g <= vmax and gb >= g
    assert smooth_saturation(-u, vmax) == -g


@SET
@given(fin, pos)
def test_tanh_model_error_is_within_D(u, vmax):
    # |sat(u) − g(u)| ≤ D = v_max (1 − tanh 1)   (P1 eqs. 14-15)
    d = abs(saturation(u, vmax) - smooth_saturation(u, vmax))
    assert d <= saturation_model_bound(vmax) * (1 + 1e-12)
