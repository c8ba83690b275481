"""Mutation testing of the equations: apply one-line mutants, run the fast tests, report kills.

Usage (from the repository root, with the test extras installed)::

    python scripts/mutation.py                 # every mutant (≈ 1 min each: each recompiles)
    python scripts/mutation.py --only 0 3 7    # some of them
    python scripts/mutation.py --list
    python scripts/mutation.py --check         # do the originals still match the sources?
    python scripts/mutation.py --json out.json # also write the results

Each mutant is a (file, original text, mutated text) triple over ``src/dynsurf/blocks`` and
``src/dynsurf/loops`` (and the kernel's kink location): a sign, a coefficient or a routing in an
equation.  The committed tree
(``git archive HEAD``; ``--worktree``: the working tree) is snapshot once; for each mutant the
snapshot is copied to a temporary folder, the mutant applied *to the copy only* (the repository is
never edited, so it is safe while others use the tree), and the fast equation tests run there
(``-x``, default suite only) with ``PYTHONPATH`` on the copy (checked before each run) and
private numba and XDG caches; a mutant is *killed* when the tests fail.  The fast tests are
first run once on an unmutated copy (``--no-baseline`` skips it).  The goal (issue 15) is
that every mutant is killed by the default suite.  Run it before a release; it is too slow
for CI.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: (file under src/dynsurf, original, mutant, what it breaks)
MUTANTS: list[tuple[str, str, str, str]] = [
    ("blocks/controller_chen2016.py", "s_prev = e + lam * ie  # eq. 22",
     "s_prev = e - lam * ie  # eq. 22", "P1 eq. 22: integral surface sign"),
    ("blocks/controller_chen2016.py", "yref[1] - lam * e  # eq. 24",
     "yref[1] + lam * e  # eq. 24", "P1 eq. 24: −λe in z̄_2"),
    ("blocks/controller_chen2016.py", "bdot = (zbar - xc[bi]) / tau  # eqs. 25, 39",
     "bdot = (xc[bi] - zbar) / tau  # eqs. 25, 39", "P1 eqs. 25, 39: filter sign"),
    ("blocks/controller_chen2016.py", "zbar = -cp[CP_K + i - 1] * s_i - s_prev2 + bdot",
     "zbar = -cp[CP_K + i - 1] * s_i + s_prev2 + bdot", "P1 eqs. 30, 36: −s_{i−1}"),
    ("blocks/controller_chen2016.py", "gam * (phi[k] * s_n - sig * xc[w0 + k])",
     "gam * (phi[k] * s_n + sig * xc[w0 + k])", "P1 eq. 46: weight leakage sign"),
    ("blocks/controller_chen2016.py", "gam * (phi[k] * s_n - sig * xc[w0 + k])",
     "gam * (-phi[k] * s_n - sig * xc[w0 + k])", "P1 eq. 46: weight law sign"),
    ("blocks/controller_chen2016.py", "cp[CP_VARPI] * s_n * tnh  # eq. 46",
     "-cp[CP_VARPI] * s_n * tnh  # eq. 46", "P1 eq. 46: ε̂_N law sign"),
    ("blocks/controller_chen2016.py", "return -cp[CP_K + n - 1] * s_n - s_nm1 - nn - rob",
     "return -cp[CP_K + n - 1] * s_n - nn - rob", "P1 eq. 45: −s_{n−1} term"),
    ("blocks/controller_chen2016.py", "return -cp[CP_K + n - 1] * s_n - s_nm1 - nn - rob",
     "return -cp[CP_K + n - 1] * s_n - s_nm1 + nn - rob", "P1 eq. 45: NN term sign"),
    ("blocks/approximators.py", "    a = -x / r3\n", "    a = x / r3\n",
     "P1 eq. 20: sigmoid sign"),
    ("blocks/actuators.py", "return v_max * math.tanh(u / v_max)",
     "return v_max * math.tanh(u * v_max)", "P1 eq. 13: tanh model scale"),
    ("blocks/actuators.py", "return v_max * ONE_MINUS_TANH1", "return v_max * 0.238",
     "P1 eq. 15: D bound"),
    ("blocks/hysteresis.py", "return (c - B) / xi", "return (c + B) / xi",
     "P2 eq. 3: hysteresis bound"),
    ("blocks/plants_mimo.py", "return f + d + g * drive  # eq. 1",
     "return f - d + g * drive  # eq. 1", "P2 eq. 1: disturbance sign"),
    ("blocks/performance.py", "return yd_dot + rho_dot * e / rho  # P2 eq. 13",
     "return yd_dot - rho_dot * e / rho  # P2 eq. 13", "P2 eq. 13: h sign"),
    ("blocks/performance.py", "return rho * (M_hi - M_lo) / (lower * upper)  # P2 eq. 12",
     "return (M_hi - M_lo) / (lower * upper)  # P2 eq. 12", "P2 eq. 12: r factor ς"),
    ("blocks/performance.py", "out[0] = math.log(lower / upper)",
     "out[0] = math.log(upper / lower)", "P2 eq. 9: transform ratio"),
    ("blocks/controller_liu2016.py", "w[b + A_SIGMA] = w[b + A_S] - x[o_a + i]",
     "w[b + A_SIGMA] = w[b + A_S] + x[o_a + i]", "P2 eqs. 20/30/40: σ = s − a"),
    ("blocks/controller_liu2016.py",
     "dx[d_xh + n - 1] = nn_n + p[o_be + n - 1] * eta_n + w[do + n - 1]",
     "dx[d_xh + n - 1] = nn_n - p[o_be + n - 1] * eta_n + w[do + n - 1]",
     "P2 eq. 42: estimator gain sign"),
    ("blocks/controller_liu2016.py",
     "dx[dco + 3 * n - 1] = mu * (sig_n * gn * c_bar + tau_n * eta_n * gn * c_bar - rho_hat)",
     "dx[dco + 3 * n - 1] = mu * (sig_n * gn * c_bar + tau_n * eta_n * gn * c_bar + rho_hat)",
     "P2 eq. 45: ρ̂ leakage sign"),
    ("loops/liu2016.py", "w[q] = x[code] if code < nxp else w[wu + code - nxp]",
     "w[q] = x[code] if code < nxp else w[wv + code - nxp]",
     "P2 network input: v instead of u (survived the suite before issue 15)"),
    ("blocks/actuator_chain.py", "x + (yk - x) * math.exp(-h / p[po])",
     "x + (yk - x) * math.exp(h / p[po])", "lag: exact step sign"),
    # ---- added in the second round (issue 15: >= 30 mutants)
    ("blocks/controller_chen2016.py", "e = z[0] - yref[0]  # eq. 21",
     "e = yref[0] - z[0]  # eq. 21", "P1 eq. 21: e = z_1 − y_d sign"),
    ("blocks/controller_chen2016.py", "zbar = -cp[CP_K] * s_prev + yref[1] - lam * e",
     "zbar = -cp[CP_K] * s_prev - yref[1] - lam * e", "P1 eq. 24: +ẏ_d in z̄_2"),
    ("blocks/controller_chen2016.py", "s_i = z[i - 1] - xc[bi]  # eqs. 27, 34",
     "s_i = z[i - 1] + xc[bi]  # eqs. 27, 34", "P1 eqs. 27, 34: s_i = z_i − β_i"),
    ("blocks/controller_chen2016.py", "tnh = math.tanh(s_n / delta)",
     "tnh = math.tanh(s_n * delta)", "P1 eqs. 45-46: tanh(s_n/δ) scale"),
    ("blocks/controller_chen2016.py", "dxc[0] = e  # d/dt ∫e", "dxc[0] = -e  # d/dt ∫e",
     "P1 eq. 22: integrator of e sign"),
    ("blocks/approximators.py", "return r1 / (r2 + math.exp(a)) + r4",
     "return r1 / (r2 + math.exp(a)) - r4", "P1 eq. 20: sigmoid offset r4"),
    ("loops/chen2016.py", "    w[4 * n + 5 + q] = v\n    return v\n",
     "    w[4 * n + 5 + q] = v\n    return u\n", "P1 loop: plant fed with u instead of sat(u)"),
    ("blocks/actuator_chain.py",
     "x = smooth_saturation(x, p[po + 1] if x >= 0.0 else -p[po])",
     "x = smooth_saturation(x, p[po + 1] if x >= 0.0 else p[po + 1])",
     "P1 eq. 13 chain: lower limit of the smooth saturation ignored"),
    ("blocks/controller_liu2016.py", "xd = (-p[c] * s1 / r - nn1 + h) / g1  # eq. 16",
     "xd = (-p[c] * s1 / r - nn1 - h) / g1  # eq. 16", "P2 eq. 16: +h_j"),
    ("blocks/controller_liu2016.py", "xcdot = (xd - x[co + i - 1]) / p[o_al + i - 1]",
     "xcdot = (x[co + i - 1] - xd) / p[o_al + i - 1]", "P2 eqs. 17, 27: filter sign"),
    ("blocks/controller_liu2016.py",
     "xd = (-p[c + i] * s_i - nn_i + xcdot) / w[go + i]  # eq. 26",
     "xd = (-p[c + i] * s_i - nn_i - xcdot) / w[go + i]  # eq. 26", "P2 eq. 26: +ẋ^c"),
    ("blocks/controller_liu2016.py", "sign19 * 2.0 * r * r * sig1",
     "sign19 * 2.0 * r * sig1", "P2 eq. 19: r² coefficient of σ_1"),
    ("blocks/controller_liu2016.py", "+ r * g1 * (x[co] - w[b2 + A_XD]))",
     "+ r * g1 * (w[b2 + A_XD] - x[co]))", "P2 eq. 19: x^c_2 − x^d_2 sign"),
    ("blocks/controller_liu2016.py", "(-p[c + i] * x[o_a + i] + gi * x[o_a + i + 1]",
     "(-p[c + i] * x[o_a + i] - gi * x[o_a + i + 1]", "P2 eq. 29: +g_i a_{i+1}"),
    ("blocks/controller_liu2016.py", "dx[d_a + n - 1] = nn_n - xcdot_n + sign39",
     "dx[d_a + n - 1] = nn_n + xcdot_n + sign39", "P2 eq. 39: −ẋ^c_n"),
    ("blocks/controller_liu2016.py", "w[b + A_ETA] = z1 - x[o_xh]",
     "w[b + A_ETA] = x[xo] - x[o_xh]", "P2 eq. 21: η_1 from z_1, not x_1 (routing)"),
    ("blocks/controller_liu2016.py",
     "dx[d_xh] = r * nn1 + r * g1 * x[xo + 1] + p[o_be] * eta1 + r * w[do]",
     "dx[d_xh] = r * nn1 + r * g1 * x[xo] + p[o_be] * eta1 + r * w[do]",
     "P2 eq. 22: x_2 in the model (routing)"),
    ("blocks/controller_liu2016.py", "_weight_law(x, wo, w, to, ip, nno, 0, r * sig1 + p[o_ta]",
     "_weight_law(x, wo, w, to, ip, nno, 0, sig1 + p[o_ta]", "P2 eq. 24: r factor of σ_1"),
    ("blocks/controller_liu2016.py", "gamma * (gain * theta[to + q] - leak * x[wo + q])",
     "gamma * (gain * theta[to + q] + leak * x[wo + q])", "P2 eqs. 24, 34, 44: leakage sign"),
    ("blocks/controller_liu2016.py", "v = -rho_hat + term  # eq. 38",
     "v = rho_hat + term  # eq. 38", "P2 eq. 38: −ρ̂"),
    ("blocks/controller_liu2016.py", "cross = r * g1 * s1  # spec §3.9",
     "cross = g1 * s1  # spec §3.9", "P2 corrected law: r_j in the cross term"),
    ("blocks/controller_liu2016.py",
     "term = sig_n * sig_n * eta_n / (tau_n * (eta_n * eta_n + eps_eta))",
     "term = sig_n * sig_n * eta_n / (tau_n * (eta_n * eta_n - eps_eta))",
     "P2 regularised eq. 38: +ε_η"),
    ("blocks/controller_liu2016.py", "dx[dco + 2 * n - 1 + n - 1] += g[go + n - 1] * u",
     "dx[dco + 2 * n - 1 + n - 1] -= g[go + n - 1] * u", "P2 corrected eq. 42: +g_n u"),
    ("blocks/actuator_chain.py", "g[k + 1] = x - p[po + 1]\n            k += 2\n        elif",
     "g[k + 1] = x - p[po]\n            k += 2\n        elif",
     "kink location: a saturation's upper limit not watched"),
    ("engine/kernel.py", "            h = dt - tau\n", "            h = dt - 0.5 * tau\n",
     "kink location: the step's second part too long"),
    ("blocks/rbf.py", "q = gaussian(big_c - 2.0 * b, denom)",
     "q = gaussian(big_c + 2.0 * b, denom)", "P2 eq. 10 lattice recurrence: upward ratio"),
    ("blocks/performance.py", "return decay + rho_inf, -l * decay",
     "return decay + rho_inf, l * decay", "P2 eq. 4: ς̇ sign"),
    ("blocks/performance.py", "return -d, 1.0  # P2 eq. 5", "return -1.0, d  # P2 eq. 5",
     "P2 eqs. 5-6: asymptotes by the sign of e(0)"),
    ("blocks/hysteresis.py", "(c * v - u) + B * vdot  # P2 eq. 2",
     "(c * v - u) - B * vdot  # P2 eq. 2", "P2 eq. 2: +B v̇ (ODE mode)"),
    ("blocks/hysteresis.py", "math.exp(-xi * abs(dv))", "math.exp(-xi * dv)",
     "P2 eq. 3: |v1 − v0| in the closed form"),
    ("loops/liu2016.py", "drive = x[k + 1] if i < n - 1 else w[wu + j]",
     "drive = x[k] if i < n - 1 else w[wu + j]", "P2 eq. 1: x_{i+1} drives ẋ_i (routing)"),
    ("loops/liu2016.py", "e = x[xo] - w[yr]  # e_j", "e = w[yr] - x[xo]  # e_j",
     "P2: e_j = y_j − y_jd sign"),
    ("blocks/controller_liu2016.py", "    if ip[nno + 1] > ip[nno]:\n        # eq. 19",
     "    if ip[nno + 1] >= ip[nno]:\n        # eq. 19",
     "P2: a_{j,1} integrated without a step-1 network (it feeds nothing; held at 0)"),
]

#: the fast (default-suite) tests run against every mutant: the defining-equation tests, the
#: block tests, the law tests at other orders (P2's steps 2..n-1 need n >= 3, which the
#: shipped mimo3 scenario, n = 2, does not exercise), the plants and the pinned studies
FAST_TESTS = ["tests/test_equations_p1.py", "tests/test_equations_p2.py", "tests/blocks",
              "tests/test_liu2016_law.py", "tests/test_actuators.py",
              "tests/test_approximators.py", "tests/test_liu2016_rbf.py", "tests/test_plants.py",
              "tests/test_pinned_studies.py", "tests/test_kinks.py"]

#: files whose mutants run the P2 equation tests first (a kill then costs one P2 compile);
#: the same set of tests runs for every mutant, only the order differs (``-x`` stops early)
P2_FILES = ("blocks/controller_liu2016.py", "loops/liu2016.py", "blocks/performance.py",
            "blocks/rbf.py", "blocks/hysteresis.py", "blocks/plants_mimo.py")


def tests_for(rel: str) -> list[str]:
    """:data:`FAST_TESTS`, the ones most likely to kill a mutant of ``rel`` first."""
    first = []
    if rel == "blocks/controller_liu2016.py":
        first.append("tests/test_liu2016_law.py")
    if rel in P2_FILES:
        first.append("tests/test_equations_p2.py")
    if rel in ("blocks/actuator_chain.py", "blocks/hysteresis.py", "blocks/rbf.py",
               "blocks/performance.py", "blocks/actuators.py"):
        first.insert(0, "tests/blocks")
    return first + [t for t in FAST_TESTS if t not in first]


def _copy_tree(dest: Path, src: Path = ROOT) -> Path:
    """Copy a tree (sources and tests, not .git or caches) to ``dest``; return it."""
    shutil.copytree(src, dest, ignore=shutil.ignore_patterns(
        ".git", ".venv", "__pycache__", ".hypothesis", ".pytest_cache", "out", "*.egg-info"))
    return dest


def _export_head(dest: Path) -> Path:
    """Export the committed tree (``git archive HEAD``) to ``dest``; return it."""
    dest.mkdir(parents=True)
    arch = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", "HEAD"],
                          capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=arch, check=True)
    return dest


def _env(tree: Path, tmp: Path) -> dict[str, str]:
    """Environment of a run in ``tree``: its ``src`` first, a private numba and XDG cache."""
    env = dict(os.environ, PYTHONPATH=str(tree / "src"),
               NUMBA_CACHE_DIR=str(tmp / "numba"), XDG_CACHE_HOME=str(tmp / "xdg"))
    env.pop("PYTEST_ADDOPTS", None)
    return env


def _check_import(tree: Path, env: dict[str, str]) -> None:
    """Refuse to go on unless ``import dynsurf`` in ``env`` loads the copy in ``tree``."""
    out = subprocess.run([sys.executable, "-c", "import dynsurf; print(dynsurf.__file__)"],
                         cwd=tree, env=env, capture_output=True, text=True, check=True)
    got = Path(out.stdout.strip()).resolve()
    if tree.resolve() not in got.parents:
        raise SystemExit(f"mutation: dynsurf imports from {got}, not from the copy {tree}; "
                         "refusing to run (a mutant must never reach a tree in use)")


def _pytest(tree: Path, env: dict[str, str], timeout: float,
            tests: list[str] | None = None) -> str:
    """Run the fast tests in ``tree``: ``'pass'``, ``'fail'`` or ``'timeout'``."""
    try:
        r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-x", "-m", "not slow",
                            "-p", "no:cacheprovider", *(tests or FAST_TESTS)],
                           cwd=tree, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return "timeout"
    return "pass" if r.returncode == 0 else "fail"


def apply_mutant(tree: Path, i: int) -> bool:
    """Apply mutant ``i`` to the copy ``tree``; False when its original text is not found once."""
    rel, old, new, _ = MUTANTS[i]
    path = tree / "src" / "dynsurf" / rel
    text = path.read_text(encoding="utf-8")
    if text.count(old) != 1:
        return False
    path.write_text(text.replace(old, new), encoding="utf-8")
    return True


def check(indices: list[int]) -> list[int]:
    """Indices whose original text is not found exactly once in the tree (stale mutants)."""
    stale = []
    for i in indices:
        rel, old, _, _ = MUTANTS[i]
        text = (ROOT / "src" / "dynsurf" / rel).read_text(encoding="utf-8")
        if text.count(old) != 1:
            stale.append(i)
    return stale


def run(indices: list[int], timeout: float, snapshot: Path = ROOT,
        record: Path | None = None) -> list[tuple[int, str, float]]:
    """Apply each mutant in a fresh private copy, run the fast tests; ``(index, outcome, s)``.

    The repository itself is never edited: every mutant is applied to a copy (of
    ``snapshot``, the tree as it was when the run started) in a temporary folder, imported
    from there (checked) with its own numba and XDG caches.  With ``record``, each outcome
    is merged into that JSON file as soon as it is known.
    """
    results = []
    for i in indices:
        what = MUTANTS[i][3]
        with tempfile.TemporaryDirectory(prefix="dynsurf-mutant-") as t:
            tmp = Path(t)
            tree = _copy_tree(tmp / "tree", snapshot)
            t0 = time.perf_counter()
            if not apply_mutant(tree, i):
                outcome = "stale"
            else:
                env = _env(tree, tmp)
                _check_import(tree, env)
                got = _pytest(tree, env, timeout, tests_for(MUTANTS[i][0]))
                outcome = {"fail": "killed", "pass": "SURVIVED"}.get(got, got)
            results.append((i, outcome, time.perf_counter() - t0))
        print(f"[{i:2d}] {outcome:8s} {results[-1][2]:6.1f} s  {what}", flush=True)
        if record is not None:
            write_json(record, results[-1:])
    return results


def baseline(timeout: float, snapshot: Path = ROOT) -> str:
    """Run the fast tests on an unmutated private copy (they must pass for kills to mean much)."""
    with tempfile.TemporaryDirectory(prefix="dynsurf-mutant-") as t:
        tmp = Path(t)
        tree = _copy_tree(tmp / "tree", snapshot)
        env = _env(tree, tmp)
        _check_import(tree, env)
        return _pytest(tree, env, timeout)


def write_json(path: Path, res: list[tuple[int, str, float]]) -> None:
    """Merge ``res`` into the JSON record at ``path`` (entries replaced by mutant index)."""
    old = json.loads(path.read_text(encoding="utf-8")) if path.is_file() else {}
    by_index = {int(r["index"]): r for r in old.get("results", [])}
    for i, o, sec in res:
        by_index[i] = {"index": i, "file": MUTANTS[i][0], "what": MUTANTS[i][3],
                       "outcome": o, "seconds": round(sec, 1)}
    rows = [by_index[i] for i in sorted(by_index) if i < len(MUTANTS)
            and by_index[i]["what"] == MUTANTS[i][3]]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({
        "note": "written by `python scripts/mutation.py --json` (results merged by mutant "
                "index; a mutant counts once, its latest run)",
        "date": time.strftime("%Y-%m-%d", time.gmtime()),
        "killed": sum(1 for r in rows if r["outcome"] == "killed"), "total": len(rows),
        "mutants": len(MUTANTS),
        "survived": [f"[{r['index']}] {r['file']}: {r['what']} ({r['outcome']})"
                     for r in rows if r["outcome"] != "killed"],
        "results": rows}, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", type=int, nargs="*", help="mutant indices (default: all)")
    ap.add_argument("--list", action="store_true", help="list the mutants and exit")
    ap.add_argument("--check", action="store_true",
                    help="only check that every mutant's original text is found once")
    ap.add_argument("--worktree", action="store_true",
                    help="mutate a copy of the working tree (uncommitted edits included) "
                         "instead of the committed tree (HEAD)")
    ap.add_argument("--baseline-only", action="store_true",
                    help="only run the fast tests on the unmutated snapshot")
    ap.add_argument("--no-baseline", action="store_true",
                    help="skip the run of the fast tests on the unmutated copy")
    ap.add_argument("--timeout", type=float, default=900.0, help="per mutant, seconds")
    ap.add_argument("--json", type=Path,
                    help="also record the results in this JSON file (merged by mutant index)")
    a = ap.parse_args()
    idx = a.only if a.only else list(range(len(MUTANTS)))
    if a.list:
        for i, (rel, _, _, what) in enumerate(MUTANTS):
            print(f"[{i:2d}] {rel}: {what}")
        return 0
    if a.check:
        stale = check(idx)
        for i in stale:
            print(f"[{i:2d}] stale: {MUTANTS[i][0]}: {MUTANTS[i][3]}")
        print(f"{len(idx) - len(stale)} of {len(idx)} mutants apply")
        return 1 if stale else 0
    with tempfile.TemporaryDirectory(prefix="dynsurf-snapshot-") as snap:
        # one snapshot at the start (the committed tree, or with --worktree the working tree):
        # edits made while the run goes on (it takes a while) reach no baseline or mutant
        snapshot = (_copy_tree(Path(snap) / "tree") if a.worktree
                    else _export_head(Path(snap) / "tree"))
        if not a.no_baseline:
            b = baseline(a.timeout, snapshot)
            print(f"baseline (unmutated copy): {b}", flush=True)
            if b != "pass":
                print("the fast tests do not pass on the unmutated tree: kills mean nothing")
                return 2
            if a.baseline_only:
                return 0
        res = run(idx, a.timeout, snapshot, a.json)
    killed = sum(1 for _, o, _ in res if o == "killed")
    print(f"killed {killed} of {len(res)} mutants")
    for i, o, _ in res:
        if o != "killed":
            print(f"  not killed: [{i:2d}] {o}: {MUTANTS[i][0]}: {MUTANTS[i][3]}")
    return 0 if killed == len(res) else 1


if __name__ == "__main__":
    sys.exit(main())
