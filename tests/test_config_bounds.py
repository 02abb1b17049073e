"""Config ranges (docs/core-api.md, "Config ranges"): every field has a range in which the
state stays finite and the work of a step, a render or a ``free_time`` call is bounded;
values beyond it are refused naming the field, the value and the range. Only JSON objects
are configs."""

from __future__ import annotations

import json
import math
import re
from typing import Any

import numpy as np
import pytest

import coopsearch_env
from coopsearch_env import _core


@pytest.mark.parametrize(
    ("text", "kind"),
    [
        ("[]", "array"),
        ("[6, 8]", "array"),
        ("7", "number"),
        ('"n_agents"', "string"),
        ("null", "null"),
        ("true", "boolean"),
        ("", "empty"),
        ("{} []", "text after the config object"),
    ],
)
def test_only_a_json_object_is_a_config(text: str, kind: str) -> None:
    for build in (_core.validate_config_json, _core.Simulator):
        with pytest.raises(ValueError, match="invalid config") as info:
            build(text)
        assert kind in str(info.value)
    assert json.loads(_core.validate_config_json(" {} ")) == json.loads(_core.default_config_json())


# (field, value beyond its range); the first few are the ones that produced NaN or hung.
BEYOND: list[tuple[str, Any]] = [
    ("wheelbase", 5e-324),
    ("wheelbase", 1e3),
    ("dt", 1e8),
    ("dt", 2**63),
    ("dt", 1e-9),
    ("v_max", 1e300),
    ("v_max", 101.0),
    ("sensor_radius", 1e7),
    ("neighbor_radius", 1e7),
    ("planner_duration_steps", [10000, 10000]),
    ("planner_duration_steps", [1, 101]),
    ("planner_nodes", 1001),
    ("planner_branches", 1001),
    ("planner_control_samples", 1001),
    ("guess_nodes", 1001),
    ("width", 1e7),
    ("height", 0.5),
    ("tau", 1e-9),
    ("tau_target", 1e300),
    ("sigma", 1e6),
    ("sigma_heading", 100.0),
    ("sigma_speed", 1e3),
    ("collision_distance", 1e9),
    ("spawn_spacing", 1e9),
    ("reward_uncertainty", 1e300),
    ("penalty_agent_collision", -1e300),
    ("planner_weight_frechet", 1e300),
    ("pixels_per_meter", 5000.0),
    ("max_steps", 10**7),
    ("replan_every", 10**7),
]


@pytest.mark.parametrize(("field", "value"), BEYOND)
def test_values_beyond_their_range_name_field_value_and_range(field: str, value: Any) -> None:
    with pytest.raises(ValueError, match=re.escape(f"`{field}`")) as info:
        _core.validate_config_json(json.dumps({field: value}))
    message = str(info.value)
    pattern = rf"invalid config field `{re.escape(field)}`: got (.+), allowed (.+)$"
    match = re.search(pattern, message)
    assert match, message
    shown, allowed = match.groups()
    if isinstance(value, list):
        assert json.loads(shown) == value
    else:
        assert float(shown) == float(value)
    assert re.search(r"[\[(].*[\])]", allowed), allowed
    # the environment refuses it with the same message
    with pytest.raises(ValueError, match=re.escape(field)):
        coopsearch_env.parallel_env(**{field: value})


def test_obstacles_and_start_headings_are_bounded() -> None:
    circle = {"type": "circle", "center": [50.0, 50.0], "radius": 1.0}
    with pytest.raises(ValueError, match="at most 64 obstacles"):
        _core.validate_config_json(json.dumps({"obstacles": [circle] * 65}))
    far = {"type": "circle", "center": [1e300, 50.0], "radius": 1.0}
    with pytest.raises(ValueError, match=r"obstacles\[0\]"):
        _core.validate_config_json(json.dumps({"obstacles": [far]}))
    poses = {"n_agents": 1, "spawn": "explicit", "start_poses": [[10.0, 10.0, 1e300]]}
    with pytest.raises(ValueError, match=r"start_poses\[0\]"):
        _core.validate_config_json(json.dumps(poses))


def _finite_episode(env: Any, action: np.ndarray, steps: int) -> None:
    env.reset(seed=0)
    for _ in range(steps):
        obs, *_ = env.step(dict.fromkeys(env.agents, action))
        for agent, o in obs.items():
            assert np.all(np.isfinite(o)), agent
            assert env.observation_space(agent).contains(o), agent
        assert np.all(np.isfinite(env.core.poses()))


@pytest.mark.parametrize("action", [[1.0, 0.5], [1.0, 1.0], [-1.0, -1.0]])
def test_the_range_ends_keep_the_state_finite(action: list[float]) -> None:
    # wheelbase = 5e-324 made the first step's pose NaN; its lower end is fine.
    env = coopsearch_env.parallel_env(
        n_agents=3, wheelbase=0.01, phi_max=1.49, action_mode="control", max_steps=6
    )
    _finite_episode(env, np.array(action, dtype=np.float32), 6)
    env = coopsearch_env.parallel_env(
        n_agents=3, dt=10.0, v_max=100.0, wheelbase=0.01, action_mode="control", max_steps=6
    )
    _finite_episode(env, np.array(action, dtype=np.float32), 6)


def test_the_planner_at_its_caps_and_a_huge_sensor_radius_step_and_render() -> None:
    for config in (
        {"planner_duration_steps": (100, 100)},
        {"planner_nodes": 1000, "planner_branches": 1000},
        {"guess_nodes": 1000, "planner_control_samples": 1000},
        {"sensor_radius": 1e5, "neighbor_radius": 1e5},
    ):
        env = coopsearch_env.parallel_env(
            n_agents=3, max_steps=2, render_mode="rgb_array", **config
        )
        env.reset(seed=1)
        plan = np.array([0.0, 0.0, 1.0], np.float32)
        *_, infos = env.step(dict.fromkeys(env.agents, plan))
        assert all(info["used_planner"] for info in infos.values())
        assert np.all(np.isfinite(env.core.poses()))
        frame = env.render()
        assert frame is not None and frame.shape == (400, 600, 3)


def test_free_time_is_bounded_and_checks_its_control() -> None:
    core = _core.Simulator("{}")
    # A free circle (radius 3.65 m) round the middle: free for any duration, at the cost of
    # one turn.
    assert core.free_time(75.0, 50.0, 0.0, 5.0, 0.6, 1e8) == 1e8
    assert core.free_time(75.0, 50.0, 0.0, 5.0, 0.6, 1e9) == 1e9
    straight = core.free_time(75.0, 50.0, 0.0, 5.0, 0.0, 1e8)
    assert straight == pytest.approx(75.0 / 5.0, abs=1e-6)
    for duration in (1e9 * (1 + 1e-15), 2e9, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError, match=r"duration in \[0, 1e9\]"):
            core.free_time(75.0, 50.0, 0.0, 5.0, 0.6, duration)
    for v, phi in ((1e300, 0.0), (5.1, 0.0), (-0.1, 0.0), (5.0, 0.61), (5.0, 1e300)):
        with pytest.raises(ValueError, match=r"outside v in \[0, 5\] m/s"):
            core.free_time(75.0, 50.0, 0.0, v, phi, 1.0)
