"""baselines/train.py: a tiny task that it learns, checkpoints that resume bit for bit, the
exported actor against SB3's own predictions, the CLI's errors."""

from __future__ import annotations

import csv
import functools
import importlib
import json
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from helpers import BASELINES, TESTS, run_script

from coopsearch_env.learned import LearnedPolicy, ObsLayout, egocentric_features, load_weights
from coopsearch_env.vector import CoopSearchVectorEnv

pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

SCRIPT = BASELINES / "train.py"

#: A task small enough to learn in a few thousand agent-steps: two agents in a 60 m x 40 m
#: box, a 6 x 4 grid, no targets and no wall penalty, so the return is the ground swept; the
#: untrained actor drives straight at mid speed into a wall.
TINY = [
    "--agents", "2", "--num-envs", "4", "--n-steps", "25", "--batch-size", "100",
    "--learning-rate", "1e-3", "--net", "32", "32", "--no-normalize-reward",
    "--config", "max_steps=50", "--config", "width=60", "--config", "height=40",
    "--config", "grid=[6,4]", "--config", "n_targets=0",
    "--config", "penalty_obstacle_collision=0",
    "--total-steps", "6000", "--eval-every", "2000", "--eval-episodes", "8", "--no-progress",
]  # fmt: skip


run_train = functools.partial(run_script, SCRIPT, timeout=600, cwd=TESTS)


def rows(out: Path, kind: str) -> list[dict[str, str]]:
    with open(out / "progress.csv", newline="") as handle:
        return [r for r in csv.DictReader(handle) if r["kind"] == kind]


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("train") / "run"
    done = run_train(*TINY, "--out", out, "--export", out.parent / "shipped.npz")
    assert done.returncode == 0, done.stderr
    return out


def test_a_tiny_run_writes_its_log_checkpoints_actor_and_figure(trained: Path) -> None:
    out = trained
    for name in ("progress.csv", "run.json", "policy.npz", "best.npz", "summary.json"):
        assert (out / name).is_file(), name
    assert (out / "learning_curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    latest = (out / "checkpoints" / "latest").read_text().strip()
    assert latest == "step_000000006000"
    for name in ("model.zip", "policy.npz", "state.pkl"):
        assert (out / "checkpoints" / latest / name).is_file()
    assert len(list((out / "checkpoints").glob("step_*"))) == 3  # --keep-checkpoints 3
    evals = rows(out, "eval")
    assert [int(r["step"]) for r in evals] == [0, 2000, 4000, 6000]
    train = rows(out, "train")
    assert [int(r["step"]) for r in train] == list(range(200, 6001, 200))  # 8 slots x 25
    finished = [r for r in train if int(r["episodes"])]
    assert finished and all(
        r[m] != "" for r in finished for m in ("return_mean", "mean_uncertainty", "coverage")
    )
    assert all(float(r["agent_steps_per_s"]) > 0 for r in train)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 6000 and summary["agent_steps_per_s"] > 0
    # the exported actor records how it was made
    meta = load_weights(out / "policy.npz").metadata
    assert meta["command"].startswith("python baselines/train.py --agents 2")
    assert meta["config"]["width"] == 60.0 and meta["action_mode"] == "control"
    assert meta["total_steps"] == 6000 and meta["wall_time_s"] > 0
    assert {"torch", "stable_baselines3", "numpy"} <= set(meta["versions"])
    assert meta["evaluation"]["step"] == 6000
    assert load_weights(out / "policy.npz").features == "egocentric"  # the default
    with np.load(out / "policy.npz", allow_pickle=False) as data:  # plain entries too
        assert str(data["command"]) == meta["command"] and int(data["total_steps"]) == 6000
        assert json.loads(str(data["config"]))["grid"] == [6, 4]
    best = min(evals, key=lambda r: float(r["mean_uncertainty"]))
    assert load_weights(out.parent / "shipped.npz").metadata["evaluation"]["step"] == int(
        best["step"]
    )


def test_the_tiny_task_is_learned(trained: Path) -> None:
    """Held-out (deterministic, seeds 10,000,000 + k) return and M'[eta] improve clearly:
    untrained about 0.67 and 0.37, after 6000 agent-steps about 1.12 and 0.15 (with the
    default egocentric features; 0.99 and 0.23 with --features none)."""
    evals = rows(trained, "eval")
    first, last = evals[0], evals[-1]
    assert float(last["return_mean"]) > float(first["return_mean"]) + 0.15
    assert float(last["mean_uncertainty"]) < float(first["mean_uncertainty"]) - 0.05
    train = [r for r in rows(trained, "train") if r["value_loss"]]
    assert float(train[-1]["value_loss"]) < 0.2 * float(train[0]["value_loss"])


def test_an_interrupted_run_resumes_bit_for_bit(trained: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    first = run_train(*TINY, "--out", out, "--stop-after", "2000")
    assert first.returncode == 0, first.stderr
    assert "stopped at the checkpoint of step 2,000" in first.stdout
    assert (out / "checkpoints" / "latest").read_text().strip() == "step_000000002000"
    assert not (out / "policy.npz").exists()
    again = run_train(*TINY, "--out", out)
    assert again.returncode == 2 and "pass --resume" in again.stderr
    resumed = run_train(*TINY, "--out", out, "--resume")
    assert resumed.returncode == 0, resumed.stderr
    assert "resuming" in resumed.stdout
    a, b = load_weights(trained / "policy.npz"), load_weights(out / "policy.npz")
    for x, y in zip(a.weights + a.biases, b.weights + b.biases):
        np.testing.assert_array_equal(x, y)
    timing = {"wall_s", "agent_steps_per_s", "rollout_s", "update_s", "eval_s"}
    for kind in ("train", "eval"):
        left, right = rows(trained, kind), rows(out, kind)
        assert len(left) == len(right)
        for r, s in zip(left, right):
            assert {k: v for k, v in r.items() if k not in timing} == {
                k: v for k, v in s.items() if k not in timing
            }
    # a finished run resumes to nothing new
    done = run_train(*TINY, "--out", out, "--resume")
    assert done.returncode == 0, done.stderr
    assert len(rows(out, "eval")) == 4


def test_resuming_a_finished_run_keeps_its_summary(
    trained: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """It wrote ``agent_steps_per_s: 0.0`` (no steps in the resumed session) over the run's
    summary; now the summary and the figure stay as they were, and a finished run whose
    summary is missing gets one from its log."""
    out = tmp_path / "run"
    shutil.copytree(trained, out)
    kept = ("summary.json", "learning_curves.png", "progress.csv", "policy.npz")
    before = {name: (out / name).read_bytes() for name in kept}
    train = _train_module()
    assert train.main([*TINY, "--out", str(out), "--resume"]) == 0
    assert "is finished (6,000 agent-steps); nothing to train" in capsys.readouterr().out
    assert {name: (out / name).read_bytes() for name in kept} == before
    assert json.loads(before["summary.json"])["agent_steps_per_s"] > 0

    (out / "summary.json").unlink()  # its last session stopped before writing it
    assert train.main([*TINY, "--out", str(out), "--resume"]) == 0
    assert "wrote summary.json from its log" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    last = rows(out, "train")[-1]
    assert summary["agent_steps_per_s"] == round(float(last["agent_steps_per_s"]), 1) > 0
    assert summary["session_steps"] is None and summary["steps"] == 6000
    session = _module("run_log").SESSION_FIGURES
    assert {k: v for k, v in summary.items() if k not in session} == {
        k: v for k, v in json.loads(before["summary.json"]).items() if k not in session
    }  # fmt: skip


def test_resume_refuses_other_options(trained: Path) -> None:
    done = run_train(
        *TINY[:-3], "--eval-episodes", "9", "--no-progress", "--out", trained, "--resume"
    )
    assert done.returncode == 2
    assert "eval_episodes: 8 -> 9" in done.stderr and len(done.stderr.strip().splitlines()) == 1


def test_a_trained_control_actor_never_plans(trained: Path) -> None:
    import coopsearch_env

    for mode in ("hybrid", "discrete"):
        env = coopsearch_env.parallel_env(
            n_agents=3, width=60, height=40, grid=(6, 4), n_targets=0, max_steps=30,
            action_mode=mode,
        )  # fmt: skip
        policy = LearnedPolicy(env, seed=0, weights=trained / "policy.npz")
        obs, _ = env.reset(seed=5)
        while env.agents:
            obs, _, _, _, infos = env.step(policy(obs))
            assert not any(info["used_planner"] for info in infos.values())
        env.close()


# ------------------------------------------------------------------------------ export
@pytest.mark.parametrize(
    ("mode", "extra"),
    [
        ("control", ["--features", "none"]),
        ("hybrid", ["--activation", "relu", "--normalize-obs"]),
        ("control", ["--features", "egocentric", "--normalize-obs"]),
    ],
)
def test_the_exported_actor_is_sb3s_deterministic_policy(
    tmp_path: Path, mode: str, extra: list[str]
) -> None:
    train, learners = _train_module(), _module("learners")
    import torch

    args = train.parse_args(
        ["--action-mode", mode, "--agents", "3", "--num-envs", "2", "--n-steps", "16",
         "--batch-size", "32", "--n-epochs", "2", "--net", "64", "48", "--out", str(tmp_path),
         *extra]
    )  # fmt: skip
    config = train.config_from_args(args)
    venv = learners.make_venv(args, config)
    model = learners.make_model(args, venv, None)
    torch.set_num_threads(1)
    model.learn(2 * 6 * 16)  # weights and statistics away from their initial values
    vecnorm = venv if args.normalize_obs else None
    layout = ObsLayout.from_config(config)
    weights = learners.export_actor(model, vecnorm, {"command": "test"}, args.features, layout)
    assert weights.action_mode == mode and weights.obs_dim == 269
    assert weights.activations == (args.activation, args.activation, "identity")
    rng = np.random.default_rng(0)
    space = CoopSearchVectorEnv(1, config=config).single_observation_space  # the env's own
    obs = rng.uniform(space.low, space.high, size=(500, space.shape[0])).astype(np.float32)
    obs[:50] = np.stack([space.sample() for _ in range(50)])
    seen = obs
    if args.features == "egocentric":
        seen = np.concatenate([obs, egocentric_features(obs, layout)], axis=1)
    if vecnorm is not None:
        seen = vecnorm.normalize_obs(seen).astype(np.float32)
    expected, _ = model.predict(seen, deterministic=True)
    np.testing.assert_allclose(weights.forward(obs), expected, atol=1e-5, rtol=0)
    venv.close()


def test_agent_and_wall_collisions_have_their_own_axes() -> None:
    """An untrained actor hits the walls about 2,000 times an episode and the agents meet
    about 0.3 times: on one axis the agents' line lay flat at zero."""
    run_log = _module("run_log")
    progress = []
    for step, (agent, walls) in enumerate([(0.3, 2000.0), (0.5, 40.0), (0.2, 3.0)]):
        for kind in ("train", "eval"):
            row = dict.fromkeys(run_log.CSV_FIELDS, "")
            row.update(kind=kind, step=str(1000 * step), agent_collisions=str(agent))
            row.update(obstacle_collisions=str(walls), mean_uncertainty="0.5")
            progress.append(row)
    figure = run_log.curve_figure(progress, "test")
    axes = {ax.get_ylabel(): ax for ax in figure.axes}
    agents = axes["agent-agent collisions per episode"]
    walls = axes["wall and obstacle collisions per episode"]
    assert agents.get_ylim()[1] < 1 and walls.get_ylim()[1] > 2000
    assert all(max(line.get_ydata()) <= 0.5 for line in agents.get_lines())
    import matplotlib.pyplot as plt

    plt.close(figure)


def test_the_default_features_are_the_recommended_egocentric_ones() -> None:
    train = _train_module()
    assert train.parse_args([]).features == "egocentric"
    (action,) = [a for a in train.build_parser()._actions if a.dest == "features"]
    assert action.help.startswith("egocentric (recommended)")
    assert train.parse_args(["--features", "none"]).features == "none"


# ------------------------------------------------------------------------------ the CLI
@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--agents", "0"], "--agents: '0' must be at least 1"),
        (["--action-mode", "discrete"], "--action-mode: invalid choice: 'discrete'"),
        (["--config", "nosuch=1"], "nosuch"),
        (["--config", "n_agents=3"], "--config n_agents: use --agents for it"),
        (["--config", "grid"], "expected KEY=VALUE"),
        (["--config", "tau=-1"], "tau"),
        (["--sigma", "nan"], "--sigma"),
        (["--batch-size", "7", "--num-envs", "2"], "must divide the rollout"),
        (["--total-steps", "ten"], "--total-steps: 'ten' is not an integer"),
        (["--gamma", "1.5"], "--gamma must be in [0, 1]"),
        (["--seed", "-1"], "--seed must be >= 0"),
        (["--imitate", "-5"], "--imitate must be >= 0 agent-steps"),
        (["--imitate", "900", "--action-mode", "hybrid"], "only with --action-mode control"),
        (["--imitate", "900"], "--imitate: only with --learner lean"),
        (["--gate-log-std", "-1"], "--gate-log-std -1.0: a finite number, with --action-mode"),
        (["--gate-log-std", "-1", "--action-mode", "hybrid"], "--gate-log-std: only with"),
        (["--freeze-controls", "--action-mode", "hybrid"], "only with --action-mode hybrid and"),
        (["--bogus"], "unrecognized arguments: --bogus"),
    ],
)
def test_bad_options_exit_2_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], message: str
) -> None:
    assert _train_module().main([*args, "--out", str(tmp_path / "out")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith("train.py: error: ") and message in lines[0], lines[0]
    assert not (tmp_path / "out").exists()


def test_the_script_exits_2_and_a_used_out_folder_is_refused(tmp_path: Path) -> None:
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "notes.txt").write_text("mine")
    done = run_train("--out", tmp_path / "out", timeout=120)
    assert done.returncode == 2 and "not empty" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    assert (tmp_path / "out" / "notes.txt").read_text() == "mine"


def _module(name: str) -> Any:
    """A module of ``baselines/`` (``train``, ``run_log``, ...)."""
    sys.path.insert(0, str(BASELINES))
    try:
        return importlib.import_module(name)
    finally:
        sys.path.remove(str(BASELINES))


def _train_module() -> Any:
    return _module("train")


# ------------------------------------------------------------------------------ RLlib
RLLIB_SCRIPT = BASELINES / "train_rllib.py"


def _rllib_importable() -> bool:
    # in a subprocess: a half-installed ray[rllib] raises ImportError (or warnings, which this
    # suite turns into errors) deep inside its imports
    probe = subprocess.run(
        [sys.executable, "-c", "import ray.rllib.algorithms.ppo, ray.tune.registry"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    return probe.returncode == 0


def test_rllib_example_trains_a_few_hundred_steps_on_a_local_ray(tmp_path: Path) -> None:
    if not _rllib_importable():
        pytest.skip("ray[rllib] is not installed (it needs dm_tree, pandas, pyarrow, lz4, ...)")
    out = tmp_path / "rllib"
    done = subprocess.run(
        [
            sys.executable, str(RLLIB_SCRIPT), "--env-runners", "1", "--agents", "2",
            "--config", "max_steps=50", "--total-steps", "400", "--train-batch", "100",
            "--minibatch", "50", "--epochs", "1", "--net", "32", "32", "--out", str(out),
        ],
        capture_output=True, text=True, timeout=900, cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    assert "iteration 1: 200 agent-steps" in done.stdout
    with open(out / "progress.csv", newline="") as handle:
        logged = list(csv.DictReader(handle))
    assert [int(r["agent_steps"]) for r in logged] == [200, 400]
    assert all(0 < float(r["mean_uncertainty"]) < 1 for r in logged)  # from the env's infos
    assert (out / "checkpoint").is_dir() and any((out / "checkpoint").iterdir())


def test_rllib_example_bad_options_exit_2(tmp_path: Path) -> None:
    for args, message in (
        (["--agents", "0"], "--agents: '0' must be at least 1"),
        (["--config", "sigma=2"], "--config sigma: use its own option"),
        (["--config", "nosuch=1"], "nosuch"),
    ):
        done = subprocess.run(
            [sys.executable, str(RLLIB_SCRIPT), *args, "--out", str(tmp_path / "o")],
            capture_output=True, text=True, timeout=120, cwd=tmp_path,
        )  # fmt: skip
        assert done.returncode == 2
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("train_rllib.py: error: ")
        assert message in lines[0], lines[0]
