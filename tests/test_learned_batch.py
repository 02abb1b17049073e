"""A learned policy's action depends on its own observation and the weights alone, bit for
bit: whatever the batch it is computed in, the threads and the study's workers and chunks
(the core's fixed-order inference, ``rust/core/src/learned``), and it is the documented
function (float64 references of the network and of the egocentric features, written here).
"""

from __future__ import annotations

import csv
import hashlib
import importlib
import os
import pickle
import re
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
from coopsearch_env.learned import LearnedPolicy, LearnedWeights, ObsLayout, load_weights
from coopsearch_env.vector import vector_env

LAYOUT = ObsLayout.from_config(coopsearch_env.CoopSearchConfig())
SIZES = (1, 5, 37, 64)


def network(
    features: str = "none", normalise: bool = True, seed: int = 0, mode: str = "hybrid"
) -> LearnedWeights:
    """A random actor (tanh, relu and linear layers), its outputs mostly inside (-1, 1)."""
    width = LAYOUT.obs_dim + (LAYOUT.extra_dim if features == "egocentric" else 0)
    return random_actor(
        [width, 48, 32, 2 if mode == "control" else 3],
        ("tanh", "relu", "identity"),
        mode,
        seed=seed,
        bias_scale=0.2,
        var_range=(0.05, 2.0) if normalise else None,
        obs_clip=4.0 if normalise else None,
        features=features,
        layout=LAYOUT if features != "none" else None,
    )


def env_observations(steps: int = 3, seed: int = 0, **observed: Any) -> np.ndarray:
    """Observations of a vector env stepped with random actions: 8 envs x 6 agents a step
    (``observed``: the optional observation parts an actor needs)."""
    venv = vector_env(8, n_agents=6, action_mode="control", **observed)
    venv.action_space.seed(seed)
    obs, _ = venv.reset(seed=seed)
    rows = [obs.reshape(-1, obs.shape[-1])]
    for _ in range(steps - 1):
        obs = venv.step(venv.action_space.sample())[0]
        rows.append(obs.reshape(-1, obs.shape[-1]))
    venv.close()
    return np.concatenate(rows).astype(np.float32)


def sampled_observations(count: int, seed: int, **observed: Any) -> np.ndarray:
    """Observations anywhere in the observation space, headings as unit vectors."""
    rng = np.random.default_rng(seed)
    env = coopsearch_env.parallel_env(**observed)
    space = env.observation_space(env.possible_agents[0])
    space.seed(seed)
    obs = np.stack([space.sample() for _ in range(count)]).astype(np.float32)
    theta = rng.uniform(-np.pi, np.pi, count)
    obs[:, 2], obs[:, 3] = np.cos(theta), np.sin(theta)
    return obs


def actors() -> dict[str, LearnedWeights]:
    out = {
        "random, normalised": network(),
        "egocentric, normalised": network("egocentric", seed=1),
    }
    for name in learned.SHIPPED:
        if learned.shipped_path(name).is_file():
            out[name] = load_weights(learned.shipped_path(name))
    return out


ACTORS = actors()


# ------------------------------------------------------------------------ any batch, any order
@pytest.mark.parametrize("name", list(ACTORS))
def test_each_row_acts_the_same_in_any_batch(name: str) -> None:
    weights = ACTORS[name]
    seen = weights.observation_config()
    obs = np.concatenate([env_observations(**seen), sampled_observations(60, seed=2, **seen)])
    alone = np.stack([weights.forward(row) for row in obs])  # one row at a time
    assert alone.shape == (len(obs), weights.action_dim)
    assert (np.abs(alone) < 1).any(), "every output saturated: the test would see little"
    for size in SIZES:
        for start in (0, 7, len(obs) - size):
            batch = weights.forward(obs[start : start + size])
            assert batch.tobytes() == alone[start : start + size].tobytes(), (size, start)
    # the whole batch, reversed and shuffled, and as (num_envs, n_agents, obs_dim)
    order = np.random.default_rng(0).permutation(len(obs))
    assert weights.forward(obs[order]).tobytes() == alone[order].tobytes()
    assert weights.forward(obs[::-1]).tobytes() == alone[::-1].tobytes()
    grid = weights.forward(obs[:48].reshape(8, 6, -1))
    assert grid.reshape(48, -1).tobytes() == alone[:48].tobytes()


@pytest.mark.parametrize("action_mode", ["control", "hybrid", "discrete"])
def test_the_vector_envs_actions_are_each_agents_own(action_mode: str) -> None:
    """What the reported defect measured: ``policy.act`` over 37 sub-environments gives each
    agent the action it gets alone, in every action mode."""
    weights = network(mode="hybrid", seed=3)
    venv = vector_env(37, n_agents=4, action_mode=action_mode)
    obs, _ = venv.reset(seed=11)
    policy = LearnedPolicy(venv, weights=weights, shield=False)
    batch = policy.act(obs)
    for e in range(37):
        alone = policy.act(obs[e : e + 1])[0]
        assert batch[e].tobytes() == alone.tobytes(), e
        for a in range(4):
            assert batch[e, a].tobytes() == policy.act(obs[e, a]).tobytes(), (e, a)
    venv.close()


def test_the_result_does_not_depend_on_the_number_of_threads(tmp_path: Path) -> None:
    """Batches above 64 rows are shared among the core's threads: the same bits with 1, 2 and
    3 of them (each run in a fresh interpreter, as the thread count is fixed at start)."""
    path = tmp_path / "actor.npz"
    learned.save_weights(path, network("egocentric", seed=4))
    obs_path = tmp_path / "obs.npy"
    np.save(obs_path, sampled_observations(300, seed=5))
    script = textwrap.dedent(
        f"""
        import hashlib, numpy as np
        from coopsearch_env.learned import load_weights, egocentric_features
        w = load_weights({str(path)!r})
        obs = np.load({str(obs_path)!r})
        out = w.forward(obs).tobytes() + egocentric_features(obs, w.layout).tobytes()
        print(hashlib.sha256(out).hexdigest())
        """
    )
    digests = set()
    for threads in ("1", "2", "3"):
        done = subprocess.run(
            [sys.executable, "-c", script],
            capture_output=True,
            text=True,
            timeout=120,
            cwd=tmp_path,
            env={**os.environ, "RAYON_NUM_THREADS": threads},
        )
        assert done.returncode == 0, done.stderr
        digests.add(done.stdout.strip())
    weights = load_weights(path)
    assert weights.layout is not None
    obs = np.load(obs_path)
    alone = np.concatenate([weights.forward(obs[k : k + 1]) for k in range(len(obs))])
    features = np.concatenate(
        [learned.egocentric_features(obs[k : k + 1], weights.layout) for k in range(len(obs))]
    )
    assert digests == {hashlib.sha256(alone.tobytes() + features.tobytes()).hexdigest()}


# ------------------------------------------------------------------------ float64 references
def reference_features(obs: np.ndarray, layout: ObsLayout) -> tuple[np.ndarray, np.ndarray]:
    """The egocentric features in float64, from their definition; and for each row the
    smallest distance of a cell to a bin's edge (in sectors, and in metres to a ring), where
    float32 and float64 may bin a cell differently."""
    x = obs.astype(np.float64)
    b, cells = len(x), layout.nx * layout.ny
    px, py = x[:, :1] * layout.width, x[:, 1:2] * layout.height
    c, s = x[:, 2:3], x[:, 3:4]
    cx = np.tile((np.arange(layout.nx) + 0.5) * layout.width / layout.nx, layout.ny)
    cy = np.repeat((np.arange(layout.ny) + 0.5) * layout.height / layout.ny, layout.nx)
    dx, dy = cx - px, cy - py
    forward, left = dx * c + dy * s, dy * c - dx * s
    position = (np.arctan2(left, forward) + np.pi) * learned.SECTORS / (2 * np.pi)
    sector = np.minimum(np.floor(position).astype(int), learned.SECTORS - 1)
    distance = np.hypot(dx, dy)
    ring = sum((distance > edge).astype(int) for edge in learned.RINGS_M)
    index = ring * learned.SECTORS + sector
    bins = learned.SECTORS * (len(learned.RINGS_M) + 1)
    eta = x[:, 6 : 6 + cells]
    sums, counts = np.zeros((b, bins)), np.zeros((b, bins))
    for row in range(b):
        np.add.at(sums[row], index[row], eta[row])
        np.add.at(counts[row], index[row], 1)
    mean, mass = sums / np.maximum(counts, 1), sums * bins / cells
    angles = np.asarray(learned.RAY_ANGLES)
    rx, ry = c * np.cos(angles) - s * np.sin(angles), s * np.cos(angles) + c * np.sin(angles)
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(rx > 1e-6, (layout.width - px) / rx, np.where(rx < -1e-6, -px / rx, np.inf))
        ty = np.where(ry > 1e-6, (layout.height - py) / ry, np.where(ry < -1e-6, -py / ry, np.inf))
    walls = np.clip(np.minimum(tx, ty) / learned.RAY_SCALE_M, 0, 1)
    start = 6 + cells
    nb = x[:, start : start + 6 * layout.k].reshape(b, layout.k, 6)
    p, ndx, ndy, hc, hs = (nb[..., j] for j in range(5))
    neighbours = np.stack(
        [ndx * c + ndy * s, ndy * c - ndx * s, hc * c + hs * s, hs * c - hc * s], -1
    )
    neighbours *= p[..., None]
    start += 6 * layout.k
    tg = x[:, start : start + 4 * layout.m].reshape(b, layout.m, 4)
    tdx, tdy = tg[..., 1] * layout.width, tg[..., 2] * layout.height
    targets = np.stack([tdx * c + tdy * s, tdy * c - tdx * s], -1) / learned.TARGET_SCALE_M
    targets = np.clip(targets, -3, 3) * tg[..., :1]
    parts = [mean, mass, walls, neighbours.reshape(b, -1), targets.reshape(b, -1)]
    if layout.prior:  # the prior map ends the observation (after the rays)
        prior = x[:, x.shape[1] - cells :]
        weighted = np.zeros((b, bins))
        for row in range(b):
            np.add.at(weighted[row], index[row], eta[row] * prior[row])
        parts.append(weighted * bins)
    features = np.concatenate(parts, axis=1)
    edge = np.minimum(
        np.abs(position - np.round(position)).min(axis=1),
        np.min([np.abs(distance - e).min(axis=1) for e in learned.RINGS_M], axis=0),
    )
    return features, edge


def unambiguous(obs: np.ndarray, layout: ObsLayout) -> np.ndarray:
    """The rows none of whose cells lies within rounding of a bin's edge."""
    _, edge = reference_features(obs, layout)
    keep = obs[edge > 1e-4]
    assert len(keep) > 0.9 * len(obs)
    return keep


@pytest.mark.parametrize(
    "layout",
    [LAYOUT, ObsLayout(width=90.0, height=60.0, nx=9, ny=6, k=3, m=2, radius=25.0)],
    ids=["default", "other"],
)
def test_features_match_a_float64_reference(layout: ObsLayout) -> None:
    rng = np.random.default_rng(6)
    count = 200
    obs = rng.uniform(-1, 1, (count, layout.obs_dim)).astype(np.float32)
    obs[:, :2] = rng.uniform(-0.05, 1.05, (count, 2))  # some a little outside the area
    theta = rng.uniform(-np.pi, np.pi, count)
    obs[:, 2], obs[:, 3] = np.cos(theta), np.sin(theta)
    cells = layout.nx * layout.ny
    obs[:, 6 : 6 + cells] = rng.uniform(0, 1, (count, cells))
    slots = obs[:, 6 + cells : 6 + cells + 6 * layout.k].reshape(count, layout.k, 6)
    slots[..., 0] = rng.integers(0, 2, (count, layout.k))  # present or not
    start = 6 + cells + 6 * layout.k
    targets = obs[:, start : start + 4 * layout.m].reshape(count, layout.m, 4)
    targets[..., 0] = rng.integers(0, 2, (count, layout.m))
    obs = unambiguous(obs, layout)
    got = learned.egocentric_features(obs, layout)
    want, _ = reference_features(obs, layout)
    assert got.dtype == np.float32 and got.shape == want.shape == (len(obs), layout.extra_dim)
    np.testing.assert_allclose(got, want, rtol=2e-6, atol=2e-6)
    # and on the env's own observations
    real = unambiguous(env_observations(), LAYOUT)
    got = learned.egocentric_features(real, LAYOUT)
    np.testing.assert_allclose(got, reference_features(real, LAYOUT)[0], rtol=2e-6, atol=2e-6)


def reference_forward(weights: LearnedWeights, obs: np.ndarray) -> np.ndarray:
    """The actor in float64 from its definition (features from the float64 reference)."""
    x = obs.astype(np.float64)
    if weights.layout is not None and weights.features == "egocentric":
        x = np.concatenate([x, reference_features(obs, weights.layout)[0]], axis=1)
    if weights.obs_mean is not None and weights.obs_var is not None:
        scale = 1.0 / np.sqrt(weights.obs_var.astype(np.float64) + weights.obs_epsilon)
        x = np.clip((x - weights.obs_mean) * scale, -weights.obs_clip, weights.obs_clip)
    for w, b, act in zip(weights.weights, weights.biases, weights.activations, strict=True):
        x = x @ w.astype(np.float64).T + b
        if act == "tanh":
            x = np.tanh(x)
        elif act == "relu":
            x = np.maximum(x, 0.0)
    return np.clip(x, -1.0, 1.0)


@pytest.mark.parametrize("name", list(ACTORS))
def test_the_forward_pass_matches_a_float64_reference(name: str) -> None:
    weights = ACTORS[name]
    seen = weights.observation_config()
    obs = np.concatenate([env_observations(**seen), sampled_observations(100, seed=7, **seen)])
    if weights.layout is not None and weights.features == "egocentric":
        obs = unambiguous(obs, weights.layout)
    got = weights.forward(obs)
    want = reference_forward(weights, obs)
    inside = np.abs(want) < 0.999
    assert inside.mean() > 0.2, "mostly saturated outputs would hide a wrong formula"
    np.testing.assert_allclose(got, want, rtol=0, atol=2e-5)


def test_a_wrong_formula_would_be_seen() -> None:
    """The references' tolerance is far below what a mistake in the formula changes: a bias
    left out, variances off by 1 %, another activation."""
    weights = network(seed=8)
    obs = sampled_observations(100, seed=9)
    want = reference_forward(weights, obs)
    wrong_bias = list(weights.biases)
    wrong_bias[1] = np.zeros_like(wrong_bias[1])
    assert weights.obs_var is not None
    for other in (
        replace(weights, biases=tuple(wrong_bias)),
        replace(weights, obs_var=weights.obs_var * 1.01),
        replace(weights, activations=("relu", "relu", "identity")),
    ):
        assert np.abs(other.forward(obs) - want).max() > 1e-3


# ------------------------------------------------------------------------ compare.py
BASELINES = Path(__file__).resolve().parents[1] / "baselines"


def _rows(folder: Path) -> list[tuple[tuple[str, str], ...]]:
    with (folder / "trials.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    for row in rows:
        del row["seconds"]
    return sorted(tuple(sorted(row.items())) for row in rows)


def test_compare_gives_the_same_learned_rows_for_any_workers_and_chunks(tmp_path: Path) -> None:
    """21 trials of each shipped policy: one worker plays them in chunks of 3, two workers in
    chunks of 2 and 1, and then in one chunk of all 21 (the vector env steps 21
    sub-environments side by side): the same rows."""
    sys.path.insert(0, str(BASELINES))
    compare = importlib.import_module("compare")
    policies = [p for p in ("learned", "learned-hybrid") if learned.shipped_path(p).is_file()]
    if not policies:
        pytest.skip("no shipped learned policy")
    args = ["--policies", *policies, "--agents", "6", "--sigma", "0", "--trials", "21"]
    args += ["--steps", "25"]
    study = compare.study_from_args(compare.parse_args([*args, "--out", str(tmp_path / "x")]))
    sizes = {w: {len(t["trials"]) for t in compare.pending_tasks(study, set(), w)} for w in (1, 2)}
    assert sizes[1] != sizes[2] and 21 not in sizes[1] | sizes[2], sizes
    for workers in (1, 2):
        out = tmp_path / f"w{workers}"
        assert compare.main([*args, "--workers", str(workers), "--out", str(out)]) == 0
    one, two = _rows(tmp_path / "w1"), _rows(tmp_path / "w2")
    assert one == two and len(one) == 21 * len(policies)
    # all trials of a policy in one chunk
    merged = []
    for policy in policies:
        tasks = [t for t in compare.pending_tasks(study, set(), 1) if t["policy"] == policy]
        task = {**tasks[0], "trials": [pair for t in tasks for pair in t["trials"]]}
        assert len(task["trials"]) == 21
        for item in compare.run_chunk(task):
            row = {k: v for k, v in item["row"].items() if k != "seconds"}
            merged.append(tuple(sorted((k, _cell(v)) for k, v in row.items())))
    assert sorted(merged) == one


def _cell(value: Any) -> str:
    """A value as the study's CSV writes it."""
    if isinstance(value, float):
        return repr(value)
    return str(value)


# ------------------------------------------------------------------------ the binding
def test_the_cores_actor_refuses_malformed_observations() -> None:
    """``_core.LearnedActor.forward`` and ``FeatureLayout.features`` take C-contiguous
    float32 ``(B, obs_dim)`` arrays of finite values; anything else is a ValueError that
    says so (a Fortran-ordered array would otherwise be read column by column)."""
    actor = network("egocentric", seed=10)._actor
    layout = LAYOUT._native
    obs = sampled_observations(4, seed=11)
    cases = [
        (obs.astype(np.float64), "must be a float32 numpy array; got ndarray of dtype float64"),
        (obs.tolist(), "must be a float32 numpy array; got list"),
        (obs[:, :100], "observations must have shape (B, 269), got [4, 100]"),
        (obs[0], "observations must have shape (B, 269), got [269]"),
        (np.asfortranarray(obs), "must be a C-contiguous float32 array"),
        (np.repeat(obs, 2, axis=0)[::2], "must be a C-contiguous float32 array"),
    ]
    for bad, words in cases:
        for call in (actor.forward, layout.features):
            with pytest.raises(ValueError, match=re.escape(words)):
                call(bad)
    nan = obs.copy()
    nan[2, 40] = np.nan
    for call in (actor.forward, layout.features):
        with pytest.raises(ValueError, match="observation 2 entry 40 is NaN"):
            call(nan)
    with pytest.raises(ValueError, match="observation 2 entry 40 is NaN; observations must be"):
        learned.egocentric_features(nan, LAYOUT)
    # an empty batch is a batch
    assert actor.forward(obs[:0]).shape == (0, 3)
    assert layout.features(obs[:0]).shape == (0, LAYOUT.extra_dim)


def test_weights_and_policies_pickle_without_their_core_objects() -> None:
    """The core objects cached beside a LearnedWeights or ObsLayout are rebuilt after
    unpickling (worker processes receive policies this way)."""
    weights = network("egocentric", seed=12)
    obs = sampled_observations(9, seed=13)
    again = pickle.loads(pickle.dumps(weights))
    assert again.forward(obs).tobytes() == weights.forward(obs).tobytes()
    env = coopsearch_env.parallel_env()
    policy = LearnedPolicy(env, weights=weights, shield=False)
    assert pickle.loads(pickle.dumps(policy)).act(obs).tobytes() == policy.act(obs).tobytes()
    discrete = LearnedPolicy(coopsearch_env.parallel_env(action_mode="discrete"), weights=weights)
    used = discrete.act(obs)  # builds its control codec, which pickling leaves out
    assert used.dtype == np.int64
    assert pickle.loads(pickle.dumps(discrete)).act(obs).tobytes() == used.tobytes()
    assert pickle.loads(pickle.dumps(LAYOUT)) == LAYOUT
