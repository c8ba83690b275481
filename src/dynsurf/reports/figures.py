"""Figures of a report as inline SVG, drawn by the library's own figure functions.

Every figure is drawn from the series an output folder stored (``runs/*.csv``), decimated to
:data:`REPORT_BINS` time bins (each bin keeps its extremes,
:func:`dynsurf.study_plots.figure_series`), by the public functions of
:mod:`dynsurf.study_plots` and :mod:`dynsurf.plots`, then written to an SVG string.  Figures
drawn on a :class:`matplotlib.figure.Figure` of our own never touch pyplot; a figure that a
study-plot function created through pyplot is closed once written, so nothing is left open.

Inline SVG elements share one id space in an HTML page, so every id of a figure (and every
reference to one) is prefixed with the figure's own id: ids never collide between figures.
Each figure is written with a fixed ``svg.hashsalt`` (matplotlib derives the ids of clip
paths and markers from it), so the same folder gives the same file.
"""

from __future__ import annotations

import io
import re
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure as MplFigure

    from dynsurf.results.result import Result

#: Time bins a reported series is decimated to: enough for a figure a page wide, and it
#: keeps the page's size to a few MB for a whole reproduction.
REPORT_BINS = 500

_PROLOG = re.compile(r"^.*?(?=<svg\b)", re.S)
#: An id and the references to one: ``id="x"``, ``url(#x)``, ``href="#x"``.
_IDS = re.compile(r'(\bid="|url\(#|href="#)([^")]+)')
_SIZE = re.compile(r'(<svg\b[^>]*?)\s(width|height)="[^"]*"')


def svg_of(fig: MplFigure, uid: str, label: str = "") -> str:
    """The ``<svg>`` element of a matplotlib figure, ready to inline; the figure is released.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        A drawn figure.  When pyplot manages it (it was made by ``pyplot.subplots``), it is
        closed afterwards; a figure of our own is left to the garbage collector.
    uid : str
        Unique per figure of a page: salts the ids inside the SVG.
    label : str
        Accessible name of the figure (``aria-label``).

    Returns
    -------
    str
        The ``<svg …>…</svg>`` element without XML prolog or fixed size (it scales with
        the page: only its ``viewBox`` stays).
    """
    import matplotlib

    buf = io.StringIO()
    try:
        with matplotlib.rc_context({"svg.fonttype": "none", "svg.hashsalt": uid}):
            fig.savefig(buf, format="svg", metadata={"Date": None})
    finally:
        release(fig)
    text = _PROLOG.sub("", buf.getvalue(), count=1)
    text = _IDS.sub(lambda m: f"{m.group(1)}{uid}-{m.group(2)}", text)
    for _ in range(2):
        text = _SIZE.sub(r"\1", text, count=1)
    from html import escape

    attrs = f' class="plot" role="img" aria-label="{escape(label, quote=True)}"'
    return text.replace("<svg", "<svg" + attrs, 1).strip()


def release(fig: Any) -> None:
    """Close ``fig`` if pyplot manages it (figures of our own need nothing)."""
    manager = getattr(getattr(fig, "canvas", None), "manager", None)
    if manager is not None:
        import matplotlib.pyplot as plt

        plt.close(fig)


def new_figure(rows: int, width: float = 7.0, row_height: float = 2.1) -> tuple[Any, list[Any]]:
    """A :class:`matplotlib.figure.Figure` (not pyplot's) with ``rows`` stacked axes."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, row_height * rows + 0.7))
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    return fig, list(axes)


def decimated(res: Result, names: Sequence[str]) -> Result:
    """``res`` reduced to ``names`` (those it has) and :data:`REPORT_BINS` bins."""
    from dynsurf.study_plots import figure_series

    have = [n for n in names if n in res.names]
    return figure_series(res, have, bins=REPORT_BINS)


def signals_figure(res: Result, panels: Sequence[Sequence[str]], title: str,
                   ylabels: Sequence[str] | None = None) -> MplFigure:
    """One axis per panel, each drawing its signals with :func:`dynsurf.plots.plot_result`.

    Parameters
    ----------
    res : Result
        The run (decimated here).
    panels : sequence of sequence of str
        The signals of each axis; signals the run lacks are left out.
    title : str
        Figure title.
    ylabels : sequence of str, optional
        Label of each axis' vertical axis (default: its first signal).
    """
    from dynsurf.plots import plot_result

    panels = [[n for n in p if n in res.names] for p in panels]
    panels = [p for p in panels if p]
    drawn = [n for p in panels for n in p]
    drawn += [m for n, m in (("y", "y_d"), ("u", "v")) if n in drawn and m not in drawn]
    small = decimated(res, drawn)  # plot_result draws y with y_d and u with v
    fig, axes = new_figure(max(1, len(panels)))
    for k, (ax, names) in enumerate(zip(axes, panels, strict=False)):
        plot_result(small, *names, ax=ax)
        ax.set_ylabel(ylabels[k] if ylabels is not None and k < len(ylabels) else names[0])
        if k < len(axes) - 1:
            ax.set_xlabel("")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return fig
