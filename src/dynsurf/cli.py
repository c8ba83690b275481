"""Command line: ``dynsurf list | run | reproduce | sweep``.

Thin by design: parse, call the library, print.  Bad input (an unknown scenario, a bad
``--set``, a value out of range) is one line on stderr and exit code 2, never a traceback;
an output that cannot be written (full disk, read-only file system, a file where a folder
is needed) is one line naming the file and exit code 5.  Every exit code is in
:data:`EXIT_CODES_HELP`.

Examples
--------
::

    dynsurf list
    dynsurf run chen2016/smd-case1 --set actuator.v_max=10 --set controller.scheme=S2
    dynsurf run my.toml --out results/          # results/<name>[-<hash of --set>].*
    dynsurf reproduce chen2016 --out out/ --workers 4 --series csv
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import math
import os
import re
import sys
import time
import tomllib
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from dynsurf.progress import ProgressBar

if TYPE_CHECKING:  # pragma: no cover
    from dynsurf.studies.common import Progress, StudyJob, StudyOutput

#: Studies ``dynsurf reproduce`` knows, in the order ``all`` runs them.
STUDIES = ("chen2016", "liu2016")
#: ``dynsurf precompile --target`` choices (dynsurf.engine.precompile.TARGETS; not imported
#: here so that ``dynsurf --help`` stays light)
PRECOMPILE_TARGETS = ("rk4", "kinks", "dopri5", "realtime")
#: Set to 1 to run ``reproduce`` in quick (test) mode, like the hidden ``--quick`` flag.
QUICK_ENV = "DYNSURF_QUICK"

#: Exit codes of ``dynsurf`` (when several apply, the largest is returned).
EXIT_OK = 0
#: ``reproduce``: a study failed or is unavailable (the others' outputs are still written).
EXIT_FAILED = 1
#: Bad input: unknown scenario, bad ``--set`` or option, invalid value, usage error; or
#: (``run``) the files of the same scenario and overrides already in ``--out`` (``--force``).
EXIT_USAGE = 2
#: ``run``: the run stopped early (diverged, bound violated, singular law, invalid step);
#: its partial results are still printed and written.
EXIT_STOPPED = 3
#: ``sweep``: some rows are not ok (error rows, diverged or other early stops), some chunks
#: could not be computed, or (``--summary``) unreadable chunk files were skipped.
EXIT_NOT_OK = 4
#: An output could not be written (full disk, read-only, a file where a folder is needed).
EXIT_OUTPUT = 5
#: Interrupted (Ctrl-C).
EXIT_INTERRUPTED = 130

EXIT_CODES_HELP = """\
exit codes:
  0    ok
  1    reproduce: a study failed or is unavailable (the others are still written)
  2    bad input (unknown scenario, bad --set or option, invalid value); run: the same
       run's files are already in --out (pass --force to overwrite them)
  3    run: the run stopped early (diverged, bound violated, singular, invalid step);
       its partial results are still printed and written
  4    sweep: some rows errored or did not end ok, or chunks were not computed (rerun to
       retry); --summary: unreadable chunk files were skipped
  5    an output could not be written (full disk, read-only, a file where a folder is
       needed); the previous files are left intact
  130  interrupted
when several apply, the largest code (below 130) is returned"""


class CliError(Exception):
    """A user error: printed as one line on stderr, exit code 2."""


def _version() -> str:
    from dynsurf import __version__

    return __version__


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1 (got {text!r})")
    return n


def _add_output_options(p: argparse.ArgumentParser) -> None:
    """``--series`` and ``--format``, shared by ``run`` and ``reproduce``."""
    from dynsurf.results.result import FIGURE_FORMATS, SERIES_FORMATS

    p.add_argument("--series", choices=SERIES_FORMATS, default=None,
                   help="time-series file format (default: parquet where pyarrow is "
                        "installed, else csv; csv is written with 9 significant digits)")
    p.add_argument("--format", dest="fmt", choices=FIGURE_FORMATS, default="png",
                   help="figure file format (default: png)")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``dynsurf``."""
    ap = argparse.ArgumentParser(
        prog="dynsurf",
        description="Adaptive neural dynamic surface control: simulate scenarios and "
                    "reproduce the published studies.",
        epilog=EXIT_CODES_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--version", action="version", version=f"dynsurf {_version()}")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    sub.add_parser("list", help="list the built-in scenarios with their description")

    run = sub.add_parser("run", help="simulate one scenario and print its status and metrics",
                         epilog=EXIT_CODES_HELP,
                         formatter_class=argparse.RawDescriptionHelpFormatter)
    run.add_argument("scenario", metavar="FILE_OR_NAME",
                     help="a TOML file or a built-in name such as chen2016/smd-case1")
    run.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                     help="override a field by dotted path, e.g. actuator.v_max=10 or "
                          "controller.k[1]=8 (value parsed as TOML); repeatable")
    run.add_argument("--out", type=Path, metavar="DIR",
                     help="write the time series, a JSON summary and a plot here, named "
                          "SCENARIO[-HASH] (HASH: 8 hex digits of the --set overrides)")
    run.add_argument("--force", action="store_true",
                     help="overwrite the files of an identical earlier run in --out "
                          "(without it, such a run is refused with exit code 2)")
    _add_output_options(run)

    rep = sub.add_parser("reproduce", help="reproduce a paper's study: tables, figures, "
                                           "metrics.csv",
                         epilog=EXIT_CODES_HELP,
                         formatter_class=argparse.RawDescriptionHelpFormatter)
    rep.add_argument("study", nargs="?", default="all", choices=[*STUDIES, "all"],
                     help="which study (default: all)")
    rep.add_argument("--out", type=Path, default=Path("out"), metavar="DIR",
                     help="output folder (default: ./out)")
    rep.add_argument("--workers", type=_positive_int, default=None, metavar="N",
                     help="worker processes per study (default: $DYNSURF_WORKERS, else the "
                          "cores this process may use)")
    rep.add_argument("--quick", action="store_true",
                     help="test mode: horizons cut short, numbers not meaningful (also "
                          f"${QUICK_ENV}=1)")
    _add_output_options(rep)

    pre = sub.add_parser("precompile", help="compile the step loops into the cache now "
                                            "(once per install: later runs start warm)")
    pre.add_argument("families", nargs="*", metavar="FAMILY",
                     help="closed-loop families (default: all: chen2016 liu2016)")
    pre.add_argument("--target", dest="targets", action="append", default=None,
                     choices=PRECOMPILE_TARGETS,
                     help="what to compile: rk4 (the default; what run, reproduce, sweeps and "
                          "tuning use), kinks (rk4 with simulation.locate_kinks), dopri5, "
                          "realtime; repeatable")
    pre.add_argument("--jobs", type=_positive_int, default=None, metavar="N",
                     help="processes at once (default: the cores this process may use)")

    from dynsurf.sweeps.cli import add_sweep_parser

    add_sweep_parser(sub)
    from dynsurf.tuning.cli import add_tune_parser

    add_tune_parser(sub)
    from dynsurf.tuning.calibrate_cli import add_calibrate_parser

    add_calibrate_parser(sub)
    from dynsurf.reports.cli import add_report_parser

    add_report_parser(sub)
    return ap


# ----------------------------------------------------------------------------- list
def cmd_list(stdout: TextIO) -> int:
    """Print every built-in scenario with its description."""
    from dynsurf.scenarios.loader import builtin_names, resolve

    names = builtin_names()
    width = max((len(n) for n in names), default=0)
    for name in names:
        try:
            raw = tomllib.loads(resolve(name).read_text(encoding="utf-8"))
            desc = str(raw.get("scenario", {}).get("description", ""))
        except (OSError, tomllib.TOMLDecodeError) as err:
            desc = f"(unreadable: {err})"
        print(f"{name:<{width}}  {desc}", file=stdout)
    return 0


# ----------------------------------------------------------------------------- run
def parse_sets(items: list[str]) -> dict[str, Any]:
    """Turn ``["a.b=1", "c=[1, 2]"]`` into ``{"a.b": 1, "c": [1, 2]}`` (TOML values)."""
    from dynsurf.scenarios.loader import parse_value

    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise CliError(f"--set {item!r}: expected KEY=VALUE, e.g. actuator.v_max=10")
        if not text.strip():
            raise CliError(f"--set {key}: empty value (write KEY=VALUE)")
        out[key] = parse_value(text.strip())
    return out


def _stem(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_") or "run"


def _fmt(v: float) -> str:
    return "nan" if math.isnan(v) else f"{v:.6g}"


def _loops(names: list[str]) -> list[tuple[str, str, str]]:
    """``(label, error signal, input signal)`` of a SISO result or of each MIMO subsystem."""
    from dynsurf.results.result import loops

    return loops(names)


def _check_out_dir(out: Path) -> None:
    """Refuse an ``--out`` that exists and is not a folder (exit code 5)."""
    from dynsurf.core.atomic import OutputError

    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out}: exists and is not a directory")


def overrides_hash(overrides: dict[str, Any]) -> str:
    """8 hex digits identifying a set of ``--set`` overrides (order does not matter)."""
    import hashlib
    import json

    text = json.dumps(overrides, sort_keys=True, separators=(",", ":"), default=repr)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:8]


def run_stem(name: str, overrides: dict[str, Any]) -> str:
    """File name stem of ``dynsurf run --out``: ``SCENARIO`` or ``SCENARIO-HASH``."""
    stem = _stem(name)
    return f"{stem}-{overrides_hash(overrides)}" if overrides else stem


def _plain_value(v: Any) -> str:
    """A value as TOML-like text for the console (lists inline, floats with ``g``)."""
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_plain_value(x) for x in v) + "]"
    if isinstance(v, str):
        return repr(v)
    return str(v)


def _print_overrides(sc: Any, overrides: dict[str, Any], stdout: TextIO) -> None:
    """Each override with the value the run used (read back from the validated scenario)."""
    from dynsurf.scenarios.loader import ScenarioError, get_path, scenario_dict

    data = scenario_dict(sc)
    width = max(len(k) for k in overrides)
    print(f"overrides (--set, {len(overrides)}):", file=stdout)
    for key in overrides:
        try:
            value = _plain_value(get_path(data, key))
        except ScenarioError:
            value = _plain_value(overrides[key])
        note = sc.provenance.get(key, {}).get("note", "")
        print(f"  {key:<{width}} = {value}" + (f"  ({note})" if note else ""), file=stdout)


def _plant_kind(res: Any) -> str:
    """The plant that ran: its ``type`` (``expr``, ``python``, ``function``, …)."""
    return str(res.scenario.get("plant", {}).get("type", "?"))


def cmd_run(args: argparse.Namespace, stdout: TextIO) -> int:
    """Simulate one scenario; print what ran (overrides included), status and metrics.

    With ``--out``, the files are named :func:`run_stem` (scenario + hash of the overrides),
    so runs with other overrides sit side by side; an identical run already there is
    refused (exit 2) unless ``--force``.  Returns :data:`EXIT_OK`, or :data:`EXIT_STOPPED`
    when the run stopped early (its partial results are printed and written all the same).
    ``--out`` files are written together (:class:`~dynsurf.core.atomic.FileSet`); a failed
    write raises ``OutputError`` (exit 5).
    """
    import dynsurf as ds
    from dynsurf.results.result import default_series_format
    from dynsurf.scenarios.loader import ScenarioError, with_overrides

    overrides = parse_sets(args.sets)
    series = getattr(args, "series", None) or default_series_format()
    fmt = getattr(args, "fmt", "png")
    try:
        sc = ds.load(args.scenario)
        if overrides:
            sc = with_overrides(sc, overrides, src=f"{args.scenario} (--set)")
    except ScenarioError as err:
        raise CliError(str(err)) from None
    stem = run_stem(sc.scenario.name, overrides)
    if args.out is not None:
        _check_out_dir(args.out)
        _refuse_overwrite(args.out, stem, bool(getattr(args, "force", False)))
    try:
        res = ds.simulate(sc, on_failure="ignore")
    except ValueError as err:
        raise CliError(f"{args.scenario}: {err}".replace("\n", " ")) from None
    print(f"scenario: {sc.scenario.name} (plant: {_plant_kind(res)})", file=stdout)
    if sc.scenario.description:
        tail = " [the scenario's text; overridden values below]" if overrides else ""
        print(f"  description: {sc.scenario.description}{tail}", file=stdout)
    if overrides:
        _print_overrides(sc, overrides, stdout)
    s = sc.simulation
    print(f"settings: t_final = {s.t_final:g} s, dt = {s.dt:g} s, solver = {s.solver}, "
          f"timing = {s.timing}, wall = {res.settings.get('wall_time_s', math.nan):.3g} s",
          file=stdout)
    print(f"status: {res.status.message}", file=stdout)
    for label, err, ctl in _loops(res.names):
        met = res.metrics(error=err, control=ctl)
        if label:
            print(f"{label} ({err}, {ctl}):", file=stdout)
        width = max(len(k) for k in met)
        for k, v in met.items():
            print(f"  {k:<{width}} = {_fmt(v)}", file=stdout)
    if args.out is not None:
        _write_run(res, args.out, stem, stdout, series=series, fmt=fmt)
    if not res.ok:
        print(f"dynsurf: run stopped early: {res.status.message}", file=sys.stderr)
        return EXIT_STOPPED
    return EXIT_OK


#: Suffixes of the files ``dynsurf run --out`` writes for one stem.
_RUN_SUFFIXES = (".csv", ".parquet", ".json", ".png", ".svg", ".pdf")


def _refuse_overwrite(out: Path, stem: str, force: bool) -> None:
    """A :class:`CliError` when ``out`` already holds files of ``stem`` (unless ``force``)."""
    if force or not out.is_dir():
        return
    there = [out / f"{stem}{suf}" for suf in _RUN_SUFFIXES if (out / f"{stem}{suf}").exists()]
    if there:
        raise CliError(f"--out {out}: {there[0].name} exists (the same scenario and "
                       "overrides ran before); pass --force to overwrite it")


def _write_run(res: Any, out: Path, stem: str, stdout: TextIO, *, series: str = "csv",
               fmt: str = "png") -> None:
    """Write ``stem.parquet|csv``, ``stem.json`` and ``stem.png|svg|pdf`` into ``out``, all
    or none.

    Raises
    ------
    dynsurf.core.atomic.OutputError
        A file could not be written; the previous files of ``stem`` are intact.
    """
    from dynsurf.core.atomic import FileSet
    from dynsurf.plots import savefig
    from dynsurf.results.result import parquet_available

    _check_out_dir(out)
    if series == "parquet" and not parquet_available():
        print("note: pyarrow is not installed, writing the series as CSV "
              "(pip install 'dynsurf[sweep]' for Parquet)", file=stdout)
        series = "csv"
    fig = res.plot()
    try:
        with FileSet() as fs:
            res.save(out, stem=stem, files=fs, series=series)
            pic = fs.write_with(out / f"{stem}.{fmt}", lambda fh: savefig(fig, fh, fmt))
    finally:
        if "matplotlib.pyplot" in sys.modules:  # a pyplot figure only when pyplot is in use
            sys.modules["matplotlib.pyplot"].close(fig)
    suffix = ".parquet" if series == "parquet" else ".csv"
    print(f"wrote {out / (stem + suffix)}, {out / (stem + '.json')}, {pic}", file=stdout)


# ----------------------------------------------------------------------------- reproduce
def _study_module(name: str) -> Any | None:
    """Import ``dynsurf.studies.<name>``; ``None`` when the module does not exist."""
    modname = f"dynsurf.studies.{name}"
    try:
        return importlib.import_module(modname)
    except ModuleNotFoundError as err:
        if err.name is not None and (err.name == modname or modname.startswith(err.name)):
            return None
        raise


def cmd_reproduce(args: argparse.Namespace, stdout: TextIO, stderr: TextIO) -> int:
    """Run one or every study; print the tables; write ``DIR/metrics.csv``.

    Several studies run at once, each in its own process (:func:`studies.common.run_studies`);
    their progress shares one counter line on ``stderr``, and their tables are printed in
    the order of :data:`STUDIES` once all have finished.  A study that fails is reported by
    name on ``stderr``, the others' tables and rows are still written, and the exit code is 1
    (5 when every failure was an output that could not be written).  An ``--out`` that
    cannot be written (a file, a read-only file system) is refused before any study runs.
    """
    from dynsurf.studies.common import StudyFailure, run_studies, write_metrics_csv

    quick = bool(args.quick) or os.environ.get(QUICK_ENV, "") not in ("", "0")
    names = list(STUDIES) if args.study == "all" else [args.study]
    modules: dict[str, Any] = {}
    missing: list[str] = []
    for name in names:
        try:
            mod = _study_module(name)
        except Exception as err:  # noqa: BLE001 - a broken study must not stop the others
            print(f"dynsurf: study {name} is unavailable: cannot import it "
                  f"({type(err).__name__}: {err})", file=stderr)
            missing.append(name)
            continue
        if mod is None or not hasattr(mod, "reproduce"):
            print(f"dynsurf: study {name} is unavailable in this installation "
                  f"(no module dynsurf.studies.{name}); skipping it", file=stderr)
            missing.append(name)
            continue
        modules[name] = mod
    totals = [getattr(m, "planned_runs", None) for m in modules.values()]
    total = None
    if all(callable(t) for t in totals):
        total = sum(int(t(quick)) for t in totals)  # type: ignore[misc]
    _check_writable(args.out)
    if modules:  # every study draws figures: import matplotlib once, before studies fork
        from dynsurf.study_plots import pyplot

        pyplot()
    from dynsurf.results.result import default_series_format, parquet_available

    series = getattr(args, "series", None) or default_series_format()
    if series == "parquet" and not parquet_available():
        print("dynsurf: note: pyarrow is not installed, writing the runs' series as CSV "
              "(pip install 'dynsurf[sweep]' for Parquet)", file=stderr)
        series = "csv"
    options = {"quick": quick, "workers": getattr(args, "workers", None), "series": series,
               "fmt": getattr(args, "fmt", "png")}
    jobs = {name: _reproduce_job(mod, args.out, options) for name, mod in modules.items()}
    bar = ProgressBar(total, "reproduce " + "+".join(jobs), stderr)
    t0 = time.perf_counter()
    try:
        outcomes = run_studies(jobs, bar)
    finally:
        bar.close()  # an interrupt's message starts on its own line
    if len(outcomes) > 1:
        each = ", ".join(f"{n} {o.elapsed_s:.1f} s" for n, o in outcomes.items())
        print(f"dynsurf: {each}; all {time.perf_counter() - t0:.1f} s", file=stderr)
    rows: list[dict[str, Any]] = []
    failed: list[str] = []
    io_failed: list[str] = []
    for name, res in outcomes.items():
        if isinstance(res, StudyFailure):
            print(f"dynsurf: study {name} failed: {res.message}", file=stderr)
            failed.append(name)
            if _is_io_failure(res.message):
                io_failed.append(name)
            continue
        rows += list(res.rows)
        print(res.text, file=stdout)
        print(file=stdout)
    if rows:
        try:
            path = write_metrics_csv(rows, args.out / "metrics.csv")
        except OSError as err:
            raise _output_error(err, args.out / "metrics.csv") from None
        print(f"wrote {path} ({len(rows)} rows)", file=stdout)
        from dynsurf.reports.cli import report_after_reproduce

        report_after_reproduce(args, stdout, stderr)
    if failed and len(io_failed) == len(failed):
        return EXIT_OUTPUT
    if failed or (missing and args.study != "all") or not modules:
        return EXIT_FAILED
    return EXIT_OK


#: Exception names (as :class:`StudyFailure` messages start) that mean an I/O failure.
_IO_ERRORS = ("OutputError", "OSError", "PermissionError", "FileExistsError",
              "NotADirectoryError", "IsADirectoryError", "FileNotFoundError")


def _is_io_failure(message: str) -> bool:
    """True when a study's failure message is an output (I/O) error."""
    return message.split(":", 1)[0].strip() in _IO_ERRORS


def _output_error(err: OSError, path: Path) -> Exception:
    """An :class:`~dynsurf.core.atomic.OutputError` naming ``path`` (or the error's file)."""
    from dynsurf.core.atomic import OutputError

    if isinstance(err, OutputError):
        return err
    where = err.filename if err.filename is not None else path
    return OutputError(f"{where}: cannot write: {err.strerror or err}")


def _check_writable(out: Path) -> None:
    """Create ``out`` and write (then remove) a probe file there, or raise ``OutputError``."""
    from dynsurf.core.atomic import write_text

    _check_out_dir(out)
    probe = out / ".dynsurf-write-probe"
    try:
        out.mkdir(parents=True, exist_ok=True)
        write_text(probe, "")
        probe.unlink()
    except OSError as err:
        raise _output_error(err, out) from None


def _reproduce_job(mod: Any, out: Path, options: dict[str, Any]) -> StudyJob:
    """``progress -> mod.reproduce(out, progress, **options)``.

    Only the options the study's ``reproduce`` takes are passed, and only when they differ
    from the defaults (``quick=False``, ``workers=None``, ``fmt="png"``): a study written
    before an option existed still runs.
    """
    params = inspect.signature(mod.reproduce).parameters
    defaults = {"quick": False, "workers": None, "fmt": "png"}
    kwargs = {k: v for k, v in options.items()
              if k in params and (k not in defaults or v != defaults[k])}
    def job(progress: Progress) -> StudyOutput:
        return mod.reproduce(out, progress, **kwargs)

    return job


# ----------------------------------------------------------------------------- precompile
def cmd_precompile(args: argparse.Namespace, stdout: TextIO) -> int:
    """``dynsurf precompile``: one line per family and target; 1 if any failed."""
    from dynsurf._numba_cache import cache_root
    from dynsurf.engine.precompile import families, precompile
    from dynsurf.scenarios.loader import suggest

    known = families()
    for f in args.families:
        if f not in known:
            hint = suggest(f, known)
            raise CliError(f"unknown family {f!r} (known: {', '.join(known)}){hint}")

    def line(r: Any) -> None:
        what = f"{r.family} {r.target}"
        if r.error is not None:
            print(f"{what}: failed after {r.seconds:.1f} s: {r.error}", file=stdout)
        elif r.cached:
            print(f"{what}: already cached ({r.seconds:.1f} s to load)", file=stdout)
        else:
            print(f"{what}: compiled in {r.seconds:.1f} s", file=stdout)
        stdout.flush()

    t0 = time.perf_counter()
    results = precompile(args.families or None, args.targets or ["rk4"], args.jobs,
                         report=line)
    try:
        where = str(cache_root())
    except OSError:
        where = "none usable (compiled code is not kept)"
    print(f"done in {time.perf_counter() - t0:.1f} s; cache: {where}", file=stdout)
    return 1 if any(r.error is not None for r in results) else 0


# ----------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``dynsurf`` command; returns the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a usage error argparse printed
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    stdout, stderr = sys.stdout, sys.stderr
    from dynsurf.core.atomic import OutputError

    try:
        if args.command == "list":
            return cmd_list(stdout)
        if args.command == "run":
            return cmd_run(args, stdout)
        if args.command == "precompile":
            return cmd_precompile(args, stdout)
        if args.command in ("sweep", "tune", "calibrate", "report"):
            return args.func(args)
        return cmd_reproduce(args, stdout, stderr)
    except CliError as err:
        print(f"dynsurf: error: {err}", file=stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("dynsurf: interrupted", file=stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # e.g. `dynsurf list | head`: stop quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1
    except OutputError as err:
        print(f"dynsurf: error: {' '.join(str(err).split())}", file=stderr)
        return EXIT_OUTPUT
    except OSError as err:  # any other I/O failure: one line, never a traceback
        where = f"{err.filename}: " if err.filename is not None else ""
        print(f"dynsurf: error: {where}{err.strerror or err}", file=stderr)
        return EXIT_OUTPUT


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
