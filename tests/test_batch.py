"""Batched runs: equal to the same runs made one by one, to the last bit; bounded memory;
failures isolated; heterogeneous layouts grouped; Monte Carlo draws; bad input.  Also: the
kernel's step loop allocates nothing."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap
import threading
import tracemalloc

import numpy as np
import pytest

import dynsurf as ds
from conftest import canonical_linear_plant
from dynsurf.core.layout import ACC_SIZE, DIVERGED, IP_NSIG
from dynsurf.engine.batch import BatchResult, draw_overrides, with_overrides_many
from dynsurf.engine.dispatch import run_kernel
from dynsurf.engine.simulate import kernel_settings, pack


def _base(t_final: float = 0.6, dt: float = 1e-3) -> ds.Scenario:
    return ds.scenario("chen2016/smd-case1").with_(
        **{"simulation.t_final": t_final, "simulation.dt": dt})


#: eight runs of one layout differing in v_max, gains, plant, initial state, reference
#: amplitude, scheme (S2/S3 change flags in ip, not sizes) and the actuator model.
MIXED = [
    {},
    {"actuator.v_max": 6.0},
    {"controller.k": [14.0, 6.0]},
    {"plant.params.m": 0.21, "plant.params.c": 5.0},
    {"plant.x0": [0.05, -0.1]},
    {"reference.terms[0].amplitude": -0.35, "reference.offset": 0.35},
    {"controller.scheme": "S2", "actuator.v_max": 9.0},
    {"controller.scheme": "S3", "actuator.type": "smooth_saturation"},
]


def _alone(sc: ds.Scenario) -> tuple[np.ndarray, np.ndarray, int]:
    """Final state, info and steps of ``sc`` made alone through the single-run kernel path."""
    pk = pack(sc)
    ks = kernel_settings(sc)
    acc = np.zeros((pk.metric_idx.size, ACC_SIZE))
    info = np.zeros(4)
    x_end = np.zeros_like(pk.x0)
    rec = np.zeros((1, int(pk.ip[IP_NSIG])))
    done = run_kernel(pk.x0, pk.m0, pk.p, pk.ip, 0.0, ks.dt, ks.n_steps, ks.sampled,
                      ks.ts_steps, ks.stride, False, rec, pk.metric_idx, ks.t_window, acc,
                      ks.bound, x_end, info)
    return x_end, info, done


def _assert_same_as_alone(br: BatchResult, scs: list[ds.Scenario], record: bool) -> None:
    for i, sc in enumerate(scs):
        res = ds.simulate(sc, record=True, on_failure="ignore")
        assert br.metrics[i] == res.metrics(), i  # exact float equality, key by key
        assert br.status[i] == res.status, i
        assert br.steps_done[i] == res.settings["steps_done"], i
        x_end, info, done = _alone(sc)
        assert np.array_equal(br.final_state[i], x_end), i
        assert done == br.steps_done[i]
        if record:
            got = br.results[i]
            assert np.array_equal(got.t, res.t) and got.names == res.names
            assert np.array_equal(got.data, res.data), i
            assert got.metrics() == res.metrics()


@pytest.mark.parametrize("record", [False, True])
def test_batch_equals_the_same_runs_one_by_one_to_the_last_bit(record):
    base = _base()
    br = ds.simulate_batch(base, MIXED, record=record, workers=2)
    scs = [base.with_(**ov) for ov in MIXED]
    assert len(br) == len(MIXED) and br.groups == 1 and br.ok.all()
    assert (br.results is not None) == record
    _assert_same_as_alone(br, scs, record)
    # the runs really differ
    assert len({m["IAE"] for m in br.metrics}) == len(MIXED)


def test_one_worker_and_two_workers_agree_exactly():
    base = _base(0.3)
    one = ds.simulate_batch(base, MIXED, workers=1)
    two = ds.simulate_batch(base, MIXED, workers=2)
    assert one.metrics == two.metrics
    assert all(np.array_equal(a, b) for a, b in zip(one.final_state, two.final_state,
                                                     strict=True))


def test_runs_handed_over_in_chunks_equal_the_runs_alone(monkeypatch):
    """Chunks of three (not a divisor of the eight runs) over two workers: same bits."""
    from dynsurf.engine import batch

    monkeypatch.setattr(batch, "chunk_size", lambda n, nthreads: 3)
    base = _base(0.3)
    br = ds.simulate_batch(base, MIXED, workers=2)
    _assert_same_as_alone(br, [base.with_(**ov) for ov in MIXED], False)


def test_chunk_size_keeps_eight_chunks_per_worker_and_a_bounded_chunk():
    from dynsurf.engine.batch import MAX_CHUNK, chunk_size

    for n in (1, 7, 16, 100, 257, 10_000, 10**6):
        for nthreads in (1, 2, 4):
            c = chunk_size(n, nthreads)
            assert 1 <= c <= MAX_CHUNK
            if c > 1:
                assert n // c >= 8 * nthreads
    assert chunk_size(10_000, 2) == MAX_CHUNK
    assert chunk_size(10, 2) == 1


@pytest.mark.parametrize(("n", "chunk", "nthreads"),
                         [(10, 3, 2), (7, 1, 1), (32, 32, 2), (5, 8, 2), (0, 4, 2)])
def test_pipeline_finishes_every_item_once(n, chunk, nthreads):
    from dynsurf.engine.batch import _pipeline

    seen: list[int] = []
    lock = threading.Lock()

    def finish(i: int) -> None:
        with lock:
            seen.append(i)

    _pipeline(n, lambda i: (i,), finish, nthreads, chunk)
    assert sorted(seen) == list(range(n))


def test_pipeline_error_while_preparing_still_finishes_what_was_prepared():
    from dynsurf.engine.batch import _pipeline

    seen: list[int] = []

    def prepare(i: int) -> tuple[int] | None:
        if i == 7:
            raise ValueError("run 7 is bad")
        return None if i == 3 else (i,)  # None: a run recorded as invalid by prepare

    with pytest.raises(ValueError, match="run 7 is bad"):
        _pipeline(12, prepare, seen.append, 2, 4)  # 0-3 handed over, 4-6 in the buffer
    assert sorted(seen) == [0, 1, 2, 4, 5, 6]


def test_pipeline_error_while_finishing_stops_the_rest():
    from dynsurf.engine.batch import _pipeline

    seen: list[int] = []

    def finish(i: int) -> None:
        if i == 2:
            raise RuntimeError("finish 2 failed")
        seen.append(i)

    with pytest.raises(RuntimeError, match="finish 2 failed"):
        _pipeline(400, lambda i: (i,), finish, 1, 4)
    assert seen == [0, 1]  # one worker, in order: nothing after the failure ran


def test_record_false_keeps_nothing_proportional_to_steps():
    base = _base(t_final=20.0)  # 20 000 steps
    n_steps = base.simulation.n_steps
    ovs = [{"actuator.v_max": v} for v in (10.0, 12.0, 14.0, 16.0)]
    ds.simulate_batch(_base(0.01), ovs[:1])  # compiled and loaded outside the measurement
    tracemalloc.start()
    try:
        br = ds.simulate_batch(base, ovs)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    series_bytes = len(ovs) * (n_steps + 1) * 18 * 8  # what recording would have kept
    assert peak < series_bytes / 10, (peak, series_bytes)
    assert br.results is None
    arrays = [br.steps_done, *br.final_state]
    assert max(a.size for a in arrays) < n_steps
    assert (br.steps_done == n_steps).all()


def test_a_diverging_member_gets_its_status_and_the_others_are_unaffected():
    base = _base()
    ovs = [
        {},
        {"simulation.divergence_bound": 0.5},  # |v| exceeds 0.5 at once: stops, same layout
        {"actuator.v_max": 8.0},
        # an open-loop unstable plant that a tiny v_max cannot hold (a layout of its own)
        {"plant": canonical_linear_plant([-50.0, -50.0], 1.0, [0.01, 0.0]),
         "actuator.v_max": 0.01, "controller.scheme": "S2"},
    ]
    br = ds.simulate_batch(base, ovs)
    assert br.groups == 2
    assert [s.code for s in br.status] == [0, DIVERGED, 0, DIVERGED]
    assert br.steps_done[1] < base.simulation.n_steps
    assert br.steps_done[3] < base.simulation.n_steps
    assert math.isfinite(br.status[3].time) and br.status[3].where
    assert not br.ok[1] and br.ok[0] and br.ok[2]
    _assert_same_as_alone(br, [base.with_(**ov) for ov in ovs], record=False)
    recs = br.to_records()
    assert recs[1]["status"] == "diverged" and recs[0]["status"] == "ok"


def test_heterogeneous_layouts_are_grouped_and_each_run_matches():
    base = _base(0.4)
    ovs = [
        {},
        {"controller.nn_inputs": ["z1", "z2", "e", "s2", "int_e"]},
        {"actuator.v_max": 11.0},
        {"controller.nn_inputs": ["z1", "z2", "e", "s2", "int_e"], "plant.params.k": 2.0},
        {"plant": canonical_linear_plant([1.0, 2.0, 3.0], 2.0, [0.1, 0.0, 0.0]),
         "controller.k": [5.0, 5.0, 5.0], "controller.tau": [0.01, 0.01]},
        {"simulation.timing": "sampled", "simulation.Ts": 2e-3},
    ]
    br = ds.simulate_batch(base, ovs, record=True)
    assert br.groups == 3  # 2 NN inputs (3 runs), 5 NN inputs (2 runs), order 3 (1 run)
    assert [len(s) for s in br.state_names] == [7, 10, 7, 10, 9, 7]
    _assert_same_as_alone(br, [base.with_(**ov) for ov in ovs], record=True)


def test_fast_overrides_build_the_same_scenarios_as_with_overrides():
    base = _base()
    ovs = [*MIXED, {"plant": canonical_linear_plant([1.0, 2.0], 1.0)},
           {"controller.lambda": 2.0, "controller.k[1]": 7.5}]
    assert with_overrides_many(base, ovs) == [base.with_(**ov) for ov in ovs]
    with pytest.raises(ds.ScenarioError, match=r"overrides\[1\]: field plant.params.m"):
        with_overrides_many(base, [{}, {"plant.params.m": math.nan}])


def test_number_only_overrides_skip_validation_and_equal_the_general_path():
    """Plant-parameter overrides are written into a copy of the base's packed ``p`` (no
    validation or packing per run); the runs equal those made alone to the last bit, and
    runs the slot writes cannot make (other paths, a new key, NaN, ints, record=True) take
    the general path."""
    base = _base(0.3)
    ovs = [{"plant.params.m": 0.2 + 0.013 * i, "plant.params.k": 3.0 - 0.1 * i}
           for i in range(6)]
    ovs += [{"plant.params.c": 4}, {}, {"actuator.v_max": 8.0},
            {"plant.params.k": 2.5, "actuator.v_max": 9.0}, {"reference.offset": 0.1}]
    br = ds.simulate_batch(base, ovs, workers=2)
    assert br.slot_runs == 7  # the six m/k runs and the int c; not {}, v_max, mixed, offset
    assert br.groups == 1
    _assert_same_as_alone(br, [base.with_(**ov) for ov in ovs], record=False)
    # the same runs through the general path only (record=True keeps their scenarios)
    rec = ds.simulate_batch(base, ovs, workers=1, record=True)
    assert rec.slot_runs == 0
    assert rec.metrics == br.metrics
    assert all(np.array_equal(a, b) for a, b in zip(rec.final_state, br.final_state,
                                                    strict=True))
    new_key = [ovs[0], {"plant.params.mass": 1.0}]  # a new name: validated and packed
    got = ds.simulate_batch(base, new_key)
    assert got.slot_runs == 1
    _assert_same_as_alone(got, [base.with_(**ov) for ov in new_key], record=False)
    with pytest.raises(ds.ScenarioError, match=r"overrides\[0\]: field plant.params.m"):
        ds.simulate_batch(base, [{"plant.params.m": math.inf}])


def test_scenarios_argument_and_tables():
    base = _base(0.2)
    scs = [base, base.with_(**{"actuator.v_max": 9.0})]
    br = ds.simulate_batch(None, scenarios=scs)
    assert br.metrics == ds.simulate_batch(base, [{}, {"actuator.v_max": 9.0}]).metrics
    df = br.to_pandas()
    assert list(df.index) == [0, 1]
    assert {"IAE", "ISDV", "status", "status_code", "steps_done"} <= set(df.columns)
    assert np.array_equal(br.metric("IAE"), df["IAE"].to_numpy())
    # each thread's kernel calls follow one another inside the call's wall time
    assert math.isfinite(br.wall_time_s) and 0 < br.kernel_time_s <= br.workers * br.wall_time_s


def test_monte_carlo_draws_are_reproducible_and_in_range():
    base = _base(0.2)
    draws = {"plant.params.m": ("rel_uniform", -0.3, 0.3),
             "plant.params.c": ("rel_uniform", -0.3, 0.3),
             "plant.params.k": ("uniform", 2.0, 5.0)}
    a = ds.monte_carlo(base, draws, n=6, seed=7)
    b = ds.monte_carlo(base, draws, n=6, seed=7)
    assert a.overrides == b.overrides and a.metrics == b.metrics
    ms = np.array([o["plant.params.m"] for o in a.overrides])
    assert np.all((ms >= 0.3 * 0.7) & (ms <= 0.3 * 1.3)) and np.unique(ms).size == 6
    ks = np.array([o["plant.params.k"] for o in a.overrides])
    assert np.all((ks >= 2.0) & (ks <= 5.0))
    assert draw_overrides(base, draws, 6, seed=8) != a.overrides
    custom = ds.monte_carlo(base, lambda rng, i: {"actuator.v_max": 10.0 + i}, n=2, seed=0)
    assert [o["actuator.v_max"] for o in custom.overrides] == [10.0, 11.0]


def test_bad_input_is_one_line_value_error():
    base = _base(0.1)
    with pytest.raises(ValueError, match=r"workers must be an integer in 1\.\."):
        ds.simulate_batch(base, [{}], workers=0)
    with pytest.raises(ValueError, match="overrides or scenarios"):
        ds.simulate_batch(base, [{}], scenarios=[base])
    with pytest.raises(ValueError, match="actuator.v_max"):
        ds.simulate_batch(base, [{"actuator.v_max": -1.0}])
    with pytest.raises(ValueError, match="solver must be 'rk4'"):
        ds.simulate_batch(base, [{"simulation.solver": "adaptive"}])
    with pytest.raises(ValueError, match="distribution must be one of"):
        ds.monte_carlo(base, {"plant.params.m": ("beta", 0.0, 1.0)}, n=2)
    with pytest.raises(ValueError, match="no field 'mass'"):
        ds.monte_carlo(base, {"plant.params.mass": ("rel_uniform", -0.1, 0.1)}, n=2)
    with pytest.raises(ValueError, match="n must be an integer"):
        ds.monte_carlo(base, {"plant.params.m": ("rel_uniform", -0.1, 0.1)}, n=0)
    with pytest.raises(ValueError) as info:
        ds.simulate_batch(base, [{"actuator.v_max": -1.0}])
    assert "\n" not in str(info.value)
    # a bad run after good ones (validated while earlier runs compute) still names itself,
    # and the base scenario the runs are built from is left untouched
    ok = [{"plant.params.m": 0.2 + 0.01 * i} for i in range(12)]
    with pytest.raises(ds.ScenarioError, match=r"overrides\[12\]: field plant.params.m"):
        ds.simulate_batch(base, [*ok, {"plant.params.m": math.nan}, {}], workers=2)
    assert base.plant.params["m"] == _base(0.1).plant.params["m"]
    assert ds.simulate_batch(base, ok[:2]).ok.all()


def test_the_step_loop_allocates_nothing():
    """NRT allocation counts of a 10-step and a 3000-step run are equal (fresh process)."""
    code = textwrap.dedent("""
        import numpy as np
        import dynsurf as ds
        from numba.core.runtime import rtsys
        from dynsurf.engine.dispatch import run_kernel
        from dynsurf.core.layout import ACC_SIZE, IP_NSIG
        from dynsurf.engine.simulate import pack
        pk = pack(ds.scenario("chen2016/smd-case1"))
        def run(n, count=True):
            acc = np.zeros((2, ACC_SIZE)); info = np.zeros(4); xe = np.zeros_like(pk.x0)
            rec = np.zeros((1, int(pk.ip[IP_NSIG])))
            a0 = rtsys.get_allocation_stats().alloc if count else 0
            run_kernel(pk.x0, pk.m0, pk.p, pk.ip, 0.0, 1e-3, n, False, 1, 1, False, rec,
                       pk.metric_idx, np.inf, acc, 1e8, xe, info)
            assert info[0] == 0
            return rtsys.get_allocation_stats().alloc - a0 if count else 0
        run(1, count=False)  # loads the kernel, which starts the runtime (and its counters)
        print(run(10), run(3000))
    """)
    env = dict(os.environ, NUMBA_NRT_STATS="1")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    few, many = (int(v) for v in out.stdout.split())
    assert few == many and few > 0
