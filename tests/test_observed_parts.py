"""Actors trained on the optional observation parts (``obs_rays``, ``obs_prior``).

A learned policy says which parts it needs (``policy_config``), the studies give its env those
parts, and the parts change what the agents see, never the world: every other policy meets the
same episodes with them on or off.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from coopsearch_env import presets
from coopsearch_env.config import CoopSearchConfig
from coopsearch_env.learned import LearnedWeights, ObsLayout, egocentric_features, save_weights
from coopsearch_env.policies import policy_config
from coopsearch_env.rollout import run_episodes
from coopsearch_env.vector import CoopSearchVectorEnv

OBSERVED = {"obs_rays": 8, "obs_prior": True}
BASE = {**presets()["cluttered"], "n_agents": 4, "max_steps": 60}


def actor_file(tmp_path: Path) -> Path:
    """A random egocentric control actor for observations with 8 rays and the prior."""
    layout = ObsLayout.from_config(CoopSearchConfig.from_kwargs(**BASE, **OBSERVED))
    rng = np.random.default_rng(7)
    sizes = [layout.obs_dim + layout.extra_dim, 32, 2]
    weights = LearnedWeights(
        weights=tuple(
            (rng.normal(size=(o, i)) / np.sqrt(i)).astype(np.float32)
            for i, o in itertools.pairwise(sizes)
        ),
        biases=tuple(np.zeros(o, dtype=np.float32) for o in sizes[1:]),
        activations=("tanh", "identity"),
        action_mode="control",
        features="egocentric",
        layout=layout,
    )
    path = tmp_path / "rays.npz"
    save_weights(path, weights)
    return path


def test_the_layout_reads_the_optional_parts_off_the_config() -> None:
    config = CoopSearchConfig.from_kwargs(**BASE, **OBSERVED)
    layout = ObsLayout.from_config(config)
    assert (layout.rays, layout.prior) == (8, True)
    assert layout.observation_config() == OBSERVED
    env = CoopSearchVectorEnv(2, config=config, copy=False)
    obs, _ = env.reset(seed=3)
    env.close()
    assert obs.shape[-1] == layout.obs_dim
    # 24 prior-weighted bins on top of the plain layout's features
    plain = ObsLayout.from_config(CoopSearchConfig.from_kwargs(**BASE))
    assert layout.extra_dim == plain.extra_dim + 24
    assert egocentric_features(obs.reshape(-1, obs.shape[-1]), layout).shape == (
        8,
        layout.extra_dim,
    )


def test_a_learned_policy_asks_for_the_parts_it_was_trained_on(tmp_path: Path) -> None:
    path = str(actor_file(tmp_path))
    assert policy_config(path) == OBSERVED
    assert policy_config("lawnmower") == {}
    # without them its env is refused by name, with them it runs
    plain = CoopSearchConfig.from_kwargs(**BASE)
    with pytest.raises(ValueError, match="obs_rays=8"):
        run_episodes(plain, path, [1])
    episodes = run_episodes(plain.replace(**policy_config(path)), path, [1, 2])
    assert [e.seed for e in episodes] == [1, 2]


@pytest.mark.parametrize("policy", ["lawnmower", "random", "idc"])
def test_the_parts_change_no_episode_of_another_policy(policy: str) -> None:
    plain = CoopSearchConfig.from_kwargs(**BASE)
    seen = plain.replace(**OBSERVED)
    for a, b in zip(
        run_episodes(plain, policy, [5, 6]), run_episodes(seen, policy, [5, 6]), strict=True
    ):
        np.testing.assert_equal(a.metrics, b.metrics)  # NaN where nothing was timed
        assert a.series.keys() == b.series.keys()
        for key in a.series:
            np.testing.assert_array_equal(a.series[key], b.series[key])
