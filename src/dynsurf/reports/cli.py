"""Argparse pieces of ``dynsurf report`` (registered in :mod:`dynsurf.cli`), and the report
``dynsurf reproduce`` writes after its tables.

::

    dynsurf report DIR [--out DIR2] [--no-figures]

Exit codes: 0 written; 2 not an output folder of dynsurf (or an unreadable file of it);
5 the report could not be written.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path
from typing import Any, TextIO


def add_report_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``report`` command to an ``argparse`` subparsers object; return its parser."""
    from dynsurf.cli import EXIT_CODES_HELP

    p = subparsers.add_parser(
        "report", help="write report.html and report.md for an output folder",
        description="Build a self-contained HTML report (figures inline, no network) and its "
                    "Markdown variant from the output folder of dynsurf reproduce, run, "
                    "sweep, tune or calibrate (told from the files there).",
        epilog=EXIT_CODES_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("directory", type=Path, metavar="DIR", help="an output folder")
    p.add_argument("--out", type=Path, metavar="DIR2",
                   help="write report.html and report.md here (default: DIR)")
    p.add_argument("--no-figures", action="store_true",
                   help="tables and text only (much faster)")
    p.set_defaults(func=run_report_command)
    return p


def command_line(command: str, args: argparse.Namespace, positional: tuple[str, ...]) -> str:
    """The command line that gave ``args``, as a shell would take it (``dynsurf …``).

    Rebuilt from the parsed options (not ``sys.argv``, which is another program's when
    :func:`dynsurf.cli.main` is called from Python): the positional arguments, then every
    option that is set, in the parser's order (a flag that is on, an option with a value).
    """
    cmd = ["dynsurf", command, *(str(getattr(args, k)) for k in positional)]
    for key, value in vars(args).items():
        if key in ("command", "func", *positional) or value is None or value is False:
            continue
        flag = "--" + key.replace("_", "-")
        cmd += [flag] if value is True else [flag, str(value)]
    return shlex.join(cmd)


def run_report_command(args: argparse.Namespace, stdout: TextIO | None = None) -> int:
    """Execute ``dynsurf report``; return the exit status."""
    from dynsurf.cli import EXIT_OK, EXIT_OUTPUT, EXIT_USAGE
    from dynsurf.core.atomic import OutputError
    from dynsurf.reports import ReportError, write_report

    out = sys.stdout if stdout is None else stdout
    try:
        files = write_report(args.directory, command_line("report", args, ("directory",)),
                             out=args.out,
                             figures=not args.no_figures)
    except ReportError as err:
        print(f"dynsurf: error: {' '.join(str(err).split())}", file=sys.stderr)
        return EXIT_USAGE
    except OutputError as err:
        print(f"dynsurf: error: {' '.join(str(err).split())}", file=sys.stderr)
        return EXIT_OUTPUT
    for f in files:
        print(f"wrote {f}", file=out)
    return EXIT_OK


def report_after_reproduce(args: argparse.Namespace, stdout: TextIO, stderr: TextIO) -> None:
    """Write ``report.html`` and ``report.md`` into ``dynsurf reproduce``'s ``--out``.

    A file that cannot be written raises :class:`~dynsurf.core.atomic.OutputError` (exit 5,
    like ``metrics.csv``); any other failure to build the report is one line on ``stderr``
    and leaves the reproduction's own outputs and exit code as they are.
    """
    from dynsurf.core.atomic import OutputError
    from dynsurf.reports import write_report

    try:
        files = write_report(args.out, command_line("reproduce", args, ("study",)))
    except OutputError:
        raise
    except Exception as err:  # noqa: BLE001 - the study outputs are written; say why not this
        print(f"dynsurf: report not written: {type(err).__name__}: "
              f"{' '.join(str(err).split())}", file=stderr)
        return
    for f in files:  # one path a line: the output stays narrow in logs
        print(f"wrote {f}", file=stdout)
