"""The identity of a sweep covers the code computing its rows; size and cost guards.

* the same spec run twice resumes (skips every chunk) and records one code identity;
* with another code identity (:func:`dynsurf.sweeps.plan.source_hash` replaced), resuming is
  refused with one line; ``allow_code_change=True`` proceeds and records the mix, in the
  manifest and in each chunk file;
* the code identity holds no path: the same sources elsewhere hash the same;
* a plan of 1e8 draws is refused at once, in little memory; a run of 1e9 s is refused up
  front with its cost.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import shutil
import sys
import time
import tracemalloc
from pathlib import Path

import pytest

from conftest import linear_base_toml
from dynsurf.sweeps import SweepError, load_spec, make_plan, read_manifest, read_results
from dynsurf.sweeps import plan as plan_mod
from dynsurf.sweeps.cli import main as sweep_main
from dynsurf.sweeps.driver import chunk_codes, run_sweep

pytest.importorskip("pyarrow")

BASE = linear_base_toml(0.2)

SMALL = """
name = "small"
base = "base.toml"
mode = "random"
n = 6
seed = 3
chunk_size = 2
metrics = ["IAE"]

[[params]]
path = "plant.params.a1"
distribution = { kind = "uniform", low = 0.0, high = 2.0 }
"""

OTHER_SOURCES = "feedfacefeedface"


def _spec(tmp_path: Path, text: str = SMALL, name: str = "sweep.toml") -> Path:
    (tmp_path / "base.toml").write_text(BASE, encoding="utf-8")
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def _one_line(err: pytest.ExceptionInfo) -> str:
    msg = str(err.value)
    assert "\n" not in msg
    return msg


# ----------------------------------------------------------------------------- identity
def test_the_same_spec_twice_resumes_and_records_one_code(tmp_path):
    spec = _spec(tmp_path)
    out = tmp_path / "out"
    first = run_sweep(spec, out, workers=0, progress=False)
    again = run_sweep(spec, out, workers=0, progress=False)
    code = plan_mod.code_identity()
    assert (first.computed, again.skipped, again.computed) == (3, 3, 0)
    assert first.codes == again.codes == [code]
    man = read_manifest(out)
    assert man["code"] == code and man["codes"] == [code]
    assert code.startswith(f"{man['dynsurf_version']}+")
    assert chunk_codes(out) == {0: code, 1: code, 2: code}


def test_resuming_across_a_code_change_is_refused_unless_allowed(tmp_path, monkeypatch):
    spec = _spec(tmp_path)
    out = tmp_path / "out"
    run_sweep(spec, out, workers=0, progress=False)
    old = plan_mod.code_identity()
    (out / "runs" / "chunk-00001.parquet").unlink()  # one chunk still to compute
    before = {f.name: f.read_bytes() for f in (out / "runs").glob("*.parquet")}
    man_before = (out / "sweep.json").read_text()

    monkeypatch.setattr(plan_mod, "source_hash", lambda: OTHER_SOURCES)
    new = plan_mod.code_identity()
    assert new != old and new.endswith(OTHER_SOURCES)
    t0 = time.perf_counter()
    with pytest.raises(SweepError) as ei:
        run_sweep(spec, out, workers=0, progress=False)
    msg = _one_line(ei)
    assert "mix code versions" in msg and old in msg and new in msg
    assert "--out" in msg and "--allow-code-change" in msg and "allow_code_change=True" in msg
    assert time.perf_counter() - t0 < 10
    # refused before anything was written
    assert {f.name: f.read_bytes() for f in (out / "runs").glob("*.parquet")} == before
    assert (out / "sweep.json").read_text() == man_before

    rep = run_sweep(spec, out, workers=0, progress=False, allow_code_change=True)
    assert (rep.skipped, rep.computed) == (2, 1) and rep.complete
    assert rep.codes == [old, new]
    man = read_manifest(out)
    assert man["code"] == old and man["codes"] == [old, new]
    assert chunk_codes(out) == {0: old, 1: new, 2: old}  # which rows which code computed
    rows = read_results(out).to_pydict()
    assert rows["run_id"] == list(range(6)) and rows["chunk"] == [0, 0, 1, 1, 2, 2]

    again = run_sweep(spec, out, workers=0, progress=False)  # the mix was accepted already
    assert (again.skipped, again.computed, again.codes) == (3, 0, [old, new])


def test_a_code_change_with_nothing_finished_is_no_mix(tmp_path, monkeypatch):
    spec = _spec(tmp_path)
    out = tmp_path / "out"
    run_sweep(spec, out, workers=0, progress=False)
    shutil.rmtree(out / "runs")
    monkeypatch.setattr(plan_mod, "source_hash", lambda: OTHER_SOURCES)
    rep = run_sweep(spec, out, workers=0, progress=False)
    assert rep.computed == 3 and rep.codes == [plan_mod.code_identity()]
    assert read_manifest(out)["codes"] == rep.codes


def test_a_directory_without_a_recorded_code_is_a_code_change(tmp_path):
    spec = _spec(tmp_path)
    out = tmp_path / "out"
    run_sweep(spec, out, workers=0, progress=False)
    man = json.loads((out / "sweep.json").read_text())
    del man["code"], man["codes"]  # as written by an earlier dynsurf
    (out / "sweep.json").write_text(json.dumps(man))
    (out / "runs" / "chunk-00002.parquet").unlink()
    with pytest.raises(SweepError, match=r"dynsurf \S+\+unrecorded"):
        run_sweep(spec, out, workers=0, progress=False)
    rep = run_sweep(spec, out, workers=0, progress=False, allow_code_change=True)
    assert rep.computed == 1 and len(rep.codes) == 2


def test_workers_running_another_code_are_refused_unless_allowed(tmp_path, monkeypatch):
    spec = _spec(tmp_path, SMALL.replace("n = 6", "n = 2"))
    monkeypatch.setattr(plan_mod, "source_hash", lambda: OTHER_SOURCES)  # not in the worker
    with pytest.raises(SweepError) as ei:
        run_sweep(spec, tmp_path / "out", workers=1, progress=False)
    msg = _one_line(ei)
    assert "was computed by dynsurf" in msg and "--allow-code-change" in msg
    assert not list((tmp_path / "out" / "runs").glob("*.parquet"))
    rep = run_sweep(spec, tmp_path / "out", workers=1, progress=False, allow_code_change=True)
    assert rep.complete and len(rep.codes) == 2
    assert chunk_codes(tmp_path / "out") == {0: rep.codes[1]}


def test_the_code_identity_holds_no_path(tmp_path, monkeypatch):
    import dynsurf._numba_cache as nc

    copy = tmp_path / "elsewhere" / "dynsurf"
    shutil.copytree(Path(nc.__file__).parent, copy,
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    spec = importlib.util.spec_from_file_location("_nc_copy", copy / "_numba_cache.py")
    mod = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "_nc_copy", mod)
    spec.loader.exec_module(mod)
    assert mod.source_hash() == nc.source_hash() == plan_mod.source_hash()
    (copy / "blocks" / "rbf.py").write_text("# edited\n", encoding="utf-8")
    assert mod.source_hash() != nc.source_hash()


def test_the_plan_identity_combines_runs_and_code(tmp_path, monkeypatch):
    loaded = load_spec(_spec(tmp_path))
    a = make_plan(loaded)
    monkeypatch.setattr(plan_mod, "source_hash", lambda: OTHER_SOURCES)
    b = make_plan(loaded)
    assert a.hash == b.hash and a.code != b.code and a.identity != b.identity


def test_the_plan_hash_is_the_hash_of_the_whole_plan_text(tmp_path, monkeypatch):
    from dynsurf.scenarios.loader import scenario_dict

    monkeypatch.setattr(plan_mod, "_HASH_SLICE", 7)  # many slices, one partial
    text = SMALL.replace("n = 6", "n = 40") + """
[[grid]]
path = "controller.k"
values = [[4.0, 4.0], [2.0, 3.0]]
[[grid]]
path = "controller.scheme"
values = ["S1", "S3"]
"""
    plan = make_plan(load_spec(_spec(tmp_path, text)))
    doc = {"base": scenario_dict(plan.loaded.base), "paths": plan.paths,
           "columns": plan.columns, "metrics": plan.loaded.metrics,
           "signals": plan.loaded.spec.signals, "series": plan.loaded.spec.series,
           "chunk_size": plan.chunk_size}
    whole = json.dumps(doc, sort_keys=True, default=repr, allow_nan=True)
    assert plan.hash == hashlib.sha256(whole.encode()).hexdigest()


# ----------------------------------------------------------------------------- size guards
HUGE = """
name = "huge"
base = "base.toml"
mode = "MODE"
n = 100000000
seed = 1
metrics = ["IAE"]

[[params]]
path = "plant.params.a1"
distribution = { kind = "uniform", low = 0.0, high = 2.0 }
"""


@pytest.mark.parametrize("mode", ["random", "lhs"])
def test_a_plan_of_1e8_draws_is_refused_at_once_in_little_memory(tmp_path, mode):
    loaded = load_spec(_spec(tmp_path, HUGE.replace("MODE", mode)))
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        with pytest.raises(SweepError) as ei:
            run_sweep(loaded, tmp_path / "out", workers=0, progress=False)
        elapsed = time.perf_counter() - t0
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    msg = _one_line(ei)
    assert "100,000,000 runs" in msg and "MB of memory" in msg and "DYNSURF_MAX_PLAN_MB" in msg
    assert elapsed < 2.0 and peak < 50e6
    assert not (tmp_path / "out").exists()


def test_the_plan_memory_limit_is_configurable(tmp_path, monkeypatch):
    loaded = load_spec(_spec(tmp_path))
    monkeypatch.setenv("DYNSURF_MAX_PLAN_MB", "0.5")
    with pytest.raises(SweepError, match=r"limit 0 MB|limit 1 MB|limit 0\.5"):
        make_plan(loaded)
    monkeypatch.setenv("DYNSURF_MAX_PLAN_MB", "lots")
    with pytest.raises(SweepError, match="DYNSURF_MAX_PLAN_MB must be a positive number"):
        make_plan(loaded)
    monkeypatch.setenv("DYNSURF_MAX_PLAN_MB", "64")
    assert make_plan(loaded).n_runs == 6


def test_a_run_of_1e9_s_is_refused_up_front_with_its_cost(tmp_path, capsys):
    spec = _spec(tmp_path, SMALL + '\n[set]\n"simulation.t_final" = 1e9\n')
    t0 = time.perf_counter()
    with pytest.raises(SweepError) as ei:
        run_sweep(spec, tmp_path / "out", workers=2, progress=False)
    assert time.perf_counter() - t0 < 5
    msg = _one_line(ei)
    assert "run 0 would take 1e+12 steps" in msg
    assert "simulation.t_final = 1e+09 s / simulation.dt = 0.001 s" in msg
    assert "days of CPU" in msg and "DYNSURF_MAX_RUN_STEPS" in msg
    assert not (tmp_path / "out").exists()
    # the command line: one line, exit code 2, no traceback
    assert sweep_main([str(spec), "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "would take 1e+12 steps" in err


def test_a_long_run_among_short_ones_is_named(tmp_path):
    text = """
base = "base.toml"
chunk_size = 2
metrics = ["IAE"]
[[grid]]
path = "simulation.t_final"
values = [0.2, 1e9, 0.5]
"""
    with pytest.raises(SweepError, match=r"run 1 would take 1e\+12 steps"):
        make_plan(load_spec(_spec(tmp_path, text)))


def test_the_step_limits_are_configurable(tmp_path, monkeypatch):
    loaded = load_spec(_spec(tmp_path))  # 6 runs of 200 steps
    monkeypatch.setenv("DYNSURF_MAX_RUN_STEPS", "100")
    with pytest.raises(SweepError, match="limit is 100 steps per run"):
        make_plan(loaded)
    monkeypatch.setenv("DYNSURF_MAX_RUN_STEPS", "1000")
    monkeypatch.setenv("DYNSURF_MAX_SWEEP_STEPS", "1000")
    with pytest.raises(SweepError) as ei:
        make_plan(loaded)
    assert "the sweep would take 1.2e+03 steps in all (6 runs" in _one_line(ei)
    monkeypatch.setenv("DYNSURF_MAX_SWEEP_STEPS", "-1")
    with pytest.raises(SweepError, match="DYNSURF_MAX_SWEEP_STEPS must be a positive"):
        make_plan(loaded)
    monkeypatch.delenv("DYNSURF_MAX_SWEEP_STEPS")
    assert plan_mod.check_cost(make_plan(loaded)) == pytest.approx(1200)
