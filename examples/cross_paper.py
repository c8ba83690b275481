# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#   kernelspec:
#     name: python3
#     display_name: Python 3
# ---

# %%
"""Each paper's controller behind the other paper's actuator, against its own case.

Two built-in scenarios swap the actuators of the two papers (docs/plants.md, "Cross-paper
scenarios"):

* ``cross/chen2016-smd-backlash``: P1's S1 on the spring-mass-damper, behind a backlash-like
  hysteresis (P2 eqs. 2-3) followed by P1's 14 N saturation; its counterpart is
  ``chen2016/smd-case1`` (the saturation alone).
* ``cross/liu2016-corrected-saturation``: P2's corrected law on the plant of P2 eq. 60, behind
  a hard saturation (30 / 36 / 36) with ``c_bar = 1``; its counterpart is ``liu2016/mimo3``
  with ``controller.variant = "corrected"`` (P2's own backlash, ``c_bar = c``).

For P2 the script also runs the loop without any limit (to show what the law asks of its
actuator) and a small batch that lowers one channel's limit at a time (where the loop breaks).

Output: ``name = counterpart -> cross (change)`` lines, or ``name = value``; statuses are
printed in words.  Run it from anywhere: ``python examples/cross_paper.py``.
"""

from __future__ import annotations

import numpy as np

import dynsurf as ds
from dynsurf import metrics as M

P1_CROSS = "cross/chen2016-smd-backlash"
P1_PAPER = "chen2016/smd-case1"
P2_CROSS = "cross/liu2016-corrected-saturation"
P2_PAPER = "liu2016/mimo3"
#: One channel's limit at a time (the others unlimited): the lowest level that ran to the
#: end and the next level below it, as measured for docs/plants.md (dt = 2e-4 s).
P2_EDGES = {1: (26.5, 26.0), 2: (34.25, 34.0), 3: (33.5, 33.25)}
#: A limit no signal reaches (used for "unlimited" channels).
NO_LIMIT = 1e9


def _status(st: ds.Status) -> str:
    """A run's status in words, without ``=`` (the tests read ``name = value`` lines).

    Parameters
    ----------
    st : dynsurf.Status
        How the run ended.

    Returns
    -------
    str
        ``"ok"``, or e.g. ``"diverged at t 3.409 s (state 'a1_1')"``.
    """
    return "ok" if st.ok else f"{st.name} at t {st.time:.4g} s ({st.where})"


def _change(name: str, a: float, b: float, digits: int = 4) -> str:
    """One comparison line.

    Parameters
    ----------
    name : str
        Metric name.
    a, b : float
        Value of the counterpart and of the cross scenario.
    digits : int, optional
        Significant digits printed.

    Returns
    -------
    str
        ``"  name = a -> b (+x %)"`` (no percentage when ``a`` is 0).
    """
    pct = f" ({100.0 * (b - a) / abs(a):+.1f} %)" if a != 0.0 else ""
    return f"  {name} = {a:.{digits}g} -> {b:.{digits}g}{pct}"


def _time_at_limit(res: ds.Result, signal: str, limit: float) -> float:
    """Share of the recorded samples at which ``|signal|`` sits on ``limit``.

    Parameters
    ----------
    res : dynsurf.Result
        A recorded run.
    signal : str
        The clipped signal (the plant input).
    limit : float
        The saturation level.

    Returns
    -------
    float
        Percentage of samples with ``|signal| >= limit``.
    """
    return 100.0 * float(np.mean(np.abs(res[signal]) >= limit))


def p1() -> None:
    """Print S1 on the spring-mass-damper: saturation alone against backlash + saturation."""
    paper = ds.scenario(P1_PAPER)
    cross = ds.scenario(P1_CROSS)
    rp, rc = ds.simulate(paper), ds.simulate(cross)
    mp, mc = rp.metrics(), rc.metrics()
    v_max = paper.actuator.v_max
    print(f"P1, S1 on the spring-mass-damper: {P1_PAPER} (saturation {v_max:g} N) -> "
          f"{P1_CROSS} (backlash, then saturation)")
    print(f"  status: {_status(rp.status)} -> {_status(rc.status)}")
    for name in ("IAE", "ISDE", "IAV", "ISDV", "max_abs_e", "RMS_e"):
        print(_change(name, mp[name], mc[name]))
    late_p = float(np.max(np.abs(rp["e"][rp.t >= 2.5])))
    late_c = float(np.max(np.abs(rc["e"][rc.t >= 2.5])))
    print(_change("max_abs_e_after_2.5s", late_p, late_c))
    print(_change("max_abs_u", float(np.max(np.abs(rp["u"]))), float(np.max(np.abs(rc["u"])))))
    print(_change("v_time_at_limit_%", _time_at_limit(rp, "v", v_max),
                  _time_at_limit(rc, "v", v_max), 3))


def _p2_rows(res: ds.Result, j: int) -> dict[str, float]:
    """Per-subsystem numbers of a P2 run.

    Parameters
    ----------
    res : dynsurf.Result
        A recorded ``liu2016`` run.
    j : int
        Subsystem, 1-based.

    Returns
    -------
    dict
        ``min_margin`` and ``min_rel_margin`` (tracked at every step by the loop),
        ``rms_e_10_15s`` (the online windowed RMS of ``e_j``), ``max_abs_v`` and ``max_abs_u``
        (controller output and plant input, from the online accumulators).
    """
    dur = res.duration
    return {
        "min_margin": float(res[f"min_margin{j}"][-1]),
        "min_rel_margin": float(res[f"min_rel_margin{j}"][-1]),
        "rms_e_10_15s": M.from_acc(res.acc[f"e{j}"], dur)["rms_window"],
        "max_abs_v": res.metrics(f"e{j}", f"v{j}")["max_abs_v"],
        "max_abs_u": res.metrics(f"e{j}", f"u{j}")["max_abs_v"],
    }


def p2() -> None:
    """Print P2's corrected law: its own backlash against a hard saturation; where it breaks."""
    paper = ds.scenario(P2_PAPER).with_(**{"controller.variant": "corrected"})
    cross = ds.scenario(P2_CROSS)
    limits = list(cross.actuator.v_max)
    rp = ds.simulate(paper)
    rc = ds.simulate(cross)
    print(f"P2, corrected law on eq. 60: {P2_PAPER} corrected (backlash, c_bar as its c) -> "
          f"{P2_CROSS} (saturation {' / '.join(f'{v:g}' for v in limits)}, c_bar 1)")
    print(f"  status: {_status(rp.status)} -> {_status(rc.status)}")
    for j in (1, 2, 3):
        a, b = _p2_rows(rp, j), _p2_rows(rc, j)
        for name in a:
            print(_change(f"sub{j}.{name}", a[name], b[name]))
        print(f"  sub{j}.u_time_at_limit_% = {_time_at_limit(rc, f'u{j}', limits[j - 1]):.3g}")
        tv = float(rc[f"t_first_violation{j}"][-1])  # -1 while the bounds hold
        where = f"first left at t {tv:.4g} s" if tv >= 0.0 else "never left"
        print(f"  sub{j}: bounds {where}")

    # what the law asks of an actuator without limits (same c_bar = 1)
    free = cross.with_(**{"actuator.v_max": [NO_LIMIT] * 3})
    rf = ds.simulate(free)
    print(f"Without a limit (c_bar 1): {_status(rf.status)}")
    late = rf.t >= 1.0
    for j in (1, 2, 3):
        print(f"  sub{j}.max_abs_u = {rf.metrics(f'e{j}', f'u{j}')['max_abs_v']:.4g}")
        print(f"  sub{j}.max_abs_u_after_1s = {float(np.max(np.abs(rf[f'u{j}'][late]))):.4g}")

    # one channel limited at a time: the last level that holds and the one below it
    ovs, labels = [], []
    for j, levels in P2_EDGES.items():
        for level in levels:
            v = [NO_LIMIT] * 3
            v[j - 1] = level
            ovs.append({"actuator.v_max": v})
            labels.append(f"channel {j} limited to {level:g}, the others free")
    literal = [round(_p2_rows(rp, j)["max_abs_v"], 1) for j in (1, 2, 3)]
    ovs.append({"actuator.v_max": literal})
    labels.append(f"limits at the paper case's max|v| ({' / '.join(map(str, literal))})")
    br = ds.simulate_batch(cross, ovs)
    print("Where it breaks (simulate_batch):")
    for label, st in zip(labels, br.status, strict=True):
        print(f"  {label}: {_status(st)}")


def main() -> int:
    """Run both comparisons.

    Returns
    -------
    int
        0 (the comparisons report; they check nothing).
    """
    p1()
    p2()
    return 0


# %%
if __name__ == "__main__":  # also in a notebook
    main()
