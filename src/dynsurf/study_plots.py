"""Figures of the paper studies, drawn in the style of the papers' own figures.

Every function takes already computed :class:`~dynsurf.results.Result` objects (or plain
numbers) and returns a matplotlib figure; nothing here simulates or computes a metric.  The
Agg backend is selected before pyplot is imported, so no display is ever needed.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

    from dynsurf.results.result import Result

#: Line styles per scheme label, so a scheme looks the same in every figure.
STYLES: dict[str, dict[str, Any]] = {
    "S1": {"color": "tab:red", "ls": "-"},
    "S2": {"color": "tab:blue", "ls": "--"},
    "S2-nr": {"color": "tab:cyan", "ls": "-."},
    "S3": {"color": "tab:green", "ls": ":"},
}


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _style(label: str) -> dict[str, Any]:
    return dict(STYLES.get(label.split(" ")[0], {}), lw=1.1)


def _finish(fig: Figure, title: str) -> Figure:
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return fig


def tracking_figure(runs: Mapping[str, Result], title: str) -> Figure:
    """Reference and outputs of several runs on one axis (P1 Figs. 3, 6, 10, 13)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.0, 3.4))
    first = next(iter(runs.values()))
    ax.plot(first.t, first["y_d"], color="k", lw=1.6, alpha=0.6, label="$y_d$")
    for label, res in runs.items():
        ax.plot(res.t, res["y"], label=f"y, {label}", **_style(label))
    ax.set_xlabel("t [s]")
    ax.set_ylabel("y")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return _finish(fig, title)


def errors_figure(runs: Mapping[str, Result], title: str) -> Figure:
    """Tracking errors ``e = y − y_d`` of several runs (P1 Figs. 4, 7, 11, 14)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.0, 3.4))
    for label, res in runs.items():
        ax.plot(res.t, res["e"], label=label, **_style(label))
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("e")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return _finish(fig, title)


def _v_and_u(ax: Any, res: Result, label: str, u_clip: float | None) -> None:
    u = res["u"]
    ax.plot(res.t, u, color="0.45", lw=0.9, label=f"u (practical), {label}")
    ax.plot(res.t, res["v"], color="tab:red", lw=1.1, label=f"v (saturated), {label}")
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
    plt = _pyplot()
    rows = 2 if detail is not None else 1
    fig, axes = plt.subplots(rows, 1, figsize=(7.0, 2.9 * rows + 0.5), sharex=True,
                             squeeze=False)
    axes = list(axes[:, 0])
    if detail is not None and detail_first:
        axes = axes[::-1]
    ax = axes[0]
    for label, res in runs.items():
        ax.plot(res.t, res["v"], label=f"v, {label}", **_style(label))
    ax.set_ylabel("v")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    if detail is not None:
        _v_and_u(axes[1], runs[detail], detail, u_clip)
    for a in axes:
        a.set_xlabel("t [s]")
    return _finish(fig, title)


def sweep_figure(v_values: Sequence[float], ours: Mapping[str, Sequence[float]],
                 paper: Mapping[str, Sequence[float]], title: str,
                 unit: str = "N") -> Figure:
    """IAE against ``v_max``: ours (solid, filled) and the paper's (dotted, open) per scheme."""
    plt = _pyplot()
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
    return _finish(fig, title)


def save(fig: Figure, path: Path, dpi: int = 110) -> Path:
    """Write a figure as PNG and release its memory."""
    plt = _pyplot()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
