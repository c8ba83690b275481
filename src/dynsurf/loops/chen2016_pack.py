"""Build the packed arrays of P1's closed loop from a validated scenario."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from dynsurf.blocks import references
from dynsurf.blocks.actuator_chain import BlockSpec, chain_layout, switching_count
from dynsurf.blocks.controller_chen2016 import SIGNAL_CODES, aux_size, cp_size, xc_size
from dynsurf.core.layout import (
    FAMILY_CHEN2016,
    IP_CTRL_HI,
    IP_CTRL_LO,
    IP_FAMILY,
    IP_HEADER,
    IP_NM,
    IP_NSIG,
    IP_NSW,
    IP_NW,
    IP_NX,
    IP_PLANT_FN,
)
from dynsurf.core.packing import Packed, ParamBuilder
from dynsurf.loops import chen2016 as fam
from dynsurf.plants.analysis import compiled_plant, compiled_reference
from dynsurf.scenarios import schema as S


def reference_of(spec: Any) -> references.Reference:
    """The reference object a reference spec describes."""
    if isinstance(spec, S.SinusoidsRef):
        return references.Sinusoids([(t.amplitude, t.w, t.phi) for t in spec.terms],
                                    offset=spec.offset)
    if isinstance(spec, S.StepRef):
        return references.Step(spec.amplitude, spec.t0, spec.y0)
    if isinstance(spec, S.PiecewiseLinearRef):
        return references.PiecewiseLinear(tuple(spec.times), tuple(spec.values))
    if isinstance(spec, S.ExprRef):
        return references.ExprReference(compiled_reference(spec),
                                        tuple(float(v) for v in spec.params.values()))
    return references.chen2016_trapezoid()


def plant_block(spec: S.PlantSpec) -> tuple[Any, list[float], list[float], list[str]]:
    """Compiled function, parameter block, initial state and state names of a SISO plant."""
    if not isinstance(spec, S.ExprPlant):
        raise ValueError("plant.type = 'python' needs simulate(..., plant=PythonPlant(...))")
    compiled = compiled_plant(spec, "chen2016")
    return compiled, [float(v) for v in spec.params.values()], list(spec.x0), list(spec.states)


def v_max_of(blocks: list[BlockSpec]) -> float:
    """The saturation level of a chain whose first block saturates (``inf`` otherwise)."""
    if blocks and blocks[0].kind == "saturation":
        return float(blocks[0].params["v_max"])
    return math.inf


def initial_weights(w0: float | list[float], q: int) -> list[float]:
    """The NN's initial weights: one value for every input, or one per input (the scenario
    checks that a list has ``q`` values)."""
    return [float(v) for v in w0] if isinstance(w0, list) else [float(w0)] * q


def signal_names(n: int, plant_states: list[str]) -> list[str]:
    """Recorded signals of the P1 loop, in the order ``chen2016.signals`` writes them."""
    return (["y", "y_d", "yd_dot", "e", "u", "v", "W_norm", "eps_hat", "int_e", "nn_term",
             "robust_term"]
            + [f"s{i}" for i in range(1, n + 1)]
            + [f"beta{i}" for i in range(2, n + 1)]
            + [f"z{i}" for i in range(1, n + 1)]
            + plant_states)


def pack_chen2016(sc: S.Scenario, plant_override: tuple[Any, list[float], list[float],
                  list[str]] | None = None) -> Packed:
    """Pack a P1 scenario.

    Parameters
    ----------
    sc : Scenario
        A validated scenario with a ``chen2016`` controller.
    plant_override : tuple, optional
        ``(function, block, x0, state_names)`` replacing the scenario's plant (Python
        plants: ``function`` is then the plant object its interpreted kernel calls).
    """
    c = sc.controller
    n = sc.plant.order
    plant_fn, pblock, x0p, pnames = plant_override or plant_block(sc.plant)
    ref = reference_of(sc.reference)
    inputs = sc.nn_inputs()
    q = len(inputs)
    lam = 0.0 if c.scheme == "S3" else c.lambda_  # S3: no integral term (spec §1.6)
    use_nn = c.scheme != "S2"  # S2: NN turned off (spec §1.6)
    cp = [lam, c.delta, c.sigma, c.Gamma, c.varpi, *c.r, *c.k, *c.tau]
    assert len(cp) == cp_size(n)
    pb = ParamBuilder()
    p_off, p_len = pb.add(pblock)
    r_off, r_len = pb.add(ref.block())
    c_off, c_len = pb.add(cp)
    blocks = sc.chain_blocks(0)  # validated by the scenario
    chain = chain_layout(blocks, pb.size)
    pb.add(chain.p_block)
    nxp = len(x0p)
    nx = nxp + xc_size(n, q)
    w0 = initial_weights(c.W0, q) if use_nn else [0.0] * q
    x0 = np.array([*x0p, 0.0, *([0.0] * (n - 1)), *w0, c.eps_hat0], dtype=float)
    sig = signal_names(n, pnames)
    ip = np.zeros(fam.I_CODES + q + len(chain.ip_words), dtype=np.int64)
    ip[IP_FAMILY] = FAMILY_CHEN2016
    ip[IP_NX] = nx
    ip[IP_NM] = fam.M_CHAIN + chain.mem_size
    ip[IP_NSIG] = len(sig)
    ip[IP_CTRL_LO] = nxp
    ip[IP_CTRL_HI] = nx
    ip[IP_NW] = fam.work_size(n, q, nx, nxp, chain.mem_size)
    ip[IP_PLANT_FN] = getattr(plant_fn, "address", 0)
    sim = sc.simulation
    if sim.locate_kinks and sim.solver == "rk4" and sim.timing == "continuous":
        ip[IP_NSW] = switching_count(chain)  # 0 for a chain with memory
    ip[IP_HEADER:fam.I_CODES] = [n, nxp, p_off, p_len, ref.kind, r_off, r_len, fam.I_CODES + q,
                                 int(ip[IP_NW]) - chain.mem_size, c_off, c_len, q,
                                 int(use_nn), int(c.robust_term), ref.function_address()]
    ip[fam.I_CODES:fam.I_CODES + q] = [SIGNAL_CODES[s] for s in inputs]
    ip[fam.I_CODES + q:] = chain.ip_words
    assert aux_size(n) == 3 * n + 1
    states = (pnames + ["int_e"] + [f"beta{i}" for i in range(2, n + 1)]
              + [f"W{k + 1}" for k in range(q)] + ["eps_hat"])
    m0 = np.array([0.0, 0.0, *chain.mem0], dtype=float)
    return Packed(p=pb.array(), ip=ip, x0=x0, m0=m0, state_names=states,
                  has_memory=chain.mem_size > 0, held_slots=[fam.M_HELD],
                  control_names=["u"],
                  functions={slot: fn for slot, fn in ((IP_PLANT_FN, plant_fn),
                                                        (fam.I_REF_FN, ref.function))
                             if hasattr(fn, "address")},
                  signal_names=sig, metric_signals=["e", "v"],
                  extra={"order": n, "nn_inputs": inputs, "scheme": c.scheme,
                         "lambda_used": lam, "v_max": v_max_of(blocks),
                         "actuator_chain": list(chain.kinds),
                         "describe_index": lambda code, i: (
                             f"actuator chain ({', '.join(chain.kinds)}): an ode backlash step "
                             "beyond its stability limit")})
