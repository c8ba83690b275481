"""The results store: a directory of Parquet files, one per chunk, each written atomically.

Layout of a results directory::

    DIR/sweep.json                 manifest: plan hash, sizes, columns, dynsurf version
    DIR/spec.toml                  the sweep file as given
    DIR/runs/chunk-00012.parquet   one row per run of chunk 12 (a Parquet dataset)
    DIR/series/chunk-00012.npz     kept time series (only with ``series = true``)

Every file (chunks, series, the manifest, ``spec.toml``) is written through
:mod:`dynsurf.core.atomic`: to a temporary name in the same directory, then moved into place
with :func:`os.replace`, so a file either holds a complete chunk or does not exist: resuming a
sweep only has to list the chunk files.  A write that fails (full disk, read-only) raises
:class:`~dynsurf.core.atomic.OutputError`, one line naming the file; the chunks already
written are kept and the same command resumes later.

A directory whose manifest is missing or unreadable (e.g. its first write failed) but that
holds no chunk file is treated as new; one that holds chunk files but no valid manifest is
refused with a one-line message saying how to recover.  ``DIR/runs`` reads as one table with
:func:`read_results`, ``pyarrow.dataset.dataset(DIR / "runs")`` or
``pandas.read_parquet(DIR / "runs")``.
"""

from __future__ import annotations

import io
import json
import re
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from dynsurf.core.atomic import OutputError, write_bytes, write_text
from dynsurf.sweeps.spec import SweepError

FORMAT = 1
MANIFEST = "sweep.json"
_CHUNK = re.compile(r"chunk-(\d{5,})\.parquet$")

#: Columns every row has, besides the swept parameters, metrics and signal summaries.
STATUS_COLUMNS = ["status", "status_code", "status_time", "status_message", "wall_s"]
SIGNAL_STATS = ["final", "max_abs", "rms"]


def pyarrow() -> Any:
    """Import pyarrow or fail with the install hint."""
    try:
        import pyarrow as pa
        import pyarrow.parquet  # noqa: F401
    except ImportError:
        raise SweepError("sweeps store results with pyarrow, which is not installed: "
                         "pip install 'dynsurf[sweep]'") from None
    return pa


def chunk_name(k: int) -> str:
    """File name of chunk ``k``."""
    return f"chunk-{k:05d}.parquet"


#: Names a results directory may hold besides a valid manifest and still count as new.
_OWN = {MANIFEST, "spec.toml", ".lock", "runs", "series", "summary"}


def _is_debris(p: Path) -> bool:
    """A leftover temporary file of an interrupted atomic write (``.NAME.XXXX.part``)."""
    return p.name.startswith(".") and p.name.endswith((".part", ".tmp"))


def _chunk_files(runs: Path) -> list[Path]:
    """The chunk files of ``runs`` (none when the folder does not exist)."""
    if not runs.is_dir():
        return []
    return sorted(f for f in runs.glob("chunk-*.parquet") if _CHUNK.match(f.name))


def _load_manifest(path: Path) -> tuple[dict[str, Any] | None, str]:
    """``(manifest, "")``, or ``(None, why)`` when it is missing or unreadable."""
    try:
        man = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None, "missing"
    except (OSError, ValueError) as err:
        return None, f"unreadable: {' '.join(str(err).split())}"
    if not isinstance(man, dict) or "plan_hash" not in man:
        return None, "unreadable: not a sweep manifest"
    return man, ""


def _io(what: Path, err: OSError) -> OutputError:
    if isinstance(err, OutputError):
        return err
    return OutputError(f"{what}: cannot write: {err.strerror or err}")


def _kind(values: list[Any]) -> str:
    if all(isinstance(v, bool) for v in values):
        return "bool"
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return "int"
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return "float"
    if all(isinstance(v, str) for v in values):
        return "str"
    return "json"


def param_kinds(columns: dict[str, list[Any]]) -> dict[str, str]:
    """Column kind of each swept parameter: bool, int, float, str or json (anything else)."""
    return {p: _kind(v) for p, v in columns.items()}


def _pa_type(pa: Any, kind: str) -> Any:
    return {"bool": pa.bool_(), "int": pa.int64(), "float": pa.float64(),
            "str": pa.string(), "json": pa.string()}[kind]


def signal_columns(signals: list[str]) -> list[str]:
    """Names of the per-run signal summary columns (``u.final``, ``u.max_abs``, ``u.rms``)."""
    return [f"{s}.{st}" for s in signals for st in SIGNAL_STATS]


def _describe(plan: Any) -> dict[str, Any]:
    """The manifest fields a sweep's plan gives (see :meth:`Store.open`)."""
    loaded = plan.loaded
    spec = loaded.spec
    return {"name": loaded.name, "spec_file": loaded.src, "mode": spec.mode,
            "grid_paths": [a.path for a in spec.grid],
            "param_paths": [p.path for p in spec.params],
            "param_kinds": param_kinds(plan.columns), "metrics": loaded.metrics,
            "signals": list(spec.signals), "series": spec.series,
            "base": loaded.base.scenario.name, "spec_text": loaded.text}


class Store:
    """One sweep's results directory, opened for writing by one driver at a time."""

    def __init__(self, directory: str | Path) -> None:
        self.dir = Path(directory)
        self.runs = self.dir / "runs"
        self.series_dir = self.dir / "series"
        self._lock_fh: Any = None
        self.manifest: dict[str, Any] = {}
        self._schema: Any = None
        self._kinds: dict[str, str] = {}

    # ------------------------------------------------------------------ opening
    def open(self, plan: Any, describe: dict[str, Any] | None = None) -> None:
        """Create or reopen the directory for ``plan``; refuse one made by another plan.

        ``describe`` replaces the manifest fields taken from a sweep's spec (:func:`describe`)
        for a caller whose runs are not a sweep plan (``dynsurf tune``): the same keys, and
        ``param_kinds`` since its columns may still be empty, and ``spec_text``.

        Raises
        ------
        SweepError
            The directory holds another sweep, foreign files, or chunk files without a valid
            manifest (one line saying how to recover).
        dynsurf.core.atomic.OutputError
            The directory, its lock, ``spec.toml`` or the manifest cannot be written.
        """
        pa = pyarrow()
        man_path = self.dir / MANIFEST
        if self.dir.exists() and not self.dir.is_dir():
            raise SweepError(f"{self.dir}: exists and is not a directory")
        old: dict[str, Any] | None = None
        if self.dir.is_dir():
            old, why = _load_manifest(man_path)
            if old is not None:
                if old.get("plan_hash") != plan.hash:
                    raise SweepError(
                        f"{self.dir}: holds another sweep ({old.get('name', '?')!r}, plan "
                        f"{str(old.get('plan_hash', '?'))[:12]}); this spec's plan is "
                        f"{plan.hash[:12]} (the spec or its base scenario changed): use "
                        f"another --out or remove the directory")
            else:
                chunks = _chunk_files(self.runs)
                if chunks:
                    raise SweepError(
                        f"{self.dir}: holds {len(chunks)} chunk file(s) but its {MANIFEST} is "
                        f"{why}; to recover, restore {man_path} from the sweep that made "
                        f"them, or remove {self.runs} (its results are lost) and rerun to "
                        f"start over, or use another --out")
                foreign = [p.name for p in self.dir.iterdir()
                           if p.name not in _OWN and not _is_debris(p)]
                if foreign:
                    raise SweepError(f"{self.dir}: exists, is not empty and is not a sweep "
                                     f"directory; use another --out")
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise _io(self.dir, err) from None
        self._lock()
        try:
            self.runs.mkdir(exist_ok=True)
            for stale in self.runs.iterdir():
                if _is_debris(stale):
                    stale.unlink(missing_ok=True)
        except OSError as err:
            raise _io(self.runs, err) from None
        info = dict(describe if describe is not None else _describe(plan))
        spec_text = info.pop("spec_text")
        self._kinds = info["param_kinds"]
        from dynsurf import __version__

        self.manifest = {
            "format": FORMAT, "name": info.pop("name"), "plan_hash": plan.hash,
            "spec_file": info.pop("spec_file"), "mode": info.pop("mode"),
            "n_runs": plan.n_runs, "n_chunks": plan.n_chunks, "chunk_size": plan.chunk_size,
            **info, "dynsurf_version": __version__,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        if old is not None:
            self.manifest["created"] = old.get("created", self.manifest["created"])
        else:  # spec first: a valid manifest implies a complete spec.toml beside it
            from dynsurf.results.result import json_text

            write_text(self.dir / "spec.toml", spec_text)
            write_text(man_path, json_text(self.manifest))
        fields = [pa.field("run_id", pa.int64()), pa.field("chunk", pa.int32())]
        fields += [pa.field(p, _pa_type(pa, self._kinds[p])) for p in plan.paths]
        fields += [pa.field(m, pa.float64()) for m in self.manifest["metrics"]]
        fields += [pa.field(c, pa.float64())
                   for c in signal_columns(self.manifest["signals"])]
        fields += [pa.field("status", pa.string()), pa.field("status_code", pa.int16()),
                   pa.field("status_time", pa.float64()),
                   pa.field("status_message", pa.string()), pa.field("wall_s", pa.float64())]
        self._schema = pa.schema(fields, metadata={"dynsurf.plan_hash": plan.hash})

    def _lock(self) -> None:
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not on POSIX: no lock
            return
        try:
            fh = open(self.dir / ".lock", "a+")  # noqa: SIM115 - held until close()
        except OSError as err:
            raise _io(self.dir / ".lock", err) from None
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            raise SweepError(f"{self.dir}: another sweep process is writing here; wait for it "
                             f"or use another --out") from None
        self._lock_fh = fh

    def close(self) -> None:
        """Release the directory lock."""
        if self._lock_fh is not None:
            self._lock_fh.close()
            self._lock_fh = None

    # ------------------------------------------------------------------ chunks
    def finished(self, plan: Any) -> set[int]:
        """Chunks whose file is complete (right plan, right number of rows)."""
        pa = pyarrow()
        done: set[int] = set()
        for f in self.runs.glob("chunk-*.parquet"):
            mt = _CHUNK.match(f.name)
            if not mt:
                continue
            k = int(mt.group(1))
            if k >= plan.n_chunks:
                continue
            try:
                md = pa.parquet.read_metadata(f)
                meta = md.schema.to_arrow_schema().metadata or {}
            except (OSError, pa.ArrowException):
                continue  # unreadable: recomputed and overwritten
            if (md.num_rows == len(plan.chunk_runs(k))
                    and meta.get(b"dynsurf.plan_hash", b"").decode() == plan.hash):
                done.add(k)
        return done

    def write_chunk(self, plan: Any, k: int, rows: dict[str, list[Any]]) -> Path:
        """Write chunk ``k`` atomically: the worker's columns plus the swept parameters."""
        pa = pyarrow()
        ids = rows["run_id"]
        if list(ids) != list(plan.chunk_runs(k)):
            raise SweepError(f"chunk {k}: got runs {ids[:3]}… but the plan has "
                             f"{list(plan.chunk_runs(k))[:3]}…")
        cols: dict[str, Any] = {"run_id": ids, "chunk": [k] * len(ids)}
        for p in plan.paths:
            vals = [plan.columns[p][i] for i in ids]
            if self._kinds[p] == "json":
                vals = [json.dumps(v) for v in vals]
            cols[p] = vals
        for f in self._schema:
            if f.name not in cols:
                cols[f.name] = rows[f.name]
        table = pa.Table.from_pydict(cols, schema=self._schema)
        buf = io.BytesIO()
        pa.parquet.write_table(table, buf)
        return write_bytes(self.runs / chunk_name(k), buf.getvalue())

    def write_series(self, k: int, arrays: dict[str, np.ndarray]) -> Path:
        """Write the kept time series of chunk ``k`` (``.npz``, atomically)."""
        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        return write_bytes(self.series_dir / f"chunk-{k:05d}.npz", buf.getvalue())

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_manifest(directory: str | Path) -> dict[str, Any]:
    """The manifest of a results directory.

    Raises
    ------
    SweepError
        No manifest (not a results directory) or an unreadable one (one line).
    """
    path = Path(directory) / MANIFEST
    man, why = _load_manifest(path)
    if man is None:
        if why == "missing":
            raise SweepError(f"{directory}: not a sweep results directory (no {MANIFEST})")
        raise SweepError(f"{path}: {why.replace('unreadable', 'unreadable sweep manifest', 1)}")
    return man


def read_results(directory: str | Path, columns: list[str] | None = None, *,
                 on_unreadable: Callable[[Path, str], None] | None = None) -> Any:
    """All finished rows of a sweep as one ``pyarrow.Table``, sorted by run id.

    Parameters
    ----------
    directory : str or Path
        A results directory (``--out`` of ``dynsurf sweep``).
    columns : list of str, optional
        Only these columns.
    on_unreadable : callable, optional
        Called as ``on_unreadable(chunk_file, one_line_reason)`` for a chunk file that
        cannot be read (corrupt, truncated), which is then skipped; without it such a file
        raises :class:`SweepError`.  Rerunning the sweep recomputes an unreadable chunk.

    Returns
    -------
    pyarrow.Table
        Call ``.to_pandas()`` on it for a DataFrame.

    Raises
    ------
    SweepError
        Not a results directory, no finished chunk, or an unreadable chunk file (named).
    """
    pa = pyarrow()
    man = read_manifest(directory)
    tables = []
    for f in _chunk_files(Path(directory) / "runs"):
        try:
            meta = pa.parquet.read_schema(f).metadata or {}
            if meta.get(b"dynsurf.plan_hash", b"").decode() != man["plan_hash"]:
                continue
            t = pa.parquet.read_table(f, columns=columns)
        except (OSError, pa.ArrowException) as err:
            why = " ".join(str(err).split())[:200] or type(err).__name__
            if on_unreadable is None:
                raise SweepError(f"{f}: unreadable chunk file ({why}); rerun the sweep to "
                                 f"recompute it") from None
            on_unreadable(f, why)
            continue
        tables.append(t.replace_schema_metadata(None))
    if not tables:
        raise SweepError(f"{directory}: no finished chunks yet")
    table = pa.concat_tables(tables)
    if columns is None or "run_id" in columns:
        table = table.sort_by("run_id")
    return table


def read_series(directory: str | Path, run_id: int) -> dict[str, np.ndarray]:
    """The kept time series of one run (``t`` and each signal), for ``series = true`` sweeps."""
    man = read_manifest(directory)
    if not man.get("series"):
        raise SweepError(f"{directory}: this sweep kept no time series (series = false)")
    k = run_id // man["chunk_size"]
    path = Path(directory) / "series" / f"chunk-{k:05d}.npz"
    if not path.exists():
        raise SweepError(f"{directory}: run {run_id} is not finished yet")
    with np.load(path) as z:
        pre = f"run{run_id}."
        return {key.removeprefix(pre): z[key] for key in z.files if key.startswith(pre)}
