"""``dynsurf precompile`` (engine/precompile.py): fills the cache so later processes start warm.

The compile itself is what every run does; what is checked here is that the command compiles in
a fresh process, reports what it did, that a second call finds everything cached, that a run
in a new process then compiles nothing, and that bad arguments are refused by name.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from dynsurf.cli import main
from dynsurf.engine.precompile import TARGETS, families, precompile


def test_targets_and_families_are_what_the_cli_offers():
    from dynsurf.cli import PRECOMPILE_TARGETS

    assert tuple(PRECOMPILE_TARGETS) == TARGETS
    assert families() == ["chen2016", "liu2016"]


def test_kinks_target_only_for_families_that_locate_kinks(monkeypatch):
    """``kinks`` is skipped for liu2016 (no switching functions): nothing to compile there."""
    from dynsurf.engine import precompile as pc

    seen = []
    monkeypatch.setattr(pc, "_compile_one", None)  # never reached: checked before any work

    class _Pool:
        def __init__(self, *a, **k):
            pass

        def __enter__(self):
            return self

        def __exit__(self, *a):
            return False

        def submit(self, fn, f, t):
            seen.append((f, t))
            fut = pc.cf.Future()
            fut.set_result(pc.PrecompileResult(f, t, 0.0, True))
            return fut

    monkeypatch.setattr(pc.cf, "ProcessPoolExecutor", _Pool)
    out = precompile(targets=["rk4", "kinks"])
    assert seen == [("chen2016", "rk4"), ("liu2016", "rk4"), ("chen2016", "kinks")]
    assert [(r.family, r.target) for r in out] == seen


@pytest.mark.parametrize(("kw", "field"), [({"fams": ["chen2015"]}, "family"),
                                           ({"targets": ["rk5"]}, "target"),
                                           ({"jobs": 0}, "jobs")])
def test_bad_arguments_name_the_field(kw, field):
    with pytest.raises(ValueError, match=rf"^{field}: "):
        precompile(**kw)


def test_cli_unknown_family_suggests(capsys):
    assert main(["precompile", "chen216"]) == 2
    err = capsys.readouterr().err
    assert "unknown family 'chen216'" in err and "did you mean 'chen2016'" in err


@pytest.mark.slow
def test_precompile_then_a_new_process_loads_from_the_cache(tmp_path):
    """In an empty cache: compiled, then 'already cached', then a run compiles nothing."""
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path), NUMBA_CACHE_DIR=str(tmp_path / "nb"))
    cmd = [sys.executable, "-m", "dynsurf.cli", "precompile", "chen2016"]
    first = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=900)
    assert first.returncode == 0, first.stderr
    assert "chen2016 rk4: compiled in" in first.stdout
    assert f"cache: {tmp_path}" in first.stdout
    second = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=900)
    assert second.returncode == 0, second.stderr
    assert "chen2016 rk4: already cached" in second.stdout
    probe = ("import json, dynsurf as ds\n"
             "from dynsurf.engine import dispatch\n"
             "sc = ds.scenario('chen2016/smd-case1').with_(**{'simulation.t_final': 0.01})\n"
             "ds.simulate(sc, record=False)\n"
             "st = dispatch.kernel_for(0).stats\n"
             "print(json.dumps([sum(st.cache_hits.values()), sum(st.cache_misses.values())]))\n")
    run = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env,
                         timeout=900)
    assert run.returncode == 0, run.stderr
    hits, misses = json.loads(run.stdout.strip().splitlines()[-1])
    assert (hits, misses) == (1, 0)
