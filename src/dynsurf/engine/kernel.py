"""The compiled fixed-step loop: RK4 over the closed-loop state, two timing modes.

*continuous*: controller states are integrated with the plant and the control is evaluated
at every RK4 stage.  *sampled*: at every sample instant (a multiple of ``dt``) the control is
computed and held, and the controller states take one forward-Euler step of length ``Ts``;
the plant is integrated with RK4 under the held control in between.

Signals are computed and recorded at accepted steps only, never inside stages.  Metrics are
accumulated at every accepted step (:func:`dynsurf.metrics.acc_update`) whether or not the
time series is kept, so a batch needs no memory proportional to the number of steps.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from dynsurf.engine.dispatch import fam_control, fam_init, fam_rhs, fam_signals, fam_step_end
from dynsurf.engine.layout import (
    DIVERGED,
    IP_CTRL_HI,
    IP_CTRL_LO,
    IP_NSIG,
    IP_NW,
    OK,
)
from dynsurf.metrics import acc_start, acc_update


@njit(cache=True)
def _check_state(x: np.ndarray, bound: float, info: np.ndarray, t: float) -> int:
    for i in range(x.size):
        xi = x[i]
        if not (abs(xi) <= bound):  # also catches NaN
            info[0] = DIVERGED
            info[1] = t
            info[2] = i
            info[3] = xi
            return DIVERGED
    return OK


@njit(cache=True)
def _check_signals(sig: np.ndarray, bound: float, info: np.ndarray, t: float) -> int:
    for i in range(sig.size):
        si = sig[i]
        if not (abs(si) <= bound):
            info[0] = DIVERGED
            info[1] = t
            info[2] = -1 - i  # negative index: a signal, not a state
            info[3] = si
            return DIVERGED
    return OK


@njit(cache=True)
def _sample(t: float, x: np.ndarray, m: np.ndarray, p: np.ndarray, ip: np.ndarray,
            w: np.ndarray, k1: np.ndarray, ts: float, info: np.ndarray) -> int:
    """Sample instant: hold the control, then one Euler step of the controller states."""
    st = fam_control(t, x, m, p, ip, w, info)
    if st != OK:
        return st
    st = fam_rhs(t, x, m, p, ip, k1, w, False, info)
    for j in range(ip[IP_CTRL_LO], ip[IP_CTRL_HI]):
        x[j] += ts * k1[j]
    return st


@njit(cache=True)
def run_kernel(x0: np.ndarray, m0: np.ndarray, p: np.ndarray, ip: np.ndarray, t0: float,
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
    x = x0.copy()
    m = m0.copy()
    w = np.zeros(ip[IP_NW])
    sig = np.zeros(ip[IP_NSIG])
    sig_prev = np.zeros(ip[IP_NSIG])
    k1 = np.empty(nx)
    k2 = np.empty(nx)
    k3 = np.empty(nx)
    k4 = np.empty(nx)
    xt = np.empty(nx)
    ts = ts_steps * dt
    info[0] = OK
    info[1] = math.nan
    st = fam_init(t0, x, m, p, ip, w, info)
    if st == OK and sampled:
        st = _sample(t0, x, m, p, ip, w, k1, ts, info)
    if st == OK:
        st = fam_signals(t0, x, m, p, ip, sig, w, sampled, info)
    if st == OK:
        st = _check_signals(sig, bound, info, t0)
    if st != OK:
        info[0] = st
        if math.isnan(info[1]):
            info[1] = t0
        x_end[:] = x
        return 0
    for j in range(metric_idx.size):
        acc_start(acc[j], sig[metric_idx[j]])
    if record:
        sig_rec[0, :] = sig
    n_rec = 1
    done = 0
    for k in range(n_steps):
        t = t0 + k * dt
        if sampled and k > 0 and k % ts_steps == 0:
            st = _sample(t, x, m, p, ip, w, k1, ts, info)
            if st != OK:
                break
        # classical RK4 (engine's only fixed-step scheme)
        st = fam_rhs(t, x, m, p, ip, k1, w, sampled, info)
        for j in range(nx):
            xt[j] = x[j] + 0.5 * dt * k1[j]
        st = max(st, fam_rhs(t + 0.5 * dt, xt, m, p, ip, k2, w, sampled, info))
        for j in range(nx):
            xt[j] = x[j] + 0.5 * dt * k2[j]
        st = max(st, fam_rhs(t + 0.5 * dt, xt, m, p, ip, k3, w, sampled, info))
        for j in range(nx):
            xt[j] = x[j] + dt * k3[j]
        st = max(st, fam_rhs(t + dt, xt, m, p, ip, k4, w, sampled, info))
        if st != OK:
            break
        t_new = t0 + (k + 1) * dt
        for j in range(nx):
            xt[j] = x[j] + dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        st = _check_state(xt, bound, info, t_new)
        if st != OK:
            break
        x[:] = xt
        st = fam_step_end(t_new, x, m, p, ip, w, sampled, info)
        if st != OK:
            break
        sig_prev[:] = sig
        st = fam_signals(t_new, x, m, p, ip, sig, w, sampled, info)
        if st == OK:
            st = _check_signals(sig, bound, info, t_new)
        if st != OK:
            break
        done = k + 1
        for j in range(metric_idx.size):
            mi = metric_idx[j]
            acc_update(acc[j], t, sig_prev[mi], t_new, sig[mi], t_window)
        if record and done % rec_stride == 0:
            sig_rec[n_rec, :] = sig
            n_rec += 1
    info[0] = st
    if st != OK and math.isnan(info[1]):
        info[1] = t0 + (done + 1) * dt
    x_end[:] = x
    return done
