"""Packing a closed loop into plain arrays for the compiled kernel."""

from __future__ import annotations

import copy
import functools
from dataclasses import dataclass, field
from typing import Any

import numpy as np


class ParamBuilder:
    """Append float blocks to one parameter vector and remember their offsets.

    The values are kept as Python floats and converted to one array at the end (packing is
    on the per-run path of :func:`dynsurf.simulate`: one conversion, not one per block).
    """

    def __init__(self) -> None:
        self._values: list[float] = []

    def add(self, values: Any) -> tuple[int, int]:
        """Append ``values`` (a number, a sequence of numbers or an array); return
        ``(offset, length)``."""
        if isinstance(values, list | tuple):
            vals = [float(v) for v in values]
        else:
            vals = np.asarray(values, dtype=float).ravel().tolist()
        off = len(self._values)
        self._values += vals
        return off, len(vals)

    @property
    def size(self) -> int:
        """Number of values appended so far (the offset of the next block)."""
        return len(self._values)

    def array(self) -> np.ndarray:
        """The concatenated float64 vector."""
        return np.array(self._values, dtype=float)


@dataclass
class Packed:
    """A closed loop ready for the kernel, with the names that make its arrays readable.

    Attributes
    ----------
    p, ip : ndarray
        Float parameters and integer layout (engine header + family part).
    x0, m0 : ndarray
        Initial state (filters completed by the family's ``init``) and step memory.
    state_names, signal_names : list of str
        Names of the entries of the state and of the recorded signal vector.
    metric_signals : list of str
        Signals whose metric accumulators the kernel keeps (for example ``e``, ``v``).
    has_memory : bool
        Whether the family keeps step memory that an adaptive solver cannot honour.
    functions : dict
        ``ip`` slot → compiled function (``.address``) the loop calls by address; the
        address is written again before every kernel call (it differs between processes).
    held_slots : list of int
        Step-memory slots of the held control, one per plant input (sampled timing and the
        step-by-step drivers read and write the control there).
    control_names : list of str
        Names of those controls (``u``; ``v1 … vm``).
    """

    p: np.ndarray
    ip: np.ndarray
    x0: np.ndarray
    m0: np.ndarray
    state_names: list[str]
    signal_names: list[str]
    metric_signals: list[str]
    has_memory: bool = False
    functions: dict[int, Any] = field(default_factory=dict)
    held_slots: list[int] = field(default_factory=list)
    control_names: list[str] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)

    @functools.cached_property
    def metric_idx(self) -> np.ndarray:
        """Indices of :attr:`metric_signals` in the signal vector (computed once per layout:
        a :meth:`with_p` copy shares it, so a batch's slot-written runs do not rebuild it)."""
        return np.array([self.signal_names.index(s) for s in self.metric_signals],
                        dtype=np.int64)

    def with_p(self, p: np.ndarray) -> Packed:
        """A copy with the parameter vector ``p`` and every other attribute shared.

        The batch's slot writes (:class:`dynsurf.engine.batch._SlotWriter`) build one per
        run: a plain copy of the attributes, without the dataclass constructor.
        """
        new = copy.copy(self)
        new.p = p
        return new
