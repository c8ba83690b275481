"""Argparse pieces of ``dynsurf tune`` (registered in :mod:`dynsurf.cli`).

::

    dynsurf tune SPEC.toml [--out DIR] [--workers N] [--no-plots]

Exit codes: 0 a feasible answer; 2 bad input (spec); 4 no candidate met the constraints
(reported "infeasible"); 5 an output could not be written (stored generations are kept: the
same command resumes); 130 interrupted.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any


def add_tune_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``tune`` command to an ``argparse`` subparsers object; return its parser."""
    from dynsurf.cli import EXIT_CODES_HELP

    p = subparsers.add_parser(
        "tune", help="tune controller gains robustly (differential evolution over batches)",
        description="Tune the decision variables of a tuning spec (objective over Monte Carlo "
                    "draws, constraints first) with differential evolution, each generation "
                    "one batch of candidates x draws.  Rerunning the same command resumes.  "
                    "Shipped spec: chen2016-smd-s1.",
        epilog=EXIT_CODES_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("spec", help="tuning TOML file or name of a shipped spec")
    p.add_argument("--out", metavar="DIR", help="results folder (default out/tune/NAME)")
    p.add_argument("--workers", type=int, metavar="N",
                   help="threads per batch (default: numba's thread count)")
    p.add_argument("--no-plots", action="store_true", help="skip convergence.png, params.png")
    p.set_defaults(func=run_tune_command)
    return p


def run_tune_command(args: argparse.Namespace) -> int:
    """Execute ``dynsurf tune``; return the exit status."""
    from dynsurf.cli import EXIT_INTERRUPTED, EXIT_NOT_OK, EXIT_OK, EXIT_OUTPUT, EXIT_USAGE
    from dynsurf.scenarios.loader import ScenarioError
    from dynsurf.tuning.spec import TuneError, load_tune
    from dynsurf.tuning.tune import tune

    try:
        loaded = load_tune(args.spec)
        out = Path(args.out) if args.out else Path("out") / "tune" / loaded.name
        res = tune(loaded, out, workers=args.workers, plots=not args.no_plots)
    except (TuneError, ScenarioError, ValueError) as err:
        print(f"dynsurf: error: {' '.join(str(err).split())}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as err:
        print(f"dynsurf: error: {' '.join(str(err).split())}; stored generations are kept: "
              f"rerun the same command to resume", file=sys.stderr)
        return EXIT_OUTPUT
    except KeyboardInterrupt:
        print("\ndynsurf: interrupted; stored generations are kept, rerun the same command "
              "to resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    print(res.summary())
    v = res.validation
    print(f"validation on {v['draws']} fresh draws (seed {v['seed']}): start "
          f"{v['start']['objective']:.6g}, tuned {v['tuned']['objective']:.6g}")
    print(f"wrote {out}/best.toml, validation.txt, validation.json, result.json"
          + ("" if args.no_plots else ", convergence.png, params.png"))
    return EXIT_OK if res.feasible else EXIT_NOT_OK
