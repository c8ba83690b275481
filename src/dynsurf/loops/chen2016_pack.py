"""Build the packed arrays of P1's closed loop from a validated scenario."""

from __future__ import annotations

import math

import numpy as np

from dynsurf.blocks import actuators, plants, references
from dynsurf.blocks.controller_chen2016 import SIGNAL_CODES, aux_size, cp_size, xc_size
from dynsurf.engine.layout import (
    FAMILY_CHEN2016,
    IP_CTRL_HI,
    IP_CTRL_LO,
    IP_FAMILY,
    IP_HEADER,
    IP_NM,
    IP_NSIG,
    IP_NW,
    IP_NX,
)
from dynsurf.engine.packing import Packed, ParamBuilder
from dynsurf.loops import chen2016 as fam
from dynsurf.scenarios import schema as S


def reference_of(spec: S.SinusoidsRef | S.StepRef | S.PiecewiseLinearRef | S.TrapezoidRef
                 ) -> references.Reference:
    """The reference object a reference spec describes."""
    if isinstance(spec, S.SinusoidsRef):
        return references.Sinusoids([(t.amplitude, t.w, t.phi) for t in spec.terms],
                                    offset=spec.offset)
    if isinstance(spec, S.StepRef):
        return references.Step(spec.amplitude, spec.t0, spec.y0)
    if isinstance(spec, S.PiecewiseLinearRef):
        return references.PiecewiseLinear(tuple(spec.times), tuple(spec.values))
    return references.chen2016_trapezoid()


def plant_block(spec: S.PlantSpec) -> tuple[int, list[float], list[float], list[str]]:
    """Kind, parameter block, initial state and state names of a SISO plant."""
    if isinstance(spec, S.SpringMassDamper):
        return (plants.SPRING_MASS_DAMPER,
                [spec.m, spec.c, spec.k, spec.disturbance_amplitude, spec.disturbance_omega],
                list(spec.x0), ["x1", "x2"])
    if isinstance(spec, S.FlexibleJoint):
        return (plants.FLEXIBLE_JOINT, [spec.MgL, spec.I, spec.J, spec.K], list(spec.x0),
                ["q", "q_dot", "theta", "theta_dot"])
    n = spec.order
    x0 = list(spec.x0) if spec.x0 is not None else [0.0] * n
    return (plants.CANONICAL_LINEAR, [n, spec.b, *spec.a], x0, [f"x{i + 1}" for i in range(n)])


def actuator_block(spec: S.ActuatorSpec) -> tuple[int, float]:
    """Kind and ``v_max`` of a static actuator."""
    if isinstance(spec, S.SaturationAct):
        kind = actuators.SATURATION if spec.type == "saturation" else \
            actuators.SMOOTH_SATURATION
        return kind, spec.v_max
    return actuators.NONE, math.inf


def signal_names(n: int, plant_states: list[str]) -> list[str]:
    """Recorded signals of the P1 loop, in the order ``chen2016.signals`` writes them."""
    return (["y", "y_d", "yd_dot", "e", "u", "v", "W_norm", "eps_hat", "int_e", "nn_term",
             "robust_term"]
            + [f"s{i}" for i in range(1, n + 1)]
            + [f"beta{i}" for i in range(2, n + 1)]
            + [f"z{i}" for i in range(1, n + 1)]
            + plant_states)


def pack_chen2016(sc: S.Scenario, plant_override: tuple[int, list[float], list[float],
                  list[str]] | None = None) -> Packed:
    """Pack a P1 scenario.

    Parameters
    ----------
    sc : Scenario
        A validated scenario with a ``chen2016`` controller.
    plant_override : tuple, optional
        ``(kind, block, x0, state_names)`` replacing the scenario's plant (Python plants).
    """
    c = sc.controller
    n = sc.plant.order
    kind, pblock, x0p, pnames = plant_override or plant_block(sc.plant)
    ref = reference_of(sc.reference)
    act_kind, vmax = actuator_block(sc.actuator)
    inputs = sc.nn_inputs()
    q = len(inputs)
    lam = 0.0 if c.scheme == "S3" else c.lambda_  # S3: no integral term (spec §1.6)
    use_nn = c.scheme != "S2"  # S2: NN turned off (spec §1.6)
    cp = [lam, c.delta, c.sigma, c.Gamma, c.varpi, *c.r, *c.k, *c.tau]
    assert len(cp) == cp_size(n)
    pb = ParamBuilder()
    p_off, p_len = pb.add(pblock)
    r_off, r_len = pb.add(ref.block())
    a_off, _ = pb.add([vmax])
    c_off, c_len = pb.add(cp)
    nxp = len(x0p)
    nx = nxp + xc_size(n, q)
    w0 = np.broadcast_to(np.asarray(c.W0, dtype=float), (q,)) if use_nn else np.zeros(q)
    xc0 = np.concatenate([[0.0], np.zeros(n - 1), w0, [c.eps_hat0]])
    x0 = np.concatenate([np.asarray(x0p, dtype=float), xc0])
    sig = signal_names(n, pnames)
    ip = np.zeros(fam.I_CODES + q, dtype=np.int64)
    ip[IP_FAMILY] = FAMILY_CHEN2016
    ip[IP_NX] = nx
    ip[IP_NM] = 1
    ip[IP_NSIG] = len(sig)
    ip[IP_CTRL_LO] = nxp
    ip[IP_CTRL_HI] = nx
    ip[IP_NW] = fam.work_size(n, q, nx, nxp)
    ip[IP_HEADER:fam.I_CODES] = [n, nxp, kind, p_off, p_len, ref.kind, r_off, r_len, act_kind,
                                 a_off, c_off, c_len, q, int(use_nn), int(c.robust_term)]
    ip[fam.I_CODES:] = [SIGNAL_CODES[s] for s in inputs]
    assert aux_size(n) == 3 * n + 1
    states = (pnames + ["int_e"] + [f"beta{i}" for i in range(2, n + 1)]
              + [f"W{k + 1}" for k in range(q)] + ["eps_hat"])
    return Packed(p=pb.array(), ip=ip, x0=x0, m0=np.zeros(1), state_names=states,
                  signal_names=sig, metric_signals=["e", "v"],
                  extra={"order": n, "nn_inputs": inputs, "scheme": c.scheme,
                         "lambda_used": lam, "v_max": vmax})
