"""Bad input through the Python API: one-line errors, partial results kept, size guards."""

from __future__ import annotations

import os

import pytest

import dynsurf as ds
from dynsurf.engine.batch import BatchError

SHORT = {"simulation.t_final": 0.3, "simulation.dt": 1e-3}


def _sc():
    return ds.scenario("chen2016/smd-case1").with_(**SHORT)


@pytest.mark.parametrize("arg", [None, 3, 2.5, ["chen2016/smd-case1"]])
def test_simulate_refuses_what_is_not_a_scenario(arg):
    with pytest.raises(TypeError, match="expected a Scenario") as err:
        ds.simulate(arg)
    assert "\n" not in str(err.value)


def test_simulate_accepts_a_builtin_name():
    res = ds.simulate("chen2016/smd-case1", record=False)
    name = ds.scenario("chen2016/smd-case1").scenario.name
    assert res.ok and res.scenario["scenario"]["name"] == name


def test_on_failure_is_checked():
    with pytest.raises(ValueError, match="on_failure must be"):
        ds.simulate(_sc(), on_failure="bogus")


@pytest.mark.parametrize("method", ["BDF", "Radau", "LSODA"])
def test_implicit_adaptive_methods_run(method):
    # they pass strided state views (Jacobian columns): once an 80-line numba traceback
    sc = _sc().with_(**{"simulation.solver": "adaptive", "simulation.method": method,
                        "simulation.t_final": 0.1})
    res = ds.simulate(sc)
    ref = ds.simulate(_sc().with_(**{"simulation.t_final": 0.1}))
    assert res.ok
    assert res.metrics()["IAE"] == pytest.approx(ref.metrics()["IAE"], rel=1e-3)


def test_bad_override_keeps_the_runs_already_computed():
    ovs = [{"plant.params.m": 0.3 + 0.01 * i} for i in range(6)]
    ovs += [{"plant.params.m": -1.0}, {"plant.params.m": 0.4}]
    with pytest.raises(BatchError, match=r"^overrides\[6\]: field plant\.params\.m") as err:
        ds.simulate_batch(_sc(), ovs, workers=2)
    part = err.value.partial
    assert [s.name for s in part.status[:6]] == ["ok"] * 6
    assert [s.name for s in part.status[6:]] == ["not run", "not run"]
    alone = ds.simulate(_sc().with_(**ovs[3]), record=False).metrics()
    assert part.metrics[3] == alone
    rec = ds.simulate_batch(_sc(), ovs, workers=2, on_error="record")
    assert rec.status[6].name == "invalid input" and "overrides[6]" in rec.status[6].message
    assert rec.status[7].ok and rec.metrics[7] == ds.simulate(
        _sc().with_(**ovs[7]), record=False).metrics()
    with pytest.raises(ValueError, match="on_error must be"):
        ds.simulate_batch(_sc(), ovs, on_error="skip")


def test_empty_batch_to_pandas():
    pytest.importorskip("pandas")
    frame = ds.simulate_batch(_sc(), [], workers=1).to_pandas()
    assert frame.shape[0] == 0 and "IAE" in frame.columns


def test_size_guards_refuse_before_allocating(monkeypatch):
    sc = ds.scenario("chen2016/smd-case1").with_(**{"simulation.t_final": 1e9})
    with pytest.raises(ValueError, match=r"needs ≈ .* GB \(limit .*DYNSURF_MAX_RUN_MB\)"):
        ds.simulate(sc)
    with pytest.raises(ValueError, match=r"steps exceeds the limit .*DYNSURF_MAX_STEPS"):
        ds.simulate(sc, record=False)
    monkeypatch.setenv("DYNSURF_MAX_RUN_MB", "0.5")
    with pytest.raises(ValueError, match="DYNSURF_MAX_RUN_MB"):
        ds.simulate(_sc().with_(**{"simulation.t_final": 5.0}))
    with pytest.raises(BatchError, match=r"overrides\[0\]: simulation: recording"):
        ds.simulate_batch(_sc(), [{"simulation.t_final": 5.0}], record=True)
    monkeypatch.setenv("DYNSURF_MAX_RUN_MB", "lots")
    with pytest.raises(ValueError, match="DYNSURF_MAX_RUN_MB must be a number"):
        ds.simulate(_sc())


def test_scenario_paths(tmp_path):
    with pytest.raises(ds.ScenarioError, match="is a folder"):
        ds.load(tmp_path)
    with pytest.raises(ds.ScenarioError, match="empty scenario name"):
        ds.load("")
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"\xff\xfe[scenario]")
    with pytest.raises(ds.ScenarioError, match="not UTF-8 text"):
        ds.load(bad)
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    with pytest.raises(ds.ScenarioError, match="not a regular file"):
        ds.load(fifo)  # once blocked forever
    src = ds.scenarios.loader.resolve("chen2016/smd-case1").read_bytes()
    bom = tmp_path / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf" + src)
    assert ds.load(bom) == ds.scenario("chen2016/smd-case1")
