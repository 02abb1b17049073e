"""The core decodes every env's actions: one decoder, one set of messages, one action space."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest

import coopsearch_env
from coopsearch_env import CoopSearchConfig, CoopSearchEnv, _core
from coopsearch_env.actions import CONTROL_PRIMITIVES, PLANNER_ACTION

SMALL = {"n_agents": 3, "max_steps": 10}
MODES = ("hybrid", "control", "discrete")


def core_of(mode: str, **kwargs: Any) -> Any:
    sim = _core.Simulator(
        CoopSearchConfig.from_kwargs(action_mode=mode, **SMALL, **kwargs).to_core_json()
    )
    sim.reset(0)
    return sim


def test_action_mode_and_clip_actions_are_core_config_fields() -> None:
    cfg = CoopSearchConfig.from_kwargs(action_mode="discrete", clip_actions=True)
    core = json.loads(cfg.to_core_json())
    assert (core["action_mode"], core["clip_actions"]) == ("discrete", True)
    defaults = json.loads(_core.default_config_json())
    assert (defaults["action_mode"], defaults["clip_actions"]) == ("hybrid", False)
    assert tuple(_core.control_primitives()) == CONTROL_PRIMITIVES
    assert PLANNER_ACTION == len(CONTROL_PRIMITIVES) == 11


@pytest.mark.parametrize("mode", MODES)
def test_every_env_takes_its_action_space_from_the_core(mode: str) -> None:
    par = coopsearch_env.parallel_env(action_mode=mode, **SMALL)
    gym = CoopSearchEnv(action_mode=mode, **SMALL)
    venv = coopsearch_env.vector_env(2, action_mode=mode, **SMALL)
    kind, size = par.core.action_space_spec
    assert (kind, size) == venv.core.action_space_spec
    assert (kind, size) == _core.VectorSimulator.sizes(par.config.to_core_json())[3]
    for space in (par.action_space("agent_2"), gym.action_space, venv.single_action_space):
        if kind == "discrete":
            assert space.n == size == PLANNER_ACTION + 1
        else:
            assert space.shape == (size,) and space.dtype == np.float32
            assert (space.low == -1).all() and (space.high == 1).all()


def test_the_vector_env_learns_its_sizes_and_bounds_from_the_core() -> None:
    cfg = CoopSearchConfig.from_kwargs(obs_rays=4, obs_prior=True, **SMALL)
    venv = coopsearch_env.vector_env(2, config=cfg)
    sim = _core.Simulator(cfg.to_core_json())
    assert _core.VectorSimulator.sizes(cfg.to_core_json())[:3] == (
        3,
        sim.obs_dim,
        sim.state_dim,
    )
    for got, want in zip(venv.core.obs_bounds(), sim.obs_bounds(), strict=True):
        assert np.array_equal(got, want)
    for got, want in zip(venv.core.state_bounds(), sim.state_bounds(), strict=True):
        assert np.array_equal(got, want)
    assert np.array_equal(venv.single_observation_space.low, sim.obs_bounds()[0])


@pytest.mark.parametrize(
    ("mode", "value", "problem"),
    [
        ("control", [0.5, np.nan], "is not finite"),
        ("hybrid", [1.5, 0.0, 0.0], "is out of range"),
        ("discrete", 12, "is out of range"),
    ],
)
def test_the_three_envs_refuse_a_bad_value_with_the_cores_words(
    mode: str, value: Any, problem: str
) -> None:
    """The same bad value for agent 0 gets one text from the core's decoder in every env (only
    the prefix naming the agent differs), and changes nothing."""
    par = coopsearch_env.parallel_env(action_mode=mode, **SMALL)
    par.reset(seed=0)
    good: Any = 0 if mode == "discrete" else np.zeros(par.core.action_space_spec[1], np.float32)
    with pytest.raises(ValueError, match=rf"action of 'agent_0' {problem}") as from_par:
        par.step({"agent_0": value, "agent_1": good, "agent_2": good})
    assert par.core.step_count == 0
    gym = CoopSearchEnv(action_mode=mode, **SMALL)
    gym.reset(seed=0)
    with pytest.raises(ValueError, match=rf"action of 'agent_0' {problem}") as from_gym:
        gym.step(value)
    assert gym.parallel_env.core.step_count == 0
    venv = coopsearch_env.vector_env(1, action_mode=mode, **SMALL)
    venv.reset(seed=0)
    batch = np.zeros((1, 3), np.int64) if mode == "discrete" else np.zeros((1, 3, len(value)))
    batch[0, 0] = value
    with pytest.raises(ValueError, match=rf"sub-environment 0, agent_0: action {problem}") as v:
        venv.step(batch)
    why = str(from_par.value).split("action of 'agent_0' ")[1]
    assert why == str(from_gym.value).split("action of 'agent_0' ")[1]
    assert why == str(v.value).split("agent_0: action ")[1]
    assert par.core.action_expected in why


def test_a_bad_value_before_a_bad_type_is_named_first() -> None:
    """The core checks values, Python types: whichever comes first in agent order is named."""
    env = coopsearch_env.parallel_env(action_mode="discrete", **SMALL)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action of 'agent_0' is out of range: 12"):
        env.step({"agent_0": 12, "agent_1": 2.5, "agent_2": 0})
    with pytest.raises(ValueError, match=r"action of 'agent_0' is 2\.5 \(float\)"):
        env.step({"agent_0": 2.5, "agent_1": 12, "agent_2": 0})
    with pytest.raises(ValueError, match=r"action of 'agent_1' is out of range: 12"):
        env.step({"agent_0": 3, "agent_1": 12, "agent_2": True})
    assert env.core.step_count == 0


@pytest.mark.parametrize("mode", ["hybrid", "control"])
def test_the_core_step_reads_float32_and_float64_alike(mode: str) -> None:
    rng = np.random.default_rng(5)
    width = 3 if mode == "hybrid" else 2
    single, double = core_of(mode), core_of(mode)
    for _ in range(6):
        actions = rng.uniform(-1, 1, size=(3, width)).astype(np.float32)
        a, b = single.step(actions), double.step(actions.astype(np.float64))
        for x, y in zip(a, b, strict=True):
            assert np.array_equal(x, y)
    assert single.to_bytes() == double.to_bytes()


@pytest.mark.parametrize(
    ("mode", "actions", "message"),
    [
        (
            "hybrid",
            np.zeros((3, 2), np.float32),
            r"shape \(3, 3\), one row per agent, got \[3, 2\]",
        ),
        ("hybrid", np.zeros(9), r"float32 or float64 numpy array of shape \(n_agents, width\)"),
        ("control", np.zeros((3, 2), np.int32), r"or an int64 array of shape \(n_agents,\)"),
        ("control", [[0.0, 0.0]] * 3, "numpy array"),
        ("discrete", np.zeros((3, 1)), "real-valued actions given"),
        ("discrete", np.zeros((3, 1), np.int64), "numpy array"),
        ("control", np.zeros(3, np.int64), "integer actions given"),
    ],
)
def test_the_core_step_refuses_wrong_arrays_and_changes_nothing(
    mode: str, actions: Any, message: str
) -> None:
    sim = core_of(mode)
    before = sim.to_bytes()
    with pytest.raises(ValueError, match=message) as info:
        sim.step(actions)
    assert sim.action_expected in str(info.value)
    with pytest.raises(ValueError, match=message):
        sim.check_actions(actions)
    assert sim.to_bytes() == before


def test_clip_actions_is_the_cores() -> None:
    clipped, exact = core_of("control", clip_actions=True), core_of("control")
    clipped.step(np.array([[7.0, -3.0], [-2.0, 1.5], [0.25, 0.5]]))
    exact.step(np.array([[1.0, -1.0], [-1.0, 1.0], [0.25, 0.5]]))
    assert np.array_equal(clipped.poses(), exact.poses())
    with pytest.raises(ValueError, match=r"action of 'agent_0' is out of range.*clip_actions=True"):
        exact.step(np.array([[7.0, -3.0], [0.0, 0.0], [0.0, 0.0]]))


@pytest.mark.parametrize("v_min", [0.0, -5.0])
def test_the_core_encodes_controls_and_finds_the_nearest_primitive(v_min: float) -> None:
    config = CoopSearchConfig.from_kwargs(v_min=v_min, **SMALL)
    text = config.to_core_json()
    # every primitive's control encodes to an action that drives it, and that action's
    # nearest primitive is the primitive itself
    controls = []
    for k in range(len(CONTROL_PRIMITIVES)):
        sim = _core.Simulator(config.replace(action_mode="discrete", max_steps=10).to_core_json())
        sim.reset(0)
        sim.step(np.full(SMALL["n_agents"], k, dtype=np.int64))
        pose = sim.observations()[0]
        controls.append((pose[4] * config.v_max, pose[5] * config.phi_max))
    codec = _core.ControlCodec(text)
    actions = codec.encode(np.array(controls, dtype=np.float64))
    assert actions.dtype == np.float32 and actions.shape == (len(CONTROL_PRIMITIVES), 2)
    np.testing.assert_array_equal(
        codec.nearest_primitives(actions), np.arange(len(CONTROL_PRIMITIVES))
    )
    # out of range and NaN are clipped and zeroed, as the scripted controllers encode
    assert codec.encode(np.zeros((0, 2))).shape == (0, 2)
    far = codec.encode(np.array([[1e9, -1e9], [np.nan, np.nan]]))
    np.testing.assert_array_equal(far, [[1.0, -1.0], [0.0, 0.0]])
    with pytest.raises(ValueError, match=r"controls must have shape \(k, 2\), got \[3, 3\]"):
        codec.encode(np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"actions\[1\] = \[NaN, 0.0\] is not finite"):
        codec.nearest_primitives(np.array([[0, 0], [np.nan, 0]], dtype=np.float32))
