r"""P2's strict-feedback state equation (Liu, Wang, Zhang 2016, eq. 1; spec §3.1).

Subsystem ``j = 1..m`` of order ``n_j`` has states ``x_{j,1..n_j}`` and

.. math::

    \dot x_{j,i} = f_{j,i}(t, x, u) + d_{j,i}(t, x) + g_{j,i}(t, x)\,x_{j,i+1}, \quad i < n_j,
    \qquad
    \dot x_{j,n_j} = f_{j,n_j}(t, x, u) + d_{j,n_j}(t, x) + g_{j,n_j}(t, x)\,u_j .

The parts ``f``, ``g``, ``d`` are a user's expressions (``plant.strict_feedback`` of an
expression plant, :mod:`dynsurf.plants`), compiled into the plant's function; the closed loop
of P2 evaluates ``g`` and ``d`` for its controller (the paper assumes them known, spec §3.5)
and assembles the derivative with :func:`strict_feedback_rate`, the one place eq. 1 is
written.
"""

from __future__ import annotations

from dynsurf.core.hot import njit_norc


@njit_norc
def strict_feedback_rate(f: float, d: float, g: float, drive: float) -> float:
    """``ẋ_{j,i} = f + d + g·drive`` (P2 eq. 1); ``drive`` is ``x_{j,i+1}`` or ``u_j``."""
    return f + d + g * drive  # eq. 1
