"""Pinned regressions of what the docs report: the P1 and P2 studies against stored outputs.

The stored data under ``tests/data/pinned/`` was produced by ``python tests/pin_studies.py
--write`` (see the header of each file: command, dynsurf version, source hash, date).  P1: the
"ours" IAE, ISDE, IAV, ISDV of every run of Tables 1–4 and the flexible-joint runs, each run's
status, and the verdict of every claim of ``claims.json``.  P2: the study table (status, first
violation time, min margins and their time, end time per variant and subsystem).  Metrics and
times compare to 1e-9 relative, verdicts, statuses and ``null`` entries exactly.  After an
intended change of the numbers, rerun the script with ``--write`` and review its diff.

Both studies together take about 5 s with a warm numba cache (about 30 s cold; P1 with 2
workers), so this stays in the default suite.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

_spec = importlib.util.spec_from_file_location(
    "pin_studies", Path(__file__).resolve().parent / "pin_studies.py")
pin = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(pin)


@pytest.mark.parametrize("study", ["chen2016", "liu2016"])
def test_study_matches_pinned_outputs(study):
    stored = pin.load(study)
    assert stored is not None, f"no pinned data: run python tests/pin_studies.py --write {study}"
    assert stored["header"]["rel_tol"] == pin.REL_TOL
    new = pin.COMPUTE[study]()
    lines = pin.diff({k: v for k, v in stored.items() if k != "header"}, new)
    assert not lines, (f"{study} differs from tests/data/pinned/{study}.json "
                       f"(source hash then {stored['header']['source_hash']}):\n"
                       + "\n".join(lines))


def test_diff_reports_tolerance_and_exact_fields():
    a = {"runs": {"r": {"IAE": 1.0, "status": "ok"}}, "claims": {"c": "holds"}}
    assert pin.diff(a, {"runs": {"r": {"IAE": 1.0 + 1e-12, "status": "ok"}},
                        "claims": {"c": "holds"}}) == []
    lines = pin.diff(a, {"runs": {"r": {"IAE": 1.0 + 1e-8, "status": "diverged"}},
                         "claims": {"c": "tie"}, "extra": 1})
    assert len(lines) == 4
    assert pin.diff({"t": None}, {"t": 0.5}) != []
