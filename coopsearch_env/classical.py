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

:func:`coopsearch_env.policies.make_policy` builds them by name (``"lawnmower"``,
``"greedy"``), as every policy of the package.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from coopsearch_env import _core
from coopsearch_env._scripted import (
    ControllerDriver,
    SeedLike,
    action_mode,
    common_space,
    driven_agents,
    in_mode,
)
from coopsearch_env.seeding import check_policy_seed

__all__ = ["GreedyPolicy", "LawnmowerPolicy"]


class _ScriptedPolicy:
    """What both classical policies share: the env's config, a core controller driven with
    the agents' observations, the encoding of its actions."""

    def __init__(
        self,
        env: Any,
        agents: Sequence[str] | None,
        seed: SeedLike,
        build: Callable[[str], _core.ScriptedController],
    ) -> None:
        base = getattr(env, "unwrapped", env)
        config = getattr(base, "config", None)
        if config is None or not callable(getattr(config, "to_core_json", None)):
            raise ValueError(
                f"{type(self).__name__} needs the coopsearch ParallelEnv (an env with its `config`)"
            )
        self.config = config
        self.agents = driven_agents(env, agents)
        owner = type(self).__name__
        # one action space for all: every agent of the env has the same
        space = common_space(owner, env, list(env.possible_agents))
        controller = build(in_mode(config.to_core_json(), action_mode(owner, space)))
        self._driver = ControllerDriver(owner, env, self.agents, space, controller)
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

        def build(config_json: str) -> _core.ScriptedController:
            return _core.ScriptedController.lawnmower(
                config_json,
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

        def build(config_json: str) -> _core.ScriptedController:
            return _core.ScriptedController.greedy(config_json, int(horizon), int(samples_per_step))

        super().__init__(env, agents, seed, build)
