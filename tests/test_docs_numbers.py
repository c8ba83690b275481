"""The figures marked in the docs equal what their stored sources give (issue 15).

``scripts/docs_numbers.py`` regenerates every ``<!-- num:SOURCE:EXPR;OPS -->…<!-- /num -->``
figure in the markdown files it lists from the stored JSON outputs (benchmarks/results.json,
the pinned studies, docs/data/reproduction.json).  Here the committed text is compared with
what the script would write: a figure typed by hand, or left stale after a source was
updated, fails the test with the file, line, key and the command that rewrites it.
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("docs_numbers",
                                               ROOT / "scripts" / "docs_numbers.py")
dn = importlib.util.module_from_spec(_spec)
sys.modules.setdefault("docs_numbers", dn)  # dataclasses look their module up there
_spec.loader.exec_module(dn)


@pytest.mark.parametrize("rel", dn.FILES)
def test_committed_figures_equal_their_sources(rel):
    path = ROOT / rel
    if not path.is_file():
        pytest.skip(f"{rel} does not exist")
    _, found = dn.process(path.read_text(encoding="utf-8"), rel, {})
    assert not found, "\n".join(str(f) for f in found)


def test_marked_files_have_markers():
    n = sum(len(dn.MARK.findall((ROOT / rel).read_text(encoding="utf-8")))
            for rel in ("docs/performance.md", "docs/reproduction.md"))
    assert n >= 20


def test_every_source_used_is_a_stored_json_file():
    used = {m.group("key").partition(":")[0] for rel in dn.FILES if (ROOT / rel).is_file()
            for m in dn.MARK.finditer((ROOT / rel).read_text(encoding="utf-8"))}
    assert {"bench", "pin1", "repro"} <= used
    for name in used:
        rel = dn.SOURCES[name]
        assert (ROOT / rel).is_file(), f"source {name}: {rel} missing"
        json.loads((ROOT / rel).read_text(encoding="utf-8"))


def test_lookup_matches_dotted_keys_whole():
    data = {"B1": {"dt_scan": {"0.002": {"IAE": 1.5}, "0.001": {"IAE": 2.5}},
                   "lines": {"scipy, RHS = x": {"t": [3.0, 1.0]}},
                   "runs": {"case|S1|v=14.0": 7.0}}}
    assert dn.lookup(data, "B1.dt_scan.0.002.IAE") == 1.5
    assert dn.lookup(data, "B1.lines.scipy, RHS = x.t.1") == 1.0
    assert dn.lookup(data, "B1.runs.case/S1/v=14.0") == 7.0
    with pytest.raises(dn.DocsNumberError, match="no key 'nope'"):
        dn.lookup(data, "B1.nope")


def test_operations():
    assert dn.apply_op(0.0018898, "ms") == pytest.approx(1.8898)
    assert dn.apply_op(1.8898, ".2f") == "1.89"
    assert dn.apply_op(12345.6, ",.0f") == "12\u2009346"
    assert dn.apply_op(1.0469e-07, "e2") == "1.05e-7"
    assert dn.apply_op(76123.0, "p1") == "7.6·10⁴"
    assert dn.apply_op([3.0, 1.0, 2.0], "min") == 1.0
    assert dn.apply_op("2026-12-15 22:48:17", "date") == "2026-12-15"
    assert dn.apply_op([0.964, 0.95, 0.99], "load") == "0.96"
    assert dn.apply_op(0.24, "#.3g") == "0.240"
    assert dn.apply_op(217.0, "le:50") == "missed by 334 %"
    assert dn.apply_op(1.89, "le:2") == "met" and dn.apply_op(73.8, "ge:80") == "missed by 8 %"
    assert dn.apply_op(2869.0, "div:1000") == pytest.approx(2.869)
    with pytest.raises(dn.DocsNumberError, match="unknown operation"):
        dn.apply_op(1.0, "bogus")


def test_missing_values_and_strings(monkeypatch, tmp_path):
    src = tmp_path / "s.json"
    src.write_text(json.dumps({"t": None, "u": 0.4351, "d": "2026-12-15 22:48:17",
                               "e": [], "l": ["a", "b"]}))
    monkeypatch.setitem(dn.SOURCES, "t", str(src))
    assert dn.evaluate("t:t;or:none;.3f") == "none"
    assert dn.evaluate("t:u;or:none;.3f") == "0.435"
    assert dn.evaluate("t:d;date") == "2026-12-15"
    assert dn.evaluate("t:e;join;or:none") == "none"
    assert dn.evaluate("t:l;join;or:none") == "a; b"


def test_stale_and_broken_markers_are_reported(monkeypatch, tmp_path):
    src = tmp_path / "s.json"
    src.write_text(json.dumps({"a": {"b": 0.25}, "c": 0.5}))
    assert "|" not in "".join(dn.MARK.findall((ROOT / "docs" / "performance.md").read_text(
        encoding="utf-8"))[0])  # a pipe would split a markdown table cell
    monkeypatch.setitem(dn.SOURCES, "t", str(src))
    text = ("x <!-- num:t:a.b;pct;.0f -->25<!-- /num --> y "
            "<!-- num:t:a.b / c;.2f -->0.40<!-- /num --> "
            "<!-- num:t:gone;.1f -->1.0<!-- /num -->")
    new, found = dn.process(text, "doc.md", {})
    assert "<!-- num:t:a.b / c;.2f -->0.50<!-- /num -->" in new
    assert [f.key for f in found] == ["t:a.b / c;.2f", "t:gone;.1f"]
    assert "run `python scripts/docs_numbers.py`" in str(found[0])
    assert "doc.md:1" in str(found[0]) and "'0.40'" in str(found[0])
    assert found[1].error and "no key 'gone'" in str(found[1])
