"""``render_mode="human"``: shows the core's rgb frames in a pygame window.

pygame is optional (``pip install coopsearch-env[human]``) and imported only when a window is
first needed. Without a display SDL would quietly fall back to its offscreen driver and show
nothing, so a missing display is an error (:func:`check_display`), unless ``SDL_VIDEODRIVER``
names a driver: ``SDL_VIDEODRIVER=dummy`` (or ``offscreen``) runs the human-mode code headless
on purpose, for tests, without pausing between frames.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["HEADLESS_DRIVERS", "HumanRenderer", "check_display", "display_problem", "import_pygame"]

INSTALL_HINT = "pip install coopsearch-env[human]"
#: SDL video drivers that show nothing.
HEADLESS_DRIVERS: tuple[str, ...] = ("dummy", "offscreen")
_ALTERNATIVES = (
    'use render_mode="rgb_array" (each render() returns the frame as an array, to save or '
    "show yourself), or run where a display is available; SDL_VIDEODRIVER=dummy runs the "
    "human mode headless on purpose (it shows nothing)"
)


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
        return "no display: neither DISPLAY nor WAYLAND_DISPLAY is set"
    return None


def check_display() -> None:
    """Raise RuntimeError when ``render_mode="human"`` could show nothing here."""
    problem = display_problem()
    if problem is not None:
        raise RuntimeError(
            f'render_mode="human" needs a window, but there is {problem}; {_ALTERNATIVES}'
        )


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
    """A window that shows one frame per call, at most ``fps`` frames per second."""

    def __init__(self, fps: float, caption: str = "coopsearch") -> None:
        self.fps = float(fps)
        self.caption = caption
        self._pygame: Any = None
        self._screen: Any = None
        self._clock: Any = None
        self._size: tuple[int, int] | None = None

    @property
    def is_open(self) -> bool:
        return self._screen is not None

    def show(self, frame: NDArray[np.uint8]) -> None:
        """Display an ``(H, W, 3)`` uint8 frame."""
        pg = self._pygame
        if pg is None:
            pg = self._pygame = import_pygame()
        height, width = int(frame.shape[0]), int(frame.shape[1])
        if self._screen is None or self._size != (width, height):
            check_display()  # again: an unpickled environment never ran its constructor
            try:
                pg.display.init()
                self._screen = pg.display.set_mode((width, height))
            except pg.error as exc:
                raise RuntimeError(
                    f"render_mode='human' could not open a window ({exc}); {_ALTERNATIVES}"
                ) from exc
            driver = pg.display.get_driver()
            if driver in HEADLESS_DRIVERS and not os.environ.get("SDL_VIDEODRIVER", "").strip():
                self.close()
                raise RuntimeError(
                    f'render_mode="human" needs a window, but SDL found no display and fell '
                    f"back to its {driver!r} driver, which shows nothing; {_ALTERNATIVES}"
                )
            pg.display.set_caption(self.caption)
            self._clock = pg.time.Clock()
            self._size = (width, height)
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
