"""The log of a ``baselines/train.py`` run and what is drawn from it.

``progress.csv`` has one ``train`` row per rollout (the finished episodes' return and
metrics, PPO's losses, the throughput) and one ``eval`` row per held-out evaluation, in the
columns :data:`CSV_FIELDS`; :func:`plot_curves` draws them into ``learning_curves.png``.
(``evaluate.py --curves`` draws the evaluations of several runs together.)
"""

from __future__ import annotations

import csv
import sys
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: Episode metrics logged from ``infos[slot]["metrics"]`` and from the evaluations.
METRICS = (
    "mean_uncertainty",
    "agent_collisions",
    "obstacle_collisions",
    "coverage",
    "targets_detected",
    "planner_share",
)
CSV_FIELDS = (
    "kind",
    "step",
    "wall_s",
    "episodes",
    "return_mean",
    *METRICS,
    "mean_uncertainty_ci95",
    "agent_steps_per_s",
    "rollout_s",
    "update_s",
    "eval_s",
    "policy_loss",
    "value_loss",
    "entropy_loss",
    "approx_kl",
    "clip_fraction",
    "explained_variance",
    "std",
)
#: The column of each of PPO's figures and its key in the learner's logger (SB3's).
LOSSES = {
    "policy_loss": "train/policy_gradient_loss",
    "value_loss": "train/value_loss",
    "entropy_loss": "train/entropy_loss",
    "approx_kl": "train/approx_kl",
    "clip_fraction": "train/clip_fraction",
    "explained_variance": "train/explained_variance",
    "std": "train/std",
}
#: The figures of ``summary.json`` that describe the session that trained the last steps.
SESSION_FIGURES = ("session_steps", "session_s", "agent_steps_per_s", "rollout_s", "update_s",
                   "eval_s")  # fmt: skip


class ProgressLog:
    """``progress.csv`` at ``path``."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def start(self) -> None:
        """A new log: the header alone."""
        with open(self.path, "w", newline="") as handle:
            csv.DictWriter(handle, CSV_FIELDS).writeheader()

    def cut(self, step: int) -> None:
        """Drop the rows written after ``step``, a resumed run's checkpoint (they are written
        again)."""
        with open(self.path, newline="") as handle:
            rows = [r for r in csv.DictReader(handle) if int(r["step"]) <= step]
        with open(self.path, "w", newline="") as handle:
            writer = csv.DictWriter(handle, CSV_FIELDS)
            writer.writeheader()
            writer.writerows(rows)

    def write(self, row: dict[str, Any]) -> None:
        with open(self.path, "a", newline="") as handle:
            csv.DictWriter(handle, CSV_FIELDS).writerow(row)

    def last_session(self) -> dict[str, Any]:
        """The speed and timings of the session that trained a run's last steps, from the
        last ``train`` row (that session ended before writing its summary, so how many steps
        it trained, and for how long, is not known)."""
        with open(self.path, newline="") as handle:
            last = [r for r in csv.DictReader(handle) if r["kind"] == "train"][-1:]
        figures: dict[str, Any] = {}
        for name in SESSION_FIGURES:
            logged = last[0].get(name) if last else None
            figures[name] = round(float(logged), 1) if logged else None
        return figures


# ------------------------------------------------------------------------------- figures
def plot_curves(csv_path: Path, png_path: Path, title: str = "") -> None:
    """Training and held-out curves of a run's ``progress.csv`` into a PNG."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed; no learning_curves.png", file=sys.stderr)
        return
    with open(csv_path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    fig = curve_figure(rows, title)
    fig.savefig(png_path, dpi=110)
    plt.close(fig)


def curve_figure(rows: Sequence[dict[str, str]], title: str = "") -> Any:
    """The learning curves of ``progress.csv`` rows as a matplotlib figure, one panel per
    metric."""
    import matplotlib.pyplot as plt

    def series(kind: str, name: str) -> tuple[np.ndarray, np.ndarray]:
        pairs = [(int(r["step"]), float(r[name])) for r in rows if r["kind"] == kind and r[name]]
        if not pairs:
            return np.zeros(0), np.zeros(0)
        x, y = zip(*pairs, strict=True)
        return np.asarray(x, dtype=float), np.asarray(y)

    # one panel per metric: agent-agent collisions (a few per episode) and wall and obstacle
    # hits (thousands for an untrained actor) each on their own axis
    fig, axes = plt.subplots(2, 3, figsize=(15, 7), sharex=True)
    panels = [
        (axes[0, 0], "return_mean", "episode return per agent"),
        (axes[0, 1], "mean_uncertainty", "M'[eta] (lower is better)"),
        (axes[0, 2], "coverage", "coverage"),
        (axes[1, 0], "agent_collisions", "agent-agent collisions per episode"),
        (axes[1, 1], "obstacle_collisions", "wall and obstacle collisions per episode"),
        (axes[1, 2], "planner_share", "share of actions that planned"),
    ]
    for ax, name, label in panels:
        x, y = series("train", name)
        if len(x):
            ax.plot(x, y, color="0.6", lw=0.8, label="training episodes")
        x, y = series("eval", name)
        if len(x):
            ax.plot(x, y, "o-", color="C0", ms=3, label="held-out, deterministic")
            if name == "mean_uncertainty":
                _, ci = series("eval", "mean_uncertainty_ci95")
                if len(ci) == len(y):
                    ax.fill_between(x, y - ci, y + ci, color="C0", alpha=0.2, lw=0)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if ax.get_lines():
            ax.legend(fontsize=7)
    for ax in axes[1]:
        ax.set_xlabel("agent-steps")
    x, speed = series("train", "agent_steps_per_s")
    if len(speed):
        title = f"{title}\n{speed[-1]:,.0f} agent-steps/s end to end"
    lines = [w for part in title.split("\n") for w in textwrap.wrap(part, 190) or [""]]
    fig.suptitle("\n".join(lines), fontsize=8)
    fig.tight_layout()
    return fig
