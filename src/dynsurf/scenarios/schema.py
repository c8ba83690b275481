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


PlantSpec = Annotated[
    SpringMassDamper | FlexibleJoint | CanonicalLinear | PythonPlantSpec,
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


ControllerSpec = Annotated[Chen2016Controller, Field(discriminator="type")]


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
    reference: ReferenceSpec
    controller: ControllerSpec
    study: dict[str, Any] = Field(default_factory=dict)
    paper: dict[str, Any] = Field(default_factory=dict)
    provenance: dict[str, dict[str, str]] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _consistent(self) -> Scenario:
        c = self.controller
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
