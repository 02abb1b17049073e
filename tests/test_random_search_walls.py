"""Random search never pins an agent on a wall (issue 10).

A kinematic car cannot reverse: the collision-aware random search once let an agent hold a
control into a pose facing a wall it could not turn away from, and the agent then hit that wall
at every step for the rest of the episode: before the fix, 6 of the 100 open-field episodes
below (seed 1000014: ``agent_4``, 375 hits) and 3 of the 30 with obstacles (up to 198 hits).
Now every accepted hold ends where the car can still circle clear of everything, so no agent
takes more than a few hits.
"""

from __future__ import annotations

from typing import Any

import pytest

import coopsearch_env
from coopsearch_env.policies import RandomSearchPolicy

#: Hits an agent may take in one episode (a start pose it cannot leave cleanly, say).
MOST_HITS = 2


def wall_hits(env: Any, seed: int) -> dict[str, int]:
    """Each agent's wall and obstacle hits in one episode of random search."""
    policy = RandomSearchPolicy(env, seed=seed)
    observations, _ = env.reset(seed=seed)
    policy.reset(seed)
    hits = dict.fromkeys(env.possible_agents, 0)
    while env.agents:
        observations, _, _, _, infos = env.step(policy(observations))
        for agent, info in infos.items():
            hits[agent] += int(info["obstacle_collisions"])
    return hits


@pytest.mark.parametrize(("preset", "episodes"), [("default", 100), ("obstacles", 30)])
def test_no_agent_is_pinned_on_a_wall(preset: str, episodes: int) -> None:
    # the seeds of the study that found it (1000014 among them), 400 steps, n = 10
    env = coopsearch_env.parallel_env(n_agents=10, preset=preset, max_steps=400)
    pinned = {}
    for seed in range(1_000_000, 1_000_000 + episodes):
        worst = max(wall_hits(env, seed).items(), key=lambda item: item[1])
        if worst[1] > MOST_HITS:
            pinned[seed] = worst
    env.close()
    assert not pinned, f"agents hit walls more than {MOST_HITS} times: {pinned}"
