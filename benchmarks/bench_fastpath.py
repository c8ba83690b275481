"""Fast-path benchmarks B1-B4 of dynsurf (issue 4), with scipy and python-control baselines.

Run from the repository root (public tools only: numpy, scipy, numba, python-control)::

    pip install -e . control          # python-control only for the B1 baseline
    python benchmarks/bench_fastpath.py            # everything (about 15-25 minutes)
    python benchmarks/bench_fastpath.py --b1 --b3  # a selection
    python benchmarks/bench_fastpath.py --quick    # fewer repeats, 1 000-run B2

Each line reports the median (and minimum) of several repeats, wall clock.  The results are
printed as a table and merged into ``benchmarks/results.json`` (one section per benchmark,
with the machine and its load).  These are measurements, not pass/fail tests.

B1  P1 S1 spring-mass-damper case 1, 5 s, one run, at the dt that gives <= 1e-6 relative
    error in IAE against a converged reference; side by side, same process, same equations:
    scipy ``solve_ivp`` RK45 at the tolerance that gives the same accuracy (right-hand side in
    Python, twice: calling dynsurf's compiled closed-loop function, and written out in plain
    Python) and python-control (``nlsys`` + ``interconnect`` + ``input_output_response``,
    update/output functions calling dynsurf's compiled blocks).
B2  B1 as a 10 000-run Monte Carlo, m, c, k drawn uniformly within ±30 %.
B3  P2 three-subsystem study (``liu2016/mimo3``), 15 s, one run.
B4  ``dynsurf reproduce`` in a fresh process, cold (empty numba cache: compile included) and
    warm (cache filled), plus the cold compile alone.

Baselines and "one implementation of every equation": the scipy line with the compiled
right-hand side and the python-control line evaluate dynsurf's own compiled functions
(:func:`dynsurf.loops.chen2016.rhs`, :func:`dynsurf.blocks.controller_chen2016.isdsc_law`
…), so the equations are literally the same.  The plain-Python line (:func:`smd_s1_rhs`) writes
the P1 S1 loop out again, as a user of scipy would: it is a measurement fixture that lives
here only, and its IAE is checked against dynsurf's.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

import dynsurf as ds
from dynsurf import metrics as M
from dynsurf.blocks.actuators import saturation
from dynsurf.blocks.controller_chen2016 import isdsc_law
from dynsurf.blocks.references import reference_eval
from dynsurf.core.fnptr import DERIV
from dynsurf.core.helpers import borrowed
from dynsurf.core.layout import IP_NW, IP_PLANT_FN
from dynsurf.engine.simulate import pack
from dynsurf.loops import chen2016 as chen

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results.json"

#: B1's step is chosen by :func:`loosest_ok` from this scan (every step divides 5 s; the
#: error is not monotone in dt).  B1_DT is only the fallback and the B2 default.
B1_DT = 1e-3
B1_DT_SCAN = (5e-3, 4e-3, 2.5e-3, 2e-3, 1.25e-3, 1e-3, 5e-4, 2.5e-4)
REF_DT = 1e-5
RTOL_SCAN = (1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10)
ATOL_FACTOR = 1e-2  # atol = rtol * ATOL_FACTOR (states are of order 0.01 ... 10)
TARGET_REL = 1e-6


# ----------------------------------------------------------------------------- helpers
#: B1's dynsurf lines take this many times the repeats of the slow lines' (a call is ~1 ms)
FAST_REPEATS = 10
#: calls of ds.simulate per timed repeat of B1's per-call overhead
PER_CALL_GROUP = 20


def timed(fn: Callable[[], Any], repeats: int, warmup: int = 1) -> dict[str, Any]:
    """Thread-CPU median and wall minimum (and median) of ``fn()`` over ``repeats`` calls.

    On a shared machine the thread-CPU time of the calling thread is what to compare (it
    does not count the time other jobs hold the core); the wall minimum is the best case.
    """
    for _ in range(warmup):
        fn()
    ts, cs = [], []
    for _ in range(repeats):
        c0 = time.thread_time()
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
        cs.append(time.thread_time() - c0)
    return {"cpu_median_s": statistics.median(cs), "min_s": min(ts),
            "median_s": statistics.median(ts), "repeats": repeats, "all_s": ts,
            "all_cpu_s": cs}


def loosest_ok(settings: Sequence[float], errors: Sequence[float], target: float,
               finer_is_smaller: bool = True) -> float | None:
    """The loosest setting from which every finer one meets ``target`` (the same rule for all).

    ``settings`` are steps or tolerances (any order); a smaller value is finer.  Returns the
    largest setting ``s`` such that the error of ``s`` and of every scanned setting finer
    than ``s`` is ``<= target`` (``None`` if even the finest misses).  Picking the first
    setting that happens to meet the target would reward a lucky cancellation (the error is
    not monotone in dt, see docs/performance.md).
    """
    pairs = sorted(zip(settings, errors, strict=True), reverse=not finer_is_smaller)
    best = None
    for s, err in pairs:  # finest first
        if not err <= target:
            break
        best = s
    return best


def machine() -> dict[str, Any]:
    """CPU model, cores, load and library versions."""
    import numba
    import scipy

    model = platform.processor()
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=False).stdout
        for line in out.splitlines():
            if line.startswith("Model name:"):
                model = line.split(":", 1)[1].strip()
    except OSError:
        pass
    info: dict[str, Any] = {"cpu": model, "cores": os.cpu_count(),
                            "python": platform.python_version(), "numpy": np.__version__,
                            "scipy": scipy.__version__, "numba": numba.__version__,
                            "numba_threads": numba.config.NUMBA_NUM_THREADS,
                            "dynsurf": ds.__version__}
    try:
        import control

        info["control"] = control.__version__
    except ImportError:
        info["control"] = None
    try:
        info["loadavg_1_5_15"] = list(os.getloadavg())
    except OSError:
        pass
    return info


def b1_scenario(dt: float = B1_DT, locate: bool = False) -> ds.Scenario:
    """P1 spring-mass-damper case 1, S1, 5 s, at step ``dt`` (kinks located or not)."""
    return ds.scenario("chen2016/smd-case1").with_(**{"simulation.dt": dt,
                                                     "simulation.t_final": 5.0,
                                                     "simulation.locate_kinks": locate})


def dopri_overrides(rtol: float) -> dict[str, Any]:
    """The overrides of a run with dynsurf's compiled Dormand–Prince pair at ``rtol``
    (atol = rtol · ATOL_FACTOR), for B1 and B3 alike."""
    return {"simulation.solver": "dopri5", "simulation.rtol": rtol,
            "simulation.atol": rtol * ATOL_FACTOR}


def b1_dopri_scenario(rtol: float) -> ds.Scenario:
    """B1's run with dynsurf's compiled Dormand–Prince pair at ``rtol``."""
    return b1_scenario().with_(**dopri_overrides(rtol))


def rel(a: float, b: float) -> float:
    return abs(a / b - 1.0)


# ----------------------------------------------------------------------------- baselines
class Loop:
    """The packed P1 S1 loop of a scenario, for the baselines (initial state completed)."""

    def __init__(self, sc: ds.Scenario) -> None:
        pk = pack(sc)
        self.pk = pk
        self.p, self.ip = pk.p, pk.ip
        self.m = pk.m0.copy()
        self.w = np.zeros(int(pk.ip[IP_NW]))
        self.info = np.zeros(4)
        self.x0 = pk.x0.copy()
        chen.init(0.0, self.x0, self.m, self.p, self.ip, self.w, self.info)  # β2(0)
        self.dx = np.zeros_like(self.x0)
        self.nfev = 0
        ip, p = pk.ip, pk.p
        self.ref_kind = int(ip[chen.I_REF_KIND])
        self.rp = p[ip[chen.I_REF_OFF]: ip[chen.I_REF_OFF] + ip[chen.I_REF_LEN]].copy()
        self.pp = p[ip[chen.I_PLANT_OFF]: ip[chen.I_PLANT_OFF] + ip[chen.I_PLANT_LEN]].copy()
        self.cp = p[ip[chen.I_CP_OFF]: ip[chen.I_CP_OFF] + ip[chen.I_CP_LEN]].copy()
        self.codes = ip[chen.I_CODES: chen.I_CODES + ip[chen.I_Q]].copy()
        self.plant_fn = pk.functions[IP_PLANT_FN]  # the compiled plant (by address)
        self.v_max = float(sc.actuator.v_max)  # P1's hard saturation (eq. 2)
        self.use_nn = bool(ip[chen.I_USE_NN])
        self.robust = bool(ip[chen.I_ROBUST])
        self.sc = sc

    def rhs_compiled(self, t: float, x: np.ndarray) -> np.ndarray:
        """Closed-loop derivative by dynsurf's compiled family function (called from Python)."""
        self.nfev += 1
        chen.rhs(t, np.ascontiguousarray(x), self.m, self.p, self.ip, self.dx, self.w, False,
                 self.info)
        return self.dx.copy()

    def error(self, t: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Tracking error ``y − y_d`` on a time grid."""
        buf = np.zeros(3)
        yd = np.empty(t.size)
        for i, ti in enumerate(t):
            reference_eval(self.ref_kind, float(ti), self.rp, buf)
            yd[i] = buf[0]
        return y - yd


def smd_s1_rhs(sc: ds.Scenario) -> Callable[[float, np.ndarray], list[float]]:
    """Plain-Python closed loop of P1 S1 on the spring-mass-damper (measurement fixture).

    The equations of :mod:`dynsurf.blocks` written out once more for scipy, as a user would:
    plant (P1 eq. 65), hard saturation (eq. 2), S1 with n = 2 and NN inputs ``z1, z2``
    (eqs. 21-26, 45-46), sigmoid basis (eq. 20).
    """
    pl, c, ref = sc.plant, sc.controller, sc.reference
    assert pl.type == "expr" and c.scheme == "S1" and len(ref.terms) == 1
    assert sc.nn_inputs() == ["z1", "z2"] and sc.actuator.type == "saturation"
    assert pl.f == ["x2", "(-k*x1 - c*x2 + v)/m + E_amp*sin(E_omega*t)"]  # written out below
    prm = pl.params
    m, cd, k, ea, ew = prm["m"], prm["c"], prm["k"], prm["E_amp"], prm["E_omega"]
    lam, delta, sig, gam, varpi = c.lambda_, c.delta, c.sigma, c.Gamma, c.varpi
    r1, r2, r3, r4 = c.r
    k1, k2 = c.k
    tau = c.tau[0]
    vmax = sc.actuator.v_max
    term = ref.terms[0]
    amp, om, ph, off = term.amplitude, term.w, term.phi, ref.offset
    sin, cos, tanh, exp = math.sin, math.cos, math.tanh, math.exp

    def rhs(t: float, x: np.ndarray) -> list[float]:
        x1, x2, ie, b2, w1, w2, eps = x
        arg = om * t + ph
        yd = off + amp * sin(arg)
        yd1 = amp * om * cos(arg)
        e = x1 - yd
        s1 = e + lam * ie
        zbar = -k1 * s1 + yd1 - lam * e
        bdot = (zbar - b2) / tau
        s2 = x2 - b2
        tnh = tanh(s2 / delta)
        phi1 = r1 / (r2 + exp(-x1 / r3)) + r4
        phi2 = r1 / (r2 + exp(-x2 / r3)) + r4
        u = -k2 * s2 - s1 - (w1 * phi1 + w2 * phi2) - eps * tnh
        v = vmax if u >= vmax else (-vmax if u <= -vmax else u)
        return [x2, (-k * x1 - cd * x2 + v) / m + ea * sin(ew * t), e, bdot,
                gam * (phi1 * s2 - sig * w1), gam * (phi2 * s2 - sig * w2),
                varpi * s2 * tnh]

    return rhs


def scipy_run(loop: Loop, fun: Callable[..., Any], rtol: float, t_eval: np.ndarray
              ) -> tuple[float, int]:
    """IAE (trapezoid over ``t_eval``) and RHS evaluations of one RK45 solve."""
    from scipy.integrate import solve_ivp

    sol = solve_ivp(fun, (0.0, float(t_eval[-1])), loop.x0, method="RK45", t_eval=t_eval,
                    rtol=rtol, atol=rtol * ATOL_FACTOR)
    if not sol.success:
        raise RuntimeError(f"solve_ivp failed: {sol.message}")
    return M.iae(sol.t, loop.error(sol.t, sol.y[0])), int(sol.nfev)


def control_system(loop: Loop) -> Any:
    """The P1 loop as python-control ``nlsys`` blocks (dynsurf's compiled blocks inside)."""
    import control as ct

    n = 2
    nxc = loop.x0.size - n
    z = np.zeros(n)
    yref = np.zeros(3)
    dxc = np.zeros(nxc)
    aux = np.zeros(3 * n + 1)
    phi = np.zeros(loop.codes.size)
    calls = {"n": 0}

    def law(t: float, xc: np.ndarray, u: np.ndarray) -> float:
        calls["n"] += 1
        z[:] = u
        reference_eval(loop.ref_kind, t, loop.rp, yref)
        return isdsc_law(n, z, yref, np.ascontiguousarray(xc), loop.cp, loop.codes, loop.use_nn,
                         loop.robust, False, dxc, aux, phi)

    def ctrl_update(t: float, xc: np.ndarray, u: np.ndarray, params: Any) -> np.ndarray:
        law(t, xc, u)
        return dxc.copy()

    def ctrl_output(t: float, xc: np.ndarray, u: np.ndarray, params: Any) -> np.ndarray:
        return np.array([saturation(law(t, xc, u), loop.v_max)])

    def plant_update(t: float, x: np.ndarray, u: np.ndarray, params: Any) -> np.ndarray:
        return loop.plant_fn.evaluate(DERIV, t, x, u, loop.pp, 2)

    plant = ct.nlsys(plant_update, lambda t, x, u, params: x, inputs=["v"],
                     outputs=["x1", "x2"], states=["x1", "x2"], name="plant")
    ctrl = ct.nlsys(ctrl_update, ctrl_output, inputs=["x1", "x2"], outputs=["v"],
                    states=[f"c{i}" for i in range(nxc)], name="ctrl")
    sys_ = ct.interconnect([plant, ctrl], connections=[["plant.v", "ctrl.v"],
                                                       ["ctrl.x1", "plant.x1"],
                                                       ["ctrl.x2", "plant.x2"]],
                           inplist=[], outlist=["plant.x1", "ctrl.v"], name="p1_s1")
    return sys_, calls


def control_run(loop: Loop, sys_: Any, rtol: float, t_eval: np.ndarray) -> float:
    import control as ct

    resp = ct.input_output_response(sys_, timepts=t_eval, inputs=0.0, initial_state=loop.x0,
                                    solve_ivp_method="RK45",
                                    solve_ivp_kwargs={"rtol": rtol, "atol": rtol * ATOL_FACTOR})
    y = np.asarray(resp.outputs)[0]
    return M.iae(np.asarray(resp.time), loop.error(np.asarray(resp.time), y))


# ----------------------------------------------------------------------------- B1
def _dt_scan(ref: float, locate: bool) -> tuple[dict[str, Any], float | None]:
    scan = {}
    for dt in B1_DT_SCAN:
        m = ds.simulate(b1_scenario(dt, locate), on_failure="ignore").metrics()
        scan[f"{dt:g}"] = {"IAE": m["IAE"], "rel_err": rel(m["IAE"], ref)}
    return scan, loosest_ok(B1_DT_SCAN, [scan[f"{d:g}"]["rel_err"] for d in B1_DT_SCAN],
                            TARGET_REL)


def b1_accuracy() -> dict[str, Any]:
    """The converged reference and, for RK4 with and without kink location, the dt scan and the
    step chosen by the rule; the headline setting is the one with fewer steps."""
    ref = ds.simulate(b1_scenario(REF_DT)).metrics()["IAE"]
    ref2 = ds.simulate(b1_scenario(REF_DT / 2)).metrics()["IAE"]
    scan, dt_plain = _dt_scan(ref, False)
    scan_k, dt_k = _dt_scan(ref, True)
    adaptive = ds.simulate(b1_scenario(REF_DT).with_(**{
        "simulation.solver": "adaptive", "simulation.method": "DOP853",
        "simulation.rtol": 1e-12, "simulation.atol": 1e-14}), on_failure="ignore")
    dt_plain = dt_plain if dt_plain is not None else min(B1_DT_SCAN)
    dt_k = dt_k if dt_k is not None else min(B1_DT_SCAN)
    locate = dt_k > dt_plain
    dt = dt_k if locate else dt_plain
    chosen = scan_k if locate else scan
    return {"reference": {"method": f"dynsurf RK4 dt={REF_DT:g}", "IAE": ref,
                          "rel_change_at_half_dt": rel(ref2, ref),
                          "DOP853_rtol1e-12_IAE": adaptive.metrics()["IAE"],
                          "DOP853_rel_diff": rel(adaptive.metrics()["IAE"], ref)},
            "dt_scan": scan, "dt_scan_kinks_located": scan_k,
            "dt_plain": dt_plain, "dt_kinks_located": dt_k,
            "dt": dt, "locate_kinks": locate, "rel_err": chosen[f"{dt:g}"]["rel_err"],
            "rule": f"loosest dt from which every finer scanned dt has rel err <= {TARGET_REL:g}; "
                    "the headline is the setting (kinks located or not) with the larger dt"}


def b1(repeats: int, slow_repeats: int, with_control: bool) -> dict[str, Any]:
    acc = b1_accuracy()
    ref = acc["reference"]["IAE"]
    dt = acc["dt"]
    sc = b1_scenario(dt, acc["locate_kinks"])
    out: dict[str, Any] = {"accuracy": acc, "lines": {}}
    # dynsurf: the headline setting, then the other one at its own dt (same rule)
    other = b1_scenario(acc["dt_plain"], False) if acc["locate_kinks"] else None
    for label, s_ in (("dynsurf", sc), ("dynsurf, kinks not located", other)):
        if s_ is None:
            continue
        kern: list[float] = []

        def one(s_: ds.Scenario = s_, kern: list[float] = kern) -> None:
            kern.append(ds.simulate(s_, record=False).settings["wall_time_s"])

        # a line lasts ~ 1 ms per call: many calls, so that a pause of the shared machine
        # (other jobs) cannot move its median
        line = timed(one, FAST_REPEATS * repeats, warmup=3)
        kern_med = statistics.median(kern[-FAST_REPEATS * repeats:])
        iae = ds.simulate(s_).metrics()["IAE"]
        loc = s_.simulation.locate_kinks
        out["lines"][label] = {
            **line, "kernel_median_s": kern_med, "IAE": iae, "rel_err": rel(iae, ref),
            "steps": s_.simulation.n_steps,
            "ns_per_step_kernel": kern_med / s_.simulation.n_steps * 1e9,
            "what": f"ds.simulate(record=False), RK4 dt={s_.simulation.dt:g}"
                    + (", kinks located" if loc else "")}
    iae = out["lines"]["dynsurf"]["IAE"]  # the headline setting's (the loop ends on the other)
    out["lines"]["dynsurf (record=True)"] = {
        **timed(lambda: ds.simulate(sc), repeats, warmup=1), "IAE": iae,
        "rel_err": rel(iae, ref), "what": "ds.simulate(record=True): all signals kept"}
    # what one call of ds.simulate costs besides its steps (pack, kernel call, result): the
    # same scenario cut to two steps, timed in groups of PER_CALL_GROUP calls
    tiny = sc.with_(**{"simulation.t_final": 2 * dt})
    per = timed(lambda: [ds.simulate(tiny, record=False) for _ in range(PER_CALL_GROUP)],
                repeats, warmup=2)
    out["per_call"] = {**per, "calls_per_repeat": PER_CALL_GROUP,
                       "cpu_median_us": per["cpu_median_s"] / PER_CALL_GROUP * 1e6,
                       "what": "ds.simulate(record=False) of B1's scenario cut to two steps"}
    # dynsurf's compiled adaptive pair (solver = "dopri5"), its rtol by the same rule
    dp_scan: dict[str, Any] = {}
    for rtol in RTOL_SCAN:
        r_ = ds.simulate(b1_dopri_scenario(rtol), record=False)
        iae_dp = r_.metrics()["IAE"]
        dp_scan[f"{rtol:g}"] = {"IAE": iae_dp, "rel_err": rel(iae_dp, ref),
                                "nfev": r_.settings["nfev"],
                                "steps_accepted": r_.settings["steps_accepted"],
                                "steps_rejected": r_.settings["steps_rejected"]}
    dp_rtol = loosest_ok(RTOL_SCAN, [dp_scan[f"{r:g}"]["rel_err"] for r in RTOL_SCAN],
                         TARGET_REL) or min(RTOL_SCAN)
    sc_dp = b1_dopri_scenario(dp_rtol)
    out["lines"]["dynsurf dopri5"] = {
        **timed(lambda: ds.simulate(sc_dp, record=False), repeats, warmup=2),
        **dp_scan[f"{dp_rtol:g}"], "rtol": dp_rtol, "atol": dp_rtol * ATOL_FACTOR,
        "tolerance_scan": dp_scan,
        "what": f"ds.simulate(record=False), solver dopri5 rtol={dp_rtol:g} (same rule)"}
    # scipy: output every 1e-3 s (the accuracy is that of the quadrature on that grid too)
    t_eval = np.arange(int(round(5.0 / 1e-3)) + 1) * 1e-3
    loop = Loop(b1_scenario(1e-3))
    tol_scan = {}
    for rtol in RTOL_SCAN:
        iae_s, nfev = scipy_run(loop, loop.rhs_compiled, rtol, t_eval)
        tol_scan[f"{rtol:g}"] = {"IAE": iae_s, "rel_err": rel(iae_s, ref), "nfev": nfev}
    chosen = loosest_ok(RTOL_SCAN, [tol_scan[f"{r:g}"]["rel_err"] for r in RTOL_SCAN],
                        TARGET_REL)
    if chosen is None:
        chosen = RTOL_SCAN[-1]
    out["scipy_tolerance"] = {"scan": tol_scan, "rtol": chosen, "atol": chosen * ATOL_FACTOR,
                              "rule": "loosest rtol from which every tighter scanned rtol "
                                      f"has rel err <= {TARGET_REL:g}",
                              "t_eval": "every 0.001 s (IAE by the same trapezoid rule)"}
    iae_c, nfev_c = scipy_run(loop, loop.rhs_compiled, chosen, t_eval)
    out["lines"]["scipy RK45, RHS = dynsurf compiled rhs"] = {
        **timed(lambda: scipy_run(loop, loop.rhs_compiled, chosen, t_eval), slow_repeats),
        "IAE": iae_c, "rel_err": rel(iae_c, ref), "nfev": nfev_c,
        "what": f"solve_ivp RK45 rtol={chosen:g}; Python RHS calls the compiled closed loop"}
    py = smd_s1_rhs(sc)
    iae_p, nfev_p = scipy_run(loop, py, chosen, t_eval)
    out["lines"]["scipy RK45, RHS = plain Python"] = {
        **timed(lambda: scipy_run(loop, py, chosen, t_eval), slow_repeats),
        "IAE": iae_p, "rel_err": rel(iae_p, ref), "nfev": nfev_p,
        "what": f"solve_ivp RK45 rtol={chosen:g}; the P1 S1 loop written out in Python"}
    if with_control:
        try:
            sys_, calls = control_system(loop)
        except ImportError:
            out["lines"]["python-control"] = {"skipped": "pip install control"}
        else:
            # python-control's own tolerance, by the same rule over the same scan (tighter
            # ones are slow: stop the scan two settings after the first one that meets it)
            ctol_scan: dict[str, Any] = {}
            met = 0
            for rtol in RTOL_SCAN:
                iae_k = control_run(loop, sys_, rtol, t_eval)
                ctol_scan[f"{rtol:g}"] = {"IAE": iae_k, "rel_err": rel(iae_k, ref)}
                met = met + 1 if rel(iae_k, ref) <= TARGET_REL else 0
                if met == 3:
                    break
            done = [float(k) for k in ctol_scan]
            ctol = loosest_ok(done, [ctol_scan[f"{r:g}"]["rel_err"] for r in done],
                              TARGET_REL) or done[-1]
            iae_k = ctol_scan[f"{ctol:g}"]["IAE"]
            calls["n"] = 0
            line = timed(lambda: control_run(loop, sys_, ctol, t_eval), slow_repeats,
                         warmup=0)
            out["lines"]["python-control"] = {
                **line, "IAE": iae_k, "rel_err": rel(iae_k, ref), "rtol": ctol,
                "tolerance_scan": ctol_scan,
                "law_calls_per_run": calls["n"] // max(1, slow_repeats),
                "what": f"nlsys + interconnect + input_output_response, RK45 rtol={ctol:g}"}
    base = out["lines"]["dynsurf"]
    for v in out["lines"].values():
        if "cpu_median_s" in v:
            v["x_slower_than_dynsurf_cpu"] = v["cpu_median_s"] / base["cpu_median_s"]
            v["x_slower_than_dynsurf_wall_min"] = v["min_s"] / base["min_s"]
            v["x_slower_than_dynsurf"] = v["median_s"] / base["median_s"]  # wall, as before
    return out


# ----------------------------------------------------------------------------- B2
def _b1_setting(res: dict[str, Any], stored: Path) -> tuple[float, bool]:
    """B1's chosen ``(dt, locate_kinks)``: from this run's B1, else from the stored results."""
    acc = res.get("B1", {}).get("accuracy")
    if acc is None and stored.exists():
        acc = json.loads(stored.read_text()).get("B1", {}).get("accuracy")
    if not acc:
        return B1_DT, False
    return float(acc["dt"]), bool(acc.get("locate_kinks", False))


B2_DRAWS = {p: ("rel_uniform", -0.3, 0.3)
            for p in ("plant.params.m", "plant.params.c", "plant.params.k")}


def _b2_once(base: ds.Scenario, n: int, seed: int, workers: int,
             general: bool = False, single: bool = False) -> dict[str, Any]:
    """One B2 batch: wall, process CPU, the calling thread's CPU, load before and after.

    ``general``: every run validated and packed (the path before slot writes); ``single``:
    one run per hand-over to the workers (the pipeline before chunks).
    """
    from dynsurf.engine import batch

    ovs = batch.draw_overrides(base, B2_DRAWS, n, seed)  # drawing is not the batch's work
    saved, saved_chunk = batch._SLOT_PATH, batch.chunk_size
    if general:
        batch._SLOT_PATH = batch.re.compile(r"(?!)")
    if single:
        batch.chunk_size = lambda n, nthreads: 1
    load0 = os.getloadavg()[0]
    try:
        t0, c0, m0 = time.perf_counter(), time.process_time(), time.thread_time()
        br = ds.simulate_batch(base, ovs, workers=workers)
        wall = time.perf_counter() - t0
        cpu, main_cpu = time.process_time() - c0, time.thread_time() - m0
    finally:
        batch._SLOT_PATH, batch.chunk_size = saved, saved_chunk
    codes = [st.name for st in br.status]
    return {"wall_s": wall, "cpu_s": cpu, "main_thread_cpu_s": main_cpu,
            "cpu_per_run_ms": cpu / n * 1e3, "kernel_sum_s": br.kernel_time_s,
            "slot_runs": br.slot_runs, "load1_before_after": [load0, os.getloadavg()[0]],
            "status_counts": {c: codes.count(c) for c in sorted(set(codes))},
            "IAE_range": [float(np.nanmin(br.metric("IAE"))),
                          float(np.nanmax(br.metric("IAE")))]}


def b2(n: int, repeats: int, workers: int | None, dt: float = B1_DT,
       locate: bool = False) -> dict[str, Any]:
    """B2 with 2 workers and with 1, taken alternately, plus the general path once each.

    The 2-thread speedup is the ratio of wall minima of the two settings taken back to back;
    on a machine shared with other jobs it measures the cores this process got, so the load
    and the CPU time per run are stored with it.
    """
    base = b1_scenario(dt, locate)
    nw = workers or 2
    ds.monte_carlo(base, B2_DRAWS, n=8, seed=0, workers=nw)  # compile/load outside timing
    runs: dict[str, list[dict[str, Any]]] = {f"{nw} workers": [], "1 worker": []}
    for r in range(repeats):
        runs[f"{nw} workers"].append(_b2_once(base, n, r, nw))
        runs["1 worker"].append(_b2_once(base, n, r, 1))
    runs[f"{nw} workers, general path"] = [_b2_once(base, n, 0, nw, general=True)]
    # the hand-over before chunks (one run at a time), both settings back to back
    runs[f"{nw} workers, one run per hand-over"] = [_b2_once(base, n, 0, nw, single=True)]
    runs["1 worker, one run per hand-over"] = [_b2_once(base, n, 0, 1, single=True)]
    out: dict[str, Any] = {"runs": n, "dt": dt, "locate_kinks": locate, "workers": nw,
                           "what": "ds.simulate_batch, m, c, k ~ nominal·(1 + U(−0.3, 0.3)), "
                                   "record=False (overrides drawn beforehand)"}
    for name, rs in runs.items():
        walls = [x["wall_s"] for x in rs]
        out[name] = {"wall_min_s": min(walls), "wall_median_s": statistics.median(walls),
                     "cpu_median_s": statistics.median(x["cpu_s"] for x in rs),
                     "cpu_per_run_ms": statistics.median(x["cpu_per_run_ms"] for x in rs),
                     "main_thread_cpu_s": statistics.median(x["main_thread_cpu_s"]
                                                            for x in rs),
                     "all": rs}
    out["speedup_wall_min"] = out["1 worker"]["wall_min_s"] / out[f"{nw} workers"]["wall_min_s"]
    out["speedup_one_run_per_hand_over"] = (out["1 worker, one run per hand-over"]["wall_min_s"]
                                            / out[f"{nw} workers, one run per hand-over"]
                                            ["wall_min_s"])
    main = out[f"{nw} workers"]  # the keys earlier versions of this entry had
    out.update(median_s=main["wall_median_s"], min_s=main["wall_min_s"],
               cpu_median_s=main["cpu_median_s"], per_run_ms=main["wall_median_s"] / n * 1e3,
               status_counts=main["all"][-1]["status_counts"])
    return out


# ----------------------------------------------------------------------------- B3
#: B3's scan, coarsest first (every step divides 15 s), and its reference step.
B3_DT_SCAN = (5e-3, 4e-3, 2.5e-3, 2e-3, 1.25e-3, 1e-3, 5e-4, 2.5e-4, 2e-4)
B3_REF_DT = 5e-5
B3_MARGIN_TOL = 1e-4  # absolute, on each subsystem's minimum envelope margin
B3_RMS_TOL = 1e-3  # relative, on each subsystem's RMS tracking error


def _b3_summary(dt: float, solver: dict[str, Any] | None = None) -> dict[str, float]:
    """Minimum margin and RMS e of each subsystem of the corrected P2 run at ``dt``.

    The minimum margin is the running minimum the loop tracks at every step (its last
    sample); the RMS of ``e_j`` over the whole run is the result's ``RMS_e`` (``sqrt(ISE/T)``
    from the engine's accumulators: the integrands integrated with the states).  RMS
    values taken from recorded samples would measure the sample grid as well: a grid of 1 ms
    cannot be kept for steps above 1 ms, and on a grid of dt itself the sampled RMS at
    dt = 2.5e-3 differed from the converged one by 0.13 % while the integrated one differed
    by 0.002 % (measured 2026-12-22).
    """
    sc = ds.scenario("liu2016/mimo3").with_(**{
        "controller.variant": "corrected", "simulation.dt": dt,
        "simulation.record_every": max(1, int(round(1e-3 / dt))), **(solver or {})})
    res = ds.simulate(sc, on_failure="ignore")
    out: dict[str, float] = {"ok": float(res.ok)}
    for j in (1, 2, 3):
        out[f"min_margin{j}"] = float(res.data[-1, res.names.index(f"min_margin{j}")])
        out[f"RMS_e{j}"] = res.metrics(error=f"e{j}", control=f"v{j}")["RMS_e"]
    return out


def _b3_err(got: dict[str, float], ref: dict[str, float]) -> float:
    """B3's accuracy measure: the largest error over its tolerance (≤ 1 meets the target)."""
    err = max([abs(got[f"min_margin{j}"] - ref[f"min_margin{j}"]) / B3_MARGIN_TOL
               for j in (1, 2, 3)]
              + [rel(got[f"RMS_e{j}"], ref[f"RMS_e{j}"]) / B3_RMS_TOL for j in (1, 2, 3)])
    return err if got["ok"] else math.inf


def b3_accuracy() -> dict[str, Any]:
    """dt of the corrected P2 run by the loosest-ok rule: margins within 1e-4, RMS within 0.1 %.

    The same rule picks the rtol of the run with the compiled adaptive pair (``dopri5``).
    """
    ref = _b3_summary(B3_REF_DT)
    scan: dict[str, Any] = {}
    for dt in B3_DT_SCAN:
        got = _b3_summary(dt)
        scan[f"{dt:g}"] = {**got, "err_over_tol": _b3_err(got, ref)}
    dt = loosest_ok(B3_DT_SCAN, [scan[f"{d:g}"]["err_over_tol"] for d in B3_DT_SCAN], 1.0)
    dp_scan: dict[str, Any] = {}
    for rtol in RTOL_SCAN:
        got = _b3_summary(1e-3, dopri_overrides(rtol))
        dp_scan[f"{rtol:g}"] = {**got, "err_over_tol": _b3_err(got, ref)}
    dp_rtol = loosest_ok(RTOL_SCAN, [dp_scan[f"{r:g}"]["err_over_tol"] for r in RTOL_SCAN],
                         1.0)
    return {"reference": {"dt": B3_REF_DT, **ref}, "dt_scan": scan,
            "dopri5_rtol_scan": dp_scan,
            "dopri5_rtol": dp_rtol if dp_rtol is not None else min(RTOL_SCAN),
            "dt": dt if dt is not None else min(B3_DT_SCAN),
            "rule": f"loosest dt from which every finer scanned dt has every min margin within "
                    f"{B3_MARGIN_TOL:g} and every RMS e within {B3_RMS_TOL:.1%} of dt="
                    f"{B3_REF_DT:g}"}


def b3(repeats: int) -> dict[str, Any]:
    if "liu2016/mimo3" not in ds.builtin_names():
        return {"pending": "no liu2016 scenario yet"}
    acc = b3_accuracy()
    out: dict[str, Any] = {"accuracy": acc}
    # at the dt chosen by the rule; at the scenario's dt (2e-4: what the printed-law runs
    # need, docs/reproduction.md); and the printed law, which stops early
    for label, ov in (("corrected (equal accuracy)",
                       {"controller.variant": "corrected", "simulation.dt": acc["dt"]}),
                      ("corrected (reaches 15 s)", {"controller.variant": "corrected"}),
                      ("corrected, dopri5 (equal accuracy)",
                       {"controller.variant": "corrected",
                        **dopri_overrides(acc["dopri5_rtol"])}),
                      ("printed (stops early)", {})):
        sc = ds.scenario("liu2016/mimo3").with_(**ov)
        res = ds.simulate(sc, record=False, on_failure="ignore")
        kern: list[float] = []

        def one(sc: ds.Scenario = sc, kern: list[float] = kern) -> None:
            kern.append(ds.simulate(sc, record=False, on_failure="ignore")
                        .settings["wall_time_s"])

        line = timed(one, repeats)
        steps = res.settings["steps_done"]
        km = statistics.median(kern[-repeats:])
        out[label] = {**line, "kernel_median_s": km, "steps_done": steps,
                      "status": res.status.message, "t_final": sc.simulation.t_final,
                      "dt": sc.simulation.dt,
                      "ns_per_step_kernel": km / max(steps, 1) * 1e9}
        if sc.simulation.solver == "dopri5":  # steps_done counts the recorded points
            out[label].update(rtol=sc.simulation.rtol, atol=sc.simulation.atol,
                              nfev=res.settings["nfev"],
                              steps_accepted=res.settings["steps_accepted"],
                              steps_rejected=res.settings["steps_rejected"])
            del out[label]["ns_per_step_kernel"]
    return out


# ----------------------------------------------------------------------------- B4
def _run_cli(args: list[str], env: dict[str, str], timeout: float,
             cpu: list[float] | None = None) -> tuple[float, int, str]:
    """Run a command: ``(wall, return code, output tail)``; its CPU time (user + system of it
    and its children, e.g. the study workers) is appended to ``cpu`` if given."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(args, capture_output=True, text=True, env=env, timeout=timeout,
                       check=False)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if cpu is not None:
        cpu.append(r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime)
    return wall, p.returncode, (p.stderr or p.stdout)[-500:]


COMPILE_ONLY = ("import dynsurf as ds; "
                "ds.simulate(ds.scenario('chen2016/smd-case1').with_(**{'simulation.t_final': "
                "0.01, 'simulation.dt': 1e-3}), on_failure='ignore'); "
                "ds.simulate(ds.scenario('liu2016/mimo3').with_(**{'simulation.t_final': "
                "0.01}), on_failure='ignore')")


def b4(cold_repeats: int, warm_repeats: int, study: str) -> dict[str, Any]:
    exe = shutil.which("dynsurf")
    cmd = [exe, "reproduce", study] if exe else [sys.executable, "-m", "dynsurf.cli",
                                                  "reproduce", study]
    out: dict[str, Any] = {"command": " ".join(["dynsurf", "reproduce", study, "--out", "DIR"])}
    cold, warm, comp = [], [], []
    cold_cpu: list[float] = []
    warm_cpu: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(cold_repeats):
            cache = Path(tmp) / f"cache{r}"
            env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
            wall, rc, tail = _run_cli([*cmd, "--out", str(Path(tmp) / f"out{r}")], env, 3600,
                                      cold_cpu)
            if rc != 0:
                return {**out, "error": tail}
            cold.append(wall)
        env = dict(os.environ, NUMBA_CACHE_DIR=str(Path(tmp) / "cache0"))
        for r in range(warm_repeats):
            wall, rc, tail = _run_cli([*cmd, "--out", str(Path(tmp) / f"warm{r}")], env, 3600,
                                      warm_cpu)
            if rc != 0:
                return {**out, "error": tail}
            warm.append(wall)
        for r in range(cold_repeats):
            env = dict(os.environ, NUMBA_CACHE_DIR=str(Path(tmp) / f"compile{r}"))
            wall, rc, tail = _run_cli([sys.executable, "-c", COMPILE_ONLY], env, 3600)
            if rc != 0:
                return {**out, "error": tail}
            comp.append(wall)
        env = dict(os.environ, NUMBA_CACHE_DIR=str(Path(tmp) / "compile0"))
        imp, _, _ = _run_cli([sys.executable, "-c", COMPILE_ONLY], env, 600)
    # wall, and the CPU time of the command with its worker processes (both cores' work)
    out["cold"] = {"median_s": statistics.median(cold), "min_s": min(cold), "all_s": cold,
                   "cpu_median_s": statistics.median(cold_cpu), "all_cpu_s": cold_cpu}
    out["warm"] = {"median_s": statistics.median(warm), "min_s": min(warm), "all_s": warm,
                   "cpu_median_s": statistics.median(warm_cpu), "all_cpu_s": warm_cpu}
    out["compile_only_cold"] = {"median_s": statistics.median(comp), "all_s": comp,
                                "what": "fresh process: import + one tiny P1 and P2 run, "
                                        "empty numba cache"}
    out["compile_only_warm_s"] = imp
    return out


_FIRST = {
    "P1": "ds.simulate(ds.scenario('chen2016/smd-case1').with_(**{'simulation.t_final': 0.01, "
          "'simulation.dt': 1e-3}), on_failure='ignore')",
    "P2": "ds.simulate(ds.scenario('liu2016/mimo3').with_(**{'simulation.t_final': 0.01}), "
          "on_failure='ignore')",
}
_FIRST_CHILD = ("import time, resource, json; t0 = time.perf_counter(); import dynsurf as ds; "
                "t1 = time.perf_counter(); import sys; sys.path.insert(0, {here!r}); "
                "import bench_fastpath as bf; rec = bf.CompileRecorder(); "
                "ta = time.perf_counter(); "
                "r0 = resource.getrusage(resource.RUSAGE_SELF); {run}; "
                "t2 = time.perf_counter(); r1 = resource.getrusage(resource.RUSAGE_SELF); "
                "print(json.dumps({{'import_s': t1 - t0, 'first_result_s': t2 - ta, "
                "'first_result_cpu_s': r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime, "
                "**rec.summary()}}))")


class CompileRecorder:
    """Exclusive wall time of every numba compilation in this process (``numba:compile`` events).

    A compilation that triggers others (a caller's type inference compiles its callees) is
    charged only its own time, so the entries add up to the total.
    """

    def __init__(self) -> None:
        from numba.core import event

        self.by_name: dict[str, float] = {}
        self.count: dict[str, int] = {}
        self._stack: list[list[Any]] = []
        rec = self

        class _L(event.Listener):
            def on_start(self, ev: Any) -> None:
                now = time.perf_counter()
                if rec._stack:
                    rec._stack[-1][1] += now - rec._stack[-1][2]
                rec._stack.append([ev.data["dispatcher"].py_func.__qualname__, 0.0, now])

            def on_end(self, ev: Any) -> None:
                now = time.perf_counter()
                name, acc, start = rec._stack.pop()
                rec.by_name[name] = rec.by_name.get(name, 0.0) + acc + now - start
                rec.count[name] = rec.count.get(name, 0) + 1
                if rec._stack:
                    rec._stack[-1][2] = now

        event.register("numba:compile", _L())

    def summary(self, top: int = 12) -> dict[str, Any]:
        """Total, the kernel's own share, the number of functions and the ``top`` largest."""
        kernel = sum(v for k, v in self.by_name.items() if k.startswith("run_kernel_"))
        order = sorted(self.by_name.items(), key=lambda kv: -kv[1])
        return {"numba_compile_s": sum(self.by_name.values()), "kernel_own_s": kernel,
                "functions_compiled": len(self.by_name),
                "top_functions": [{"name": k, "s": v} for k, v in order[:top]]}


def compile_per_family(repeats: int) -> dict[str, Any]:
    """Cold first result per family: a fresh interpreter and an empty numba cache each time.

    ``first_result_s`` is the wall time from after ``import dynsurf`` to the first result
    (compilation of that family's kernel included), ``first_result_cpu_s`` its CPU time (the
    number to compare on a shared machine); one family per process, so neither pays for the
    other.  Each run also records the exclusive compile time of every compiled function
    (:class:`CompileRecorder`).  Then ``precompile``: ``dynsurf precompile`` into an empty
    cache (both families in parallel processes; wall time, and the CPU time of its workers),
    and the first result per family in a fresh interpreter afterwards.
    """
    out: dict[str, Any] = {"what": "fresh process, XDG_CACHE_HOME and NUMBA_CACHE_DIR empty; "
                                   "a 0.01 s run of the family's first scenario"}
    here = str(Path(__file__).resolve().parent)
    for fam, run in _FIRST.items():
        rows = []
        for _ in range(repeats):
            with tempfile.TemporaryDirectory() as tmp:
                env = dict(os.environ, XDG_CACHE_HOME=tmp, NUMBA_CACHE_DIR=str(Path(tmp) / "nb"))
                rows.append(_first_result(fam, run, here, env))
                if "error" in rows[-1]:
                    return {**out, "error": rows[-1]["error"]}
        out[fam] = {"first_result_min_s": min(r["first_result_s"] for r in rows),
                    "first_result_cpu_median_s": statistics.median(
                        r["first_result_cpu_s"] for r in rows),
                    "kernel_own_median_s": statistics.median(r["kernel_own_s"] for r in rows),
                    "numba_compile_median_s": statistics.median(
                        r["numba_compile_s"] for r in rows),
                    "all": rows}
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, XDG_CACHE_HOME=tmp, NUMBA_CACHE_DIR=str(Path(tmp) / "nb"))
        exe = shutil.which("dynsurf")
        cmd = [exe] if exe else [sys.executable, "-m", "dynsurf.cli"]
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        load0 = os.getloadavg()[0]
        t0 = time.perf_counter()
        p = subprocess.run([*cmd, "precompile"], capture_output=True, text=True, env=env,
                           check=False, timeout=3600)
        wall = time.perf_counter() - t0
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        if p.returncode != 0:
            return {**out, "error": p.stdout[-300:] + p.stderr[-300:]}
        pre: dict[str, Any] = {
            "command": "dynsurf precompile", "wall_s": wall,
            "cpu_s": r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime,
            "lines": p.stdout.strip().splitlines(), "load1_before_after": [load0,
                                                                           os.getloadavg()[0]]}
        for fam, run in _FIRST.items():
            pre[f"{fam}_first_result_after"] = _first_result(fam, run, here, env)
        out["precompile"] = pre
    return out


def _first_result(fam: str, run: str, here: str, env: dict[str, str]) -> dict[str, Any]:
    load0 = os.getloadavg()[0]
    p = subprocess.run([sys.executable, "-c", _FIRST_CHILD.format(run=run, here=here)],
                       capture_output=True, text=True, env=env, check=False, timeout=1800)
    if p.returncode != 0:
        return {"error": p.stderr[-500:]}
    return {**json.loads(p.stdout.strip().splitlines()[-1]),
            "load1_before_after": [load0, os.getloadavg()[0]]}


# ----------------------------------------------------------------------------- profile
def profile_p1() -> dict[str, Any]:
    """Where the time of one P1 step goes (ns), measured inside compiled loops."""
    from numba import njit

    sc = b1_scenario()
    pk = pack(sc)
    x = pk.x0.copy()
    m = pk.m0.copy()
    w = np.zeros(int(pk.ip[IP_NW]))
    info = np.zeros(4)
    dx = np.zeros_like(x)
    sig = np.zeros(len(pk.signal_names))
    chen.init(0.0, x, m, pk.p, pk.ip, w, info)

    @njit
    def rhs_loop(n: int, x: np.ndarray, m: np.ndarray, p: np.ndarray, ip: np.ndarray,
                 dx: np.ndarray, w: np.ndarray, info: np.ndarray) -> float:
        x, m, p, ip = borrowed(x), borrowed(m), borrowed(p), borrowed(ip)  # as the kernel does
        dx, w, info = borrowed(dx), borrowed(w), borrowed(info)
        s = 0.0
        for i in range(n):
            chen.rhs(i * 1e-4, x, m, p, ip, dx, w, False, info)  # new t: no cache
            s += dx[1]
        return s

    @njit
    def signals_loop(n: int, x: np.ndarray, m: np.ndarray, p: np.ndarray, ip: np.ndarray,
                     sig: np.ndarray, w: np.ndarray, info: np.ndarray) -> float:
        x, m, p, ip = borrowed(x), borrowed(m), borrowed(p), borrowed(ip)
        sig, w, info = borrowed(sig), borrowed(w), borrowed(info)
        s = 0.0
        for i in range(n):
            chen.signals(i * 1e-4, x, m, p, ip, sig, w, False, info)
            s += sig[5]
        return s

    @njit
    def math_loop(n: int) -> float:
        # the transcendental calls of one step: 4 laws (tanh, 2 exp), reference at 2 times
        # (sin, cos), disturbance at 4 stages (sin)
        s = 0.0
        for i in range(n):
            a = 1e-6 * i
            for j in range(4):
                b = a + 0.01 * j
                s += math.tanh(b + 0.1) + math.exp(-b) + math.exp(b - 1.0) + math.sin(b + 2.0)
            for j in range(2):
                b = a + 0.01 * j
                s += math.sin(b + 1.0) + math.cos(b + 1.0)
        return s

    def per_call(f: Callable[..., Any], *args: Any, n: int = 200_000) -> float:
        f(10, *args)
        best = math.inf
        for _ in range(5):
            t0 = time.perf_counter()
            f(n, *args)
            best = min(best, (time.perf_counter() - t0) / n * 1e9)
        return best

    step = []
    for _ in range(20):
        step.append(ds.simulate(sc, record=False).settings["wall_time_s"])
    return {"ns_per_step": min(step) / sc.simulation.n_steps * 1e9,
            "ns_per_rhs_full_evaluation": per_call(rhs_loop, x, m, pk.p, pk.ip, dx, w, info),
            "ns_per_signals": per_call(signals_loop, x, m, pk.p, pk.ip, sig, w, info),
            "ns_transcendentals_per_step": per_call(math_loop),
            "evaluations_per_step": "4 control-law evaluations (RK4 stages 2-4 and the "
                                    "accepted-point signals, reused as the next stage 1)"}


# ----------------------------------------------------------------------------- report
def fmt_s(v: float) -> str:
    if v < 1e-2:
        return f"{v * 1e3:.2f} ms"
    if v < 10:
        return f"{v * 1e3:.0f} ms" if v < 1 else f"{v:.2f} s"
    return f"{v:.1f} s"


def report(res: dict[str, Any]) -> str:
    lines = [f"machine: {res['machine']['cpu']}, {res['machine']['cores']} cores, load "
             f"{res['machine'].get('loadavg_1_5_15')}"]
    if "B1" in res:
        b = res["B1"]
        acc = b["accuracy"]
        lines.append(f"B1  reference IAE {acc['reference']['IAE']:.12g} "
                     f"({acc['reference']['method']}); dt={acc['dt']:g}: rel err "
                     f"{acc['rel_err']:.2e}; scipy rtol={b['scipy_tolerance']['rtol']:g}")
        for name, v in b["lines"].items():
            if "median_s" not in v:
                lines.append(f"    {name:48s} {v}")
                continue
            lines.append(f"    {name:48s} CPU median {fmt_s(v['cpu_median_s']):>9s}  wall "
                         f"min {fmt_s(v['min_s']):>9s}  rel err {v['rel_err']:.1e}  "
                         f"x{v['x_slower_than_dynsurf_cpu']:.0f} (CPU)")
    if "B2" in res:
        v = res["B2"]
        nw = v["workers"]
        for name in (f"{nw} workers", "1 worker", f"{nw} workers, general path",
                     f"{nw} workers, one run per hand-over", "1 worker, one run per hand-over"):
            x = v[name]
            lines.append(f"B2  {v['runs']} runs, {name:26s}: wall min {fmt_s(x['wall_min_s'])} "
                         f"median {fmt_s(x['wall_median_s'])}, CPU {fmt_s(x['cpu_median_s'])} "
                         f"({x['cpu_per_run_ms']:.2f} ms/run; calling thread "
                         f"{fmt_s(x['main_thread_cpu_s'])})")
        lines.append(f"B2  speedup (wall minima) {v['speedup_wall_min']:.2f}x; one run per "
                     f"hand-over {v['speedup_one_run_per_hand_over']:.2f}x")
    if "B3" in res:
        for name, v in res["B3"].items():
            if name in ("loadavg_before_after", "when", "accuracy"):
                continue
            if isinstance(v, dict) and "median_s" in v:
                work = (f"{v['steps_done']} steps, {v['ns_per_step_kernel']:.0f} ns/step"
                        if "ns_per_step_kernel" in v else
                        f"rtol {v['rtol']:g}, {v['nfev']} evaluations")
                lines.append(f"B3  {name:30s} CPU median {fmt_s(v['cpu_median_s'])} (kernel "
                             f"{fmt_s(v['kernel_median_s'])}, {work}) {v['status']}")
            else:
                lines.append(f"B3  {name}: {v}")
    if "B4" in res:
        v = res["B4"]
        if "error" in v:
            lines.append(f"B4  error: {v['error']}")
        else:
            lines.append(f"B4  {v['command']}: cold {fmt_s(v['cold']['median_s'])}, warm "
                         f"{fmt_s(v['warm']['median_s'])}; compile alone (cold) "
                         f"{fmt_s(v['compile_only_cold']['median_s'])}")
    if "compile" in res and "error" not in res["compile"]:
        for fam in _FIRST:
            v = res["compile"][fam]
            lines.append(f"cold first result {fam}: wall min {fmt_s(v['first_result_min_s'])}, "
                         f"CPU median {fmt_s(v['first_result_cpu_median_s'])}")
    if "profile" in res:
        lines.append(f"P1 step profile (ns): {json.dumps(res['profile'])}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--b1", action="store_true", help="single run vs scipy / python-control")
    ap.add_argument("--b2", action="store_true", help="Monte Carlo")
    ap.add_argument("--b3", action="store_true", help="P2 study run")
    ap.add_argument("--b4", action="store_true", help="dynsurf reproduce cold / warm")
    ap.add_argument("--profile", action="store_true", help="per-step cost breakdown of P1")
    ap.add_argument("--compile", action="store_true",
                    help="cold first result per family (empty numba cache)")
    ap.add_argument("--quick", action="store_true", help="fewer repeats, 1 000-run B2")
    ap.add_argument("--no-control", action="store_true", help="skip python-control in B1")
    ap.add_argument("--mc-runs", type=int, default=None, help="B2 runs (default 10 000)")
    ap.add_argument("--workers", type=int, default=None, help="B2 threads (default: all)")
    ap.add_argument("--study", default="all", help="B4 study (default: all)")
    ap.add_argument("--out", type=Path, default=RESULTS, help="JSON file to merge into")
    a = ap.parse_args(argv)
    if not (a.b1 or a.b2 or a.b3 or a.b4 or a.profile or a.compile):
        a.b1 = a.b2 = a.b3 = a.b4 = a.profile = a.compile = True
    q = a.quick
    res: dict[str, Any] = {"machine": machine(), "when": time.strftime("%Y-%m-%d %H:%M:%S")}
    todo: list[tuple[str, Callable[[], dict[str, Any]]]] = []
    if a.b1:
        todo.append(("B1", lambda: b1(repeats=10 if q else 30, slow_repeats=1 if q else 3,
                                      with_control=not a.no_control)))
    if a.b2:
        todo.append(("B2", lambda: b2(a.mc_runs or (1000 if q else 10_000), 1 if q else 3,
                                      a.workers, *_b1_setting(res, RESULTS))))
    if a.b3:
        todo.append(("B3", lambda: b3(3 if q else 15)))
    if a.profile:
        todo.append(("profile", profile_p1))
    if a.compile:
        todo.append(("compile", lambda: compile_per_family(1 if q else 2)))
    if a.b4:
        todo.append(("B4", lambda: b4(1 if q else 2, 2 if q else 3, a.study)))
    for name, fn in todo:
        load0 = list(os.getloadavg())
        res[name] = fn()
        # the machine may be shared: keep the load around each measurement
        res[name]["loadavg_before_after"] = [load0, list(os.getloadavg())]
        res[name]["when"] = time.strftime("%Y-%m-%d %H:%M:%S")
    res["machine"]["loadavg_end"] = list(os.getloadavg())
    print(report(res))
    old = json.loads(a.out.read_text()) if a.out.exists() else {}
    old.update(res)
    a.out.write_text(json.dumps(old, indent=2, default=str) + "\n")
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
