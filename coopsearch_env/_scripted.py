"""How a Python policy drives one of the core's scripted controllers.

The random search (:mod:`coopsearch_env.policies`), the lawnmower and the greedy policy
(:mod:`coopsearch_env.classical`) each wrap a core ``ScriptedController``. This module holds what
they share: which agents a policy drives, the action mode of an action space (written into the
config a controller reads its mode from), the 64-bit seed of the core's streams, and
:class:`ControllerDriver`, which feeds the controller the agents' observations and maps its
normalised actions onto the env's action space.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from typing import Any, Protocol

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from coopsearch_env import _core
from coopsearch_env.seeding import check_policy_seed

SeedLike = int | np.random.SeedSequence | None


class EnvLike(Protocol):
    """What a policy reads from its env: the agents and their action spaces."""

    possible_agents: list[str]

    def action_space(self, agent: str) -> spaces.Space[Any]: ...


def driven_agents(env: EnvLike, agents: Sequence[str] | None) -> list[str]:
    """The agents a policy drives: ``agents``, checked against the env, or all of them."""
    names = list(env.possible_agents if agents is None else agents)
    unknown = [a for a in names if a not in env.possible_agents]
    if unknown:
        raise ValueError(f"unknown agents {unknown}; agents are {', '.join(env.possible_agents)}")
    return names


def seed_bits(seed: SeedLike) -> int:
    """A policy seed as the 64-bit seed of the core's streams (an int is taken as it is)."""
    seed = check_policy_seed(seed)
    if seed is None:
        seed = np.random.SeedSequence()
    if isinstance(seed, np.random.SeedSequence):
        low, high = seed.generate_state(2, dtype=np.uint32)
        return int(low) | (int(high) << 32)
    return seed


def common_space(owner: str, env: EnvLike, agents: Sequence[str]) -> spaces.Space[Any]:
    """The one action space of the driven agents."""
    first = env.action_space(agents[0] if agents else env.possible_agents[0])
    if any(env.action_space(a) != first for a in agents):
        raise ValueError(f"{owner} needs one action space for all its agents")
    return first


def action_mode(owner: str, space: spaces.Space[Any]) -> str:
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


def in_mode(config_json: str, mode: str) -> str:
    """The core config ``config_json`` (a JSON object, whole or in part) with ``action_mode``
    ``mode``: a core controller acts in its config's mode, and a policy in that of the action
    space it drives (the env config's own, unless a wrapper changed the space)."""
    fields = json.loads(config_json)
    fields["action_mode"] = mode
    return json.dumps(fields)


class ControllerDriver:
    """Drives a core ``ScriptedController`` for some agents of an env: their observations in,
    actions of their action space out (Box actions mapped from ``[-1, 1]`` onto the space's
    bounds, discrete ones shifted by the space's ``start``)."""

    def __init__(
        self,
        owner: str,
        env: EnvLike,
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
