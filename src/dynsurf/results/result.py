"""Simulation results: every named signal over time, with the settings that produced it."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from dynsurf import metrics as M
from dynsurf.core.layout import ACC_SIZE, OK, STATUS_NAMES

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd
    from matplotlib.figure import Figure


@dataclass(frozen=True)
class Status:
    """How a run ended.

    Attributes
    ----------
    code : int
        0 ok, 1 diverged, 2 bound violated, 3 singular law, 4 invalid step.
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

        Computed by the same trapezoid accumulator the engine runs online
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

    def to_csv(self, path: str | Path) -> Path:
        """Write ``t`` and every signal as CSV (header row of names); return the path."""
        path = Path(path)
        header = ",".join(["t", *self.names])
        np.savetxt(path, np.column_stack([self.t, self.data]), delimiter=",", header=header,
                   comments="", fmt="%.17g")
        return path

    def to_mat(self, path: str | Path) -> Path:
        """Write a MATLAB ``.mat`` file: ``t``, one variable per signal, and ``meta`` (JSON)."""
        from scipy.io import savemat

        path = Path(path)
        out: dict[str, Any] = {"t": self.t}
        for i, n in enumerate(self.names):
            out[n] = self.data[:, i]
        out["meta"] = json.dumps(self.meta(), default=str)
        savemat(path, out, do_compression=True)
        return path

    def meta(self) -> dict[str, Any]:
        """Scenario, settings and status as plain data."""
        return {"scenario": self.scenario, "settings": self.settings,
                "status": {"code": self.status.code, "name": self.status.name,
                           "time": self.status.time, "where": self.status.where,
                           "value": self.status.value, "message": self.status.message}}

    def save(self, directory: str | Path, stem: str = "run") -> Path:
        """Write ``stem.csv`` and ``stem.json`` (scenario, settings, status, metrics)."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        self.to_csv(d / f"{stem}.csv")
        meta = self.meta()
        meta["metrics"] = self.metrics() if "e" in self.names else {}
        (d / f"{stem}.json").write_text(json.dumps(meta, indent=2, default=str))
        return d

    def plot(self, *names: str, ax: Any = None) -> Figure:
        """Plot signals against time, one axis per name (default: y with y_d, e, u with v).

        Returns
        -------
        matplotlib.figure.Figure
        """
        from dynsurf.plots import plot_result

        return plot_result(self, *names, ax=ax)
