"""Gaussian RBF networks of P2 (Liu, Wang, Zhang 2016), Lemma 1 / eq. 10 (spec §3.4, §3.6).

The basis shape is not printed in P2. Spec §3.4 [I] uses the Gaussian

    θ_k(x) = exp(-‖x - ν_k‖² / π²)          (width π, a symbol, not 3.14159)

and asks to expose the variant with ``2π²`` in the denominator. The centre layout is not
printed either; spec §3.6 / §3.7 item 12 [I] uses a *diagonal lattice* (node k's centre is
``lo + k (hi - lo)/(N - 1)`` in every coordinate at once) and asks to expose the layout; a full
tensor grid is offered as the alternative.

The hot functions are jitted and allocation-free: :func:`rbf_basis` evaluates eq. 10 node by
node (any layout); :func:`rbf_basis_lattice` gives the same values for centres on a line (the
diagonal lattice) with three ``exp`` per network, by recurring over the nodes from the one
nearest to the input (its constants come from :func:`lattice_block`, at set-up). Both use
:func:`gaussian`, the one implementation of the basis function. The centre builders are plain
numpy, run once at set-up.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Sequence

import numpy as np
from numba import njit

from dynsurf.core.hot import njit_norc

__all__ = [
    "LAYOUTS",
    "diagonal_lattice",
    "gaussian",
    "lattice_block",
    "lattice_step",
    "make_centres",
    "rbf_basis",
    "rbf_basis_at",
    "rbf_basis_lattice",
    "rbf_basis_lattice_at",
    "rbf_denominator",
    "tensor_grid",
    "validate_rbf",
]

#: Centre layouts understood by :func:`make_centres`.
LAYOUTS = ("diagonal", "tensor")


@njit_norc
def rbf_denominator(width, two_sigma_sq):
    """Denominator of the Gaussian exponent: ``π²``, or ``2π²`` with ``two_sigma_sq``.

    Parameters
    ----------
    width : float
        Width ``π`` (> 0).
    two_sigma_sq : bool
        Whether the denominator is ``2π²`` (spec §3.4: "some authors use 2π²").

    Returns
    -------
    float
        ``π²`` or ``2π²``.
    """
    denom = width * width
    if two_sigma_sq:
        denom = 2.0 * denom
    return denom


@njit_norc
def gaussian(d2, denom):
    """The Gaussian of P2 eq. 10 at squared distance ``d2``: ``exp(-d2/denom)``.

    This is the one implementation of the basis function; :func:`rbf_basis` applies it to
    every node and :func:`rbf_basis_lattice` to one node and to the node-to-node ratios it
    derives from it.

    Parameters
    ----------
    d2 : float
        Squared distance ``‖x - ν‖²`` (or, for the lattice ratios, a difference of them).
    denom : float
        :func:`rbf_denominator`.

    Returns
    -------
    float
        ``exp(-d2/denom)``.
    """
    return math.exp(-d2 / denom)  # P2 eq. 10 basis, spec §3.4 [I]


@njit_norc
def rbf_basis_at(x, xo, centres, co, n_nodes, n_inputs, denom, out, oo):
    """:func:`rbf_basis` over flat arrays at offsets (the closed loop's form, no reshaping).

    Parameters
    ----------
    x : numpy.ndarray
        The input is ``x[xo : xo + n_inputs]``.
    xo : int
        Offset of the input.
    centres : numpy.ndarray
        Row-major centres ``ν_k`` at ``centres[co : co + n_nodes * n_inputs]``.
    co : int
        Offset of the centres.
    n_nodes, n_inputs : int
        Network size.
    denom : float
        :func:`rbf_denominator`.
    out : numpy.ndarray
        Receives ``θ`` at ``out[oo : oo + n_nodes]``.
    oo : int
        Offset of the output.

    Returns
    -------
    None
    """
    for k in range(n_nodes):
        d2 = 0.0
        ck = co + k * n_inputs
        for i in range(n_inputs):
            diff = x[xo + i] - centres[ck + i]
            d2 += diff * diff
        out[oo + k] = gaussian(d2, denom)  # P2 eq. 10


@njit(cache=True)
def rbf_basis(x, centres, width, two_sigma_sq, out):
    """Evaluate the Gaussian basis vector at one input, node by node (any layout).

    Parameters
    ----------
    x : numpy.ndarray
        float64 input, shape ``(n_inputs,)`` (a longer array may be passed: only the first
        ``n_inputs`` entries are read).
    centres : numpy.ndarray
        C-contiguous float64 centres ``ν_k``, shape ``(n_nodes, n_inputs)``.
    width : float
        Width ``π`` (> 0).
    two_sigma_sq : bool
        If False, the denominator is ``π²``; if True, ``2π²`` (which halves the exponent).
    out : numpy.ndarray
        float64 array of shape ``(n_nodes,)``, written in place.

    Returns
    -------
    None
        ``out[k] = exp(-‖x - ν_k‖² / π²)`` (or ``/ (2π²)``).
    """
    n_nodes, n_inputs = centres.shape
    rbf_basis_at(x, 0, centres.reshape(n_nodes * n_inputs), 0, n_nodes, n_inputs,
                 rbf_denominator(width, two_sigma_sq), out, 0)


#: Entries of a lattice block after the ``dim`` step components (:func:`lattice_block`).
LAT_C = 0  # C = ‖h‖²
LAT_INV_C = 1  # 1/C
LAT_KAPPA = 2  # κ = exp(-2C/denom)
LAT_EXTRA = 3


def lattice_step(centres: np.ndarray, rtol: float = 1e-12) -> np.ndarray | None:
    """The step ``h`` if the centres lie on a line lattice ``ν_k = ν_0 + k h``, else None.

    Parameters
    ----------
    centres : numpy.ndarray
        float64 centres, shape ``(n_nodes, dim)``.
    rtol : float
        Tolerance, relative to the size of the box, for ``ν_k = ν_0 + k h`` in every
        coordinate (the builders round each centre on its own).

    Returns
    -------
    numpy.ndarray or None
        ``h = (ν_{N-1} - ν_0)/(N - 1)``, shape ``(dim,)``; None for a single node, a zero step
        or centres off the line (e.g. a tensor grid in more than one dimension).
    """
    c = np.asarray(centres, dtype=np.float64)
    n = c.shape[0]
    if c.ndim != 2 or n < 2:
        return None
    h = (c[-1] - c[0]) / (n - 1)
    if not np.any(h != 0.0):
        return None
    k = np.arange(n, dtype=np.float64)[:, None]
    scale = max(float(np.max(np.abs(c))), float(np.max(np.abs(h))) * (n - 1))
    if float(np.max(np.abs(c - (c[0] + k * h)))) > rtol * scale:
        return None
    return h


def lattice_block(centres: np.ndarray, width: float, two_sigma_sq: bool) -> np.ndarray | None:
    """Pack-time constants of :func:`rbf_basis_lattice`, or None if it does not apply.

    Parameters
    ----------
    centres : numpy.ndarray
        float64 centres, shape ``(n_nodes, dim)``.
    width : float
        Width ``π`` (> 0).
    two_sigma_sq : bool
        Denominator ``2π²`` instead of ``π²``.

    Returns
    -------
    numpy.ndarray or None
        ``[h_1, …, h_dim, C, 1/C, κ]`` with ``h`` from :func:`lattice_step`, ``C = ‖h‖²`` and
        ``κ = exp(-2C/denom)`` (from :func:`gaussian`); None when the centres are not a line
        lattice (use :func:`rbf_basis`).
    """
    h = lattice_step(centres)
    if h is None:
        return None
    big_c = float(np.dot(h, h))
    kappa = gaussian(2.0 * big_c, rbf_denominator(float(width), bool(two_sigma_sq)))
    return np.concatenate([h, [big_c, 1.0 / big_c, kappa]])


@njit_norc
def rbf_basis_lattice_at(x, xo, centres, co, n_nodes, n_inputs, lat, lo, denom, out, oo):
    """:func:`rbf_basis_lattice` over flat arrays at offsets (the closed loop's form).

    Parameters
    ----------
    x : numpy.ndarray
        The input is ``x[xo : xo + n_inputs]``.
    xo : int
        Offset of the input.
    centres : numpy.ndarray
        Row-major centres at ``centres[co : co + n_nodes * n_inputs]``, on a line lattice.
    co : int
        Offset of the centres.
    n_nodes, n_inputs : int
        Network size.
    lat : numpy.ndarray
        :func:`lattice_block` at ``lat[lo : lo + n_inputs + 3]``.
    lo : int
        Offset of the lattice block.
    denom : float
        :func:`rbf_denominator` (the one ``κ`` was computed with).
    out : numpy.ndarray
        Receives ``θ`` at ``out[oo : oo + n_nodes]``.
    oo : int
        Offset of the output.

    Returns
    -------
    None
    """
    big_c = lat[lo + n_inputs + LAT_C]
    kappa = lat[lo + n_inputs + LAT_KAPPA]
    proj = 0.0
    for i in range(n_inputs):
        proj += lat[lo + i] * (x[xo + i] - centres[co + i])
    kf = proj * lat[lo + n_inputs + LAT_INV_C]  # position of the peak in node units
    if not kf > 0.0:  # also NaN: every value below is NaN then, as in the direct formula
        k0 = 0
    elif kf >= n_nodes - 1:
        k0 = n_nodes - 1
    else:
        k0 = int(kf + 0.5)
    d0 = 0.0
    b = 0.0
    c0 = co + k0 * n_inputs
    for i in range(n_inputs):
        diff = x[xo + i] - centres[c0 + i]
        d0 += diff * diff
        b += lat[lo + i] * diff
    th0 = gaussian(d0, denom)  # P2 eq. 10 at node k0
    out[oo + k0] = th0
    th = th0
    q = gaussian(big_c - 2.0 * b, denom)  # θ_{k0+1}/θ_{k0}: exponent difference d(k0+1) − d(k0)
    for k in range(k0 + 1, n_nodes):
        th *= q
        out[oo + k] = th
        q *= kappa  # consecutive exponent differences differ by 2C: ratios by κ
    th = th0
    q = gaussian(big_c + 2.0 * b, denom)  # θ_{k0-1}/θ_{k0}
    for k in range(k0 - 1, -1, -1):
        th *= q
        out[oo + k] = th
        q *= kappa


@njit(cache=True)
def rbf_basis_lattice(x, centres, lat, width, two_sigma_sq, out):
    """The basis of :func:`rbf_basis` for centres on a line lattice, with three ``exp``.

    For the diagonal lattice of spec §3.6 (``ν_k = ν_0 + k h`` in every coordinate at once)
    the exponent of P2 eq. 10 is a quadratic in the node index. With ``k0`` the node nearest
    to its minimum, ``δ = x - ν_{k0}``, ``d0 = ‖δ‖²``, ``b = hᵀδ`` and ``C = ‖h‖²``:

    * ``‖x - ν_{k0+m}‖² = d0 - 2 m b + m² C``, hence
    * ``θ_{k0+m+1} = θ_{k0+m} q_m`` with ``q_0 = exp(-(C - 2b)/π²)`` and ``q_{m+1} = q_m κ``,
      ``κ = exp(-2C/π²)``;
    * ``θ_{k0-m-1} = θ_{k0-m} p_m`` with ``p_0 = exp(-(C + 2b)/π²)`` and ``p_{m+1} = p_m κ``.

    ``θ_{k0}``, ``q_0`` and ``p_0`` are :func:`gaussian` of the corresponding exponent, ``κ``
    comes precomputed (:func:`lattice_block`). ``k0 = clip(round(h·(x - ν_0)/C))`` makes
    ``|b| <= C/2`` unless clipped, so every ratio is ``<= 1``: the values fall away from
    ``k0`` and nothing overflows; far from the lattice they underflow to 0 as the direct
    formula does. The result equals :func:`rbf_basis` up to rounding (a few 1e-14 relative
    where θ is not tiny, tested).

    Parameters
    ----------
    x : numpy.ndarray
        float64 input; the first ``n_inputs`` entries are read.
    centres : numpy.ndarray
        C-contiguous float64 centres, shape ``(n_nodes, n_inputs)``, on a line lattice.
    lat : numpy.ndarray
        :func:`lattice_block` of these centres, width and denominator flag.
    width : float
        Width ``π`` (> 0).
    two_sigma_sq : bool
        Denominator ``2π²`` instead of ``π²`` (must match ``lat``).
    out : numpy.ndarray
        float64 array of shape ``(n_nodes,)``, written in place.

    Returns
    -------
    None
    """
    n_nodes, n_inputs = centres.shape
    rbf_basis_lattice_at(x, 0, centres.reshape(n_nodes * n_inputs), 0, n_nodes, n_inputs, lat,
                         0, rbf_denominator(width, two_sigma_sq), out, 0)


def _as_box(lo: float | Sequence[float], hi: float | Sequence[float]) -> tuple[np.ndarray, ...]:
    """Validate a box and return ``(lo, hi)`` as 1-D float64 arrays.

    Parameters
    ----------
    lo, hi : float or sequence of float
        Lower and upper corners; a scalar means a 1-D box.

    Returns
    -------
    tuple of numpy.ndarray
        ``(lo, hi)``, each of shape ``(dim,)``.

    Raises
    ------
    ValueError
        If the shapes differ, are not 1-D or empty, a value is not finite, or ``lo >= hi`` in
        some coordinate.
    """
    lo_a = np.atleast_1d(np.asarray(lo, dtype=np.float64))
    hi_a = np.atleast_1d(np.asarray(hi, dtype=np.float64))
    if lo_a.ndim != 1 or hi_a.ndim != 1 or lo_a.size == 0:
        raise ValueError(
            f"rbf.lo and rbf.hi must be scalars or non-empty 1-D sequences "
            f"(got shapes {lo_a.shape} and {hi_a.shape})"
        )
    if lo_a.shape != hi_a.shape:
        raise ValueError(
            f"rbf.lo and rbf.hi must have the same number of coordinates "
            f"(got {lo_a.size} and {hi_a.size})"
        )
    if not (np.all(np.isfinite(lo_a)) and np.all(np.isfinite(hi_a))):
        raise ValueError(f"rbf.lo and rbf.hi must be finite (got lo={lo_a!r}, hi={hi_a!r})")
    bad = np.flatnonzero(lo_a >= hi_a)
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"rbf.lo must be < rbf.hi in every coordinate "
            f"(coordinate {i}: lo={lo_a[i]!r}, hi={hi_a[i]!r})"
        )
    return lo_a, hi_a


def _count(value: object, field: str) -> int:
    """Return ``value`` as an int >= 1, or raise ValueError naming ``field``."""
    if isinstance(value, bool):
        raise ValueError(f"{field} must be an integer >= 1 (got {value!r})")
    try:
        n = operator.index(value)
    except TypeError:
        raise ValueError(f"{field} must be an integer >= 1 (got {value!r})") from None
    if n < 1:
        raise ValueError(f"{field} must be an integer >= 1 (got {n!r})")
    return n


def _spaced(lo: np.ndarray, hi: np.ndarray, n: int) -> np.ndarray:
    """``n`` evenly spaced values per coordinate, shape ``(n, dim)``; ``n = 1`` gives the midpoint.

    Parameters
    ----------
    lo, hi : numpy.ndarray
        Box corners, shape ``(dim,)``.
    n : int
        Number of points (>= 1).

    Returns
    -------
    numpy.ndarray
        Row ``k`` is ``lo + k (hi - lo)/(n - 1)``, ``k = 0..n-1`` (spec §3.6), or
        ``(lo + hi)/2`` when ``n = 1``.
    """
    if n == 1:
        return ((lo + hi) / 2.0)[None, :]
    k = np.arange(n, dtype=np.float64)[:, None]
    return lo[None, :] + k * ((hi - lo) / (n - 1))[None, :]  # spec §3.6: lo + k(hi-lo)/(N-1)


def diagonal_lattice(
    lo: float | Sequence[float], hi: float | Sequence[float], n_nodes: int
) -> np.ndarray:
    """Centres evenly spaced along the diagonal of a box (spec §3.6 [I]).

    Parameters
    ----------
    lo, hi : float or sequence of float
        Box corners (``lo < hi`` in every coordinate).
    n_nodes : int
        Number of nodes ``N >= 1``.

    Returns
    -------
    numpy.ndarray
        C-contiguous float64 array, shape ``(N, dim)``; row ``k`` (``k = 0..N-1``) is
        ``lo + k (hi - lo)/(N - 1)`` in every coordinate at once. For ``N = 1`` the single
        centre is the box midpoint (the formula is undefined there).

    Raises
    ------
    ValueError
        On a bad box or ``n_nodes < 1``.
    """
    lo_a, hi_a = _as_box(lo, hi)
    n = _count(n_nodes, "rbf.n_nodes")
    return np.ascontiguousarray(_spaced(lo_a, hi_a, n))


def tensor_grid(
    lo: float | Sequence[float], hi: float | Sequence[float], per_dim: int | Sequence[int]
) -> np.ndarray:
    """Full tensor-product grid of centres in a box.

    Parameters
    ----------
    lo, hi : float or sequence of float
        Box corners (``lo < hi`` in every coordinate).
    per_dim : int or sequence of int
        Points per coordinate (each >= 1); an int applies to every coordinate.

    Returns
    -------
    numpy.ndarray
        C-contiguous float64 array of shape ``(prod(per_dim), dim)``. Coordinate ``i`` takes
        the values ``lo_i + k (hi_i - lo_i)/(p_i - 1)`` (the midpoint if ``p_i = 1``); rows are
        in C order (the last coordinate varies fastest).

    Raises
    ------
    ValueError
        On a bad box, a count < 1, or a ``per_dim`` sequence whose length differs from the box
        dimension.
    """
    lo_a, hi_a = _as_box(lo, hi)
    dim = lo_a.size
    if isinstance(per_dim, Sequence | np.ndarray):
        counts = [_count(p, "rbf.per_dim") for p in per_dim]
        if len(counts) != dim:
            raise ValueError(
                f"rbf.per_dim must have one entry per coordinate ({dim}) (got {len(counts)})"
            )
    else:
        counts = [_count(per_dim, "rbf.per_dim")] * dim
    axes = [_spaced(lo_a[i : i + 1], hi_a[i : i + 1], counts[i])[:, 0] for i in range(dim)]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.ascontiguousarray(np.stack([m.ravel() for m in mesh], axis=1))


def make_centres(
    layout: str,
    lo: float | Sequence[float],
    hi: float | Sequence[float],
    n_nodes: int | None = None,
    per_dim: int | Sequence[int] | None = None,
) -> np.ndarray:
    """Build RBF centres for a named layout.

    Parameters
    ----------
    layout : {"diagonal", "tensor"}
        ``"diagonal"``: :func:`diagonal_lattice` with ``n_nodes`` (required; ``per_dim`` must
        be None). ``"tensor"``: :func:`tensor_grid` with ``per_dim``; if ``per_dim`` is None,
        ``n_nodes`` must be an exact ``dim``-th power ``p**dim`` and ``p`` points are used per
        coordinate; if both are given, ``n_nodes`` must equal ``prod(per_dim)``.
    lo, hi : float or sequence of float
        Box corners.
    n_nodes : int, optional
        Number of nodes.
    per_dim : int or sequence of int, optional
        Tensor points per coordinate.

    Returns
    -------
    numpy.ndarray
        C-contiguous float64 centres, shape ``(n_nodes, dim)``.

    Raises
    ------
    ValueError
        On an unknown layout, a bad box or count, or inconsistent ``n_nodes`` / ``per_dim``.
    """
    if layout not in LAYOUTS:
        raise ValueError(f"rbf.layout must be one of {LAYOUTS} (got {layout!r})")
    if layout == "diagonal":
        if per_dim is not None:
            raise ValueError("rbf.per_dim applies only to layout 'tensor'; give rbf.n_nodes")
        if n_nodes is None:
            raise ValueError("rbf.n_nodes is required for layout 'diagonal' (integer >= 1)")
        return diagonal_lattice(lo, hi, n_nodes)
    lo_a, hi_a = _as_box(lo, hi)
    dim = lo_a.size
    if per_dim is None:
        if n_nodes is None:
            raise ValueError("layout 'tensor' needs rbf.per_dim (or rbf.n_nodes = p**dim)")
        n = _count(n_nodes, "rbf.n_nodes")
        p = round(n ** (1.0 / dim))
        if p**dim != n:
            raise ValueError(
                f"rbf.n_nodes must be a perfect power p**{dim} for layout 'tensor' in {dim}-D "
                f"(got {n}); give rbf.per_dim instead"
            )
        per_dim = p
    centres = tensor_grid(lo_a, hi_a, per_dim)
    if n_nodes is not None and _count(n_nodes, "rbf.n_nodes") != centres.shape[0]:
        raise ValueError(
            f"rbf.n_nodes must equal prod(rbf.per_dim) = {centres.shape[0]} for layout "
            f"'tensor' (got {n_nodes!r})"
        )
    return centres


def validate_rbf(centres: np.ndarray, width: float) -> None:
    """Check arguments destined for :func:`rbf_basis`.

    Parameters
    ----------
    centres : numpy.ndarray
        Must be a C-contiguous float64 2-D array with at least one row and column, all finite.
    width : float
        Must be finite and > 0.

    Raises
    ------
    ValueError
        Naming the offending field and the requirement.
    """
    if not isinstance(centres, np.ndarray) or centres.dtype != np.float64 or centres.ndim != 2:
        raise ValueError(
            "rbf.centres must be a 2-D float64 numpy array of shape (n_nodes, n_inputs)"
        )
    if not centres.flags.c_contiguous:
        raise ValueError("rbf.centres must be C-contiguous (use numpy.ascontiguousarray)")
    if centres.shape[0] < 1 or centres.shape[1] < 1:
        raise ValueError(f"rbf.centres must have >= 1 node and >= 1 input (got {centres.shape})")
    if not np.all(np.isfinite(centres)):
        raise ValueError("rbf.centres must be finite")
    w = float(width)
    if not (math.isfinite(w) and w > 0.0):
        raise ValueError(f"rbf.width must be finite and > 0 (got {w!r})")
