"""The learners of ``baselines/train.py``: SB3's PPO (``--learner sb3``, the reference) and
the lean PPO of ``baselines/ppo.py`` (``--learner lean``), behind one interface.

Each learner builds its environments and model (:meth:`setup`, from a checkpoint folder when
resuming), restarts its training sub-environments at seeded episodes (:meth:`restart`), trains
up to a number of agent-steps while calling the training loop's hooks around every rollout
(:meth:`learn`, with a :class:`Hooks`), exports its actor to numpy (:meth:`export`) and saves
what a resumed run loads (:meth:`save`: SB3's ``model.zip`` and ``vecnormalize.pkl``, or the
lean learner's ``learner.pt``). torch, stable-baselines3 and gymnasium are imported where they
are used, after ``train.py`` has checked that they are installed.
"""

from __future__ import annotations

import argparse
import importlib.util
import time
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from checkpoints import IMITATION_CHECKPOINT, TrainError, train_seed  # a sibling

from coopsearch_env.config import CoopSearchConfig
from coopsearch_env.learned import LearnedWeights, ObsLayout, egocentric_features, load_weights
from coopsearch_env.vector import CoopSearchVectorEnv


class Hooks(Protocol):
    """What a learner calls while it trains (``train_loop.TrainingLoop``)."""

    #: Set by :meth:`on_rollout_start` when the run stops there (``--stop-after``).
    stopped: bool

    def on_rollout_start(self) -> None: ...

    def add_steps(
        self, returns: list[float], episodes: list[dict[str, float]], steps: int
    ) -> None: ...

    def on_rollout_end(self) -> None: ...


# ------------------------------------------------------------------------------- SB3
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


class Sb3Learner:
    """Stable-Baselines3's PPO over the vector env's SB3 adapter, on the config of the run."""

    def __init__(self, args: argparse.Namespace, config: CoopSearchConfig) -> None:
        self.args = args
        self.config = config
        self.slots = args.num_envs * config.n_agents
        self.imitation: dict[str, Any] = {}  # SB3 never clones IDC
        self.model: Any = None
        self.venv: Any = None
        self.base_env: Any = None

    def setup(self, out: Path, resume: Path | None) -> None:
        """The environments and the model: new, or loaded from the checkpoint ``resume``."""
        import torch
        from stable_baselines3 import PPO
        from stable_baselines3.common.vec_env import VecNormalize

        torch.set_num_threads(self.args.torch_threads)
        tensorboard = None
        if importlib.util.find_spec("tensorboard") is not None:
            tensorboard = str(out / "tb")
        self.venv = make_venv(self.args, self.config)
        self.base_env = self.venv.venv if isinstance(self.venv, VecNormalize) else self.venv
        if resume is not None:
            if isinstance(self.venv, VecNormalize):
                self.venv = VecNormalize.load(str(resume / "vecnormalize.pkl"), self.base_env)
            self.model = PPO.load(
                resume / "model.zip", env=self.venv, device="cpu", tensorboard_log=tensorboard
            )
        else:
            self.model = make_model(self.args, self.venv, tensorboard)

    @property
    def num_timesteps(self) -> int:
        return int(self.model.num_timesteps)

    @property
    def logger(self) -> Any:
        return self.model.logger

    def restart(self, seed: int, reset_stats: bool) -> None:
        """Every training sub-environment at a fresh episode, the first seeded ``seed``;
        ``reset_stats``: the reset updates the observation statistics, as every reset does
        (false for a resumed run: they were saved after this very reset)."""
        from stable_baselines3.common.vec_env import VecNormalize

        self.base_env.seed(seed)
        if isinstance(self.venv, VecNormalize):
            if reset_stats:
                obs = self.venv.reset()
            else:
                raw = self.base_env.reset()
                self.venv.old_obs = raw
                self.venv.returns = np.zeros(self.venv.num_envs)
                obs = self.venv.normalize_obs(raw)
        else:
            obs = self.venv.reset()
        self.model._last_obs = obs
        self.model._last_episode_starts = np.ones(self.slots, dtype=bool)

    def learn(self, total: int, hooks: Hooks) -> None:
        """Train up to ``total`` agent-steps: SB3's ``learn``, calling ``hooks`` from its
        callbacks."""
        from stable_baselines3.common.callbacks import BaseCallback

        learner = self

        class Callback(BaseCallback):  # type: ignore[misc]
            def _on_rollout_start(self) -> None:
                hooks.on_rollout_start()

            def _on_step(self) -> bool:
                if hooks.stopped:
                    return False
                returns, episodes = learner._ended(self.locals)
                hooks.add_steps(returns, episodes, learner.slots)
                return True

            def _on_rollout_end(self) -> None:
                hooks.on_rollout_end()

        self.model.learn(
            total - self.model.num_timesteps,
            callback=Callback(),
            reset_num_timesteps=False,
            tb_log_name="ppo",
        )

    def _ended(self, local: dict[str, Any]) -> tuple[list[float], list[dict[str, float]]]:
        """The returns (one a slot) and metrics (one a sub-environment) of the episodes that
        ended on the step of SB3's ``collect_rollouts`` locals ``local``."""
        returns: list[float] = []
        episodes: list[dict[str, float]] = []
        dones = local["dones"]
        if dones.any():
            infos = local["infos"]
            n = self.config.n_agents
            for slot in np.flatnonzero(dones):
                info = infos[slot]
                if "episode" not in info:
                    continue
                returns.append(float(info["episode"]["r"]))
                if slot % n == 0:  # the metrics are the sub-environment's, once per episode
                    episodes.append(info["metrics"])
        return returns, episodes

    def export(self, metadata: dict[str, Any]) -> LearnedWeights:
        """The actor as numpy layers, with its observation normalisation and features."""
        return export_actor(
            self.model,
            self._vecnorm(),
            metadata,
            self.args.features,
            ObsLayout.from_config(self.config),
        )

    def save(self, folder: Path) -> None:
        """What a resumed run loads besides ``state.pkl``: SB3's model and VecNormalize."""
        self.model.save(folder / "model.zip")
        vecnorm = self._vecnorm()
        if vecnorm is not None:
            vecnorm.save(str(folder / "vecnormalize.pkl"))

    def breakdown(self) -> str | None:
        """No time breakdown of its own (the loop's timings are SB3's)."""
        return None

    def _vecnorm(self) -> Any:
        from stable_baselines3.common.vec_env import VecNormalize

        return self.venv if isinstance(self.venv, VecNormalize) else None


# ------------------------------------------------------------------------------- lean
def lean_settings(args: argparse.Namespace) -> Any:
    """The PPO options of ``args`` as :class:`ppo.PPOSettings`."""
    from ppo import PPOSettings

    names = [name for name in PPOSettings.__dataclass_fields__ if name != "net"]
    return PPOSettings(**{name: getattr(args, name) for name in names}, net=tuple(args.net))


class LeanLearner:
    """:class:`ppo.LeanPPO` over an :class:`ppo.EnvMix` of the run's configs (``members``:
    the one config, or ``--suite``'s mixture), with SB3's options, losses and logger keys."""

    def __init__(
        self, args: argparse.Namespace, members: list[tuple[str, CoopSearchConfig]]
    ) -> None:
        self.args = args
        self.members = members
        self.slots = args.num_envs * sum(c.n_agents for _, c in members)
        #: ``--imitate``: the demonstrations, the fit's seconds and losses.
        self.imitation: dict[str, Any] = {}
        self.model: Any = None

    def setup(self, out: Path, resume: Path | None) -> None:
        """The environments (one per member) and the learner: new (from ``--init-from`` or
        cloned from IDC where asked), or loaded from the checkpoint ``resume``."""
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
            if args.init_from is not None and resume is None:
                self.model.init_actor(load_weights(args.init_from), args.gate_bias)
        except (ValueError, OSError) as exc:
            raise TrainError(f"{exc}") from None
        if args.imitate and resume is None:
            self.imitation = self._imitate()
        if resume is not None:
            state = torch.load(
                resume / "learner.pt", map_location=self.model.device, weights_only=False
            )
            self.model.load_state_dict(state)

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

    @property
    def num_timesteps(self) -> int:
        return int(self.model.num_timesteps)

    @property
    def logger(self) -> Any:
        return self.model.logger

    def restart(self, seed: int, reset_stats: bool) -> None:
        """Every training sub-environment at a fresh episode, the first seeded ``seed``."""
        self.model.reset(seed, reset_stats)

    def learn(self, total: int, hooks: Hooks) -> None:
        """Rollouts and updates up to ``total``, calling ``hooks`` as the SB3 run does."""
        rollout = self.model.slots * self.args.n_steps
        while self.model.num_timesteps < total:
            hooks.on_rollout_start()
            if hooks.stopped:
                return
            returns, episodes = self.model.collect()
            hooks.add_steps(returns, episodes, rollout)
            hooks.on_rollout_end()
            rate = self.args.learning_rate
            if self.args.anneal_lr:  # SB3's linear schedule: the fraction of steps left
                rate *= 1.0 - self.model.num_timesteps / total
            warming = self.model.num_timesteps <= self.args.critic_warmup * rollout
            self.model.update(rate, critic_only=warming)

    def export(self, metadata: dict[str, Any]) -> LearnedWeights:
        return self.model.export(metadata)

    def save(self, folder: Path) -> None:
        import torch

        torch.save(self.model.state_dict(), folder / "learner.pt")

    def breakdown(self) -> str | None:
        """Where this session's time went: env, inference and update."""
        parts = self.model.timings
        return (
            "lean PPO, this session: env (stepping, features, normalisation) "
            f"{parts['env_s']:.1f} s, inference {parts['inference_s']:.1f} s, update "
            f"{parts['update_s']:.1f} s, on {self.model.device}"
        )
