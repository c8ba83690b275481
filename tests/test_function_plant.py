"""Plants as decorated numba functions: compiled in the same loop as expression plants."""

import math

import numpy as np
import pytest

import dynsurf as ds

SC = ds.scenario("chen2016/smd-case1").with_(**{"simulation.t_final": 1.0,
                                               "simulation.dt": 1e-3})
PAR = dict(SC.plant.params)


@ds.plant(states=["x1", "x2"], inputs=["v"], outputs=["x1"], x0=[0.0, 0.0], params=PAR)
def smd(t, x, v, p, dx):
    # the scenario's expression, in the same operation order (P1 eq. 65)
    dx[0] = x[1]
    dx[1] = (-p[2] * x[0] - p[1] * x[1] + v[0]) / p[0] + p[3] * math.sin(p[4] * t)


def test_function_plant_equals_the_expression_plant_bit_for_bit():
    a = ds.simulate(SC)
    b = ds.simulate(SC, plant=smd)
    assert b.settings["engine"] == "compiled"
    assert a.metrics() == b.metrics()
    np.testing.assert_array_equal(a["e"], b["e"])


def test_function_plant_in_a_batch_equals_single_runs():
    ovs = [{"controller.scheme": s} for s in ("S1", "S2", "S3")]
    br = ds.simulate_batch(SC, ovs, plant=smd, workers=2)
    for i, ov in enumerate(ovs):
        alone = ds.simulate(SC.with_(**ov), plant=smd, record=False)
        assert br.metrics[i] == alone.metrics()


def test_with_params_changes_the_run_not_the_compiled_function():
    heavy = smd.with_params(m=0.6)
    assert heavy.compiled() is smd.compiled()
    a = ds.simulate(SC, plant=heavy, record=False).metrics()["IAE"]
    b = ds.simulate(SC.with_(**{"plant.params.m": 0.6}), record=False).metrics()["IAE"]
    assert a == b
    with pytest.raises(ValueError, match="unknown parameter 'mass'"):
        smd.with_params(mass=1.0)


def test_non_chain_function_plant_needs_z():
    def f(t, x, v, p, dx):
        dx[0] = x[0] + x[1] + 0.1 * x[1] ** 3
        dx[1] = -x[0] + (1.0 + 0.1 * math.cos(x[0])) * v[0]

    bare = ds.FunctionPlant(f, ["x1", "x2"], ["v"], ["x1"], [0.0, 0.0])
    with pytest.raises(ValueError, match="not in chain form") as err:
        ds.simulate(SC, plant=bare)
    assert "\n" not in str(err.value)

    def z(t, x, p, out):  # z2 = ẋ1 (spec §1.2)
        out[0] = x[0]
        out[1] = x[0] + x[1] + 0.1 * x[1] ** 3

    ok = ds.FunctionPlant(f, ["x1", "x2"], ["v"], ["x1"], [0.0, 0.0], z=z)
    expr = SC.model_dump(by_alias=True, exclude={"provenance"})
    expr["plant"] = {"type": "expr", "states": ["x1", "x2"], "inputs": ["v"],
                     "outputs": ["x1"], "f": ["x1 + x2 + 0.1*x2**3",
                                              "-x1 + (1.0 + 0.1*cos(x1))*v"],
                     "x0": [0.0, 0.0]}
    a = ds.simulate(SC, plant=ok, record=False).metrics()["IAE"]
    b = ds.simulate(ds.from_dict(expr), record=False).metrics()["IAE"]
    assert a == pytest.approx(b, rel=1e-12)


def test_python_plant_is_exported_and_refused_by_batches():
    pp = ds.PythonPlant(lambda t, x, v, prm: np.array([x[1], v - x[0]]), order=2,
                        x0=[0.0, 0.0])
    with pytest.raises(ValueError, match="interpreted") as err:
        ds.simulate_batch(SC, [{}], plant=pp)
    assert "\n" not in str(err.value) and "expr" in str(err.value)


def test_bad_declarations_are_one_line_errors():
    with pytest.raises(ValueError, match=r"plant\.x0 needs 2"):
        ds.FunctionPlant(smd.f, ["x1", "x2"], ["v"], ["x1"], [0.0])
    with pytest.raises(ValueError, match=r"plant\.states"):
        ds.FunctionPlant(smd.f, ["x 1", "x2"], ["v"], ["x 1"], [0.0, 0.0])
    with pytest.raises(ValueError, match="SISO"):
        ds.FunctionPlant(smd.f, ["x1", "x2"], ["v", "w"], ["x1", "x2"], [0.0, 0.0])
