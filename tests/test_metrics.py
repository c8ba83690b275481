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
