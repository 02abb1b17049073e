"""Episode animations: ``coopsearch_env.animation`` and ``baselines/record.py``."""

from __future__ import annotations

import functools
import importlib
import re
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from helpers import BASELINES, run_script

import coopsearch_env
from coopsearch_env import _core, animation
from coopsearch_env.policies import make_policy

Image = pytest.importorskip("PIL.Image")

SCRIPT = BASELINES / "record.py"
sys.path.insert(0, str(BASELINES))
record = importlib.import_module("record")

#: A short episode: 3 agents, 10 steps, a frame every 3 steps (steps 0, 3, 6, 9 and 10).
SHORT = {"n_agents": 3, "max_steps": 10}
SIZE = 120


run_record = functools.partial(run_script, SCRIPT)


def gif_frames(path: Path) -> list[np.ndarray]:
    with Image.open(path) as im:
        out = []
        for k in range(im.n_frames):
            im.seek(k)
            out.append(np.asarray(im.convert("RGB")))
    return out


def quantized(frame: np.ndarray, levels: int = 8) -> np.ndarray:
    """``frame`` on the GIF palette, as record.py writes it."""
    quantize = animation.GifQuantizer(levels)
    return np.asarray(quantize.palette, dtype=np.uint8)[quantize(frame)]


def straight_policy_file(folder: Path) -> Path:
    """A policy file for ``make_policy``: every agent full speed ahead, never planning."""
    path = folder / "straight.py"
    path.write_text(
        "import numpy as np\n\n"
        "class Straight:\n"
        "    def __init__(self, env):\n"
        "        self.env = env\n"
        "    def reset(self, seed=None):\n"
        "        pass\n"
        "    def __call__(self, observations):\n"
        "        return {a: np.array([1.0, 0.0, -1.0], np.float32) for a in observations}\n\n"
        "def make_policy(env, seed):\n"
        "    return Straight(env)\n"
    )
    return path


# ------------------------------------------------------------------------------ the drawing
def test_world_to_pixel_lands_on_the_agents_the_core_draws() -> None:
    """y points up in the world and down in the image: agents high up are drawn near the top
    row, and the overlay's coordinates hit the centre of the core's agent disc."""
    poses = [[30.0, 80.0, 0.0], [120.0, 15.0, np.pi / 2]]
    env = coopsearch_env.parallel_env(
        n_agents=2, n_targets=0, spawn="explicit", start_poses=poses, render_mode="rgb_array"
    )
    env.reset(seed=0)
    frame = env.render()
    ppm = env.config.pixels_per_meter
    for i, pose in enumerate(poses):
        rows, cols = np.nonzero(np.all(frame == animation.AGENT_PALETTE[i], axis=-1))
        assert len(rows) > 20
        px, py = animation.world_to_pixel(np.array(pose[:2]), env.config.height, ppm)
        assert abs(cols.mean() - px) < 1.0 and abs(rows.mean() - py) < 1.0
    assert animation.world_to_pixel([30.0, 80.0], 100.0, 4.0).tolist() == [119.5, 79.5]


def test_map_image_paints_the_cells_as_the_core_does() -> None:
    env = coopsearch_env.parallel_env(n_agents=3, n_targets=0, render_mode="rgb_array")
    observations, _ = env.reset(seed=4)
    for _ in range(25):
        observations, *_ = env.step({a: np.array([1.0, 0.3, 1.0]) for a in observations})
    frame = env.render()
    c = env.config
    mine = animation.map_image(env.core.global_uncertainty(), c.width, c.height, 4.0)
    assert mine.shape == frame.shape
    same = np.all(mine == frame, axis=-1).mean()
    assert same > 0.9, same  # the rest: sensor circles, agents, plans
    # with the rows flipped (row 0 of the array at the top) far fewer pixels would agree
    flipped = animation.map_image(env.core.global_uncertainty()[::-1], c.width, c.height, 4.0)
    assert np.all(flipped == frame, axis=-1).mean() < same - 0.05
    assert animation.eta_colours(0.0).tolist() == list(animation.SCANNED)
    assert animation.eta_colours(1.0).tolist() == list(animation.UNCERTAIN)


def test_the_palette_and_the_ramps_are_the_cores() -> None:
    """animation.py reads the core's colours and sizes and lets the core compute the ramps:
    the agent discs the core draws have AGENT_RADIUS, the ramps round as the core does, and
    NaN is refused rather than painted black."""
    palette = _core.render_palette()
    assert tuple(palette["agents"]) == animation.AGENT_PALETTE and len(palette["agents"]) == 8
    assert (palette["scanned"], palette["uncertain"]) == (animation.SCANNED, animation.UNCERTAIN)
    poses = [[40.0, 50.0, 0.0], [110.0, 50.0, 1.0]]
    env = coopsearch_env.parallel_env(
        n_agents=2, n_targets=0, spawn="explicit", start_poses=poses, render_mode="rgb_array"
    )
    env.reset(seed=0)
    frame = env.render()
    r = animation.AGENT_RADIUS * env.config.pixels_per_meter
    for i in range(2):
        disc = np.all(frame == animation.AGENT_PALETTE[i], axis=-1).sum()
        # the heading marker covers one pixel per pixel of radius
        assert np.pi * r * r - 2 * r <= disc <= np.pi * r * r + 2 * r, (disc, r)
    eta = np.array([[0.0, 0.3, 0.5], [-1.0, 2.0, np.inf]])
    colours = animation.eta_colours(eta)
    assert colours.shape == (2, 3, 3) and colours.dtype == np.uint8
    # 34 + 202 * 0.3 = 94.6 rounds up; the middle is exact; outside [0, 1] is clamped
    assert colours[0].tolist() == [list(animation.SCANNED), [95, 112, 141], [135, 146, 162]]
    assert colours[1].tolist() == [list(animation.SCANNED), *[list(animation.UNCERTAIN)] * 2]
    assert animation.eta_colours(0.5).shape == (3,)
    strength = _core.target_colours(np.array([0.0, 1.0]))
    assert strength.tolist() == [list(animation.TARGET_FRESH), list(animation.TARGET_STRONG)]
    with pytest.raises(ValueError, match=r"eta must be numbers .*\[0, 1\].*NaN at flat index 4"):
        animation.eta_colours(np.array([0.0, 0.1, 0.2, 0.3, np.nan]))
    with pytest.raises(ValueError, match="strength must be numbers"):
        _core.target_colours(np.array([np.nan]))


def test_gif_palette_keeps_every_map_pixel_on_an_eta_shade() -> None:
    palette = animation.gif_palette(8)
    assert len(palette) < 64
    shades = {tuple(int(v) for v in animation.eta_colours(s)) for s in np.linspace(0, 1, 8)}
    ramp = animation.eta_colours(np.linspace(0.0, 1.0, 500))[None]
    snapped = {tuple(p) for p in quantized(ramp).reshape(-1, 3).tolist()}
    assert snapped <= shades and len(snapped) == 8
    with pytest.raises(ValueError, match="eta_levels"):
        animation.gif_palette(1)


# ------------------------------------------------------------------------------ record()
def test_short_episode_gif_has_the_expected_frames_and_size(tmp_path: Path) -> None:
    out = tmp_path / "short.gif"
    result = record.record(["random"], SHORT, 3, out, stride=3, size=SIZE, progress=False)
    assert result.paths == (out,) and out.exists()
    assert result.frames == record.frame_count(10, 3) == 5
    frames = gif_frames(out)
    assert len(frames) == 5
    height, width = frames[0].shape[:2]
    assert (width, height) == (result.width, result.height)
    # one map of SIZE pixels (150 m x 100 m: 2/3 as high), the colour bar; a title strip above
    # and the legend below (in several lines when the picture is this narrow)
    assert SIZE < width < SIZE + 60 and SIZE * 2 // 3 + 30 < height < SIZE * 2 // 3 + 200
    assert width % 2 == 0 and height % 2 == 0
    assert not list(tmp_path.glob(".*part*"))  # written under a temporary name, then renamed

    # frame 0 holds the core's picture of the start (nothing drawn over it yet), on the palette
    config = record.make_config(SHORT, SIZE)
    env = coopsearch_env.CoopSearchParallelEnv(config)
    env.reset(seed=3)
    episode = record.SideBySide(["random"], config, 3)
    top = episode.runs[0].panel.header_height()
    core = env.render()
    rows, cols = core.shape[:2]
    np.testing.assert_array_equal(frames[0][top : top + rows, :cols], quantized(core))
    assert not np.array_equal(frames[0], frames[-1])


def test_the_same_command_writes_the_same_bytes(tmp_path: Path) -> None:
    a, b = tmp_path / "a.gif", tmp_path / "b.gif"
    for path in (a, b):
        record.record(["idc", "random"], SHORT, 8, path, stride=4, size=SIZE, progress=False)
    assert a.read_bytes() == b.read_bytes()


def test_metrics_are_those_of_the_same_episode_without_recording() -> None:
    """Recording changes nothing in the episode (a finer picture is presentation only)."""
    env = coopsearch_env.parallel_env(**SHORT)
    policy = make_policy("idc", env, 5)
    observations, _ = env.reset(seed=5)
    policy.reset(5)
    while env.agents:
        observations, *_ = env.step(policy(observations))
    episode = record.SideBySide(["idc"], record.make_config(SHORT, 333), 5)
    assert len(list(episode.frames(stride=4, progress=False))) == record.frame_count(10, 4)
    np.testing.assert_equal(episode.metrics()[0], env.core.metrics())  # NaN == NaN here


def test_side_by_side_two_policies_on_the_same_world(tmp_path: Path) -> None:
    one = record.record(["idc"], SHORT, 1, tmp_path / "one.gif", size=SIZE, progress=False)
    out = tmp_path / "two.gif"
    two = record.record(["idc", "random"], SHORT, 1, out, stride=5, size=SIZE, progress=False)
    assert two.frames == 3 and len(two.metrics) == 2
    assert 2 * SIZE < two.width < 2 * SIZE + 70 and two.width - one.width >= SIZE
    first = gif_frames(out)[0]
    top = record.SideBySide(["idc"], record.make_config(SHORT, SIZE), 1).runs[0]
    top_row = top.panel.header_height()
    height = top.panel.map_size[1]
    left = first[top_row : top_row + height, :SIZE]
    right = first[top_row : top_row + height, SIZE + 6 : 2 * SIZE + 6]
    np.testing.assert_array_equal(left, right)  # same seed: same start, targets, map
    # each panel is titled: the title strips differ
    assert not np.array_equal(first[:top_row, :SIZE], first[:top_row, SIZE + 6 : 2 * SIZE + 6])


def test_own_map_is_drawn_beside_the_global_map() -> None:
    config = record.make_config({**SHORT, "max_steps": 30}, 240)
    episode = record.SideBySide(["idc"], config, 2, own_map=1)
    *_, frame = episode.frames(stride=10, progress=False)
    panel = episode.runs[0].panel
    env = episode.runs[0].env
    width, height = panel.map_size
    top = panel.header_height()
    assert 2 * width + 4 < frame.shape[1] < 2 * width + 70
    own = frame[top : top + height, width + 4 : 2 * width + 4]
    c = env.config
    expected = animation.map_image(
        env.core.agent_uncertainty(1), c.width, c.height, c.pixels_per_meter
    )
    assert np.all(own == expected, axis=-1).mean() > 0.85  # the rest: its pose, circle, label
    glob = animation.map_image(env.core.global_uncertainty(), c.width, c.height, 240 / 150)
    assert np.all(own == glob, axis=-1).mean() < 0.85  # U_1 is not the global map
    assert record.own_map_index("agent_1", 3) == record.own_map_index("1", 3) == 1
    with pytest.raises(record.RecordError, match="agent_0 to agent_2"):
        record.own_map_index("agent_3", 3)


def test_collisions_are_marked_where_they_happen(tmp_path: Path) -> None:
    """Two cars driven head-on meet; a third drives into the wall."""
    policy = str(straight_policy_file(tmp_path))
    config = {
        "n_agents": 3,
        "n_targets": 0,
        "spawn": "explicit",
        "start_poses": [[60.0, 50.0, 0.0], [80.0, 50.0, np.pi], [140.0, 20.0, 0.0]],
        "max_steps": 12,
    }
    episode = record.SideBySide([policy], record.make_config(config, 300), 0)
    frames = list(episode.frames(stride=1, progress=False))
    panel = episode.runs[0].panel
    contacts = [h for h in panel.collisions if h.kind == "agent"]
    walls = [h for h in panel.collisions if h.kind == "wall"]
    assert contacts and walls
    for hit in contacts:  # midway between the two starts
        assert abs(hit.x - 70.0) < 3.0 and abs(hit.y - 50.0) < 1.0
    assert all(h.x > 145.0 for h in walls)
    metrics = episode.metrics()[0]
    assert panel.agent_collisions == metrics["agent_collisions"] > 0
    # the ring is drawn around the contact in the frame after it
    first = min(h.step for h in contacts)
    ppm, top = 2.0, panel.header_height()
    cx, cy = animation.world_to_pixel([70.0, 50.0], 100.0, ppm)
    r = int(animation.COLLISION_RING * ppm) + 3
    around = frames[first][top + int(cy) - r : top + int(cy) + r, int(cx) - r : int(cx) + r]
    before = frames[first - 1][top + int(cy) - r : top + int(cy) + r, int(cx) - r : int(cx) + r]
    red = np.all(around == animation.AGENT_CONTACT, axis=-1).sum()
    assert red > 10 and np.all(before == animation.AGENT_CONTACT, axis=-1).sum() == 0


def test_candidates_option_draws_more(tmp_path: Path) -> None:
    config = record.make_config({**SHORT, "max_steps": 4}, 300)
    plain = list(record.SideBySide(["idc"], config, 0).frames(stride=4, progress=False))
    more = list(
        record.SideBySide(["idc"], config, 0, candidates=True).frames(stride=4, progress=False)
    )
    assert np.array_equal(plain[0], more[0])  # nobody has planned yet
    assert not np.array_equal(plain[-1], more[-1])


# ------------------------------------------------------------------------------ the script
def test_script_writes_gif_and_mp4_without_a_suffix(tmp_path: Path) -> None:
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    out = tmp_path / "movies" / "clip"
    done = run_record(
        "--policy", "random", "--agents", "3", "--steps", "10", "--stride", "3",
        "--size", str(SIZE), "--seed", "3", "--out", out,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    gif, mp4 = out.with_suffix(".gif"), out.with_suffix(".mp4")
    assert f"wrote {gif} (5 frames" in done.stdout and f"wrote {mp4} (5 frames" in done.stdout
    frames = gif_frames(gif)
    assert len(frames) == 5
    reader = imageio_ffmpeg.read_frames(str(mp4))
    try:
        meta = next(reader)
    finally:
        reader.close()
    assert tuple(meta["size"]) == (frames[0].shape[1], frames[0].shape[0])
    assert imageio_ffmpeg.count_frames_and_secs(str(mp4))[0] == 5


def test_importing_the_module_and_the_script_does_not_import_the_writers(tmp_path: Path) -> None:
    code = (
        "import sys; sys.path.insert(0, sys.argv[1]); import coopsearch_env.animation, record; "
        "print(sorted(m for m in ('PIL', 'imageio_ffmpeg', 'tqdm') if m in sys.modules))"
    )
    done = subprocess.run(
        [sys.executable, "-c", code, str(BASELINES)],
        capture_output=True,
        text=True,
        check=True,
        cwd=tmp_path,  # not the checkout, whose source folder would shadow the installed package
    )
    assert done.stdout.strip() == "[]"


def test_help_documents_the_options() -> None:
    done = run_record("--help")
    assert done.returncode == 0
    for option in ("--policy", "--stride", "--size", "--own-map", "--out", "--config"):
        assert option in done.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--policy", "nonsense"], "unknown policy"),
        (["--policy", "idc", "--out", "{file}/x.gif"], "cannot write to"),
        (["--out", "{dir}/x.png"], "unknown format '.png'"),
        (["--own-map", "7"], "--own-map '7': no such agent"),
        (["--config", "n_agents=3"], "--config n_agents: use --agents"),
        (["--config", "tau=-1"], "tau"),
        (["--stride", "0"], "--stride must be at least 1"),
        (["--agents", "many"], "invalid int value"),
    ],
)
def test_bad_input_is_one_error_line_and_status_2(
    tmp_path: Path, args: list[str], message: str
) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    args = [a.format(file=blocker, dir=tmp_path) for a in args]
    if "--out" not in args:
        args += ["--out", str(tmp_path / "never.gif")]
    done = run_record(*args, "--steps", "5")
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], lines
    assert not list(tmp_path.glob("never*")) and not list(tmp_path.glob("*.png"))


def test_record_rejects_bad_arguments_before_running(tmp_path: Path) -> None:
    bad: list[dict[str, Any]] = [{"fps": 0.0}, {"levels": 1}, {"size": 4}]
    for kwargs in bad:
        with pytest.raises(record.RecordError):
            record.record(["idc"], SHORT, 0, tmp_path / "x.gif", progress=False, **kwargs)
    with pytest.raises(record.RecordError, match="at least one policy"):
        record.record([], SHORT, 0, tmp_path / "x.gif")
    assert not list(tmp_path.iterdir())


# ------------------------------------------------------------------------------ the README's GIF
REPO_ROOT = Path(__file__).resolve().parents[1]
README_GIF = REPO_ROOT / "docs" / "animations" / "idc_vs_random.gif"


def readme_animation() -> tuple[list[str], str]:
    """The README's record.py command (as arguments) and the caption above it."""
    text = (REPO_ROOT / "README.md").read_text(encoding="utf-8")
    match = re.search(
        r"!\[[^\]]*\]\(docs/animations/idc_vs_random\.gif\)\n(.*?)```bash\n(.*?)```", text, re.S
    )
    assert match, "the README has no idc_vs_random.gif with its record.py command"
    caption, command = match.group(1), match.group(2)
    words = shlex.split(command.replace("\\\n", " "))
    assert words[:2] == ["python", "baselines/record.py"], words
    return words[2:], caption


def test_the_readme_animation_is_what_its_command_makes(tmp_path: Path) -> None:
    """The documented command, run again, writes the committed GIF's frames, and prints the
    M'[eta] and contact counts that the caption states (IDC first, then random search)."""
    args, caption = readme_animation()
    out = args.index("--out")
    assert Path(args[out + 1]) == README_GIF.relative_to(REPO_ROOT)
    made = tmp_path / "made.gif"
    args[out + 1] = str(made)
    done = run_record(*args)
    assert done.returncode == 0, done.stderr
    printed = re.findall(r"M'\[eta\] (\d\.\d{3}), (\d+) contacts", done.stdout)
    assert len(printed) == 2, done.stdout
    stated = re.search(
        r"M'\[eta\] (\d\.\d{3}) against (\d\.\d{3}), (\d+) contacts? against (\d+)", caption
    )
    assert stated, f"the caption states no final M'[eta] and contacts: {caption}"
    assert stated.groups() == (printed[0][0], printed[1][0], printed[0][1], printed[1][1]), (
        f"the caption says {stated.group(0)!r}; the command printed {done.stdout.strip()!r}"
    )
    committed, remade = gif_frames(README_GIF), gif_frames(made)
    assert len(committed) == len(remade), "the committed GIF is not what the command makes"
    for k, (a, b) in enumerate(zip(committed, remade)):
        assert np.array_equal(a, b), f"frame {k} of the committed GIF differs; rerun the command"
