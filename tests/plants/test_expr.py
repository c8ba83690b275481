"""The whitelisted expression language: accepted and refused texts, code and sympy output."""

from __future__ import annotations

import ast
import importlib.util
import math
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import sympy

from dynsurf.plants.expr import (
    FUNCTIONS,
    MAX_LENGTH,
    Expr,
    ExprError,
    check_name,
    parse,
    sympy_code,
)

NAMES = ["x1", "x2", "v", "a", "b", "k", "c", "m", "E_amp", "E_omega"]
#: The point at which accepted expressions are evaluated (t included).
POINT: dict[str, float] = {
    "x1": 0.7,
    "x2": -1.3,
    "v": 0.4,
    "a": 2.5,
    "b": -0.6,
    "k": 3.75,
    "c": 6.75,
    "m": 0.3,
    "E_amp": 0.1,
    "E_omega": 6.283185307179586,
    "t": 0.9,
}
FIELD = "plant.f[3]"


def _sgn(q: float) -> float:
    return 0.0 if q == 0 else math.copysign(1.0, q)


# (expression, the same computation written by hand in plain Python)
P = dict[str, float]
ACCEPTED: list[tuple[str, Callable[[P], float]]] = [
    ("-a*x1 + x2 + 0.1*sin(x2)", lambda p: -p["a"] * p["x1"] + p["x2"] + 0.1 * math.sin(p["x2"])),
    (
        "(-k*x1 - c*x2 + v)/m + E_amp*sin(E_omega*t)",
        lambda p: (-p["k"] * p["x1"] - p["c"] * p["x2"] + p["v"]) / p["m"]
        + p["E_amp"] * math.sin(p["E_omega"] * p["t"]),
    ),
    ("where(x1 > 0, x1**2, -x1)", lambda p: p["x1"] ** 2 if p["x1"] > 0 else -p["x1"]),
    ("where(x2 > 0, x2**2, -x2)", lambda p: p["x2"] ** 2 if p["x2"] > 0 else -p["x2"]),
    ("x1", lambda p: p["x1"]),
    ("3", lambda p: 3),
    ("2.5e-3", lambda p: 0.0025),
    ("-x1**2", lambda p: -(p["x1"] ** 2)),
    ("(-x1)**2", lambda p: (-p["x1"]) ** 2),
    ("x1**-1", lambda p: 1 / p["x1"]),
    ("2**-1 * x1", lambda p: 0.5 * p["x1"]),
    ("x1 / x2 / v", lambda p: (p["x1"] / p["x2"]) / p["v"]),
    ("x1 ** 2 ** 0.5", lambda p: p["x1"] ** (2**0.5)),
    (
        "cos(x1) * tan(x2) - tanh(v)",
        lambda p: math.cos(p["x1"]) * math.tan(p["x2"]) - math.tanh(p["v"]),
    ),
    ("exp(-t) * log(a)", lambda p: math.exp(-p["t"]) * math.log(p["a"])),
    ("sqrt(abs(x2))", lambda p: math.sqrt(abs(p["x2"]))),
    ("sign(x2) * abs(x1)", lambda p: _sgn(p["x2"]) * abs(p["x1"])),
    ("sign(0*x1)", lambda p: 0.0),
    (
        "sign(x1 - 1) + sign(sign(x2) + 0.5) * sign(-v)",
        lambda p: _sgn(p["x1"] - 1) + _sgn(_sgn(p["x2"]) + 0.5) * _sgn(-p["v"]),
    ),
    ("sign(1e-310 * x1) - sign(-5e-324 + 0*x1)", lambda p: 2.0),
    (  # a long argument: the evaluate-once form, exact down to subnormals
        "sign(-1e-320*(x1 + x2 + v + a + b + k + c + m + E_amp + E_omega + x1*x2*v*a*b))",
        lambda p: -1.0,
    ),
    ("min(x1, x2) + max(v, 0)", lambda p: min(p["x1"], p["x2"]) + max(p["v"], 0)),
    ("atan2(x2, x1)", lambda p: math.atan2(p["x2"], p["x1"])),
    ("pi * t", lambda p: math.pi * p["t"]),
    ("where(0 < x1 < 1, 1, 0)", lambda p: 1 if 0 < p["x1"] < 1 else 0),
    (
        "where(x1 > 0 and x2 < 0, x1, x2)",
        lambda p: p["x1"] if p["x1"] > 0 and p["x2"] < 0 else p["x2"],
    ),
    (
        "where(not x1 <= 0 or v >= 1, 1.5, -2)",
        lambda p: 1.5 if (not p["x1"] <= 0) or p["v"] >= 1 else -2,
    ),
    (
        "where(x1 > where(x2 > 0, 1, 0), x1, 0)",
        lambda p: p["x1"] if p["x1"] > (1 if p["x2"] > 0 else 0) else 0,
    ),
    ("+x1 - -x2", lambda p: p["x1"] - (-p["x2"])),
    ("1_000 * x1 + 0x10", lambda p: 1000 * p["x1"] + 16),
    ("(x1 + x2) * (x1 - x2)", lambda p: (p["x1"] + p["x2"]) * (p["x1"] - p["x2"])),
    ("x1 * (x2 * v)", lambda p: p["x1"] * (p["x2"] * p["v"])),
    ("  x1 + 1  ", lambda p: p["x1"] + 1),
    ("(x1 +\n x2)", lambda p: p["x1"] + p["x2"]),
    ("sin(x1)  # a comment", lambda p: math.sin(p["x1"])),
    ("1/3 + x1", lambda p: 1 / 3 + p["x1"]),
    ("10**18 * x1", lambda p: 10**18 * p["x1"]),
    ("b*a**2 - (b*a)**2", lambda p: p["b"] * p["a"] ** 2 - (p["b"] * p["a"]) ** 2),
]

# (expression, a token the message must contain)
REFUSED: list[tuple[str, str]] = [
    ("__import__('os').system('x')", "'__import__' is not allowed"),
    ('__import__("os").system("x")', "__import__"),
    ("x1.__class__", "__class__"),
    ("().__class__.__bases__", "()"),
    ("eval('1')", "'eval'"),
    ("exec('1')", "'exec'"),
    ("open('f')", "'open'"),
    ("print(x1)", "'print'"),
    ("getattr(x1, 'real')", "'getattr'"),
    ("lambda: 1", "lambda"),
    ("[x for x in ()]", "for"),
    ("x1[0]", "["),
    ('f"{x1}"', "{x1}"),
    ("sin(x1, x2)", "sin() takes 1 argument, got 2"),
    ("min(x1)", "min() takes 2 arguments, got 1"),
    ("where(x1, 1)", "where() takes 3 arguments"),
    ("sin(x=1)", "'x='"),
    ("sin(*[x1])", "*"),
    ("sin(**{})", "**"),
    ("x1 == 1", "'=='"),
    ("x1 < 1", "'<'"),
    ("where(x1 > 0, x1 < 1, 0)", "'<'"),
    ("where(x1 == 0, 1, 2)", "'=='"),
    ("where(x1 != 0, 1, 2)", "'!='"),
    ("where(x1, 1, 2)", "the condition 'x1'"),
    ("x1 is None", "'is'"),
    ("x1 in ()", "'in'"),
    ("x1 and x2", "'and'"),
    ("not x1", "'not'"),
    ("True", "True"),
    ("None", "None"),
    ("'a'", "'a'"),
    ("b'x'", "b'x'"),
    ("...", "..."),
    ("1j", "1j"),
    ("x1 // 2", "'//'"),
    ("x1 % 2", "'%'"),
    ("x1 @ x2", "'@'"),
    ("x1 & x2", "'&'"),
    ("x1 | x2", "'|'"),
    ("x1 ^ 2", "'^'"),
    ("x1 << 2", "'<<'"),
    ("~x1", "'~'"),
    ("x1 if x1 else 0", "if"),
    ("(x := 1)", ":="),
    ("*x1", "'*'"),
    ("x1 + q", "unknown name 'q'"),
    ("_x + 1", "'_x'"),
    ("__builtins__", "'__builtins__'"),
    ("sin", "'sin' is a function"),
    ("x1(2)", "'x1' is not a function"),
    ("sin(x1)(2)", "calling 'sin(x1)'"),
    ("x1.real", "real"),
    ("{}", "{}"),
    ("{1: 2}", "{1: 2}"),
    ("(x1, x2)", "(x1, x2)"),
    ("await x1", "await"),
    ("10**100", "10**100"),
    ("1/0", "1/0"),
    ("x1**5000", "5000"),
    ("1e999", "1e999"),
    ("x1 +", "syntax error at column 4"),
    ("x1 +\n x2", "syntax error"),
    ("sin(x1", "syntax error"),
    ("", "empty"),
    ("   ", "empty"),
    ("x" * (MAX_LENGTH + 1), str(MAX_LENGTH)),
    ("-" * 300 + "x1", "nested too deeply"),
    ("(" * 300 + "x1" + ")" * 300, "syntax error"),
    ("+".join(["x1"] * 400), "nested too deeply"),
    ("x1\0", "NUL"),
]


def _python_fn(e: Expr) -> Callable[[P], float]:
    """Run the generated code in plain Python (the test's own exec of generated code)."""
    code = e.code({n: f"p[{n!r}]" for n in e.names})
    namespace: dict[str, object] = {"math": math}
    exec(f"def fn(p):\n    return {code}\n", namespace)  # generated code, in the test only
    return namespace["fn"]  # type: ignore[return-value]


def _symbols() -> dict[str, sympy.Symbol]:
    return {n: sympy.Symbol(n, real=True) for n in [*NAMES, "t"]}


def test_tables_are_large_enough():
    assert len(ACCEPTED) >= 25
    assert len(REFUSED) >= 25


@pytest.mark.parametrize(("src", "expected"), ACCEPTED, ids=[s for s, _ in ACCEPTED])
def test_accepted(src: str, expected: Callable[[P], float]):
    e = parse(src, NAMES, FIELD)
    assert e.source == src and e.field == FIELD
    want = expected(POINT)
    # the generated code gives exactly the hand-written Python value
    got = _python_fn(e)(POINT)
    assert got == want
    # the sympy expression agrees numerically
    sym = _symbols()
    value = e.to_sympy(sym).subs({sym[n]: sympy.Float(x) for n, x in POINT.items()})
    assert float(value) == pytest.approx(want, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize(("src", "token"), REFUSED, ids=[repr(s[:30]) for s, _ in REFUSED])
def test_refused(src: str, token: str):
    with pytest.raises(ExprError) as info:
        parse(src, NAMES, FIELD)
    msg = str(info.value)
    assert isinstance(info.value, ValueError)
    assert "\n" not in msg and "\r" not in msg
    assert msg.startswith(FIELD + ": ")
    assert token in msg, msg
    assert len(msg) < 1000


def test_unknown_name_message_lists_declared_names():
    with pytest.raises(ExprError) as info:
        parse("x1 + q", ["x1", "x2", "v", "a", "b"], "plant.f[0]")
    assert str(info.value) == (
        "plant.f[0]: 'x1 + q': unknown name 'q' (declared: x1, x2, v, a, b; also t, pi)"
    )


def test_forbidden_function_message_lists_what_is_allowed():
    with pytest.raises(ExprError) as info:
        parse('__import__("os").system("x")', ["x1", "x2", "v", "a", "b"], "plant.f[1]")
    msg = str(info.value)
    assert msg.startswith("plant.f[1]: '__import__(\"os\").system(\"x\")': '__import__' is not")
    assert "functions: " + ", ".join(FUNCTIONS) in msg
    assert "names: x1, x2, v, a, b, t, pi" in msg


def test_syntax_error_column():
    with pytest.raises(ExprError) as info:
        parse("x1 +", ["x1"], "plant.f[0]")
    assert str(info.value).startswith("plant.f[0]: 'x1 +': syntax error at column 4")


def test_names_collected():
    e = parse("x1 + pi*t + 0*a", NAMES, FIELD)
    assert e.names == frozenset({"x1", "t", "a"})
    assert parse("pi", NAMES, FIELD).names == frozenset()
    assert isinstance(e.tree, ast.expr)


def test_numbers_accepted_as_source():
    assert parse(0, NAMES, FIELD).code({}) == "0"
    assert parse(-1.5, NAMES, FIELD).code({}) == "(-1.5)"
    with pytest.raises(ExprError):
        parse(True, NAMES, FIELD)  # type: ignore[arg-type]


def test_nested_sign_code_stays_linear():
    depth = 12
    e = parse("sign(" * depth + "x1 - 0.25" + ")" * depth, NAMES, FIELD)
    code = e.code({"x1": "x"})
    assert len(code) < 100 * depth  # not 3**depth copies of the argument
    namespace: dict[str, object] = {"math": math}
    exec(f"def fn(x):\n    return {code}\n", namespace)  # generated code, in the test only
    fn = namespace["fn"]
    values = [fn(x) for x in (-1e300, -1.0, 0.25, 0.25 + 2**-54, 1e300)]  # type: ignore[operator]
    assert values == [-1.0, -1.0, 0.0, 1.0, 1.0]
    assert math.isnan(fn(math.nan))  # type: ignore[operator]
    # absurd nesting: a one-line refusal, never a RecursionError
    deep = parse("sign(" * 90 + "x1 - 0.25" + ")" * 90, NAMES, FIELD)
    with pytest.raises(ExprError) as info:
        deep.code({"x1": "x"})
    assert "\n" not in str(info.value) and FIELD in str(info.value)


def test_code_needs_every_name():
    e = parse("x1 + x2", NAMES, FIELD)
    with pytest.raises(ExprError, match="'x2'"):
        e.code({"x1": "x[0]"})
    with pytest.raises(ExprError, match="'x1'"):
        e.to_sympy({"x2": sympy.Symbol("x2")})


def test_code_literals():
    e = parse("pi*x1 + 0.1 - 2", NAMES, FIELD)
    assert e.code({"x1": "x"}) == f"({math.pi!r} * x + 0.1 - 2)"
    assert parse("-k*x1", NAMES, FIELD).code({"k": "k", "x1": "x"}) == "(-k * x)"
    # a rename that is itself an operation stays grouped
    assert parse("2*x1", NAMES, FIELD).code({"x1": "y + z"}) == "(2 * (y + z))"


def test_to_sympy_nodes():
    sym = _symbols()
    x1, x2 = sym["x1"], sym["x2"]
    e = parse("where(0 < x1 < 1, abs(x2), sign(x1)) + min(x1, x2) + 0.1", NAMES, FIELD)
    s = e.to_sympy(sym)
    want = (
        sympy.Piecewise((sympy.Abs(x2), sympy.And(0 < x1, x1 < 1)), (sympy.sign(x1), True))
        + sympy.Min(x1, x2)
        + sympy.Float(0.1)
    )
    assert s == want
    assert parse("pi", NAMES, FIELD).to_sympy(sym) is sympy.pi
    f = parse("0.1", NAMES, FIELD).to_sympy(sym)
    assert isinstance(f, sympy.Float) and float(f) == 0.1  # the exact double
    assert parse("1/3", NAMES, FIELD).to_sympy(sym) == sympy.Rational(1, 3)


def test_to_sympy_refusal_is_one_line():
    with pytest.raises(ExprError) as info:
        parse("where(sqrt(-1) < 1, 1, 0)", NAMES, FIELD).to_sympy(_symbols())
    assert "\n" not in str(info.value) and FIELD in str(info.value)


# ------------------------------------------------------------------------------------------
# check_name
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["x1", "E_amp", "K", "MgL", "u_2", "x1_1", "sin2", "tt"])
def test_check_name_accepts(name: str):
    check_name(name, "plant.params")


@pytest.mark.parametrize(
    ("name", "token"),
    [
        ("", "''"),
        ("1x", "'1x'"),
        ("_x", "'_x'"),
        ("x-1", "'x-1'"),
        ("x 1", "'x 1'"),
        ("é", "'é'"),
        ("lambda", "keyword"),
        ("None", "keyword"),
        ("t", "time"),
        ("pi", "constant"),
        ("sin", "function"),
        ("where", "function"),
        ("x\n1", "'x\\n1'"),
        (3, "int"),
    ],
)
def test_check_name_refuses(name: str, token: str):
    with pytest.raises(ExprError) as info:
        check_name(name, "plant.states[1]")
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith("plant.states[1]: ")
    assert token in msg, msg


# ------------------------------------------------------------------------------------------
# compiled code: the same syntax tree, hence bit-identical to the hand-written code
# ------------------------------------------------------------------------------------------

RENAME = {
    "x1": "x[0]",
    "x2": "x[1]",
    "v": "v",
    "a": "a",
    "b": "b",
    "k": "k",
    "c": "c",
    "m": "m",
    "E_amp": "pp[3]",
    "E_omega": "pp[4]",
    "t": "t",
}
SIGN_X2 = "(1.0 if x[1] > 0 else -1.0 if x[1] < 0 else x[1] * 0.0)"
COMPILED: list[tuple[str, str]] = [
    (
        "(-k*x1 - c*x2 + v)/m + E_amp*sin(E_omega*t)",
        "(-k * x[0] - c * x[1] + v) / m + pp[3] * math.sin(pp[4] * t)",
    ),
    ("-a*x1 + x2 + 0.1*sin(x2)", "-a * x[0] + x[1] + 0.1 * math.sin(x[1])"),
    ("where(x1 > 0, x1**2, -x1)", "x[0] ** 2 if x[0] > 0 else -x[0]"),
    (
        "sign(x2)*abs(x1) + min(x1, x2) - max(x1, 0.5) + atan2(x1, x2)",
        f"{SIGN_X2} * abs(x[0]) + min(x[0], x[1]) - max(x[0], 0.5) + math.atan2(x[0], x[1])",
    ),
    ("sign(x1 - x2) * a", "(1.0 if x[0] - x[1] > 0 else -1.0 if x[0] - x[1] < 0 else"
     " (x[0] - x[1]) * 0.0) * a"),
    (
        "sign(sin(x1)*cos(x2) - exp(-t)*tanh(x1 - x2)*atan2(x1, x2) + log(1 + x1**2)) * a",
        "min(max(min(max(min(max(math.sin(x[0]) * math.cos(x[1]) - math.exp(-t)"
        " * math.tanh(x[0] - x[1]) * math.atan2(x[0], x[1]) + math.log(1 + x[0] ** 2), -1.0),"
        " 1.0) * 1e300, -1.0), 1.0) * 1e300, -1.0), 1.0) * a",
    ),
    (
        "x1**3/(1 + x2**2) + exp(-t)*tanh(x1) + sqrt(abs(x2)) - log(1 + x1**2)"
        " + cos(pi*t)*tan(x2/4)",
        "x[0] ** 3 / (1 + x[1] ** 2) + math.exp(-t) * math.tanh(x[0]) + math.sqrt(abs(x[1]))"
        " - math.log(1 + x[0] ** 2) + math.cos(3.141592653589793 * t) * math.tan(x[1] / 4)",
    ),
    (
        "where(0 < x1 < 1 and not x2 > 0, x1*x2, x1 - x2) + where(x1 >= b or v <= a, a, b)",
        "(x[0] * x[1] if 0 < x[0] < 1 and (not x[1] > 0) else x[0] - x[1])"
        " + (a if x[0] >= b or v <= a else b)",
    ),
    ("(x1 - (x2 - v))*(a/(b/k))", "(x[0] - (x[1] - v)) * (a / (b / k))"),
    ("x1 - x2 - v + a*b*k", "x[0] - x[1] - v + a * b * k"),
]


def _import(path: Path, name: str):
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def test_code_has_the_hand_written_syntax_tree():
    for src, hand in COMPILED:
        code = parse(src, NAMES, FIELD).code(RENAME)
        assert ast.dump(ast.parse(code, mode="eval")) == ast.dump(ast.parse(hand, mode="eval"))


def test_code_compiles_with_numba_bit_identical(tmp_path: Path):
    lines = ["import math", "import numba", ""]
    for i, (src, hand) in enumerate(COMPILED):
        code = parse(src, NAMES, FIELD).code(RENAME)
        for kind, body in (("gen", code), ("hand", hand)):
            lines += [
                f"def {kind}{i}(x, pp, v, a, b, k, c, m, t):",
                f"    return {body}",
                f"{kind}{i}_nb = numba.njit({kind}{i})",
                "",
            ]
    path = tmp_path / "dynsurf_test_generated_expr.py"
    path.write_text("\n".join(lines))
    mod = _import(path, "dynsurf_test_generated_expr")
    rng = np.random.default_rng(7)
    for i, (src, _) in enumerate(COMPILED):
        for _ in range(25):
            x = rng.uniform(-2.0, 2.0, 2)
            pp = rng.uniform(0.5, 2.0, 5)
            args = (x, pp, *rng.uniform(-2.0, 2.0, 5), 0.3, rng.uniform(0.0, 5.0))
            hand_py = getattr(mod, f"hand{i}")(*args)
            gen_py = getattr(mod, f"gen{i}")(*args)
            gen_nb = getattr(mod, f"gen{i}_nb")(*args)
            hand_nb = getattr(mod, f"hand{i}_nb")(*args)
            assert gen_py == hand_py
            assert gen_nb == hand_nb
            if "**" in src:
                # numba multiplies out integer powers, CPython calls pow(): last-bit changes
                assert gen_nb == pytest.approx(hand_py, rel=1e-14, abs=1e-300)
            else:  # same operations, same libm
                assert gen_nb == hand_py


# ------------------------------------------------------------------------------------------
# printing derived sympy expressions
# ------------------------------------------------------------------------------------------


def _derived() -> tuple[list[sympy.Expr], list[sympy.Symbol]]:
    x1, x2, t = (sympy.Symbol(n, real=True) for n in ("x1", "x2", "t"))
    k = sympy.Symbol("k", positive=True)
    sym = {"x1": x1, "x2": x2, "t": t, "k": k}
    names = ["x1", "x2", "k"]

    def ex(src: str) -> sympy.Expr:
        return parse(src, names, "test").to_sympy(sym)

    exprs = [
        sympy.diff(ex("(-k*x1 - 2*x2)/3 + 0.1*sin(3*t)*x1**2"), x1),
        sympy.diff(ex("x1*exp(-x2**2/2)*cos(pi*t)"), x2, 2),
        sympy.diff(ex("abs(x1)*x2 + sign(x2)*x1**2"), x1),
        sympy.diff(ex("sign(x1)*x1**3"), x1),  # contains DiracDelta
        sympy.diff(ex("where(x1 > 0, x1**3, -x1) + where(0 < x2 < 1 and x1 < 0, x2, 0)"), x1),
        sympy.diff(ex("min(x1, x2) + max(x1, 2*x2)"), x1),  # Heaviside
        sympy.diff(ex("atan2(x2, x1) + tanh(x1*x2) + tan(x1/5)"), x1),
        sympy.diff(ex("sqrt(1 + x1**2) + log(2 + x2**2) + 1/sqrt(1 + x2**2)"), x2),
        sympy.diff(ex("abs(x1)**1.5 + x2**2/k + x1/2 - 1/3"), x1),
        sympy.Rational(1, 3) * x1 - sympy.Rational(5, 7) * x2**-2 + sympy.pi * t + sympy.E,
        sympy.sinh(x1) * sympy.cosh(x2) + sympy.atan(x1) + sympy.sec(x2) - sympy.cot(x1 + 3),
    ]
    return exprs, [x1, x2, t, k]


def test_sympy_code_matches_lambdify(tmp_path: Path):
    exprs, symbols = _derived()
    rename = {"x1": "x1", "x2": "x2", "t": "t", "k": "k"}
    lines = ["import math", "import numba", ""]
    for i, e in enumerate(exprs):
        code = sympy_code(e, rename)
        lines += ["@numba.njit", f"def f{i}(x1, x2, t, k):", f"    return {code}", ""]
    path = tmp_path / "dynsurf_test_sympy_code.py"
    path.write_text("\n".join(lines))
    mod = _import(path, "dynsurf_test_sympy_code")
    rng = np.random.default_rng(11)
    checked = 0
    for i, e in enumerate(exprs):
        reference = e.replace(lambda a: isinstance(a, sympy.DiracDelta), lambda a: sympy.S.Zero)
        ref = sympy.lambdify(symbols, reference, modules="numpy")
        for _ in range(40):
            x1, x2 = rng.uniform(-1.5, 1.5, 2)
            t, k = rng.uniform(0.0, 3.0), rng.uniform(0.5, 2.0)
            want = float(ref(x1, x2, t, k))
            got = getattr(mod, f"f{i}")(x1, x2, t, k)
            assert got == pytest.approx(want, rel=1e-14, abs=1e-14), (i, e)
            checked += 1
    assert checked == 40 * len(exprs)


def test_sympy_code_vocabulary():
    x = sympy.Symbol("x", real=True)
    ren = {"x": "x[0]"}
    assert sympy_code(sympy.Rational(1, 2) * x, ren) == "(0.5 * x[0])"
    assert sympy_code(x**2, ren) == "(x[0] ** 2)"
    assert sympy_code(sympy.pi * x, ren) == f"({math.pi!r} * x[0])"
    assert sympy_code(sympy.Heaviside(x), ren) == "(1.0 if x[0] > 0 else 0.0)"
    assert sympy_code(sympy.DiracDelta(x), ren) == "0.0"
    assert sympy_code(sympy.sqrt(x), ren) == "math.sqrt(x[0])"
    assert sympy_code(1 / x, ren) == "(1.0 / x[0])"
    pw = sympy.Piecewise((x, x > 0), (-x, True))
    assert sympy_code(pw, ren) == "(x[0] if x[0] > 0 else -x[0])"
    with pytest.raises(ExprError, match="'x'"):
        sympy_code(x, {})
    with pytest.raises(ExprError):
        sympy_code(sympy.I * x, ren)
    with pytest.raises(ExprError, match="gamma"):
        sympy_code(sympy.gamma(x), ren)
