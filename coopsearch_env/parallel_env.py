"""The PettingZoo ParallelEnv: a thin adapter over the Rust ``_core.Simulator``."""

from __future__ import annotations

import json
import math
import threading
from collections.abc import Mapping
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray
from pettingzoo import ParallelEnv
from pettingzoo.utils.wrappers import BaseParallelWrapper

from coopsearch_env import _core
from coopsearch_env.actions import ActionStacker
from coopsearch_env.config import CoopSearchConfig
from coopsearch_env.observation import ObservationLayout
from coopsearch_env.rendering import HumanRenderer
from coopsearch_env.seeding import next_seed

__all__ = ["BUSY_MESSAGE", "CoopSearchParallelEnv", "FlatInfos"]

#: What ``step`` returns: observations, rewards, terminations, truncations, infos per agent.
StepResult = tuple[
    dict[str, NDArray[np.float32]],
    dict[str, float],
    dict[str, bool],
    dict[str, bool],
    dict[str, dict[str, Any]],
]

#: What a call made while another thread is inside the same environment raises: the core's
#: message (``_core.Simulator`` refuses such a call with it too).
BUSY_MESSAGE: str = _core.BUSY_MESSAGE


class _Exclusive:
    """One thread at a time inside an environment's calls; a call from another thread is
    refused at once with :data:`BUSY_MESSAGE` (never queued, never mixed). Reentrant, so that
    a call may make another (``step`` renders in ``"human"`` mode).

    The core's own lock (the binding's ``try_lock``) covers one core call at a time. This one
    covers what lies between and around them, which the core cannot see:

    - the Python state of the environment: ``agents`` (filled by ``reset``, emptied by the
      ``step`` that ends the episode), ``_started``, ``_seed_rng`` and ``_last_seed``
      (``reset``) and ``_renderer`` (the ``"human"`` window: ``render``, ``close``);
    - calls that make several core calls that must see one state: ``reset`` (reset, then
      observations), ``step`` (the action check and step, then observations, the end flags,
      the metrics and in ``"human"`` mode the frame), ``last_plans`` (one call per agent) and
      pickling (the Python state with the core's bytes).

    ``state``, ``prior``, ``obstacles`` and ``render`` take it too, so that the rule is one:
    while a thread is inside any call, every other call is refused (``tests/test_threads.py``).
    ``gym_env.CoopSearchEnv`` has one of its own for its own state.
    """

    __slots__ = ("_lock",)

    def __init__(self) -> None:
        self._lock = threading.RLock()

    def __enter__(self) -> None:
        if not self._lock.acquire(False):  # never wait
            raise RuntimeError(BUSY_MESSAGE)

    def __exit__(self, *exc: object) -> None:
        self._lock.release()


def _episode_metrics(metrics: Mapping[str, float]) -> dict[str, float | None]:
    """The core's metrics with NaN ("undefined", e.g. no target detected) as ``None``.

    NaN never equals itself, so infos holding it would make equal episodes look different to
    every equality-based checker (PettingZoo's seed tests, Gymnasium's ``data_equivalence``).
    """
    return {k: (None if v != v else v) for k, v in metrics.items()}


class CoopSearchParallelEnv(ParallelEnv[str, NDArray[np.float32], Any]):  # type: ignore[misc]
    """Cooperative target search by car-like agents that do not communicate.

    ## Description

    ``n`` homogeneous agents with kinematic-car dynamics search a ``width x height`` rectangle
    (default 150 m x 100 m, walls at its edge, optional circular and convex-polygon obstacles)
    for ``m`` static targets whose positions they do not know. A cell of the ``nx x ny`` grid is
    scanned when its centre comes within ``sensor_radius`` of an agent; its uncertainty then
    drops to 0 and grows back as ``1 - exp(-(t - t_scan) / tau)``. Each agent keeps its own
    uncertainty map built from its own scans only (``map_sharing="none"``, the paper), or also
    from the neighbours it perceives (``"perceived"``), or from everything (``"global"``).
    Agents perceive neighbours within ``neighbor_radius`` as noisy estimates (standard
    deviation ``sigma``) and exchange nothing. The stepping is done by a Rust core;
    integration over a step is exact (closed-form arcs).

    From Bera, Bardhan and Suresh, "An Integrated Decision and Control Theoretic Solution to
    Multi-Agent Co-Operative Search Problems".

    ## Action Space

    Per agent, by ``action_mode``:

    * ``"hybrid"`` (default): ``Box(-1, 1, (3,), float32)``. ``a[0]``, ``a[1]`` as in
      ``"control"``; ``a[2] > 0`` means "use the IDC planner" (``a[0]``, ``a[1]`` are then
      ignored). A flat Box that SB3, RLlib, TorchRL and BenchMARL all take as it is.
    * ``"control"``: ``Box(-1, 1, (2,), float32)``. ``a[0]`` maps linearly to the speed
      ``v = v_min + (a[0] + 1) / 2 * (v_max - v_min)``, ``a[1]`` to the steering angle
      ``phi = a[1] * phi_max``.
    * ``"discrete"``: ``Discrete(12)``: 0-10 the fixed primitives of
      :data:`coopsearch_env.actions.CONTROL_PRIMITIVES` (0 = stop, then speeds
      ``{0.5, 1} * v_max`` times steering ``{-1, -0.5, 0, 0.5, 1} * phi_max``), 11 the IDC
      planner.

    An agent on the planner follows the paper's IDC plan (a kinodynamic RRT over its own map,
    scored against the guessed branches of the neighbours it perceives), replanned every
    ``replan_every`` steps; it has exactly the dynamics, sensing and reward of any other agent.

    The core decodes the actions and refuses a bad one before anything moves, naming the agent
    and the allowed values: NaN/inf are always rejected, out-of-range values are rejected unless
    ``clip_actions=True`` (then clipped; a discrete index out of range is always rejected:
    clipping is for ``Box`` actions).

    ## Observation Space

    Per agent, ``Box(low, high, (obs_dim,), float32)`` with the bounds the core reports. Its
    parts (split with :meth:`split_observation`):

    | part        | shape       | content                                                    |
    |-------------|-------------|------------------------------------------------------------|
    | own_pose    | (6,)        | own pose, normalised                                       |
    | own_map     | (ny, nx)    | own uncertainty map ``U_i``                                |
    | neighbors   | (K, 6)      | ``K = obs_neighbors`` nearest perceived neighbours,        |
    |             |             | relative, with a presence flag                             |
    | targets     | (m, 4)      | the targets as known to the agent                          |
    | time_left   | (1,)        | share of the episode left                                  |

    ``state()`` / ``state_space``: the global state (ground-truth map, all poses, targets) for
    centralised critics.

    ## Rewards

    Per agent and step: ``reward_uncertainty`` times the uncertainty the agent removed (the sum
    of ``eta`` over the cells it scanned just before the scan, divided by the number of cells;
    a cell scanned by several agents in the same step is shared), plus ``reward_target`` times
    the target strength it removed, minus ``penalty_agent_collision`` per new agent-agent
    contact and ``penalty_obstacle_collision`` per wall/obstacle hit. ``reward_mode="team"``
    gives every agent the team's sum. The terms are reported in ``infos``.

    ## Starting State

    ``spawn="random"``: seeded random free poses at least ``spawn_spacing`` apart;
    ``"edge"``: from a launch edge; ``"explicit"``: ``start_poses``. Targets at seeded random
    free positions. ``reset(seed=...)`` alone determines everything random.

    ## Episode End

    Truncation after ``max_steps`` steps (default 400). Termination only with
    ``terminate_on_all_detected=True``, once every target has been detected. After the last
    step ``agents`` is empty and ``infos[agent]["episode"]`` holds the episode metrics
    (``core.metrics()``, with undefined values such as the mean time to first detection when
    nothing was detected given as ``None`` instead of NaN).

    ## Info

    ``reward_uncertainty``, ``reward_target``, ``penalty_agent_collision``,
    ``penalty_obstacle_collision`` (the weighted reward terms, penalties negative),
    ``agent_collisions`` (new agent-agent contacts this step), ``obstacle_collisions`` (1 when
    the agent's arc ran into a wall or obstacle this step),
    ``detected_targets`` (indices of the targets this agent detected this step) and
    ``used_planner`` (whether the IDC planner produced this agent's control). On the last step
    also ``episode``, the metric summary (see Episode End).

    ``reset()`` returns empty infos: nothing has happened yet, and SuperSuit's vector env lays
    the reset infos over the last step's infos (reset infos holding the terms as zeros would
    overwrite that step's terms and ``used_planner``).

    TorchRL: its ``PettingZooWrapper`` builds its info spec from the reset infos and then
    writes every key of every step into that spec, so it needs the same keys with fixed shapes
    from reset to the last step; with empty reset infos it drops the infos, and a list
    (``detected_targets``) or the last step's ``episode`` dict cannot go into a tensor. Wrap
    the environment in :class:`FlatInfos` for it: numbers only, the same keys at reset (zeros)
    and at every step, the episode metrics included. The batched TorchRL env of
    :mod:`coopsearch_env.vector` carries them as well.

    ## Threads

    Use one environment per thread. A call (``step``, ``reset``, ``render``, ``state``,
    ``last_plans``, ``close``, pickling) made while another thread is inside one of them raises
    ``RuntimeError`` at once; the two are never interleaved. ``core`` is not guarded.

    ## Arguments

    ``CoopSearchParallelEnv(config=None, **kwargs)``: every field of
    :class:`coopsearch_env.CoopSearchConfig` as a keyword (``n_agents``, ``sigma``,
    ``map_sharing``, ``action_mode``, ``preset``, ``render_mode``, ...), or a config object
    plus overrides. ``max_cycles`` is accepted as an alias of ``max_steps``.

    ## Version History

    * v0: initial version (``action_mode`` "hybrid", "control" and "discrete").
    """

    metadata: dict[str, Any] = {  # noqa: RUF012 - per instance (render_fps), as in the base
        "name": "coopsearch_v0",
        "render_modes": ["rgb_array", "human"],
        "render_fps": 2,  # 1 / dt for the default dt = 0.5 s; instances use their own dt
        "is_parallelizable": True,
    }

    def __init__(self, config: CoopSearchConfig | None = None, **kwargs: Any) -> None:
        if config is None:
            config = CoopSearchConfig.from_kwargs(**kwargs)
        elif not isinstance(config, CoopSearchConfig):
            raise TypeError(
                f"config must be a CoopSearchConfig or None, not {type(config).__name__}"
            )
        elif kwargs:
            config = config.replace(**kwargs)
        self.config = config
        self.render_mode = config.render_mode
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / config.dt}
        self._sim = _core.Simulator(config.to_core_json())
        self._build()
        self.agents: list[str] = []
        self._started = False
        self._seed_rng: np.random.Generator | None = None
        self._last_seed: int | None = None
        self._renderer: HumanRenderer | None = None
        if self.render_mode == "human":
            # where no window can open (a headless machine, no pygame) the env still works,
            # as the checkers that make it in every listed mode need: it warns once, here,
            # and shows nothing
            self._renderer = self._human_renderer()
            self._renderer.check()
        self._exclusive = _Exclusive()

    def _build(self) -> None:
        """Everything derived from the config and the simulator's sizes."""
        cfg = self.config
        sim = self._sim
        n = int(sim.n_agents)
        self.possible_agents: list[str] = [f"agent_{i}" for i in range(n)]
        self._agent_set = frozenset(self.possible_agents)
        # the core decodes the actions; the stacker only makes one array of the dict's values
        self._actions = ActionStacker(n, sim.action_space_spec, sim.action_expected)
        low, high = sim.obs_bounds()
        self.observation_spaces = {
            a: spaces.Box(np.asarray(low), np.asarray(high), dtype=np.float32)
            for a in self.possible_agents
        }
        self.action_spaces = {a: self._actions.make_space() for a in self.possible_agents}
        s_low, s_high = sim.state_bounds()
        self.state_space = spaces.Box(np.asarray(s_low), np.asarray(s_high), dtype=np.float32)
        self.obs_layout = ObservationLayout.from_core(sim.obs_layout(), cfg.grid)
        self.state_layout: list[tuple[str, int, int]] = list(sim.state_layout())

    # ------------------------------------------------------------------------------ spaces
    def observation_space(self, agent: str) -> spaces.Box:
        try:
            return self.observation_spaces[agent]
        except (KeyError, TypeError):
            raise KeyError(self._unknown_agent(agent)) from None

    def action_space(self, agent: str) -> spaces.Space[Any]:
        try:
            return self.action_spaces[agent]
        except (KeyError, TypeError):
            raise KeyError(self._unknown_agent(agent)) from None

    def _unknown_agent(self, agent: object) -> str:
        return f"unknown agent {agent!r}; agents are {', '.join(self.possible_agents)}"

    # ------------------------------------------------------------------------------ reset
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[np.float32]], dict[str, dict[str, Any]]]:
        """Start an episode. ``options`` is accepted for API compatibility and ignored."""
        with self._exclusive:
            return self._reset(seed, options)

    def _reset(
        self, seed: int | None, options: dict[str, Any] | None
    ) -> tuple[dict[str, NDArray[np.float32]], dict[str, dict[str, Any]]]:
        if options is not None and not isinstance(options, Mapping):
            raise TypeError(f"options must be a dict or None, not {type(options).__name__}")
        core_seed, seed_rng = self._next_seed(seed)
        self._sim.reset(core_seed)
        self._seed_rng = seed_rng
        self._last_seed = core_seed
        self._started = True
        self.agents = self.possible_agents[:]
        observations = dict(zip(self.agents, self._sim.observations(), strict=True))
        # empty: wrappers such as SuperSuit's vector env lay the reset infos over the last
        # step's, which zeros would overwrite (FlatInfos gives them a step's keys)
        infos: dict[str, dict[str, Any]] = {a: {} for a in self.agents}
        if self.render_mode == "human":
            self._render()
        return observations, infos

    def _next_seed(self, seed: object) -> tuple[int, np.random.Generator]:
        """The core seed of this reset and the generator that draws the next unseeded one."""
        return next_seed(seed, self._seed_rng)

    @property
    def last_seed(self) -> int | None:
        """The seed the core was reset with last (drawn when ``reset(seed=None)``)."""
        return self._last_seed

    # ------------------------------------------------------------------------------ step
    def step(self, actions: dict[str, Any]) -> StepResult:
        with self._exclusive:
            return self._step(actions)

    def _step(self, actions: dict[str, Any]) -> StepResult:
        agents = self.agents
        if not agents:
            if not self._started:
                raise RuntimeError("step() called before reset(); call reset(seed=...) first")
            raise RuntimeError(
                "step() called after the episode ended (env.agents is empty); call reset() "
                "to start a new episode"
            )
        if not isinstance(actions, Mapping):
            raise ValueError(
                f"actions must be a dict from agent name to action, not "
                f"{type(actions).__name__}; agents: {', '.join(agents)}"
            )
        if actions.keys() != self._agent_set:
            self._raise_bad_keys(actions)
        sim = self._sim
        stacked = self._actions.stack(agents, [actions[a] for a in agents], sim.check_actions)
        rewards, terms, agent_hits, obstacle_hits, detections, planned = sim.step(stacked)

        observations = dict(zip(agents, self._sim.observations(), strict=True))
        reward_dict = dict(zip(agents, rewards.tolist(), strict=True))
        per_agent_targets: list[list[int]] = [[] for _ in agents]
        if len(detections):
            for agent_index, target_index in detections.tolist():
                per_agent_targets[agent_index].append(target_index)
        infos = {
            name: {
                "reward_uncertainty": t[0],
                "reward_target": t[1],
                "penalty_agent_collision": t[2],
                "penalty_obstacle_collision": t[3],
                "agent_collisions": ac,
                "obstacle_collisions": oc,
                "detected_targets": dt,
                "used_planner": up,
            }
            for name, t, ac, oc, dt, up in zip(
                agents,
                terms.tolist(),
                agent_hits.tolist(),
                obstacle_hits.tolist(),
                per_agent_targets,
                planned.tolist(),
                strict=True,
            )
        }
        terminated = sim.is_terminated
        truncated = sim.is_truncated
        if terminated or truncated:
            metrics = _episode_metrics(sim.metrics())
            for info in infos.values():
                info["episode"] = dict(metrics)
            self.agents = []
        terminations = dict.fromkeys(agents, terminated)
        truncations = dict.fromkeys(agents, truncated)
        if self.render_mode == "human":
            self._render()
        return observations, reward_dict, terminations, truncations, infos

    def _check_action(self, agent: str, value: Any) -> None:
        """Refuse ``value`` as ``agent``'s action as ``step`` would, without stepping."""
        index = self.possible_agents.index(agent)
        self._actions.check_one(index, agent, value, self._sim.check_actions)

    def _raise_bad_keys(self, actions: Mapping[Any, Any]) -> None:
        missing = [a for a in self.agents if a not in actions]
        unknown = [k for k in actions if k not in self._agent_set]
        problems = []
        if missing:
            problems.append(f"missing actions for {', '.join(map(repr, missing))}")
        if unknown:
            problems.append(f"unknown agent keys {', '.join(map(repr, unknown))}")
        raise ValueError(
            "; ".join(problems)
            + f". step() needs exactly one action per agent: {', '.join(self.agents)}"
        )

    # ------------------------------------------------------------------------------ views
    def state(self) -> NDArray[np.float32]:
        with self._exclusive:
            self._require_reset("state()")
            return self._sim.state()

    def prior(self) -> NDArray[np.float64]:
        """The episode's prior map, float64 ``(ny, nx)``: the probability of a target in each
        cell (row 0 at the bottom, summing to 1), known to every agent from the start. With
        ``hotspot_clusters > 0`` it is the targets' cluster mixture integrated over each
        cell; otherwise it is flat. ``obs_prior=True`` puts it in observations and state."""
        with self._exclusive:
            self._require_reset("prior()")
            return self._sim.prior()

    def last_plans(self) -> dict[str, dict[str, Any] | None]:
        """The latest IDC decision of every agent (``None`` before it used the planner).

        Each plan is a dict: ``chosen`` (float64 ``(k + 1, 3)``: ``x, y, theta`` at every step
        of the chosen branch, the start included), ``controls`` (``(k, 2)``: ``v, phi`` per
        step), ``candidates`` and ``guesses`` (lists of ``(*, 3)`` arrays: the ``d`` candidate
        branches and the guessed trajectory of each perceived neighbour), ``scores`` (the
        score of each candidate), ``chosen_index``, ``evaluations`` (candidate-versus-guess
        cost evaluations) and ``nodes_expanded``.
        """
        with self._exclusive:
            self._require_reset("last_plans()")
            return {name: self._sim.last_plan(i) for i, name in enumerate(self.possible_agents)}

    def split_observation(self, obs: NDArray[Any]) -> dict[str, NDArray[Any]]:
        """Named parts of an observation (views), see :mod:`coopsearch_env.observation`."""
        return self.obs_layout.split(obs)

    def obstacles(self) -> list[dict[str, Any]]:
        """The episode's obstacles, in the format of ``config.obstacles`` (``{"type":
        "circle", "center": [x, y], "radius": r}``, ``{"type": "rect", "min": [x0, y0], "max":
        [x1, y1]}``, ``{"type": "polygon", "vertices": [[x, y], ...]}``): the config's own,
        followed by those generated for this episode with ``clutter_count`` (the ``cluttered``
        preset), which ``reset(seed=...)`` alone determines."""
        with self._exclusive:
            self._require_reset("obstacles()")
            return list(self._sim.obstacles())

    @property
    def core(self) -> _core.Simulator:
        """The native simulator (metrics, time series, poses, maps). Do not step it directly;
        its calls are not guarded against other threads (use one environment per thread)."""
        return self._sim

    def _require_reset(self, what: str) -> None:
        if not self._started:
            raise RuntimeError(f"{what} called before reset(); call reset(seed=...) first")

    # ------------------------------------------------------------------------------ render
    def render(self) -> NDArray[np.uint8] | None:
        with self._exclusive:
            return self._render()

    def _render(self) -> NDArray[np.uint8] | None:
        if self.render_mode is None:
            gymnasium.logger.warn(
                "render() called without a render_mode; make the env with "
                "render_mode='rgb_array' or 'human'"
            )
            return None
        self._require_reset("render()")
        frame = self._sim.render_rgb()
        if self.render_mode == "rgb_array":
            return frame
        if self._renderer is None:  # after close() or unpickling
            self._renderer = self._human_renderer()
        self._renderer.show(frame)
        return None

    def _human_renderer(self) -> HumanRenderer:
        return HumanRenderer(self.metadata["render_fps"], caption="coopsearch")

    def close(self) -> None:
        with self._exclusive:
            if self._renderer is not None:
                self._renderer.close()
                self._renderer = None

    # ------------------------------------------------------------------------------ pickle
    def __getstate__(self) -> dict[str, Any]:
        with self._exclusive:
            state = self.__dict__.copy()
            sim = state.pop("_sim")
            del state["_exclusive"]  # locks do not pickle; a copy gets its own
            state["_sim_bytes"] = sim.to_bytes() if sim.is_reset else None
            state["_renderer"] = None  # windows do not travel; a copy opens its own
            return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        if not isinstance(state, dict) or not {"_sim_bytes", "config", "agents"} <= state.keys():
            raise ValueError("not the pickled state of a CoopSearchParallelEnv")
        state = dict(state)
        sim_bytes = state.pop("_sim_bytes")
        config = state["config"]
        if not isinstance(config, CoopSearchConfig):
            raise ValueError(
                f"the pickled environment's config is a {type(config).__name__}, not a "
                "CoopSearchConfig"
            )
        if sim_bytes is None:
            sim = _core.Simulator(config.to_core_json())
        else:
            sim = _core.Simulator.from_bytes(sim_bytes)
            _check_same_config(json.loads(sim.config_json()), json.loads(config.to_core_json()))
        agents = state["agents"]
        possible = [f"agent_{i}" for i in range(sim.n_agents)]
        running = sim.is_reset and not (sim.is_truncated or sim.is_terminated)
        if agents != (possible if running else []) or state.get("possible_agents") != possible:
            raise ValueError(
                f"the pickled environment's agents ({agents!r}) do not match its simulator "
                f"({sim.n_agents} agents, {'mid-episode' if running else 'no episode running'})"
            )
        self.__dict__.update(state)
        self._sim = sim
        self._exclusive = _Exclusive()


def _check_same_config(core: Mapping[str, Any], python: Mapping[str, Any]) -> None:
    """Refuse a pickled simulator whose config is not the environment's (a tampered or mixed
    up pickle would otherwise load and fail later, far from the cause)."""
    if core == python:
        return
    differ = [k for k in sorted(set(core) | set(python)) if core.get(k) != python.get(k)]
    shown = "; ".join(
        f"{k}: {core.get(k)!r} in the simulator, {python.get(k)!r} in the config"
        for k in differ[:4]
    )
    more = f" (and {len(differ) - 4} more)" if len(differ) > 4 else ""
    raise ValueError(
        f"the pickled simulator was made with another config than the environment's: "
        f"{shown}{more}; refusing to load an inconsistent state"
    )


#: The per-step info keys :class:`FlatInfos` passes on as they are (all numbers).
_SCALAR_INFO_KEYS: tuple[str, ...] = (
    "reward_uncertainty",
    "reward_target",
    "penalty_agent_collision",
    "penalty_obstacle_collision",
    "agent_collisions",
    "obstacle_collisions",
    "used_planner",
)


class FlatInfos(BaseParallelWrapper):  # type: ignore[misc]
    """The environment with flat infos of fixed layout, for tensor libraries: from reset to
    the last step every agent's info has the same keys, each a number.

    That is what TorchRL's ``PettingZooWrapper`` needs (it builds its info spec from the reset
    infos, then writes every step's infos into it)::

        from torchrl.envs import PettingZooWrapper
        env = PettingZooWrapper(FlatInfos(coopsearch_env.parallel_env(...)))

    Keys: the reward terms ``reward_uncertainty``, ``reward_target``,
    ``penalty_agent_collision``, ``penalty_obstacle_collision`` (float; ``0.0`` at reset), the
    counts ``agent_collisions``, ``obstacle_collisions`` and ``detected_targets`` (int: how many
    targets the agent detected in the step; the indices are in the unwrapped infos),
    ``used_planner`` (bool), and ``episode_<metric>`` for each metric of ``core.metrics()``
    (float: the episode's value on its last step, NaN on every other step and where the metric
    is undefined, e.g. no target detected).

    Not for SuperSuit's vector env, which lays the reset infos over the last step's (the zeros
    of the next episode's reset would hide the last step's terms): the plain environment's
    infos suit it.
    """

    def __init__(self, env: CoopSearchParallelEnv) -> None:
        if not isinstance(getattr(env, "unwrapped", None), CoopSearchParallelEnv):
            raise TypeError(
                f"FlatInfos wraps a coopsearch_env parallel environment, not {type(env).__name__}"
            )
        super().__init__(env)
        self.metric_names: tuple[str, ...] = tuple(env.unwrapped.core.metrics())
        self._no_episode = {f"episode_{name}": math.nan for name in self.metric_names}
        # a step's layout with nothing in it: the terms and counts zero, no planner, no episode
        self._at_reset: dict[str, Any] = {
            "reward_uncertainty": 0.0,
            "reward_target": 0.0,
            "penalty_agent_collision": 0.0,
            "penalty_obstacle_collision": 0.0,
            "agent_collisions": 0,
            "obstacle_collisions": 0,
            "used_planner": False,
            "detected_targets": 0,
            **self._no_episode,
        }

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[np.float32]], dict[str, dict[str, Any]]]:
        observations, infos = self.env.reset(seed=seed, options=options)
        return observations, {agent: {**self._at_reset} for agent in infos}

    def step(self, actions: dict[str, Any]) -> StepResult:
        observations, rewards, terminations, truncations, infos = self.env.step(actions)
        flat = {agent: self._flat(info) for agent, info in infos.items()}
        return observations, rewards, terminations, truncations, flat

    def _flat(self, info: Mapping[str, Any]) -> dict[str, Any]:
        out = {key: info[key] for key in _SCALAR_INFO_KEYS}
        out["detected_targets"] = len(info["detected_targets"])
        episode = info.get("episode")
        if episode is None:
            out.update(self._no_episode)
        else:
            for name in self.metric_names:
                value = episode[name]
                out[f"episode_{name}"] = math.nan if value is None else float(value)
        return out
