"""RLlib PPO with one policy shared by every agent, over the coopsearch ParallelEnv.

Usage::

    python baselines/train_rllib.py [--address ADDRESS] [--env-runners 2] [--envs-per-runner 1]
        [--action-mode control|hybrid|discrete] [--agents 6] [--sigma 0] [--config key=value ...]
        [--total-steps 2000000] [--seed 0] [--out results/rllib] [PPO options]

For users who outgrow one machine: the same environment through RLlib (new API stack), with
``ray.rllib``'s ``ParallelPettingZooEnv`` wrapper and a single RLModule ``"shared"`` that every
agent maps to (parameter sharing). Sampling runs on ``--env-runners`` Ray actors, each with
``--envs-per-runner`` environments; ``--address`` joins a Ray cluster (``auto``, or
``ray://head:10001`` through Ray Client), without it a local Ray starts. Every node needs
``coopsearch-env`` installed.

Each iteration prints the agent-steps so far, the mean episode return per agent, and the
paper's metrics (``M'[eta]``, collisions, coverage) of the episodes that ended, read from the
last step's ``infos[agent]["episode"]``; they also go to ``<out>/progress.csv``. At the end
(or on Ctrl-C) the algorithm is saved to ``<out>/checkpoint`` (``Algorithm.from_checkpoint``
restores it). ``baselines/train.py`` is the single-machine trainer (faster, with held-out
evaluation and the numpy export); this script shows the cluster route.

Needs ``ray[rllib]`` (which pins its own gymnasium and brings pandas, pyarrow, dm_tree, lz4,
ormsgpack, tensorboardX) and torch: ``pip install "ray[rllib]" torch``, imported before Ray
starts (a missing one is one error line, exit status 2).
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from coopsearch_env.config import CoopSearchConfig

# the option types and parser of the scripts beside this one (the same rules for the same options),
# and train.py's list of the episode metrics it logs (here per iteration, from the last infos)
sys.path.insert(0, str(Path(__file__).resolve().parent))
from run_log import METRICS
from script_options import ErrorParser, config_overrides, require
from script_options import non_negative_number as _number
from script_options import positive_int as _positive

#: What the script imports (module, what for, what installs it).
NEEDS = (
    ("ray.rllib.algorithms.ppo", "RLlib's PPO", "ray[rllib]"),
    ("torch", "the model", "torch"),
)
ENV_NAME = "coopsearch_parallel"
POLICY = "shared"


class RLlibTrainError(Exception):
    """A bad option: exit status 2 with one line."""


def _non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 0")
    return value


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = ErrorParser(
        prog="train_rllib.py",
        description=__doc__.splitlines()[0] if __doc__ else None,
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        error=RLlibTrainError,
    )
    add = parser.add_argument
    add("--address", default=None, help="Ray cluster (auto, ray://host:10001); none: local")
    add("--env-runners", type=_non_negative_int, default=2, help="0: sample in the driver")
    add("--envs-per-runner", type=_positive, default=1)
    add("--action-mode", choices=["control", "hybrid", "discrete"], default="control")
    add("--agents", type=_positive, default=6)
    add("--sigma", type=_number, default=0.0)
    add("--config", action="append", default=[], metavar="KEY=VALUE", help="(repeatable)")
    add("--total-steps", type=_positive, default=2_000_000, help="agent-steps")
    add("--seed", type=_non_negative_int, default=0)
    add("--out", type=Path, default=Path("results/rllib"))
    add("--lr", type=_number, default=3e-4)
    add("--gamma", type=_number, default=0.99)
    add("--lambda", dest="lambda_", type=_number, default=0.95)
    add("--train-batch", type=_positive, default=4000, help="env steps per learner update")
    add("--minibatch", type=_positive, default=1000)
    add("--epochs", type=_positive, default=4)
    add("--entropy", type=_number, default=0.001)
    add("--net", type=_positive, nargs="+", default=[128, 128])
    args = parser.parse_args(argv)
    if args.gamma > 1 or args.lambda_ > 1:
        raise RLlibTrainError("--gamma and --lambda must be in [0, 1]")
    return args


def config_from_args(args: argparse.Namespace) -> CoopSearchConfig:
    overrides = config_overrides(args.config, "--config", {}, RLlibTrainError)
    for key in ("n_agents", "sigma", "action_mode", "render_mode"):
        if key in overrides:
            raise RLlibTrainError(f"--config {key}: use its own option")
    try:
        return CoopSearchConfig.from_kwargs(
            n_agents=args.agents, sigma=args.sigma, action_mode=args.action_mode, **overrides
        )
    except (ValueError, TypeError) as exc:
        raise RLlibTrainError(f"--config: {exc}") from None


def make_env(env_config: dict[str, Any]) -> Any:
    """The env creator RLlib calls on every EnvRunner (so on every node)."""
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    import coopsearch_env

    return ParallelPettingZooEnv(coopsearch_env.parallel_env(**env_config))


def _metrics_callback() -> type:
    from ray.rllib.callbacks.callbacks import RLlibCallback

    class EpisodeMetrics(RLlibCallback):  # type: ignore[misc]
        """Logs the env's episode summary (last step's infos) per finished episode."""

        def on_episode_end(self, *, episode: Any, metrics_logger: Any = None, **_: Any) -> None:
            if metrics_logger is None:
                return
            infos = episode.get_infos(-1)
            summary = next(
                (i["episode"] for i in infos.values() if isinstance(i, dict) and "episode" in i),
                None,
            )
            if summary is None:
                return
            for name in METRICS:
                metrics_logger.log_value(("coopsearch", name), float(summary[name]), reduce="mean")

    return EpisodeMetrics


def build_algorithm(args: argparse.Namespace, config: CoopSearchConfig) -> Any:
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.tune.registry import register_env

    register_env(ENV_NAME, make_env)
    model = DefaultModelConfig(fcnet_hiddens=list(args.net), fcnet_activation="tanh")
    algo_config = (
        PPOConfig()
        .environment(ENV_NAME, env_config=config.to_dict())
        .env_runners(num_env_runners=args.env_runners, num_envs_per_env_runner=args.envs_per_runner)
        .multi_agent(
            policies={POLICY},
            policy_mapping_fn=lambda agent_id, episode, **kwargs: POLICY,
        )
        .rl_module(
            rl_module_spec=MultiRLModuleSpec(
                rl_module_specs={POLICY: RLModuleSpec(model_config=model)}
            )
        )
        .training(
            lr=args.lr,
            gamma=args.gamma,
            lambda_=args.lambda_,
            train_batch_size_per_learner=args.train_batch,
            minibatch_size=args.minibatch,
            num_epochs=args.epochs,
            entropy_coeff=args.entropy,
        )
        .callbacks(_metrics_callback())
        .debugging(seed=args.seed)
    )
    return algo_config.build_algo()


def _find(result: dict[str, Any], *path: str) -> Any:
    node: Any = result
    for key in path:
        if not isinstance(node, dict) or key not in node:
            return None
        node = node[key]
    return node


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = parse_args(argv)
        config = config_from_args(args)
        require(NEEDS, RLlibTrainError)  # after bad options, before Ray starts
    except RLlibTrainError as exc:
        print(f"train_rllib.py: error: {exc}", file=sys.stderr)
        return 2
    import ray
    from ray.rllib.utils.metrics import ENV_RUNNER_RESULTS, NUM_ENV_STEPS_SAMPLED_LIFETIME

    if args.address:
        ray.init(address=args.address)
    else:
        ray.init(num_cpus=max(args.env_runners, 1) + 1, include_dashboard=False)
    args.out.mkdir(parents=True, exist_ok=True)
    algo = build_algorithm(args, config)
    n = config.n_agents
    fields = ["iteration", "agent_steps", "seconds", "agent_steps_per_s", "return_mean", *METRICS]
    start = time.perf_counter()
    steps = 0
    try:
        with open(args.out / "progress.csv", "w", newline="") as handle:
            writer = csv.DictWriter(handle, fields)
            writer.writeheader()
            iteration = 0
            while steps < args.total_steps:
                result = algo.train()
                iteration += 1
                env_steps = _find(result, ENV_RUNNER_RESULTS, NUM_ENV_STEPS_SAMPLED_LIFETIME)
                steps = int(env_steps or 0) * n  # every agent acts in every env step
                elapsed = time.perf_counter() - start
                episode_return = _find(result, ENV_RUNNER_RESULTS, "episode_return_mean")
                row: dict[str, Any] = {
                    "iteration": iteration,
                    "agent_steps": steps,
                    "seconds": round(elapsed, 2),
                    "agent_steps_per_s": round(steps / max(elapsed, 1e-9), 1),
                    # RLlib's episode return sums over agents; per agent as in train.py
                    "return_mean": None if episode_return is None else episode_return / n,
                }
                for name in METRICS:
                    row[name] = _find(result, ENV_RUNNER_RESULTS, "coopsearch", name)
                writer.writerow(row)
                handle.flush()
                shown = " ".join(
                    f"{k}={v:.4g}"
                    for k, v in row.items()
                    if isinstance(v, float) and k != "seconds"
                )
                print(f"iteration {iteration}: {steps:,} agent-steps {shown}", flush=True)
    except KeyboardInterrupt:
        print("\ninterrupted; saving the algorithm", file=sys.stderr)
    finally:
        saved = algo.save(str((args.out / "checkpoint").resolve()))
        path = getattr(getattr(saved, "checkpoint", None), "path", saved)
        print(f"saved to {path}", flush=True)
        algo.stop()
        ray.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
