"""Kink location (``simulation.locate_kinks``): the step is split where a memoryless actuator
chain switches, so RK4 keeps its fourth order across a saturation reaching its limit.

The reference of the order test is the same loop at a very fine step (its own error is below
1e-11 relative: the located and unlocated runs at dt = 1e-5 agree to that), and the claims are
about how the error falls with dt, not about stored values.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import dynsurf as ds
from dynsurf.blocks.actuator_chain import (
    BlockSpec,
    chain_eval,
    chain_layout,
    chain_switching,
    switching_count,
)
from dynsurf.core.layout import IP_NSW
from dynsurf.engine.simulate import pack

SMD = "chen2016/smd-case1"  # saturated about 17 % of the time, 16 switches in 5 s


def _iae(dt: float, locate: bool) -> float:
    sc = ds.scenario(SMD).with_(**{"simulation.dt": dt, "simulation.locate_kinks": locate})
    return ds.simulate(sc, record=False).metrics()["IAE"]


@pytest.fixture(scope="module")
def iae_ref() -> float:
    return _iae(2e-5, True)


def test_located_kinks_restore_fourth_order(iae_ref):
    """Halving dt divides the IAE error by about 16 with location, by far less without."""
    err = {loc: [abs(_iae(dt, loc) - iae_ref) for dt in (2e-3, 1e-3, 5e-4)]
           for loc in (False, True)}
    ratios = [err[True][i] / err[True][i + 1] for i in range(2)]
    assert min(ratios) > 10.0, ratios  # 4th order: 16
    assert err[True][1] < err[False][1] and err[True][2] < err[False][2]
    # without location the error at 1e-3 is kink-dominated, about 500 times larger
    assert err[False][1] > 50.0 * err[True][1]


def test_equal_accuracy_at_twice_the_step(iae_ref):
    """The benchmark's accuracy (1e-6 relative) is reached at dt = 5e-3 located, not without."""
    assert abs(_iae(5e-3, True) - iae_ref) / iae_ref < 1e-6
    assert abs(_iae(5e-3, False) - iae_ref) / iae_ref > 1e-6


def test_off_by_default_and_where_it_does_not_apply():
    base = ds.scenario(SMD)
    assert base.simulation.locate_kinks is False
    assert pack(base).ip[IP_NSW] == 0
    on = base.with_(**{"simulation.locate_kinks": True})
    assert pack(on).ip[IP_NSW] == 2  # one saturation: lo and hi
    sampled = on.with_(**{"simulation.timing": "sampled", "simulation.Ts": 1e-3})
    assert pack(sampled).ip[IP_NSW] == 0
    p2 = ds.scenario("liu2016/mimo3").with_(**{"simulation.locate_kinks": True})
    assert pack(p2).ip[IP_NSW] == 0  # P2's chains have memory (the backlash)


def test_a_chain_with_memory_is_stepped_as_without():
    sc = ds.scenario(SMD).with_(**{"simulation.t_final": 0.5})
    data = sc.model_dump(by_alias=True, exclude_none=True)
    data["actuator"] = [{"type": "saturation", "v_max": 14.0}, {"type": "lag", "T": 0.01}]
    chained = ds.Scenario.model_validate(data)
    on = chained.with_(**{"simulation.locate_kinks": True})
    assert pack(on).ip[IP_NSW] == 0
    a = ds.simulate(chained, record=False)
    b = ds.simulate(on, record=False)
    assert a.metrics() == b.metrics()


def test_batch_equals_single_runs_with_location():
    sc = ds.scenario(SMD).with_(**{"simulation.dt": 5e-3, "simulation.locate_kinks": True})
    overrides = [{"actuator.v_max": v} for v in (8.0, 12.0, 16.0)]
    br = ds.simulate_batch(sc, overrides)
    for i, ov in enumerate(overrides):
        single = ds.simulate(sc.with_(**ov), record=False).metrics()
        assert br.metrics[i] == single


def test_switching_functions_of_a_chain():
    lay = chain_layout([BlockSpec("saturation", {"v_min": -2.0, "v_max": 3.0}),
                        BlockSpec("dead_zone", {"m": 2.0, "b": 0.5})], 0)
    assert switching_count(lay) == 4
    p = np.asarray(lay.p_block, dtype=float)
    ip = np.asarray(lay.ip_words, dtype=np.int64)
    g = np.full(6, math.nan)
    for x in (-5.0, -1.0, 0.2, 2.9, 7.0):
        assert chain_switching(x, p, ip, 0, g, 1) == 4
        sat = min(max(x, -2.0), 3.0)
        assert g[1:5].tolist() == [x + 2.0, x - 3.0, sat + 0.5, sat - 0.5]
        assert math.isnan(g[0]) and math.isnan(g[5])
        # the dead zone's input in g is the saturation's output, as chain_eval applies them
        v, code, _ = chain_eval(x, 0.0, False, p, ip, 0, np.zeros(1), 0, np.zeros(1), 0)
        assert code == 0 and v == (0.0 if abs(sat) <= 0.5 else 2.0 * (sat - math.copysign(
            0.5, sat)))
    lag = chain_layout([BlockSpec("saturation", {"v_max": 1.0}), BlockSpec("lag", {"T": 1.0})],
                       0)
    assert switching_count(lag) == 0
    smooth = chain_layout([BlockSpec("smooth_saturation", {"v_max": 1.0})], 0)
    ps, ips = np.asarray(smooth.p_block, float), np.asarray(smooth.ip_words, np.int64)
    assert switching_count(smooth) == 0 == chain_switching(0.5, ps, ips, 0, g, 0)


def test_interpreted_loop_locates_the_same_kinks():
    """A Python plant runs the same loop source interpreted: same located steps."""
    import dynsurf.engine.python_plant  # noqa: F401 - the interpreted path

    sc = ds.scenario(SMD).with_(**{"simulation.t_final": 0.4, "simulation.dt": 5e-3,
                                   "simulation.locate_kinks": True,
                                   "actuator.v_max": 4.0})
    m, c, k, a, w = (sc.plant.params[n] for n in ("m", "c", "k", "E_amp", "E_omega"))

    def f(t, x, v, prm):
        return np.array([x[1], (-k * x[0] - c * x[1] + v) / m + a * math.sin(w * t)])

    res = ds.simulate(sc)
    u, v = res.data[:, res.names.index("u")], res.data[:, res.names.index("v")]
    assert np.count_nonzero(np.diff((u != v).astype(int))) >= 1  # it does switch
    res_py = ds.simulate(sc, plant=ds.PythonPlant(f, order=2, x0=list(sc.plant.x0)))
    assert res_py.settings["engine"].startswith("interpreted")
    assert np.allclose(res_py.data, res.data, rtol=1e-12, atol=1e-12)


def test_the_kink_step_is_compiled_only_when_used():
    """Two variants of the loop: the plain one for runs without location, another with it."""
    from dynsurf.engine import dispatch

    plain = ds.scenario(SMD)
    on = plain.with_(**{"simulation.locate_kinks": True})
    k_plain = dispatch.kernel_for(pack(plain).ip)
    k_on = dispatch.kernel_for(pack(on).ip)
    assert k_plain is not k_on
    assert k_plain.py_func.__qualname__ == "run_kernel_chen2016"
    assert k_on.py_func.__qualname__ == "run_kernel_chen2016_kinks"
    assert dispatch.kernel_for(pack(plain).ip[0]) is k_plain  # a family code: the plain loop
    # the plain variant's kink branches are pruned at compile time (a constant global)
    assert k_plain.py_func.__globals__["_LOCATE_KINKS"] is False
    assert k_on.py_func.__globals__["_LOCATE_KINKS"] is True


def test_a_partial_step_given_its_first_stage_is_the_same_step():
    """The kink step's partial steps from the step's start reuse its stage 1 (``kk[0]``) and
    evaluate only stages 2–4: the same step to the last bit, even when the work array's
    caches hold another point (a probe's end) in between."""
    from dynsurf.core.layout import IP_NSIG, IP_NW
    from dynsurf.engine import dispatch, kernel

    pk = pack(ds.scenario(SMD).with_(**{"actuator.v_max": 4.0}))
    fam = dispatch.family(pk.ip)
    rk4 = kernel.loop_functions("test_k1", fam)[0].__globals__["_rk4"]
    x, m = pk.x0.copy(), pk.m0.copy()
    w, info = np.zeros(int(pk.ip[IP_NW])), np.zeros(4)
    assert fam.init(0.0, x, m, pk.p, pk.ip, w, info) == 0
    midx = pk.metric_idx
    steps = []
    for given in (False, True):
        kk, ss, qv = np.zeros((5, x.size)), np.zeros(int(pk.ip[IP_NSIG])), np.zeros((2, 2))
        if given:
            fam.rhs(0.0, x, m, pk.p, pk.ip, kk[0], w, False, info)
            fam.signals(0.003, x + 0.01, m, pk.p, pk.ip, ss, w, False, info)
        st = rk4(0.0, 2e-3, x, m, pk.p, pk.ip, w, kk, False, info, ss, midx, qv, given)
        steps.append((st, kk.copy(), qv.copy()))
    (st0, kk0, qv0), (st1, kk1, qv1) = steps
    assert st0 == st1 == 0
    assert np.array_equal(kk0, kk1) and np.array_equal(qv0, qv1)
    assert not np.array_equal(kk0[4], x)  # it stepped
    # the given stage 1 is used, not evaluated again: another kk[0] gives another step
    kk, ss, qv = np.zeros((5, x.size)), np.zeros(int(pk.ip[IP_NSIG])), np.zeros((2, 2))
    kk[0] = 2.0 * kk0[0] + 1.0
    assert rk4(0.0, 2e-3, x, m, pk.p, pk.ip, w, kk, False, info, ss, midx, qv, True) == 0
    assert np.array_equal(kk[0], 2.0 * kk0[0] + 1.0)
    assert not np.array_equal(kk[4], kk0[4])
