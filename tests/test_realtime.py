"""The step-by-step controller: the sampled simulation to the last bit, state save/restore, errors.

A :class:`dynsurf.Controller` stepped against a :class:`dynsurf.PlantSimulator` (the same
plant, integrated by the kernel's RK4 with the control held) must reproduce
``simulate(timing="sampled")`` exactly: same compiled code, same operations.
"""

from __future__ import annotations

import numpy as np
import pytest

import dynsurf as ds
from dynsurf.engine.realtime import ControllerStopped


def _closed_loop(sc, n_samples):
    ctl = ds.controller(sc)
    plant = ds.PlantSimulator(sc)
    u = ctl.reset(0.0, plant.reset()).copy()
    plant.sync(ctl)
    names = list(ctl.signals)
    rows = [[ctl.signals[k] for k in names]]
    for _ in range(n_samples):
        xp = plant.advance(u)
        u = ctl.step(plant.time, xp).copy()
        rows.append([ctl.signals[k] for k in names])
    return names, np.array(rows)


@pytest.mark.parametrize("name, over, every", [
    ("chen2016/smd-case1", {"simulation.dt": 2.5e-4, "simulation.Ts": 1e-3}, 4),
    ("chen2016/fj-step", {"simulation.dt": 1e-4, "simulation.Ts": 2e-4}, 2),
    # a chain with memory (backlash) and P2's hysteresis: exact when Ts = dt (module doc)
    ("cross/chen2016-smd-backlash", {"simulation.dt": 2.5e-4, "simulation.Ts": 2.5e-4}, 1),
    ("liu2016/mimo3", {"controller.variant": "corrected", "simulation.Ts": 2e-4,
                       "simulation.record_every": 1}, 1),
])
def test_controller_reproduces_the_sampled_simulation_bit_for_bit(name, over, every):
    sc = ds.scenario(name).with_(**{"simulation.t_final": 0.3, "simulation.timing": "sampled",
                                    **over})
    res = ds.simulate(sc)
    assert res.ok
    n = int(round(0.3 / sc.simulation.Ts))
    names, rows = _closed_loop(sc, n)
    assert names == res.names
    np.testing.assert_array_equal(rows, res.data[::every][: n + 1])


def test_state_restore_gives_the_same_continuation():
    sc = ds.scenario("chen2016/smd-case1").with_(**{
        "simulation.timing": "sampled", "simulation.dt": 2.5e-4, "simulation.Ts": 1e-3})
    ctl = ds.controller(sc)
    plant = ds.PlantSimulator(sc)
    u = ctl.reset(0.0, plant.reset()).copy()
    plant.sync(ctl)
    for _ in range(200):
        u = ctl.step(plant.time + sc.simulation.Ts, plant.advance(u)).copy()
    saved = ctl.state
    xs = [plant.advance(u).copy() for _ in range(1)]
    t = plant.time
    first = [ctl.step(t + k * 1e-3, xs[0] + 1e-3 * k).copy() for k in range(50)]
    ctl.set_state(saved)
    again = [ctl.step(t + k * 1e-3, xs[0] + 1e-3 * k).copy() for k in range(50)]
    np.testing.assert_array_equal(np.array(first), np.array(again))
    with pytest.raises(ValueError, match="expected .* values"):
        ctl.set_state(saved[:-1])


def test_bad_measurements_are_one_line_errors_and_change_nothing():
    ctl = ds.controller("chen2016/smd-case1")
    assert ctl.measurement_names == ["x1", "x2"] and ctl.control_names == ["u"]
    with pytest.raises(RuntimeError, match="before reset"):
        ctl.step(0.1, [0.0, 0.0])
    ctl.reset(0.0, [0.0, 0.0])
    before = ctl.state
    cases = [([0.0], "expected 2 values"), ([0.0, np.nan], "x2 = nan is not finite"),
             (np.array([np.inf, 0.0]), "x1 = inf is not finite"), ("ab", "expected 2"),
             ([[0.0, 1.0, 2.0]], "expected 2 values")]
    for meas, msg in cases:
        with pytest.raises(ValueError, match=msg) as err:
            ctl.step(0.01, meas)
        assert "\n" not in str(err.value) and "measurement" in str(err.value)
        np.testing.assert_array_equal(ctl.state, before)
    for t in (0.0, -1.0, np.inf, np.nan, [0.01], "0.01", None):  # not a later finite time
        with pytest.raises(ValueError, match="controller.step: t = .* must be a finite number "
                                             "after the previous sample t = 0.0") as err:
            ctl.step(t, [0.0, 0.0])
        assert "\n" not in str(err.value)
        np.testing.assert_array_equal(ctl.state, before)
    for t0 in (np.nan, np.inf, "soon", [0.0]):
        with pytest.raises(ValueError, match="controller.reset t0 must be a finite number"):
            ctl.reset(t0, [0.0, 0.0])
        with pytest.raises(ValueError, match="plant.reset t0 must be a finite number"):
            ds.PlantSimulator(ds.scenario("chen2016/smd-case1")).reset(t0)
    np.testing.assert_array_equal(ctl.state, before)
    u = ctl.step(0.01, [0.0, 0.0])
    assert np.all(np.isfinite(u)) and u.shape == (1,)


def test_signals_are_named_and_a_failing_law_stops():
    ctl = ds.controller("liu2016/mimo3")
    assert ctl.control_names == ["v1", "v2", "v3"] and len(ctl.measurement_names) == 6
    ctl.reset()
    sig = ctl.signals
    for name in ("e1", "rho1", "margin3", "s1_2", "W_norm2_2"):
        assert name in sig and np.isfinite(sig[name])
    # far outside its prescribed bounds the law refuses (a bound violation), with its status
    with pytest.raises(ControllerStopped, match="bound violated"):
        ctl.step(ctl.Ts, [50.0, 0.0, 0.5, -0.5, 0.5, 1.0])
    with pytest.raises(RuntimeError, match="after a failed step"):
        ctl.step(2 * ctl.Ts, [1.0, -1.0, 0.5, -0.5, 0.5, 1.0])


def test_c_entry_is_the_same_step():
    sc = ds.scenario("chen2016/smd-case1").with_(**{
        "simulation.timing": "sampled", "simulation.dt": 2.5e-4, "simulation.Ts": 1e-3})
    ctl = ds.controller(sc)
    plant = ds.PlantSimulator(sc)
    x0 = plant.reset().copy()
    ce = ctl.c_entry()
    assert ce.address > 0 and "dynsurf_step" in ce.signature
    uc = np.zeros(ce.n_controls)
    assert ce.call(0, 0.0, x0, uc) == 0
    u = ctl.reset(0.0, x0).copy()
    assert uc[0] == u[0]
    plant.sync(ctl)
    for _ in range(200):
        xp = plant.advance(u).copy()
        u = ctl.step(plant.time, xp).copy()
        assert ce.call(1, plant.time, xp, uc) == 0
        assert uc[0] == u[0]
    # a non-finite measurement is refused by the C entry too (code -1), nothing changed
    before = ce.buffer.copy()
    assert ce.call(1, plant.time + 1e-3, np.array([np.nan, 0.0]), uc) == -1
    np.testing.assert_array_equal(ce.buffer[:-4], before[:-4])  # all but the info words


def test_the_recipe_of_docs_realtime_runs():
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "realtime.md").read_text(
        encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks
    for code in blocks:
        scope: dict = {}
        exec(compile(code, "docs/realtime.md", "exec"), scope)  # the documentation's own code
        assert abs(scope["ctl"].signals["e"]) < 0.05
