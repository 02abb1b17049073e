"""One seed rule everywhere: every entry point that takes a seed accepts and refuses the same
values (coopsearch_env.seeding): ints in [0, 2**64 - 1], numpy integers and 0-d integer arrays;
never bool, float, str, bytes, 1-d arrays or out-of-range ints."""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import coopsearch_env
from coopsearch_env import rollout, vector_env
from coopsearch_env.gym_env import CoopSearchEnv
from coopsearch_env.policies import RandomSearchPolicy, make_policy
from coopsearch_env.seeding import (
    MAX_SEED,
    SeedError,
    SeedTypeError,
    check_policy_seed,
    check_seed,
    next_seed,
    require_seed,
    seed_argument,
    vector_seeds,
)

BASELINES = Path(__file__).resolve().parents[1] / "baselines"
sys.path.insert(0, str(BASELINES))
compare = importlib.import_module("compare")

SMALL = {"n_agents": 2, "max_steps": 5}

#: Seeds every entry point takes, and the int each one is.
GOOD: list[tuple[Any, int]] = [
    (0, 0),
    (7, 7),
    (MAX_SEED, MAX_SEED),
    (np.int64(5), 5),
    (np.uint64(MAX_SEED), MAX_SEED),
    (np.uint8(3), 3),
    (np.array(5), 5),
    (np.array(9, dtype=np.uint32), 9),
]
#: Seeds of the wrong type (SeedTypeError, also a TypeError and a ValueError).
WRONG_TYPE: list[Any] = [
    True,
    np.bool_(False),
    1.0,
    2.5,
    np.float64(4.0),
    "3",
    "abc",
    b"\x00\x01",
    [1],
    np.array([5]),
    np.array(5.0),
    np.array(True),
    1 + 0j,
]
#: Integers outside [0, 2**64 - 1] (SeedError, a ValueError).
OUT_OF_RANGE: list[Any] = [-1, -5, 2**64, 2**70, np.int64(-3)]


def ids(values: list[Any]) -> list[str]:
    return [f"{type(v).__name__}:{v!r}"[:40] for v in values]


# ------------------------------------------------------------------------- the entry points
def parallel_reset(seed: Any) -> int:
    env = coopsearch_env.parallel_env(**SMALL)
    env.reset(seed=seed)
    assert env.last_seed is not None
    return env.last_seed


def gym_reset(seed: Any) -> int:
    env = CoopSearchEnv(**SMALL)
    env.reset(seed=seed)
    last = env.parallel_env.last_seed
    assert last is not None
    return last


def vector_reset(seed: Any) -> int:
    venv = vector_env(2, **SMALL)
    venv.reset(seed=seed)
    first = venv.first_seeds
    assert first is not None
    return int(first[0])


def vector_seed_list(seed: Any) -> int:
    venv = vector_env(2, **SMALL)
    venv.reset(seed=[seed, 1])
    first = venv.first_seeds
    assert first is not None
    return int(first[0])


def rollout_seed(seed: Any) -> int:
    (episode,) = rollout.run_episodes(coopsearch_env.CoopSearchConfig(**SMALL), "random", [seed])
    return episode.seed


def random_policy(seed: Any) -> int:
    env = coopsearch_env.parallel_env(**SMALL)
    RandomSearchPolicy(env, seed=seed).reset(seed)
    return int(seed)


def named_policy(name: str) -> Callable[[Any], int]:
    def build_and_reset(seed: Any) -> int:
        env = coopsearch_env.parallel_env(**SMALL)
        policy = make_policy(name, env, seed=seed)
        policy.reset(seed)
        return int(seed)

    return build_and_reset


ENTRY_POINTS: dict[str, Callable[[Any], int]] = {
    "check_seed": lambda s: int(check_seed(s)),  # type: ignore[arg-type]
    "require_seed": require_seed,
    "check_policy_seed": lambda s: int(check_policy_seed(s)),  # type: ignore[arg-type]
    "parallel_env.reset": parallel_reset,
    "gym_env.reset": gym_reset,
    "vector_env.reset": vector_reset,
    "vector_env.reset(list)": vector_seed_list,
    "rollout.run_episodes": rollout_seed,
    "RandomSearchPolicy": random_policy,
    "make_policy(random)": named_policy("random"),
    "make_policy(lawnmower)": named_policy("lawnmower"),
    "make_policy(greedy)": named_policy("greedy"),
    "make_policy(idc)": named_policy("idc"),
}


@pytest.mark.parametrize("entry", list(ENTRY_POINTS))
@pytest.mark.parametrize(("seed", "value"), GOOD, ids=ids([g for g, _ in GOOD]))
def test_every_entry_point_takes_the_good_seeds(entry: str, seed: Any, value: int) -> None:
    assert ENTRY_POINTS[entry](seed) == value


@pytest.mark.parametrize("entry", list(ENTRY_POINTS))
@pytest.mark.parametrize("seed", WRONG_TYPE, ids=ids(WRONG_TYPE))
def test_every_entry_point_refuses_seeds_of_the_wrong_type(entry: str, seed: Any) -> None:
    if entry == "vector_env.reset" and isinstance(seed, (list, np.ndarray)) and np.ndim(seed):
        # the vector env reads a list (or 1-d array) as one seed per sub-environment
        with pytest.raises(SeedError, match="seed lists need 2 seeds"):
            ENTRY_POINTS[entry](seed)
        return
    with pytest.raises(
        SeedTypeError, match=r"is not a seed; a seed is .*int in \[0, 2\*\*64 - 1\]"
    ):
        ENTRY_POINTS[entry](seed)


@pytest.mark.parametrize("entry", list(ENTRY_POINTS))
@pytest.mark.parametrize("seed", OUT_OF_RANGE, ids=ids(OUT_OF_RANGE))
def test_every_entry_point_refuses_out_of_range_seeds(entry: str, seed: Any) -> None:
    with pytest.raises(SeedError, match=rf"={int(seed)} is outside \[0, 2\*\*64 - 1\]"):
        ENTRY_POINTS[entry](seed)


# ------------------------------------------------------------------------- compare.py --seed
def compare_seed(text: str) -> int:
    return int(compare.parse_args(["--seed", text]).seed)


@pytest.mark.parametrize(("seed", "value"), GOOD, ids=ids([g for g, _ in GOOD]))
def test_compare_seed_option_takes_the_good_seeds(seed: Any, value: int) -> None:
    assert compare_seed(str(int(seed))) == value


#: What the wrong types look like typed on a command line.
WRONG_TEXT = ["True", "1.0", "2.5", "abc", "0x10", "[1]", "1e3", ""]


@pytest.mark.parametrize("text", [*WRONG_TEXT, *(str(int(s)) for s in OUT_OF_RANGE)])
def test_compare_seed_option_refuses_the_bad_seeds(text: str) -> None:
    with pytest.raises(compare.StudyError, match=r"--seed.*2\*\*64 - 1"):
        compare_seed(text)


def test_seed_errors_are_value_errors_and_type_errors() -> None:
    assert issubclass(SeedError, ValueError)
    assert issubclass(SeedTypeError, TypeError) and issubclass(SeedTypeError, ValueError)
    assert check_seed(None) is None
    with pytest.raises(SeedTypeError, match=r"seed=None \(NoneType\) is not a seed"):
        require_seed(None)
    sequence = np.random.SeedSequence(4)
    assert check_policy_seed(sequence) is sequence


def test_seed_argument_parses_decimal_text_only() -> None:
    assert seed_argument("18446744073709551615") == MAX_SEED
    for text in ("-1", "18446744073709551616", "1.5", "0x10", "", "seven"):
        with pytest.raises(Exception, match=r"2\*\*64 - 1"):
            seed_argument(text)


def test_a_refused_policy_reset_keeps_the_policy_seed() -> None:
    env = coopsearch_env.parallel_env(**SMALL)
    for name in ("lawnmower", "greedy"):
        policy = make_policy(name, env, seed=3)
        with pytest.raises(SeedError):
            policy.reset(-5)
        assert policy.seed == 3  # type: ignore[attr-defined]


# ------------------------------------------------------------- seeds of the resets themselves
def test_the_envs_turn_reset_seeds_into_core_seeds_by_one_rule() -> None:
    """The parallel env and the vector env take their core seeds from seeding.next_seed and
    seeding.vector_seeds: after reset(seed=s), unseeded resets draw the same seeds in both."""
    env = coopsearch_env.parallel_env(**SMALL)
    venv = vector_env(3, **SMALL)
    env.reset(seed=11)
    venv.reset(seed=11)
    rng = np.random.default_rng(11)
    for _ in range(3):
        env.reset()
        venv.reset()
        drawn, rng = next_seed(None, rng)
        assert env.last_seed == drawn
        first = venv.first_seeds
        assert first is not None
        assert first.tolist() == [(drawn + i) % 2**64 for i in range(3)]


def test_vector_seeds_wrap_below_2_64_and_take_one_seed_each_from_a_list() -> None:
    seeds, _ = vector_seeds(MAX_SEED - 1, 4, None)
    assert seeds.dtype == np.uint64 and seeds.tolist() == [MAX_SEED - 1, MAX_SEED, 0, 1]
    seeds, rng = vector_seeds((np.uint64(MAX_SEED), 0, np.array(4)), 3, None)
    assert seeds.tolist() == [MAX_SEED, 0, 4]
    assert next_seed(None, rng)[0] == next_seed(None, np.random.default_rng([MAX_SEED, 0, 4]))[0]
    with pytest.raises(SeedError, match=r"seed\[1\]=-1 is outside \[0, 2\*\*64 - 1\]"):
        vector_seeds([3, -1], 2, None)
    with pytest.raises(SeedError, match=r"seed lists need 2 seeds .*, got 3"):
        vector_seeds([1, 2, 3], 2, None)
    with pytest.raises(SeedTypeError, match="or a list or 1-d integer array of 2 seeds"):
        vector_seeds(2.5, 2, None)


def test_a_refused_reset_seed_keeps_the_next_unseeded_seed() -> None:
    """A refused seed changes neither env's generator of unseeded resets."""
    for bad in (-1, 2.5, [1, 2, 3]):
        env = coopsearch_env.parallel_env(**SMALL)
        venv = vector_env(2, **SMALL)
        env.reset(seed=4)
        venv.reset(seed=4)
        with pytest.raises(SeedError):
            env.reset(seed=bad)
        with pytest.raises(SeedError):
            venv.reset(seed=bad)
        env.reset()
        venv.reset()
        drawn = next_seed(None, np.random.default_rng(4))[0]
        assert env.last_seed == drawn
        first = venv.first_seeds
        assert first is not None and int(first[0]) == drawn
