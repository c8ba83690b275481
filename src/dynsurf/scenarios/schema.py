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


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True, strict=True)


# ----------------------------------------------------------------------------- simulation
class Simulation(_Strict):
    """Solver and timing settings."""

    t_final: PosFloat = Field(description="horizon in s")
    dt: PosFloat = Field(1e-4, description="fixed step in s (RK4) / output step (adaptive)")
    solver: Literal["rk4", "adaptive", "dopri5"] = Field(
        "rk4", description="rk4: fixed step dt; dopri5: compiled Dormand-Prince 5(4) with "
        "error control (rtol, atol) on states and metrics, recorded every dt (continuous "
        "timing); adaptive: scipy solve_ivp (method), the oracle")
    method: Literal["RK45", "DOP853", "Radau", "LSODA", "BDF"] = "DOP853"
    rtol: PosFloat = Field(1e-9, description="relative tolerance (solver adaptive, dopri5)")
    atol: PosFloat = Field(1e-11, description="absolute tolerance (solver adaptive, dopri5)")
    timing: Literal["continuous", "sampled"] = "continuous"
    Ts: PosFloat | None = Field(None, description="sample period for timing = 'sampled'")
    record_every: Annotated[int, Field(ge=1)] = 1
    divergence_bound: PosFloat = 1e8
    t_window: NonNegFloat | None = Field(None, description="start of the windowed-RMS window")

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

    amplitude: FiniteFloat
    omega: FiniteFloat | None = None
    omega_pi: FiniteFloat | None = None
    phase: FiniteFloat = 0.0
    fn: Literal["sin", "cos"] = "sin"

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
    type: Literal["sinusoids"]
    offset: FiniteFloat = 0.0
    terms: Annotated[list[SineTerm], Field(min_length=1)]


class StepRef(_Strict):
    type: Literal["step"]
    amplitude: FiniteFloat = 1.0
    t0: NonNegFloat = 0.0
    y0: FiniteFloat = 0.0


class PiecewiseLinearRef(_Strict):
    type: Literal["piecewise_linear"]
    times: Annotated[list[FiniteFloat], Field(min_length=2)]
    values: Annotated[list[FiniteFloat], Field(min_length=2)]

    @model_validator(mode="after")
    def _check(self) -> PiecewiseLinearRef:
        if len(self.times) != len(self.values):
            raise ValueError("times and values must have the same length")
        if any(b <= a for a, b in zip(self.times, self.times[1:], strict=False)):
            raise ValueError("times must be strictly increasing")
        return self


class ExprRef(_Strict):
    """A reference written as an expression of ``t``; ``ẏ_d``, ``ÿ_d`` derived symbolically."""

    type: Literal["expr"]
    y_d: str = Field(description="expression of t and the params, e.g. '0.5*(sin(t) + "
                     "sin(0.5*t))'")
    params: dict[str, FiniteFloat] = Field(default_factory=dict)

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

    type: Literal["chen2016_trapezoid"]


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

    type: Literal["saturation", "smooth_saturation"]
    v_max: ChanFloat
    v_min: ChanFloat | None = Field(None, description="lower limit; default −v_max")


class NoAct(_ActBlock):
    type: Literal["none"]


class BacklashAct(_ActBlock):
    """Backlash-like hysteresis (P2 eqs. 2–3), one per subsystem (lists) or shared (scalars)."""

    type: Literal["backlash_hysteresis"]
    c: ChanPos
    xi: ChanPos
    B: ChanFloat
    mode: Literal["closed_form", "ode"] = "closed_form"
    u0: ChanFloat = 0.0
    v0: ChanFloat = 0.0
    ode_limit: PosFloat = 2.785


class DeadZoneAct(_ActBlock):
    """Dead zone: ``m_r(u − b_r)`` above ``b_r``, ``m_l(u − b_l)`` below ``b_l``, else 0."""

    type: Literal["dead_zone"]
    m: ChanPos | None = None
    b: ChanFloat | None = None
    m_l: ChanPos | None = None
    b_l: ChanFloat | None = None
    m_r: ChanPos | None = None
    b_r: ChanFloat | None = None


class RateLimitAct(_ActBlock):
    """Rate limit ``|u̇| ≤ rate`` (exact over each step for a held input)."""

    type: Literal["rate_limit"]
    rate: ChanPos
    y0: ChanFloat = 0.0


class LagAct(_ActBlock):
    """First-order lag ``T ẏ + y = u`` (exact over each step for a held input)."""

    type: Literal["lag"]
    T: ChanPos
    y0: ChanFloat = 0.0


ActuatorSpec = Annotated[SaturationAct | NoAct | BacklashAct | DeadZoneAct | RateLimitAct
                         | LagAct, Field(discriminator="type")]


# ----------------------------------------------------------------------------- plants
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

    f: list[str]
    g: list[str]
    d: list[str] | None = Field(None, description="default: zero")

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

    type: Literal["expr"]
    states: Annotated[list[str], Field(min_length=1, max_length=64)]
    inputs: Annotated[list[str], Field(min_length=1, max_length=9)]
    outputs: Annotated[list[str], Field(min_length=1, max_length=9)]
    params: dict[str, FiniteFloat] = Field(default_factory=dict)
    f: list[str] | None = None
    strict_feedback: StrictFeedbackParts | None = None
    z: list[str] | None = None
    x0: list[FiniteFloat]
    description: str = ""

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

    type: Literal["python"]
    order: Annotated[int, Field(ge=2, le=9)]
    description: str = ""

    @property
    def mimo(self) -> bool:
        return False


PlantSpec = Annotated[ExprPlant | PythonPlantSpec, Field(discriminator="type")]


# ----------------------------------------------------------------------------- controllers
class Chen2016Controller(_Strict):
    """P1's adaptive neural DSC with integral sliding surface (spec §1.4, §1.6)."""

    type: Literal["chen2016"]
    scheme: Literal["S1", "S2", "S3"] = "S1"
    k: Annotated[list[PosFloat], Field(min_length=2, max_length=9)]
    lambda_: NonNegFloat = Field(alias="lambda")
    tau: Annotated[list[PosFloat], Field(min_length=1, max_length=8)]
    delta: PosFloat
    sigma: NonNegFloat
    Gamma: PosFloat
    varpi: NonNegFloat
    eps_hat0: FiniteFloat = 0.01
    W0: FiniteFloat | list[FiniteFloat] = 0.0
    r: Annotated[list[FiniteFloat], Field(min_length=4, max_length=4)]
    nn_inputs: list[str] | None = None
    robust_term: bool = True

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

    rho0: PosFloat
    rho_inf: PosFloat
    l: PosFloat
    delta: FiniteFloat

    @model_validator(mode="after")
    def _check(self) -> Liu2016PPC:
        from dynsurf.blocks.performance import validate_ppc

        validate_ppc(self.rho0, self.rho_inf, self.l, self.delta)
        return self


class Liu2016Network(_Strict):
    """A Gaussian RBF network ``ω̂_{j,i}ᵀθ_{j,i}`` of step ``i`` (spec §3.4, §3.6)."""

    step: Annotated[int, Field(ge=1, le=9)]
    inputs: Annotated[list[str], Field(min_length=1)]
    layout: Literal["diagonal", "tensor"] = "diagonal"
    n_nodes: Annotated[int, Field(ge=1)] | None = None
    per_dim: Annotated[int, Field(ge=1)] | list[Annotated[int, Field(ge=1)]] | None = None
    lo: FiniteFloat | list[FiniteFloat]
    hi: FiniteFloat | list[FiniteFloat]
    width: PosFloat
    two_sigma_sq: bool = False
    W0: FiniteFloat | list[FiniteFloat] = 0.0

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

    k: Annotated[list[PosFloat], Field(min_length=2, max_length=9)]
    alpha: Annotated[list[PosFloat], Field(min_length=1, max_length=8)]
    gamma: PosFloat | list[PosFloat]
    tau: PosFloat | list[PosFloat]
    beta: NonNegFloat | list[NonNegFloat]
    leakage: NonNegFloat | list[NonNegFloat]
    mu: PosFloat
    rho_hat0: FiniteFloat = 0.0
    c_bar: PosFloat | None = Field(None, description="upper bound of c_j; default actuator c")
    eta0: FiniteFloat = Field(0.0, description="η_{j,n}(0) = x_n(0) − x̂_n(0); paper: 0")
    ppc: Liu2016PPC
    networks: list[Liu2016Network] = Field(default_factory=list)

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

    type: Literal["liu2016"]
    variant: Literal["printed", "corrected"] = "printed"
    ppc: bool = True
    law: Literal["regularised", "literal"] = "regularised"
    eps_eta: PosFloat = 1e-4
    eta_tol: NonNegFloat = 1e-12
    sign_eq19: Literal["proof", "printed"] = "proof"
    sign_eq39: Literal["proof", "printed"] = "proof"
    step1_nn: bool = False
    xhat1_init: Literal["z", "x"] = "z"
    subsystems: Annotated[list[Liu2016Subsystem], Field(min_length=1, max_length=9)]

    @property
    def scheme(self) -> str:
        """Variant label: ``liu2016``, ``liu2016-corrected``, each with ``-noppc`` if PPC off."""
        name = "liu2016" if self.variant == "printed" else "liu2016-corrected"
        return name if self.ppc else f"{name}-noppc"


ControllerSpec = Annotated[Chen2016Controller | Liu2016Controller, Field(discriminator="type")]


# ----------------------------------------------------------------------------- meta, study
class Meta(_Strict):
    name: str
    study: str = "user"
    case: str = ""
    description: str = ""
    source: str = ""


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

    scenario: Meta
    simulation: Simulation
    plant: PlantSpec
    actuator: Annotated[
        Annotated[ActuatorSpec, Tag("block")]
        | Annotated[list[ActuatorSpec], Field(max_length=8), Tag("chain")],
        Discriminator(_one_or_chain),
    ] = Field(description="one block, or the ordered chain from the controller's u to the plant")
    reference: ReferenceSpec | None = None
    references: list[ReferenceSpec] | None = Field(None, description="one per MIMO subsystem")
    controller: ControllerSpec
    study: dict[str, Any] = Field(default_factory=dict)
    paper: dict[str, Any] = Field(default_factory=dict)
    provenance: dict[str, dict[str, str]] = Field(default_factory=dict)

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
