"""Figures of the paper studies, drawn in the style of the papers' own figures.

Every figure function takes already computed :class:`~dynsurf.results.Result` objects (or plain
numbers) and returns a matplotlib figure; nothing here simulates or computes a metric.  The
figures are plain :class:`matplotlib.figure.Figure` objects (no pyplot, no backend), drawn and
saved in the style of :mod:`dynsurf.plots` (:data:`dynsurf.plots.STYLE`, applied with
``matplotlib.rc_context``): units on every axis (the scenario's ``plant.units``), the
saturation limits on input plots, prescribed bounds with the margin on a log scale, legends
outside the data.  :func:`save` writes PNG (300 dpi), SVG or PDF.

A figure cannot show more than a few points per pixel column, so every time series is drawn
decimated (:func:`plot_line`, from :mod:`dynsurf.plots`): the time axis is cut into
:data:`FIGURE_BINS` bins and each bin keeps its first minimum and its first maximum (and the
series its first and last sample).  Unlike plain striding, this keeps every peak, chattering
band and kink a figure can show, and it is idempotent: decimating a decimated series again
changes nothing, so a study may decimate once where the full series is
(:func:`figure_series`, e.g. in a worker process) and the figure functions decimate again at
no loss.

Creating axes and their ticks is a large part of what a figure costs, so inside
:func:`recycling` a figure that :func:`save` has written is not dropped but cleared and handed
out again by :func:`subplots` for the next figure of the same shape; the files are the same
as with fresh figures.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from dynsurf.core.atomic import write_with
from dynsurf.loops.signal_info import label
from dynsurf.plots import (
    DPI,
    FIGURE_BINS,
    FORMATS,
    PNG_COMPRESS_LEVEL,
    check_format,
    draw_bounds,
    draw_limits,
    draw_margin,
    extrema_indices,
    legend_outside,
    log_axis,
    mark_violation,
    plot_line,
    saturation_limits,
    savefig,
    style,
    time_axis,
    title_text,
)

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

    from dynsurf.results.result import Result

__all__ = ["DPI", "FIGURE_BINS", "FORMATS", "PNG_COMPRESS_LEVEL", "extrema_indices",
           "figure_series", "plot_line",
           "recycling", "subplots", "save", "finish", "tracking_figure", "errors_figure",
           "inputs_figure", "sweep_figure", "mimo_outputs_figure", "mimo_errors_figure",
           "mimo_inputs_figure", "ppc_comparison_figure"]

#: Line styles per scheme label, so a scheme looks the same in every figure.
STYLES: dict[str, dict[str, Any]] = {
    "S1": {"color": "tab:red", "ls": "-"},
    "S2": {"color": "tab:blue", "ls": "--"},
    "S2-nr": {"color": "tab:cyan", "ls": "-."},
    "S3": {"color": "tab:green", "ls": ":"},
}


def pyplot() -> Any:
    """``matplotlib.pyplot`` with the Agg backend (for the CLI process only; figures here
    never need pyplot)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def figure_series(res: Result, names: Sequence[str], bins: int = FIGURE_BINS) -> Result:
    """The samples of ``res`` that the figures need: ``names`` only, decimated together.

    Every kept sample is a sample of the run (all columns at the same times), and each
    column keeps its extremes in every bin, so figures drawn from it equal those drawn from
    the full run.  It carries no accumulators and says it is decimated, so no metric is ever
    taken from it by mistake.
    """
    from dynsurf.results.result import Result

    cols = [res.names.index(n) for n in names]
    idx = extrema_indices(res.t, [res.data[:, k] for k in cols], bins)
    settings = dict(res.settings, decimated_for_figures=bins)
    return Result(t=res.t[idx], data=res.data[np.ix_(idx, cols)], names=list(names),
                  scenario=res.scenario, settings=settings, status=res.status)


#: Released figures per ``(rows, cols, figsize)``, while :func:`recycling` is active.
_POOL: dict[tuple[int, int, tuple[float, float]], list[tuple[Any, list[Any]]]] | None = None
_SUBPLOT_PARAMS = ("left", "right", "bottom", "top", "wspace", "hspace")


@contextmanager
def recycling() -> Iterator[None]:
    """Within this block, figures written by :func:`save` are reused by :func:`subplots`.

    A reused figure is cleared back to the state of a new one (no artists, labels, legend,
    limits, scales or layout of the previous figure; the colour cycle restarts), keeping only
    its axes and their tick objects.  The pool is emptied when the block ends.
    """
    global _POOL
    outer = _POOL
    _POOL = {} if outer is None else outer
    try:
        yield
    finally:
        if outer is None:
            _POOL = None


def pooled() -> int:
    """Number of figures waiting in the pool of :func:`recycling` (0 outside it)."""
    return sum(len(v) for v in (_POOL or {}).values())


def subplots(rows: int, figsize: tuple[float, float], cols: int = 1
             ) -> tuple[Figure, list[Any]]:
    """A figure of ``rows × cols`` axes sharing the time axis: ``(figure, axes)``, row-major.

    The figure is a plain :class:`matplotlib.figure.Figure` (no pyplot), made in the style of
    :data:`dynsurf.plots.STYLE`.  Inside :func:`recycling` a released figure of the same
    shape is cleared and returned.
    """
    key = (int(rows), int(cols), (float(figsize[0]), float(figsize[1])))
    free = _POOL.get(key) if _POOL is not None else None
    with style():
        if free:
            fig, axes = free.pop()
            _clear(fig, axes)
            return fig, list(axes)
        from matplotlib.figure import Figure

        fig = Figure(figsize=figsize)
        grid = fig.subplots(rows, cols, sharex=True, squeeze=False)
    axes = list(grid.ravel())
    fig._dynsurf_pool = (key, axes)  # noqa: SLF001 - lets save() return it to the pool
    return fig, list(axes)


def _clear(fig: Figure, axes: Sequence[Any]) -> None:
    """Back to the state of a new figure from :func:`subplots`, keeping axes and ticks."""
    import matplotlib

    for ax in axes:
        for artist in [*ax.lines, *ax.texts, *ax.patches, *ax.collections, *ax.images]:
            artist.remove()
        if ax.legend_ is not None:
            ax.legend_.remove()
        ax.set_prop_cycle(None)
        ax.set_yscale("linear")
        ax.set_xscale("linear")
        ax.relim()
        ax.set_autoscale_on(True)
        ax.set_xlabel("")
        ax.set_ylabel("")
        ax.set_title("")
        ax.grid(matplotlib.rcParams["axes.grid"])
    if fig._suptitle is not None:  # noqa: SLF001 - no public way to remove a suptitle
        fig._suptitle.remove()  # noqa: SLF001
        fig._suptitle = None  # noqa: SLF001
    fig.subplots_adjust(**{k: matplotlib.rcParams[f"figure.subplot.{k}"]
                           for k in _SUBPLOT_PARAMS})


def _style(label: str) -> dict[str, Any]:
    return dict(STYLES.get(label.split(" ")[0], {}), lw=1.1)


def finish(fig: Figure, title: str, fontsize: float = 9) -> Figure:
    """Title the figure and lay it out once (tight layout, then no layout engine).

    ``Figure.tight_layout`` leaves a placeholder layout engine on the figure, which makes
    ``savefig`` draw the whole figure one more time before the real draw; removing it saves
    that pass and changes nothing drawn.  The layout makes room for the legends outside the
    axes.
    """
    with style():
        fig.suptitle(title_text(title), fontsize=fontsize)
        fig.tight_layout()
    fig.set_layout_engine(None)
    return fig


def _grid(ax: Any) -> None:
    ax.grid(True, which="major", alpha=0.3)


def tracking_figure(runs: Mapping[str, Result], title: str) -> Figure:
    """Reference and outputs of several runs on one axis (P1 Figs. 3, 6, 10, 13)."""
    fig, (ax,) = subplots(1, (7.5, 3.4))
    first = next(iter(runs.values()))
    with style():
        plot_line(ax, first.t, first["y_d"], color="k", lw=1.6, alpha=0.6, label="$y_d$")
        for lab, res in runs.items():
            plot_line(ax, res.t, res["y"], label=f"y, {lab}", **_style(lab))
        time_axis(ax, first.scenario)
        ax.set_ylabel(label(first.scenario, "y"))
        _grid(ax)
        legend_outside(ax)
    return finish(fig, title)


def errors_figure(runs: Mapping[str, Result], title: str) -> Figure:
    """Tracking errors ``e = y − y_d`` of several runs (P1 Figs. 4, 7, 11, 14)."""
    fig, (ax,) = subplots(1, (7.5, 3.4))
    first = next(iter(runs.values()))
    with style():
        for lab, res in runs.items():
            plot_line(ax, res.t, res["e"], label=lab, **_style(lab))
        ax.axhline(0.0, color="k", lw=0.6)
        time_axis(ax, first.scenario)
        ax.set_ylabel(label(first.scenario, "e"))
        _grid(ax)
        legend_outside(ax)
    return finish(fig, title)


def _limits_of(runs: Mapping[str, Result]) -> dict[tuple[float, float], list[str]]:
    """The distinct saturation limits of the runs, each with the labels of its runs."""
    out: dict[tuple[float, float], list[str]] = {}
    for lab, res in runs.items():
        lim = saturation_limits(res.scenario)
        if lim is not None:
            out.setdefault(lim, []).append(lab.split(" ")[0])
    return out


def _v_and_u(ax: Any, res: Result, lab: str, u_clip: float | None) -> None:
    u = res["u"]
    plot_line(ax, res.t, u, color="0.45", lw=0.9, label=f"u (practical), {lab}")
    plot_line(ax, res.t, res["v"], color="tab:red", lw=1.1, label=f"v (saturated), {lab}")
    draw_limits(ax, saturation_limits(res.scenario))
    if u_clip is not None and float(abs(u).max()) > u_clip:
        ax.set_ylim(-u_clip, u_clip)
        ax.text(0.01, 0.02, f"u clipped to ±{u_clip:g} (max |u| = {float(abs(u).max()):.3g})",
                transform=ax.transAxes, fontsize=7)
    ax.set_ylabel(label(res.scenario, "u", "u, v"))
    _grid(ax)
    legend_outside(ax)


def inputs_figure(runs: Mapping[str, Result], title: str, detail: str | None = None,
                  detail_first: bool = False, u_clip: float | None = None) -> Figure:
    """Applied inputs ``v`` of several runs, and ``v`` with ``u`` of one of them.

    Every panel shows the saturation limits ``±v_max`` of its runs (dashed).

    Parameters
    ----------
    runs : mapping of label to Result
        The runs whose saturated input ``v`` is drawn together.
    title : str
        Figure title.
    detail : str, optional
        Label of the run whose ``v`` and ``u`` are drawn together in a second panel (P1
        Figs. 5b and 8b for S2, Fig. 12a for S1).
    detail_first : bool
        Draw the detail panel above the comparison (Fig. 12's order) instead of below it.
    u_clip : float, optional
        Limit of the detail panel's vertical axis when ``|u|`` exceeds it (the corners of the
        trapezoid give ``|u|`` four orders above ``v_max``).
    """
    rows = 2 if detail is not None else 1
    fig, axes = subplots(rows, (7.5, 2.9 * rows + 0.5))
    if detail is not None and detail_first:
        axes = axes[::-1]
    ax = axes[0]
    first = next(iter(runs.values()))
    with style():
        for lab, res in runs.items():
            plot_line(ax, res.t, res["v"], label=f"v, {lab}", **_style(lab))
        limits = _limits_of(runs)
        for k, (lim, labs) in enumerate(limits.items()):
            lo, hi = lim
            which = f" ({', '.join(labs)})" if len(limits) > 1 else ""
            text = f"±v_max = {hi:g}{which}" if lo == -hi else f"limits {lo:g}, {hi:g}{which}"
            ls = [(0, (4, 2)), (0, (1, 1.5)), (0, (6, 2, 1, 2))][k % 3]
            ax.axhline(hi, color="0.35", ls=ls, lw=0.8, label=text)
            ax.axhline(lo, color="0.35", ls=ls, lw=0.8)
        ax.set_ylabel(label(first.scenario, "v"))
        _grid(ax)
        legend_outside(ax)
        if detail is not None:
            _v_and_u(axes[1], runs[detail], detail, u_clip)
        time_axis(fig.axes[-1], first.scenario)  # the bottom axis (the time axis is shared)
    return finish(fig, title)


def sweep_figure(v_values: Sequence[float], ours: Mapping[str, Sequence[float]],
                 paper: Mapping[str, Sequence[float]], title: str,
                 unit: str = "", iae_unit: str = "") -> Figure:
    """IAE against ``v_max``: ours (solid, filled) and the paper's (dotted, open) per scheme.

    ``unit`` is the unit of ``v_max`` (the plant input's), ``iae_unit`` that of the IAE
    (the output's times time); empty: the axis has no unit.
    """
    fig, (ax,) = subplots(1, (6.5, 3.6))
    marks = {"S1": ("o", 8), "S2": ("x", 7), "S3": ("^", 6), "S2-nr": ("d", 6)}
    with style():
        for lab, vals in ours.items():
            st = _style(lab)
            mk, ms = marks.get(lab, ("o", 6))
            ax.plot(v_values, vals, marker=mk, ms=ms, color=st.get("color"), lw=1.2,
                    label=f"{lab} ours")
            if lab in paper:
                ax.plot(v_values, paper[lab], marker="s", mfc="none", ls=":",
                        color=st.get("color"), lw=1.0, label=f"{lab} paper")
        log_axis(ax)
        ax.set_xticks(list(v_values))
        ax.set_xlabel(f"v_max [{unit}]" if unit else "v_max")
        ax.set_ylabel(f"IAE [{iae_unit}]" if iae_unit else "IAE")
        ax.grid(True, alpha=0.3, which="both")
        legend_outside(ax)
    return finish(fig, title)


# ----------------------------------------------------------------------------- P2 (MIMO)
def _subsystems(res: Result) -> int:
    j = 0
    while f"e{j + 1}" in res.names:
        j += 1
    return j


def mimo_outputs_figure(res: Result, title: str) -> Figure:
    """Every subsystem's output and reference (P2 Figs. 2–4)."""
    m = _subsystems(res)
    fig, axes = subplots(m, (7.5, 2.1 * m + 0.7))
    with style():
        for j, ax in enumerate(axes, start=1):
            plot_line(ax, res.t, res[f"y_d{j}"], color="k", lw=1.4, alpha=0.6,
                      label=f"y{j}d (reference)")
            plot_line(ax, res.t, res[f"y{j}"], color="tab:blue", lw=1.1, label=f"y{j}")
            ax.set_ylabel(label(res.scenario, f"y{j}"))
            _grid(ax)
            legend_outside(ax)
        time_axis(axes[-1], res.scenario)
    return finish(fig, title, fontsize=8)


def mimo_errors_figure(res: Result, title: str) -> Figure:
    """Errors within their prescribed bounds (left) and each bound's distance, log (right).

    P2 Figs. 5–7 (9–11 without PPC, whose bounds are still evaluated).  The right column
    shows what PPC is about: the steady-state margin, invisible next to the initial bounds on
    a linear axis.
    """
    m = _subsystems(res)
    fig, axes = subplots(m, (10.0, 2.1 * m + 0.7), cols=2)
    with style():
        for j in range(1, m + 1):
            left, right = axes[2 * (j - 1)], axes[2 * (j - 1) + 1]
            e = res[f"e{j}"]
            plot_line(left, res.t, e, color="tab:blue", lw=1.1, label="e_j")
            if f"upper{j}" in res.names:
                lo, hi = res[f"lower{j}"], res[f"upper{j}"]
                draw_bounds(left, res.t, lo, hi)
                draw_margin(right, res.t, e, lo, hi, suffix="_j")
            left.set_ylabel(label(res.scenario, f"e{j}"))
            right.set_ylabel(label(res.scenario, f"margin{j}", f"distance, j = {j}"))
            for a in (left, right):
                _grid(a)
            if j == 1:
                legend_outside(left, "top")
                legend_outside(right, "top")
        time_axis(axes[-2], res.scenario)
        time_axis(axes[-1], res.scenario)
    return finish(fig, title, fontsize=8)


def mimo_inputs_figure(res: Result, title: str) -> Figure:
    """Every subsystem's controller output ``v_j`` and hysteresis output ``u_j`` (P2 Fig. 8),
    with the saturation limits of a chain that has them."""
    from dynsurf.plots import draw_input

    m = _subsystems(res)
    fig, axes = subplots(m, (7.5, 2.1 * m + 0.7))
    with style():
        for j, ax in enumerate(axes, start=1):
            draw_input(ax, res, f"v{j}", f"u{j}", channel=j - 1)
            ax.set_ylabel(label(res.scenario, f"v{j}", f"v{j}, u{j}"))
            _grid(ax)
            legend_outside(ax)
        time_axis(axes[-1], res.scenario)
    return finish(fig, title, fontsize=8)


def ppc_comparison_figure(on: Result, off: Result, title: str) -> Figure:
    """Errors with and without PPC within the bounds (left) and their margins, log (right).

    The margin is the distance to the nearer bound (``margin{j}``, negative outside); a run
    that leaves the bounds shows a gap and a cross at its first violation.
    """
    m = _subsystems(on)
    longer = off if off.t[-1] >= on.t[-1] else on
    fig, axes = subplots(m, (10.0, 2.1 * m + 0.7), cols=2)
    with style():
        for j in range(1, m + 1):
            left, right = axes[2 * (j - 1)], axes[2 * (j - 1) + 1]
            plot_line(left, on.t, on[f"e{j}"], color="tab:blue", lw=1.1, label="e_j with PPC")
            plot_line(left, off.t, off[f"e{j}"], color="tab:orange", lw=1.0,
                      label="e_j without PPC")
            draw_bounds(left, longer.t, longer[f"lower{j}"], longer[f"upper{j}"], "bounds")
            for res, color, what in ((on, "tab:blue", "with"), (off, "tab:orange", "without")):
                mg = res[f"margin{j}"]
                plot_line(right, res.t, np.where(mg > 0, mg, np.nan), color=color, lw=1.0,
                          label=f"margin {what} PPC")
                mark_violation(right, res.t, mg, color, "leaves the bounds")
            log_axis(right)
            left.set_ylabel(label(on.scenario, f"e{j}"))
            right.set_ylabel(label(on.scenario, f"margin{j}", f"margin, j = {j}"))
            for a in (left, right):
                _grid(a)
            if j == 1:
                legend_outside(left, "top")
                legend_outside(right, "top")
        time_axis(axes[-2], on.scenario)
        time_axis(axes[-1], on.scenario)
    return finish(fig, title, fontsize=8)


# ----------------------------------------------------------------------------- files
def save(fig: Figure, path: Path, dpi: int = DPI, fmt: str = "png") -> Path:
    """Write a figure as PNG, SVG or PDF and release it; return the path written.

    Parameters
    ----------
    fig : Figure
        The figure (not to be used after this call: it is dropped, or, inside
        :func:`recycling` and for a figure of :func:`subplots`, returned to the pool).
    path : Path
        Target; its suffix is replaced by ``.<fmt>``.
    dpi : int
        Resolution of a PNG (default :data:`DPI`); vector formats keep their vectors.
    fmt : {"png", "svg", "pdf"}
        File format.  PNG uses zlib level :data:`PNG_COMPRESS_LEVEL`; SVG and PDF carry no
        creation date, so the same figure writes the same bytes.

    Raises
    ------
    ValueError
        ``fmt`` is not one of :data:`dynsurf.plots.FORMATS`.
    """
    target = Path(path).with_suffix(f".{check_format(fmt)}")
    write_with(target, lambda fh: savefig(fig, fh, fmt=fmt, dpi=dpi))
    pooled_fig = getattr(fig, "_dynsurf_pool", None)
    if _POOL is not None and pooled_fig is not None:
        key, axes = pooled_fig
        _POOL.setdefault(key, []).append((fig, axes))
    return target
