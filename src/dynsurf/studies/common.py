"""What every paper study returns, the shared ``metrics.csv`` writer, and running studies.

:func:`run_studies` runs several studies at once, each in its own forked process: a study
compiles only its own closed-loop family, so on a cold start the families compile in parallel,
and a study's figures are drawn while another one simulates.  The processes report back over
pipes, so only the calling process writes progress, and a study that fails (or whose process
dies) is reported by name without stopping the others.

Child processes never outlive the command that started them (also used by the sweep pool,
:mod:`dynsurf.sweeps.executors`):

* every child calls :func:`die_with_parent`: on Linux the kernel sends it ``SIGKILL`` when its
  parent ends (``prctl(PR_SET_PDEATHSIG)``), so even a ``SIGKILL`` of the parent leaves
  nothing behind; elsewhere a watchdog thread ends the child when its parent changes.  The
  children of the studies call it through a ``multiprocessing`` after-fork hook, so the
  worker pools a study forks itself are covered too;
* children ignore ``SIGINT`` (a Ctrl-C reaches the whole terminal process group): the parent
  decides, with :func:`stop_children_on_signals`, which stops its children at once on
  ``SIGINT``, ``SIGTERM`` or ``SIGHUP`` and unwinds (``KeyboardInterrupt``, exit 130, or
  :class:`Terminated`, exit 128 + signal, with a one-line message).
"""

from __future__ import annotations

import contextlib
import csv
import io
import math
import multiprocessing as mp
import multiprocessing.util
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field, replace
from multiprocessing.connection import Connection, wait
from pathlib import Path
from types import FrameType
from typing import IO, Any

from dynsurf.core.atomic import write_with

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


#: Widest line of the text tables (``tables.txt``, ``table.txt``, the console).
MAX_WIDTH = 100
#: Environment variable: worker processes of ``dynsurf reproduce`` (``--workers`` wins).
WORKERS_ENV = "DYNSURF_WORKERS"


def available_cpus() -> int:
    """CPU cores this process may run on (its affinity mask / cgroup), at least 1."""
    count = getattr(os, "process_cpu_count", None)  # Python >= 3.13
    if count is not None:
        n = count()
    elif hasattr(os, "sched_getaffinity"):
        n = len(os.sched_getaffinity(0))
    else:  # pragma: no cover - platforms without affinity
        n = os.cpu_count()
    return max(1, int(n or 1))


def default_workers() -> int:
    """Worker processes of a study: ``$DYNSURF_WORKERS`` if set, else :func:`available_cpus`.

    Raises
    ------
    ValueError
        ``DYNSURF_WORKERS`` is not a whole number >= 1 (one line naming it).
    """
    env = os.environ.get(WORKERS_ENV, "").strip()
    if env:
        try:
            n = int(env)
        except ValueError:
            n = 0
        if n < 1:
            raise ValueError(f"{WORKERS_ENV} must be a whole number >= 1 (got {env!r})")
        return n
    return available_cpus()


def series_file(res: Any, stem: Path, series: str = "csv") -> Path:
    """Write ``res`` (a :class:`~dynsurf.results.result.Result`) as ``stem.csv`` (with
    :data:`~dynsurf.results.result.CSV_FLOAT_FORMAT`) or ``stem.parquet``; return the path."""
    from dynsurf.results.result import CSV_FLOAT_FORMAT, SERIES_FORMATS

    if series == "parquet":
        return res.to_parquet(stem.with_name(stem.name + ".parquet"))
    if series == "csv":
        return res.to_csv(stem.with_name(stem.name + ".csv"), float_format=CSV_FLOAT_FORMAT)
    raise ValueError(f"series must be one of {', '.join(SERIES_FORMATS)} (got {series!r})")


def split_table(lines: list[str], cuts: list[int], width: int = MAX_WIDTH) -> list[str]:
    """Split a fixed-width text table into blocks no wider than ``width``.

    Parameters
    ----------
    lines : list of str
        The header and body lines, aligned in columns.
    cuts : list of int
        Column boundaries: ``line[:cuts[0]]`` is the row label, repeated in every block;
        ``line[cuts[k]:cuts[k + 1]]`` is the k-th column group; ``line[cuts[-1]:]`` is a tail
        (flags, a status) kept at the end of the last block.
    width : int
        Widest block line.

    Returns
    -------
    list of str
        The blocks, one after the other, separated by an empty line (the lines unchanged
        when they already fit).
    """
    if all(len(ln) <= width for ln in lines) or len(cuts) < 2:
        return lines
    lead = cuts[0]
    widths = [b - a for a, b in zip(cuts, cuts[1:], strict=False)]
    tail = max(len(ln) - cuts[-1] for ln in lines)
    n = len(widths)
    for k in range(1, n + 1):  # fewest blocks of near-equal size that fit
        per = -(-n // k)
        groups = [list(range(i, min(n, i + per))) for i in range(0, n, per)]
        sizes = [lead + sum(widths[j] for j in g) for g in groups]
        sizes[-1] += tail
        if max(sizes) <= width:
            break
    out: list[str] = []
    for b, g in enumerate(groups):
        if b:
            out.append("")
        for ln in lines:
            body = "".join(ln[cuts[j]:cuts[j + 1]] for j in g)
            end = ln[cuts[-1]:] if b == len(groups) - 1 else ""
            out.append((ln[:lead] + body + end).rstrip())
    return out


def fit_width(text: str, width: int = MAX_WIDTH) -> str:
    """Wrap every line of ``text`` longer than ``width`` at spaces; a continuation keeps
    the line's indentation plus four spaces.  Lines that fit are unchanged."""
    import textwrap

    out: list[str] = []
    for line in text.splitlines():
        if len(line) <= width:
            out.append(line)
            continue
        indent = line[:len(line) - len(line.lstrip(" "))]
        out += textwrap.wrap(line.strip(), width=width, initial_indent=indent,
                             subsequent_indent=indent + "    ", break_long_words=True,
                             break_on_hyphens=False)
    return "\n".join(out)


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.10g}"
    return str(v)


def write_metrics_csv(rows: list[dict[str, Any]], path: Path) -> Path:
    """Write rows with the fixed column order (unknown keys appended at the end).

    The file is written atomically (:func:`dynsurf.core.atomic.write_with`): it holds every
    row or keeps its previous content.

    Raises
    ------
    dynsurf.core.atomic.OutputError
        One line naming the file, when it cannot be written.
    """
    cols = list(P1_COLUMNS)
    if any("subsystem" in r for r in rows):
        cols += P2_COLUMNS
    cols += EXTRA_COLUMNS
    for r in rows:
        for k in r:
            if k not in cols:
                cols.append(k)

    def write(fh: IO[bytes]) -> None:
        text = io.TextIOWrapper(fh, encoding="utf-8", newline="", write_through=True)
        wr = csv.writer(text)
        wr.writerow(cols)
        for r in rows:
            wr.writerow([_cell(r.get(c)) for c in cols])
        text.detach()  # leave the binary file open for write_with to flush and rename

    write_with(path, write)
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


# ----------------------------------------------------------------------------- figures
#: The figure tasks of the running :func:`draw_figures` call (forked workers inherit them).
_FIGURE_TASKS: list[Callable[[], Path]] = []


def _draw_group(indices: list[int]) -> list[tuple[int, Path]]:
    """Draw the tasks ``indices`` of :data:`_FIGURE_TASKS`, in order, reusing figures."""
    from dynsurf import study_plots as sp

    with sp.recycling():
        return [(i, _FIGURE_TASKS[i]()) for i in indices]


def figure_task(draw: Callable[[], Any], path: Path, fmt: str) -> Callable[[], Path]:
    """A task for :func:`draw_figures`: draw the figure, write it as ``fmt``, return the path."""
    from dynsurf import study_plots as sp

    return lambda: sp.save(draw(), path, fmt=fmt)


def draw_figures(tasks: list[Callable[[], Path]], keys: list[str], workers: int) -> list[Path]:
    """Run a study's figure tasks, grouped by key, in parallel forked processes; the paths in
    task order.

    Each task draws and writes one figure and returns its path (:func:`figure_task`); ``keys``
    names each task's group (a case, a law), and the keys are dealt between up to ``workers``
    processes (:func:`figure_groups`).  The tasks of a group run in one process inside one
    :func:`dynsurf.study_plots.recycling` block (a figure of the same shape is reused: the same
    pixels as a fresh one, so the files are the same however the tasks are grouped).  With
    ``workers > 1``, more than one group and forking available, forked processes draw the
    groups (the study's results are inherited, not copied), which lets a study's figures use a
    core another study has finished with; a task's exception is raised here as if it had run
    here, and if the processes cannot be had or one dies, every task is drawn in this process
    instead.  Otherwise all tasks run here, in one block.
    """
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    global _FIGURE_TASKS
    groups = figure_groups(keys, workers)
    everything = list(range(len(tasks)))
    _FIGURE_TASKS = list(tasks)
    try:
        if workers > 1 and len(groups) > 1 and can_fork():
            try:
                with ProcessPoolExecutor(max_workers=min(workers, len(groups)),
                                         mp_context=mp.get_context("fork")) as ex:
                    futs = [ex.submit(_draw_group, g) for g in groups]
                    done = dict(pair for f in futs for pair in f.result())
                return [done[i] for i in everything]
            except (OSError, BrokenProcessPool):
                pass  # no worker processes to be had: draw them here
        return [path for _, path in _draw_group(everything)]
    finally:
        _FIGURE_TASKS = []


def figure_groups(keys: list[str], workers: int) -> list[list[int]]:
    """Task indices grouped by key (a case, a variant): the keys dealt round-robin into at
    most ``workers`` groups in their first-seen order, each group in task order."""
    order: list[str] = []
    by_key: dict[str, list[int]] = {}
    for i, k in enumerate(keys):
        if k not in by_key:
            order.append(k)
            by_key[k] = []
        by_key[k].append(i)
    n = max(1, min(workers, len(order)))
    out: list[list[int]] = [[] for _ in range(n)]
    for j, k in enumerate(order):
        out[j % n] += by_key[k]
    return [sorted(g) for g in out]


# ----------------------------------------------------------------------------- lifetimes
#: Seconds between two looks at the parent's pid by the watchdog thread (no ``prctl``).
WATCH_PARENT_S = 0.5
#: Seconds a child gets to end after ``SIGTERM`` before it is killed.
STOP_GRACE_S = 2.0
#: Seconds a study's process gets to exit once its result is in.
EXIT_AFTER_RESULT_S = 10.0
_PR_SET_PDEATHSIG = 1


class Terminated(SystemExit):
    """``SIGTERM`` or ``SIGHUP`` arrived: unwind (``finally`` blocks run), then exit.

    A :class:`SystemExit` whose ``code`` is ``128 + signal`` (143 for ``SIGTERM``), raised in
    the main thread by the handler of :func:`stop_children_on_signals`.

    Attributes
    ----------
    signum : int
        The signal received.
    """

    def __init__(self, signum: int) -> None:
        super().__init__(128 + int(signum))
        self.signum = int(signum)


def _set_parent_death_signal(sig: int) -> bool:
    """Have the kernel send ``sig`` to this process when its parent ends (Linux only)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        return int(libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0)) == 0
    except (OSError, AttributeError, TypeError, ValueError):
        return False


def _watch_parent(parent_pid: int, period: float) -> None:
    """Body of the watchdog thread: end this process once its parent has changed."""
    while True:
        time.sleep(period)
        if os.getppid() != parent_pid:
            os._exit(1)


def _child_signals() -> None:
    """In a child: ignore ``SIGINT`` (the parent stops its children), default ``SIGTERM``."""
    if threading.current_thread() is not threading.main_thread():
        return
    with contextlib.suppress(ValueError, OSError):
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        if hasattr(signal, "SIGHUP"):
            signal.signal(signal.SIGHUP, signal.SIG_DFL)


def die_with_parent(parent_pid: int | None = None) -> None:
    """Make this (child) process end when its parent ends, however the parent ends.

    Call it first thing in a child process (a pool ``initializer``, a forked worker).

    Parameters
    ----------
    parent_pid : int, optional
        The process that started this one (default: the current parent).  When it has
        already ended, this process ends at once.

    Notes
    -----
    On Linux, ``prctl(PR_SET_PDEATHSIG, SIGKILL)``: the kernel kills this process when the
    thread that started it ends, even when the parent is killed with ``SIGKILL``.  Elsewhere
    (or when ``prctl`` fails) a daemon thread ends this process within
    :data:`WATCH_PARENT_S` of ``os.getppid()`` changing.  In the main thread it also sets
    ``SIGINT`` to be ignored and ``SIGTERM`` / ``SIGHUP`` to their default action: a Ctrl-C
    reaches every process of the terminal, and the parent alone decides (it stops its
    children, :func:`stop_children_on_signals`); a handler inherited through ``fork`` would
    only run between two Python bytecodes, not inside a compiled kernel.
    """
    expected = os.getppid() if parent_pid is None else int(parent_pid)
    _child_signals()
    if not _set_parent_death_signal(signal.SIGKILL):
        threading.Thread(target=_watch_parent, args=(expected, WATCH_PARENT_S), daemon=True,
                         name="dynsurf-watch-parent").start()
    if os.getppid() != expected:  # the parent ended before the death signal was armed
        os._exit(1)


class _AfterFork:
    """A ``multiprocessing`` after-fork hook: each forked child calls :func:`die_with_parent`.

    Registered while an instance is alive (the registry holds it weakly).  A forked child
    inherits the registry, so processes it forks in turn (a study's own worker pool) run the
    hook too.
    """

    def in_child(self) -> None:
        parent = mp.parent_process()
        die_with_parent(parent.pid if parent is not None else None)


@contextlib.contextmanager
def children_die_with_parent() -> Iterator[None]:
    """While active, every process forked by :mod:`multiprocessing` calls :func:`die_with_parent`.

    Covers the processes this process forks and, through the inherited hook, the processes
    they fork (e.g. a ``ProcessPoolExecutor`` with the ``fork`` context inside a study).
    Spawned pools pass :func:`die_with_parent` as their ``initializer`` instead.
    """
    hook = _AfterFork()
    multiprocessing.util.register_after_fork(hook, _AfterFork.in_child)
    try:
        yield
    finally:
        del hook  # the weak registry entry goes with it


def stop_processes(procs: list[Any], grace: float = STOP_GRACE_S) -> None:
    """``SIGTERM`` the live processes, wait up to ``grace`` s, ``SIGKILL`` the rest; reap all.

    Parameters
    ----------
    procs : list of multiprocessing.Process
        Started processes (ended ones are only reaped).
    grace : float
        Seconds they get to end after ``SIGTERM``.
    """
    for p in procs:
        with contextlib.suppress(OSError, ValueError, AttributeError):
            if p.is_alive():
                p.terminate()
    deadline = time.monotonic() + grace
    for p in procs:
        with contextlib.suppress(OSError, ValueError, AssertionError, AttributeError):
            p.join(max(0.0, deadline - time.monotonic()))
    for p in procs:
        with contextlib.suppress(OSError, ValueError, AssertionError, AttributeError):
            if p.is_alive():
                p.kill()
                p.join(5.0)


def _terminate_children(keep: set[int]) -> None:
    """``SIGTERM`` the live :mod:`multiprocessing` children not in ``keep`` (no waiting)."""
    for p in mp.active_children():
        if p.pid not in keep:
            with contextlib.suppress(OSError, ValueError, AttributeError):
                p.terminate()


@contextlib.contextmanager
def stop_children_on_signals(note: str = "") -> Iterator[None]:
    """Turn ``SIGINT`` / ``SIGTERM`` / ``SIGHUP`` into a prompt, clean exit of this process.

    While active (main thread only; a signal whose handler is not the default one is left
    alone), the first such signal sends ``SIGTERM`` at once to every :mod:`multiprocessing`
    child started since the block began (so nothing waits for a child's current work; older
    children, e.g. a cluster of the caller's, are left alone) and raises, in the
    main thread, ``KeyboardInterrupt`` for ``SIGINT`` (exit 130 in the command line) or
    :class:`Terminated` (exit 128 + signal) for the others; the ``finally`` blocks then reap
    the children.  For :class:`Terminated` one line, ``dynsurf: terminated by SIGTERM`` +
    ``note``, goes to stderr.  A second signal while unwinding exits at once (``os._exit``;
    the children end with this process, :func:`die_with_parent`).

    Parameters
    ----------
    note : str
        Appended to the one-line message, e.g. ``"; rerun the same command to resume"``.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    fired: list[int] = []
    older = {p.pid for p in mp.active_children() if p.pid is not None}

    def handler(signum: int, frame: FrameType | None) -> None:
        if fired:
            os._exit(128 + signum)
        fired.append(signum)
        _terminate_children(older)
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        raise Terminated(signum)

    old: dict[int, Any] = {}
    for name in ("SIGINT", "SIGTERM", "SIGHUP"):
        sig = getattr(signal, name, None)
        if sig is None:
            continue
        cur = signal.getsignal(sig)
        default = signal.default_int_handler if name == "SIGINT" else signal.SIG_DFL
        if cur is default:
            old[sig] = signal.signal(sig, handler)
    try:
        yield
    except Terminated as err:
        if fired and err.signum == fired[0]:
            with contextlib.suppress(OSError, ValueError):
                print(f"dynsurf: terminated by {signal.Signals(err.signum).name}{note}",
                      file=sys.stderr, flush=True)
        raise
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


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

    Raises
    ------
    KeyboardInterrupt
        On ``SIGINT`` (Ctrl-C).
    Terminated
        On ``SIGTERM`` / ``SIGHUP`` (a ``SystemExit`` with code 128 + signal).

    Notes
    -----
    No process started here outlives the call, whatever ends it: the study processes, and
    the processes they fork through :mod:`multiprocessing`, die with their parent
    (:func:`die_with_parent`); an interruption stops and reaps them at once
    (:func:`stop_children_on_signals`).
    """
    with children_die_with_parent(), stop_children_on_signals():
        if not concurrent or len(jobs) < 2 or not can_fork():
            return _run_in_process(jobs, progress)
        return _run_forked(jobs, progress)


def _run_in_process(jobs: Mapping[str, StudyJob],
                    progress: Progress) -> dict[str, StudyOutput | StudyFailure]:
    results: dict[str, StudyOutput | StudyFailure] = {}
    for name, job in jobs.items():
        t_start = time.perf_counter()
        try:
            out: StudyOutput | StudyFailure = job(progress)
        except Exception as err:  # noqa: BLE001 - report it, run the other studies
            out = StudyFailure(name, _describe(err))
        results[name] = replace(out, elapsed_s=time.perf_counter() - t_start)
    return results


def _run_forked(jobs: Mapping[str, StudyJob],
                progress: Progress) -> dict[str, StudyOutput | StudyFailure]:
    results: dict[str, StudyOutput | StudyFailure] = {}
    t0 = time.perf_counter()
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
            live[name] = (proc, reader)
            try:
                proc.start()
            finally:
                writer.close()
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
                    proc.join(EXIT_AFTER_RESULT_S)  # a process that hangs on exit is killed
                    stop_processes([proc])
                    reader.close()
                    del live[name]
    finally:
        # only after an interruption: stop and reap the others (never wait on their pipes)
        stop_processes([proc for proc, _ in live.values()])
        for _, reader in live.values():
            with contextlib.suppress(OSError):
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
