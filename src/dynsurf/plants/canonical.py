"""Canonical coordinates by Lie derivatives, and the plant-class checks of the two papers.

P1 (Chen et al. 2016, spec §1.2) controls pure-feedback SISO plants
``ẋ_i = f_i(x̄_i, x_{i+1})``, ``ẋ_n = f_n(x̄_n, v)``, ``y = x_1`` through the canonical
coordinates ``z_1 = y``, ``z_{i+1} = ż_i = Σ_j (∂z_i/∂x_j) f_j + ∂z_i/∂t``; the controller
needs ``z_1..z_n`` free of the input ``v`` and ``ż_n`` dependent on it (relative degree ``n``,
the number of states).  :func:`canonical_form` derives them and refuses other plants.

P2 (Liu et al. 2016, eq. 1) controls MIMO strict-feedback plants
``ẋ_{j,i} = f_{j,i} + d_{j,i} + g_{j,i} x_{j,i+1}``, ``ẋ_{j,n_j} = f_{j,n_j} + d_{j,n_j} +
g_{j,n_j} u_j``; :func:`check_strict_feedback` checks the split the user wrote.

Derivatives through ``abs``, ``sign``, ``where``, ``min`` and ``max`` are taken almost
everywhere: their distributional parts (``DiracDelta`` terms) are dropped, i.e. replaced by
0 (``Heaviside`` terms, from ``min``/``max``, stay).  State, input and parameter symbols should
be created with ``real=True`` (otherwise the derivative of ``abs`` involves ``re``/``im``).

"Depends on the input" is decided robustly: the input must occur in the expression's free
symbols, and then either the simplified derivative with respect to it is nonzero, or the
simplified expression still contains it (a dependence through a discontinuity, e.g.
``sign(v)``, whose derivative vanishes almost everywhere).  "Identically zero" is settled
cheaply when the expression is clearly nonzero at a few sample points, and otherwise by
``expand``, ``simplify`` and sympy's ``equals``.  The derived coordinates are neither
simplified nor expanded: ``ż_i`` is the plain sum of ``(∂z_i/∂x_j) f_j`` (sympy merges like
terms), which keeps them compact (expanding made a 5-state coupled chain 4x larger and 15x
slower to derive).
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import sympy

__all__ = [
    "CanonicalForm",
    "PlantClassError",
    "canonical_form",
    "check_strict_feedback",
    "compare_coordinates",
    "depends_on",
]

_SPEC = "P1's controller needs relative degree n = number of states (spec §1.2)"


class PlantClassError(ValueError):
    """A plant outside the class a controller is designed for; the text is one line."""

    def __init__(self, message: str) -> None:
        super().__init__(message.replace("\r", " ").replace("\n", " "))


@dataclass(frozen=True)
class CanonicalForm:
    """Canonical coordinates of a pure-feedback SISO plant (P1, spec §1.2).

    Attributes
    ----------
    z : tuple of sympy.Expr
        ``z_1 .. z_n`` in terms of the state symbols, ``t`` and parameter symbols (never the
        input).
    zn_dot : sympy.Expr
        ``ż_n``, which depends on the input.
    input_gain : sympy.Expr
        ``∂ż_n/∂v`` (free of ``v`` for an input-affine plant).
    order : int
        ``n``, the number of states (= the relative degree).
    """

    z: tuple[sympy.Expr, ...]
    zn_dot: sympy.Expr
    input_gain: sympy.Expr
    order: int


def _short(e: Any, limit: int = 80) -> str:
    text = sympy.sstr(e).replace("\n", " ")
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _drop_dirac(e: Any) -> Any:
    """Replace every ``DiracDelta(...)`` by 0 (derivatives taken almost everywhere)."""
    if isinstance(e, sympy.Basic) and e.has(sympy.DiracDelta):
        return e.replace(lambda a: isinstance(a, sympy.DiracDelta), lambda a: sympy.S.Zero)
    return e


def _probe_points(symbols: Sequence[Any], count: int = 3) -> list[dict[Any, Any]]:
    """Fixed pseudo-random points, coordinates in ±[0.2, 1.8] (no special values).

    A symbol declared positive (negative) gets a positive (negative) coordinate.
    """
    rng = random.Random(1729)
    points = []
    for _ in range(count):
        point = {}
        for s in symbols:
            value = rng.choice((-1.0, 1.0)) * rng.uniform(0.2, 1.8)
            if s.is_positive or s.is_nonnegative:
                value = abs(value)
            elif s.is_negative or s.is_nonpositive:
                value = -abs(value)
            point[s] = sympy.Float(value)
        points.append(point)
    return points


def _clearly_nonzero(e: Any) -> bool:
    """Whether ``e`` evaluates to a clearly nonzero number at one of a few sample points.

    A fast path only: ``False`` means "not decided here" (e.g. a tiny coefficient).
    """
    symbols = sorted(e.free_symbols, key=lambda a: a.name)
    for point in _probe_points(symbols):
        try:
            value = complex(e.xreplace(point).evalf())
        except (TypeError, ValueError, ZeroDivisionError, OverflowError):
            continue  # not a number here (a pole, an undecided condition): no verdict
        if math.isfinite(value.real) and math.isfinite(value.imag) and abs(value) > 1e-8:
            return True
    return False


def _equal_up_to_rounding(a: Any, b: Any, rtol: float = 1e-12) -> bool:
    """Whether ``a`` and ``b`` agree to ``rtol`` at sample points (for float coefficients,
    where e.g. ``3*0.1`` and ``0.3`` differ in the last bit)."""
    symbols = sorted(a.free_symbols | b.free_symbols, key=lambda s: s.name)
    compared = 0
    for point in _probe_points(symbols, count=5):
        try:
            va = complex(a.xreplace(point).evalf())
            vb = complex(b.xreplace(point).evalf())
        except (TypeError, ValueError, ZeroDivisionError, OverflowError):
            continue
        if not all(math.isfinite(q) for q in (va.real, va.imag, vb.real, vb.imag)):
            continue
        if abs(va - vb) > rtol * max(abs(va), abs(vb), 1e-300):
            return False
        compared += 1
    return compared >= 3


def _is_zero(e: Any) -> bool:
    """Whether ``e`` is identically zero.

    Sample points first (a clearly nonzero value settles it cheaply), then ``expand``,
    ``simplify`` and sympy's ``equals``.
    """
    e = _drop_dirac(e)
    if e == 0:
        return True
    if e.is_number and e.is_zero is False:
        return False
    if _clearly_nonzero(e):
        return False
    if sympy.expand(e) == 0:
        return True
    simple = sympy.simplify(e)
    if simple == 0:
        return True
    return simple.equals(0) is True


def depends_on(e: sympy.Expr, s: sympy.Symbol) -> bool:
    """Whether ``e`` depends on the symbol ``s``, robustly.

    ``s`` must be a free symbol of ``e``, and then either ``∂e/∂s`` (distributional parts
    dropped) does not simplify to 0, or ``simplify(e)`` still contains ``s`` (a dependence
    through a discontinuity such as ``sign(s)``).

    Parameters
    ----------
    e : sympy.Expr
        The expression.
    s : sympy.Symbol
        The symbol.

    Returns
    -------
    bool
        ``True`` when ``e`` depends on ``s``.
    """
    return _free_of(e, s) is None


def _free_of(e: Any, s: Any) -> Any | None:
    """``e`` written without ``s`` if it does not depend on it, else ``None``."""
    if s not in e.free_symbols:
        return e
    if not _is_zero(sympy.diff(e, s)):
        return None
    simple = sympy.simplify(e)
    return None if s in simple.free_symbols else simple


def _lie_derivative(z: Any, states: Sequence[Any], f: Sequence[Any], t: Any) -> Any:
    """``ż = Σ_j (∂z/∂x_j) f_j + ∂z/∂t``, DiracDelta terms dropped (not expanded)."""
    free = z.free_symbols
    terms = [sympy.diff(z, x) * fx for x, fx in zip(states, f, strict=True) if x in free]
    if t in free:
        terms.append(sympy.diff(z, t))
    return _drop_dirac(sympy.Add(*terms))


def _as_expr(value: Any, field: str) -> Any:
    if isinstance(value, sympy.Basic):
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise PlantClassError(f"{field}: expected a sympy expression, got {type(value).__name__}")
    return sympy.Integer(value) if isinstance(value, int) else sympy.Float(value)


def canonical_form(
    f: Sequence[sympy.Expr],
    states: Sequence[sympy.Symbol],
    v: sympy.Symbol,
    y: sympy.Expr,
    t: sympy.Symbol,
    field: str = "plant",
) -> CanonicalForm:
    """Canonical coordinates ``z_1 = y``, ``z_{i+1} = ż_i`` of a SISO plant (P1, spec §1.2).

    Parameters
    ----------
    f : Sequence[sympy.Expr]
        ``ẋ_j = f_j(x, v, t)`` for every state (parameters may appear as other symbols).
    states : Sequence[sympy.Symbol]
        The state symbols ``x_1..x_n``, in the order of ``f``.
    v : sympy.Symbol
        The input fed to the plant (the actuator output).
    y : sympy.Expr
        The output, a function of the states (and ``t``, parameters).
    t : sympy.Symbol
        The time.
    field : str, optional
        Where the plant was declared, for messages.

    Returns
    -------
    CanonicalForm
        ``z_1..z_n``, ``ż_n``, the input gain ``∂ż_n/∂v`` and ``n``.

    Raises
    ------
    PlantClassError
        One line naming ``field``: if a ``z_i`` (``i ≤ n``) depends on ``v`` (relative degree
        ``< n``), or ``ż_n`` does not (relative degree ``> n`` or undefined), or depends on it
        only through discontinuities; or for inconsistent arguments.
    """
    n = len(states)
    if n < 1:
        raise PlantClassError(f"{field}: the plant has no states")
    if len(f) != n:
        raise PlantClassError(
            f"{field}.f: {len(f)} expressions for {n} states (one ẋ per state)"
        )
    if len(set(states)) != n or v in states or t in states or v == t:
        raise PlantClassError(f"{field}: states, input and time must be distinct symbols")
    fs = [_as_expr(e, f"{field}.f[{j}]") for j, e in enumerate(f)]
    y = _as_expr(y, f"{field}.y")

    z1 = _free_of(_drop_dirac(y), v)
    if z1 is None:
        raise PlantClassError(
            f"{field}: z1 = y = {_short(y)} depends on the input {v}, so the relative degree "
            f"is 0 < {n} states; {_SPEC}"
        )
    z = [z1]
    for i in range(1, n):  # z_{i+1} = ż_i
        zdot = _lie_derivative(z[-1], states, fs, t)
        clean = _free_of(zdot, v)
        if clean is None:
            raise PlantClassError(
                f"{field}: z{i + 1} = ż{i} = {_short(zdot)} depends on the input {v}, so the "
                f"relative degree is {i} < {n} states; {_SPEC}"
            )
        z.append(clean)

    zn_dot = _lie_derivative(z[-1], states, fs, t)
    if v not in zn_dot.free_symbols:
        raise PlantClassError(
            f"{field}: ż{n} = {_short(zn_dot)} does not depend on the input {v}: relative "
            f"degree > {n} states (or undefined); {_SPEC}"
        )
    gain = _drop_dirac(sympy.diff(zn_dot, v))
    if _is_zero(gain):
        if v in sympy.simplify(zn_dot).free_symbols:
            raise PlantClassError(
                f"{field}: ż{n} = {_short(zn_dot)} depends on the input {v} only through "
                f"discontinuities (∂ż{n}/∂{v} = 0 almost everywhere); P1's controller needs "
                "a nonzero input gain (spec §1.2)"
            )
        raise PlantClassError(
            f"{field}: ż{n} = {_short(zn_dot)} does not depend on the input {v} (its terms "
            f"in {v} cancel): relative degree > {n} states (or undefined); {_SPEC}"
        )
    return CanonicalForm(z=tuple(z), zn_dot=zn_dot, input_gain=gain, order=n)


def compare_coordinates(
    given: Sequence[sympy.Expr],
    derived: Sequence[sympy.Expr],
    field: str = "plant.z",
) -> list[str]:
    """Compare coordinates a user wrote with the derived ones.

    Parameters
    ----------
    given : Sequence[sympy.Expr]
        The user's ``z_1..z_n``.
    derived : Sequence[sympy.Expr]
        Those of :func:`canonical_form`.
    field : str, optional
        Where the user's coordinates were written, for messages.

    Returns
    -------
    list of str
        One one-line message per ``i`` where ``given_i − derived_i`` does not simplify to 0
        (index, both expressions, simplified difference); a single message if the counts
        differ; ``[]`` when all agree.  With float coefficients, agreement to 1e-12
        (relative) at sample points also counts as equal, since sympy's float arithmetic
        leaves last-bit residues (``3*0.1 − 0.3 = 5.6e-17``).
    """
    if len(given) != len(derived):
        return [
            f"{field}: {len(given)} coordinates given, {len(derived)} derived (one per state)"
        ]
    out = []
    for i, (a, b) in enumerate(zip(given, derived, strict=True)):
        a = _as_expr(a, f"{field}[{i}]")
        b = _as_expr(b, f"{field}[{i}]")
        diff = _drop_dirac(a - b)
        if _is_zero(diff):
            continue
        floats = a.has(sympy.Float) or b.has(sympy.Float)
        if floats and _equal_up_to_rounding(_drop_dirac(a), _drop_dirac(b)):
            continue
        shown = sympy.simplify(diff) if sympy.count_ops(diff) <= 400 else diff
        out.append(
            f"{field}[{i}]: the given z{i + 1} = {_short(a)} differs from the derived "
            f"z{i + 1} = {_short(b)} (given − derived = {_short(shown)})"
        )
    return out


def check_strict_feedback(
    orders: Sequence[int],
    f: Sequence[Any],
    g: Sequence[Any],
    d: Sequence[Any],
    states: Sequence[sympy.Symbol],
    inputs: Sequence[sympy.Symbol],
    field: str = "plant",
) -> None:
    """Check a MIMO strict-feedback split (P2, Liu et al. 2016, eq. 1).

    Subsystem ``j`` has the states ``x_{j,1..n_j}`` (contiguous in ``states``, subsystems in
    order, ``n_j = orders[j]``) and the input ``u_j = inputs[j]``, with
    ``ẋ_{j,i} = f_{j,i} + d_{j,i} + g_{j,i} x_{j,i+1}`` and
    ``ẋ_{j,n_j} = f_{j,n_j} + d_{j,n_j} + g_{j,n_j} u_j``.  ``f`` may depend on any state
    (P2's eq. 60 is not triangular).

    Parameters
    ----------
    orders : Sequence[int]
        ``n_j`` for every subsystem.
    f, g, d : Sequence
        One sympy expression (or number) per state, flat, in the order of ``states``.
    states : Sequence[sympy.Symbol]
        All states, subsystem after subsystem.
    inputs : Sequence[sympy.Symbol]
        ``u_1..u_m``.
    field : str, optional
        Where the plant was declared, for messages (entries are named ``field.g[k]`` …).

    Raises
    ------
    PlantClassError
        One line naming the entry: wrong list lengths or orders; a ``g`` or ``d`` that
        depends on any input (the controller evaluates them before it knows its inputs); a
        ``g`` identically zero; an ``f_{j,i}`` that depends on ``u_j`` or a later input (eq. 1
        allows ``u_1..u_{j-1}`` only).
    """
    n = len(states)
    m = len(orders)
    if m < 1 or any(isinstance(o, bool) or not isinstance(o, int) or o < 1 for o in orders):
        raise PlantClassError(
            f"{field}.orders: {list(orders)} must be one positive integer per subsystem"
        )
    if sum(orders) != n:
        raise PlantClassError(
            f"{field}.orders: the subsystem orders {list(orders)} add up to {sum(orders)}, "
            f"but the plant has {n} states"
        )
    if len(inputs) != m:
        raise PlantClassError(f"{field}.inputs: {len(inputs)} inputs for {m} subsystems")
    for name, entries in (("f", f), ("g", g), ("d", d)):
        if len(entries) != n:
            raise PlantClassError(
                f"{field}.{name}: {len(entries)} entries, but the plant has {n} states "
                "(one per state)"
            )
    if len(set(states)) != n or set(states) & set(inputs) or len(set(inputs)) != m:
        raise PlantClassError(f"{field}: states and inputs must be distinct symbols")

    k = 0
    for j, order in enumerate(orders):
        for i in range(order):
            label = f"{j + 1},{i + 1}"
            drive = inputs[j] if i == order - 1 else states[k + 1]
            fk = _as_expr(f[k], f"{field}.f[{k}]")
            gk = _as_expr(g[k], f"{field}.g[{k}]")
            dk = _as_expr(d[k], f"{field}.d[{k}]")
            for name, e in (("g", gk), ("d", dk)):
                for u in inputs:
                    if _free_of(e, u) is None:
                        raise PlantClassError(
                            f"{field}.{name}[{k}]: {name}_{{{label}}} = {_short(e)} depends on "
                            f"the input {u}; P2 eq. 1 needs g and d free of every input (the "
                            "controller evaluates them before it computes its inputs)"
                        )
            if _is_zero(gk):
                raise PlantClassError(
                    f"{field}.g[{k}]: g_{{{label}}} = {_short(gk)} is identically zero, so "
                    f"{drive} does not drive ẋ_{{{label}}} (P2 eq. 1 needs g_{{{label}}} ≠ 0)"
                )
            for later in inputs[j:]:
                if _free_of(fk, later) is None:
                    allowed = (
                        "no input"
                        if j == 0
                        else f"{inputs[0]} only"
                        if j == 1
                        else f"{inputs[0]}..{inputs[j - 1]} only"
                    )
                    raise PlantClassError(
                        f"{field}.f[{k}]: f_{{{label}}} = {_short(fk)} depends on the input "
                        f"{later}; P2 eq. 1 allows f_{{{label}}} to depend on {allowed}"
                    )
            k += 1
