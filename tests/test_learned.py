"""Exported actors (coopsearch_env.learned, inference in the core) and their policy names.

Actors here are synthetic (random layers of the exported format); tests/test_train.py checks
the export of a trained SB3 actor against SB3's own predictions.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from helpers import random_actor

import coopsearch_env
from coopsearch_env import learned
from coopsearch_env.actions import CONTROL_PRIMITIVES, PLANNER_ACTION
from coopsearch_env.learned import (
    LearnedPolicy,
    LearnedWeights,
    MissingWeightsError,
    ObsLayout,
    egocentric_features,
    load_weights,
    save_weights,
)
from coopsearch_env.policies import make_policy, policy_config
from coopsearch_env.vector import vector_env

OBS_DIM = 269  # the default config's


def synthetic(
    mode: str,
    seed: int = 0,
    hidden: tuple[int, ...] = (16, 16),
    normalise: bool = False,
    features: str = "none",
) -> LearnedWeights:
    """A random actor of the exported format (tanh layers, a linear head)."""
    layout = ObsLayout.from_config(coopsearch_env.CoopSearchConfig())
    width = OBS_DIM + (layout.extra_dim if features == "egocentric" else 0)
    return random_actor(
        [width, *hidden, 2 if mode == "control" else 3],
        (*["tanh"] * len(hidden), "identity"),
        mode,
        seed=seed,
        var_range=(0.01, 1.0) if normalise else None,
        obs_clip=5.0 if normalise else None,
        metadata={"command": "synthetic", "seed": seed},
        features=features,
        layout=layout if features != "none" else None,
    )


def with_planner_bias(weights: LearnedWeights, bias: float) -> LearnedWeights:
    """The hybrid actor with its planner output pushed to ``bias`` (and its weights zeroed)."""
    last_w = weights.weights[-1].copy()
    last_b = weights.biases[-1].copy()
    last_w[2] = 0.0
    last_b[2] = bias
    return replace(
        weights, weights=(*weights.weights[:-1], last_w), biases=(*weights.biases[:-1], last_b)
    )


def reference_forward(weights: LearnedWeights, obs: np.ndarray) -> np.ndarray:
    """The actor in float64, written out plainly."""
    x = np.asarray(obs, dtype=np.float64)
    if weights.features == "egocentric":
        x = np.concatenate([x, egocentric_features(obs, weights.layout)], axis=1)
    if weights.obs_mean is not None:
        x = (x - weights.obs_mean) / np.sqrt(weights.obs_var.astype(np.float64) + 1e-8)
        x = np.clip(x, -weights.obs_clip, weights.obs_clip)
    for w, b, act in zip(weights.weights, weights.biases, weights.activations):
        x = x @ w.T.astype(np.float64) + b
        x = np.tanh(x) if act == "tanh" else np.maximum(x, 0) if act == "relu" else x
    return np.clip(x, -1.0, 1.0)


def random_obs(env: Any, count: int, seed: int = 0) -> np.ndarray:
    space = env.observation_space(env.possible_agents[0])
    space.seed(seed)
    return np.stack([space.sample() for _ in range(count)])


# ------------------------------------------------------------------------------ the file
@pytest.mark.parametrize("features", ["none", "egocentric"])
@pytest.mark.parametrize("normalise", [False, True])
@pytest.mark.parametrize("mode", ["control", "hybrid"])
def test_saved_weights_load_back_exactly_and_compute_the_same(
    tmp_path: Path, make_env: Any, mode: str, normalise: bool, features: str
) -> None:
    weights = synthetic(mode, normalise=normalise, features=features)
    path = tmp_path / "actor.npz"
    save_weights(path, weights)
    loaded = load_weights(path)
    assert loaded.action_mode == mode
    assert loaded.activations == weights.activations
    assert loaded.metadata == weights.metadata
    assert (loaded.features, loaded.layout, loaded.obs_dim) == (features, weights.layout, 269)
    for a, b in zip(loaded.weights + loaded.biases, weights.weights + weights.biases):
        np.testing.assert_array_equal(a, b)
    obs = random_obs(make_env(), 64)
    out = loaded.forward(obs)
    assert out.dtype == np.float32 and out.shape == (64, weights.action_dim)
    np.testing.assert_allclose(out, reference_forward(weights, obs), atol=1e-5)
    # any leading shape, e.g. (num_envs, n_agents, obs_dim)
    np.testing.assert_array_equal(loaded.forward(obs.reshape(8, 8, -1)).reshape(64, -1), out)
    # the file holds no pickles
    with np.load(path, allow_pickle=False) as data:
        assert "metadata" in data.files


def test_bad_files_and_layers_are_named(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="no exported policy"):
        load_weights(tmp_path / "none.npz")
    other = tmp_path / "other.npz"
    np.savez(other, x=np.zeros(3))
    with pytest.raises(ValueError, match="not an exported coopsearch policy"):
        load_weights(other)
    good = synthetic("control")
    with pytest.raises(ValueError, match="activation 'sigmoid'"):
        replace(good, activations=("sigmoid", "tanh", "identity"))
    with pytest.raises(ValueError, match="action_mode 'discrete'"):
        replace(good, action_mode="discrete")
    with pytest.raises(ValueError, match="gives 2 outputs"):
        replace(good, action_mode="hybrid")
    with pytest.raises(ValueError, match="must end in \\(269,\\)"):
        good.forward(np.zeros((3, 10), dtype=np.float32))


def test_egocentric_features_are_in_the_agents_frame(make_env: Any) -> None:
    env = make_env(n_agents=2, spawn="explicit", start_poses=[[20, 50, 0.0], [30, 55, np.pi / 2]])
    obs, _ = env.reset(seed=1)
    layout = ObsLayout.from_config(env.config)
    features = egocentric_features(np.stack([obs["agent_0"], obs["agent_1"]]), layout)
    assert features.shape == (2, layout.extra_dim) == (2, 48 + 8 + 4 * 5 + 2 * 8)
    walls = features[:, 48:56] * learned.RAY_SCALE_M  # rays 0, +-30, +-60, +-90, 180 degrees
    # agent 0 at (20, 50) facing +x: the far wall is beyond the 50 m scale, 20 m behind
    np.testing.assert_allclose(walls[0], [50, 50, 50, 50, 50, 50, 50, 20], atol=1e-4)
    # agent 1 at (30, 55) facing +y: 45 m ahead, the x = 0 wall 30 m to its left
    np.testing.assert_allclose(walls[1][[0, 3, 5]], [45, 30 / np.cos(np.pi / 6), 30], atol=1e-3)
    # each sees the other: agent 1 is 10 m ahead and 5 m left of agent 0 (R = 20 m) and
    # heads 90 degrees to its left; agent 0 is 5 m behind and 10 m left of agent 1
    np.testing.assert_allclose(features[0, 56:60], [0.5, 0.25, 0.0, 1.0], atol=1e-6)
    np.testing.assert_allclose(features[1, 56:60], [-0.25, 0.5, 0.0, -1.0], atol=1e-6)
    # just after the reset the ground within the sensor radius is swept: the inner ring is 0
    np.testing.assert_array_equal(features[:, :8], 0.0)
    far = features[:, 16:24]  # beyond 40 m: untouched ground (or no cells in that sector)
    assert ((far == 0) | (far > 0.9)).all() and (far > 0.9).sum() >= 8


# ------------------------------------------------------------------------------ the policy
@pytest.mark.parametrize("trained", ["control", "hybrid"])
@pytest.mark.parametrize("action_mode", ["control", "hybrid", "discrete"])
def test_actions_fit_every_action_mode_and_learned_never_plans(
    make_env: Any, trained: str, action_mode: str
) -> None:
    weights = synthetic(trained, seed=3)
    if trained == "hybrid":
        weights = with_planner_bias(weights, 5.0)  # asks for the planner at every step
    env = make_env(n_agents=4, action_mode=action_mode, max_steps=40)
    policy = LearnedPolicy(env, seed=0, weights=weights)
    obs, _ = env.reset(seed=1)
    planned = 0
    while env.agents:
        actions = policy(obs)
        assert set(actions) == set(obs)
        for agent, action in actions.items():
            assert env.action_space(agent).contains(action), (agent, action)
            if trained == "control" and action_mode == "hybrid":
                assert action[2] == -1.0
            if trained == "control" and action_mode == "discrete":
                assert 0 <= action < PLANNER_ACTION
        obs, _, _, _, infos = env.step(actions)
        planned += sum(info["used_planner"] for info in infos.values())
    if trained == "control" or action_mode == "control":
        assert planned == 0  # the control actor never plans; control mode has no planner
        assert env.core.metrics()["planner_share"] == 0.0
    else:
        assert planned == 4 * 40


def test_a_hybrid_actor_plans_exactly_where_its_flag_is_positive(make_env: Any) -> None:
    weights = synthetic("hybrid", seed=5)
    env = make_env(n_agents=6)
    obs = random_obs(env, 500, seed=2)
    raw = weights.forward(obs)
    assert 0 < (raw[:, 2] > 0).sum() < 500  # both cases occur
    env_h = make_env(n_agents=6, action_mode="hybrid")
    np.testing.assert_array_equal(LearnedPolicy(env_h, weights=weights, shield=False).act(obs), raw)
    env_d = make_env(n_agents=6, action_mode="discrete")
    discrete = LearnedPolicy(env_d, weights=weights).act(obs)
    assert discrete.dtype == np.int64
    np.testing.assert_array_equal(discrete == PLANNER_ACTION, raw[:, 2] > 0)


def test_discrete_mode_takes_the_nearest_primitive(make_env: Any) -> None:
    env = make_env(action_mode="discrete")  # v_min 0, v_max 5
    base = synthetic("control")
    # an actor whose output is its last bias: zero the last layer's weights
    zero = np.zeros_like(base.weights[-1])

    def primitive_for(a0: float, a1: float) -> int:
        weights = replace(
            base,
            weights=(*base.weights[:-1], zero),
            biases=(*base.biases[:-1], np.array([a0, a1], dtype=np.float32)),
        )
        return int(LearnedPolicy(env, weights=weights).act(np.zeros((1, OBS_DIM)))[0])

    table = {p: k for k, p in enumerate(CONTROL_PRIMITIVES)}
    assert primitive_for(1.0, 0.0) == table[(1.0, 0.0)]  # full speed straight
    assert primitive_for(-1.0, 0.1) == table[(0.0, 0.0)]  # standing: stop
    assert primitive_for(-1.0, 0.9) == table[(0.5, 1.0)]  # standing at full lock: nearer
    assert primitive_for(0.0, -1.0) == table[(0.5, -1.0)]  # half speed, full right
    assert primitive_for(0.6, 0.4) == table[(1.0, 0.5)]  # v = 0.8 v_max, phi = 0.4 phi_max
    assert primitive_for(-0.4, 0.2) == table[(0.5, 0.0)]  # v = 0.3 v_max, nearer 0.5 than 0


def test_deterministic_whatever_the_seed_and_batched_like_the_dict_interface(
    make_env: Any,
) -> None:
    weights = synthetic("hybrid", seed=7)
    env = make_env(n_agents=6, action_mode="hybrid")
    obs, _ = env.reset(seed=4)
    first = LearnedPolicy(env, seed=0, weights=weights)
    second = LearnedPolicy(env, seed=123, weights=weights)
    second.reset(seed=99)
    a, b = first(obs), second(obs)
    assert a.keys() == b.keys()
    for agent in a:
        np.testing.assert_array_equal(a[agent], b[agent])
        assert a[agent].dtype == np.float32
    # the vector env: act over (num_envs, n_agents, obs_dim) gives the parallel env's actions
    venv = vector_env(3, action_mode="hybrid", n_agents=6)
    batch, _ = venv.reset(seed=4)
    policy = LearnedPolicy(venv, weights=weights)
    actions = policy.act(batch)
    assert actions.shape == (3, 6, 3)
    np.testing.assert_array_equal(actions[0], np.stack([a[k] for k in env.possible_agents]))
    venv.step(actions)  # valid for the vector env as they are


@pytest.mark.parametrize("n_agents", [8, 10])
def test_one_network_drives_any_team_size(make_env: Any, n_agents: int) -> None:
    env = make_env(n_agents=n_agents, action_mode="control", max_steps=5)
    policy = LearnedPolicy(env, weights=synthetic("control"))
    obs, _ = env.reset(seed=0)
    while env.agents:
        obs = env.step(policy(obs))[0]


def test_egocentric_actors_decode_with_the_envs_geometry(make_env: Any) -> None:
    weights = synthetic("control", features="egocentric")
    env = make_env(width=90.0, height=60.0, action_mode="control")
    policy = LearnedPolicy(env, weights=weights, shield=False)
    assert policy.weights.layout == ObsLayout.from_config(env.config)
    obs, _ = env.reset(seed=0)
    batch = np.stack([obs[a] for a in env.possible_agents])
    expected = reference_forward(replace(weights, layout=policy.weights.layout), batch)
    np.testing.assert_allclose(policy.act(batch), expected, atol=1e-5)


def test_an_env_with_another_observation_size_is_refused(make_env: Any) -> None:
    env = make_env(grid=(10, 5))
    with pytest.raises(ValueError, match=r"observations have 119 entries.*trained on 269"):
        LearnedPolicy(env, weights=synthetic("control"))
    with pytest.raises(ValueError, match="unknown agents"):
        LearnedPolicy(make_env(), weights=synthetic("control"), agents=["agent_9"])
    policy = LearnedPolicy(make_env(n_agents=2), weights=synthetic("control"), agents=["agent_1"])
    with pytest.raises(ValueError, match="does not drive 'agent_0'"):
        policy({"agent_0": np.zeros(OBS_DIM, dtype=np.float32)})


# ------------------------------------------------------------------------------ the names
def test_make_policy_names_without_shipped_weights_say_how_to_train(
    make_env: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(learned, "WEIGHTS_DIR", tmp_path)
    env = make_env()
    for name in ("learned", "learned-hybrid"):
        with pytest.raises(MissingWeightsError, match=r"baselines/train\.py") as info:
            make_policy(name, env, seed=0)
        assert isinstance(info.value, ValueError) and isinstance(info.value, FileNotFoundError)
        assert f"{name}.npz" in str(info.value)


def test_make_policy_loads_the_shipped_files(
    make_env: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(learned, "WEIGHTS_DIR", tmp_path)
    save_weights(tmp_path / "learned.npz", synthetic("control", seed=1))
    save_weights(tmp_path / "learned-hybrid.npz", synthetic("hybrid", seed=2))
    env = make_env(action_mode="discrete")
    control = make_policy("learned", env, seed=0)
    hybrid = make_policy("learned-hybrid", env, seed=0)
    assert isinstance(control, LearnedPolicy) and not control.calls_planner
    assert isinstance(hybrid, LearnedPolicy) and hybrid.calls_planner
    obs, _ = env.reset(seed=0)
    assert all(0 <= a < PLANNER_ACTION for a in control(obs).values())
    # an exported file by its path (as baselines/compare.py --policies passes it)
    by_path = make_policy(str(tmp_path / "learned-hybrid.npz"), env, seed=0)
    assert isinstance(by_path, LearnedPolicy) and by_path.calls_planner
    with pytest.raises(FileNotFoundError, match="no exported policy"):
        make_policy(str(tmp_path / "missing.npz"), env, seed=0)


@pytest.mark.parametrize("name", ["learned", "learned-hybrid"])
def test_the_shipped_policies_if_installed(make_env: Any, name: str) -> None:
    path = learned.shipped_path(name)
    if not path.is_file():
        pytest.skip(f"{path} not shipped yet")
    weights = load_weights(path)
    assert weights.action_mode == learned.SHIPPED[name]
    for key in ("command", "config", "total_steps", "wall_time_s", "versions"):
        assert key in weights.metadata
    env = make_env(action_mode="hybrid", max_steps=20, **policy_config(name))
    policy = make_policy(name, env, seed=0)
    obs, _ = env.reset(seed=0)
    while env.agents:
        obs, *_, infos = env.step(policy(obs))
        if name == "learned":
            assert not any(info["used_planner"] for info in infos.values())


# ------------------------------------------------------------------------------ no torch
def test_loads_and_runs_where_importing_torch_fails(tmp_path: Path) -> None:
    path = tmp_path / "actor.npz"
    save_weights(path, synthetic("hybrid"))
    script = textwrap.dedent(
        f"""
        import importlib.abc, sys

        class NoTorch(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path=None, target=None):
                if name == "torch" or name.startswith("torch."):
                    raise ImportError("torch is blocked in this test")
                return None

        sys.meta_path.insert(0, NoTorch())
        import coopsearch_env, coopsearch_env.learned, coopsearch_env.policies
        import coopsearch_env.vector, coopsearch_env.classical
        from coopsearch_env.policies import make_policy, policy_config
        from coopsearch_env.learned import LearnedPolicy

        env = coopsearch_env.parallel_env(action_mode="discrete", max_steps=10)
        policy = LearnedPolicy(env, weights={str(path)!r})
        obs, _ = env.reset(seed=0)
        while env.agents:
            obs = env.step(policy(obs))[0]
        for name in ("learned", "learned-hybrid"):
            if coopsearch_env.learned.shipped_path(name).is_file():
                seen = coopsearch_env.parallel_env(
                    action_mode="discrete", max_steps=10, **policy_config(name)
                )
                make_policy(name, seen, seed=0)(seen.reset(seed=0)[0])
            else:  # not shipped: the clear error, not an ImportError
                try:
                    make_policy(name, env, seed=0)
                except coopsearch_env.learned.MissingWeightsError:
                    pass
        assert not any(m == "torch" or m.startswith("torch.") for m in sys.modules)
        print("ok")
        """
    )
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120, cwd=tmp_path
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ok"


def test_the_package_outside_integrations_never_imports_torch(tmp_path: Path) -> None:
    package = Path(coopsearch_env.__file__).parent
    modules = sorted(
        f"coopsearch_env.{p.stem}" for p in package.glob("*.py") if p.stem != "__init__"
    )
    script = (
        f"import sys, importlib\nfor m in {modules!r}:\n    importlib.import_module(m)\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('torch', "
        "'stable_baselines3', 'torchrl')))"
    )
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120, cwd=tmp_path
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"
