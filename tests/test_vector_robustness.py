"""The vector env's core under hostile use: read-only or aliased output arrays, sizes the
machine cannot hold, unbounded thread counts, calls after close, bad seeds and options,
clipped discrete actions and calls from another thread. Each gives a Python exception that
names the problem, never a Rust panic, and changes nothing."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import coopsearch_env
from coopsearch_env import _core, rollout, vector_env
from coopsearch_env.actions import PLANNER_ACTION
from coopsearch_env.gym_env import CoopSearchEnv
from coopsearch_env.policies import RandomSearchPolicy
from coopsearch_env.vector import RESET_OPTIONS

SMALL = {"n_agents": 2, "max_steps": 20}
BUSY = "this vector environment is being stepped by another thread; use one environment per thread"


def snapshot(venv: Any) -> list[bytes]:
    return [venv.core.env_bytes(i) for i in range(venv.num_envs)]


def step_arguments(venv: Any) -> list[Any]:
    """Fresh, writable output arrays for ``venv.core.step``, in its argument order."""
    return list(venv._new_buffers().arguments())


@pytest.fixture
def venv() -> Any:
    env = vector_env(2, num_threads=1, **SMALL)
    env.reset(seed=3)
    return env


def actions_of(venv: Any) -> Any:
    return np.zeros((venv.num_envs, venv.n_agents, 3), dtype=np.float64)


def read_only(array: Any) -> Any:
    array = array.copy()
    array.setflags(write=False)
    return array


# --------------------------------------------------------------------------- borrowed arrays
def buffer_names(venv: Any, mode: str = "next_step") -> list[str]:
    """The step's output arrays by name, in its order, as the core describes them."""
    layout = _core.VectorSimulator.step_buffers(venv.config.to_core_json(), venv.num_envs, mode)
    return [name for name, _, _, _ in layout]


def test_a_read_only_step_output_is_refused_by_name(venv: Any) -> None:
    names = buffer_names(venv)
    assert len(names) == len(step_arguments(venv)) == 13
    before = snapshot(venv)
    for k, name in enumerate(names):
        args = step_arguments(venv)
        args[k] = read_only(args[k])
        with pytest.raises(ValueError, match=rf"^{name}: the array is read-only"):
            venv.core.step(actions_of(venv), *args)
    assert snapshot(venv) == before


def test_read_only_reset_and_state_outputs_are_refused(venv: Any) -> None:
    core, before = venv.core, snapshot(venv)
    obs = read_only(np.zeros((2, venv.n_agents, venv.obs_dim), np.float32))
    with pytest.raises(ValueError, match=r"^obs: the array is read-only"):
        core.reset(np.arange(2, dtype=np.uint64), obs)
    with pytest.raises(ValueError, match=r"^obs: the array is read-only"):
        core.reset_envs(np.ones(2, dtype=bool), obs)
    with pytest.raises(ValueError, match=r"^out: the array is read-only"):
        core.states(read_only(np.zeros((2, venv.state_dim), np.float32)))
    # read-only inputs are fine
    out = np.zeros((2, venv.n_agents, venv.obs_dim), np.float32)
    core.reset_envs(read_only(np.zeros(2, dtype=bool)), out)
    assert snapshot(venv) == before
    core.reset(read_only(np.array([3, 4], dtype=np.uint64)), out)
    assert snapshot(venv) == before  # the same seeds: the same state


def test_one_array_given_for_two_arguments_is_refused_naming_both(venv: Any) -> None:
    before = snapshot(venv)
    args = step_arguments(venv)
    args[3] = args[2]  # terminated passed as truncated too
    with pytest.raises(ValueError, match=r"^terminated and truncated are the same array"):
        venv.core.step(actions_of(venv), *args)
    args = step_arguments(venv)
    args[10] = args[9]  # finished and was_reset
    with pytest.raises(ValueError, match=r"^finished and was_reset are the same array"):
        venv.core.step(actions_of(venv), *args)
    args = step_arguments(venv)
    with pytest.raises(ValueError, match=r"^actions and episode are the same array"):
        venv.core.step(args[12], *args)  # actions aliasing an output (float64 both)
    args = step_arguments(venv)
    view = args[0].reshape(-1).view(np.float64)[: 2 * venv.n_agents * 3].reshape(2, -1, 3)
    with pytest.raises(ValueError, match=r"^actions and obs share memory"):
        venv.core.step(view, *args)
    obs = np.zeros((2, venv.n_agents, venv.obs_dim), np.float32)
    with pytest.raises(ValueError, match=r"^seeds and obs share memory"):
        venv.core.reset(obs.reshape(-1).view(np.uint64)[:2], obs)
    assert snapshot(venv) == before
    venv.core.step(actions_of(venv), *step_arguments(venv))  # still steps


def test_the_step_outputs_are_the_ones_the_core_describes(venv: Any) -> None:
    """The env allocates its arrays from the core's description (names, shapes, dtypes and
    fills, final_obs empty outside same-step mode); an array of another dtype, or another
    count of arrays, is refused naming the buffer (or listing them) and changes nothing."""
    core_json = venv.config.to_core_json()
    for mode in ("next_step", "same_step", "disabled"):
        layout = _core.VectorSimulator.step_buffers(core_json, 2, mode)
        env = vector_env(2, num_threads=1, autoreset_mode=mode, **SMALL)
        made = env._new_buffers()
        assert list(made) == [name for name, _, _, _ in layout]
        for (name, dtype, shape, fill), array in zip(layout, made.values()):
            assert (array.dtype, array.shape) == (np.dtype(dtype), tuple(shape)), name
            if fill is not None:
                assert np.array_equal(array, np.full(shape, fill, dtype), equal_nan=True), name
        final = dict(zip(made, layout))["final_obs"][2]
        assert (final == [0]) == (mode != "same_step")
    before = snapshot(venv)
    for k, (name, dtype, _, _) in enumerate(
        _core.VectorSimulator.step_buffers(core_json, 2, "next_step")
    ):
        args = step_arguments(venv)
        other = "float64" if dtype != "float64" else "int32"
        args[k] = np.zeros(args[k].shape, other)
        with pytest.raises(
            ValueError, match=rf"^{name}: the array must be a numpy array of {dtype}, got {other}$"
        ):
            venv.core.step(actions_of(venv), *args)
    args = step_arguments(venv)
    args[4] = args[4].tolist()
    with pytest.raises(
        ValueError, match=r"^terms: the array must be a numpy array of float32, got list$"
    ):
        venv.core.step(actions_of(venv), *args)
    with pytest.raises(
        ValueError, match=r"^step takes the actions and 13 output arrays \(obs, rewards, "
    ):
        venv.core.step(actions_of(venv), *step_arguments(venv)[:-1])
    assert snapshot(venv) == before
    with pytest.raises(ValueError, match=r"num_envs"):
        _core.VectorSimulator.step_buffers(core_json, 0, "next_step")
    with pytest.raises(
        ValueError,
        match=r"^autoreset_mode=\"later\" is not supported; allowed values: next_step, "
        r"same_step, disabled$",
    ):
        _core.VectorSimulator.step_buffers(core_json, 2, "later")


BIG = 96  # sub-environments of 6 agents that all plan: a step long enough to meet


def while_stepping(probe: Any) -> None:
    """Calls ``probe(big, args)`` over and over while another thread steps ``big`` (every
    agent asks for the planner) into the output arrays ``args``."""
    big = vector_env(BIG, num_threads=1, n_agents=6)
    big.reset(seed=0)
    args = step_arguments(big)
    plan = np.zeros((BIG, 6, 3))
    plan[..., 2] = 1.0
    failures: list[BaseException] = []
    started = threading.Event()

    def stepper() -> None:
        started.set()
        try:
            big.core.step(plan, *args)
        except BaseException as exc:  # a panic too: reported below
            failures.append(exc)

    thread = threading.Thread(target=stepper)
    thread.start()
    started.wait()
    while thread.is_alive():
        probe(big, args)
        time.sleep(0.0005)
    thread.join()
    assert not failures, failures


def test_an_array_another_thread_writes_is_refused_not_a_panic() -> None:
    """A simulator's or a controller's input that a running vector step writes into is refused
    with a ValueError (rust-numpy's borrow flags are per process, not per object); before,
    the borrow was unwrapped and panicked."""
    cfg = coopsearch_env.CoopSearchConfig.from_kwargs(n_agents=6)
    sim = _core.Simulator(cfg.to_core_json())
    sim.reset(0)
    env = coopsearch_env.parallel_env(n_agents=6)
    controller = RandomSearchPolicy(env, seed=0)._driver.controller
    seen: dict[str, set[str]] = {"actions": set(), "observations": set()}

    def probe(big: Any, args: list[Any]) -> None:
        for name, call in (
            ("actions", lambda: sim.step(args[12][:6, :3])),  # the episode buffer, float64
            ("observations", lambda: controller.actions(np.arange(6), args[0][0])),
        ):
            try:
                call()
            except (ValueError, RuntimeError) as exc:
                seen[name].add(str(exc).split(";")[0])

    while_stepping(probe)
    for name, messages in seen.items():
        assert f"{name}: the array is in use by a call on another thread" in messages, messages


# --------------------------------------------------------------------------- one env per thread
def test_every_core_call_during_a_step_gets_the_one_env_per_thread_message() -> None:
    """Before, every call but the step's own got pyo3's "Already mutably borrowed"."""
    refused: dict[str, set[str]] = {}

    def probe(big: Any, args: list[Any]) -> None:
        core = big.core
        try:
            core.env_bytes(0)
            return  # the step has not begun, or is over: calls that change state must wait
        except RuntimeError as exc:
            refused.setdefault("env_bytes", set()).add(str(exc))
        calls = {
            "env_metrics": lambda: core.env_metrics(0),
            "episode_indices": lambda: core.episode_indices(),
            "is_reset": lambda: core.is_reset,
            "states": lambda: core.states(np.zeros((BIG, big.state_dim), np.float32)),
            "step": lambda: core.step(np.zeros((BIG, 6, 3)), *step_arguments(big)),
            "reset": lambda: core.reset(
                np.zeros(BIG, np.uint64), np.zeros((BIG, 6, big.obs_dim), np.float32)
            ),
            "reset_envs": lambda: core.reset_envs(
                np.zeros(BIG, bool), np.zeros((BIG, 6, big.obs_dim), np.float32)
            ),
        }
        for name, call in calls.items():
            try:
                call()
            except RuntimeError as exc:
                refused.setdefault(name, set()).add(str(exc))
        # the sizes fixed at construction stay readable
        assert (core.num_envs, core.n_agents, core.num_threads) == (BIG, 6, 1)

    while_stepping(probe)
    assert set(refused) == {"env_bytes", "env_metrics", "episode_indices", "is_reset",
                            "states", "step", "reset", "reset_envs"}  # fmt: skip
    for name, messages in refused.items():
        assert messages == {BUSY}, (name, messages)


# --------------------------------------------------------------------------- memory
CHILD = r"""
import json, resource, sys
import numpy as np
from coopsearch_env import _core, vector_env
status = open("/proc/self/status").read()
vm = int(next(l for l in status.splitlines() if l.startswith("VmSize:")).split()[1]) * 1024
headroom = 1 << 30
resource.setrlimit(resource.RLIMIT_AS, (vm + headroom, resource.RLIM_INFINITY))
out = {}
for num_envs in (1 << 20, 65536):
    try:
        vector_env(num_envs)
        out[str(num_envs)] = "built"
    except MemoryError as exc:
        out[str(num_envs)] = "MemoryError: " + str(exc)
try:
    _core.VectorSimulator(_core.default_config_json(), 1 << 20, "next_step")
    out["core"] = "built"
except MemoryError as exc:
    out["core"] = "MemoryError: " + str(exc)
small = vector_env(8, num_threads=1, n_agents=2, max_steps=5)
small.reset(seed=0)
small.step(small.action_space.sample())
out["small"] = "stepped"
print(json.dumps(out))
"""


def test_num_envs_beyond_the_available_memory_is_a_memory_error_up_front(tmp_path: Path) -> None:
    """Under a 1 GiB address-space headroom, 65,536 and 2**20 sub-environments (about 10 GiB
    and 150 GiB) are refused with a MemoryError naming ``num_envs``, what it needs and what is
    available, before anything is allocated (before: an abort, or numpy's MemoryError from
    Gymnasium's batch_space); 8 sub-environments still run."""
    done = subprocess.run(
        [sys.executable, "-c", CHILD], capture_output=True, text=True, timeout=120, cwd=tmp_path
    )
    assert done.returncode == 0, done.stderr[-2000:]
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert out["small"] == "stepped"
    for key, num_envs in (("1048576", 1 << 20), ("65536", 65536), ("core", 1 << 20)):
        message = out[key]
        assert message.startswith(f"MemoryError: num_envs={num_envs} needs about "), message
        assert " per sub-environment" in message and "is available" in message, message
        assert "use num_envs <= " in message, message
    assert "of Python buffers" in out["65536"]


def test_the_memory_estimate_is_near_what_a_sub_environment_takes(tmp_path: Path) -> None:
    """The refusal's per-sub-environment figure against the resident memory that 256
    sub-environments reset and stepped take (in a fresh process): within a factor 1.6."""
    child = r"""
import json, re, resource
import numpy as np
from coopsearch_env import vector_env
def rss():
    return int(open("/proc/self/statm").read().split()[1]) * resource.getpagesize()
r0 = rss()
v = vector_env(256, num_threads=1)
v.reset(seed=0)
for _ in range(5):
    out = v.step(v.action_space.sample())
measured = (rss() - r0) / 256
# a limit that refuses 65,536 on any machine: nothing huge is ever allocated
status = open("/proc/self/status").read()
vm = int(next(l for l in status.splitlines() if l.startswith("VmSize:")).split()[1]) * 1024
resource.setrlimit(resource.RLIMIT_AS, (vm + (1 << 30), resource.RLIM_INFINITY))
try:
    vector_env(65536)
    estimate = None
except MemoryError as exc:
    value, unit = re.search(r"\(([\d.]+) (KiB|MiB) per sub-environment", str(exc)).groups()
    estimate = float(value) * (1024 if unit == "KiB" else 1 << 20)
print(json.dumps([measured, estimate]))
"""
    done = subprocess.run(
        [sys.executable, "-c", child], capture_output=True, text=True, timeout=120, cwd=tmp_path
    )
    assert done.returncode == 0, done.stderr[-2000:]
    measured, estimate = json.loads(done.stdout.strip().splitlines()[-1])
    assert estimate is not None, "65,536 sub-environments were built under a 1 GiB limit"
    assert measured / 1.6 < estimate < measured * 1.6, (measured, estimate)


# --------------------------------------------------------------------------- threads
def test_rollout_thread_counts_are_bounded() -> None:
    cfg = coopsearch_env.CoopSearchConfig.from_kwargs(**SMALL)
    with pytest.raises(ValueError, match=r"num_threads=100000 is out of range; allowed values: "
                       r"0 \(all cores\) or 1 to 1024"):  # fmt: skip
        _core.rollout(cfg.to_core_json(), "random", [0], num_threads=100000)
    for bad in (0, 1025, 100000, -1, 2.0, True):
        with pytest.raises(ValueError, match=r"must be an int in \[1, 1024\]"):
            rollout.run_episodes(cfg, "random", [0], num_threads=bad)
    # the largest count with one episode starts one thread: quick, and the same episode
    start = time.perf_counter()
    (wide,) = _core.rollout(cfg.to_core_json(), "random", [5], num_threads=1024)
    assert time.perf_counter() - start < 5.0
    (one,) = _core.rollout(cfg.to_core_json(), "random", [5], num_threads=1)
    assert wide.to_bytes() == one.to_bytes()
    assert len(rollout.run_episodes(cfg, "random", [1, 2], num_threads=1024)) == 2


# --------------------------------------------------------------------------- close
def test_calls_after_close_are_refused(venv: Any) -> None:
    venv.close()
    assert venv.closed
    for call, run in (
        ("step", lambda: venv.step(actions_of(venv).astype(np.float32))),
        ("reset", lambda: venv.reset(seed=0)),
        ("state", lambda: venv.state()),
    ):
        with pytest.raises(RuntimeError, match=rf"^{call}\(\) called on a closed vector env"):
            run()
    venv.close()  # closing twice is fine


# --------------------------------------------------------------------------- reset arguments
@pytest.mark.parametrize("seed", [b"\x00\x01", "ab", "abc", b"", bytearray(b"\x01\x02")])
def test_str_and_bytes_are_not_seed_lists(venv: Any, seed: Any) -> None:
    before, first = snapshot(venv), venv.first_seeds
    with pytest.raises(TypeError, match=r"is not a seed; a seed is None or an int"):
        venv.reset(seed=seed)
    assert snapshot(venv) == before
    assert np.array_equal(venv.first_seeds, first)


def test_a_zero_d_integer_array_is_one_seed(venv: Any) -> None:
    a, _ = venv.reset(seed=np.array(5))
    b, _ = venv.reset(seed=5)
    assert np.array_equal(a, b)
    assert list(venv.first_seeds) == [5, 6]
    c, _ = venv.reset(seed=np.array([5, 6], dtype=np.uint64))  # a 1-d array is a seed list
    assert np.array_equal(a, c)


@pytest.mark.parametrize(
    "options", [{"reset_masks": np.ones(2, bool)}, {"mask": None}, {"seed": 1, "reset_mask": None}]
)
def test_unknown_reset_options_are_refused_naming_the_allowed_keys(
    venv: Any, options: dict[str, Any]
) -> None:
    before = snapshot(venv)
    with pytest.raises(ValueError, match=r"unknown keys \[.*\]; allowed keys: 'reset_mask'"):
        venv.reset(options=options)
    assert snapshot(venv) == before
    assert RESET_OPTIONS == ("reset_mask",)
    venv.reset(options={"reset_mask": np.zeros(2, bool)})  # the allowed key still works


# --------------------------------------------------------------------------- discrete clipping
def test_clip_actions_never_clips_a_discrete_index() -> None:
    message = r"out of range: 1099511627776; .*\(clip_actions does not apply to discrete"
    env = coopsearch_env.parallel_env(action_mode="discrete", clip_actions=True, **SMALL)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=rf"action of 'agent_1' is {message}"):
        env.step({"agent_0": PLANNER_ACTION, "agent_1": 2**40})
    assert env.core.step_count == 0
    gym = CoopSearchEnv(action_mode="discrete", clip_actions=True, **SMALL)
    gym.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        gym.step(2**40)
    assert gym.parallel_env.core.step_count == 0
    venv = vector_env(2, action_mode="discrete", clip_actions=True, **SMALL)
    venv.reset(seed=0)
    before = snapshot(venv)
    actions = np.zeros((2, 2), dtype=np.int64)
    actions[1, 0] = 2**40
    with pytest.raises(ValueError, match=r"sub-environment 1, agent_0: action is out of range"):
        venv.step(actions)
    actions[1, 0] = -1
    with pytest.raises(ValueError, match=r"sub-environment 1, agent_0: action is out of range"):
        venv.step(actions)
    assert snapshot(venv) == before
    actions[1, 0] = PLANNER_ACTION
    venv.step(actions)  # in range: steps
