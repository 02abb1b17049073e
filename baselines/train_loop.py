"""The training loop of ``baselines/train.py``: rollouts and updates, with the log, the
held-out evaluations and the checkpoints.

The learner (``learners.py``) trains and calls the loop's hooks around every rollout. At the
first rollout boundary after every ``--eval-every`` agent-steps that is also an episode
boundary (so that no training episode is cut), and before the first rollout, the loop exports
the actor, evaluates it on the held-out episodes (:func:`evaluate`), writes a checkpoint and
restarts the training environments at fresh episodes seeded from the checkpoint
(``checkpoints.py``), so that a resumed run is the uninterrupted one. Every rollout and every
evaluation is a row of the log (``run_log.py``); ``summary.json`` ends the run.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import replace
from typing import Any

import numpy as np
from checkpoints import (  # siblings: this folder is on sys.path
    EVAL_SEED,
    RunFolder,
    RunState,
    Saved,
    actor_metadata,
    restore_rng,
    train_seed,
)
from run_log import LOSSES, METRICS, ProgressLog, plot_curves
from script_options import NoBar, progress_bar

from coopsearch_env.config import CoopSearchConfig
from coopsearch_env.learned import LearnedPolicy, LearnedWeights, save_weights
from coopsearch_env.vector import CoopSearchVectorEnv


def evaluate(
    weights: LearnedWeights,
    config: CoopSearchConfig,
    episodes: int,
    num_threads: int | None = None,
    shield: bool = False,
) -> dict[str, float]:
    """The exported actor, deterministic, on held-out episodes ``EVAL_SEED + k``: mean return
    per agent and the mean of each metric of :data:`METRICS`, with the 95 % CI of M'[eta];
    ``shield``: through the safety filter, as the policy ships."""
    venv = CoopSearchVectorEnv(
        episodes, num_threads=num_threads, autoreset_mode="next_step", copy=False, config=config
    )
    policy = LearnedPolicy(venv, weights=weights, shield=shield)
    obs, _ = venv.reset(seed=[EVAL_SEED + k for k in range(episodes)])
    returns = np.zeros(episodes)
    done = np.zeros(episodes, dtype=bool)
    found: dict[str, np.ndarray] = {m: np.full(episodes, np.nan) for m in METRICS}
    while not done.all():
        obs, rewards, _, _, infos = venv.step(policy.act(obs))
        live = ~done
        returns[live] += rewards[live].mean(axis=1)
        ended = infos["_episode"] & live
        for name in METRICS:
            found[name][ended] = infos["episode"][name][ended]
        done |= ended
    venv.close()
    result = {name: float(np.mean(values)) for name, values in found.items()}
    result["return_mean"] = float(returns.mean())
    spread = float(np.std(found["mean_uncertainty"], ddof=1)) if episodes > 1 else 0.0
    result["mean_uncertainty_ci95"] = 1.96 * spread / math.sqrt(episodes)
    result["episodes"] = float(episodes)
    return result


class TrainingLoop:
    """One session of a run: ``learner`` (``learners.Sb3Learner`` or ``LeanLearner``) on
    ``config`` with the output folder ``run``; ``started``: when the session began (its
    setup counts in the run's wall time)."""

    def __init__(
        self,
        args: argparse.Namespace,
        config: CoopSearchConfig,
        run: RunFolder,
        learner: Any,
        started: float,
    ) -> None:
        self.args = args
        self.config = config
        self.run = run
        self.learner = learner
        self.log = ProgressLog(run.out / "progress.csv")
        self.slots: int = learner.slots
        self.aligned = not config.terminate_on_all_detected
        self.state = RunState()
        self.wall_base = 0.0
        self.process_start = started
        self.session_start = started  # of the training loop, set in train()
        self.session_steps = 0
        self.timings = {"rollout_s": 0.0, "update_s": 0.0, "eval_s": 0.0}
        self.stopped = False
        self.bar: Any = NoBar()
        self.episodes: list[dict[str, float]] = []
        self.returns: list[float] = []
        self.pending: dict[str, Any] | None = None
        self.mark = started
        self.next_eval = 0

    def start(self, saved: Saved | None) -> None:
        """Fresh episodes seeded from the checkpoint the run is at and the log begun, or
        (resuming from ``saved``) the run's state, the log cut at its checkpoint and the
        random states as they were."""
        if saved is None:
            self.state.imitation = self.learner.imitation
            self._restart(reset_stats=True)
            self.log.start()
            return
        self.state = saved.state
        self.wall_base = self.state.wall_s
        self.log.cut(self.state.step)
        self._restart(reset_stats=False)
        restore_rng(saved.rng)
        print(f"resuming {self.run.out} from step {self.state.step:,}", flush=True)

    def _restart(self, reset_stats: bool) -> None:
        """Every training sub-environment at a fresh episode seeded from (seed, checkpoint)."""
        self.learner.restart(train_seed(self.args.seed, self.state.checkpoint), reset_stats)

    # -------------------------------------------------------------------- training
    def train(self) -> None:
        """Rollouts and updates up to ``--total-steps``, or until the checkpoint at or after
        ``--stop-after`` (then :attr:`stopped`)."""
        total = self.args.total_steps
        self.mark = self.session_start = time.perf_counter()
        self.next_eval = (self.state.step // self.args.eval_every + 1) * self.args.eval_every
        if self.state.checkpoint == 0:
            self.next_eval = 0  # evaluate the untrained actor too
        self.bar = progress_bar(
            total,
            "step",
            enabled=self.args.progress,
            initial=self.state.step,
            unit_scale=True,
            smoothing=0.05,
        )
        try:
            if self.learner.num_timesteps < total:
                self.learner.learn(total, self)
        finally:
            self.bar.close()
        self.timings["update_s"] += time.perf_counter() - self.mark
        self._write_pending()

    def on_rollout_start(self) -> None:
        now = time.perf_counter()
        self.timings["update_s"] += now - self.mark
        self.mark = now
        self._write_pending()
        step = self.learner.num_timesteps
        boundary = not self.aligned or (step // self.slots) % self.config.max_steps == 0
        if step >= self.next_eval and boundary and not self.stopped:
            self.checkpoint()
            self.next_eval = (step // self.args.eval_every + 1) * self.args.eval_every
            if self.args.stop_after is not None and step >= self.args.stop_after:
                self.stopped = True
        self.mark = time.perf_counter()

    def add_steps(self, returns: list[float], episodes: list[dict[str, float]], steps: int) -> None:
        """``steps`` agent-steps trained, in which episodes ended with ``returns`` (one a
        slot) and metrics ``episodes`` (one a sub-environment)."""
        self.returns += returns
        self.episodes += episodes
        self.session_steps += steps
        self.bar.update(steps)

    def on_rollout_end(self) -> None:
        now = time.perf_counter()
        self.timings["rollout_s"] += now - self.mark
        self.mark = now
        logger = self.learner.logger
        row: dict[str, Any] = {"kind": "train", "step": self.learner.num_timesteps}
        row["episodes"] = len(self.episodes)
        if self.episodes:
            row["return_mean"] = float(np.mean(self.returns))
            for name in METRICS:
                row[name] = float(np.mean([m[name] for m in self.episodes]))
            for name in ("return_mean", *METRICS):
                logger.record(f"coopsearch/{name}", row[name])
        speed = self._speed()
        logger.record("coopsearch/agent_steps_per_s", speed)
        if self.episodes:
            self.bar.set_postfix(
                ret=f"{row['return_mean']:.2f}",
                eta=f"{row['mean_uncertainty']:.3f}",
                sps=f"{speed:.0f}",
                refresh=False,
            )
        self.episodes, self.returns = [], []
        self.pending = row

    def _write_pending(self) -> None:
        """The last rollout's row, with the losses of the update made on it."""
        row, self.pending = self.pending, None
        if row is None:
            return
        logged = self.learner.logger.name_to_value
        for column, key in LOSSES.items():
            if key in logged:
                row[column] = float(logged[key])
        row.update({k: round(v, 3) for k, v in self.timings.items()})
        row["agent_steps_per_s"] = round(self._speed(), 1)
        self._write(row)

    def _speed(self) -> float:
        return self.session_steps / max(time.perf_counter() - self.session_start, 1e-9)

    def _wall(self) -> float:
        return self.wall_base + (time.perf_counter() - self.process_start)

    def _write(self, row: dict[str, Any]) -> None:
        row.setdefault("wall_s", round(self._wall(), 2))
        self.log.write(row)

    # -------------------------------------------------------------------- checkpoints
    def unsaved(self) -> bool:
        """Whether the steps trained last have no checkpoint yet (or the run none at all)."""
        return self.state.step != self.learner.num_timesteps or self.state.checkpoint == 0

    def checkpoint(self) -> None:
        """Evaluate the exported actor, restart the environments, write a checkpoint."""
        start = time.perf_counter()
        step = self.learner.num_timesteps
        weights = self.learner.export(self._metadata())
        args = self.args
        result = evaluate(weights, self.config, args.eval_episodes, args.num_threads, args.shield)
        result["step"] = step
        weights = replace(weights, metadata={**weights.metadata, "evaluation": result})
        self.state.evaluations.append(result)
        self.timings["eval_s"] += time.perf_counter() - start
        row = {"kind": "eval", **result, "eval_s": round(time.perf_counter() - start, 3)}
        row["episodes"] = int(result["episodes"])
        self._write(row)
        for name in ("return_mean", *METRICS):
            self.learner.logger.record(f"eval/{name}", result[name])
        message = (
            f"step {step:,}: held-out M'[eta] {result['mean_uncertainty']:.4f} "
            f"+- {result['mean_uncertainty_ci95']:.4f}, return {result['return_mean']:.3f}, "
            f"collisions {result['agent_collisions']:.2f} agent / "
            f"{result['obstacle_collisions']:.2f} obstacle, planner {result['planner_share']:.2f}"
        )
        self.bar.write(message)
        if result["mean_uncertainty"] < self.state.best_value:
            self.state.best_value = result["mean_uncertainty"]
            self.state.best_step = step
            self.run.save_best(weights)
        # the environments restart here in every run, so that a resumed run is this one
        self.state.checkpoint += 1
        self.state.step = step
        self._restart(reset_stats=True)
        folder = self.run.new_checkpoint(step)
        self.learner.save(folder)
        save_weights(folder / "policy.npz", weights)
        self.state.wall_s = self._wall()
        self.run.commit(folder, self.state, self.args.keep_checkpoints)

    def _metadata(self) -> dict[str, Any]:
        steps, wall = self.learner.num_timesteps, self._wall()
        command, imitation = self.run.command, self.state.imitation
        return actor_metadata(self.args, self.config, command, steps, wall, imitation)

    # -------------------------------------------------------------------- the end
    def summarise(self) -> None:
        """``summary.json`` and ``learning_curves.png``; a finished run resumed keeps its
        own, and one whose last session ended before writing its summary gets one from its
        log."""
        self.elapsed = time.perf_counter() - self.session_start
        self.speed = self._speed()
        summary_path = self.run.out / "summary.json"
        self.kept = not self.session_steps and summary_path.is_file()
        if self.kept:
            return
        summary: dict[str, Any] = {
            "steps": self.learner.num_timesteps,
            "wall_time_s": round(self.state.wall_s, 1),
            "session_steps": self.session_steps,
            "session_s": round(self.elapsed, 1),
            "agent_steps_per_s": round(self.speed, 1),
            **{k: round(v, 1) for k, v in self.timings.items()},
            "best_step": self.state.best_step,
            "best_mean_uncertainty": self.state.best_value,
            "final_evaluation": self.state.evaluations[-1] if self.state.evaluations else None,
            "command": self.run.command,
        }
        if not self.session_steps:
            summary.update(self.log.last_session())
        summary_path.write_text(json.dumps(summary, indent=2) + "\n")
        out = self.run.out
        plot_curves(out / "progress.csv", out / "learning_curves.png", self.run.command)

    def report(self) -> None:
        """The session's last lines: what it trained, how fast, and the best evaluation."""
        steps = self.learner.num_timesteps
        if not self.session_steps:
            what = (
                "summary.json and learning_curves.png are as the run left them"
                if self.kept
                else "wrote summary.json from its log, which its last session did not"
            )
            print(
                f"{self.run.out} is finished ({steps:,} agent-steps); nothing to train, {what}",
                flush=True,
            )
            return
        print(
            f"trained {steps:,} agent-steps ({self.session_steps:,} in this session, "
            f"{self.elapsed:.1f} s): {self.speed:,.0f} agent-steps/s end to end (rollouts "
            f"{self.timings['rollout_s']:.1f} s, updates {self.timings['update_s']:.1f} s, "
            f"evaluations and checkpoints {self.timings['eval_s']:.1f} s); "
            f"best held-out M'[eta] {self.state.best_value:.4f} at step {self.state.best_step:,}",
            flush=True,
        )
        breakdown = self.learner.breakdown()
        if breakdown is not None:
            print(breakdown, flush=True)
