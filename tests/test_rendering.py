"""Tests of social_party_env.rendering: frames, colours, videos, lazy imports."""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")
imageio = pytest.importorskip("imageio.v3")

from social_party_env.core.actions import Action  # noqa: E402
from social_party_env.core.expert import Expert  # noqa: E402
from social_party_env.core.params import WorldParams  # noqa: E402
from social_party_env.core.world import World, initial, transition  # noqa: E402
from social_party_env.layouts.layout import Layout  # noqa: E402
from social_party_env.rendering import (  # noqa: E402
    ACTION_COLOURS,
    FrameRenderer,
    episode_bounds,
    render_frame,
    save_video,
    side_by_side,
)

ROOT = Path(__file__).resolve().parents[1]


def _groups_layout() -> Layout:
    """Two groups (4 and 3 people) and one person alone."""
    positions, orientations, groups = [], [], []
    for g, (cx, cy, k) in enumerate([(0.0, 0.0, 4), (3.5, 0.5, 3), (-2.5, 3.0, 1)]):
        for j in range(k):
            angle = 2 * np.pi * j / k
            p = (
                np.array([cx + 0.8 * np.cos(angle), cy + 0.8 * np.sin(angle)])
                if k > 1
                else np.array([cx, cy])
            )
            positions.append(p)
            orientations.append(np.arctan2(cy - p[1], cx - p[0]) if k > 1 else 0.0)
            groups.append(g)
    return Layout(np.array(positions), np.array(orientations), np.array(groups))


def _episode(scenario: str, steps: int = 12) -> list[World]:
    params = WorldParams(scenario=scenario)
    rng = np.random.default_rng(0)
    world = initial(_groups_layout(), params, rng)
    worlds = [world]
    expert = Expert()
    for _ in range(steps):
        world = transition(world, expert.act(world, params, rng), params, rng)
        worlds.append(world)
    return worlds


def _one_of_each_action() -> World:
    """Seven people far apart, each in a different action, nobody addressing anyone."""
    n = len(Action)
    positions = np.stack([np.arange(n) * 1.5, np.zeros(n)], axis=1)
    layout = Layout(positions, np.full(n, np.pi / 2), np.arange(n))
    world = initial(layout, WorldParams(scenario="dynamic", rules="attentive"), np.random.default_rng(0))
    return replace(world, actions=np.arange(n, dtype=np.int64))


@pytest.mark.parametrize("scenario", ["static", "dynamic"])
def test_frame_shape_and_dtype(scenario: str) -> None:
    worlds = _episode(scenario)
    frame = render_frame(worlds[-1], scenario=scenario, title="test", size_px=320)
    assert frame.shape == (320, 320, 3)
    assert frame.dtype == np.uint8
    assert frame.std() > 0  # something is drawn
    renderer = FrameRenderer(scenario, size_px=256)
    bounds = episode_bounds([w.positions for w in worlds], margin_m=1.0)
    frames = [renderer.render(w, bounds=bounds) for w in worlds]
    assert all(f.shape == (256, 256, 3) and f.dtype == np.uint8 for f in frames)
    assert renderer.bounds is not None


def test_frames_are_independent_copies() -> None:
    worlds = _episode("static")
    a = render_frame(worlds[0], scenario="static", size_px=200)
    a_copy = a.copy()
    render_frame(worlds[-1], scenario="static", size_px=200)
    np.testing.assert_array_equal(a, a_copy)


def test_head_colour_follows_action() -> None:
    world = _one_of_each_action()
    renderer = FrameRenderer("dynamic", size_px=640)
    frame = renderer.render(world)
    rows_cols = renderer.pixel_of(world.positions)
    sampled = []
    for action, (row, col) in zip(Action, rows_cols, strict=True):
        patch = frame[row - 1 : row + 2, col - 1 : col + 2].reshape(-1, 3).astype(int)
        colour = np.median(patch, axis=0)
        expected = np.array(
            [int(ACTION_COLOURS[action].lstrip("#")[i : i + 2], 16) for i in (0, 2, 4)]
        )
        assert np.abs(colour - expected).max() <= 12, (action, colour, expected)
        sampled.append(tuple(colour))
    assert len(set(sampled)) == len(Action)  # every action has its own head colour


def test_talk_arrow_is_drawn_between_partners() -> None:
    world = _one_of_each_action()
    # agent 3 (strongly addressing) addresses agent 1, two slots away: the arrow passes over 2's side
    partner = np.full(world.n_agents, -1, dtype=np.int64)
    partner[3] = 1
    renderer = FrameRenderer("dynamic", size_px=640)
    bounds = episode_bounds(world.positions, 1.0)
    without = renderer.render(world, bounds=bounds).copy()
    with_arrow = renderer.render(replace(world, partner=partner), bounds=bounds)
    changed = np.abs(with_arrow.astype(int) - without.astype(int)).sum(axis=2) > 60
    magenta = np.array(
        [int(ACTION_COLOURS[Action.STRONGLY_ADDRESSING][i : i + 2], 16) for i in (1, 3, 5)]
    )
    close = np.abs(with_arrow.astype(int) - magenta).max(axis=2) <= 20
    assert (changed & close).sum() > 50


def test_bounds_are_sticky_without_explicit_bounds() -> None:
    worlds = _episode("static")
    renderer = FrameRenderer("static", size_px=200)
    renderer.render(worlds[0])
    first = renderer.bounds
    renderer.render(worlds[-1])
    assert renderer.bounds == first  # nobody walked: the view does not move
    far = replace(worlds[-1], positions=worlds[-1].positions + np.array([20.0, 0.0]))
    renderer.render(far)
    assert renderer.bounds is not None and renderer.bounds[1] > first[1] + 10  # type: ignore[index]


def test_episode_bounds() -> None:
    bounds = episode_bounds(
        [np.array([[0.0, 0.0], [1.0, 2.0]]), np.array([[-1.0, 0.5]])], margin_m=0.5
    )
    assert bounds == (-1.5, 1.5, -0.5, 2.5)
    with pytest.raises(ValueError):
        episode_bounds([], margin_m=1.0)


def _distinct_frames(k: int, size: int = 48) -> list[np.ndarray]:
    frames = []
    for i in range(k):
        frame = np.full((size, size, 3), 255, dtype=np.uint8)
        frame[:, : (i + 1) * size // (k + 1)] = (30 * i % 256, 80, 200)
        frames.append(frame)
    return frames


def test_gif_round_trip_and_atomic_write(tmp_path: Path) -> None:
    frames = _distinct_frames(6)
    path = tmp_path / "out" / "episode.gif"
    written = save_video(frames, path, fps=5)
    assert written == path and path.is_file()
    back = imageio.imread(path, index=None)
    assert back.shape[0] == len(frames)
    assert back.shape[1:3] == frames[0].shape[:2]
    assert sorted(p.name for p in path.parent.iterdir()) == ["episode.gif"]  # no temp file left
    # overwriting replaces the file whole
    save_video(frames[:3], path, fps=2)
    assert imageio.imread(path, index=None).shape[0] == 3
    assert sorted(p.name for p in path.parent.iterdir()) == ["episode.gif"]


def test_frames_of_floats_in_0_1_and_of_other_integers_are_read_as_drawn(tmp_path: Path) -> None:
    """Float frames are 0 to 1 (as matplotlib draws them), not 0 to 255 clipped into black;
    values outside their range are refused, naming it."""
    frames = _distinct_frames(3)
    want = imageio.imread(save_video(frames, tmp_path / "uint8.gif"), index=None)
    floats = imageio.imread(save_video([f / 255.0 for f in frames], tmp_path / "float.gif"), index=None)
    wide = imageio.imread(save_video([f.astype(np.int64) for f in frames], tmp_path / "int.gif"), index=None)
    assert np.array_equal(floats, want) and np.array_equal(wide, want)
    with pytest.raises(ValueError, match="float frames are read as 0 to 1.*0 to 255"):
        save_video([f.astype(np.float32) for f in frames], tmp_path / "bad.gif")
    with pytest.raises(ValueError, match=r"integer frames must lie in 0\.\.255, got values -1\.\.254"):
        save_video([f.astype(np.int16) - 1 for f in frames], tmp_path / "bad.gif")
    assert not (tmp_path / "bad.gif").exists()


def test_failed_write_leaves_nothing(tmp_path: Path) -> None:
    with pytest.raises(ValueError):
        save_video(
            [np.zeros((8, 8, 3), np.uint8), np.zeros((9, 8, 3), np.uint8)], tmp_path / "bad.gif"
        )
    with pytest.raises(ValueError):
        save_video(_distinct_frames(2), tmp_path / "bad.avi")
    assert list(tmp_path.iterdir()) == []


def test_mp4_without_imageio_ffmpeg_names_the_extra(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib.util

    from social_party_env import video

    real_find_spec = importlib.util.find_spec
    monkeypatch.setattr(
        video.importlib.util, "find_spec",
        lambda name, *args: None if name == "imageio_ffmpeg" else real_find_spec(name, *args),
    )
    with pytest.raises(ModuleNotFoundError, match=r"social-party\[video\]"):
        save_video(_distinct_frames(3), tmp_path / "episode.mp4")
    assert list(tmp_path.iterdir()) == []


def test_mp4_with_imageio_ffmpeg(tmp_path: Path) -> None:
    pytest.importorskip("imageio_ffmpeg", reason="the video extra is not installed")
    path = tmp_path / "episode.mp4"
    save_video(_distinct_frames(3, size=64), path)
    assert path.is_file() and path.stat().st_size > 0
    assert [p.name for p in tmp_path.iterdir() if p.name != "episode.mp4"] == []


@pytest.mark.parametrize("size_px", [200, 320, 640, 900])
@pytest.mark.parametrize("scenario", ["static", "dynamic"])
def test_legend_and_axes_inside_the_frame(size_px: int, scenario: str) -> None:
    """Nothing is cut at the edges at any size (the rollout GIF's legend once lost its left edge)."""
    worlds = _episode(scenario, steps=2)
    renderer = FrameRenderer(scenario, size_px=size_px)
    frame = renderer.render(worlds[-1])
    assert frame.shape == (size_px, size_px, 3)
    figure = renderer._figure
    boxes = [renderer._legend.get_window_extent(), renderer._ax.get_tightbbox(figure.canvas.get_renderer())]
    for box in boxes:
        assert box.x0 >= 0 and box.y0 >= 0, box
        assert box.x1 <= size_px and box.y1 <= size_px, box
    labels = [t.get_text() for t in renderer._legend.get_texts()]
    assert "speaking" in labels and "listening" in labels


def test_side_by_side() -> None:
    a = _distinct_frames(4, size=40)
    b = [np.zeros((32, 50, 3), dtype=np.uint8)] * 2
    joined = side_by_side(a, b, labels=("expert", "learned"), gap_px=4)
    assert len(joined) == 4  # the shorter video holds its last frame
    assert all(f.shape == joined[0].shape and f.dtype == np.uint8 for f in joined)
    band = joined[0].shape[0] - 40
    assert band > 0 and joined[0].shape[1] == 40 + 4 + 50
    np.testing.assert_array_equal(joined[3][band:, :40], a[3])
    np.testing.assert_array_equal(joined[3][band : band + 32, 44:], b[1])
    assert joined[0][:band, :40].min() < 128  # the label is written
    plain = side_by_side(a, a, labels=None, gap_px=0)
    np.testing.assert_array_equal(plain[1], np.concatenate([a[1], a[1]], axis=1))


def test_human_renderer_without_display_warns(monkeypatch: pytest.MonkeyPatch) -> None:
    from social_party_env.rendering import HumanRenderer

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    renderer = HumanRenderer("static", size_px=128)
    world = _episode("static", steps=2)[-1]
    with pytest.warns(RuntimeWarning, match="cannot show a window"):
        frame = renderer.show(world)
    assert frame.shape == (128, 128, 3)
    assert not renderer.available
    renderer.show(world)  # keeps working, silently
    renderer.close()


def test_core_does_not_import_matplotlib() -> None:
    code = (
        "import sys\n"
        "import social_party_env, social_party_env.core, social_party_env.rendering\n"
        "import social_party_env.core.world, social_party_env.core.expert\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('matplotlib', 'imageio', 'PIL'))\n"
        "assert not bad, bad\n"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    result = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True
    )
    assert result.returncode == 0, result.stderr


def test_render_frame_of_the_world_draws_its_people_only() -> None:
    """The paper's rules give people alone an invisible partner; ``render_frame(env.world)``
    must draw what ``render_frame(env.people)`` draws (no partner discs, the same view)."""
    import numpy as np

    from social_party_env import social_party_v0
    from social_party_env.drawing import render_frame

    env = social_party_v0.parallel_env()
    env.reset(seed=0)
    assert env.world.n_agents > env.world.n_people  # the scene has someone alone
    assert np.array_equal(render_frame(env.world, scenario="static"), render_frame(env.people, scenario="static"))
