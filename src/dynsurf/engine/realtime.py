"""The compiled controller outside the simulator: reset, step, save, restore, sample by sample.

:func:`controller` turns any scenario (P1 or P2, any order, SISO or MIMO) into a
:class:`Controller` that is stepped by its caller — a bench loop, another simulator, a
Gymnasium environment — at the sample period ``Ts``::

    ctl = ds.controller(ds.scenario("chen2016/smd-case1"))
    u = ctl.reset(t0=0.0, measurement=x0)          # the plant states the law feeds back
    while running:
        u = ctl.step(t, measurement)               # held until the next sample

One implementation.  The step is the sampled timing of the simulation kernel
(``simulation.timing = "sampled"``, :mod:`dynsurf.engine.kernel`): at every sample the family's
``step_end`` and ``signals`` at the measured state, then the kernel's own ``_sample`` (control
computed and held, controller states one forward-Euler step of ``Ts``).  All of it is one
compiled function built per family from the same code objects as the kernel, so a controller
stepped against the plant integrated by the same RK4 (:class:`PlantSimulator`) reproduces the
sampled simulation to the last bit.  The loop's actuator chain is the controller's model of
its actuator (P2's estimators need the hysteresis output ``u_j``; P1's is static): it is
committed at every sample, so with a chain that has memory the match is exact when
``Ts = dt`` (the simulation commits it at every step).

Per step nothing is allocated: the state, step memory and work arrays are allocated once and
the compiled call writes into them.
"""

from __future__ import annotations

import ctypes
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import carray, njit

from dynsurf.core.helpers import borrowed, runtime_flag
from dynsurf.core.layout import (
    IP_CTRL_LO,
    IP_NM,
    IP_NSIG,
    IP_NW,
    IP_NX,
    OK,
)
from dynsurf.core.packing import Packed
from dynsurf.engine import dispatch
from dynsurf.engine.kernel import _check, _function, hot_helper, loop_functions
from dynsurf.engine.simulate import pack, status_of
from dynsurf.results.result import Status
from dynsurf.scenarios.schema import Scenario

#: operations of the one compiled driver function
OP_RESET = 0  # init at the measured state, sample, signals
OP_STEP = 1  # step_end and signals at the measured state, then sample
OP_ADVANCE = 2  # RK4 steps of length dt with the held control (plant simulator)
BAD_MEASUREMENT = -1  # a measurement was not finite (info[2] = its index, info[3] = value)

fam_init = fam_rhs = fam_step_end = fam_signals = _sample = _rk4 = None  # bound per family


def _drive_src(op: int, t: float, dt: float, k0: int, n_sub: int, meas: np.ndarray,
               x: np.ndarray,
               m: np.ndarray, p: np.ndarray, ip: np.ndarray, w: np.ndarray, kk: np.ndarray,
               sig: np.ndarray, ts: float, bound: float, held: np.ndarray, u: np.ndarray,
               info: np.ndarray) -> int:
    """Reset or step a controller, or advance the plant with the control held (see module).

    ``OP_ADVANCE`` takes ``n_sub`` steps from step index ``k0``: step ``k`` starts at
    ``t + k·dt`` exactly as the kernel computes its times (``t`` is then the run's start).
    ``meas`` overwrites the plant states ``x[0:nxp]`` for ``OP_RESET`` and ``OP_STEP``;
    ``held`` lists the step-memory slots of the held control, copied into ``u`` after a
    sample (``OP_ADVANCE`` copies ``u`` into them instead).
    """
    x = borrowed(x)
    m = borrowed(m)
    w = borrowed(w)
    kk = borrowed(kk)
    sig = borrowed(sig)
    p = borrowed(p)
    ip = borrowed(ip)
    info = borrowed(info)
    nxp = ip[IP_CTRL_LO]
    info[0] = OK
    info[1] = math.nan
    if op == OP_ADVANCE:
        for j in range(held.size):
            m[held[j]] = u[j]
        # a new held control invalidates the family's caches (evaluations at the last accepted
        # point, made with the previous control); a zeroed work array has every cache empty
        for j in range(w.size):
            w[j] = 0.0
        st = OK
        for k in range(k0, k0 + n_sub):
            # no metric integrands here (empty index): sig and kk only fill the arguments
            st = _rk4(t + k * dt, dt, x, m, p, ip, w, kk, True, info, sig, held[:0], kk,
                      runtime_flag(False))
            if st != OK:
                return st
            xt = kk[4]
            tk = t + (k + 1) * dt
            st = _check(xt, bound, info, tk, False)  # the kernel's divergence checks
            if st != OK:
                return st
            for j in range(x.size):
                x[j] = xt[j]
            st = fam_step_end(tk, x, m, p, ip, w, True, info)
            if st == OK:
                st = fam_signals(tk, x, m, p, ip, sig, w, True, info)
            if st == OK:
                st = _check(sig, bound, info, tk, True)
            if st != OK:
                return st
        return st
    for j in range(nxp):
        if not math.isfinite(meas[j]):
            info[2] = j
            info[3] = meas[j]
            return BAD_MEASUREMENT  # nothing changed
    for j in range(nxp):
        x[j] = meas[j]
    k1 = kk[0]
    if op == OP_RESET:
        st = fam_init(t, x, m, p, ip, w, info)
        if st == OK:
            st = _sample(t, x, m, p, ip, w, k1, ts, info)
        if st == OK:
            st = fam_signals(t, x, m, p, ip, sig, w, True, info)
    else:
        st = fam_step_end(t, x, m, p, ip, w, True, info)
        if st == OK:
            st = fam_signals(t, x, m, p, ip, sig, w, True, info)
        if st == OK:
            st = _check(sig, bound, info, t, True)
        if st == OK:
            st = _sample(t, x, m, p, ip, w, k1, ts, info)
    if st == OK:
        st = _check(x, bound, info, t, False)  # controller states after the Euler step
    for j in range(held.size):
        u[j] = m[held[j]]
    return st


#: C signature of :meth:`Controller.c_entry`'s function (numba types in the same order)
C_SIGNATURE = ("int64 dynsurf_step(int64 op, double t, const double *meas, double *buf, "
               "const double *p, int64 n_p, const int64 *ip, int64 n_ip, const int64 *held, "
               "int64 n_held, double ts, double bound, double *u)")

drive = None  # bound per family


def _c_entry_src(op, t, meas_p, buf_p, p_p, n_p, ip_p, n_ip, held_p, n_held, ts, bound, u_p):
    """``dynsurf_step`` (:data:`C_SIGNATURE`): one reset or step on a caller-owned buffer.

    ``buf`` holds ``[x (nx) | m (nm) | w (nw) | k (5·nx) | signals (nsig) | info (4)]`` with
    the sizes of the engine header of ``ip``; ``op`` is :data:`OP_RESET` or :data:`OP_STEP`.
    """
    ip = carray(ip_p, (n_ip,))
    p = carray(p_p, (n_p,))
    nx = ip[IP_NX]
    nm = ip[IP_NM]
    nw = ip[IP_NW]
    nsig = ip[IP_NSIG]
    nxp = ip[IP_CTRL_LO]
    buf = carray(buf_p, (nx + nm + nw + 5 * nx + nsig + 4,))
    o = 0
    x = buf[o : o + nx]
    o += nx
    m = buf[o : o + nm]
    o += nm
    w = buf[o : o + nw]
    o += nw
    kk = buf[o : o + 5 * nx].reshape((5, nx))
    o += 5 * nx
    sig = buf[o : o + nsig]
    o += nsig
    info = buf[o : o + 4]
    meas = carray(meas_p, (nxp,))
    held = carray(held_p, (n_held,))
    u = carray(u_p, (n_held,))
    return drive(op, t, 0.0, 0, 0, meas, x, m, p, ip, w, kk, sig, ts, bound, held, u, info)


@functools.cache
def _c_entry(code: int) -> Any:
    """The C-callable entry of a family (a ``numba.cfunc``, cached on disk)."""
    from numba import cfunc, types

    tag = dispatch.tag(code)
    f = _function(_c_entry_src, f"c_entry_{tag}", drive=_driver(code))
    dp = types.CPointer(types.float64)
    ipp = types.CPointer(types.int64)
    sig = types.int64(types.int64, types.float64, dp, dp, dp, types.int64, ipp, types.int64,
                      ipp, types.int64, types.float64, types.float64, dp)
    return cfunc(sig, cache=True, nopython=True)(f)


@functools.cache
def _driver(code: int) -> Any:
    """The compiled driver of a family (built once, cached on disk like the kernels)."""
    tag = dispatch.tag(code)
    fam = dispatch.family(code)
    py_kernel, py_sample = loop_functions(tag, fam)
    drive = _function(_drive_src, f"drive_{tag}", fam_init=fam.init, fam_rhs=fam.rhs,
                      fam_step_end=fam.step_end, fam_signals=fam.signals,
                      _sample=hot_helper(py_sample),
                      _rk4=hot_helper(py_kernel.__globals__["_rk4"]))
    return njit(cache=True, nogil=True)(drive)


class _Loop:
    """The packed closed loop and its preallocated arrays (shared by both drivers)."""

    def __init__(self, sc: Scenario, packed: Packed) -> None:
        s = sc.simulation
        self.scenario = sc
        self.packed = packed
        for slot, fn in packed.functions.items():
            packed.ip[slot] = fn.address
        ip = packed.ip
        self.nxp = int(ip[IP_CTRL_LO])
        self.nx = int(packed.x0.size)
        self.dt = float(s.dt)
        self.Ts = float(s.Ts) if s.timing == "sampled" and s.Ts is not None else float(s.dt)
        self.n_sub = int(round(self.Ts / self.dt))
        self.bound = float(s.divergence_bound)
        self.x = packed.x0.copy()
        self.m = packed.m0.copy()
        self.w = np.zeros(int(ip[IP_NW]))
        self.kk = np.zeros((5, self.nx))
        self.sig = np.zeros(int(ip[IP_NSIG]))
        self.held = np.asarray(packed.held_slots, dtype=np.int64)
        self.u = np.zeros(self.held.size)
        self.info = np.zeros(4)
        self.meas = np.zeros(self.nxp)
        self.drive = _driver(int(ip[0]))
        self.t = math.nan
        self.t0 = 0.0
        self.steps = 0  # steps of dt since t0 (the plant simulator's clock, as the kernel's)

    def call(self, op: int, t: float, n_sub: int = 0, k0: int = 0,
             meas: np.ndarray | None = None) -> int:
        pk = self.packed
        return self.drive(op, t, self.dt, k0, n_sub, self.meas if meas is None else meas,
                          self.x, self.m, pk.p, pk.ip, self.w, self.kk, self.sig, self.Ts,
                          self.bound, self.held, self.u, self.info)

    def fast_measurement(self, value: Any) -> np.ndarray | None:
        """``value`` itself when it is already a float64 vector of the right size."""
        if type(value) is np.ndarray and value.dtype == np.float64 and \
                value.shape == self.meas.shape and value.flags.c_contiguous:
            return value
        return None

    def bad_measurement(self, what: str) -> ValueError:
        j = int(self.info[2])
        name = self.packed.state_names[j]
        return ValueError(f"{what}: {name} = {float(self.info[3])!r} is not finite")

    def status(self) -> Status:
        return status_of(self.packed, self.info)


def _finite_time(t: Any, what: str) -> float:
    """``t`` as a float, or a one-line ``ValueError`` naming ``what``."""
    try:
        tf = float(t)
    except (TypeError, ValueError):
        tf = math.nan
    if not math.isfinite(tf):
        raise ValueError(f"{what} must be a finite number of seconds (got {t!r:.40})")
    return tf


def _measurement(loop: _Loop, value: Any, what: str) -> None:
    """Copy a measurement into the loop's buffer, refusing wrong sizes and non-finite values."""
    names = loop.packed.state_names[: loop.nxp]
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: expected {loop.nxp} numbers ({', '.join(names)}), got "
                         f"{value!r:.80}") from None
    if arr.size != loop.nxp:
        raise ValueError(f"{what}: expected {loop.nxp} values ({', '.join(names)}), got "
                         f"{arr.size}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise ValueError(f"{what}: {names[bad]} = {float(arr[bad])!r} is not finite")
    loop.meas[:] = arr


@dataclass
class CEntry:
    """What a C caller needs to run a controller (:meth:`Controller.c_entry`)."""

    address: int
    signature: str
    buffer: np.ndarray
    p: np.ndarray
    ip: np.ndarray
    held: np.ndarray
    Ts: float
    n_measurements: int
    n_controls: int
    bound: float = math.inf
    cfunc: Any = None

    def call(self, op: int, t: float, meas: np.ndarray, u: np.ndarray) -> int:
        """Call the C function through ctypes (tests; a C program calls the address)."""
        c = self.cfunc.ctypes
        dp = ctypes.POINTER(ctypes.c_double)
        ipp = ctypes.POINTER(ctypes.c_int64)
        meas = np.ascontiguousarray(meas, dtype=np.float64)
        return int(c(op, float(t), meas.ctypes.data_as(dp), self.buffer.ctypes.data_as(dp),
                     self.p.ctypes.data_as(dp), self.p.size, self.ip.ctypes.data_as(ipp),
                     self.ip.size, self.held.ctypes.data_as(ipp), self.held.size, self.Ts,
                     self.bound, u.ctypes.data_as(dp)))


class ControllerStopped(RuntimeError):
    """The control law could not produce a control (singular, diverged): one line."""

    def __init__(self, status: Status) -> None:
        super().__init__(status.message)
        self.status = status


class Controller:
    """A scenario's control law, stepped one sample at a time (see the module docstring).

    Attributes
    ----------
    Ts : float
        Sample period (``simulation.Ts`` in sampled timing, else ``simulation.dt``).
    measurement_names : list of str
        What :meth:`step` takes, in order: the plant states the law feeds back.
    control_names : list of str
        What :meth:`step` returns (P1: ``u``; P2: ``v1 … vm``).
    """

    def __init__(self, sc: Scenario) -> None:
        if sc.plant.type == "python":
            raise ValueError("controller: plant.type 'python' has no compiled plant; write the "
                             "plant as plant.type 'expr' (docs/plants.md)")
        self._loop = _Loop(sc, pack(sc))
        self.Ts = self._loop.Ts
        self.measurement_names = list(self._loop.packed.state_names[: self._loop.nxp])
        self.control_names = list(self._loop.packed.control_names)
        self._ready = False

    # ----------------------------------------------------------------- stepping
    def reset(self, t0: float = 0.0, measurement: Sequence[float] | None = None) -> np.ndarray:
        """Initialise the controller states (filters, weights, estimates) at ``t0``.

        Parameters
        ----------
        t0 : float
            Time of the first sample.
        measurement : sequence of float, optional
            The plant states at ``t0`` (default: the scenario's ``x0``).

        Returns
        -------
        ndarray
            The first control (a view, overwritten by the next call: copy to keep it).
        """
        lp = self._loop
        t0 = _finite_time(t0, "controller.reset t0")
        lp.x[:] = lp.packed.x0
        lp.m[:] = lp.packed.m0
        lp.w[:] = 0.0
        _measurement(lp, lp.packed.x0[: lp.nxp] if measurement is None else measurement,
                     "controller.reset measurement")
        st = lp.call(OP_RESET, t0)
        lp.t = t0
        self._ready = st == OK
        if st != OK:
            raise ControllerStopped(lp.status())
        return lp.u

    def step(self, t: float, measurement: Sequence[float]) -> np.ndarray:
        """One sample: the measured plant states in, the control to hold until the next out.

        Returns
        -------
        ndarray
            The control (a view of an internal buffer: copy to keep it).

        Raises
        ------
        ValueError
            A measurement of the wrong size or not finite, or a time that is not a finite
            number after the previous sample (nothing is changed).
        ControllerStopped
            The law failed (its status says where).
        """
        lp = self._loop
        if not self._ready:
            raise RuntimeError("controller.step before reset() (or after a failed step)")
        try:
            later = lp.t < t < math.inf
        except (TypeError, ValueError):  # not a number (a list, a string, an array …)
            later = False
        if not later:
            raise ValueError(f"controller.step: t = {t!r:.40} must be a finite number after "
                             f"the previous sample t = {lp.t!r}")
        meas = lp.fast_measurement(measurement)
        if meas is None:
            _measurement(lp, measurement, "controller.step measurement")
        st = lp.call(OP_STEP, float(t), meas=meas)
        if st == BAD_MEASUREMENT:
            raise lp.bad_measurement("controller.step measurement")
        lp.t = float(t)
        if st != OK:
            self._ready = False
            raise ControllerStopped(lp.status())
        return lp.u

    # ----------------------------------------------------------------- state
    @property
    def state(self) -> np.ndarray:
        """Everything the next step depends on, as one float array (a copy)."""
        lp = self._loop
        return np.concatenate([[lp.t], lp.x, lp.m, lp.w])

    def set_state(self, state: Sequence[float]) -> None:
        """Restore a :attr:`state`: the continuation is then bit-identical."""
        lp = self._loop
        s = np.asarray(state, dtype=float).reshape(-1)
        want = 1 + lp.x.size + lp.m.size + lp.w.size
        if s.size != want:
            raise ValueError(f"controller.set_state: expected {want} values (a state of this "
                             f"controller), got {s.size}")
        lp.t = float(s[0])
        o = 1
        for arr in (lp.x, lp.m, lp.w):
            arr[:] = s[o : o + arr.size]
            o += arr.size
        self._ready = True

    @property
    def signals(self) -> dict[str, float]:
        """The named signals of the last step (``s1``, ``z1``, ``W_norm``, ``eps_hat``, …)."""
        lp = self._loop
        return dict(zip(lp.packed.signal_names, lp.sig.tolist(), strict=True))

    @property
    def signal_names(self) -> list[str]:
        """Names of the entries of :attr:`signal_array`."""
        return list(self._loop.packed.signal_names)

    @property
    def signal_array(self) -> np.ndarray:
        """The signals of the last step as an array (a view, for loops that must not allocate)."""
        return self._loop.sig

    @property
    def time(self) -> float:
        """Time of the last sample (``nan`` before :meth:`reset`)."""
        return self._loop.t

    def c_entry(self) -> CEntry:
        """The same step as a C function on a caller-owned buffer (hard real-time loops).

        Returns
        -------
        CEntry
            The function's address and :data:`C_SIGNATURE`, and the arrays to pass: a copy
            of this controller's current state as ``buffer``, its parameters ``p`` and
            layout ``ip``, the held-control slots ``held``.  The caller keeps them alive;
            ``op = 0`` resets at ``t`` from ``meas``, ``op = 1`` steps.  The results are
            those of :meth:`reset` / :meth:`step` to the last bit.
        """
        lp = self._loop
        fn = _c_entry(int(lp.packed.ip[0]))
        buf = np.concatenate([lp.x, lp.m, lp.w, lp.kk.ravel(), lp.sig, lp.info])
        return CEntry(address=int(fn.address), signature=C_SIGNATURE, buffer=buf,
                      p=lp.packed.p.copy(), ip=lp.packed.ip.copy(), held=lp.held.copy(),
                      Ts=self.Ts, n_measurements=lp.nxp, n_controls=int(lp.held.size),
                      bound=lp.bound, cfunc=fn)

    def __repr__(self) -> str:
        return (f"Controller({self._loop.scenario.scenario.name!r}, Ts={self.Ts:g}, "
                f"measures {self.measurement_names}, outputs {self.control_names})")


class PlantSimulator:
    """The scenario's plant and actuator chain, integrated by the kernel's RK4 with a held control.

    The plant side of a sampled simulation, for benches, tests and environments: set the
    control, advance one sample period, read the plant states.
    """

    def __init__(self, sc: Scenario) -> None:
        self._loop = _Loop(sc, pack(sc))
        lp = self._loop
        self.Ts = lp.Ts
        self.state_names = list(lp.packed.state_names[: lp.nxp])
        self.control_names = list(lp.packed.control_names)
        self.reset()

    def reset(self, t0: float = 0.0, x0: Sequence[float] | None = None) -> np.ndarray:
        """Back to the scenario's initial state (or ``x0`` for the plant states)."""
        lp = self._loop
        t0 = _finite_time(t0, "plant.reset t0")
        lp.x[:] = lp.packed.x0
        lp.m[:] = lp.packed.m0
        lp.w[:] = 0.0
        _measurement(lp, lp.packed.x0[: lp.nxp] if x0 is None else x0, "plant.reset x0")
        lp.x[: lp.nxp] = lp.meas
        # the actuator chain starts from its configured memory, moved to the first control
        # by the controller's reset (the kernel's init does both on one state)
        lp.t = lp.t0 = t0
        lp.steps = 0
        return lp.x[: lp.nxp]

    def sync(self, ctl: Controller) -> None:
        """Take the controller's actuator-chain memory and caches after its reset (one state)."""
        lp, cl = self._loop, ctl._loop
        lp.m[:] = cl.m
        lp.w[:] = cl.w
        lp.x[lp.nxp :] = cl.x[lp.nxp :]

    def advance(self, u: Sequence[float], duration: float | None = None) -> np.ndarray:
        """Hold ``u`` for ``duration`` (default ``Ts``, a whole number of ``dt``); new states."""
        lp = self._loop
        ua = np.asarray(u, dtype=float).reshape(-1)
        if ua.size != lp.u.size or not np.all(np.isfinite(ua)):
            raise ValueError(f"plant.advance: expected {lp.u.size} finite controls "
                             f"({', '.join(self.control_names)}), got {u!r:.80}")
        lp.u[:] = ua
        n = lp.n_sub if duration is None else int(round(duration / lp.dt))
        if duration is not None and abs(n * lp.dt - duration) > 1e-9 * max(1.0, duration):
            raise ValueError(f"plant.advance: duration {duration!r} is not a whole number of "
                             f"dt = {lp.dt!r}")
        st = lp.call(OP_ADVANCE, lp.t0, n, lp.steps)
        if st != OK:
            raise ControllerStopped(lp.status())
        lp.steps += n
        lp.t = lp.t0 + lp.steps * lp.dt  # the kernel's time of step `steps`
        return lp.x[: lp.nxp]

    @property
    def time(self) -> float:
        """Current time."""
        return self._loop.t

    @property
    def signals(self) -> dict[str, float]:
        """Signals at the end of the last advance (the plant part: ``y``, ``v``, states …).

        All zero before the first :meth:`advance` (the loop's signals need the controller's
        initial states: take them from the controller's reset), and the controller-state
        signals are those of the states frozen at :meth:`sync`.
        """
        lp = self._loop
        return dict(zip(lp.packed.signal_names, lp.sig.tolist(), strict=True))

    @property
    def signal_names(self) -> list[str]:
        """Names of the entries of :attr:`signal_array`."""
        return list(self._loop.packed.signal_names)

    @property
    def signal_array(self) -> np.ndarray:
        """The signals of the last advance as an array (a view: no dict built per step)."""
        return self._loop.sig


def controller(scenario: Scenario | str) -> Controller:
    """The control law of a scenario, to be stepped one sample at a time.

    Examples
    --------
    >>> import dynsurf as ds
    >>> ctl = ds.controller("chen2016/smd-case1")                   # doctest: +SKIP
    >>> u = ctl.reset(0.0, [0.0, 0.0])                              # doctest: +SKIP
    >>> u = ctl.step(ctl.Ts, [0.0, 0.001])                          # doctest: +SKIP
    """
    from dynsurf.engine.simulate import _scenario_arg

    return Controller(_scenario_arg(scenario))
