from __future__ import annotations

import itertools
from typing import Any

import numpy as np
import pytest

import coopsearch_env
from coopsearch_env.actions import CONTROL_PRIMITIVES
from coopsearch_env.policies import Policy, RandomSearchPolicy


def run_lengths(sequence: list[Any]) -> list[int]:
    runs = [1]
    for prev, cur in itertools.pairwise(sequence):
        if np.array_equal(prev, cur):
            runs[-1] += 1
        else:
            runs.append(1)
    return runs


@pytest.mark.parametrize("action_mode", ["control", "discrete"])
def test_actions_are_always_in_the_action_space(make_env: Any, action_mode: str) -> None:
    env = make_env(n_agents=5, action_mode=action_mode, max_steps=200)
    policy = RandomSearchPolicy(env, seed=0)
    obs, _ = env.reset(seed=0)
    while env.agents:
        actions = policy(obs)
        assert set(actions) == set(env.agents)
        for agent, action in actions.items():
            assert env.action_space(agent).contains(action), (agent, action)
        obs = env.step(actions)[0]


def test_controls_are_held_for_2_to_20_steps(make_env: Any) -> None:
    env = make_env(n_agents=4, max_steps=400)
    policy = RandomSearchPolicy(env, seed=1)
    obs, _ = env.reset(seed=1)
    history: dict[str, list[np.ndarray]] = {a: [] for a in env.possible_agents}
    while env.agents:
        actions = policy(obs)
        for agent, action in actions.items():
            history[agent].append(action)
        obs = env.step(actions)[0]
    all_runs = []
    for sequence in history.values():
        runs = run_lengths(sequence)
        assert all(2 <= r <= 20 for r in runs[:-1]), runs  # the last run is cut by the end
        assert runs[-1] <= 20
        all_runs.extend(runs[:-1])
    # uniform over 2..20: both short and long holds occur
    assert min(all_runs) <= 4 and max(all_runs) >= 17


def test_custom_hold_steps_in_discrete_mode(make_env: Any) -> None:
    env = make_env(n_agents=3, action_mode="discrete")
    policy = RandomSearchPolicy(env, hold_steps=(5, 5), seed=2)
    obs = dict.fromkeys(env.possible_agents)
    sequence = [policy(obs)["agent_0"] for _ in range(60)]
    for block in range(12):
        chunk = sequence[5 * block : 5 * block + 5]
        assert len(set(chunk)) == 1  # constant within each hold
    assert all(0 <= a < len(CONTROL_PRIMITIVES) for a in sequence)
    assert len(set(sequence)) > 1


def test_seeded_and_reset(make_env: Any) -> None:
    env = make_env(n_agents=3)
    obs = dict.fromkeys(env.possible_agents)
    a = RandomSearchPolicy(env, seed=5)
    b = RandomSearchPolicy(env, seed=5)
    c = RandomSearchPolicy(env, seed=6)
    seq_a = [a(obs) for _ in range(30)]
    seq_b = [b(obs) for _ in range(30)]
    seq_c = [c(obs) for _ in range(30)]
    assert all(np.array_equal(x[k], y[k]) for x, y in zip(seq_a, seq_b) for k in x)
    assert not all(np.array_equal(x[k], y[k]) for x, y in zip(seq_a, seq_c) for k in x)
    a.reset(seed=5)
    again = [a(obs) for _ in range(30)]
    assert all(np.array_equal(x[k], y[k]) for x, y in zip(seq_a, again) for k in x)


def test_only_requested_agents_and_copies(make_env: Any) -> None:
    env = make_env(n_agents=3)
    policy = RandomSearchPolicy(env, agents=["agent_1", "agent_2"], seed=0)
    actions = policy({"agent_2": None})
    assert list(actions) == ["agent_2"]
    actions["agent_2"][:] = 99.0
    assert not np.any(policy({"agent_2": None})["agent_2"] == 99.0)
    with pytest.raises(ValueError, match="does not drive 'agent_0'"):
        policy({"agent_0": None})
    with pytest.raises(ValueError, match="unknown agents"):
        RandomSearchPolicy(env, agents=["agent_5"])


@pytest.mark.parametrize("hold", [(0, 3), (5, 2), (1.5, 3), (True, 4)])
def test_invalid_hold_steps(make_env: Any, hold: Any) -> None:
    with pytest.raises(ValueError, match="hold_steps"):
        RandomSearchPolicy(make_env(n_agents=2), hold_steps=hold)


def test_policy_protocol(make_env: Any) -> None:
    assert isinstance(RandomSearchPolicy(make_env(n_agents=2)), Policy)


def test_random_search_moves_the_agents(make_env: Any) -> None:
    env = make_env(n_agents=3, max_steps=50)
    policy = RandomSearchPolicy(env, seed=0)
    obs, _ = env.reset(seed=0)
    start = env.core.poses()
    while env.agents:
        obs = env.step(policy(obs))[0]
    travelled = np.hypot(*(env.core.poses() - start)[:, :2].T)
    assert np.all(travelled > 1.0)


def test_gym_teammates_follow_the_random_policy() -> None:
    env = coopsearch_env.CoopSearchEnv(n_agents=3, max_steps=30)
    env.reset(seed=0)
    start = env.parallel_env.core.poses()
    for _ in range(30):
        env.step(np.array([-1.0, 0.0], np.float32))  # the learner stands still (v_min = 0)
    end = env.parallel_env.core.poses()
    assert np.allclose(end[0], start[0])
    assert np.all(np.hypot(*(end[1:] - start[1:])[:, :2].T) > 0.5)
    env.close()
