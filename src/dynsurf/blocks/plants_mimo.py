r"""MIMO plants of P2 (Liu, Wang, Zhang 2016), eq. 1 with arbitrary coupling (spec §3.1, §3.6).

Subsystem ``j = 1..m`` of order ``n_j`` has states ``x_{j,1..n_j}`` and

.. math::

    \dot x_{j,i} = f_{j,i}(t, x, u) + d_{j,i}(t, x) + g_{j,i}(t, x)\,x_{j,i+1}, \quad i < n_j,
    \qquad
    \dot x_{j,n_j} = f_{j,n_j}(t, x, u) + d_{j,n_j}(t, x) + g_{j,n_j}(t, x)\,u_j,

with ``u_j`` the output of subsystem ``j``'s hysteresis.  ``f`` may depend on every state of every
subsystem and on every ``u`` (eq. 60 breaks eq. 1's lower-triangular form, spec §3.7 item 10);
``g`` and ``d`` depend on ``(t, x)`` only, because the controller evaluates them *before* it
knows its own input (the paper assumes them known, spec §3.5; :func:`mimo_gd` is what the
controller calls, the same function the plant uses).

The plant state is the concatenation ``[x_{1,1..n_1}, x_{2,1..n_2}, …]``; the flat index of
``x_{j,i}`` is ``Σ_{l<j} n_l + i − 1``.  Every parameter block starts with the header
``[m, n_1, …, n_m]``.

Kinds and parameter blocks
--------------------------
``LIU2016_EQ60`` (0), the simulation plant of P2 eq. 60 (spec §3.6), ``m = 3``, ``n_j = 2``:
    header ``[3, 2, 2, 2]``, then the ten coefficients ``a_0..a_9`` of

    * ``f_{1,2} = a0 sin x11 − a1 sin x11 cos x11 + a2 sin x21 cos x21``
    * ``f_{2,2} = a3 sin x21 − a4 sin x21 cos x21 + a5 sin x11 cos x11 + a6 sin x31 cos x31``
    * ``f_{3,2} = a7 sin x31 − a8 sin x31 cos x31 + a9 sin x21 cos x21``

    (printed: ``20, 8, 8, 20, 10.6, 5.3, 5.3, 20, 5.3, 5.3``), the six gains
    ``g11, g12, g21, g22, g31, g32`` (printed ``1, 1, 1, 0.7, 1, 1.2``) and the three
    disturbance amplitudes ``d_j = b_j sin x_{j,1}`` on the second equations (printed
    ``0.1, 0.5, 0.5``); ``f_{j,1} = 0``, ``d_{j,1} = 0``.
``COUPLED_TERMS`` (1), any ``m`` and orders: every ``f_{j,i}``, ``g_{j,i}``, ``d_{j,i}`` is a
    sum of products of elementary factors (:func:`pack_terms` builds the block)::

        term   = coef · Π_k  fn_k(w_k · var_k + phase_k) ** power_k
        fn     ∈ {id, sin, cos, tanh, exp, abs}      var ∈ {t, x_{j,i}, u_j}

    After the header: ``3·nx + 1`` term-table offsets (relative to the first term, functions in
    the order ``f_1..f_nx, g_1..g_nx, d_1..d_nx``), then the terms, each
    ``[coef, n_factors, (fn, var, w, phase, power) × n_factors]``; ``var`` is ``-1`` for ``t``,
    ``0..nx−1`` for a state and ``nx + j − 1`` for ``u_j``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from dynsurf.blocks.hot import njit_norc

LIU2016_EQ60 = 0
COUPLED_TERMS = 1


#: Elementary functions of a factor, by code.
FN_CODES: dict[str, int] = {"id": 0, "sin": 1, "cos": 2, "tanh": 3, "exp": 4, "abs": 5}

#: Printed eq. 60 coefficients ``a_0..a_9``, gains and disturbance amplitudes (spec §3.6).
EQ60_COEFFICIENTS = (20.0, 8.0, 8.0, 20.0, 10.6, 5.3, 5.3, 20.0, 5.3, 5.3)
EQ60_GAINS = ((1.0, 1.0), (1.0, 0.7), (1.0, 1.2))
EQ60_DISTURBANCE = (0.1, 0.5, 0.5)


@njit_norc
def _factor(fn: int, arg: float) -> float:
    if fn == 0:
        return arg
    if fn == 1:
        return math.sin(arg)
    if fn == 2:
        return math.cos(arg)
    if fn == 3:
        return math.tanh(arg)
    if fn == 4:
        return math.exp(arg)
    return abs(arg)


@njit_norc
def _terms_value(pp: np.ndarray, base: int, lo: int, hi: int, t: float, x: np.ndarray,
                 u: np.ndarray, nx: int) -> float:
    """Sum of the terms stored in ``pp[base + lo : base + hi]`` (``nx`` plant states)."""
    total = 0.0
    k = base + lo
    end = base + hi
    while k < end:
        val = pp[k]
        nf = int(pp[k + 1])
        k += 2
        for _ in range(nf):
            fn = int(pp[k])
            var = int(pp[k + 1])
            if var < 0:
                arg = t
            elif var < nx:
                arg = x[var]
            else:
                arg = u[var - nx]
            f = _factor(fn, pp[k + 2] * arg + pp[k + 3])
            pw = int(pp[k + 4])
            prod = 1.0
            for _p in range(pw):
                prod *= f
            val *= prod
            k += 5
        total += val
    return total


@njit_norc
def _header(pp: np.ndarray) -> tuple[int, int]:
    """``(m, nx)`` of a parameter block."""
    m = int(pp[0])
    nx = 0
    for j in range(m):
        nx += int(pp[1 + j])
    return m, nx


@njit_norc
def mimo_gd(kind: int, t: float, x: np.ndarray, pp: np.ndarray, g: np.ndarray,
            d: np.ndarray) -> None:
    """Write the gains ``g_{j,i}(t, x)`` and disturbances ``d_{j,i}(t, x)`` (flat order).

    Parameters
    ----------
    kind : int
        :data:`LIU2016_EQ60` or :data:`COUPLED_TERMS`.
    t : float
        Time.
    x : ndarray
        Plant state (all subsystems) in ``x[0 : nx]``; a longer array (the closed-loop state)
        may be passed.
    pp : ndarray
        Parameter block (module docstring).
    g, d : ndarray
        Receive one entry per plant state.
    """
    if kind == LIU2016_EQ60:
        o = 4 + 10
        for k in range(6):
            g[k] = pp[o + k]  # eq. 60: g_{j,1}, g_{j,2} (constants)
        for j in range(3):
            d[2 * j] = 0.0  # eq. 60: disturbances enter the second equations only
            d[2 * j + 1] = pp[o + 6 + j] * math.sin(x[2 * j])  # eq. 60: d_j = b_j sin x_{j,1}
        return
    m, nx = _header(pp)
    tab = 1 + m
    base = tab + 3 * nx + 1
    # g and d never reference u (pack_terms refuses it), so x stands in for the u argument
    for k in range(nx):
        g[k] = _terms_value(pp, base, int(pp[tab + nx + k]), int(pp[tab + nx + k + 1]), t, x,
                            x, nx)  # eq. 1: g_{j,i}
        d[k] = _terms_value(pp, base, int(pp[tab + 2 * nx + k]), int(pp[tab + 2 * nx + k + 1]),
                            t, x, x, nx)  # eq. 1: d_{j,i}


@njit_norc
def mimo_f(kind: int, t: float, x: np.ndarray, u: np.ndarray, pp: np.ndarray,
           f: np.ndarray) -> None:
    """Write the drift terms ``f_{j,i}(t, x, u)`` (flat order) into ``f``."""
    if kind == LIU2016_EQ60:
        a = pp[4:14]
        s1 = math.sin(x[0])
        s2 = math.sin(x[2])
        s3 = math.sin(x[4])
        sc1 = s1 * math.cos(x[0])
        sc2 = s2 * math.cos(x[2])
        sc3 = s3 * math.cos(x[4])
        f[0] = 0.0  # eq. 60: f_{j,1} = 0
        f[1] = a[0] * s1 - a[1] * sc1 + a[2] * sc2  # eq. 60: f_{1,2}
        f[2] = 0.0
        f[3] = a[3] * s2 - a[4] * sc2 + a[5] * sc1 + a[6] * sc3  # eq. 60: f_{2,2}
        f[4] = 0.0
        f[5] = a[7] * s3 - a[8] * sc3 + a[9] * sc2  # eq. 60: f_{3,2}
        return
    m, nx = _header(pp)
    tab = 1 + m
    base = tab + 3 * nx + 1
    for k in range(nx):
        f[k] = _terms_value(pp, base, int(pp[tab + k]), int(pp[tab + k + 1]), t, x, u, nx)


@njit_norc
def mimo_deriv(kind: int, t: float, x: np.ndarray, u: np.ndarray, pp: np.ndarray,
               g: np.ndarray, d: np.ndarray, f: np.ndarray, dx: np.ndarray) -> None:
    """Write ``ẋ`` of every subsystem (P2 eq. 1) into ``dx``.

    Parameters
    ----------
    kind : int
        Plant kind.
    t : float
        Time.
    x : ndarray
        Plant state in ``x[0 : nx]`` (a longer array may be passed).
    u : ndarray
        Hysteresis outputs ``u_1..u_m``.
    pp : ndarray
        Parameter block.
    g, d : ndarray
        Gains and disturbances at ``(t, x)`` from :func:`mimo_gd` (the controller's values).
    f : ndarray
        Work array of size ``nx``; receives ``f(t, x, u)``.
    dx : ndarray
        Receives the derivative in ``dx[0 : nx]``.
    """
    mimo_f(kind, t, x, u, pp, f)
    m = int(pp[0])
    k = 0
    for j in range(m):
        n = int(pp[1 + j])
        for i in range(n):
            drive = x[k + 1] if i < n - 1 else u[j]
            dx[k] = f[k] + d[k] + g[k] * drive  # eq. 1
            k += 1


# ----------------------------------------------------------------------------- packing
def eq60_block(coefficients: Sequence[float] = EQ60_COEFFICIENTS,
               gains: Sequence[Sequence[float]] = EQ60_GAINS,
               disturbance: Sequence[float] = EQ60_DISTURBANCE) -> np.ndarray:
    """Parameter block of :data:`LIU2016_EQ60`.

    Parameters
    ----------
    coefficients : sequence of 10 floats
        ``a_0..a_9`` (module docstring).
    gains : 3 × 2 floats
        ``g_{j,1}, g_{j,2}`` per subsystem.
    disturbance : 3 floats
        Amplitudes ``b_j`` of ``d_j = b_j sin x_{j,1}``.

    Raises
    ------
    ValueError
        On wrong lengths.
    """
    a = [float(v) for v in coefficients]
    g = [float(v) for row in gains for v in row]
    b = [float(v) for v in disturbance]
    if len(a) != 10 or len(g) != 6 or len(b) != 3:
        raise ValueError("plant.coefficients needs 10 values, plant.g 3 rows of 2, plant.d 3 "
                         f"values (got {len(a)}, {len(g)}, {len(b)})")
    return np.asarray([3.0, 2.0, 2.0, 2.0, *a, *g, *b], dtype=float)


Factor = tuple[str, str, float, float, int]  # (fn, var, w, phase, power)
Term = tuple[float, Sequence[Factor]]


def var_code(var: str, orders: Sequence[int]) -> int:
    """Integer code of a factor variable: ``"t"``, ``"x{j}_{i}"`` or ``"u{j}"`` (1-based).

    Raises
    ------
    ValueError
        If the name is malformed or the subsystem/state does not exist.
    """
    nx = sum(orders)
    m = len(orders)
    if var == "t":
        return -1
    try:
        if var.startswith("x") and "_" in var:
            j_s, i_s = var[1:].split("_", 1)
            j, i = int(j_s), int(i_s)
            if 1 <= j <= m and 1 <= i <= orders[j - 1]:
                return sum(orders[: j - 1]) + i - 1
        elif var.startswith("u"):
            j = int(var[1:])
            if 1 <= j <= m:
                return nx + j - 1
    except ValueError:
        pass
    raise ValueError(f"unknown variable {var!r}: allowed t, x<j>_<i> (1 <= j <= {m}, "
                     f"1 <= i <= n_j) and u<j> (1 <= j <= {m})")


def pack_terms(orders: Sequence[int], f: Sequence[Sequence[Term]], g: Sequence[Sequence[Term]],
               d: Sequence[Sequence[Term]]) -> np.ndarray:
    """Parameter block of :data:`COUPLED_TERMS`.

    Parameters
    ----------
    orders : sequence of int
        ``n_1..n_m``.
    f, g, d : sequence (one per plant state, flat order) of sequences of terms
        A term is ``(coef, [(fn, var, w, phase, power), …])``; an empty factor list is the
        constant ``coef``; an empty term list is zero.

    Returns
    -------
    ndarray
        The block (module docstring).

    Raises
    ------
    ValueError
        On a wrong number of functions, an unknown ``fn`` or variable, a power < 1, or a
        ``u`` inside ``g`` or ``d``.
    """
    nx = sum(orders)
    for name, fun in (("f", f), ("g", g), ("d", d)):
        if len(fun) != nx:
            raise ValueError(f"plant.{name} needs one term list per state ({nx}, got {len(fun)})")
    offsets = [0]
    data: list[float] = []
    for which, fun in (("f", f), ("g", g), ("d", d)):
        for k, terms in enumerate(fun):
            for coef, factors in terms:
                data += [float(coef), float(len(factors))]
                for fn, var, w, phase, power in factors:
                    if fn not in FN_CODES:
                        raise ValueError(f"plant.{which}: fn must be one of {tuple(FN_CODES)} "
                                         f"(got {fn!r})")
                    code = var_code(var, orders)
                    if which != "f" and code >= nx:
                        raise ValueError(f"plant.{which}: g and d may depend on t and x only "
                                         f"(got {var!r} in function {k + 1})")
                    if int(power) < 1:
                        raise ValueError(f"plant.{which}: power must be an integer >= 1 "
                                         f"(got {power!r})")
                    data += [float(FN_CODES[fn]), float(code), float(w), float(phase),
                             float(int(power))]
            offsets.append(len(data))
    head = [float(len(orders)), *[float(n) for n in orders]]
    return np.asarray(head + [float(o) for o in offsets] + data, dtype=float)


def eq60_as_terms() -> tuple[list[int], list[list[Term]], list[list[Term]], list[list[Term]]]:
    """Eq. 60 written in the :data:`COUPLED_TERMS` form (for cross-checks and as an example)."""
    a = EQ60_COEFFICIENTS

    def sc(j: int) -> list[Factor]:
        return [("sin", f"x{j}_1", 1.0, 0.0, 1), ("cos", f"x{j}_1", 1.0, 0.0, 1)]

    def s(j: int) -> list[Factor]:
        return [("sin", f"x{j}_1", 1.0, 0.0, 1)]

    f: list[list[Term]] = [
        [], [(a[0], s(1)), (-a[1], sc(1)), (a[2], sc(2))],
        [], [(a[3], s(2)), (-a[4], sc(2)), (a[5], sc(1)), (a[6], sc(3))],
        [], [(a[7], s(3)), (-a[8], sc(3)), (a[9], sc(2))],
    ]
    g: list[list[Term]] = [[(v, [])] for row in EQ60_GAINS for v in row]
    d: list[list[Term]] = []
    for j, b in enumerate(EQ60_DISTURBANCE, start=1):
        d += [[], [(b, s(j))]]
    return [2, 2, 2], f, g, d
