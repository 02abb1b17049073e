"""State bytes are untrusted (``Simulator.from_bytes``, which unpickling uses): a loaded state
satisfies every invariant of a stepped one or is refused with a ``ValueError``. And one
``_core.Simulator`` called from two threads at once refuses the second call with a clear
error instead of pyo3's "Already borrowed"."""

from __future__ import annotations

import json
import pickle
import struct
import threading
from typing import Any

import numpy as np
import pytest

import coopsearch_env
from coopsearch_env import _core

BUSY = "this environment is being stepped by another thread; use one environment per thread"


def _varint(data: bytes, at: int) -> tuple[int, int]:
    """The postcard varint at ``at`` and the offset after it."""
    value = shift = 0
    while True:
        byte = data[at]
        value |= (byte & 0x7F) << shift
        at += 1
        if not byte & 0x80:
            return value, at
        shift += 7


def _encode(value: int) -> bytes:
    out = bytearray()
    while True:
        byte, value = value & 0x7F, value >> 7
        if not value:
            out.append(byte)
            return bytes(out)
        out.append(byte | 0x80)


def _layout(core: Any, data: bytes) -> dict[str, Any]:
    """Offsets of the leading fields of the state (config, grid, started, seed, step,
    poses), checked against the simulator's own values."""
    config_len, at = _varint(data, 0)
    nx_at = at + config_len
    nx, after_nx = _varint(data, nx_at)
    ny, at = _varint(data, after_nx)
    assert (ny, nx) == core.global_uncertainty().shape
    _seed, step_at = _varint(data, at + 16 + 1)  # cell sizes, started
    step, after_step = _varint(data, step_at)
    assert step == core.step_count
    n, poses_at = _varint(data, after_step)
    poses = np.frombuffer(data, dtype="<f8", count=3 * n, offset=poses_at).reshape(n, 3)
    assert np.array_equal(poses, core.poses())
    return {"nx": (nx_at, after_nx, nx), "step": (step_at, after_step), "poses": poses_at}


def _splice(data: bytes, span: tuple[int, int], new: bytes) -> bytes:
    return data[: span[0]] + new + data[span[1] :]


def _f64(value: float) -> bytes:
    return struct.pack("<d", value)


@pytest.fixture
def core() -> Any:
    """An environment's core after a few steps with every agent on the planner."""
    env = coopsearch_env.parallel_env(n_agents=4, max_steps=30, sigma=2.0)
    env.reset(seed=3)
    plan = np.array([0.0, 0.0, 1.0], dtype=np.float32)
    for _ in range(5):
        env.step(dict.fromkeys(env.agents, plan))
    return env.core


def _on_the_planner(sim: Any) -> np.ndarray:
    """Every agent's normalised action "use the IDC planner" (hybrid mode: a[2] > 0)."""
    actions = np.zeros((sim.n_agents, 3), dtype=np.float32)
    actions[:, 2] = 1.0
    return actions


def _refused(data: bytes, match: str) -> None:
    with pytest.raises(ValueError, match="corrupt serialised state") as info:
        _core.Simulator.from_bytes(data)
    assert match in str(info.value)


def test_untampered_bytes_load_and_continue_identically(core: Any) -> None:
    data = core.to_bytes()
    copy = _core.Simulator.from_bytes(data)
    assert copy.to_bytes() == data
    clone = pickle.loads(pickle.dumps(core))
    for sim in (core, clone):
        sim.step(_on_the_planner(sim))
    assert clone.to_bytes() == core.to_bytes()


def test_a_grid_size_that_wraps_the_cell_count_is_refused(core: Any) -> None:
    # nx + 2**63 times ny = 10 wraps to nx * ny: the size check passed, the next step panicked.
    data = core.to_bytes()
    start, end, nx = _layout(core, data)["nx"]
    _refused(_splice(data, (start, end), _encode(nx + 2**63)), "grid")
    _refused(_splice(data, (start, end), _encode(2**64 - 1)), "grid")


@pytest.mark.parametrize(
    ("entry", "value"),
    [(0, float("nan")), (0, float("inf")), (1, 1e9), (1, -0.5), (0, 150.5), (2, 7.0)],
)
def test_poses_that_are_not_finite_free_points_are_refused(
    core: Any, entry: int, value: float
) -> None:
    data = core.to_bytes()
    at = _layout(core, data)["poses"] + 8 * entry
    _refused(data[:at] + _f64(value) + data[at + 8 :], "pose of agent 0")


@pytest.mark.parametrize("step", [31, 2**40, 2**64 - 1])
def test_step_counters_beyond_the_episode_are_refused(core: Any, step: int) -> None:
    data = core.to_bytes()
    _refused(_splice(data, _layout(core, data)["step"], _encode(step)), "max_steps")


def test_scan_times_in_the_future_or_not_finite_are_refused(core: Any) -> None:
    data = core.to_bytes()
    # Scans happen at sensing instants j * dt / scan_substeps (0.125 s apart); those
    # between step ends appear only as scan and detection times.
    instants = [j * 0.5 / 4 for j in range(1, 4 * core.step_count) if j % 4]
    times = [s for s in instants if _f64(s) in data]
    assert times, "no scan time found in the state"
    for bad in (float("nan"), core.time + 0.5, 1e300, -1.0):
        _refused(data.replace(_f64(times[-1]), _f64(bad)), "")


def test_plan_points_far_outside_the_area_are_refused(core: Any) -> None:
    # A plan end point at y = 1e9 made render() draw a line of 4e9 pixels, point by point.
    data = core.to_bytes()
    end_y = core.last_plan(0)["chosen"][-1, 1]
    assert _f64(end_y) in data
    for bad in (1e9, float("nan"), -1e-6):
        _refused(data.replace(_f64(end_y), _f64(bad)), "plan")


def test_a_tampered_pickle_is_refused(core: Any) -> None:
    x = core.poses()[0, 0]
    pickled = pickle.dumps(core)
    assert _f64(x) in pickled
    with pytest.raises(ValueError, match="pose of agent 0"):
        pickle.loads(pickled.replace(_f64(x), _f64(float("nan")), 1))


def test_random_byte_flips_are_refused_or_load_a_sane_state(core: Any) -> None:
    data = core.to_bytes()
    rng = np.random.default_rng(7)
    for _ in range(200):
        tampered = bytearray(data)
        for at in rng.integers(0, len(data), size=int(rng.integers(1, 4))):
            tampered[at] ^= int(rng.integers(1, 256))
        try:
            sim = _core.Simulator.from_bytes(bytes(tampered))
        except ValueError:
            continue
        low, high = sim.obs_bounds()
        for _ in range(2):
            obs = sim.observations()
            assert np.all(np.isfinite(obs)) and np.all(obs >= low) and np.all(obs <= high)
            assert sim.render_rgb().ndim == 3
            try:
                sim.step(_on_the_planner(sim))
            except RuntimeError:  # the episode has ended
                break


def test_two_threads_on_one_simulator_get_a_clear_error() -> None:
    """Both threads step the same simulator with every agent on the planner (the step
    releases the interpreter lock while agents plan) and read it in between. Whatever the
    interleaving, each call succeeds or raises exactly BUSY, and the simulator has taken
    exactly the successful steps: it equals a simulator stepped that often alone."""
    config = json.dumps({"n_agents": 6, "planner_nodes": 60, "max_steps": 200})
    sim = _core.Simulator(config)
    sim.reset(11)
    plan = _on_the_planner(sim)
    steps = [0, 0]
    unexpected: list[BaseException] = []
    start = threading.Barrier(2)

    def work(me: int) -> None:
        calls = [
            ("step", lambda: sim.step(plan)),
            ("poses", sim.poses),
            ("observations", sim.observations),
        ]
        start.wait()
        for _ in range(25):
            for name, call in calls:
                try:
                    call()
                except RuntimeError as error:
                    if str(error) != BUSY:
                        unexpected.append(error)
                    continue
                except Exception as error:  # reported by the assert below
                    unexpected.append(error)
                    continue
                if name == "step":
                    steps[me] += 1

    threads = [threading.Thread(target=work, args=(k,)) for k in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert unexpected == []
    assert sim.step_count == sum(steps) > 0
    alone = _core.Simulator(config)
    alone.reset(11)
    for _ in range(sum(steps)):
        alone.step(plan)
    assert alone.to_bytes() == sim.to_bytes()
