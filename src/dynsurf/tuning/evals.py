"""Evaluations of ``dynsurf tune`` / ``dynsurf calibrate``: the sweeps' executors and store.

Every optimiser call (DE's initial population, each generation, each polish step) is a block
of runs with consecutive run ids, cut into chunks (at most ``chunk_size`` runs, one base
scenario each).  The chunks are computed by a :class:`dynsurf.sweeps.executors.Executor`
(this process, a local process pool, or a Dask cluster) exactly as a sweep's chunks, and
written by a :class:`dynsurf.sweeps.store.Store`: a tuning's ``--out`` folder is a sweep
results directory (``sweep.json``, ``spec.toml``, ``runs/chunk-NNNNN.parquet``), so
``dynsurf sweep --summary DIR`` and :func:`dynsurf.sweeps.read_results` read it.

Resume: a call whose chunk files hold exactly the runs asked for (same plan hash, the same
scaled candidates) is read back instead of simulated; any other chunk is computed and
overwritten.  Runs are deterministic given the spec and the code, so a killed optimiser asks
for the same calls again and reaches the same answer; a folder whose rows another code
version computed is refused (:func:`dynsurf.sweeps.driver.check_code`).

Besides the batch metrics (:data:`dynsurf.engine.batch.METRIC_NAMES`) a run has
:data:`U_CMD`, the largest ``|u|`` of the controller command *before* the actuator (the
``max_abs`` summary of the loop's control signals, from the record, which is then kept at
every step: ``simulation.record_every = 1``); ``max_abs_v`` is the actuator output.
"""

from __future__ import annotations

import hashlib
import itertools
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from dynsurf.engine.batch import METRIC_NAMES
from dynsurf.scenarios.loader import scenario_dict
from dynsurf.scenarios.schema import Scenario
from dynsurf.sweeps import executors as ex
from dynsurf.sweeps.driver import check_code, tag_chunks
from dynsurf.sweeps.plan import code_identity
from dynsurf.sweeps.spec import SweepError
from dynsurf.sweeps.store import MANIFEST, Store, pyarrow
from dynsurf.tuning.spec import U_CMD

_counter = itertools.count()


class EvalError(ValueError):
    """An evaluation could not be started (another tuning's folder, another code version)."""


class ChunksFailed(EvalError):
    """Chunks of a call could not be computed (the finished ones are stored: rerun)."""


def control_signals(base: Scenario) -> list[str]:
    """Names of the loop's controller outputs (``["u"]`` for P1), the signals of :data:`U_CMD`.

    Raises
    ------
    ValueError
        The scenario names no control signal.
    """
    from dynsurf.engine.simulate import pack

    names = list(pack(base).control_names)
    if not names:
        raise ValueError(f"{U_CMD}: scenario {base.scenario.name!r} names no controller output")
    return names


class EvalPlan:
    """The runs of a tuning, appended call by call: what :class:`~dynsurf.sweeps.store.Store`
    writes (the attributes of a :class:`~dynsurf.sweeps.plan.Plan` it uses)."""

    def __init__(self, hash: str, paths: list[str], chunk_size: int) -> None:  # noqa: A002
        self.hash, self.paths, self.chunk_size = hash, list(paths), int(chunk_size)
        self.code = code_identity()
        self.columns: dict[str, list[Any]] = {p: [] for p in self.paths}
        self._chunks: list[range] = []

    @property
    def identity(self) -> str:
        """Hex SHA-256 of the plan hash and the code (as :attr:`Plan.identity`)."""
        return hashlib.sha256(f"{self.hash}\n{self.code}".encode()).hexdigest()

    @property
    def n_runs(self) -> int:
        """Runs so far."""
        return len(self.columns[self.paths[0]])

    @property
    def n_chunks(self) -> int:
        """Chunks so far."""
        return len(self._chunks)

    def chunk_runs(self, k: int) -> range:
        """Run ids of chunk ``k``."""
        return self._chunks[k]

    def add(self, rows: dict[str, list[Any]], groups: list[int]) -> list[int]:
        """Append one call's runs (``rows``: a column per path); return its chunk indices.

        A chunk holds at most ``chunk_size`` runs of one group (base scenario).
        """
        lo = self.n_runs
        for p in self.paths:
            self.columns[p].extend(rows[p])
        out: list[int] = []
        start = 0
        for i in range(1, len(groups) + 1):
            if i == len(groups) or groups[i] != groups[start] or i - start == self.chunk_size:
                out.append(len(self._chunks))
                self._chunks.append(range(lo + start, lo + i))
                start = i
        return out


class Evaluations:
    """Runs calls of (overrides, base) through an executor, into a store when ``out`` is set.

    Parameters
    ----------
    bases : list of Scenario
        The base scenarios (a run names one by index).
    executor : Executor
    plan_hash : str
        Identity of the evaluations (spec and resolved bases); a folder holding another is
        refused.
    paths : list of str
        The stored columns that describe each run (call, candidate, values …).
    kinds : dict
        Column kind of each path (``int``, ``float``, ``str`` …).
    keys : list of str
        Paths a stored chunk must match to be read back (the scaled candidates).
    out : Path, optional
        The results directory (none: nothing stored, nothing resumed).
    describe : dict
        Manifest fields (:meth:`dynsurf.sweeps.store.Store.open`) besides the kinds.
    chunk_size : int
    u_cmd : bool
        Record the control signals for :data:`U_CMD`.
    allow_code_change : bool
        Resume a folder whose rows another dynsurf version computed, and accept chunks from
        workers of another version (the manifest records every version), as
        ``dynsurf sweep --allow-code-change``.
    """

    def __init__(self, bases: list[Scenario], executor: ex.Executor, plan_hash: str,
                 paths: list[str], kinds: dict[str, str], keys: list[str], *,
                 out: Path | None = None, describe: dict[str, Any] | None = None,
                 chunk_size: int = 128, u_cmd: bool = False,
                 allow_code_change: bool = False) -> None:
        self.executor = executor
        self.plan = EvalPlan(plan_hash, paths, chunk_size)
        self.keys = keys
        self.allow = allow_code_change
        self.signals = sorted({s for b in bases for s in control_signals(b)}) if u_cmd else []
        self._extra = {"simulation.record_every": 1} if u_cmd else {}
        self._bases = [scenario_dict(b) for b in bases]
        self.store: Store | None = None
        self.key = f"dynsurf-eval-{plan_hash[:12]}-{os.getpid()}-{next(_counter)}"
        if out is not None:
            self.store = Store(out)
            info = {**(describe or {}), "param_kinds": kinds, "metrics": list(METRIC_NAMES),
                    "signals": self.signals, "series": False}
            try:
                self.store.open(self.plan, info)
                done = {int(f.name[6:-8]) for f in self.store.runs.glob("chunk-*.parquet")}
                check_code(self.store, self.plan, done, self.allow)  # type: ignore[arg-type]
            except SweepError as err:
                self.store.close()
                raise EvalError(str(err)) from None

    def close(self) -> None:
        """Release the results directory."""
        if self.store is not None:
            self.store.close()

    # ------------------------------------------------------------------ stored chunks
    def _stored(self, k: int) -> dict[str, list[Any]] | None:
        """The columns of chunk ``k`` if its file holds exactly the runs asked for."""
        if self.store is None:
            return None
        pa = pyarrow()
        f = self.store.runs / f"chunk-{k:05d}.parquet"
        if not f.exists():
            return None
        try:
            tab = pa.parquet.read_table(f)
        except (OSError, pa.ArrowException):
            return None
        meta = tab.schema.metadata or {}
        ids = self.plan.chunk_runs(k)
        if meta.get(b"dynsurf.plan_hash", b"").decode() != self.plan.hash \
                or tab.num_rows != len(ids):
            return None
        cols = tab.to_pydict()
        for key in ("run_id", *self.keys):
            want = list(ids) if key == "run_id" else self.plan.columns[key][ids.start:ids.stop]
            if cols.get(key) != want:
                return None
        return cols

    def _write(self, k: int, res: dict[str, Any]) -> None:
        code = str(res.get("code") or self.plan.code)
        if res.get("pid") != os.getpid() and code != self.plan.code and not self.allow:
            raise EvalError(f"chunk {k} was computed by dynsurf {code} (worker process "
                            f"{res.get('pid')}), but this runs dynsurf {self.plan.code}: run "
                            f"the same dynsurf on every worker, or pass --allow-code-change")
        if self.store is not None:
            tag_chunks(self.store, code)
            self.store.write_chunk(self.plan, k, res["columns"])

    # ------------------------------------------------------------------ one call
    def run(self, rows: dict[str, list[Any]], overrides: list[dict[str, Any]],
            groups: list[int]) -> tuple[np.ndarray, np.ndarray, list[str], int]:
        """Compute (or read back) one call's runs.

        Parameters
        ----------
        rows : dict
            A column per path, one value per run.
        overrides : list of dict
            Dotted-path overrides of each run.
        groups : list of int
            The base scenario of each run (runs of one base must be consecutive to share
            chunks).

        Returns
        -------
        metrics : ndarray, shape (runs, len(METRICS))
        codes : ndarray of int
            Status code per run (0 ok; ``dynsurf.sweeps.executors.ERROR``, −1, for a run that
            raised, e.g. a parameter the scenario refuses).
        status : list of str
        replayed : int
            Runs read back from the store.

        Raises
        ------
        ChunksFailed
            Chunks could not be computed (the finished ones are kept: rerun to resume).
        """
        lo = self.plan.n_runs
        chunks = self.plan.add(rows, groups)
        got: dict[int, dict[str, list[Any]]] = {}
        todo = []
        for k in chunks:
            cols = self._stored(k)
            if cols is None:
                todo.append(k)
            else:
                got[k] = cols
        replayed = sum(len(self.plan.chunk_runs(k)) for k in got)

        def tasks() -> Any:
            for k in todo:
                ids = self.plan.chunk_runs(k)
                yield ex.ChunkTask(
                    index=k, run_ids=list(ids),
                    overrides=[{**overrides[i - lo], **self._extra} for i in ids],
                    base=self._bases[groups[ids.start - lo]], metrics=list(METRIC_NAMES),
                    signals=self.signals)

        def on_result(res: dict[str, Any]) -> None:
            k = int(res["index"])
            self._write(k, res)
            got[k] = res["columns"]

        failed = self.executor.run(tasks(), on_result, key=self.key) if todo else []
        if failed:
            raise ChunksFailed(f"{len(failed)} chunk(s) could not be computed (chunk "
                            f"{failed[0].index}: {failed[0].message}); finished chunks are "
                            f"kept: rerun the same command to resume")
        if self.store is not None and (todo or self.store.manifest.get("n_runs") !=
                                       self.plan.n_runs):
            self._manifest()
        met, codes, status = [], [], []
        for k in chunks:
            c = got[k]
            n = len(c["run_id"])
            block = [c[m] for m in METRIC_NAMES]
            u = np.array([c[f"{s}.max_abs"] for s in self.signals], dtype=float)
            block.append(np.max(u, axis=0) if self.signals else np.full(n, math.nan))
            met.append(np.array(block, dtype=float).T)
            codes.extend(int(x) for x in c["status_code"])
            status.extend(c["status"])
        return np.concatenate(met), np.array(codes, dtype=np.int64), status, replayed

    def _manifest(self) -> None:
        from dynsurf.core.atomic import write_text
        from dynsurf.results.result import json_text

        assert self.store is not None
        self.store.manifest.update(n_runs=self.plan.n_runs, n_chunks=self.plan.n_chunks)
        write_text(self.store.dir / MANIFEST, json_text(self.store.manifest))

