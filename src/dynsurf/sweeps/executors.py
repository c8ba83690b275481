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


def _run_chunk(scenarios: list[Any] | None, record: bool, signals: list[str], *,
               base: Any = None, overrides: list[dict[str, Any]] | None = None) -> list[RunOut]:
    """Run a chunk in one :func:`simulate_batch` call (compiled kernels, threads).

    The runs are ``scenarios``, or ``base`` with each of ``overrides`` (applied inside the
    batch's pipeline; a refused override is then a run with status ``invalid input``).
    :func:`dynsurf.engine.batch.simulate_batch` gives every run the metrics, status and
    series a run made alone would have (to the last bit); the per-run wall time is the
    call's wall time divided by its runs.
    """
    from dynsurf.engine.batch import simulate_batch

    if scenarios is None:
        br = simulate_batch(base, overrides, record=record, on_error="record")
    else:
        br = simulate_batch(None, scenarios=scenarios, record=record)
    n = len(br.status)
    wall = br.wall_time_s / max(1, n)
    return [RunOut(br.metrics[i], br.status[i], wall,
                   series=_signal_series(br.results[i], signals) if record else None)
            for i in range(n)]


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


def _run_overrides(base: Any, task: ChunkTask, record: bool) -> list[RunOut]:
    """The chunk in one :func:`simulate_batch` of ``base`` and the runs' overrides.

    The overrides are applied inside the batch's pipeline (its fast builder, while kernels
    run); a run whose overrides the batch refused gets the row :func:`_run_isolated` gives it.
    """
    from dynsurf.core.layout import INVALID_INPUT

    outs = _run_chunk(None, record, task.signals, base=base, overrides=task.overrides)
    for i, rid in enumerate(task.run_ids):
        if outs[i].status is not None and outs[i].status.code == INVALID_INPUT:
            one = ChunkTask(task.index, [rid], [task.overrides[i]], task.base, task.metrics,
                            task.signals)
            outs[i] = _run_isolated(base, one, record)[0]
    return outs


def _run_isolated(base: Any, task: ChunkTask, record: bool) -> list[RunOut]:
    """Each run's scenario built alone: a refused override or a raising run is its row."""
    from dynsurf.scenarios.loader import with_overrides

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
    if scs:
        try:
            done = _run_chunk(scs, record, task.signals)
        except Exception:  # noqa: BLE001 - isolate the failing run(s)
            done = [_run_one(sc, record, task.signals) for sc in scs]
        for i, out in zip(where, done, strict=True):
            outs[i] = out
    return outs  # type: ignore[return-value]


def run_chunk_task(task: ChunkTask) -> dict[str, Any]:
    """Compute one chunk in a worker; return its columns (and series) as plain data.

    Never raises for a problem of a single run: a scenario that fails validation or a run
    that raises gets ``status = "error: …"`` in its row.
    """
    from dynsurf.scenarios.loader import from_dict

    if task.threads:
        _set_threads(task.threads)
    t0 = time.perf_counter()
    base = from_dict(task.base, "sweep base")
    record = bool(task.signals)
    try:
        outs = _run_overrides(base, task, record)
    except Exception:  # noqa: BLE001 - isolate the failing run(s)
        outs = _run_isolated(base, task, record)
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


class LocalPool:
    """A pool of ``workers`` local processes (spawned, not forked) kept across :meth:`run` calls.

    :func:`run_local` opens one for a single batch of chunks; a caller with several batches
    (each generation of ``dynsurf tune``) keeps one open, so the workers start (and load the
    compiled kernels) once.  A pool broken by a dying worker is replaced within :meth:`run`.
    """

    def __init__(self, workers: int, retries: int = 3) -> None:
        self.workers = max(1, workers)
        self.retries = retries
        self.threads = max(1, (os.cpu_count() or 1) // self.workers)
        self._pool: ProcessPoolExecutor | None = None

    def _get(self) -> ProcessPoolExecutor:
        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"),
                initializer=_init_worker, initargs=(self.threads, os.getpid()))
        return self._pool

    def run(self, tasks: Iterable[ChunkTask], on_result: OnResult) -> list[Failure]:
        """Compute chunks; resubmit those of a dead worker up to ``retries`` times each.

        At most ``2 * workers`` chunks are in flight (``tasks`` is consumed as they are
        submitted).  Whatever leaves this method early (an exception, Ctrl-C, ``SIGTERM``
        turned into an exception) terminates the workers first.
        """
        queue = _Tasks(tasks)
        attempts: dict[int, int] = {}
        failures: list[Failure] = []
        window = 2 * self.workers
        retries = self.retries
        while queue:
            pool = self._get()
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
                self.terminate()
                raise
            if broken:
                self.close()
        return failures

    def close(self) -> None:
        """Let the workers finish and stop them (a later :meth:`run` starts new ones)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def terminate(self) -> None:
        """Stop the workers now, whatever they compute."""
        if self._pool is not None:
            _stop_pool(self._pool)
            self._pool = None

    def __enter__(self) -> LocalPool:
        return self

    def __exit__(self, exc_type: Any, *exc: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.terminate()


def run_local(tasks: Iterable[ChunkTask], on_result: OnResult, *, workers: int,
              retries: int = 3) -> list[Failure]:
    """Compute chunks in a pool of ``workers`` processes (a :class:`LocalPool`), then stop it.

    A pool broken by a dying worker is replaced; the chunks that were in flight are
    resubmitted up to ``retries`` times each.  At most ``2 * workers`` chunks are in flight
    (``tasks`` is consumed as they are submitted).  Whatever leaves this function early (an
    exception, Ctrl-C, ``SIGTERM`` turned into an exception) terminates the workers first;
    and they die with this process even when it is killed
    (:func:`~dynsurf.studies.common.die_with_parent`).
    """
    with LocalPool(workers, retries) as pool:
        return pool.run(tasks, on_result)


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


class Executor:
    """Where chunks run, kept open across several :meth:`run` calls.

    For a caller that computes its chunks in batches, each depending on the last (the
    generations of ``dynsurf tune``): the local pool's workers and the Dask client are made
    once.  ``scheduler`` (an address or a ``distributed.Client``) sends chunks to a Dask
    cluster; else ``workers`` local processes (:class:`LocalPool`), or, with ``workers = 0``,
    this process (:func:`run_serial`; ``threads`` kernel threads, default numba's count).

    Raises
    ------
    SweepError
        ``workers < 0``, Dask not installed, or the scheduler cannot be reached (one line).
    """

    def __init__(self, workers: int = 0, scheduler: Any = None, *, retries: int = 3,
                 threads: int | None = None) -> None:
        if workers < 0:
            raise SweepError(f"workers must be ≥ 0 (got {workers})")
        self.retries, self.threads = retries, threads
        self._pool: LocalPool | None = None
        self._client: Any = None
        self._own = False
        if scheduler is not None:
            distributed = _distributed()
            self._own = not isinstance(scheduler, distributed.Client)
            try:
                self._client = (distributed.Client(scheduler, timeout="30s") if self._own
                                else scheduler)
            except (OSError, ValueError, TypeError) as err:
                why = " ".join(str(err).split()) or type(err).__name__
                raise SweepError(f"--scheduler {scheduler}: cannot connect ({why}); expected "
                                 f"an address such as tcp://10.0.0.1:8786") from None
            self.kind = "dask"
        elif workers > 0:
            self._pool = LocalPool(workers, retries)
            self.kind = "local"
        else:
            self.kind = "serial"

    @property
    def slots(self) -> int:
        """Chunks that run at once (processes, or Dask worker threads; 1 in this process)."""
        if self._pool is not None:
            return self._pool.workers
        if self._client is not None:
            try:
                return max(1, sum(int(v) for v in self._client.nthreads().values()))
            except Exception:  # noqa: BLE001 - a client without nthreads()
                return 1
        return 1

    def run(self, tasks: Iterable[ChunkTask], on_result: OnResult, *,
            key: str = "dynsurf") -> list[Failure]:
        """Compute ``tasks``, handing each chunk's columns to ``on_result`` as it lands.

        ``key`` prefixes the Dask task keys (make it unique per results directory).
        """
        if self._client is not None:
            return run_dask(tasks, on_result, scheduler=self._client, key=key,
                            retries=self.retries)
        if self._pool is not None:
            return self._pool.run(tasks, on_result)
        if self.threads is None:
            return run_serial(tasks, on_result)
        import numba

        before = numba.get_num_threads()
        _set_threads(self.threads)
        try:
            return run_serial(tasks, on_result)
        finally:
            numba.set_num_threads(before)

    def close(self) -> None:
        """Stop the local workers; close the Dask client if this executor made it."""
        if self._pool is not None:
            self._pool.close()
        if self._client is not None and self._own:
            self._client.close()
        self._client = None

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, exc_type: Any, *exc: object) -> None:
        if exc_type is not None and self._pool is not None:
            self._pool.terminate()
        self.close()
