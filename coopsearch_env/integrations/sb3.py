"""Stable-Baselines3: the vector env as a ``VecEnv`` with one slot per (sub-environment, agent).

Slot ``e * n_agents + i`` is agent ``i`` of sub-environment ``e``: every agent is one
environment to SB3, so one policy learns for all of them (parameter sharing, the convention
of SuperSuit's ``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1``). The underlying
vector env autoresets in the same step, which is what SB3 expects: a finished slot returns
the next episode's first observation and keeps the last one in
``infos[slot]["terminal_observation"]``.

    >>> from stable_baselines3 import PPO
    >>> from coopsearch_env.vector import sb3_vec_env
    >>> venv = sb3_vec_env(64, n_agents=6, action_mode="control")
    >>> model = PPO("MlpPolicy", venv, seed=0).learn(10_000)
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from stable_baselines3.common.vec_env import VecEnv

from coopsearch_env.seeding import check_seed, vector_seeds
from coopsearch_env.vector import CoopSearchVectorEnv

__all__ = ["CoopSearchSB3VecEnv"]


class CoopSearchSB3VecEnv(VecEnv):  # type: ignore[misc]
    """``num_envs * n_agents`` SB3 slots over one :class:`CoopSearchVectorEnv`.

    ``seed(s)`` (or ``seed=`` here, or SB3's ``PPO(seed=s)``) makes the next ``reset()`` seed
    sub-environment ``e`` with ``s + e``. Infos of a finished slot carry
    ``terminal_observation``, ``TimeLimit.truncated``, ``episode`` (``r``: the agent's return,
    ``l``: its length, ``t``: 0, as SB3's ``Monitor`` logs them) and ``metrics`` (the
    environment's episode summary).
    """

    def __init__(
        self,
        num_envs: int,
        num_threads: int | None = None,
        seed: int | None = None,
        **config: Any,
    ) -> None:
        self.venv = CoopSearchVectorEnv(
            num_envs, num_threads=num_threads, autoreset_mode="same_step", **config
        )
        self.n_agents = self.venv.n_agents
        super().__init__(
            num_envs * self.n_agents,
            self.venv.single_observation_space,
            self.venv.single_action_space,
        )
        self._seed = check_seed(seed)
        self._actions: NDArray[Any] | None = None
        self._returns = np.zeros(self.num_envs, dtype=np.float64)
        self._lengths = np.zeros(self.num_envs, dtype=np.int64)
        self._discrete = self.venv.config.action_mode == "discrete"

    # ------------------------------------------------------------------------------ VecEnv
    def reset(self) -> NDArray[np.float32]:
        obs, _ = self.venv.reset(seed=self._seed)
        self._seed = None  # later resets continue from it, as SB3's seeds are used once
        self._returns[:] = 0.0
        self._lengths[:] = 0
        return obs.reshape(self.num_envs, -1)

    def step_async(self, actions: NDArray[Any]) -> None:
        self._actions = np.asarray(actions)

    def step_wait(
        self,
    ) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.bool_], list[dict[str, Any]]]:
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async(actions)")
        e, n = self.venv.num_envs, self.n_agents
        actions = self._actions.reshape((e, n) if self._discrete else (e, n, -1))
        self._actions = None
        obs, rewards, terminated, truncated, info = self.venv.step(actions)
        flat_rewards = rewards.reshape(-1)
        self._returns += flat_rewards
        self._lengths += 1
        dones = (terminated | truncated).reshape(-1)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        finished_envs = np.flatnonzero(info["_episode"])
        if len(finished_envs):
            final = info["final_obs"]
            flat_terminated = terminated.reshape(-1)
            for env_index in finished_envs:
                metrics = {k: float(v[env_index]) for k, v in info["episode"].items()}
                for agent in range(n):
                    slot = env_index * n + agent
                    infos[slot] = {
                        "terminal_observation": final[env_index, agent],
                        "TimeLimit.truncated": not flat_terminated[slot],
                        "episode": {
                            "r": float(self._returns[slot]),
                            "l": int(self._lengths[slot]),
                            "t": 0.0,
                        },
                        "metrics": metrics,
                    }
                    self._returns[slot] = 0.0
                    self._lengths[slot] = 0
        return obs.reshape(self.num_envs, -1), flat_rewards, dones, infos

    def close(self) -> None:
        self.venv.close()

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seeds the next reset: sub-environment ``e`` gets ``seed + e`` (mod ``2**64``, the
        vector env's rule); a seed that is not one raises ``coopsearch_env.SeedError`` now,
        not at the reset."""
        self._seed = check_seed(seed)
        if self._seed is None:
            return [None] * self.num_envs
        firsts, _ = vector_seeds(self._seed, self.venv.num_envs, None)
        return [int(firsts[slot // self.n_agents]) for slot in range(self.num_envs)]

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        value = getattr(self.venv, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        raise AttributeError(
            f"set_attr({attr_name!r}) is not supported: the slots share one vector env; "
            "make a new one with the changed config"
        )

    def env_method(
        self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any
    ) -> list[Any]:
        method = getattr(self.venv, method_name)
        result = method(*method_args, **method_kwargs)
        return [result for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def _indices(self, indices: Any) -> Iterable[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return list(indices)
