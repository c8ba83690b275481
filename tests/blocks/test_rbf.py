"""Tests of the Gaussian RBF block (P2 Lemma 1 / eq. 10, spec §3.4, §3.6)."""

import math

import numpy as np
import pytest
from numba import njit

from dynsurf.blocks.rbf import (
    diagonal_lattice,
    make_centres,
    rbf_basis,
    tensor_grid,
    validate_rbf,
)


def test_diagonal_lattice_hand_values():
    c = diagonal_lattice([-3.0, -1.5], [3.0, 1.5], 3)
    np.testing.assert_array_equal(c, [[-3.0, -1.5], [0.0, 0.0], [3.0, 1.5]])
    assert c.dtype == np.float64 and c.flags.c_contiguous


def test_diagonal_lattice_paper_boxes():
    # NN1 of P2: 12 nodes in [-3,3] x [-1.5,1.5]; step = (6, 3)/11
    c = diagonal_lattice([-3, -1.5], [3, 1.5], 12)
    assert c.shape == (12, 2)
    np.testing.assert_allclose(c[0], [-3.0, -1.5])
    np.testing.assert_allclose(c[-1], [3.0, 1.5])
    np.testing.assert_allclose(c[1], [-3.0 + 6.0 / 11.0, -1.5 + 3.0 / 11.0], rtol=1e-15)
    np.testing.assert_allclose(np.diff(c, axis=0), np.tile([6.0 / 11, 3.0 / 11], (11, 1)))
    # NN2: 18 nodes in a 5-D box; the middle of the box is not a node (even count) but the
    # mean of the centres is the box centre
    lo = [-3, -1, -2, -1.5, -1]
    hi = [3, 1, 2, 1.5, 1]
    c = diagonal_lattice(lo, hi, 18)
    assert c.shape == (18, 5)
    np.testing.assert_allclose(c.mean(axis=0), 0.0, atol=1e-15)


def test_diagonal_lattice_single_node_is_midpoint():
    np.testing.assert_array_equal(diagonal_lattice([0.0, -2.0], [1.0, 4.0], 1), [[0.5, 1.0]])
    # scalar box -> 1-D centres
    np.testing.assert_array_equal(diagonal_lattice(0.0, 1.0, 3), [[0.0], [0.5], [1.0]])


def test_tensor_grid_hand_values():
    c = tensor_grid([0.0, 0.0], [1.0, 2.0], [2, 3])
    # C order: last coordinate fastest
    expected = [[0, 0], [0, 1], [0, 2], [1, 0], [1, 1], [1, 2]]
    np.testing.assert_array_equal(c, expected)
    assert c.dtype == np.float64 and c.flags.c_contiguous
    c = tensor_grid([-1.0, -1.0, -1.0], [1.0, 1.0, 1.0], 2)
    assert c.shape == (8, 3)
    assert {tuple(r) for r in c} == {
        (a, b, d) for a in (-1.0, 1.0) for b in (-1.0, 1.0) for d in (-1.0, 1.0)
    }
    # one point in a coordinate: its midpoint
    np.testing.assert_array_equal(tensor_grid([0.0, 0.0], [2.0, 1.0], [1, 2]), [[1, 0], [1, 1]])


def test_make_centres_dispatch():
    lo, hi = [-3.0, -1.5], [3.0, 1.5]
    np.testing.assert_array_equal(make_centres("diagonal", lo, hi, 3), diagonal_lattice(lo, hi, 3))
    np.testing.assert_array_equal(
        make_centres("tensor", lo, hi, per_dim=[3, 2]), tensor_grid(lo, hi, [3, 2])
    )
    # n_nodes = 9 = 3**2 in 2-D
    np.testing.assert_array_equal(make_centres("tensor", lo, hi, 9), tensor_grid(lo, hi, 3))
    # both given and consistent
    assert make_centres("tensor", lo, hi, 6, per_dim=[3, 2]).shape == (6, 2)


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: make_centres("grid", [0], [1], 3), r"rbf\.layout must be one of"),
        (lambda: make_centres("diagonal", [0], [1]), r"rbf\.n_nodes is required"),
        (lambda: make_centres("diagonal", [0], [1], 3, per_dim=3), r"rbf\.per_dim applies"),
        (lambda: make_centres("tensor", [0, 0], [1, 1], 12), r"perfect power p\*\*2.*got 12"),
        (lambda: make_centres("tensor", [0, 0], [1, 1]), r"needs rbf\.per_dim"),
        (lambda: make_centres("tensor", [0, 0], [1, 1], 5, per_dim=2), r"prod\(rbf\.per_dim\)"),
        (lambda: diagonal_lattice([0, 0], [1, 1], 0), r"rbf\.n_nodes must be an integer >= 1"),
        (lambda: diagonal_lattice([0, 0], [1, 1], 2.5), r"rbf\.n_nodes must be an integer"),
        (lambda: diagonal_lattice([0, 0], [1, 1], True), r"rbf\.n_nodes must be an integer"),
        (lambda: diagonal_lattice([0, 1], [1, 1], 3), r"rbf\.lo must be < rbf\.hi.*coordinate 1"),
        (lambda: diagonal_lattice([0, 2], [1, 1], 3), r"rbf\.lo must be < rbf\.hi"),
        (lambda: diagonal_lattice([0, 0], [1, 1, 1], 3), r"same number of coordinates"),
        (lambda: diagonal_lattice([0, math.nan], [1, 1], 3), r"must be finite"),
        (lambda: diagonal_lattice([], [], 3), r"non-empty"),
        (lambda: tensor_grid([0, 0], [1, 1], [2, 2, 2]), r"rbf\.per_dim must have one entry"),
        (lambda: tensor_grid([0, 0], [1, 1], [2, 0]), r"rbf\.per_dim must be an integer >= 1"),
    ],
)
def test_centre_errors(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_basis_value_at_centre_and_decay():
    centres = np.array([[0.0, 0.0], [1.0, 2.0], [-1.0, 0.5]])
    out = np.empty(3)
    x = np.array([1.0, 2.0])
    rbf_basis(x, centres, 4.0, False, out)
    assert out[1] == 1.0  # at its own centre
    # ||x - (0,0)||^2 = 1 + 4 = 5, width 4: exp(-5/16)
    assert out[0] == pytest.approx(math.exp(-5.0 / 16.0), rel=1e-15)
    # ||x - (-1,0.5)||^2 = 4 + 2.25 = 6.25: exp(-6.25/16)
    assert out[2] == pytest.approx(math.exp(-6.25 / 16.0), rel=1e-15)
    # the 2 pi^2 flag halves the exponent
    out2 = np.empty(3)
    rbf_basis(x, centres, 4.0, True, out2)
    assert out2[1] == 1.0
    np.testing.assert_allclose(np.log(out2), 0.5 * np.log(out), rtol=1e-14, atol=0)
    assert out2[0] == pytest.approx(math.exp(-5.0 / 32.0), rel=1e-15)


def test_basis_monotone_in_distance():
    centres = np.zeros((1, 3))
    out = np.empty(1)
    vals = []
    for r in np.linspace(0.0, 5.0, 11):
        rbf_basis(np.array([r, 0.0, 0.0]), centres, 1.67, False, out)
        vals.append(out[0])
    assert np.all(np.diff(vals) < 0.0)
    assert vals[-1] == pytest.approx(math.exp(-25.0 / 1.67**2), rel=1e-14)


def test_basis_paper_network_shape_and_range():
    centres = make_centres(
        "diagonal", [-3, -1.5, -2, -1, -2.5, -1, -1.5, -3], [3, 1.5, 2, 1, 2.5, 1, 1.5, 3], 20
    )
    out = np.full(20, np.nan)
    rbf_basis(np.zeros(8), centres, 1.67, False, out)
    assert np.all((out > 0.0) & (out <= 1.0))
    # symmetric lattice: node k and node 19 - k are equidistant from the origin
    np.testing.assert_allclose(out, out[::-1], rtol=1e-14)


def test_validate_rbf():
    validate_rbf(diagonal_lattice([0, 0], [1, 1], 3), 4.0)
    with pytest.raises(ValueError, match=r"rbf\.width must be finite and > 0 \(got 0\.0\)"):
        validate_rbf(np.zeros((2, 2)), 0.0)
    with pytest.raises(ValueError, match=r"rbf\.width"):
        validate_rbf(np.zeros((2, 2)), math.nan)
    with pytest.raises(ValueError, match=r"rbf\.centres must be a 2-D float64"):
        validate_rbf(np.zeros(3), 1.0)
    with pytest.raises(ValueError, match=r"rbf\.centres must be a 2-D float64"):
        validate_rbf(np.zeros((2, 2), dtype=np.float32), 1.0)
    with pytest.raises(ValueError, match=r"rbf\.centres must be C-contiguous"):
        validate_rbf(np.zeros((3, 2)).T, 1.0)
    with pytest.raises(ValueError, match=r"rbf\.centres must have >= 1 node"):
        validate_rbf(np.zeros((0, 2)), 1.0)
    with pytest.raises(ValueError, match=r"rbf\.centres must be finite"):
        validate_rbf(np.array([[0.0, math.inf]]), 1.0)


def test_callable_from_jitted_code():
    @njit
    def weighted(x, centres, w, buf):
        rbf_basis(x, centres, 2.0, False, buf)
        s = 0.0
        for k in range(w.size):
            s += w[k] * buf[k]
        return s

    centres = np.array([[0.0], [1.0]])
    # x = 1: exp(-1/4) * 2 + 1 * 3
    val = weighted(np.array([1.0]), centres, np.array([2.0, 3.0]), np.empty(2))
    assert val == pytest.approx(2.0 * math.exp(-0.25) + 3.0, rel=1e-15)
