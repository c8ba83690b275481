"""Outputs: atomic files, all-or-nothing run folders, strict JSON, exit codes, sweep recovery.

The full-disk and read-only tests mount a small tmpfs (root only; skipped otherwise, with
the reason) and unmount it in a ``finally``.  The CLI runs in-process (``cli.main``).
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import re
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

import dynsurf as ds
from conftest import linear_base_toml
from dynsurf import cli
from dynsurf.core.atomic import OutputError

SETS = ["simulation.t_final=0.5", "simulation.dt=1e-3"]
#: CSV series: the full-disk tests need a file larger than the room left (Parquet is small)
SHORT = [x for s in SETS for x in ("--set", s)] + ["--series", "csv"]
SMD = "chen2016/smd-case1"
#: ``dynsurf run --out`` names its files by scenario and a hash of the overrides
STEM = cli.run_stem(SMD, cli.parse_sets(SETS))


def _lines(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if ln.strip()]


def _strict(text: str) -> Any:
    """``json.loads`` that refuses ``NaN``, ``Infinity`` and ``-Infinity``."""
    def refuse(name: str) -> Any:
        raise ValueError(f"non-standard JSON constant {name}")

    return json.loads(text, parse_constant=refuse)


def _finite_numbers(obj: Any) -> list[float]:
    if isinstance(obj, dict):
        return [x for v in obj.values() for x in _finite_numbers(v)]
    if isinstance(obj, list):
        return [x for v in obj for x in _finite_numbers(v)]
    if isinstance(obj, (int, float)) and not isinstance(obj, bool):
        return [float(obj)]
    return []


def _snapshot(d: Path) -> dict[str, bytes]:
    """Every file under ``d`` (hidden ones included) with its bytes."""
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


# ----------------------------------------------------------------------------- tmpfs helpers
@contextlib.contextmanager
def tmpfs(where: Path, size: str) -> Iterator[Path]:
    """Mount a tmpfs of ``size`` at ``where`` for the block; unmount it in a ``finally``."""
    if os.name != "posix" or os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("needs root and mount(8) to mount a small tmpfs (full-disk tests)")
    where.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip() or r.returncode}")
    try:
        yield where
    finally:
        if subprocess.run(["umount", str(where)], capture_output=True).returncode != 0:
            subprocess.run(["umount", "-l", str(where)], capture_output=True)


def remount_ro(where: Path) -> None:
    r = subprocess.run(["mount", "-o", "remount,ro", str(where)], capture_output=True,
                       text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot remount the tmpfs read-only: {r.stderr.strip()}")


def fill(fs: Path, leave: int = 0) -> Path:
    """Fill the file system ``fs`` with a filler file, then free ``leave`` bytes of it."""
    filler = fs / "filler"
    block = b"\0" * 65536
    fd = os.open(filler, os.O_WRONLY | os.O_CREAT, 0o644)
    try:
        while True:
            try:
                if os.write(fd, block) == 0:
                    break
            except OSError as err:
                assert err.errno == errno.ENOSPC
                break
    finally:
        os.close(fd)
    if leave:
        os.truncate(filler, max(0, filler.stat().st_size - leave))
    return filler


# ----------------------------------------------------------------------------- full disk
def test_run_out_on_a_full_disk_exits_5_and_keeps_the_previous_result(tmp_path, capsys):
    with tmpfs(tmp_path / "fs", "1m") as fs:
        out = fs / "out"
        assert cli.main(["run", SMD, *SHORT, "--out", str(out)]) == 0
        before = _snapshot(out)
        assert sorted(before) == [f"{STEM}.csv", f"{STEM}.json", f"{STEM}.png"]
        assert len(before[f"{STEM}.csv"]) > 64 * 1024  # record_every = 1: a large CSV
        capsys.readouterr()
        fill(fs, leave=16 * 1024)                      # room for a JSON, not for the CSV
        rc = cli.main(["run", SMD, *SHORT, "--set", "controller.scheme=S2",
                       "--out", str(out)])
        cap = capsys.readouterr()
        assert rc == cli.EXIT_OUTPUT == 5
        err = _lines(cap.err)
        assert len(err) == 1 and "Traceback" not in cap.err, cap.err
        stem_s2 = cli.run_stem(SMD, cli.parse_sets([*SETS, "controller.scheme=S2"]))
        assert str(out / f"{stem_s2}.csv") in err[0] and "No space left" in err[0]
        assert _snapshot(out) == before                # previous result intact, no partial file


def test_result_save_and_to_csv_on_a_full_disk_keep_the_previous_files(tmp_path):
    base = ds.scenario(SMD).with_(**{"simulation.t_final": 0.5, "simulation.dt": 1e-3})
    res = ds.simulate(base)
    other = ds.simulate(base.with_(**{"controller.scheme": "S2"}))
    with tmpfs(tmp_path / "fs", "1m") as fs:
        out = fs / "out"
        assert res.save(out, "r") == out
        before = _snapshot(out)
        assert sorted(before) == ["r.csv", "r.json"]
        fill(fs, leave=16 * 1024)
        with pytest.raises(OutputError, match=r"r\.csv: cannot write: No space left") as ei:
            other.save(out, "r")
        assert "\n" not in str(ei.value)
        with pytest.raises(OutputError, match=r"r\.csv"):
            other.to_csv(out / "r.csv")
        assert _snapshot(out) == before


# ----------------------------------------------------------------------------- strict JSON
def test_run_json_is_strict_with_metrics_for_siso_mimo_and_a_stopped_run(tmp_path, capsys):
    out = tmp_path / "o"
    assert cli.main(["run", SMD, *SHORT, "--out", str(out / "p1")]) == 0
    assert cli.main(["run", "liu2016/mimo3", "--set", "simulation.t_final=0.2",
                     "--out", str(out / "mimo")]) == 0
    # stops at its first step: every metric is nan, written as null
    assert cli.main(["run", SMD, *SHORT, "--set", "controller.Gamma=1e12",
                     "--out", str(out / "stopped")]) == cli.EXIT_STOPPED
    printed = capsys.readouterr().out
    files = sorted(out.rglob("*.json"))
    assert len(files) == 3
    data = {f.parent.name: _strict(f.read_text(encoding="utf-8")) for f in files}
    p1 = data["p1"]["metrics"]
    assert {"IAE", "ISDE", "IAV", "ISDV"} <= set(p1)
    assert all(math.isfinite(v) for v in p1.values())
    assert data["p1"]["metric_signals"] == {"error": "e", "control": "v"}
    assert data["p1"]["status"]["time"] is None          # nan → null
    mimo = data["mimo"]["metrics"]
    assert list(mimo) == ["subsystem 1", "subsystem 2", "subsystem 3"]
    for label, met in mimo.items():
        assert {"IAE", "ISDE", "IAV", "ISDV"} <= set(met) and all(
            math.isfinite(v) for v in met.values()), label
        assert label in printed                          # what the CLI printed is saved
    assert data["mimo"]["metric_signals"]["subsystem 2"] == {"error": "e2", "control": "v2"}
    assert f"{mimo['subsystem 2']['IAE']:.6g}" in printed
    stopped = data["stopped"]
    assert stopped["status"]["name"] == "diverged"
    assert all(v is None for v in stopped["metrics"].values())
    assert _finite_numbers(data)                        # numbers survived the cleaning


# ----------------------------------------------------------------------------- exit codes
def test_help_documents_the_exit_codes(capsys):
    assert cli.main(["--help"]) == 0
    text = capsys.readouterr().out
    assert "exit codes:" in text
    for code in ("0 ", "2 ", "3 ", "4 ", "5 "):
        assert f"  {code}" in text
    assert cli.main(["sweep", "--help"]) == 0
    assert "exit codes:" in capsys.readouterr().out


def test_a_diverging_run_exits_3_and_still_writes_its_files(tmp_path, capsys):
    out = tmp_path / "div"
    stem = cli.run_stem(SMD, cli.parse_sets([*SETS, "simulation.divergence_bound=1.0"]))
    rc = cli.main(["run", SMD, *SHORT, "--set", "simulation.divergence_bound=1.0",
                   "--out", str(out)])
    cap = capsys.readouterr()
    assert rc == cli.EXIT_STOPPED == 3
    assert "status: diverged at t = " in cap.out
    assert _lines(cap.err) == [ln for ln in _lines(cap.err) if "stopped early" in ln]
    assert sorted(p.name for p in out.iterdir()) == [f"{stem}.csv", f"{stem}.json",
                                                       f"{stem}.png"]
    meta = _strict((out / f"{stem}.json").read_text(encoding="utf-8"))
    assert meta["status"]["name"] == "diverged" and meta["status"]["time"] > 0
    assert math.isfinite(meta["metrics"]["IAE"])
    rows = (out / f"{stem}.csv").read_text(encoding="utf-8").splitlines()
    assert len(rows) > 10                                # the partial series is there


def test_bad_input_exits_2(capsys):
    assert cli.main(["run", "no/such-scenario"]) == cli.EXIT_USAGE == 2
    assert cli.main(["run", SMD, "--set", "actuator.v_max=-1"]) == 2
    err = _lines(capsys.readouterr().err)
    assert len(err) == 2 and "Traceback" not in "".join(err)


def test_out_on_a_file_exits_5_for_run_and_reproduce(tmp_path, capsys):
    f = tmp_path / "a-file"
    f.write_text("keep me", encoding="utf-8")
    for argv in (["run", SMD, *SHORT, "--out", str(f)],
                 ["run", SMD, *SHORT, "--out", str(f / "sub")],
                 ["reproduce", "chen2016", "--quick", "--out", str(f)],
                 ["reproduce", "chen2016", "--quick", "--out", str(f / "sub")]):
        rc = cli.main(argv)
        cap = capsys.readouterr()
        err = _lines(cap.err)
        assert rc == cli.EXIT_OUTPUT, (argv, cap.err)
        assert len(err) == 1 and str(f) in err[0] and "Traceback" not in cap.err, cap.err
    assert f.read_text(encoding="utf-8") == "keep me"


def test_read_only_out_exits_5(tmp_path, capsys):
    with tmpfs(tmp_path / "fs", "1m") as fs:
        (fs / "ro").mkdir()
        remount_ro(fs)
        for argv in (["run", SMD, *SHORT, "--out", str(fs / "ro")],
                     ["run", SMD, *SHORT, "--out", str(fs / "new")],
                     ["reproduce", "chen2016", "--quick", "--out", str(fs / "ro")]):
            rc = cli.main(argv)
            cap = capsys.readouterr()
            err = _lines(cap.err)
            assert rc == 5, (argv, cap.err)
            assert len(err) == 1 and "Read-only file system" in err[0], cap.err
            assert str(fs) in err[0]


# ----------------------------------------------------------------------------- sweeps
BASE = linear_base_toml(0.2)

OK_SWEEP = """
name = "ok4"
base = "base.toml"
chunk_size = 2
metrics = ["IAE"]
[[grid]]
path = "controller.k[0]"
values = [2.0, 3.0, 4.0, 5.0]
"""

ERROR_SWEEP = """
name = "with-error"
base = "base.toml"
chunk_size = 2
metrics = ["IAE"]
[[grid]]
path = "simulation.t_final"
values = [0.05, 0.2]
[[grid]]
path = "simulation.dt"
values = [1e-3, 0.1]
"""


def _spec(tmp_path: Path, text: str) -> Path:
    (tmp_path / "base.toml").write_text(BASE, encoding="utf-8")
    p = tmp_path / "sweep.toml"
    p.write_text(text, encoding="utf-8")
    return p


def _sweep(spec: Path, out: Path, *extra: str) -> int:
    return cli.main(["sweep", str(spec), "--out", str(out), "--workers", "0", "--no-progress",
                     *extra])


def _n_rows(out: Path) -> int:
    from dynsurf.sweeps import read_results

    return read_results(out).num_rows


def test_sweep_with_an_error_row_exits_4_and_its_manifest_is_strict_json(tmp_path, capsys):
    pytest.importorskip("pyarrow")
    spec, out = _spec(tmp_path, ERROR_SWEEP), tmp_path / "out"
    assert _sweep(spec, out) == cli.EXIT_NOT_OK == 4
    cap = capsys.readouterr()
    assert re.search(r"\d of 4 runs not ok \(.*1 error\)", cap.err), cap.err
    assert "Traceback" not in cap.err
    assert _sweep(spec, out) == 4                        # resumed, nothing new: still 4
    assert "0 computed now" in capsys.readouterr().out
    _strict((out / "sweep.json").read_text(encoding="utf-8"))
    assert _sweep(_spec(tmp_path, OK_SWEEP), tmp_path / "ok") == cli.EXIT_OK


def test_sweep_manifest_write_failure_then_rerun_works(tmp_path, capsys, monkeypatch):
    pytest.importorskip("pyarrow")
    import dynsurf.sweeps.store as store
    from dynsurf.core.atomic import write_with

    spec, out = _spec(tmp_path, OK_SWEEP), tmp_path / "out"
    real = store.write_text

    def no_space(path: str | Path, text: str) -> Path:
        if Path(path).name == store.MANIFEST:
            def writer(fh: Any) -> None:
                fh.write(text[:10].encode())
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            return write_with(path, writer)               # the real atomic path
        return real(path, text)

    monkeypatch.setattr(store, "write_text", no_space)
    assert _sweep(spec, out) == cli.EXIT_OUTPUT
    cap = capsys.readouterr()
    err = _lines(cap.err)
    assert len(err) == 1 and str(out / "sweep.json") in err[0] and "resume" in err[0], cap.err
    assert not (out / "sweep.json").exists()             # no half-written manifest
    monkeypatch.setattr(store, "write_text", real)
    assert _sweep(spec, out) == 0, capsys.readouterr().err  # treated as new, not refused
    assert _n_rows(out) == 4
    # an old-style truncated manifest in a folder without chunks is also treated as new
    (out / "sweep.json").write_text('{"format": 1, "plan', encoding="utf-8")
    shutil.rmtree(out / "runs")
    assert _sweep(spec, out) == 0
    _strict((out / "sweep.json").read_text(encoding="utf-8"))
    # chunks but no valid manifest: refused, one line saying how to recover
    (out / "sweep.json").unlink()
    capsys.readouterr()
    assert _sweep(spec, out) == 2
    err = _lines(capsys.readouterr().err)
    assert len(err) == 1 and "chunk file(s) but its sweep.json is missing" in err[0]
    assert "to recover" in err[0] and str(out / "runs") in err[0]


def test_sweep_full_disk_is_one_line_and_resumable(tmp_path, capsys, monkeypatch):
    pytest.importorskip("pyarrow")
    import dynsurf.sweeps.store as store
    from dynsurf.core.atomic import write_with

    spec, out = _spec(tmp_path, OK_SWEEP), tmp_path / "out"
    real = store.write_bytes

    def full_on_chunk_1(path: str | Path, data: bytes) -> Path:
        if Path(path).name == "chunk-00001.parquet":
            def writer(fh: Any) -> None:
                fh.write(data[: len(data) // 2])
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            return write_with(path, writer)               # the real atomic path
        return real(path, data)

    monkeypatch.setattr(store, "write_bytes", full_on_chunk_1)
    assert _sweep(spec, out) == cli.EXIT_OUTPUT
    cap = capsys.readouterr()
    err = _lines(cap.err)
    assert len(err) == 1 and "Traceback" not in cap.err, cap.err
    assert str(out / "runs" / "chunk-00001.parquet") in err[0] and "No space left" in err[0]
    assert sorted(p.name for p in (out / "runs").iterdir()) == ["chunk-00000.parquet"]
    monkeypatch.setattr(store, "write_bytes", real)
    assert _sweep(spec, out) == 0
    assert "1 chunks already done, 1 computed now" in capsys.readouterr().out
    assert _n_rows(out) == 4


def test_sweep_on_a_real_full_disk_resumes(tmp_path):
    pytest.importorskip("pyarrow")
    from dynsurf.sweeps import SweepError, run_sweep

    spec = _spec(tmp_path, OK_SWEEP)
    with tmpfs(tmp_path / "fs", "1m") as fs:
        out = fs / "out"
        filler: list[Path] = []
        with pytest.raises((OutputError, SweepError)) as ei:
            run_sweep(spec, out, workers=0, progress=False,
                      on_chunk=lambda k, n: filler.append(fill(fs)))
        assert isinstance(ei.value, OutputError), ei.value
        assert "chunk-00001" in str(ei.value) and "\n" not in str(ei.value)
        assert not [p for p in (out / "runs").iterdir() if p.name.startswith(".")]
        filler[0].unlink()
        rep = run_sweep(spec, out, workers=0, progress=False)
        assert (rep.skipped, rep.computed) == (1, 1) and _n_rows(out) == 4


def test_corrupt_chunk_under_summary_is_one_line_and_the_rest_is_summarized(tmp_path, capsys):
    pytest.importorskip("pyarrow")
    spec, out = _spec(tmp_path, OK_SWEEP), tmp_path / "out"
    assert _sweep(spec, out) == 0
    bad = out / "runs" / "chunk-00001.parquet"
    bad.write_bytes(bad.read_bytes()[:100])
    capsys.readouterr()
    rc = cli.main(["sweep", "--summary", str(out)])
    cap = capsys.readouterr()
    assert rc == cli.EXIT_NOT_OK
    err = _lines(cap.err)
    assert len(err) == 1 and str(bad) in err[0] and "Traceback" not in cap.err, cap.err
    assert "ok4: 2 of 4 runs finished" in cap.out        # the other chunk is summarized
    assert _sweep(spec, out) == 0                        # the rerun recomputes the bad chunk
    assert "1 chunks already done, 1 computed now" in capsys.readouterr().out
    assert cli.main(["sweep", "--summary", str(out)]) == 0
    assert "4 of 4 runs finished" in capsys.readouterr().out


def test_scheduler_that_is_not_an_address_is_one_line(tmp_path, capsys):
    pytest.importorskip("pyarrow")
    spec = _spec(tmp_path, OK_SWEEP)
    rc = cli.main(["sweep", str(spec), "--out", str(tmp_path / "o"), "--scheduler",
                   "not a url", "--no-progress"])
    cap = capsys.readouterr()
    assert rc == 2
    err = _lines(cap.err)
    assert len(err) == 1 and "--scheduler not a url" in err[0], cap.err
    assert "Traceback" not in cap.err


# ----------------------------------------------------------------------------- plots
def test_plot_of_an_unknown_signal_names_it_and_lists_the_available_ones():
    res = ds.simulate(ds.scenario(SMD).with_(**{"simulation.t_final": 0.05}))
    with pytest.raises(ValueError, match=r"'typo'.*available: .*y_d"):
        res.plot("typo")
    with pytest.raises(ValueError, match="'nope'"):
        res.plot("y", "nope")


# ----------------------------------------------------------------------------- notebook display
def _html_table(html: str) -> None:
    assert html.startswith("<table") and html.endswith("</table>")
    assert html.count("<tr>") >= 3 and "<script" not in html


def test_scenario_result_and_batch_reprs_are_short_and_have_an_html_table():
    sc = ds.scenario(SMD).with_(**{"simulation.t_final": 0.2, "actuator.v_max": 9.0})
    res = ds.simulate(sc)
    batch = ds.simulate_batch(sc, [{"actuator.v_max": v} for v in (8.0, 9.0, 10.0)])
    mimo = ds.simulate(ds.scenario("liu2016/mimo3").with_(**{"simulation.t_final": 0.05}))
    for obj in (sc, res, batch, mimo):
        text = repr(obj)
        assert len(text) < 300 and text.count("\n") <= 2, text
        _html_table(obj._repr_html_())
    assert SMD in repr(sc) and "actuator.v_max" in repr(sc)  # the override is named
    assert "ok" in repr(res) and f"IAE = {res.metrics()['IAE']:.4g}" in repr(res)
    assert "3 runs" in repr(batch) and "3 ok" in repr(batch)
    assert "&lt;" not in sc._repr_html_() or "<" in sc.scenario.description  # escaped text


def test_result_to_parquet_round_trips_every_signal(tmp_path):
    pq = pytest.importorskip("pyarrow.parquet", reason="Parquet needs pyarrow (sweep extra)")
    res = ds.simulate(ds.scenario(SMD).with_(**{"simulation.t_final": 0.1}))
    path = res.to_parquet(tmp_path / "r.parquet")
    table = pq.read_table(path)
    assert table.column_names == ["t", *res.names]
    assert (table.column("t").to_numpy() == res.t).all()
    assert (table.column("e").to_numpy() == res["e"]).all()  # float64, no rounding
    meta = json.loads(table.schema.metadata[b"dynsurf.meta"])
    assert meta["status"]["name"] == "ok"
    res.save(tmp_path, "s", series="csv")
    first = (tmp_path / "s.csv").read_text(encoding="utf-8").splitlines()[2].split(",")
    digits = [c.lstrip("-").split("e")[0].replace(".", "").lstrip("0") for c in first]
    assert max(map(len, digits)) <= 9  # 9 significant digits (CSV_FLOAT_FORMAT)
    with pytest.raises(ValueError, match="series must be one of parquet, csv"):
        res.save(tmp_path, "x", series="xlsx")
