"""Tuning specifications: a base scenario, decision variables, a robust objective, constraints.

A tuning file is TOML, validated with pydantic (unknown keys refused); every failure is one
line naming the file and the field, and every path is checked against the base scenario
before anything runs::

    name = "smd-s1"
    base = "chen2016/smd-case1"        # built-in name, or a path relative to this file

    [set]                              # fixed overrides of the base
    "simulation.dt" = 1e-3

    [[vars]]                           # decision variables
    path = "controller.k[0]"
    low = 2.0
    high = 40.0
    scale = "log"                      # "linear" | "log"
    integer = false

    [objective]
    terms = [{ metric = "IAE", weight = 1.0 }]
    aggregate = "mean"                 # "mean" | "max" | "cvar" (+ alpha)

    [robust]
    n = 8
    seed = 1
    draws = { "plant.params.m" = ["rel_uniform", -0.3, 0.3] }

    [constraints]
    no_failure = true
    max_abs_v = 14.0                   # any metric: its value ≤ limit in every draw

    [optimizer]
    popsize = 6
    maxiter = 10
    seed = 0
    polish = true

    [validation]
    n = 32
    seed = 2                           # must differ from robust.seed
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from dynsurf.core import shipped
from dynsurf.engine.batch import DISTRIBUTIONS, METRIC_NAMES, draw_overrides
from dynsurf.scenarios.loader import (
    ScenarioError,
    builtin_names,
    format_validation_error,
    get_path,
    load,
    resolve,
    scenario_dict,
    with_overrides,
)
from dynsurf.scenarios.schema import Scenario

FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
#: Largest |u| of the controller command *before* the actuator (``max_abs_v`` is after it):
#: the ``max_abs`` of the loop's control signals (:mod:`dynsurf.tuning.evals`).
U_CMD = "max_abs_u_cmd"
#: The metrics an objective term, a constraint or a calibration target may name.
METRICS: tuple[str, ...] = (*METRIC_NAMES, U_CMD)


class TuneError(ValueError):
    """A tuning specification or results-directory problem; the message is one line."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Var(_Strict):
    """One decision variable: a scenario path searched in ``[low, high]``."""

    path: str
    low: FiniteFloat
    high: FiniteFloat
    scale: Literal["linear", "log"] = "linear"
    integer: bool = False

    @model_validator(mode="after")
    def _check(self) -> Var:
        if not self.low < self.high:
            raise ValueError(f"low must be < high (got low={self.low}, high={self.high})")
        if self.scale == "log" and not self.low > 0:
            raise ValueError(f"scale = 'log' needs low > 0 (got low={self.low})")
        if self.integer and math.floor(self.high) < math.ceil(self.low):
            raise ValueError(f"integer variable: no integer in [{self.low}, {self.high}]")
        return self

    def value(self, u: float) -> float | int:
        """The variable's value at the scaled coordinate ``u`` in [0, 1]."""
        u = min(max(float(u), 0.0), 1.0)
        if self.scale == "log":
            x = math.exp(math.log(self.low) + u * (math.log(self.high) - math.log(self.low)))
        else:
            x = self.low + u * (self.high - self.low)
        x = min(max(x, self.low), self.high)
        if self.integer:
            return int(min(max(round(x), math.ceil(self.low)), math.floor(self.high)))
        return float(x)

    def scaled(self, x: float) -> float:
        """The scaled coordinate of a value (clipped to [0, 1])."""
        x = min(max(float(x), self.low), self.high)
        if self.scale == "log":
            u = (math.log(x) - math.log(self.low)) / (math.log(self.high) - math.log(self.low))
        else:
            u = (x - self.low) / (self.high - self.low)
        return min(max(u, 0.0), 1.0)


class Term(_Strict):
    """``weight · metric`` in the objective."""

    metric: str
    weight: FiniteFloat = 1.0

    @field_validator("metric")
    @classmethod
    def _known(cls, v: str) -> str:
        if v not in METRICS:
            raise ValueError(f"unknown metric {v!r}; allowed: {', '.join(METRICS)}")
        return v


class Objective(_Strict):
    """A weighted sum of metrics per draw, aggregated over the robust draws."""

    terms: Annotated[list[Term], Field(min_length=1)]
    aggregate: Literal["mean", "max", "cvar"] = "mean"
    alpha: Annotated[float, Field(gt=0.0, lt=1.0)] | None = None

    @model_validator(mode="after")
    def _check(self) -> Objective:
        if self.aggregate == "cvar" and self.alpha is None:
            raise ValueError("aggregate = 'cvar' needs alpha in (0, 1) (mean of the worst "
                             "(1 - alpha) share of the draws)")
        if self.aggregate != "cvar" and self.alpha is not None:
            raise ValueError(f"alpha needs aggregate = 'cvar' (got {self.aggregate!r})")
        return self

    def describe(self) -> str:
        """``mean(1*IAE + 0.1*IAV)``."""
        body = " + ".join(f"{t.weight:g}*{t.metric}" for t in self.terms)
        agg = f"cvar{self.alpha:g}" if self.aggregate == "cvar" else self.aggregate
        return f"{agg}({body})"


class Robust(_Strict):
    """``n`` Monte Carlo draws of the uncertain parameters (as ``draw_overrides`` takes them)."""

    n: Annotated[int, Field(ge=1, le=100_000)] = 1
    seed: Annotated[int, Field(ge=0)] = 0
    draws: dict[str, tuple[str, FiniteFloat, FiniteFloat]] = {}

    @field_validator("draws")
    @classmethod
    def _dists(cls, v: dict[str, tuple[str, float, float]]) -> dict[str, Any]:
        for path, (dist, _a, _b) in v.items():
            if dist not in DISTRIBUTIONS:
                raise ValueError(f"{path}: distribution must be one of "
                                 f"{', '.join(DISTRIBUTIONS)} (got {dist!r})")
        return v


class Constraints(_Strict):
    """``no_failure``, and ``METRIC = limit`` (metric ≤ limit in every draw)."""

    model_config = ConfigDict(extra="allow", frozen=True)

    no_failure: bool = True

    @model_validator(mode="after")
    def _check(self) -> Constraints:
        for key, val in (self.model_extra or {}).items():
            if key not in METRICS:
                raise ValueError(f"constraints.{key}: unknown constraint; allowed: no_failure, "
                                 f"{', '.join(METRICS)} (metric ≤ limit in every draw)")
            if isinstance(val, bool) or not isinstance(val, int | float) or not math.isfinite(
                    val):
                raise ValueError(f"constraints.{key}: limit must be a finite number "
                                 f"(got {val!r})")
        return self

    @property
    def limits(self) -> dict[str, float]:
        """``{metric: upper limit}``."""
        return {k: float(v) for k, v in sorted((self.model_extra or {}).items())}


class Optimizer(_Strict):
    """Differential-evolution settings (then an optional batched pattern-search polish).

    ``restarts`` independent DE searches (each with its polish), seeds derived from ``seed``
    (:func:`restart_seed`; the first is ``seed`` itself), the best of all kept.
    ``chunk_size``: runs per stored chunk, i.e. per executor task (one ``simulate_batch``).
    """

    popsize: Annotated[int, Field(ge=1, le=10_000)] = 15
    maxiter: Annotated[int, Field(ge=0, le=100_000)] = 50
    seed: Annotated[int, Field(ge=0)] = 0
    tol: Annotated[float, Field(ge=0.0)] = 0.01
    mutation: tuple[float, float] | float = (0.5, 1.0)
    recombination: Annotated[float, Field(ge=0.0, le=1.0)] = 0.7
    polish: bool = True
    polish_maxiter: Annotated[int, Field(ge=0, le=10_000)] = 40
    polish_step: Annotated[float, Field(gt=0.0, le=1.0)] = 0.05
    polish_tol: Annotated[float, Field(gt=0.0, le=1.0)] = 1e-3
    restarts: Annotated[int, Field(ge=1, le=1000)] = 1
    chunk_size: Annotated[int, Field(ge=1, le=1_000_000)] = 128


def restart_seed(seed: int, restart: int) -> int:
    """DE seed of restart ``restart`` (0-based): ``seed`` for the first, then a 32-bit
    number drawn from ``numpy.random.SeedSequence([seed, restart])`` (independent streams)."""
    if restart == 0:
        return int(seed)
    import numpy as np

    return int(np.random.SeedSequence([int(seed), int(restart)]).generate_state(1)[0])


class Validation(_Strict):
    """Fresh draws on which the tuned and the starting controller are compared."""

    n: Annotated[int, Field(ge=1, le=100_000)] | None = None
    seed: Annotated[int, Field(ge=0)] | None = None


class TuneSpec(_Strict):
    """A validated tuning file (see the module docstring for the format)."""

    name: str = ""
    description: str = ""
    base: str
    set: dict[str, Any] = {}
    vars: Annotated[list[Var], Field(min_length=1)]
    objective: Objective
    robust: Robust = Robust()
    constraints: Constraints = Constraints()
    optimizer: Optimizer = Optimizer()
    validation: Validation = Validation()

    @model_validator(mode="after")
    def _check(self) -> TuneSpec:
        paths = [v.path for v in self.vars]
        dup = sorted({p for p in paths if paths.count(p) > 1})
        if dup:
            raise ValueError(f"vars: paths must be distinct (repeated: {', '.join(dup)})")
        both = sorted(set(paths) & (set(self.set) | set(self.robust.draws)))
        if both:
            raise ValueError(f"vars: paths also fixed in [set] or drawn in [robust]: "
                             f"{', '.join(both)}")
        if self.validation.seed is not None and self.validation.seed == self.robust.seed \
                and self.robust.draws:
            raise ValueError(f"validation.seed must differ from robust.seed (both "
                             f"{self.robust.seed}): validation uses fresh draws")
        return self

    @property
    def validation_n(self) -> int:
        """Validation draws (default: 4 × the robust draws, at least 16; 1 without draws)."""
        if self.validation.n is not None:
            return int(self.validation.n)
        return max(4 * self.robust.n, 16) if self.robust.draws else 1

    @property
    def validation_seed(self) -> int:
        """Seed of the validation draws (default: ``robust.seed + 1``)."""
        return int(self.validation.seed if self.validation.seed is not None
                   else self.robust.seed + 1)


def _flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict) and not (set(v) <= {"value", "tag", "note"} and "value" in v):
            out.update(_flatten(v, key))
        else:
            out[key] = v
    return out


class LoadedTune:
    """A spec with its resolved base scenario (``[set]`` applied).

    Attributes
    ----------
    spec : TuneSpec
    src : str
        The file name used in messages.
    base : Scenario
        The base scenario with ``[set]`` applied (the starting controller).
    text : str
        The TOML text of the spec (``""`` for a spec given as an object).
    """

    def __init__(self, spec: TuneSpec, src: str, base: Scenario, text: str) -> None:
        self.spec, self.src, self.base, self.text = spec, src, base, text

    @property
    def name(self) -> str:
        """The tuning's name (file stem when the spec gives none)."""
        return self.spec.name or Path(self.src).stem or "tune"

    @property
    def hash(self) -> str:
        """SHA-256 of everything that decides the evaluations (spec + resolved base)."""
        blob = json.dumps({"spec": self.spec.model_dump(mode="json"),
                           "base": scenario_dict(self.base)}, sort_keys=True, default=repr)
        return hashlib.sha256(blob.encode()).hexdigest()

    def start_values(self) -> dict[str, Any]:
        """The base scenario's values of the decision variables."""
        data = scenario_dict(self.base)
        return {v.path: get_path(data, v.path, "vars") for v in self.spec.vars}


def _inner(err: ScenarioError) -> str:
    return str(err).split(": field ", 1)[-1]


def shipped_specs() -> list[str]:
    """Names of the tuning files shipped with dynsurf."""
    return shipped.names("dynsurf.tuning")


def resolve_spec(path: str | Path) -> Path:
    """A file path, or the name of a shipped file."""
    found = shipped.find(path, "dynsurf.tuning")
    if found is None:
        raise TuneError(f"{path}: no such tuning file or shipped spec "
                    f"(shipped: {', '.join(shipped_specs())})")
    return found


def read_toml(path: Path, src: str, error: type[ValueError]) -> tuple[str, dict[str, Any]]:
    """The text and the parsed mapping of a spec file; ``error`` (one line) if it cannot be."""
    try:
        text = path.read_text(encoding="utf-8")
        return text, tomllib.loads(text)
    except OSError as err:
        raise error(f"{src}: cannot read: {err.strerror}") from None
    except tomllib.TOMLDecodeError as err:
        raise error(f"{src}: not valid TOML: {err}") from None


def validate_spec(model: type[Any], data: dict[str, Any], src: str,
                  error: type[ValueError]) -> Any:
    """``model`` validated from ``data`` (a nested ``[set]`` flattened to dotted paths);
    ``error`` naming the file and the field."""
    data = dict(data)
    if isinstance(data.get("set"), dict):
        data["set"] = _flatten(data["set"])
    try:
        return model.model_validate(data)
    except ValidationError as err:
        raise error(format_validation_error(err, src)) from None


def load_tune(spec: str | Path | dict[str, Any] | TuneSpec | LoadedTune,
              root: str | Path | None = None) -> LoadedTune:
    """Read, validate and resolve a tuning spec; every path is checked against the base.

    Parameters
    ----------
    spec : path, shipped name, dict or TuneSpec
        The TOML file (or a shipped name), or the spec as a mapping / model.
    root : path, optional
        Folder a relative ``base`` path is taken from, for a spec given as a mapping
        (default: the current folder).

    Raises
    ------
    TuneError
        One line naming the file and the field.
    """
    if isinstance(spec, LoadedTune):
        return spec
    text = ""
    if isinstance(spec, TuneSpec):
        model, src, folder = spec, "<spec>", Path(root or ".")
    else:
        if isinstance(spec, dict):
            data, src, folder = dict(spec), "<spec>", Path(root or ".")
        else:
            p = resolve_spec(spec)
            src, folder = str(spec), p.parent
            text, data = read_toml(p, src, TuneError)
        model = validate_spec(TuneSpec, data, src, TuneError)
    base_ref = model.base
    rel = Path(base_ref) if Path(base_ref).is_absolute() else folder / base_ref
    target: str | Path = rel if rel.suffix == ".toml" and rel.exists() else base_ref
    try:
        resolve(target)
    except ScenarioError:
        raise TuneError(f"{src}: field base: {base_ref!r} is neither a file (relative to the "
                        f"spec) nor a built-in scenario ({', '.join(builtin_names())})"
                        ) from None
    try:
        base = load(target)
        base = with_overrides(base, model.set, src="set") if model.set else base
    except ScenarioError as err:
        raise TuneError(f"{src}: field {_inner(err) if model.set else 'base: ' + str(err)}"
                        ) from None
    if base.simulation.solver != "rk4":
        raise TuneError(f"{src}: field base: tuning runs batches, which need "
                        f"simulation.solver = 'rk4' (got {base.simulation.solver!r})")
    data = scenario_dict(base)
    for i, v in enumerate(model.vars):
        try:
            cur = get_path(data, v.path, f"vars[{i}].path")
        except ScenarioError as err:
            raise TuneError(f"{src}: field vars[{i}].path: no parameter {v.path!r} in the base "
                            f"scenario ({_inner(err)})") from None
        if isinstance(cur, bool) or not isinstance(cur, int | float):
            raise TuneError(f"{src}: field vars[{i}].path: {v.path} is not a number in the "
                            f"base scenario (got {cur!r})")
        for end in (v.value(0.0), v.value(1.0)):
            try:
                with_overrides(base, {v.path: end}, src=v.path)
            except ScenarioError as err:
                raise TuneError(f"{src}: field vars[{i}]: {v.path} = {end!r} (a bound) is "
                                f"refused by the scenario: {_inner(err)}") from None
    for path in model.robust.draws:
        try:
            get_path(data, path, "draws")
        except ScenarioError as err:
            raise TuneError(f"{src}: field robust.draws: no parameter {path!r} in the base "
                            f"scenario ({_inner(err)})") from None
    if U_CMD in {t.metric for t in model.objective.terms} | set(model.constraints.limits):
        from dynsurf.tuning.evals import control_signals

        try:
            control_signals(base)
        except ValueError as err:
            raise TuneError(f"{src}: field objective/constraints: {err}") from None
    if model.robust.draws:
        try:
            ov = draw_overrides(base, {k: tuple(x) for k, x in model.robust.draws.items()}, 1,
                                model.robust.seed)[0]
            with_overrides(base, ov, src="draw")
        except (ValueError, ScenarioError) as err:
            raise TuneError(f"{src}: field robust.draws: {_inner(err)}") from None
    return LoadedTune(model, src, base, text)
