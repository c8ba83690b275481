# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#   kernelspec:
#     name: python3
#     display_name: Python 3
# ---

# %%
"""A 1 kHz control loop in real time: dynsurf's controller against a plant in another thread.

The plant (the scenario's spring–mass–damper and its saturation, integrated by dynsurf's RK4
with the control held) runs in a thread that advances one sample every millisecond of wall
clock and publishes its states; the main thread is the controller: at every 1 ms deadline it
reads the latest measurement, computes the control with ``ctl.step`` and publishes it.
Deadlines are paced with ``time.perf_counter``; a step that ends after its deadline is an
overrun, counted and reported, as on a bench.

Run::

    python examples/realtime_loop.py --seconds 2

It prints the number of samples, overruns, the step latency (median, p99) and the tracking
error at the end, as ``name = value`` lines.
"""

from __future__ import annotations

import argparse
import threading
import time

import numpy as np

import dynsurf as ds


def main(seconds: float = 2.0) -> dict[str, float]:
    """Run the loop for ``seconds`` of wall clock; return its statistics."""
    ts = 1e-3
    sc = ds.scenario("chen2016/smd-case1").with_(**{
        "simulation.timing": "sampled", "simulation.dt": 2.5e-4, "simulation.Ts": ts})
    ctl = ds.controller(sc)
    plant = ds.PlantSimulator(sc)
    lock = threading.Lock()
    x = plant.reset().copy()
    u = ctl.reset(0.0, x).copy()
    plant.sync(ctl)
    stop = threading.Event()
    shared = {"x": x.copy(), "t": 0.0, "u": u.copy()}

    def plant_thread() -> None:
        t_next = time.perf_counter() + ts
        while not stop.is_set():
            with lock:
                u_now = shared["u"].copy()
            xs = plant.advance(u_now).copy()
            with lock:
                shared["x"] = xs
                shared["t"] = plant.time
            delay = t_next - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            t_next += ts

    th = threading.Thread(target=plant_thread, name="plant", daemon=True)
    th.start()
    n = int(round(seconds / ts))
    lat = np.zeros(n)
    overruns = 0
    t_sample = 0.0
    start = time.perf_counter()
    for k in range(1, n + 1):
        deadline = start + k * ts
        delay = deadline - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        with lock:
            meas = shared["x"].copy()
        t_sample = max(t_sample + ts, k * ts)
        t0 = time.perf_counter()
        out = ctl.step(t_sample, meas)
        lat[k - 1] = time.perf_counter() - t0
        with lock:
            shared["u"] = out.copy()
        if time.perf_counter() > deadline + ts:
            overruns += 1
    stop.set()
    th.join(timeout=1.0)
    stats = {"samples": float(n), "overruns": float(overruns),
             "latency_median_us": float(np.median(lat) * 1e6),
             "latency_p99_us": float(np.percentile(lat, 99) * 1e6),
             "abs_e_end": abs(ctl.signals["e"]), "plant_time_s": shared["t"]}
    return stats


# %%
if __name__ == "__main__":  # also in a notebook (its kernel's own arguments are ignored)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0)
    args, _ = ap.parse_known_args()
    for name, value in main(args.seconds).items():
        print(f"  {name} = {value:.6g}")
