"""Where chunks run: in the driver, in a local process pool, or on a Dask cluster.

A chunk is a list of runs executed by one batched call (:func:`_run_chunk`).  Workers only
compute and return plain columns; the driver writes every chunk (:mod:`dynsurf.sweeps.store`),
so a worker needs no access to the results directory.  A Python exception inside a run is
caught and recorded in that run's row; a worker process that dies is replaced and its chunks
resubmitted (``retries`` times); a chunk that still fails is left unwritten, reported, and
computed by the next run of the same command.

Chunks are taken from an iterable as they are submitted (a bounded window in flight), so a
large sweep never holds every task at once.  The processes of the local pool die with the
driver, however it ends (:func:`dynsurf.studies.common.die_with_parent`, their
``initializer``), ignore Ctrl-C (the driver stops them at once, then exits) and are
terminated when the driver leaves :func:`run_local` by an exception.  Every result names the
code that computed it (:func:`dynsurf.sweeps.plan.code_identity`, once per worker process).
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing
import os
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dynsurf.studies.common import die_with_parent, stop_processes
from dynsurf.sweeps import plan as _plan
from dynsurf.sweeps.spec import SweepError
from dynsurf.sweeps.store import SIGNAL_STATS

#: Status code of a run that raised a Python exception (kernel codes are ≥ 0).
ERROR = -1


@dataclass
class ChunkTask:
    """Everything a worker needs to compute one chunk (plain, picklable data)."""

    index: int
    run_ids: list[int]
    overrides: list[dict[str, Any]]
    base: dict[str, Any]
    metrics: list[str]
    signals: list[str] = field(default_factory=list)
    series: bool = False
    threads: int | None = None


@dataclass
class RunOut:
    """What one run returns to its chunk."""

    metrics: dict[str, float]
    status: Any = None  # dynsurf.Status, or None for an error
    wall: float = math.nan
    error: str = ""
    series: dict[str, np.ndarray] | None = None


def _one_line(err: BaseException) -> str:
    text = " ".join(str(err).split()) or type(err).__name__
    return f"{type(err).__name__}: {text}"[:500]


def _signal_series(res: Any, signals: list[str]) -> dict[str, np.ndarray]:
    out = {"t": np.asarray(res.t, dtype=float)}
    for s in signals:
        out[s] = np.asarray(res[s], dtype=float)
    return out


def _run_chunk(scenarios: list[Any], record: bool, signals: list[str]) -> list[RunOut]:
    """Run a chunk of scenarios in one :func:`simulate_batch` call (compiled kernels, threads).

    :func:`dynsurf.engine.batch.simulate_batch` gives every run the metrics, status and
    series a run made alone would have (to the last bit); the per-run wall time is the
    call's wall time divided by its runs.
    """
    from dynsurf.engine.batch import simulate_batch

    br = simulate_batch(None, scenarios=scenarios, record=record)
    wall = br.wall_time_s / max(1, len(scenarios))
    return [RunOut(br.metrics[i], br.status[i], wall,
                   series=_signal_series(br.results[i], signals) if record else None)
            for i in range(len(scenarios))]


def _run_one(sc: Any, record: bool, signals: list[str]) -> RunOut:
    """One run alone, when its chunk's batched call raised: any exception becomes its row.

    A scenario the batch refuses (adaptive solver) runs through :func:`dynsurf.simulate`.
    """
    from dynsurf.engine.simulate import simulate

    t0 = time.perf_counter()
    try:
        return _run_chunk([sc], record, signals)[0]
    except Exception:  # noqa: BLE001 - retried alone below
        pass
    try:
        res = simulate(sc, record=True, on_failure="ignore")
        ser = _signal_series(res, signals) if record else None
        return RunOut(res.metrics(), res.status, time.perf_counter() - t0, series=ser)
    except Exception as err:  # noqa: BLE001 - recorded in the run's row
        return RunOut({}, None, time.perf_counter() - t0, error=_one_line(err))


def _status_columns(out: RunOut) -> tuple[str, int, float, str]:
    if out.status is None:
        msg = f"error: {out.error}"
        return msg, ERROR, math.nan, msg
    st = out.status
    if st.ok:
        return "ok", 0, math.nan, "ok"
    return f"{st.name} at t={st.time:.6g}", int(st.code), float(st.time), st.message


def _summaries(ser: dict[str, np.ndarray] | None, signals: list[str]) -> dict[str, float]:
    from dynsurf import metrics as M

    out: dict[str, float] = {}
    for s in signals:
        vals = dict.fromkeys(SIGNAL_STATS, math.nan)
        if ser is not None and ser["t"].size >= 2:
            t, x = ser["t"], ser[s]
            m = M.from_acc(M.accumulate(t, x), float(t[-1] - t[0]))
            vals = {"final": float(x[-1]), "max_abs": m["max_abs"], "rms": m["rms"]}
        elif ser is not None and ser["t"].size == 1:
            vals["final"] = float(ser[s][0])
            vals["max_abs"] = float(abs(ser[s][0]))
        for st in SIGNAL_STATS:
            out[f"{s}.{st}"] = vals[st]
    return out


def run_chunk_task(task: ChunkTask) -> dict[str, Any]:
    """Compute one chunk in a worker; return its columns (and series) as plain data.

    Never raises for a problem of a single run: a scenario that fails validation or a run
    that raises gets ``status = "error: …"`` in its row.
    """
    from dynsurf.scenarios.loader import from_dict, with_overrides

    if task.threads:
        _set_threads(task.threads)
    t0 = time.perf_counter()
    base = from_dict(task.base, "sweep base")
    outs: list[RunOut | None] = []
    scs: list[Any] = []
    where: list[int] = []
    for i, (rid, ov) in enumerate(zip(task.run_ids, task.overrides, strict=True)):
        try:
            scs.append(with_overrides(base, ov, src=f"run {rid}"))
            where.append(i)
            outs.append(None)
        except Exception as err:  # noqa: BLE001 - recorded in the run's row
            outs.append(RunOut({}, None, 0.0, error=_one_line(err)))
    record = bool(task.signals)
    if scs:
        try:
            done = _run_chunk(scs, record, task.signals)
        except Exception:  # noqa: BLE001 - isolate the failing run(s)
            done = [_run_one(sc, record, task.signals) for sc in scs]
        for i, out in zip(where, done, strict=True):
            outs[i] = out
    cols: dict[str, list[Any]] = {"run_id": list(task.run_ids)}
    for m in task.metrics:
        cols[m] = [float(o.metrics.get(m, math.nan)) for o in outs]
    summ = [_summaries(o.series, task.signals) for o in outs]
    for c in (summ[0] if summ else {}):
        cols[c] = [s[c] for s in summ]
    stat = [_status_columns(o) for o in outs]
    cols["status"] = [s[0] for s in stat]
    cols["status_code"] = [s[1] for s in stat]
    cols["status_time"] = [s[2] for s in stat]
    cols["status_message"] = [s[3] for s in stat]
    cols["wall_s"] = [float(o.wall) for o in outs]
    series = None
    if task.series:
        series = {}
        for rid, o in zip(task.run_ids, outs, strict=True):
            for name, arr in (o.series or {}).items():
                series[f"run{rid}.{name}"] = arr
    return {"index": task.index, "columns": cols, "series": series,
            "wall": time.perf_counter() - t0, "pid": os.getpid(), "code": worker_code()}


_WORKER_CODE: dict[int, str] = {}


def worker_code() -> str:
    """:func:`~dynsurf.sweeps.plan.code_identity` of this process, computed once per process.

    A worker reads it when it starts (:func:`_init_worker`) or at its first chunk (Dask), so
    it names the sources the worker imported, even if they are edited later.
    """
    pid = os.getpid()
    if pid not in _WORKER_CODE:
        _WORKER_CODE.clear()  # a forked child does not keep its parent's
        _WORKER_CODE[pid] = _plan.code_identity()
    return _WORKER_CODE[pid]


def _set_threads(n: int) -> None:
    try:
        import numba

        numba.set_num_threads(max(1, min(n, numba.config.NUMBA_NUM_THREADS)))
    except Exception:  # noqa: BLE001 - threading is an optimisation only
        pass


def _init_worker(threads: int, parent_pid: int | None = None) -> None:
    """Initializer of a local pool's worker: die with the driver, ignore Ctrl-C, threads."""
    die_with_parent(parent_pid)
    worker_code()
    _set_threads(threads)


# ----------------------------------------------------------------------------- executors
OnResult = Callable[[dict[str, Any]], None]


@dataclass
class Failure:
    """A chunk that could not be computed this time (it is retried by the next run)."""

    index: int
    message: str


class _Tasks:
    """Chunks still to submit: those to retry first, then the rest, drawn lazily."""

    def __init__(self, tasks: Iterable[ChunkTask]) -> None:
        self._rest: Iterator[ChunkTask] = iter(tasks)
        self._front: deque[ChunkTask] = deque()

    def __bool__(self) -> bool:
        if not self._front:
            nxt = next(self._rest, None)
            if nxt is None:
                return False
            self._front.append(nxt)
        return True

    def popleft(self) -> ChunkTask:
        """The next chunk to submit."""
        if not self:
            raise IndexError("no chunk left")
        return self._front.popleft()

    def appendleft(self, task: ChunkTask) -> None:
        """Submit ``task`` next (a retry)."""
        self._front.appendleft(task)


def run_serial(tasks: Iterable[ChunkTask], on_result: OnResult) -> list[Failure]:
    """Compute every chunk in this process (``--workers 0``)."""
    for t in tasks:
        on_result(run_chunk_task(t))
    return []


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """Stop a pool now: terminate its workers (whatever they compute), then reap them."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    for p in procs:
        with contextlib.suppress(OSError, ValueError, AttributeError):
            p.terminate()
    pool.shutdown(wait=False, cancel_futures=True)
    stop_processes(procs)


def run_local(tasks: Iterable[ChunkTask], on_result: OnResult, *, workers: int,
              retries: int = 3) -> list[Failure]:
    """Compute chunks in a pool of ``workers`` processes (spawned, not forked).

    A pool broken by a dying worker is replaced; the chunks that were in flight are
    resubmitted up to ``retries`` times each.  At most ``2 * workers`` chunks are in flight
    (``tasks`` is consumed as they are submitted).  Whatever leaves this function early (an
    exception, Ctrl-C, ``SIGTERM`` turned into an exception) terminates the workers first;
    and they die with this process even when it is killed
    (:func:`~dynsurf.studies.common.die_with_parent`).
    """
    workers = max(1, workers)
    threads = max(1, (os.cpu_count() or 1) // workers)
    ctx = multiprocessing.get_context("spawn")
    queue = _Tasks(tasks)
    attempts: dict[int, int] = {}
    failures: list[Failure] = []
    window = 2 * workers
    while queue:
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                                   initializer=_init_worker, initargs=(threads, os.getpid()))
        inflight: dict[Any, ChunkTask] = {}
        try:
            broken = False
            while (queue or inflight) and not broken:
                while queue and len(inflight) < window:
                    t = queue.popleft()
                    try:
                        inflight[pool.submit(run_chunk_task, t)] = t
                    except BrokenProcessPool:  # a worker died while we were submitting
                        queue.appendleft(t)
                        broken = True
                        break
                if broken:
                    break
                done, _ = wait(inflight, return_when=FIRST_COMPLETED)
                for f in done:
                    try:
                        out = f.result()
                    except BrokenProcessPool:
                        broken = True
                        continue
                    except Exception as err:  # noqa: BLE001 - retried, then reported
                        t = inflight.pop(f)
                        attempts[t.index] = attempts.get(t.index, 0) + 1
                        if attempts[t.index] <= retries:
                            queue.appendleft(t)
                        else:
                            failures.append(Failure(t.index, _one_line(err)))
                        continue
                    inflight.pop(f)
                    on_result(out)
            if broken:
                lost = []
                for f, t in inflight.items():
                    if f.done() and not f.cancelled() and f.exception() is None:
                        on_result(f.result())  # finished before the pool broke
                    else:
                        lost.append(t)
                for t in sorted(lost, key=lambda t: t.index, reverse=True):
                    attempts[t.index] = attempts.get(t.index, 0) + 1
                    if attempts[t.index] <= retries:
                        queue.appendleft(t)
                    else:
                        failures.append(Failure(t.index, f"worker process died "
                                                f"{attempts[t.index]} times"))
        except BaseException:
            _stop_pool(pool)
            raise
        pool.shutdown(wait=True, cancel_futures=True)
    return failures


def _distributed() -> Any:
    try:
        import distributed
    except ImportError:
        raise SweepError("--scheduler needs Dask distributed, which is not installed: "
                         "pip install 'dynsurf[sweep]'") from None
    return distributed


def _dask_window(client: Any) -> int:
    """Chunks kept in flight on a cluster: four per worker thread, at least 64."""
    try:
        threads = sum(int(v) for v in client.nthreads().values())
    except Exception:  # noqa: BLE001 - a client without nthreads(): the floor
        threads = 0
    return max(64, 4 * threads)


def run_dask(tasks: Iterable[ChunkTask], on_result: OnResult, *, scheduler: Any, key: str,
             retries: int = 3) -> list[Failure]:
    """Compute chunks on a Dask cluster; ``scheduler`` is an address or a ``Client``.

    Dask reschedules the tasks of a worker that dies; ``retries`` covers tasks that raise.
    Results are collected as they complete and written by the driver; a bounded window of
    chunks is in flight (:func:`_dask_window`), the next submitted as one completes.
    """
    distributed = _distributed()
    own = not isinstance(scheduler, distributed.Client)
    try:
        client = distributed.Client(scheduler, timeout="30s") if own else scheduler
    except OSError as err:
        raise SweepError(f"--scheduler {scheduler}: cannot connect ({err})") from None
    failures: list[Failure] = []
    try:
        rest = iter(tasks)
        futs: dict[Any, ChunkTask] = {}
        done = distributed.as_completed()

        def submit_next() -> None:
            t = next(rest, None)
            if t is not None:
                fut = client.submit(run_chunk_task, t, key=f"{key}-chunk-{t.index:05d}",
                                    retries=retries, pure=False)
                futs[fut] = t
                done.add(fut)

        for _ in range(_dask_window(client)):
            submit_next()
        for fut in done:
            t = futs.pop(fut)
            try:
                out = fut.result()
            except Exception as err:  # noqa: BLE001 - reported, retried by the next run
                failures.append(Failure(t.index, _one_line(err)))
            else:
                on_result(out)
            fut.release()
            submit_next()
    finally:
        if own:
            client.close()
    return failures
