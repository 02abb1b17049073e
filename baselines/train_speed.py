"""End-to-end PPO training throughput: the vector env against SuperSuit over the ParallelEnv.

Usage::

    python baselines/train_speed.py [--seconds 60] [--supersuit-cpus 0 2] [train.py options]

Runs the same Stable-Baselines3 PPO (``baselines/train.py``'s model and options: network,
``--n-steps``, ``--batch-size``, ``--n-epochs``, reward normalisation, ...) for about
``--seconds`` each over

- ``vector``: the vector env's SB3 adapter (``coopsearch_env.vector.sb3_vec_env``), every
  sub-environment stepped in one call into Rust;
- ``supersuit``: ``supersuit.pettingzoo_env_to_vec_env_v1(parallel_env(...))`` and
  ``concat_vec_envs_v1(..., num_cpus=c)`` (``c = 0``: in this process; ``c >= 1``: that
  many worker processes), with SB3's ``VecMonitor`` for the episode returns the adapter gives,

with the same number of agent slots (``--num-envs`` sub-environments of ``--agents`` agents),
and prints agent-steps per second over whole PPO iterations (rollout and update; the model
building and the first reset are not counted), the same for the rollouts alone (stepping
and the policy's forward passes, without the updates, which cost the same for both), and
the vector env's ratio to each.

First (``--no-lean``: not at all) it measures ``train.py --learner lean``, the lean PPO of
``baselines/ppo.py`` over the vector env's arrays, the same way (whole iterations after the
learner is built), and then prints, for every trainer, agent-steps per second end to end,
the lean trainer's ratio to it and where the time went: the env (stepping, the egocentric
features and the normalisation; for SB3 its whole ``VecEnv`` stack), inference (the
networks' rollout passes; for SB3 the rest of its rollout loop) and the update. Each learner
takes its own defaults for ``--n-epochs``, ``--batch-size`` and ``--learning-rate``
(``train.LEARNER_DEFAULTS``: SB3's reference settings, the lean learner's throughput ones)
unless they are given.

Needs the ``[train]`` extra (``pip install "coopsearch-env[train]"``: torch,
stable-baselines3, supersuit), imported before anything runs (supersuit only with
``--supersuit-cpus``; ``--supersuit-cpus`` with no value measures the vector env alone).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from statistics import median
from typing import Any

BASELINES = Path(__file__).resolve().parent
if str(BASELINES) not in sys.path:
    sys.path.insert(0, str(BASELINES))

import learners  # noqa: E402
import repeated  # noqa: E402
import train  # noqa: E402
from script_options import positive_int, require  # noqa: E402

from coopsearch_env.learned import ObsLayout  # noqa: E402


def supersuit_venv(args: argparse.Namespace, config: Any, cpus: int) -> Any:
    """SuperSuit's parameter-sharing SB3 VecEnv over ``args.num_envs`` ParallelEnvs."""
    import supersuit as ss
    from stable_baselines3.common.vec_env import VecEnvWrapper, VecMonitor, VecNormalize

    import coopsearch_env

    class Seedable(VecEnvWrapper):  # type: ignore[misc]
        # SuperSuit 3.11's SB3 wrapper forwards seed() to a ConcatVecEnv that has none
        def __init__(self, venv: Any) -> None:
            super().__init__(venv)
            self._seed: int | None = None

        def seed(self, seed: int | None = None) -> list[int | None]:
            self._seed = seed
            return [None] * self.num_envs

        def reset(self) -> Any:
            observations, self.venv.reset_infos = self.venv.venv.reset(seed=self._seed)
            self._seed = None
            return observations

        def step_wait(self) -> Any:
            return self.venv.step_wait()

    env = coopsearch_env.parallel_env(**config.to_dict())
    venv = ss.pettingzoo_env_to_vec_env_v1(env)
    venv = ss.concat_vec_envs_v1(venv, args.num_envs, num_cpus=cpus, base_class="stable_baselines3")
    venv = VecMonitor(Seedable(venv))
    if args.features == "egocentric":
        venv = learners.feature_wrapper(venv, ObsLayout.from_config(config))
    if args.normalize_reward or args.normalize_obs:
        venv = VecNormalize(
            venv, norm_obs=args.normalize_obs, norm_reward=args.normalize_reward, gamma=args.gamma
        )
    return venv


def measure(args: argparse.Namespace, venv: Any, seconds: float) -> dict[str, float]:
    """Agent-steps per second of PPO on ``venv`` over whole iterations after ``seconds``."""
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class Timed(VecEnvWrapper):  # type: ignore[misc]
        """The seconds spent in the env stack's steps (wrappers and normalisation included)."""

        seconds = 0.0

        def reset(self) -> Any:
            return self.venv.reset()

        def step_async(self, actions: Any) -> None:
            self.started = time.perf_counter()
            self.venv.step_async(actions)

        def step_wait(self) -> Any:
            out = self.venv.step_wait()
            Timed.seconds += time.perf_counter() - self.started
            return out

    venv = Timed(venv)
    model = learners.make_model(args, venv, None)
    marks: list[tuple[float, int]] = []
    phases = {"rollout": 0.0}
    env_at: list[float] = []  # the env's seconds at each rollout start

    class Clock(BaseCallback):  # type: ignore[misc]
        def _on_rollout_start(self) -> None:
            marks.append((time.perf_counter(), self.model.num_timesteps))
            env_at.append(Timed.seconds)
            self.started = marks[-1][0]

        def _on_step(self) -> bool:
            return len(marks) < 2 or marks[-1][0] - marks[0][0] < seconds

        def _on_rollout_end(self) -> None:
            if len(marks) >= 1:
                phases["rollout"] += time.perf_counter() - self.started

    model.learn(10**12, callback=Clock())
    venv.close()
    (t0, s0), (t1, s1) = marks[0], marks[-1]
    env_s = env_at[-1] - env_at[0]
    return {
        "agent_steps_per_s": (s1 - s0) / (t1 - t0),
        "collection_steps_per_s": (s1 - s0) / max(phases["rollout"], 1e-9),
        "iterations": len(marks) - 1,
        "seconds": t1 - t0,
        "rollout_share": phases["rollout"] / max(t1 - t0, 1e-9),
        "env_s": env_s,
        "inference_s": phases["rollout"] - env_s,
        "update_s": t1 - t0 - phases["rollout"],
    }


def measure_lean(args: argparse.Namespace, config: Any, seconds: float) -> dict[str, float]:
    """The same for ``train.py --learner lean`` (:class:`ppo.LeanPPO` over the vector env's
    arrays), whole iterations (rollout and update) until ``seconds`` have passed."""
    from ppo import LeanPPO

    from coopsearch_env.vector import CoopSearchVectorEnv

    env = CoopSearchVectorEnv(
        args.num_envs,
        num_threads=args.num_threads,
        autoreset_mode="same_step",
        copy=False,
        config=config,
    )
    learner = LeanPPO(env, learners.lean_settings(args), args.seed)
    learner.reset(train.train_seed(args.seed, 0))
    start, iterations = time.perf_counter(), 0
    while iterations == 0 or time.perf_counter() - start < seconds:
        learner.collect()
        learner.update()
        iterations += 1
    elapsed = time.perf_counter() - start
    env.close()
    parts = learner.timings
    rollout = parts["env_s"] + parts["inference_s"]
    return {
        "agent_steps_per_s": learner.num_timesteps / elapsed,
        "collection_steps_per_s": learner.num_timesteps / max(rollout, 1e-9),
        "iterations": iterations,
        "seconds": elapsed,
        "rollout_share": rollout / elapsed,
        **parts,
        "device": str(learner.device),
    }


def main(argv: list[str] | None = None) -> int:
    parser = train.build_parser()
    parser.prog = "train_speed.py"
    parser.add_argument("--seconds", type=float, default=60.0, help="per variant")
    parser.add_argument(
        "--lean",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="measure train.py --learner lean (baselines/ppo.py) first",
    )
    parser.add_argument(
        "--rounds",
        type=positive_int,
        default=1,
        help="measure every variant this many times, one after another in each round; the "
        "tables give each variant's median round",
    )
    parser.add_argument(
        "--supersuit-cpus",
        type=int,
        nargs="*",
        default=[0, 2],
        help="SuperSuit variants (num_cpus of each; none: the vector env alone)",
    )
    try:
        args = parser.parse_args(argv)
        config = train.config_from_args(args)
        # before the first measurement: SuperSuit is needed only after a minute of it
        needs = [m for m in train.NEEDS if m[0] != "matplotlib"]  # no figure here
        if args.supersuit_cpus:
            needs.append(("supersuit", "the SuperSuit variants", "[train]"))
        require(needs, train.TrainError)
        import torch
    except train.TrainError as exc:
        print(f"train_speed.py: error: {exc}", file=sys.stderr)
        return 2
    torch.set_num_threads(args.torch_threads)
    slots = args.num_envs * config.n_agents
    # each learner with its own defaults for the PPO options not given (train.LEARNER_DEFAULTS)
    lean_args = train.learner_defaults(args, "lean")
    args = train.learner_defaults(args, "sb3")
    print(
        f"PPO {args.net} {args.activation}, n_steps {args.n_steps}, SB3 batch {args.batch_size} "
        f"x {args.n_epochs} epochs (lr {args.learning_rate:g}), lean batch "
        f"{lean_args.batch_size} x {lean_args.n_epochs} epochs (lr {lean_args.learning_rate:g}), "
        f"{args.num_envs} sub-environments x {config.n_agents} agents = {slots} slots, "
        f"action_mode {config.action_mode}, features {args.features}, torch threads "
        f"{args.torch_threads}, ~{args.seconds:g} s each; load {repeated.load_average()}",
        flush=True,
    )
    rounds: dict[str, list[dict[str, Any]]] = {}

    def record(label: str, result: dict[str, Any]) -> None:
        rounds.setdefault(label, []).append(result)
        print(f"  {label}: {result['agent_steps_per_s']:,.0f} agent-steps/s", flush=True)

    for number in range(args.rounds):
        if args.rounds > 1:
            print(f"round {number + 1} of {args.rounds}", flush=True)
        if args.lean:
            record("lean PPO, vector env", measure_lean(lean_args, config, args.seconds))
        record(
            "vector (SB3 adapter)", measure(args, learners.make_venv(args, config), args.seconds)
        )
        for cpus in args.supersuit_cpus:
            venv = supersuit_venv(args, config, cpus)
            record(f"SuperSuit, num_cpus={cpus}", measure(args, venv, args.seconds))
    results = [(label, median_round(runs)) for label, runs in rounds.items()]
    if args.rounds > 1:
        print_rounds(rounds)
    sb3 = [(label, r) for label, r in results if not label.startswith("lean")]
    base, collect = (sb3[0][1][k] for k in ("agent_steps_per_s", "collection_steps_per_s"))
    print()
    print(
        "| env | end to end, agent-steps/s | vector env is | rollouts only, agent-steps/s | "
        "vector env is | share of time in rollouts | PPO iterations |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for label, r in sb3:
        speed, rollout = r["agent_steps_per_s"], r["collection_steps_per_s"]
        print(
            f"| {label} | {speed:,.0f} | {base / speed:.1f}x | {rollout:,.0f} | "
            f"{collect / rollout:.1f}x | {r['rollout_share']:.0%} | {r['iterations']:.0f} |"
        )
    print_breakdown(results)
    print(f"\nload at the end {repeated.load_average()}")
    return 0


def median_round(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The run of median end-to-end speed (the lower middle one of an even count)."""
    ordered = sorted(runs, key=lambda r: r["agent_steps_per_s"])
    return ordered[(len(ordered) - 1) // 2]


def print_rounds(rounds: dict[str, list[dict[str, Any]]]) -> None:
    """Every round's end-to-end speeds, and the lean PPO's ratio to each trainer within
    each round (measured one after the other), with their medians."""
    lean = rounds.get("lean PPO, vector env")
    print()
    print("| trainer | end to end, agent-steps/s, each round | median | lean PPO is, each round "
          "| median |")  # fmt: skip
    print("|---|---|---:|---|---:|")
    for label, runs in rounds.items():
        speeds = [r["agent_steps_per_s"] for r in runs]
        cells = [", ".join(f"{v:,.0f}" for v in speeds), f"{median(speeds):,.0f}"]
        if lean is not None:
            ratios = [a["agent_steps_per_s"] / b for a, b in zip(lean, speeds, strict=True)]
            cells += [", ".join(f"{v:.2f}x" for v in ratios), f"{median(ratios):.2f}x"]
        else:
            cells += ["", ""]
        name = label if label.startswith("lean") else f"SB3 PPO, {label}"
        print(f"| {name} | {' | '.join(cells)} |")


def print_breakdown(results: list[tuple[str, dict[str, Any]]]) -> None:
    """Each trainer's speed, the lean PPO's ratio to it, and where its time went: the env
    (stepping, features, normalisation; for SB3 its whole VecEnv stack), the networks'
    rollout passes (for SB3 the rest of its rollout loop) and the update."""
    lean = next((r["agent_steps_per_s"] for label, r in results if label.startswith("lean")), None)
    print()
    print(
        "| trainer | end to end, agent-steps/s | lean PPO is | env | inference | update | "
        "PPO iterations |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for label, r in results:
        name = label if label.startswith("lean") else f"SB3 PPO, {label}"
        speed = r["agent_steps_per_s"]
        ratio = "" if lean is None else f"{lean / speed:.1f}x"
        shares = [f"{r[k] / r['seconds']:.0%}" for k in ("env_s", "inference_s", "update_s")]
        print(f"| {name} | {speed:,.0f} | {ratio} | {' | '.join(shares)} | {r['iterations']:.0f} |")


if __name__ == "__main__":
    sys.exit(main())
