"""Shared helpers: small scenario dicts built in code (no shipped file needed)."""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from typing import Any

import pytest


def canonical_linear_plant(a: Sequence[float], b: float = 1.0,
                           x0: Sequence[float] | None = None) -> dict[str, Any]:
    """Expression-plant dict of ``z^(n) = −Σ a_i z_i + b v`` (the former ``canonical_linear``).

    States ``x1..xn`` (``x_i = z_i``), input ``v``, output ``x1``, parameters ``a1..an`` and
    ``b``; ``x0`` defaults to zeros.
    """
    n = len(a)
    states = [f"x{i}" for i in range(1, n + 1)]
    last = "-" + " - ".join(f"a{i}*x{i}" for i in range(1, n + 1)) + " + b*v"
    params = {f"a{i}": float(ai) for i, ai in enumerate(a, start=1)}
    params["b"] = float(b)
    return {"type": "expr", "states": states, "inputs": ["v"], "outputs": ["x1"],
            "f": states[1:] + [last], "params": params,
            "x0": [0.0] * n if x0 is None else [float(v) for v in x0]}


def smd_plant(m: float, c: float, k: float, E_amp: float = 0.1,  # noqa: N803
              E_omega: float = 2 * math.pi, x0: Sequence[float] = (0.0, 0.0)) -> dict[str, Any]:  # noqa: N803
    """Expression-plant dict of P1's spring-mass-damper, as in ``chen2016/smd-case1.toml``."""
    return {"type": "expr", "states": ["x1", "x2"], "inputs": ["v"], "outputs": ["x1"],
            "f": ["x2", "(-k*x1 - c*x2 + v)/m + E_amp*sin(E_omega*t)"],
            "params": {"m": float(m), "c": float(c), "k": float(k), "E_amp": float(E_amp),
                       "E_omega": float(E_omega)},
            "x0": [float(v) for v in x0]}


BASE_P1: dict[str, Any] = {
    "scenario": {"name": "test/p1", "study": "test"},
    "simulation": {"t_final": 2.0, "dt": 1e-3},
    "plant": canonical_linear_plant([1.0, 2.0], 1.0, [0.0, 0.0]),
    "actuator": {"type": "none"},
    "reference": {"type": "sinusoids", "terms": [{"amplitude": 0.5, "omega": 2.0}]},
    "controller": {"type": "chen2016", "scheme": "S1", "k": [4.0, 4.0], "lambda": 1.0,
                   "tau": [0.05], "delta": 0.5, "sigma": 0.01, "Gamma": 5.0, "varpi": 1.0,
                   "eps_hat0": 0.01, "r": [1.0, 5.0, 5.0, -0.1]},
}


def set_in(d: dict[str, Any], path: str, value: Any) -> None:
    keys = path.split(".")
    for k in keys[:-1]:
        d = d[k]
    d[keys[-1]] = value


def p1_dict(**overrides: Any) -> dict[str, Any]:
    """The base P1 test scenario with ``a__b=value`` style overrides (``__`` → ``.``)."""
    d = copy.deepcopy(BASE_P1)
    for k, v in overrides.items():
        set_in(d, k.replace("__", "."), v)
    return d


@pytest.fixture
def p1():
    return p1_dict


#: The sweep/CLI tests' base scenario as TOML: the canonical linear plant of BASE_P1 as an
#: expression plant, x0 = (0.1, 0).  ``linear_base_toml(t_final)`` fills in the horizon.
_LINEAR_BASE_TOML = """
[scenario]
name = "test/linear"
[simulation]
t_final = {t_final}
dt = 1e-3
[plant]
type = "expr"
states = ["x1", "x2"]
inputs = ["v"]
outputs = ["x1"]
f = ["x2", "-a1*x1 - a2*x2 + b*v"]
x0 = [0.1, 0.0]
[plant.params]
a1 = 1.0
a2 = 0.0
b = 1.0
[actuator]
type = "none"
[reference]
type = "sinusoids"
terms = [{ amplitude = 0.5, omega = 2.0 }]
[controller]
type = "chen2016"
k = [4.0, 4.0]
lambda = 1.0
tau = [0.05]
delta = 0.5
sigma = 0.01
Gamma = 5.0
varpi = 1.0
r = [1.0, 5.0, 5.0, -0.1]
"""


def linear_base_toml(t_final: float = 2.0) -> str:
    """:data:`_LINEAR_BASE_TOML` with the horizon ``t_final``."""
    return _LINEAR_BASE_TOML.replace("{t_final}", repr(float(t_final)))
