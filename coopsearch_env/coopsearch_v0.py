"""Version 0 of the environment, in PettingZoo's versioned-module style.

``parallel_env`` is the native ParallelEnv, ``raw_env`` its bare AEC conversion and ``env`` the
AEC conversion with PettingZoo's order enforcing (what ``api_test`` expects). All take the
:class:`~coopsearch_env.CoopSearchConfig` fields as keywords (``max_cycles`` is an alias of
``max_steps``).
"""

from __future__ import annotations

import inspect
from typing import Any

from pettingzoo import AECEnv
from pettingzoo.utils.conversions import parallel_to_aec, parallel_to_aec_wrapper

from coopsearch_env.parallel_env import CoopSearchParallelEnv

__all__ = ["env", "parallel_env", "raw_env"]


def parallel_env(**kwargs: Any) -> CoopSearchParallelEnv:
    """The PettingZoo ParallelEnv (``CoopSearchParallelEnv(**kwargs)``)."""
    return CoopSearchParallelEnv(**kwargs)


def raw_env(**kwargs: Any) -> AECEnv[str, Any, Any]:
    """The AEC conversion of :func:`parallel_env`, without wrappers."""
    return parallel_to_aec_wrapper(CoopSearchParallelEnv(**kwargs))


def env(**kwargs: Any) -> AECEnv[str, Any, Any]:
    """The AEC conversion of :func:`parallel_env` (``parallel_to_aec``, order enforced)."""
    return parallel_to_aec(CoopSearchParallelEnv(**kwargs))


def _with_env_docs(factory: Any, summary: str) -> None:
    """Give ``factory`` the environment's documentation after its own summary line, so that
    ``help(coopsearch_env.parallel_env)`` shows spaces, rewards, infos and arguments."""
    env_doc = CoopSearchParallelEnv.__doc__
    if env_doc is None:  # python -OO strips docstrings
        return
    factory.__doc__ = f"{summary}\n\n{inspect.cleandoc(env_doc)}\n"


_with_env_docs(
    parallel_env,
    "Make the PettingZoo ParallelEnv: ``CoopSearchParallelEnv(**kwargs)``, documented below.",
)
_with_env_docs(
    raw_env,
    "Make the AEC version of :func:`parallel_env`, without wrappers "
    "(``parallel_to_aec_wrapper``); the environment is documented below.",
)
_with_env_docs(
    env,
    "Make the AEC version of :func:`parallel_env` (``parallel_to_aec``, order enforced, what "
    "PettingZoo's ``api_test`` expects); the environment is documented below.",
)
