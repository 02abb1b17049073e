"""The experiment runner ``baselines/compare.py``: files, determinism, backends, bad input."""

from __future__ import annotations

import csv
import functools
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
from helpers import BASELINES, run_script

import coopsearch_env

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


#: The runner in a fresh interpreter (as a user runs it).
run_compare = functools.partial(run_script, SCRIPT)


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
    done = run_compare(*TINY, "--workers", "2", "--out", tmp_path)
    assert done.returncode == 0, done.stderr
    assert "2 local workers" in done.stdout
    assert_same_results(tiny, tmp_path)


def test_ray_backend_gives_the_same_results(tiny: Path, tmp_path: Path) -> None:
    if importlib.util.find_spec("ray") is None:
        pytest.skip("ray is not installed (pip install 'ray>=2.9'); the Ray backend is untested")
    done = run_compare(*TINY, "--workers", "2", "--backend", "ray", "--out", tmp_path)
    assert done.returncode == 0, done.stderr
    assert_same_results(tiny, tmp_path)


def test_a_rerun_skips_finished_trials_and_extends(tiny: Path, tmp_path: Path) -> None:
    first = [*TINY[:-4], "--steps", "30", "--workers", "1", "--out", str(tmp_path)]
    assert compare.main([*first, "--trials", "1"]) == 0
    assert len((tmp_path / "trials.csv").read_text().splitlines()) == 1 + 2
    assert compare.main([*first, "--trials", "2"]) == 0
    assert_same_results(tiny, tmp_path)
    again = run_compare(*first, "--trials", "2")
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


def test_a_series_file_is_read_once_per_array(
    tiny: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Reading a setting's series takes each array out of its file once: an npz inflates an
    array again on every access, and reading it per trial made the report of a 500-trial
    study take 100 s."""
    path = tiny / "series" / "idc__n6__sigma0.npz"
    with np.load(path) as npz:
        arrays = {k: npz[k] for k in npz.files}
    many = {
        **arrays,
        "trial": np.arange(40, dtype=np.int32),
        "seed": np.arange(40, dtype=np.uint64),
    }
    for name in (*study_results.SERIES_NAMES, *study_results.CELL_NAMES):
        many[name] = np.concatenate([arrays[name]] * 20)
    (tmp_path / "series").mkdir()
    np.savez_compressed(tmp_path / "series" / path.name, **many)
    reads: list[str] = []
    get = np.lib.npyio.NpzFile.__getitem__
    monkeypatch.setattr(
        np.lib.npyio.NpzFile, "__getitem__", lambda f, k: reads.append(k) or get(f, k)
    )
    trials = study_results.SeriesStore(tmp_path / "series").load("idc", 6, 0.0)
    assert sorted(trials) == list(range(40)) and len(reads) == len(set(reads)), reads
    for k in (0, 39):
        np.testing.assert_array_equal(trials[k]["mean_uncertainty"], many["mean_uncertainty"][k])
        assert trials[k]["seed"] == k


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
    done = run_compare(*TINY, "--policies", "nope", "--out", tmp_path)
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


# ------------------------------------------------------------------------------ --sweep
#: The tiny study swept over two values of tau.
SWEPT = [*TINY, "--sweep", "tau=1,5"]
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def swept(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny study with ``--sweep tau=1,5``, run once in this process with one worker."""
    out = tmp_path_factory.mktemp("swept")
    assert compare.main([*SWEPT, "--workers", "1", "--out", str(out)]) == 0
    return out


def csv_rows(folder: Path) -> list[dict[str, str]]:
    with (folder / "trials.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def test_a_sweep_adds_a_column_and_a_setting_per_value(swept: Path) -> None:
    env = coopsearch_env.parallel_env()
    env.reset(seed=0)
    metrics = list(env.core.metrics())
    with (swept / "trials.csv").open(newline="") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
    assert reader.fieldnames == ["policy", "n_agents", "sigma", "tau", "trial", "seed",
                                 *metrics, "seconds"]  # fmt: skip
    assert sorted((r["policy"], r["tau"], r["trial"]) for r in rows) == sorted(
        (p, tau, t) for p in ("idc", "random") for tau in ("1.0", "5.0") for t in ("0", "1")
    )
    # every value meets the same worlds: the seed of a trial is the one without a sweep
    for r in rows:
        assert int(r["seed"]) == compare.trial_seed(0, 6, 0.0, int(r["trial"]))
    by = {(r["policy"], r["tau"], r["trial"]): r for r in rows}
    assert by["idc", "1.0", "0"]["seed"] == by["idc", "5.0", "0"]["seed"]
    # ... and the value is applied: a longer memory (tau) leaves less uncertainty
    for policy in ("idc", "random"):
        for trial in ("0", "1"):
            low, high = (
                float(by[policy, tau, trial]["mean_uncertainty"]) for tau in ("1.0", "5.0")
            )
            assert high < low, (policy, trial)

    study = json.loads((swept / "study.json").read_text())
    assert study["sweep"] == {"tau": [1.0, 5.0]}
    summary = json.loads((swept / "summary.json").read_text())
    assert summary["study"]["sweep"] == {"tau": [1.0, 5.0]}
    assert [(e["policy"], e["n_agents"], e["sigma"], e["sweep"]) for e in summary["results"]] == [
        ("idc", 6, 0.0, {"tau": 1.0}),
        ("random", 6, 0.0, {"tau": 1.0}),
        ("idc", 6, 0.0, {"tau": 5.0}),
        ("random", 6, 0.0, {"tau": 5.0}),
    ]
    for entry in summary["results"]:
        assert set(entry) == {"policy", "n_agents", "sigma", "sweep", "trials", "metrics"}
        assert entry["trials"] == 2 and set(entry["metrics"]) == {*metrics, "seconds"}
        key = (entry["policy"], entry["sweep"]["tau"])
        values = [
            float(r["mean_uncertainty"]) for r in rows if (r["policy"], float(r["tau"])) == key
        ]
        stat = entry["metrics"]["mean_uncertainty"]
        assert stat["mean"] == pytest.approx(np.mean(values))
        assert stat["ci95"] == pytest.approx(12.706 * np.std(values, ddof=1) / np.sqrt(2))
    table = (swept / "summary.md").read_text()
    assert table.startswith("| policy | n | sigma | tau | trials | M'[eta] |")
    assert "| idc | 6 | 0 | 5 | 2 |" in table
    assert sorted(p.name for p in (swept / "series").glob("*.npz")) == [
        f"{p}__n6__sigma0__tau={t}.npz" for p in ("idc", "random") for t in (1, 5)
    ]


def test_without_a_sweep_nothing_says_sweep(tiny: Path) -> None:
    assert "sweep" not in json.loads((tiny / "study.json").read_text())
    summary = json.loads((tiny / "summary.json").read_text())
    assert all("sweep" not in entry for entry in summary["results"])
    assert not list((tiny / "figures").glob("sensitivity_*"))


def test_a_sweep_value_is_the_study_set_to_that_value(swept: Path, tmp_path: Path) -> None:
    assert compare.main([*TINY, "--set", "tau=5", "--workers", "1", "--out", str(tmp_path)]) == 0
    mine = [r for r in csv_rows(swept) if r.pop("tau") == "5.0"]
    theirs = csv_rows(tmp_path)
    for row in (*mine, *theirs):
        del row["seconds"]
    assert sorted(map(sorted, (r.items() for r in mine))) == sorted(
        map(sorted, (r.items() for r in theirs))
    )


def test_sweep_results_do_not_depend_on_workers(swept: Path, tmp_path: Path) -> None:
    done = run_compare(*SWEPT, "--workers", "2", "--out", tmp_path)
    assert done.returncode == 0, done.stderr
    assert "2 local workers" in done.stdout
    assert_same_results(swept, tmp_path)


def test_sweep_results_do_not_depend_on_the_backend(swept: Path, tmp_path: Path) -> None:
    if importlib.util.find_spec("ray") is None:
        pytest.skip("ray is not installed (pip install 'ray>=2.9'); the Ray backend is untested")
    done = run_compare(*SWEPT, "--workers", "2", "--backend", "ray", "--out", tmp_path)
    assert done.returncode == 0, done.stderr
    assert_same_results(swept, tmp_path)


def test_a_swept_study_resumes_and_takes_more_values(
    swept: Path, tmp_path: Path, capsys: Any
) -> None:
    base = [*TINY[:-4], "--steps", "30", "--workers", "1", "--out", str(tmp_path)]
    # 1.0 and 1 are one value of tau: the config normalises it
    assert compare.main([*base, "--trials", "1", "--sweep", "tau=1.0"]) == 0
    assert len(csv_rows(tmp_path)) == 2
    assert compare.main([*base, "--trials", "2", "--sweep", "tau=1,5"]) == 0
    assert "6 to run" in capsys.readouterr().out
    assert_same_results(swept, tmp_path)
    assert json.loads((tmp_path / "study.json").read_text())["sweep"] == {"tau": [1.0, 5.0]}
    assert compare.main([*base, "--trials", "2", "--sweep", "tau=5,1"]) == 0
    assert "0 to run" in capsys.readouterr().out
    assert len(csv_rows(tmp_path)) == 8
    assert json.loads((tmp_path / "study.json").read_text())["sweep"] == {"tau": [1.0, 5.0]}

    # the swept fields are part of the study's identity
    assert compare.main([*base, "--trials", "2"]) == 2
    assert "swept over tau, not no field" in capsys.readouterr().err
    assert compare.main([*base, "--trials", "2", "--sweep", "collision_distance=1"]) == 2
    assert "swept over tau, not collision_distance" in capsys.readouterr().err
    assert compare.main([*SWEPT, "--workers", "1", "--out", str(tmp_path / "x")]) == 0
    assert compare.main([*TINY, "--workers", "1", "--out", str(tmp_path / "x")]) == 2
    unswept = tmp_path / "y"
    assert compare.main([*TINY, "--trials", "1", "--workers", "1", "--out", str(unswept)]) == 0
    assert compare.main([*SWEPT, "--workers", "1", "--out", str(unswept)]) == 2
    assert "swept over no field (no --sweep), not tau" in capsys.readouterr().err
    assert len(csv_rows(unswept)) == 2


def test_two_sweeps_run_every_combination_on_the_same_worlds(tmp_path: Path) -> None:
    argv = ["--policies", "random", "--agents", "3", "--sigma", "0", "--trials", "2", "--steps",
            "10", "--sweep", "tau=1,5", "--sweep", "collision_distance=1,4", "--workers", "1",
            "--out", str(tmp_path)]  # fmt: skip
    assert compare.main(argv) == 0
    rows = csv_rows(tmp_path)
    assert list(rows[0])[:6] == ["policy", "n_agents", "sigma", "tau", "collision_distance",
                                 "trial"]  # fmt: skip
    combos = {(r["tau"], r["collision_distance"], r["trial"]): r["seed"] for r in rows}
    assert sorted(combos) == sorted(
        (t, c, k) for t in ("1.0", "5.0") for c in ("1.0", "4.0") for k in ("0", "1")
    )
    for trial in ("0", "1"):
        assert len({seed for key, seed in combos.items() if key[2] == trial}) == 1
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert [e["sweep"] for e in summary["results"]] == [
        {"tau": t, "collision_distance": c} for t in (1.0, 5.0) for c in (1.0, 4.0)
    ]
    for field in ("tau", "collision_distance"):
        assert (tmp_path / "figures" / f"sensitivity_{field}.png").read_bytes()[:8] == PNG
    table = (tmp_path / "figures" / "sensitivity_collision_distance.md").read_text()
    assert (
        "| policy | n | sigma | tau | trials | collision_distance=1 | collision_distance=4 |"
        in table
    )
    assert "| random | 3 | 0 | 5 | 2 |" in table


def test_sensitivity_figure_and_table(swept: Path) -> None:
    figures = swept / "figures"
    figure = figures / "sensitivity_tau.png"
    assert figure.read_bytes()[:8] == PNG and figure.stat().st_size > 1000
    table = (figures / "sensitivity_tau.md").read_text()
    assert "| policy | n | sigma | trials | tau=1 | tau=5 |" in table
    summary = json.loads((swept / "summary.json").read_text())
    stat = {(e["policy"], e["sweep"]["tau"]): e["metrics"]["mean_uncertainty"]
            for e in summary["results"]}  # fmt: skip
    cells = [f"{stat['idc', t]['mean']:.3f} ± {stat['idc', t]['ci95']:.3f}" for t in (1.0, 5.0)]
    assert f"| idc | 6 | 0 | 2 | {cells[0]} | {cells[1]} |" in table
    assert "agent-agent collisions per trial" in table
    # the time-series figures once per swept value, the collision table over all of them
    for value in ("tau=1", "tau=5"):
        assert (figures / value / "idc_vs_random.png").read_bytes()[:8] == PNG
    assert "n=6, sigma=0, tau=5" in (figures / "collisions.md").read_text()


def test_plot_only_redraws_a_sweep(swept: Path, capsys: Any) -> None:
    figure = swept / "figures" / "sensitivity_tau.png"
    figure.unlink()
    assert compare.main(["--plot-only", "--out", str(swept)]) == 0
    assert figure.read_bytes()[:8] == PNG
    assert "M'[eta] (mean ± 95% CI over trials) against tau" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("text", "values"),
    [
        ("tau=1,5,10,20", ("1.0", "5.0", "10.0", "20.0")),
        ("tau=1,1.0,5", ("1.0", "5.0")),  # one value, as the config normalises it
        ("grid=[10,5],[20, 10]", ("[10,5]", "[20,10]")),
        ("map_sharing=none, perceived", ("none", "perceived")),
        ("neighbor_radius=null,8", ("null", "8.0")),
    ],
)
def test_sweep_values_parse_like_set(text: str, values: tuple[str, ...]) -> None:
    ((field, texts),) = compare.parse_sweep([text], {}, "default", 6, 0.0)
    assert field == text.partition("=")[0] and texts == values


def test_swept_values_round_trip_through_the_csv_text() -> None:
    for value in ["perceived", "1", "a,b", "", 1, 1.5, [10, 5], None, True, {"a": 1}]:
        text = study_results.sweep_cell(value)
        back = study_results.sweep_value(text)
        assert back == value and type(back) is type(value), (value, text)
    assert study_results.sweep_cell("perceived") == "perceived"  # a plain string stays plain
    assert compare.split_values('"a,b",[1,2],{"c": [3,4]},x') == ['"a,b"', "[1,2]",
                                                                   '{"c": [3,4]}', "x"]  # fmt: skip
    # a string that reads as a number ("1") and that number (1) do not share a file name
    one = (("f", study_results.sweep_cell("1")),)
    other = (("f", study_results.sweep_cell(1)),)
    assert study_results.point_slug(one) != study_results.point_slug(other)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--sweep", "n_agents=3,4"], "--sweep n_agents: use --agents for it"),
        (["--sweep", "sigma=1,2"], "--sweep sigma: use --sigma for it"),
        (["--sweep", "max_cycles=10,20"], "--sweep max_cycles: use --steps for it"),
        (["--sweep", "max_steps=10"], "--sweep max_steps: use --steps for it"),
        (["--sweep", "preset=default,obstacles"], "--sweep preset: use --preset for it"),
        (["--sweep", "not_a_field=1,2"], "unknown config field(s) 'not_a_field'"),
        (["--sweep", "tau=1,-1"], "--sweep tau=-1: invalid config field `tau`"),
        (["--sweep", "map_sharing=none,everyone"], "--sweep map_sharing=everyone:"),
        (["--sweep", "tau"], "expected FIELD=V1,V2,..."),
        (["--sweep", "=1,2"], "expected FIELD=V1,V2,..."),
        (["--sweep", "tau=1,,5"], "empty value"),
        (["--sweep", "tau="], "empty value"),
        (["--sweep", "tau=1", "--sweep", "tau=5"], "--sweep tau given twice"),
        (["--sweep", "tau=1,5", "--set", "tau=3"], "--sweep tau: also given with --set"),
        # the config takes it, the policy does not: still before any trial
        (["--sweep", "action_mode=hybrid,control"], "IdcPolicy needs"),
    ],
)
def test_bad_sweep_is_one_error_line_before_any_trial(
    tmp_path: Path, capsys: Any, extra: list[str], message: str
) -> None:
    argv = [*TINY, "--workers", "1", "--out", str(tmp_path / "out"), *extra]
    assert compare.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and message in err, err
    assert not (tmp_path / "out").exists()


def test_bad_sweep_from_the_command_line_exits_with_2(tmp_path: Path) -> None:
    done = run_compare(*TINY, "--sweep", "sigma=1,2", "--out", tmp_path / "out")
    assert done.returncode == 2
    assert done.stderr == "error: --sweep sigma: use --sigma for it\n"
    assert not (tmp_path / "out").exists()


def test_record_names_a_sweep_value(swept: Path, tmp_path: Path, capsys: Any) -> None:
    pytest.importorskip("PIL.Image")
    out = tmp_path / "out"
    shutil.copytree(swept, out)
    argv = [*SWEPT, "--policies", "random", "--workers", "1", "--out", str(out), "--record", "1"]
    assert compare.main(argv) == 0
    assert "recorded 2 trials" in capsys.readouterr().out
    assert sorted(p.name for p in (out / "recordings").iterdir()) == [
        "random_n6_s0_tau=1_t0.gif",
        "random_n6_s0_tau=5_t0.gif",
    ]


# ------------------------------------------------------------------------------ idc-paper
def test_idc_and_idc_paper_run_side_by_side_on_the_same_worlds(tiny: Path, tmp_path: Path) -> None:
    """Each policy name's env gets its planner_variant: idc stays the tiny study's idc."""
    argv = [*TINY, "--policies", "idc", "idc-paper", "--workers", "1", "--out", str(tmp_path)]
    assert compare.main(argv) == 0
    rows = {(r["policy"], r["trial"]): r for r in csv_rows(tmp_path)}
    before = {(r["policy"], r["trial"]): r for r in csv_rows(tiny)}
    for trial in ("0", "1"):
        assert rows["idc", trial]["seed"] == rows["idc-paper", trial]["seed"]
        assert rows["idc", trial]["mean_uncertainty"] == before["idc", trial]["mean_uncertainty"]
    assert any(
        rows["idc", t]["mean_distance_travelled"] != rows["idc-paper", t]["mean_distance_travelled"]
        for t in ("0", "1")
    )  # a different planner drives


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--policies", "idc-paper", "--set", "planner_variant=tuned"],
         "policy 'idc-paper' runs with planner_variant='paper', but --set gives"),
        (["--policies", "idc", "--sweep", "planner_variant=tuned,paper"],
         "policy 'idc' runs with planner_variant='tuned', but --sweep gives"),
    ],
)  # fmt: skip
def test_a_field_the_policy_name_fixes_cannot_be_set_otherwise(
    tmp_path: Path, capsys: Any, extra: list[str], message: str
) -> None:
    argv = [*TINY, "--workers", "1", "--out", str(tmp_path / "out"), *extra]
    assert compare.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------------------ interruptions
def run_patched(setup: str, *args: str | Path) -> subprocess.CompletedProcess[str]:
    """The runner in a fresh interpreter, after ``setup`` (Python) has run there."""
    code = "\n".join(
        [
            "import sys",
            f"sys.path.insert(0, {str(BASELINES)!r})",
            setup,
            "import compare",
            f"sys.exit(compare.main({[str(a) for a in args]!r}))",
        ]
    )
    return subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
        cwd=BASELINES,  # not the checkout, whose source folder would shadow the installed package
    )


def test_ctrl_c_during_the_figures_exits_as_during_the_trials(tmp_path: Path) -> None:
    """A real SIGINT while the figures are drawn: the trials' one line and status 130, no
    traceback (it was a KeyboardInterrupt traceback and status -2); the trials are kept."""
    setup = (
        "import os, signal, time, study_figures\n"
        # Ctrl-C as in a terminal: a shell's background job (a CI runner's, say) starts its
        # children with SIGINT ignored, and Python then installs no handler for it
        "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
        # the handler runs at the interpreter's next check, which a sleep makes certain
        "study_figures.make_figures = lambda *a, **k: (os.kill(os.getpid(), signal.SIGINT), "
        "time.sleep(60))"
    )
    done = run_patched(setup, *TINY, "--workers", "1", "--out", tmp_path)
    assert done.returncode == 130, done.stderr
    assert done.stderr.strip().splitlines() == [compare.INTERRUPTED], done.stderr
    assert len(csv_rows(tmp_path)) == 4
    again = run_compare(*TINY, "--workers", "1", "--out", tmp_path)  # resumes: nothing to run
    assert again.returncode == 0, again.stderr
    assert "0 to run" in again.stdout and (tmp_path / "figures" / "collisions.md").exists()


def test_ctrl_c_while_a_figure_is_drawn_between_trials(tiny: Path, tmp_path: Path) -> None:
    """The figures are drawn while the trials run: a Ctrl-C then is one during the trials
    (one line, status 130, the finished trials kept, a rerun completes them)."""
    setup = (
        "import os, signal, time, study_figures\n"
        "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
        "study_figures.draw_series_figure = lambda *a, **k: (os.kill(os.getpid(), "
        "signal.SIGINT), time.sleep(60))"
    )
    done = run_patched(setup, *TINY, "--workers", "1", "--out", tmp_path)
    assert done.returncode == 130, done.stderr
    assert done.stderr.strip().splitlines() == [compare.INTERRUPTED], done.stderr
    assert 2 <= len(csv_rows(tmp_path)) < 4  # IDC's two trials at least: the figures read them
    again = run_compare(*TINY, "--workers", "1", "--out", tmp_path)
    assert again.returncode == 0, again.stderr
    assert_same_results(tiny, tmp_path)


def test_ctrl_c_during_plot_only_is_one_line(
    tiny: Path, tmp_path: Path, capsys: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    study_figures = importlib.import_module("study_figures")

    def interrupted(*_: Any, **__: Any) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(study_figures, "make_figures", interrupted)
    shutil.copytree(tiny, tmp_path / "out")
    assert compare.main(["--plot-only", "--out", str(tmp_path / "out")]) == 130
    assert capsys.readouterr().err == compare.INTERRUPTED + "\n"


# ------------------------------------------------------------------------------ scheduling
def test_each_round_runs_the_figures_inputs_first_then_the_dearest_first(tmp_path: Path) -> None:
    """The chunks that start at the same trial form a round (an interrupted study has results
    everywhere); within it the groups the figures read come first (IDC everywhere, the others
    at IDC's lowest sigma: drawn while the rest runs), each part dearest first (both workers
    finish together)."""
    args = ["--policies", "random", "idc", "greedy", "--agents", "6", "10", "--sigma", "0", "2",
            "--trials", "3", "--steps", "30", "--out", str(tmp_path)]  # fmt: skip
    study = compare.study_from_args(compare.parse_args(args))
    tasks = compare.pending_tasks(study, set(), 1)
    trials = sorted((compare.task_group(t)[:3], k) for t in tasks for k, _ in t["trials"])
    assert trials == sorted(((p, n, s), k) for p in ("random", "idc", "greedy") for n in (6, 10)
                            for s in (0.0, 2.0) for k in range(3))  # fmt: skip
    firsts = [t["trials"][0][0] for t in tasks]
    assert firsts == sorted(firsts) and len(set(firsts)) == 2  # chunks of 2: two rounds
    for first in set(firsts):
        round_ = [t for t in tasks if t["trials"][0][0] == first]
        groups = [compare.task_group(t) for t in round_]
        read = [policy == "idc" or sigma == 0.0 for policy, _, sigma, _ in groups]
        assert read == sorted(read, reverse=True) and read.count(True) == 8
        for part in (True, False):
            costs = [compare.chunk_cost(t) for t, r in zip(round_, read, strict=True) if r == part]
            assert costs == sorted(costs, reverse=True)
        assert compare.task_group(round_[0])[:2] == ("idc", 10)


def test_the_order_of_the_work_changes_no_result(
    tiny: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The tiny study's chunks run in the reverse order: the same rows, series and figures."""
    pending = compare.pending_tasks
    monkeypatch.setattr(compare, "pending_tasks", lambda *a: pending(*a)[::-1])
    assert compare.main([*TINY, "--workers", "1", "--out", str(tmp_path)]) == 0
    assert_same_results(tiny, tmp_path)
    for png in (tiny / "figures").glob("*.png"):
        assert png.read_bytes() == (tmp_path / "figures" / png.name).read_bytes(), png.name


@pytest.mark.parametrize("sweep", [[], ["--sweep", "tau=1,5"]])
def test_figures_are_drawn_while_the_trials_run_as_plot_only_draws_them(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, sweep: list[str]
) -> None:
    """Each series figure is drawn once, as soon as the groups it reads are finished: before
    the chunks that no figure reads (random and lawnmower at sigma 2), which run last, and not
    again by the report; it is the file --plot-only draws from the saved results."""
    figures = importlib.import_module("study_figures")
    draw, run_chunk = figures.draw_series_figure, compare.run_chunk
    ran: list[dict[str, Any]] = []
    drawn: list[tuple[str, int]] = []  # figure, chunks run before it was drawn

    def chunk(task: dict[str, Any]) -> Any:
        ran.append(task)
        return run_chunk(task)

    def drawing(path: Path, *args: Any) -> Any:
        drawn.append((path.as_posix().rsplit("/figures/", 1)[1], len(ran)))
        return draw(path, *args)

    monkeypatch.setattr(compare, "run_chunk", chunk)  # one worker: chunks run in this process
    monkeypatch.setattr(figures, "draw_series_figure", drawing)
    out = tmp_path / "out"
    args = ["--policies", "idc", "random", "lawnmower", "--agents", "6", "8", "--sigma", "0", "2",
            "--trials", "2", "--steps", "30", "--workers", "1", *sweep]  # fmt: skip
    assert compare.main([*args, "--out", str(out)]) == 0
    unread = [t["policy"] != "idc" and t["config"]["sigma"] == 2.0 for t in ran]
    assert unread == sorted(unread) and unread.count(True) == 4 * (2 if sweep else 1)
    points = ["tau=1/", "tau=5/"] if sweep else [""]
    names = [name for name, _, _ in figures.SERIES_FIGURES]
    assert sorted(f for f, _ in drawn) == sorted(p + name for p in points for name in names)
    assert all(before <= unread.index(True) for _, before in drawn), drawn

    again = tmp_path / "again"
    shutil.copytree(out, again)
    shutil.rmtree(again / "figures")
    drawn.clear()
    assert compare.main(["--plot-only", "--out", str(again)]) == 0
    assert len(drawn) == len(points) * len(names)  # --plot-only draws them all
    pngs = sorted((out / "figures").rglob("*.png"))
    assert len(pngs) == len(points) * len(names) + (1 if sweep else 0)  # sensitivity_tau.png
    for png in pngs:
        assert png.read_bytes() == (again / png.relative_to(out)).read_bytes(), png


class _Recording:
    """Stands in for a series store: records which of ``groups`` a figure reads."""

    def __init__(self, groups: list[tuple[str, int, float]]) -> None:
        self.groups, self.read = set(groups), set()

    def stacked(self, policy: str, n: int, sigma: float, name: str) -> np.ndarray | None:
        if (policy, n, sigma) not in self.groups:
            return None
        self.read.add((policy, n, sigma))
        width = 200 if name.startswith("cell_") else 5
        return np.linspace(0.0, 1.0, 3 * width).reshape(3, width) + n + sigma

    def time(self, policy: str, n: int, sigma: float) -> np.ndarray | None:
        if (policy, n, sigma) not in self.groups:
            return None
        self.read.add((policy, n, sigma))
        return np.arange(5.0)


def test_each_figure_reads_only_the_groups_it_waits_for() -> None:
    """``figure_inputs`` says which groups a figure reads, so that it is drawn only once they
    are finished: it must cover every group the drawer reads."""
    import matplotlib.pyplot as plt

    figures = importlib.import_module("study_figures")
    groups = [(p, n, s) for p in ("idc", "random", "greedy") for n in (6, 8, 10)
              for s in (0.0, 2.0, 4.0)]  # fmt: skip
    groups.remove(("idc", 10, 0.0))  # IDC's lowest sigma at n = 10 is 2
    groups = [g for g in groups if g[:2] != ("random", 8)]  # no random at n = 8
    for name, draw, _ in figures.SERIES_FIGURES:
        store = _Recording(groups)
        figure = draw(groups, store)
        plt.close(figure)
        inputs = figures.figure_inputs(name, groups)
        assert store.read and store.read <= inputs, name
    assert figures.figure_inputs("idc_vs_random.png", groups) == {
        *((p, 6, 0.0) for p in ("idc", "random", "greedy")),
        *((p, 10, 2.0) for p in ("idc", "random", "greedy")),
    }


def test_the_study_never_imports_torch(tmp_path: Path) -> None:
    """The runner and the learned policies' rollouts need no deep-learning framework: torch
    alone takes seconds to import."""
    shipped = importlib.import_module("coopsearch_env.learned").shipped_path
    policies = [p for p in ("learned", "learned-hybrid") if shipped(p).is_file()]
    setup = (
        "import atexit, sys\n"
        "atexit.register(lambda: print('imported:', sorted(m for m in ('torch', 'tensorflow', "
        "'jax') if m in sys.modules)))"
    )
    args = ["--policies", "idc", "random", *policies, "--agents", "6", "--sigma", "0",
            "--trials", "1", "--steps", "10", "--workers", "1", "--out", tmp_path]  # fmt: skip
    done = run_patched(setup, *args)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-1] == "imported: []"


# ------------------------------------------------------------------------------ dependencies
@pytest.mark.parametrize(
    ("missing", "extra", "message"),
    [
        (["matplotlib"], [],
         'matplotlib (the figures) is not installed: pip install "coopsearch-env[experiments]"'),
        (["ray"], ["--backend", "ray"],
         'ray (--backend ray) is not installed: pip install "coopsearch-env[ray]"'),
        (["matplotlib", "ray"], ["--backend", "ray"],
         "matplotlib (the figures) is not installed; ray (--backend ray) is not installed: "
         'pip install "coopsearch-env[experiments,ray]"'),
        (["PIL"], ["--record", "1"],
         "--record: recording needs Pillow: pip install 'coopsearch-env[experiments]'"),
    ],
)  # fmt: skip
def test_a_missing_extra_is_one_error_line_before_any_trial(
    tmp_path: Path,
    capsys: Any,
    monkeypatch: pytest.MonkeyPatch,
    missing: list[str],
    extra: list[str],
    message: str,
) -> None:
    for name in missing:
        monkeypatch.setitem(sys.modules, name, None)  # `import name` fails
    out = tmp_path / "out"
    assert compare.main([*TINY, "--workers", "1", "--out", str(out), *extra]) == 2
    assert capsys.readouterr().err == f"error: {message}\n"
    assert not out.exists()  # no trial ran, nothing was written


def test_plot_only_without_matplotlib_is_one_error_line(
    tiny: Path, tmp_path: Path, capsys: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    shutil.copytree(tiny, tmp_path / "out")
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    assert compare.main(["--plot-only", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert (
        err.startswith("error: matplotlib (the figures) is not installed") and err.count("\n") == 1
    )


# ------------------------------------------------------------------------------ figures
class _Series:
    """Stands in for a series store: mean uncertainty curves per policy (3 trials each)."""

    def __init__(self, curves: dict[str, np.ndarray]) -> None:
        self.curves = curves

    def stacked(self, policy: str, n: int, sigma: float, name: str) -> np.ndarray | None:
        curve = self.curves.get(policy)
        return None if curve is None else np.stack([curve, curve + 0.01, curve - 0.01])

    def time(self, policy: str, n: int, sigma: float) -> np.ndarray | None:
        return np.arange(5.0) if policy in self.curves else None


def test_a_curve_that_coincides_with_an_earlier_one_is_drawn_dashed_over_it() -> None:
    """learned-hybrid, which always plans, has exactly IDC's curve: drawn solid after it, it
    hid IDC's line."""
    import matplotlib.pyplot as plt

    figures = importlib.import_module("study_figures")
    falling = np.linspace(0.6, 0.3, 5)
    store = _Series({"idc": falling, "random": falling + 0.2, "learned-hybrid": falling.copy()})
    groups = [(p, 6, 0.0) for p in ("idc", "random", "learned-hybrid")]
    figure = figures._idc_against_random(groups, store)
    lines = {line.get_label(): line for line in figure.axes[0].get_lines()}
    assert set(lines) == {
        "idc (3 trials)",
        "random (3 trials)",
        "learned-hybrid (3 trials; the same curve as idc)",
    }
    assert lines["idc (3 trials)"].get_linestyle() == "-"
    assert lines["random (3 trials)"].get_linestyle() == "-"
    assert lines["learned-hybrid (3 trials; the same curve as idc)"].get_linestyle() == "--"
    plt.close(figure)


def test_coinciding_sensitivity_lines_are_told_apart(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    figures = importlib.import_module("study_figures")
    rows = [
        {"policy": p, "n_agents": 6, "sigma": 0.0, "tau": tau, "trial": t,
         "mean_uncertainty": 0.5 - 0.01 * tau + (0.1 if p == "random" else 0.0) + 0.001 * t}
        for p in ("idc", "random", "learned-hybrid") for tau in (1.0, 5.0) for t in range(3)
    ]  # fmt: skip
    import matplotlib.pyplot as plt

    shown: list[Any] = []
    close = plt.close
    monkeypatch.setattr(plt, "close", shown.append)  # keep the figure open to look at it
    path = figures.sensitivity_figure(
        tmp_path / "s.png", rows, "tau", ["idc", "random", "learned-hybrid"], {"tau": [1.0, 5.0]}
    )
    assert path == tmp_path / "s.png" and path.stat().st_size > 1000
    (figure,) = shown
    labels = [text.get_text() for text in figure.axes[0].get_legend().get_texts()]
    assert labels == ["idc", "random", "learned-hybrid (the same as idc)"]
    close(figure)
