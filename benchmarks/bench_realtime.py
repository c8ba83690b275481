"""Step latency of the real-time controller (issue 11): ``ctl.step`` from Python.

Usage::

    python benchmarks/bench_realtime.py [--steps 50000]

Per-step wall-clock latency of ``Controller.step`` called from Python with a float64
measurement vector (the fast path), median / p99 / min over the steps after a warm-up, for
P1 (spring–mass–damper, n = 2) and P2 (the three-subsystem law), with the 1-minute load
average; and the same per-step cost measured as thread-CPU time over the whole loop. Prints
JSON. Targets: median ≤ 5 µs (P1), ≤ 15 µs (P2), p99 ≤ 3× the median.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

import dynsurf as ds


def _bench(name: str, over: dict, steps: int) -> dict[str, float]:
    sc = ds.scenario(name).with_(**over)
    ctl = ds.controller(sc)
    plant = ds.PlantSimulator(sc)
    u = ctl.reset(0.0, plant.reset()).copy()
    plant.sync(ctl)
    x = np.array(plant.advance(u))  # a fixed, realistic measurement
    t = plant.time
    lat = np.empty(steps)
    state = ctl.state
    cpu0 = time.thread_time()
    for i in range(steps):
        t += ctl.Ts
        t0 = time.perf_counter_ns()
        ctl.step(t, x)
        lat[i] = time.perf_counter_ns() - t0
        if i % 2000 == 1999:  # stay near the operating point
            ctl.set_state(state)
            t = state[0] + ctl.Ts
    cpu = (time.thread_time() - cpu0) / steps
    lat = lat[steps // 10:] / 1e3
    return {"median_us": float(np.median(lat)), "p99_us": float(np.percentile(lat, 99)),
            "min_us": float(lat.min()), "cpu_per_step_us": cpu * 1e6,
            "p99_over_median": float(np.percentile(lat, 99) / np.median(lat))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=50_000)
    a = ap.parse_args()
    sampled = {"simulation.timing": "sampled"}
    out = {
        "P1 smd-case1 (n=2), Ts = 1 ms": _bench(
            "chen2016/smd-case1", {**sampled, "simulation.dt": 2.5e-4, "simulation.Ts": 1e-3},
            a.steps),
        "P2 mimo3 corrected, Ts = 0.2 ms": _bench(
            "liu2016/mimo3", {**sampled, "controller.variant": "corrected",
                              "simulation.Ts": 2e-4}, a.steps // 5),
        "load1": os.getloadavg()[0],
    }
    print(json.dumps(out, indent=1))



def c_entry_loop_ns(steps: int = 200_000) -> dict[str, float]:
    """Median/min ns per step of the C entry called from a compiled (numba) loop, P1.

    The loop calls the C function through its ctypes prototype, which numba compiles to a
    direct call by address: what a C program calling ``dynsurf_step`` pays.
    """
    from numba import njit

    sc = ds.scenario("chen2016/smd-case1").with_(**{
        "simulation.timing": "sampled", "simulation.dt": 2.5e-4, "simulation.Ts": 1e-3})
    ctl = ds.controller(sc)
    ce = ctl.c_entry()
    fn = ce.cfunc.ctypes
    meas = np.array([0.01, 0.02])
    u = np.zeros(1)
    ce.call(0, 0.0, meas, u)
    saved = ce.buffer.copy()

    @njit
    def loop(n, t0, ts, meas, buf, p, ip, held, u, saved):
        for k in range(n):
            if k % 2000 == 0:  # back to the operating point
                buf[:] = saved
            fn(1, t0 + (k % 2000 + 1) * ts, meas.ctypes, buf.ctypes, p.ctypes, p.size,
               ip.ctypes, ip.size, held.ctypes, held.size, ts, 1e8, u.ctypes)
        return u[0]

    loop(10, 0.0, ce.Ts, meas, ce.buffer, ce.p, ce.ip, ce.held, u, saved)  # compile
    per = []
    for _ in range(7):
        c0 = time.thread_time()
        loop(steps, 0.0, ce.Ts, meas, ce.buffer, ce.p, ce.ip, ce.held, u, saved)
        per.append((time.thread_time() - c0) / steps * 1e9)
    return {"median_ns": float(np.median(per)), "min_ns": float(min(per))}


if __name__ == "__main__":
    main()
    print(json.dumps({"P1 C entry from a compiled loop": c_entry_loop_ns(),
                      "load1": os.getloadavg()[0]}, indent=1))
