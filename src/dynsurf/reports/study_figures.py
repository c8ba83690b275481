"""Which figures a report shows for each study, and for a single run.

P1 (``chen2016``): per case the tracking, error and input figures of the nominal runs
(:func:`dynsurf.study_plots.tracking_figure`, :func:`~dynsurf.study_plots.errors_figure`,
:func:`~dynsurf.study_plots.inputs_figure`, the paper's Figs. 3–15) and, where the case sweeps
``v_max``, IAE against ``v_max`` beside the paper's Tables 3–4
(:func:`~dynsurf.study_plots.sweep_figure`).  P2 (``liu2016``) and any other study: per run,
each subsystem's error between its prescribed bounds and its inputs
(:func:`dynsurf.plots.plot_result` on axes of our own).  Which runs are nominal, and the
figure numbers, come from :mod:`dynsurf.studies.chen2016` itself.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from dynsurf.reports.figures import REPORT_BINS, decimated, signals_figure, svg_of
from dynsurf.reports.model import Figure

#: Signals the P1 figures draw.
P1_SIGNALS = ("y", "y_d", "e", "u", "v")


def _next(uid: list[int]) -> str:
    uid[0] += 1
    return f"f{uid[0]}"


def _fig(mpl: Any, uid: list[int], title: str, file: str | None = None,
         source: str = "") -> Figure:
    caption = f"{title}. Drawn from {source}." if source else title
    return Figure(caption=caption, svg=svg_of(mpl, _next(uid), title), file=file)


def figures(study: str, runs: list[tuple[Path, dict[str, Any]]], uid: list[int]
            ) -> list[Figure]:
    """The figures of one study, from its stored runs (``(csv, json)`` pairs)."""
    if study == "chen2016":
        return chen2016_figures(runs, uid)
    return mimo_figures(study, runs, uid)


def _png_name(study: str, stem: str) -> str:
    return f"{study}/figures/{stem}.png"


def chen2016_figures(runs: list[tuple[Path, dict[str, Any]]], uid: list[int]) -> list[Figure]:
    """P1's figures: Figs. 3–15 per case and the IAE-versus-``v_max`` sweeps."""
    from dynsurf import study_plots as sp
    from dynsurf.reports.collect import _case_of, _scheme_of, read_run
    from dynsurf.studies import chen2016 as p1

    roles = {s.key: s.role for s in p1.plan()}
    by_case: dict[str, list[tuple[Path, dict[str, Any]]]] = {}
    for p, m in runs:
        by_case.setdefault(_case_of(m), []).append((p, m))
    out: list[Figure] = []
    for case in [c for c in p1.CASES if c in by_case] + [c for c in by_case
                                                         if c not in p1.CASES]:
        rs = by_case[case]
        nominal: dict[str, Any] = {}
        levels: dict[str, float] = {}
        iae: dict[str, dict[float, float]] = {}
        for p, m in rs:
            scheme, v = _scheme_of(p, case)
            iae.setdefault(scheme, {})[v] = float((m.get("metrics") or {}).get("IAE",
                                                                                  math.nan))
            if roles.get(p.stem, "nominal") == "nominal" and scheme not in nominal:
                label = scheme if case != "fj-trapezoid" else f"{scheme} (v_max {v:g})"
                nominal[label] = decimated(read_run(p, m, P1_SIGNALS), P1_SIGNALS)
                levels[label] = v
        if not nominal:
            continue
        sc0 = rs[0][1].get("scenario") or {}
        desc = (sc0.get("scenario") or {}).get("description", case)
        f_tr, f_er, f_in = p1.FIGURES.get(case, (0, 0, 0))
        cf = (lambda n: f"cf. P1 Fig. {n}: ") if f_tr else (lambda n: "")  # noqa: E731
        src = (f"the nominal runs' stored series, chen2016/runs/{case}_*{rs[0][0].suffix}, in "
               f"{REPORT_BINS} time bins that keep each bin's extremes")
        cap = f"{cf(f_tr)}{desc}"
        out.append(_fig(sp.tracking_figure(nominal, cap), uid, cap,
                        _png_name("chen2016", f"fig{f_tr:02d}_{case}_tracking"), src))
        cap = f"{cf(f_er)}tracking errors, {case}"
        out.append(_fig(sp.errors_figure(nominal, cap), uid, cap,
                        _png_name("chen2016", f"fig{f_er:02d}_{case}_errors"), src))
        robot = len((sc0.get("plant") or {}).get("x0", [0, 0])) == 4
        detail = next((k for k in nominal if k.startswith("S1" if robot else "S2")), None)
        clip = 4.0 * max(v for v in levels.values() if not math.isnan(v)) \
            if any(not math.isnan(v) for v in levels.values()) else None
        cap = f"{cf(f_in)}inputs, {case}"
        out.append(_fig(sp.inputs_figure(nominal, cap, detail=detail, detail_first=robot,
                                         u_clip=clip), uid, cap,
                        _png_name("chen2016", f"fig{f_in:02d}_{case}_inputs"), src))
        study = sc0.get("study") or {}
        sweep = [float(v) for v in study.get("v_max_sweep", [])]
        if "sweep_table" in study and len(sweep) > 1:
            paper_all = sc0.get("paper") or {}
            corrected = paper_all.get("sweep_IAE_corrected", {})
            paper = dict(corrected) | {k: v for k, v in paper_all.get("sweep_IAE", {}).items()
                                       if k not in corrected}
            ours = {s: [vals.get(v, math.nan) for v in sweep] for s, vals in iae.items()}
            num = study["sweep_table"]
            cap = (f"cf. P1 Table {num}: IAE vs v_max, {case}"
                   + (" (paper's S2 typo corrected)" if corrected else ""))
            out.append(_fig(sp.sweep_figure(sweep, ours, paper, cap), uid, cap,
                            _png_name("chen2016", f"table{num}_{case}_sweep"),
                            f"the IAE of every run of {case} (chen2016/runs/*.json) and the "
                            "paper's table"))
    return out


def _subsystems(names: list[str]) -> int:
    j = 0
    while f"e{j + 1}" in names:
        j += 1
    return j


def mimo_figures(study: str, runs: list[tuple[Path, dict[str, Any]]], uid: list[int]
                 ) -> list[Figure]:
    """Per run: each subsystem's error between its bounds, and its inputs ``v`` and ``u``."""
    from dynsurf.reports.collect import read_run

    out: list[Figure] = []
    for p, m in runs:
        res = read_run(p, m)
        status = (m.get("status") or {}).get("message", "")
        tail = "" if status in ("", "ok") else f" [{status}]"
        n = _subsystems(res.names)
        if n == 0:
            out += run_figures(p, m, uid, res=res)
            continue
        cap = f"{p.stem}: errors e_j and prescribed bounds{tail}"
        mpl = signals_figure(res, [[f"e{j}", f"lower{j}", f"upper{j}"]
                                   for j in range(1, n + 1)], cap,
                             [f"e{j}" for j in range(1, n + 1)])
        src = f"{study}/runs/{p.name}"
        out.append(_fig(mpl, uid, cap, _png_name(study, f"{p.stem}_errors"), src))
        cap = f"{p.stem}: controller outputs v_j and hysteresis outputs u_j{tail}"
        mpl = signals_figure(res, [[f"v{j}", f"u{j}"] for j in range(1, n + 1)], cap,
                             [f"subsystem {j}" for j in range(1, n + 1)])
        out.append(_fig(mpl, uid, cap, _png_name(study, f"{p.stem}_inputs"), src))
    return out


def run_figures(csv_path: Path, meta: dict[str, Any], uid: list[int], res: Any = None
                ) -> list[Figure]:
    """The figure ``dynsurf run`` draws (:meth:`~dynsurf.results.Result.plot_names`)."""
    from dynsurf.reports.collect import read_run

    if res is None:
        res = read_run(csv_path, meta)
    names = res.plot_names()
    cap = f"{csv_path.stem}: " + ", ".join(names)
    mpl = signals_figure(res, [[n] for n in names], cap)
    png = csv_path.with_suffix(".png")
    return [_fig(mpl, uid, cap, png.name if png.is_file() else None, csv_path.name)]
