"""The package's policies, one small protocol, and the registry of their names.

A policy maps the observations of the agents it controls to their actions, in the env's action
space, whatever the ``action_mode``; it is reset (and reseeded) at the start of each episode.
This module has the IDC planner policy and the random search; the lawnmower and the greedy
policy live in :mod:`coopsearch_env.classical` and the trained ones in
:mod:`coopsearch_env.learned`. :data:`POLICIES` names every one of them, with what the
scripts need to know about it, and :func:`make_policy` builds any of them, or a user's, by
name.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib
import importlib.util
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np
from gymnasium import spaces

from coopsearch_env import _core
from coopsearch_env._scripted import (
    ControllerDriver,
    EnvLike,
    SeedLike,
    action_mode,
    common_space,
    driven_agents,
    in_mode,
    seed_bits,
)
from coopsearch_env.actions import CONTROL_PRIMITIVES, PLANNER_ACTION
from coopsearch_env.classical import GreedyPolicy, LawnmowerPolicy
from coopsearch_env.learned import LearnedPolicy, resolve_weights
from coopsearch_env.seeding import check_policy_seed

__all__ = [
    "BUILTIN_POLICIES",
    "LEARNED_POLICIES",
    "POLICIES",
    "GreedyPolicy",
    "IdcPolicy",
    "LawnmowerPolicy",
    "Policy",
    "PolicySpec",
    "RandomSearchPolicy",
    "is_learned",
    "make_policy",
    "policy_config",
]


@runtime_checkable
class Policy(Protocol):
    """What every policy of this package offers."""

    def reset(self, seed: SeedLike = None) -> None:
        """Forget the episode's internal state; reseed when ``seed`` is given."""

    def __call__(self, observations: Mapping[str, Any]) -> dict[str, Any]:
        """Actions for the agents in ``observations`` (one per key)."""


class IdcPolicy:
    """Every agent it drives on the paper's IDC planner, which runs inside the Rust core.

    Its actions say "use the planner": ``[0, 0, 1]`` in ``"hybrid"`` mode, the planner index
    :data:`~coopsearch_env.actions.PLANNER_ACTION` in ``"discrete"`` mode. The planning itself
    (and its randomness, seeded by the env's ``reset(seed=...)``) happens in the env.

    Args:
        env: the environment (``"hybrid"`` or ``"discrete"`` action mode).
        agents: the agents this policy drives (default: all of them).
        variant: ``"tuned"`` or ``"paper"`` to insist that the env's planner is that
            variant (its config's ``planner_variant``), so that results are never credited
            to the wrong planner; ``None`` (default) drives whichever the env has.
    """

    def __init__(
        self,
        env: EnvLike,
        *,
        agents: Sequence[str] | None = None,
        variant: str | None = None,
    ) -> None:
        if variant is not None:
            config = getattr(getattr(env, "unwrapped", env), "config", None)
            has = getattr(config, "planner_variant", None)
            if has != variant:
                raise ValueError(
                    f"this IDC policy is the {variant!r} planner, but the env's planner_variant "
                    f"is {has!r}; make the env with planner_variant={variant!r} "
                    "(coopsearch_env.policies.policy_config gives the fields)"
                )
        self.agents = names = driven_agents(env, agents)
        self._actions: dict[str, Any] = {}
        for agent in names:
            space = env.action_space(agent)
            if isinstance(space, spaces.Box) and space.shape == (3,):
                self._actions[agent] = np.array([0.0, 0.0, 1.0], dtype=space.dtype)
            elif isinstance(space, spaces.Discrete) and int(space.n) == PLANNER_ACTION + 1:
                self._actions[agent] = PLANNER_ACTION
            else:
                raise ValueError(
                    f"action space of {agent!r} is {space}; IdcPolicy needs "
                    "action_mode='hybrid' or 'discrete' (the modes with a planner action)"
                )

    def reset(self, seed: SeedLike = None) -> None:
        """Nothing to forget: the planner's state and randomness live in the env (``seed`` is
        only checked, by the rule every policy follows)."""
        check_policy_seed(seed)

    def __call__(self, observations: Mapping[str, Any]) -> dict[str, Any]:
        actions: dict[str, Any] = {}
        for agent in observations:
            if agent not in self._actions:
                raise ValueError(
                    f"IdcPolicy does not drive {agent!r}; it drives {', '.join(self.agents)}"
                )
            action = self._actions[agent]
            actions[agent] = action.copy() if isinstance(action, np.ndarray) else action
        return actions


class RandomSearchPolicy:
    """The paper's random search "modified to include the dynamics", run in the Rust core.

    Each agent draws a random action (uniform over the action space; in ``"discrete"`` mode a
    uniform primitive of :data:`~coopsearch_env.actions.CONTROL_PRIMITIVES`) and holds it for a
    random number of steps, uniform in ``hold_steps = (low, high)`` inclusive (default 2..20),
    then draws again. Agents are independent, each with its own random stream derived from the
    policy's seed; everything is seeded.

    With ``collision_aware`` (default) a decision uses the core's collision checks (the car's
    exact arcs, stepped as the env steps them, and the planner's edge check) on the agent's
    observed pose. A pose is *live* when the car can circle there at full lock without
    touching anything. A decision takes, in order:

    1. the first of up to ``attempts`` random (action, hold) draws whose arc stays free for
       the hold and then ``lookahead`` metres more, and whose end pose is live;
    2. else the first of those draws, then of the escapes (full lock left, full lock right,
       straight ahead, at top speed, held ``low`` steps), that is free for its hold and ends
       live. From a live pose one always is (its free turning circle keeps it live), so an
       agent never drives into a pose it cannot leave: a kinematic car cannot reverse, and one
       facing a wall closer than it can turn away from would stay there for the episode;
    3. when no free draw exists because the agent is not live itself (a start pose, say): the
       draw or escape that stays free for the most whole steps, its hold cut to them;
    4. when not one step of any is free (nose against a wall): the slowest straight control
       for one step, then a new decision; at ``v_min = 0`` (the default) the car waits
       instead of pressing into the wall.

    Args:
        env: the environment (``possible_agents`` and ``action_space(agent)``: a Box of shape
            ``(2,)`` or ``(3,)``, speed, steering and the planner flag, or a Discrete; with
            ``collision_aware`` also ``config`` and ``core``, as the coopsearch ParallelEnv).
        agents: the agents this policy drives (default: all of them).
        hold_steps: inclusive range of the number of steps a control is held.
        seed: seed of the policy's streams (an int in ``[0, 2**64)``, a numpy
            ``SeedSequence``, or ``None``: OS entropy until :meth:`reset` gets a seed).
        collision_aware: check draws with the collision checks (see above).
        attempts: draws tried per decision with ``collision_aware``.
        lookahead: metres an accepted arc must stay free after its hold (default: twice the
            tightest turning radius ``wheelbase / tan(phi_max)``).
    """

    def __init__(
        self,
        env: EnvLike,
        *,
        agents: Sequence[str] | None = None,
        hold_steps: tuple[int, int] = (2, 20),
        seed: SeedLike = None,
        collision_aware: bool = True,
        attempts: int = 8,
        lookahead: float | None = None,
    ) -> None:
        low, high = hold_steps
        if (
            isinstance(low, bool)
            or isinstance(high, bool)
            or not isinstance(low, (int, np.integer))
            or not isinstance(high, (int, np.integer))
            or not 1 <= low <= high
        ):
            raise ValueError(f"hold_steps={hold_steps!r} must be two ints with 1 <= low <= high")
        if (
            isinstance(attempts, bool)
            or not isinstance(attempts, (int, np.integer))
            or attempts < 1
        ):
            raise ValueError(f"attempts={attempts!r} must be an int >= 1")
        if lookahead is not None and not (
            isinstance(lookahead, (int, float, np.integer, np.floating))
            and not isinstance(lookahead, bool)
            and 0 <= lookahead < float("inf")
        ):
            raise ValueError(f"lookahead={lookahead!r} must be None or a finite number >= 0")
        self.hold_steps = (int(low), int(high))
        self.agents = driven_agents(env, agents)
        space = common_space(type(self).__name__, env, self.agents)
        mode = action_mode(type(self).__name__, space)
        n_agents = len(env.possible_agents)
        # without the checks only the agent count and the mode matter (the rest: defaults)
        config_json = json.dumps({"n_agents": n_agents, "action_mode": mode})
        if collision_aware:
            unwrapped = getattr(env, "unwrapped", env)
            config, core = getattr(unwrapped, "config", None), getattr(unwrapped, "core", None)
            if config is None or core is None:
                raise ValueError(
                    "collision_aware=True needs the coopsearch ParallelEnv (its config and "
                    "core); pass collision_aware=False for other envs"
                )
            config_json = in_mode(config.to_core_json(), mode)
        # discrete draws: the control primitives only, never the planner action after them
        choices = len(CONTROL_PRIMITIVES)
        if isinstance(space, spaces.Discrete):
            choices = min(int(space.n), choices)
        controller = _core.ScriptedController.random_search(
            config_json,
            n_agents,
            self.hold_steps,
            bool(collision_aware),
            int(attempts),
            None if lookahead is None else float(lookahead),
            choices,
            seed_bits(seed),
        )
        self._driver = ControllerDriver(type(self).__name__, env, self.agents, space, controller)

    def reset(self, seed: SeedLike = None) -> None:
        self._driver.controller.reset(None if seed is None else seed_bits(seed))

    def __call__(self, observations: Mapping[str, Any]) -> dict[str, Any]:
        return self._driver(observations)


# ----------------------------------------------------------------------------- the registry
@dataclass(frozen=True)
class PolicySpec:
    """One named policy of the package: how to build it, and what scripts need to know.

    Attributes:
        name: its name for :func:`make_policy` and the scripts' ``--policies``.
        kind: ``"planner"`` (every agent on the env's IDC planner), ``"scripted"`` (a
            controller of the core) or ``"learned"`` (trained weights shipped with the
            package, :mod:`coopsearch_env.learned`).
        title: its name in the panels of ``baselines/record.py``.
        build: ``build(env, seed)``, the policy for ``env``.
        config: the config fields its env must have (:func:`policy_config`).
        rollout: the core's name for it in whole-episode rollouts (``_core.rollout``), or
            ``None`` when the core has no driver for it.
    """

    name: str
    kind: Literal["planner", "scripted", "learned"]
    title: str
    build: Callable[[Any, int | None], Policy]
    config: dict[str, Any] = field(default_factory=dict)
    rollout: str | None = None


def _idc(name: str, title: str, variant: str) -> PolicySpec:
    def build(env: Any, seed: int | None) -> Policy:
        return IdcPolicy(env, variant=variant)

    return PolicySpec(name, "planner", title, build, {"planner_variant": variant}, "idc")


def _scripted(name: str, title: str, policy: Callable[..., Policy]) -> PolicySpec:
    """A controller of the core, which also drives it in whole-episode rollouts."""

    def build(env: Any, seed: int | None) -> Policy:
        return policy(env, seed=seed)

    return PolicySpec(name, "scripted", title, build, rollout=name)


def _learned(name: str) -> PolicySpec:
    def build(env: Any, seed: int | None) -> Policy:
        return LearnedPolicy(env, seed=seed, weights=name)

    return PolicySpec(name, "learned", name, build)


#: Every named policy, in the order the studies show them (``baselines/compare.py`` runs them
#: all by default). ``"idc-paper"`` is the planner action on an env with the paper's planner.
POLICIES: dict[str, PolicySpec] = {
    spec.name: spec
    for spec in (
        _idc("idc", "IDC", "tuned"),
        _idc("idc-paper", "idc-paper", "paper"),
        _scripted("random", "random search", RandomSearchPolicy),
        _scripted("lawnmower", "lawnmower", LawnmowerPolicy),
        _scripted("greedy", "greedy", GreedyPolicy),
        _learned("learned"),
        _learned("learned-hybrid"),
    )
}
#: The names that need no weight file: the planner and scripted policies.
BUILTIN_POLICIES: tuple[str, ...] = tuple(n for n, s in POLICIES.items() if s.kind != "learned")
#: The trained policies shipped with the package (``coopsearch_env.learned``).
LEARNED_POLICIES: tuple[str, ...] = tuple(n for n, s in POLICIES.items() if s.kind == "learned")


def policy_config(name: str) -> dict[str, Any]:
    """The config fields the env of policy ``name`` must have (empty for most policies).

    ``make_policy("idc-paper", env)`` needs ``env`` made with ``planner_variant="paper"``:
    the planner runs inside the env, so its variant is part of the env's config. A learned
    policy (a shipped name or an ``.npz`` path) needs the optional observation parts it was
    trained on (``obs_rays``, ``obs_prior``): they change what the agents see, never the
    world, so every policy of a study still meets the same episodes. Weights that are not
    installed give no fields here (building the policy says what is missing).
    """
    spec = POLICIES.get(name)
    fields = dict(spec.config) if spec is not None else {}
    if is_learned(name):
        with contextlib.suppress(OSError, ValueError):
            fields.update(resolve_weights(name).observation_config())
    return fields


def is_learned(name: str) -> bool:
    """Whether ``name`` is a trained policy: a shipped one or the path of an ``.npz`` actor."""
    return name in LEARNED_POLICIES or name.endswith(".npz")


_FILE_FACTORIES: dict[Path, Any] = {}


def make_policy(name: str, env: Any, seed: int | None = None) -> Policy:
    """Build a policy for ``env`` by name.

    Args:
        name: one of :data:`POLICIES` (``"idc"``, ``"idc-paper"``, ``"random"``,
            ``"lawnmower"``, ``"greedy"``; the two IDC names need an env made with
            ``planner_variant="tuned"`` or ``"paper"``, see :func:`policy_config`;
            ``"learned"`` or ``"learned-hybrid"``, the trained policies of
            :mod:`coopsearch_env.learned`, numpy only), or the path of an actor exported by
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
    spec = POLICIES.get(name)
    if spec is not None:
        return spec.build(env, seed)
    if is_learned(name):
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
        f"unknown policy {name!r}; allowed: {', '.join(POLICIES)}, "
        "the path of an .npz actor exported by baselines/train.py, a 'module:attr' "
        "path of a callable (env, seed=...) -> policy, or a .py file defining "
        "make_policy(env, seed)"
    )
