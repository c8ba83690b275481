"""The HTML and Markdown reports: what they hold, escaping, detection, the commands."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import pytest

from dynsurf import cli
from dynsurf.reports import ReportError, build, detect, html, markdown, write_report
from dynsurf.reports.collect import (
    deviation_cell,
    flatten,
    paper_tables,
    parameter_table,
    provenance_section,
)
from dynsurf.reports.model import DEV_OK, DEV_WARN, Cell, Report, Section, Table, Text
from report_fixtures import quick_reproduce


@pytest.fixture(scope="module")
def out(tmp_path_factory) -> Path:
    return quick_reproduce(tmp_path_factory)


# ----------------------------------------------------------------------------- units
@pytest.mark.parametrize("ours, paper, cls", [
    (1.0 + 0.5 * DEV_OK, 1.0, "dev-ok"), (1.0 - 0.5 * DEV_OK, 1.0, "dev-ok"),
    (1.0 + 0.5 * (DEV_OK + DEV_WARN), 1.0, "dev-warn"), (1.0 + 2 * DEV_WARN, 1.0, "dev-bad"),
    (0.2, 1.0, "dev-bad"), (1.0, math.nan, "")])
def test_deviation_cells_are_marked_by_size(ours, paper, cls):
    cell = deviation_cell(ours, paper)
    assert cell.cls == cls
    if cls:
        assert cell.text.endswith("%") and cell.text[0] in "+-"


def test_paper_table_puts_paper_ours_and_deviation_side_by_side():
    rows = [{"study": "s", "case": "c", "scheme": "S1", "v_max": "14", "IAE": "0.04",
             "ISDE": "0.001", "IAV": "40", "ISDV": "400", "paper_IAE": "0.02",
             "paper_ISDE": "0.001", "paper_IAV": "", "paper_ISDV": "", "status": "OK"}]
    (t,) = paper_tables(rows)
    assert t.header[2:5] == ["IAE paper", "IAE ours", "IAE dev"]
    row = t.rows[0]
    assert [c.text for c in row[2:5]] == ["0.02", "0.04", "+100 %"]
    assert row[4].cls == "dev-bad"
    assert row[7].cls == "dev-ok"          # ISDE equal to the paper's
    assert row[10].text == "—"             # IAV: no paper value, no deviation


def test_parameters_carry_their_tag_and_note_and_varied_values_are_listed():
    a = {"plant": {"params": {"m": 0.3, "c": 6.75}}, "controller": {"scheme": "S1"},
         "paper": {"S1": {"IAE": 1.0}}}
    b = {"plant": {"params": {"m": 0.3, "c": 6.75}}, "controller": {"scheme": "S2"},
         "paper": {"S1": {"IAE": 1.0}}}
    prov = {"plant.params.m": {"tag": "inferred", "note": "feedforward fit"}}
    t = parameter_table([a, b], [prov, prov], "x")
    by = {r[0]: r for r in t.rows}
    assert by["plant.params.m"][2].text == "inferred"
    assert by["plant.params.m"][3] == "feedforward fit"
    assert by["plant.params.c"][2].text == "given"
    assert by["controller.scheme"][2].text == "varied"
    assert "S1" in by["controller.scheme"][1] and "S2" in by["controller.scheme"][1]
    assert not any(p.startswith("paper") for p in by)


def test_flatten_walks_tables_and_lists_of_tables():
    f = flatten({"a": {"b": [1, 2], "t": [{"x": 1}, {"x": 2}], "n": None}})
    assert f == {"a.b": [1, 2], "a.t[0].x": 1, "a.t[1].x": 2}


def test_provenance_names_the_source_hash_versions_and_command():
    from dynsurf import __version__
    from dynsurf._numba_cache import source_hash

    sec = provenance_section("dynsurf reproduce all", Path("out"))
    rows = {r[0]: r[1] for r in sec.blocks[0].rows}
    assert rows["dynsurf version"] == __version__
    assert rows["source hash"] == source_hash()
    assert rows["command line"] == "dynsurf reproduce all"
    assert {"Python", "numpy", "numba", "date (UTC)"} <= set(rows)


def _hostile_report() -> Report:
    evil = '<script>alert("x")</script> | *bold* [link](http://x) & `code`'
    return Report(evil, "run", evil, [Section("s1", evil, [
        Text(evil), Table([evil, "b"], [[Cell(evil, "dev-bad"), evil]], caption=evil,
                          note=evil)])])


def test_html_escapes_every_text():
    page = html.render(_hostile_report())
    assert "<script>" not in page
    assert "&lt;script&gt;" in page
    assert "http://x" in page and 'href="http://x"' not in page


def test_markdown_escapes_every_text():
    text = markdown.render(_hostile_report())
    assert "<script>" not in text
    assert r"\<script\>" in text
    table_rows = [ln for ln in text.splitlines() if ln.startswith("| ")]
    # an escaped pipe does not add a column: every row has as many cells as the header
    assert len({len(re.split(r"(?<!\\)\|", ln)) for ln in table_rows}) == 1
    assert r"\[link\](http://x)" in text  # the brackets escaped: no link is made


def test_detect_tells_each_kind_and_refuses_other_folders(tmp_path):
    with pytest.raises(ReportError, match="not a dynsurf output folder"):
        detect(tmp_path)
    with pytest.raises(ReportError, match="not a folder"):
        detect(tmp_path / "missing")
    (tmp_path / "sweep.json").write_text("{}")
    assert detect(tmp_path) == "sweep"
    t = tmp_path / "t"
    t.mkdir()
    (t / "tune.json").write_text("{}")
    assert detect(t) == "tune"
    r = tmp_path / "r"
    r.mkdir()
    (r / "a.json").write_text(json.dumps({"scenario": {}, "status": {}}))
    (r / "a.csv").write_text("t\n0\n")
    assert detect(r) == "run"
    (r / "metrics.csv").write_text("study\n")
    assert detect(r) == "reproduce"
    one = tmp_path / "chen2016"
    (one / "runs").mkdir(parents=True)
    (one / "claims.json").write_text("{}")
    assert detect(one) == "reproduce"  # one study's folder


def test_report_command_refuses_a_folder_that_is_no_output(tmp_path, capsys):
    assert cli.main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("dynsurf: error:") and "not a dynsurf output folder" in err
    assert len(err.strip().splitlines()) == 1


# ----------------------------------------------------------------------------- reproduce
def test_reproduce_writes_both_reports_beside_metrics_csv(out):
    assert (out / "metrics.csv").is_file()
    page = (out / "report.html").read_text(encoding="utf-8")
    md = (out / "report.md").read_text(encoding="utf-8")
    for sid in ("study-chen2016", "study-liu2016", "chen2016-tables", "chen2016-claims",
                "chen2016-figures", "chen2016-parameters", "liu2016-tables", "provenance"):
        assert f'data-section="{sid}"' in page, sid
    assert "QUICK MODE" in page and "QUICK MODE" in md
    assert "dynsurf reproduce all --out" in page and "--quick" in page  # the command
    links = re.findall(r"!\[[^\n]*?\]\(([^)\s]+)\)", md)
    assert len(links) >= 12
    assert [p for p in links if not (out / p).is_file()] == []  # each links a real file


@pytest.mark.parametrize("study", ["chen2016", "liu2016"])
def test_report_lists_every_claim_with_its_verdict_and_test(out, study):
    claims = json.loads((out / study / "claims.json").read_text())["claims"]
    page = (out / "report.html").read_text(encoding="utf-8")
    md = (out / "report.md").read_text(encoding="utf-8")
    section = page.split(f'data-section="{study}-claims"')[1].split("data-section=")[0]
    assert claims and "writes no claims file" not in section
    for c in claims:
        row = re.search(r"<tr><td class=\"(\w+)\">([^<]*)</td><td>"
                        + re.escape(html._e(c["id"])) + r"</td>(.*?)</tr>", section)
        assert row is not None, c["id"]
        assert row.group(2) == c["outcome"]
        assert html._e(c["test"]) in row.group(3)
        assert markdown.escape(c["id"]) in md


def test_paper_values_and_deviations_match_metrics_csv(out):
    import csv

    with (out / "metrics.csv").open() as fh:
        rows = [r for r in csv.DictReader(fh) if r["study"] == "chen2016"]
    n_paper = sum(1 for r in rows for m in ("IAE", "ISDE", "IAV", "ISDV") if r[f"paper_{m}"])
    page = (out / "report.html").read_text(encoding="utf-8")
    page = page.split('data-section="chen2016-tables"')[1]
    page = page.split('data-section="chen2016-claims"')[0]
    marked = re.findall(r'<td class="dev-(?:ok|warn|bad)">', page)
    assert n_paper > 0 and len(marked) == n_paper


def test_figures_are_inline_svg_with_unique_ids_and_nothing_external(out):
    page = (out / "report.html").read_text(encoding="utf-8")
    n_svg = page.count("<svg ")
    assert n_svg >= 4 * 3 + 4 * 2  # P1: 3 per case (+ sweeps); P2: 2 per run
    assert page.count('<figure class="fig">') == n_svg + page.count("<img ")
    ids = re.findall(r'\bid="([^"]+)"', page)
    assert len(ids) == len(set(ids)), "duplicate ids between inline figures"
    assert not re.search(r'(?:src|href)="(?:https?:)?//', page)
    assert "<script" not in page and "<link" not in page


def test_studies_drawn_in_parallel_give_the_same_report(out, monkeypatch):
    """The two studies' figures are drawn in forked processes; drawn here, the same bytes."""
    from dynsurf.reports import collect, html
    from dynsurf.studies import common

    par = html.render(collect.reproduce_report(out, "cmd"))
    monkeypatch.setattr(common, "can_fork", lambda: False)
    seq = html.render(collect.reproduce_report(out, "cmd"))
    when = re.compile(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d[+-]\d\d:\d\d")  # provenance's clock
    assert when.sub("T", par) == when.sub("T", seq)
    assert "f1001-" in par  # the second study's own id range


def test_every_parameter_of_a_run_is_in_the_report_with_its_tag(out):
    from dynsurf.scenarios.loader import load

    page = (out / "report.html").read_text(encoding="utf-8")
    sc = load("chen2016/smd-case1")
    for path, entry in sc.provenance.items():
        if path in ("actuator.v_max", "controller.scheme"):
            continue  # set per run by the study: listed as varied
        cells = re.search(r"<tr><td>" + re.escape(path) + r"</td><td>[^<]*</td>"
                          r"<td class=\"tag\">([^<]*)</td><td class=\"wrap\">([^<]*)</td>",
                          page)
        assert cells is not None, path
        assert cells.group(1) in (entry["tag"], "override", "varied")
        if cells.group(1) == entry["tag"]:
            assert cells.group(2) == html._e(entry["note"])


def test_report_command_rebuilds_the_same_sections(out, tmp_path, capsys):
    rc = cli.main(["report", str(out), "--out", str(tmp_path), "--no-figures"])
    assert rc == 0
    assert "wrote" in capsys.readouterr().out
    page = (tmp_path / "report.html").read_text(encoding="utf-8")
    assert 'data-section="chen2016-claims"' in page and "<svg" not in page
    assert "dynsurf report" in page


# ----------------------------------------------------------------------------- run
def test_report_of_a_run_folder(tmp_path, capsys):
    rc = cli.main(["run", "chen2016/smd-case1", "--set", "simulation.t_final=0.2",
                   "--set", "simulation.dt=1e-3", "--out", str(tmp_path)])
    assert rc == 0
    capsys.readouterr()
    assert detect(tmp_path) == "run"
    files = write_report(tmp_path, "dynsurf run …")
    page = files[0].read_text(encoding="utf-8")
    assert page.count("<svg ") == 1
    assert "simulation.t_final" in page and "override" in page  # the --set, tagged
    rep = build(tmp_path, figures=False)
    assert [s.id for s in rep.sections][-1] == "provenance"


# ----------------------------------------------------------------------------- sweep
def test_report_of_a_sweep_embeds_its_summary_and_figures(tmp_path_factory):
    pytest.importorskip("pyarrow")
    from report_fixtures import small_sweep

    d = small_sweep(tmp_path_factory)
    assert detect(d) == "sweep"
    page = write_report(d, "dynsurf report …")[0].read_text(encoding="utf-8")
    assert 'data-section="sweep-summary"' in page and 'data-section="provenance"' in page
    assert "IAE (ok runs)" in page
    assert page.count('<img src="data:image/png;base64,') >= 1
    md = (d / "report.md").read_text(encoding="utf-8")
    assert "](summary/" in md  # the Markdown links the summary's figure files


# ----------------------------------------------------------------------------- tune, errors
def test_report_of_a_tune_folder_shows_values_and_tuned_tags(tmp_path):
    from matplotlib.figure import Figure

    from dynsurf.scenarios.loader import resolve

    text = resolve("chen2016/smd-case1").read_text(encoding="utf-8")
    assert "\nGamma = 5.0\n" in text
    text = text.replace("\nGamma = 5.0\n", '\nGamma = { value = 7.5, tag = "tuned", '
                                           'note = "tuned: objective IAE = 0.01" }\n')
    (tmp_path / "best.toml").write_text(text, encoding="utf-8")
    (tmp_path / "result.json").write_text(json.dumps({
        "name": "t", "feasible": True, "objective": 0.01, "objective_text": "mean IAE",
        "values": {"controller.Gamma": 7.5}, "start": {"controller.Gamma": 5.0}}))
    (tmp_path / "validation.txt").write_text("validation on 4 fresh draws\n")
    fig = Figure(figsize=(2, 2))
    fig.subplots().plot([0, 1], [0, 1])
    fig.savefig(tmp_path / "convergence.png", format="png")
    assert detect(tmp_path) == "tune"
    page = write_report(tmp_path)[0].read_text(encoding="utf-8")
    assert re.search(r"<td>controller.Gamma</td><td class=\"num\">5</td>"
                     r"<td class=\"num\">7.5</td>", page)
    assert re.search(r"<td>controller.Gamma</td><td>7.5</td><td class=\"tag\">tuned</td>",
                     page)
    assert page.count('<img src="data:image/png;base64,') == 1
    assert "validation on 4 fresh draws" in page


def test_report_that_cannot_be_written_is_exit_5(out, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert cli.main(["report", str(out), "--out", str(blocker), "--no-figures"]) == 5
    err = capsys.readouterr().err
    assert err.startswith("dynsurf: error:") and len(err.strip().splitlines()) == 1


def test_a_report_that_fails_to_build_leaves_reproduce_alone(monkeypatch, tmp_path, capsys):
    import argparse
    import io

    import dynsurf.reports as reports
    from dynsurf.reports.cli import report_after_reproduce

    def broken(*a, **k):
        raise RuntimeError("no\nluck")

    monkeypatch.setattr(reports, "write_report", broken)
    err = io.StringIO()
    report_after_reproduce(argparse.Namespace(study="all", out=tmp_path, quick=False),
                           io.StringIO(), err)
    assert err.getvalue() == "dynsurf: report not written: RuntimeError: no luck\n"
