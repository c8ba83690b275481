"""Sweep specifications: a base scenario, what to vary, what to keep, how to chunk.

A sweep file is TOML, validated like a scenario (pydantic, unknown keys refused) and every
failure is one line naming the file and the field.  Every parameter path is checked against
the base scenario before anything runs::

    name = "smd-mc"
    base = "chen2016/smd-case1"        # built-in name, or a path relative to this file
    mode = "random"                    # "grid" | "random" | "lhs"
    n = 1000                           # draws (random / lhs)
    seed = 1
    chunk_size = 50
    metrics = ["IAE", "ISDE", "IAV", "ISDV"]
    signals = ["u"]                    # per-run summaries (final, max |x|, RMS)

    [set]                              # fixed overrides of the base
    "simulation.t_final" = 2.0

    [[grid]]                           # crossed with each other and with the draws
    path = "controller.scheme"
    values = ["S1", "S2", "S3"]

    [[grid]]
    path = "actuator.v_max"
    range = { start = 10.0, stop = 18.0, num = 5 }

    [[params]]
    path = "plant.params.m"
    distribution = { kind = "uniform", low = 0.21, high = 0.39 }
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from dynsurf.core import shipped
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


#: Largest memory a chunk's recorded series may take (only when ``signals`` are kept).
MAX_CHUNK_GIB = 2.0


class SweepError(ValueError):
    """A sweep specification, results directory or execution problem; the message is one line."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Range(_Strict):
    """``num`` values from ``start`` to ``stop`` inclusive, evenly or geometrically spaced."""

    start: FiniteFloat
    stop: FiniteFloat
    num: Annotated[int, Field(ge=1, le=1_000_000)]
    spacing: Literal["linear", "log"] = "linear"

    @model_validator(mode="after")
    def _check(self) -> Range:
        if self.spacing == "log" and not (self.start > 0 and self.stop > 0):
            raise ValueError(f"log spacing needs start > 0 and stop > 0 (got start={self.start}, "
                             f"stop={self.stop})")
        return self

    def values(self) -> list[float]:
        """The grid values as Python floats."""
        fn = np.geomspace if self.spacing == "log" else np.linspace
        return [float(v) for v in fn(self.start, self.stop, self.num)]


class GridAxis(_Strict):
    """One grid axis: a parameter path and ``values``, a ``range``, or ``values_from``.

    ``values_from`` names a list in the base scenario (e.g. ``"study.v_max_sweep"``), so a
    sweep reproducing a paper table uses the values its scenario file declares.
    """

    path: str
    values: list[Any] | None = None
    range: Range | None = None
    values_from: str | None = None

    @model_validator(mode="before")
    @classmethod
    def _hint(cls, data: Any) -> Any:
        if isinstance(data, dict) and "distribution" in data:
            raise ValueError("a distribution belongs in a [[params]] entry, not in [[grid]]")
        return data

    @field_validator("values")
    @classmethod
    def _nonempty(cls, v: list[Any] | None) -> list[Any] | None:
        if v is not None and not v:
            raise ValueError("empty grid: give at least one value")
        if v is not None and any(isinstance(x, float) and not math.isfinite(x) for x in v):
            raise ValueError("grid values must be finite")
        return v

    @model_validator(mode="after")
    def _one(self) -> GridAxis:
        if sum(x is not None for x in (self.values, self.range, self.values_from)) != 1:
            raise ValueError("give exactly one of values = [...], range = {start, stop, num} "
                             "or values_from = \"study.…\"")
        return self

    def points(self) -> list[Any]:
        """The values of this axis (``values_from`` must have been resolved)."""
        if self.values_from is not None:
            raise RuntimeError("values_from is resolved by load_spec")
        return list(self.values) if self.values is not None else self.range.values()


class Distribution(_Strict):
    """A distribution to draw a parameter from, optionally truncated to ``bounds``.

    ``uniform`` takes ``low < high``; ``loguniform`` takes ``0 < low < high``; ``normal`` takes
    ``mean`` and ``std > 0``.  ``bounds = [lo, hi]`` truncates any of them.
    """

    kind: Literal["uniform", "normal", "loguniform"]
    low: FiniteFloat | None = None
    high: FiniteFloat | None = None
    mean: FiniteFloat | None = None
    std: FiniteFloat | None = None
    bounds: Annotated[list[FiniteFloat], Field(min_length=2, max_length=2)] | None = None

    @model_validator(mode="after")
    def _check(self) -> Distribution:
        given = {k for k in ("low", "high", "mean", "std") if getattr(self, k) is not None}
        need = {"normal": {"mean", "std"}}.get(self.kind, {"low", "high"})
        if given != need:
            raise ValueError(f"kind = {self.kind!r} takes exactly {' and '.join(sorted(need))} "
                             f"(got {', '.join(sorted(given)) or 'none'})")
        if self.kind == "normal" and not self.std > 0:
            raise ValueError(f"std must be > 0 (got {self.std})")
        if self.kind == "uniform" and not self.low < self.high:
            raise ValueError(f"low must be < high (got low={self.low}, high={self.high})")
        if self.kind == "loguniform" and not 0 < self.low < self.high:
            raise ValueError(f"loguniform needs 0 < low < high (got low={self.low}, "
                             f"high={self.high})")
        if self.bounds is not None:
            lo, hi = self.bounds
            if not lo < hi:
                raise ValueError(f"bounds must be [lo, hi] with lo < hi (got {self.bounds})")
            slo, shi = self._raw_support()
            if hi <= slo or lo >= shi:
                raise ValueError(f"bounds {self.bounds} do not overlap the support "
                                 f"[{slo}, {shi}]")
        return self

    def _frozen(self) -> Any:
        from scipy import stats

        if self.kind == "uniform":
            return stats.uniform(loc=self.low, scale=self.high - self.low)
        if self.kind == "loguniform":
            return stats.loguniform(self.low, self.high)
        return stats.norm(loc=self.mean, scale=self.std)

    def _raw_support(self) -> tuple[float, float]:
        if self.kind == "normal":
            return -math.inf, math.inf
        return float(self.low), float(self.high)

    def support(self) -> tuple[float, float]:
        """Smallest and largest value a draw can take."""
        lo, hi = self._raw_support()
        if self.bounds is not None:
            lo, hi = max(lo, self.bounds[0]), min(hi, self.bounds[1])
        return lo, hi

    def ppf(self, u: np.ndarray) -> np.ndarray:
        """Map uniform numbers in (0, 1) to draws (inverse CDF, truncated to the bounds)."""
        d = self._frozen()
        lo, hi = self.support()
        c_lo = float(d.cdf(lo)) if math.isfinite(lo) else 0.0
        c_hi = float(d.cdf(hi)) if math.isfinite(hi) else 1.0
        x = d.ppf(c_lo + u * (c_hi - c_lo))
        return np.clip(x, lo, hi)


class ParamDraw(_Strict):
    """A parameter drawn at random (``mode = "random"``) or by Latin hypercube (``"lhs"``)."""

    path: str
    distribution: Distribution

    @model_validator(mode="before")
    @classmethod
    def _hint(cls, data: Any) -> Any:
        if isinstance(data, dict) and ("values" in data or "range" in data):
            raise ValueError("values / range belong in a [[grid]] entry, not in [[params]]")
        return data


class SweepSpec(_Strict):
    """A validated sweep file (see the module docstring for the format)."""

    name: str = ""
    description: str = ""
    base: str
    mode: Literal["grid", "random", "lhs"] = "grid"
    n: Annotated[int, Field(ge=1, le=100_000_000)] | None = None
    seed: Annotated[int, Field(ge=0)] = 0
    chunk_size: Annotated[int, Field(ge=1, le=1_000_000)] = 64
    metrics: list[str] | None = None
    signals: list[str] = []
    series: bool = False
    set: dict[str, Any] = {}
    grid: list[GridAxis] = []
    params: list[ParamDraw] = []

    @model_validator(mode="after")
    def _check(self) -> SweepSpec:
        if self.mode == "grid":
            if self.params:
                raise ValueError("[[params]] draws need mode = 'random' or 'lhs' (got 'grid')")
            if not self.grid:
                raise ValueError("mode = 'grid' needs at least one [[grid]] entry")
            if self.n is not None:
                raise ValueError("n (number of draws) needs mode = 'random' or 'lhs'")
        else:
            if not self.params:
                raise ValueError(f"mode = {self.mode!r} needs at least one [[params]] entry")
            if self.n is None:
                raise ValueError(f"mode = {self.mode!r} needs n, the number of draws")
        paths = [a.path for a in self.grid] + [p.path for p in self.params]
        dup = sorted({p for p in paths if paths.count(p) > 1})
        if dup:
            raise ValueError(f"parameter paths must be distinct (repeated: {', '.join(dup)})")
        both = sorted(set(paths) & set(self.set))
        if both:
            raise ValueError(f"paths both fixed in [set] and swept: {', '.join(both)}")
        if self.series and not self.signals:
            raise ValueError("series = true needs signals = [...] to name the signals kept")
        return self

    @property
    def paths(self) -> list[str]:
        """Swept paths: grid axes first, then drawn parameters."""
        return [a.path for a in self.grid] + [p.path for p in self.params]

    @property
    def n_draws(self) -> int:
        """Draws per grid point (1 for a pure grid)."""
        return 1 if self.mode == "grid" else int(self.n)


def metric_names() -> list[str]:
    """Names of the per-run metrics a sweep can keep (the keys of ``Result.metrics()``)."""
    from dynsurf import metrics as M
    from dynsurf.core.layout import ACC_SIZE

    z = np.zeros(ACC_SIZE)
    return list(M.tracking_metrics(z, z, 1.0))


def _flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict):
            out.update(_flatten(v, key))
        else:
            out[key] = v
    return out


class LoadedSpec:
    """A spec together with its resolved base scenario (``[set]`` applied).

    Attributes
    ----------
    spec : SweepSpec
    src : str
        The file name used in messages.
    base : Scenario
        The base scenario with the ``[set]`` overrides applied.
    metrics : list of str
        Metrics kept (all of them when the file does not say).
    text : str
        The TOML text of the spec (kept next to the results).
    """

    def __init__(self, spec: SweepSpec, src: str, base: Scenario, metrics: list[str],
                 text: str) -> None:
        self.spec = spec
        self.src = src
        self.base = base
        self.metrics = metrics
        self.text = text

    @property
    def name(self) -> str:
        """The sweep's name (file stem when the spec gives none)."""
        return self.spec.name or Path(self.src).stem


def _inner(err: ScenarioError) -> str:
    return str(err).removeprefix("--set ")


def _check_value(src: str, field: str, base: Scenario, path: str, value: Any) -> None:
    """Refuse a value the base scenario's schema does not accept at ``path``."""
    try:
        with_overrides(base, {path: value}, src=path)
    except ScenarioError as err:
        raise SweepError(f"{src}: field {field}: {path} = {value!r} is not valid for the base "
                         f"scenario: {_inner(err)}") from None


def _check_path(src: str, field: str, base: Scenario, path: str) -> None:
    """Refuse a path that names no parameter of the base scenario, saying what exists."""
    node: Any = scenario_dict(base)
    done = ""
    for part in path.split("."):
        key, *idx = part.replace("]", "").split("[")
        here = f"{done}.{key}" if done else key
        if not isinstance(node, dict):
            raise SweepError(f"{src}: field {field}: no parameter {path!r} in the base "
                             f"scenario ({done} is not a table)")
        if key == "lambda_" and "lambda" in node:
            key = "lambda"
        if key not in node:
            where = f"{done} has" if done else "tables are"
            raise SweepError(f"{src}: field {field}: no parameter {path!r} in the base "
                             f"scenario ({where}: {', '.join(sorted(node))})")
        node = node[key]
        for i in idx:
            if not i.isdigit() or not isinstance(node, list) or int(i) >= len(node):
                size = len(node) if isinstance(node, list) else 0
                raise SweepError(f"{src}: field {field}: no parameter {path!r} in the base "
                                 f"scenario (index {i} out of range: {here} has {size} "
                                 f"entries)")
            node = node[int(i)]
            here += f"[{i}]"
        done = here


def load_spec(path: str | Path, overrides: dict[str, Any] | None = None) -> LoadedSpec:
    """Read, validate and resolve a sweep file; every path is checked against the base.

    Parameters
    ----------
    path : str or Path
        The TOML file, or the name of a shipped sweep (``chen2016-table3``).
    overrides : dict, optional
        Extra ``[set]`` entries (dotted path → value), e.g. from ``--set`` on the command line.

    Raises
    ------
    SweepError
        One line naming the file and the field.
    """
    p = resolve_spec(path)
    src = str(path)
    try:
        text = p.read_text(encoding="utf-8")
        data = tomllib.loads(text)
    except OSError as err:
        raise SweepError(f"{src}: cannot read: {err.strerror}") from None
    except tomllib.TOMLDecodeError as err:
        raise SweepError(f"{src}: not valid TOML: {err}") from None
    if isinstance(data.get("set"), dict):
        data["set"] = _flatten(data["set"])
    if overrides:
        data["set"] = {**data.get("set", {}), **overrides}
    try:
        spec = SweepSpec.model_validate(data)
    except ValidationError as err:
        raise SweepError(format_validation_error(err, src)) from None
    base_ref = spec.base
    rel = (p.parent / base_ref) if not Path(base_ref).is_absolute() else Path(base_ref)
    target: str | Path = rel if rel.suffix == ".toml" and rel.exists() else base_ref
    try:
        resolve(target)
    except ScenarioError:
        raise SweepError(f"{src}: field base: {base_ref!r} is neither a file (relative to the "
                         f"spec) nor a built-in scenario ({', '.join(builtin_names())})"
                         ) from None
    try:
        base = load(target)
    except ScenarioError as err:
        raise SweepError(f"{src}: field base: {err}") from None
    for key in spec.set:
        _check_path(src, f"set.{key}", base, key)
    try:
        base = with_overrides(base, spec.set, src=f"{src} [set]")
    except ScenarioError as err:
        raise SweepError(f"{src}: field set: {_inner(err)}") from None
    axes = []
    for i, ax in enumerate(spec.grid):
        if ax.values_from is not None:
            vals = _get_path(scenario_dict(base), ax.values_from)
            if not isinstance(vals, list) or not vals:
                raise SweepError(f"{src}: field grid[{i}].values_from: {ax.values_from!r} is "
                                 f"not a non-empty list in the base scenario (got {vals!r})")
            ax = ax.model_copy(update={"values": vals, "values_from": None})
        axes.append(ax)
        pts = ax.points()
        _check_path(src, f"grid[{i}].path", base, ax.path)
        if ax.values is not None:
            for j, v in enumerate(pts):
                _check_value(src, f"grid[{i}].values[{j}]", base, ax.path, v)
        else:  # a range is checked at its ends (schema limits are intervals)
            for v in {pts[0], pts[-1]}:
                _check_value(src, f"grid[{i}].range", base, ax.path, v)
    for i, pd in enumerate(spec.params):
        lo, hi = pd.distribution.support()
        probes = [v for v in (lo, hi) if math.isfinite(v)] or [pd.distribution.mean]
        _check_path(src, f"params[{i}].path", base, pd.path)
        for v in probes:
            try:
                with_overrides(base, {pd.path: v}, src=pd.path)
            except ScenarioError as err:
                raise SweepError(f"{src}: field params[{i}].distribution: draws can reach "
                                 f"{v!r} where the base scenario refuses it: {_inner(err)}; "
                                 f"narrow low/high or add bounds") from None
    spec = spec.model_copy(update={"grid": axes})
    allowed = metric_names()
    metrics = list(spec.metrics) if spec.metrics is not None else allowed
    bad = [m for m in metrics if m not in allowed]
    if bad or not metrics:
        raise SweepError(f"{src}: field metrics: unknown metric(s) {bad}; allowed: "
                         f"{', '.join(allowed)}")
    if spec.signals:
        from dynsurf.engine.simulate import pack

        names = pack(base).signal_names
        bad = [s for s in spec.signals if s not in names]
        if bad:
            raise SweepError(f"{src}: field signals: unknown signal(s) {bad}; the base scenario "
                             f"has: {', '.join(names)}")
        sim = base.simulation
        gib = (spec.chunk_size * (sim.n_steps // sim.record_every + 1) * len(names) * 8
               / 2**30)
        if gib > MAX_CHUNK_GIB:
            raise SweepError(f"{src}: field chunk_size: keeping signals records every run, "
                             f"{gib:.1f} GiB per chunk of {spec.chunk_size} (limit "
                             f"{MAX_CHUNK_GIB} GiB); lower chunk_size or raise "
                             f"simulation.record_every")
    return LoadedSpec(spec, src, base, metrics, text)


def _get_path(data: Any, path: str) -> Any:
    """The value at a dotted path (``study.v_max_sweep``, ``controller.k[1]``), or None."""
    try:
        return get_path(data, path)
    except ScenarioError:
        return None


def shipped_specs() -> list[str]:
    """Names of the sweep files shipped with dynsurf."""
    return shipped.names("dynsurf.sweeps")


def resolve_spec(path: str | Path) -> Path:
    """A file path, or the name of a shipped file."""
    found = shipped.find(path, "dynsurf.sweeps")
    if found is None:
        raise SweepError(f"{path}: no such sweep file or shipped sweep "
                    f"(shipped: {', '.join(shipped_specs())})")
    return found
