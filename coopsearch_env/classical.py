"""Classical reference policies: lawnmower strips and a greedy look-ahead; a policy factory.

Both policies follow the :class:`~coopsearch_env.policies.Policy` protocol (``reset(seed)``,
``__call__(observations) -> actions``), read only the observations they are given (their own
pose and, for the greedy one, their own uncertainty map), never ask for the IDC planner, and
produce actions inside the env's action space in every ``action_mode`` (``"hybrid"``:
``a[2] = -1``; ``"control"``; ``"discrete"``: the nearest control primitive). They draw
nothing at random: the same episode gives the same actions, whatever the seed.

Both run in the Rust core (``rust/core/src/controllers``), with its dynamics and collision
checks, and keep every agent out of the walls and the config's obstacles: every step they
drive is free and ends where the car can still circle clear of everything. The car has no
reverse gear, and one that a wall stops while facing it stays there for the rest of the
episode.

:func:`make_policy` builds any policy of the package, or a user's, by name.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from coopsearch_env import _core
from coopsearch_env.seeding import check_policy_seed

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


class _ScriptedPolicy:
    """What both classical policies share: the env's config, a core controller driven with
    the agents' observations, the encoding of its actions."""

    def __init__(
        self,
        env: Any,
        agents: Sequence[str] | None,
        seed: SeedLike,
        build: Callable[[str, str], _core.ScriptedController],
    ) -> None:
        from coopsearch_env.policies import (
            _action_mode,
            _common_space,
            _ControllerDriver,
            _driven_agents,
        )

        base = getattr(env, "unwrapped", env)
        config = getattr(base, "config", None)
        if config is None or not callable(getattr(config, "to_core_json", None)):
            raise ValueError(
                f"{type(self).__name__} needs the coopsearch ParallelEnv (an env with its `config`)"
            )
        self.config = config
        self.agents = _driven_agents(env, agents)
        owner = type(self).__name__
        # one action space for all: every agent of the env has the same
        space = _common_space(owner, env, list(env.possible_agents))
        controller = build(config.to_core_json(), _action_mode(owner, space))
        self._driver = _ControllerDriver(owner, env, self.agents, space, controller)
        self._settings = controller.settings()
        self.seed = check_policy_seed(seed)

    def reset(self, seed: SeedLike = None) -> None:
        """Forget the episode (the policies draw nothing at random: ``seed`` is only checked
        and kept)."""
        seed = check_policy_seed(seed)
        if seed is not None:
            self.seed = seed
        self._driver.controller.reset()

    def __call__(self, observations: Mapping[str, Any]) -> dict[str, Any]:
        return self._driver(observations)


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
    ``phi_max`` (full lock when the carrot is behind). The speed is ``v_max``. A step that is
    not safe (its arc free of walls and obstacles, its end pose one the car can circle from)
    is replaced by the safe one nearest in steering; a leg that is not finished within a
    generous budget of steps (a waypoint that an obstacle hides) is skipped. The controller
    runs in the Rust core (``rust/core/src/controllers/lawnmower.rs``).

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
        if orientation not in ("auto", "vertical", "horizontal"):
            raise ValueError(
                f"orientation={orientation!r}; allowed values: 'auto', 'vertical', 'horizontal'"
            )
        metres = {"lane_spacing": lane_spacing, "lookahead": lookahead, "end_margin": end_margin}
        for name, value in metres.items():
            if value is not None and (
                isinstance(value, bool) or not isinstance(value, (int, float, np.number))
            ):
                raise ValueError(f"{name}={value!r} must be None or a number (m)")

        def build(config_json: str, mode: str) -> _core.ScriptedController:
            return _core.ScriptedController.lawnmower(
                config_json,
                mode,
                orientation,
                *(None if v is None else float(v) for v in metres.values()),
            )

        super().__init__(env, agents, seed, build)
        self.orientation: str = self._settings["orientation"]
        self.lookahead: float = self._settings["lookahead"]


class GreedyPolicy(_ScriptedPolicy):
    """Greedy look-ahead on the agent's own uncertainty map, without cooperation.

    At every step each agent scores every control primitive of
    :data:`~coopsearch_env.actions.CONTROL_PRIMITIVES` held for ``horizon`` steps along the
    car's exact arc: the sum of ``eta`` (from its own map ``U_i`` in the observation) over the
    distinct cells whose centre comes within ``sensor_radius`` of the arc's points (taken
    ``samples_per_step`` times a step). The wall penalty is lexicographic: a rollout that is
    not free of walls and obstacles, or leaves the car after some step where it could not
    circle clear of them, ranks below every safe one (and, when none is safe, by the room its
    first step leaves). The agent drives the first step of the best primitive and decides
    again at the next step. The controller runs in the Rust core
    (``rust/core/src/controllers/greedy.rs``).

    Measured on the open field (n = 6, 20 seeds of 400 steps), ``M'[eta]`` for horizon 3, 4, 6
    and 8: 0.336, 0.340, 0.347, 0.351 (4 has fewer agent contacts than 3: 8.6 against 11.3);
    2 samples a step instead of 1: 0.345; adding a pull toward distant uncertain cells made it
    worse (0.37). (Measured with the numpy version this replaced.)

    Args:
        env: the coopsearch ParallelEnv.
        agents: the agents this policy drives (default: all of them).
        seed: kept for the :class:`~coopsearch_env.policies.Policy` protocol; nothing is
            random (ties go to moving before stopping, then to straighter steering).
        horizon: steps each primitive is rolled out.
        samples_per_step: arc points per step that are scored against the cells.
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
        if int(horizon) < 1 or int(samples_per_step) < 1:
            raise ValueError(
                f"horizon={horizon!r} and samples_per_step={samples_per_step!r} must be >= 1"
            )
        self.horizon = int(horizon)

        def build(config_json: str, mode: str) -> _core.ScriptedController:
            return _core.ScriptedController.greedy(
                config_json, mode, int(horizon), int(samples_per_step)
            )

        super().__init__(env, agents, seed, build)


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
        "the path of an .npz actor exported by baselines/train.py, a 'module:attr' "
        "path of a callable (env, seed=...) -> policy, or a .py file defining "
        "make_policy(env, seed)"
    )
