"""Static actuator nonlinearities of P1: hard saturation and its smooth tanh model.

The hysteresis of P2 lives in :mod:`dynsurf.blocks.hysteresis` (it has memory); the
actuator chain of every closed loop (:mod:`dynsurf.blocks.actuator_chain`) calls these.
"""

from __future__ import annotations

import math

from dynsurf.core.hot import njit_norc

#: ``1 − tanh(1)``, the factor of the model-error bound ``D`` (P1 eq. 15).
ONE_MINUS_TANH1 = 1.0 - math.tanh(1.0)


# Hot path of the closed loops: inlined by LLVM (forceinline) and compiled without reference
# counting (_nrt=False; numba then refuses allocations and returned views), see
# docs/performance.md.
@njit_norc
def saturation(u: float, v_max: float) -> float:
    """Hard saturation ``sat(u)`` (P1 eq. 2): ``v_max·sgn(u)`` if ``|u| ≥ v_max``, else ``u``."""
    if u >= v_max:
        return v_max
    if u <= -v_max:
        return -v_max
    return u


@njit_norc
def smooth_saturation(u: float, v_max: float) -> float:
    """Smooth model ``g(u) = v_max·tanh(u/v_max)`` (P1 eq. 13)."""
    return v_max * math.tanh(u / v_max)


@njit_norc
def saturation_model_bound(v_max: float) -> float:
    """Bound ``D = v_max(1 − tanh 1)`` of ``|sat(u) − g(u)|`` (P1 eqs. 14–15)."""
    return v_max * ONE_MINUS_TANH1
