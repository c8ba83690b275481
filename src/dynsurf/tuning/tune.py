"""Robust gain tuning: differential evolution over batched closed loops, feasibility first.

Every optimiser call (DE's initial population, each DE generation, each polish step) is one
block of (candidates × robust draws) runs, computed in chunks by the sweeps' executors (this
process, local processes or a Dask cluster) and stored in a sweep results directory
(:mod:`dynsurf.tuning.evals`): a killed run reads the stored calls back without simulating
and, the optimiser being deterministic for a fixed seed, reaches the same answer.
``restarts`` repeats the search with derived seeds.  See ``docs/tuning.md``.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import math
import re
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dynsurf.core.atomic import write_text, write_with
from dynsurf.engine.batch import draw_overrides
from dynsurf.scenarios.loader import TAGS, get_path, scenario_dict, set_path
from dynsurf.scenarios.schema import Scenario
from dynsurf.tuning.spec import (
    METRICS,
    U_CMD,
    LoadedTune,
    TuneError,
    TuneSpec,
    load_tune,
    restart_seed,
)

#: Fitness of an infeasible candidate: ``INFEASIBLE * (1 + violation)``, above every feasible
#: objective (which are assumed below it), ordered by total violation.
INFEASIBLE = 1e30


def _version() -> str:
    from dynsurf import __version__

    return __version__


# ----------------------------------------------------------------------------- scoring
@dataclass
class Scores:
    """Per-candidate scores of one evaluated call."""

    objective: np.ndarray
    violation: np.ndarray
    feasible: np.ndarray
    fitness: np.ndarray
    failures: np.ndarray


def score(spec: TuneSpec, metrics: np.ndarray, codes: np.ndarray) -> Scores:
    """Scores of candidates from their runs' metrics ``(S, D, M)`` and status codes ``(S, D)``.

    The objective of a draw is ``Σ weight · metric``; it is aggregated over the draws that
    ended ok.  The violation adds, per draw, 1 for a failed run (``no_failure``) and, per
    metric limit, ``max(0, metric − limit) / |limit|`` (1 for a metric that is NaN).
    """
    col = {m: i for i, m in enumerate(METRICS)}
    ok = codes == 0
    per_draw = np.zeros(codes.shape)
    for t in spec.objective.terms:
        per_draw = per_draw + t.weight * metrics[:, :, col[t.metric]]
    S = codes.shape[0]
    obj = np.full(S, math.nan)
    for s in range(S):
        vals = per_draw[s][ok[s] & np.isfinite(per_draw[s])]
        if vals.size == 0:
            continue
        if spec.objective.aggregate == "mean":
            obj[s] = float(np.mean(vals))
        elif spec.objective.aggregate == "max":
            obj[s] = float(np.max(vals))
        else:
            k = max(1, math.ceil((1.0 - float(spec.objective.alpha)) * vals.size - 1e-12))
            obj[s] = float(np.mean(np.sort(vals)[::-1][:k]))
    failures = (~ok).sum(axis=1)
    viol = np.zeros(S)
    if spec.constraints.no_failure:
        viol += failures
    for name, lim in spec.constraints.limits.items():
        m = metrics[:, :, col[name]]
        excess = np.where(np.isfinite(m), np.maximum(0.0, m - lim) / max(abs(lim), 1e-12), 1.0)
        viol += excess.sum(axis=1)
    viol = np.where(np.isfinite(obj) | (viol > 0), viol, float(codes.shape[1]))
    feas = (viol == 0) & np.isfinite(obj)
    fit = np.where(feas, obj, INFEASIBLE * (1.0 + viol))
    return Scores(obj, viol, feas, fit, failures)


# ----------------------------------------------------------------------------- evaluator
@dataclass
class Call:
    """One optimiser call: its candidates and scores."""

    index: int
    phase: str
    U: np.ndarray
    values: list[dict[str, Any]]
    scores: Scores
    replayed: bool
    restart: int = 0


def make_executor(workers: int | None = None, processes: int = 0,
                  scheduler: Any = None) -> Any:
    """The :class:`dynsurf.sweeps.executors.Executor` of a tune or calibration.

    ``scheduler`` (a Dask address or client) wins; else ``processes`` local worker processes;
    else this process with ``workers`` kernel threads.
    """
    from dynsurf.sweeps.executors import Executor

    return Executor(processes, scheduler, threads=workers)


@contextlib.contextmanager
def running(base: Scenario, workers: int | None, processes: int, scheduler: Any,
            error: type[ValueError]) -> Iterator[Any]:
    """The executor of a tune or calibration (:func:`make_executor`), as a sweep runs one.

    Local workers are stopped on ``SIGTERM``/``SIGHUP`` and the kernels of ``base`` are
    compiled here before they start (:func:`dynsurf.sweeps.driver.warm_up`).  A refused
    results folder or scheduler becomes ``error`` (one line); chunks that could not be
    computed stay :class:`~dynsurf.tuning.evals.ChunksFailed`.
    """
    from dynsurf.studies.common import stop_children_on_signals
    from dynsurf.sweeps.driver import warm_up
    from dynsurf.sweeps.spec import SweepError
    from dynsurf.tuning.evals import ChunksFailed, EvalError

    guard = (stop_children_on_signals("; stored evaluations are kept, rerun the same command "
                                      "to resume") if processes and scheduler is None
             else contextlib.nullcontext())
    try:
        with guard, make_executor(workers, processes, scheduler) as exe:
            if exe.kind == "local" and processes > 1:
                warm_up(base)
            yield exe
    except ChunksFailed:
        raise
    except (EvalError, SweepError) as err:
        raise error(str(err)) from None


class Evaluator:
    """Evaluates scaled candidates, one optimiser call = candidates × robust draws.

    The runs go through ``executor`` (the sweeps' executors) and, with ``out``, into a sweep
    results directory (:class:`dynsurf.tuning.evals.Evaluations`): a stored call is read
    back, not simulated.
    """

    def __init__(self, loaded: LoadedTune, executor: Any, out: Path | None = None,
                 draws: list[dict[str, Any]] | None = None,
                 allow_code_change: bool = False) -> None:
        from dynsurf.sweeps.store import param_kinds
        from dynsurf.tuning.evals import Evaluations

        self.loaded = loaded
        self.spec = loaded.spec
        self.draws = draws if draws is not None else robust_draws(loaded)
        vs = self.spec.vars
        self.ucols = [f"u{j}" for j in range(len(vs))]
        self.dpaths = sorted({p for d in self.draws for p in d})
        paths = ["call", "restart", "phase", "cand", "draw", *self.ucols,
                 *[v.path for v in vs], *self.dpaths]
        kinds = {"call": "int", "restart": "int", "phase": "str", "cand": "int",
                 "draw": "int", **dict.fromkeys(self.ucols, "float"),
                 **{v.path: "int" if v.integer else "float" for v in vs},
                 **param_kinds({p: [d[p] for d in self.draws] for p in self.dpaths})}
        describe = {"name": loaded.name, "spec_file": loaded.src, "mode": "tune",
                    "grid_paths": ["phase"], "param_paths": [v.path for v in vs],
                    "base": loaded.base.scenario.name, "spec_text": loaded.text}
        terms = {t.metric for t in self.spec.objective.terms} | set(self.spec.constraints.limits)
        self.evals = Evaluations([loaded.base], executor, loaded.hash, paths, kinds,
                                 ["call", *self.ucols], out=out, describe=describe,
                                 chunk_size=self.spec.optimizer.chunk_size,
                                 u_cmd=U_CMD in terms, allow_code_change=allow_code_change)
        self.calls: list[Call] = []
        self.restart = 0
        self.simulated = 0
        self.replayed = 0
        self.sim_wall = 0.0

    def values(self, u: np.ndarray) -> dict[str, Any]:
        return {v.path: v.value(x) for v, x in zip(self.spec.vars, u, strict=True)}

    def run(self, values: list[dict[str, Any]], U: np.ndarray | None = None,
            phase: str = "evaluate") -> tuple[np.ndarray, np.ndarray, int]:
        """Every candidate (a dict of values) on every draw: ``(metrics, codes, replayed)``
        with shapes ``(S, D, M)`` and ``(S, D)``."""
        S, D = len(values), len(self.draws)
        U = np.full((S, len(self.ucols)), math.nan) if U is None else U
        rows: dict[str, list[Any]] = {"call": [len(self.calls)] * (S * D),
                                      "restart": [self.restart] * (S * D),
                                      "phase": [phase] * (S * D),
                                      "cand": np.repeat(np.arange(S), D).tolist(),
                                      "draw": np.tile(np.arange(D), S).tolist()}
        for j, c in enumerate(self.ucols):
            rows[c] = np.repeat(U[:, j], D).tolist()
        for v in self.spec.vars:
            rows[v.path] = [val.get(v.path, math.nan) for val in values for _ in range(D)]
        for p in self.dpaths:
            rows[p] = [dr.get(p, math.nan) for _ in range(S) for dr in self.draws]
        ovs = [{**dr, **val} for val in values for dr in self.draws]
        t0 = time.perf_counter()
        met, codes, _status, rep = self.evals.run(rows, ovs, [0] * len(ovs))
        self.sim_wall += time.perf_counter() - t0
        self.simulated += len(ovs) - rep
        self.replayed += rep
        return met.reshape(S, D, -1), codes.reshape(S, D), rep

    def __call__(self, U: np.ndarray, phase: str) -> Call:
        U = np.ascontiguousarray(np.clip(np.asarray(U, dtype=float), 0.0, 1.0))
        values = [self.values(u) for u in U]
        met, codes, rep = self.run(values, U, phase)
        call = Call(len(self.calls), phase, U, values, score(self.spec, met, codes),
                    rep == codes.size, self.restart)
        self.calls.append(call)
        return call

    def close(self) -> None:
        """Release the results directory."""
        self.evals.close()


def robust_draws(loaded: LoadedTune, n: int | None = None,
                 seed: int | None = None) -> list[dict[str, Any]]:
    """The override dicts of the robust set (``[{}]`` without draws)."""
    r = loaded.spec.robust
    if not r.draws:
        return [{}]
    return draw_overrides(loaded.base, {k: tuple(v) for k, v in r.draws.items()},
                          int(r.n if n is None else n), int(r.seed if seed is None else seed))


# ----------------------------------------------------------------------------- result
@dataclass
class TuneResult:
    """Outcome of :func:`tune`.

    Attributes
    ----------
    values : dict
        Best value of each decision variable (path → value).
    objective : float
        Its aggregated objective on the robust draws.
    violation : float
        Its total constraint violation (0 when feasible).
    feasible : bool
        False when no evaluated candidate met every constraint (``values`` is then the
        least-violating candidate, reported as infeasible).
    start : dict
        The starting (base scenario) values.
    history : list of dict
        Per optimiser call: ``call``, ``phase``, ``candidates``, best fitness/objective so
        far and whether it is feasible.
    evaluations : int
        Candidates evaluated (each on every robust draw).
    runs_simulated, runs_replayed : int
        Runs simulated by this call, and runs read back from the store.
    validation : dict
        Tuned vs starting controller on fresh draws (``validation.json``).
    out : Path or None
    wall_s, sim_wall_s : float
        Wall time of the call and of its evaluations (executor and store).
    objective_text : str
        The objective, e.g. ``mean(1*IAE)``.
    restarts : list of dict
        The best candidate of each restart (``restart``, ``calls``, ``values``,
        ``objective``, ``violation``, ``feasible``).
    """

    values: dict[str, Any]
    objective: float
    violation: float
    feasible: bool
    start: dict[str, Any]
    history: list[dict[str, Any]]
    evaluations: int
    runs_simulated: int
    runs_replayed: int
    validation: dict[str, Any] = field(default_factory=dict)
    out: Path | None = None
    wall_s: float = 0.0
    sim_wall_s: float = 0.0
    objective_text: str = ""
    restarts: list[dict[str, Any]] = field(default_factory=list)

    def summary(self) -> str:
        """A few lines: status, objective, values."""
        head = (f"feasible: {self.objective_text} = {self.objective:.6g}" if self.feasible else
                f"infeasible: no candidate met the constraints; least violation "
                f"{self.violation:.6g} (objective {self.objective:.6g})")
        lines = [head]
        for p, v in self.values.items():
            lines.append(f"  {p} = {v:.6g}   (start {self.start[p]!r})")
        lines.append(f"{self.evaluations} candidates in {len(self.history)} calls; "
                     f"{self.runs_simulated} runs simulated, {self.runs_replayed} replayed; "
                     f"{self.wall_s:.1f} s")
        return "\n".join(lines)


# ----------------------------------------------------------------------------- optimiser
def _best(calls: list[Call]) -> tuple[int, int]:
    bi, bj, bf = 0, 0, math.inf
    for i, c in enumerate(calls):
        j = int(np.argmin(c.scores.fitness))
        if c.scores.fitness[j] < bf:
            bi, bj, bf = i, j, float(c.scores.fitness[j])
    return bi, bj


def _polish(ev: Evaluator, u0: np.ndarray, f0: float) -> None:
    """Batched compass search in the scaled box: all 2d neighbours in one call per step."""
    o = ev.spec.optimizer
    u, f, step = u0.copy(), f0, float(o.polish_step)
    d = u.size
    for _ in range(int(o.polish_maxiter)):
        if step < o.polish_tol:
            break
        cands = []
        for i in range(d):
            for sgn in (1.0, -1.0):
                w = u.copy()
                w[i] = min(max(w[i] + sgn * step, 0.0), 1.0)
                if w[i] != u[i] and not any(np.array_equal(w, c) for c in cands):
                    cands.append(w)
        if not cands:
            break
        call = ev(np.array(cands), "polish")
        j = int(np.argmin(call.scores.fitness))
        if call.scores.fitness[j] < f:
            u, f = call.U[j].copy(), float(call.scores.fitness[j])
        else:
            step /= 2.0


def _de(ev: Any, seed: int) -> None:
    """One differential-evolution search, every generation one call of ``ev``."""
    from scipy.optimize import differential_evolution

    o = ev.spec.optimizer
    d = len(ev.spec.vars)

    def func(x: np.ndarray) -> np.ndarray:
        X = np.atleast_2d(np.asarray(x, dtype=float).T) if np.ndim(x) > 1 else \
            np.asarray(x, dtype=float)[None, :]
        return ev(X, "de").scores.fitness

    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # 'updating' set to 'deferred'
        differential_evolution(func, [(0.0, 1.0)] * d, popsize=o.popsize, maxiter=o.maxiter,
                               tol=o.tol, mutation=o.mutation, recombination=o.recombination,
                               seed=seed, polish=False, vectorized=True,
                               updating="deferred", init="latinhypercube")


def optimise(ev: Any) -> None:
    """``restarts`` × (differential evolution, then the optional polish from its best).

    Restart ``r`` uses the DE seed :func:`~dynsurf.tuning.spec.restart_seed` ``(seed, r)``;
    its polish starts from the best call since the previous restart (the first restart's
    from every call so far, e.g. a seeded one).  The answer is the best of all calls.
    """
    o = ev.spec.optimizer
    first = 0
    for r in range(int(o.restarts)):
        ev.restart = r
        _de(ev, restart_seed(o.seed, r))
        if o.polish:
            i, j = _best(ev.calls[first:])
            c = ev.calls[first + i]
            _polish(ev, c.U[j], float(c.scores.fitness[j]))
        first = len(ev.calls)


def _history(calls: list[Call]) -> list[dict[str, Any]]:
    out, bf, bo, feas = [], math.inf, math.nan, False
    for c in calls:
        j = int(np.argmin(c.scores.fitness))
        if c.scores.fitness[j] < bf:
            bf, bo, feas = float(c.scores.fitness[j]), float(c.scores.objective[j]), \
                bool(c.scores.feasible[j])
        out.append({"call": c.index, "restart": c.restart, "phase": c.phase,
                    "candidates": int(c.U.shape[0]), "best_fitness": bf,
                    "best_objective": bo, "best_feasible": feas,
                    "generation_best": float(c.scores.fitness[j]), "replayed": c.replayed})
    return out


def _restarts(calls: list[Call]) -> list[dict[str, Any]]:
    """The best candidate of each restart."""
    out = []
    for r in sorted({c.restart for c in calls}):
        mine = [c for c in calls if c.restart == r]
        i, j = _best(mine)
        sc = mine[i].scores
        out.append({"restart": r, "calls": len(mine), "values": dict(mine[i].values[j]),
                    "objective": float(sc.objective[j]), "violation": float(sc.violation[j]),
                    "feasible": bool(sc.feasible[j])})
    return out


# ----------------------------------------------------------------------------- public
def tune(spec: Any, out: str | Path | None = None, workers: int | None = None, *,
         processes: int = 0, scheduler: Any = None, plots: bool = True,
         allow_code_change: bool = False) -> TuneResult:
    """Tune the decision variables of a spec; write the outputs to ``out``.

    Parameters
    ----------
    spec : path, shipped name, dict, TuneSpec or LoadedTune
        The tuning spec (``docs/tuning.md``).
    out : path, optional
        Results folder: a sweep results directory of every evaluation (resumable; ``dynsurf
        sweep --summary OUT``), ``best.toml``, ``convergence.png``, ``params.png``,
        ``validation.txt``/``.json``, ``result.json``.  Without it nothing is stored and
        nothing can be resumed.
    workers : int, optional
        Kernel threads of each chunk computed in this process (default numba's count).
    processes : int
        Local worker processes computing the chunks (the sweeps' pool); 0: this process.
    scheduler : str or distributed.Client, optional
        A Dask scheduler address or client: chunks go to that cluster.
    plots : bool
        Write the two PNG figures (needs matplotlib).
    allow_code_change : bool
        Resume ``out`` although another dynsurf version (or edited sources) computed its
        stored rows; without it that is refused (as ``dynsurf sweep`` does).

    Returns
    -------
    TuneResult

    Raises
    ------
    TuneError
        A bad spec, a folder holding another tuning or rows of another code version, or
        chunks that could not be computed (rerun to resume).
    """
    t0 = time.perf_counter()
    loaded = load_tune(spec)
    outp = Path(out) if out is not None else None
    with running(loaded.base, workers, processes, scheduler, TuneError) as exe:
        ev = Evaluator(loaded, exe, outp, allow_code_change=allow_code_change)
        try:
            optimise(ev)
        finally:
            ev.close()
        i, j = _best(ev.calls)
        best = ev.calls[i]
        sc = best.scores
        res = TuneResult(values=dict(best.values[j]), objective=float(sc.objective[j]),
                         violation=float(sc.violation[j]), feasible=bool(sc.feasible[j]),
                         start=loaded.start_values(), history=_history(ev.calls),
                         evaluations=sum(c.U.shape[0] for c in ev.calls),
                         runs_simulated=ev.simulated, runs_replayed=ev.replayed, out=outp,
                         objective_text=loaded.spec.objective.describe(),
                         restarts=_restarts(ev.calls))
        res.validation = validate(loaded, res.values, exe)
    res.sim_wall_s = ev.sim_wall
    if outp is not None:
        write_outputs(outp, loaded, res, ev.calls, plots)
    res.wall_s = time.perf_counter() - t0
    return res


def evaluate(spec: Any, scenario: Scenario | None = None, values: dict[str, Any] | None = None,
             *, n: int | None = None, seed: int | None = None,
             workers: int | None = None, executor: Any = None) -> dict[str, Any]:
    """Objective, violation and feasibility of one controller on the robust draws.

    ``scenario`` replaces the spec's base (e.g. ``ds.load("OUT/best.toml")``); ``values``
    overrides decision variables; ``n``/``seed`` choose other draws (default: the tuning's).
    ``executor`` (:func:`make_executor`) computes the runs; default this process with
    ``workers`` threads.
    """
    loaded = load_tune(spec)
    if scenario is not None:
        loaded = LoadedTune(loaded.spec, loaded.src, scenario, loaded.text)
    with contextlib.ExitStack() as stack:
        if executor is None:
            executor = stack.enter_context(make_executor(workers))
        ev = Evaluator(loaded, executor, None, robust_draws(loaded, n, seed))
        met, codes, _ = ev.run([dict(values or {})])
    s = score(loaded.spec, met, codes)
    names = [(k, m) for k, m in enumerate(METRICS)
             if m != U_CMD or np.isfinite(met[0, :, k]).any()]
    return {"objective": float(s.objective[0]), "violation": float(s.violation[0]),
            "feasible": bool(s.feasible[0]), "failures": int(s.failures[0]),
            "draws": int(codes.shape[1]),
            "metrics_mean": {m: float(np.nanmean(met[0, :, k])) if np.isfinite(
                met[0, :, k]).any() else math.nan for k, m in names},
            "metrics_max": {m: float(np.nanmax(met[0, :, k])) if np.isfinite(
                met[0, :, k]).any() else math.nan for k, m in names}}


def validate(loaded: LoadedTune, values: dict[str, Any], executor: Any) -> dict[str, Any]:
    """Tuned vs starting controller on fresh draws (``validation`` seed)."""
    sp = loaded.spec
    n, seed = sp.validation_n, sp.validation_seed
    tuned = evaluate(loaded, values=values, n=n, seed=seed, executor=executor)
    start = evaluate(loaded, n=n, seed=seed, executor=executor)
    return {"objective": sp.objective.describe(), "draws": tuned["draws"], "seed": seed,
            "tuning_seed": sp.robust.seed, "values": values,
            "start_values": loaded.start_values(), "tuned": tuned, "start": start}


# ----------------------------------------------------------------------------- outputs
_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k: str) -> str:
    return k if _BARE.match(k) else json.dumps(k, ensure_ascii=False)


def _val(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_val(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_val(x)}" for k, x in v.items()
                                if x is not None) + " }"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _drop_none(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _drop_none(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, list):
        return [_drop_none(v) for v in obj]
    return obj


def to_toml(data: dict[str, Any], prefix: str = "") -> str:
    """A plain mapping as TOML (tables as ``[a.b]`` sections, lists of tables inline)."""
    lines: list[str] = []
    subs: list[tuple[str, dict[str, Any]]] = []
    for k, v in data.items():
        if v is None:
            continue
        if isinstance(v, dict) and not ("value" in v and set(v) <= {"value", "tag", "note"}):
            subs.append((k, v))
        else:
            lines.append(f"{_key(k)} = {_val(v)}")
    text = ""
    if prefix and (lines or not subs):
        text += f"[{prefix}]\n"
    text += "".join(line + "\n" for line in lines)
    for k, v in subs:
        name = f"{prefix}.{_key(k)}" if prefix else _key(k)
        text += ("\n" if text else "") + to_toml(v, name)
    return text


def tagged_dict(base: Scenario, skip: dict[str, Any]) -> dict[str, Any]:
    """``base`` as a plain mapping whose tagged values (``unknown``, ``inferred`` …) keep their
    ``{value, tag, note}`` form, except the paths in ``skip`` (about to be re-tagged)."""
    data = _drop_none(scenario_dict(base))
    for path, entry in base.provenance.items():
        if entry.get("tag") not in TAGS or path in skip:
            continue
        try:
            cur = get_path(data, path, "provenance")
        except ValueError:
            continue
        tag = {"tag": entry["tag"], "note": entry["note"]}
        if isinstance(cur, list) and any(k.startswith(f"{path}[") for k in skip):
            # some elements are re-tagged: the others keep the list's tag, one by one
            for i, x in enumerate(cur):
                if f"{path}[{i}]" not in skip:
                    set_path(data, f"{path}[{i}]", {"value": x, **tag})
        else:
            set_path(data, path, {"value": cur, **tag})
    return data


def best_toml(loaded: LoadedTune, res: TuneResult) -> str:
    """The base scenario with the tuned values as ``{value, tag = "tuned", note = "…"}``.

    The other provenance tags of the base are kept (``[set]`` overrides, tagged
    ``override`` in memory, are written as plain values).
    """
    data = tagged_dict(loaded.base, res.values)
    r = loaded.spec.robust
    state = "feasible" if res.feasible else "INFEASIBLE (least violation " \
        f"{res.violation:.6g})"
    date = _dt.date.today().isoformat()
    for path, v in res.values.items():
        note = (f"tuned: objective {res.objective_text} = {res.objective:.6g} over "
                f"{max(1, r.n) if r.draws else 1} draws (seed {r.seed}), {state}; was "
                f"{res.start[path]!r}; dynsurf {_version()}, {date}")
        set_path(data, path, {"value": v, "tag": "tuned", "note": note})
    head = (f"# {loaded.name}: tuned by dynsurf tune ({res.objective_text} = "
            f"{res.objective:.6g}, {'feasible' if res.feasible else 'INFEASIBLE'})\n")
    return head + to_toml(data)


def _validation_text(v: dict[str, Any], res: TuneResult) -> str:
    t, s = v["tuned"], v["start"]
    lines = [f"validation on {v['draws']} fresh draws (seed {v['seed']}; tuning seed "
             f"{v['tuning_seed']})",
             "" if res.feasible else "TUNING INFEASIBLE: no candidate met the constraints",
             f"{'':22s}{'start':>14s}{'tuned':>14s}",
             f"{v['objective']:22s}{s['objective']:14.6g}{t['objective']:14.6g}",
             f"{'feasible':22s}{str(s['feasible']):>14s}{str(t['feasible']):>14s}",
             f"{'violation':22s}{s['violation']:14.6g}{t['violation']:14.6g}",
             f"{'failed draws':22s}{s['failures']:14d}{t['failures']:14d}"]
    for m in t["metrics_mean"]:
        lines.append(f"{'mean ' + m:22s}{s['metrics_mean'][m]:14.6g}"
                     f"{t['metrics_mean'][m]:14.6g}")
    for m in t["metrics_max"]:
        lines.append(f"{'max ' + m:22s}{s['metrics_max'][m]:14.6g}{t['metrics_max'][m]:14.6g}")
    for p, x in v["values"].items():
        lines.append(f"{p:22s}{v['start_values'][p]!r:>14}{x:14.6g}")
    return "\n".join(line for line in lines if line != "") + "\n"


def _plots(out: Path, loaded: LoadedTune, res: TuneResult, calls: list[Call]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def save(fig: Any, name: str) -> None:
        write_with(out / name, lambda fh: fig.savefig(fh, format="png", dpi=110))
        plt.close(fig)

    h = res.history
    fig, ax = plt.subplots(figsize=(6, 4))
    xs = [e["call"] for e in h]
    feas = [e["best_feasible"] for e in h]
    ys = [e["best_objective"] if e["best_feasible"] else math.nan for e in h]
    ax.plot(xs, ys, "o-", label="best feasible objective")
    if not all(feas):
        ax2 = ax.twinx()
        vs = [(e["best_fitness"] / INFEASIBLE - 1.0) if not e["best_feasible"] else math.nan
              for e in h]
        ax2.plot(xs, vs, "x--", color="tab:red", label="least violation (infeasible)")
        ax2.set_ylabel("violation")
    ax.set_xlabel("optimiser call (DE generations, then polish steps)")
    ax.set_ylabel(res.objective_text)
    ax.set_title(f"{loaded.name}: {'feasible' if res.feasible else 'INFEASIBLE'}")
    ax.grid(True, alpha=0.3)
    save(fig, "convergence.png")

    vars_ = loaded.spec.vars
    fig, axes = plt.subplots(1, len(vars_), figsize=(3.2 * len(vars_), 3.2), squeeze=False)
    vals = [[c.values[j][v.path] for c in calls for j in range(len(c.values))] for v in vars_]
    obj = np.concatenate([c.scores.objective for c in calls])
    ok = np.concatenate([c.scores.feasible for c in calls])
    for k, v in enumerate(vars_):
        a = axes[0][k]
        x = np.array(vals[k], dtype=float)
        a.scatter(x[ok], obj[ok], s=6, alpha=0.5, label="feasible")
        if (~ok).any():
            a.scatter(x[~ok], obj[~ok], s=10, marker="x", color="tab:red", label="infeasible")
        a.axvline(float(res.values[v.path]), color="k", lw=1)
        a.set_xscale("log" if v.scale == "log" else "linear")
        a.set_xlabel(v.path)
        if k == 0:
            a.set_ylabel(res.objective_text)
    fig.tight_layout()
    save(fig, "params.png")


def write_outputs(out: Path, loaded: LoadedTune, res: TuneResult, calls: list[Call],
                  plots: bool = True) -> None:
    """``best.toml``, ``validation.txt/.json``, ``result.json`` and the figures."""
    write_text(out / "best.toml", best_toml(loaded, res))
    write_text(out / "validation.json", json.dumps(res.validation, indent=2, default=float))
    write_text(out / "validation.txt", _validation_text(res.validation, res))
    write_text(out / "result.json", json.dumps({
        "name": loaded.name, "feasible": res.feasible, "objective": res.objective,
        "objective_text": res.objective_text, "violation": res.violation,
        "values": res.values, "start": res.start, "evaluations": res.evaluations,
        "runs_simulated": res.runs_simulated, "runs_replayed": res.runs_replayed,
        "history": res.history, "dynsurf": _version()}, indent=2, default=float))
    if plots:
        _plots(out, loaded, res, calls)
