"""The scenario suite (README "Scenario suite"): the official checkers, the vector env and every
policy on each preset, and what each preset adds.

The `hotspots` and `moving` parts: targets from seeded clusters with a prior map (its own
observation and state part with ``obs_prior``), and targets that move and bounce.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from helpers import played_env
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, render_test
from pettingzoo.utils.conversions import parallel_to_aec

import coopsearch_env
from coopsearch_env import coopsearch_v0
from coopsearch_env.config import CoopSearchConfig
from coopsearch_env.policies import make_policy, policy_config
from coopsearch_env.rollout import run_episodes
from coopsearch_env.vector import vector_env

CHECKER_MAX_STEPS = 12
POLICIES = ["idc", "idc-paper", "random", "lawnmower", "greedy", "learned"]
#: The hotspots and moving presets, and the variants of their fields worth checking apart.
PRIOR_AND_MOTION: list[tuple[str, dict[str, Any]]] = [
    ("hotspots", {}),
    ("hotspots", {"obs_prior": True, "render_prior": True}),
    ("moving", {}),
    ("moving", {"target_motion": "waypoints", "target_speed": 3.0, "preset_obstacles": True}),
]
IDS = ["hotspots", "hotspots-obs-prior", "moving", "moving-waypoints-obstacles"]


def scenario(preset: str, fields: dict[str, Any], **more: Any) -> dict[str, Any]:
    """Keyword arguments of an env of ``preset`` with ``fields`` (``preset_obstacles``: the
    ``obstacles`` preset's layout as well)."""
    fields = dict(fields)
    if fields.pop("preset_obstacles", False):
        fields["obstacles"] = CoopSearchConfig.from_kwargs(preset="obstacles").obstacles
    return {"preset": preset, **fields, **more}


@pytest.mark.parametrize(("preset", "fields"), PRIOR_AND_MOTION, ids=IDS)
def test_pettingzoo_checkers_pass(preset: str, fields: dict[str, Any]) -> None:
    kwargs = scenario(preset, fields, max_steps=CHECKER_MAX_STEPS)
    env = coopsearch_env.parallel_env(**kwargs)
    parallel_api_test(env, num_cycles=3 * CHECKER_MAX_STEPS)
    env.close()
    aec = parallel_to_aec(coopsearch_env.parallel_env(**kwargs))
    api_test(aec, num_cycles=3 * CHECKER_MAX_STEPS)
    aec.close()
    parallel_seed_test(lambda **extra: coopsearch_env.parallel_env(**kwargs, **extra))


@pytest.mark.parametrize(("preset", "fields"), PRIOR_AND_MOTION, ids=IDS)
def test_render_and_gymnasium_checkers_pass(preset: str, fields: dict[str, Any]) -> None:
    pytest.importorskip("pygame")
    kwargs = scenario(preset, fields, max_steps=CHECKER_MAX_STEPS)
    render_test(lambda **extra: coopsearch_v0.env(**kwargs, **extra))
    env = gymnasium.make(coopsearch_env.gym_env.GYM_ENV_ID, **kwargs)
    check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize(("preset", "fields"), PRIOR_AND_MOTION, ids=IDS)
def test_the_vector_env_is_the_parallel_env_with_seed_plus_index(
    preset: str, fields: dict[str, Any]
) -> None:
    kwargs = scenario(preset, fields, n_agents=3, max_steps=15)
    venv = vector_env(3, **kwargs)
    obs, _ = venv.reset(seed=70)
    envs = [coopsearch_env.parallel_env(**kwargs) for _ in range(3)]
    firsts = [env.reset(seed=70 + i)[0] for i, env in enumerate(envs)]
    for i, env in enumerate(envs):
        assert np.array_equal(obs[i], np.stack([firsts[i][a] for a in env.possible_agents]))
    rng = np.random.default_rng(5)
    for _ in range(15):
        actions = rng.uniform(-1, 1, size=(3, 3, 3)).astype(np.float32)
        actions[..., 2] = np.where(rng.random((3, 3)) < 0.3, 0.5, -0.5)
        obs, *_ = venv.step(actions)
        for i, env in enumerate(envs):
            step = env.step({a: actions[i, j] for j, a in enumerate(env.possible_agents)})
            assert np.array_equal(obs[i], np.stack([step[0][a] for a in env.possible_agents]))
            assert venv.core.env_bytes(i) == env.core.to_bytes()


def assert_core_rollout_is_the_stepped_episode(config: Any, policy: str, seed: int) -> None:
    """The core's rollout of ``policy`` and the ParallelEnv stepped by its Python driver give
    the same episode metrics, bit for bit."""
    (episode,) = run_episodes(config, policy, [seed])
    env = played_env(config, policy, seed)
    np.testing.assert_equal(episode.metrics, dict(env.core.metrics()))


def play_episode(preset: str, policy: str) -> dict[str, float]:
    """A 40-step episode of ``policy`` on ``preset``, every action in its space; the
    episode's metrics. The shipped learned policy takes the default observation, so
    obs_prior stays off."""
    mode = "control" if policy == "learned" else "hybrid"
    env = coopsearch_env.parallel_env(
        preset=preset, max_steps=40, action_mode=mode, **policy_config(policy)
    )
    agent = make_policy(policy, env, 3)
    observations, _ = env.reset(seed=3)
    agent.reset(3)
    steps = 0
    while env.agents:
        actions = agent(observations)
        assert all(env.action_space(a).contains(actions[a]) for a in env.agents)
        observations, *_ = env.step(actions)
        steps += 1
    assert steps == 40
    metrics = env.core.metrics()
    assert 0.0 < metrics["mean_uncertainty"] <= 1.0
    return metrics


@pytest.mark.parametrize("preset", ["hotspots", "moving"])
@pytest.mark.parametrize("policy", POLICIES)
def test_every_policy_runs_an_episode(preset: str, policy: str) -> None:
    play_episode(preset, policy)


@pytest.mark.parametrize("preset", ["hotspots", "moving"])
def test_greedy_rolled_out_in_the_core_is_the_stepped_episode(preset: str) -> None:
    # the core's rollout gives the greedy controller the prior from the simulator, the
    # Python policy reads it from the env: the same episodes bit for bit
    config = CoopSearchConfig.from_kwargs(preset=preset, n_agents=4, max_steps=50)
    assert_core_rollout_is_the_stepped_episode(config, "greedy", 8)


def test_greedy_uses_the_prior_and_lawnmower_and_random_ignore_it() -> None:
    def poses(policy: str, **fields: Any) -> np.ndarray:
        env = coopsearch_env.parallel_env(preset="hotspots", max_steps=30, **fields)
        agent = make_policy(policy, env, 1)
        observations, _ = env.reset(seed=1)
        agent.reset(1)
        while env.agents:
            observations, *_ = env.step(agent(observations))
        return env.core.poses()

    # a weight of 0 keeps the clusters' centres (the same stream) but spreads the targets
    # uniformly, and the prior with them: greedy then drives elsewhere
    flat = {"hotspot_weight": 0.0}
    assert not np.array_equal(poses("greedy"), poses("greedy", **flat))
    for policy in ("lawnmower", "random"):
        assert np.array_equal(poses(policy), poses(policy, **flat))


def test_the_prior_is_an_observation_and_state_part_with_obs_prior() -> None:
    plain = coopsearch_env.parallel_env(preset="hotspots")
    default = coopsearch_env.parallel_env()
    assert plain.observation_space("agent_0") == default.observation_space("agent_0")
    assert plain.state_space == default.state_space
    assert "prior" not in plain.obs_layout.names

    env = coopsearch_env.parallel_env(preset="hotspots", obs_prior=True)
    observations, _ = env.reset(seed=4)
    prior = env.prior()
    assert prior.shape == (10, 20) and prior.dtype == np.float64
    assert abs(prior.sum() - 1.0) < 1e-12
    assert np.array_equal(prior, env.core.prior())
    part = env.obs_layout["prior"]
    assert (part.shape, part.stop) == ((10, 20), env.obs_layout.size)
    size = default.observation_space("agent_0").shape[0] + 200
    assert env.observation_space("agent_0").shape == (size,)
    for agent in env.agents:
        np.testing.assert_array_equal(
            env.split_observation(observations[agent])["prior"], prior.astype(np.float32)
        )
    np.testing.assert_array_equal(env.state()[-200:], prior.astype(np.float32).ravel())
    # the most likely cells are those of the clusters' centres
    centres = env.core.hotspots()
    assert centres.shape == (3, 2)
    cells = {(int(y // 10), int(x // 7.5)) for x, y in centres}
    top = np.argsort(prior.ravel())[::-1][:9]
    assert cells & {divmod(int(c), 20) for c in top}

    # the same layout on every preset: a flat prior where there is none
    flat = coopsearch_env.parallel_env(obs_prior=True)
    flat.reset(seed=4)
    assert flat.observation_space("agent_0") == env.observation_space("agent_0")
    np.testing.assert_array_equal(flat.prior(), np.full((10, 20), 1 / 200))
    assert not flat.core.has_prior() and flat.core.hotspots().shape == (0, 2)


def test_the_learned_policy_refuses_the_prior_layout() -> None:
    env = coopsearch_env.parallel_env(preset="hotspots", obs_prior=True, action_mode="control")
    with pytest.raises(ValueError, match="entries"):
        make_policy("learned", env, 0)


def test_moving_targets_move_and_the_metrics_follow_them() -> None:
    env = coopsearch_env.parallel_env(preset="moving", max_steps=200)
    env.reset(seed=2)
    start = env.core.targets()
    rng = np.random.default_rng(0)
    positions = [start]
    while env.agents:
        env.step({a: rng.uniform(-1, 1, 3).astype(np.float32) for a in env.agents})
        positions.append(env.core.targets())
    track = np.stack(positions)  # (steps + 1, m, 2)
    step_lengths = np.linalg.norm(np.diff(track, axis=0), axis=-1)
    # 1 m/s for 0.5 s a step, less where a target bounced
    assert step_lengths.max() <= 0.5 + 1e-9
    assert np.median(step_lengths) == pytest.approx(0.5)
    assert ((track[..., 0] >= 0) & (track[..., 0] <= 150)).all()
    assert ((track[..., 1] >= 0) & (track[..., 1] <= 100)).all()
    series = env.core.time_series()
    assert len(series["total_target_strength"]) == 200
    first = series["first_detection_time"]
    assert first.shape == (8,) and np.isfinite(first).any()
    # the same seed, the same motion; another seed, another
    again = coopsearch_env.parallel_env(preset="moving", max_steps=200)
    again.reset(seed=2)
    np.testing.assert_array_equal(again.core.targets(), start)
    again.reset(seed=3)
    assert not np.array_equal(again.core.targets(), start)


def test_pickled_moving_envs_go_on_as_the_original() -> None:
    import pickle

    env = coopsearch_env.parallel_env(preset="moving", target_motion="waypoints", max_steps=60)
    env.reset(seed=5)
    actions = {a: np.array([0.5, 0.1, -1.0], dtype=np.float32) for a in env.agents}
    for _ in range(20):
        env.step(actions)
    copy = pickle.loads(pickle.dumps(env))
    for _ in range(20):
        a = env.step(actions)[0]
        b = copy.step(actions)[0]
        for agent in a:
            np.testing.assert_array_equal(a[agent], b[agent])
    np.testing.assert_array_equal(env.core.targets(), copy.core.targets())


def _picture(steps: int = 0, **fields: Any) -> np.ndarray:
    env = coopsearch_env.parallel_env(render_mode="rgb_array", **fields)
    env.reset(seed=6)
    for _ in range(steps):
        env.step({a: np.array([0.0, 0.0, -1.0], dtype=np.float32) for a in env.agents})
    picture = env.render()
    assert picture is not None
    return picture


def test_render_shows_the_prior_as_a_toggle_and_the_tracks_of_moving_targets() -> None:
    off = _picture(preset="hotspots")
    on = _picture(preset="hotspots", render_prior=True)
    assert off.shape == on.shape
    assert not np.array_equal(off, on)
    # the default picture is untouched by the toggle's absence
    assert np.array_equal(_picture(), _picture(render_prior=False))
    track = np.array([255, 140, 0], dtype=np.uint8)
    moving = _picture(10, preset="moving")
    still = _picture(10)
    assert (moving == track).all(axis=-1).sum() > 20
    assert (still == track).all(axis=-1).sum() == 0


@pytest.mark.parametrize(
    ("field", "value", "allowed"),
    [
        ("hotspot_clusters", 17, "[0, 16]"),
        ("hotspot_spread", 0.0, "(0, 10000]"),
        ("hotspot_weight", 1.5, "[0, 1]"),
        ("target_speed", -1.0, "[0, 100]"),
        ("target_turn", 4.0, "[0, 3.14"),
        ("target_motion", "teleport", "'random_walk'"),
        ("obs_prior", 1, "True or False"),
    ],
)
def test_bad_scenario_fields_name_the_field_and_the_range(
    field: str, value: Any, allowed: str
) -> None:
    with pytest.raises(ValueError, match=field) as info:
        coopsearch_env.parallel_env(preset="hotspots", **{field: value})
    assert allowed in str(info.value)


def test_presets_are_sets_of_fields_that_any_field_overrides() -> None:
    hot = CoopSearchConfig.from_kwargs(preset="hotspots")
    assert (hot.hotspot_clusters, hot.hotspot_spread, hot.hotspot_weight) == (3, 8.0, 0.9)
    assert hot.replace(hotspot_clusters=0).hotspot_clusters == 0
    moving = CoopSearchConfig.from_kwargs(preset="moving", target_speed=2.5)
    assert (moving.target_motion, moving.target_speed) == ("random_walk", 2.5)
    # presets combine through their fields: moving targets around hotspots
    both = coopsearch_env.parallel_env(preset="moving", hotspot_clusters=2)
    both.reset(seed=1)
    assert both.core.has_prior() and both.core.hotspots().shape == (2, 2)
    defaults = CoopSearchConfig()
    assert (defaults.hotspot_clusters, defaults.target_motion) == (0, "static")
    assert not defaults.obs_prior


# ---------------------------------------------------------------------------------- cluttered
# Obstacles generated per episode (rust/core/src/layout.rs): the checkers, the vector env and
# every policy on the preset, the layout by seed alone, and the policies and the picture
# following the episode's obstacles.

CLUTTERED: list[dict[str, Any]] = [{}, {"n_agents": 10, "spawn": "edge", "clutter_count": [4, 8]}]
CLUTTERED_IDS = ["cluttered", "cluttered-edge-n10"]


@pytest.mark.parametrize("fields", CLUTTERED, ids=CLUTTERED_IDS)
def test_cluttered_passes_the_pettingzoo_checkers(fields: dict[str, Any]) -> None:
    kwargs = {"preset": "cluttered", **fields, "max_steps": CHECKER_MAX_STEPS}
    env = coopsearch_env.parallel_env(**kwargs)
    parallel_api_test(env, num_cycles=3 * CHECKER_MAX_STEPS)
    env.close()
    aec = parallel_to_aec(coopsearch_env.parallel_env(**kwargs))
    api_test(aec, num_cycles=3 * CHECKER_MAX_STEPS)
    aec.close()
    parallel_seed_test(lambda **extra: coopsearch_env.parallel_env(**kwargs, **extra))


def test_cluttered_passes_the_render_and_gymnasium_checkers() -> None:
    pytest.importorskip("pygame")
    kwargs = {"preset": "cluttered", "max_steps": CHECKER_MAX_STEPS}
    render_test(lambda **extra: coopsearch_v0.env(**kwargs, **extra))
    env = gymnasium.make(coopsearch_env.gym_env.GYM_ENV_ID, **kwargs)
    check_env(env.unwrapped)
    env.close()


def test_the_cluttered_vector_env_is_the_parallel_env_with_seed_plus_index() -> None:
    kwargs = {"preset": "cluttered", "n_agents": 3, "max_steps": 8}
    venv = vector_env(3, **kwargs)
    envs = [coopsearch_env.parallel_env(**kwargs) for _ in range(3)]
    rng = np.random.default_rng(6)
    for seed in (40, 90):  # two layouts per env, drawn by the seeds alone
        obs, _ = venv.reset(seed=seed)
        firsts = [env.reset(seed=seed + i)[0] for i, env in enumerate(envs)]
        layouts = [env.obstacles() for env in envs]
        assert layouts[0] != layouts[1] != layouts[2]
        for i, env in enumerate(envs):
            assert np.array_equal(obs[i], np.stack([firsts[i][a] for a in env.possible_agents]))
            assert venv.core.env_bytes(i) == env.core.to_bytes()
        for _ in range(7):
            actions = rng.uniform(-1, 1, size=(3, 3, 3)).astype(np.float32)
            actions[..., 2] = np.where(rng.random((3, 3)) < 0.3, 0.5, -0.5)
            obs, *_ = venv.step(actions)
            for i, env in enumerate(envs):
                step = env.step({a: actions[i, j] for j, a in enumerate(env.possible_agents)})
                assert np.array_equal(obs[i], np.stack([step[0][a] for a in env.possible_agents]))
                assert venv.core.env_bytes(i) == env.core.to_bytes()


@pytest.mark.parametrize("policy", POLICIES)
def test_every_policy_runs_a_cluttered_episode(policy: str) -> None:
    metrics = play_episode("cluttered", policy)
    if policy != "learned":
        # the planner and the scripted checks know the episode's obstacles
        assert metrics["obstacle_collisions"] <= 1, metrics


def test_the_seed_alone_gives_the_cluttered_layout() -> None:
    env = coopsearch_env.parallel_env(preset="cluttered")
    with pytest.raises(RuntimeError, match="reset"):
        env.obstacles()
    env.reset(seed=11)
    layout = env.obstacles()
    assert 12 <= len(layout) <= 20
    assert {o["type"] for o in layout} <= {"circle", "rect", "polygon"}
    again = coopsearch_env.parallel_env(preset="cluttered")
    again.reset(seed=12)
    assert again.obstacles() != layout
    again.reset(seed=11)
    assert again.obstacles() == layout
    # the config's format: fed back as a fixed layout, the same world
    fixed = coopsearch_env.parallel_env(obstacles=layout)
    fixed.reset(seed=0)
    assert fixed.obstacles() == layout
    assert fixed.core.obstacles_json() == env.core.obstacles_json()
    # no clutter: the config's own obstacles
    plain = coopsearch_env.parallel_env(preset="obstacles")
    plain.reset(seed=11)
    assert plain.obstacles() == [dict(o) for o in plain.config.obstacles]


@pytest.mark.parametrize("policy", ["random", "lawnmower", "greedy"])
def test_cluttered_scripted_episodes_in_the_core_are_the_stepped_ones(policy: str) -> None:
    # the core's rollout gives the controllers the obstacles from the simulator, the Python
    # policy from the env at every call: the same episodes bit for bit
    config = CoopSearchConfig.from_kwargs(preset="cluttered", n_agents=4, max_steps=50)
    assert_core_rollout_is_the_stepped_episode(config, policy, 9)


def test_a_pickled_cluttered_env_keeps_its_layout() -> None:
    import pickle

    env = coopsearch_env.parallel_env(preset="cluttered", max_steps=40)
    env.reset(seed=5)
    actions = {a: np.array([0.5, 0.1, -1.0], dtype=np.float32) for a in env.agents}
    for _ in range(5):
        env.step(actions)
    copy = pickle.loads(pickle.dumps(env))
    assert copy.obstacles() == env.obstacles()
    for _ in range(10):
        a, b = env.step(actions)[0], copy.step(actions)[0]
        for agent in a:
            np.testing.assert_array_equal(a[agent], b[agent])


def test_the_picture_shows_the_episodes_obstacles() -> None:
    env = coopsearch_env.parallel_env(preset="cluttered", render_mode="rgb_array")
    obstacle = np.array([70, 70, 74], dtype=np.uint8)
    ppm = env.config.pixels_per_meter
    pictures = []
    for seed in (1, 2):
        env.reset(seed=seed)
        picture = env.render()
        assert picture is not None
        for o in env.obstacles():
            if o["type"] == "circle":
                x, y = o["center"]
            elif o["type"] == "rect":
                x, y = np.add(o["min"], o["max"]) / 2
            else:
                x, y = np.mean(o["vertices"], axis=0)
            row, col = int((env.config.height - y) * ppm), int(x * ppm)
            # the centre of an obstacle is drawn as obstacle (no sensor circle over it there
            # unless an agent is near: one of the two colours)
            assert (picture[row, col] == obstacle).all() or picture[row, col].max() > 200
        pictures.append(picture)
    assert not np.array_equal(pictures[0], pictures[1])


@pytest.mark.parametrize(
    ("fields", "field", "allowed"),
    [
        ({"clutter_count": (5, 2)}, "clutter_count", "min <= max"),
        ({"clutter_size": (0.0, 3.0)}, "clutter_size", "0 < min"),
        ({"clutter_size": (1.0,)}, "clutter_size", "a list of 2"),
        ({"clutter_gap": 4.0}, "clutter_gap", "turning diameter"),
        ({"clutter_shapes": (0.0, 0.0, 0.0)}, "clutter_shapes", "not all 0"),
        ({"clutter_version": 2}, "clutter_version", "[1]"),
        ({"clutter_count": (40, 60), "clutter_size": (30.0, 30.0)}, "clutter_count", "fits"),
    ],
)
def test_bad_clutter_fields_name_the_field_and_the_range(
    fields: dict[str, Any], field: str, allowed: str
) -> None:
    # a count that cannot fit is found by the trial placement of the env's construction
    with pytest.raises(ValueError, match=field) as info:
        coopsearch_env.parallel_env(preset="cluttered", **fields)
    assert allowed in str(info.value)


def test_the_cluttered_preset_is_a_set_of_fields() -> None:
    config = CoopSearchConfig.from_kwargs(preset="cluttered")
    assert (config.clutter_count, config.clutter_size, config.clutter_gap) == (
        (12, 20),
        (4.0, 14.0),
        8.0,
    )
    assert (config.clutter_shapes, config.clutter_version) == ((1.0, 1.0, 1.0), 1)
    assert config.replace(clutter_count=(0, 0)).clutter_count == (0, 0)
    defaults = CoopSearchConfig()
    assert defaults.clutter_count == (0, 0)


def test_cluttered_combines_with_hotspots() -> None:
    # clusters among generated obstacles: the prior and the layout of one episode
    both = coopsearch_env.parallel_env(preset="cluttered", hotspot_clusters=2)
    both.reset(seed=1)
    assert both.core.has_prior() and len(both.obstacles()) >= 12


# ------------------------------------------------------------------------------ reverse driving
# v_min down to -v_max: the car backs out of a wall it faces (README "Scenario suite").

REVERSE: list[dict[str, Any]] = [
    {"v_min": -5.0},
    {"v_min": -2.0, "preset": "cluttered", "action_mode": "control"},
]
REVERSE_IDS = ["reverse", "reverse-cluttered-control"]


def _reverse_kwargs(fields: dict[str, Any], **more: Any) -> dict[str, Any]:
    return {"preset": "default", **fields, **more}


@pytest.mark.parametrize("fields", REVERSE, ids=REVERSE_IDS)
def test_reverse_passes_the_checkers(fields: dict[str, Any]) -> None:
    kwargs = _reverse_kwargs(fields, max_steps=CHECKER_MAX_STEPS)
    env = coopsearch_env.parallel_env(**kwargs)
    parallel_api_test(env, num_cycles=3 * CHECKER_MAX_STEPS)
    env.close()
    aec = parallel_to_aec(coopsearch_env.parallel_env(**kwargs))
    api_test(aec, num_cycles=3 * CHECKER_MAX_STEPS)
    aec.close()
    parallel_seed_test(lambda **extra: coopsearch_env.parallel_env(**kwargs, **extra))
    pytest.importorskip("pygame")
    render_test(lambda **extra: coopsearch_v0.env(**kwargs, **extra))
    gym = gymnasium.make(coopsearch_env.gym_env.GYM_ENV_ID, **kwargs)
    check_env(gym.unwrapped)
    gym.close()


def test_reverse_scales_the_speed_action_and_observation() -> None:
    env = coopsearch_env.parallel_env(v_min=-5.0, n_agents=1, max_steps=4)
    observations, _ = env.reset(seed=0)
    space = env.observation_space("agent_0")
    speed = env.obs_layout["own_pose"].start + 4
    assert space.low[speed] == -1.0 and space.high[speed] == 1.0
    assert coopsearch_env.parallel_env().observation_space("agent_0").low[speed] == 0.0
    # a[0] = -1 is full reverse: the car backs up 2.5 m in a step, its speed entry -1
    before = env.core.poses()[0].copy()
    observations, *_ = env.step({"agent_0": np.array([-1.0, 0.0, -1.0], dtype=np.float32)})
    after = env.core.poses()[0]
    heading = np.array([np.cos(before[2]), np.sin(before[2])])
    moved = after[:2] - before[:2]
    if env.core.metrics()["obstacle_collisions"] == 0:
        assert moved @ heading == pytest.approx(-2.5)
    assert observations["agent_0"][speed] == -1.0
    assert space.contains(observations["agent_0"])
    # the discrete space keeps its forward primitives
    discrete = coopsearch_env.parallel_env(v_min=-5.0, action_mode="discrete")
    assert discrete.action_space("agent_0") == coopsearch_env.parallel_env(
        action_mode="discrete"
    ).action_space("agent_0")


@pytest.mark.parametrize("policy", ["idc", "random", "lawnmower", "greedy"])
def test_a_car_facing_a_wall_backs_out_when_it_can_reverse(policy: str) -> None:
    def final_x(v_min: float) -> float:
        env = coopsearch_env.parallel_env(
            n_agents=1,
            v_min=v_min,
            max_steps=30,
            spawn="explicit",
            start_poses=[(149.5, 50.0, 0.0)],
        )
        agent = make_policy(policy, env, 2)
        observations, _ = env.reset(seed=2)
        agent.reset(2)
        while env.agents:
            observations, *_ = env.step(agent(observations))
        return float(env.core.poses()[0][0])

    assert final_x(-5.0) < 144.0
    assert final_x(0.0) > 145.0  # forwards only, it cannot turn away within 0.5 m


def test_reverse_episodes_in_the_core_are_the_stepped_ones() -> None:
    config = CoopSearchConfig.from_kwargs(v_min=-5.0, n_agents=4, max_steps=40)
    for policy in ("random", "lawnmower", "greedy"):
        assert_core_rollout_is_the_stepped_episode(config, policy, 6)


def test_v_min_below_minus_v_max_is_refused() -> None:
    with pytest.raises(ValueError, match="v_min") as info:
        coopsearch_env.parallel_env(v_min=-6.0)
    assert "-v_max" in str(info.value)


def test_presets_lists_every_preset_with_the_fields_it_sets() -> None:
    presets = coopsearch_env.presets()
    assert list(presets) == ["default", "obstacles", "cluttered", "hotspots", "moving"]
    assert presets["default"] == {}
    assert presets["cluttered"]["clutter_count"] == [12, 20]
    assert presets["hotspots"]["hotspot_clusters"] == 3
    assert presets["moving"]["target_motion"] == "random_walk"
    for name, fields in presets.items():
        # the fields alone, on the default world, make the preset's world
        by_name = coopsearch_env.parallel_env(preset=name, max_steps=5)
        by_fields = coopsearch_env.parallel_env(**fields, max_steps=5)
        by_name.reset(seed=3)
        by_fields.reset(seed=3)
        assert by_name.core.to_bytes() == by_fields.core.to_bytes(), name
