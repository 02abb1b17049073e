"""Bad input is rejected with a message naming the problem, and leaves the env untouched."""

from __future__ import annotations

import re
from typing import Any

import numpy as np
import pytest

import coopsearch_env
from coopsearch_env import CoopSearchConfig


def good_control(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return list(rng.uniform(-1, 1, size=(n, 2)).astype(np.float32))


def as_actions(env: coopsearch_env.CoopSearchParallelEnv, values: list[Any]) -> dict[str, Any]:
    return dict(zip(env.possible_agents, values))


@pytest.fixture
def env(make_env: Any) -> coopsearch_env.CoopSearchParallelEnv:
    e: coopsearch_env.CoopSearchParallelEnv = make_env(n_agents=3, max_steps=20)
    e.reset(seed=0)
    return e


@pytest.fixture
def denv(make_env: Any) -> coopsearch_env.CoopSearchParallelEnv:
    e: coopsearch_env.CoopSearchParallelEnv = make_env(
        n_agents=3, max_steps=20, action_mode="discrete"
    )
    e.reset(seed=0)
    return e


# ---------------------------------------------------------------------------- control actions
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("clip", [False, True])
def test_non_finite_actions_are_always_rejected(make_env: Any, bad: float, clip: bool) -> None:
    env = make_env(n_agents=3, clip_actions=clip)
    env.reset(seed=0)
    values = good_control(3)
    values[1] = np.array([0.2, bad], dtype=np.float32)
    with pytest.raises(ValueError, match=r"action of 'agent_1' is not finite.*NaN and inf"):
        env.step(as_actions(env, values))


@pytest.mark.parametrize("value", [[1.5, 0.0], [0.0, -1.01], [-3.0, 2.0]])
def test_out_of_range_control_is_rejected(env: Any, value: list[float]) -> None:
    values = good_control(3)
    values[2] = np.array(value, dtype=np.float64)
    with pytest.raises(ValueError, match=r"action of 'agent_2' is out of range.*\[-1, 1\]"):
        env.step(as_actions(env, values))


def test_out_of_range_control_is_clipped_with_clip_actions(make_env: Any) -> None:
    clipped = make_env(n_agents=2, clip_actions=True, max_steps=5)
    exact = make_env(n_agents=2, max_steps=5)
    clipped.reset(seed=4)
    exact.reset(seed=4)
    clipped.step({"agent_0": [7.0, -3.0], "agent_1": np.array([-2.0, 1.5], np.float32)})
    exact.step({"agent_0": [1.0, -1.0], "agent_1": np.array([-1.0, 1.0], np.float32)})
    assert np.array_equal(clipped.core.poses(), exact.core.poses())


@pytest.mark.parametrize(
    ("value", "problem"),
    [
        (np.zeros(3, np.float32), r"shape \(3,\)"),
        (np.zeros((2, 1), np.float32), r"shape \(2, 1\)"),
        (np.float32(0.5), r"shape \(\)"),
        ([0.1], r"shape \(1,\)"),
        ("ab", "'ab'"),
        (["a", "b"], "dtype <U1"),
        (np.array([True, False]), "dtype bool"),
        ([True, 0.5], "holds True"),
        (None, "is None"),
        ({"v": 1.0}, "not an array of numbers|dtype object"),
    ],
)
def test_wrong_shape_or_dtype_control(env: Any, value: Any, problem: str) -> None:
    values: list[Any] = good_control(3)
    values[0] = value
    with pytest.raises(ValueError, match=rf"action of 'agent_0'.*({problem}).*expected 2 real"):
        env.step(as_actions(env, values))


@pytest.mark.parametrize(
    "value",
    [
        np.array([0.25, -0.5], np.float32),
        np.array([0.25, -0.5], np.float64),
        [0.25, -0.5],
        (0.25, -0.5),
        [1, -1],
    ],
)
def test_accepted_control_forms(make_env: Any, value: Any) -> None:
    env = make_env(n_agents=2)
    twin = make_env(n_agents=2)
    env.reset(seed=1)
    twin.reset(seed=1)
    reference = np.asarray(value, dtype=np.float32)
    env.step({"agent_0": value, "agent_1": value})
    twin.step({"agent_0": reference, "agent_1": reference.copy()})
    assert np.array_equal(env.core.poses(), twin.core.poses())


# ---------------------------------------------------------------------------- discrete actions
@pytest.mark.parametrize("value", [3, np.int64(3), np.int32(3), np.uint8(3), np.array(3)])
def test_accepted_discrete_forms(make_env: Any, value: Any) -> None:
    env = make_env(n_agents=2, action_mode="discrete")
    twin = make_env(n_agents=2, action_mode="discrete")
    env.reset(seed=1)
    twin.reset(seed=1)
    env.step({"agent_0": value, "agent_1": 3})
    twin.step({"agent_0": 3, "agent_1": 3})
    assert np.array_equal(env.core.poses(), twin.core.poses())


@pytest.mark.parametrize(
    ("value", "problem"),
    [
        (True, "the bool True"),
        (np.bool_(False), "the bool False"),
        (3.0, r"3\.0 \(float\)"),
        (np.float32(1.0), r"\(float32\)"),
        ("3", r"'3' \(str\)"),
        (None, r"None \(NoneType\)"),
        (np.array([3]), r"\(ndarray\)"),
    ],
)
def test_wrong_type_discrete(denv: Any, value: Any, problem: str) -> None:
    values: list[Any] = [0, 1, 2]
    values[1] = value
    with pytest.raises(ValueError, match=rf"action of 'agent_1' .*{problem}.*integer in \[0, 10\]"):
        denv.step(as_actions(denv, values))


@pytest.mark.parametrize("value", [-1, 11, 200, np.int64(-5)])
def test_out_of_range_discrete_is_rejected(denv: Any, value: Any) -> None:
    with pytest.raises(ValueError, match=r"action of 'agent_2' is out of range.*\[0, 10\]"):
        denv.step(as_actions(denv, [0, 0, value]))


def test_out_of_range_discrete_is_clipped_with_clip_actions(make_env: Any) -> None:
    clipped = make_env(n_agents=2, action_mode="discrete", clip_actions=True)
    exact = make_env(n_agents=2, action_mode="discrete")
    clipped.reset(seed=4)
    exact.reset(seed=4)
    clipped.step({"agent_0": 99, "agent_1": -4})
    exact.step({"agent_0": 10, "agent_1": 0})
    assert np.array_equal(clipped.core.poses(), exact.core.poses())


# ---------------------------------------------------------------------------- keys and state
def test_missing_agent_key(env: Any) -> None:
    actions = as_actions(env, good_control(3))
    del actions["agent_1"]
    with pytest.raises(
        ValueError, match=r"missing actions for 'agent_1'.*agent_0, agent_1, agent_2"
    ):
        env.step(actions)


def test_unknown_agent_key(env: Any) -> None:
    actions = as_actions(env, good_control(3))
    actions["agent_9"] = np.zeros(2, np.float32)
    with pytest.raises(ValueError, match=r"unknown agent keys 'agent_9'.*agent_0, agent_1"):
        env.step(actions)


def test_missing_and_unknown_keys_together(env: Any) -> None:
    actions: dict[Any, Any] = as_actions(env, good_control(3))
    actions[0] = actions.pop("agent_0")
    with pytest.raises(ValueError, match=r"missing actions for 'agent_0'; unknown agent keys 0"):
        env.step(actions)


def test_actions_must_be_a_dict(env: Any) -> None:
    with pytest.raises(ValueError, match="actions must be a dict"):
        env.step(good_control(3))


def test_step_before_reset(make_env: Any) -> None:
    env = make_env(n_agents=2)
    with pytest.raises(RuntimeError, match=r"step\(\) called before reset\(\)"):
        env.step({"agent_0": [0.0, 0.0], "agent_1": [0.0, 0.0]})


def test_step_after_the_end(make_env: Any) -> None:
    env = make_env(n_agents=2, max_steps=2)
    env.reset(seed=0)
    actions = {"agent_0": [0.0, 0.0], "agent_1": [0.0, 0.0]}
    env.step(actions)
    env.step(actions)
    assert env.agents == []
    with pytest.raises(RuntimeError, match=r"after the episode ended.*call reset\(\)"):
        env.step(actions)
    with pytest.raises(RuntimeError, match="after the episode ended"):
        env.step({})
    env.reset(seed=1)
    env.step(actions)  # a new episode steps again


# ---------------------------------------------------------------------------- seeds
@pytest.mark.parametrize("seed", [True, 1.0, 2.5, "3", [1], np.float64(4.0)])
def test_non_integer_seed_is_rejected(make_env: Any, seed: Any) -> None:
    env = make_env(n_agents=2)
    with pytest.raises(TypeError, match=r"seed must be None or a non-negative int"):
        env.reset(seed=seed)


@pytest.mark.parametrize("seed", [-1, 2**64, -(2**70)])
def test_out_of_range_seed_is_rejected(make_env: Any, seed: int) -> None:
    env = make_env(n_agents=2)
    with pytest.raises(
        ValueError, match=rf"seed must be a non-negative int below 2\*\*64, got {seed}"
    ):
        env.reset(seed=seed)


@pytest.mark.parametrize("seed", [0, 2**64 - 1, np.int64(7), np.uint64(2**63)])
def test_integer_seeds_are_accepted(make_env: Any, seed: Any) -> None:
    env = make_env(n_agents=2)
    env.reset(seed=seed)
    assert env.last_seed == int(seed)


def test_options_must_be_a_dict(make_env: Any) -> None:
    env = make_env(n_agents=2)
    with pytest.raises(TypeError, match="options must be a dict"):
        env.reset(seed=0, options=[1])


# ---------------------------------------------------------------------------- config
@pytest.mark.parametrize(
    ("kwargs", "names"),
    [
        ({"n_agents": 0}, ["n_agents"]),
        ({"sigma": -2.5}, ["sigma"]),
        ({"map_sharing": "radio"}, ["map_sharing", "radio"]),
        ({"action_mode": "joystick"}, ["action_mode", "'control'", "'discrete'"]),
        ({"render_mode": "ascii"}, ["render_mode", "'rgb_array'", "'human'"]),
        ({"preset": "mars"}, ["preset", "'obstacles'"]),
        ({"sigmaa": 1.0}, ["unknown config field", "'sigmaa'", "did you mean 'sigma'"]),
    ],
)
def test_invalid_config_is_rejected_by_the_env(kwargs: dict[str, Any], names: list[str]) -> None:
    with pytest.raises(ValueError, match=re.escape(names[0])) as info:
        coopsearch_env.parallel_env(**kwargs)
    for name in names:
        assert name in str(info.value)


def test_gym_env_rejects_unknown_teammate_policy() -> None:
    with pytest.raises(ValueError, match=r"teammate_policy='idk'.*allowed values: 'random'"):
        coopsearch_env.CoopSearchEnv(teammate_policy="idk")


# ---------------------------------------------------------------------------- untouched state
BAD_CONTROL_STEPS: list[Any] = [
    {"agent_0": [np.nan, 0.0]},
    {"agent_0": [2.0, 0.0]},
    {"agent_0": np.zeros(3)},
    {"agent_0": "fast"},
    {"agent_0": [True, 0.5]},
    {"drop": "agent_2"},
    {"add": "agent_3"},
]


def apply_bad(actions: dict[str, Any], bad: dict[str, Any]) -> dict[str, Any]:
    out = dict(actions)
    if "drop" in bad:
        del out[bad["drop"]]
    elif "add" in bad:
        out[bad["add"]] = np.zeros(2, np.float32)
    else:
        out.update(bad)
    return out


@pytest.mark.parametrize("bad", BAD_CONTROL_STEPS)
def test_a_rejected_step_leaves_the_env_as_it_was(make_env: Any, bad: dict[str, Any]) -> None:
    env = make_env(n_agents=3, sigma=4.0, max_steps=30)
    twin = make_env(n_agents=3, sigma=4.0, max_steps=30)
    env.reset(seed=9)
    twin.reset(seed=9)
    rng = np.random.default_rng(1)
    for step in range(10):
        actions = as_actions(env, list(rng.uniform(-1, 1, (3, 2)).astype(np.float32)))
        if step == 4:
            with pytest.raises(ValueError, match=r"agent_\d"):
                env.step(apply_bad(actions, bad))
            assert env.core.step_count == twin.core.step_count == 4
        a = env.step(actions)
        b = twin.step(actions)
        for agent in env.possible_agents:
            assert np.array_equal(a[0][agent], b[0][agent])
            assert a[1][agent] == b[1][agent]
            assert a[4][agent] == b[4][agent]
    assert np.array_equal(env.state(), twin.state())
    np.testing.assert_equal(env.core.metrics(), twin.core.metrics())  # NaN == NaN here


def test_a_rejected_discrete_step_leaves_the_env_as_it_was(make_env: Any) -> None:
    env = make_env(n_agents=3, action_mode="discrete", sigma=4.0)
    twin = make_env(n_agents=3, action_mode="discrete", sigma=4.0)
    env.reset(seed=9)
    twin.reset(seed=9)
    for bad in (11, -1, 2.0, True, "x"):
        with pytest.raises(ValueError, match="action of 'agent_1'"):
            env.step({"agent_0": 1, "agent_1": bad, "agent_2": 3})
    for actions in (
        {"agent_0": 1, "agent_1": 8, "agent_2": 3},
        {"agent_0": 0, "agent_1": 5, "agent_2": 10},
    ):
        a, b = env.step(actions), twin.step(actions)
        for agent in env.possible_agents:
            assert np.array_equal(a[0][agent], b[0][agent])
            assert a[1][agent] == b[1][agent]


def test_a_rejected_gym_step_leaves_the_env_as_it_was() -> None:
    env = coopsearch_env.CoopSearchEnv(n_agents=4, max_steps=30)
    twin = coopsearch_env.CoopSearchEnv(n_agents=4, max_steps=30)
    env.reset(seed=3)
    twin.reset(seed=3)
    with pytest.raises(ValueError, match="action of 'agent_0'"):
        env.step(np.array([np.nan, 0.0], np.float32))
    for _ in range(8):
        action = np.array([0.5, -0.2], np.float32)
        a, b = env.step(action), twin.step(action)
        assert np.array_equal(a[0], b[0]) and a[1] == b[1]
    env.close()
    twin.close()


def test_config_object_survives_a_rejected_construction() -> None:
    cfg = CoopSearchConfig.from_kwargs(n_agents=2)
    with pytest.raises(ValueError, match="sigma"):
        coopsearch_env.CoopSearchParallelEnv(cfg, sigma=-1.0)
    assert cfg.sigma == 0.0


def test_a_rejected_seed_leaves_the_seed_stream_as_it_was(make_env: Any) -> None:
    env, twin = make_env(n_agents=2), make_env(n_agents=2)
    env.reset(seed=5)
    twin.reset(seed=5)
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=-1)
    with pytest.raises(TypeError, match="seed"):
        env.reset(seed=1.5)
    assert env.last_seed == 5
    env.reset()
    twin.reset()
    assert env.last_seed == twin.last_seed
    assert np.array_equal(env.core.poses(), twin.core.poses())
