"""References: exact derivatives against finite differences; P1's trapezoid (eq. 71)."""

import math

import numpy as np
import pytest

from dynsurf.blocks.references import PiecewiseLinear, Sinusoids, Step, chen2016_trapezoid


def _fd(ref, t, h=1e-5):
    yp, ym = ref.evaluate(t + h), ref.evaluate(t - h)
    return (yp - ym) / (2 * h)


@pytest.mark.parametrize("ref", [
    Sinusoids([(-0.2, 3 * math.pi, math.pi / 2)], offset=0.2),  # P1 case 1
    Sinusoids([(0.5, 1.0, 0.0), (0.5, 0.5, 0.0)]),  # P1 case 2
    Sinusoids([(1.0, math.pi, 0.0), (1.0, math.pi, math.pi / 2)]),  # P2 y_3d
])
def test_sinusoid_derivatives_match_finite_differences(ref):
    for t in np.linspace(0.0, 7.0, 23):
        y = ref.evaluate(t)
        d = _fd(ref, t)
        assert y[1] == pytest.approx(d[0], abs=1e-7)
        assert y[2] == pytest.approx(d[1], abs=1e-6)


def test_case1_reference_hand_values():
    ref = Sinusoids([(-0.2, 3 * math.pi, math.pi / 2)], offset=0.2)
    # y_d = -0.2 cos 3πt + 0.2: y_d(0)=0, ẏ_d = 0.6π sin 3πt, ÿ_d = 1.8π² cos 3πt (spec §2.1)
    for t in (0.0, 0.1, 0.37):
        y = ref.evaluate(t)
        assert y[0] == pytest.approx(-0.2 * math.cos(3 * math.pi * t) + 0.2, abs=1e-14)
        assert y[1] == pytest.approx(0.6 * math.pi * math.sin(3 * math.pi * t), abs=1e-13)
        assert y[2] == pytest.approx(1.8 * math.pi**2 * math.cos(3 * math.pi * t), abs=1e-12)


def test_step():
    ref = Step(amplitude=1.5, t0=1.0, y0=-0.5)
    assert ref.evaluate(0.999).tolist() == [-0.5, 0.0, 0.0]
    assert ref.evaluate(1.0).tolist() == [1.5, 0.0, 0.0]


def test_trapezoid_matches_eq71_and_is_continuous():
    ref = chen2016_trapezoid()
    eq71 = [(0, 2, lambda t: 0.0), (2, 4, lambda t: 5 * (t - 2)), (4, 6, lambda t: 10.0),
            (6, 10, lambda t: -5 * (t - 8)), (10, 12, lambda t: -10.0),
            (12, 16, lambda t: 5 * (t - 14)), (16, 18, lambda t: 10.0),
            (18, 20, lambda t: -5 * (t - 20))]
    for lo, hi, fn in eq71:
        for t in np.linspace(lo, hi, 7)[1:-1]:
            y = ref.evaluate(t)
            assert y[0] == pytest.approx(fn(t), abs=1e-12)
            assert y[1] == pytest.approx((fn(t + 1e-6) - fn(t - 1e-6)) / 2e-6, abs=1e-6)
            assert y[2] == 0.0
        # continuity at each breakpoint
        assert ref.evaluate(hi - 1e-9)[0] == pytest.approx(ref.evaluate(hi)[0], abs=1e-7)


def test_piecewise_linear_validation():
    with pytest.raises(ValueError, match="strictly increasing"):
        PiecewiseLinear((0.0, 0.0), (1.0, 2.0))
    with pytest.raises(ValueError, match="same length"):
        PiecewiseLinear((0.0, 1.0), (1.0,))


def test_trapezoid_last_breakpoint_closes_the_last_piece():
    # eq. 71's last piece is −5(t − 20) on [18, 20]: at t = 20 the slope is −5, after it 0
    ref = chen2016_trapezoid()
    assert ref.evaluate(20.0).tolist() == [0.0, -5.0, 0.0]
    assert ref.evaluate(20.0 + 1e-9).tolist() == [0.0, 0.0, 0.0]
    assert ref.evaluate(18.0).tolist() == [10.0, -5.0, 0.0]  # inner corners: right slope
    assert ref.evaluate(-1.0).tolist() == [0.0, 0.0, 0.0]
