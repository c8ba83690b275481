"""Run a sweep: plan, skip finished chunks, execute the rest, write each chunk as it lands."""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from dynsurf.scenarios.loader import scenario_dict, with_overrides
from dynsurf.sweeps import executors as ex
from dynsurf.sweeps.plan import Plan, make_plan
from dynsurf.sweeps.spec import LoadedSpec, SweepError, load_spec
from dynsurf.sweeps.store import Store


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
    """

    out: Path
    n_runs: int
    n_chunks: int
    skipped: int = 0
    computed: int = 0
    failed: list[ex.Failure] = field(default_factory=list)
    wall_s: float = 0.0
    status_counts: dict[str, int] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        """True when every chunk of the sweep is in the store."""
        return self.skipped + self.computed == self.n_chunks


class Progress:
    """A single stderr line: runs done / total, rate and ETA (redrawn in place on a tty)."""

    def __init__(self, name: str, total: int, done: int, stream: IO[str] | None = None,
                 enabled: bool = True) -> None:
        self.name, self.total, self.done0, self.done = name, total, done, done
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.perf_counter()
        self._last = -math.inf
        self._printed = False

    def line(self) -> str:
        """The current progress text."""
        el = time.perf_counter() - self.t0
        new = self.done - self.done0
        rate = new / el if el > 0 and new > 0 else math.nan
        left = self.total - self.done
        eta = left / rate if rate > 0 else math.nan
        pct = 100.0 * self.done / self.total if self.total else 100.0
        r = f"{rate:.3g} runs/s" if math.isfinite(rate) else "– runs/s"
        return (f"{self.name}: {self.done}/{self.total} runs ({pct:.1f} %)  {r}  "
                f"ETA {_hms(eta)}  elapsed {_hms(el)}")

    def update(self, n: int) -> None:
        """Count ``n`` more runs done and redraw (throttled)."""
        self.done += n
        if not self.enabled:
            return
        now = time.perf_counter()
        every = 0.2 if self.tty else 10.0
        if now - self._last >= every or self.done >= self.total:
            self._last = now
            self._draw()

    def _draw(self) -> None:
        if self.tty:
            self.stream.write("\r\x1b[2K" + self.line())
        else:
            self.stream.write(self.line() + "\n")
        self.stream.flush()
        self._printed = True

    def close(self) -> None:
        """Finish the line."""
        if self.enabled and self.tty and self._printed:
            self.stream.write("\n")
            self.stream.flush()


def _hms(s: float) -> str:
    if not math.isfinite(s):
        return "–"
    s = int(round(s))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


def default_out(loaded: LoadedSpec) -> Path:
    """``out/sweeps/<name>`` (the default ``--out``)."""
    return Path("out") / "sweeps" / loaded.name


def _warm_up(loaded: LoadedSpec) -> None:
    """Compile (or load from numba's cache) once here, before workers start in parallel."""
    sim = loaded.base.simulation
    tiny = with_overrides(loaded.base, {"simulation.t_final": 4 * sim.dt,
                                        "simulation.timing": "continuous",
                                        "simulation.record_every": 1})
    ex._run_chunk([tiny], False, [])


def run_sweep(spec: str | Path | LoadedSpec, out: str | Path | None = None, *,
              workers: int | None = None, scheduler: Any = None, retries: int = 3,
              overrides: dict[str, Any] | None = None, progress: bool = True,
              stream: IO[str] | None = None,
              on_chunk: Callable[[int, int], None] | None = None) -> SweepReport:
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

    Returns
    -------
    SweepReport

    Raises
    ------
    SweepError
        Bad spec, or a directory holding another sweep (one line).
    """
    t_start = time.perf_counter()
    loaded = spec if isinstance(spec, LoadedSpec) else load_spec(spec, overrides)
    plan = make_plan(loaded)
    out_dir = Path(out) if out is not None else default_out(loaded)
    report = SweepReport(out_dir, plan.n_runs, plan.n_chunks)
    with Store(out_dir) as store:
        store.open(plan)
        done = store.finished(plan)
        report.skipped = len(done)
        todo = [k for k in range(plan.n_chunks) if k not in done]
        runs_done = sum(len(plan.chunk_runs(k)) for k in done)
        tasks = _tasks(plan, todo)
        bar = Progress(loaded.name, plan.n_runs, runs_done, stream, progress and bool(todo))

        def on_result(res: dict[str, Any]) -> None:
            k = int(res["index"])
            if res.get("series") is not None:
                store.write_series(k, res["series"])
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
            if not tasks:
                pass
            elif scheduler is not None:
                report.failed = ex.run_dask(tasks, on_result, scheduler=scheduler,
                                            key=f"dynsurf-{plan.hash[:12]}", retries=retries)
            else:
                n_workers = (os.cpu_count() or 1) if workers is None else workers
                if n_workers < 0:
                    raise SweepError(f"--workers must be ≥ 0 (got {n_workers})")
                n_workers = min(n_workers, len(tasks))
                if n_workers == 0:
                    report.failed = ex.run_serial(tasks, on_result)
                else:
                    if n_workers > 1:
                        _warm_up(loaded)
                    report.failed = ex.run_local(tasks, on_result, workers=n_workers,
                                                 retries=retries)
        finally:
            bar.close()
    report.wall_s = time.perf_counter() - t_start
    return report


def _tasks(plan: Plan, todo: list[int]) -> list[ex.ChunkTask]:
    loaded = plan.loaded
    base = scenario_dict(loaded.base)
    spec = loaded.spec
    return [ex.ChunkTask(index=k, run_ids=list(plan.chunk_runs(k)),
                         overrides=[plan.overrides(i) for i in plan.chunk_runs(k)],
                         base=base, metrics=list(loaded.metrics), signals=list(spec.signals),
                         series=spec.series) for k in todo]
