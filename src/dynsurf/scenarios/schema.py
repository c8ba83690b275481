"""Scenario schema: plant + actuator + controller + reference + simulation settings, as data.

A scenario is validated on load (pydantic v2, unknown keys refused) and every failure is
turned into one line that names the file, the dotted field and what is allowed.  Any value may
be written as ``{value = …, tag = "confirmed" | "inferred" | "unknown", note = "…"}``: the
value is used, the tag and note are kept in :attr:`Scenario.provenance`, so every default
chosen for something a paper leaves open carries its rationale in the file itself.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
PosFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)


# ----------------------------------------------------------------------------- simulation
class Simulation(_Strict):
    """Solver and timing settings."""

    t_final: PosFloat = Field(description="horizon in s")
    dt: PosFloat = Field(1e-4, description="fixed step in s (RK4) / output step (adaptive)")
    solver: Literal["rk4", "adaptive"] = "rk4"
    method: Literal["RK45", "DOP853", "Radau", "LSODA", "BDF"] = "DOP853"
    rtol: PosFloat = 1e-9
    atol: PosFloat = 1e-11
    timing: Literal["continuous", "sampled"] = "continuous"
    Ts: PosFloat | None = Field(None, description="sample period for timing = 'sampled'")
    record_every: Annotated[int, Field(ge=1)] = 1
    divergence_bound: PosFloat = 1e8
    t_window: NonNegFloat | None = Field(None, description="start of the windowed-RMS window")

    @model_validator(mode="after")
    def _check(self) -> Simulation:
        if self.dt >= self.t_final:
            raise ValueError(f"dt must be < t_final (got dt={self.dt}, t_final={self.t_final})")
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


class TrapezoidRef(_Strict):
    """P1's trapezoidal wave (eq. 71)."""

    type: Literal["chen2016_trapezoid"]


ReferenceSpec = Annotated[
    SinusoidsRef | StepRef | PiecewiseLinearRef | TrapezoidRef, Field(discriminator="type")
]


# ----------------------------------------------------------------------------- actuators
class SaturationAct(_Strict):
    type: Literal["saturation", "smooth_saturation"]
    v_max: PosFloat


class NoAct(_Strict):
    type: Literal["none"]


class BacklashAct(_Strict):
    """Backlash-like hysteresis (P2 eqs. 2–3), one per subsystem (lists) or shared (scalars)."""

    type: Literal["backlash_hysteresis"]
    c: PosFloat | list[PosFloat]
    xi: PosFloat | list[PosFloat]
    B: FiniteFloat | list[FiniteFloat]
    mode: Literal["closed_form", "ode"] = "closed_form"
    u0: FiniteFloat | list[FiniteFloat] = 0.0
    v0: FiniteFloat | list[FiniteFloat] = 0.0
    ode_limit: PosFloat = 2.785


ActuatorSpec = Annotated[SaturationAct | NoAct | BacklashAct, Field(discriminator="type")]


# ----------------------------------------------------------------------------- plants
class SpringMassDamper(_Strict):
    """P1 eqs. 65–66."""

    type: Literal["spring_mass_damper"]
    m: PosFloat
    c: NonNegFloat
    k: NonNegFloat
    disturbance_amplitude: FiniteFloat = 0.1
    disturbance_omega: FiniteFloat = 2 * math.pi
    x0: Annotated[list[FiniteFloat], Field(min_length=2, max_length=2)] = [0.0, 0.0]

    @property
    def order(self) -> int:
        return 2


class FlexibleJoint(_Strict):
    """P1 eqs. 67–69."""

    type: Literal["flexible_joint"]
    MgL: FiniteFloat
    I: PosFloat  # noqa: E741
    J: PosFloat
    K: PosFloat
    x0: Annotated[list[FiniteFloat], Field(min_length=4, max_length=4)] = [0.0] * 4

    @property
    def order(self) -> int:
        return 4


class CanonicalLinear(_Strict):
    """``z^(n) = −Σ a_i z_i + b v`` of any order ``n = len(a)``."""

    type: Literal["canonical_linear"]
    a: Annotated[list[FiniteFloat], Field(min_length=2, max_length=9)]
    b: PosFloat = 1.0
    x0: list[FiniteFloat] | None = None

    @model_validator(mode="after")
    def _check(self) -> CanonicalLinear:
        if self.x0 is not None and len(self.x0) != len(self.a):
            raise ValueError(f"x0 must have len(a) = {len(self.a)} entries (got {len(self.x0)})")
        return self

    @property
    def order(self) -> int:
        return len(self.a)


class PythonPlantSpec(_Strict):
    """A plant supplied at run time as Python callables (``simulate(sc, plant=PythonPlant)``)."""

    type: Literal["python"]
    order: Annotated[int, Field(ge=2, le=9)]
    description: str = ""


# ----------------------------------------------------------------------------- MIMO plants
class MimoFactor(_Strict):
    """One factor ``fn(w·var + phase) ** power`` of a coupled-plant term (P2 eq. 1)."""

    var: str = Field(description="t, x<j>_<i> or u<j> (1-based)")
    fn: Literal["id", "sin", "cos", "tanh", "exp", "abs"] = "id"
    w: FiniteFloat = 1.0
    phase: FiniteFloat = 0.0
    power: Annotated[int, Field(ge=1, le=16)] = 1


class MimoTerm(_Strict):
    """``coef · Π factors`` (no factors: the constant ``coef``)."""

    coef: FiniteFloat
    factors: list[MimoFactor] = Field(default_factory=list)


def _terms(spec: list[MimoTerm]) -> list[tuple[float, list[tuple[str, str, float, float, int]]]]:
    return [(t.coef, [(f.fn, f.var, f.w, f.phase, f.power) for f in t.factors]) for t in spec]


class MimoSubsystemPlant(_Strict):
    """Subsystem ``j`` of a coupled MIMO plant: ``ẋ_{j,i} = f + d + g·(x_{j,i+1} or u_j)``."""

    x0: Annotated[list[FiniteFloat], Field(min_length=1, max_length=9)]
    f: list[list[MimoTerm]] | None = Field(None, description="one term list per state; "
                                           "default 0")
    g: list[FiniteFloat | list[MimoTerm]] | None = Field(None, description="one constant or "
                                                         "term list per state; default 1")
    d: list[list[MimoTerm]] | None = Field(None, description="one term list per state; "
                                           "default 0")

    @model_validator(mode="after")
    def _check(self) -> MimoSubsystemPlant:
        n = len(self.x0)
        for name in ("f", "g", "d"):
            val = getattr(self, name)
            if val is not None and len(val) != n:
                raise ValueError(f"{name} needs one entry per state (order {n} = len(x0), got "
                                 f"{len(val)})")
        for i, gi in enumerate(self.g or []):
            if isinstance(gi, float | int) and not gi > 0:
                raise ValueError(f"g[{i}] must be > 0 (P2's gains are positive, got {gi})")
        return self

    @property
    def order(self) -> int:
        return len(self.x0)

    def term_lists(self) -> tuple[list[Any], list[Any], list[Any]]:
        """``(f, g, d)`` as term tuples for :func:`dynsurf.blocks.plants_mimo.pack_terms`."""
        n = self.order
        f = [_terms(t) for t in self.f] if self.f is not None else [[] for _ in range(n)]
        d = [_terms(t) for t in self.d] if self.d is not None else [[] for _ in range(n)]
        g = ([[(float(gi), [])] if isinstance(gi, float | int) else _terms(gi) for gi in self.g]
             if self.g is not None else [[(1.0, [])] for _ in range(n)])
        return f, g, d


class CoupledMimoPlant(_Strict):
    """MIMO plant of P2 eq. 1 with arbitrary coupling given as sums of products of terms."""

    type: Literal["coupled_mimo"]
    subsystems: Annotated[list[MimoSubsystemPlant], Field(min_length=1, max_length=9)]

    @model_validator(mode="after")
    def _check(self) -> CoupledMimoPlant:
        self.block()  # raises ValueError naming the bad variable / function
        return self

    @property
    def orders(self) -> list[int]:
        return [s.order for s in self.subsystems]

    @property
    def x0(self) -> list[float]:
        return [v for s in self.subsystems for v in s.x0]

    def block(self) -> Any:
        """The compiled plant's parameter block."""
        from dynsurf.blocks.plants_mimo import pack_terms

        f: list[Any] = []
        g: list[Any] = []
        d: list[Any] = []
        for s in self.subsystems:
            fs, gs, ds = s.term_lists()
            f += fs
            g += gs
            d += ds
        return pack_terms(self.orders, f, g, d)


class Liu2016Eq60Plant(_Strict):
    """The 3-subsystem simulation plant of P2 eq. 60 (spec §3.6); defaults as printed."""

    type: Literal["liu2016_eq60"]
    x0: Annotated[list[Annotated[list[FiniteFloat], Field(min_length=2, max_length=2)]],
                  Field(min_length=3, max_length=3)] = [[1.0, -1.0], [0.5, -0.5], [0.5, 1.0]]
    coefficients: Annotated[list[FiniteFloat], Field(min_length=10, max_length=10)] = [
        20.0, 8.0, 8.0, 20.0, 10.6, 5.3, 5.3, 20.0, 5.3, 5.3]
    g: Annotated[list[Annotated[list[PosFloat], Field(min_length=2, max_length=2)]],
                 Field(min_length=3, max_length=3)] = [[1.0, 1.0], [1.0, 0.7], [1.0, 1.2]]
    d: Annotated[list[FiniteFloat], Field(min_length=3, max_length=3)] = [0.1, 0.5, 0.5]

    @property
    def orders(self) -> list[int]:
        return [2, 2, 2]

    def block(self) -> Any:
        """The compiled plant's parameter block."""
        from dynsurf.blocks.plants_mimo import eq60_block

        return eq60_block(self.coefficients, self.g, self.d)


MIMO_PLANTS = (CoupledMimoPlant, Liu2016Eq60Plant)


PlantSpec = Annotated[
    SpringMassDamper | FlexibleJoint | CanonicalLinear | PythonPlantSpec | CoupledMimoPlant
    | Liu2016Eq60Plant,
    Field(discriminator="type"),
]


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


class Scenario(_Strict):
    """A complete, validated closed-loop scenario."""

    scenario: Meta
    simulation: Simulation
    plant: PlantSpec
    actuator: ActuatorSpec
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
        if isinstance(self.plant, MIMO_PLANTS):
            raise ValueError(f"plant.type = {self.plant.type!r} is a MIMO plant; controller.type "
                             "'chen2016' needs a SISO plant")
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
        if isinstance(self.actuator, BacklashAct):
            raise ValueError("actuator.type = 'backlash_hysteresis' needs a MIMO liu2016 "
                             "scenario, not a chen2016 controller")
        return self

    def _consistent_liu2016(self) -> Scenario:
        from dynsurf.blocks.hysteresis import validate_hysteresis
        from dynsurf.blocks.plants_mimo import var_code

        c = self.controller
        if not isinstance(self.plant, MIMO_PLANTS):
            raise ValueError(f"controller.type 'liu2016' needs a MIMO plant (plant.type "
                             f"'liu2016_eq60' or 'coupled_mimo', got {self.plant.type!r})")
        orders = self.plant.orders
        m = len(orders)
        if len(c.subsystems) != m:
            raise ValueError(f"controller.subsystems has {len(c.subsystems)} entries but the "
                             f"plant has {m} subsystems")
        for j, (sub, n) in enumerate(zip(c.subsystems, orders, strict=True), start=1):
            if sub.order != n:
                raise ValueError(f"controller.subsystems[{j - 1}].k has {sub.order} gains but "
                                 f"plant subsystem {j} has order {n}")
            for net in sub.networks:
                for name in net.inputs:
                    try:
                        code = var_code(name, orders)
                    except ValueError as err:
                        raise ValueError(f"controller.subsystems[{j - 1}].networks (step "
                                         f"{net.step}).inputs: {err}") from None
                    if code < 0:
                        raise ValueError(f"controller.subsystems[{j - 1}].networks: input 't' "
                                         "is not a network input; use x<j>_<i> or u<j>")
                    if code >= sum(orders) and code - sum(orders) + 1 >= j:
                        raise ValueError(f"controller.subsystems[{j - 1}].networks: input "
                                         f"{name} must be the hysteresis output of an earlier "
                                         f"subsystem (u1..u{j - 1}), as in P2 eq. 1")
            if c.step1_nn and not any(net.step == 1 for net in sub.networks):
                raise ValueError(f"controller.step1_nn = true needs a step-1 network in "
                                 f"controller.subsystems[{j - 1}].networks")
        if self.references is not None:
            if len(self.references) != m:
                raise ValueError(f"references needs one reference per subsystem ({m}, got "
                                 f"{len(self.references)})")
        elif not (self.reference is not None and m == 1):
            raise ValueError(f"references (a list of {m} references, one per subsystem) is "
                             "required for controller.type 'liu2016'")
        a = self.actuator
        if not isinstance(a, BacklashAct):
            raise ValueError(f"controller.type 'liu2016' needs actuator.type = "
                             f"'backlash_hysteresis' (got {a.type!r})")
        for name in ("c", "xi", "B", "u0", "v0"):
            val = getattr(a, name)
            if isinstance(val, list) and len(val) != m:
                raise ValueError(f"actuator.{name} needs one value per subsystem ({m}) or a "
                                 f"scalar (got {len(val)})")
        for j in range(m):
            h = self.hysteresis(j)
            try:
                validate_hysteresis(h["c"], h["xi"], h["B"])
            except ValueError as err:
                msg = str(err).replace("hysteresis.", "actuator.")
                raise ValueError(f"{msg} (subsystem {j + 1})") from None
        return self

    def subsystem_references(self) -> list[Any]:
        """The reference spec of every MIMO subsystem (``references``, or ``[reference]``)."""
        return list(self.references) if self.references is not None else [self.reference]

    def hysteresis(self, j: int) -> dict[str, float]:
        """``c, xi, B, u0, v0`` of subsystem ``j`` (0-based) from a backlash actuator."""
        a = self.actuator
        assert isinstance(a, BacklashAct)
        return {name: float(val[j] if isinstance(val, list) else val)
                for name in ("c", "xi", "B", "u0", "v0")
                for val in (getattr(a, name),)}

    def nn_inputs(self) -> list[str]:
        """The network inputs, defaulting to the paper's equations: ``z̄_n`` (spec §1.9)."""
        c = self.controller
        return c.nn_inputs if c.nn_inputs is not None else [
            f"z{i}" for i in range(1, self.plant.order + 1)]


def _with(self: Scenario, **overrides: Any) -> Scenario:
    """Return a copy with dotted-path overrides, e.g. ``sc.with_(**{"actuator.v_max": 10})``."""
    from dynsurf.scenarios.loader import with_overrides

    return with_overrides(self, overrides)


Scenario.with_ = _with  # type: ignore[attr-defined]
