"""Figures of the paper studies, drawn in the style of the papers' own figures.

Every figure function takes already computed :class:`~dynsurf.results.Result` objects (or plain
numbers) and returns a matplotlib figure; nothing here simulates or computes a metric.  The
Agg backend is selected before pyplot is imported, so no display is ever needed.

A figure cannot show more than a few points per pixel column, so every time series is drawn
decimated (:func:`plot_line`): the time axis is cut into :data:`FIGURE_BINS` bins and each bin
keeps its first minimum and its first maximum (and the series its first and last sample).
Unlike plain striding, this keeps every peak, chattering band and kink a figure can show, and
it is idempotent: decimating a decimated series again changes nothing, so a study may decimate
once where the full series is (:func:`figure_series`, e.g. in a worker process) and the figure
functions decimate again at no loss.

Creating axes and their ticks is a large part of what a figure costs, so inside
:func:`recycling` a figure that :func:`save` has written is not closed but cleared and handed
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

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

    from dynsurf.results.result import Result

#: Time bins per drawn line: at most ``2 * FIGURE_BINS + 2`` points per line, more than the
#: pixel columns of an axis at the resolution the figures are saved with.
FIGURE_BINS = 1500
#: Resolution of the saved PNG files.
DPI = 110
#: zlib level of the PNG files: 1 writes several times faster than the default 6, for files
#: about 8 % larger (measured on the study figures: mostly flat colour, which compresses well
#: either way).
PNG_COMPRESS_LEVEL = 1

#: Line styles per scheme label, so a scheme looks the same in every figure.
STYLES: dict[str, dict[str, Any]] = {
    "S1": {"color": "tab:red", "ls": "-"},
    "S2": {"color": "tab:blue", "ls": "--"},
    "S2-nr": {"color": "tab:cyan", "ls": "-."},
    "S3": {"color": "tab:green", "ls": ":"},
}


def pyplot() -> Any:
    """``matplotlib.pyplot``, with the Agg backend selected unless one was chosen already."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def extrema_indices(t: np.ndarray, columns: Sequence[np.ndarray],
                    bins: int = FIGURE_BINS) -> np.ndarray:
    """Sorted sample indices that keep every column's extremes in each of ``bins`` time bins.

    Parameters
    ----------
    t : ndarray
        Sample times, non-decreasing.
    columns : sequence of ndarray
        Series sampled at ``t``.  Per bin and column, the first sample at the bin's minimum and
        the first at its maximum are kept (a bin whose values include nan keeps its first nan,
        so a gap stays a gap).
    bins : int
        Number of equal time bins between ``t[0]`` and ``t[-1]``.

    Returns
    -------
    ndarray of int
        Indices into ``t``, always with the first and the last sample; every index when the
        series has no more than ``2 * bins + 2`` samples.
    """
    n = int(t.size)
    if n <= 2 * bins + 2 or not float(t[-1]) > float(t[0]):
        return np.arange(n)
    t0, t1 = float(t[0]), float(t[-1])
    b = ((t - t0) * (bins / (t1 - t0))).astype(np.int64)
    np.clip(b, 0, bins - 1, out=b)
    starts = np.flatnonzero(np.r_[True, b[1:] != b[:-1]])
    counts = np.diff(np.r_[starts, n])
    keep = [np.array([0, n - 1])]
    for col in columns:
        x = np.ascontiguousarray(col, dtype=float)
        for reduce in (np.minimum.reduceat, np.maximum.reduceat):
            ext = reduce(x, starts)
            per_sample = np.repeat(ext, counts)
            is_ext = x == per_sample
            if np.isnan(ext).any():
                is_ext |= np.isnan(x) & np.isnan(per_sample)
            hit = np.flatnonzero(is_ext)
            hb = b[hit]
            keep.append(hit[np.r_[True, hb[1:] != hb[:-1]]])
    return np.unique(np.concatenate(keep))


def plot_line(ax: Any, t: np.ndarray, x: np.ndarray, *fmt: str, **kwargs: Any) -> Any:
    """``ax.plot(t, x, *fmt, **kwargs)`` of the series decimated by :func:`extrema_indices`."""
    idx = extrema_indices(t, [x])
    return ax.plot(t[idx], x[idx], *fmt, **kwargs)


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


#: Released figures per ``(rows, figsize)``, while :func:`recycling` is active.
_POOL: dict[tuple[int, tuple[float, float]], list[tuple[Any, list[Any]]]] | None = None
_SUBPLOT_PARAMS = ("left", "right", "bottom", "top", "wspace", "hspace")


@contextmanager
def recycling() -> Iterator[None]:
    """Within this block, figures written by :func:`save` are reused by :func:`subplots`.

    A reused figure is cleared back to the state of a new one (no artists, labels, legend,
    limits or layout of the previous figure; the colour cycle restarts), keeping only its
    axes and their tick objects.  The pooled figures are closed when the block ends.
    """
    global _POOL
    outer = _POOL
    _POOL = {} if outer is None else outer
    try:
        yield
    finally:
        if outer is None:
            plt = pyplot()
            for figs in _POOL.values():
                for fig, _ in figs:
                    plt.close(fig)
            _POOL = None


def subplots(rows: int, figsize: tuple[float, float]) -> tuple[Figure, list[Any]]:
    """A figure of ``rows`` axes stacked with a shared time axis: ``(figure, axes)``.

    Inside :func:`recycling` a released figure of the same shape is cleared and returned.
    """
    key = (int(rows), (float(figsize[0]), float(figsize[1])))
    free = _POOL.get(key) if _POOL is not None else None
    if free:
        fig, axes = free.pop()
        _clear(fig, axes)
        return fig, list(axes)
    plt = pyplot()
    fig, grid = plt.subplots(rows, 1, figsize=figsize, sharex=True, squeeze=False)
    axes = list(grid[:, 0])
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
        ax.relim()
        ax.set_autoscale_on(True)
        ax.set_xlabel("")
        ax.set_ylabel("")
        ax.grid(False)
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
    that pass and changes nothing drawn.
    """
    fig.suptitle(title, fontsize=fontsize)
    fig.tight_layout()
    fig.set_layout_engine(None)
    return fig


def tracking_figure(runs: Mapping[str, Result], title: str) -> Figure:
    """Reference and outputs of several runs on one axis (P1 Figs. 3, 6, 10, 13)."""
    fig, (ax,) = subplots(1, (7.0, 3.4))
    first = next(iter(runs.values()))
    plot_line(ax, first.t, first["y_d"], color="k", lw=1.6, alpha=0.6, label="$y_d$")
    for label, res in runs.items():
        plot_line(ax, res.t, res["y"], label=f"y, {label}", **_style(label))
    ax.set_xlabel("t [s]")
    ax.set_ylabel("y")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return finish(fig, title)


def errors_figure(runs: Mapping[str, Result], title: str) -> Figure:
    """Tracking errors ``e = y − y_d`` of several runs (P1 Figs. 4, 7, 11, 14)."""
    fig, (ax,) = subplots(1, (7.0, 3.4))
    for label, res in runs.items():
        plot_line(ax, res.t, res["e"], label=label, **_style(label))
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("e")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return finish(fig, title)


def _v_and_u(ax: Any, res: Result, label: str, u_clip: float | None) -> None:
    u = res["u"]
    plot_line(ax, res.t, u, color="0.45", lw=0.9, label=f"u (practical), {label}")
    plot_line(ax, res.t, res["v"], color="tab:red", lw=1.1, label=f"v (saturated), {label}")
    if u_clip is not None and float(abs(u).max()) > u_clip:
        ax.set_ylim(-u_clip, u_clip)
        ax.text(0.01, 0.02, f"u clipped to ±{u_clip:g} (max |u| = {float(abs(u).max()):.3g})",
                transform=ax.transAxes, fontsize=7)
    ax.set_ylabel("u, v")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")


def inputs_figure(runs: Mapping[str, Result], title: str, detail: str | None = None,
                  detail_first: bool = False, u_clip: float | None = None) -> Figure:
    """Applied inputs ``v`` of several runs, and ``v`` with ``u`` of one of them.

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
    fig, axes = subplots(rows, (7.0, 2.9 * rows + 0.5))
    if detail is not None and detail_first:
        axes = axes[::-1]
    ax = axes[0]
    for label, res in runs.items():
        plot_line(ax, res.t, res["v"], label=f"v, {label}", **_style(label))
    ax.set_ylabel("v")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    if detail is not None:
        _v_and_u(axes[1], runs[detail], detail, u_clip)
    for a in axes:
        a.set_xlabel("t [s]")
    return finish(fig, title)


def sweep_figure(v_values: Sequence[float], ours: Mapping[str, Sequence[float]],
                 paper: Mapping[str, Sequence[float]], title: str,
                 unit: str = "N") -> Figure:
    """IAE against ``v_max``: ours (solid, filled) and the paper's (dotted, open) per scheme."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.0, 3.6))
    marks = {"S1": ("o", 8), "S2": ("x", 7), "S3": ("^", 6), "S2-nr": ("d", 6)}
    for label, vals in ours.items():
        st = _style(label)
        mk, ms = marks.get(label, ("o", 6))
        ax.plot(v_values, vals, marker=mk, ms=ms, color=st.get("color"), lw=1.2,
                label=f"{label} ours")
        if label in paper:
            ax.plot(v_values, paper[label], marker="s", mfc="none", ls=":",
                    color=st.get("color"), lw=1.0, label=f"{label} paper")
    ax.set_yscale("log")
    ax.set_xticks(list(v_values))
    ax.set_xlabel(f"v_max [{unit}]")
    ax.set_ylabel("IAE")
    ax.grid(True, alpha=0.3, which="both")
    ax.legend(fontsize=7, ncol=2, loc="best")
    return finish(fig, title)


def save(fig: Figure, path: Path, dpi: int = DPI) -> Path:
    """Write a figure as PNG (zlib level :data:`PNG_COMPRESS_LEVEL`) and release it.

    Released means closed, or, inside :func:`recycling` and for a figure of
    :func:`subplots`, returned to the pool: the figure must not be used after this call.
    """
    write_with(path, lambda fh: fig.savefig(fh, format="png", dpi=dpi,
                                            pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL}))
    pooled = getattr(fig, "_dynsurf_pool", None)
    if _POOL is not None and pooled is not None:
        key, axes = pooled
        _POOL.setdefault(key, []).append((fig, axes))
    else:
        pyplot().close(fig)
    return path
