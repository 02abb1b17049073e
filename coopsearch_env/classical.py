"""Classical reference policies: lawnmower strips and a greedy look-ahead; a policy factory.

Both policies follow the :class:`~coopsearch_env.policies.Policy` protocol (``reset(seed)``,
``__call__(observations) -> actions``), read only the observations they are given (their own
pose and, for the greedy one, their own uncertainty map), never ask for the IDC planner, and
produce actions inside the env's action space in every ``action_mode`` (``"hybrid"``:
``a[2] = -1``; ``"control"``; ``"discrete"``: the nearest control primitive). They draw
nothing at random: the same episode gives the same actions, whatever the seed.

Both keep every agent out of the walls and the config's obstacles with a safe-circle filter
(see :mod:`coopsearch_env._car`): the car has no reverse gear, and one that a wall stops while
facing it stays there for the rest of the episode.

:func:`make_policy` builds any policy of the package, or a user's, by name.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from coopsearch_env._car import CarModel, Clearance, ControlEncoder, poses_from_observations
from coopsearch_env.actions import primitive_controls

if TYPE_CHECKING:  # policies.py re-exports this module: import it lazily at run time
    from coopsearch_env.policies import Policy

__all__ = [
    "BUILTIN_POLICIES",
    "POLICY_CONFIG",
    "GreedyPolicy",
    "LawnmowerPolicy",
    "make_policy",
    "policy_config",
]

FloatArray = NDArray[np.float64]
SeedLike = int | np.random.SeedSequence | None

#: Names :func:`make_policy` knows without a module or file path.
BUILTIN_POLICIES: tuple[str, ...] = ("random", "idc", "idc-paper", "lawnmower", "greedy")
#: Config fields a policy name needs in its env (``compare.py`` and ``record.py`` set them):
#: ``"idc-paper"`` is the planner action on an env with the paper's planner.
POLICY_CONFIG: dict[str, dict[str, Any]] = {
    "idc": {"planner_variant": "tuned"},
    "idc-paper": {"planner_variant": "paper"},
}
#: The trained policies shipped with the package (``coopsearch_env.learned``).
LEARNED_POLICIES: tuple[str, ...] = ("learned", "learned-hybrid")

#: Smallest clearance (m) any sampled point of a step may keep from a wall or obstacle.
_ARC_MARGIN = 0.3
#: Points sampled along each step's arc for the wall test.
_STEP_SAMPLES = 4


class _ScriptedPolicy:
    """What both classical policies share: config, observation parsing, encoding, safety."""

    def __init__(self, env: Any, agents: Sequence[str] | None, seed: SeedLike) -> None:
        base = getattr(env, "unwrapped", env)
        config = getattr(base, "config", None)
        layout = getattr(base, "obs_layout", None)
        if config is None or layout is None:
            raise ValueError(
                f"{type(self).__name__} needs the coopsearch ParallelEnv (an env with "
                "`config` and `obs_layout`)"
            )
        self.config = config
        self._layout = layout
        self._all_agents = list(env.possible_agents)
        names = list(self._all_agents if agents is None else agents)
        unknown = [a for a in names if a not in self._all_agents]
        if unknown:
            raise ValueError(f"unknown agents {unknown}; agents are {', '.join(self._all_agents)}")
        self.agents = names
        space = env.action_space(self._all_agents[0])
        if any(env.action_space(a) != space for a in names):
            raise ValueError(f"{type(self).__name__} needs one action space for all its agents")
        # one encoder for all: every agent of the env has the same action space
        self.encoder = ControlEncoder(space, config.v_min, config.v_max, config.phi_max)
        self._driven = frozenset(names)
        self.car = CarModel(
            config.wheelbase,
            config.phi_max,
            Clearance(config.width, config.height, config.obstacles),
        )
        self._step_times = config.dt * np.arange(1, _STEP_SAMPLES + 1) / _STEP_SAMPLES
        self.seed = seed

    def reset(self, seed: SeedLike = None) -> None:
        """Forget the episode (the policies draw nothing at random: ``seed`` is only kept)."""
        if seed is not None:
            self.seed = seed

    def __call__(self, observations: Mapping[str, Any]) -> dict[str, Any]:
        names = list(observations)
        if not names:
            return {}
        strangers = [a for a in names if a not in self._driven]
        if strangers:
            raise ValueError(
                f"{type(self).__name__} does not drive {strangers}; it drives "
                f"{', '.join(self.agents)}"
            )
        stacked = np.stack([np.asarray(observations[a], dtype=np.float64) for a in names])
        parts = self._layout.split(stacked)
        poses = poses_from_observations(parts["own_pose"], self.config.width, self.config.height)
        controls = self._controls(names, poses, parts)
        return dict(zip(names, self.encoder.encode(controls), strict=True))

    def _controls(
        self, names: list[str], poses: FloatArray, parts: Mapping[str, FloatArray]
    ) -> FloatArray:
        """``(n, 2)`` physical controls for the agents ``names`` at ``poses``."""
        raise NotImplementedError

    def _step_is_safe(self, poses: FloatArray, controls: FloatArray) -> NDArray[np.bool_]:
        """Whether one step of each control keeps clear and ends in a safe pose.

        ``poses`` ``(n, 3)``, ``controls`` ``(n, K, 2)``; returns ``(n, K)``.
        """
        path = self.car.arcs(poses, controls, self._step_times)
        clear = self.car.clearance(path[..., :2]).min(-1) >= _ARC_MARGIN
        safe: NDArray[np.bool_] = clear & self.car.is_safe(path[..., -1, :])
        return safe

    def _fallback_rank(self, poses: FloatArray, controls: FloatArray) -> FloatArray:
        """Order of the controls ``(n, K, 2)`` when none is safe (higher is better).

        A move whose step stays clear comes first, the roomier its end pose's circles the
        better (it may still escape); then stopping (a car that can no longer avoid the wall
        waits instead of pressing into it for the rest of the episode); then the moves that
        hit, the later the better.
        """
        path = self.car.arcs(poses, controls, self._step_times)
        arc_room = self.car.clearance(path[..., :2]).min(-1)
        circle_room = self.car.circle_room(path[..., -1, :])
        moving = controls[..., 0] > 1e-9
        clear = moving & (arc_room >= _ARC_MARGIN)
        return np.where(clear, 1e6 + circle_room, np.where(moving, arc_room - 1e3, 0.0))


class LawnmowerPolicy(_ScriptedPolicy):
    """Boustrophedon strips: each agent sweeps its own band of the area, lane by lane.

    The area is split into ``n`` equal bands (``n`` = the env's number of agents; agent ``i``
    gets band ``i``, a plan agreed before the episode, so no information about the others is
    used). Bands cut the longer side of the area (``orientation="auto"``), giving lanes along
    the shorter side, or as asked (on the default 150 m x 100 m field with n = 6, 20 seeds:
    ``M'[eta]`` 0.313 with vertical bands, 0.365 with horizontal ones). Within its band an
    agent drives lanes spaced at most ``lane_spacing`` apart (default ``1.8 * sensor_radius``,
    swaths that overlap by 10%), turning at ``end_margin`` from the walls, and then sweeps the
    lanes back in reverse order, forever. From its start pose it first drives to the nearer
    end of its lane sequence.

    Steering is pure pursuit on a carrot ``lookahead`` metres down the current leg, clipped to
    ``phi_max`` (full lock when the carrot is behind). The speed is ``v_max``. A safe-circle
    filter overrides a steering that would lead into a wall or obstacle with the nearest
    safe one; a leg that is not finished within a generous budget of steps (a waypoint that
    an obstacle hides) is skipped.

    Args:
        env: the coopsearch ParallelEnv.
        agents: the agents this policy drives (default: all of them).
        seed: kept for the :class:`~coopsearch_env.policies.Policy` protocol; nothing is
            random.
        orientation: ``"auto"``, ``"vertical"`` (bands side by side along x, lanes along y)
            or ``"horizontal"``.
        lane_spacing: the largest distance between neighbouring lanes (m).
        lookahead: pure-pursuit look-ahead distance (m); default twice the turning radius.
        end_margin: distance of the lane ends from the walls (m); default the turning radius
            plus a step and 1.5 m, room for the U-turn.
    """

    def __init__(
        self,
        env: Any,
        *,
        agents: Sequence[str] | None = None,
        seed: SeedLike = None,
        orientation: str = "auto",
        lane_spacing: float | None = None,
        lookahead: float | None = None,
        end_margin: float | None = None,
    ) -> None:
        super().__init__(env, agents, seed)
        if orientation not in ("auto", "vertical", "horizontal"):
            raise ValueError(
                f"orientation={orientation!r}; allowed values: 'auto', 'vertical', 'horizontal'"
            )
        cfg = self.config
        radius = self.car.turn_radius
        spacing = 1.8 * cfg.sensor_radius if lane_spacing is None else float(lane_spacing)
        self.lookahead = max(2.0 * radius, 1.0) if lookahead is None else float(lookahead)
        step = cfg.v_max * cfg.dt
        margin = radius + step + 1.5 if end_margin is None else float(end_margin)
        if orientation == "auto":
            orientation = "vertical" if cfg.width >= cfg.height else "horizontal"
        self.orientation = orientation
        n = len(self._all_agents)
        self._waypoints = {
            a: _band_waypoints(
                self._all_agents.index(a), n, cfg.width, cfg.height, orientation, spacing, margin
            )
            for a in self.agents
        }
        self._legs: dict[str, _Leg] = {}

    def reset(self, seed: SeedLike = None) -> None:
        super().reset(seed)
        self._legs.clear()

    def _controls(
        self, names: list[str], poses: FloatArray, parts: Mapping[str, FloatArray]
    ) -> FloatArray:
        cfg = self.config
        desired = np.zeros((len(names), 2))
        desired[:, 0] = cfg.v_max
        for i, agent in enumerate(names):
            leg = self._legs.get(agent)
            if leg is None:
                leg = self._legs[agent] = _Leg.start(self._waypoints[agent], poses[i, :2])
            leg.advance_past(poses[i, :2], accept=max(cfg.v_max * cfg.dt, 1.0))
            desired[i, 1] = self._pursue(poses[i], leg.carrot(poses[i, :2], self.lookahead))
        return self._filtered(names, poses, desired)

    def _pursue(self, pose: FloatArray, carrot: FloatArray) -> float:
        """Pure-pursuit steering angle toward ``carrot``, clipped to ``phi_max``."""
        phi_max = float(self.config.phi_max)
        gap = carrot - pose[:2]
        distance = float(np.hypot(*gap))
        alpha = _wrap(np.arctan2(gap[1], gap[0]) - pose[2])
        if abs(alpha) > np.pi / 2 or distance < 1e-9:
            return phi_max if alpha >= 0 else -phi_max  # carrot behind: turn at full lock
        phi = np.arctan(2.0 * self.config.wheelbase * np.sin(alpha) / distance)
        return float(np.clip(phi, -phi_max, phi_max))

    def _filtered(self, names: list[str], poses: FloatArray, desired: FloatArray) -> FloatArray:
        """The desired controls where they are safe, else the nearest safe steering."""
        cfg = self.config
        encoder = self.encoder
        if encoder.mode == "discrete":
            # judge what will really be driven: the primitive the action will name
            desired = encoder.primitives[encoder.nearest_primitive(desired)]
            options = np.broadcast_to(encoder.primitives, (len(names), *encoder.primitives.shape))
        else:
            steering = np.linspace(-cfg.phi_max, cfg.phi_max, 9)
            grid = np.stack([np.full_like(steering, cfg.v_max), steering], axis=1)
            # and the slowest speed: when every move loses room (a start pose facing a wall
            # too closely to turn), waiting beats pressing into the wall for the whole episode
            grid = np.vstack([grid, [cfg.v_min, 0.0]])
            options = np.broadcast_to(grid, (len(names), *grid.shape))
        candidates = np.concatenate([desired[:, None, :], options], axis=1)
        safe = self._step_is_safe(poses, candidates)
        if safe[:, 0].all():
            return desired
        # prefer safe, then moving, then the steering closest to the desired one
        closeness = -np.abs(candidates[..., 1] - desired[:, None, 1])
        moving = candidates[..., 0] > 1e-9
        rank = np.where(
            safe, 1e9 + 10.0 * moving + closeness, self._fallback_rank(poses, candidates)
        )
        rank[:, 0] = np.where(safe[:, 0], np.inf, rank[:, 0])
        best = rank.argmax(1)
        chosen: FloatArray = candidates[np.arange(len(names)), best]
        return chosen


class _Leg:
    """An agent's progress along its waypoints: they are visited back and forth forever."""

    def __init__(self, waypoints: FloatArray, target: int, direction: int, origin: FloatArray):
        self.waypoints = waypoints
        self.target = target
        self.direction = direction
        self.origin = origin.copy()
        self.budget = self._budget()

    @classmethod
    def start(cls, waypoints: FloatArray, position: FloatArray) -> _Leg:
        """First leg: to the nearer end of the waypoint sequence."""
        ends = np.linalg.norm(waypoints[[0, -1]] - position, axis=1)
        if ends[0] <= ends[1]:
            return cls(waypoints, 0, 1, position)
        return cls(waypoints, len(waypoints) - 1, -1, position)

    def _budget(self) -> int:
        # steps allowed for this leg, in calls: generous (a detour round the U-turn counts)
        return int(3 * np.hypot(*(self.waypoints[self.target] - self.origin))) + 60

    def advance_past(self, position: FloatArray, accept: float) -> None:
        """Move on to the next waypoint when the current one is reached or passed."""
        self.budget -= 1
        goal = self.waypoints[self.target]
        leg = goal - self.origin
        length2 = float(leg @ leg)
        passed = length2 < 1e-12 or float((position - self.origin) @ leg) >= length2
        if passed or np.hypot(*(goal - position)) < accept or self.budget <= 0:
            skipped = self.budget <= 0
            self.origin = position.copy() if skipped else goal.copy()
            last = len(self.waypoints) - 1
            if last == 0:
                return
            if not 0 <= self.target + self.direction <= last:
                self.direction = -self.direction
            self.target += self.direction
            self.budget = self._budget()

    def carrot(self, position: FloatArray, lookahead: float) -> FloatArray:
        """The point ``lookahead`` metres beyond the position's projection on the leg."""
        goal = self.waypoints[self.target]
        leg = goal - self.origin
        length = float(np.hypot(*leg))
        along = float((position - self.origin) @ leg) / max(length, 1e-9)
        ahead = max(along, 0.0) + lookahead
        point: FloatArray = goal if ahead >= length else self.origin + leg * (ahead / length)
        return point


def _band_waypoints(
    band: int,
    bands: int,
    width: float,
    height: float,
    orientation: str,
    spacing: float,
    end_margin: float,
) -> FloatArray:
    """Lane ends of one band, in driving order (``(2 * lanes, 2)``)."""
    across, along = (width, height) if orientation == "vertical" else (height, width)
    low = across * band / bands
    size = across / bands
    lanes = max(1, int(np.ceil(size / max(spacing, 1e-9) - 1e-9)))
    # lanes spread evenly over the band, none closer to a wall than allows turning there
    offsets = low + (np.arange(lanes) + 0.5) * size / lanes
    offsets = np.clip(offsets, min(end_margin, across / 2), max(across - end_margin, across / 2))
    near, far = min(end_margin, along / 2), max(along - end_margin, along / 2)
    points: list[tuple[float, float]] = []
    for k, offset in enumerate(offsets):
        ends = (near, far) if k % 2 == 0 else (far, near)
        points.extend((offset, e) for e in ends)
    out = np.array(points, dtype=np.float64)
    return out if orientation == "vertical" else out[:, ::-1].copy()


class GreedyPolicy(_ScriptedPolicy):
    """Greedy look-ahead on the agent's own uncertainty map, without cooperation.

    At every step each agent scores every control primitive of
    :data:`~coopsearch_env.actions.CONTROL_PRIMITIVES` held for ``horizon`` steps along the
    car's exact arc: the sum of ``eta`` (from its own map ``U_i`` in the observation) over the
    distinct cells whose centre comes within ``sensor_radius`` of the arc's points (taken
    ``samples_per_step`` times a step). The wall penalty is lexicographic: a rollout that
    comes within 0.3 m of a wall or obstacle, or ends where the car could not circle clear of
    them, ranks below every safe one (and, when none is safe, by the room its first step
    leaves). The agent drives the first step of the best primitive and decides again at the
    next step.

    Measured on the open field (n = 6, 20 seeds of 400 steps), ``M'[eta]`` for horizon 3, 4, 6
    and 8: 0.336, 0.340, 0.347, 0.351 (4 has fewer agent contacts than 3: 8.6 against 11.3);
    2 samples a step instead of 1: 0.345; adding a pull toward distant uncertain cells made it
    worse (0.37).

    Args:
        env: the coopsearch ParallelEnv.
        agents: the agents this policy drives (default: all of them).
        seed: kept for the :class:`~coopsearch_env.policies.Policy` protocol; nothing is
            random (ties go to moving before stopping, then to straighter steering).
        horizon: steps each primitive is rolled out.
        samples_per_step: arc points per step that are tested against the cells and walls.
    """

    def __init__(
        self,
        env: Any,
        *,
        agents: Sequence[str] | None = None,
        seed: SeedLike = None,
        horizon: int = 4,
        samples_per_step: int = 1,
    ) -> None:
        super().__init__(env, agents, seed)
        if int(horizon) < 1 or int(samples_per_step) < 1:
            raise ValueError(
                f"horizon={horizon!r} and samples_per_step={samples_per_step!r} must be >= 1"
            )
        cfg = self.config
        self.horizon = int(horizon)
        nx, ny = cfg.grid
        # cell (row j, column i) of own_map (ny, nx) has its centre at (xs[i], ys[j])
        self._xs = (np.arange(nx) + 0.5) * cfg.width / nx
        self._ys = (np.arange(ny) + 0.5) * cfg.height / ny
        self._samples_per_step = int(samples_per_step)
        samples = self.horizon * int(samples_per_step)
        self._times = cfg.dt * np.arange(1, samples + 1) / int(samples_per_step)
        self._primitives = primitive_controls(cfg.v_min, cfg.v_max, cfg.phi_max)
        # tie-breaks, far below one cell's eta: moving beats stopping, straight beats turning
        speed, steer = self._primitives[:, 0], self._primitives[:, 1]
        self._tie_break = 1e-6 * speed / max(cfg.v_max, 1e-9) - 1e-7 * np.abs(steer)

    def _controls(
        self, names: list[str], poses: FloatArray, parts: Mapping[str, FloatArray]
    ) -> FloatArray:
        eta = np.clip(np.nan_to_num(parts["own_map"].reshape(len(names), -1)), 0.0, 1.0)
        path = self.car.arcs(poses, self._primitives, self._times)  # (n, K, T, 3)
        points = path[..., :2]
        # squared distance of each arc point to each cell centre, (n, K, T, ny, nx), from the
        # grid's separable form dx^2 + dy^2 (a third of the work of a dense point-cell array)
        dx2 = (points[..., 0, None] - self._xs) ** 2
        dy2 = (points[..., 1, None] - self._ys) ** 2
        nearest = (dy2[..., :, None] + dx2[..., None, :]).min(axis=2)
        reach = nearest.reshape(*nearest.shape[:2], -1) <= self.config.sensor_radius**2
        gain = (reach @ eta[:, :, None])[..., 0] + self._tie_break
        clear = self.car.clearance(points).min(-1) >= _ARC_MARGIN
        # safe at the end of every step, not only the last: the agent replans after the first
        step_ends = path[:, :, self._samples_per_step - 1 :: self._samples_per_step, :]
        safe = clear & self.car.is_safe(step_ends).all(-1)
        if safe.any(axis=1).all():
            best = np.where(safe, gain, -np.inf).argmax(axis=1)
        else:  # some agent has no safe rollout
            options = np.broadcast_to(self._primitives, (len(names), *self._primitives.shape))
            best = np.where(safe, 1e9 + gain, self._fallback_rank(poses, options)).argmax(axis=1)
        chosen: FloatArray = self._primitives[best]
        return chosen


def _wrap(angle: float) -> float:
    """``angle`` wrapped to ``(-pi, pi]``."""
    return float(np.pi - (np.pi - angle) % (2 * np.pi))


# ----------------------------------------------------------------------------- the factory
_FILE_FACTORIES: dict[Path, Any] = {}


def make_policy(name: str, env: Any, seed: int | None = None) -> Policy:
    """Build a policy for ``env`` by name.

    Args:
        name: one of :data:`BUILTIN_POLICIES` (``"random"``, ``"idc"``, ``"idc-paper"``,
            ``"lawnmower"``, ``"greedy"``; the two IDC names need an env made with
            ``planner_variant="tuned"`` or ``"paper"``, see :func:`policy_config`);
            ``"learned"`` or ``"learned-hybrid"``, the trained policies of
            :mod:`coopsearch_env.learned` (numpy only), or the path of an actor exported by
            ``baselines/train.py`` (``.npz``); or ``"module:attr"``, an importable
            callable called as ``attr(env, seed=seed)`` (a policy class such as
            ``coopsearch_env.policies:RandomSearchPolicy`` or a factory function); or the path
            of a saved policy: a Python file (``.py``) that defines
            ``make_policy(env, seed)`` returning an object with ``reset(seed)`` and
            ``__call__(observations) -> actions``, for example::

                # my_policy.py
                from coopsearch_env.classical import GreedyPolicy

                def make_policy(env, seed):
                    return GreedyPolicy(env, seed=seed, horizon=8)

        env: the coopsearch ParallelEnv the policy will drive (all its agents).
        seed: the policy's seed (the random policy draws from it).

    Raises:
        ValueError: for an unknown name, or a module, attribute or file that does not give a
            policy.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(_unknown(name))
    if name in BUILTIN_POLICIES:
        return _builtin(name, env, seed)
    if name in LEARNED_POLICIES or name.endswith(".npz"):
        from coopsearch_env.learned import LearnedPolicy

        return LearnedPolicy(env, seed=seed, weights=name)
    factory = _external_factory(name)
    try:
        policy = factory(env, seed=seed)
    except TypeError as exc:
        raise ValueError(f"policy {name!r} could not be built with (env, seed=...): {exc}") from exc
    if not (callable(policy) and callable(getattr(policy, "reset", None))):
        raise ValueError(
            f"policy {name!r} gave {type(policy).__name__}, which has no reset(seed) and "
            "__call__(observations)"
        )
    return policy  # type: ignore[no-any-return]


def _builtin(name: str, env: Any, seed: int | None) -> Policy:
    from coopsearch_env.policies import IdcPolicy, RandomSearchPolicy

    if name == "random":
        return RandomSearchPolicy(env, seed=seed)
    if name in POLICY_CONFIG:
        return IdcPolicy(env, variant=POLICY_CONFIG[name]["planner_variant"])
    if name == "lawnmower":
        return LawnmowerPolicy(env, seed=seed)
    return GreedyPolicy(env, seed=seed)


def policy_config(name: str) -> dict[str, Any]:
    """The config fields the env of policy ``name`` must have (empty for most policies).

    ``make_policy("idc-paper", env)`` needs ``env`` made with ``planner_variant="paper"``:
    the planner runs inside the env, so its variant is part of the env's config.
    """
    return dict(POLICY_CONFIG.get(name, {}))


def _external_factory(name: str) -> Any:
    """The callable named by ``"module:attr"`` or the ``make_policy`` of a ``.py`` file."""
    path = Path(name)
    if name.endswith(".py") or path.is_file():
        return _file_factory(path)
    module_name, colon, attr = name.partition(":")
    if not colon or not module_name or not attr:
        raise ValueError(_unknown(name))
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"policy {name!r}: cannot import module {module_name!r}: {exc}") from exc
    factory: Any = module
    for part in attr.split("."):
        factory = getattr(factory, part, None)
        if factory is None:
            raise ValueError(f"policy {name!r}: module {module_name!r} has no {attr!r}")
    if not callable(factory):
        raise ValueError(f"policy {name!r}: {attr!r} is not callable")
    return factory


def _file_factory(path: Path) -> Any:
    resolved = path.resolve()
    if resolved in _FILE_FACTORIES:
        return _FILE_FACTORIES[resolved]
    if not resolved.is_file():
        raise ValueError(f"policy file {str(path)!r} does not exist")
    digest = hashlib.sha1(str(resolved).encode()).hexdigest()[:12]
    spec = importlib.util.spec_from_file_location(f"_coopsearch_policy_{digest}", resolved)
    if spec is None or spec.loader is None:
        raise ValueError(f"policy file {str(path)!r} is not a Python module")
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except Exception as exc:
        raise ValueError(f"policy file {str(path)!r} failed to load: {exc!r}") from exc
    factory = getattr(module, "make_policy", None)
    if not callable(factory):
        raise ValueError(f"policy file {str(path)!r} defines no make_policy(env, seed)")
    _FILE_FACTORIES[resolved] = factory
    return factory


def _unknown(name: object) -> str:
    return (
        f"unknown policy {name!r}; allowed: {', '.join(BUILTIN_POLICIES + LEARNED_POLICIES)}, "
        "a 'module:attr' "
        "path of a callable (env, seed=...) -> policy, or a .py file defining "
        "make_policy(env, seed)"
    )
