"""How the step's speed scales with the team size and with the grid.

Usage::

    python baselines/scaling.py [--agents 3 6 12 24 48] [--grids 20x10 40x20 80x40 160x80]
        [--steps 4000] [--num-envs 256] [--out results/scaling] [--quick]

For each team size (at the default grid) and each grid (at n = 6) it measures, in one run:

* the core alone with every agent's observation written after each step
  (``_core.bench_core(..., observations=True)``: one environment, one thread, random controls
  drawn in Rust), best of three;
* the vector env (``coopsearch_env.vector_env``, ``--num-envs`` sub-environments, one thread,
  ``copy=False``, pre-drawn random ``"control"`` actions), as ``baselines/benchmark.py`` times
  it;
* the ParallelEnv with every agent on the IDC planner (plans spread over the local cores), a
  tenth of the steps.

Each figure is agent-steps per second. The area grows with the grid (cells keep the default
5 m side), so a larger grid is also a larger world with the same sensor. Printed as a
markdown table and written to ``scaling.json`` in ``--out``. ``--quick`` (a few steps, two
sizes) is what CI runs so that the script cannot rot unseen; its figures are noisy.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

BASELINES = Path(__file__).resolve().parent
if str(BASELINES) not in sys.path:
    sys.path.insert(0, str(BASELINES))

import benchmark  # noqa: E402  (the timing helpers, one copy)
import repeated  # noqa: E402

import coopsearch_env  # noqa: E402
from coopsearch_env import _core  # noqa: E402

AGENTS = (3, 6, 12, 24, 48)
GRIDS = ((20, 10), (40, 20), (80, 40), (160, 80))
#: Side of a cell (m) at the default config: 100 m x 50 m over 20 x 10 cells.
CELL_M = 5.0
#: The figures of a row, in the table's order.
RATES = ("core_obs", "vector_env", "planner")


def _grid(text: str) -> tuple[int, int]:
    try:
        nx, ny = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"grid {text!r} is not NXxNY, e.g. 40x20") from None
    if nx < 1 or ny < 1:
        raise argparse.ArgumentTypeError(f"grid {text!r}: both sides must be at least 1")
    return nx, ny


def _config(n: int, grid: tuple[int, int]) -> dict[str, Any]:
    nx, ny = grid
    return {
        "n_agents": n,
        "grid": [nx, ny],
        "width": nx * CELL_M,
        "height": ny * CELL_M,
        "max_steps": benchmark.EPISODE_STEPS,
    }


def core_rate(config: dict[str, Any], steps: int, seed: int, runs: int) -> float:
    """Agent-steps per second of the core with observations, best of ``runs``."""
    core = coopsearch_env.CoopSearchConfig.from_kwargs(**config).to_core_json()
    seconds = min(_core.bench_core(core, steps, seed, observations=True) for _ in range(runs))
    return steps * config["n_agents"] / seconds


def vector_rate(config: dict[str, Any], num_envs: int, steps: int, seed: int) -> float:
    """Agent-steps per second of the vector env, one thread, ``copy=False``."""
    fields = {k: v for k, v in config.items() if k != "n_agents"}
    n = config["n_agents"]
    return n * benchmark.time_vector_env(n, num_envs, steps, seed, 1, False, **fields)


def planner_rate(config: dict[str, Any], steps: int, seed: int) -> float:
    """Agent-steps per second of the ParallelEnv with every agent on the IDC planner."""
    fields = {k: v for k, v in config.items() if k != "n_agents"}
    n = config["n_agents"]
    return n * benchmark.time_planner_team(n, steps, seed, **fields)


def measure(args: argparse.Namespace) -> list[dict[str, Any]]:
    cases = [("n", n, _config(n, GRIDS[0])) for n in args.agents]
    cases += [("grid", f"{nx}x{ny}", _config(6, (nx, ny))) for nx, ny in args.grids]
    rows = []
    for axis, value, config in cases:
        row = {
            "axis": axis,
            "value": value,
            "n_agents": config["n_agents"],
            "grid": config["grid"],
            "core_obs": core_rate(config, args.steps, args.seed, 1 if args.quick else 3),
            "vector_env": vector_rate(config, args.num_envs, args.vector_steps, args.seed),
            "planner": planner_rate(config, max(args.steps // 10, 2), args.seed),
        }
        rows.append(row)
        print(
            f"{axis} {value}: core {row['core_obs']:,.0f}, vector env {row['vector_env']:,.0f}, "
            f"planner {row['planner']:,.0f} agent-steps/s",
            flush=True,
        )
    return rows


def table(rows: list[dict[str, Any]], spread: list[dict[str, Any]] | None = None) -> str:
    """The rows as markdown; with ``spread`` (``repeated.intervals`` of the rounds) each figure
    is its median with the 95 % bootstrap interval."""
    lines = [
        "| axis | value | core with observations | vector env, 1 thread | every agent on IDC |",
        "|---|---|---:|---:|---:|",
    ]
    for k, r in enumerate(rows):
        ci = spread[k] if spread is not None else dict.fromkeys(RATES)
        core, vector, planner = (repeated.with_interval(r[key], ci[key]) for key in RATES)
        lines.append(f"| {r['axis']} | {r['value']} | {core} | {vector} | {planner} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="scaling.py", description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, nargs="+", default=list(AGENTS))
    parser.add_argument("--grids", type=_grid, nargs="+", default=list(GRIDS))
    parser.add_argument("--steps", type=int, default=4000, help="core steps per case")
    parser.add_argument("--vector-steps", type=int, default=40, help="batch steps per case")
    parser.add_argument("--num-envs", type=int, default=256)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("results/scaling"))
    parser.add_argument("--quick", action="store_true", help="a few steps, two sizes (CI)")
    parser.add_argument(
        "--repeats",
        type=int,
        default=1,
        help="measure every case this many times, one whole round after another; the table gives "
        "each figure's median with a 95 %% bootstrap interval of that median",
    )
    args = parser.parse_args(argv)
    if args.quick:
        args.agents, args.grids = [3, 6], [(20, 10), (40, 20)]
        args.steps, args.vector_steps, args.num_envs = 200, 5, 16
    if min(args.agents) < 1 or min(args.steps, args.vector_steps, args.num_envs, args.repeats) < 1:
        parser.error(
            "--agents, --steps, --vector-steps, --num-envs and --repeats must be at least 1"
        )
    rounds = []
    for k in range(args.repeats):
        if args.repeats > 1:
            print(f"round {k + 1} of {args.repeats}; load {repeated.load_average()}", flush=True)
        rounds.append(measure(args))
    rows = repeated.medians(rounds)
    spread = repeated.intervals(rounds) if args.repeats > 1 else None
    print()
    print(table(rows, spread))
    args.out.mkdir(parents=True, exist_ok=True)
    if spread is not None:
        for row, interval in zip(rows, spread, strict=True):
            row["rounds"] = args.repeats
            row["ci95"] = interval
    (args.out / "scaling.json").write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
