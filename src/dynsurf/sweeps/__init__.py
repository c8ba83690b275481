"""Sweeps and Monte Carlo at scale: spec → plan → chunks → executor → columnar store.

Examples
--------
>>> from dynsurf import sweeps
>>> rep = sweeps.run_sweep("chen2016-table3", "out/t3")      # doctest: +SKIP
>>> sweeps.read_results("out/t3").to_pandas()               # doctest: +SKIP
>>> print(sweeps.summarize("out/t3").text)                  # doctest: +SKIP

pyarrow (results store) and dask.distributed (``scheduler=``) are optional dependencies:
``pip install 'dynsurf[sweep]'``.
"""

from dynsurf.sweeps.driver import SweepReport, run_sweep
from dynsurf.sweeps.plan import Plan, make_plan
from dynsurf.sweeps.spec import LoadedSpec, SweepError, SweepSpec, load_spec, shipped_specs
from dynsurf.sweeps.store import read_manifest, read_results, read_series
from dynsurf.sweeps.summary import Summary, summarize

__all__ = ["LoadedSpec", "Plan", "Summary", "SweepError", "SweepReport", "SweepSpec",
           "load_spec", "make_plan", "read_manifest", "read_results", "read_series",
           "run_sweep", "shipped_specs", "summarize"]
