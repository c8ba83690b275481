"""Argparse pieces of ``dynsurf sweep`` (wired into :mod:`dynsurf.cli` by the lead).

::

    dynsurf sweep SPEC.toml [--out DIR] [--workers N] [--scheduler ADDRESS] [--set P=V]
    dynsurf sweep --summary DIR [--metric IAE]
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from dynsurf.scenarios.loader import ScenarioError, parse_value
from dynsurf.sweeps.spec import SweepError


def add_sweep_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``sweep`` command to an ``argparse`` subparsers object; return its parser."""
    p = subparsers.add_parser(
        "sweep", help="run or resume a parameter sweep / Monte Carlo; summarize one",
        description="Run a sweep file (grid, random or Latin-hypercube draws over any scenario "
                    "parameter) in chunks on local processes or a Dask cluster, storing one "
                    "Parquet row per run.  Rerunning the same command resumes.  Shipped sweeps: "
                    "chen2016-table3, chen2016-table4, chen2016-smd-mc.")
    p.add_argument("spec", nargs="?", help="sweep TOML file or name of a shipped sweep")
    p.add_argument("--out", metavar="DIR", help="results directory (default out/sweeps/NAME)")
    p.add_argument("--workers", type=int, metavar="N",
                   help="local worker processes (default: one per CPU; 0: in this process)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="Dask scheduler address, e.g. tcp://10.0.0.1:8786 (needs dask)")
    p.add_argument("--set", action="append", default=[], metavar="PATH=VALUE",
                   help="fix a base-scenario parameter (adds to the spec's [set]; changes the "
                        "sweep's identity); repeatable")
    p.add_argument("--retries", type=int, default=3, metavar="K",
                   help="resubmissions of a chunk whose worker died (default 3)")
    p.add_argument("--no-progress", action="store_true", help="no progress line")
    p.add_argument("--summary", metavar="DIR",
                   help="print the summary table of a results directory and write its plots")
    p.add_argument("--metric", help="metric to pivot and plot in --summary (default: first)")
    p.set_defaults(func=run_sweep_command)
    return p


def _overrides(items: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise SweepError(f"--set {item}: expected PATH=VALUE")
        k, v = item.split("=", 1)
        out[k.strip()] = parse_value(v.strip())
    return out


def run_sweep_command(args: argparse.Namespace) -> int:
    """Execute ``dynsurf sweep``; return the exit status (0 ok, 1 chunks failed, 2 bad input)."""
    from dynsurf.sweeps.driver import run_sweep
    from dynsurf.sweeps.summary import summarize

    try:
        if args.summary:
            if args.spec:
                raise SweepError("give either SPEC (run) or --summary DIR, not both")
            s = summarize(args.summary, args.metric)
            print(s.text, end="")
            for f in s.files:
                print(f"wrote {f}")
            return 0
        if not args.spec:
            raise SweepError("give a sweep file (or --summary DIR)")
        if args.retries < 0:
            raise SweepError(f"--retries must be ≥ 0 (got {args.retries})")
        rep = run_sweep(args.spec, args.out, workers=args.workers, scheduler=args.scheduler,
                        retries=args.retries, overrides=_overrides(args.set),
                        progress=not args.no_progress)
    except (SweepError, ScenarioError) as err:
        print(f"dynsurf: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\ndynsurf: interrupted; finished chunks are kept, rerun the same command "
              "to resume", file=sys.stderr)
        return 130
    counts = ", ".join(f"{v} {k}" for k, v in sorted(rep.status_counts.items())) or "none"
    print(f"{rep.out}: {rep.n_runs} runs in {rep.n_chunks} chunks; {rep.skipped} chunks "
          f"already done, {rep.computed} computed now ({counts}) in {rep.wall_s:.1f} s")
    if rep.failed:
        for f in rep.failed[:10]:
            print(f"chunk {f.index} failed: {f.message}", file=sys.stderr)
        print(f"dynsurf: {len(rep.failed)} chunk(s) not computed; rerun the same command "
              f"to retry them", file=sys.stderr)
        return 1
    print(f"summary: dynsurf sweep --summary {rep.out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry point (``python -m dynsurf.sweeps``)."""
    parser = argparse.ArgumentParser(prog="dynsurf")
    sub = parser.add_subparsers(dest="command", required=True)
    add_sweep_parser(sub)
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] != "sweep":
        argv = ["sweep", *argv]
    args = parser.parse_args(argv)
    return args.func(args)
