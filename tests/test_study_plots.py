"""Figures of the studies: min/max decimation and recycled figures."""

from __future__ import annotations

import io

import numpy as np
import pytest

from dynsurf import study_plots as sp
from dynsurf.results.result import Result


def _bin_extrema(t, x, bins):
    """Per time bin (same edges as extrema_indices): (min, max), from all samples."""
    b = np.clip(((t - t[0]) * (bins / (t[-1] - t[0]))).astype(np.int64), 0, bins - 1)
    return {k: (x[b == k].min(), x[b == k].max()) for k in np.unique(b)}


def _series(n=200_001, seed=0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 20.0, n)
    x = np.sin(t) + 0.01 * rng.standard_normal(n)
    x[rng.integers(0, n, 25)] += rng.choice([-5.0, 5.0], 25)  # one-sample spikes
    return t, x


def test_extrema_indices_keep_every_bins_minimum_and_maximum():
    t, x = _series()
    bins = 700
    idx = sp.extrema_indices(t, [x], bins)
    assert idx.size <= 2 * bins + 2
    assert idx[0] == 0 and idx[-1] == t.size - 1 and np.all(np.diff(idx) > 0)
    assert _bin_extrema(t[idx], x[idx], bins) == _bin_extrema(t, x, bins)
    assert x[idx].max() == x.max() and x[idx].min() == x.min()  # every spike survives
    # plain striding to the same number of points loses most spikes
    k = t.size // idx.size
    assert x[::k].max() < x.max() or x[::k].min() > x.min()


def test_decimating_twice_changes_nothing_and_short_series_stay_whole():
    t, x = _series()
    idx = sp.extrema_indices(t, [x], 500)
    again = sp.extrema_indices(t[idx], [x[idx]], 500)
    assert np.array_equal(idx[again], idx)
    short = np.linspace(0.0, 1.0, 50)
    assert np.array_equal(sp.extrema_indices(short, [short], 500), np.arange(50))


def test_a_nan_gap_stays_a_gap():
    t, x = _series(20_001)
    x[5000:5003] = np.nan
    idx = sp.extrema_indices(t, [x], 100)
    assert np.isnan(x[idx]).any()


def test_figure_series_keeps_aligned_samples_and_each_columns_extrema():
    t, x = _series()
    y = np.cos(3 * t)
    z = np.zeros_like(t)
    res = Result(t=t, data=np.column_stack([x, y, z]), names=["x", "y", "z"],
                 scenario={}, settings={"dt": 1e-4}, acc={"x": np.zeros(8)})
    fs = sp.figure_series(res, ["y", "x"], bins=300)
    assert fs.names == ["y", "x"] and fs.acc == {}
    assert fs.settings["decimated_for_figures"] == 300 and fs.settings["dt"] == 1e-4
    rows = np.searchsorted(t, fs.t)
    assert np.array_equal(t[rows], fs.t)  # every kept sample is a sample of the run
    assert np.array_equal(fs["x"], x[rows]) and np.array_equal(fs["y"], y[rows])
    assert t.size > 10 * fs.t.size
    for name, col in (("x", x), ("y", y)):
        assert _bin_extrema(fs.t, fs[name], 300) == _bin_extrema(t, col, 300)


def _run(seed: float, n: int = 30_001) -> Result:
    t = np.linspace(0.0, 10.0, n)
    yd = np.sin(t + seed)
    y = yd + 0.2 * np.exp(-t) * np.cos(5 * t)
    v = np.clip(40 * (yd - y) + seed, -1.0, 1.0)
    u = 50 * np.sin(7 * t) * (1 + seed)
    data = np.column_stack([y, yd, y - yd, u, v])
    return Result(t=t, data=data, names=["y", "y_d", "e", "u", "v"], scenario={},
                  settings={})


def _pixels(fig) -> np.ndarray:
    from PIL import Image

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=60)
    return np.asarray(Image.open(buf).convert("RGB"))


@pytest.mark.parametrize("draw", [
    lambda runs: sp.tracking_figure(runs, "tracking"),
    lambda runs: sp.errors_figure(runs, "errors"),
    lambda runs: sp.inputs_figure(runs, "inputs", detail="S1", detail_first=True, u_clip=20.0),
])
def test_a_recycled_figure_draws_the_same_pixels_as_a_fresh_one(draw, tmp_path):
    first = {"S1": _run(0.0), "S2": _run(0.5), "S3": _run(1.0), "A": _run(0.2)}
    # fewer runs (no line may survive), one without a style (the colour cycle must restart)
    second = {"S1": _run(2.0), "B": _run(2.5)}
    fresh = _pixels(draw(second))
    with sp.recycling():
        fig_a = draw(first)
        sp.save(fig_a, tmp_path / "a.png")
        fig_b = draw(second)
        assert fig_b is fig_a  # the saved figure was reused, not a new one
        assert np.array_equal(_pixels(fig_b), fresh)
        sp.save(fig_b, tmp_path / "b.png")
    assert not sp.pyplot().fignum_exists(fig_a.number)  # pooled figures closed at the end
    assert (tmp_path / "b.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_without_recycling_save_closes_the_figure(tmp_path):
    fig = sp.errors_figure({"S1": _run(0.0)}, "errors")
    sp.save(fig, tmp_path / "e.png")
    assert not sp.pyplot().fignum_exists(fig.number)
    fig2 = sp.errors_figure({"S1": _run(0.0)}, "errors")
    assert fig2 is not fig
    sp.pyplot().close(fig2)
