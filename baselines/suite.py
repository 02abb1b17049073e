"""The scenario suite study: every preset, every baseline, one table per preset.

Usage::

    python baselines/suite.py [--presets default obstacles cluttered hotspots moving]
        [--agents 6 10] [--trials 100] [--policies idc idc-paper random lawnmower greedy learned]
        [--seed 31337] [--workers 2] [--out results/suite] [--quick]

Each preset is a ``compare.py --preset NAME`` study in ``<out>/<preset>/`` (so it resumes
after an interruption, and its figures are there), on the held-out world seeds of
``--seed`` (31337: never a training seed, see docs/scenarios.md). ``<out>/suite.md`` then
gets, per preset, M'[eta], the mean time to first detection, targets detected, and
agent-agent and wall/obstacle collisions per trial (means with 95 % CIs), and a line saying
which policy leads each setting on M'[eta] and on time to first detection, and by how much.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from coopsearch_env import _core
from coopsearch_env.config import CoopSearchConfig

BASELINES = Path(__file__).resolve().parent
if str(BASELINES) not in sys.path:  # the sibling modules, also when imported from elsewhere
    sys.path.insert(0, str(BASELINES))

import compare  # noqa: E402
import script_options as options  # noqa: E402
import study_results as results  # noqa: E402

#: The suite's policies unless ``--policies`` says otherwise: the named policies of
#: ``coopsearch_env.policies.POLICIES`` (``compare.DEFAULT_POLICIES``) but ``learned-hybrid``.
POLICIES = tuple(p for p in compare.DEFAULT_POLICIES if p != "learned-hybrid")
#: (trials.csv column, table heading, digits); lower is better for the first two.
COLUMNS = (
    ("mean_uncertainty", "M'[eta]", 3),
    ("detection_time", "first detection (s)", 1),
    ("targets_detected", "targets detected", 2),
    ("agent_collisions", "agent contacts", 2),
    ("obstacle_collisions", "wall hits", 2),
)
#: The metrics a leader is named for (lower is better for both).
LEADS = (("mean_uncertainty", "M'[eta]"), ("detection_time", "first detection"))


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add = parser.add_argument
    add("--presets", nargs="+", default=list(_core.preset_names()), help="(all of them)")
    options.add_agents(parser, [6, 10], "team sizes n (6 10)")
    options.add_trials(parser, 100, "trials per policy and setting (100)")
    options.add_steps(parser, "steps per episode (the presets', 400)")
    add("--policies", nargs="+", default=list(POLICIES))
    options.add_seed(parser, 31337, "base seed (31337, held out)")
    options.add_workers(parser, 2)
    options.add_out(parser, Path("results/suite"))
    add("--quick", action="store_true", help="2 trials of 60 steps, n = 4 (seconds)")
    args = parser.parse_args(argv)
    unknown = [p for p in args.presets if p not in _core.preset_names()]
    if unknown:
        parser.error(f"unknown presets {unknown}; allowed: {', '.join(_core.preset_names())}")
    if args.quick:
        args.trials, args.steps, args.agents = 2, 60, [4]
    return args


def compare_argv(args: argparse.Namespace, preset: str) -> list[str]:
    """The ``compare.py`` command line of one preset's study."""
    argv = ["--preset", preset, "--agents", *map(str, args.agents), "--sigma", "0"]
    argv += ["--trials", str(args.trials), "--policies", *args.policies]
    argv += ["--seed", str(args.seed), "--workers", str(args.workers)]
    argv += ["--out", str(args.out / preset)]
    if args.steps is not None:
        argv += ["--steps", str(args.steps)]
    return argv


def paired_difference(
    rows: Sequence[dict[str, Any]], n: int, column: str, worse: str, better: str
) -> dict[str, Any]:
    """``mean_ci`` of ``worse - better`` over the trials both ran on the same world (seed):
    every policy of a study meets the same worlds, so the pairs take the worlds' spread out."""
    by_seed = {(r["policy"], r["seed"]): r[column] for r in rows if r["n_agents"] == n}
    return results.mean_ci(
        value - by_seed[(better, seed)]
        for (policy, seed), value in by_seed.items()
        if policy == worse and (better, seed) in by_seed
    )


def _cell(stat: dict[str, Any], digits: int) -> str:
    if stat["mean"] is None:
        return "-"
    return f"{stat['mean']:.{digits}f} ± {stat['ci95']:.{digits}f}"


def preset_table(rows: Sequence[dict[str, Any]], policies: Sequence[str]) -> list[str]:
    """Markdown lines: one row per (n, policy), then the leaders of each setting."""
    head = "| n | policy | " + " | ".join(h for _, h, _ in COLUMNS) + " |"
    lines = [head, "|" + "---|" * (len(COLUMNS) + 2)]
    leads: list[str] = []
    for n in sorted({r["n_agents"] for r in rows}):
        stats: dict[str, dict[str, dict[str, Any]]] = {}
        for policy in policies:
            mine = [r for r in rows if r["n_agents"] == n and r["policy"] == policy]
            if not mine:
                continue
            stats[policy] = {c: results.mean_ci(r[c] for r in mine) for c, _, _ in COLUMNS}
            cells = " | ".join(_cell(stats[policy][c], d) for c, _, d in COLUMNS)
            lines.append(f"| {n} | {policy} | {cells} |")
        for column, name in LEADS:
            ranked = sorted(
                (s[column]["mean"], p) for p, s in stats.items() if s[column]["mean"] is not None
            )
            if len(ranked) >= 2:
                (best, leader), (second, runner_up) = ranked[0], ranked[1]
                margin = 100.0 * (second - best) / second if second else 0.0
                diff = paired_difference(rows, n, column, runner_up, leader)
                leads.append(
                    f"- n = {n}, {name}: **{leader}** leads ({best:.3f}), "
                    f"{margin:.1f} % below {runner_up} ({second:.3f}); paired difference "
                    f"{_cell(diff, 3)} over {diff['n']} shared worlds"
                )
    return [*lines, "", *leads]


def write_report(args: argparse.Namespace) -> Path:
    out = args.out / "suite.md"
    text = [
        "# The scenario suite",
        "",
        f"`python baselines/suite.py --trials {args.trials} --seed {args.seed}` "
        f"(n = {', '.join(map(str, args.agents))}, sigma = 0, held-out seeds). "
        "Means per trial with 95 % CIs; lower is better for M'[eta], first detection, "
        "contacts and wall hits. First detection: the mean over the episode's targets of the "
        "time to first detecting each, a target never found counting as the whole episode.",
    ]
    for preset in args.presets:
        rows = results.read_rows(args.out / preset / "trials.csv")
        n_targets = CoopSearchConfig(preset=preset).n_targets
        for row in rows:
            row["detection_time"] = results.detection_time(row, n_targets)
        text += ["", f"## {preset}", "", *preset_table(rows, args.policies)]
    out.write_text("\n".join(text) + "\n")
    return out


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    for preset in args.presets:
        print(f"== {preset}", flush=True)
        status = compare.main(compare_argv(args, preset))
        if status:
            return status
    print(f"wrote {write_report(args)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
