"""Scenario schema: plant + actuator + controller + reference + simulation settings, as data.

A scenario is validated on load (pydantic v2, unknown keys refused) and every failure is
turned into one line that names the file, the dotted field and what is allowed.  Any value may
be written as ``{value = …, tag = "confirmed" | "inferred" | "unknown", note = "…"}``: the
value is used, the tag and note are kept in :attr:`Scenario.provenance`, so every default
chosen for something a paper leaves open carries its rationale in the file itself.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    field_validator,
    model_validator,
)

FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
PosFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]


def _d(description: str, unit: str = "", eq: str = "") -> dict[str, Any]:
    """Keyword arguments of ``Field`` for one documented field: its meaning, its unit and the
    paper equation it enters (rendered by :mod:`dynsurf.scenarios.reference` into
    docs/reference/parameters.md)."""
    return {"description": description, "json_schema_extra": {"unit": unit, "eq": eq}}


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True, strict=True)


# ----------------------------------------------------------------------------- simulation
class Simulation(_Strict):
    """Solver and timing settings."""

    t_final: PosFloat = Field(**_d(
        "simulated horizon T_f; the metrics integrate over [0, T_f]", "s", "P1 §1.5 (T_f)"))
    dt: PosFloat = Field(1e-4, **_d(
        "fixed RK4 step (solver = 'rk4') or output step (solver = 'dopri5' or 'adaptive'); "
        "t_final must be a whole number of steps", "s"))
    solver: Literal["rk4", "adaptive", "dopri5"] = Field("rk4", **_d(
        "'rk4': classic fixed-step Runge–Kutta 4 with step dt (what the studies use); "
        "'dopri5': compiled Dormand–Prince 5(4) with error control (rtol, atol) on the states "
        "and the metric integrands, recorded every dt (continuous timing only); "
        "'adaptive': scipy's solve_ivp with `method`, `rtol`, `atol`, output every dt (the "
        "oracle)"))
    method: Literal["RK45", "DOP853", "Radau", "LSODA", "BDF"] = Field("DOP853", **_d(
        "solve_ivp method when solver = 'adaptive'"))
    rtol: PosFloat = Field(1e-9, **_d(
        "relative tolerance of the adaptive solvers (dopri5, adaptive)", "—"))
    atol: PosFloat = Field(1e-11, **_d(
        "absolute tolerance of the adaptive solvers (dopri5, adaptive)", "[x]"))
    timing: Literal["continuous", "sampled"] = Field("continuous", **_d(
        "'continuous': the control law is evaluated at every RK4 stage (the papers' continuous-"
        "time controllers); 'sampled': the control is computed every Ts and held in between "
        "(zero-order hold, a digital controller)"))
    Ts: PosFloat | None = Field(None, **_d(
        "sample period of the held control when timing = 'sampled' (required then); a whole "
        "multiple of dt", "s"))
    record_every: Annotated[int, Field(ge=1)] = Field(1, **_d(
        "keep every N-th step in the recorded series (1: every step); the metrics are still "
        "accumulated at every step", "steps"))
    divergence_bound: PosFloat = Field(1e8, **_d(
        "the run stops (status 'diverged') as soon as a state or recorded signal leaves "
        "±divergence_bound or turns NaN", "[x]"))
    t_window: NonNegFloat | None = Field(None, **_d(
        "start of the window of the windowed metrics (RMS over [t_window, T_f]); default: no "
        "window", "s"))
    locate_kinks: bool = Field(False, **_d(
        "solver = 'rk4', continuous timing: locate the kinks of a memoryless actuator chain "
        "(a saturation reaching its limit, a dead zone's edge) inside a step and split the "
        "step there, so that RK4 keeps its 4th order across them (a larger dt reaches the same "
        "accuracy); other chains and families are stepped as without it"))

    @model_validator(mode="after")
    def _check(self) -> Simulation:
        if self.dt >= self.t_final:
            raise ValueError(f"dt must be < t_final (got dt={self.dt}, t_final={self.t_final})")
        steps = self.t_final / self.dt
        whole = max(1, round(steps))
        if abs(steps - whole) > 1e-9 * max(1.0, steps):
            near = self.t_final / whole
            raise ValueError(f"t_final must be a whole number of steps dt (t_final/dt = "
                             f"{steps:.6g}); the nearest dt that fits is {near:.12g} "
                             f"({whole} steps), or change t_final")
        if self.timing == "sampled":
            if self.Ts is None:
                raise ValueError("Ts is required when timing = 'sampled'")
            r = self.Ts / self.dt
            if abs(r - round(r)) > 1e-9 * max(1.0, r) or round(r) < 1:
                raise ValueError(f"Ts must be a whole multiple of dt (got Ts={self.Ts}, "
                                 f"dt={self.dt})")
        return self

    @property
    def n_steps(self) -> int:
        """Number of fixed steps covering ``[0, t_final]``."""
        return int(round(self.t_final / self.dt))


# ----------------------------------------------------------------------------- references
class SineTerm(_Strict):
    """One term ``amplitude·fn(ω t + phase)``, ``ω`` given as ``omega`` or ``omega_pi·π``."""

    amplitude: FiniteFloat = Field(**_d("amplitude a_k of the term", "[y]"))
    omega: FiniteFloat | None = Field(None, **_d(
        "angular frequency ω_k (give omega or omega_pi)", "rad/s"))
    omega_pi: FiniteFloat | None = Field(None, **_d(
        "angular frequency as a multiple of π: ω_k = omega_pi·π (give omega or omega_pi)",
        "π rad/s"))
    phase: FiniteFloat = Field(0.0, **_d("phase φ_k", "rad"))
    fn: Literal["sin", "cos"] = Field("sin", **_d("the function of the term, sin or cos"))

    @model_validator(mode="after")
    def _one_omega(self) -> SineTerm:
        if (self.omega is None) == (self.omega_pi is None):
            raise ValueError("give exactly one of omega (rad/s) or omega_pi (multiples of π)")
        return self

    @property
    def w(self) -> float:
        """Angular frequency in rad/s."""
        return self.omega if self.omega is not None else self.omega_pi * math.pi

    @property
    def phi(self) -> float:
        """Phase of the equivalent sine."""
        return self.phase + (math.pi / 2 if self.fn == "cos" else 0.0)


class SinusoidsRef(_Strict):
    type: Literal["sinusoids"] = Field(**_d(
        "a sum of sinusoids y_d = offset + Σ_k a_k fn(ω_k t + φ_k) (P1's and P2's references)",
        "", "P1 §2.1, P2 §3.6"))
    offset: FiniteFloat = Field(0.0, **_d("constant offset of y_d", "[y]"))
    terms: Annotated[list[SineTerm], Field(min_length=1)] = Field(**_d(
        "the sinusoidal terms (at least one)"))


class StepRef(_Strict):
    type: Literal["step"] = Field(**_d("a step: y_d = y0 for t < t0, amplitude from t0 on"))
    amplitude: FiniteFloat = Field(1.0, **_d("value of y_d from t0 on", "[y]"))
    t0: NonNegFloat = Field(0.0, **_d("time of the step", "s"))
    y0: FiniteFloat = Field(0.0, **_d("value of y_d before t0", "[y]"))


class PiecewiseLinearRef(_Strict):
    type: Literal["piecewise_linear"] = Field(**_d(
        "linear interpolation through breakpoints, constant outside them"))
    times: Annotated[list[FiniteFloat], Field(min_length=2)] = Field(**_d(
        "breakpoint times, strictly increasing (at least two)", "s"))
    values: Annotated[list[FiniteFloat], Field(min_length=2)] = Field(**_d(
        "y_d at each breakpoint (one per time)", "[y]"))

    @model_validator(mode="after")
    def _check(self) -> PiecewiseLinearRef:
        if len(self.times) != len(self.values):
            raise ValueError("times and values must have the same length")
        if any(b <= a for a, b in zip(self.times, self.times[1:], strict=False)):
            raise ValueError("times must be strictly increasing")
        return self


class ExprRef(_Strict):
    """A reference written as an expression of ``t``; ``ẏ_d``, ``ÿ_d`` derived symbolically."""

    type: Literal["expr"] = Field(**_d(
        "y_d written as an expression of t; ẏ_d and ÿ_d are derived symbolically"))
    y_d: str = Field(description="expression of t and the params, e.g. '0.5*(sin(t) + "
                     "sin(0.5*t))'")
    params: dict[str, FiniteFloat] = Field(default_factory=dict, **_d(
        "named constants the expression may use"))

    @model_validator(mode="after")
    def _check(self) -> ExprRef:
        from dynsurf.plants.expr import check_name

        for name in self.params:
            check_name(name, "reference.params")
        self.parsed()
        return self

    def parsed(self) -> Any:
        """The validated expression tree (:func:`dynsurf.plants.expr.parse`)."""
        return _parse(self.y_d, tuple(self.params), "reference.y_d")


class TrapezoidRef(_Strict):
    """P1's trapezoidal wave (eq. 71)."""

    type: Literal["chen2016_trapezoid"] = Field(**_d(
        "P1's trapezoidal wave of the flexible-joint example", "", "P1 eq. 71"))


ReferenceSpec = Annotated[
    SinusoidsRef | StepRef | PiecewiseLinearRef | TrapezoidRef | ExprRef,
    Field(discriminator="type"),
]


# ----------------------------------------------------------------------------- actuators
# One block of the actuator chain between the controller's u and the plant's input
# (blocks/actuator_chain.py).  Every parameter is a scalar (all channels) or a list with one
# value per plant input (MIMO).
ChanFloat = FiniteFloat | list[FiniteFloat]
ChanPos = PosFloat | list[PosFloat]


class _ActBlock(_Strict):
    def block_params(self, j: int) -> dict[str, Any]:
        """Parameters of channel ``j`` (0-based) for :func:`~dynsurf.blocks.actuator_chain
        .chain_layout`."""
        out: dict[str, Any] = {}
        for name, val in self.model_dump(exclude={"type"}, exclude_none=True).items():
            out[name] = val[j] if isinstance(val, list) else val
        return out

    def list_lengths(self) -> dict[str, int]:
        """The fields given as lists, with their lengths."""
        return {name: len(val) for name, val in self.model_dump(exclude={"type"}).items()
                if isinstance(val, list)}


class SaturationAct(_ActBlock):
    """Hard saturation (P1 eq. 2) or its tanh model (eq. 13), symmetric or asymmetric."""

    type: Literal["saturation", "smooth_saturation"] = Field(**_d(
        "'saturation': the hard limit sat(u) the plant receives in P1 (eq. 2); "
        "'smooth_saturation': its tanh model g(u) = v_max·tanh(u/v_max) (eq. 13, P1's analysis "
        "only)", "", "P1 eqs. 2, 13"))
    v_max: ChanFloat = Field(**_d(
        "upper limit v_max (> 0): a scalar, or one per plant input", "[u]", "P1 eq. 2"))
    v_min: ChanFloat | None = Field(None, **_d(
        "lower limit (asymmetric saturation); default −v_max", "[u]", "P1 eq. 2"))


class NoAct(_ActBlock):
    type: Literal["none"] = Field(**_d("no actuator: the plant receives the controller's u"))


class BacklashAct(_ActBlock):
    """Backlash-like hysteresis (P2 eqs. 2–3), one per subsystem (lists) or shared (scalars)."""

    type: Literal["backlash_hysteresis"] = Field(**_d(
        "backlash-like hysteresis du/dt = ξ|dv/dt|(c v − u) + B dv/dt between the controller's "
        "v_j and the plant's u_j", "", "P2 eqs. 2–3"))
    c: ChanPos = Field(**_d(
        "slope c_j of the hysteresis (c_j > B_j, c_j > 0)", "[u]/[v]", "P2 eq. 2"))
    xi: ChanPos = Field(**_d("rate ξ_j at which u_j approaches c_j v_j", "1/[v]", "P2 eq. 2"))
    B: ChanFloat = Field(**_d("coefficient B_j of dv/dt (B_j < c_j)", "[u]/[v]", "P2 eq. 2"))
    mode: Literal["closed_form", "ode"] = Field("closed_form", **_d(
        "'closed_form': the explicit solution (eq. 3), exact for an input moving monotonically "
        "over a step; 'ode': one RK4 step of eq. 2 with dv/dt by backward difference", "",
        "P2 eqs. 2–3, spec §3.2"))
    u0: ChanFloat = Field(0.0, **_d(
        "initial output u_j(0) (not given by P2: 0)", "[u]", "P2 eq. 3 (u_j0)"))
    v0: ChanFloat = Field(0.0, **_d(
        "initial input v_j(0) (not given by P2: 0)", "[v]", "P2 eq. 3 (v_j0)"))
    ode_limit: PosFloat = Field(2.785, **_d(
        "mode = 'ode' refuses a step where ξ|v − v_k| reaches this value (RK4's real-axis "
        "stability limit, 2.785)", "—"))


class DeadZoneAct(_ActBlock):
    """Dead zone: ``m_r(u − b_r)`` above ``b_r``, ``m_l(u − b_l)`` below ``b_l``, else 0."""

    type: Literal["dead_zone"] = Field(**_d(
        "dead zone: m_r(u − b_r) above b_r, m_l(u − b_l) below b_l, 0 between; give m, b "
        "(symmetric) or all of m_l, b_l, m_r, b_r"))
    m: ChanPos | None = Field(None, **_d("slope of both sides (symmetric form, with b)", "—"))
    b: ChanFloat | None = Field(None, **_d(
        "half-width of the symmetric dead zone (b_r = b, b_l = −b; ≥ 0)", "[u]"))
    m_l: ChanPos | None = Field(None, **_d("slope left of b_l", "—"))
    b_l: ChanFloat | None = Field(None, **_d("left breakpoint (b_l ≤ b_r)", "[u]"))
    m_r: ChanPos | None = Field(None, **_d("slope right of b_r", "—"))
    b_r: ChanFloat | None = Field(None, **_d("right breakpoint", "[u]"))


class RateLimitAct(_ActBlock):
    """Rate limit ``|u̇| ≤ rate`` (exact over each step for a held input)."""

    type: Literal["rate_limit"] = Field(**_d(
        "rate limit |du/dt| ≤ rate, exact over each step for a held input"))
    rate: ChanPos = Field(**_d("largest rate of change of the output", "[u]/s"))
    y0: ChanFloat = Field(0.0, **_d("initial output", "[u]"))


class LagAct(_ActBlock):
    """First-order lag ``T ẏ + y = u`` (exact over each step for a held input)."""

    type: Literal["lag"] = Field(**_d(
        "first-order lag T ẏ + y = u, exact over each step for a held input"))
    T: ChanPos = Field(**_d("time constant T", "s"))
    y0: ChanFloat = Field(0.0, **_d("initial output", "[u]"))


ActuatorSpec = Annotated[SaturationAct | NoAct | BacklashAct | DeadZoneAct | RateLimitAct
                         | LagAct, Field(discriminator="type")]


# ----------------------------------------------------------------------------- plants
#: A unit as people write it on an axis ("m", "m/s", "N·m", "rad"): printable, at most 24
#: characters.
UnitStr = Annotated[str, Field(min_length=1, max_length=24, pattern=r"^[^\x00-\x1f\x7f]+$")]

_UNITS_DOC = ("units of the plant's quantities for figure axes and the signal reference "
              "(docs/reference/signals.md), keyed by state or input name, and 't' for time; "
              "default: none (axes without units)")


def _check_units(units: dict[str, str], allowed: list[str], where: str) -> None:
    """Refuse a ``units`` key that names no quantity of the plant (one-line error)."""
    for key in units:
        if key not in allowed:
            raise ValueError(f"{where}.units: {key!r} is not a quantity of the plant "
                             f"(allowed: {', '.join(allowed)})")


@functools.lru_cache(maxsize=4096)
def _parse(source: str, names: tuple[str, ...], field: str) -> Any:
    from dynsurf.plants.expr import parse

    return parse(source, names, field)


class StrictFeedbackParts(_Strict):
    """The parts of P2's strict-feedback form (eq. 1), one expression per state.

    ``ẋ_{j,i} = f_{j,i} + d_{j,i} + g_{j,i}·x_{j,i+1}`` (``i < n_j``) and
    ``ẋ_{j,n_j} = f_{j,n_j} + d_{j,n_j} + g_{j,n_j}·u_j``: ``f`` may depend on every state and
    on the inputs of earlier subsystems, ``g`` and ``d`` on ``t``, the states and the
    parameters only (P2's controller evaluates them, spec §3.5).
    """

    f: list[str] = Field(**_d(
        "f_{j,i}: one expression per state, of t, the states, the inputs of earlier subsystems "
        "and the params", "", "P2 eq. 1"))
    g: list[str] = Field(**_d(
        "g_{j,i}: the gain of the next state (or of u_j in a subsystem's last state), one "
        "expression per state, of t, the states and the params; the controller evaluates them",
        "", "P2 eq. 1"))
    d: list[str] | None = Field(None, **_d(
        "disturbances d_{j,i}, one expression per state, of t, the states and the params; "
        "default: zero", "", "P2 eq. 1"))

    def d_or_zero(self, n: int) -> list[str]:
        """``d``, or ``"0"`` for every state."""
        return list(self.d) if self.d is not None else ["0"] * n


@dataclass(frozen=True)
class ParsedPlant:
    """The validated expression trees of an :class:`ExprPlant` (see :mod:`dynsurf.plants.expr`)."""

    f: tuple[Any, ...] | None
    outputs: tuple[Any, ...]
    z: tuple[Any, ...] | None
    sf_f: tuple[Any, ...]
    sf_g: tuple[Any, ...]
    sf_d: tuple[Any, ...]
    drive: tuple[str, ...]


class ExprPlant(_Strict):
    """A plant written as equations (the one plant language of dynsurf, docs/plants.md).

    ``f`` gives ``ẋ = f(t, x, inputs)`` one expression per state; or ``strict_feedback`` gives
    P2's parts ``f``, ``g``, ``d``.  Expressions use the declared names, ``t``, ``pi``,
    ``+ - * / **`` and the functions of :data:`dynsurf.plants.expr.FUNCTIONS`; they are
    parsed through a whitelist and never executed.  ``outputs`` are ``y`` (MIMO: ``y_j``,
    the first state of subsystem ``j``); ``z`` optionally gives P1's canonical coordinates
    (otherwise derived, and checked when given).
    """

    type: Literal["expr"] = Field(**_d("a plant written as equations (docs/plants.md)"))
    states: Annotated[list[str], Field(min_length=1, max_length=64)] = Field(**_d(
        "state names, in order (1–64)", "", "P1 eq. 1, P2 eq. 1"))
    inputs: Annotated[list[str], Field(min_length=1, max_length=9)] = Field(**_d(
        "input names, one per control channel (1–9; more than one: a MIMO plant)"))
    outputs: Annotated[list[str], Field(min_length=1, max_length=9)] = Field(**_d(
        "one output expression per input: y (MIMO: y_j, the first state of subsystem j)", "",
        "P1 eq. 1 (y = x_1), P2 eq. 1 (y_j = x_{j,1})"))
    params: dict[str, FiniteFloat] = Field(default_factory=dict, **_d(
        "named constants the expressions use (the physical parameters)"))
    f: list[str] | None = Field(None, **_d(
        "the dynamics ẋ = f(t, x, inputs), one expression per state (or give strict_feedback)",
        "", "P1 eq. 1"))
    strict_feedback: StrictFeedbackParts | None = Field(None, **_d(
        "P2's strict-feedback parts f, g, d instead of f (needed by controller.type = "
        "'liu2016')", "", "P2 eq. 1"))
    z: list[str] | None = Field(None, **_d(
        "P1's canonical coordinates z_1 = y, z_{i+1} = ż_i as expressions of the states "
        "(derived when not given; checked when given)", "", "P1 eqs. 7–12"))
    x0: list[FiniteFloat] = Field(**_d("initial state x(0), one value per state", "[x]"))
    description: str = Field("", **_d("free text shown in listings and reports"))
    units: dict[str, UnitStr] = Field(default_factory=dict, **_d(_UNITS_DOC))

    @model_validator(mode="after")
    def _check(self) -> ExprPlant:
        from dynsurf.plants.expr import check_name

        seen: dict[str, str] = {}
        for group in ("states", "inputs", "params"):
            for name in getattr(self, group):
                check_name(name, f"plant.{group}")
                if name in seen:
                    raise ValueError(f"plant.{group}: name {name!r} is already declared in "
                                     f"plant.{seen[name]}")
                seen[name] = group
        _check_units(self.units, ["t", *self.states, *self.inputs], "plant")
        nx = len(self.states)
        if len(self.x0) != nx:
            raise ValueError(f"plant.x0 needs one value per state ({nx}, got {len(self.x0)})")
        if (self.f is None) == (self.strict_feedback is None):
            raise ValueError("plant: give exactly one of f (the full dynamics) or "
                             "strict_feedback (P2's f, g, d)")
        if len(self.outputs) != len(self.inputs):
            raise ValueError(f"plant.outputs needs one output per input ({len(self.inputs)}, "
                             f"got {len(self.outputs)})")
        lists = {"f": self.f, "z": self.z}
        if self.strict_feedback is not None:
            sf = self.strict_feedback
            lists.update({"strict_feedback.f": sf.f, "strict_feedback.g": sf.g,
                          "strict_feedback.d": sf.d})
        for name, val in lists.items():
            if val is not None and name != "z" and len(val) != nx:
                raise ValueError(f"plant.{name} needs one expression per state ({nx}: "
                                 f"{', '.join(self.states)}; got {len(val)})")
        if self.z is not None and len(self.z) != nx:
            raise ValueError(f"plant.z needs one coordinate per state ({nx}, got "
                             f"{len(self.z)})")
        if self.strict_feedback is not None:
            self.orders  # noqa: B018 - raises on outputs that are not subsystem heads
        self.parsed()
        return self

    def parsed(self) -> ParsedPlant:
        """Every expression parsed (memoised per expression; raises one-line errors)."""
        dyn = tuple(self.states) + tuple(self.inputs) + tuple(self.params)
        static = tuple(self.states) + tuple(self.params)

        def many(exprs: list[str] | None, names: tuple[str, ...], field: str) -> tuple[Any, ...]:
            return tuple(_parse(e, names, f"{field}[{i}]") for i, e in enumerate(exprs or []))

        f = many(self.f, dyn, "plant.f") if self.f is not None else None
        outputs = many(self.outputs, static, "plant.outputs")
        z = many(self.z, static, "plant.z") if self.z is not None else None
        sf = self.strict_feedback
        nx = len(self.states)
        if sf is None:
            return ParsedPlant(f, outputs, z, (), (), (), ())
        drive: list[str] = []
        heads = self.subsystem_heads()
        for j, head in enumerate(heads):
            end = heads[j + 1] if j + 1 < len(heads) else nx
            drive += [self.states[k + 1] for k in range(head, end - 1)] + [self.inputs[j]]
        return ParsedPlant(f, outputs, z, many(sf.f, dyn, "plant.strict_feedback.f"),
                           many(sf.g, static, "plant.strict_feedback.g"),
                           many(sf.d_or_zero(nx), static, "plant.strict_feedback.d"),
                           tuple(drive))

    def subsystem_heads(self) -> list[int]:
        """State index of each output ``y_j = x_{j,1}`` (strict-feedback and MIMO plants)."""
        heads = []
        for j, y in enumerate(self.outputs):
            if y not in self.states:
                raise ValueError(f"plant.outputs[{j}]: {y!r} must be a state name for a "
                                 f"strict-feedback or MIMO plant (y_j = x_j1; states: "
                                 f"{', '.join(self.states)})")
            heads.append(self.states.index(y))
        if heads[0] != 0 or any(b <= a for a, b in zip(heads, heads[1:], strict=False)):
            raise ValueError("plant.outputs: list each subsystem's first state in state order, "
                             "the first being the first state (subsystem j's states follow "
                             f"y_j; got {self.outputs} for states {self.states})")
        return heads

    @property
    def orders(self) -> list[int]:
        """Order ``n_j`` of every subsystem (from the positions of the outputs)."""
        heads = self.subsystem_heads()
        ends = heads[1:] + [len(self.states)]
        return [b - a for a, b in zip(heads, ends, strict=True)]

    @property
    def order(self) -> int:
        """Number of states (P1's order n: relative degree = number of states, spec §1.2)."""
        return len(self.states)

    @property
    def mimo(self) -> bool:
        """Whether the plant has several inputs."""
        return len(self.inputs) > 1

    def signal_index(self, name: str) -> int:
        """Index of a state (``0..nx−1``) or an input (``nx + j``) by name, or ``-1``."""
        if name in self.states:
            return self.states.index(name)
        if name in self.inputs:
            return len(self.states) + self.inputs.index(name)
        return -1


class PythonPlantSpec(_Strict):
    """A plant supplied at run time as Python callables (``simulate(sc, plant=PythonPlant)``)."""

    type: Literal["python"] = Field(**_d(
        "a plant supplied at run time as Python callables (simulate(sc, "
        "plant=PythonPlant(...)))"))
    order: Annotated[int, Field(ge=2, le=9)] = Field(**_d(
        "number of states n (P1's relative degree)", "", "P1 eq. 1"))
    description: str = Field("", **_d("free text shown in listings and reports"))
    units: dict[str, UnitStr] = Field(default_factory=dict, **_d(
        "units for figure axes: 't' (time), 'y' (output), 'u' (plant input)"))

    @model_validator(mode="after")
    def _units_known(self) -> PythonPlantSpec:
        _check_units(self.units, ["t", "y", "u"], "plant")
        return self

    @property
    def mimo(self) -> bool:
        return False


PlantSpec = Annotated[ExprPlant | PythonPlantSpec, Field(discriminator="type")]


# ----------------------------------------------------------------------------- controllers
class Chen2016Controller(_Strict):
    """P1's adaptive neural DSC with integral sliding surface (spec §1.4, §1.6)."""

    type: Literal["chen2016"] = Field(**_d(
        "P1's adaptive neural DSC with an integral sliding surface", "",
        "P1 eqs. 21–46, spec §1.4"))
    scheme: Literal["S1", "S2", "S3"] = Field("S1", **_d(
        "'S1': the proposed scheme (NN term and robust term); 'S2': S1 with the NN off; 'S3': "
        "P1's chain without the integral term (λ = 0), the comparison DSC", "",
        "P1 §Simulations, spec §1.6"))
    k: Annotated[list[PosFloat], Field(min_length=2, max_length=9)] = Field(**_d(
        "gains k_1..k_n > 0, one per step (n = plant order): z̄_2 = −k_1 s_1 + …, z̄_{i+1} = "
        "−k_i s_i − s_{i−1} + β̇_i, u = −k_n s_n − …", "1/s", "P1 eqs. 22, 29, 36, 45"))
    lambda_: NonNegFloat = Field(alias="lambda", **_d(
        "weight λ of the integral sliding surface s_1 = e_1 + λ∫e_1 dt (also in z̄_2 = −k_1 s_1 "
        "+ ẏ_d − λ e_1); S3 uses λ = 0", "1/s", "P1 eqs. 21–22"))
    tau: Annotated[list[PosFloat], Field(min_length=1, max_length=8)] = Field(**_d(
        "DSC filter time constants τ_2..τ_n (n − 1 values): τ_{i+1} β̇_{i+1} + β_{i+1} = "
        "z̄_{i+1}", "s", "P1 eqs. 23, 30, 37"))
    delta: PosFloat = Field(**_d(
        "boundary-layer width δ of tanh(s_n/δ) in the robust term and the bound-estimate law",
        "[s_n]", "P1 eqs. 45–46"))
    sigma: NonNegFloat = Field(**_d(
        "σ-modification (leakage) of the weight law dŴ/dt = Γ[φ(X) s_n − σŴ]", "—", "P1 eq. 46"))
    Gamma: PosFloat = Field(**_d("adaptation gain Γ of the weight law (Γ·I)", "—", "P1 eq. 46"))
    varpi: NonNegFloat = Field(**_d(
        "adaptation gain ϖ_εN of the bound estimate dε̂_N/dt = ϖ_εN s_n tanh(s_n/δ)", "—",
        "P1 eq. 46"))
    eps_hat0: FiniteFloat = Field(0.01, **_d(
        "initial bound estimate ε̂_N(0)", "[u]", "P1 eq. 46 (ε̂_N(0) = 0.01)"))
    W0: FiniteFloat | list[FiniteFloat] = Field(0.0, **_d(
        "initial weights Ŵ(0): one value for all, or one per NN input (P1 does not say: 0)", "—",
        "P1 eq. 46"))
    r: Annotated[list[FiniteFloat], Field(min_length=4, max_length=4)] = Field(**_d(
        "parameters (r1, r2, r3, r4) of the sigmoid basis φ(X_k) = r1/(r2 + exp(−X_k/r3)) + r4;"
        " r3 ≠ 0", "—", "P1 eq. 20"))
    nn_inputs: list[str] | None = Field(None, **_d(
        "signals fed to the NN: z1..z9, s1..s9, e, y_d, yd_dot, yd_ddot, beta_dot_n, int_e; "
        "default the design equations' z̄_n = [z_1..z_n]", "", "P1 eq. 19, spec §1.9"))
    robust_term: bool = Field(True, **_d(
        "include the robust term ε̂_N tanh(s_n/δ) and its law (false: the S2 variant 'S2-nr')",
        "", "P1 eqs. 45–46"))

    @field_validator("r")
    @classmethod
    def _r3(cls, v: list[float]) -> list[float]:
        if v[2] == 0:
            raise ValueError("r[2] (r3, the sigmoid scale) must be non-zero")
        return v

    @field_validator("nn_inputs")
    @classmethod
    def _inputs(cls, v: list[str] | None) -> list[str] | None:
        from dynsurf.blocks.controller_chen2016 import SIGNAL_CODES

        if v is None:
            return v
        if not v:
            raise ValueError("nn_inputs must name at least one signal")
        bad = [s for s in v if s not in SIGNAL_CODES]
        if bad:
            raise ValueError(f"unknown nn_inputs {bad}; allowed: z1..z9, s1..s9, e, y_d, "
                             "yd_dot, yd_ddot, beta_dot_n, int_e")
        return v

    @property
    def order(self) -> int:
        return len(self.k)


class Liu2016PPC(_Strict):
    """Prescribed performance of one subsystem (P2 eqs. 4-6): ``ς_0, ς_∞, l, δ``."""

    rho0: PosFloat = Field(**_d(
        "initial width ς_0j of the performance function ς_j(t) = (ς_0j − ς_∞j)e^{−l_j t} + ς_∞j",
        "[y]", "P2 eq. 4"))
    rho_inf: PosFloat = Field(**_d("steady-state width ς_∞j (< ς_0j)", "[y]", "P2 eq. 4"))
    l: PosFloat = Field(**_d("decay rate l_j of the performance function", "1/s", "P2 eq. 4"))
    delta: FiniteFloat = Field(**_d(
        "asymmetry δ_j ∈ (0, 1): the bounds are −δ_j ς_j < e_j < ς_j (e_j(0) ≥ 0) or −ς_j < e_j"
        " < δ_j ς_j (e_j(0) < 0)", "—", "P2 eqs. 5–6"))

    @model_validator(mode="after")
    def _check(self) -> Liu2016PPC:
        from dynsurf.blocks.performance import validate_ppc

        validate_ppc(self.rho0, self.rho_inf, self.l, self.delta)
        return self


class Liu2016Network(_Strict):
    """A Gaussian RBF network ``ω̂_{j,i}ᵀθ_{j,i}`` of step ``i`` (spec §3.4, §3.6)."""

    step: Annotated[int, Field(ge=1, le=9)] = Field(**_d(
        "the step i of the subsystem whose unknown function this network approximates (1..n_j)",
        "", "P2 eqs. 16, 26, 38"))
    inputs: Annotated[list[str], Field(min_length=1)] = Field(**_d(
        "names of the plant states (and inputs of earlier subsystems) fed to the network", "",
        "P2 eq. 10"))
    layout: Literal["diagonal", "tensor"] = Field("diagonal", **_d(
        "centres ν_k: 'diagonal' puts n_nodes points on the diagonal of the box [lo, hi]; "
        "'tensor' a grid with per_dim points per input", "", "spec §3.7 item 12"))
    n_nodes: Annotated[int, Field(ge=1)] | None = Field(None, **_d(
        "number of centres of a 'diagonal' layout"))
    per_dim: Annotated[int, Field(ge=1)] | list[Annotated[int, Field(ge=1)]] | None = Field(
        None, **_d(
        "points per input of a 'tensor' layout (a scalar or one per input)"))
    lo: FiniteFloat | list[FiniteFloat] = Field(**_d(
        "lower corner of the box of centres (a scalar or one per input)", "[x]"))
    hi: FiniteFloat | list[FiniteFloat] = Field(**_d(
        "upper corner of the box of centres (a scalar or one per input)", "[x]"))
    width: PosFloat = Field(**_d(
        "width π_j of the Gaussian basis θ_k(x) = exp(−‖x − ν_k‖²/π_j²)", "[x]",
        "P2 eq. 10, spec §3.4"))
    two_sigma_sq: bool = Field(False, **_d(
        "use 2π_j² in the basis denominator (another common form)", "", "spec §3.4"))
    W0: FiniteFloat | list[FiniteFloat] = Field(0.0, **_d(
        "initial weights ω̂(0): one value for all, or one per node (P2: 0.2)", "—",
        "P2 eqs. 24, 34, 44"))

    def centres(self) -> Any:
        """Centres, shape ``(n_nodes, len(inputs))`` (:func:`dynsurf.blocks.rbf.make_centres`)."""
        from dynsurf.blocks.rbf import make_centres

        dim = len(self.inputs)
        lo = self.lo if isinstance(self.lo, list) else [self.lo] * dim
        hi = self.hi if isinstance(self.hi, list) else [self.hi] * dim
        return make_centres(self.layout, lo, hi, self.n_nodes, self.per_dim)

    @model_validator(mode="after")
    def _check(self) -> Liu2016Network:
        dim = len(self.inputs)
        for name in ("lo", "hi"):
            val = getattr(self, name)
            if isinstance(val, list) and len(val) != dim:
                raise ValueError(f"{name} needs one value per input ({dim}, got {len(val)})")
        nodes = self.centres().shape[0]
        if isinstance(self.W0, list) and len(self.W0) != nodes:
            raise ValueError(f"W0 needs one value per node ({nodes}, got {len(self.W0)})")
        return self


class Liu2016Subsystem(_Strict):
    """Controller parameters of subsystem ``j`` (P2 eqs. 15-45; spec §3.5, §3.6)."""

    k: Annotated[list[PosFloat], Field(min_length=2, max_length=9)] = Field(**_d(
        "gains k_{j,1}..k_{j,n} > 0, one per step (n_j = the subsystem's order)", "1/s",
        "P2 eqs. 16, 26, 39"))
    alpha: Annotated[list[PosFloat], Field(min_length=1, max_length=8)] = Field(**_d(
        "DSC filter time constants α_{j,2}..α_{j,n} (n_j − 1 values): α ẋ^c + x^c = x^d", "s",
        "P2 eqs. 17, 27"))
    gamma: PosFloat | list[PosFloat] = Field(**_d(
        "weight adaptation gains γ_{j,i} (a scalar or one per step)", "—", "P2 eqs. 24, 34, 44"))
    tau: PosFloat | list[PosFloat] = Field(**_d(
        "weights τ_{j,i} of the prediction error in the weight laws and the control (a scalar "
        "or one per step)", "—", "P2 eqs. 24, 34, 38, 44, 45"))
    beta: NonNegFloat | list[NonNegFloat] = Field(**_d(
        "prediction-error feedback gains β_{j,i} of the serial–parallel models (a scalar or one"
        " per step)", "1/s", "P2 eqs. 22, 32, 42"))
    leakage: NonNegFloat | list[NonNegFloat] = Field(**_d(
        "weight leakage δ_{j,i} (P2's second δ; its value is not given by P2)", "—",
        "P2 eqs. 24, 34, 44, spec §3.7 item 8"))
    mu: PosFloat = Field(**_d(
        "adaptation gain μ_j of the hysteresis-bound estimate ρ̂_j", "—", "P2 eq. 45"))
    rho_hat0: FiniteFloat = Field(0.0, **_d("initial estimate ρ̂_j(0)", "[v]", "P2 eq. 45"))
    c_bar: PosFloat | None = Field(None, **_d(
        "upper bound c̄_j of the hysteresis slope c_j the controller assumes; default the "
        "actuator's c", "[u]/[v]", "P2 eq. 45, spec §3.7 item 14"))
    eta0: FiniteFloat = Field(0.0, **_d(
        "initial prediction error η_{j,n}(0) = x_n(0) − x̂_n(0) (P2: 0)", "[x]", "P2 eqs. 41–42"))
    ppc: Liu2016PPC = Field(**_d(
        "prescribed performance of this subsystem's tracking error", "", "P2 eqs. 4–9"))
    networks: list[Liu2016Network] = Field(default_factory=list, **_d(
        "RBF networks, at most one per step (the study: steps 2..n_j)", "", "P2 eqs. 16, 26, 38"))

    @model_validator(mode="after")
    def _check(self) -> Liu2016Subsystem:
        n = self.order
        if len(self.alpha) != n - 1:
            raise ValueError(f"alpha must hold α_2..α_n: {n - 1} values for order {n} = len(k) "
                             f"(got {len(self.alpha)})")
        for name in ("gamma", "tau", "beta", "leakage"):
            val = getattr(self, name)
            if isinstance(val, list) and len(val) != n:
                raise ValueError(f"{name} needs one value per step ({n}) or a scalar (got "
                                 f"{len(val)})")
        steps = [net.step for net in self.networks]
        for s_ in steps:
            if s_ > n:
                raise ValueError(f"networks: step {s_} does not exist for order {n}")
        if len(set(steps)) != len(steps):
            raise ValueError(f"networks: at most one network per step (got steps {steps})")
        return self

    @property
    def order(self) -> int:
        return len(self.k)

    def per_step(self, name: str) -> list[float]:
        """``gamma``, ``tau``, ``beta`` or ``leakage`` as one value per step."""
        val = getattr(self, name)
        return list(val) if isinstance(val, list) else [float(val)] * self.order


class Liu2016Controller(_Strict):
    """P2's prescribed-performance adaptive DSC with prediction errors (spec §3.5-§3.9)."""

    type: Literal["liu2016"] = Field(**_d(
        "P2's prescribed-performance adaptive DSC with prediction errors, per subsystem", "",
        "P2 eqs. 15–45, spec §3.5"))
    variant: Literal["printed", "corrected"] = Field("printed", **_d(
        "'printed': the final step as printed (eqs. 38–42, with spec §3.7's resolutions); "
        "'corrected': a conventional DSC final step (spec §3.9, our correction, not the "
        "authors')", "", "P2 eqs. 38–42, spec §3.9"))
    ppc: bool = Field(True, **_d(
        "prescribed performance on (the error transformation of eqs. 4–13); false: the "
        "comparison controller without PPC", "", "P2 eqs. 4–13"))
    law: Literal["regularised", "literal"] = Field("regularised", **_d(
        "'regularised': σ²η/(τ(η² + ε_η)) in place of eq. 38's σ²/(τη); 'literal': as printed "
        "(the run stops when |η_n| ≤ eta_tol)", "", "P2 eq. 38, spec §3.7 item 1"))
    eps_eta: PosFloat = Field(1e-4, **_d(
        "regularisation ε_η of the 'regularised' law", "[x]²", "spec §3.7 item 1"))
    eta_tol: NonNegFloat = Field(1e-12, **_d(
        "law = 'literal': |η_n| at or below this stops the run (status singular)", "[x]",
        "P2 eq. 38"))
    sign_eq19: Literal["proof", "printed"] = Field("proof", **_d(
        "sign of the 2r_j²σ_{j,1} term of ȧ_{j,1}: 'proof' (+, as eq. 47 needs) or 'printed' "
        "(−)", "", "P2 eqs. 19, 47, spec §3.7 item 2"))
    sign_eq39: Literal["proof", "printed"] = Field("proof", **_d(
        "sign of the k_{j,n}σ_{j,n} term of ȧ_{j,n}: 'proof' (+, as eq. 48 needs) or 'printed' "
        "(−)", "", "P2 eqs. 39, 48, spec §3.7 item 3"))
    step1_nn: bool = Field(False, **_d(
        "use a step-1 network ω̂_{j,1}ᵀθ_{j,1} (eqs. 16, 22, 24; the study has none); without "
        "one the step-1 compensating signal a_{j,1} feeds nothing and is held at 0", "",
        "P2 eqs. 16, 22, 24"))
    xhat1_init: Literal["z", "x"] = Field("z", **_d(
        "x̂_{j,1}(0): 'z' = z_{j,1}(0), so that η_{j,1}(0) = 0; 'x' = x_{j,1}(0), as printed", "",
        "P2 eq. 22, spec §3.7 item 4"))
    subsystems: Annotated[list[Liu2016Subsystem], Field(min_length=1, max_length=9)] = Field(**_d(
        "the parameters of each subsystem j = 1..m, in the plant's order"))

    @property
    def scheme(self) -> str:
        """Variant label: ``liu2016``, ``liu2016-corrected``, each with ``-noppc`` if PPC off."""
        name = "liu2016" if self.variant == "printed" else "liu2016-corrected"
        return name if self.ppc else f"{name}-noppc"


ControllerSpec = Annotated[Chen2016Controller | Liu2016Controller, Field(discriminator="type")]


# ----------------------------------------------------------------------------- meta, study
class Meta(_Strict):
    name: str = Field(**_d("scenario name (used in output file names)"))
    study: str = Field("user", **_d("the study it belongs to (chen2016, liu2016, or user)"))
    case: str = Field("", **_d("the case within the study"))
    description: str = Field("", **_d("free text shown by `dynsurf list` and in reports"))
    source: str = Field("", **_d("where the values come from (paper, section, table)"))


def _class_check(plant: ExprPlant, family: str) -> None:
    """Run the family's symbolic class check (memoised; raises a one-line ValueError).

    For P1 the input gain is also evaluated with the parameter values (it must be > 0).
    """
    from dynsurf.plants.analysis import analyse, check_input_gain

    analyse(plant, family)
    if family == "chen2016":
        check_input_gain(plant)


def _one_or_chain(v: Any) -> str:
    """Discriminator of ``actuator``: a table is one block, an array of tables a chain."""
    return "chain" if isinstance(v, list) else "block"


class Scenario(_Strict):
    """A complete, validated closed-loop scenario."""

    scenario: Meta = Field(**_d("name and description of the scenario"))
    simulation: Simulation = Field(**_d("solver, horizon and timing"))
    plant: PlantSpec = Field(**_d(
        "the plant: equations (type = 'expr') or Python callables (type = 'python')"))
    actuator: Annotated[
        Annotated[ActuatorSpec, Tag("block")]
        | Annotated[list[ActuatorSpec], Field(max_length=8), Tag("chain")],
        Discriminator(_one_or_chain),
    ] = Field(description="one block, or the ordered chain from the controller's u to the plant")
    reference: ReferenceSpec | None = Field(None, **_d(
        "the reference y_d(t) of a SISO scenario (or a MIMO scenario with one subsystem)"))
    references: list[ReferenceSpec] | None = Field(None, **_d(
        "one reference per MIMO subsystem (controller.type = 'liu2016')", "", "P2 §3.6"))
    controller: ControllerSpec = Field(**_d("the controller family and its parameters"))
    study: dict[str, Any] = Field(default_factory=dict, **_d(
        "study-specific settings (read by dynsurf.studies, free form)"))
    paper: dict[str, Any] = Field(default_factory=dict, **_d(
        "the paper's reported values for this case (free form, for the comparison tables)"))
    provenance: dict[str, dict[str, str]] = Field(default_factory=dict, **_d(
        "tag and note of every value given as {value, tag, note} (filled by the loader; "
        "reserved in files)"))

    @model_validator(mode="after")
    def _consistent(self) -> Scenario:
        if isinstance(self.controller, Liu2016Controller):
            return self._consistent_liu2016()
        return self._consistent_chen2016()

    def _consistent_chen2016(self) -> Scenario:
        c = self.controller
        if self.plant.mimo:
            raise ValueError(f"plant.inputs: {len(self.plant.inputs)} inputs make a MIMO plant; "
                             "controller.type 'chen2016' needs a SISO plant (one input)")
        if self.reference is None:
            raise ValueError("reference is required for controller.type 'chen2016'")
        if self.references is not None:
            raise ValueError("references (one per subsystem) is for MIMO scenarios; "
                             "use reference")
        n = self.plant.order
        if c.order != n:
            raise ValueError(f"controller.k has {c.order} gains but the plant has order {n}")
        if len(c.tau) != n - 1:
            raise ValueError(f"controller.tau must hold τ_2..τ_n: {n - 1} values for order {n} "
                             f"(got {len(c.tau)})")
        if c.nn_inputs is not None:
            for s in c.nn_inputs:
                if s[0] in "zs" and s[1:].isdigit() and int(s[1:]) > n:
                    raise ValueError(f"controller.nn_inputs: {s} does not exist for order {n}")
        if isinstance(c.W0, list) and len(c.W0) != len(self.nn_inputs()):
            raise ValueError(f"controller.W0 must have one entry per NN input "
                             f"({len(self.nn_inputs())}, got {len(c.W0)})")
        self._check_chain(1)
        if isinstance(self.plant, ExprPlant):
            _class_check(self.plant, "chen2016")
        return self

    def _consistent_liu2016(self) -> Scenario:
        c = self.controller
        plant = self.plant
        if not isinstance(plant, ExprPlant) or plant.strict_feedback is None:
            raise ValueError("controller.type 'liu2016' needs plant.type = 'expr' with "
                             "plant.strict_feedback (P2's f, g, d of eq. 1)")
        orders = plant.orders
        m = len(orders)
        nx = sum(orders)
        if len(c.subsystems) != m:
            raise ValueError(f"controller.subsystems has {len(c.subsystems)} entries but the "
                             f"plant has {m} subsystems")
        for j, (sub, n) in enumerate(zip(c.subsystems, orders, strict=True), start=1):
            if sub.order != n:
                raise ValueError(f"controller.subsystems[{j - 1}].k has {sub.order} gains but "
                                 f"plant subsystem {j} has order {n}")
            for net in sub.networks:
                for name in net.inputs:
                    code = plant.signal_index(name)
                    if code < 0:
                        raise ValueError(f"controller.subsystems[{j - 1}].networks (step "
                                         f"{net.step}).inputs: unknown signal {name!r} "
                                         f"(allowed: the plant's states {plant.states} and "
                                         f"inputs {plant.inputs})")
                    if code >= nx and code - nx + 1 >= j:
                        raise ValueError(f"controller.subsystems[{j - 1}].networks: input "
                                         f"{name} must be the input of an earlier subsystem "
                                         f"({', '.join(plant.inputs[: j - 1]) or 'none'}), "
                                         "as in P2 eq. 1")
            if c.step1_nn and not any(net.step == 1 for net in sub.networks):
                raise ValueError(f"controller.step1_nn = true needs a step-1 network in "
                                 f"controller.subsystems[{j - 1}].networks")
        _class_check(plant, "liu2016")
        if self.references is not None:
            if len(self.references) != m:
                raise ValueError(f"references needs one reference per subsystem ({m}, got "
                                 f"{len(self.references)})")
        elif not (self.reference is not None and m == 1):
            raise ValueError(f"references (a list of {m} references, one per subsystem) is "
                             "required for controller.type 'liu2016'")
        self._check_chain(m)
        for j, sub in enumerate(c.subsystems):
            if sub.c_bar is None and self.chain_c(j) is None:
                raise ValueError(f"controller.subsystems[{j}].c_bar is required: the actuator "
                                 "chain has no backlash_hysteresis block to default it from "
                                 "(c̄ is what the controller assumes, spec §3.7 item 14)")
        return self

    def actuator_list(self) -> list[Any]:
        """The actuator chain as a list of blocks (a single table is a chain of one)."""
        a = self.actuator
        return [b for b in (a if isinstance(a, list) else [a]) if b.type != "none"]

    def chain_blocks(self, j: int) -> list[Any]:
        """Channel ``j``'s chain as :class:`~dynsurf.blocks.actuator_chain.BlockSpec` list."""
        from dynsurf.blocks.actuator_chain import BlockSpec

        return [BlockSpec(b.type, b.block_params(j)) for b in self.actuator_list()]

    def chain_name(self, i: int) -> str:
        """Dotted path of block ``i`` of the chain (``actuator`` or ``actuator[i]``)."""
        return f"actuator[{i}]" if isinstance(self.actuator, list) else "actuator"

    def chain_c(self, j: int) -> float | None:
        """The slope ``c`` of channel ``j``'s first backlash block, if any (P2's c̄ default)."""
        for b in self.actuator_list():
            if isinstance(b, BacklashAct):
                return float(b.block_params(j)["c"])
        return None

    def _check_chain(self, channels: int) -> None:
        from dynsurf.blocks.actuator_chain import chain_layout

        for i, b in enumerate(self.actuator_list()):
            for name, n in b.list_lengths().items():
                if n != channels:
                    raise ValueError(f"{self.chain_name(i)}.{name} needs one value per plant "
                                     f"input ({channels}) or a scalar (got {n})")
        name = "actuator" if not isinstance(self.actuator, list) else "actuator"
        for j in range(channels):
            try:
                chain_layout(self.chain_blocks(j), 0, name)
            except ValueError as err:
                suffix = f" (channel {j + 1})" if channels > 1 else ""
                msg = str(err)
                if not isinstance(self.actuator, list):
                    msg = msg.replace("actuator[0]", "actuator")
                raise ValueError(msg + suffix) from None

    def subsystem_references(self) -> list[Any]:
        """The reference spec of every MIMO subsystem (``references``, or ``[reference]``)."""
        return list(self.references) if self.references is not None else [self.reference]

    def nn_inputs(self) -> list[str]:
        """The network inputs, defaulting to the paper's equations: ``z̄_n`` (spec §1.9)."""
        c = self.controller
        return c.nn_inputs if c.nn_inputs is not None else [
            f"z{i}" for i in range(1, self.plant.order + 1)]

    def _summary(self) -> list[tuple[str, str]]:
        """``(field, value)`` pairs of the short repr and of the notebook table."""
        from dynsurf.core.display import short_list

        c, p, sim = self.controller, self.plant, self.simulation
        scheme = getattr(c, "scheme", "")
        states = list(getattr(p, "states", []) or [])
        acts = [str(getattr(a, "type", "?")) for a in self.actuator_list()]
        refs = [str(getattr(r, "type", "?")) for r in self.subsystem_references() if r]
        over = [k for k, v in self.provenance.items() if v.get("tag") == "override"]
        rows = [("controller", f"{c.type} {scheme}".strip()),
                ("plant", f"{getattr(p, 'type', '?')}, {len(states)} states "
                          f"({short_list(states, 4)})" if states else str(getattr(p, "type", "?"))),
                ("actuator", " → ".join(acts)),
                ("reference", short_list(refs, 3)),
                ("simulation", f"t_final = {sim.t_final:g} s, dt = {sim.dt:g} s, {sim.solver}, "
                               f"timing {sim.timing}")]
        if over:
            rows.append(("overrides", short_list(over, 4)))
        return rows

    def __repr__(self) -> str:
        from dynsurf.core.display import one_line

        return one_line("Scenario", self.scenario.name,
                        [f"{k}: {v}" if k == "overrides" else v
                         for k, v in self._summary() if k != "simulation"]
                        + [f"{self.simulation.t_final:g} s"])

    def _repr_html_(self) -> str:
        from dynsurf.core.display import html_table

        rows = [("description", self.scenario.description)] if self.scenario.description else []
        return html_table(f"Scenario {self.scenario.name}", rows + self._summary())
