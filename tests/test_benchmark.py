"""``baselines/benchmark.py``: it runs (briefly) with the installed mpe2, takes simple_spread
under either of its names, shows a failing child's real error, and measures the batched vector
env, its SB3 adapter and VMAS beside them (or says VMAS was skipped)."""

from __future__ import annotations

import importlib
import importlib.metadata
import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest

import coopsearch_env
from coopsearch_env import _core

BASELINES = Path(__file__).resolve().parents[1] / "baselines"
SCRIPT = BASELINES / "benchmark.py"
sys.path.insert(0, str(BASELINES))
benchmark = importlib.import_module("benchmark")


def test_quick_run_measures_every_case(tmp_path: Path) -> None:
    run = subprocess.run(
        [sys.executable, str(SCRIPT), "--quick", "--agents", "2", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert run.returncode == 0, run.stderr
    (row,) = json.loads((tmp_path / "benchmark.json").read_text())
    assert row["n_agents"] == 2
    assert row["mpe2_module"] in {f"mpe2.{name}" for name in benchmark.MPE_SPREAD_MODULES}
    optional = {"sb3_agent_steps_per_s", "vmas_discovery_steps_per_s"}
    rates = [key for key in row if key.endswith("_per_s") and key not in optional]
    assert len(rates) == 8
    assert row["core_obs_agent_steps_per_s"] == pytest.approx(2 * row["core_obs_steps_per_s"])
    for key in [*rates, "speedup_vs_mpe2", "core_state_bytes"]:
        assert row[key] > 0, key
    assert f"mpe2 module: {row['mpe2_module']}" in run.stdout
    # the batched cases: every thread count with both copy modes, in the table too
    assert row["num_envs"] == benchmark.QUICK_VECTOR_ENVS
    cases = {(v["num_threads"], v["copy"]): v for v in row["vector_env"]}
    assert set(cases) == {(t, c) for t in benchmark.VECTOR_THREADS for c in (False, True)}
    vmas = row["vmas_discovery_steps_per_s"]
    for (threads, copy), v in cases.items():
        assert v["env_steps_per_s"] > 0
        assert v["agent_steps_per_s"] == pytest.approx(2 * v["env_steps_per_s"])
        assert v["speedup_vs_parallel_env"] == pytest.approx(
            v["env_steps_per_s"] / row["parallel_env_steps_per_s"]
        )
        assert v["share_of_core_obs"] == pytest.approx(
            v["env_steps_per_s"] / row["core_obs_steps_per_s"]
        )
        if vmas is None:
            assert v["speedup_vs_vmas"] is None
        else:
            assert v["speedup_vs_vmas"] == pytest.approx(v["env_steps_per_s"] / vmas)
        plural = "s" if threads > 1 else ""
        assert f"vector_env {threads} thread{plural}, copy={copy}" in run.stdout
    # SB3 and VMAS: measured where installed, otherwise a printed note
    sb3_installed = importlib.util.find_spec("stable_baselines3") is not None
    assert (row["sb3_agent_steps_per_s"] is not None) == sb3_installed
    if sb3_installed:
        assert row["sb3_agent_steps_per_s"] > 0
    (sb3_line,) = [line for line in run.stdout.splitlines() if "SB3 VecEnv rollout" in line]
    assert ("skipped" in sb3_line) != sb3_installed
    (vmas_line,) = [line for line in run.stdout.splitlines() if "VMAS discovery (CPU)" in line]
    if vmas is None:
        assert row["vmas_note"].startswith("skipped: ")
        assert row["vmas_note"] in vmas_line
    else:
        assert vmas > 0
        assert row["vmas_note"] == "measured"
        assert "skipped" not in vmas_line


def test_vmas_is_skipped_with_a_reason_when_missing(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "vmas", None)  # import vmas fails
    note = benchmark.time_vmas_discovery(2, num_envs=4, steps=1, seed=0)
    assert isinstance(note, str)
    assert note.startswith("skipped: vmas is not installed")


def test_bench_core_times_the_observation_writes_when_asked() -> None:
    # 24 agents with a 1 m sensor on a 160 x 80 grid: writing the observations (307,200 map
    # cells a step) costs about 3.4 times the step itself (measured at load 3), so a run that
    # writes them must take clearly longer (best of three each).
    config = coopsearch_env.CoopSearchConfig.from_kwargs(
        n_agents=24, grid=(160, 80), sensor_radius=1.0
    ).to_core_json()
    plain = min(_core.bench_core(config, 200, 0) for _ in range(3))
    written = min(_core.bench_core(config, 200, 0, observations=True) for _ in range(3))
    assert written > 2 * plain, (plain, written)
    with pytest.raises(TypeError):
        _core.bench_core(config, 10, 0, True)  # type: ignore[misc]  # keyword only
    with pytest.raises(ValueError, match="n_agents"):
        _core.bench_core('{"n_agents": 0}', 10, 0, observations=True)


def test_vector_env_rate_for_both_copy_modes() -> None:
    for copy in (False, True):
        assert (
            benchmark.time_vector_env(2, num_envs=4, steps=2, seed=0, num_threads=1, copy=copy) > 0
        )


def test_makes_simple_spread_of_the_installed_mpe2() -> None:
    # mpe2 1.2 has only simple_spread_v4; the benchmark asked for simple_spread_v3
    env = benchmark.make_mpe(2)
    env.reset(seed=0)
    assert len(env.possible_agents) == 2
    env.step({agent: env.action_space(agent).sample() for agent in env.agents})
    env.close()


def test_falls_back_to_simple_spread_v3(monkeypatch: pytest.MonkeyPatch) -> None:
    # mpe2 before 1.2 (the one pip installs on Python 3.10): simple_spread_v3 only
    old = ModuleType("mpe2.simple_spread_v3")
    monkeypatch.setitem(sys.modules, "mpe2.simple_spread_v4", None)  # import of it fails
    monkeypatch.setitem(sys.modules, "mpe2.simple_spread_v3", old)
    assert benchmark.mpe_spread() is old


def test_names_the_modules_it_tried() -> None:
    version = importlib.metadata.version("mpe2")
    with pytest.raises(benchmark.BenchmarkError, match=rf"mpe2 {version} has none of .*_v9, .*_v8"):
        benchmark.mpe_spread(("simple_spread_v9", "simple_spread_v8"))


def test_a_broken_module_is_not_mistaken_for_a_missing_name(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # simple_spread_v4 exists but one of its imports fails: that error, not a fallback
    def broken(name: str) -> ModuleType:
        raise ModuleNotFoundError("No module named 'pygame'", name="pygame")

    monkeypatch.setattr(benchmark.importlib, "import_module", broken)
    with pytest.raises(ModuleNotFoundError, match="pygame"):
        benchmark.mpe_spread()


def test_a_failing_child_shows_its_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(benchmark.BenchmarkError, match="make_nothing") as info:
        benchmark.memory_per_instance("nothing", 2, count=1)
    assert "exit status 1" in str(info.value)
    assert "Traceback" in capsys.readouterr().err  # the child's whole traceback


def test_script_reports_a_failure_in_one_line(tmp_path: Path) -> None:
    # an mpe2 with neither name (an empty package shadowing the installed one): a clear
    # message and exit status 1, no traceback
    (tmp_path / "mpe2").mkdir()
    (tmp_path / "mpe2" / "__init__.py").write_text("")
    run = subprocess.run(
        [sys.executable, str(SCRIPT), "--quick", "--agents", "2", "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
        env={**os.environ, "PYTHONPATH": str(tmp_path)},
    )
    assert run.returncode == 1
    assert run.stderr.strip().startswith("benchmark.py: mpe2 ")
    assert "simple_spread_v4, simple_spread_v3" in run.stderr
    assert "Traceback" not in run.stderr


def test_scaling_runs_briefly_and_writes_every_case(tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, str(BASELINES / "scaling.py"), "--quick", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr
    rows = json.loads((tmp_path / "scaling.json").read_text())
    assert [(r["axis"], r["n_agents"], r["grid"]) for r in rows] == [
        ("n", 3, [20, 10]),
        ("n", 6, [20, 10]),
        ("grid", 6, [20, 10]),
        ("grid", 6, [40, 20]),
    ]
    for row in rows:
        assert all(row[k] > 0 for k in ("core_obs", "vector_env", "planner"))
    assert "| n | 3 |" in done.stdout
