"""Same seed and same actions: the same episode, every observation, reward and info exactly.

The episodes mix agents on and off the IDC planner (``"hybrid"``, the default mode): the
planner's randomness, its plans carried across steps and its switching on and off must all
repeat exactly.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
import pytest

import coopsearch_env
from coopsearch_env.actions import PLANNER_ACTION
from coopsearch_env.policies import IdcPolicy, RandomSearchPolicy

Episode = list[tuple[Any, ...]]


class MixedActions:
    """Seeded actions for every mode; in the planner modes each agent switches between the
    planner and random controls.

    Agent ``i`` holds "on the planner" or "off" for 1 to 15 steps at a time (so plans are
    followed across replans as well as dropped mid-plan), on with probability
    ``i / (n - 1)`` per switch (agent 0 never, the last agent always). In ``"hybrid"`` mode the
    controls are random in every step, ``a[2]`` is a random number of the wanted sign (the
    planner's controls must not depend on the ignored ``a[0]``, ``a[1]``).
    """

    def __init__(self, env: coopsearch_env.CoopSearchParallelEnv, seed: int) -> None:
        self.mode = env.config.action_mode
        self.rng = np.random.default_rng(seed)
        n = len(env.possible_agents)
        self.p_on = {a: i / max(n - 1, 1) for i, a in enumerate(env.possible_agents)}
        self.on = dict.fromkeys(env.possible_agents, False)
        self.left = dict.fromkeys(env.possible_agents, 0)

    def __call__(self, agents: list[str]) -> dict[str, Any]:
        rng = self.rng
        actions: dict[str, Any] = {}
        for agent in agents:
            if self.left[agent] <= 0:
                self.on[agent] = bool(rng.random() < self.p_on[agent])
                self.left[agent] = int(rng.integers(1, 16))
            self.left[agent] -= 1
            if self.mode == "control":
                actions[agent] = rng.uniform(-1, 1, 2).astype(np.float32)
            elif self.mode == "discrete":
                primitive = int(rng.integers(0, PLANNER_ACTION))
                actions[agent] = PLANNER_ACTION if self.on[agent] else primitive
            else:
                action = rng.uniform(-1, 1, 3).astype(np.float32)
                action[2] = rng.uniform(1e-3, 1.0) if self.on[agent] else rng.uniform(-1.0, 0.0)
                actions[agent] = action
        return actions


def uses_planner(mode: str, action: Any) -> bool:
    if mode == "discrete":
        return bool(action == PLANNER_ACTION)
    return mode == "hybrid" and bool(action[2] > 0)


def run_episode(seed: int, action_seed: int, **config: Any) -> tuple[Episode, dict[str, Any]]:
    """Every reset/step result of a seeded episode of :class:`MixedActions`, checking on the
    way that ``used_planner`` is exactly the planner request; plus a summary at the end."""
    env = coopsearch_env.parallel_env(**config)
    obs, infos = env.reset(seed=seed)
    record: Episode = [(obs, infos)]
    chooser = MixedActions(env, action_seed)
    mode = env.config.action_mode
    on = off = 0
    while env.agents:
        actions = chooser(env.agents)
        result = env.step(actions)
        for agent, action in actions.items():
            used = result[4][agent]["used_planner"]
            assert used is uses_planner(mode, action), (agent, action)
            on += used
            off += not used
        record.append((*result, actions))
    metrics = env.core.metrics()
    assert metrics["planner_share"] == pytest.approx(on / (on + off), abs=1e-12)
    summary = {
        "metrics": metrics,
        "series": env.core.time_series(),
        "state": env.state(),
        "poses": env.core.poses(),
        "plans": env.last_plans(),
        "planner": (on, off),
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


def test_mixed_actions_put_some_agents_on_the_planner_part_of_the_time() -> None:
    env = coopsearch_env.parallel_env(n_agents=10, max_steps=400)
    chooser = MixedActions(env, 7)
    steps = [chooser(env.possible_agents) for _ in range(400)]
    share = {a: np.mean([s[a][2] > 0 for s in steps]) for a in env.possible_agents}
    assert share["agent_0"] == 0.0 and share["agent_9"] == 1.0
    assert sum(0.0 < v < 1.0 for v in share.values()) >= 6, share
    switches = sum((x[a][2] > 0) != (y[a][2] > 0) for x, y in itertools.pairwise(steps) for a in x)
    assert switches >= 50


@pytest.mark.parametrize("action_mode", ["hybrid", "control", "discrete"])
def test_full_episodes_are_identical_for_the_same_seed(action_mode: str) -> None:
    config = {"n_agents": 10, "sigma": 4.0, "max_steps": 400, "action_mode": action_mode}
    first, summary_1 = run_episode(123, 7, **config)
    second, summary_2 = run_episode(123, 7, **config)
    assert len(first) == 401  # the reset and 400 steps
    assert_same(first, second)
    assert_same(summary_1, summary_2)
    on, off = summary_1["planner"]
    assert on + off == 4000
    if action_mode == "control":
        assert on == 0
    else:
        # about half of the agent-steps on the planner, the rest on controls
        assert 0.25 * 4000 < on < 0.75 * 4000, (on, off)
        assert summary_1["plans"]["agent_9"] is not None
        assert summary_1["plans"]["agent_0"] is None  # agent 0 never asks for the planner


def test_full_episodes_with_perceived_maps_are_identical() -> None:
    config = {"n_agents": 6, "sigma": 4.0, "map_sharing": "perceived", "max_steps": 400}
    a, b = run_episode(5, 5, **config), run_episode(5, 5, **config)
    assert_same(a, b)
    assert a[1]["planner"][0] > 0


def test_full_episodes_with_obstacles_and_other_planner_settings_are_identical() -> None:
    config = {
        "preset": "obstacles",
        "sigma": 2.0,
        "planner_cost": "hull",
        "planner_sampling": "uniform",
        "neighbor_guess": "constant_velocity",
        "replan_every": 3,
        "max_steps": 200,
    }
    a, b = run_episode(17, 3, **config), run_episode(17, 3, **config)
    assert_same(a, b)
    assert a[1]["planner"][0] > 0


def test_the_planner_part_depends_on_the_world_seed() -> None:
    # the same actions (all on the planner) in two worlds: different plans, different poses
    def run(seed: int) -> list[np.ndarray]:
        env = coopsearch_env.parallel_env(n_agents=4, max_steps=20)
        obs, _ = env.reset(seed=seed)
        policy = IdcPolicy(env)
        poses = []
        while env.agents:
            obs = env.step(policy(obs))[0]
            poses.append(env.core.poses())
        return poses

    a, b, c = run(31), run(31), run(32)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[-1], c[-1])


def test_different_seeds_give_different_episodes() -> None:
    config = {"n_agents": 10, "sigma": 4.0, "max_steps": 30}
    a, _ = run_episode(1, 7, **config)
    b, _ = run_episode(2, 7, **config)
    assert not np.array_equal(a[0][0]["agent_0"], b[0][0]["agent_0"])
    assert any(not np.array_equal(x[0]["agent_3"], y[0]["agent_3"]) for x, y in zip(a[1:], b[1:]))
    # agent 9 is on the planner all the time: its plans differ with the world
    assert any(not np.array_equal(x[0]["agent_9"], y[0]["agent_9"]) for x, y in zip(a[1:], b[1:]))


def test_noise_depends_on_the_seed_only() -> None:
    # same world seed, same actions: the sigma=4 perception noise repeats exactly
    config = {"n_agents": 10, "sigma": 4.0, "max_steps": 50}
    a, _ = run_episode(77, 1, **config)
    b, _ = run_episode(77, 1, **config)
    c, _ = run_episode(78, 1, **config)
    assert_same(a, b)
    assert any(not np.array_equal(x[0]["agent_0"], y[0]["agent_0"]) for x, y in zip(a, c))


@pytest.mark.parametrize("action_mode", ["hybrid", "control", "discrete"])
def test_random_policy_episode_is_reproducible(action_mode: str) -> None:
    def run(seed: int) -> list[np.ndarray]:
        env = coopsearch_env.parallel_env(n_agents=6, max_steps=60, action_mode=action_mode)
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


@pytest.mark.parametrize("teammate_policy", ["random", "idc"])
def test_gym_env_is_reproducible_from_the_reset_seed(teammate_policy: str) -> None:
    def run(seed: int) -> list[Any]:
        env = coopsearch_env.CoopSearchEnv(
            teammate_policy=teammate_policy, n_agents=5, sigma=2.0, max_steps=40
        )
        out: list[Any] = [env.reset(seed=seed)]
        done = False
        step = 0
        while not done:
            # the learner: on the planner for 6 steps, then on a control for 4, and so on
            on = step % 10 < 6
            action = np.array([0.3, 0.1, 0.5 if on else -0.5], np.float32)
            obs, reward, terminated, truncated, info = env.step(action)
            assert info["used_planner"] is on
            out.append((obs, reward, terminated, truncated, info))
            done = terminated or truncated
            step += 1
        out.append(env.parallel_env.core.poses())
        env.close()
        return out

    assert_same(run(8), run(8))
    assert not np.array_equal(run(8)[-1], run(9)[-1])
