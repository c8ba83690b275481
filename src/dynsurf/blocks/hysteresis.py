r"""Backlash-like hysteresis of P2 (Liu, Wang, Zhang 2016), eqs. 2-3.

The model (spec §3.2) is the scalar ODE

.. math::

    \dot u = \xi\,|\dot v|\,(c\,v - u) + B\,\dot v, \qquad c > B,\; c > 0,\; \xi > 0,

driven by the controller output ``v`` and producing the actuator input ``u``.

Two integrators are provided:

* :func:`backlash_step`, the exact closed form over a step in which ``v`` moves monotonically
  from ``v0`` to ``v1`` (spec §3.9). It has no step-size limit and is the recommended one.
* :func:`backlash_ode_step`, one explicit RK4 step of the ODE with ``v̇`` held at the backward
  difference ``(v1 - v0)/dt`` (spec §3.2, "fixed step with finite differences"). Its linear
  factor per step is ``-ξ|v1 - v0|``, so it is only stable while ``ξ|Δv|`` stays below RK4's
  real-axis stability limit (:data:`RK4_REAL_STABILITY_LIMIT`); see :func:`check_ode_step`.

Derivation of the closed form. Over a monotone step write ``s = sign(v̇)`` and use ``v`` as the
independent variable: ``du/dv = ξ s (c v - u) + B``. With ``w = u - c v`` this is the linear ODE
``dw/dv = -ξ s w + (B - c)``, whose solution is

.. math::

    w(v) = w^* + (w_0 - w^*)\,e^{-\xi |v - v_0|}, \qquad w^* = s\,(B - c)/\xi .

``w*`` is the steady state of ``u - c v``: ``-(c - B)/ξ`` while ``v`` increases (``u`` lags below
``c v``) and ``+(c - B)/ξ`` while ``v`` decreases. Since ``w(v)`` is a convex combination of
``w0`` and ``w*``, ``|u - c v| <= max(|u0 - c v0|, (c - B)/ξ)`` for every input: this is the
``|b_j| <= D`` bound of spec §3.2, and :func:`hysteresis_bound` returns ``(c - B)/ξ``.
"""

from __future__ import annotations

import math

from dynsurf.core.hot import njit_norc

__all__ = [
    "RK4_REAL_STABILITY_LIMIT",
    "backlash_ode_step",
    "backlash_ode_step_ok",
    "backlash_ode_stiffness",
    "backlash_rate",
    "backlash_step",
    "check_ode_step",
    "hysteresis_bound",
    "validate_hysteresis",
]

#: Half-length of the real-axis stability interval of classical RK4: ``|R(z)| <= 1`` for
#: ``z in [-2.7853, 0]`` with ``R(z) = 1 + z + z²/2 + z³/6 + z⁴/24``.
RK4_REAL_STABILITY_LIMIT = 2.785


@njit_norc
def hysteresis_bound(c, xi, B):
    """Steady-state magnitude of ``u - c v`` for the backlash-like hysteresis.

    Parameters
    ----------
    c : float
        Slope ``c_j`` of the hysteresis (``c > 0``).
    xi : float
        Rate ``ξ_j`` (``ξ > 0``).
    B : float
        Parameter ``B_j`` (``B < c``).

    Returns
    -------
    float
        ``(c - B)/ξ``. While ``v`` increases, ``u - c v`` tends to ``-(c - B)/ξ``; while it
        decreases, to ``+(c - B)/ξ``. For any input, ``|u - c v|`` never exceeds
        ``max(|u0 - c v0|, (c - B)/ξ)`` (see the module docstring).
    """
    return (c - B) / xi  # P2 eq. 3: |b_j| <= D, steady state of b_j = u_j - c_j v_j


@njit_norc
def backlash_step(u0, v0, v1, c, xi, B):
    """Exact update of the hysteresis output over a step with monotone input.

    Parameters
    ----------
    u0 : float
        Output ``u`` at the start of the step.
    v0, v1 : float
        Input ``v`` at the start and end of the step; ``v`` is assumed to move monotonically
        between them (true for any piecewise-linear interpolation of samples).
    c, xi, B : float
        Hysteresis parameters (``c > 0``, ``ξ > 0``, ``B < c``; not checked here, see
        :func:`validate_hysteresis`).

    Returns
    -------
    float
        ``u1 = c v1 + w* + (u0 - c v0 - w*) exp(-ξ|v1 - v0|)`` with ``w* = s(B - c)/ξ`` and
        ``s = sign(v1 - v0)``; ``u1 = u0`` when ``v1 == v0``.
    """
    dv = v1 - v0
    if dv == 0.0:
        return u0
    s = 1.0 if dv > 0.0 else -1.0
    w_star = -s * hysteresis_bound(c, xi, B)  # P2 eq. 3: s(B - c)/ξ, asymptote of u - c v
    # P2 eq. 3 (integral evaluated in closed form, spec §3.9)
    return c * v1 + w_star + (u0 - c * v0 - w_star) * math.exp(-xi * abs(dv))


@njit_norc
def backlash_rate(u, v, vdot, c, xi, B):
    """Right-hand side of the hysteresis ODE.

    Parameters
    ----------
    u : float
        Hysteresis output.
    v : float
        Hysteresis input.
    vdot : float
        Time derivative of the input.
    c, xi, B : float
        Hysteresis parameters.

    Returns
    -------
    float
        ``du/dt = ξ|v̇|(c v - u) + B v̇``.
    """
    return xi * abs(vdot) * (c * v - u) + B * vdot  # P2 eq. 2


@njit_norc
def backlash_ode_stiffness(v0, v1, xi):
    """Magnitude of the per-step linear factor of the finite-difference hysteresis ODE.

    Parameters
    ----------
    v0, v1 : float
        Input at the start and end of the step.
    xi : float
        Rate ``ξ``.

    Returns
    -------
    float
        ``ξ|v1 - v0|``: with ``v̇ = (v1 - v0)/dt`` the ODE's linear coefficient is
        ``λ = -ξ|v̇|``, so ``|λ dt| = ξ|v1 - v0|`` independent of ``dt``.
    """
    return xi * abs(v1 - v0)  # P2 eq. 2: |∂(du/dt)/∂u| · dt


@njit_norc
def backlash_ode_step_ok(v0, v1, xi, limit=RK4_REAL_STABILITY_LIMIT):
    """Whether an explicit RK4 step of the hysteresis ODE is stable.

    Parameters
    ----------
    v0, v1 : float
        Input at the start and end of the step.
    xi : float
        Rate ``ξ``.
    limit : float, optional
        Stability limit on ``ξ|v1 - v0|``; default :data:`RK4_REAL_STABILITY_LIMIT` (2.785).

    Returns
    -------
    bool
        ``ξ|v1 - v0| < limit``.
    """
    return backlash_ode_stiffness(v0, v1, xi) < limit


@njit_norc
def backlash_ode_step(u0, v0, v1, dt, c, xi, B):
    """One classical RK4 step of the hysteresis ODE with a backward-difference ``v̇``.

    Parameters
    ----------
    u0 : float
        Output at the start of the step.
    v0, v1 : float
        Input at the start and end of the step. Inside the step ``v`` is interpolated linearly,
        ``v(t0 + θ dt) = v0 + θ (v1 - v0)``, and ``v̇`` is held at ``(v1 - v0)/dt``.
    dt : float
        Step length (> 0).
    c, xi, B : float
        Hysteresis parameters.

    Returns
    -------
    float
        ``u`` at the end of the step. The step is unstable when ``ξ|v1 - v0|`` exceeds
        RK4's real-axis limit; check with :func:`backlash_ode_step_ok` or
        :func:`check_ode_step`, or use :func:`backlash_step`, which is exact.
    """
    dv = v1 - v0
    vdot = dv / dt  # spec §3.2: backward difference (v[k] - v[k-1])/dt
    v_mid = v0 + 0.5 * dv
    k1 = backlash_rate(u0, v0, vdot, c, xi, B)
    k2 = backlash_rate(u0 + 0.5 * dt * k1, v_mid, vdot, c, xi, B)
    k3 = backlash_rate(u0 + 0.5 * dt * k2, v_mid, vdot, c, xi, B)
    k4 = backlash_rate(u0 + dt * k3, v1, vdot, c, xi, B)
    return u0 + dt * (k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0


def check_ode_step(
    v0: float, v1: float, xi: float, limit: float = RK4_REAL_STABILITY_LIMIT
) -> float:
    """Refuse an RK4 step of the finite-difference hysteresis ODE that would be unstable.

    Parameters
    ----------
    v0, v1 : float
        Input at the start and end of the step.
    xi : float
        Rate ``ξ`` (> 0).
    limit : float, optional
        Stability limit on ``ξ|v1 - v0|`` (> 0); default 2.785, RK4's real-axis interval.

    Returns
    -------
    float
        The stiffness ``ξ|v1 - v0|`` when it is below ``limit``.

    Raises
    ------
    ValueError
        If ``limit`` is not a finite positive number, or if ``ξ|v1 - v0| >= limit``.
    """
    limit = float(limit)
    if not (math.isfinite(limit) and limit > 0.0):
        raise ValueError(f"hysteresis.ode_limit must be finite and > 0 (got {limit!r})")
    stiffness = float(backlash_ode_stiffness(float(v0), float(v1), float(xi)))
    if not bool(backlash_ode_step_ok(float(v0), float(v1), float(xi), limit)):
        raise ValueError(
            f"hysteresis ODE step unstable: xi*|v1 - v0| = {stiffness:.6g} "
            f"(xi={float(xi):.6g}, |v1 - v0|={abs(float(v1) - float(v0)):.6g}) is not below "
            f"the RK4 real-axis stability limit {limit:.6g}; use the closed form "
            f"(backlash_step, exact for monotone steps) or a smaller dt"
        )
    return stiffness


def validate_hysteresis(c: float, xi: float, B: float) -> None:
    """Check the backlash-like hysteresis parameters of P2 eq. 2.

    Parameters
    ----------
    c : float
        Slope; must be finite and > 0.
    xi : float
        Rate; must be finite and > 0.
    B : float
        Must be finite and < c.

    Raises
    ------
    ValueError
        Naming the offending field and the allowed range.
    """
    c = float(c)
    xi = float(xi)
    B = float(B)
    if not (math.isfinite(c) and c > 0.0):
        raise ValueError(f"hysteresis.c must be finite and > 0 (got {c!r})")
    if not (math.isfinite(xi) and xi > 0.0):
        raise ValueError(f"hysteresis.xi must be finite and > 0 (got {xi!r})")
    if not (math.isfinite(B) and B < c):
        raise ValueError(f"hysteresis.B must be finite and < hysteresis.c = {c!r} (got {B!r})")
