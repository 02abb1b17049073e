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

Needs the ``[train]`` extra (``pip install "coopsearch-env[train]"``: torch,
stable-baselines3 and matplotlib for the figure, imported before anything runs; tqdm for the
progress bar, left out without it). Bad options exit with status 2 and a one-line error.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import shlex
import sys
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

# The parallelism is the Rust pool's and torch's (--torch-threads); a multithreaded BLAS under
# numpy's evaluation matmuls only adds contention (25x slower on a busy 2-core machine).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
from checkpoints import (  # siblings: this folder is on sys.path
    EVAL_SEED,
    IMITATION_CHECKPOINT,
    RunFolder,
    RunState,
    Saved,
    TrainError,
    actor_metadata,
    restore_rng,
    train_seed,
)
from checkpoints import TRAIN_SEED_BASE as TRAIN_SEED_BASE  # for evaluate.py and its tests
from run_log import CSV_FIELDS as CSV_FIELDS  # for evaluate.py's tests
from run_log import LOSSES, METRICS, ProgressLog, plot_curves
from script_options import (
    ErrorParser,
    NoBar,
    config_overrides,
    non_negative_number,
    positive_int,
    progress_bar,
    require,
)

from coopsearch_env.config import CoopSearchConfig
from coopsearch_env.learned import (
    FEATURES,
    LearnedPolicy,
    LearnedWeights,
    ObsLayout,
    egocentric_features,
    load_weights,
    save_weights,
)
from coopsearch_env.vector import CoopSearchVectorEnv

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


# ------------------------------------------------------------------------------- the model
#: What training imports (module, what for, the extra that installs it); tqdm (the progress
#: bar) and tensorboard are used where installed.
NEEDS = (
    ("torch", "training", "[train]"),
    ("stable_baselines3", "training", "[train]"),
    ("matplotlib", "learning_curves.png", "[train]"),
)

#: What ``--learner lean`` imports: not stable-baselines3.
LEAN_NEEDS = tuple(need for need in NEEDS if need[0] != "stable_baselines3")


def _import_training(needs: Sequence[tuple[str, str, str]] = NEEDS) -> Any:
    """torch and stable_baselines3, after every module of ``needs`` imported (else a
    :class:`TrainError` naming the missing ones and the extra to install)."""
    require(needs, TrainError)
    import stable_baselines3
    import torch

    return torch, stable_baselines3


def feature_wrapper(venv: Any, layout: ObsLayout) -> Any:
    """``venv`` with :func:`coopsearch_env.learned.egocentric_features` appended to every
    observation (terminal observations included), as the exported actor computes them."""
    from gymnasium import spaces
    from stable_baselines3.common.vec_env import VecEnvWrapper

    def augment(obs: np.ndarray) -> np.ndarray:
        return np.concatenate([obs, egocentric_features(obs, layout)], axis=1)

    class Egocentric(VecEnvWrapper):  # type: ignore[misc]
        def __init__(self) -> None:
            base = venv.observation_space
            extra = np.full(layout.extra_dim, np.inf, dtype=np.float32)
            space = spaces.Box(
                np.concatenate([base.low, -extra]), np.concatenate([base.high, extra])
            )
            super().__init__(venv, observation_space=space)

        def reset(self) -> np.ndarray:
            return augment(self.venv.reset())

        def step_wait(self) -> Any:
            obs, rewards, dones, infos = self.venv.step_wait()
            for slot in np.flatnonzero(dones):
                final = infos[slot].get("terminal_observation")
                if final is not None:
                    infos[slot]["terminal_observation"] = augment(final[None])[0]
            return augment(obs), rewards, dones, infos

    return Egocentric()


def make_venv(args: argparse.Namespace, config: CoopSearchConfig) -> Any:
    from stable_baselines3.common.vec_env import VecNormalize

    from coopsearch_env.vector import sb3_vec_env

    venv = sb3_vec_env(args.num_envs, num_threads=args.num_threads, config=config)
    if args.features == "egocentric":
        venv = feature_wrapper(venv, ObsLayout.from_config(config))
    if args.normalize_reward or args.normalize_obs:
        venv = VecNormalize(
            venv,
            norm_obs=args.normalize_obs,
            norm_reward=args.normalize_reward,
            gamma=args.gamma,
        )
    return venv


def make_model(args: argparse.Namespace, venv: Any, tensorboard: str | None) -> Any:
    import torch
    from stable_baselines3 import PPO

    activation = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[args.activation]
    rate: Any = args.learning_rate
    if args.anneal_lr:
        from stable_baselines3.common.utils import LinearSchedule

        rate = LinearSchedule(float(args.learning_rate), 0.0, 1.0)
    return PPO(
        "MlpPolicy",
        venv,
        learning_rate=rate,
        n_steps=args.n_steps,
        batch_size=args.batch_size,
        n_epochs=args.n_epochs,
        gamma=args.gamma,
        gae_lambda=args.gae_lambda,
        clip_range=args.clip_range,
        ent_coef=args.ent_coef,
        vf_coef=args.vf_coef,
        max_grad_norm=args.max_grad_norm,
        target_kl=args.target_kl,
        policy_kwargs={
            "net_arch": {"pi": list(args.net), "vf": list(args.net)},
            "activation_fn": activation,
            "log_std_init": args.log_std_init,
        },
        tensorboard_log=tensorboard,
        seed=args.seed,
        device="cpu",
        verbose=0,
    )


def export_actor(
    model: Any,
    vecnorm: Any,
    metadata: dict[str, Any],
    features: str = "none",
    layout: ObsLayout | None = None,
) -> LearnedWeights:
    """The SB3 actor (``mlp_extractor.policy_net`` + ``action_net``) as numpy layers, with
    the observation features it was trained on."""
    import torch
    from stable_baselines3.common.torch_layers import FlattenExtractor

    policy = model.policy
    if not isinstance(policy.pi_features_extractor, FlattenExtractor) or policy.squash_output:
        raise TrainError("only MlpPolicy actors (flat features, no squashing) can be exported")
    weights: list[np.ndarray] = []
    biases: list[np.ndarray] = []
    activations: list[str] = []
    names = {torch.nn.Tanh: "tanh", torch.nn.ReLU: "relu"}
    for module in [*policy.mlp_extractor.policy_net, policy.action_net]:
        if isinstance(module, torch.nn.Linear):
            weights.append(module.weight.detach().cpu().numpy().astype(np.float32).copy())
            biases.append(module.bias.detach().cpu().numpy().astype(np.float32).copy())
            activations.append("identity")
        elif type(module) in names and activations and activations[-1] == "identity":
            activations[-1] = names[type(module)]
        else:
            raise TrainError(f"cannot export layer {module!r}")
    extra: dict[str, Any] = {}
    if vecnorm is not None and vecnorm.norm_obs:
        extra = {
            "obs_mean": vecnorm.obs_rms.mean.astype(np.float32),
            "obs_var": vecnorm.obs_rms.var.astype(np.float32),
            "obs_clip": float(vecnorm.clip_obs),
            "obs_epsilon": float(vecnorm.epsilon),
        }
    mode = "control" if policy.action_space.shape == (2,) else "hybrid"
    return LearnedWeights(
        weights=tuple(weights),
        biases=tuple(biases),
        activations=tuple(activations),
        action_mode=mode,
        metadata=metadata,
        features=features,
        layout=layout,
        **extra,
    )


def evaluate(
    weights: LearnedWeights,
    config: CoopSearchConfig,
    episodes: int,
    num_threads: int | None = None,
    shield: bool = False,
) -> dict[str, float]:
    """The exported actor, deterministic, on held-out episodes ``EVAL_SEED + k``: mean return
    per agent and the mean of each metric of :data:`METRICS`, with the 95 % CI of M'[eta];
    ``shield``: through the safety filter, as the policy ships."""
    venv = CoopSearchVectorEnv(
        episodes, num_threads=num_threads, autoreset_mode="next_step", copy=False, config=config
    )
    policy = LearnedPolicy(venv, weights=weights, shield=shield)
    obs, _ = venv.reset(seed=[EVAL_SEED + k for k in range(episodes)])
    returns = np.zeros(episodes)
    done = np.zeros(episodes, dtype=bool)
    found: dict[str, np.ndarray] = {m: np.full(episodes, np.nan) for m in METRICS}
    while not done.all():
        obs, rewards, _, _, infos = venv.step(policy.act(obs))
        live = ~done
        returns[live] += rewards[live].mean(axis=1)
        ended = infos["_episode"] & live
        for name in METRICS:
            found[name][ended] = infos["episode"][name][ended]
        done |= ended
    venv.close()
    result = {name: float(np.mean(values)) for name, values in found.items()}
    result["return_mean"] = float(returns.mean())
    spread = float(np.std(found["mean_uncertainty"], ddof=1)) if episodes > 1 else 0.0
    result["mean_uncertainty_ci95"] = 1.96 * spread / math.sqrt(episodes)
    result["episodes"] = float(episodes)
    return result


# ------------------------------------------------------------------------------- the run
class Trainer:
    """One run: the model, its environments, the log, checkpoints and evaluations."""

    def __init__(self, args: argparse.Namespace, argv: Sequence[str]) -> None:
        self.args = args
        self.out: Path = args.out
        self.config = config_from_args(args)
        self.members = suite_configs(self.config) if args.suite else [("", self.config)]
        self.slots = args.num_envs * sum(c.n_agents for _, c in self.members)
        rollout = self.slots * args.n_steps
        if rollout % args.batch_size:
            raise TrainError(
                f"--batch-size {args.batch_size} must divide the rollout, --num-envs x agents "
                f"x --n-steps = {args.num_envs} x {self.config.n_agents} x {args.n_steps} = "
                f"{rollout}"
            )
        self.aligned = not self.config.terminate_on_all_detected
        self.run_folder = RunFolder(self.out, "python baselines/train.py " + shlex.join(argv))
        self.log = ProgressLog(self.out / "progress.csv")
        self.state = RunState()
        self.wall_base = 0.0
        self.process_start = time.perf_counter()
        self.session_start = self.process_start  # of the training loop, set in run()
        self.session_steps = 0
        self.timings = {"rollout_s": 0.0, "update_s": 0.0, "eval_s": 0.0}
        self.stopped = False
        self.model: Any = None
        self.venv: Any = None
        self.base_env: Any = None
        self.bar: Any = NoBar()

    @property
    def command(self) -> str:
        return self.run_folder.command

    def prepare(self) -> bool:
        """Create or check the output folder; True if resuming from a checkpoint."""
        return self.run_folder.prepare(self.args, self.config)

    # -------------------------------------------------------------------- setup
    def setup(self, resume: bool) -> None:
        torch, _ = _import_training()
        from stable_baselines3 import PPO
        from stable_baselines3.common.vec_env import VecNormalize

        torch.set_num_threads(self.args.torch_threads)
        tensorboard = None
        if importlib.util.find_spec("tensorboard") is not None:
            tensorboard = str(self.out / "tb")
        self.venv = make_venv(self.args, self.config)
        self.base_env = self.venv.venv if isinstance(self.venv, VecNormalize) else self.venv
        if resume:
            saved = self._load_run_state()
            if isinstance(self.venv, VecNormalize):
                self.venv = VecNormalize.load(str(saved.folder / "vecnormalize.pkl"), self.base_env)
            self.model = PPO.load(
                saved.folder / "model.zip", env=self.venv, device="cpu", tensorboard_log=tensorboard
            )
            self._resume_from(saved.rng)
        else:
            self.model = make_model(self.args, self.venv, tensorboard)
            self._start_fresh()

    def _load_run_state(self) -> Saved:
        """The latest checkpoint; the run's own state restored."""
        saved = self.run_folder.load()
        self.state = saved.state
        self.wall_base = self.state.wall_s
        return saved

    def _resume_from(self, rng: dict[str, Any]) -> None:
        """After the learner is loaded: the log cut at the checkpoint, fresh episodes seeded
        from it, the random state as it was."""
        self.log.cut(self.state.step)
        self._restart_envs(reset_stats=False)
        restore_rng(rng)
        print(f"resuming {self.out} from step {self.state.step:,}", flush=True)

    def _start_fresh(self) -> None:
        self._restart_envs(reset_stats=True)
        self.log.start()

    def _restart_envs(self, reset_stats: bool) -> None:
        """Every training sub-environment at a fresh episode seeded from (seed, checkpoint)."""
        from stable_baselines3.common.vec_env import VecNormalize

        self.base_env.seed(train_seed(self.args.seed, self.state.checkpoint))
        if isinstance(self.venv, VecNormalize):
            if reset_stats:
                obs = self.venv.reset()  # updates the statistics, as every reset does
            else:
                # a resumed run: the statistics were saved after this very reset
                raw = self.base_env.reset()
                self.venv.old_obs = raw
                self.venv.returns = np.zeros(self.venv.num_envs)
                obs = self.venv.normalize_obs(raw)
        else:
            obs = self.venv.reset()
        self.model._last_obs = obs
        self.model._last_episode_starts = np.ones(self.slots, dtype=bool)

    # -------------------------------------------------------------------- training
    def run(self) -> None:
        total = self.args.total_steps
        self.episodes: list[tuple[float, dict[str, float]]] = []
        self.returns: list[float] = []
        self.mark = self.session_start = time.perf_counter()
        self.next_eval = (self.state.step // self.args.eval_every + 1) * self.args.eval_every
        if self.state.checkpoint == 0:
            self.next_eval = 0  # evaluate the untrained actor too
        self.pending: dict[str, Any] | None = None
        self.bar = progress_bar(
            total,
            "step",
            enabled=self.args.progress,
            initial=self.state.step,
            unit_scale=True,
            smoothing=0.05,
        )
        try:
            if self.model.num_timesteps < total:
                self._learn(total)
        finally:
            self.bar.close()
        self.timings["update_s"] += time.perf_counter() - self.mark
        self._write_pending()
        if self.stopped:
            print(
                f"stopped at the checkpoint of step {self.state.step:,} (--stop-after); "
                "continue with the same command and --resume",
                flush=True,
            )
            return
        if self.state.step != self.model.num_timesteps or self.state.checkpoint == 0:
            self.checkpoint()
        self.finish()

    def _learn(self, total: int) -> None:
        """Train up to ``total`` agent-steps (SB3's ``learn`` with the hooks below)."""
        from stable_baselines3.common.callbacks import BaseCallback

        trainer = self

        class Hooks(BaseCallback):  # type: ignore[misc]
            def _on_rollout_start(self) -> None:
                trainer.on_rollout_start()

            def _on_step(self) -> bool:
                return trainer.on_step(self.locals)

            def _on_rollout_end(self) -> None:
                trainer.on_rollout_end()

        self.model.learn(
            total - self.model.num_timesteps,
            callback=Hooks(),
            reset_num_timesteps=False,
            tb_log_name="ppo",
        )

    def on_rollout_start(self) -> None:
        now = time.perf_counter()
        self.timings["update_s"] += now - self.mark
        self.mark = now
        self._write_pending()
        step = self.model.num_timesteps
        boundary = not self.aligned or (step // self.slots) % self.config.max_steps == 0
        if step >= self.next_eval and boundary and not self.stopped:
            self.checkpoint()
            self.next_eval = (step // self.args.eval_every + 1) * self.args.eval_every
            if self.args.stop_after is not None and step >= self.args.stop_after:
                self.stopped = True
        self.mark = time.perf_counter()

    def on_step(self, local: dict[str, Any]) -> bool:
        if self.stopped:
            return False
        dones = local["dones"]
        if dones.any():
            infos = local["infos"]
            n = self.config.n_agents
            for slot in np.flatnonzero(dones):
                info = infos[slot]
                if "episode" not in info:
                    continue
                self.returns.append(float(info["episode"]["r"]))
                if slot % n == 0:  # the metrics are the sub-environment's, once per episode
                    self.episodes.append(info["metrics"])
        self.session_steps += self.slots
        self.bar.update(self.slots)
        return True

    def on_rollout_end(self) -> None:
        now = time.perf_counter()
        self.timings["rollout_s"] += now - self.mark
        self.mark = now
        row: dict[str, Any] = {"kind": "train", "step": self.model.num_timesteps}
        row["episodes"] = len(self.episodes)
        if self.episodes:
            row["return_mean"] = float(np.mean(self.returns))
            for name in METRICS:
                row[name] = float(np.mean([m[name] for m in self.episodes]))
            for name in ("return_mean", *METRICS):
                self.model.logger.record(f"coopsearch/{name}", row[name])
        speed = self._speed()
        self.model.logger.record("coopsearch/agent_steps_per_s", speed)
        if self.episodes:
            self.bar.set_postfix(
                ret=f"{row['return_mean']:.2f}",
                eta=f"{row['mean_uncertainty']:.3f}",
                sps=f"{speed:.0f}",
                refresh=False,
            )
        self.episodes, self.returns = [], []
        self.pending = row

    def _write_pending(self) -> None:
        """The last rollout's row, with the losses of the update made on it."""
        row, self.pending = self.pending, None
        if row is None:
            return
        logged = self.model.logger.name_to_value
        for column, key in LOSSES.items():
            if key in logged:
                row[column] = float(logged[key])
        row.update({k: round(v, 3) for k, v in self.timings.items()})
        row["agent_steps_per_s"] = round(self._speed(), 1)
        self._write(row)

    def _speed(self) -> float:
        return self.session_steps / max(time.perf_counter() - self.session_start, 1e-9)

    def _wall(self) -> float:
        return self.wall_base + (time.perf_counter() - self.process_start)

    def _write(self, row: dict[str, Any]) -> None:
        row.setdefault("wall_s", round(self._wall(), 2))
        self.log.write(row)

    # -------------------------------------------------------------------- checkpoints
    def metadata(self) -> dict[str, Any]:
        steps = self.model.num_timesteps
        wall, imitation = self._wall(), self.state.imitation
        return actor_metadata(self.args, self.config, self.command, steps, wall, imitation)

    def export_weights(self) -> LearnedWeights:
        """The actor as numpy layers, with its observation normalisation and features."""
        return export_actor(
            self.model,
            self._vecnorm(),
            self.metadata(),
            self.args.features,
            ObsLayout.from_config(self.config),
        )

    def save_model(self, folder: Path) -> None:
        """What a resumed run loads besides ``state.pkl``: SB3's model and VecNormalize."""
        self.model.save(folder / "model.zip")
        vecnorm = self._vecnorm()
        if vecnorm is not None:
            vecnorm.save(str(folder / "vecnormalize.pkl"))

    def _vecnorm(self) -> Any:
        from stable_baselines3.common.vec_env import VecNormalize

        return self.venv if isinstance(self.venv, VecNormalize) else None

    def checkpoint(self) -> None:
        """Evaluate the exported actor, restart the environments, write a checkpoint."""
        start = time.perf_counter()
        step = int(self.model.num_timesteps)
        weights = self.export_weights()
        args = self.args
        result = evaluate(weights, self.config, args.eval_episodes, args.num_threads, args.shield)
        result["step"] = step
        weights = replace(weights, metadata={**weights.metadata, "evaluation": result})
        self.state.evaluations.append(result)
        self.timings["eval_s"] += time.perf_counter() - start
        row = {"kind": "eval", **result, "eval_s": round(time.perf_counter() - start, 3)}
        row["episodes"] = int(result["episodes"])
        self._write(row)
        for name in ("return_mean", *METRICS):
            self.model.logger.record(f"eval/{name}", result[name])
        message = (
            f"step {step:,}: held-out M'[eta] {result['mean_uncertainty']:.4f} "
            f"+- {result['mean_uncertainty_ci95']:.4f}, return {result['return_mean']:.3f}, "
            f"collisions {result['agent_collisions']:.2f} agent / "
            f"{result['obstacle_collisions']:.2f} obstacle, planner {result['planner_share']:.2f}"
        )
        self.bar.write(message)
        if result["mean_uncertainty"] < self.state.best_value:
            self.state.best_value = result["mean_uncertainty"]
            self.state.best_step = step
            self.run_folder.save_best(weights)
        # the environments restart here in every run, so that a resumed run is this one
        self.state.checkpoint += 1
        self.state.step = step
        self._restart_envs(reset_stats=True)
        folder = self.run_folder.new_checkpoint(step)
        self.save_model(folder)
        save_weights(folder / "policy.npz", weights)
        self.state.wall_s = self._wall()
        self.run_folder.commit(folder, self.state, self.args.keep_checkpoints)

    # -------------------------------------------------------------------- the end
    def finish(self) -> None:
        self.run_folder.copy_final()
        elapsed = time.perf_counter() - self.session_start
        speed = self._speed()
        summary_path = self.out / "summary.json"
        trained = self.session_steps > 0
        kept = not trained and summary_path.is_file()  # a finished run, resumed: as it was
        if not kept:
            summary: dict[str, Any] = {
                "steps": int(self.model.num_timesteps),
                "wall_time_s": round(self.state.wall_s, 1),
                "session_steps": self.session_steps,
                "session_s": round(elapsed, 1),
                "agent_steps_per_s": round(speed, 1),
                **{k: round(v, 1) for k, v in self.timings.items()},
                "best_step": self.state.best_step,
                "best_mean_uncertainty": self.state.best_value,
                "final_evaluation": self.state.evaluations[-1] if self.state.evaluations else None,
                "command": self.command,
            }
            if not trained:  # a finished run whose summary was never written: from its log
                summary.update(self.log.last_session())
            summary_path.write_text(json.dumps(summary, indent=2) + "\n")
            plot_curves(self.out / "progress.csv", self.out / "learning_curves.png", self.command)
        self.run_folder.export(self.args.export, self.args.export_which)
        if not trained:
            what = (
                f"{summary_path.name} and learning_curves.png are as the run left them"
                if kept
                else f"wrote {summary_path.name} from its log, which its last session did not"
            )
            print(
                f"{self.out} is finished ({self.model.num_timesteps:,} agent-steps); nothing to "
                f"train, {what}",
                flush=True,
            )
            return
        print(
            f"trained {self.model.num_timesteps:,} agent-steps ({self.session_steps:,} in this "
            f"session, {elapsed:.1f} s): {speed:,.0f} agent-steps/s end to end (rollouts "
            f"{self.timings['rollout_s']:.1f} s, updates {self.timings['update_s']:.1f} s, "
            f"evaluations and checkpoints {self.timings['eval_s']:.1f} s); "
            f"best held-out M'[eta] {self.state.best_value:.4f} at step {self.state.best_step:,}",
            flush=True,
        )


def lean_settings(args: argparse.Namespace) -> Any:
    """The PPO options of ``args`` as :class:`ppo.PPOSettings`."""
    from ppo import PPOSettings

    names = [name for name in PPOSettings.__dataclass_fields__ if name != "net"]
    return PPOSettings(**{name: getattr(args, name) for name in names}, net=tuple(args.net))


class LeanTrainer(Trainer):
    """The run with ``--learner lean``: :class:`ppo.LeanPPO` instead of SB3's PPO, with the
    same options, log, evaluations, checkpoints (``learner.pt`` instead of ``model.zip``)
    and exports."""

    def setup(self, resume: bool) -> None:
        require(LEAN_NEEDS, TrainError)
        import torch
        from ppo import EnvMix, LeanPPO

        torch.set_num_threads(self.args.torch_threads)
        args = self.args
        settings = lean_settings(args)
        envs = [
            CoopSearchVectorEnv(
                args.num_envs,
                num_threads=args.num_threads,
                autoreset_mode="same_step",
                copy=False,
                config=config,
            )
            for _, config in self.members
        ]
        try:
            self.model = LeanPPO(EnvMix(envs, shield=args.shield), settings, args.seed)
            if args.init_from is not None and not resume:
                self.model.init_actor(load_weights(args.init_from), args.gate_bias)
        except (ValueError, OSError) as exc:
            raise TrainError(f"{exc}") from None
        if args.imitate and not resume:
            self.state.imitation = self._imitate()
        if resume:
            saved = self._load_run_state()
            state = torch.load(
                saved.folder / "learner.pt", map_location=self.model.device, weights_only=False
            )
            self.model.load_state_dict(state)
            self._resume_from(saved.rng)
        else:
            self._start_fresh()

    def _imitate(self) -> dict[str, Any]:
        """The actor cloned from IDC's demonstrations (``--imitate``); what was done."""
        from imitation import clone_actor, planner_demonstrations

        args, start = self.args, time.perf_counter()
        configs = [config for _, config in self.members]
        seed = train_seed(args.seed, IMITATION_CHECKPOINT)
        obs, actions = planner_demonstrations(
            configs, args.num_envs, args.imitate, seed, args.num_threads
        )
        collected = time.perf_counter() - start
        losses = clone_actor(self.model, obs, actions, args.imitate_epochs, args.imitate_lr)
        done = {
            "demonstrations": len(obs),
            "collect_s": round(collected, 1),
            "fit_s": round(time.perf_counter() - start - collected, 1),
            "first_loss": round(losses[0], 5),
            "last_loss": round(losses[-1], 5),
        }
        print(
            f"cloned IDC: {len(obs):,} demonstrations in {done['collect_s']} s, "
            f"{len(losses)} epochs in {done['fit_s']} s, loss {losses[0]:.4f} -> "
            f"{losses[-1]:.4f}",
            flush=True,
        )
        return done

    def _restart_envs(self, reset_stats: bool) -> None:
        self.model.reset(train_seed(self.args.seed, self.state.checkpoint), reset_stats)

    def _learn(self, total: int) -> None:
        """Rollouts and updates up to ``total``, calling the hooks the SB3 run calls."""
        rollout = self.model.slots * self.args.n_steps
        while self.model.num_timesteps < total:
            self.on_rollout_start()
            if self.stopped:
                return
            returns, episodes = self.model.collect()
            self.returns += returns
            self.episodes += episodes
            self.session_steps += rollout
            self.bar.update(rollout)
            self.on_rollout_end()
            rate = self.args.learning_rate
            if self.args.anneal_lr:  # SB3's linear schedule: the fraction of steps left
                rate *= 1.0 - self.model.num_timesteps / total
            warming = self.model.num_timesteps <= self.args.critic_warmup * rollout
            self.model.update(rate, critic_only=warming)

    def export_weights(self) -> LearnedWeights:
        return self.model.export(self.metadata())

    def save_model(self, folder: Path) -> None:
        import torch

        torch.save(self.model.state_dict(), folder / "learner.pt")

    def finish(self) -> None:
        super().finish()
        parts = self.model.timings
        if self.session_steps:
            print(
                "lean PPO, this session: env (stepping, features, normalisation) "
                f"{parts['env_s']:.1f} s, inference {parts['inference_s']:.1f} s, update "
                f"{parts['update_s']:.1f} s, on {self.model.device}",
                flush=True,
            )


# ------------------------------------------------------------------------------- main
def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = parse_args(argv)
        trainer = (LeanTrainer if args.learner == "lean" else Trainer)(args, argv)
        # after bad options, before the output folder is made
        if args.learner == "lean":
            require(LEAN_NEEDS, TrainError)
        else:
            _import_training()
        resume = trainer.prepare()
        trainer.setup(resume)
    except TrainError as exc:
        print(f"train.py: error: {exc}", file=sys.stderr)
        return 2
    try:
        trainer.run()
    except KeyboardInterrupt:
        print(
            f"\ninterrupted; the latest checkpoint is step {trainer.state.step:,}: run the "
            "same command with --resume to continue",
            file=sys.stderr,
        )
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
