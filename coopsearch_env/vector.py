"""The batched vector environment: ``num_envs`` copies stepped in one call into the Rust core.

``vector_env(num_envs, num_threads=None, **config)`` makes a :class:`CoopSearchVectorEnv`. The
sub-environments are spread over a thread pool in Rust with the interpreter lock released;
Python is touched once per batch, and everything crosses as arrays with a leading
sub-environment axis:

======================  ===================================  ====================================
what                    shape                                dtype
======================  ===================================  ====================================
observations            ``(num_envs, n_agents, obs_dim)``    float32
rewards                 ``(num_envs, n_agents)``             float32
terminations            ``(num_envs, n_agents)``             bool
truncations             ``(num_envs, n_agents)``             bool
actions (continuous)    ``(num_envs, n_agents, width)``      float32 (or float64, or integers)
actions (discrete)      ``(num_envs, n_agents)``             integers
state()                 ``(num_envs, state_dim)``            float32
======================  ===================================  ====================================

Seeding follows Gymnasium's vector envs: ``reset(seed=s)`` seeds sub-environment ``i`` with
``s + i``, and that sub-environment's first episode is bit for bit the episode of
``parallel_env(**config)`` reset with ``seed=s + i`` and given the same actions. Later episodes
of sub-environment ``i`` (after an autoreset) are seeded from its first seed alone
(``_core.VectorSimulator.episode_seed(first, k)`` for its ``k``-th episode), so results never
depend on the number of threads or on the other sub-environments.

Adapters for learning libraries sit beside it and import their library lazily:
:func:`sb3_vec_env` (Stable-Baselines3) and :func:`torchrl_env` (TorchRL).
"""

from __future__ import annotations

import threading
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from coopsearch_env import _core
from coopsearch_env.config import CoopSearchConfig
from coopsearch_env.seeding import vector_seeds

if TYPE_CHECKING:
    from coopsearch_env.integrations.sb3 import CoopSearchSB3VecEnv
    from coopsearch_env.integrations.torchrl import CoopSearchTorchRLEnv

__all__ = [
    "AUTORESET_MODES",
    "INFO_TERMS",
    "CoopSearchVectorEnv",
    "sb3_vec_env",
    "torchrl_env",
    "vector_env",
]

#: Autoreset modes by name (Gymnasium's ``AutoresetMode`` values).
AUTORESET_MODES: dict[str, AutoresetMode] = {
    "next_step": AutoresetMode.NEXT_STEP,
    "same_step": AutoresetMode.SAME_STEP,
    "disabled": AutoresetMode.DISABLED,
}

#: The per-agent reward terms in ``infos``: the core's names, in its order (the columns of the
#: ``terms`` buffer).
INFO_TERMS: tuple[str, ...] = tuple(_core.reward_terms())
#: Per-agent step events in ``infos``: integer counts, and ``used_planner`` (bool).
INFO_EVENTS: tuple[str, ...] = ("agent_collisions", "obstacle_collisions", "detected_targets")

#: The core's message (``_core.VectorSimulator`` refuses a call meeting another with it too).
_BUSY: str = _core.VECTOR_BUSY_MESSAGE

#: The keys ``reset(options=...)`` reads.
RESET_OPTIONS: tuple[str, ...] = ("reset_mask",)


#: One step buffer as the core describes it (``_core.VectorSimulator.step_buffers``): its name,
#: shape, dtype and the value a new one starts with (``None``: anything, as every step writes it
#: in full).
_BufferLayout = list[tuple[str, tuple[int, ...], np.dtype[Any], float | None]]


def _buffer_layout(core_json: str, num_envs: int, mode: str) -> _BufferLayout:
    return [
        (name, tuple(shape), np.dtype(dtype), fill)
        for name, dtype, shape, fill in _core.VectorSimulator.step_buffers(
            core_json, num_envs, mode
        )
    ]


class _Buffers(dict[str, NDArray[Any]]):
    """The arrays one step writes, by name, in the core's order (allocated once when reused, or
    anew per call), each of the shape, dtype and fill the core describes: ``final_obs`` (zeros
    where no episode ended) has entries only in same-step mode."""

    def __init__(self, layout: _BufferLayout) -> None:
        super().__init__()
        for name, shape, dtype, fill in layout:
            if fill is None:
                self[name] = np.empty(shape, dtype=dtype)
            elif fill == 0:
                self[name] = np.zeros(shape, dtype=dtype)
            else:
                self[name] = np.full(shape, fill, dtype=dtype)

    def arguments(self) -> tuple[NDArray[Any], ...]:
        """The arrays in ``_core.VectorSimulator.step``'s order."""
        return tuple(self.values())


class CoopSearchVectorEnv(VectorEnv):  # type: ignore[misc]
    """``num_envs`` independent cooperative-search environments stepped together in Rust.

    Arguments:
        num_envs: number of sub-environments (1 to 1048576, as many as the memory holds: a
            sub-environment takes about 150 KiB at the defaults, and a ``num_envs`` that needs
            more memory than is available raises ``MemoryError`` before anything is allocated,
            saying how many fit).
        num_threads: threads of the Rust pool, 1 to 1024; ``None`` uses every core. Results
            never depend on it.
        autoreset_mode: ``"next_step"`` (default, Gymnasium's default: the step after an
            episode's end resets that sub-environment, ignores its actions and returns its
            first observation with reward 0), ``"same_step"`` (the ending step resets at once;
            the last observation is in ``infos["final_obs"]``) or ``"disabled"`` (reset
            finished sub-environments with ``reset(options={"reset_mask": mask})``). Declared
            in ``metadata["autoreset_mode"]``.
        copy: ``True`` (default) returns fresh arrays from every call, as Gymnasium's checks
            expect; ``False`` returns the same preallocated arrays each time, overwritten by
            the next call (zero copies, for learners that consume a batch before the next).
        **config: every field of :class:`coopsearch_env.CoopSearchConfig` (``action_mode``,
            ``clip_actions`` and ``preset`` included; ``render_mode`` must be ``None``).

    Spaces: ``single_observation_space`` and ``single_action_space`` are one agent's, as in
    ``parallel_env``; ``observation_space`` and ``action_space`` are batched over
    ``(num_envs, n_agents)``.

    Infos (every key in every call, arrays with a leading ``num_envs`` axis):
    ``reward_uncertainty``, ``reward_target``, ``penalty_agent_collision``,
    ``penalty_obstacle_collision`` (float32 ``(num_envs, n_agents)``), ``agent_collisions``,
    ``obstacle_collisions``, ``detected_targets`` (int32 counts of this step),
    ``used_planner`` (bool); ``episode``: a dict of the metric summaries (float64
    ``(num_envs,)``, NaN where no episode ended in this step) with the mask ``_episode``;
    in same-step mode ``final_obs`` with the mask ``_final_obs``.
    """

    metadata: ClassVar[dict[str, Any]] = {"autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int,
        num_threads: int | None = None,
        autoreset_mode: str | AutoresetMode = "next_step",
        copy: bool = True,
        config: CoopSearchConfig | None = None,
        **kwargs: Any,
    ) -> None:
        if config is None:
            config = CoopSearchConfig.from_kwargs(**kwargs)
        elif kwargs:
            config = config.replace(**kwargs)
        if config.render_mode is not None:
            raise ValueError(
                f"render_mode={config.render_mode!r} is not supported by the vector env; "
                "allowed values: None (render a parallel_env with the same seed instead)"
            )
        mode = _autoreset_name(autoreset_mode)
        _check_int("num_envs", num_envs, 1, 1 << 20)
        if num_threads is not None:
            _check_int("num_threads", num_threads, 1, 1024)
        if not isinstance(copy, (bool, np.bool_)):
            raise ValueError(f"copy={copy!r} must be a bool; allowed values: True, False")
        self.config = config
        self.num_envs = int(num_envs)
        self.copy = bool(copy)
        self.autoreset_mode = AUTORESET_MODES[mode]
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        core_json = config.to_core_json()
        n_agents, obs_dim, state_dim, (kind, size) = _core.VectorSimulator.sizes(core_json)
        self._layout = _buffer_layout(core_json, self.num_envs, mode)
        # checked with the core's own memory against what is available, before either allocates
        python_bytes = _python_bytes_per_env(
            n_agents,
            obs_dim,
            state_dim,
            width=1 if kind == "discrete" else size,
            step_bytes=_layout_bytes(self._layout) // self.num_envs,
        )
        self._sim = _core.VectorSimulator(
            core_json,
            self.num_envs,
            mode,
            None if num_threads is None else int(num_threads),
            extra_bytes_per_env=python_bytes,
        )
        self.n_agents = int(self._sim.n_agents)
        self.possible_agents = [f"agent_{i}" for i in range(self.n_agents)]
        self.obs_dim = int(self._sim.obs_dim)
        self.state_dim = int(self._sim.state_dim)
        self.metric_names: list[str] = list(self._sim.metric_names)
        low, high = self._sim.obs_bounds()
        self.single_observation_space = spaces.Box(
            np.asarray(low), np.asarray(high), dtype=np.float32
        )
        # the space the core's decoder reads (a Box of -1..1 numbers, or a Discrete index)
        self.single_action_space: spaces.Space[Any] = (
            spaces.Discrete(size)
            if kind == "discrete"
            else spaces.Box(-1.0, 1.0, shape=(size,), dtype=np.float32)
        )
        self.observation_space = batch_space(
            batch_space(self.single_observation_space, self.n_agents), self.num_envs
        )
        self.action_space = batch_space(
            batch_space(self.single_action_space, self.n_agents), self.num_envs
        )
        s_low, s_high = self._sim.state_bounds()
        self.single_state_space = spaces.Box(
            np.asarray(s_low), np.asarray(s_high), dtype=np.float32
        )
        self.state_space = batch_space(self.single_state_space, self.num_envs)
        self._discrete = kind == "discrete"
        self._width = 1 if self._discrete else size
        self._reused = self._new_buffers()
        self._lock = threading.Lock()
        self._seed_rng: np.random.Generator | None = None
        self._first_seeds: NDArray[np.uint64] | None = None
        self._last_obs = self._reused["obs"]

    # ------------------------------------------------------------------------------ reset
    def reset(
        self, *, seed: int | Sequence[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Reset every sub-environment (``seed``: None, one seed ``s`` giving ``s + i``, or a
        list or 1-d integer array of one seed per sub-environment; a seed is an int in
        ``[0, 2**64 - 1]``, see :mod:`coopsearch_env.seeding`), or with
        ``options={"reset_mask": mask}`` only those where the bool ``(num_envs,)`` mask is
        true, into their next episode. Other option keys are refused."""
        if options is not None and not isinstance(options, Mapping):
            raise TypeError(f"options must be a dict or None, not {type(options).__name__}")
        unknown = [key for key in (options or {}) if key not in RESET_OPTIONS]
        if unknown:
            raise ValueError(
                f"reset(options=...) got unknown keys {unknown}; allowed keys: "
                + ", ".join(repr(k) for k in RESET_OPTIONS)
            )
        mask = None if options is None else options.get("reset_mask")
        with self._exclusive("reset()"):
            if mask is not None:
                if seed is not None:
                    raise ValueError(
                        "reset(seed=..., options={'reset_mask': ...}): give one of them; a "
                        "masked reset continues each sub-environment's own seed sequence"
                    )
                return self._reset_masked(mask)
            seeds = self._seeds(seed)
            buffers = self._buffers()
            self._sim.reset(seeds, buffers["obs"])
            self._first_seeds = seeds
            self._last_obs = buffers["obs"]
            return buffers["obs"], self._infos(buffers, reset=True)

    def _reset_masked(self, mask: object) -> tuple[NDArray[np.float32], dict[str, Any]]:
        arr = np.asarray(mask)
        if arr.shape != (self.num_envs,) or arr.dtype != np.bool_:
            raise ValueError(
                f"options['reset_mask'] must be a bool array of shape ({self.num_envs},), got "
                f"{arr.dtype} {arr.shape}"
            )
        if not self._sim.is_reset:
            raise RuntimeError("reset(options={'reset_mask': ...}) needs a full reset() first")
        # the other rows keep the observations of the last call, as Gymnasium's vector envs do
        obs = self._last_obs.copy() if self.copy else self._last_obs
        self._sim.reset_envs(np.ascontiguousarray(arr), obs)
        self._last_obs = obs
        buffers = self._buffers()
        buffers["obs"] = obs
        return obs, self._infos(buffers, reset=True)

    def _seeds(self, seed: object) -> NDArray[np.uint64]:
        # the rule (and its messages) is seeding.vector_seeds'; a refused seed leaves the
        # generator of the next unseeded reset as it was
        seeds, self._seed_rng = vector_seeds(seed, self.num_envs, self._seed_rng)
        return seeds

    # ------------------------------------------------------------------------------ step
    def step(
        self, actions: Any
    ) -> tuple[
        NDArray[np.float32],
        NDArray[np.float32],
        NDArray[np.bool_],
        NDArray[np.bool_],
        dict[str, Any],
    ]:
        """Step every sub-environment; see the class docstring for shapes and infos."""
        with self._exclusive("step()"):
            if not self._sim.is_reset:
                raise RuntimeError("step() called before reset(); call reset(seed=...) first")
            batch = self._checked_actions(actions)
            buffers = self._buffers()
            self._sim.step(batch, *buffers.arguments())
            self._last_obs = buffers["obs"]
            infos = self._infos(buffers, reset=False)
            return (
                buffers["obs"],
                buffers["rewards"],
                buffers["terminated"],
                buffers["truncated"],
                infos,
            )

    def _checked_actions(self, actions: Any) -> NDArray[Any]:
        """The actions as the contiguous float64 or int64 array the core reads.

        Shapes and dtypes are checked here; values (NaN, range) in the core, which names the
        sub-environment and agent of the first bad one.
        """
        e, n = self.num_envs, self.n_agents
        shape = (e, n) if self._discrete else (e, n, self._width)
        try:
            arr = np.asarray(actions)
        except (ValueError, TypeError):
            raise ValueError(
                f"actions must be an array of shape {shape}; got {type(actions).__name__}"
            ) from None
        if arr.shape != shape:
            raise ValueError(f"actions must have shape {shape}, got {arr.shape}")
        kind = arr.dtype.kind
        if self._discrete:
            if kind not in "iu":
                raise ValueError(
                    f"discrete actions must be integers of shape {shape}, got dtype {arr.dtype}; "
                    f"allowed values: 0 to {self.single_action_space.n - 1}"
                )
            if kind == "u":
                # beyond int64 is out of range anyway; keep it out of range
                arr = np.minimum(arr, np.uint64(2**62))
            return np.ascontiguousarray(arr, dtype=np.int64)
        if kind not in "fiu":
            raise ValueError(
                f"actions must be real numbers (float32) of shape {shape}, got dtype {arr.dtype}"
            )
        return np.ascontiguousarray(arr, dtype=np.float64)

    # ------------------------------------------------------------------------------ views
    def state(self) -> NDArray[np.float32]:
        """Every sub-environment's global state, float32 ``(num_envs, state_dim)``."""
        with self._exclusive("state()"):
            out = np.empty((self.num_envs, self.state_dim), dtype=np.float32)
            self._sim.states(out)
            return out

    @property
    def core(self) -> _core.VectorSimulator:
        """The native vector simulator (per sub-environment bytes and metrics)."""
        return self._sim

    @property
    def first_seeds(self) -> NDArray[np.uint64] | None:
        """The seed of each sub-environment's first episode since the last full reset."""
        return None if self._first_seeds is None else self._first_seeds.copy()

    @property
    def num_threads(self) -> int:
        return int(self._sim.num_threads)

    def close_extras(self, **kwargs: Any) -> None:
        """Nothing to release: the sub-environments live in this process. Once closed,
        ``reset``, ``step`` and ``state`` raise ``RuntimeError``."""

    # ------------------------------------------------------------------------------ helpers
    @contextmanager
    def _exclusive(self, call: str) -> Iterator[None]:
        """One thread at a time inside ``reset``, ``step`` and ``state``; another thread's call
        is refused at once with the core's message (a closed env refuses every call first).

        The core's lock covers one core call; this one covers the Python state around it: the
        reused output buffers (``_reused``: the core writes them, then ``_infos`` reads them
        after the core's lock is released; another step would overwrite them in between),
        ``_last_obs`` (a masked reset copies it), ``_seed_rng`` and ``_first_seeds``
        (``reset``), and the ``is_reset`` check before a masked reset. ``state`` takes it too,
        so that while one call runs every other is refused.
        """
        if self.closed:
            raise RuntimeError(
                f"{call} called on a closed vector environment; make a new one with vector_env()"
            )
        if not self._lock.acquire(blocking=False):
            raise RuntimeError(_BUSY)
        try:
            yield
        finally:
            self._lock.release()

    def _buffers(self) -> _Buffers:
        return self._new_buffers() if self.copy else self._reused

    def _new_buffers(self) -> _Buffers:
        return _Buffers(self._layout)

    def _infos(self, buffers: _Buffers, reset: bool) -> dict[str, Any]:
        terms, episode, finished = buffers["terms"], buffers["episode"], buffers["finished"]
        if reset:
            terms[...] = 0.0
            for name in ("agent_collisions", "obstacle_collisions", "detections"):
                buffers[name][...] = 0
            buffers["used_planner"][...] = False
            finished[...] = False
            episode[...] = np.nan
        infos: dict[str, Any] = {name: terms[:, :, j] for j, name in enumerate(INFO_TERMS)}
        infos["agent_collisions"] = buffers["agent_collisions"]
        infos["obstacle_collisions"] = buffers["obstacle_collisions"]
        infos["detected_targets"] = buffers["detections"]
        infos["used_planner"] = buffers["used_planner"]
        infos["episode"] = {name: episode[:, j] for j, name in enumerate(self.metric_names)}
        infos["_episode"] = finished
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            infos["final_obs"] = buffers["final_obs"]
            infos["_final_obs"] = finished
        return infos

    def __repr__(self) -> str:
        return (
            f"CoopSearchVectorEnv(num_envs={self.num_envs}, n_agents={self.n_agents}, "
            f"action_mode={self.config.action_mode!r}, "
            f"autoreset_mode={self.autoreset_mode.value!r})"
        )


def _autoreset_name(mode: object) -> str:
    if isinstance(mode, AutoresetMode):
        mode = mode.value
    if not isinstance(mode, str) or mode not in AUTORESET_MODES:
        raise ValueError(
            f"autoreset_mode={mode!r} is not supported; allowed values: "
            + ", ".join(repr(m) for m in AUTORESET_MODES)
        )
    return mode


def _check_int(name: str, value: object, low: int, high: int) -> None:
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
    if not ok or not low <= int(value) <= high:  # type: ignore[call-overload]
        raise ValueError(f"{name}={value!r} must be an int in [{low}, {high}]")


def _layout_bytes(layout: _BufferLayout) -> int:
    """The bytes of one set of the step buffers of ``layout``."""
    return sum(dtype.itemsize * int(np.prod(shape)) for _, shape, dtype, _ in layout)


def _python_bytes_per_env(n: int, obs_dim: int, state_dim: int, width: int, step_bytes: int) -> int:
    """Memory this class allocates per sub-environment, estimated in bytes.

    The batched spaces (a ``Box`` keeps float32 ``low`` and ``high`` and two bool masks: 10
    bytes per entry), the step buffers (``step_bytes`` a set, ``final_obs`` included in
    same-step mode): the reused set, a fresh set per step and the previous set the caller
    still holds, the float64 copy of the actions and ``state()``'s array. Measured at the
    defaults: about 30 KiB per sub-environment beside the core's 62 KiB.
    """
    obs = n * obs_dim
    spaces_bytes = 10 * (obs + state_dim + n * width)
    return 3 * step_bytes + spaces_bytes + 8 * n * width + 4 * state_dim


# ---------------------------------------------------------------------------------- factories
def vector_env(num_envs: int, num_threads: int | None = None, **config: Any) -> CoopSearchVectorEnv:
    """``num_envs`` environments stepped in one call into the Rust core; see
    :class:`CoopSearchVectorEnv`."""
    return CoopSearchVectorEnv(num_envs, num_threads=num_threads, **config)


def sb3_vec_env(
    num_envs: int, num_threads: int | None = None, seed: int | None = None, **config: Any
) -> CoopSearchSB3VecEnv:
    """A Stable-Baselines3 ``VecEnv`` with one slot per (sub-environment, agent): parameter
    sharing as SuperSuit's vector envs give it. Needs ``stable-baselines3``."""
    from coopsearch_env.integrations.sb3 import CoopSearchSB3VecEnv

    return CoopSearchSB3VecEnv(num_envs, num_threads=num_threads, seed=seed, **config)


def torchrl_env(
    num_envs: int, num_threads: int | None = None, device: str = "cpu", **config: Any
) -> CoopSearchTorchRLEnv:
    """A TorchRL ``EnvBase`` with batch size ``[num_envs]`` and one agent group. Needs
    ``torchrl``."""
    from coopsearch_env.integrations.torchrl import CoopSearchTorchRLEnv

    return CoopSearchTorchRLEnv(num_envs, num_threads=num_threads, device=device, **config)
