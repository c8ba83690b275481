"""Argparse pieces of ``dynsurf calibrate`` (registered in :mod:`dynsurf.cli`).

::

    dynsurf calibrate SPEC.toml [--out DIR] [--workers N] [--processes P | --scheduler ADDRESS]
                                [--no-plots] [--no-profile]
    dynsurf calibrate --summary DIR [--metric IAE]

Exit codes: 0 done; 2 bad input (spec, ``--scheduler``); 4 chunks that could not be computed
(rerun to retry), or ``--summary`` skipped unreadable chunk files; 5 an output could not be
written (stored evaluations are kept: the same command resumes); 130 interrupted.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from dynsurf.tuning.cli import add_common_args, guarded


def add_calibrate_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``calibrate`` command to an ``argparse`` subparsers object; return its parser."""
    from dynsurf.cli import EXIT_CODES_HELP

    p = subparsers.add_parser(
        "calibrate", help="fit unprinted parameters to published numbers (DE over batches)",
        description="Fit the free parameters of a calibration spec to published values (RMS "
                    "of log residuals beyond each value's rounding interval) with the tuning "
                    "layer's differential evolution, then profile each parameter and check "
                    "the optimum at a finer dt.  Rerunning the same command resumes.  Shipped "
                    "specs: calibrate-smd-case1, calibrate-smd-case2, calibrate-smd-case2-table4, "
                    "calibrate-smd-both.",
        epilog=EXIT_CODES_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_common_args(p, "calibration")
    p.add_argument("--no-profile", action="store_true", help="skip the identifiability profile")
    p.set_defaults(func=run_calibrate_command)
    return p


def run_calibrate_command(args: argparse.Namespace) -> int:
    """Execute ``dynsurf calibrate``; return the exit status."""

    def body() -> int:
        from dynsurf.cli import EXIT_OK
        from dynsurf.tuning.calibration import calibrate, load_calibration

        loaded = load_calibration(args.spec)
        out = Path(args.out) if args.out else Path("out") / "calibrate" / loaded.name
        res = calibrate(loaded, out, workers=args.workers, processes=args.processes,
                        scheduler=args.scheduler, plots=not args.no_plots,
                        profile=not args.no_profile, allow_code_change=args.allow_code_change)
        print(res.summary())
        print(f"wrote {out}/calibrated.toml, table.txt, table.json, result.json"
              + ("" if args.no_plots else ", profiles.png"))
        print(f"summary: dynsurf calibrate --summary {out}")
        return EXIT_OK

    return guarded(args, body)
