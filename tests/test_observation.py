from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
import pytest

import coopsearch_env
from coopsearch_env import split_observation
from coopsearch_env.observation import ObservationLayout

PART_NAMES = ("own_pose", "own_map", "neighbors", "targets", "time_left")


def random_actions(env: Any, rng: np.random.Generator) -> dict[str, Any]:
    """Random actions in the env's mode; in "hybrid" mode about half of them on the planner."""
    mode = env.config.action_mode
    if mode == "discrete":
        return {a: int(rng.integers(0, 12)) for a in env.agents}
    width = 3 if mode == "hybrid" else 2
    return {a: rng.uniform(-1, 1, width).astype(np.float32) for a in env.agents}


@pytest.fixture
def env(make_env: Any) -> coopsearch_env.CoopSearchParallelEnv:
    e: coopsearch_env.CoopSearchParallelEnv = make_env(
        n_agents=4, n_targets=5, grid=[7, 4], obs_neighbors=3, max_steps=30
    )
    e.reset(seed=3)
    return e


def test_layout_names_and_dims(env: Any) -> None:
    raw = env.core.obs_layout()
    assert [name for name, _, _ in raw] == list(PART_NAMES)
    layout = env.obs_layout
    assert layout.names == PART_NAMES
    assert layout.size == env.core.obs_dim
    assert layout["own_pose"].shape == (6,)
    assert layout["own_map"].shape == (4, 7)  # (ny, nx)
    assert layout["neighbors"].shape == (3, 6)  # (obs_neighbors, 6)
    assert layout["targets"].shape == (5, 4)  # (n_targets, 4)
    assert layout["time_left"].shape == (1,)


@pytest.mark.parametrize(
    "fields",
    [{}, {"obs_rays": 5, "obs_prior": True}, {"obs_neighbors": 0, "grid": [3, 9]}],
)
def test_part_shapes_follow_the_cores_rules(make_env: Any, fields: dict[str, Any]) -> None:
    """Each part's shape comes from the core's rule of its kind (observation.py keeps no width
    of its own): a fixed part as long as the core says, maps (ny, nx), rows of the core's width,
    one per neighbour slot or target; the parts are the core's, in its order."""
    from coopsearch_env import _core

    env = make_env(**fields)
    c = env.config
    nx, ny = c.grid
    rules = {name: (kind, width) for name, kind, width in _core.observation_parts()}
    assert list(rules) == [
        "own_pose", "own_map", "neighbors", "targets", "time_left", "rays", "prior"
    ]  # fmt: skip
    names = list(env.obs_layout.names)
    assert names == [n for n in rules if n in names]
    counts = {"neighbors": c.obs_neighbors, "targets": c.n_targets}
    for part in env.obs_layout.parts:
        kind, width = rules[part.name]
        want = {
            "fixed": (width,),
            "map": (ny, nx),
            "rows": (counts.get(part.name, -1), width),
            "vector": (c.obs_rays,),
        }[kind]
        assert part.shape == want, part.name
        assert math.prod(part.shape) == part.length
    assert rules["own_pose"] == ("fixed", 6) and rules["targets"] == ("rows", 4)


def test_layout_parts_tile_the_observation(env: Any) -> None:
    position = 0
    for _, start, length in env.core.obs_layout():
        assert start == position
        position += length
    assert position == env.core.obs_dim


def test_split_observation_shapes_and_views(env: Any) -> None:
    obs, _ = env.reset(seed=3)
    parts = env.split_observation(obs["agent_1"])
    assert tuple(parts) == PART_NAMES
    assert {k: v.shape for k, v in parts.items()} == {
        "own_pose": (6,),
        "own_map": (4, 7),
        "neighbors": (3, 6),
        "targets": (5, 4),
        "time_left": (1,),
    }
    for value in parts.values():
        assert np.shares_memory(value, obs["agent_1"])
    flat = np.concatenate([v.ravel() for v in parts.values()])
    assert np.array_equal(flat, obs["agent_1"])


def test_split_with_the_raw_layout_and_batches(env: Any) -> None:
    obs, _ = env.reset(seed=3)
    batch = np.stack([obs[a] for a in env.possible_agents])
    parts = split_observation(batch, env.core.obs_layout(), grid=env.config.grid)
    assert parts["own_map"].shape == (4, 4, 7)
    assert parts["neighbors"].shape == (4, 3, 6)
    single = split_observation(obs["agent_2"], env.obs_layout)
    assert np.array_equal(parts["targets"][2], single["targets"])


def test_split_errors(env: Any) -> None:
    with pytest.raises(ValueError, match="needs grid"):
        split_observation(np.zeros(env.core.obs_dim, np.float32), env.core.obs_layout())
    with pytest.raises(ValueError, match=r"expected \(\.\.\., \d+\)"):
        env.split_observation(np.zeros(5, np.float32))
    with pytest.raises(ValueError, match="own_map"):
        ObservationLayout.from_core([("own_map", 0, 10)], grid=(4, 4))
    with pytest.raises(KeyError, match="no observation part 'radar'"):
        env.obs_layout["radar"]


@pytest.mark.parametrize("action_mode", ["hybrid", "control", "discrete"])
@pytest.mark.parametrize("preset", ["default", "obstacles"])
def test_observations_stay_in_bounds(make_env: Any, action_mode: str, preset: str) -> None:
    env = make_env(
        n_agents=6,
        sigma=4.0,
        max_steps=80,
        map_sharing="perceived",
        action_mode=action_mode,
        preset=preset,
    )
    obs, _ = env.reset(seed=8)
    low, high = env.core.obs_bounds()
    rng = np.random.default_rng(0)
    while True:
        for o in obs.values():
            assert np.all(np.isfinite(o))
            assert np.all(o >= low) and np.all(o <= high)
        if not env.agents:
            break
        obs = env.step(random_actions(env, rng))[0]


@pytest.mark.parametrize("plan", [0.0, 1.0])  # a[2] = 0 is off the planner, 1 on it
def test_time_left_decreases_to_zero(make_env: Any, plan: float) -> None:
    env = make_env(n_agents=2, max_steps=10)
    obs, _ = env.reset(seed=0)
    values = [float(env.split_observation(obs["agent_0"])["time_left"][0])]
    while env.agents:
        obs = env.step({a: np.array([0.0, 0.0, plan], np.float32) for a in env.agents})[0]
        values.append(float(env.split_observation(obs["agent_0"])["time_left"][0]))
    assert values[0] == pytest.approx(1.0)
    assert values[-1] == pytest.approx(0.0)
    assert all(b < a for a, b in itertools.pairwise(values))


@pytest.mark.parametrize("action_mode", ["hybrid", "control"])
def test_own_map_is_the_agents_uncertainty(make_env: Any, action_mode: str) -> None:
    env = make_env(n_agents=3, grid=[9, 5], max_steps=40, action_mode=action_mode)
    obs, _ = env.reset(seed=4)
    rng = np.random.default_rng(2)
    for _ in range(15):
        obs = env.step(random_actions(env, rng))[0]
    for i, agent in enumerate(env.possible_agents):
        own_map = env.split_observation(obs[agent])["own_map"]
        expected = env.core.agent_uncertainty(i)
        assert expected.shape == own_map.shape == (5, 9)
        np.testing.assert_allclose(own_map, expected, atol=1e-6)
    # somebody scanned something: the maps are not all ones
    assert any(env.core.agent_uncertainty(i).min() < 1.0 for i in range(3))


@pytest.mark.parametrize("action_mode", ["hybrid", "control"])
def test_own_pose_matches_the_core_poses(make_env: Any, action_mode: str) -> None:
    env = make_env(n_agents=4, max_steps=30, action_mode=action_mode)
    cfg = env.config
    obs, _ = env.reset(seed=6)
    rng = np.random.default_rng(1)
    for _ in range(6):
        obs = env.step(random_actions(env, rng))[0]
        poses = env.core.poses()
        for i, agent in enumerate(env.possible_agents):
            pose = env.split_observation(obs[agent])["own_pose"]
            x, y, theta = poses[i]
            np.testing.assert_allclose(
                pose[:4],
                [x / cfg.width, y / cfg.height, np.cos(theta), np.sin(theta)],
                atol=1e-5,
            )


def test_a_lone_agent_perceives_no_neighbour(make_env: Any) -> None:
    env = make_env(n_agents=1, max_steps=5)
    obs, _ = env.reset(seed=0)
    assert not env.split_observation(obs["agent_0"])["neighbors"].any()


# --- the range-sensor part (`obs_rays`) ----------------------------------------------------


def reference_ray(
    x: float, y: float, angle: float, world: tuple[float, float], obstacles: Any, reach: float
) -> float:
    """Distance along the ray at ``angle`` from ``(x, y)`` to the first wall or obstacle, at most
    ``reach``; written independently of the core's: circles by the chord through the closest
    approach, rects and convex polygons by clipping the ray against each edge's half-plane."""
    dx, dy = math.cos(angle), math.sin(angle)
    width, height = world
    best = reach
    for at, step, side in ((x, dx, width), (y, dy, height)):
        if step > 0:
            best = min(best, (side - at) / step)
        elif step < 0:
            best = min(best, -at / step)
    for o in obstacles:
        if o["type"] == "circle":
            (cx, cy), r = o["center"], o["radius"]
            along = (cx - x) * dx + (cy - y) * dy
            miss2 = (cx - x) ** 2 + (cy - y) ** 2 - along**2
            if along > 0 and miss2 <= r * r:
                best = min(best, along - math.sqrt(r * r - miss2))
            continue
        if o["type"] == "rect":
            (x0, y0), (x1, y1) = o["min"], o["max"]
            vertices = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
        else:
            vertices = [tuple(v) for v in o["vertices"]]
        # orient anticlockwise, then keep the part of the ray left of every edge
        area = sum(a[0] * b[1] - b[0] * a[1] for a, b in zip(vertices, vertices[1:] + vertices[:1]))
        if area < 0:
            vertices.reverse()
        enter, leave = 0.0, math.inf
        for (ax, ay), (bx, by) in zip(vertices, vertices[1:] + vertices[:1]):
            nx, ny = -(by - ay), bx - ax  # inward normal
            inside = (x - ax) * nx + (y - ay) * ny
            rate = dx * nx + dy * ny
            if rate == 0:
                if inside < 0:
                    leave = -math.inf
            elif rate > 0:
                enter = max(enter, -inside / rate)
            else:
                leave = min(leave, -inside / rate)
        if enter <= leave:
            best = min(best, enter)
    return best


def test_rays_are_hand_computed_distances_at_a_known_pose(make_env: Any) -> None:
    # At (30, 40) facing +x, a circle of radius 10 at (50, 40); range 100 m. Ray k at k * 45
    # degrees anticlockwise: the circle 10 m ahead, the top wall 60 sqrt 2 / 60 m off, the left
    # wall 30 sqrt 2 / 30 / 30 sqrt 2 m off, the bottom wall 40 / 40 sqrt 2 m off (the 45- and
    # 315-degree rays pass the circle 10 sqrt 2 m from its centre).
    env = make_env(
        n_agents=1,
        obs_rays=8,
        obs_ray_range=100.0,
        obstacles=[{"type": "circle", "center": [50.0, 40.0], "radius": 10.0}],
        spawn="explicit",
        start_poses=[[30.0, 40.0, 0.0]],
    )
    obs, _ = env.reset(seed=0)
    rays = env.split_observation(obs["agent_0"])["rays"]
    s = math.sqrt(2.0)
    want = [10, 60 * s, 60, 30 * s, 30, 30 * s, 40, 40 * s]
    np.testing.assert_allclose(rays, np.array(want) / 100.0, rtol=0, atol=1e-6)
    assert env.obs_layout.names == (*PART_NAMES, "rays")
    assert env.obs_layout["rays"].shape == (8,)
    low, high = env.core.obs_bounds()
    rays_slice = slice(env.obs_layout["rays"].start, env.obs_layout["rays"].stop)
    assert (low[rays_slice] == 0).all() and (high[rays_slice] == 1).all()
    # the range clips; the state has no such part
    clipped = make_env(**{**env.config.to_dict(), "obs_ray_range": 40.0})
    obs, _ = clipped.reset(seed=0)
    np.testing.assert_allclose(
        clipped.split_observation(obs["agent_0"])["rays"],
        [0.25, 1, 1, 1, 0.75, 1, 1, 1],
        rtol=0,
        atol=1e-6,
    )
    assert clipped.core.state_dim == make_env(n_agents=1).core.state_dim


@pytest.mark.parametrize("preset", ["obstacles", "cluttered"])
def test_rays_see_every_wall_and_obstacle_from_any_pose(make_env: Any, preset: str) -> None:
    """From the poses of random episodes (the generated obstacles of ``cluttered`` too), every
    ray holds the reference distance over the range."""
    reach = 30.0
    env = make_env(preset=preset, obs_rays=8, obs_ray_range=reach, obs_prior=True, max_steps=40)
    assert env.obs_layout.names == (*PART_NAMES, "rays", "prior")
    rng = np.random.default_rng(5)
    world = (env.config.width, env.config.height)
    checked = 0
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        obstacles = env.core.obstacles()
        while True:
            for i, agent in enumerate(env.possible_agents):
                x, y, theta = env.core.poses()[i]
                rays = env.split_observation(obs[agent])["rays"]
                want = [
                    reference_ray(x, y, theta + 2 * math.pi * k / 8, world, obstacles, reach)
                    for k in range(8)
                ]
                np.testing.assert_allclose(rays, np.array(want) / reach, rtol=0, atol=1e-5)
                checked += 1
            if not env.agents:
                break
            obs = env.step(random_actions(env, rng))[0]
    assert checked == 3 * 41 * env.config.n_agents


def test_the_vector_env_writes_the_same_rays(make_env: Any) -> None:
    config = {"preset": "cluttered", "obs_rays": 16, "n_agents": 3, "max_steps": 5}
    venv = coopsearch_env.vector_env(2, **config)
    obs, _ = venv.reset(seed=11)
    for i in range(2):
        env = make_env(**config)
        single, _ = env.reset(seed=11 + i)
        assert np.array_equal(obs[i], np.stack([single[a] for a in env.possible_agents]))
    venv.close()
