from __future__ import annotations

import math
import pydoc
from typing import Any

import numpy as np
import pytest
from gymnasium import spaces

import coopsearch_env
from coopsearch_env.actions import CONTROL_PRIMITIVES, PLANNER_ACTION
from coopsearch_env.policies import RandomSearchPolicy

INFO_KEYS = {
    "reward_uncertainty",
    "reward_target",
    "penalty_agent_collision",
    "penalty_obstacle_collision",
    "agent_collisions",
    "obstacle_collisions",
    "detected_targets",
    "used_planner",
}
PLAN = np.array([0.0, 0.0, 1.0], np.float32)


def two_agents(**kwargs: Any) -> dict[str, Any]:
    """Two agents at explicit poses, far from walls and from each other."""
    base: dict[str, Any] = {
        "n_agents": 2,
        "spawn": "explicit",
        "start_poses": [[50.0, 50.0, 0.0], [100.0, 50.0, 0.0]],
    }
    base.update(kwargs)
    return base


def random_actions(env: coopsearch_env.CoopSearchParallelEnv) -> dict[str, Any]:
    return {a: env.action_space(a).sample() for a in env.agents}


def test_metadata_and_agents(make_env: Any) -> None:
    env = make_env(n_agents=4)
    assert env.metadata["name"] == "coopsearch_v0"
    assert env.metadata["render_modes"] == ["rgb_array", "human"]
    assert env.metadata["is_parallelizable"] is True
    assert env.metadata["render_fps"] == pytest.approx(1.0 / env.config.dt)
    assert env.possible_agents == ["agent_0", "agent_1", "agent_2", "agent_3"]
    assert env.agents == []
    assert env.unwrapped is env
    assert str(env) == "coopsearch_v0"


def test_spaces_are_cached_and_per_agent(make_env: Any) -> None:
    env = make_env(n_agents=3)
    for agent in env.possible_agents:
        assert env.observation_space(agent) is env.observation_space(agent)
        assert env.action_space(agent) is env.action_space(agent)
    assert env.action_space("agent_0") is not env.action_space("agent_1")
    assert env.action_space("agent_0") == env.action_space("agent_1")
    obs_space = env.observation_space("agent_0")
    assert isinstance(obs_space, spaces.Box)
    assert obs_space.dtype == np.float32
    assert obs_space.shape == (env.core.obs_dim,)
    low, high = env.core.obs_bounds()
    assert np.array_equal(obs_space.low, low) and np.array_equal(obs_space.high, high)
    assert env.state_space.shape == (env.core.state_dim,)


@pytest.mark.parametrize("method", ["observation_space", "action_space"])
def test_unknown_agent_space_names_the_agents(make_env: Any, method: str) -> None:
    env = make_env(n_agents=2)
    with pytest.raises(KeyError, match=r"unknown agent 'agent_7'.*agent_0, agent_1"):
        getattr(env, method)("agent_7")


def test_hybrid_is_the_default_action_space(make_env: Any) -> None:
    env = make_env()
    assert env.config.action_mode == "hybrid"
    for agent in env.possible_agents:
        assert env.action_space(agent) == spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
    assert env.action_space("agent_0") == make_env(action_mode="hybrid").action_space("agent_0")


def test_control_action_space(make_env: Any) -> None:
    space = make_env(action_mode="control").action_space("agent_0")
    assert space == spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)


def test_discrete_action_space(make_env: Any) -> None:
    space = make_env(action_mode="discrete").action_space("agent_0")
    assert space == spaces.Discrete(12)
    assert len(CONTROL_PRIMITIVES) == 11
    assert PLANNER_ACTION == len(CONTROL_PRIMITIVES) == 11
    assert space.contains(PLANNER_ACTION) and not space.contains(PLANNER_ACTION + 1)


@pytest.mark.parametrize("action_mode", ["hybrid", "control", "discrete"])
def test_action_space_samples_are_accepted(make_env: Any, action_mode: str) -> None:
    env = make_env(n_agents=4, action_mode=action_mode, max_steps=30)
    env.reset(seed=0)
    for i, agent in enumerate(env.possible_agents):
        env.action_space(agent).seed(i)
    planned = 0
    while env.agents:
        actions = random_actions(env)
        infos = env.step(actions)[4]
        for agent, action in actions.items():
            if action_mode == "hybrid":
                wanted = bool(action[2] > 0)
            else:
                wanted = action_mode == "discrete" and int(action) == PLANNER_ACTION
            assert infos[agent]["used_planner"] is wanted
            planned += wanted
    assert (planned > 0) == (action_mode != "control")


def test_reset_returns_observations_and_infos(make_env: Any) -> None:
    env = make_env(n_agents=3)
    obs, infos = env.reset(seed=3)
    assert env.agents == env.possible_agents
    assert env.agents is not env.possible_agents
    assert set(obs) == set(infos) == set(env.possible_agents)
    for agent, o in obs.items():
        assert o.dtype == np.float32
        assert o in env.observation_space(agent)
        assert infos[agent] == {}


def test_reset_accepts_and_ignores_options(make_env: Any) -> None:
    env = make_env(n_agents=2)
    a, _ = env.reset(seed=1, options={"anything": 1})
    b, _ = env.reset(seed=1)
    assert all(np.array_equal(a[k], b[k]) for k in a)


def test_step_return_types(make_env: Any) -> None:
    env = make_env(n_agents=3, max_steps=10)
    env.reset(seed=0)
    obs, rewards, terms, truncs, infos = env.step(random_actions(env))
    for result in (obs, rewards, terms, truncs, infos):
        assert set(result) == set(env.possible_agents)
    for agent in env.possible_agents:
        assert obs[agent].dtype == np.float32
        assert obs[agent].shape == env.observation_space(agent).shape
        assert type(rewards[agent]) is float
        assert type(terms[agent]) is bool and type(truncs[agent]) is bool
        assert set(infos[agent]) == INFO_KEYS
        for key in ("reward_uncertainty", "reward_target"):
            assert type(infos[agent][key]) is float and infos[agent][key] >= 0.0
        for key in ("penalty_agent_collision", "penalty_obstacle_collision"):
            assert type(infos[agent][key]) is float and infos[agent][key] <= 0.0
        assert type(infos[agent]["agent_collisions"]) is int
        assert type(infos[agent]["obstacle_collisions"]) is int
        assert isinstance(infos[agent]["detected_targets"], list)
        assert type(infos[agent]["used_planner"]) is bool


@pytest.mark.parametrize("action_mode", ["control", "discrete"])
def test_step_return_types_in_other_modes(make_env: Any, action_mode: str) -> None:
    env = make_env(n_agents=3, max_steps=10, action_mode=action_mode)
    env.reset(seed=0)
    infos = env.step(random_actions(env))[4]
    for agent in env.possible_agents:
        assert set(infos[agent]) == INFO_KEYS
        assert type(infos[agent]["used_planner"]) is bool


def test_used_planner_follows_the_hybrid_action(make_env: Any) -> None:
    env = make_env(n_agents=3, max_steps=10)
    env.reset(seed=4)
    pattern = [(True, False, True), (False, False, True), (True, True, False), (False,) * 3]
    for wanted in pattern:
        actions = {
            agent: np.array([0.2, -0.3, 0.5 if on else -0.5], np.float32)
            for agent, on in zip(env.possible_agents, wanted)
        }
        infos = env.step(actions)[4]
        assert tuple(infos[a]["used_planner"] for a in env.possible_agents) == wanted
    # an agent that used the planner once keeps its last plan for inspection
    assert all(plan is not None for plan in env.last_plans().values())


def test_control_mode_never_uses_the_planner(make_env: Any) -> None:
    env = make_env(n_agents=3, max_steps=20, action_mode="control")
    env.reset(seed=1)
    while env.agents:
        infos = env.step(random_actions(env))[4]
        assert not any(info["used_planner"] for info in infos.values())
    assert env.last_plans() == dict.fromkeys(env.possible_agents)
    assert env.core.metrics()["planner_share"] == 0.0


def test_hybrid_off_the_planner_is_exactly_control_mode(make_env: Any) -> None:
    """``a[2] <= 0``: ``a[0]``, ``a[1]`` act exactly as in ``"control"`` mode."""
    config = {"n_agents": 4, "sigma": 4.0, "max_steps": 40, "preset": "obstacles"}
    hybrid = make_env(**config)
    control = make_env(**config, action_mode="control")
    hybrid.reset(seed=6)
    control.reset(seed=6)
    rng = np.random.default_rng(3)
    while hybrid.agents:
        two = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in hybrid.agents}
        three = {a: np.append(v, -rng.uniform(0, 1)).astype(np.float32) for a, v in two.items()}
        a, b = hybrid.step(three), control.step(two)
        for agent in hybrid.possible_agents:
            assert np.array_equal(a[0][agent], b[0][agent])
            assert a[1][agent] == b[1][agent]
            assert a[2][agent] == b[2][agent] and a[3][agent] == b[3][agent]
            assert a[4][agent] == b[4][agent]
    assert np.array_equal(hybrid.state(), control.state())


def test_the_planner_ignores_the_first_two_entries(make_env: Any) -> None:
    config = {"n_agents": 3, "sigma": 2.0, "max_steps": 25}
    env, twin = make_env(**config), make_env(**config)
    env.reset(seed=12)
    twin.reset(seed=12)
    rng = np.random.default_rng(5)
    while env.agents:
        controls = rng.uniform(-1, 1, (2, 3)).astype(np.float32)
        controls[:, 2] = 1.0  # both on the planner, with different (ignored) a[0], a[1]
        other = rng.uniform(-1, 1, 3).astype(np.float32)
        other[2] = -1.0
        a = env.step({"agent_0": controls[0], "agent_1": PLAN, "agent_2": other})
        b = twin.step({"agent_0": controls[1], "agent_1": PLAN.copy(), "agent_2": other})
        for agent in env.possible_agents:
            assert np.array_equal(a[0][agent], b[0][agent])
            assert a[1][agent] == b[1][agent]
            assert a[4][agent] == b[4][agent]
    assert np.array_equal(env.core.poses(), twin.core.poses())


def test_discrete_planner_action_is_the_hybrid_planner(make_env: Any) -> None:
    config = {"n_agents": 3, "sigma": 2.0, "max_steps": 25}
    hybrid = make_env(**config)
    discrete = make_env(**config, action_mode="discrete")
    hybrid.reset(seed=2)
    discrete.reset(seed=2)
    while hybrid.agents:
        a = hybrid.step(dict.fromkeys(hybrid.agents, PLAN))
        b = discrete.step(dict.fromkeys(discrete.agents, PLANNER_ACTION))
        for agent in hybrid.possible_agents:
            assert np.array_equal(a[0][agent], b[0][agent])
            assert a[1][agent] == b[1][agent]
            assert a[4][agent] == b[4][agent]
            assert a[4][agent]["used_planner"] is True
    assert hybrid.core.metrics()["planner_share"] == 1.0


def test_observations_are_fresh_arrays(make_env: Any) -> None:
    env = make_env(n_agents=2)
    first, _ = env.reset(seed=0)
    snapshot = {a: o.copy() for a, o in first.items()}
    second = env.step(random_actions(env))[0]
    third = env.step(random_actions(env))[0]
    for agent in env.possible_agents:
        assert not np.shares_memory(first[agent], second[agent])
        assert not np.shares_memory(second[agent], third[agent])
    # writing into a returned observation changes nothing the env returns later
    second["agent_0"][:] = -7.0
    assert np.array_equal(first["agent_0"], snapshot["agent_0"])
    assert not np.any(env.step(random_actions(env))[0]["agent_0"] == -7.0)


@pytest.mark.parametrize("reward_mode", ["individual", "team"])
def test_rewards_are_the_reported_terms(make_env: Any, reward_mode: str) -> None:
    env = make_env(n_agents=4, reward_mode=reward_mode, max_steps=40)
    env.reset(seed=11)
    nonzero = 0
    while env.agents:
        _, rewards, _, _, infos = env.step(random_actions(env))
        sums = {
            a: sum(
                infos[a][k]
                for k in (
                    "reward_uncertainty",
                    "reward_target",
                    "penalty_agent_collision",
                    "penalty_obstacle_collision",
                )
            )
            for a in infos
        }
        if reward_mode == "individual":
            for agent, reward in rewards.items():
                assert reward == pytest.approx(sums[agent], abs=1e-12)
        else:
            team = sum(sums.values())
            for reward in rewards.values():
                assert reward == pytest.approx(team, abs=1e-12)
        nonzero += any(r != 0.0 for r in rewards.values())
    assert nonzero > 0, "no reward at all in 40 steps of 4 agents"


def test_truncation_at_max_steps(make_env: Any) -> None:
    env = make_env(n_agents=3, max_steps=5)
    env.reset(seed=2)
    for step in range(1, 6):
        assert env.agents == env.possible_agents
        _, _, terms, truncs, infos = env.step(random_actions(env))
        assert env.core.step_count == step
        assert not any(terms.values())
        if step < 5:
            assert not any(truncs.values())
            assert all("episode" not in i for i in infos.values())
    assert all(truncs.values())
    assert env.agents == []
    metrics = env.core.metrics()
    assert set(metrics) >= {"steps", "mean_uncertainty", "coverage", "agent_collisions"}
    for info in infos.values():
        assert info["episode"].keys() == metrics.keys()
        for key, value in metrics.items():
            # undefined metrics (NaN in the core) are None in the info
            assert info["episode"][key] == (None if math.isnan(value) else value), key
    assert infos["agent_0"]["episode"] is not infos["agent_1"]["episode"]


def test_no_termination_by_default_even_when_all_targets_are_found(make_env: Any) -> None:
    env = make_env(n_agents=2, n_targets=1, sensor_radius=190.0, max_steps=4)
    env.reset(seed=0)
    _, _, terms, truncs, infos = env.step(random_actions(env))
    # the sensor covers the whole area: the one target is seen by both agents
    assert {t for i in infos.values() for t in i["detected_targets"]} == {0}
    assert not np.isnan(env.core.time_series()["first_detection_time"]).any()
    assert not any(terms.values()) and not any(truncs.values())
    assert env.agents


def test_termination_when_all_targets_detected(make_env: Any) -> None:
    env = make_env(n_agents=6, n_targets=2, terminate_on_all_detected=True, max_steps=400)
    obs, _ = env.reset(seed=1)
    assert np.isnan(env.core.time_series()["first_detection_time"]).any(), "seed: found at t=0"
    policy = RandomSearchPolicy(env, seed=1)
    steps = 0
    while env.agents:
        obs, _, terms, truncs, infos = env.step(policy(obs))
        steps += 1
        all_found = not np.isnan(env.core.time_series()["first_detection_time"]).any()
        assert all(v == all_found for v in terms.values())
    assert all(terms.values()), "six agents did not find two targets in 400 steps"
    assert not any(truncs.values())
    assert steps < 400
    assert "episode" in infos["agent_0"]
    assert infos["agent_0"]["episode"]["targets_detected"] == 2.0


def test_detected_targets_are_valid_indices(make_env: Any) -> None:
    env = make_env(n_agents=6, n_targets=8, max_steps=80)
    env.reset(seed=5)
    seen: set[int] = set()
    while env.agents:
        infos = env.step(random_actions(env))[4]
        for info in infos.values():
            for target in info["detected_targets"]:
                assert type(target) is int and 0 <= target < 8
                seen.add(target)
    assert seen, "six random agents found no target in 80 steps"


def test_control_mapping_to_physical_speed(make_env: Any) -> None:
    env = make_env(**two_agents(v_min=1.0, v_max=3.0, action_mode="control"))
    dt = env.config.dt
    env.reset(seed=0)
    before = env.core.poses()
    env.step({"agent_0": np.array([-1.0, 0.0], np.float32), "agent_1": [0.0, 0.0]})
    after = env.core.poses()
    assert after[0, 0] - before[0, 0] == pytest.approx(1.0 * dt)  # a0 = -1 -> v_min
    assert after[1, 0] - before[1, 0] == pytest.approx(2.0 * dt)  # a0 = 0 -> midpoint
    assert after[:, 1] == pytest.approx(before[:, 1])
    env.step({"agent_0": np.array([1.0, 0.0]), "agent_1": np.array([0.5, 0.0])})
    again = env.core.poses()
    assert again[0, 0] - after[0, 0] == pytest.approx(3.0 * dt)  # a0 = 1 -> v_max
    assert again[1, 0] - after[1, 0] == pytest.approx(2.5 * dt)


def test_control_mapping_to_steering(make_env: Any) -> None:
    env = make_env(**two_agents(action_mode="control"))
    cfg = env.config
    env.reset(seed=0)
    before = env.core.poses()
    env.step({"agent_0": [1.0, 1.0], "agent_1": [1.0, -0.5]})
    after = env.core.poses()
    rate = cfg.v_max / cfg.wheelbase * cfg.dt
    turn0 = math.remainder(after[0, 2] - before[0, 2], 2 * math.pi)
    turn1 = math.remainder(after[1, 2] - before[1, 2], 2 * math.pi)
    assert turn0 == pytest.approx(rate * math.tan(cfg.phi_max))
    assert turn1 == pytest.approx(rate * math.tan(-0.5 * cfg.phi_max))


def test_discrete_primitives_move_as_documented(make_env: Any) -> None:
    env = make_env(**two_agents(action_mode="discrete"))
    cfg = env.config
    env.reset(seed=0)
    stop, half_straight = 0, CONTROL_PRIMITIVES.index((0.5, 0.0))
    full_left = CONTROL_PRIMITIVES.index((1.0, 1.0))
    before = env.core.poses()
    env.step({"agent_0": stop, "agent_1": np.int64(half_straight)})
    after = env.core.poses()
    assert after[0] == pytest.approx(before[0])
    assert after[1, 0] - before[1, 0] == pytest.approx(0.5 * cfg.v_max * cfg.dt)
    env.step({"agent_0": full_left, "agent_1": stop})
    turned = env.core.poses()
    expected = cfg.v_max / cfg.wheelbase * math.tan(cfg.phi_max) * cfg.dt
    assert math.remainder(turned[0, 2] - after[0, 2], 2 * math.pi) == pytest.approx(expected)


def test_agent_collision_counted_once_per_contact(make_env: Any) -> None:
    env = make_env(
        n_agents=2,
        spawn="explicit",
        start_poses=[[50.0, 50.0, 0.0], [55.0, 50.0, math.pi]],
        action_mode="control",
    )
    penalty = env.config.penalty_agent_collision
    env.reset(seed=0)
    infos = env.step({"agent_0": [1.0, 0.0], "agent_1": [1.0, 0.0]})[4]  # head-on, meet
    assert [infos[a]["agent_collisions"] for a in env.possible_agents] == [1, 1]
    assert infos["agent_0"]["penalty_agent_collision"] == pytest.approx(-penalty)
    infos = env.step({"agent_0": [-1.0, 0.0], "agent_1": [-1.0, 0.0]})[4]  # stay in contact
    assert [infos[a]["agent_collisions"] for a in env.possible_agents] == [0, 0]
    assert infos["agent_0"]["penalty_agent_collision"] == 0.0


def test_wall_stops_the_agent_and_counts(make_env: Any) -> None:
    env = make_env(
        n_agents=2,
        spawn="explicit",
        start_poses=[[1.5, 50.0, math.pi], [100.0, 50.0, 0.0]],
        action_mode="control",
    )
    env.reset(seed=0)
    infos = env.step({"agent_0": [1.0, 0.0], "agent_1": [-1.0, 0.0]})[4]
    pose = env.core.poses()[0]
    assert 0.0 <= pose[0] <= 1.5
    assert pose[1] == pytest.approx(50.0)
    assert infos["agent_0"]["obstacle_collisions"] == 1
    assert infos["agent_0"]["penalty_obstacle_collision"] == pytest.approx(
        -env.config.penalty_obstacle_collision
    )
    assert infos["agent_1"]["obstacle_collisions"] == 0


def test_seeded_resets_and_the_seed_stream(make_env: Any) -> None:
    a, b = make_env(n_agents=3), make_env(n_agents=3)
    first_a, _ = a.reset(seed=42)
    first_b, _ = b.reset(seed=42)
    assert a.last_seed == b.last_seed == 42
    next_a, _ = a.reset()
    next_b, _ = b.reset()
    assert a.last_seed == b.last_seed != 42
    for agent in a.possible_agents:
        assert np.array_equal(first_a[agent], first_b[agent])
        assert np.array_equal(next_a[agent], next_b[agent])
    # the drawn seed is a fresh episode, and reproducible from the explicit seed alone
    assert any(not np.array_equal(first_a[k], next_a[k]) for k in first_a)
    c = make_env(n_agents=3)
    c.reset(seed=42)
    c.reset()
    assert c.last_seed == a.last_seed
    assert np.array_equal(c.core.poses(), a.core.poses())


def test_unseeded_reset_draws_from_entropy(make_env: Any) -> None:
    a, b = make_env(n_agents=3), make_env(n_agents=3)
    a.reset()
    b.reset()
    assert a.last_seed != b.last_seed
    assert not np.array_equal(a.core.poses(), b.core.poses())


def test_different_seeds_give_different_episodes(make_env: Any) -> None:
    env = make_env(n_agents=3)
    env.reset(seed=1)
    poses_1, targets_1 = env.core.poses(), env.core.targets()
    env.reset(seed=2)
    assert not np.array_equal(poses_1, env.core.poses())
    assert not np.array_equal(targets_1, env.core.targets())


def test_state(make_env: Any) -> None:
    env = make_env(n_agents=3)
    with pytest.raises(RuntimeError, match="before reset"):
        env.state()
    env.reset(seed=0)
    state = env.state()
    assert state.dtype == np.float32
    assert state.shape == env.state_space.shape
    assert state in env.state_space
    assert not np.shares_memory(state, env.state())


def test_close_is_idempotent(make_env: Any) -> None:
    env = make_env(n_agents=2)
    env.reset(seed=0)
    env.close()
    env.close()


def test_num_agents(make_env: Any) -> None:
    env = make_env(n_agents=5, max_steps=1)
    assert env.max_num_agents == 5
    env.reset(seed=0)
    assert env.num_agents == 5
    env.step(random_actions(env))
    assert env.num_agents == 0


def test_package_exports() -> None:
    for name in coopsearch_env.__all__:
        assert hasattr(coopsearch_env, name), name
    assert isinstance(coopsearch_env.__version__, str) and coopsearch_env.__version__
    assert coopsearch_env.__version__ == "0.1.0"
    from coopsearch_env import coopsearch_v0

    par = coopsearch_v0.parallel_env(n_agents=2)
    assert isinstance(par, coopsearch_env.CoopSearchParallelEnv)
    aec = coopsearch_v0.env(n_agents=2)
    raw = coopsearch_v0.raw_env(n_agents=2)
    assert isinstance(aec.unwrapped, coopsearch_env.CoopSearchParallelEnv)
    assert isinstance(raw.unwrapped, coopsearch_env.CoopSearchParallelEnv)
    assert coopsearch_env.env is coopsearch_v0.env
    assert coopsearch_env.raw_env is coopsearch_v0.raw_env


@pytest.mark.parametrize("factory", ["parallel_env", "env", "raw_env"])
def test_the_factories_carry_the_environments_documentation(factory: str) -> None:
    """``help(coopsearch_env.parallel_env)`` is the environment's documentation, not one line."""
    function = getattr(coopsearch_env.coopsearch_v0, factory)
    text = pydoc.render_doc(function, renderer=pydoc.plaintext)
    summary = (function.__doc__ or "").splitlines()[0]
    assert summary.startswith("Make the") and summary in text
    for section in (
        "## Action Space",
        "## Observation Space",
        "## Rewards",
        "## Episode End",
        "## Info",
        "## Arguments",
    ):
        assert section in text, section
    assert len(text.splitlines()) > 60
    if factory != "raw_env":
        assert getattr(coopsearch_env, factory) is function
