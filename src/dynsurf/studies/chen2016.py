"""Reproduction of P1 (Chen, Shi, Nan, Ren 2016): Tables 1–4, Figs. 3–15 and the claims.

What is run comes from the four shipped scenarios ``chen2016/{smd-case1, smd-case2, fj-step,
fj-trapezoid}`` and their ``[study]`` tables (schemes, variants, swept or per-scheme ``v_max``);
the published numbers come from their ``[paper]`` tables.  Nothing here is tuned: the unknowns
are the files' documented defaults (spec §2.3: no choice of them reproduces the tables).

Outputs under ``out/chen2016/``: ``tables.txt`` (what :attr:`StudyOutput.text` holds),
``claims.json`` (the claims of spec §2.1–2.2 checked numerically, and the findings of spec §2.3
reproduced), ``figures/*.png`` (drawn from each run's full-resolution series, decimated in
its worker so that every time bin keeps its extremes: :data:`FIGURE_SIGNALS`) and
``runs/*.csv|json`` (the time series of every run, thinned to at most :data:`MAX_STORED`
samples; metrics are always those of the full-resolution run).

When ``dynsurf reproduce all`` runs this study beside another, it runs in its own process
(:func:`dynsurf.studies.common.run_studies`) with its own worker pool
(:func:`default_workers`).

Examples
--------
>>> from pathlib import Path
>>> from dynsurf.studies import chen2016
>>> out = chen2016.reproduce(Path("out"))        # doctest: +SKIP
>>> print(out.text)                               # doctest: +SKIP
"""

from __future__ import annotations

import math
import multiprocessing as mp
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dynsurf import metrics as M
from dynsurf import study_plots as sp
from dynsurf.core.atomic import write_text
from dynsurf.engine.simulate import simulate
from dynsurf.loops.signal_info import unit_of
from dynsurf.results.result import Result, json_text
from dynsurf.scenarios.loader import load, scenario_dict
from dynsurf.scenarios.schema import Scenario
from dynsurf.studies.common import (
    Progress,
    StudyOutput,
    can_fork,
    default_workers,
    draw_figures,
    figure_task,
    fit_width,
    series_file,
    split_table,
)

STUDY = "chen2016"
#: The cases, in the order of the paper.
CASES = ("smd-case1", "smd-case2", "fj-step", "fj-trapezoid")
#: Scheme labels → scenario overrides.  ``S2-nr`` is our variant: S2 without the robust term
#: ``ε̂_N tanh(s_n/δ)`` (spec §1.6 leaves open whether S2 keeps it; §2.3 shows why it matters).
VARIANTS: dict[str, dict[str, Any]] = {
    "S1": {"controller.scheme": "S1"},
    "S2": {"controller.scheme": "S2"},
    "S3": {"controller.scheme": "S3"},
    "S2-nr": {"controller.scheme": "S2", "controller.robust_term": False},
}
#: Paper figure numbers per case: tracking, errors, inputs.
FIGURES = {"smd-case1": (3, 4, 5), "smd-case2": (6, 7, 8), "fj-step": (10, 11, 12),
           "fj-trapezoid": (13, 14, 15)}
#: Samples kept per stored time series (the metrics use every step regardless).
MAX_STORED = 2500
#: Signals the figures draw; a run sends them back from its worker decimated (each time bin
#: keeps its extremes, see :func:`dynsurf.study_plots.figure_series`), not the whole run.
FIGURE_SIGNALS = ("y", "y_d", "e", "u", "v")
#: Quick mode (tests only): every horizon cut to this many seconds, dt raised to QUICK_DT.
QUICK_T_FINAL = 1.0
QUICK_DT = 1e-3
#: Relative difference under which two compared quantities count as a tie in the claims.
TIE_TOL = 0.01
_METRICS = ("IAE", "ISDE", "IAV", "ISDV")


# ----------------------------------------------------------------------------- plan
@dataclass(frozen=True)
class RunSpec:
    """One run of the study: a case, a scheme label and a saturation level."""

    case: str
    scheme: str
    v_max: float
    role: str  # "nominal" (the table column), "sweep", or "cross" (our cross-check)

    @property
    def key(self) -> str:
        """File stem of the run, e.g. ``smd-case1_S2-nr_vmax14``."""
        return f"{self.case}_{self.scheme}_vmax{self.v_max:g}"


@dataclass
class RunOutcome:
    """What one run produced (returned from worker processes, so plain data only)."""

    spec: RunSpec
    horizon: float
    dt: float
    metrics: dict[str, float]
    status_name: str
    status_message: str
    ok: bool
    quantities: dict[str, float]
    series: Result  # the figures' signals, decimated by study_plots.figure_series
    files: list[Path] = field(default_factory=list)
    wall: float = 0.0


_SCENARIOS: dict[str, Scenario] = {}


def case_scenario(case: str) -> Scenario:
    """The shipped scenario of a case (``chen2016/<case>``), loaded once per process."""
    if case not in _SCENARIOS:
        _SCENARIOS[case] = load(f"{STUDY}/{case}")
    return _SCENARIOS[case]


def plan() -> list[RunSpec]:
    """Every run of the study, from the ``[study]`` tables of the case files."""
    specs: list[RunSpec] = []
    for case in CASES:
        sc = case_scenario(case)
        st = sc.study
        nominal = float(sc.actuator.v_max)
        schemes = list(st.get("schemes", ["S1", "S2", "S3"])) + list(st.get("variants", []))
        per = st.get("v_max_per_scheme")
        if per:
            levels = sorted({float(v) for v in per.values()})
            for s in schemes:
                own = float(per.get(s, nominal))
                specs.append(RunSpec(case, s, own, "nominal"))
                if st.get("cross_check"):
                    specs += [RunSpec(case, s, lv, "cross") for lv in levels if lv != own]
        else:
            sweep = [float(v) for v in st.get("v_max_sweep", [nominal])]
            for s in schemes:
                specs += [RunSpec(case, s, v, "nominal" if v == nominal else "sweep")
                          for v in sweep]
    return specs


def planned_runs(quick: bool = False) -> int:
    """Number of runs :func:`reproduce` performs (for progress counters)."""
    return len(plan())


def run_scenario(spec: RunSpec, quick: bool = False) -> Scenario:
    """The validated scenario of one run."""
    sc = case_scenario(spec.case)
    ov: dict[str, Any] = dict(VARIANTS[spec.scheme])
    ov["actuator.v_max"] = spec.v_max
    if quick:
        ov["simulation.t_final"] = min(QUICK_T_FINAL, sc.simulation.t_final)
        ov["simulation.dt"] = max(QUICK_DT, sc.simulation.dt)
    return sc.with_(**ov)


# ----------------------------------------------------------------------------- quantities
def window(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    """Boolean mask of the samples with ``t0 ≤ t ≤ t1``."""
    return (t >= t0 - 1e-12) & (t <= t1 + 1e-12)


def window_mean_abs(t: np.ndarray, x: np.ndarray, t0: float, t1: float) -> float:
    """Time average of ``|x|`` over ``[t0, t1]`` (:func:`dynsurf.metrics.iae` / length)."""
    w = window(t, t0, t1)
    if w.sum() < 2:
        return math.nan
    tw = t[w]
    return M.iae(tw, x[w]) / float(tw[-1] - tw[0])


def window_max_abs(t: np.ndarray, x: np.ndarray, t0: float, t1: float) -> float:
    """``max |x|`` over ``[t0, t1]`` (nan when the window is empty)."""
    w = window(t, t0, t1)
    return M.max_abs(x[w]) if w.any() else math.nan


def overshoot(y: np.ndarray, y0: float, target: float) -> float:
    """Overshoot of a step response past ``target``, as a fraction of the step ``target − y0``."""
    step = target - y0
    if step == 0:
        return math.nan
    beyond = (y - target) / step  # > 0 past the target, whichever the step's sign
    return max(0.0, float(np.max(beyond)))


def settling_time(t: np.ndarray, e: np.ndarray, band: float) -> float:
    """First time after which ``|e| ≤ band`` for good; ``inf`` if still outside at the end."""
    out = np.flatnonzero(np.abs(e) > band)
    if out.size == 0:
        return float(t[0])
    if out[-1] == t.size - 1:
        return math.inf
    return float(t[out[-1] + 1])


def quantities(sc: Scenario, res: Result) -> dict[str, float]:
    """The claim quantities of one run, from its full-resolution series."""
    t = res.t
    e = res["e"]
    T = float(t[-1]) if t.size else math.nan
    q: dict[str, float] = {
        "max_abs_u": M.max_abs(res["u"]),
        "max_abs_nn": M.max_abs(res["nn_term"]),
        "max_abs_robust": M.max_abs(res["robust_term"]),
        "eps_hat_end": float(res["eps_hat"][-1]),
        "W_norm_end": float(res["W_norm"][-1]),
        "max_e_first_half": window_max_abs(t, e, 0.0, 0.5 * T),
        "max_e_second_half": window_max_abs(t, e, 0.5 * T, T),
    }
    ref = sc.reference
    if ref.type == "step":
        band = float(sc.study.get("settling_band", 0.02)) * abs(ref.amplitude - ref.y0)
        q["overshoot"] = overshoot(res["y"], ref.y0, ref.amplitude)
        q["settling_time"] = settling_time(t, e, band)
        q["steady_error"] = window_mean_abs(t, e, T - 1.0, T)
    if ref.type == "chen2016_trapezoid":
        vals = [window_mean_abs(t, e, a, b) for a, b in sc.study.get("plateaus", [])]
        vals = [v for v in vals if not math.isnan(v)]
        q["static_error"] = float(np.mean(vals)) if vals else math.nan
    return q


def thin(res: Result, max_samples: int = MAX_STORED) -> Result:
    """A copy keeping at most about ``max_samples`` samples (the last one always kept).

    The copy carries no online accumulators and says how it was thinned, so a metric asked
    of it is computed from its own samples, never mistaken for the full run's.
    """
    n = res.t.size
    k = max(1, math.ceil(n / max_samples))
    idx = np.unique(np.r_[np.arange(0, n, k), n - 1]) if n else np.arange(0)
    settings = dict(res.settings)
    settings["record_every"] = int(settings.get("record_every", 1)) * k
    settings["thinned_by"] = k
    return Result(t=res.t[idx].copy(), data=res.data[idx].copy(), names=list(res.names),
                  scenario=res.scenario, settings=settings, status=res.status)


def execute(spec: RunSpec, quick: bool = False, runs_dir: str | None = None,
            series_format: str = "csv") -> RunOutcome:
    """Simulate one run, compute its metrics and quantities, and store its time series
    (``series_format``: ``"csv"`` or ``"parquet"``, :meth:`Result.save`'s formats)."""
    t0 = time.perf_counter()
    sc = run_scenario(spec, quick)
    res = simulate(sc, on_failure="ignore")
    met = res.metrics()
    stored = thin(res)
    series = sp.figure_series(res, FIGURE_SIGNALS)
    q = quantities(sc, res)
    files: list[Path] = []
    if runs_dir is not None:
        d = Path(runs_dir)
        d.mkdir(parents=True, exist_ok=True)
        files.append(series_file(stored, d / spec.key, series_format))
        meta = res.meta()
        meta["metrics"] = met
        meta["quantities"] = q
        meta["stored_every_steps"] = stored.settings["thinned_by"]
        files.append(write_text(d / f"{spec.key}.json", json_text(meta)))
    return RunOutcome(spec=spec, horizon=sc.simulation.t_final, dt=sc.simulation.dt,
                      metrics=met, status_name=res.status.name,
                      status_message=res.status.message, ok=res.ok,
                      quantities=q, series=series, files=files,
                      wall=time.perf_counter() - t0)


def _execute_star(args: tuple[RunSpec, bool, str | None, str]) -> RunOutcome:
    return execute(*args)


def _warm_up() -> None:
    """Load (or compile) the engine once, so that forked workers inherit it."""
    sc = run_scenario(plan()[0], quick=True).with_(**{"simulation.t_final": 0.01})
    simulate(sc, record=True, on_failure="ignore")


def run_all(specs: list[RunSpec], quick: bool = False, runs_dir: Path | None = None,
            workers: int = 1, progress: Progress | None = None,
            series: str = "csv") -> list[RunOutcome]:
    """Execute runs, in worker processes when ``workers > 1`` (longest first)."""
    rd = str(runs_dir) if runs_dir is not None else None
    out: list[RunOutcome | None] = [None] * len(specs)

    def report(o: RunOutcome) -> None:
        if progress is not None:
            tail = "" if o.ok else f" ({o.status_name})"
            progress(f"{STUDY} {o.spec.case} {o.spec.scheme} v_max={o.spec.v_max:g}{tail}")

    if workers > 1 and len(specs) > 1 and can_fork():
        _warm_up()
        cost = [run_scenario(s, quick).simulation.n_steps * case_scenario(s.case).plant.order
                for s in specs]
        order = sorted(range(len(specs)), key=lambda i: -cost[i])
        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("fork")) as ex:
            futs = {ex.submit(_execute_star, (specs[i], quick, rd, series)): i
                    for i in order}
            for f in as_completed(futs):
                o = f.result()
                out[futs[f]] = o
                report(o)
    else:
        for i, s in enumerate(specs):
            out[i] = execute(s, quick, rd, series)
            report(out[i])
    return [o for o in out if o is not None]


# ----------------------------------------------------------------------------- lookup
class Outcomes:
    """Runs indexed by case, scheme and ``v_max``."""

    def __init__(self, outcomes: Iterable[RunOutcome]) -> None:
        self.all = list(outcomes)
        self._by = {(o.spec.case, o.spec.scheme, o.spec.v_max): o for o in self.all}

    def get(self, case: str, scheme: str, v_max: float | None = None) -> RunOutcome | None:
        """The run of ``scheme`` in ``case`` at ``v_max`` (default: its nominal level)."""
        if v_max is None:
            for o in self.all:
                if o.spec.case == case and o.spec.scheme == scheme and o.spec.role == "nominal":
                    return o
            return None
        return self._by.get((case, scheme, float(v_max)))

    def schemes(self, case: str) -> list[str]:
        """Scheme labels run in a case, in plan order."""
        seen: list[str] = []
        for o in self.all:
            if o.spec.case == case and o.spec.scheme not in seen:
                seen.append(o.spec.scheme)
        return seen


def paper_values(spec: RunSpec) -> dict[str, float]:
    """The paper's numbers for one run (empty where the paper has none).

    The nominal run of a spring–mass–damper case takes Table 1/2 (all four metrics); a swept
    level takes Table 3/4's IAE.  Our variant ``S2-nr`` and the robot runs have none.
    """
    sc = case_scenario(spec.case)
    paper = sc.paper
    if spec.scheme not in paper:
        return {}
    if spec.role == "nominal":
        return {k: float(paper[spec.scheme][k]) for k in _METRICS if k in paper[spec.scheme]}
    sweep = sc.study.get("v_max_sweep", [])
    table = paper.get("sweep_IAE", {}).get(spec.scheme)
    if table is None or spec.v_max not in sweep:
        return {}
    return {"IAE": float(table[list(sweep).index(spec.v_max)])}


def rows_of(outs: Outcomes) -> list[dict[str, Any]]:
    """One ``metrics.csv`` row per run (columns of :data:`studies.common.P1_COLUMNS`)."""
    rows = []
    for o in outs.all:
        pv = paper_values(o.spec)
        row: dict[str, Any] = {"study": STUDY, "case": o.spec.case, "scheme": o.spec.scheme,
                               "v_max": o.spec.v_max, "horizon": o.horizon, "dt": o.dt}
        for k in _METRICS:
            row[k] = o.metrics[k]
        for k in _METRICS:
            row[f"paper_{k}"] = pv.get(k)
        row["status"] = o.status_name
        row["status_message"] = o.status_message
        row["max_abs_v"] = o.metrics["max_abs_v"]
        rows.append(row)
    return rows


# ----------------------------------------------------------------------------- tables
def rel_dev(ours: float, paper: float | None) -> float:
    """``(ours − paper)/paper`` (nan without a paper value)."""
    if paper is None or paper == 0 or math.isnan(ours):
        return math.nan
    return (ours - paper) / paper


def _fnum(x: float | None, w: int = 9) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—".rjust(w)
    if abs(x) >= 1e4:
        return f"{x:{w}.4g}"
    return f"{x:{w}.4f}"


def _fdev(d: float, w: int = 7) -> str:
    if math.isnan(d):
        return "".rjust(w)
    pct = 100.0 * d
    return (f"{pct:+.1f}%" if abs(pct) < 10 else f"{pct:+.0f}%").rjust(w)


def _flag(o: RunOutcome | None) -> str:
    return " !" if o is not None and not o.ok else ""


def table_text(outs: Outcomes, case: str) -> str:
    """Table 1 or 2: every metric of every scheme at the nominal level, paper | ours | dev."""
    sc = case_scenario(case)
    num = sc.study.get("table", "?")
    lines = [f"Table {num}: {sc.scenario.description}",
             f"  (ours: T_f = {_first(outs, case).horizon:g} s, dt = {_first(outs, case).dt:g} s;"
             " dev = (ours − paper)/paper; paper values have 4 decimals)"]
    head = "  scheme " + "".join(f"| {k:^24} " for k in _METRICS)
    sub = "         " + "".join(f"| {'paper':>8} {'ours':>8} {'dev':>6} " for _ in _METRICS)
    table = [head, sub]
    for s in outs.schemes(case):
        o = outs.get(case, s)
        if o is None:
            continue
        pv = paper_values(o.spec)
        cells = "".join(f"| {_fnum(pv.get(k), 8)} {_fnum(o.metrics[k], 8)} "
                        f"{_fdev(rel_dev(o.metrics[k], pv.get(k)), 6)} " for k in _METRICS)
        table.append(f"  {s:<7}{cells}{_flag(o)}")
    lines += split_table(table, [9 + _GROUP * i for i in range(len(_METRICS) + 1)])
    return "\n".join(lines)


#: Width of one ``| paper ours dev`` column group of the P1 tables.
_GROUP = 27


def _first(outs: Outcomes, case: str) -> RunOutcome:
    return next(o for o in outs.all if o.spec.case == case)


def sweep_text(outs: Outcomes, case: str) -> str:
    """Table 3 or 4: IAE of every scheme at every swept level, paper | ours | dev."""
    sc = case_scenario(case)
    sweep = [float(v) for v in sc.study.get("v_max_sweep", [])]
    num = sc.study.get("sweep_table", "?")
    paper = sc.paper.get("sweep_IAE", {})
    corrected = sc.paper.get("sweep_IAE_corrected", {})
    lines = [f"Table {num}: IAE versus v_max, {case} (v_max in N; "
             f"{'the paper' if case == 'smd-case1' else 'our choice, the paper lost them'})"]
    table = ["  scheme " + "".join(f"| {'v_max = ' + format(v, 'g'):^24} " for v in sweep),
             "         " + "".join(f"| {'paper':>8} {'ours':>8} {'dev':>6} " for _ in sweep)]
    notes = []
    for s in outs.schemes(case):
        cells = ""
        flag = ""
        for i, v in enumerate(sweep):
            o = outs.get(case, s, v)
            p = paper[s][i] if s in paper else None
            ours = o.metrics["IAE"] if o is not None else math.nan
            cells += f"| {_fnum(p, 8)} {_fnum(ours, 8)} {_fdev(rel_dev(ours, p), 6)} "
            flag = flag or _flag(o)
            if s in corrected and corrected[s][i] != p:
                notes.append(f"  * {s} at v_max = {v:g}: printed {p:g}, almost certainly a "
                             f"typo for {corrected[s][i]:g} (Table 2); dev against "
                             f"{corrected[s][i]:g}: {_fdev(rel_dev(ours, corrected[s][i]), 0)}")
        table.append(f"  {s:<7}{cells}{flag}")
    lines += split_table(table, [9 + _GROUP * i for i in range(len(sweep) + 1)])
    return "\n".join(lines + notes)


def robot_text(outs: Outcomes, case: str) -> str:
    """The flexible-joint runs (no tables in the paper): metrics and claim quantities."""
    sc = case_scenario(case)
    keys = (["overshoot", "settling_time", "steady_error"] if sc.reference.type == "step"
            else ["static_error", "max_e_first_half", "max_e_second_half"])
    lines = [f"{case}: {sc.scenario.description} (no table in the paper; "
             f"T_f = {_first(outs, case).horizon:g} s, dt = {_first(outs, case).dt:g} s)"]
    table = [f"  {'scheme':<7}{'v_max':>7}{'IAE':>10}{'ISDE':>10}{'IAV':>10}{'ISDV':>12}"
             f"{'max|v|':>8}" + "".join(f"{k:>18}" for k in keys) + "  status"]
    for o in [o for o in outs.all if o.spec.case == case]:
        m, q = o.metrics, o.quantities
        cells = "".join(f"{_fq(k, q.get(k)):>18}" for k in keys)
        role = " (cross)" if o.spec.role == "cross" else ""
        table.append(f"  {o.spec.scheme:<7}{o.spec.v_max:>7g}{m['IAE']:>10.4f}"
                     f"{m['ISDE']:>10.4f}{m['IAV']:>10.2f}{m['ISDV']:>12.1f}"
                     f"{m['max_abs_v']:>8.1f}{cells}  {o.status_message}{role}")
    cuts = [16, 26, 36, 46, 58, 66] + [66 + 18 * (i + 1) for i in range(len(keys))]
    lines += split_table(table, cuts)
    return "\n".join(lines)


def _fq(key: str, v: float | None) -> str:
    if v is None or math.isnan(v):
        return "—"
    if key == "overshoot":
        return f"{100 * v:.2f} %"
    if key == "settling_time":
        return "not settled" if math.isinf(v) else f"{v:.2f} s"
    return f"{v:.4f}"


# ----------------------------------------------------------------------------- claims
def compare_less(a: float, b: float, tol: float = TIE_TOL) -> str:
    """``"holds"`` if ``a < b`` by more than ``tol`` (relative), ``"fails"`` if ``a > b`` by
    more, ``"tie"`` in between, ``"n/a"`` when either is nan."""
    if math.isnan(a) or math.isnan(b):
        return "n/a"
    if math.isinf(a) or math.isinf(b):
        return "tie" if a == b else ("holds" if a < b else "fails")
    scale = max(abs(a), abs(b))
    if scale == 0 or abs(a - b) <= tol * scale:
        return "tie"
    return "holds" if a < b else "fails"


def _all_of(results: Iterable[str]) -> str:
    r = list(results)
    if "n/a" in r:
        return "n/a"
    if "fails" in r:
        return "fails"
    if "tie" in r:
        return "tie"
    return "holds"


def _q(o: RunOutcome | None, key: str) -> float:
    if o is None:
        return math.nan
    if key in o.metrics:
        return float(o.metrics[key])
    return float(o.quantities.get(key, math.nan))


def _claim(cid: str, case: str, text: str, test: str, values: dict[str, Any],
           outcome: str, note: str = "") -> dict[str, Any]:
    return {"id": cid, "case": case, "claim": text, "test": test,
            "values": {k: (None if isinstance(v, float) and math.isnan(v) else v)
                       for k, v in values.items()},
            "outcome": outcome, "holds": outcome == "holds", "note": note}


def _with_s2nr(claim: dict[str, Any], value: float, outcome: str) -> dict[str, Any]:
    """Add the outcome the claim has when S2 is our variant without the robust term."""
    if not math.isnan(value):
        claim["values"]["S2-nr"] = value
        claim["note"] = f"with S2 = S2-nr (no robust term): {outcome}"
    return claim


def check_claims(outs: Outcomes) -> list[dict[str, Any]]:
    """The qualitative claims of P1 (spec §2.1–2.2), operationalised and checked.

    ``outcome`` is ``holds``, ``fails``, ``tie`` (the compared quantities differ by less than
    :data:`TIE_TOL` relative) or ``n/a`` (not computable, e.g. in quick mode).
    """
    cl: list[dict[str, Any]] = []
    g = outs.get
    # spring-mass-damper (spec §2.1)
    for case in ("smd-case1", "smd-case2"):
        r = {s: g(case, s) for s in ("S1", "S2", "S3")}
        nr = g(case, "S2-nr")
        iae = {s: _q(o, "IAE") for s, o in r.items()}
        nr_iae = _q(nr, "IAE")
        c = _claim(f"{case}/smallest-error", case,
                   "S1 has the smallest errors" + (" and the fastest convergence"
                                                   if case == "smd-case2" else ""),
                   "IAE(S1) < IAE(S2), IAE(S3) at the nominal v_max", iae,
                   _all_of(compare_less(iae["S1"], iae[s]) for s in ("S2", "S3")))
        cl.append(_with_s2nr(c, nr_iae, _all_of([compare_less(iae["S1"], nr_iae),
                                                 compare_less(iae["S1"], iae["S3"])])))
        if case == "smd-case1":
            mx = {s: _q(o, "max_abs_e") for s, o in r.items()}
            c = _claim(f"{case}/overshoot", case, "S2 has the larger overshoot",
                       "max|e|(S1) < max|e|(S2)", mx, compare_less(mx["S1"], mx["S2"]))
            nr_mx = _q(nr, "max_abs_e")
            cl.append(_with_s2nr(c, nr_mx, compare_less(mx["S1"], nr_mx)))
            sd = {s: _q(o, "ISDV") for s, o in r.items()}
            c = _claim(f"{case}/smoother-input", case, "S1's input is smoother",
                       "ISDV(S1) < ISDV(S2), ISDV(S3) (the paper's input-variation metric)", sd,
                       _all_of(compare_less(sd["S1"], sd[s]) for s in ("S2", "S3")))
            nr_sd = _q(nr, "ISDV")
            cl.append(_with_s2nr(c, nr_sd, _all_of([compare_less(sd["S1"], nr_sd),
                                                    compare_less(sd["S1"], sd["S3"])])))
    # flexible joint, step (spec §2.2 case 1)
    case = "fj-step"
    r = {s: g(case, s) for s in ("S1", "S2", "S3")}
    os_ = {s: _q(o, "overshoot") for s, o in r.items()}
    cl.append(_claim(f"{case}/overshoot", case, "S1 has a smaller overshoot than S2",
                     "overshoot(S1) < overshoot(S2), fraction of the step", os_,
                     compare_less(os_["S1"], os_["S2"])))
    ts = {s: _q(o, "settling_time") for s, o in r.items()}
    band = case_scenario(case).study.get("settling_band", 0.02)
    cl.append(_claim(f"{case}/faster-than-S3", case,
                     "S1 and S2 converge faster than S3 (impact of integral SMC)",
                     f"settling time ({100 * band:g} % band) of S1 and S2 < that of S3 "
                     "(inf = not settled by T_f)", ts,
                     _all_of(compare_less(ts[s], ts["S3"]) for s in ("S1", "S2"))))
    sweep = sorted(float(v) for v in case_scenario(case).study.get("v_max_sweep", []))
    if sweep:
        lo = sweep[0]
        s2 = g(case, "S2", lo)
        tsl = _q(s2, "settling_time")
        vals = {f"S2 settling_time at v_max={lo:g}": tsl,
                f"S2 steady_error at v_max={lo:g}": _q(s2, "steady_error"),
                f"S2 steady_error at v_max={_nominal(case):g}": _q(r["S2"], "steady_error")}
        if s2 is None or math.isnan(tsl):
            outcome = "n/a"
        else:
            outcome = "holds" if (not s2.ok or math.isinf(tsl)) else "fails"
        cl.append(_claim(f"{case}/S2-small-saturation", case,
                         "with a smaller saturation S2 may not be convergent or even be "
                         "seriously divergent",
                         f"S2 at v_max = {lo:g} diverges or does not settle by T_f", vals,
                         outcome))
    se = {s: _q(o, "steady_error") for s, o in r.items()}
    cl.append(_claim(f"{case}/largest-static-error", case, "S3 has the largest static error",
                     "mean |e| over the last second: S3 > S1, S2", se,
                     _all_of(compare_less(se[s], se["S3"]) for s in ("S1", "S2"))))
    # flexible joint, trapezoid (spec §2.2 case 2), each scheme at the paper's own level
    case = "fj-trapezoid"
    r = {s: g(case, s) for s in ("S1", "S2", "S3")}
    lv = {s: (o.spec.v_max if o is not None else math.nan) for s, o in r.items()}
    lvl = ", ".join(f"{s} at {v:g}" for s, v in lv.items())
    iae = {s: _q(o, "IAE") for s, o in r.items()}
    cl.append(_claim(f"{case}/smallest-error", case,
                     "S1 has the smallest errors and the fastest convergence",
                     f"IAE(S1) < IAE(S2), IAE(S3) ({lvl} N·m)", iae,
                     _all_of(compare_less(iae["S1"], iae[s]) for s in ("S2", "S3"))))
    s2 = r["S2"]
    first, second = _q(s2, "max_e_first_half"), _q(s2, "max_e_second_half")
    if s2 is None or math.isnan(first) or math.isnan(second):
        outcome = "n/a"
    else:
        outcome = "holds" if (not s2.ok or second > 2.0 * first) else "fails"
    cl.append(_claim(f"{case}/S2-diverges", case,
                     "S2's tracking error is small at first, but S2 then diverges",
                     "S2 stops (diverged) or max|e| over the second half > 2 × over the first",
                     {"S2 max|e| first half": first, "S2 max|e| second half": second,
                      "S2 status": s2.status_message if s2 is not None else math.nan},
                     outcome))
    st_ = {s: _q(o, "static_error") for s, o in r.items()}
    cl.append(_claim(f"{case}/largest-static-error", case, "S3 has the largest static error",
                     "mean |e| over the last second of each plateau of y_d: S3 > S1, S2", st_,
                     _all_of(compare_less(st_[s], st_["S3"]) for s in ("S1", "S2"))))
    iav = {s: _q(o, "IAV") for s, o in r.items()}
    cl.append(_claim(f"{case}/less-control-cost", case,
                     "S1 reaches better tracking with much less saturated control cost",
                     "IAV(S1) < IAV(S2), IAV(S3) and IAE(S1) < IAE(S2), IAE(S3)",
                     {**{f"IAV {s}": v for s, v in iav.items()},
                      **{f"IAE {s}": v for s, v in iae.items()}},
                     _all_of([compare_less(iav["S1"], iav[s]) for s in ("S2", "S3")]
                             + [compare_less(iae["S1"], iae[s]) for s in ("S2", "S3")])))
    return cl


def _nominal(case: str) -> float:
    return float(case_scenario(case).actuator.v_max)


def findings(outs: Outcomes) -> list[dict[str, Any]]:
    """The calibration findings of spec §2.3, reproduced with the shipped defaults."""
    fs: list[dict[str, Any]] = []
    g = outs.get
    for case in ("smd-case1", "smd-case2"):
        s1, s2, nr = g(case, "S1"), g(case, "S2"), g(case, "S2-nr")
        if s1 is None or s2 is None:
            continue
        d = rel_dev(_q(s2, "IAE"), _q(s1, "IAE"))
        fs.append({
            "id": f"{case}/S2-equals-S1", "case": case,
            "finding": "with the robust term kept, S2 (NN off) equals S1 because Ŵᵀφ is tiny",
            "values": {"IAE S1": _q(s1, "IAE"), "IAE S2": _q(s2, "IAE"),
                       "relative IAE difference S2 vs S1": d,
                       "S1 max |W^T phi|": s1.quantities["max_abs_nn"],
                       "S1 max |eps_hat tanh|": s1.quantities["max_abs_robust"],
                       "S1 max |u|": s1.quantities["max_abs_u"]}})
        if nr is not None:
            fs.append({
                "id": f"{case}/S2-without-robust-term", "case": case,
                "finding": "S2 without the robust term (S2-nr) is worse than S1: S1's edge "
                           "comes from ε̂_N growing into a high-gain term, not from the NN",
                "values": {"IAE S1": _q(s1, "IAE"), "IAE S2-nr": _q(nr, "IAE"),
                           "S1 eps_hat at T_f": s1.quantities["eps_hat_end"]}})
    sweep = [float(v) for v in case_scenario("smd-case1").study.get("v_max_sweep", [])]
    paper = case_scenario("smd-case1").paper.get("sweep_IAE", {}).get("S1")
    if len(sweep) == 3 and paper:
        ours = [_q(g("smd-case1", "S1", v), "IAE") for v in sweep]
        top = g("smd-case1", "S1", sweep[-1])
        fs.append({
            "id": "smd-case1/table1-vs-table3", "case": "smd-case1",
            "finding": "Table 3 has S1 better at the lowest v_max than at the nominal one, "
                       "although S1's own force demand exceeds the lowest level",
            "values": {**{f"paper IAE S1 at {v:g}": p for v, p in zip(sweep, paper,
                                                                       strict=True)},
                       **{f"ours IAE S1 at {v:g}": x for v, x in zip(sweep, ours,
                                                                      strict=True)},
                       f"ours S1 max |v| at {sweep[-1]:g} (unsaturated demand)":
                           _q(top, "max_abs_v")}})
    s1s = [o for o in outs.all if o.spec.case == "fj-trapezoid" and o.spec.scheme == "S1"]
    if s1s:
        fs.append({
            "id": "fj-trapezoid/NN-windup", "case": "fj-trapezoid",
            "finding": "in the robot (r = (10, 10, 1, -1), φ ∈ (-1, 0)) the NN is not "
                       "negligible; under the 75 N·m saturation its weights wind up",
            "values": {**{f"S1 max |W^T phi| at {o.spec.v_max:g}": o.quantities["max_abs_nn"]
                          for o in s1s},
                       **{f"S1 |W| at T_f at {o.spec.v_max:g}": o.quantities["W_norm_end"]
                          for o in s1s}}})
    cross = [o for o in outs.all if o.spec.case == "fj-trapezoid"]
    if any(o.spec.role == "cross" for o in cross):
        fs.append({
            "id": "fj-trapezoid/cross-check", "case": "fj-trapezoid",
            "finding": "every scheme at both saturation levels: separates the scheme's effect "
                       "from the level's",
            "values": {f"IAE {o.spec.scheme} at {o.spec.v_max:g}": _q(o, "IAE")
                       for o in cross}})
    return fs


def claims_text(claims: list[dict[str, Any]], finds: list[dict[str, Any]]) -> str:
    """The claims and findings as terminal text."""
    lines = ["Claims of the paper (spec §2.1-2.2), checked numerically "
             f"(tie = within {100 * TIE_TOL:g} %):"]
    for c in claims:
        lines += claim_lines(c)
    lines.append("Findings of spec §2.3, reproduced:")
    for f in finds:
        vals = ", ".join(f"{k} = {_fv(v)}" for k, v in f["values"].items())
        lines.append(f"  {f['id']}: {f['finding']}")
        lines.append(f"          {vals}")
    return "\n".join(lines)


def _fv(v: Any) -> str:
    """A claim's or finding's value as terminal text."""
    if v is None:
        return "—"
    if isinstance(v, float):
        if math.isinf(v):
            return "inf"
        return f"{v:.4g}"
    return str(v)


def claim_lines(c: dict[str, Any]) -> list[str]:
    """One checked claim (of either study) as terminal lines: verdict, claim, test, note."""
    vals = ", ".join(f"{k} = {_fv(v)}" for k, v in c["values"].items())
    lines = [f"  [{c['outcome']:^5}] {c['id']}: {c['claim']}",
             f"          test: {c['test']}; {vals}"]
    if c["note"]:
        lines.append(f"          note: {c['note']}")
    return lines


# ----------------------------------------------------------------------------- figures
def figures(outs: Outcomes, fig_dir: Path, fmt: str = "png", workers: int = 1) -> list[Path]:
    """Figures in the style of P1 Figs. 3–15, plus IAE-versus-v_max plots (Tables 3–4).

    ``fmt`` is the file format: ``"png"``, ``"svg"`` or ``"pdf"`` (:func:`study_plots.save`);
    ``workers`` processes draw them, the cases dealt between them
    (:func:`~dynsurf.studies.common.draw_figures`: the same files either way).
    """
    tasks: list[Callable[[], Path]] = []
    keys: list[str] = []
    for case in CASES:
        for task in _case_figures(outs, case, fig_dir, fmt):
            tasks.append(task)
            keys.append(case)
    return draw_figures(tasks, keys, workers)


def _case_figures(outs: Outcomes, case: str, fig_dir: Path, fmt: str
                  ) -> list[Callable[[], Path]]:
    """The figure tasks of one case (each draws and writes one figure)."""
    sc = case_scenario(case)
    runs = {}
    for s in outs.schemes(case):
        o = outs.get(case, s)
        if o is not None:
            label = s if case != "fj-trapezoid" else f"{s} (v_max {o.spec.v_max:g})"
            runs[label] = o.series
    if not runs:
        return []

    def task(draw: Callable[[], Any], name: str) -> Callable[[], Path]:
        return figure_task(draw, fig_dir / name, fmt)

    f_tr, f_er, f_in = FIGURES[case]
    desc = sc.scenario.description
    robot = sc.plant.order == 4  # the flexible joint (P1 Fig. 12 shows S1 first)
    detail = next((k for k in runs if k.startswith("S1" if robot else "S2")), None)
    clip = 4.0 * max(o.spec.v_max for o in outs.all if o.spec.case == case)
    out = [
        task(lambda: sp.tracking_figure(runs, f"cf. P1 Fig. {f_tr}: {desc}"),
             f"fig{f_tr:02d}_{case}_tracking.png"),
        task(lambda: sp.errors_figure(runs, f"cf. P1 Fig. {f_er}: tracking errors, {case}"),
             f"fig{f_er:02d}_{case}_errors.png"),
        task(lambda: sp.inputs_figure(runs, f"cf. P1 Fig. {f_in}: inputs, {case}",
                                      detail=detail, detail_first=robot, u_clip=clip),
             f"fig{f_in:02d}_{case}_inputs.png")]
    sweep = [float(v) for v in sc.study.get("v_max_sweep", [])]
    if "sweep_table" in sc.study and len(sweep) > 1:
        ours = {s: [_q(outs.get(case, s, v), "IAE") for v in sweep] for s in outs.schemes(case)}
        paper = sc.paper.get("sweep_IAE_corrected", {}) | {
            k: v for k, v in sc.paper.get("sweep_IAE", {}).items()
            if k not in sc.paper.get("sweep_IAE_corrected", {})}
        num = sc.study["sweep_table"]
        plain = scenario_dict(sc)
        unit, iae_unit = unit_of(plain, "v") or "", unit_of(plain, "int_e") or ""
        title = (f"cf. P1 Table {num}: IAE vs v_max, {case}"
                 + (" (paper's S2 typo corrected)" if "sweep_IAE_corrected" in sc.paper else ""))
        out.append(task(lambda: sp.sweep_figure(sweep, ours, paper, title, unit=unit,
                                                iae_unit=iae_unit),
                        f"table{num}_{case}_sweep.png"))
    return out


# ----------------------------------------------------------------------------- entry point
def reproduce(out: Path, progress: Progress | None = None, *, quick: bool = False,
              workers: int | None = None, series: str = "csv",
              fmt: str = "png") -> StudyOutput:
    """Run the whole P1 study and write its outputs under ``out/chen2016/``.

    Parameters
    ----------
    out : Path
        Output root; the study writes into ``out/chen2016/``.
    progress : callable, optional
        Called once per finished run with a one-line description.
    quick : bool
        Test mode: horizons cut to :data:`QUICK_T_FINAL` s and ``dt`` raised to
        :data:`QUICK_DT`; the numbers are then meaningless.  The default is the full study.
    workers : int, optional
        Worker processes (default :func:`~dynsurf.studies.common.default_workers`, or 1 in
        quick mode; 1 runs in this process).
    series : {"csv", "parquet"}
        Format of the stored time series ``runs/<key>.csv|parquet``.
    fmt : {"png", "svg", "pdf"}
        Format of the figure files.

    Returns
    -------
    StudyOutput
        One row per run (``studies.common.P1_COLUMNS`` plus status), the tables, claims and
        findings as text, and every file written.
    """
    t0 = time.perf_counter()
    root = Path(out) / STUDY
    runs_dir = root / "runs"
    fig_dir = root / "figures"
    specs = plan()
    if workers is None:
        n_workers = 1 if quick else default_workers()
    else:
        n_workers = max(1, int(workers))
    outs = Outcomes(run_all(specs, quick=quick, runs_dir=runs_dir, workers=n_workers,
                            progress=progress, series=series))
    t_runs = time.perf_counter() - t0
    files = [f for o in outs.all for f in o.files]
    files += figures(outs, fig_dir, fmt=fmt, workers=n_workers)
    claims = check_claims(outs)
    finds = findings(outs)
    n_bad = sum(not o.ok for o in outs.all)
    parts = [f"P1 — Chen, Shi, Nan, Ren (2016): {len(outs.all)} runs"
             + (" [QUICK MODE: shortened horizons, numbers not meaningful]" if quick else "")
             + (f", {n_bad} stopped early (marked !)" if n_bad else ""),
             table_text(outs, "smd-case1"), sweep_text(outs, "smd-case1"),
             table_text(outs, "smd-case2"), sweep_text(outs, "smd-case2"),
             robot_text(outs, "fj-step"), robot_text(outs, "fj-trapezoid"),
             claims_text(claims, finds),
             f"(simulations {t_runs:.1f} s with {n_workers} worker(s); "
             f"total {time.perf_counter() - t0:.1f} s)"]
    text = fit_width("\n\n".join(parts))
    root.mkdir(parents=True, exist_ok=True)
    cj = write_text(root / "claims.json", json_text({
        "study": STUDY, "quick": quick, "tie_tolerance": TIE_TOL, "claims": claims,
        "findings": finds}))
    tt = write_text(root / "tables.txt", text + "\n")
    files += [cj, tt]
    return StudyOutput(rows=rows_of(outs), text=text, files=files)
