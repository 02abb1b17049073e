"""TorchRL: the vector env as an ``EnvBase`` with batch size ``[num_envs]`` and one agent group.

Built on :class:`coopsearch_env.vector.CoopSearchVectorEnv` directly (not through TorchRL's
``PettingZooWrapper``), so a step is one call into the Rust core for every sub-environment.
Keys, in the layout of TorchRL's multi-agent envs (VMAS, PettingZoo):

====================================  ===============================  ==========================
key                                   shape                            content
====================================  ===============================  ==========================
``("agents", "observation")``         ``(num_envs, n_agents, obs_dim)``  float32
``("agents", "action")``              ``(num_envs, n_agents, width)``    float32 (int64 indices
                                                                       ``(num_envs, n_agents)`` in
                                                                       discrete mode)
``("agents", "reward")``              ``(num_envs, n_agents, 1)``        float32
``("agents", "info", <term>)``        ``(num_envs, n_agents)``           the reward terms and
                                                                       events of ``infos``
``"state"``                           ``(num_envs, state_dim)``          for centralised critics
``("episode", <metric>)``             ``(num_envs,)``                    the metric summary of an
                                                                       episode that ended in this
                                                                       step, NaN elsewhere
``"done"``, ``"terminated"``,         ``(num_envs, 1)``                bool
``"truncated"``
====================================  ===============================  ==========================

Finished sub-environments are reset by TorchRL itself (``"_reset"`` masks), each into its
next episode, seeded from its first seed as everywhere in the vector env.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from coopsearch_env.seeding import check_seed
from coopsearch_env.vector import INFO_EVENTS, INFO_TERMS, CoopSearchVectorEnv

__all__ = ["GROUP", "CoopSearchTorchRLEnv"]

#: The name of the one agent group.
GROUP = "agents"


class CoopSearchTorchRLEnv(EnvBase):  # type: ignore[misc]
    """``num_envs`` cooperative-search environments as one batched TorchRL env.

    ``set_seed(s)`` makes the next full reset seed sub-environment ``e`` with ``s + e``,
    exactly as ``vector_env(...).reset(seed=s)``.
    """

    def __init__(
        self,
        num_envs: int,
        num_threads: int | None = None,
        device: str | torch.device = "cpu",
        **config: Any,
    ) -> None:
        self.venv = CoopSearchVectorEnv(
            num_envs, num_threads=num_threads, autoreset_mode="disabled", **config
        )
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.n_agents = self.venv.n_agents
        self.group_map = {GROUP: list(self.venv.possible_agents)}
        self._discrete = self.venv.config.action_mode == "discrete"
        self._seed: int | None = None
        self._make_specs()

    def _make_specs(self) -> None:
        e, n, venv = self.venv.num_envs, self.n_agents, self.venv
        obs_space = venv.single_observation_space
        low = torch.as_tensor(np.broadcast_to(obs_space.low, (e, n, venv.obs_dim)).copy())
        high = torch.as_tensor(np.broadcast_to(obs_space.high, (e, n, venv.obs_dim)).copy())
        info = Composite(
            {name: Unbounded(shape=(e, n), dtype=torch.float32) for name in INFO_TERMS}
            | {name: Unbounded(shape=(e, n), dtype=torch.int32) for name in INFO_EVENTS}
            | {"used_planner": Categorical(2, shape=(e, n), dtype=torch.bool)},
            shape=(e, n),
        )
        self.observation_spec = Composite(
            {
                GROUP: Composite(
                    {
                        "observation": Bounded(low, high, shape=(e, n, venv.obs_dim)),
                        "info": info,
                    },
                    shape=(e, n),
                ),
                "state": Bounded(
                    torch.as_tensor(
                        np.broadcast_to(venv.single_state_space.low, (e, venv.state_dim)).copy()
                    ),
                    torch.as_tensor(
                        np.broadcast_to(venv.single_state_space.high, (e, venv.state_dim)).copy()
                    ),
                    shape=(e, venv.state_dim),
                ),
                "episode": Composite(
                    {
                        name: Unbounded(shape=(e,), dtype=torch.float64)
                        for name in venv.metric_names
                    },
                    shape=(e,),
                ),
            },
            shape=(e,),
        )
        if self._discrete:
            action = Categorical(venv.single_action_space.n, shape=(e, n), dtype=torch.int64)
        else:
            width = venv.single_action_space.shape[0]
            action = Bounded(-1.0, 1.0, shape=(e, n, width), dtype=torch.float32)
        self.action_spec = Composite(
            {GROUP: Composite({"action": action}, shape=(e, n))}, shape=(e,)
        )
        self.reward_spec = Composite(
            {GROUP: Composite({"reward": Unbounded(shape=(e, n, 1))}, shape=(e, n))},
            shape=(e,),
        )
        self.done_spec = Composite(
            {
                key: Categorical(2, shape=(e, 1), dtype=torch.bool)
                for key in ("done", "terminated", "truncated")
            },
            shape=(e,),
        )

    # ------------------------------------------------------------------------------ EnvBase
    def _set_seed(self, seed: int | None) -> None:
        self._seed = check_seed(seed)  # the one rule: [0, 2**64 - 1], never wrapped

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        mask = None
        if tensordict is not None and "_reset" in tensordict:
            mask = tensordict.get("_reset").reshape(self.venv.num_envs).cpu().numpy()
        if mask is None or not self.venv.core.is_reset or (mask.all() and self._seed is not None):
            obs, infos = self.venv.reset(seed=self._seed)
            self._seed = None
        else:
            obs, infos = self.venv.reset(options={"reset_mask": np.ascontiguousarray(mask)})
        e = self.venv.num_envs
        done = torch.zeros((e, 1), dtype=torch.bool, device=self.device)
        return self._output(obs, infos, done, done.clone(), reward=None)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get((GROUP, "action")).detach().cpu().numpy()
        obs, rewards, terminated, truncated, infos = self.venv.step(action)
        e = self.venv.num_envs
        term = torch.from_numpy(terminated[:, :1].copy()).to(self.device).reshape(e, 1)
        trunc = torch.from_numpy(truncated[:, :1].copy()).to(self.device).reshape(e, 1)
        return self._output(obs, infos, term, trunc, reward=rewards)

    def _output(
        self,
        obs: np.ndarray,
        infos: dict[str, Any],
        terminated: torch.Tensor,
        truncated: torch.Tensor,
        reward: np.ndarray | None,
    ) -> TensorDictBase:
        e, n = self.venv.num_envs, self.n_agents
        device = self.device
        info = {
            name: torch.from_numpy(np.ascontiguousarray(infos[name])).to(device)
            for name in (*INFO_TERMS, *INFO_EVENTS, "used_planner")
        }
        group: dict[str, Any] = {
            "observation": torch.from_numpy(obs).to(device),
            "info": TensorDict(info, batch_size=(e, n), device=device),
        }
        if reward is not None:
            group["reward"] = torch.from_numpy(reward).to(device).unsqueeze(-1)
        episode = {
            name: torch.from_numpy(np.ascontiguousarray(values)).to(device)
            for name, values in infos["episode"].items()
        }
        return TensorDict(
            {
                GROUP: TensorDict(group, batch_size=(e, n), device=device),
                "state": torch.from_numpy(self.venv.state()).to(device),
                "episode": TensorDict(episode, batch_size=(e,), device=device),
                "done": terminated | truncated,
                "terminated": terminated,
                "truncated": truncated,
            },
            batch_size=(e,),
            device=device,
        )
