"""Whole episodes without a Python step loop (``coopsearch_env.rollout``) are the episodes the
ParallelEnv gives with the same policy, bit for bit."""

from __future__ import annotations

import json
import re
from typing import Any

import numpy as np
import pytest
from helpers import played_env

from coopsearch_env import _core
from coopsearch_env._scripted import in_mode
from coopsearch_env.config import CoopSearchConfig
from coopsearch_env.policies import policy_config
from coopsearch_env.rollout import ROLLOUT_POLICIES, batched, run_episodes

SEEDS = [3, 1_000_017]
POLICIES = [*ROLLOUT_POLICIES, "learned", "learned-hybrid"]


def config_for(policy: str, **fields: Any) -> CoopSearchConfig:
    mode = "control" if policy == "learned" else "hybrid"
    fields = {"n_agents": 4, "max_steps": 60, "action_mode": mode, **fields}
    return CoopSearchConfig.from_kwargs(**fields, **policy_config(policy))


def stepped(config: CoopSearchConfig, policy: str, seed: int) -> tuple[dict[str, float], Any]:
    """The episode as the ParallelEnv plays it."""
    env = played_env(config, policy, seed)
    return dict(env.core.metrics()), env.core.time_series()


@pytest.mark.parametrize("policy", POLICIES)
def test_a_rollout_is_the_parallel_env_episode(policy: str) -> None:
    config = config_for(policy)
    episodes = run_episodes(config, policy, SEEDS)
    assert [e.seed for e in episodes] == SEEDS
    for episode in episodes:
        metrics, series = stepped(config, policy, episode.seed)
        np.testing.assert_equal(episode.metrics, metrics)  # NaN (never detected) equals NaN
        assert set(episode.series) == set(series)
        for name, values in series.items():
            np.testing.assert_array_equal(episode.series[name], values, err_msg=name)
    # different seeds, different worlds
    assert episodes[0].metrics != episodes[1].metrics


@pytest.mark.parametrize("policy", ["idc", "random", "learned"])
def test_threads_do_not_change_a_rollout(policy: str) -> None:
    config = config_for(policy)
    one = run_episodes(config, policy, SEEDS, num_threads=1)
    two = run_episodes(config, policy, SEEDS[::-1], num_threads=2)[::-1]
    np.testing.assert_equal([e.metrics for e in one], [e.metrics for e in two])


def test_the_discrete_mode_rolls_out_too() -> None:
    config = config_for("greedy", action_mode="discrete")
    (episode,) = run_episodes(config, "greedy", [9])
    np.testing.assert_equal(episode.metrics, stepped(config, "greedy", 9)[0])


def test_bad_rollouts_are_refused_with_the_allowed_values() -> None:
    with pytest.raises(ValueError, match="planner_variant='paper'"):
        run_episodes(config_for("idc"), "idc-paper", [1])
    with pytest.raises(ValueError, match="planner_variant='tuned'"):
        run_episodes(config_for("idc-paper"), "idc", [1])
    with pytest.raises(ValueError, match="allowed: idc, idc-paper"):
        run_episodes(config_for("idc"), "coopsearch_env.policies:RandomSearchPolicy", [1])
    with pytest.raises(ValueError, match=r"seeds\[0\]=-1 is outside \[0, 2\*\*64 - 1\]"):
        run_episodes(config_for("idc"), "idc", [-1])
    with pytest.raises(ValueError, match="hybrid"):
        run_episodes(config_for("idc", action_mode="control"), "idc", [1])
    with pytest.raises(ValueError, match="allowed: idc, random, lawnmower, greedy"):
        _core.rollout(config_for("idc").to_core_json(), "lawnmover", [1])
    with pytest.raises(ValueError, match="action_mode"):
        _core.rollout(in_mode(config_for("idc").to_core_json(), "steer"), "idc", [1])
    assert run_episodes(config_for("idc"), "idc", []) == []


def test_every_binding_reads_the_mode_from_the_config() -> None:
    """rollout and the three scripted controllers take no mode beside the config: they act in
    the config's action_mode, and a name the core does not know is refused as the config
    parser refuses it, naming the allowed modes (before, each took a mode argument of its own
    and parsed it apart from the config)."""
    text = config_for("idc").to_core_json()
    with pytest.raises(TypeError, match="action_mode"):
        _core.rollout(text, "random", [1], action_mode="control")  # type: ignore[call-arg]
    controllers = _core.ScriptedController
    calls = {
        "rollout": lambda config: _core.rollout(config, "random", [1])[0],
        "random_search": lambda config: controllers.random_search(
            config, 4, (1, 8), False, 1, None, 1, 0
        ),
        "lawnmower": lambda config: controllers.lawnmower(config, "auto", None, None, None),
        "greedy": lambda config: controllers.greedy(config, 10, 4),
    }
    bad = in_mode(text, "steer")
    with pytest.raises(ValueError, match="`hybrid`, `control`, `discrete`") as parsed:
        _core.validate_config_json(bad)
    for name, call in calls.items():
        with pytest.raises(ValueError, match=f"^{re.escape(str(parsed.value))}$"):
            call(bad)
        for mode in ("hybrid", "control", "discrete"):
            made = call(in_mode(text, mode))
            if name == "rollout":
                assert json.loads(made.config_json())["action_mode"] == mode
            else:
                assert made.action_mode == mode
    assert batched("learned") and batched("w.npz") and not batched("my_module:policy")
