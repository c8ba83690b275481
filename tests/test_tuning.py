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
