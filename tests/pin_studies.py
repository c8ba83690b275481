"""Recompute the pinned study outputs, print a diff against ``tests/data/pinned/``.

Usage: ``python tests/pin_studies.py [--write]`` (``--write`` rewrites the stored files).

What is pinned (no wall times, no paths):

* ``chen2016.json``: P1's "ours" metrics (IAE, ISDE, IAV, ISDV) of every run of the study
  (Tables 1–4 and the flexible-joint runs: case, scheme, v_max), the run's status, and the
  verdict (``outcome``) of every claim of ``claims.json``;
* ``liu2016.json``: P2's study table: per variant and subsystem the status, the first
  violation time, the min margins (absolute, relative) and their time, and the end time; and
  the verdict (``outcome``) of every claim of ``claims.json``.

Metrics compare to 1e-9 relative; verdicts, statuses and ``None`` entries exactly.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import sys
from pathlib import Path
from typing import Any

DATA = Path(__file__).resolve().parent / "data" / "pinned"
REL_TOL = 1e-9
COMMAND = "python tests/pin_studies.py --write"
P1_METRICS = ("IAE", "ISDE", "IAV", "ISDV")
P2_FIELDS = ("status", "t_first_violation", "min_margin", "min_rel_margin", "t_min_margin",
             "t_end")


def _num(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return repr(v)  # JSON has no nan/inf: stored as "nan", "inf"
    return v


def compute_chen2016(workers: int = 2) -> dict[str, Any]:
    """P1: metrics of every planned run and the claims' verdicts."""
    from dynsurf.studies import chen2016 as c

    outs = c.Outcomes(c.run_all(c.plan(), quick=False, runs_dir=None, workers=workers))
    runs = {}
    for row in c.rows_of(outs):
        key = f"{row['case']}|{row['scheme']}|v_max={row['v_max']!r}"
        runs[key] = {**{k: _num(float(row[k])) for k in P1_METRICS}, "status": row["status"]}
    verdicts = {cl["id"]: cl["outcome"] for cl in c.check_claims(outs)}
    return {"runs": runs, "claims": verdicts}


def compute_liu2016() -> dict[str, Any]:
    """P2: the study table (per variant and subsystem) and the claims' verdicts."""
    from dynsurf.engine.simulate import simulate
    from dynsurf.studies import liu2016 as m

    plan = m.run_scenarios(False)
    m.warm_up(plan[0][1])
    table = {}
    rows = []
    for scheme, sc in plan:
        res = simulate(sc, on_failure="ignore")
        for row in m.subsystem_rows(scheme, sc, res):
            table[f"{scheme}|{row['subsystem']}"] = {k: _num(row[k]) for k in P2_FIELDS}
            rows.append(row)
    verdicts = {cl["id"]: cl["outcome"] for cl in m.check_claims(rows, plan[0][1])}
    return {"table": table, "claims": verdicts}


def header(what: str) -> dict[str, Any]:
    import dynsurf
    from dynsurf._numba_cache import source_hash

    return {"note": f"Pinned {what} outputs, produced by `{COMMAND}` (functions "
                    "compute_chen2016 / compute_liu2016 of tests/pin_studies.py); checked by "
                    "tests/test_pinned_studies.py. Metrics and times: relative tolerance "
                    f"{REL_TOL:g}; verdicts, statuses and nulls: exact.",
            "command": COMMAND, "dynsurf_version": dynsurf.__version__,
            "source_hash": source_hash(), "date": datetime.date.today().isoformat(),
            "rel_tol": REL_TOL}


def same(a: Any, b: Any, rel: float = REL_TOL) -> bool:
    """Whether a stored and a recomputed entry agree (floats to ``rel``, the rest exactly)."""
    if isinstance(a, bool) or isinstance(b, bool) or not isinstance(a, (int, float)) \
            or not isinstance(b, (int, float)):
        return a == b
    return math.isclose(a, b, rel_tol=rel, abs_tol=0.0)


def diff(stored: Any, new: Any, path: str = "") -> list[str]:
    """Differences between nested dicts, one line each."""
    if isinstance(stored, dict) and isinstance(new, dict):
        out = []
        for k in sorted(set(stored) | set(new)):
            p = f"{path}/{k}"
            if k not in stored:
                out.append(f"+ {p}: {new[k]!r}")
            elif k not in new:
                out.append(f"- {p}: {stored[k]!r}")
            else:
                out += diff(stored[k], new[k], p)
        return out
    if same(stored, new):
        return []
    extra = ""
    if isinstance(stored, (int, float)) and isinstance(new, (int, float)) and stored:
        extra = f" (rel {abs(new - stored) / abs(stored):.3g})"
    return [f"~ {path}: {stored!r} -> {new!r}{extra}"]


COMPUTE = {"chen2016": compute_chen2016, "liu2016": compute_liu2016}


def load(name: str) -> dict[str, Any] | None:
    f = DATA / f"{name}.json"
    return json.loads(f.read_text()) if f.exists() else None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="rewrite the stored data")
    ap.add_argument("studies", nargs="*", help=f"any of {', '.join(COMPUTE)} (default: all)")
    args = ap.parse_args(argv)
    bad = [s for s in args.studies if s not in COMPUTE]
    if bad:
        ap.error(f"unknown study {bad[0]!r}")
    args.studies = args.studies or list(COMPUTE)
    n_diff = 0
    for name in args.studies:
        new = COMPUTE[name]()
        old = load(name)
        lines = (["(no stored data)"] if old is None
                 else diff({k: v for k, v in old.items() if k != "header"}, new))
        n_diff += len(lines)
        print(f"== {name}: {len(lines)} difference(s)")
        for line in lines:
            print("  " + line)
        if args.write:
            DATA.mkdir(parents=True, exist_ok=True)
            doc = {"header": header(name), **new}
            (DATA / f"{name}.json").write_text(json.dumps(doc, indent=1, sort_keys=False) + "\n")
            print(f"   written {DATA / (name + '.json')}")
    return 1 if n_diff and not args.write else 0


if __name__ == "__main__":
    sys.exit(main())
