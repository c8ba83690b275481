"""Simulation results: every named signal over time, with the settings that produced it."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np

from dynsurf import metrics as M
from dynsurf.core.atomic import FileSet, write_with
from dynsurf.core.layout import ACC_SIZE, OK, STATUS_NAMES

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd
    from matplotlib.figure import Figure


def json_safe(obj: Any) -> Any:
    """``obj`` as strict-JSON data: non-finite floats become ``None``, recursively.

    Dicts (keys made strings), lists, tuples and sets are walked; numpy scalars and arrays
    become Python numbers and lists; paths and any other object become their ``str``.

    Parameters
    ----------
    obj : Any
        Plain data, possibly holding numpy values, ``nan`` or ``inf``.

    Returns
    -------
    Any
        Data that ``json.dumps(..., allow_nan=False)`` accepts.
    """
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, np.generic):
        obj = obj.item()
        if isinstance(obj, (bytes, complex)):
            return str(obj)
        return json_safe(obj)
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [json_safe(v) for v in obj]
    return str(obj)


def json_text(obj: Any, indent: int | None = 2) -> str:
    """Strict JSON text of ``obj`` (see :func:`json_safe`): never ``NaN`` or ``Infinity``."""
    return json.dumps(json_safe(obj), indent=indent, allow_nan=False) + "\n"


def loops(names: list[str]) -> list[tuple[str, str, str]]:
    """``(label, error signal, input signal)`` of a SISO result or of each MIMO subsystem.

    A SISO result (signal ``e``) has one loop with an empty label; a MIMO result has
    ``("subsystem j", "ej", "vj")`` for ``j = 1, 2, …`` (``uj`` when it has no ``vj``).
    """
    if "e" in names:
        return [("", "e", "v" if "v" in names else "u")]
    out = []
    j = 1
    while f"e{j}" in names:
        out.append((f"subsystem {j}", f"e{j}", f"v{j}" if f"v{j}" in names else f"u{j}"))
        j += 1
    return out


#: Time-series file formats of :meth:`Result.save` (``dynsurf run/reproduce --series``).
SERIES_FORMATS = ("parquet", "csv")
#: Figure file formats (``dynsurf run/reproduce --format``).
FIGURE_FORMATS = ("png", "svg", "pdf")
#: ``printf`` float format of the CSV files :meth:`Result.save` writes (9 significant
#: digits: single-precision round trip, a third of the size of full precision).
CSV_FLOAT_FORMAT = "%.9g"


def parquet_available() -> bool:
    """True when :mod:`pyarrow` (the ``sweep`` extra) can be imported, so Parquet can be
    written."""
    try:
        import pyarrow  # noqa: F401
        import pyarrow.parquet  # noqa: F401
    except ImportError:
        return False
    return True


def default_series_format() -> str:
    """``"parquet"`` where :mod:`pyarrow` is installed, else ``"csv"``."""
    return "parquet" if parquet_available() else "csv"


@dataclass(frozen=True)
class Status:
    """How a run ended.

    Attributes
    ----------
    code : int
        0 ok, 1 diverged, 2 bound violated, 3 singular law, 4 invalid step, 5 not run,
        6 invalid input (batches).
    time : float
        Time of the stop (``nan`` when ok).
    where : str
        The state, signal or subsystem concerned.
    value : float
        The offending value (for a bound violation: the margin, negative outside).
    """

    code: int = OK
    time: float = math.nan
    where: str = ""
    value: float = math.nan

    @property
    def ok(self) -> bool:
        """True when the run reached its horizon."""
        return self.code == OK

    @property
    def name(self) -> str:
        """Short name of the status."""
        return STATUS_NAMES.get(self.code, f"status {self.code}")

    @property
    def message(self) -> str:
        """One line for people."""
        if self.ok:
            return "ok"
        if math.isnan(self.time):  # not a stop in time: invalid input, not run
            return f"{self.name}: {self.where}" if self.where else self.name
        return f"{self.name} at t = {self.time:.6g} s: {self.where} = {self.value:.6g}"


class SimulationStopped(RuntimeError):
    """Raised by :meth:`Result.raise_for_status`; the partial result is in ``.result``."""

    def __init__(self, result: Result) -> None:
        super().__init__(result.status.message)
        self.result = result


@dataclass
class Result:
    """Time series of every named signal of one run, plus its parameters and settings.

    Attributes
    ----------
    t : ndarray
        Sample times (accepted steps only).
    data : ndarray
        Shape ``(len(t), len(names))``.
    names : list of str
        Signal names (``y``, ``y_d``, ``e``, ``u``, ``v``, ``s1``, …).
    scenario : dict
        The scenario that produced the run (plain data, rerunnable).
    settings : dict
        Solver, dt, timing mode, wall time and family details.
    status : Status
        How the run ended.
    acc : dict
        Metric accumulators computed online by the engine, keyed by signal.
    """

    t: np.ndarray
    data: np.ndarray
    names: list[str]
    scenario: dict[str, Any]
    settings: dict[str, Any]
    status: Status = field(default_factory=Status)
    acc: dict[str, np.ndarray] = field(default_factory=dict)

    def _summary(self) -> list[tuple[str, str]]:
        """``(field, value)`` pairs of the short repr and of the notebook table."""
        from dynsurf.core.display import num, short_list

        n = int(self.t.size)
        span = f"t = {num(float(self.t[0]))} … {num(float(self.t[-1]))} s" if n else "empty"
        rows = [("status", self.status.message),
                ("samples", f"{n} samples ({span})"),
                ("signals", f"{len(self.names)}: {short_list(self.names)}")]
        try:
            met = self.loop_metrics()
        except (KeyError, ValueError, IndexError):
            met = {}
        if met and all(isinstance(v, float) for v in met.values()):
            rows.append(("metrics", ", ".join(f"{k} = {num(met[k])}" for k in
                                              ("IAE", "ISDE", "IAV", "max_abs_e") if k in met)))
        elif met:
            rows.append(("metrics", f"{len(met)} subsystems (loop_metrics())"))
        rows.append(("plant", str(self.scenario.get("plant", {}).get("type", "?"))))
        wall = self.settings.get("wall_time_s")
        if isinstance(wall, float) and math.isfinite(wall):
            rows.append(("wall time", f"{num(wall)} s ({self.settings.get('engine', '')})"))
        return rows

    def __repr__(self) -> str:
        from dynsurf.core.display import one_line

        name = str(self.scenario.get("scenario", {}).get("name", "run"))
        keep = ("status", "samples", "metrics")
        return one_line("Result", name, [v for k, v in self._summary() if k in keep])

    def _repr_html_(self) -> str:
        from dynsurf.core.display import html_table

        name = str(self.scenario.get("scenario", {}).get("name", "run"))
        return html_table(f"Result of {name}", self._summary())

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.data[:, self.names.index(name)]
        except ValueError:
            raise KeyError(f"no signal {name!r}; have: {', '.join(self.names)}") from None

    @property
    def ok(self) -> bool:
        """True when the run reached its horizon."""
        return self.status.ok

    def raise_for_status(self) -> Result:
        """Raise :class:`SimulationStopped` unless the run ended ok; return self otherwise."""
        if not self.ok:
            raise SimulationStopped(self)
        return self

    def _acc(self, name: str) -> np.ndarray:
        tw = self.settings.get("t_window")
        tw = math.inf if tw is None else tw
        if name in self.acc:  # accumulated online at every accepted step
            return self.acc[name]
        if self.t.size < 2:
            return np.zeros(ACC_SIZE)
        return M.accumulate(self.t, self[name], tw)

    @property
    def duration(self) -> float:
        """Length of the computed part of the run (every accepted step, recorded or not)."""
        if "steps_done" in self.settings and self.acc:
            return float(self.settings["steps_done"] * self.settings["dt"])
        return float(self.t[-1] - self.t[0]) if self.t.size > 1 else math.nan

    def metrics(self, error: str = "e", control: str = "v") -> dict[str, float]:
        """IAE, ISDE, IAV, ISDV (spec §1.5) and ISE, ITAE, max|e|, RMS e, max|v|.

        From the accumulators the engine fills online (RK4 stage values, or the adaptive
        pair's integrands), else the trapezoid over the stored samples
        (:mod:`dynsurf.metrics`), over the part of the run that was computed.
        """
        dur = self.duration
        if not dur > 0:
            return dict.fromkeys(("IAE", "ISDE", "IAV", "ISDV", "ISE", "ITAE", "max_abs_e",
                                  "RMS_e", "max_abs_v"), math.nan)
        return M.tracking_metrics(self._acc(error), self._acc(control), dur)

    # ------------------------------------------------------------------ conversion
    def to_pandas(self) -> pd.DataFrame:
        """A DataFrame indexed by time with one column per signal (needs pandas)."""
        try:
            import pandas as pd
        except ImportError as err:  # pragma: no cover
            raise ImportError("Result.to_pandas needs pandas: pip install 'dynsurf[pandas]'"
                              ) from err
        df = pd.DataFrame(self.data, columns=self.names)
        df.insert(0, "t", self.t)
        return df.set_index("t")

    def _write_csv(self, fh: IO[bytes], float_format: str = "%.17g") -> None:
        header = ",".join(["t", *self.names])
        np.savetxt(fh, np.column_stack([self.t, self.data]), delimiter=",", header=header,
                   comments="", fmt=float_format, encoding="utf-8")

    def _write_parquet(self, fh: IO[bytes]) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        cols = [pa.array(np.ascontiguousarray(self.t))]
        cols += [pa.array(np.ascontiguousarray(self.data[:, i])) for i in range(len(self.names))]
        table = pa.Table.from_arrays(cols, names=["t", *self.names])
        meta = {b"dynsurf.meta": json_text(self.meta(), indent=None).encode("utf-8")}
        # floats compress best split by byte (no dictionary): ~25 % smaller than plain zstd
        pq.write_table(table.replace_schema_metadata(meta), fh, compression="zstd",
                       use_dictionary=False, use_byte_stream_split=True)

    def _series_writer(self, series: str) -> tuple[str, Any]:
        """``(suffix, writer)`` of a series format of :data:`SERIES_FORMATS`."""
        if series == "csv":
            return ".csv", lambda fh: self._write_csv(fh, CSV_FLOAT_FORMAT)
        if series == "parquet":
            if not parquet_available():
                raise ImportError("series='parquet' needs pyarrow: pip install "
                                  "'dynsurf[sweep]' (or write series='csv')")
            return ".parquet", self._write_parquet
        raise ValueError(f"series must be one of {', '.join(SERIES_FORMATS)} (got {series!r})")

    def to_parquet(self, path: str | Path) -> Path:
        """Write ``t`` and every signal as a Parquet table (float64, byte-split, zstd).

        The scenario, settings and status are in the file's metadata under
        ``dynsurf.meta`` (JSON).  Needs :mod:`pyarrow`; written atomically like
        :meth:`to_csv`.  Returns the path.
        """
        return write_with(path, self._series_writer("parquet")[1])

    def to_csv(self, path: str | Path, float_format: str = "%.17g") -> Path:
        """Write ``t`` and every signal as CSV (header row of names); return the path.

        ``float_format`` is a ``printf`` format (default: full precision, exact round
        trip; :data:`CSV_FLOAT_FORMAT` is what :meth:`save` writes).

        The file is written atomically (:func:`dynsurf.core.atomic.write_with`): it is
        complete or, on failure, the previous file is left as it was.

        Raises
        ------
        dynsurf.core.atomic.OutputError
            The file could not be written (one line naming it).
        """
        return write_with(path, lambda fh: self._write_csv(fh, float_format))

    def to_mat(self, path: str | Path) -> Path:
        """Write a MATLAB ``.mat`` file: ``t``, one variable per signal, and ``meta`` (JSON).

        Written atomically, like :meth:`to_csv`.
        """
        from scipy.io import savemat

        out: dict[str, Any] = {"t": self.t}
        for i, n in enumerate(self.names):
            out[n] = self.data[:, i]
        out["meta"] = json_text(self.meta(), indent=None)
        return write_with(path, lambda fh: savemat(fh, out, do_compression=True))

    def meta(self) -> dict[str, Any]:
        """Scenario, settings and status as plain data."""
        return {"scenario": self.scenario, "settings": self.settings,
                "status": {"code": self.status.code, "name": self.status.name,
                           "time": self.status.time, "where": self.status.where,
                           "value": self.status.value, "message": self.status.message}}

    def loop_metrics(self) -> dict[str, Any]:
        """The metrics ``dynsurf run`` prints: flat for SISO, one dict per MIMO subsystem.

        Returns
        -------
        dict
            SISO: ``{"IAE": …, …}`` of ``e`` and ``v`` (``u`` without ``v``); MIMO:
            ``{"subsystem 1": {"IAE": …, …}, …}`` of ``e1``/``v1``, ``e2``/``v2``, …;
            empty when the result has no error signal.
        """
        lp = loops(self.names)
        if len(lp) == 1 and not lp[0][0]:
            return self.metrics(error=lp[0][1], control=lp[0][2])
        return {label: self.metrics(error=e, control=c) for label, e, c in lp}

    def save(self, directory: str | Path, stem: str = "run", *,
             files: FileSet | None = None, series: str = "csv") -> Path:
        """Write ``stem.csv`` (or ``stem.parquet``) and ``stem.json`` (scenario, settings,
        status, metrics).

        The JSON is strict (non-finite numbers are ``null``); its ``metrics`` are those of
        :meth:`loop_metrics`, and ``metric_signals`` names the error and input signal of
        each set.  Both files appear together or not at all (:class:`FileSet`): a failed
        write leaves the previous files of ``stem`` intact.

        Parameters
        ----------
        directory : str or Path
            Output folder (created if missing).
        stem : str
            File name without suffix.
        files : FileSet, optional
            Stage both files in this set instead (they appear when its ``with`` block ends),
            to write them together with other files.
        series : {"csv", "parquet"}
            Format of the time series: CSV with :data:`CSV_FLOAT_FORMAT`, or Parquet
            (needs :mod:`pyarrow`; :func:`default_series_format`).

        Returns
        -------
        Path
            ``directory``.

        Raises
        ------
        dynsurf.core.atomic.OutputError
            A file could not be written (one line naming it).
        """
        d = Path(directory)
        meta = self.meta()
        meta["metrics"] = self.loop_metrics()
        lp = loops(self.names)
        sig = {label: {"error": e, "control": c} for label, e, c in lp}
        meta["metric_signals"] = sig[""] if len(lp) == 1 and not lp[0][0] else sig
        text = json_text(meta)
        suffix, writer = self._series_writer(series)
        if files is not None:
            files.write_with(d / f"{stem}{suffix}", writer)
            files.write_text(d / f"{stem}.json", text)
            return d
        with FileSet() as fs:
            fs.write_with(d / f"{stem}{suffix}", writer)
            fs.write_text(d / f"{stem}.json", text)
        return d

    def plot_names(self) -> tuple[str, ...]:
        """What :meth:`plot` draws by default: ``y``, ``e``, ``u`` (SISO), or every
        subsystem's error and input (MIMO)."""
        names = tuple(n for n in ("y", "e", "u") if n in self.names)
        if names:
            return names
        lp = loops(self.names)
        return (*[e for _, e, _ in lp], *[c for _, _, c in lp])

    def plot(self, *names: str, ax: Any = None) -> Figure:
        """Plot signals against time, one axis per name (default: :meth:`plot_names`).

        ``y`` also draws ``y_d``; an input draws the controller's and the actuator's output
        with the saturation limits; a P2 error draws its prescribed bounds (see
        :func:`dynsurf.plots.plot_result`).  Axes carry the units of ``plant.units``.  The
        user's matplotlib state is left alone: no backend is selected and no ``rcParams``
        change; without pyplot in use the figure is a plain :class:`matplotlib.figure.Figure`.

        Parameters
        ----------
        *names : str
            Recorded signals (:attr:`names`).
        ax : Axes or sequence of Axes, optional
            Draw into the user's axes (one for all names, or one per name).

        Returns
        -------
        matplotlib.figure.Figure
            The figure drawn (that of ``ax`` when given); save it with ``fig.savefig(path)``
            in any format matplotlib writes (PNG, SVG, PDF).

        Raises
        ------
        ValueError
            A name is not a signal of this result (the message lists the available ones),
            or there is nothing to plot.
        """
        from dynsurf.plots import plot_result

        unknown = [n for n in names if n not in self.names]
        if unknown:
            raise ValueError(f"cannot plot unknown signal{'s' if len(unknown) > 1 else ''} "
                             f"{', '.join(map(repr, unknown))}; available: "
                             f"{', '.join(self.names)}")
        names = names or self.plot_names()
        if not names:
            raise ValueError(f"nothing to plot by default; name signals (available: "
                             f"{', '.join(self.names)})")
        return plot_result(self, *names, ax=ax)
