"""Sweep specs: one-line errors for bad input, deterministic plans, the shipped sweep files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import dynsurf as ds
from dynsurf.sweeps import SweepError, load_spec, make_plan, shipped_specs

GOOD = """
name = "t"
base = "chen2016/smd-case1"
mode = "random"
n = 8
seed = 3
chunk_size = 3
metrics = ["IAE"]

[set]
"simulation.t_final" = 0.5

[[grid]]
path = "controller.scheme"
values = ["S1", "S2"]

[[params]]
path = "plant.params.m"
distribution = { kind = "uniform", low = 0.2, high = 0.4 }
"""


def _write(tmp_path: Path, text: str, name: str = "sweep.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def _error(tmp_path: Path, text: str) -> str:
    with pytest.raises(SweepError) as ei:
        load_spec(_write(tmp_path, text))
    msg = str(ei.value)
    assert "\n" not in msg, msg
    assert "sweep.toml" in msg, msg
    return msg


BAD = [
    # (what, replace, by, words expected in the one-line message)
    ("bad path", 'path = "plant.params.m"', 'path = "plant.params.mass"',
     ["params[0].path", "plant.params.mass"]),
    ("bad plant path", 'path = "plant.params.m"', 'path = "plant.m"',
     ["params[0].path", "plant.m"]),
    ("bad path section", 'path = "plant.params.m"', 'path = "plantt.params.m"',
     ["params[0].path", "plantt"]),
    ("bad grid path", 'path = "controller.scheme"', 'path = "controller.schema"',
     ["grid[0].path", "controller.schema"]),
    ("bad index", 'path = "plant.params.m"', 'path = "plant.x0[5]"',
     ["params[0].path", "out of range"]),
    ("bad kind", 'kind = "uniform"', 'kind = "gaussian"',
     ["params[0].distribution.kind", "'uniform'", "'normal'", "'loguniform'"]),
    ("bad low/high", "low = 0.2, high = 0.4", "low = 0.4, high = 0.2",
     ["params[0].distribution", "low must be < high"]),
    ("normal without std", 'kind = "uniform", low = 0.2, high = 0.4', 'kind = "normal", mean = 1.0',
     ["params[0].distribution", "mean and std"]),
    ("loguniform not positive", 'kind = "uniform", low = 0.2', 'kind = "loguniform", low = -0.2',
     ["params[0].distribution", "0 < low < high"]),
    # (plant parameters are plain numbers now: a field of the schema with a range)
    ("draws outside the scenario's range",
     'path = "plant.params.m"\ndistribution = { kind = "uniform", low = 0.2',
     'path = "controller.Gamma"\ndistribution = { kind = "uniform", low = -0.2',
     ["params[0].distribution", "controller.Gamma", "greater than 0"]),
    ("empty grid", 'values = ["S1", "S2"]', "values = []", ["grid[0].values", "empty grid"]),
    ("bad grid value", 'values = ["S1", "S2"]', 'values = ["S1", "S4"]',
     ["grid[0].values[1]", "'S4'"]),
    ("empty range", 'values = ["S1", "S2"]', "range = { start = 1, stop = 2, num = 0 }",
     ["grid[0].range.num", "greater than or equal to 1"]),
    ("bad mode", 'mode = "random"', 'mode = "sobol"', ["field mode", "'lhs'"]),
    ("no draws", "n = 8\n", "", ["needs n"]),
    ("unknown key", "seed = 3", "seed = 3\nsead = 4", ["field sead", "unknown key"]),
    ("bad metric", 'metrics = ["IAE"]', 'metrics = ["IAE", "ITSE"]',
     ["field metrics", "ITSE", "ISDE"]),
    ("bad signal", 'metrics = ["IAE"]', 'metrics = ["IAE"]\nsignals = ["q"]',
     ["field signals", "'q'", "u"]),
    ("bad base", 'base = "chen2016/smd-case1"', 'base = "chen2016/nope"',
     ["field base", "chen2016/nope"]),
    ("bad set path", '"simulation.t_final" = 0.5', '"simulation.t_fin" = 0.5',
     ["set.simulation.t_fin"]),
    ("swept and set", '"simulation.t_final" = 0.5', '"plant.params.m" = 0.5',
     ["plant.params.m", "[set]"]),
    ("distribution in grid", 'values = ["S1", "S2"]', 'distribution = { kind = "uniform" }',
     ["grid[0]", "[[params]]"]),
    ("chunk size", "chunk_size = 3", "chunk_size = 0", ["chunk_size", "greater than or equal"]),
    ("recorded chunk too big", "chunk_size = 3", 'chunk_size = 10000\nsignals = ["u"]',
     ["chunk_size", "GiB"]),
    ("not toml", "seed = 3", "seed = = 3", ["not valid TOML"]),
]


@pytest.mark.parametrize("what,old,new,words", BAD, ids=[b[0] for b in BAD])
def test_bad_spec_is_one_line_error(tmp_path, what, old, new, words):
    assert old in GOOD
    msg = _error(tmp_path, GOOD.replace(old, new, 1))
    for w in words:
        assert w in msg, (what, msg)


def test_missing_file_is_one_line_error(tmp_path):
    with pytest.raises(SweepError, match="no such sweep file") as ei:
        load_spec(tmp_path / "nope.toml")
    assert "\n" not in str(ei.value)


def test_base_relative_to_spec_file(tmp_path):
    src = Path(ds.__file__).parent / "scenarios" / "data" / "chen2016" / "smd-case1.toml"
    (tmp_path / "scen").mkdir()
    (tmp_path / "scen" / "mine.toml").write_text(src.read_text(encoding="utf-8"))
    (tmp_path / "sweeps").mkdir()
    text = GOOD.replace('base = "chen2016/smd-case1"', 'base = "../scen/mine.toml"')
    loaded = load_spec(_write(tmp_path / "sweeps", text))
    assert loaded.base.plant.params["m"] == 0.3
    assert loaded.base.simulation.t_final == 0.5


def test_plan_is_deterministic_and_hash_tracks_the_spec(tmp_path):
    p = _write(tmp_path, GOOD)
    a, b = make_plan(load_spec(p)), make_plan(load_spec(p))
    assert a.hash == b.hash and a.columns == b.columns
    assert a.n_runs == 16 and a.n_chunks == 6
    assert list(a.chunk_runs(5)) == [15]
    # the same draws for every grid point (common random numbers), schemes outer
    m = a.columns["plant.params.m"]
    assert m[:8] == m[8:]
    assert a.columns["controller.scheme"] == ["S1"] * 8 + ["S2"] * 8
    assert all(0.2 <= v <= 0.4 for v in m)
    assert make_plan(load_spec(_write(tmp_path, GOOD.replace("seed = 3", "seed = 4"),
                                      "b.toml"))).hash != a.hash
    assert make_plan(load_spec(p, {"simulation.dt": 5e-5})).hash != a.hash


def test_lhs_is_stratified_and_normal_bounds_truncate(tmp_path):
    text = GOOD.replace('mode = "random"', 'mode = "lhs"').replace("n = 8", "n = 50")
    text += """
[[params]]
path = "plant.params.c"
distribution = { kind = "normal", mean = 6.75, std = 3.0, bounds = [5.0, 8.0] }

[[params]]
path = "plant.params.k"
distribution = { kind = "loguniform", low = 1.0, high = 10.0 }
"""
    plan = make_plan(load_spec(_write(tmp_path, text)))
    m = np.array(plan.columns["plant.params.m"][:50])
    strata = np.floor((m - 0.2) / 0.2 * 50).astype(int)
    assert sorted(strata) == list(range(50))          # one draw per stratum
    c = np.array(plan.columns["plant.params.c"])
    assert c.min() >= 5.0 and c.max() <= 8.0
    k = np.log10(plan.columns["plant.params.k"][:50])
    assert sorted(np.floor(k * 50).astype(int)) == list(range(50))


def test_range_axes(tmp_path):
    text = GOOD.replace('mode = "random"\nn = 8', 'mode = "grid"').split("[[params]]")[0]
    text = text.replace('path = "controller.scheme"\nvalues = ["S1", "S2"]',
                        'path = "actuator.v_max"\nrange = { start = 1, stop = 100, num = 3, '
                        'spacing = "log" }')
    plan = make_plan(load_spec(_write(tmp_path, text)))
    assert np.allclose(plan.columns["actuator.v_max"], [1.0, 10.0, 100.0])


def test_shipped_specs_load_and_use_the_scenarios_study_values():
    assert {"chen2016-table3", "chen2016-table4", "chen2016-smd-mc"} <= set(shipped_specs())
    for name, case in (("chen2016-table3", "smd-case1"), ("chen2016-table4", "smd-case2")):
        plan = make_plan(load_spec(name))
        study = ds.scenario(f"chen2016/{case}").study
        assert sorted(set(plan.columns["actuator.v_max"])) == sorted(study["v_max_sweep"])
        assert sorted(set(plan.columns["controller.scheme"])) == sorted(study["schemes"])
        assert plan.n_runs == len(study["schemes"]) * len(study["v_max_sweep"])
    mc = make_plan(load_spec("chen2016-smd-mc"))
    assert mc.n_runs == 10000
    base = ds.scenario("chen2016/smd-case1").plant
    for p in ("m", "c", "k"):
        v = np.array(mc.columns[f"plant.params.{p}"])
        nominal = base.params[p]
        assert math.isclose(v.min(), 0.7 * nominal, rel_tol=1e-3)
        assert math.isclose(v.max(), 1.3 * nominal, rel_tol=1e-3)
