"""Check ``coopsearch_env.stats`` against ``rliable`` on synthetic score matrices.

Usage (rliable pins old dependencies: give it an environment of its own)::

    python -m venv /tmp/rliable-venv
    /tmp/rliable-venv/bin/pip install rliable numpy scipy "pandas<3"  # arch 7.2 fails on pandas 3
    /tmp/rliable-venv/bin/python baselines/crosscheck_rliable.py [--reps 2000]

Not run in CI (it needs rliable). It loads ``coopsearch_env/stats.py`` from this checkout by
its path, so the environment needs numpy and rliable only, not the package. For each matrix it
compares:

- the point estimates (IQM, mean, median, probability of improvement): equal to rounding;
- the 95 % percentile intervals from the same draws: rliable draws its resamples from numpy's
  global generator (``np.random.choice`` per resample), so the script makes the same calls
  after the same ``np.random.seed`` and hands the draws to ``stats`` (``indices=``); the
  interval ends must then agree to rounding;
- the intervals from each library's own draws (ours from ``default_rng``): their ends must
  agree within Monte Carlo error, judged against the spread of our ends over ``--spread``
  seeds (at most 4 of those standard deviations apart).

``lower_is_better`` has no counterpart in rliable: ours with it is compared with rliable's on
the negated scores. The output is recorded in ``docs/evaluation.md``; the exit status is 1 when
a check fails.
"""

# rliable draws its resamples from numpy's global generator; this check makes the same calls
# ruff: noqa: NPY002
from __future__ import annotations

import argparse
import importlib.util
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def load_stats() -> Any:
    spec = importlib.util.spec_from_file_location(
        "coopsearch_stats", ROOT / "coopsearch_env/stats.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look the module up while building classes
    spec.loader.exec_module(module)
    return module


def matrices() -> dict[str, np.ndarray]:
    """Synthetic (runs, tasks) score matrices, from a fixed seed."""
    rng = np.random.default_rng(20210816)
    return {
        "normal 10x5": rng.normal(1.0, 0.3, size=(10, 5)),
        "lognormal 5x3 (seeds)": rng.lognormal(-1.0, 0.6, size=(5, 3)),
        "M'[eta]-like 100x3, ties": np.round(rng.beta(8, 16, size=(100, 3)), 2),
        "3x1": rng.normal(size=(3, 1)),
    }


def pairs() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(X, Y) pairs for the probability of improvement."""
    rng = np.random.default_rng(31337)
    return {
        "X 5x3 against Y 8x3": (rng.normal(0.3, 1, (5, 3)), rng.normal(0, 1, (8, 3))),
        "ties 100x3 against 100x3": (
            np.round(rng.beta(8, 16, (100, 3)), 2),
            np.round(rng.beta(8, 15, (100, 3)), 2),
        ),
        "identical 6x2": (np.arange(12.0).reshape(6, 2),) * 2,
    }


def rliable_draws(runs: Sequence[int], tasks: int, reps: int, seed: int) -> list[np.ndarray]:
    """The run indices rliable's stratified bootstraps draw after ``np.random.seed(seed)``:
    per resample one ``np.random.choice(runs, (runs, tasks))`` per score matrix."""
    np.random.seed(seed)
    draws: list[list[np.ndarray]] = [[] for _ in runs]
    for _ in range(reps):
        for k, r in enumerate(runs):
            draws[k].append(np.random.choice(r, (r, tasks), replace=True))
    return [np.stack(d) for d in draws]


class Checks:
    def __init__(self) -> None:
        self.failed: list[str] = []
        self.count = 0

    def close(self, what: str, ours: float, theirs: float, tol: float = 1e-12) -> str:
        self.count += 1
        ok = abs(ours - theirs) <= tol * max(1.0, abs(theirs))
        if not ok:
            self.failed.append(f"{what}: {ours!r} against {theirs!r}")
        return "ok" if ok else "DIFFERENT"

    def within(self, what: str, gap: float, sd: float, k: float = 4.0) -> str:
        self.count += 1
        ok = gap <= k * sd + 1e-12
        if not ok:
            self.failed.append(f"{what}: {gap:.5f} apart, {k} sd = {k * sd:.5f}")
        return "ok" if ok else "TOO FAR"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=2000, help="bootstrap resamples")
    parser.add_argument("--spread", type=int, default=20, help="seeds for the Monte Carlo sd")
    args = parser.parse_args(argv)
    try:
        from rliable import library as rly
        from rliable import metrics
    except ImportError:
        print("this check needs rliable: pip install rliable (in a venv of its own)")
        return 2
    stats = load_stats()
    checks = Checks()
    reps, seed = args.reps, 7
    from importlib.metadata import version

    print(
        f"rliable {version('rliable')}, arch {version('arch')}, numpy {np.__version__}, "
        f"{reps} resamples"
    )

    aggregates: dict[str, Callable[[np.ndarray], float]] = {
        "iqm": metrics.aggregate_iqm,
        "mean": metrics.aggregate_mean,
        "median": metrics.aggregate_median,
    }
    print(
        "\n| matrix | statistic | ours | rliable | CI, same draws: ours | rliable | "
        "CI, own draws: ours | rliable | MC sd of an end | check |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, scores in matrices().items():
        runs, tasks = scores.shape
        (draws,) = rliable_draws([runs], tasks, reps, seed)
        for stat, function in aggregates.items():
            func = lambda x, f=function: np.array([f(x)])  # noqa: E731
            ours = stats.stratified_bootstrap(scores, stat, indices=draws)
            np.random.seed(seed)
            point, interval = rly.get_interval_estimates({"m": scores}, func, reps=reps)
            theirs = (float(point["m"][0]), *map(float, interval["m"][:, 0]))
            marks = [
                checks.close(f"{name} {stat} value", ours.value, theirs[0]),
                checks.close(f"{name} {stat} low", ours.low, theirs[1]),
                checks.close(f"{name} {stat} high", ours.high, theirs[2]),
            ]
            own = stats.stratified_bootstrap(scores, stat, reps=reps, seed=seed)
            np.random.seed(seed + 1)
            _, other = rly.get_interval_estimates({"m": scores}, func, reps=reps)
            ends = np.array(
                [
                    [b.low, b.high]
                    for b in (
                        stats.stratified_bootstrap(scores, stat, reps=reps, seed=100 + s)
                        for s in range(args.spread)
                    )
                ]
            )
            sd = ends.std(axis=0, ddof=1)
            lo, hi = map(float, other["m"][:, 0])
            marks.append(checks.within(f"{name} {stat} low, own draws", abs(own.low - lo), sd[0]))
            marks.append(checks.within(f"{name} {stat} high, own draws", abs(own.high - hi), sd[1]))
            print(
                f"| {name} | {stat} | {ours.value:.6f} | {theirs[0]:.6f} | "
                f"[{ours.low:.6f}, {ours.high:.6f}] | [{theirs[1]:.6f}, {theirs[2]:.6f}] | "
                f"[{own.low:.4f}, {own.high:.4f}] | [{lo:.4f}, {hi:.4f}] | "
                f"{sd[0]:.4f}, {sd[1]:.4f} | {'/'.join(sorted(set(marks)))} |"
            )

    print(
        "\n| X against Y | direction | P(X > Y) ours | rliable | CI, same draws: ours | "
        "rliable | CI, own draws: ours | rliable | check |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, (x, y) in pairs().items():
        for lower in (False, True):
            rx, ry = (-x, -y) if lower else (x, y)  # rliable's "better" is higher
            ix, iy = rliable_draws([x.shape[0], y.shape[0]], x.shape[1], reps, seed)
            ours = stats.probability_of_improvement_interval(
                x, y, lower_is_better=lower, indices=(ix, iy)
            )
            func = lambda a, b: np.array([metrics.probability_of_improvement(a, b)])  # noqa: E731
            np.random.seed(seed)
            point, interval = rly.get_interval_estimates({"p": [rx, ry]}, func, reps=reps)
            theirs = (float(point["p"][0]), *map(float, interval["p"][:, 0]))
            marks = [
                checks.close(f"{name} value", ours.value, theirs[0]),
                checks.close(f"{name} low", ours.low, theirs[1]),
                checks.close(f"{name} high", ours.high, theirs[2]),
            ]
            own = stats.probability_of_improvement_interval(
                x, y, lower_is_better=lower, reps=reps, seed=seed
            )
            np.random.seed(seed + 1)
            _, other = rly.get_interval_estimates({"p": [rx, ry]}, func, reps=reps)
            lo, hi = map(float, other["p"][:, 0])
            spread = np.array(
                [
                    [b.low, b.high]
                    for b in (
                        stats.probability_of_improvement_interval(
                            x, y, lower_is_better=lower, reps=reps, seed=100 + s
                        )
                        for s in range(args.spread)
                    )
                ]
            ).std(axis=0, ddof=1)
            marks.append(checks.within(f"{name} low, own draws", abs(own.low - lo), spread[0]))
            marks.append(checks.within(f"{name} high, own draws", abs(own.high - hi), spread[1]))
            print(
                f"| {name} | {'lower' if lower else 'higher'} is better | {ours.value:.6f} | "
                f"{theirs[0]:.6f} | [{ours.low:.6f}, {ours.high:.6f}] | "
                f"[{theirs[1]:.6f}, {theirs[2]:.6f}] | [{own.low:.4f}, {own.high:.4f}] | "
                f"[{lo:.4f}, {hi:.4f}] | {spread[0]:.4f}, {spread[1]:.4f} | "
                f"{'/'.join(sorted(set(marks)))} |"
            )

    print(f"\n{checks.count - len(checks.failed)} of {checks.count} checks agree")
    for line in checks.failed:
        print("FAILED: " + line)
    return 1 if checks.failed else 0


if __name__ == "__main__":
    sys.exit(main())
