"""Run every benchmark (B1–B7 and the cold compile) and merge them into ``results.json``.

Usage (from the repository root)::

    python benchmarks/run_all.py                  # B1-B6 + compile, ~20-40 min on 2 cores
    python -m benchmarks --quick                  # the same, fewer repeats, 1 000-run B2
    python benchmarks/run_all.py --only B1,B5     # a selection (B1 B2 B3 B4 B5 B6 B7 compile)
    python benchmarks/run_all.py --b7             # also B7 (tune throughput, ~2 min)

Each benchmark runs in its own interpreter (a fresh process: no compiled code or warm caches
carried from one benchmark to the next) and prints JSON; every entry of ``results.json`` gets
a ``meta`` section: the machine, the 1-, 5- and 15-minute load averages before and after it,
the date and the numpy / numba / scipy / python versions it ran with; the benchmark's own
numbers (thread-CPU medians, wall minima, the load around each repeat where the script
stores it) keep the keys the scripts give them.

=========  ====================================================================  ===========
entry      what                                                                  script
=========  ====================================================================  ===========
B1         P1 S1 SMD case 1, 5 s, one run, vs scipy RK45 and python-control at   bench_fastpath
           equal accuracy (loosest-ok rule for dt and tolerances)
B2         B1 × 10 000 runs (m, c, k ± 30 %), 2 workers vs 1, CPU per run         bench_fastpath
B3         P2 ``liu2016/mimo3`` corrected, 15 s, at the dt the rule picks and     bench_fastpath
           at the scenario's dt
B4         ``dynsurf reproduce all``, cold and warm                              bench_fastpath
compile    cold first result per family (empty numba cache)                      bench_fastpath
B5         real-time step latency (``Controller.step``, C entry)                 bench_realtime
B6         expression plant per run (and on the last built-in-plant commit),    bench_plants
           first result of new expressions
B7         tune throughput (owned by the tuning module's maintainers)            bench_tuning
=========  ====================================================================  ===========
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from importlib import metadata
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results.json"
ALL = ("B1", "B2", "B3", "B4", "compile", "B5", "B6")


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def machine() -> dict[str, Any]:
    """CPU model, cores and library versions (no heavy import: the runner stays light)."""
    model = platform.processor()
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=False).stdout
        for line in out.splitlines():
            if line.startswith("Model name:"):
                model = line.split(":", 1)[1].strip()
    except OSError:
        pass
    return {"cpu": model, "cores": os.cpu_count(), "host": platform.node(),
            "python": platform.python_version(),
            **{d: _version(d) for d in ("numpy", "numba", "scipy", "control", "dynsurf")}}


def _json_objects(text: str) -> list[Any]:
    """Every top-level JSON object printed on stdout (scripts may print several)."""
    dec = json.JSONDecoder()
    objs, i = [], 0
    while True:
        i = text.find("{", i)
        if i < 0:
            return objs
        try:
            obj, end = dec.raw_decode(text, i)
        except json.JSONDecodeError:
            i += 1
            continue
        objs.append(obj)
        i = end


def _run(args: list[str], timeout: float) -> tuple[list[Any], dict[str, Any]]:
    env = dict(os.environ)
    load0 = list(os.getloadavg())
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, *args], capture_output=True, text=True, env=env,
                       timeout=timeout, check=False, cwd=HERE.parent)
    meta = {"command": " ".join(["python", *args]), "wall_s": time.perf_counter() - t0,
            "loadavg_before": load0, "loadavg_after": list(os.getloadavg()),
            "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "returncode": p.returncode}
    if p.returncode != 0:
        meta["error"] = (p.stderr or p.stdout)[-800:]
    return _json_objects(p.stdout), meta


def run(only: list[str], quick: bool, timeout: float) -> dict[str, Any]:
    """The selected entries, each with its metadata."""
    mach = machine()
    out: dict[str, Any] = {}

    def entry(result: Any, meta: dict[str, Any]) -> dict[str, Any]:
        # the benchmark's own keys stay where the scripts put them; the run's context in "meta"
        body = result if isinstance(result, dict) else {"result": result}
        return {**body, "meta": {"machine": mach, **meta}}

    fast = [k for k in ("B1", "B2", "B3", "B4", "compile") if k in only]
    if fast:
        with tempfile.TemporaryDirectory() as tmp:
            dest = Path(tmp) / "fast.json"
            flags = [f"--{k.lower()}" for k in fast] + (["--quick"] if quick else [])
            _, meta = _run(["benchmarks/bench_fastpath.py", *flags, "--out", str(dest)],
                           timeout)
            got = json.loads(dest.read_text()) if dest.exists() else {}
        for k in fast:
            if k in got:
                res = got[k]
                sub = {**meta, "loadavg_before_after": res.pop("loadavg_before_after", None),
                       "date": res.pop("when", meta["date"])}
                out[k] = entry(res, sub)
            else:
                out[k] = entry(None, meta)
    if "B5" in only:
        steps = ["--steps", "10000"] if quick else []
        objs, meta = _run(["benchmarks/bench_realtime.py", *steps], timeout)
        merged: dict[str, Any] = {}
        for o in objs:
            merged.update(o)
        out["B5"] = entry(merged, meta)
    if "B6" in only:
        reps = ["--reps", "15"] if quick else []
        per, meta = _run(["benchmarks/bench_plants.py", "per-run", *reps], timeout)
        base, meta3 = _run(["benchmarks/bench_plants.py", "per-run", *reps, "--baseline",
                            "builtin"], timeout)
        first, meta2 = _run(["benchmarks/bench_plants.py", "first-result"], timeout)
        out["B6"] = entry({"per_run": per[-1] if per else None,
                           "per_run_builtin_plant": base[-1] if base else None,
                           "first_result": first[-1] if first else None},
                          {**meta, "builtin_plant_run": meta3, "first_result_run": meta2})
    if "B7" in only:
        args = ["--candidates", "500"] if quick else []
        objs, meta = _run(["benchmarks/bench_tuning.py", *args], timeout)
        out["B7"] = entry(objs[-1] if objs else None, meta)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default=",".join(ALL),
                    help=f"comma-separated entries (default {','.join(ALL)}; also B7)")
    ap.add_argument("--b7", action="store_true", help="also B7, tune throughput")
    ap.add_argument("--quick", action="store_true", help="fewer repeats (a smoke run)")
    ap.add_argument("--timeout", type=float, default=3600.0, help="per script, seconds")
    ap.add_argument("--out", type=Path, default=RESULTS, help="JSON file to merge into")
    a = ap.parse_args(argv)
    only = [k.strip() for k in a.only.split(",") if k.strip()]
    bad = [k for k in only if k not in (*ALL, "B7")]
    if bad:
        ap.error(f"--only: unknown entries {bad} (known: {', '.join((*ALL, 'B7'))})")
    if a.b7 and "B7" not in only:
        only.append("B7")
    res = run(only, a.quick, a.timeout)
    old = json.loads(a.out.read_text()) if a.out.exists() else {}
    old.update(res)
    a.out.write_text(json.dumps(old, indent=2, default=str) + "\n")
    for k, v in res.items():
        m = v["meta"]
        err = m.get("error")
        print(f"{k:8s} {'error: ' + err.strip().splitlines()[-1] if err else 'ok'} "
              f"(load {m.get('loadavg_before')}, {m.get('wall_s', 0):.0f} s)")
    print(f"wrote {a.out}")
    return 0 if not any(v["meta"].get("error") for v in res.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
