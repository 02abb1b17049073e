from __future__ import annotations

import math
from typing import Any

import numpy as np

import coopsearch_env
from coopsearch_env.policies import RandomSearchPolicy

Episode = list[tuple[Any, ...]]


def run_episode(seed: int, action_seed: int, **config: Any) -> tuple[Episode, dict[str, Any]]:
    env = coopsearch_env.parallel_env(**config)
    obs, infos = env.reset(seed=seed)
    record: Episode = [(obs, infos)]
    rng = np.random.default_rng(action_seed)
    while env.agents:
        actions = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}
        record.append(env.step(actions))
    summary = {
        "metrics": env.core.metrics(),
        "series": env.core.time_series(),
        "state": env.state(),
        "poses": env.core.poses(),
    }
    env.close()
    return record, summary


def assert_same(a: Any, b: Any) -> None:
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys()
        for key in a:
            assert_same(a[key], b[key])
    elif isinstance(a, (list, tuple)):
        assert type(a) is type(b) and len(a) == len(b)
        for x, y in zip(a, b):
            assert_same(x, y)
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f")
    elif isinstance(a, float) and math.isnan(a):
        assert isinstance(b, float) and math.isnan(b)  # e.g. "never detected" metrics
    else:
        assert type(a) is type(b) and a == b


def test_full_episodes_are_identical_for_the_same_seed() -> None:
    config = {"n_agents": 10, "sigma": 4.0, "max_steps": 400}
    first, summary_1 = run_episode(123, 7, **config)
    second, summary_2 = run_episode(123, 7, **config)
    assert len(first) == 401  # the reset and 400 steps
    assert_same(first, second)
    assert_same(summary_1, summary_2)


def test_full_episodes_with_perceived_maps_are_identical() -> None:
    config = {"n_agents": 6, "sigma": 4.0, "map_sharing": "perceived", "max_steps": 400}
    assert_same(run_episode(5, 5, **config), run_episode(5, 5, **config))


def test_different_seeds_give_different_episodes() -> None:
    config = {"n_agents": 10, "sigma": 4.0, "max_steps": 30}
    a, _ = run_episode(1, 7, **config)
    b, _ = run_episode(2, 7, **config)
    assert not np.array_equal(a[0][0]["agent_0"], b[0][0]["agent_0"])
    assert any(not np.array_equal(x[0]["agent_3"], y[0]["agent_3"]) for x, y in zip(a[1:], b[1:]))


def test_noise_depends_on_the_seed_only() -> None:
    # same world seed, same actions: the sigma=4 perception noise repeats exactly
    config = {"n_agents": 10, "sigma": 4.0, "max_steps": 50}
    a, _ = run_episode(77, 1, **config)
    b, _ = run_episode(77, 1, **config)
    c, _ = run_episode(78, 1, **config)
    assert_same(a, b)
    assert any(not np.array_equal(x[0]["agent_0"], y[0]["agent_0"]) for x, y in zip(a, c))


def test_random_policy_episode_is_reproducible() -> None:
    def run(seed: int) -> list[np.ndarray]:
        env = coopsearch_env.parallel_env(n_agents=6, max_steps=60)
        policy = RandomSearchPolicy(env, seed=seed)
        obs, _ = env.reset(seed=seed)
        poses = []
        while env.agents:
            obs = env.step(policy(obs))[0]
            poses.append(env.core.poses())
        return poses

    a, b, c = run(3), run(3), run(4)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c))


def test_gym_env_is_reproducible_from_the_reset_seed() -> None:
    def run(seed: int) -> list[Any]:
        env = coopsearch_env.CoopSearchEnv(n_agents=5, sigma=2.0, max_steps=40)
        out: list[Any] = [env.reset(seed=seed)[0]]
        done = False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(np.array([0.3, 0.1], np.float32))
            out.append((obs, reward))
            done = terminated or truncated
        out.append(env.parallel_env.core.poses())
        env.close()
        return out

    assert_same(run(8), run(8))
    assert not np.array_equal(run(8)[-1], run(9)[-1])
