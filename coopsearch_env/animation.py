"""Animation frames that explain themselves, over the core's ``render()`` picture.

The core draws the global uncertainty map, obstacles, targets, sensor circles, the agents and
the plans of the agents on the IDC planner (``rust/core/src/render.rs``). This module adds
what a viewer needs to read an animation (presentation only, no physics): a title strip with
the time, M'[eta] so far and the collision counts; collisions marked where they happened;
optionally the candidate branches of the planning agents; optionally one agent's own map
``U_i`` beside the global map; and, around one or more such panels, a colour bar for eta and a
legend. ``baselines/record.py`` turns the frames into a GIF or an MP4.

Pillow is needed to draw (``pip install coopsearch-env[experiments]``); it is imported when
the first frame is drawn, not with the package.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from coopsearch_env import _core

if TYPE_CHECKING:
    from PIL import ImageDraw, ImageFont

    from coopsearch_env.parallel_env import CoopSearchParallelEnv

__all__ = [
    "AGENT_PALETTE",
    "SCANNED",
    "UNCERTAIN",
    "EpisodePanel",
    "GifQuantizer",
    "compose",
    "eta_colours",
    "gif_palette",
    "map_image",
    "world_to_pixel",
]

INSTALL_HINT = "pip install coopsearch-env[experiments]"

Rgb = tuple[int, int, int]

# The core's colours and sizes, read from the core (rust/core/src/render.rs), which draws
# with them: eta = 0 is SCANNED, eta = 1 UNCERTAIN; agent i has AGENT_PALETTE[i % 8].
_CORE_PALETTE = _core.render_palette()


def _core_rgb(name: str) -> Rgb:
    r, g, b = _CORE_PALETTE[name]
    return (int(r), int(g), int(b))


SCANNED: Rgb = _core_rgb("scanned")
UNCERTAIN: Rgb = _core_rgb("uncertain")
TARGET_FRESH: Rgb = _core_rgb("target_fresh")
TARGET_STRONG: Rgb = _core_rgb("target_strong")
GUESS: Rgb = _core_rgb("guess")
OBSTACLE: Rgb = _core_rgb("obstacle")
AGENT_PALETTE: tuple[Rgb, ...] = tuple(
    (int(r), int(g), int(b)) for r, g, b in _CORE_PALETTE["agents"]
)
#: Metres: the core's agent body radius and heading marker length.
AGENT_RADIUS: float = float(_CORE_PALETTE["agent_radius"])
HEADING_LENGTH: float = float(_CORE_PALETTE["heading_length"])
# This module's own colours.
BACKGROUND: Rgb = (28, 28, 32)
TEXT: Rgb = (240, 240, 240)
MUTED: Rgb = (170, 170, 176)
WHITE: Rgb = (255, 255, 255)
AGENT_CONTACT: Rgb = (255, 40, 40)
WALL_HIT: Rgb = (255, 150, 0)

#: Steps a collision keeps its large ring; afterwards a small cross stays where it happened.
COLLISION_HOLD_STEPS = 12
#: Metres: the ring of a fresh collision, the cross of an old one, the own-map agent's ring.
COLLISION_RING = 4.0
COLLISION_CROSS = 1.6
AGENT_RING = 3.5


def eta_colours(eta: NDArray[np.floating[Any]] | float) -> NDArray[np.uint8]:
    """The colour the core paints a cell of uncertainty ``eta`` with: shape ``(..., 3)``.

    The core computes it (``_core.eta_colours``): ``eta`` clamped to ``[0, 1]``, the ramp
    from ``SCANNED`` to ``UNCERTAIN``, each channel rounded. NaN raises ``ValueError``.
    """
    return _core.eta_colours(np.asarray(eta, dtype=np.float64))


def map_image(
    eta: NDArray[np.floating[Any]], width_m: float, height_m: float, ppm: float
) -> NDArray[np.uint8]:
    """A map of cell uncertainties ``eta`` (``(ny, nx)``, row 0 the bottom row, as
    ``global_uncertainty()`` and ``agent_uncertainty(i)`` give it) as the core paints the
    global map: ``(round(height_m ppm), round(width_m ppm), 3)``, row 0 at the top; each pixel
    takes the cell under its centre."""
    eta = np.asarray(eta, dtype=np.float64)
    ny, nx = eta.shape
    width, height = max(1, round(width_m * ppm)), max(1, round(height_m * ppm))
    x = (np.arange(width) + 0.5) / ppm
    y = height_m - (np.arange(height) + 0.5) / ppm
    col = np.clip(np.floor(x / (width_m / nx)).astype(np.int64), 0, nx - 1)
    row = np.clip(np.floor(y / (height_m / ny)).astype(np.int64), 0, ny - 1)
    cells: NDArray[np.uint8] = eta_colours(eta)  # colour the cells, then pick the pixels
    pixels: NDArray[np.uint8] = cells[row[:, None], col[None, :]]
    return pixels


def world_to_pixel(
    xy: NDArray[np.floating[Any]] | Sequence[float], height_m: float, ppm: float
) -> NDArray[np.float64]:
    """Pillow coordinates of world points ``(..., 2)`` in metres.

    The core puts the world point ``(x, y)`` into pixel column ``floor(x ppm)`` and row
    ``floor((height - y) ppm)`` (row 0 at the top, y pointing up); Pillow's integer
    coordinates are pixel centres, hence the half-pixel shift.
    """
    p = np.asarray(xy, dtype=np.float64)
    return np.stack([p[..., 0] * ppm - 0.5, (height_m - p[..., 1]) * ppm - 0.5], axis=-1)


def gif_palette(eta_levels: int = 8) -> list[Rgb]:
    """A fixed palette for every frame of a GIF: ``eta_levels`` shades of the eta ramp, the
    target ramp, the agents and the annotations (under 64 colours).

    One palette for all frames keeps the colours from flickering; few eta shades keep a GIF
    small, since the map's cells then change colour less often as their uncertainty regrows.
    The palette has no other colours near the ramp, so every map pixel snaps to a shade.
    """
    if not 2 <= eta_levels <= 64:
        raise ValueError(f"eta_levels must be in [2, 64], got {eta_levels}")
    colours: list[Rgb] = [_rgb(eta_colours(s)) for s in np.linspace(0.0, 1.0, eta_levels)]
    colours += [_rgb(c) for c in _core.target_colours(np.linspace(0.0, 1.0, 4))]
    colours += list(AGENT_PALETTE)
    colours += [BACKGROUND, TEXT, MUTED, WHITE, GUESS, AGENT_CONTACT, WALL_HIT, OBSTACLE]
    # anti-aliased text on the dark strips
    colours += [_mix(BACKGROUND, TEXT, s) for s in (0.25, 0.5, 0.75)]
    return list(dict.fromkeys(colours))


class GifQuantizer:
    """Maps RGB frames onto :func:`gif_palette` indices.

    Colours of the eta ramp (the core's map cells, within rounding of the line from
    ``SCANNED`` to ``UNCERTAIN``) snap to the nearest eta shade, every other colour to the
    nearest palette colour; plain nearest-colour mapping would send some light cells to the
    greys of the annotations. Each distinct colour is looked up once, then kept in a table
    of all 2**24 colours (16 MiB), so a frame costs one table look-up per pixel.
    """

    #: Marks a colour not looked up yet (the palette has fewer colours).
    _UNKNOWN = 255

    def __init__(self, eta_levels: int = 8) -> None:
        self.eta_levels = eta_levels
        self.palette = gif_palette(eta_levels)
        self._colours = np.asarray(self.palette, dtype=np.float64)
        self._table = np.full(1 << 24, self._UNKNOWN, dtype=np.uint8)

    def __call__(self, frame: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """``(H, W)`` palette indices of an ``(H, W, 3)`` uint8 frame."""
        rgb = np.asarray(frame, dtype=np.uint32)
        keys = (rgb[..., 0] << 16) | (rgb[..., 1] << 8) | rgb[..., 2]
        indices: NDArray[np.uint8] = self._table[keys]
        unknown = indices == self._UNKNOWN
        if unknown.any():
            for key in np.unique(keys[unknown]).tolist():
                self._table[key] = self._index(key)
            indices = self._table[keys]
        return indices

    def _index(self, key: int) -> int:
        c = np.array([(key >> 16) & 255, (key >> 8) & 255, key & 255], dtype=np.float64)
        lo, hi = np.asarray(SCANNED, dtype=np.float64), np.asarray(UNCERTAIN, dtype=np.float64)
        s = float(np.clip(np.dot(c - lo, hi - lo) / np.dot(hi - lo, hi - lo), 0.0, 1.0))
        if np.linalg.norm(lo + s * (hi - lo) - c) <= 1.0:  # a map cell: its eta is s
            return round(s * (self.eta_levels - 1))  # the shades come first in the palette
        return int(np.argmin(((self._colours - c) ** 2).sum(axis=1)))


def _rgb(colour: NDArray[np.uint8]) -> Rgb:
    r, g, b = (int(c) for c in colour)
    return (r, g, b)


def _mix(a: Rgb, b: Rgb, s: float) -> Rgb:
    return (
        round(a[0] + (b[0] - a[0]) * s),
        round(a[1] + (b[1] - a[1]) * s),
        round(a[2] + (b[2] - a[2]) * s),
    )


def _pil() -> Any:
    try:
        from PIL import Image, ImageDraw, ImageFont
    except ImportError as exc:
        raise ImportError(f"drawing animation frames needs Pillow: {INSTALL_HINT}") from exc
    return Image, ImageDraw, ImageFont


def _font(size: int) -> ImageFont.FreeTypeFont | ImageFont.ImageFont:
    _, _, image_font = _pil()
    try:
        return image_font.load_default(size=size)  # type: ignore[no-any-return]
    except TypeError:  # Pillow < 10.1 has only the fixed bitmap font
        return image_font.load_default()  # type: ignore[no-any-return]


def _font_size(width_px: int) -> int:
    return int(np.clip(round(width_px / 34), 10, 16))


@dataclass(frozen=True)
class Collision:
    """Where and when an agent collided: ``kind`` is ``"agent"`` or ``"wall"``."""

    x: float
    y: float
    step: int
    kind: str


class EpisodePanel:
    """One policy's panel of an animation, following one env through its episode.

    Call :meth:`observe` after every ``env.step`` (it records collisions and which agents
    planned) and :meth:`draw` for a frame. ``own_map`` is the index of an agent whose own
    map ``U_i`` is drawn to the right of the global map (``None``: the global map alone).
    ``candidates`` also draws every candidate branch of the planning agents.
    """

    def __init__(
        self,
        env: CoopSearchParallelEnv,
        title: str,
        *,
        own_map: int | None = None,
        candidates: bool = False,
    ) -> None:
        n = env.config.n_agents
        if own_map is not None and not 0 <= own_map < n:
            raise ValueError(f"own_map must be an agent index in [0, {n}), got {own_map}")
        self.env = env
        self.title = title
        self.own_map = own_map
        self.candidates = candidates
        self.collisions: list[Collision] = []
        self.planning: list[int] = []
        self.agent_collisions = 0
        self.obstacle_collisions = 0

    def reset(self) -> None:
        """Forget the collisions of a previous episode (call after ``env.reset``)."""
        self.collisions = []
        self.planning = []
        self.agent_collisions = 0
        self.obstacle_collisions = 0

    def observe(self, infos: Mapping[str, Mapping[str, Any]]) -> None:
        """Take note of one step's ``infos``."""
        poses = self.env.core.poses()
        step = int(self.env.core.step_count)
        self.planning = []
        for i, name in enumerate(self.env.possible_agents):
            info = infos.get(name)
            if info is None:
                continue
            x, y = float(poses[i, 0]), float(poses[i, 1])
            if int(info["agent_collisions"]):
                self.collisions.append(Collision(x, y, step, "agent"))
            if int(info["obstacle_collisions"]):
                self.collisions.append(Collision(x, y, step, "wall"))
            if info["used_planner"]:
                self.planning.append(i)
        metrics = self.env.core.metrics()
        self.agent_collisions = int(metrics["agent_collisions"])
        self.obstacle_collisions = int(metrics["obstacle_collisions"])

    # -------------------------------------------------------------------------- drawing
    @property
    def map_size(self) -> tuple[int, int]:
        """``(width, height)`` in pixels of the map the core renders."""
        c = self.env.config
        return max(1, round(c.width * c.pixels_per_meter)), max(
            1, round(c.height * c.pixels_per_meter)
        )

    def header_height(self) -> int:
        return _font_size(self.map_size[0]) * 2 + 10

    def draw(self) -> NDArray[np.uint8]:
        """The panel now: a title strip over the global map (and ``U_i``), ``(H, W, 3)``."""
        image_mod, draw_mod, _ = _pil()
        env = self.env
        frame = env.render()
        if frame is None:  # pragma: no cover - record.py makes the env in rgb_array mode
            raise RuntimeError("the env must be made with render_mode='rgb_array'")
        world = image_mod.fromarray(frame)
        pen = draw_mod.Draw(world, "RGBA")
        poses = env.core.poses()
        step = int(env.core.step_count)
        plans = env.last_plans() if self.candidates and self.planning else {}
        for i in self.planning:
            plan = plans.get(env.possible_agents[i])
            if plan is None:
                continue
            colour = AGENT_PALETTE[i % len(AGENT_PALETTE)]
            for k, branch in enumerate(plan["candidates"]):
                if k != plan["chosen_index"]:
                    self._polyline(pen, branch, (*colour, 128), 1)
        for hit in self.collisions:
            self._collision(pen, hit, step)
        if self.own_map is not None:
            self._ring(pen, poses[self.own_map], AGENT_RING, WHITE, 2)

        width, height = self.map_size
        gap = 4 if self.own_map is not None else 0
        total = width * (2 if self.own_map is not None else 1) + gap
        header = self.header_height()
        panel = image_mod.new("RGB", (total, header + height), BACKGROUND)
        panel.paste(world, (0, header))
        if self.own_map is not None:
            panel.paste(self._own_map_image(poses), (width + gap, header))
        self._header(draw_mod.Draw(panel), total)
        return np.asarray(panel, dtype=np.uint8)

    def _own_map_image(self, poses: NDArray[np.float64]) -> Any:
        image_mod, draw_mod, _ = _pil()
        c = self.env.config
        i = self.own_map
        assert i is not None
        eta = self.env.core.agent_uncertainty(i)
        image = image_mod.fromarray(map_image(eta, c.width, c.height, c.pixels_per_meter))
        pen = draw_mod.Draw(image, "RGBA")
        pose = poses[i]
        colour = AGENT_PALETTE[i % len(AGENT_PALETTE)]
        self._ring(pen, pose, c.sensor_radius, WHITE, 1)
        self._disc(pen, pose, AGENT_RADIUS, colour)
        tip = pose[:2] + HEADING_LENGTH * np.array([math.cos(pose[2]), math.sin(pose[2])])
        self._polyline(pen, np.stack([pose[:2], tip]), WHITE, 1)
        size = _font_size(self.map_size[0])
        label = f"{self.env.possible_agents[i]}'s own map U_{i}"
        font = _font(size)
        box = pen.textbbox((4, 3), label, font=font)
        pen.rectangle((box[0] - 3, box[1] - 2, box[2] + 3, box[3] + 2), fill=(*BACKGROUND, 200))
        pen.text((4, 3), label, font=font, fill=TEXT)
        return image

    def _header(self, pen: ImageDraw.ImageDraw, width: int) -> None:
        size = _font_size(self.map_size[0])
        big, small = _font(size + 1), _font(size)
        core = self.env.core
        metrics = core.metrics()
        pen.text((6, 3), self.title, font=big, fill=TEXT)
        stats = f"t = {core.time:5.1f} s    M'[eta] = {metrics['mean_uncertainty']:.3f}"
        hits = f"collisions: {self.agent_collisions} agent, {self.obstacle_collisions} wall"
        for line, text in enumerate((stats, hits)):
            right = pen.textbbox((0, 0), text, font=small)[2]
            pen.text((width - right - 6, 4 + line * (size + 2)), text, font=small, fill=TEXT)

    # metres to pixels for every primitive
    def _px(self, xy: NDArray[np.float64]) -> NDArray[np.float64]:
        c = self.env.config
        return world_to_pixel(np.asarray(xy)[..., :2], c.height, c.pixels_per_meter)

    def _polyline(
        self, pen: ImageDraw.ImageDraw, states: NDArray[np.float64], colour: Any, width: int
    ) -> None:
        points = [tuple(p) for p in self._px(np.asarray(states)).tolist()]
        if len(points) >= 2:
            pen.line(points, fill=colour, width=width)

    def _ring(
        self, pen: ImageDraw.ImageDraw, xy: NDArray[np.float64], r: float, colour: Any, width: int
    ) -> None:
        cx, cy = self._px(np.asarray(xy)).tolist()
        rp = r * self.env.config.pixels_per_meter
        pen.ellipse((cx - rp, cy - rp, cx + rp, cy + rp), outline=colour, width=width)

    def _disc(
        self, pen: ImageDraw.ImageDraw, xy: NDArray[np.float64], r: float, colour: Any
    ) -> None:
        cx, cy = self._px(np.asarray(xy)).tolist()
        rp = r * self.env.config.pixels_per_meter
        pen.ellipse((cx - rp, cy - rp, cx + rp, cy + rp), fill=colour)

    def _collision(self, pen: ImageDraw.ImageDraw, hit: Collision, step: int) -> None:
        colour = AGENT_CONTACT if hit.kind == "agent" else WALL_HIT
        xy = np.array([hit.x, hit.y])
        if step - hit.step < COLLISION_HOLD_STEPS:
            self._ring(pen, xy, COLLISION_RING, colour, 2)
            return
        cx, cy = self._px(xy).tolist()
        h = max(2.0, COLLISION_CROSS * self.env.config.pixels_per_meter)
        pen.line((cx - h, cy - h, cx + h, cy + h), fill=colour, width=1)
        pen.line((cx - h, cy + h, cx + h, cy - h), fill=colour, width=1)


# ------------------------------------------------------------------------------ composition
LEGEND = (
    ("agent", "disc"),
    ("planned branch", "plan"),
    ("guessed neighbour branch", "guess"),
    ("sensor range", "sensor"),
    ("target (red: strong, yellow: just seen)", "target"),
    ("agent contact", "contact"),
    ("wall hit", "wall"),
)


def compose(
    panels: Sequence[NDArray[np.uint8]], map_top: int, map_height: int
) -> NDArray[np.uint8]:
    """Panels side by side, a colour bar for eta on the right, a legend below.

    ``map_top`` and ``map_height``: the rows of the maps in the panels (the colour bar spans
    them). The result's height and width are even (video encoders need that).
    """
    image_mod, draw_mod, _ = _pil()
    gap = 6
    widths = [p.shape[1] for p in panels]
    height = max(p.shape[0] for p in panels)
    size = _font_size(min(widths))
    font = _font(size)
    bar_width = size * 4
    width = sum(widths) + gap * (len(panels) - 1) + bar_width
    legend = _legend_layout(font, size, width)
    legend_height = (size + 6) * len(legend) + 6
    total_h = height + legend_height
    canvas = image_mod.new("RGB", (width + width % 2, total_h + total_h % 2), BACKGROUND)
    x = 0
    for p in panels:
        canvas.paste(image_mod.fromarray(p), (x, 0))
        x += p.shape[1] + gap
    pen = draw_mod.Draw(canvas)
    _colour_bar(canvas, pen, x - gap + 8, map_top, size, map_height, font)
    _legend(pen, legend, height + 4, size, font)
    return np.asarray(canvas, dtype=np.uint8)


def _colour_bar(
    canvas: Any, pen: ImageDraw.ImageDraw, x0: int, top: int, size: int, height: int, font: Any
) -> None:
    image_mod, _, _ = _pil()
    label_h = size + 4
    bar_top, bar_h = top + label_h, max(2, height - 2 * label_h)
    ramp = eta_colours(np.linspace(1.0, 0.0, bar_h))  # eta = 1 at the top
    strip = np.repeat(ramp[:, None, :], size, axis=1)
    canvas.paste(image_mod.fromarray(strip), (x0, bar_top))
    pen.text((x0, top), "eta", font=font, fill=TEXT)
    for value in (1.0, 0.5, 0.0):
        y = bar_top + (1.0 - value) * (bar_h - 1)
        pen.line((x0 + size, y, x0 + size + 3, y), fill=TEXT)
        pen.text((x0 + size + 5, y - size / 2), f"{value:g}", font=font, fill=TEXT)


def _legend_layout(font: Any, size: int, width: int) -> list[list[tuple[str, str]]]:
    """The legend's items wrapped into lines of at most ``width`` pixels."""
    lines: list[list[tuple[str, str]]] = [[]]
    used = 6
    for label, glyph in LEGEND:
        need = size * 2 + int(font.getlength(label)) + size
        if lines[-1] and used + need > width:
            lines.append([])
            used = 6
        lines[-1].append((label, glyph))
        used += need
    return lines


def _legend(
    pen: ImageDraw.ImageDraw, lines: list[list[tuple[str, str]]], top: int, size: int, font: Any
) -> None:
    for row, items in enumerate(lines):
        x, y = 6.0, float(top + row * (size + 6))
        mid = y + size / 2 + 1
        for label, glyph in items:
            _glyph(pen, glyph, x, mid, size)
            x += size * 1.6
            pen.text((x, y), label, font=font, fill=MUTED)
            x += font.getlength(label) + size


def _glyph(pen: ImageDraw.ImageDraw, glyph: str, x: float, mid: float, size: int) -> None:
    r = size * 0.4
    cx = x + size * 0.6
    box = (cx - r, mid - r, cx + r, mid + r)
    if glyph == "disc":
        pen.ellipse(box, fill=AGENT_PALETTE[0])
    elif glyph == "plan":
        pen.line((x, mid + r, x + size * 1.2, mid - r), fill=AGENT_PALETTE[1], width=2)
    elif glyph == "guess":
        pen.line((x, mid + r, x + size * 1.2, mid - r), fill=GUESS, width=2)
    elif glyph == "sensor":
        pen.ellipse(box, outline=WHITE, width=1)
    elif glyph == "target":
        pen.rectangle((cx - r - 2, mid - r, cx - 1, mid + r), fill=TARGET_STRONG)
        pen.rectangle((cx + 1, mid - r, cx + r + 2, mid + r), fill=TARGET_FRESH)
    elif glyph == "contact":
        pen.ellipse(box, outline=AGENT_CONTACT, width=2)
    else:
        pen.ellipse(box, outline=WALL_HIT, width=2)
