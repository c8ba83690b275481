"""Tuning-layer overhead: a tune of 2,000 candidates × 16 draws vs plain simulate_batch.

``chen2016/smd-case1`` S1 (5 s horizon) at dt = 2e-3 (IAE within 5e-6 relative of the
scenario's 2.5e-4), k1, k2, λ, ϖ; differential evolution popsize 25 × 4 variables = 100
candidates per generation, 20 generations (``tol = 0``, no polish): 32,000 runs on 2 threads.
Every evaluation goes through the sweeps' executors (:mod:`dynsurf.tuning.evals`): in this
process with ``--workers`` threads (default), or ``--processes P`` local worker processes.
The same 32,000 overrides then go through one plain ``simulate_batch``.  Prints JSON with
the wall, process-CPU and main-thread-CPU times and the load average around each part (the
machine may be shared).

    python benchmarks/bench_tuning.py [--candidates 2000] [--draws 16] [--workers 2]
                                      [--processes 0] [--chunk-size 128]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import time

import numba

import dynsurf as ds
from dynsurf.tuning.spec import load_tune
from dynsurf.tuning.tune import Evaluator, make_executor, optimise


def _cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--candidates", type=int, default=2000)
    ap.add_argument("--draws", type=int, default=16)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--processes", type=int, default=0)
    ap.add_argument("--chunk-size", type=int, default=128)
    a = ap.parse_args()
    per_gen = 100
    spec = {
        "base": "chen2016/smd-case1", "set": {"simulation.dt": 2e-3},
        "vars": [{"path": "controller.k[0]", "low": 2.0, "high": 40.0, "scale": "log"},
                 {"path": "controller.k[1]", "low": 2.0, "high": 40.0, "scale": "log"},
                 {"path": "controller.lambda", "low": 0.5, "high": 20.0, "scale": "log"},
                 {"path": "controller.varpi", "low": 1.0, "high": 50.0, "scale": "log"}],
        "objective": {"terms": [{"metric": "IAE"}]},
        "robust": {"n": a.draws, "seed": 1, "draws": {
            p: ["rel_uniform", -0.3, 0.3] for p in ("plant.params.m", "plant.params.c",
                                                    "plant.params.k")}},
        "constraints": {"no_failure": True, "max_abs_v": 14.0},
        "optimizer": {"popsize": per_gen // 4, "maxiter": a.candidates // per_gen - 1,
                      "tol": 0.0, "seed": 0, "polish": False, "chunk_size": a.chunk_size}}
    numba.set_num_threads(a.workers)
    lt = load_tune(spec)
    ds.simulate_batch(lt.base, [{}] * a.workers, workers=a.workers)  # compile / load cache
    load0 = os.getloadavg()
    with make_executor(a.workers, a.processes) as exe:
        ev = Evaluator(lt, exe)
        if a.processes:  # start the workers (and load their kernels) before timing
            ev.run([{}])
            ev = Evaluator(lt, exe)
        c0, t0, th0 = _cpu(), time.perf_counter(), time.thread_time()
        optimise(ev)
        tune_wall, tune_cpu = time.perf_counter() - t0, _cpu() - c0
        tune_thread = time.thread_time() - th0
    load1 = os.getloadavg()
    ovs = [{**dr, **val} for c in ev.calls for val in c.values for dr in ev.draws]
    c0, t0, th0 = _cpu(), time.perf_counter(), time.thread_time()
    ds.simulate_batch(lt.base, ovs, workers=a.workers)
    plain_wall, plain_cpu = time.perf_counter() - t0, _cpu() - c0
    plain_thread = time.thread_time() - th0
    load2 = os.getloadavg()
    n = len(ovs)
    out = {"scenario": "chen2016/smd-case1 S1, t_final 5 s, dt 2e-3", "workers": a.workers,
           "processes": a.processes, "chunk_size": a.chunk_size, "executor": exe.kind,
           "candidates": sum(c.U.shape[0] for c in ev.calls), "draws": a.draws, "runs": n,
           "tune_wall_s": round(tune_wall, 2), "tune_cpu_s": round(tune_cpu, 2),
           "tune_main_thread_cpu_s": round(tune_thread, 2),
           "tune_evals_per_s": round(n / tune_wall, 1),
           "plain_wall_s": round(plain_wall, 2), "plain_cpu_s": round(plain_cpu, 2),
           "plain_main_thread_cpu_s": round(plain_thread, 2),
           "plain_runs_per_s": round(n / plain_wall, 1),
           "overhead_pct": round(100.0 * (tune_wall / plain_wall - 1.0), 1),
           "loadavg_1min": [round(load0[0], 2), round(load1[0], 2), round(load2[0], 2)],
           "cpus": os.cpu_count()}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
