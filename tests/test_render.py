from __future__ import annotations

import importlib.util
import pickle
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


def test_human_mode_without_pygame_warns_how_to_install(
    make_env: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "pygame", None)  # makes `import pygame` fail
    with pytest.warns(
        rendering.NoWindowWarning,
        match=r"pygame is not installed \(pip install coopsearch-env\[human\]\)\. Use "
        r'render_mode="rgb_array"',
    ):
        env = make_env(n_agents=2, render_mode="human")
    env.reset(seed=0)  # renders, shows nothing, warns no more
    assert env.render() is None
    with pytest.raises(ImportError, match=r"pip install coopsearch-env\[human\]"):
        rendering.import_pygame()


@pytest.mark.skipif(importlib.util.find_spec("pygame") is None, reason="pygame not installed")
def test_a_window_that_cannot_open_warns_once(monkeypatch: pytest.MonkeyPatch) -> None:
    import pygame

    tries: list[tuple[int, int]] = []

    def no_display(size: tuple[int, int]) -> None:
        tries.append(size)
        raise pygame.error("No available video device")

    monkeypatch.setattr(pygame.display, "set_mode", no_display)
    renderer = rendering.HumanRenderer(fps=2)
    with pytest.warns(
        rendering.NoWindowWarning,
        match=r"pygame could not open a window \(No available video device\)\. Use "
        r'render_mode="rgb_array"',
    ):
        renderer.show(np.zeros((10, 20, 3), np.uint8))
    renderer.show(np.zeros((10, 20, 3), np.uint8))  # dropped, without a warning or a retry
    assert tries == [(20, 10)] and renderer.unavailable and not renderer.is_open
    renderer.close()


def test_gym_env_renders(monkeypatch: pytest.MonkeyPatch) -> None:
    env = coopsearch_env.CoopSearchEnv(n_agents=2, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert isinstance(frame, np.ndarray) and frame.ndim == 3
    env.close()


def no_display(monkeypatch: pytest.MonkeyPatch, platform: str = "linux") -> None:
    """A Linux machine without X11 or Wayland and without a chosen SDL driver."""
    for name in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(sys, "platform", platform)


HEADLESS_MESSAGE = (
    r'^render_mode="human" shows nothing here: no display \(neither DISPLAY nor '
    r'WAYLAND_DISPLAY is set\)\. Use render_mode="rgb_array"'
)


def test_human_mode_without_a_display_warns_at_construction(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    no_display(monkeypatch)
    with pytest.warns(rendering.NoWindowWarning, match=HEADLESS_MESSAGE) as record:
        par = coopsearch_env.parallel_env(n_agents=2, render_mode="human")
    # the warning names the caller's line, not the package's internals
    assert [w.filename for w in record] == [__file__]
    with pytest.warns(UserWarning, match=HEADLESS_MESSAGE):
        gym = coopsearch_env.CoopSearchEnv(n_agents=2, render_mode="human")
    # both run (warnings are errors here: a second warning would fail the test)
    par.reset(seed=0)
    par.step({a: [0.5, 0.0, -1.0] for a in par.agents})
    assert par.render() is None
    gym.reset(seed=0)
    gym.step(np.zeros(3, np.float32))
    assert gym.render() is None
    par.close()
    gym.close()
    # the alternative it names works
    env = coopsearch_env.parallel_env(n_agents=2, render_mode="rgb_array")
    env.reset(seed=0)
    assert env.render() is not None


@pytest.mark.skipif(importlib.util.find_spec("pygame") is None, reason="pygame not installed")
def test_human_mode_without_a_display_neither_opens_a_window_nor_pauses(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import pygame

    no_display(monkeypatch)
    opened: list[Any] = []
    monkeypatch.setattr(pygame.display, "set_mode", lambda size: opened.append(size))
    clock = FakeClock()
    monkeypatch.setattr(pygame.time, "Clock", lambda: clock)
    with pytest.warns(rendering.NoWindowWarning, match=HEADLESS_MESSAGE):
        env = coopsearch_env.parallel_env(n_agents=2, render_mode="human", max_steps=30)
    env.reset(seed=0)
    while env.agents:
        env.step({a: [0.5, 0.0, -1.0] for a in env.agents})
    assert opened == [] and clock.ticks == 0
    env.close()


@pytest.mark.parametrize(
    "environ",
    [
        {"DISPLAY": ":0"},
        {"WAYLAND_DISPLAY": "wayland-0"},
        {"SDL_VIDEODRIVER": "dummy"},  # headless on purpose
        {"SDL_VIDEODRIVER": "offscreen"},
        {"SDL_VIDEODRIVER": "x11", "DISPLAY": ":1"},
    ],
)
def test_a_display_or_a_chosen_driver_is_accepted(
    monkeypatch: pytest.MonkeyPatch, environ: dict[str, str]
) -> None:
    no_display(monkeypatch)
    for name, value in environ.items():
        monkeypatch.setenv(name, value)
    assert rendering.display_problem() is None
    coopsearch_env.parallel_env(n_agents=2, render_mode="human")  # no window before reset


@pytest.mark.parametrize("platform", ["win32", "darwin"])
def test_other_platforms_have_a_display(monkeypatch: pytest.MonkeyPatch, platform: str) -> None:
    no_display(monkeypatch, platform)
    assert rendering.display_problem() is None


def test_an_unpickled_env_checks_the_display_at_its_first_frame(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    env = coopsearch_env.parallel_env(n_agents=2, render_mode="human")
    clone = pickle.loads(pickle.dumps(env))  # e.g. sent to a headless worker
    no_display(monkeypatch)
    with pytest.warns(rendering.NoWindowWarning, match=HEADLESS_MESSAGE):
        clone.reset(seed=0)  # human mode renders on reset
    clone.step({a: [0.5, 0.0, -1.0] for a in clone.agents})  # no second warning
    clone.close()


class FakeClock:
    def __init__(self) -> None:
        self.ticks = 0

    def tick(self, fps: float) -> None:
        self.ticks += 1


@pytest.mark.skipif(importlib.util.find_spec("pygame") is None, reason="pygame not installed")
def test_an_sdl_fallback_to_a_headless_driver_warns_and_shows_nothing(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """SDL that found no usable display falls back to "offscreen" on its own: a warning and
    no window, not an invisible window that sleeps between frames."""
    import pygame

    no_display(monkeypatch)
    monkeypatch.setenv("DISPLAY", ":99")  # set, but SDL cannot use it
    monkeypatch.setattr(pygame.display, "init", lambda: None)
    monkeypatch.setattr(pygame.display, "set_mode", lambda size: pygame.Surface(size))
    monkeypatch.setattr(pygame.display, "get_driver", lambda: "offscreen")
    quits: list[bool] = []
    monkeypatch.setattr(pygame.display, "quit", lambda: quits.append(True))
    renderer = rendering.HumanRenderer(fps=2)
    with pytest.warns(
        rendering.NoWindowWarning, match=r"fell back to its 'offscreen' driver.*rgb_array"
    ):
        renderer.show(np.zeros((10, 20, 3), np.uint8))
    assert not renderer.is_open and quits
    renderer.show(np.zeros((10, 20, 3), np.uint8))  # dropped, without a second warning


@pytest.mark.skipif(importlib.util.find_spec("pygame") is None, reason="pygame not installed")
@pytest.mark.parametrize(("driver", "ticks"), [("dummy", 0), ("offscreen", 0), ("x11", 2)])
def test_headless_drivers_do_not_pause_between_frames(
    monkeypatch: pytest.MonkeyPatch, driver: str, ticks: int
) -> None:
    import pygame

    monkeypatch.setenv("SDL_VIDEODRIVER", driver)
    monkeypatch.setattr(pygame.display, "init", lambda: None)
    monkeypatch.setattr(pygame.display, "set_mode", lambda size: pygame.Surface(size))
    monkeypatch.setattr(pygame.display, "get_driver", lambda: driver)
    monkeypatch.setattr(pygame.display, "flip", lambda: None)
    monkeypatch.setattr(pygame.event, "pump", lambda: None)
    monkeypatch.setattr(pygame.display, "set_caption", lambda caption: None)
    monkeypatch.setattr(pygame.display, "quit", lambda: None)
    clock = FakeClock()
    monkeypatch.setattr(pygame.time, "Clock", lambda: clock)
    renderer = rendering.HumanRenderer(fps=2)
    for _ in range(2):
        renderer.show(np.zeros((10, 20, 3), np.uint8))
    assert clock.ticks == ticks
    renderer.close()
