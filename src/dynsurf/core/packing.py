"""Packing a closed loop into plain arrays for the compiled kernel."""

from __future__ import annotations

import copy
import functools
from dataclasses import dataclass, field
from typing import Any

import numpy as np


class ParamBuilder:
    """Append float blocks to one parameter vector and remember their offsets."""

    def __init__(self) -> None:
        self._chunks: list[np.ndarray] = []
        self._n = 0

    def add(self, values: Any) -> tuple[int, int]:
        """Append ``values``; return ``(offset, length)``."""
        arr = np.atleast_1d(np.asarray(values, dtype=float)).ravel()
        off = self._n
        self._chunks.append(arr)
        self._n += arr.size
        return off, arr.size

    @property
    def size(self) -> int:
        """Number of values appended so far (the offset of the next block)."""
        return self._n

    def array(self) -> np.ndarray:
        """The concatenated float64 vector."""
        if not self._chunks:
            return np.zeros(0)
        return np.ascontiguousarray(np.concatenate(self._chunks))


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
