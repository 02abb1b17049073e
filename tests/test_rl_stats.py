"""``coopsearch_env.stats``: IQM, stratified bootstrap intervals, probability of improvement."""

from __future__ import annotations

import numpy as np
import pytest

from coopsearch_env import stats


# ------------------------------------------------------------------------------- estimators
@pytest.mark.parametrize(
    ("scores", "expected"),
    [
        ([[1.0]], 1.0),
        ([[3.0], [1.0], [2.0]], 2.0),  # fewer than 4 scores: nothing is cut
        ([[4.0], [1.0], [3.0], [2.0]], 2.5),  # 1 cut from each end: mean(2, 3)
        ([[5.0], [1.0], [4.0], [2.0], [3.0]], 3.0),  # int(5 / 4) = 1: mean(2, 3, 4)
        ([[1.0], [2.0], [3.0], [4.0], [5.0], [100.0]], 3.5),  # the outlier is cut
        # 8 scores over 2 tasks, flattened: 1 2 3 4 10 20 30 40, 2 cut: mean(3, 4, 10, 20)
        ([[1.0, 10.0], [2.0, 20.0], [3.0, 30.0], [4.0, 40.0]], 9.25),
    ],
)
def test_iqm_by_hand(scores: list[list[float]], expected: float) -> None:
    assert stats.iqm(scores) == pytest.approx(expected, abs=1e-15)


def test_iqm_is_scipys_trim_mean_over_all_scores() -> None:
    scipy_stats = pytest.importorskip("scipy.stats")
    rng = np.random.default_rng(3)
    for runs, tasks in [(1, 1), (2, 3), (5, 3), (7, 4), (10, 5), (33, 2)]:
        a = rng.lognormal(size=(runs, tasks))
        assert stats.iqm(a) == pytest.approx(scipy_stats.trim_mean(a, 0.25, axis=None), 1e-13)


def test_mean_and_median_are_over_the_task_means() -> None:
    scores = [[1.0, 10.0, 0.0], [3.0, 20.0, 2.0]]  # task means 2, 15, 1
    assert stats.mean(scores) == pytest.approx(6.0)
    assert stats.median(scores) == pytest.approx(2.0)


def test_estimators_keep_leading_axes() -> None:
    batch = np.arange(24.0).reshape(2, 4, 3)
    np.testing.assert_allclose(stats.iqm(batch), [stats.iqm(batch[0]), stats.iqm(batch[1])])
    np.testing.assert_allclose(stats.mean(batch), [stats.mean(batch[0]), stats.mean(batch[1])])


def test_optimality_gap_in_both_directions() -> None:
    # higher is better: 1 - mean(min(0.5, 1), min(1.5, 1))
    assert stats.optimality_gap([[0.5], [1.5]], threshold=1.0) == pytest.approx(0.25)
    # lower is better: mean(max(0.2, 0.3), max(0.5, 0.3)) - 0.3
    assert stats.optimality_gap([[0.2], [0.5]], 0.3, lower_is_better=True) == pytest.approx(0.1)
    assert stats.optimality_gap([[0.1], [0.2]], 0.3, lower_is_better=True) == 0.0


def test_performance_profile_in_both_directions() -> None:
    scores = [[1.0], [2.0], [3.0], [4.0]]
    np.testing.assert_allclose(stats.performance_profile(scores, [0, 2.5, 4]), [1.0, 0.5, 0.0])
    np.testing.assert_allclose(
        stats.performance_profile(scores, [0, 2.5, 4], lower_is_better=True), [0.0, 0.5, 0.75]
    )


# ------------------------------------------------------------------------------- improvement
def test_probability_of_improvement_by_hand() -> None:
    assert stats.probability_of_improvement([[1.0], [3.0]], [[2.0]]) == 0.5
    assert stats.probability_of_improvement([[2.0], [3.0]], [[2.0]]) == 0.75  # a tie is half
    # per task, then averaged: task 0 gives 1, task 1 gives 0
    assert stats.probability_of_improvement([[5.0, 0.0]], [[1.0, 1.0]]) == 0.5


def test_identical_inputs_give_one_half() -> None:
    rng = np.random.default_rng(0)
    x = np.round(rng.normal(size=(9, 4)), 1)  # ties inside the sample too
    assert stats.probability_of_improvement(x, x) == 0.5
    assert stats.probability_of_improvement(x, x, lower_is_better=True) == 0.5
    interval = stats.probability_of_improvement_interval(x, x, reps=500)
    assert interval.value == 0.5 and interval.low < 0.5 < interval.high


def test_separated_inputs_give_one_and_the_direction_flips_it() -> None:
    low = np.linspace(0.1, 0.2, 12).reshape(4, 3)
    high = low + 1.0
    assert stats.probability_of_improvement(high, low) == 1.0
    assert stats.probability_of_improvement(low, high) == 0.0
    # M'[eta]: lower is better, so the low scores improve on the high ones
    assert stats.probability_of_improvement(low, high, lower_is_better=True) == 1.0
    assert stats.probability_of_improvement(high, low, lower_is_better=True) == 0.0
    interval = stats.probability_of_improvement_interval(low, high, lower_is_better=True)
    assert (interval.value, interval.low, interval.high) == (1.0, 1.0, 1.0)


def test_probability_of_improvement_is_the_mann_whitney_u() -> None:
    scipy_stats = pytest.importorskip("scipy.stats")
    rng = np.random.default_rng(5)
    x, y = np.round(rng.normal(0.3, 1, (7, 3)), 1), np.round(rng.normal(0, 1, (11, 3)), 1)
    expected = np.mean(
        [scipy_stats.mannwhitneyu(x[:, t], y[:, t]).statistic / 77 for t in range(3)]
    )
    assert stats.probability_of_improvement(x, y) == pytest.approx(expected, abs=1e-15)


def test_improvement_interval_matches_resampling_by_hand() -> None:
    # the interval's shortcut (draw counts times the pair scores) against building each
    # resample and computing the probability on it
    rng = np.random.default_rng(9)
    x, y = np.round(rng.normal(0.2, 1, (6, 2)), 1), np.round(rng.normal(0, 1, (4, 2)), 1)
    ix = rng.integers(0, 6, size=(50, 6, 2))
    iy = rng.integers(0, 4, size=(50, 4, 2))
    cols = np.arange(2)
    by_hand = [stats.probability_of_improvement(x[a, cols], y[b, cols]) for a, b in zip(ix, iy)]
    interval = stats.probability_of_improvement_interval(x, y, indices=(ix, iy))
    low, high = np.percentile(by_hand, [2.5, 97.5])
    assert interval.low == pytest.approx(low, abs=1e-12)
    assert interval.high == pytest.approx(high, abs=1e-12)


# ------------------------------------------------------------------------------- bootstrap
def _coverage(sample: object, truth: float, statistic: str, runs: int, tasks: int) -> float:
    hits = 0
    for k in range(100):
        scores = sample(np.random.default_rng(k), (runs, tasks))  # type: ignore[operator]
        interval = stats.stratified_bootstrap(scores, statistic, reps=1000, seed=k)
        hits += interval.contains(truth)
    return hits / 100


def test_intervals_cover_the_true_value_about_95_percent_of_the_time() -> None:
    # 100 seeded experiments of 30 runs x 3 tasks each; the truth is the population's
    normal_iqm = _coverage(lambda rng, size: rng.normal(0.3, 0.05, size), 0.3, "iqm", 30, 3)
    exponential_mean = _coverage(lambda rng, size: rng.exponential(1.0, size), 1.0, "mean", 30, 3)
    assert 0.88 <= normal_iqm <= 0.99, normal_iqm
    assert 0.88 <= exponential_mean <= 0.99, exponential_mean


def test_each_task_is_resampled_within_itself() -> None:
    # every run of task 0 scores 0, every run of task 1 scores 1: a stratified resample always
    # has the same mean, 1/2; resampling the pooled scores would not (and would give a wide
    # interval)
    scores = np.array([[0.0, 1.0]] * 8)
    interval = stats.stratified_bootstrap(scores, "mean")
    assert (interval.value, interval.low, interval.high) == (0.5, 0.5, 0.5)
    # a resample's column holds only its own task's scores
    scores = np.column_stack([np.linspace(0, 0.9, 10), np.linspace(10, 10.9, 10)])
    column_0_max = stats.stratified_bootstrap(scores, lambda s: s[..., 0].max(axis=-1))
    column_1_min = stats.stratified_bootstrap(scores, lambda s: s[..., 1].min(axis=-1))
    assert column_0_max.high <= 0.9 and column_1_min.low >= 10.0


def test_tasks_are_drawn_independently() -> None:
    # two identical tasks: drawing whole runs (rows) would keep the columns equal
    scores = np.tile(np.arange(10.0)[:, None], (1, 2))
    same = stats.stratified_bootstrap(
        scores, lambda s: np.all(s[..., 0] == s[..., 1], axis=-1).astype(float), reps=500
    )
    assert same.high == 0.0
    draws = stats.bootstrap_indices(10, 2, 500, seed=0)
    assert draws.shape == (500, 10, 2) and draws.min() == 0 and draws.max() == 9


def test_intervals_come_from_the_documented_draws() -> None:
    rng = np.random.default_rng(2)
    scores = rng.normal(size=(7, 3))
    draws = stats.bootstrap_indices(7, 3, 300, seed=11)
    interval = stats.stratified_bootstrap(scores, "iqm", reps=300, seed=11)
    by_hand = [stats.iqm(scores[d, np.arange(3)]) for d in draws]
    assert interval.low == pytest.approx(np.percentile(by_hand, 2.5), abs=1e-13)
    assert interval.high == pytest.approx(np.percentile(by_hand, 97.5), abs=1e-13)
    assert stats.stratified_bootstrap(scores, "iqm", indices=draws) == interval


def test_the_same_seed_gives_the_same_interval() -> None:
    rng = np.random.default_rng(4)
    x, y = rng.normal(size=(12, 3)), rng.normal(size=(9, 3))
    first = stats.stratified_bootstrap(x, "iqm", seed=123)
    assert stats.stratified_bootstrap(x, "iqm", seed=123) == first
    assert stats.stratified_bootstrap(x, "iqm", seed=124) != first
    generator = stats.stratified_bootstrap(x, "iqm", seed=np.random.default_rng(123))
    assert generator == first
    poi = stats.probability_of_improvement_interval(x, y, seed=5)
    assert stats.probability_of_improvement_interval(x, y, seed=5) == poi
    assert stats.probability_of_improvement_interval(x, y, seed=6) != poi


def test_methods_of_the_same_shape_share_their_draws() -> None:
    rng = np.random.default_rng(8)
    a = rng.normal(size=(10, 3))
    estimates = stats.interval_estimates({"a": a, "a+1": a + 1.0}, ("iqm", "mean"), reps=400)
    for name in ("iqm", "mean"):
        base, shifted = estimates["a"][name], estimates["a+1"][name]
        assert shifted.low == pytest.approx(base.low + 1.0, abs=1e-12)
        assert shifted.high == pytest.approx(base.high + 1.0, abs=1e-12)


def test_interval_fields() -> None:
    interval = stats.stratified_bootstrap([[0.3], [0.4], [0.2]], "mean", reps=50, confidence=0.9)
    assert interval.reps == 50 and interval.confidence == 0.9
    assert interval.low <= interval.value <= interval.high
    assert set(interval.as_dict()) == {"value", "low", "high", "confidence", "reps"}
    assert interval.format(2).startswith("0.30 [")


# ------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: stats.iqm([1.0, 2.0]), r"\(runs, tasks\) matrix, got shape \(2,\); for one"),
        (lambda: stats.iqm(np.zeros((0, 3))), "at least one run and one task"),
        (lambda: stats.mean([[1.0, np.nan]]), "finite"),
        (lambda: stats.iqm([["a"]]), "numbers"),
        (lambda: stats.probability_of_improvement([[1.0, 2.0]], [[1.0]]), "same tasks"),
        (lambda: stats.stratified_bootstrap([[1.0]], "mode"), "allowed: iqm, mean, median"),
        (lambda: stats.stratified_bootstrap([[1.0]], reps=0), "reps must be an integer"),
        (lambda: stats.stratified_bootstrap([[1.0]], reps=True), "reps must be an integer"),
        (lambda: stats.stratified_bootstrap([[1.0]], confidence=1.0), r"in \(0, 1\)"),
        (lambda: stats.stratified_bootstrap([[1.0]], seed=-1), "seed must be"),
        (lambda: stats.stratified_bootstrap([[1.0]], lambda s: s), r"shape \(k,\)"),
        (
            lambda: stats.stratified_bootstrap([[1.0], [2.0]], indices=np.zeros((5, 3, 1), int)),
            r"shape \(reps, 2, 1\)",
        ),
        (
            lambda: stats.stratified_bootstrap([[1.0], [2.0]], indices=np.full((5, 2, 1), 2)),
            r"integers in \[0, 2\)",
        ),
        (lambda: stats.optimality_gap([[1.0]], np.inf), "threshold must be a finite"),
    ],
)
def test_bad_input_is_a_value_error_naming_the_problem(call: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        call()  # type: ignore[operator]
