"""The malformed-input corpus (tests/data/malformed.toml): one line naming the field, always.

Every case is data: a scenario file with one edit, a ``--set``, a sweep file or CLI flags.
Each must be refused with one line that names its field and says what is wrong — through
the Python API (``ScenarioError`` / ``SweepError``, no ``--set`` wording) and through the CLI
(exit code 2, one stderr line, no traceback).
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

import dynsurf as ds
from dynsurf.cli import main
from dynsurf.scenarios.loader import resolve

CASES = tomllib.loads((Path(__file__).parent / "data" / "malformed.toml").read_text(
    encoding="utf-8"))["case"]


def _id(case: dict) -> str:
    body = case.get("new") or case.get("set") or case.get("text") or case.get("argv")
    return f"{case['kind']}:{case['field']}:{str(body)[:40]}"


def _one_line_naming(text: str, case: dict) -> None:
    text = text.strip()
    assert "\n" not in text, text
    assert "Traceback" not in text, text
    assert case["field"] in text, text
    assert case["says"] in text, text


def test_corpus_is_large_and_covers_every_kind():
    kinds = {c["kind"] for c in CASES}
    assert len(CASES) >= 60 and kinds == {"scenario", "set", "sweep", "cli"}


@pytest.mark.parametrize("case", CASES, ids=_id)
def test_malformed_input_is_one_line_naming_the_field(case, tmp_path, capsys):
    kind = case["kind"]
    if kind == "scenario":
        text = resolve(case.get("base", "chen2016/smd-case1")).read_text(encoding="utf-8")
        old = case["old"].replace("\\n", "\n")
        assert old in text, f"corpus case out of date: {old!r} not in the base file"
        path = tmp_path / "bad.toml"
        path.write_text(text.replace(old, case["new"].replace("\\n", "\n"), 1),
                        encoding="utf-8")
        with pytest.raises(ds.ScenarioError) as err:
            ds.load(path)
        _one_line_naming(str(err.value), case)
        assert "--set" not in str(err.value)
        argv = ["run", str(path)]
    elif kind == "set":
        argv = ["run", case.get("base", "chen2016/smd-case1")]
        for s in case["set"]:
            argv += ["--set", s]
        key, _, value = case["set"][0].partition("=")
        if value:  # the same override through the Python API
            from dynsurf.scenarios.loader import parse_value

            with pytest.raises(ds.ScenarioError) as err:
                ds.scenario(case.get("base", "chen2016/smd-case1")).with_(
                    **{k: parse_value(v) for k, _, v in (x.partition("=")
                                                         for x in case["set"])})
            _one_line_naming(str(err.value), case)
            assert "--set" not in str(err.value)
    elif kind == "sweep":
        pytest.importorskip("pyarrow")
        from dynsurf.sweeps import SweepError, load_spec

        path = tmp_path / "sweep.toml"
        path.write_text(case["text"].replace("\\n", "\n"), encoding="utf-8")
        with pytest.raises(SweepError) as err:
            load_spec(path)
        _one_line_naming(str(err.value), case)
        argv = ["sweep", str(path), "--out", str(tmp_path / "out")]
    else:
        argv = list(case["argv"])
    code = main(argv)
    out = capsys.readouterr()
    assert code == 2, (code, out.out[-300:], out.err[-300:])
    _one_line_naming(out.err, case)
