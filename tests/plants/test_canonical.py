"""Canonical coordinates by Lie derivatives (P1, spec §1.2) and the P2 strict-feedback check."""

from __future__ import annotations

import pytest
import sympy
from hypothesis import given, settings
from hypothesis import strategies as st

from dynsurf.plants.canonical import (
    CanonicalForm,
    PlantClassError,
    canonical_form,
    check_strict_feedback,
    compare_coordinates,
    depends_on,
)
from dynsurf.plants.expr import parse


def R(*names: str) -> list[sympy.Symbol]:
    return [sympy.Symbol(n, real=True) for n in names]


t, v = R("t", "v")


def zero(e: sympy.Expr) -> bool:
    return sympy.simplify(e) == 0


def near_zero(e: sympy.Expr, tol: float = 1e-12) -> bool:
    """Zero up to float rounding of ``sympy.Float`` coefficients: checked at sample points."""
    symbols = sorted(e.free_symbols, key=lambda s: s.name)
    for j in range(5):
        point = {s: sympy.Float(0.37 + 0.61 * j - 0.23 * i) for i, s in enumerate(symbols)}
        if abs(complex(e.subs(point).evalf())) > tol:
            return False
    return True


def _one_line_error(info: pytest.ExceptionInfo[PlantClassError], field: str) -> str:
    msg = str(info.value)
    assert isinstance(info.value, ValueError)
    assert "\n" not in msg and msg.startswith(field)
    return msg


# ------------------------------------------------------------------------------------------
# accepted plants (closed forms from spec §2.1, §2.2 and the chain rule)
# ------------------------------------------------------------------------------------------


def test_spring_mass_damper():
    x1, x2, k, c, m, E_amp, E_omega = R("x1", "x2", "k", "c", "m", "E_amp", "E_omega")
    names = ["x1", "x2", "v", "k", "c", "m", "E_amp", "E_omega"]
    sym = dict(zip(names, [x1, x2, v, k, c, m, E_amp, E_omega], strict=True)) | {"t": t}
    f = [
        parse(s, names, f"plant.f[{i}]").to_sympy(sym)
        for i, s in enumerate(["x2", "(-k*x1 - c*x2 + v)/m + E_amp*sin(E_omega*t)"])
    ]
    form = canonical_form(f, [x1, x2], v, x1, t)
    assert isinstance(form, CanonicalForm)
    assert form.order == 2
    assert form.z == (x1, x2)
    assert zero(form.input_gain - 1 / m)
    assert zero(form.zn_dot - ((-k * x1 - c * x2 + v) / m + E_amp * sympy.sin(E_omega * t)))


def test_flexible_joint_eq_69():
    x1, x2, x3, x4, MgL, I, J, K = R("x1", "x2", "x3", "x4", "MgL", "I", "J", "K")
    names = ["x1", "x2", "x3", "x4", "v", "MgL", "I", "J", "K"]
    sym = dict(zip(names, [x1, x2, x3, x4, v, MgL, I, J, K], strict=True)) | {"t": t}
    src = ["x2", "-(MgL/I)*sin(x1) - (K/I)*(x1 - x3)", "x4", "v/J + (K/J)*(x1 - x3)"]
    f = [parse(s, names, f"plant.f[{i}]").to_sympy(sym) for i, s in enumerate(src)]
    form = canonical_form(f, [x1, x2, x3, x4], v, x1, t)

    z3 = -(MgL / I) * sympy.sin(x1) - (K / I) * (x1 - x3)
    z4 = -(MgL / I) * x2 * sympy.cos(x1) - (K / I) * (x2 - x4)
    expected = (x1, x2, z3, z4)
    assert form.order == 4
    for got, want in zip(form.z, expected, strict=True):
        assert zero(got - want), (got, want)

    # P1 eq. 69: ż4 = a1(z) + b1 v, b1 = K/(I J)
    b1 = K / (I * J)
    Z1, Z2, Z3 = expected[:3]
    a1 = (MgL / I) * sympy.sin(Z1) * (Z2**2 - K / J) - (
        (MgL / I) * sympy.cos(Z1) + K / J + K / I
    ) * Z3
    assert zero(form.zn_dot - (a1 + b1 * v))
    assert zero(form.input_gain - b1)
    assert v not in form.input_gain.free_symbols


def test_non_affine_pure_feedback():
    x1, x2 = R("x1", "x2")
    f1 = x1 + x2 + sympy.Float(0.1) * x2**3
    f2 = -x1 + (1 + sympy.Float(0.1) * sympy.cos(x1)) * v
    form = canonical_form([f1, f2], [x1, x2], v, x1, t)
    assert form.z[0] == x1
    assert zero(form.z[1] - (x1 + x2 + sympy.Float(0.1) * x2**3))
    assert form.z[1] != x2
    assert not near_zero(form.z[1] - x2)
    # chain rule: ż2 = (∂z2/∂x1) f1 + (∂z2/∂x2) f2, so ∂ż2/∂v = (1 + 0.3 x2²)(1 + 0.1 cos x1)
    gain = (1 + sympy.Float(0.3) * x2**2) * (1 + sympy.Float(0.1) * sympy.cos(x1))
    assert near_zero(form.input_gain - gain)
    assert not near_zero(form.input_gain - 1)


def test_time_varying_coordinates_include_dz_dt():
    x1, x2 = R("x1", "x2")
    form = canonical_form([x2 + sympy.sin(t), v], [x1, x2], v, x1, t)
    assert zero(form.z[1] - (x2 + sympy.sin(t)))
    assert zero(form.zn_dot - (v + sympy.cos(t)))


def test_output_other_than_x1():
    x1, x2 = R("x1", "x2")
    form = canonical_form([x2, -x1 + 3 * v], [x1, x2], v, 2 * x1, t)
    assert form.z == (2 * x1, 2 * x2)
    assert form.input_gain == 6


def test_abs_and_where_derivatives_drop_distributions():
    x1, x2 = R("x1", "x2")
    names = ["x1", "x2", "v"]
    sym = {"x1": x1, "x2": x2, "v": v, "t": t}
    src = "x2 + abs(x1) + where(x1 > 0, x1**2, 0) + sign(x1)*x1**2"
    f1 = parse(src, names, "f").to_sympy(sym)
    assert sympy.diff(f1, x1).has(sympy.DiracDelta)  # d sign/dx = 2 DiracDelta
    form = canonical_form([f1, v], [x1, x2], v, x1, t)
    assert not form.zn_dot.has(sympy.DiracDelta)
    assert form.input_gain == 1
    # ż2 = (sign x1 + [x1 > 0] 2 x1 + 2 x1 sign x1) f1 + v away from x1 = 0
    for x1v in (0.7, -0.4):
        sgn = sympy.sign(x1v)
        want = (sgn + (2 * x1v if x1v > 0 else 0) + 2 * x1v * sgn) * f1 + v
        got = form.zn_dot.subs(x1, x1v)
        assert near_zero(got - want.subs(x1, x1v))
        assert not near_zero(got - (f1 + v).subs(x1, x1v))


def test_input_cancelling_is_not_a_dependence():
    x1, x2 = R("x1", "x2")
    f1 = x2 + sympy.sin(v) ** 2 + sympy.cos(v) ** 2
    form = canonical_form([f1, v], [x1, x2], v, x1, t)
    assert v not in form.z[1].free_symbols
    assert zero(form.z[1] - (x2 + 1))


@settings(max_examples=25, deadline=None)
@given(
    n=st.integers(2, 5),
    data=st.data(),
)
def test_linear_canonical_plants(n: int, data: st.DataObject):
    rational = st.fractions(min_value=-5, max_value=5, max_denominator=7)
    a = [data.draw(rational) for _ in range(n)]
    b = data.draw(rational.filter(lambda q: q != 0))
    xs = R(*(f"x{i + 1}" for i in range(n)))
    rat = [sympy.Rational(q.numerator, q.denominator) for q in (*a, b)]
    f = [*xs[1:], -sum(ai * xi for ai, xi in zip(rat[:n], xs, strict=True)) + rat[n] * v]
    form = canonical_form(f, xs, v, xs[0], t)
    assert list(form.z) == xs
    assert form.input_gain == sympy.Rational(b.numerator, b.denominator)


def test_coupled_five_state_chain_gain_and_speed():
    """Pure-feedback chain: ∂ż_n/∂v = Π_{i<n} ∂f_i/∂x_{i+1} · ∂f_n/∂v (chain rule)."""
    import time

    n = 5
    xs = R(*(f"x{i + 1}" for i in range(n)))
    a = R(*(f"a{i + 1}" for i in range(n)))
    f = [
        xs[i] + xs[i + 1] + a[i] * sympy.sin(xs[i]) * xs[i + 1] ** 3 / 10
        + sympy.cos(xs[0]) * xs[i + 1]
        for i in range(n - 1)
    ]
    f.append(-xs[0] + (2 + sympy.cos(xs[0])) * v + sympy.sin(t))
    start = time.perf_counter()
    form = canonical_form(f, xs, v, xs[0], t)
    assert time.perf_counter() - start < 10.0
    gain = sympy.diff(f[-1], v)
    for i in range(n - 1):
        gain *= sympy.diff(f[i], xs[i + 1])
    assert zero(form.input_gain - gain)
    assert all(v not in z.free_symbols for z in form.z)


# ------------------------------------------------------------------------------------------
# refused plants
# ------------------------------------------------------------------------------------------


def test_refused_input_in_z2():
    x1, x2 = R("x1", "x2")
    with pytest.raises(PlantClassError) as info:
        canonical_form([x2 + v, -x1], [x1, x2], v, x1, t, field="plant")
    msg = _one_line_error(info, "plant: ")
    assert "z2 = ż1" in msg and "depends on the input v" in msg
    assert "relative degree is 1 < 2 states" in msg and "§1.2" in msg


def test_refused_input_never_reached():
    x1, x2, x3 = R("x1", "x2", "x3")
    with pytest.raises(PlantClassError) as info:
        canonical_form([x2, -x1, v], [x1, x2, x3], v, x1, t, field="plant")
    msg = _one_line_error(info, "plant: ")
    assert "ż3" in msg and "does not depend on the input v" in msg
    assert "relative degree > 3" in msg


def test_refused_output_x2_of_a_chain():
    x1, x2 = R("x1", "x2")
    with pytest.raises(PlantClassError) as info:
        canonical_form([x2, v], [x1, x2], v, x2, t, field="plant")
    assert "relative degree is 1 < 2 states" in _one_line_error(info, "plant: ")


def test_refused_output_depends_on_input():
    x1, x2 = R("x1", "x2")
    with pytest.raises(PlantClassError) as info:
        canonical_form([x2, v], [x1, x2], v, x1 + v, t, field="my.plant")
    assert "relative degree is 0 < 2" in _one_line_error(info, "my.plant: ")


def test_refused_dependence_through_a_discontinuity():
    x1, x2 = R("x1", "x2")
    with pytest.raises(PlantClassError) as info:
        canonical_form([x2 + sympy.sign(v), -x1 + v], [x1, x2], v, x1, t)
    assert "z2 = ż1" in _one_line_error(info, "plant: ")
    with pytest.raises(PlantClassError) as info:
        canonical_form([x2, sympy.sign(v)], [x1, x2], v, x1, t)
    assert "only through discontinuities" in _one_line_error(info, "plant: ")


def test_refused_input_terms_cancel_in_zn_dot():
    x1, x2 = R("x1", "x2")
    with pytest.raises(PlantClassError) as info:
        canonical_form([x2, sympy.sin(v) ** 2 + sympy.cos(v) ** 2], [x1, x2], v, x1, t)
    assert "does not depend on the input v" in _one_line_error(info, "plant: ")


def test_refused_wrong_length():
    x1, x2 = R("x1", "x2")
    with pytest.raises(PlantClassError) as info:
        canonical_form([x2], [x1, x2], v, x1, t)
    assert "2 states" in _one_line_error(info, "plant.f: ")


def test_depends_on():
    x = R("x")[0]
    assert depends_on(x * v, v)
    assert not depends_on(x + 0 * v, v)
    assert not depends_on(sympy.sin(v) ** 2 + sympy.cos(v) ** 2 + x, v)
    assert depends_on(sympy.sign(v) + x, v)
    assert depends_on(sympy.Piecewise((1, v > 0), (2, True)), v)
    assert not depends_on(sympy.Piecewise((x, v > 0), (x, True)), v)


def test_flexible_joint_is_fast():
    import time

    x1, x2, x3, x4, MgL, I, J, K = R("x1", "x2", "x3", "x4", "MgL", "I", "J", "K")
    f = [
        x2,
        -(MgL / I) * sympy.sin(x1) - (K / I) * (x1 - x3),
        x4,
        v / J + (K / J) * (x1 - x3),
    ]
    start = time.perf_counter()
    canonical_form(f, [x1, x2, x3, x4], v, x1, t)
    assert time.perf_counter() - start < 5.0


# ------------------------------------------------------------------------------------------
# compare_coordinates
# ------------------------------------------------------------------------------------------


def test_compare_coordinates():
    x1, x2, x3, x4, MgL, I, J, K = R("x1", "x2", "x3", "x4", "MgL", "I", "J", "K")
    f = [
        x2,
        -(MgL / I) * sympy.sin(x1) - (K / I) * (x1 - x3),
        x4,
        v / J + (K / J) * (x1 - x3),
    ]
    derived = canonical_form(f, [x1, x2, x3, x4], v, x1, t).z
    # the same coordinates written differently
    same = [
        x1,
        x2,
        -(MgL * sympy.sin(x1) + K * (x1 - x3)) / I,
        (K * (x4 - x2) - MgL * x2 * sympy.cos(x1)) / I,
    ]
    assert compare_coordinates(same, derived) == []
    trig = [x1, x2 * (sympy.sin(x1) ** 2 + sympy.cos(x1) ** 2), *same[2:]]
    assert compare_coordinates(trig, derived) == []
    wrong = [*same[:3], (K * (x4 - x2) - MgL * x2) / I]  # cos x1 forgotten
    msgs = compare_coordinates(wrong, derived, field="plant.z")
    assert len(msgs) == 1
    msg = msgs[0]
    assert msg.startswith("plant.z[3]: ") and "z4" in msg and "\n" not in msg
    assert "cos(x1)" in msg  # the derived expression and the difference are shown
    both = [x1, x2 + 1, *same[2:3], wrong[3]]
    assert [m.split(":")[0] for m in compare_coordinates(both, derived)] == [
        "plant.z[1]",
        "plant.z[3]",
    ]
    assert len(compare_coordinates(same[:3], derived)) == 1


def test_compare_coordinates_float_coefficients():
    x1, x2 = R("x1", "x2")
    f1 = x1 + x2 + sympy.Float(0.1) * x2**3
    f2 = -x1 + (1 + sympy.Float(0.1) * sympy.cos(x1)) * v
    derived = canonical_form([f1, f2], [x1, x2], v, x1, t).z
    # as a user would write them: 0.1 once more, and ż of it with 0.3 for 3*0.1
    given = [x1, x1 + x2 + sympy.Float(0.1) * x2**3]
    assert compare_coordinates(given, derived) == []
    rounded = [x1, sympy.Float(0.3) * x2**3 / 3 + x1 + x2]  # 0.3/3 != 0.1 in floats
    assert compare_coordinates(rounded, derived) == []
    off = [x1, x1 + x2 + sympy.Float(0.1000001) * x2**3]
    msgs = compare_coordinates(off, derived)
    assert len(msgs) == 1 and msgs[0].startswith("plant.z[1]: ")


# ------------------------------------------------------------------------------------------
# P2's strict-feedback form
# ------------------------------------------------------------------------------------------

P2_STATES = ["x1_1", "x1_2", "x2_1", "x2_2", "x3_1", "x3_2"]
P2_INPUTS = ["u1", "u2", "u3"]
P2_F = [
    "0",
    "20*sin(x1_1) - 8*sin(x1_1)*cos(x1_1) + 8*sin(x2_1)*cos(x2_1)",
    "0",
    "20*sin(x2_1) - 10.6*sin(x2_1)*cos(x2_1) + 5.3*sin(x1_1)*cos(x1_1)"
    " + 5.3*sin(x3_1)*cos(x3_1)",
    "0",
    "20*sin(x3_1) - 5.3*sin(x3_1)*cos(x3_1) + 5.3*sin(x2_1)*cos(x2_1)",
]
P2_G = ["1", "1", "1", "0.7", "1", "1.2"]
P2_D = ["0", "0.1*sin(x1_1)", "0", "0.5*sin(x2_1)", "0", "0.5*sin(x3_1)"]
P2_SYM = {n: sympy.Symbol(n, real=True) for n in [*P2_STATES, *P2_INPUTS, "t"]}


def _p2(f=P2_F, g=P2_G, d=P2_D, orders=(2, 2, 2), field="plant"):
    names = [*P2_STATES, *P2_INPUTS]
    conv = [
        [parse(s, names, f"{field}.{part}[{i}]").to_sympy(P2_SYM) for i, s in enumerate(lst)]
        for part, lst in (("f", f), ("g", g), ("d", d))
    ]
    states = [P2_SYM[s] for s in P2_STATES]
    inputs = [P2_SYM[u] for u in P2_INPUTS]
    check_strict_feedback(list(orders), *conv, states, inputs, field=field)


def _with(lst: list[str], k: int, value: str) -> list[str]:
    out = list(lst)
    out[k] = value
    return out


def test_p2_plant_accepted():
    _p2()
    # numbers are accepted for constant entries too
    states = [P2_SYM[s] for s in P2_STATES]
    inputs = [P2_SYM[u] for u in P2_INPUTS]
    check_strict_feedback([2, 2, 2], [0] * 6, [1, 1, 1, 0.7, 1, 1.2], [0] * 6, states, inputs)


def test_p2_accepts_earlier_inputs_in_f_and_cancelling_inputs():
    _p2(f=_with(P2_F, 3, "u1 + x3_2"))  # subsystem 2 may see u1 (eq. 1)
    _p2(f=_with(P2_F, 5, "u1*u2"))  # subsystem 3 may see u1, u2
    _p2(g=_with(P2_G, 1, "1 + (u1 + 1)**2 - u1**2 - 2*u1 - 1"))  # u1 cancels


@pytest.mark.parametrize(
    ("kwargs", "field", "tokens"),
    [
        ({"g": _with(P2_G, 3, "0.7 + 0.1*u1")}, "plant.g[3]: ", ["u1", "g_{2,2}"]),
        ({"g": _with(P2_G, 0, "1 + sign(u3)")}, "plant.g[0]: ", ["u3"]),
        ({"d": _with(P2_D, 1, "0.1*sin(x1_1) + u2")}, "plant.d[1]: ", ["u2", "d_{1,2}"]),
        ({"g": _with(P2_G, 5, "0")}, "plant.g[5]: ", ["identically zero", "u3"]),
        (
            {"g": _with(P2_G, 2, "sin(x1_1)**2 + cos(x1_1)**2 - 1")},
            "plant.g[2]: ",
            ["identically zero", "x2_2"],
        ),
        ({"f": _with(P2_F, 1, "u1*x1_2")}, "plant.f[1]: ", ["u1", "no input"]),
        ({"f": _with(P2_F, 3, "u2")}, "plant.f[3]: ", ["u2", "u1 only"]),
        ({"f": _with(P2_F, 3, "u3")}, "plant.f[3]: ", ["u3"]),
        ({"f": _with(P2_F, 0, "u2")}, "plant.f[0]: ", ["u2", "f_{1,1}"]),
        ({"g": P2_G[:5]}, "plant.g: ", ["5 entries", "6 states"]),
        ({"d": [*P2_D, "0"]}, "plant.d: ", ["7 entries", "6 states"]),
        ({"orders": (2, 2, 3)}, "plant.orders: ", ["7", "6 states"]),
        ({"orders": (3, 3)}, "plant.inputs: ", ["3 inputs for 2 subsystems"]),
        ({"orders": (2, 0, 4)}, "plant.orders: ", ["positive"]),
    ],
)
def test_p2_variants_refused(kwargs, field, tokens):
    with pytest.raises(PlantClassError) as info:
        _p2(**kwargs)
    msg = _one_line_error(info, field)
    for token in tokens:
        assert token in msg, msg
