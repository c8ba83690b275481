r"""Prescribed performance of P2 (Liu, Wang, Zhang 2016), eqs. 4-9 and 11-13 (spec §3.3).

The tracking error ``e = y - y_d`` is kept inside ``ς(t) M < e < ς(t) M̄`` by the change of
coordinates ``e = ς S(z)``, with the performance function ``ς`` of eq. 4 and the asymptotes
``(M, M̄)`` chosen from the sign of ``e(0)`` (eqs. 5-6).

Derivative of the transformed error (eq. 11). With ``q = e/ς`` and
``z = ln((q - M)/(M̄ - q))``:

.. math::

    \dot z = \frac{M̄ - M}{(q - M)(M̄ - q)}\,\dot q, \qquad
    \dot q = \frac{\dot e - \dot ς\,e/ς}{ς},

and ``(q - M)(M̄ - q) = (e - ςM)(ςM̄ - e)/ς²``, hence ``ż = r (ė - ς̇ e/ς) = r (ẏ - h)`` with
``r`` of eq. 12 and ``h = ẏ_d + ς̇ e/ς`` of eq. 13. In particular, with ``ς`` frozen,
``∂z/∂e = r``.

Numerical contract: ``z`` and ``r`` exist only strictly inside the bounds. :func:`ppc_transform`
never returns a silent NaN: it returns a status code (:data:`PPC_INSIDE`, :data:`PPC_BELOW`,
:data:`PPC_ABOVE`, :data:`PPC_INVALID`) that the caller must check; a violation is P2's claim
failing and must stop the run (spec §3.3).
"""

from __future__ import annotations

import math

from dynsurf.core.hot import njit_norc

__all__ = [
    "PPC_ABOVE",
    "PPC_BELOW",
    "PPC_INSIDE",
    "PPC_INVALID",
    "performance_function",
    "ppc_S",
    "ppc_bounds",
    "ppc_h",
    "ppc_margins",
    "ppc_r",
    "ppc_transform",
    "validate_ppc",
]

#: ``e`` strictly inside ``(ς M, ς M̄)``.
PPC_INSIDE = 0
#: ``e <= ς M``: on or below the lower bound.
PPC_BELOW = 1
#: ``e >= ς M̄``: on or above the upper bound.
PPC_ABOVE = 2
#: non-finite ``e`` or ``ς``, ``ς <= 0`` or ``M̄ <= M``: no meaningful bound test.
PPC_INVALID = 3


@njit_norc
def performance_function(t, rho0, rho_inf, l):
    """Performance function ``ς(t)`` and its time derivative.

    Parameters
    ----------
    t : float
        Time.
    rho0 : float
        Initial value ``ς_0``.
    rho_inf : float
        Final value ``ς_∞`` (``0 < ς_∞ < ς_0``).
    l : float
        Decay rate (``l > 0``).

    Returns
    -------
    rho : float
        ``ς(t) = (ς_0 - ς_∞) e^{-l t} + ς_∞``.
    rho_dot : float
        ``ς̇(t) = -l (ς_0 - ς_∞) e^{-l t}``.
    """
    decay = (rho0 - rho_inf) * math.exp(-l * t)
    return decay + rho_inf, -l * decay  # P2 eq. 4 and its derivative


@njit_norc
def ppc_bounds(e0, delta):
    """Asymptotes ``(M, M̄)`` of the error transformation, from the sign of ``e(0)``.

    Parameters
    ----------
    e0 : float
        Initial tracking error ``e(0) = y(0) - y_d(0)``.
    delta : float
        Overshoot fraction ``δ`` (``0 < δ < 1``).

    Returns
    -------
    M_lo : float
        Lower asymptote ``M``: ``-δ`` if ``e0 >= 0`` else ``-1``.
    M_hi : float
        Upper asymptote ``M̄``: ``1`` if ``e0 >= 0`` else ``δ``.
    """
    d = float(delta)
    if e0 >= 0.0:
        return -d, 1.0  # P2 eq. 5: -δς < e < ς
    return -1.0, d  # P2 eq. 6: -ς < e < δς


@njit_norc
def ppc_S(z, M_lo, M_hi):
    """Forward error transformation ``S(z)``, overflow-safe for any finite or infinite ``z``.

    Parameters
    ----------
    z : float
        Transformed error.
    M_lo, M_hi : float
        Asymptotes ``M < M̄``.

    Returns
    -------
    float
        ``S(z) = (M̄ + M e^{-z})/(1 + e^{-z})``, increasing from ``M`` (``z → -∞``) to ``M̄``
        (``z → +∞``). For ``z < 0`` numerator and denominator are multiplied by ``e^{z}``, so
        no exponential ever exceeds 1.
    """
    if z >= 0.0:
        q = math.exp(-z)
        return (M_hi + M_lo * q) / (1.0 + q)  # P2 eq. 7
    p = math.exp(z)
    return (M_hi * p + M_lo) / (p + 1.0)  # P2 eq. 7, multiplied through by e^{z}


@njit_norc
def ppc_margins(e, rho, M_lo, M_hi):
    """Signed distances of ``e`` to the two prescribed bounds.

    Parameters
    ----------
    e : float
        Tracking error.
    rho : float
        Performance function value ``ς > 0``.
    M_lo, M_hi : float
        Asymptotes ``M < M̄``.

    Returns
    -------
    lower : float
        ``e - ς M`` (> 0 when above the lower bound).
    upper : float
        ``ς M̄ - e`` (> 0 when below the upper bound).
    """
    return e - rho * M_lo, rho * M_hi - e  # P2 eqs. 5-6: ςM < e < ςM̄


@njit_norc
def ppc_r(e, rho, M_lo, M_hi):
    """Gain ``r`` of the transformed-error dynamics.

    Parameters
    ----------
    e : float
        Tracking error, strictly inside ``(ς M, ς M̄)``.
    rho : float
        Performance function value ``ς > 0``.
    M_lo, M_hi : float
        Asymptotes ``M < M̄``.

    Returns
    -------
    float
        ``r = ς(M̄ - M)/((e - ςM)(M̄ς - e))``, positive inside the bounds; equals ``∂z/∂e`` at
        fixed ``ς``. Outside the bounds the value is meaningless (use :func:`ppc_transform`,
        which checks).
    """
    lower, upper = ppc_margins(e, rho, M_lo, M_hi)
    return rho * (M_hi - M_lo) / (lower * upper)  # P2 eq. 12


@njit_norc
def ppc_h(e, rho, rho_dot, yd_dot):
    """Term ``h`` of the transformed-error dynamics.

    Parameters
    ----------
    e : float
        Tracking error.
    rho : float
        Performance function value ``ς > 0``.
    rho_dot : float
        Its derivative ``ς̇``.
    yd_dot : float
        Derivative of the reference ``ẏ_d``.

    Returns
    -------
    float
        ``h = ẏ_d + ς̇ e/ς``, so that ``ż = r (ẏ - h)`` (P2 eq. 11).
    """
    return yd_dot + rho_dot * e / rho  # P2 eq. 13


@njit_norc
def ppc_transform(e, rho, M_lo, M_hi, out):
    """Inverse error transformation with a bound check.

    Parameters
    ----------
    e : float
        Tracking error.
    rho : float
        Performance function value ``ς > 0``.
    M_lo, M_hi : float
        Asymptotes ``M < M̄``.
    out : numpy.ndarray
        float64 array of length >= 3, written in place:

        * ``out[0] = z = ln((e/ς - M)/(M̄ - e/ς))``;
        * ``out[1] = r`` (eq. 12, from :func:`ppc_r`);
        * ``out[2] = margin = min(e - ςM, ςM̄ - e)``, the distance to the nearer bound
          (negative outside, zero on a bound).

        When the status is not :data:`PPC_INSIDE`, ``out[0]`` holds the limit of ``z`` at the
        violated bound (``-inf`` for :data:`PPC_BELOW`, ``+inf`` for :data:`PPC_ABOVE`),
        ``out[1] = +inf`` and ``out[2]`` the (non-positive) margin; for :data:`PPC_INVALID` all
        three are NaN.

    Returns
    -------
    int
        :data:`PPC_INSIDE` (0) strictly inside; :data:`PPC_BELOW` (1) on or below the lower
        bound; :data:`PPC_ABOVE` (2) on or above the upper bound; :data:`PPC_INVALID` (3) for
        non-finite ``e`` or ``ς``, ``ς <= 0`` or ``M̄ <= M``.
    """
    if not (math.isfinite(e) and math.isfinite(rho) and rho > 0.0 and M_hi > M_lo):
        out[0] = math.nan
        out[1] = math.nan
        out[2] = math.nan
        return PPC_INVALID
    lower, upper = ppc_margins(e, rho, M_lo, M_hi)
    out[2] = min(lower, upper)
    if lower <= 0.0:
        out[0] = -math.inf
        out[1] = math.inf
        return PPC_BELOW
    if upper <= 0.0:
        out[0] = math.inf
        out[1] = math.inf
        return PPC_ABOVE
    # P2 eq. 9, with numerator and denominator multiplied by ς > 0 (one log of the quotient)
    out[0] = math.log(lower / upper)
    out[1] = ppc_r(e, rho, M_lo, M_hi)
    return PPC_INSIDE


def validate_ppc(rho0: float, rho_inf: float, l: float, delta: float) -> None:
    """Check the prescribed-performance parameters of P2 eqs. 4-6.

    Parameters
    ----------
    rho0 : float
        ``ς_0``; finite and > ``rho_inf``.
    rho_inf : float
        ``ς_∞``; finite and > 0.
    l : float
        Decay rate; finite and > 0.
    delta : float
        Overshoot fraction ``δ``; 0 < δ < 1.

    Raises
    ------
    ValueError
        Naming the offending field and the allowed range.
    """
    rho0 = float(rho0)
    rho_inf = float(rho_inf)
    l = float(l)
    delta = float(delta)
    if not (math.isfinite(rho_inf) and rho_inf > 0.0):
        raise ValueError(f"ppc.rho_inf must be finite and > 0 (got {rho_inf!r})")
    if not (math.isfinite(rho0) and rho0 > rho_inf):
        raise ValueError(f"ppc.rho0 must be finite and > ppc.rho_inf = {rho_inf!r} (got {rho0!r})")
    if not (math.isfinite(l) and l > 0.0):
        raise ValueError(f"ppc.l must be finite and > 0 (got {l!r})")
    if not (0.0 < delta < 1.0):
        raise ValueError(f"ppc.delta must be in (0, 1) (got {delta!r})")
