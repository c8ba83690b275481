"""Summaries of a results directory: tables per group and figures.

Runs are grouped by the categorical grid axes (strings and booleans, e.g.
``controller.scheme``).  Statistics are over the runs that ended ``ok``: a diverged run's
metrics cover only the part that was computed, so they are counted in the *not ok* column
instead of being averaged in.  Every metric is "larger is worse", so *worst* is the maximum.

Figures (matplotlib, written without pyplot): a metric against each numeric swept parameter
(lines for grid axes, points for drawn parameters), a heatmap against the first two numeric
grid axes, and a histogram for Monte-Carlo sweeps; each written atomically
(:mod:`dynsurf.core.atomic`).

A chunk file that cannot be read (corrupt, truncated) is skipped: the summary covers the
other chunks (its first line says how many runs it has), :attr:`Summary.skipped` holds one
line per skipped file, and rerunning the sweep recomputes that chunk.
"""

from __future__ import annotations

import itertools
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dynsurf.core.atomic import OutputError, write_with
from dynsurf.sweeps.spec import SweepError
from dynsurf.sweeps.store import read_manifest, read_results, signal_columns


@dataclass
class Summary:
    """The printed tables and the figures written.

    Attributes
    ----------
    text : str
        The tables.
    files : list of Path
        The figures written.
    skipped : list of str
        One line per chunk file that could not be read and was left out of the summary.
    """

    text: str
    files: list[Path] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)


def _col(table: Any, name: str) -> np.ndarray:
    return table.column(name).to_numpy(zero_copy_only=False)


def _fmt(v: float) -> str:
    if not math.isfinite(v):
        return "–"
    return f"{v:.4g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.3e}"


def _table(head: list[str], rows: list[list[str]]) -> str:
    w = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    line = lambda r: "  ".join(c.ljust(w[0]) if i == 0 else c.rjust(w[i])  # noqa: E731
                               for i, c in enumerate(r))
    return "\n".join([line(head), "  ".join("-" * x for x in w), *map(line, rows)])


def _label(path: str, v: Any) -> str:
    short = path.rsplit(".", 1)[-1]
    return f"{short}={v}"


def _slug(s: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", s).strip("_")


def summarize(directory: str | Path, metric: str | None = None, *,
              plots: bool = True) -> Summary:
    """Summarize a sweep's results directory.

    Parameters
    ----------
    directory : str or Path
        A results directory.
    metric : str, optional
        The metric plotted (and pivoted); default the sweep's first metric.
    plots : bool
        Write figures to ``DIRECTORY/summary/``.

    Returns
    -------
    Summary

    Raises
    ------
    SweepError
        Not a results directory, no readable finished chunk, or an unknown ``metric``.
    dynsurf.core.atomic.OutputError
        A figure could not be written (one line naming it).
    """
    man = read_manifest(directory)
    skipped: list[str] = []

    def unreadable(f: Path, why: str) -> None:
        skipped.append(f"{f}: unreadable chunk file, left out of the summary ({why}); "
                       f"rerun the sweep to recompute it")

    table = read_results(directory, on_unreadable=unreadable)
    metrics = list(man["metrics"]) + signal_columns(man.get("signals", []))
    metric = metric or man["metrics"][0]
    if metric not in metrics:
        raise SweepError(f"--metric {metric}: not kept by this sweep (kept: "
                         f"{', '.join(metrics)})")
    kinds = man["param_kinds"]
    grid = man["grid_paths"]
    cat = [p for p in grid if kinds[p] in ("str", "bool", "json")]
    num_grid = [p for p in grid if kinds[p] in ("int", "float")]
    drawn = man["param_paths"]
    n = table.num_rows
    code = _col(table, "status_code").astype(int)
    status = _col(table, "status")
    ok = code == 0
    cat_cols = [_col(table, p) for p in cat]
    keys = list(zip(*cat_cols, strict=True)) if cat else [()] * n
    groups = sorted(set(keys), key=lambda g: tuple(map(str, g)))
    inv = {g: j for j, g in enumerate(groups)}
    code_of = np.array([inv[k] for k in keys], dtype=int)
    gidx = {g: code_of == inv[g] for g in groups}
    gname = {g: (", ".join(_label(p, v) for p, v in zip(cat, g, strict=True)) or "all")
             for g in groups}
    lines = [f"{man['name']}: {n} of {man['n_runs']} runs finished "
             f"({man['mode']}; base {man['base']})"]
    swept = " × ".join(grid + drawn)
    lines.append(f"swept: {swept}")
    kinds_count: dict[str, int] = {}
    for s, c in zip(status, code, strict=True):
        if c != 0:
            k = s.split(" at t=")[0] if c > 0 else "error"
            kinds_count[k] = kinds_count.get(k, 0) + 1
    lines.append(f"status: {int(ok.sum())} ok" + "".join(
        f", {v} {k}" for k, v in sorted(kinds_count.items())))
    lines.append("")
    for m in metrics if len(metrics) <= 6 else [metric]:
        vals = _col(table, m).astype(float)
        rows = []
        for g in groups:
            sel = gidx[g]
            x = vals[sel & ok]
            nn = int(sel.sum())
            bad = nn - int((sel & ok).sum())
            share = 100.0 * bad / nn if nn else math.nan
            st = ([float(np.mean(x)), float(np.std(x)), float(np.min(x)),
                   float(np.median(x)), float(np.max(x))] if x.size else [math.nan] * 5)
            rows.append([gname[g], str(nn), f"{bad} ({share:.1f} %)", *map(_fmt, st)])
        lines.append(_table([f"{m} (ok runs)", "runs", "not ok", "mean", "std", "min",
                             "median", "worst"], rows))
        lines.append("")
    if len(num_grid) == 1:
        lines.append(_pivot(table, metric, gidx, gname, groups, num_grid[0], ok))
        lines.append("")
    text = "\n".join(lines).rstrip() + "\n"
    files: list[Path] = []
    if plots:
        files = _plots(Path(directory), table, man, metric, gidx, gname, groups, num_grid,
                       drawn, ok)
    return Summary(text, files, skipped)


def _pivot(table: Any, metric: str, gidx: dict, gname: dict, groups: list, axis: str,
           ok: np.ndarray) -> str:
    x = _col(table, axis).astype(float)
    y = _col(table, metric).astype(float)
    xs = sorted(set(x.tolist()))
    rows = []
    for g in groups:
        cells = []
        for v in xs:
            sel = gidx[g] & (x == v) & ok
            cells.append(_fmt(float(np.mean(y[sel]))) if sel.any() else "–")
        rows.append([gname[g], *cells])
    head = [f"{metric} mean vs {axis}", *[_fmt(v) for v in xs]]
    return _table(head, rows)


def _figure(w: float = 6.0, h: float = 4.0) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), layout="constrained")


def _plots(directory: Path, table: Any, man: dict, metric: str, gidx: dict, gname: dict,
           groups: list, num_grid: list[str], drawn: list[str], ok: np.ndarray) -> list[Path]:
    outdir = directory / "summary"
    try:
        outdir.mkdir(exist_ok=True)
    except OSError as err:
        raise OutputError(f"{outdir}: cannot write: {err.strerror or err}") from None
    files: list[Path] = []
    y = _col(table, metric).astype(float)
    for axis in num_grid:
        x = _col(table, axis).astype(float)
        xs = np.array(sorted(set(x.tolist())))
        fig = _figure()
        ax = fig.add_subplot()
        for g in groups:
            mean, lo, hi = [], [], []
            for v in xs:
                sel = gidx[g] & (x == v) & ok
                vv = y[sel]
                mean.append(np.mean(vv) if vv.size else np.nan)
                lo.append(np.min(vv) if vv.size else np.nan)
                hi.append(np.max(vv) if vv.size else np.nan)
            line = ax.plot(xs, mean, "o-", label=gname[g])[0]
            if man["mode"] != "grid" or len(num_grid) > 1:
                ax.fill_between(xs, lo, hi, color=line.get_color(), alpha=0.2)
        ax.set_xlabel(axis)
        ax.set_ylabel(metric)
        ax.set_title(f"{man['name']}: {metric} vs {axis}")
        ax.grid(True, alpha=0.3)
        if len(groups) > 1:
            ax.legend()
        files.append(_save(fig, outdir / f"{_slug(metric)}_vs_{_slug(axis)}.png"))
    for axis in drawn:
        x = _col(table, axis).astype(float)
        fig = _figure()
        ax = fig.add_subplot()
        for g in groups:
            sel = gidx[g] & ok
            ax.plot(x[sel], y[sel], ".", ms=2, alpha=0.5, label=gname[g])
            bad = gidx[g] & ~ok
            if bad.any():
                ax.plot(x[bad], np.full(int(bad.sum()), np.nanmax(y[ok]) if ok.any() else 0),
                        "x", color="k", label="not ok" if g == groups[0] else None)
        ax.set_xlabel(axis)
        ax.set_ylabel(metric)
        ax.set_title(f"{man['name']}: {metric} vs {axis}")
        ax.grid(True, alpha=0.3)
        if len(groups) > 1 or (~ok).any():
            ax.legend()
        files.append(_save(fig, outdir / f"{_slug(metric)}_vs_{_slug(axis)}.png"))
    if len(num_grid) >= 2:
        a, b = num_grid[:2]
        xa = _col(table, a).astype(float)
        xb = _col(table, b).astype(float)
        va, vb = sorted(set(xa.tolist())), sorted(set(xb.tolist()))
        fig = _figure(4.5 * len(groups) + 1, 4.0)
        axes = fig.subplots(1, len(groups), squeeze=False)[0]
        for ax, g in zip(axes, groups, strict=True):
            z = np.full((len(vb), len(va)), np.nan)
            for (i, u), (j, w) in itertools.product(enumerate(va), enumerate(vb)):
                sel = gidx[g] & (xa == u) & (xb == w) & ok
                if sel.any():
                    z[j, i] = np.mean(y[sel])
            im = ax.imshow(z, origin="lower", aspect="auto", interpolation="nearest")
            ax.set_xticks(range(len(va)), [_fmt(v) for v in va])
            ax.set_yticks(range(len(vb)), [_fmt(v) for v in vb])
            ax.set_xlabel(a)
            ax.set_ylabel(b)
            ax.set_title(gname[g])
            fig.colorbar(im, ax=ax, label=metric)
        files.append(_save(fig, outdir / f"{_slug(metric)}_heatmap_{_slug(a)}_{_slug(b)}.png"))
    if man["mode"] in ("random", "lhs"):
        fig = _figure()
        ax = fig.add_subplot()
        good = y[ok & np.isfinite(y)]
        bins = np.histogram_bin_edges(good, bins=min(60, max(10, int(np.sqrt(good.size))))) \
            if good.size else 10
        for g in groups:
            sel = gidx[g] & ok & np.isfinite(y)
            ax.hist(y[sel], bins=bins, alpha=0.6, label=gname[g])
        ax.set_xlabel(metric)
        ax.set_ylabel("runs")
        nb = int((~ok).sum())
        ax.set_title(f"{man['name']}: {metric} over {int(ok.sum())} ok runs"
                     + (f" ({nb} not ok)" if nb else ""))
        if len(groups) > 1:
            ax.legend()
        files.append(_save(fig, outdir / f"{_slug(metric)}_hist.png"))
    return files


def _save(fig: Any, path: Path) -> Path:
    return write_with(path, lambda fh: fig.savefig(fh, format="png", dpi=120))
