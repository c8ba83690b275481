"""Expression plants, compiled and called by address: closed forms of P1's plants and P2's eq. 60.

The built-in plants of earlier versions are now expression plants in the scenario files; these
tests call the compiled plant functions directly (the same address the closed loops call) and
compare them with the equations of the spec written out by hand here.
"""

import math

import numpy as np
import pytest
from numba import njit
from scipy.integrate import solve_ivp

import dynsurf as ds
from dynsurf.blocks.plants import flexible_joint_a1_b1
from dynsurf.core.fnptr import CANON, DERIV, SF_D, SF_F, SF_G, call_plant
from dynsurf.plants.analysis import p1_program, p2_program
from dynsurf.plants.codegen import compile_program


@njit(cache=True)
def _call(addr, what, t, x, u, p, out):
    call_plant(addr, what, t, x, u, p, out)
    return out


def _plant(sc, family="chen2016"):
    prog = p1_program(sc.plant) if family == "chen2016" else p2_program(sc.plant)
    fn = compile_program(prog)
    p = np.array(list(sc.plant.params.values()), dtype=float)
    return fn, p


def call(fn, what, t, x, u, p, n):
    return _call(fn.address, what, float(t), np.ascontiguousarray(x, dtype=float),
                 np.ascontiguousarray(u, dtype=float), p, np.zeros(n))


ARM = (5.0, 1.0, 1.0, 40.0)  # MgL, I, J, K (spec §2.2)


def _v(t):
    return 3.0 * math.sin(2.0 * t) + 1.0


def test_smd_hand_values():
    sc = ds.scenario("chen2016/smd-case1").with_(**{
        "plant.params.m": 0.5, "plant.params.c": 2.0, "plant.params.k": 8.0})
    fn, p = _plant(sc)
    dx = call(fn, DERIV, 0.25, [0.1, -0.3], [4.0], p, 2)
    assert dx[0] == -0.3
    # (−k x1 − c x2 + v)/m + E(t) = (−0.8 + 0.6 + 4)/0.5 + 0.1 sin(π/2)   (P1 eq. 65)
    assert dx[1] == pytest.approx(7.6 + 0.1, abs=1e-14)
    # bit-identical to the formula as the former built-in plant wrote it
    m, c, k, ea, ew = p
    assert dx[1] == (-k * 0.1 - c * -0.3 + 4.0) / m + ea * math.sin(ew * 0.25)
    z = call(fn, CANON, 0.25, [0.1, -0.3], [4.0], p, 2)
    assert z.tolist() == [0.1, -0.3]  # z = x for the spring-mass-damper (spec §2.1)


def test_flexible_joint_z_chain_matches_numerical_derivatives():
    sc = ds.scenario("chen2016/fj-step")
    fn, p = _plant(sc)
    assert tuple(p) == ARM

    def f(t, x):
        return call(fn, DERIV, t, x, [_v(t)], p, 4)

    t = np.linspace(0.0, 3.0, 3001)
    sol = solve_ivp(f, (0, 3), [0.3, -0.2, 0.1, 0.4], t_eval=t, rtol=1e-12, atol=1e-12,
                    method="DOP853")
    z = np.array([call(fn, CANON, t[i], sol.y[:, i], [0.0], p, 4) for i in range(t.size)])
    h = t[1] - t[0]
    for i in range(3):  # ż_i = z_{i+1}
        dz = np.gradient(z[:, i], h, edge_order=2)
        assert np.max(np.abs(dz[2:-2] - z[2:-2, i + 1])) < 1e-4 * (1 + np.max(np.abs(z[:, i + 1])))
    dz4 = np.gradient(z[:, 3], h, edge_order=2)  # ż_4 = a_1(z) + b_1 v (P1 eq. 69)
    pred = np.array([sum(flexible_joint_a1_b1(z[k], *ARM) * np.array([1.0, _v(t[k])]))
                     for k in range(t.size)])
    assert np.max(np.abs(dz4[2:-2] - pred[2:-2])) < 1e-3 * (1 + np.max(np.abs(pred)))
    assert np.array_equal(z[:, 0], sol.y[0]) and np.array_equal(z[:, 1], sol.y[1])


def test_flexible_joint_derived_coordinates_equal_the_printed_ones():
    # drop the printed z: the Lie-derivative coordinates must give the same closed loop values
    sc = ds.scenario("chen2016/fj-step")
    data = sc.model_dump(by_alias=True, exclude={"provenance"})
    data["plant"]["z"] = None
    derived = ds.from_dict(data)
    fn_d, p = _plant(derived)
    fn_p, _ = _plant(sc)
    rng = np.random.default_rng(1)
    for _ in range(20):
        x = rng.uniform(-2, 2, 4)
        zd = call(fn_d, CANON, 0.0, x, [0.0], p, 4)
        zp = call(fn_p, CANON, 0.0, x, [0.0], p, 4)
        np.testing.assert_allclose(zd, zp, rtol=1e-13, atol=1e-13)


def test_given_coordinates_that_differ_are_refused():
    sc = ds.scenario("chen2016/fj-step")
    data = sc.model_dump(by_alias=True, exclude={"provenance"})
    data["plant"]["z"][3] = "-(MgL/I)*q_dot*cos(q) - (K/I)*(q_dot + theta_dot)"  # sign error
    with pytest.raises(ds.ScenarioError, match=r"plant\.z.*z4|z4.*plant\.z|plant\.z\[3\]"):
        ds.from_dict(data)


def test_canonical_linear_any_order(p1):
    d = p1(plant={"type": "expr", "states": ["a", "b", "c"], "inputs": ["v"], "outputs": ["a"],
                  "params": {"a1": 1.0, "a2": 3.0, "a3": 3.0, "g": 2.0},
                  "f": ["b", "c", "-a1*a - a2*b - a3*c + g*v"], "x0": [0.0, 0.0, 0.0]},
           controller__k=[4.0, 4.0, 4.0], controller__tau=[0.05, 0.05])
    sc = ds.from_dict(d)
    fn, p = _plant(sc)
    dx = call(fn, DERIV, 0.0, [1.0, 2.0, 3.0], [0.5], p, 3)
    assert dx.tolist() == [2.0, 3.0, 2.0 * 0.5 - (1.0 + 6.0 + 9.0)]
    assert call(fn, CANON, 0.0, [1.0, 2.0, 3.0], [0.5], p, 3).tolist() == [1.0, 2.0, 3.0]


def test_non_affine_pure_feedback_plant_gets_its_own_coordinates(p1):
    # ẋ1 = x1 + x2 + 0.1 x2³ is non-affine in x2: z2 = ẋ1, not x2 (spec §1.2)
    d = p1(plant={"type": "expr", "states": ["x1", "x2"], "inputs": ["v"], "outputs": ["x1"],
                  "f": ["x1 + x2 + 0.1*x2**3", "-x1 + (1 + 0.1*cos(x1))*v"], "x0": [0.0, 0.0]})
    sc = ds.from_dict(d)
    fn, p = _plant(sc)
    z = call(fn, CANON, 0.0, [0.3, 0.7], [0.0], p, 2)
    assert z[0] == 0.3 and z[1] == pytest.approx(0.3 + 0.7 + 0.1 * 0.7 ** 3, rel=1e-15)
    res = ds.simulate(sc)
    assert res.ok and np.isfinite(res.metrics()["IAE"])


@pytest.mark.parametrize("f, y, match", [
    (["x2 + v", "-x1"], "x1", "z2"),                     # input reaches z2: relative degree 1
    (["x2", "-x1"], "x1", "does not depend"),             # the input never appears
    (["x2", "-x1 + v"], "x2", "relative degree is 1"),    # y = x2: relative degree 1 < 2
])
def test_plants_outside_p1s_class_are_refused(p1, f, y, match):
    d = p1(plant={"type": "expr", "states": ["x1", "x2"], "inputs": ["v"], "outputs": [y],
                  "f": f, "x0": [0.0, 0.0]})
    with pytest.raises(ds.ScenarioError, match=match) as err:
        ds.from_dict(d)
    assert "\n" not in str(err.value) and "plant" in str(err.value)


def test_p2_eq60_hand_values():
    sc = ds.scenario("liu2016/mimo3")
    fn, p = _plant(sc, "liu2016")
    # eq. 60 at x11 = π/2, x21 = π/6, x31 = 0, x_j2 = (0.1, 0.2, 0.3), u = (1, 2, 3)
    x = [math.pi / 2, 0.1, math.pi / 6, 0.2, 0.0, 0.3]
    u = [1.0, 2.0, 3.0]
    s2, c2 = 0.5, math.sqrt(3) / 2
    f = call(fn, SF_F, 0.0, x, u, p, 6)
    g = call(fn, SF_G, 0.0, x, u, p, 6)
    d = call(fn, SF_D, 0.0, x, u, p, 6)
    np.testing.assert_allclose(f, [0, 20 - 0 + 8 * s2 * c2, 0, 20 * s2 - 10.6 * s2 * c2,
                                   0, 5.3 * s2 * c2], atol=1e-13)
    np.testing.assert_array_equal(g, [1, 1, 1, 0.7, 1, 1.2])
    np.testing.assert_allclose(d, [0, 0.1, 0, 0.5 * s2, 0, 0.0], atol=1e-15)
    dx = call(fn, DERIV, 0.0, x, u, p, 6)  # eq. 1 assembled: f + d + g·(x_{j,2} or u_j)
    np.testing.assert_allclose(dx, f + d + g * np.array([0.1, 1.0, 0.2, 2.0, 0.3, 3.0]),
                               rtol=1e-15, atol=1e-15)


@pytest.mark.parametrize("part, index, expr, match", [
    ("g", 1, "1 + 0*u1 + u1", "g"),                       # g may not depend on an input
    ("d", 3, "0.5*sin(x2_1) + u2", "d"),
    ("f", 1, "20*sin(x1_1) + u1", "u1"),                  # f_{1,2} may not use its own u_1
    ("g", 3, "0", "zero"),
])
def test_p2_strict_feedback_refusals(part, index, expr, match):
    data = ds.scenario("liu2016/mimo3").model_dump(by_alias=True, exclude={"provenance"})
    data["plant"]["strict_feedback"][part][index] = expr
    with pytest.raises(ds.ScenarioError, match=match) as err:
        ds.from_dict(data)
    assert "\n" not in str(err.value)


def test_same_expressions_share_one_compiled_function():
    a = ds.scenario("chen2016/smd-case1")
    b = a.with_(**{"plant.params.m": 0.7})  # parameter values are not part of the program
    fa, _ = _plant(a)
    fb, _ = _plant(b)
    assert fa is fb and fa.program.key() == fb.program.key()


def test_compiled_plant_caller_computes_the_plant_call_after_call():
    """The batches' fast repeated call (and ``evaluate``, one such call) gives the SMD plant's
    ẋ and input gain 1/m, written out here, for changing parameters through the same buffers."""
    import dynsurf as ds
    from dynsurf.core.fnptr import DERIV, GAIN
    from dynsurf.plants.analysis import compiled_plant

    plant = ds.scenario("chen2016/smd-case1").plant
    fn = compiled_plant(plant, "chen2016")
    names = list(plant.params)
    base = list(plant.params.values())
    gain = fn.caller(GAIN, list(plant.x0), [0.0], len(base), 1)
    deriv = fn.caller(DERIV, [0.3, -0.2], [1.5], len(base), 2)
    t, x1, x2, v = 0.7, 0.3, -0.2, 1.5
    for scale in (1.0, 0.5, -2.0, 3.0):
        vals = [b * scale for b in base]
        pr = dict(zip(names, vals, strict=True))
        xdot2 = ((-pr["k"] * x1 - pr["c"] * x2 + v) / pr["m"]
                 + pr["E_amp"] * math.sin(pr["E_omega"] * t))
        assert gain(0.0, vals)[0] == pytest.approx(1.0 / pr["m"], rel=1e-15)
        assert deriv(t, vals).tolist() == pytest.approx([x2, xdot2], rel=1e-14)
        assert fn.evaluate(DERIV, t, [x1, x2], [v], vals, 2).tolist() == deriv(t, vals).tolist()
