"""Steps per second of the Gymnasium environment's ``env.step`` (dynsurf.envs.DSCEnv).

Usage (from the repository root, numba caches warm)::

    python benchmarks/bench_envs.py [--reps 15] [--steps 4000]

Thread-CPU time (``time.thread_time``) of ``--steps`` consecutive ``env.step`` calls after a
reset (fewer than an episode: no reset inside the timed block), median and min over ``--reps``
repetitions, reported as steps/s (``1 / median`` and ``1 / min`` of the time per step) with
the 1-minute load average.  Cases:

* ``p1_plant``: P1 spring–mass–damper case 1, plant mode, ``Ts = 1e-3`` (4 RK4 steps of
  ``dt = 2.5e-4`` per env step), constant action 1 N, the unwrapped env (target ≥ 50 000
  steps/s);
* ``p1_plant_make``: the same through ``gymnasium.make`` (OrderEnforcing and
  PassiveEnvChecker wrappers);
* ``p1_residual``: residual mode, zero action (the controller stepped at every env step);
* ``p1_loop_floor``: the same closed loop with ``Controller`` and ``PlantSimulator`` alone,
  without the environment (what the environment adds is the difference);
* ``p2_plant`` / ``p2_residual``: P2's three subsystems, ``Ts = 1e-3`` (5 RK4 steps of
  ``dt = 2e-4``), zero action; plant mode with PPC off (the open plant leaves the prescribed
  bounds, which would end the episode), residual mode with the corrected law.

Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np


def _p1() -> Any:
    import dynsurf as ds

    return ds.scenario("chen2016/smd-case1").with_(**{"simulation.timing": "sampled",
                                                      "simulation.Ts": 1e-3})


def _p2(**over: Any) -> Any:
    import dynsurf as ds

    return ds.scenario("liu2016/mimo3").with_(**{"simulation.timing": "sampled",
                                                 "simulation.Ts": 1e-3, **over})


def _time(block: Callable[[], int], reps: int) -> dict[str, float]:
    block()  # warm: compiled code loaded, buffers touched
    per_step = []
    for _ in range(reps):
        t0 = time.thread_time()
        n = block()
        per_step.append((time.thread_time() - t0) / n)
    return {"steps_per_s_median": 1.0 / statistics.median(per_step),
            "steps_per_s_best": 1.0 / min(per_step),
            "us_per_step_median": 1e6 * statistics.median(per_step),
            "us_per_step_min": 1e6 * min(per_step)}


def _env_block(env: Any, action: np.ndarray, steps: int) -> Callable[[], int]:
    def block() -> int:
        env.reset(seed=0)
        step = env.step
        for _ in range(steps):
            _, _, terminated, truncated, _ = step(action)
            if terminated or truncated:
                raise RuntimeError(f"episode ended inside the timed block ({steps} steps)")
        return steps

    return block


def _floor_block(sc: Any, steps: int) -> Callable[[], int]:
    import dynsurf as ds

    ctl = ds.controller(sc)
    plant = ds.PlantSimulator(sc)

    def block() -> int:
        u = ctl.reset(0.0, plant.reset())
        plant.sync(ctl)
        for _ in range(steps):
            x = plant.advance(u)
            u = ctl.step(plant.time, x)
        return steps

    return block


def run(reps: int, steps: int) -> dict[str, Any]:
    import gymnasium

    from dynsurf.envs import ENV_ID, DSCEnv

    p1 = _p1()
    one, zero1, zero3 = np.ones(1), np.zeros(1), np.zeros(3)
    cases = {
        "p1_plant": _env_block(DSCEnv(p1, mode="plant"), one, steps),
        "p1_plant_make": _env_block(gymnasium.make(ENV_ID, scenario=p1, mode="plant"), one,
                                    steps),
        "p1_residual": _env_block(DSCEnv(p1, mode="residual"), zero1, steps),
        "p1_loop_floor": _floor_block(p1, steps),
        "p2_plant": _env_block(DSCEnv(_p2(**{"controller.ppc": False}), mode="plant"), zero3,
                               steps),
        "p2_residual": _env_block(DSCEnv(_p2(**{"controller.variant": "corrected"}),
                                         mode="residual"), zero3, steps),
    }
    out: dict[str, Any] = {name: _time(block, reps) for name, block in cases.items()}
    out["reps"] = reps
    out["steps"] = steps
    out["load1"] = os.getloadavg()[0]
    out["cpus"] = os.cpu_count()
    out["python"] = platform.python_version()
    out["gymnasium"] = gymnasium.__version__
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=15)
    ap.add_argument("--steps", type=int, default=4000)
    a = ap.parse_args()
    print(json.dumps(run(a.reps, a.steps), indent=2))


if __name__ == "__main__":
    main()
