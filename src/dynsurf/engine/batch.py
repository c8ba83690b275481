"""Batched runs: many closed loops, spread over threads, each through the one kernel call.

:func:`simulate_batch` builds and packs every run (:func:`dynsurf.engine.simulate.pack`) and
hands it to :func:`dynsurf.engine.simulate.run_packed`, the function that starts every
compiled run, :func:`dynsurf.simulate` included.  The family kernels are compiled with
``nogil=True``, so ``workers`` threads run kernels in parallel while the calling thread
prepares the next runs and hands them over in chunks (:func:`chunk_size`).  Each run
therefore performs the same operations in the same order as when it is run alone, and its
metrics, status, final state and signals are equal to the last bit (``tests/test_batch.py``),
whatever the number of threads.  No second compiled loop
exists for batches (a ``prange`` loop over the kernel took as long to compile as the kernel
itself).

Without ``record`` a run keeps only its metric accumulators, status and final state: the
memory of a batch does not grow with the number of steps.  :func:`monte_carlo` draws the
parameters of a batch from simple distributions.

Examples
--------
>>> import dynsurf as ds
>>> base = ds.scenario("chen2016/smd-case1")                               # doctest: +SKIP
>>> ovs = [{"actuator.v_max": v} for v in (10, 14, 18)]
>>> br = ds.simulate_batch(base, ovs)                                      # doctest: +SKIP
>>> br.to_pandas()[["actuator.v_max", "IAE", "status"]]                  # doctest: +SKIP
>>> draws = {"plant.params.m": ("rel_uniform", -0.3, 0.3)}               # ±30 %
>>> mc = ds.monte_carlo(base, draws, n=1000, seed=1)                     # doctest: +SKIP
"""

from __future__ import annotations

import math
import queue
import re
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numba
import numpy as np
from pydantic import ValidationError

from dynsurf.core.layout import INVALID_INPUT, IP_FAMILY, IP_NSIG, NOT_RUN
from dynsurf.core.packing import Packed
from dynsurf.engine import dispatch
from dynsurf.engine.simulate import (
    KernelSettings,
    check_size,
    kernel_settings,
    make_result,
    pack,
    run_packed,
    status_of,
)
from dynsurf.metrics import tracking_metrics
from dynsurf.results.result import Result, Status
from dynsurf.scenarios.loader import (
    ScenarioError,
    format_validation_error,
    get_path,
    provenance_after,
    scenario_dict,
    set_path,
    with_overrides,
)
from dynsurf.scenarios.schema import Scenario

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

METRIC_NAMES = ("IAE", "ISDE", "IAV", "ISDV", "ISE", "ITAE", "max_abs_e", "RMS_e", "max_abs_v")
DISTRIBUTIONS = ("uniform", "normal", "rel_uniform", "rel_normal")


@dataclass
class BatchResult:
    """Per-run outcome of :func:`simulate_batch`.

    Attributes
    ----------
    metrics : list of dict
        Per run, the dict of :meth:`Result.metrics` (IAE, ISDE, IAV, ISDV, ISE, ITAE, …),
        computed from the engine's online accumulators over the computed part of the run.
    status : list of Status
        How each run ended.
    final_state : list of ndarray
        Last accepted closed-loop state of each run.
    steps_done : ndarray of int
        Accepted steps of each run.
    overrides : list of dict
        The overrides that made each run from the base scenario (empty dicts when the runs
        were given as scenarios).
    results : list of Result or None
        Per-run time series, only with ``record=True``.
    wall_time_s : float
        Wall time of the whole call (packing and result assembly included).
    kernel_time_s : float
        Sum over runs of the wall time of their kernel calls (with several threads it
        exceeds ``wall_time_s``).
    groups : int
        Number of distinct packed layouts (family and array sizes) among the runs.
    workers : int
        Threads that ran kernels.
    state_names : list of list of str
        Names of the entries of each run's final state.
    slot_runs : int
        Runs packed by writing their overridden numbers into a copy of the base's packed
        parameters (no validation or packing per run: :class:`_SlotWriter`); the others went
        through validation and packing.  Either way a run's arrays are the same.
    """

    metrics: list[dict[str, float]]
    status: list[Status]
    final_state: list[np.ndarray]
    steps_done: np.ndarray
    overrides: list[dict[str, Any]]
    results: list[Result] | None = None
    wall_time_s: float = math.nan
    kernel_time_s: float = math.nan
    groups: int = 0
    workers: int = 1
    state_names: list[list[str]] = field(default_factory=list)
    slot_runs: int = 0

    def __len__(self) -> int:
        return len(self.metrics)

    def _summary(self) -> list[tuple[str, str]]:
        """``(field, value)`` pairs of the short repr and of the notebook table."""
        from dynsurf.core.display import num

        counts: dict[str, int] = {}
        for st in self.status:
            counts[st.name] = counts.get(st.name, 0) + 1
        rows = [("runs", f"{len(self)}: " + ", ".join(f"{v} {k}" for k, v in counts.items()))]
        for name in ("IAE", "max_abs_e"):
            vals = np.array([m.get(name, math.nan) for m in self.metrics], dtype=float)
            vals = vals[np.isfinite(vals)]
            if vals.size:
                lo, med, hi = np.percentile(vals, [0, 50, 100])
                rows.append((name, f"median {num(med)} (min {num(lo)}, max {num(hi)})"))
        rows.append(("wall time", f"{num(self.wall_time_s)} s, {self.workers} worker(s)"))
        return rows

    def __repr__(self) -> str:
        from dynsurf.core.display import one_line

        rows = dict(self._summary())
        return one_line("BatchResult", f"{len(self)} runs",
                        [rows["runs"].split(": ", 1)[-1],
                         f"IAE {rows['IAE']}" if "IAE" in rows else "",
                         f"wall {rows['wall time']}"])

    def _repr_html_(self) -> str:
        from dynsurf.core.display import html_table

        return html_table(f"BatchResult of {len(self)} runs", self._summary())

    @property
    def ok(self) -> np.ndarray:
        """Boolean array: which runs reached their horizon."""
        return np.array([s.ok for s in self.status], dtype=bool)

    def metric(self, name: str) -> np.ndarray:
        """One metric for every run, as an array (``nan`` where a run computed nothing)."""
        if name not in METRIC_NAMES:
            raise ValueError(f"metric must be one of {', '.join(METRIC_NAMES)} (got {name!r})")
        return np.array([m[name] for m in self.metrics], dtype=float)

    def to_records(self) -> list[dict[str, Any]]:
        """One plain dict per run: ``run``, its overrides, the metrics and the status."""
        out = []
        for i, (ov, met, st) in enumerate(zip(self.overrides, self.metrics, self.status,
                                              strict=True)):
            rec: dict[str, Any] = {"run": i}
            rec.update({k: _plain(v) for k, v in ov.items()})
            rec.update(met)
            rec.update(status=st.name, status_code=st.code, status_time=st.time,
                       status_message=st.message, steps_done=int(self.steps_done[i]))
            out.append(rec)
        return out

    def to_pandas(self) -> pd.DataFrame:
        """The records as a DataFrame, one row per run, indexed by ``run`` (needs pandas)."""
        try:
            import pandas as pd
        except ImportError as err:  # pragma: no cover
            raise ImportError("BatchResult.to_pandas needs pandas: pip install "
                              "'dynsurf[pandas]'") from err
        cols = ["run", *METRIC_NAMES, "status", "status_code", "status_time",
                "status_message", "steps_done"]
        recs = self.to_records()
        frame = pd.DataFrame.from_records(recs) if recs else pd.DataFrame(columns=cols)
        return frame.set_index("run")


def _plain(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    return v


def _check_workers(workers: int | None) -> int:
    top = int(numba.config.NUMBA_NUM_THREADS)
    if workers is None:
        return numba.get_num_threads()
    if isinstance(workers, bool) or not isinstance(workers, int | np.integer) or not (
            1 <= workers <= top):
        raise ValueError(f"workers must be an integer in 1..{top} (got {workers!r})")
    return int(workers)


def _runs(base: Scenario | None, overrides: Sequence[dict[str, Any]] | None,
          scenarios: Sequence[Scenario] | None
          ) -> tuple[Callable[[int], Scenario], int, list[dict[str, Any]]]:
    """``(make, n, overrides)``: ``make(i)`` builds (and validates) run ``i`` on demand."""
    if scenarios is not None:
        if overrides is not None:
            raise ValueError("give overrides or scenarios, not both")
        scs = list(scenarios)
        bad = [i for i, sc in enumerate(scs) if not isinstance(sc, Scenario)]
        if bad:
            raise ValueError(f"scenarios[{bad[0]}] must be a Scenario "
                             f"(got {type(scs[bad[0]]).__name__})")
        return scs.__getitem__, len(scs), [{} for _ in scs]
    if not isinstance(base, Scenario):
        raise ValueError(f"base must be a Scenario (got {type(base).__name__})")
    if overrides is None:
        return (lambda i: base), 1, [{}]
    ovs = [dict(ov) for ov in overrides]
    return _OverrideBuilder(base, ovs), len(ovs), ovs


def _copy_plain(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _copy_plain(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_copy_plain(v) for v in obj]
    return obj


def _has_table(v: Any) -> bool:
    return isinstance(v, dict) or (isinstance(v, list) and any(_has_table(x) for x in v))


class _OverrideBuilder:
    """Builds ``with_overrides(base, overrides[i])`` for any ``i``, about three times faster.

    The base scenario is dumped once; a run copies only the sections its overrides touch
    (validation does not modify its input), instead of dumping, deep-copying and scanning the
    whole scenario for provenance tables per run; validation is the same
    (:meth:`Scenario.model_validate`, one-line :class:`ScenarioError` naming
    ``overrides[i]``).  An override whose value is a table (which may carry ``{value, tag,
    note}``) goes through :func:`~dynsurf.scenarios.loader.with_overrides` itself.
    """

    def __init__(self, base: Scenario, overrides: Sequence[dict[str, Any]]) -> None:
        self.base = base
        self.overrides = overrides
        self.data = scenario_dict(base)

    def __call__(self, i: int) -> Scenario:
        ov = self.overrides[i]
        src = f"overrides[{i}]"
        if not ov:
            return self.base
        if any(_has_table(v) for v in ov.values()):
            return with_overrides(self.base, ov, src=src)
        d = dict(self.data)  # copy on write: only the sections an override touches
        for path in ov:
            top = re.split(r"[.\[]", path, maxsplit=1)[0]
            if top in d and d[top] is self.data.get(top):
                d[top] = _copy_plain(d[top])
        replaced = {}
        for path, value in ov.items():
            try:
                replaced[path] = get_path(d, path, src)
            except ScenarioError:
                replaced[path] = None
            set_path(d, path, value, src)
        d["provenance"] = {}
        try:
            sc = Scenario.model_validate(d)
        except ValidationError as err:
            raise ScenarioError(format_validation_error(err, src)) from None
        return sc.model_copy(update={"provenance": provenance_after(
            self.base.provenance, replaced, {})})


#: Override paths whose value the packers copy into ``p`` as is and that no validator reads
#: beyond "a finite float" (``dict[str, FiniteFloat]`` entries): the candidates of
#: :class:`_SlotWriter`.  Anything else (gains, v_max, x0, schemes …) takes the general path.
_SLOT_PATH = re.compile(r"^(plant|reference)\.params\.[A-Za-z_][A-Za-z0-9_]*$")


def _finite_number(v: Any) -> bool:
    # exactly the types pydantic and the packers turn into the same float (no bool, float32…)
    return type(v) in (int, float, np.float64) and math.isfinite(v)


class _SlotWriter:
    """Runs whose overrides only change numbers the packer copies: packed without pydantic.

    The base is packed once.  For each distinct set of override paths that all match
    :data:`_SLOT_PATH` and exist in the base, two probe runs go through the general path
    (:class:`_OverrideBuilder` + :func:`~dynsurf.engine.simulate.pack`); if each path changes
    exactly one entry of ``p`` to exactly the probe value and nothing else of the packed loop
    (``ip``, ``x0``, ``m0``, names, kernel settings) changes, the path's slot is recorded and
    every run with that set of paths gets a copy of the base's ``p`` with ``float(value)``
    written into the slots — the array the general path would build, bit for bit.  A value
    that is not a finite real number, a path that fails a probe, a ``plant`` replacing the
    scenario's, or ``record=True`` (whose results carry the run's scenario) take the general
    path, which validates and raises the usual one-line errors.  The slot write costs
    ≈ 2 µs per run against ≈ 110 µs per override for validation and 21 µs for packing.
    """

    def __init__(self, base: Scenario, overrides: Sequence[dict[str, Any]],
                 build: Callable[[int], Scenario]) -> None:
        self.base = base
        self.overrides = overrides
        self.build = build
        self.data = scenario_dict(base)
        self.pk0: Packed | None = None
        self.ks0: KernelSettings | None = None
        #: the base's layout key (:func:`_group_key`) and compiled kernel, which every
        #: slot-written run shares: looked up once, not per run
        self.group_key: tuple[Any, ...] = ()
        self.kernel: Any = None
        self.slots: dict[frozenset[str], dict[str, int] | None] = {}
        self.fast = 0
        #: (gain parameters, gain test, parameter order) of P1's input-gain check, built once
        self.gain: tuple[set[str], Callable[[Sequence[float]], bool] | None, list[str]] | None \
            = None

    def _base_packed(self) -> tuple[Packed, KernelSettings]:
        if self.pk0 is None:
            self.pk0 = pack(self.base)
            self.ks0 = kernel_settings(self.base)
            self.group_key = _group_key(self.pk0, self.ks0, False)
            self.kernel = dispatch.kernel_for(self.pk0.ip)
        assert self.ks0 is not None
        return self.pk0, self.ks0

    def _probe(self, paths: frozenset[str]) -> dict[str, int] | None:
        for path in paths:
            if not _SLOT_PATH.match(path):
                return None
            try:
                if not _finite_number(get_path(self.data, path, "probe")):
                    return None
            except ScenarioError:
                return None  # a new key: structural, validated by the general path
        pk0, ks0 = self._base_packed()
        order = sorted(paths)
        found: dict[str, int] | None = None
        for shift in (0.3125, 1.8125):
            vals = {p: float(get_path(self.data, p, "probe")) * 1.5 + shift + 0.0625 * j
                    for j, p in enumerate(order)}
            try:
                sc = with_overrides(self.base, vals, src="probe")
                pk = pack(sc)
            except ValueError:
                return None
            if not (_same_layout(pk, pk0) and kernel_settings(sc) == ks0):
                return None
            diff = np.flatnonzero(~((pk.p == pk0.p) | (np.isnan(pk.p) & np.isnan(pk0.p))))
            slots: dict[str, int] = {}
            for p_, v in vals.items():
                hit = diff[pk.p[diff] == v]
                if hit.size != 1:
                    return None
                slots[p_] = int(hit[0])
            if len(set(slots.values())) != len(slots) or diff.size != len(slots):
                return None
            if found is not None and found != slots:
                return None
            found = slots
        return found

    def __call__(self, i: int) -> tuple[Packed, KernelSettings] | None:
        """Run ``i`` packed by slot writes, or ``None`` for the general path."""
        ov = self.overrides[i]
        if not ov or not all(_finite_number(v) for v in ov.values()):
            return None
        key = frozenset(ov)
        if key not in self.slots:
            self.slots[key] = self._probe(key)
        slots = self.slots[key]
        if slots is None:
            return None
        if not self._values_allowed(ov):
            return None  # the general path raises the value check's one-line error
        pk0, ks0 = self._base_packed()
        p = pk0.p.copy()
        for path, v in ov.items():
            p[slots[path]] = float(v)
        self.fast += 1
        return pk0.with_p(p), ks0

    def _values_allowed(self, ov: dict[str, Any]) -> bool:
        """The value-dependent check the schema runs on plant parameters (P1's input gain
        ``b > 0`` at ``x0``, :func:`dynsurf.plants.analysis.input_gain_test`), on the run's
        values without re-validating the scenario; only when an overridden parameter enters
        the gain."""
        if self.gain is None:
            plant = self.base.plant
            if self.base.controller.type != "chen2016" or getattr(plant, "type", "") != "expr":
                self.gain = (set(), None, [])
            else:
                from dynsurf.plants.analysis import input_gain_test

                names, ok = input_gain_test(plant)
                self.gain = (set(names), ok, list(plant.params))
        names, ok, order = self.gain
        touched = {path[len("plant.params."):]: float(v) for path, v in ov.items()
                   if path.startswith("plant.params.")}
        if ok is None or not names.intersection(touched):
            return True
        base = self.base.plant.params
        return ok([touched.get(n, base[n]) for n in order])


def _same_layout(a: Packed, b: Packed) -> bool:
    """Everything but ``p`` equal (the probe's check that an override only moved numbers)."""
    return (np.array_equal(a.ip, b.ip) and np.array_equal(a.x0, b.x0)
            and np.array_equal(a.m0, b.m0) and a.p.size == b.p.size
            and a.state_names == b.state_names and a.signal_names == b.signal_names
            and a.metric_signals == b.metric_signals and a.has_memory == b.has_memory
            and a.held_slots == b.held_slots and a.control_names == b.control_names
            and {k: getattr(f, "address", f) for k, f in a.functions.items()}
            == {k: getattr(f, "address", f) for k, f in b.functions.items()}
            and a.extra.keys() == b.extra.keys()
            and all(callable(v) or _eq(v, b.extra[k]) for k, v in a.extra.items()))


def _eq(a: Any, b: Any) -> bool:
    try:
        return bool(np.array_equal(a, b)) if isinstance(a, np.ndarray) else bool(a == b)
    except (TypeError, ValueError):
        return False


def with_overrides_many(base: Scenario, overrides: Sequence[dict[str, Any]]) -> list[Scenario]:
    """``[with_overrides(base, ov) for ov in overrides]``, about three times faster.

    See :class:`_OverrideBuilder`, which :func:`simulate_batch` uses run by run.
    """
    make = _OverrideBuilder(base, [dict(ov) for ov in overrides])
    return [make(i) for i in range(len(overrides))]


def _check_scenario(i: int, sc: Scenario) -> None:
    if sc.simulation.solver != "rk4":
        raise ValueError(f"run {i}: simulation.solver must be 'rk4' in a batch "
                         f"(got {sc.simulation.solver!r})")
    if getattr(sc.plant, "type", "") == "python":
        raise ValueError(f"run {i}: plant.type 'python' runs interpreted, one run at a time "
                         "(ds.simulate(..., plant=PythonPlant(...))); a batch runs compiled "
                         "plants only: write the plant as plant.type = 'expr' (docs/plants.md)")


def _group_key(pk: Packed, ks: KernelSettings, record: bool) -> tuple[Any, ...]:
    key: tuple[Any, ...] = (int(pk.ip[IP_FAMILY]), pk.p.size, pk.ip.size, pk.x0.size,
                            pk.m0.size, int(pk.ip[IP_NSIG]), tuple(pk.metric_idx.tolist()))
    if record:
        key += (ks.n_rec,)
    return key


def _metrics(acc: np.ndarray, packed: Packed, done: int, dt: float) -> dict[str, float]:
    """The dict of :meth:`Result.metrics` from a run's accumulators."""
    dur = float(done * dt)  # the span the accumulators cover, as Result.duration
    if not dur > 0 or "e" not in packed.metric_signals or "v" not in packed.metric_signals:
        return dict.fromkeys(METRIC_NAMES, math.nan)
    return tracking_metrics(acc[packed.metric_signals.index("e")],
                            acc[packed.metric_signals.index("v")], dur)


class BatchError(ScenarioError):
    """An invalid run stopped a batch; ``.partial`` holds the runs computed until then.

    Runs not started have the status ``not run``.
    """

    partial: BatchResult | None = None


def simulate_batch(base: Scenario | None, overrides: Sequence[dict[str, Any]] | None = None,
                   *, scenarios: Sequence[Scenario] | None = None, record: bool = False,
                   workers: int | None = None, plant: Any = None,
                   on_error: str = "raise") -> BatchResult:
    """Simulate many closed loops, the compiled kernel calls spread over threads.

    Parameters
    ----------
    base : Scenario
        The scenario every run starts from.
    overrides : list of dict, optional
        One dict of dotted-path overrides per run (``{"actuator.v_max": 10,
        "controller.k[0]": 12}``), as :meth:`Scenario.with_` takes them; any parameter may
        differ (plant, gains, ``v_max``, initial state, reference, scheme, horizon …).
        Default: the base scenario alone.
    scenarios : list of Scenario, optional
        The runs, given directly (then ``overrides`` must be omitted).
    record : bool
        Keep every run's time series (:attr:`BatchResult.results`).  Without it memory does
        not grow with the number of steps.
    workers : int, optional
        Threads that run kernels (``1 … numba.config.NUMBA_NUM_THREADS``); default
        ``numba.get_num_threads()`` (all cores unless set lower).  The calling thread builds,
        validates and packs the runs meanwhile.
    plant : FunctionPlant, optional
        A :func:`dynsurf.plant`-decorated compiled plant replacing every run's plant (a
        :class:`~dynsurf.PythonPlant` is refused: it runs interpreted, one run at a time).
    on_error : {"raise", "record"}
        An invalid run (bad override, size limit): ``"raise"`` raises :class:`BatchError`
        (one line naming ``overrides[i]``) carrying the runs computed so far in
        ``.partial``; ``"record"`` gives that run the status ``invalid input`` (the message
        in ``status[i].where``) and runs the others.

    Returns
    -------
    BatchResult

    Raises
    ------
    ValueError
        On an invalid override, a non-``rk4`` scenario, a Python plant or bad ``workers``.

    Notes
    -----
    Each run goes through :func:`~dynsurf.engine.simulate.run_packed`, the same call as
    :func:`dynsurf.simulate` makes, so its metrics, status, final state and (recorded)
    signals equal those of the run made alone to the last bit; runs of different families or
    sizes may be mixed freely.  An invalid run raises before or while the batch runs (the
    runs are validated as they are started), naming ``overrides[i]``.
    A run that diverges stops with its status; the others are unaffected.
    Metrics come from the online accumulators (every accepted step, whatever
    ``record_every``), over ``steps_done · dt``, as in :meth:`Result.metrics`.
    """
    t_start = time.perf_counter()
    if on_error not in ("raise", "record"):
        raise ValueError(f"on_error must be 'raise' or 'record' (got {on_error!r})")
    if plant is not None and not hasattr(plant, "compiled"):
        raise ValueError("plant: a PythonPlant runs interpreted, one run at a time "
                         "(ds.simulate(..., plant=...)); for batches use a compiled plant: "
                         "plant.type = 'expr' or a @ds.plant function (docs/plants.md)")
    nthreads = _check_workers(workers)
    make, n, ovs = _runs(base, overrides, scenarios)
    metrics: list[dict[str, float]] = [{} for _ in range(n)]
    status: list[Status] = [Status(code=NOT_RUN) for _ in range(n)]
    final: list[np.ndarray] = [np.zeros(0) for _ in range(n)]
    names: list[list[str]] = [[] for _ in range(n)]
    steps = np.zeros(n, dtype=np.int64)
    results: list[Result] | None = [None] * n if record else None  # type: ignore[list-item]
    walls = np.zeros(n)
    layouts: set[tuple[Any, ...]] = set()

    def finish(i: int, sc: Scenario | None, pk: Packed, ks: KernelSettings, kernel: Any) -> None:
        out = run_packed(pk, ks, record, kernel)
        walls[i] = out.wall
        steps[i] = out.done
        final[i] = out.x_end
        names[i] = list(pk.state_names)
        status[i] = status_of(pk, out.info)
        metrics[i] = _metrics(out.acc, pk, out.done, ks.dt)
        if results is not None:
            assert sc is not None  # record=True never takes the slot-write path
            results[i] = make_result(sc, pk, ks, out.done, out.sig_rec, out.acc, out.info,
                                     True, out.wall, "compiled (batch)")

    fast = _SlotWriter(base, ovs, make) if (
        isinstance(make, _OverrideBuilder) and plant is None and not record) else None

    def prepare(i: int) -> tuple[int, Scenario | None, Packed, KernelSettings, Any] | None:
        if fast is not None:
            got = fast(i)
            if got is not None:  # the base's layout and kernel (record is False here)
                layouts.add(fast.group_key)
                return i, None, *got, fast.kernel
        try:
            sc = make(i)
            if plant is None:
                _check_scenario(i, sc)
            pk = pack(sc, plant)
            ks = kernel_settings(sc)
            check_size(pk, ks, record)
        except ValueError as err:  # ScenarioError included: one line
            msg = str(err) if str(err).startswith(f"overrides[{i}]") else \
                f"overrides[{i}]: {err}"
            if on_error == "raise":
                raise BatchError(msg) from None
            status[i] = Status(code=INVALID_INPUT, where=msg)
            return None
        layouts.add(_group_key(pk, ks, record))
        # resolved here, in one thread: two workers never build the same family's kernel
        return i, sc, pk, ks, dispatch.kernel_for(pk.ip)

    def result() -> BatchResult:
        return BatchResult(metrics=metrics, status=status, final_state=final, steps_done=steps,
                       overrides=ovs, results=results, wall_time_s=time.perf_counter() - t_start,
                       kernel_time_s=float(walls.sum()), groups=len(layouts),
                       workers=nthreads, state_names=names,
                       slot_runs=fast.fast if fast is not None else 0)

    try:
        _pipeline(n, prepare, finish, nthreads)
    except BatchError as err:
        err.partial = result()
        raise
    return result()


_STOP = object()


#: Most runs per chunk of :func:`_pipeline` (see :func:`chunk_size`).
MAX_CHUNK = 32


def chunk_size(n: int, nthreads: int) -> int:
    """Runs per hand-over between the preparing thread and the workers.

    A hand-over wakes a thread (a lock, a condition variable, the GIL passed on): per run it
    cost the preparing thread more than preparing a slot-written run (docs/performance.md,
    B2).  Chunks of up to :data:`MAX_CHUNK` runs make it once per chunk; where the batch is
    large enough, it keeps at least eight chunks per worker, so that the last chunk to finish
    leaves the other workers idle for at most an eighth of their share.
    """
    return max(1, min(MAX_CHUNK, n // (8 * nthreads)))


def _pipeline(n: int, prepare: Callable[[int], Any], finish: Callable[..., None],
              nthreads: int, chunk: int | None = None) -> None:
    """Prepare items ``0 … n-1`` in this thread and finish them in ``nthreads`` threads.

    Preparing (validation, packing) holds the GIL; finishing is mostly a kernel call that
    releases it, so the two overlap.  Items travel in chunks of ``chunk`` consecutive ones
    (default :func:`chunk_size`); which thread finishes an item changes nothing in it.  The
    first exception, from either side, stops the pipeline and is raised here once every
    thread has ended; the items prepared before an exception in ``prepare`` still finish.
    """
    size = chunk_size(n, nthreads) if chunk is None else chunk
    todo: queue.Queue[Any] = queue.Queue(maxsize=2 * nthreads + 2)
    errors: list[BaseException] = []
    failed = threading.Event()

    def work() -> None:
        while True:
            items = todo.get()
            if items is _STOP:
                return
            for item in items:
                if failed.is_set():
                    break  # drain
                if item is None:
                    continue  # an invalid run recorded by prepare
                try:
                    finish(*item)
                except BaseException as err:  # noqa: BLE001 - re-raised by the caller
                    errors.append(err)
                    failed.set()
                    break

    threads = [threading.Thread(target=work, name=f"dynsurf-batch-{k}", daemon=True)
               for k in range(nthreads)]
    for th in threads:
        th.start()
    buf: list[Any] = []
    try:
        for i in range(n):
            if failed.is_set():
                break
            buf.append(prepare(i))
            if len(buf) == size:
                todo.put(buf)
                buf = []
    except BaseException as err:
        # an invalid run stops the preparing; the runs already prepared still finish (their
        # results reach the caller, e.g. in BatchError.partial), unless it was an interrupt
        errors.insert(0, err)
        if not isinstance(err, Exception):
            failed.set()
    finally:
        if buf:
            todo.put(buf)
        for _ in threads:
            todo.put(_STOP)
        for th in threads:
            th.join()
    if errors:
        raise errors[0]


# ----------------------------------------------------------------------------- Monte Carlo


Draws = dict[str, tuple[str, float, float]] | Callable[[np.random.Generator, int],
                                                        dict[str, Any]]


def draw_overrides(base: Scenario, draws: Draws, n: int, seed: int | None) -> list[dict[str, Any]]:
    """The ``n`` override dicts of a Monte Carlo study (see :func:`monte_carlo`)."""
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise ValueError(f"n must be an integer ≥ 1 (got {n!r})")
    rng = np.random.default_rng(seed)
    if callable(draws):
        return [dict(draws(rng, i)) for i in range(int(n))]
    if not isinstance(draws, dict) or not draws:
        raise ValueError("draws must be a non-empty dict {path: (distribution, a, b)} or a "
                         "callable (rng, i) -> overrides")
    data = scenario_dict(base)
    cols: dict[str, np.ndarray] = {}
    for path in sorted(draws):
        spec = draws[path]
        if not (isinstance(spec, tuple | list) and len(spec) == 3):
            raise ValueError(f"draws[{path!r}] must be (distribution, a, b) (got {spec!r})")
        dist, a, b = spec[0], float(spec[1]), float(spec[2])
        if dist not in DISTRIBUTIONS:
            raise ValueError(f"draws[{path!r}]: distribution must be one of "
                             f"{', '.join(DISTRIBUTIONS)} (got {dist!r})")
        if dist in ("uniform", "rel_uniform") and not a <= b:
            raise ValueError(f"draws[{path!r}]: {dist} needs a <= b (got a={a}, b={b})")
        if dist in ("normal", "rel_normal") and not b >= 0:
            raise ValueError(f"draws[{path!r}]: {dist} needs a standard deviation b >= 0 "
                             f"(got {b})")
        nominal = get_path(data, path, "draws") if dist.startswith("rel_") else 0.0
        if dist.startswith("rel_") and not isinstance(nominal, int | float):
            raise ValueError(f"draws[{path!r}]: {dist} needs a numeric nominal value "
                             f"(got {nominal!r})")
        if dist == "uniform":
            cols[path] = rng.uniform(a, b, n)
        elif dist == "normal":
            cols[path] = rng.normal(a, b, n)
        elif dist == "rel_uniform":
            cols[path] = float(nominal) * (1.0 + rng.uniform(a, b, n))
        else:
            cols[path] = float(nominal) * (1.0 + rng.normal(a, b, n))
    return [{p: float(c[i]) for p, c in cols.items()} for i in range(int(n))]


def monte_carlo(base: Scenario, draws: Draws, n: int, seed: int | None = None, *,
                record: bool = False, workers: int | None = None) -> BatchResult:
    """A Monte Carlo study: ``n`` runs of ``base`` with parameters drawn at random.

    Parameters
    ----------
    base : Scenario
        The nominal scenario.
    draws : dict or callable
        ``{path: (distribution, a, b)}`` with distribution ``"uniform"`` (bounds ``a, b``),
        ``"normal"`` (mean ``a``, standard deviation ``b``), ``"rel_uniform"`` (nominal ×
        ``(1 + U(a, b))``, e.g. ``("rel_uniform", -0.3, 0.3)`` for ±30 %) or ``"rel_normal"``
        (nominal × ``(1 + N(a, b))``); paths are drawn in sorted order from one generator.
        Or a callable ``(rng, i) -> overrides`` for anything else.
    n : int
        Number of runs.
    seed : int, optional
        Seed of :func:`numpy.random.default_rng`; the same seed gives the same runs.
    record, workers
        As in :func:`simulate_batch`.

    Returns
    -------
    BatchResult
        ``overrides`` holds the drawn values of every run.
    """
    return simulate_batch(base, draw_overrides(base, draws, n, seed), record=record,
                          workers=workers)
