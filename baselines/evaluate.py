"""Learned policies beside IDC, the lawnmower and random search, judged as the field asks.

Usage::

    python baselines/evaluate.py [--policies learned learned-hybrid idc lawnmower random]
        [--weights NAME=PATH[,PATH...] ...] [--preset default ...] [--agents 6 8 10]
        [--sigma 0] [--set key=value ...] [--episodes 100] [--steps 400]
        [--metric mean_uncertainty] [--reps 2000] [--out results/evaluate] [--workers N]
        [--no-shield] [--quick]
    python baselines/evaluate.py --curves RUN [RUN ...] [--metric mean_uncertainty]
        [--reference NAME=VALUE ...] [--out results/evaluate-curves]

Every policy plays ``--episodes`` episodes of ``--steps`` steps on every setting (``--preset``
x ``--agents`` x ``--sigma``, each with the ``--set`` overrides) on the evaluation seeds
:data:`EVAL_SEEDS_V1`, which no trainer of this project uses (see :class:`EvalSeeds`). The
episodes run through ``compare.py``'s machinery (``compare.run_chunk``: built-in policies
inside the Rust core, learned ones side by side in the vector env), in ``--workers``
processes; the results do not depend on their number.

A *run* is what was repeated independently. A method given several weight files
(``--weights learned=a.npz,b.npz`` or ``--weights learned=DIR``: the ``.npz`` files in DIR, or
else each ``DIR/*/best.npz``) has one run per file, a training seed, whose score on a setting
is its mean over the episodes. A policy that is not trained (``idc``, ``lawnmower``,
``random``, ...) or a single weight file (the shipped ``learned`` and ``learned-hybrid``) has
one run per evaluation episode, and the tables say so: their intervals then measure the
spread over worlds, not over training seeds.

The learned policies act through the core's safety filter (``LearnedPolicy``'s ``shield``,
our addition); ``--no-shield`` evaluates the networks alone.

The score is ``--metric`` (``M'[eta]``, ``mean_uncertainty``, by default; lower is better).
Printed and written to ``--out``:

- per setting, each policy's mean score over its runs with a 95 % bootstrap interval, and its
  mean agent-agent collisions, wall (obstacle) hits and planner share per episode;
- across settings, each policy's IQM and mean with stratified bootstrap 95 % intervals
  (``coopsearch_env.stats``: runs resampled within each setting, ``--reps`` resamples), and
  the probability that it improves on IDC and on the lawnmower, ``P(X better than Y)``, with
  its interval. Against a method whose runs are training seeds, a policy evaluated per
  episode counts as one run, its mean over the same episodes.

Files: ``evaluation.md`` (the tables), ``evaluation.json`` (the protocol, the tables' numbers,
the weights' provenance), ``aggregate.csv``, ``settings.csv`` and ``episodes.csv`` (every
episode's metrics). ``--quick`` is a few short episodes (seconds), for CI.

The best checkpoint's final score: its file with ten times the episodes, e.g. ``--weights
learned=results/train/learned/best.npz --episodes 1000``.

``--curves RUN ...`` draws learning curves instead: for each run folder (or ``progress.csv``)
of ``baselines/train.py``, its held-out evaluations (``kind == "eval"`` rows); across the
runs, at every agent-step count and every wall-clock minute that all runs reached, the IQM
of the latest evaluation of each run with its 95 % bootstrap band (:func:`learning_curves`).
``--reference idc=0.326`` adds a line and prints when the IQM first reaches it. Writes
``learning_curves.json`` and ``learning_curves.png`` (with matplotlib).

Bad options exit with status 2 and one ``error:`` line.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import platform
import shlex
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import coopsearch_env
from coopsearch_env import stats
from coopsearch_env.policies import LEARNED_POLICIES, is_learned

BASELINES = Path(__file__).resolve().parent
if str(BASELINES) not in sys.path:  # the sibling modules, also when imported from elsewhere
    sys.path.insert(0, str(BASELINES))

import compare  # noqa: E402
import script_options as options  # noqa: E402
import study_results  # noqa: E402
from script_options import config_overrides  # noqa: E402


class EvaluateError(Exception):
    """Bad input: reported as one ``error: ...`` line, exit status 2."""


# ------------------------------------------------------------------------------- seeds
@dataclass(frozen=True)
class EvalSeeds:
    """Fixed evaluation seeds, one block of ``episodes`` seeds per setting.

    Episode ``k`` of the setting ``(preset, n_agents, sigma)`` has the seed
    ``base + episodes * block + k``, ``0 <= k < episodes``, with
    ``block = (presets.index(preset) * len(sigmas) + sigmas.index(sigma)) * max_agents
    + n_agents - 1``: every setting of the grid has worlds of its own, so that the settings
    of an evaluation are independent, as the stratified bootstrap assumes. Other config
    fields (``--set``) keep their setting's seeds: a variant meets the same worlds.

    A version never changes once published; a wider grid is a new version.
    """

    version: int
    base: int
    episodes: int
    presets: tuple[str, ...]
    sigmas: tuple[float, ...]
    max_agents: int

    @property
    def blocks(self) -> int:
        return len(self.presets) * len(self.sigmas) * self.max_agents

    @property
    def stop(self) -> int:
        """One past the largest seed."""
        return self.base + self.episodes * self.blocks

    def block(self, preset: str, n_agents: int, sigma: float) -> int:
        if preset not in self.presets:
            raise EvaluateError(
                f"EVAL_SEEDS_V{self.version} has no seeds for preset {preset!r}; it covers "
                f"{', '.join(self.presets)}"
            )
        if not 1 <= int(n_agents) <= self.max_agents:
            raise EvaluateError(
                f"EVAL_SEEDS_V{self.version} has no seeds for n_agents={n_agents}; it covers "
                f"1 to {self.max_agents}"
            )
        matches = [k for k, s in enumerate(self.sigmas) if abs(s - float(sigma)) < 1e-9]
        if not matches:
            raise EvaluateError(
                f"EVAL_SEEDS_V{self.version} has no seeds for sigma={sigma:g}; it covers "
                f"{', '.join(f'{s:g}' for s in self.sigmas)}"
            )
        p = self.presets.index(preset)
        return (p * len(self.sigmas) + matches[0]) * self.max_agents + int(n_agents) - 1

    def seeds(self, preset: str, n_agents: int, sigma: float, count: int) -> list[int]:
        """The seeds of episodes ``0 .. count - 1`` of a setting."""
        if not 1 <= count <= self.episodes:
            raise EvaluateError(
                f"EVAL_SEEDS_V{self.version} has {self.episodes} episodes per setting; asked "
                f"for {count}"
            )
        start = self.base + self.episodes * self.block(preset, n_agents, sigma)
        return list(range(start, start + count))


#: Version 1: base 31,337; 2,000 episodes per setting (ten times the 100 of a full
#: evaluation, and more); the presets of the scenario suite; sigma 0 to 4 m in steps of
#: 0.5 m; 1 to 64 agents. Its seeds are 31,337 to 5,791,336: below the 10,000,000 and up with
#: which ``baselines/train.py`` picks its best checkpoint, and below 2**62, where its
#: training episodes start (their later episodes' seeds are hashed, see
#: :func:`training_episode_seeds`; ``tests/test_evaluate.py`` checks them).
EVAL_SEEDS_V1 = EvalSeeds(
    version=1,
    base=31_337,
    episodes=2_000,
    presets=("default", "obstacles", "cluttered", "hotspots", "moving"),
    sigmas=tuple(0.5 * k for k in range(9)),
    max_agents=64,
)
EVAL_SEEDS = EVAL_SEEDS_V1


def training_episode_seeds(
    seed: int, checkpoints: int, num_envs: int, episodes_per_env: int
) -> list[int]:
    """Every episode seed ``baselines/train.py`` trains on (run ``seed``, its first
    ``checkpoints`` checkpoint intervals, ``num_envs`` sub-environments, up to
    ``episodes_per_env`` episodes each per interval): sub-environment ``i`` of interval ``c``
    starts at ``train_seed(seed, c) + i`` and its later episodes follow the core's
    ``episode_seed``."""
    import train  # only here: the evaluation itself never needs the trainer

    episode_seed = coopsearch_env._core.VectorSimulator.episode_seed
    out: list[int] = []
    for checkpoint in range(checkpoints):
        first = train.train_seed(seed, checkpoint)
        for i in range(num_envs):
            start = (first + i) % 2**64
            out.extend(episode_seed(start, k) for k in range(episodes_per_env))
    return out


# ------------------------------------------------------------------------------- metrics
#: Metrics a score may be, and whether lower is better.
LOWER_IS_BETTER: dict[str, bool] = {
    "mean_uncertainty": True,
    "final_mean_uncertainty": True,
    "uncertainty_variance": True,
    "mean_total_target_strength": True,
    "agent_collisions": True,
    "obstacle_collisions": True,
    "mean_time_to_first_detection": True,
    "detection_time": True,
    "time_to_all_detected": True,
    "coverage": False,
    "targets_detected": False,
}
LABELS = {"mean_uncertainty": "M'[eta]", "final_mean_uncertainty": "final M'[eta]"}
#: Per-episode means shown beside the score in the per-setting table.
EXTRA_COLUMNS = (
    ("agent_collisions", "agent collisions"),
    ("obstacle_collisions", "wall hits"),
    ("planner_share", "planner share"),
    ("detection_time", "first detection (s)"),
)
#: The references of the probability of improvement.
REFERENCES = ("idc", "lawnmower")
DEFAULT_POLICIES = ("learned", "learned-hybrid", "idc", "lawnmower", "random")
QUICK = {"episodes": 4, "steps": 60, "out": Path("results/evaluate-quick"), "workers": 1}


# ------------------------------------------------------------------------------- methods
@dataclass(frozen=True)
class Method:
    """A policy to evaluate: a built-in name, or one or more weight files (its runs)."""

    name: str
    files: tuple[str, ...] = ()

    @property
    def factories(self) -> tuple[str, ...]:
        """What ``make_policy`` builds for each run's episodes."""
        return self.files or (self.name,)

    @property
    def runs_are_seeds(self) -> bool:
        return len(self.files) > 1


@dataclass(frozen=True)
class Setting:
    preset: str
    n_agents: int
    sigma: float

    @property
    def label(self) -> str:
        return f"{self.preset}, n = {self.n_agents}, sigma = {self.sigma:g}"


@dataclass(frozen=True)
class Evaluation:
    """What to run."""

    methods: tuple[Method, ...]
    settings: tuple[Setting, ...]
    episodes: int
    steps: int
    metric: str
    reps: int
    overrides: dict[str, Any] = field(default_factory=dict)
    seeds: EvalSeeds = EVAL_SEEDS
    #: The learned policies act through the core's safety filter (``LearnedPolicy``'s
    #: ``shield``); False: the networks alone.
    shield: bool = True

    @property
    def lower_is_better(self) -> bool:
        return LOWER_IS_BETTER[self.metric]

    def study(self, preset: str) -> compare.Study:
        """``compare.py``'s view of one preset's settings (its env configs and checks)."""
        labels = tuple(dict.fromkeys(f for m in self.methods for f in m.factories))
        return compare.Study(
            policies=labels,
            agents=tuple(dict.fromkeys(s.n_agents for s in self.settings if s.preset == preset)),
            sigmas=tuple(dict.fromkeys(s.sigma for s in self.settings if s.preset == preset)),
            trials=self.episodes,
            steps=self.steps,
            seed=0,
            preset=preset,
            overrides=self.overrides,
        )

    def trial_seeds(self, setting: Setting) -> list[int]:
        return self.seeds.seeds(setting.preset, setting.n_agents, setting.sigma, self.episodes)


def weight_files(text: str) -> tuple[str, ...]:
    """``PATH[,PATH...]`` or a folder: its ``*.npz``, or else each ``*/best.npz``."""
    files: list[Path] = []
    for piece in filter(None, (p.strip() for p in text.split(","))):
        path = Path(piece)
        if path.is_dir():
            found = sorted(path.glob("*.npz")) or sorted(path.glob("*/best.npz"))
            if not found:
                raise EvaluateError(f"--weights: {piece} holds no .npz files nor */best.npz")
            files.extend(found)
        elif path.is_file() and path.suffix == ".npz":
            files.append(path)
        else:
            raise EvaluateError(f"--weights: {piece} is not an .npz file or a folder of them")
    if not files:
        raise EvaluateError("--weights NAME=PATH: no path given")
    return tuple(str(p.resolve()) for p in dict.fromkeys(files))


def check_weights(path: str, seeds: EvalSeeds) -> dict[str, Any]:
    """The provenance of a weight file; an error if it was selected on evaluation seeds."""
    from coopsearch_env.learned import load_weights

    try:
        metadata = load_weights(path).metadata
    except (OSError, ValueError) as exc:
        raise EvaluateError(f"weights {path}: {exc}") from None
    used = metadata.get("eval_seeds")
    if isinstance(used, list) and len(used) == 2:
        low, high = int(used[0]), int(used[1])
        if low < seeds.stop and high >= seeds.base:
            raise EvaluateError(
                f"weights {path} chose their checkpoint on seeds {low}-{high}, inside "
                f"EVAL_SEEDS_V{seeds.version} ({seeds.base}-{seeds.stop - 1}): not held out"
            )
    keys = ("command", "seed", "total_steps", "wall_time_s", "action_mode", "eval_seeds")
    return {"file": path, **{k: metadata.get(k) for k in keys}}


# ------------------------------------------------------------------------------- running
def tasks(evaluation: Evaluation) -> tuple[list[compare.Task], list[tuple[Method, int, int]]]:
    """``compare.run_chunk`` tasks for every run, setting and chunk of episodes, and for each
    task's ``policy`` field (its index) the method, run and setting it belongs to."""
    out: list[compare.Task] = []
    owners: list[tuple[Method, int, int]] = []
    studies = {p: evaluation.study(p) for p in dict.fromkeys(s.preset for s in evaluation.settings)}
    for t, setting in enumerate(evaluation.settings):
        trials = list(enumerate(evaluation.trial_seeds(setting)))
        study = studies[setting.preset]
        for method in evaluation.methods:
            for run, factory in enumerate(method.factories):
                size = 50 if is_learned(factory) else 10  # learned episodes step side by side
                for k in range(0, len(trials), size):
                    owners.append((method, run, t))
                    out.append(
                        {
                            "config": study.env_config(factory, setting.n_agents, setting.sigma),
                            "policy": str(len(owners) - 1),
                            "factory": compare.policy_factory(factory),
                            "trials": trials[k : k + size],
                            "stride": evaluation.steps,
                            "point": [],
                            "shield": evaluation.shield,
                        }
                    )
    return out, owners


@dataclass
class Results:
    """Every episode's metrics: ``episodes[method][run][setting]`` is a list of dicts in
    episode order."""

    evaluation: Evaluation
    episodes: dict[str, list[list[list[dict[str, Any]]]]]

    def scores(self, method: Method) -> np.ndarray:
        """``(runs, episodes, settings)`` of the score metric."""
        metric = self.evaluation.metric
        runs = self.episodes[method.name]
        values = [[[e[metric] for e in setting] for setting in run] for run in runs]
        scores: np.ndarray = np.array(values, dtype=float).transpose(0, 2, 1)
        return scores

    def matrix(self, method: Method, as_one_run: bool = False) -> np.ndarray:
        """The ``(runs, settings)`` score matrix of ``method``: a row per training seed (its
        mean over episodes), else a row per episode; ``as_one_run``: one row, the mean over
        the episodes."""
        scores = self.scores(method)
        matrix: np.ndarray = (
            scores.mean(axis=1) if method.runs_are_seeds or as_one_run else scores[0]
        )
        return matrix

    def extra(self, method: Method, t: int, name: str) -> float:
        values = [e[name] for run in self.episodes[method.name] for e in run[t]]
        finite = [v for v in values if v is not None and math.isfinite(v)]
        return float(np.mean(finite)) if finite else math.nan


def run(evaluation: Evaluation, workers: int) -> Results:
    todo, owners = tasks(evaluation)
    episodes: dict[str, list[list[list[dict[str, Any]]]]] = {
        m.name: [[[] for _ in evaluation.settings] for _ in m.factories] for m in evaluation.methods
    }
    slots: dict[tuple[str, int, int], dict[int, dict[str, Any]]] = {}
    total = sum(len(t["trials"]) for t in todo)
    print(
        f"{len(evaluation.methods)} policies x {len(evaluation.settings)} settings: {total} "
        f"episodes of {evaluation.steps} steps on {workers} worker{'s' * (workers > 1)}",
        flush=True,
    )
    # every target counts in the time to first detection, a missed one as the whole episode
    n_targets = [int(coopsearch_env.CoopSearchConfig.from_kwargs(**task["config"]).n_targets)
                 for task in todo]  # fmt: skip
    for chunk in compare.run_local(todo, workers):
        for item in chunk:
            row = item["row"]
            index = int(row["policy"])
            method, r, t = owners[index]
            row["detection_time"] = study_results.detection_time(row, n_targets[index])
            slots.setdefault((method.name, r, t), {})[int(row["trial"])] = row
    for (name, r, t), rows in slots.items():
        episodes[name][r][t] = [rows[k] for k in sorted(rows)]
    return Results(evaluation, episodes)


# ------------------------------------------------------------------------------- statistics
def summarise(results: Results) -> dict[str, Any]:
    """The tables' numbers: per setting and across settings."""
    ev = results.evaluation
    lower = ev.lower_is_better
    by_name = {m.name: m for m in ev.methods}
    settings = []
    for t, setting in enumerate(ev.settings):
        for method in ev.methods:
            column = results.matrix(method)[:, [t]]
            _check_finite(column, method, setting, ev.metric)
            interval = stats.stratified_bootstrap(column, "mean", reps=ev.reps)
            settings.append(
                {
                    "policy": method.name,
                    "runs": _runs(method, ev),
                    "preset": setting.preset,
                    "n_agents": setting.n_agents,
                    "sigma": setting.sigma,
                    ev.metric: interval.as_dict(),
                    **{name: results.extra(method, t, name) for name, _ in EXTRA_COLUMNS},
                }
            )
    aggregate = []
    for method in ev.methods:
        matrix = results.matrix(method)
        entry: dict[str, Any] = {
            "policy": method.name,
            "runs": _runs(method, ev),
            "matrix_shape": list(matrix.shape),
            "iqm": stats.stratified_bootstrap(matrix, "iqm", reps=ev.reps).as_dict(),
            "mean": stats.stratified_bootstrap(matrix, "mean", reps=ev.reps).as_dict(),
        }
        for reference in REFERENCES:
            if reference not in by_name:
                continue
            other = by_name[reference]
            y = results.matrix(other, as_one_run=method.runs_are_seeds)
            x = results.matrix(
                method, as_one_run=other.runs_are_seeds and not method.runs_are_seeds
            )
            poi = stats.probability_of_improvement_interval(
                x, y, lower_is_better=lower, reps=ev.reps
            )
            entry[f"improves_on_{reference}"] = poi.as_dict()
        aggregate.append(entry)
    return {"settings": settings, "aggregate": aggregate}


def _check_finite(column: np.ndarray, method: Method, setting: Setting, metric: str) -> None:
    if not np.isfinite(column).all():
        bad = int((~np.isfinite(column)).sum())
        raise EvaluateError(
            f"{method.name} on {setting.label}: {metric} is undefined (NaN) in {bad} runs; "
            "choose another --metric"
        )


def _runs(method: Method, ev: Evaluation) -> str:
    if method.runs_are_seeds:
        return f"{len(method.files)} training seeds x {ev.episodes} episodes"
    what = "one weight file, " if method.files or method.name in LEARNED_POLICIES else ""
    return f"{what}{ev.episodes} evaluation episodes"


# ------------------------------------------------------------------------------- tables
def _cell(interval: Mapping[str, Any]) -> str:
    return f"{interval['value']:.3f} [{interval['low']:.3f}, {interval['high']:.3f}]"


def _plain(value: float, digits: int = 2) -> str:
    return "-" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def tables(summary: Mapping[str, Any], ev: Evaluation) -> str:
    """The markdown tables of :func:`summarise`."""
    label = LABELS.get(ev.metric, ev.metric)
    direction = "lower" if ev.lower_is_better else "higher"
    head = ["preset", "n", "sigma", "policy", f"{label} mean [95 % CI]"]
    head += [h for _, h in EXTRA_COLUMNS]
    lines = [
        f"{label} per setting ({direction} is better): mean over runs with a 95 % bootstrap "
        "interval; the other columns are means per episode (first detection: the mean over "
        "all targets, one never found counting as the whole episode, as in suite.py).",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for row in summary["settings"]:
        cells = [row["preset"], str(row["n_agents"]), f"{row['sigma']:g}", row["policy"]]
        cells.append(_cell(row[ev.metric]))
        cells += [_plain(row[name]) for name, _ in EXTRA_COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    refs = [r for r in REFERENCES if any(f"improves_on_{r}" in a for a in summary["aggregate"])]
    head = ["policy", "runs", "IQM [95 % CI]", "mean [95 % CI]"]
    head += [f"P(better than {r}) [95 % CI]" for r in refs]
    lines += [
        "",
        f"Across the {len(ev.settings)} settings: IQM and mean of {label} with stratified "
        f"bootstrap 95 % intervals ({ev.reps} resamples of the runs within each setting), and "
        f"the probability of improvement ({direction} {label} is better).",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for entry in summary["aggregate"]:
        cells = [entry["policy"], entry["runs"], _cell(entry["iqm"]), _cell(entry["mean"])]
        cells += [
            _cell(entry[f"improves_on_{r}"]) if f"improves_on_{r}" in entry else "-" for r in refs
        ]
        lines.append("| " + " | ".join(cells) + " |")
    notes = []
    if any(not m.runs_are_seeds and (m.files or m.name in LEARNED_POLICIES) for m in ev.methods):
        notes.append(
            "A policy with one weight file is one training seed: its runs are evaluation "
            "episodes, so its intervals show the spread over worlds, not over training seeds."
        )
    if any(m.runs_are_seeds for m in ev.methods):
        notes.append(
            "Against a method whose runs are training seeds, a policy evaluated per episode "
            "counts as one run (its mean over the same episodes)."
        )
    if notes:
        lines += ["", *notes]
    return "\n".join(lines)


def write_outputs(out: Path, results: Results, summary: Mapping[str, Any], record: Any) -> None:
    out.mkdir(parents=True, exist_ok=True)
    ev = results.evaluation
    names = _metric_names(results)
    with open(out / "episodes.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["policy", "run", "preset", "n_agents", "sigma", "episode", "seed", *names])
        for method in ev.methods:
            for r, runs in enumerate(results.episodes[method.name]):
                for t, setting in enumerate(ev.settings):
                    for e in runs[t]:
                        writer.writerow(
                            [method.name, r, setting.preset, setting.n_agents, setting.sigma,
                             e["trial"], e["seed"], *(e.get(n) for n in names)]
                        )  # fmt: skip
    with open(out / "settings.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        extra = [name for name, _ in EXTRA_COLUMNS]
        writer.writerow(
            ["policy", "runs", "preset", "n_agents", "sigma", "mean", "low", "high", *extra]
        )
        for row in summary["settings"]:
            s = row[ev.metric]
            writer.writerow(
                [row["policy"], row["runs"], row["preset"], row["n_agents"], row["sigma"],
                 s["value"], s["low"], s["high"], *(row[n] for n in extra)]
            )  # fmt: skip
    with open(out / "aggregate.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        parts = ["iqm", "mean", *(f"improves_on_{r}" for r in REFERENCES)]
        writer.writerow(
            ["policy", "runs", *(f"{p}{end}" for p in parts for end in ("", "_low", "_high"))]
        )
        for entry in summary["aggregate"]:
            cells: list[Any] = [entry["policy"], entry["runs"]]
            for p in parts:
                i = entry.get(p)
                cells += [i["value"], i["low"], i["high"]] if i else ["", "", ""]
            writer.writerow(cells)
    study_results.write_json(out / "evaluation.json", {**record, **summary})


def _metric_names(results: Results) -> list[str]:
    for runs in results.episodes.values():
        for run in runs:
            for setting in run:
                if setting:
                    skip = {"policy", "n_agents", "sigma", "trial", "seed", study_results.SECONDS}
                    return [k for k in setting[0] if k not in skip]
    return []


def protocol(ev: Evaluation, argv: Sequence[str], provenance: list[dict[str, Any]]) -> Any:
    seeds = ev.seeds
    return {
        "command": "python baselines/evaluate.py " + shlex.join(argv),
        "protocol": {
            "seeds": f"EVAL_SEEDS_V{seeds.version}",
            "seed_rule": f"{seeds.base} + {seeds.episodes} * block(preset, n_agents, sigma) + k",
            "seed_range": [seeds.base, seeds.stop - 1],
            "settings": [
                {
                    "preset": s.preset,
                    "n_agents": s.n_agents,
                    "sigma": s.sigma,
                    "first_seed": ev.trial_seeds(s)[0],
                }
                for s in ev.settings
            ],
            "episodes": ev.episodes,
            "steps": ev.steps,
            "overrides": ev.overrides,
            "metric": ev.metric,
            "lower_is_better": ev.lower_is_better,
            "shield": ev.shield,
            "reps": ev.reps,
            "confidence": 0.95,
            "bootstrap_seed": 0,
        },
        "methods": [
            {"policy": m.name, "runs": _runs(m, ev), "files": list(m.files)} for m in ev.methods
        ],
        "weights": provenance,
        "versions": {
            "coopsearch_env": coopsearch_env.__version__,
            "numpy": np.__version__,
            "python": platform.python_version(),
        },
    }


# ------------------------------------------------------------------------------- curves
def read_evaluations(path: Path, metric: str) -> list[tuple[float, float, float]]:
    """``(agent-steps, wall seconds, metric)`` of each held-out evaluation a trainer logged in
    a run folder's ``progress.csv`` (``kind == "eval"`` rows), in step order."""
    csv_path = path / "progress.csv" if path.is_dir() else path
    try:
        with open(csv_path, newline="") as handle:
            rows = list(csv.DictReader(handle))
    except OSError as exc:
        raise EvaluateError(f"--curves: cannot read {csv_path}: {exc.strerror or exc}") from None
    points = []
    for row in rows:
        if row.get("kind") != "eval" or not row.get(metric):
            continue
        try:
            points.append((float(row["step"]), float(row["wall_s"]), float(row[metric])))
        except (KeyError, TypeError, ValueError):
            raise EvaluateError(
                f"--curves: {csv_path} has an eval row without step, wall_s or {metric}"
            ) from None
    if not points:
        raise EvaluateError(f"--curves: {csv_path} holds no evaluations of {metric}")
    return sorted(points)


def learning_curves(
    runs: Sequence[Sequence[tuple[float, float, float]]],
    reps: int = stats.DEFAULT_REPS,
    seed: int = 0,
) -> dict[str, Any]:
    """IQM across runs, with its 95 % bootstrap band, against agent-steps and wall minutes.

    ``runs``: each run's evaluations ``(agent-steps, wall seconds, score)``. On each axis the
    curve has a point at every x that some run evaluated at, between the last run's first
    evaluation and the first run's last (so every run has a value there); a run's value at x
    is its latest evaluation at or before x (what stopping it at x would give). Returns, per
    axis (``"agent_steps"``, ``"minutes"``), ``x``, ``iqm``, ``low``, ``high``, ``mean`` and
    each run's values (``runs``).
    """
    if not runs:
        raise EvaluateError("learning curves need at least one run")
    out: dict[str, Any] = {"n_runs": len(runs)}
    for axis, column, scale in (("agent_steps", 0, 1.0), ("minutes", 1, 60.0)):
        xs = [np.array([p[column] for p in r]) / scale for r in runs]
        ys = [np.array([p[2] for p in r]) for r in runs]
        order = [np.argsort(x, kind="stable") for x in xs]
        xs = [x[o] for x, o in zip(xs, order, strict=True)]
        ys = [y[o] for y, o in zip(ys, order, strict=True)]
        start, stop = max(x[0] for x in xs), min(x[-1] for x in xs)
        grid = np.unique(np.concatenate(xs))
        grid = grid[(grid >= start) & (grid <= stop)]
        values = np.array(
            [y[np.searchsorted(x, grid, side="right") - 1] for x, y in zip(xs, ys, strict=True)]
        )
        curve: dict[str, list[float]] = {
            "x": grid.tolist(),
            "iqm": [],
            "low": [],
            "high": [],
            "mean": [],
        }
        for k in range(len(grid)):
            interval = stats.stratified_bootstrap(values[:, [k]], "iqm", reps=reps, seed=seed)
            curve["iqm"].append(interval.value)
            curve["low"].append(interval.low)
            curve["high"].append(interval.high)
            curve["mean"].append(float(values[:, k].mean()))
        curve["runs"] = values.tolist()
        out[axis] = curve
    return out


def first_reach(
    curve: Mapping[str, Any], value: float, lower_is_better: bool = True
) -> float | None:
    """The first x where the curve's IQM is at or better than ``value`` (None if never)."""
    for x, y in zip(curve["x"], curve["iqm"], strict=True):
        if (y <= value) if lower_is_better else (y >= value):
            return float(x)
    return None


def plot_curves(
    curves: Mapping[str, Any], path: Path, metric: str, references: Mapping[str, float]
) -> bool:
    """Both curves side by side into a PNG; False without matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    label = LABELS.get(metric, metric)
    for ax, axis, xlabel in (
        (axes[0], "agent_steps", "agent-steps"),
        (axes[1], "minutes", "wall-clock minutes"),
    ):
        c = curves[axis]
        for run in c["runs"]:
            ax.step(c["x"], run, where="post", color="0.75", lw=0.7)
        ax.step(
            c["x"],
            c["iqm"],
            where="post",
            color="C0",
            lw=1.6,
            label=f"IQM of {curves['n_runs']} runs",
        )
        ax.fill_between(
            c["x"], c["low"], c["high"], step="post", color="C0", alpha=0.25, lw=0, label="95 % CI"
        )
        for k, (name, value) in enumerate(references.items()):
            ax.axhline(value, color=f"C{k + 1}", ls="--", lw=1, label=name)
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(f"held-out {label}")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def curves_main(args: argparse.Namespace) -> int:
    lower = LOWER_IS_BETTER[args.metric]
    references: dict[str, float] = {}
    for item in args.reference:
        name, eq, text = item.partition("=")
        try:
            references[name.strip()] = float(text)
        except ValueError:
            raise EvaluateError(f"--reference {item!r}: expected NAME=NUMBER") from None
        if not eq or not name.strip():
            raise EvaluateError(f"--reference {item!r}: expected NAME=NUMBER")
    runs = [read_evaluations(Path(p), args.metric) for p in args.curves]
    curves = learning_curves(runs, reps=args.reps)
    curves.update(
        metric=args.metric, lower_is_better=lower, runs_given=[str(p) for p in args.curves]
    )
    reached = {
        name: {axis: first_reach(curves[axis], value, lower) for axis in ("agent_steps", "minutes")}
        for name, value in references.items()
    }
    curves["reached"] = reached
    args.out.mkdir(parents=True, exist_ok=True)
    study_results.write_json(args.out / "learning_curves.json", curves)
    drawn = plot_curves(curves, args.out / "learning_curves.png", args.metric, references)
    print(f"{len(runs)} runs; IQM of the held-out {args.metric} [95 % CI]:")
    for axis, unit in (("agent_steps", "agent-steps"), ("minutes", "minutes")):
        c = curves[axis]
        print(f"\n| {unit} | IQM [95 % CI] |\n|---|---|")
        for k in np.unique(np.linspace(0, len(c["x"]) - 1, min(8, len(c["x"]))).astype(int)):
            where = f"{c['x'][k]:,.0f}" if axis == "agent_steps" else f"{c['x'][k]:.1f}"
            print(f"| {where} | {c['iqm'][k]:.3f} [{c['low'][k]:.3f}, {c['high'][k]:.3f}] |")
    for name, first in reached.items():
        m, s = first["minutes"], first["agent_steps"]
        print(
            f"IQM reaches {name} ({references[name]:g}): "
            + ("never" if m is None else f"after {m:.1f} min")
            + ("" if s is None else f", {s:,.0f} agent-steps")
        )
    print(
        f"wrote {args.out / 'learning_curves.json'}" + (" and learning_curves.png" if drawn else "")
    )
    return 0


# ------------------------------------------------------------------------------- the CLI
def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = options.script_parser("evaluate.py", __doc__, EvaluateError)
    add = parser.add_argument
    add("--policies", nargs="+", default=None, help=f"(default: {' '.join(DEFAULT_POLICIES)})")
    add(
        "--weights",
        action="append",
        default=[],
        metavar="NAME=PATH[,PATH...]",
        help="a method's weight files, one run (training seed) each, or a folder of them "
        "(repeatable; NAME may be learned or learned-hybrid, replacing the shipped file)",
    )
    add("--preset", nargs="+", default=["default"], help="scenario presets")
    options.add_agents(parser, [6, 8, 10])
    options.add_sigmas(parser, [0.0])
    options.add_overrides(parser, "config override")
    options.add_trials(parser, None, "evaluation episodes per setting (100)", option="--episodes")
    options.add_steps(parser)
    add("--metric", choices=sorted(LOWER_IS_BETTER), default="mean_uncertainty")
    add("--reps", type=int, default=stats.DEFAULT_REPS, help="bootstrap resamples")
    options.add_out(parser, None, "output folder (results/evaluate)")
    options.add_workers(parser, None, "worker processes (all cores)")
    add(
        "--no-shield",
        dest="shield",
        action="store_false",
        help="the learned policies without the core's safety filter: the networks alone",
    )
    add("--quick", action="store_true", help="4 episodes of 60 steps, one worker (CI)")
    add("--curves", nargs="+", type=Path, default=None, metavar="RUN", help="learning curves")
    add("--reference", action="append", default=[], metavar="NAME=VALUE", help="for --curves")
    args = parser.parse_args(argv)
    defaults = {
        "episodes": 100,
        "steps": 400,
        "out": Path("results/evaluate"),
        "workers": os.cpu_count() or 1,
    }
    if args.curves is not None:
        defaults["out"] = Path("results/evaluate-curves")
    options.fill_defaults(args, defaults, QUICK if args.quick else {})
    options.require_at_least_one(args, ("episodes", "steps", "reps", "workers"), EvaluateError)
    return args


def evaluation_from_args(args: argparse.Namespace) -> Evaluation:
    weights: dict[str, tuple[str, ...]] = {}
    for item in args.weights:
        name, eq, text = item.partition("=")
        name = name.strip()
        if not eq or not name:
            raise EvaluateError(f"--weights {item!r}: expected NAME=PATH[,PATH...]")
        if name in weights:
            raise EvaluateError(f"--weights {name} given twice; list its files in one option")
        weights[name] = weight_files(text)
    names = list(dict.fromkeys([*(args.policies or DEFAULT_POLICIES), *weights]))
    methods = tuple(Method(n, weights.get(n, ())) for n in names)
    overrides = config_overrides(
        args.set, "--set", {**compare.RESERVED, "max_steps": "--steps"}, EvaluateError
    )
    settings = tuple(
        Setting(p, n, float(s))
        for p in dict.fromkeys(args.preset)
        for n in dict.fromkeys(args.agents)
        for s in dict.fromkeys(args.sigma)
    )
    evaluation = Evaluation(
        methods=methods,
        settings=settings,
        episodes=args.episodes,
        steps=args.steps,
        metric=args.metric,
        reps=args.reps,
        overrides=overrides,
        shield=args.shield,
    )
    for setting in settings:
        evaluation.trial_seeds(setting)  # every setting has seeds (or one error line)
    return evaluation


def evaluate(
    evaluation: Evaluation, workers: int, out: Path, argv: Sequence[str]
) -> dict[str, Any]:
    """Check, run, summarise and write; returns the summary."""
    for preset in dict.fromkeys(s.preset for s in evaluation.settings):
        try:
            compare.validate(evaluation.study(preset))
        except compare.StudyError as exc:
            raise EvaluateError(str(exc)) from None
    provenance = [
        check_weights(_weights_path(f), evaluation.seeds)
        for m in evaluation.methods
        for f in m.factories
        if is_learned(f)
    ]
    started = time.perf_counter()
    results = run(evaluation, workers)
    seconds = time.perf_counter() - started
    summary = summarise(results)
    record = protocol(evaluation, argv, provenance)
    record["wall_s"] = round(seconds, 1)
    text = tables(summary, evaluation)
    write_outputs(out, results, summary, record)
    (out / "evaluation.md").write_text(f"`{record['command']}`\n\n{text}\n")
    print("\n" + text)
    print(f"\nran in {seconds:.1f} s; wrote evaluation.md, evaluation.json and CSVs in {out}")
    return summary


def _weights_path(label: str) -> str:
    from coopsearch_env.learned import shipped_path

    return str(shipped_path(label)) if label in LEARNED_POLICIES else label


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = parse_args(argv)
        if args.curves is not None:
            return curves_main(args)
        evaluation = evaluation_from_args(args)
        evaluate(evaluation, args.workers, args.out, argv)
        return 0
    except EvaluateError as exc:
        return options.report_error(exc)


if __name__ == "__main__":
    sys.exit(main())
