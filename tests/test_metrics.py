"""Metric definitions (spec §1.5) on signals whose integrals are known in closed form."""

import math

import numpy as np
import pytest

from dynsurf import metrics as M

T = np.linspace(0.0, 2 * math.pi, 200001)


def test_iae_ise_itae_rms_of_a_sine():
    e = np.sin(T)
    assert M.iae(T, e) == pytest.approx(4.0, rel=1e-8)  # ∫|sin| over a period
    assert M.ise(T, e) == pytest.approx(math.pi, rel=1e-8)
    assert M.itae(T, e) == pytest.approx(4 * math.pi, rel=1e-8)  # π + 3π
    assert M.rms(T, e) == pytest.approx(1 / math.sqrt(2), rel=1e-8)
    assert M.max_abs(e) == pytest.approx(1.0, abs=1e-9)


def test_isde_removes_the_mean():
    e = 3.0 + np.sin(T)
    # ∫(e − ē)² = ∫sin² = π although ∫e² = 9·2π + π
    assert M.isde(T, e) == pytest.approx(math.pi, rel=1e-7)
    assert M.ise(T, e) == pytest.approx(19 * math.pi, rel=1e-7)


def test_iav_isdv_are_the_same_functionals_of_v():
    v = -2.0 + 0.5 * np.cos(T)
    assert M.iav(T, v) == pytest.approx(2.0 * 2 * math.pi, rel=1e-8)  # v < 0 throughout
    assert M.isdv(T, v) == pytest.approx(0.25 * math.pi, rel=1e-7)


def test_windowed_rms():
    t = np.linspace(0.0, 15.0, 150001)
    e = np.where(t < 10.0, 5.0, 0.1)
    assert M.rms(t, e, t_start=10.0) == pytest.approx(0.1, rel=1e-9)


def test_trapezoid_on_a_linear_signal_is_exact():
    t = np.array([0.0, 0.5, 2.0])
    x = np.array([1.0, 2.0, 5.0])  # x = 1 + 2t
    assert M.iae(t, x) == pytest.approx(2.0 + 4.0, abs=1e-15)


def test_bad_input_is_a_clear_error():
    with pytest.raises(ValueError, match="equal length"):
        M.iae(np.arange(3.0), np.arange(4.0))


# ----------------------------------------------------------------------------- online rule
def _online(f, t_end: float, n: int, t_window: float = math.inf) -> np.ndarray:
    """The online accumulator over ``n`` steps with exact stage values of ``f``."""
    from dynsurf.core.layout import ACC_SIZE

    acc = np.zeros(ACC_SIZE)
    M.acc_start(acc, f(0.0))
    h = t_end / n
    for k in range(n):
        t0, t1 = k * h, (k + 1) * h
        M.acc_step(acc, t0, t1, f(t0), f(t0 + 0.5 * h), f(t1), f(t1), t_window)
    return acc


def test_online_rule_is_exact_for_a_quadratic_crossing_zero_twice_in_one_step():
    from dynsurf.core.layout import ACC_ABS, ACC_INT, ACC_TABS

    def f(t):
        return (t - 0.25) * (t - 0.6)  # roots 0.25, 0.6 inside the one step [0, 1]

    acc = _online(f, 1.0, 1)
    # closed forms: F(t) = t³/3 − 0.425 t² + 0.15 t
    F = lambda t: t**3 / 3 - 0.425 * t**2 + 0.15 * t  # noqa: E731
    G = lambda t: t**4 / 4 - 0.85 * t**3 / 3 + 0.075 * t**2  # ∫ t f  # noqa: E731
    assert acc[ACC_INT] == pytest.approx(F(1.0), abs=1e-15)
    iabs = abs(F(0.25)) + abs(F(0.6) - F(0.25)) + abs(F(1.0) - F(0.6))
    itabs = abs(G(0.25)) + abs(G(0.6) - G(0.25)) + abs(G(1.0) - G(0.6))
    assert acc[ACC_ABS] == pytest.approx(iabs, abs=1e-15)
    assert acc[ACC_TABS] == pytest.approx(itabs, abs=1e-15)


@pytest.mark.parametrize("key", ["int", "iabs", "isq", "itabs"])
def test_online_rule_is_fourth_order_through_sign_changes(key):
    # sign changes fall at arbitrary points inside steps; the kinks of |x| must not cost order
    f = lambda t: math.sin(3.1 * t + 0.4) + 0.3  # noqa: E731
    t_end = 7.0
    fine = M.from_acc(_online(f, t_end, 20000), t_end)[key]
    errs = [abs(M.from_acc(_online(f, t_end, n), t_end)[key] - fine) for n in (40, 80, 160)]
    orders = [math.log2(errs[i] / errs[i + 1]) for i in range(2)]
    assert all(o > 3.6 for o in orders), (errs, orders)
    # the trapezoid rule over the same points is second order only
    trap = []
    for n in (80, 160):
        tt = np.linspace(0.0, t_end, n + 1)
        trap.append(abs(M.from_acc(M.accumulate(tt, np.array([f(t) for t in tt])),
                                   t_end)[key] - fine))
    assert math.log2(trap[0] / trap[1]) < 2.5 and trap[1] > 10 * errs[2]


def test_online_rule_window_and_max():
    from dynsurf.core.layout import ACC_MAX

    acc = _online(lambda t: 5.0 if t < 10.0 else 0.1, 15.0, 150, t_window=10.0)
    assert M.from_acc(acc, 15.0)["rms_window"] == pytest.approx(0.1, rel=1e-12)
    assert acc[ACC_MAX] == 5.0
