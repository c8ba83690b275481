"""P1's adaptive neural dynamic surface integral sliding-mode controller, any order ``n ≥ 2``.

Chen, Shi, Nan, Ren (2016), steps 1…n (eqs. 21–46; spec §1.4).  The law is written once, in
:func:`isdsc_law`, over plain arrays:

* controller state ``xc = [∫e, β_2 … β_n, Ŵ_1 … Ŵ_q, ε̂_N]`` (size ``n + q + 1``);
* parameter block ``cp = [λ, δ, σ, Γ, ϖ_εN, r1, r2, r3, r4, k_1 … k_n, τ_2 … τ_n]``;
* the network input ``X`` is a list of integer signal codes (:data:`SIGNAL_CODES`), because
  the paper is inconsistent about it (spec §1.9 item 1).

The variants of spec §1.6 are flags of the same law: S2 sets ``use_nn = False`` (``Ŵ ≡ 0``,
no weight adaptation) and keeps the robust term unless ``robust = False``; S3 is the same
chain with ``λ = 0`` (no integral term), which the packer sets.
"""

from __future__ import annotations

import math

import numpy as np

from dynsurf.blocks.approximators import linear_output, sigmoid_basis
from dynsurf.core.hot import njit_norc

# parameter block offsets
CP_LAMBDA = 0
CP_DELTA = 1
CP_SIGMA = 2
CP_GAMMA = 3
CP_VARPI = 4
CP_R = 5
CP_K = 9

#: NN input signal names → integer codes understood by :func:`isdsc_law`.
#: ``z1``…``z9`` are the canonical coordinates, ``s1``…``s9`` the surfaces.
SIGNAL_CODES: dict[str, int] = {
    **{f"z{i}": i - 1 for i in range(1, 10)},
    "e": 100,
    "y_d": 101,
    "yd_dot": 102,
    "yd_ddot": 103,
    **{f"s{i}": 200 + i - 1 for i in range(1, 10)},
    "beta_dot_n": 300,
    "int_e": 301,
}


def cp_size(n: int) -> int:
    """Length of the parameter block for order ``n``."""
    return CP_K + n + (n - 1)


def xc_size(n: int, q: int) -> int:
    """Length of the controller state for order ``n`` and ``q`` network weights."""
    return n + q + 1


def aux_size(n: int) -> int:
    """Length of the ``aux`` output: ``[e, s_1..s_n, z̄_2..z̄_n, β̇_2..β̇_n, NN, robust]``."""
    return 3 * n + 1


# Hot path of the closed loops: inlined by LLVM (forceinline) and compiled without reference
# counting (_nrt=False; numba then refuses allocations and returned views), see
# docs/performance.md.
@njit_norc
def _nn_input(code: int, n: int, z: np.ndarray, yref: np.ndarray, e: float, ie: float,
              aux: np.ndarray) -> float:
    if code < 100:
        return z[code]
    if code == 100:
        return e
    if code <= 103:
        return yref[code - 101]
    if code < 300:
        return aux[1 + code - 200]
    if code == 300:
        return aux[1 + n + (n - 1) + (n - 2)]
    return ie


@njit_norc
def isdsc_law(n: int, z: np.ndarray, yref: np.ndarray, xc: np.ndarray, cp: np.ndarray,
              codes: np.ndarray, use_nn: bool, robust: bool, init: bool,
              dxc: np.ndarray, aux: np.ndarray, phi: np.ndarray) -> float:
    """Evaluate P1's control law and the controller-state derivatives.

    Parameters
    ----------
    n : int
        System order, ``n ≥ 2``.
    z : ndarray
        Canonical coordinates ``z_1..z_n`` of the plant.
    yref : ndarray
        ``(y_d, ẏ_d, ÿ_d)`` at the current time.
    xc : ndarray
        Controller state (module docstring).  In ``init`` mode the filter states ``β_i`` are
        overwritten with ``z̄_i`` as the recursion goes, which is P1's ``β_i(0) = z̄_i(0)``.
    cp : ndarray
        Parameter block (module docstring).
    codes : ndarray of int64
        Network input signal codes; ``len(codes) = q``.
    use_nn : bool
        ``False`` for S2: the network term and its adaptation are off.
    robust : bool
        Whether the robust term ``ε̂_N tanh(s_n/δ)`` and its law are active.
    init : bool
        Initialisation mode (see ``xc``).
    dxc : ndarray
        Receives ``d xc / dt``.
    aux : ndarray
        Receives ``[e, s_1..s_n, z̄_2..z̄_n, β̇_2..β̇_n, Ŵᵀφ, ε̂_N tanh(s_n/δ)]``.
    phi : ndarray
        Work array of size ``q`` that receives ``φ(X)``.

    Returns
    -------
    float
        The practical control ``u`` (P1 eq. 45).
    """
    lam = cp[CP_LAMBDA]
    delta = cp[CP_DELTA]
    q = codes.size
    o_zbar = 1 + n
    o_bdot = 1 + n + (n - 1)
    # Step 1 (eqs. 21-26)
    ie = xc[0]
    e = z[0] - yref[0]  # eq. 21
    s_prev = e + lam * ie  # eq. 22: s_1 = e_1 + λ∫e_1
    aux[0] = e
    aux[1] = s_prev
    zbar = -cp[CP_K] * s_prev + yref[1] - lam * e  # eq. 24: z̄_2 = −k_1 s_1 + ẏ_d − λ e_1
    s_prev2 = 0.0
    # Steps 2..n-1 compute z̄_{i+1}; step i's filter is β_i with τ_i (eqs. 25-40)
    for i in range(2, n + 1):
        bi = 1 + (i - 2)  # index of β_i in xc
        tau = cp[CP_K + n + (i - 2)]
        if init:
            xc[bi] = zbar  # β_i(0) = z̄_i(0)
        bdot = (zbar - xc[bi]) / tau  # eqs. 25, 39: τ_i β̇_i + β_i = z̄_i
        aux[o_zbar + (i - 2)] = zbar
        aux[o_bdot + (i - 2)] = bdot
        dxc[bi] = bdot
        s_i = z[i - 1] - xc[bi]  # eqs. 27, 34: s_i = z_i − β_i
        aux[1 + (i - 1)] = s_i
        s_prev2 = s_prev
        s_prev = s_i
        if i < n:
            zbar = -cp[CP_K + i - 1] * s_i - s_prev2 + bdot  # eqs. 30, 36
    s_n = s_prev
    s_nm1 = s_prev2
    # Step n (eqs. 41-46)
    tnh = math.tanh(s_n / delta)
    w0 = n
    nn = 0.0
    if use_nn:
        for k in range(q):
            xk = _nn_input(codes[k], n, z, yref, e, ie, aux)
            phi[k] = sigmoid_basis(xk, cp[CP_R], cp[CP_R + 1], cp[CP_R + 2], cp[CP_R + 3])
        nn = linear_output(xc[w0 : w0 + q], phi)
        gam = cp[CP_GAMMA]
        sig = cp[CP_SIGMA]
        for k in range(q):
            dxc[w0 + k] = gam * (phi[k] * s_n - sig * xc[w0 + k])  # eq. 46, Ŵ law
    else:
        for k in range(q):
            phi[k] = 0.0
            dxc[w0 + k] = 0.0
    eps_i = w0 + q
    rob = 0.0
    if robust:
        rob = xc[eps_i] * tnh
        dxc[eps_i] = cp[CP_VARPI] * s_n * tnh  # eq. 46, ε̂_N law
    else:
        dxc[eps_i] = 0.0
    dxc[0] = e  # d/dt ∫e
    aux[3 * n - 1] = nn
    aux[3 * n] = rob
    return -cp[CP_K + n - 1] * s_n - s_nm1 - nn - rob  # eq. 45
