# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#   kernelspec:
#     name: python3
#     display_name: Python 3
# ---

# %% [markdown]
# # Tune a controller with `ds.tune`
#
# The shipped spec `chen2016-smd-s1` tunes P1's S1 gains `k1, k2, λ, ϖ` on the
# spring–mass–damper for the mean IAE over plants whose `m, c, k` are drawn ±30 % around
# their nominal values, under the constraints that no run fails and `|v|` stays within the
# saturation (docs/tuning.md).  The full spec runs in well under a minute
# (`dynsurf tune chen2016-smd-s1 --out out/tune`); this notebook loads it as data and makes it
# smaller (fewer generations and draws), so it finishes in seconds.
# `DYNSURF_EXAMPLES_QUICK=1` makes it smaller still (the test suite does).

# %%
import os
import tomllib

import dynsurf as ds
from dynsurf.tuning.spec import resolve_spec

QUICK = os.environ.get("DYNSURF_EXAMPLES_QUICK", "") not in ("", "0")
spec = tomllib.loads(resolve_spec("chen2016-smd-s1").read_text(encoding="utf-8"))
spec["set"]["simulation.t_final"] = 2.0 if QUICK else 5.0
spec["robust"]["n"] = 3 if QUICK else 8
spec["optimizer"].update(popsize=3, maxiter=2 if QUICK else 6, polish=False)
spec["validation"]["n"] = 4 if QUICK else 16
print(spec["description"])

# %%
res = ds.tune(spec)            # no out=: nothing is written (pass a folder to keep and resume)
print(f"  evaluations = {res.evaluations}")
print(f"  objective = {res.objective:.6g}")
print(f"  feasible = {int(res.feasible)}")
for path, value in res.values.items():  # start -> tuned
    label = path.replace("[", ".").replace("]", "")  # controller.k[0] -> controller.k.0
    print(f"  {label} = {res.start[path]:.4g} -> {value:.4g}")

# %% [markdown]
# Validation on fresh draws: the tuned gains against the starting ones (the scenario's).

# %%
val = res.validation
for name in ("tuned", "start"):
    summary = val[name]
    numbers = {k: v for k, v in summary.items() if isinstance(v, int | float)}
    for k, v in list(numbers.items())[:4]:
        print(f"  {name}.{k} = {v:.6g}")
