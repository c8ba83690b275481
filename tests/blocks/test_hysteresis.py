"""Tests of the backlash-like hysteresis block (P2 eqs. 2-3, spec §3.2, §3.9)."""

import math

import numpy as np
import pytest
from numba import njit
from scipy.integrate import quad, solve_ivp

from dynsurf.blocks.hysteresis import (
    RK4_REAL_STABILITY_LIMIT,
    backlash_ode_step,
    backlash_ode_step_ok,
    backlash_ode_stiffness,
    backlash_rate,
    backlash_step,
    check_ode_step,
    hysteresis_bound,
    validate_hysteresis,
)

# P2 simulation values (spec §3.6)
C, XI, B = 3.1635, 5.0, 0.345


def test_rate_hand_value():
    # u=1, v=2, vdot=-0.5, c=3, xi=5, B=0.3: 5*0.5*(3*2 - 1) + 0.3*(-0.5) = 12.5 - 0.15 = 12.35
    assert backlash_rate(1.0, 2.0, -0.5, 3.0, 5.0, 0.3) == pytest.approx(12.35, abs=1e-14)
    # vdot = 0: no change whatever u, v
    assert backlash_rate(7.0, -3.0, 0.0, C, XI, B) == 0.0


def test_bound_hand_value_and_sign_convention():
    # (3.1635 - 0.345)/5 = 2.8185/5 = 0.5637
    assert hysteresis_bound(C, XI, B) == pytest.approx(0.5637, abs=1e-15)
    # A long increasing step: u - c v -> -(c - B)/xi (u lags below c v) ...
    u = backlash_step(0.0, 0.0, 20.0, C, XI, B)
    assert u - C * 20.0 == pytest.approx(-0.5637, abs=1e-12)
    # ... and a long decreasing step: u - c v -> +(c - B)/xi.
    u = backlash_step(0.0, 0.0, -20.0, C, XI, B)
    assert u - C * (-20.0) == pytest.approx(0.5637, abs=1e-12)


def test_closed_form_equals_printed_integral_form():
    # P2 eq. 3 as printed: b = (u0 - c v0) e^{-xi (v - v0) s}
    #                         + e^{-xi v s} * int_{v0}^{v} (B - c) e^{xi t s} dt,  u = c v + b.
    # Evaluated here with numerical quadrature, independently of the closed form.
    for u0, v0, v1 in [(0.3, -0.2, 0.7), (-1.0, 1.5, 0.1), (2.0, 0.0, 0.4)]:
        s = math.copysign(1.0, v1 - v0)
        integral, _ = quad(lambda t, s=s: (B - C) * math.exp(XI * t * s), v0, v1)
        b = (u0 - C * v0) * math.exp(-XI * (v1 - v0) * s) + math.exp(-XI * v1 * s) * integral
        assert backlash_step(u0, v0, v1, C, XI, B) == pytest.approx(C * v1 + b, abs=1e-12)


def test_no_motion_keeps_output():
    assert backlash_step(0.123, 0.5, 0.5, C, XI, B) == 0.123
    assert backlash_ode_step(0.123, 0.5, 0.5, 1e-3, C, XI, B) == 0.123


def _exact_ode(ts, v, vdot, u0):
    """Integrate P2 eq. 2 with a tight adaptive solver, restarting at the breakpoints ts."""
    us = [u0]
    for ta, tb in zip(ts[:-1], ts[1:], strict=True):

        def rhs(t, u):
            return [backlash_rate(u[0], v(t), vdot(t), C, XI, B)]

        sol = solve_ivp(rhs, (ta, tb), [us[-1]], method="DOP853", rtol=1e-12, atol=1e-13)
        us.append(sol.y[0, -1])
    return np.array(us)


def test_closed_form_matches_ode_integration_on_sine():
    # v(t) = 2 sin t: monotone on [0, pi/2], [pi/2, 3pi/2], [3pi/2, 5pi/2], ...
    def v(t):
        return 2.0 * math.sin(t)

    def vdot(t):
        return 2.0 * math.cos(t)

    u0 = 0.4
    # breakpoints: the turning points, plus interior points of each monotone segment
    turning = [0.0] + [math.pi / 2 + k * math.pi for k in range(3)]
    pieces = [np.linspace(a, b, 5) for a, b in zip(turning[:-1], turning[1:], strict=True)]
    ts = sorted(set(np.concatenate(pieces)))
    u_ode = _exact_ode(ts, v, vdot, u0)
    # closed form: from the start of the current monotone segment to each point in it
    u_seg, t_seg = u0, 0.0
    for i, t in enumerate(ts):
        u_cf = backlash_step(u_seg, v(t_seg), v(t), C, XI, B)
        assert u_cf == pytest.approx(u_ode[i], abs=1e-9), f"t={t}"
        if any(abs(t - tt) < 1e-15 for tt in turning):
            u_seg, t_seg = u_cf, t


def test_composition_of_steps_equals_single_step():
    rng = np.random.default_rng(1)
    for direction in (+1.0, -1.0):
        v0, u0 = 0.3, -0.7
        v1 = v0 + direction * 1.7
        # irregular monotone partition of [v0, v1], including zero-length steps
        cuts = np.sort(rng.uniform(0.0, 1.0, 200))
        cuts[10] = cuts[11]
        vs = np.concatenate([[v0], v0 + (v1 - v0) * cuts, [v1]])
        u = u0
        for a, b in zip(vs[:-1], vs[1:], strict=True):
            u = backlash_step(u, a, b, C, XI, B)
        assert u == pytest.approx(backlash_step(u0, v0, v1, C, XI, B), abs=1e-12)


def test_boundedness_random_inputs():
    rng = np.random.default_rng(12345)
    bound = hysteresis_bound(C, XI, B)
    for _ in range(20):
        v = rng.uniform(-3.0, 3.0)
        u = rng.uniform(-10.0, 10.0)
        w0 = abs(u - C * v)
        envelope = max(w0, bound)
        for dv in rng.normal(0.0, 1.0, 500) * rng.choice([0.01, 0.3, 5.0], 500):
            v_new = v + dv
            u = backlash_step(u, v, v_new, C, XI, B)
            v = v_new
            assert abs(u - C * v) <= envelope + 1e-12
    # the envelope is attained: a start inside (c-B)/xi goes out to it, not beyond
    u = backlash_step(0.0, 0.0, 50.0, C, XI, B)
    assert abs(u - C * 50.0) <= bound + 1e-12
    assert abs(u - C * 50.0) > bound - 1e-12


def test_periodic_input_closes_loop():
    # v_k = A sin(2 pi k / N) with N divisible by 4, so the extrema are samples and the
    # piecewise-linear input is monotone between samples; v is computed from k mod N so the
    # input sequence is exactly periodic.
    A, N, periods = 2.0, 64, 4
    phase = 2.0 * np.pi * np.arange(N) / N
    v_period = A * np.sin(phase)
    u = np.empty(periods * N + 1)
    u[0] = 1.0  # far from the limit cycle
    v_prev = v_period[0]
    for k in range(1, periods * N + 1):
        v_k = v_period[k % N]
        u[k] = backlash_step(u[k - 1], v_prev, v_k, C, XI, B)
        v_prev = v_k
    # the first period is a transient (first sample differs); later periods repeat
    assert abs(u[N] - u[0]) > 1e-3
    np.testing.assert_allclose(u[2 * N : 3 * N], u[3 * N : 4 * N], rtol=0, atol=1e-9)
    np.testing.assert_allclose(u[N : 2 * N], u[3 * N : 4 * N], rtol=0, atol=1e-9)
    # The loop is a real hysteresis loop: at v = 0 the rising branch (k = 0 mod N, reached
    # after rising by A from -A) sits below the falling branch (k = N/2) by about
    # 2 (c - B)/xi, since each branch has had ~exp(-xi A) = exp(-10) of transient left.
    rise = u[3 * N]
    fall = u[3 * N + N // 2]
    assert rise - fall == pytest.approx(-2.0 * hysteresis_bound(C, XI, B), abs=1e-3)


def _run_ode_and_cf(n, T=2.0 * math.pi):
    """Integrate v = 2 sin t sampled at n + 1 points on [0, T] with both step forms."""
    dt = T / n
    ts = np.linspace(0.0, T, n + 1)
    vs = 2.0 * np.sin(ts)
    u_ode = u_cf = 0.2
    for k in range(n):
        u_ode = backlash_ode_step(u_ode, vs[k], vs[k + 1], dt, C, XI, B)
        u_cf = backlash_step(u_cf, vs[k], vs[k + 1], C, XI, B)
    return u_ode, u_cf


def test_ode_step_converges_to_closed_form():
    # Both integrate the same piecewise-linear input, for which the closed form is exact;
    # the difference is RK4's error, which must shrink as dt is halved (4th order: ~16x).
    errs = []
    for n in (64, 128, 256):
        u_ode, u_cf = _run_ode_and_cf(n)
        errs.append(abs(u_ode - u_cf))
    assert errs[0] > errs[1] > errs[2]
    assert errs[0] / errs[1] > 8.0 and errs[1] / errs[2] > 8.0
    assert errs[2] < 1e-5


def test_ode_step_converges_to_smooth_solution():
    # Against the continuous-time ODE with v = 2 sin t (tight solver). The model is
    # rate-independent and n is a multiple of 4, so the turning points are samples and the
    # piecewise-linear input gives the same exact output: only RK4's error remains.
    T = 2.0 * math.pi
    ts = [0.0, math.pi / 2, 3 * math.pi / 2, T]
    u_true = _exact_ode(ts, lambda t: 2.0 * math.sin(t), lambda t: 2.0 * math.cos(t), 0.2)[-1]
    errs = [abs(_run_ode_and_cf(n, T)[0] - u_true) for n in (64, 128, 256)]
    assert errs[0] > errs[1] > errs[2]
    assert errs[0] / errs[1] > 8.0 and errs[1] / errs[2] > 8.0
    assert errs[2] < 1e-7


def test_rk4_amplification_and_stability_limit():
    # With c = B = 0 the ODE is du/dt = -xi |vdot| u; one RK4 step multiplies u by
    # R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24 with z = -xi |dv| (dt cancels).
    def R(z):
        return 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24

    for dv, dt in [(0.1, 1e-3), (0.5, 0.2), (0.55, 1.0)]:
        z = -XI * dv
        assert backlash_ode_step(1.0, 0.0, dv, dt, 0.0, XI, 0.0) == pytest.approx(R(z), rel=1e-13)
    # the default limit 2.785 is RK4's real-axis interval: |R| <= 1 inside, > 1 just outside
    assert RK4_REAL_STABILITY_LIMIT == 2.785
    assert abs(R(-2.785)) <= 1.0
    assert abs(R(-2.79)) > 1.0
    # stiffness is xi |dv|, independent of dt
    assert backlash_ode_stiffness(0.2, -0.3, 4.0) == pytest.approx(2.0, abs=1e-15)
    assert backlash_ode_step_ok(0.0, 0.5, 5.0)  # 2.5 < 2.785
    assert not backlash_ode_step_ok(0.0, 0.6, 5.0)  # 3.0
    assert not backlash_ode_step_ok(0.0, 0.5, 5.0, 2.0)  # custom limit


def test_ode_step_explodes_beyond_limit_closed_form_does_not():
    # v alternating by +-0.8 per step (xi |dv| = 4 > 2.785): the ODE form blows up, the
    # closed form stays inside its envelope (spec §3.9).
    u_ode = u_cf = 0.0
    v = 0.0
    for k in range(60):
        v_new = 0.8 if k % 2 == 0 else 0.0
        u_ode = backlash_ode_step(u_ode, v, v_new, 1e-3, C, XI, B)
        u_cf = backlash_step(u_cf, v, v_new, C, XI, B)
        v = v_new
    assert abs(u_ode) > 1e6
    assert abs(u_cf - C * v) <= hysteresis_bound(C, XI, B) + 1e-12


def test_check_ode_step():
    assert check_ode_step(0.0, 0.5, 5.0) == pytest.approx(2.5)
    with pytest.raises(ValueError, match=r"= 3 .*limit 2\.785.*backlash_step.*smaller dt"):
        check_ode_step(0.0, -0.6, 5.0)
    with pytest.raises(ValueError, match="limit 1"):
        check_ode_step(0.0, 0.5, 5.0, limit=1.0)
    with pytest.raises(ValueError, match="hysteresis.ode_limit"):
        check_ode_step(0.0, 0.1, 5.0, limit=-1.0)


def test_validate_hysteresis():
    validate_hysteresis(C, XI, B)
    validate_hysteresis(1.0, 1.0, -2.0)  # B may be negative
    for args, field in [
        ((0.0, XI, B), "hysteresis.c"),
        ((-1.0, XI, B), "hysteresis.c"),
        ((math.inf, XI, B), "hysteresis.c"),
        ((C, 0.0, B), "hysteresis.xi"),
        ((C, -1.0, B), "hysteresis.xi"),
        ((C, math.nan, B), "hysteresis.xi"),
        ((C, XI, C), "hysteresis.B"),
        ((C, XI, 4.0), "hysteresis.B"),
        ((C, XI, math.nan), "hysteresis.B"),
    ]:
        with pytest.raises(ValueError, match=field.replace(".", r"\.")):
            validate_hysteresis(*args)
    with pytest.raises(ValueError, match=r"hysteresis\.xi must be finite and > 0 \(got -1\.0\)"):
        validate_hysteresis(C, -1.0, B)


def test_callable_from_jitted_code():
    @njit
    def run(vs, u0):
        u = u0
        for k in range(vs.size - 1):
            if backlash_ode_step_ok(vs[k], vs[k + 1], XI):
                u = backlash_ode_step(u, vs[k], vs[k + 1], 1e-3, C, XI, B)
            else:
                u = backlash_step(u, vs[k], vs[k + 1], C, XI, B)
        return u

    vs = np.array([0.0, 0.1, 2.0, 1.9])
    expected = 0.0
    expected = backlash_ode_step(expected, 0.0, 0.1, 1e-3, C, XI, B)
    expected = backlash_step(expected, 0.1, 2.0, C, XI, B)
    expected = backlash_ode_step(expected, 2.0, 1.9, 1e-3, C, XI, B)
    assert run(vs, 0.0) == pytest.approx(expected, abs=1e-14)
