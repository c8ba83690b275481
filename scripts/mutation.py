"""Mutation testing of the equations: apply one-line mutants, run the fast tests, report kills.

Usage (from the repository root, with the test extras installed)::

    python scripts/mutation.py                 # every mutant (≈ 1 min each: each recompiles)
    python scripts/mutation.py --only 0 3 7    # some of them
    python scripts/mutation.py --list

Each mutant is a (file, original text, mutated text) triple over ``src/dynsurf/blocks`` and
``src/dynsurf/loops``: a sign, a coefficient or a routing in an equation.  For each, the tree
is copied to a temporary folder, the mutant applied, and the fast equation tests run there
(``-x``, default suite only) with a private numba cache; a mutant is *killed* when the tests
fail.  The goal (issue 15) is that every mutant is killed by the default suite.  Run it before
a release; it is too slow for CI.
"""

from __future__ import annotations

import argparse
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
]

FAST_TESTS = ["tests/test_equations_p1.py", "tests/test_equations_p2.py", "tests/blocks",
              "tests/test_plants.py", "tests/test_pinned_studies.py"]


def run(indices: list[int], timeout: float) -> list[tuple[int, str, float]]:
    """Apply each mutant in a fresh copy, run the fast tests; ``(index, outcome, seconds)``."""
    results = []
    for i in indices:
        rel, old, new, what = MUTANTS[i]
        with tempfile.TemporaryDirectory(prefix="dynsurf-mutant-") as tmp:
            tree = Path(tmp) / "tree"
            shutil.copytree(ROOT, tree, ignore=shutil.ignore_patterns(
                ".git", ".venv", "__pycache__", "out", "*.egg-info"))
            path = tree / "src" / "dynsurf" / rel
            text = path.read_text(encoding="utf-8")
            if text.count(old) != 1:
                results.append((i, "stale (original not found once)", 0.0))
                continue
            path.write_text(text.replace(old, new), encoding="utf-8")
            env = dict(os.environ, PYTHONPATH=str(tree / "src"),
                       NUMBA_CACHE_DIR=str(Path(tmp) / "cache"))
            t0 = time.perf_counter()
            try:
                r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-x", "-m",
                                    "not slow", "-p", "no:cacheprovider", *FAST_TESTS],
                                   cwd=tree, env=env, capture_output=True, text=True,
                                   timeout=timeout)
                outcome = "killed" if r.returncode != 0 else "SURVIVED"
            except subprocess.TimeoutExpired:
                outcome = "timeout"
            results.append((i, outcome, time.perf_counter() - t0))
        print(f"[{i:2d}] {outcome:8s} {results[-1][2]:6.1f} s  {what}", flush=True)
    return results


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", type=int, nargs="*", help="mutant indices (default: all)")
    ap.add_argument("--list", action="store_true", help="list the mutants and exit")
    ap.add_argument("--timeout", type=float, default=900.0, help="per mutant, seconds")
    a = ap.parse_args()
    if a.list:
        for i, (rel, _, _, what) in enumerate(MUTANTS):
            print(f"[{i:2d}] {rel}: {what}")
        return 0
    idx = a.only if a.only else list(range(len(MUTANTS)))
    res = run(idx, a.timeout)
    killed = sum(1 for _, o, _ in res if o == "killed")
    print(f"killed {killed} of {len(res)} mutants")
    return 0 if killed == len(res) else 1


if __name__ == "__main__":
    sys.exit(main())
