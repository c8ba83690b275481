"""Running sweeps: resume after SIGKILL, diverging draws, errors per run, Table 3, summaries."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import dynsurf as ds
from conftest import linear_base_toml
from dynsurf import metrics as M
from dynsurf.sweeps import (
    SweepError,
    load_spec,
    make_plan,
    read_results,
    read_series,
    run_sweep,
    summarize,
)
from dynsurf.sweeps import executors as ex
from dynsurf.sweeps.cli import main as sweep_main

pytest.importorskip("pyarrow")

# canonical linear plant z'' = -a1 z1 - a2 z2 + b v: open-loop unstable for a1 < 0, and the
# controller of the test scenario loses it below a1 ≈ -150 (measured): some draws diverge.
DIVERGING = """
name = "diverging"
base = "base.toml"
mode = "random"
n = 12
seed = 7
chunk_size = 4
metrics = ["IAE", "max_abs_e"]
signals = ["u"]

[[params]]
path = "plant.params.a1"
distribution = { kind = "uniform", low = -400.0, high = 0.0 }
"""

BASE = linear_base_toml(2.0)

SMD = """
name = "smd-small"
base = "chen2016/smd-case1"
mode = "lhs"
n = 10
seed = 11
chunk_size = 2
metrics = ["IAE", "IAV"]

[set]
"simulation.t_final" = 1.0

[[params]]
path = "plant.params.m"
distribution = { kind = "uniform", low = 0.21, high = 0.39 }
"""


def _spec(tmp_path: Path, text: str, name: str = "sweep.toml") -> Path:
    (tmp_path / "base.toml").write_text(BASE, encoding="utf-8")
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def _rows(out: Path) -> dict[str, list]:
    return read_results(out).to_pydict()


def test_diverging_draws_are_rows_with_their_status(tmp_path):
    spec = _spec(tmp_path, DIVERGING)
    rep = run_sweep(spec, tmp_path / "out", workers=0, progress=False)
    assert rep.complete and not rep.failed
    rows = _rows(tmp_path / "out")
    assert rows["run_id"] == list(range(12))
    a1 = np.array(rows["plant.params.a1"])
    div = np.array([s.startswith("diverged at t=") for s in rows["status"]])
    assert div.any() and (~div).any(), rows["status"]
    not_ok = {s for s, d in zip(rows["status"], div, strict=True) if d}
    assert set(rows["status"]) - {"ok"} == not_ok
    assert a1[div].max() < a1[~div].min()            # it is the unstable draws that diverge
    assert rep.status_counts == {"ok": int((~div).sum()), "diverged": int(div.sum())}
    # each row equals a single run of the same scenario, status included
    base = ds.load(tmp_path / "base.toml")
    for i in (int(np.argmax(div)), int(np.argmin(div))):
        res = ds.simulate(base.with_(**{"plant.params.a1": rows["plant.params.a1"][i]}),
                          on_failure="ignore")
        assert rows["IAE"][i] == res.metrics()["IAE"]
        assert rows["status_code"][i] == res.status.code
        assert rows["status_message"][i] == res.status.message
        assert rows["u.max_abs"][i] == ds.metrics.max_abs(res["u"])
        assert rows["u.final"][i] == res["u"][-1]
    text = summarize(tmp_path / "out").text
    assert f"{int(div.sum())} diverged" in text


def test_exception_inside_a_run_is_an_error_row(tmp_path, monkeypatch):
    import dynsurf.engine.simulate as sim

    real = sim.simulate

    def flaky(sc, **kw):
        if sc.plant.params["m"] > 0.3:
            raise RuntimeError("boom\nsecond line")
        return real(sc, **kw)

    def no_batch(*a, **k):
        raise RuntimeError("batch refused")

    monkeypatch.setattr(sim, "simulate", flaky)
    monkeypatch.setattr(ex, "_run_chunk", no_batch)
    spec = _spec(tmp_path, SMD.replace('"simulation.t_final" = 1.0', '"simulation.t_final" = 0.2'))
    rep = run_sweep(spec, tmp_path / "out", workers=0, progress=False)
    assert rep.complete
    rows = _rows(tmp_path / "out")
    for m, st, iae in zip(rows["plant.params.m"], rows["status"], rows["IAE"], strict=True):
        if m > 0.3:
            assert st == "error: RuntimeError: boom second line" and math.isnan(iae)
        else:
            assert st == "ok" and iae > 0


def test_invalid_combination_is_an_error_row(tmp_path):
    text = """
base = "base.toml"
chunk_size = 2
metrics = ["IAE"]
[[grid]]
path = "simulation.t_final"
values = [0.2, 1.0]
[[grid]]
path = "simulation.dt"
values = [1e-3, 0.5]
"""
    run_sweep(_spec(tmp_path, text), tmp_path / "out", workers=0, progress=False)
    rows = _rows(tmp_path / "out")
    assert rows["status"][:3] == ["ok", "error: ScenarioError: run 1: field simulation: dt "
                                  "must be < t_final (got dt=0.5, t_final=0.2)", "ok"]
    assert rows["status_code"][1] == ex.ERROR


def _finished_chunks(out: Path) -> list[str]:
    d = out / "runs"
    return sorted(f.name for f in d.glob("chunk-*.parquet")) if d.exists() else []


def test_sigkill_then_rerun_gives_every_row_once_with_the_same_values(tmp_path):
    spec = _spec(tmp_path, SMD)
    ref = tmp_path / "ref"
    run_sweep(spec, ref, workers=0, progress=False)       # uninterrupted, in this process
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "dynsurf.sweeps", str(spec), "--out", str(out),
           "--workers", "1", "--no-progress"]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    t0 = time.monotonic()
    while not _finished_chunks(out) and proc.poll() is None and time.monotonic() - t0 < 120:
        time.sleep(0.005)
    os.killpg(proc.pid, signal.SIGKILL)                  # the driver and its worker
    proc.wait()
    n_before = len(_finished_chunks(out))
    assert 1 <= n_before < 5, "the kill must land part-way"
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"{n_before} chunks already done, {5 - n_before} computed now" in done.stdout
    a, b = _rows(ref), _rows(out)
    assert b["run_id"] == list(range(10))                 # no duplicate, none missing
    for col in ("plant.params.m", "IAE", "IAV", "status"):
        assert a[col] == b[col], col                      # bit-identical values
    assert not list((out / "runs").glob(".*.tmp"))


def test_rerun_skips_everything_and_a_changed_spec_is_refused(tmp_path):
    spec = _spec(tmp_path, SMD.replace('"simulation.t_final" = 1.0', '"simulation.t_final" = 0.2'))
    out = tmp_path / "out"
    first = run_sweep(spec, out, workers=0, progress=False)
    again = run_sweep(spec, out, workers=0, progress=False)
    assert (first.computed, again.skipped, again.computed) == (5, 5, 0)
    other = _spec(tmp_path, SMD.replace("seed = 11", "seed = 12"), "other.toml")
    with pytest.raises(SweepError, match="holds another sweep") as ei:
        run_sweep(other, out, workers=0, progress=False)
    assert "\n" not in str(ei.value)
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "x.txt").write_text("x")
    with pytest.raises(SweepError, match="not a sweep directory"):
        run_sweep(spec, tmp_path / "junk", workers=0, progress=False)


def test_table3_sweep_equals_single_runs(tmp_path):
    out = tmp_path / "t3"
    rep = run_sweep("chen2016-table3", out, workers=2, progress=False)
    assert rep.complete and rep.status_counts == {"ok": 9}
    rows = _rows(out)
    base = ds.scenario("chen2016/smd-case1")
    try:
        from dynsurf.studies import chen2016 as study
    except ImportError:  # pragma: no cover - the study module is optional here
        study = None
    for i in range(9):
        ov = {"controller.scheme": rows["controller.scheme"][i],
              "actuator.v_max": rows["actuator.v_max"][i]}
        sc = base.with_(**ov)
        if study is not None:
            spec = study.RunSpec("smd-case1", ov["controller.scheme"], ov["actuator.v_max"],
                                 "sweep")
            assert study.run_scenario(spec) == sc       # the run `dynsurf reproduce` makes
        met = ds.simulate(sc, on_failure="ignore").metrics()
        for m in ("IAE", "ISDE", "IAV", "ISDV"):
            assert rows[m][i] == met[m], (i, m)
    s = summarize(out)
    assert "IAE mean vs actuator.v_max" in s.text and "scheme=S3" in s.text
    assert [f.name for f in s.files] == ["IAE_vs_actuator_v_max.png"]


def test_table4_sweep_equals_single_runs(tmp_path):
    out = tmp_path / "t4"
    run_sweep("chen2016-table4", out, progress=False)
    rows = _rows(out)
    base = ds.scenario("chen2016/smd-case2")
    for i in range(9):
        sc = base.with_(**{"controller.scheme": rows["controller.scheme"][i],
                           "actuator.v_max": rows["actuator.v_max"][i]})
        assert rows["IAE"][i] == ds.simulate(sc, on_failure="ignore").metrics()["IAE"]


def test_series_and_two_axis_summary(tmp_path, capsys):
    text = """
base = "base.toml"
chunk_size = 3
metrics = ["IAE"]
signals = ["u", "e"]
series = true
[set]
"simulation.t_final" = 0.3
[[grid]]
path = "controller.scheme"
values = ["S1", "S3"]
[[grid]]
path = "controller.k[0]"
values = [2.0, 4.0]
[[grid]]
path = "plant.params.a2"
range = { start = 0.0, stop = 2.0, num = 3 }
"""
    spec = _spec(tmp_path, text)
    out = tmp_path / "out"
    assert sweep_main([str(spec), "--out", str(out), "--workers", "0", "--no-progress"]) == 0
    rows = _rows(out)
    assert len(rows["run_id"]) == 12
    i = 7
    ser = read_series(out, i)
    sc = make_plan(load_spec(spec)).loaded.base.with_(
        **{"controller.scheme": rows["controller.scheme"][i],
           "controller.k[0]": rows["controller.k[0]"][i],
           "plant.params.a2": rows["plant.params.a2"][i]})
    res = ds.simulate(sc)
    assert np.array_equal(ser["t"], res.t) and np.array_equal(ser["u"], res["u"])
    # a signal's summaries are computed from its recorded samples (the trapezoid rule of
    # metrics.accumulate), not by the kernel's fourth-order online quadrature of RMS_e
    offline = M.from_acc(M.accumulate(res.t, res["e"]), float(res.t[-1] - res.t[0]))
    assert rows["e.rms"][i] == offline["rms"]
    assert rows["e.rms"][i] == pytest.approx(res.metrics()["RMS_e"], rel=1e-4)
    capsys.readouterr()
    assert sweep_main(["--summary", str(out), "--metric", "e.max_abs"]) == 0
    printed = capsys.readouterr().out
    assert "scheme=S1" in printed and "e.max_abs (ok runs)" in printed
    names = sorted(p.name for p in (out / "summary").glob("*.png"))
    assert names == ["e_max_abs_heatmap_controller_k_0_plant_params_a2.png",
                     "e_max_abs_vs_controller_k_0.png", "e_max_abs_vs_plant_params_a2.png"]


def test_monte_carlo_summary_and_cli_errors(tmp_path, capsys):
    spec = _spec(tmp_path, DIVERGING.replace("n = 12", "n = 4"))
    out = tmp_path / "out"
    assert sweep_main([str(spec), "--out", str(out), "--workers", "0", "--no-progress",
                       "--set", "simulation.t_final=0.5"]) == 0
    assert sweep_main(["--summary", str(out)]) == 0
    assert (out / "summary" / "IAE_hist.png").exists()
    assert (out / "summary" / "IAE_vs_plant_params_a1.png").exists()
    capsys.readouterr()
    bad = _spec(tmp_path, DIVERGING.replace('"plant.params.a1"', '"plant.params.b[0]"'),
                "bad.toml")
    assert sweep_main([str(bad), "--out", str(tmp_path / "o2")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bad.toml: field params[0].path" in err
    assert sweep_main(["--summary", str(tmp_path)]) == 2
    assert "not a sweep results directory" in capsys.readouterr().err


def test_local_pool_survives_a_killed_worker(tmp_path, monkeypatch):
    import multiprocessing

    pools: list[object] = []

    class CountingPool(ex.ProcessPoolExecutor):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            pools.append(self)

    monkeypatch.setattr(ex, "ProcessPoolExecutor", CountingPool)
    spec = _spec(tmp_path, SMD.replace("n = 10", "n = 12"))
    ref = tmp_path / "ref"
    run_sweep(spec, ref, workers=0, progress=False)
    killed: list[int] = []

    def kill_one(chunk: int, done: int) -> None:
        kids = multiprocessing.active_children()      # the pool's spawned workers
        if not killed and kids:
            os.kill(kids[0].pid, signal.SIGKILL)
            killed.append(kids[0].pid)

    rep = run_sweep(spec, tmp_path / "out", workers=2, progress=False, on_chunk=kill_one)
    assert killed and rep.complete and not rep.failed
    assert len(pools) == 2                             # the broken pool was replaced
    a, b = _rows(ref), _rows(tmp_path / "out")
    assert b["run_id"] == list(range(12)) and a["IAE"] == b["IAE"]
