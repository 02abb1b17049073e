"""The classical reference policies (lawnmower, greedy) and the policy factory."""

from __future__ import annotations

import copy
import pickle
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from coopsearch_env.actions import PLANNER_ACTION
from coopsearch_env.classical import GreedyPolicy, LawnmowerPolicy
from coopsearch_env.policies import (
    BUILTIN_POLICIES,
    LEARNED_POLICIES,
    POLICIES,
    IdcPolicy,
    Policy,
    RandomSearchPolicy,
    is_learned,
    make_policy,
    policy_config,
)

CLASSICAL = [LawnmowerPolicy, GreedyPolicy]


def run_episode(env: Any, policy: Any, seed: int) -> dict[str, float]:
    """One episode; checks every action against the action space on the way."""
    observations, _ = env.reset(seed=seed)
    policy.reset(seed)
    while env.agents:
        actions = policy(observations)
        assert set(actions) == set(env.agents)
        for agent, action in actions.items():
            assert env.action_space(agent).contains(action), (agent, action)
        observations, _, _, _, infos = env.step(actions)
        assert not any(info["used_planner"] for info in infos.values())
    return dict(env.core.metrics())


@pytest.mark.parametrize("cls", CLASSICAL, ids=lambda c: c.__name__)
@pytest.mark.parametrize("action_mode", ["hybrid", "control", "discrete"])
def test_actions_stay_in_the_action_space_for_a_whole_episode(
    make_env: Any, cls: type, action_mode: str
) -> None:
    env = make_env(n_agents=6, action_mode=action_mode, preset="obstacles")
    policy = cls(env, seed=0)
    assert isinstance(policy, Policy)
    metrics = run_episode(env, policy, seed=3)
    assert metrics["steps"] == env.config.max_steps
    assert metrics["planner_share"] == 0.0


@pytest.mark.parametrize("cls", CLASSICAL, ids=lambda c: c.__name__)
def test_hybrid_actions_never_ask_for_the_planner(make_env: Any, cls: type) -> None:
    for mode in ("hybrid", "discrete"):
        env = make_env(n_agents=3, action_mode=mode, max_steps=20)
        observations, _ = env.reset(seed=1)
        for action in cls(env)(observations).values():
            if mode == "hybrid":
                assert action[2] == -1.0
            else:
                assert action != PLANNER_ACTION


@pytest.mark.parametrize("cls", CLASSICAL, ids=lambda c: c.__name__)
@pytest.mark.parametrize("action_mode", ["hybrid", "control", "discrete"])
def test_strange_observations_still_give_valid_actions(
    make_env: Any, cls: type, action_mode: str
) -> None:
    env = make_env(n_agents=4, action_mode=action_mode, preset="obstacles")
    env.reset(seed=0)
    policy = cls(env)
    space = env.observation_space("agent_0")
    space.seed(7)
    for k in range(50):
        observations = {a: space.sample() for a in env.possible_agents}
        observations["agent_1"] = np.full(space.shape, np.nan, dtype=np.float32)
        observations["agent_2"] = np.full(space.shape, np.inf if k % 2 else -np.inf)
        observations["agent_3"] = np.zeros(space.shape)  # cos = sin = 0: no heading
        for agent, action in policy(observations).items():
            assert env.action_space(agent).contains(action), (k, agent, action)


@pytest.mark.parametrize("cls", CLASSICAL, ids=lambda c: c.__name__)
@pytest.mark.parametrize("preset", ["default", "obstacles"])
def test_agents_keep_off_walls_and_obstacles(make_env: Any, cls: type, preset: str) -> None:
    env = make_env(n_agents=8, preset=preset, max_steps=300)
    for seed in range(3):
        assert run_episode(env, cls(env), seed)["obstacle_collisions"] == 0, seed


@pytest.mark.parametrize("cls", CLASSICAL, ids=lambda c: c.__name__)
def test_same_seed_same_episode_and_reset_forgets(make_env: Any, cls: type) -> None:
    env = make_env(n_agents=5, max_steps=150)
    policy = cls(env, seed=4)
    first = run_episode(env, policy, seed=11)
    run_episode(env, policy, seed=12)  # a different episode in between
    again = run_episode(env, policy, seed=11)
    fresh = run_episode(env, cls(env, seed=4), seed=11)
    np.testing.assert_equal(first, again)  # NaN (e.g. a target never found) equals NaN here
    np.testing.assert_equal(first, fresh)


def test_lawnmower_covers_more_than_random_in_the_open_field(make_env: Any) -> None:
    # 60 steps (30 s): lawnmower scans about 0.95 of the cells, random search about 0.65
    env = make_env(n_agents=6, max_steps=60)
    seeds = range(4)
    lawn = np.mean([run_episode(env, LawnmowerPolicy(env), s)["coverage"] for s in seeds])
    rand = np.mean(
        [run_episode(env, RandomSearchPolicy(env, seed=s), s)["coverage"] for s in seeds]
    )
    assert lawn >= rand + 0.15, (lawn, rand)


def test_greedy_lowers_uncertainty_more_than_random(make_env: Any) -> None:
    env = make_env(n_agents=6, max_steps=100)
    seeds = range(3)
    greedy = np.mean([run_episode(env, GreedyPolicy(env), s)["mean_uncertainty"] for s in seeds])
    rand = np.mean(
        [run_episode(env, RandomSearchPolicy(env, seed=s), s)["mean_uncertainty"] for s in seeds]
    )
    assert greedy <= rand - 0.05, (greedy, rand)


def test_lawnmower_agents_settle_in_their_own_band(make_env: Any) -> None:
    n = 6
    env = make_env(n_agents=n, max_steps=200)
    policy = LawnmowerPolicy(env)
    assert policy.orientation == "vertical"  # 150 m x 100 m: bands cut the long side
    observations, _ = env.reset(seed=5)
    xs = []
    while env.agents:
        observations, *_ = env.step(policy(observations))
        xs.append(env.core.poses()[:, 0].copy())
    late = np.asarray(xs[100:])  # after every agent has reached its band
    band = env.config.width / n
    for i in range(n):
        inside = (late[:, i] >= i * band) & (late[:, i] <= (i + 1) * band)
        assert inside.mean() > 0.8, (i, inside.mean())


def test_policies_drive_a_subset_and_reject_strangers(make_env: Any) -> None:
    env = make_env(n_agents=4)
    observations, _ = env.reset(seed=0)
    for cls in CLASSICAL:
        policy = cls(env, agents=["agent_1", "agent_3"])
        actions = policy({a: observations[a] for a in ("agent_3",)})
        assert list(actions) == ["agent_3"]
        with pytest.raises(ValueError, match="does not drive"):
            policy({"agent_0": observations["agent_0"]})
        with pytest.raises(ValueError, match="unknown agents"):
            cls(env, agents=["agent_9"])


def test_bad_parameters_are_rejected(make_env: Any) -> None:
    env = make_env(n_agents=2)
    with pytest.raises(ValueError, match="orientation"):
        LawnmowerPolicy(env, orientation="diagonal")
    with pytest.raises(ValueError, match="horizon"):
        GreedyPolicy(env, horizon=0)


# ----------------------------------------------------------------------------- make_policy
def test_make_policy_builds_every_builtin(make_env: Any) -> None:
    kinds = {"random": RandomSearchPolicy, "idc": IdcPolicy, "idc-paper": IdcPolicy}
    kinds |= {"lawnmower": LawnmowerPolicy, "greedy": GreedyPolicy}
    assert set(BUILTIN_POLICIES) == set(kinds)
    for name, kind in kinds.items():
        env = make_env(n_agents=3, **policy_config(name))
        assert isinstance(make_policy(name, env, seed=1), kind)


def test_the_registry_is_the_one_list_of_policy_names(make_env: Any) -> None:
    """Every name the package, the rollout and the scripts know comes from ``POLICIES``: each
    builds through ``make_policy`` on the env its config fields give, and the views of it
    (``BUILTIN_POLICIES``, ``LEARNED_POLICIES``, ``ROLLOUT_POLICIES``) follow its entries."""
    from coopsearch_env import rollout
    from coopsearch_env.learned import LearnedPolicy, shipped_path

    assert set(POLICIES) == {*BUILTIN_POLICIES, *LEARNED_POLICIES}
    assert rollout.ROLLOUT_POLICIES == BUILTIN_POLICIES  # each has a core driver
    for name, spec in POLICIES.items():
        assert spec.name == name and spec.kind in ("planner", "scripted", "learned")
        # a learned policy adds the observation parts its weights were trained on
        assert spec.config.items() <= policy_config(name).items()
        assert policy_config(name) is not spec.config
        if spec.kind != "learned":
            assert policy_config(name) == spec.config
        assert is_learned(name) == (spec.kind == "learned") == (name in LEARNED_POLICIES)
        assert rollout.batched(name)
        if spec.kind == "learned" and not shipped_path(name).is_file():
            continue
        env = make_env(n_agents=3, **policy_config(name))
        policy = make_policy(name, env, seed=1)
        kind = {"planner": IdcPolicy, "learned": LearnedPolicy}.get(spec.kind)
        assert isinstance(policy, kind or (RandomSearchPolicy, LawnmowerPolicy, GreedyPolicy))
    # the two IDC names share the core's driver, on the planner variant their config names
    assert POLICIES["idc"].rollout == POLICIES["idc-paper"].rollout == "idc"
    assert is_learned("some/actor.npz") and not is_learned("idc")


def test_the_scripted_policies_do_not_import_the_registry() -> None:
    """``classical.py`` and ``_scripted.py`` sit below ``policies.py``: nothing in them, at the
    top or inside a function, imports it (the circle that made ``classical.py`` import
    ``policies.py`` inside functions)."""
    import ast

    import coopsearch_env

    folder = Path(coopsearch_env.__file__).parent
    for name in ("classical.py", "_scripted.py"):
        tree = ast.parse((folder / name).read_text())
        imported = {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)} | {
            a.name for node in ast.walk(tree) if isinstance(node, ast.Import) for a in node.names
        }
        assert "coopsearch_env.policies" not in imported, name


def test_make_policy_unknown_name_lists_the_allowed_ones(make_env: Any) -> None:
    env = make_env(n_agents=3)
    for bad in ("lawnmover", "", "idc random"):
        with pytest.raises(ValueError, match="unknown policy") as info:
            make_policy(bad, env, seed=0)
        assert all(name in str(info.value) for name in BUILTIN_POLICIES)
    with pytest.raises(ValueError, match="cannot import module 'nomodule_xyz'"):
        make_policy("nomodule_xyz:thing", env, seed=0)
    with pytest.raises(ValueError, match="has no 'Nothing'"):
        make_policy("coopsearch_env.policies:Nothing", env, seed=0)


def test_make_policy_dotted_path(make_env: Any) -> None:
    env = make_env(n_agents=3)
    policy = make_policy("coopsearch_env.classical:GreedyPolicy", env, seed=2)
    assert isinstance(policy, GreedyPolicy)
    with pytest.raises(ValueError, match="not callable"):
        make_policy("coopsearch_env.policies:BUILTIN_POLICIES", env, seed=2)


def test_make_policy_from_a_saved_policy_file(make_env: Any, tmp_path: Path) -> None:
    env = make_env(n_agents=3)
    good = tmp_path / "my_policy.py"
    good.write_text(
        textwrap.dedent(
            """
            from coopsearch_env.classical import GreedyPolicy

            def make_policy(env, seed):
                return GreedyPolicy(env, seed=seed, horizon=2)
            """
        )
    )
    policy = make_policy(str(good), env, seed=5)
    assert isinstance(policy, GreedyPolicy) and policy.horizon == 2
    empty = tmp_path / "empty.py"
    empty.write_text("x = 1\n")
    with pytest.raises(ValueError, match="defines no make_policy"):
        make_policy(str(empty), env, seed=5)
    with pytest.raises(ValueError, match="does not exist"):
        make_policy(str(tmp_path / "missing.py"), env, seed=5)
    wrong = tmp_path / "wrong.py"
    wrong.write_text("def make_policy(env, seed):\n    return 42\n")
    with pytest.raises(ValueError, match="no reset"):
        make_policy(str(wrong), env, seed=5)


# ------------------------------------------------------------------ the core's controllers
@pytest.mark.parametrize("cls", CLASSICAL, ids=lambda c: c.__name__)
def test_copies_continue_identically(make_env: Any, cls: type) -> None:
    env = make_env(n_agents=4, max_steps=150, preset="obstacles")
    obs, _ = env.reset(seed=2)
    policy = cls(env)
    for _ in range(25):  # lawnmower legs part-way done
        obs = env.step(policy(obs))[0]
    clones = [pickle.loads(pickle.dumps(policy)), copy.deepcopy(policy)]
    for _ in range(60):
        actions = policy(obs)
        for clone in clones:
            np.testing.assert_equal(clone(obs), actions)
        obs = env.step(actions)[0]


def test_decisions_come_from_the_observations_only(make_env: Any) -> None:
    env = make_env(n_agents=3)
    obs, _ = env.reset(seed=4)
    for cls in CLASSICAL:
        first = cls(env)(obs)
        env.reset(seed=9)  # another state: the policy sees only the observations it is given
        np.testing.assert_equal(cls(env)(obs), first)
        env.reset(seed=4)


def test_bad_parameters_of_the_core_are_value_errors(make_env: Any) -> None:
    env = make_env(n_agents=2)
    for kwargs in ({"lane_spacing": 0.0}, {"lane_spacing": 1e-6}, {"end_margin": -1.0}):
        with pytest.raises(ValueError, match=next(iter(kwargs))):
            LawnmowerPolicy(env, **kwargs)
    with pytest.raises(ValueError, match="lookahead"):
        LawnmowerPolicy(env, lookahead="far")
    with pytest.raises(ValueError, match="horizon"):
        GreedyPolicy(env, horizon=100_000)
    env.reset(seed=0)
    policy = GreedyPolicy(env)
    with pytest.raises(ValueError, match="observation of 'agent_0'"):
        policy({"agent_0": np.zeros(3)})
