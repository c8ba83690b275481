"""Shared helpers: small scenario dicts built in code (no shipped file needed)."""

from __future__ import annotations

import copy
from typing import Any

import pytest

BASE_P1: dict[str, Any] = {
    "scenario": {"name": "test/p1", "study": "test"},
    "simulation": {"t_final": 2.0, "dt": 1e-3},
    "plant": {"type": "canonical_linear", "a": [1.0, 2.0], "b": 1.0, "x0": [0.0, 0.0]},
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
