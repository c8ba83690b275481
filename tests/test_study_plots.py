"""Figures of the studies: min/max decimation and recycled figures."""

from __future__ import annotations

import io
import os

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
    lambda runs: sp.sweep_figure([10.0, 14.0], {"S1": [0.1, 0.2]}, {"S1": [0.15, 0.3]}, "sw"),
])
def test_a_recycled_figure_draws_the_same_pixels_as_a_fresh_one(draw, tmp_path):
    first = {"S1": _run(0.0), "S2": _run(0.5), "S3": _run(1.0), "A": _run(0.2)}
    # fewer runs (no line may survive), one without a style (the colour cycle must restart)
    second = {"S1": _run(2.0), "B": _run(2.5)}
    fresh = _pixels(draw(second))
    with sp.recycling():
        fig_a = draw(first)
        sp.save(fig_a, tmp_path / "a.png")
        assert sp.pooled() == 1
        fig_b = draw(second)
        assert fig_b is fig_a  # the saved figure was reused, not a new one
        assert np.array_equal(_pixels(fig_b), fresh)
        sp.save(fig_b, tmp_path / "b.png")
    assert sp.pooled() == 0  # the pool is emptied at the end
    assert (tmp_path / "b.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _mimo(seed: float, n: int = 20_001, violate: bool = False) -> Result:
    t = np.linspace(0.0, 5.0, n)
    cols, names = [], []
    for j in (1, 2):
        rho = 9.0 * np.exp(-2.0 * t) + 0.3
        e = 0.5 * rho * np.cos(3 * t + seed + j)
        if violate and j == 2:
            e = e + 0.6 * t
        lower, upper = -0.5 * rho, rho
        margin = np.minimum(e - lower, upper - e)
        v = np.sin(5 * t)
        for name, x in (("y", e), ("y_d", 0 * t), ("e", e), ("lower", lower),
                        ("upper", upper), ("margin", margin), ("v", v), ("u", 3 * v)):
            cols.append(x)
            names.append(f"{name}{j}")
    return Result(t=t, data=np.column_stack(cols), names=names, scenario={}, settings={})


@pytest.mark.parametrize("draw", [
    lambda r: sp.mimo_outputs_figure(r["on"], "outputs"),
    lambda r: sp.mimo_errors_figure(r["on"], "errors"),
    lambda r: sp.mimo_inputs_figure(r["on"], "inputs"),
    lambda r: sp.ppc_comparison_figure(r["on"], r["off"], "ppc"),
])
def test_mimo_figures_recycle_to_the_same_pixels(draw, tmp_path):
    a = {"on": _mimo(0.0), "off": _mimo(0.3, violate=True)}
    b = {"on": _mimo(1.0, violate=True), "off": _mimo(1.5)}
    fresh = _pixels(draw(b))
    with sp.recycling():
        fig = draw(a)
        sp.save(fig, tmp_path / "a.png")
        again = draw(b)
        assert again is fig
        assert np.array_equal(_pixels(again), fresh)


def test_errors_figure_draws_each_bounds_distance_on_a_log_axis():
    fig = sp.mimo_errors_figure(_mimo(0.0, violate=True), "errors")
    left, right = fig.axes[0], fig.axes[1]
    assert left.get_yscale() == "linear" and right.get_yscale() == "log"
    # the steady-state distance (0.3 to 0.45 here) is within the right axis' range
    lo, hi = right.get_ylim()
    assert lo < 0.3 and hi > 5
    # subsystem 2 leaves its upper bound: its distance panel marks it
    notes = [t.get_text() for t in fig.axes[3].texts]
    assert any("upper bound violated at t =" in n for n in notes), notes


def test_inputs_figure_shows_each_runs_saturation_limits():
    runs = {"S1": _run(0.0), "S2": _run(0.5)}
    for res, vmax in zip(runs.values(), (75.0, 294.0), strict=True):
        res.scenario = {"actuator": {"type": "saturation", "v_max": vmax, "v_min": None}}
    fig = sp.inputs_figure(runs, "inputs")
    flat = [np.asarray(line.get_ydata(), dtype=float) for line in fig.axes[0].lines]
    levels = sorted({float(y[0]) for y in flat if y.size == 2 and y[0] == y[1]})
    assert levels == [-294.0, -75.0, 75.0, 294.0]
    labels = fig.axes[0].get_legend_handles_labels()[1]
    assert "±v_max = 75 (S1)" in labels and "±v_max = 294 (S2)" in labels


@pytest.mark.parametrize("fmt, magic", [("png", b"\x89PNG"), ("svg", b"<?xml"),
                                        ("pdf", b"%PDF")])
def test_save_writes_the_requested_format(fmt, magic, tmp_path):
    path = sp.save(sp.errors_figure({"S1": _run(0.0)}, "errors"), tmp_path / "e.png", fmt=fmt)
    assert path == tmp_path / f"e.{fmt}"
    assert path.read_bytes()[: len(magic)] == magic
    if fmt != "png":  # vector files carry no date: the same figure writes the same bytes
        again = sp.save(sp.errors_figure({"S1": _run(0.0)}, "errors"), tmp_path / "f", fmt=fmt)
        assert again.read_bytes() == path.read_bytes()


def test_png_files_are_300_dpi(tmp_path):
    from PIL import Image

    path = sp.save(sp.errors_figure({"S1": _run(0.0)}, "errors"), tmp_path / "e.png")
    with Image.open(path) as im:
        assert round(im.info["dpi"][0]) == sp.DPI == 300
        assert im.size[0] >= 7.5 * 300 * 0.9


def test_save_refuses_an_unknown_format(tmp_path):
    with pytest.raises(ValueError, match="one of png, svg, pdf.*'jpg'"):
        sp.save(sp.errors_figure({"S1": _run(0.0)}, "errors"), tmp_path / "e", fmt="jpg")


def test_study_figures_do_not_touch_pyplot_or_the_backend(tmp_path):
    import subprocess
    import sys

    code = ("import sys, matplotlib; import numpy as np; "
            "from dynsurf import study_plots as sp; from dynsurf.results.result import Result; "
            "t = np.linspace(0, 1, 100); "
            "r = Result(t=t, data=np.column_stack([t, t, 0*t, t, t]), "
            "names=['y', 'y_d', 'e', 'u', 'v'], scenario={}, settings={}); "
            "sp.save(sp.tracking_figure({'S1': r}, 'x'), __import__('pathlib').Path(sys.argv[1])); "
            "print('matplotlib.pyplot' in sys.modules, matplotlib.rcParams._get('backend'))")
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "f.png")],
                         capture_output=True, text=True, check=True).stdout.split()
    assert out[0] == "False"  # pyplot never imported
    assert (tmp_path / "f.png").stat().st_size > 1000


def test_the_studies_write_their_figures_in_the_requested_format(tmp_path):
    import inspect

    from dynsurf.studies import chen2016, liu2016

    for mod in (chen2016, liu2016):  # what `dynsurf reproduce --format` passes on
        assert inspect.signature(mod.reproduce).parameters["fmt"].default == "png"
        assert inspect.signature(mod.figures).parameters["fmt"].default == "png"
    runs = {"liu2016": _mimo(0.0), "liu2016-noppc": _mimo(0.4, violate=True)}
    files = liu2016.figures(runs, tmp_path, fmt="svg")
    assert sorted(f.name for f in files) == sorted(
        [f"{s}_{k}.svg" for s in runs for k in ("outputs", "errors", "inputs")]
        + ["liu2016_ppc_vs_noppc.svg"])
    assert all(f.read_bytes()[:5] == b"<?xml" for f in files)
    assert not list(tmp_path.glob("*.png"))


def test_sweep_figure_labels_units():
    fig = sp.sweep_figure([10.0, 14.0], {"S1": [0.1, 0.2]}, {}, "sweep", unit="N",
                          iae_unit="m·s")
    ax = fig.axes[0]
    assert ax.get_xlabel() == "v_max [N]" and ax.get_ylabel() == "IAE [m·s]"
    assert ax.get_yscale() == "log"


# ----------------------------------------------------------------------------- figure groups
def _figure_tasks(tmp_path, fail_at: int | None = None):
    """Six figure tasks of three shapes over two keys (a study's cases), dpi kept low."""
    from pathlib import Path

    runs = [{"S1": _run(0.1 * k, 3_001), "S2": _run(0.3 + 0.1 * k, 3_001)} for k in range(3)]
    draws = [lambda r: sp.tracking_figure(r, "tracking"), lambda r: sp.errors_figure(r, "e")]
    tasks, keys = [], []
    for k, r in enumerate(runs):
        for draw in draws:
            i = len(tasks)

            def task(r=r, draw=draw, i=i) -> Path:
                if i == fail_at:
                    raise ValueError(f"figure {i} cannot be drawn")
                (tmp_path / f"pid{i}").write_text(str(os.getpid()))  # where it was drawn
                return sp.save(draw(r), tmp_path / f"f{i}.png", dpi=40)

            tasks.append(task)
            keys.append(f"case{k % 2}")
    return tasks, keys


def test_figure_groups_deal_keys_round_robin():
    from dynsurf.studies.common import figure_groups

    keys = ["a", "a", "b", "c", "c", "b"]
    assert figure_groups(keys, 2) == [[0, 1, 3, 4], [2, 5]]
    assert figure_groups(keys, 1) == [[0, 1, 2, 3, 4, 5]]
    assert figure_groups(keys, 8) == [[0, 1], [2, 5], [3, 4]]


def test_figures_drawn_in_parallel_are_the_same_files_in_the_same_order(tmp_path):
    from dynsurf.studies.common import can_fork, draw_figures, figure_groups

    (tmp_path / "one").mkdir()
    (tmp_path / "two").mkdir()
    tasks1, keys = _figure_tasks(tmp_path / "one")
    tasks2, _ = _figure_tasks(tmp_path / "two")
    alone = draw_figures(tasks1, keys, 1)
    groups = figure_groups(keys, 2)
    assert len(groups) == 2
    both = draw_figures(tasks2, keys, 2)
    assert [p.name for p in alone] == [p.name for p in both] == [f"f{i}.png" for i in range(6)]
    for a, b in zip(alone, both, strict=True):
        assert a.read_bytes() == b.read_bytes()
    pids = [int((tmp_path / d / f"pid{i}").read_text()) for d in ("one", "two")
            for i in range(6)]
    assert set(pids[:6]) == {os.getpid()}  # one worker: drawn here
    if can_fork():  # two workers: two other processes, each drawing one group
        assert len(set(pids[6:])) == 2 and os.getpid() not in pids[6:]
        assert len({pids[6 + i] for i in groups[0]}) == 1


def test_a_figure_that_fails_in_a_worker_fails_the_call(tmp_path):
    from dynsurf.studies.common import draw_figures

    tasks, keys = _figure_tasks(tmp_path, fail_at=3)
    with pytest.raises(ValueError, match="figure 3 cannot be drawn"):
        draw_figures(tasks, keys, 2)
