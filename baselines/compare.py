"""The paper's experiments: every policy on every (n_agents, sigma) setting, many seeded trials.

Usage::

    python baselines/compare.py [--policies idc idc-paper random ...] [--agents 6 8 10]
        [--sigma 0 2 4] [--trials 500] [--steps 400] [--seed 0] [--set key=value ...]
        [--sweep field=v1,v2,... ...] [--preset default] [--out results/compare]
        [--workers N] [--backend local|ray] [--ray-address ADDRESS] [--quick] [--record K]
    python baselines/compare.py --plot-only --out results/compare

Each trial is one episode of ``--steps`` steps of the coopsearch ParallelEnv with every agent
on one policy. The config is the paper's; ``--preset`` and ``--set`` change it (``--set
map_sharing=perceived``, ``--set tau=5``, ``--set 'grid=[10,5]'``: values are JSON when they
parse, else strings). A trial's seed depends only on ``(--seed, n_agents, sigma, trial)``:
every policy meets the same worlds (targets, starts, noise), and the results do not depend on
the number of workers or the backend.

``--sweep FIELD=V1,V2,...`` (a sensitivity study) runs every setting once per value of a config
field, e.g. ``--sweep tau=1,5,10,20``; the values are parsed like ``--set`` (JSON when they
parse; commas inside ``[...]``, ``{...}`` or quotes do not split: ``--sweep
'grid=[10,5],[20,10]'``). Several ``--sweep`` options run every combination of their values.
The swept values are one more setting axis beside ``(n_agents, sigma)``: ``trials.csv`` has a
column per swept field, the summary a result per policy, setting and swept values, and the
trial seeds do not depend on them, so every value meets the same worlds. The figures then
also show M'[eta] against each swept field (``sensitivity_<field>.png`` and ``.md``, see
``study_figures.py``). A field with an option of its own (``n_agents``, ``sigma``,
``max_steps``, ``max_cycles``, ``preset``), a field also given with ``--set``, an unknown field
or a value the config refuses is an error before any trial runs. The swept fields are part of
a study's identity: its folder resumes (and takes more values) only with the same fields.

Trials run in parallel (``--backend local``: worker processes; ``ray``: Ray tasks, on the
cluster at ``--ray-address`` or on a local Ray) and are appended to ``trials.csv`` as they
finish, so an interrupted study resumes where it stopped when the same command is run again.
At the end it writes ``summary.json`` and ``summary.md`` (mean and 95% CI of every metric per
policy and setting), prints the summary table and draws the figures into ``<out>/figures``;
the time-series figures are drawn while the trials run, each as soon as the trials it shows
are done (in each round of trials those run first, then the dearest first, so that the
workers finish together). The files are described in ``study_results.py``; the figures in
``study_figures.py``. An
interruption (Ctrl-C in any stage, ``kill`` during the trials) prints one line and exits with
status 130.

``--quick`` is a small version of the whole study (every policy and setting, 10 trials of 300
steps: 630 episodes with the seven default policies), written to ``results/compare-quick``
unless ``--out`` says otherwise.

``--record K`` also records the first K trials of each policy and setting as animated GIFs,
``<out>/recordings/<policy>_n<n>_s<sigma>_t<trial>.gif`` (``record.py``; the same seeds, so
each is exactly the episode of its row in ``trials.csv``); recordings already there are kept.

Policies (default: the first seven): ``idc``, ``idc-paper``, ``random``, ``lawnmower``,
``greedy``, ``learned``, ``learned-hybrid``, an ``.npz`` actor, a ``module:attr`` callable
``(env, seed=...) -> policy`` or a ``.py`` file defining ``make_policy(env, seed)`` (see
``coopsearch_env.policies.make_policy``). The built-in and learned policies play a chunk of
trials without a Python step loop (``coopsearch_env.rollout``); the others step the
ParallelEnv. A policy name's env gets the config fields the name needs
(``coopsearch_env.policies.policy_config``: ``idc-paper`` runs on
``planner_variant="paper"``, ``idc`` on ``"tuned"``), so both run side by side on the same
worlds; ``--set`` or ``--sweep`` giving such a field another value is an error. On a Ray
cluster every node needs coopsearch_env (and any policy module) installed.

Needs the ``[experiments]`` extra (``pip install "coopsearch-env[experiments]"``: matplotlib
for the figures, Pillow for ``--record``, tqdm for the progress bar, which is left out
without it) and ``[ray]`` for ``--backend ray``; a missing one is one ``error:`` line before
any trial runs.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Generator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import coopsearch_env
from coopsearch_env import rollout
from coopsearch_env.config import CoopSearchConfig
from coopsearch_env.policies import POLICIES, make_policy, policy_config

BASELINES = Path(__file__).resolve().parent
if str(BASELINES) not in sys.path:  # the sibling modules, also when imported from elsewhere
    sys.path.insert(0, str(BASELINES))

import script_options as options  # noqa: E402
import study_results as results  # noqa: E402
from script_options import config_overrides, require  # noqa: E402

#: The study's policies unless ``--policies`` says otherwise: every named policy of the package
#: (``coopsearch_env.policies.POLICIES``): both IDC variants, the paper's random search, the
#: classical references and the shipped learned policies.
DEFAULT_POLICIES = tuple(POLICIES)
#: What ``--quick`` changes (unless given explicitly).
QUICK = {"trials": 10, "steps": 300, "out": Path("results/compare-quick")}
#: Time-series points kept per trial at most (longer episodes are strided).
SERIES_POINTS = 200
#: How ``--record`` draws its GIFs (``record.py`` options): small, a frame every 4 steps.
RECORD_OPTIONS: dict[str, Any] = {"stride": 4, "size": 360, "fps": 10.0}
#: What an interruption (Ctrl-C or ``kill``) prints, with exit status 130, in every stage.
INTERRUPTED = "interrupted: finished trials are saved; run the same command to resume"
#: The most trials in one chunk of work (fewer when that leaves under 20 chunks per worker).
CHUNK_TRIALS = 25
#: Rough CPU microseconds per agent and step of each named policy (measured on one core of
#: the 2-core machine, 400-step episodes), to hand out the work longest first so that the
#: workers finish together; a policy not listed counts as the dearest. Only the order of
#: the work depends on them, never a result.
COST = {
    "idc": 13.0,
    "idc-paper": 16.0,
    "random": 2.0,
    "lawnmower": 2.0,
    "greedy": 8.0,
    "learned": 15.0,
    "learned-hybrid": 16.0,
}
#: Config fields the runner sets itself, from its own options.
RESERVED = {
    "n_agents": "--agents",
    "sigma": "--sigma",
    "max_steps": "--steps",
    "max_cycles": "--steps",
    "preset": "--preset",
}


#: The swept fields and their values (CSV texts, ``study_results.sweep_cell``), in order.
Sweep = tuple[tuple[str, tuple[str, ...]], ...]
Point = results.Point

#: A chunk of trials for a worker (see :func:`run_chunk`), and one trial's result
#: (``{"row": CSV row, "series": time series}``).
Task = dict[str, Any]
Result = dict[str, Any]


class StudyError(Exception):
    """Bad input or a failed trial: reported as one ``error: ...`` line."""


@dataclass(frozen=True)
class Study:
    """What to run."""

    policies: tuple[str, ...]
    agents: tuple[int, ...]
    sigmas: tuple[float, ...]
    trials: int
    steps: int
    seed: int
    preset: str
    overrides: dict[str, Any] = field(default_factory=dict)
    out: Path = Path("results/compare")
    sweep: Sweep = ()

    @property
    def sweep_fields(self) -> list[str]:
        return [name for name, _ in self.sweep]

    @property
    def settings(self) -> list[tuple[int, float, Point]]:
        """Every (n_agents, sigma, sweep point); the point is ``()`` without ``--sweep``."""
        points = results.sweep_points(self.sweep)
        return [(n, s, p) for n in self.agents for s in self.sigmas for p in points]

    def config(self, n_agents: int, sigma: float, point: Point = ()) -> dict[str, Any]:
        """The env keywords of one setting."""
        return {
            **self.overrides,
            **results.point_values(point),
            "preset": self.preset,
            "n_agents": n_agents,
            "sigma": sigma,
            "max_steps": self.steps,
        }

    def env_config(
        self, label: str, n_agents: int, sigma: float, point: Point = ()
    ) -> dict[str, Any]:
        """The env keywords of one policy on one setting: the setting's, and the fields the
        policy name needs (``idc-paper``: ``planner_variant="paper"``, see
        ``coopsearch_env.policies.policy_config``)."""
        return {**self.config(n_agents, sigma, point), **policy_config(label)}

    def identity(self) -> dict[str, Any]:
        """What defines the worlds: a rerun into the same folder must agree on it (and on the
        swept fields, :meth:`sweep_fields`)."""
        return {
            "seed": self.seed,
            "steps": self.steps,
            "preset": self.preset,
            "overrides": self.overrides,
        }

    @property
    def stride(self) -> int:
        return max(1, math.ceil(self.steps / SERIES_POINTS))


def trial_seed(seed: int, n_agents: int, sigma: float, trial: int) -> int:
    """The env (and policy) seed of one trial: a function of these four values only."""
    entropy = (int(seed), int(n_agents), round(float(sigma) * 1000), int(trial))
    low, high = np.random.SeedSequence(entropy).generate_state(2, dtype=np.uint32)
    return int(low) | (int(high) << 32)


# ------------------------------------------------------------------------------- the worker
_ENVS: dict[str, Any] = {}


def run_chunk(task: Task) -> list[Result]:
    """Run some trials of one policy on one setting; returns a CSV row and series each.

    ``task``: ``config`` (env keywords), ``policy`` (label), ``factory`` (what
    ``make_policy`` builds), ``trials`` (``[(trial, seed), ...]``), ``stride``, ``point``
    (the sweep point, ``[[field, CSV text], ...]``; its values are in ``config`` already),
    optionally ``shield`` (a learned policy's safety filter, on unless ``False``).

    Built-in and learned policies play the chunk's episodes without a Python step loop
    (:mod:`coopsearch_env.rollout`: in the Rust core, or side by side in the vector env), with
    exactly the results of stepping the ParallelEnv; any other policy steps the ParallelEnv.
    A batched trial's ``seconds`` is the chunk's wall time shared out evenly.
    """
    key = json.dumps(task["config"], sort_keys=True)
    if key not in _ENVS:
        _ENVS[key] = coopsearch_env.parallel_env(**task["config"])
    env = _ENVS[key]
    stride = int(task["stride"])
    point = [list(pair) for pair in task.get("point", ())]
    swept = {name: results.sweep_value(text) for name, text in point}
    out = []
    shield = bool(task.get("shield", True))
    for trial, seed, metrics, raw, seconds in _episodes(
        env, task["factory"], task["trials"], shield
    ):
        series = {name: raw[name][stride - 1 :: stride] for name in results.SERIES_NAMES}
        series.update({name: raw[name] for name in results.CELL_NAMES})
        series.update(time=raw["time"][stride - 1 :: stride], grid=env.config.grid, stride=stride)
        row = {
            "policy": task["policy"],
            "n_agents": env.config.n_agents,
            "sigma": env.config.sigma,
            **swept,
            "trial": trial,
            "seed": seed,
            **metrics,
            results.SECONDS: seconds,
        }
        out.append(
            {"row": row, "series": series, "point": point}
            if point
            else {"row": row, "series": series}
        )
    return out


def _episodes(
    env: Any, factory: str, trials: Sequence[tuple[int, int]], shield: bool = True
) -> Generator[tuple[int, int, dict[str, float], Any, float], None, None]:
    """``(trial, seed, metrics, time series, seconds)`` of each trial, played by ``factory``
    (a learned one through its safety filter unless ``shield`` is False)."""
    if rollout.batched(factory):
        start = time.perf_counter()
        seeds = [seed for _, seed in trials]
        episodes = rollout.run_episodes(env.config, factory, seeds, shield=shield)
        seconds = (time.perf_counter() - start) / max(1, len(trials))
        for (trial, seed), episode in zip(trials, episodes, strict=True):
            yield trial, seed, episode.metrics, episode.series, seconds
        return
    for trial, seed in trials:
        start = time.perf_counter()
        policy = make_policy(factory, env, seed)
        observations, _ = env.reset(seed=seed)
        policy.reset(seed)
        while env.agents:
            observations, *_ = env.step(policy(observations))
        seconds = time.perf_counter() - start
        metrics = {k: float(v) for k, v in env.core.metrics().items()}
        yield trial, seed, metrics, env.core.time_series(), seconds


# ------------------------------------------------------------------------------- the CLI
def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = options.script_parser("compare.py", __doc__, StudyError)
    add = parser.add_argument
    add(
        "--policies",
        nargs="+",
        default=list(DEFAULT_POLICIES),
        help=options.policy_help(" (default: all the built-in and shipped ones)"),
    )
    options.add_agents(parser, [6, 8, 10])
    options.add_sigmas(parser, [0.0, 2.0, 4.0])
    options.add_trials(parser, None, "trials per policy and setting (500)")
    options.add_steps(parser)
    options.add_seed(parser, 0, "base seed of the study, an int in [0, 2**64 - 1]")
    options.add_overrides(
        parser, "config override, the value parsed as JSON when it parses (repeatable)"
    )
    add(
        "--sweep",
        action="append",
        default=[],
        metavar="FIELD=V1,V2,...",
        help="run every setting once per value of a config field, each value parsed like "
        "--set (repeatable: every combination); adds sensitivity figures",
    )
    add("--preset", default="default", help="scenario preset (default, obstacles)")
    options.add_out(parser, None, "output folder (results/compare)")
    options.add_workers(parser, os.cpu_count() or 1, "parallel workers (all cores)")
    add("--backend", choices=["local", "ray"], default="local")
    add("--ray-address", default=None, help="Ray cluster to join (default: a local Ray)")
    add("--quick", action="store_true", help="10 trials of 300 steps of the whole study")
    add("--plot-only", action="store_true", help="only summarise and plot what --out holds")
    add(
        "--record",
        type=int,
        default=0,
        metavar="K",
        help="also record the first K trials of each policy and setting as GIFs into "
        "<out>/recordings (0)",
    )
    args = parser.parse_args(argv)
    defaults = {"trials": 500, "steps": 400, "out": Path("results/compare")}
    options.fill_defaults(args, defaults, QUICK if args.quick else {})
    return args


def study_from_args(args: argparse.Namespace) -> Study:
    options.require_at_least_one(args, ("trials", "steps", "workers"), StudyError)
    if args.seed < 0:
        raise StudyError(f"--seed must be >= 0, got {args.seed}")
    if args.record < 0:
        raise StudyError(f"--record must be >= 0, got {args.record}")
    overrides = config_overrides(args.set, "--set", RESERVED, StudyError)
    agents = tuple(dict.fromkeys(args.agents))
    sigmas = tuple(dict.fromkeys(float(s) for s in args.sigma))
    sweep = parse_sweep(args.sweep, overrides, args.preset, agents[0], sigmas[0])
    return Study(
        policies=tuple(dict.fromkeys(args.policies)),
        agents=agents,
        sigmas=sigmas,
        trials=args.trials,
        steps=args.steps,
        seed=args.seed,
        preset=args.preset,
        overrides=overrides,
        out=args.out,
        sweep=sweep,
    )


def split_values(text: str) -> list[str]:
    """``V1,V2,...`` split at the commas outside ``[...]``, ``{...}`` and double quotes."""
    items, depth, start, quoted, escaped = [], 0, 0, False, False
    for k, char in enumerate(text):
        if quoted:
            if escaped:
                escaped = False
            elif char == "\\":
                escaped = True
            elif char == '"':
                quoted = False
        elif char == '"':
            quoted = True
        elif char in "[{":
            depth += 1
        elif char in "]}":
            depth = max(0, depth - 1)
        elif char == "," and depth == 0:
            items.append(text[start:k])
            start = k + 1
    items.append(text[start:])
    return [item.strip() for item in items]


def parse_sweep(
    items: Sequence[str], overrides: dict[str, Any], preset: str, n_agents: int, sigma: float
) -> Sweep:
    """The ``--sweep`` options as (field, CSV texts of the values), each value checked and
    normalised by the config (``1`` and ``1.0`` are one value of ``tau``), in the context of
    the study's first setting."""
    sweep: dict[str, tuple[str, ...]] = {}
    base = {**overrides, "preset": preset, "n_agents": n_agents, "sigma": sigma}
    try:
        CoopSearchConfig.from_kwargs(**base)
        checkable = True
    except (ValueError, TypeError):  # the study's own config is bad: validate() says so
        checkable = False
    for item in items:
        name, eq, text = item.partition("=")
        name = name.strip()
        if not eq or not name:
            raise StudyError(f"--sweep {item!r}: expected FIELD=V1,V2,...")
        pieces = split_values(text)
        if any(not piece for piece in pieces):
            raise StudyError(f"--sweep {item!r}: empty value; expected FIELD=V1,V2,...")
        values = [
            config_overrides([f"{name}={piece}"], "--sweep", RESERVED, StudyError)[name]
            for piece in pieces
        ]
        if name in sweep:
            raise StudyError(f"--sweep {name} given twice; list its values in one --sweep")
        if name in overrides:
            raise StudyError(f"--sweep {name}: also given with --set; give one of them")
        texts = []
        for piece, value in zip(pieces, values, strict=True):
            if checkable:
                try:
                    config = CoopSearchConfig.from_kwargs(**{**base, name: value})
                except (ValueError, TypeError) as exc:
                    raise StudyError(f"--sweep {name}={piece}: {exc}") from None
                value = config.to_dict().get(name, value)
            texts.append(results.sweep_cell(value))
        sweep[name] = tuple(dict.fromkeys(texts))
    return tuple(sweep.items())


def policy_factory(label: str) -> str:
    """What workers pass to ``make_policy``: a file as an absolute path, else the label."""
    path = Path(label)
    if label.endswith(".py") or path.is_file():
        return str(path.resolve())
    return label


def check_policy_fields(study: Study) -> None:
    """A field a policy name fixes (``idc-paper``: ``planner_variant``) must not be given
    otherwise by ``--set`` or ``--sweep``: the policy would not run on it."""
    swept = dict(study.sweep)
    for label in study.policies:
        for name, value in policy_config(label).items():
            given = [("--set", study.overrides[name])] if name in study.overrides else []
            given += [("--sweep", results.sweep_value(t)) for t in swept.get(name, ())]
            for option, other in given:
                if other != value:
                    raise StudyError(
                        f"policy {label!r} runs with {name}={value!r}, but {option} gives "
                        f"{name}={other!r}; the policy name chooses it, drop {option} {name}"
                    )


def validate(study: Study) -> list[str]:
    """Build each env of every setting and every policy on it; returns the metric names."""
    check_policy_fields(study)
    metrics: list[str] = []
    for n, sigma, point in study.settings:
        where = ", ".join(
            filter(None, [f"n_agents={n}", f"sigma={sigma:g}", results.point_label(point)])
        )
        envs: dict[str, Any] = {}
        for label in study.policies:
            config = study.env_config(label, n, sigma, point)
            key = json.dumps(config, sort_keys=True)
            if key not in envs:
                try:
                    envs[key] = coopsearch_env.parallel_env(**config)
                except (ValueError, TypeError) as exc:
                    raise StudyError(f"setting {where}: {exc}") from None
            env = envs[key]
            try:
                make_policy(policy_factory(label), env, 0)
            except (ValueError, TypeError) as exc:
                if str(exc).startswith("unknown policy"):  # a bad name, whatever the setting
                    raise StudyError(str(exc)) from None
                raise StudyError(f"policy {label!r} ({where}): {exc}") from None
        if not metrics:
            env.reset(seed=0)
            metrics = list(env.core.metrics())
    return metrics


def prepare_out(study: Study) -> None:
    """Create the output folder, check it is writable and agrees with a previous run."""
    out = study.out
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out, prefix=".write-test-"):
            pass
    except OSError as exc:
        raise StudyError(f"cannot write to --out {str(out)!r}: {exc.strerror or exc}") from None
    study_file = out / "study.json"
    record: dict[str, Any] = {
        **study.identity(),
        "policies": list(study.policies),
        "agents": list(study.agents),
        "sigma": list(study.sigmas),
        "trials": study.trials,
        "version": coopsearch_env.__version__,
    }
    sweep = {name: [results.sweep_value(t) for t in texts] for name, texts in study.sweep}
    if sweep:  # only in a sweep: a study without one writes what it always wrote
        record["sweep"] = sweep
    before: dict[str, Any] = {}
    if study_file.exists():
        try:
            before = json.loads(study_file.read_text())
        except (OSError, json.JSONDecodeError):
            before = {}
    if before:
        for key, value in study.identity().items():
            if key in before and before[key] != value:
                raise StudyError(
                    f"{out} holds a study with {key}={before[key]!r}, not {value!r}; use "
                    "another --out, or the same settings to resume it"
                )
        swept_before = list(before.get("sweep") or {})
        if swept_before != study.sweep_fields:
            raise StudyError(
                f"{out} holds a study swept over {_fields(swept_before)}, not "
                f"{_fields(study.sweep_fields)}; use another --out, or the same --sweep fields "
                "to resume it"
            )
        for key in ("policies", "agents", "sigma"):  # remember everything ever run here
            record[key] = list(dict.fromkeys([*before.get(key, []), *record[key]]))
        for name, values in sweep.items():
            known = [*before["sweep"][name], *values]
            texts = dict.fromkeys(results.sweep_cell(v) for v in known)
            record["sweep"][name] = [results.sweep_value(t) for t in texts]
        record["trials"] = max(study.trials, int(before.get("trials", 0)))
    results.write_json(study_file, record)


def _fields(names: Sequence[str]) -> str:
    return " x ".join(names) if names else "no field (no --sweep)"


def pending_tasks(study: Study, done: set[results.TrialKey], workers: int) -> list[Task]:
    """The trials still to run, in chunks of one policy and setting, round-robin over settings
    so that an interrupted study has results everywhere.

    Within a round (the chunks that start at the same trial) the chunks whose series the
    figures read come first, so that the figures are drawn while the others run
    (``study_figures.EarlyFigures``), each part longest first (:func:`chunk_cost`), so that
    the workers finish together. The order changes no result: a trial's seed is its own.
    """
    import study_figures

    todo: dict[tuple[str, int, float, Point], list[tuple[int, int]]] = {}
    settings = study.settings
    seeds: dict[tuple[int, float, int], int] = {}  # one per world: the policies share it
    for trial in range(study.trials):
        for n, sigma, point in settings:
            for label in study.policies:
                if results.trial_key(label, n, sigma, trial, point) not in done:
                    # not the point: every swept value meets the same worlds
                    world = (n, sigma, trial)
                    if world not in seeds:
                        seeds[world] = trial_seed(study.seed, n, sigma, trial)
                    todo.setdefault((label, n, sigma, point), []).append((trial, seeds[world]))
    total = sum(len(v) for v in todo.values())
    # 20 chunks per worker at least, for the balance at the end; at most 25 trials: each chunk
    # costs ~10 ms of its own (the worker's setup, the part file and rows written here)
    size = max(1, min(CHUNK_TRIALS, math.ceil(total / (workers * 20))))
    chunks: list[Task] = []
    for (label, n, sigma, point), trials in todo.items():
        for k in range(0, len(trials), size):
            chunks.append(
                {
                    "config": study.env_config(label, n, sigma, point),
                    "policy": label,
                    "factory": policy_factory(label),
                    "trials": trials[k : k + size],
                    "stride": study.stride,
                    "point": [list(pair) for pair in point],
                }
            )
    read: set[results.Group] = set()
    for point in results.sweep_points(study.sweep):
        groups = [(p, n, s) for n, s, q in study.settings if q == point for p in study.policies]
        for name, _, _ in study_figures.SERIES_FIGURES:
            read |= {(*g, point) for g in study_figures.figure_inputs(name, groups)}
    chunks.sort(key=lambda c: (c["trials"][0][0], task_group(c) not in read, -chunk_cost(c)))
    return chunks


def task_group(task: Task) -> results.Group:
    """The (policy, n_agents, sigma, sweep point) of a chunk, as the series store keys it."""
    point = tuple(tuple(pair) for pair in task.get("point", ()))
    config = task["config"]
    return (str(task["policy"]), int(config["n_agents"]), float(config["sigma"]), point)


def result_group(item: Result) -> results.Group:
    """The (policy, n_agents, sigma, sweep point) of a trial's result (:func:`run_chunk`)."""
    row = item["row"]
    point = tuple(tuple(pair) for pair in item.get("point", ()))
    return (str(row["policy"]), int(row["n_agents"]), float(row["sigma"]), point)


def chunk_cost(task: Task) -> float:
    """A rough CPU cost of a chunk (:data:`COST`), only to order the work."""
    config = task["config"]
    per_step = COST.get(task["policy"], max(COST.values()))
    return per_step * config["n_agents"] * config["max_steps"] * len(task["trials"])


# ------------------------------------------------------------------------------- backends
def _one_core_per_worker() -> None:
    # before the first step creates the core's thread pool: the planner of a worker's env
    # would otherwise use every core, and the workers would fight over them
    os.environ["RAYON_NUM_THREADS"] = "1"


def run_local(tasks: list[Task], workers: int) -> Generator[list[Result], None, None]:
    """Chunk results as they finish, from worker processes (or this process for one worker:
    then its own ``RAYON_NUM_THREADS`` applies). The workers start at once, before the
    first result is asked for: they import while the caller gets ready; ``close()`` the
    generator to stop them."""
    chunks = _local_chunks(tasks, workers)
    next(chunks)  # runs up to the workers' start
    return chunks


def _local_chunks(tasks: list[Task], workers: int) -> Generator[list[Result], None, None]:
    if workers == 1 or len(tasks) <= 1:
        yield []  # nothing to start
        for task in tasks:
            yield run_chunk(task)
        return
    import concurrent.futures as cf
    import multiprocessing

    context = multiprocessing.get_context("spawn")  # no forked Rust thread pools
    pool = cf.ProcessPoolExecutor(
        max_workers=workers, mp_context=context, initializer=_one_core_per_worker
    )
    try:
        futures = [pool.submit(run_chunk, task) for task in tasks]
        yield []  # started
        for future in cf.as_completed(futures):
            yield future.result()
    finally:  # on an interruption: drop the queued chunks, wait for the running ones
        pool.shutdown(wait=True, cancel_futures=True)


def run_ray(
    tasks: list[Task], workers: int, address: str | None
) -> Generator[list[Result], None, None]:
    """Chunk results as they finish, from Ray tasks.

    The workers get this folder's runner modules as their Ray ``working_dir`` (a copy of just
    those files): by default Ray would put the driver's current folder on their path, and a
    run from the repository root would then import the source tree of coopsearch_env, which
    has no compiled core, instead of the installed package.
    """
    require([("ray", "--backend ray", "[ray]")], StudyError)
    import ray

    started = not ray.is_initialized()
    code = tempfile.TemporaryDirectory(prefix="coopsearch-ray-")
    try:
        if started:
            for name in ("compare.py", "study_results.py", "script_options.py"):
                shutil.copy(BASELINES / name, code.name)
            runtime_env = {"working_dir": code.name, "env_vars": {"RAYON_NUM_THREADS": "1"}}
            settings: dict[str, Any] = {"runtime_env": runtime_env, "log_to_driver": False}
            if address:
                ray.init(address=address, **settings)
            else:
                ray.init(num_cpus=workers, include_dashboard=False, **settings)
        remote = ray.remote(num_cpus=1, max_retries=0)(run_chunk)
        pending = [remote.remote(task) for task in tasks]
        try:
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                yield ray.get(ready[0])
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)
    finally:
        if started:
            ray.shutdown()
        code.cleanup()


# ------------------------------------------------------------------------------- the study
def check_dependencies(backend: str | None = None) -> None:
    """Import what the study will need before any trial runs: matplotlib for the figures,
    and ray for ``--backend ray`` (``backend=None``: the figures alone, ``--plot-only``).
    tqdm is a nicety: without it the study runs without a progress bar."""
    needs = [("matplotlib", "the figures", "[experiments]")]
    if backend == "ray":
        needs.append(("ray", "--backend ray", "[ray]"))
    require(needs, StudyError)


def run_study(
    study: Study, workers: int, backend: str, address: str | None, record: int = 0
) -> int:
    check_dependencies(backend)
    metrics = validate(study)
    recorder = _recorder() if record else None
    prepare_out(study)
    csv_path = study.out / "trials.csv"
    try:
        table = results.TrialCsv(csv_path, metrics, study.sweep_fields)
    except (ValueError, OSError) as exc:
        raise StudyError(str(exc)) from None
    store = results.SeriesStore(study.out / "series")
    rows = results.read_rows(csv_path)
    done = set()
    for row in rows:
        key = (row["policy"], row["n_agents"], row["sigma"])
        point = results.row_point(row, study.sweep_fields)
        if row["trial"] in store.load(*key, point):  # only trials with a row and a series
            done.add(results.trial_key(*key, row["trial"], point))
    tasks = pending_tasks(study, done, workers)
    total = sum(len(t["trials"]) for t in tasks)
    where = f"{workers} local worker{'s' * (workers > 1)}" if backend == "local" else "Ray"
    planned = len(study.policies) * len(study.settings) * study.trials
    print(
        f"{_count(study.policies, 'policy', 'policies')} x "
        f"{_count(study.settings, 'setting')} x {_count(range(study.trials), 'trial')} of "
        f"{study.steps} steps: {total} to run on {where}, {planned - total} already done",
        flush=True,
    )
    started = time.perf_counter()
    main_thread = threading.current_thread() is threading.main_thread()
    if main_thread:
        previous = signal.signal(signal.SIGTERM, _interrupt)  # `kill` saves like Ctrl-C
    chunks = run_local(tasks, workers) if backend == "local" else run_ray(tasks, workers, address)
    try:
        figures = early_figures(study, store, tasks)
        with options.progress_bar(total, "trial") as bar:
            figures = _draw_ready(figures)
            for chunk in chunks:
                store.add_chunk(chunk)  # series first: a row in the CSV means "finished"
                for item in chunk:
                    table.append(item["row"])
                bar.update(len(chunk))
                if chunk and figures is not None:
                    group = result_group(chunk[0])
                    if group not in figures.pending:  # not as planned: all at the end
                        figures = None
                    elif figures.finished(group, len(chunk)):
                        store.consolidate([group])  # now rather than all at the end
                        figures = _draw_ready(figures)
    except KeyboardInterrupt:
        print(INTERRUPTED, file=sys.stderr)
        return 130
    except StudyError:
        raise
    except Exception as exc:
        raise StudyError(
            f"a trial failed ({type(exc).__name__}: {exc}); finished trials are "
            "saved, rerun to resume"
        ) from None
    finally:
        chunks.close()  # stops the workers (waits for the chunks they are running)
        store.consolidate()
        table.close()
        if main_thread:
            signal.signal(signal.SIGTERM, previous)
    if total:
        print(f"ran {total} trials in {time.perf_counter() - started:.1f} s", flush=True)
    if recorder is not None:
        try:
            record_trials(study, record, recorder, progress=True)
        except KeyboardInterrupt:
            print("interrupted: finished recordings are kept", file=sys.stderr)
            return 130
    report(study.out, figures.drawn if figures is not None else None)
    return 0


def early_figures(study: Study, store: results.SeriesStore, tasks: Sequence[Task]) -> Any:
    """The ``study_figures.EarlyFigures`` of a study about to run ``tasks``: the figures of
    the groups stored in its folder and of those the tasks add."""
    import study_figures

    pending: dict[results.Group, int] = {}
    for task in tasks:
        group = task_group(task)
        pending[group] = pending.get(group, 0) + len(task["trials"])
    stored = results.SeriesStore(study.out / "series").groups()  # as the report will see them
    return study_figures.EarlyFigures(study.out / "figures", store, stored, pending)


def _draw_ready(figures: Any) -> Any:
    """Draw the figures that are ready; ``None`` (no more early figures) after a failure,
    which the report at the end then meets again, where it always showed."""
    try:
        figures.draw_ready()
    except Exception:
        return None
    return figures


def _recorder() -> Any:
    """``record.py`` as a module, its writers checked (before any trial runs)."""
    import record as recorder

    try:
        recorder.check_dependencies([Path("check.gif")])
    except recorder.RecordError as exc:
        raise StudyError(f"--record: {exc}") from None
    return recorder


def recording_path(
    study: Study, label: str, n_agents: int, sigma: float, trial: int, point: Point = ()
) -> Path:
    """Where ``--record`` puts one trial's GIF."""
    import record as recorder

    swept = f"_{results.point_slug(point)}" if point else ""
    name = f"{recorder.slug(label)}_n{n_agents}_s{sigma:g}{swept}_t{trial}.gif"
    return study.out / "recordings" / name


def record_trials(study: Study, k: int, recorder: Any, progress: bool = False) -> list[Path]:
    """Record the first ``k`` trials of each policy and setting (the seeds of the study, so
    each GIF is the episode of its row); files already there are kept, and ``progress``
    shows a bar. Returns the paths written."""
    jobs = [
        (label, n, sigma, trial, point)
        for trial in range(min(k, study.trials))
        for n, sigma, point in study.settings
        for label in study.policies
    ]
    todo = [job for job in jobs if not recording_path(study, *job).exists()]
    written = []
    with options.progress_bar(len(todo), "gif", enabled=progress) as bar:
        for label, n, sigma, trial, point in todo:
            path = recording_path(study, label, n, sigma, trial, point)
            try:
                recorder.record(
                    [policy_factory(label)],
                    study.config(n, sigma, point),
                    trial_seed(study.seed, n, sigma, trial),
                    path,
                    progress=False,
                    **RECORD_OPTIONS,
                )
            except recorder.RecordError as exc:
                raise StudyError(f"--record {path.name}: {exc}") from None
            written.append(path)
            bar.update(1)
    if jobs:
        print(
            f"recorded {len(written)} trials into {study.out / 'recordings'}"
            f" ({len(jobs) - len(written)} already there)",
            flush=True,
        )
    return written


def _count(items: Sequence[Any], one: str, many: str | None = None) -> str:
    return f"{len(items)} {one if len(items) == 1 else (many or one + 's')}"


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def report(out: Path, drawn: dict[Path, Path | str] | None = None) -> None:
    """Write summary.json, summary.md and the figures; print the tables. ``drawn``: the
    series figures already drawn while the trials ran (``study_figures.EarlyFigures``)."""
    import study_figures

    csv_path = out / "trials.csv"
    rows = results.read_rows(csv_path)
    if not rows:
        raise StudyError(f"{out} holds no finished trials (no rows in {csv_path})")
    header = results.read_header(csv_path)
    fields = results.sweep_columns(header)
    skip = {*results.KEY_COLUMNS, *fields, results.SECONDS}
    metrics = [c for c in header if c not in skip]
    try:
        study = json.loads((out / "study.json").read_text())
    except (OSError, json.JSONDecodeError):
        study = {}
    known = study.get("sweep") if isinstance(study.get("sweep"), dict) else {}
    sweep = {name: list(known.get(name, ())) for name in fields}  # the study's value order
    summary = results.summarise(rows, metrics, study.get("policies", ()), fields, sweep)
    results.write_json(
        out / "summary.json",
        {"study": study, "confidence": 0.95, "metrics": metrics, "results": summary},
    )
    table = results.summary_table(summary)
    (out / "summary.md").write_text(table + "\n")
    print("\nmean ± 95% CI over trials:\n" + table)
    store = results.SeriesStore(out / "series")
    order = study.get("policies", ())
    written, skipped = study_figures.make_figures(out / "figures", rows, store, order, sweep, drawn)
    collisions = (out / "figures" / "collisions.md").read_text()
    print("\nmean agent-agent collisions per trial:\n" + collisions)
    for name in fields:
        print("\n" + (out / "figures" / f"sensitivity_{name}.md").read_text().rstrip())
    for line in skipped:
        print(f"skipped figure: {line}")
    print(
        f"wrote {out / 'summary.json'}, {out / 'summary.md'} and {len(written)} figures in "
        f"{out / 'figures'}"
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status (2 for bad input, with one ``error:`` line; 130
    when interrupted, with one line, in any stage: the trials, the recordings, the summary
    and figures)."""
    try:
        args = parse_args(argv)
        if args.plot_only:
            if args.record:
                raise StudyError("--record runs episodes; it does not go with --plot-only")
            if not (args.out / "trials.csv").exists():
                raise StudyError(f"--plot-only: {args.out / 'trials.csv'} does not exist")
            check_dependencies()
            report(args.out)
            return 0
        study = study_from_args(args)
        return run_study(study, args.workers, args.backend, args.ray_address, args.record)
    except StudyError as exc:
        return options.report_error(exc)
    except KeyboardInterrupt:  # the summary and figures, or a second Ctrl-C while saving
        print(INTERRUPTED, file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
