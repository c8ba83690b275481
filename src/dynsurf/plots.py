"""Figures of results, in one style, without touching the user's matplotlib state.

Everything here draws on :class:`matplotlib.figure.Figure` objects made without pyplot
(:func:`new_figure`), unless the user is already using pyplot, in which case the figure is
made by pyplot so that ``plt.show()`` and notebooks show it.  The backend is never selected
or switched, and the style (:data:`STYLE`) is applied with :func:`matplotlib.rc_context`
(:func:`style`), never by changing the global ``rcParams``.

The pieces a publication figure needs are shared with :mod:`dynsurf.study_plots`: axis labels
with units (from the scenario's ``plant.units``, :mod:`dynsurf.loops.signal_info`), legends
outside the data (:func:`legend_outside`), the actuator's limits on input plots
(:func:`draw_input`), prescribed bounds with the margin on a log scale (:func:`draw_bounds`,
:func:`draw_margin`), and min/max decimation of long series (:func:`plot_line`): the time
axis is cut into :data:`FIGURE_BINS` bins and each bin keeps its first minimum and its first
maximum (and the series its first and last sample).  Unlike plain striding, this keeps every
peak, chattering band and kink a figure can show, and it is idempotent.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any

import numpy as np

from dynsurf.loops.signal_info import label, time_unit

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

    from dynsurf.results.result import Result

#: Time bins per drawn line: at most ``2 * FIGURE_BINS + 2`` points per line, more than the
#: pixel columns of an axis at the resolution the figures are saved with.
FIGURE_BINS = 1500
#: Resolution of saved raster (PNG) files.
DPI = 300
#: Figure formats :func:`savefig` writes.
FORMATS = ("png", "svg", "pdf")
#: zlib level of the PNG files: 1 writes several times faster than the default 6, for files
#: about 8 % larger (measured on the study figures: mostly flat colour, which compresses well
#: either way).
PNG_COMPRESS_LEVEL = 1

#: The rc parameters of every dynsurf figure, applied with ``matplotlib.rc_context``.
STYLE: dict[str, Any] = {
    "font.size": 9.0,
    "axes.titlesize": 9.0,
    "axes.labelsize": 9.0,
    "legend.fontsize": 8.0,
    "xtick.labelsize": 8.0,
    "ytick.labelsize": 8.0,
    "figure.titlesize": 9.0,
    "lines.linewidth": 1.1,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linewidth": 0.6,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "legend.frameon": False,
    "savefig.dpi": DPI,
    "pdf.fonttype": 42,  # TrueType in PDF: text stays text, editable by journals
    "ps.fonttype": 42,
    "svg.fonttype": "path",  # SVG renders the same everywhere, without the fonts installed
    "svg.hashsalt": "dynsurf",  # fixed element ids: the same figure writes the same SVG
}

#: Line colours of the paired signals of one panel.
COLORS = {"main": "tab:blue", "ref": "k", "second": "tab:red", "limit": "0.35",
          "bound": "tab:red"}


@contextmanager
def style() -> Iterator[None]:
    """Within this block, figures are made and saved in the dynsurf style (:data:`STYLE`)."""
    import matplotlib

    with matplotlib.rc_context(STYLE):
        yield


def new_figure(figsize: tuple[float, float]) -> Figure:
    """An empty figure: pyplot's when the user already imported pyplot, else a plain one.

    A plain :class:`matplotlib.figure.Figure` needs no backend and is not kept by pyplot
    (it is freed with its last reference); either way the backend is left as it was.
    """
    if "matplotlib.pyplot" in sys.modules:
        import matplotlib.pyplot as plt

        return plt.figure(figsize=figsize)
    from matplotlib.figure import Figure

    return Figure(figsize=figsize)


def check_format(fmt: str) -> str:
    """``fmt`` if it is a figure format :func:`savefig` writes; a one-line error otherwise."""
    if fmt not in FORMATS:
        raise ValueError(f"figure format must be one of {', '.join(FORMATS)} (got {fmt!r})")
    return fmt


def savefig(fig: Figure, target: Any, fmt: str = "png", dpi: int = DPI) -> None:
    """Write ``fig`` to a path or binary file in the dynsurf style, as PNG, SVG or PDF.

    PNG is written at ``dpi`` with zlib level :data:`PNG_COMPRESS_LEVEL`; SVG and PDF carry
    no creation date (and SVG fixed element ids), so the same figure writes the same bytes.

    Raises
    ------
    ValueError
        ``fmt`` is not one of :data:`FORMATS` (one line naming the allowed ones).
    """
    check_format(fmt)
    opts: dict[str, Any] = {"format": fmt, "dpi": dpi}
    if fmt == "png":
        opts["pil_kwargs"] = {"compress_level": PNG_COMPRESS_LEVEL}
    elif fmt == "svg":
        opts["metadata"] = {"Date": None}
    else:
        opts["metadata"] = {"CreationDate": None, "ModDate": None}
    with style():
        fig.savefig(target, **opts)


# ----------------------------------------------------------------------------- decimation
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


# ----------------------------------------------------------------------------- pieces
def log_axis(ax: Any) -> None:
    """A logarithmic vertical axis whose tick labels are plain numbers (``0.01``, ``5``).

    Minor ticks are labelled when the axis spans little more than a decade (all of them
    below half a decade, those at 2, 3 and 5 up to 1.3 decades), so a narrow range is
    still readable.
    """
    from matplotlib.ticker import FuncFormatter

    def major(v: float, _pos: int | None) -> str:
        return f"{v:g}"

    def minor(v: float, _pos: int | None) -> str:
        lo, hi = sorted(ax.get_ylim())
        if not lo > 0:
            return ""
        span = float(np.log10(hi / lo))
        mant = round(v / 10.0 ** np.floor(np.log10(v) + 1e-9))
        if span <= 0.5 or (span <= 1.3 and mant in (2, 3, 5)):
            return f"{v:g}"
        return ""

    ax.set_yscale("log")
    ax.yaxis.set_major_formatter(FuncFormatter(major))
    ax.yaxis.set_minor_formatter(FuncFormatter(minor))


def title_text(text: str, width: int = 95) -> str:
    """``text`` wrapped onto lines of at most ``width`` characters (figure titles)."""
    import textwrap

    return "\n".join(textwrap.wrap(text, width)) or text


def legend_outside(ax: Any, where: str = "right", **kwargs: Any) -> Any:
    """The axis' legend outside its data area (nothing when no line is labelled).

    ``where = "right"`` puts it to the right of the axis, ``"top"`` above it in one row (for
    a legend that stands for every row of a figure).
    """
    handles, labels = ax.get_legend_handles_labels()
    if not handles:
        return None
    opts: dict[str, Any] = {"frameon": False, "fontsize": STYLE["legend.fontsize"],
                            "handlelength": 1.8, "borderaxespad": 0.0}
    if where == "top":
        opts |= {"loc": "lower left", "bbox_to_anchor": (0.0, 1.03), "ncol": len(handles),
                 "columnspacing": 1.2}
    else:
        opts |= {"loc": "upper left", "bbox_to_anchor": (1.01, 1.0)}
    return ax.legend(handles, labels, **(opts | kwargs))


def time_axis(ax: Any, scenario: Mapping[str, Any]) -> None:
    """Label the time axis with the scenario's time unit."""
    ax.set_xlabel(f"t [{time_unit(scenario)}]")


def _blocks(scenario: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    act = scenario.get("actuator")
    if act is None:
        return []
    return [b for b in (act if isinstance(act, list) else [act]) if isinstance(b, Mapping)]


def _channel(value: Any, channel: int) -> float | None:
    if value is None:
        return None
    if isinstance(value, (list, tuple)):
        return float(value[channel]) if channel < len(value) else None
    return float(value)


def saturation_limits(scenario: Mapping[str, Any], channel: int = 0
                      ) -> tuple[float, float] | None:
    """``(v_min, v_max)`` of the chain's saturation block on ``channel``, or ``None``."""
    for b in _blocks(scenario):
        if b.get("type") in ("saturation", "smooth_saturation"):
            hi = _channel(b.get("v_max"), channel)
            if hi is None:
                return None
            lo = _channel(b.get("v_min"), channel)
            return (-hi if lo is None else lo), hi
    return None


def actuator_name(scenario: Mapping[str, Any]) -> str:
    """What the actuator's output is called: ``"hysteresis output"`` when the chain is one
    backlash-like hysteresis (P2), else ``"actuator output"``."""
    kinds = [b.get("type") for b in _blocks(scenario) if b.get("type") != "none"]
    return "hysteresis output" if kinds == ["backlash_hysteresis"] else "actuator output"


def draw_limits(ax: Any, limits: tuple[float, float] | None, text: str = "v_max") -> None:
    """Dashed lines at the saturation limits (labelled ``±v_max`` when symmetric)."""
    if limits is None:
        return
    lo, hi = limits
    lab = f"±{text} = {hi:g}" if lo == -hi else f"limits {lo:g}, {hi:g}"
    ax.axhline(hi, color=COLORS["limit"], ls=(0, (4, 2)), lw=0.8, label=lab)
    ax.axhline(lo, color=COLORS["limit"], ls=(0, (4, 2)), lw=0.8)


def clip_note(ax: Any, x: np.ndarray, clip: float | None, what: str) -> None:
    """Limit the axis to ``±clip`` when ``|x|`` exceeds it, saying so on the axis."""
    if clip is None:
        return
    peak = float(np.nanmax(np.abs(x))) if x.size else 0.0
    if peak > clip:
        ax.set_ylim(-clip, clip)
        ax.text(0.01, 0.02, f"{what} clipped to ±{clip:g} (max |{what}| = {peak:.3g})",
                transform=ax.transAxes, fontsize=7)


def draw_bounds(ax: Any, t: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                label_text: str = "prescribed bounds") -> None:
    """The prescribed-performance bounds ``ς M`` and ``ς M̄`` (P2 eqs. 5–6), dashed."""
    plot_line(ax, t, upper, color=COLORS["bound"], ls="--", lw=0.9, label=label_text)
    plot_line(ax, t, lower, color=COLORS["bound"], ls="--", lw=0.9)


def bound_distances(e: np.ndarray, lower: np.ndarray, upper: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """``(upper − e, e − lower)``: each bound's distance from the error (≤ 0: violated)."""
    return upper - e, e - lower


def draw_margin(ax: Any, t: np.ndarray, e: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                suffix: str = "") -> None:
    """Each bound's distance from the error on a log axis: the margin PPC keeps.

    A violated bound (distance ≤ 0) leaves a gap in its line and a cross at the first
    violation.
    """
    up, low = bound_distances(e, lower, upper)
    for dist, name, color in ((up, "upper", "tab:purple"), (low, "lower", "tab:green")):
        shown = np.where(dist > 0, dist, np.nan)
        plot_line(ax, t, shown, color=color, lw=1.0, label=f"{name} bound − e{suffix}"
                  if name == "upper" else f"e{suffix} − lower bound")
        mark_violation(ax, t, dist, color, f"{name} bound violated")
    log_axis(ax)


def mark_violation(ax: Any, t: np.ndarray, dist: np.ndarray, color: str, text: str) -> None:
    """A cross and a note at the first sample where ``dist`` is not positive, if any."""
    bad = np.flatnonzero(~(dist > 0))
    if not bad.size:
        return
    k = int(bad[0])
    pos = dist[dist > 0]
    at = float(pos.min()) if pos.size else 1.0
    ax.plot([t[k]], [at], "x", color=color, ms=7, mew=1.5)
    ax.annotate(f"{text} at t = {t[k]:.3g}", (t[k], at), xytext=(4, 4),
                textcoords="offset points", fontsize=7, color=color)


def draw_input(ax: Any, res: Result, control: str, applied: str, channel: int = 0,
               clip: float | None = None, suffix: str = "") -> None:
    """A controller output and the actuator's output, with the saturation limits.

    Parameters
    ----------
    ax : Axes
        Where to draw.
    res : Result
        The run.
    control, applied : str
        The controller's output (P1 ``u``, P2 ``v{j}``) and the actuator's output (P1 ``v``,
        P2 ``u{j}``); a name that is not recorded is skipped.
    channel : int
        Input channel (0-based) whose saturation limits are drawn.
    clip : float, optional
        Limit of the vertical axis when ``|control|`` exceeds it.  Default: four times the
        saturation level when ``|control|`` exceeds it twentyfold (P1's trapezoid corners
        give ``|u|`` four orders above ``v_max``), else none.
    suffix : str
        Appended to the legend labels (e.g. the scheme).
    """
    names = {control: "controller output", applied: actuator_name(res.scenario)}
    colors = {control: "0.45", applied: COLORS["second"]}
    for sig in (control, applied):
        if sig in res.names:
            plot_line(ax, res.t, res[sig], color=colors[sig], lw=0.9 if sig == control else 1.1,
                      label=f"{sig} ({names[sig]}){suffix}")
    limits = saturation_limits(res.scenario, channel)
    draw_limits(ax, limits)
    if control in res.names:
        level = max(abs(limits[0]), abs(limits[1])) if limits is not None else None
        if clip is None and level and float(np.nanmax(np.abs(res[control]))) > 20 * level:
            clip = 4 * level
        clip_note(ax, res[control], clip, control)


# ----------------------------------------------------------------------------- Result.plot
def _panel(ax: Any, res: Result, name: str) -> None:
    """Draw one requested signal with its companions (reference, actuator output, bounds)."""
    sc = res.scenario
    t = res.t
    text = name
    j = name[1:] if name[:1] in "yeuv" and name[1:].isdigit() else ""
    if name == f"y{j}":
        if f"y_d{j}" in res.names:
            plot_line(ax, t, res[f"y_d{j}"], color=COLORS["ref"], lw=1.4, alpha=0.6,
                      label=f"y_d{j} (reference)")
        plot_line(ax, t, res[name], color=COLORS["main"], label=name)
    elif name in ("u", "v") and "e" in res.names:  # P1: u is the controller's, v the actuator's
        draw_input(ax, res, "u", "v")
        text = "u, v"
    elif j and name[0] in "uv":  # P2: v_j the controller's, u_j the hysteresis output
        draw_input(ax, res, f"v{j}", f"u{j}", channel=int(j) - 1)
        text = f"v{j}, u{j}"
    elif j and name[0] == "e" and f"upper{j}" in res.names:
        plot_line(ax, t, res[name], color=COLORS["main"], label=name)
        draw_bounds(ax, t, res[f"lower{j}"], res[f"upper{j}"])
    elif name.startswith("margin") and np.nanmin(res[name]) > 0:
        plot_line(ax, t, res[name], color=COLORS["main"], label=name)
        log_axis(ax)
    else:
        plot_line(ax, t, res[name], color=COLORS["main"], label=name)
        if name == f"e{j}":
            ax.axhline(0.0, color="k", lw=0.5)
    ax.set_ylabel(label(sc, name, text))
    ax.grid(True, alpha=STYLE["grid.alpha"])
    legend_outside(ax)


def plot_result(res: Result, *names: str, ax: Any = None) -> Figure:
    """Draw signals of a run against time, one axis per name.

    ``y`` also draws ``y_d``; ``u`` (or ``v``) draws the controller output ``u``, the actuator
    output ``v`` and the saturation limits ``±v_max``; P2's ``v{j}`` (or ``u{j}``) draws
    ``v_j``, the hysteresis output ``u_j`` and any saturation limits; ``e{j}`` of a run with
    prescribed performance draws the bounds; ``margin{j}`` is drawn on a log axis.  Axis
    labels carry the units of the scenario's ``plant.units``.

    Parameters
    ----------
    res : Result
        The run.
    *names : str
        Recorded signals (checked by :meth:`dynsurf.results.Result.plot`).
    ax : Axes or sequence of Axes, optional
        Draw into these (one axis for every name, or one per name) instead of a new figure.

    Returns
    -------
    matplotlib.figure.Figure
        The figure drawn on (that of ``ax`` when given).
    """
    with style():
        if ax is None:
            fig = new_figure((7.0, 2.0 * len(names) + 0.7))
            axes = list(fig.subplots(len(names), 1, sharex=True, squeeze=False)[:, 0])
            own = True
        else:
            axes = list(ax) if isinstance(ax, (list, tuple, np.ndarray)) else [ax]
            axes = [a for a in np.ravel(np.asarray(axes, dtype=object))]
            if len(axes) == 1:
                axes = axes * len(names)
            elif len(axes) != len(names):
                raise ValueError(f"ax: give one axis, or one per signal ({len(names)}; got "
                                 f"{len(axes)})")
            fig = axes[0].figure
            own = False
        for a, name in zip(axes, names, strict=True):
            _panel(a, res, name)
        time_axis(axes[-1], res.scenario)
        if own:
            title = str(res.scenario.get("scenario", {}).get("name", ""))
            if not res.ok:
                title += f"  ({res.status.message})"
            fig.suptitle(title_text(title))
            fig.tight_layout()
    return fig
