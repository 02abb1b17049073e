"""A single-agent Gymnasium view: the learner drives ``agent_0``, scripted teammates the rest."""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from numpy.typing import NDArray

from coopsearch_env.parallel_env import CoopSearchParallelEnv, _Exclusive
from coopsearch_env.policies import IdcPolicy, Policy, RandomSearchPolicy
from coopsearch_env.seeding import check_seed

__all__ = ["GYM_ENV_ID", "TEAMMATE_POLICIES", "CoopSearchEnv"]

GYM_ENV_ID = "coopsearch_env/CoopSearch-v0"
#: Teammate policies by name.
TEAMMATE_POLICIES: tuple[str, ...] = ("random", "idc")
LEARNER = "agent_0"


class CoopSearchEnv(gymnasium.Env[NDArray[Any], Any]):
    """Cooperative search seen by one learner (``agent_0``); teammates follow a fixed policy.

    Observation, action, reward, termination and truncation are those of ``agent_0`` in
    :class:`~coopsearch_env.CoopSearchParallelEnv` (see there); ``info`` is agent_0's info.
    The teammates' policy is reseeded from each episode's seed, so ``reset(seed=s)`` fixes the
    whole episode given the learner's actions.

    Args:
        teammate_policy: ``"random"`` (the paper's random search under the dynamics) or
            ``"idc"`` (the paper's IDC planner; needs ``action_mode`` ``"hybrid"`` or
            ``"discrete"``).
        render_mode: ``None``, ``"rgb_array"`` or ``"human"``.
        **kwargs: any :class:`~coopsearch_env.CoopSearchConfig` field.
    """

    metadata: dict[str, Any] = {  # noqa: RUF012 - per instance (render_fps), as in the base
        "render_modes": ["rgb_array", "human"],
        "render_fps": 2,
    }

    def __init__(
        self, teammate_policy: str = "random", render_mode: str | None = None, **kwargs: Any
    ) -> None:
        if not isinstance(teammate_policy, str) or teammate_policy not in TEAMMATE_POLICIES:
            raise ValueError(
                f"teammate_policy={teammate_policy!r} is not supported; allowed values: "
                + ", ".join(repr(p) for p in TEAMMATE_POLICIES)
            )
        self.teammate_policy = teammate_policy
        self._env = CoopSearchParallelEnv(render_mode=render_mode, **kwargs)
        self.render_mode = self._env.render_mode
        self.metadata = {**type(self).metadata, "render_fps": self._env.metadata["render_fps"]}
        self.observation_space = self._env.observation_space(LEARNER)
        self.action_space = self._env.action_space(LEARNER)
        self.teammates = [a for a in self._env.possible_agents if a != LEARNER]
        self._policy: Policy = (
            IdcPolicy(self._env, agents=self.teammates)
            if teammate_policy == "idc"
            else RandomSearchPolicy(self._env, agents=self.teammates)
        )
        self._team_obs: dict[str, NDArray[np.float32]] = {}
        # its own guard, over the state the inner environment's lock cannot see: the
        # teammates' policy (its random stream), their last observations (_team_obs) and
        # Gymnasium's np_random; a step checks the learner's action, advances the teammates'
        # policy and steps the inner environment, and none of it may happen for a step that
        # another thread's call would then make the inner environment refuse
        self._exclusive = _Exclusive()

    @property
    def parallel_env(self) -> CoopSearchParallelEnv:
        """The underlying multi-agent environment."""
        return self._env

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        with self._exclusive:
            return self._reset(seed, options)

    def _reset(
        self, seed: int | None, options: dict[str, Any] | None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        seed = check_seed(seed)  # the package's rule (Gymnasium's alone refuses numpy ints)
        super().reset(seed=seed)
        observations, infos = self._env.reset(seed=seed, options=options)
        core_seed = self._env.last_seed
        assert core_seed is not None
        # the teammates' stream: derived from the episode seed, independent of the core's
        self._policy.reset(seed=np.random.SeedSequence([core_seed, 0x7EA3]))
        self._team_obs = {a: observations[a] for a in self.teammates}
        return observations[LEARNER], infos[LEARNER]

    def step(self, action: Any) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        with self._exclusive:
            return self._step(action)

    def _step(self, action: Any) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        env = self._env
        if not env.agents:
            env.step({})  # raises the RuntimeError for "before reset" / "after the end"
        # the core checks the learner's action before the teammates' policy advances its
        # random stream, so that a rejected step leaves everything as it was
        env._check_action(LEARNER, action)
        actions = self._policy(self._team_obs)
        actions[LEARNER] = action
        observations, rewards, terminations, truncations, infos = env.step(actions)
        self._team_obs = {a: observations[a] for a in self.teammates}
        return (
            observations[LEARNER],
            rewards[LEARNER],
            terminations[LEARNER],
            truncations[LEARNER],
            infos[LEARNER],
        )

    def render(self) -> NDArray[np.uint8] | None:
        with self._exclusive:
            return self._env.render()

    def close(self) -> None:
        with self._exclusive:
            self._env.close()
            super().close()

    def __getstate__(self) -> dict[str, Any]:
        with self._exclusive:
            state = self.__dict__.copy()
            del state["_exclusive"]  # locks do not pickle; a copy gets its own
            return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._exclusive = _Exclusive()
