"""The one entry point: a validated scenario in, a :class:`~dynsurf.results.Result` out."""

from __future__ import annotations

import math
import os
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from dynsurf.core.layout import ACC_SIZE, DIVERGED, IP_NSIG, IP_NW, OK
from dynsurf.core.packing import Packed
from dynsurf.engine import dispatch
from dynsurf.results.result import Result, Status
from dynsurf.scenarios.loader import scenario_dict
from dynsurf.scenarios.schema import Scenario

OnFailure = Literal["warn", "raise", "ignore"]


def pack(sc: Scenario, plant: Any = None) -> Packed:
    """Pack a scenario for the kernel, choosing the closed-loop family by controller type."""
    if sc.controller.type == "chen2016":
        from dynsurf.loops.chen2016_pack import pack_chen2016

        if sc.plant.type == "python" and plant is None:
            raise ValueError("plant.type = 'python' needs simulate(..., plant=PythonPlant(...))")
        if plant is not None and plant.order != sc.plant.order:
            raise ValueError(f"plant.order: the Python plant has order {plant.order} but the "
                             f"scenario's controller expects {sc.plant.order}")
        override = plant.block() if plant is not None else None
        return pack_chen2016(sc, override)
    if sc.controller.type == "liu2016":
        from dynsurf.loops.liu2016_pack import pack_liu2016

        if plant is not None:
            raise ValueError("plant: a function or Python plant is SISO; controller.type "
                             "'liu2016' needs an expression plant (plant.type 'expr' with "
                             "plant.strict_feedback)")
        return pack_liu2016(sc)
    raise ValueError(f"controller.type {sc.controller.type!r} has no closed-loop family")


def _where(packed: Packed, index: float) -> str:
    i = int(index)
    if i >= 0:
        if i >= len(packed.state_names):
            return "state"
        return f"state {packed.state_names[i]!r}"
    j = -1 - i
    return f"signal {packed.signal_names[j]!r}" if j < len(packed.signal_names) else "signal"


def status_of(packed: Packed, info: np.ndarray) -> Status:
    """Decode the kernel's ``info`` vector into a :class:`Status`."""
    code = int(info[0])
    if code == OK:
        return Status()
    if code == DIVERGED:
        where = _where(packed, info[2])
    else:
        where = packed.extra.get("describe_index", lambda c, i: f"index {int(i)}")(code, info[2])
    return Status(code=code, time=float(info[1]), where=where, value=float(info[3]))


def _settings(sc: Scenario, packed: Packed, wall: float, engine: str) -> dict[str, Any]:
    s = sc.simulation
    out = {"solver": s.solver, "dt": s.dt, "t_final": s.t_final, "timing": s.timing,
           "Ts": s.Ts, "record_every": s.record_every, "t_window": s.t_window,
           "engine": engine, "wall_time_s": wall}
    if s.solver == "adaptive":
        out.update(method=s.method, rtol=s.rtol, atol=s.atol)
    out.update({k: v for k, v in packed.extra.items() if not callable(v)})
    # where every tagged or overridden value came from (files' {value, tag, note}; overrides)
    out["provenance"] = {k: dict(v) for k, v in sc.provenance.items()}
    return out


def _finish(res: Result, on_failure: OnFailure) -> Result:
    if not res.ok:
        if on_failure == "raise":
            res.raise_for_status()
        elif on_failure == "warn":
            warnings.warn(f"simulation stopped: {res.status.message}", RuntimeWarning,
                          stacklevel=3)
    return res


def simulate(sc: Scenario, *, record: bool = True, plant: Any = None,
             on_failure: OnFailure = "warn") -> Result:
    """Simulate one closed loop.

    Parameters
    ----------
    sc : Scenario
        A validated scenario (:func:`dynsurf.load`, :func:`dynsurf.scenario`).
    record : bool
        Keep the time series (otherwise only the initial sample and online metrics).
    plant : FunctionPlant or PythonPlant, optional
        A plant replacing the scenario's (SISO, ``chen2016`` controllers): a
        :func:`dynsurf.plant`-decorated numba function runs compiled like an expression
        plant; a :class:`~dynsurf.PythonPlant` (arbitrary Python) runs the loop interpreted
        (about two orders of magnitude slower, see :mod:`dynsurf.engine.python_plant`).
    on_failure : {"warn", "raise", "ignore"}
        What to do when the run stops early (divergence, bound violation…).  The partial
        result is kept in every case (in ``SimulationStopped.result`` when raising).

    Returns
    -------
    Result

    Examples
    --------
    >>> import dynsurf as ds
    >>> res = ds.simulate(ds.scenario("chen2016/smd-case1"))  # doctest: +SKIP
    >>> res.metrics()["IAE"]  # doctest: +SKIP
    """
    sc = _scenario_arg(sc)
    if plant is not None and type(plant).__module__.split(".")[0] == "control":
        from dynsurf.interop import from_control  # a python-control system as the plant

        plant = from_control(plant, scenario=sc)
    if on_failure not in ("warn", "raise", "ignore"):
        raise ValueError(f"on_failure must be 'warn', 'raise' or 'ignore' (got {on_failure!r})")
    packed = pack(sc, plant)
    interpreted = plant is not None and not hasattr(plant, "compiled")
    if sc.simulation.solver == "adaptive":
        if interpreted:
            raise ValueError("solver='adaptive' does not take a Python plant; use rk4")
        return _finish(_simulate_adaptive(sc, packed), on_failure)
    if sc.simulation.solver == "dopri5":  # compiled adaptive pair (engine/dopri.py)
        if interpreted:
            raise ValueError("solver='dopri5' does not take a Python plant; use rk4")
        from dynsurf.engine.dopri import simulate_dopri

        return _finish(simulate_dopri(sc, packed), on_failure)
    kernel = dispatch.kernel_for(packed.ip)
    engine = "compiled"
    if interpreted:
        from dynsurf.engine.python_plant import interpreted_kernel

        kernel = interpreted_kernel(plant)
        engine = "interpreted (Python plant)"
    ks = kernel_settings(sc)
    check_size(packed, ks, record)
    out = run_packed(packed, ks, record, kernel)
    res = make_result(sc, packed, ks, out.done, out.sig_rec, out.acc, out.info, record,
                      out.wall, engine)
    if plant is not None:  # the scenario's own plant did not run: say which one did
        res.scenario["plant"] = user_plant_record(plant)
    return _finish(res, on_failure)


def user_plant_record(plant: Any) -> dict[str, Any]:
    """What a result records as its ``plant`` when ``simulate(..., plant=...)`` replaced it.

    ``type`` is ``"function"`` (a :func:`dynsurf.plant` numba function) or ``"python"`` (a
    :class:`~dynsurf.PythonPlant`), never the replaced scenario's plant; such a result cannot
    be rerun from its files alone (the plant is code, not data).
    """
    kind = "function" if hasattr(plant, "compiled") else "python"
    fn = getattr(plant, "f", None)
    name = getattr(fn, "__qualname__", None) or getattr(fn, "__name__", type(plant).__name__)
    rec: dict[str, Any] = {"type": kind, "function": str(name)}
    desc = getattr(plant, "description", "")
    if desc:
        rec["description"] = str(desc)
    params = getattr(plant, "params", None)
    if isinstance(params, dict):
        rec["params"] = {k: v for k, v in params.items() if isinstance(v, int | float | str)}
    return rec


def _scenario_arg(sc: Any) -> Scenario:
    """A Scenario, or a built-in name / TOML path loaded; anything else is a one-line error."""
    if isinstance(sc, Scenario):
        return sc
    if isinstance(sc, (str, Path)):
        from dynsurf.scenarios.loader import load

        return load(sc)
    raise TypeError(f"simulate: expected a Scenario (ds.scenario(name), ds.load(path)) or a "
                    f"built-in name or TOML path (got {type(sc).__name__} {sc!r:.60})")


@dataclass
class KernelOutput:
    """What one kernel call produced (the arrays it filled and its wall time)."""

    done: int
    sig_rec: np.ndarray
    acc: np.ndarray
    info: np.ndarray
    x_end: np.ndarray
    wall: float


def run_packed(packed: Packed, ks: KernelSettings, record: bool,
               kernel: Any = None) -> KernelOutput:
    """Allocate the output arrays of one run and make its kernel call.

    The one place a compiled run is started: :func:`simulate` and
    :func:`dynsurf.engine.batch.simulate_batch` both call it, so a run of a batch gets the
    same kernel with the same arguments as the same run made alone.  The family kernel is
    compiled with ``nogil=True``: calls from several threads run in parallel.
    """
    if kernel is None:
        kernel = dispatch.kernel_for(packed.ip)
    for slot, fn in packed.functions.items():  # addresses are per process (Packed pickles)
        packed.ip[slot] = fn.address
    sig_rec = np.zeros((ks.n_rec if record else 1, int(packed.ip[IP_NSIG])))
    midx = packed.metric_idx
    acc = np.zeros((midx.size, ACC_SIZE))
    info = np.zeros(4)
    x_end = np.zeros_like(packed.x0)
    t_start = time.perf_counter()
    done = kernel(packed.x0, packed.m0, packed.p, packed.ip, 0.0, ks.dt, ks.n_steps,
                  ks.sampled, ks.ts_steps, ks.stride, record, sig_rec, midx, ks.t_window, acc,
                  ks.bound, x_end, info)
    return KernelOutput(int(done), sig_rec, acc, info, x_end, time.perf_counter() - t_start)


@dataclass(frozen=True)
class KernelSettings:
    """The scalar arguments of :func:`~dynsurf.engine.dispatch.run_kernel` for one scenario.

    Shared by :func:`simulate` and :func:`dynsurf.engine.batch.simulate_batch`, so that a run
    of a batch gets exactly the arguments of the same run made alone.
    """

    dt: float
    n_steps: int
    sampled: bool
    ts_steps: int
    stride: int
    t_window: float
    bound: float

    @property
    def n_rec(self) -> int:
        """Rows of the recorded time series of a run that reaches its horizon."""
        return self.n_steps // self.stride + 1


#: Default limits of :func:`check_size` (environment: ``DYNSURF_MAX_RUN_MB``,
#: ``DYNSURF_MAX_STEPS``).
MAX_RUN_MB = 8192.0
MAX_STEPS = 2e9


def _limit(name: str, default: float) -> float:
    raw = os.environ.get(name)
    if raw is None:
        return default
    try:
        val = float(raw)
    except ValueError:
        raise ValueError(f"{name} must be a number (got {raw!r})") from None
    if not val > 0:
        raise ValueError(f"{name} must be > 0 (got {raw!r})")
    return val


def run_memory_mb(packed: Packed, ks: KernelSettings, record: bool) -> float:
    """Estimated memory of one run's outputs in MB (the recorded series dominates)."""
    rows = ks.n_rec if record else 1
    nsig = int(packed.ip[IP_NSIG])
    return (rows * nsig * 8 + rows * 8 + packed.x0.size * 8 * 8) / 1e6


def check_size(packed: Packed, ks: KernelSettings, record: bool) -> None:
    """Refuse, before allocating, a run whose record or length exceeds the limits.

    Raises
    ------
    ValueError
        One line with the estimate, the limit and what to change.
    """
    mb = run_memory_mb(packed, ks, record)
    limit = _limit("DYNSURF_MAX_RUN_MB", MAX_RUN_MB)
    if mb > limit:
        raise ValueError(f"simulation: recording {ks.n_steps:.3g} steps × "
                         f"{int(packed.ip[IP_NSIG])} signals needs ≈ {mb / 1e3:.3g} GB (limit "
                         f"{limit / 1e3:.3g} GB, DYNSURF_MAX_RUN_MB); raise "
                         "simulation.record_every, pass record=False or shorten t_final")
    steps = _limit("DYNSURF_MAX_STEPS", MAX_STEPS)
    if ks.n_steps > steps:
        raise ValueError(f"simulation: t_final/dt = {ks.n_steps:.3g} steps exceeds the limit "
                         f"{steps:.3g} (DYNSURF_MAX_STEPS; ≈ 0.3 µs–4 µs per step); "
                         "shorten t_final or raise dt")


def kernel_settings(sc: Scenario) -> KernelSettings:
    """The kernel's scalar arguments for a fixed-step scenario."""
    s = sc.simulation
    return KernelSettings(
        dt=s.dt, n_steps=s.n_steps, sampled=s.timing == "sampled",
        ts_steps=int(round(s.Ts / s.dt)) if s.timing == "sampled" else 1,
        stride=s.record_every, t_window=math.inf if s.t_window is None else s.t_window,
        bound=s.divergence_bound)


def make_result(sc: Scenario, packed: Packed, ks: KernelSettings, done: int,
                sig_rec: np.ndarray, acc: np.ndarray, info: np.ndarray, record: bool,
                wall: float, engine: str) -> Result:
    """Assemble the :class:`Result` of one kernel run.

    The recorded series is kept as the kernel filled it (no second full copy: a long run's
    record is the largest allocation of a run, see :func:`check_size`); a run that stopped
    early keeps a view of its filled rows.
    """
    kept = done // ks.stride + 1 if record else 1
    t = np.arange(kept) * (ks.stride * ks.dt)
    data = sig_rec if kept == sig_rec.shape[0] else sig_rec[:kept]
    res = Result(t=t, data=data, names=list(packed.signal_names),
                 scenario=scenario_dict(sc), settings=_settings(sc, packed, wall, engine),
                 status=status_of(packed, info),
                 acc={name: acc[j].copy() for j, name in enumerate(packed.metric_signals)})
    res.settings["steps_done"] = int(done)
    return res


def _simulate_adaptive(sc: Scenario, packed: Packed) -> Result:
    """Adaptive ``solve_ivp`` mode, for checking the convergence of the fixed-step runs."""
    from scipy.integrate import solve_ivp

    if packed.has_memory:
        raise ValueError("solver='adaptive' cannot honour this loop's step memory (an "
                         "actuator block with memory: backlash_hysteresis, rate_limit or "
                         "lag); use solver='rk4'")
    s = sc.simulation
    if s.timing != "continuous":
        raise ValueError("solver='adaptive' supports timing='continuous' only")
    p, ip = packed.p, packed.ip
    x0 = packed.x0.copy()
    m = packed.m0.copy()
    w = np.zeros(int(ip[IP_NW]))
    info = np.zeros(4)
    fam = dispatch.family(ip)
    fam.init(0.0, x0, m, p, ip, w, info)
    dx = np.zeros_like(x0)

    def fun(t: float, x: np.ndarray) -> np.ndarray:
        # implicit methods (BDF, Radau) pass strided views for their Jacobians
        fam.rhs(t, np.ascontiguousarray(x, dtype=float), m, p, ip, dx, w, False, info)
        return dx.copy()

    n_steps = s.n_steps
    t_eval = np.arange(0, n_steps + 1, s.record_every) * s.dt
    t_eval[-1] = min(t_eval[-1], s.t_final)
    t0 = time.perf_counter()
    sol = solve_ivp(fun, (0.0, float(t_eval[-1])), x0, method=s.method, t_eval=t_eval,
                    rtol=s.rtol, atol=s.atol)
    wall = time.perf_counter() - t0
    nsig = int(ip[IP_NSIG])
    data = np.zeros((sol.t.size, nsig))
    sig = np.zeros(nsig)
    for i in range(sol.t.size):
        fam.signals(float(sol.t[i]), np.ascontiguousarray(sol.y[:, i]), m, p, ip, sig,
                             w, False, info)
        data[i] = sig
    status = Status() if sol.success else Status(code=DIVERGED, time=float(sol.t[-1]),
                                                 where="solve_ivp", value=math.nan)
    res = Result(t=sol.t, data=data, names=list(packed.signal_names), scenario=scenario_dict(sc),
                 settings=_settings(sc, packed, wall, f"scipy solve_ivp {s.method}"),
                 status=status)
    res.settings["nfev"] = int(sol.nfev)
    return res
