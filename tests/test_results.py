"""Result object: signals, metrics, conversion to CSV, MATLAB and pandas, plots."""

import json

import numpy as np
import pytest
from scipy.io import loadmat

import dynsurf as ds
from conftest import p1_dict
from dynsurf import metrics as M


@pytest.fixture(scope="module")
def res():
    return ds.simulate(ds.from_dict(p1_dict(simulation__t_final=0.5)))


def test_named_signals_and_metrics(res):
    assert {"y", "y_d", "e", "u", "v", "s1", "s2", "W_norm", "eps_hat"} <= set(res.names)
    assert np.allclose(res["e"], res["y"] - res["y_d"], atol=1e-15)
    m = res.metrics()
    # the online accumulators integrate the RK4 stage values (fourth order); the pure
    # functions over the stored series use the trapezoid (metrics.py): equal up to the
    # trapezoid's O(dt²) error, not bit for bit
    assert m["IAE"] == pytest.approx(M.iae(res.t, res["e"]), rel=1e-5)
    assert m["ISDV"] == pytest.approx(M.isdv(res.t, res["v"]), rel=1e-4)
    assert m["IAE"] != M.iae(res.t, res["e"])
    with pytest.raises(KeyError, match="no signal 'nope'"):
        res["nope"]


def test_csv_mat_pandas_roundtrip(res, tmp_path):
    res.to_csv(tmp_path / "r.csv")
    back = np.loadtxt(tmp_path / "r.csv", delimiter=",", skiprows=1)
    header = (tmp_path / "r.csv").read_text().splitlines()[0].split(",")
    assert header == ["t", *res.names]
    assert np.array_equal(back[:, 0], res.t) and np.array_equal(back[:, 1:], res.data)
    res.to_mat(tmp_path / "r.mat")
    mat = loadmat(tmp_path / "r.mat")
    assert np.array_equal(mat["e"].ravel(), res["e"])
    meta = json.loads(str(mat["meta"][0]))
    assert meta["settings"]["dt"] == res.settings["dt"]
    df = res.to_pandas()
    assert list(df.columns) == res.names and df.index.name == "t"
    res.save(tmp_path / "out", "run1")
    saved = json.loads((tmp_path / "out" / "run1.json").read_text())
    assert saved["metrics"]["IAE"] == res.metrics()["IAE"]
    assert saved["scenario"]["controller"]["lambda"] == 1.0


def test_plot_returns_a_figure(res, tmp_path):
    fig = res.plot("y", "e", "u")
    assert len(fig.axes) == 3
    fig.savefig(tmp_path / "p.png")
    assert (tmp_path / "p.png").stat().st_size > 1000


def test_rerun_from_saved_scenario_is_identical(res):
    again = ds.simulate(ds.from_dict(res.scenario))
    assert np.array_equal(again.data, res.data)


def test_metrics_without_time_series_come_from_the_online_accumulators(res):
    sc = ds.from_dict(res.scenario)
    lean = ds.simulate(sc, record=False)
    assert lean.t.size == 1
    assert lean.metrics() == res.metrics()
    thin = ds.simulate(sc.with_(**{"simulation.record_every": 10}))
    assert thin.t.size == (res.t.size - 1) // 10 + 1
    assert thin.metrics() == res.metrics()  # every step counts, recorded or not
