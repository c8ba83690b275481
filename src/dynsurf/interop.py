"""python-control interoperability: dynsurf's plant, controller and closed loop as ``nlsys``.

:func:`to_control` turns a scenario into a :class:`control.NonlinearIOSystem` with named
inputs, outputs and states; :func:`from_control` turns a continuous-time python-control
model into a :class:`~dynsurf.PythonPlant` for a P1 (``chen2016``) scenario::

    import control as ct
    from dynsurf import interop

    cl = interop.to_control(sc, "closed_loop")           # discrete time, dt = Ts
    T = np.arange(301) * cl.dt
    resp = ct.input_output_response(cl, T, X0=interop.initial_state(sc, "closed_loop"))
    resp.outputs[cl.output_labels.index("e")]            # ds.simulate's e, bit for bit

Conventions (docs/interop.md):

* ``part="plant"``: continuous time; ``ẋ = f(t, x, v)`` is the plant's compiled ``DERIV``,
  the states are the plant's, the outputs are the plant's states (what the controller
  measures) plus ``y`` when the plant's output is an expression rather than a state.  With
  ``actuator=True`` a *static* actuator chain (saturation, smooth saturation, dead zone) is
  applied to the inputs first; a chain with memory is refused.
* ``part="controller"``: discrete time with ``dt = Ts``; the state is
  :attr:`dynsurf.Controller.state` (``[t_last, loop x, m, w]``), the update is one
  :meth:`~dynsurf.Controller.step` (or the reset when ``t_last`` is NaN), the output is the
  control computed at that sample from that measurement: ``y[k]`` depends on ``u[k]``
  (direct feedthrough, the zero-order hold of the sampled simulation); ``delay=True``
  outputs the control held in the state instead (``y[k]`` = control of sample ``k − 1``).
* ``part="closed_loop"``: python-control cannot interconnect a continuous plant with a
  discrete controller (``ValueError: Systems have incompatible timebases``), so the closed
  loop is one discrete-time system with ``dt = Ts`` and no inputs: its update is the
  controller's step at ``t_k`` followed by the plant and actuator chain integrated over
  ``[t_k, t_k + Ts)`` by the simulation kernel's own RK4 (the code of
  :class:`dynsurf.PlantSimulator`); its outputs are the loop's signals at ``t_k``, the rows
  of ``ds.simulate`` in sampled timing.

Sample times are taken on the scenario's grid ``k·dt`` (python-control's ``np.arange(n)·Ts``
differs from the kernel's ``k·dt`` in the last bits): a time more than ``1e-6·dt`` off the
grid is refused.

python-control is optional: importing this module does not import it; every function raises
an :class:`ImportError` naming the extra (``pip install 'dynsurf[control]'``) when it is
missing.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from dynsurf.core.layout import OK
from dynsurf.scenarios.schema import Scenario

if TYPE_CHECKING:  # pragma: no cover
    import control

    from dynsurf.engine.python_plant import PythonPlant

__all__ = ["from_control", "initial_state", "to_control"]

Part = Literal["plant", "controller", "closed_loop"]
_PARTS = ("plant", "controller", "closed_loop")

#: memoised controller steps kept per system (python-control evaluates the output and the
#: update of a discrete system at the same point; an interconnect evaluates it several times)
_MEMO_SIZE = 8


def _control() -> Any:
    """The ``control`` module, or an ImportError naming dynsurf's extra."""
    try:
        import control
    except ImportError as err:
        raise ImportError("dynsurf.interop needs python-control, an optional dependency of "
                          "dynsurf: pip install 'dynsurf[control]'") from err
    return control


def _scenario(scenario: Scenario | str) -> Scenario:
    from dynsurf.engine.simulate import _scenario_arg

    return _scenario_arg(scenario)


def _check_part(part: str) -> None:
    if part not in _PARTS:
        raise ValueError(f"to_control: part must be one of {', '.join(_PARTS)} (got {part!r})")


def _grid(t: float, dt: float, what: str) -> tuple[int, float]:
    """``(k, k·dt)``: the kernel's time nearest to ``t``, refused when ``t`` is off the grid."""
    k = round(float(t) / dt)
    tk = k * dt
    if not abs(float(t) - tk) <= 1e-6 * dt:
        raise ValueError(f"{what}: t = {t!r} is not on the scenario's time grid k·dt "
                         f"(dt = {dt!r}); sample at multiples of dt")
    return k, tk


# ------------------------------------------------------------------------------ the plant
def _static_chain(sc: Scenario, part_name: str) -> Callable[[np.ndarray], np.ndarray]:
    """The actuator chains of all channels as one memoryless map ``u -> v`` (compiled)."""
    from dynsurf.blocks.actuator_chain import BLOCK_KINDS, MEMORY_SIZE, chain_eval, chain_layout

    layouts = []
    for j in range(len(sc.plant.inputs)):
        blocks = sc.chain_blocks(j)
        for i, b in enumerate(blocks):
            if MEMORY_SIZE[BLOCK_KINDS[b.kind]]:
                raise ValueError(
                    f"{part_name}: {sc.chain_name(i)} ({b.kind}) has memory, which a "
                    "memoryless input map cannot hold; use actuator=False (inputs: the "
                    "chain's output) or part='closed_loop' (chain integrated with the plant)")
        lay = chain_layout(blocks, 0)
        layouts.append((np.asarray(lay.p_block if lay.p_block else [0.0], dtype=float),
                        np.asarray(lay.ip_words, dtype=np.int64)))
    mem = np.zeros(1)
    cand = np.zeros(1)

    def apply(u: np.ndarray) -> np.ndarray:
        v = np.empty(len(layouts))
        for j, (p, ip) in enumerate(layouts):
            v[j] = chain_eval(float(u[j]), 0.0, False, p, ip, 0, mem, 0, cand, 0)[0]
        return v

    return apply


def _plant_system(sc: Scenario, actuator: bool, name: str | None) -> Any:
    ct = _control()
    from dynsurf.core.fnptr import CANON, DERIV
    from dynsurf.plants.analysis import compiled_plant

    plant = sc.plant
    if plant.type != "expr":
        raise ValueError("to_control: plant.type 'python' has no compiled plant; write the "
                         "plant as plant.type 'expr' (docs/plants.md)")
    family = sc.controller.type
    fn = compiled_plant(plant, family)
    nx = len(plant.states)
    pnames = list(plant.params)
    chain = _static_chain(sc, "to_control(part='plant', actuator=True)") if actuator else None
    if chain is not None:
        from dynsurf.engine.simulate import pack

        inputs = list(pack(sc).control_names)
    else:
        inputs = list(plant.inputs)
    # outputs: every state (what the controller measures), and y when it is not a state
    extra_y = family == "chen2016" and plant.outputs[0] not in plant.states
    outputs = list(plant.states) + (["y"] if extra_y else [])

    def updfcn(t: float, x: np.ndarray, u: np.ndarray, params: dict[str, float]) -> np.ndarray:
        v = u if chain is None else chain(u)
        return fn.evaluate(DERIV, t, x, v, [params[k] for k in pnames], nx)

    def outfcn(t: float, x: np.ndarray, u: np.ndarray, params: dict[str, float]) -> np.ndarray:
        xs = np.array(x, dtype=float)
        if not extra_y:
            return xs
        y = fn.evaluate(CANON, t, x, [0.0], [params[k] for k in pnames], 1)  # z1 = y
        return np.concatenate([xs, y])

    return ct.nlsys(updfcn, outfcn, inputs=inputs, outputs=outputs,
                    states=list(plant.states), dt=0, params=dict(plant.params),
                    name=name or "dynsurf_plant")


# ------------------------------------------------------------------------- the controller
class _Step:
    """One :meth:`Controller.step` as a pure function of ``(t, state, measurement)``.

    A state whose first entry (``t_last``) is NaN is a controller not yet reset: the step is
    then :meth:`Controller.reset` at ``t``.  Results are memoised on the exact arguments.
    """

    def __init__(self, sc: Scenario) -> None:
        from dynsurf.engine.realtime import Controller

        self.ctl = Controller(sc)
        lp = self.ctl._loop  # layout of Controller.state: [t_last, x (nx), m (nm), w (nw)]
        self.nxp = lp.nxp
        self.nx = lp.x.size
        self.nm = lp.m.size
        self.held = 1 + self.nx + np.asarray(lp.held, dtype=np.int64)
        self.dt = lp.dt
        self.initial = self.ctl.state  # before any reset: t_last = nan
        self.signal_names = list(lp.packed.signal_names)
        self.state_names = (["t_last"] + [f"loop_{n}" for n in lp.packed.state_names]
                            + [f"m[{i}]" for i in range(self.nm)]
                            + [f"w[{i}]" for i in range(lp.w.size)])
        self._memo: dict[tuple[float, bytes, bytes], tuple[np.ndarray, np.ndarray,
                                                           np.ndarray]] = {}

    def __call__(self, t: float, state: np.ndarray,
                 meas: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(state after the sample, control, signals)`` of the sample at ``t``."""
        s = np.ascontiguousarray(state, dtype=float).reshape(-1)
        m = np.ascontiguousarray(meas, dtype=float).reshape(-1)
        key = (float(t), s.tobytes(), m.tobytes())
        got = self._memo.get(key)
        if got is not None:
            return got
        ctl = self.ctl
        if s.size != self.initial.size:
            raise ValueError(f"dynsurf controller: expected a state of {self.initial.size} "
                             f"values, got {s.size}")
        if math.isnan(s[0]):
            u = ctl.reset(t, m)
        else:
            if not t > s[0]:
                raise ValueError(f"dynsurf controller: sample t = {t!r} is not after the "
                                 f"state's last sample t_last = {s[0]!r}; start from "
                                 "initial_state(scenario, ...) (t_last = nan: not reset yet)")
            ctl.set_state(s)
            u = ctl.step(t, m)
        got = (ctl.state, u.copy(), ctl._loop.sig.copy())
        if len(self._memo) >= _MEMO_SIZE:
            self._memo.pop(next(iter(self._memo)))
        self._memo[key] = got
        return got


def _controller_system(sc: Scenario, delay: bool, name: str | None) -> Any:
    ct = _control()
    from dynsurf.engine.realtime import ControllerStopped

    step = _Step(sc)
    ctl = step.ctl

    def updfcn(t: float, x: np.ndarray, u: np.ndarray, params: dict[str, Any]) -> np.ndarray:
        _, tk = _grid(t, step.dt, "dynsurf controller")
        return step(tk, x, u)[0].copy()  # the memo keeps its own

    def outfcn(t: float, x: np.ndarray, u: np.ndarray, params: dict[str, Any]) -> np.ndarray:
        held = np.asarray(x, dtype=float)[step.held]
        if delay:
            return held
        _, tk = _grid(t, step.dt, "dynsurf controller")
        try:
            return step(tk, x, u)[1].copy()
        except (ValueError, ControllerStopped):
            # an interconnect first evaluates outputs with provisional inputs (zeros): a
            # finite placeholder keeps its fixed-point iteration going; the update at the
            # same point raises the error
            return held

    return ct.nlsys(updfcn, outfcn, inputs=list(ctl.measurement_names),
                    outputs=list(ctl.control_names), states=step.state_names, dt=ctl.Ts,
                    name=name or "dynsurf_controller")


# ------------------------------------------------------------------------ the closed loop
class _ClosedLoop:
    """Controller step at ``t_k``, then plant and chain over ``[t_k, t_k + Ts)`` (kernel RK4)."""

    def __init__(self, sc: Scenario) -> None:
        from dynsurf.engine.realtime import _Loop
        from dynsurf.engine.simulate import pack

        self.step = _Step(sc)
        self.plant = _Loop(sc, pack(sc))  # the loop of a PlantSimulator
        pl = self.plant
        self.nxp = pl.nxp
        self.nm = pl.m.size
        self.state_names = (list(pl.packed.state_names[: self.nxp])
                            + [f"plant_m[{i}]" for i in range(self.nm)]
                            + self.step.state_names)
        self.initial = np.concatenate([pl.packed.x0[: self.nxp], pl.packed.m0,
                                       self.step.initial])

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x = np.asarray(x, dtype=float).reshape(-1)
        a = self.nxp
        b = a + self.nm
        return x[:a], x[a:b], x[b:]

    def output(self, t: float, x: np.ndarray) -> np.ndarray:
        _, tk = _grid(t, self.step.dt, "dynsurf closed loop")
        xp, _, xc = self.split(x)
        return self.step(tk, xc, xp)[2].copy()

    def update(self, t: float, x: np.ndarray) -> np.ndarray:
        from dynsurf.engine.realtime import OP_ADVANCE, ControllerStopped

        k, tk = _grid(t, self.step.dt, "dynsurf closed loop")
        xp, pm, xc = self.split(x)
        xc_new, u, _ = self.step(tk, xc, xp)
        pl = self.plant
        nx = pl.x.size
        pl.x[: self.nxp] = xp
        pl.x[self.nxp :] = xc_new[1 + self.nxp : 1 + nx]  # not read by the plant's integration
        # just reset: the plant side takes the controller's chain memory (PlantSimulator.sync)
        pl.m[:] = xc_new[1 + nx : 1 + nx + self.nm] if math.isnan(xc[0]) else pm
        pl.u[:] = u
        st = pl.call(OP_ADVANCE, 0.0, pl.n_sub, k)  # steps k … k+n_sub−1 at j·dt, as the kernel
        if st != OK:
            raise ControllerStopped(pl.status())
        return np.concatenate([pl.x[: self.nxp], pl.m, xc_new])


def _closed_loop_system(sc: Scenario, name: str | None) -> Any:
    ct = _control()
    loop = _ClosedLoop(sc)

    def updfcn(t: float, x: np.ndarray, u: np.ndarray, params: dict[str, Any]) -> np.ndarray:
        return loop.update(t, x)

    def outfcn(t: float, x: np.ndarray, u: np.ndarray, params: dict[str, Any]) -> np.ndarray:
        return loop.output(t, x)

    return ct.nlsys(updfcn, outfcn, inputs=0, outputs=loop.step.signal_names,
                    states=loop.state_names, dt=loop.step.ctl.Ts,
                    name=name or "dynsurf_closed_loop")


# ------------------------------------------------------------------------------ public API
def to_control(scenario: Scenario | str, part: Part = "plant", *, actuator: bool = False,
               delay: bool = False, name: str | None = None) -> control.NonlinearIOSystem:
    """A part of a scenario's closed loop as a python-control ``NonlinearIOSystem``.

    Parameters
    ----------
    scenario : Scenario or str
        A validated scenario, a built-in name or a TOML path (expression plant).
    part : {"plant", "controller", "closed_loop"}
        ``"plant"``: continuous time, ``ẋ = f(t, x, v)`` (the compiled ``DERIV``); inputs
        the plant's inputs (the actuator chain's output), states the plant's, outputs every
        state (plus ``y`` when the output is not a state); parameters ``params`` = the
        plant's (overridable through python-control's ``params=``).
        ``"controller"``: discrete time, ``dt = Ts``; inputs the measured plant states,
        outputs the controls, state :attr:`dynsurf.Controller.state`.
        ``"closed_loop"``: discrete time, ``dt = Ts``, no inputs; state ``[plant states,
        plant-side step memory, controller state]``, outputs the loop's signals.
    actuator : bool
        ``part="plant"`` only: apply the scenario's actuator chain to the inputs (which are
        then the controls ``u``); refused for a chain with memory (backlash, rate limit,
        lag).
    delay : bool
        ``part="controller"`` only: output the control held in the state (computed at the
        previous sample, no feedthrough) instead of the control of this sample.
    name : str, optional
        The system's name (default ``dynsurf_plant``, ``dynsurf_controller``,
        ``dynsurf_closed_loop``).

    Returns
    -------
    control.NonlinearIOSystem

    Raises
    ------
    ImportError
        python-control is not installed (``pip install 'dynsurf[control]'``).
    ValueError
        One line: an unknown part, a Python plant, a chain with memory with
        ``actuator=True``, an option that does not apply to ``part``.

    Notes
    -----
    The discrete systems start from :func:`initial_state` (python-control's default zero
    state is not a controller state).  Their times must lie on the scenario's ``k·dt`` grid.
    """
    _control()
    _check_part(part)
    sc = _scenario(scenario)
    if actuator and part != "plant":
        raise ValueError(f"to_control: actuator=True applies to part='plant' (got {part!r}); "
                         "the controller and closed loop hold the chain already")
    if delay and part != "controller":
        raise ValueError(f"to_control: delay=True applies to part='controller' (got {part!r})")
    if part == "plant":
        return _plant_system(sc, actuator, name)
    if part == "controller":
        return _controller_system(sc, delay, name)
    return _closed_loop_system(sc, name)


def initial_state(scenario: Scenario | str, part: Part = "closed_loop",
                  x0: Sequence[float] | None = None) -> np.ndarray:
    """The state a system of :func:`to_control` starts from (python-control's ``X0``).

    Parameters
    ----------
    scenario : Scenario or str
        The scenario given to :func:`to_control`.
    part : {"plant", "controller", "closed_loop"}
        The part.
    x0 : sequence of float, optional
        The plant's initial states (default the scenario's ``plant.x0``); not used by
        ``"controller"``, whose first update resets it from its first measurement.

    Returns
    -------
    ndarray
        ``"plant"``: the plant states.  ``"controller"``: a controller state with
        ``t_last = nan`` (not reset: the first update is :meth:`dynsurf.Controller.reset`).
        ``"closed_loop"``: ``[x0, the plant side's initial step memory, that controller
        state]``.
    """
    _control()
    _check_part(part)
    sc = _scenario(scenario)
    if part == "plant":
        xp = np.asarray(sc.plant.x0 if x0 is None else x0, dtype=float).reshape(-1)
        if xp.size != len(sc.plant.states):
            raise ValueError(f"initial_state: x0 has {xp.size} values for "
                             f"{len(sc.plant.states)} states ({', '.join(sc.plant.states)})")
        return xp
    if part == "controller":
        return _Step(sc).initial
    loop = _ClosedLoop(sc)
    out = loop.initial.copy()
    if x0 is not None:
        xp = np.asarray(x0, dtype=float).reshape(-1)
        if xp.size != loop.nxp:
            raise ValueError(f"initial_state: x0 has {xp.size} values for {loop.nxp} plant "
                             f"states ({', '.join(loop.state_names[: loop.nxp])})")
        out[: loop.nxp] = xp
    return out


def from_control(sys: control.NonlinearIOSystem, x0: Sequence[float] | None = None, *,
                 scenario: Scenario | str | None = None,
                 z: Callable[..., Any] | None = None,
                 params: dict[str, Any] | None = None) -> PythonPlant:
    """A continuous-time python-control model as the plant of a P1 (``chen2016``) scenario.

    The system's update function becomes the plant's ``f`` (run interpreted, through
    ``ds.simulate(sc, plant=...)``): ``f(t, x, v, params) = sys.dynamics(t, x, [v], params)``.

    Parameters
    ----------
    sys : control.NonlinearIOSystem
        ``control.nlsys(...)`` or ``control.ss(...)``, continuous time, one input (the
        actuator output ``v``) and one output ``y``.
    x0 : sequence of float, optional
        Initial state (default the scenario's ``plant.x0`` when its size fits, else zeros).
    scenario : Scenario or str, optional
        The scenario the plant is for: its order is checked against the system's states.
    z : callable, optional
        ``z(x, params) -> z_1..z_n``, P1's canonical coordinates (``z_1 = y``, ``z_{i+1} =
        ż_i``); required when the number of states is not the controller's order.  Default:
        the states themselves (then ``y`` must be the first state).
    params : dict, optional
        Parameter values passed to the system's functions (over ``sys.params``).

    Returns
    -------
    PythonPlant

    Raises
    ------
    ImportError
        python-control is not installed.
    TypeError
        ``sys`` is not a ``control.NonlinearIOSystem``.
    ValueError
        One line: a discrete-time system, not one input and one output, a number of states
        that does not fit the order (without ``z``), ``x0`` of the wrong size, an output that
        is not ``z_1``.
    """
    ct = _control()
    from dynsurf.engine.python_plant import PythonPlant

    if not isinstance(sys, ct.NonlinearIOSystem):
        hint = "; convert it with control.ss(...)" if isinstance(sys, ct.LTI) else ""
        raise TypeError(f"from_control: expected a control.NonlinearIOSystem (nlsys or ss), "
                        f"got {type(sys).__name__}{hint}")
    if ct.isdtime(sys, strict=True):
        raise ValueError(f"from_control: {sys.name} is discrete-time (dt = {sys.dt!r}); "
                         "dynsurf integrates the plant in continuous time: give a "
                         "continuous-time system (dt = 0)")
    if sys.ninputs != 1:
        raise ValueError(f"from_control: a P1 (chen2016) plant has 1 input (the actuator "
                         f"output v); {sys.name} has {sys.ninputs} "
                         f"({', '.join(sys.input_labels)})")
    if sys.noutputs != 1:
        raise ValueError(f"from_control: a P1 (chen2016) plant has 1 output y; {sys.name} has "
                         f"{sys.noutputs} ({', '.join(sys.output_labels)})")
    nx = sys.nstates
    if not nx:
        raise ValueError(f"from_control: {sys.name} has no states (declare states=...)")
    sc = _scenario(scenario) if scenario is not None else None
    if sc is not None and sc.controller.type != "chen2016":
        raise ValueError(f"from_control: a python-control plant runs under P1 (chen2016) "
                         f"controllers; the scenario's controller is {sc.controller.type!r}")
    prm = {**sys.params, **(params or {})}
    if x0 is None:
        sx0 = list(sc.plant.x0) if sc is not None and sc.plant.type == "expr" else []
        xa = np.asarray(sx0 if len(sx0) == nx else np.zeros(nx), dtype=float)
    else:
        xa = np.asarray(x0, dtype=float).reshape(-1)
    if xa.size != nx:
        raise ValueError(f"from_control: x0 has {xa.size} values for {nx} states "
                         f"({', '.join(sys.state_labels)})")
    if z is None:
        order = nx
        if sc is not None and sc.plant.order != nx:
            raise ValueError(f"from_control: {sys.name} has {nx} states but the scenario's "
                             f"controller has order {sc.plant.order}; give z(x, params) -> "
                             f"z1..z{sc.plant.order} (P1's canonical coordinates)")
    else:
        order = int(np.asarray(z(xa.copy(), prm), dtype=float).reshape(-1).size)
        if sc is not None and sc.plant.order != order:
            raise ValueError(f"from_control: z returns {order} coordinates but the scenario's "
                             f"controller has order {sc.plant.order}")
    if not 2 <= order <= 9:
        raise ValueError(f"from_control: P1's order (number of canonical coordinates) must be "
                         f"in 2..9; {sys.name} gives {order}")
    _check_output(sys, xa, z, prm)

    def f(t: float, x: np.ndarray, v: float, p: dict[str, Any]) -> np.ndarray:
        return sys.dynamics(t, x, [v], params=p or None)

    return PythonPlant(f, order=order, x0=xa, z=z, params=prm,
                       state_names=list(sys.state_labels))


def _check_output(sys: Any, x0: np.ndarray, z: Callable[..., Any] | None,
                  prm: dict[str, Any]) -> None:
    """Refuse a system whose output is not ``z_1`` (checked at ``x0`` and nearby points)."""
    rng = np.random.default_rng(0)
    scale = 1.0 + np.abs(x0)
    for j in range(4):
        x = x0 if j == 0 else x0 + scale * rng.uniform(-0.5, 0.5, x0.size)
        z1 = float(np.asarray(z(x.copy(), prm) if z is not None else x, dtype=float)[0])
        for u in (0.0, 1.0):
            y = float(np.asarray(sys.output(0.0, x, [u], params=prm or None), dtype=float)
                      .reshape(-1)[0])
            if not abs(y - z1) <= 1e-9 * (1.0 + abs(z1)):
                what = "z1 (first of z)" if z is not None else f"z1 = {sys.state_labels[0]}"
                raise ValueError(f"from_control: {sys.name}'s output at x = "
                                 f"{np.round(x, 6).tolist()}, u = {u} is {y!r}, not {what} "
                                 f"= {z1!r}; P1 feeds back z = (y, ẏ, …): give z(x, params)")
