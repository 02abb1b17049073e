"""The one rule for seeds, used by every entry point that takes one.

The Rust core seeds everything from one unsigned 64-bit integer, so a seed is ``None`` (draw
one) or an integer in ``[0, 2**64 - 1]``: a Python ``int``, a numpy integer scalar or a 0-d
numpy integer array. Anything else is refused rather than converted: ``bool`` (``True`` is not
meant as seed 1), floats (``2.5`` has no integer meaning, ``1e19`` has lost digits), ``str`` and
``bytes`` (which would otherwise pass as sequences of seeds), and 1-d arrays where one seed is
expected. The parallel env's and the vector env's ``reset``, the policies, the rollout and the
study runner's ``--seed`` all check with :func:`check_seed` (or :func:`require_seed` where a
seed must be given).

The module also holds the two rules that turn a ``reset`` argument into core seeds:
:func:`next_seed` (the parallel env, and so the Gymnasium env: ``None`` draws a seed from the
generator of the previous reset) and :func:`vector_seeds` (the vector env: one seed ``s`` gives
sub-environment ``i`` the seed ``s + i``, wrapping below ``2**64``, or a list gives one seed
each). Later episodes of a vector sub-environment are seeded by the core
(``_core.VectorSimulator.episode_seed``).

A seed of the wrong type raises :class:`SeedTypeError` (a ``TypeError`` that is also a
``ValueError``); an integer outside the range raises :class:`SeedError` (a ``ValueError``).
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "MAX_SEED",
    "SEED_RULE",
    "SeedError",
    "SeedTypeError",
    "check_policy_seed",
    "check_seed",
    "next_seed",
    "require_seed",
    "seed_argument",
    "vector_seeds",
]

#: The largest seed: the core's seed is an unsigned 64-bit integer.
MAX_SEED = 2**64 - 1

#: The allowed forms, for error messages.
SEED_RULE = (
    "a seed is None or an int in [0, 2**64 - 1] (a Python int, a numpy integer or a 0-d numpy "
    "integer array; not bool, float, str or bytes)"
)


class SeedError(ValueError):
    """A seed outside ``[0, 2**64 - 1]``, or not a seed at all (see :class:`SeedTypeError`)."""


class SeedTypeError(SeedError, TypeError):
    """A seed that is not an integer; both a ``TypeError`` and a ``ValueError``."""


def check_seed(seed: object, name: str = "seed") -> int | None:
    """``seed`` as a Python int, or ``None`` for ``None``.

    ``name`` is how error messages call the value (``"seed"``, ``"seed[3]"``, ``"--seed"``).

    Raises:
        SeedTypeError: for anything but ``None``, an int, a numpy integer scalar or a 0-d
            numpy integer array.
        SeedError: for an integer outside ``[0, 2**64 - 1]``.
    """
    return None if seed is None else _checked(seed, name, SEED_RULE)


def require_seed(seed: object, name: str = "seed") -> int:
    """``seed`` as a Python int, where a seed must be given (``None`` is refused too)."""
    return _checked(seed, name, SEED_RULE.replace("None or ", ""))


def check_policy_seed(seed: object, name: str = "seed") -> int | np.random.SeedSequence | None:
    """A policy's seed: what :func:`check_seed` allows, or a numpy ``SeedSequence`` (kept)."""
    if isinstance(seed, np.random.SeedSequence):
        return seed
    if seed is None:
        return None
    return _checked(seed, name, SEED_RULE.replace("None or ", "None, a numpy SeedSequence or "))


def _checked(seed: object, name: str, rule: str) -> int:
    value = seed
    if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iu":
        value = value[()]
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise SeedTypeError(f"{name}={_shown(seed)} ({_kind(seed)}) is not a seed; {rule}")
    number = int(value)
    if not 0 <= number <= MAX_SEED:
        raise SeedError(f"{name}={number} is outside [0, 2**64 - 1]; {rule}")
    return number


def next_seed(seed: object, rng: np.random.Generator | None) -> tuple[int, np.random.Generator]:
    """The core seed of a reset with ``seed``, and the generator of the next unseeded reset.

    ``seed`` is checked with :func:`check_seed`. ``None`` draws a seed in ``[0, 2**64 - 1]``
    from ``rng`` (the generator this function returned for the previous reset) or, on the
    first reset, from fresh entropy; that generator is returned again. A given seed returns a
    generator seeded with it, so the unseeded resets after it are reproducible.
    """
    value = check_seed(seed)
    if value is None:
        rng = rng if rng is not None else np.random.default_rng()
        return int(rng.integers(0, MAX_SEED + 1, dtype=np.uint64)), rng
    return value, np.random.default_rng(value)


def vector_seeds(
    seed: object, count: int, rng: np.random.Generator | None
) -> tuple[NDArray[np.uint64], np.random.Generator]:
    """The first seeds of ``count`` sub-environments reset with ``seed``, and the generator
    of the next unseeded reset.

    ``seed`` is ``None`` or one seed (base seed ``b`` from :func:`next_seed`; sub-environment
    ``i`` gets ``(b + i) mod 2**64``), or a list, tuple or 1-d array of ``count`` seeds, each
    checked with :func:`require_seed` as ``seed[i]`` (the generator is then seeded with all of
    them). Anything else raises :class:`SeedTypeError`; a list of another length,
    :class:`SeedError`.
    """
    listed = isinstance(seed, (list, tuple)) or (isinstance(seed, np.ndarray) and seed.ndim == 1)
    if not listed:
        try:
            base, rng = next_seed(seed, rng)
        except SeedTypeError as exc:
            raise SeedTypeError(
                f"{exc}; or a list or 1-d integer array of {count} seeds, one per sub-environment"
            ) from None
        seeds = [(base + i) % (MAX_SEED + 1) for i in range(count)]
        return np.array(seeds, dtype=np.uint64), rng
    values = list(seed)  # type: ignore[call-overload]
    if len(values) != count:
        raise SeedError(
            f"seed lists need {count} seeds (one per sub-environment), got {len(values)}"
        )
    seeds = [require_seed(v, f"seed[{i}]") for i, v in enumerate(values)]
    return np.array(seeds, dtype=np.uint64), np.random.default_rng(seeds)


def seed_argument(text: str) -> int:
    """An ``argparse`` ``type=`` for a seed option: a decimal integer in ``[0, 2**64 - 1]``."""
    try:
        value = int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a decimal integer; a seed is an int in [0, 2**64 - 1]"
        ) from None
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"{value} is outside [0, 2**64 - 1], the allowed seeds")
    return value


def _kind(value: Any) -> str:
    if isinstance(value, np.ndarray):
        return f"numpy array of dtype {value.dtype} and shape {value.shape}"
    return type(value).__name__


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
