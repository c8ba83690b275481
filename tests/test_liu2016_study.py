"""The shipped P2 scenario and the ``reproduce liu2016`` study."""

import csv
import json
import math

import numpy as np
import pytest

import dynsurf as ds
from dynsurf.studies import liu2016 as study
from dynsurf.studies.common import P2_COLUMNS, write_metrics_csv


def test_scenario_holds_the_parameter_sheet():
    sc = ds.scenario("liu2016/mimo3")
    c = sc.controller
    assert sc.plant.type == "expr" and sc.plant.orders == [2, 2, 2]
    assert sc.plant.outputs == ["x1_1", "x2_1", "x3_1"]
    assert sc.plant.x0 == [1.0, -1.0, 0.5, -0.5, 0.5, 1.0]
    # eq. 60's printed coefficients a_0..a_9, gains g_{j,2} and disturbance amplitudes
    prm = sc.plant.params
    assert [prm[f"a{i}"] for i in range(10)] == [20.0, 8.0, 8.0, 20.0, 10.6, 5.3, 5.3, 20.0,
                                                 5.3, 5.3]
    assert [prm[f"g{j}"] for j in (1, 2, 3)] == [1.0, 0.7, 1.2]
    assert [prm[f"b{j}"] for j in (1, 2, 3)] == [0.1, 0.5, 0.5]
    assert [s.k for s in c.subsystems] == [[15.0, 15.0], [12.0, 12.0], [20.0, 20.0]]
    assert [s.alpha for s in c.subsystems] == [[0.005], [0.005], [0.01]]
    assert [s.gamma for s in c.subsystems] == [3.0, 3.0, 1.0]
    assert [s.mu for s in c.subsystems] == [1.0, 1.0, 0.8]
    assert [s.beta for s in c.subsystems] == [[5.0, 5.0], [4.0, 4.0], [1.0, 1.0]]
    assert [s.rho_hat0 for s in c.subsystems] == [0.1, 0.0, 0.4]
    ppc = [(s.ppc.rho0, s.ppc.rho_inf, s.ppc.l, s.ppc.delta) for s in c.subsystems]
    assert ppc == [(9.3, 0.35, 2.0, 0.8), (9.5, 0.55, 2.0, 0.85), (1.6, 0.1, 1.0, 0.8)]
    nets = [[n for n in s.networks if n.step == 2][0] for s in c.subsystems]
    assert [n.centres().shape for n in nets] == [(12, 2), (18, 5), (20, 8)]
    assert [n.width for n in nets] == [4.0, 5.0, 1.67]
    assert [n.W0 for n in nets] == [0.2, 0.1, 0.5]
    assert (sc.actuator.c, sc.actuator.xi, sc.actuator.B) == (3.1635, 5.0, 0.345)
    assert sc.simulation.t_final == 15.0
    # every unknown carries its tag and note (spec §0)
    prov = sc.provenance
    for path, tag in [("controller.law", "inferred"), ("controller.eps_eta", "unknown"),
                      ("controller.subsystems[0].leakage", "unknown"),
                      ("controller.subsystems[2].ppc.l", "inferred"),
                      ("actuator.u0", "unknown"), ("simulation.dt", "unknown")]:
        assert prov[path]["tag"] == tag and prov[path]["note"]


def test_reference_values_at_zero():
    sc = ds.scenario("liu2016/mimo3")
    r = ds.simulate(sc.with_(**{"simulation.t_final": 4e-4, "controller.variant": "corrected"}))
    # y_1d = 0.5 sin 2πt, y_2d = 0.8 sin πt, y_3d = sin πt + cos πt; e(0) = (1, 0.5, −0.5)
    assert [r[f"y_d{j}"][0] for j in (1, 2, 3)] == pytest.approx([0.0, 0.0, 1.0])
    assert [r[f"yd_dot{j}"][0] for j in (1, 2, 3)] == pytest.approx(
        [math.pi, 0.8 * math.pi, math.pi])
    assert [r[f"e{j}"][0] for j in (1, 2, 3)] == pytest.approx([1.0, 0.5, -0.5])
    # bounds from the sign of e(0): (−δς, ς) for j = 1, 2 and (−ς, δς) for j = 3
    assert r["lower1"][0] == pytest.approx(-0.8 * 9.3) and r["upper1"][0] == pytest.approx(9.3)
    assert r["lower3"][0] == pytest.approx(-1.6) and r["upper3"][0] == pytest.approx(0.8 * 1.6)


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """One quick ``reproduce`` shared by the tests below: (output root, StudyOutput, progress)."""
    root = tmp_path_factory.mktemp("liu2016_quick")
    seen: list[str] = []
    return root, study.reproduce(root, seen.append, quick=True), seen


def test_quick_reproduce_writes_rows_figures_and_series(quick):
    tmp_path, out, seen = quick
    assert len(seen) == study.planned_runs() == 4
    assert len(out.rows) == 12
    schemes = {r["scheme"] for r in out.rows}
    assert schemes == {"liu2016", "liu2016-corrected", "liu2016-noppc",
                       "liu2016-corrected-noppc"}
    for r in out.rows:
        assert r["study"] == "liu2016" and r["subsystem"] in (1, 2, 3)
        for col in P2_COLUMNS:
            assert col in r
        assert r["t_first_violation"] is None or r["t_first_violation"] >= 0
    for name in ("liu2016_errors.png", "liu2016-corrected_inputs.png",
                 "liu2016-corrected_ppc_vs_noppc.png"):
        assert (tmp_path / "liu2016" / "figures" / name).stat().st_size > 1000
    series = np.genfromtxt(tmp_path / "liu2016" / "runs" / "liu2016-corrected.csv",
                           delimiter=",", names=True)
    assert "margin3" in series.dtype.names and series["t"][-1] == pytest.approx(0.5)
    path = write_metrics_csv(out.rows, tmp_path / "metrics.csv")
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 12 and rows[0]["study"] == "liu2016"
    assert "min margin" in out.text and "liu2016-corrected" in out.text


@pytest.mark.slow
def test_full_study_outcomes(tmp_path):
    """The measured outcome documented in docs/reproduction.md (P2 section) (spec §3.9)."""
    out = study.reproduce(tmp_path)
    rows = {(r["scheme"], r["subsystem"]): r for r in out.rows}
    # the printed law fails within the first 0.35 s, e3 reaching its upper bound 0.8ς3
    assert rows[("liu2016", 3)]["t_end"] < 0.35
    assert rows[("liu2016", 3)]["min_rel_margin"] < 0.01
    # the corrected law stays strictly inside all bounds over the 15 s
    for j in (1, 2, 3):
        r = rows[("liu2016-corrected", j)]
        assert r["t_end"] == 15.0 and r["t_first_violation"] is None and r["min_margin"] > 0
    # without PPC: the printed law leaves every bound within 1 s, the corrected one leaves
    # subsystem 3's after a few seconds
    for j in (1, 2, 3):
        assert rows[("liu2016-noppc", j)]["t_first_violation"] < 1.0
    assert 2.0 < rows[("liu2016-corrected-noppc", 3)]["t_first_violation"] < 6.0
    # spec §3.9: the printed law cannot work; the corrected one meets the bounds claims
    verdicts = {c["id"]: c["outcome"] for c in study.check_claims(out.rows)}
    assert verdicts["mimo3/printed-law"] == "fails"
    assert verdicts["mimo3/inside-bounds"] == verdicts["mimo3/ppc-beats-baseline"] == "holds"


def test_a_state_that_feeds_nothing_is_held_and_never_stops_the_run():
    # without step-1 networks a_{j,1} feeds nothing (σ_{j,1} enters only eq. 24), and its
    # 2r²σ rate once blew up first and stopped runs as "diverged": it is held at a_{j,1}(0) = 0,
    # so the printed law stops on what fails, e3 crossing its bound, and the corrected law
    # runs at steps that explicit RK4 on a_{j,1} could not take
    printed = ds.simulate(ds.scenario("liu2016/mimo3"), on_failure="ignore")
    assert printed.status.name == "bound violated" and "e3" in printed.status.message
    assert 0.3 < printed.status.time < 0.33
    for j in (1, 2, 3):
        assert not printed.data[:, printed.names.index(f"a{j}_1")].any()
        assert printed.data[:, printed.names.index(f"a{j}_2")].any()  # the others integrate
    coarse = ds.scenario("liu2016/mimo3").with_(**{"controller.variant": "corrected",
                                                    "simulation.dt": 4e-3})
    assert ds.simulate(coarse, record=False, on_failure="ignore").ok


# ----------------------------------------------------------------------------- claims
VERDICTS = {"holds", "fails", "tie", "n/a"}  # chen2016.check_claims's, what the report marks


def test_quick_reproduce_writes_every_claim_with_a_verdict(quick):
    root, out, _ = quick
    doc = json.loads((root / "liu2016" / "claims.json").read_text(encoding="utf-8"))
    assert doc["study"] == "liu2016" and doc["quick"] is True
    ids = [c["id"] for c in doc["claims"]]
    assert len(ids) == len(set(ids)) >= 6
    for c in doc["claims"]:
        assert c["outcome"] in VERDICTS, c
        assert c["holds"] == (c["outcome"] == "holds")
        assert c["claim"] and c["test"] and isinstance(c["values"], dict) and c["values"]
        assert c["id"] in out.text  # and in the terminal text, marked as quick
    assert (root / "liu2016" / "claims.json") in out.files
    assert "verdicts not meaningful" in out.text
    # the quick horizon ends before the [10, 15] s window: not computable, not a verdict
    assert {c["id"]: c["outcome"] for c in doc["claims"]}["mimo3/small-error"] == "n/a"


def _doctor(rows, scheme, j=None, **changes):
    """A copy of the study's rows with ``changes`` applied to ``scheme`` (subsystem ``j``)."""
    out = []
    for r in rows:
        r = dict(r)
        if r["scheme"] == scheme and (j is None or r["subsystem"] == j):
            r.update(changes)
        out.append(r)
    return out


def _verdicts(rows):
    return {c["id"]: c["outcome"] for c in study.check_claims(rows)}


def test_a_violated_bound_refutes_the_inside_bounds_claim(quick):
    rows = quick[1].rows
    assert _verdicts(rows)["mimo3/inside-bounds"] == "holds"  # 0.5 s of the corrected law
    bad = _doctor(rows, study.CORRECTED, 3, min_margin=-1e-3, t_first_violation=0.25)
    assert _verdicts(bad)["mimo3/inside-bounds"] == "fails"
    stopped = _doctor(rows, study.CORRECTED, status="bound violation")
    v = _verdicts(stopped)
    assert v["mimo3/inside-bounds"] == "fails" and v["mimo3/bounded-signals"] == "fails"


def test_thresholded_claims_flip_at_their_thresholds(quick):
    rows = quick[1].rows
    rho_inf = [s.ppc.rho_inf for s in ds.scenario("liu2016/mimo3").controller.subsystems]
    frac = study.SMALL_ERROR_FRAC
    lim = study.FIG8_V_SPAN * (1 + study.FIG8_READ_TOL)
    small = rows
    for j, x in enumerate(rho_inf, start=1):
        small = _doctor(small, study.CORRECTED, j, rms_e_last5=0.9 * frac * x,
                        max_abs_v_after_1s=0.9 * lim)
    v = _verdicts(small)
    assert v["mimo3/small-error"] == "holds" and v["mimo3/fig8-input-range"] == "holds"
    big = _doctor(small, study.CORRECTED, 2, rms_e_last5=1.1 * frac * rho_inf[1],
                  max_abs_v_after_1s=1.1 * lim)
    v = _verdicts(big)
    assert v["mimo3/small-error"] == "fails" and v["mimo3/fig8-input-range"] == "fails"


def test_the_baseline_and_printed_law_claims_follow_their_runs(quick):
    rows = quick[1].rows
    # over the quick horizon the corrected baseline has not left its bounds yet
    assert _verdicts(rows)["mimo3/ppc-beats-baseline"] == "fails"
    crossed = _doctor(rows, f"{study.CORRECTED}-noppc", 3, t_first_violation=0.4)
    assert _verdicts(crossed)["mimo3/ppc-beats-baseline"] == "holds"
    # a printed law that ran through, inside its bounds, would pass; one that diverges fails
    good = _doctor(rows, study.PRINTED, status="ok", t_first_violation=None, min_margin=0.1)
    assert _verdicts(good)["mimo3/printed-law"] == "holds"
    assert _verdicts(_doctor(good, study.PRINTED, status="diverged"))["mimo3/printed-law"] \
        == "fails"
    missing = [r for r in rows if r["scheme"] != study.PRINTED]
    assert _verdicts(missing)["mimo3/printed-law"] == "n/a"
