"""Packing a scenario into the kernel's arrays: the parameter builder and P1's initial state."""

from __future__ import annotations

import math

import numpy as np
import pytest

import dynsurf as ds
from dynsurf.core.packing import Packed, ParamBuilder
from dynsurf.engine.simulate import pack


def test_param_builder_gives_each_block_its_offset_and_the_values_in_order() -> None:
    pb = ParamBuilder()
    parts = [[1, 2.5], (3.0,), 4, np.array([[5.0, 6.0], [7.0, 8.0]]), []]
    spans = [pb.add(v) for v in parts]
    assert spans == [(0, 2), (2, 1), (3, 1), (4, 4), (8, 0)]
    assert pb.size == 8
    arr = pb.array()
    assert arr.dtype == np.float64 and arr.flags.c_contiguous
    expect = np.concatenate([np.atleast_1d(np.asarray(v, dtype=float)).ravel() for v in parts])
    np.testing.assert_array_equal(arr, expect)
    assert ParamBuilder().array().shape == (0,)


def test_param_builder_refuses_what_is_not_a_number() -> None:
    with pytest.raises((TypeError, ValueError)):
        ParamBuilder().add(["x"])


def _weights(packed: Packed) -> list[float]:
    return [float(packed.x0[i]) for i, n in enumerate(packed.state_names) if n.startswith("W")]


def test_initial_weights_one_value_or_one_per_input() -> None:
    sc = ds.scenario("chen2016/smd-case1")
    assert _weights(pack(sc.with_(**{"controller.W0": 0.25}))) == [0.25, 0.25]
    assert _weights(pack(sc.with_(**{"controller.W0": [0.5, -1.5]}))) == [0.5, -1.5]
    # S2 turns the network off: its weights start (and stay) at zero
    s2 = sc.with_(**{"controller.W0": 0.25, "controller.scheme": "S2"})
    assert _weights(pack(s2)) == [0.0, 0.0]


def test_the_recorded_saturation_level_is_the_first_block_s() -> None:
    sc = ds.scenario("chen2016/smd-case1")
    assert pack(sc).extra["v_max"] == sc.actuator.v_max
    dz = sc.with_(**{"actuator": {"type": "dead_zone", "m": 1.0, "b": 0.1}})
    assert math.isinf(pack(dz).extra["v_max"])
