"""Repeated timing runs summarised as the README reports speed: the median of the rounds with a
95 % bootstrap interval of that median.

A round is one whole measurement (a JSON-like tree of dicts and lists whose float leaves are
figures). Rounds of the same script have the same shape; every float leaf becomes the median of
its values over the rounds, and ``intervals`` gives the bootstrap interval of each such median
at the same place in the tree. Ratios taken within a round (x VMAS, a share of the core's rate)
are leaves too, so their medians compare cases measured side by side.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np

#: Bootstrap resamples of the rounds, and the seed of their draws (the interval is reproducible).
RESAMPLES = 10_000
BOOTSTRAP_SEED = 0


def _is_figure(value: object) -> bool:
    return isinstance(value, float)


def medians(rounds: Sequence[Any]) -> Any:
    """The rounds' common tree with each float leaf replaced by its median over the rounds;
    other leaves (team sizes, names, byte counts) must agree between rounds and are kept."""
    first = rounds[0]
    if isinstance(first, dict):
        return {key: medians([r[key] for r in rounds]) for key in first}
    if isinstance(first, list):
        if any(len(r) != len(first) for r in rounds):
            raise ValueError("rounds of different lengths cannot be summarised together")
        return [medians(list(items)) for items in zip(*rounds, strict=True)]
    if _is_figure(first) and all(_is_figure(r) for r in rounds):
        return float(np.median(rounds))
    return first


def median_interval(values: Sequence[float], confidence: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap interval of the median of ``values`` (resampled with replacement)."""
    data = np.asarray(values, dtype=np.float64)
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    resampled = np.median(data[rng.integers(0, len(data), (RESAMPLES, len(data)))], axis=1)
    tail = (1.0 - confidence) / 2.0 * 100.0
    low, high = np.percentile(resampled, [tail, 100.0 - tail])
    return float(low), float(high)


def intervals(rounds: Sequence[Any]) -> Any:
    """The same tree as ``medians``, holding ``[low, high]`` for each float leaf and ``None``
    for the rest."""
    first = rounds[0]
    if isinstance(first, dict):
        return {key: intervals([r[key] for r in rounds]) for key in first}
    if isinstance(first, list):
        return [intervals(list(items)) for items in zip(*rounds, strict=True)]
    if _is_figure(first) and all(_is_figure(r) for r in rounds):
        return list(median_interval(rounds))
    return None


def load_average() -> str:
    """The machine's load averages over 1, 5 and 15 minutes, as ``uptime`` gives them, to print
    beside the figures."""
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


def with_interval(value: float, interval: Sequence[float] | None, fmt: str = ",.0f") -> str:
    """``median [low, high]`` in one format, for the scripts' tables."""
    if interval is None:
        return format(value, fmt)
    return f"{value:{fmt}} [{interval[0]:{fmt}}, {interval[1]:{fmt}}]"
