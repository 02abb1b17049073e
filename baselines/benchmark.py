"""Speed and memory of coopsearch-env beside mpe2's simple_spread, measured in one run.

Usage::

    python baselines/benchmark.py [--steps 20000] [--agents 6 10] [--out results]
    python baselines/benchmark.py --quick    # a few hundred steps per case: does it still run?

For each team size it measures

* the PettingZoo ParallelEnv of coopsearch-env with random ``"control"`` actions (env steps/s
  and agent-steps/s, the whole Python step: validation, core step, observation, info dicts);
* the Rust core alone (``_core.bench_core``: random controls drawn in Rust, no Python in the
  loop, one core), without observations and with every agent's observation written after each
  step into one reused buffer (``observations=True``, what a vector env's step also does);
* mpe2's ``simple_spread`` ParallelEnv (``simple_spread_v4`` from mpe2 1.2, ``simple_spread_v3``
  before) with continuous actions and the same number of agents;
* the team step rate with every agent on the IDC planner;
* resident memory per environment instance (RSS growth over 200 reset instances, in a fresh
  interpreter), and the
  size of the core's whole state (``to_bytes``);
* the batched vector env (``coopsearch_env.vector_env``) at 1024 sub-environments with 1 and 2
  threads, each with ``copy=False`` (preallocated output arrays) and ``copy=True`` (fresh
  arrays, the default), under random ``"control"`` actions from a pool drawn beforehand;
* the Stable-Baselines3 adapter (``coopsearch_env.vector.sb3_vec_env``, one slot per agent):
  its ``step_async``/``step_wait`` rollout rate at 1024 sub-environments, no learning;
* VMAS's ``discovery`` scenario beside it where vmas and torch are installed (CPU, 1024
  environments, continuous actions, ``torch.set_num_threads(1)``, VMAS's defaults otherwise:
  7 targets, no time limit, so no resets in the timed window), with the vector env's ratio to it
  and to the ParallelEnv above.

Actions are drawn before the timed loop so that only stepping is timed. Figures go to stdout
and to ``benchmark.json`` in ``--out``: one row per team size, the batched cases under
``"vector_env"`` (one entry per thread count and copy mode) and ``"sb3_agent_steps_per_s"``,
``"vmas_discovery_steps_per_s"`` (``None`` with the reason in ``"vmas_note"`` when VMAS is not
installed). The batched cases time ``--vector-steps`` batch steps (100) after a few untimed
ones; their episodes are ``EPISODE_STEPS`` long, so the timed window holds no autoreset.
``--quick`` (300 steps per case, 20 instances for the memory probe, one core run, 64
sub-environments for 20 batch steps) is what CI runs so that the script cannot rot unseen; its
figures are noisy.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import importlib.util
import json
import os
import subprocess
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

import coopsearch_env
from coopsearch_env import _core
from coopsearch_env.seeding import seed_argument

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the sibling script_options
import repeated
from script_options import require

#: Episode length used for every environment, so resets cost the same share of the time.
EPISODE_STEPS = 400
#: mpe2's simple_spread under its names, newest first: mpe2 1.2 renamed simple_spread_v3 to
#: simple_spread_v4 (mpe2 1.2 needs Python 3.11, so pip still installs 1.1 on Python 3.10).
MPE_SPREAD_MODULES = ("simple_spread_v4", "simple_spread_v3")
#: ``--quick``: timed steps per case and instances of the memory probe.
QUICK_STEPS = 300
QUICK_INSTANCES = 20
#: Sub-environments of the batched cases (the vector env, its SB3 adapter, VMAS), and for --quick.
VECTOR_ENVS = 1024
QUICK_VECTOR_ENVS = 64
#: Timed batch steps of the batched cases (and for --quick); VMAS gets a fifth, at least 10.
VECTOR_STEPS = 100
QUICK_VECTOR_STEPS = 20
#: Untimed batch steps before each batched timing (first-touch of the buffers, thread pool start).
WARMUP_STEPS = 3
#: Pre-drawn action arrays the batched cases cycle through.
ACTION_POOL = 8
#: Thread counts of the vector env.
VECTOR_THREADS = (1, 2)


#: What the comparison with mpe2 is for, and what installs it (``[bench]``, or ``[test]``).
MPE_PURPOSE = "the simple_spread comparison"
BENCH_INSTALL = 'pip install "coopsearch-env[bench]"'


class BenchmarkError(RuntimeError):
    """A case could not be measured; the message says why."""


def rss_bytes() -> int:
    """Resident set size of this process (Linux)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def memory_per_instance(kind: str, n: int, count: int = 200) -> float:
    """RSS growth per instance, in bytes, over ``count`` reset instances, measured in a fresh
    interpreter so that memory freed by earlier cases cannot hide the growth."""
    probe = (
        "import sys; sys.argv = ['']; import benchmark as b\n"
        f"make = b.make_{kind}; make({n}).reset(seed=0)\n"
        "keep = []; before = b.rss_bytes()\n"
        f"for k in range({count}):\n"
        f"    env = make({n}); env.reset(seed=k); keep.append(env)\n"
        f"print((b.rss_bytes() - before) / {count})\n"
    )
    out = subprocess.run(
        [sys.executable, "-W", "ignore", "-c", probe],
        capture_output=True,
        text=True,
        check=False,
        cwd=Path(__file__).parent,
    )
    if out.returncode != 0:
        # the child's traceback is the real error (an ImportError, say): show it, then stop
        sys.stderr.write(out.stderr)
        last = out.stderr.strip().splitlines()[-1] if out.stderr.strip() else "no output"
        raise BenchmarkError(
            f"the memory probe of {kind!r} with n = {n} failed (exit status {out.returncode}; "
            f"its stderr is above): {last}"
        )
    return float(out.stdout.strip().splitlines()[-1])


def time_parallel_env(env: Any, steps: int, seed: int) -> float:
    """Env steps per second of a PettingZoo ParallelEnv under pre-drawn random actions."""
    rng = np.random.default_rng(seed)
    agents = list(env.possible_agents)
    spaces = [env.action_space(a) for a in agents]
    plan = [
        {a: rng.uniform(s.low, s.high).astype(s.dtype) for a, s in zip(agents, spaces, strict=True)}
        for _ in range(256)
    ]
    env.reset(seed=seed)
    done_steps = 0
    start = time.perf_counter()
    while done_steps < steps:
        if not env.agents:
            env.reset()
        env.step(plan[done_steps % len(plan)])
        done_steps += 1
    return steps / (time.perf_counter() - start)


def time_planner_team(n: int, steps: int, seed: int, **config: Any) -> float:
    """Env steps per second with every agent on the IDC planner (``"hybrid"``, a[2] = 1);
    ``config``: other env fields (``max_steps`` defaults to ``EPISODE_STEPS``)."""
    env = coopsearch_env.parallel_env(n_agents=n, **{"max_steps": EPISODE_STEPS, **config})
    plan = dict.fromkeys(env.possible_agents, np.array([0.0, 0.0, 1.0], dtype=np.float32))
    env.reset(seed=seed)
    start = time.perf_counter()
    for _ in range(steps):
        if not env.agents:
            env.reset()
        env.step(plan)
    return steps / (time.perf_counter() - start)


def _action_pool(low: Any, high: Any, shape: tuple[int, ...], seed: int) -> list[Any]:
    rng = np.random.default_rng(seed)
    return [rng.uniform(low, high, size=shape).astype(np.float32) for _ in range(ACTION_POOL)]


def _time_steps(step: Callable[[Any], object], plan: Sequence[Any], steps: int) -> float:
    """Seconds taken by ``steps`` calls of ``step`` cycling through the pre-drawn ``plan``,
    after ``WARMUP_STEPS`` untimed ones."""
    for k in range(WARMUP_STEPS):
        step(plan[k % len(plan)])
    start = time.perf_counter()
    for k in range(steps):
        step(plan[k % len(plan)])
    return time.perf_counter() - start


def time_vector_env(
    n: int, num_envs: int, steps: int, seed: int, num_threads: int, copy: bool, **config: Any
) -> float:
    """Env steps per second (sub-environment steps) of ``vector_env`` under pre-drawn random
    controls; ``config``: other env fields (``max_steps`` defaults to ``EPISODE_STEPS``)."""
    env = coopsearch_env.vector_env(
        num_envs,
        num_threads=num_threads,
        copy=copy,
        n_agents=n,
        action_mode="control",
        **{"max_steps": EPISODE_STEPS, **config},
    )
    space = env.single_action_space
    plan = _action_pool(space.low, space.high, (num_envs, n, *space.shape), seed)
    env.reset(seed=seed)
    seconds = _time_steps(env.step, plan, steps)
    env.close()
    return steps * num_envs / seconds


def time_sb3_rollout(n: int, num_envs: int, steps: int, seed: int) -> float | None:
    """Agent-steps per second (SB3 slot steps) of ``sb3_vec_env``'s ``step_async``/``step_wait``
    under pre-drawn random controls, or ``None`` without stable-baselines3."""
    if importlib.util.find_spec("stable_baselines3") is None:
        return None
    from coopsearch_env.vector import sb3_vec_env

    venv = sb3_vec_env(num_envs, n_agents=n, max_steps=EPISODE_STEPS, action_mode="control")
    space = venv.action_space
    plan = _action_pool(space.low, space.high, (venv.num_envs, *space.shape), seed)
    venv.seed(seed)
    venv.reset()
    seconds = _time_steps(venv.step, plan, steps)  # VecEnv.step: step_async, then step_wait
    slots = venv.num_envs
    venv.close()
    return steps * slots / seconds


def time_vmas_discovery(n: int, num_envs: int, steps: int, seed: int) -> float | str:
    """Env steps per second of VMAS's ``discovery`` on the CPU with one torch thread under
    pre-drawn random actions, or the reason it could not be measured (vmas or torch missing)."""
    try:
        import torch
        import vmas
    except ImportError as exc:
        return f"skipped: {exc.name or exc} is not installed ({BENCH_INSTALL})"
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        env = vmas.make_env(
            "discovery",
            num_envs=num_envs,
            device="cpu",
            continuous_actions=True,
            n_agents=n,
            seed=seed,
        )
        env.reset()
        plan = [[env.get_random_action(agent) for agent in env.agents] for _ in range(ACTION_POOL)]
        seconds = _time_steps(env.step, plan, steps)
    finally:
        torch.set_num_threads(threads)
    return steps * num_envs / seconds


def mpe_spread(names: tuple[str, ...] = MPE_SPREAD_MODULES) -> ModuleType:
    """mpe2's simple_spread module under the first of ``names`` the installed mpe2 has."""
    try:
        version = importlib.metadata.version("mpe2")
    except importlib.metadata.PackageNotFoundError:
        raise BenchmarkError(f"mpe2 ({MPE_PURPOSE}) is not installed: {BENCH_INSTALL}") from None
    for name in names:
        try:
            return importlib.import_module(f"mpe2.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"mpe2.{name}":
                raise  # the module exists but one of its own imports failed: that is the error
    raise BenchmarkError(f"mpe2 {version} has none of the modules {', '.join(names)}")


def make_mpe(n: int) -> Any:
    return mpe_spread().parallel_env(N=n, max_cycles=EPISODE_STEPS, continuous_actions=True)


def make_ours(n: int) -> Any:
    # "control": random actions are plain controls (in "hybrid" half would ask for the planner)
    return coopsearch_env.parallel_env(n_agents=n, max_steps=EPISODE_STEPS, action_mode="control")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--steps", type=int, help="timed env steps per case (20000; 300 with --quick)"
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help=f"{QUICK_STEPS} steps per case, {QUICK_INSTANCES} instances for the memory probe, "
        "one core run: checks that the benchmark runs, the figures are noisy",
    )
    parser.add_argument("--agents", type=int, nargs="+", default=[6, 10])
    parser.add_argument(
        "--vector-steps",
        type=int,
        help=f"timed batch steps of the batched cases ({VECTOR_STEPS}; {QUICK_VECTOR_STEPS} "
        "with --quick)",
    )
    parser.add_argument(
        "--num-envs",
        type=int,
        help=f"sub-environments of the batched cases ({VECTOR_ENVS}; {QUICK_VECTOR_ENVS} "
        "with --quick)",
    )
    parser.add_argument(
        "--repeats",
        type=int,
        default=1,
        help="measure everything this many times, one whole round after another; the table and "
        "benchmark.json give each figure's median over the rounds, with a 95 %% bootstrap "
        "interval of that median (every round in benchmark_rounds.json)",
    )
    parser.add_argument("--seed", type=seed_argument, default=0)
    parser.add_argument("--out", type=Path, default=Path("results"))
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore")  # mpe2/pygame import-time deprecation notices
    if args.steps is None:
        args.steps = QUICK_STEPS if args.quick else 20000
    if args.vector_steps is None:
        args.vector_steps = QUICK_VECTOR_STEPS if args.quick else VECTOR_STEPS
    if args.num_envs is None:
        args.num_envs = QUICK_VECTOR_ENVS if args.quick else VECTOR_ENVS
    if min(args.steps, args.vector_steps, args.num_envs, args.repeats, *args.agents) < 1:
        parser.error("--steps, --vector-steps, --num-envs, --repeats and --agents must be positive")
    try:
        # before the first case: mpe2 is needed by every team size's comparison (VMAS and
        # stable-baselines3 are measured where installed, skipped with a note otherwise)
        require([("mpe2", MPE_PURPOSE, "[bench]")], BenchmarkError)
        rounds = []
        for k in range(args.repeats):
            if args.repeats > 1:
                print(
                    f"round {k + 1} of {args.repeats}; load {repeated.load_average()}", flush=True
                )
            rounds.append(
                measure(
                    args.agents, args.steps, args.seed, args.quick, args.num_envs, args.vector_steps
                )
            )
    except BenchmarkError as exc:
        print(f"benchmark.py: {exc}", file=sys.stderr)
        return 1
    rows = repeated.medians(rounds)
    report(rows)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.repeats > 1:
        spread = repeated.intervals(rounds)
        for row, interval in zip(rows, spread, strict=True):
            row["rounds"] = args.repeats
            row["ci95"] = interval
        report_intervals(rows)
        (args.out / "benchmark_rounds.json").write_text(json.dumps(rounds, indent=2))
    print(f"load at the end: {repeated.load_average()}")
    (args.out / "benchmark.json").write_text(json.dumps(rows, indent=2))
    return 0


def measure(
    agents: list[int],
    steps: int,
    seed: int,
    quick: bool,
    num_envs: int = VECTOR_ENVS,
    vector_steps: int = VECTOR_STEPS,
) -> list[dict[str, Any]]:
    """One row of figures per team size."""
    instances = QUICK_INSTANCES if quick else 200
    core_runs = 1 if quick else 3
    # the slower cases (mpe2, the planner) get a tenth of the steps, but at least 500
    slow_steps = max(steps // 10, min(steps, 500))
    mpe_module = mpe_spread().__name__
    rows = []
    for n in agents:
        # Memory first, before the timed runs have grown (and freed) the heap.
        memory = memory_per_instance("ours", n, instances)
        mpe_memory = memory_per_instance("mpe", n, instances)
        probe = make_ours(n)
        probe.reset(seed=seed)
        state_bytes = len(probe.core.to_bytes())
        ours = time_parallel_env(make_ours(n), steps, seed)
        config = coopsearch_env.CoopSearchConfig.from_kwargs(n_agents=n).to_core_json()
        core_steps = steps * 10
        # best of three: a single short run is at the mercy of the other core's load
        seconds = min(_core.bench_core(config, core_steps, seed) for _ in range(core_runs))
        core = core_steps / seconds
        seconds = min(
            _core.bench_core(config, core_steps, seed, observations=True) for _ in range(core_runs)
        )
        core_obs = core_steps / seconds
        mpe = time_parallel_env(make_mpe(n), slow_steps, seed)
        sb3 = time_sb3_rollout(n, num_envs, vector_steps, seed)
        vmas = time_vmas_discovery(n, num_envs, max(vector_steps // 5, 10), seed)
        vmas_rate = vmas if isinstance(vmas, float) else None
        vector = []
        for threads in VECTOR_THREADS:
            for copy in (False, True):
                rate = time_vector_env(n, num_envs, vector_steps, seed, threads, copy)
                vector.append(
                    {
                        "num_threads": threads,
                        "copy": copy,
                        "env_steps_per_s": rate,
                        "agent_steps_per_s": rate * n,
                        "speedup_vs_vmas": None if vmas_rate is None else rate / vmas_rate,
                        "speedup_vs_parallel_env": rate / ours,
                        "share_of_core_obs": rate / core_obs,
                    }
                )
        rows.append(
            {
                "n_agents": n,
                "mpe2_module": mpe_module,
                "parallel_env_steps_per_s": ours,
                "parallel_env_agent_steps_per_s": ours * n,
                "core_steps_per_s": core,
                "core_agent_steps_per_s": core * n,
                "core_obs_steps_per_s": core_obs,
                "core_obs_agent_steps_per_s": core_obs * n,
                "mpe2_simple_spread_steps_per_s": mpe,
                "speedup_vs_mpe2": ours / mpe,
                "memory_per_env_bytes": memory,
                "mpe2_memory_per_env_bytes": mpe_memory,
                "core_state_bytes": state_bytes,
                "idc_team_steps_per_s": time_planner_team(n, slow_steps, seed),
                "num_envs": num_envs,
                "vector_env": vector,
                "sb3_agent_steps_per_s": sb3,
                "vmas_discovery_steps_per_s": vmas_rate,
                "vmas_note": "measured" if vmas_rate is not None else vmas,
            }
        )
    return rows


def report(rows: list[dict[str, Any]]) -> None:
    """The rows as a table on stdout."""
    print(f"mpe2 module: {rows[0]['mpe2_module']}")
    header = (
        f"{'n':>3} {'env steps/s':>12} {'agent-steps/s':>14} {'core agent-steps/s':>19} "
        f"{'core+obs agent-steps/s':>23} {'mpe2 steps/s':>13} {'x mpe2':>7} {'MiB/env':>8} "
        f"{'mpe2 MiB/env':>13} {'state KiB':>10}"
    )
    print(header)
    for r in rows:
        print(
            f"{r['n_agents']:>3} {r['parallel_env_steps_per_s']:>12,.0f} "
            f"{r['parallel_env_agent_steps_per_s']:>14,.0f} {r['core_agent_steps_per_s']:>19,.0f} "
            f"{r['core_obs_agent_steps_per_s']:>23,.0f} "
            f"{r['mpe2_simple_spread_steps_per_s']:>13,.0f} {r['speedup_vs_mpe2']:>7.1f} "
            f"{r['memory_per_env_bytes'] / 2**20:>8.2f} "
            f"{r['mpe2_memory_per_env_bytes'] / 2**20:>13.2f} "
            f"{r['core_state_bytes'] / 2**10:>10.1f}"
        )
    print("\nEvery agent on the IDC planner (plans in parallel over the local cores):")
    for r in rows:
        steps = r["idc_team_steps_per_s"]
        print(
            f"  n = {r['n_agents']:>2}: {steps:>8,.0f} env steps/s, "
            f"{steps * r['n_agents']:>9,.0f} agent-steps/s"
        )
    print(
        f"\nBatched, {rows[0]['num_envs']} sub-environments (x VMAS: env steps/s over VMAS "
        "discovery's; x ParallelEnv: over the ParallelEnv's above; of core+obs: the share of the "
        "core's rate with observations, one environment, one thread):"
    )
    print(
        f"{'n':>3} {'case':<34} {'env steps/s':>12} {'agent-steps/s':>14} {'x VMAS':>7} "
        f"{'x ParallelEnv':>14} {'of core+obs':>12}"
    )
    for r in rows:
        n = r["n_agents"]
        for v in r["vector_env"]:
            case = f"vector_env {v['num_threads']} thread{'s' if v['num_threads'] > 1 else ''}"
            case += f", copy={v['copy']}"
            ratio = "-" if v["speedup_vs_vmas"] is None else f"{v['speedup_vs_vmas']:.1f}"
            print(
                f"{n:>3} {case:<34} {v['env_steps_per_s']:>12,.0f} "
                f"{v['agent_steps_per_s']:>14,.0f} {ratio:>7} "
                f"{v['speedup_vs_parallel_env']:>14.1f} {v['share_of_core_obs']:>12.0%}"
            )
        sb3 = r["sb3_agent_steps_per_s"]
        if sb3 is None:
            print(f"{n:>3} {'SB3 VecEnv rollout':<34} skipped: stable-baselines3 is not installed")
        else:
            print(
                f"{n:>3} {'SB3 VecEnv rollout':<34} {sb3 / n:>12,.0f} {sb3:>14,.0f} "
                f"{'':>7} {sb3 / n / r['parallel_env_steps_per_s']:>14.1f}"
            )
        vmas = r["vmas_discovery_steps_per_s"]
        if vmas is None:
            print(f"{n:>3} {'VMAS discovery (CPU)':<34} {r['vmas_note']}")
        else:
            print(
                f"{n:>3} {'VMAS discovery (CPU)':<34} {vmas:>12,.0f} {vmas * n:>14,.0f} "
                f"{1.0:>7.1f} {vmas / r['parallel_env_steps_per_s']:>14.1f}"
            )


def _figure(row: dict[str, Any], ci: dict[str, Any], key: str, fmt: str) -> str:
    return repeated.with_interval(row[key], ci[key], fmt)


def report_intervals(rows: list[dict[str, Any]]) -> None:
    """The headline figures of ``--repeats`` rows: median [95 % bootstrap interval]."""
    print(f"\nMedian of {rows[0]['rounds']} rounds [95 % bootstrap interval of the median]:")
    for r in rows:
        ci = r["ci95"]
        print(f"n = {r['n_agents']}:")
        for key, label, fmt in (
            ("parallel_env_agent_steps_per_s", "ParallelEnv agent-steps/s", ",.0f"),
            ("core_agent_steps_per_s", "core alone agent-steps/s", ",.0f"),
            ("core_obs_agent_steps_per_s", "core with observations agent-steps/s", ",.0f"),
            ("mpe2_simple_spread_steps_per_s", "mpe2 simple_spread steps/s", ",.0f"),
            ("speedup_vs_mpe2", "ParallelEnv x mpe2", ".1f"),
            ("idc_team_steps_per_s", "every agent on IDC, env steps/s", ",.0f"),
            ("vmas_discovery_steps_per_s", "VMAS discovery env steps/s", ",.0f"),
            ("sb3_agent_steps_per_s", "SB3 adapter rollout agent-steps/s", ",.0f"),
        ):
            if r[key] is not None:
                print(f"  {label:<42} {repeated.with_interval(r[key], ci[key], fmt)}")
        for v, v_ci in zip(r["vector_env"], ci["vector_env"], strict=True):
            case = f"vector env {v['num_threads']} thread(s), copy={v['copy']}"
            line = f"  {case:<42} {_figure(v, v_ci, 'env_steps_per_s', ',.0f')} env-steps/s"
            line += f", of core+obs {_figure(v, v_ci, 'share_of_core_obs', '.0%')}"
            if v["speedup_vs_vmas"] is not None:
                line += f", x VMAS {_figure(v, v_ci, 'speedup_vs_vmas', '.1f')}"
            print(line)


if __name__ == "__main__":
    sys.exit(main())
