"""Behaviour cloning of the IDC planner: the start of ``train.py --imitate``.

PPO from random weights learns the search slowly here: after 8 M agent-steps across the suite
the control policy is still level with random search. Starting the actor from a copy of the
planner's controls (kickstarting) puts it near IDC before PPO moves it. The demonstrations
come from the same vector envs in ``"hybrid"`` mode with every agent on the planner, so they
are IDC's episodes under the run's own dynamics, and they cost no planner call at inference:
the cloned actor never plans.

- :func:`applied_actions`: the control-mode action that gives the controls an observation
  reports (its ``own_pose`` holds the last step's ``v / v_max`` and ``phi / phi_max``), by the
  core's inverse of its map from ``[-1, 1]`` onto the car's ranges;
- :func:`planner_demonstrations`: ``(observation, action)`` pairs from IDC episodes;
- :func:`clone_actor`: fits the actor's mean to the actions (mean squared error, Adam), the
  critic left to PPO's critic warm-up.
"""

from __future__ import annotations

import numpy as np
import torch
from ppo import LeanPPO

from coopsearch_env import _core
from coopsearch_env.config import CoopSearchConfig
from coopsearch_env.vector import CoopSearchVectorEnv

__all__ = ["applied_actions", "clone_actor", "planner_demonstrations"]

#: Where ``own_pose`` keeps the last controls (``docs/model.md``, the observation table).
SPEED, STEER = 4, 5


def applied_actions(obs: np.ndarray, config: CoopSearchConfig) -> np.ndarray:
    """The control-mode actions ``(rows, 2)`` whose controls the observations ``(rows,
    obs_dim)`` report as the last step's: their ``v / v_max`` and ``phi / phi_max`` as
    controls, encoded by the core's own inverse of its control map
    (``_core.ControlCodec.encode``)."""
    controls = np.stack(
        [
            obs[:, SPEED].astype(np.float64) * config.v_max,
            obs[:, STEER].astype(np.float64) * config.phi_max,
        ],
        axis=1,
    )
    return _core.ControlCodec(config.to_core_json()).encode(controls)


def planner_demonstrations(
    configs: list[CoopSearchConfig],
    num_envs: int,
    agent_steps: int,
    seed: int,
    num_threads: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """About ``agent_steps`` observations (float32 ``(rows, obs_dim)``) with the action IDC
    took from each (``(rows, 2)``), from ``num_envs`` sub-environments of each config with
    every agent on the planner; sub-environment ``j`` (counted across the configs) starts at
    seed ``seed + j``. A step that ends an episode is left out: its next observation is the
    new episode's."""
    envs = [
        CoopSearchVectorEnv(
            num_envs,
            num_threads=num_threads,
            autoreset_mode="same_step",
            copy=False,
            config=config.replace(action_mode="hybrid"),
        )
        for config in configs
    ]
    per_step = num_envs * sum(env.n_agents for env in envs)
    steps = max(1, -(-agent_steps // per_step))
    inputs, targets = [], []
    try:
        first = seed
        for env, config in zip(envs, configs, strict=True):
            obs, _ = env.reset(seed=first)
            first += num_envs
            plan = np.zeros((num_envs, env.n_agents, 3))
            plan[..., 2] = 1.0
            after = []  # the next observations' own poses, whose controls are the actions
            for _ in range(steps):
                rows = obs.reshape(-1, env.obs_dim).copy()
                obs, _, _, _, info = env.step(plan)
                kept = ~np.repeat(info["_episode"], env.n_agents)
                inputs.append(rows[kept])
                after.append(obs.reshape(-1, env.obs_dim)[kept, : STEER + 1])
            targets.append(applied_actions(np.concatenate(after), config))
    finally:
        for env in envs:
            env.close()
    return np.concatenate(inputs), np.concatenate(targets)


def clone_actor(
    model: LeanPPO,
    obs: np.ndarray,
    actions: np.ndarray,
    epochs: int,
    learning_rate: float = 1e-3,
    batch_size: int = 1024,
) -> list[float]:
    """Fits ``model``'s actor mean to ``actions`` on ``obs`` (raw observations, the model's
    features and normalisation applied; with ``normalize_obs`` the statistics start from these
    observations) by mean squared error, ``epochs`` passes in minibatches shuffled by the
    model's generator, its own Adam; returns each epoch's mean loss. Only the actor's hidden
    layers and action head move; the critic and ``log_std`` stay as they are."""
    if len(obs) != len(actions) or len(obs) < batch_size:
        raise ValueError(
            f"{len(obs)} demonstrations for {len(actions)} actions; at least one minibatch "
            f"of {batch_size} is needed"
        )
    parts = np.array_split(obs, max(1, len(obs) // 16384))
    if model.s.normalize_obs:  # the statistics of all of them, then the inputs
        for part in parts:
            model.inputs(part, update=True)
    x = torch.cat([model.inputs(part, update=False) for part in parts])
    y = torch.from_numpy(np.ascontiguousarray(actions, dtype=np.float32)).to(model.device)
    params = [*model.net.actor.parameters(), *model.net.action_head.parameters()]
    optimizer = torch.optim.Adam(params, lr=learning_rate)
    losses = []
    for _ in range(epochs):
        order = torch.from_numpy(model.rng.permutation(len(x))).to(model.device)
        total, batches = 0.0, 0
        for start in range(0, len(x) - batch_size + 1, batch_size):
            rows = order[start : start + batch_size]
            loss = ((model.net.mean(x[rows]) - y[rows]) ** 2).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total, batches = total + loss.item(), batches + 1
        losses.append(total / batches)
    return losses
