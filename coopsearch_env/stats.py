"""Statistics for comparing policies over several runs and tasks, with numpy alone.

These are the estimators of Agarwal et al., "Deep Reinforcement Learning at the Edge of the
Statistical Precipice" (NeurIPS 2021), with the same definitions as their ``rliable`` library,
which ``baselines/crosscheck_rliable.py`` compares against:

- :func:`iqm`, the interquartile mean: the mean of the middle half of every score of every run
  and task (``scipy.stats.trim_mean(scores, 0.25, axis=None)``: ``int(n / 4)`` scores cut from
  each end of the ``n`` sorted scores);
- :func:`mean` and :func:`median` of the per-task means, and :func:`optimality_gap`;
- :func:`stratified_bootstrap`, a percentile confidence interval of any of them, from resamples
  that draw runs with replacement within each task (the tasks are never mixed);
- :func:`probability_of_improvement`, ``P(X > Y)``: for each task the Mann-Whitney U statistic
  of X's runs against Y's over the number of pairs (a tie counts a half), averaged over tasks,
  with :func:`probability_of_improvement_interval` for its interval;
- :func:`performance_profile`, the fraction of scores better than each threshold.

Scores are matrices ``(runs, tasks)``: ``scores[i, t]`` is run ``i``'s score on task ``t``.
A run is whatever was repeated independently: a training seed (its score on a task the mean
over evaluation episodes) or, for a policy that is not trained, one evaluation episode.

Which way is better matters only where scores are compared (improvement, optimality gap,
profiles): those take ``lower_is_better``, ``False`` by default as in ``rliable``. A lower
mean uncertainty ``M'[eta]`` is better, so judge it with ``lower_is_better=True``.

Every interval is deterministic: the resamples come from ``numpy.random.default_rng(seed)``,
and the same seed and shapes give the same resamples for every method (common random
numbers, so two methods' intervals are not apart by the luck of their draws).

Example::

    from coopsearch_env import stats

    scores = np.array([[0.33, 0.24, 0.18], [0.35, 0.26, 0.19], ...])  # (runs, tasks)
    stats.stratified_bootstrap(scores, "iqm")  # Interval(value=..., low=..., high=...)
    stats.probability_of_improvement_interval(learned, idc, lower_is_better=True)
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "DEFAULT_REPS",
    "STATISTICS",
    "Interval",
    "bootstrap_indices",
    "interval_estimates",
    "iqm",
    "mean",
    "median",
    "optimality_gap",
    "performance_profile",
    "probability_of_improvement",
    "probability_of_improvement_interval",
    "stratified_bootstrap",
]

#: Bootstrap resamples unless told otherwise.
DEFAULT_REPS = 2_000
#: Resampled scores held in memory at once (the resamples are evaluated in chunks this big).
_CHUNK_SCORES = 1 << 20

Statistic = Callable[[NDArray[np.float64]], Any]


# ------------------------------------------------------------------------------- checks
def _scores(scores: ArrayLike, name: str = "scores") -> NDArray[np.float64]:
    """``scores`` as a float matrix ``(..., runs, tasks)`` of finite numbers, or a ValueError."""
    try:
        a = np.asarray(scores, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numbers in a (runs, tasks) matrix") from None
    if a.ndim < 2:
        hint = f"; for one task use {name}[:, None]" if a.ndim == 1 else ""
        raise ValueError(f"{name} must be a (runs, tasks) matrix, got shape {a.shape}{hint}")
    if a.shape[-2] < 1 or a.shape[-1] < 1:
        raise ValueError(f"{name} needs at least one run and one task, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} must be finite numbers (no NaN or infinity)")
    return a


def _matrix(scores: ArrayLike, name: str = "scores") -> NDArray[np.float64]:
    a = _scores(scores, name)
    if a.ndim != 2:
        raise ValueError(f"{name} must be a (runs, tasks) matrix, got shape {a.shape}")
    return a


def _reps(reps: object) -> int:
    if isinstance(reps, bool) or not isinstance(reps, (int, np.integer)) or reps < 1:
        raise ValueError(f"reps must be an integer of at least 1, got {reps!r}")
    return int(reps)


def _confidence(confidence: object) -> float:
    if isinstance(confidence, bool) or not isinstance(confidence, (int, float, np.floating)):
        raise ValueError(f"confidence must be a number in (0, 1), got {confidence!r}")
    if not 0.0 < float(confidence) < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    return float(confidence)


def _rng(seed: object) -> np.random.Generator:
    if isinstance(seed, np.random.Generator):
        return seed
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0 or a numpy Generator, got {seed!r}")
    return np.random.default_rng(int(seed))


def _scalar(value: NDArray[np.float64]) -> Any:
    return float(value) if np.ndim(value) == 0 else value


# ------------------------------------------------------------------------------- estimators
# The private forms take (..., runs, tasks) arrays that are known to be good and reduce the
# last two axes: the bootstrap calls them on a whole chunk of resamples at once.
def _iqm(a: NDArray[np.float64]) -> NDArray[np.float64]:
    flat = np.sort(a.reshape(*a.shape[:-2], -1), axis=-1)
    n = flat.shape[-1]
    cut = int(0.25 * n)  # scipy.stats.trim_mean's cut, exact: n / 4 is a binary fraction
    return flat[..., cut : n - cut].mean(axis=-1)  # type: ignore[no-any-return]


def _mean(a: NDArray[np.float64]) -> NDArray[np.float64]:
    return a.mean(axis=-2).mean(axis=-1)  # type: ignore[no-any-return]


def _median(a: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.median(a.mean(axis=-2), axis=-1)  # type: ignore[no-any-return]


#: The estimators :func:`stratified_bootstrap` knows by name.
STATISTICS: dict[str, Statistic] = {"iqm": _iqm, "mean": _mean, "median": _median}


def iqm(scores: ArrayLike) -> Any:
    """The interquartile mean of every score of every run and task (for ``n`` scores in all,
    the mean of the sorted scores less ``int(n / 4)`` at each end; fewer than 4 scores are
    averaged whole). Leading axes of a ``(..., runs, tasks)`` array are kept."""
    return _scalar(_iqm(_scores(scores)))


def mean(scores: ArrayLike) -> Any:
    """The mean over tasks of each task's mean over runs."""
    return _scalar(_mean(_scores(scores)))


def median(scores: ArrayLike) -> Any:
    """The median over tasks of each task's mean over runs."""
    return _scalar(_median(_scores(scores)))


def optimality_gap(scores: ArrayLike, threshold: float, lower_is_better: bool = False) -> Any:
    """How far the scores fall short of ``threshold`` on average, scores better than it
    counted as reaching it: ``threshold - mean(min(score, threshold))``, or with
    ``lower_is_better`` ``mean(max(score, threshold)) - threshold``. Zero when every score
    reaches the threshold."""
    a = _scores(scores)
    limit = float(threshold)
    if not np.isfinite(limit):
        raise ValueError(f"threshold must be a finite number, got {threshold!r}")
    flat = a.reshape(*a.shape[:-2], -1)
    if lower_is_better:
        return _scalar(np.maximum(flat, limit).mean(axis=-1) - limit)
    return _scalar(limit - np.minimum(flat, limit).mean(axis=-1))


def performance_profile(
    scores: ArrayLike, thresholds: ArrayLike, lower_is_better: bool = False
) -> NDArray[np.float64]:
    """For each threshold, the fraction of all scores (every run of every task) better than
    it: above it, or below it with ``lower_is_better``. Returns one value per threshold."""
    a = _matrix(scores).ravel()
    taus = np.asarray(thresholds, dtype=np.float64).ravel()
    better = a[None, :] < taus[:, None] if lower_is_better else a[None, :] > taus[:, None]
    return better.mean(axis=1)  # type: ignore[no-any-return]


def _pair_scores(
    x: NDArray[np.float64], y: NDArray[np.float64], lower: bool
) -> NDArray[np.float64]:
    """``(tasks, runs_x, runs_y)``: 1 where X's run beats Y's on the task, 1/2 for a tie."""
    xs, ys = x.T[:, :, None], y.T[:, None, :]
    wins = xs < ys if lower else xs > ys
    scores: NDArray[np.float64] = wins + 0.5 * (xs == ys)
    return scores


def _two_matrices(x: ArrayLike, y: ArrayLike) -> tuple[NDArray[np.float64], ...]:
    a, b = _matrix(x, "scores_x"), _matrix(y, "scores_y")
    if a.shape[1] != b.shape[1]:
        raise ValueError(
            f"scores_x and scores_y must have the same tasks (columns): {a.shape[1]} against "
            f"{b.shape[1]}"
        )
    return a, b


def probability_of_improvement(
    scores_x: ArrayLike, scores_y: ArrayLike, lower_is_better: bool = False
) -> float:
    """``P(X > Y)``: on each task, the chance that a run of X beats a run of Y, ties counted
    half (the Mann-Whitney U statistic over ``runs_x * runs_y``); averaged over the tasks.

    ``scores_x`` is ``(runs_x, tasks)`` and ``scores_y`` ``(runs_y, tasks)``, the same tasks
    in the same order. With ``lower_is_better``, beating means scoring lower. Identical
    inputs give exactly 0.5, and X better than Y on every pair of runs gives 1.0.
    """
    a, b = _two_matrices(scores_x, scores_y)
    return float(_pair_scores(a, b, lower_is_better).mean(axis=(1, 2)).mean())


# ------------------------------------------------------------------------------- intervals
@dataclass(frozen=True)
class Interval:
    """A point estimate with its bootstrap percentile interval ``[low, high]``."""

    value: float
    low: float
    high: float
    confidence: float
    reps: int

    def contains(self, x: float) -> bool:
        return self.low <= x <= self.high

    def as_dict(self) -> dict[str, float | int]:
        return {
            "value": self.value,
            "low": self.low,
            "high": self.high,
            "confidence": self.confidence,
            "reps": self.reps,
        }

    def format(self, digits: int = 3) -> str:
        """``value [low, high]``."""
        return f"{self.value:.{digits}f} [{self.low:.{digits}f}, {self.high:.{digits}f}]"


def bootstrap_indices(
    runs: int, tasks: int, reps: int, seed: int | np.random.Generator = 0
) -> NDArray[np.int64]:
    """The run drawn for each resample, run slot and task: ``(reps, runs, tasks)`` integers in
    ``[0, runs)``, each task's column drawn on its own, with replacement; these are the draws
    :func:`stratified_bootstrap` makes for that seed."""
    return np.concatenate(list(_index_chunks(runs, tasks, _reps(reps), _rng(seed))))


def _chunk(runs: int, tasks: int) -> int:
    return max(1, _CHUNK_SCORES // (runs * tasks))


def _index_chunks(
    runs: int, tasks: int, reps: int, rng: np.random.Generator
) -> Iterator[NDArray[np.int64]]:
    step = _chunk(runs, tasks)
    for start in range(0, reps, step):
        yield rng.integers(0, runs, size=(min(step, reps - start), runs, tasks))


def _given_chunks(
    indices: ArrayLike, runs: int, tasks: int, name: str
) -> tuple[int, Iterator[NDArray[np.int64]]]:
    idx = np.asarray(indices)
    if idx.ndim != 3 or idx.shape[1:] != (runs, tasks) or idx.shape[0] < 1:
        raise ValueError(
            f"{name} must have shape (reps, {runs}, {tasks}) for these scores, got {idx.shape}"
        )
    if not np.issubdtype(idx.dtype, np.integer) or idx.min() < 0 or idx.max() >= runs:
        raise ValueError(f"{name} must be integers in [0, {runs})")
    step = _chunk(runs, tasks)
    return idx.shape[0], (idx[k : k + step] for k in range(0, idx.shape[0], step))


def _percentiles(values: NDArray[np.float64], confidence: float) -> tuple[float, float]:
    alpha = (1.0 - confidence) / 2.0  # the same percentiles as arch's conf_int
    low, high = np.percentile(values, [100.0 * alpha, 100.0 * (1.0 - alpha)])
    return float(low), float(high)


def stratified_bootstrap(
    scores: ArrayLike,
    statistic: str | Statistic = "iqm",
    *,
    reps: int = DEFAULT_REPS,
    confidence: float = 0.95,
    seed: int | np.random.Generator = 0,
    indices: ArrayLike | None = None,
) -> Interval:
    """``statistic`` of ``scores`` with its stratified bootstrap percentile interval.

    Each of ``reps`` resamples keeps the tasks and draws, for each task on its own, as many
    runs as it has, with replacement, from that task's runs; the interval is the
    ``(1 - confidence) / 2`` and ``(1 + confidence) / 2`` percentiles of the statistic over
    the resamples (linear interpolation, as ``numpy.percentile``).

    Args:
        scores: ``(runs, tasks)``.
        statistic: ``"iqm"``, ``"mean"``, ``"median"`` (:data:`STATISTICS`) or a function
            that reduces the last two axes of a ``(k, runs, tasks)`` array to ``(k,)``.
        reps: resamples.
        confidence: the interval's level.
        seed: seed of the resamples (or a numpy Generator, which is advanced).
        indices: the resamples' draws, ``(reps, runs, tasks)`` (:func:`bootstrap_indices`),
            instead of drawing them; then ``reps`` and ``seed`` are not used.
    """
    a = _matrix(scores)
    runs, tasks = a.shape
    function = _statistic(statistic)
    level = _confidence(confidence)
    if indices is None:
        count = _reps(reps)
        chunks: Iterator[NDArray[np.int64]] = _index_chunks(runs, tasks, count, _rng(seed))
    else:
        count, chunks = _given_chunks(indices, runs, tasks, "indices")
    columns = np.arange(tasks)
    values = np.concatenate([_apply(function, a[idx, columns], len(idx)) for idx in chunks])
    point = float(np.asarray(_apply(function, a[None], 1))[0])
    low, high = _percentiles(values, level)
    return Interval(point, low, high, level, count)


def _statistic(statistic: str | Statistic) -> Statistic:
    if isinstance(statistic, str):
        if statistic not in STATISTICS:
            raise ValueError(
                f"statistic {statistic!r} is not known; allowed: {', '.join(STATISTICS)} or a "
                "function of a (k, runs, tasks) array"
            )
        return STATISTICS[statistic]
    if not callable(statistic):
        raise ValueError(f"statistic must be a name or a function, got {statistic!r}")
    return statistic


def _apply(function: Statistic, resamples: NDArray[np.float64], k: int) -> NDArray[np.float64]:
    out = np.asarray(function(resamples), dtype=np.float64)
    if out.shape != (k,):
        raise ValueError(
            f"the statistic must reduce a (k, runs, tasks) array to shape (k,): for k = {k} "
            f"it gave shape {out.shape}"
        )
    return out


def probability_of_improvement_interval(
    scores_x: ArrayLike,
    scores_y: ArrayLike,
    *,
    lower_is_better: bool = False,
    reps: int = DEFAULT_REPS,
    confidence: float = 0.95,
    seed: int | np.random.Generator = 0,
    indices: tuple[ArrayLike, ArrayLike] | None = None,
) -> Interval:
    """:func:`probability_of_improvement` with its stratified bootstrap percentile interval:
    X's and Y's runs are resampled on their own, each within each task.

    ``indices``: the draws ``(ix, iy)``, shaped ``(reps, runs_x, tasks)`` and
    ``(reps, runs_y, tasks)``, instead of drawing them (in each chunk of resamples X's draws
    come first, then Y's).
    """
    a, b = _two_matrices(scores_x, scores_y)
    level = _confidence(confidence)
    pairs = _pair_scores(a, b, lower_is_better)  # (tasks, runs_x, runs_y)
    (rx, tasks), ry = a.shape, b.shape[0]
    if indices is None:
        count = _reps(reps)
        rng = _rng(seed)
        step = min(_chunk(rx, tasks), _chunk(ry, tasks))
        chunks: Iterator[tuple[NDArray[np.int64], NDArray[np.int64]]] = (
            (
                rng.integers(0, rx, size=(min(step, count - k), rx, tasks)),
                rng.integers(0, ry, size=(min(step, count - k), ry, tasks)),
            )
            for k in range(0, count, step)
        )
    else:
        if not isinstance(indices, tuple) or len(indices) != 2:
            raise ValueError("indices must be a pair (ix, iy) of index arrays")
        count, xs = _given_chunks(indices[0], rx, tasks, "indices[0]")
        count_y, ys = _given_chunks(indices[1], ry, tasks, "indices[1]")
        if count_y != count:
            raise ValueError(f"indices[0] has {count} resamples and indices[1] {count_y}")
        chunks = zip(xs, ys, strict=True)
    values = np.concatenate([_resampled_improvement(pairs, ix, iy) for ix, iy in chunks])
    point = float(pairs.mean(axis=(1, 2)).mean())
    low, high = _percentiles(values, level)
    return Interval(point, low, high, level, count)


def _counts(idx: NDArray[np.int64], runs: int) -> NDArray[np.float64]:
    """How often each run is drawn: ``(k, runs, tasks)`` draws to ``(k, tasks, runs)``."""
    k, _, tasks = idx.shape
    cell = (np.arange(k)[:, None, None] * tasks + np.arange(tasks)[None, None, :]) * runs + idx
    flat = np.bincount(cell.ravel(), minlength=k * tasks * runs)
    return flat.reshape(k, tasks, runs).astype(np.float64)


def _resampled_improvement(
    pairs: NDArray[np.float64], ix: NDArray[np.int64], iy: NDArray[np.int64]
) -> NDArray[np.float64]:
    # A resample's U statistic on a task is the sum of the original pair scores over the drawn
    # runs, i.e. cx^T P cy for the draw counts cx and cy: no resample is built.
    tasks, rx, ry = pairs.shape
    cx, cy = _counts(ix, rx), _counts(iy, ry)
    u = np.stack([((cx[:, t] @ pairs[t]) * cy[:, t]).sum(axis=1) for t in range(tasks)], axis=1)
    return u.mean(axis=1) / (rx * ry)  # type: ignore[no-any-return]


def interval_estimates(
    score_dict: Mapping[str, ArrayLike],
    statistics: Sequence[str] = ("iqm", "mean"),
    *,
    reps: int = DEFAULT_REPS,
    confidence: float = 0.95,
    seed: int = 0,
) -> dict[str, dict[str, Interval]]:
    """Each method's ``statistics`` with their stratified bootstrap intervals:
    ``{method: {statistic: Interval}}``. Every method and statistic is resampled from the same
    seed, so methods with as many runs and tasks share their draws."""
    return {
        method: {
            name: stratified_bootstrap(scores, name, reps=reps, confidence=confidence, seed=seed)
            for name in statistics
        }
        for method, scores in score_dict.items()
    }
