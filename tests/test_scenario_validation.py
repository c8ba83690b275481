"""Malformed scenario files give one-line errors naming the file, the field and the rule."""

from __future__ import annotations

import copy

import pytest

import dynsurf as ds
from conftest import BASE_P1
from dynsurf.scenarios.loader import load

BASE_TOML = """
[scenario]
name = "bad"

[simulation]
t_final = 1.0
dt = 1e-3

[plant]
type = "expr"
states = ["x1", "x2"]
inputs = ["v"]
outputs = ["x1"]
f = ["x2", "(-k*x1 - c*x2 + v)/m + E_amp*sin(E_omega*t)"]
x0 = [0.0, 0.0]

[plant.params]
m = 1.0
c = 2.0
k = 3.0
E_amp = 0.1
E_omega = 6.283185307179586

[actuator]
type = "saturation"
v_max = 14.0

[reference]
type = "sinusoids"
terms = [{ amplitude = 1.0, omega = 1.0 }]

[controller]
type = "chen2016"
k = [10.0, 8.0]
lambda = 1.0
tau = [0.01]
delta = 0.5
sigma = 0.01
Gamma = 5.0
varpi = 1.0
r = [1.0, 5.0, 5.0, -0.1]
"""

CASES = [
    ("dt = 1e-3", "dt = -1e-3", "simulation.dt", "greater than 0"),
    ("dt = 1e-3", "dt = 0.0", "simulation.dt", "greater than 0"),
    ("v_max = 14.0", "v_max = -2.0", "actuator.v_max", "must be > 0"),
    ("v_max = 14.0", 'v_max = "abc"', "field actuator.v_max:", "number"),
    ("tau = [0.01]", "tau = [0.0]", "controller.tau[0]", "greater than 0"),
    ("tau = [0.01]", "tau = [0.01, 0.01]", "field controller.tau: must hold", "1 values"),
    ("k = [10.0, 8.0]", "k = [10.0, 8.0, 3.0]", "controller", "order 2"),
    ("m = 1.0", "m = nan", "plant.params.m", "finite"),
    ("m = 1.0", 'm = "heavy"', "plant.params.m", "number"),
    ("x0 = [0.0, 0.0]\n", "", "plant.x0", "missing required key"),
    ('f = ["x2", "(-k*x1 - c*x2 + v)/m + E_amp*sin(E_omega*t)"]\n', "", "plant",
     "exactly one of f"),
    ("x0 = [0.0, 0.0]", "x0 = [0.0, 0.0]\nmass = 3.0", "plant.mass", "unknown key"),
    # the removed built-in kinds are refused, naming the plant language that replaced them
    ('type = "expr"', 'type = "spring_mass_damper"', "plant", "'expr'"),
    ("x0 = [0.0, 0.0]", "x0 = [0.0]", "plant.x0", "one value per state"),
    ("/m + E_amp", "/mass + E_amp", "plant.f[1]", "unknown name 'mass'"),
    ("sin(E_omega*t)", "__import__(E_omega*t)", "plant.f[1]", "'__import__' is not allowed"),
    ("sin(E_omega*t)", "sin(E_omega*t", "plant.f[1]", "syntax error"),
    ('inputs = ["v"]', 'inputs = ["c"]', "plant.params", "already declared"),
    ('f = ["x2", ', 'f = ["x1", ', "plant", "relative degree"),
    ("t_final = 1.0", "t_final = inf", "simulation.t_final", "finite"),
    ("lambda = 1.0", "lambda = -1.0", "controller.lambda", "greater than or equal to 0"),
    ("r = [1.0, 5.0, 5.0, -0.1]", "r = [1.0, 5.0, 0.0, -0.1]", "controller.r", "r3"),
    ("dt = 1e-3", "dt = 1e-3\ntiming = \"sampled\"", "simulation", "Ts is required"),
    ("terms = [{ amplitude = 1.0, omega = 1.0 }]", "terms = [{ amplitude = 1.0 }]",
     "reference.terms[0]", "omega"),
    ("r = [1.0, 5.0, 5.0, -0.1]", "r = [1.0, 5.0, 5.0, -0.1]\nnn_inputs = [\"z7\"]",
     "controller.nn_inputs", "does not exist"),
    ("lambda = 1.0", "lambda = { value = 1.0, tag = \"guess\" }", "controller.lambda", "tag"),
]


@pytest.mark.parametrize(("old", "new", "field", "rule"), CASES)
def test_malformed_file_is_one_line_error(tmp_path, old, new, field, rule):
    assert old in BASE_TOML
    path = tmp_path / "bad.toml"
    path.write_text(BASE_TOML.replace(old, new, 1))
    with pytest.raises(ds.ScenarioError) as info:
        load(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(str(path)), msg
    assert field in msg, msg
    assert rule in msg, msg


def test_the_unmodified_base_file_is_valid(tmp_path):
    path = tmp_path / "good.toml"
    path.write_text(BASE_TOML)
    sc = load(path)
    assert sc.plant.params["m"] == 1.0 and sc.controller.lambda_ == 1.0


def test_not_toml_and_missing_file(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("[plant\nm = 1")
    with pytest.raises(ds.ScenarioError, match="not valid TOML"):
        load(path)
    with pytest.raises(ds.ScenarioError, match="no such file or built-in scenario"):
        load(tmp_path / "nope.toml")


def test_overrides_are_validated_and_named():
    sc = ds.from_dict(copy.deepcopy(BASE_P1))
    assert sc.with_(**{"controller.k[1]": 7.0}).controller.k == [4.0, 7.0]
    with pytest.raises(ds.ScenarioError, match="controller.kk: unknown key"):
        sc.with_(**{"controller.kk": 1.0})
    with pytest.raises(ds.ScenarioError, match="controller.delta"):
        sc.with_(**{"controller.delta": -1.0})
    with pytest.raises(ds.ScenarioError, match="index 5 out of range"):
        sc.with_(**{"controller.k[5]": 1.0})
    with pytest.raises(ds.ScenarioError, match=r"field controller.tau\[0\]\[1\]: .*not a list"):
        sc.with_(**{"controller.tau[0][1]": 1.0})  # was a TypeError traceback
    for bad in (True, "10"):  # no bool or str where a number belongs
        with pytest.raises(ds.ScenarioError, match="controller.delta: Input should be a "
                           "valid number"):
            sc.with_(**{"controller.delta": bad})


def test_provenance_is_kept():
    sc = ds.scenario("chen2016/smd-case1")
    assert sc.provenance["plant.params.m"]["tag"] in ("inferred", "unknown")
    assert sc.provenance["plant.params.m"]["note"]
    again = sc.with_(**{"actuator.v_max": 10.0})
    assert again.actuator.v_max == 10.0
    # an untagged override records what it replaced; untouched entries stay
    assert again.provenance["actuator.v_max"] == {"tag": "override", "note": "was 14.0"}
    assert {k: v for k, v in again.provenance.items() if k != "actuator.v_max"} == \
        sc.provenance
    # an overridden tagged value drops its old note; a tagged override keeps its own
    m = sc.with_(**{"plant.params.m": 0.4}).provenance["plant.params.m"]
    assert m["tag"] == "override" and m["note"].startswith("was 0.3 (inferred: ")
    t = sc.with_(**{"plant.params.m": {"value": 0.5, "tag": "unknown", "note": "guess"}})
    assert t.plant.params["m"] == 0.5
    assert t.provenance["plant.params.m"] == {"tag": "unknown", "note": "guess"}
    # batches apply the same rule
    from dynsurf.engine.batch import with_overrides_many
    assert with_overrides_many(sc, [{"plant.params.m": 0.4}])[0].provenance == \
        sc.with_(**{"plant.params.m": 0.4}).provenance
    # and the run records it
    res = ds.simulate(again.with_(**{"simulation.t_final": 0.1, "simulation.dt": 1e-3}),
                      record=False)
    assert res.settings["provenance"]["actuator.v_max"]["tag"] == "override"


def test_horizon_must_be_a_whole_number_of_steps():
    sc = ds.scenario("chen2016/smd-case1")
    with pytest.raises(ds.ScenarioError, match=r"field simulation: t_final must be a whole "
                       r"number of steps dt \(t_final/dt = 12\.5\); the nearest dt that fits is "
                       r"0\.41666"):
        sc.with_(**{"simulation.dt": 0.4})
    ok = sc.with_(**{"simulation.dt": 0.25})
    assert ok.simulation.n_steps * ok.simulation.dt == ok.simulation.t_final


@pytest.mark.parametrize("m, what", [(0.0, "not finite"), (-1.0, "negative")])
def test_a_parameter_that_makes_the_input_gain_singular_is_refused(m, what):
    # the input gain 1/m is evaluated with the values (P1 assumes b > 0, spec §1.2)
    sc = ds.scenario("chen2016/smd-case1")
    with pytest.raises(ds.ScenarioError, match=rf"field plant\.params\.m: .*1/m is {what}"):
        sc.with_(**{"plant.params.m": m})


# ------------------------------------------------------------------ all errors, did you mean
def test_a_file_with_several_errors_reports_all_of_them(tmp_path):
    text = (BASE_TOML.replace("dt = 1e-3", "dt = -1e-3\nsolver = \"euler\"")
            .replace("v_max = 14.0", "v_max = \"abc\"")
            .replace("Gamma = 5.0", "Gama = 5.0")
            .replace("tau = [0.01]", "tau = [0.0]"))
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ds.ScenarioError) as info:
        load(path)
    msg = str(info.value)
    assert "\n" not in msg and "more]" not in msg, msg
    assert msg.startswith(f"{path}: 6 errors: "), msg
    for part in ("field simulation.dt: Input should be greater than 0",
                 "field simulation.solver: Input should be 'rk4', 'adaptive' or 'dopri5'",
                 "field actuator.v_max: Input should be a valid number",
                 "field controller.tau[0]: Input should be greater than 0",
                 "field controller.Gamma: missing required key",
                 "field controller.Gama: unknown key (did you mean 'Gamma'?"):
        assert part in msg, (part, msg)
    # in file order
    assert msg.index("simulation.dt") < msg.index("actuator.v_max") < msg.index("controller")


def test_the_errors_are_also_available_one_by_one(tmp_path):
    from pydantic import ValidationError

    from dynsurf.scenarios.loader import validation_errors
    from dynsurf.scenarios.schema import Simulation

    with pytest.raises(ValidationError) as info:
        Simulation.model_validate({"t_final": -1.0, "dt": "x", "record_every": 0})
    fields = [f for f, _ in validation_errors(info.value)]
    assert fields == ["t_final", "dt", "record_every"]


@pytest.mark.parametrize(("old", "new", "field", "meant"), [
    ("Gamma = 5.0", "gamma = 5.0", "controller.gamma", "Gamma"),
    ("varpi = 1.0", "varphi = 1.0", "controller.varphi", "varpi"),
    ("x0 = [0.0, 0.0]", "x_0 = [0.0, 0.0]", "plant.x_0", "x0"),
    ("[simulation]", "[simulaton]", "simulaton", "simulation"),
    ("terms = [{ amplitude = 1.0, omega = 1.0 }]", "terms = [{ amplitud = 1.0, omega = 1.0 }]",
     "reference.terms[0].amplitud", "amplitude"),
])
def test_a_misspelt_key_suggests_the_right_one(tmp_path, old, new, field, meant):
    path = tmp_path / "bad.toml"
    path.write_text(BASE_TOML.replace(old, new, 1))
    with pytest.raises(ds.ScenarioError) as info:
        load(path)
    msg = str(info.value)
    assert f"field {field}: unknown key (did you mean {meant!r}? allowed: " in msg, msg


def test_a_misspelt_value_of_a_choice_suggests_the_right_one(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(BASE_TOML.replace('type = "saturation"', 'type = "saturaton"', 1))
    with pytest.raises(ds.ScenarioError, match=r"field actuator: .*'saturaton'.*"
                       r"\(did you mean 'saturation'\?\)"):
        load(path)
    path.write_text(BASE_TOML.replace("dt = 1e-3", "dt = 1e-3\nsolver = \"rk\"", 1))
    with pytest.raises(ds.ScenarioError, match=r"simulation.solver: .*did you mean 'rk4'"):
        load(path)


def test_a_misspelt_override_path_suggests_the_right_one():
    sc = ds.from_dict(copy.deepcopy(BASE_P1))
    with pytest.raises(ds.ScenarioError, match=r"field controler.k\[0\]: no field 'controler' "
                       r"\(did you mean 'controller'\?\)"):
        sc.with_(**{"controler.k[0]": 1.0})
    with pytest.raises(ds.ScenarioError, match=r"field controller.Gama: unknown key \(did you "
                       r"mean 'Gamma'\?"):
        sc.with_(**{"controller.Gama": 1.0})
    from dynsurf.scenarios.loader import get_path, scenario_dict
    with pytest.raises(ds.ScenarioError, match=r"no field 'acuator' \(did you mean "
                       r"'actuator'\?\)"):
        get_path(scenario_dict(sc), "acuator.v_max")
    # nothing close: no guess, but the keys that exist
    with pytest.raises(ds.ScenarioError) as info:
        sc.with_(**{"zzz.k": 1.0})
    assert "did you mean" not in str(info.value) and "have: actuator" in str(info.value)


def test_a_misspelt_provenance_tag_suggests_the_right_one(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(BASE_TOML.replace("lambda = 1.0", 'lambda = { value = 1.0, tag = "infered" }'))
    with pytest.raises(ds.ScenarioError, match=r"field controller.lambda: tag must be one of .*"
                       r"\(got 'infered'\) \(did you mean 'inferred'\?\)"):
        load(path)
