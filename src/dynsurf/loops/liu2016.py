"""Closed loop of P2: MIMO plant + backlash-like hysteresis + prescribed-performance DSC.

Liu, Wang, Zhang (2016), spec §3.  ``m`` subsystems, each with its reference, performance
bounds, controller (:func:`dynsurf.blocks.controller_liu2016.liu_law`) and hysteresis.

Arrays
------
State ``x = [plant (Σ n_j), controller of subsystem 1, …, controller of subsystem m]`` (each
controller block as in :mod:`dynsurf.blocks.controller_liu2016`).  The family part of ``ip``,
the parameter offsets and the work array are laid out by
:mod:`dynsurf.loops.liu2016_pack`.

Step memory ``m``: per subsystem (stride :data:`MS`) ``[u_k, v_k, v_held, guard count,
min margin, t of min margin, min relative margin, t of first violation (−1: none)]``, then
``t_k``, the time of the last accepted step.

Hysteresis (spec §3.2, §3.9).  ``(u_k, v_k)`` is the hysteresis state at the last accepted
step.  At any evaluation time ``t`` inside the next step (RK4 stages included) the control
``v(t)`` is computed and ``u(t)`` follows from ``(u_k, v_k, v(t))``:

* ``closed_form``: ``u = backlash_step(u_k, v_k, v)``, exact for a monotone ``v`` over the step
  and independent of how ``v̇`` would be approximated;
* ``ode``: ``u = backlash_ode_step(u_k, v_k, v, t − t_k)``, one RK4 step of eq. 2 with the
  backward difference ``v̇ = (v − v_k)/(t − t_k)``; an evaluation (RK4 stage or accepted
  point) whose stiffness ``ξ|v − v_k|`` is not below the stability limit stops the run with
  INVALID_STEP.

:func:`step_end` commits ``(u_{k+1}, v_{k+1})`` after every accepted step.  At ``t = 0`` the
hysteresis moves from the configured ``(u0, v0)`` to the controller's ``v(0)`` along the closed
form (an instantaneous move has no ODE step).

Stops (``info = [code, t, index, value]``)
------------------------------------------
* BOUND_VIOLATION (PPC on): ``e_j`` on or outside ``(ς_j M_j, ς_j M̄_j)`` at any evaluation;
  ``index = j`` (lower bound) or ``j + 0.5`` (upper), ``value`` = the margin (≤ 0).  The first
  stop of a step is kept: later RK4 stages of the same step return the same code unchanged.
* SINGULAR: the literal eq. 38 met ``|η_{j,n}| <= η_tol``; ``index = j``, ``value = η``.
* INVALID_STEP: ode hysteresis too stiff; ``index = j``, ``value = ξ|Δv|``.

Speed
-----
Arrays are indexed at offsets instead of sliced wherever the called function allows it, and
the family's functions are compiled without reference counting
(:data:`dynsurf.core.hot.njit_norc`): in compiled code every array argument or view
costs two atomic reference-count operations, which were half the run time.
:func:`step_end` evaluates the full derivative at the accepted point, which is exactly the
first RK4 stage of the next step and the point :func:`signals` records: both reuse it when
``(t, x, use_held)`` match bit for bit, so a step costs four evaluations instead of six.
The functions of ``t`` alone (references, performance function eq. 4) are kept per time
(``I_W_TIME``): a step has two distinct evaluation times after its first stage.  Diagonal-
lattice networks use :func:`dynsurf.blocks.rbf.rbf_basis_lattice_at` (three ``exp`` per
network instead of one per node, same values up to rounding), other layouts eq. 10 node by
node.  The blocks' hot functions are force-inlined into the family's (``njit_norc``);
:func:`_evaluate` itself is one out-of-line function (``njit_outline``): its six inlined copies
in the step loop dominated the kernel's cold compile, while a call per evaluation costs
nothing measurable against it (docs/performance.md, "Compile time").
"""

from __future__ import annotations

import math

import numpy as np

from dynsurf.blocks.actuator_chain import chain_commit, chain_eval
from dynsurf.blocks.controller_liu2016 import (
    A_ETA,
    A_NN,
    A_S,
    A_SIGMA,
    A_XCDOT,
    A_XD,
    AUX_ETA_N,
    AUX_GUARD,
    AUX_STEP,
    AUX_STRIDE,
    AUX_TERM,
    AUX_V,
    liu_law,
    liu_law_input,
)
from dynsurf.blocks.performance import (
    PPC_ABOVE,
    PPC_INSIDE,
    PPC_INVALID,
    performance_function,
    ppc_h,
    ppc_margins,
    ppc_transform,
)
from dynsurf.blocks.plants_mimo import strict_feedback_rate
from dynsurf.blocks.rbf import rbf_basis_at, rbf_basis_lattice_at, rbf_denominator
from dynsurf.blocks.references import reference_at
from dynsurf.core.fnptr import SF_D, SF_F, SF_G, call_plant
from dynsurf.core.helpers import runtime_flag
from dynsurf.core.hot import njit_norc, njit_outline
from dynsurf.core.layout import (
    BOUND_VIOLATION,
    DIVERGED,
    INVALID_STEP,
    IP_HEADER,
    IP_PLANT_FN,
    OK,
    SINGULAR,
)

# family ip offsets
I_M = IP_HEADER + 0
I_NXP = IP_HEADER + 1
I_PLANT_OFF = IP_HEADER + 2  # the plant function's address is the header's IP_PLANT_FN
I_PLANT_LEN = IP_HEADER + 3
I_VARIANT = IP_HEADER + 4
I_PPC = IP_HEADER + 5
I_LITERAL = IP_HEADER + 6
I_SIGN19 = IP_HEADER + 7
I_SIGN39 = IP_HEADER + 8
I_XHAT1_Z = IP_HEADER + 9
I_W_G = IP_HEADER + 10  # work offsets: g, d, f (nxp each), u, v (m each)
I_W_D = IP_HEADER + 11
I_W_F = IP_HEADER + 12
I_W_U = IP_HEADER + 13
I_W_V = IP_HEADER + 14
I_W_CACHE = IP_HEADER + 15  # [valid, t, use_held, x (nx), dx (nx)] of the last step_end
I_W_DX = IP_HEADER + 16  # derivative scratch (nx) for evaluations outside rhs
I_W_TIME = IP_HEADER + 17  # [valid, t] of the per-time values (y_d, ς) in the PPC blocks
I_SUB = IP_HEADER + 18  # per-subsystem table starts here

#: ``w[0 : max(3, widest network input)]`` is scratch: the output of ``reference_eval`` and
#: ``ppc_transform``, then the input vector of each RBF network.
W_SCRATCH_MIN = 3

# per-subsystem table fields
S_N = 0  # order n_j
S_XOFF = 1  # first plant state
S_COFF = 2  # first controller state (absolute in x)
S_CSIZE = 3  # controller-state size
S_CP = 4  # p offset of the controller block
S_CPLEN = 5
S_REFK = 6
S_REFO = 7
S_REFL = 8
S_PPC = 9  # p offset of [ς_0, ς_∞, l, δ, M, M̄, η_0]
S_CHAIN = 10  # ip offset of the actuator chain of this channel (blocks/actuator_chain.py)
S_AUX = 11  # w offset of the law's aux
S_YREF = 12  # w offset of (y_d, ẏ_d, ÿ_d)
S_PPCW = 13  # w offset of the PPC block (PW entries)
S_TH = 14  # w offset of θ (Σ N_i)
S_NET = 15  # ip offset of the n network entries
S_NNOFF = 16  # ip offset of the n + 1 cumulative node counts
S_SIG = 17  # first recorded signal of this subsystem
S_CHMEM = 18  # m offset of the chain's memory
S_CHCAND = 19  # w offset of the chain's candidate memory
S_REFFN = 20  # address of an expression reference's compiled function
SUB_STRIDE = 21

# network entry
NET_NODES = 0
NET_DIM = 1
NET_CENTRES = 2  # p offset, (nodes × dim) row-major
NET_WIDTH = 3  # p index of the width
NET_TSS = 4  # two_sigma_sq flag
NET_INPUTS = 5  # ip offset of the input codes (state index, or nxp + J for u_J)
NET_LAT = 6  # p offset of the line-lattice constants (rbf.lattice_block), -1: node by node
NET_STRIDE = 7

# PPC work block
PW_E, PW_RHO, PW_RHO_DOT, PW_Z1, PW_R, PW_H, PW_LOWER, PW_UPPER, PW_MARGIN = range(9)
PW = 9

# step memory per subsystem
M_VHELD, M_GUARD, M_MIN, M_TMIN, M_MINREL, M_TVIOL = range(6)
MS = 6

#: Names of the per-subsystem base signals, in the order :func:`signals` writes them (each
#: followed by the subsystem number).
BASE_SIGNALS = ("y", "y_d", "yd_dot", "e", "rho", "lower", "upper", "margin", "rel_margin",
                "z{j}_1", "r", "h", "v", "u", "rho_hat", "guard", "law_term", "min_margin",
                "min_rel_margin", "t_min_margin", "t_first_violation")


@njit_norc
def _stop(info: np.ndarray, code: int, t: float, index: float, value: float) -> int:
    info[0] = code
    info[1] = t
    info[2] = index
    info[3] = value
    return code


@njit_outline
def _evaluate(t: float, x: np.ndarray, m: np.ndarray, p: np.ndarray, ip: np.ndarray,
              w: np.ndarray, dx: np.ndarray, use_held: bool, init: bool, jump: bool,
              info: np.ndarray) -> int:
    """Every subsystem's control and hysteresis output at ``(t, x)``; fills ``w``.

    ``dx`` receives the controller-state derivative at the controller offsets (``dx[nxp:]``);
    ``jump`` forces the closed-form hysteresis (initial move).
    """
    nxp = ip[I_NXP]
    nsub = ip[I_M]
    po = ip[I_PLANT_OFF]
    wg = ip[I_W_G]
    wd = ip[I_W_D]
    wu = ip[I_W_U]
    wv = ip[I_W_V]
    # g, d known to the controller (spec §3.5), from the plant's compiled function
    pp = p[po : po + ip[I_PLANT_LEN]]
    uu = w[wu : wu + nsub]
    call_plant(ip[IP_PLANT_FN], SF_G, t, x, uu, pp, w[wg : wg + nxp])
    call_plant(ip[IP_PLANT_FN], SF_D, t, x, uu, pp, w[wd : wd + nxp])
    variant = ip[I_VARIANT]
    ppc_on = ip[I_PPC] != 0
    literal = ip[I_LITERAL] != 0
    sign19 = float(ip[I_SIGN19])
    sign39 = float(ip[I_SIGN39])
    xhat1_z = ip[I_XHAT1_Z] != 0
    tk = m[nsub * MS]
    # the functions of t alone (references, eq. 4) are kept per time: RK4 stages 2 and 3 share
    # t + dt/2, stage 4 and step_end share t + dt
    tc = ip[I_W_TIME]
    fresh = not (w[tc] != 0.0 and w[tc + 1] == t)
    if fresh:
        w[tc] = 0.0  # valid again only once every subsystem has written its values
        w[tc + 1] = t
    for j in range(nsub):
        sb = I_SUB + j * SUB_STRIDE
        n = ip[sb + S_N]
        xo = ip[sb + S_XOFF]
        co = ip[sb + S_COFF]
        yr = ip[sb + S_YREF]
        pq = ip[sb + S_PPC]
        pw = ip[sb + S_PPCW]
        if fresh:
            ro = ip[sb + S_REFO]
            reference_at(ip[sb + S_REFK], ip[sb + S_REFFN], t, p[ro : ro + ip[sb + S_REFL]],
                         w[yr : yr + 3])
            rho, rho_dot = performance_function(t, p[pq], p[pq + 1], p[pq + 2])  # eq. 4
            w[pw + PW_RHO] = rho
            w[pw + PW_RHO_DOT] = rho_dot
        else:
            rho = w[pw + PW_RHO]
            rho_dot = w[pw + PW_RHO_DOT]
        m_lo = p[pq + 4]
        m_hi = p[pq + 5]
        e = x[xo] - w[yr]  # e_j = y_j − y_jd
        pst = ppc_transform(e, rho, m_lo, m_hi, w)  # eqs. 9, 12, into w[0:3]
        lower, upper = ppc_margins(e, rho, m_lo, m_hi)  # eqs. 5-6
        w[pw + PW_E] = e
        w[pw + PW_LOWER] = lower
        w[pw + PW_UPPER] = upper
        w[pw + PW_MARGIN] = min(lower, upper)
        if ppc_on:
            if pst == PPC_INVALID:
                return _stop(info, DIVERGED, t, float(xo), e)
            if pst != PPC_INSIDE:  # spec §3.3: leaving the bounds is P2's claim failing
                side = 0.5 if pst == PPC_ABOVE else 0.0
                return _stop(info, BOUND_VIOLATION, t, j + 1 + side, w[2])
            z1 = w[0]
            r = w[1]
            h = ppc_h(e, rho, rho_dot, w[yr + 1])  # eq. 13
        else:  # spec §3.6 baseline: z_{j,1} := e_j, r_j := 1, h_j := ẏ_jd
            z1 = e
            r = 1.0
            h = w[yr + 1]
        w[pw + PW_Z1] = z1
        w[pw + PW_R] = r
        w[pw + PW_H] = h
        # RBF bases θ_{j,i} (Lemma 1, eq. 10); the input vector goes into w[0:dim]
        th0 = ip[sb + S_TH]
        nno = ip[sb + S_NNOFF]
        for i in range(n):
            ne = ip[sb + S_NET] + i * NET_STRIDE
            nodes = ip[ne + NET_NODES]
            if nodes == 0:
                continue
            dim = ip[ne + NET_DIM]
            io = ip[ne + NET_INPUTS]
            for q in range(dim):
                code = ip[io + q]
                w[q] = x[code] if code < nxp else w[wu + code - nxp]
            c0 = ip[ne + NET_CENTRES]
            o = th0 + ip[nno + i]
            lat = ip[ne + NET_LAT]
            denom = rbf_denominator(p[ip[ne + NET_WIDTH]], ip[ne + NET_TSS] != 0)
            if lat >= 0:  # diagonal lattice: the same eq. 10 values with three exp (rbf module)
                rbf_basis_lattice_at(w, 0, p, c0, nodes, dim, p, lat, denom, w, o)
            else:
                rbf_basis_at(w, 0, p, c0, nodes, dim, denom, w, o)
        ao = ip[sb + S_AUX]
        st = liu_law(n, x, xo, co, w, wg + xo, wd + xo, th0, ao, z1, r, h, ip, nno, p,
                     ip[sb + S_CP], variant, literal, sign19, sign39, init, xhat1_z, p[pq + 6],
                     dx, co)
        if st != OK:
            return _stop(info, SINGULAR, t, float(j + 1), w[ao + AUX_ETA_N])
        v = m[j * MS + M_VHELD] if use_held else w[ao + AUX_V]
        # the actuator chain from v_j to the plant input u_j (P2: the backlash-like
        # hysteresis, eqs. 2-3, exact closed form or the checked ODE step; spec §3.9)
        u, code, value = chain_eval(v, t - tk, jump, p, ip, ip[sb + S_CHAIN], m,
                                    ip[sb + S_CHMEM], w, ip[sb + S_CHCAND])
        if code != OK:
            return _stop(info, INVALID_STEP, t, float(j + 1), value)
        w[wu + j] = u
        w[wv + j] = v
        liu_law_input(n, w, wg + xo, u, variant, dx, co)
    w[tc] = 1.0
    return OK


@njit_norc
def _rhs_core(t: float, x: np.ndarray, m: np.ndarray, p: np.ndarray, ip: np.ndarray,
              dx: np.ndarray, w: np.ndarray, use_held: bool, info: np.ndarray) -> int:
    """Evaluate the controllers and the plant: the closed-loop derivative into ``dx``."""
    nxp = ip[I_NXP]
    st = _evaluate(t, x, m, p, ip, w, dx, use_held, runtime_flag(False), runtime_flag(False),
                   info)
    if st != OK:
        return st
    if use_held:
        for k in range(nxp, x.size):
            dx[k] = 0.0
    po = ip[I_PLANT_OFF]
    wu = ip[I_W_U]
    wf = ip[I_W_F]
    wg = ip[I_W_G]
    wd = ip[I_W_D]
    call_plant(ip[IP_PLANT_FN], SF_F, t, x, w[wu : wu + ip[I_M]], p[po : po + ip[I_PLANT_LEN]],
               w[wf : wf + nxp])
    for j in range(ip[I_M]):
        sb = I_SUB + j * SUB_STRIDE
        n = ip[sb + S_N]
        xo = ip[sb + S_XOFF]
        for i in range(n):
            k = xo + i
            drive = x[k + 1] if i < n - 1 else w[wu + j]
            dx[k] = strict_feedback_rate(w[wf + k], w[wd + k], w[wg + k], drive)  # eq. 1
    return OK


@njit_norc
def _cache_hit(t: float, x: np.ndarray, ip: np.ndarray, w: np.ndarray, use_held: bool) -> bool:
    """Whether ``w`` holds :func:`step_end`'s evaluation at exactly this ``(t, x, use_held)``."""
    c = ip[I_W_CACHE]
    if w[c] == 0.0 or w[c + 1] != t or (w[c + 2] != 0.0) != use_held:
        return False
    for k in range(x.size):
        if w[c + 3 + k] != x[k]:
            return False
    return True


@njit_norc
def _track(t: float, m: np.ndarray, ip: np.ndarray, w: np.ndarray, first: bool) -> None:
    """Update the running margin statistics in ``m`` from the last evaluation."""
    for j in range(ip[I_M]):
        pw = ip[I_SUB + j * SUB_STRIDE + S_PPCW]
        mg = w[pw + PW_MARGIN]
        rel = mg / w[pw + PW_RHO]
        o = j * MS
        if first or mg < m[o + M_MIN]:
            m[o + M_MIN] = mg
            m[o + M_TMIN] = t
        if first or rel < m[o + M_MINREL]:
            m[o + M_MINREL] = rel
        if first:
            m[o + M_TVIOL] = -1.0
        if mg <= 0.0 and m[o + M_TVIOL] < 0.0:
            m[o + M_TVIOL] = t


@njit_norc
def _commit(m: np.ndarray, ip: np.ndarray, w: np.ndarray) -> None:
    """Commit every channel's actuator-chain memory (evaluated at the accepted point)."""
    for j in range(ip[I_M]):
        sb = I_SUB + j * SUB_STRIDE
        chain_commit(ip, ip[sb + S_CHAIN], m, ip[sb + S_CHMEM], w, ip[sb + S_CHCAND])


@njit_norc
def init(t: float, x: np.ndarray, m: np.ndarray, p: np.ndarray, ip: np.ndarray,
         w: np.ndarray, info: np.ndarray) -> int:
    """Complete ``x(0)`` (filters ``x^c(0) = x^d(0)``, models ``x̂(0)``) and the memory."""
    nsub = ip[I_M]
    m[nsub * MS] = t
    w[ip[I_W_CACHE]] = 0.0
    o = ip[I_W_DX]
    st = _evaluate(t, x, m, p, ip, w, w[o : o + x.size], runtime_flag(False), runtime_flag(True),
                   runtime_flag(True), info)
    if st != OK:
        return st
    _commit(m, ip, w)
    for j in range(nsub):
        m[j * MS + M_VHELD] = w[ip[I_W_V] + j]
        m[j * MS + M_GUARD] = 0.0
    _track(t, m, ip, w, runtime_flag(True))
    return OK


@njit_norc
def rhs(t: float, x: np.ndarray, m: np.ndarray, p: np.ndarray, ip: np.ndarray,
        dx: np.ndarray, w: np.ndarray, use_held: bool, info: np.ndarray) -> int:
    """Closed-loop derivative ``dx = F(t, x)`` with ``u`` from the hysteresis memory."""
    if info[0] != OK:  # an earlier stage of this step already stopped the run: keep its info
        for k in range(dx.size):
            dx[k] = 0.0
        return int(info[0])
    c = ip[I_W_CACHE]
    if _cache_hit(t, x, ip, w, use_held):
        nx = x.size
        for k in range(nx):
            dx[k] = w[c + 3 + nx + k]
        return OK
    w[c] = 0.0
    st = _rhs_core(t, x, m, p, ip, dx, w, use_held, info)
    if st != OK:
        for k in range(dx.size):
            dx[k] = 0.0
    return st


@njit_norc
def control(t: float, x: np.ndarray, m: np.ndarray, p: np.ndarray, ip: np.ndarray,
            w: np.ndarray, info: np.ndarray) -> int:
    """Sampled timing: compute and hold every ``v_j`` at a sample instant."""
    w[ip[I_W_CACHE]] = 0.0
    o = ip[I_W_DX]
    st = _evaluate(t, x, m, p, ip, w, w[o : o + x.size], runtime_flag(False), runtime_flag(False),
                   runtime_flag(False), info)
    if st != OK:
        return st
    for j in range(ip[I_M]):
        m[j * MS + M_VHELD] = w[ip[I_W_V] + j]
    return OK


@njit_norc
def step_end(t: float, x: np.ndarray, m: np.ndarray, p: np.ndarray, ip: np.ndarray,
             w: np.ndarray, use_held: bool, info: np.ndarray) -> int:
    """Commit the hysteresis state ``(u_{k+1}, v_{k+1})``, count guard steps, track margins.

    The evaluation at the accepted point (before the commit, with ``u = u_{k+1}`` by
    construction) is kept as the cache that :func:`rhs` and :func:`signals` reuse.
    """
    c = ip[I_W_CACHE]
    nx = x.size
    w[c] = 0.0
    st = _rhs_core(t, x, m, p, ip, w[c + 3 + nx : c + 3 + 2 * nx], w, use_held, info)
    if st != OK:
        return st
    nsub = ip[I_M]
    _commit(m, ip, w)  # (ode mode: _evaluate refused a too stiff step already)
    for j in range(nsub):
        if w[ip[I_SUB + j * SUB_STRIDE + S_AUX] + AUX_GUARD] > 0.0:
            m[j * MS + M_GUARD] += 1.0
    _track(t, m, ip, w, runtime_flag(False))
    m[nsub * MS] = t
    for k in range(nx):
        w[c + 3 + k] = x[k]
    w[c + 1] = t
    w[c + 2] = 1.0 if use_held else 0.0
    w[c] = 1.0
    return OK


@njit_norc
def signals(t: float, x: np.ndarray, m: np.ndarray, p: np.ndarray, ip: np.ndarray,
            sig: np.ndarray, w: np.ndarray, use_held: bool, info: np.ndarray) -> int:
    """Write the recorded signals (names in :func:`dynsurf.loops.liu2016_pack.signal_names`)."""
    if not _cache_hit(t, x, ip, w, use_held):
        w[ip[I_W_CACHE]] = 0.0
        o = ip[I_W_DX]
        st = _evaluate(t, x, m, p, ip, w, w[o : o + x.size], use_held, runtime_flag(False),
                       runtime_flag(False), info)
        if st != OK:
            return st
    stage_signals(t, x, m, p, ip, sig, w, use_held, info)
    _signals_rest(x, m, p, ip, sig, w)
    return OK


@njit_norc
def stage_signals(t: float, x: np.ndarray, m: np.ndarray, p: np.ndarray, ip: np.ndarray,
                  sig: np.ndarray, w: np.ndarray, use_held: bool, info: np.ndarray) -> int:
    """Write ``y, y_d, ẏ_d, e, v, u`` of each subsystem (the metric signals among them) from
    the evaluation the work array holds (the last ``rhs`` at ``(t, x)``).

    :func:`signals` evaluates (or reuses :func:`step_end`'s evaluation), calls this and
    writes the rest; the kernels call it after the ``rhs`` of a stage, for the metric
    integrands at the stages (no second evaluation, and only these cheap entries).
    """
    wu = ip[I_W_U]
    wv = ip[I_W_V]
    for j in range(ip[I_M]):
        sb = I_SUB + j * SUB_STRIDE
        yr = ip[sb + S_YREF]
        o = ip[sb + S_SIG]
        sig[o + 0] = x[ip[sb + S_XOFF]]  # y
        sig[o + 1] = w[yr]  # y_d
        sig[o + 2] = w[yr + 1]  # ẏ_d
        sig[o + 3] = w[ip[sb + S_PPCW] + PW_E]
        sig[o + 12] = w[wv + j]
        sig[o + 13] = w[wu + j]
    return OK


@njit_norc
def _signals_rest(x: np.ndarray, m: np.ndarray, p: np.ndarray, ip: np.ndarray,
                  sig: np.ndarray, w: np.ndarray) -> None:
    """The signals :func:`stage_signals` leaves (bounds, controller internals, networks)."""
    for j in range(ip[I_M]):
        sb = I_SUB + j * SUB_STRIDE
        n = ip[sb + S_N]
        xo = ip[sb + S_XOFF]
        co = ip[sb + S_COFF]
        ao = ip[sb + S_AUX]
        mo = j * MS
        o = ip[sb + S_SIG]
        pw = ip[sb + S_PPCW]
        pq = ip[sb + S_PPC]
        rho = w[pw + PW_RHO]
        sig[o + 4] = rho
        sig[o + 5] = rho * p[pq + 4]  # lower bound ς M
        sig[o + 6] = rho * p[pq + 5]  # upper bound ς M̄
        sig[o + 7] = w[pw + PW_MARGIN]
        sig[o + 8] = w[pw + PW_MARGIN] / rho
        sig[o + 9] = w[pw + PW_Z1]
        sig[o + 10] = w[pw + PW_R]
        sig[o + 11] = w[pw + PW_H]
        sig[o + 14] = x[co + 3 * n - 1]  # ρ̂
        sig[o + 15] = m[mo + M_GUARD]
        sig[o + 16] = w[ao + AUX_TERM]
        sig[o + 17] = m[mo + M_MIN]
        sig[o + 18] = m[mo + M_MINREL]
        sig[o + 19] = m[mo + M_TMIN]
        sig[o + 20] = m[mo + M_TVIOL]
        o += 21
        for i in range(n):
            b = ao + AUX_STEP + AUX_STRIDE * i
            sig[o] = w[b + A_S]
            sig[o + 1] = w[b + A_SIGMA]
            sig[o + 2] = w[b + A_ETA]
            sig[o + 3] = x[co + n - 1 + i]  # a
            sig[o + 4] = x[co + 2 * n - 1 + i]  # x̂
            sig[o + 5] = w[b + A_NN]  # ω̂ᵀθ
            o += 6
        for i in range(1, n):
            b = ao + AUX_STEP + AUX_STRIDE * i
            sig[o] = x[co + i - 1]  # x^c
            sig[o + 1] = w[b + A_XD]
            sig[o + 2] = w[b + A_XCDOT]
            o += 3
        nno = ip[sb + S_NNOFF]
        w0 = co + 3 * n
        for i in range(n):
            lo = ip[nno + i]
            hi = ip[nno + i + 1]
            if hi > lo:
                acc = 0.0
                for q in range(lo, hi):
                    acc += x[w0 + q] ** 2
                sig[o] = math.sqrt(acc)
                o += 1
        for i in range(n):
            sig[o + i] = x[xo + i]

