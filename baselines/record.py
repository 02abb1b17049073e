"""Record one seeded episode as an animated GIF and/or MP4, one policy or several side by side.

Usage::

    python baselines/record.py --policy idc [random ...] [--agents 6] [--sigma 0] [--seed 0]
        [--steps 400] [--stride 2] [--size 600] [--fps 10] [--levels 8] [--own-map AGENT]
        [--candidates] [--config key=value ...] [--out recordings/NAME[.gif|.mp4]] [--quiet]

The README's animation (IDC against random search on the same seed, about 380 KiB)::

    python baselines/record.py --policy idc random --agents 6 --seed 0 --steps 240 \\
        --stride 6 --fps 6 --size 280 --out docs/animations/idc_vs_random.gif

Every policy runs on its own env with the same config and seed, so the panels start from the
same world (targets, starts, noise). Policies: the names of ``coopsearch_env.policies.POLICIES``
(``idc``, ``idc-paper``, ``random``, ``lawnmower``, ``greedy``, ``learned``, ``learned-hybrid``),
an ``.npz`` actor, a ``module:attr`` callable ``(env, seed=...) -> policy`` or a ``.py`` file
defining ``make_policy(env, seed)`` (see ``coopsearch_env.policies.make_policy``).

A frame is drawn at step 0, every ``--stride`` steps and at the last step. Each panel shows
the core's picture (the global uncertainty map, targets, sensor circles, agents, the branch
each planning agent follows and its guessed neighbour branches) with a title strip (time,
M'[eta] so far, collisions), collisions ringed where they happen (a cross stays), and, with
``--own-map AGENT``, that agent's own map ``U_i`` beside the global map; a colour bar for eta
and a legend go around the panels. ``--size`` is the width of one map in pixels (the
renderer's ``pixels_per_meter`` becomes ``size / width``, so lines stay crisp).

``--out``: ``NAME.gif`` writes a GIF, ``NAME.mp4`` an MP4 (H.264), ``NAME`` without a suffix
both; default ``recordings/<policies>_n<n>_s<sigma>_seed<seed>`` (both). The GIF uses one fixed
palette for all frames, which keeps it small. Needs ``pip install coopsearch-env[experiments]``
(Pillow, imageio-ffmpeg; tqdm for the progress bar). Bad input gives one ``error:`` line and
exit status 2.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import script_options as options  # a sibling: this folder is on sys.path
from script_options import config_overrides

from coopsearch_env.animation import EpisodePanel, GifQuantizer, compose
from coopsearch_env.config import CoopSearchConfig
from coopsearch_env.parallel_env import CoopSearchParallelEnv
from coopsearch_env.policies import POLICIES, make_policy, policy_config

FORMATS = (".gif", ".mp4")
#: Config fields that have their own option here.
RESERVED = {
    "n_agents": "--agents",
    "sigma": "--sigma",
    "max_steps": "--steps",
    "max_cycles": "--steps",
    "pixels_per_meter": "--size",
    "render_mode": "(always rgb_array)",
}
INSTALL_HINT = "pip install 'coopsearch-env[experiments]'"


class RecordError(Exception):
    """Bad input or a failed write: reported as one ``error: ...`` line, exit status 2."""


@dataclass(frozen=True)
class Recording:
    """What :func:`record` wrote."""

    paths: tuple[Path, ...]
    frames: int
    width: int
    height: int
    #: ``env.core.metrics()`` of each policy's episode, in panel order.
    metrics: tuple[dict[str, float], ...]


def title_of(label: str) -> str:
    """A panel title for a policy label: a named policy's title
    (``coopsearch_env.policies.POLICIES``), else the attribute or file."""
    if label in POLICIES:
        return POLICIES[label].title
    if label.endswith(".py") or Path(label).is_file():
        return Path(label).stem
    return label.rpartition(":")[2] or label


def slug(label: str) -> str:
    """A policy label as a file-name part: a named policy's name, else its title."""
    text = label if label in POLICIES else title_of(label)
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", text).strip("-.") or "policy"


def outputs_of(out: Path) -> list[Path]:
    """The files ``--out`` names: its suffix picks the format, none means both."""
    if out.suffix.lower() in FORMATS:
        return [out]
    if out.suffix:
        raise RecordError(
            f"--out {str(out)!r}: unknown format {out.suffix!r}; use .gif, .mp4 or no suffix "
            "for both"
        )
    return [out.with_name(out.name + suffix) for suffix in FORMATS]


def check_dependencies(paths: Sequence[Path]) -> None:
    """Fail early (before any episode runs) when a writer is not installed."""
    try:
        import PIL  # noqa: F401
    except ImportError:
        raise RecordError(f"recording needs Pillow: {INSTALL_HINT}") from None
    if any(p.suffix.lower() == ".mp4" for p in paths):
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise RecordError(
                f"writing an MP4 needs imageio-ffmpeg: {INSTALL_HINT} (or write a .gif)"
            ) from None


def check_writable(paths: Sequence[Path]) -> None:
    for folder in dict.fromkeys(p.parent for p in paths):
        try:
            folder.mkdir(parents=True, exist_ok=True)
            with tempfile.NamedTemporaryFile(dir=folder, prefix=".write-test-"):
                pass
        except OSError as exc:
            raise RecordError(f"cannot write to {str(folder)!r}: {exc.strerror or exc}") from None


def make_config(config: Mapping[str, Any], size: int) -> CoopSearchConfig:
    """The env config: ``config`` in rgb_array mode, rendered ``size`` pixels wide."""
    if size < 16:
        raise RecordError(f"--size must be at least 16 pixels, got {size}")
    try:
        base = CoopSearchConfig.from_kwargs(**config)
        return base.replace(render_mode="rgb_array", pixels_per_meter=size / base.width)
    except (TypeError, ValueError) as exc:
        raise RecordError(f"config: {exc}") from None


def own_map_index(spec: str | int | None, n_agents: int) -> int | None:
    """``--own-map``: an agent index or name (``3`` or ``agent_3``)."""
    if spec is None:
        return None
    text = str(spec).strip()
    number = text.removeprefix("agent_")
    if number.isdigit() and 0 <= int(number) < n_agents:
        return int(number)
    raise RecordError(
        f"--own-map {text!r}: no such agent; use an index 0-{n_agents - 1} or agent_0 to "
        f"agent_{n_agents - 1}"
    )


# ------------------------------------------------------------------------------- the episode
@dataclass
class _Run:
    env: CoopSearchParallelEnv
    policy: Any
    panel: EpisodePanel
    observations: dict[str, Any]


class SideBySide:
    """One seeded episode of each policy, on envs of the same config, drawn side by side.

    Builds the envs and policies (a bad policy raises :class:`RecordError` here, before any
    step); :meth:`frames` then runs the episodes.
    """

    def __init__(
        self,
        policies: Sequence[str],
        config: CoopSearchConfig,
        seed: int,
        *,
        own_map: int | None = None,
        candidates: bool = False,
    ) -> None:
        self.config = config
        self.runs: list[_Run] = []
        for label in policies:
            # a policy name may fix config fields: "idc-paper" runs the paper's planner
            env = CoopSearchParallelEnv(config.replace(**policy_config(label)))
            try:
                policy = make_policy(label, env, seed)
            except (TypeError, ValueError) as exc:
                raise RecordError(str(exc)) from None
            observations, _ = env.reset(seed=seed)
            policy.reset(seed)
            panel = EpisodePanel(env, title_of(label), own_map=own_map, candidates=candidates)
            self.runs.append(_Run(env, policy, panel, observations))

    def frame(self) -> np.ndarray:
        """The composed picture now."""
        panel = self.runs[0].panel
        top, height = panel.header_height(), panel.map_size[1]
        return compose([run.panel.draw() for run in self.runs], top, height)

    def frames(self, stride: int = 2, progress: bool = True) -> Iterator[np.ndarray]:
        """A frame at step 0, every ``stride`` steps and at the last step."""
        yield self.frame()
        bar = options.progress_bar(self.config.max_steps, "step", enabled=progress, leave=False)
        try:
            step = 0
            while any(run.env.agents for run in self.runs):
                for run in self.runs:
                    if run.env.agents:  # an episode that ended early keeps its last picture
                        actions = run.policy(run.observations)
                        run.observations, _, _, _, infos = run.env.step(actions)
                        run.panel.observe(infos)
                step += 1
                bar.update(1)
                if step % stride == 0 or not any(run.env.agents for run in self.runs):
                    yield self.frame()
        finally:
            bar.close()

    def metrics(self) -> tuple[dict[str, float], ...]:
        """``env.core.metrics()`` of each policy's episode so far."""
        return tuple(dict(run.env.core.metrics()) for run in self.runs)


def frame_count(steps: int, stride: int) -> int:
    """Frames of an episode of ``steps`` steps: step 0, every ``stride``-th, the last."""
    return steps // stride + 1 + (steps % stride != 0)


# ------------------------------------------------------------------------------- writers
class _GifWriter:
    """Frames on one fixed palette (no dithering: flat map colours stay flat)."""

    def __init__(self, path: Path, fps: float, eta_levels: int) -> None:
        self.path, self.fps = path, fps
        self._quantize = GifQuantizer(eta_levels)
        # not padded to 256 colours: Pillow needs a free index for the transparent pixels
        # of its delta frames
        self._palette = [c for rgb in self._quantize.palette for c in rgb]
        self._frames: list[Any] = []

    def add(self, frame: np.ndarray) -> None:
        from PIL import Image

        indices = self._quantize(frame)
        image = Image.frombytes("P", (indices.shape[1], indices.shape[0]), indices.tobytes())
        image.putpalette(self._palette)
        self._frames.append(image)

    def close(self) -> None:
        first, *rest = self._frames
        with _atomic(self.path) as tmp:
            first.save(
                tmp,
                format="GIF",
                save_all=True,
                append_images=rest,
                duration=round(1000 / self.fps),
                loop=0,
                optimize=True,  # unchanged pixels become transparent: smaller deltas
            )


class _Mp4Writer:
    """H.264 in yuv420p (plays in browsers), streamed to ffmpeg frame by frame."""

    def __init__(self, path: Path, fps: float) -> None:
        self.path, self.fps = path, fps
        self._writer: Any = None
        self._tmp: Path | None = None

    def add(self, frame: np.ndarray) -> None:
        import imageio_ffmpeg

        if self._writer is None:
            self._tmp = _temp_name(self.path)
            height, width = frame.shape[:2]
            self._writer = imageio_ffmpeg.write_frames(
                str(self._tmp),
                (width, height),
                fps=self.fps,
                codec="libx264",
                pix_fmt_out="yuv420p",
                macro_block_size=2,
                quality=7,
                ffmpeg_log_level="error",
            )
            self._writer.send(None)
        self._writer.send(np.ascontiguousarray(frame))

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            assert self._tmp is not None
            os.replace(self._tmp, self.path)

    def abort(self) -> None:
        if self._writer is not None:
            self._writer.close()
            if self._tmp is not None:
                self._tmp.unlink(missing_ok=True)


def _temp_name(path: Path) -> Path:
    # same folder (os.replace stays on one file system), same suffix (ffmpeg picks the
    # container by it)
    return path.with_name(f".{path.stem}.part-{os.getpid()}{path.suffix}")


class _atomic:
    """A temporary name next to ``path`` that becomes ``path`` when the block succeeds."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.tmp = _temp_name(path)

    def __enter__(self) -> Path:
        return self.tmp

    def __exit__(self, kind: Any, *_: Any) -> None:
        if kind is None:
            os.replace(self.tmp, self.path)
        else:
            self.tmp.unlink(missing_ok=True)


def record(
    policies: Sequence[str],
    config: Mapping[str, Any],
    seed: int,
    out: Path,
    *,
    stride: int = 2,
    size: int = 600,
    fps: float = 10.0,
    levels: int = 8,
    own_map: str | int | None = None,
    candidates: bool = False,
    progress: bool = True,
) -> Recording:
    """Record one seeded episode of each policy (side by side) into ``out``.

    ``config``: env keywords (``n_agents``, ``sigma``, ``max_steps``, ``preset``, ...);
    ``out``: see :func:`outputs_of`. Raises :class:`RecordError` for bad input, before any
    episode runs.
    """
    if not policies:
        raise RecordError("--policy needs at least one policy")
    if stride < 1:
        raise RecordError(f"--stride must be at least 1, got {stride}")
    if not (fps > 0 and np.isfinite(fps)):
        raise RecordError(f"--fps must be a positive number, got {fps}")
    if seed < 0:
        raise RecordError(f"--seed must be >= 0, got {seed}")
    if not 2 <= levels <= 64:
        raise RecordError(f"--levels must be in [2, 64], got {levels}")
    paths = outputs_of(Path(out))
    check_dependencies(paths)
    env_config = make_config(config, size)
    agent = own_map_index(own_map, env_config.n_agents)
    episode = SideBySide(policies, env_config, seed, own_map=agent, candidates=candidates)
    check_writable(paths)
    writers: list[Any] = [
        _GifWriter(p, fps, levels) if p.suffix.lower() == ".gif" else _Mp4Writer(p, fps)
        for p in paths
    ]
    count, shape = 0, (0, 0)
    try:
        for image in episode.frames(stride, progress):
            for writer in writers:
                writer.add(image)
            count += 1
            shape = image.shape[:2]
        for writer in writers:
            writer.close()
    except OSError as exc:  # the folder was checked; a full disk, say
        _abort(writers)
        raise RecordError(f"writing {out}: {exc.strerror or exc}") from None
    except BaseException:
        _abort(writers)
        raise
    return Recording(
        paths=tuple(paths),
        frames=count,
        width=int(shape[1]),
        height=int(shape[0]),
        metrics=episode.metrics(),
    )


def _abort(writers: Sequence[Any]) -> None:
    for writer in writers:
        if isinstance(writer, _Mp4Writer):
            writer.abort()


# ------------------------------------------------------------------------------- the CLI
def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = options.script_parser(
        "record.py", __doc__, RecordError, epilog=__doc__.split("\n\n", 2)[2]
    )
    add = parser.add_argument
    add(
        "--policy",
        nargs="+",
        default=["idc"],
        metavar="POLICY",
        help=options.policy_help("; two or more: side by side on the same seed (idc)"),
    )
    add("--agents", type=int, default=6, help="team size n (6)")
    add("--sigma", type=float, default=0.0, help="perception noise in metres (0)")
    options.add_seed(parser, 0, "episode (and policy) seed (0)")
    options.add_steps(parser, "steps of the episode (the config's, 400)")
    add("--stride", type=int, default=2, help="a frame every STRIDE steps (2)")
    add("--size", type=int, default=600, help="width of one map in pixels (600)")
    add("--fps", type=float, default=10.0, help="frames per second of the animation (10)")
    add("--levels", type=int, default=8, help="shades of eta in a GIF, 2-64 (8; an MP4 has all)")
    add("--own-map", default=None, metavar="AGENT", help="also show this agent's own map U_i")
    add("--candidates", action="store_true", help="also draw every candidate branch")
    options.add_overrides(
        parser,
        "env config field, the value parsed as JSON when it parses (repeatable), e.g. "
        "--config preset=obstacles --config tau=5",
        option="--config",
    )
    options.add_out(parser, None, "NAME.gif, NAME.mp4 or NAME (both)")
    add("--quiet", action="store_true", help="no progress bar, no summary line")
    return parser.parse_args(argv)


def config_from_args(args: argparse.Namespace) -> dict[str, Any]:
    config = config_overrides(args.config, "--config", RESERVED, RecordError)
    config.update(n_agents=args.agents, sigma=args.sigma)
    if args.steps is not None:
        options.require_at_least_one(args, ("steps",), RecordError)
        config["max_steps"] = args.steps
    return config


def default_out(args: argparse.Namespace) -> Path:
    names = "_vs_".join(slug(p) for p in args.policy)
    return Path("recordings") / f"{names}_n{args.agents}_s{args.sigma:g}_seed{args.seed}"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status (2 for bad input, with one ``error:`` line)."""
    try:
        args = parse_args(argv)
        out = args.out if args.out is not None else default_out(args)
        result = record(
            args.policy,
            config_from_args(args),
            args.seed,
            out,
            stride=args.stride,
            size=args.size,
            fps=args.fps,
            levels=args.levels,
            own_map=args.own_map,
            candidates=args.candidates,
            progress=not args.quiet,
        )
    except RecordError as exc:
        return options.report_error(exc)
    if not args.quiet:
        scores = ", ".join(
            f"{title_of(p)} M'[eta] {m['mean_uncertainty']:.3f}, "
            f"{int(m['agent_collisions'])} contacts"
            for p, m in zip(args.policy, result.metrics, strict=True)
        )
        for path in result.paths:
            kib = path.stat().st_size / 1024
            print(
                f"wrote {path} ({result.frames} frames, {result.width}x{result.height}, "
                f"{kib:.0f} KiB)"
            )
        print(scores)
    return 0


if __name__ == "__main__":
    sys.exit(main())
