"""``render_mode="human"``: shows the core's rgb frames in a pygame window.

pygame is optional (``pip install coopsearch-env[human]``) and imported only when a window is
first needed.
"""

from __future__ import annotations

import os
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["HumanRenderer", "import_pygame"]

INSTALL_HINT = "pip install coopsearch-env[human]"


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
            try:
                pg.display.init()
                self._screen = pg.display.set_mode((width, height))
            except pg.error as exc:
                raise RuntimeError(
                    f"render_mode='human' could not open a window ({exc}); without a display "
                    "use render_mode='rgb_array', or set SDL_VIDEODRIVER=dummy"
                ) from exc
            pg.display.set_caption(self.caption)
            self._clock = pg.time.Clock()
            self._size = (width, height)
        # pygame surfaces are indexed (x, y): swap the image's row and column axes
        surface = pg.surfarray.make_surface(np.ascontiguousarray(frame.swapaxes(0, 1)))
        self._screen.blit(surface, (0, 0))
        pg.event.pump()
        pg.display.flip()
        # nobody watches a dummy display: do not sleep for it (keeps headless tests fast)
        if pg.display.get_driver() != "dummy":
            self._clock.tick(self.fps)

    def close(self) -> None:
        if self._screen is not None:
            self._pygame.display.quit()
        self._screen = None
        self._clock = None
        self._size = None
