"""coopsearch-env: multi-agent cooperative target search without communication.

``parallel_env(**config)`` makes the PettingZoo ParallelEnv, ``env(**config)`` its AEC
version, ``gymnasium.make("coopsearch_env/CoopSearch-v0")`` a single-learner Gymnasium view,
``vector_env(num_envs, **config)`` many copies stepped in one call into the Rust core.
"""

from __future__ import annotations

import json
from importlib.machinery import EXTENSION_SUFFIXES
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

# First the compiled core: without it Python would say "cannot import name '_core' from
# partially initialized module (most likely due to a circular import)", which misleads.
try:
    from coopsearch_env import _core  # imported first, for its error
except ImportError as _error:
    _folder = Path(__file__).resolve().parent
    _built = [p for s in EXTENSION_SUFFIXES if (p := _folder / f"_core{s}").exists()]
    if _built:
        raise ImportError(
            f"coopsearch_env's compiled core {_built[0]} failed to load ({_error}); rebuild "
            "it: `pip install -e .` in the checkout, or reinstall coopsearch-env"
        ) from _error
    # the installed package that the source folder shadows: a built coopsearch_env found on
    # sys.path without the folder that holds the source folder
    import sys
    from importlib.machinery import PathFinder

    _others = []
    for _entry in sys.path:
        try:
            if isinstance(_entry, str) and Path(_entry or ".").resolve() != _folder.parent:
                _others.append(_entry)
        except (OSError, RuntimeError):  # an unreadable entry cannot hold the package
            pass
    _spec = PathFinder.find_spec("coopsearch_env", _others)
    _installed = Path(_spec.origin).resolve().parent if _spec and _spec.origin else None
    if _installed and not any((_installed / f"_core{s}").exists() for s in EXTENSION_SUFFIXES):
        _installed = None  # another source folder
    _editable = (
        f"`pip install -e .` in {_folder.parent} (an editable install: it builds the core and "
        "puts it beside the sources, so that the checkout imports too)"
    )
    if _installed is not None:
        raise ImportError(
            f"coopsearch_env was imported from {_folder}, a source folder without the "
            f"compiled core (coopsearch_env._core), instead of the installed package in "
            f"{_installed}: {_folder.parent} comes first on sys.path (Python puts the current "
            "folder, or a script's folder, there), so the checkout's source folder shadows the "
            "installed package, and a plain `pip install .` puts the core only in the "
            f"installed copy. Run Python from another folder (`cd` out of {_folder.parent}), "
            f"or install the checkout with {_editable}."
        ) from _error
    raise ImportError(
        f"coopsearch_env was imported from {_folder}, a source folder without the compiled "
        "core (coopsearch_env._core), and no installed coopsearch-env was found. Install the "
        f"checkout with {_editable}."
    ) from _error

import gymnasium
import pettingzoo

from coopsearch_env.config import CoopSearchConfig
from coopsearch_env.coopsearch_v0 import env, parallel_env, raw_env
from coopsearch_env.gym_env import GYM_ENV_ID, CoopSearchEnv
from coopsearch_env.observation import split_observation
from coopsearch_env.parallel_env import CoopSearchParallelEnv, FlatInfos
from coopsearch_env.vector import CoopSearchVectorEnv, vector_env


def presets() -> dict[str, dict[str, object]]:
    """The scenario presets, each with the config fields it sets (those that differ from the
    default world), as the core defines them: ``parallel_env(preset=name)`` gives that world,
    and any keyword still overrides a field (README, "Scenario suite")."""
    default = json.loads(_core.default_config_json())
    out: dict[str, dict[str, object]] = {}
    for name in _core.preset_names():
        fields = json.loads(_core.preset_config_json(name))
        out[name] = {k: v for k, v in fields.items() if v != default[k]}
    return out


try:
    __version__ = version("coopsearch-env")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"

__all__ = [
    "CoopSearchConfig",
    "CoopSearchEnv",
    "CoopSearchParallelEnv",
    "CoopSearchVectorEnv",
    "FlatInfos",
    "__version__",
    "env",
    "parallel_env",
    "presets",
    "raw_env",
    "split_observation",
    "vector_env",
]

# Gymnasium registry (guarded: a re-import must not register twice and warn).
if GYM_ENV_ID not in gymnasium.registry:
    gymnasium.register(id=GYM_ENV_ID, entry_point="coopsearch_env.gym_env:CoopSearchEnv")

# PettingZoo's registry exists from pettingzoo 1.27 on (``pettingzoo.make("aec", id)``); older
# versions, which this package also supports, have none and get no registration.
PETTINGZOO_ENV_ID = "coopsearch_env/coopsearch-v0"
if hasattr(pettingzoo, "register") and hasattr(pettingzoo, "aec_registry"):
    if PETTINGZOO_ENV_ID not in pettingzoo.aec_registry:
        pettingzoo.register(
            "aec", PETTINGZOO_ENV_ID, entry_point="coopsearch_env.coopsearch_v0:env"
        )
    if PETTINGZOO_ENV_ID not in pettingzoo.parallel_registry:
        pettingzoo.register(
            "parallel", PETTINGZOO_ENV_ID, entry_point="coopsearch_env.coopsearch_v0:parallel_env"
        )
