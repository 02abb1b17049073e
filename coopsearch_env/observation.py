"""Named views of the flat per-agent observation vector.

The core describes the layout as ``(name, start, length)`` triples (``Simulator.obs_layout()``)
and the rule of each part's shape (``_core.observation_parts()``: fixed, one value per cell,
rows of a width, or a vector). :class:`ObservationLayout` adds each part's shape:

============  ==============  ==========================================================
part          shape           content
============  ==============  ==========================================================
own_pose      ``(6,)``        the agent's own pose, normalised
own_map       ``(ny, nx)``    the agent's own uncertainty map ``U_i``
neighbors     ``(K, 6)``      the ``K`` nearest perceived neighbours (relative, with a
                              presence flag), ``K = obs_neighbors``
targets       ``(m, 4)``      what the agent knows of each target, ``m = n_targets``
time_left     ``(1,)``        share of the episode left
rays          ``(R,)``        only with ``obs_rays=R > 0``: a range sensor; ray ``k`` points
                              ``2 pi k / R`` anticlockwise from the heading (``k = 0``
                              ahead) and holds the distance to the first wall or obstacle
                              over ``obs_ray_range``, clipped to 1 (0 from a pose not free)
prior         ``(ny, nx)``    only with ``obs_prior=True``: the prior map, the probability
                              of a target per cell (flat without hotspot clusters)
============  ==============  ==========================================================

Parts are views (no copy). Batched observations of shape ``(..., obs_dim)`` split into parts
of shape ``(..., *part_shape)``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from coopsearch_env import _core

__all__ = ["ObservationLayout", "ObservationPart", "split_observation"]

#: The core's rule of each part's shape, by name: ``(kind, width)``, ``kind`` one of ``"fixed"``
#: (always ``width`` values), ``"map"`` (one value per cell, shaped ``(ny, nx)``), ``"rows"``
#: (rows of ``width``) and ``"vector"``.
PART_SHAPES: Mapping[str, tuple[str, int]] = {
    name: (kind, width) for name, kind, width in _core.observation_parts()
}


@dataclass(frozen=True)
class ObservationPart:
    """One named slice ``[start, start + length)`` of the observation, with its shape."""

    name: str
    start: int
    length: int
    shape: tuple[int, ...]

    @property
    def stop(self) -> int:
        return self.start + self.length


@dataclass(frozen=True)
class ObservationLayout:
    """The observation's parts, in order."""

    parts: tuple[ObservationPart, ...]
    size: int

    @classmethod
    def from_core(
        cls, raw: Iterable[tuple[str, int, int]], grid: tuple[int, int]
    ) -> ObservationLayout:
        """Build from ``Simulator.obs_layout()`` and the config's ``grid = (nx, ny)``."""
        nx, ny = int(grid[0]), int(grid[1])
        parts = []
        size = 0
        for name, start, length in raw:
            start, length = int(start), int(length)
            kind, width = PART_SHAPES.get(name, ("vector", 0))
            shape: tuple[int, ...] = (length,)
            if kind == "map":
                if length != nx * ny:
                    raise ValueError(
                        f"observation part {name!r} has length {length}, expected "
                        f"nx * ny = {nx} * {ny} = {nx * ny}"
                    )
                shape = (ny, nx)
            elif kind == "rows":
                if length % width:
                    raise ValueError(
                        f"observation part {name!r} has length {length}, not a multiple of "
                        f"its row width {width}"
                    )
                shape = (length // width, width)
            elif kind == "fixed" and length != width:
                raise ValueError(f"observation part {name!r} has length {length}, expected {width}")
            parts.append(ObservationPart(str(name), start, length, shape))
            size = max(size, start + length)
        return cls(tuple(parts), size)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parts)

    def __getitem__(self, name: str) -> ObservationPart:
        for part in self.parts:
            if part.name == name:
                return part
        raise KeyError(f"no observation part {name!r}; parts: {', '.join(self.names)}")

    def split(self, obs: NDArray[Any]) -> dict[str, NDArray[Any]]:
        """Views of ``obs`` (shape ``(..., size)``), one per part, reshaped."""
        obs = np.asarray(obs)
        if obs.ndim == 0 or obs.shape[-1] != self.size:
            raise ValueError(
                f"observation has shape {obs.shape}; expected (..., {self.size}) for this layout"
            )
        lead = obs.shape[:-1]
        return {p.name: obs[..., p.start : p.stop].reshape(*lead, *p.shape) for p in self.parts}


def split_observation(
    obs: NDArray[Any],
    layout: ObservationLayout | Iterable[tuple[str, int, int]],
    grid: tuple[int, int] | None = None,
) -> dict[str, NDArray[Any]]:
    """Split one agent's observation (or a batch of them) into its named parts.

    ``layout`` is an :class:`ObservationLayout` (``env.obs_layout``) or the raw
    ``Simulator.obs_layout()`` list, which needs ``grid = (nx, ny)`` to shape ``own_map``.
    """
    if not isinstance(layout, ObservationLayout):
        if grid is None:
            raise ValueError(
                "split_observation needs grid=(nx, ny) with a raw layout list; or pass "
                "env.obs_layout"
            )
        layout = ObservationLayout.from_core(layout, grid)
    return layout.split(obs)
