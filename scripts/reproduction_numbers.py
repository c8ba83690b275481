"""Compute the reproduction figures docs/reproduction.md cites beyond the pinned tables.

Usage (from the repository root)::

    python scripts/reproduction_numbers.py   # a few minutes; writes docs/data/reproduction.json
    python scripts/reproduction_numbers.py p2_table   # one section (merged into the file)
    python scripts/docs_numbers.py           # then refresh the marked figures

What it stores (every run through the studies' own functions, ``dynsurf.studies``):

* ``p1_grid``: P1 case 1 IAE by λ ∈ {1, 5, 10}, ϖ ∈ {0.01, 1, 10, 100, 1000}, v_max ∈ {14, 10}
  for S1, S2 and S3 (the sensitivity table of claim 4), and how far S2 is from S1 over the grid;
* ``p1_max_abs_u``: max|u| (the practical control before the actuator, every step) of every
  run of the P1 study (``studies.chen2016.plan``);
* ``p1_dt_halving``: the relative change of IAE of every study run when its dt is halved, per
  case the largest and the largest among the others;
* ``p2_printed_dt``: the min margin of the printed law's e3 (every step) and its stop time
  at dt = 5e-5, 1e-4, 2e-4;
* ``p2_table``: every row of the P2 study table as ``dynsurf reproduce liu2016`` computes it
  (``studies.liu2016.subsystem_rows``: status, first violation, min margins and their time,
  max|v|, max|u|, max|v| after 1 s, RMS e over the last 5 s, guard steps);
* ``p2_dt_check``: the same table at dt = 5e-5 against the study's dt: whether the statuses
  agree, the largest difference of the first-violation, stop and min-margin times, and of
  the min margins (relative; without the printed law's e3, which is not converged);
* ``p2_extra``: max|e_j| after 2 s of the corrected law, and the number of excursions of e3
  out of its bound and the time outside of the corrected law without PPC (every step).

The file has a header (command, dynsurf version, source hash, date) like the pinned data.
"""

from __future__ import annotations

import datetime
import json
import math
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "data" / "reproduction.json"
COMMAND = "python scripts/reproduction_numbers.py"
LAMBDAS = (1.0, 5.0, 10.0)
VARPIS = (0.01, 1.0, 10.0, 100.0, 1000.0)
LEVELS = (14.0, 10.0)


def _g(v: float) -> str:
    return f"{v:g}"


def _iae(res: Any) -> float:
    return float(res.metrics()["IAE"])


def p1_grid() -> dict[str, Any]:
    """IAE of S1, S2, S3 over the λ × ϖ × v_max grid of claim 4 (case 1)."""
    from dynsurf.engine.batch import simulate_batch
    from dynsurf.studies import chen2016 as c

    base = c.case_scenario("smd-case1")
    keys, overs = [], []
    for s in ("S1", "S2", "S3"):
        for lam in LAMBDAS:
            for w in VARPIS:
                for v in LEVELS:
                    keys.append((s, lam, w, v))
                    overs.append({**c.VARIANTS[s], "controller.lambda": lam,
                                  "controller.varpi": w, "actuator.v_max": v})
    iae = simulate_batch(base, overs, record=False).metric("IAE")
    grid: dict[str, Any] = {}
    for (s, lam, w, v), val in zip(keys, iae, strict=True):
        grid.setdefault(s, {}).setdefault(_g(lam), {}).setdefault(_g(w), {})[_g(v)] = float(val)
    rel = []
    four = 0
    for lam in LAMBDAS:
        for w in VARPIS:
            for v in LEVELS:
                a = grid["S1"][_g(lam)][_g(w)][_g(v)]
                b = grid["S2"][_g(lam)][_g(w)][_g(v)]
                rel.append((abs(b - a) / abs(a), lam, w, v))
                four += f"{a:.4g}" == f"{b:.4g}"
    worst = max(rel)
    return {"grid": grid, "cells": len(rel), "cells_s2_equals_s1_4_digits": four,
            "max_rel_s2_s1": worst[0],
            "max_rel_s2_s1_at": {"lambda": worst[1], "varpi": worst[2], "v_max": worst[3]}}


def _run_key(spec: Any) -> str:
    return f"{spec.case}|{spec.scheme}|v_max={_g(spec.v_max)}"


def p1_runs() -> tuple[dict[str, Any], dict[str, Any]]:
    """max|u| of every study run, and the IAE change when dt is halved."""
    from dynsurf.engine.simulate import simulate
    from dynsurf.studies import chen2016 as c

    max_u: dict[str, Any] = {}
    halving: dict[str, Any] = {}
    per_case: dict[str, list[tuple[float, str]]] = {}
    for spec in c.plan():
        sc = c.run_scenario(spec)
        res = simulate(sc, on_failure="ignore")
        key = _run_key(spec)
        max_u[key] = float(c.quantities(sc, res)["max_abs_u"])
        half = simulate(sc.with_(**{"simulation.dt": sc.simulation.dt / 2}),
                        record=False, on_failure="ignore")
        a, b = _iae(res), _iae(half)
        ch = abs(b - a) / abs(a) if a else math.inf
        halving[key] = {"dt": sc.simulation.dt, "IAE": a, "IAE_half_dt": b, "rel_change": ch}
        per_case.setdefault(spec.case, []).append((ch, key))
    cases = {}
    for case, lst in per_case.items():
        lst.sort(reverse=True)
        cases[case] = {"max": lst[0][0], "max_run": lst[0][1],
                       "max_others": lst[1][0] if len(lst) > 1 else None,
                       "max_others_run": lst[1][1] if len(lst) > 1 else None,
                       "runs": len(lst)}
    by_case: dict[str, Any] = {}
    for key, v in max_u.items():
        case = key.split("|")[0]
        d = by_case.setdefault(case, {"min": math.inf, "max": -math.inf})
        if v < d["min"]:
            d["min"], d["min_run"] = v, key
        if v > d["max"]:
            d["max"], d["max_run"] = v, key
    return {"runs": max_u, "by_case": by_case}, {"runs": halving, "by_case": cases}


def p2_printed_dt() -> dict[str, Any]:
    """Min margin of the printed law's e3 (every step) and its stop at dt = 5e-5, 1e-4, 2e-4."""
    from dynsurf.engine.simulate import simulate
    from dynsurf.studies import liu2016 as m

    sc = dict(m.run_scenarios(False))["liu2016"]
    out: dict[str, Any] = {}
    for dt in (5e-5, 1e-4, 2e-4):
        s = sc.with_(**{"simulation.dt": dt})
        res = simulate(s, on_failure="ignore")
        row = {r["subsystem"]: r for r in m.subsystem_rows("liu2016", s, res)}[3]
        out[_g(dt)] = {"min_margin3": row["min_margin"], "min_rel_margin3": row["min_rel_margin"],
                       "t_end": row["t_end"], "status": row["status"]}
    return out


def p2_table() -> dict[str, Any]:
    """Every row of the P2 study table (``studies.liu2016.subsystem_rows``), as the study runs."""
    from dynsurf.engine.simulate import simulate
    from dynsurf.studies import liu2016 as m

    plan = m.run_scenarios(False)
    m.warm_up(plan[0][1])
    out: dict[str, Any] = {}
    for scheme, sc in plan:
        res = simulate(sc, on_failure="ignore")
        for row in m.subsystem_rows(scheme, sc, res):
            out[f"{scheme}|{row['subsystem']}"] = {
                k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in row.items() if k not in ("wall_time_s", "status_message")}
    return out


def p2_dt_check(ref_dt: float = 5e-5) -> dict[str, Any]:
    """The P2 table at ``ref_dt`` against the study's dt: largest differences (every step)."""
    from dynsurf.engine.simulate import simulate
    from dynsurf.studies import liu2016 as m

    plan = m.run_scenarios(False)
    times, margins, status_same = [], [], True
    for scheme, sc in plan:
        rows = {}
        for dt in (sc.simulation.dt, ref_dt):
            s = sc.with_(**{"simulation.dt": dt})
            rows[dt] = m.subsystem_rows(scheme, s, simulate(s, on_failure="ignore"))
        for a, b in zip(rows[sc.simulation.dt], rows[ref_dt], strict=True):
            key = f"{scheme}|{a['subsystem']}"
            status_same &= a["status"] == b["status"]
            for f in ("t_first_violation", "t_end", "t_min_margin"):
                if (a[f] is None) != (b[f] is None):
                    status_same = False
                elif a[f] is not None:
                    times.append((abs(a[f] - b[f]), key, f))
            if key != "liu2016|3":  # the printed law's e3 at its blow-up: not converged
                margins.append((abs(a["min_margin"] - b["min_margin"]) / abs(b["min_margin"]),
                                key))
    t, m_ = max(times), max(margins)
    return {"ref_dt": ref_dt, "statuses_agree": status_same, "max_time_diff_s": t[0],
            "max_time_diff_at": f"{t[1]} {t[2]}", "max_rel_margin_diff": m_[0],
            "max_rel_margin_diff_at": m_[1]}


def p2_extra() -> dict[str, Any]:
    """Figures of the P2 prose: |e_j| after 2 s (corrected), e3's excursions without PPC."""
    import numpy as np

    from dynsurf.engine.simulate import simulate
    from dynsurf.studies import liu2016 as m

    plan = dict(m.run_scenarios(False))
    res = simulate(plan["liu2016-corrected"], on_failure="ignore")
    late = res.t >= 2.0
    out: dict[str, Any] = {"corrected_max_abs_e_after_2s": [
        float(np.max(np.abs(res[f"e{j}"][late]))) for j in (1, 2, 3)]}
    res = simulate(plan["liu2016-corrected-noppc"], on_failure="ignore")
    outside = res["margin3"] < 0.0  # every step is recorded (record_every = 1)
    starts = int(np.count_nonzero(outside[1:] & ~outside[:-1]) + int(outside[0]))
    dt = float(res.t[1] - res.t[0])
    out["corrected_noppc_e3_excursions"] = starts
    out["corrected_noppc_e3_time_outside_s"] = float(np.count_nonzero(outside)) * dt
    return out


def header() -> dict[str, Any]:
    import dynsurf
    from dynsurf._numba_cache import source_hash

    return {"note": "Reproduction figures cited in docs/reproduction.md, produced by "
                    f"`{COMMAND}` through the functions of dynsurf.studies; the docs' marked "
                    "figures are filled from it by `python scripts/docs_numbers.py`.",
            "command": COMMAND, "dynsurf_version": dynsurf.__version__,
            "source_hash": source_hash(), "date": datetime.date.today().isoformat()}


SECTIONS = ("p1_grid", "p1_runs", "p2_printed_dt", "p2_table",
            "p2_dt_check", "p2_extra")


def main(argv: list[str] | None = None) -> int:
    names = list(sys.argv[1:] if argv is None else argv) or list(SECTIONS)
    bad = [x for x in names if x not in SECTIONS]
    if bad:
        print(f"unknown section {bad[0]!r}; sections: {', '.join(SECTIONS)}")
        return 2
    data: dict[str, Any] = json.loads(OUT.read_text(encoding="utf-8")) if OUT.is_file() else {}
    data["header"] = header()
    if "p1_grid" in names:
        data["p1_grid"] = p1_grid()
    if "p1_runs" in names:
        data["p1_max_abs_u"], data["p1_dt_halving"] = p1_runs()
    if "p2_printed_dt" in names:
        data["p2_printed_dt"] = p2_printed_dt()
    if "p2_table" in names:
        data["p2_table"] = p2_table()
    if "p2_extra" in names:
        data["p2_extra"] = p2_extra()
    if "p2_dt_check" in names:
        data["p2_dt_check"] = p2_dt_check()
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(data, indent=1, allow_nan=False) + "\n", encoding="utf-8")
    print(f"wrote {OUT.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
