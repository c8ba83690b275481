"""Fill the compiled-code cache ahead of the first run: ``dynsurf precompile``.

A family's step loop compiles on its first run and is then loaded from the cache
(:mod:`dynsurf._numba_cache`) by every later process.  On 2 cores the cold compile is about
15 s for P1 and 25 s for P2 (docs/performance.md, "Compile time"), so an installation that
will run many short processes (a cluster image, a CI job, a lab PC) runs this once, at install
time, and starts warm.  Each ``(family, target)`` compiles in its own fresh interpreter (spawn:
nothing compiled in this process is reused) and the targets run in parallel on ``jobs``
processes, so the wait is that of the slowest one, not of their sum.

A target is compiled by running what triggers it in normal use: a 2-step run of the family's
first built-in scenario (``rk4``, ``dopri5``) or a real-time controller's reset
(``realtime``), so the cache holds exactly the specialisations runs look up.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from dynsurf.engine.dispatch import FAMILIES

__all__ = ["TARGETS", "PrecompileResult", "families", "precompile"]

#: What can be compiled ahead: the fixed-step kernel, its kink-locating variant
#: (``simulation.locate_kinks``; families with switching functions only), the adaptive kernel,
#: the real-time driver.
TARGETS = ("rk4", "kinks", "dopri5", "realtime")


def families() -> list[str]:
    """Tags of the closed-loop families (``chen2016``, ``liu2016``)."""
    return [tag for tag, _ in FAMILIES.values()]


@dataclass(frozen=True)
class PrecompileResult:
    """Outcome of one ``(family, target)``.

    Attributes
    ----------
    family, target : str
        What was compiled.
    seconds : float
        Wall time in its process, from after ``import dynsurf`` to the compiled code ready.
    cached : bool
        Whether it was already in the cache (nothing compiled).
    error : str or None
        One line, if it failed.
    """

    family: str
    target: str
    seconds: float
    cached: bool
    error: str | None = None


def _first_scenario(family: str) -> str:
    from dynsurf.scenarios.loader import builtin_names

    names = [n for n in builtin_names() if n.split("/")[0] == family]
    if not names:  # pragma: no cover - every family ships scenarios
        raise ValueError(f"no built-in scenario of family {family!r}")
    return names[0]


def _compile_one(family: str, target: str) -> PrecompileResult:
    """Compile one target in this process (run in a fresh worker by :func:`precompile`)."""
    from dynsurf.engine.realtime import Controller
    from dynsurf.engine.simulate import simulate
    from dynsurf.scenarios.loader import load

    t0 = time.perf_counter()
    try:
        sc = load(_first_scenario(family))
        dt = sc.simulation.dt
        if target == "realtime":
            from dynsurf.engine.realtime import _driver

            Controller(sc).reset()
            cached = _hits(_driver(_code(family))) > 0
        else:  # a 2-step run with the setting that selects the target's loop
            setting = ({"simulation.locate_kinks": True} if target == "kinks"
                       else {"simulation.solver": target})
            simulate(sc.with_(**setting, **{"simulation.t_final": 2 * dt}), record=False,
                     on_failure="ignore")
            cached = _kernel_cached(family, target)
        return PrecompileResult(family, target, time.perf_counter() - t0, cached)
    except Exception as err:  # noqa: BLE001 - one line per target, the others go on
        return PrecompileResult(family, target, time.perf_counter() - t0, False,
                                f"{type(err).__name__}: {' '.join(str(err).split())}")


def _hits(dispatcher: object) -> int:
    stats = getattr(dispatcher, "stats", None)
    return sum(getattr(stats, "cache_hits", {}).values()) if stats is not None else 0


def _kernel_cached(family: str, target: str) -> bool:
    """Whether the family's kernel for ``target`` was loaded from the cache (not compiled)."""
    from dynsurf.engine import dispatch

    code = _code(family)
    if target == "dopri5":
        from dynsurf.engine.dopri import _KERNELS

        return _hits(_KERNELS[code]) > 0
    return _hits(dispatch._kernel(code, target == "kinks")) > 0


def _locates_kinks(family: str) -> bool:
    """Whether the family has switching functions (a kink-locating loop variant)."""
    from dynsurf.engine import dispatch

    return hasattr(dispatch.family(_code(family)), "switching")


def _code(family: str) -> int:
    return next(c for c, (tag, _) in FAMILIES.items() if tag == family)


def precompile(fams: Sequence[str] | None = None, targets: Sequence[str] = ("rk4",),
               jobs: int | None = None,
               report: Callable[[PrecompileResult], None] | None = None,
               ) -> list[PrecompileResult]:
    """Compile the given families' targets into the cache, in parallel fresh processes.

    Parameters
    ----------
    fams : sequence of str, optional
        Family tags (default: every family, :func:`families`).
    targets : sequence of str
        Among :data:`TARGETS` (default ``("rk4",)``: what ``dynsurf run`` and
        ``dynsurf reproduce`` use).  ``"kinks"`` is skipped for a family without switching
        functions (its loop has no kink-locating variant).
    jobs : int, optional
        Processes at once (default: the cores this process may use, at most the number of
        ``(family, target)`` pairs).
    report : callable, optional
        Called with each result as it arrives.

    Returns
    -------
    list of PrecompileResult
        In the order ``targets`` × ``fams``.

    Raises
    ------
    ValueError
        For an unknown family or target (naming the allowed ones) or ``jobs < 1``.

    Examples
    --------
    >>> from dynsurf.engine.precompile import precompile
    >>> [r.cached for r in precompile(["chen2016"])]  # doctest: +SKIP
    [False]
    """
    known = families()
    fams = list(known if fams is None else fams)
    for f in fams:
        if f not in known:
            raise ValueError(f"family: {f!r} is not one of {', '.join(known)}")
    for t in targets:
        if t not in TARGETS:
            raise ValueError(f"target: {t!r} is not one of {', '.join(TARGETS)}")
    pairs = [(f, t) for t in targets for f in fams  # every family's rk4 first
             if t != "kinks" or _locates_kinks(f)]
    if jobs is None:
        jobs = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (
            os.cpu_count() or 1)
    if jobs < 1:
        raise ValueError(f"jobs: must be >= 1, got {jobs}")
    jobs = max(1, min(jobs, len(pairs)))
    out: dict[tuple[str, str], PrecompileResult] = {}
    with cf.ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn"),
                                max_tasks_per_child=1) as pool:
        futs = {pool.submit(_compile_one, f, t): (f, t) for f, t in pairs}
        for fut in cf.as_completed(futs):
            f, t = futs[fut]
            try:
                res = fut.result()
            except Exception as err:  # noqa: BLE001 - a worker that died
                res = PrecompileResult(f, t, 0.0, False, f"worker failed: {err}")
            out[(f, t)] = res
            if report is not None:
                report(res)
    return [out[p] for p in pairs]
