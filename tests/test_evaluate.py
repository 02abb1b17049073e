"""``baselines/evaluate.py``: evaluation seeds, the tables, runs, learning curves, bad input."""

from __future__ import annotations

import csv
import importlib
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from coopsearch_env.learned import load_weights, save_weights, shipped_path

BASELINES = Path(__file__).resolve().parents[1] / "baselines"
sys.path.insert(0, str(BASELINES))
evaluate = importlib.import_module("evaluate")
train = importlib.import_module("train")

V1 = evaluate.EVAL_SEEDS_V1
#: A small evaluation: 3 episodes of 30 steps at n = 6 and 8, 200 resamples.
SMALL = ["--agents", "6", "8", "--episodes", "3", "--steps", "30", "--workers", "1",
         "--reps", "200"]  # fmt: skip


# ------------------------------------------------------------------------------- seeds
def test_v1_seeds_are_pinned() -> None:
    # published seeds never change: a new grid is a new version
    assert (V1.version, V1.base, V1.episodes, V1.max_agents) == (1, 31_337, 2_000, 64)
    assert V1.presets == ("default", "obstacles", "cluttered", "hotspots", "moving")
    assert V1.sigmas == (0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0)
    assert V1.seeds("default", 6, 0.0, 3) == [41_337, 41_338, 41_339]
    assert V1.seeds("obstacles", 10, 2.0, 1) == [31_337 + 2_000 * ((1 * 9 + 4) * 64 + 9)]
    assert V1.stop == 5_791_337


def test_every_setting_has_worlds_of_its_own() -> None:
    blocks = [V1.block(p, n, s) for p in V1.presets for s in V1.sigmas for n in range(1, 65)]
    assert sorted(blocks) == list(range(V1.blocks))  # one block each, no gaps, no overlap
    last = V1.seeds("moving", 64, 4.0, V1.episodes)
    assert last[-1] == V1.stop - 1


def test_evaluation_seeds_are_never_training_seeds() -> None:
    # train.py picks its best checkpoint on 10,000,000 + k and trains on [2**62, ...)
    assert V1.stop <= train.EVAL_SEED
    assert V1.stop < train.TRAIN_SEED_BASE
    # its later training episodes are hashed from the first ones: check the runs of the
    # shipped command's shape (32 sub-environments; 1 M agent-steps between checkpoints at
    # n = 6 is 5,209 steps, at most 14 episodes of 400 steps per sub-environment), seeds 0-4,
    # 21 checkpoint intervals (20 M agent-steps)
    seeds = np.array(
        [s for run in range(5) for s in evaluate.training_episode_seeds(run, 21, 32, 15)],
        dtype=np.uint64,
    )
    assert seeds.size == 5 * 21 * 32 * 15
    assert not ((seeds >= V1.base) & (seeds < V1.stop)).any()
    first = evaluate.training_episode_seeds(0, 1, 32, 1)
    assert min(first) >= train.TRAIN_SEED_BASE


def test_shipped_weights_were_not_selected_on_evaluation_seeds(tmp_path: Path) -> None:
    for name in ("learned", "learned-hybrid"):
        record = evaluate.check_weights(str(shipped_path(name)), V1)
        assert record["eval_seeds"][0] >= V1.stop
    weights = load_weights(shipped_path("learned"))
    tainted = tmp_path / "tainted.npz"
    save_weights(
        tainted, replace(weights, metadata={**weights.metadata, "eval_seeds": [41_337, 41_400]})
    )
    with pytest.raises(evaluate.EvaluateError, match="not held out"):
        evaluate.check_weights(str(tainted), V1)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["default", 6, 0.3, 10], "sigma=0.3; it covers 0, 0.5"),
        (["default", 65, 0.0, 10], "n_agents=65; it covers 1 to 64"),
        (["nowhere", 6, 0.0, 10], "preset 'nowhere'"),
        (["default", 6, 0.0, 2_001], "2000 episodes per setting"),
    ],
)
def test_settings_outside_the_grid_are_refused(args: list, message: str) -> None:
    with pytest.raises(evaluate.EvaluateError, match=message):
        V1.seeds(*args)


# ------------------------------------------------------------------------------- the tables
def _run(tmp_path: Path, *args: str) -> tuple[int, dict, str]:
    code = evaluate.main([*args, "--out", str(tmp_path)])
    if code:
        return code, {}, ""
    data = json.loads((tmp_path / "evaluation.json").read_text())
    return code, data, (tmp_path / "evaluation.md").read_text()


def test_an_evaluation_writes_its_tables_and_is_reproducible(tmp_path: Path) -> None:
    policies = ["--policies", "learned", "idc", "lawnmower", "random"]
    code, data, table = _run(tmp_path / "a", *policies, *SMALL)
    assert code == 0
    assert [a["policy"] for a in data["aggregate"]] == ["learned", "idc", "lawnmower", "random"]
    by_name = {a["policy"]: a for a in data["aggregate"]}
    assert by_name["idc"]["improves_on_idc"]["value"] == 0.5
    assert by_name["lawnmower"]["improves_on_lawnmower"]["value"] == 0.5
    assert by_name["learned"]["runs"] == "one weight file, 3 evaluation episodes"
    assert by_name["idc"]["matrix_shape"] == [3, 2]
    for entry in data["aggregate"]:
        for key in ("iqm", "mean", "improves_on_idc", "improves_on_lawnmower"):
            assert entry[key]["low"] <= entry[key]["value"] <= entry[key]["high"]
    assert len(data["settings"]) == 8
    assert "not over training seeds" in table and "| default | 8 | 0 | random |" in table
    with open(tmp_path / "a" / "episodes.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 4 * 2 * 3
    idc_n6 = [int(r["seed"]) for r in rows if r["policy"] == "idc" and r["n_agents"] == "6"]
    assert idc_n6 == V1.seeds("default", 6, 0.0, 3)
    # the setting's mean is the mean of its episodes
    scores = [
        float(r["mean_uncertainty"]) for r in rows if r["policy"] == "idc" and r["n_agents"] == "6"
    ]
    setting = next(s for s in data["settings"] if s["policy"] == "idc" and s["n_agents"] == 6)
    assert setting["mean_uncertainty"]["value"] == pytest.approx(np.mean(scores))
    # first detection counts every target, one never found as the whole episode (8 targets)
    for r in rows:
        found, mean_found = float(r["targets_detected"]), float(r["mean_time_to_first_detection"])
        missed = (8 - found) * float(r["time"])
        expected = (found * mean_found + missed) / 8 if found else float(r["time"])
        assert float(r["detection_time"]) == pytest.approx(expected)
    assert any(float(r["targets_detected"]) < 8 for r in rows)  # some miss in 30 steps
    assert data["protocol"]["seeds"] == "EVAL_SEEDS_V1"
    assert data["weights"][0]["file"] == str(shipped_path("learned"))
    # the same command gives the same tables
    code, again, table_again = _run(tmp_path / "b", *policies, *SMALL)
    assert code == 0 and table_again.split("\n", 1)[1] == table.split("\n", 1)[1]
    assert again["aggregate"] == data["aggregate"] and again["settings"] == data["settings"]


def test_several_weight_files_are_training_seeds(tmp_path: Path) -> None:
    folder = tmp_path / "seeds"
    folder.mkdir()
    weights = load_weights(shipped_path("learned"))
    save_weights(folder / "seed0.npz", weights)
    nudged = tuple(w + np.float32(0.05) * np.sign(w) for w in weights.weights)
    save_weights(folder / "seed1.npz", replace(weights, weights=nudged))
    code, data, table = _run(
        tmp_path / "out", "--policies", "idc", "lawnmower", "--weights", f"learned={folder}", *SMALL
    )
    assert code == 0
    learned = next(a for a in data["aggregate"] if a["policy"] == "learned")
    assert learned["runs"] == "2 training seeds x 3 episodes"
    assert learned["matrix_shape"] == [2, 2]
    assert "counts as one run" in table
    assert [w["file"] for w in data["weights"]] == [
        str(folder / "seed0.npz"),
        str(folder / "seed1.npz"),
    ]
    # against one-run references, the probability is a share of seeds: 0, 1/2 or 1 per setting
    value = learned["improves_on_idc"]["value"]
    assert value * 4 == pytest.approx(round(value * 4))


def test_no_shield_evaluates_the_network_alone(tmp_path: Path) -> None:
    """The shipped network pins agents among generated obstacles; its safety filter, on by
    default, removes every hit, and ``--no-shield`` (recorded in the protocol) shows them."""
    args = ["--policies", "learned", "idc", "lawnmower", "--preset", "cluttered", "--agents", "6",
            "--episodes", "3", "--steps", "200", "--workers", "1", "--reps", "100"]  # fmt: skip
    hits = {}
    for shield, extra in ((True, []), (False, ["--no-shield"])):
        out = tmp_path / str(shield)
        code, data, _ = _run(out, *args, *extra)
        assert code == 0
        assert data["protocol"]["shield"] is shield
        with open(out / "episodes.csv") as handle:
            rows = [r for r in csv.DictReader(handle) if r["policy"] == "learned"]
        hits[shield] = sum(float(r["obstacle_collisions"]) for r in rows)
    assert hits[True] == 0
    assert hits[False] > 50


# ------------------------------------------------------------------------------- curves
def _write_log(folder: Path, evals: list[tuple[int, float, float]]) -> Path:
    folder.mkdir(parents=True)
    with open(folder / "progress.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, train.CSV_FIELDS)  # the trainer's own columns
        writer.writeheader()
        for step, wall, value in evals:
            writer.writerow(
                {"kind": "train", "step": step + 1, "wall_s": wall, "mean_uncertainty": 9.0}
            )
            writer.writerow(
                {"kind": "eval", "step": step, "wall_s": wall, "mean_uncertainty": value}
            )
    return folder


def test_learning_curves_are_the_iqm_across_runs(tmp_path: Path) -> None:
    finals = [0.30, 0.32, 0.34, 0.36, 0.90]  # one bad seed, which the IQM trims
    runs = []
    for k, final in enumerate(finals):
        walls = [0.0, 60.0 * (10 + k), 60.0 * (20 + k)]
        evals = [(0, walls[0], 1.0), (1_000_000, walls[1], 0.5), (2_000_000, walls[2], final)]
        if k == 0:
            evals.append((3_000_000, 60.0 * 40, 0.1))  # only one run got this far
        runs.append(_write_log(tmp_path / f"seed{k}", evals))
    curves = evaluate.learning_curves(
        [evaluate.read_evaluations(r, "mean_uncertainty") for r in runs], reps=300
    )
    steps = curves["agent_steps"]
    assert steps["x"] == [0.0, 1_000_000.0, 2_000_000.0]
    assert steps["iqm"] == pytest.approx([1.0, 0.5, 0.34])  # 5 runs: the middle 3
    assert steps["mean"][2] == pytest.approx(np.mean(finals))
    assert steps["low"][2] <= 0.34 <= steps["high"][2]
    minutes = curves["minutes"]
    # every run's evaluation times, from the last first one (0) to the first last one (21 min)
    assert minutes["x"] == [0.0, 10.0, 11.0, 12.0, 13.0, 14.0, 20.0, 21.0]
    # at 12 minutes runs 0-2 have their second evaluation, runs 3 and 4 only their first
    assert [run[3] for run in minutes["runs"]] == [0.5, 0.5, 0.5, 1.0, 1.0]
    assert evaluate.first_reach(steps, 0.5) == 1_000_000.0
    assert evaluate.first_reach(steps, 0.2) is None
    assert evaluate.first_reach(minutes, 0.5) == 13.0  # IQM of 0.5 0.5 0.5 0.5 1
    code = evaluate.main(
        ["--curves", *map(str, runs), "--reference", "idc=0.35", "--out", str(tmp_path / "out")]
    )
    assert code == 0
    written = json.loads((tmp_path / "out" / "learning_curves.json").read_text())
    # by 21 minutes (where the wall-clock curve stops) only two runs are below 0.35
    assert written["reached"]["idc"] == {"agent_steps": 2_000_000.0, "minutes": None}


def test_a_log_without_evaluations_is_an_error(tmp_path: Path) -> None:
    run = _write_log(tmp_path / "empty", [])
    with pytest.raises(evaluate.EvaluateError, match="no evaluations of mean_uncertainty"):
        evaluate.read_evaluations(run, "mean_uncertainty")


# ------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--weights", "learned"], "expected NAME=PATH"),
        (["--weights", "learned=/no/such.npz"], "is not an .npz file or a folder"),
        (["--policies", "nonsense"], "unknown policy"),
        (["--episodes", "0"], "--episodes must be at least 1"),
        (["--metric", "speed"], "invalid choice"),
        (["--sigma", "0.3"], "sigma=0.3"),
        (["--set", "n_agents=4"], "use --agents"),
        (["--curves", "/no/such/run"], "cannot read"),
        (["--curves", "x", "--reference", "idc"], "expected NAME=NUMBER"),
    ],
)
def test_bad_options_are_one_error_line(
    args: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert evaluate.main([*args, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and err.count("\n") == 1
