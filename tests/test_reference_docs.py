"""The parameter reference is generated from the schema and in sync; docs/scenarios.md runs."""

from __future__ import annotations

import copy
import re
import tomllib
from pathlib import Path

import pytest
from pydantic import BaseModel

import dynsurf as ds
from dynsurf.scenarios import reference, schema
from dynsurf.scenarios.loader import resolve

ROOT = Path(__file__).resolve().parents[1]
PARAMETERS = ROOT / "docs" / "reference" / "parameters.md"
SCENARIOS = ROOT / "docs" / "scenarios.md"


def _models() -> list[type[BaseModel]]:
    return [m for m in vars(schema).values() if isinstance(m, type) and issubclass(m, BaseModel)
            and m.__module__ == schema.__name__ and m.model_fields]


def test_the_committed_parameter_reference_is_in_sync():
    committed = PARAMETERS.read_text(encoding="utf-8") if PARAMETERS.exists() else ""
    assert committed == reference.parameters_markdown(), (
        f"docs/reference/parameters.md is out of date with src/dynsurf/scenarios/schema.py; "
        f"rewrite it with `{reference.COMMAND}`")


def test_every_field_of_the_schema_has_a_description():
    missing = [f"{m.__name__}.{name}" for m in _models()
               for name, info in m.model_fields.items() if not (info.description or "").strip()]
    assert not missing, f"fields without a description (Field(description=...)): {missing}"


def test_every_model_and_field_is_in_the_reference():
    text = reference.parameters_markdown()
    for m in _models():
        if m is schema.Scenario:
            continue
        kinds = reference._kind(m)
        head = reference._title(m) if kinds else None
        sections = [s for s in text.split("\n#") if head is None or head in s.split("\n")[0]]
        keys = {f"`{info.alias or name}`" for name, info in m.model_fields.items()}
        assert any(all(f"| {k} |" in s for k in keys) for s in sections), m.__name__


def test_the_reference_states_units_ranges_and_equations():
    # (the generator escapes _ and * in prose so that k_1 s_1 is no emphasis)
    text = reference.parameters_markdown().replace("\\_", "_").replace("\\*", "*")
    rows = {m.group(1): m.group(0) for m in re.finditer(r"^\| `(\w+)` \|.*$", text, re.M)}
    # P1's adaptive-law constants: meaning, range, unit column and equation (issue 13)
    assert "number ≥ 0" in rows["varpi"] and "P1 eq. 46" in rows["varpi"]
    assert "ϖ" in rows["varpi"] and "Γ" in rows["Gamma"] and "σ" in rows["sigma"]
    assert "list (length 4) of number" in rows["r"] and "P1 eq. 20" in rows["r"]
    tau = next(r for r in text.splitlines() if r.startswith("| `tau` | list (length 1–8)"))
    assert "| s |" in tau and "τ_2..τ_n" in tau
    # a default and a choice are taken from the types, not written by hand
    assert '| `"rk4"` |' in rows["solver"] and '`"rk4"` \\| `"adaptive"`' in rows["solver"]
    assert "*required*" in rows["t_final"] and "integer ≥ 1" in rows["record_every"]


def test_the_generator_writes_the_file(tmp_path):
    out = tmp_path / "reference" / "parameters.md"
    assert reference.main([str(out)]) == 0
    assert out.read_text(encoding="utf-8") == reference.parameters_markdown()


# ------------------------------------------------------------------ docs/scenarios.md runs
def _blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", SCENARIOS.read_text(encoding="utf-8"), re.S)


@pytest.mark.parametrize("i", range(len(_blocks("python"))))
def test_the_python_examples_of_the_scenarios_page_run(i):
    exec(compile(_blocks("python")[i], f"docs/scenarios.md[python {i}]", "exec"), {})


def test_the_plant_example_of_the_scenarios_page_is_a_valid_plant():
    (block,) = _blocks("toml")
    base = tomllib.loads(resolve("chen2016/smd-case1").read_text(encoding="utf-8"))
    data = copy.deepcopy(base)
    data["plant"] = tomllib.loads(block)["plant"]
    sc = ds.from_dict(data)
    assert sc.plant.order == 2 and sc.plant.params["a2"] == 2.0


def test_the_error_example_of_the_scenarios_page_is_what_the_loader_says():
    data = tomllib.loads(resolve("chen2016/smd-case1").read_text(encoding="utf-8"))
    data["simulation"]["dt"] = -1e-3
    data["simulation"]["solver"] = "rk44"
    data["controller"]["Gama"] = data["controller"].pop("Gamma")
    with pytest.raises(ds.ScenarioError) as info:
        ds.from_dict(data, "bad.toml")
    page = " ".join(SCENARIOS.read_text(encoding="utf-8").split())
    shown = re.search(r"`(bad\.toml: 4 errors: .*?allowed: )…\)`", page).group(1)
    assert str(info.value).startswith(shown), (shown, str(info.value))
