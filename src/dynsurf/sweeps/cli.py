"""Argparse pieces of ``dynsurf sweep`` (wired into :mod:`dynsurf.cli` by the lead).

::

    dynsurf sweep SPEC.toml [--out DIR] [--workers N] [--scheduler ADDRESS] [--set P=V]
    dynsurf sweep --summary DIR [--metric IAE]

Exit codes (:data:`dynsurf.cli.EXIT_CODES_HELP`): 0 every run ok; 2 bad input (spec,
``--set``, ``--scheduler``); 4 some rows are not ok (error rows, diverged …) or some chunks
could not be computed (rerun to retry), or ``--summary`` skipped unreadable chunk files (it
summarizes the others and names each skipped file on stderr); 5 an output could not be
written (full disk, read-only): the finished chunks are kept and the same command resumes.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from dynsurf.cli import (
    EXIT_CODES_HELP,
    EXIT_INTERRUPTED,
    EXIT_NOT_OK,
    EXIT_OK,
    EXIT_OUTPUT,
    EXIT_USAGE,
)
from dynsurf.core.atomic import OutputError
from dynsurf.scenarios.loader import ScenarioError, parse_value
from dynsurf.sweeps.spec import SweepError


def add_sweep_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``sweep`` command to an ``argparse`` subparsers object; return its parser."""
    p = subparsers.add_parser(
        "sweep", help="run or resume a parameter sweep / Monte Carlo; summarize one",
        description="Run a sweep file (grid, random or Latin-hypercube draws over any scenario "
                    "parameter) in chunks on local processes or a Dask cluster, storing one "
                    "Parquet row per run.  Rerunning the same command resumes.  Shipped sweeps: "
                    "chen2016-table3, chen2016-table4, chen2016-smd-mc.",
        epilog=EXIT_CODES_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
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
    p.add_argument("--allow-code-change", action="store_true",
                   help="resume even though another dynsurf version (or edited sources) "
                        "computed the finished chunks; the manifest records every code version")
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


def _connect(address: str) -> Any:
    """A Dask client for ``--scheduler ADDRESS``, or a one-line :class:`SweepError`."""
    try:
        import distributed
    except ImportError:
        raise SweepError("--scheduler needs Dask distributed, which is not installed: "
                         "pip install 'dynsurf[sweep]'") from None
    try:
        return distributed.Client(address, timeout="30s")
    except (ValueError, TypeError, OSError) as err:
        why = " ".join(str(err).split()) or type(err).__name__
        raise SweepError(f"--scheduler {address}: cannot connect ({why}); expected an "
                         f"address such as tcp://10.0.0.1:8786") from None


def _not_ok(out: Path) -> dict[str, int]:
    """Stored rows that did not end ok, by kind (``diverged``, ``error`` …)."""
    from dynsurf.sweeps.store import read_results

    try:
        cols = read_results(out, columns=["status", "status_code"],
                            on_unreadable=lambda f, why: None).to_pydict()
    except SweepError:  # no finished chunk
        return {}
    kinds: dict[str, int] = {}
    for st, code in zip(cols["status"], cols["status_code"], strict=True):
        if code != 0:
            k = "error" if code < 0 else str(st).split(" at t=")[0]
            kinds[k] = kinds.get(k, 0) + 1
    return kinds


def summary_command(args: argparse.Namespace) -> int:
    """Print ``--summary DIR`` (``args.summary``, ``args.metric``) and write its figures.

    Shared by ``dynsurf sweep``, ``dynsurf tune`` and ``dynsurf calibrate`` (their results
    directories are sweep stores).  Exit 0, or 4 when unreadable chunk files were skipped.
    """
    from dynsurf.sweeps.summary import summarize

    if args.spec:
        raise SweepError("give either SPEC (run) or --summary DIR, not both")
    s = summarize(args.summary, args.metric)
    print(s.text, end="")
    for f in s.files:
        print(f"wrote {f}")
    for line in s.skipped:
        print(f"dynsurf: warning: {line}", file=sys.stderr)
    return EXIT_NOT_OK if s.skipped else EXIT_OK


def run_sweep_command(args: argparse.Namespace) -> int:
    """Execute ``dynsurf sweep``; return the exit status.

    0 every run ok, 2 bad input, 4 rows not ok or chunks not computed (or unreadable chunks
    skipped by ``--summary``), 5 an output could not be written, 130 interrupted.
    """
    from dynsurf.sweeps.driver import run_sweep
    from dynsurf.sweeps.spec import load_spec

    client = None
    out_hint = args.out or "the results directory"
    try:
        if args.summary:
            return summary_command(args)
        if not args.spec:
            raise SweepError("give a sweep file (or --summary DIR)")
        if args.retries < 0:
            raise SweepError(f"--retries must be ≥ 0 (got {args.retries})")
        if args.workers is not None and args.workers < 0:
            raise SweepError(f"--workers must be ≥ 0 (got {args.workers})")
        loaded = load_spec(args.spec, _overrides(args.set))
        if args.scheduler:
            client = _connect(args.scheduler)
        rep = run_sweep(loaded, args.out, workers=args.workers, scheduler=client,
                        allow_code_change=args.allow_code_change,
                        retries=args.retries, progress=not args.no_progress)
    except (SweepError, ScenarioError) as err:
        print(f"dynsurf: error: {' '.join(str(err).split())}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as err:  # OutputError and any other I/O failure: one line, resumable
        msg = str(err) if isinstance(err, OutputError) else (
            f"{err.filename}: {err.strerror or err}" if err.filename else str(err))
        where = "" if args.summary else (f"; finished chunks are kept: rerun the same command "
                                         f"to resume into {out_hint}")
        print(f"dynsurf: error: {' '.join(msg.split())}{where}", file=sys.stderr)
        return EXIT_OUTPUT
    except KeyboardInterrupt:
        print("\ndynsurf: interrupted; finished chunks are kept, rerun the same command "
              "to resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        if client is not None:
            client.close()
    counts = ", ".join(f"{v} {k}" for k, v in sorted(rep.status_counts.items())) or "none"
    print(f"{rep.out}: {rep.n_runs} runs in {rep.n_chunks} chunks; {rep.skipped} chunks "
          f"already done, {rep.computed} computed now ({counts}) in {rep.wall_s:.1f} s")
    code = EXIT_OK
    if rep.failed:
        for f in rep.failed[:10]:
            print(f"chunk {f.index} failed: {f.message}", file=sys.stderr)
        print(f"dynsurf: {len(rep.failed)} chunk(s) not computed; rerun the same command "
              f"to retry them", file=sys.stderr)
        code = EXIT_NOT_OK
    bad = _not_ok(rep.out)
    if bad:
        n_bad = sum(bad.values())
        each = ", ".join(f"{v} {k}" for k, v in sorted(bad.items()))
        print(f"dynsurf: {n_bad} of {rep.n_runs} runs not ok ({each}); see dynsurf sweep "
              f"--summary {rep.out}", file=sys.stderr)
        code = EXIT_NOT_OK
    if not rep.failed:
        print(f"summary: dynsurf sweep --summary {rep.out}")
    return code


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
