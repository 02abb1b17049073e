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
    """Random actions; in the planner modes agent_0 is always on the planner and the others
    part of the time, so that a copy is taken with plans in progress."""
    mode = env.config.action_mode
    if mode == "discrete":
        actions: dict[str, Any] = {a: int(rng.integers(0, 12)) for a in env.agents}  # 11: plan
        if "agent_0" in actions:
            actions["agent_0"] = 11
        return actions
    width = 3 if mode == "hybrid" else 2
    actions = {a: rng.uniform(-1, 1, width).astype(np.float32) for a in env.agents}
    if mode == "hybrid" and "agent_0" in actions:
        actions["agent_0"][2] = 1.0
    return actions


@pytest.mark.parametrize("dumper", list(DUMPERS))
@pytest.mark.parametrize(
    "config",
    [
        {"n_agents": 6, "sigma": 4.0},
        {"n_agents": 3, "map_sharing": "perceived", "sigma": 2.0, "action_mode": "discrete"},
        {"preset": "obstacles", "n_agents": 4},
        {"n_agents": 4, "sigma": 4.0, "action_mode": "control"},
        {"n_agents": 4, "replan_every": 5, "planner_cost": "hull", "map_sharing": "global"},
    ],
    ids=["sigma4", "perceived-discrete", "obstacles", "control", "hybrid-replan5"],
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
    np.testing.assert_equal(clone.last_plans(), env.last_plans())
    assert (env.last_plans()["agent_0"] is None) == (env.config.action_mode == "control")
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
    np.testing.assert_equal(clone.last_plans(), env.last_plans())


def test_copy_is_independent_of_the_original() -> None:
    env = coopsearch_env.parallel_env(n_agents=2, max_steps=20)
    env.reset(seed=1)
    clone = pickle.loads(pickle.dumps(env))
    env.step({"agent_0": [1.0, 0.0, 1.0], "agent_1": [1.0, 0.0, -1.0]})
    assert env.core.step_count == 1
    assert clone.core.step_count == 0
    assert env.last_plans()["agent_0"] is not None
    assert clone.last_plans() == {"agent_0": None, "agent_1": None}


def test_pickle_before_reset() -> None:
    env = coopsearch_env.parallel_env(n_agents=3, sigma=2.0)
    clone = pickle.loads(pickle.dumps(env))
    assert clone.config == env.config
    with pytest.raises(RuntimeError, match="before reset"):
        clone.step({a: [0.0, 0.0, 1.0] for a in clone.possible_agents})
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


@pytest.mark.parametrize("teammate_policy", ["random", "idc"])
def test_gym_env_copy_continues_identically(teammate_policy: str) -> None:
    env = coopsearch_env.CoopSearchEnv(
        teammate_policy=teammate_policy, n_agents=4, sigma=4.0, max_steps=40
    )
    env.reset(seed=2)
    for _ in range(9):  # the copy is taken mid-plan (replan_every = 2)
        env.step(np.array([0.4, -0.3, 1.0], np.float32))
    clone = pickle.loads(pickle.dumps(env))
    done = False
    step = 0
    while not done:
        action = np.array([0.1, 0.6, 0.5 if step % 6 < 3 else -0.5], np.float32)
        a, b = env.step(action), clone.step(action)
        assert np.array_equal(a[0], b[0]) and a[1:4] == b[1:4]
        assert a[4] == b[4] and a[4]["used_planner"] is (step % 6 < 3)
        done = a[2] or a[3]
        step += 1
    assert np.array_equal(env.parallel_env.core.poses(), clone.parallel_env.core.poses())


def test_rendering_env_pickles_without_its_window() -> None:
    env = coopsearch_env.parallel_env(n_agents=2, render_mode="rgb_array")
    env.reset(seed=0)
    clone = pickle.loads(pickle.dumps(env))
    frame, copied = env.render(), clone.render()
    assert frame is not None and copied is not None
    assert np.array_equal(frame, copied)


def forged_pickle(env: Any, **changes: Any) -> bytes:
    """A pickle of ``env`` with some entries of its pickled state replaced."""
    state = env.__getstate__()
    state.update(changes)

    class Forged:
        def __reduce__(self) -> tuple[Any, ...]:
            return (object.__new__, (type(env),), state)

    return pickle.dumps(Forged())


@pytest.mark.parametrize(
    ("other", "message"),
    [
        ({"n_agents": 3}, r"n_agents: 3 in the simulator, 2 in the config"),
        ({"n_agents": 2, "sigma": 4.0}, r"sigma: 4\.0 in the simulator, 0\.0 in the config"),
        ({"n_agents": 2, "grid": (10, 5)}, r"grid: \[10, 5\] in the simulator, \[20, 10\]"),
    ],
)
def test_a_simulator_of_another_config_is_refused_at_load(
    other: dict[str, Any], message: str
) -> None:
    env = coopsearch_env.parallel_env(n_agents=2)
    env.reset(seed=0)
    foreign = coopsearch_env.parallel_env(**other)
    foreign.reset(seed=0)
    data = forged_pickle(env, _sim_bytes=foreign.core.to_bytes())
    with pytest.raises(ValueError, match=message):
        pickle.loads(data)
    # the genuine state still loads
    assert pickle.loads(forged_pickle(env)).core.n_agents == 2


def test_agents_that_do_not_match_the_simulator_are_refused_at_load() -> None:
    env = coopsearch_env.parallel_env(n_agents=2, max_steps=3)
    with pytest.raises(ValueError, match="agents"):
        pickle.loads(forged_pickle(env, agents=["agent_0", "agent_1"]))  # before any reset
    env.reset(seed=0)
    for agents in ([], ["agent_0"], ["agent_0", "agent_1", "agent_2"]):
        with pytest.raises(ValueError, match="do not match its simulator"):
            pickle.loads(forged_pickle(env, agents=agents))
    while env.agents:
        env.step({a: [0.0, 0.0, -1.0] for a in env.agents})
    with pytest.raises(ValueError, match="no episode running"):
        pickle.loads(forged_pickle(env, agents=["agent_0", "agent_1"]))


@pytest.mark.parametrize("state", [None, [], {"config": None}])
def test_a_state_that_is_not_an_environment_is_refused(state: Any) -> None:
    env = coopsearch_env.CoopSearchParallelEnv.__new__(coopsearch_env.CoopSearchParallelEnv)
    with pytest.raises(ValueError, match="CoopSearchParallelEnv"):
        env.__setstate__(state)
