"""Whole episodes of a policy without a Python step loop per episode, for studies.

:func:`run_episodes` plays one episode per seed and returns each one's metrics and time series,
exactly those of stepping :func:`coopsearch_env.parallel_env` reset with that seed and driven
by ``make_policy(policy, env, seed)`` (``policy.reset(seed)`` first), but faster:

- the built-in policies (:data:`ROLLOUT_POLICIES`: ``idc``, ``idc-paper``, ``random``,
  ``lawnmower``, ``greedy``) step whole episodes inside the Rust core, with the interpreter lock
  released (``_core.rollout``);
- learned policies (``learned``, ``learned-hybrid``, an ``.npz`` actor) step all the seeds'
  episodes side by side in the vector env, one numpy inference over every agent of every
  episode per step.

Any other policy returns ``None`` from :func:`batched`: step the ParallelEnv instead.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from coopsearch_env import _core
from coopsearch_env.config import CoopSearchConfig
from coopsearch_env.policies import LEARNED_POLICIES, POLICIES, is_learned, policy_config
from coopsearch_env.seeding import SeedTypeError, require_seed

__all__ = ["MAX_THREADS", "ROLLOUT_POLICIES", "Episode", "batched", "run_episodes"]

#: The most threads a rollout takes (a vector env's bound too).
MAX_THREADS = 1024

#: Policies whose whole episodes run inside the Rust core (those of
#: :data:`coopsearch_env.policies.POLICIES` that have a core driver).
ROLLOUT_POLICIES: tuple[str, ...] = tuple(n for n, s in POLICIES.items() if s.rollout is not None)


@dataclass
class Episode:
    """One finished episode: ``core.metrics()`` and ``core.time_series()`` of its env."""

    seed: int
    metrics: dict[str, float]
    series: dict[str, NDArray[Any]]


def batched(policy: str) -> bool:
    """Whether :func:`run_episodes` can play ``policy`` without a Python step loop."""
    return policy in ROLLOUT_POLICIES or is_learned(policy)


def run_episodes(
    config: CoopSearchConfig | dict[str, Any],
    policy: str,
    seeds: Sequence[int],
    num_threads: int = 1,
    *,
    shield: bool = True,
) -> list[Episode]:
    """One episode of ``policy`` per seed, in the order of ``seeds``.

    Args:
        config: the env's config (a :class:`CoopSearchConfig` or its keywords); a policy name
            that fixes config fields (``"idc-paper"``: ``planner_variant="paper"``) must find
            them set, as :func:`coopsearch_env.policies.make_policy` does.
        policy: a name :func:`batched` accepts.
        seeds: the env (and policy) seed of each episode (ints in ``[0, 2**64 - 1]``, see
            :mod:`coopsearch_env.seeding`).
        num_threads: threads the episodes are spread over, 1 to :data:`MAX_THREADS` (never
            more are started than there are episodes); results do not depend on it.
        shield: a learned policy's controls pass the core's safety filter
            (:class:`coopsearch_env.learned.LearnedPolicy`'s ``shield``); ``False``: the
            network alone. Other policies ignore it.

    Raises:
        ValueError: for a policy :func:`batched` does not accept, a config the policy does not
            run on, bad seeds or a bad ``num_threads``.
    """
    if isinstance(config, dict):
        config = CoopSearchConfig.from_kwargs(**config)
    for field, value in policy_config(policy).items():
        if getattr(config, field) != value:
            raise ValueError(
                f"policy {policy!r} runs with {field}={value!r}, but the config has "
                f"{field}={getattr(config, field)!r}"
            )
    if isinstance(seeds, (str, bytes)) or not isinstance(seeds, Sequence | np.ndarray):
        raise SeedTypeError(f"seeds must be a list of seeds, not {type(seeds).__name__}")
    values = [require_seed(s, f"seeds[{i}]") for i, s in enumerate(seeds)]
    ok = isinstance(num_threads, (int, np.integer)) and not isinstance(num_threads, bool)
    if not ok or not 1 <= int(num_threads) <= MAX_THREADS:
        raise ValueError(f"num_threads={num_threads!r} must be an int in [1, {MAX_THREADS}]")
    if not values:
        return []
    driver = POLICIES[policy].rollout if policy in POLICIES else None
    if driver is not None:
        sims = _core.rollout(
            config.to_core_json(),
            driver,
            values,
            num_threads=int(num_threads),
        )
        return [_episode(seed, sim) for seed, sim in zip(values, sims, strict=True)]
    if not batched(policy):
        raise ValueError(
            f"policy {policy!r} cannot run without a step loop; allowed: "
            f"{', '.join(ROLLOUT_POLICIES + LEARNED_POLICIES)} or an .npz actor"
        )
    return _learned_episodes(config, policy, values, num_threads, shield)


def _learned_episodes(
    config: CoopSearchConfig, weights: str, seeds: list[int], num_threads: int, shield: bool
) -> list[Episode]:
    from threadpoolctl import threadpool_limits

    from coopsearch_env.learned import LearnedPolicy, resolve_weights
    from coopsearch_env.vector import CoopSearchVectorEnv

    actor = resolve_weights(weights)
    env = CoopSearchVectorEnv(len(seeds), num_threads=num_threads, config=config, copy=False)
    # One BLAS thread: a batch of a few hundred rows gains nothing from more, and threaded
    # BLAS beside cores that other work keeps busy measured 75 times slower (63 ms against
    # 0.8 ms for 80 rows).
    with threadpool_limits(limits=1, user_api="blas"):
        try:
            policy = LearnedPolicy(env, weights=actor, shield=shield)
            observations, _ = env.reset(seed=seeds)
            done: dict[int, Episode] = {}
            while len(done) < len(seeds):
                observations, _, terminated, truncated, _ = env.step(policy.act(observations))
                finished = np.flatnonzero(np.any(terminated | truncated, axis=1))
                for index in finished.tolist():
                    if index not in done:
                        # the step that ends an episode leaves the finished state in place
                        sim = _core.Simulator.from_bytes(env.core.env_bytes(index))
                        done[index] = _episode(seeds[index], sim)
            return [done[i] for i in range(len(seeds))]
        finally:
            env.close()


def _episode(seed: int, sim: Any) -> Episode:
    metrics = {k: float(v) for k, v in sim.metrics().items()}
    return Episode(seed=seed, metrics=metrics, series=dict(sim.time_series()))
