# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#   kernelspec:
#     name: python3
#     display_name: Python 3
# ---

# %% [markdown]
# # A sweep on a Dask cluster
#
# A sweep file (docs/sweeps.md) names a base scenario and the parameters to vary; `run_sweep`
# splits it into chunks, sends them to a scheduler and writes one Parquet file per finished
# chunk, so an interrupted sweep resumes where it stopped.  Here the scheduler is a
# `distributed.LocalCluster` on this machine; on a real cluster pass its address instead
# (`scheduler="tcp://host:8786"`, or `dynsurf sweep SPEC --scheduler tcp://host:8786`).
# Needs the `sweep` extra: `pip install "dynsurf[sweep]"` (dask, distributed, pyarrow).
# `DYNSURF_EXAMPLES_QUICK=1` runs a short sweep (the test suite does).

# %%
import os
import tempfile
from pathlib import Path

import distributed

from dynsurf.sweeps import read_results, run_sweep

QUICK = os.environ.get("DYNSURF_EXAMPLES_QUICK", "") not in ("", "0")
OUT = Path(os.environ.get("DYNSURF_EXAMPLES_OUT") or tempfile.mkdtemp(prefix="dynsurf-sweep-"))

# The IAE of P1's S1 versus the saturation level and the stiffness (a 2-D grid).
spec_text = f"""
name = "example-grid"
base = "chen2016/smd-case1"
mode = "grid"
chunk_size = 4
metrics = ["IAE", "IAV", "max_abs_v"]

[set]
"simulation.t_final" = {1.0 if QUICK else 5.0}

[[grid]]
path = "actuator.v_max"
values = [8.0, 10.0, 14.0]

[[grid]]
path = "plant.params.k"
values = [{'2.625, 4.875' if QUICK else '2.625, 3.0, 3.75, 4.5, 4.875'}]
"""
spec = OUT / "example-grid.toml"
spec.write_text(spec_text, encoding="utf-8")

# %% [markdown]
# Two workers in this process (`processes=False`): the compiled kernels release the GIL, so
# threads run in parallel.  Worker *processes* (`processes=True`, or `dask worker` on other
# machines) need a script whose top level is guarded by `if __name__ == "__main__":`, since
# each new process imports it again.

# %%
with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                              dashboard_address=None, silence_logs=40) as cluster, \
        distributed.Client(cluster) as client:
    report = run_sweep(spec, OUT / "results", scheduler=client, progress=False)
print(f"  runs = {report.n_runs}")
print(f"  chunks = {report.n_chunks}")
print(f"  chunks_computed = {report.computed}")
print(f"  complete = {int(report.complete)}")

# %% [markdown]
# The rows, one per run: the swept values, the metrics and the status.

# %%
rows = read_results(OUT / "results").to_pydict()
for v, k, iae in zip(rows["actuator.v_max"], rows["plant.params.k"], rows["IAE"], strict=True):
    print(f"  IAE.vmax{v:g}.k{k:g} = {iae:.6g}")
print(f"  IAE_max = {max(rows['IAE']):.6g}")

# %% [markdown]
# Running it again skips every finished chunk (nothing is recomputed):

# %%
again = run_sweep(spec, OUT / "results", workers=0, progress=False)
print(f"  chunks_skipped_on_rerun = {again.skipped}")
