"""Plants written as numba-compatible Python functions, compiled into the same loop.

>>> import math
>>> import dynsurf as ds
>>> @ds.plant(states=["x1", "x2"], inputs=["v"], outputs=["x1"], params={"a": 1.0},
...           x0=[0.0, 0.0])
... def pendulum(t, x, v, p, dx):
...     dx[0] = x[1]
...     dx[1] = -p[0] * math.sin(x[0]) + v[0]
>>> res = ds.simulate(sc, plant=pendulum)          # doctest: +SKIP

The function has the signature ``f(t, x, v, p, dx)`` over float64 arrays (``v`` the plant
inputs, ``p`` the parameter values in the order of ``params``) and writes ``ẋ`` into ``dx``;
it must compile with ``numba.njit``.  dynsurf wraps it in a C-callable function with the
signature of :data:`dynsurf.core.fnptr.PLANT_SIGNATURE`, which the closed-loop families call
by address exactly like an expression plant's: the run is compiled end to end, at the speed
of a built-in plant, in single runs and batches alike.

Canonical coordinates (P1).  A function plant cannot be differentiated symbolically, so its
coordinates ``z`` come from the user (``z(t, x, p, out)``), or, when ``z`` is omitted,
``z = x`` is used after a *finite check* that this is right: ``z = x`` are P1's coordinates
iff ``ẋ_i = x_{i+1}`` for ``i < n`` and ``ẋ_n`` depends on the input (spec §1.2).  The check
evaluates ``f`` at 16 random points (states, inputs and times drawn from a fixed seed) and
requires ``ẋ_i == x_{i+1}`` to 1e-12 relative and ``ẋ_n`` to change with ``v`` (a finite
difference).  It is a necessary condition only — a function that equals ``x_{i+1}`` at those
points and not elsewhere passes — so give ``z`` whenever the plant is not in chain form.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from dynsurf.core.fnptr import CANON, DERIV, PLANT_SIGNATURE
from dynsurf.plants.expr import check_name


class FunctionPlant:
    """A SISO plant given as a numba-compatible function (see the module docstring).

    Parameters
    ----------
    f : callable
        ``f(t, x, v, p, dx)``; ``numba.njit``-compatible (a dispatcher is used as is).
    states, inputs, outputs : sequence of str
        Names; one input and one output (the output is the first state).
    params : mapping, optional
        Parameter names and values, passed as the array ``p`` in this order.
    x0 : sequence of float
        Initial state.
    z : callable, optional
        ``z(t, x, p, out)`` writing P1's canonical coordinates; default ``z = x`` after the
        finite check.
    description : str
        Shown in results.
    """

    def __init__(self, f: Callable[..., Any], states: Sequence[str], inputs: Sequence[str],
                 outputs: Sequence[str], x0: Sequence[float],
                 params: Mapping[str, float] | None = None, z: Callable[..., Any] | None = None,
                 description: str = "") -> None:
        if not callable(f):
            raise ValueError("plant.f must be a function f(t, x, v, p, dx)")
        for group, names in (("states", states), ("inputs", inputs), ("params", params or {})):
            for name in names:
                check_name(name, f"plant.{group}")
        if len(inputs) != 1 or len(outputs) != 1:
            raise ValueError(f"plant.inputs/outputs: a function plant is SISO (one input and "
                             f"one output; got {len(inputs)} and {len(outputs)})")
        if list(outputs) != [states[0]]:
            raise ValueError(f"plant.outputs: the output of a function plant is its first state "
                             f"({states[0]!r}; got {list(outputs)})")
        x0a = np.asarray(x0, dtype=float).ravel()
        if x0a.size != len(states) or not np.all(np.isfinite(x0a)):
            raise ValueError(f"plant.x0 needs {len(states)} finite values (got {list(x0)})")
        vals = {k: float(v) for k, v in (params or {}).items()}
        bad = [k for k, v in vals.items() if not math.isfinite(v)]
        if bad:
            raise ValueError(f"plant.params.{bad[0]} must be finite (got {vals[bad[0]]})")
        self.f = f
        self.z = z
        self.states = list(states)
        self.inputs = list(inputs)
        self.outputs = list(outputs)
        self.params = vals
        self.x0 = x0a
        self.description = description or getattr(f, "__name__", "function plant")
        self._fn: Any = None

    @property
    def order(self) -> int:
        """Number of states (P1's order n)."""
        return len(self.states)

    def with_params(self, **values: float) -> FunctionPlant:
        """A copy with some parameter values changed (the compiled function is shared)."""
        unknown = sorted(set(values) - set(self.params))
        if unknown:
            raise ValueError(f"plant.params: unknown parameter {unknown[0]!r} (declared: "
                             f"{', '.join(self.params) or 'none'})")
        new = FunctionPlant(self.f, self.states, self.inputs, self.outputs, self.x0,
                            {**self.params, **values}, self.z, self.description)
        new._fn = self._fn
        return new

    # ------------------------------------------------------------------ compiled function
    def compiled(self) -> Any:
        """The C-callable wrapper (compiled on first use; has ``.address``)."""
        if self._fn is None:
            if self.z is None:
                self._check_chain_form()
            self._fn = _wrap(self.f, self.z, len(self.states), len(self.params))
        return self._fn

    @property
    def address(self) -> int:
        """Address of the compiled wrapper (what the loops call)."""
        return int(self.compiled().address)

    def block(self) -> tuple[FunctionPlant, list[float], list[float], list[str]]:
        """``(function, parameter block, x0, state names)`` as the P1 packer expects."""
        self.compiled()
        return self, list(self.params.values()) or [0.0], self.x0.tolist(), self.states

    def _check_chain_form(self) -> None:
        from numba import njit

        fj = self.f if hasattr(self.f, "py_func") else njit(self.f)
        n = len(self.states)
        rng = np.random.default_rng(20160)
        p = np.array(list(self.params.values()) or [0.0])
        dx = np.zeros(n)
        dx2 = np.zeros(n)
        moved = False
        for _ in range(16):
            x = rng.normal(size=n)
            v = np.array([rng.normal()])
            t = float(rng.uniform(0, 10))
            fj(t, x, v, p, dx)
            for i in range(n - 1):
                if not abs(dx[i] - x[i + 1]) <= 1e-12 * max(1.0, abs(x[i + 1])):
                    raise ValueError(
                        f"plant.z: the function plant is not in chain form (ẋ{i + 1} ≠ "
                        f"x{i + 2} at a test point), so z = x are not P1's canonical "
                        "coordinates; give z(t, x, p, out) (docs/plants.md)")
            fj(t, x, v + 1e-3, p, dx2)
            moved |= abs(dx2[n - 1] - dx[n - 1]) > 0.0
        if not moved:
            raise ValueError(f"plant.f: ẋ{n} does not change with the input {self.inputs[0]} "
                             "at any test point: relative degree is not n (spec §1.2)")

    def call(self, addr: int, what: int, t: float, x: np.ndarray, u: np.ndarray,
             pp: np.ndarray, out: np.ndarray) -> None:
        """Python stand-in of the compiled call (interpreted loops; ``addr`` unused)."""
        if what == DERIV:
            self.f(t, x, u, pp, out)
        elif what == CANON:
            if self.z is None:
                out[:] = x[: out.size]
            else:
                self.z(t, x, pp, out)

    def __repr__(self) -> str:
        return f"FunctionPlant({self.description!r}, states={self.states})"


def _wrap(f: Callable[..., Any], z: Callable[..., Any] | None, nx: int, npar: int) -> Any:
    """A ``cfunc`` with the plant signature calling the user's ``f`` (and ``z``)."""
    from numba import carray, cfunc, njit

    fj = f if hasattr(f, "py_func") else njit(f)
    if z is None:
        zj = _z_is_x(njit)
    else:
        zj = z if hasattr(z, "py_func") else njit(z)
    npar = max(npar, 1)

    @cfunc(PLANT_SIGNATURE, error_model="numpy")
    def wrapper(what, t, xp, up, pp, outp):  # pragma: no cover - compiled
        x = carray(xp, (nx,))
        u = carray(up, (1,))
        p = carray(pp, (npar,))
        out = carray(outp, (nx,))
        if what == DERIV:
            fj(t, x, u, p, out)
        elif what == CANON:
            zj(t, x, p, out)

    return wrapper


def _z_is_x(njit: Any) -> Any:
    """``z = x`` (the chain form, after :meth:`FunctionPlant._check_chain_form`)."""

    @njit
    def z_is_x(t, x, p, out):  # pragma: no cover - compiled
        for i in range(out.size):
            out[i] = x[i]

    return z_is_x


def plant(*, states: Sequence[str], inputs: Sequence[str], outputs: Sequence[str],
          x0: Sequence[float], params: Mapping[str, float] | None = None,
          z: Callable[..., Any] | None = None,
          description: str = "") -> Callable[[Callable[..., Any]], FunctionPlant]:
    """Decorator: a numba-compatible ``f(t, x, v, p, dx)`` as a compiled SISO plant.

    Returns
    -------
    callable
        Turns the decorated function into a :class:`FunctionPlant`; pass it as
        ``ds.simulate(sc, plant=…)`` or ``ds.simulate_batch(sc, overrides, plant=…)``.
    """

    def deco(f: Callable[..., Any]) -> FunctionPlant:
        return FunctionPlant(f, states, inputs, outputs, x0, params, z, description)

    return deco
