"""dynsurf.tuning: optimum on a bound, infeasible specs, kill-and-resume, validation, best.toml."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

import dynsurf as ds
from conftest import p1_dict
from dynsurf.tuning import TuneError, evaluate, load_tune, tune
from dynsurf.tuning.tune import to_toml

pytest.importorskip("pyarrow")


def _base(tmp_path: Path) -> Path:
    p = tmp_path / "p1.toml"
    p.write_text(to_toml(p1_dict()), encoding="utf-8")
    return p


def _spec(base: Path, **extra: Any) -> dict[str, Any]:
    spec: dict[str, Any] = {
        "base": str(base),
        "vars": [{"path": "controller.k[0]", "low": 1.0, "high": 10.0}],
        "objective": {"terms": [{"metric": "IAE", "weight": 1.0}]},
        "robust": {"n": 3, "seed": 1,
                   "draws": {"plant.params.a1": ["rel_uniform", -0.2, 0.2]}},
        "optimizer": {"popsize": 4, "maxiter": 4, "seed": 3, "polish": True,
                      "polish_maxiter": 6},
        "validation": {"n": 4, "seed": 7},
    }
    spec.update(extra)
    return spec


def test_optimum_on_upper_bound(tmp_path):
    # linear plant, no saturation: more k1, less tracking error; the optimum is k1 = high
    res = tune(_spec(_base(tmp_path)), workers=1, plots=False)
    assert res.feasible
    assert res.values["controller.k[0]"] == pytest.approx(10.0, abs=1e-6)
    low = evaluate(_spec(_base(tmp_path)), values={"controller.k[0]": 5.0})
    assert res.objective < low["objective"]
    assert res.validation["tuned"]["objective"] < res.validation["start"]["objective"]


def test_infeasible_reported_not_optimised(tmp_path):
    spec = _spec(_base(tmp_path), constraints={"no_failure": True, "max_abs_v": 1e-3})
    res = tune(spec, tmp_path / "out", workers=1, plots=False)
    assert not res.feasible and res.violation > 0
    assert "infeasible" in res.summary()
    assert "INFEASIBLE" in (tmp_path / "out" / "validation.txt").read_text()
    assert "INFEASIBLE" in (tmp_path / "out" / "best.toml").read_text()


def test_feasible_beats_infeasible_in_ranking(tmp_path):
    import numpy as np

    from dynsurf.tuning.tune import score

    lt = load_tune(_spec(_base(tmp_path), constraints={"max_abs_v": 1.0}))
    met = np.zeros((3, 1, 9))
    met[:, 0, 0] = [5.0, 0.1, 0.2]         # IAE
    met[:, 0, 8] = [0.5, 1.5, 3.0]         # max_abs_v: candidates 1, 2 violate
    s = score(lt.spec, met, np.zeros((3, 1), dtype=np.int64))
    assert list(s.feasible) == [True, False, False]
    assert list(np.argsort(s.fitness)) == [0, 1, 2]  # feasible first, then by violation


@pytest.mark.parametrize("patch, field", [
    ({"vars": [{"path": "controller.k[0]", "low": 5.0, "high": 1.0}]}, "vars[0]"),
    ({"vars": [{"path": "controller.kk", "low": 1.0, "high": 2.0}]}, "vars[0].path"),
    ({"vars": [{"path": "controller.k[0]", "low": -1.0, "high": 2.0, "scale": "log"}]},
     "vars[0]"),
    ({"objective": {"terms": [{"metric": "IAEX"}]}}, "objective.terms[0].metric"),
    ({"objective": {"terms": [{"metric": "IAE"}], "aggregate": "cvar"}}, "objective"),
    ({"constraints": {"max_abs_q": 1.0}}, "constraints"),
    ({"optimizer": {"popsize": 0}}, "optimizer.popsize"),
    ({"robust": {"n": 2, "draws": {"plant.params.zz": ["rel_uniform", -0.1, 0.1]}}},
     "robust.draws"),
    ({"bogus": 1}, "bogus"),
])
def test_spec_errors_are_one_line(tmp_path, patch, field):
    with pytest.raises(TuneError) as ei:
        load_tune(_spec(_base(tmp_path), **patch))
    msg = str(ei.value)
    assert "\n" not in msg and f"field {field}" in msg, msg


def test_best_toml_loads_and_reproduces(tmp_path):
    spec = _spec(_base(tmp_path), vars=[
        {"path": "controller.k[0]", "low": 1.0, "high": 10.0, "scale": "log"},
        {"path": "controller.lambda", "low": 0.2, "high": 5.0, "scale": "log"}])
    res = tune(spec, tmp_path / "out", workers=1)
    for f in ("best.toml", "convergence.png", "params.png", "validation.txt",
              "validation.json", "result.json"):
        assert (tmp_path / "out" / f).stat().st_size > 0
    sc = ds.load(tmp_path / "out" / "best.toml")
    assert sc.controller.k[0] == res.values["controller.k[0]"]
    assert sc.provenance["controller.lambda"]["tag"] == "tuned"
    assert sc.provenance["controller.lambda"]["note"].startswith("tuned: ")
    again = evaluate(spec, scenario=sc)
    assert again["objective"] == res.objective


_CHILD = """
import sys
from dynsurf.tuning import tune
tune(sys.argv[1], sys.argv[2], workers=1, plots=False)
"""


def _spec_file(tmp_path: Path) -> Path:
    base = _base(tmp_path)
    text = (f'base = "{base.name}"\n'
            '[[vars]]\npath = "controller.k[0]"\nlow = 1.0\nhigh = 10.0\n'
            '[[vars]]\npath = "controller.k[1]"\nlow = 1.0\nhigh = 10.0\nscale = "log"\n'
            '[objective]\nterms = [{ metric = "IAE" }]\naggregate = "cvar"\nalpha = 0.5\n'
            '[robust]\nn = 4\nseed = 1\n'
            'draws = { "plant.params.a1" = ["rel_uniform", -0.2, 0.2] }\n'
            '[optimizer]\npopsize = 5\nmaxiter = 8\nseed = 5\ntol = 0.0\npolish = true\n'
            'polish_maxiter = 4\n')
    p = tmp_path / "spec.toml"
    p.write_text(text, encoding="utf-8")
    return p


def test_kill_and_resume(tmp_path):
    spec = _spec_file(tmp_path)
    full = tune(spec, tmp_path / "full", workers=1, plots=False)
    out = tmp_path / "killed"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.Popen([sys.executable, "-c", _CHILD, str(spec), str(out)], env=env)
    try:
        t0 = time.monotonic()
        while not (out / "runs" / "chunk-00001.parquet").exists():
            assert proc.poll() is None, "child ended before its second generation"
            assert time.monotonic() - t0 < 90, "no stored generation after 90 s"
            time.sleep(0.01)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    stored = len(list((out / "runs").glob("chunk-*.parquet")))
    assert stored < len(full.history)
    res = tune(spec, out, workers=1, plots=False)
    assert res.runs_replayed > 0
    assert res.runs_simulated < full.runs_simulated
    assert res.runs_simulated + res.runs_replayed == full.runs_simulated
    assert res.values == full.values and res.objective == full.objective


def test_same_seed_same_result_and_cli(tmp_path, capsys):
    from dynsurf.cli import main

    spec = _spec_file(tmp_path)
    a = tune(spec, workers=1, plots=False)
    assert main(["tune", str(spec), "--out", str(tmp_path / "cli"), "--workers", "2",
                 "--no-plots"]) == 0
    assert "feasible" in capsys.readouterr().out
    b = tune(spec, tmp_path / "cli", workers=2, plots=False)  # replays the CLI's store
    assert a.values == b.values and a.objective == b.objective and b.runs_simulated == 0
    assert main(["tune", str(tmp_path / "missing.toml")]) == 2


def test_shipped_spec_validates():
    lt = load_tune("chen2016-smd-s1")
    assert [v.path for v in lt.spec.vars] == ["controller.k[0]", "controller.k[1]",
                                               "controller.lambda", "controller.varpi"]


def _small_spec(tmp_path: Path, **opt: Any) -> dict[str, Any]:
    spec = _spec(_base(tmp_path), vars=[
        {"path": "controller.k[0]", "low": 1.0, "high": 10.0},
        {"path": "controller.lambda", "low": 0.2, "high": 5.0, "scale": "log"}])
    spec["optimizer"] = {"popsize": 3, "maxiter": 2, "seed": 3, "tol": 0.0, "polish": True,
                         "polish_maxiter": 2, "chunk_size": 7, **opt}
    return spec


def _fitness(res: Any) -> list[Any]:
    return [(h["call"], h["restart"], h["phase"], h["candidates"], h["best_fitness"],
             h["generation_best"]) for h in res.history]


def test_executors_bit_identical_to_thread_batches(tmp_path):
    """Serial (1 or 2 threads), a local process pool and Dask give the same tune, to the bit,
    and a stored call's metrics equal one plain threaded simulate_batch of its runs."""
    distributed = pytest.importorskip("distributed")
    import numpy as np

    from dynsurf.engine.batch import METRIC_NAMES
    from dynsurf.sweeps import read_results
    from dynsurf.tuning.tune import robust_draws

    spec = _small_spec(tmp_path)
    ref = tune(spec, tmp_path / "serial1", workers=1, plots=False)
    runs = [tune(spec, tmp_path / "serial2", workers=2, plots=False),
            tune(spec, tmp_path / "pool", processes=2, plots=False)]
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None, silence_logs=40) as cluster, \
            distributed.Client(cluster) as client:
        runs.append(tune(spec, tmp_path / "dask", scheduler=client, plots=False))
    want = read_results(tmp_path / "serial1").to_pydict()
    for name, res in zip(("serial2", "pool", "dask"), runs, strict=True):
        assert res.values == ref.values and res.objective == ref.objective, name
        assert _fitness(res) == _fitness(ref), name
        assert res.validation == ref.validation, name
        got = read_results(tmp_path / name).to_pydict()
        for col in ("run_id", "call", "cand", "draw", *METRIC_NAMES, "status_code"):
            assert got[col] == want[col], (name, col)
    # the thread-batch path: the runs of call 0 in one simulate_batch on 2 threads
    lt = load_tune(spec)
    sel = [i for i, c in enumerate(want["call"]) if c == 0]
    draws = robust_draws(lt)
    ovs = [{**draws[want["draw"][i]], "controller.k[0]": want["controller.k[0]"][i],
            "controller.lambda": want["controller.lambda"][i]} for i in sel]
    br = ds.simulate_batch(lt.base, ovs, workers=2)
    for m in METRIC_NAMES:
        assert np.array_equal([r[m] for r in br.metrics], [want[m][i] for i in sel]), m


def test_summary_of_a_tune_folder(tmp_path, capsys):
    from dynsurf.cli import main
    from dynsurf.sweeps import read_results

    out = tmp_path / "out"
    res = tune(_small_spec(tmp_path), out, workers=1, plots=False)
    assert read_results(out).num_rows == res.runs_simulated
    capsys.readouterr()
    assert main(["tune", "--summary", str(out), "--metric", "IAE"]) == 0
    text = capsys.readouterr().out
    assert f"{res.runs_simulated} of {res.runs_simulated} runs finished" in text
    assert "phase=de" in text and "phase=polish" in text
    assert (out / "summary" / "IAE_vs_controller_k_0.png").stat().st_size > 0
    assert main(["sweep", "--summary", str(out)]) == 0
    assert main(["tune", "--summary", str(tmp_path / "nothing")]) == 2


def test_u_cmd_is_the_command_before_the_saturation(tmp_path):
    """max_abs_v (after the actuator) is capped by v_max, max_abs_u_cmd (before it) is not:
    the same limit is met by one and violated by the other."""
    import numpy as np

    from dynsurf.scenarios.loader import with_overrides
    from dynsurf.tuning.tune import robust_draws

    d = p1_dict()
    d["actuator"] = {"type": "saturation", "v_max": 1.0}
    base = tmp_path / "sat.toml"
    base.write_text(to_toml(d), encoding="utf-8")
    vals = {"controller.k[0]": 8.0}
    on_v = evaluate(_spec(base, constraints={"max_abs_v": 1.0}), values=vals)
    on_u = evaluate(_spec(base, constraints={"max_abs_u_cmd": 1.0}), values=vals)
    assert on_v["feasible"] and on_v["violation"] == 0.0
    assert not on_u["feasible"] and on_u["violation"] > 0.0
    assert "max_abs_u_cmd" not in on_v["metrics_max"]  # not recorded when not asked for
    lt = load_tune(_spec(base))
    peak = max(float(np.max(np.abs(ds.simulate(with_overrides(lt.base, {**dr, **vals}))["u"])))
               for dr in robust_draws(lt))
    assert on_u["metrics_max"]["max_abs_u_cmd"] == peak > 1.0
    assert on_u["metrics_max"]["max_abs_v"] == 1.0


def test_restarts_deterministic_best_kept_and_resumable(tmp_path):
    from dynsurf.tuning.spec import restart_seed

    spec = _small_spec(tmp_path, restarts=3, polish=False)
    a = tune(spec, tmp_path / "a", workers=1, plots=False)
    b = tune(spec, workers=1, plots=False)
    assert _fitness(a) == _fitness(b) and a.values == b.values
    assert [r["restart"] for r in a.restarts] == [0, 1, 2]
    assert len({restart_seed(3, r) for r in range(3)}) == 3 and restart_seed(3, 0) == 3
    assert len({tuple(r["values"].values()) for r in a.restarts}) > 1  # distinct searches
    best = min(r["objective"] for r in a.restarts if r["feasible"])
    assert a.objective == best
    one = tune(_small_spec(tmp_path, polish=False), workers=1, plots=False)
    assert one.restarts[0] == a.restarts[0]       # the first restart is the plain search
    again = tune(spec, tmp_path / "a", workers=1, plots=False)
    assert again.runs_simulated == 0 and again.runs_replayed == a.runs_simulated
    assert again.values == a.values and again.restarts == a.restarts


def test_resume_refuses_rows_of_another_code_unless_allowed(tmp_path, monkeypatch):
    import dynsurf.sweeps.plan as plan
    from dynsurf.sweeps import read_manifest

    spec = _small_spec(tmp_path, maxiter=1, polish=False)
    a = tune(spec, tmp_path / "out", workers=1, plots=False)
    monkeypatch.setattr(plan, "source_hash", lambda: "edited")
    with pytest.raises(TuneError, match="mix code versions"):
        tune(spec, tmp_path / "out", workers=1, plots=False)
    b = tune(spec, tmp_path / "out", workers=1, plots=False, allow_code_change=True)
    assert b.runs_simulated == 0 and b.values == a.values
    assert read_manifest(tmp_path / "out")["codes"][1].endswith("+edited")
