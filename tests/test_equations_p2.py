"""P2's closed loop (``loops/liu2016``) against the spec's defining equations (§3.2–3.5, §3.9).

The compiled family derivative ``rhs`` of ``liu2016/mimo3`` (variants ``printed`` and
``corrected``, PPC on and off) is evaluated at random closed-loop states, with the hysteresis
memory of each channel set so that the chain's output u_j differs from the controller output
v_j, and compared entry by entry with the equations written again here in plain numpy: the PPC
transform (eqs. 4, 9, 12, 13), the RBF inputs and bases (eq. 10; u_J is the hysteresis output),
the virtual control and filter (eqs. 16–17), the compensating signals (eq. 19 with the proof's
sign where a step-1 network exists — ``step1`` — and a_{j,1} held at 0 without one; eq. 39 with
the proof's sign, or the corrected a_{j,n} ≡ 0), the serial–parallel models (eqs. 22, 42, or
the corrected model with g u), the weight laws (eqs. 24, 44), the ρ̂ law
(eq. 45), the control (eq. 38 regularised, or the corrected law of §3.9), the closed-form
hysteresis (§3.9) and the plant (eq. 60).  Nothing from ``dynsurf.blocks`` is called for the
expected values; only the layout constants of the family are imported, to read its outputs.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import dynsurf as ds
from dynsurf.blocks.controller_liu2016 import A_NN, AUX_STEP, AUX_STRIDE, AUX_V
from dynsurf.core.layout import IP_NW, OK
from dynsurf.engine import dispatch
from dynsurf.engine.simulate import pack
from dynsurf.loops import liu2016 as L

RTOL = 1e-12
RNG = np.random.default_rng(2016)


def close(got, want, what: str, scale: float = 0.0) -> None:
    """Equal to 1e-12 relative; ``scale``: size of the terms that cancel in ``want``."""
    want = np.asarray(want, dtype=float)
    big = max(float(np.max(np.abs(want), initial=0.0)), scale)
    np.testing.assert_allclose(got, want, rtol=RTOL, atol=RTOL * (1.0 + big), err_msg=what)


def reference(j: int, t: float) -> tuple[float, float]:
    """``(y_jd, ẏ_jd)`` of mimo3's references (0-based ``j``)."""
    if j == 0:  # 0.5 sin(2πt)
        return 0.5 * math.sin(2 * math.pi * t), math.pi * math.cos(2 * math.pi * t)
    if j == 1:  # 0.8 sin(πt)
        return 0.8 * math.sin(math.pi * t), 0.8 * math.pi * math.cos(math.pi * t)
    return (math.sin(math.pi * t) + math.cos(math.pi * t),  # sin(πt) + cos(πt)
            math.pi * (math.cos(math.pi * t) - math.sin(math.pi * t)))


def backlash(uk: float, vk: float, v: float, c: float, xi: float, B: float) -> float:
    """Closed-form hysteresis over a monotone step (spec §3.9)."""
    dv = v - vk
    if dv == 0.0:
        return uk
    ws = math.copysign(1.0, dv) * (B - c) / xi
    return c * v + ws + (uk - c * vk - ws) * math.exp(-xi * abs(dv))


def f2(j: int, x: np.ndarray, a: dict) -> float:
    """f_{j,2} of eq. 60 (the scenario's ``strict_feedback.f``)."""
    s1, s2, s3 = math.sin(x[0]), math.sin(x[2]), math.sin(x[4])
    c1, c2, c3 = s1 * math.cos(x[0]), s2 * math.cos(x[2]), s3 * math.cos(x[4])
    if j == 0:
        return a["a0"] * s1 - a["a1"] * c1 + a["a2"] * c2
    if j == 1:
        return a["a3"] * s2 - a["a4"] * c2 + a["a5"] * c1 + a["a6"] * c3
    return a["a7"] * s3 - a["a8"] * c3 + a["a9"] * c2


class Loop:
    def __init__(self, variant: str, ppc: bool, step1: bool = False) -> None:
        self.sc = ds.scenario("liu2016/mimo3").with_(**{"controller.variant": variant,
                                                        "controller.ppc": ppc,
                                                        "controller.step1_nn": step1})
        self.variant, self.ppc, self.step1 = variant, ppc, step1
        self.pk = pack(self.sc)
        self.names = list(self.pk.state_names)
        self.prm = {k: float(v) for k, v in self.sc.plant.params.items()}
        act = self.sc.actuator
        self.hc, self.hxi, self.hB = float(act.c), float(act.xi), float(act.B)
        x0 = self.sc.plant.x0
        self.bounds = []  # (M_j, M̄_j) from the sign of e_j(0) (spec §3.3)
        for j, sub in enumerate(self.sc.controller.subsystems):
            e0 = x0[2 * j] - reference(j, 0.0)[0]
            dl = float(sub.ppc.delta)
            self.bounds.append((-dl, 1.0) if e0 >= 0 else (-1.0, dl))

    def ix(self, name: str) -> int:
        return self.names.index(name)

    def random_point(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        x = self.pk.x0.copy()
        m = self.pk.m0.copy()
        for j, sub in enumerate(self.sc.controller.subsystems):
            J = j + 1
            p = sub.ppc
            rho = (p.rho0 - p.rho_inf) * math.exp(-p.l * t) + p.rho_inf
            lo, hi = self.bounds[j]
            frac = RNG.uniform(lo + 0.15 * (hi - lo), hi - 0.15 * (hi - lo))
            x[2 * j] = reference(j, t)[0] + rho * frac
            x[2 * j + 1] = RNG.uniform(-2, 2)
            x[self.ix(f"xc{J}_2")] = RNG.uniform(-2, 2)
            x[self.ix(f"a{J}_1")] = RNG.uniform(-0.3, 0.3)
            x[self.ix(f"a{J}_2")] = 0.0 if self.variant == "corrected" else RNG.uniform(-.3, .3)
            x[self.ix(f"xhat{J}_1")] = RNG.uniform(-1, 1)  # η_{j,1} = z_{j,1} − x̂_{j,1}
            x[self.ix(f"xhat{J}_2")] = x[2 * j + 1] - RNG.uniform(-0.3, 0.3)
            x[self.ix(f"rho_hat{J}")] = RNG.uniform(0, 1)
            for net in sub.networks:
                if net.step == 2 or self.step1:
                    for k in range(net.n_nodes):
                        x[self.ix(f"W{J}_{net.step}_{k + 1}")] = RNG.uniform(-0.5, 0.5)
            # hysteresis memory (u_k, v_k) of the channel, far from u = v
            mo = int(self.pk.ip[L.I_SUB + j * L.SUB_STRIDE + L.S_CHMEM])
            m[mo] = RNG.uniform(-3, 3)
            m[mo + 1] = RNG.uniform(-1, 1)
        m[3 * L.MS] = t - 1e-4  # t_k (not used by the closed form)
        # v_j = −ρ̂_j + T_j, T_j independent of ρ̂_j: choose ρ̂_j so that v_j is moderate, which
        # keeps u_j (an input of the later networks) near the RBF centres
        for j in range(3):
            ir = self.ix(f"rho_hat{j + 1}")
            x[ir] = 0.0
            x[ir] = self.expected(t, x, m)["v"][j] - RNG.uniform(-1.5, 1.5)
            mo = int(self.pk.ip[L.I_SUB + j * L.SUB_STRIDE + L.S_CHMEM])
            for _ in range(100):  # redraw the memory until u_j is clearly not v_j
                ex = self.expected(t, x, m)
                if abs(ex["u"][j] - ex["v"][j]) > 0.2:
                    break
                m[mo] = RNG.uniform(-3, 3)
                m[mo + 1] = ex["v"][j] + RNG.uniform(-0.3, 0.3)  # near v: u_k matters
        return x, m

    def expected(self, t: float, x: np.ndarray, m: np.ndarray, use_v: bool = False) -> dict:
        """Spec §3.3–3.5 / §3.9 per subsystem; ``use_v`` feeds v_J (wrongly) to the networks."""
        c = self.sc.controller
        out = {"dx": np.zeros(x.size), "u": [], "v": [], "z1": [], "r": [], "h": [],
               "nn": []}
        u_in: dict[int, float] = {}
        for j, sub in enumerate(c.subsystems):
            J = j + 1
            p = sub.ppc
            yd, ydd = reference(j, t)
            ex = math.exp(-p.l * t)
            rho = (p.rho0 - p.rho_inf) * ex + p.rho_inf  # eq. 4
            rho_dot = -p.l * (p.rho0 - p.rho_inf) * ex
            M, Mb = self.bounds[j]
            e = x[2 * j] - yd
            if self.ppc:
                z1 = math.log((e / rho - M) / (Mb - e / rho))  # eq. 9 inverse
                r = rho * (Mb - M) / ((e - rho * M) * (Mb * rho - e))  # eq. 12
                h = ydd + rho_dot * e / rho  # eq. 13
            else:  # spec §3.6 baseline
                z1, r, h = e, 1.0, ydd
            k1, k2 = sub.k
            alpha = sub.alpha[0]
            b1, b2 = sub.beta
            gam, tau, leak, mu, cb = sub.gamma, sub.tau, sub.leakage, sub.mu, sub.c_bar
            g1, g2 = 1.0, self.prm[f"g{J}"]  # g_{j,1} = 1, g_{j,2} = g_j
            d1, d2 = 0.0, self.prm[f"b{J}"] * math.sin(x[2 * j])
            xj2 = x[2 * j + 1]
            xc2 = x[self.ix(f"xc{J}_2")]
            a1, a2 = x[self.ix(f"a{J}_1")], x[self.ix(f"a{J}_2")]
            xh1, xh2 = x[self.ix(f"xhat{J}_1")], x[self.ix(f"xhat{J}_2")]
            rh = x[self.ix(f"rho_hat{J}")]
            net = next(nt for nt in sub.networks if nt.step == 2)
            wi, W, th = self.network(J, net, x, u_in)
            nn2 = float(W @ th)
            if self.step1:  # eqs. 16, 22, 24 with the step-1 network
                wi1, W1, th1 = self.network(J, next(nt for nt in sub.networks if nt.step == 1),
                                            x, u_in)
                nn1 = float(W1 @ th1)
            else:
                nn1 = 0.0  # step1_nn = false: no step-1 network
            s1 = z1
            xd2 = -k1 * s1 / (r * g1) - nn1 / g1 + h / g1  # eq. 16
            xcd = (xd2 - xc2) / alpha  # eq. 17
            s2 = xj2 - xc2
            sg1, sg2 = s1 - a1, s2 - a2  # eqs. 20, 40
            et1, et2 = z1 - xh1, xj2 - xh2  # eqs. 21, 41
            if self.step1:
                a1d = -k1 * z1 + r * g1 * a2 + 2 * r * r * sg1 + r * g1 * (xc2 - xd2)  # eq. 19
                wd1 = gam * ((r * sg1 + tau * et1) * th1 - leak * W1)  # eq. 24
            else:  # no step-1 network: a_{j,1} feeds nothing and is held at a_{j,1}(0) = 0
                a1d = 0.0
            xh1d = r * nn1 + r * g1 * xj2 + b1 * et1 + r * d1  # eq. 22
            wd = gam * ((sg2 + tau * et2) * th - leak * W)  # eq. 44
            rd = mu * (sg2 * g2 * cb + tau * et2 * g2 * cb - rh)  # eq. 45
            if self.variant == "printed":
                a2d = nn2 - xcd + k2 * sg2  # eq. 39 with the proof's +kσ
                v = -rh + sg2 ** 2 * et2 / (tau * (et2 ** 2 + c.eps_eta))  # eq. 38 regularised
            else:
                a2d = 0.0  # a_{j,n} ≡ 0
                v = -rh + (-k2 * s2 - nn2 + xcd - r * g1 * z1) / (g2 * cb)  # spec §3.9
            mo = int(self.pk.ip[L.I_SUB + j * L.SUB_STRIDE + L.S_CHMEM])
            u = backlash(m[mo], m[mo + 1], v, self.hc, self.hxi, self.hB)
            u_in[J] = v if use_v else u
            xh2d = nn2 + b2 * et2 + d2 + (g2 * u if self.variant == "corrected" else 0.0)
            dx = out["dx"]
            dx[2 * j] = xj2  # f_{j,1} = 0, d_{j,1} = 0, g_{j,1} = 1
            dx[2 * j + 1] = f2(j, x, self.prm) + d2 + g2 * u  # eq. 60
            dx[self.ix(f"xc{J}_2")] = xcd
            dx[self.ix(f"a{J}_1")] = a1d
            dx[self.ix(f"a{J}_2")] = a2d
            dx[self.ix(f"xhat{J}_1")] = xh1d
            dx[self.ix(f"xhat{J}_2")] = xh2d
            dx[self.ix(f"rho_hat{J}")] = rd
            dx[wi] = wd
            if self.step1:
                dx[wi1] = wd1
            for key, val in (("u", u), ("v", v), ("z1", z1), ("r", r), ("h", h), ("nn", nn2)):
                out[key].append(val)
        return out

    def network(self, J: int, net: object, x: np.ndarray, u_in: dict[int, float],
                ) -> tuple[list[int], np.ndarray, np.ndarray]:
        """State indices of a network's weights, the weights and its bases θ (eq. 10)."""
        wi = [self.ix(f"W{J}_{net.step}_{k + 1}") for k in range(net.n_nodes)]
        # RBF input: plant states, or u_I = the hysteresis OUTPUT of channel I
        X = np.array([u_in[int(s[1:])] if s.startswith("u") else x[self.ix(s)]
                      for s in net.inputs])
        lo = np.broadcast_to(np.asarray(net.lo, float), X.shape)
        hi = np.broadcast_to(np.asarray(net.hi, float), X.shape)
        nu = np.linspace(lo, hi, net.n_nodes)  # diagonal lattice of centres
        den = (2.0 if net.two_sigma_sq else 1.0) * net.width ** 2
        return wi, x[wi], np.exp(-np.sum((X - nu) ** 2, axis=1) / den)  # eq. 10


@pytest.mark.parametrize("variant,ppc,step1", [
    ("printed", True, False), ("printed", False, False), ("corrected", True, False),
    ("corrected", False, False), ("printed", True, True), ("corrected", True, True)])
def test_rhs_satisfies_p2_equations(variant, ppc, step1):
    lp = Loop(variant, ppc, step1)
    pk = lp.pk
    ip = pk.ip
    wu, wv = int(ip[L.I_W_U]), int(ip[L.I_W_V])
    mos = np.array([ip[L.I_SUB + j * L.SUB_STRIDE + L.S_CHMEM] for j in range(3)])
    told = {1: 0, 2: 0}  # trials where feeding v_J to the networks would have been detected
    for _ in range(8):
        w = np.zeros(int(ip[IP_NW]))
        info = np.zeros(4)
        assert dispatch.fam_init(0.0, pk.x0.copy(), pk.m0.copy(), pk.p, ip, w, info) == OK
        t = float(RNG.uniform(0.05, 3.0))
        x, m = lp.random_point(t)
        dx = np.zeros(x.size)
        assert dispatch.fam_rhs(t, x, m, pk.p, ip, dx, w, False, info) == OK
        ex = lp.expected(t, x, m)
        u, v = np.array(ex["u"]), np.array(ex["v"])
        assert np.all(np.abs(u - v) > 0.1)  # the chain's output is not its input
        wrong = lp.expected(t, x, m, use_v=True)["nn"]  # networks fed v_J instead of u_J
        for j in (1, 2):
            told[j] += abs(wrong[j] - ex["nn"][j]) > 1e-6 * (1.0 + abs(ex["nn"][j]))
        # v_j = −ρ̂_j + T_j with ρ̂_j ≈ T_j by construction: terms of size |ρ̂| cancel
        rs = 1.0 + float(np.max(np.abs(x[[lp.ix(f"rho_hat{j + 1}") for j in range(3)]])))
        close(w[wv : wv + 3], v, "v_j (controller output)")
        # u = c v + w* + (u_k − c v_k − w*) e^{−ξ|Δv|} cancels terms of size ~ c (|v| + |v_k|)
        close(w[wu : wu + 3], u, "u_j (hysteresis output)",
              scale=float(np.max(lp.hc * (rs + np.abs(v) + np.abs(m[mos + 1])) + np.abs(m[mos]))
                          + 1.0))
        for j in range(3):
            sb = L.I_SUB + j * L.SUB_STRIDE
            pw, ao = int(ip[sb + L.S_PPCW]), int(ip[sb + L.S_AUX])
            close([w[pw + L.PW_Z1], w[pw + L.PW_R], w[pw + L.PW_H]],
                  [ex["z1"][j], ex["r"][j], ex["h"][j]], f"z_{j + 1},1, r, h")
            close(w[ao + AUX_STEP + AUX_STRIDE + A_NN], ex["nn"][j], f"ω̂ᵀθ of subsystem {j + 1}")
            close(w[ao + AUX_V], v[j], f"law output v_{j + 1}", scale=rs)
        big = max(float(np.max(np.abs(ex["dx"]))), 10 * lp.hc * rs)  # sizes of summed terms
        for k, name in enumerate(lp.names):
            close(dx[k], ex["dx"][k], f"d{name}/dt", scale=big)
    assert told[1] >= 2 and told[2] >= 2, told  # the u_J-vs-v_J check was not vacuous


def test_networks_read_the_hysteresis_output_not_the_controller_output():
    """Feeding v_J instead of u_J to the networks of subsystems 2 and 3 changes their terms."""
    lp = Loop("corrected", True)
    pk = lp.pk
    detected = 0
    for t in np.linspace(0.2, 2.0, 10):
        x, m = lp.random_point(float(t))
        w = np.zeros(int(pk.ip[IP_NW]))
        info = np.zeros(4)
        dx = np.zeros(x.size)
        assert dispatch.fam_rhs(float(t), x, m, pk.p, pk.ip, dx, w, False, info) == OK
        right, wrong = lp.expected(t, x, m), lp.expected(t, x, m, use_v=True)
        hit = True
        for j in (1, 2):
            ao = int(pk.ip[L.I_SUB + j * L.SUB_STRIDE + L.S_AUX])
            got = w[ao + AUX_STEP + AUX_STRIDE + A_NN]
            close(got, right["nn"][j], "ω̂ᵀθ with u_J", scale=1.0)
            hit &= abs(got - wrong["nn"][j]) > 1e-6 * (1 + abs(got))
        detected += hit
    assert detected >= 3
