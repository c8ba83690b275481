"""Build the packed arrays of P2's MIMO closed loop from a validated scenario."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from dynsurf.blocks.actuator_chain import chain_layout
from dynsurf.blocks.controller_liu2016 import (
    CORRECTED,
    PRINTED,
    aux_size,
    cp_block,
    cp_size,
    xc_offsets,
    xc_size,
)
from dynsurf.blocks.hysteresis import RK4_REAL_STABILITY_LIMIT
from dynsurf.blocks.performance import ppc_bounds
from dynsurf.blocks.rbf import lattice_block
from dynsurf.core.layout import (
    BOUND_VIOLATION,
    FAMILY_LIU2016,
    INVALID_STEP,
    IP_CTRL_HI,
    IP_CTRL_LO,
    IP_FAMILY,
    IP_HEADER,
    IP_NM,
    IP_NSIG,
    IP_NW,
    IP_NX,
    IP_PLANT_FN,
    SINGULAR,
)
from dynsurf.core.packing import Packed, ParamBuilder
from dynsurf.loops import liu2016 as fam
from dynsurf.loops.chen2016_pack import reference_of
from dynsurf.plants.analysis import compiled_plant
from dynsurf.scenarios import schema as S


def plant_block(spec: S.ExprPlant) -> tuple[Any, list[float], list[float], list[int]]:
    """Compiled function, parameter block, flat initial state and orders of a MIMO plant."""
    compiled = compiled_plant(spec, "liu2016")
    return compiled, [float(v) for v in spec.params.values()], list(spec.x0), spec.orders


def signal_names(orders: list[int], nets: list[list[int]],
                 states: list[str] | None = None) -> list[str]:
    """Recorded signals, in the order :func:`dynsurf.loops.liu2016.signals` writes them.

    ``nets[j]`` lists the steps (1-based) of subsystem ``j + 1`` that have a network;
    ``states`` are the plant's state names (default ``x<j>_<i>``).
    """
    out: list[str] = []
    heads = np.cumsum([0, *orders]).tolist()
    for j, n in enumerate(orders, start=1):
        out += [b.format(j=j) if "{j}" in b else f"{b}{j}" for b in fam.BASE_SIGNALS]
        for i in range(1, n + 1):
            out += [f"s{j}_{i}", f"sigma{j}_{i}", f"eta{j}_{i}", f"a{j}_{i}", f"xhat{j}_{i}",
                    f"nn{j}_{i}"]
        for i in range(2, n + 1):
            out += [f"xc{j}_{i}", f"xd{j}_{i}", f"xc_dot{j}_{i}"]
        out += [f"W_norm{j}_{i}" for i in nets[j - 1]]
        out += (list(states[heads[j - 1] : heads[j]]) if states is not None
                else [f"x{j}_{i}" for i in range(1, n + 1)])
    return out


def _bound_text(m_val: float, j: int) -> str:
    if m_val == 1.0:
        return f"ς{j}"
    if m_val == -1.0:
        return f"−ς{j}"
    return f"{m_val:g}·ς{j}".replace("-", "−")


def describer(orders: list[int], bounds: list[tuple[float, float]], limits: list[float]
              ) -> Callable[[int, float], str]:
    """``(code, index) -> str`` naming the subsystem and signal of a stop (``Status.where``)."""

    def describe(code: int, index: float) -> str:
        j = int(index)
        if not 1 <= j <= len(orders):
            return f"index {index!r}"
        if code == BOUND_VIOLATION:
            upper = index - j > 0.25
            m_lo, m_hi = bounds[j - 1]
            side = "upper" if upper else "lower"
            b = _bound_text(m_hi if upper else m_lo, j)
            return f"subsystem {j}: margin of e{j} to its {side} bound {b}"
        if code == SINGULAR:
            return (f"subsystem {j}: prediction error eta{j}_{orders[j - 1]} in the literal "
                    f"σ²/(τη) of eq. 38")
        if code == INVALID_STEP:
            return (f"subsystem {j}: hysteresis ODE stiffness ξ|Δv{j}| (RK4 limit "
                    f"{limits[j - 1]:g})")
        return f"subsystem {j}"

    return describe


def pack_liu2016(sc: S.Scenario) -> Packed:
    """Pack a P2 scenario (``controller.type = 'liu2016'``).

    Parameters
    ----------
    sc : Scenario
        A validated scenario with a ``liu2016`` controller, a MIMO plant, one reference per
        subsystem and a backlash-like hysteresis actuator.

    Returns
    -------
    Packed
        ``extra`` records the variant and every option (they go into ``Result.settings``) and
        ``describe_index`` for status messages.
    """
    c = sc.controller
    assert isinstance(c, S.Liu2016Controller)
    plant_fn, pblock, x0p, orders = plant_block(sc.plant)
    nsub = len(orders)
    nxp = sum(orders)
    refs = [reference_of(r) for r in sc.subsystem_references()]
    pb = ParamBuilder()
    p_off, p_len = pb.add(pblock)
    # per-subsystem blocks
    subs: list[dict[str, Any]] = []
    xoff = 0
    for j, (sub, n) in enumerate(zip(c.subsystems, orders, strict=True)):
        # spec §3.7 item 14: c̄ = c of the chain's backlash unless given (the schema checks)
        c_bar = sub.c_bar if sub.c_bar is not None else sc.chain_c(j)
        cp = cp_block(list(sub.k), list(sub.alpha), sub.per_step("gamma"), sub.per_step("tau"),
                      sub.per_step("beta"), sub.per_step("leakage"), sub.mu, c_bar, c.eps_eta,
                      c.eta_tol)
        assert len(cp) == cp_size(n)
        cp_off, cp_len = pb.add(cp)
        ref = refs[j]
        r_off, r_len = pb.add(ref.block())
        e0 = x0p[xoff] - float(ref.evaluate(0.0)[0])  # e_j(0) = y_j(0) − y_jd(0)
        m_lo, m_hi = ppc_bounds(e0, sub.ppc.delta)  # eqs. 5-6: bounds from the sign of e(0)
        ppc_off, _ = pb.add([sub.ppc.rho0, sub.ppc.rho_inf, sub.ppc.l, sub.ppc.delta, m_lo, m_hi,
                             sub.eta0])
        chain = chain_layout(sc.chain_blocks(j), pb.size, "actuator")
        if chain.p_block:
            pb.add(chain.p_block)
        limit = next(iter(chain.ode_limits.values()), RK4_REAL_STABILITY_LIMIT)
        nets: list[dict[str, Any] | None] = [None] * n
        for net in sub.networks:
            if net.step == 1 and not c.step1_nn:
                continue  # spec §3.6: step-1 networks off by default
            centres = net.centres()
            w_off, _ = pb.add([net.width])
            c_off, _ = pb.add(centres.ravel())
            lat = lattice_block(centres, net.width, net.two_sigma_sq)
            lat_off = -1 if lat is None else pb.add(lat)[0]
            nodes = centres.shape[0]
            w0 = np.broadcast_to(np.asarray(net.W0, dtype=float), (nodes,)).copy()
            codes = [sc.plant.signal_index(name) for name in net.inputs]
            nets[net.step - 1] = {"nodes": nodes, "dim": len(net.inputs), "centres": c_off,
                                  "width": w_off, "tss": int(net.two_sigma_sq), "lat": lat_off,
                                  "codes": codes,
                                  "W0": w0, "inputs": list(net.inputs)}
        nodes = [0 if nt is None else nt["nodes"] for nt in nets]
        subs.append({"n": n, "xoff": xoff, "cp": (cp_off, cp_len), "ref": (ref.kind, r_off, r_len),
                     "ppc": ppc_off, "chain": chain, "nets": nets, "nodes": nodes,
                     "bounds": (m_lo, m_hi), "sub": sub, "limit": limit})
        xoff += n
    # state layout: plant, then each subsystem's controller
    x0_parts = [np.asarray(x0p, dtype=float)]
    states = list(sc.plant.states)
    coff = nxp
    for j, sd in enumerate(subs, start=1):
        n = sd["n"]
        size = xc_size(n, sd["nodes"])
        xc0 = np.zeros(size)
        off = xc_offsets(n)
        xc0[off["rho_hat"]] = sd["sub"].rho_hat0
        states += ([f"xc{j}_{i}" for i in range(2, n + 1)]
                   + [f"a{j}_{i}" for i in range(1, n + 1)]
                   + [f"xhat{j}_{i}" for i in range(1, n + 1)] + [f"rho_hat{j}"])
        wpos = off["W"]
        for i, nt in enumerate(sd["nets"], start=1):
            if nt is not None:
                xc0[wpos : wpos + nt["nodes"]] = nt["W0"]
                states += [f"W{j}_{i}_{q + 1}" for q in range(nt["nodes"])]
                wpos += nt["nodes"]
        sd["coff"] = coff
        sd["csize"] = size
        x0_parts.append(xc0)
        coff += size
    nx = coff
    x0 = np.concatenate(x0_parts)
    assert len(states) == nx
    # work array
    wpos = 0

    def take(k: int) -> int:
        nonlocal wpos
        o = wpos
        wpos += k
        return o

    max_dim = max([nt["dim"] for sd in subs for nt in sd["nets"] if nt is not None] or [1])
    take(max(fam.W_SCRATCH_MIN, max_dim))  # scratch at w[0:…] (family docstring)
    w_g, w_d, w_f = take(nxp), take(nxp), take(nxp)
    w_u, w_v = take(nsub), take(nsub)
    w_cache = take(3 + 2 * nx)
    w_dx = take(nx)
    w_time = take(2)
    for sd in subs:
        sd["aux"] = take(aux_size(sd["n"]))
        sd["yref"] = take(3)
        sd["ppcw"] = take(fam.PW)
        sd["th"] = take(sum(sd["nodes"]))
        sd["cand"] = take(sd["chain"].mem_size)
    m_base = nsub * fam.MS + 1
    for sd in subs:
        sd["mo"] = m_base
        m_base += sd["chain"].mem_size
    # integer layout
    nets_steps = [[i + 1 for i, nt in enumerate(sd["nets"]) if nt is not None] for sd in subs]
    sig = signal_names(orders, nets_steps, list(sc.plant.states))
    tail: list[int] = []
    tail_base = fam.I_SUB + nsub * fam.SUB_STRIDE
    sub_rows: list[list[int]] = []
    sig_off = 0
    for j, sd in enumerate(subs):
        n = sd["n"]
        net_off = tail_base + len(tail)
        inputs_at: list[int] = []
        tail += [0] * (n * fam.NET_STRIDE)
        nno_off = tail_base + len(tail)
        tail += [0, *np.cumsum(sd["nodes"]).astype(int).tolist()]
        for nt in sd["nets"]:
            inputs_at.append(tail_base + len(tail))
            if nt is not None:
                tail += nt["codes"]  # state index, or nxp + J − 1 for u_J
        for i, nt in enumerate(sd["nets"]):
            e0 = net_off - tail_base + i * fam.NET_STRIDE
            if nt is not None:
                tail[e0 : e0 + fam.NET_STRIDE] = [nt["nodes"], nt["dim"], nt["centres"],
                                                  nt["width"], nt["tss"], inputs_at[i],
                                                  nt["lat"]]
        row = [0] * fam.SUB_STRIDE
        row[fam.S_N] = n
        row[fam.S_XOFF] = sd["xoff"]
        row[fam.S_COFF] = sd["coff"]
        row[fam.S_CSIZE] = sd["csize"]
        row[fam.S_CP], row[fam.S_CPLEN] = sd["cp"]
        row[fam.S_REFK], row[fam.S_REFO], row[fam.S_REFL] = sd["ref"]
        row[fam.S_REFFN] = refs[j].function_address()
        row[fam.S_PPC] = sd["ppc"]
        row[fam.S_CHAIN] = tail_base + len(tail)
        tail += sd["chain"].ip_words
        row[fam.S_CHMEM] = sd["mo"]
        row[fam.S_CHCAND] = sd["cand"]
        row[fam.S_AUX] = sd["aux"]
        row[fam.S_YREF] = sd["yref"]
        row[fam.S_PPCW] = sd["ppcw"]
        row[fam.S_TH] = sd["th"]
        row[fam.S_NET] = net_off
        row[fam.S_NNOFF] = nno_off
        row[fam.S_SIG] = sig_off
        sub_rows.append(row)
        sig_off += (len(fam.BASE_SIGNALS) + 6 * n + 3 * (n - 1) + len(nets_steps[j]) + n)
    assert sig_off == len(sig)
    ip = np.zeros(tail_base + len(tail), dtype=np.int64)
    ip[IP_FAMILY] = FAMILY_LIU2016
    ip[IP_NX] = nx
    ip[IP_NM] = m_base
    ip[IP_NSIG] = len(sig)
    ip[IP_CTRL_LO] = nxp
    ip[IP_CTRL_HI] = nx
    ip[IP_NW] = wpos
    ip[IP_PLANT_FN] = plant_fn.address
    head = [nsub, nxp, p_off, p_len, PRINTED if c.variant == "printed" else CORRECTED,
            int(c.ppc), int(c.law == "literal"), 1 if c.sign_eq19 == "proof" else -1,
            1 if c.sign_eq39 == "proof" else -1, int(c.xhat1_init == "z"), w_g, w_d, w_f,
            w_u, w_v, w_cache, w_dx, w_time]
    assert len(head) == fam.I_SUB - IP_HEADER
    ip[IP_HEADER : fam.I_SUB] = head
    for j, row in enumerate(sub_rows):
        ip[fam.I_SUB + j * fam.SUB_STRIDE : fam.I_SUB + (j + 1) * fam.SUB_STRIDE] = row
    ip[tail_base:] = tail
    m0 = np.zeros(m_base)
    for j, sd in enumerate(subs):
        m0[j * fam.MS + fam.M_TVIOL] = -1.0
        m0[sd["mo"] : sd["mo"] + sd["chain"].mem_size] = sd["chain"].mem0
    metric = ([f"e{j}" for j in range(1, nsub + 1)] + [f"v{j}" for j in range(1, nsub + 1)]
              + [f"u{j}" for j in range(1, nsub + 1)])
    extra: dict[str, Any] = {
        "family": "liu2016", "scheme": c.scheme, "variant": c.variant, "ppc": c.ppc,
        "law": c.law if c.variant == "printed" else "corrected (spec §3.9)",
        "eps_eta": c.eps_eta, "eta_tol": c.eta_tol, "sign_eq19": c.sign_eq19,
        "sign_eq39": c.sign_eq39, "step1_nn": c.step1_nn, "xhat1_init": c.xhat1_init,
        "actuator_chain": list(subs[0]["chain"].kinds),
        "hysteresis_mode": next((md for md in subs[0]["chain"].modes if md), None),
        "ode_limit": subs[0]["limit"], "orders": list(orders),
        "bounds_M": [list(sd["bounds"]) for sd in subs],
        "nn_inputs": {f"{j + 1}_{i + 1}": nt["inputs"] for j, sd in enumerate(subs)
                      for i, nt in enumerate(sd["nets"]) if nt is not None},
        "describe_index": describer(orders, [sd["bounds"] for sd in subs],
                                    [sd["limit"] for sd in subs]),
    }
    return Packed(p=pb.array(), ip=ip, x0=x0, m0=m0, state_names=states, signal_names=sig,
                  metric_signals=metric, has_memory=True,
                  held_slots=[j * fam.MS + fam.M_VHELD for j in range(nsub)],
                  control_names=[f"v{j + 1}" for j in range(nsub)],
                  functions={IP_PLANT_FN: plant_fn, **{
                      fam.I_SUB + j * fam.SUB_STRIDE + fam.S_REFFN: r.function
                      for j, r in enumerate(refs) if r.function is not None}},
                  extra=extra)
