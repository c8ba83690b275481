"""dynsurf.tuning.calibration: synthetic recovery, spec validation, the rounding-interval rule."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import dynsurf as ds
from dynsurf.scenarios.loader import load, with_overrides
from dynsurf.tuning.calibration import (
    CalEvaluator,
    CalibrationError,
    calibrate,
    load_calibration,
    residuals,
    rounding_halfwidth,
    shipped_calibrations,
)

pytest.importorskip("pyarrow")

BASE = "chen2016/smd-case1"
SET = {"simulation.t_final": 1.0, "simulation.dt": 2e-3}
TRUTH = {"plant.params.m": 0.45, "plant.params.c": 4.0}
RUNS = [("S1", None), ("S3", None), ("S1", 10.0)]
METRICS = ("IAE", "IAV", "ISDV")


def _synthetic_targets() -> list[dict[str, Any]]:
    sc = with_overrides(load(BASE), {**SET, **TRUTH})
    out = []
    for scheme, v_max in RUNS:
        ov: dict[str, Any] = {"controller.scheme": scheme}
        if v_max is not None:
            ov["actuator.v_max"] = v_max
        met = ds.simulate(with_overrides(sc, ov)).metrics()
        for m in METRICS:
            t: dict[str, Any] = {"scheme": scheme, "metric": m, "value": f"{met[m]:.4e}"}
            if v_max is not None:
                t["v_max"] = v_max
            out.append(t)
    return out


def _spec(**extra: Any) -> dict[str, Any]:
    spec: dict[str, Any] = {
        "name": "synthetic",
        "scenarios": [BASE],
        "set": dict(SET),
        "params": [{"path": "plant.params.m", "low": 0.1, "high": 1.0, "scale": "log"},
                   {"path": "plant.params.c", "low": 1.0, "high": 20.0, "scale": "log"}],
        "targets": _synthetic_targets(),
        "optimizer": {"popsize": 10, "maxiter": 30, "seed": 1, "tol": 0.0, "polish": True,
                      "polish_maxiter": 150, "polish_tol": 1e-8, "polish_step": 0.05},
        "profile": {"points": 3, "popsize": 3, "maxiter": 2, "polish_maxiter": 6},
    }
    spec.update(extra)
    return spec


def test_synthetic_recovery(tmp_path: Path) -> None:
    res = calibrate(_spec(), tmp_path / "out", workers=2)
    assert res.objective < 1e-4, res.summary()
    for p, v in TRUTH.items():
        assert res.values[p] == pytest.approx(v, rel=0.02), res.summary()
    # the start (the scenario's m = 0.3, c = 6.75) is elsewhere
    assert res.start["plant.params.m"] != pytest.approx(TRUTH["plant.params.m"], rel=0.1)
    out = tmp_path / "out"
    for f in ("calibrated.toml", "table.txt", "table.json", "profiles.png", "result.json"):
        assert (out / f).is_file(), f
    sc = ds.load(out / "calibrated.toml")
    assert sc.provenance["plant.params.m"]["tag"] == "calibrated"
    assert float(sc.plant.params["m"]) == pytest.approx(res.values["plant.params.m"])
    tab = json.loads((out / "table.json").read_text())
    assert len(tab["targets"]) == len(RUNS) * len(METRICS)
    assert max(r["residual"] for r in tab["targets"]) < 1e-3
    assert all(abs(r["rel_error"]) < 2e-3 for r in tab["targets"])
    assert set(res.profiles) == set(TRUTH)
    assert all(len(v) == 3 for v in res.profiles.values())
    assert not res.stability["moved"]
    # the evaluations are a sweep store: --summary reads it, one group per scheme
    from dynsurf.sweeps import read_manifest, read_results, summarize

    rows = read_results(out).to_pydict()
    n = len(rows["run_id"])
    assert read_manifest(out)["n_runs"] == n > 0 and n % len(RUNS) == 0
    assert set(rows["scheme"]) == {"S1", "S3"}
    text = summarize(out, "IAE", plots=False).text
    assert "scheme=S1" in text and "scheme=S3" in text
    assert (out / "profiles" / "p0-0" / "sweep.json").is_file()
    # resume: the same folder replays every stored call without simulating
    again = calibrate(_spec(), out, workers=2, plots=False)
    assert again.values == res.values
    assert again.runs_replayed > 0 and again.runs_simulated <= 2 * len(RUNS) * 1


def test_truth_scores_zero_every_target_inside() -> None:
    L = load_calibration(_spec())
    ev = CalEvaluator(L, [], L.spec.optimizer, fixed=TRUTH)
    call = ev(np.zeros((1, 0)), "check")
    assert call.scores.objective[0] == 0.0
    assert (ev.details[0].res == 0.0).all()
    off = CalEvaluator(L, [], L.spec.optimizer, fixed={"plant.params.m": 0.3})
    assert off(np.zeros((1, 0)), "check").scores.objective[0] > 1e-3


def test_unreachable_target_is_reported() -> None:
    spec = _spec(profile={"points": 2, "popsize": 2, "maxiter": 1, "polish_maxiter": 0},
                 optimizer={"popsize": 3, "maxiter": 3, "seed": 0, "polish": False})
    spec["targets"] = spec["targets"] + [{"scheme": "S1", "metric": "IAE", "value": "500.0",
                                         "label": "impossible"}]
    res = calibrate(spec, None, workers=2, plots=False)
    assert res.objective > 1.0
    assert res.unreached[0] == "impossible"
    assert "impossible" in res.never_reached


def test_rounding_interval_rule() -> None:
    # a printed 0.0002 stands for 0.00015 ... 0.00025: r = ln(0.00025 / 0.0002)
    r = rounding_halfwidth(0.0002, 4)
    assert r == pytest.approx(math.log(0.00025 / 0.0002))
    p, rr = np.array([0.0002]), np.array([r])
    assert residuals(np.array([0.000245]), p, rr)[0] == 0.0     # inside: contributes 0
    assert residuals(np.array([0.000165]), p, rr)[0] == 0.0     # inside (lower side)
    # symmetric log bound: p - h itself is just outside (ln(p/(p-h)) > r)
    assert residuals(np.array([0.00015]), p, rr)[0] > 0.0
    out = residuals(np.array([0.0003]), p, rr)[0]
    assert out == pytest.approx(math.log(1.5) - r) and out > 0
    assert math.isnan(residuals(np.array([0.0]), p, rr)[0])
    # the printed text decides the digits: "0.1190" has 4 decimals, 0.119 with decimals = 3 not
    spec = _spec()
    spec["targets"] = [{"scheme": "S1", "metric": "IAE", "value": "0.1190"},
                       {"scheme": "S1", "metric": "IAE", "value": 0.119, "decimals": 3}]
    L = load_calibration(spec)
    assert L.r[0] == pytest.approx(math.log(0.11905 / 0.119))
    assert L.r[1] == pytest.approx(math.log(0.1195 / 0.119))


@pytest.mark.parametrize("patch, field", [
    ({"params": [{"path": "plant.params.m", "low": 2.0, "high": 1.0}]}, "params[0]"),
    ({"params": [{"path": "plant.params.nope", "low": 1.0, "high": 2.0}]}, "params[0].path"),
    ({"targets": [{"scheme": "S1", "metric": "BOGUS", "value": "1.0"}]}, "targets[0]"),
    ({"targets": [{"scheme": "S1", "metric": "IAE", "value": 0.1}]}, "targets[0].value"),
    ({"targets": [{"scheme": "S1", "metric": "IAE", "value": "-1"}]}, "targets[0]"),
    ({"targets": [{"scheme": "S9", "metric": "IAE", "value": "1.0"}]}, "targets[0].scheme"),
    ({"scenarios": ["chen2016/nope"]}, "scenarios[0]"),
    ({"optimizer": {"popsize": 0}}, "optimizer.popsize"),
    ({"variants": [{"scheme": "S2", "options": [{}]}]}, "variants[0].options"),
    ({"bogus": 1}, "bogus"),
])
def test_spec_errors_one_line_naming_field(patch: dict[str, Any], field: str) -> None:
    spec = _spec()
    spec.update(patch)
    with pytest.raises(CalibrationError) as exc:
        load_calibration(spec)
    msg = str(exc.value)
    assert "\n" not in msg
    assert f"field {field}" in msg, msg


def test_shipped_specs_load() -> None:
    names = shipped_calibrations()
    assert "calibrate-smd-case1" in names
    for n in names:
        L = load_calibration(n)
        assert L.spec.targets and L.runs


def test_cli_bad_spec_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from dynsurf.cli import main

    p = tmp_path / "bad.toml"
    p.write_text('scenarios = ["chen2016/smd-case1"]\nparams = []\ntargets = []\n')
    assert main(["calibrate", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "field params" in err


def test_variant_chosen_per_candidate_and_multiple_of() -> None:
    # targets made by S2 WITHOUT its robust term: the variant option 1 must be chosen
    sc = with_overrides(load(BASE), {**SET, **TRUTH})
    met = ds.simulate(with_overrides(sc, {"controller.scheme": "S2",
                                          "controller.robust_term": False})).metrics()
    spec = _spec(variants=[{"scheme": "S2", "options": [{}, {"controller.robust_term": False}],
                            "labels": ["with", "without"]}])
    spec["targets"] = [{"scheme": "S2", "metric": m, "value": f"{met[m]:.6e}"}
                       for m in METRICS]
    L = load_calibration(spec)
    assert len(L.runs) == 2 and len(L.combos) == 2
    ev = CalEvaluator(L, [], L.spec.optimizer, fixed=TRUTH)
    call = ev(np.zeros((1, 0)), "check")
    assert call.scores.objective[0] == 0.0 and ev.details[0].combo[0] == 1
    # a snapped parameter stays on its grid and inside its bounds
    p = load_calibration("calibrate-smd-case1").spec.params[-1]
    assert p.path == "simulation.t_final" and p.multiple_of == 0.02
    for u in np.linspace(0.0, 1.0, 37):
        x = p.value(float(u))
        assert p.low <= x <= p.high and abs(x / 0.02 - round(x / 0.02)) < 1e-9


def test_public_names() -> None:
    import dynsurf.tuning.calibration as mod

    assert ds.calibrate is mod.calibrate is calibrate
    assert ds.tune.__module__ == "dynsurf.tuning.tune"


def test_target_at_a_free_saturation_level_and_ascending() -> None:
    """A target's v_max may be a parameter path (Table 4's lost headers): the run takes the
    candidate's value; an ``ascending`` chain that a candidate breaks makes it infeasible."""
    sc = with_overrides(load(BASE), {**SET, **TRUTH})
    met = ds.simulate(with_overrides(sc, {"actuator.v_max": 10.0})).metrics()
    spec = _spec(set={**SET, **TRUTH},
                 params=[{"path": "study.v_max_sweep[0]", "low": 6.0, "high": 13.0}],
                 targets=[{"scheme": "S1", "metric": "IAE", "v_max": "study.v_max_sweep[0]",
                           "value": f"{met['IAE']:.6e}"}],
                 ascending=[["study.v_max_sweep[0]", "actuator.v_max"]])
    L = load_calibration(spec)
    assert L.runs[0].v_max == "study.v_max_sweep[0]"
    at = CalEvaluator(L, [], L.spec.optimizer, fixed={"study.v_max_sweep[0]": 10.0})
    call = at(np.zeros((1, 0)), "check")
    assert call.scores.objective[0] == 0.0 and call.scores.feasible[0]
    assert at.evals.plan.columns["v_max"] == [10.0]
    off = CalEvaluator(L, [], L.spec.optimizer, fixed={"study.v_max_sweep[0]": 12.0})
    assert off(np.zeros((1, 0)), "check").scores.objective[0] > 1e-3
    # the scenario's nominal v_max is 14: a lower level of 14.5 breaks the order
    bad = CalEvaluator(L, [], L.spec.optimizer, fixed={"study.v_max_sweep[0]": 14.5})
    s = bad(np.zeros((1, 0)), "check").scores
    assert not s.feasible[0] and s.violation[0] == 1.0
    spec["ascending"] = [["study.v_max_sweep[0]", "controller.nope"]]
    with pytest.raises(CalibrationError, match="field ascending"):
        load_calibration(spec)


def test_calibrated_element_of_a_tagged_list_keeps_the_others_tags(tmp_path: Path) -> None:
    # case 2's v_max_sweep is one tagged list; calibrating its element 0 tags that element
    # and keeps the list's tag on the others (the written file loads)
    from dynsurf.scenarios.loader import set_path
    from dynsurf.tuning.tune import tagged_dict, to_toml

    sc = load("chen2016/smd-case2")
    d = tagged_dict(sc, {"study.v_max_sweep[0]": 2.0})
    set_path(d, "study.v_max_sweep[0]", {"value": 2.0, "tag": "calibrated", "note": "fit"})
    (tmp_path / "c.toml").write_text(to_toml(d), encoding="utf-8")
    back = ds.load(tmp_path / "c.toml")
    assert back.study["v_max_sweep"] == [2.0] + sc.study["v_max_sweep"][1:]
    tags = {k: v["tag"] for k, v in back.provenance.items() if k.startswith("study.")}
    assert tags == {"study.v_max_sweep[0]": "calibrated", "study.v_max_sweep[1]": "unknown",
                    "study.v_max_sweep[2]": "unknown"}
