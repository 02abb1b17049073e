"""Scripted policies sharing one small protocol.

A policy maps the observations of the agents it controls to their actions, in the env's action
space, whatever the ``action_mode``; it is reset (and reseeded) at the start of each episode.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from coopsearch_env import _core
from coopsearch_env.actions import CONTROL_PRIMITIVES, PLANNER_ACTION
from coopsearch_env.seeding import check_policy_seed

__all__ = [
    "BUILTIN_POLICIES",
    "GreedyPolicy",
    "IdcPolicy",
    "LawnmowerPolicy",
    "Policy",
    "RandomSearchPolicy",
    "make_policy",
]

SeedLike = int | np.random.SeedSequence | None


@runtime_checkable
class Policy(Protocol):
    """What every policy of this package offers."""

    def reset(self, seed: SeedLike = None) -> None:
        """Forget the episode's internal state; reseed when ``seed`` is given."""

    def __call__(self, observations: Mapping[str, Any]) -> dict[str, Any]:
        """Actions for the agents in ``observations`` (one per key)."""


class _EnvLike(Protocol):
    possible_agents: list[str]

    def action_space(self, agent: str) -> spaces.Space[Any]: ...


def _driven_agents(env: _EnvLike, agents: Sequence[str] | None) -> list[str]:
    """The agents a policy drives: ``agents``, checked against the env, or all of them."""
    names = list(env.possible_agents if agents is None else agents)
    unknown = [a for a in names if a not in env.possible_agents]
    if unknown:
        raise ValueError(f"unknown agents {unknown}; agents are {', '.join(env.possible_agents)}")
    return names


class IdcPolicy:
    """Every agent it drives on the paper's IDC planner, which runs inside the Rust core.

    Its actions say "use the planner": ``[0, 0, 1]`` in ``"hybrid"`` mode, the planner index
    :data:`~coopsearch_env.actions.PLANNER_ACTION` in ``"discrete"`` mode. The planning itself
    (and its randomness, seeded by the env's ``reset(seed=...)``) happens in the env.

    Args:
        env: the environment (``"hybrid"`` or ``"discrete"`` action mode).
        agents: the agents this policy drives (default: all of them).
        variant: ``"tuned"`` or ``"paper"`` to insist that the env's planner is that
            variant (its config's ``planner_variant``), so that results are never credited
            to the wrong planner; ``None`` (default) drives whichever the env has.
    """

    def __init__(
        self,
        env: _EnvLike,
        *,
        agents: Sequence[str] | None = None,
        variant: str | None = None,
    ) -> None:
        if variant is not None:
            config = getattr(getattr(env, "unwrapped", env), "config", None)
            has = getattr(config, "planner_variant", None)
            if has != variant:
                raise ValueError(
                    f"this IDC policy is the {variant!r} planner, but the env's planner_variant "
                    f"is {has!r}; make the env with planner_variant={variant!r} "
                    "(coopsearch_env.classical.policy_config gives the fields)"
                )
        self.agents = names = _driven_agents(env, agents)
        self._actions: dict[str, Any] = {}
        for agent in names:
            space = env.action_space(agent)
            if isinstance(space, spaces.Box) and space.shape == (3,):
                self._actions[agent] = np.array([0.0, 0.0, 1.0], dtype=space.dtype)
            elif isinstance(space, spaces.Discrete) and int(space.n) == PLANNER_ACTION + 1:
                self._actions[agent] = PLANNER_ACTION
            else:
                raise ValueError(
                    f"action space of {agent!r} is {space}; IdcPolicy needs "
                    "action_mode='hybrid' or 'discrete' (the modes with a planner action)"
                )

    def reset(self, seed: SeedLike = None) -> None:
        """Nothing to forget: the planner's state and randomness live in the env (``seed`` is
        only checked, by the rule every policy follows)."""
        check_policy_seed(seed)

    def __call__(self, observations: Mapping[str, Any]) -> dict[str, Any]:
        actions: dict[str, Any] = {}
        for agent in observations:
            if agent not in self._actions:
                raise ValueError(
                    f"IdcPolicy does not drive {agent!r}; it drives {', '.join(self.agents)}"
                )
            action = self._actions[agent]
            actions[agent] = action.copy() if isinstance(action, np.ndarray) else action
        return actions


class RandomSearchPolicy:
    """The paper's random search "modified to include the dynamics", run in the Rust core.

    Each agent draws a random action (uniform over the action space; in ``"discrete"`` mode a
    uniform primitive of :data:`~coopsearch_env.actions.CONTROL_PRIMITIVES`) and holds it for a
    random number of steps, uniform in ``hold_steps = (low, high)`` inclusive (default 2..20),
    then draws again. Agents are independent, each with its own random stream derived from the
    policy's seed; everything is seeded.

    With ``collision_aware`` (default) a decision uses the core's collision checks (the car's
    exact arcs, stepped as the env steps them, and the planner's edge check) on the agent's
    observed pose. A pose is *live* when the car can circle there at full lock without
    touching anything. A decision takes, in order:

    1. the first of up to ``attempts`` random (action, hold) draws whose arc stays free for
       the hold and then ``lookahead`` metres more, and whose end pose is live;
    2. else the first of those draws, then of the escapes (full lock left, full lock right,
       straight ahead, at top speed, held ``low`` steps), that is free for its hold and ends
       live. From a live pose one always is (its free turning circle keeps it live), so an
       agent never drives into a pose it cannot leave: a kinematic car cannot reverse, and one
       facing a wall closer than it can turn away from would stay there for the episode;
    3. when no free draw exists because the agent is not live itself (a start pose, say): the
       draw or escape that stays free for the most whole steps, its hold cut to them;
    4. when not one step of any is free (nose against a wall): the slowest straight control
       for one step, then a new decision; at ``v_min = 0`` (the default) the car waits
       instead of pressing into the wall.

    Args:
        env: the environment (``possible_agents`` and ``action_space(agent)``: a Box of shape
            ``(2,)`` or ``(3,)``, speed, steering and the planner flag, or a Discrete; with
            ``collision_aware`` also ``config`` and ``core``, as the coopsearch ParallelEnv).
        agents: the agents this policy drives (default: all of them).
        hold_steps: inclusive range of the number of steps a control is held.
        seed: seed of the policy's streams (an int in ``[0, 2**64)``, a numpy
            ``SeedSequence``, or ``None``: OS entropy until :meth:`reset` gets a seed).
        collision_aware: check draws with the collision checks (see above).
        attempts: draws tried per decision with ``collision_aware``.
        lookahead: metres an accepted arc must stay free after its hold (default: twice the
            tightest turning radius ``wheelbase / tan(phi_max)``).
    """

    def __init__(
        self,
        env: _EnvLike,
        *,
        agents: Sequence[str] | None = None,
        hold_steps: tuple[int, int] = (2, 20),
        seed: SeedLike = None,
        collision_aware: bool = True,
        attempts: int = 8,
        lookahead: float | None = None,
    ) -> None:
        low, high = hold_steps
        if (
            isinstance(low, bool)
            or isinstance(high, bool)
            or not isinstance(low, (int, np.integer))
            or not isinstance(high, (int, np.integer))
            or not 1 <= low <= high
        ):
            raise ValueError(f"hold_steps={hold_steps!r} must be two ints with 1 <= low <= high")
        if (
            isinstance(attempts, bool)
            or not isinstance(attempts, (int, np.integer))
            or attempts < 1
        ):
            raise ValueError(f"attempts={attempts!r} must be an int >= 1")
        if lookahead is not None and not (
            isinstance(lookahead, (int, float, np.integer, np.floating))
            and not isinstance(lookahead, bool)
            and 0 <= lookahead < float("inf")
        ):
            raise ValueError(f"lookahead={lookahead!r} must be None or a finite number >= 0")
        self.hold_steps = (int(low), int(high))
        self.agents = _driven_agents(env, agents)
        space = _common_space(type(self).__name__, env, self.agents)
        mode = _action_mode(type(self).__name__, space)
        config_json = None
        if collision_aware:
            unwrapped = getattr(env, "unwrapped", env)
            config, core = getattr(unwrapped, "config", None), getattr(unwrapped, "core", None)
            if config is None or core is None:
                raise ValueError(
                    "collision_aware=True needs the coopsearch ParallelEnv (its config and "
                    "core); pass collision_aware=False for other envs"
                )
            config_json = config.to_core_json()
        # discrete draws: the control primitives only, never the planner action after them
        choices = len(CONTROL_PRIMITIVES)
        if isinstance(space, spaces.Discrete):
            choices = min(int(space.n), choices)
        controller = _core.ScriptedController.random_search(
            config_json,
            mode,
            len(env.possible_agents),
            self.hold_steps,
            bool(collision_aware),
            int(attempts),
            None if lookahead is None else float(lookahead),
            choices,
            _seed_bits(seed),
        )
        self._driver = _ControllerDriver(type(self).__name__, env, self.agents, space, controller)

    def reset(self, seed: SeedLike = None) -> None:
        self._driver.controller.reset(None if seed is None else _seed_bits(seed))

    def __call__(self, observations: Mapping[str, Any]) -> dict[str, Any]:
        return self._driver(observations)


def _seed_bits(seed: SeedLike) -> int:
    """A policy seed as the 64-bit seed of the core's streams (an int is taken as it is)."""
    seed = check_policy_seed(seed)
    if seed is None:
        seed = np.random.SeedSequence()
    if isinstance(seed, np.random.SeedSequence):
        low, high = seed.generate_state(2, dtype=np.uint32)
        return int(low) | (int(high) << 32)
    return seed


def _common_space(owner: str, env: _EnvLike, agents: Sequence[str]) -> spaces.Space[Any]:
    """The one action space of the driven agents."""
    first = env.action_space(agents[0] if agents else env.possible_agents[0])
    if any(env.action_space(a) != first for a in agents):
        raise ValueError(f"{owner} needs one action space for all its agents")
    return first


def _action_mode(owner: str, space: spaces.Space[Any]) -> str:
    """The action mode of ``space``: ``"hybrid"``, ``"control"`` or ``"discrete"``."""
    if isinstance(space, spaces.Discrete):
        return "discrete"
    if isinstance(space, spaces.Box) and space.shape in ((2,), (3,)):
        if not (np.isfinite(space.low).all() and np.isfinite(space.high).all()):
            raise ValueError(f"action space {space} has infinite bounds; {owner} needs finite ones")
        return "hybrid" if space.shape == (3,) else "control"
    raise ValueError(
        f"action space {space} is not one of the env's: Box(-1, 1, (3,)) (hybrid), "
        f"Box(-1, 1, (2,)) (control) or Discrete (discrete); {owner} supports those"
    )


class _ControllerDriver:
    """Drives a core ``ScriptedController`` for some agents of an env: their observations in,
    actions of their action space out (Box actions mapped from ``[-1, 1]`` onto the space's
    bounds, discrete ones shifted by the space's ``start``)."""

    def __init__(
        self,
        owner: str,
        env: _EnvLike,
        agents: Sequence[str],
        space: spaces.Space[Any],
        controller: _core.ScriptedController,
    ) -> None:
        self.owner = owner
        self.controller = controller
        # The collision checks follow the episode's obstacles (generated per episode in the
        # cluttered scenario), read from the env's core at every call.
        self._obstacles_env = getattr(env, "unwrapped", env)
        # The greedy controller weights its gain by the episode's prior map (the hotspots
        # scenario), which every agent knows: it is read from the env at every call.
        self._env = getattr(env, "unwrapped", env)
        self._uses_prior = controller.kind == "greedy"
        self._agents = list(agents)
        self._index = {a: env.possible_agents.index(a) for a in agents}
        self._obs_dim = controller.obs_dim
        self._start = int(space.start) if isinstance(space, spaces.Discrete) else 0
        self._dtype = space.dtype
        self._bounds: tuple[NDArray[Any], NDArray[Any]] | None = None
        if isinstance(space, spaces.Box):
            low, high = space.low.astype(np.float64), space.high.astype(np.float64)
            if not ((low == -1.0).all() and (high == 1.0).all()):
                self._bounds = (low, high)

    def __call__(self, observations: Mapping[str, Any]) -> dict[str, Any]:
        names = list(observations)
        if not names:
            return {}
        for agent in names:
            if agent not in self._index:
                raise ValueError(
                    f"{self.owner} does not drive {agent!r}; it drives {', '.join(self._agents)}"
                )
        index = np.array([self._index[a] for a in names], dtype=np.int64)
        core = getattr(self._obstacles_env, "core", None)
        if core is not None and hasattr(core, "obstacles_json"):
            self.controller.set_obstacles(core.obstacles_json())
        if self._uses_prior:
            core = getattr(self._env, "core", None)
            prior = core.prior() if core is not None and core.has_prior() else None
            self.controller.set_prior(prior)
        rows = None
        if self._obs_dim:
            rows = np.empty((len(names), self._obs_dim), dtype=np.float32)
            for k, agent in enumerate(names):
                try:
                    row = np.asarray(observations[agent], dtype=np.float32)
                    problem = f"got shape {row.shape}"
                except (ValueError, TypeError) as exc:
                    row, problem = rows[:0], str(exc)
                if row.shape != (self._obs_dim,):
                    raise ValueError(
                        f"{self.owner} needs the observation of {agent!r} as an array of "
                        f"{self._obs_dim} numbers; {problem}"
                    )
                rows[k] = row
        actions = self.controller.actions(index, rows)
        if actions.ndim == 1:  # discrete indices
            return {a: self._start + int(k) for a, k in zip(names, actions, strict=True)}
        if self._bounds is not None:
            low, high = self._bounds
            actions = low + (actions + 1.0) * 0.5 * (high - low)
        if actions.dtype != self._dtype:
            actions = actions.astype(self._dtype)
        return dict(zip(names, actions, strict=True))


# The classical references live in their own module; they are part of this one's interface.
from coopsearch_env.classical import (  # noqa: E402
    BUILTIN_POLICIES,
    GreedyPolicy,
    LawnmowerPolicy,
    make_policy,
)
