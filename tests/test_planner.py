"""The IDC planner as an action: same dynamics and rewards, inspection, and IDC against random."""

from __future__ import annotations

import pickle
from typing import Any

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import coopsearch_env
from coopsearch_env.actions import PLANNER_ACTION
from coopsearch_env.policies import IdcPolicy, RandomSearchPolicy

PLAN = np.array([0.0, 0.0, 1.0], dtype=np.float32)


def test_hybrid_is_the_default_and_discrete_has_the_planner_last() -> None:
    env = coopsearch_env.parallel_env(n_agents=2)
    space = env.action_space("agent_0")
    assert isinstance(space, gymnasium.spaces.Box) and space.shape == (3,)
    discrete = coopsearch_env.parallel_env(n_agents=2, action_mode="discrete")
    assert discrete.action_space("agent_0").n == PLANNER_ACTION + 1 == 12


def test_infos_say_who_used_the_planner_and_plans_are_readable() -> None:
    env = coopsearch_env.parallel_env(n_agents=3, max_steps=20)
    env.reset(seed=1)
    assert env.last_plans() == {"agent_0": None, "agent_1": None, "agent_2": None}
    before = env.core.poses()
    actions = {
        "agent_0": PLAN,
        "agent_1": np.array([0.5, 0.0, -1.0], dtype=np.float32),
        "agent_2": PLAN,
    }
    _, _, _, _, infos = env.step(actions)
    assert [infos[a]["used_planner"] for a in env.agents] == [True, False, True]
    plans = env.last_plans()
    assert plans["agent_1"] is None
    for index in (0, 2):
        plan = plans[f"agent_{index}"]
        assert plan is not None
        chosen = plan["chosen"]
        assert chosen.dtype == np.float64 and chosen.shape[1] == 3
        assert chosen.shape[0] == plan["controls"].shape[0] + 1
        np.testing.assert_allclose(chosen[0], before[index], atol=1e-12)
        # the first planned step is exactly where the agent went
        np.testing.assert_allclose(chosen[1], env.core.poses()[index], atol=1e-9)
        assert len(plan["candidates"]) == len(plan["scores"]) >= 1
        assert all(c.shape[1] == 3 for c in plan["candidates"])
        assert plan["chosen_index"] is not None
        assert plan["evaluations"] == len(plan["candidates"]) * len(plan["guesses"])


def test_an_agent_on_the_planner_has_exactly_the_dynamics_and_rewards_of_any_other() -> None:
    """Replay the planner's controls as plain controls in a twin: identical outcomes."""
    config: dict[str, Any] = {"n_agents": 4, "sigma": 2.0, "max_steps": 40}
    planned = coopsearch_env.parallel_env(**config)
    replayed = coopsearch_env.parallel_env(**config, action_mode="control")
    planned.reset(seed=8)
    replayed.reset(seed=8)
    v_min, v_max, phi_max = 0.0, 5.0, 0.6
    rng = np.random.default_rng(0)
    while planned.agents:
        others = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in planned.agents[1:]}
        p_obs, p_rew, _, _, p_info = planned.step(
            {"agent_0": PLAN}
            | {a: np.append(v, -1.0).astype(np.float32) for a, v in others.items()}
        )
        v, phi = planned.core.last_plan(0)["controls"][
            (planned.core.step_count - 1) % planned.config.replan_every
        ]
        a0 = np.array([2 * (v - v_min) / (v_max - v_min) - 1, phi / phi_max], dtype=np.float64)
        r_obs, r_rew, _, _, r_info = replayed.step({"agent_0": a0.astype(np.float32)} | others)
        np.testing.assert_allclose(p_obs["agent_0"], r_obs["agent_0"], atol=1e-5)
        np.testing.assert_allclose(planned.core.poses(), replayed.core.poses(), atol=1e-6)
        for agent in planned.possible_agents:
            assert p_rew[agent] == pytest.approx(r_rew[agent], abs=1e-9)
            assert p_info[agent]["agent_collisions"] == r_info[agent]["agent_collisions"]


def test_discrete_planner_action_and_idc_policy() -> None:
    env = coopsearch_env.parallel_env(n_agents=3, action_mode="discrete", max_steps=10)
    obs, _ = env.reset(seed=2)
    policy = IdcPolicy(env)
    actions = policy(obs)
    assert set(actions.values()) == {PLANNER_ACTION}
    _, _, _, _, infos = env.step(actions)
    assert all(info["used_planner"] for info in infos.values())
    with pytest.raises(ValueError, match="hybrid"):
        IdcPolicy(coopsearch_env.parallel_env(n_agents=2, action_mode="control"))


def test_planning_is_deterministic_and_survives_pickling() -> None:
    def run(env: Any, steps: int) -> list[Any]:
        out = []
        for _ in range(steps):
            obs, rew, _, _, _ = env.step(dict.fromkeys(env.agents, PLAN))
            out.append((obs, rew))
        return out

    a = coopsearch_env.parallel_env(n_agents=5, sigma=4.0, max_steps=60)
    b = coopsearch_env.parallel_env(n_agents=5, sigma=4.0, max_steps=60)
    a.reset(seed=11)
    b.reset(seed=11)
    first_a, first_b = run(a, 9), run(b, 9)  # stop mid-plan (replan_every = 4)
    copy = pickle.loads(pickle.dumps(a))
    rest_a, rest_copy = run(a, 30), run(copy, 30)
    for (oa, ra), (ob, rb) in zip(first_a + rest_a, first_b + rest_copy, strict=True):
        assert ra == rb
        for agent in oa:
            assert np.array_equal(oa[agent], ob[agent])


def test_render_draws_the_plans() -> None:
    plain = coopsearch_env.parallel_env(n_agents=2, render_mode="rgb_array", max_steps=5)
    planning = coopsearch_env.parallel_env(n_agents=2, render_mode="rgb_array", max_steps=5)
    plain.reset(seed=3)
    planning.reset(seed=3)
    planning.step(dict.fromkeys(planning.agents, PLAN))
    plan = planning.core.last_plan(0)
    assert plan is not None
    frame = planning.render()
    # a point of the chosen branch far from the agent, in agent 0's palette colour
    x, y, _ = plan["chosen"][-1]
    row, col = int((100.0 - y) * 4.0), int(x * 4.0)
    patch = frame[max(row - 2, 0) : row + 3, max(col - 2, 0) : col + 3].reshape(-1, 3)
    assert (patch == np.array([230, 85, 13], dtype=np.uint8)).all(axis=1).any()


def test_gymnasium_env_with_idc_teammates_passes_check_env() -> None:
    env = gymnasium.make("coopsearch_env/CoopSearch-v0", teammate_policy="idc", n_agents=3)
    check_env(env.unwrapped, skip_render_check=True)
    env.reset(seed=0)
    _, _, _, _, info = env.step(env.action_space.sample())
    assert "used_planner" in info
    env.close()


def run_trials(policy: str, seeds: range, **config: Any) -> dict[str, float]:
    """Mean M'[eta] and collisions over seeded episodes of one policy."""
    uncertainty, agent_hits, wall_hits = [], [], []
    for seed in seeds:
        env = coopsearch_env.parallel_env(**config)
        obs, _ = env.reset(seed=seed)
        chooser = IdcPolicy(env) if policy == "idc" else RandomSearchPolicy(env, seed=seed)
        while env.agents:
            obs, _, _, _, _ = env.step(chooser(obs))
        summary = env.core.metrics()
        uncertainty.append(summary["mean_uncertainty"])
        agent_hits.append(summary["agent_collisions"])
        wall_hits.append(summary["obstacle_collisions"])
    return {
        "mean_uncertainty": float(np.mean(uncertainty)),
        "agent_collisions": float(np.mean(agent_hits)),
        "collisions": float(np.mean(agent_hits) + np.mean(wall_hits)),
    }


@pytest.mark.parametrize("sigma", [0.0, 4.0])
def test_idc_beats_random_search(sigma: float) -> None:
    """20 seeded trials each, n = 6, the paper's setting otherwise (200 s episodes)."""
    seeds = range(100, 120)
    idc = run_trials("idc", seeds, n_agents=6, sigma=sigma)
    random = run_trials("random", seeds, n_agents=6, sigma=sigma)
    # M'[eta]: IDC at least 0.1 below random (see the README for the measured gap)
    assert idc["mean_uncertainty"] < random["mean_uncertainty"] - 0.1, (idc, random)
    # collisions (agent-agent and wall/obstacle): IDC at most half of random's
    assert idc["collisions"] < 0.5 * random["collisions"], (idc, random)


def test_idc_paper_runs_the_papers_planner_and_the_name_must_match_the_env() -> None:
    from coopsearch_env.policies import make_policy, policy_config

    tuned = coopsearch_env.parallel_env(n_agents=4, max_steps=40)
    paper = coopsearch_env.parallel_env(n_agents=4, max_steps=40, **policy_config("idc-paper"))
    assert paper.config.planner_variant == "paper" and tuned.config.planner_variant == "tuned"
    # a policy name never runs the other variant unnoticed
    with pytest.raises(ValueError, match="planner_variant"):
        make_policy("idc-paper", tuned)
    with pytest.raises(ValueError, match="planner_variant"):
        make_policy("idc", paper)
    traces = {}
    for name, env in (("idc", tuned), ("idc-paper", paper)):
        policy = make_policy(name, env, seed=5)
        obs, _ = env.reset(seed=5)
        poses, alone, together = [], 0, 0
        while env.agents:
            obs, *_ = env.step(policy(obs))
            poses.append(env.core.poses())
            for plan in env.last_plans().values():
                if plan is None or plan["chosen_index"] is None or name != "idc-paper":
                    continue
                if len(plan["guesses"]) == 0:
                    # nobody perceived: the paper has no rule, every candidate ties at 0
                    assert list(plan["scores"]) == [0.0] * len(plan["scores"])
                    assert plan["chosen_index"] == 0
                    alone += 1
                else:
                    assert plan["chosen_index"] == int(np.argmax(plan["scores"]))
                    together += 1
        traces[name] = np.array(poses)
        if name == "idc-paper":
            assert alone > 0 and together > 0, (alone, together)
    # the same world, another planner: the episodes part ways
    assert not np.array_equal(traces["idc"], traces["idc-paper"])
