"""Gymnasium environments of dynsurf scenarios: the plant + actuator chain, or DSC + a residual.

``import dynsurf.envs`` registers ``"dynsurf/Scenario-v0"`` (entry point
:class:`DSCEnv`)::

    import gymnasium
    import dynsurf.envs  # noqa: F401  (registers the id)

    env = gymnasium.make("dynsurf/Scenario-v0", scenario="chen2016/smd-case1", mode="plant")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

Two modes (docs/gymnasium.md):

``"plant"``
    The action is the controller output ``u`` (one value per plant input: ``u`` for P1,
    ``v1 … vm`` for P2).  The scenario's actuator chain (saturation, backlash, …) is part of
    the environment: :class:`~dynsurf.engine.realtime.PlantSimulator` integrates the plant
    behind its chain with the action held for ``Ts`` (the simulation kernel's RK4).
``"residual"``
    The action is *added* to the DSC controller's ``u``: at every step the environment holds
    ``u_dsc + action`` for ``Ts``, then steps the scenario's
    :class:`~dynsurf.engine.realtime.Controller` with the measured plant states to get the next
    ``u_dsc``.  The residual is added after the controller has computed ``u_dsc``: the
    controller's internal actuator model (the chain it commits at every sample; P2's
    estimators use the hysteresis output ``u_j``) sees the controller's own ``u_dsc``, not the
    sum the plant receives.  With a static chain (P1's saturation) the controller's model
    holds no memory, so nothing is affected; with a chain that has memory (backlash) the
    controller's model and the real chain drift apart as soon as the residual is non-zero.
    With a zero action the environment is the sampled DSC closed loop, bit for bit.

The gymnasium dependency is optional (``pip install 'dynsurf[gym]'``); ``import dynsurf``
never imports it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Literal

import numpy as np

try:
    import gymnasium as gym
    from gymnasium import spaces
except ImportError as _err:  # pragma: no cover - exercised in a subprocess by the tests
    raise ImportError("dynsurf.envs needs gymnasium, an optional dependency of dynsurf: "
                      "pip install 'dynsurf[gym]'") from _err

from dynsurf.core.layout import DIVERGED
from dynsurf.engine.realtime import Controller, ControllerStopped, PlantSimulator
from dynsurf.results.result import Status
from dynsurf.scenarios.loader import get_path, load, scenario_dict
from dynsurf.scenarios.schema import Scenario

__all__ = ["DEFAULT_ACTION_BOUND", "ENV_ID", "SMOOTH_SATURATION_REACH", "DSCEnv",
           "action_bounds"]

#: The id registered by ``import dynsurf.envs``.
ENV_ID = "dynsurf/Scenario-v0"

#: Action bound (±, per input) of a channel whose actuator chain has no saturation.
DEFAULT_ACTION_BOUND = 1e3

#: A smooth saturation ``v_max·tanh(u/v_max)`` reaches 99.5 % of its limit at
#: ``u = 3·v_max``: the action bound in front of one.
SMOOTH_SATURATION_REACH = 3.0

#: What ``randomize`` maps a dotted scenario path to: ``("uniform", low, high)``,
#: ``("normal", mean, std)``, ``("choice", [values])`` or a fixed value.
Distribution = tuple[Any, ...]
RewardFn = Callable[[dict[str, float], np.ndarray], float]
Randomize = Mapping[str, Any] | Callable[[np.random.Generator], Mapping[str, Any]]


# ----------------------------------------------------------------------------- action bounds
def _reach(blocks: Sequence[Any]) -> tuple[float, float] | None:
    """Controller outputs that drive one channel's chain to its saturation, or ``None``.

    The first (hard or smooth) saturation of the chain limits what reaches the plant; the
    blocks in front of it are mapped backwards by their steady-state gain: a backlash
    ``(c, ξ, B)`` settles ``(c − B)/ξ`` behind ``c·u`` on each branch, a dead zone is
    ``m(u − b)`` outside ``[b_l, b_r]``, a lag or rate limit has unit gain.
    """
    sat = next((i for i, b in enumerate(blocks)
                if b.kind in ("saturation", "smooth_saturation")), None)
    if sat is None:
        return None
    prm = blocks[sat].params
    hi = float(prm["v_max"])
    lo = float(prm["v_min"]) if prm.get("v_min") is not None else -hi
    if blocks[sat].kind == "smooth_saturation":
        lo, hi = SMOOTH_SATURATION_REACH * lo, SMOOTH_SATURATION_REACH * hi
    for b in reversed(blocks[:sat]):
        prm = b.params
        if b.kind == "backlash_hysteresis":
            c = float(prm["c"])
            d = abs(c - float(prm["B"])) / float(prm["xi"])
            lo, hi = (lo - d) / c, (hi + d) / c
        elif b.kind == "dead_zone":
            if "m" in prm:
                m_l = m_r = float(prm["m"])
                b_r = float(prm.get("b", 0.0))
                b_l = -b_r
            else:
                m_l, b_l = float(prm["m_l"]), float(prm["b_l"])
                m_r, b_r = float(prm["m_r"]), float(prm["b_r"])
            lo, hi = b_l + lo / m_l, b_r + hi / m_r
        elif b.kind not in ("lag", "rate_limit"):
            return None
    return lo, hi


def action_bounds(sc: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """Default ``Box`` bounds of the plant-mode action (one entry per plant input).

    A channel whose actuator chain has a saturation gets the controller outputs that drive
    the chain to its limits in steady state: ``[v_min, v_max]`` for a saturation first in
    the chain, mapped back through the blocks in front of it otherwise (a backlash with
    slope ``c`` and dead band ``(c − B)/ξ``: ``±(v_max + (c − B)/ξ)/c``), ``3·[v_min, v_max]``
    for a smooth saturation.  A channel without a saturation gets
    ``±``:data:`DEFAULT_ACTION_BOUND`.

    Parameters
    ----------
    sc : Scenario
        The scenario.

    Returns
    -------
    low, high : ndarray of float64
    """
    m = len(sc.plant.inputs) if hasattr(sc.plant, "inputs") else 1
    low = np.full(m, -DEFAULT_ACTION_BOUND)
    high = np.full(m, DEFAULT_ACTION_BOUND)
    for j in range(m):
        r = _reach(sc.chain_blocks(j))
        if r is not None:
            low[j], high[j] = r
    return low, high


# ----------------------------------------------------------------------------- helpers
def _scenario(scenario: Scenario | str) -> Scenario:
    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, str):
        return load(scenario)
    raise TypeError(f"DSCEnv: scenario must be a Scenario or a scenario name/path, got "
                    f"{type(scenario).__name__}")


def _sampled(sc: Scenario, Ts: float | None) -> Scenario:
    """The scenario in sampled timing with period ``Ts`` (default: its own, else ``dt``)."""
    s = sc.simulation
    if Ts is None:
        Ts = s.Ts if s.timing == "sampled" and s.Ts is not None else s.dt
    if s.timing == "sampled" and s.Ts == Ts:
        return sc
    return sc.with_(**{"simulation.timing": "sampled", "simulation.Ts": float(Ts)})


def _plain(value: Any) -> Any:
    """Numpy scalars and arrays as Python floats and lists (the scenario schema is strict)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def _draw(rng: np.random.Generator, path: str, spec: Any, current: Any) -> Any:
    """One value of ``randomize``: a draw shaped like the scenario's ``current`` value."""
    if not (isinstance(spec, tuple) and spec and isinstance(spec[0], str)):
        return _plain(spec)
    kind, args = spec[0], spec[1:]
    size = (len(current),) if isinstance(current, list) else None
    if kind == "uniform" and len(args) == 2:
        val = rng.uniform(np.asarray(args[0], float), np.asarray(args[1], float), size=size)
    elif kind == "normal" and len(args) == 2:
        val = rng.normal(np.asarray(args[0], float), np.asarray(args[1], float), size=size)
    elif kind == "choice" and len(args) == 1 and len(args[0]) > 0:
        return _plain(args[0][int(rng.integers(len(args[0])))])
    else:
        raise ValueError(f"DSCEnv randomize[{path!r}]: expected ('uniform', low, high), "
                         f"('normal', mean, std), ('choice', [values]) or a value, got {spec!r}")
    return _plain(val)


# ----------------------------------------------------------------------------- the env
class DSCEnv(gym.Env[np.ndarray, np.ndarray]):
    """A dynsurf scenario as a Gymnasium environment (see the module docstring).

    Parameters
    ----------
    scenario : Scenario or str
        The scenario (or a built-in name / TOML path); P1 (SISO) or P2 (MIMO).
    mode : {"plant", "residual"}
        ``"plant"``: the action is the controller output ``u``; ``"residual"``: the action is
        added to the DSC controller's ``u``.
    Ts : float, optional
        Environment step (sample period), a whole multiple of ``simulation.dt``.  Default: the
        scenario's ``simulation.Ts`` in sampled timing, else ``simulation.dt``.
    reward : callable, optional
        ``reward(signals, action) -> float``, called after every step with the loop's signals
        at the end of the step (:attr:`signals`) and the action as given.  Default
        ``-(Σ_j |e_j| + u_weight·Σ_j u_j²)·Ts``, ``u_j`` the control the chain receives
        (the action in plant mode, ``u_dsc + action`` in residual mode).
    randomize : mapping or callable, optional
        Drawn at every :meth:`reset` with :attr:`np_random`: a mapping from dotted scenario
        paths to ``("uniform", low, high)``, ``("normal", mean, std)``, ``("choice", values)``
        or a fixed value (a list-valued path such as ``plant.x0`` is drawn element-wise;
        ``low``/``high`` may be lists), or a callable ``rng -> overrides``.
    render_mode : None
        No render modes (``metadata["render_modes"]`` is empty).
    u_weight : float, optional
        ``w`` of the default reward (default 1e-3).
    termination_penalty : float, optional
        Subtracted from the reward of a step that terminates (default 0).  The default reward
        is a cost (≤ 0): without a penalty an episode that diverges early collects less cost
        than one that runs to ``t_final``.
    action_bound : float or sequence of float, optional
        Symmetric ``Box`` bound of the action, per input.  Default: :func:`action_bounds` in
        plant mode; in residual mode the largest magnitude of the same bounds, symmetric.
    obs_bound : float, optional
        Bound of the observation ``Box`` and divergence threshold (default
        ``simulation.divergence_bound``, 1e8).

    Attributes
    ----------
    scenario : Scenario
        The scenario of the current episode (sampled timing, randomised values applied; a
        randomised ``plant.x0`` goes to the resets instead, see :attr:`x0`).
    x0 : ndarray
        Plant initial state of the current episode.
    Ts : float
        Environment step.
    observation_names, action_names : list of str
        What each entry of an observation and of an action is.
    status : Status
        How the episode ended (``ok`` while it runs).

    Notes
    -----
    Observation, per subsystem ``j`` (P1: one, names without index): ``y_j, y_dj, ẏ_dj``
    (``ÿ_dj`` where the loop records it), ``e_j = y_j − y_dj``, then the subsystem's plant
    states — float64, in ``±obs_bound``.  An observation entry or a control (what the chain
    receives) beyond the bound or not finite terminates the episode as diverged (checked at
    the end of every step, as the kernel checks its states and signals every ``dt``); the loop
    stopping (P2 outside its prescribed bounds, a refused actuator step, a singular law)
    terminates it with the loop's status.  ``info["status"]`` is ``"ok"`` or that status's
    message, ``info["t"]`` the time.  The terminal observation is clipped into the ``Box``
    (``nan`` to the upper bound).  The episode is truncated at the first step that reaches
    ``simulation.t_final``.  The action space is fixed by the scenario given here: a
    randomised saturation limit does not change it.  Actions outside the ``Box`` are applied
    as given (the chain's saturation limits what reaches the plant); a non-finite action is
    a ``ValueError``.
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, scenario: Scenario | str, mode: Literal["plant", "residual"] = "plant",
                 Ts: float | None = None, reward: RewardFn | None = None,
                 randomize: Randomize | None = None, render_mode: str | None = None, *,
                 u_weight: float = 1e-3, termination_penalty: float = 0.0,
                 action_bound: float | Sequence[float] | None = None,
                 obs_bound: float | None = None) -> None:
        if mode not in ("plant", "residual"):
            raise ValueError(f"DSCEnv: mode must be 'plant' or 'residual', got {mode!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"DSCEnv: no render modes (got render_mode={render_mode!r})")
        if reward is not None and not callable(reward):
            raise TypeError(f"DSCEnv: reward must be callable(signals, action) -> float, got "
                            f"{reward!r}")
        self.render_mode = render_mode
        self.mode = mode
        self._residual = mode == "residual"
        self._reward_fn = reward
        self._w = float(u_weight)
        self._penalty = float(termination_penalty)
        self._base = _sampled(_scenario(scenario), Ts)
        sim = self._base.simulation
        self._bound = float(sim.divergence_bound if obs_bound is None else obs_bound)
        if not self._bound > 0.0:
            raise ValueError(f"DSCEnv: obs_bound must be > 0, got {obs_bound!r}")
        self._randomize = randomize
        if randomize is not None and not callable(randomize):
            data = scenario_dict(self._base)
            self._current_values = {p: get_path(data, p, "DSCEnv randomize")
                                    for p in randomize}
        self._build(self._base)
        self._overrides: dict[str, Any] = {}
        self.Ts = float(self._plant.Ts)
        self._n_sub = int(round(self.Ts / sim.dt))
        self._n_env_steps = -(-sim.n_steps // self._n_sub)  # the first step reaching t_final
        # spaces
        m = len(self.action_names)
        if action_bound is not None:
            hi = np.broadcast_to(np.asarray(action_bound, dtype=np.float64), (m,)).copy()
            if not np.all(hi > 0) or not np.all(np.isfinite(hi)):
                raise ValueError(f"DSCEnv: action_bound must be finite and > 0, got "
                                 f"{action_bound!r}")
            lo = -hi
        else:
            lo, hi = action_bounds(self._base)
            if self._residual:
                hi = np.full(m, float(np.max(np.abs(np.concatenate([lo, hi])))))
                lo = -hi
        self.action_space = spaces.Box(lo, hi, shape=(m,), dtype=np.float64)
        n_obs = len(self.observation_names)
        self.observation_space = spaces.Box(-self._bound, self._bound, shape=(n_obs,),
                                            dtype=np.float64)
        self._u = np.zeros(m)
        self._u_dsc = np.zeros(m)
        self._k = 0
        self._done = True
        self.status = Status()
        self.x0 = np.asarray(self._plant.reset(), dtype=np.float64).copy()

    # ------------------------------------------------------------------ building
    def _build(self, sc: Scenario) -> None:
        """New controller and plant simulator for ``sc`` (packing only: kernels are cached)."""
        self.scenario = sc
        # plant mode too: the controller's reset gives the signals at t0 (y_d, ẏ_d, e) the
        # plant simulator computes only after an advance (and refuses a python plant first)
        self._ctl = Controller(sc)
        self._plant = PlantSimulator(sc)
        names = list(self._plant.signals)
        m = len(self._plant.control_names)
        sfx = [""] if m == 1 and "y" in names else [str(j + 1) for j in range(m)]
        states = self._plant.state_names
        if m == 1:
            groups = [states]
        else:
            heads = sc.plant.subsystem_heads() + [len(states)]
            groups = [states[heads[j]: heads[j + 1]] for j in range(m)]
        obs: list[str] = []
        e_pos: list[int] = []
        for s, group in zip(sfx, groups, strict=True):
            block = [f"y{s}", f"y_d{s}", f"yd_dot{s}"]
            if f"yd_ddot{s}" in names:
                block.append(f"yd_ddot{s}")
            e_pos.append(len(obs) + len(block))
            block.append(f"e{s}")
            obs += block + list(group)
        missing = [n for n in obs if n not in names]
        if missing:
            raise ValueError(f"DSCEnv: the loop of {sc.scenario.name!r} does not record "
                             f"{', '.join(missing)}")
        self.observation_names = obs
        self.action_names = list(self._plant.control_names)
        self._e_pos = e_pos
        self._signals: dict[str, float] = {}

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode at ``t = 0``.

        Parameters
        ----------
        seed : int, optional
            Seeds :attr:`np_random` (the randomisation draws).
        options : dict, optional
            ``{"overrides": {path: value}}`` applied on top of the randomised values, and/or
            ``{"x0": plant_initial_state}``.

        Returns
        -------
        observation : ndarray
        info : dict
            ``t``, ``status`` and ``overrides`` (the scenario values of this episode).

        Raises
        ------
        ControllerStopped
            The loop cannot start (e.g. P2's initial error outside its prescribed bounds).
        """
        super().reset(seed=seed)
        over: dict[str, Any] = {}
        rnd = self._randomize
        if rnd is not None:
            if callable(rnd):
                over.update({k: _plain(v) for k, v in rnd(self.np_random).items()})
            else:
                for path, spec in rnd.items():
                    over[path] = _draw(self.np_random, path, spec, self._current_values[path])
        if options:
            unknown = set(options) - {"overrides", "x0"}
            if unknown:
                raise ValueError(f"DSCEnv.reset: unknown options {sorted(unknown)} (allowed: "
                                 "overrides, x0)")
            over.update({k: _plain(v) for k, v in options.get("overrides", {}).items()})
            if options.get("x0") is not None:
                over["plant.x0"] = _plain(np.asarray(options["x0"], dtype=float))
        episode = dict(over)
        x0 = over.pop("plant.x0", None)  # no rebuild: the resets take it
        if over != self._overrides:
            self._build(self._base.with_(**over) if over else self._base)
            self._overrides = over
        xp = self._plant.reset(0.0, x0)
        self.x0 = np.array(xp, dtype=np.float64)
        self.status = Status()
        self._done = True
        u = self._ctl.reset(0.0, xp)
        if self._residual:
            self._plant.sync(self._ctl)
            self._u_dsc[:] = u
        self._signals = sig = self._ctl.signals
        self._k = 0
        self._done = False
        obs = np.array([sig[n] for n in self.observation_names])
        info: dict[str, Any] = {"t": 0.0, "status": "ok", "overrides": episode}
        if self._residual:
            info["u_dsc"] = self._u_dsc.copy()
        return obs, info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Hold the control for ``Ts`` (plant mode: ``action``; residual: ``u_dsc + action``).

        Returns
        -------
        observation, reward, terminated, truncated, info
            ``info``: ``t`` (the time at the end of the step), ``status`` (``"ok"`` or the
            message of the stop) and, in residual mode, ``u_dsc`` (the controller's next
            control, held by the next step with the next action added).
        """
        if self._done:
            raise RuntimeError("DSCEnv.step: the episode has ended (or never started): call "
                               "reset()")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != self._u.shape:
            a = a.reshape(-1)
            if a.size != self._u.size:
                raise ValueError(f"DSCEnv.step: expected {self._u.size} action values "
                                 f"({', '.join(self.action_names)}), got {action!r:.80}")
        if self._residual:
            u = np.add(self._u_dsc, a, out=self._u)
        else:
            u = a
        plant = self._plant
        self._k += 1
        stop: Status | None = None
        xp = None
        try:
            xp = plant.advance(u)
        except ControllerStopped as err:
            stop = err.status
        except ValueError:
            if np.isfinite(a).all():  # finite action, non-finite u_dsc + action
                stop = Status(code=DIVERGED, time=plant.time, where="control", value=math.nan)
            else:
                raise ValueError(f"DSCEnv.step: the action must be finite, got "
                                 f"{action!r:.80}") from None
        self._signals = sig = plant.signals
        vals = [sig[n] for n in self.observation_names]
        t = plant.time
        b = self._bound
        uu = u.tolist()
        if stop is None:  # as the kernel's check of states and signals (the control included)
            for i, v in enumerate(vals):
                if not -b <= v <= b:
                    stop = Status(code=DIVERGED, time=t,
                                  where=f"observation {self.observation_names[i]!r}", value=v)
                    break
            else:
                for i, v in enumerate(uu):
                    if not -b <= v <= b:
                        stop = Status(code=DIVERGED, time=t,
                                      where=f"control {self.action_names[i]!r}", value=v)
                        break
        truncated = self._k >= self._n_env_steps
        if stop is None and self._residual:
            try:
                self._u_dsc[:] = self._ctl.step(t, xp)
            except ControllerStopped as err:
                stop = err.status
            else:
                if not np.isfinite(self._u_dsc).all():
                    stop = Status(code=DIVERGED, time=t, where="controller output",
                                  value=math.nan)
        terminated = stop is not None
        if stop is not None:
            self.status = stop
            obs = np.clip(np.nan_to_num(np.array(vals), nan=b, posinf=b, neginf=-b), -b, b)
            truncated = False
        else:
            obs = np.array(vals)
        if self._reward_fn is not None:
            reward = float(self._reward_fn(sig, a))
        else:
            err_sum = 0.0
            for i in self._e_pos:
                err_sum += abs(obs[i])
            reward = -(err_sum + self._w * sum(x * x for x in uu)) * self.Ts
            if not math.isfinite(reward):
                reward = -self._bound * self.Ts
        info: dict[str, Any] = {"t": t, "status": "ok"}
        if stop is not None:
            reward -= self._penalty
            info["status"] = stop.message
        if self._residual:
            info["u_dsc"] = self._u_dsc.copy()
        self._done = terminated or truncated
        return obs, reward, terminated, truncated, info

    def render(self) -> None:
        """No render modes: returns ``None``."""
        return None

    # ------------------------------------------------------------------ extras
    @property
    def signals(self) -> dict[str, float]:
        """The loop's named signals at the end of the last step (at ``t = 0`` after a reset).

        The plant side (``y``, ``y_d``, ``yd_dot``, ``e``, ``u``, ``v``, the plant states; P2
        per subsystem with ``rho``, ``margin``, …) is the environment's; the controller
        states' signals are meaningless in plant mode (the residual mode's controller has its
        own: :attr:`controller`).
        """
        return dict(self._signals)

    @property
    def controller(self) -> Controller:
        """The DSC controller (stepped in residual mode; in plant mode only reset)."""
        return self._ctl

    @property
    def plant(self) -> PlantSimulator:
        """The plant and actuator chain."""
        return self._plant

    def __repr__(self) -> str:
        return (f"DSCEnv({self._base.scenario.name!r}, mode={self.mode!r}, Ts={self.Ts:g}, "
                f"actions {self.action_names}, {len(self.observation_names)} observations)")


if ENV_ID not in gym.envs.registry:
    gym.register(id=ENV_ID, entry_point="dynsurf.envs:DSCEnv")
