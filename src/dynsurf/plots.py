"""Plots of results (matplotlib, Agg backend-safe)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

    from dynsurf.results.result import Result

_PAIRS = {"y": ("y", "y_d"), "u": ("u", "v")}


def _figure(rows: int, width: float = 7.0) -> tuple[Figure, Any]:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(rows, 1, figsize=(width, 2.2 * rows + 0.6), sharex=True,
                             squeeze=False)
    return fig, axes[:, 0]


def plot_result(res: Result, *names: str, ax: Any = None) -> Figure:
    """One axis per requested name; ``y`` also draws ``y_d`` and ``u`` also ``v``."""
    names = names or tuple(n for n in ("y", "e", "u") if n in res.names)
    if ax is None:
        fig, axes = _figure(len(names))
    else:
        axes = [ax] * len(names)
        fig = ax.figure
    for a, name in zip(axes, names, strict=False):
        for sig in _PAIRS.get(name, (name,)):
            if sig in res.names:
                a.plot(res.t, res[sig], label=sig, lw=1.0)
        a.set_ylabel(name)
        a.grid(True, alpha=0.3)
        a.legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    title = res.scenario.get("scenario", {}).get("name", "")
    if not res.ok:
        title += f"  ({res.status.message})"
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return fig
