"""A compiled adaptive solver: the Dormand–Prince 5(4) pair over the family contract.

``simulation.solver = "dopri5"`` (continuous timing) integrates the closed loop with the
embedded explicit pair of Dormand and Prince (the 5th-order solution is propagated, the
4th-order one estimates the error; Hairer, Nørsett, Wanner, *Solving ODEs I*, §II.5, the
``DOPRI5`` code; the default of diffrax and of DifferentialEquations.jl's ``DP5``/``Tsit5``
family).  The same five family functions as the fixed-step kernel (:mod:`dynsurf.engine.kernel`)
plus ``stage_signals`` drive it:

* **error control** on the states *and* the metric integrands: every metric signal's
  ``x, |x|, x², t|x|`` (:func:`dynsurf.metrics.integrands`) are extra states of the pair, so
  IAE, ISE, ITAE… are integrated to the requested tolerance (the error norm is Hairer's RMS
  norm with ``atol + rtol·max(|y₀|, |y₁|)``); a sign change of a metric signal (a kink of
  ``|x|``) simply gets smaller steps;
* **dense output**: the signals are recorded at the fixed times ``k·record_every·dt`` from the
  pair's 4th-order continuous extension (Hairer's ``CONTD5``), not at the solver's steps;
* **checks at accepted steps**: ``step_end`` (actuator-chain and hysteresis memory, margin
  tracking), ``signals`` (the PPC bound of P2 raises its stop there) and the divergence
  checks of the fixed-step kernel run at every accepted step; a stage that fails (a stop
  raised by a trial point) rejects the step and quarters it, and only a failure that
  persists down to the minimum step stops the run with that stage's status.

Steps end exactly at ``t_window`` (the windowed RMS) and at ``t_final``.  The step controller
is the classical one (safety 0.9, factor in ``[0.2, 5]``, no growth right after a rejection).
The scipy mode (``solver = "adaptive"``) stays as the independent oracle.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numba import njit

from dynsurf.core.helpers import borrowed, runtime_flag, view
from dynsurf.core.layout import INVALID_STEP, IP_NSIG, IP_NW, OK
from dynsurf.engine.kernel import _check, _function
from dynsurf.metrics import N_INTEGRANDS, acc_add, acc_start, integrands

# Dormand–Prince 5(4) tableau (Hairer I, Table 5.2): nodes, stage coefficients, the error
# weights b − b̂ and the dense-output coefficients of CONTD5
C2, C3, C4, C5 = 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0
A21 = 1.0 / 5.0
A31, A32 = 3.0 / 40.0, 9.0 / 40.0
A41, A42, A43 = 44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0
A51, A52, A53, A54 = 19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0
A61, A62, A63, A64, A65 = (9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0, 49.0 / 176.0,
                           -5103.0 / 18656.0)
A71, A73, A74, A75, A76 = (35.0 / 384.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0,
                           11.0 / 84.0)
E1, E3, E4, E5, E6, E7 = (71.0 / 57600.0, -71.0 / 16695.0, 71.0 / 1920.0,
                          -17253.0 / 339200.0, 22.0 / 525.0, -1.0 / 40.0)
D1, D3, D4, D5, D6, D7 = (-12715105075.0 / 11282082432.0, 87487479700.0 / 32700410799.0,
                          -10690763975.0 / 1880347072.0, 701980252875.0 / 199316789632.0,
                          -1453857185.0 / 822651844.0, 69997945.0 / 29380423.0)

#: ``stats`` entries: accepted steps, rejected steps, evaluations of ``rhs``, time reached
ST_ACCEPTED, ST_REJECTED, ST_NFEV, ST_T = 0, 1, 2, 3

# bound per family by make_dopri()
fam_init = fam_rhs = fam_step_end = fam_signals = fam_stage_signals = _stage = None


def _stage_src(t: float, y: np.ndarray, nx: int, m: np.ndarray, p: np.ndarray,
               ip: np.ndarray, w: np.ndarray, k: np.ndarray, ss: np.ndarray,
               metric_idx: np.ndarray, info: np.ndarray) -> int:
    """One evaluation of the augmented right-hand side (states, then metric integrands)."""
    xv = view(y, 0, nx)
    st = fam_rhs(t, xv, m, p, ip, view(k, 0, nx), w, runtime_flag(False), info)
    if st == OK and metric_idx.size > 0:
        fam_stage_signals(t, xv, m, p, ip, ss, w, runtime_flag(False), info)
        for j in range(metric_idx.size):
            integrands(t, ss[metric_idx[j]], k, nx + N_INTEGRANDS * j)
    return st


def _run_dopri_src(x0: np.ndarray, m0: np.ndarray, p: np.ndarray, ip: np.ndarray, t0: float,
                   t_end: float, dt_rec: float, n_rec: int, record: bool,
                   sig_rec: np.ndarray, metric_idx: np.ndarray, t_window: float,
                   acc: np.ndarray, bound: float, rtol: float, atol: float, h0: float,
                   max_steps: int, x_end: np.ndarray, info: np.ndarray,
                   stats: np.ndarray) -> int:
    """Integrate one closed loop from ``t0`` to ``t_end`` with error control.

    Arguments as :func:`dynsurf.engine.kernel._run_kernel_src` where they share a name;
    ``dt_rec``/``n_rec``: the recorded rows are at ``t0 + i·dt_rec``, ``i < n_rec`` (all of
    them filled only if ``record``); ``rtol``/``atol``: tolerances; ``h0``: first trial step;
    ``max_steps``: limit of accepted steps; ``stats``: receives the counts ``ST_*``.

    Returns
    -------
    int
        Number of recorded rows filled (the initial point included).
    """
    nx = x0.size
    nm = metric_idx.size
    nq = nx + N_INTEGRANDS * nm
    nsig = ip[IP_NSIG]
    own_x = x0.copy()
    own_m = m0.copy()
    own_w = np.zeros(ip[IP_NW])
    own_s = np.zeros((2, nsig))
    own_k = np.zeros((7, nq))
    own_y = np.zeros((3, nq))
    own_r = np.zeros(nx)
    x = borrowed(own_x)
    m = borrowed(own_m)
    w = borrowed(own_w)
    sig = borrowed(own_s[0])
    ss = borrowed(own_s[1])
    y = borrowed(own_y[0])
    yt = borrowed(own_y[1])
    yn = borrowed(own_y[2])
    xr = borrowed(own_r)
    k1 = borrowed(own_k[0])
    k2 = borrowed(own_k[1])
    k3 = borrowed(own_k[2])
    k4 = borrowed(own_k[3])
    k5 = borrowed(own_k[4])
    k6 = borrowed(own_k[5])
    k7 = borrowed(own_k[6])
    p = borrowed(p)
    ip = borrowed(ip)
    acc = borrowed(acc)
    info = borrowed(info)
    sig_rec = borrowed(sig_rec)
    for j in range(4):
        stats[j] = 0.0
    stats[ST_T] = t0
    info[0] = OK
    info[1] = math.nan
    st = fam_init(t0, x, m, p, ip, w, info)
    if st == OK:
        st = fam_signals(t0, x, m, p, ip, sig, w, runtime_flag(False), info)
    if st == OK:
        st = _check(sig, bound, info, t0, runtime_flag(True))
    if st != OK:
        info[0] = st
        if math.isnan(info[1]):
            info[1] = t0
        for j in range(nx):
            x_end[j] = x[j]
        return 0
    for j in range(nm):
        acc_start(acc[j], sig[metric_idx[j]])
    if record:
        for j in range(nsig):
            sig_rec[0, j] = sig[j]
    for j in range(nx):
        y[j] = x[j]
    n_r = 1
    t = t0
    h = min(h0, t_end - t0)
    h_min = 1e-12 * max(1.0, abs(t_end))
    need_k1 = True
    rejected = False
    nfev = 0
    n_acc = 0
    n_rej = 0
    while t < t_end and n_acc < max_steps:
        if need_k1:
            st = _stage(t, y, nx, m, p, ip, w, k1, ss, metric_idx, info)
            nfev += 1
            if st != OK:
                break
            need_k1 = False
        # end the step exactly at the next breakpoint (t_window, t_end)
        tb = t_end
        if t < t_window < tb:
            tb = t_window
        hit = t + h >= tb - 1e-12 * max(1.0, abs(tb))
        if hit:
            h = tb - t
        st = OK
        for s in range(1, 7):
            for i in range(nq):
                if s == 1:
                    v = A21 * k1[i]
                elif s == 2:
                    v = A31 * k1[i] + A32 * k2[i]
                elif s == 3:
                    v = A41 * k1[i] + A42 * k2[i] + A43 * k3[i]
                elif s == 4:
                    v = A51 * k1[i] + A52 * k2[i] + A53 * k3[i] + A54 * k4[i]
                elif s == 5:
                    v = A61 * k1[i] + A62 * k2[i] + A63 * k3[i] + A64 * k4[i] + A65 * k5[i]
                else:
                    v = A71 * k1[i] + A73 * k3[i] + A74 * k4[i] + A75 * k5[i] + A76 * k6[i]
                yt[i] = y[i] + h * v
            if s == 6:
                for i in range(nq):
                    yn[i] = yt[i]
            c = C2 if s == 1 else (C3 if s == 2 else (C4 if s == 3 else (
                C5 if s == 4 else 1.0)))
            ks = k2 if s == 1 else (k3 if s == 2 else (k4 if s == 3 else (
                k5 if s == 4 else (k6 if s == 5 else k7))))
            st = _stage(t + c * h if s < 5 else t + h, yt, nx, m, p, ip, w, ks, ss,
                        metric_idx, info)
            nfev += 1
            if st != OK:
                break
        if st != OK:  # a trial point failed: reject and quarter the step, unless at h_min
            if h <= h_min:
                break
            st = OK
            info[0] = OK
            info[1] = math.nan
            h = max(0.25 * h, h_min)
            n_rej += 1
            rejected = True
            continue
        err = 0.0
        for i in range(nq):
            ei = h * (E1 * k1[i] + E3 * k3[i] + E4 * k4[i] + E5 * k5[i] + E6 * k6[i]
                      + E7 * k7[i])
            sc = atol + rtol * max(abs(y[i]), abs(yn[i]))
            err += (ei / sc) ** 2
        err = math.sqrt(err / nq)
        if not err <= 1.0:  # rejected (or NaN)
            if h <= h_min:
                st = INVALID_STEP
                info[0] = st
                info[1] = t
                info[2] = 0.0
                info[3] = err
                break
            fac = 0.2 if not math.isfinite(err) else max(0.2, 0.9 * err ** -0.2)
            h = max(h * fac, h_min)
            n_rej += 1
            rejected = True
            continue
        t_new = tb if hit else t + h
        st = _check(view(yn, 0, nx), bound, info, t_new, runtime_flag(False))
        if st != OK:
            break
        # the recorded rows inside (t, t_new], from the dense output, before the step's commit
        at_end = hit and tb == t_end
        while record and n_r < n_rec:
            tr = t0 + n_r * dt_rec
            if tr > t_new + 1e-9 * dt_rec and not (at_end and n_r == n_rec - 1):
                break
            tr = min(tr, t_new)
            th = (tr - t) / h
            th1 = 1.0 - th
            for i in range(nx):
                dy = yn[i] - y[i]
                bs = h * k1[i] - dy
                r4 = dy - h * k7[i] - bs
                r5 = h * (D1 * k1[i] + D3 * k3[i] + D4 * k4[i] + D5 * k5[i] + D6 * k6[i]
                          + D7 * k7[i])
                xr[i] = y[i] + th * (dy + th1 * (bs + th * (r4 + th1 * r5)))
            st = fam_signals(tr, xr, m, p, ip, ss, w, runtime_flag(False), info)
            if st != OK:
                break
            for j in range(nsig):
                sig_rec[n_r, j] = ss[j]
            n_r += 1
        if st != OK:
            break
        for j in range(nx):
            x[j] = yn[j]
        st = fam_step_end(t_new, x, m, p, ip, w, runtime_flag(False), info)
        if st == OK:
            st = fam_signals(t_new, x, m, p, ip, sig, w, runtime_flag(False), info)
        if st == OK:
            st = _check(sig, bound, info, t_new, runtime_flag(True))
        if st != OK:
            break
        for j in range(nm):
            acc_add(acc[j], y, yn, nx + N_INTEGRANDS * j, t, t_new, sig[metric_idx[j]],
                    t_window)
        for i in range(nq):
            y[i] = yn[i]
        n_acc += 1
        fac = 5.0 if err == 0.0 else min(5.0, max(0.2, 0.9 * err ** -0.2))
        if rejected:
            fac = min(fac, 1.0)
        rejected = False
        h = h * fac
        t = t_new
        need_k1 = True
    if st == OK and t < t_end:  # ran out of steps
        st = INVALID_STEP
        info[1] = t
        info[2] = 0.0
        info[3] = float(n_acc)
    info[0] = st
    if st != OK and math.isnan(info[1]):
        info[1] = t
    stats[ST_ACCEPTED] = n_acc
    stats[ST_REJECTED] = n_rej
    stats[ST_NFEV] = nfev
    stats[ST_T] = t
    for j in range(nx):
        x_end[j] = x[j]
    return n_r if record else 1


def make_dopri(tag: str, fam: Any) -> Callable[..., int]:
    """Compile the adaptive loop for one closed-loop family (lazily, on first call)."""
    stage = _function(_stage_src, f"_dopri_stage_{tag}", fam_rhs=fam.rhs,
                      fam_stage_signals=fam.stage_signals)
    py = _function(_run_dopri_src, f"run_dopri_{tag}", fam_init=fam.init,
                   fam_step_end=fam.step_end, fam_signals=fam.signals,
                   _stage=njit(cache=True, inline="always", _nrt=False)(stage))
    return njit(cache=True, nogil=True)(py)


_KERNELS: dict[int, Callable[..., int]] = {}


def simulate_dopri(sc: Any, packed: Any) -> Any:
    """Run a ``solver = "dopri5"`` scenario: compiled adaptive loop → :class:`Result`."""
    import time

    from dynsurf.core.layout import ACC_SIZE
    from dynsurf.engine import dispatch
    from dynsurf.engine.simulate import _settings, status_of
    from dynsurf.results.result import Result
    from dynsurf.scenarios.loader import scenario_dict

    s = sc.simulation
    if s.timing != "continuous":
        raise ValueError("simulation.solver: 'dopri5' supports timing = 'continuous' only "
                         "(the sampled timing is fixed-step: use solver = 'rk4')")
    code = dispatch._code(packed.ip)
    if code not in _KERNELS:
        _KERNELS[code] = make_dopri(dispatch.tag(code), dispatch.family(code))
    kernel = _KERNELS[code]
    for slot, fn in packed.functions.items():
        packed.ip[slot] = fn.address
    n_rec = s.n_steps // s.record_every + 1
    dt_rec = s.record_every * s.dt
    sig_rec = np.zeros((n_rec, int(packed.ip[IP_NSIG])))
    midx = packed.metric_idx
    acc = np.zeros((midx.size, ACC_SIZE))
    info = np.zeros(4)
    stats = np.zeros(4)
    x_end = np.zeros_like(packed.x0)
    t_window = math.inf if s.t_window is None else s.t_window
    t_final = s.n_steps * s.dt
    t_start = time.perf_counter()
    rows = kernel(packed.x0, packed.m0, packed.p, packed.ip, 0.0, t_final, dt_rec, n_rec,
                  True, sig_rec, midx, t_window, acc, s.divergence_bound, s.rtol, s.atol,
                  s.dt, 100_000_000, x_end, info, stats)
    wall = time.perf_counter() - t_start
    settings = _settings(sc, packed, wall, "compiled dopri5")
    # steps_done counts dt's reached (Result.duration = steps_done·dt, as for rk4)
    settings.update(rtol=s.rtol, atol=s.atol, steps_done=int(round(stats[ST_T] / s.dt)),
                    steps_accepted=int(stats[ST_ACCEPTED]),
                    steps_rejected=int(stats[ST_REJECTED]), nfev=int(stats[ST_NFEV]))
    rows = max(int(rows), 1)
    return Result(t=np.arange(rows) * dt_rec, data=sig_rec[:rows],
                  names=list(packed.signal_names), scenario=scenario_dict(sc),
                  settings=settings, status=status_of(packed, info),
                  acc={name: acc[j].copy() for j, name in enumerate(packed.metric_signals)})
