"""Scripted policies sharing one small protocol.

A policy maps the observations of the agents it controls to their actions, in the env's action
space, whatever the ``action_mode``; it is reset (and reseeded) at the start of each episode.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np
from gymnasium import spaces

from coopsearch_env.actions import CONTROL_PRIMITIVES, PLANNER_ACTION, primitive_controls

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
        """Nothing to forget: the planner's state and randomness live in the env."""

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
    """The paper's random search "modified to include the dynamics".

    Each agent draws a random control (uniform over the action space; in ``"discrete"`` mode a
    uniform primitive of :data:`~coopsearch_env.actions.CONTROL_PRIMITIVES`) and holds it for a
    random number of steps, uniform in ``hold_steps = (low, high)`` inclusive (default 2..20),
    then draws again. Agents are independent; everything is seeded.

    With ``collision_aware`` (default) the draw uses the same binary collision checker as the
    planner (``core.free_time``): up to ``attempts`` random (control, hold) pairs are drawn and
    the first whose arc stays free for the hold and then ``lookahead`` metres more is taken
    (else the one that drives longest, its hold cut to the free part). A kinematic car cannot
    reverse or turn on the spot, so without this a held control that meets a wall pins the
    agent there for the rest of the episode (about 70 % of all agent-steps at the defaults);
    the look-ahead leaves room to turn away at the next draw.

    Args:
        env: the environment (``possible_agents`` and ``action_space(agent)``; with
            ``collision_aware`` also ``config`` and ``core``, as the coopsearch ParallelEnv).
        agents: the agents this policy drives (default: all of them).
        hold_steps: inclusive range of the number of steps a control is held.
        seed: seed of the policy's generator (``None``: OS entropy until :meth:`reset`).
        collision_aware: check draws with the collision checker (see above).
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
        self.agents = names = _driven_agents(env, agents)
        self._spaces = {a: env.action_space(a) for a in names}
        for agent, space in self._spaces.items():
            if not isinstance(space, (spaces.Box, spaces.Discrete)):
                raise ValueError(
                    f"action space of {agent!r} is {space}; RandomSearchPolicy supports Box "
                    "and Discrete"
                )
        self._rng = np.random.default_rng(seed)
        self._current: dict[str, Any] = {}
        self._remaining = dict.fromkeys(names, 0)
        self._checker: _CollisionChecker | None = None
        if collision_aware:
            unwrapped = getattr(env, "unwrapped", env)
            config, core = getattr(unwrapped, "config", None), getattr(unwrapped, "core", None)
            if config is None or core is None:
                raise ValueError(
                    "collision_aware=True needs the coopsearch ParallelEnv (its config and "
                    "core); pass collision_aware=False for other envs"
                )
            if lookahead is None:
                lookahead = 2.0 * config.wheelbase / max(np.tan(config.phi_max), 1e-6)
            self._checker = _CollisionChecker(config, core, int(attempts), float(lookahead))

    def reset(self, seed: SeedLike = None) -> None:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self._current.clear()
        self._remaining = dict.fromkeys(self.agents, 0)

    def __call__(self, observations: Mapping[str, Any]) -> dict[str, Any]:
        actions: dict[str, Any] = {}
        for agent in observations:
            if agent not in self._remaining:
                raise ValueError(
                    f"RandomSearchPolicy does not drive {agent!r}; it drives "
                    f"{', '.join(self.agents)}"
                )
            if self._remaining[agent] <= 0:
                self._current[agent], self._remaining[agent] = self._decide(
                    agent, observations[agent]
                )
            self._remaining[agent] -= 1
            action = self._current[agent]
            actions[agent] = action.copy() if isinstance(action, np.ndarray) else action
        return actions

    def _decide(self, agent: str, observation: Any) -> tuple[Any, int]:
        """A random (action, hold) pair, checked against walls and obstacles if asked."""
        low, high = self.hold_steps
        if self._checker is None:
            return self._draw(agent), int(self._rng.integers(low, high + 1))
        best: tuple[Any, int] | None = None
        best_time = -1.0
        space = self._spaces[agent]
        draws = [(self._draw(agent), int(self._rng.integers(low, high + 1)))]
        draws += [
            (self._draw(agent), int(self._rng.integers(low, high + 1)))
            for _ in range(self._checker.attempts - 1)
        ]
        # when every random draw runs into something: turn away at full lock, if that is free
        draws += [(self._checker.full_lock(space, side), low) for side in (-1.0, 1.0)]
        for action, hold in draws:
            free, wanted = self._checker.free_time(space, action, hold, observation)
            if free >= wanted:
                return action, hold
            if free > best_time:
                best, best_time = (action, hold), free
        assert best is not None
        action, hold = best
        return action, max(1, min(hold, int(best_time / self._checker.dt)))

    def _draw(self, agent: str) -> Any:
        space = self._spaces[agent]
        if isinstance(space, spaces.Discrete):
            # control primitives only, never the planner action after them
            k = min(int(space.n), len(CONTROL_PRIMITIVES))
            return int(space.start) + int(self._rng.integers(0, k))
        assert isinstance(space, spaces.Box)
        action = self._rng.uniform(space.low, space.high).astype(space.dtype)
        if action.shape == (3,):
            action[2] = -1.0  # "hybrid": a random control, never the planner
        return action


class _CollisionChecker:
    """How long an action, held from the agent's observed pose, stays clear of walls and
    obstacles (the core's ``free_time``)."""

    def __init__(self, config: Any, core: Any, attempts: int, lookahead: float) -> None:
        self._core = core
        self.attempts = attempts
        self.dt = float(config.dt)
        self._lookahead = lookahead
        # below this speed the look-ahead shrinks with the speed, so that checks stay short
        self._crawl = max(0.1 * float(config.v_max), 1e-3)
        self._scale = (float(config.width), float(config.height))
        self._primitives = primitive_controls(config.v_min, config.v_max, config.phi_max)
        self._v = ((config.v_max + config.v_min) / 2.0, (config.v_max - config.v_min) / 2.0)
        self._phi_max = float(config.phi_max)

    def full_lock(self, space: spaces.Space[Any], side: float) -> Any:
        """The action of full speed at full steering to ``side`` (-1 right, +1 left)."""
        if isinstance(space, spaces.Discrete):
            # the fastest primitive steering hardest to that side
            row = int(np.argmax(self._primitives[:, 0] * 10 + side * self._primitives[:, 1]))
            return int(space.start) + row
        action = np.full(space.shape, -1.0, dtype=space.dtype)
        action[0], action[1] = 1.0, side
        return action

    def free_time(
        self, space: spaces.Space[Any], action: Any, hold: int, observation: Any
    ) -> tuple[float, float]:
        """``(free seconds, wanted seconds)`` of ``action`` held ``hold`` steps."""
        if isinstance(space, spaces.Discrete):
            v, phi = self._primitives[int(action) - int(space.start)]
        else:
            v = self._v[0] + float(action[0]) * self._v[1]
            phi = float(action[1]) * self._phi_max
        obs = np.asarray(observation, dtype=np.float64)
        # float32 rounding may put an agent on a wall a hair outside: clamp into the area
        x = min(max(obs[0], 0.0), 1.0) * self._scale[0]
        y = min(max(obs[1], 0.0), 1.0) * self._scale[1]
        theta = float(np.arctan2(obs[3], obs[2]))
        # the look-ahead distance at this speed, its time capped for crawling speeds (a
        # standing car needs none)
        wanted = hold * self.dt
        if v > 1e-9:
            wanted += self._lookahead / max(v, self._crawl)
        return self._core.free_time(x, y, theta, float(v), float(phi), wanted), wanted


# The classical references live in their own module; they are part of this one's interface.
from coopsearch_env.classical import (  # noqa: E402
    BUILTIN_POLICIES,
    GreedyPolicy,
    LawnmowerPolicy,
    make_policy,
)
