"""A lean parameter-sharing PPO in plain PyTorch over the vector env's own arrays.

The same algorithm as Stable-Baselines3's ``PPO`` with ``MlpPolicy`` (the reference trainer of
``baselines/train.py``), written as one loop over preallocated tensors instead of SB3's
per-slot Python objects:

1. **Rollout.** Every agent of every sub-environment is one slot; one actor and one critic
   (separate MLPs, orthogonally initialised as SB3 does) act for all of them. Each step runs
   the actor once on the ``(slots, input_dim)`` batch, samples a diagonal Gaussian with a
   state-independent log standard deviation, steps the vector env (same-step autoreset, no
   copies) with the actions clipped to ``[-1, 1]``, appends
   :func:`coopsearch_env.learned.egocentric_features` if asked, and normalises observations
   and rewards exactly as SB3's ``VecNormalize`` does (running mean and variance in float64,
   clipped to +-10; rewards over the spread of a discounted running return). A slot whose
   episode was cut by the time limit gets ``gamma * V(last observation)`` added to its reward,
   as SB3 does for ``TimeLimit.truncated``. The rollout is float32 numpy end to end: the
   actor's mean comes from the core's MLP (``_core.LearnedActor``, the actor's weights
   exported once per rollout), the log-probabilities in closed form, and the critic's values
   (every step's, the bootstraps', the one after the rollout) in one pass at the update, as
   the networks do not change in between; the same numbers as both networks in torch on
   every step, to float32 rounding (``tests/test_ppo.py``).
2. **Advantages.** GAE(gamma, lambda) backwards over the rollout (:func:`gae`).
3. **Update.** ``n_epochs`` passes over the rollout in shuffled minibatches: the clipped
   surrogate (:func:`ppo_loss`) with per-minibatch advantage normalisation, the value MSE and
   the entropy bonus, one Adam (eps 1e-5) over all parameters, gradients clipped to
   ``max_grad_norm``, early stop at ``1.5 * target_kl`` as SB3 does.

The trained actor exports to the numpy format of :mod:`coopsearch_env.learned`
(:meth:`LeanPPO.export`). The learner updates on the GPU when torch sees one (the networks
live there, each rollout's arrays move there for its update; the rollout stays on the CPU),
else on the CPU with the update's ``torch.set_num_threads`` left to the caller (the
rollout's few torch calls run on one thread: the env's Rust threads have the cores then).

Everything random (initial weights, action noise, minibatch order) comes from ``seed``, so
on the CPU two runs with the same seed, the same thread count and the same environment seeds
give the same weights bit for bit.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from gymnasium.vector import AutoresetMode
from torch import nn

from coopsearch_env import _core
from coopsearch_env.learned import LearnedWeights, ObsLayout, egocentric_features
from coopsearch_env.vector import CoopSearchVectorEnv

__all__ = [
    "EnvMix",
    "LeanPPO",
    "MixStep",
    "PPOSettings",
    "RunningMeanStd",
    "gae",
    "policy_loss",
    "ppo_loss",
    "value_loss",
]

_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)
#: The rollout's actor head runs in the core divided by this power of two, and its output is
#: multiplied back: exact in float32, and far inside the core's clip to [-1, 1] for any mean
#: a Gaussian policy over actions in [-1, 1] learns.
_HEAD_SCALE = 2.0**16
#: Rows of one block of the critic's pass over a whole rollout.
_VALUE_BLOCK = 4096


@dataclass(frozen=True)
class PPOSettings:
    """PPO's hyperparameters (``baselines/train.py``'s options of the same names)."""

    n_steps: int = 200
    batch_size: int = 6400
    n_epochs: int = 4
    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.001
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    target_kl: float | None = None
    log_std_init: float = -0.5
    #: Hybrid only: the planner flag's initial log standard deviation (``None``: as the
    #: controls'), so that the gate explores while the controls it hands over stay near the
    #: deterministic actor's.
    gate_log_std: float | None = None
    #: Hybrid only: train the gate alone. The actor's hidden layers, the control rows of its
    #: head and their log std get no gradient, so the controls stay those the actor started
    #: from (``init_actor``) and the planner flag is read out of its features.
    freeze_controls: bool = False
    net: tuple[int, ...] = (128, 128)
    activation: str = "tanh"
    normalize_obs: bool = False
    normalize_reward: bool = True
    features: str = "none"
    #: Hybrid only: subtracted from the learner's reward of every agent-step whose planner
    #: flag is set (the env's reward, which never depends on it, is what the logs show).
    plan_cost: float = 0.0


# ------------------------------------------------------------------------------ statistics
class RunningMeanStd:
    """Running mean and variance over batches (Chan et al.'s parallel update), as SB3's."""

    def __init__(self, shape: tuple[int, ...] = ()) -> None:
        self.mean = np.zeros(shape, dtype=np.float64)
        self.var = np.ones(shape, dtype=np.float64)
        self.count = 1e-4

    def update(self, batch: np.ndarray) -> None:
        batch_mean = np.mean(batch, axis=0, dtype=np.float64)
        batch_var = np.var(batch, axis=0, dtype=np.float64)
        n = batch.shape[0]
        delta = batch_mean - self.mean
        total = self.count + n
        self.mean = self.mean + delta * n / total
        m2 = self.var * self.count + batch_var * n + np.square(delta) * self.count * n / total
        self.var = m2 / total
        self.count = total

    def state(self) -> dict[str, Any]:
        return {"mean": self.mean.copy(), "var": self.var.copy(), "count": self.count}

    def load(self, state: dict[str, Any]) -> None:
        self.mean, self.var = state["mean"].copy(), state["var"].copy()
        self.count = float(state["count"])


# ------------------------------------------------------------------------------ the maths
def gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    episode_starts: torch.Tensor,
    last_values: torch.Tensor,
    last_dones: torch.Tensor,
    gamma: float,
    lam: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimates and returns over a rollout of ``T`` steps.

    ``rewards``, ``values``, ``episode_starts`` are ``(T, slots)``: ``episode_starts[t]`` is
    1 where the observation of step ``t`` begins an episode; ``last_values`` and
    ``last_dones`` are the value of the observation after the last step and whether that
    observation begins an episode. Returns ``(advantages, returns = advantages + values)``.
    """
    steps = rewards.shape[0]
    advantages = torch.zeros_like(rewards)
    running = torch.zeros_like(last_values)
    for t in reversed(range(steps)):
        if t == steps - 1:
            live, next_values = 1.0 - last_dones, last_values
        else:
            live, next_values = 1.0 - episode_starts[t + 1], values[t + 1]
        delta = rewards[t] + gamma * next_values * live - values[t]
        running = delta + gamma * lam * live * running
        advantages[t] = running
    return advantages, advantages + values


def policy_loss(
    log_prob: torch.Tensor,
    old_log_prob: torch.Tensor,
    advantages: torch.Tensor,
    entropy: torch.Tensor,
    clip_range: float,
    ent_coef: float,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The actor's part of :func:`ppo_loss`: the clipped surrogate on the minibatch-normalised
    advantages minus ``ent_coef`` times the mean entropy, and its parts (``policy``,
    ``entropy``: minus the mean entropy, as SB3 logs it; ``approx_kl``; ``clip_fraction``)."""
    if advantages.numel() > 1:
        advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
    log_ratio = log_prob - old_log_prob
    ratio = torch.exp(log_ratio)
    surrogate = torch.min(
        advantages * ratio, advantages * torch.clamp(ratio, 1.0 - clip_range, 1.0 + clip_range)
    )
    policy = -surrogate.mean()
    entropy_loss = -entropy.mean()
    with torch.no_grad():
        parts = {
            "policy": policy.detach(),
            "entropy": entropy_loss.detach(),
            "approx_kl": torch.mean((ratio - 1.0) - log_ratio),
            "clip_fraction": torch.mean((torch.abs(ratio - 1.0) > clip_range).float()),
        }
    return policy + ent_coef * entropy_loss, parts


def value_loss(values: torch.Tensor, returns: torch.Tensor) -> torch.Tensor:
    """The critic's part of :func:`ppo_loss` (before ``vf_coef``): the value MSE."""
    return torch.mean(torch.square(returns - values))


def ppo_loss(
    log_prob: torch.Tensor,
    old_log_prob: torch.Tensor,
    advantages: torch.Tensor,
    values: torch.Tensor,
    returns: torch.Tensor,
    entropy: torch.Tensor,
    clip_range: float,
    ent_coef: float,
    vf_coef: float,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """PPO's loss on one minibatch: the clipped surrogate on the minibatch-normalised
    advantages, ``vf_coef`` times the value MSE, minus ``ent_coef`` times the mean entropy.
    Returns the loss and its parts (``policy``, ``value``, ``entropy``: minus the mean
    entropy, as SB3 logs it; ``approx_kl``; ``clip_fraction``). The actor's parameters get
    their gradient from :func:`policy_loss` alone and the critic's from :func:`value_loss`
    alone, which is how :meth:`LeanPPO.update` computes them, one beside the other."""
    actor, parts = policy_loss(log_prob, old_log_prob, advantages, entropy, clip_range, ent_coef)
    value = value_loss(values, returns)
    parts["value"] = value.detach()
    return actor + vf_coef * value, parts


def _mlp(sizes: list[int], activation: type[nn.Module], gain: float) -> nn.Sequential:
    layers: list[nn.Module] = []
    for k in range(len(sizes) - 1):
        linear = nn.Linear(sizes[k], sizes[k + 1])
        nn.init.orthogonal_(linear.weight, gain=gain)
        nn.init.zeros_(linear.bias)
        layers += [linear, activation()]
    return nn.Sequential(*layers)


class ActorCritic(nn.Module):
    """SB3's ``MlpPolicy`` with separate actor and critic: hidden layers with gain sqrt(2),
    the action head with gain 0.01, the value head with gain 1, zero biases."""

    def __init__(
        self, input_dim: int, action_dim: int, net: tuple[int, ...], activation: str, log_std: float
    ) -> None:
        super().__init__()
        act = {"tanh": nn.Tanh, "relu": nn.ReLU}[activation]
        sizes = [input_dim, *net]
        self.actor = _mlp(sizes, act, math.sqrt(2.0))
        self.action_head = nn.Linear(sizes[-1], action_dim)
        self.critic = _mlp(sizes, act, math.sqrt(2.0))
        self.value_head = nn.Linear(sizes[-1], 1)
        for head, gain in ((self.action_head, 0.01), (self.value_head, 1.0)):
            nn.init.orthogonal_(head.weight, gain=gain)
            nn.init.zeros_(head.bias)
        self.log_std = nn.Parameter(torch.full((action_dim,), float(log_std)))

    def mean(self, x: torch.Tensor) -> torch.Tensor:
        out: torch.Tensor = self.action_head(self.actor(x))
        return out

    def value(self, x: torch.Tensor) -> torch.Tensor:
        out: torch.Tensor = self.value_head(self.critic(x))
        return out.squeeze(-1)

    def log_prob(self, actions: torch.Tensor, mean: torch.Tensor) -> torch.Tensor:
        z = (actions - mean) * torch.exp(-self.log_std)
        return (-0.5 * z * z - self.log_std - _LOG_SQRT_2PI).sum(-1)

    def entropy(self) -> torch.Tensor:
        return (0.5 + _LOG_SQRT_2PI + self.log_std).sum()


# ------------------------------------------------------------------------------ the envs
@dataclass
class MixStep:
    """One step of every slot of an :class:`EnvMix`: ``obs`` ``(slots, obs_dim)``, ``rewards``,
    ``terminated``, ``truncated`` ``(slots,)``; of the sub-environments whose episode ended,
    the slots of their agents (``finished_slots``) and their metrics (``episodes``); of the
    slots cut by the time limit, their indices and last observations (``cut_slots``,
    ``cut_obs``)."""

    obs: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    finished_slots: np.ndarray
    episodes: list[dict[str, float]]
    cut_slots: np.ndarray
    cut_obs: np.ndarray


class EnvMix:
    """Vector envs of several configs (presets, team sizes, noise levels) stepped as one batch
    of agent slots: env 0's agents first, then env 1's, and so on.

    Every env must give observations of one layout (area, grid, neighbour slots, targets,
    optional parts) and take actions of one width, so that one shared network acts for all
    of them; team sizes may differ. Sub-environment ``j`` of the mix (counting across the envs
    in order) is seeded ``seed + j`` at :meth:`reset`, as one vector env seeds its own.

    With ``shield`` every action passes the core's safety filter before the env steps (as
    ``LearnedPolicy(..., shield=True)`` acts): to the learner the filter is part of the env.
    """

    def __init__(
        self, envs: CoopSearchVectorEnv | list[CoopSearchVectorEnv], shield: bool = False
    ) -> None:
        self.envs = [envs] if isinstance(envs, CoopSearchVectorEnv) else list(envs)
        self.shields = [_core.Shield() for _ in self.envs] if shield else None
        if not self.envs:
            raise ValueError("an EnvMix needs at least one vector env")
        for env in self.envs:
            if env.autoreset_mode != AutoresetMode.SAME_STEP or env.copy:
                raise ValueError(
                    "LeanPPO needs a vector env with autoreset_mode='same_step', copy=False"
                )
            if env.config.action_mode not in ("control", "hybrid"):
                raise ValueError(
                    f"LeanPPO trains continuous actions; action_mode "
                    f"{env.config.action_mode!r} is not one of 'control', 'hybrid'"
                )
        first = self.envs[0]
        self.layout = ObsLayout.from_config(first.config)
        self.obs_dim = first.obs_dim
        shape = first.single_action_space.shape
        assert shape is not None  # a Box: control or hybrid
        self.action_dim = int(shape[0])
        for k, env in enumerate(self.envs[1:], start=1):
            layout = ObsLayout.from_config(env.config)
            if layout != self.layout or env.single_action_space.shape != shape:
                raise ValueError(
                    f"env {k} of the mix observes {layout} with actions "
                    f"{env.single_action_space.shape}; env 0 observes {self.layout} with "
                    f"actions {shape}: one network needs one layout"
                )
        self.num_envs = sum(env.num_envs for env in self.envs)
        counts = [env.num_envs * env.n_agents for env in self.envs]
        self.slots = sum(counts)
        self.slot_starts = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)

    def reset(self, seed: int) -> np.ndarray:
        """Every sub-environment at a fresh episode; the observations ``(slots, obs_dim)``."""
        parts, first = [], seed
        for env in self.envs:
            obs, _ = env.reset(seed=first)
            parts.append(obs.reshape(-1, self.obs_dim))
            first += env.num_envs
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    def step(self, actions: np.ndarray) -> MixStep:
        """Steps every env with its rows of ``actions`` ``(slots, action_dim)``."""
        obs, rewards, terminated, truncated = [], [], [], []
        finished, episodes, cut, cut_obs = [], [], [], []
        for k, (env, start, stop) in enumerate(
            zip(self.envs, self.slot_starts[:-1], self.slot_starts[1:], strict=True)
        ):
            e, n = env.num_envs, env.n_agents
            part = actions[start:stop].reshape(e, n, -1)
            if self.shields is not None:
                part = np.ascontiguousarray(part, dtype=np.float32)
                part = self.shields[k].filter_vector(env.core, part)
            o, r, te, tr, info = env.step(part)
            obs.append(o.reshape(-1, self.obs_dim))
            rewards.append(r.reshape(-1))
            terminated.append(te.reshape(-1))
            truncated.append(tr.reshape(-1))
            ended = np.flatnonzero(info["_episode"])
            if len(ended):
                here = np.flatnonzero((tr & ~te).reshape(-1))
                if len(here):
                    cut.append(start + here)
                    cut_obs.append(info["final_obs"].reshape(e * n, -1)[here])
                for k in ended:
                    episodes.append({m: float(v[k]) for m, v in info["episode"].items()})
                finished.append(start + (ended[:, None] * n + np.arange(n)).reshape(-1))

        def joined(parts: list[np.ndarray], dtype: Any, width: int | None = None) -> np.ndarray:
            if parts:
                return parts[0] if len(parts) == 1 else np.concatenate(parts)
            return np.empty((0,) if width is None else (0, width), dtype=dtype)

        return MixStep(
            obs=joined(obs, np.float32, self.obs_dim),
            rewards=joined(rewards, np.float32),
            terminated=joined(terminated, bool),
            truncated=joined(truncated, bool),
            finished_slots=joined(finished, np.int64),
            episodes=episodes,
            cut_slots=joined(cut, np.int64),
            cut_obs=joined(cut_obs, np.float32, self.obs_dim),
        )

    def close(self) -> None:
        for env in self.envs:
            env.close()


# ------------------------------------------------------------------------------ the learner
class _Log:
    """The last update's figures under SB3's logger keys (``train/...``)."""

    def __init__(self) -> None:
        self.name_to_value: dict[str, float] = {}

    def record(self, key: str, value: float) -> None:
        self.name_to_value[key] = float(value)


@contextmanager
def _torch_threads(count: int) -> Iterator[None]:
    """torch's intra-op threads set to ``count`` within, as they were after."""
    before = torch.get_num_threads()
    if before != count:
        torch.set_num_threads(count)
    try:
        yield
    finally:
        if before != count:
            torch.set_num_threads(before)


class LeanPPO:
    """PPO over one :class:`CoopSearchVectorEnv` (``autoreset_mode="same_step"``) or an
    :class:`EnvMix` of several.

    Call :meth:`reset` with the sub-environments' first seed, then alternate :meth:`collect`
    (one rollout of ``n_steps`` per slot) and :meth:`update`. ``num_timesteps`` counts
    agent-steps; ``timings`` the seconds spent stepping the env (``env_s``, the features and
    the normalisation included), in the networks' rollout passes (``inference_s``: the
    actor's at every step, the critic's over each rollout as its update starts) and in the
    updates (``update_s``).
    """

    def __init__(
        self,
        env: CoopSearchVectorEnv | EnvMix,
        settings: PPOSettings,
        seed: int,
        device: str | None = None,
    ) -> None:
        self.env = env if isinstance(env, EnvMix) else EnvMix(env)
        self.s = settings
        self.device = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
        self.layout = self.env.layout
        self.slots = self.env.slots
        self.obs_dim = self.env.obs_dim
        extra = self.layout.extra_dim if settings.features == "egocentric" else 0
        self.input_dim = self.obs_dim + extra
        self.action_dim = self.env.action_dim
        rollout = self.slots * settings.n_steps
        if rollout % settings.batch_size:
            raise ValueError(
                f"batch_size {settings.batch_size} must divide the rollout of {rollout} "
                "agent-steps (slots x n_steps)"
            )
        torch.manual_seed(seed)  # the initial weights
        self.net = ActorCritic(
            self.input_dim,
            self.action_dim,
            settings.net,
            settings.activation,
            settings.log_std_init,
        ).to(self.device)
        if settings.gate_log_std is not None and self.action_dim == 3:
            with torch.no_grad():
                self.net.log_std[2] = settings.gate_log_std
        # one fused kernel on the CPU (Adam's step to float32 rounding, 0.4 against 1.0 ms
        # of the foreach steps per minibatch); foreach, the same bits as the per-parameter
        # loop in fewer calls, on a GPU
        fused = {"fused": True} if self.device.type == "cpu" else {"foreach": True}
        self.optimizer = torch.optim.Adam(
            self.net.parameters(), lr=settings.learning_rate, eps=1e-5, **fused
        )
        self.noise = torch.Generator()  # the action noise, drawn on the CPU
        self.noise.manual_seed(seed + 1)
        self.rng = np.random.default_rng(seed)  # minibatch order
        self.obs_rms = RunningMeanStd((self.input_dim,))
        self.ret_rms = RunningMeanStd(())
        self.discounted = np.zeros(self.slots, dtype=np.float64)
        self.num_timesteps = 0
        self.logger = _Log()
        self.timings = {"env_s": 0.0, "inference_s": 0.0, "update_s": 0.0}
        t, n, d, a = settings.n_steps, self.slots, self.input_dim, self.action_dim
        # The rollout lives in float32 numpy arrays (the env's, the core actor's and the
        # normalisation's) that torch reads without a copy: row t of the inputs and of the
        # episode starts is step t's, row n_steps the observation after the rollout (the
        # last value's), which becomes row 0 of the next rollout.
        self._inputs_np = np.zeros((t + 1, n, d), dtype=np.float32)
        self._starts_np = np.ones((t + 1, n), dtype=np.float32)
        self._actions_np = np.zeros((t, n, a), dtype=np.float32)
        self._log_prob_np = np.zeros((t, n), dtype=np.float32)
        self._rewards_np = np.zeros((t, n), dtype=np.float32)
        self._row = 0  # the row of the current observation's input
        self.buf_obs = torch.from_numpy(self._inputs_np[:t])
        self.buf_starts = torch.from_numpy(self._starts_np[:t])
        self.buf_actions = torch.from_numpy(self._actions_np)
        self.buf_log_prob = torch.from_numpy(self._log_prob_np)
        self.buf_rewards = torch.from_numpy(self._rewards_np)
        self.buf_values = torch.zeros((t, n))
        self._last_values = torch.zeros(n)
        # the slots cut by the time limit: (step, slots, inputs of the last observation),
        # bootstrapped from the critic in one pass at the update
        self._cuts: list[tuple[int, np.ndarray, np.ndarray]] = []
        self._valued = True  # the values of the last rollout are in buf_values
        self._returns = np.zeros(self.slots, dtype=np.float64)  # raw, for the logs
        self._act = np.empty((n, a), dtype=np.float32)
        self._noise = torch.empty((n, a))
        self._noise_np = self._noise.numpy()
        self._beside = ThreadPoolExecutor(1, thread_name_prefix="lean-ppo-critic")

    # -------------------------------------------------------------------- observations
    def _inputs(self, obs: np.ndarray, update: bool, out: np.ndarray | None = None) -> np.ndarray:
        """:meth:`inputs` as a float32 array, written into ``out`` if given."""
        x = obs.reshape(-1, self.obs_dim)
        if out is None:
            out = np.empty((len(x), self.input_dim), dtype=np.float32)
        if self.s.features == "egocentric":
            features = egocentric_features(x, self.layout)
            if not self.s.normalize_obs:
                out[:, : self.obs_dim] = x
                out[:, self.obs_dim :] = features
                return out
            x = np.concatenate([x, features], axis=1)
        if self.s.normalize_obs:
            if update:
                self.obs_rms.update(x)
            out[...] = np.clip(
                (x - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + 1e-8), -10.0, 10.0
            )
        else:
            out[...] = x
        return out

    def inputs(self, obs: np.ndarray, update: bool) -> torch.Tensor:
        """The network's input for raw observations ``(..., obs_dim)``: features appended,
        then (with ``normalize_obs``) the running statistics updated if ``update`` and
        applied, in float64 as SB3's ``VecNormalize``."""
        return torch.from_numpy(self._inputs(obs, update)).to(self.device)

    def reset(self, seed: int, update_stats: bool = True) -> None:
        """Every sub-environment at a fresh episode (sub-environment ``i`` seeded ``seed + i``);
        the discounted return of the reward normalisation restarts as ``VecNormalize.reset``
        does (``update_stats=False``: the observation statistics are left as they are, for a
        resumed run whose statistics were saved after this very reset)."""
        self._value_rollout()  # a rollout not yet updated from keeps its values
        obs = self.env.reset(seed)
        self._row = 0
        self._inputs(obs, update=update_stats, out=self._inputs_np[0])
        self._starts_np[0] = 1.0
        self.discounted[:] = 0.0
        self._returns[:] = 0.0

    # -------------------------------------------------------------------- rollout
    def _in_core(self, hidden: nn.Sequential, head: nn.Linear) -> _core.LearnedActor | None:
        """A network's current weights (``hidden`` layers, then ``head``) in the core's MLP
        (one fixed summation order, AVX2, the rows shared among rayon's threads), its head
        divided by :data:`_HEAD_SCALE` (a power of two: exact) so that the core's clip to
        ``[-1, 1]`` leaves the outputs alone; ``None`` where the core refuses the weights
        (beyond its limits), and torch runs the network."""
        linears = [m for m in hidden if isinstance(m, nn.Linear)] + [head]
        weights = [m.weight.detach().cpu().numpy().astype(np.float32) for m in linears]
        biases = [m.bias.detach().cpu().numpy().astype(np.float32) for m in linears]
        weights[-1] = weights[-1] / np.float32(_HEAD_SCALE)
        biases[-1] = biases[-1] / np.float32(_HEAD_SCALE)
        activations = [self.s.activation] * (len(linears) - 1) + ["identity"]
        try:
            return _core.LearnedActor(weights, biases, activations)
        except ValueError:
            return None

    @staticmethod
    def _core_outputs(network: _core.LearnedActor | None, x: np.ndarray) -> np.ndarray | None:
        """The core network's outputs of the rows ``x`` scaled back, or ``None`` where it has
        none or one of them reaches the scaled head's limit (torch computes those)."""
        if network is None:
            return None
        out = network.forward(x)
        if not float(np.max(np.abs(out), initial=0.0)) < 1.0:
            return None
        out *= np.float32(_HEAD_SCALE)
        return out

    def _mean(self, actor: _core.LearnedActor | None, x: np.ndarray) -> np.ndarray:
        """The Gaussian's mean ``(slots, action_dim)`` of the inputs ``x``, in the core."""
        mean = self._core_outputs(actor, x)
        if mean is not None:
            return mean
        with torch.no_grad():
            return self.net.mean(torch.from_numpy(x).to(self.device)).cpu().numpy()

    def collect(self) -> tuple[list[float], list[dict[str, float]]]:
        """One rollout of ``n_steps`` steps of every slot into the buffers; returns the
        finished episodes: each agent's return, and each sub-environment's metrics.

        The actor's mean comes from the core's MLP (the same network as torch's to float32
        rounding), the noise from torch's generator, the log-probabilities in closed form;
        the critic's values wait for :meth:`update`, which computes them for the whole
        rollout in one pass (the networks do not change in between)."""
        returns: list[float] = []
        metrics: list[dict[str, float]] = []
        self._value_rollout()
        start = time.perf_counter()
        if self._row:  # the last rollout's next observation starts this one
            self._inputs_np[0] = self._inputs_np[self._row]
            self._starts_np[0] = self._starts_np[self._row]
        actor = self._in_core(self.net.actor, self.net.action_head)
        log_std = self.net.log_std.detach().cpu().numpy().astype(np.float32)
        std = np.exp(log_std)
        inv_std = np.exp(-log_std)
        log_norm = log_std + np.float32(_LOG_SQRT_2PI)
        self._cuts = []
        self._valued = False
        with _torch_threads(1):  # the env's Rust threads have the cores
            self._steps(actor, std, inv_std, log_norm, returns, metrics, start)
        self._row = self.s.n_steps
        return returns, metrics

    def _steps(
        self,
        actor: _core.LearnedActor | None,
        std: np.ndarray,
        inv_std: np.ndarray,
        log_norm: np.ndarray,
        returns: list[float],
        metrics: list[dict[str, float]],
        start: float,
    ) -> None:
        """The steps of :meth:`collect`, their episodes appended to ``returns`` and
        ``metrics``; ``start``: when the rollout's inference began."""
        env, s, clock = self.env, self.s, time.perf_counter
        inputs, starts = self._inputs_np, self._starts_np
        for t in range(s.n_steps):
            x = inputs[t]
            mean = self._mean(actor, x)
            torch.randn(self._noise.shape, generator=self.noise, out=self._noise)
            actions = self._actions_np[t]
            np.multiply(std, self._noise_np, out=actions)
            actions += mean
            z = (actions - mean) * inv_std
            np.sum(-0.5 * z * z - log_norm, axis=1, out=self._log_prob_np[t])
            np.clip(actions, -1.0, 1.0, out=self._act)
            middle = clock()
            self.timings["inference_s"] += middle - start
            step = env.step(self._act)
            raw = step.rewards.astype(np.float64)
            done = step.terminated | step.truncated
            self._inputs(step.obs, update=True, out=inputs[t + 1])
            starts[t + 1] = done
            learned = raw
            if s.plan_cost and self.action_dim == 3:
                learned = raw - s.plan_cost * (self._act[:, 2] > 0.0)
            if s.normalize_reward:
                self.discounted = self.discounted * s.gamma + learned
                self.ret_rms.update(self.discounted)
                scaled = np.clip(learned / np.sqrt(self.ret_rms.var + 1e-8), -10.0, 10.0)
                self.discounted[done] = 0.0
            else:
                scaled = learned
            self._rewards_np[t] = scaled
            self._returns += raw
            if len(step.finished_slots):
                metrics.extend(step.episodes)
                returns.extend(self._returns[step.finished_slots].tolist())
                self._returns[step.finished_slots] = 0.0
            self.num_timesteps += self.slots
            start = clock()
            self.timings["env_s"] += start - middle
            if len(step.cut_slots):  # bootstrapped from the last observation at the update
                self._cuts.append((t, step.cut_slots, self._inputs(step.cut_obs, update=False)))
        self.timings["inference_s"] += clock() - start

    def _values(self, x: np.ndarray, critic: _core.LearnedActor | None) -> torch.Tensor:
        """The critic's values of the rows ``x``: in the core on the CPU (``critic``), else
        in torch, in blocks that stay in the cache."""
        values = self._core_outputs(critic, x)
        if values is not None:
            return torch.from_numpy(values[:, 0])
        out = torch.empty(len(x))
        with torch.no_grad():
            for first in range(0, len(x), _VALUE_BLOCK):
                rows = torch.from_numpy(x[first : first + _VALUE_BLOCK]).to(self.device)
                out[first : first + _VALUE_BLOCK] = self.net.value(rows).cpu()
        return out

    def _value_rollout(self) -> None:
        """The critic's values of the last rollout (every step's and the one after it) in
        one pass, and the bootstrap of the slots cut by the time limit (SB3's: the reward
        plus ``gamma`` times the value of the last observation); once per rollout."""
        if self._valued:
            return
        start = time.perf_counter()
        t, n = self.s.n_steps, self.slots
        critic = None
        if self.device.type == "cpu":
            critic = self._in_core(self.net.critic, self.net.value_head)
        values = self._values(self._inputs_np.reshape((t + 1) * n, -1), critic)
        self.buf_values = values[: t * n].reshape(t, n)
        self._last_values = values[t * n :]
        if self._cuts:
            tails = self._values(np.concatenate([c[2] for c in self._cuts]), critic)
            steps = np.concatenate([np.full(len(c[1]), c[0]) for c in self._cuts])
            slots = np.concatenate([c[1] for c in self._cuts])
            self.buf_rewards[torch.from_numpy(steps), torch.from_numpy(slots)] += (
                self.s.gamma * tails
            )
        self._cuts = []
        self._valued = True
        self.timings["inference_s"] += time.perf_counter() - start

    # -------------------------------------------------------------------- update
    def update(
        self, learning_rate: float | None = None, critic_only: bool = False
    ) -> dict[str, float]:
        """``n_epochs`` of minibatch updates on the last rollout; returns the losses (the
        means over the minibatches, as SB3 logs them) and records them in ``logger``.
        ``critic_only``: the loss is the value term alone (the actor and its standard
        deviation get no gradient), to fit a new critic to an actor that starts trained."""
        self._value_rollout()
        start = time.perf_counter()
        s, net, device = self.s, self.net, self.device
        for group in self.optimizer.param_groups:
            group["lr"] = s.learning_rate if learning_rate is None else learning_rate
        values = self.buf_values.to(device)
        advantages, returns = gae(
            self.buf_rewards.to(device),
            values,
            self.buf_starts.to(device),
            self._last_values.to(device),
            torch.from_numpy(self._starts_np[s.n_steps]).to(device),
            s.gamma,
            s.gae_lambda,
        )
        size = values.numel()
        obs = self.buf_obs.to(device).reshape(size, -1)
        actions = self.buf_actions.to(device).reshape(size, -1)
        old_log_prob = self.buf_log_prob.to(device).reshape(size)
        advantages, returns = advantages.reshape(size), returns.reshape(size)
        x_buffer = torch.empty((s.batch_size, obs.shape[1]), device=device)
        sums: dict[str, list[torch.Tensor]] = {}
        stop = False

        def critic_step(x: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
            value = value_loss(net.value(x), target)
            (s.vf_coef * value).backward()  # type: ignore[no-untyped-call]
            return value.detach()

        # The two networks share no parameter, so each gets its gradient from its own part of
        # the loss: the critic's on a second thread while this one does the actor's (with
        # torch on one thread; the same gradients, bit for bit, as one backward pass).
        beside = self._beside if torch.get_num_threads() == 1 else None
        for _ in range(s.n_epochs):
            order = torch.from_numpy(self.rng.permutation(size)).to(device)
            for first in range(0, size, s.batch_size):
                idx = order[first : first + s.batch_size]
                x = torch.index_select(obs, 0, idx, out=x_buffer[: len(idx)])  # no allocation
                self.optimizer.zero_grad(set_to_none=True)
                target = returns[idx]
                critic = beside.submit(critic_step, x, target) if beside else None
                actor, parts = policy_loss(
                    net.log_prob(actions[idx], net.mean(x)),
                    old_log_prob[idx],
                    advantages[idx],
                    net.entropy(),
                    s.clip_range,
                    s.ent_coef,
                )
                early = s.target_kl is not None and float(parts["approx_kl"]) > 1.5 * s.target_kl
                if not early and not critic_only:
                    actor.backward()  # type: ignore[no-untyped-call]
                parts["value"] = critic.result() if critic else critic_step(x, target)
                if early:  # the gradients are left unused
                    sums.setdefault("approx_kl", []).append(parts["approx_kl"])
                    stop = True
                    break
                if s.freeze_controls:
                    self._keep_controls()
                nn.utils.clip_grad_norm_(net.parameters(), s.max_grad_norm, foreach=True)
                self.optimizer.step()
                for key, value in parts.items():
                    sums.setdefault(key, []).append(value)
            if stop:
                break
        flat_values = self.buf_values.to(device).reshape(size)
        spread = torch.var(returns)
        explained = (
            float("nan") if spread == 0 else float(1 - torch.var(returns - flat_values) / spread)
        )
        out = {key: float(torch.stack(v).mean()) for key, v in sums.items()}
        out["explained_variance"] = explained
        out["std"] = float(torch.exp(net.log_std.detach()).mean())
        keys = {"policy": "policy_gradient_loss", "value": "value_loss", "entropy": "entropy_loss"}
        for key, figure in out.items():
            self.logger.record(f"train/{keys.get(key, key)}", figure)
        self.timings["update_s"] += time.perf_counter() - start
        return out

    def _keep_controls(self) -> None:
        """Drops the gradients that would move the controls (``freeze_controls``): Adam's
        step for a parameter whose gradients are all zero is zero."""
        for param in self.net.actor.parameters():
            param.grad = None
        head, log_std = self.net.action_head, self.net.log_std
        for grad in (head.weight.grad, head.bias.grad, log_std.grad):
            if grad is not None:
                grad[:2] = 0.0

    def init_actor(self, weights: LearnedWeights, gate_bias: float = 0.0) -> None:
        """Start the actor from an exported one with the same hidden layers, features and
        observation normalisation. A control actor (2 outputs) starts a hybrid one (3): its
        outputs become the controls, and the planner flag starts at ``gate_bias`` whatever
        the observation (weights 0), so the gate is learned from there."""
        if weights.features != self.s.features:
            raise ValueError(
                f"--init-from: the actor takes features {weights.features!r}; this run "
                f"{self.s.features!r}"
            )
        linears = [m for m in self.net.actor if isinstance(m, nn.Linear)] + [self.net.action_head]
        shapes = [tuple(w.shape) for w in weights.weights]
        wanted = [tuple(m.weight.shape) for m in linears]
        head_ok = shapes[-1:] and shapes[-1][1] == wanted[-1][1] and shapes[-1][0] <= wanted[-1][0]
        if len(shapes) != len(wanted) or shapes[:-1] != wanted[:-1] or not head_ok:
            raise ValueError(
                f"--init-from: the actor's layers are {shapes}; this run's are {wanted} "
                "(the same hidden layers and input, at most as many outputs)"
            )
        hidden = set(weights.activations[:-1])
        if hidden != {self.s.activation}:
            raise ValueError(
                f"--init-from: the actor's activations are {list(weights.activations)}; this "
                f"run uses {self.s.activation!r}"
            )
        if (weights.obs_mean is not None) != self.s.normalize_obs:
            raise ValueError(
                "--init-from: the actor's observation normalisation must match --normalize-obs"
            )
        with torch.no_grad():
            for layer, w, b in zip(linears, weights.weights, weights.biases, strict=True):
                rows = w.shape[0]
                layer.weight[:rows] = torch.from_numpy(np.asarray(w)).to(self.device)
                layer.bias[:rows] = torch.from_numpy(np.asarray(b)).to(self.device)
                layer.weight[rows:] = 0.0
                layer.bias[rows:] = float(gate_bias)
        if weights.obs_mean is not None and weights.obs_var is not None:
            self.obs_rms.mean = np.asarray(weights.obs_mean, dtype=np.float64).copy()
            self.obs_rms.var = np.asarray(weights.obs_var, dtype=np.float64).copy()
            self.obs_rms.count = 1e6  # trained statistics: a new rollout barely moves them

    # -------------------------------------------------------------------- export, state
    def export(self, metadata: dict[str, Any]) -> LearnedWeights:
        """The actor (hidden layers and action head) as numpy layers, with the observation
        normalisation and features it was trained on, for :mod:`coopsearch_env.learned`."""
        linears = [m for m in self.net.actor if isinstance(m, nn.Linear)] + [self.net.action_head]
        act = self.s.activation
        extra: dict[str, Any] = {}
        if self.s.normalize_obs:
            extra = {
                "obs_mean": self.obs_rms.mean.astype(np.float32),
                "obs_var": self.obs_rms.var.astype(np.float32),
                "obs_clip": 10.0,
                "obs_epsilon": 1e-8,
            }
        return LearnedWeights(
            weights=tuple(m.weight.detach().cpu().numpy().astype(np.float32) for m in linears),
            biases=tuple(m.bias.detach().cpu().numpy().astype(np.float32) for m in linears),
            activations=(act,) * (len(linears) - 1) + ("identity",),
            action_mode="control" if self.action_dim == 2 else "hybrid",
            metadata=metadata,
            features=self.s.features,
            layout=self.layout if self.s.features != "none" else None,
            **extra,
        )

    def state_dict(self) -> dict[str, Any]:
        """Everything a resumed run needs (not the env, which restarts at a checkpoint)."""
        return {
            "net": self.net.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "noise": self.noise.get_state(),
            "rng": self.rng.bit_generator.state,
            "obs_rms": self.obs_rms.state(),
            "ret_rms": self.ret_rms.state(),
            "num_timesteps": self.num_timesteps,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.net.load_state_dict(state["net"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.noise.set_state(state["noise"])
        self.rng.bit_generator.state = state["rng"]
        self.obs_rms.load(state["obs_rms"])
        self.ret_rms.load(state["ret_rms"])
        self.num_timesteps = int(state["num_timesteps"])
