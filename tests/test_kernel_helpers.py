"""The compile-time helpers (``core/helpers.py``): ``view``, ``small_index`` and
``runtime_flag`` behave as their Python meaning says, compiled and interpreted; and the P1
family compiles each of its functions once (no copies per literal flag)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from numba import njit

from dynsurf.core.helpers import runtime_flag, small_index, view


@njit
def _write_through(a, lo, hi):
    v = view(a, lo, hi)
    for i in range(v.size):
        v[i] += 10.0
    return v.size, v[0]


@njit
def _indices(ip):
    out = np.empty(ip.size, dtype=np.int64)
    for i in range(ip.size):
        out[i] = small_index(ip[i])
    return out


@njit
def _pick(a, flag):
    return a + 1.0 if flag else a - 1.0


@njit
def _both(a):
    return _pick(a, runtime_flag(True)) + 10.0 * _pick(a, runtime_flag(False))


def test_view_is_the_slice_and_shares_memory():
    a = np.arange(8.0)
    size, first = _write_through(a, 2, 5)
    assert (size, first) == (3, 12.0)
    assert np.array_equal(a, [0, 1, 12, 13, 14, 5, 6, 7])
    # interpreted (Python plants run the family code through these): an ordinary slice
    b = np.arange(8.0)
    v = view(b, 2, 5)
    assert np.shares_memory(v, b) and np.array_equal(v, [2, 3, 4])


def test_small_index_keeps_layout_values():
    ip = np.array([0, 1, 7, 123_456, 2**31 - 1], dtype=np.int64)
    assert np.array_equal(_indices(ip), ip)
    assert small_index(5) == 5


def test_runtime_flag_compiles_one_copy_with_the_right_branches():
    assert _both(1.0) == 2.0 + 10.0 * 0.0
    assert len(_pick.signatures) == 1, _pick.signatures
    assert runtime_flag(True) is True and runtime_flag(False) is False


@pytest.mark.slow
def test_p1_family_functions_compile_once(tmp_path):
    """Fresh numba cache: every P1 family/law function has exactly one compiled signature."""
    code = textwrap.dedent("""
        import dynsurf as ds
        from dynsurf.loops import chen2016 as fam
        from dynsurf.blocks import controller_chen2016 as law
        ds.simulate(ds.scenario("chen2016/smd-case1").with_(
            **{"simulation.t_final": 0.01, "simulation.dt": 1e-3}), record=False)
        for f in (fam._evaluate, fam.rhs, fam.signals, law.isdsc_law):
            print(f.py_func.__name__, len(f.signatures))
    """)
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         timeout=900)
    assert out.returncode == 0, out.stderr[-2000:]
    counts = dict(line.split() for line in out.stdout.split("\n") if line.strip())
    assert counts == {"_evaluate": "1", "rhs": "1", "signals": "1", "isdsc_law": "1"}, counts


def _outlined_pair():
    """A caller of an ``njit_outline`` function and of an ``njit_norc`` one (fresh names)."""
    from dynsurf.core.hot import njit_norc, njit_outline

    def heavy(a, k):
        s = 0.0
        for i in range(a.size):
            s += a[i] * k
        return s

    def light(a, k):
        return a[0] + k

    heavy.__qualname__ = "outline_heavy_probe"
    light.__qualname__ = "outline_light_probe"
    h = njit_outline(heavy)
    li = njit_norc(light)

    @njit
    def caller(a):
        return h(a, 2.0) + h(a, 3.0) + li(a, 1.0)

    return caller, h


def test_njit_outline_is_a_real_call_and_same_result():
    from dynsurf.core.hot import out_of_line_names

    caller, h = _outlined_pair()
    a = np.arange(5.0)
    assert caller(a) == 5.0 * 10.0 + 1.0  # 2·10 + 3·10 + (0 + 1)
    assert any(n.endswith("outline_heavy_probe") for n in out_of_line_names())
    ir = caller.inspect_llvm(caller.signatures[0])
    heavy_defs = [ln for ln in ir.splitlines()
                  if ln.startswith("define") and "outline_heavy_probe" in ln]
    assert heavy_defs
    for ln in heavy_defs:  # attributes inline or through their group ``#N``
        groups = re.findall(r"#(\d+)", ln.split("{")[0])
        attrs = ln + "".join(g for g in ir.splitlines()
                             for n in groups if g.startswith(f"attributes #{n} "))
        assert "noinline" in attrs and "alwaysinline" not in attrs
    # the out-of-line function is called (twice), the force-inlined one is not
    calls = [ln for ln in ir.splitlines() if " call " in ln and "outline_heavy_probe" in ln]
    assert len(calls) >= 2
    assert not [ln for ln in ir.splitlines() if " call " in ln and "outline_light_probe" in ln]
