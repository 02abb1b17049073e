"""Shared fixtures. The tests run against the INSTALLED package (``pip install .``)."""

from __future__ import annotations

import importlib.machinery
import importlib.util
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

# Never open a real window from the test suite; pygame then renders into memory.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

REPO_ROOT = Path(__file__).resolve().parents[1]
SOURCE_PACKAGE = REPO_ROOT / "coopsearch_env"


def _is_built(folder: Path) -> bool:
    """Whether the compiled core sits in ``folder`` (an installed build, or the source folder
    of an editable install: ``pip install -e .`` puts the core beside the sources)."""
    return any(
        (folder / f"_core{suffix}").exists() for suffix in importlib.machinery.EXTENSION_SUFFIXES
    )


def _check_installed_package() -> None:
    """Refuse to test a source folder without its compiled core: the tests are for a build."""
    spec = importlib.util.find_spec("coopsearch_env")  # locates without importing
    origin = Path(spec.origin).resolve() if spec is not None and spec.origin else None
    if origin is None or (
        origin.is_relative_to(SOURCE_PACKAGE.resolve()) and not _is_built(origin.parent)
    ):
        raise pytest.UsageError(
            f"coopsearch_env resolves to {origin}, not to an installed build. Install it "
            "(`pip install .`) and run `pytest` (not `python -m pytest` from the repository "
            "root, which puts the source folder first on sys.path)."
        )


_check_installed_package()

# The test modules import what they share from tests/helpers.py by name; --import-mode=importlib
# puts no test folder on sys.path (this one holds no package that could shadow the installed one).
if str(Path(__file__).resolve().parent) not in sys.path:
    sys.path.insert(0, str(Path(__file__).resolve().parent))

import coopsearch_env  # noqa: E402


def pytest_configure(config: pytest.Config) -> None:
    # the import above could in principle differ from the spec found first; check the result
    installed = Path(coopsearch_env.__file__).resolve()
    if installed.is_relative_to(SOURCE_PACKAGE.resolve()) and not _is_built(installed.parent):
        raise pytest.UsageError(
            f"coopsearch_env was imported from the source tree ({installed}), not from the "
            "installed build"
        )


#: Configurations every PettingZoo/Gymnasium checker runs on (tests/test_checkers.py keeps
#: the episodes short). Without an ``action_mode`` a config is in the default ``"hybrid"``
#: mode, where the checkers' samples from ``Box(-1, 1, (3,))`` put an agent on the IDC planner
#: about half of the time (``a[2] > 0``); in ``"discrete"`` mode one sample in 12 is the
#: planner action.
CHECKER_CONFIGS: dict[str, dict[str, Any]] = {
    "hybrid-n1": {"n_agents": 1},
    "hybrid-n6": {"n_agents": 6},
    "hybrid-n10-sigma4": {"n_agents": 10, "sigma": 4.0},
    "hybrid-perceived-sigma4": {"map_sharing": "perceived", "sigma": 4.0},
    "hybrid-global": {"map_sharing": "global"},
    "hybrid-obstacles": {"preset": "obstacles"},
    # the optional observation parts: range-sensor rays, then the prior
    "hybrid-obstacles-rays-prior": {"preset": "obstacles", "obs_rays": 8, "obs_prior": True},
    "hybrid-planner-variants": {
        "n_agents": 5,
        "sigma": 2.0,
        "planner_cost": "uncertainty",
        "planner_sampling": "uniform",
        "neighbor_guess": "constant_velocity",
        "replan_every": 1,
        "planner_duration_steps": (1, 3),
    },
    "hybrid-hull-team-clip": {
        "n_agents": 4,
        "planner_cost": "hull",
        "reward_mode": "team",
        "clip_actions": True,
    },
    "control": {"action_mode": "control"},
    "control-n10-sigma4-obstacles": {
        "action_mode": "control",
        "n_agents": 10,
        "sigma": 4.0,
        "preset": "obstacles",
    },
    "discrete": {"action_mode": "discrete"},
    "discrete-n10-team": {
        "action_mode": "discrete",
        "n_agents": 10,
        "sigma": 4.0,
        "reward_mode": "team",
    },
}


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    if "checker_config" in metafunc.fixturenames:
        metafunc.parametrize(
            "checker_config",
            [dict(c) for c in CHECKER_CONFIGS.values()],
            ids=list(CHECKER_CONFIGS),
        )


@pytest.fixture
def make_env() -> Iterator[Callable[..., coopsearch_env.CoopSearchParallelEnv]]:
    """Factory of parallel envs that are closed after the test."""
    made: list[coopsearch_env.CoopSearchParallelEnv] = []

    def factory(**kwargs: Any) -> coopsearch_env.CoopSearchParallelEnv:
        env = coopsearch_env.parallel_env(**kwargs)
        made.append(env)
        return env

    yield factory
    for env in made:
        env.close()
