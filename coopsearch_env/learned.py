"""Trained policies, evaluated by the Rust core (torch is never imported).

``baselines/train.py`` trains a parameter-sharing PPO actor and exports it to an ``.npz``
file: the layers of the actor's MLP, their activations, the observation normalisation (if
the trainer used one) and a JSON record of how it was made (config, action mode, training
command, steps, wall time, library versions). :class:`LearnedPolicy` runs that actor
deterministically (the Gaussian's mean, clipped to ``[-1, 1]``) in the core
(``_core.LearnedActor``): float32 arithmetic in one fixed order, so an agent's action
depends on its own observation and the weights alone, bit for bit, in any batch, with any
number of threads and on any machine.

A policy file is untrusted input: :func:`load_weights` checks every member's declared
shape and dtype from its header before reading it (so a small file cannot inflate into
gigabytes), then every value (finite weights, at most ``1e6`` in magnitude, variances
``>= 0``, ...); any bad file is a ``ValueError`` that names the file and the problem.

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
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from coopsearch_env import _core
from coopsearch_env._scripted import driven_agents
from coopsearch_env.actions import PLANNER_ACTION
from coopsearch_env.config import CoopSearchConfig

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
    "resolve_weights",
    "save_weights",
    "shipped_path",
]

#: The format tag of the exported files.
FORMAT = "coopsearch-mlp-v1"
#: Where the shipped weights live.
WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
#: Shipped policy names and the action mode each was trained in.
SHIPPED: dict[str, str] = {"learned": "control", "learned-hybrid": "hybrid"}
#: How to train the shipped policies when their files are missing: the commands that made them
#: (recorded inside each file, ``metadata["command"]``), with ``--features none`` spelled out
#: (it was the default then) and an export.
TRAIN_COMMANDS: dict[str, str] = {
    "learned": "python baselines/train.py --learner lean --suite --action-mode control "
    "--num-envs 4 --imitate 700000 --imitate-epochs 30 --critic-warmup 3 --log-std-init -1.5 "
    "--learning-rate 3e-4 --total-steps 6000000 --eval-every 500000 --eval-episodes 32 "
    "--features egocentric --config obs_rays=16 --config obs_prior=true --seed 2 "
    "--out results/train/learned --export coopsearch_env/weights/learned.npz",
    "learned-hybrid": "python baselines/train.py --learner lean --suite --action-mode hybrid "
    "--init-from baselines/runs/learned/seed2.npz --freeze-controls --log-std-init -5 "
    "--gate-log-std -0.5 --gate-bias 0 --critic-warmup 2 --plan-cost 0.002 --num-envs 4 "
    "--total-steps 1600000 --eval-every 400000 --eval-episodes 16 --features egocentric "
    "--config obs_rays=16 --config obs_prior=true --seed 2 --out results/train/learned-hybrid "
    "--export coopsearch_env/weights/learned-hybrid.npz --export-which final",
}

# the core's constants (their one source): feature bins and scales, activations, limits
_CONSTANTS: dict[str, Any] = _core.learned_constants()
#: Activations an exported layer may use.
ACTIVATIONS: tuple[str, ...] = tuple(_CONSTANTS["activations"])
_TRAINED_MODES = ("control", "hybrid")


#: Observation features an actor may be trained on: the observation as the env gives it, or
#: with :func:`egocentric_features` appended.
FEATURES: tuple[str, ...] = ("none", "egocentric")
#: Egocentric map bins: angular sectors around the heading, and ring edges in metres.
SECTORS: int = int(_CONSTANTS["sectors"])
RINGS_M: tuple[float, ...] = tuple(_CONSTANTS["rings_m"])
#: Directions (relative to the heading) of the wall distances, and their scale in metres.
RAY_ANGLES: tuple[float, ...] = tuple(_CONSTANTS["ray_angles"])
RAY_SCALE_M: float = float(_CONSTANTS["ray_scale_m"])
#: Scale (m) of the egocentric target offsets.
TARGET_SCALE_M: float = float(_CONSTANTS["target_scale_m"])
#: Most layers, inputs or outputs of a layer, and weights and biases of an exported actor;
#: the largest magnitude of a weight, bias or observation mean.
MAX_LAYERS: int = int(_CONSTANTS["max_layers"])
MAX_WIDTH: int = int(_CONSTANTS["max_width"])
MAX_PARAMETERS: int = int(_CONSTANTS["max_parameters"])
MAX_ABS_PARAMETER: float = float(_CONSTANTS["max_abs_parameter"])


@dataclass(frozen=True)
class ObsLayout:
    """What :func:`egocentric_features` needs to decode an observation: the area, the grid,
    the neighbour slots ``k``, the targets ``m``, the perception radius, and the optional
    parts at the observation's end: ``rays`` range readings (``obs_rays``) and the prior map
    (``obs_prior``)."""

    width: float
    height: float
    nx: int
    ny: int
    k: int
    m: int
    radius: float
    rays: int = 0
    prior: bool = False

    @classmethod
    def from_config(cls, config: Any) -> ObsLayout:
        """From a ``CoopSearchConfig`` (or its ``to_dict()``)."""

        def get(key: str, default: Any = None) -> Any:
            if isinstance(config, Mapping):
                return config.get(key, default)
            return getattr(config, key, default)

        radius = get("neighbor_radius")
        return cls(
            width=float(get("width")),
            height=float(get("height")),
            nx=int(get("grid")[0]),
            ny=int(get("grid")[1]),
            k=int(get("obs_neighbors")),
            m=int(get("n_targets")),
            radius=float(get("sensor_radius") if radius is None else radius),
            rays=int(get("obs_rays", 0)),
            prior=bool(get("obs_prior", False)),
        )

    def observation_config(self) -> dict[str, Any]:
        """The config fields that give observations of this layout's optional parts."""
        return {"obs_rays": self.rays, "obs_prior": self.prior}

    def __post_init__(self) -> None:
        _ = self._native  # checks the geometry (finite positive sides, cells, slots)

    def __getstate__(self) -> dict[str, Any]:
        return _fields_only(self)

    @cached_property
    def _native(self) -> _core.FeatureLayout:
        return _core.FeatureLayout(
            self.width,
            self.height,
            self.nx,
            self.ny,
            self.k,
            self.m,
            rays=self.rays,
            prior=self.prior,
        )

    @property
    def obs_dim(self) -> int:
        return int(self._native.obs_dim)

    @property
    def extra_dim(self) -> int:
        """Entries :func:`egocentric_features` appends."""
        return int(self._native.extra_dim)


def _fields_only(instance: Any) -> dict[str, Any]:
    """The pickled state of a frozen dataclass: its fields, not the core objects cached
    beside them (rebuilt on first use)."""
    return {k: v for k, v in vars(instance).items() if not k.startswith("_")}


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

    Computed by the core (the same code for the trainer and the exported actor), in float32
    (the mean and mass sums in float64, cell by cell in the map's order) with a pure-Rust
    ``atan2``, so each row's features are the same bits in any batch and on any machine.
    Observations must be finite.
    """
    x = np.asarray(obs, dtype=np.float32)
    if x.ndim != 2 or x.shape[1] != layout.obs_dim:
        raise ValueError(f"observations must have shape (B, {layout.obs_dim}), got {x.shape}")
    return layout._native.features(np.ascontiguousarray(x))


def _as_float32(name: str, value: Any) -> NDArray[np.float32]:
    """``value`` as a C-contiguous float32 array, from a real floating-point array only: a
    complex, integer or boolean one is refused, not cast."""
    array = np.asarray(value)
    if array.dtype.kind != "f":
        raise ValueError(
            f"{name} has dtype {array.dtype}; allowed: float16, float32 or float64 (complex, "
            "integer and other arrays are not cast)"
        )
    if array.dtype != np.float32:
        with np.errstate(over="ignore", invalid="ignore"):
            cast = array.astype(np.float32)
        beyond = np.isfinite(array) & ~np.isfinite(cast)
        if beyond.any():
            at = tuple(int(i) for i in np.argwhere(beyond)[0])
            raise ValueError(
                f"{name} entry {at} is {float(array[at]):g}, beyond float32; weights, biases "
                f"and means must be finite and at most {MAX_ABS_PARAMETER:g} in magnitude"
            )
        array = cast
    return np.ascontiguousarray(array)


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
        if self.action_mode not in _TRAINED_MODES:
            raise ValueError(
                f"action_mode {self.action_mode!r}; allowed: {', '.join(_TRAINED_MODES)}"
            )
        # the layers, their shapes, activations and values, and the normalisation: the core
        # checks them all as it takes them
        _ = self._actor
        if self.action_dim != (2 if self.action_mode == "control" else 3):
            raise ValueError(
                f"an actor trained in {self.action_mode!r} mode gives {self.action_dim} "
                "outputs; expected 2 (control) or 3 (hybrid)"
            )

    def __getstate__(self) -> dict[str, Any]:
        return _fields_only(self)

    @cached_property
    def _actor(self) -> _core.LearnedActor:
        normalisation: dict[str, Any] = {}
        if self.obs_mean is not None or self.obs_var is not None:
            if self.obs_mean is None or self.obs_var is None:
                raise ValueError("obs_mean and obs_var come together")
            normalisation = {
                "obs_mean": _as_float32("obs_mean", self.obs_mean),
                "obs_var": _as_float32("obs_var", self.obs_var),
                "obs_epsilon": float(self.obs_epsilon),
                "obs_clip": float(self.obs_clip),
            }
        layout = None
        if self.features == "egocentric" and self.layout is not None:
            layout = self.layout._native
        return _core.LearnedActor(
            [_as_float32(f"weights[{k}]", w) for k, w in enumerate(self.weights)],
            [_as_float32(f"biases[{k}]", b) for k, b in enumerate(self.biases)],
            [str(a) for a in self.activations],
            layout=layout,
            **normalisation,
        )

    @property
    def input_dim(self) -> int:
        """Entries the network takes (the observation and its features)."""
        return int(self._actor.input_dim)

    @property
    def obs_dim(self) -> int:
        """Entries of the env's observation."""
        return int(self._actor.obs_dim)

    @property
    def action_dim(self) -> int:
        return int(self._actor.action_dim)

    def observation_config(self) -> dict[str, Any]:
        """The config fields of the optional observation parts this actor was trained on
        (``obs_rays``, ``obs_prior``); empty for an actor without a recorded layout."""
        return {} if self.layout is None else self.layout.observation_config()

    def forward(self, obs: NDArray[Any]) -> NDArray[np.float32]:
        """Deterministic actions ``(..., action_dim)`` in ``[-1, 1]`` for finite observations
        ``(..., obs_dim)``, computed by the core: float32 arithmetic in a fixed order (see
        ``rust/core/src/learned/mlp.rs``), so each row's actions are the same bits whatever
        the batch, the threads and the machine."""
        x = np.asarray(obs, dtype=np.float32)
        if x.shape[-1:] != (self.obs_dim,):
            raise ValueError(
                f"observations must end in ({self.obs_dim},), the size this policy was "
                f"trained on, got shape {x.shape}"
            )
        lead = x.shape[:-1]
        out = self._actor.forward(np.ascontiguousarray(x.reshape(-1, self.obs_dim)))
        return out.reshape(*lead, self.action_dim)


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


#: Members a policy file may have (two per layer and a few more), the largest zip directory
#: (the list of members), and the largest text member (JSON of the metadata, the config, the
#: command), in bytes as stored.
MAX_MEMBERS = 2 * MAX_LAYERS + 32
MAX_DIRECTORY_BYTES = 2**20
MAX_TEXT_BYTES = 4 * 2**20
_ARRAY_DTYPES = ("float16", "float32", "float64")


class _BadFile(ValueError):
    """What is wrong with a policy file (:func:`_read` adds the file's name)."""


def _read(source: Path) -> LearnedWeights:
    try:
        return _parse(source)
    except _BadFile as exc:
        raise ValueError(f"policy file {str(source)!r}: {exc}") from None
    except Exception as exc:  # untrusted input: any failure to read it names the file
        raise ValueError(
            f"policy file {str(source)!r} is not a usable exported policy: "
            f"{type(exc).__name__}: {exc}"
        ) from exc


def _parse(source: Path) -> LearnedWeights:
    with open(source, "rb") as raw:
        if raw.seek(0, 2) == 0:
            raise _BadFile("the file is empty (0 bytes)")
        raw.seek(0)
        handle = _BoundedReads(raw, MAX_DIRECTORY_BYTES)
        with zipfile.ZipFile(handle) as archive:
            handle.limit = None  # the directory is read: members are read as checked
            count = len(archive.infolist())
            if count > MAX_MEMBERS:
                raise _BadFile(f"it lists {count} members; a policy file has at most {MAX_MEMBERS}")
            reader = _Members(archive)
            if not reader.has("format") or reader.text("format") != FORMAT:
                raise _BadFile(f"not an exported coopsearch policy (format {FORMAT!r})")
            n_layers = reader.integer("n_layers")
            if not 1 <= n_layers <= MAX_LAYERS:
                raise _BadFile(f"n_layers {n_layers}; allowed: 1 to {MAX_LAYERS}")
            layers = [(f"weight_{k}", 2) for k in range(n_layers)]
            layers += [(f"bias_{k}", 1) for k in range(n_layers)]
            normalised = reader.has("obs_mean") or reader.has("obs_var")
            stats = [("obs_mean", 1), ("obs_var", 1)] if normalised else []
            # every array's declared shape and dtype before any is read
            declared = {name: reader.array_header(name, ndim) for name, ndim in layers + stats}
            total = sum(int(np.prod(shape)) for name, shape in declared.items() if name[0] != "o")
            if total > MAX_PARAMETERS:
                raise _BadFile(
                    f"its layers declare {total} weights and biases; an exported actor has at "
                    f"most {MAX_PARAMETERS}"
                )
            arrays = {name: _as_float32(name, reader.array(name)) for name in declared}
            extra: dict[str, Any] = {}
            if reader.has("features"):
                extra["features"] = reader.text("features")
            if reader.has("feature_layout"):
                fields = reader.json("feature_layout")
                if not isinstance(fields, dict):
                    raise _BadFile("feature_layout must be a JSON object")
                try:
                    extra["layout"] = ObsLayout(**fields)
                except (TypeError, ValueError) as exc:
                    raise _BadFile(f"feature_layout {fields}: {exc}") from None
            if normalised:
                extra |= {
                    "obs_mean": arrays["obs_mean"],
                    "obs_var": arrays["obs_var"],
                    "obs_clip": reader.real("obs_clip"),
                    "obs_epsilon": reader.real("obs_epsilon"),
                }
            activations = reader.json("activations")
            if not isinstance(activations, list) or not all(
                isinstance(a, str) for a in activations
            ):
                raise _BadFile("activations must be a JSON list of names")
            metadata = reader.json("metadata")
            if not isinstance(metadata, dict):
                raise _BadFile("metadata must be a JSON object")
            try:
                return LearnedWeights(
                    weights=tuple(arrays[f"weight_{k}"] for k in range(n_layers)),
                    biases=tuple(arrays[f"bias_{k}"] for k in range(n_layers)),
                    activations=tuple(activations),
                    action_mode=reader.text("action_mode"),
                    metadata=metadata,
                    **extra,
                )
            except ValueError as exc:
                raise _BadFile(str(exc)) from None


class _BoundedReads:
    """A binary file whose reads, while ``limit`` is set, take at most ``limit`` bytes at
    once: ``zipfile`` reads a zip's whole directory in one read of the size the file
    declares, and builds a record per member listed (a small file can list millions)."""

    def __init__(self, handle: Any, limit: int | None) -> None:
        self._handle = handle
        self.limit = limit

    def read(self, size: int | None = -1) -> bytes:
        if self.limit is not None:
            wanted = size
            if wanted is None or wanted < 0:
                here = self._handle.tell()
                wanted = self._handle.seek(0, 2) - here
                self._handle.seek(here)
            if wanted > self.limit:
                raise _BadFile(
                    f"its zip directory takes {wanted} bytes; a policy file's takes at most "
                    f"{self.limit}"
                )
        data: bytes = self._handle.read(size)
        return data

    def __getattr__(self, name: str) -> Any:
        return getattr(self._handle, name)  # seek, tell, seekable, ...


class _Members:
    """The ``.npy`` members of a policy's zip, read only after their headers pass."""

    def __init__(self, archive: zipfile.ZipFile) -> None:
        self._archive = archive
        self._names = {info.filename for info in archive.infolist()}

    def has(self, key: str) -> bool:
        return f"{key}.npy" in self._names

    def _open(self, key: str) -> tuple[Any, tuple[int, ...], bool, np.dtype[Any]]:
        if not self.has(key):
            raise _BadFile(f"it has no {key!r} entry")
        stream = self._archive.open(f"{key}.npy")
        version = np.lib.format.read_magic(stream)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(stream)
        elif version == (2, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(stream)
        else:
            raise _BadFile(f"{key}: .npy format version {version}; allowed: (1, 0), (2, 0)")
        return stream, tuple(int(d) for d in shape), bool(fortran), dtype

    def array_header(self, key: str, ndim: int) -> tuple[int, ...]:
        """The declared shape of array ``key`` (``ndim`` dimensions, each 1 to
        :data:`MAX_WIDTH`, a real floating dtype), checked without reading its data."""
        stream, shape, _, dtype = self._open(key)
        stream.close()
        if dtype.name not in _ARRAY_DTYPES:
            raise _BadFile(
                f"{key} has dtype {dtype}; allowed: {', '.join(_ARRAY_DTYPES)} (complex, "
                "integer and other arrays are not cast)"
            )
        if len(shape) != ndim or not all(1 <= d <= MAX_WIDTH for d in shape):
            raise _BadFile(
                f"{key} has shape {shape}; allowed: {ndim} dimension{'s' * (ndim > 1)} of 1 to "
                f"{MAX_WIDTH} entries"
            )
        return shape

    def _read(self, key: str, check: Any) -> NDArray[Any]:
        stream, shape, fortran, dtype = self._open(key)
        with stream:
            check(shape, dtype)
            count = int(np.prod(shape))
            data = stream.read(count * dtype.itemsize)
            if len(data) != count * dtype.itemsize:
                raise _BadFile(
                    f"{key} is truncated ({len(data)} of {count * dtype.itemsize} bytes)"
                )
            if stream.read(1):  # (also makes zipfile check the member's CRC)
                raise _BadFile(f"{key} holds more data than its header declares")
        flat: NDArray[Any] = np.frombuffer(data, dtype=dtype)
        array: NDArray[Any] = flat.reshape(shape, order="F" if fortran else "C").copy()
        return array

    def array(self, key: str) -> NDArray[Any]:
        return self._read(key, lambda shape, dtype: None)  # header checked by array_header

    def _scalar(self, key: str, kinds: str, what: str) -> Any:
        def check(shape: tuple[int, ...], dtype: np.dtype[Any]) -> None:
            if shape != () or dtype.kind not in kinds or dtype.hasobject:
                raise _BadFile(f"{key} must be {what}, not a {dtype} array of shape {shape}")
            if dtype.itemsize > MAX_TEXT_BYTES:
                raise _BadFile(f"{key} takes {dtype.itemsize} bytes; at most {MAX_TEXT_BYTES}")

        return self._read(key, check)[()]

    def text(self, key: str) -> str:
        return str(self._scalar(key, "U", "a text (0-d unicode array)"))

    def json(self, key: str) -> Any:
        text = self.text(key)
        try:
            return json.loads(text)
        except (ValueError, RecursionError) as exc:
            raise _BadFile(f"{key} is not valid JSON: {exc}") from None

    def integer(self, key: str) -> int:
        return int(self._scalar(key, "iu", "an integer (0-d array)"))

    def real(self, key: str) -> float:
        return float(self._scalar(key, "fiu", "a real number (0-d array)"))


def shipped_path(name: str) -> Path:
    """The file of a shipped policy (``"learned"`` or ``"learned-hybrid"``)."""
    if name not in SHIPPED:
        raise ValueError(f"unknown shipped policy {name!r}; allowed: {', '.join(SHIPPED)}")
    return WEIGHTS_DIR / f"{name}.npz"


def resolve_weights(weights: str | Path | LearnedWeights) -> LearnedWeights:
    """``weights`` as :class:`LearnedWeights`: a shipped name, an ``.npz`` path, or as it is."""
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
    """A trained actor driving agents of a coopsearch env, without torch (inference in the core).

    Args:
        env: a coopsearch ``ParallelEnv`` (``possible_agents``, ``observation_space(agent)``,
            ``action_space(agent)``) or a :class:`~coopsearch_env.vector.CoopSearchVectorEnv`
            (``single_observation_space``, ``single_action_space``; use :meth:`act`).
        seed: accepted for the common policy interface; the policy is deterministic (the
            mean action), so it changes nothing.
        weights: ``"learned"`` or ``"learned-hybrid"`` (the shipped files), the path of an
            ``.npz`` exported by ``baselines/train.py``, or :class:`LearnedWeights`.
        agents: the agents this policy drives (default: all of them).
        shield: pass the actor's controls through the core's safety filter (our addition,
            the collision checks random search makes, ``rust/core/src/controllers/shield.rs``):
            a control that would leave the car without a free full-lock turning circle after
            the step becomes the nearest one that keeps it, so no agent pins itself on a wall
            or obstacle; every safe control is kept bit for bit. It reads the driven env's
            poses and obstacles, so :meth:`act` must get that env's current observations.
            ``False``: the network alone. Continuous modes only (``"discrete"`` acts
            unfiltered).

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
        shield: bool = True,
    ) -> None:
        self.weights = resolve_weights(weights)
        self.name = weights if isinstance(weights, str) else None
        if hasattr(env, "single_action_space"):  # the vector env
            space = env.single_action_space
            obs_space = env.single_observation_space
            self.agents = list(getattr(env, "possible_agents", []))
        else:
            self.agents = names = driven_agents(env, agents)
            space = env.action_space(names[0])
            obs_space = env.observation_space(names[0])
        self.mode = _env_mode(env, space)
        self.shield = bool(shield) and self.mode != "discrete"
        # the shield reads this env's core (poses, the episode's obstacles) at every call
        self._env = getattr(env, "unwrapped", env)
        self._vector = hasattr(env, "single_action_space")
        possible = list(getattr(self._env, "possible_agents", self.agents))
        self._index = {a: possible.index(a) for a in self.agents if a in possible}
        self.action_space = space
        obs_dim = int(np.prod(obs_space.shape))
        if obs_dim != self.weights.obs_dim:
            raise ValueError(
                f"the env's observations have {obs_dim} entries, this policy was trained on "
                f"{self.weights.obs_dim} (obs_dim = 6 + nx ny + 6 obs_neighbors + 4 n_targets "
                "+ 1 + obs_rays + nx ny if obs_prior: keep grid, obs_neighbors, n_targets, "
                f"obs_rays and obs_prior as in training: {self.weights.observation_config()})"
            )
        self.calls_planner = self.weights.action_mode == "hybrid"
        config = getattr(getattr(env, "unwrapped", env), "config", None)
        if self.weights.features != "none" and config is not None:
            # decode the observation with this env's geometry (its area may differ)
            self.weights = replace(self.weights, layout=ObsLayout.from_config(config))
        # discrete mode acts by the primitive nearest its controls, which the core finds
        self._config_json = (config if config is not None else CoopSearchConfig()).to_core_json()

    @cached_property
    def _codec(self) -> _core.ControlCodec:
        """The core's control codec of this env's car, parsed once (rebuilt after unpickling)."""
        return _core.ControlCodec(self._config_json)

    @cached_property
    def _shield(self) -> _core.Shield:
        """The core's safety filter of this env (rebuilt after unpickling)."""
        return _core.Shield()

    def __getstate__(self) -> dict[str, Any]:
        return {k: v for k, v in vars(self).items() if k not in ("_codec", "_shield")}

    def _filtered(self, actions: NDArray[np.float32], agents: list[int] | None) -> NDArray[Any]:
        """``actions`` through the shield: the vector env's ``(num_envs, n_agents, width)``,
        or the rows of the ParallelEnv's agents ``agents`` (all of them in order if None)."""
        core = self._env.core
        if self._vector:
            return self._shield.filter_vector(core, np.ascontiguousarray(actions))
        rows = np.ascontiguousarray(actions.reshape(-1, actions.shape[-1]))
        if agents is None:
            if len(rows) != len(self._index):
                raise ValueError(
                    f"with the shield, act takes the env's current observations: one row per "
                    f"agent ({len(self._index)}), or agents=[index of each row]; got "
                    f"{len(rows)} rows (LearnedPolicy(..., shield=False) acts on any batch)"
                )
            agents = list(range(len(rows)))
        return self._shield.filter(core, rows, agents).reshape(actions.shape)

    def reset(self, seed: int | np.random.SeedSequence | None = None) -> None:
        """Nothing to forget: the actor has no memory and no randomness."""

    def act(self, observations: NDArray[Any], agents: list[int] | None = None) -> NDArray[Any]:
        """Actions for a batch of observations ``(..., obs_dim)`` (for the vector env
        ``(num_envs, n_agents, obs_dim)``): float32 ``(..., width)``, or int64 ``(...)`` in
        ``"discrete"`` mode. With the shield the observations must be the driven env's current
        ones; on a ParallelEnv, ``agents`` gives the agent index of each row (default: every
        agent, in order)."""
        raw = self.weights.forward(observations)
        if self.mode == "control":
            out = np.ascontiguousarray(raw[..., :2])
        elif self.mode == "hybrid":
            if self.calls_planner:
                out = raw
            else:
                out = np.empty((*raw.shape[:-1], 3), dtype=np.float32)
                out[..., :2] = raw
                out[..., 2] = -1.0
        if self.mode != "discrete":
            return self._filtered(out, agents) if self.shield else out
        # discrete: the nearest primitive, or the planner where a hybrid actor asks for it
        controls = np.ascontiguousarray(raw[..., :2].reshape(-1, 2), dtype=np.float32)
        nearest = self._codec.nearest_primitives(controls).reshape(raw.shape[:-1])
        if self.calls_planner:
            nearest = np.where(raw[..., 2] > 0.0, PLANNER_ACTION, nearest)
        chosen: NDArray[np.int64] = nearest.astype(np.int64)
        return chosen

    def __call__(self, observations: Mapping[str, Any]) -> dict[str, Any]:
        names = list(observations)
        for agent in names:
            if agent not in self.agents:
                raise ValueError(
                    f"LearnedPolicy does not drive {agent!r}; it drives {', '.join(self.agents)}"
                )
        if not names:
            return {}
        actions = self.act(
            np.stack([np.asarray(observations[a]) for a in names]),
            [self._index[a] for a in names],
        )
        if self.mode == "discrete":
            return {a: int(v) for a, v in zip(names, actions, strict=True)}
        return {a: actions[k].copy() for k, a in enumerate(names)}

    def __repr__(self) -> str:
        source = self.name or "custom weights"
        return (
            f"LearnedPolicy({source!r}, trained in {self.weights.action_mode!r}, env {self.mode!r})"
        )
