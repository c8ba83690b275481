"""P1's sigmoid basis (eq. 20) and the linear network output."""

import numpy as np
import pytest

from dynsurf.blocks.approximators import linear_output, sigmoid_basis, sigmoid_features


def test_basis_hand_values():
    # r = (1, 5, 5, -0.1): φ(0) = 1/(5+1) - 0.1 = 0.0666…; range (-0.1, 0.1) (spec §1.3)
    assert sigmoid_basis(0.0, 1, 5, 5, -0.1) == pytest.approx(1 / 6 - 0.1, abs=1e-15)
    assert sigmoid_basis(1e4, 1, 5, 5, -0.1) == pytest.approx(0.1, abs=1e-12)
    assert sigmoid_basis(-1e6, 1, 5, 5, -0.1) == pytest.approx(-0.1, abs=1e-12)
    # r = (10, 10, 1, -1): φ(0) = 10/11 - 1 = -0.0909…, range (-1, 0)
    assert sigmoid_basis(0.0, 10, 10, 1, -1) == pytest.approx(10 / 11 - 1, abs=1e-15)
    # a generic point, hand evaluated: 1/(5 + e^{-0.4}) - 0.1
    assert sigmoid_basis(2.0, 1, 5, 5, -0.1) == pytest.approx(1 / (5 + np.exp(-0.4)) - 0.1)


def test_features_and_output():
    r = np.array([1.0, 5.0, 5.0, -0.1])
    x = np.array([0.0, 2.0, -3.0])
    out = np.empty(3)
    sigmoid_features(x, r, out)
    assert out.tolist() == [sigmoid_basis(v, *r) for v in x]
    w = np.array([1.0, -2.0, 0.5])
    assert linear_output(w, out) == pytest.approx(float(w @ out), abs=1e-15)
