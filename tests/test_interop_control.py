"""python-control interoperability (``dynsurf.interop``): parts, agreement, refusals, docs.

* the parts of :func:`~dynsurf.interop.to_control` have the scenario's names and sizes;
* the plant's ``dynamics`` is the compiled ``DERIV`` (bitwise), the controller's update and
  output are :meth:`dynsurf.Controller.step` (bitwise, with and without ``delay``);
* the discrete closed loop simulated by ``control.input_output_response`` reproduces
  ``ds.simulate`` in sampled timing to the last bit (P1, P1 behind a backlash, P2);
* the Python blocks of docs/interop.md run in order (co-simulation of the continuous plant
  with the discrete controller ≤ 1e-6 relative on e, an interconnect bitwise, a
  python-control plant under dynsurf's controller ≤ 1e-9 relative on the metrics);
* misuse is refused with one-line errors; ``import dynsurf`` does not import ``control``.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ct = pytest.importorskip("control")

import dynsurf as ds  # noqa: E402
from dynsurf import interop  # noqa: E402
from dynsurf.core.fnptr import DERIV  # noqa: E402
from dynsurf.plants.analysis import compiled_plant  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "interop.md"
SAMPLED = {"simulation.timing": "sampled", "simulation.dt": 2.5e-4, "simulation.Ts": 1e-3}


def _smd(**over):
    return ds.scenario("chen2016/smd-case1").with_(**{**SAMPLED, "simulation.t_final": 0.3,
                                                      **over})


def _one_line(err: pytest.ExceptionInfo) -> str:
    msg = str(err.value)
    assert "\n" not in msg and msg
    return msg


# --------------------------------------------------------------------------- names, sizes
def test_parts_have_the_scenario_names_and_sizes():
    sc = _smd()
    ctl = ds.controller(sc)
    plant = interop.to_control(sc, "plant")
    assert ct.isctime(plant, strict=True)
    assert (plant.input_labels, plant.state_labels, plant.output_labels) == (
        ["v"], ["x1", "x2"], ["x1", "x2"])
    assert plant.params == dict(sc.plant.params)
    act = interop.to_control(sc, "plant", actuator=True)
    assert act.input_labels == ["u"] and act.nstates == 2

    c = interop.to_control(sc, "controller")
    assert c.dt == ctl.Ts == 1e-3
    assert c.input_labels == ctl.measurement_names == ["x1", "x2"]
    assert c.output_labels == ctl.control_names == ["u"]
    assert c.nstates == ctl.state.size and c.state_labels[0] == "t_last"
    assert c.state_labels[1:8] == ["loop_x1", "loop_x2", "loop_int_e", "loop_beta2",
                                   "loop_W1", "loop_W2", "loop_eps_hat"]
    x0c = interop.initial_state(sc, "controller")
    assert x0c.size == c.nstates and math.isnan(x0c[0])

    cl = interop.to_control(sc, "closed_loop")
    assert cl.dt == 1e-3 and cl.ninputs == 0
    assert cl.output_labels == ds.simulate(sc.with_(**{"simulation.t_final": 0.01})).names
    assert cl.state_labels[:4] == ["x1", "x2", "plant_m[0]", "plant_m[1]"]
    assert cl.nstates == 2 + 2 + c.nstates == interop.initial_state(sc).size
    np.testing.assert_array_equal(interop.initial_state(sc, "closed_loop", [0.1, 0.2])[:2],
                                  [0.1, 0.2])

    # P2 (MIMO): three inputs, six states, the controls v1..v3
    p2 = ds.scenario("liu2016/mimo3")
    pp = interop.to_control(p2, "plant")
    assert pp.input_labels == ["u1", "u2", "u3"] and pp.nstates == 6
    assert pp.output_labels == pp.state_labels == list(p2.plant.states)
    pc = interop.to_control(p2, "controller")
    assert pc.output_labels == ["v1", "v2", "v3"] and pc.input_labels == pp.output_labels


def test_an_output_expression_adds_y():
    base = ds.scenario("chen2016/smd-case1")
    data = base.model_dump(by_alias=True, exclude={"provenance"})
    data["plant"]["outputs"] = ["2*x1"]
    plant = interop.to_control(ds.from_dict(data), "plant")
    assert plant.output_labels == ["x1", "x2", "y"]
    np.testing.assert_array_equal(plant.output(0.1, [0.3, 0.4], [1.0]), [0.3, 0.4, 0.6])


# ------------------------------------------------------------------------- bitwise parts
def test_plant_dynamics_is_the_compiled_deriv_bitwise():
    sc = _smd()
    fn = compiled_plant(sc.plant, "chen2016")
    p = list(sc.plant.params.values())
    plant = interop.to_control(sc, "plant")
    act = interop.to_control(sc, "plant", actuator=True)
    rng = np.random.default_rng(7)
    for _ in range(50):
        t = rng.uniform(0.0, 5.0)
        x = rng.normal(0.0, 2.0, 2)
        u = rng.normal(0.0, 20.0, 1)
        want = fn.evaluate(DERIV, t, x, u, p, 2)
        assert np.array_equal(plant.dynamics(t, x, u), want)
        sat = np.clip(u, -14.0, 14.0)  # the scenario's saturation, v_max = 14
        assert np.array_equal(act.dynamics(t, x, u), fn.evaluate(DERIV, t, x, sat, p, 2))
    # python-control's params override the plant's parameters
    heavy = dict(sc.plant.params, m=0.6)
    x, u = np.array([0.1, -0.2]), np.array([3.0])
    assert np.array_equal(plant.dynamics(0.5, x, u, params=heavy),
                          fn.evaluate(DERIV, 0.5, x, u, list(heavy.values()), 2))
    assert not np.array_equal(plant.dynamics(0.5, x, u), plant.dynamics(0.5, x, u, heavy))


def test_controller_update_and_output_are_controller_step_bitwise():
    sc = _smd()
    c = interop.to_control(sc, "controller")
    late = interop.to_control(sc, "controller", delay=True)
    ref = ds.controller(sc)
    rng = np.random.default_rng(3)
    xc = interop.initial_state(sc, "controller")
    dt = sc.simulation.dt
    prev = np.zeros(1)  # the initial held control (step memory m0)
    for k in range(200):
        t = 4 * k * dt  # the kernel's sample times
        meas = np.array([0.2 * math.sin(3 * t), 0.6 * math.cos(3 * t)]) + rng.normal(0, 1e-3, 2)
        u_ref = (ref.reset(t, meas) if k == 0 else ref.step(t, meas)).copy()
        # python-control's own time points (k·Ts) are taken on the kernel's grid (4k·dt)
        tp = k * 1e-3
        u = c.output(tp, xc, meas)
        assert np.array_equal(u, u_ref)
        assert np.array_equal(late.output(tp, xc, meas), prev)  # one sample late
        xc_next = c.dynamics(tp, xc, meas)
        assert np.array_equal(xc_next, ref.state)
        assert np.array_equal(late.dynamics(tp, xc, meas), xc_next)
        prev, xc = u_ref, xc_next
    # and through python-control's discrete simulation: the same controls
    T = np.arange(50) * 1e-3
    U = np.vstack([0.1 * np.sin(5 * T), np.cos(5 * T)])
    y = ct.input_output_response(c, T, U, interop.initial_state(sc, "controller")).outputs
    ref2 = ds.controller(sc)
    want = [(ref2.reset(0.0, U[:, 0]) if k == 0 else ref2.step(4 * k * dt, U[:, k]))[0]
            for k in range(T.size)]
    assert np.array_equal(np.asarray(y).reshape(-1), np.array(want))


# -------------------------------------------------------------------------- closed loop
@pytest.mark.parametrize("name, over, every", [
    ("chen2016/smd-case1", {"simulation.dt": 2.5e-4, "simulation.Ts": 1e-3}, 4),
    # a chain with memory: exact when Ts = dt (the controller commits its model per sample)
    ("cross/chen2016-smd-backlash", {"simulation.dt": 2.5e-4, "simulation.Ts": 2.5e-4}, 1),
    ("liu2016/mimo3", {"controller.variant": "corrected", "simulation.Ts": 2e-4,
                       "simulation.record_every": 1}, 1),
])
def test_closed_loop_reproduces_the_sampled_simulation_bit_for_bit(name, over, every):
    sc = ds.scenario(name).with_(**{"simulation.t_final": 0.3, "simulation.timing": "sampled",
                                    **over})
    res = ds.simulate(sc)
    assert res.ok
    cl = interop.to_control(sc, "closed_loop")
    n = int(round(0.3 / sc.simulation.Ts))
    resp = ct.input_output_response(cl, np.arange(n + 1) * cl.dt,
                                    X0=interop.initial_state(sc, "closed_loop"))
    rows = res.data[::every][: n + 1]
    assert cl.output_labels == res.names
    e = [k for k in res.names if re.fullmatch(r"e\d?", k)]
    assert e
    for k in e + ["y" if "y" in res.names else "y1"]:
        i = res.names.index(k)
        assert np.array_equal(resp.outputs[i], rows[:, i]), k
    assert np.array_equal(resp.outputs.T, rows)


# ------------------------------------------------------------------------------ the docs
def _doc_blocks() -> list[str]:
    text = DOC.read_text(encoding="utf-8")
    return re.findall(r"^```python\n(.*?)^```", text, flags=re.S | re.M)


def test_doc_recipes_run():
    blocks = _doc_blocks()
    assert len(blocks) == 4
    ns: dict[str, object] = {"__name__": "docs_interop"}
    for i, block in enumerate(blocks):
        exec(compile(block, f"docs/interop.md[python block {i + 1}]", "exec"), ns)  # noqa: S102
    assert ns["rel"] < 1e-6  # the co-simulation's agreement on e


def test_doc_layout():
    text = DOC.read_text(encoding="utf-8")
    tail = text.rstrip().splitlines()
    assert tail[-3:] == ["## Gymnasium", "", "See docs/gymnasium.md."]
    for word in ("dt = Ts", "t_last", "feedthrough", "delay=True", "incompatible timebases",
                 "pip install 'dynsurf[control]'"):
        assert word in text, word


# ------------------------------------------------------------------------- from_control
def test_from_control_accepts_a_state_space_model():
    # the undisturbed spring-mass-damper as control.ss: the expression plant's run with
    # E_amp = 0 (same plant function, other parameter values), metrics to 1e-9
    sc = ds.scenario("chen2016/smd-case1").with_(**{"simulation.t_final": 0.2,
                                                    "simulation.dt": 1e-3,
                                                    "plant.params.E_amp": 0.0})
    m, c, k = (sc.plant.params[n] for n in ("m", "c", "k"))
    lin = ct.ss([[0.0, 1.0], [-k / m, -c / m]], [[0.0], [1.0 / m]], [[1.0, 0.0]], 0.0)
    plant = interop.from_control(lin, scenario=sc)
    assert plant.order == 2 and plant.state_names == list(lin.state_labels)
    got = ds.simulate(sc, plant=plant).metrics()
    for name, val in ds.simulate(sc).metrics().items():
        assert got[name] == pytest.approx(val, rel=1e-9, abs=1e-300), name


def _smd_sys(**kw):
    def f(t, x, u, params):
        return [x[1], -x[0] - x[1] + u[0]]

    args = {"inputs": ["v"], "outputs": ["y"], "states": ["x1", "x2"], "name": "smd"}
    args.update(kw)
    out = args.pop("outfcn", lambda t, x, u, params: x[:1])
    return ct.nlsys(f, out, **args)


def test_from_control_refusals_are_one_line():
    sc = ds.scenario("chen2016/smd-case1")
    cases = [
        (_smd_sys(dt=0.01), ValueError, "discrete-time"),
        (_smd_sys(inputs=["v", "w"]), ValueError, "1 input"),
        (_smd_sys(outputs=["y", "y2"], outfcn=lambda t, x, u, p: x), ValueError, "1 output"),
        (_smd_sys(outfcn=lambda t, x, u, p: x[1:]), ValueError, "not z1 = x1"),
        (_smd_sys(outfcn=lambda t, x, u, p: x[:1] + u), ValueError, "not z1 = x1"),
        (ct.nlsys(lambda t, x, u, p: -x, lambda t, x, u, p: x[:1], inputs=1, outputs=1,
                  states=3), ValueError, "3 states but the scenario's controller has order 2"),
        (ct.tf([1.0], [1.0, 2.0, 3.0]), TypeError, r"control\.ss"),
    ]
    for sys_, kind, msg in cases:
        with pytest.raises(kind, match=msg) as err:
            interop.from_control(sys_, scenario=sc)
        _one_line(err)
    with pytest.raises(ValueError, match="runs under P1") as err:
        interop.from_control(_smd_sys(), scenario="liu2016/mimo3")
    _one_line(err)
    with pytest.raises(ValueError, match="x0 has 3 values for 2 states") as err:
        interop.from_control(_smd_sys(), [0.0, 0.0, 0.0])
    _one_line(err)
    # a model in other coordinates is accepted with z; its order then comes from z
    three = ct.nlsys(lambda t, x, u, p: [x[1], x[2] - x[0], u[0] - x[2]],
                     lambda t, x, u, p: x[:1], inputs=1, outputs=1, states=3)
    with pytest.raises(ValueError, match="z returns 3 coordinates"):
        interop.from_control(three, scenario=sc, z=lambda x, p: [x[0], x[1], x[2]])
    plant = interop.from_control(three, z=lambda x, p: [x[0], x[1], x[2] - x[0]])
    assert plant.order == 3 and plant.x0.tolist() == [0.0, 0.0, 0.0]


# --------------------------------------------------------------------------- to_control
def test_to_control_refusals_are_one_line():
    sc = _smd()
    backlash = ds.scenario("cross/chen2016-smd-backlash")
    data = sc.model_dump(by_alias=True, exclude={"provenance"})
    python_plant = ds.from_dict({**data, "plant": {"type": "python", "order": 2}})
    cases = [
        (lambda: interop.to_control(sc, "plants"), "part must be one of"),
        (lambda: interop.to_control(backlash, "plant", actuator=True),
         r"actuator\[0\] \(backlash_hysteresis\) has memory"),
        (lambda: interop.to_control(sc, "controller", actuator=True), "applies to part='plant'"),
        (lambda: interop.to_control(sc, "plant", delay=True), "applies to part='controller'"),
        (lambda: interop.to_control(python_plant, "plant"), "no compiled plant"),
        (lambda: interop.initial_state(sc, "closed_loop", [0.0]), "x0 has 1 values"),
    ]
    for call, msg in cases:
        with pytest.raises(ValueError, match=msg) as err:
            call()
        _one_line(err)
    # the chain without actuator=True is fine: inputs v, the chain's output
    assert interop.to_control(backlash, "plant").input_labels == ["v"]

    c = interop.to_control(sc, "controller")
    x0 = interop.initial_state(sc, "controller")
    with pytest.raises(ValueError, match="not on the scenario's time grid") as err:
        c.dynamics(1e-4, x0, [0.0, 0.0])
    _one_line(err)
    # python-control's default zero state is not a controller state
    with pytest.raises(ValueError, match="not after the state's last sample") as err:
        ct.input_output_response(c, np.arange(3) * 1e-3, 0.0, 0.0)
    _one_line(err)
    cl = interop.to_control(sc, "closed_loop")
    with pytest.raises(ValueError, match="not on the scenario's time grid"):
        ct.input_output_response(cl, 1e-4 + np.arange(3) * 1e-3, X0=interop.initial_state(sc))


def test_controller_failure_surfaces_from_the_update():
    # P2 far outside its prescribed bounds: the output falls back to the held control
    # (an interconnect's provisional evaluation), the update raises the law's status
    from dynsurf.engine.realtime import ControllerStopped

    sc = ds.scenario("liu2016/mimo3")
    c = interop.to_control(sc, "controller")
    x = c.dynamics(0.0, interop.initial_state(sc, "controller"), sc.plant.x0)
    bad = [50.0, 0.0, 0.5, -0.5, 0.5, 1.0]
    t = 4 * c.dt
    held = interop.to_control(sc, "controller", delay=True).output(t, x, bad)
    assert np.array_equal(c.output(t, x, bad), held) and np.all(np.isfinite(held))
    with pytest.raises(ControllerStopped, match="bound violated"):
        c.dynamics(t, x, bad)


# ------------------------------------------------------------------------ optional import
def test_import_dynsurf_does_not_import_control():
    code = ("import sys, dynsurf, dynsurf.interop; "
            "assert 'control' not in sys.modules, 'control imported'; print('ok')")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr[-2000:]


def test_missing_control_is_an_import_error_naming_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "control", None)  # `import control` now fails
    for call in (lambda: interop.to_control("chen2016/smd-case1", "plant"),
                 lambda: interop.initial_state("chen2016/smd-case1"),
                 lambda: interop.from_control(object())):
        with pytest.raises(ImportError, match=re.escape("pip install 'dynsurf[control]'")):
            call()


def test_a_control_system_is_accepted_as_the_plant_of_simulate():
    control = pytest.importorskip("control")
    import dynsurf as ds
    from dynsurf.interop import from_control

    sc = ds.scenario("chen2016/smd-case1").with_(**{"simulation.t_final": 0.1,
                                                   "simulation.dt": 1e-3})
    par = dict(sc.plant.params)

    def upd(t, x, u, params):
        m, c, k = par["m"], par["c"], par["k"]
        return [x[1], (-k * x[0] - c * x[1] + u[0]) / m
                + par["E_amp"] * math.sin(par["E_omega"] * t)]

    sys = control.nlsys(upd, lambda t, x, u, params: x[0], inputs=1, outputs=1, states=2)
    a = ds.simulate(sc, plant=sys, record=False).metrics()
    b = ds.simulate(sc, plant=from_control(sys, scenario=sc), record=False).metrics()
    assert a == b
