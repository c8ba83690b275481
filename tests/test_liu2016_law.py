"""P2's control law for one subsystem (spec §3.5, §3.7, §3.9), n = 2 and 3, on made-up values.

Every intermediate signal and derivative returned by :func:`liu_law` is checked against the
spec's defining equation, re-written here in plain Python from spec §3.5 (not from the code).
"""

import math

import numpy as np
import pytest

from dynsurf.blocks.controller_liu2016 import (
    A_ETA,
    A_NN,
    A_S,
    A_SIGMA,
    A_XCDOT,
    A_XD,
    AUX_GUARD,
    AUX_STEP,
    AUX_STRIDE,
    AUX_TERM,
    AUX_V,
    CORRECTED,
    PRINTED,
    aux_size,
    cp_block,
    liu_law,
    liu_law_input,
    xc_offsets,
    xc_size,
)
from dynsurf.core.layout import OK, SINGULAR

RNG = np.random.default_rng(7)


class Case:
    """A subsystem of order n laid out at non-zero offsets in shared arrays."""

    def __init__(self, n: int, nodes: tuple[int, ...], eta_n: float = 0.3) -> None:
        self.n = n
        self.nodes = list(nodes)
        self.k = list(RNG.uniform(2, 6, n))
        self.alpha = list(RNG.uniform(0.01, 0.05, n - 1))
        self.gamma = list(RNG.uniform(0.5, 3, n))
        self.tau = list(RNG.uniform(0.5, 2, n))
        self.beta = list(RNG.uniform(1, 5, n))
        self.leak = list(RNG.uniform(0.1, 1, n))
        self.mu, self.c_bar, self.eps, self.tol = 0.8, 3.1635, 1e-4, 1e-12
        self.cp = cp_block(self.k, self.alpha, self.gamma, self.tau, self.beta, self.leak,
                           self.mu, self.c_bar, self.eps, self.tol)
        self.xs = RNG.uniform(-1, 1, n)
        self.g = RNG.uniform(0.5, 1.5, n)
        self.d = RNG.uniform(-0.3, 0.3, n)
        size = xc_size(n, self.nodes)
        self.xc = RNG.uniform(-0.5, 0.5, size)
        off = xc_offsets(n)
        # make η_n a chosen value: x̂_n = x_n − η_n
        self.xc[off["xhat"] + n - 1] = self.xs[n - 1] - eta_n
        self.theta = RNG.uniform(0, 1, sum(self.nodes))
        self.z1, self.r, self.h = 0.37, 1.8, -0.6
        # shared arrays with offsets, as the family uses them
        self.xo, self.co = 3, 3 + n + 2
        self.x = np.zeros(self.co + size + 4)
        self.x[self.xo : self.xo + n] = self.xs
        self.x[self.co : self.co + size] = self.xc
        self.go, self.do, self.to = 1, 1 + n + 1, 2 * n + 5
        self.ao = self.to + len(self.theta) + 2
        self.w = np.zeros(self.ao + aux_size(n) + 3)
        self.w[self.go : self.go + n] = self.g
        self.w[self.do : self.do + n] = self.d
        self.w[self.to : self.to + len(self.theta)] = self.theta
        self.nno = 2
        self.ip = np.zeros(self.nno + n + 1 + 2, dtype=np.int64)
        self.ip[self.nno : self.nno + n + 1] = np.r_[0, np.cumsum(self.nodes)]
        self.cpo = 4
        self.p = np.r_[np.zeros(self.cpo), self.cp, np.zeros(2)]
        self.dco = 5
        self.dx = np.zeros(self.dco + size + 2)

    def run(self, variant=PRINTED, literal=False, sign19=1.0, sign39=1.0, init=False,
            xhat1_from_z=True, eta0=0.0) -> int:
        return liu_law(self.n, self.x, self.xo, self.co, self.w, self.go, self.do, self.to,
                       self.ao, self.z1, self.r, self.h, self.ip, self.nno, self.p, self.cpo,
                       variant, literal, sign19, sign39, init, xhat1_from_z, eta0, self.dx,
                       self.dco)

    # helpers reading the outputs
    def aux(self, i: int, field: int) -> float:  # i is the 1-based step
        return self.w[self.ao + AUX_STEP + AUX_STRIDE * (i - 1) + field]

    def dxc(self) -> np.ndarray:
        return self.dx[self.dco : self.dco + xc_size(self.n, self.nodes)]

    def W(self, i: int, xc: np.ndarray) -> np.ndarray:
        lo = 3 * self.n + sum(self.nodes[: i - 1])
        return xc[lo : lo + self.nodes[i - 1]]

    def th(self, i: int) -> np.ndarray:
        lo = sum(self.nodes[: i - 1])
        return self.theta[lo : lo + self.nodes[i - 1]]


def expected(c: Case, variant: int, literal: bool, sign19: float, sign39: float) -> dict:
    """Spec §3.5 / §3.9, step by step, from the inputs of the case."""
    n, xc, x, g, d, k, r, z1, h = c.n, c.xc, c.xs, c.g, c.d, c.k, c.r, c.z1, c.h
    xcf = xc[0 : n - 1]  # x^c_2..x^c_n
    a = xc[n - 1 : 2 * n - 1]
    xh = xc[2 * n - 1 : 3 * n - 1]
    rho_hat = xc[3 * n - 1]
    nn = [float(c.W(i, xc) @ c.th(i)) for i in range(1, n + 1)]
    s = [z1] + [x[i - 1] - xcf[i - 2] for i in range(2, n + 1)]  # s_1 = z_1, s_i = x_i − x^c_i
    xd = {2: -k[0] * s[0] / (r * g[0]) - nn[0] / g[0] + h / g[0]}  # eq. 16
    xcdot = {}
    for i in range(2, n + 1):
        xcdot[i] = (xd[i] - xcf[i - 2]) / c.alpha[i - 2]  # α ẋ^c + x^c = x^d
        if i < n:
            xd[i + 1] = (-k[i - 1] * s[i - 1] - nn[i - 1] + xcdot[i]) / g[i - 1]  # eq. 26
    sig = [s[i] - a[i] for i in range(n)]
    eta = [z1 - xh[0]] + [x[i] - xh[i] for i in range(1, n)]
    # eq. 19; without a step-1 network a_1 feeds nothing and is held (controller_liu2016)
    adot = [-k[0] * z1 + r * g[0] * a[1] + sign19 * 2 * r * r * sig[0]
            + r * g[0] * (xcf[0] - xd[2]) if c.nodes[0] > 0 else 0.0]
    for i in range(2, n):
        adot.append(-k[i - 1] * a[i - 1] + g[i - 1] * a[i] + g[i - 1] * (xcf[i - 1] - xd[i + 1]))
    adot.append(nn[n - 1] - xcdot[n] + sign39 * k[n - 1] * sig[n - 1] if variant == PRINTED
                else 0.0)  # eq. 39 / spec §3.9
    xhdot = [r * nn[0] + r * g[0] * x[1] + c.beta[0] * eta[0] + r * d[0]]  # eq. 22
    for i in range(2, n):
        xhdot.append(nn[i - 1] + g[i - 1] * x[i] + c.beta[i - 1] * eta[i - 1] + d[i - 1])
    xhdot.append(nn[n - 1] + c.beta[n - 1] * eta[n - 1] + d[n - 1])  # eq. 42
    wdot = [c.gamma[0] * ((r * sig[0] + c.tau[0] * eta[0]) * c.th(1) - c.leak[0] * c.W(1, xc))]
    for i in range(2, n + 1):
        wdot.append(c.gamma[i - 1] * ((sig[i - 1] + c.tau[i - 1] * eta[i - 1]) * c.th(i)
                                      - c.leak[i - 1] * c.W(i, xc)))
    tn, gn = c.tau[n - 1], g[n - 1]
    rdot = c.mu * (sig[n - 1] * gn * c.c_bar + tn * eta[n - 1] * gn * c.c_bar - rho_hat)
    if variant == PRINTED:
        en = eta[n - 1]
        term = (sig[n - 1] ** 2 / (tn * en) if literal
                else sig[n - 1] ** 2 * en / (tn * (en ** 2 + c.eps)))
    else:
        cross = r * g[0] * s[0] if n == 2 else g[n - 2] * s[n - 2]
        term = (-k[n - 1] * s[n - 1] - nn[n - 1] + xcdot[n] - cross) / (gn * c.c_bar)
    return {"s": s, "xd": xd, "xcdot": xcdot, "sig": sig, "eta": eta, "nn": nn,
            "adot": adot, "xhdot": xhdot, "wdot": wdot, "rdot": rdot, "term": term,
            "v": -rho_hat + term}


@pytest.mark.parametrize("n,nodes",
                         [(2, (3, 4)), (3, (2, 3, 4)), (3, (0, 0, 5)), (4, (2, 0, 3, 2))])
@pytest.mark.parametrize("variant", [PRINTED, CORRECTED])
@pytest.mark.parametrize("literal", [False, True])
@pytest.mark.parametrize("signs", [(1.0, 1.0), (-1.0, -1.0)])
def test_signals_satisfy_their_defining_equations(n, nodes, variant, literal, signs):
    c = Case(n, nodes)
    assert c.run(variant, literal, *signs) == OK
    ex = expected(c, variant, literal, *signs)
    tol = dict(rel=1e-12, abs=1e-12)
    for i in range(1, n + 1):
        assert c.aux(i, A_S) == pytest.approx(ex["s"][i - 1], **tol)
        assert c.aux(i, A_SIGMA) == pytest.approx(ex["sig"][i - 1], **tol)
        assert c.aux(i, A_ETA) == pytest.approx(ex["eta"][i - 1], **tol)
        assert c.aux(i, A_NN) == pytest.approx(ex["nn"][i - 1], **tol)
        if i >= 2:
            assert c.aux(i, A_XD) == pytest.approx(ex["xd"][i], **tol)
            assert c.aux(i, A_XCDOT) == pytest.approx(ex["xcdot"][i], **tol)
    dxc = c.dxc()
    np.testing.assert_allclose(dxc[0 : n - 1], [ex["xcdot"][i] for i in range(2, n + 1)],
                               rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(dxc[n - 1 : 2 * n - 1], ex["adot"], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(dxc[2 * n - 1 : 3 * n - 1], ex["xhdot"], rtol=1e-12, atol=1e-12)
    assert dxc[3 * n - 1] == pytest.approx(ex["rdot"], **tol)
    for i in range(1, n + 1):
        np.testing.assert_allclose(c.W(i, dxc), ex["wdot"][i - 1], rtol=1e-12, atol=1e-12)
    assert c.w[c.ao + AUX_TERM] == pytest.approx(ex["term"], **tol)
    assert c.w[c.ao + AUX_V] == pytest.approx(ex["v"], **tol)


def test_shared_arrays_outside_the_subsystem_are_untouched():
    c = Case(3, (2, 3, 4))
    x0, w0, dx0 = c.x.copy(), c.w.copy(), c.dx.copy()
    c.run()
    size = xc_size(3, c.nodes)
    np.testing.assert_array_equal(c.x, x0)  # not init: the state is read only
    np.testing.assert_array_equal(c.dx[: c.dco], dx0[: c.dco])
    np.testing.assert_array_equal(c.dx[c.dco + size :], dx0[c.dco + size :])
    np.testing.assert_array_equal(c.w[: c.ao], w0[: c.ao])  # g, d, θ are inputs


def test_sign_options_change_only_their_own_term():
    c = Case(2, (3, 3))
    c.run(sign19=1.0, sign39=1.0)
    base = c.dxc().copy()
    c.run(sign19=-1.0, sign39=1.0)
    d19 = c.dxc() - base
    sig1 = c.aux(1, A_SIGMA)
    # only ȧ_1 changes, by −2·(2r²σ_1)
    assert d19[1] == pytest.approx(-4 * c.r ** 2 * sig1, rel=1e-12)
    assert np.count_nonzero(np.abs(d19) > 1e-14) == 1
    c.run(sign19=1.0, sign39=-1.0)
    d39 = c.dxc() - base
    assert d39[2] == pytest.approx(-2 * c.k[1] * c.aux(2, A_SIGMA), rel=1e-12)  # ȧ_2 only
    assert np.count_nonzero(np.abs(d39) > 1e-14) == 1


def test_literal_law_is_refused_at_zero_prediction_error():
    c = Case(2, (3, 3), eta_n=0.0)
    assert c.run(PRINTED, literal=True) == SINGULAR
    assert math.isnan(c.w[c.ao + AUX_V])
    # the regularised law is defined there: σ²·0/(τ(0 + ε)) = 0, and the guard is active
    assert c.run(PRINTED, literal=False) == OK
    assert c.w[c.ao + AUX_TERM] == 0.0
    assert c.w[c.ao + AUX_GUARD] == 1.0


@pytest.mark.parametrize("eta,active", [(0.005, 1.0), (0.02, 0.0)])
def test_guard_is_active_while_eta_squared_below_eps(eta, active):
    c = Case(2, (3, 3), eta_n=eta)  # ε_η = 1e-4 ⇔ |η| < 0.01
    c.run(PRINTED, literal=False)
    assert c.w[c.ao + AUX_GUARD] == active
    c.run(CORRECTED)
    assert c.w[c.ao + AUX_GUARD] == 0.0


def test_init_sets_filters_and_models():
    c = Case(3, (2, 3, 4))
    c.run(init=True, eta0=0.25)
    n, co = 3, c.co
    xc = c.x[co : co + xc_size(n, c.nodes)]
    # x^c_i(0) = x^d_i(0): the filters start at rest
    assert xc[0] == pytest.approx(c.aux(2, A_XD), rel=1e-12)
    assert xc[1] == pytest.approx(c.aux(3, A_XD), rel=1e-12)
    assert c.aux(2, A_XCDOT) == 0.0 and c.aux(3, A_XCDOT) == 0.0
    off = xc_offsets(n)
    assert xc[off["xhat"]] == c.z1  # x̂_1(0) = z_1(0): η_1(0) = 0 (spec §3.7 item 4)
    assert xc[off["xhat"] + 1] == c.xs[1]
    assert xc[off["xhat"] + 2] == pytest.approx(c.xs[2] - 0.25)
    assert c.aux(1, A_ETA) == 0.0 and c.aux(2, A_ETA) == 0.0
    assert c.aux(3, A_ETA) == pytest.approx(0.25)
    c2 = Case(2, (3, 3))
    c2.run(init=True, xhat1_from_z=False)
    assert c2.x[c2.co + xc_offsets(2)["xhat"]] == c2.xs[0]  # the paper's printed x̂_1(0)


def test_corrected_model_gets_the_input_term():
    c = Case(2, (3, 3))
    c.run(CORRECTED)
    before = c.dxc().copy()
    liu_law_input(2, c.w, c.go, 1.7, CORRECTED, c.dx, c.dco)
    diff = c.dxc() - before
    assert diff[4] == pytest.approx(c.g[1] * 1.7)  # dx̂_2 (xc[2n−1+n−1]) += g_2 u, spec §3.9
    assert np.count_nonzero(diff) == 1
    before = c.dxc().copy()
    liu_law_input(2, c.w, c.go, 1.7, PRINTED, c.dx, c.dco)  # eq. 42: no input term
    np.testing.assert_array_equal(c.dxc(), before)
