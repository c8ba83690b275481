"""Result.plot and the signal reference: units, limits, bounds, the user's matplotlib state."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import dynsurf as ds
from dynsurf.loops import chen2016_pack, liu2016_pack
from dynsurf.loops import signal_info as si
from dynsurf.results.result import Result
from dynsurf.scenarios.loader import ScenarioError, scenario_dict

ROOT = Path(__file__).resolve().parents[1]
SIGNALS_MD = ROOT / "docs" / "reference" / "signals.md"


# ----------------------------------------------------------------------------- signal tables
@pytest.mark.parametrize("n", [2, 3, 4, 6])
def test_every_recorded_p1_signal_has_an_entry(n):
    states = [f"q{i}" for i in range(n)]
    for name in chen2016_pack.signal_names(n, states):
        info, _ = si.lookup("chen2016", name, states)  # raises for a signal without entry
        assert info.meaning and info.eq


@pytest.mark.parametrize("orders, nets", [([2, 2, 2], [[1, 2], [2], []]), ([3], [[1, 2, 3]]),
                                          ([2, 4], [[2], [1, 3, 4]])])
def test_every_recorded_p2_signal_has_an_entry(orders, nets):
    states = [f"p{j}_{i}" for j, n in enumerate(orders, 1) for i in range(1, n + 1)]
    default = [f"x{j}_{i}" for j, n in enumerate(orders, 1) for i in range(1, n + 1)]
    for st, known in ((None, default), (states, states)):
        for name in liu2016_pack.signal_names(orders, nets, st):
            info, _ = si.lookup("liu2016", name, known)
            assert info.meaning and info.eq


def test_every_table_entry_is_recorded_by_its_family():
    """No stale entry: each pattern matches a signal the family records."""
    p1 = chen2016_pack.signal_names(4, ["q"])
    p2 = liu2016_pack.signal_names([3, 2], [[1, 2, 3], [1]], ["a", "b", "c", "d", "e"])
    for family, names, states in (("chen2016", p1, ["q"]),
                                  ("liu2016", p2, ["a", "b", "c", "d", "e"])):
        used = {si.lookup(family, n, states)[0].pattern for n in names}
        assert used == {i.pattern for i in si.FAMILIES[family]}


def test_an_unknown_signal_is_a_one_line_error():
    with pytest.raises(KeyError, match="chen2016 records no signal 'nope'"):
        si.lookup("chen2016", "nope")


def test_the_committed_signal_reference_is_generated_from_the_tables():
    assert SIGNALS_MD.read_text(encoding="utf-8") == si.markdown(), (
        "docs/reference/signals.md is out of date: run "
        "`python -m dynsurf.loops.signal_info --markdown > docs/reference/signals.md`")


def test_the_module_prints_the_reference():
    out = subprocess.run([sys.executable, "-m", "dynsurf.loops.signal_info", "--markdown"],
                         capture_output=True, text=True, check=True).stdout
    assert out == si.markdown()
    for info in si.CHEN2016 + si.LIU2016:
        assert f"`{info.pattern}`" in out


# ----------------------------------------------------------------------------- units
def test_units_follow_the_scenarios_plant_units():
    smd = scenario_dict(ds.scenario("chen2016/smd-case1"))
    fj = scenario_dict(ds.scenario("chen2016/fj-step"))
    assert [si.unit_of(smd, n) for n in ("y", "e", "v", "yd_dot", "int_e", "s2", "x2")] == [
        "m", "m", "N", "m/s", "m·s", "m/s", "m/s"]
    assert [si.unit_of(fj, n) for n in ("u", "z3", "beta4", "theta_dot")] == [
        "N·m", "rad/s²", "rad/s³", "rad/s"]
    assert si.label(fj, "y") == "y [rad]"


def test_p2_units_per_subsystem_and_dimensionless_step_one():
    sc = ds.scenario("liu2016/mimo3").with_(**{"plant.units": {
        "x1_1": "m", "x1_2": "m/s", "u1": "N", "x2_1": "rad", "x2_2": "rad/s"}})
    d = scenario_dict(sc)
    got = {n: si.unit_of(d, n) for n in ("e1", "r1", "h1", "v1", "s1_1", "s1_2", "nn1_1",
                                         "xc_dot2_2", "rel_margin1", "t_min_margin3", "e3")}
    assert got == {"e1": "m", "r1": "1/m", "h1": "m/s", "v1": "N", "s1_1": "", "s1_2": "m/s",
                   "nn1_1": "m/s", "xc_dot2_2": "rad/s²", "rel_margin1": "",
                   "t_min_margin3": "s", "e3": None}
    assert si.label(d, "e3") == "e3"  # no unit given: no brackets


def test_plant_units_are_validated():
    sc = ds.scenario("chen2016/smd-case1")
    with pytest.raises(ScenarioError, match=r"plant\.units: 'x9' is not a quantity of the "
                                            r"plant \(allowed: t, x1, x2, v\)"):
        sc.with_(**{"plant.units": {"x9": "m"}})
    with pytest.raises(ScenarioError, match=r"plant\.units\.x1"):
        sc.with_(**{"plant.units": {"x1": "m\n"}})
    assert sc.with_(**{"plant.units": {}}).plant.units == {}


def test_shipped_scenarios_carry_units():
    assert ds.scenario("chen2016/smd-case1").plant.units == {"x1": "m", "x2": "m/s",
                                                             "v": "N", "t": "s"}
    fj = ds.scenario("chen2016/fj-trapezoid").plant.units
    assert fj["q"] == "rad" and fj["v"] == "N·m"


# ----------------------------------------------------------------------------- Result.plot
@pytest.fixture(scope="module")
def smd() -> Result:
    return ds.simulate(ds.scenario("chen2016/smd-case1").with_(**{"simulation.t_final": 2.0}))


def _limit_levels(ax) -> list[float]:
    flat = [np.asarray(line.get_ydata(), dtype=float) for line in ax.lines]
    return sorted({float(y[0]) for y in flat if y.size == 2 and y[0] == y[1]})


def test_plot_labels_units_and_draws_the_saturation_limits(smd):
    fig = smd.plot()
    ylabels = [a.get_ylabel() for a in fig.axes]
    assert ylabels == ["y [m]", "e [m]", "u, v [N]"]
    assert fig.axes[-1].get_xlabel() == "t [s]"
    vmax = smd.scenario["actuator"]["v_max"]
    assert _limit_levels(fig.axes[2]) == [-vmax, vmax]
    labels = fig.axes[2].get_legend_handles_labels()[1]
    assert labels == ["u (controller output)", "v (actuator output)", f"±v_max = {vmax:g}"]


def test_legends_lie_outside_the_data_area(smd):
    fig = smd.plot("y", "u")
    fig.draw_without_rendering()
    for ax in fig.axes:
        box = ax.get_legend().get_window_extent()
        assert box.x0 >= ax.get_window_extent().x1  # to the right of the axis
        assert box.x1 <= fig.bbox.x1  # and inside the figure


def test_plot_of_an_unknown_signal_is_an_error_naming_the_available_ones(smd):
    with pytest.raises(ValueError, match=r"unknown signal 'typo'; available: y, y_d") as err:
        smd.plot("typo")
    assert "\n" not in str(err.value)


def test_plot_into_the_users_axes(smd):
    from matplotlib.figure import Figure

    fig = Figure()
    ax1, ax2 = fig.subplots(2, 1)
    assert smd.plot("y", "e", ax=[ax1, ax2]) is fig
    assert ax1.get_ylabel() == "y [m]" and ax2.get_ylabel() == "e [m]"
    one = Figure().subplots()
    assert smd.plot("e", ax=one) is one.figure and one.get_ylabel() == "e [m]"
    with pytest.raises(ValueError, match="one axis, or one per signal"):
        smd.plot("y", "e", "u", ax=[ax1, ax2])


def test_plot_writes_vector_formats(smd, tmp_path):
    fig = smd.plot()
    fig.savefig(tmp_path / "p.svg")
    fig.savefig(tmp_path / "p.pdf")
    assert (tmp_path / "p.svg").read_bytes()[:5] == b"<?xml"
    assert (tmp_path / "p.pdf").read_bytes()[:4] == b"%PDF"


def test_plot_leaves_the_users_matplotlib_state_alone(tmp_path):
    """The backend, rcParams and pyplot's figures are as before ``res.plot()``."""
    code = """
import sys, matplotlib
matplotlib.use("svg")  # the user's choice, which plotting must not switch
before = (matplotlib.get_backend(), dict(matplotlib.rcParams))
import dynsurf as ds
res = ds.simulate(ds.scenario("chen2016/smd-case1").with_(**{"simulation.t_final": 0.05}))
fig = res.plot()
fig.savefig(sys.argv[1])
after = (matplotlib.get_backend(), dict(matplotlib.rcParams))
assert before == after, (before[0], after[0])
assert "matplotlib.pyplot" not in sys.modules  # no pyplot when the user has none
import matplotlib.pyplot as plt
fig2 = res.plot("y")
assert plt.get_fignums() and plt.gcf() is fig2  # pyplot in use: the figure is pyplot's
assert matplotlib.get_backend() == before[0]
print("ok")
"""
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "p.png")],
                         capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr
    assert (tmp_path / "p.png").stat().st_size > 1000


def test_mimo_plot_draws_bounds_and_a_log_margin():
    t = np.linspace(0.0, 2.0, 401)
    rho = 5.0 * np.exp(-3 * t) + 0.2
    e = 0.3 * rho
    cols = {"y1": e, "y_d1": 0 * t, "e1": e, "lower1": -0.5 * rho, "upper1": rho,
            "margin1": np.minimum(e + 0.5 * rho, rho - e), "v1": np.sin(t), "u1": 3 * np.sin(t)}
    res = Result(t=t, data=np.column_stack(list(cols.values())), names=list(cols),
                 scenario={"controller": {"type": "liu2016"},
                           "actuator": {"type": "backlash_hysteresis"}}, settings={})
    fig = res.plot("e1", "margin1", "v1")
    e_ax, m_ax, v_ax = fig.axes
    assert len(e_ax.lines) == 3  # e1 and both bounds
    assert m_ax.get_yscale() == "log"
    assert v_ax.get_legend_handles_labels()[1] == ["v1 (controller output)",
                                                   "u1 (hysteresis output)"]


def test_an_input_far_beyond_the_saturation_is_clipped_with_a_note():
    t = np.linspace(0.0, 1.0, 201)
    u = np.where(np.abs(t - 0.5) < 0.01, 1e5, np.sin(t))  # a trapezoid corner
    v = np.clip(u, -14.0, 14.0)
    res = Result(t=t, data=np.column_stack([0 * t, 0 * t, 0 * t, u, v]),
                 names=["y", "y_d", "e", "u", "v"], settings={},
                 scenario={"actuator": {"type": "saturation", "v_max": 14.0}})
    ax = res.plot("u").axes[0]
    assert ax.get_ylim() == (-56.0, 56.0)
    assert any("u clipped to ±56 (max |u| = 1e+05)" in t.get_text() for t in ax.texts)


def test_the_actuator_output_is_named_by_the_chain():
    from dynsurf import plots

    one = {"actuator": {"type": "backlash_hysteresis"}}
    chain = {"actuator": [{"type": "backlash_hysteresis"}, {"type": "saturation", "v_max": 1}]}
    assert plots.actuator_name(one) == "hysteresis output"
    assert plots.actuator_name(chain) == "actuator output"
    assert plots.saturation_limits(chain) == (-1.0, 1.0)
    per_channel = {"actuator": {"type": "saturation", "v_max": [30.0, 36.0], "v_min": None}}
    assert plots.saturation_limits(per_channel, 1) == (-36.0, 36.0)
    assert plots.saturation_limits(one) is None
