"""End-to-end tests of the ``dynsurf`` command (list, run, reproduce) and of the helpers
the P1 study uses to check the paper's claims."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os

import numpy as np
import pytest

from dynsurf import cli
from dynsurf.studies import chen2016
from dynsurf.studies.common import (
    P1_COLUMNS,
    StudyFailure,
    StudyOutput,
    can_fork,
    run_studies,
)

SHORT = ["--set", "simulation.t_final=0.2", "--set", "simulation.dt=1e-3"]


def _lines(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if ln.strip()]


# ----------------------------------------------------------------------------- basics
def test_version_prints_the_package_version(capsys):
    from importlib.metadata import PackageNotFoundError, version

    import dynsurf

    assert cli.main(["--version"]) == 0
    out = capsys.readouterr().out
    assert out.strip() == f"dynsurf {dynsurf.__version__}"
    try:
        installed = version("dynsurf")
    except PackageNotFoundError:  # pragma: no cover - running from a source tree only
        pytest.skip("dynsurf is not installed: no metadata to compare with")
    assert installed == dynsurf.__version__  # defined once: pyproject reads __version__


def test_no_command_is_a_usage_error(capsys):
    assert cli.main([]) == 2


def test_list_shows_every_builtin_with_its_description(capsys):
    import dynsurf as ds

    assert cli.main(["list"]) == 0
    out = capsys.readouterr().out
    for name in ds.builtin_names():
        assert name in out
    line = next(ln for ln in out.splitlines() if ln.startswith("chen2016/smd-case1"))
    assert "Spring-mass-damper" in line


# ----------------------------------------------------------------------------- run
def test_run_with_set_prints_status_and_metrics(capsys):
    rc = cli.main(["run", "chen2016/smd-case1", *SHORT, "--set", "actuator.v_max=10",
                   "--set", "controller.scheme=S2"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "status: ok" in out
    assert "t_final = 0.2 s" in out
    for k in ("IAE", "ISDE", "IAV", "ISDV"):
        assert f"  {k} " in out
    max_v = float(next(ln for ln in out.splitlines() if "max_abs_v" in ln).split("=")[1])
    assert max_v <= 10.0 + 1e-12  # the override reached the actuator


def test_run_set_accepts_lists_and_indices(capsys):
    rc = cli.main(["run", "chen2016/smd-case1", *SHORT, "--set", "controller.k[1]=4",
                   "--set", "controller.nn_inputs=['z1', 'z2', 'y_d']"])
    assert rc == 0, capsys.readouterr().err


@pytest.mark.parametrize("sets, field", [
    (["actuator.v_max=-1"], "actuator.v_max"),
    (["actuator.v_max=abc"], "actuator.v_max"),
    (["controller.scheme=S9"], "controller.scheme"),
    (["nosuch.field=1"], "nosuch"),
    (["controller.k[7]=1"], "controller.k[7]"),
    (["novalue"], "novalue"),
    (["simulation.dt="], "simulation.dt"),
])
def test_bad_set_is_one_line_and_exit_2(capsys, sets, field):
    args = ["run", "chen2016/smd-case1"]
    for s in sets:
        args += ["--set", s]
    rc = cli.main(args)
    cap = capsys.readouterr()
    assert rc == 2
    assert cap.out == ""
    err = _lines(cap.err)
    assert len(err) == 1, cap.err
    assert field in err[0]
    assert "Traceback" not in cap.err


def test_bad_scenario_is_one_line_and_exit_2(capsys, tmp_path):
    rc = cli.main(["run", "no/such-scenario"])
    cap = capsys.readouterr()
    assert rc == 2 and len(_lines(cap.err)) == 1 and "no/such-scenario" in cap.err
    bad = tmp_path / "bad.toml"
    bad.write_text("[scenario]\nname = 'x'\n[simulation]\nt_final = -1\n", encoding="utf-8")
    rc = cli.main(["run", str(bad)])
    cap = capsys.readouterr()
    assert rc == 2 and len(_lines(cap.err)) == 1 and "bad.toml" in cap.err
    bad.write_text("not = [valid", encoding="utf-8")
    rc = cli.main(["run", str(bad)])
    cap = capsys.readouterr()
    assert rc == 2 and len(_lines(cap.err)) == 1 and "TOML" in cap.err


def test_run_out_writes_series_json_and_png(capsys, tmp_path):
    rc = cli.main(["run", "chen2016/fj-step", *SHORT, "--series", "csv",
                   "--out", str(tmp_path / "o")])
    assert rc == 0, capsys.readouterr().err
    d = tmp_path / "o"
    csvs, jsons, pngs = (list(d.glob(f"*.{x}")) for x in ("csv", "json", "png"))
    assert len(csvs) == len(jsons) == len(pngs) == 1
    header = csvs[0].read_text(encoding="utf-8").splitlines()[0].split(",")
    assert header[:2] == ["t", "y"] and "v" in header and "u" in header
    meta = json.loads(jsons[0].read_text(encoding="utf-8"))
    assert meta["status"]["name"] == "ok"
    assert meta["scenario"]["actuator"]["v_max"] == 30.0
    assert pngs[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_run_prints_the_effective_value_of_every_override(capsys):
    rc = cli.main(["run", "chen2016/smd-case1", *SHORT, "--set", "actuator.v_max=10",
                   "--set", "controller.k=[5, 6]"])
    out = capsys.readouterr().out
    assert rc == 0
    lines = out.splitlines()
    assert "overrides (--set, 4):" in lines
    assert any(ln.split()[:3] == ["actuator.v_max", "=", "10"] for ln in lines), out
    assert any(ln.strip().startswith("controller.k") and "= [5, 6]" in ln for ln in lines)
    assert any(ln.strip().startswith("simulation.t_final") and "= 0.2" in ln for ln in lines)
    desc = next(ln for ln in lines if ln.strip().startswith("description:"))
    assert "overridden values below" in desc  # the scenario's own text is marked as such


def test_run_without_overrides_prints_the_description_unmarked(capsys):
    import dynsurf as ds

    assert cli.main(["run", "chen2016/fj-step", "--set", "simulation.t_final=0.05"]) == 0
    out = capsys.readouterr().out
    assert "overrides (--set, 1):" in out
    sc = ds.scenario("chen2016/fj-step")
    assert sc.scenario.description in out
    assert "(plant: expr)" in out.splitlines()[0]


def test_runs_with_other_overrides_into_one_out_keep_both(capsys, tmp_path):
    out = tmp_path / "o"
    for v in ("10", "12"):
        rc = cli.main(["run", "chen2016/smd-case1", *SHORT, "--set", f"actuator.v_max={v}",
                       "--out", str(out)])
        assert rc == 0, capsys.readouterr().err
    jsons = sorted(out.glob("*.json"))
    assert len(jsons) == 2, sorted(p.name for p in out.iterdir())
    v_max = sorted(json.loads(p.read_text(encoding="utf-8"))["scenario"]["actuator"]["v_max"]
                   for p in jsons)
    assert v_max == [10.0, 12.0]
    for p in jsons:  # each name: scenario + the hash of its own overrides
        assert p.name.startswith("chen2016_smd-case1-") and len(p.stem.rsplit("-", 1)[1]) == 8


def test_the_same_run_again_is_refused_unless_force(capsys, tmp_path):
    out = tmp_path / "o"
    argv = ["run", "chen2016/smd-case1", *SHORT, "--out", str(out)]
    assert cli.main(argv) == 0
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    capsys.readouterr()
    assert cli.main(argv) == cli.EXIT_USAGE == 2
    err = _lines(capsys.readouterr().err)
    assert len(err) == 1 and "--force" in err[0] and "exists" in err[0]
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before
    assert cli.main([*argv, "--force"]) == 0
    assert {p.name for p in out.iterdir()} == set(before)


def test_overrides_hash_ignores_order_and_tells_values_apart():
    a = cli.overrides_hash({"a.b": 1, "c": [1, 2]})
    assert a == cli.overrides_hash({"c": [1, 2], "a.b": 1})
    assert a != cli.overrides_hash({"a.b": 2, "c": [1, 2]})
    assert cli.run_stem("chen2016/x", {}) == "chen2016_x"
    assert cli.run_stem("chen2016/x", {"a.b": 1}) == f"chen2016_x-{cli.overrides_hash({'a.b': 1})}"


def test_run_series_parquet_and_svg_figure(capsys, tmp_path):
    pq = pytest.importorskip("pyarrow.parquet", reason="Parquet needs pyarrow (sweep extra)")
    rc = cli.main(["run", "chen2016/fj-step", *SHORT, "--series", "parquet", "--format", "svg",
                   "--out", str(tmp_path)])
    assert rc == 0, capsys.readouterr().err
    (par,) = tmp_path.glob("*.parquet")
    table = pq.read_table(par)
    assert table.column_names[:2] == ["t", "y"]
    assert table.num_rows > 10
    assert b"dynsurf.meta" in table.schema.metadata
    (svg,) = tmp_path.glob("*.svg")
    assert svg.read_text(encoding="utf-8").lstrip().startswith(("<?xml", "<svg"))


def test_a_python_plant_run_records_its_plant_kind():
    import dynsurf as ds

    def f(t, x, v, p):
        return [x[1], -x[0] - x[1] + v]

    plant = ds.PythonPlant(f, order=2, x0=[0.0, 0.0])
    sc = ds.scenario("chen2016/smd-case1").with_(**{"simulation.t_final": 0.05})
    res = ds.simulate(sc, plant=plant, on_failure="ignore")
    assert res.scenario["plant"]["type"] == "python"  # not the scenario's "expr" plant
    assert res.scenario["plant"]["function"].endswith("f")
    base = ds.simulate(sc)
    assert base.scenario["plant"] != res.scenario["plant"]


# ----------------------------------------------------------------------------- reproduce
@pytest.fixture(scope="module")
def quick_out(tmp_path_factory):
    """``dynsurf reproduce chen2016 --quick`` once for the tests below."""
    out = tmp_path_factory.mktemp("repro")
    so, se = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(so), contextlib.redirect_stderr(se):
        rc = cli.main(["reproduce", "chen2016", "--out", str(out), "--quick"])
    return out, rc, so.getvalue(), se.getvalue()


def test_reproduce_completes_and_prints_the_tables(quick_out):
    _, rc, out, err = quick_out
    assert rc == 0, err
    for t in ("Table 1", "Table 2", "Table 3", "Table 4", "fj-step", "fj-trapezoid", "Claims"):
        assert t in out
    assert "QUICK MODE" in out
    n = chen2016.planned_runs()
    assert f": {n}/{n} runs (100 %)" in err  # the progress lines reached the total


def test_reproduce_log_has_no_carriage_return_and_short_lines(quick_out):
    """stderr is not a terminal here: plain progress lines, never a ``\\r``."""
    out_dir, _, out, err = quick_out
    assert "\r" not in err and "\r" not in out
    assert all(len(ln) <= 100 for ln in err.splitlines()), max(err.splitlines(), key=len)
    tables = (out_dir / "chen2016" / "tables.txt").read_text(encoding="utf-8")
    for text in (out, tables):
        widest = max(text.splitlines(), key=len)
        assert len(widest) <= 100, widest
    assert "Table 3" in tables and "v_max = " in tables  # the wide tables were split, kept


def test_progress_bar_off_a_terminal_writes_plain_lines():
    from dynsurf.progress import ProgressBar

    log = io.StringIO()
    bar = ProgressBar(5, "demo", log, every_s=0.0)
    for i in range(5):
        bar(f"run {i}")
    bar.close()
    lines = log.getvalue().splitlines()
    assert "\r" not in log.getvalue() and len(lines) == 5
    assert lines[-1].startswith("demo: 5/5 runs (100 %)") and lines[-1].endswith("run 4")
    quiet = io.StringIO()
    with ProgressBar(3, "q", quiet, enabled=False) as b:
        b.update(3)
    assert quiet.getvalue() == ""


def test_progress_bar_on_a_terminal_is_a_tqdm_bar():
    from dynsurf.progress import ProgressBar

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    tty = Tty()
    with ProgressBar(4, "demo", tty) as bar:
        bar.update(4)
    assert "\r" in tty.getvalue() and "4/4" in tty.getvalue()  # redrawn in place


def test_default_workers_are_the_available_cores(monkeypatch):
    from dynsurf.studies import common

    monkeypatch.delenv("DYNSURF_WORKERS", raising=False)
    assert common.default_workers() == common.available_cpus() >= 1
    if hasattr(os, "sched_getaffinity"):
        assert common.available_cpus() == len(os.sched_getaffinity(0))
    monkeypatch.setenv("DYNSURF_WORKERS", "3")
    assert common.default_workers() == 3
    monkeypatch.setenv("DYNSURF_WORKERS", "zero")
    with pytest.raises(ValueError, match="DYNSURF_WORKERS"):
        common.default_workers()


def test_reproduce_passes_workers_series_and_format_to_the_study(monkeypatch, tmp_path):
    seen = {}

    def fake(out, progress=None, *, quick=False, workers=None, series="csv", fmt="png"):
        seen.update(quick=quick, workers=workers, series=series, fmt=fmt)
        return StudyOutput(rows=[], text="fake")

    mod = type("M", (), {"reproduce": staticmethod(fake), "__name__": "fake"})
    monkeypatch.setattr(cli, "_study_module", lambda name: mod)
    so, se = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(so), contextlib.redirect_stderr(se):
        cli.main(["reproduce", "chen2016", "--out", str(tmp_path), "--workers", "3",
                  "--series", "csv", "--format", "svg"])
    assert seen == {"quick": False, "workers": 3, "series": "csv", "fmt": "svg"}
    assert cli.main(["reproduce", "chen2016", "--workers", "0"]) == 2


def test_split_table_and_fit_width_keep_lines_within_100():
    from dynsurf.studies.common import fit_width, split_table

    head = "  name " + "".join(f"| col{i:<4}" for i in range(12))
    rows = [head] + ["  r    " + "".join(f"| {i:>6}" for i in range(12)) + " !"]
    out = split_table(rows, [7 + 8 * i for i in range(13)])
    assert max(len(ln) for ln in out) <= 100
    assert sum(ln.startswith("  name") for ln in out) == 2  # two blocks, label repeated
    assert "col11" in "".join(out) and out[-1].endswith("!")
    long = "  " + "word " * 60
    wrapped = fit_width(long).splitlines()
    assert max(map(len, wrapped)) <= 100 and wrapped[1].startswith("      word")


def test_reproduce_metrics_csv_has_one_row_per_run(quick_out):
    out, _, _, _ = quick_out
    with (out / "metrics.csv").open(encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    cols = list(rows[0])
    assert cols[:len(P1_COLUMNS)] == P1_COLUMNS
    assert "status" in cols and "status_message" in cols
    specs = chen2016.plan()
    assert len(rows) == len(specs)
    keys = {(r["case"], r["scheme"], float(r["v_max"])) for r in rows}
    assert keys == {(s.case, s.scheme, s.v_max) for s in specs}
    assert all(r["study"] == "chen2016" for r in rows)
    assert all(r["status"] for r in rows)
    # the paper's numbers sit beside ours where the paper has them, and only there
    t1 = next(r for r in rows if r["case"] == "smd-case1" and r["scheme"] == "S1"
              and float(r["v_max"]) == 14.0)
    assert float(t1["paper_IAE"]) == 0.0311 and float(t1["paper_ISDV"]) == 452.2407
    t3 = next(r for r in rows if r["case"] == "smd-case1" and r["scheme"] == "S2"
              and float(r["v_max"]) == 10.0)
    assert float(t3["paper_IAE"]) == 0.6036 and t3["paper_ISDE"] == ""
    assert all(r["paper_IAE"] == "" for r in rows if r["case"].startswith("fj-")
               or r["scheme"] == "S2-nr")


def test_reproduce_writes_figures_runs_and_claims(quick_out):
    out, _, _, _ = quick_out
    root = out / "chen2016"
    figs = sorted(p.name for p in (root / "figures").glob("*.png"))
    for n in (3, 4, 5, 6, 7, 8, 10, 11, 12, 13, 14, 15):
        assert any(f.startswith(f"fig{n:02d}_") for f in figs), n
    assert "table3_smd-case1_sweep.png" in figs and "table4_smd-case2_sweep.png" in figs
    series = list((root / "runs").glob("*.csv")) + list((root / "runs").glob("*.parquet"))
    assert len(series) == chen2016.planned_runs()
    data = json.loads((root / "claims.json").read_text(encoding="utf-8"))
    ids = {c["id"] for c in data["claims"]}
    assert {"fj-step/overshoot", "fj-step/faster-than-S3", "fj-step/largest-static-error",
            "fj-trapezoid/S2-diverges", "fj-trapezoid/less-control-cost"} <= ids
    for c in data["claims"]:
        assert c["outcome"] in ("holds", "fails", "tie", "n/a")
        assert c["claim"] and c["test"]
    assert (root / "tables.txt").read_text(encoding="utf-8").startswith("P1")


def test_reproduce_unknown_study_is_a_usage_error(capsys, tmp_path):
    assert cli.main(["reproduce", "nosuch", "--out", str(tmp_path)]) == 2


def test_reproduce_all_without_liu2016_still_runs_chen2016(monkeypatch, capsys, tmp_path):
    calls = []

    def fake(out, progress=None, quick=False):
        calls.append(out)
        progress("chen2016 fake run")
        return StudyOutput(rows=[{"study": "chen2016", "case": "c", "scheme": "S1",
                                  "status": "ok"}], text="fake tables")

    real = cli._study_module
    monkeypatch.setattr(chen2016, "reproduce", fake)
    monkeypatch.setattr(cli, "_study_module",
                        lambda name: None if name == "liu2016" else real(name))
    rc = cli.main(["reproduce", "--out", str(tmp_path)])
    cap = capsys.readouterr()
    assert rc == 0
    assert calls == [tmp_path]
    assert "liu2016 is unavailable" in cap.err
    assert "fake tables" in cap.out
    assert (tmp_path / "metrics.csv").exists()
    assert cli.main(["reproduce", "liu2016", "--out", str(tmp_path)]) == 1


# ----------------------------------------------------------------------------- study helpers
def test_overshoot_and_settling_time_of_a_known_response():
    t = np.linspace(0.0, 10.0, 10001)
    y = 1.0 - np.exp(-t) * (np.cos(3.0 * t) + np.sin(3.0 * t) / 3.0)  # peak at t = π/3
    assert math.isclose(chen2016.overshoot(y, 0.0, 1.0), math.exp(-math.pi / 3), rel_tol=1e-4)
    assert chen2016.overshoot(-y, 0.0, -1.0) == pytest.approx(math.exp(-math.pi / 3), 1e-4)
    ts = chen2016.settling_time(t, y - 1.0, 0.02)
    assert abs(y[t >= ts] - 1.0).max() <= 0.02 < abs(y[t < ts][-1] - 1.0)
    assert chen2016.settling_time(t, np.ones_like(t), 0.5) == math.inf


def test_window_mean_abs_is_the_time_average():
    t = np.linspace(0.0, 2.0, 2001)
    assert chen2016.window_mean_abs(t, np.sin(np.pi * t), 0.0, 2.0) == pytest.approx(
        2 / np.pi, rel=1e-5)
    assert math.isnan(chen2016.window_mean_abs(t, t, 5.0, 6.0))


@pytest.mark.parametrize("a, b, want", [
    (1.0, 2.0, "holds"), (2.0, 1.0, "fails"), (1.0, 1.005, "tie"), (1.0, math.inf, "holds"),
    (math.inf, 1.0, "fails"), (math.inf, math.inf, "tie"), (math.nan, 1.0, "n/a")])
def test_compare_less(a, b, want):
    assert chen2016.compare_less(a, b) == want


# ----------------------------------------------------------------------------- concurrency
def _pid_job(name):
    def job(progress):
        progress(f"{name} one")
        progress(f"{name} two")
        return StudyOutput(rows=[{"study": name}], text=f"{name} pid {os.getpid()}")
    return job


def _failing_job(progress):
    progress("bad started")
    raise RuntimeError("no such gain\nsecond line")


def _dying_job(progress):
    progress("dying")
    os._exit(3)


@pytest.mark.skipif(not can_fork(), reason="needs fork")
def test_run_studies_runs_each_study_in_its_own_process_and_forwards_progress():
    seen = []
    out = run_studies({"a": _pid_job("a"), "b": _pid_job("b")}, seen.append)
    assert list(out) == ["a", "b"]
    pids = {int(o.text.split()[-1]) for o in out.values()}
    assert len(pids) == 2 and os.getpid() not in pids
    assert sorted(seen) == ["a one", "a two", "b one", "b two"]
    assert seen.index("a one") < seen.index("a two")
    assert out["b"].rows == [{"study": "b"}]


@pytest.mark.skipif(not can_fork(), reason="needs fork")
def test_run_studies_reports_a_failing_or_dying_study_by_name_and_keeps_the_others():
    seen = []
    out = run_studies({"bad": _failing_job, "good": _pid_job("good"), "dead": _dying_job},
                      seen.append)
    assert list(out) == ["bad", "good", "dead"]
    assert isinstance(out["bad"], StudyFailure)
    assert (out["bad"].name, out["bad"].message) == ("bad",
                                                      "RuntimeError: no such gain second line")
    assert all(o.elapsed_s >= 0 for o in out.values())
    assert isinstance(out["good"], StudyOutput) and out["good"].text.startswith("good")
    assert isinstance(out["dead"], StudyFailure) and out["dead"].name == "dead"
    assert "exit code 3" in out["dead"].message
    assert {"bad started", "dying", "good one"} <= set(seen)


def test_run_studies_in_process_when_not_concurrent():
    out = run_studies({"a": _pid_job("a"), "bad": _failing_job}, lambda m: None,
                      concurrent=False)
    assert out["a"].text == f"a pid {os.getpid()}"
    assert out["bad"].message.startswith("RuntimeError: no such gain")


@pytest.mark.skipif(not can_fork(), reason="needs fork")
def test_reproduce_all_reports_a_failed_study_and_exits_1(monkeypatch, capsys, tmp_path):
    from dynsurf.studies import liu2016

    def fake_chen(out, progress=None, quick=False):
        progress("chen2016 fake run")
        return StudyOutput(rows=[{"study": "chen2016", "case": "c", "scheme": "S1",
                                  "status": "ok"}], text="fake chen tables")

    def broken_liu(out, progress=None, quick=False):
        progress("liu2016 fake run")
        raise ValueError("bad bound")

    monkeypatch.setattr(chen2016, "reproduce", fake_chen)
    monkeypatch.setattr(liu2016, "reproduce", broken_liu)
    rc = cli.main(["reproduce", "all", "--out", str(tmp_path)])
    cap = capsys.readouterr()
    assert rc == 1
    assert "dynsurf: study liu2016 failed: ValueError: bad bound" in cap.err
    assert "fake chen tables" in cap.out and "Traceback" not in cap.err
    n = chen2016.planned_runs() + liu2016.planned_runs()
    assert f": 2/{n} runs" in cap.err and f": 3/{n}" not in cap.err  # one counter for both
    with (tmp_path / "metrics.csv").open(encoding="utf-8") as fh:
        assert [r["study"] for r in csv.DictReader(fh)] == ["chen2016"]


@pytest.mark.slow
def test_reproduce_all_quick_runs_both_studies(tmp_path):
    """The real thing, shortened: both studies at once, tables in order, every figure."""
    from dynsurf.studies import liu2016

    so, se = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(so), contextlib.redirect_stderr(se):
        rc = cli.main(["reproduce", "all", "--out", str(tmp_path), "--quick"])
    out, err = so.getvalue(), se.getvalue()
    assert rc == 0, err
    assert out.index("P1 — Chen") < out.index("P2 (Liu") < out.index("wrote ")
    n = chen2016.planned_runs() + liu2016.planned_runs()
    assert f": {n}/{n} runs (100 %)" in err and "\r" not in err
    for text in (out, (tmp_path / "liu2016" / "table.txt").read_text(encoding="utf-8")):
        assert max(len(ln) for ln in text.splitlines()) <= 100
    with (tmp_path / "metrics.csv").open(encoding="utf-8") as fh:
        studies = [r["study"] for r in csv.DictReader(fh)]
    assert studies.count("chen2016") == chen2016.planned_runs()
    assert studies.count("liu2016") == 3 * liu2016.planned_runs()
    chen_figs = sorted(p.name for p in (tmp_path / "chen2016" / "figures").glob("*.png"))
    assert chen_figs == sorted(
        [f"fig{a:02d}_{c}_{k}.png" for c, nums in chen2016.FIGURES.items()
         for a, k in zip(nums, ("tracking", "errors", "inputs"), strict=True)]
        + ["table3_smd-case1_sweep.png", "table4_smd-case2_sweep.png"])
    schemes = ("liu2016", "liu2016-corrected", "liu2016-noppc", "liu2016-corrected-noppc")
    liu_figs = sorted(p.name for p in (tmp_path / "liu2016" / "figures").glob("*.png"))
    assert liu_figs == sorted([f"{s}_{k}.png" for s in schemes
                               for k in ("outputs", "errors", "inputs")]
                              + ["liu2016_ppc_vs_noppc.png",
                                 "liu2016-corrected_ppc_vs_noppc.png"])
