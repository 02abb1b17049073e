"""Action spaces and their translation to the core's physical controls ``(v, phi)``.

One codec per ``action_mode``. A codec validates the stacked per-agent actions (vectorised on
the hot path, with a per-agent diagnosis only when something is wrong), writes the controls
into a reused ``(n, 2)`` float64 buffer and says which agents asked for the IDC planner.

The discrete primitives live in :data:`CONTROL_PRIMITIVES`, the single table of them; the
planner action comes right after them (index ``len(CONTROL_PRIMITIVES)``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Final

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

__all__ = [
    "CONTROL_PRIMITIVES",
    "PLANNER_ACTION",
    "ActionCodec",
    "ControlCodec",
    "DiscreteCodec",
    "HybridCodec",
    "make_codec",
    "primitive_controls",
]

#: The fixed control primitives of ``action_mode="discrete"``, as
#: ``(speed / v_max, steering / phi_max)``. Index 0 is "stop" (the slowest allowed speed,
#: straight); then two speeds times five steering angles. Speeds are clipped into
#: ``[v_min, v_max]``.
CONTROL_PRIMITIVES: Final[tuple[tuple[float, float], ...]] = (
    (0.0, 0.0),
    *((speed, steer) for speed in (0.5, 1.0) for steer in (-1.0, -0.5, 0.0, 0.5, 1.0)),
)


#: The ``"discrete"`` action meaning "use the IDC planner".
PLANNER_ACTION: Final[int] = len(CONTROL_PRIMITIVES)

#: What a codec returns: the ``(n, 2)`` controls and, when some agents may use the planner,
#: the ``(n,)`` bool mask of those that do (their controls are ignored).
Decoded = tuple[NDArray[np.float64], NDArray[np.bool_] | None]


def primitive_controls(v_min: float, v_max: float, phi_max: float) -> NDArray[np.float64]:
    """The physical controls ``(v, phi)`` of every primitive, shape ``(K, 2)``."""
    table = np.array(CONTROL_PRIMITIVES, dtype=np.float64)
    out = np.empty_like(table)
    out[:, 0] = np.clip(table[:, 0] * v_max, v_min, v_max)
    out[:, 1] = np.clip(table[:, 1] * phi_max, -phi_max, phi_max)
    return out


class ActionCodec:
    """Turns the per-agent actions of one step into the core's ``(n, 2)`` controls."""

    space: spaces.Space[Any]

    def make_space(self) -> spaces.Space[Any]:
        """A new space object (one per agent, so that each can be seeded on its own)."""
        raise NotImplementedError

    def to_controls(self, agents: Sequence[str], values: list[Any]) -> Decoded:
        """Validate ``values`` (one per agent, in ``agents`` order); return the controls and
        the planner mask.

        Raises ``ValueError`` naming the agent, the problem and the allowed values; never
        changes any state on failure except the scratch buffer.
        """
        raise NotImplementedError


class ControlCodec(ActionCodec):
    """``Box(-1, 1, (2,), float32)``: ``a[0]`` to speed, ``a[1]`` to steering, linearly."""

    #: Entries per action.
    width = 2
    #: What an action holds, for error messages.
    expected = "expected 2 real numbers in [-1, 1] (a float32/float64 array of shape (2,))"

    def __init__(
        self, n: int, v_min: float, v_max: float, phi_max: float, clip: bool = False
    ) -> None:
        self.n = n
        self.clip = clip
        self._lo = np.array([v_min, -phi_max], dtype=np.float64)
        self._hi = np.array([v_max, phi_max], dtype=np.float64)
        # v = v_min + (a0 + 1) / 2 * (v_max - v_min) = mid + a0 * half ; phi = a1 * phi_max
        self._scale = np.array([(v_max - v_min) / 2.0, phi_max], dtype=np.float64)
        self._offset = np.array([(v_max + v_min) / 2.0, 0.0], dtype=np.float64)
        self._buf = np.zeros((n, 2), dtype=np.float64)
        self.space = self.make_space()

    def make_space(self) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, shape=(self.width,), dtype=np.float32)

    def to_controls(self, agents: Sequence[str], values: list[Any]) -> Decoded:
        arr = self._checked(agents, values)
        return self._scaled(arr), None

    def _checked(self, agents: Sequence[str], values: list[Any]) -> NDArray[Any]:
        """The stacked ``(n, width)`` actions as floats, or a ValueError naming the first bad
        one."""
        try:
            arr = np.asarray(values)
        except (ValueError, TypeError):
            return self._one_by_one(agents, values)
        if arr.shape != (self.n, self.width) or arr.dtype.kind not in "fiu":
            return self._one_by_one(agents, values)
        for v in values:
            if type(v) is not np.ndarray or v.dtype.kind != "f":
                # stacking promotes bool arrays and hides bools in python sequences: look closer
                self._check_python_items(agents, values)
                break
        if arr.dtype.kind != "f":
            # integers range-checked as integers overflow (abs(int64 min) < 0): compare floats
            arr = arr.astype(np.float64)
        worst = np.abs(arr).max()
        if not worst <= 1.0 and not (self.clip and np.isfinite(worst)):
            return self._one_by_one(agents, values)
        return arr

    def _scaled(self, arr: NDArray[Any]) -> NDArray[np.float64]:
        """Physical controls of the first two entries of each action."""
        buf = self._buf
        np.multiply(arr[:, :2], self._scale, out=buf)
        np.add(buf, self._offset, out=buf)
        # exact bounds (also absorbs one-ulp rounding and, with clip=True, out-of-range input)
        np.minimum(buf, self._hi, out=buf)
        np.maximum(buf, self._lo, out=buf)
        return buf

    def _check_python_items(self, agents: Sequence[str], values: list[Any]) -> None:
        for agent, value in zip(agents, values, strict=True):
            if isinstance(value, np.ndarray):
                if value.dtype.kind not in "fiu":
                    self._one(agent, value)  # raises, naming the agent
                continue
            for item in value:
                if isinstance(item, (bool, np.bool_)) or not isinstance(
                    item, (int, float, np.integer, np.floating)
                ):
                    raise ValueError(
                        f"action of {agent!r} holds {item!r} ({type(item).__name__}); "
                        f"{self.expected} or a list of floats"
                    )

    def _one_by_one(self, agents: Sequence[str], values: list[Any]) -> NDArray[np.float64]:
        """The slow path: check every action on its own (raising a ValueError that names the
        first bad one) and stack them as float64 (mixed types that do not stack are fine)."""
        return np.stack(
            [self._one(agent, value) for agent, value in zip(agents, values, strict=True)]
        )

    def _one(self, agent: str, value: Any) -> NDArray[np.float64]:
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
            self._check_python_items([agent], [value])
            try:
                a = np.asarray(value, dtype=np.float64)
            except OverflowError:
                raise ValueError(
                    f"action of {agent!r} holds a number too large for a float: {value!r}; "
                    f"{expected}"
                ) from None
        else:
            if given.dtype.kind not in "fiu":
                raise ValueError(
                    f"action of {agent!r} has dtype {given.dtype} ({value!r}); {expected}"
                )
            if given.shape != (self.width,):
                raise ValueError(f"action of {agent!r} has shape {given.shape}; {expected}")
            if python_sequence:
                self._check_python_items([agent], [value])
            a = given.astype(np.float64)  # range checks on integers overflow (abs(int64 min))
        if not np.isfinite(a).all():
            raise ValueError(
                f"action of {agent!r} is not finite: {a.tolist()}; NaN and inf are never "
                f"allowed; {expected}"
            )
        if not self.clip and np.abs(a).max() > 1.0:
            raise ValueError(
                f"action of {agent!r} is out of range: {given.tolist()}; {expected} "
                "(or pass clip_actions=True to clip)"
            )
        return a


class HybridCodec(ControlCodec):
    """``Box(-1, 1, (3,), float32)``: ``a[0]``, ``a[1]`` as in ``"control"``; ``a[2] > 0``
    means "use the IDC planner" (then ``a[0]`` and ``a[1]`` are ignored, but must still lie
    in the space)."""

    width = 3
    expected = (
        "expected 3 real numbers in [-1, 1] (a float32/float64 array of shape (3,)): "
        "speed, steering, and > 0 to use the IDC planner"
    )

    def to_controls(self, agents: Sequence[str], values: list[Any]) -> Decoded:
        arr = self._checked(agents, values)
        return self._scaled(arr), arr[:, 2] > 0


class DiscreteCodec(ActionCodec):
    """``Discrete(K + 1)``: an index into :data:`CONTROL_PRIMITIVES`, or
    :data:`PLANNER_ACTION` (the last index) for the IDC planner.

    An index out of range is refused even with ``clip=True``: clipping is for ``Box`` actions,
    and a clipped index would be another action (any index past the end, the planner).
    """

    def __init__(
        self, n: int, v_min: float, v_max: float, phi_max: float, clip: bool = False
    ) -> None:
        self.n = n
        self.clip = clip
        # the planner row's control is never used: the core plans for that agent
        self.table = np.vstack([primitive_controls(v_min, v_max, phi_max), np.zeros((1, 2))])
        self.k = len(self.table)
        self._buf = np.zeros((n, 2), dtype=np.float64)
        self.space = self.make_space()

    def make_space(self) -> spaces.Discrete:
        return spaces.Discrete(self.k)

    def to_controls(self, agents: Sequence[str], values: list[Any]) -> Decoded:
        idx = self._indices(agents, values)
        np.take(self.table, idx, axis=0, out=self._buf)
        return self._buf, idx == PLANNER_ACTION

    def _indices(self, agents: Sequence[str], values: list[Any]) -> NDArray[np.integer[Any]]:
        """The ``(n,)`` indices; vectorised unless some action is bad or the actions do not
        stack into one integer array (say Python ints with a ``np.uint64``, which numpy stacks
        as floats)."""
        for value in values:
            kind = type(value)
            if kind is bool or kind is np.bool_:
                return self._one_by_one(agents, values)
        try:
            idx = np.asarray(values)
        except (ValueError, TypeError):
            return self._one_by_one(agents, values)
        if idx.shape != (self.n,) or idx.dtype.kind not in "iu":
            return self._one_by_one(agents, values)
        if idx.min() < 0 or idx.max() >= self.k:  # compared as integers: no overflow
            return self._one_by_one(agents, values)
        return idx

    def _one_by_one(self, agents: Sequence[str], values: list[Any]) -> NDArray[np.intp]:
        """Check every action on its own, raising a ValueError that names the first bad one."""
        expected = (
            f"expected an integer in [0, {self.k - 1}] (Python int or numpy integer; "
            f"{PLANNER_ACTION} = use the IDC planner)"
        )
        out = []
        for agent, value in zip(agents, values, strict=True):
            if isinstance(value, (bool, np.bool_)):
                raise ValueError(f"action of {agent!r} is the bool {bool(value)}; {expected}")
            if isinstance(value, np.ndarray) and value.shape == () and value.dtype.kind in "iu":
                value = value.item()
            if not isinstance(value, (int, np.integer)):
                raise ValueError(
                    f"action of {agent!r} is {value!r} ({type(value).__name__}); {expected}"
                )
            index = int(value)
            if not 0 <= index < self.k:
                raise ValueError(
                    f"action of {agent!r} is out of range: {index}; {expected} "
                    "(clip_actions does not apply to discrete actions)"
                )
            out.append(index)
        return np.array(out, dtype=np.intp)


def make_codec(
    mode: str, n: int, v_min: float, v_max: float, phi_max: float, clip: bool
) -> ActionCodec:
    """The codec of ``action_mode`` ``mode``."""
    if mode == "hybrid":
        return HybridCodec(n, v_min, v_max, phi_max, clip)
    if mode == "control":
        return ControlCodec(n, v_min, v_max, phi_max, clip)
    if mode == "discrete":
        return DiscreteCodec(n, v_min, v_max, phi_max, clip)
    raise ValueError(
        f"action_mode={mode!r} is not supported; allowed values: 'hybrid', 'control', 'discrete'"
    )
