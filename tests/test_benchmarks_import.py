"""The benchmark scripts import against the current API (no timing here: docs/performance.md).

A redesign that renames what a benchmark uses must break this test, not the next person who
reruns the benchmarks to refresh the documented figures.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

BENCH = sorted((Path(__file__).resolve().parents[1] / "benchmarks").glob("bench_*.py"))


@pytest.mark.parametrize("path", BENCH, ids=lambda p: p.name)
def test_benchmark_imports(path):
    pytest.importorskip("pandas")
    spec = importlib.util.spec_from_file_location(f"_bench_{path.stem}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # module level only: defines the benchmarks
    assert callable(getattr(mod, "main", None)), f"{path.name} has no main()"


def test_fastpath_fixtures_build_on_the_shipped_scenario():
    # the scipy / python-control baselines of B1 read the packed loop and the plant function
    spec = importlib.util.spec_from_file_location(
        "_bench_fastpath_fixture", Path(__file__).resolve().parents[1] / "benchmarks"
        / "bench_fastpath.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    import dynsurf as ds

    sc = ds.scenario("chen2016/smd-case1")
    rhs = mod.smd_s1_rhs(sc)
    x0 = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.01]
    assert len(rhs(0.1, x0)) == 7
