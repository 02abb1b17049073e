"""Roll the paper's random search through the ParallelEnv; print and plot the metrics.

Usage::

    python baselines/random_rollout.py [--episodes 5] [--agents 6] [--sigma 0] [--out results]

Prints one line per episode and a summary (mean and 95% confidence interval over episodes) of
the paper's metrics, and writes ``random_rollout.png`` (mean uncertainty and total target
strength over time) and ``random_rollout.json`` into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

import coopsearch_env
from coopsearch_env.policies import RandomSearchPolicy

#: Episode metrics shown in the table, with their column headers.
COLUMNS = {
    "mean_uncertainty": "M'[eta]",
    "uncertainty_variance": "Var",
    "coverage": "coverage",
    "targets_detected": "targets",
    "agent_collisions": "agent coll.",
    "obstacle_collisions": "wall coll.",
}


def run_episode(env: coopsearch_env.CoopSearchParallelEnv, seed: int) -> dict:
    """One episode of random search; returns its summary metrics and time series."""
    policy = RandomSearchPolicy(env, seed=seed)
    observations, _ = env.reset(seed=seed)
    policy.reset(seed=seed)
    while env.agents:
        observations, _, _, _, _ = env.step(policy(observations))
    core = env.unwrapped.core
    series = core.time_series()
    return {
        "seed": seed,
        "metrics": core.metrics(),
        "time": series["time"].tolist(),
        "mean_uncertainty": series["mean_uncertainty"].tolist(),
        "total_target_strength": series["total_target_strength"].tolist(),
    }


def confidence_interval(values: list[float]) -> tuple[float, float]:
    """Mean and half-width of the normal 95% confidence interval."""
    array = np.asarray(values, dtype=float)
    half = 1.96 * array.std(ddof=1) / np.sqrt(len(array)) if len(array) > 1 else 0.0
    return float(array.mean()), float(half)


def plot(episodes: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    time = np.asarray(episodes[0]["time"])
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for key, ax, label in [
        ("mean_uncertainty", axes[0], "mean cell uncertainty"),
        ("total_target_strength", axes[1], "total target strength T(t)"),
    ]:
        values = np.asarray([e[key] for e in episodes])
        ax.plot(time, values.mean(axis=0), label="random")
        ax.fill_between(time, values.min(axis=0), values.max(axis=0), alpha=0.2)
        ax.set_xlabel("time (s)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle(f"Random search, {len(episodes)} episodes")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--agents", type=int, default=6)
    parser.add_argument("--sigma", type=float, default=0.0)
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--preset", default="default")
    parser.add_argument("--out", type=Path, default=Path("results"))
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error("--episodes must be at least 1")
    try:
        env = coopsearch_env.parallel_env(
            n_agents=args.agents, sigma=args.sigma, max_steps=args.steps, preset=args.preset
        )
        args.out.mkdir(parents=True, exist_ok=True)
    except (ValueError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2

    episodes = []
    print(f"{'seed':>6} " + " ".join(f"{h:>11}" for h in COLUMNS.values()))
    for k in range(args.episodes):
        episode = run_episode(env, args.seed + k)
        episodes.append(episode)
        m = episode["metrics"]
        print(f"{episode['seed']:>6} " + " ".join(f"{m[key]:>11.4g}" for key in COLUMNS))
    print("mean +- 95% CI over episodes:")
    summary = {}
    for key, header in COLUMNS.items():
        mean, half = confidence_interval([e["metrics"][key] for e in episodes])
        summary[key] = {"mean": mean, "ci95": half}
        print(f"  {header:<12} {mean:.4f} +- {half:.4f}")
    plot(episodes, args.out / "random_rollout.png")
    (args.out / "random_rollout.json").write_text(
        json.dumps({"config": vars(args) | {"out": str(args.out)}, "summary": summary}, indent=2)
    )
    print(f"wrote {args.out / 'random_rollout.png'} and {args.out / 'random_rollout.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
