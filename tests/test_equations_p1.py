"""P1's closed loop (``loops/chen2016``) against the spec's defining equations (§1.4, §1.6).

The compiled family derivative ``rhs`` is evaluated at random closed-loop states of the shipped
scenarios ``chen2016/smd-case1`` and ``chen2016/fj-step`` (schemes S1, S2, S3, robust term on
and off) and compared, entry by entry, with eqs. 21–46 written again here in plain numpy: the
integral surface, the virtual controls, the filter derivatives, the control law (eq. 45) with
the sigmoid network (eq. 20) and the robust term, the adaptive laws (eq. 46), the saturation and
the plant derivative.  Nothing from ``dynsurf.blocks`` is called for the expected values.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import dynsurf as ds
from dynsurf.core.layout import IP_NW, OK
from dynsurf.engine import dispatch
from dynsurf.engine.simulate import pack

RTOL = 1e-12
RNG = np.random.default_rng(20160)


def close(got, want, what: str) -> None:
    np.testing.assert_allclose(got, want, rtol=RTOL, atol=RTOL * (1.0 + np.max(np.abs(want))),
                               err_msg=what)


def reference(case: str, t: float) -> tuple[float, float, float]:
    """``(y_d, ẏ_d, ÿ_d)`` of the scenario's reference (its TOML file)."""
    if case == "smd-case1":  # y_d = −0.2 cos(3πt) + 0.2
        w = 3.0 * math.pi
        return (0.2 - 0.2 * math.cos(w * t), 0.2 * w * math.sin(w * t),
                0.2 * w * w * math.cos(w * t))
    return (1.0, 0.0, 0.0)  # fj-step: y_d = 1 rad for t >= 0


def canonical(case: str, xp: np.ndarray, prm: dict) -> np.ndarray:
    """Canonical coordinates z (P1 eqs. 7–12; the scenario's ``z``, default z = x)."""
    if case == "smd-case1":
        return xp.copy()
    q, qd, th, thd = xp
    a, kk = prm["MgL"] / prm["I"], prm["K"] / prm["I"]
    return np.array([q, qd, -a * math.sin(q) - kk * (q - th),
                     -a * qd * math.cos(q) - kk * (qd - thd)])


def plant_rate(case: str, t: float, xp: np.ndarray, v: float, prm: dict) -> np.ndarray:
    if case == "smd-case1":  # m x'' + c x' + k x = v + m E_amp sin(E_omega t)
        x1, x2 = xp
        return np.array([x2, (-prm["k"] * x1 - prm["c"] * x2 + v) / prm["m"]
                         + prm["E_amp"] * math.sin(prm["E_omega"] * t)])
    q, qd, th, thd = xp  # P1 eqs. 67-69
    return np.array([qd, -(prm["MgL"] / prm["I"]) * math.sin(q) - (prm["K"] / prm["I"]) * (q - th),
                     thd, v / prm["J"] + (prm["K"] / prm["J"]) * (q - th)])


def expected(sc, case: str, t: float, x: np.ndarray) -> dict:
    """Spec §1.4 step by step at ``(t, x)``; S2 and S3 as spec §1.6."""
    c = sc.controller
    n = sc.plant.order
    prm = {k: float(v) for k, v in sc.plant.params.items()}
    nxp = len(sc.plant.x0)
    q = len(sc.nn_inputs())
    use_nn = c.scheme != "S2"
    lam = 0.0 if c.scheme == "S3" else float(c.lambda_)
    k = np.asarray(c.k, float)
    tau = np.asarray(c.tau, float)
    r1, r2, r3, r4 = (float(v) for v in c.r)
    xp = x[:nxp]
    ie = x[nxp]
    beta = x[nxp + 1 : nxp + n]  # β_2..β_n
    W = x[nxp + n : nxp + n + q]
    epsN = x[nxp + n + q]
    z = canonical(case, xp, prm)
    yd, ydd, _ = reference(case, t)
    e = z[0] - yd  # eq. 21
    s = [e + lam * ie]  # eq. 22: s_1 = e_1 + λ∫e_1
    zbar = [-k[0] * s[0] + ydd - lam * e]  # z̄_2 = −k_1 s_1 + ẏ_d − λ e_1
    bdot = []
    for i in range(2, n + 1):  # β_i, s_i, then z̄_{i+1} (i < n)
        bdot.append((zbar[i - 2] - beta[i - 2]) / tau[i - 2])  # τ_i β̇_i + β_i = z̄_i
        s.append(z[i - 1] - beta[i - 2])  # s_i = z_i − β_i
        if i < n:
            zbar.append(-k[i - 1] * s[i - 1] - s[i - 2] + bdot[i - 2])  # z̄_{i+1}
    sn, snm1 = s[n - 1], s[n - 2]
    X = np.array([z[int(name[1:]) - 1] for name in sc.nn_inputs()])  # nn_inputs "z1".."zn"
    phi = r1 / (r2 + np.exp(-X / r3)) + r4 if use_nn else np.zeros(q)  # eq. 20
    nn = float(W @ phi) if use_nn else 0.0
    th = math.tanh(sn / float(c.delta))
    rob = epsN * th if c.robust_term else 0.0
    u = -k[n - 1] * sn - snm1 - nn - rob  # eq. 45
    dW = (float(c.Gamma) * (phi * sn - float(c.sigma) * W) if use_nn
          else np.zeros(q))  # eq. 46
    deps = float(c.varpi) * sn * th if c.robust_term else 0.0  # eq. 46
    vmax = float(sc.actuator_list()[0].block_params(0)["v_max"])
    v = min(max(u, -vmax), vmax)  # saturation (spec §1.1)
    dx = np.concatenate([plant_rate(case, t, xp, v, prm), [e], bdot, dW, [deps]])
    return {"z": z, "yref": (yd, ydd), "e": e, "s": np.array(s), "zbar": np.array(zbar),
            "bdot": np.array(bdot), "phi": phi, "nn": nn, "rob": rob, "u": u, "v": v,
            "dx": dx}


CASES = [("smd-case1", "S1", True), ("smd-case1", "S2", True), ("smd-case1", "S3", True),
         ("smd-case1", "S2", False), ("smd-case1", "S1", False),
         ("fj-step", "S1", True), ("fj-step", "S2", True), ("fj-step", "S3", True)]


def _scenario(case: str, scheme: str, robust: bool):
    sc = ds.scenario(f"chen2016/{case}")
    return sc.with_(**{"controller.scheme": scheme, "controller.robust_term": robust})


def _random_state(sc, pk, scale_u: float) -> np.ndarray:
    n = sc.plant.order
    nxp = len(sc.plant.x0)
    x = pk.x0.copy()
    x[:nxp] = RNG.uniform(-1.0, 1.0, nxp) * (0.3 if n == 4 else 0.5)
    x[nxp] = RNG.uniform(-0.2, 0.2)  # ∫e
    x[nxp + 1 : nxp + n] = RNG.uniform(-1.0, 1.0, n - 1) * scale_u  # β
    q = x.size - nxp - n - 1
    x[nxp + n : nxp + n + q] = RNG.uniform(-2.0, 2.0, q)  # Ŵ (S2: ignored)
    x[-1] = RNG.uniform(0.0, 3.0)  # ε̂_N
    return x


@pytest.mark.parametrize("case,scheme,robust", CASES)
def test_rhs_satisfies_p1_equations(case, scheme, robust):
    sc = _scenario(case, scheme, robust)
    pk = pack(sc)
    n = sc.plant.order
    q = len(sc.nn_inputs())
    assert pk.extra["lambda_used"] == (0.0 if scheme == "S3" else float(sc.controller.lambda_))
    m = pk.m0.copy()
    w = np.zeros(int(pk.ip[IP_NW]))
    info = np.zeros(4)
    assert dispatch.fam_init(0.0, pk.x0.copy(), m, pk.p, pk.ip, w, info) == OK
    saturated = 0
    for trial in range(12):
        t = float(RNG.uniform(0.0, 5.0))
        x = _random_state(sc, pk, scale_u=1.0 if trial % 3 else 200.0)
        dx = np.zeros(x.size)
        assert dispatch.fam_rhs(t, x, m, pk.p, pk.ip, dx, w, False, info) == OK
        ex = expected(sc, case, t, x)
        close(w[0:n], ex["z"], "z")
        close(w[n : n + 2], ex["yref"], "y_d, yd_dot")
        aux = w[n + 3 : 4 * n + 4]  # [e, s_1..s_n, z̄_2..z̄_n, β̇_2..β̇_n, NN, robust]
        close(aux[0], ex["e"], "e")
        close(aux[1 : n + 1], ex["s"], "s_i")
        close(aux[n + 1 : 2 * n], ex["zbar"], "z̄_i")
        close(aux[2 * n : 3 * n - 1], ex["bdot"], "β̇_i")
        close(aux[3 * n - 1], ex["nn"], "Ŵᵀφ")
        close(aux[3 * n], ex["rob"], "ε̂_N tanh(s_n/δ)")
        close(w[4 * n + 4 : 4 * n + 4 + q], ex["phi"], "φ(X)")
        close(w[4 * n + 4 + q], ex["u"], "u (eq. 45)")
        close(w[4 * n + 5 + q], ex["v"], "v = sat(u)")
        close(dx, ex["dx"], "closed-loop derivative")
        saturated += abs(ex["u"]) > abs(ex["v"])
    assert 0 < saturated < 12  # both sides of the saturation were exercised


def test_s2_and_s3_are_the_documented_special_cases():
    """S2: Ŵ ≡ 0 (weights neither used nor adapted); S3: λ = 0 (s_1 = e, z̄_2 = −k_1 e + ẏ_d)."""
    t = 0.37
    for scheme in ("S2", "S3"):
        sc = _scenario("smd-case1", scheme, True)
        pk = pack(sc)
        m, info = pk.m0.copy(), np.zeros(4)
        w = np.zeros(int(pk.ip[IP_NW]))
        dispatch.fam_init(0.0, pk.x0.copy(), m, pk.p, pk.ip, w, info)
        x = _random_state(sc, pk, 1.0)
        dx = np.zeros(x.size)
        dispatch.fam_rhs(t, x, m, pk.p, pk.ip, dx, w, False, info)
        aux = w[2 + 3 : 4 * 2 + 4]
        nxp = 2
        if scheme == "S2":
            assert aux[3 * 2 - 1] == 0.0
            assert np.all(dx[nxp + 2 : nxp + 4] == 0.0)
        else:
            e = aux[0]
            yd_dot = reference("smd-case1", t)[1]
            assert aux[1] == e  # s_1 = e
            close(aux[3], -sc.controller.k[0] * e + yd_dot, "S3 z̄_2")
