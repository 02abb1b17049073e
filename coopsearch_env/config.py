"""The environment's configuration: one frozen dataclass mirroring the Rust ``Config``.

The Rust core owns its fields: their defaults and allowed values come from its schema
(``_core.config_schema_json``) and their validation from ``_core.validate_config_json``. This
module checks the types of the values (so that an error names the field and what it takes
before any JSON is written), checks the Python-only fields, rejects unknown names before
anything reaches Rust, applies presets, and keeps the values the core normalised.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import json
import math
import numbers
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from coopsearch_env import _core

__all__ = [
    "ACTION_MODES",
    "PYTHON_ONLY_FIELDS",
    "RENDER_MODES",
    "RUST_FIELDS",
    "CoopSearchConfig",
]

#: The core's schema of its config: name -> ``name``, ``type``, ``default``, ``allowed`` (the
#: text of its errors) and the range as data (``int``, ``float`` with ``open``, or ``choice``).
_SCHEMA: dict[str, dict[str, Any]] = {
    entry["name"]: entry for entry in json.loads(_core.config_schema_json())
}


def _frozen(value: Any) -> Any:
    """JSON lists as tuples (the dataclass's types)."""
    return tuple(_frozen(v) for v in value) if isinstance(value, list) else value


#: The core's default of every Rust field, as the dataclass holds it.
_DEFAULTS: dict[str, Any] = {name: _frozen(entry["default"]) for name, entry in _SCHEMA.items()}


# The choices of each enum field, written out for type checkers; tests check them against the
# schema's, which is what values are checked against.
MapSharing = Literal["none", "perceived", "global"]
RewardMode = Literal["individual", "team"]
Spawn = Literal["random", "edge", "explicit"]
ActionMode = Literal["hybrid", "control", "discrete"]
PlannerVariant = Literal["tuned", "paper"]
PlannerCost = Literal["frechet", "hull", "uncertainty"]
PlannerSampling = Literal["importance", "uniform"]
NeighborGuess = Literal["rrt", "constant_velocity"]
TargetMotion = Literal["static", "random_walk", "waypoints"]
RenderMode = Literal["rgb_array", "human"]

#: Action modes: "hybrid" (controls plus "use the IDC planner"), "control", "discrete".
ACTION_MODES: tuple[str, ...] = tuple(_SCHEMA["action_mode"]["choice"])
#: Render modes; ``None`` (no rendering) is allowed as well.
RENDER_MODES: tuple[str, ...] = ("rgb_array", "human")

#: Alternative spellings accepted by :meth:`CoopSearchConfig.from_kwargs`.
#: ``max_cycles`` is PettingZoo's name for the episode length (its ``max_cycles_test`` and
#: registry pass it).
ALIASES: dict[str, str] = {"max_cycles": "max_steps"}


@dataclass(frozen=True)
class CoopSearchConfig:
    """Every setting of the environment. Defaults are those of the Rust core's schema (SPEC.md).

    Build it with :meth:`from_kwargs` (which applies ``preset`` and validates every field in
    the Rust core); the plain constructor validates too but takes the fields as given, so
    ``preset`` then only records which preset they came from.

    Geometry is in metres, time in seconds, angles in radians.
    """

    # --- fields of the Rust ``Config`` (same names; the defaults are the core's) -------------
    n_agents: int = _DEFAULTS["n_agents"]
    n_targets: int = _DEFAULTS["n_targets"]
    width: float = _DEFAULTS["width"]
    height: float = _DEFAULTS["height"]
    grid: tuple[int, int] = _DEFAULTS["grid"]  # (nx, ny)
    dt: float = _DEFAULTS["dt"]
    max_steps: int = _DEFAULTS["max_steps"]
    v_min: float = _DEFAULTS["v_min"]
    v_max: float = _DEFAULTS["v_max"]
    phi_max: float = _DEFAULTS["phi_max"]
    wheelbase: float = _DEFAULTS["wheelbase"]
    sensor_radius: float = _DEFAULTS["sensor_radius"]
    neighbor_radius: float | None = _DEFAULTS["neighbor_radius"]  # None: equal to sensor_radius
    sigma: float = _DEFAULTS["sigma"]
    sigma_heading: float = _DEFAULTS["sigma_heading"]
    sigma_speed: float = _DEFAULTS["sigma_speed"]
    collision_distance: float = _DEFAULTS["collision_distance"]
    tau: float = _DEFAULTS["tau"]
    tau_target: float = _DEFAULTS["tau_target"]
    detection_probability: float = _DEFAULTS["detection_probability"]
    map_sharing: MapSharing = _DEFAULTS["map_sharing"]
    reward_mode: RewardMode = _DEFAULTS["reward_mode"]
    reward_uncertainty: float = _DEFAULTS["reward_uncertainty"]
    reward_target: float = _DEFAULTS["reward_target"]
    penalty_agent_collision: float = _DEFAULTS["penalty_agent_collision"]
    penalty_obstacle_collision: float = _DEFAULTS["penalty_obstacle_collision"]
    obstacles: tuple[dict[str, Any], ...] = _DEFAULTS["obstacles"]
    # `cluttered`: obstacles generated per episode besides `obstacles` (README "Scenario suite")
    # [min, max] generated per episode; (0, 0): none
    clutter_count: tuple[int, int] = _DEFAULTS["clutter_count"]
    # [min, max] m: diameter or longer side
    clutter_size: tuple[float, float] = _DEFAULTS["clutter_size"]
    # m kept from each other, the walls and edge/explicit starts
    clutter_gap: float = _DEFAULTS["clutter_gap"]
    # circle, rect, polygon weights
    clutter_shapes: tuple[float, float, float] = _DEFAULTS["clutter_shapes"]
    # the generator's version: a version's layouts never change
    clutter_version: int = _DEFAULTS["clutter_version"]
    spawn: Spawn = _DEFAULTS["spawn"]
    spawn_spacing: float = _DEFAULTS["spawn_spacing"]
    start_poses: tuple[tuple[float, float, float], ...] = _DEFAULTS["start_poses"]
    scan_substeps: int = _DEFAULTS["scan_substeps"]
    obs_neighbors: int = _DEFAULTS["obs_neighbors"]
    obs_rays: int = _DEFAULTS["obs_rays"]  # range-sensor rays: the `rays` part (0: no such part)
    # m, the range of each ray (`rays` holds distance / range)
    obs_ray_range: float = _DEFAULTS["obs_ray_range"]
    terminate_on_all_detected: bool = _DEFAULTS["terminate_on_all_detected"]
    pixels_per_meter: float = _DEFAULTS["pixels_per_meter"]
    # the IDC planner (SPEC section 8; the measured reasons for these defaults: docs/planner.md)
    # "paper": the literal algorithm, no tuning
    planner_variant: PlannerVariant = _DEFAULTS["planner_variant"]
    planner_nodes: int = _DEFAULTS["planner_nodes"]  # l: RRT nodes per decision
    planner_branches: int = _DEFAULTS["planner_branches"]  # d: candidate root-to-leaf branches
    # controls tried per RRT extension
    planner_control_samples: int = _DEFAULTS["planner_control_samples"]
    # env steps an RRT edge holds its control
    planner_duration_steps: tuple[int, int] = _DEFAULTS["planner_duration_steps"]
    planner_cost: PlannerCost = _DEFAULTS["planner_cost"]
    planner_weight_frechet: float = _DEFAULTS["planner_weight_frechet"]
    planner_weight_hull: float = _DEFAULTS["planner_weight_hull"]
    planner_weight_uncertainty: float = _DEFAULTS["planner_weight_uncertainty"]
    # same-step distance to guesses; 0 = the paper's
    planner_weight_separation: float = _DEFAULTS["planner_weight_separation"]
    planner_sampling: PlannerSampling = _DEFAULTS["planner_sampling"]
    replan_every: int = _DEFAULTS["replan_every"]  # env steps a plan is followed before replanning
    neighbor_guess: NeighborGuess = _DEFAULTS["neighbor_guess"]
    guess_nodes: int = _DEFAULTS["guess_nodes"]  # nodes of each guessed neighbour branch
    # the scenario suite (SPEC section 11; README "Scenario suite")
    # `hotspots`: targets from seeded clusters, and a prior map every agent knows
    hotspot_clusters: int = _DEFAULTS["hotspot_clusters"]  # 0: uniform targets, flat prior
    hotspot_spread: float = _DEFAULTS["hotspot_spread"]  # standard deviation of each cluster, m
    # share of the targets drawn from the clusters
    hotspot_weight: float = _DEFAULTS["hotspot_weight"]
    obs_prior: bool = _DEFAULTS["obs_prior"]  # observations and state end with the `prior` part
    render_prior: bool = _DEFAULTS["render_prior"]  # render() tints the cells by the prior
    # `moving`: targets that move and bounce off walls and obstacles
    target_motion: TargetMotion = _DEFAULTS["target_motion"]
    target_speed: float = _DEFAULTS["target_speed"]  # m/s
    # largest heading change per step of a random walk, rad
    target_turn: float = _DEFAULTS["target_turn"]
    # the agents' actions, decoded by the core (SPEC section 7)
    action_mode: ActionMode = _DEFAULTS["action_mode"]
    # clip out-of-range Box actions instead of refusing them
    clip_actions: bool = _DEFAULTS["clip_actions"]

    # --- Python-only fields --------------------------------------------------------------------
    render_mode: RenderMode | None = None
    preset: str = "default"

    # not a config value: the normalised JSON handed to the core, cached at construction
    _core_json: str = field(default="", init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self._check_python_fields()
        core = _checked_fields({name: getattr(self, name) for name in RUST_FIELDS})
        try:
            normalised = _core.validate_config_json(json.dumps(core, allow_nan=False))
        except ValueError as exc:
            raise ValueError(_explain(exc, core)) from None
        object.__setattr__(self, "_core_json", normalised)

    # ------------------------------------------------------------------------------------------
    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> CoopSearchConfig:
        """Build a config from keyword arguments.

        ``preset`` (default ``"default"``) selects the starting point
        (``_core.preset_config_json``); every other keyword overrides one field of it.
        Unknown names raise :class:`ValueError` listing the allowed ones. ``max_cycles`` is
        accepted as an alias of ``max_steps``.
        """
        _reject_unknown(kwargs)
        kwargs = _resolve_aliases(kwargs)
        preset = kwargs.get("preset", "default")
        _check_preset(preset)
        base = json.loads(_core.preset_config_json(preset))
        return cls._from_core_dict(base, kwargs)

    def replace(self, **kwargs: Any) -> CoopSearchConfig:
        """A copy with some fields changed (no preset is re-applied)."""
        _reject_unknown(kwargs)
        kwargs = _resolve_aliases(kwargs)
        if "preset" in kwargs:
            _check_preset(kwargs["preset"])
        base = json.loads(self._core_json)
        python_fields = {name: getattr(self, name) for name in PYTHON_ONLY_FIELDS}
        return self._from_core_dict(base, {**python_fields, **kwargs})

    @classmethod
    def _from_core_dict(
        cls, base: Mapping[str, Any], overrides: Mapping[str, Any]
    ) -> CoopSearchConfig:
        python_values = {k: v for k, v in overrides.items() if k in PYTHON_ONLY_FIELDS}
        # Python-only fields first: their messages should not be hidden behind a Rust one.
        _check_python_values(python_values)
        given = _checked_fields({k: v for k, v in overrides.items() if k in RUST_FIELDS})
        core = {**base, **given}
        try:
            normalised = json.loads(_core.validate_config_json(json.dumps(core, allow_nan=False)))
        except ValueError as exc:
            raise ValueError(_explain(exc, given)) from None
        extra = sorted(set(normalised) - set(RUST_FIELDS))
        if extra:
            raise RuntimeError(
                f"the native core returned config fields unknown to the Python package: {extra}; "
                "coopsearch_env.config is out of date with the Rust Config"
            )
        values = {name: _from_json(name, normalised[name]) for name in RUST_FIELDS}
        return cls(**values, **python_values)

    # ------------------------------------------------------------------------------------------
    def to_core_json(self) -> str:
        """The Rust ``Config`` as JSON (only the Rust fields), as normalised by the core."""
        return self._core_json

    def to_dict(self) -> dict[str, Any]:
        """Every field (Rust and Python-only) as plain Python values (lists, not tuples)."""
        out = self._core_dict()
        out.update({name: getattr(self, name) for name in PYTHON_ONLY_FIELDS})
        return out

    @property
    def effective_neighbor_radius(self) -> float:
        """The neighbour perception radius after resolving ``None`` to ``sensor_radius``."""
        return self.sensor_radius if self.neighbor_radius is None else self.neighbor_radius

    # ------------------------------------------------------------------------------------------
    def _core_dict(self) -> dict[str, Any]:
        return {name: _to_json(getattr(self, name)) for name in RUST_FIELDS}

    def __hash__(self) -> int:
        # the generated hash would fail on the obstacle dicts; the normalised JSON is equivalent
        return hash((self._core_json, *(getattr(self, n) for n in PYTHON_ONLY_FIELDS)))

    def _check_python_fields(self) -> None:
        _check_python_values({name: getattr(self, name) for name in PYTHON_ONLY_FIELDS})


# ----------------------------------------------------------------------------------------------
_ALL_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(CoopSearchConfig) if f.init)
#: Python-only fields (never sent to the core).
PYTHON_ONLY_FIELDS: tuple[str, ...] = ("render_mode", "preset")
#: Fields of the Rust ``Config``, in declaration order.
RUST_FIELDS: tuple[str, ...] = tuple(n for n in _ALL_FIELDS if n not in PYTHON_ONLY_FIELDS)

_RUST_DEFAULTS: dict[str, Any] = {name: entry["default"] for name, entry in _SCHEMA.items()}
_TUPLE_FIELDS = {name for name, entry in _SCHEMA.items() if entry["type"] == "int pair"}
_FLOAT_TUPLE_KINDS = {"tuple[float, float]": 2, "tuple[float, float, float]": 3}
_FLOAT_FIELDS = {
    f.name
    for f in dataclasses.fields(CoopSearchConfig)
    if f.type in ("float", "float | None") and f.name in RUST_FIELDS
}


def _resolve_aliases(kwargs: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(kwargs)
    for alias, name in ALIASES.items():
        if alias in out:
            value = out.pop(alias)
            checked = _check_field(name, value, label=f"{alias} (an alias of {name})")
            if name in out and _check_field(name, out[name]) != checked:
                raise ValueError(
                    f"{alias}={value!r} and {name}={out[name]!r} disagree; "
                    f"{alias} is an alias of {name}, give one of them"
                )
            out[name] = value
    return out


def _reject_unknown(kwargs: Mapping[str, Any]) -> None:
    unknown = [k for k in kwargs if k not in _ALL_FIELDS and k not in ALIASES]
    if not unknown:
        return
    hints = []
    for name in unknown:
        close = difflib.get_close_matches(str(name), _ALL_FIELDS, n=1)
        if close:
            hints.append(f"{name!r} (did you mean {close[0]!r}?)")
        else:
            hints.append(repr(name))
    allowed = ", ".join(_ALL_FIELDS + tuple(ALIASES))
    raise ValueError(f"unknown config field(s) {', '.join(hints)}; allowed fields: {allowed}")


def _check_preset(preset: object) -> None:
    names = list(_core.preset_names())
    if not isinstance(preset, str) or preset not in names:
        raise ValueError(
            f"preset={preset!r} is not a known preset; allowed values: "
            + ", ".join(repr(n) for n in names)
        )


def _check_python_values(values: Mapping[str, Any]) -> None:
    if "render_mode" in values:
        mode = values["render_mode"]
        if mode is not None and (not isinstance(mode, str) or mode not in RENDER_MODES):
            raise ValueError(
                f"render_mode={mode!r} is not supported; allowed values: None, "
                + ", ".join(repr(m) for m in RENDER_MODES)
            )
    if "preset" in values:
        _check_preset(values["preset"])


def _explain(error: ValueError, values: Mapping[str, Any]) -> str:
    """The core's message, prefixed with the offending field when the core did not name it.

    Range errors name their field; JSON type errors (a negative count, an unknown enum
    variant) come from the parser without it, so each given field is tried alone to find the
    culprit.
    """
    message = str(error)
    parsed = _PARSE_ERROR_RE.match(message)
    if parsed is not None and parsed.group(2) in _KINDS:
        # a parser error inside a field (an obstacle's contents): name the part, show the
        # value, say what the field takes; the JSON position means nothing to the caller
        path, name, detail = parsed.groups()
        shown = f"got {_shown(values[name])}: " if name in values else ""
        return (
            f"invalid config field `{path}`: {shown}{detail}; allowed "
            f"{_allowed(name, _KINDS[name])}"
        )
    if any(re.search(rf"\b{name}\b", message) for name in RUST_FIELDS):
        return message
    for name, value in values.items():
        if name not in RUST_FIELDS or value == _RUST_DEFAULTS.get(name, object()):
            continue
        try:
            _core.validate_config_json(json.dumps({name: value}))
        except ValueError:
            return f"invalid config field `{name}` = {value!r}: {message}"
    return message


def _to_json(value: object) -> object:
    """Tuples (and nested tuples) to lists, dicts copied: the JSON shape of a field."""
    if isinstance(value, Mapping):
        return {str(k): _to_json(v) for k, v in value.items()}
    if isinstance(value, (tuple, list)):
        return [_to_json(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def _from_json(name: str, value: Any) -> Any:
    """A normalised JSON value to the dataclass field's Python type."""
    if name in _TUPLE_FIELDS:
        return tuple(int(v) for v in value)
    if _KINDS.get(name) in _FLOAT_TUPLE_KINDS:
        return tuple(float(v) for v in value)
    if name == "obstacles":
        return tuple(dict(o) for o in value)
    if name == "start_poses":
        return tuple(tuple(float(c) for c in pose) for pose in value)
    if name in _FLOAT_FIELDS and value is not None and not isinstance(value, bool):
        return float(value)
    return value


# ---------------------------------------------------------------------------------- field types
# Every value is checked against its field's type here, before any JSON is written: the core's
# parser would report a wrong type without the allowed values (or the JSON encoder without the
# field). Ranges stay the core's: its schema gives the text of what each field takes, and its
# validation refuses a value out of range.

#: The names each enum field takes (the core's schema).
_CHOICES: dict[str, tuple[str, ...]] = {
    name: tuple(entry["choice"]) for name, entry in _SCHEMA.items() if entry["type"] == "choice"
}
#: Each Rust field's kind, from its annotation.
_KINDS: dict[str, str] = {
    f.name: str(f.type) for f in dataclasses.fields(CoopSearchConfig) if f.name in RUST_FIELDS
}
_PAIR_NAMES = {
    "grid": "[nx, ny]",
    "planner_duration_steps": "[min, max]",
    "clutter_count": "[min, max]",
}
#: The Literal types of the enum fields, whose names tests check against the schema's.
_LITERAL_TYPES = (
    "MapSharing",
    "RewardMode",
    "Spawn",
    "PlannerCost",
    "PlannerVariant",
    "PlannerSampling",
    "NeighborGuess",
    "TargetMotion",
    "ActionMode",
)
_OBSTACLE_FORMS = (
    '{"type": "circle", "center": [x, y], "radius": r}, '
    '{"type": "rect", "min": [x, y], "max": [x, y]} or '
    '{"type": "polygon", "vertices": [[x, y], ...]}'
)
_U64_MAX = 2**64 - 1
_PARSE_ERROR_RE = re.compile(
    r"invalid config: field `(([a-z_]+)[^`]*)`: (.*?)(?: at line \d+ column \d+)?$", re.S
)


class _Invalid(Exception):
    """A value of the wrong type (message: what was wrong, if more than the type)."""


def _checked_fields(values: Mapping[str, Any]) -> dict[str, Any]:
    """``values`` (Rust fields) as JSON-ready Python values, or a ValueError naming the first
    field of the wrong type, its value and what is allowed."""
    return {name: _check_field(name, value) for name, value in values.items()}


def _check_field(name: str, value: Any, label: str | None = None) -> Any:
    """One field's value as plain JSON-ready Python data (ints, floats, lists, dicts)."""
    kind = _KINDS[name]
    try:
        return _convert(name, kind, value)
    except _Invalid as exc:
        detail = f" ({exc})" if str(exc) else ""  # e.g. "(length 1)", "(not finite)"
        raise ValueError(
            f"invalid config field `{label or name}`: got {_shown(value)}{detail}, allowed "
            f"{_allowed(name, kind)}"
        ) from None


def _convert(name: str, kind: str, value: Any) -> Any:
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value.item()
    if kind == "int":
        return _integer(value)
    if kind == "float":
        return _real(value)
    if kind == "float | None":
        return None if value is None else _real(value)
    if kind == "bool":
        if not isinstance(value, (bool, np.bool_)):
            raise _Invalid
        return bool(value)
    if name in _CHOICES:
        if not isinstance(value, str) or value not in _CHOICES[name]:
            raise _Invalid
        return value
    if kind == "tuple[int, int]":
        items = _sequence(value, 2)
        return [_integer(v) for v in items]
    if kind in _FLOAT_TUPLE_KINDS:
        return [_real(v) for v in _sequence(value, _FLOAT_TUPLE_KINDS[kind])]
    if kind.startswith("tuple[tuple[float, float, float]"):  # start_poses
        poses = _sequence(value)
        return [[_real(c) for c in _sequence(p, 3)] for p in poses]
    if kind.startswith("tuple[dict"):  # obstacles: the core checks their contents
        out = []
        for index, item in enumerate(_sequence(value)):
            if not isinstance(item, Mapping):
                raise _Invalid(f"item {index} is a {type(item).__name__}, not a dict")
            try:
                out.append(_plain(item))
            except _Invalid as exc:
                raise _Invalid(f"item {index}: {exc}") from None
        return out
    raise AssertionError(f"no type check for config fields of type {kind}")  # pragma: no cover


def _integer(value: Any) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise _Invalid
    out = int(value)
    if not 0 <= out <= _U64_MAX:  # every count is unsigned; the core says how far it goes
        raise _Invalid("out of range")
    return out


def _real(value: Any) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise _Invalid
    try:
        out = float(value)
    except OverflowError:
        raise _Invalid("too large for a float") from None
    if not math.isfinite(out):
        raise _Invalid("not finite")
    return out


def _sequence(value: Any, length: int | None = None) -> list[Any]:
    if isinstance(value, np.ndarray):
        if value.ndim == 0:
            raise _Invalid
        value = list(value)
    if not isinstance(value, (list, tuple)):
        raise _Invalid
    if length is not None and len(value) != length:
        raise _Invalid(f"length {len(value)}")
    return list(value)


def _plain(value: Any) -> Any:
    """Nested JSON data with finite numbers (an obstacle's description)."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, (str, bool)) or value is None:
        return value
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return _real(value)
    raise _Invalid(f"holds {value!r} ({type(value).__name__})")


#: Types whose repr says what they are.
_EVIDENT_TYPES = (int, float, complex, str, bytes, list, tuple, dict, set, type(None), np.ndarray)


def _shown(value: Any) -> str:
    """``repr(value)``, shortened, with its type when the repr does not show it."""
    text = repr(value)
    text = text if len(text) <= 200 else text[:200] + "..."
    if type(value) in _EVIDENT_TYPES or isinstance(value, np.generic):
        return text
    return f"{text} ({type(value).__name__})"


@functools.cache
def _allowed(name: str, kind: str) -> str:
    """What field ``name`` takes: its type and the core's text of its range."""
    core = _SCHEMA[name]["allowed"]
    if name in _CHOICES:
        return "one of " + ", ".join(repr(v) for v in _CHOICES[name])
    if kind == "bool":
        return "True or False"
    if kind.startswith("tuple[tuple[float"):
        return "a list of poses [x, y, theta] (finite real numbers)"
    if kind.startswith("tuple[dict"):
        return f"a list of obstacle dicts: {_OBSTACLE_FORMS}"
    if kind == "int":
        return core if core.startswith(("a ", "an ")) else f"an integer: {core}"
    if kind == "tuple[int, int]":
        base = f"a pair of integers {_PAIR_NAMES.get(name, '')}".rstrip()
        # an integer range of a pair holds for each of the two (grid)
        return f"{base}, each {core}" if "int" in _SCHEMA[name] else f"{base}: {core}"
    if kind in _FLOAT_TUPLE_KINDS:
        return f"a list of {_FLOAT_TUPLE_KINDS[kind]} finite real numbers: {core}"
    text = core if core.startswith(("a ", "an ")) else f"a finite real number: {core}"
    return f"{text}, or None" if kind == "float | None" else text
