# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#   kernelspec:
#     name: python3
#     display_name: Python 3
# ---

# %% [markdown]
# # Your own plant
#
# Bring your own plant: a scenario file, the same scenario built in Python, and a batch.
#
# The plant is the non-affine pure-feedback system of ``examples/my_plant.toml``
# (docs/plants.md, "A plant in TOML")::
#
#     x1' = a*x1 + x2 + b*x2**3
#     x2' = -x1 + (1 + b*cos(x1))*v,        y = x1
#
# under P1's scheme S1 behind a 10 N saturation.  The script
#
# 1. loads the TOML file, simulates it and prints its metrics;
# 2. builds the same scenario as a plain dict (:func:`scenario_dict`), validates it with
#    :func:`dynsurf.from_dict` and checks that it gives the same run, to the last bit;
# 3. runs :func:`dynsurf.simulate_batch` over the plant parameter ``a`` (the open-loop
#    instability) and prints one row per run.
#
# Changing parameter values never recompiles the plant: every run of the batch calls the same
# compiled function.  Run it from anywhere: ``python examples/own_plant.py``.  It exits with 1
# if a check fails.

# %%
import sys
import time
from pathlib import Path
from typing import Any

import dynsurf as ds

HERE = Path(__file__).resolve().parent if "__file__" in globals() else Path.cwd()  # notebook
#: Metrics printed for the single run.
METRICS = ("IAE", "ISDE", "IAV", "ISDV", "max_abs_e", "RMS_e", "max_abs_v")
#: Values of ``plant.params.a`` swept by the batch (1.0 is the file's value).
A_VALUES = (0.0, 0.5, 1.0, 2.0, 4.0)


def scenario_dict() -> dict[str, Any]:
    """The scenario of ``my_plant.toml`` as a plain mapping, for :func:`dynsurf.from_dict`.

    Returns
    -------
    dict
        Sections ``scenario``, ``simulation``, ``plant``, ``actuator``, ``reference`` and
        ``controller``, with the same values as the TOML file.
    """
    return {
        "scenario": {"name": "my-plant",
                     "description": "x1' = a x1 + x2 + b x2^3, x2' = -x1 + (1 + b cos x1) v"},
        "simulation": {"t_final": 10.0, "dt": 2.5e-4},
        "plant": {
            "type": "expr",
            "states": ["x1", "x2"],
            "inputs": ["v"],
            "outputs": ["x1"],
            "f": ["a*x1 + x2 + b*x2**3", "-x1 + (1 + b*cos(x1))*v"],
            "params": {"a": 1.0, "b": 0.1},
            "x0": [0.2, 0.0],
        },
        "actuator": {"type": "saturation", "v_max": 10.0},
        "reference": {"type": "sinusoids", "terms": [{"amplitude": 0.5, "omega": 1.0}]},
        "controller": {"type": "chen2016", "k": [10.0, 8.0], "tau": [0.01], "lambda": 5.0,
                       "delta": 0.5, "sigma": 0.01, "Gamma": 5.0, "varpi": 10.0,
                       "r": [1.0, 5.0, 5.0, -0.1]},
    }


def _status(st: ds.Status) -> str:
    """A run's status in words, without ``=`` (the tests read ``name = value`` lines).

    Parameters
    ----------
    st : dynsurf.Status
        How the run ended.

    Returns
    -------
    str
        ``"ok"``, or e.g. ``"diverged at t 4.799 s (signal 'u')"``.
    """
    return "ok" if st.ok else f"{st.name} at t {st.time:.4g} s ({st.where})"


# %% [markdown]
# ## 1. The TOML file
#
# Load `my_plant.toml`, simulate it, print its metrics.

# %%
failures: list[str] = []
sc = ds.load(HERE / "my_plant.toml")
res = ds.simulate(sc)
met = res.metrics()
print(f"{sc.scenario.name} (examples/my_plant.toml): {_status(res.status)}")
for name in METRICS:
    print(f"  {name} = {met[name]:.6g}")

# %% [markdown]
# ## 2. The same scenario, built in Python
#
# A plain dict validated by `ds.from_dict` gives the same scenario and the same run, to the
# last bit.

# %%
sc_py = ds.from_dict(scenario_dict())
met_py = ds.simulate(sc_py).metrics()
same = sc_py.model_dump() == sc.model_dump() and met_py == met
print(f"the dict built in Python gives the same scenario and metrics: {same}")
if not same:
    failures.append("from_dict(scenario_dict()) differs from my_plant.toml")

# %% [markdown]
# ## 3. A batch over a plant parameter
#
# No recompilation: only values change between the runs.

# %%
t0 = time.perf_counter()
br = ds.simulate_batch(sc, [{"plant.params.a": a} for a in A_VALUES])
wall = time.perf_counter() - t0
print(f"simulate_batch over plant.params.a ({len(br)} runs, {wall:.2f} s):")
print(f"  {'a':>5}  {'IAE':>10}  {'RMS e':>10}  status")
for a, m, st in zip(A_VALUES, br.metrics, br.status, strict=True):
    print(f"  {a:5.2f}  {m['IAE']:10.4g}  {m['RMS_e']:10.4g}  {_status(st)}")
base_row = br.metrics[A_VALUES.index(sc.plant.params["a"])]
if base_row != met:
    failures.append("the batch run at the file's a differs from ds.simulate")
print(f"the batch run at the file's a ({sc.plant.params['a']}) equals ds.simulate: "
      f"{base_row == met}")

# %%
for f in failures:
    print(f"CHECK FAILED: {f}", file=sys.stderr)
if failures:
    sys.exit(1)
