"""One step's per-agent actions stacked into the array that the core decodes.

The core owns the action rule (``rust/core/src/action.rs``): the spaces, the scaling to
physical controls, clipping, the range and NaN checks, the discrete primitives and every message
about a value. This module only turns the values of an action dict (numpy arrays, lists, Python
numbers) into one array of a dtype the core reads, and names the agent whose value has the wrong
shape or type. A value of the right shape and type that the core refuses (NaN, out of range) is
refused by the core, with a message that names the agent as well.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Final

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from coopsearch_env import _core

__all__ = ["CONTROL_PRIMITIVES", "PLANNER_ACTION", "ActionStacker", "action_space"]

#: The fixed control primitives of ``action_mode="discrete"``, as
#: ``(speed / v_max, steering / phi_max)``, read from the core. Index 0 is "stop" (the slowest
#: allowed speed, straight); then two speeds times five steering angles. Speeds are clipped
#: into ``[v_min, v_max]``.
CONTROL_PRIMITIVES: Final[tuple[tuple[float, float], ...]] = tuple(
    (float(speed), float(steer)) for speed, steer in _core.control_primitives()
)

#: The ``"discrete"`` action meaning "use the IDC planner".
PLANNER_ACTION: Final[int] = len(CONTROL_PRIMITIVES)

#: The core's check of a stacked array (``Simulator.check_actions``): raises the ValueError
#: that ``step`` would raise, naming the first bad agent.
Check = Callable[[NDArray[Any]], None]

_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1


def action_space(spec: tuple[str, int]) -> spaces.Space[Any]:
    """One agent's space from the core's ``action_space_spec``: ``("box", width)`` is
    ``Box(-1, 1, (width,), float32)``, ``("discrete", n)`` is ``Discrete(n)``."""
    kind, size = spec
    if kind == "discrete":
        return spaces.Discrete(size)
    return spaces.Box(-1.0, 1.0, shape=(size,), dtype=np.float32)


class ActionStacker:
    """Stacks the actions of ``n`` agents, in agent order, into the array the core decodes:
    float32 or float64 ``(n, width)`` in the continuous modes, int64 ``(n,)`` in discrete mode.

    ``spec`` and ``expected`` are the core's (``Simulator.action_space_spec`` and
    ``action_expected``): the space, and the text of the allowed values that ends each error.
    """

    def __init__(self, n: int, spec: tuple[str, int], expected: str) -> None:
        self.n = n
        self.spec = spec
        self.discrete = spec[0] == "discrete"
        self.width = spec[1]
        self.expected = expected

    def make_space(self) -> spaces.Space[Any]:
        """A new space object (one per agent, so that each can be seeded on its own)."""
        return action_space(self.spec)

    def stack(self, agents: Sequence[str], values: list[Any], check: Check) -> NDArray[Any]:
        """``values`` (one per agent, in ``agents`` order) as one array.

        A value of the wrong shape or type raises a ValueError naming its agent, unless the
        core (``check``) refuses the value of an earlier agent first: the first bad agent is
        named, whatever is wrong with it.
        """
        if self.discrete:
            return self._indices(agents, values, check)
        try:
            arr = np.asarray(values)
        except (ValueError, TypeError):
            return self._one_by_one(agents, values, check)
        if arr.shape != (self.n, self.width) or arr.dtype.kind not in "fiu":
            return self._one_by_one(agents, values, check)
        for value in values:
            if type(value) is not np.ndarray or value.dtype.kind != "f":
                # stacking promotes bool arrays and hides bools in Python sequences
                return self._one_by_one(agents, values, check)
        if arr.dtype != np.float32 and arr.dtype != np.float64:
            arr = arr.astype(np.float64)
        return arr

    def check_one(self, index: int, agent: str, value: Any, check: Check) -> None:
        """Refuse ``value`` as agent ``index``'s action as :meth:`stack` would (the other
        agents' rows are taken as valid)."""
        row = self._index(agent, value) if self.discrete else self._row(agent, value)
        self._check_rows([*([None] * index), row], check)

    # ----------------------------------------------------------------------- continuous
    def _one_by_one(
        self, agents: Sequence[str], values: list[Any], check: Check
    ) -> NDArray[np.float64]:
        """The slow path: convert every action on its own and stack them as float64 (mixed
        types that do not stack are fine)."""
        rows: list[Any] = []
        for agent, value in zip(agents, values, strict=True):
            try:
                rows.append(self._row(agent, value))
            except ValueError:
                self._check_rows(rows, check)  # an earlier agent's bad value comes first
                raise
        return np.stack(rows)

    def _row(self, agent: str, value: Any) -> NDArray[np.float64]:
        """One agent's action as float64, or a ValueError naming the agent and the problem."""
        expected = self.expected
        if isinstance(value, (str, bytes, bool, np.bool_)) or value is None:
            raise ValueError(f"action of {agent!r} is {value!r}; {expected}")
        try:
            given = np.asarray(value)
        except (ValueError, TypeError):
            raise ValueError(
                f"action of {agent!r} is not an array of numbers: {value!r}; {expected}"
            ) from None
        python_sequence = not isinstance(value, np.ndarray)
        if given.dtype.kind == "O" and python_sequence and given.shape == (self.width,):
            # real numbers only (no bools, None, ...); ints beyond int64/uint64 stack as objects
            self._check_items(agent, value)
            try:
                return np.asarray(value, dtype=np.float64)
            except OverflowError:
                raise ValueError(
                    f"action of {agent!r} holds a number too large for a float: {value!r}; "
                    f"{expected}"
                ) from None
        if given.dtype.kind not in "fiu":
            raise ValueError(f"action of {agent!r} has dtype {given.dtype} ({value!r}); {expected}")
        if given.shape != (self.width,):
            raise ValueError(f"action of {agent!r} has shape {given.shape}; {expected}")
        if python_sequence:
            self._check_items(agent, value)
        return given.astype(np.float64)

    def _check_items(self, agent: str, value: Any) -> None:
        for item in value:
            if isinstance(item, (bool, np.bool_)) or not isinstance(
                item, (int, float, np.integer, np.floating)
            ):
                raise ValueError(
                    f"action of {agent!r} holds {item!r} ({type(item).__name__}); "
                    f"{self.expected} or a list of floats"
                )

    # ------------------------------------------------------------------------- discrete
    def _indices(self, agents: Sequence[str], values: list[Any], check: Check) -> NDArray[np.int64]:
        """The ``(n,)`` indices; vectorised unless some value is not a plain integer or the
        values do not stack into one integer array (say Python ints with a ``np.uint64``,
        which numpy may stack as floats)."""
        for value in values:
            kind = type(value)
            if kind is bool or kind is np.bool_:
                return self._indices_one_by_one(agents, values, check)
        try:
            idx = np.asarray(values)
        except (ValueError, TypeError, OverflowError):
            return self._indices_one_by_one(agents, values, check)
        if idx.shape != (self.n,) or idx.dtype.kind not in "iu":
            return self._indices_one_by_one(agents, values, check)
        if idx.dtype != np.int64:
            if idx.dtype == np.uint64 and idx.max() > _INT64_MAX:
                return self._indices_one_by_one(agents, values, check)
            idx = idx.astype(np.int64)
        return idx

    def _indices_one_by_one(
        self, agents: Sequence[str], values: list[Any], check: Check
    ) -> NDArray[np.int64]:
        rows: list[Any] = []
        for agent, value in zip(agents, values, strict=True):
            try:
                rows.append(self._index(agent, value))
            except ValueError:
                self._check_rows(rows, check)
                raise
        return np.array(rows, dtype=np.int64)

    def _index(self, agent: str, value: Any) -> int:
        """One agent's index as an int64 value, or a ValueError naming the agent."""
        if isinstance(value, (bool, np.bool_)):
            raise ValueError(f"action of {agent!r} is the bool {bool(value)}; {self.expected}")
        if isinstance(value, np.ndarray) and value.shape == () and value.dtype.kind in "iu":
            value = value.item()
        if not isinstance(value, (int, np.integer)):
            raise ValueError(
                f"action of {agent!r} is {value!r} ({type(value).__name__}); {self.expected}"
            )
        index = int(value)
        if not _INT64_MIN <= index <= _INT64_MAX:
            # too large for the core's int64, so out of its range as well
            raise ValueError(
                f"action of {agent!r} is out of range: {index}; {self.expected} "
                "(clip_actions does not apply to discrete actions)"
            )
        return index

    # --------------------------------------------------------------------------- shared
    def _check_rows(self, rows: list[Any], check: Check) -> None:
        """Let the core check ``rows`` (the first agents' converted values; ``None``: any
        valid value), the other agents' rows taken as valid."""
        if self.discrete:
            full: NDArray[Any] = np.zeros(self.n, dtype=np.int64)
        else:
            full = np.zeros((self.n, self.width), dtype=np.float64)
        for i, row in enumerate(rows):
            if row is not None:
                full[i] = row
        check(full)
