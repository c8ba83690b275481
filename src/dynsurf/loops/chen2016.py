"""Closed loop of P1: SISO plant + static actuator + adaptive neural DSC-ISMC + reference.

State ``x = [plant state (nx_p), ∫e, β_2..β_n, Ŵ (q), ε̂_N]``; step memory
``m = [u_held, t_k, actuator-chain memory]``: the held control (sampled timing) and the
memory of the actuator chain at the last accepted step ``t_k`` (blocks/actuator_chain.py; a
chain of static blocks, such as P1's saturation, has none and costs nothing at step ends).
The family-specific part of ``ip`` (after the engine header) and the work array are laid
out by :mod:`dynsurf.loops.chen2016_pack`.

Two caches in the work array save evaluations without changing a single operation: the
reference is evaluated once per distinct time (RK4 stages 2 and 3 share ``t + dt/2``), and the
control law evaluated by :func:`signals` at an accepted point is reused by the next
:func:`rhs` call at the same ``(t, x)`` (RK4 stage 1 of the next step), so a step costs four
evaluations of the law, not five.  A zeroed work array has both caches empty.
"""

from __future__ import annotations

import math

import numpy as np

from dynsurf.blocks.actuator_chain import chain_commit, chain_eval, chain_switching
from dynsurf.blocks.controller_chen2016 import isdsc_law
from dynsurf.blocks.references import reference_at
from dynsurf.core.fnptr import CANON, DERIV, call_plant
from dynsurf.core.helpers import runtime_flag, small_index, view
from dynsurf.core.hot import njit_norc
from dynsurf.core.layout import IP_HEADER, IP_NM, IP_PLANT_FN, OK

# family ip offsets (the plant function's address is the engine header's IP_PLANT_FN)
I_N = IP_HEADER + 0
I_NXP = IP_HEADER + 1
I_PLANT_OFF = IP_HEADER + 2
I_PLANT_LEN = IP_HEADER + 3
I_REF_KIND = IP_HEADER + 4
I_REF_OFF = IP_HEADER + 5
I_REF_LEN = IP_HEADER + 6
I_CHAIN = IP_HEADER + 7  # ip offset of the actuator chain (blocks/actuator_chain.py)
I_W_CAND = IP_HEADER + 8  # work offset of the chain's candidate memory
I_CP_OFF = IP_HEADER + 9
I_CP_LEN = IP_HEADER + 10
I_Q = IP_HEADER + 11
I_USE_NN = IP_HEADER + 12
I_ROBUST = IP_HEADER + 13
I_REF_FN = IP_HEADER + 14  # address of an expression reference's compiled function
I_CODES = IP_HEADER + 15  # q codes follow

# work array: [z (n), yref (3), aux (3n+1), phi (q), u, v, scratch (controller-state size),
#              cache: ref_ok, ref_t, ev_ok, ev_v, ev_t, ev_x (nx)]
C_REF_OK = 0  # 1.0 when yref holds the reference at time ref_t
C_REF_T = 1
C_EV_OK = 2  # 1.0 when scratch and ev_v hold the (not held) law evaluated at (ev_t, ev_x)
C_EV_V = 3
C_EV_T = 4
C_EV_X = 5
CACHE_SIZE = 5  # plus nx

# Speed (docs/performance.md): the functions below run several times per step.  They are
# inlined by LLVM into the engine's dispatch functions (forceinline) and compiled without
# reference counting (_nrt=False: they allocate nothing and return no array), because numba
# would otherwise count references for every array argument and view at every call.  Each
# reads its layout from ``ip`` once (_layout), as small_index values, and builds the views it
# passes to the blocks with core.helpers.view: no negative-index wraparound, no slice clamping.
# Unlike P2's, this family's _evaluate stays inlined (njit_norc): out of line (njit_outline) it
# shortened the cold compile a little but made every step clearly slower, its evaluation being
# short next to a call's cost (docs/performance.md, "Compile time").


#: step memory: held control, time of the last accepted step, then the chain's memory
M_HELD = 0
M_TK = 1
M_CHAIN = 2


def work_size(n: int, q: int, nx: int, nxp: int, chain_mem: int = 0) -> int:
    """Size of the work array for order ``n``, ``q`` weights and ``nx`` states.

    The actuator chain's candidate memory (``chain_mem`` entries) comes last.
    """
    return 4 * n + 6 + q + (nx - nxp) + CACHE_SIZE + nx + chain_mem


@njit_norc
def _layout(ip: np.ndarray) -> tuple[int, int, int, int, int, int]:
    """``(n, nxp, q, nxc, o_sc, o_c)`` of a packed loop, read from ``ip`` once per call.

    Order, plant-state size, number of weights, controller-state size (``nx = nxp + nxc``),
    and the offsets of the scratch block (controller-state derivatives) and of the caches in
    the work array.  The values are :func:`~dynsurf.core.helpers.small_index`, so that the
    accesses derived from them need no negative-index wraparound.
    """
    n = small_index(ip[I_N])
    nxp = small_index(ip[I_NXP])
    q = small_index(ip[I_Q])
    nxc = n + q + 1  # xc_size(n, q)
    o_sc = 4 * n + 6 + q
    return n, nxp, q, nxc, o_sc, o_sc + nxc


@njit_norc
def _law_cached(t: float, x: np.ndarray, w: np.ndarray, nx: int, oc: int) -> bool:
    """Whether the cached evaluation of the law is at exactly ``(t, x)``."""
    hit = w[oc + C_EV_OK] == 1.0 and w[oc + C_EV_T] == t
    j = 0
    while hit and j < nx:
        hit = w[oc + C_EV_X + j] == x[j]
        j += 1
    return hit


@njit_norc
def _evaluate(t: float, x: np.ndarray, m: np.ndarray, p: np.ndarray, ip: np.ndarray,
              w: np.ndarray, lay: tuple[int, int, int, int, int, int], dxc: np.ndarray,
              use_held: bool, init: bool, info: np.ndarray) -> float:
    """Compute the control at ``(t, x)``; fill the work array; return the applied ``v``.

    ``lay`` is :func:`_layout` of ``ip``.  An actuator block that refuses the step (the ode
    backlash beyond its stability limit) sets ``info`` (code, time, block, value).
    """
    n, nxp, q, nxc, o_sc, oc = lay
    p_off = small_index(ip[I_PLANT_OFF])
    r_off = small_index(ip[I_REF_OFF])
    c_off = small_index(ip[I_CP_OFF])
    z = view(w, 0, n)
    yref = view(w, n, n + 3)
    aux = view(w, n + 3, 4 * n + 4)
    phi = view(w, 4 * n + 4, 4 * n + 4 + q)
    # canonical coordinates z (P1 eqs. 7-12) from the plant's compiled function
    call_plant(ip[IP_PLANT_FN], CANON, t, view(x, 0, nxp), view(w, 4 * n + 5 + q, 4 * n + 6 + q),
               view(p, p_off, p_off + small_index(ip[I_PLANT_LEN])), z)
    if not (w[oc + C_REF_OK] == 1.0 and w[oc + C_REF_T] == t):
        rp = view(p, r_off, r_off + small_index(ip[I_REF_LEN]))
        reference_at(ip[I_REF_KIND], ip[I_REF_FN], t, rp, yref)
        w[oc + C_REF_OK] = 1.0
        w[oc + C_REF_T] = t
    cp = view(p, c_off, c_off + small_index(ip[I_CP_LEN]))
    codes = view(ip, I_CODES, I_CODES + q)
    u = isdsc_law(n, z, yref, view(x, nxp, nxp + nxc), cp, codes, ip[I_USE_NN] != 0,
                  ip[I_ROBUST] != 0, init, dxc, aux, phi)
    if use_held:
        u = m[M_HELD]
    # the actuator chain from u to the plant's input v (init: the backlash jumps, t_k = t)
    v, code, value = chain_eval(u, t - m[M_TK], init, p, ip, small_index(ip[I_CHAIN]), m,
                                M_CHAIN, w, small_index(ip[I_W_CAND]))
    if code != OK:
        info[0] = code
        info[1] = t
        info[2] = 0.0
        info[3] = value
    w[4 * n + 4 + q] = u
    w[4 * n + 5 + q] = v
    return v


@njit_norc
def init(t: float, x: np.ndarray, m: np.ndarray, p: np.ndarray, ip: np.ndarray,
         w: np.ndarray, info: np.ndarray) -> int:
    """Set ``β_i(0) = z̄_i(0)`` (P1 §Step 1–n) and the held control; empty the caches."""
    lay = _layout(ip)
    n, nxp, q, nxc, o, oc = lay
    w[oc + C_REF_OK] = 0.0
    w[oc + C_EV_OK] = 0.0
    m[M_TK] = t
    _evaluate(t, x, m, p, ip, w, lay, view(w, o, o + nxc), runtime_flag(False),
              runtime_flag(True), info)
    m[M_HELD] = w[4 * n + 4 + q]
    chain_commit(ip, small_index(ip[I_CHAIN]), m, M_CHAIN, w, small_index(ip[I_W_CAND]))
    return int(info[0])


@njit_norc
def rhs(t: float, x: np.ndarray, m: np.ndarray, p: np.ndarray, ip: np.ndarray,
        dx: np.ndarray, w: np.ndarray, use_held: bool, info: np.ndarray) -> int:
    """Closed-loop derivative ``dx = F(t, x)`` (the law is reused if cached at ``(t, x)``)."""
    lay = _layout(ip)
    n, nxp, q, nxc, o, oc = lay
    if not use_held and _law_cached(t, x, w, nxp + nxc, oc):
        v = w[oc + C_EV_V]
        for j in range(nxc):
            dx[nxp + j] = w[o + j]
    else:
        v = _evaluate(t, x, m, p, ip, w, lay, view(dx, nxp, nxp + nxc), use_held,
                      runtime_flag(False), info)
        if use_held:
            for j in range(nxp, nxp + nxc):
                dx[j] = 0.0
    p_off = small_index(ip[I_PLANT_OFF])
    iv = 4 * n + 5 + q
    w[iv] = v
    call_plant(ip[IP_PLANT_FN], DERIV, t, view(x, 0, nxp), view(w, iv, iv + 1),
               view(p, p_off, p_off + small_index(ip[I_PLANT_LEN])), view(dx, 0, nxp))
    return int(info[0])


@njit_norc
def control(t: float, x: np.ndarray, m: np.ndarray, p: np.ndarray, ip: np.ndarray,
            w: np.ndarray, info: np.ndarray) -> int:
    """Sampled timing: compute and hold ``u`` at a sample instant."""
    lay = _layout(ip)
    n, nxp, q, nxc, o, oc = lay
    w[oc + C_EV_OK] = 0.0
    _evaluate(t, x, m, p, ip, w, lay, view(w, o, o + nxc), runtime_flag(False),
              runtime_flag(False), info)
    m[M_HELD] = w[4 * n + 4 + q]
    return int(info[0])


@njit_norc
def step_end(t: float, x: np.ndarray, m: np.ndarray, p: np.ndarray, ip: np.ndarray,
             w: np.ndarray, use_held: bool, info: np.ndarray) -> int:
    """Commit the actuator chain's memory at the accepted point (nothing for static chains)."""
    if ip[IP_NM] <= M_CHAIN:
        return OK
    lay = _layout(ip)
    n, nxp, q, nxc, o, oc = lay
    w[oc + C_EV_OK] = 0.0
    _evaluate(t, x, m, p, ip, w, lay, view(w, o, o + nxc), use_held, runtime_flag(False), info)
    chain_commit(ip, small_index(ip[I_CHAIN]), m, M_CHAIN, w, small_index(ip[I_W_CAND]))
    m[M_TK] = t
    return int(info[0])


@njit_norc
def signals(t: float, x: np.ndarray, m: np.ndarray, p: np.ndarray, ip: np.ndarray,
            sig: np.ndarray, w: np.ndarray, use_held: bool, info: np.ndarray) -> int:
    """Write the recorded signals (names in ``Chen2016Layout.signal_names``)."""
    lay = _layout(ip)
    n, nxp, q, nxc, o, oc = lay
    v = _evaluate(t, x, m, p, ip, w, lay, view(w, o, o + nxc), use_held, runtime_flag(False),
                  info)
    w[oc + C_EV_OK] = 0.0 if use_held else 1.0
    w[oc + C_EV_V] = v
    w[oc + C_EV_T] = t
    for j in range(nxp + nxc):
        w[oc + C_EV_X + j] = x[j]
    stage_signals(t, x, m, p, ip, sig, w, use_held, info)
    aux = view(w, n + 3, 4 * n + 4)
    wn = 0.0
    for k in range(q):
        wn += x[nxp + n + k] ** 2
    sig[6] = math.sqrt(wn)
    sig[7] = x[nxp + n + q]  # ε̂_N
    sig[8] = x[nxp]  # ∫e
    sig[9] = aux[3 * n - 1]  # NN term
    sig[10] = aux[3 * n]  # robust term
    o = 11
    for i in range(n):
        sig[o + i] = aux[1 + i]  # s_i
    o += n
    for i in range(n - 1):
        sig[o + i] = x[nxp + 1 + i]  # β_{i+2}
    o += n - 1
    for i in range(n):
        sig[o + i] = w[i]  # z_i
    o += n
    for i in range(nxp):
        sig[o + i] = x[i]
    return int(info[0])


@njit_norc
def switching(t: float, x: np.ndarray, m: np.ndarray, p: np.ndarray, ip: np.ndarray,
              g: np.ndarray, w: np.ndarray, info: np.ndarray) -> int:
    """The actuator chain's switching functions at the evaluation the work array holds.

    Read after :func:`signals` at ``(t, x)``: the chain's kinks as functions of the controller
    output ``u`` (:func:`~dynsurf.blocks.actuator_chain.chain_switching`), which the step
    loop locates with ``simulation.locate_kinks``.
    """
    n = small_index(ip[I_N])
    q = small_index(ip[I_Q])
    return chain_switching(w[4 * n + 4 + q], p, ip, small_index(ip[I_CHAIN]), g, 0)


@njit_norc
def stage_signals(t: float, x: np.ndarray, m: np.ndarray, p: np.ndarray, ip: np.ndarray,
                  sig: np.ndarray, w: np.ndarray, use_held: bool, info: np.ndarray) -> int:
    """Write ``y, y_d, ẏ_d, e, u, v`` (the metric signals among them) from the evaluation the
    work array holds (the last ``rhs`` at ``(t, x)``).

    :func:`signals` evaluates, calls this and writes the rest; the kernels call it after the
    ``rhs`` of a stage, for the metric integrands at the stages (no second evaluation, and
    only these six entries).
    """
    n = small_index(ip[I_N])
    q = small_index(ip[I_Q])
    sig[0] = w[0]  # y = z_1
    sig[1] = w[n]  # y_d
    sig[2] = w[n + 1]  # yd_dot
    sig[3] = w[n + 3]  # e = aux[0]
    sig[4] = w[4 * n + 4 + q]  # u
    sig[5] = w[4 * n + 5 + q]  # v
    return OK
