"""The paper's figures and collision table, drawn from a study's saved results.

Into ``<out>/figures``:

``mean_uncertainty_idc.png``
    IDC: mean cell uncertainty over time, one line per team size (the lowest sigma run).
``target_strength_idc.png``
    IDC: total target strength ``T(t)`` over time for the smallest and the largest team
    (the paper: n = 6 and 10).
``idc_vs_random.png``
    Mean uncertainty over time, IDC against random (and the other policies run), one panel
    per team size.
``cell_mean_uncertainty_sigma.png`` / ``cell_variance_sigma.png``
    IDC: the distribution over cells of each cell's time mean ``M[eta]`` (and time variance)
    of uncertainty, averaged over trials, one box per sigma, one panel per team size.
``collisions.md``
    Mean agent-agent collisions per trial (± 95% CI), one row per policy, one column per
    setting and one over all settings (the paper: IDC 0.7, random 6).

Lines are means over trials with their 95% confidence band. A figure whose policies or
settings were not run is skipped, with the reason returned.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import study_results as results

__all__ = ["make_figures"]

FOCUS = "idc"


def make_figures(
    folder: Path,
    rows: Sequence[Mapping[str, Any]],
    store: results.SeriesStore,
    policies: Sequence[str] = (),
) -> tuple[list[Path], list[str]]:
    """Draw every figure the results allow; returns the files written and the reasons for
    the figures skipped. The collision table lists ``policies`` first, in that order."""
    import matplotlib

    matplotlib.use("Agg")

    folder.mkdir(parents=True, exist_ok=True)
    groups = store.groups()
    written: list[Path] = []
    skipped: list[str] = []
    drawers = (
        _uncertainty_by_team,
        _target_strength,
        _idc_against_random,
        lambda g, s: _per_sigma(g, s, "cell_mean_uncertainty", "M[eta] of a cell"),
        lambda g, s: _per_sigma(g, s, "cell_uncertainty_variance", "Var[eta] of a cell"),
    )
    names = (
        "mean_uncertainty_idc.png",
        "target_strength_idc.png",
        "idc_vs_random.png",
        "cell_mean_uncertainty_sigma.png",
        "cell_variance_sigma.png",
    )
    import matplotlib.pyplot as plt

    for name, draw in zip(names, drawers, strict=True):
        figure = draw(groups, store)
        if isinstance(figure, str):
            skipped.append(f"{name}: {figure}")
            continue
        figure.tight_layout()
        figure.savefig(folder / name, dpi=120)
        plt.close(figure)
        written.append(folder / name)
    collisions = folder / "collisions.md"
    collisions.write_text(collision_table(rows, policies) + "\n")
    written.append(collisions)
    return written, skipped


Groups = Sequence[tuple[str, int, float]]


def _band(ax: Any, time: np.ndarray, values: np.ndarray, label: str, **style: Any) -> None:
    """Mean line and 95% CI band of ``values`` (trials, steps)."""
    mean = values.mean(axis=0)
    n = len(values)
    half = np.zeros_like(mean)
    if n > 1:
        half = results.t975(n - 1) * values.std(axis=0, ddof=1) / math.sqrt(n)
    (line,) = ax.plot(time, mean, label=f"{label} ({n} trials)", **style)
    ax.fill_between(time, mean - half, mean + half, color=line.get_color(), alpha=0.2)


def _curve(
    ax: Any,
    store: results.SeriesStore,
    key: tuple[str, int, float],
    name: str,
    label: str,
    **style: Any,
) -> None:
    """Draw series ``name`` of one (policy, n, sigma) if it was stored."""
    values = store.stacked(*key, name)
    time = store.time(*key)
    if values is not None and time is not None:
        _band(ax, time, values, label, **style)


def _sigmas(groups: Groups, policy: str, n: int) -> list[float]:
    return sorted(s for p, m, s in groups if p == policy and m == n)


def _teams(groups: Groups, policy: str) -> list[int]:
    return sorted({n for p, n, _ in groups if p == policy})


def _uncertainty_by_team(groups: Groups, store: results.SeriesStore) -> Any:
    import matplotlib.pyplot as plt

    teams = _teams(groups, FOCUS)
    if not teams:
        return f"no {FOCUS!r} results"
    figure, ax = plt.subplots(figsize=(6.4, 4.2))
    for n in teams:
        sigma = _sigmas(groups, FOCUS, n)[0]
        label = f"n = {n}, sigma = {sigma:g}"
        _curve(ax, store, (FOCUS, n, sigma), "mean_uncertainty", label)
    ax.set(xlabel="time (s)", ylabel="mean cell uncertainty", title="IDC: mean uncertainty")
    ax.grid(alpha=0.3)
    ax.legend()
    return figure


def _target_strength(groups: Groups, store: results.SeriesStore) -> Any:
    import matplotlib.pyplot as plt

    teams = _teams(groups, FOCUS)
    if not teams:
        return f"no {FOCUS!r} results"
    figure, ax = plt.subplots(figsize=(6.4, 4.2))
    for n in sorted({teams[0], teams[-1]}):
        sigma = _sigmas(groups, FOCUS, n)[0]
        label = f"n = {n}, sigma = {sigma:g}"
        _curve(ax, store, (FOCUS, n, sigma), "total_target_strength", label)
    ax.set(xlabel="time (s)", ylabel="total target strength T(t)")
    ax.set_title("IDC: total target strength")
    ax.grid(alpha=0.3)
    ax.legend()
    return figure


def _idc_against_random(groups: Groups, store: results.SeriesStore) -> Any:
    import matplotlib.pyplot as plt

    teams = sorted(set(_teams(groups, FOCUS)) & set(_teams(groups, "random")))
    if not teams:
        return "needs 'idc' and 'random' results for the same team size"
    policies = [FOCUS, "random", *sorted({p for p, _, _ in groups} - {FOCUS, "random"})]
    figure, axes = plt.subplots(1, len(teams), figsize=(5.2 * len(teams), 4.2), squeeze=False)
    for ax, n in zip(axes[0], teams, strict=True):
        sigma = _sigmas(groups, FOCUS, n)[0]
        for policy in policies:
            width = 2.0 if policy in (FOCUS, "random") else 1.0
            _curve(ax, store, (policy, n, sigma), "mean_uncertainty", policy, linewidth=width)
        ax.set(xlabel="time (s)", ylabel="mean cell uncertainty")
        ax.set_title(f"n = {n}, sigma = {sigma:g}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return figure


def _per_sigma(groups: Groups, store: results.SeriesStore, name: str, label: str) -> Any:
    import matplotlib.pyplot as plt

    teams = _teams(groups, FOCUS)
    if not teams:
        return f"no {FOCUS!r} results"
    figure, axes = plt.subplots(1, len(teams), figsize=(4.2 * len(teams), 4.0), squeeze=False)
    for ax, n in zip(axes[0], teams, strict=True):
        sigmas, cells = [], []
        for sigma in _sigmas(groups, FOCUS, n):
            values = store.stacked(FOCUS, n, sigma, name)
            if values is not None:
                sigmas.append(sigma)
                cells.append(values.mean(axis=0))  # each cell's value, averaged over trials
        ax.boxplot(cells, showmeans=True)
        ax.set_xticks(range(1, len(sigmas) + 1), [f"{s:g}" for s in sigmas])
        ax.set(xlabel="sigma (m)", ylabel=label, title=f"IDC, n = {n}")
        ax.grid(alpha=0.3, axis="y")
    return figure


def collision_table(rows: Sequence[Mapping[str, Any]], order: Sequence[str] = ()) -> str:
    """Markdown: mean agent-agent collisions per trial, per policy and setting."""
    settings = sorted({(r["n_agents"], r["sigma"]) for r in rows})
    present = {r["policy"] for r in rows}
    policies = [p for p in dict.fromkeys([*order, *(r["policy"] for r in rows)]) if p in present]
    header = ["policy", *(f"n={n}, sigma={s:g}" for n, s in settings), "all"]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    for policy in policies:
        mine = [r for r in rows if r["policy"] == policy]
        cells = [policy]
        for n, s in settings:
            values = [r["agent_collisions"] for r in mine if (r["n_agents"], r["sigma"]) == (n, s)]
            cells.append(_mean_ci(values))
        cells.append(_mean_ci([r["agent_collisions"] for r in mine]))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _mean_ci(values: Sequence[float]) -> str:
    stat = results.mean_ci(values)
    if stat["mean"] is None:
        return "-"
    return f"{stat['mean']:.2f} ± {stat['ci95']:.2f}"
