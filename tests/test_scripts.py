"""The scripts in ``baselines/`` check what they need before doing any work: a missing extra
is one error line naming it, and nothing runs or is written. Also the error for a policy name
that no form accepts."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path
from typing import Any

import pytest

import coopsearch_env
from coopsearch_env.policies import BUILTIN_POLICIES, LEARNED_POLICIES, POLICIES, make_policy

BASELINES = Path(__file__).resolve().parents[1] / "baselines"
if str(BASELINES) not in sys.path:
    sys.path.insert(0, str(BASELINES))


# ------------------------------------------------------------------------------ policy names
def test_the_unknown_policy_error_lists_every_accepted_form() -> None:
    env = coopsearch_env.parallel_env(n_agents=2)
    with pytest.raises(ValueError, match="unknown policy 'lawnmover'") as info:
        make_policy("lawnmover", env, 0)
    message = str(info.value)
    for name in (*BUILTIN_POLICIES, *LEARNED_POLICIES):
        assert name in message, name
    for form in (".npz actor exported by baselines/train.py", "'module:attr'", ".py file"):
        assert form in message, form
    env.close()


def test_the_scripts_take_their_policy_names_from_the_registry() -> None:
    """compare.py runs every registered policy by default, suite.py all but learned-hybrid,
    record.py titles each by its registry entry, and both --policies helps name every one."""
    compare, record, suite = script("compare"), script("record"), script("suite")
    assert compare.parse_args([]).policies == list(POLICIES)
    assert suite.parse_args([]).policies == [p for p in POLICIES if p != "learned-hybrid"]
    for name, spec in POLICIES.items():
        assert record.title_of(name) == spec.title and record.slug(name) == name
    for parser_of in (compare.parse_args, record.parse_args):
        with pytest.raises(SystemExit):
            parser_of(["--help"])
    for module in (compare, record):
        text = module.options.policy_help()
        assert all(name in text for name in POLICIES) and ".npz actor" in text


# ------------------------------------------------------------------------------ the options
def test_script_options_raise_the_scripts_error_with_the_option_named(
    capsys: pytest.CaptureFixture[str],
) -> None:
    options = script("script_options")

    class Bad(Exception):
        pass

    parser = options.script_parser("x.py", "The first line.\n\nMore.", Bad)
    options.add_agents(parser, [6])
    options.add_seed(parser, 0, "seed")
    options.add_trials(parser, None, "trials")
    options.add_workers(parser, None)
    assert parser.description == "The first line."
    with pytest.raises(Bad, match="--agents: invalid int value: 'many'"):
        parser.parse_args(["--agents", "many"])
    with pytest.raises(Bad, match="--seed"):
        parser.parse_args(["--seed", "-1"])
    args = parser.parse_args(["--trials", "3"])
    options.fill_defaults(args, {"trials": 500, "workers": 4}, {"workers": 1})
    assert (args.trials, args.workers, args.agents, args.seed) == (3, 1, [6], 0)
    args.workers = 0
    with pytest.raises(Bad, match=r"^--workers must be at least 1, got 0$"):
        options.require_at_least_one(args, ("trials", "workers"), Bad)
    assert options.report_error(Bad("two\n  lines")) == 2
    assert capsys.readouterr().err == "error: two lines\n"


def test_the_progress_bar_is_left_out_without_tqdm(monkeypatch: pytest.MonkeyPatch) -> None:
    options = script("script_options")
    assert isinstance(options.progress_bar(3, "trial", enabled=False), options.NoBar)
    hide(monkeypatch, "tqdm")
    with options.progress_bar(3, "trial") as bar:
        assert isinstance(bar, options.NoBar)
        bar.update(1)
    bar.close()


# ------------------------------------------------------------------------------ dependencies
def script(name: str) -> Any:
    """A script of ``baselines/`` as a module (imported once)."""
    return importlib.import_module(name)


def hide(monkeypatch: pytest.MonkeyPatch, *modules: str) -> None:
    """Make ``import module`` fail, as where the module is not installed."""
    for module in modules:
        monkeypatch.setitem(sys.modules, module, None)


def one_error_line(capsys: pytest.CaptureFixture[str], prefix: str) -> str:
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(prefix), captured.err
    assert "Traceback" not in captured.err
    return lines[0]


def test_record_without_pillow_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    hide(monkeypatch, "PIL")
    out = tmp_path / "out" / "episode.gif"
    assert script("record").main(["--policy", "idc", "--steps", "5", "--out", str(out)]) == 2
    line = one_error_line(capsys, "error: ")
    assert line == "error: recording needs Pillow: pip install 'coopsearch-env[experiments]'"
    assert not (tmp_path / "out").exists()


def test_record_an_mp4_without_imageio_ffmpeg_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    hide(monkeypatch, "imageio_ffmpeg")
    out = tmp_path / "out" / "episode"  # no suffix: a GIF and an MP4
    assert script("record").main(["--policy", "idc", "--steps", "5", "--out", str(out)]) == 2
    assert "needs imageio-ffmpeg: pip install 'coopsearch-env[experiments]'" in one_error_line(
        capsys, "error: "
    )
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("missing", "message"),
    [
        (["torch", "stable_baselines3"],
         "torch (training) is not installed; stable-baselines3 (training) is not installed"),
        (["matplotlib"], "matplotlib (learning_curves.png) is not installed"),
    ],
)  # fmt: skip
def test_train_without_its_extra_makes_no_run_folder(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    missing: list[str],
    message: str,
) -> None:
    """It made the run folder (and run.json) first, so that the rerun after the install was
    refused as "already holds a run"."""
    hide(monkeypatch, *missing)
    out = tmp_path / "run"
    assert script("train").main(["--total-steps", "100", "--out", str(out)]) == 2
    line = one_error_line(capsys, "train.py: error: ")
    assert message in line and line.endswith(': pip install "coopsearch-env[train]"'), line
    assert not out.exists()


def test_train_speed_without_supersuit_measures_nothing(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """It measured the vector env for a minute, then failed at ``import supersuit``."""
    hide(monkeypatch, "supersuit")
    assert script("train_speed").main(["--seconds", "600"]) == 2
    line = one_error_line(capsys, "train_speed.py: error: ")
    assert "supersuit (the SuperSuit variants) is not installed" in line, line
    assert line.endswith(': pip install "coopsearch-env[train]"'), line
    assert "agent-steps/s" not in capsys.readouterr().out


def test_train_rllib_without_rllib_starts_no_ray(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    hide(monkeypatch, "ray", "torch")
    out = tmp_path / "rllib"
    assert script("train_rllib").main(["--out", str(out)]) == 2
    line = one_error_line(capsys, "train_rllib.py: error: ")
    assert line.endswith(
        "ray[rllib] (RLlib's PPO) is not installed; torch (the model) is not installed: "
        'pip install "ray[rllib]" "torch"'
    ), line
    assert not out.exists()


def test_benchmark_without_mpe2_measures_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    hide(monkeypatch, "mpe2")
    assert script("benchmark").main(["--quick", "--agents", "2", "--out", str(tmp_path)]) == 1
    line = one_error_line(capsys, "benchmark.py: ")
    assert line.endswith(
        'mpe2 (the simple_spread comparison) is not installed: pip install "coopsearch-env[bench]"'
    ), line
    assert not (tmp_path / "benchmark.json").exists()


def test_each_extra_a_script_names_installs_what_it_checks() -> None:
    """The modules each script checks are in the extra its error names (supersuit was not
    in [train], which train_speed.py needs)."""
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    from packaging.requirements import Requirement

    project = tomllib.loads((BASELINES.parent / "pyproject.toml").read_text(encoding="utf-8"))
    extras = {
        name: {Requirement(r).name.lower() for r in requirements}
        for name, requirements in project["project"]["optional-dependencies"].items()
    }
    distribution = {"stable_baselines3": "stable-baselines3"}
    checked = [
        ("matplotlib", "experiments"),  # compare.py
        ("ray", "ray"),  # compare.py --backend ray
        ("pillow", "experiments"),  # record.py, compare.py --record
        ("imageio-ffmpeg", "experiments"),  # record.py, an MP4
        *[(module, extra.strip("[]")) for module, _, extra in script("train").NEEDS],
        ("supersuit", "train"),  # train_speed.py
        ("mpe2", "bench"),  # benchmark.py
    ]
    for module, extra in checked:
        assert distribution.get(module, module) in extras[extra], (module, extra)
