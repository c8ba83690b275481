"""P2's closed loop (MIMO plant + hysteresis + PPC DSC) at the level of whole runs."""

import copy
import math

import numpy as np
import pytest
from scipy.optimize import brentq

import dynsurf as ds
from dynsurf.blocks.hysteresis import RK4_REAL_STABILITY_LIMIT, backlash_step
from dynsurf.blocks.performance import performance_function
from dynsurf.core.layout import BOUND_VIOLATION, INVALID_STEP, SINGULAR
from dynsurf.engine.simulate import pack

HYST = {"type": "backlash_hysteresis", "c": 3.1635, "xi": 5.0, "B": 0.345}


def sub_ctrl(k, alpha, **kw):
    d = {"k": k, "alpha": alpha, "gamma": 1.0, "tau": 1.0, "beta": 2.0, "leakage": 0.1,
         "mu": 1.0, "rho_hat0": 0.0, "ppc": {"rho0": 3.0, "rho_inf": 0.3, "l": 1.0,
                                              "delta": 0.8}}
    d.update(kw)
    return d


#: A made-up plant: subsystem 1 of order 3, subsystem 2 of order 2, coupled both ways
#: (f_{2,1} ← x_{1,1}, f_{1,3} ← x_{2,1}, f_{2,2} ← x_{1,2}), a time-varying disturbance.
N3 = {
    "scenario": {"name": "test/n3", "study": "test"},
    "simulation": {"t_final": 6.0, "dt": 1e-3, "t_window": 4.0},
    "plant": {"type": "expr", "states": ["x1_1", "x1_2", "x1_3", "x2_1", "x2_2"],
              "inputs": ["u1", "u2"], "outputs": ["x1_1", "x2_1"],
              "strict_feedback": {
                  "f": ["0", "0", "-x1_1 + 0.5*sin(x2_1)", "0.2*x1_1",
                        "-x2_1 + 0.3*cos(x1_2)"],
                  "g": ["1", "1", "1", "1", "2"],
                  "d": ["0", "0", "0", "0", "0.1*sin(t)"]},
              "x0": [0.2, 0.0, 0.0, -0.1, 0.0]},
    "actuator": HYST,
    "references": [{"type": "sinusoids", "terms": [{"amplitude": 0.5, "omega": 1.0}]},
                   {"type": "sinusoids", "terms": [{"amplitude": 0.3, "omega": 2.0}]}],
    "controller": {"type": "liu2016", "variant": "corrected", "subsystems": [
        sub_ctrl([4.0, 6.0, 8.0], [0.02, 0.02],
                 networks=[{"step": 3, "inputs": ["x1_1", "x1_2", "x1_3"], "n_nodes": 5,
                            "lo": -1.0, "hi": 1.0, "width": 1.0}]),
        sub_ctrl([8.0, 8.0], [0.02],
                 networks=[{"step": 2, "inputs": ["x1_1", "u1", "x2_1", "x2_2"], "n_nodes": 4,
                            "lo": -1.0, "hi": 1.0, "width": 1.0, "W0": 0.1}])]},
}


def n3(**over):
    d = copy.deepcopy(N3)
    for path, val in over.items():
        node = d
        keys = path.split(".")
        for k in keys[:-1]:
            node = node[int(k)] if k.isdigit() else node[k]
        node[keys[-1]] = val
    return ds.from_dict(d)


def _plant_rhs(t, x, u):
    """The N3 plant written out by hand (independently of the expression compiler)."""
    x11, x12, x13, x21, x22 = x
    return np.array([x12, x13, -x11 + 0.5 * math.sin(x21) + u[0],
                     0.2 * x11 + x22, -x21 + 0.3 * math.cos(x12) + 0.1 * math.sin(t) + 2.0 * u[1]])


@pytest.fixture(scope="module")
def n3_run():
    return ds.simulate(n3(), on_failure="raise")


def test_n3_corrected_variant_tracks_inside_the_bounds(n3_run):
    r = n3_run
    assert r.ok
    late = r.t >= 4.0
    for j, amp in ((1, 0.5), (2, 0.3)):
        assert r[f"min_margin{j}"][-1] > 0 and r[f"t_first_violation{j}"][-1] == -1.0
        assert np.all(r[f"lower{j}"] < r[f"e{j}"]) and np.all(r[f"e{j}"] < r[f"upper{j}"])
        # z → 0 means e → ς(M + M̄)/2, the middle of the (asymmetric) envelope, not e → 0
        mid = 0.5 * (r[f"lower{j}"] + r[f"upper{j}"])
        assert np.max(np.abs(r[f"e{j}"] - mid)[late]) < 0.15 * amp
        assert np.max(np.abs(r[f"z{j}_1"][late])) < 0.5


def test_n3_without_ppc_tracks_zero():
    r = ds.simulate(n3(**{"controller.ppc": False}), on_failure="raise")
    late = r.t >= 4.0
    for j, amp in ((1, 0.5), (2, 0.3)):
        assert np.max(np.abs(r[f"e{j}"][late])) < 0.15 * amp
        np.testing.assert_array_equal(r[f"z{j}_1"], r[f"e{j}"])  # z := e, r := 1, h := ẏ_d
        assert np.all(r[f"r{j}"] == 1.0)
        np.testing.assert_array_equal(r[f"h{j}"], r[f"yd_dot{j}"])


def test_n3_state_derivatives_match_finite_differences(n3_run):
    r = n3_run
    dt = r.t[1] - r.t[0]
    k = np.arange(5, r.t.size - 5, 37)  # interior samples
    fd = lambda name: (r[name][k + 1] - r[name][k - 1]) / (2 * dt)  # noqa: E731
    # plant: the recorded trajectory obeys the hand-written plant with the recorded u
    xs = np.column_stack([r[n] for n in ("x1_1", "x1_2", "x1_3", "x2_1", "x2_2")])
    us = np.column_stack([r["u1"], r["u2"]])
    want = np.array([_plant_rhs(r.t[i], xs[i], us[i]) for i in k])
    for col, name in enumerate(("x1_1", "x1_2", "x1_3", "x2_1", "x2_2")):
        np.testing.assert_allclose(fd(name), want[:, col], rtol=2e-3, atol=2e-3)
    # filters: α ẋ^c + x^c = x^d, and the recorded ẋ^c is the trajectory's derivative
    for name, alpha in (("1_2", 0.02), ("1_3", 0.02), ("2_2", 0.02)):
        np.testing.assert_allclose(fd(f"xc{name}"), r[f"xc_dot{name}"][k], rtol=5e-3, atol=5e-3)
        np.testing.assert_allclose(r[f"xc_dot{name}"], (r[f"xd{name}"] - r[f"xc{name}"]) / alpha,
                                   rtol=1e-9, atol=1e-9)
    # step 1 without a network: a_{j,1} feeds nothing and is held at 0 (eq. 19 applies with a
    # step-1 network, tests/test_equations_p2.py); the model (eq. 22) has no network term
    for j, g1, xnext in ((1, 1.0, "x1_2"), (2, 1.0, "x2_2")):
        rr = r[f"r{j}"][k]
        assert np.all(r[f"a{j}_1"] == 0.0)
        np.testing.assert_array_equal(r[f"sigma{j}_1"], r[f"s{j}_1"])  # σ_1 = s_1 − a_1
        xhdot = rr * g1 * r[xnext][k] + 2.0 * r[f"eta{j}_1"][k]
        np.testing.assert_allclose(fd(f"xhat{j}_1"), xhdot, rtol=2e-3, atol=2e-3)
    # corrected last step: a_n ≡ 0, model with the input (spec §3.9), d_{2,2} = 0.1 sin t
    assert np.all(r["a1_3"] == 0.0) and np.all(r["a2_2"] == 0.0)
    xh13 = r["nn1_3"][k] + 1.0 * r["u1"][k] + 2.0 * r["eta1_3"][k]
    np.testing.assert_allclose(fd("xhat1_3"), xh13, rtol=2e-3, atol=2e-3)
    xh22 = r["nn2_2"][k] + 2.0 * r["u2"][k] + 2.0 * r["eta2_2"][k] + 0.1 * np.sin(r.t[k])
    np.testing.assert_allclose(fd("xhat2_2"), xh22, rtol=2e-3, atol=2e-3)
    # ρ̂ law (eq. 45) with c̄ = c
    c = HYST["c"]
    for j, gn, sn in ((1, 1.0, "1_3"), (2, 2.0, "2_2")):
        want = (r[f"sigma{sn}"][k] * gn * c + r[f"eta{sn}"][k] * gn * c - r[f"rho_hat{j}"][k])
        np.testing.assert_allclose(fd(f"rho_hat{j}"), want, rtol=2e-3, atol=2e-3)


def test_hysteresis_output_follows_the_closed_form_step_by_step(n3_run):
    r = n3_run
    for j in (1, 2):
        u, v = r[f"u{j}"], r[f"v{j}"]
        pred = np.array([backlash_step(u[i], v[i], v[i + 1], 3.1635, 5.0, 0.345)
                         for i in range(0, u.size - 1)])
        np.testing.assert_allclose(u[1:], pred, rtol=1e-12, atol=1e-12)
    # the initial move from (u0, v0) = (0, 0) to v(0) also follows the closed form
    assert r["u1"][0] == pytest.approx(backlash_step(0.0, 0.0, r["v1"][0], 3.1635, 5.0, 0.345))


def test_ode_hysteresis_agrees_with_the_closed_form_as_dt_shrinks():
    diffs = []
    for dt in (4e-4, 2e-4, 1e-4):
        over = {"simulation.t_final": 1.0, "simulation.dt": dt}
        a = ds.simulate(n3(**over), on_failure="raise")
        b = ds.simulate(n3(**over, **{"actuator": {**HYST, "mode": "ode"}}), on_failure="raise")
        assert b.settings["hysteresis_mode"] == "ode"
        diffs.append(max(np.max(np.abs(a[f"u{j}"] - b[f"u{j}"])) for j in (1, 2)))
    # RK4 on eq. 2 with a backward-difference v̇ converges to the exact closed form
    assert 0 < diffs[2] < diffs[1] / 4 < diffs[0] / 16
    assert diffs[2] < 1e-6


def test_ode_hysteresis_refuses_an_unstable_step():
    # P2's study with the printed law: v jumps as soon as η leaves 0 (spec §3.9)
    sc = ds.scenario("liu2016/mimo3").with_(**{"actuator.mode": "ode",
                                               "simulation.t_final": 0.01})
    r = ds.simulate(sc, on_failure="ignore")
    assert r.status.code == INVALID_STEP
    assert 0 < r.status.time <= 1e-4  # an RK4 stage of the first step
    assert r.status.where.startswith("subsystem 1:")
    assert r.status.value >= RK4_REAL_STABILITY_LIMIT
    assert r.t.size == 1  # only t = 0 was accepted


def test_literal_law_is_singular_at_the_papers_initialisation():
    sc = ds.scenario("liu2016/mimo3").with_(**{"controller.law": "literal",
                                               "simulation.t_final": 0.01})
    r = ds.simulate(sc, on_failure="ignore")
    assert r.status.code == SINGULAR and r.status.time == 0.0
    assert "eta1_2" in r.status.where and r.status.value == 0.0


def test_guard_counts_accepted_steps_with_small_prediction_error():
    sc = ds.scenario("liu2016/mimo3").with_(**{"controller.ppc": False,
                                               "simulation.t_final": 0.5,
                                               "simulation.record_every": 1})
    r = ds.simulate(sc, on_failure="raise")
    eps = sc.controller.eps_eta
    for j in (1, 2, 3):
        active = (r[f"eta{j}_2"][1:] ** 2 < eps).sum()
        assert r[f"guard{j}"][-1] == active


# --------------------------------------------------------------- constructed violations
def _drift_case(slope, e0, rho0=2.0, rho_inf=1.0, l=1.0, delta=0.5, dt=1e-4):
    """Subsystem 2's output drifts as e2(t) = e0 + slope·t, whatever the control does.

    ẋ_{2,1} = slope + x_{2,2}, ẋ_{2,2} = 1e-9·u_2 with x_{2,2}(0) = 0, and y_2d = 0: with the
    printed law (v does not scale with 1/g) the input moves x_{2,2} by < 1e-7 over the run.
    Subsystem 1 sits still (ẋ = 0) well inside its bounds.
    """
    d = {
        "scenario": {"name": "test/drift", "study": "test"},
        "simulation": {"t_final": 3.0, "dt": dt},
        "plant": {"type": "expr", "states": ["x1_1", "x1_2", "x2_1", "x2_2"],
                  "inputs": ["u1", "u2"], "outputs": ["x1_1", "x2_1"],
                  "params": {"slope": slope},
                  "strict_feedback": {"f": ["0", "0", "slope", "0"],
                                      "g": ["1", "1e-9", "1", "1e-9"]},
                  "x0": [0.1, 0.0, e0, 0.0]},
        "actuator": HYST,
        "references": [{"type": "step", "amplitude": 0.0}, {"type": "step", "amplitude": 0.0}],
        "controller": {"type": "liu2016", "variant": "printed", "subsystems": [
            sub_ctrl([1.0, 1.0], [0.05]),
            sub_ctrl([1.0, 1.0], [0.05], ppc={"rho0": rho0, "rho_inf": rho_inf, "l": l,
                                              "delta": delta})]},
    }
    return ds.from_dict(d)


@pytest.mark.parametrize("slope,e0,side", [(100.0, 0.0, "upper"), (-100.0, -0.1, "lower")])
def test_violation_is_reported_at_the_right_time(slope, e0, side):
    rho0, rho_inf, l, dt = 2.0, 1.0, 1.0, 1e-4
    r = ds.simulate(_drift_case(slope, e0), on_failure="ignore")
    assert r.status.code == BOUND_VIOLATION
    # e0 >= 0: −δς < e < ς; e0 < 0: −ς < e < δς (eqs. 5-6).  The crossing of the bound:
    bound = 1.0 if side == "upper" else -1.0

    def gap(t):
        rho, _ = performance_function(t, rho0, rho_inf, l)
        return e0 + slope * t - bound * rho

    t_cross = brentq(gap, 0.0, 1.0, xtol=1e-14)
    assert abs(r.status.time - t_cross) <= dt
    assert r.status.where.startswith(f"subsystem 2: margin of e2 to its {side} bound")
    assert -abs(slope) * dt <= r.status.value <= 0.0
    # everything up to the stop is kept; subsystem 1 never came close
    assert r.t[-1] <= r.status.time < r.t[-1] + dt
    assert np.all(r["margin2"] > 0) and r["min_margin1"][-1] > 1.0
    # the trajectory is the constructed one
    np.testing.assert_allclose(r["e2"], e0 + slope * r.t, atol=1e-6)


def test_without_ppc_the_crossing_is_recorded_but_not_stopped():
    sc = _drift_case(100.0, 0.0).with_(**{"controller.ppc": False,
                                          "simulation.t_final": 0.05})
    r = ds.simulate(sc, on_failure="raise")
    t_cross = brentq(lambda t: 100.0 * t - performance_function(t, 2.0, 1.0, 1.0)[0], 0, 1)
    assert abs(r["t_first_violation2"][-1] - t_cross) <= 1e-4
    assert r["t_first_violation1"][-1] == -1.0
    assert r["min_margin2"][-1] < 0


# ------------------------------------------------------------------------ bookkeeping
def test_settings_record_the_variant_and_names(n3_run):
    s = n3_run.settings
    assert s["scheme"] == "liu2016-corrected" and s["variant"] == "corrected"
    assert s["ppc"] is True and s["sign_eq19"] == "proof" and s["hysteresis_mode"] == "closed_form"
    assert s["orders"] == [3, 2]
    for name in ("y1", "e2", "v1", "u2", "rho1", "lower2", "upper1", "margin2", "z1_1",
                 "sigma1_3", "eta2_2", "rho_hat1", "guard2", "W_norm1_3", "W_norm2_2"):
        assert name in n3_run.names
    assert "W_norm1_1" not in n3_run.names  # no step-1 network


def test_packed_family_refuses_the_adaptive_solver():
    assert pack(n3()).has_memory
    with pytest.raises(ValueError, match="step memory"):
        ds.simulate(n3(**{"simulation.solver": "adaptive"}))


def test_sampled_timing_runs():
    r = ds.simulate(n3(**{"simulation.timing": "sampled", "simulation.Ts": 2e-3,
                          "simulation.t_final": 2.0}), on_failure="raise")
    assert r.ok and np.max(np.abs(r["e1"][r.t > 1.5])) < 0.2


@pytest.mark.parametrize("over,field", [
    ({"controller.subsystems": N3["controller"]["subsystems"][:1]}, "subsystems"),
    ({"controller.subsystems.0.k": [4.0, 6.0]}, "order"),
    ({"controller.subsystems.0.alpha": [0.02]}, "alpha"),
    ({"controller.subsystems.1.gamma": [1.0, 2.0, 3.0]}, "gamma"),
    ({"references": N3["references"][:1]}, "references"),
    # no backlash block to default c̄ from: c_bar must be given
    ({"actuator": {"type": "saturation", "v_max": 1.0}}, "subsystems[0].c_bar: is required"),
    ({"actuator": {**HYST, "B": 4.0}}, "actuator.B"),
    ({"actuator": {**HYST, "c": [3.0, 3.0, 3.0]}}, "actuator.c"),
    ({"controller.step1_nn": True}, "step-1 network"),
    ({"controller.subsystems.0.ppc": {"rho0": 1.0, "rho_inf": 2.0, "l": 1.0, "delta": 0.5}},
     "rho0"),
    ({"controller.subsystems.0.ppc": {"rho0": 3.0, "rho_inf": 1.0, "l": 1.0, "delta": 1.5}},
     "delta"),
])
def test_bad_scenarios_give_one_line_errors(over, field):
    with pytest.raises(ds.ScenarioError) as err:
        n3(**over)
    msg = str(err.value)
    assert "\n" not in msg and field in msg


def test_network_inputs_are_checked():
    net = {"step": 2, "inputs": ["x1_1", "u2"], "n_nodes": 3, "lo": -1.0, "hi": 1.0,
           "width": 1.0}
    with pytest.raises(ds.ScenarioError, match="earlier subsystem"):
        n3(**{"controller.subsystems.1.networks": [net]})
    with pytest.raises(ds.ScenarioError, match="unknown signal 'x3_1'"):
        n3(**{"controller.subsystems.1.networks": [{**net, "inputs": ["x3_1"]}]})
    with pytest.raises(ds.ScenarioError, match="one value per input"):
        n3(**{"controller.subsystems.1.networks": [{**net, "lo": [-1.0, -1.0, -1.0]}]})
    with pytest.raises(ds.ScenarioError, match="perfect power"):
        n3(**{"controller.subsystems.1.networks": [{**net, "layout": "tensor"}]})


def test_tensor_layout_and_two_sigma_networks_run():
    net = {"step": 2, "inputs": ["x2_1", "x2_2"], "layout": "tensor", "per_dim": [3, 2],
           "lo": [-1.0, -2.0], "hi": [1.0, 2.0], "width": 1.0, "two_sigma_sq": True}
    sc = n3(**{"controller.subsystems.1.networks": [net], "simulation.t_final": 0.5})
    r = ds.simulate(sc, on_failure="raise")
    assert "W_norm2_2" in r.names and r.ok


def test_chen2016_scenarios_still_validate(p1):
    sc = ds.from_dict(p1())
    assert sc.controller.type == "chen2016" and sc.references is None
    d = p1()
    d.pop("reference")
    with pytest.raises(ds.ScenarioError, match="reference is required"):
        ds.from_dict(d)
    d = p1()
    d["plant"] = N3["plant"]
    with pytest.raises(ds.ScenarioError, match="SISO"):
        ds.from_dict(d)
