"""Scripted policies sharing one small protocol.

A policy maps the observations of the agents it controls to their actions, in the env's action
space, whatever the ``action_mode``; it is reset (and reseeded) at the start of each episode.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np
from gymnasium import spaces

from coopsearch_env.actions import CONTROL_PRIMITIVES

__all__ = ["Policy", "RandomSearchPolicy"]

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


class RandomSearchPolicy:
    """The paper's random search "modified to include the dynamics".

    Each agent draws a random control (uniform over the action space; in ``"discrete"`` mode a
    uniform primitive of :data:`~coopsearch_env.actions.CONTROL_PRIMITIVES`) and holds it for a
    random number of steps, uniform in ``hold_steps = (low, high)`` inclusive (default 2..20),
    then draws again. Agents are independent; everything is seeded.

    Args:
        env: the environment (anything with ``possible_agents`` and ``action_space(agent)``).
        agents: the agents this policy drives (default: all of them).
        hold_steps: inclusive range of the number of steps a control is held.
        seed: seed of the policy's generator (``None``: OS entropy until :meth:`reset`).
    """

    def __init__(
        self,
        env: _EnvLike,
        *,
        agents: Sequence[str] | None = None,
        hold_steps: tuple[int, int] = (2, 20),
        seed: SeedLike = None,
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
        self.hold_steps = (int(low), int(high))
        names = list(env.possible_agents if agents is None else agents)
        unknown = [a for a in names if a not in env.possible_agents]
        if unknown:
            raise ValueError(
                f"unknown agents {unknown}; agents are {', '.join(env.possible_agents)}"
            )
        self.agents = names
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
                self._current[agent] = self._draw(agent)
                low, high = self.hold_steps
                self._remaining[agent] = int(self._rng.integers(low, high + 1))
            self._remaining[agent] -= 1
            action = self._current[agent]
            actions[agent] = action.copy() if isinstance(action, np.ndarray) else action
        return actions

    def _draw(self, agent: str) -> Any:
        space = self._spaces[agent]
        if isinstance(space, spaces.Discrete):
            # control primitives only: a later planner action sits after them
            k = min(int(space.n), len(CONTROL_PRIMITIVES))
            return int(space.start) + int(self._rng.integers(0, k))
        assert isinstance(space, spaces.Box)
        return self._rng.uniform(space.low, space.high).astype(space.dtype)
