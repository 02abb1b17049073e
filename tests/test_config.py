from __future__ import annotations

import dataclasses
import json
import pickle
import re
import typing
from typing import Any

import numpy as np
import pytest

import coopsearch_env
import coopsearch_env.config as config_module
from coopsearch_env import CoopSearchConfig, _core
from coopsearch_env.config import ACTION_MODES, PYTHON_ONLY_FIELDS, RUST_FIELDS

#: The IDC planner's fields and their defaults (SPEC section 8, docs/planner.md).
PLANNER_DEFAULTS: dict[str, object] = {
    "planner_variant": "tuned",
    "planner_nodes": 20,
    "planner_branches": 6,
    "planner_control_samples": 1,
    "planner_duration_steps": (2, 4),
    "planner_cost": "frechet",
    "planner_weight_frechet": 1.0,
    "planner_weight_hull": 1.0,
    "planner_weight_uncertainty": 10.0,
    "planner_weight_separation": 10.0,
    "planner_sampling": "importance",
    "replan_every": 2,
    "neighbor_guess": "rrt",
    "guess_nodes": 4,
}


def core_part(cfg: CoopSearchConfig) -> dict[str, object]:
    data: dict[str, object] = json.loads(cfg.to_core_json())
    return data


def test_dataclass_defaults_mirror_the_rust_defaults() -> None:
    rust = json.loads(_core.default_config_json())
    assert set(rust) == set(RUST_FIELDS), "Python and Rust config fields differ"
    plain = CoopSearchConfig()
    for name in RUST_FIELDS:
        value = getattr(plain, name)
        as_json = json.loads(json.dumps(value))  # tuples -> lists, like the core's JSON
        assert as_json == rust[name], f"default of {name}: Python {value!r}, Rust {rust[name]!r}"


def schema() -> list[dict[str, Any]]:
    entries: list[dict[str, Any]] = json.loads(_core.config_schema_json())
    return entries


def test_the_rust_fields_are_the_schemas_in_order_with_its_defaults_and_types() -> None:
    entries = schema()
    assert tuple(e["name"] for e in entries) == RUST_FIELDS
    annotations = {f.name: str(f.type) for f in dataclasses.fields(CoopSearchConfig)}
    types = {
        "int": {"int"},
        "float": {"float"},
        "float or null": {"float | None"},
        "bool": {"bool"},
        "int pair": {"tuple[int, int]"},
        "float list": {"tuple[float, float]", "tuple[float, float, float]"},
        "poses": {"tuple[tuple[float, float, float], ...]"},
        "obstacles": {"tuple[dict[str, Any], ...]"},
    }
    for entry in entries:
        name = str(entry["name"])
        default = dataclasses.fields(CoopSearchConfig)[RUST_FIELDS.index(name)].default
        assert json.loads(json.dumps(default)) == entry["default"], name
        if entry["type"] == "choice":
            literal = getattr(config_module, annotations[name])  # MapSharing, ActionMode, ...
            assert typing.get_args(literal) == tuple(entry["choice"]), name
        else:
            assert annotations[name] in types[str(entry["type"])], name
    assert tuple(schema()[RUST_FIELDS.index("action_mode")]["choice"]) == ACTION_MODES


def test_a_type_error_gives_the_schemas_allowed_values() -> None:
    """Each wrong-type message ends with the core's text of the field's range (or choices)."""
    for entry in schema():
        name, text = str(entry["name"]), str(entry["allowed"])
        if entry["type"] in ("bool", "poses", "obstacles"):
            continue
        with pytest.raises(ValueError, match=rf"invalid config field `{name}`") as info:
            CoopSearchConfig.from_kwargs(**{name: object()})
        allowed = str(info.value).split(", allowed ", 1)[1]
        if entry["type"] == "choice":
            assert allowed == "one of " + ", ".join(repr(c) for c in entry["choice"]), name
        else:
            assert allowed.removesuffix(", or None").endswith(text), (name, allowed)


def test_declared_defaults_equal_the_normalised_core_config() -> None:
    assert core_part(CoopSearchConfig()) == json.loads(_core.default_config_json())
    assert CoopSearchConfig.from_kwargs() == CoopSearchConfig()


def test_python_only_field_defaults() -> None:
    cfg = CoopSearchConfig()
    assert (cfg.action_mode, cfg.render_mode, cfg.preset, cfg.clip_actions) == (
        "hybrid",
        None,
        "default",
        False,
    )


def test_action_modes() -> None:
    assert ACTION_MODES == ("hybrid", "control", "discrete")
    for mode in ACTION_MODES:
        cfg = CoopSearchConfig.from_kwargs(action_mode=mode)
        assert cfg.action_mode == mode
        assert CoopSearchConfig(action_mode=mode).action_mode == mode
        assert coopsearch_env.parallel_env(action_mode=mode).config.action_mode == mode


def test_planner_fields_and_defaults() -> None:
    cfg = CoopSearchConfig()
    assert set(PLANNER_DEFAULTS) <= set(RUST_FIELDS)
    assert {name: getattr(cfg, name) for name in PLANNER_DEFAULTS} == PLANNER_DEFAULTS
    assert isinstance(cfg.planner_duration_steps, tuple)
    rust = json.loads(_core.default_config_json())
    for name, value in PLANNER_DEFAULTS.items():
        assert json.loads(json.dumps(value)) == rust[name], name


def test_planner_overrides_are_applied_and_typed() -> None:
    cfg = CoopSearchConfig.from_kwargs(
        planner_nodes=np.int64(40),
        planner_branches=3,
        planner_control_samples=2,
        planner_duration_steps=[1, 5],
        planner_cost="uncertainty",
        planner_weight_frechet=2,
        planner_weight_hull=0.5,
        planner_weight_uncertainty=0,
        planner_weight_separation=0,
        planner_sampling="uniform",
        replan_every=3,
        neighbor_guess="constant_velocity",
        guess_nodes=6,
    )
    assert cfg.planner_nodes == 40 and type(cfg.planner_nodes) is int
    assert cfg.planner_duration_steps == (1, 5)
    assert cfg.planner_weight_frechet == 2.0 and isinstance(cfg.planner_weight_frechet, float)
    assert cfg.planner_weight_uncertainty == 0.0
    assert isinstance(cfg.planner_weight_uncertainty, float)
    assert (cfg.planner_cost, cfg.planner_sampling, cfg.neighbor_guess) == (
        "uncertainty",
        "uniform",
        "constant_velocity",
    )
    assert (cfg.replan_every, cfg.guess_nodes, cfg.planner_branches) == (3, 6, 3)
    data = core_part(cfg)
    assert data["planner_duration_steps"] == [1, 5]
    assert data["planner_cost"] == "uncertainty"
    # the env runs with them (agents on the planner)
    env = coopsearch_env.CoopSearchParallelEnv(cfg, n_agents=3, max_steps=4)
    env.reset(seed=0)
    infos = env.step(dict.fromkeys(env.agents, np.array([0.0, 0.0, 1.0], np.float32)))[4]
    assert all(info["used_planner"] for info in infos.values())


def test_planner_fields_survive_replace_and_to_dict() -> None:
    cfg = CoopSearchConfig.from_kwargs(planner_cost="hull", replan_every=5)
    changed = cfg.replace(sigma=1.0)
    assert (changed.planner_cost, changed.replan_every) == ("hull", 5)
    data = changed.to_dict()
    assert data["planner_duration_steps"] == [2, 4]
    assert data["planner_cost"] == "hull"


def test_core_json_holds_only_the_rust_fields() -> None:
    cfg = CoopSearchConfig.from_kwargs(action_mode="discrete", clip_actions=True, n_agents=3)
    data = core_part(cfg)
    assert set(data) == set(RUST_FIELDS)
    assert not set(PYTHON_ONLY_FIELDS) & set(data)
    assert data["n_agents"] == 3


def test_overrides_are_applied_and_typed() -> None:
    cfg = CoopSearchConfig.from_kwargs(
        n_agents=3, width=120, grid=[12, 7], sigma=2, neighbor_radius=7.5, map_sharing="global"
    )
    assert cfg.n_agents == 3
    assert cfg.width == 120.0 and isinstance(cfg.width, float)
    assert cfg.grid == (12, 7)
    assert cfg.sigma == 2.0
    assert cfg.neighbor_radius == 7.5
    assert cfg.effective_neighbor_radius == 7.5
    assert CoopSearchConfig().effective_neighbor_radius == CoopSearchConfig().sensor_radius
    assert cfg.map_sharing == "global"


def test_numpy_values_are_accepted() -> None:
    cfg = CoopSearchConfig.from_kwargs(n_agents=np.int64(4), sigma=np.float32(2.0))
    assert cfg.n_agents == 4 and type(cfg.n_agents) is int
    assert cfg.sigma == 2.0


def test_unknown_field_is_rejected_with_the_allowed_names() -> None:
    with pytest.raises(ValueError, match="unknown config field") as info:
        CoopSearchConfig.from_kwargs(n_agent=3)
    message = str(info.value)
    assert "'n_agent'" in message
    assert "did you mean 'n_agents'" in message
    for name in ("n_agents", "sigma", "map_sharing", "action_mode", "render_mode", "preset"):
        assert name in message


def test_unknown_field_is_rejected_by_the_env_constructor() -> None:
    with pytest.raises(ValueError, match="'bogus'"):
        coopsearch_env.parallel_env(bogus=1)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("n_agents", 0),
        ("n_agents", -3),
        ("sigma", -1.5),
        ("dt", 0.0),
        ("dt", -0.25),
        ("max_steps", 0),
        ("sensor_radius", -2.5),
        ("map_sharing", "telepathy"),
        ("reward_mode", "selfish"),
        ("spawn", "teleport"),
        ("detection_probability", 1.5),
        ("grid", [0, 10]),
        ("planner_nodes", 0),
        ("planner_nodes", -1),
        ("planner_branches", 0),
        ("planner_control_samples", 0),
        ("planner_duration_steps", [3, 2]),
        ("planner_duration_steps", [0, 2]),
        ("planner_duration_steps", [2]),
        ("planner_cost", "cheapest"),
        ("planner_variant", "literal"),
        ("planner_weight_frechet", -1.0),
        ("planner_weight_hull", float("inf")),
        ("planner_weight_uncertainty", -0.5),
        ("planner_sampling", "greedy"),
        ("replan_every", 0),
        ("neighbor_guess", "psychic"),
    ],
)
def test_invalid_rust_values_name_the_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=re.escape(field)) as info:
        CoopSearchConfig.from_kwargs(**{field: value})
    message = str(info.value)
    if isinstance(value, str):
        assert value in message


def test_unknown_obstacle_type_is_rejected() -> None:
    with pytest.raises(ValueError, match=r"obstacle|type"):
        CoopSearchConfig.from_kwargs(obstacles=[{"type": "hexagon", "center": [1, 1]}])


@pytest.mark.parametrize(
    ("field", "value", "allowed"),
    [
        ("action_mode", "joystick", "'hybrid', 'control', 'discrete'"),
        ("action_mode", "planner", "'hybrid', 'control', 'discrete'"),
        ("action_mode", "Hybrid", "'hybrid', 'control', 'discrete'"),
        ("action_mode", None, "'hybrid', 'control', 'discrete'"),
        ("render_mode", "ansi", "'rgb_array', 'human'"),
        ("preset", "moon", "'default', 'obstacles'"),
        ("clip_actions", "yes", "True or False"),  # a core field, checked as every bool is
    ],
)
def test_invalid_python_values_name_field_and_allowed(
    field: str, value: object, allowed: str
) -> None:
    with pytest.raises(ValueError, match=re.escape(field)) as info:
        CoopSearchConfig.from_kwargs(**{field: value})
    message = str(info.value)
    assert repr(value) in message
    assert allowed in message


def test_plain_constructor_validates_too() -> None:
    with pytest.raises(ValueError, match="action_mode"):
        CoopSearchConfig(action_mode="joystick")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="n_agents"):
        CoopSearchConfig(n_agents=0)


def test_presets() -> None:
    names = _core.preset_names()
    assert "default" in names and "obstacles" in names
    assert core_part(CoopSearchConfig.from_kwargs(preset="default")) == json.loads(
        _core.preset_config_json("default")
    )
    obstacles = CoopSearchConfig.from_kwargs(preset="obstacles")
    assert obstacles.preset == "obstacles"
    assert len(obstacles.obstacles) > 0
    assert core_part(obstacles) == json.loads(_core.preset_config_json("obstacles"))


def test_overrides_apply_on_top_of_a_preset() -> None:
    preset = json.loads(_core.preset_config_json("obstacles"))
    cfg = CoopSearchConfig.from_kwargs(preset="obstacles", n_agents=3, sigma=2.0)
    data = core_part(cfg)
    assert data["n_agents"] == 3 and data["sigma"] == 2.0
    assert data["obstacles"] == preset["obstacles"]
    no_obstacles = CoopSearchConfig.from_kwargs(preset="obstacles", obstacles=[])
    assert no_obstacles.obstacles == ()


def test_replace_keeps_other_fields_and_does_not_reapply_the_preset() -> None:
    cfg = CoopSearchConfig.from_kwargs(preset="obstacles", n_agents=3, action_mode="discrete")
    changed = cfg.replace(sigma=4.0)
    assert changed.sigma == 4.0
    assert changed.n_agents == 3
    assert changed.obstacles == cfg.obstacles
    assert changed.action_mode == "discrete"
    with pytest.raises(ValueError, match="unknown config field"):
        cfg.replace(sigmaa=1.0)


def test_max_cycles_is_an_alias_of_max_steps() -> None:
    assert CoopSearchConfig.from_kwargs(max_cycles=17).max_steps == 17
    assert CoopSearchConfig.from_kwargs(max_cycles=17, max_steps=17).max_steps == 17
    with pytest.raises(ValueError, match=r"max_cycles=17 and max_steps=18 disagree"):
        CoopSearchConfig.from_kwargs(max_cycles=17, max_steps=18)


def test_explicit_obstacles_and_start_poses_round_trip() -> None:
    obstacles = [
        {"type": "circle", "center": [40.0, 40.0], "radius": 5.0},
        {"type": "rect", "min": [90.0, 10.0], "max": [100.0, 30.0]},
        {"type": "polygon", "vertices": [[60.0, 60.0], [70.0, 60.0], [65.0, 70.0]]},
    ]
    poses = [[10.0, 10.0, 0.0], [20.0, 10.0, 1.0]]
    cfg = CoopSearchConfig.from_kwargs(
        n_agents=2, obstacles=obstacles, spawn="explicit", start_poses=poses
    )
    assert len(cfg.obstacles) == 3
    assert cfg.obstacles[0]["type"] == "circle"
    assert cfg.start_poses == ((10.0, 10.0, 0.0), (20.0, 10.0, 1.0))
    assert core_part(cfg)["start_poses"] == poses


def test_config_is_frozen_hashable_and_picklable() -> None:
    cfg = CoopSearchConfig.from_kwargs(preset="obstacles")
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.n_agents = 3  # type: ignore[misc]
    assert hash(cfg) == hash(CoopSearchConfig.from_kwargs(preset="obstacles"))
    clone = pickle.loads(pickle.dumps(cfg))
    assert clone == cfg
    assert clone.to_core_json() == cfg.to_core_json()


def test_env_takes_a_config_object_plus_overrides() -> None:
    cfg = CoopSearchConfig.from_kwargs(n_agents=3)
    env = coopsearch_env.CoopSearchParallelEnv(cfg, sigma=2.0)
    assert env.config.n_agents == 3 and env.config.sigma == 2.0
    assert env.possible_agents == ["agent_0", "agent_1", "agent_2"]
    with pytest.raises(TypeError, match="CoopSearchConfig"):
        coopsearch_env.CoopSearchParallelEnv({"n_agents": 3})  # type: ignore[arg-type]


def test_to_dict_has_every_field() -> None:
    data = CoopSearchConfig().to_dict()
    assert set(data) == set(RUST_FIELDS) | set(PYTHON_ONLY_FIELDS)
    assert data["grid"] == [20, 10]


#: Values of the wrong type (or none that JSON can carry), for many fields: each error must
#: name the field, show the value and say what is allowed.
WRONG_TYPES: list[tuple[str, object, str]] = [
    ("n_agents", "6", "integer"),
    ("n_agents", 6.5, "integer"),
    ("n_agents", True, "integer"),
    ("n_agents", -1, "integer"),
    ("n_agents", 2**70, "integer"),
    ("n_agents", np.array([1, 2]), "integer"),
    ("n_targets", None, "integer"),
    ("max_steps", np.array([1, 2]), "integer"),
    ("max_steps", 1.0, "integer"),
    ("sigma", {1, 2}, "finite"),
    ("sigma", float("nan"), "finite"),
    ("tau", 1j, "finite"),
    ("tau", "10", "finite"),
    ("dt", None, "finite"),
    ("width", float("inf"), "finite"),
    ("width", np.float64("nan"), "finite"),
    ("phi_max", [0.5], "finite"),
    ("reward_target", -float("inf"), "finite"),
    ("neighbor_radius", "far", "finite"),
    ("neighbor_radius", [], ", or None"),
    ("detection_probability", b"1", "finite"),
    ("terminate_on_all_detected", 1, "True or False"),
    ("terminate_on_all_detected", "yes", "True or False"),
    ("map_sharing", 3, "one of 'none', 'perceived', 'global'"),
    ("map_sharing", None, "one of 'none', 'perceived', 'global'"),
    ("planner_cost", ["frechet"], "one of 'frechet', 'hull', 'uncertainty'"),
    ("grid", "ab", "a pair of integers [nx, ny]"),
    ("grid", (1.5, 2), "a pair of integers [nx, ny]"),
    ("grid", (20, 10, 1), "a pair of integers [nx, ny]"),
    ("grid", (-1, 10), "a pair of integers [nx, ny]"),
    ("planner_duration_steps", 3, "a pair of integers [min, max]"),
    ("start_poses", "x", "a list of poses [x, y, theta]"),
    ("start_poses", [[1.0, 2.0]], "a list of poses [x, y, theta]"),
    ("start_poses", [[1.0, 2.0, float("nan")]], "a list of poses [x, y, theta]"),
    ("obstacles", 5, "a list of obstacle dicts"),
    ("obstacles", [[1, 2]], "a list of obstacle dicts"),
    ("obstacles", [{"type": "circle", "center": {1, 2}, "radius": 1.0}], "obstacle dicts"),
    ("obstacles", [{"type": "circle", "center": [1, np.nan], "radius": 1.0}], "obstacle"),
]


@pytest.mark.parametrize(("field", "value", "allowed"), WRONG_TYPES)
def test_values_of_the_wrong_type_name_field_value_and_allowed(
    field: str, value: object, allowed: str
) -> None:
    for make in (
        lambda: CoopSearchConfig.from_kwargs(**{field: value}),
        lambda: CoopSearchConfig(**{field: value}),  # type: ignore[arg-type]
        lambda: CoopSearchConfig().replace(**{field: value}),
        lambda: coopsearch_env.parallel_env(**{field: value}),
    ):
        with pytest.raises(ValueError, match=rf"invalid config field `{field}`") as info:
            make()
        message = str(info.value)
        shown = repr(value)
        assert shown[:60] in message, message
        assert ", allowed " in message and allowed in message.split(", allowed ", 1)[1], message
        assert "line 1 column" not in message  # no JSON parser position: the field says it


def test_the_range_in_a_type_error_is_the_cores() -> None:
    """The allowed range shown for a wrong type is the one the core reports for a bad value."""
    with pytest.raises(ValueError, match="allowed") as by_range:
        CoopSearchConfig.from_kwargs(n_agents=0)
    with pytest.raises(ValueError, match="allowed") as by_type:
        CoopSearchConfig.from_kwargs(n_agents="6")
    assert str(by_range.value).split("allowed ")[1] == str(by_type.value).split("allowed ")[1]


def test_an_alias_with_a_wrong_value_is_named_as_given() -> None:
    with pytest.raises(ValueError, match=r"`max_cycles \(an alias of max_steps\)`: got array"):
        CoopSearchConfig.from_kwargs(max_cycles=np.array([1, 2]))
    with pytest.raises(ValueError, match="disagree"):
        CoopSearchConfig.from_kwargs(max_cycles=np.int64(5), max_steps=6)
    assert CoopSearchConfig.from_kwargs(max_cycles=np.int64(5), max_steps=5).max_steps == 5


@pytest.mark.parametrize(
    ("field", "value", "stored"),
    [
        ("n_agents", np.array(3), 3),
        ("sigma", np.float32(0.5), 0.5),
        ("sigma", np.int16(2), 2.0),
        ("grid", np.array([12, 6]), (12, 6)),
        ("start_poses", np.array([[10.0, 10.0, 0.0]]), ((10.0, 10.0, 0.0),)),
        ("terminate_on_all_detected", np.bool_(True), True),
        ("neighbor_radius", None, None),
    ],
)
def test_numpy_and_plain_values_of_the_right_type(
    field: str, value: object, stored: object
) -> None:
    extra: dict[str, object] = (
        {"n_agents": 1, "spawn": "explicit"} if field == "start_poses" else {}
    )
    cfg = CoopSearchConfig.from_kwargs(**extra, **{field: value})
    assert getattr(cfg, field) == stored


@pytest.mark.parametrize(
    ("obstacle", "problem"),
    [
        ({"kind": "circle"}, "missing field `type`"),
        ({"type": "hexagon", "center": [1, 1]}, "unknown variant `hexagon`"),
        ({"type": "circle", "center": [40, 40], "radius": 1, "x": 2}, "unknown field `x`"),
        ({"type": "circle", "center": [40], "radius": 1}, "invalid length 1"),
    ],
)
def test_bad_obstacle_contents_name_the_obstacle_and_the_allowed_forms(
    obstacle: dict[str, object], problem: str
) -> None:
    for make in (
        lambda: CoopSearchConfig.from_kwargs(obstacles=[obstacle]),
        lambda: CoopSearchConfig(obstacles=(obstacle,)),
    ):
        with pytest.raises(ValueError, match=r"invalid config field `obstacles\[0\]") as info:
            make()
        message = str(info.value)
        assert problem in message and repr(obstacle) in message
        assert 'allowed a list of obstacle dicts: {"type": "circle"' in message
        assert "line 1 column" not in message
