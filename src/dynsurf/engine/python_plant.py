"""Plants written in plain Python, run through the *same* closed-loop code, interpreted.

The compiled loop cannot call a Python function.  Instead of keeping a second, Python copy of
the step loop (which could drift from the compiled one), :func:`interpreted_kernel` builds
new function objects from the very code objects of the step loop and the P1
family, with their global name ``call_plant`` (the call of a compiled plant by address,
:mod:`dynsurf.core.fnptr`) bound to the user's functions.  Every equation of the controller,
actuator and reference still runs compiled; the step loop and the plant run in the
interpreter, roughly 100× slower than a compiled plant.

Examples
--------
>>> import numpy as np
>>> def f(t, x, v, prm):            # a pendulum driven by v
...     return np.array([x[1], -prm["g"] * np.sin(x[0]) + v])
>>> pend = PythonPlant(f, order=2, x0=[0.0, 0.0], params={"g": 9.81})
>>> # ds.simulate(scenario_with_plant_type_python, plant=pend)
"""

from __future__ import annotations

import types
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from dynsurf.core.fnptr import CANON, DERIV
from dynsurf.engine import kernel
from dynsurf.loops import chen2016


class PythonPlant:
    """A SISO plant given as Python callables.

    Parameters
    ----------
    f : callable
        ``f(t, x, v, params) -> dx``: state derivative under the actuator output ``v``.
    order : int
        Order ``n`` of the canonical form (number of controller steps).
    x0 : sequence of float
        Initial state (its length is the state size).
    z : callable, optional
        ``z(x, params) -> z_1..z_n``, the canonical coordinates the controller feeds back.
        Default: the first ``order`` states.
    params : dict, optional
        Passed to ``f`` and ``z`` unchanged.
    state_names : sequence of str, optional
        Names of the states (default ``x1, x2, …``).
    """

    def __init__(self, f: Callable[..., Any], order: int, x0: Sequence[float],
                 z: Callable[..., Any] | None = None, params: dict[str, Any] | None = None,
                 state_names: Sequence[str] | None = None) -> None:
        if not callable(f):
            raise ValueError("plant.f must be callable f(t, x, v, params) -> dx")
        if z is not None and not callable(z):
            raise ValueError("plant.z must be callable z(x, params) -> z")
        x0a = np.asarray(x0, dtype=float).ravel()
        if not np.all(np.isfinite(x0a)):
            raise ValueError(f"plant.x0 must be finite (got {x0a.tolist()})")
        if not 2 <= order <= 9:
            raise ValueError(f"plant.order must be in 2..9 (got {order})")
        if z is None and x0a.size < order:
            raise ValueError(f"plant.x0 has {x0a.size} states, fewer than order {order}; "
                             "give z(x, params) to define the canonical coordinates")
        self.f = f
        self.z = z
        self.order = int(order)
        self.x0 = x0a
        self.params = dict(params or {})
        self.state_names = list(state_names) if state_names is not None else [
            f"x{i + 1}" for i in range(x0a.size)]
        if len(self.state_names) != x0a.size:
            raise ValueError("plant.state_names must have one name per state")
        dx = np.asarray(f(0.0, x0a.copy(), 0.0, self.params), dtype=float).ravel()
        if dx.shape != x0a.shape:
            raise ValueError(f"plant.f returned {dx.size} derivatives for {x0a.size} states")

    def block(self) -> tuple[PythonPlant, list[float], list[float], list[str]]:
        """``(plant function, parameter block, x0, state names)`` as the packer expects."""
        return self, [0.0], self.x0.tolist(), self.state_names

    def call(self, addr: int, what: int, t: float, x: np.ndarray, u: np.ndarray,
             pp: np.ndarray, out: np.ndarray) -> None:
        """Stand-in for :func:`dynsurf.core.fnptr.call_plant` (``addr`` unused)."""
        if what == DERIV:
            out[:] = self.f(t, x, u[0], self.params)
        elif what == CANON:
            if self.z is None:
                out[:] = x[: out.size]
            else:
                out[:] = self.z(x, self.params)


def _rebind(func: Any, **names: Any) -> types.FunctionType:
    """``func``'s Python code with some globals replaced (the kernel's own rebinding helper)."""
    py = getattr(func, "py_func", func)
    return kernel._function(py, py.__name__, **names)


def interpreted_kernel(plant: PythonPlant) -> Callable[..., int]:
    """The kernel's own code, interpreted, with the P1 family's plant calls bound to ``plant``.

    Every family function whose code names the law evaluation or the plant call is rebound
    (found from its code, not listed: a compiled one left in would call the plant by an
    address a Python plant does not have); the others only read the work array and stay
    compiled.
    """
    ev = _rebind(chen2016._evaluate, call_plant=plant.call)

    def bound(name: str) -> Any:
        fn = getattr(chen2016, name)
        names = getattr(fn, "py_func", fn).__code__.co_names
        if "_evaluate" in names or "call_plant" in names:
            return _rebind(fn, _evaluate=ev, call_plant=plant.call)
        return fn

    fam = types.SimpleNamespace(**{name: bound(name) for name in (
        "init", "rhs", "control", "step_end", "signals", "stage_signals", "switching")})
    py_kernel, _ = kernel.loop_functions("python_plant", fam, kinks=True)
    return py_kernel
