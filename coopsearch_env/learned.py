"""Trained policies, evaluated with numpy alone.

``baselines/train.py`` trains a parameter-sharing PPO actor and exports it to an ``.npz``
file: the layers of the actor's MLP, their activations, the observation normalisation (if
the trainer used one) and a JSON record of how it was made (config, action mode, training
command, steps, wall time, library versions). :class:`LearnedPolicy` runs that actor
deterministically (the Gaussian's mean, clipped to ``[-1, 1]``) in numpy; torch is never
imported.

Two trained policies ship with the package (``coopsearch_env/weights/``):

- ``"learned"``: trained in ``action_mode="control"``; it never calls the IDC planner, in
  any action mode (``a[2] = -1`` in ``"hybrid"``, a control primitive in ``"discrete"``).
- ``"learned-hybrid"``: trained in ``action_mode="hybrid"``; it calls the planner when its
  third output is positive (in ``"discrete"`` mode: the planner action), and in
  ``"control"`` mode, which has no planner, it gives its own two controls.

An actor trained with ``--features egocentric`` also computes :func:`egocentric_features`
from each observation (its own map by direction and distance from the agent, wall
distances, neighbours and targets in the agent's frame), with the driven env's geometry.

The observation does not depend on the number of agents, so a policy trained at one ``n``
drives any ``n``; it needs the observation size it was trained on (``grid``,
``obs_neighbors`` and ``n_targets`` fix it).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from coopsearch_env.actions import CONTROL_PRIMITIVES, PLANNER_ACTION

__all__ = [
    "ACTIVATIONS",
    "FEATURES",
    "FORMAT",
    "SHIPPED",
    "LearnedPolicy",
    "LearnedWeights",
    "MissingWeightsError",
    "ObsLayout",
    "egocentric_features",
    "load_weights",
    "save_weights",
    "shipped_path",
]

#: The format tag of the exported files.
FORMAT = "coopsearch-mlp-v1"
#: Where the shipped weights live.
WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
#: Shipped policy names and the action mode each was trained in.
SHIPPED: dict[str, str] = {"learned": "control", "learned-hybrid": "hybrid"}
#: How to train the shipped policies when their files are missing (the command that made a
#: shipped file is recorded inside it, ``metadata["command"]``).
TRAIN_COMMANDS: dict[str, str] = {
    "learned": "python baselines/train.py --action-mode control --features egocentric "
    "--total-steps 20000000 --out results/train/learned "
    "--export coopsearch_env/weights/learned.npz",
    "learned-hybrid": "python baselines/train.py --action-mode hybrid --features egocentric "
    "--total-steps 10000000 --out results/train/learned-hybrid "
    "--export coopsearch_env/weights/learned-hybrid.npz",
}

_ACTIVATION_FUNCTIONS = {
    "identity": lambda x: x,
    "tanh": np.tanh,
    "relu": lambda x: np.maximum(x, 0.0, dtype=x.dtype),
}
#: Activations an exported layer may use.
ACTIVATIONS: tuple[str, ...] = tuple(_ACTIVATION_FUNCTIONS)
_TRAINED_MODES = ("control", "hybrid")


#: Observation features an actor may be trained on: the observation as the env gives it, or
#: with :func:`egocentric_features` appended.
FEATURES: tuple[str, ...] = ("none", "egocentric")
#: Egocentric map bins: angular sectors around the heading, and ring edges in metres.
SECTORS = 8
RINGS_M: tuple[float, ...] = (15.0, 40.0)
#: Directions (relative to the heading) of the wall distances, and their scale in metres.
RAY_ANGLES: tuple[float, ...] = (0.0, 0.5236, -0.5236, 1.0472, -1.0472, 1.5708, -1.5708, 3.1416)
RAY_SCALE_M = 50.0
#: Scale (m) of the egocentric target offsets.
TARGET_SCALE_M = 50.0


@dataclass(frozen=True)
class ObsLayout:
    """What :func:`egocentric_features` needs to decode an observation: the area, the grid,
    the neighbour slots ``k``, the targets ``m`` and the perception radius."""

    width: float
    height: float
    nx: int
    ny: int
    k: int
    m: int
    radius: float

    @classmethod
    def from_config(cls, config: Any) -> ObsLayout:
        """From a ``CoopSearchConfig`` (or its ``to_dict()``)."""
        get = config.get if isinstance(config, Mapping) else lambda key: getattr(config, key)
        radius = get("neighbor_radius")
        return cls(
            width=float(get("width")),
            height=float(get("height")),
            nx=int(get("grid")[0]),
            ny=int(get("grid")[1]),
            k=int(get("obs_neighbors")),
            m=int(get("n_targets")),
            radius=float(get("sensor_radius") if radius is None else radius),
        )

    @property
    def obs_dim(self) -> int:
        return 6 + self.nx * self.ny + 6 * self.k + 4 * self.m + 1

    @property
    def extra_dim(self) -> int:
        """Entries :func:`egocentric_features` appends."""
        return 2 * SECTORS * (len(RINGS_M) + 1) + len(RAY_ANGLES) + 4 * self.k + 2 * self.m

    @cached_property
    def _cells(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        # cell centres in the map's order: row-major from the bottom-left cell
        cx = (np.arange(self.nx) + 0.5) * (self.width / self.nx)
        cy = (np.arange(self.ny) + 0.5) * (self.height / self.ny)
        return np.tile(cx, self.ny).astype(np.float32), np.repeat(cy, self.nx).astype(np.float32)

    @cached_property
    def _rays(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        angles = np.asarray(RAY_ANGLES)
        return np.cos(angles).astype(np.float32), np.sin(angles).astype(np.float32)


def egocentric_features(obs: NDArray[Any], layout: ObsLayout) -> NDArray[np.float32]:
    """Features of observations ``(B, obs_dim)`` in each agent's own frame, ``(B, extra_dim)``.

    - own map by direction and distance: for each of :data:`SECTORS` sectors around the
      heading times the rings :data:`RINGS_M` (and beyond), the mean ``eta`` of its cells and
      its uncertainty mass (the sum of ``eta`` over the cells, over the cells per bin on
      average); a function of the agent's own map and pose, as the observation gives them;
    - the distance to the walls of the area along :data:`RAY_ANGLES`, over
      :data:`RAY_SCALE_M`, clipped to 1;
    - each neighbour slot rotated into the agent's frame: forward and left offset (over the
      perception radius, as given) and the cosine and sine of its heading relative to the
      agent's (zero for empty slots);
    - each known target's forward and left offset over :data:`TARGET_SCALE_M`, in [-3, 3].
    """
    # float32 throughout: this runs on every training step (192 agents x 200 cells)
    x = np.asarray(obs, dtype=np.float32)
    if x.ndim != 2 or x.shape[1] != layout.obs_dim:
        raise ValueError(f"observations must have shape (B, {layout.obs_dim}), got {x.shape}")
    b = x.shape[0]
    px, py = x[:, 0:1] * np.float32(layout.width), x[:, 1:2] * np.float32(layout.height)
    c, s = x[:, 2:3], x[:, 3:4]
    cells = layout.nx * layout.ny
    eta = x[:, 6 : 6 + cells]
    cx, cy = layout._cells
    dx, dy = cx - px, cy - py
    # the sector of each cell around the heading, from -pi (straight behind) anticlockwise
    sector = np.arctan2(dy * c - dx * s, dx * c + dy * s)
    sector += np.float32(np.pi)
    sector *= np.float32(SECTORS / (2 * np.pi))
    index = np.minimum(sector.astype(np.int32), SECTORS - 1)
    distance2 = dx * dx + dy * dy
    for edge in RINGS_M:
        np.add(index, SECTORS, out=index, where=distance2 > np.float32(edge * edge))
    bins = SECTORS * (len(RINGS_M) + 1)
    index += (np.arange(b, dtype=np.int32) * bins)[:, None]
    flat = index.ravel()
    sums = np.bincount(flat, weights=eta.ravel(), minlength=b * bins).reshape(b, bins)
    counts = np.bincount(flat, minlength=b * bins).reshape(b, bins)
    mean = sums / np.maximum(counts, 1)
    mass = sums * (bins / cells)
    # wall distances along rays from the agent (the area is [0, W] x [0, H])
    ca, sa = layout._rays
    rx, ry = c * ca - s * sa, s * ca + c * sa  # (B, rays)
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(rx > 1e-6, (layout.width - px) / rx, np.where(rx < -1e-6, -px / rx, np.inf))
        ty = np.where(ry > 1e-6, (layout.height - py) / ry, np.where(ry < -1e-6, -py / ry, np.inf))
    walls = np.clip(np.minimum(tx, ty) / RAY_SCALE_M, 0.0, 1.0)
    start = 6 + cells
    nb = x[:, start : start + 6 * layout.k].reshape(b, layout.k, 6)
    present, ndx, ndy, hc, hs = nb[..., 0], nb[..., 1], nb[..., 2], nb[..., 3], nb[..., 4]
    neighbours = (
        np.stack([ndx * c + ndy * s, ndy * c - ndx * s, hc * c + hs * s, hs * c - hc * s], axis=-1)
        * present[..., None]
    )
    start += 6 * layout.k
    tg = x[:, start : start + 4 * layout.m].reshape(b, layout.m, 4)
    tdx, tdy = tg[..., 1] * layout.width, tg[..., 2] * layout.height
    targets = (
        np.clip(
            np.stack([tdx * c + tdy * s, tdy * c - tdx * s], axis=-1) / TARGET_SCALE_M, -3.0, 3.0
        )
        * tg[..., 0:1]
    )
    return np.concatenate(
        [mean, mass, walls, neighbours.reshape(b, -1), targets.reshape(b, -1)], axis=1
    ).astype(np.float32)


class MissingWeightsError(FileNotFoundError, ValueError):
    """A shipped policy's weights are not installed (a ``ValueError`` too, so that callers
    that validate policy names report it as they report other bad names)."""


@dataclass(frozen=True)
class LearnedWeights:
    """An exported actor: ``x -> act(W x + b)`` per layer, then clipped to ``[-1, 1]``.

    ``weights[k]`` has shape ``(out_k, in_k)`` (torch's layout), ``biases[k]`` ``(out_k,)``;
    ``activations[k]`` is one of :data:`ACTIVATIONS`. With ``obs_mean`` the observation is
    first normalised as Stable-Baselines3's ``VecNormalize`` does:
    ``clip((obs - mean) / sqrt(var + eps), -obs_clip, obs_clip)``.
    """

    weights: tuple[NDArray[np.float32], ...]
    biases: tuple[NDArray[np.float32], ...]
    activations: tuple[str, ...]
    action_mode: str
    metadata: dict[str, Any] = field(default_factory=dict)
    obs_mean: NDArray[np.float32] | None = None
    obs_var: NDArray[np.float32] | None = None
    obs_clip: float = 10.0
    obs_epsilon: float = 1e-8
    features: str = "none"
    layout: ObsLayout | None = None

    def __post_init__(self) -> None:
        if self.features not in FEATURES:
            raise ValueError(f"features {self.features!r}; allowed: {', '.join(FEATURES)}")
        if self.features != "none" and self.layout is None:
            raise ValueError(f"features {self.features!r} need the observation layout")
        if not self.weights or len(self.weights) != len(self.biases):
            raise ValueError("an exported actor needs at least one layer and one bias per layer")
        if len(self.activations) != len(self.weights):
            raise ValueError(f"{len(self.weights)} layers but {len(self.activations)} activations")
        for k, (w, b, act) in enumerate(
            zip(self.weights, self.biases, self.activations, strict=True)
        ):
            if w.ndim != 2 or b.shape != (w.shape[0],):
                raise ValueError(f"layer {k}: weight {w.shape} and bias {b.shape} do not fit")
            if k and w.shape[1] != self.weights[k - 1].shape[0]:
                raise ValueError(
                    f"layer {k} takes {w.shape[1]} inputs, layer {k - 1} gives "
                    f"{self.weights[k - 1].shape[0]}"
                )
            if act not in _ACTIVATION_FUNCTIONS:
                raise ValueError(
                    f"layer {k}: activation {act!r}; allowed: {', '.join(ACTIVATIONS)}"
                )
        if self.action_mode not in _TRAINED_MODES:
            raise ValueError(
                f"action_mode {self.action_mode!r}; allowed: {', '.join(_TRAINED_MODES)}"
            )
        if self.action_dim != (2 if self.action_mode == "control" else 3):
            raise ValueError(
                f"an actor trained in {self.action_mode!r} mode gives {self.action_dim} "
                "outputs; expected 2 (control) or 3 (hybrid)"
            )
        if (self.obs_mean is None) != (self.obs_var is None):
            raise ValueError("obs_mean and obs_var come together")
        width = self.input_dim
        if self.obs_mean is not None and (
            self.obs_mean.shape != (width,) or self.obs_var.shape != (width,)
        ):
            raise ValueError(f"obs_mean and obs_var must have shape ({width},)")
        if (
            self.layout is not None
            and self.features != "none"
            and self.obs_dim != self.layout.obs_dim
        ):
            raise ValueError(
                f"the network takes {width} inputs: {self.obs_dim} observation entries, "
                f"but the layout's observation has {self.layout.obs_dim}"
            )

    @cached_property
    def _transposed(self) -> tuple[NDArray[np.float32], ...]:
        # contiguous ``W.T`` for ``x @ W.T`` on row batches
        return tuple(np.ascontiguousarray(w.T) for w in self.weights)

    @cached_property
    def _obs_scale(self) -> NDArray[np.float32]:
        assert self.obs_var is not None
        return (1.0 / np.sqrt(self.obs_var.astype(np.float64) + self.obs_epsilon)).astype(
            np.float32
        )

    @property
    def input_dim(self) -> int:
        """Entries the network takes (the observation and its features)."""
        return int(self.weights[0].shape[1])

    @property
    def obs_dim(self) -> int:
        """Entries of the env's observation."""
        extra = 0 if self.features == "none" or self.layout is None else self.layout.extra_dim
        return self.input_dim - extra

    @property
    def action_dim(self) -> int:
        return int(self.weights[-1].shape[0])

    def forward(self, obs: NDArray[Any]) -> NDArray[np.float32]:
        """Deterministic actions ``(..., action_dim)`` in ``[-1, 1]`` for observations
        ``(..., obs_dim)`` (float32 arithmetic, as the trainer's network)."""
        x = np.asarray(obs, dtype=np.float32)
        if x.shape[-1:] != (self.obs_dim,):
            raise ValueError(
                f"observations must end in ({self.obs_dim},), the size this policy was "
                f"trained on, got shape {x.shape}"
            )
        lead = x.shape[:-1]
        x = x.reshape(-1, self.obs_dim)
        if self.features == "egocentric":
            assert self.layout is not None
            x = np.concatenate([x, egocentric_features(x, self.layout)], axis=1)
        if self.obs_mean is not None:
            x = np.clip((x - self.obs_mean) * self._obs_scale, -self.obs_clip, self.obs_clip)
        for w_t, b, act in zip(self._transposed, self.biases, self.activations, strict=True):
            x = _ACTIVATION_FUNCTIONS[act](x @ w_t + b)
        return np.clip(x, -1.0, 1.0).reshape(*lead, self.action_dim).astype(np.float32)


def save_weights(path: str | Path, weights: LearnedWeights) -> None:
    """Write ``weights`` as an ``.npz`` that :func:`load_weights` reads (no pickles)."""
    arrays: dict[str, Any] = {
        "format": np.array(FORMAT),
        "action_mode": np.array(weights.action_mode),
        "activations": np.array(json.dumps(list(weights.activations))),
        "metadata": np.array(json.dumps(weights.metadata, sort_keys=True)),
        "n_layers": np.array(len(weights.weights)),
        "features": np.array(weights.features),
    }
    if weights.layout is not None:
        arrays["feature_layout"] = np.array(json.dumps(asdict(weights.layout)))
    # the provenance once more as plain entries, readable with np.load alone
    for key in ("command", "total_steps", "wall_time_s"):
        if key in weights.metadata:
            arrays[key] = np.array(weights.metadata[key])
    if "config" in weights.metadata:
        arrays["config"] = np.array(json.dumps(weights.metadata["config"], sort_keys=True))
    for k, (w, b) in enumerate(zip(weights.weights, weights.biases, strict=True)):
        arrays[f"weight_{k}"] = np.asarray(w, dtype=np.float32)
        arrays[f"bias_{k}"] = np.asarray(b, dtype=np.float32)
    if weights.obs_mean is not None:
        arrays["obs_mean"] = np.asarray(weights.obs_mean, dtype=np.float32)
        arrays["obs_var"] = np.asarray(weights.obs_var, dtype=np.float32)
        arrays["obs_clip"] = np.array(float(weights.obs_clip))
        arrays["obs_epsilon"] = np.array(float(weights.obs_epsilon))
    target = Path(path)
    # write beside the target, then rename: a reader never sees half a file
    partial = target.with_name(target.name + ".partial.npz")
    with open(partial, "wb") as handle:
        np.savez(handle, **arrays)
    partial.replace(target)


def load_weights(path: str | Path) -> LearnedWeights:
    """Read an exported actor (``.npz`` written by :func:`save_weights`); a file read before
    and unchanged since comes from a cache (studies build a policy per trial)."""
    source = Path(path)
    if not source.is_file():
        raise MissingWeightsError(f"no exported policy at {str(source)!r}")
    stat = source.stat()
    key = (str(source.resolve()), stat.st_ino, stat.st_mtime_ns, stat.st_size)
    if key not in _LOADED:
        if len(_LOADED) >= 16:
            _LOADED.pop(next(iter(_LOADED)))
        _LOADED[key] = _read(source)
    return _LOADED[key]


_LOADED: dict[tuple[str, int, int, int], LearnedWeights] = {}


def _read(source: Path) -> LearnedWeights:
    try:
        with np.load(source, allow_pickle=False) as data:
            if "format" not in data or str(data["format"]) != FORMAT:
                raise ValueError(
                    f"{str(source)!r} is not an exported coopsearch policy (format {FORMAT!r})"
                )
            n_layers = int(data["n_layers"])
            weights = tuple(data[f"weight_{k}"].astype(np.float32) for k in range(n_layers))
            biases = tuple(data[f"bias_{k}"].astype(np.float32) for k in range(n_layers))
            extra: dict[str, Any] = {}
            if "features" in data:
                extra["features"] = str(data["features"])
            if "feature_layout" in data:
                extra["layout"] = ObsLayout(**json.loads(str(data["feature_layout"])))
            if "obs_mean" in data:
                extra |= {
                    "obs_mean": data["obs_mean"].astype(np.float32),
                    "obs_var": data["obs_var"].astype(np.float32),
                    "obs_clip": float(data["obs_clip"]),
                    "obs_epsilon": float(data["obs_epsilon"]),
                }
            return LearnedWeights(
                weights=weights,
                biases=biases,
                activations=tuple(json.loads(str(data["activations"]))),
                action_mode=str(data["action_mode"]),
                metadata=json.loads(str(data["metadata"])),
                **extra,
            )
    except (KeyError, OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{str(source)!r} is not a readable exported policy: {exc}") from exc


def shipped_path(name: str) -> Path:
    """The file of a shipped policy (``"learned"`` or ``"learned-hybrid"``)."""
    if name not in SHIPPED:
        raise ValueError(f"unknown shipped policy {name!r}; allowed: {', '.join(SHIPPED)}")
    return WEIGHTS_DIR / f"{name}.npz"


def _resolve(weights: str | Path | LearnedWeights) -> LearnedWeights:
    if isinstance(weights, LearnedWeights):
        return weights
    if isinstance(weights, str) and weights in SHIPPED:
        path = shipped_path(weights)
        if not path.is_file():
            raise MissingWeightsError(
                f"policy {weights!r}: its trained weights {str(path)!r} are not installed. "
                f"Train them with `{TRAIN_COMMANDS[weights]}` (needs the [train] extra), or "
                "use an actor exported by a training run by its path (the policy name "
                "'run/best.npz', or weights='run/best.npz')."
            )
        return load_weights(path)
    if isinstance(weights, (str, Path)):
        return load_weights(weights)
    raise TypeError(
        f"weights must be a shipped name ({', '.join(SHIPPED)}), a path or LearnedWeights, "
        f"not {type(weights).__name__}"
    )


def _env_mode(env: Any, space: spaces.Space[Any]) -> str:
    """The env's action mode: its config's, else read off its action space."""
    config = getattr(getattr(env, "unwrapped", env), "config", None)
    mode = getattr(config, "action_mode", None)
    if isinstance(mode, str):
        return mode
    if isinstance(space, spaces.Box) and space.shape in ((2,), (3,)):
        return "control" if space.shape == (2,) else "hybrid"
    if isinstance(space, spaces.Discrete) and int(space.n) == PLANNER_ACTION + 1:
        return "discrete"
    raise ValueError(f"action space {space} is not one of the coopsearch action modes")


class LearnedPolicy:
    """A trained actor driving agents of a coopsearch env, in numpy.

    Args:
        env: a coopsearch ``ParallelEnv`` (``possible_agents``, ``observation_space(agent)``,
            ``action_space(agent)``) or a :class:`~coopsearch_env.vector.CoopSearchVectorEnv`
            (``single_observation_space``, ``single_action_space``; use :meth:`act`).
        seed: accepted for the common policy interface; the policy is deterministic (the
            mean action), so it changes nothing.
        weights: ``"learned"`` or ``"learned-hybrid"`` (the shipped files), the path of an
            ``.npz`` exported by ``baselines/train.py``, or :class:`LearnedWeights`.
        agents: the agents this policy drives (default: all of them).

    Actions fit the env's action space in every mode: ``"control"`` the actor's two
    controls; ``"hybrid"`` the two controls and the planner flag (always ``-1`` for an actor
    trained in control mode); ``"discrete"`` the primitive nearest to the controls in
    ``(v / v_max, phi / phi_max)``, or the planner action where a hybrid actor asks for it.
    """

    def __init__(
        self,
        env: Any,
        seed: int | np.random.SeedSequence | None = None,
        *,
        weights: str | Path | LearnedWeights = "learned",
        agents: Sequence[str] | None = None,
    ) -> None:
        self.weights = _resolve(weights)
        self.name = weights if isinstance(weights, str) else None
        if hasattr(env, "single_action_space"):  # the vector env
            space = env.single_action_space
            obs_space = env.single_observation_space
            self.agents = list(getattr(env, "possible_agents", []))
        else:
            names = list(env.possible_agents if agents is None else agents)
            unknown = [a for a in names if a not in env.possible_agents]
            if unknown:
                raise ValueError(
                    f"unknown agents {unknown}; agents are {', '.join(env.possible_agents)}"
                )
            self.agents = names
            space = env.action_space(names[0])
            obs_space = env.observation_space(names[0])
        self.mode = _env_mode(env, space)
        self.action_space = space
        obs_dim = int(np.prod(obs_space.shape))
        if obs_dim != self.weights.obs_dim:
            raise ValueError(
                f"the env's observations have {obs_dim} entries, this policy was trained on "
                f"{self.weights.obs_dim} (obs_dim = 6 + nx ny + 6 obs_neighbors + 4 n_targets "
                "+ 1: keep grid, obs_neighbors and n_targets as in training)"
            )
        self.calls_planner = self.weights.action_mode == "hybrid"
        config = getattr(getattr(env, "unwrapped", env), "config", None)
        if self.weights.features != "none" and config is not None:
            # decode the observation with this env's geometry (its area may differ)
            self.weights = replace(self.weights, layout=ObsLayout.from_config(config))
        v_min = float(getattr(config, "v_min", 0.0))
        v_max = float(getattr(config, "v_max", 1.0))
        # primitives as the actor's normalised controls: a0 = 2 (v - v_min) / (v_max - v_min) - 1
        table = np.array(CONTROL_PRIMITIVES, dtype=np.float64)
        speed = np.clip(table[:, 0] * v_max, v_min, v_max)
        span = max(v_max - v_min, 1e-12)
        self._primitives = np.stack(
            [2.0 * (speed - v_min) / span - 1.0, np.clip(table[:, 1], -1.0, 1.0)], axis=1
        ).astype(np.float32)
        # the same metric as (v / v_max, phi / phi_max): scale a0 by (v_max - v_min) / 2 v_max
        self._metric = np.array([span / (2.0 * max(v_max, 1e-12)), 1.0], dtype=np.float32)

    def reset(self, seed: int | np.random.SeedSequence | None = None) -> None:
        """Nothing to forget: the actor has no memory and no randomness."""

    def act(self, observations: NDArray[Any]) -> NDArray[Any]:
        """Actions for a batch of observations ``(..., obs_dim)`` (for the vector env
        ``(num_envs, n_agents, obs_dim)``): float32 ``(..., width)``, or int64 ``(...)`` in
        ``"discrete"`` mode."""
        raw = self.weights.forward(observations)
        if self.mode == "control":
            return np.ascontiguousarray(raw[..., :2])
        if self.mode == "hybrid":
            if self.calls_planner:
                return raw
            out = np.empty((*raw.shape[:-1], 3), dtype=np.float32)
            out[..., :2] = raw
            out[..., 2] = -1.0
            return out
        # discrete: the nearest primitive, or the planner where a hybrid actor asks for it
        delta = (raw[..., None, :2] - self._primitives) * self._metric
        nearest = np.argmin(np.einsum("...kc,...kc->...k", delta, delta), axis=-1)
        if self.calls_planner:
            nearest = np.where(raw[..., 2] > 0.0, PLANNER_ACTION, nearest)
        return nearest.astype(np.int64)

    def __call__(self, observations: Mapping[str, Any]) -> dict[str, Any]:
        names = list(observations)
        for agent in names:
            if agent not in self.agents:
                raise ValueError(
                    f"LearnedPolicy does not drive {agent!r}; it drives {', '.join(self.agents)}"
                )
        if not names:
            return {}
        actions = self.act(np.stack([np.asarray(observations[a]) for a in names]))
        if self.mode == "discrete":
            return {a: int(v) for a, v in zip(names, actions, strict=True)}
        return {a: actions[k].copy() for k, a in enumerate(names)}

    def __repr__(self) -> str:
        source = self.name or "custom weights"
        return (
            f"LearnedPolicy({source!r}, trained in {self.weights.action_mode!r}, env {self.mode!r})"
        )
