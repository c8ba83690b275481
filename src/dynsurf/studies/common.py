"""What every paper study returns, the shared ``metrics.csv`` writer, and running studies.

:func:`run_studies` runs several studies at once, each in its own forked process: a study
compiles only its own closed-loop family, so on a cold start the families compile in parallel,
and a study's figures are drawn while another one simulates.  The processes report back over
pipes, so only the calling process writes progress, and a study that fails (or whose process
dies) is reported by name without stopping the others.
"""

from __future__ import annotations

import csv
import math
import multiprocessing as mp
import signal
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any

Progress = Callable[[str], None]
#: A study to run: called with a progress callback, returns the study's output.
StudyJob = Callable[[Progress], "StudyOutput"]

#: Column order of ``metrics.csv``: P1 columns first, then P2 columns; a row leaves the
#: columns of the other paper empty.
P1_COLUMNS = ["study", "case", "scheme", "v_max", "horizon", "dt", "IAE", "ISDE", "IAV", "ISDV",
              "paper_IAE", "paper_ISDE", "paper_IAV", "paper_ISDV"]
P2_COLUMNS = ["subsystem", "min_margin", "min_rel_margin", "t_min_margin", "t_first_violation",
              "t_end", "max_abs_v", "max_abs_u", "rms_e_last5", "guard_steps"]
EXTRA_COLUMNS = ["status", "status_message"]


@dataclass
class StudyOutput:
    """Result of one paper reproduction.

    Attributes
    ----------
    rows : list of dict
        One row per run (P1) or per run and subsystem (P2), keyed by the column names above.
    text : str
        The tables as printed to the terminal.
    files : list of Path
        Figures, time series and reports written.
    elapsed_s : float
        Wall time of the study, set by :func:`run_studies` (nan otherwise).
    """

    rows: list[dict[str, Any]] = field(default_factory=list)
    text: str = ""
    files: list[Path] = field(default_factory=list)
    elapsed_s: float = math.nan


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.10g}"
    return str(v)


def write_metrics_csv(rows: list[dict[str, Any]], path: Path) -> Path:
    """Write rows with the fixed column order (unknown keys appended at the end)."""
    cols = list(P1_COLUMNS)
    if any("subsystem" in r for r in rows):
        cols += P2_COLUMNS
    cols += EXTRA_COLUMNS
    for r in rows:
        for k in r:
            if k not in cols:
                cols.append(k)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="", encoding="utf-8") as fh:
        wr = csv.writer(fh)
        wr.writerow(cols)
        for r in rows:
            wr.writerow([_cell(r.get(c)) for c in cols])
    return path


@dataclass(frozen=True)
class StudyFailure:
    """A study that raised, or whose process ended without a result.

    Attributes
    ----------
    name : str
        The study.
    message : str
        One line: the exception type and message, or how the process ended.
    elapsed_s : float
        Wall time until the failure was known.
    """

    name: str
    message: str
    elapsed_s: float = math.nan


def _describe(err: BaseException) -> str:
    return f"{type(err).__name__}: {err}".replace("\n", " ")


def can_fork() -> bool:
    """True where worker processes can be forked (Linux): they inherit the loaded engine."""
    return sys.platform.startswith("linux") and "fork" in mp.get_all_start_methods()


def _study_process(job: StudyJob, conn: Connection) -> None:
    """Body of a study's process: run it, send progress lines and then its outcome."""

    def progress(message: str) -> None:
        conn.send(("progress", message))

    try:
        out: StudyOutput | StudyFailure = job(progress)
    except BaseException as err:  # noqa: BLE001 - everything is reported to the parent
        out = StudyFailure("", _describe(err))
    try:
        conn.send(("result", out))
    except Exception as err:  # noqa: BLE001 - e.g. an output that cannot be pickled
        conn.send(("result", StudyFailure("", f"cannot send its result: {_describe(err)}")))
    conn.close()


def _signal_name(code: int) -> str:
    try:
        return f"killed by {signal.Signals(-code).name}"
    except ValueError:
        return f"killed by signal {-code}"


def run_studies(jobs: Mapping[str, StudyJob], progress: Progress,
                concurrent: bool = True) -> dict[str, StudyOutput | StudyFailure]:
    """Run studies, each in its own process when ``concurrent`` and there are several.

    Parameters
    ----------
    jobs : mapping of name to callable
        Each called once with a progress callback; returns the study's :class:`StudyOutput`.
    progress : callable
        Receives every progress line of every study, always in this process.
    concurrent : bool
        Run the studies at once in forked processes (where fork exists); otherwise one after
        the other in this process.

    Returns
    -------
    dict
        Per study, in the order of ``jobs``: its output, or a :class:`StudyFailure` (an
        exception the study raised, or its process ending without a result), each with its
        ``elapsed_s`` (from the start of all studies when they run at once).
    """
    results: dict[str, StudyOutput | StudyFailure] = {}
    t0 = time.perf_counter()
    if not concurrent or len(jobs) < 2 or not can_fork():
        for name, job in jobs.items():
            t_start = time.perf_counter()
            try:
                out: StudyOutput | StudyFailure = job(progress)
            except Exception as err:  # noqa: BLE001 - report it, run the other studies
                out = StudyFailure(name, _describe(err))
            results[name] = replace(out, elapsed_s=time.perf_counter() - t_start)
        return results
    ctx = mp.get_context("fork")
    live: dict[str, tuple[Any, Connection]] = {}
    closed: set[str] = set()
    for stream in (sys.stdout, sys.stderr):  # a fork must not inherit unwritten output
        stream.flush()
    try:
        for name, job in jobs.items():
            reader, writer = ctx.Pipe(duplex=False)
            proc = ctx.Process(target=_study_process, args=(job, writer),
                               name=f"dynsurf-{name}")
            proc.start()
            writer.close()
            live[name] = (proc, reader)
        while live:
            wait([r for n, (_, r) in live.items() if n not in closed]
                 + [p.sentinel for p, _ in live.values()])
            for name, (proc, reader) in list(live.items()):
                outcome = _drain(name, reader, progress, closed)
                if outcome is None and proc.exitcode is not None:
                    outcome = _drain(name, reader, progress, closed)  # sent just before exit
                    if outcome is None:
                        code = proc.exitcode
                        how = f"exit code {code}" if code >= 0 else _signal_name(code)
                        outcome = StudyFailure(name, f"its process ended ({how}) without "
                                                     "a result")
                if outcome is not None:
                    results[name] = replace(outcome, elapsed_s=time.perf_counter() - t0)
                    proc.join()
                    reader.close()
                    del live[name]
    finally:
        for proc, reader in live.values():  # only after an interruption
            proc.terminate()
            proc.join()
            reader.close()
    return {name: results[name] for name in jobs}


def _drain(name: str, reader: Connection, progress: Progress,
           closed: set[str]) -> StudyOutput | StudyFailure | None:
    """Forward the progress lines waiting on ``reader``; return the outcome if it came."""
    while name not in closed and reader.poll():
        try:
            kind, payload = reader.recv()
        except EOFError:
            closed.add(name)
            break
        if kind == "progress":
            progress(payload)
        elif isinstance(payload, StudyFailure):
            return StudyFailure(name, payload.message)
        else:
            return payload
    return None
