"""Expression plants: per-run cost against the landed built-in plant, and first-result times.

Usage (from the repository root, numba caches warm for the per-run part)::

    python benchmarks/bench_plants.py per-run [--reps 40]
    python benchmarks/bench_plants.py first-result

``per-run``: B1 conditions (P1 S1, spring–mass–damper case 1, 5 s, dt = 1e-3, no recording),
thread-CPU time of one ``ds.simulate`` call (median and min over the repetitions, with the
1-minute load average).  To compare with an older checkout (the built-in compiled plant of
issue 4), run the same command with ``PYTHONPATH=<old checkout>/src``; that checkout's
scenario is the built-in spring–mass–damper kind with the same numbers.

``first-result``: the time from a fresh interpreter's ``import dynsurf`` to the first result
of an expression plant never seen before (a new coefficient makes new expressions, so its
analysis and plant function are not cached; the family kernel is), then the same expressions
again in another fresh interpreter (everything cached).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
import uuid


def per_run(reps: int) -> dict[str, float]:
    import dynsurf as ds

    sc = ds.scenario("chen2016/smd-case1").with_(**{"simulation.dt": 1e-3,
                                                   "simulation.t_final": 5.0})
    ds.simulate(sc, record=False)  # warm: kernel loaded, plant compiled
    cpu = []
    for _ in range(reps):
        t0 = time.thread_time()
        res = ds.simulate(sc, record=False)
        cpu.append(time.thread_time() - t0)
    return {"median_ms": 1e3 * statistics.median(cpu), "min_ms": 1e3 * min(cpu),
            "IAE": res.metrics()["IAE"], "load1": os.getloadavg()[0], "reps": reps}


_CHILD = """
import time, json, sys
t0 = time.perf_counter()
import dynsurf as ds
t1 = time.perf_counter()
coef = sys.argv[1]
d = ds.scenario("chen2016/smd-case1").model_dump(by_alias=True, exclude={"provenance"})
d["plant"]["f"][1] = f"(-k*x1 - c*x2 + v)/m + E_amp*sin(E_omega*t) + {coef}*sin(x1)"
d["simulation"]["t_final"] = 1.0
sc = ds.from_dict(d)
res = ds.simulate(sc, record=False)
t2 = time.perf_counter()
print(json.dumps({"first_result_s": t2 - t0, "after_import_s": t2 - t1, "ok": res.ok}))
"""


def first_result() -> dict[str, float]:
    coef = f"1e-{6 + uuid.uuid4().int % 1000}"  # expressions no process has compiled before
    out = {}
    for label in ("new_plant", "same_plant_again"):
        r = subprocess.run([sys.executable, "-c", _CHILD, coef], capture_output=True,
                           text=True, check=True)
        got = json.loads(r.stdout.strip().splitlines()[-1])
        out[label] = got["first_result_s"]
        out[label + "_after_import"] = got["after_import_s"]
    out["load1"] = os.getloadavg()[0]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=["per-run", "first-result"])
    ap.add_argument("--reps", type=int, default=40)
    a = ap.parse_args()
    res = per_run(a.reps) if a.what == "per-run" else first_result()
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
