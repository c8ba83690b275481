"""Argparse pieces of ``dynsurf tune`` (registered in :mod:`dynsurf.cli`).

::

    dynsurf tune SPEC.toml [--out DIR] [--workers N] [--processes P | --scheduler ADDRESS]
                           [--no-plots]
    dynsurf tune --summary DIR [--metric IAE]

Exit codes: 0 a feasible answer; 2 bad input (spec, ``--scheduler``); 4 no candidate met the
constraints (reported "infeasible"), or chunks could not be computed (rerun to retry), or
``--summary`` skipped unreadable chunk files; 5 an output could not be written (stored
evaluations are kept: the same command resumes); 130 interrupted.

The pieces shared with ``dynsurf calibrate`` (:mod:`dynsurf.tuning.calibrate_cli`) are
:func:`add_common_args` and :func:`guarded`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any


def add_common_args(p: argparse.ArgumentParser, what: str) -> None:
    """The spec, ``--out``, executor and ``--summary`` arguments of tune and calibrate."""
    p.add_argument("spec", nargs="?", help=f"{what} TOML file or name of a shipped spec")
    p.add_argument("--out", metavar="DIR",
                   help=f"results folder (default out/{p.prog.split()[-1]}/NAME)")
    p.add_argument("--workers", type=int, metavar="N",
                   help="kernel threads per chunk in this process (default: numba's count)")
    p.add_argument("--processes", type=int, default=0, metavar="P",
                   help="compute the chunks in P local worker processes (default 0: here)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="Dask scheduler address, e.g. tcp://10.0.0.1:8786 (needs dask)")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.add_argument("--allow-code-change", action="store_true",
                   help="resume although another dynsurf version (or edited sources) computed "
                        "the stored evaluations; the manifest records every version")
    p.add_argument("--summary", metavar="DIR",
                   help="print the summary table of a results folder's evaluations and "
                        "write its plots (as dynsurf sweep --summary)")
    p.add_argument("--metric", help="metric to plot in --summary (default: first)")


def guarded(args: argparse.Namespace, body: Callable[[], int]) -> int:
    """Run ``body`` (or ``--summary``), turning the known failures into one line + exit code."""
    from dynsurf.cli import EXIT_INTERRUPTED, EXIT_NOT_OK, EXIT_OUTPUT, EXIT_USAGE
    from dynsurf.scenarios.loader import ScenarioError
    from dynsurf.sweeps.spec import SweepError
    from dynsurf.tuning.evals import ChunksFailed

    try:
        if args.summary:
            from dynsurf.sweeps.cli import summary_command

            return summary_command(args)
        if not args.spec:
            raise ValueError("give a spec file (or --summary DIR)")
        if args.processes < 0:
            raise ValueError(f"--processes must be ≥ 0 (got {args.processes})")
        return body()
    except ChunksFailed as err:
        print(f"dynsurf: error: {' '.join(str(err).split())}", file=sys.stderr)
        return EXIT_NOT_OK
    except (SweepError, ScenarioError, ValueError) as err:
        print(f"dynsurf: error: {' '.join(str(err).split())}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as err:
        where = "" if args.summary else ("; stored evaluations are kept: rerun the same "
                                         "command to resume")
        print(f"dynsurf: error: {' '.join(str(err).split())}{where}", file=sys.stderr)
        return EXIT_OUTPUT
    except KeyboardInterrupt:
        print("\ndynsurf: interrupted; stored evaluations are kept, rerun the same command "
              "to resume", file=sys.stderr)
        return EXIT_INTERRUPTED


def add_tune_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``tune`` command to an ``argparse`` subparsers object; return its parser."""
    from dynsurf.cli import EXIT_CODES_HELP

    p = subparsers.add_parser(
        "tune", help="tune controller gains robustly (differential evolution over batches)",
        description="Tune the decision variables of a tuning spec (objective over Monte Carlo "
                    "draws, constraints first) with differential evolution, each generation "
                    "one block of candidates x draws computed by the sweeps' executors "
                    "(here, local processes or Dask) into a sweep results folder.  Rerunning "
                    "the same command resumes.  Shipped spec: chen2016-smd-s1.",
        epilog=EXIT_CODES_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_common_args(p, "tuning")
    p.set_defaults(func=run_tune_command)
    return p


def run_tune_command(args: argparse.Namespace) -> int:
    """Execute ``dynsurf tune``; return the exit status."""

    def body() -> int:
        from dynsurf.cli import EXIT_NOT_OK, EXIT_OK
        from dynsurf.tuning.spec import load_tune
        from dynsurf.tuning.tune import tune

        loaded = load_tune(args.spec)
        out = Path(args.out) if args.out else Path("out") / "tune" / loaded.name
        res = tune(loaded, out, workers=args.workers, processes=args.processes,
                   scheduler=args.scheduler, plots=not args.no_plots,
                   allow_code_change=args.allow_code_change)
        print(res.summary())
        v = res.validation
        print(f"validation on {v['draws']} fresh draws (seed {v['seed']}): start "
              f"{v['start']['objective']:.6g}, tuned {v['tuned']['objective']:.6g}")
        print(f"wrote {out}/best.toml, validation.txt, validation.json, result.json"
              + ("" if args.no_plots else ", convergence.png, params.png"))
        print(f"summary: dynsurf tune --summary {out}")
        return EXIT_OK if res.feasible else EXIT_NOT_OK

    return guarded(args, body)
