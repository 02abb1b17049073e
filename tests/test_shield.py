"""The learned policies' safety filter (``LearnedPolicy(..., shield=True)``, the core's
``controllers/shield.rs``): it removes wall hits that the network alone makes, keeps every safe
control bit for bit, and acts the same in the ParallelEnv and the vector env."""

from __future__ import annotations

import pickle
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from helpers import random_actor

import coopsearch_env
from coopsearch_env import CoopSearchConfig, presets
from coopsearch_env.learned import LearnedPolicy, LearnedWeights
from coopsearch_env.vector import CoopSearchVectorEnv

OBS_DIM = 269  # the default config's


def straight_ahead(mode: str = "control", speed: float = 1.0) -> LearnedWeights:
    """An actor that always asks for ``speed`` straight ahead (its output is its last bias):
    the worst a policy can do near a wall."""
    base = random_actor([OBS_DIM, 8, 2 if mode == "control" else 3], ("tanh", "identity"), mode)
    last = np.array([speed, 0.0, -1.0][: base.biases[-1].shape[0]], dtype=np.float32)
    return replace(
        base,
        weights=(*base.weights[:-1], np.zeros_like(base.weights[-1])),
        biases=(*base.biases[:-1], last),
    )


def vector_episode(
    weights: LearnedWeights, shield: bool, preset: str, steps: int = 120, envs: int = 4
) -> tuple[list[dict[str, float]], list[np.ndarray], list[np.ndarray]]:
    """``envs`` episodes of ``weights`` on ``preset`` side by side: each one's metrics, and
    at every step the actor's raw actions, the actions sent and the agents' poses before."""
    config = CoopSearchConfig(action_mode=weights.action_mode, max_steps=steps)
    config = config.replace(**presets()[preset])
    venv = CoopSearchVectorEnv(envs, config=config, copy=False)
    try:
        policy = LearnedPolicy(venv, weights=weights, shield=shield)
        raw = LearnedPolicy(venv, weights=weights, shield=False)
        obs, _ = venv.reset(seed=list(range(40, 40 + envs)))
        sent, wanted = [], []
        for _ in range(steps):
            actions = policy.act(obs)
            sent.append(actions.copy())
            wanted.append(raw.act(obs).copy())
            obs = venv.step(actions)[0]
        metrics = [dict(venv.core.env_metrics(i)) for i in range(envs)]
    finally:
        venv.close()
    return metrics, sent, wanted


@pytest.mark.parametrize("preset", ["default", "obstacles", "cluttered"])
def test_the_shield_removes_every_wall_hit_of_an_actor_that_drives_into_walls(
    preset: str,
) -> None:
    weights = straight_ahead()
    unshielded, _, _ = vector_episode(weights, shield=False, preset=preset)
    shielded, _, _ = vector_episode(weights, shield=True, preset=preset)
    assert sum(m["obstacle_collisions"] for m in unshielded) > 100  # pinned without it
    assert [m["obstacle_collisions"] for m in shielded] == [0.0] * len(shielded)
    # and the shielded cars keep moving (a stop would also hit nothing)
    assert min(m["mean_distance_travelled"] for m in shielded) > 100.0


def test_safe_controls_are_kept_bit_for_bit_and_only_unsafe_ones_change() -> None:
    weights = straight_ahead(speed=0.6)
    _, sent, wanted = vector_episode(weights, shield=True, preset="default", steps=200)
    sent_all, wanted_all = np.stack(sent), np.stack(wanted)
    same = (sent_all == wanted_all).all(axis=-1)
    assert same.mean() > 0.5  # most steps are far from any wall
    assert not same.all()  # and some were turned away from one
    changed = sent_all[~same]
    assert np.isfinite(changed).all() and (np.abs(changed) <= 1.0).all()


def test_planned_steps_of_a_hybrid_actor_pass_untouched() -> None:
    weights = straight_ahead(mode="hybrid")
    weights = replace(
        weights, biases=(*weights.biases[:-1], np.array([1.0, 0.0, 5.0], dtype=np.float32))
    )
    _, sent, wanted = vector_episode(weights, shield=True, preset="obstacles", steps=40, envs=2)
    assert all((s == w).all() for s, w in zip(sent, wanted, strict=True))


def test_the_parallel_env_and_the_vector_env_shield_alike() -> None:
    weights = straight_ahead()
    config = CoopSearchConfig(action_mode="control", max_steps=150).replace(
        **presets()["obstacles"]
    )
    metrics, _, _ = vector_episode(weights, shield=True, preset="obstacles", steps=150, envs=1)
    env = coopsearch_env.parallel_env(**config.to_dict())
    policy = LearnedPolicy(env, weights=weights)
    obs, _ = env.reset(seed=40)
    while env.agents:
        obs = env.step(policy(obs))[0]
    alone = dict(env.core.metrics())
    assert alone == metrics[0]
    # a policy of some agents only filters each one's own row
    env2 = coopsearch_env.parallel_env(**config.to_dict())
    one = LearnedPolicy(env2, weights=weights, agents=["agent_3"])
    both = LearnedPolicy(env2, weights=weights)
    obs, _ = env2.reset(seed=40)
    for _ in range(60):
        full = both(obs)
        mine = one({"agent_3": obs["agent_3"]})
        assert mine["agent_3"].tobytes() == full["agent_3"].tobytes()
        obs = env2.step(full)[0]


def test_a_pickled_shielded_policy_acts_the_same_and_batches_that_are_not_the_env_are_refused(
    make_env: Any,
) -> None:
    env = make_env(n_agents=6, action_mode="control")
    obs, _ = env.reset(seed=3)
    policy = LearnedPolicy(env, weights=straight_ahead())
    rows = np.stack([obs[a] for a in env.possible_agents])
    assert pickle.loads(pickle.dumps(policy)).act(rows).tobytes() == policy.act(rows).tobytes()
    with pytest.raises(ValueError, match=r"one row per agent \(6\).*shield=False"):
        policy.act(rows[:4])
    unshielded = LearnedPolicy(env, weights=straight_ahead(), shield=False)
    assert unshielded.act(rows[:4]).shape == (4, 2)
