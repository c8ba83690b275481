"""Expand a sweep spec into a deterministic list of runs with stable ids, cut into chunks.

Runs are numbered ``0 … N−1``: the grid points in the order of the ``[[grid]]`` entries (the
last axis varies fastest), and for each grid point the ``n`` draws in draw order, the same
draws for every grid point (common random numbers, so schemes are compared on the same
plants).  Draws come from ``numpy.random.Generator(PCG64(seed))``: uniform numbers mapped
through each distribution's inverse CDF (independently for ``random``; one stratified,
shuffled column per parameter for ``lhs``).

The plan's hash (SHA-256 over the resolved base scenario, every run's parameters, the kept
metrics and signals and the chunking) identifies the sweep: a results directory made by
another plan is refused.  The code that computes the rows is identified apart, by
:func:`code_identity` (dynsurf's version and the hash of its sources, no path or time): the
driver refuses to resume a results directory whose rows another code version computed
(:func:`dynsurf.sweeps.driver.run_sweep`, ``allow_code_change``).  :attr:`Plan.identity`
combines both.

Size guards, before anything runs (one-line :class:`SweepError` with the estimate):

* the plan is estimated before it is built: more than ``DYNSURF_MAX_PLAN_MB`` (default
  :data:`MAX_PLAN_MB`) of memory is refused;
* every run costs ``t_final / dt`` steps: a run of more than ``DYNSURF_MAX_RUN_STEPS``
  (default :data:`MAX_RUN_STEPS`) steps, or a sweep of more than ``DYNSURF_MAX_SWEEP_STEPS``
  (default :data:`MAX_SWEEP_STEPS`) steps in all, is refused.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dynsurf.scenarios.loader import scenario_dict
from dynsurf.sweeps.spec import LoadedSpec, SweepError

#: Added to draws in [0, 1) so that the inverse CDF is never evaluated at exactly 0.
_HALF_ULP = 2.0 ** -54

#: Default memory limit of a plan, in MB (``DYNSURF_MAX_PLAN_MB`` overrides it).
MAX_PLAN_MB = 1024.0
#: Default limit of one run, in steps ``t_final / dt`` (``DYNSURF_MAX_RUN_STEPS``).
MAX_RUN_STEPS = 1e9
#: Default limit of a whole sweep, in steps (``DYNSURF_MAX_SWEEP_STEPS``).
MAX_SWEEP_STEPS = 1e13
#: Steps per second of one core assumed by the cost estimates (measured: 1.2–1.5 M/s for a
#: second-order plant; higher orders and MIMO loops are slower).
NOMINAL_STEPS_PER_S = 1e6
#: Values per slice when the plan hash is computed (bounds its working memory).
_HASH_SLICE = 1 << 16


# ----------------------------------------------------------------------------- code identity
def source_hash() -> str:
    """Hash of dynsurf's sources (:func:`dynsurf._numba_cache.source_hash`).

    The one place the sweep identity reads it: tests replace this function to simulate a
    code change.
    """
    from dynsurf._numba_cache import source_hash as package_source_hash

    return package_source_hash()


def code_identity() -> str:
    """``VERSION+SOURCEHASH`` of the dynsurf that computes rows (e.g. ``0.1.0+4fc0…``).

    The same for the same code in any process on any machine: it hashes the relative paths
    and contents of the package's ``.py`` files, not where they are installed, nor when.
    """
    from dynsurf import __version__

    return f"{__version__}+{source_hash()}"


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
        Hex SHA-256 identifying the sweep's runs (:func:`plan_hash`).
    code : str
        :func:`code_identity` of the code planning it (which computes its rows).
    """

    loaded: LoadedSpec
    paths: list[str]
    columns: dict[str, list[Any]]
    chunk_size: int
    hash: str = field(default="")
    code: str = field(default="")

    @property
    def identity(self) -> str:
        """Hex SHA-256 of :attr:`hash` and :attr:`code`: the runs and the code computing them."""
        return hashlib.sha256(f"{self.hash}\n{self.code}".encode()).hexdigest()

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


def _env_limit(name: str, default: float) -> float:
    """A positive limit from the environment variable ``name`` (``default`` when unset)."""
    text = os.environ.get(name, "").strip()
    if not text:
        return default
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not value > 0:
        raise SweepError(f"{name} must be a positive number (got {text!r})")
    return value


def _duration(seconds: float) -> str:
    """A rough duration: ``40 s``, ``12 min``, ``3.1 h``, ``12 days``, ``3.2e+04 years``."""
    for unit, size in (("years", 365.25 * 86400), ("days", 86400.0), ("h", 3600.0),
                       ("min", 60.0)):
        if seconds >= 2 * size:
            return f"{seconds / size:.3g} {unit}"
    return f"{seconds:.2g} s"


def plan_size(loaded: LoadedSpec) -> tuple[int, float]:
    """Runs of the plan of ``loaded`` and the memory it takes to build, without building it.

    Returns
    -------
    n_runs : int
    nbytes : float
        Estimated peak bytes of :func:`make_plan`: the Python lists of :attr:`Plan.columns`
        (8 bytes a value, plus a float object for every drawn value) and the draw arrays.
    """
    spec = loaded.spec
    n_grid = math.prod(len(ax.points()) for ax in spec.grid)
    n = spec.n_draws
    d = len(spec.params)
    n_runs = n_grid * n
    # list slots (8 B a value), a float object per drawn value (24 B), the step counts (16 B)
    per_run = 8.0 * len(spec.grid) + 32.0 * d + 16.0
    draws = 0.0
    if d:  # uniforms, the inverse CDF's temporaries, the lists of drawn floats
        draws = 8.0 * n * d + 48.0 * n + 32.0 * n * d
        if spec.mode == "lhs":
            draws += 16.0 * n  # a permutation and its jitter
    return n_runs, n_runs * per_run + draws + 1e6


def check_size(loaded: LoadedSpec) -> int:
    """Refuse a plan whose estimated memory is over ``DYNSURF_MAX_PLAN_MB``; return its runs.

    Raises
    ------
    SweepError
        One line with the estimate and the limit.
    """
    limit = _env_limit("DYNSURF_MAX_PLAN_MB", MAX_PLAN_MB)
    n_runs, nbytes = plan_size(loaded)
    mb = nbytes / 1e6
    if mb > limit:
        raise SweepError(
            f"{loaded.src}: the plan has {n_runs:,} runs and would take about {mb:,.0f} MB "
            f"of memory to build (limit {limit:,.0f} MB, DYNSURF_MAX_PLAN_MB): lower n or the "
            f"grid, split the sweep into several, or raise DYNSURF_MAX_PLAN_MB")
    return n_runs


def _numbers(values: list[Any]) -> np.ndarray:
    """Values as floats; anything not a number is nan (such a run fails its validation)."""
    try:
        return np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        return np.array([float(v) if isinstance(v, (int, float)) and not isinstance(v, bool)
                         else math.nan for v in values], dtype=float)


def run_steps(plan: Plan) -> np.ndarray:
    """Steps ``t_final / dt`` of every run (nan for a run whose values are not numbers)."""
    sim = plan.loaded.base.simulation
    t: Any = (_numbers(plan.columns["simulation.t_final"])
              if "simulation.t_final" in plan.columns else float(sim.t_final))
    dt: Any = (_numbers(plan.columns["simulation.dt"])
               if "simulation.dt" in plan.columns else float(sim.dt))
    with np.errstate(divide="ignore", invalid="ignore"):
        steps = np.broadcast_to(np.asarray(t, dtype=float) / np.asarray(dt, dtype=float),
                                (plan.n_runs,))
    return np.where(np.isfinite(steps) & (steps > 0), steps, np.nan)


def check_cost(plan: Plan) -> float:
    """Refuse a run or a sweep longer than the step limits; return the sweep's total steps.

    Raises
    ------
    SweepError
        One line naming the run (or the sweep), its steps and an estimate of the CPU time.
    """
    run_limit = _env_limit("DYNSURF_MAX_RUN_STEPS", MAX_RUN_STEPS)
    sweep_limit = _env_limit("DYNSURF_MAX_SWEEP_STEPS", MAX_SWEEP_STEPS)
    if not plan.n_runs:
        return 0.0
    steps = run_steps(plan)
    known = np.isfinite(steps)
    if not known.any():
        return 0.0
    total = float(steps[known].sum())
    over = known & (steps > run_limit)
    src = plan.loaded.src
    rate = f"at ~{NOMINAL_STEPS_PER_S:.0e} steps/s"
    if over.any():
        i = int(np.argmax(over))
        ov = plan.overrides(i) if plan.paths else {}
        sim = plan.loaded.base.simulation
        t = ov.get("simulation.t_final", sim.t_final)
        dt = ov.get("simulation.dt", sim.dt)
        raise SweepError(
            f"{src}: run {i} would take {steps[i]:.3g} steps (simulation.t_final = {t:g} s / "
            f"simulation.dt = {dt:g} s), about {_duration(steps[i] / NOMINAL_STEPS_PER_S)} of "
            f"CPU {rate}; the limit is {run_limit:.3g} steps per run (DYNSURF_MAX_RUN_STEPS): "
            f"shorten t_final, raise dt, or raise the limit")
    if total > sweep_limit:
        raise SweepError(
            f"{src}: the sweep would take {total:.3g} steps in all ({plan.n_runs} runs, up to "
            f"{float(np.nanmax(steps)):.3g} each), about "
            f"{_duration(total / NOMINAL_STEPS_PER_S)} of CPU {rate}; the limit is "
            f"{sweep_limit:.3g} steps per sweep (DYNSURF_MAX_SWEEP_STEPS): fewer runs, a "
            f"shorter t_final or a larger dt, or raise the limit")
    return total


def make_plan(loaded: LoadedSpec) -> Plan:
    """Expand a loaded spec into its :class:`Plan`, after the size and cost guards.

    Raises
    ------
    SweepError
        The plan would take more memory than ``DYNSURF_MAX_PLAN_MB`` (checked before it is
        built), or a run or the sweep more steps than ``DYNSURF_MAX_RUN_STEPS`` /
        ``DYNSURF_MAX_SWEEP_STEPS`` (one line each, with the estimate).
    """
    check_size(loaded)
    spec = loaded.spec
    grid_pts = itertools.product(*[ax.points() for ax in spec.grid])  # () once for no grid
    n = spec.n_draws
    cols: dict[str, list[Any]] = {p: [] for p in spec.paths}
    if spec.params:
        u = _unit_draws(spec.mode, n, len(spec.params), spec.seed)
        draws = [[float(x) for x in pd.distribution.ppf(u[:, j])]
                 for j, pd in enumerate(spec.params)]
        del u
    else:
        draws = []
    for g in grid_pts:
        for ax, v in zip(spec.grid, g, strict=True):
            cols[ax.path].extend([_py(v)] * n)
        for pd, col in zip(spec.params, draws, strict=True):
            cols[pd.path].extend(col)
    del draws
    plan = Plan(loaded, spec.paths, cols, spec.chunk_size)
    check_cost(plan)
    plan.hash = plan_hash(plan)
    plan.code = code_identity()
    return plan


def _dumps(value: Any) -> str:
    return json.dumps(value, sort_keys=True, default=repr, allow_nan=True)


def plan_hash(plan: Plan) -> str:
    """SHA-256 of everything that determines the sweep's rows (given the code).

    The SHA-256 of ``json.dumps(doc, sort_keys=True)`` of the base scenario, the paths, every
    run's values, the metrics, signals and chunking, computed slice by slice so that the
    text of a large plan is never held whole (the same digest as hashing that text).
    """
    spec = plan.loaded.spec
    mark = "\x00dynsurf-columns\x00"
    doc = {
        "base": scenario_dict(plan.loaded.base),
        "paths": plan.paths,
        "columns": mark,
        "metrics": plan.loaded.metrics,
        "signals": spec.signals,
        "series": spec.series,
        "chunk_size": plan.chunk_size,
    }
    head, tail = _dumps(doc).split(_dumps(mark))
    h = hashlib.sha256(head.encode())
    h.update(b"{")
    for j, key in enumerate(sorted(plan.columns)):
        h.update(f"{', ' if j else ''}{_dumps(key)}: [".encode())
        col = plan.columns[key]
        for lo in range(0, len(col), _HASH_SLICE):
            piece = _dumps(col[lo:lo + _HASH_SLICE])[1:-1]
            h.update(f"{', ' if lo else ''}{piece}".encode())
        h.update(b"]")
    h.update(b"}")
    h.update(tail.encode())
    return h.hexdigest()
