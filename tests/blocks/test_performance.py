"""Tests of the prescribed-performance block (P2 eqs. 4-9, 11-13, spec §3.3)."""

import math
import warnings

import numpy as np
import pytest
from numba import njit

from dynsurf.blocks.performance import (
    PPC_ABOVE,
    PPC_BELOW,
    PPC_INSIDE,
    PPC_INVALID,
    performance_function,
    ppc_bounds,
    ppc_h,
    ppc_margins,
    ppc_r,
    ppc_S,
    ppc_transform,
    validate_ppc,
)

# subsystem 1 of the P2 study (spec §3.6)
RHO0, RHOINF, L, DELTA = 9.3, 0.35, 2.0, 0.8


def test_performance_function_limits_and_derivative():
    rho, rho_dot = performance_function(0.0, RHO0, RHOINF, L)
    assert rho == RHO0
    # rho_dot(0) = -l (rho0 - rho_inf) = -2 * 8.95 = -17.9
    assert rho_dot == pytest.approx(-17.9, abs=1e-12)
    rho, rho_dot = performance_function(50.0, RHO0, RHOINF, L)
    assert rho == pytest.approx(RHOINF, abs=1e-12)
    assert abs(rho_dot) < 1e-12
    # t = 0.5, l t = 1: rho = 8.95 e^{-1} + 0.35
    rho, _ = performance_function(0.5, RHO0, RHOINF, L)
    assert rho == pytest.approx(8.95 * math.exp(-1.0) + 0.35, rel=1e-15)
    # derivative against a central difference, and monotone decrease
    h = 1e-6
    for t in np.linspace(0.0, 4.0, 17):
        fd = (
            performance_function(t + h, RHO0, RHOINF, L)[0]
            - performance_function(t - h, RHO0, RHOINF, L)[0]
        ) / (2 * h)
        assert performance_function(t, RHO0, RHOINF, L)[1] == pytest.approx(fd, rel=1e-7)
        assert (
            performance_function(t + 0.1, RHO0, RHOINF, L)[0]
            < performance_function(t, RHO0, RHOINF, L)[0]
        )


def test_bounds_by_sign_of_initial_error():
    assert ppc_bounds(1.0, 0.8) == (-0.8, 1.0)
    assert ppc_bounds(0.0, 0.85) == (-0.85, 1.0)  # e(0) = 0 takes the >= 0 branch
    assert ppc_bounds(-0.5, 0.8) == (-1.0, 0.8)
    lo, hi = ppc_bounds(1.0, 1)  # an integer delta still gives floats
    assert isinstance(lo, float) and isinstance(hi, float)


def test_S_hand_values_and_overflow_safety():
    M, Mb = -0.8, 1.0
    assert ppc_S(0.0, M, Mb) == pytest.approx(0.1, abs=1e-15)  # (M + Mb)/2
    # z = ln 3: e^{-z} = 1/3, S = (1 - 0.8/3)/(4/3) = (3 - 0.8)/4 = 0.55
    assert ppc_S(math.log(3.0), M, Mb) == pytest.approx(0.55, abs=1e-15)
    assert ppc_S(-math.log(3.0), M, Mb) == pytest.approx((1.0 - 3 * 0.8) / 4.0, abs=1e-15)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert ppc_S(1000.0, M, Mb) == Mb
        assert ppc_S(-1000.0, M, Mb) == M
        assert ppc_S(math.inf, M, Mb) == Mb
        assert ppc_S(-math.inf, M, Mb) == M
    zs = np.linspace(-40.0, 40.0, 801)
    Ss = np.array([ppc_S(z, M, Mb) for z in zs])
    assert np.all(np.diff(Ss) >= 0.0) and np.all(Ss > M - 1e-15) and np.all(Ss < Mb + 1e-15)


@pytest.mark.parametrize("bounds", [(-0.8, 1.0), (-1.0, 0.8)])
def test_S_and_inverse_round_trip(bounds):
    M, Mb = bounds
    rho = 2.5
    out = np.empty(3)
    for z in np.linspace(-10.0, 10.0, 201):
        e = rho * ppc_S(z, M, Mb)
        assert ppc_transform(e, rho, M, Mb, out) == PPC_INSIDE
        assert out[0] == pytest.approx(z, abs=1e-8)
    for e in np.linspace(rho * M, rho * Mb, 203)[1:-1]:
        assert ppc_transform(e, rho, M, Mb, out) == PPC_INSIDE
        assert rho * ppc_S(out[0], M, Mb) == pytest.approx(e, abs=1e-12)
        # margin: distance to the nearer bound
        assert out[2] == pytest.approx(min(e - rho * M, rho * Mb - e), abs=1e-15)
        assert out[1] > 0.0


def test_transform_hand_values_and_statuses():
    # rho = 2, (M, Mb) = (-0.5, 1): bounds are -1 < e < 2.
    rho, M, Mb = 2.0, -0.5, 1.0
    out = np.empty(3)
    # e = 0.5: margins 1.5 and 1.5, z = ln(1) = 0, r = 2*1.5/(1.5*1.5) = 4/3
    assert ppc_transform(0.5, rho, M, Mb, out) == PPC_INSIDE
    assert out[0] == 0.0
    assert out[1] == pytest.approx(4.0 / 3.0, rel=1e-15)
    assert out[2] == 1.5
    # e = 1: margins 2 and 1, z = ln 2, r = 2*1.5/(2*1) = 1.5, margin 1
    assert ppc_transform(1.0, rho, M, Mb, out) == PPC_INSIDE
    np.testing.assert_allclose(out, [math.log(2.0), 1.5, 1.0], rtol=1e-15)
    # on the lower bound
    assert ppc_transform(-1.0, rho, M, Mb, out) == PPC_BELOW
    assert out[0] == -math.inf and out[1] == math.inf and out[2] == 0.0
    # below: margin = e - rho M = -1.5 + 1 = -0.5
    assert ppc_transform(-1.5, rho, M, Mb, out) == PPC_BELOW
    assert out[2] == -0.5
    # on the upper bound
    assert ppc_transform(2.0, rho, M, Mb, out) == PPC_ABOVE
    assert out[0] == math.inf and out[1] == math.inf and out[2] == 0.0
    # above: margin = rho Mb - e = 2 - 2.5 = -0.5
    assert ppc_transform(2.5, rho, M, Mb, out) == PPC_ABOVE
    assert out[2] == -0.5
    # invalid inputs: flagged, never a silent NaN
    for args in [(math.nan, rho), (0.5, math.nan), (0.5, 0.0), (0.5, -1.0), (math.inf, rho)]:
        assert ppc_transform(args[0], args[1], M, Mb, out) == PPC_INVALID
    assert ppc_transform(0.5, rho, 1.0, -0.5, out) == PPC_INVALID  # swapped asymptotes
    assert np.all(np.isnan(out))


def test_r_is_dz_de_at_fixed_rho():
    # d/de ln((e - rho M)/(rho Mb - e)) = 1/(e - rho M) + 1/(rho Mb - e)
    #   = rho (Mb - M) / ((e - rho M)(rho Mb - e)) = r   (eq. 12)
    rho, M, Mb = 1.7, -1.0, 0.8
    out = np.empty(3)
    h = 1e-6
    for e in np.linspace(-1.6, 1.3, 30):
        assert ppc_transform(e + h, rho, M, Mb, out) == PPC_INSIDE
        zp = out[0]
        ppc_transform(e - h, rho, M, Mb, out)
        zm = out[0]
        assert ppc_r(e, rho, M, Mb) == pytest.approx((zp - zm) / (2 * h), rel=1e-6)
        ppc_transform(e, rho, M, Mb, out)
        assert out[1] == ppc_r(e, rho, M, Mb)


def test_zdot_equals_r_times_ydot_minus_h_along_trajectory():
    # Derivation (eq. 11): with q = e/rho, z = ln((q - M)/(Mb - q)),
    #   dz/dt = (Mb - M)/((q - M)(Mb - q)) * dq/dt,  dq/dt = (de/dt - rho_dot e/rho)/rho,
    #   (q - M)(Mb - q) = (e - rho M)(rho Mb - e)/rho^2,
    # so dz/dt = r (de/dt - rho_dot e/rho) = r (dy/dt - h) with h = yd_dot + rho_dot e/rho,
    # since de/dt = dy/dt - yd_dot. Checked by a central difference of z(t).
    M, Mb = ppc_bounds(1.0, DELTA)

    def y(t):
        return 0.5 * math.sin(2 * math.pi * t) + 2.0 * math.exp(-3.0 * t) * math.cos(5 * t)

    def ydot(t):
        return (
            math.pi * math.cos(2 * math.pi * t)
            - 6.0 * math.exp(-3.0 * t) * math.cos(5 * t)
            - 10.0 * math.exp(-3.0 * t) * math.sin(5 * t)
        )

    def yd(t):
        return 0.5 * math.sin(2 * math.pi * t) - 1.0 + 0.3 * t

    def yd_dot(t):
        return math.pi * math.cos(2 * math.pi * t) + 0.3

    out = np.empty(3)

    def z(t):
        rho, _ = performance_function(t, RHO0, RHOINF, L)
        assert ppc_transform(y(t) - yd(t), rho, M, Mb, out) == PPC_INSIDE
        return out[0]

    dt = 1e-6
    for t in np.linspace(0.0, 1.5, 31):
        rho, rho_dot = performance_function(t, RHO0, RHOINF, L)
        e = y(t) - yd(t)
        zdot_fd = (z(t + dt) - z(t - dt)) / (2 * dt)
        zdot = ppc_r(e, rho, M, Mb) * (ydot(t) - ppc_h(e, rho, rho_dot, yd_dot(t)))
        assert zdot == pytest.approx(zdot_fd, rel=1e-6, abs=1e-8)


def test_h_hand_value():
    # yd_dot + rho_dot e / rho = 0.5 + (-1)(1)/2 = 0
    assert ppc_h(1.0, 2.0, -1.0, 0.5) == 0.0
    assert ppc_h(3.0, 1.5, -2.0, 1.0) == pytest.approx(1.0 - 4.0, abs=1e-15)


def test_margins():
    lo, up = ppc_margins(0.2, 2.0, -0.8, 1.0)
    assert lo == pytest.approx(0.2 + 1.6, abs=1e-15)
    assert up == pytest.approx(2.0 - 0.2, abs=1e-15)


def test_validate_ppc():
    validate_ppc(RHO0, RHOINF, L, DELTA)
    for args, field in [
        ((9.3, 0.0, 2.0, 0.8), "ppc.rho_inf"),
        ((9.3, -0.1, 2.0, 0.8), "ppc.rho_inf"),
        ((9.3, math.nan, 2.0, 0.8), "ppc.rho_inf"),
        ((0.3, 0.35, 2.0, 0.8), "ppc.rho0"),
        ((0.35, 0.35, 2.0, 0.8), "ppc.rho0"),
        ((math.inf, 0.35, 2.0, 0.8), "ppc.rho0"),
        ((9.3, 0.35, 0.0, 0.8), "ppc.l"),
        ((9.3, 0.35, -2.0, 0.8), "ppc.l"),
        ((9.3, 0.35, 2.0, 0.0), "ppc.delta"),
        ((9.3, 0.35, 2.0, 1.0), "ppc.delta"),
        ((9.3, 0.35, 2.0, math.nan), "ppc.delta"),
    ]:
        with pytest.raises(ValueError, match=field.replace(".", r"\.") + " must"):
            validate_ppc(*args)
    with pytest.raises(ValueError, match=r"\(0, 1\) \(got 1\.0\)"):
        validate_ppc(9.3, 0.35, 2.0, 1.0)


def test_callable_from_jitted_code():
    @njit
    def margin_min(ts, es, out):
        worst = np.inf
        for k in range(ts.size):
            rho, _ = performance_function(ts[k], 1.6, 0.1, 1.0)
            lo, hi = ppc_bounds(es[0], 0.8)
            if ppc_transform(es[k], rho, lo, hi, out) != 0:
                return -1.0
            worst = min(worst, out[2])
        return worst

    ts = np.array([0.0, 1.0, 2.0])
    # e(0) < 0: bounds -rho < e < 0.8 rho; rho(0) = 1.6, rho(1) = 1.5 e^{-1} + 0.1
    es = np.array([-0.5, 0.0, 0.05])
    rho2 = 1.5 * math.exp(-2.0) + 0.1
    expected = min(1.6 - 0.5, 0.8 * (1.5 * math.exp(-1.0) + 0.1), 0.8 * rho2 - 0.05)
    assert margin_min(ts, es, np.empty(3)) == pytest.approx(expected, rel=1e-14)
    es[2] = 0.8 * rho2 + 1e-3  # above the upper bound
    assert margin_min(ts, es, np.empty(3)) == -1.0
