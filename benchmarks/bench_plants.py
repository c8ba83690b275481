"""Expression plants: per-run cost against the landed built-in plant, and first-result times.

Usage (from the repository root, numba caches warm for the per-run part)::

    python benchmarks/bench_plants.py per-run [--reps 40]
    python benchmarks/bench_plants.py first-result

``per-run``: B1 conditions (P1 S1, spring–mass–damper case 1, 5 s, dt = 1e-3, no recording),
thread-CPU time of one ``ds.simulate`` call (median and min over the repetitions, with the
1-minute load average).  ``per-run --baseline REV`` makes the same measurement on another
commit, checked out into a temporary git worktree and run in a child process with its own
numba cache: :data:`BUILTIN_PLANTS_REV` is the last commit whose spring–mass–damper was a
built-in compiled plant kind (inlined into the kernel) instead of an expression plant called
by address, with the same numbers.  That checkout's kernel predates later kernel work as
well, so the difference is an upper bound on what the address call costs, not the call
alone.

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
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any

#: The last commit with built-in compiled plant kinds (the next one, cd9eb4a, made plants
#: expressions called by address).
BUILTIN_PLANTS_REV = "d30a5d0"
REPO = Path(__file__).resolve().parent.parent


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


def per_run_at(rev: str, reps: int) -> dict[str, Any]:
    """:func:`per_run` on commit ``rev`` (a temporary worktree, a child process, its own cache).

    The first call in the child compiles that checkout's kernel (not timed: ``per_run``
    warms up first).
    """
    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / "tree"
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", str(tree), rev],
                       capture_output=True, text=True, check=True)
        try:
            env = dict(os.environ, PYTHONPATH=str(tree / "src"),
                       NUMBA_CACHE_DIR=str(Path(tmp) / "nb"), XDG_CACHE_HOME=str(Path(tmp) / "xdg"))
            r = subprocess.run([sys.executable, str(Path(__file__).resolve()), "per-run",
                                "--reps", str(reps)], capture_output=True, text=True, env=env,
                               check=True, cwd=tmp)
            got = json.loads(r.stdout[r.stdout.index("{"):])
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(tree)],
                           capture_output=True, text=True, check=False)
    return {**got, "rev": rev}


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
    ap.add_argument("--baseline", metavar="REV", help="per-run on this commit instead (a "
                    f"temporary worktree; 'builtin': {BUILTIN_PLANTS_REV}, the built-in plants' "
                    "last)")
    a = ap.parse_args()
    if a.what == "per-run":
        rev = BUILTIN_PLANTS_REV if a.baseline == "builtin" else a.baseline
        res = per_run(a.reps) if rev is None else per_run_at(rev, a.reps)
    else:
        res = first_result()
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
