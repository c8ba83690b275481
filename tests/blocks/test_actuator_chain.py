"""Tests of the actuator chains (blocks/actuator_chain.py): blocks, memory, packing, validation.

Closed forms are written here independently of the module; the saturations and the backlash
must match the existing blocks (P1 eqs. 2, 13; P2 eqs. 2-3) bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from dynsurf.blocks.actuator_chain import (
    BACKLASH,
    BLOCK_KINDS,
    CH_STRIDE,
    DEAD_ZONE,
    LAG,
    RATE_LIMIT,
    SATURATION,
    SMOOTH_SATURATION,
    BlockSpec,
    chain_commit,
    chain_eval,
    chain_layout,
    chain_reset,
)
from dynsurf.blocks.actuators import saturation, smooth_saturation
from dynsurf.blocks.hysteresis import (
    RK4_REAL_STABILITY_LIMIT,
    backlash_ode_step,
    backlash_step,
)
from dynsurf.core.layout import INVALID_STEP, OK

# P2 simulation values (spec §3.6)
C, XI, B = 3.1635, 5.0, 0.345

# non-zero bases everywhere, so that a wrong offset shows
P_PAD, IO, MO, CO = 5, 3, 2, 4


class Chain:
    """A chain packed into padded loop arrays, driven through the compiled functions."""

    def __init__(self, *blocks: BlockSpec) -> None:
        self.layout = chain_layout(list(blocks), P_PAD)
        lay = self.layout
        self.p = np.full(P_PAD + lay.p_size + 3, np.nan)
        self.p[P_PAD : P_PAD + lay.p_size] = lay.p_block
        self.ip = np.full(IO + len(lay.ip_words) + 2, -7, dtype=np.int64)
        self.ip[IO : IO + len(lay.ip_words)] = lay.ip_words
        self.mem = np.full(MO + lay.mem_size + 2, -99.0)
        self.cand = np.full(CO + lay.mem_size + 2, -99.0)
        self.reset()

    def reset(self) -> None:
        chain_reset(self.p, self.ip, IO, self.mem, MO)

    def eval(self, x: float, h: float = 0.0, jump: bool = False) -> tuple[float, int, float]:
        return chain_eval(x, h, jump, self.p, self.ip, IO, self.mem, MO, self.cand, CO)

    def __call__(self, x: float, h: float = 0.0, jump: bool = False) -> float:
        v, code, _ = self.eval(x, h, jump)
        assert code == OK
        return v

    def commit(self) -> None:
        chain_commit(self.ip, IO, self.mem, MO, self.cand, CO)

    @property
    def memory(self) -> list[float]:
        return list(self.mem[MO : MO + self.layout.mem_size])

    @property
    def candidate(self) -> list[float]:
        return list(self.cand[CO : CO + self.layout.mem_size])


def sat(**kw: float) -> BlockSpec:
    return BlockSpec("saturation", kw)


def smooth(**kw: float) -> BlockSpec:
    return BlockSpec("smooth_saturation", kw)


def backlash(**kw: float | str) -> BlockSpec:
    return BlockSpec("backlash_hysteresis", {"c": C, "xi": XI, "B": B, **kw})


def dead(**kw: float) -> BlockSpec:
    return BlockSpec("dead_zone", kw)


def rate(**kw: float) -> BlockSpec:
    return BlockSpec("rate_limit", kw)


def lag(**kw: float) -> BlockSpec:
    return BlockSpec("lag", kw)


XS = [-1e6, -7.5, -2.0, -2.0 + 1e-15, -1.999999, -0.3, -0.0, 0.0, 1e-300, 0.3, 1.9999999,
      2.0 - 4e-16, 2.0, 2.0 + 4e-16, 3.0, 1e6, math.inf, -math.inf]


# ---- saturations (P1 eqs. 2, 13) -------------------------------------------------------------
def test_saturation_symmetric_bit_identical():
    ch = Chain(sat(v_max=2.0))
    for x in XS:
        assert ch(x) == saturation(x, 2.0)
        assert math.copysign(1.0, ch(x)) == math.copysign(1.0, saturation(x, 2.0))
    assert math.isnan(ch(math.nan)) and math.isnan(saturation(math.nan, 2.0))


def test_saturation_asymmetric_limits():
    ch = Chain(sat(v_min=-0.5, v_max=3.0))
    assert ch(-10.0) == -0.5
    assert ch(-0.5) == -0.5
    assert ch(-0.4) == -0.4
    assert ch(2.9) == 2.9
    assert ch(3.0) == 3.0
    assert ch(7.0) == 3.0
    # both limits on the same side of zero are allowed for the hard clip
    ch = Chain(sat(v_min=1.0, v_max=2.0))
    assert [ch(x) for x in (0.0, 1.5, 9.0)] == [1.0, 1.5, 2.0]


def test_smooth_saturation_symmetric_bit_identical():
    ch = Chain(smooth(v_max=2.0))
    for x in XS:
        assert ch(x) == smooth_saturation(x, 2.0)


def test_smooth_saturation_asymmetric_each_side():
    lo, hi = -0.5, 3.0
    ch = Chain(smooth(v_min=lo, v_max=hi))
    for x in (0.0, 0.2, 1.0, 4.0, 50.0):
        assert ch(x) == pytest.approx(hi * math.tanh(x / hi), rel=1e-15, abs=0.0)
    for x in (-1e-3, -0.2, -1.0, -50.0):
        assert ch(x) == pytest.approx(0.5 * math.tanh(x / 0.5), rel=1e-15, abs=0.0)
    assert ch(1e3) == pytest.approx(hi) and ch(-1e3) == pytest.approx(lo)
    # slope 1 at the origin from both sides (the model's point of P1 eq. 13)
    assert ch(1e-9) == pytest.approx(1e-9, rel=1e-12)
    assert ch(-1e-9) == pytest.approx(-1e-9, rel=1e-12)


# ---- dead zone ------------------------------------------------------------------------------
def test_dead_zone_both_sides_and_inside():
    ch = Chain(dead(m_l=2.0, b_l=-0.5, m_r=3.0, b_r=0.25))
    assert ch(1.25) == pytest.approx(3.0 * (1.25 - 0.25), abs=1e-15)  # 3.0
    assert ch(0.25) == 0.0
    assert ch(-0.5) == 0.0
    assert ch(-1.5) == pytest.approx(2.0 * (-1.5 + 0.5), abs=1e-15)  # -2.0
    for x in (-0.49, -0.1, 0.0, 0.1, 0.24):
        assert ch(x) == 0.0
    # just outside the breakpoints: already on the slopes (continuous at b_l, b_r)
    for x in (0.25 + 1e-13, 0.25 + 1e-6):
        assert ch(x) == 3.0 * (x - 0.25) > 0.0
    for x in (-0.5 - 1e-13, -0.5 - 1e-6):
        assert ch(x) == 2.0 * (x + 0.5) < 0.0


def test_dead_zone_symmetric_shorthand():
    a = Chain(dead(m=1.5, b=0.2))
    b = Chain(dead(m_l=1.5, b_l=-0.2, m_r=1.5, b_r=0.2))
    assert a.layout.p_block == b.layout.p_block == [1.5, -0.2, 1.5, 0.2]
    for x in (-3.0, -0.2, 0.0, 0.1, 0.2, 0.7, 5.0):
        assert a(x) == b(x)
    assert a(1.2) == pytest.approx(1.5, abs=1e-15)
    assert a(-1.2) == pytest.approx(-1.5, abs=1e-15)
    # b = 0: a pure gain
    assert Chain(dead(m=2.0, b=0.0))(-0.75) == -1.5


# ---- rate limit -----------------------------------------------------------------------------
def test_rate_limit_moves_at_most_rate_h():
    ch = Chain(rate(rate=2.0, y0=1.0))
    assert ch(5.0, 0.1) == pytest.approx(1.2, abs=1e-15)
    assert ch(-5.0, 0.1) == pytest.approx(0.8, abs=1e-15)
    assert ch(1.05, 0.1) == 1.05  # within reach: followed exactly
    assert ch(5.0, 0.0) == 1.0  # h = 0: stays at y_k
    assert ch(-5.0, 0.0) == 1.0


def test_rate_limit_reaches_constant_input_and_stays():
    ch = Chain(rate(rate=0.5, y0=0.0))
    h = 0.1
    ys = []
    for _ in range(30):
        ys.append(ch(1.0, h))
        ch.commit()
    # ramps at 0.05 per step up to 1.0 (20 steps), then stays exactly there
    for k, y in enumerate(ys[:19]):
        assert y == pytest.approx(0.05 * (k + 1), abs=1e-14)
    assert all(y == 1.0 for y in ys[20:])
    assert max(b - a for a, b in zip(ys, ys[1:], strict=False)) <= 0.05 + 1e-15


# ---- lag ------------------------------------------------------------------------------------
def test_lag_exact_for_held_input():
    T, y0 = 0.4, -0.3
    ch = Chain(lag(T=T, y0=y0))
    for x, h in [(1.0, 0.01), (2.5, 0.3), (-4.0, 1.7)]:
        assert ch(x, h) == pytest.approx(x + (y0 - x) * math.exp(-h / T), rel=1e-15, abs=1e-16)
    assert ch(10.0, 0.0) == y0  # h = 0: the output is continuous


def test_lag_commits_equal_continuous_solution():
    T, y0, x, h = 0.5, 2.0, -1.0, 0.01
    ch = Chain(lag(T=T, y0=y0))
    worst = 0.0
    for k in range(1, 401):
        y = ch(x, h)
        ch.commit()
        worst = max(worst, abs(y - (x + (y0 - x) * math.exp(-k * h / T))))
    assert worst < 1e-14  # the exact discretisation has no step error


# ---- backlash (P2 eqs. 2-3) -----------------------------------------------------------------
def test_backlash_closed_form_bit_identical_with_commits():
    u0, v0 = 0.2, -0.1
    ch = Chain(backlash(u0=u0, v0=v0))
    assert ch.memory == [u0, v0]
    # the first move (t = 0 jump), then RK4-like stages: three evaluations per step, the
    # last at the accepted point, committed
    vs = [0.4, 0.9, 1.3, 1.2, 0.5, -0.6, -0.6, -0.2, 0.7]
    uk, vk = u0, v0
    v = vs[0]
    assert ch(v, 0.0, jump=True) == backlash_step(uk, vk, v, C, XI, B)
    ch.commit()
    uk, vk = backlash_step(uk, vk, v, C, XI, B), v
    for v in vs[1:]:
        for frac, stage in ((0.5, 0.5 * (vk + v)), (0.5, 0.4 * vk + 0.6 * v), (1.0, v)):
            got = ch(stage, 1e-2 * frac)
            assert got == backlash_step(uk, vk, stage, C, XI, B)
        ch.commit()
        uk, vk = backlash_step(uk, vk, v, C, XI, B), v
        assert ch.memory == [uk, vk]


def test_backlash_ode_mode_equals_rk4_step():
    ch = Chain(backlash(mode="ode", u0=0.1, v0=0.0))
    for v, h in [(0.05, 1e-3), (0.3, 2e-3), (-0.2, 1e-2)]:
        assert ch(v, h) == backlash_ode_step(0.1, 0.0, v, h, C, XI, B)
        assert ch.candidate == [backlash_ode_step(0.1, 0.0, v, h, C, XI, B), v]
    assert ch(0.3, 0.0) == 0.1  # h = 0: no step
    # mode given as 1 is the same block
    assert Chain(backlash(mode=1, u0=0.1)).layout.p_block == ch.layout.p_block


def test_backlash_ode_mode_invalid_step():
    limit = 1.5
    ch = Chain(backlash(mode="ode", ode_limit=limit))
    dv_ok = 0.99 * limit / XI
    assert ch.eval(dv_ok, 1e-3)[1:] == (OK, 0.0)
    for dv in (limit / XI, 1.01 * limit / XI, -2.0):  # at the limit is already refused
        _, code, value = ch.eval(dv, 1e-3)
        assert code == INVALID_STEP
        assert value == pytest.approx(XI * abs(dv), rel=1e-15)
    # default limit: RK4's real-axis interval
    ch = Chain(backlash(mode="ode"))
    assert ch.layout.p_block[4] == RK4_REAL_STABILITY_LIMIT
    assert ch.eval(0.99 * RK4_REAL_STABILITY_LIMIT / XI, 1e-3)[1] == OK
    assert ch.eval(1.01 * RK4_REAL_STABILITY_LIMIT / XI, 1e-3)[1] == INVALID_STEP
    # the jump always uses the exact closed form, whatever the size of the move
    v, code, _ = ch.eval(10.0, 0.0, jump=True)
    assert code == OK and v == backlash_step(0.0, 0.0, 10.0, C, XI, B)


def test_describe_invalid_step():
    lay = chain_layout([sat(v_max=2.0), backlash(mode="ode", ode_limit=2.5)], 0)
    msg = lay.describe(INVALID_STEP, 3.1)
    assert "\n" not in msg
    assert "actuator[1]" in msg and "backlash_hysteresis, ode" in msg
    assert "3.1" in msg and "2.5" in msg
    assert "actuator[1]" in lay.describe(INVALID_STEP, 3.1, block=1)
    assert "ok" in lay.describe(OK, 0.0)


# ---- chains ---------------------------------------------------------------------------------
def test_zero_block_chain_is_identity():
    ch = Chain()
    assert ch.layout.ip_words == [0] and ch.layout.mem_size == 0 and ch.layout.p_block == []
    for x in XS:
        assert ch.eval(x, 0.3) == (x, OK, 0.0)
    ch.commit()
    ch.reset()


def test_chain_equals_composition_of_single_blocks():
    specs = [dead(m_l=1.2, b_l=-0.1, m_r=0.9, b_r=0.2), rate(rate=3.0, y0=0.1),
             backlash(u0=0.05, v0=0.1), lag(T=0.2, y0=0.3), smooth(v_min=-1.0, v_max=1.5),
             sat(v_min=-0.8, v_max=1.1)]
    full = Chain(*specs)
    singles = [Chain(s) for s in specs]
    assert full.layout.mem_size == 4
    assert full.layout.mem0 == [0.1, 0.05, 0.1, 0.3]
    h = 0.05
    for k in range(40):
        x = 2.0 * math.sin(0.7 * k) + 0.5
        want = x
        for s in singles:
            want = s(want, h)
        assert full(x, h) == want
        full.commit()
        for s in singles:
            s.commit()
    assert full.memory == [m for s in singles for m in s.memory]


def test_ip_words_layout():
    lay = chain_layout([sat(v_max=1.0), backlash(), lag(T=1.0), rate(rate=1.0)], 10)
    assert lay.ip_words == [4, SATURATION, 10, 0, BACKLASH, 12, 0, LAG, 19, 2, RATE_LIMIT, 21, 3]
    assert lay.p_offsets == [10, 12, 19, 21]
    assert len(lay.ip_words) == 1 + CH_STRIDE * lay.n_blocks
    assert lay.state_names == ["backlash_u", "backlash_v", "lag_y", "rate_limit_y"]
    assert set(BLOCK_KINDS.values()) == {SATURATION, SMOOTH_SATURATION, BACKLASH, DEAD_ZONE,
                                         RATE_LIMIT, LAG}


def test_state_names_unique_when_kind_repeats():
    lay = chain_layout([lag(T=1.0), backlash(), lag(T=2.0)], 0)
    assert lay.state_names == ["lag1_y", "backlash_u", "backlash_v", "lag2_y"]
    assert len(set(lay.state_names)) == len(lay.state_names)


def test_commit_and_reset_semantics():
    ch = Chain(backlash(u0=0.3, v0=0.1), rate(rate=1.0, y0=-0.2), lag(T=0.5, y0=0.4))
    m0 = ch.memory
    assert m0 == [0.3, 0.1, -0.2, 0.4] == ch.layout.mem0
    a = ch(0.8, 0.1)
    b = ch(0.8, 0.1)
    assert a == b and ch.memory == m0  # evaluating without committing changes nothing
    ch(5.0, 0.3)
    ch(0.8, 0.1)  # the last evaluation decides what is committed
    ch.commit()
    m1 = ch.memory
    assert m1 != m0
    assert m1[0] == backlash_step(0.3, 0.1, 0.8, C, XI, B) and m1[1] == 0.8
    assert ch(0.8, 0.0) == m1[3]  # h = 0 after the commit: the committed output
    # padding around the channel is untouched
    assert ch.mem[:MO].tolist() == [-99.0] * MO and ch.mem[MO + 4 :].tolist() == [-99.0] * 2
    assert ch.cand[:CO].tolist() == [-99.0] * CO
    ch.reset()
    assert ch.memory == m0


@njit
def _family_like(xs, h, p, ip, io, mem, mo, cand, co, out):
    """A compiled caller like a family: jump at t = 0, then stages and commits."""
    v, code, _ = chain_eval(xs[0], 0.0, True, p, ip, io, mem, mo, cand, co)
    chain_commit(ip, io, mem, mo, cand, co)
    out[0] = v
    for k in range(1, xs.size):
        chain_eval(0.5 * (xs[k - 1] + xs[k]), 0.5 * h, False, p, ip, io, mem, mo, cand, co)
        v, code, _ = chain_eval(xs[k], h, False, p, ip, io, mem, mo, cand, co)
        if code != 0:
            return k
        chain_commit(ip, io, mem, mo, cand, co)
        out[k] = v
    return -1


def test_compiled_caller_matches_python_calls():
    specs = [backlash(u0=0.1, v0=0.2, mode="ode"), rate(rate=4.0), lag(T=0.3, y0=0.1)]
    a, b = Chain(*specs), Chain(*specs)
    xs = np.sin(np.linspace(0.0, 6.0, 200))
    h = 0.03
    out = np.zeros(xs.size)
    assert _family_like(xs, h, a.p, a.ip, IO, a.mem, MO, a.cand, CO, out) == -1
    want = [b(xs[0], 0.0, jump=True)]
    b.commit()
    for k in range(1, xs.size):
        want.append(b(xs[k], h))
        b.commit()
    assert out.tolist() == want
    assert a.memory == b.memory


# ---- validation -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("blocks", "fragments"),
    [
        ([sat(v_max=1.0), backlash(xi=-1.0)], ["actuator[1].xi", "> 0", "-1.0"]),
        ([backlash(c=0.0)], ["actuator[0].c", "> 0"]),
        ([backlash(B=5.0)], ["actuator[0].B", "< actuator[0].c"]),
        ([backlash(mode="rk4")], ["actuator[0].mode", "closed_form", "ode"]),
        ([backlash(mode=2)], ["actuator[0].mode"]),
        ([backlash(ode_limit=0.0)], ["actuator[0].ode_limit", "> 0"]),
        ([backlash(u0=math.nan)], ["actuator[0].u0", "finite"]),
        ([sat(v_max=-1.0)], ["actuator[0].v_max", "> 0"]),
        ([sat(v_min=2.0, v_max=1.0)], ["actuator[0].v_min", "< actuator[0].v_max"]),
        ([sat(v_min=-1.0)], ["actuator[0].v_max", "required"]),
        ([smooth(v_min=0.5, v_max=1.0)], ["actuator[0].v_min", "< 0"]),
        ([smooth(v_min=-0.5, v_max=-0.1)], ["actuator[0].v_max", "> 0"]),
        ([sat(v_max=1.0), dead(m_l=0.0, b_l=-1, m_r=1, b_r=1)], ["actuator[1].m_l", "> 0"]),
        ([dead(m_l=1, b_l=-1, m_r=-1, b_r=1)], ["actuator[0].m_r", "> 0"]),
        ([dead(m_l=1, b_l=1, m_r=1, b_r=0)], ["actuator[0].b_l", "<= actuator[0].b_r"]),
        ([dead(m=1.0, b=-0.1)], ["actuator[0].b", ">= 0"]),
        ([dead(m=1.0, b=0.1, m_l=1.0)], ["actuator[0]", "either"]),
        ([rate(rate=0.0)], ["actuator[0].rate", "> 0"]),
        ([rate(rate=1.0, y0=math.inf)], ["actuator[0].y0", "finite"]),
        ([lag(T=-1.0)], ["actuator[0].T", "> 0"]),
        ([lag()], ["actuator[0].T", "required"]),
        ([lag(T="1")], ["actuator[0].T", "number"]),
        ([BlockSpec("relay", {})], ["actuator[0].kind", "saturation", "lag"]),
        ([sat(vmax=1.0)], ["actuator[0]", "'vmax'", "allowed: v_max, v_min"]),
        ([backlash(gamma=1.0)], ["'gamma'", "c, xi, B, mode, ode_limit, u0, v0"]),
    ],
)
def test_validation_messages(blocks, fragments):
    with pytest.raises(ValueError) as err:
        chain_layout(blocks, 0)
    msg = str(err.value)
    assert "\n" not in msg
    for frag in fragments:
        assert frag in msg, (frag, msg)


def test_validation_prefix():
    with pytest.raises(ValueError, match=r"^subsystems\[1\]\.actuator\[0\]\.T must be > 0"):
        chain_layout([lag(T=0.0)], 0, name="subsystems[1].actuator")


# ---- properties -----------------------------------------------------------------------------
finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
positive = st.floats(1e-3, 1e3)


@st.composite
def limits(draw):
    lo = draw(st.floats(-1e3, 1e3))
    return lo, lo + draw(st.floats(1e-6, 1e3))


@settings(max_examples=200, deadline=None)
@given(lim=limits(), x1=finite, x2=finite)
def test_saturation_within_limits_and_monotone(lim, x1, x2):
    lo, hi = lim
    ch = Chain(sat(v_min=lo, v_max=hi))
    y1, y2 = ch(x1), ch(x2)
    assert lo <= y1 <= hi and lo <= y2 <= hi
    if x1 <= x2:
        assert y1 <= y2
    else:
        assert y1 >= y2


@settings(max_examples=200, deadline=None)
@given(lo=st.floats(-1e3, -1e-3), hi=positive, x1=finite, x2=finite)
def test_smooth_saturation_within_limits_and_monotone(lo, hi, x1, x2):
    ch = Chain(smooth(v_min=lo, v_max=hi))
    y1, y2 = ch(x1), ch(x2)
    assert lo <= y1 <= hi and lo <= y2 <= hi
    if x1 <= x2:
        assert y1 <= y2


@settings(max_examples=200, deadline=None)
@given(m_l=positive, m_r=positive, b=limits(), x1=finite, x2=finite)
def test_dead_zone_monotone_and_zero_inside(m_l, m_r, b, x1, x2):
    b_l, b_r = b
    ch = Chain(dead(m_l=m_l, b_l=b_l, m_r=m_r, b_r=b_r))
    y1, y2 = ch(x1), ch(x2)
    if x1 <= x2:
        assert y1 <= y2
    for x in (x1, x2):
        if b_l <= x <= b_r:
            assert ch(x) == 0.0
    mid = 0.5 * (b_l + b_r)
    assert ch(mid) == 0.0


@settings(max_examples=200, deadline=None)
@given(r=positive, yk=finite, x=finite, h=st.floats(0.0, 10.0))
def test_rate_limit_within_rate_h(r, yk, x, h):
    ch = Chain(rate(rate=r, y0=yk))
    y = ch(x, h)
    tol = 4.0 * np.finfo(float).eps * max(abs(yk), abs(y))
    assert abs(y - yk) <= r * h + tol
    assert min(x, yk) - tol <= y <= max(x, yk) + tol  # never overshoots the input


@settings(max_examples=200, deadline=None)
@given(T=positive, yk=finite, x=finite, h=st.floats(0.0, 1e3))
def test_lag_between_memory_and_input(T, yk, x, h):
    ch = Chain(lag(T=T, y0=yk))
    y = ch(x, h)
    tol = 4.0 * np.finfo(float).eps * max(abs(yk), abs(x))
    assert min(x, yk) - tol <= y <= max(x, yk) + tol
