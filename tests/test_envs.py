"""The Gymnasium environment: spaces, exactness against the sampled simulation, episodes.

* ``check_env`` passes for P1 in both modes and P2 in plant mode;
* plant mode driven by a separately stepped DSC controller, and residual mode with a zero
  action, are ``ds.simulate(timing="sampled")`` to the last bit (P1, P1 behind a backlash,
  P2 including its bound-violation stop);
* seeded resets are reproducible, randomisation draws from the env's generator;
* divergence and bound violations terminate, ``t_final`` truncates;
* gymnasium stays optional, and the recipe of docs/gymnasium.md runs.
"""

from __future__ import annotations

import re
import subprocess
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

import dynsurf as ds  # noqa: E402
from dynsurf.envs import DEFAULT_ACTION_BOUND, ENV_ID, DSCEnv, action_bounds  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "gymnasium.md"
SAMPLED = {"simulation.timing": "sampled"}


def _smd(**over: Any) -> ds.Scenario:
    return ds.scenario("chen2016/smd-case1").with_(**{**SAMPLED, "simulation.Ts": 1e-3, **over})


def _mimo3(**over: Any) -> ds.Scenario:
    return ds.scenario("liu2016/mimo3").with_(**{**SAMPLED, "simulation.Ts": 2e-4,
                                                 "simulation.record_every": 1, **over})


def _check(env: DSCEnv) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # the checker's advice to normalise Box actions to [-1, 1]: ours are physical units
        warnings.filterwarnings("ignore", message=".*symmetric and normalized space")
        check_env(env)


@pytest.mark.slow
@pytest.mark.parametrize("name, mode", [("p1", "plant"), ("p1", "residual"), ("p2", "plant")])
def test_check_env_passes(name, mode):
    sc = _smd() if name == "p1" else _mimo3(**{"simulation.Ts": 1e-3})
    env = gymnasium.make(ENV_ID, scenario=sc, mode=mode)
    assert isinstance(env.unwrapped, DSCEnv)
    _check(env.unwrapped)
    u = env.unwrapped
    assert u.observation_space.dtype == np.float64 and u.action_space.dtype == np.float64
    obs, _ = env.reset(seed=3)
    assert obs.dtype == np.float64 and obs.shape == u.observation_space.shape
    if name == "p1":
        assert u.observation_names == ["y", "y_d", "yd_dot", "e", "x1", "x2"]
        assert u.action_names == ["u"]
    else:
        assert u.observation_names[:6] == ["y1", "y_d1", "yd_dot1", "e1", "x1_1", "x1_2"]
        assert len(u.observation_names) == 18 and u.action_names == ["v1", "v2", "v3"]
    assert u.render() is None and DSCEnv.metadata == {"render_modes": []}


def test_action_bounds_come_from_the_saturation():
    lo, hi = action_bounds(_smd())
    np.testing.assert_array_equal([lo, hi], [[-14.0], [14.0]])
    # backlash (c = 1, ξ = 0.25, B = 0.5: dead band 2 N each side) in front of the 14 N limit
    lo, hi = action_bounds(ds.scenario("cross/chen2016-smd-backlash"))
    np.testing.assert_allclose([lo, hi], [[-16.0], [16.0]])
    lo, hi = action_bounds(_smd(**{"actuator": {"type": "saturation", "v_max": 10.0,
                                                "v_min": -4.0}}))
    np.testing.assert_array_equal([lo, hi], [[-4.0], [10.0]])
    lo, hi = action_bounds(_mimo3())  # backlash only: no saturation
    np.testing.assert_array_equal(hi, [DEFAULT_ACTION_BOUND] * 3)
    env = DSCEnv(_smd(**{"actuator": {"type": "saturation", "v_max": 10.0, "v_min": -4.0}}),
                 mode="residual")
    np.testing.assert_array_equal(env.action_space.high, [10.0])  # residual: symmetric
    np.testing.assert_array_equal(env.action_space.low, [-10.0])
    env = DSCEnv(_mimo3(), action_bound=[1.0, 2.0, 3.0])
    np.testing.assert_array_equal(env.action_space.low, [-1.0, -2.0, -3.0])


def _rollout(env: DSCEnv, seed: int, actions: np.ndarray) -> np.ndarray:
    obs, _ = env.reset(seed=seed)
    rows = [obs]
    for a in actions:
        obs, r, te, tr, _ = env.step(a)
        rows.append(np.append(obs, r))
        assert not (te or tr)
    return np.concatenate([rows[0], np.concatenate(rows[1:])])


def test_seeded_resets_are_reproducible():
    rnd = {"plant.x0": ("uniform", -0.1, 0.1), "plant.params.m": ("uniform", 0.25, 0.35),
           "actuator.v_max": ("choice", [10.0, 14.0, 18.0])}
    actions = np.random.default_rng(0).uniform(-14, 14, size=(20, 1))
    env = DSCEnv(_smd(), randomize=rnd)
    a = _rollout(env, 7, actions)
    b = _rollout(DSCEnv(_smd(), randomize=rnd), 7, actions)  # another env, same seed
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(_rollout(env, 7, actions), a)  # same env, reset again
    c = _rollout(env, 8, actions)
    assert not np.array_equal(a[:6], c[:6])  # another x0
    _, info = env.reset(seed=8)
    over = info["overrides"]
    assert env.scenario.plant.params["m"] == over["plant.params.m"] != 0.3
    np.testing.assert_array_equal(env.x0, over["plant.x0"])
    assert np.all(np.abs(env.x0) <= 0.1) and over["actuator.v_max"] in (10.0, 14.0, 18.0)
    # without randomize every reset is the same
    plain = DSCEnv(_smd())
    np.testing.assert_array_equal(_rollout(plain, 1, actions), _rollout(plain, 2, actions))
    # a callable draws with the env's generator
    env = DSCEnv(_smd(), randomize=lambda rng: {"plant.params.k": float(rng.uniform(3, 4))})
    ks = [env.reset(seed=s)[1]["overrides"]["plant.params.k"] for s in (5, 5, 6)]
    assert ks[0] == ks[1] != ks[2] and env.scenario.plant.params["k"] == ks[2]


def test_x0_by_reset_or_by_rebuild_is_the_same_episode():
    actions = np.linspace(-5.0, 5.0, 30).reshape(-1, 1)
    x0 = [0.05, -0.2]
    for mode in ("plant", "residual"):
        fast = DSCEnv(_smd(), mode=mode)  # the x0 goes to the resets, nothing rebuilt
        obs, _ = fast.reset(options={"x0": x0})
        rows = [obs] + [fast.step(a)[0] for a in actions]
        built = DSCEnv(_smd(**{"plant.x0": x0}), mode=mode)
        obs, _ = built.reset()
        again = [obs] + [built.step(a)[0] for a in actions]
        np.testing.assert_array_equal(np.array(rows), np.array(again))


def _dsc_in_the_agent_seat(sc: ds.Scenario) -> tuple[DSCEnv, np.ndarray, dict[str, Any]]:
    """Plant mode, actions from a separately stepped ds.controller; the observations."""
    env = DSCEnv(sc, mode="plant")
    ctl = ds.controller(sc)
    pos = [env.observation_names.index(n) for n in ctl.measurement_names]
    obs, info = env.reset()
    u = ctl.reset(0.0, obs[pos]).copy()
    rows = [obs]
    while True:
        obs, _, te, tr, info = env.step(u)
        rows.append(obs)
        if te or tr:
            return env, np.array(rows), {**info, "terminated": te, "truncated": tr}
        u = ctl.step(info["t"], obs[pos]).copy()


def _zero_residual(sc: ds.Scenario) -> tuple[DSCEnv, np.ndarray, dict[str, Any]]:
    env = DSCEnv(sc, mode="residual")
    zero = np.zeros(env.action_space.shape)
    obs, info = env.reset()
    rows = [obs]
    while True:
        obs, _, te, tr, info = env.step(zero)
        rows.append(obs)
        if te or tr:
            return env, np.array(rows), {**info, "terminated": te, "truncated": tr}


@pytest.mark.parametrize("run", [_dsc_in_the_agent_seat, _zero_residual])
@pytest.mark.parametrize("name, sc, every", [
    ("smd", _smd(**{"simulation.t_final": 2.0}), 4),
    # a chain with memory: exact for Ts = dt (docs/realtime.md)
    ("backlash", ds.scenario("cross/chen2016-smd-backlash").with_(**{
        **SAMPLED, "simulation.Ts": 2.5e-4, "simulation.t_final": 0.5}), 1),
    ("mimo3", _mimo3(**{"controller.variant": "corrected", "simulation.t_final": 0.5}), 1),
])
def test_the_env_is_the_sampled_closed_loop_bit_for_bit(run, name, sc, every):
    res = ds.simulate(sc)
    assert res.ok
    env, rows, info = run(sc)
    assert info["truncated"] and not info["terminated"] and info["status"] == "ok"
    assert info["t"] == sc.simulation.t_final and len(rows) == len(res.t[::every])
    e = [i for i, n in enumerate(env.observation_names) if re.fullmatch(r"e\d*", n)]
    ref = res.data[::every][:, [res.names.index(env.observation_names[i]) for i in e]]
    np.testing.assert_array_equal(rows[:, e], ref)
    for n in ("y", "y_d", "x1") if name != "mimo3" else ("y3", "yd_dot2", "x3_2"):
        np.testing.assert_array_equal(rows[:, env.observation_names.index(n)],
                                      res.data[::every, res.names.index(n)])


def test_a_bound_violation_terminates_with_the_simulations_status():
    sc = _mimo3(**{"simulation.t_final": 1.0})  # the printed law leaves its bounds at 0.31 s
    with pytest.warns(RuntimeWarning, match="bound violated"):
        res = ds.simulate(sc)
    for run in (_zero_residual, _dsc_in_the_agent_seat):
        env, rows, info = run(sc)
        assert info["terminated"] and not info["truncated"]
        assert info["status"] == res.status.message and env.status.name == "bound violated"
        e = [env.observation_names.index(f"e{j}") for j in (1, 2, 3)]
        # the stop comes inside the last step: its observation is the last accepted state
        np.testing.assert_array_equal(rows[:-1][:, e], res.data[:, [res.names.index(f"e{j}")
                                                                    for j in (1, 2, 3)]])
        np.testing.assert_array_equal(rows[-1], rows[-2])
        with pytest.raises(RuntimeError, match="call reset"):
            env.step(np.zeros(3))


def test_divergence_terminates():
    # no saturation, a huge constant force: the states leave ±divergence_bound
    env = DSCEnv(_smd(**{"actuator": {"type": "none"}}))
    assert env.action_space.high[0] == DEFAULT_ACTION_BOUND
    env.reset()
    te = False
    while not te:
        obs, r, te, tr, info = env.step([1e12])
        assert not tr
    assert info["t"] < 0.05 and info["status"].startswith("diverged at t = ")
    assert env.observation_space.contains(obs) and np.isfinite(r)
    # a small divergence bound: the DSC loop itself "diverges" as simulate says
    sc = _smd(**{"simulation.divergence_bound": 0.3})
    res = ds.simulate(sc, on_failure="ignore")
    assert res.status.name == "diverged"
    for mode in ("plant", "residual"):
        env = DSCEnv(sc, mode=mode, termination_penalty=100.0)
        assert env.observation_space.high[0] == 0.3
        env.reset()
        ctl = ds.controller(sc)
        u = ctl.reset().copy()
        for _ in range(5000):
            a = u if mode == "plant" else np.zeros(1)
            obs, r, te, tr, info = env.step(a)
            if te or tr:
                break
            u = ctl.step(info["t"], obs[4:]).copy()
        assert te and "diverged" in info["status"] and r < -99.0
        assert abs(info["t"] - res.status.time) < 2e-3  # checked per Ts, simulate per dt


def test_truncation_reward_and_errors():
    sc = _smd(**{"simulation.t_final": 0.05})
    seen: list[tuple[dict[str, float], np.ndarray]] = []

    def reward(signals: dict[str, float], action: np.ndarray) -> float:
        seen.append((signals, action))
        return -abs(signals["e"])

    for env in (DSCEnv(sc), DSCEnv(sc, reward=reward), DSCEnv(sc, Ts=2.5e-4)):
        env.reset()
        n = 0
        while True:
            obs, r, te, tr, info = env.step([2.0])
            n += 1
            if env._reward_fn is None:
                assert r == pytest.approx(-(abs(obs[3]) + 1e-3 * 4.0) * env.Ts, rel=1e-15)
            else:
                assert r == -abs(obs[3]) and seen[-1][0]["u"] == 2.0
            if te or tr:
                break
        assert tr and not te and n == round(0.05 / env.Ts) and info["t"] == 0.05
    assert seen[0][1].tolist() == [2.0] and set(seen[0][0]) >= {"y", "y_d", "e", "v"}
    env = DSCEnv(sc, mode="residual", u_weight=0.5)
    env.reset()
    obs, r, *_, info = env.step([1.0])
    u = info["u_dsc"]
    assert env.signals["u"] != 0.0 and u.shape == (1,)
    with pytest.raises(ValueError, match="action must be finite"):
        env.step([np.nan])
    with pytest.raises(ValueError, match="expected 1 action"):
        env.step([1.0, 2.0])
    with pytest.raises(ValueError, match="mode must be"):
        DSCEnv(sc, mode="agent")
    with pytest.raises(ValueError, match="no render modes"):
        DSCEnv(sc, render_mode="human")
    with pytest.raises(ValueError, match="expected \\('uniform'"):
        DSCEnv(sc, randomize={"plant.x0": ("beta", 1, 2)}).reset(seed=0)
    with pytest.raises(ds.ScenarioError, match="no field 'mass'"):
        DSCEnv(sc, randomize={"plant.params.mass": ("uniform", 1, 2)})
    with pytest.raises(ds.ScenarioError, match="Ts must be a whole multiple"):
        DSCEnv(sc, Ts=3e-4)
    with pytest.raises(ValueError, match="unknown options"):
        DSCEnv(sc).reset(options={"x_0": [0.0, 0.0]})


def test_residual_changes_the_loop_and_the_controller_sees_its_own_u():
    sc = _smd(**{"simulation.t_final": 0.2})
    env = DSCEnv(sc, mode="residual")
    obs0, info = env.reset()
    ctl = ds.controller(sc)
    u = ctl.reset(0.0, obs0[4:]).copy()
    np.testing.assert_array_equal(info["u_dsc"], u)
    obs, *_, info = env.step([3.0])
    assert env.signals["u"] == u[0] + 3.0  # the plant received u_dsc + residual
    # the controller is stepped with the measured states (here: those of the perturbed plant)
    np.testing.assert_array_equal(info["u_dsc"], ctl.step(info["t"], obs[4:]))


def _run_python(code: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=ROOT, timeout=120)


def test_gymnasium_stays_optional():
    r = _run_python("import sys, dynsurf\nassert 'gymnasium' not in sys.modules, 'imported'")
    assert r.returncode == 0, r.stderr
    r = _run_python("import sys\nsys.modules['gymnasium'] = None\nimport dynsurf.envs")
    assert r.returncode != 0
    assert "ImportError: dynsurf.envs needs gymnasium" in r.stderr
    assert "pip install 'dynsurf[gym]'" in r.stderr


def test_the_docs_recipe_runs():
    text = DOC.read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert len(blocks) >= 2
    namespace: dict[str, Any] = {"__name__": "docs_gymnasium"}
    for i, code in enumerate(blocks):
        exec(compile(code, f"docs/gymnasium.md python block {i}", "exec"), namespace)
