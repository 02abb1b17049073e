"""The ecosystem's own checkers, run on a matrix of configurations (see conftest)."""

from __future__ import annotations

import functools
from types import SimpleNamespace
from typing import Any

import gymnasium
import numpy as np
import pettingzoo
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
)
from pettingzoo.utils.conversions import parallel_to_aec

import coopsearch_env
from coopsearch_env import coopsearch_v0

#: Episode length for the checkers (the configurations come from conftest.CHECKER_CONFIGS).
CHECKER_MAX_STEPS = 12


def short(config: dict[str, Any]) -> dict[str, Any]:
    return {"max_steps": CHECKER_MAX_STEPS, **config}


def test_parallel_api(checker_config: dict[str, Any]) -> None:
    env = coopsearch_env.parallel_env(**short(checker_config))
    parallel_api_test(env, num_cycles=3 * CHECKER_MAX_STEPS)
    env.close()


def test_aec_api(checker_config: dict[str, Any]) -> None:
    env = parallel_to_aec(coopsearch_env.parallel_env(**short(checker_config)))
    api_test(env, num_cycles=3 * CHECKER_MAX_STEPS)
    env.close()


def test_aec_api_of_the_module_env(checker_config: dict[str, Any]) -> None:
    env = coopsearch_v0.env(**short(checker_config))
    api_test(env, num_cycles=3 * CHECKER_MAX_STEPS)


def test_parallel_seed(checker_config: dict[str, Any]) -> None:
    parallel_seed_test(functools.partial(coopsearch_env.parallel_env, **short(checker_config)))


def test_render(checker_config: dict[str, Any]) -> None:
    pytest.importorskip("pygame")
    render_test(functools.partial(coopsearch_v0.env, **short(checker_config)))


def test_max_cycles(checker_config: dict[str, Any]) -> None:
    # max_cycles_test calls mod.parallel_env(max_cycles=4) and mod.env(max_cycles=4)
    config = {k: v for k, v in checker_config.items() if k != "max_steps"}
    module = SimpleNamespace(
        parallel_env=functools.partial(coopsearch_v0.parallel_env, **config),
        env=functools.partial(coopsearch_v0.env, **config),
    )
    max_cycles_test(module)


def test_max_cycles_of_the_module() -> None:
    max_cycles_test(coopsearch_v0)


@pytest.mark.parametrize("action_mode", ["control", "discrete"])
def test_gymnasium_check_env(action_mode: str) -> None:
    pytest.importorskip("pygame")  # check_env also renders in "human" mode
    env = gymnasium.make(
        coopsearch_env.gym_env.GYM_ENV_ID, action_mode=action_mode, max_steps=CHECKER_MAX_STEPS
    )
    check_env(env.unwrapped)
    env.close()


def test_gymnasium_check_env_without_spec_render_checks() -> None:
    env = coopsearch_env.CoopSearchEnv(n_agents=3, max_steps=CHECKER_MAX_STEPS)
    check_env(env, skip_render_check=True)
    env.close()


def test_gymnasium_make_steps_through_an_episode() -> None:
    env = gymnasium.make(coopsearch_env.gym_env.GYM_ENV_ID, n_agents=4, max_steps=20)
    obs, info = env.reset(seed=0)
    assert obs in env.observation_space and info == {}
    env.action_space.seed(0)
    steps = 0
    while True:
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        steps += 1
        assert obs in env.observation_space
        assert isinstance(reward, float)
        if terminated or truncated:
            break
    assert steps == 20 and truncated
    assert "episode" in info
    env.close()


def test_gym_registration_is_not_repeated() -> None:
    import importlib

    importlib.reload(coopsearch_env)  # must not warn about re-registering (warnings are errors)
    assert coopsearch_env.gym_env.GYM_ENV_ID in gymnasium.registry


@pytest.mark.skipif(not hasattr(pettingzoo, "register"), reason="pettingzoo has no registry")
def test_pettingzoo_registry() -> None:
    par = pettingzoo.make("parallel", "coopsearch_env/coopsearch-v0", n_agents=2)
    assert isinstance(par, coopsearch_env.CoopSearchParallelEnv)
    aec = pettingzoo.make("aec", "coopsearch_env/coopsearch_v0", max_cycles=7, n_agents=2)
    assert isinstance(aec, pettingzoo.AECEnv)
    assert aec.unwrapped.config.max_steps == 7


@pytest.mark.parametrize("action_mode", ["control", "discrete"])
def test_supersuit_vector_env(action_mode: str) -> None:
    supersuit = pytest.importorskip("supersuit")
    n_agents, copies, max_steps = 3, 2, 6
    env = coopsearch_env.parallel_env(
        n_agents=n_agents, max_steps=max_steps, action_mode=action_mode
    )
    vec = supersuit.pettingzoo_env_to_vec_env_v1(env)
    vec = supersuit.concat_vec_envs_v1(vec, copies, num_cpus=0, base_class="gymnasium")
    obs, _ = vec.reset(seed=0)
    obs_dim = env.observation_space("agent_0").shape[0]
    assert obs.shape == (n_agents * copies, obs_dim)
    assert obs.dtype == np.float32
    rng = np.random.default_rng(0)
    for step in range(1, 2 * max_steps + 1):
        actions: np.ndarray = (
            rng.uniform(-1, 1, size=(n_agents * copies, 2)).astype(np.float32)
            if action_mode == "control"
            else rng.integers(0, 11, size=n_agents * copies)
        )
        obs, rewards, _, truncs, _ = vec.step(actions)
        assert obs.shape == (n_agents * copies, obs_dim)
        assert rewards.shape == (n_agents * copies,)
        assert bool(np.all(truncs)) == (step % max_steps == 0)  # auto-reset after truncation
    vec.close()
