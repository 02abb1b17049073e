r"""Parameter-sharing PPO on the vector environment; exports the actor for numpy inference.

Usage::

    python baselines/train.py [--action-mode control|hybrid] [--agents 6] [--sigma 0]
        [--config key=value ...] [--total-steps 20000000] [--num-envs 32] [--seed 0]
        [--out results/train/control] [--eval-every 1000000] [--eval-episodes 32]
        [--export coopsearch_env/weights/learned.npz] [--resume] [PPO options]

One Stable-Baselines3 PPO ``MlpPolicy`` learns for every agent (parameter sharing): the SB3
adapter of the vector env (``coopsearch_env.vector.sb3_vec_env``) makes each agent of each of
``--num-envs`` sub-environments one slot, all stepped in one call into the Rust core.
``--total-steps`` counts agent-steps (one agent acting once), SB3's ``num_timesteps``.
Observations and rewards are the environment's own; ``--config reward_mode=team`` gives the
team reward, ``--normalize-reward`` (default) scales rewards by a running estimate of the
return's spread (SB3's ``VecNormalize``; the environment is unchanged), ``--normalize-obs``
standardises observations (the statistics are exported with the actor), ``--features
egocentric`` (the default; ``none``: the raw observation alone) appends features of the
observation in each agent's own frame (the own map by direction and distance, wall distances,
neighbours and targets rotated into the heading; ``coopsearch_env.learned.egocentric_features``,
which the exported actor computes as well).

``--learner lean`` trains the same PPO (the same networks, normalisation, losses and options)
with ``baselines/ppo.py`` instead of SB3: a loop in plain PyTorch over the vector env's own
arrays, on the GPU where torch sees one; it checkpoints ``learner.pt`` instead of
``model.zip`` and ends with its time breakdown (env, inference, update). Its defaults are its
throughput settings, one epoch of minibatches of 1600 at a learning rate of 1e-3 (SB3's: four
epochs of 6400 at 3e-4; ``LEARNER_DEFAULTS``); ``docs/training.md`` has both learners' speed
and what they learn at equal agent-steps.

Every ``--eval-every`` agent-steps (at the first rollout boundary after it that is also an
episode boundary, so no training episode is cut) the actor is exported to numpy and evaluated
deterministically (the Gaussian's mean) on ``--eval-episodes`` held-out episodes, seeds
10,000,000 + k, which training never uses (training episodes are seeded from
``(--seed, checkpoint)`` into [2**62, 2**63) and onwards by the core's episode seeds). Then a
checkpoint is written: SB3's ``model.zip``, the exported ``policy.npz``, the random states and
the reward statistics, and the training environments restart at fresh seeded episodes (the
same in an uninterrupted and in a resumed run). ``--resume`` continues an interrupted run
from its latest checkpoint, bit for bit as if it had not stopped, up to the same total.

Output folder: ``progress.csv`` (one ``train`` row per rollout: the finished episodes' return
and metrics, PPO's losses, the throughput; one ``eval`` row per evaluation), ``run.json`` (the
options), ``checkpoints/``, ``policy.npz`` (the final actor), ``best.npz`` (the actor of the
evaluation with the lowest ``M'[eta]``), ``learning_curves.png``, ``summary.json``, and
``tb/`` (TensorBoard, if ``tensorboard`` is installed). ``--export PATH`` copies ``best.npz``
(``--export-which final``: ``policy.npz``) to PATH at the end, e.g. into
``coopsearch_env/weights/`` for the shipped ``learned`` / ``learned-hybrid`` policies.

Across the scenario suite (lean learner only): ``--suite`` trains on a mixture of every preset
at n = 4, 6, 8 and 10 with sigma cycling 0, 2, 4 (``SUITE_PRESETS`` and kin, ``--num-envs``
sub-environments each; the evaluations stay on the config of ``--agents``, ``--sigma`` and
``--config``). ``--init-from NPZ`` starts the actor from an exported one (a control actor starts
a hybrid one: its controls copied, the planner flag's weights 0 and its bias ``--gate-bias``),
``--critic-warmup N`` trains the critic alone for the first N rollouts, and ``--plan-cost C``
makes the learner (not the environment) pay C per agent-step that asks for the planner.

Each shipped policy (``coopsearch_env/weights/``) records the command that made it in its
file, and ``coopsearch_env.learned.TRAIN_COMMANDS`` gives both: they were trained across the
suite with the range sensor and the prior in the observation, five seeds each
(``baselines/runs/``; docs/training.md, "Training across the suite")::

    python baselines/train.py --learner lean --suite --action-mode control --num-envs 4 \
        --imitate 700000 --imitate-epochs 30 --critic-warmup 3 --log-std-init -1.5 \
        --learning-rate 3e-4 --total-steps 6000000 --eval-every 500000 --eval-episodes 32 \
        --features egocentric --config obs_rays=16 --config obs_prior=true --seed 2 \
        --out results/train/learned
    python baselines/train.py --learner lean --suite --action-mode hybrid \
        --init-from baselines/runs/learned/seed2.npz --freeze-controls --log-std-init -5 \
        --gate-log-std -0.5 --gate-bias 0 --critic-warmup 2 --plan-cost 0.002 --num-envs 4 \
        --total-steps 1600000 --eval-every 400000 --eval-episodes 16 --features egocentric \
        --config obs_rays=16 --config obs_prior=true --seed 2 --out results/train/learned-hybrid

(the hybrid ships its final actor, ``policy.npz``). ``--imitate N`` first clones IDC's
actions into the control actor (``baselines/imitation.py``), ``--freeze-controls`` trains a
hybrid's gate alone, ``--gate-log-std`` gives the gate its own exploration (docs/training.md,
"Starting from IDC's actions" and "The gate of learned-hybrid").

(on the raw observation, ``--features none``, PPO learns far slower here: held-out M'[eta]
0.50 against 0.38 after 1.5 M agent-steps on the default world).

This file is the script: its options, then :func:`main`, which builds the environments and
the learner, runs the loop, evaluates, checkpoints and exports. Beside it: ``learners.py`` (SB3's
PPO and the lean one behind one interface), ``train_loop.py`` (the loop's hooks: log rows,
held-out evaluations, checkpoints, the summary), ``checkpoints.py`` (the run folder, the
checkpoints and resume, the seeds, the exported actor's metadata and ``--export``) and
``run_log.py`` (``progress.csv`` and ``learning_curves.png``).

Needs the ``[train]`` extra (``pip install "coopsearch-env[train]"``: torch,
stable-baselines3 and matplotlib for the figure, imported before anything runs; tqdm for the
progress bar, left out without it). Bad options exit with status 2 and a one-line error.
"""

from __future__ import annotations

import argparse
import math
import os
import shlex
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

# The parallelism is the Rust pool's and torch's (--torch-threads); a multithreaded BLAS under
# numpy's evaluation matmuls only adds contention (25x slower on a busy 2-core machine).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

# siblings (this folder is on sys.path): the run folder, the learners, the loop; the seeds and
# the log's columns are imported for evaluate.py and its tests, which read them here
from checkpoints import EVAL_SEED as EVAL_SEED
from checkpoints import TRAIN_SEED_BASE as TRAIN_SEED_BASE
from checkpoints import RunFolder, TrainError
from checkpoints import train_seed as train_seed
from learners import LeanLearner, Sb3Learner
from run_log import CSV_FIELDS as CSV_FIELDS
from script_options import (
    ErrorParser,
    config_overrides,
    non_negative_number,
    positive_int,
    require,
)
from train_loop import TrainingLoop

from coopsearch_env.config import CoopSearchConfig
from coopsearch_env.learned import FEATURES

#: PPO options whose default depends on ``--learner``. SB3's are the reference settings. The
#: lean learner's are its throughput settings: one epoch of 24 minibatches of 1600 per
#: rollout (as many gradient steps as SB3's four epochs of 6400, a quarter of the compute)
#: with a larger step; after 2 M agent-steps at n = 6 its held-out M'[eta] was 0.397
#: [0.375, 0.410] over 3 seeds against SB3's 0.406 [0.401, 0.415] (docs/training.md); one
#: epoch at SB3's 3e-4 learned less (0.426, one seed).
LEARNER_DEFAULTS: dict[str, dict[str, Any]] = {
    "sb3": {"n_epochs": 4, "batch_size": 6400, "learning_rate": 3e-4},
    "lean": {"n_epochs": 1, "batch_size": 1600, "learning_rate": 1e-3},
}
#: The training mixture of ``--suite``: each preset of the scenario suite at each team size,
#: the perception noise cycling through the sigmas (preset by preset, size by size), so that
#: every preset meets every size and more than one noise level. Reversing stays as the base
#: config has it: the actions' meaning changes with it, and the observation does not say.
SUITE_PRESETS = ("default", "obstacles", "cluttered", "hotspots", "moving")
SUITE_AGENTS = (4, 6, 8, 10)
SUITE_SIGMAS = (0.0, 2.0, 4.0)
#: Config fields with their own option.
RESERVED = {
    "n_agents": "--agents",
    "sigma": "--sigma",
    "action_mode": "--action-mode",
    "render_mode": "nothing (training never renders)",
}


# ------------------------------------------------------------------------------- options
def build_parser() -> argparse.ArgumentParser:
    parser = ErrorParser(
        prog="train.py",
        description=__doc__.splitlines()[0] if __doc__ else None,
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        error=TrainError,
    )
    add = parser.add_argument
    env = parser.add_argument_group("environment")
    env.add_argument("--action-mode", choices=["control", "hybrid"], default="control")
    env.add_argument("--agents", type=positive_int, default=6, help="n_agents")
    env.add_argument("--sigma", type=non_negative_number, default=0.0, help="perception noise (m)")
    env.add_argument(
        "--config",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="any CoopSearchConfig field, the value parsed as JSON when it parses (repeatable)",
    )
    run = parser.add_argument_group("run")
    run.add_argument("--total-steps", type=positive_int, default=20_000_000, help="agent-steps")
    run.add_argument("--num-envs", type=positive_int, default=32, help="sub-environments")
    run.add_argument("--seed", type=int, default=0)
    run.add_argument("--out", type=Path, default=None, help="(results/train/<action-mode>)")
    run.add_argument("--eval-every", type=positive_int, default=1_000_000, help="agent-steps")
    run.add_argument("--eval-episodes", type=positive_int, default=32)
    run.add_argument("--resume", action="store_true", help="continue the run in --out")
    run.add_argument(
        "--stop-after",
        type=positive_int,
        default=None,
        metavar="STEPS",
        help="stop at the first checkpoint at or after STEPS (continue with --resume), e.g. "
        "for time-limited job slots",
    )
    run.add_argument("--export", type=Path, default=None, help="copy the actor here at the end")
    run.add_argument("--export-which", choices=["best", "final"], default="best")
    run.add_argument("--keep-checkpoints", type=positive_int, default=3)
    run.add_argument("--num-threads", type=positive_int, default=None, help="Rust threads")
    run.add_argument("--torch-threads", type=positive_int, default=1)
    run.add_argument(
        "--suite",
        action="store_true",
        help="lean only: train on the scenario suite's mixture (every preset at n = 4, 6, 8, "
        "10, sigma 0, 2, 4; --num-envs sub-environments each); evaluations stay on the "
        "config of --agents, --sigma and --config",
    )
    run.add_argument(
        "--init-from",
        type=Path,
        default=None,
        metavar="NPZ",
        help="lean only: start the actor from an exported actor of the same layers (a "
        "control actor starts a hybrid one: its two outputs, the planner flag's weights 0)",
    )
    run.add_argument(
        "--gate-bias",
        type=float,
        default=0.0,
        help="with --init-from into a hybrid actor: the planner flag's initial mean",
    )
    run.add_argument(
        "--plan-cost",
        type=float,
        default=0.0,
        help="lean, hybrid only: a cost the learner pays per agent-step that asks for the "
        "planner (a shaping term of ours, not the env's reward, which never depends on it; "
        "0: the env's reward alone)",
    )
    run.add_argument(
        "--shield",
        action="store_true",
        help="lean only: the actions pass the core's safety filter before the env steps "
        "(LearnedPolicy's shield, part of the env to the learner), and the held-out "
        "evaluations act with it; without it they are the network's alone",
    )
    run.add_argument(
        "--critic-warmup",
        type=int,
        default=0,
        metavar="ROLLOUTS",
        help="lean only: rollouts whose update trains the critic alone (with --init-from, "
        "so that a random critic does not undo the actor it starts from)",
    )
    run.add_argument(
        "--imitate",
        type=int,
        default=0,
        metavar="AGENT_STEPS",
        help="lean, control only: before PPO, fit the actor to about AGENT_STEPS of IDC's "
        "actions on the run's own configs (behaviour cloning, baselines/imitation.py; the "
        "actor never plans); 0: PPO from random weights",
    )
    run.add_argument(
        "--imitate-epochs", type=positive_int, default=30, help="passes over the demonstrations"
    )
    run.add_argument(
        "--imitate-lr", type=float, default=1e-3, help="Adam's step size for the cloning"
    )
    run.add_argument(
        "--learner",
        choices=["sb3", "lean"],
        default="sb3",
        help="sb3: Stable-Baselines3's PPO (the reference); lean: the same PPO in plain "
        "PyTorch over the vector env's arrays (baselines/ppo.py), several times faster; on "
        "the GPU where torch sees one",
    )
    run.add_argument(
        "--progress", action=argparse.BooleanOptionalAction, default=True, help="tqdm bar"
    )
    ppo = parser.add_argument_group("PPO")
    ppo.add_argument("--n-steps", type=positive_int, default=200, help="rollout steps per slot")
    ppo.add_argument(
        "--batch-size", type=positive_int, default=None, help="minibatch (sb3: 6400, lean: 1600)"
    )
    ppo.add_argument(
        "--n-epochs", type=positive_int, default=None, help="epochs per rollout (sb3: 4, lean: 1)"
    )
    ppo.add_argument(
        "--learning-rate",
        type=non_negative_number,
        default=None,
        help="Adam's (sb3: 3e-4, lean: 1e-3)",
    )
    ppo.add_argument("--anneal-lr", action=argparse.BooleanOptionalAction, default=False)
    ppo.add_argument("--gamma", type=non_negative_number, default=0.99)
    ppo.add_argument("--gae-lambda", type=non_negative_number, default=0.95)
    ppo.add_argument("--clip-range", type=non_negative_number, default=0.2)
    ppo.add_argument("--ent-coef", type=non_negative_number, default=0.001)
    ppo.add_argument("--vf-coef", type=non_negative_number, default=0.5)
    ppo.add_argument("--max-grad-norm", type=non_negative_number, default=0.5)
    ppo.add_argument("--target-kl", type=non_negative_number, default=None)
    ppo.add_argument("--log-std-init", type=float, default=-0.5)
    ppo.add_argument(
        "--freeze-controls",
        action="store_true",
        help="lean, hybrid, with --init-from only: train the gate alone; the controls stay "
        "the actor's it starts from",
    )
    ppo.add_argument(
        "--gate-log-std",
        type=float,
        default=None,
        help="lean, hybrid only: the planner flag's initial log std (default: --log-std-init)",
    )
    ppo.add_argument(
        "--net", type=positive_int, nargs="+", default=[128, 128], help="hidden layers"
    )
    ppo.add_argument("--activation", choices=["tanh", "relu"], default="tanh")
    ppo.add_argument("--normalize-reward", action=argparse.BooleanOptionalAction, default=True)
    ppo.add_argument("--normalize-obs", action=argparse.BooleanOptionalAction, default=False)
    ppo.add_argument(
        "--features",
        choices=FEATURES,
        default="egocentric",
        help="egocentric (recommended): append the own map by direction and distance, wall "
        "distances and neighbours and targets in the agent's frame (coopsearch_env.learned."
        "egocentric_features; the exported actor computes them too); none: the raw "
        "observation alone",
    )
    del add
    return parser


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    args = build_parser().parse_args(argv)
    if args.out is None:
        args.out = Path("results/train") / args.action_mode
    if args.seed < 0:
        raise TrainError(f"--seed must be >= 0, got {args.seed}")
    for name in ("gamma", "gae_lambda"):
        if getattr(args, name) > 1:
            raise TrainError(f"--{name.replace('_', '-')} must be in [0, 1]")
    if args.imitate < 0:
        raise TrainError(f"--imitate must be >= 0 agent-steps, got {args.imitate}")
    if not (math.isfinite(args.imitate_lr) and args.imitate_lr > 0):
        raise TrainError(f"--imitate-lr must be finite and > 0, got {args.imitate_lr}")
    if args.imitate and (args.action_mode != "control" or args.init_from is not None):
        raise TrainError(
            "--imitate clones IDC into a control actor: only with --action-mode control and "
            "without --init-from"
        )
    if args.gate_log_std is not None and (
        args.action_mode != "hybrid" or not math.isfinite(args.gate_log_std)
    ):
        raise TrainError(
            f"--gate-log-std {args.gate_log_std}: a finite number, with --action-mode hybrid"
        )
    if args.freeze_controls and (args.action_mode != "hybrid" or args.init_from is None):
        raise TrainError("--freeze-controls: only with --action-mode hybrid and --init-from")
    if args.critic_warmup < 0:
        raise TrainError(f"--critic-warmup must be >= 0, got {args.critic_warmup}")
    if not (math.isfinite(args.plan_cost) and args.plan_cost >= 0):
        raise TrainError(f"--plan-cost must be finite and >= 0, got {args.plan_cost}")
    if args.learner != "lean":
        lean_only = (
            ("--suite", args.suite),
            ("--init-from", args.init_from),
            ("--critic-warmup", args.critic_warmup),
            ("--plan-cost", args.plan_cost),
            ("--shield", args.shield),
            ("--imitate", args.imitate),
            ("--gate-log-std", args.gate_log_std is not None),
            ("--freeze-controls", args.freeze_controls),
        )
        given = [option for option, value in lean_only if value]
        if given:
            raise TrainError(f"{', '.join(given)}: only with --learner lean")
    return learner_defaults(args)


def suite_configs(base: CoopSearchConfig) -> list[tuple[str, CoopSearchConfig]]:
    """The members of ``--suite``'s mixture over ``base``: ``(label, config)``."""
    from coopsearch_env import presets

    members = []
    for k, (preset, n) in enumerate((preset, n) for preset in SUITE_PRESETS for n in SUITE_AGENTS):
        sigma = SUITE_SIGMAS[k % len(SUITE_SIGMAS)]
        config = base.replace(**presets()[preset], n_agents=n, sigma=sigma)
        members.append((f"{preset} n={n} sigma={sigma:g}", config))
    return members


def learner_defaults(args: argparse.Namespace, learner: str | None = None) -> argparse.Namespace:
    """A copy of ``args`` whose unset PPO options take ``learner``'s defaults
    (:data:`LEARNER_DEFAULTS`; ``learner``: ``args.learner`` unless given)."""
    out = argparse.Namespace(**vars(args))
    out.learner = learner or args.learner
    for name, value in LEARNER_DEFAULTS[out.learner].items():
        if getattr(out, name) is None:
            setattr(out, name, value)
    return out


def config_from_args(args: argparse.Namespace) -> CoopSearchConfig:
    overrides = config_overrides(args.config, "--config", RESERVED, TrainError)
    try:
        return CoopSearchConfig.from_kwargs(
            n_agents=args.agents, sigma=args.sigma, action_mode=args.action_mode, **overrides
        )
    except (ValueError, TypeError) as exc:
        raise TrainError(f"--config: {exc}") from None


#: What training imports (module, what for, the extra that installs it); tqdm (the progress
#: bar) and tensorboard are used where installed.
NEEDS = (
    ("torch", "training", "[train]"),
    ("stable_baselines3", "training", "[train]"),
    ("matplotlib", "learning_curves.png", "[train]"),
)

#: What ``--learner lean`` imports: not stable-baselines3.
LEAN_NEEDS = tuple(need for need in NEEDS if need[0] != "stable_baselines3")


def check_batch_size(
    args: argparse.Namespace,
    config: CoopSearchConfig,
    members: Sequence[tuple[str, CoopSearchConfig]],
) -> None:
    """``--batch-size`` must divide the rollout (every member's agents, every step)."""
    rollout = args.num_envs * sum(c.n_agents for _, c in members) * args.n_steps
    if rollout % args.batch_size:
        raise TrainError(
            f"--batch-size {args.batch_size} must divide the rollout, --num-envs x agents "
            f"x --n-steps = {args.num_envs} x {config.n_agents} x {args.n_steps} = "
            f"{rollout}"
        )


# ------------------------------------------------------------------------------- main
def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = parse_args(argv)
        started = time.perf_counter()  # the run's wall time counts its setup
        config = config_from_args(args)
        members = suite_configs(config) if args.suite else [("", config)]
        check_batch_size(args, config, members)
        # after bad options, before the output folder is made
        require(LEAN_NEEDS if args.learner == "lean" else NEEDS, TrainError)
        run = RunFolder(args.out, "python baselines/train.py " + shlex.join(argv))
        saved = run.load() if run.prepare(args, config) else None  # the checkpoint to resume
        # the environments and the learner, new or as the checkpoint left them
        learner = LeanLearner(args, members) if args.learner == "lean" else Sb3Learner(args, config)
        learner.setup(run.out, saved.folder if saved else None)
        loop = TrainingLoop(args, config, run, learner, started)
        loop.start(saved)
    except TrainError as exc:
        print(f"train.py: error: {exc}", file=sys.stderr)
        return 2
    try:
        # rollouts and updates; an evaluation and a checkpoint every --eval-every agent-steps
        loop.train()
        if loop.stopped:
            print(
                f"stopped at the checkpoint of step {loop.state.step:,} (--stop-after); "
                "continue with the same command and --resume",
                flush=True,
            )
            return 0
        if loop.unsaved():  # the last steps are evaluated and checkpointed too
            loop.checkpoint()
        run.copy_final()  # policy.npz
        loop.summarise()  # summary.json, learning_curves.png
        run.export(args.export, args.export_which)
        loop.report()
    except KeyboardInterrupt:
        print(
            f"\ninterrupted; the latest checkpoint is step {loop.state.step:,}: run the "
            "same command with --resume to continue",
            file=sys.stderr,
        )
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
