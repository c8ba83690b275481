r"""Actuator chains: the ordered blocks between a controller output ``u`` and the plant input.

Every closed-loop family has one chain per input channel (a MIMO plant has one channel per
subsystem).  A chain applies its blocks in order to the controller output ``x`` and returns the
plant input ``v``; a chain without blocks is the identity.

Blocks
------
========================= ============================================== ====== =============
kind                      ``p`` block (floats, in this order)            memory output
========================= ============================================== ====== =============
:data:`SATURATION`        ``lo, hi``                                     0      hard clip
:data:`SMOOTH_SATURATION` ``lo, hi``                                     0      tanh model
:data:`BACKLASH`          ``c, ξ, B, mode, ode_limit, u0, v0``           2      P2 eqs. 2–3
:data:`DEAD_ZONE`         ``m_l, b_l, m_r, b_r``                         0      dead zone
:data:`RATE_LIMIT`        ``rate, y0``                                   1      rate limit
:data:`LAG`               ``T, y0``                                      1      first-order lag
========================= ============================================== ====== =============

Memory and evaluation times
---------------------------
A stateful block keeps its values at the last committed (accepted) time ``t_k``: ``[y_k, x_k]``
for the backlash (its output ``u_k`` and input ``v_k`` in P2's notation), ``[y_k]`` for the rate
limit and the lag.  At any evaluation time ``t`` of the next step (RK4 stages included), with
``h = t − t_k``, the block's output follows from that memory and its input at ``t``:

* backlash, closed form (or ``jump``): ``backlash_step(y_k, x_k, x)``, exact for an input
  moving monotonically over the step (P2 eq. 3, spec §3.9);
* backlash, ode: ``y_k`` if ``h <= 0`` else ``backlash_ode_step(y_k, x_k, x, h)``, one RK4 step of
  P2 eq. 2 with ``ẋ = (x − x_k)/h``; refused with :data:`~dynsurf.core.layout.INVALID_STEP`
  (value ``ξ|x − x_k|``) when ``ξ|x − x_k|`` is not below the block's ``ode_limit``;
* rate limit: ``y_k + min(max(x − y_k, −rate·h), rate·h)`` (``y_k`` at ``h <= 0``);
* lag ``T ẏ + y = x``, solved exactly with ``x`` held over ``[t_k, t]``:
  ``x + (y_k − x) e^{−h/T}`` (``y_k`` at ``h <= 0``).

:func:`chain_eval` writes each stateful block's *candidate* memory (what would be committed if
this evaluation is at the accepted point) into a separate array ``cand`` with the same
relative layout; the family calls :func:`chain_commit` after every accepted step, once its last
evaluation was made at the accepted point.  :func:`chain_reset` puts the memory to the blocks'
initial values.  At ``t = 0`` a family evaluates with ``h = 0`` and ``jump=True``: the backlash
then moves from its configured ``(u0, v0)`` to its first input along the closed form (an
instantaneous move has no ODE step), while the rate limit and the lag, whose outputs are
continuous, output their ``y0``.

Packed layout
-------------
* floats: each block's parameters, appended to the loop's ``p`` (:attr:`ChainLayout.p_block`,
  starting at the absolute offset given to :func:`chain_layout`);
* ints: a section of the loop's ``ip`` starting at ``io``:
  ``[n_blocks, kind_1, p_off_1, m_off_1, kind_2, p_off_2, m_off_2, …]`` (``p_off`` absolute into
  ``p``, ``m_off`` relative to the channel's memory base ``mo``), see :data:`CH_N`,
  :data:`CH_STRIDE`, :data:`B_KIND`, :data:`B_POFF`, :data:`B_MOFF`;
* memory: ``mem[mo : mo + mem_size]``; the candidate array ``cand`` uses the same relative
  layout at its own base ``co``.

The compiled functions use :data:`~dynsurf.core.hot.njit_norc`: they allocate nothing and
only index the arrays passed in.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from dynsurf.blocks.actuators import smooth_saturation
from dynsurf.blocks.hysteresis import (
    RK4_REAL_STABILITY_LIMIT,
    backlash_ode_step,
    backlash_ode_step_ok,
    backlash_ode_stiffness,
    backlash_step,
    validate_hysteresis,
)
from dynsurf.core.hot import njit_norc
from dynsurf.core.layout import INVALID_STEP, OK

__all__ = [
    "BACKLASH",
    "BLOCK_KINDS",
    "B_KIND",
    "B_MOFF",
    "B_POFF",
    "CH_N",
    "CH_STRIDE",
    "DEAD_ZONE",
    "LAG",
    "MEMORY_SIZE",
    "PARAM_SIZE",
    "RATE_LIMIT",
    "SATURATION",
    "SMOOTH_SATURATION",
    "SWITCHING_SIZE",
    "BlockSpec",
    "ChainLayout",
    "chain_commit",
    "chain_eval",
    "chain_layout",
    "chain_reset",
    "chain_switching",
    "switching_count",
]

# ---- kind codes ---------------------------------------------------------------------------
SATURATION = 1
SMOOTH_SATURATION = 2
BACKLASH = 3
DEAD_ZONE = 4
RATE_LIMIT = 5
LAG = 6

#: Block kind names accepted in :class:`BlockSpec`, with their codes.
BLOCK_KINDS: dict[str, int] = {
    "saturation": SATURATION,
    "smooth_saturation": SMOOTH_SATURATION,
    "backlash_hysteresis": BACKLASH,
    "dead_zone": DEAD_ZONE,
    "rate_limit": RATE_LIMIT,
    "lag": LAG,
}
#: Floats of each kind's parameter block.
PARAM_SIZE: dict[int, int] = {SATURATION: 2, SMOOTH_SATURATION: 2, BACKLASH: 7, DEAD_ZONE: 4,
                              RATE_LIMIT: 2, LAG: 2}
#: Memory slots of each kind.
MEMORY_SIZE: dict[int, int] = {SATURATION: 0, SMOOTH_SATURATION: 0, BACKLASH: 2, DEAD_ZONE: 0,
                               RATE_LIMIT: 1, LAG: 1}
#: Switching functions of each kind (:func:`chain_switching`: the kinks of its output).
SWITCHING_SIZE: dict[int, int] = {SATURATION: 2, SMOOTH_SATURATION: 0, BACKLASH: 0,
                                  DEAD_ZONE: 2, RATE_LIMIT: 0, LAG: 0}

# ---- ip section -----------------------------------------------------------------------------
CH_N = 0  # ip[io + CH_N]: number of blocks
CH_STRIDE = 3  # words per block, the block b (0-based) at io + 1 + CH_STRIDE*b
B_KIND = 0  # kind code
B_POFF = 1  # absolute offset of the block's parameters in p
B_MOFF = 2  # offset of the block's memory relative to the channel's base

# backlash parameter block
_BL_C, _BL_XI, _BL_B, _BL_MODE, _BL_LIMIT, _BL_U0, _BL_V0 = range(7)
_MODE_CLOSED_FORM = 0
_MODE_ODE = 1


# ---- compiled functions ---------------------------------------------------------------------
@njit_norc
def _static_block(kind: int, x: float, p, po: int) -> float:
    """Output of a block without memory (saturation, smooth saturation, dead zone) at ``x``."""
    if kind == SATURATION:
        # P1 eq. 2 with limits [lo, hi]: the comparisons of actuators.saturation, in order
        lo = p[po]
        hi = p[po + 1]
        if x >= hi:
            x = hi
        elif x <= lo:
            x = lo
    elif kind == SMOOTH_SATURATION:
        # P1 eq. 13 on each side: hi·tanh(x/hi) for x >= 0, (−lo)·tanh(x/(−lo)) below
        x = smooth_saturation(x, p[po + 1] if x >= 0.0 else -p[po])
    elif kind == DEAD_ZONE:
        # non-symmetric dead zone: m_r(x − b_r) right of b_r, m_l(x − b_l) left of b_l
        if x >= p[po + 3]:
            x = p[po + 2] * (x - p[po + 3])
        elif x <= p[po + 1]:
            x = p[po] * (x - p[po + 1])
        else:
            x = 0.0
    return x


@njit_norc
def chain_eval(x: float, h: float, jump: bool, p, ip, io: int, mem, mo: int, cand,
               co: int) -> tuple[float, int, float]:
    """Apply a channel's actuator chain to the controller output ``x``.

    Parameters
    ----------
    x : float
        Controller output (input of the first block).
    h : float
        Time elapsed since the committed memory, ``t − t_k`` (``>= 0``).
    jump : bool
        Force the closed form in backlash blocks (the instantaneous move at ``t = 0``).
    p : ndarray of float64
        Loop parameter vector (the blocks' parameters at their absolute offsets).
    ip : ndarray of int64
        Loop int array; the chain section starts at ``io``.
    io : int
        Offset of the chain section in ``ip``.
    mem : ndarray of float64
        Committed memory; the channel's at ``mem[mo:]``.
    mo : int
        Memory base of the channel.
    cand : ndarray of float64
        Receives the candidate memory at ``cand[co:]``, same relative layout as ``mem``.
    co : int
        Candidate base of the channel.

    Returns
    -------
    v : float
        Output of the last block (the plant input); on failure, the input of the failing block.
    code : int
        ``OK``, or ``INVALID_STEP`` when an ode-mode backlash step would be unstable.
    value : float
        ``0.0``, or the stiffness ``ξ|x − x_k|`` of the failing block.
    """
    nb = ip[io + CH_N]
    for b in range(nb):
        wb = io + 1 + CH_STRIDE * b
        kind = ip[wb + B_KIND]
        po = ip[wb + B_POFF]
        mb = ip[wb + B_MOFF]
        if kind == SATURATION or kind == SMOOTH_SATURATION or kind == DEAD_ZONE:
            x = _static_block(kind, x, p, po)
        elif kind == BACKLASH:
            yk = mem[mo + mb]
            xk = mem[mo + mb + 1]
            if jump or p[po + _BL_MODE] == 0.0:
                y = backlash_step(yk, xk, x, p[po + _BL_C], p[po + _BL_XI],
                                  p[po + _BL_B])  # P2 eq. 3, spec §3.9
            else:
                xi = p[po + _BL_XI]
                # spec §3.9: the explicit step is refused when ξ|x − x_k| passes RK4's limit
                # (the linear factor over a (partial) step does not depend on its length)
                if not backlash_ode_step_ok(xk, x, xi, p[po + _BL_LIMIT]):
                    return x, INVALID_STEP, backlash_ode_stiffness(xk, x, xi)
                y = yk if h <= 0.0 else backlash_ode_step(yk, xk, x, h, p[po + _BL_C], xi,
                                                          p[po + _BL_B])  # P2 eq. 2
            cand[co + mb] = y
            cand[co + mb + 1] = x
            x = y
        elif kind == RATE_LIMIT:
            yk = mem[mo + mb]
            d = p[po] * max(h, 0.0)  # at most rate·h away from y_k
            x = yk + min(max(x - yk, -d), d)
            cand[co + mb] = x
        elif kind == LAG:
            yk = mem[mo + mb]
            # T ẏ + y = x with x held over [t_k, t]: exact solution
            x = yk if h <= 0.0 else x + (yk - x) * math.exp(-h / p[po])
            cand[co + mb] = x
    return x, OK, 0.0


@njit_norc
def chain_switching(x: float, p, ip, io: int, g, go: int) -> int:
    """The switching functions of a chain of static blocks at the controller output ``x``.

    A kink of the chain's output (a saturation reaching a limit, a dead zone's edge) is a sign
    change of one of these continuous functions of the blocks' inputs: for a saturation
    ``x − lo`` and ``x − hi``, for a dead zone ``x − b_l`` and ``x − b_r``, each at that block's
    input; the smooth blocks have none.  The step loop locates these sign changes inside a step
    (``simulation.locate_kinks``, docs/performance.md "B1"), so that RK4 integrates a smooth
    right-hand side on each side.  Only chains without memory are located (the packers give
    such chains :func:`switching_count` functions, every other chain none).

    Parameters
    ----------
    x : float
        Controller output (input of the first block).
    p, ip : ndarray
        Loop parameters and ints; the chain section of ``ip`` starts at ``io``.
    io : int
        Offset of the chain section in ``ip``.
    g : ndarray of float64
        Receives the values at ``g[go:]``, two per kinked block, in chain order.
    go : int
        Offset in ``g``.

    Returns
    -------
    int
        Number of values written.
    """
    k = go
    nb = ip[io + CH_N]
    for b in range(nb):
        wb = io + 1 + CH_STRIDE * b
        kind = ip[wb + B_KIND]
        po = ip[wb + B_POFF]
        if kind == SATURATION:  # limits lo, hi
            g[k] = x - p[po]
            g[k + 1] = x - p[po + 1]
            k += 2
        elif kind == DEAD_ZONE:  # edges b_l, b_r
            g[k] = x - p[po + 1]
            g[k + 1] = x - p[po + 3]
            k += 2
        x = _static_block(kind, x, p, po)
    return k - go


def switching_count(layout: ChainLayout) -> int:
    """Number of switching functions of a chain (:func:`chain_switching`); 0 with memory."""
    if layout.mem_size > 0:
        return 0
    return sum(SWITCHING_SIZE[BLOCK_KINDS[k]] for k in layout.kinds)


@njit_norc
def _kind_memory(kind: int) -> int:
    """Memory slots of a block kind (:data:`MEMORY_SIZE` for compiled code)."""
    if kind == BACKLASH:
        return 2
    if kind == RATE_LIMIT or kind == LAG:
        return 1
    return 0


@njit_norc
def chain_commit(ip, io: int, mem, mo: int, cand, co: int) -> None:
    """Commit the candidate memory: ``mem[mo + i] = cand[co + i]`` over the chain's memory.

    Parameters
    ----------
    ip : ndarray of int64
        Loop int array; the chain section starts at ``io``.
    io : int
        Offset of the chain section in ``ip``.
    mem : ndarray of float64
        Committed memory, channel base ``mo``.
    mo : int
        Memory base of the channel.
    cand : ndarray of float64
        Candidate memory of the last evaluation, channel base ``co``.
    co : int
        Candidate base of the channel.
    """
    nb = ip[io + CH_N]
    for b in range(nb):
        wb = io + 1 + CH_STRIDE * b
        mb = ip[wb + B_MOFF]
        for i in range(_kind_memory(ip[wb + B_KIND])):
            mem[mo + mb + i] = cand[co + mb + i]


@njit_norc
def chain_reset(p, ip, io: int, mem, mo: int) -> None:
    """Put the chain's memory to the blocks' initial values.

    Backlash ``[y, x] = [u0, v0]``; rate limit and lag ``[y] = [y0]``.

    Parameters
    ----------
    p : ndarray of float64
        Loop parameter vector.
    ip : ndarray of int64
        Loop int array; the chain section starts at ``io``.
    io : int
        Offset of the chain section in ``ip``.
    mem : ndarray of float64
        Memory, channel base ``mo``.
    mo : int
        Memory base of the channel.
    """
    nb = ip[io + CH_N]
    for b in range(nb):
        wb = io + 1 + CH_STRIDE * b
        kind = ip[wb + B_KIND]
        po = ip[wb + B_POFF]
        mb = ip[wb + B_MOFF]
        if kind == BACKLASH:
            mem[mo + mb] = p[po + _BL_U0]
            mem[mo + mb + 1] = p[po + _BL_V0]
        elif kind == RATE_LIMIT or kind == LAG:
            mem[mo + mb] = p[po + 1]


# ---- Python-side packing --------------------------------------------------------------------
@dataclass(frozen=True)
class BlockSpec:
    """One block of an actuator chain, as configured.

    Parameters
    ----------
    kind : str
        One of ``"saturation"``, ``"smooth_saturation"``, ``"backlash_hysteresis"``,
        ``"dead_zone"``, ``"rate_limit"``, ``"lag"``.
    params : Mapping[str, float]
        The block's parameters by name (see :func:`chain_layout`).  The backlash ``mode`` may
        be ``"closed_form"``/``"ode"`` or ``0``/``1``.
    """

    kind: str
    params: Mapping[str, float | str] = field(default_factory=dict)


@dataclass(frozen=True)
class ChainLayout:
    """Packed form of one channel's actuator chain (see the module docstring).

    Attributes
    ----------
    name : str
        Prefix of the messages, e.g. ``"actuator"``.
    kinds : tuple of str
        Block kind names, in chain order.
    modes : tuple of str
        ``"closed_form"``/``"ode"`` for backlash blocks, ``""`` for the others.
    p_offset : int
        Absolute offset of :attr:`p_block` in the loop's ``p``.
    p_block : list of float
        Parameters of all blocks, to append to ``p`` at :attr:`p_offset`.
    p_offsets : list of int
        Absolute ``p`` offset of each block.
    ip_words : list of int
        The chain's ``ip`` section (independent of where it is placed in ``ip``).
    mem_size : int
        Memory slots of the chain (the candidate array needs the same number).
    mem0 : list of float
        Initial memory (what :func:`chain_reset` writes).
    state_names : list of str
        One name per memory slot, unique within the chain.
    ode_limits : dict of int to float
        Stability limit of each ode-mode backlash block, by block index.
    """

    name: str
    kinds: tuple[str, ...]
    modes: tuple[str, ...]
    p_offset: int
    p_block: list[float]
    p_offsets: list[int]
    ip_words: list[int]
    mem_size: int
    mem0: list[float]
    state_names: list[str]
    ode_limits: dict[int, float]

    @property
    def n_blocks(self) -> int:
        """Number of blocks."""
        return len(self.kinds)

    @property
    def p_size(self) -> int:
        """Length of :attr:`p_block`."""
        return len(self.p_block)

    def describe(self, code: int, value: float, block: int | None = None) -> str:
        """One line explaining a status returned by :func:`chain_eval`.

        Parameters
        ----------
        code : int
            The status code (``OK`` or ``INVALID_STEP``).
        value : float
            The value returned with it (the stiffness ``ξ|Δv|`` for ``INVALID_STEP``).
        block : int, optional
            Index (0-based) of the failing block when the caller knows it; otherwise it is
            inferred: the ode-mode backlash blocks whose limit ``value`` reaches.

        Returns
        -------
        str
            E.g. ``"actuator[1] (backlash_hysteresis, ode): ξ|Δv| = 3.1 is not below the RK4
            stability limit 2.785"``.
        """
        if code == OK:
            return f"{self.name}: ok"
        if code != INVALID_STEP:
            return f"{self.name}: status {code} (value {value:.6g})"
        if block is not None:
            idx = [block]
        else:
            idx = [i for i, lim in self.ode_limits.items() if not value < lim]
            idx = idx or list(self.ode_limits)
        if not idx:
            return f"{self.name}: invalid step (value {value:.6g}; no ode-mode block)"
        where = " or ".join(f"{self.name}[{i}]" for i in idx)
        lims = sorted({self.ode_limits.get(i, RK4_REAL_STABILITY_LIMIT) for i in idx})
        lim = " / ".join(f"{x:.6g}" for x in lims)
        return (f"{where} (backlash_hysteresis, ode): ξ|Δv| = {value:.6g} is not below the RK4 "
                f"stability limit {lim}; use mode closed_form (exact) or a smaller dt")


_ALLOWED: dict[str, tuple[str, ...]] = {
    "saturation": ("v_max", "v_min"),
    "smooth_saturation": ("v_max", "v_min"),
    "backlash_hysteresis": ("c", "xi", "B", "mode", "ode_limit", "u0", "v0"),
    "dead_zone": ("m_l", "b_l", "m_r", "b_r", "m", "b"),
    "rate_limit": ("rate", "y0"),
    "lag": ("T", "y0"),
}
_STATE_VARS: dict[str, tuple[str, tuple[str, ...]]] = {
    "backlash_hysteresis": ("backlash", ("u", "v")),
    "rate_limit": ("rate_limit", ("y",)),
    "lag": ("lag", ("y",)),
}


def _number(where: str, value: object) -> float:
    """``value`` as a finite float, or a one-line ``ValueError`` naming ``where``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{where} must be a finite number (got {value!r})")
    out = float(value)
    if not math.isfinite(out):
        raise ValueError(f"{where} must be a finite number (got {value!r})")
    return out


def _block_params(tag: str, kind: str, params: Mapping[str, float | str]) -> tuple[
        list[float], str]:
    """Validate one block's parameters; its packed ``p`` block and backlash mode."""
    allowed = _ALLOWED[kind]
    for key in params:
        if key not in allowed:
            raise ValueError(f"{tag}: unknown parameter {key!r} for {kind}; allowed: "
                             f"{', '.join(allowed)}")

    def get(key: str, default: float | None = None) -> float:
        if key not in params:
            if default is None:
                raise ValueError(f"{tag}.{key} is required for {kind}")
            return default
        return _number(f"{tag}.{key}", params[key])

    if kind in ("saturation", "smooth_saturation"):
        hi = get("v_max")
        if "v_min" not in params:  # symmetric limits ±v_max
            if not hi > 0.0:
                raise ValueError(f"{tag}.v_max must be > 0 (got {hi!r})")
            return [-hi, hi], ""
        lo = get("v_min")
        if kind == "smooth_saturation":  # the tanh model needs 0 strictly inside
            if not lo < 0.0:
                raise ValueError(f"{tag}.v_min must be < 0 (got {lo!r})")
            if not hi > 0.0:
                raise ValueError(f"{tag}.v_max must be > 0 (got {hi!r})")
        if not lo < hi:
            raise ValueError(f"{tag}.v_min must be < {tag}.v_max = {hi!r} (got {lo!r})")
        return [lo, hi], ""
    if kind == "backlash_hysteresis":
        c, xi, b = get("c"), get("xi"), get("B")
        try:
            validate_hysteresis(c, xi, b)
        except ValueError as err:  # same checks, named after this block
            raise ValueError(str(err).replace("hysteresis.", f"{tag}.")) from None
        mode_raw = params.get("mode", "closed_form")
        modes = {"closed_form": _MODE_CLOSED_FORM, "ode": _MODE_ODE}
        if isinstance(mode_raw, str):
            if mode_raw not in modes:
                raise ValueError(f"{tag}.mode must be 'closed_form', 'ode', 0 or 1 "
                                 f"(got {mode_raw!r})")
            mode = modes[mode_raw]
        else:
            m = _number(f"{tag}.mode", mode_raw)
            if m not in (0.0, 1.0):
                raise ValueError(f"{tag}.mode must be 'closed_form', 'ode', 0 or 1 "
                                 f"(got {mode_raw!r})")
            mode = int(m)
        limit = get("ode_limit", RK4_REAL_STABILITY_LIMIT)
        if not limit > 0.0:
            raise ValueError(f"{tag}.ode_limit must be > 0 (got {limit!r})")
        u0, v0 = get("u0", 0.0), get("v0", 0.0)
        return [c, xi, b, float(mode), limit, u0, v0], ("ode" if mode else "closed_form")
    if kind == "dead_zone":
        sym = [k for k in ("m", "b") if k in params]
        full = [k for k in ("m_l", "b_l", "m_r", "b_r") if k in params]
        if sym and full:
            raise ValueError(f"{tag}: give either m, b (symmetric) or m_l, b_l, m_r, b_r, "
                             f"not both (got {', '.join(sym + full)})")
        if sym:
            m, bb = get("m"), get("b")
            if not m > 0.0:
                raise ValueError(f"{tag}.m must be > 0 (got {m!r})")
            if not bb >= 0.0:
                raise ValueError(f"{tag}.b must be >= 0 (got {bb!r})")
            return [m, -bb, m, bb], ""
        m_l, b_l, m_r, b_r = get("m_l"), get("b_l"), get("m_r"), get("b_r")
        if not m_l > 0.0:
            raise ValueError(f"{tag}.m_l must be > 0 (got {m_l!r})")
        if not m_r > 0.0:
            raise ValueError(f"{tag}.m_r must be > 0 (got {m_r!r})")
        if not b_l <= b_r:
            raise ValueError(f"{tag}.b_l must be <= {tag}.b_r = {b_r!r} (got {b_l!r})")
        return [m_l, b_l, m_r, b_r], ""
    if kind == "rate_limit":
        rate = get("rate")
        if not rate > 0.0:
            raise ValueError(f"{tag}.rate must be > 0 (got {rate!r})")
        return [rate, get("y0", 0.0)], ""
    # lag
    t = get("T")
    if not t > 0.0:
        raise ValueError(f"{tag}.T must be > 0 (got {t!r})")
    return [t, get("y0", 0.0)], ""


def chain_layout(blocks: Sequence[BlockSpec], p_offset: int,
                 name: str = "actuator") -> ChainLayout:
    """Validate and pack one channel's actuator chain.

    Parameters
    ----------
    blocks : sequence of BlockSpec
        The blocks in order, from the controller output to the plant input.  Parameters:

        * ``saturation``: ``v_max`` (> 0; limits ``±v_max``), or ``v_min`` and ``v_max``
          (``v_min < v_max``);
        * ``smooth_saturation``: ``v_max`` (> 0), or ``v_min < 0 < v_max``;
        * ``backlash_hysteresis``: ``c`` (> 0), ``xi`` (> 0), ``B`` (< c), ``mode``
          (``"closed_form"`` (default) or ``"ode"``, also ``0``/``1``), ``ode_limit`` (> 0,
          default :data:`~dynsurf.blocks.hysteresis.RK4_REAL_STABILITY_LIMIT`), ``u0``, ``v0``
          (default 0);
        * ``dead_zone``: ``m_l, b_l, m_r, b_r`` (slopes > 0, ``b_l <= b_r``), or ``m`` (> 0)
          and ``b`` (>= 0) for ``m_l = m_r = m``, ``b_l = −b``, ``b_r = b``;
        * ``rate_limit``: ``rate`` (> 0), ``y0`` (default 0);
        * ``lag``: ``T`` (> 0), ``y0`` (default 0).

        Every value must be a finite number.
    p_offset : int
        Absolute offset in the loop's ``p`` where :attr:`ChainLayout.p_block` will be placed.
    name : str, optional
        Prefix of the messages (``"actuator"``; a MIMO family may pass e.g.
        ``"subsystems[1].actuator"``).

    Returns
    -------
    ChainLayout

    Raises
    ------
    ValueError
        One line naming the block (``name[i]``, 0-based), the field and the allowed range; or
        an unknown kind or parameter name, listing the allowed ones.
    """
    p_offset = int(p_offset)
    if p_offset < 0:
        raise ValueError(f"{name}: p_offset must be >= 0 (got {p_offset!r})")
    p_block: list[float] = []
    p_offsets: list[int] = []
    ip_words: list[int] = [len(blocks)]
    mem0: list[float] = []
    kinds: list[str] = []
    modes: list[str] = []
    ode_limits: dict[int, float] = {}
    for i, spec in enumerate(blocks):
        tag = f"{name}[{i}]"
        kind = spec.kind
        if kind not in BLOCK_KINDS:
            raise ValueError(f"{tag}.kind must be one of {', '.join(BLOCK_KINDS)} "
                             f"(got {kind!r})")
        code = BLOCK_KINDS[kind]
        pb, mode = _block_params(tag, kind, spec.params)
        assert len(pb) == PARAM_SIZE[code]
        po = p_offset + len(p_block)
        ip_words += [code, po, len(mem0)]
        p_offsets.append(po)
        p_block += pb
        if code == BACKLASH:
            mem0 += [pb[_BL_U0], pb[_BL_V0]]
            if mode == "ode":
                ode_limits[i] = pb[_BL_LIMIT]
        elif code in (RATE_LIMIT, LAG):
            mem0.append(pb[1])
        kinds.append(kind)
        modes.append(mode)
    counts = {k: kinds.count(k) for k in kinds}
    seen: dict[str, int] = {}
    state_names: list[str] = []
    for kind in kinds:
        if kind not in _STATE_VARS:
            continue
        prefix, variables = _STATE_VARS[kind]
        seen[kind] = seen.get(kind, 0) + 1
        if counts[kind] > 1:
            prefix = f"{prefix}{seen[kind]}"
        state_names += [f"{prefix}_{v}" for v in variables]
    assert len(state_names) == len(mem0)
    return ChainLayout(name=name, kinds=tuple(kinds), modes=tuple(modes), p_offset=p_offset,
                       p_block=p_block, p_offsets=p_offsets, ip_words=ip_words,
                       mem_size=len(mem0), mem0=mem0, state_names=state_names,
                       ode_limits=ode_limits)
