"""Reproduction of P2 (Liu, Wang, Zhang 2016): the three-subsystem study of eq. 60 (spec §3.6).

Four runs of the shipped scenario ``liu2016/mimo3`` (its ``[study].runs`` table):

* ``liu2016`` — the printed law (eqs. 15–45, 61) with the resolutions of spec §3.7;
* ``liu2016-corrected`` — the corrected final step of spec §3.9 (our correction);
* ``liu2016-noppc`` and ``liu2016-corrected-noppc`` — each with the prescribed-performance
  transformation switched off (spec §3.6 baseline: ``z_{j,1} := e_j``, ``r_j := 1``,
  ``h_j := ẏ_jd``).  The bounds are still evaluated, for the table and the figures.

A run with PPC on stops at the first bound violation (status BOUND_VIOLATION, never clipped);
every run keeps all it computed up to its stop.

Outputs under ``out/liu2016/``: ``table.txt`` (what :attr:`StudyOutput.text` holds: the table
and the claims), ``claims.json`` (the claims of spec §3.8–3.9 checked numerically, see
:func:`check_claims`),
``figures/*.png`` (in the style of P2 Figs. 2–11: outputs against references, each ``e_j``
between its two bounds, ``v_j`` and ``u_j``, and errors with against without PPC) and
``runs/<scheme>.csv|json`` (time series of the main signals, thinned to at most
:data:`MAX_STORED` samples, and the run's scenario, settings and status).  The margins, first
violation times and guard counts are tracked by the compiled loop at every step and every
step is recorded (``record_every = 1``, so a minimum reached in the last steps before a stop
is in the table), and the maxima and the windowed RMS come from its online accumulators, so
thinning the stored series changes none of the table's numbers.

Examples
--------
>>> from pathlib import Path
>>> from dynsurf.studies import liu2016
>>> out = liu2016.reproduce(Path("out"))          # doctest: +SKIP
>>> print(out.text)                                # doctest: +SKIP
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from dynsurf import metrics as M
from dynsurf.core.atomic import write_text, write_with
from dynsurf.core.layout import ACC_MAX, BOUND_VIOLATION
from dynsurf.engine.simulate import simulate
from dynsurf.results.result import Result, json_text
from dynsurf.scenarios.loader import load
from dynsurf.scenarios.schema import Scenario
from dynsurf.studies.common import (
    Progress,
    StudyOutput,
    default_workers,
    draw_figures,
    figure_task,
    fit_width,
)

STUDY = "liu2016"
SCENARIO = "liu2016/mimo3"
#: Samples kept per stored time series.
MAX_STORED = 7501
#: Quick mode (tests only): horizon and step.
QUICK_T_FINAL = 0.5
QUICK_DT = 2e-4
#: Columns of the stored time series, per subsystem.
SERIES = ("y", "y_d", "e", "lower", "upper", "margin", "v", "u", "rho_hat", "guard",
          "sigma{j}_2", "eta{j}_2")


def planned_runs(quick: bool = False) -> int:
    """Number of runs :func:`reproduce` makes."""
    return len(load(SCENARIO).study["runs"])


def run_scenarios(quick: bool = False) -> list[tuple[str, Scenario]]:
    """``(scheme, scenario)`` of every run, from the scenario's ``[study].runs`` table."""
    base = load(SCENARIO)
    out = []
    for run in base.study["runs"]:
        # every step recorded: the table's minima (margins) are read from the loop's running
        # minima at the last recorded sample, so with a stride the steps between the last
        # sample and a stop would be missed (issue 15: 0.0099 at record_every = 5 against
        # 0.0040 over every step for the printed law's e3)
        over: dict[str, Any] = {"controller.variant": run["variant"],
                                "controller.ppc": bool(run["ppc"]),
                                "simulation.record_every": 1}
        if quick:
            over.update({"simulation.t_final": QUICK_T_FINAL, "simulation.dt": QUICK_DT})
        sc = base.with_(**over)
        if sc.controller.scheme != run["scheme"]:
            raise ValueError(f"study.runs: scheme {run['scheme']!r} does not match its "
                             f"overrides (they give {sc.controller.scheme!r})")
        out.append((run["scheme"], sc))
    return out


def _n_subsystems(res: Result) -> int:
    return sum(1 for n in res.names if n.startswith("t_first_violation"))


def subsystem_rows(scheme: str, sc: Scenario, res: Result) -> list[dict[str, Any]]:
    """One ``metrics.csv`` row per subsystem (columns of ``studies.common.P2_COLUMNS``)."""
    rows = []
    st = res.status
    t_end = float(res.t[-1]) if st.ok else float(st.time)
    dur = float(res.t[-1] - res.t[0]) if res.t.size > 1 else math.nan
    for j in range(1, _n_subsystems(res) + 1):
        min_m = float(res[f"min_margin{j}"][-1])
        t_min = float(res[f"t_min_margin{j}"][-1])
        min_rel = float(res[f"min_rel_margin{j}"][-1])
        tv = float(res[f"t_first_violation{j}"][-1])
        t_viol: float | None = tv if tv >= 0.0 else None
        if st.code == BOUND_VIOLATION and int(st.where.split()[1].rstrip(":")) == j:
            # the stop happened inside a step, after the last recorded sample
            rho_stop = float(np.interp(st.time, res.t, res[f"rho{j}"]))
            if st.value < min_m:
                min_m, t_min = st.value, st.time
            min_rel = min(min_rel, st.value / rho_stop)
            t_viol = st.time if t_viol is None else t_viol
        acc_e = res.acc.get(f"e{j}")
        rms5 = (M.from_acc(acc_e, dur)["rms_window"] if acc_e is not None and dur > 0
                else math.nan)
        late = res.t >= 1.0
        rows.append({
            "study": STUDY, "case": sc.scenario.case, "scheme": scheme,
            "horizon": sc.simulation.t_final, "dt": sc.simulation.dt, "subsystem": j,
            "min_margin": min_m, "min_rel_margin": min_rel, "t_min_margin": t_min,
            "t_first_violation": t_viol, "t_end": t_end,
            "max_abs_v": float(res.acc[f"v{j}"][ACC_MAX]),
            "max_abs_u": float(res.acc[f"u{j}"][ACC_MAX]),
            "rms_e_last5": rms5, "guard_steps": int(res[f"guard{j}"][-1]),
            "guard_time_s": int(res[f"guard{j}"][-1]) * sc.simulation.dt,
            "status": st.name, "status_message": st.message,
            "max_abs_v_after_1s": float(np.max(np.abs(res[f"v{j}"][late]))) if late.any()
            else math.nan,
            "wall_time_s": float(res.settings.get("wall_time_s", math.nan)),
        })
    return rows


def _f(v: Any, w: int = 9, fmt: str = ".4g") -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "—".rjust(w)
    return f"{v:{fmt}}".rjust(w)


def table_text(rows: list[dict[str, Any]]) -> str:
    """The per-run, per-subsystem table as terminal text."""
    head = (f"{'j':>3}{'min margin':>11}{'rel.':>8}{'at t':>8}{'1st viol.':>10}"
            f"{'t_end':>8}{'max|v|':>9}{'max|u|':>9}{'|v| t>=1':>9}{'RMS e':>9}{'guard':>7}"
            f"{'wall s':>8}")
    lines = ["P2 (Liu, Wang, Zhang 2016), three-subsystem study of eq. 60 (spec §3.6, §3.9):",
             "envelope margin = distance of e_j to the nearer bound (negative: outside); "
             "RMS e over [10, 15] s; guard = steps with η² < ε_η", head, "-" * len(head)]
    last = None
    for r in rows:
        if last is not None and r["scheme"] != last:
            lines.append("")
        if r["scheme"] != last:
            lines.append(f"  {r['scheme']}: {r['status_message']}")
        last = r["scheme"]
        lines.append(f"{r['subsystem']:>3}{_f(r['min_margin'], 11)}"
                     f"{_f(r['min_rel_margin'], 8, '.3f')}{_f(r['t_min_margin'], 8, '.4f')}"
                     f"{_f(r['t_first_violation'], 10, '.4f')}{_f(r['t_end'], 8, '.4f')}"
                     f"{_f(r['max_abs_v'])}{_f(r['max_abs_u'])}{_f(r['max_abs_v_after_1s'])}"
                     f"{_f(r['rms_e_last5'])}{r['guard_steps']:>7d}"
                     f"{_f(r['wall_time_s'], 8, '.3f')}")
    return fit_width("\n".join(lines))


def thin(res: Result, max_samples: int = MAX_STORED) -> Result:
    """Every k-th sample (and the last) so that at most ``max_samples`` remain."""
    n = res.t.size
    if n <= max_samples:
        return res
    k = math.ceil((n - 1) / (max_samples - 1))
    idx = np.unique(np.r_[np.arange(0, n, k), n - 1])
    return Result(t=res.t[idx], data=res.data[idx], names=res.names, scenario=res.scenario,
                  settings=res.settings, status=res.status, acc=res.acc)


def save_run(scheme: str, res: Result, runs_dir: Path) -> list[Path]:
    """``<scheme>.csv`` (main signals, thinned) and ``<scheme>.json`` (scenario, status)."""
    runs_dir.mkdir(parents=True, exist_ok=True)
    small = thin(res)
    cols = ["t"]
    data = [small.t]
    for j in range(1, _n_subsystems(res) + 1):
        for s in SERIES:
            name = s.format(j=j) if "{j}" in s else f"{s}{j}"
            cols.append(name)
            data.append(small[name])
    table = np.column_stack(data)
    csv = write_with(runs_dir / f"{scheme}.csv", lambda fh: np.savetxt(
        fh, table, delimiter=",", header=",".join(cols), comments="", fmt="%.9g"))
    js = write_text(runs_dir / f"{scheme}.json", json_text(res.meta()))
    return [csv, js]


# ----------------------------------------------------------------------------- figures
def _title(scheme: str, res: Result) -> str:
    tail = "" if res.ok else f"  [{res.status.message}]"
    return f"{scheme}{tail}"


def figures(runs: dict[str, Result], fig_dir: Path, fmt: str = "png", workers: int = 1
            ) -> list[Path]:
    """Figures in the style of P2 Figs. 2–11 for every run, plus PPC on/off comparisons.

    Drawn by :mod:`dynsurf.study_plots` (each line decimated, each time bin keeping its
    extremes) from the full-resolution runs; ``fmt`` is ``"png"``, ``"svg"`` or ``"pdf"``.
    ``workers`` processes draw them, each law (with and without PPC) in one
    (:func:`~dynsurf.studies.common.draw_figures`: the same files either way).
    """
    from dynsurf import study_plots as sp

    tasks: list[Callable[[], Path]] = []
    keys: list[str] = []

    def task(law: str, draw: Callable[[], Any], name: str) -> None:
        tasks.append(figure_task(draw, fig_dir / name, fmt))
        keys.append(law)

    def run_figures(scheme: str, res: Result) -> None:
        title = _title(scheme, res)
        law = scheme.removesuffix("-noppc")
        figs = "5-7" if "noppc" not in scheme else "9-11"
        task(law, lambda: sp.mimo_outputs_figure(
            res, f"cf. P2 Figs. 2-4, outputs and references: {title}"), f"{scheme}_outputs.png")
        task(law, lambda: sp.mimo_errors_figure(
            res, f"cf. P2 Figs. {figs}, errors and prescribed bounds: {title}"),
            f"{scheme}_errors.png")
        task(law, lambda: sp.mimo_inputs_figure(res, f"cf. P2 Fig. 8, control inputs: {title}"),
             f"{scheme}_inputs.png")

    for scheme, res in runs.items():
        run_figures(scheme, res)
    for base in ("liu2016", "liu2016-corrected"):
        on, off = runs.get(base), runs.get(f"{base}-noppc")
        if on is not None and off is not None:
            task(base, lambda on=on, off=off, base=base: sp.ppc_comparison_figure(
                on, off, f"cf. P2 Figs. 9-11, errors with and without PPC: {base}"),
                f"{base}_ppc_vs_noppc.png")
    return draw_figures(tasks, keys, workers)


# ----------------------------------------------------------------------------- claims
#: The paper's scheme as printed, and our corrected final step (spec §3.9), each with PPC on;
#: ``<scheme>-noppc`` is the same law with PPC off (spec §3.6 baseline).
PRINTED = "liu2016"
CORRECTED = "liu2016-corrected"
#: "Converge to a small neighbourhood": RMS e_j over [10, 15] s at most this fraction of the
#: prescribed steady-state bound ς_∞j.  ς_∞ is the neighbourhood the paper prescribes itself;
#: half of it asks the error to sit well inside it, not merely to stay below it (which the
#: inside-bounds claim already checks).
SMALL_ERROR_FRAC = 0.5
#: Fig. 8's range of v_j, read from its axis ticks (spec §3.8: "about ±5").
FIG8_V_SPAN = 5.0
#: Reading tolerance on :data:`FIG8_V_SPAN`: values read off axis ticks are approximate, so
#: |v_j| up to 20 % beyond the span still counts as inside Fig. 8's range.
FIG8_READ_TOL = 0.2


def _by_scheme(rows: list[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    out: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        out.setdefault(r["scheme"], []).append(r)
    return {k: sorted(v, key=lambda r: r["subsystem"]) for k, v in out.items()}


def _nan(v: Any) -> bool:
    return v is None or (isinstance(v, float) and math.isnan(v))


def _completed(rs: list[dict[str, Any]]) -> bool:
    """The run reached its horizon (status ok): no bound violation, no divergence, no stop."""
    return all(r["status"] == "ok" for r in rs)


def _inside_bounds(rs: list[dict[str, Any]]) -> tuple[str, dict[str, Any]]:
    if not rs:
        return "n/a", {}
    vals: dict[str, Any] = {f"min margin e{r['subsystem']}": r["min_margin"] for r in rs}
    vals |= {f"1st violation e{r['subsystem']}": r["t_first_violation"] for r in rs}
    vals["end"] = rs[0]["t_end"]
    ok = _completed(rs) and all(r["t_first_violation"] is None and r["min_margin"] > 0.0
                                for r in rs)
    return ("holds" if ok else "fails"), vals


def _small_error(rs: list[dict[str, Any]], rho_inf: list[float]) -> tuple[str, dict[str, Any]]:
    if not rs:
        return "n/a", {}
    vals: dict[str, Any] = {f"RMS e{r['subsystem']}": r["rms_e_last5"] for r in rs}
    vals |= {f"{SMALL_ERROR_FRAC:g}·ς_∞{j}": SMALL_ERROR_FRAC * x
             for j, x in enumerate(rho_inf, start=1)}
    if not _completed(rs):
        return "fails", vals | {"end": rs[0]["t_end"]}  # stopped before the window
    if any(_nan(r["rms_e_last5"]) for r in rs):
        return "n/a", vals  # horizon shorter than the window (quick mode)
    ok = all(r["rms_e_last5"] <= SMALL_ERROR_FRAC * rho_inf[r["subsystem"] - 1] for r in rs)
    return ("holds" if ok else "fails"), vals


def _bounded(rs: list[dict[str, Any]]) -> tuple[str, dict[str, Any]]:
    if not rs:
        return "n/a", {}
    vals: dict[str, Any] = {f"max|v{r['subsystem']}|": r["max_abs_v"] for r in rs}
    vals |= {f"max|u{r['subsystem']}|": r["max_abs_u"] for r in rs}
    vals["status"] = rs[0]["status"]
    ok = _completed(rs) and all(math.isfinite(r["max_abs_v"]) and math.isfinite(r["max_abs_u"])
                                for r in rs)
    return ("holds" if ok else "fails"), vals


def _fig8_range(rs: list[dict[str, Any]]) -> tuple[str, dict[str, Any]]:
    if not rs:
        return "n/a", {}
    vals: dict[str, Any] = {f"max|v{r['subsystem']}|, t >= 1 s": r["max_abs_v_after_1s"]
                            for r in rs}
    if not _completed(rs):
        return "fails", vals | {"end": rs[0]["t_end"]}
    if any(_nan(r["max_abs_v_after_1s"]) for r in rs):
        return "n/a", vals
    lim = FIG8_V_SPAN * (1.0 + FIG8_READ_TOL)
    ok = all(r["max_abs_v_after_1s"] <= lim for r in rs)
    return ("holds" if ok else "fails"), vals


def _beats_baseline(on: list[dict[str, Any]], off: list[dict[str, Any]]
                    ) -> tuple[str, dict[str, Any]]:
    if not on or not off:
        return "n/a", {}
    inside, _ = _inside_bounds(on)
    vals: dict[str, Any] = {f"no PPC: 1st violation e{r['subsystem']}": r["t_first_violation"]
                            for r in off}
    vals["PPC on: inside bounds"] = inside
    crossed = any(r["t_first_violation"] is not None for r in off)
    return ("holds" if inside == "holds" and crossed else "fails"), vals


def check_claims(rows: list[dict[str, Any]], sc: Scenario | None = None
                 ) -> list[dict[str, Any]]:
    """The claims of P2 (spec §3.8), operationalised and checked on the study's four runs.

    Parameters
    ----------
    rows : list of dict
        The study's table, :func:`subsystem_rows` of every run (keyed by ``scheme``).
    sc : Scenario, optional
        The study's scenario, for the prescribed bounds ς_∞j (default ``liu2016/mimo3``).

    Returns
    -------
    list of dict
        One record per claim, as :func:`dynsurf.studies.chen2016.check_claims` writes them:
        ``id``, ``case``, ``claim``, ``test``, ``values``, ``outcome`` (``holds``, ``fails``
        or ``n/a``: not computable, e.g. in quick mode, whose horizon ends before the
        [10, 15] s window), ``holds`` and ``note``.

    Notes
    -----
    The printed law stops within the first second (spec §3.9), so the performance claims are
    checked on our corrected final step (:data:`CORRECTED`), each note saying what the same
    test gives for the printed law (:data:`PRINTED`); the last claim, that the printed law
    achieves them, is checked on its own.
    """
    from dynsurf.studies.chen2016 import _all_of, _claim  # one claim record for the report

    sc = load(SCENARIO) if sc is None else sc
    rho_inf = [float(s.ppc.rho_inf) for s in sc.controller.subsystems]
    by = _by_scheme(rows)
    case = sc.scenario.case
    cor, pri = by.get(CORRECTED, []), by.get(PRINTED, [])
    cor_off, pri_off = by.get(f"{CORRECTED}-noppc", []), by.get(f"{PRINTED}-noppc", [])
    on = f"{CORRECTED} (our corrected final step, spec §3.9; PPC on)"
    cl: list[dict[str, Any]] = []

    def add(name: str, text: str, test: str, res: tuple[str, dict[str, Any]],
            printed: tuple[str, dict[str, Any]]) -> None:
        cl.append(_claim(f"{case}/{name}", case, text, test, res[1], res[0],
                         note=f"the same test on the printed law ({PRINTED}): {printed[0]}"))

    add("inside-bounds", "The tracking errors stay strictly inside their prescribed bounds "
        "for all t (Figs. 5-7)",
        f"{on}: the run reaches T_f, no bound is crossed and the smallest envelope margin of "
        "every e_j is > 0", _inside_bounds(cor), _inside_bounds(pri))
    add("small-error", "The tracking errors converge to a small neighbourhood of zero; the "
        "outputs track the references almost overlapping (Figs. 2-4)",
        f"{on}: RMS e_j over [10, 15] s <= {SMALL_ERROR_FRAC:g} × ς_∞j (the prescribed "
        "steady-state bound) for every j", _small_error(cor, rho_inf),
        _small_error(pri, rho_inf))
    add("bounded-signals", "All closed-loop signals are bounded",
        f"{on}: the run reaches T_f without a divergence stop (every state checked at every "
        "step) and max|v_j|, max|u_j| are finite", _bounded(cor), _bounded(pri))
    add("fig8-input-range", "The control inputs v_j stay within Fig. 8's range of about ±5",
        f"{on}: max|v_j| over t >= 1 s <= {FIG8_V_SPAN:g} × (1 + {FIG8_READ_TOL:g}) (the span "
        "read from the axis ticks, with a reading tolerance)", _fig8_range(cor),
        _fig8_range(pri))
    add("ppc-beats-baseline", "Without PPC the comparison controller leaves the bounds "
        "(Figs. 9-11), the proposed scheme does not",
        f"{on} keeps every e_j inside its bounds and the same law with PPC off "
        f"({CORRECTED}-noppc) crosses at least one bound", _beats_baseline(cor, cor_off),
        _beats_baseline(pri, pri_off))
    ins, ins_v = _inside_bounds(pri)
    bnd, bnd_v = _bounded(pri)
    vals: dict[str, Any] = {"status": pri[0]["status_message"] if pri else math.nan,
                            "end": pri[0]["t_end"] if pri else math.nan}
    vals |= {f"min rel. margin e{r['subsystem']}": r["min_rel_margin"] for r in pri}
    vals |= {k: v for k, v in bnd_v.items() if k.startswith("max|v")}
    cl.append(_claim(f"{case}/printed-law", case,
                     "The printed control law (eqs. 15-45 with eq. 61) achieves all of the "
                     "above",
                     f"{PRINTED} (PPC on, resolutions of spec §3.7) passes the inside-bounds "
                     "and bounded-signals tests", vals,
                     "n/a" if not pri else _all_of([ins, bnd]),
                     note="spec §3.9: the printed last step has no feedback path from e_j "
                          "to v_j, which is why the claims above are checked on our "
                          "correction"))
    return cl


def claims_text(claims: list[dict[str, Any]], quick: bool = False) -> str:
    """The claims and their verdicts as terminal text (``quick``: say the horizon was cut)."""
    from dynsurf.studies.chen2016 import claim_lines

    lines = ["Claims of the paper (spec §3.8-3.9), checked numerically"
             + (" [QUICK MODE: verdicts not meaningful]:" if quick else ":")]
    for c in claims:
        lines += claim_lines(c)
    return "\n".join(lines)


def claims_json(claims: list[dict[str, Any]], quick: bool) -> str:
    """``claims.json``: the claims, the thresholds they use and whether this was quick mode."""
    return json_text({"study": STUDY, "quick": quick,
                      "thresholds": {"small_error_frac": SMALL_ERROR_FRAC,
                                     "fig8_v_span": FIG8_V_SPAN,
                                     "fig8_read_tol": FIG8_READ_TOL},
                      "claims": claims})


# ----------------------------------------------------------------------------- entry point
def warm_up(sc: Scenario) -> None:
    """Compile (or load from cache) the loop with a three-step run, so wall times are runs'."""
    simulate(sc.with_(**{"simulation.t_final": 3 * sc.simulation.dt,
                         "simulation.record_every": 1}), on_failure="ignore")


def reproduce(out: Path, progress: Progress | None = None, quick: bool = False,
              fmt: str = "png", workers: int | None = None) -> StudyOutput:
    """Run the four variants, write figures, time series and the table under ``out/liu2016``.

    Parameters
    ----------
    out : Path
        Output directory (``liu2016/`` is created inside).
    progress : callable, optional
        Called with one line after each run.
    quick : bool
        Test mode: :data:`QUICK_T_FINAL` s at ``dt = QUICK_DT``.
    fmt : {"png", "svg", "pdf"}
        Format of the figure files.
    workers : int, optional
        Processes that draw the figures (default
        :func:`~dynsurf.studies.common.default_workers`, or 1 in quick mode); the runs are
        four, one after the other.

    Returns
    -------
    StudyOutput
        One row per run and subsystem, the printed table and the files written.
    """
    root = Path(out) / STUDY
    root.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    files: list[Path] = []
    runs: dict[str, Result] = {}
    plan = run_scenarios(quick)
    warm_up(plan[0][1])
    for scheme, sc in plan:
        res = simulate(sc, on_failure="ignore")
        runs[scheme] = res
        rows += subsystem_rows(scheme, sc, res)
        files += save_run(scheme, res, root / "runs")
        if progress is not None:
            progress(f"{STUDY} {scheme}: {res.status.message}")
    n_workers = (1 if quick else default_workers()) if workers is None else max(1, int(workers))
    files += figures(runs, root / "figures", fmt=fmt, workers=n_workers)
    claims = check_claims(rows, plan[0][1])
    text = fit_width(table_text(rows) + "\n\n" + claims_text(claims, quick))
    files.append(write_text(root / "claims.json", claims_json(claims, quick)))
    files.append(write_text(root / "table.txt", text + "\n"))
    return StudyOutput(rows=rows, text=text, files=files)
