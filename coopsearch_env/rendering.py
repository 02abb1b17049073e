"""``render_mode="human"``: shows the core's rgb frames in a pygame window.

pygame is optional (``pip install coopsearch-env[human]``) and imported only when a window is
first needed. Where no window can open (no display, pygame missing, or SDL unable to open one
or falling back on its own to a driver that shows nothing), a human-mode env still works: it
warns once (:class:`NoWindowWarning`, a UserWarning pointing to ``render_mode="rgb_array"``),
then drops every frame without pausing, so that the ecosystem's checkers, which make the env
once per listed render mode, pass on headless CI machines. ``SDL_VIDEODRIVER=dummy`` (or
``offscreen``) runs the human-mode code headless on purpose, for tests, without the warning
and without pausing between frames.
"""

from __future__ import annotations

import importlib.util
import os
import sys
import warnings
from collections.abc import Mapping
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "HEADLESS_DRIVERS",
    "HumanRenderer",
    "NoWindowWarning",
    "display_problem",
    "import_pygame",
    "pygame_problem",
]

INSTALL_HINT = "pip install coopsearch-env[human]"
#: SDL video drivers that show nothing.
HEADLESS_DRIVERS: tuple[str, ...] = ("dummy", "offscreen")
_ALTERNATIVES = (
    'Use render_mode="rgb_array" (render() then returns each frame as an array, to save or '
    "show yourself), or run where a window can open; SDL_VIDEODRIVER=dummy runs the human "
    "mode headless on purpose, without this warning"
)
_PACKAGE_DIR = os.path.dirname(os.path.abspath(__file__)) + os.sep


class NoWindowWarning(UserWarning):
    """``render_mode="human"`` can open no window here: the env runs and shows nothing."""


def display_problem(environ: Mapping[str, str] | None = None) -> str | None:
    """Why no window can open here (``None`` when one can, or when ``SDL_VIDEODRIVER`` names
    the driver to use: the user's choice, headless ones included)."""
    environ = os.environ if environ is None else environ
    if environ.get("SDL_VIDEODRIVER", "").strip():
        return None
    # X11 and Wayland platforms; elsewhere (Windows, macOS) a session always has a display
    if sys.platform.startswith(("linux", "freebsd", "openbsd", "netbsd")) and not (
        environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY")
    ):
        return "no display (neither DISPLAY nor WAYLAND_DISPLAY is set)"
    return None


def pygame_problem() -> str | None:
    """Why pygame cannot be imported (``None`` when it is installed), found without importing
    it."""
    try:
        installed = importlib.util.find_spec("pygame") is not None
    except (ImportError, ValueError):  # ValueError: sys.modules["pygame"] is None
        installed = False
    return None if installed else f"pygame is not installed ({INSTALL_HINT})"


def _stacklevel_outside_package() -> int:
    """The ``stacklevel`` that makes a warning raised by this function's caller name the first
    frame outside this package (the user's ``parallel_env(...)`` or ``step(...)`` line)."""
    frame = sys._getframe(1)
    level = 1
    while frame.f_back is not None and os.path.abspath(frame.f_code.co_filename).startswith(
        _PACKAGE_DIR
    ):
        frame = frame.f_back
        level += 1
    return level


def import_pygame() -> ModuleType:
    """Import pygame, or raise ImportError telling how to install it."""
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import pygame
    except ImportError as exc:
        raise ImportError(
            f'render_mode="human" needs pygame, which is not installed: {INSTALL_HINT}'
        ) from exc
    return pygame


class HumanRenderer:
    """A window that shows one frame per call, at most ``fps`` frames per second; where no
    window can open, a renderer that warns once and drops every frame."""

    def __init__(self, fps: float, caption: str = "coopsearch") -> None:
        self.fps = float(fps)
        self.caption = caption
        self._pygame: Any = None
        self._screen: Any = None
        self._clock: Any = None
        self._size: tuple[int, int] | None = None
        #: why no window can open here (then every frame is dropped); None until one fails
        self.unavailable: str | None = None

    @property
    def is_open(self) -> bool:
        return self._screen is not None

    def check(self) -> bool:
        """Whether a window can open here, judged without opening one (a display, pygame
        installed); where not, warn once and drop every frame from now on."""
        if self.unavailable is None:
            problem = display_problem() or pygame_problem()
            if problem is not None:
                self._give_up(problem)
        return self.unavailable is None

    def _give_up(self, reason: str) -> None:
        self.close()
        self.unavailable = reason
        warnings.warn(
            f'render_mode="human" shows nothing here: {reason}. {_ALTERNATIVES}.',
            NoWindowWarning,
            stacklevel=_stacklevel_outside_package(),
        )

    def show(self, frame: NDArray[np.uint8]) -> None:
        """Display an ``(H, W, 3)`` uint8 frame (or drop it where no window can open)."""
        if self.unavailable is not None:
            return
        height, width = int(frame.shape[0]), int(frame.shape[1])
        if self._screen is None or self._size != (width, height):
            # checked again here: an unpickled environment never ran its constructor
            if not self.check():
                return
            pg = self._pygame
            if pg is None:
                try:
                    pg = self._pygame = import_pygame()
                except ImportError as exc:  # found by pygame_problem, but broken
                    self._give_up(f"pygame could not be imported ({exc.__cause__ or exc})")
                    return
            try:
                pg.display.init()
                self._screen = pg.display.set_mode((width, height))
            except pg.error as exc:
                self._give_up(f"pygame could not open a window ({exc})")
                return
            driver = pg.display.get_driver()
            if driver in HEADLESS_DRIVERS and not os.environ.get("SDL_VIDEODRIVER", "").strip():
                self._give_up(
                    f"SDL found no display and fell back to its {driver!r} driver, which shows "
                    "nothing"
                )
                return
            pg.display.set_caption(self.caption)
            self._clock = pg.time.Clock()
            self._size = (width, height)
        pg = self._pygame
        # pygame surfaces are indexed (x, y): swap the image's row and column axes
        surface = pg.surfarray.make_surface(np.ascontiguousarray(frame.swapaxes(0, 1)))
        self._screen.blit(surface, (0, 0))
        pg.event.pump()
        pg.display.flip()
        # nobody watches a headless display: do not sleep for it (keeps headless tests fast)
        if pg.display.get_driver() not in HEADLESS_DRIVERS:
            self._clock.tick(self.fps)

    def close(self) -> None:
        if self._pygame is not None:
            self._pygame.display.quit()
        self._screen = None
        self._clock = None
        self._size = None
