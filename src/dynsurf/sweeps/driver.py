"""Run a sweep: plan, skip finished chunks, execute the rest, write each chunk as it lands.

The identity of a sweep is its plan (:attr:`Plan.hash <dynsurf.sweeps.plan.Plan>`: the runs)
and the code computing its rows (:func:`dynsurf.sweeps.plan.code_identity`: dynsurf's version
and source hash).  The manifest lists under ``codes`` every code identity that wrote chunks
(``code`` is the first), and each chunk file names its own in its Parquet metadata
(``dynsurf.code``, :func:`chunk_codes`).  Resuming a directory whose finished chunks another
code computed is refused, unless ``allow_code_change=True`` (``--allow-code-change``) accepts
the mix, which the manifest then records.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from dynsurf.core.atomic import write_text
from dynsurf.progress import ProgressBar
from dynsurf.scenarios.loader import scenario_dict, with_overrides
from dynsurf.studies.common import available_cpus, stop_children_on_signals
from dynsurf.sweeps import executors as ex
from dynsurf.sweeps.plan import Plan, make_plan
from dynsurf.sweeps.spec import LoadedSpec, SweepError, load_spec
from dynsurf.sweeps.store import MANIFEST, Store, pyarrow, read_manifest

#: Parquet metadata key of a chunk file naming the code that computed it.
CODE_KEY = b"dynsurf.code"
#: Added to the message of a ``SIGTERM`` that stops a sweep.
_RESUME_NOTE = "; finished chunks are kept, rerun the same command to resume"


@dataclass
class SweepReport:
    """What a call to :func:`run_sweep` did.

    Attributes
    ----------
    out : Path
        The results directory.
    n_runs, n_chunks : int
        Size of the sweep.
    skipped : int
        Chunks already finished by an earlier run (not recomputed).
    computed : int
        Chunks computed and written now.
    failed : list of Failure
        Chunks that could not be computed (rerun the same command to retry them).
    wall_s : float
        Wall time of this call.
    status_counts : dict
        Runs written now, by status (``ok``, ``diverged``, ``error`` …).
    codes : list of str
        Code identities that computed the stored rows, first first (as in the manifest):
        one, unless ``allow_code_change`` accepted a mix.
    """

    out: Path
    n_runs: int
    n_chunks: int
    skipped: int = 0
    computed: int = 0
    failed: list[ex.Failure] = field(default_factory=list)
    wall_s: float = 0.0
    status_counts: dict[str, int] = field(default_factory=dict)
    codes: list[str] = field(default_factory=list)

    @property
    def complete(self) -> bool:
        """True when every chunk of the sweep is in the store."""
        return self.skipped + self.computed == self.n_chunks


def default_out(loaded: LoadedSpec) -> Path:
    """``out/sweeps/<name>`` (the default ``--out``)."""
    return Path("out") / "sweeps" / loaded.name


def warm_up(base: Any) -> None:
    """Compile (or load from numba's cache) once here, before workers start in parallel.

    ``base`` is the scenario (``Scenario``) whose kernel the workers will run.
    """
    sim = base.simulation
    tiny = with_overrides(base, {"simulation.t_final": 4 * sim.dt,
                                        "simulation.timing": "continuous",
                                        "simulation.record_every": 1})
    ex._run_chunk([tiny], False, [])


def run_sweep(spec: str | Path | LoadedSpec, out: str | Path | None = None, *,
              workers: int | None = None, scheduler: Any = None, retries: int = 3,
              overrides: dict[str, Any] | None = None, progress: bool = True,
              stream: IO[str] | None = None,
              on_chunk: Callable[[int, int], None] | None = None,
              allow_code_change: bool = False) -> SweepReport:
    """Run (or resume) a sweep and store one row per run.

    Parameters
    ----------
    spec : str, Path or LoadedSpec
        A sweep file, the name of a shipped sweep, or an already loaded spec.
    out : str or Path, optional
        Results directory (default ``out/sweeps/<name>``).  Rerunning into the same directory
        resumes: finished chunks are skipped.
    workers : int, optional
        Local worker processes (default: one per CPU, at most one per chunk); ``0`` runs every
        chunk in this process.  Ignored with ``scheduler``.
    scheduler : str or distributed.Client, optional
        A Dask scheduler address (``tcp://host:8786``) or client: chunks go to that cluster.
    retries : int
        Resubmissions of a chunk whose worker died (or whose task raised).
    overrides : dict, optional
        Extra ``[set]`` entries (part of the plan, hence of its hash).
    progress : bool
        Draw the progress line on ``stream`` (default stderr).
    on_chunk : callable, optional
        Called as ``on_chunk(chunk_index, runs_done_total)`` after each chunk is written.
    allow_code_change : bool
        Resume even though another code version (dynsurf version or sources) computed the
        finished chunks, and accept chunks from workers running another version: the rows
        then mix code versions, which the manifest (``codes``) and each chunk file
        (:func:`chunk_codes`) record.  Without it such a resume is refused.

    Returns
    -------
    SweepReport

    Raises
    ------
    SweepError
        Bad spec, a plan over the size or step limits (:func:`~dynsurf.sweeps.plan.make_plan`),
        a directory holding another sweep, or one whose rows another code version computed
        (one line each).
    dynsurf.core.atomic.OutputError
        A file of the results directory cannot be written (the finished chunks are kept).
    dynsurf.studies.common.Terminated
        ``SIGTERM`` / ``SIGHUP`` while local workers run: they are stopped, one line goes to
        stderr and the exception (a ``SystemExit``, code 128 + signal) propagates.

    Notes
    -----
    No worker outlives the call: on Ctrl-C (``KeyboardInterrupt``) or ``SIGTERM`` the local
    workers are terminated at once; if this process is killed they die with it.
    """
    t_start = time.perf_counter()
    loaded = spec if isinstance(spec, LoadedSpec) else load_spec(spec, overrides)
    plan = make_plan(loaded)
    out_dir = Path(out) if out is not None else default_out(loaded)
    report = SweepReport(out_dir, plan.n_runs, plan.n_chunks)
    local_pool = scheduler is None and (workers is None or workers > 0)
    guard = (stop_children_on_signals(_RESUME_NOTE) if local_pool
             else contextlib.nullcontext())
    with guard, Store(out_dir) as store:
        store.open(plan)
        done = store.finished(plan)
        report.codes = check_code(store, plan, done, allow_code_change)
        report.skipped = len(done)
        todo = [k for k in range(plan.n_chunks) if k not in done]
        runs_done = sum(len(plan.chunk_runs(k)) for k in done)
        tasks = _tasks(plan, todo)
        bar = ProgressBar(plan.n_runs, loaded.name, stream, initial=runs_done,
                          enabled=progress and bool(todo))
        me = os.getpid()

        def on_result(res: dict[str, Any]) -> None:
            k = int(res["index"])
            code = plan.code if res.get("pid") == me else str(res.get("code") or plan.code)
            if code != plan.code:
                _foreign_code(store, plan, report, k, code, res.get("pid"), allow_code_change)
            if res.get("series") is not None:
                store.write_series(k, res["series"])
            tag_chunks(store, code)
            store.write_chunk(plan, k, res["columns"])
            report.computed += 1
            for s, c in zip(res["columns"]["status"], res["columns"]["status_code"],
                            strict=True):
                key = "ok" if c == 0 else ("error" if c == ex.ERROR else s.split(" at t=")[0])
                report.status_counts[key] = report.status_counts.get(key, 0) + 1
            n = len(res["columns"]["run_id"])
            bar.update(n)
            if on_chunk is not None:
                on_chunk(k, bar.done)

        try:
            if not todo:
                pass
            elif scheduler is not None:
                report.failed = ex.run_dask(tasks, on_result, scheduler=scheduler,
                                            key=f"dynsurf-{plan.identity[:12]}",
                                            retries=retries)
            else:
                n_workers = available_cpus() if workers is None else workers
                if n_workers < 0:
                    raise SweepError(f"--workers must be ≥ 0 (got {n_workers})")
                n_workers = min(n_workers, len(todo))
                if n_workers == 0:
                    report.failed = ex.run_serial(tasks, on_result)
                else:
                    if n_workers > 1:
                        warm_up(loaded.base)
                    report.failed = ex.run_local(tasks, on_result, workers=n_workers,
                                                 retries=retries)
        finally:
            bar.close()
    report.wall_s = time.perf_counter() - t_start
    return report


def _write_manifest(store: Store, man: dict[str, Any]) -> None:
    write_text(store.dir / MANIFEST, json.dumps(man, indent=2, ensure_ascii=False) + "\n")
    store.manifest.update({k: man[k] for k in ("code", "codes")})


def check_code(store: Store, plan: Plan, done: set[int], allow: bool) -> list[str]:
    """The code identities of the stored rows, after this run; refuse a silent mix.

    Raises
    ------
    SweepError
        Finished chunks were computed by another code version and ``allow`` is false.
    """
    man = read_manifest(store.dir)
    recorded = [str(c) for c in (man.get("codes") or ([man["code"]] if man.get("code")
                                                      else []))]
    if not done:
        recorded = []  # no row yet: nothing to mix
    elif not recorded:  # written by a dynsurf that did not record its code
        recorded = [f"{man.get('dynsurf_version', '?')}+unrecorded"]
    if done and plan.code not in recorded and not allow:
        raise SweepError(
            f"{store.dir}: resuming would mix code versions: its {len(done)} finished "
            f"chunk(s) were computed by dynsurf {', '.join(recorded)}, this is dynsurf "
            f"{plan.code}; start a new plan with another --out (or remove the directory), or "
            f"pass --allow-code-change (run_sweep(..., allow_code_change=True)) to keep those "
            f"rows and compute the rest with this code (the manifest then lists both)")
    codes = recorded + ([plan.code] if plan.code not in recorded else [])
    if man.get("codes") != codes or man.get("code") != codes[0]:
        man["code"], man["codes"] = codes[0], codes
        _write_manifest(store, man)
    return codes


def _foreign_code(store: Store, plan: Plan, report: SweepReport, k: int, code: str,
                  pid: Any, allow: bool) -> None:
    """A worker computed chunk ``k`` with another code version: refuse it, or record it."""
    if not allow:
        raise SweepError(
            f"chunk {k} was computed by dynsurf {code} (worker process {pid}), but this sweep "
            f"runs dynsurf {plan.code}: run the same dynsurf on every worker (restart them "
            f"after an upgrade), or pass --allow-code-change to record the mix")
    if code not in report.codes:
        report.codes.append(code)
        man = read_manifest(store.dir)
        man["code"], man["codes"] = report.codes[0], list(report.codes)
        _write_manifest(store, man)


def tag_chunks(store: Store, code: str) -> None:
    """Make the next chunk file name ``code`` in its Parquet metadata (:data:`CODE_KEY`)."""
    schema = store._schema  # noqa: SLF001 - the store's schema carries the file metadata
    meta = dict(schema.metadata or {})
    if meta.get(CODE_KEY) != code.encode():
        meta[CODE_KEY] = code.encode()
        store._schema = schema.with_metadata(meta)  # noqa: SLF001


def chunk_codes(directory: str | Path) -> dict[int, str]:
    """The code identity that computed each finished chunk of a results directory.

    Parameters
    ----------
    directory : str or Path
        A results directory.

    Returns
    -------
    dict
        Chunk index -> code identity (``""`` for a chunk written before dynsurf recorded it,
        or unreadable).  Rows carry their chunk in the ``chunk`` column.
    """
    pa = pyarrow()
    out: dict[int, str] = {}
    for f in sorted((Path(directory) / "runs").glob("chunk-*.parquet")):
        try:
            k = int(f.name[len("chunk-"):-len(".parquet")])
        except ValueError:
            continue
        try:
            meta = pa.parquet.read_schema(f).metadata or {}
        except (OSError, pa.ArrowException):
            meta = {}
        out[k] = meta.get(CODE_KEY, b"").decode()
    return out


def _tasks(plan: Plan, todo: list[int]) -> Iterator[ex.ChunkTask]:
    """The chunks to compute, built one at a time as the executor takes them."""
    loaded = plan.loaded
    base = scenario_dict(loaded.base)
    spec = loaded.spec
    for k in todo:
        yield ex.ChunkTask(index=k, run_ids=list(plan.chunk_runs(k)),
                           overrides=[plan.overrides(i) for i in plan.chunk_runs(k)],
                           base=base, metrics=list(loaded.metrics),
                           signals=list(spec.signals), series=spec.series)
