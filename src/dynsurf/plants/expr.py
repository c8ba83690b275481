"""A whitelisted expression language for plant equations, parsed without executing anything.

Users write plant equations as strings, e.g. ``"-a*x1 + x2 + 0.1*sin(x2)"``,
``"(-k*x1 - c*x2 + v)/m + E_amp*sin(E_omega*t)"`` or ``"where(x1 > 0, x1**2, -x1)"``.
:func:`parse` reads them with ``ast.parse(..., mode="eval")`` and walks the tree against a
strict whitelist; nothing is ever evaluated (no ``eval``/``exec``/``compile`` of user text and
no ``sympy.sympify``/``parse_expr`` of raw strings).  Accepted:

* numbers: ``int`` and finite ``float`` literals (integer arithmetic must fit in 64 bits);
* names: the names declared by the caller, the time ``t`` and the constant ``pi``;
* ``+ - * / **``, unary ``-`` and ``+``, parentheses;
* calls by plain name, positional arguments only, exact arity, of :data:`FUNCTIONS`;
* comparisons ``< <= > >=`` (chains such as ``0 < x1 < 1`` included) and ``and``/``or``/
  ``not``, only inside the condition (first argument) of ``where(cond, a, b)``.

Everything else is refused with an :class:`ExprError` whose text is one line naming the field,
the expression, the first offending token (in source order) and what is allowed.

A validated :class:`Expr` turns into numba-compilable source (:meth:`Expr.code`: the user's
operation order and grouping exactly) or a sympy expression (:meth:`Expr.to_sympy`);
:func:`sympy_code` prints derived sympy expressions as numba-compilable source.
"""

from __future__ import annotations

import ast
import keyword
import math
import re
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import sympy

__all__ = [
    "FUNCTIONS",
    "MAX_DEPTH",
    "MAX_EXPONENT",
    "MAX_LENGTH",
    "Expr",
    "ExprError",
    "check_name",
    "parse",
    "sympy_code",
]

#: The callable functions and their exact arities.
FUNCTIONS: dict[str, int] = {
    "sin": 1,
    "cos": 1,
    "tan": 1,
    "tanh": 1,
    "exp": 1,
    "log": 1,
    "sqrt": 1,
    "abs": 1,
    "sign": 1,
    "min": 2,
    "max": 2,
    "atan2": 2,
    "where": 3,
}

#: The time variable, always available.
TIME = "t"
#: Constants always available (emitted as float literals).
CONSTANTS: dict[str, float] = {"pi": math.pi}
#: Longest accepted expression, in characters.
MAX_LENGTH = 10_000
#: Deepest accepted syntax tree (levels of nodes).
MAX_DEPTH = 200
#: Largest accepted magnitude of a constant exponent (``x**2000`` would make symbolic work
#: explode; no plant needs it).
MAX_EXPONENT = 1024

_INT64_MAX = 2**63 - 1
_NAME_RE = re.compile(r"[A-Za-z][A-Za-z0-9_]*")
_MATH_FUNCS = {"sin", "cos", "tan", "tanh", "exp", "log", "sqrt", "atan2"}
_BUILTIN_FUNCS = {"abs", "min", "max"}

_BINOPS: dict[type, str] = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**"}
_BAD_BINOPS: dict[type, str] = {
    ast.FloorDiv: "//",
    ast.Mod: "%",
    ast.MatMult: "@",
    ast.BitAnd: "&",
    ast.BitOr: "|",
    ast.BitXor: "^",
    ast.LShift: "<<",
    ast.RShift: ">>",
}
_CMPOPS: dict[type, str] = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">="}
_BAD_CMPOPS: dict[type, str] = {
    ast.Eq: "==",
    ast.NotEq: "!=",
    ast.Is: "is",
    ast.IsNot: "is not",
    ast.In: "in",
    ast.NotIn: "not in",
}
_NODE_WORDS: dict[type, str] = {
    ast.Lambda: "lambda expression",
    ast.NamedExpr: "assignment expression (:=)",
    ast.ListComp: "list comprehension",
    ast.SetComp: "set comprehension",
    ast.DictComp: "dict comprehension",
    ast.GeneratorExp: "generator expression",
    ast.Tuple: "tuple",
    ast.List: "list",
    ast.Set: "set",
    ast.Dict: "dict",
    ast.JoinedStr: "f-string",
    ast.FormattedValue: "f-string",
    ast.Await: "await expression",
    ast.Yield: "yield expression",
    ast.YieldFrom: "yield expression",
    ast.Slice: "slice",
}

_OPERATORS_TEXT = "operators: + - * / **, unary - +"
_COMPARISONS_TEXT = "comparisons: < <= > >=, with and/or/not, only in the condition of where"


class ExprError(ValueError):
    """An expression (or a declared name) that is not accepted; the text is one line."""

    def __init__(self, message: str) -> None:
        super().__init__(_one_line(message))


def _one_line(text: str) -> str:
    return text.replace("\r", "\\r").replace("\n", "\\n")


def _quote(text: str, limit: int = 60) -> str:
    """``repr`` of ``text`` (so one line), shortened to about ``limit`` characters."""
    if len(text) > limit:
        text = text[: limit - 1] + "…"
    return repr(text)


def _fail(field: str, source: str, reason: str) -> ExprError:
    return ExprError(f"{field}: {_quote(source)}: {reason}")


# --------------------------------------------------------------------------------------
# names
# --------------------------------------------------------------------------------------


def check_name(name: str, field: str) -> None:
    """Check a user-declared name (state, input, output or parameter).

    Parameters
    ----------
    name : str
        The name to check: ``[A-Za-z][A-Za-z0-9_]*``, not a Python keyword, not ``t``, ``pi``
        nor a function name of :data:`FUNCTIONS`.
    field : str
        Where the name was declared (e.g. ``"plant.states[0]"``), for the message.

    Raises
    ------
    ExprError
        With a one-line message naming ``field`` when the name is not acceptable.
    """
    if not isinstance(name, str):
        raise ExprError(f"{field}: a name must be a string, got {type(name).__name__}")
    if not _NAME_RE.fullmatch(name):
        raise ExprError(
            f"{field}: {_quote(name)} is not a valid name "
            "(a letter, then letters, digits or '_')"
        )
    if keyword.iskeyword(name):
        raise ExprError(f"{field}: {name!r} is a Python keyword and cannot be a name")
    if name == TIME:
        raise ExprError(f"{field}: {name!r} is reserved for the time")
    if name in CONSTANTS:
        raise ExprError(f"{field}: {name!r} is reserved for the constant {name}")
    if name in FUNCTIONS:
        raise ExprError(f"{field}: {name!r} is the name of a function and cannot be a name")


# --------------------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------------------

Pos = tuple[int, int]
Number = int | float


def _start(node: ast.AST) -> Pos:
    return (getattr(node, "lineno", 0), getattr(node, "col_offset", 0))


def _end(node: ast.AST) -> Pos:
    return (getattr(node, "end_lineno", 0) or 0, getattr(node, "end_col_offset", 0) or 0)


class _Validator:
    """Walks a parsed tree against the whitelist, recording every offence with its position.

    The offence reported is the first in source order, so ``__import__('os').system('x')``
    is refused for ``__import__``.  Recursion is safe: the depth was bounded before.
    """

    def __init__(self, source: str, declared: tuple[str, ...]) -> None:
        self.source = source
        self.declared = declared
        self.known = frozenset(declared) | {TIME}
        self.offences: list[tuple[Pos, str]] = []
        self.used: set[str] = set()

    # -- messages -----------------------------------------------------------------------

    def seg(self, node: ast.AST, limit: int = 40) -> str:
        text = ast.get_source_segment(self.source, node) or type(node).__name__
        return _quote(text, limit)

    def names_text(self) -> str:
        return ", ".join((*(n for n in self.declared if n != TIME), TIME, *CONSTANTS))

    def declared_text(self) -> str:
        declared = ", ".join(n for n in self.declared if n != TIME) or "none"
        return f"declared: {declared}; also {TIME}, {', '.join(CONSTANTS)}"

    def functions_text(self) -> str:
        return f"functions: {', '.join(FUNCTIONS)}; names: {self.names_text()}"

    def allowed_text(self) -> str:
        return (
            f"allowed: numbers, names {self.names_text()}, {_OPERATORS_TEXT}, "
            f"calls of {', '.join(FUNCTIONS)}"
        )

    def offend(self, pos: Pos, reason: str) -> None:
        self.offences.append((pos, reason))

    # -- numeric context ----------------------------------------------------------------

    def value(self, node: ast.AST) -> Number | None:
        """Validate a numeric expression; return its value when it is a constant."""
        if isinstance(node, ast.Constant):
            return self.constant(node)
        if isinstance(node, ast.Name):
            self.name(node)
            return None
        if isinstance(node, ast.BinOp):
            return self.binop(node)
        if isinstance(node, ast.UnaryOp):
            return self.unaryop(node)
        if isinstance(node, ast.Call):
            self.call(node)
            return None
        if isinstance(node, ast.Compare):
            self.compare(node, in_condition=False)
            return None
        if isinstance(node, ast.BoolOp):
            word = "and" if isinstance(node.op, ast.And) else "or"
            self.offend(
                _end(node.values[0]),
                f"{word!r} is only allowed in the condition (first argument) of "
                "where(cond, a, b)",
            )
            for v in node.values:
                self.value(v)
            return None
        if isinstance(node, ast.Attribute):
            self.value(node.value)
            line, col = _end(node)
            self.offend(
                (line, col - len(node.attr)),
                f"attribute access '.{node.attr}' is not allowed ({self.allowed_text()})",
            )
            return None
        if isinstance(node, ast.Subscript):
            self.value(node.value)
            self.offend(
                _end(node.value),
                f"indexing '[' in {self.seg(node)} is not allowed ({self.allowed_text()})",
            )
            return None
        if isinstance(node, ast.Starred):
            self.offend(_start(node), f"unpacking {self.seg(node)} ('*') is not allowed")
            return None
        if isinstance(node, ast.IfExp):
            self.offend(
                _start(node),
                f"conditional expression {self.seg(node)} ('if'/'else') is not allowed; "
                "write where(cond, a, b)",
            )
            return None
        word = _NODE_WORDS.get(type(node), type(node).__name__)
        self.offend(_start(node), f"{word} {self.seg(node)} is not allowed ({self.allowed_text()})")
        return None

    def constant(self, node: ast.Constant) -> Number | None:
        v = node.value
        if isinstance(v, bool) or v is None or v is Ellipsis:
            self.offend(
                _start(node), f"{self.seg(node)} is not allowed (numbers only: int or float)"
            )
            return None
        if isinstance(v, int):
            if abs(v) > _INT64_MAX:
                self.offend(
                    _start(node),
                    f"integer {self.seg(node)} does not fit in 64 bits; write it as a float",
                )
                return None
            return v
        if isinstance(v, float):
            if not math.isfinite(v):
                self.offend(_start(node), f"number {self.seg(node)} is not finite")
                return None
            return v
        kind = {complex: "complex number", str: "string", bytes: "bytes"}.get(type(v), "constant")
        self.offend(
            _start(node), f"{kind} {self.seg(node)} is not allowed (numbers only: int or float)"
        )
        return None

    def name(self, node: ast.Name) -> None:
        n = node.id
        if n in CONSTANTS:
            pass
        elif n in self.known:
            self.used.add(n)
        elif n.startswith("_"):
            self.offend(
                _start(node),
                f"{n!r} is not allowed: names starting with '_' are reserved "
                f"({self.declared_text()})",
            )
        elif n in FUNCTIONS:
            self.offend(_start(node), f"{n!r} is a function: call it as {n}(...)")
        else:
            self.offend(_start(node), f"unknown name {n!r} ({self.declared_text()})")

    def binop(self, node: ast.BinOp) -> Number | None:
        left = self.value(node.left)
        right = self.value(node.right)
        op = type(node.op)
        if op not in _BINOPS:
            sym = _BAD_BINOPS.get(op, op.__name__)
            hint = "; use ** for powers" if op is ast.BitXor else ""
            self.offend(
                _end(node.left), f"operator {sym!r} is not allowed ({_OPERATORS_TEXT}){hint}"
            )
            return None
        if op is ast.Pow and right is not None and abs(right) > MAX_EXPONENT:
            self.offend(
                _end(node.left),
                f"exponent {self.seg(node.right)} is too large in {self.seg(node)} "
                f"(at most {MAX_EXPONENT} in magnitude)",
            )
            return None
        if left is None or right is None:
            return None
        return self.fold(node, op, left, right)

    def fold(self, node: ast.BinOp, op: type, a: Number, b: Number) -> Number | None:
        """Constant-fold with Python's semantics, refusing what would not compile or run."""
        if op is ast.Div and b == 0:
            self.offend(_end(node.left), f"division by zero in {self.seg(node)}")
            return None
        if op is ast.Pow and a == 0 and b < 0:
            self.offend(_end(node.left), f"zero to a negative power in {self.seg(node)}")
            return None
        both_int = isinstance(a, int) and isinstance(b, int)
        if both_int and op is ast.Pow and b > 0 and abs(a) > 1 and b > 63:
            value: Number | None = None
        else:
            try:
                value = _ARITH[op](a, b)
            except (OverflowError, ZeroDivisionError, ValueError):
                return None
            if isinstance(value, complex):
                return None
        if both_int and (value is None or (isinstance(value, int) and abs(value) > _INT64_MAX)):
            self.offend(
                _end(node.left),
                f"integer arithmetic {self.seg(node)} overflows 64 bits; write a float "
                "(e.g. 10.0 instead of 10)",
            )
            return None
        return value

    def unaryop(self, node: ast.UnaryOp) -> Number | None:
        if isinstance(node.op, ast.USub | ast.UAdd):
            v = self.value(node.operand)
            if v is None:
                return None
            return -v if isinstance(node.op, ast.USub) else v
        if isinstance(node.op, ast.Not):
            self.offend(
                _start(node),
                "'not' is only allowed in the condition (first argument) of where(cond, a, b)",
            )
        else:
            self.offend(_start(node), f"operator '~' is not allowed ({_OPERATORS_TEXT})")
        self.value(node.operand)
        return None

    def call(self, node: ast.Call) -> None:
        func = node.func
        fname: str | None = None
        if not isinstance(func, ast.Name):
            self.value(func)
            self.offend(
                _end(func), f"calling {self.seg(func)} is not allowed ({self.functions_text()})"
            )
        elif func.id not in FUNCTIONS:
            if func.id in self.known or func.id in CONSTANTS:
                self.offend(
                    _start(func), f"{func.id!r} is not a function ({self.functions_text()})"
                )
            else:
                self.offend(_start(func), f"{func.id!r} is not allowed ({self.functions_text()})")
        else:
            fname = func.id
            arity = FUNCTIONS[fname]
            unpacking = node.keywords or any(isinstance(a, ast.Starred) for a in node.args)
            if len(node.args) != arity and not unpacking:
                plural = "argument" if arity == 1 else "arguments"
                what = " (cond, a, b)" if fname == "where" else ""
                self.offend(
                    _start(func),
                    f"{fname}() takes {arity} {plural}{what}, got {len(node.args)}",
                )
        for kw in node.keywords:
            if kw.arg is None:
                self.offend(
                    _start(kw),
                    f"{self.seg(kw)} ('**') is not allowed: functions take positional "
                    "arguments only",
                )
            else:
                self.offend(
                    _start(kw),
                    f"keyword argument '{kw.arg}=' is not allowed: functions take "
                    "positional arguments only",
                )
        for i, arg in enumerate(node.args):
            if fname == "where" and i == 0:
                self.condition(arg)
            else:
                self.value(arg)

    # -- condition context --------------------------------------------------------------

    def condition(self, node: ast.AST) -> None:
        if isinstance(node, ast.Compare):
            self.compare(node, in_condition=True)
        elif isinstance(node, ast.BoolOp):
            for v in node.values:
                self.condition(v)
        elif isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not):
            self.condition(node.operand)
        else:
            self.value(node)
            self.offend(
                _start(node),
                f"the condition {self.seg(node)} of where() must be a comparison "
                f"({_COMPARISONS_TEXT})",
            )

    def compare(self, node: ast.Compare, *, in_condition: bool) -> None:
        self.value(node.left)
        prev: ast.AST = node.left
        for op, right in zip(node.ops, node.comparators, strict=True):
            sym = _CMPOPS.get(type(op))
            if sym is None:
                sym = _BAD_CMPOPS.get(type(op), type(op).__name__)
                self.offend(_end(prev), f"comparison {sym!r} is not allowed ({_COMPARISONS_TEXT})")
            elif not in_condition:
                self.offend(
                    _end(prev),
                    f"comparison {sym!r} is only allowed in the condition (first argument) "
                    "of where(cond, a, b)",
                )
            self.value(right)
            prev = right


_ARITH: dict[type, Callable[[Any, Any], Any]] = {
    ast.Add: lambda a, b: a + b,
    ast.Sub: lambda a, b: a - b,
    ast.Mult: lambda a, b: a * b,
    ast.Div: lambda a, b: a / b,
    ast.Pow: lambda a, b: a**b,
}


def _depth_exceeds(tree: ast.AST, limit: int) -> bool:
    """Whether the tree is deeper than ``limit`` levels (iterative: no recursion)."""
    stack = [(tree, 1)]
    while stack:
        node, depth = stack.pop()
        if depth > limit:
            return True
        stack.extend((child, depth + 1) for child in ast.iter_child_nodes(node))
    return False


def _syntax_message(err: SyntaxError, body: str, line_shift: int, col_shift: int) -> str:
    lines = body.splitlines() or [""]
    lineno = err.lineno if err.lineno and 1 <= err.lineno <= len(lines) else len(lines)
    line = lines[lineno - 1]
    col = err.offset if err.offset and 1 <= err.offset <= len(line) else len(line)
    match = re.match(r"\w+|\S", line[col - 1 :]) if col >= 1 else None
    near = f" near {match.group(0)!r}" if match else " at the end"
    if lineno == 1:
        col += col_shift
    if len(lines) == 1 and line_shift == 0:
        where = f"column {col}"
    else:
        where = f"line {lineno + line_shift}, column {col}"
    return f"syntax error at {where}{near} ({err.msg})"


# --------------------------------------------------------------------------------------
# the parsed expression
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Expr:
    """A validated expression.

    Attributes
    ----------
    source : str
        The text as written by the user.
    field : str
        Where it was written (e.g. ``"plant.f[1]"``), used in messages.
    tree : ast.expr
        The validated syntax tree (the body of the parsed ``ast.Expression``).
    names : frozenset of str
        The declared names and ``"t"`` that occur in it (``"pi"`` is not listed).
    """

    source: str
    field: str
    tree: ast.expr
    names: frozenset[str]

    def code(self, rename: Mapping[str, str]) -> str:
        """Numba-compilable Python source of the expression.

        The source parses to the user's syntax tree with names, ``pi`` and functions
        substituted, node for node, so the operation order and grouping are exactly the
        user's (and compiled code gives bit-identical results to the same expression written
        by hand).  Parentheses are those :func:`ast.unparse` needs, plus one pair around the
        whole result unless it is atomic, so it can be pasted into any context.

        Parameters
        ----------
        rename : Mapping[str, str]
            Source text to emit for every name in :attr:`names` (declared names and ``t``),
            e.g. ``{"x1": "x[0]", "m": "p[0]", "v": "u[0]", "t": "t"}``.  The texts are
            trusted program text (they are parsed, never executed).

        Returns
        -------
        str
            One line of source using ``math.sin``/… (the caller imports :mod:`math`),
            ``abs``, ``min``, ``max``; ``where(c, a, b)`` becomes ``(a if c else b)``,
            ``sign(a)`` ``(1.0 if a > 0 else -1.0 if a < 0 else a * 0.0)`` for a leaf ``a``
            and a chain of clamps and scalings by 1e300 (one evaluation of ``a``, same values)
            otherwise, and ``pi`` the literal ``3.141592653589793``.

        Raises
        ------
        ExprError
            If a name in :attr:`names` has no entry in ``rename`` or an entry is not an
            expression.
        """
        subst = _rename_trees(rename, self.names, self.field)
        try:
            tree = _CodeBuilder(subst).build(self.tree)
        except RecursionError:
            raise ExprError(f"{self.field}: the expression is nested too deeply") from None
        return _unparse(tree, self.field)

    def to_sympy(self, symbols: Mapping[str, sympy.Symbol]) -> sympy.Expr:
        """The expression as a sympy object, built node by node (nothing is parsed).

        Parameters
        ----------
        symbols : Mapping[str, sympy.Symbol]
            A sympy symbol for every name in :attr:`names` (``real=True`` recommended).

        Returns
        -------
        sympy.Expr
            Integers become ``sympy.Integer``, floats ``sympy.Float`` of the exact double,
            ``pi`` ``sympy.pi``, ``where(c, a, b)`` ``Piecewise((a, c), (b, True))``,
            ``abs``/``sign``/``min``/``max`` ``Abs``/``sign``/``Min``/``Max``.

        Raises
        ------
        ExprError
            If a symbol is missing or sympy refuses the construction (e.g. a comparison of
            a complex constant).
        """
        missing = sorted(self.names - set(symbols))
        if missing:
            raise ExprError(
                f"{self.field}: {_quote(self.source)}: no sympy symbol given for "
                f"{', '.join(map(repr, missing))}"
            )
        try:
            return _SympyBuilder(symbols).build(self.tree)
        except ExprError:
            raise
        except Exception as err:  # sympy raises TypeError/ValueError/... on odd input
            raise _fail(
                self.field, self.source, f"cannot build the symbolic expression: {err}"
            ) from None


def parse(source: str, names: Iterable[str], field: str) -> Expr:
    """Parse and validate an expression without evaluating anything.

    Parameters
    ----------
    source : str
        The expression text (an ``int`` or ``float`` is accepted too and read as its
        ``repr``, since TOML writes ``f = ["x2", 0]`` naturally).
    names : Iterable[str]
        The declared names usable in it (states, inputs, parameters, …), in the order
        messages should list them.  ``t`` and ``pi`` are always usable.
    field : str
        Where the expression was written (e.g. ``"plant.f[1]"``), for messages.

    Returns
    -------
    Expr
        The validated expression.

    Raises
    ------
    ExprError
        One line naming ``field``, the expression, the first offending token and what is
        allowed; also for a syntax error, an empty text, a text over :data:`MAX_LENGTH`
        characters or a tree deeper than :data:`MAX_DEPTH`.
    """
    declared = tuple(dict.fromkeys(str(n) for n in names))
    if isinstance(source, bool) or not isinstance(source, str | int | float):
        raise ExprError(f"{field}: expected an expression string, got {type(source).__name__}")
    text = source if isinstance(source, str) else repr(source)
    if len(text) > MAX_LENGTH:
        raise _fail(
            field, text, f"expression is {len(text)} characters long (at most {MAX_LENGTH})"
        )
    if "\0" in text:
        raise _fail(field, text, "the text contains a NUL character")
    body = text.lstrip()
    if not body.strip():
        raise ExprError(f"{field}: {_quote(text)}: empty expression")
    lead = text[: len(text) - len(body)]
    line_shift = lead.count("\n")
    col_shift = len(lead) - (lead.rfind("\n") + 1)
    try:
        tree = ast.parse(body, mode="eval")
    except SyntaxError as err:
        raise _fail(field, text, _syntax_message(err, body, line_shift, col_shift)) from None
    except ValueError as err:  # e.g. NUL characters
        raise _fail(field, text, f"not an expression ({err})") from None
    except (RecursionError, MemoryError):
        raise _fail(field, text, f"nested too deeply (at most {MAX_DEPTH} levels)") from None
    if _depth_exceeds(tree.body, MAX_DEPTH):
        raise _fail(field, text, f"nested too deeply (at most {MAX_DEPTH} levels)")
    checker = _Validator(body, declared)
    try:
        checker.value(tree.body)
    except RecursionError:  # only from a caller already deep in its own stack
        raise _fail(field, text, f"nested too deeply (at most {MAX_DEPTH} levels)") from None
    if checker.offences:
        _, reason = min(checker.offences, key=lambda o: o[0])
        raise _fail(field, text, reason)
    return Expr(source=text, field=field, tree=tree.body, names=frozenset(checker.used))


# --------------------------------------------------------------------------------------
# code generation (validated tree -> Python/numba source)
# --------------------------------------------------------------------------------------


def _rename_trees(
    rename: Mapping[str, str], needed: Iterable[str], field: str
) -> dict[str, ast.expr]:
    out: dict[str, ast.expr] = {}
    for name in needed:
        if name not in rename:
            raise ExprError(f"{field}: no code given for the name {name!r}")
        text = rename[name]
        try:
            out[name] = ast.parse(str(text).strip(), mode="eval").body
        except (SyntaxError, ValueError):
            raise ExprError(
                f"{field}: the code {_quote(str(text))} given for {name!r} is not an expression"
            ) from None
    return out


def _unparse(tree: ast.expr, field: str) -> str:
    """Source of ``tree``, checked to parse back (CPython limits nesting to 200 brackets)."""
    too_deep = ExprError(
        f"{field}: the generated code is nested too deeply for Python; simplify the expression"
    )
    try:
        text = ast.unparse(tree)
        ast.parse(text, mode="eval")
    except (SyntaxError, RecursionError, MemoryError):
        raise too_deep from None
    if isinstance(tree, ast.Name | ast.Call | ast.Subscript | ast.Attribute | ast.Constant):
        return text
    return f"({text})"


def _math(name: str) -> ast.expr:
    return ast.Attribute(value=ast.Name(id="math", ctx=ast.Load()), attr=name, ctx=ast.Load())


def _call(func: ast.expr, *args: ast.expr) -> ast.Call:
    return ast.Call(func=func, args=list(args), keywords=[])


def _cmp(a: ast.expr, op: ast.cmpop, b: ast.expr) -> ast.Compare:
    return ast.Compare(left=a, ops=[op], comparators=[b])


def _num(value: Number) -> ast.expr:
    """A non-negative literal, or unary minus of one (never a negative constant)."""
    if value < 0 or (isinstance(value, float) and math.copysign(1.0, value) < 0):
        return ast.UnaryOp(op=ast.USub(), operand=ast.Constant(-value))
    return ast.Constant(value)


#: Longest argument code ``sign(a)`` repeats (three times); longer ones are evaluated once.
_SIGN_REPEAT_MAX = 80


def _clamp(a: ast.expr) -> ast.expr:
    """``min(max(a, -1.0), 1.0)``."""
    lower = _call(
        ast.Name(id="max", ctx=ast.Load()), a, ast.UnaryOp(op=ast.USub(), operand=ast.Constant(1.0))
    )
    return _call(ast.Name(id="min", ctx=ast.Load()), lower, ast.Constant(1.0))


def _sign_code(a: ast.expr) -> ast.expr:
    """``sign(a)`` inline.

    A short ``a`` (its code at most 80 characters) gives
    ``(1.0 if a > 0 else -1.0 if a < 0 else a * 0.0)``.  A longer one is evaluated once:
    clamped to [-1, 1], scaled by 1e300 and clamped, twice, so that every nonzero ``a`` (down
    to the smallest subnormal, 4.9e-324) reaches ±1 and nothing overflows.  Both forms give
    ±1.0, 0.0 at zero and NaN for NaN; the second keeps the code of nested ``sign`` calls
    from tripling at every level.
    """
    if len(ast.unparse(a)) <= _SIGN_REPEAT_MAX:
        return ast.IfExp(
            test=_cmp(a, ast.Gt(), ast.Constant(0)),
            body=ast.Constant(1.0),
            orelse=ast.IfExp(
                test=_cmp(a, ast.Lt(), ast.Constant(0)),
                body=ast.UnaryOp(op=ast.USub(), operand=ast.Constant(1.0)),
                orelse=ast.BinOp(left=a, op=ast.Mult(), right=ast.Constant(0.0)),
            ),
        )
    out = _clamp(a)
    for _ in range(2):
        out = _clamp(ast.BinOp(left=out, op=ast.Mult(), right=ast.Constant(1e300)))
    return out


class _CodeBuilder:
    def __init__(self, subst: Mapping[str, ast.expr]) -> None:
        self.subst = subst

    def build(self, node: ast.expr) -> ast.expr:
        b = self.build
        if isinstance(node, ast.Constant):
            return ast.Constant(node.value)
        if isinstance(node, ast.Name):
            if node.id in CONSTANTS:
                return ast.Constant(CONSTANTS[node.id])
            return self.subst[node.id]
        if isinstance(node, ast.BinOp):
            return ast.BinOp(left=b(node.left), op=type(node.op)(), right=b(node.right))
        if isinstance(node, ast.UnaryOp):
            return ast.UnaryOp(op=type(node.op)(), operand=b(node.operand))
        if isinstance(node, ast.Compare):
            return ast.Compare(
                left=b(node.left),
                ops=[type(op)() for op in node.ops],
                comparators=[b(c) for c in node.comparators],
            )
        if isinstance(node, ast.BoolOp):
            return ast.BoolOp(op=type(node.op)(), values=[b(v) for v in node.values])
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
            name = node.func.id
            args = [b(a) for a in node.args]
            if name in _MATH_FUNCS:
                return _call(_math(name), *args)
            if name in _BUILTIN_FUNCS:
                return _call(ast.Name(id=name, ctx=ast.Load()), *args)
            if name == "sign":
                return _sign_code(args[0])
            if name == "where":
                return ast.IfExp(test=args[0], body=args[1], orelse=args[2])
        raise AssertionError(f"unvalidated node {ast.dump(node)}")  # pragma: no cover


# --------------------------------------------------------------------------------------
# sympy construction (validated tree -> sympy)
# --------------------------------------------------------------------------------------


class _SympyBuilder:
    def __init__(self, symbols: Mapping[str, Any]) -> None:
        import sympy

        self.sp = sympy
        self.symbols = symbols
        self.funcs: dict[str, Callable[..., Any]] = {
            "sin": sympy.sin,
            "cos": sympy.cos,
            "tan": sympy.tan,
            "tanh": sympy.tanh,
            "exp": sympy.exp,
            "log": sympy.log,
            "sqrt": sympy.sqrt,
            "abs": sympy.Abs,
            "sign": sympy.sign,
            "min": sympy.Min,
            "max": sympy.Max,
            "atan2": sympy.atan2,
        }
        self.cmps: dict[type, Callable[..., Any]] = {
            ast.Lt: sympy.Lt,
            ast.LtE: sympy.Le,
            ast.Gt: sympy.Gt,
            ast.GtE: sympy.Ge,
        }

    def build(self, node: ast.expr) -> Any:
        sp = self.sp
        b = self.build
        if isinstance(node, ast.Constant):
            v = node.value
            return sp.Integer(v) if isinstance(v, int) else sp.Float(v)
        if isinstance(node, ast.Name):
            if node.id == "pi":
                return sp.pi
            return self.symbols[node.id]
        if isinstance(node, ast.BinOp):
            return _ARITH[type(node.op)](b(node.left), b(node.right))
        if isinstance(node, ast.UnaryOp):
            if isinstance(node.op, ast.USub):
                return -b(node.operand)
            if isinstance(node.op, ast.UAdd):
                return b(node.operand)
            return sp.Not(b(node.operand))
        if isinstance(node, ast.Compare):
            terms = [b(node.left), *(b(c) for c in node.comparators)]
            rels = [
                self.cmps[type(op)](terms[i], terms[i + 1]) for i, op in enumerate(node.ops)
            ]
            return rels[0] if len(rels) == 1 else sp.And(*rels)
        if isinstance(node, ast.BoolOp):
            values = [b(v) for v in node.values]
            return sp.And(*values) if isinstance(node.op, ast.And) else sp.Or(*values)
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
            name = node.func.id
            args = [b(a) for a in node.args]
            if name == "where":
                return sp.Piecewise((args[1], args[0]), (args[2], True))
            return self.funcs[name](*args)
        raise AssertionError(f"unvalidated node {ast.dump(node)}")  # pragma: no cover


# --------------------------------------------------------------------------------------
# printing derived sympy expressions
# --------------------------------------------------------------------------------------


def sympy_code(e: sympy.Expr, rename: Mapping[str, str]) -> str:
    """Numba-compilable Python source of a (derived) sympy expression.

    The vocabulary is that of :meth:`Expr.code`: ``math.sin``/… (the caller imports
    :mod:`math`), ``abs``, ``min``, ``max``, conditional expressions.  Specifically:

    * symbols are emitted through ``rename`` (by symbol name);
    * integers stay integers (so ``x**2`` is ``x ** 2``), rationals and other numbers become
      float literals (``1/2`` → ``0.5``, ``pi`` → ``3.141592653589793``), ``oo`` →
      ``math.inf``, ``nan``/``zoo`` → ``math.nan``;
    * ``Piecewise`` → nested conditional expressions (``math.nan`` where no branch holds);
    * ``sign(a)`` → as in :meth:`Expr.code` (``(1.0 if a > 0 else -1.0 if a < 0 else
      a * 0.0)`` for a leaf, a clamp evaluating ``a`` once otherwise);
    * ``Heaviside(a)`` → ``(1.0 if a > 0 else 0.0)``: the value **at 0 is 0.0**, whatever
      the second argument of ``Heaviside``;
    * ``DiracDelta(...)`` → ``0.0``: the distributional parts of derivatives of
      ``abs``/``sign``/``where``/``min``/``max`` are dropped (they vanish except on a
      set of measure zero);
    * powers ``b**(1/2)`` → ``math.sqrt(b)``; factors with negative exponents become a
      denominator.

    Parameters
    ----------
    e : sympy.Expr
        The expression (or a boolean such as a relational).
    rename : Mapping[str, str]
        Source text to emit for each symbol name, e.g. ``{"x1": "x[0]", "m": "p[0]"}``.

    Returns
    -------
    str
        One line of source.

    Raises
    ------
    ExprError
        For a symbol missing from ``rename``, or an object it cannot print (complex
        numbers, unevaluated derivatives, unsupported functions).
    """
    import sympy

    names = sorted(s.name for s in getattr(e, "free_symbols", set()))
    subst = _rename_trees(rename, names, "sympy_code")
    try:
        tree = _SympyPrinter(sympy, subst).build(e)
    except RecursionError:
        raise ExprError("sympy_code: the expression is nested too deeply") from None
    return _unparse(tree, "sympy_code")


class _SympyPrinter:
    def __init__(self, sp: Any, subst: Mapping[str, ast.expr]) -> None:
        self.sp = sp
        self.subst = subst
        self.math1: dict[Any, str] = {
            sp.sin: "sin",
            sp.cos: "cos",
            sp.tan: "tan",
            sp.tanh: "tanh",
            sp.sinh: "sinh",
            sp.cosh: "cosh",
            sp.exp: "exp",
            sp.log: "log",
            sp.asin: "asin",
            sp.acos: "acos",
            sp.atan: "atan",
        }
        self.recip: dict[Any, str] = {sp.sec: "cos", sp.csc: "sin", sp.cot: "tan"}
        self.cmps: dict[Any, ast.cmpop] = {
            sp.StrictLessThan: ast.Lt(),
            sp.LessThan: ast.LtE(),
            sp.StrictGreaterThan: ast.Gt(),
            sp.GreaterThan: ast.GtE(),
            sp.Equality: ast.Eq(),
            sp.Unequality: ast.NotEq(),
        }

    def fail(self, e: Any, what: str) -> ExprError:
        return ExprError(f"sympy_code: {_quote(str(e), 80)}: {what}")

    def number(self, e: Any) -> ast.expr:
        sp = self.sp
        if e.is_Integer:
            n = int(e)
            return _num(n if abs(n) <= _INT64_MAX else float(n))
        if e.is_Rational:
            return _num(int(e.p) / int(e.q))
        if e is sp.oo:
            return _math("inf")
        if e is sp.S.NegativeInfinity:
            return ast.UnaryOp(op=ast.USub(), operand=_math("inf"))
        if e is sp.nan or e is sp.zoo:
            return _math("nan")
        if e.is_Float or e.is_NumberSymbol:
            return _num(float(e))
        raise self.fail(e, "complex numbers cannot be printed")

    def build(self, e: Any) -> ast.expr:
        sp = self.sp
        b = self.build
        if isinstance(e, bool):
            return ast.Constant(e)
        if isinstance(e, int | float):
            return _num(e)
        if e is sp.true or e is sp.false:
            return ast.Constant(bool(e))
        if e.is_Symbol:
            return self.subst[e.name]
        if e.is_Number or e.is_NumberSymbol or e in (sp.oo, sp.S.NegativeInfinity, sp.zoo):
            return self.number(e)
        if e.is_Add:
            return self.add(list(e.args))
        if e.is_Mul:
            return self.mul(e)
        if e.is_Pow:
            return self.pow(e.base, e.exp)
        if isinstance(e, sp.Piecewise):
            return self.piecewise(e)
        if isinstance(e, sp.Heaviside):
            return ast.IfExp(
                test=_cmp(b(e.args[0]), ast.Gt(), ast.Constant(0)),
                body=ast.Constant(1.0),
                orelse=ast.Constant(0.0),
            )
        if isinstance(e, sp.DiracDelta):
            return ast.Constant(0.0)
        if isinstance(e, sp.sign):
            return _sign_code(b(e.args[0]))
        if isinstance(e, sp.Abs):
            return _call(ast.Name(id="abs", ctx=ast.Load()), b(e.args[0]))
        if isinstance(e, sp.Min | sp.Max):
            name = "min" if isinstance(e, sp.Min) else "max"
            args = [b(a) for a in e.args]
            out = args[-1]
            for a in reversed(args[:-1]):
                out = _call(ast.Name(id=name, ctx=ast.Load()), a, out)
            return out
        if isinstance(e, sp.atan2):
            return _call(_math("atan2"), b(e.args[0]), b(e.args[1]))
        if e.func in self.math1 and len(e.args) == 1:
            return _call(_math(self.math1[e.func]), b(e.args[0]))
        if e.func in self.recip:
            inner = _call(_math(self.recip[e.func]), b(e.args[0]))
            return ast.BinOp(left=ast.Constant(1.0), op=ast.Div(), right=inner)
        if type(e) in self.cmps:
            return _cmp(b(e.lhs), self.cmps[type(e)], b(e.rhs))
        if isinstance(e, sp.And | sp.Or):
            op = ast.And() if isinstance(e, sp.And) else ast.Or()
            return ast.BoolOp(op=op, values=[b(a) for a in e.args])
        if isinstance(e, sp.Not):
            return ast.UnaryOp(op=ast.Not(), operand=b(e.args[0]))
        raise self.fail(e, f"cannot print {type(e).__name__}")

    def add(self, terms: list[Any]) -> ast.expr:
        """Sum: numbers last, a negative term as subtraction; balanced when long."""
        terms = sorted(terms, key=lambda a: bool(a.is_Number))
        if len(terms) > 32:
            half = len(terms) // 2
            left, right = self.add(terms[:half]), self.add(terms[half:])
            return ast.BinOp(left=left, op=ast.Add(), right=right)
        out = self.build(terms[0])
        for term in terms[1:]:
            coeff, rest = term.as_coeff_Mul()
            if coeff.is_negative:
                out = ast.BinOp(left=out, op=ast.Sub(), right=self.build(-term))
            else:
                out = ast.BinOp(left=out, op=ast.Add(), right=self.build(term))
        return out

    def product(self, factors: list[Any]) -> ast.expr:
        out = self.build(factors[0])
        for f in factors[1:]:
            out = ast.BinOp(left=out, op=ast.Mult(), right=self.build(f))
        return out

    def mul(self, e: Any) -> ast.expr:
        coeff, factors = e.as_coeff_mul()
        num: list[Any] = []
        den: list[Any] = []
        for f in factors:
            if f.is_Pow and f.exp.is_Rational and f.exp.is_negative:
                den.append(self.sp.Pow(f.base, -f.exp, evaluate=False) if f.exp != -1 else f.base)
            else:
                num.append(f)
        negative = bool(coeff.is_negative)
        coeff = -coeff if negative else coeff
        if coeff != 1:
            num.insert(0, coeff)
        top: ast.expr = self.product(num) if num else ast.Constant(1.0)
        if den:
            top = ast.BinOp(left=top, op=ast.Div(), right=self.product(den))
        return ast.UnaryOp(op=ast.USub(), operand=top) if negative else top

    def pow(self, base: Any, exp: Any) -> ast.expr:
        sp = self.sp
        if exp == sp.Rational(1, 2):
            return _call(_math("sqrt"), self.build(base))
        if exp == sp.Rational(-1, 2):
            return ast.BinOp(
                left=ast.Constant(1.0), op=ast.Div(), right=_call(_math("sqrt"), self.build(base))
            )
        if exp == -1:
            return ast.BinOp(left=ast.Constant(1.0), op=ast.Div(), right=self.build(base))
        return ast.BinOp(left=self.build(base), op=ast.Pow(), right=self.build(exp))

    def piecewise(self, e: Any) -> ast.expr:
        pairs = list(e.args)
        last_expr, last_cond = pairs[-1]
        if last_cond is self.sp.true:
            out = self.build(last_expr)
            pairs = pairs[:-1]
        else:
            out = _math("nan")
        for expr, cond in reversed(pairs):
            out = ast.IfExp(test=self.build(cond), body=self.build(expr), orelse=out)
        return out
