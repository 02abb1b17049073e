from __future__ import annotations

import copy
import pickle
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

import coopsearch_env

try:
    import cloudpickle
except ImportError:  # pragma: no cover - cloudpickle is optional
    cloudpickle = None

DUMPERS: dict[str, Callable[[Any], Any]] = {
    "pickle": lambda obj: pickle.loads(pickle.dumps(obj)),
    "deepcopy": copy.deepcopy,
}
if cloudpickle is not None:
    DUMPERS["cloudpickle"] = lambda obj: cloudpickle.loads(cloudpickle.dumps(obj))


def actions_for(env: Any, rng: np.random.Generator) -> dict[str, Any]:
    if env.config.action_mode == "discrete":
        return {a: int(rng.integers(0, 11)) for a in env.agents}
    return {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}


@pytest.mark.parametrize("dumper", list(DUMPERS))
@pytest.mark.parametrize(
    "config",
    [
        {"n_agents": 6, "sigma": 4.0},
        {"n_agents": 3, "map_sharing": "perceived", "sigma": 2.0, "action_mode": "discrete"},
        {"preset": "obstacles", "n_agents": 4},
    ],
    ids=["sigma4", "perceived-discrete", "obstacles"],
)
def test_copy_mid_episode_continues_identically(dumper: str, config: dict[str, Any]) -> None:
    env = coopsearch_env.parallel_env(max_steps=60, **config)
    env.reset(seed=21)
    rng = np.random.default_rng(0)
    for _ in range(25):
        env.step(actions_for(env, rng))
    clone = DUMPERS[dumper](env)
    assert clone is not env and clone.core is not env.core
    assert clone.core.step_count == 25
    assert np.array_equal(clone.state(), env.state())
    while env.agents:
        actions = actions_for(env, rng)
        a, b = env.step(actions), clone.step(actions)
        for agent in env.possible_agents:
            assert np.array_equal(a[0][agent], b[0][agent])
            assert a[1][agent] == b[1][agent]
            assert a[2][agent] == b[2][agent] and a[3][agent] == b[3][agent]
            assert a[4][agent] == b[4][agent]
    assert clone.agents == []
    np.testing.assert_equal(env.core.metrics(), clone.core.metrics())  # NaN == NaN here


def test_copy_is_independent_of_the_original() -> None:
    env = coopsearch_env.parallel_env(n_agents=2, max_steps=20)
    env.reset(seed=1)
    clone = pickle.loads(pickle.dumps(env))
    env.step({"agent_0": [1.0, 0.0], "agent_1": [1.0, 0.0]})
    assert env.core.step_count == 1
    assert clone.core.step_count == 0


def test_pickle_before_reset() -> None:
    env = coopsearch_env.parallel_env(n_agents=3, sigma=2.0)
    clone = pickle.loads(pickle.dumps(env))
    assert clone.config == env.config
    with pytest.raises(RuntimeError, match="before reset"):
        clone.step({a: [0.0, 0.0] for a in clone.possible_agents})
    a, _ = env.reset(seed=5)
    b, _ = clone.reset(seed=5)
    assert all(np.array_equal(a[k], b[k]) for k in a)


def test_seed_stream_survives_pickling() -> None:
    env = coopsearch_env.parallel_env(n_agents=2)
    env.reset(seed=10)
    clone = pickle.loads(pickle.dumps(env))
    env.reset()
    clone.reset()
    assert env.last_seed == clone.last_seed


def test_action_space_rng_survives_pickling() -> None:
    env = coopsearch_env.parallel_env(n_agents=2)
    env.action_space("agent_0").seed(3)
    clone = pickle.loads(pickle.dumps(env))
    assert np.array_equal(
        env.action_space("agent_0").sample(), clone.action_space("agent_0").sample()
    )


def test_gym_env_copy_continues_identically() -> None:
    env = coopsearch_env.CoopSearchEnv(n_agents=4, sigma=4.0, max_steps=40)
    env.reset(seed=2)
    for _ in range(10):
        env.step(np.array([0.4, -0.3], np.float32))
    clone = pickle.loads(pickle.dumps(env))
    done = False
    while not done:
        action = np.array([0.1, 0.6], np.float32)
        a, b = env.step(action), clone.step(action)
        assert np.array_equal(a[0], b[0]) and a[1:4] == b[1:4]
        done = a[2] or a[3]
    assert np.array_equal(env.parallel_env.core.poses(), clone.parallel_env.core.poses())


def test_rendering_env_pickles_without_its_window() -> None:
    env = coopsearch_env.parallel_env(n_agents=2, render_mode="rgb_array")
    env.reset(seed=0)
    clone = pickle.loads(pickle.dumps(env))
    frame, copied = env.render(), clone.render()
    assert frame is not None and copied is not None
    assert np.array_equal(frame, copied)
