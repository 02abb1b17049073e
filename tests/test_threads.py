"""Threads: one environment per thread runs as it would alone; a call into an environment that
another thread is inside is refused with a clear error, and never mixes their work.

Nothing here depends on timing: a thread is held inside a call by an event it waits for, and
the free-for-all tests accept any interleaving, checking only that each call either succeeded
with the result of some sequential replay or was refused with exactly the documented error.
"""

from __future__ import annotations

import pickle
import re
import threading
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

import coopsearch_env
from coopsearch_env import _core
from coopsearch_env import vector as vector_module
from coopsearch_env.parallel_env import BUSY_MESSAGE

BUSY = re.escape(BUSY_MESSAGE)
#: Safety net only (a broken lock would otherwise hang the suite); never reached when it works.
WAIT = 60.0


class HeldCore:
    """Stands in for an environment's core: ``step`` waits until the test lets it go, so that
    the test knows a thread is inside the environment's ``step``."""

    def __init__(self, sim: Any) -> None:
        self._sim = sim
        self.inside = threading.Event()
        self.go = threading.Event()

    def step(self, *args: Any) -> Any:
        self.inside.set()
        assert self.go.wait(WAIT), "the test never let the held step go"
        return self._sim.step(*args)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._sim, name)


def test_the_envs_refuse_with_the_cores_words() -> None:
    """A call is refused by the env's own lock or by the core's ``try_lock``, depending on
    where the other thread is; either way the words are the core's, defined once."""
    assert BUSY_MESSAGE == _core.BUSY_MESSAGE
    assert "being stepped by another thread" in BUSY_MESSAGE
    assert vector_module._BUSY == _core.VECTOR_BUSY_MESSAGE
    assert _core.VECTOR_BUSY_MESSAGE.startswith("this vector environment is being stepped")


def run_in_thread(call: Callable[[], Any]) -> tuple[threading.Thread, list[Any]]:
    out: list[Any] = []

    def target() -> None:
        try:
            out.append(call())
        except BaseException as exc:  # handed to the test
            out.append(exc)

    thread = threading.Thread(target=target)
    thread.start()
    return thread, out


def control_actions(env: Any, seed: int, n: int) -> list[dict[str, np.ndarray]]:
    rng = np.random.default_rng(seed)
    width = 3 if env.config.action_mode == "hybrid" else 2
    steps = []
    for _ in range(n):
        values = rng.uniform(-1, 1, (len(env.possible_agents), width)).astype(np.float32)
        steps.append(dict(zip(env.possible_agents, values)))
    return steps


def assert_same_result(a: tuple[Any, ...], b: tuple[Any, ...]) -> None:
    assert a[0].keys() == b[0].keys()
    for agent in a[0]:
        assert np.array_equal(a[0][agent], b[0][agent])
    assert a[1:4] == b[1:4]
    assert a[4] == b[4]


@pytest.mark.parametrize("action_mode", ["hybrid", "control"])
def test_calls_while_another_thread_steps_are_refused(action_mode: str) -> None:
    config = {
        "n_agents": 3,
        "max_steps": 20,
        "action_mode": action_mode,
        "render_mode": "rgb_array",
    }
    env = coopsearch_env.parallel_env(**config)
    twin = coopsearch_env.parallel_env(**config)
    env.reset(seed=4)
    twin.reset(seed=4)
    steps = control_actions(env, 0, 3)
    held = HeldCore(env.core)
    env._sim = held
    thread, out = run_in_thread(lambda: env.step(steps[0]))
    assert held.inside.wait(WAIT)
    # every call into the environment from here is refused, and touches nothing
    for call in (
        lambda: env.step(steps[1]),
        lambda: env.reset(seed=1),
        env.render,
        env.state,
        env.last_plans,
        lambda: pickle.dumps(env),
        env.close,
    ):
        with pytest.raises(RuntimeError, match=BUSY):
            call()
    held.go.set()
    thread.join(WAIT)
    assert not thread.is_alive()
    assert_same_result(out[0], twin.step(steps[0]))
    env._sim = held._sim
    for actions in steps[1:]:  # and it goes on exactly as if nothing had been tried
        assert_same_result(env.step(actions), twin.step(actions))
    assert np.array_equal(env.state(), twin.state())
    assert np.array_equal(env.render(), twin.render())


@pytest.mark.parametrize("teammate_policy", ["random", "idc"])
def test_a_gym_step_while_another_thread_steps_is_refused(teammate_policy: str) -> None:
    config = {"teammate_policy": teammate_policy, "n_agents": 3, "max_steps": 20}
    env = coopsearch_env.CoopSearchEnv(**config)
    twin = coopsearch_env.CoopSearchEnv(**config)
    env.reset(seed=2)
    twin.reset(seed=2)
    action = np.array([0.5, -0.2, 1.0], np.float32)
    held = HeldCore(env.parallel_env.core)
    env.parallel_env._sim = held
    thread, out = run_in_thread(lambda: env.step(action))
    assert held.inside.wait(WAIT)
    for call in (lambda: env.step(action), lambda: env.reset(seed=1), env.render, env.close):
        with pytest.raises(RuntimeError, match=BUSY):
            call()
    held.go.set()
    thread.join(WAIT)
    env.parallel_env._sim = held._sim
    a, b = out[0], twin.step(action)
    assert np.array_equal(a[0], b[0]) and a[1:] == b[1:]
    # the refused calls did not advance the teammates' random stream
    for _ in range(5):
        a, b = env.step(action), twin.step(action)
        assert np.array_equal(a[0], b[0]) and a[1:] == b[1:]


@pytest.mark.parametrize("action_mode", ["control", "hybrid"])
def test_two_threads_on_one_env_never_mix_their_steps(action_mode: str) -> None:
    """Whatever the interleaving: each step either ran alone (its result is that of a
    sequential replay of the successful steps in the order the core saw them) or was refused
    with exactly the documented error."""
    max_steps, per_thread = 200, 60
    config = {"n_agents": 4, "max_steps": max_steps, "action_mode": action_mode, "sigma": 2.0}
    env = coopsearch_env.parallel_env(**config)
    env.reset(seed=11)
    plans = {k: control_actions(env, 100 + k, per_thread) for k in range(2)}
    done: list[tuple[dict[str, np.ndarray], tuple[Any, ...]]] = []
    refused = []
    other: list[BaseException] = []
    start = threading.Barrier(2)

    def worker(k: int) -> None:
        start.wait(WAIT)
        for actions in plans[k]:
            try:
                result = env.step(actions)
            except RuntimeError as exc:
                if str(exc) == BUSY_MESSAGE:
                    refused.append(k)
                else:
                    other.append(exc)
            except BaseException as exc:
                other.append(exc)
            else:
                done.append((actions, result))  # list.append is atomic

    threads = [threading.Thread(target=worker, args=(k,)) for k in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(WAIT)
    assert not other, other
    assert len(done) + len(refused) == 2 * per_thread
    # the step each result belongs to, from its observation's time_left = 1 - step / max_steps
    time_left = env.obs_layout["time_left"].start

    def step_index(result: tuple[Any, ...]) -> int:
        left = float(result[0]["agent_0"][time_left])
        return round((1.0 - left) * max_steps)

    order = sorted(done, key=lambda item: step_index(item[1]))
    assert [step_index(r) for _, r in order] == list(range(1, len(done) + 1))
    replay = coopsearch_env.parallel_env(**config)
    replay.reset(seed=11)
    for actions, result in order:
        assert_same_result(result, replay.step(actions))
    assert np.array_equal(env.state(), replay.state())


def run_episode(config: dict[str, Any], seed: int) -> list[Any]:
    env = coopsearch_env.parallel_env(**config)
    record: list[Any] = [env.reset(seed=seed)]
    rng = np.random.default_rng(seed)
    width = 3 if env.config.action_mode == "hybrid" else 2
    while env.agents:
        values = rng.uniform(-1, 1, (len(env.agents), width)).astype(np.float32)
        record.append(env.step(dict(zip(env.agents, values))))
    record.append(env.core.metrics())
    record.append(env.state())
    return record


def assert_same_record(a: list[Any], b: list[Any]) -> None:
    np.testing.assert_equal(a, b)  # exact, NaN == NaN


@pytest.mark.parametrize("action_mode", ["hybrid", "control"])
def test_one_env_per_thread_is_bit_identical_to_running_alone(action_mode: str) -> None:
    """The planner releases the interpreter lock, so threads really overlap in hybrid mode."""
    config = {"n_agents": 4, "max_steps": 60, "action_mode": action_mode, "sigma": 4.0}
    seeds = [5, 6, 7, 8]
    alone = [run_episode(config, seed) for seed in seeds]
    results: dict[int, list[Any]] = {}
    errors: list[BaseException] = []

    def worker(seed: int) -> None:
        try:
            results[seed] = run_episode(config, seed)
        except BaseException as exc:
            errors.append(exc)

    threads = [threading.Thread(target=worker, args=(seed,)) for seed in seeds]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(WAIT)
    assert not errors, errors
    for seed, expected in zip(seeds, alone):
        assert_same_record(results[seed], expected)
