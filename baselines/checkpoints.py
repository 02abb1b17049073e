"""The run folder of ``baselines/train.py``: its checkpoints, resume and the exported actors.

A run's folder holds ``run.json`` (the options that define the run and its command, compared
on ``--resume``), ``checkpoints/step_<step>/`` (the learner's files, the exported
``policy.npz`` and ``state.pkl``: the :class:`RunState` and the random states) with the pointer
``checkpoints/latest`` written last, so that a checkpoint is either whole or not read;
``best.npz`` (the actor of the evaluation with the lowest ``M'[eta]``) and, at the end,
``policy.npz`` (the final actor). ``--export PATH`` copies one of them to PATH.

The episodes' seeds are part of what a checkpoint makes repeatable: after checkpoint ``c`` the
training sub-environments restart at episodes seeded from ``(--seed, c)`` (:func:`train_seed`,
in ``[TRAIN_SEED_BASE, 2 * TRAIN_SEED_BASE)``), the same in an uninterrupted and in a resumed
run; the held-out evaluations play episodes ``EVAL_SEED + k``, which training never uses.
"""

from __future__ import annotations

import argparse
import json
import math
import pickle
import platform
import random
import shutil
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from coopsearch_env.config import CoopSearchConfig
from coopsearch_env.learned import LearnedWeights, save_weights


class TrainError(Exception):
    """A bad option or an output folder that does not fit: exit status 2, one line."""


#: First seed of the held-out evaluation episodes (episode k: EVAL_SEED + k).
EVAL_SEED = 10_000_000
#: Training sub-environments are seeded in [TRAIN_SEED_BASE, 2 * TRAIN_SEED_BASE).
TRAIN_SEED_BASE = 1 << 62
#: The checkpoint number whose training seed starts ``--imitate``'s demonstrations (no run
#: reaches it, so they never share an episode with PPO's rollouts).
IMITATION_CHECKPOINT = 1 << 30
#: Options that do not change the run (so they may differ between a run and its resume).
RUN_ONLY = (
    "resume",
    "stop_after",
    "export",
    "export_which",
    "keep_checkpoints",
    "progress",
    "num_threads",  # results never depend on the Rust pool's size
)


def train_seed(seed: int, checkpoint: int) -> int:
    """The first seed of the training sub-environments after checkpoint ``checkpoint``."""
    low, high = np.random.SeedSequence((int(seed), int(checkpoint))).generate_state(2, np.uint32)
    return TRAIN_SEED_BASE + ((int(high) << 32 | int(low)) % TRAIN_SEED_BASE)


def run_options(args: argparse.Namespace) -> dict[str, Any]:
    """The options that define a run (compared on resume)."""
    skip = {*RUN_ONLY, "out"}
    return {
        k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items() if k not in skip
    }


@dataclass
class RunState:
    """What a checkpoint holds besides the learner's own files."""

    checkpoint: int = 0  # checkpoints written so far
    step: int = 0
    wall_s: float = 0.0  # training wall time over every session of the run
    best_step: int = -1
    best_value: float = math.inf
    evaluations: list[dict[str, float]] = field(default_factory=list)
    #: ``--imitate``: the demonstrations, the fit's seconds and losses.
    imitation: dict[str, Any] = field(default_factory=dict)


@dataclass
class Saved:
    """The latest checkpoint of a run to resume: its folder, run state and random states."""

    folder: Path
    state: RunState
    rng: dict[str, Any]


def _rng_state() -> dict[str, Any]:
    import torch

    return {
        "python": random.getstate(),
        "numpy": np.random.get_state(),  # noqa: NPY002 - SB3 shuffles minibatches with it
        "torch": torch.get_rng_state().numpy().copy(),
    }


def restore_rng(state: dict[str, Any]) -> None:
    """The random states of Python, numpy and torch as a checkpoint saved them."""
    import torch

    random.setstate(state["python"])
    np.random.set_state(state["numpy"])  # noqa: NPY002
    torch.set_rng_state(torch.from_numpy(state["torch"]))


class RunFolder:
    """The output folder ``out`` of the run started by ``command``."""

    def __init__(self, out: Path, command: str) -> None:
        self.out = out
        self.command = command

    def prepare(self, args: argparse.Namespace, config: CoopSearchConfig) -> bool:
        """Create or check the output folder; True if resuming from a checkpoint (then
        :attr:`command` is the run's own)."""
        run_file = self.out / "run.json"
        options = run_options(args)
        latest = self.latest()
        if run_file.exists():
            if not args.resume:
                raise TrainError(
                    f"{self.out} already holds a run; pass --resume to continue it or choose "
                    "another --out"
                )
            saved = json.loads(run_file.read_text())
            differ = sorted(
                k
                for k in set(saved["options"]) | set(options)
                if saved["options"].get(k) != options.get(k)
            )
            if differ:
                shown = ", ".join(
                    f"{k}: {saved['options'].get(k)!r} -> {options.get(k)!r}" for k in differ
                )
                raise TrainError(f"--resume with other options than the run in {self.out}: {shown}")
            self.command = saved["command"]
            if latest is None:
                print(f"{self.out}: no checkpoint yet, starting the run afresh", flush=True)
            return latest is not None
        if self.out.exists() and (not self.out.is_dir() or any(self.out.iterdir())):
            raise TrainError(f"--out {self.out} exists and is not empty; choose another folder")
        self.out.mkdir(parents=True, exist_ok=True)
        record = {"options": options, "command": self.command, "config": config.to_dict()}
        run_file.write_text(json.dumps(record, indent=2) + "\n")
        return False

    def latest(self) -> Path | None:
        """The folder of the latest whole checkpoint, if there is one."""
        pointer = self.out / "checkpoints" / "latest"
        if not pointer.is_file():
            return None
        folder = self.out / "checkpoints" / pointer.read_text().strip()
        return folder if (folder / "state.pkl").is_file() else None

    def load(self) -> Saved:
        """The latest checkpoint, to resume from."""
        folder = self.latest()
        assert folder is not None
        with open(folder / "state.pkl", "rb") as handle:
            saved = pickle.load(handle)
        return Saved(folder, RunState(**saved["run"]), saved["rng"])

    def new_checkpoint(self, step: int) -> Path:
        """The folder of the checkpoint at ``step``, made; the learner and the actor go in,
        then :meth:`commit`."""
        folder = self.out / "checkpoints" / f"step_{step:012d}"
        folder.mkdir(parents=True, exist_ok=True)
        return folder

    def commit(self, folder: Path, state: RunState, keep: int) -> None:
        """Finish the checkpoint in ``folder``: ``state`` and the random states, then the
        ``latest`` pointer; the ``keep`` latest checkpoints are kept."""
        with open(folder / "state.pkl.partial", "wb") as handle:
            pickle.dump({"run": asdict(state), "rng": _rng_state()}, handle)
        (folder / "state.pkl.partial").replace(folder / "state.pkl")
        pointer = self.out / "checkpoints" / "latest"
        (pointer.with_suffix(".partial")).write_text(folder.name + "\n")
        pointer.with_suffix(".partial").replace(pointer)
        folders = sorted((self.out / "checkpoints").glob("step_*"))
        for old in folders[:-keep]:
            shutil.rmtree(old, ignore_errors=True)

    def save_best(self, weights: LearnedWeights) -> None:
        """``best.npz``: the actor of the best evaluation so far."""
        save_weights(self.out / "best.npz", weights)

    def copy_final(self) -> None:
        """``policy.npz``: the latest checkpoint's actor."""
        final = self.latest()
        assert final is not None
        shutil.copyfile(final / "policy.npz", self.out / "policy.npz")

    def export(self, path: Path | None, which: str) -> None:
        """``--export PATH``: ``best.npz`` (``which``: ``"best"``) or ``policy.npz`` copied to
        ``path``."""
        if path is None:
            return
        source = self.out / ("best.npz" if which == "best" else "policy.npz")
        path.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(source, path)
        print(f"exported {source} to {path}", flush=True)


# ------------------------------------------------------------------------------- metadata
def _versions() -> dict[str, str]:
    import coopsearch_env

    out = {"python": platform.python_version(), "numpy": np.__version__}
    out["coopsearch_env"] = coopsearch_env.__version__
    for name in ("torch", "stable_baselines3", "gymnasium"):
        module = sys.modules.get(name)
        if module is not None:
            out[name] = str(getattr(module, "__version__", "?"))
    return out


def actor_metadata(
    args: argparse.Namespace,
    config: CoopSearchConfig,
    command: str,
    steps: int,
    wall_s: float,
    imitation: dict[str, Any],
) -> dict[str, Any]:
    """What an exported actor records of the run that made it, after ``steps`` agent-steps
    and ``wall_s`` seconds of it."""
    return {
        "config": config.to_dict(),
        "action_mode": config.action_mode,
        "command": command,
        "total_steps": int(steps),
        "planned_total_steps": int(args.total_steps),
        "wall_time_s": round(wall_s, 1),
        "seed": int(args.seed),
        "options": run_options(args),
        "versions": _versions(),
        "eval_seeds": [EVAL_SEED, EVAL_SEED + args.eval_episodes - 1],
        **({"imitation": imitation} if imitation else {}),
    }
