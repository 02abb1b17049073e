"""Infos: :class:`FlatInfos` keeps one layout of numbers from reset (zeros) to the last step,
the same keys and types throughout, which is what TorchRL's ``PettingZooWrapper`` needs (it
builds its info spec from the reset infos and writes every step's infos into it); the plain
environment's reset infos stay empty (SuperSuit lays them over the last step's)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import coopsearch_env
from coopsearch_env import FlatInfos

MODES = ["hybrid", "control", "discrete"]


def episode(env: Any, seed: int) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The reset infos and every step's infos of a seeded episode with random actions (the
    planner part of the time)."""
    _, reset_infos = env.reset(seed=seed)
    for agent in env.possible_agents:
        env.action_space(agent).seed(seed)
    steps = []
    while env.agents:
        actions = {a: env.action_space(a).sample() for a in env.agents}
        steps.append(env.step(actions)[4])
    return reset_infos, steps


def test_plain_reset_infos_stay_empty() -> None:
    """SuperSuit's vector env lays the reset infos over the last step's infos: keys at reset
    would hide that step's terms (tests/test_checkers.py checks ``used_planner`` there)."""
    env = coopsearch_env.parallel_env(n_agents=3)
    assert env.reset(seed=0)[1] == {a: {} for a in env.possible_agents}


def torchrl_like_spec(infos: dict[str, dict[str, Any]]) -> dict[str, dict[str, tuple[int, ...]]]:
    """What TorchRL's PettingZooWrapper takes from the reset infos: per agent and key, the
    shape of ``torch.as_tensor(value)`` (here numpy's, for numbers only)."""
    spec = {}
    for agent, info in infos.items():
        shapes = {}
        for key, value in info.items():
            assert isinstance(value, (bool, int, float)), (key, value)  # a tensor can hold it
            shapes[key] = np.asarray(value).shape
        spec[agent] = shapes
    return spec


@pytest.mark.parametrize("action_mode", MODES)
def test_flat_infos_keep_one_layout_of_numbers(action_mode: str) -> None:
    env = FlatInfos(
        coopsearch_env.parallel_env(
            n_agents=4, max_steps=40, action_mode=action_mode, n_targets=8, sensor_radius=30.0
        )
    )
    reset_infos, steps = episode(env, seed=5)
    spec = torchrl_like_spec(reset_infos)
    for k, infos in enumerate(steps):
        assert torchrl_like_spec(infos) == spec, k  # the same keys and shapes at every step
        for agent, info in infos.items():  # and the same types, in the same order
            assert list(info) == list(reset_infos[agent])
            assert [type(v) for v in info.values()] == [
                type(v) for v in reset_infos[agent].values()
            ], k
    metric_names = list(env.unwrapped.core.metrics())
    assert env.metric_names == tuple(metric_names)
    for info in reset_infos.values():
        assert info["reward_uncertainty"] == 0.0 and info["used_planner"] is False
        assert info["detected_targets"] == 0
        assert all(math.isnan(info[f"episode_{m}"]) for m in metric_names)
    assert sum(info[a]["detected_targets"] for info in steps for a in info) > 0
    for infos in steps[:-1]:
        assert all(math.isnan(i["episode_mean_uncertainty"]) for i in infos.values())
    metrics = env.unwrapped.core.metrics()
    for info in steps[-1].values():
        for name in metric_names:
            np.testing.assert_equal(info[f"episode_{name}"], metrics[name])  # NaN == NaN


def test_flat_infos_carry_the_same_steps_as_the_env() -> None:
    config = {"n_agents": 3, "max_steps": 15}
    flat = FlatInfos(coopsearch_env.parallel_env(**config))
    plain = coopsearch_env.parallel_env(**config)
    _, flat_steps = episode(flat, seed=2)
    _, plain_steps = episode(plain, seed=2)
    for a, b in zip(flat_steps, plain_steps):
        for agent in a:
            for key in ("reward_uncertainty", "penalty_obstacle_collision", "used_planner"):
                assert a[agent][key] == b[agent][key]
            assert a[agent]["detected_targets"] == len(b[agent]["detected_targets"])
    assert flat.possible_agents == plain.possible_agents
    assert flat.unwrapped.core.step_count == 15
    assert flat.observation_space("agent_0") == plain.observation_space("agent_0")
    assert np.array_equal(flat.state(), plain.state())


def test_flat_infos_pass_pettingzoos_api_test() -> None:
    parallel_api_test(FlatInfos(coopsearch_env.parallel_env(n_agents=3, max_steps=20)), 30)


def test_flat_infos_wrap_only_this_environment() -> None:
    with pytest.raises(TypeError, match="FlatInfos wraps a coopsearch_env parallel environment"):
        FlatInfos(object())  # type: ignore[arg-type]


# TorchRL warns that it was tested with another pettingzoo version than the one installed
@pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested using version:UserWarning")
def test_torchrls_pettingzoo_wrapper_carries_the_flat_infos() -> None:
    pytest.importorskip("torchrl")
    from torchrl.envs import PettingZooWrapper

    config = {"n_agents": 3, "max_steps": 10, "action_mode": "control"}
    inner = coopsearch_env.parallel_env(**config)
    env = PettingZooWrapper(FlatInfos(inner), seed=4)
    info_keys = set(env.observation_spec["agent", "info"].keys())
    assert {"reward_uncertainty", "detected_targets", "episode_mean_uncertainty"} <= info_keys
    rollout = env.rollout(10, break_when_any_done=True)
    assert rollout.batch_size[0] == 10 and bool(rollout["next", "done"][-1])
    info = rollout["next", "agent", "info"]
    # the same episode outside TorchRL: the terms and the last step's metrics match
    plain = coopsearch_env.parallel_env(**config)
    plain.reset(seed=inner.last_seed)  # the rollout's episode (TorchRL resets more than once)
    for k, actions in enumerate(rollout["agent", "action"].numpy()):
        infos = plain.step(dict(zip(plain.possible_agents, actions)))[4]
        got = info["reward_uncertainty"][k].numpy()
        want = [infos[a]["reward_uncertainty"] for a in plain.possible_agents]
        np.testing.assert_allclose(got, want, rtol=1e-6)
    metric = plain.core.metrics()["mean_uncertainty"]
    np.testing.assert_allclose(info["episode_mean_uncertainty"][-1].numpy(), metric, rtol=1e-6)
    assert bool(info["episode_mean_uncertainty"][:-1].isnan().all())
