# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#   kernelspec:
#     name: python3
#     display_name: Python 3
# ---

# %% [markdown]
# # Monte Carlo: how robust is S1 to the plant it does not know?
#
# P1's controller never uses the mass, damping or stiffness of the spring–mass–damper
# (spec §2.1).  Draw them uniformly within ±30 % of their nominal values, run every plant
# with `ds.monte_carlo` (compiled, in threads, metrics accumulated online, no time series
# kept) and look at the spread of the IAE.  Set `DYNSURF_EXAMPLES_QUICK=1` for a short run
# (the test suite does); `DYNSURF_EXAMPLES_OUT` is where the figure goes (default: a
# temporary folder).

# %%
import os
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt  # headless (no display): matplotlib picks Agg by itself
import numpy as np

import dynsurf as ds

QUICK = os.environ.get("DYNSURF_EXAMPLES_QUICK", "") not in ("", "0")
OUT = Path(os.environ.get("DYNSURF_EXAMPLES_OUT") or tempfile.mkdtemp(prefix="dynsurf-mc-"))
N = 64 if QUICK else 1000

base = ds.scenario("chen2016/smd-case1")
if QUICK:
    base = base.with_(**{"simulation.t_final": 2.0, "simulation.dt": 1e-3})
draws = {f"plant.params.{p}": ("rel_uniform", -0.3, 0.3) for p in ("m", "c", "k")}
batch = ds.monte_carlo(base, draws, n=N, seed=2016)
print(batch)  # one line (in a notebook, `batch` alone shows a small table)

# %%
iae = batch.metric("IAE")
ok = batch.ok
print(f"  runs = {len(batch)}")
print(f"  runs_ok = {int(ok.sum())}")
print(f"  IAE_median = {np.median(iae[ok]):.6g}")
print(f"  IAE_p05 = {np.percentile(iae[ok], 5):.6g}")
print(f"  IAE_p95 = {np.percentile(iae[ok], 95):.6g}")
print(f"  wall_s = {batch.wall_time_s:.3g}")

# %% [markdown]
# The distribution of the IAE, and the IAE against the drawn mass (with the saturation
# bounding the control effort, the mass matters most).

# %%
m = np.array([ov["plant.params.m"] for ov in batch.overrides])
fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.5), layout="constrained")
a1.hist(iae[ok], bins=30, color="C0")
a1.set(xlabel="IAE", ylabel="runs", title=f"{int(ok.sum())} plants, m, c, k ±30 %")
a2.scatter(m[ok], iae[ok], s=6)
a2.set(xlabel="m (kg)", ylabel="IAE")
path = OUT / "monte_carlo_iae.png"
fig.savefig(path, dpi=120)
plt.close(fig)
print(f"figure: {path}")
print(f"  corr_m_IAE = {np.corrcoef(m[ok], iae[ok])[0, 1]:.4g}")
