"""Calibration of unprinted parameters to published numbers: ``dynsurf calibrate SPEC --out DIR``.

The free parameters (dotted scenario paths, bounds, linear/log) are searched with the tuning
layer's differential evolution and batched polish (:func:`dynsurf.tuning.tune.optimise`); every
optimiser call is one block of (candidates × target runs), computed by the sweeps' executors and
stored in a sweep results directory, as a tune's (:mod:`dynsurf.tuning.evals`; resumable).

Objective (``docs/calibration.md``): the weighted RMS over the targets of
``max(0, |ln(ours / published)| − r)``, with ``r = ln((p + h) / p)`` the relative half-width of
the printed value's rounding interval (``h`` half a unit of the last printed digit), so a value
inside its interval contributes 0.  Variants the paper leaves open (e.g. S2 with or without its
robust term) are chosen inside the objective: per candidate, the best combination.

Then an identifiability profile (each parameter fixed at a few values, the others
re-optimised with a small budget) and a stability check (the optimum at ``dt · dt_factor``).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import itertools
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Annotated, Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from dynsurf.core.atomic import write_text, write_with
from dynsurf.scenarios.loader import (
    ScenarioError,
    get_path,
    load,
    scenario_dict,
    set_path,
    with_overrides,
)
from dynsurf.scenarios.schema import Scenario
from dynsurf.tuning.spec import METRICS, U_CMD, Optimizer, Var, read_toml, validate_spec
from dynsurf.tuning.tune import (
    INFEASIBLE,
    Call,
    Scores,
    _best,
    _version,
    optimise,
    running,
    tagged_dict,
    to_toml,
)

__all__ = ["CalibrationError", "CalibrationResult", "CalibrationSpec", "LoadedCalibration",
           "calibrate", "load_calibration", "residuals", "rounding_halfwidth",
           "shipped_calibrations"]

FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
#: Objectives below this count as 0 in the stability check (a 0.1 % log residual): a move of
#: ``threshold · max(objective, STABILITY_FLOOR)`` is flagged.
STABILITY_FLOOR = 1e-3


class CalibrationError(ValueError):
    """A calibration specification problem; the message is one line."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Param(Var):
    """A free parameter: a tuning :class:`~dynsurf.tuning.spec.Var`, optionally restricted to
    some of the scenarios (default: all) and snapped to a grid (``multiple_of``)."""

    scenarios: list[str] = []
    multiple_of: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] | None = None

    def value(self, u: float) -> float | int:
        """The value at the scaled coordinate ``u``, snapped to ``multiple_of`` (e.g. a
        horizon that must be a whole number of steps) inside the bounds."""
        x = super().value(u)
        if self.multiple_of is None:
            return x
        q = self.multiple_of
        n = min(max(round(x / q), math.ceil(self.low / q - 1e-9)),
                math.floor(self.high / q + 1e-9))
        return float(round(n * q, 12))


def _decimals(text: str) -> int:
    t = text.strip().lower()
    if "e" in t:
        mant, exp = t.split("e", 1)
        return max(0, _decimals(mant) - int(exp))
    return len(t.split(".", 1)[1]) if "." in t else 0


class Target(_Strict):
    """A published value: ``metric`` of ``scheme`` (at ``v_max``) in ``scenario``.

    ``v_max`` is a number, or the dotted path of a scenario parameter whose value is the
    saturation level of the run (a free parameter when a level is not printed, e.g. Table 4's
    lost column headers: ``"study.v_max_sweep[0]"``).

    ``value`` is the printed text (``"0.1190"``: its digits give the rounding interval) or a
    number with ``decimals`` (or the spec's ``decimals``).
    """

    scenario: str = ""
    scheme: str
    metric: str
    v_max: FiniteFloat | str | None = None
    value: str | FiniteFloat
    decimals: Annotated[int, Field(ge=0, le=12)] | None = None
    weight: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] = 1.0
    label: str = ""

    @model_validator(mode="after")
    def _check(self) -> Target:
        if self.metric not in METRICS:
            raise ValueError(f"metric: unknown metric {self.metric!r}; allowed: "
                             f"{', '.join(METRICS)}")
        if isinstance(self.value, str):
            try:
                v = float(self.value)
            except ValueError:
                raise ValueError(f"value: not a number (got {self.value!r})") from None
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"value: must be a positive number (got {self.value!r})")
        elif not self.value > 0:
            raise ValueError(f"value: must be a positive number (got {self.value!r})")
        return self

    @property
    def published(self) -> float:
        return float(self.value)


class Variant(_Strict):
    """Alternatives for one scheme the paper leaves open; the best is taken per candidate."""

    scheme: str
    options: Annotated[list[dict[str, Any]], Field(min_length=2)]
    labels: list[str] = []

    @model_validator(mode="after")
    def _check(self) -> Variant:
        if self.labels and len(self.labels) != len(self.options):
            raise ValueError(f"labels: one per option ({len(self.options)} options, got "
                             f"{len(self.labels)} labels)")
        return self

    def label(self, i: int) -> str:
        return self.labels[i] if self.labels else f"{self.scheme}#{i}"


class Profile(_Strict):
    """Identifiability profile: ``points`` fixed values per parameter, the others re-optimised
    (DE ``popsize`` × ``maxiter``, then ``polish_maxiter`` polish steps)."""

    points: Annotated[int, Field(ge=0, le=50)] = 5
    popsize: Annotated[int, Field(ge=1, le=1000)] = 3
    maxiter: Annotated[int, Field(ge=0, le=1000)] = 4
    polish_maxiter: Annotated[int, Field(ge=0, le=1000)] = 4


class Stability(_Strict):
    """The optimum re-evaluated at ``dt · dt_factor``; flagged when the objective moves by more
    than ``threshold`` (relative)."""

    dt_factor: Annotated[float, Field(gt=0.0, lt=1.0)] = 0.5
    threshold: Annotated[float, Field(gt=0.0)] = 0.10


class CalibrationSpec(_Strict):
    """A validated calibration file (``docs/calibration.md``)."""

    name: str = ""
    description: str = ""
    scenarios: Annotated[list[str], Field(min_length=1)]
    decimals: Annotated[int, Field(ge=0, le=12)] | None = None
    set: dict[str, Any] = {}
    params: Annotated[list[Param], Field(min_length=1)]
    targets: Annotated[list[Target], Field(min_length=1)]
    variants: list[Variant] = []
    ascending: list[Annotated[list[str], Field(min_length=2)]] = []
    optimizer: Optimizer = Optimizer()
    profile: Profile = Profile()
    stability: Stability = Stability()

    @model_validator(mode="after")
    def _check(self) -> CalibrationSpec:
        if len(set(self.scenarios)) != len(self.scenarios):
            raise ValueError("scenarios: must be distinct")
        paths = [p.path for p in self.params]
        dup = sorted({p for p in paths if paths.count(p) > 1})
        if dup:
            raise ValueError(f"params: paths must be distinct (repeated: {', '.join(dup)})")
        both = sorted(set(paths) & set(self.set))
        if both:
            raise ValueError(f"params: paths also fixed in [set]: {', '.join(both)}")
        for i, p in enumerate(self.params):
            bad = [s for s in p.scenarios if s not in self.scenarios]
            if bad:
                raise ValueError(f"params[{i}].scenarios: not in scenarios: {', '.join(bad)}")
        schemes = [v.scheme for v in self.variants]
        dup = sorted({s for s in schemes if schemes.count(s) > 1})
        if dup:
            raise ValueError(f"variants: one entry per scheme (repeated: {', '.join(dup)})")
        for i, t in enumerate(self.targets):
            if t.scenario and t.scenario not in self.scenarios:
                raise ValueError(f"targets[{i}].scenario: {t.scenario!r} is not in scenarios")
            if not t.scenario and len(self.scenarios) > 1:
                raise ValueError(f"targets[{i}].scenario: needed when there are several "
                                 f"scenarios")
            if isinstance(t.value, float) and t.decimals is None and self.decimals is None:
                raise ValueError(f"targets[{i}].value: a number loses its printed digits; give "
                                 f"the printed text as a string or set decimals")
        return self

    def target_scenario(self, t: Target) -> int:
        return self.scenarios.index(t.scenario) if t.scenario else 0

    def target_decimals(self, t: Target) -> int:
        if isinstance(t.value, str) and t.decimals is None:
            return _decimals(t.value)
        return int(t.decimals if t.decimals is not None else self.decimals)  # type: ignore


def rounding_halfwidth(published: float, decimals: int) -> float:
    """``r = ln((p + h)/p)``, ``h = ½·10^-decimals``: the relative half-width of the interval
    a printed value stands for (symmetric bound from the upper side, the narrower in log
    terms: a value at the interval's lower edge gets a small residual)."""
    h = 0.5 * 10.0 ** (-decimals)
    return math.log((published + h) / published)


def residuals(ours: np.ndarray, published: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``max(0, |ln(ours/published)| − r)`` elementwise; NaN where ``ours`` is not positive."""
    ours = np.asarray(ours, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        lr = np.abs(np.log(np.where(ours > 0, ours, np.nan) / published))
    return np.maximum(0.0, lr - r)


# ----------------------------------------------------------------------------- loading
def _data_root() -> Path:
    return Path(__file__).resolve().parent / "data"


def shipped_calibrations() -> list[str]:
    """Names of the shipped calibration specs (``calibrate-*.toml``)."""
    return sorted(p.stem for p in _data_root().glob("calibrate-*.toml"))


@dataclass
class Run:
    """One target run per candidate: scenario index, scheme, v_max, variant option."""

    scenario: int
    scheme: str
    v_max: float | str | None
    option: int

    def level(self, values: dict[str, Any], base: dict[str, Any]) -> float | None:
        """The run's saturation level: the number, or the value of the path (the candidate's
        when it is a free parameter, else the scenario's)."""
        if isinstance(self.v_max, str):
            return float(values[self.v_max] if self.v_max in values
                         else get_path(base, self.v_max, "targets.v_max"))
        return self.v_max

    def overrides(self, variants: dict[str, Variant], values: dict[str, Any] | None = None,
                  base: dict[str, Any] | None = None) -> dict[str, Any]:
        ov: dict[str, Any] = {"controller.scheme": self.scheme}
        if self.scheme in variants:
            ov.update(variants[self.scheme].options[self.option])
        vm = self.level(values or {}, base or {})
        if vm is not None:
            ov["actuator.v_max"] = vm
        return ov


class LoadedCalibration:
    """A spec with its resolved scenarios (``[set]`` applied), runs and target arrays."""

    def __init__(self, spec: CalibrationSpec, src: str, bases: list[Scenario],
                 text: str) -> None:
        self.spec, self.src, self.bases, self.text = spec, src, bases, text
        sp = spec
        self.variants = {v.scheme: v for v in sp.variants}
        self.groups = [v.scheme for v in sp.variants
                       if any(t.scheme == v.scheme for t in sp.targets)]
        self.combos = list(itertools.product(
            *[range(len(self.variants[s].options)) for s in self.groups])) or [()]
        keys: dict[tuple[Any, ...], int] = {}
        self.runs: list[Run] = []
        idx = np.zeros((len(self.combos), len(sp.targets)), dtype=np.int64)
        for c, combo in enumerate(self.combos):
            for j, t in enumerate(sp.targets):
                opt = combo[self.groups.index(t.scheme)] if t.scheme in self.groups else 0
                key = (sp.target_scenario(t), t.scheme, t.v_max, opt)
                if key not in keys:
                    keys[key] = len(self.runs)
                    self.runs.append(Run(*key))
                idx[c, j] = keys[key]
        self.index = idx
        self.col = np.array([METRICS.index(t.metric) for t in sp.targets])
        self.published = np.array([t.published for t in sp.targets])
        self.r = np.array([rounding_halfwidth(t.published, sp.target_decimals(t))
                           for t in sp.targets])
        self.weight = np.array([t.weight for t in sp.targets])

    @property
    def name(self) -> str:
        return self.spec.name or Path(self.src).stem or "calibrate"

    @property
    def hash(self) -> str:
        blob = json.dumps({"spec": self.spec.model_dump(mode="json"),
                           "bases": [scenario_dict(b) for b in self.bases]},
                          sort_keys=True, default=repr)
        return hashlib.sha256(blob.encode()).hexdigest()

    def target_label(self, j: int) -> str:
        t = self.spec.targets[j]
        if t.label:
            return t.label
        sc = self.spec.scenarios[self.spec.target_scenario(t)]
        vm = ("" if t.v_max is None else f" v_max={t.v_max}" if isinstance(t.v_max, str)
              else f" v_max={t.v_max:g}")
        return f"{sc} {t.scheme} {t.metric}{vm}"

    def start_values(self) -> dict[str, Any]:
        out = {}
        for p in self.spec.params:
            k = self._scen(p)[0]
            out[p.path] = get_path(scenario_dict(self.bases[k]), p.path, "params")
        return out

    def _scen(self, p: Param) -> list[int]:
        return [self.spec.scenarios.index(s) for s in p.scenarios] if p.scenarios \
            else list(range(len(self.bases)))


def _err(src: str, msg: str) -> CalibrationError:
    return CalibrationError(f"{src}: field {' '.join(msg.split())}")


def load_calibration(spec: str | Path | dict[str, Any] | CalibrationSpec | LoadedCalibration
                     ) -> LoadedCalibration:
    """Read, validate and resolve a calibration spec (file, shipped name, mapping or model).

    Raises
    ------
    CalibrationError
        One line naming the file and the field.
    """
    if isinstance(spec, LoadedCalibration):
        return spec
    text = ""
    if isinstance(spec, CalibrationSpec):
        model, src = spec, "<spec>"
    else:
        if isinstance(spec, dict):
            data, src = dict(spec), "<spec>"
        else:
            p = Path(spec)
            if not p.exists():
                cand = _data_root() / f"{p.stem}.toml"
                if p.suffix in ("", ".toml") and len(p.parts) == 1 and cand.exists():
                    p = cand
                else:
                    raise CalibrationError(f"{spec}: no such calibration file or shipped spec "
                                           f"(shipped: {', '.join(shipped_calibrations())})")
            src = str(spec)
            text, data = read_toml(p, src, CalibrationError)
        model = validate_spec(CalibrationSpec, data, src, CalibrationError)
    bases = []
    for i, name in enumerate(model.scenarios):
        try:
            b = load(name)
            b = with_overrides(b, model.set, src="set") if model.set else b
        except ScenarioError as err:
            raise _err(src, f"scenarios[{i}]: {err}") from None
        if b.simulation.solver != "rk4":
            raise _err(src, f"scenarios[{i}]: calibration runs batches, which need "
                            f"simulation.solver = 'rk4'")
        bases.append(b)
    loaded = LoadedCalibration(model, src, bases, text)
    for i, p in enumerate(model.params):
        for k in loaded._scen(p):
            try:
                cur = get_path(scenario_dict(bases[k]), p.path, f"params[{i}].path")
            except ScenarioError as err:
                raise _err(src, f"params[{i}].path: no parameter {p.path!r} in "
                                f"{model.scenarios[k]} ({err})") from None
            if isinstance(cur, bool) or not isinstance(cur, int | float):
                raise _err(src, f"params[{i}].path: {p.path} is not a number in "
                                f"{model.scenarios[k]} (got {cur!r})")
    free = {p.path for p in model.params}
    for i, chain in enumerate(model.ascending):
        for p in chain:
            if p in free:
                continue
            try:
                cur = get_path(scenario_dict(bases[0]), p, f"ascending[{i}]")
            except ScenarioError as err:
                raise _err(src, f"ascending[{i}]: {p!r} is neither a parameter nor in "
                                f"{model.scenarios[0]} ({err})") from None
            if isinstance(cur, bool) or not isinstance(cur, int | float):
                raise _err(src, f"ascending[{i}]: {p} is not a number (got {cur!r})")
    for i, v in enumerate(model.variants):
        for j, opt in enumerate(v.options):
            try:
                for b in bases:
                    with_overrides(b, {"controller.scheme": v.scheme, **opt}, src="variant")
            except ScenarioError as err:
                raise _err(src, f"variants[{i}].options[{j}]: {err}") from None
    for i, t in enumerate(model.targets):
        try:
            ov: dict[str, Any] = {"controller.scheme": t.scheme}
            if isinstance(t.v_max, str):
                cur = get_path(scenario_dict(bases[model.target_scenario(t)]), t.v_max,
                               f"targets[{i}].v_max")
                if isinstance(cur, bool) or not isinstance(cur, int | float):
                    raise _err(src, f"targets[{i}].v_max: {t.v_max} is not a number in the "
                                    f"scenario (got {cur!r})")
                ov["actuator.v_max"] = float(cur)
            elif t.v_max is not None:
                ov["actuator.v_max"] = t.v_max
            with_overrides(bases[model.target_scenario(t)], ov, src="target")
        except ScenarioError as err:
            raise _err(src, f"targets[{i}].scheme: {err}") from None
    return loaded


# ----------------------------------------------------------------------------- evaluator
@dataclass
class Detail:
    """Per call: the target values of every candidate at its chosen variant combination."""

    ours: np.ndarray      # (S, T)
    res: np.ndarray       # (S, T)
    combo: np.ndarray     # (S,)


class CalEvaluator:
    """Scaled candidates → one call of (candidates × target runs); the interface
    :func:`dynsurf.tuning.tune.optimise` drives (``spec.vars``, ``spec.optimizer``, ``calls``,
    ``restart``).  The runs go through ``executor`` and, with ``out``, into a sweep results
    directory (:class:`dynsurf.tuning.evals.Evaluations`), ordered scenario by scenario so
    that a chunk has one base.
    """

    def __init__(self, loaded: LoadedCalibration, params: list[Param], optimizer: Optimizer,
                 fixed: dict[str, Any] | None = None, executor: Any = None,
                 out: Path | None = None, plan_hash: str | None = None,
                 bases: list[Scenario] | None = None, allow_code_change: bool = False) -> None:
        from dynsurf.tuning.evals import Evaluations
        from dynsurf.tuning.tune import make_executor

        self.loaded = loaded
        self.spec = SimpleNamespace(vars=params, optimizer=optimizer)
        self.params = params
        self.fixed = dict(fixed or {})
        self._own = executor is None
        self.executor = make_executor() if executor is None else executor
        self.bases = bases if bases is not None else loaded.bases
        self.calls: list[Call] = []
        self.details: list[Detail] = []
        self.restart = 0
        self.simulated = 0
        self.replayed = 0
        L = loaded
        self.ucols = [f"u{j}" for j in range(len(params))]
        self.ppaths = [p.path for p in L.spec.params]
        paths = ["call", "restart", "phase", "cand", "run", "scenario", "scheme", "v_max",
                 "option", *self.ucols, *self.ppaths]
        kinds = {"call": "int", "restart": "int", "phase": "str", "cand": "int", "run": "int",
                 "scenario": "str", "scheme": "str", "v_max": "float", "option": "int",
                 **dict.fromkeys(self.ucols, "float"),
                 **{p.path: "int" if p.integer else "float" for p in L.spec.params}}
        several = len(L.spec.scenarios) > 1
        describe = {"name": L.name, "spec_file": L.src, "mode": "calibrate",
                    "grid_paths": ["scenario", "scheme"] if several else ["scheme"],
                    "param_paths": [p.path for p in params], "base": L.spec.scenarios[0],
                    "spec_text": L.text if out is not None and plan_hash == L.hash else ""}
        uses = {t.metric for t in L.spec.targets}
        self.evals = Evaluations(self.bases, self.executor, plan_hash or L.hash, paths, kinds,
                                 ["call", *self.ucols], out=out, describe=describe,
                                 chunk_size=optimizer.chunk_size, u_cmd=U_CMD in uses,
                                 allow_code_change=allow_code_change)
        self._base_data = [scenario_dict(b) for b in self.bases]
        # execution order: scenario by scenario, then candidate, then run
        self._by_scen = [[r for r, run in enumerate(L.runs) if run.scenario == k]
                         for k in range(len(self.bases))]

    def values(self, u: np.ndarray) -> dict[str, Any]:
        return {p.path: p.value(x) for p, x in zip(self.params, u, strict=True)}

    def _param_scen(self, path: str) -> list[int]:
        for p in self.loaded.spec.params:
            if p.path == path:
                return self.loaded._scen(p)
        return list(range(len(self.bases)))

    def run(self, values: list[dict[str, Any]], U: np.ndarray,
            phase: str) -> tuple[np.ndarray, np.ndarray]:
        """Every candidate on every target run: ``(metrics (S, R, M), codes (S, R))``."""
        L = self.loaded
        S, R = len(values), len(L.runs)
        rows: dict[str, list[Any]] = {p: [] for p in self.evals.plan.paths}
        ovs: list[dict[str, Any]] = []
        groups: list[int] = []
        where: list[tuple[int, int]] = []
        for k, runs in enumerate(self._by_scen):
            for s, val in enumerate(values):
                allv = {**self.fixed, **val}
                for r in runs:
                    run = L.runs[r]
                    ov = {p: x for p, x in allv.items() if run.scenario in self._param_scen(p)}
                    ov.update(run.overrides(L.variants, ov, self._base_data[k]))
                    ovs.append(ov)
                    groups.append(k)
                    where.append((s, r))
                    for key, x in (("call", len(self.calls)), ("restart", self.restart),
                                   ("phase", phase), ("cand", s), ("run", r),
                                   ("scenario", L.spec.scenarios[k]), ("scheme", run.scheme),
                                   ("v_max", ov.get("actuator.v_max", math.nan)),
                                   ("option", run.option)):
                        rows[key].append(x)
                    for j, c in enumerate(self.ucols):
                        rows[c].append(float(U[s, j]))
                    for p in self.ppaths:
                        rows[p].append(allv.get(p, math.nan))
        met, codes, _status, rep = self.evals.run(rows, ovs, groups)
        self.simulated += len(ovs) - rep
        self.replayed += rep
        out_m = np.full((S, R, met.shape[1]), math.nan)
        out_c = np.zeros((S, R), dtype=np.int64)
        for i, (s, r) in enumerate(where):
            out_m[s, r], out_c[s, r] = met[i], codes[i]
        return out_m, out_c

    def score(self, met: np.ndarray, codes: np.ndarray) -> tuple[Scores, Detail]:
        return score(self.loaded, met, codes)

    def disorder(self, values: dict[str, Any]) -> int:
        """How many neighbours of the ``ascending`` lists are not strictly increasing."""
        allv = {**self.fixed, **values}
        n = 0
        for chain in self.loaded.spec.ascending:
            xs = [float(allv[p]) if p in allv else float(get_path(self._base_data[0], p, "asc"))
                  for p in chain]
            n += sum(1 for a, b in itertools.pairwise(xs) if not a < b)
        return n

    def __call__(self, U: np.ndarray, phase: str) -> Call:
        U = np.ascontiguousarray(np.clip(np.asarray(U, dtype=float), 0.0, 1.0))
        values = [self.values(u) for u in U]
        before = self.replayed
        met, codes = self.run(values, U, phase)
        sc, det = self.score(met, codes)
        bad = np.array([self.disorder(v) for v in values], dtype=float)
        if bad.any():  # an ordering the spec requires is broken: infeasible, ranked below
            viol = sc.violation + bad
            feas = sc.feasible & (bad == 0)
            sc = Scores(sc.objective, viol, feas,
                        np.where(feas, sc.objective, INFEASIBLE * (1.0 + viol)), sc.failures)
        call = Call(len(self.calls), phase, U, [{**self.fixed, **v} for v in values], sc,
                    self.replayed - before == codes.size, self.restart)
        self.calls.append(call)
        self.details.append(det)
        return call

    def close(self) -> None:
        """Release the results directory (and the executor this evaluator made)."""
        self.evals.close()
        if self._own:
            self.executor.close()

    def best(self) -> tuple[dict[str, Any], float, np.ndarray, np.ndarray, int]:
        """Values, objective, target values, residuals and variant combo of the best."""
        i, j = _best(self.calls)
        d = self.details[i]
        return (dict(self.calls[i].values[j]), float(self.calls[i].scores.objective[j]),
                d.ours[j], d.res[j], int(d.combo[j]))


def score(loaded: LoadedCalibration, met: np.ndarray, codes: np.ndarray
          ) -> tuple[Scores, Detail]:
    """Objective per candidate: weighted RMS of the residuals, best variant combination."""
    L = loaded
    S = met.shape[0]
    T = L.published.size
    bad = codes != 0
    m = np.where(bad[:, :, None], np.nan, met)
    ours = m[:, L.index, L.col[None, :]]                       # (S, C, T)
    res = residuals(ours, L.published, L.r)
    w = L.weight
    obj_c = np.sqrt(np.sum(w * res ** 2, axis=2) / w.sum())     # NaN if any NaN
    objective = np.full(S, math.nan)
    combo = np.zeros(S, dtype=np.int64)
    out_ours = np.full((S, T), math.nan)
    out_res = np.full((S, T), math.nan)
    for s in range(S):
        if np.isfinite(obj_c[s]).any():
            c = int(np.nanargmin(obj_c[s]))
            objective[s], combo[s] = obj_c[s, c], c
        else:
            c = 0
        out_ours[s], out_res[s] = ours[s, c], res[s, c]
    failures = bad.sum(axis=1)
    feas = np.isfinite(objective)
    viol = np.where(feas, 0.0, np.maximum(failures, 1).astype(float))
    fit = np.where(feas, objective, INFEASIBLE * (1.0 + viol))
    return Scores(objective, viol, feas, fit, failures), Detail(out_ours, out_res, combo)


# ----------------------------------------------------------------------------- result
@dataclass
class CalibrationResult:
    """Outcome of :func:`calibrate` (also in ``result.json``)."""

    values: dict[str, Any]
    objective: float
    start: dict[str, Any]
    table: list[dict[str, Any]]
    variants: dict[str, str]
    profiles: dict[str, list[dict[str, Any]]]
    unreached: list[str]
    never_reached: list[str]
    stability: dict[str, Any]
    evaluations: int
    runs_simulated: int
    runs_replayed: int
    out: Path | None = None
    wall_s: float = 0.0
    history: list[float] = field(default_factory=list)

    def summary(self) -> str:
        lines = [f"calibrated: objective (RMS of log residuals beyond rounding) = "
                 f"{self.objective:.6g}"]
        for p, v in self.values.items():
            lines.append(f"  {p} = {v:.6g}   (start {self.start.get(p)!r})")
        if self.variants:
            lines.append("  variants: " + ", ".join(f"{k} -> {v}"
                                                     for k, v in self.variants.items()))
        inside = sum(1 for r in self.table if r["inside"])
        lines.append(f"{inside}/{len(self.table)} targets inside their rounding interval")
        st = self.stability
        lines.append(f"stability: objective {st['objective']:.6g} at dt, {st['objective_fine']:.6g}"
                     f" at dt x {st['dt_factor']:g}" + ("  MOVED > "
                                                       f"{st['threshold']:.0%}" if st["moved"]
                                                       else ""))
        if self.unreached:
            lines.append("unreached (outside at the optimum and at every profile point): "
                         + "; ".join(self.unreached))
        lines.append(f"{self.evaluations} candidates; {self.runs_simulated} runs simulated, "
                     f"{self.runs_replayed} replayed; {self.wall_s:.1f} s")
        return "\n".join(lines)


def _table(loaded: LoadedCalibration, ours: np.ndarray, res: np.ndarray) -> list[dict[str, Any]]:
    rows = []
    for j, t in enumerate(loaded.spec.targets):
        o, p = float(ours[j]), float(loaded.published[j])
        rows.append({"target": loaded.target_label(j),
                     "scenario": loaded.spec.scenarios[loaded.spec.target_scenario(t)],
                     "scheme": t.scheme, "metric": t.metric, "v_max": t.v_max,
                     "ours": o, "published": p, "printed": str(t.value),
                     "rel_error": o / p - 1.0 if math.isfinite(o) else math.nan,
                     "log_halfwidth": float(loaded.r[j]), "residual": float(res[j]),
                     "inside": bool(res[j] == 0.0)})
    return rows


def _table_text(res: CalibrationResult) -> str:
    lines = [f"objective = {res.objective:.6g} (weighted RMS of max(0, |ln(ours/published)| - r))",
             f"{'target':46s}{'ours':>12s}{'published':>12s}{'rel.err':>10s}{'resid':>9s}"
             f"  inside"]
    for r in res.table:
        lines.append(f"{r['target']:46s}{r['ours']:12.6g}{r['printed']:>12s}"
                     f"{r['rel_error']:10.3%}{r['residual']:9.4f}  "
                     f"{'yes' if r['inside'] else 'no'}")
    for p, v in res.values.items():
        lines.append(f"{p} = {v:.6g}")
    for k, v in res.variants.items():
        lines.append(f"variant {k}: {v}")
    lines.append("unreached (outside at the optimum and at every profile point): "
                 + ("; ".join(res.unreached) if res.unreached else "none"))
    lines.append("never inside for any evaluated parameter set: "
                 + ("; ".join(res.never_reached) if res.never_reached else "none"))
    return "\n".join(lines) + "\n"


def calibrated_toml(loaded: LoadedCalibration, k: int, res: CalibrationResult) -> str:
    """Scenario ``k`` with the fitted values as ``{value, tag = "calibrated", note}``."""
    data = tagged_dict(loaded.bases[k], res.values)
    date = _dt.date.today().isoformat()
    for p in loaded.spec.params:
        if k not in loaded._scen(p):
            continue
        note = (f"calibrated to {len(loaded.spec.targets)} published values "
                f"({loaded.name}): objective {res.objective:.6g}; was {res.start[p.path]!r}; "
                f"dynsurf {_version()}, {date}")
        set_path(data, p.path, {"value": res.values[p.path], "tag": "calibrated",
                                "note": note})
    head = (f"# {loaded.spec.scenarios[k]}: calibrated by dynsurf calibrate {loaded.name} "
            f"(objective {res.objective:.6g})\n")
    return head + to_toml(data)


def _plots(out: Path, loaded: LoadedCalibration, res: CalibrationResult) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ps = loaded.spec.params
    fig, axes = plt.subplots(1, len(ps), figsize=(3.2 * len(ps), 3.2), squeeze=False)
    for k, p in enumerate(ps):
        a = axes[0][k]
        pts = res.profiles.get(p.path, [])
        xs = [e["value"] for e in pts]
        ys = [e["objective"] for e in pts]
        a.plot(xs, ys, "o-", label="profile")
        a.plot([res.values[p.path]], [res.objective], "k*", ms=10, label="optimum")
        a.set_xscale("log" if p.scale == "log" else "linear")
        a.set_xlabel(p.path)
        a.grid(True, alpha=0.3)
        if k == 0:
            a.set_ylabel("objective")
            a.legend(fontsize=7)
    fig.suptitle(f"{loaded.name}: profiles (others re-optimised)", fontsize=9)
    fig.tight_layout()
    write_with(out / "profiles.png", lambda fh: fig.savefig(fh, format="png", dpi=110))
    plt.close(fig)


# ----------------------------------------------------------------------------- public
def _sub_hash(loaded: LoadedCalibration, sub: str, extra: Any) -> str:
    """Identity of the main search (``sub = "main"``: the spec's hash) or of a profile point."""
    if sub == "main":
        return loaded.hash
    return hashlib.sha256(json.dumps([loaded.hash, sub, extra], sort_keys=True,
                                     default=repr).encode()).hexdigest()


def calibrate(spec: Any, out: str | Path | None = None, workers: int | None = None, *,
              processes: int = 0, scheduler: Any = None, plots: bool = True,
              profile: bool = True, allow_code_change: bool = False) -> CalibrationResult:
    """Fit the free parameters of a calibration spec to its published targets.

    Parameters
    ----------
    spec : path, shipped name, dict, CalibrationSpec or LoadedCalibration
    out : path, optional
        Results folder: ``calibrated.toml`` (and ``calibrated-<case>.toml`` per scenario),
        ``table.txt``/``table.json``, ``profiles.png``, ``result.json``, and the evaluations
        as sweep results directories (``OUT`` for the main search, ``OUT/profiles/pI-J``
        per profile point; rerunning resumes; ``dynsurf sweep --summary OUT``).  Without it
        nothing is written.
    workers, processes, scheduler, allow_code_change
        Where the chunks run, and resuming rows of another dynsurf version, as in
        :func:`dynsurf.tuning.tune.tune`.
    plots : bool
        Write ``profiles.png``.
    profile : bool
        Run the identifiability profile (``[profile] points`` per parameter).

    Raises
    ------
    CalibrationError
        A bad spec, a folder holding another calibration or rows of another code version,
        or chunks that could not be computed (rerun to resume).
    """
    L = load_calibration(spec)
    with running(L.bases[0], workers, processes, scheduler, CalibrationError) as exe:
        return _calibrate(L, out, exe, plots, profile, allow_code_change)


def _calibrate(L: LoadedCalibration, out: str | Path | None, exe: Any, plots: bool,
               profile: bool, allow: bool) -> CalibrationResult:
    t0 = time.perf_counter()
    sp = L.spec
    outp = Path(out) if out is not None else None
    params = list(sp.params)

    def evaluator(sub: str, ps: list[Param], opt: Optimizer, fixed: dict[str, Any],
                  extra: Any = None) -> CalEvaluator:
        where = None if outp is None else (outp if sub == "main" else outp / "profiles" / sub)
        return CalEvaluator(L, ps, opt, fixed=fixed, executor=exe, out=where,
                            plan_hash=_sub_hash(L, sub, extra), allow_code_change=allow)

    ev = evaluator("main", params, sp.optimizer, {})
    try:
        optimise(ev)
    finally:
        ev.close()
    values, obj, ours, res_best, combo = ev.best()
    evs = [ev]
    profiles: dict[str, list[dict[str, Any]]] = {}
    prof_res: list[np.ndarray] = []
    if profile and sp.profile.points > 0:
        pr = sp.profile
        popt = sp.optimizer.model_copy(update={"popsize": pr.popsize, "maxiter": pr.maxiter,
                                               "polish_maxiter": pr.polish_maxiter,
                                               "polish": pr.polish_maxiter > 0,
                                               "restarts": 1})
        for i, p in enumerate(params):
            others = [q for q in params if q is not p]
            pts = []
            for j, u in enumerate(np.linspace(0.0, 1.0, pr.points)):
                x = p.value(float(u))
                pev = evaluator(f"p{i}-{j}", others, popt, {p.path: x}, [p.path, x])
                try:
                    if others:
                        # the optimum's other values first: the polish then starts from the
                        # better of it and the DE's best (optimise polishes from the best call)
                        pev(np.array([[q.scaled(values[q.path]) for q in others]]), "seed")
                        optimise(pev)
                    else:
                        pev(np.zeros((1, 0)), "profile")
                finally:
                    pev.close()
                pv, pobj, _po, pres, _pc = pev.best()
                evs.append(pev)
                prof_res.append(pres)
                pts.append({"value": x, "objective": pobj,
                            "others": {q.path: pv[q.path] for q in others}})
            profiles[p.path] = pts
    # stability: the optimum at dt · factor
    fine = [with_overrides(b, {"simulation.dt": b.simulation.dt * sp.stability.dt_factor},
                           src="stability") for b in L.bases]
    sev = CalEvaluator(L, [], sp.optimizer, fixed=values, executor=exe, bases=fine)
    sev(np.zeros((1, 0)), "stability")
    fobj = float(sev.calls[0].scores.objective[0])
    moved = not (math.isfinite(fobj) and abs(fobj - obj) <= sp.stability.threshold * max(
        abs(obj), STABILITY_FLOOR))
    labels = [L.target_label(j) for j in range(len(sp.targets))]
    unreached_mask = res_best > 0
    for pres in prof_res:
        unreached_mask &= ~(pres == 0)
    order = np.argsort(-np.nan_to_num(res_best, nan=np.inf))
    unreached = [labels[j] for j in order if unreached_mask[j]]
    ever = np.zeros(len(labels), dtype=bool)
    for e in evs:
        for d in e.details:
            ever |= (d.res == 0).any(axis=0)
    never = [labels[j] for j in order if not ever[j]]
    variants = {}
    for g, s in enumerate(L.groups):
        variants[s] = L.variants[s].label(L.combos[combo][g])
    history = []
    bf = math.inf
    for c in ev.calls:
        bf = min(bf, float(np.min(c.scores.fitness)))
        history.append(bf)
    result = CalibrationResult(
        values={p.path: values[p.path] for p in params}, objective=obj,
        start=L.start_values(), table=_table(L, ours, res_best), variants=variants,
        profiles=profiles, unreached=unreached, never_reached=never,
        stability={"objective": obj, "objective_fine": fobj,
                   "dt": [b.simulation.dt for b in L.bases],
                   "dt_factor": sp.stability.dt_factor, "threshold": sp.stability.threshold,
                   "moved": bool(moved)},
        evaluations=sum(c.U.shape[0] for e in evs for c in e.calls),
        runs_simulated=sum(e.simulated for e in evs) + sev.simulated,
        runs_replayed=sum(e.replayed for e in evs), out=outp, history=history)
    if outp is not None:
        for k, name in enumerate(sp.scenarios):
            txt = calibrated_toml(L, k, result)
            if k == 0:
                write_text(outp / "calibrated.toml", txt)
            if len(sp.scenarios) > 1:
                write_text(outp / f"calibrated-{name.replace('/', '-')}.toml", txt)
        write_text(outp / "table.txt", _table_text(result))
        write_text(outp / "table.json", json.dumps({
            "objective": obj, "values": result.values, "variants": variants,
            "targets": result.table, "unreached": unreached, "never_reached": never},
            indent=2, default=float))
        if plots:
            _plots(outp, L, result)
    result.wall_s = time.perf_counter() - t0
    if outp is not None:
        write_text(outp / "result.json", json.dumps({
            "name": L.name, "objective": obj, "values": result.values, "start": result.start,
            "variants": variants, "profiles": profiles, "unreached": unreached,
            "never_reached": never, "stability": result.stability,
            "evaluations": result.evaluations, "runs_simulated": result.runs_simulated,
            "runs_replayed": result.runs_replayed, "wall_s": result.wall_s,
            "history": history, "dynsurf": _version()}, indent=2, default=float))
    return result
