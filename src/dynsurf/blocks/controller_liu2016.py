r"""P2's adaptive DSC with prediction errors, one subsystem ``j`` of any order ``n ≥ 2``.

Liu, Wang, Zhang (2016), steps j.1 … j.n_j, eqs. 15–45 (spec §3.5), and the corrected final
step of spec §3.9.  The law is written once, in :func:`liu_law` (plus :func:`liu_law_input`
for the one term that needs the hysteresis output), over plain arrays.  The family
(:mod:`dynsurf.loops.liu2016`) supplies the transformed error ``z_{j,1}``, ``r_j``, ``h_j``
(or ``e_j, 1, ẏ_jd`` with PPC switched off, spec §3.6), the gains ``g_{j,i}`` and
disturbances ``d_{j,i}`` of the plant (known to the controller, spec §3.5 and §3.7 item 15) and
the RBF basis vectors ``θ_{j,i}``.

Arrays (``n`` = order, ``N_i`` = nodes of the step-``i`` network, 0 when it has none):

* controller state ``xc`` (size :func:`xc_size`) =
  ``[x^c_2..x^c_n, a_1..a_n, x̂_1..x̂_n, ρ̂, ω̂_1 (N_1), …, ω̂_n (N_n)]``;
* parameter block ``cp`` (size :func:`cp_size`) =
  ``[k_1..k_n, α_2..α_n, γ_1..γ_n, τ_1..τ_n, β_1..β_n, δ_1..δ_n (weight leakage), μ, c̄,
  ε_η, η_tol]``;
* ``aux`` (size :func:`aux_size`) = ``[v, law term, guard active, η_n, then per step i:
  s_i, σ_i, η_i, ω̂_iᵀθ_i, x^d_i, ẋ^c_i]`` (``x^d_1``, ``ẋ^c_1`` are unused zeros).

Variants (flags of the same law)
--------------------------------
``variant = PRINTED`` (0)
    As printed: eq. 38 ``v = −ρ̂ + σ_n²/(τ_n η_n)`` — ``literal`` (refused with status
    SINGULAR when ``|η_n| <= η_tol``) or regularised ``σ_n² η_n/(τ_n(η_n² + ε_η))`` (spec §3.7
    item 1; the guard counts as active while ``η_n² < ε_η``, i.e. while it shrinks the literal
    term by more than half); eq. 39 compensating signal; eq. 42 model without the input.
``variant = CORRECTED`` (1)
    Spec §3.9 (our correction, not the authors'): the conventional DSC final step
    ``v = −ρ̂ + (−k_n s_n − ω̂_nᵀθ_n + ẋ^c_n − c_{n−1})/(g_n c̄)`` with the cross term
    ``c_1 = r g_1 s_1`` for ``n = 2`` (``s_1 = z_1``) and ``c_{n−1} = g_{n−1} s_{n−1}`` for
    ``n ≥ 3``; ``a_n ≡ 0``; the last model carries the input, ``+ g_n u``.
Without a step-1 network (``N_1 = 0``, the studies' case: ``controller.step1_nn`` false)
``a_1`` is held at ``a_1(0) = 0``: through ``σ_1 = s_1 − a_1`` it enters only the step-1
weight law (eq. 24) and its own eq. 19, so it feeds nothing, and its ``2r²σ_1`` rate grows
with ``r_j`` near a prescribed bound until it alone would set the stability limit of an
explicit step (docs/reproduction.md, P2).

``sign19``
    ``+1``: ``+2r²σ_1`` in ``ȧ_1`` (what eq. 47 needs, spec §3.7 item 2, default); ``−1``: the
    printed ``−2r²σ_1``.
``sign39``
    ``+1``: ``+k_nσ_n`` in ``ȧ_n`` (what eq. 48 needs, spec §3.7 item 3, default); ``−1``: the
    printed ``−k_nσ_n``.
"""

from __future__ import annotations

import numpy as np

from dynsurf.blocks.approximators import linear_output
from dynsurf.core.hot import njit_norc
from dynsurf.core.layout import OK, SINGULAR

PRINTED = 0
CORRECTED = 1

AUX_V = 0
AUX_TERM = 1
AUX_GUARD = 2
AUX_ETA_N = 3
AUX_STEP = 4  # first per-step block
AUX_STRIDE = 6
A_S, A_SIGMA, A_ETA, A_NN, A_XD, A_XCDOT = range(6)


def cp_size(n: int) -> int:
    """Length of the parameter block for order ``n``."""
    return 6 * n + 3


def xc_size(n: int, nodes: list[int] | tuple[int, ...]) -> int:
    """Length of the controller state for order ``n`` and ``nodes[i-1] = N_i``."""
    return 3 * n + sum(nodes)


def aux_size(n: int) -> int:
    """Length of the ``aux`` output for order ``n``."""
    return AUX_STEP + AUX_STRIDE * n


def xc_offsets(n: int) -> dict[str, int]:
    """Offsets of the blocks of ``xc``: ``xc`` (filters), ``a``, ``xhat``, ``rho_hat``, ``W``."""
    return {"xc": 0, "a": n - 1, "xhat": 2 * n - 1, "rho_hat": 3 * n - 1, "W": 3 * n}


def cp_block(k: list[float], alpha: list[float], gamma: list[float], tau: list[float],
             beta: list[float], leakage: list[float], mu: float, c_bar: float, eps_eta: float,
             eta_tol: float) -> list[float]:
    """Assemble ``cp`` in the documented order (lengths ``n, n−1, n, n, n, n``)."""
    n = len(k)
    assert len(alpha) == n - 1 and len(gamma) == len(tau) == len(beta) == len(leakage) == n
    return [*k, *alpha, *gamma, *tau, *beta, *leakage, mu, c_bar, eps_eta, eta_tol]


@njit_norc
def _nn(x: np.ndarray, wo: int, theta: np.ndarray, to: int, ip: np.ndarray, nno: int,
        i: int) -> float:
    """Output ``ω̂_iᵀθ_i`` of the step-``i`` network (0-based ``i``; 0 without a network)."""
    lo = ip[nno + i]
    hi = ip[nno + i + 1]
    if hi == lo:
        return 0.0
    return linear_output(x[wo + lo : wo + hi], theta[to + lo : to + hi])  # eq. 10: ω̂ᵀθ


@njit_norc
def _weight_law(x: np.ndarray, wo: int, theta: np.ndarray, to: int, ip: np.ndarray, nno: int,
                i: int, gain: float, gamma: float, leak: float, dx: np.ndarray,
                dwo: int) -> None:
    """``dω̂_i/dt = γ_i[gain·θ_i − δ_i ω̂_i]`` with ``gain = rσ_1 + τη_1`` or ``σ_i + τη_i``."""
    for q in range(ip[nno + i], ip[nno + i + 1]):
        dx[dwo + q] = gamma * (gain * theta[to + q] - leak * x[wo + q])  # eqs. 24, 34, 44


@njit_norc
def liu_law(n: int, x: np.ndarray, xo: int, co: int, w: np.ndarray, go: int, do: int,
            to: int, ao: int, z1: float, r: float, h: float, ip: np.ndarray, nno: int,
            p: np.ndarray, cpo: int, variant: int, literal: bool, sign19: float, sign39: float,
            init: bool, xhat1_from_z: bool, eta0: float, dx: np.ndarray, dco: int) -> int:
    """Evaluate subsystem ``j``'s control ``v_j`` and controller-state derivatives.

    Every array is read or written at an offset and the work array ``w`` carries the gains,
    disturbances, bases and outputs (in compiled code each array argument or view costs two
    atomic reference-count operations, which dominated the run time).

    Parameters
    ----------
    n : int
        Order ``n_j >= 2``.
    x : ndarray
        Holds the states ``x_{j,1..n} = x[xo : xo + n]`` and the controller state
        ``xc = x[co : co + xc_size]`` (module docstring).  In ``init`` mode the filters are set
        to ``x^c_i(0) = x^d_i(0)`` as the recursion goes (eqs. 17, 27) and the models to
        ``x̂_1(0) = z_1(0)`` (spec §3.7 item 4; ``x_1(0)`` if not ``xhat1_from_z``),
        ``x̂_i(0) = x_i(0)`` and ``x̂_n(0) = x_n(0) − eta0``.
    xo, co : int
        Offsets of the plant states and of the controller state in ``x``.
    w : ndarray
        Work array holding the gains ``g_{j,i} = w[go + i − 1]`` and disturbances
        ``d_{j,i} = w[do + i − 1]`` at ``(t, x)``, the basis vectors ``θ_{j,1..n}``
        concatenated from ``w[to]`` on, and receiving the intermediate signals at
        ``w[ao : ao + aux_size(n)]`` (module docstring).
    go, do, to, ao : int
        Offsets in ``w`` (above).
    z1, r, h : float
        Transformed error ``z_{j,1}`` (eq. 9), ``r_j`` (eq. 12), ``h_j`` (eq. 13); with PPC off
        ``e_j``, 1, ``ẏ_jd`` (spec §3.6).
    ip : ndarray of int64
        ``ip[nno : nno + n + 1]`` are the cumulative node counts: network ``i`` is
        ``w[to + ip[nno + i − 1] : to + ip[nno + i]]``.
    nno : int
        Offset of the node counts in ``ip``.
    p : ndarray
        Parameter block ``cp`` at ``p[cpo : cpo + cp_size(n)]`` (module docstring).
    cpo : int
        Offset of ``cp`` in ``p``.
    variant : int
        :data:`PRINTED` or :data:`CORRECTED`.
    literal : bool
        Printed variant: literal eq. 38 (True) or regularised (False).
    sign19, sign39 : float
        ``±1``, module docstring.
    init : bool
        Initialisation mode (see ``x``).
    xhat1_from_z : bool
        ``x̂_1(0) = z_1(0)`` (True) or ``x_1(0)`` (False).
    eta0 : float
        ``η_n(0)``, the initial last-step prediction error (the paper's ``x̂(0) = x(0)`` is 0).
    dx : ndarray
        Receives ``d xc/dt`` at ``dx[dco : dco + xc_size]`` (the corrected variant's ``g_n u``
        term is added by :func:`liu_law_input` once ``u`` is known).
    dco : int
        Offset of the controller derivative in ``dx``.

    Returns
    -------
    int
        ``OK``, or ``SINGULAR`` when the literal law meets ``|η_n| <= η_tol``
        (``w[ao + AUX_ETA_N]`` holds ``η_n``).
    """
    c = cpo
    o_al = c + n
    o_ga = c + 2 * n - 1
    o_ta = c + 3 * n - 1
    o_be = c + 4 * n - 1
    o_le = c + 5 * n - 1
    mu = p[c + 6 * n - 1]
    c_bar = p[c + 6 * n]
    eps_eta = p[c + 6 * n + 1]
    eta_tol = p[c + 6 * n + 2]
    o_a = co + n - 1  # a_1 in x
    o_xh = co + 2 * n - 1  # x̂_1 in x
    i_rho = co + 3 * n - 1
    wo = co + 3 * n  # first weight in x
    d_a = dco + n - 1
    d_xh = dco + 2 * n - 1
    d_w = dco + 3 * n
    g1 = w[go]
    # ---------------------------------------------------------------- Step j.1 (eqs. 15-24)
    s1 = z1  # spec §3.5 step j.1: s_{j,1} = z_{j,1}
    nn1 = _nn(x, wo, w, to, ip, nno, 0)
    xd = (-p[c] * s1 / r - nn1 + h) / g1  # eq. 16
    b = ao + AUX_STEP
    w[b + A_S] = s1
    w[b + A_NN] = nn1
    w[b + A_XD] = 0.0
    w[b + A_XCDOT] = 0.0
    # ----------------------------------- filters and surfaces of steps 2..n (eqs. 17, 26-27)
    for i in range(1, n):  # 0-based step index i ↔ paper step i+1
        b = ao + AUX_STEP + AUX_STRIDE * i
        if init:
            x[co + i - 1] = xd  # eqs. 17, 27: x^c(0) = x^d(0)
        xcdot = (xd - x[co + i - 1]) / p[o_al + i - 1]  # eqs. 17, 27: α ẋ^c + x^c = x^d
        dx[dco + i - 1] = xcdot
        w[b + A_XD] = xd
        w[b + A_XCDOT] = xcdot
        s_i = x[xo + i] - x[co + i - 1]  # spec §3.5 steps j.i, j.n: s_{j,i} = x_{j,i} − x^c_{j,i}
        w[b + A_S] = s_i
        nn_i = _nn(x, wo, w, to, ip, nno, i)
        w[b + A_NN] = nn_i
        if i < n - 1:
            xd = (-p[c + i] * s_i - nn_i + xcdot) / w[go + i]  # eq. 26
    # ------------------------------------------------ models: initial values (spec §3.7 item 4)
    if init:
        x[o_xh] = z1 if xhat1_from_z else x[xo]  # eq. 22 initial value
        for i in range(1, n):
            x[o_xh + i] = x[xo + i]  # eqs. 32, 42: x̂(0) = x(0)
        x[o_xh + n - 1] = x[xo + n - 1] - eta0
    # ------------------------ compensated and prediction errors (eqs. 20-21, 30-31, 40-41)
    for i in range(n):
        b = ao + AUX_STEP + AUX_STRIDE * i
        w[b + A_SIGMA] = w[b + A_S] - x[o_a + i]  # eqs. 20, 30, 40: σ = s − a
        if i == 0:
            w[b + A_ETA] = z1 - x[o_xh]  # eq. 21: η_{j,1} = z_{j,1} − x̂_{j,1}
        else:
            w[b + A_ETA] = x[xo + i] - x[o_xh + i]  # eqs. 31, 41: η = x − x̂
    sig1 = w[ao + AUX_STEP + A_SIGMA]
    eta1 = w[ao + AUX_STEP + A_ETA]
    bn = ao + AUX_STEP + AUX_STRIDE * (n - 1)
    s_n = w[bn + A_S]
    sig_n = w[bn + A_SIGMA]
    eta_n = w[bn + A_ETA]
    nn_n = w[bn + A_NN]
    xcdot_n = w[bn + A_XCDOT]
    w[ao + AUX_ETA_N] = eta_n
    # ------------------------------------------------------------ compensating signals a_i
    b2 = ao + AUX_STEP + AUX_STRIDE
    if ip[nno + 1] > ip[nno]:
        # eq. 19: ȧ_1 = −k_1 z_1 + r g_1 a_2 ± 2r²σ_1 + r g_1 (x^c_2 − x^d_2)
        dx[d_a] = (-p[c] * z1 + r * g1 * x[o_a + 1] + sign19 * 2.0 * r * r * sig1
                   + r * g1 * (x[co] - w[b2 + A_XD]))
    else:  # no step-1 network: a_1 feeds nothing (σ_1 enters only eq. 24) and stays a_1(0)
        dx[d_a] = 0.0
    for i in range(1, n - 1):
        bi1 = ao + AUX_STEP + AUX_STRIDE * (i + 1)
        gi = w[go + i]
        # eq. 29: ȧ_i = −k_i a_i + g_i a_{i+1} + g_i (x^c_{i+1} − x^d_{i+1})
        dx[d_a + i] = (-p[c + i] * x[o_a + i] + gi * x[o_a + i + 1]
                       + gi * (x[co + i] - w[bi1 + A_XD]))
    if variant == PRINTED:
        dx[d_a + n - 1] = nn_n - xcdot_n + sign39 * p[c + n - 1] * sig_n  # eq. 39
    else:
        dx[d_a + n - 1] = 0.0  # spec §3.9: no compensating signal in the last step
    # ------------------------------------------------------- serial-parallel models x̂_i
    # eq. 22: dx̂_1/dt = r ω̂_1ᵀθ_1 + r g_1 x_2 + β_1 η_1 + r d_1
    dx[d_xh] = r * nn1 + r * g1 * x[xo + 1] + p[o_be] * eta1 + r * w[do]
    for i in range(1, n - 1):
        bi = ao + AUX_STEP + AUX_STRIDE * i
        # eq. 32: dx̂_i/dt = ω̂_iᵀθ_i + g_i x_{i+1} + β_i η_i + d_i
        dx[d_xh + i] = (w[bi + A_NN] + w[go + i] * x[xo + i + 1] + p[o_be + i] * w[bi + A_ETA]
                        + w[do + i])
    # eq. 42: dx̂_n/dt = ω̂_nᵀθ_n + β_n η_n + d_n   (+ g_n u, corrected: liu_law_input)
    dx[d_xh + n - 1] = nn_n + p[o_be + n - 1] * eta_n + w[do + n - 1]
    # -------------------------------------------------------------------- weight laws
    # eq. 24: dω̂_1/dt = γ_1[(r σ_1 + τ_1 η_1) θ_1 − δ_1 ω̂_1]
    _weight_law(x, wo, w, to, ip, nno, 0, r * sig1 + p[o_ta] * eta1, p[o_ga], p[o_le], dx,
                d_w)
    for i in range(1, n):
        bi = ao + AUX_STEP + AUX_STRIDE * i
        # eqs. 34, 44: dω̂_i/dt = γ_i[(σ_i + τ_i η_i) θ_i − δ_i ω̂_i]
        _weight_law(x, wo, w, to, ip, nno, i,
                    w[bi + A_SIGMA] + p[o_ta + i] * w[bi + A_ETA], p[o_ga + i], p[o_le + i],
                    dx, d_w)
    # ------------------------------------------------------------------------ ρ̂ law
    tau_n = p[o_ta + n - 1]
    gn = w[go + n - 1]
    rho_hat = x[i_rho]
    # eq. 45: dρ̂/dt = μ[σ_n g_n c̄ + τ_n η_n g_n c̄ − ρ̂]
    dx[dco + 3 * n - 1] = mu * (sig_n * gn * c_bar + tau_n * eta_n * gn * c_bar - rho_hat)
    # ---------------------------------------------------------------------- control v_j
    w[ao + AUX_GUARD] = 0.0
    if variant == PRINTED:
        if literal:
            if not abs(eta_n) > eta_tol:
                w[ao + AUX_TERM] = np.nan
                w[ao + AUX_V] = np.nan
                return SINGULAR
            term = sig_n * sig_n / (tau_n * eta_n)  # eq. 38, literal
        else:
            term = sig_n * sig_n * eta_n / (tau_n * (eta_n * eta_n + eps_eta))  # spec §3.7 item 1
            if eta_n * eta_n < eps_eta:
                w[ao + AUX_GUARD] = 1.0
    else:
        if n == 2:
            cross = r * g1 * s1  # spec §3.9: r_j g_{j,1} z_{j,1}
        else:
            cross = w[go + n - 2] * w[ao + AUX_STEP + AUX_STRIDE * (n - 2) + A_S]  # g s_{n−1}
        term = (-p[c + n - 1] * s_n - nn_n + xcdot_n - cross) / (gn * c_bar)  # spec §3.9
    w[ao + AUX_TERM] = term
    v = -rho_hat + term  # eq. 38 / spec §3.9
    w[ao + AUX_V] = v
    return OK


@njit_norc
def liu_law_input(n: int, g: np.ndarray, go: int, u: float, variant: int, dx: np.ndarray,
                  dco: int) -> None:
    """Add the input term of the corrected last-step model once ``u_j`` is known.

    Spec §3.9: ``dx̂_n/dt = ω̂_nᵀθ_n + g_n u + β_n η_n + d_n``; the printed eq. 42 has no input
    term, so nothing is added for :data:`PRINTED`.
    """
    if variant == CORRECTED:
        dx[dco + 2 * n - 1 + n - 1] += g[go + n - 1] * u  # spec §3.9: + g_{j,n} u_j
