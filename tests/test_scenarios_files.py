"""The shipped scenario files: they load, every unknown carries its provenance, and the
paper's published numbers and printed parameters in them are the paper's (spec §1.7, §2, §4).

The numbers hard-coded below are copied from the spec (the paper's tables and parameter
sentences), not computed by dynsurf, so comparing against them is not circular.
"""

from __future__ import annotations

import math
import tomllib
from typing import Any

import pytest

import dynsurf as ds
from conftest import smd_plant
from dynsurf.scenarios.loader import TAGS, resolve

CHEN = ["chen2016/smd-case1", "chen2016/smd-case2", "chen2016/fj-step", "chen2016/fj-trapezoid"]

# spec §1.7, verbatim
TABLES = {
    "chen2016/smd-case1": {
        "S1": (0.0311, 0.0002, 43.3104, 452.2407),
        "S2": (0.1190, 0.0037, 55.4190, 688.8545),
        "S3": (0.1436, 0.0013, 51.0590, 609.4313),
    },
    "chen2016/smd-case2": {
        "S1": (0.0821, 0.0005, 50.9398, 192.0874),
        "S2": (0.4360, 0.0303, 58.3204, 263.9002),
        "S3": (0.5413, 0.0246, 53.8104, 223.3383),
    },
}
SWEEPS = {
    "chen2016/smd-case1": {"S1": (0.0248, 0.0311, 0.0257), "S2": (0.6036, 0.1190, 0.0289),
                           "S3": (0.3756, 0.1436, 0.0853)},
    "chen2016/smd-case2": {"S1": (0.0915, 0.0821, 0.0850), "S2": (3.8849, 0.0430, 0.0924),
                           "S3": (1.7634, 0.5413, 0.5194)},
}

# Values the paper leaves open (spec §1.9, §4): each must be written as {value, tag, note}
# with a tag other than "confirmed".
UNKNOWNS = {
    "chen2016/smd-case1": ["simulation.t_final", "simulation.dt", "plant.params.m",
                           "plant.params.c", "plant.params.k", "controller.lambda",
                           "controller.varpi", "controller.W0", "controller.nn_inputs"],
    "chen2016/smd-case2": ["simulation.t_final", "simulation.dt", "plant.params.m",
                           "plant.params.c", "plant.params.k", "actuator.v_max",
                           "controller.lambda", "controller.varpi", "controller.W0",
                           "controller.nn_inputs", "study.v_max_sweep"],
    "chen2016/fj-step": ["simulation.t_final", "simulation.dt", "reference.amplitude",
                         "controller.lambda", "controller.W0", "controller.nn_inputs"],
    "chen2016/fj-trapezoid": ["simulation.dt", "controller.lambda", "controller.W0",
                              "controller.nn_inputs"],
}


def _raw(name: str) -> dict[str, Any]:
    return tomllib.loads(resolve(name).read_text(encoding="utf-8"))


def _walk(obj: Any, path: str = ""):
    if isinstance(obj, dict):
        if "value" in obj:
            yield path, obj
            return
        for k, v in obj.items():
            yield from _walk(v, f"{path}.{k}" if path else k)
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _walk(v, f"{path}[{i}]")


@pytest.mark.parametrize("name", ds.builtin_names())
def test_every_shipped_scenario_loads(name):
    sc = ds.load(name)
    assert sc.scenario.name == name


def test_the_four_p1_cases_are_shipped():
    assert set(CHEN) <= set(ds.builtin_names())


@pytest.mark.parametrize("name", CHEN)
def test_every_provenance_table_has_a_tag_and_a_note(name):
    tables = list(_walk(_raw(name)))
    assert tables, "a P1 case without any documented unknown is suspicious"
    for path, t in tables:
        assert set(t) == {"value", "tag", "note"}, f"{name}: {path} needs value, tag, note"
        assert t["tag"] in TAGS, f"{name}: {path} tag {t['tag']!r}"
        assert len(t["note"].strip()) > 15, f"{name}: {path} needs a one-line rationale"


@pytest.mark.parametrize("name", CHEN)
def test_every_unknown_of_the_spec_is_tagged(name):
    prov = ds.load(name).provenance
    for path in UNKNOWNS[name]:
        assert path in prov, f"{name}: {path} is [U]/[I] in the spec but has no provenance"
        assert prov[path]["tag"] in ("inferred", "unknown"), f"{name}: {path}"


@pytest.mark.parametrize("name", sorted(TABLES))
def test_paper_tables_match_the_spec(name):
    paper = ds.load(name).paper
    for scheme, vals in TABLES[name].items():
        got = tuple(paper[scheme][k] for k in ("IAE", "ISDE", "IAV", "ISDV"))
        assert got == vals, f"{name} {scheme}"
    for scheme, vals in SWEEPS[name].items():
        assert tuple(paper["sweep_IAE"][scheme]) == vals, f"{name} sweep {scheme}"


def test_table4_typo_is_kept_as_printed_and_corrected_separately():
    sc = ds.load("chen2016/smd-case2")
    assert sc.paper["sweep_IAE"]["S2"][1] == 0.0430
    table2_s2_iae = TABLES["chen2016/smd-case2"]["S2"][0]
    assert sc.paper["sweep_IAE_corrected"]["S2"][1] == table2_s2_iae
    assert "typo" in sc.provenance["paper.sweep_IAE.S2"]["note"]


def test_sweeps_and_levels_of_the_study_tables():
    c1, c2 = ds.load("chen2016/smd-case1"), ds.load("chen2016/smd-case2")
    assert c1.study["v_max_sweep"] == [10.0, 14.0, 18.0]  # Table 3 headers (paper)
    assert c1.actuator.v_max == 14.0
    a, b, c = c2.study["v_max_sweep"]
    assert a < b < c and b == c2.actuator.v_max < 14.0  # "more stringent than case 1"
    tr = ds.load("chen2016/fj-trapezoid")
    assert tr.study["v_max_per_scheme"] == {"S1": 75.0, "S2": 294.0, "S3": 294.0}
    assert ds.load("chen2016/fj-step").actuator.v_max == 30.0


@pytest.mark.parametrize("name", ["chen2016/smd-case1", "chen2016/smd-case2"])
def test_printed_smd_parameters(name):
    sc = ds.load(name)
    c = sc.controller
    assert (c.k, c.tau, c.delta, c.sigma, c.Gamma, c.eps_hat0) == ([10.0, 8.0], [0.01], 0.5,
                                                                   0.01, 5.0, 0.01)
    assert c.r == [1.0, 5.0, 5.0, -0.1]
    p = sc.plant
    assert (p.params["E_amp"], p.x0) == (0.1, [0.0, 0.0])
    assert math.isclose(p.params["E_omega"], 2 * math.pi)
    # P1 eqs. 65-66, the same plant as the tests' smd_plant helper builds
    want = smd_plant(p.params["m"], p.params["c"], p.params["k"])
    for key in ("type", "states", "inputs", "outputs", "f", "params", "x0"):
        assert getattr(p, key) == want[key], key
    assert sc.actuator.type == "saturation"


@pytest.mark.parametrize("name", ["chen2016/fj-step", "chen2016/fj-trapezoid"])
def test_printed_robot_parameters(name):
    sc = ds.load(name)
    p, c = sc.plant, sc.controller
    assert [p.params[k] for k in ("MgL", "I", "J", "K")] == [5.0, 1.0, 1.0, 40.0]
    assert p.x0 == [0.0] * 4 and p.order == 4 and p.outputs == ["q"]
    assert (c.k, c.tau, c.delta, c.sigma, c.Gamma, c.varpi, c.eps_hat0) == (
        [0.5, 8.0, 8.0, 2.0], [0.01] * 3, 0.1, 0.01, 5.0, 0.01, 0.01)
    assert c.r == [10.0, 10.0, 1.0, -1.0]


def test_the_same_plant_and_controller_in_both_smd_cases():
    a, b = ds.load("chen2016/smd-case1"), ds.load("chen2016/smd-case2")
    assert a.plant == b.plant
    assert a.controller == b.controller


def test_case2_reference_is_the_papers():
    ref = ds.load("chen2016/smd-case2").reference
    terms = sorted((t.amplitude, t.w, t.phi) for t in ref.terms)
    assert ref.offset == 0.0 and terms == [(0.5, 0.5, 0.0), (0.5, 1.0, 0.0)]


# ----------------------------------------------------------------------------- dt convergence
@pytest.mark.slow
@pytest.mark.parametrize("name", CHEN)
def test_dt_halving_changes_iae_by_less_than_0p1_percent(name):
    """The shipped dt is converged: halving it moves IAE by < 0.1 % for every run of the
    study in this case (every scheme and variant at every swept or cross-checked level)."""
    from dynsurf.studies import chen2016

    case = name.split("/")[1]
    for spec in [s for s in chen2016.plan() if s.case == case]:
        sc = chen2016.run_scenario(spec)
        a = ds.simulate(sc, on_failure="ignore").metrics()["IAE"]
        b = ds.simulate(sc.with_(**{"simulation.dt": sc.simulation.dt / 2}),
                        on_failure="ignore").metrics()["IAE"]
        assert abs(a - b) <= 1e-3 * abs(b), f"{spec.key}: IAE {a} vs {b} at dt/2"
