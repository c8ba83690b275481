"""Saturation, its tanh model and the bound D = v_max(1 − tanh 1) (P1 eqs. 2, 13–15)."""

import math

import numpy as np
import pytest

from dynsurf.blocks.actuators import (
    ONE_MINUS_TANH1,
    saturation,
    saturation_model_bound,
    smooth_saturation,
)


@pytest.mark.parametrize("vmax", [0.5, 14.0, 294.0])
def test_saturation_hand_values(vmax):
    assert saturation(0.3 * vmax, vmax) == 0.3 * vmax
    assert saturation(2 * vmax, vmax) == vmax
    assert saturation(-7 * vmax, vmax) == -vmax
    assert saturation(vmax, vmax) == vmax


def test_model_error_bound_D():
    assert ONE_MINUS_TANH1 == pytest.approx(0.238406, abs=1e-6)  # spec §1.1
    vmax = 14.0
    u = np.linspace(-5 * vmax, 5 * vmax, 200001)
    d = np.array([saturation(x, vmax) - smooth_saturation(x, vmax) for x in u])
    D = saturation_model_bound(vmax)
    assert D == pytest.approx(vmax * (1 - math.tanh(1.0)))
    assert np.max(np.abs(d)) <= D + 1e-12
    # the bound is attained at |u| = v_max, where sat = v_max and g = v_max tanh 1
    assert np.max(np.abs(d)) == pytest.approx(D, rel=1e-6)
    assert abs(u[np.argmax(np.abs(d))]) == pytest.approx(vmax, rel=1e-3)


def test_smooth_model_is_odd_bounded_and_unit_slope_at_zero():
    vmax = 10.0
    assert smooth_saturation(1e-8, vmax) == pytest.approx(1e-8, rel=1e-9)
    assert smooth_saturation(-3.0, vmax) == -smooth_saturation(3.0, vmax)
    assert abs(smooth_saturation(1e6, vmax)) <= vmax
