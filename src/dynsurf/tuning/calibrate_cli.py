"""Argparse pieces of ``dynsurf calibrate`` (registered in :mod:`dynsurf.cli`).

::

    dynsurf calibrate SPEC.toml [--out DIR] [--workers N] [--no-plots] [--no-profile]

Exit codes: 0 done; 2 bad input (spec); 5 an output could not be written (stored calls are
kept: the same command resumes); 130 interrupted.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any


def add_calibrate_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``calibrate`` command to an ``argparse`` subparsers object; return its parser."""
    from dynsurf.cli import EXIT_CODES_HELP

    p = subparsers.add_parser(
        "calibrate", help="fit unprinted parameters to published numbers (DE over batches)",
        description="Fit the free parameters of a calibration spec to published values (RMS "
                    "of log residuals beyond each value's rounding interval) with the tuning "
                    "layer's differential evolution, then profile each parameter and check "
                    "the optimum at a finer dt.  Rerunning the same command resumes.  Shipped "
                    "specs: calibrate-smd-case1, calibrate-smd-case2, calibrate-smd-both.",
        epilog=EXIT_CODES_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("spec", help="calibration TOML file or name of a shipped spec")
    p.add_argument("--out", metavar="DIR", help="results folder (default out/calibrate/NAME)")
    p.add_argument("--workers", type=int, metavar="N",
                   help="threads per batch (default: numba's thread count)")
    p.add_argument("--no-plots", action="store_true", help="skip profiles.png")
    p.add_argument("--no-profile", action="store_true", help="skip the identifiability profile")
    p.set_defaults(func=run_calibrate_command)
    return p


def run_calibrate_command(args: argparse.Namespace) -> int:
    """Execute ``dynsurf calibrate``; return the exit status."""
    from dynsurf.cli import EXIT_INTERRUPTED, EXIT_OK, EXIT_OUTPUT, EXIT_USAGE
    from dynsurf.scenarios.loader import ScenarioError
    from dynsurf.tuning.calibrate import calibrate, load_calibration
    from dynsurf.tuning.spec import TuneError

    try:
        loaded = load_calibration(args.spec)
        out = Path(args.out) if args.out else Path("out") / "calibrate" / loaded.name
        res = calibrate(loaded, out, workers=args.workers, plots=not args.no_plots,
                        profile=not args.no_profile)
    except (TuneError, ScenarioError, ValueError) as err:
        print(f"dynsurf: error: {' '.join(str(err).split())}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as err:
        print(f"dynsurf: error: {' '.join(str(err).split())}; stored calls are kept: rerun "
              f"the same command to resume", file=sys.stderr)
        return EXIT_OUTPUT
    except KeyboardInterrupt:
        print("\ndynsurf: interrupted; stored calls are kept, rerun the same command to "
              "resume", file=sys.stderr)
        return EXIT_INTERRUPTED
    print(res.summary())
    print(f"wrote {out}/calibrated.toml, table.txt, table.json, result.json"
          + ("" if args.no_plots else ", profiles.png"))
    return EXIT_OK
