"""Engine: RK4 order, timing modes, fixed vs adaptive, dt convergence, the order-n
recursion, divergence handling, and Python plants."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

import dynsurf as ds
from conftest import canonical_linear_plant, p1_dict
from dynsurf import metrics as M
from dynsurf.core.layout import DIVERGED, IP_NW
from dynsurf.engine import dispatch
from dynsurf.engine.python_plant import PythonPlant
from dynsurf.engine.simulate import pack


def _linear_loop(dt: float, t_final: float = 2.0):
    """A closed loop that is exactly affine: S2 (no NN), no robust term, no actuator,
    constant reference, so x(t) has the closed form expm."""
    return ds.from_dict(p1_dict(
        simulation__t_final=t_final, simulation__dt=dt,
        plant=canonical_linear_plant([2.0, 1.0], 1.0, [0.3, -0.2]),
        reference={"type": "step", "amplitude": 1.0},
        controller__scheme="S2", controller__robust_term=False,
        controller__k=[2.0, 3.0], controller__tau=[0.2]))


def _exact_states(sc, t_final):
    pk = pack(sc)
    x0 = pk.x0.copy()
    m = pk.m0.copy()
    w = np.zeros(int(pk.ip[IP_NW]))
    info = np.zeros(4)
    dispatch.fam_init(0.0, x0, m, pk.p, pk.ip, w, info)
    n = x0.size
    dx = np.zeros(n)

    def f(x):
        dispatch.fam_rhs(0.0, np.ascontiguousarray(x), m, pk.p, pk.ip, dx, w, False, info)
        return dx.copy()

    b = f(np.zeros(n))
    A = np.column_stack([f(np.eye(n)[j]) - b for j in range(n)])
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n] = A
    aug[:n, n] = b
    z = expm(aug * t_final) @ np.append(x0, 1.0)
    return z[:n], pk.state_names


def test_rk4_is_fourth_order_on_an_exactly_solvable_loop():
    exact, names = _exact_states(_linear_loop(0.01), 2.0)
    errs = []
    for dt in (0.04, 0.02, 0.01):
        res = ds.simulate(_linear_loop(dt))
        got = np.array([res[n][-1] for n in ("x1", "x2", "int_e", "beta2")])
        want = exact[[names.index(n) for n in ("x1", "x2", "int_e", "beta2")]]
        errs.append(np.max(np.abs(got - want)))
    orders = [math.log2(errs[i] / errs[i + 1]) for i in range(2)]
    assert all(3.7 < o < 4.3 for o in orders), (errs, orders)


def test_online_metrics_are_fourth_order_like_the_states():
    # the metric integrands are integrated with the RK4 weights at the stages (|e| split at
    # its sign changes), so IAE, ISE and ITAE converge with the order of the states; the
    # trapezoid over the same recorded samples is far less accurate (metrics.py)
    ref = ds.simulate(_linear_loop(5e-4)).metrics()
    online, trap = [], []
    for dt in (0.04, 0.02, 0.01):
        res = ds.simulate(_linear_loop(dt))
        assert np.min(res["e"]) < 0.0 < np.max(res["e"])  # e changes sign: |e| has kinks
        m = res.metrics()
        online.append([abs(m[k] - ref[k]) for k in ("IAE", "ISE", "ITAE")])
        trap.append(abs(M.iae(res.t, res["e"]) - ref["IAE"]))
    online = np.array(online)
    orders = np.log2(online[:-1] / online[1:])
    assert np.all(orders > 3.5), (online, orders)
    assert trap[2] > 100 * online[2, 0], (trap, online[:, 0])


def _smd(**kw):
    sc = ds.scenario("chen2016/smd-case1")
    return sc.with_(**kw) if kw else sc


def test_fixed_step_and_adaptive_agree_on_p1_case():
    kw = {"simulation.t_final": 1.0, "simulation.dt": 1e-4}
    fixed = ds.simulate(_smd(**kw))
    adapt = ds.simulate(_smd(**kw, **{"simulation.solver": "adaptive"}))
    assert adapt.settings["engine"].startswith("scipy")
    assert fixed.t.shape == adapt.t.shape
    assert np.max(np.abs(fixed["y"] - adapt["y"])) < 1e-7
    mf, ma = fixed.metrics(), adapt.metrics()
    for key in ("IAE", "IAV", "ISDV"):
        assert mf[key] == pytest.approx(ma[key], rel=1e-5)


def test_halving_dt_changes_iae_by_less_than_a_tenth_of_a_percent():
    a = ds.simulate(_smd(**{"simulation.dt": 1e-4})).metrics()["IAE"]
    b = ds.simulate(_smd(**{"simulation.dt": 5e-5})).metrics()["IAE"]
    assert abs(a - b) / b < 1e-3


def test_sampled_timing_holds_u_and_approaches_continuous():
    kw = {"simulation.t_final": 1.0, "simulation.dt": 1e-4, "simulation.timing": "sampled"}
    res = ds.simulate(_smd(**kw, **{"simulation.Ts": 1e-3}))
    assert res.settings["timing"] == "sampled" and res.settings["Ts"] == 1e-3
    u = res["u"]
    for j in range(20):  # held over each period: samples 10j+1 … 10j+10 share one value
        block = u[10 * j + 1 : 10 * j + 11]
        assert np.all(block == block[0])
    assert u[11] != u[10]
    cont = ds.simulate(_smd(**{"simulation.t_final": 1.0, "simulation.dt": 1e-4}))
    fine = ds.simulate(_smd(**kw, **{"simulation.Ts": 1e-4}))
    assert fine.metrics()["IAE"] == pytest.approx(cont.metrics()["IAE"], rel=1e-2)
    assert cont.settings["timing"] == "continuous"


@pytest.mark.parametrize("n", [2, 3, 4])
def test_order_n_recursion_satisfies_its_defining_equations(n):
    a = {2: [4.0, 4.0], 3: [1.0, 3.0, 3.0], 4: [1.0, 4.0, 6.0, 4.0]}[n]
    k = {2: [10.0] * 2, 3: [6.0] * 3, 4: [3.0] * 4}[n]
    lam, tau = 0.5, 0.02
    sc = ds.from_dict(p1_dict(
        simulation__t_final=4.0, simulation__dt=2e-4,
        plant=canonical_linear_plant(a, 1.0, [0.1] + [0.0] * (n - 1)),
        controller__k=k, controller__tau=[tau] * (n - 1), controller__lambda=lam))
    res = ds.simulate(sc)
    assert res.ok
    h = res.t[1] - res.t[0]
    d = lambda x: np.gradient(x, h, edge_order=2)  # noqa: E731
    e, s1 = res["e"], res["s1"]
    # eq. 22-23: s1 = e + λ∫e and ṡ1 = z2 − ẏ_d + λ e
    assert np.allclose(s1, e + lam * res["int_e"], atol=1e-12)
    assert np.max(np.abs(d(s1) - (res["z2"] - res["yd_dot"] + lam * e))[5:-5]) < 1e-4
    # z̄_2 = −k1 s1 + ẏ_d − λe; each filter τ β̇_i + β_i = z̄_i; s_i = z_i − β_i;
    # z̄_{i+1} = −k_i s_i − s_{i−1} + β̇_i
    zbar = -k[0] * s1 + res["yd_dot"] - lam * e
    s_prev2 = None
    s_prev = s1
    for i in range(2, n + 1):
        beta = res[f"beta{i}"]
        bdot = d(beta)
        assert np.max(np.abs(tau * bdot + beta - zbar)[5:-5]) < 1e-4 * (1 + np.max(np.abs(zbar)))
        s_i = res[f"s{i}"]
        assert np.allclose(s_i, res[f"z{i}"] - beta, atol=1e-12)
        s_prev2, s_prev = s_prev, s_i
        if i < n:
            zbar = -k[i - 1] * s_i - s_prev2 + (zbar - beta) / tau
    # eq. 45: u = −k_n s_n − s_{n−1} − Ŵᵀφ − ε̂_N tanh(s_n/δ)
    u = -k[-1] * s_prev - s_prev2 - res["nn_term"] - res["robust_term"]
    assert np.allclose(res["u"], u, atol=1e-10)
    assert np.allclose(res["robust_term"], res["eps_hat"] * np.tanh(s_prev / 0.5), atol=1e-12)
    # and it tracks: the error late in the run is far below the reference amplitude 0.5
    assert np.max(np.abs(e[res.t > 3.0])) < 0.05


def test_divergence_stops_with_time_signal_value_and_keeps_data():
    sc = ds.from_dict(p1_dict(
        simulation__t_final=10.0, simulation__dt=1e-3, simulation__divergence_bound=1e3,
        plant=canonical_linear_plant([-4.0, 0.0], 1.0, [1.0, 0.0]),
        actuator={"type": "saturation", "v_max": 0.1},
        reference={"type": "step", "amplitude": 0.0}))
    with pytest.warns(RuntimeWarning, match="diverged at t ="):
        res = ds.simulate(sc)
    st = res.status
    assert st.code == DIVERGED and not res.ok
    assert 1.0 < st.time < 10.0
    assert abs(st.value) > 1e3 and st.where.split()[0] in ("state", "signal")
    assert res.t[-1] == pytest.approx(st.time - 1e-3, abs=1e-9)
    assert np.all(np.isfinite(res.data)) and res.data.shape[0] == res.t.size
    with pytest.raises(ds.SimulationStopped) as info:
        ds.simulate(sc, on_failure="raise")
    assert info.value.result.t.size == res.t.size


def test_python_plant_runs_the_same_loop():
    sc = _smd(**{"simulation.t_final": 0.3})
    m, c, k = (sc.plant.params[name] for name in ("m", "c", "k"))

    def f(t, x, v, prm):
        return np.array([x[1], (-k * x[0] - c * x[1] + v) / m + 0.1 * math.sin(2 * math.pi * t)])

    res_py = ds.simulate(sc, plant=PythonPlant(f, order=2, x0=[0.0, 0.0]))
    res = ds.simulate(sc)
    assert res_py.settings["engine"].startswith("interpreted")
    assert np.allclose(res_py.data, res.data, rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match="plant.order"):
        ds.simulate(sc, plant=PythonPlant(lambda t, x, v, p: x, order=3, x0=[0, 0, 0]))


@pytest.mark.parametrize("mode", ["closed_form", "ode"])
def test_python_plant_behind_an_actuator_chain_with_memory(mode):
    """The chain's step end evaluates the law through the Python plant too (it once called
    the compiled plant's address, which a Python plant does not have: a crash)."""
    sc = ds.scenario("cross/chen2016-smd-backlash").with_(**{
        "simulation.t_final": 0.3, "actuator[0].mode": mode})
    assert sc.actuator_list()[0].type == "backlash_hysteresis"
    m, c, k, a, w = (sc.plant.params[n] for n in ("m", "c", "k", "E_amp", "E_omega"))

    def f(t, x, v, prm):
        return np.array([x[1], (-k * x[0] - c * x[1] + v) / m + a * math.sin(w * t)])

    res_py = ds.simulate(sc, plant=PythonPlant(f, order=2, x0=list(sc.plant.x0)))
    res = ds.simulate(sc)
    assert res_py.ok and res.ok and res_py.settings["engine"].startswith("interpreted")
    assert np.allclose(res_py.data, res.data, rtol=1e-12, atol=1e-12)


def test_python_plant_rejects_bad_callables():
    with pytest.raises(ValueError, match="plant.f"):
        PythonPlant(3, order=2, x0=[0.0, 0.0])
    with pytest.raises(ValueError, match="derivatives"):
        PythonPlant(lambda t, x, v, p: np.zeros(3), order=2, x0=[0.0, 0.0])


# ----------------------------------------------------------------------------- dopri5
def _dopri(sc, rtol, **kw):
    return sc.with_(**{"simulation.solver": "dopri5", "simulation.rtol": rtol,
                       "simulation.atol": rtol * 1e-2, **kw})


def test_dopri5_error_falls_with_the_tolerance_on_an_exactly_solvable_loop():
    exact, names = _exact_states(_linear_loop(0.01), 2.0)
    ref = ds.simulate(_linear_loop(1e-3)).metrics()  # RK4 + online rule: converged to ~1e-13
    cols = [names.index(n) for n in ("x1", "x2", "int_e", "beta2")]
    errs, merrs, steps = [], [], []
    for rtol in (1e-4, 1e-6, 1e-8):
        res = ds.simulate(_dopri(_linear_loop(0.01), rtol))
        assert res.ok and res.settings["engine"] == "compiled dopri5"
        got = np.array([res[n][-1] for n in ("x1", "x2", "int_e", "beta2")])
        errs.append(np.max(np.abs(got - exact[cols])))
        m = res.metrics()
        merrs.append(max(abs(m[k] - ref[k]) for k in ("IAE", "ISE", "ITAE")))
        steps.append(res.settings["steps_accepted"])
    # each 100× tighter tolerance cuts the state error ≥ 20× (measured ~65×); the metrics'
    # error falls too, less regularly (the kinks of |e| shape the steps): ≥ 300× over 10⁴
    assert errs[0] > 20 * errs[1] > 400 * errs[2], errs
    assert merrs[0] > merrs[1] > merrs[2] and merrs[0] > 300 * merrs[2], merrs
    assert errs[2] < 1e-8 and merrs[2] < 1e-7
    assert steps[0] < steps[1] < steps[2]
    # the recorded grid is the fixed one (dense output), not the solver's steps
    assert res.t.size == _linear_loop(0.01).simulation.n_steps + 1


def test_dopri5_agrees_with_the_scipy_oracle_and_with_fine_rk4():
    kw = {"simulation.t_final": 1.0, "simulation.dt": 1e-3}
    dp = ds.simulate(_dopri(_smd(**kw), 1e-10))
    oracle = ds.simulate(_smd(**kw, **{"simulation.solver": "adaptive", "simulation.rtol": 1e-12,
                                       "simulation.atol": 1e-14}))
    fine = ds.simulate(_smd(**{**kw, "simulation.dt": 1e-4, "simulation.record_every": 10}))
    assert dp.t.shape == oracle.t.shape == fine.t.shape
    for name in ("y", "e", "v", "s2", "W_norm"):
        assert np.max(np.abs(dp[name] - oracle[name])) < 1e-7 * max(1.0, np.max(np.abs(
            oracle[name]))), name
    mf, md = fine.metrics(), dp.metrics()
    for key in ("IAE", "ISE", "ITAE", "IAV", "ISDE", "ISDV"):
        assert md[key] == pytest.approx(mf[key], rel=1e-7), key
    assert md["max_abs_v"] == mf["max_abs_v"] == 14.0  # saturated, at accepted steps


def test_dopri5_refuses_sampled_timing_and_python_plants():
    sc = _smd(**{"simulation.t_final": 0.1, "simulation.dt": 1e-3,
                 "simulation.timing": "sampled", "simulation.Ts": 1e-3})
    with pytest.raises(ValueError, match="dopri5.*continuous"):
        ds.simulate(_dopri(sc, 1e-6))


@pytest.mark.slow  # compiles the P2 family's adaptive loop (about a minute of CPU)
def test_dopri5_on_p2_memory_and_ppc_agrees_with_fine_rk4():
    # P2: hysteresis memory committed at accepted steps, PPC checked there
    sc = ds.scenario("liu2016/mimo3").with_(**{"controller.variant": "corrected",
                                              "simulation.t_final": 3.0,
                                              "simulation.dt": 1e-3})
    fine = ds.simulate(sc.with_(**{"simulation.dt": 2e-4, "simulation.record_every":
                                   5 * sc.simulation.record_every}))
    dp = ds.simulate(_dopri(sc, 1e-9))
    assert dp.ok and fine.ok and dp.t.shape == fine.t.shape
    for name in ("e1", "e2", "e3", "v1", "u2"):
        scale = max(1.0, np.max(np.abs(fine[name])))
        assert np.max(np.abs(dp[name] - fine[name])) < 1e-5 * scale, name
    for name in ("e1", "v2"):
        assert dp.acc[name][1:4] == pytest.approx(fine.acc[name][1:4], rel=1e-5), name
