"""The compiled fixed-step loop: RK4 over the closed-loop state, two timing modes.

*continuous*: controller states are integrated with the plant and the control is evaluated
at every RK4 stage.  *sampled*: at every sample instant (a multiple of ``dt``) the control is
computed and held, and the controller states take one forward-Euler step of length ``Ts``;
the plant is integrated with RK4 under the held control in between.

Signals are recorded at accepted steps only.  Metrics are accumulated at every accepted step
(:func:`dynsurf.metrics.acc_step`) whether or not the time series is kept, so a batch needs
no memory proportional to the number of steps.  Their integrands are integrated with the
order of the states: the RK4 step also takes the metric signals at its stages 2–4 (the
family's ``stage_signals`` reads them from the evaluation the stage's ``rhs`` just made, at no
extra evaluation), and the accumulator applies the RK4 weights to them, splitting ``|x|`` at
its sign changes inside the step (docs/performance.md, B1).

Kinks (``simulation.locate_kinks``, continuous timing): a family with switching functions
(``switching``: for P1 the saturation limits and dead-zone edges of a memoryless actuator
chain) has them checked at every accepted step; when one changed sign the step is redone
split at the crossing (:func:`_kink_src`), so each part integrates a smooth right-hand side
and RK4 keeps its order.  The packer sets ``ip[IP_NSW]`` (0: nothing located).

Speed (docs/performance.md).  The step loop allocates nothing: all per-run memory is
allocated once before it.  numba counts references (atomic increments and decrements) for
every array argument and every view at every call of a compiled function, which cost more
than the closed-loop arithmetic itself; so every array the loop hands down is
:func:`borrowed` (same memory, no reference count), the family and block functions are
compiled without reference counting (``_nrt=False``: numba then refuses any allocation or
returned view in them) and inlined by LLVM (``forceinline``), and :func:`_sample` is inlined
by numba so that its callees are not compiled twice.
"""

from __future__ import annotations

import math
import types as _pytypes
from collections.abc import Callable
from typing import Any

import numpy as np
from numba import njit

from dynsurf.core.helpers import borrowed, runtime_flag
from dynsurf.core.hot import njit_norc, njit_outline
from dynsurf.core.layout import (
    DIVERGED,
    IP_CTRL_HI,
    IP_CTRL_LO,
    IP_NSIG,
    IP_NSW,
    IP_NW,
    OK,
)
from dynsurf.metrics import acc_start, acc_step


@njit_norc
def _within(a: np.ndarray, bound: float) -> bool:
    """Whether every entry of ``a`` is within ``±bound`` (``False`` for a NaN).

    One pass without early exit (one branch per array, not per entry): the scan for the
    offending entry is done only when this fails.
    """
    ok = True
    for i in range(a.size):
        ok &= abs(a[i]) <= bound  # also catches NaN
    return ok


@njit_norc
def _check(a: np.ndarray, bound: float, info: np.ndarray, t: float, signals: bool) -> int:
    """Divergence check of the states (``signals=False``) or the signals at time ``t``.

    Returns ``OK``, or ``DIVERGED`` with ``info = [status, t, index, value]`` of the first
    entry beyond ``±bound`` (or NaN); a signal's index is stored as ``-1 - i``, so that it
    cannot be mistaken for a state's.
    """
    if _within(a, bound):
        return OK
    for i in range(a.size):
        ai = a[i]
        if not (abs(ai) <= bound):  # also catches NaN
            info[0] = DIVERGED
            info[1] = t
            info[2] = -1 - i if signals else i
            info[3] = ai
            return DIVERGED
    return OK


# The family functions and the sample step are bound per family by loop_functions(); these
# placeholders only give the names a module-level meaning.
fam_init = fam_rhs = fam_control = fam_step_end = fam_signals = _sample = _rk4 = None
fam_stage_signals = fam_switching = _kink = None
_LOCATE_KINKS = False  # bound per variant (loop_functions): a compile-time constant

#: kink location (``simulation.locate_kinks``): the bracket of the crossing time is narrowed
#: to this fraction of the step, in at most ``KINK_PROBES`` probes
KINK_TOL = 1e-4
KINK_PROBES = 16


def _sample_src(t: float, x: np.ndarray, m: np.ndarray, p: np.ndarray, ip: np.ndarray,
            w: np.ndarray, k1: np.ndarray, ts: float, info: np.ndarray) -> int:
    """Sample instant: hold the control, then one Euler step of the controller states."""
    st = fam_control(t, x, m, p, ip, w, info)
    if st != OK:
        return st
    st = fam_rhs(t, x, m, p, ip, k1, w, runtime_flag(False), info)
    for j in range(ip[IP_CTRL_LO], ip[IP_CTRL_HI]):
        x[j] += ts * k1[j]
    return st


def _rk4_src(t: float, dt: float, x: np.ndarray, m: np.ndarray, p: np.ndarray,
             ip: np.ndarray, w: np.ndarray, kk: np.ndarray, use_held: bool,
             info: np.ndarray, ss: np.ndarray, metric_idx: np.ndarray,
             qv: np.ndarray, k1_given: bool) -> int:
    """One classical RK4 step of the closed loop from ``(t, x)``; the new state in ``kk[4]``.

    The engine's only fixed-step scheme, shared by the kernel and the step-by-step drivers
    (:mod:`dynsurf.engine.realtime`).  One call site of the family's ``rhs`` serves the four
    stages: the family code is inlined once instead of four times, which keeps the kernel
    (and its compile time) small.  Stage s evaluates at ``t + c_s·dt`` and
    ``x + c_s·dt·k_{s-1}``, with ``c = (0, 1/2, 1/2, 1)``.

    Metric integrands (``metric_idx``, may be empty): after stages 2–4 the family's
    ``stage_signals`` writes the signals of that stage's evaluation into ``ss``; ``qv[0]``
    receives the mean of the metric signals at the two midpoint stages and ``qv[1]`` their
    values at the end stage (:func:`dynsurf.metrics.acc_step` combines them with the RK4
    weights).

    ``k1_given``: ``kk[0]`` already holds the stage-1 derivative at ``(t, x)`` (the kink
    step's partial steps from the start of the step they redo); stage 1 is not evaluated
    again, and the result is the same to the last bit.
    """
    nx = x.size
    xt = kk[4]
    st = OK
    for s in range(4):
        if s == 0:
            if k1_given:
                continue
            for j in range(nx):
                xt[j] = x[j]
            ts_ = t
        else:
            h = dt if s == 3 else 0.5 * dt
            kp = kk[s - 1]
            for j in range(nx):
                xt[j] = x[j] + h * kp[j]
            ts_ = t + h
        st = max(st, fam_rhs(ts_, xt, m, p, ip, kk[s], w, use_held, info))
        if s > 0 and metric_idx.size > 0:
            fam_stage_signals(ts_, xt, m, p, ip, ss, w, use_held, info)
            for j in range(metric_idx.size):
                val = ss[metric_idx[j]]
                if s == 1:
                    qv[0, j] = 0.5 * val
                elif s == 2:
                    qv[0, j] += 0.5 * val
                else:
                    qv[1, j] = val
    if st != OK:
        return st
    k1 = kk[0]
    k2 = kk[1]
    k3 = kk[2]
    k4 = kk[3]
    for j in range(nx):
        xt[j] = x[j] + dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    return OK


@njit_norc
def _first_crossing(g_old: np.ndarray, g_new: np.ndarray, nsw: int) -> int:
    """Index of the switching function whose sign change in the step comes first (−1: none).

    "First" by the linear estimate of each crossing time; a sign is ``g > 0`` or not.
    """
    best = -1
    best_s = 2.0
    for i in range(nsw):
        a = g_old[i]
        b = g_new[i]
        if (a > 0.0) != (b > 0.0):  # then a != b
            s = a / (a - b)
            if s < best_s:
                best_s = s
                best = i
    return best


def _kink_src(t: float, dt: float, i_sw: int, x: np.ndarray, xp: np.ndarray, m: np.ndarray,
              p: np.ndarray, ip: np.ndarray, w: np.ndarray, kk: np.ndarray, info: np.ndarray,
              sig: np.ndarray, sig_prev: np.ndarray, sig_stage: np.ndarray,
              metric_idx: np.ndarray, qv: np.ndarray, acc: np.ndarray, t_window: float,
              g_old: np.ndarray, g_probe: np.ndarray, bound: float, ts: np.ndarray) -> int:
    """Redo the step ``[t, t + dt]`` from ``xp`` split at the kink of switching function ``i_sw``.

    The step was taken whole and the sign of ``g[i_sw]`` changed over it (a saturation reached
    its limit, ...): the right-hand side is only continuous there, and RK4 across the kink is
    first order in it.  The crossing time ``t + τ`` is bracketed by regula falsi (Illinois),
    each probe a partial RK4 step from ``(t, xp)`` (stage 1 is the whole step's, still in
    ``kk[0]``: stages 2–4 only) and the signals at its end, until the
    bracket is below ``KINK_TOL·dt``; then two RK4 steps, ``[t, t + τ]`` and
    ``[t + τ, t + dt]``, each over a smooth right-hand side (the first is the last probe when
    that probe set the bracket's upper end: it is not computed again).  The metrics of the
    first are added here (``sig_prev`` then holds the signals at ``t + τ``); on return ``x``,
    ``sig`` and ``qv`` hold the end of the second, and ``ts[0]`` its start, for the caller's
    accumulator.  One ``_rk4`` and one ``signals`` call site serve the probes and both parts,
    so the family code is inlined once here.  A second kink in the same step is not located.
    """
    nx = x.size
    lo = 0.0
    hi = dt
    glo = g_old[i_sw]
    ghi = g_probe[i_sw]  # the caller put the whole step's end values here
    side = 0
    tau = dt
    probes = 0
    phase = 0  # 0: probing, 1: [t, t + τ], 2: [t + τ, t + dt]
    while True:
        if phase == 0:
            tau = lo + (hi - lo) * (glo / (glo - ghi)) if glo != ghi else 0.5 * (lo + hi)
            if not (lo < tau < hi):
                tau = 0.5 * (lo + hi)
            t_a = t
            h = tau
            src = xp
        elif phase == 1:
            t_a = t
            h = tau
            src = xp
        else:
            t_a = t + tau
            h = dt - tau
            src = x
        # from (t, xp), stage 1 is the whole step's: kk[0] still holds it (stages 2-4 and
        # the end state are all a partial step writes)
        st = _rk4(t_a, h, src, m, p, ip, w, kk, runtime_flag(False), info, sig_stage,
                  metric_idx, qv, phase != 2)
        if st != OK:
            return st
        xt = kk[4]
        t_b = t + dt if phase == 2 else t_a + h
        st = _check(xt, bound, info, t_b, runtime_flag(False))
        if st != OK:
            return st
        st = fam_signals(t_b, xt, m, p, ip, sig, w, runtime_flag(False), info)
        if st == OK:
            st = _check(sig, bound, info, t_b, runtime_flag(True))
        if st != OK:
            return st
        if phase == 0:
            fam_switching(t_b, xt, m, p, ip, g_probe, w, info)
            gp = g_probe[i_sw]
            probes += 1
            if (gp > 0.0) == (glo > 0.0):
                lo = tau
                glo = gp
                if side == -1:
                    ghi *= 0.5
                side = -1
            else:
                hi = tau
                ghi = gp
                if side == 1:
                    glo *= 0.5
                side = 1
            if not (hi - lo <= KINK_TOL * dt or probes >= KINK_PROBES):
                continue
            phase = 1
            if tau != hi:  # the last probe ended below the crossing: step to its upper end
                tau = hi
                continue
            # else the last probe was the step [t, t + τ] itself: xt, sig and qv hold it
        if phase == 1:
            for j in range(nx):
                x[j] = xt[j]
            for j in range(metric_idx.size):
                mi = metric_idx[j]
                acc_step(acc[j], t, t + tau, sig_prev[mi], qv[0, j], qv[1, j], sig[mi],
                         t_window)
            for j in range(sig.size):
                sig_prev[j] = sig[j]
            phase = 2
        else:
            for j in range(nx):
                x[j] = xt[j]
            ts[0] = t + tau
            return OK


def _run_kernel_src(x0: np.ndarray, m0: np.ndarray, p: np.ndarray, ip: np.ndarray, t0: float,
               dt: float, n_steps: int, sampled: bool, ts_steps: int, rec_stride: int,
               record: bool, sig_rec: np.ndarray, metric_idx: np.ndarray, t_window: float,
               acc: np.ndarray, bound: float, x_end: np.ndarray, info: np.ndarray) -> int:
    """Integrate one closed loop over ``n_steps`` fixed steps.

    Parameters
    ----------
    x0, m0 : ndarray
        Initial closed-loop state and step memory (filters are completed by ``fam_init``).
    p, ip : ndarray
        Packed parameters (float64, int64).
    t0, dt : float
        Start time and step.
    n_steps : int
        Number of RK4 steps.
    sampled : bool
        Sampled timing with period ``ts_steps·dt``; otherwise continuous.
    rec_stride : int
        Record every ``rec_stride``-th step (and the initial point).
    record : bool
        Whether ``sig_rec`` (shape ``(n_steps // rec_stride + 1, nsig)``) is filled.
    metric_idx : ndarray of int64
        Signals whose accumulators go into ``acc`` (shape ``(len(metric_idx), ACC_SIZE)``).
    t_window : float
        Start of the window of the windowed RMS.
    bound : float
        A state or signal beyond ``±bound`` (or non-finite) stops the run as diverged.
    x_end : ndarray
        Receives the last accepted state.
    info : ndarray
        ``[status, time, index, value]`` of the stop, if any.

    Returns
    -------
    int
        Number of accepted steps.  ``info[0]`` holds the status code.
    """
    nx = x0.size
    nsig = ip[IP_NSIG]
    # all per-run memory, allocated once; the step loop below allocates nothing
    own_x = x0.copy()
    own_m = m0.copy()
    own_w = np.zeros(ip[IP_NW])
    own_s = np.zeros((3, nsig))
    own_k = np.empty((5, nx))
    own_q = np.zeros((2, metric_idx.size))
    nsw = 0
    if _LOCATE_KINKS:  # a compile-time constant: the plain variant has none of these lines
        nsw = ip[IP_NSW]  # the packer's: 0 unless RK4 in continuous timing
        own_g = np.zeros((2, max(nsw, 1)))
        own_xp = np.empty(nx)
        own_ts = np.zeros(1)
    x = borrowed(own_x)
    m = borrowed(own_m)
    w = borrowed(own_w)
    sig = borrowed(own_s[0])
    sig_prev = borrowed(own_s[1])
    sig_stage = borrowed(own_s[2])
    qv = borrowed(own_q)
    kk = borrowed(own_k)
    if _LOCATE_KINKS:
        g_old = borrowed(own_g[0])
        g_new = borrowed(own_g[1])
        xp = borrowed(own_xp)
        ts_acc = borrowed(own_ts)
    k1 = kk[0]
    xt = kk[4]
    p = borrowed(p)
    ip = borrowed(ip)
    acc = borrowed(acc)
    info = borrowed(info)
    sig_rec = borrowed(sig_rec)
    ts = ts_steps * dt
    info[0] = OK
    info[1] = math.nan
    st = fam_init(t0, x, m, p, ip, w, info)
    if st == OK and sampled:
        st = _sample(t0, x, m, p, ip, w, k1, ts, info)
    if st == OK:
        st = fam_signals(t0, x, m, p, ip, sig, w, sampled, info)
    if st == OK:
        st = _check(sig, bound, info, t0, runtime_flag(True))
    if st != OK:
        info[0] = st
        if math.isnan(info[1]):
            info[1] = t0
        for j in range(nx):
            x_end[j] = x[j]
        return 0
    for j in range(metric_idx.size):
        acc_start(acc[j], sig[metric_idx[j]])
    if _LOCATE_KINKS:
        if nsw > 0:
            fam_switching(t0, x, m, p, ip, g_old, w, info)
    if record:
        for j in range(nsig):
            sig_rec[0, j] = sig[j]
    n_rec = 1
    done = 0
    for k in range(n_steps):
        t = t0 + k * dt
        if sampled and k > 0 and k % ts_steps == 0:
            st = _sample(t, x, m, p, ip, w, k1, ts, info)
            if st != OK:
                break
        st = _rk4(t, dt, x, m, p, ip, w, kk, sampled, info, sig_stage, metric_idx, qv,
                  runtime_flag(False))
        if st != OK:
            break
        t_new = t0 + (k + 1) * dt
        st = _check(xt, bound, info, t_new, runtime_flag(False))
        if st != OK:
            break
        if _LOCATE_KINKS:
            if nsw > 0:
                for j in range(nx):
                    xp[j] = x[j]
        for j in range(nx):
            x[j] = xt[j]
        st = fam_step_end(t_new, x, m, p, ip, w, sampled, info)
        if st != OK:
            break
        for j in range(nsig):
            sig_prev[j] = sig[j]
        st = fam_signals(t_new, x, m, p, ip, sig, w, sampled, info)
        if st == OK:
            st = _check(sig, bound, info, t_new, runtime_flag(True))
        if st != OK:
            break
        t_acc = t
        if _LOCATE_KINKS:
            if nsw > 0:
                fam_switching(t_new, x, m, p, ip, g_new, w, info)
                i_sw = _first_crossing(g_old, g_new, nsw)
                if i_sw >= 0:  # a kink inside the step: redo it split there
                    st = _kink(t, dt, i_sw, x, xp, m, p, ip, w, kk, info, sig, sig_prev,
                               sig_stage, metric_idx, qv, acc, t_window, g_old, g_new, bound,
                               ts_acc)
                    if st != OK:
                        break
                    t_acc = ts_acc[0]
                    fam_switching(t_new, x, m, p, ip, g_new, w, info)
                for j in range(nsw):
                    g_old[j] = g_new[j]
        done = k + 1
        for j in range(metric_idx.size):
            mi = metric_idx[j]
            acc_step(acc[j], t_acc, t_new, sig_prev[mi], qv[0, j], qv[1, j], sig[mi],
                     t_window)
        if record and done % rec_stride == 0:
            for j in range(nsig):
                sig_rec[n_rec, j] = sig[j]
            n_rec += 1
    info[0] = st
    if st != OK and math.isnan(info[1]):
        info[1] = t0 + (done + 1) * dt
    for j in range(nx):  # element-wise: no broadcasting code (and its error messages) to compile
        x_end[j] = x[j]
    return done


def _function(src: Callable[..., Any], name: str, **names: Any) -> _pytypes.FunctionType:
    """A new function with ``src``'s code, the qualified name ``name`` and some globals bound.

    numba keys its on-disk cache by qualified name, so each family's copy gets its own entry.
    """
    glb = dict(src.__globals__)
    glb.update(names)
    f = _pytypes.FunctionType(src.__code__, glb, name, src.__defaults__, src.__closure__)
    f.__qualname__ = name
    f.__doc__ = src.__doc__
    return f


def loop_functions(tag: str, fam: Any, kinks: bool = False,
                   ) -> tuple[Callable[..., Any], Callable[..., Any]]:
    """Plain-Python ``(run_kernel, sample)`` of the step loop bound to a family's functions.

    ``fam`` has the six family functions ``init, rhs, control, step_end, signals,
    stage_signals`` and optionally ``switching``.  With ``kinks`` (and a family with
    ``switching``) the loop locates kinks; otherwise its kink branches are pruned (the
    constant ``_LOCATE_KINKS`` is false) and nothing of the kink step is bound or compiled.
    :func:`make_kernel` compiles the result; Python plants run it interpreted.
    """
    sample = _function(_sample_src, f"_sample_{tag}", fam_control=fam.control,
                       fam_rhs=fam.rhs)
    rk4 = _function(_rk4_src, f"_rk4_{tag}", fam_rhs=fam.rhs,
                    fam_stage_signals=fam.stage_signals)
    switching = getattr(fam, "switching", None) if kinks else None
    kink = None if switching is None else _function(
        _kink_src, f"_kink_{tag}", fam_signals=fam.signals, fam_switching=switching, _rk4=rk4)
    name = f"run_kernel_{tag}" if kink is None else f"run_kernel_{tag}_kinks"
    return _function(_run_kernel_src, name, fam_init=fam.init, fam_rhs=fam.rhs,
                     fam_step_end=fam.step_end, fam_signals=fam.signals, _sample=sample,
                     _rk4=rk4, fam_switching=switching, _kink=kink,
                     _LOCATE_KINKS=kink is not None), sample


def make_kernel(tag: str, fam: Any, kinks: bool = False) -> Callable[..., int]:
    """Compile the step loop for one closed-loop family (lazily, on first call).

    One kernel per family keeps each family's compile time to its own code: a P1 study never
    compiles the P2 loop.  ``kinks``: the variant that locates kinks (``ip[IP_NSW] > 0``,
    :func:`dynsurf.engine.dispatch.kernel_for` picks it), its own compiled function, so runs
    without ``simulation.locate_kinks`` never compile the kink step.  The loop source is the
    single :func:`_run_kernel_src` for both.
    """
    py_kernel, py_sample = loop_functions(tag, fam, kinks)
    glb = py_kernel.__globals__
    glb["_sample"] = hot_helper(py_sample)
    rk4 = hot_helper(glb["_rk4"])
    glb["_rk4"] = rk4
    if glb["_LOCATE_KINKS"]:
        kink = glb["_kink"]
        kink.__globals__["_rk4"] = rk4
        # the rarely taken kink step is one out-of-line function, so the kernel keeps one copy
        # of the family code per call site it had before (docs/performance.md, "Compile time")
        glb["_kink"] = njit_outline(kink)
    return njit(cache=True, nogil=True)(py_kernel)


def hot_helper(py: Callable[..., Any]) -> Any:
    """A loop helper compiled to be inlined by numba into its caller (one copy per family)."""
    return njit(cache=True, inline="always", _nrt=False)(py)
