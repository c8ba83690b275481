"""The examples of ``examples/`` run, and the cross-paper scenarios do what docs/plants.md says.

* every ``examples/*.py`` is a jupytext "percent" script (it opens as a notebook: a header
  and ``# %%`` cells) and runs in a subprocess (the interpreter running the tests, from the
  repository root, with ``DYNSURF_EXAMPLES_QUICK=1`` for short runs) and exits 0, and every
  ``name = value`` line it prints holds finite numbers; an example whose optional extra is
  not installed (the Dask sweep) is skipped with the reason;
* every ``examples/*.toml`` loads with :func:`dynsurf.load` and simulates to its horizon;
* the code of docs/plants.md runs: its Python blocks in order, in one namespace (their
  ``assert`` lines check what the text says), its full TOML scenario is ``my_plant.toml``
  verbatim, and each TOML fragment (first line ``# fragment: SCENARIO``) is valid in the
  scenario it names;
* the two built-ins ``cross/…`` load, simulate and end with the status that the summary table
  of docs/plants.md ("Cross-paper scenarios") gives, and show the effects the text describes.
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import dynsurf as ds
from dynsurf.scenarios.loader import resolve

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
DOC = ROOT / "docs" / "plants.md"
SCRIPTS = sorted(EXAMPLES.glob("*.py"))
TOMLS = sorted(EXAMPLES.glob("*.toml"))
CROSS = ["cross/chen2016-smd-backlash", "cross/liu2016-corrected-saturation"]

#: ``  name = value`` or ``  name = before -> after (+x %)``.
_METRIC = re.compile(r"^\s+(?P<name>[\w.%|]+) = (?P<a>\S+)"
                     r"(?: -> (?P<b>\S+)(?: \((?P<pct>[-+]\S+) %\))?)?$")
#: Names each script must print (a subset of what it prints).
REQUIRED = {
    "own_plant.py": {"IAE", "ISDE", "IAV", "ISDV", "max_abs_e", "RMS_e", "max_abs_v"},
    "cross_paper.py": {"IAE", "max_abs_u", "v_time_at_limit_%", "sub1.min_margin",
                       "sub3.min_rel_margin", "sub2.max_abs_u", "sub3.max_abs_u_after_1s"},
    "realtime_loop.py": {"samples", "overruns", "latency_median_us", "latency_p99_us",
                         "abs_e_end"},
    "reproduce_table.py": {"S1.IAE", "S2.ISDE", "S3.IAV", "S1.ISDV"},
    "monte_carlo.py": {"runs", "runs_ok", "IAE_median", "IAE_p95", "corr_m_IAE"},
    "dask_sweep.py": {"runs", "chunks_computed", "complete", "IAE_max",
                      "chunks_skipped_on_rerun"},
    "tuning.py": {"evaluations", "objective", "feasible", "tuned.objective",
                  "start.objective"},
}
#: Modules an example needs beyond the core dependencies (an optional extra).
NEEDS = {"dask_sweep.py": ("distributed", "pyarrow")}


def _metrics(stdout: str) -> dict[str, list[float]]:
    """Every ``name = …`` line of ``stdout`` as floats; fails on a malformed one."""
    out: dict[str, list[float]] = {}
    for line in stdout.splitlines():
        if " = " not in line:
            continue
        m = _METRIC.match(line)
        assert m, f"a line with ' = ' that is not 'name = value[ -> value]': {line!r}"
        vals = [float(m[k]) for k in ("a", "b", "pct") if m[k] is not None]
        out.setdefault(m["name"], []).extend(vals)
    return out


def test_every_example_is_listed_in_the_readme():
    readme = (EXAMPLES / "README.md").read_text(encoding="utf-8")
    files = SCRIPTS + TOMLS
    assert len(SCRIPTS) >= 2 and len(TOMLS) >= 2
    for path in files:
        assert f"`{path.name}`" in readme, f"{path.name} is not described in examples/README.md"


@pytest.mark.parametrize("script", SCRIPTS, ids=[p.name for p in SCRIPTS])
def test_example_is_a_jupytext_percent_script(script):
    text = script.read_text(encoding="utf-8")
    assert text.startswith("# ---\n# jupyter:\n"), f"{script.name}: no jupytext header"
    assert "#     formats: py:percent" in text.split("# ---", 2)[1]
    cells = re.findall(r"^# %%( \[markdown\])?$", text, re.M)
    assert cells and any(c == "" for c in cells), f"{script.name}: no '# %%' code cell"


def test_the_required_examples_exist():
    names = {p.name for p in SCRIPTS}
    assert {"reproduce_table.py", "own_plant.py", "monte_carlo.py", "dask_sweep.py",
            "tuning.py"} <= names


@pytest.mark.parametrize("script", SCRIPTS, ids=[p.name for p in SCRIPTS])
def test_example_script_runs_and_prints_finite_metrics(script, tmp_path):
    import importlib.util

    missing = [m for m in NEEDS.get(script.name, ()) if importlib.util.find_spec(m) is None]
    if missing:
        pytest.skip(f"{script.name} needs {', '.join(missing)} (pip install 'dynsurf[sweep]')")
    env = dict(os.environ, DYNSURF_EXAMPLES_QUICK="1", DYNSURF_EXAMPLES_OUT=str(tmp_path))
    proc = subprocess.run([sys.executable, str(script)], cwd=ROOT, capture_output=True,
                          text=True, timeout=600, env=env)
    assert proc.returncode == 0, f"{script.name} exited {proc.returncode}:\n{proc.stderr[-3000:]}"
    found = _metrics(proc.stdout)
    assert len(found) >= 5, f"{script.name} printed too few metrics:\n{proc.stdout}"
    missing = REQUIRED.get(script.name, set()) - set(found)
    assert not missing, f"{script.name} did not print {sorted(missing)}"
    for name, vals in found.items():
        assert all(math.isfinite(v) for v in vals), f"{script.name}: {name} = {vals}"


@pytest.mark.parametrize("path", TOMLS, ids=[p.name for p in TOMLS])
def test_example_scenario_loads_and_runs(path):
    sc = ds.load(path)
    res = ds.simulate(sc, on_failure="raise")
    assert res.ok and math.isclose(res.t[-1], sc.simulation.t_final)
    met = res.metrics()
    assert all(math.isfinite(v) for v in met.values()), met
    assert met["max_abs_e"] < 1.0  # the loop tracks (the references are below 1 in size)


def test_actuator_chain_example_applies_its_blocks_in_order():
    sc = ds.load(EXAMPLES / "actuator_chain.toml")
    assert [b.type for b in sc.actuator_list()] == ["dead_zone", "rate_limit", "saturation"]
    res = ds.simulate(sc)
    u, v, t = res["u"], res["v"], res.t
    v_max, rate = 14.0, 150.0
    assert np.max(np.abs(v)) <= v_max and np.max(np.abs(u)) > v_max  # the saturation bites
    slope = np.abs(np.diff(v)) / np.diff(t)
    assert np.max(slope) <= rate * (1 + 1e-9)  # clipping after the rate limit keeps its bound
    assert np.max(slope) > 0.99 * rate  # and the rate limit bites
    assert v[0] == 0.0  # rate limit starts at y0 = 0


def test_my_plant_toml_is_the_dict_of_own_plant_py():
    sys.path.insert(0, str(EXAMPLES))
    try:
        from own_plant import scenario_dict
    finally:
        sys.path.remove(str(EXAMPLES))
    assert ds.from_dict(scenario_dict()).model_dump() == ds.load(
        EXAMPLES / "my_plant.toml").model_dump()


def _doc_blocks(lang: str) -> list[str]:
    """The fenced code blocks of docs/plants.md in language ``lang``, in order."""
    text = DOC.read_text(encoding="utf-8")
    blocks = re.findall(rf"^( *)```{lang}\n(.*?)^\1```", text, re.S | re.M)
    return [re.sub(rf"^{indent}", "", body, flags=re.M) for indent, body in blocks]


def test_doc_python_blocks_run(capsys):
    blocks = _doc_blocks("python")
    assert len(blocks) >= 4
    namespace: dict[str, Any] = {"__name__": "docs_plants"}
    for i, code in enumerate(blocks):
        exec(compile(code, f"docs/plants.md python block {i}", "exec"), namespace)
    out = capsys.readouterr().out
    assert "operator '^' is not allowed" in out and "given − derived = -b*x2**3" in out


def test_doc_toml_blocks_are_valid():
    blocks = _doc_blocks("toml")
    full = [b for b in blocks if not b.startswith("# fragment:")]
    assert full == [(EXAMPLES / "my_plant.toml").read_text(encoding="utf-8")]
    fragments = [b for b in blocks if b.startswith("# fragment:")]
    assert len(fragments) >= 2
    for frag in fragments:
        name = frag.splitlines()[0].split(":", 1)[1].strip()
        raw = tomllib.loads(resolve(name).read_text(encoding="utf-8"))
        raw.update(tomllib.loads(frag))  # a fragment replaces whole top-level tables
        raw["simulation"]["t_final"] = 0.2
        res = ds.simulate(ds.from_dict(raw, src=f"docs fragment for {name}"))
        assert res.ok, (name, res.status.message)


def _doc_status(name: str) -> str:
    """The status the summary table of docs/plants.md gives for ``name``."""
    text = DOC.read_text(encoding="utf-8")
    section = text.split("## Cross-paper scenarios", 1)[1]
    m = re.search(rf"^\|\s*`{re.escape(name)}`\s*\|\s*([a-z ]+?)\s*\|", section, re.M)
    assert m, f"docs/plants.md has no summary row for {name}"
    return m.group(1)


@pytest.mark.parametrize("name", CROSS)
def test_cross_scenario_status_is_the_documented_one(name):
    sc = ds.load(name)
    assert sc.scenario.name == name
    res = ds.simulate(sc, on_failure="ignore")
    assert res.status.name == _doc_status(name), res.status.message


def test_p1_behind_backlash_costs_accuracy_and_the_saturation_still_bites():
    paper = ds.simulate(ds.scenario("chen2016/smd-case1")).metrics()
    sc = ds.scenario("cross/chen2016-smd-backlash")
    assert [b.type for b in sc.actuator_list()] == ["backlash_hysteresis", "saturation"]
    res = ds.simulate(sc)
    cross = res.metrics()
    assert cross["max_abs_v"] == 14.0 and np.max(np.abs(res["u"])) > 14.0
    # docs/plants.md: IAE 0.1621 -> 0.1784 (+10 %), max|e| 0.097 -> 0.1105 (+14 %)
    assert math.isclose(cross["IAE"], 0.1784, rel_tol=2e-3)
    assert 1.05 < cross["IAE"] / paper["IAE"] < 1.15
    assert 1.08 < cross["max_abs_e"] / paper["max_abs_e"] < 1.20


def test_p2_corrected_behind_saturation_keeps_its_bounds_with_clipped_inputs():
    sc = ds.scenario("cross/liu2016-corrected-saturation")
    assert sc.controller.variant == "corrected"
    assert [s.c_bar for s in sc.controller.subsystems] == [1.0, 1.0, 1.0]
    limits = list(sc.actuator.v_max)
    res = ds.simulate(sc)
    for j, limit in enumerate(limits, start=1):
        assert res[f"t_first_violation{j}"][-1] < 0.0  # never left its bounds
        assert res[f"min_margin{j}"][-1] > 0.0
        u_max = res.metrics(f"e{j}", f"u{j}")["max_abs_v"]
        v_max = res.metrics(f"e{j}", f"v{j}")["max_abs_v"]
        assert u_max == limit and v_max > 2.5 * limit  # clipped; the law winds up past it
    # docs/plants.md: one channel limited at a time, the loop breaks just below these levels
    ovs = [{"actuator.v_max": [26.0, 1e9, 1e9]}, {"actuator.v_max": [26.5, 1e9, 1e9]}]
    br = ds.simulate_batch(sc, ovs)
    assert [s.name for s in br.status] == ["bound violated", "ok"]
