"""What several test modules share: running a baselines script, a random actor of the exported
format, a policy's episode in the ParallelEnv. conftest puts this folder on ``sys.path`` (with
``--import-mode=importlib`` pytest puts none there), so a test module imports it as
``helpers``."""

from __future__ import annotations

import itertools
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

import coopsearch_env
from coopsearch_env.learned import LearnedWeights
from coopsearch_env.policies import make_policy

TESTS = Path(__file__).resolve().parent
BASELINES = TESTS.parent / "baselines"


def run_script(
    script: Path, *args: str | Path, timeout: float = 300, cwd: Path | None = None
) -> subprocess.CompletedProcess[str]:
    """``script`` in a fresh interpreter (as a user runs it), its output captured as text."""
    return subprocess.run(
        [sys.executable, str(script), *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd,
        check=False,
    )


def random_actor(
    sizes: Sequence[int],
    activations: Sequence[str],
    action_mode: str,
    *,
    seed: int = 0,
    bias_scale: float = 0.3,
    var_range: tuple[float, float] | None = None,
    obs_clip: float | None = None,
    **fields: Any,
) -> LearnedWeights:
    """A random actor of the exported format: layer ``k`` maps ``sizes[k]`` inputs to
    ``sizes[k + 1]`` outputs, its weights drawn from N(0, 1 / inputs) and its biases from
    N(0, bias_scale**2). With ``var_range`` the normalisation is drawn after them, the means
    from U(0, 0.5) and the variances from U(*var_range); ``obs_clip`` None keeps the format's
    default. ``fields`` go to :class:`LearnedWeights` as they are."""
    rng = np.random.default_rng(seed)
    weights = tuple(
        (rng.normal(size=(o, i)) / np.sqrt(i)).astype(np.float32)
        for i, o in itertools.pairwise(sizes)
    )
    biases = tuple((bias_scale * rng.normal(size=o)).astype(np.float32) for o in sizes[1:])
    if var_range is not None:
        width = sizes[0]
        fields["obs_mean"] = rng.uniform(0, 0.5, width).astype(np.float32)
        fields["obs_var"] = rng.uniform(*var_range, width).astype(np.float32)
    if obs_clip is not None:
        fields["obs_clip"] = obs_clip
    return LearnedWeights(
        weights=weights,
        biases=biases,
        activations=tuple(activations),
        action_mode=action_mode,
        **fields,
    )


def played_env(config: Any, policy: str, seed: int) -> coopsearch_env.CoopSearchParallelEnv:
    """The ParallelEnv of ``config`` after a whole episode of the named ``policy``, the env and
    the policy both reset with ``seed`` (as the rollouts seed them)."""
    env = coopsearch_env.parallel_env(config=config)
    agent = make_policy(policy, env, seed)
    observations, _ = env.reset(seed=seed)
    agent.reset(seed)
    while env.agents:
        observations, *_ = env.step(agent(observations))
    return env
