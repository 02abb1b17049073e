"""The scenario-suite study ``baselines/suite.py``: one compare study per preset, one report."""

from __future__ import annotations

import importlib
import math
import sys
from pathlib import Path

import pytest

BASELINES = Path(__file__).resolve().parents[1] / "baselines"
sys.path.insert(0, str(BASELINES))
suite = importlib.import_module("suite")
study_results = importlib.import_module("study_results")


def test_detection_time_counts_a_missed_target_as_the_whole_episode() -> None:
    row = {"targets_detected": 6.0, "mean_time_to_first_detection": 10.0, "time": 200.0}
    # (6 * 10 + 2 * 200) / 8
    assert study_results.detection_time(row, 8) == pytest.approx(57.5)
    none = {"targets_detected": 0.0, "mean_time_to_first_detection": math.nan, "time": 200.0}
    assert study_results.detection_time(none, 8) == 200.0


def test_a_tiny_suite_writes_one_table_per_preset_from_its_compare_studies(tmp_path: Path) -> None:
    argv = ["--presets", "cluttered", "moving", "--policies", "idc", "random", "--agents", "4"]
    argv += ["--trials", "2", "--steps", "40", "--workers", "1", "--out", str(tmp_path)]
    assert suite.main(argv) == 0
    report = (tmp_path / "suite.md").read_text()
    assert "## cluttered" in report and "## moving" in report and "## default" not in report
    for preset in ("cluttered", "moving"):
        rows = study_results.read_rows(tmp_path / preset / "trials.csv")
        assert sorted({r["policy"] for r in rows}) == ["idc", "random"]
        assert len(rows) == 4
        # every row of the table is the mean of that preset's trials
        for policy in ("idc", "random"):
            mine = [r["mean_uncertainty"] for r in rows if r["policy"] == policy]
            assert f"| 4 | {policy} | {sum(mine) / 2:.3f} ± " in report
    assert report.count("M'[eta]: **") == 2  # a leader per preset and setting


def test_unknown_presets_are_refused_naming_the_allowed_ones(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with pytest.raises(SystemExit):
        suite.main(["--presets", "moon"])
    err = capsys.readouterr().err
    assert "moon" in err and "cluttered" in err and "hotspots" in err


def test_paired_difference_pairs_trials_by_world_seed() -> None:
    rows = [
        {"policy": "a", "seed": 1, "n_agents": 6, "m": 3.0},
        {"policy": "a", "seed": 2, "n_agents": 6, "m": 5.0},
        {"policy": "b", "seed": 2, "n_agents": 6, "m": 4.0},
        {"policy": "b", "seed": 1, "n_agents": 6, "m": 1.0},
        {"policy": "b", "seed": 3, "n_agents": 6, "m": 0.0},  # no partner: left out
        {"policy": "a", "seed": 1, "n_agents": 10, "m": 9.0},  # another setting
    ]
    diff = suite.paired_difference(rows, 6, "m", "a", "b")
    # pairs by seed: 3 - 1 and 5 - 4
    assert diff["n"] == 2 and diff["mean"] == pytest.approx(1.5)
