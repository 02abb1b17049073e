from __future__ import annotations

import copy
import itertools
import pickle
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from gymnasium import spaces

import coopsearch_env
from coopsearch_env.actions import CONTROL_PRIMITIVES, PLANNER_ACTION
from coopsearch_env.policies import IdcPolicy, Policy, RandomSearchPolicy


def run_lengths(sequence: list[Any]) -> list[int]:
    runs = [1]
    for prev, cur in itertools.pairwise(sequence):
        if np.array_equal(prev, cur):
            runs[-1] += 1
        else:
            runs.append(1)
    return runs


@pytest.mark.parametrize("collision_aware", [True, False])
@pytest.mark.parametrize("action_mode", ["hybrid", "control", "discrete"])
def test_actions_are_always_in_the_action_space(
    make_env: Any, action_mode: str, collision_aware: bool
) -> None:
    env = make_env(n_agents=5, action_mode=action_mode, max_steps=200)
    policy = RandomSearchPolicy(env, seed=0, collision_aware=collision_aware)
    obs, _ = env.reset(seed=0)
    while env.agents:
        actions = policy(obs)
        assert set(actions) == set(env.agents)
        for agent, action in actions.items():
            assert env.action_space(agent).contains(action), (agent, action)
            # random search drives controls only, never the planner
            if action_mode == "hybrid":
                assert action[2] <= 0
            elif action_mode == "discrete":
                assert 0 <= action < PLANNER_ACTION
        obs, _, _, _, infos = env.step(actions)
        assert not any(info["used_planner"] for info in infos.values())
    assert env.core.metrics()["planner_share"] == 0.0


def action_history(env: Any, policy: Any, seed: int) -> dict[str, list[Any]]:
    """Every action of every agent over one whole episode."""
    obs, _ = env.reset(seed=seed)
    history: dict[str, list[Any]] = {a: [] for a in env.possible_agents}
    while env.agents:
        actions = policy(obs)
        for agent, action in actions.items():
            history[agent].append(action)
        obs = env.step(actions)[0]
    return history


@pytest.mark.parametrize("action_mode", ["hybrid", "control"])
def test_controls_are_held_for_2_to_20_steps(make_env: Any, action_mode: str) -> None:
    # without the collision checker: exactly the paper's holds (uniform in 2..20)
    env = make_env(n_agents=4, max_steps=400, action_mode=action_mode)
    policy = RandomSearchPolicy(env, seed=1, collision_aware=False)
    all_runs = []
    for sequence in action_history(env, policy, seed=1).values():
        runs = run_lengths(sequence)
        assert all(2 <= r <= 20 for r in runs[:-1]), runs  # the last run is cut by the end
        assert runs[-1] <= 20
        all_runs.extend(runs[:-1])
    # uniform over 2..20: both short and long holds occur
    assert min(all_runs) <= 4 and max(all_runs) >= 17


def test_collision_aware_holds_are_at_most_20_steps(make_env: Any) -> None:
    # with the checker (the default) a hold may be cut to the free part of its arc, never
    # made longer
    env = make_env(n_agents=4, max_steps=400)
    policy = RandomSearchPolicy(env, seed=1)
    all_runs = []
    for sequence in action_history(env, policy, seed=1).values():
        runs = run_lengths(sequence)
        assert all(1 <= r <= 20 for r in runs), runs
        all_runs.extend(runs[:-1])
    assert max(all_runs) >= 17  # long holds still occur where there is room


def run_random_search(collision_aware: bool, seed: int, **config: Any) -> dict[str, float]:
    env = coopsearch_env.parallel_env(n_agents=6, max_steps=400, **config)
    obs, _ = env.reset(seed=seed)
    policy = RandomSearchPolicy(env, seed=seed, collision_aware=collision_aware)
    while env.agents:
        obs = env.step(policy(obs))[0]
    metrics: dict[str, float] = env.core.metrics()
    env.close()
    return metrics


@pytest.mark.parametrize("preset", ["default", "obstacles"])
def test_the_collision_checker_keeps_random_search_off_the_walls(preset: str) -> None:
    seeds = range(3)
    aware = [run_random_search(True, s, preset=preset) for s in seeds]
    blind = [run_random_search(False, s, preset=preset) for s in seeds]
    hits_aware = np.mean([m["obstacle_collisions"] for m in aware])
    hits_blind = np.mean([m["obstacle_collisions"] for m in blind])
    # without it a held control pins an agent on a wall for many steps (hundreds of hits)
    assert hits_blind > 100
    assert hits_aware < 0.1 * hits_blind, (hits_aware, hits_blind)
    # and the agents get further, covering more of the area
    assert np.mean([m["mean_distance_travelled"] for m in aware]) > np.mean(
        [m["mean_distance_travelled"] for m in blind]
    )
    assert np.mean([m["coverage"] for m in aware]) > np.mean([m["coverage"] for m in blind])


def test_custom_hold_steps_in_discrete_mode(make_env: Any) -> None:
    env = make_env(n_agents=3, action_mode="discrete")
    policy = RandomSearchPolicy(env, hold_steps=(5, 5), seed=2, collision_aware=False)
    obs = dict.fromkeys(env.possible_agents)
    sequence = [policy(obs)["agent_0"] for _ in range(60)]
    for block in range(12):
        chunk = sequence[5 * block : 5 * block + 5]
        assert len(set(chunk)) == 1  # constant within each hold
    assert all(0 <= a < len(CONTROL_PRIMITIVES) for a in sequence)
    assert len(set(sequence)) > 1


@pytest.mark.parametrize("collision_aware", [False, True])
def test_seeded_and_reset(make_env: Any, collision_aware: bool) -> None:
    env = make_env(n_agents=3)
    obs: dict[str, Any] = dict.fromkeys(env.possible_agents)
    if collision_aware:  # the checker reads the agents' poses from their observations
        obs = env.reset(seed=0)[0]
    a = RandomSearchPolicy(env, seed=5, collision_aware=collision_aware)
    b = RandomSearchPolicy(env, seed=5, collision_aware=collision_aware)
    c = RandomSearchPolicy(env, seed=6, collision_aware=collision_aware)
    seq_a = [a(obs) for _ in range(30)]
    seq_b = [b(obs) for _ in range(30)]
    seq_c = [c(obs) for _ in range(30)]
    assert all(np.array_equal(x[k], y[k]) for x, y in zip(seq_a, seq_b) for k in x)
    assert not all(np.array_equal(x[k], y[k]) for x, y in zip(seq_a, seq_c) for k in x)
    a.reset(seed=5)
    again = [a(obs) for _ in range(30)]
    assert all(np.array_equal(x[k], y[k]) for x, y in zip(seq_a, again) for k in x)


@pytest.mark.parametrize("collision_aware", [False, True])
def test_only_requested_agents_and_copies(make_env: Any, collision_aware: bool) -> None:
    env = make_env(n_agents=3)
    obs = env.reset(seed=0)[0]
    policy = RandomSearchPolicy(
        env, agents=["agent_1", "agent_2"], seed=0, collision_aware=collision_aware
    )
    actions = policy({"agent_2": obs["agent_2"]})
    assert list(actions) == ["agent_2"]
    assert actions["agent_2"].shape == (3,)
    actions["agent_2"][:] = 99.0
    assert not np.any(policy({"agent_2": obs["agent_2"]})["agent_2"] == 99.0)
    with pytest.raises(ValueError, match="does not drive 'agent_0'"):
        policy({"agent_0": obs["agent_0"]})
    with pytest.raises(ValueError, match="unknown agents"):
        RandomSearchPolicy(env, agents=["agent_5"])


@pytest.mark.parametrize("hold", [(0, 3), (5, 2), (1.5, 3), (True, 4)])
def test_invalid_hold_steps(make_env: Any, hold: Any) -> None:
    with pytest.raises(ValueError, match="hold_steps"):
        RandomSearchPolicy(make_env(n_agents=2), hold_steps=hold)


@pytest.mark.parametrize("attempts", [0, -1, 1.5, True, "8"])
def test_invalid_attempts(make_env: Any, attempts: Any) -> None:
    with pytest.raises(ValueError, match=r"attempts=.* must be an int >= 1"):
        RandomSearchPolicy(make_env(n_agents=2), attempts=attempts)


def test_one_attempt_is_enough(make_env: Any) -> None:
    env = make_env(n_agents=3, max_steps=40)
    obs, _ = env.reset(seed=0)
    policy = RandomSearchPolicy(env, seed=0, attempts=1)
    while env.agents:
        obs = env.step(policy(obs))[0]


def test_collision_aware_needs_the_coopsearch_env() -> None:
    other = SimpleNamespace(
        possible_agents=["a", "b"],
        action_space=lambda agent: spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32),
    )
    with pytest.raises(ValueError, match=r"collision_aware=True needs the coopsearch"):
        RandomSearchPolicy(other, seed=0)
    policy = RandomSearchPolicy(other, seed=0, collision_aware=False)
    actions = policy({"a": None, "b": None})
    assert set(actions) == {"a", "b"}
    assert all(a.shape == (2,) and a.dtype == np.float32 for a in actions.values())


def test_collision_aware_works_through_wrappers() -> None:
    # the checker finds the config and core of the unwrapped env (e.g. behind the AEC wrapper)
    aec = coopsearch_env.env(n_agents=2, max_steps=5)
    aec.reset(seed=0)
    policy = RandomSearchPolicy(aec, seed=0)
    action = policy({"agent_0": aec.observe("agent_0")})["agent_0"]
    assert aec.action_space("agent_0").contains(action)


def test_policy_protocol(make_env: Any) -> None:
    assert isinstance(RandomSearchPolicy(make_env(n_agents=2)), Policy)
    assert isinstance(IdcPolicy(make_env(n_agents=2)), Policy)


@pytest.mark.parametrize("action_mode", ["hybrid", "discrete"])
def test_idc_policy_asks_for_the_planner_only(make_env: Any, action_mode: str) -> None:
    env = make_env(n_agents=3, action_mode=action_mode, max_steps=6)
    obs, _ = env.reset(seed=0)
    policy = IdcPolicy(env, agents=["agent_0", "agent_2"])
    actions = policy({a: obs[a] for a in ("agent_0", "agent_2")})
    assert list(actions) == ["agent_0", "agent_2"]
    for agent, action in actions.items():
        assert env.action_space(agent).contains(action)
    if action_mode == "hybrid":
        actions["agent_0"][:] = -1.0  # a copy: the next call is not affected
        assert policy({"agent_0": obs["agent_0"]})["agent_0"][2] > 0
    with pytest.raises(ValueError, match="does not drive 'agent_1'"):
        policy({"agent_1": obs["agent_1"]})
    with pytest.raises(ValueError, match="unknown agents"):
        IdcPolicy(env, agents=["agent_7"])
    random = RandomSearchPolicy(env, agents=["agent_1"], seed=0)
    while env.agents:
        actions = policy({a: obs[a] for a in ("agent_0", "agent_2")}) | random(
            {"agent_1": obs["agent_1"]}
        )
        obs, _, _, _, infos = env.step(actions)
        assert [infos[a]["used_planner"] for a in env.possible_agents] == [True, False, True]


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
        env.step(np.array([-1.0, 0.0, -1.0], np.float32))  # the learner stands still (v_min = 0)
    end = env.parallel_env.core.poses()
    assert np.allclose(end[0], start[0])
    assert np.all(np.hypot(*(end[1:] - start[1:])[:, :2].T) > 0.5)
    env.close()


# ------------------------------------------------------------------ the core's random search
def test_random_search_decides_in_the_core_from_the_observation(make_env: Any) -> None:
    # the same observation gives the same decision, whatever the env's true state: the policy
    # reads the agent's own pose from its observation, nothing else
    env = make_env(n_agents=3)
    obs, _ = env.reset(seed=0)
    a = RandomSearchPolicy(env, seed=3)
    b = RandomSearchPolicy(env, seed=3)
    first = a(obs)
    env.step(first)  # the env moves on; b still sees the old observations
    np.testing.assert_equal(b(obs), first)


@pytest.mark.parametrize("copy", [pickle.dumps, copy.deepcopy])
def test_random_search_copies_continue_identically(make_env: Any, copy: Any) -> None:
    env = make_env(n_agents=4, max_steps=120)
    obs, _ = env.reset(seed=5)
    policy = RandomSearchPolicy(env, seed=5)
    for _ in range(7):  # part-way through some holds
        obs = env.step(policy(obs))[0]
    clone = pickle.loads(copy(policy)) if copy is pickle.dumps else copy(policy)
    for _ in range(60):
        actions = policy(obs)
        np.testing.assert_equal(clone(obs), actions)
        obs = env.step(actions)[0]


def test_random_search_seeds(make_env: Any) -> None:
    env = make_env(n_agents=2)
    obs, _ = env.reset(seed=0)

    def draws(seed: Any) -> list[dict[str, Any]]:
        policy = RandomSearchPolicy(env, seed=seed, collision_aware=False)
        return [policy(obs) for _ in range(40)]

    np.testing.assert_equal(draws(2**64 - 1), draws(np.uint64(2**64 - 1)))
    sequence = np.random.SeedSequence([7, 0x7EA3])
    np.testing.assert_equal(draws(sequence), draws(np.random.SeedSequence([7, 0x7EA3])))
    for bad in (-1, 2**64, 1.5, True, "3"):
        with pytest.raises(ValueError, match=r"seed="):
            RandomSearchPolicy(env, seed=bad)


def test_bad_observations_raise_and_change_nothing(make_env: Any) -> None:
    env = make_env(n_agents=3)
    obs, _ = env.reset(seed=1)
    policy = RandomSearchPolicy(env, seed=1)
    twin = RandomSearchPolicy(env, seed=1)
    bad = dict(obs) | {"agent_1": obs["agent_1"][:-1]}
    with pytest.raises(ValueError, match="observation"):
        policy(bad)
    with pytest.raises(ValueError, match="observation"):
        policy({"agent_0": None})
    for _ in range(30):
        np.testing.assert_equal(policy(obs), twin(obs))


def test_limits_of_the_core_are_value_errors(make_env: Any) -> None:
    env = make_env(n_agents=2)
    with pytest.raises(ValueError, match="hold_steps"):
        RandomSearchPolicy(env, hold_steps=(1, 10**6))
    with pytest.raises(ValueError, match="attempts"):
        RandomSearchPolicy(env, attempts=10**6)


def test_other_envs_get_actions_inside_their_bounds() -> None:
    other = SimpleNamespace(
        possible_agents=["a", "b"],
        action_space=lambda agent: spaces.Box(
            np.array([0.0, 10.0, -2.0]), np.array([1.0, 20.0, 2.0]), dtype=np.float64
        ),
    )
    policy = RandomSearchPolicy(other, seed=0, collision_aware=False)
    seen = np.array([policy({"a": None})["a"] for _ in range(200)])
    assert seen.dtype == np.float64
    assert other.action_space("a").contains(seen[0])
    assert (seen[:, 0] >= 0).all() and (seen[:, 0] <= 1).all() and seen[:, 0].std() > 0.1
    assert (seen[:, 1] >= 10).all() and (seen[:, 1] <= 20).all()
    assert (seen[:, 2] == -2.0).all()  # the planner flag's lowest value: never the planner
    small = SimpleNamespace(
        possible_agents=["a"], action_space=lambda agent: spaces.Discrete(4, start=1)
    )
    policy = RandomSearchPolicy(small, seed=0, collision_aware=False)
    assert {policy({"a": None})["a"] for _ in range(200)} == {1, 2, 3, 4}
    wide = SimpleNamespace(
        possible_agents=["a"], action_space=lambda agent: spaces.Box(-1, 1, shape=(4,))
    )
    with pytest.raises(ValueError, match=r"Box\(-1, 1, \(2,\)\)"):
        RandomSearchPolicy(wide, collision_aware=False)
