"""``baselines/repeated.py``: repeated timing rounds summarised as median and bootstrap interval,
and the ``--repeats`` option of ``scaling.py`` that uses it."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

BASELINES = Path(__file__).resolve().parents[1] / "baselines"
sys.path.insert(0, str(BASELINES))
repeated = importlib.import_module("repeated")


def test_medians_take_each_figure_over_the_rounds_and_keep_the_rest() -> None:
    rounds = [
        [{"n": 6, "rate": 3.0, "cases": [{"threads": 1, "x": 10.0}, {"threads": 2, "x": 1.0}]}],
        [{"n": 6, "rate": 1.0, "cases": [{"threads": 1, "x": 30.0}, {"threads": 2, "x": 2.0}]}],
        [{"n": 6, "rate": 2.0, "cases": [{"threads": 1, "x": 20.0}, {"threads": 2, "x": 9.0}]}],
    ]
    assert repeated.medians(rounds) == [
        {"n": 6, "rate": 2.0, "cases": [{"threads": 1, "x": 20.0}, {"threads": 2, "x": 2.0}]}
    ]
    # an even count: the mean of the middle two, as numpy's median
    assert repeated.medians([{"r": 1.0}, {"r": 4.0}]) == {"r": 2.5}
    # integers (team sizes, byte counts) and strings are labels, kept from the first round
    assert repeated.medians([{"b": 7, "s": "a", "f": None}] * 2) == {"b": 7, "s": "a", "f": None}


def test_intervals_bracket_the_median_and_collapse_on_equal_rounds() -> None:
    values = [5.0, 1.0, 4.0, 2.0, 3.0]
    low, high = repeated.median_interval(values)
    assert 1.0 <= low <= 3.0 <= high <= 5.0
    assert low < high
    # every resample of five equal figures has the same median
    assert repeated.median_interval([2.5] * 5) == (2.5, 2.5)
    # a resample's median is always one of the figures (odd count), so both ends are figures
    assert low in values and high in values
    # reproducible: the draws are seeded
    assert repeated.median_interval(values) == (low, high)
    tree = repeated.intervals([{"n": 6, "r": v} for v in values])
    assert tree == {"n": None, "r": [low, high]}


def test_rounds_of_different_shapes_are_refused() -> None:
    with pytest.raises(ValueError, match="different lengths"):
        repeated.medians([[1.0, 2.0], [1.0]])


def test_with_interval_formats_median_and_ends() -> None:
    assert repeated.with_interval(12345.6, [12000.0, 13000.4]) == "12,346 [12,000, 13,000]"
    assert repeated.with_interval(0.5, None, ".0%") == "50%"


def test_scaling_repeats_writes_medians_with_intervals(tmp_path: Path) -> None:
    done = subprocess.run(
        [
            sys.executable,
            str(BASELINES / "scaling.py"),
            "--quick",
            "--repeats",
            "3",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr
    assert "round 3 of 3; load " in done.stdout
    rows = json.loads((tmp_path / "scaling.json").read_text())
    assert [r["value"] for r in rows] == [3, 6, "20x10", "40x20"]
    for row in rows:
        assert row["rounds"] == 3
        for key in ("core_obs", "vector_env", "planner"):
            low, high = row["ci95"][key]
            assert 0 < low <= row[key] <= high
    # the table gives each figure with its interval
    assert np.isfinite(rows[0]["core_obs"])
    assert f"{rows[0]['core_obs']:,.0f} [" in done.stdout


def test_benchmark_reports_each_headline_figure_with_its_interval(
    capsys: pytest.CaptureFixture[str],
) -> None:
    benchmark = importlib.import_module("benchmark")

    def row(scale: float) -> dict[str, object]:
        case = {
            "num_threads": 1,
            "copy": False,
            "env_steps_per_s": 1000.0 * scale,
            "share_of_core_obs": 0.5 * scale,
            "speedup_vs_vmas": None,
        }
        figures = dict.fromkeys(
            [
                "parallel_env_agent_steps_per_s",
                "core_agent_steps_per_s",
                "core_obs_agent_steps_per_s",
                "mpe2_simple_spread_steps_per_s",
                "speedup_vs_mpe2",
                "idc_team_steps_per_s",
                "sb3_agent_steps_per_s",
            ],
            100.0 * scale,
        )
        return {"n_agents": 6, **figures, "vmas_discovery_steps_per_s": None, "vector_env": [case]}

    rounds = [[row(1.0)], [row(2.0)], [row(3.0)]]
    (summary,) = repeated.medians(rounds)
    (summary["ci95"],) = repeated.intervals(rounds)
    summary["rounds"] = 3
    benchmark.report_intervals([summary])
    out = capsys.readouterr().out
    assert "Median of 3 rounds" in out
    assert "core with observations agent-steps/s       200 [100, 300]" in out
    assert "2,000 [1,000, 3,000] env-steps/s, of core+obs 100% [50%, 150%]" in out
    assert "VMAS" not in out  # not measured, so not reported
