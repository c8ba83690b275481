"""P2's RBF networks on the diagonal lattice: the three-``exp`` recurrence against eq. 10.

:func:`dynsurf.blocks.rbf.rbf_basis` (node by node, P2 eq. 10 as written) is the oracle of
:func:`dynsurf.blocks.rbf.rbf_basis_lattice`; the closed loop takes the lattice path for the
diagonal layout and the direct one otherwise, and the per-time cache of the loop must give
what a fresh evaluation gives.
"""

from __future__ import annotations

import numpy as np
import pytest

import dynsurf as ds
import dynsurf.engine.simulate as engine_simulate
from dynsurf.blocks.rbf import (
    diagonal_lattice,
    gaussian,
    lattice_block,
    lattice_step,
    rbf_basis,
    rbf_basis_lattice,
    rbf_denominator,
    tensor_grid,
)
from dynsurf.core.layout import IP_NW
from dynsurf.engine.simulate import pack
from dynsurf.loops import liu2016 as fam

#: The networks of the study (spec §3.6): (lo, hi, nodes, width), plus a 1-D step-1 network
#: and a narrow one whose neighbouring nodes differ by many orders of magnitude.
NETWORKS = [
    ([-3.0, -1.5], [3.0, 1.5], 12, 4.0),
    ([-3.0, -1.0, -2.0, -1.5, -1.0], [3.0, 1.0, 2.0, 1.5, 1.0], 18, 5.0),
    ([-3.0, -1.5, -2.0, -1.0, -2.5, -1.0, -1.5, -3.0],
     [3.0, 1.5, 2.0, 1.0, 2.5, 1.0, 1.5, 3.0], 20, 1.67),
    ([-3.0], [3.0], 7, 2.0),
    ([-3.0], [3.0], 7, 0.2),
]


def _both(x, centres, lat, width, tss):
    direct = np.full(centres.shape[0], np.nan)
    rec = np.full(centres.shape[0], np.nan)
    rbf_basis(x, centres, width, tss, direct)
    rbf_basis_lattice(x, centres, lat, width, tss, rec)
    return direct, rec


@pytest.mark.parametrize("tss", [False, True])
@pytest.mark.parametrize(("lo", "hi", "nodes", "width"), NETWORKS)
def test_lattice_recurrence_matches_the_direct_formula(lo, hi, nodes, width, tss):
    centres = diagonal_lattice(lo, hi, nodes)
    lat = lattice_block(centres, width, tss)
    assert lat is not None
    rng = np.random.default_rng(nodes + 100 * int(tss))
    worst_30 = worst_300 = 0.0
    n_zero = 0
    for scale in (0.5, 2.0, 10.0, 100.0, 1e4):  # inside the box … far outside (underflow)
        for x in rng.normal(size=(400, len(lo))) * scale:
            direct, rec = _both(x, centres, lat, width, tss)
            assert np.all(np.isfinite(rec)) and np.all(rec >= 0.0) and np.all(rec <= 1.0)
            big = direct >= 1e-30
            if big.any():
                worst_30 = max(worst_30, float(np.max(np.abs(rec[big] / direct[big] - 1.0))))
            mid = direct >= 1e-300
            if mid.any():
                worst_300 = max(worst_300, float(np.max(np.abs(rec[mid] / direct[mid] - 1.0))))
            tiny = ~mid  # direct value below 1e-300 (or exactly 0): the recurrence as well
            n_zero += int(np.count_nonzero(direct == 0.0))
            assert np.all(rec[tiny] < 1e-299)
    # rounding only: exp(-E) carries a relative error ~ |E| ε in either formula, so the bound
    # is tight where θ is not tiny and loosens with the exponent (|E| <= 690 above 1e-300)
    assert worst_30 <= 1e-13
    assert worst_300 <= 1e-12
    assert n_zero > 0  # the far inputs did reach the underflow


def test_lattice_values_at_the_centres_and_the_peak_node():
    centres = diagonal_lattice([-3.0, -1.5], [3.0, 1.5], 12)
    lat = lattice_block(centres, 4.0, False)
    for k in (0, 5, 11):
        direct, rec = _both(centres[k].copy(), centres, lat, 4.0, False)
        assert rec[k] == 1.0  # distance 0 at node k
        assert np.argmax(rec) == k
        np.testing.assert_allclose(rec, direct, rtol=1e-14, atol=0.0)


def test_lattice_nan_input_gives_nan_like_the_direct_formula():
    centres = diagonal_lattice([-1.0, -1.0], [1.0, 1.0], 5)
    lat = lattice_block(centres, 1.0, False)
    direct, rec = _both(np.array([np.nan, 0.0]), centres, lat, 1.0, False)
    assert np.all(np.isnan(direct)) and np.all(np.isnan(rec))


def test_kappa_comes_from_the_one_gaussian():
    centres = diagonal_lattice([-3.0, -1.5], [3.0, 1.5], 12)
    for tss in (False, True):
        lat = lattice_block(centres, 4.0, tss)
        h = lattice_step(centres)
        c = float(h @ h)
        assert lat[-3] == c and lat[-2] == 1.0 / c
        assert lat[-1] == gaussian(2.0 * c, rbf_denominator(4.0, tss))
        assert rbf_denominator(4.0, tss) == (32.0 if tss else 16.0)


def test_lattice_step_detects_lines_only():
    np.testing.assert_allclose(lattice_step(diagonal_lattice([0.0, -2.0], [1.0, 2.0], 5)),
                               [0.25, 1.0])
    assert lattice_step(diagonal_lattice([0.0, -2.0], [1.0, 2.0], 1)) is None  # one node
    assert lattice_step(tensor_grid([0.0, 0.0], [1.0, 1.0], 3)) is None  # a 2-D grid
    assert lattice_step(tensor_grid([0.0], [1.0], 4)) is not None  # a 1-D grid is a line
    bent = diagonal_lattice([0.0, 0.0], [1.0, 1.0], 4)
    bent[2, 1] += 1e-6
    assert lattice_step(bent) is None


def _sc(**over):
    base = {"controller.variant": "corrected", "simulation.t_final": 1.0}
    base.update(over)
    return ds.scenario("liu2016/mimo3").with_(**base)


def test_loop_takes_the_lattice_path_for_diagonal_networks_only():
    tensor = {"step": 2, "inputs": ["x1_1", "x1_2"], "layout": "tensor", "per_dim": [4, 3],
              "lo": [-3.0, -1.5], "hi": [3.0, 1.5], "width": 4.0}
    for sc, expect in ((_sc(), True),
                       (_sc(**{"controller.subsystems[0].networks": [tensor]}), False)):
        pk = pack(sc)
        sb = fam.I_SUB
        ne = pk.ip[sb + fam.S_NET] + fam.NET_STRIDE  # step-2 network of subsystem 1
        assert pk.ip[ne + fam.NET_NODES] == 12
        assert (pk.ip[ne + fam.NET_LAT] >= 0) == expect


def test_loop_with_lattice_equals_loop_with_direct_basis(monkeypatch):
    sc = _sc()
    fast = ds.simulate(sc, on_failure="raise")

    def direct_pack(scenario, plant=None):
        pk = pack(scenario, plant)
        for j in range(int(pk.ip[fam.I_M])):
            sb = fam.I_SUB + j * fam.SUB_STRIDE
            for i in range(int(pk.ip[sb + fam.S_N])):
                ne = pk.ip[sb + fam.S_NET] + i * fam.NET_STRIDE
                if pk.ip[ne + fam.NET_NODES] > 0:
                    assert pk.ip[ne + fam.NET_LAT] >= 0
                    pk.ip[ne + fam.NET_LAT] = -1  # force eq. 10 node by node
        return pk

    monkeypatch.setattr(engine_simulate, "pack", direct_pack)
    slow = ds.simulate(sc, on_failure="raise")
    assert fast.ok and slow.ok and fast.t.size == slow.t.size
    assert not np.array_equal(fast.data, slow.data)  # two code paths really ran
    for name in ("e1", "e2", "e3", "v1", "v2", "v3", "W_norm3_2"):
        np.testing.assert_allclose(fast[name], slow[name], rtol=1e-9, atol=1e-12)


def test_per_time_cache_gives_a_fresh_evaluation():
    pk = pack(_sc())
    rng = np.random.default_rng(3)

    def fresh_state():
        x = pk.x0.copy()
        m = pk.m0.copy()
        w = np.zeros(int(pk.ip[IP_NW]))
        info = np.zeros(4)
        assert fam.init(0.0, x, m, pk.p, pk.ip, w, info) == 0
        return x, m, w, info

    x, m, w, info = fresh_state()
    xs = [x + 1e-3 * rng.normal(size=x.size) for _ in range(3)]
    dx = np.zeros(x.size)
    for t, xx in ((0.01, xs[0]), (0.02, xs[1]), (0.02, xs[2]), (0.03, xs[0])):
        assert fam.rhs(t, xx, m, pk.p, pk.ip, dx, w, False, info) == 0
        _, m2, w2, info2 = fresh_state()
        ref = np.zeros(x.size)
        assert fam.rhs(t, xx, m2, pk.p, pk.ip, ref, w2, False, info2) == 0
        np.testing.assert_array_equal(dx, ref)
