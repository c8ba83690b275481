"""Reproduction of P2 (Liu, Wang, Zhang 2016): the three-subsystem study of eq. 60 (spec §3.6).

Four runs of the shipped scenario ``liu2016/mimo3`` (its ``[study].runs`` table):

* ``liu2016`` — the printed law (eqs. 15–45, 61) with the resolutions of spec §3.7;
* ``liu2016-corrected`` — the corrected final step of spec §3.9 (our correction);
* ``liu2016-noppc`` and ``liu2016-corrected-noppc`` — each with the prescribed-performance
  transformation switched off (spec §3.6 baseline: ``z_{j,1} := e_j``, ``r_j := 1``,
  ``h_j := ẏ_jd``).  The bounds are still evaluated, for the table and the figures.

A run with PPC on stops at the first bound violation (status BOUND_VIOLATION, never clipped);
every run keeps all it computed up to its stop.

Outputs under ``out/liu2016/``: ``table.txt`` (what :attr:`StudyOutput.text` holds),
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
from dynsurf.studies.common import Progress, StudyOutput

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
    head = (f"{'scheme':<24}{'j':>2}{'min margin':>11}{'rel.':>8}{'at t':>8}{'1st viol.':>10}"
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
        lines.append(f"{'':<24}{r['subsystem']:>2}{_f(r['min_margin'], 11)}"
                     f"{_f(r['min_rel_margin'], 8, '.3f')}{_f(r['t_min_margin'], 8, '.4f')}"
                     f"{_f(r['t_first_violation'], 10, '.4f')}{_f(r['t_end'], 8, '.4f')}"
                     f"{_f(r['max_abs_v'])}{_f(r['max_abs_u'])}{_f(r['max_abs_v_after_1s'])}"
                     f"{_f(r['rms_e_last5'])}{r['guard_steps']:>7d}"
                     f"{_f(r['wall_time_s'], 8, '.3f')}")
    return "\n".join(lines)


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
#: Resolution of the PNG figures.
FIGURE_DPI = 100


def _title(scheme: str, res: Result) -> str:
    tail = "" if res.ok else f"  [{res.status.message}]"
    return f"{scheme}{tail}"


def figures(runs: dict[str, Result], fig_dir: Path) -> list[Path]:
    """PNG figures in the style of P2 Figs. 2–11 for every run, plus PPC on/off comparisons.

    Every line is drawn decimated by :func:`dynsurf.study_plots.plot_line` (each time bin
    keeps its extremes), from the full-resolution runs.
    """
    from dynsurf import study_plots as sp

    line = sp.plot_line
    files: list[Path] = []

    def panels(m: int) -> tuple[Any, list[Any]]:
        return sp.subplots(m, (7.0, 2.1 * m + 0.6))

    def save(fig: Any, axes: Any, title: str, name: str) -> None:
        for ax in axes:
            ax.legend(loc="best", fontsize=7)
            ax.grid(True, alpha=0.3)
        axes[-1].set_xlabel("t [s]")
        sp.finish(fig, title, fontsize=8)
        files.append(sp.save(fig, fig_dir / name, dpi=FIGURE_DPI))

    with sp.recycling():
        for scheme, res in runs.items():
            m = _n_subsystems(res)
            t = res.t
            fig, axes = panels(m)
            for j, ax in enumerate(axes, start=1):
                line(ax, t, res[f"y{j}"], lw=1.1, label=f"y{j}")
                line(ax, t, res[f"y_d{j}"], "--", lw=1.0, label=f"y{j}d")
                ax.set_ylabel(f"subsystem {j}")
            save(fig, axes, f"cf. P2 Figs. 2-4, outputs and references: {_title(scheme, res)}",
                 f"{scheme}_outputs.png")

            fig, axes = panels(m)
            for j, ax in enumerate(axes, start=1):
                line(ax, t, res[f"e{j}"], lw=1.1, label=f"e{j}")
                line(ax, t, res[f"upper{j}"], "r--", lw=0.9, label="upper bound")
                line(ax, t, res[f"lower{j}"], "k--", lw=0.9, label="lower bound")
                ax.set_ylabel(f"e{j}")
            figs = "5-7" if "noppc" not in scheme else "9-11"
            save(fig, axes, f"cf. P2 Figs. {figs}, errors and prescribed bounds: "
                            f"{_title(scheme, res)}", f"{scheme}_errors.png")

            fig, axes = panels(m)
            for j, ax in enumerate(axes, start=1):
                line(ax, t, res[f"v{j}"], lw=1.0, label=f"v{j} (controller output)")
                line(ax, t, res[f"u{j}"], lw=0.8, alpha=0.8, label=f"u{j} (hysteresis output)")
                ax.set_ylabel(f"subsystem {j}")
            save(fig, axes, f"cf. P2 Fig. 8, control inputs: {_title(scheme, res)}",
                 f"{scheme}_inputs.png")

        for base in ("liu2016", "liu2016-corrected"):
            on, off = runs.get(base), runs.get(f"{base}-noppc")
            if on is None or off is None:
                continue
            m = _n_subsystems(on)
            fig, axes = panels(m)
            longer = off if off.t[-1] >= on.t[-1] else on
            for j, ax in enumerate(axes, start=1):
                line(ax, on.t, on[f"e{j}"], lw=1.1, label=f"e{j} with PPC")
                line(ax, off.t, off[f"e{j}"], lw=1.0, label=f"e{j} without PPC")
                line(ax, longer.t, longer[f"upper{j}"], "r--", lw=0.8, label="bounds")
                line(ax, longer.t, longer[f"lower{j}"], "r--", lw=0.8)
                ax.set_ylabel(f"e{j}")
            save(fig, axes, f"cf. P2 Figs. 9-11, errors with and without PPC: {base}",
                 f"{base}_ppc_vs_noppc.png")
    return files


# ----------------------------------------------------------------------------- entry point
def warm_up(sc: Scenario) -> None:
    """Compile (or load from cache) the loop with a three-step run, so wall times are runs'."""
    simulate(sc.with_(**{"simulation.t_final": 3 * sc.simulation.dt,
                         "simulation.record_every": 1}), on_failure="ignore")


def reproduce(out: Path, progress: Progress | None = None, quick: bool = False
              ) -> StudyOutput:
    """Run the four variants, write figures, time series and the table under ``out/liu2016``.

    Parameters
    ----------
    out : Path
        Output directory (``liu2016/`` is created inside).
    progress : callable, optional
        Called with one line after each run.
    quick : bool
        Test mode: :data:`QUICK_T_FINAL` s at ``dt = QUICK_DT``.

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
    files += figures(runs, root / "figures")
    text = table_text(rows)
    files.append(write_text(root / "table.txt", text + "\n"))
    return StudyOutput(rows=rows, text=text, files=files)
