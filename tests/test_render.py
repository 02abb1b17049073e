from __future__ import annotations

import importlib.util
import sys
from typing import Any

import numpy as np
import pytest

import coopsearch_env
from coopsearch_env import rendering


def test_rgb_array_frame(make_env: Any) -> None:
    env = make_env(n_agents=3, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    cfg = env.config
    assert isinstance(frame, np.ndarray)
    assert frame.dtype == np.uint8
    assert frame.shape == (
        round(cfg.height * cfg.pixels_per_meter),
        round(cfg.width * cfg.pixels_per_meter),
        3,
    )
    assert frame.std() > 0, "the frame is one flat colour"
    assert not np.shares_memory(frame, env.render())


def test_pixels_per_meter_scales_the_frame(make_env: Any) -> None:
    env = make_env(n_agents=2, render_mode="rgb_array", pixels_per_meter=2.0)
    env.reset(seed=0)
    frame = env.render()
    assert frame is not None
    assert frame.shape == (200, 300, 3)


def test_frame_changes_as_agents_move(make_env: Any) -> None:
    env = make_env(
        n_agents=2,
        render_mode="rgb_array",
        spawn="explicit",
        start_poses=[[40.0, 50.0, 0.0], [100.0, 50.0, 0.0]],
    )
    env.reset(seed=0)
    first = env.render()
    for _ in range(4):
        env.step({"agent_0": [1.0, 0.0, -1.0], "agent_1": [1.0, 0.5, 1.0]})  # agent_1 plans
    second = env.render()
    assert first is not None and second is not None
    assert not np.array_equal(first, second)


@pytest.mark.parametrize("action_mode", ["control", "discrete"])
def test_frame_changes_as_agents_move_in_other_modes(make_env: Any, action_mode: str) -> None:
    env = make_env(
        n_agents=2,
        render_mode="rgb_array",
        spawn="explicit",
        start_poses=[[40.0, 50.0, 0.0], [100.0, 50.0, 0.0]],
        action_mode=action_mode,
    )
    env.reset(seed=0)
    first = env.render()
    actions: dict[str, Any] = (
        {"agent_0": [1.0, 0.0], "agent_1": [1.0, 0.5]}
        if action_mode == "control"
        else {"agent_0": 8, "agent_1": 11}
    )
    for _ in range(4):
        env.step(actions)
    second = env.render()
    assert first is not None and second is not None
    assert not np.array_equal(first, second)


def test_render_without_mode_warns(make_env: Any) -> None:
    env = make_env(n_agents=2)
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="without a render_mode"):
        assert env.render() is None


def test_render_before_reset(make_env: Any) -> None:
    env = make_env(n_agents=2, render_mode="rgb_array")
    with pytest.raises(RuntimeError, match=r"render\(\) called before reset\(\)"):
        env.render()


@pytest.mark.skipif(importlib.util.find_spec("pygame") is None, reason="pygame not installed")
def test_human_mode_on_a_dummy_display(make_env: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")  # no display needed
    env = make_env(n_agents=2, render_mode="human", max_steps=5)
    env.reset(seed=0)  # human mode renders on reset and on every step
    renderer = env._renderer
    assert renderer is not None and renderer.is_open
    assert env.render() is None
    while env.agents:
        env.step({a: [0.5, 0.0, 1.0 if a == "agent_0" else -1.0] for a in env.agents})
    env.close()
    assert not renderer.is_open
    assert env._renderer is None


def test_human_mode_without_pygame_says_how_to_install(
    make_env: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "pygame", None)  # makes `import pygame` fail
    env = make_env(n_agents=2, render_mode="human")
    with pytest.raises(ImportError, match=r"pip install coopsearch-env\[human\]"):
        env.reset(seed=0)
    with pytest.raises(ImportError, match=r"pip install coopsearch-env\[human\]"):
        rendering.import_pygame()


@pytest.mark.skipif(importlib.util.find_spec("pygame") is None, reason="pygame not installed")
def test_human_mode_without_a_display_fails_clearly(monkeypatch: pytest.MonkeyPatch) -> None:
    import pygame

    def no_display(*args: Any, **kwargs: Any) -> None:
        raise pygame.error("No available video device")

    monkeypatch.setattr(pygame.display, "set_mode", no_display)
    renderer = rendering.HumanRenderer(fps=2)
    with pytest.raises(RuntimeError, match=r"could not open a window.*rgb_array"):
        renderer.show(np.zeros((10, 20, 3), np.uint8))
    renderer.close()


def test_gym_env_renders(monkeypatch: pytest.MonkeyPatch) -> None:
    env = coopsearch_env.CoopSearchEnv(n_agents=2, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert isinstance(frame, np.ndarray) and frame.ndim == 3
    env.close()
