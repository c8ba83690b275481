"""Expand a sweep spec into a deterministic list of runs with stable ids, cut into chunks.

Runs are numbered ``0 … N−1``: the grid points in the order of the ``[[grid]]`` entries (the
last axis varies fastest), and for each grid point the ``n`` draws in draw order, the same
draws for every grid point (common random numbers, so schemes are compared on the same
plants).  Draws come from ``numpy.random.Generator(PCG64(seed))``: uniform numbers mapped
through each distribution's inverse CDF (independently for ``random``; one stratified,
shuffled column per parameter for ``lhs``).

The plan's hash (SHA-256 over the resolved base scenario, every run's parameters, the kept
metrics and signals and the chunking) identifies the sweep: a results directory made by
another plan is refused.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dynsurf.scenarios.loader import scenario_dict
from dynsurf.sweeps.spec import LoadedSpec

#: Added to draws in [0, 1) so that the inverse CDF is never evaluated at exactly 0.
_HALF_ULP = 2.0 ** -54


def _unit_draws(mode: str, n: int, d: int, seed: int) -> np.ndarray:
    rng = np.random.Generator(np.random.PCG64(seed))
    if mode == "random":
        return rng.random((n, d)) + _HALF_ULP
    u = np.empty((n, d))
    for j in range(d):
        u[:, j] = (rng.permutation(n) + rng.random(n)) / n
    return np.clip(u, _HALF_ULP, 1.0 - _HALF_ULP)


@dataclass
class Plan:
    """Every run of a sweep.

    Attributes
    ----------
    loaded : LoadedSpec
    paths : list of str
        Swept parameter paths (grid axes, then drawn parameters).
    columns : dict
        ``path -> list`` of values, one per run (run id = index).
    chunk_size : int
    hash : str
        Hex SHA-256 identifying the sweep.
    """

    loaded: LoadedSpec
    paths: list[str]
    columns: dict[str, list[Any]]
    chunk_size: int
    hash: str = field(default="")

    @property
    def n_runs(self) -> int:
        """Number of runs."""
        return len(next(iter(self.columns.values()))) if self.columns else 0

    @property
    def n_chunks(self) -> int:
        """Number of chunks."""
        return -(-self.n_runs // self.chunk_size)

    def chunk_runs(self, k: int) -> range:
        """Run ids of chunk ``k``."""
        lo = k * self.chunk_size
        return range(lo, min(lo + self.chunk_size, self.n_runs))

    def overrides(self, run_id: int) -> dict[str, Any]:
        """Dotted-path overrides of one run."""
        return {p: self.columns[p][run_id] for p in self.paths}


def _py(v: Any) -> Any:
    return v.item() if isinstance(v, np.generic) else v


def make_plan(loaded: LoadedSpec) -> Plan:
    """Expand a loaded spec into its :class:`Plan`."""
    spec = loaded.spec
    grid_pts = list(itertools.product(*[ax.points() for ax in spec.grid])) or [()]
    n = spec.n_draws
    cols: dict[str, list[Any]] = {p: [] for p in spec.paths}
    if spec.params:
        u = _unit_draws(spec.mode, n, len(spec.params), spec.seed)
        draws = [[float(x) for x in pd.distribution.ppf(u[:, j])]
                 for j, pd in enumerate(spec.params)]
    else:
        draws = []
    for g in grid_pts:
        for ax, v in zip(spec.grid, g, strict=True):
            cols[ax.path].extend([_py(v)] * n)
        for pd, col in zip(spec.params, draws, strict=True):
            cols[pd.path].extend(col)
    plan = Plan(loaded, spec.paths, cols, spec.chunk_size)
    plan.hash = plan_hash(plan)
    return plan


def plan_hash(plan: Plan) -> str:
    """SHA-256 of everything that determines the sweep's rows."""
    spec = plan.loaded.spec
    doc = {
        "base": scenario_dict(plan.loaded.base),
        "paths": plan.paths,
        "columns": plan.columns,
        "metrics": plan.loaded.metrics,
        "signals": spec.signals,
        "series": spec.series,
        "chunk_size": plan.chunk_size,
    }
    text = json.dumps(doc, sort_keys=True, default=repr, allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()
