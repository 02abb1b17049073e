"""The experiment runner ``baselines/compare.py``: files, determinism, backends, bad input."""

from __future__ import annotations

import csv
import importlib.util
import json
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import coopsearch_env

BASELINES = Path(__file__).resolve().parents[1] / "baselines"
SCRIPT = BASELINES / "compare.py"
sys.path.insert(0, str(BASELINES))
compare = importlib.import_module("compare")
study_results = importlib.import_module("study_results")

#: The tiny study: 2 policies, 2 trials of 30 steps, 1 setting.
TINY = ["--policies", "idc", "random", "--agents", "6", "--sigma", "0", "--trials", "2",
        "--steps", "30"]  # fmt: skip
#: How much lower IDC's M'[eta] is than random search's on the tiny study, at least (the
#: build measured: 0.41 against 0.54).
IDC_MARGIN = 0.05


def run_script(*args: str | Path, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """The runner in a fresh interpreter (as a user runs it)."""
    return subprocess.run(
        [sys.executable, str(SCRIPT), *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


def trial_rows(folder: Path) -> list[tuple[tuple[str, str], ...]]:
    """The CSV rows without the wall-time column, sorted: what must be reproducible (a trial
    run again after a lost series has its row twice, identical)."""
    with (folder / "trials.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    for row in rows:
        del row["seconds"]
    return sorted({tuple(sorted(row.items())) for row in rows})


def series_arrays(folder: Path) -> dict[str, dict[str, np.ndarray]]:
    out = {}
    for path in sorted((folder / "series").glob("*.npz")):
        with np.load(path) as npz:
            out[path.name] = {k: npz[k] for k in npz.files}
    return out


def assert_same_results(a: Path, b: Path) -> None:
    assert trial_rows(a) == trial_rows(b)
    left, right = series_arrays(a), series_arrays(b)
    assert left.keys() == right.keys() and left
    for name in left:
        for key in left[name]:
            np.testing.assert_array_equal(left[name][key], right[name][key], err_msg=name + key)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny study, run once in this process with one worker."""
    out = tmp_path_factory.mktemp("tiny")
    assert compare.main([*TINY, "--workers", "1", "--out", str(out)]) == 0
    return out


def test_tiny_study_writes_the_documented_files(tiny: Path) -> None:
    env = coopsearch_env.parallel_env()
    env.reset(seed=0)
    metrics = list(env.core.metrics())
    with (tiny / "trials.csv").open(newline="") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
    assert reader.fieldnames == [*study_results.KEY_COLUMNS, *metrics, "seconds"]
    assert len(rows) == 4
    assert {(r["policy"], r["trial"]) for r in rows} == {
        (p, t) for p in ("idc", "random") for t in ("0", "1")
    }
    assert all(float(r["steps"]) == 30 for r in rows)
    # both policies meet the same worlds: the seed depends on the trial, not the policy
    seeds = {(r["policy"], r["trial"]): r["seed"] for r in rows}
    assert seeds["idc", "0"] == seeds["random", "0"] != seeds["idc", "1"]

    summary = json.loads((tiny / "summary.json").read_text())
    assert set(summary) == {"study", "confidence", "metrics", "results"}
    assert summary["metrics"] == metrics and summary["confidence"] == 0.95
    assert summary["study"]["steps"] == 30 and summary["study"]["seed"] == 0
    assert [(e["policy"], e["n_agents"], e["sigma"]) for e in summary["results"]] == [
        ("idc", 6, 0.0),
        ("random", 6, 0.0),
    ]
    for entry in summary["results"]:
        assert entry["trials"] == 2
        assert set(entry["metrics"]) == {*metrics, "seconds"}
        stat = entry["metrics"]["mean_uncertainty"]
        assert set(stat) == {"mean", "ci95", "std", "n"} and stat["n"] == 2
        values = [float(r["mean_uncertainty"]) for r in rows if r["policy"] == entry["policy"]]
        assert stat["mean"] == pytest.approx(np.mean(values))
        # Student-t with one degree of freedom
        assert stat["ci95"] == pytest.approx(12.706 * np.std(values, ddof=1) / np.sqrt(2))

    with np.load(tiny / "series" / "idc__n6__sigma0.npz") as npz:
        assert npz["trial"].tolist() == [0, 1]
        assert npz["mean_uncertainty"].shape == (2, 30)
        assert npz["cell_mean_uncertainty"].shape == (2, 200)
        assert npz["time"][-1] == pytest.approx(15.0)
    assert not (tiny / "series" / "parts").exists()  # consolidated at the end
    for name in ("mean_uncertainty_idc", "target_strength_idc", "idc_vs_random",
                 "cell_mean_uncertainty_sigma", "cell_variance_sigma"):  # fmt: skip
        assert (tiny / "figures" / f"{name}.png").stat().st_size > 1000
    table = (tiny / "figures" / "collisions.md").read_text()
    assert "| idc |" in table and "| random |" in table
    assert "M'[eta]" in (tiny / "summary.md").read_text()


def test_idc_beats_random_on_the_tiny_study(tiny: Path) -> None:
    summary = json.loads((tiny / "summary.json").read_text())
    mean = {e["policy"]: e["metrics"]["mean_uncertainty"]["mean"] for e in summary["results"]}
    assert mean["idc"] <= mean["random"] - IDC_MARGIN, mean


def test_two_workers_give_the_same_results(tiny: Path, tmp_path: Path) -> None:
    done = run_script(*TINY, "--workers", "2", "--out", tmp_path)
    assert done.returncode == 0, done.stderr
    assert "2 local workers" in done.stdout
    assert_same_results(tiny, tmp_path)


def test_ray_backend_gives_the_same_results(tiny: Path, tmp_path: Path) -> None:
    if importlib.util.find_spec("ray") is None:
        pytest.skip("ray is not installed (pip install 'ray>=2.9'); the Ray backend is untested")
    done = run_script(*TINY, "--workers", "2", "--backend", "ray", "--out", tmp_path)
    assert done.returncode == 0, done.stderr
    assert_same_results(tiny, tmp_path)


def test_a_rerun_skips_finished_trials_and_extends(tiny: Path, tmp_path: Path) -> None:
    first = [*TINY[:-4], "--steps", "30", "--workers", "1", "--out", str(tmp_path)]
    assert compare.main([*first, "--trials", "1"]) == 0
    assert len((tmp_path / "trials.csv").read_text().splitlines()) == 1 + 2
    assert compare.main([*first, "--trials", "2"]) == 0
    assert_same_results(tiny, tmp_path)
    again = run_script(*first, "--trials", "2")
    assert again.returncode == 0, again.stderr
    assert "0 to run" in again.stdout and "4 already done" in again.stdout
    assert len((tmp_path / "trials.csv").read_text().splitlines()) == 1 + 4


def test_trials_with_a_row_but_no_series_run_again(tiny: Path, tmp_path: Path) -> None:
    args = [*TINY, "--workers", "1", "--out", str(tmp_path)]
    assert compare.main(args) == 0
    (tmp_path / "series" / "random__n6__sigma0.npz").unlink()
    assert compare.main(args) == 0
    assert_same_results(tiny, tmp_path)


def test_seeds_depend_only_on_study_seed_team_sigma_and_trial() -> None:
    seed = compare.trial_seed
    assert seed(0, 6, 2.0, 3) == seed(0, 6, 2.0, 3)
    values = {seed(0, 6, 2.0, 3), seed(1, 6, 2.0, 3), seed(0, 8, 2.0, 3), seed(0, 6, 4.0, 3),
              seed(0, 6, 2.0, 4)}  # fmt: skip
    assert len(values) == 5
    assert all(0 <= v < 2**64 for v in values)


def test_plot_only_redraws_from_saved_results(tiny: Path, capsys: Any) -> None:
    figure = tiny / "figures" / "idc_vs_random.png"
    figure.unlink()
    assert compare.main(["--plot-only", "--out", str(tiny)]) == 0
    assert figure.exists()
    assert "M'[eta]" in capsys.readouterr().out


def test_missing_settings_skip_their_figures(tmp_path: Path, capsys: Any) -> None:
    args = ["--policies", "lawnmower", "--agents", "3", "--sigma", "0", "--trials", "1",
            "--steps", "10", "--workers", "1", "--out", str(tmp_path)]  # fmt: skip
    assert compare.main(args) == 0
    out = capsys.readouterr().out
    assert "skipped figure: idc_vs_random.png" in out
    assert not (tmp_path / "figures" / "idc_vs_random.png").exists()
    assert (tmp_path / "figures" / "collisions.md").exists()


def _not_a_folder(tmp_path: Path) -> list[str]:
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    return ["--out", str(blocker / "results")]


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (lambda _: ["--policies", "idc", "lawnmover"], "unknown policy 'lawnmover'"),
        (lambda _: ["--set", "tau=-1"], "tau"),
        (lambda _: ["--set", "not_a_field=1"], "not_a_field"),
        (lambda _: ["--set", "tau"], "expected KEY=VALUE"),
        (lambda _: ["--set", "n_agents=3"], "use --agents"),
        (lambda _: ["--agents", "0"], "n_agents"),
        (lambda _: ["--sigma", "-2"], "sigma"),
        (lambda _: ["--trials", "0"], "--trials"),
        (lambda _: ["--preset", "moon"], "preset"),
        (lambda _: ["--set", 'action_mode="control"'], "IdcPolicy needs"),
        (lambda _: ["--agents", "six"], "invalid int value"),
        (_not_a_folder, "cannot write to --out"),
    ],
)
def test_bad_input_is_one_error_line(
    tmp_path: Path, capsys: Any, extra: Callable[[Path], list[str]], message: str
) -> None:
    argv = [*TINY, "--workers", "1", "--out", str(tmp_path / "out"), *extra(tmp_path)]
    assert compare.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and message in err, err
    assert not (tmp_path / "out" / "trials.csv").exists()


def test_bad_input_from_the_command_line_exits_non_zero_with_one_line(tmp_path: Path) -> None:
    done = run_script(*TINY, "--policies", "nope", "--out", tmp_path)
    assert done.returncode == 2
    assert done.stderr.splitlines() == [done.stderr.strip()]
    assert done.stderr.startswith("error: unknown policy 'nope'") and "Traceback" not in done.stderr


def test_a_different_study_in_the_same_folder_is_refused(tiny: Path, capsys: Any) -> None:
    assert compare.main([*TINY, "--seed", "1", "--workers", "1", "--out", str(tiny)]) == 2
    assert "seed=0" in capsys.readouterr().err
    assert compare.main(["--plot-only", "--out", str(tiny / "nothing")]) == 2


# ------------------------------------------------------------------------------ --record
def test_record_writes_the_first_trials_as_the_episodes_of_their_rows(
    tiny: Path, tmp_path: Path, capsys: Any
) -> None:
    """``--record 1`` on the tiny study (2 trials): one GIF per policy, of trial 0, showing
    exactly the episode of its row (the same seed; the finer picture changes nothing)."""
    image = pytest.importorskip("PIL.Image")
    record = importlib.import_module("record")
    out = tmp_path / "out"
    shutil.copytree(tiny, out)  # the trials are done: only the recordings run
    assert compare.main([*TINY, "--workers", "1", "--out", str(out), "--record", "1"]) == 0
    assert "recorded 2 trials" in capsys.readouterr().out
    folder = out / "recordings"
    assert sorted(p.name for p in folder.iterdir()) == [
        "idc_n6_s0_t0.gif",
        "random_n6_s0_t0.gif",
    ]
    stride = compare.RECORD_OPTIONS["stride"]
    with image.open(folder / "idc_n6_s0_t0.gif") as gif:
        assert gif.n_frames == record.frame_count(30, stride)
        assert compare.RECORD_OPTIONS["size"] < gif.size[0] < compare.RECORD_OPTIONS["size"] + 60

    with (out / "trials.csv").open(newline="") as f:
        row = next(r for r in csv.DictReader(f) if r["policy"] == "random" and r["trial"] == "0")
    study = compare.study_from_args(compare.parse_args([*TINY, "--out", str(out)]))
    again = record.record(
        ["random"],
        study.config(6, 0.0),
        int(row["seed"]),
        tmp_path / "again.gif",
        progress=False,
        **compare.RECORD_OPTIONS,
    )
    for name in ("mean_uncertainty", "agent_collisions", "coverage", "mean_distance_travelled"):
        assert again.metrics[0][name] == float(row[name]), name

    # run again: the recordings are there, nothing is rewritten
    stamps = {p.name: p.stat().st_mtime_ns for p in folder.iterdir()}
    assert compare.main([*TINY, "--workers", "1", "--out", str(out), "--record", "1"]) == 0
    assert "recorded 0 trials" in capsys.readouterr().out
    assert {p.name: p.stat().st_mtime_ns for p in folder.iterdir()} == stamps


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--record", "-1"], "--record must be >= 0"),
        (["--record", "2", "--plot-only"], "does not go with --plot-only"),
    ],
)
def test_bad_record_option_is_one_error_line(
    tmp_path: Path, capsys: Any, extra: list[str], message: str
) -> None:
    argv = [*TINY, "--workers", "1", "--out", str(tmp_path / "out"), *extra]
    assert compare.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and message in err, err
    assert not (tmp_path / "out" / "recordings").exists()
