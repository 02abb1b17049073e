"""Bad input is rejected with a message naming the problem, and leaves the env untouched."""

from __future__ import annotations

import re
from typing import Any

import numpy as np
import pytest

import coopsearch_env
from coopsearch_env import CoopSearchConfig
from coopsearch_env.actions import PLANNER_ACTION

#: What the error messages say an action of each Box mode must be (the allowed values).
CONTROL_EXPECTED = "expected 2 real numbers in [-1, 1] (a float32/float64 array of shape (2,))"
HYBRID_EXPECTED = (
    "expected 3 real numbers in [-1, 1] (a float32/float64 array of shape (3,)): "
    "speed, steering, and > 0 to use the IDC planner"
)
DISCRETE_EXPECTED = (
    "expected an integer in [0, 11] (Python int or numpy integer; 11 = use the IDC planner)"
)


def good_control(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return list(rng.uniform(-1, 1, size=(n, 2)).astype(np.float32))


def good_hybrid(n: int, seed: int = 0) -> list[np.ndarray]:
    """Random hybrid actions; agent 0 on the planner, agent 1 not, the others at random."""
    rng = np.random.default_rng(seed)
    values = rng.uniform(-1, 1, size=(n, 3)).astype(np.float32)
    values[0, 2] = 0.75
    if n > 1:
        values[1, 2] = -0.25
    return list(values)


def as_actions(env: coopsearch_env.CoopSearchParallelEnv, values: list[Any]) -> dict[str, Any]:
    return dict(zip(env.possible_agents, values))


def raises_naming(agent: str, problem: str, expected: str) -> Any:
    """``pytest.raises(ValueError)`` whose message names the agent, the problem and (verbatim)
    the allowed values."""
    return pytest.raises(
        ValueError, match=rf"action of '{agent}'.*({problem}).*{re.escape(expected)}"
    )


@pytest.fixture
def env(make_env: Any) -> coopsearch_env.CoopSearchParallelEnv:
    """The default ("hybrid") mode."""
    e: coopsearch_env.CoopSearchParallelEnv = make_env(n_agents=3, max_steps=20)
    assert e.config.action_mode == "hybrid"
    e.reset(seed=0)
    return e


@pytest.fixture
def cenv(make_env: Any) -> coopsearch_env.CoopSearchParallelEnv:
    e: coopsearch_env.CoopSearchParallelEnv = make_env(
        n_agents=3, max_steps=20, action_mode="control"
    )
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
    env = make_env(n_agents=3, clip_actions=clip, action_mode="control")
    env.reset(seed=0)
    values = good_control(3)
    values[1] = np.array([0.2, bad], dtype=np.float32)
    with pytest.raises(ValueError, match=r"action of 'agent_1' is not finite.*NaN and inf"):
        env.step(as_actions(env, values))


@pytest.mark.parametrize("value", [[1.5, 0.0], [0.0, -1.01], [-3.0, 2.0]])
def test_out_of_range_control_is_rejected(cenv: Any, value: list[float]) -> None:
    values = good_control(3)
    values[2] = np.array(value, dtype=np.float64)
    with pytest.raises(ValueError, match=r"action of 'agent_2' is out of range.*\[-1, 1\]"):
        cenv.step(as_actions(cenv, values))


def test_out_of_range_control_is_clipped_with_clip_actions(make_env: Any) -> None:
    clipped = make_env(n_agents=2, clip_actions=True, max_steps=5, action_mode="control")
    exact = make_env(n_agents=2, max_steps=5, action_mode="control")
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
def test_wrong_shape_or_dtype_control(cenv: Any, value: Any, problem: str) -> None:
    values: list[Any] = good_control(3)
    values[0] = value
    with raises_naming("agent_0", problem, CONTROL_EXPECTED):
        cenv.step(as_actions(cenv, values))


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
    env = make_env(n_agents=2, action_mode="control")
    twin = make_env(n_agents=2, action_mode="control")
    env.reset(seed=1)
    twin.reset(seed=1)
    reference = np.asarray(value, dtype=np.float32)
    env.step({"agent_0": value, "agent_1": value})
    twin.step({"agent_0": reference, "agent_1": reference.copy()})
    assert np.array_equal(env.core.poses(), twin.core.poses())


# ---------------------------------------------------------------------------- hybrid actions
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("index", [0, 1, 2])
@pytest.mark.parametrize("clip", [False, True])
def test_non_finite_hybrid_actions_are_always_rejected(
    make_env: Any, bad: float, index: int, clip: bool
) -> None:
    env = make_env(n_agents=3, clip_actions=clip)
    env.reset(seed=0)
    values = good_hybrid(3)
    values[1] = np.array([0.2, -0.4, 0.6], dtype=np.float32)
    values[1][index] = bad
    with raises_naming("agent_1", r"is not finite.*NaN and inf are never allowed", HYBRID_EXPECTED):
        env.step(as_actions(env, values))
    assert env.core.step_count == 0


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize(
    "value",
    [
        [1.5, 0.0, -1.0],
        [0.0, -1.01, 1.0],
        [0.0, 0.0, 1.01],  # only the planner entry out of range
        [0.0, 0.0, -2.0],
        [-3.0, 2.0, 5.0],
        [5.0, 0.0, 1.0],  # on the planner a[0], a[1] are ignored, but must still be valid
    ],
)
def test_out_of_range_hybrid_is_rejected(env: Any, value: list[float], dtype: Any) -> None:
    values = good_hybrid(3)
    values[2] = np.array(value, dtype=dtype)
    with raises_naming(
        "agent_2", "is out of range", HYBRID_EXPECTED + " (or pass clip_actions=True to clip)"
    ):
        env.step(as_actions(env, values))
    assert env.core.step_count == 0


def test_out_of_range_hybrid_lists_are_rejected(env: Any) -> None:
    values: list[Any] = good_hybrid(3)
    values[0] = [0.0, 0.0, 1.5]
    with raises_naming("agent_0", "is out of range", HYBRID_EXPECTED):
        env.step(as_actions(env, values))


def test_out_of_range_hybrid_is_clipped_with_clip_actions(make_env: Any) -> None:
    clipped = make_env(n_agents=3, clip_actions=True, max_steps=5)
    exact = make_env(n_agents=3, max_steps=5)
    clipped.reset(seed=4)
    exact.reset(seed=4)
    a = clipped.step(
        {
            "agent_0": [7.0, -3.0, -2.0],
            "agent_1": np.array([-2.0, 1.5, 9.0], np.float32),
            "agent_2": np.array([0.5, 0.5, 1.5], np.float64),
        }
    )
    b = exact.step(
        {
            "agent_0": [1.0, -1.0, -1.0],
            "agent_1": np.array([-1.0, 1.0, 1.0], np.float32),
            "agent_2": np.array([0.5, 0.5, 1.0], np.float64),
        }
    )
    assert np.array_equal(clipped.core.poses(), exact.core.poses())
    assert [a[4][k]["used_planner"] for k in clipped.possible_agents] == [False, True, True]
    for agent in clipped.possible_agents:
        assert np.array_equal(a[0][agent], b[0][agent])
        assert a[1][agent] == b[1][agent]
        assert a[4][agent] == b[4][agent]


@pytest.mark.parametrize(
    ("value", "problem"),
    [
        (np.zeros(2, np.float32), r"shape \(2,\)"),
        ([0.5, 0.5], r"shape \(2,\)"),
        (np.zeros(4, np.float32), r"shape \(4,\)"),
        ([0.0, 0.0, 1.0, 0.0], r"shape \(4,\)"),
        (np.zeros((3, 1), np.float32), r"shape \(3, 1\)"),
        (np.zeros((1, 3), np.float64), r"shape \(1, 3\)"),
        (np.float32(0.5), r"shape \(\)"),
        (1.0, r"shape \(\)"),
        ([], r"shape \(0,\)"),
        ("abc", "'abc'"),
        (b"abc", "b'abc'"),
        (["a", "b", "c"], "dtype <U1"),
        (np.array([1 + 0j, 0, 0]), "dtype complex128"),
        (np.array([0.0, 0.0, 1.0], dtype=object), "dtype object"),
        ({"v": 1.0, "phi": 0.0, "plan": 1.0}, "not an array of numbers|dtype object"),
        (None, "is None"),
        ([0.0, [0.0], 1.0], "not an array of numbers"),
    ],
)
def test_wrong_shape_or_dtype_hybrid(env: Any, value: Any, problem: str) -> None:
    values: list[Any] = good_hybrid(3)
    values[0] = value
    with raises_naming("agent_0", problem, HYBRID_EXPECTED):
        env.step(as_actions(env, values))
    assert env.core.step_count == 0


@pytest.mark.parametrize(
    ("value", "problem"),
    [
        (True, "is True"),
        (np.bool_(False), r"is (np\.)?False"),
        (np.array([True, False, True]), "dtype bool"),
        (np.ones(3, dtype=bool), "dtype bool"),
        ([True, 0.5, 0.5], "holds True"),
        ([0.5, 0.5, True], "holds True"),  # "use the planner" must be a number, not a flag
        ([0.5, 0.5, np.bool_(True)], r"holds (np\.)?True"),
        ((0.0, 0.0, False), "holds False"),
    ],
)
def test_bools_are_not_hybrid_actions(env: Any, value: Any, problem: str) -> None:
    values: list[Any] = good_hybrid(3)
    values[1] = value
    with raises_naming("agent_1", problem, HYBRID_EXPECTED):
        env.step(as_actions(env, values))
    assert env.core.step_count == 0


def test_every_agent_with_bool_arrays_is_rejected(env: Any) -> None:
    # the stack is then of dtype bool as a whole, not only one row of it
    values = [np.array([True, False, True])] * 3
    with raises_naming("agent_0", "dtype bool", HYBRID_EXPECTED):
        env.step(as_actions(env, values))


def test_the_first_bad_agent_is_named(env: Any) -> None:
    values: list[Any] = good_hybrid(3)
    values[1] = [0.0, 0.0, np.nan]
    values[2] = np.zeros(2, np.float32)
    with raises_naming("agent_1", "is not finite", HYBRID_EXPECTED):
        env.step(as_actions(env, values))


@pytest.mark.parametrize(
    "value",
    [
        np.array([0.25, -0.5, 0.5], np.float32),
        np.array([0.25, -0.5, 0.5], np.float64),
        [0.25, -0.5, 0.5],
        (0.25, -0.5, 0.5),
        np.array([0.25, -0.5, 0.5], np.float16).astype(np.float32),
    ],
)
def test_accepted_hybrid_forms(make_env: Any, value: Any) -> None:
    env = make_env(n_agents=2)
    twin = make_env(n_agents=2)
    env.reset(seed=1)
    twin.reset(seed=1)
    reference = np.asarray(value, dtype=np.float32)
    off = np.asarray(value, dtype=np.float32) * np.array([1, 1, -1], np.float32)
    a = env.step({"agent_0": value, "agent_1": off.tolist()})
    b = twin.step({"agent_0": reference, "agent_1": off})
    assert np.array_equal(env.core.poses(), twin.core.poses())
    assert [a[4][k]["used_planner"] for k in env.possible_agents] == [True, False]
    assert a[4] == b[4] and a[1] == b[1]


@pytest.mark.parametrize(
    ("value", "planner"),
    [
        ([1, -1, 1], True),
        ([1, -1, -1], False),
        ([0, 0, 0], False),
        (np.array([1, 0, 1], np.int64), True),
        (np.array([1, 0, 0], np.int32), False),
    ],
)
def test_integer_hybrid_actions(make_env: Any, value: Any, planner: bool) -> None:
    env = make_env(n_agents=2)
    twin = make_env(n_agents=2)
    env.reset(seed=1)
    twin.reset(seed=1)
    reference = np.asarray(value, dtype=np.float32)
    a = env.step({"agent_0": value, "agent_1": value})
    twin.step({"agent_0": reference, "agent_1": reference.copy()})
    assert np.array_equal(env.core.poses(), twin.core.poses())
    assert a[4]["agent_0"]["used_planner"] is planner


@pytest.mark.parametrize(
    ("third", "planner"),
    [
        (0.0, False),
        (-0.0, False),
        (-1.0, False),
        (float(np.finfo(np.float32).smallest_subnormal), True),
        (1e-6, True),
        (1.0, True),
    ],
)
def test_the_planner_threshold_is_strictly_positive(
    make_env: Any, third: float, planner: bool
) -> None:
    env = make_env(n_agents=2)
    env.reset(seed=2)
    action = np.array([0.5, 0.1, third], np.float32)
    infos = env.step({"agent_0": action, "agent_1": np.array([0.5, 0.1, -1.0], np.float32)})[4]
    assert infos["agent_0"]["used_planner"] is planner
    assert infos["agent_1"]["used_planner"] is False
    assert (env.last_plans()["agent_0"] is not None) is planner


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
    "value", [PLANNER_ACTION, 11, np.int64(11), np.int8(11), np.uint16(11), np.array(11)]
)
def test_accepted_discrete_planner_forms(make_env: Any, value: Any) -> None:
    env = make_env(n_agents=2, action_mode="discrete")
    twin = make_env(n_agents=2, action_mode="discrete")
    env.reset(seed=1)
    twin.reset(seed=1)
    a = env.step({"agent_0": value, "agent_1": 3})
    b = twin.step({"agent_0": PLANNER_ACTION, "agent_1": 3})
    assert np.array_equal(env.core.poses(), twin.core.poses())
    assert [a[4][k]["used_planner"] for k in env.possible_agents] == [True, False]
    assert a[4] == b[4] and a[1] == b[1]


@pytest.mark.parametrize(
    ("value", "problem"),
    [
        (True, "the bool True"),
        (np.bool_(False), "the bool False"),
        (3.0, r"3\.0 \(float\)"),
        (11.0, r"11\.0 \(float\)"),
        (np.float32(1.0), r"\(float32\)"),
        ("3", r"'3' \(str\)"),
        (None, r"None \(NoneType\)"),
        (np.array([3]), r"\(ndarray\)"),
        ([11], r"\(list\)"),
    ],
)
def test_wrong_type_discrete(denv: Any, value: Any, problem: str) -> None:
    values: list[Any] = [0, 1, 2]
    values[1] = value
    with raises_naming("agent_1", problem, DISCRETE_EXPECTED):
        denv.step(as_actions(denv, values))
    assert denv.core.step_count == 0


@pytest.mark.parametrize("value", [-1, 12, 200, np.int64(-5), np.uint8(12)])
def test_out_of_range_discrete_is_rejected(denv: Any, value: Any) -> None:
    with raises_naming(
        "agent_2",
        "is out of range",
        DISCRETE_EXPECTED + " (clip_actions does not apply to discrete actions)",
    ):
        denv.step(as_actions(denv, [0, PLANNER_ACTION, value]))
    assert denv.core.step_count == 0


@pytest.mark.parametrize("value", [99, -4, np.int64(12), np.uint64(2**64 - 1), -(2**63), 2**70])
def test_out_of_range_discrete_is_rejected_with_clip_actions_too(make_env: Any, value: Any) -> None:
    # clipping is for Box actions: a clipped index would be another action (the planner)
    env = make_env(n_agents=3, action_mode="discrete", clip_actions=True)
    env.reset(seed=4)
    with raises_naming("agent_1", "is out of range", "clip_actions does not apply"):
        env.step({"agent_0": 0, "agent_1": value, "agent_2": PLANNER_ACTION})
    assert env.core.step_count == 0


# ---------------------------------------------------------------------------- keys and state
def test_missing_agent_key(env: Any) -> None:
    actions = as_actions(env, good_hybrid(3))
    del actions["agent_1"]
    with pytest.raises(
        ValueError, match=r"missing actions for 'agent_1'.*agent_0, agent_1, agent_2"
    ):
        env.step(actions)


def test_unknown_agent_key(env: Any) -> None:
    actions = as_actions(env, good_hybrid(3))
    actions["agent_9"] = np.zeros(3, np.float32)
    with pytest.raises(ValueError, match=r"unknown agent keys 'agent_9'.*agent_0, agent_1"):
        env.step(actions)


def test_missing_and_unknown_keys_together(env: Any) -> None:
    actions: dict[Any, Any] = as_actions(env, good_hybrid(3))
    actions[0] = actions.pop("agent_0")
    with pytest.raises(ValueError, match=r"missing actions for 'agent_0'; unknown agent keys 0"):
        env.step(actions)


def test_actions_must_be_a_dict(env: Any) -> None:
    with pytest.raises(ValueError, match="actions must be a dict"):
        env.step(good_hybrid(3))
    assert env.core.step_count == 0


def test_step_before_reset(make_env: Any) -> None:
    env = make_env(n_agents=2)
    with pytest.raises(RuntimeError, match=r"step\(\) called before reset\(\)"):
        env.step({"agent_0": [0.0, 0.0, 1.0], "agent_1": [0.0, 0.0, 0.0]})


def test_step_after_the_end(make_env: Any) -> None:
    env = make_env(n_agents=2, max_steps=2)
    env.reset(seed=0)
    actions = {"agent_0": [0.0, 0.0, 1.0], "agent_1": [0.0, 0.0, -1.0]}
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
    with pytest.raises(
        TypeError, match=r"is not a seed; a seed is None or an int in \[0, 2\*\*64 - 1\]"
    ):
        env.reset(seed=seed)


@pytest.mark.parametrize("seed", [-1, 2**64, -(2**70)])
def test_out_of_range_seed_is_rejected(make_env: Any, seed: int) -> None:
    env = make_env(n_agents=2)
    with pytest.raises(ValueError, match=rf"seed={seed} is outside \[0, 2\*\*64 - 1\]"):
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
        ({"action_mode": "joystick"}, ["action_mode", "'hybrid', 'control', 'discrete'"]),
        ({"action_mode": "planner"}, ["action_mode", "'hybrid', 'control', 'discrete'"]),
        ({"planner_cost": "cheapest"}, ["planner_cost", "cheapest", "frechet"]),
        ({"replan_every": 0}, ["replan_every"]),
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

#: Bad hybrid steps and what the message must say; agent_1 (named in most of them) is on the
#: planner in the good steps.
BAD_HYBRID_STEPS: list[tuple[dict[str, Any], str]] = [
    ({"agent_1": [0.0, 0.0, np.nan]}, "action of 'agent_1' is not finite"),
    ({"agent_1": np.array([np.inf, 0.0, 1.0], np.float32)}, "action of 'agent_1' is not finite"),
    ({"agent_1": [0.0, 0.0, 1.5]}, "action of 'agent_1' is out of range"),
    # ignored by the planner, but out of the space all the same
    ({"agent_1": np.array([2.0, 0.0, 1.0], np.float32)}, "action of 'agent_1' is out of range"),
    ({"agent_1": np.zeros(2, np.float32)}, r"action of 'agent_1' has shape \(2,\)"),
    ({"agent_1": np.ones(4, np.float32)}, r"action of 'agent_1' has shape \(4,\)"),
    ({"agent_1": ["a", "b", "c"]}, "action of 'agent_1' has dtype <U1"),
    ({"agent_1": [0.0, 0.0, True]}, "action of 'agent_1' holds True"),
    ({"agent_1": np.array([True, True, True])}, "action of 'agent_1' has dtype bool"),
    ({"agent_1": None}, "action of 'agent_1' is None"),
    (
        {"agent_3": [0.0, 0.0, np.nan], "agent_1": [0.0, 0.0, 1.0]},
        "action of 'agent_3' is not finite",
    ),
    ({"drop": "agent_1"}, "missing actions for 'agent_1'"),
    ({"add": "agent_9"}, "unknown agent keys 'agent_9'"),
]


def apply_bad(actions: dict[str, Any], bad: dict[str, Any], width: int = 2) -> dict[str, Any]:
    out = dict(actions)
    if "drop" in bad:
        del out[bad["drop"]]
    elif "add" in bad:
        out[bad["add"]] = np.zeros(width, np.float32)
    else:
        out.update(bad)
    return out


def assert_same_step(a: tuple[Any, ...], b: tuple[Any, ...], agents: list[str]) -> None:
    """Observations, rewards, terminations, truncations and infos exactly equal."""
    assert set(a[0]) == set(b[0]) == set(agents)
    for agent in agents:
        assert a[0][agent].dtype == b[0][agent].dtype
        assert np.array_equal(a[0][agent], b[0][agent])
        assert type(a[1][agent]) is type(b[1][agent]) and a[1][agent] == b[1][agent]
        assert a[2][agent] is b[2][agent] and a[3][agent] is b[3][agent]
        assert a[4][agent] == b[4][agent]


def assert_same_plans(env: Any, twin: Any) -> None:
    plans_a, plans_b = env.last_plans(), twin.last_plans()
    assert plans_a.keys() == plans_b.keys()
    for agent, plan in plans_a.items():
        other = plans_b[agent]
        assert (plan is None) == (other is None)
        if plan is not None:
            np.testing.assert_equal(plan, other)


@pytest.mark.parametrize("bad", BAD_CONTROL_STEPS)
def test_a_rejected_step_leaves_the_env_as_it_was(make_env: Any, bad: dict[str, Any]) -> None:
    env = make_env(n_agents=3, sigma=4.0, max_steps=30, action_mode="control")
    twin = make_env(n_agents=3, sigma=4.0, max_steps=30, action_mode="control")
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


def hybrid_steps(n_steps: int, seed: int) -> list[dict[str, np.ndarray]]:
    """Good hybrid actions for 4 agents: agent_0 on controls, agent_1 and agent_2 on the
    planner (agent_2 only every other stretch of 3 steps), agent_3 at random."""
    rng = np.random.default_rng(seed)
    steps = []
    for step in range(n_steps):
        values = rng.uniform(-1, 1, (4, 3)).astype(np.float32)
        values[0, 2] = -0.5
        values[1, 2] = 0.5
        values[2, 2] = 1.0 if (step // 3) % 2 == 0 else -1.0
        steps.append({f"agent_{i}": values[i] for i in range(4)})
    return steps


@pytest.mark.parametrize("bad_at", [0, 3, 4])  # before any plan, mid-plan, at a replan
@pytest.mark.parametrize(("bad", "message"), BAD_HYBRID_STEPS)
def test_a_rejected_hybrid_step_leaves_the_env_as_it_was(
    make_env: Any, bad: dict[str, Any], message: str, bad_at: int
) -> None:
    config = {"n_agents": 4, "sigma": 4.0, "max_steps": 14, "map_sharing": "perceived"}
    env = make_env(**config)
    twin = make_env(**config)
    env.reset(seed=9)
    twin.reset(seed=9)
    used = []
    for step, actions in enumerate(hybrid_steps(14, seed=1)):
        if step == bad_at:
            plans_before = env.last_plans()
            for _ in range(2):  # twice: the first rejection leaves nothing behind either
                with pytest.raises(ValueError, match=message):
                    env.step(apply_bad(actions, bad, width=3))
            assert env.core.step_count == twin.core.step_count == step
            assert env.agents == twin.agents == env.possible_agents
            assert np.array_equal(env.state(), twin.state())
            assert np.array_equal(env.core.poses(), twin.core.poses())
            np.testing.assert_equal(env.last_plans(), plans_before)
        a = env.step(actions)
        b = twin.step(actions)
        assert_same_step(a, b, env.possible_agents)
        used.append([a[4][agent]["used_planner"] for agent in env.possible_agents])
        assert_same_plans(env, twin)
    assert env.agents == twin.agents == []
    assert np.array_equal(env.state(), twin.state())
    assert np.array_equal(env.core.poses(), twin.core.poses())
    np.testing.assert_equal(env.core.metrics(), twin.core.metrics())  # NaN == NaN here
    np.testing.assert_equal(env.core.time_series(), twin.core.time_series())
    # agent_1 and (part of the time) agent_2 were on the planner, agent_0 never
    on = np.array(used)
    assert on[:, 1].all() and on[:, 2].any() and not on[:, 2].all() and not on[:, 0].any()


def test_a_rejected_discrete_step_leaves_the_env_as_it_was(make_env: Any) -> None:
    env = make_env(n_agents=3, action_mode="discrete", sigma=4.0)
    twin = make_env(n_agents=3, action_mode="discrete", sigma=4.0)
    env.reset(seed=9)
    twin.reset(seed=9)
    for bad in (12, -1, 2.0, 11.0, True, "x", [11]):
        with pytest.raises(ValueError, match="action of 'agent_1'"):
            env.step({"agent_0": PLANNER_ACTION, "agent_1": bad, "agent_2": 3})
    for actions in (
        {"agent_0": 1, "agent_1": 8, "agent_2": PLANNER_ACTION},
        {"agent_0": PLANNER_ACTION, "agent_1": 5, "agent_2": PLANNER_ACTION},
        {"agent_0": 0, "agent_1": PLANNER_ACTION, "agent_2": 10},
    ):
        a, b = env.step(actions), twin.step(actions)
        assert_same_step(a, b, env.possible_agents)
        for agent, action in actions.items():
            assert a[4][agent]["used_planner"] is (action == PLANNER_ACTION)
        with pytest.raises(ValueError, match="action of 'agent_2'"):
            env.step({"agent_0": PLANNER_ACTION, "agent_1": PLANNER_ACTION, "agent_2": 12})
    assert_same_plans(env, twin)


@pytest.mark.parametrize("teammate_policy", ["random", "idc"])
def test_a_rejected_gym_step_leaves_the_env_as_it_was(teammate_policy: str) -> None:
    env = coopsearch_env.CoopSearchEnv(
        teammate_policy=teammate_policy, n_agents=4, sigma=2.0, max_steps=30
    )
    twin = coopsearch_env.CoopSearchEnv(
        teammate_policy=teammate_policy, n_agents=4, sigma=2.0, max_steps=30
    )
    env.reset(seed=3)
    twin.reset(seed=3)
    bad_actions = [
        np.array([np.nan, 0.0, 1.0], np.float32),
        np.array([0.0, 0.0, 2.0], np.float32),
        np.array([0.5, -0.2], np.float32),
        [0.5, -0.2, True],
    ]
    for step in range(12):
        if step in (0, 5):
            for bad in bad_actions:
                with pytest.raises(ValueError, match="action of 'agent_0'"):
                    env.step(bad)
        action = np.array([0.5, -0.2, 1.0 if step % 4 < 2 else -1.0], np.float32)
        a, b = env.step(action), twin.step(action)
        assert np.array_equal(a[0], b[0]) and a[1:4] == b[1:4]
        assert a[4] == b[4] and a[4]["used_planner"] is (step % 4 < 2)
    assert np.array_equal(env.parallel_env.state(), twin.parallel_env.state())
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


# ---------------------------------------------------------------------------- extreme integers
INT64_MIN = -(2**63)
U64_MAX = 2**64 - 1


@pytest.mark.parametrize(
    ("mode", "value"),
    [
        ("control", np.array([INT64_MIN, 0])),  # abs(int64 min) overflows to a negative number
        ("control", [INT64_MIN, 0]),
        ("control", np.array([0, INT64_MIN], np.int64)),
        ("control", np.array([U64_MAX, 0], np.uint64)),
        ("control", [2**64, 0]),  # beyond uint64: numpy stacks it as an object
        ("hybrid", [0, 0, INT64_MIN]),
        ("hybrid", np.array([INT64_MIN, 0, 0])),
        ("hybrid", np.array([0, 0, U64_MAX], np.uint64)),
        ("discrete", INT64_MIN),
        ("discrete", np.int64(INT64_MIN)),
        ("discrete", np.uint64(U64_MAX)),
        ("discrete", 2**64),
    ],
)
@pytest.mark.parametrize("n_agents", [1, 3])
def test_extreme_integer_actions_are_rejected_naming_the_agent(
    make_env: Any, mode: str, value: Any, n_agents: int
) -> None:
    env = make_env(n_agents=n_agents, max_steps=10, action_mode=mode)
    twin = make_env(n_agents=n_agents, max_steps=10, action_mode=mode)
    env.reset(seed=3)
    twin.reset(seed=3)
    good: list[Any] = {
        "control": good_control(n_agents),
        "hybrid": good_hybrid(n_agents),
        "discrete": [4] * n_agents,
    }[mode]
    bad = list(good)
    bad[-1] = value  # with float (or int) actions of the other agents
    name = env.possible_agents[-1]
    with pytest.raises(ValueError, match=rf"action of '{name}' is out of range.*clip_actions"):
        env.step(as_actions(env, bad))
    assert env.core.step_count == 0
    assert_same_step(env.step(as_actions(env, good)), twin.step(as_actions(twin, good)), env.agents)


@pytest.mark.parametrize(
    ("mode", "value", "clipped"),
    [
        ("control", np.array([INT64_MIN, 0]), [-1.0, 0.0]),
        ("control", np.array([U64_MAX, INT64_MIN + 1], np.float64), [1.0, -1.0]),
        ("control", [2**64, -(2**70)], [1.0, -1.0]),
        ("hybrid", [0, 0, INT64_MIN], [0.0, 0.0, -1.0]),
        ("hybrid", np.array([U64_MAX, 0, U64_MAX], np.uint64), [1.0, 0.0, 1.0]),
    ],
)
def test_extreme_integer_actions_are_clipped_with_clip_actions(
    make_env: Any, mode: str, value: Any, clipped: Any
) -> None:
    env = make_env(n_agents=3, max_steps=10, action_mode=mode, clip_actions=True)
    twin = make_env(n_agents=3, max_steps=10, action_mode=mode, clip_actions=True)
    env.reset(seed=3)
    twin.reset(seed=3)
    good: list[Any] = {
        "control": good_control(3),
        "hybrid": good_hybrid(3),
        "discrete": [4, 11, 2],
    }[mode]
    for _ in range(3):
        bad, exact = list(good), list(good)
        bad[1] = value  # mixed with float32 arrays / Python ints of the other agents
        exact[1] = np.array(clipped, np.float64) if mode != "discrete" else clipped
        assert_same_step(
            env.step(as_actions(env, bad)), twin.step(as_actions(twin, exact)), env.agents
        )


def test_too_large_python_ints_are_rejected_even_with_clip_actions(make_env: Any) -> None:
    env = make_env(n_agents=2, action_mode="control", clip_actions=True)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action of 'agent_1' holds a number too large"):
        env.step({"agent_0": np.zeros(2, np.float32), "agent_1": [10**400, 0.0]})
    assert env.core.step_count == 0


@pytest.mark.parametrize(
    "actions",
    [
        # float arrays and an integer array that do not fit one dtype: every one is checked
        {"agent_0": np.array([0.5, -0.5], np.float32), "agent_1": np.array([1, -1], np.int64)},
        {"agent_0": np.array([0.5, -0.5], np.float32), "agent_1": [1, 0]},
        {"agent_0": [0.25, 1], "agent_1": np.array([0, 1], np.uint64)},
    ],
)
def test_mixed_numeric_types_step_like_floats(make_env: Any, actions: dict[str, Any]) -> None:
    env = make_env(n_agents=2, action_mode="control")
    twin = make_env(n_agents=2, action_mode="control")
    env.reset(seed=5)
    twin.reset(seed=5)
    as_floats = {a: np.asarray(v, np.float64) for a, v in actions.items()}
    assert_same_step(env.step(actions), twin.step(as_floats), env.possible_agents)


def test_mixed_integer_types_in_discrete_mode(make_env: Any) -> None:
    """Python ints with a ``np.uint64`` stack as floats in numpy: still valid indices."""
    env = make_env(n_agents=3, action_mode="discrete")
    twin = make_env(n_agents=3, action_mode="discrete")
    env.reset(seed=5)
    twin.reset(seed=5)
    a = env.step({"agent_0": 3, "agent_1": np.uint64(PLANNER_ACTION), "agent_2": np.int8(7)})
    b = twin.step({"agent_0": 3, "agent_1": PLANNER_ACTION, "agent_2": 7})
    assert_same_step(a, b, env.possible_agents)
    assert a[4]["agent_1"]["used_planner"] is True
