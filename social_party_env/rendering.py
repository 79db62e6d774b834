"""Drawing a :class:`~social_party_env.core.world.World` as an image, a window or a video.

Everything here imports matplotlib (and imageio, Pillow) inside functions only, so that
``import social_party_env.rendering`` stays cheap and the simulator core never pulls in a
plotting library.

What a frame shows:

* each agent as a body disc (radius :data:`BODY_RADIUS_M`) coloured by its ground-truth
  group (a qualitative palette, lightened; people alone are grey), with its slot number;
* a smaller head disc coloured by the agent's action (:data:`ACTION_COLOURS`);
* a short dark arrow along the gaze;
* a thick arrow from every addresser / responder to its partner, in the colour of the
  addresser's action, so that who talks to whom is seen at a glance;
* a dashed line from a walking agent to the group it walks to;
* the step number, and a legend of the scenario's actions.

:class:`FrameRenderer` keeps one figure and redraws only the moving artists on a cached
background (blitting), so that a frame costs a few milliseconds; :func:`render_frame` is a
convenience over a cached renderer.
"""

from __future__ import annotations

import importlib.util
import os
import sys
import tempfile
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from social_party_env.core.actions import SCENARIO_ACTIONS, Action

if TYPE_CHECKING:
    from social_party_env.core.world import World

Bounds = tuple[float, float, float, float]
"""``(xmin, xmax, ymin, ymax)`` in metres."""

#: Radius of an agent's body disc (metres).
BODY_RADIUS_M = 0.25
#: Radius of an agent's head disc (metres).
HEAD_RADIUS_M = 0.12
#: Length of the gaze arrow from the agent's centre (metres).
GAZE_LENGTH_M = 0.5

#: Head colour of each action.
ACTION_COLOURS: dict[Action, str] = {
    Action.SPEAKING: "#e41a1c",  # red
    Action.LISTENING: "#2ca02c",  # green
    Action.DISTRACTED: "#ffd700",  # yellow
    Action.STRONGLY_ADDRESSING: "#e016e0",  # magenta
    Action.WEAKLY_ADDRESSING: "#ff8000",  # orange
    Action.RESPONDING: "#1f4fff",  # blue
    Action.MOVING: "#000000",  # black
}

_ACTION_LABELS: dict[Action, str] = {
    Action.SPEAKING: "speaking",
    Action.LISTENING: "listening",
    Action.DISTRACTED: "distracted",
    Action.STRONGLY_ADDRESSING: "strongly addressing",
    Action.WEAKLY_ADDRESSING: "weakly addressing",
    Action.RESPONDING: "responding",
    Action.MOVING: "moving",
}

#: Body colour of an agent with nobody else in its group.
SINGLETON_COLOUR = "#c8c8c8"
_BACKGROUND = "#ffffff"
_GAZE_COLOUR = "#333333"
_DPI = 100
#: The figure is laid out at this size (inches, at ``_DPI``) and rasterised at ``size_px`` by
#: changing the resolution only, so that fonts, legend and axes keep their places at every
#: frame size (a smaller frame is the same picture, scaled; nothing is cut at the edges).
_DESIGN_INCHES = 6.4
# axes rectangle in figure fractions (left, bottom, width, height); the legend goes below
_AXES_RECT = (0.09, 0.2, 0.88, 0.745)
#: Smallest frame side at which the legend's text stays legible (about 7 pixels high).
READABLE_SIZE_PX = 480


def _rgb(colour: str) -> np.ndarray:
    colour = colour.lstrip("#")
    return np.array([int(colour[i : i + 2], 16) for i in (0, 2, 4)], dtype=np.float64) / 255.0


def group_palette(n: int = 9) -> np.ndarray:
    """``(n, 3)`` RGB body colours of groups: tab10 without its grey, lightened toward white."""
    base = np.array(
        [
            "#1f77b4",
            "#ff7f0e",
            "#2ca02c",
            "#d62728",
            "#9467bd",
            "#8c564b",
            "#e377c2",
            "#bcbd22",
            "#17becf",
        ]
    )
    colours = np.stack([_rgb(c) for c in base[np.arange(n) % base.size]])
    return 0.55 * colours + 0.45  # lighter, so that the saturated head colours stand out


_HEAD_RGB = np.stack([_rgb(ACTION_COLOURS[a]) for a in Action])
_PALETTE = group_palette()
_SINGLETON_RGB = _rgb(SINGLETON_COLOUR)


def body_colours(group_ids: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """``(n, 3)`` body colours: a group's colour by its id, grey for someone alone.

    "Alone" counts the participants (not MOVING) of the group, plus the agent itself.
    """
    group_ids = np.asarray(group_ids)
    present = np.asarray(actions) != Action.MOVING
    same = group_ids[:, None] == group_ids[None, :]
    others = (same & present[None, :]).sum(axis=1) - present.astype(int)
    colours = _PALETTE[group_ids % len(_PALETTE)]
    return np.where((others > 0)[:, None], colours, _SINGLETON_RGB)


def head_colours(actions: np.ndarray) -> np.ndarray:
    """``(n, 3)`` head colours of ``actions``."""
    return _HEAD_RGB[np.asarray(actions, dtype=np.int64)]


def episode_bounds(positions: Sequence[np.ndarray] | np.ndarray, margin_m: float = 1.0) -> Bounds:
    """Bounds that hold every position of an episode, ``margin_m`` metres to spare.

    Args:
        positions: a list of ``(n, 2)`` arrays (one per step; ``n`` may vary), or one array
            of shape ``(..., 2)``.
        margin_m: free space around the extreme positions (metres).
    """
    if isinstance(positions, np.ndarray):
        points = positions.reshape(-1, 2)
    else:
        arrays = [np.asarray(p, dtype=np.float64).reshape(-1, 2) for p in positions]
        points = np.concatenate(arrays) if arrays else np.zeros((0, 2))
    points = points[np.isfinite(points).all(axis=1)]
    if points.size == 0:
        raise ValueError("episode_bounds: no finite positions")
    low, high = points.min(axis=0) - margin_m, points.max(axis=0) + margin_m
    return float(low[0]), float(high[0]), float(low[1]), float(high[1])


def _fit_aspect(bounds: Bounds, aspect: float) -> Bounds:
    """Grow ``bounds`` around their centre to width / height == ``aspect`` (equal axis scales)."""
    xmin, xmax, ymin, ymax = bounds
    if not (xmax > xmin and ymax > ymin):
        raise ValueError(f"bounds must satisfy xmin < xmax and ymin < ymax, got {bounds}")
    width, height = xmax - xmin, ymax - ymin
    if width / height < aspect:
        width = height * aspect
    else:
        height = width / aspect
    cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
    return cx - width / 2, cx + width / 2, cy - height / 2, cy + height / 2


def _inside(points: np.ndarray, bounds: Bounds, pad: float) -> bool:
    xmin, xmax, ymin, ymax = bounds
    return bool(
        (points[:, 0] >= xmin + pad).all()
        and (points[:, 0] <= xmax - pad).all()
        and (points[:, 1] >= ymin + pad).all()
        and (points[:, 1] <= ymax - pad).all()
    )


def _centred_text_path(text: str, size_pt: float) -> Any:
    """Outline of ``text`` (points), centred on the origin."""
    from matplotlib.font_manager import FontProperties
    from matplotlib.path import Path as MplPath
    from matplotlib.textpath import TextPath

    path = TextPath((0, 0), text, size=size_pt, prop=FontProperties(size=size_pt))
    extents = path.get_extents()
    return MplPath(
        path.vertices - [extents.x0 + extents.width / 2, extents.y0 + extents.height / 2],
        path.codes,
    )


class FrameRenderer:
    """Renders worlds to RGB arrays with one reused matplotlib (Agg) figure.

    Bounds: pass ``bounds`` (e.g. from :func:`episode_bounds`) to fix them; without, the
    renderer picks bounds around the first world and only ever grows them, so that they stay
    fixed across an episode unless somebody walks out of view. Call :meth:`reset_bounds`
    between episodes to start over.

    Args:
        scenario: ``"static"`` or ``"dynamic"``; the legend lists that scenario's actions.
        size_px: width and height of the frame (pixels). The picture is the same at every size;
            below :data:`READABLE_SIZE_PX` its text gets hard to read.
        title: text above the scene; ``None`` gives ``"<scenario> scenario"``.
        margin_m: free space around the agents when the renderer picks bounds (metres).
    """

    def __init__(
        self,
        scenario: str = "static",
        *,
        size_px: int = 640,
        title: str | None = None,
        margin_m: float = 1.0,
    ) -> None:
        if scenario not in SCENARIO_ACTIONS:
            raise ValueError(
                f"unknown scenario {scenario!r}: expected one of {sorted(SCENARIO_ACTIONS)}"
            )
        if size_px < 64:
            raise ValueError(f"size_px must be at least 64, got {size_px}")
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.scenario = scenario
        self.size_px = int(size_px)
        self.margin_m = float(margin_m)
        self._title = title
        self._dpi = self.size_px / _DESIGN_INCHES
        self._figure = Figure(
            figsize=(_DESIGN_INCHES, _DESIGN_INCHES), dpi=self._dpi, facecolor=_BACKGROUND
        )
        self._canvas = FigureCanvasAgg(self._figure)
        self._ax = self._figure.add_axes(_AXES_RECT)
        self._bounds: Bounds | None = None
        self._background: Any = None
        self._n = -1
        self._artists: list[Any] = []
        self._build_static()

    # -- public -----------------------------------------------------------------------------

    @property
    def bounds(self) -> Bounds | None:
        """The bounds in use (already grown to the axes' aspect ratio), ``None`` before a frame."""
        return self._bounds

    @property
    def title(self) -> str:
        return self._title if self._title is not None else f"{self.scenario} scenario"

    def set_title(self, title: str | None) -> None:
        if title != self._title:
            self._title = title
            self._ax.set_title(self.title, fontsize=11)
            self._background = None

    def reset_bounds(self) -> None:
        """Forget the bounds picked so far (call at the start of an episode)."""
        self._bounds = None
        self._background = None

    def render(
        self, world: World, *, bounds: Bounds | None = None, title: str | None = None
    ) -> np.ndarray:
        """The frame of ``world`` as an ``(size_px, size_px, 3)`` uint8 array."""
        if title is not None:
            self.set_title(title)
        positions = np.asarray(world.positions, dtype=np.float64)
        self._update_bounds(positions, bounds)
        n = world.n_agents
        if n != self._n:
            self._build_agents(n)
        if self._background is None:
            self._canvas.draw()
            self._background = self._canvas.copy_from_bbox(self._figure.bbox)
        self._update_agents(world, positions)
        self._canvas.restore_region(self._background)
        for artist in self._artists:
            if artist.get_visible():
                self._ax.draw_artist(artist)
        rgba = np.asarray(self._canvas.buffer_rgba())
        return np.ascontiguousarray(rgba[..., :3])

    def pixel_of(self, points: np.ndarray) -> np.ndarray:
        """``(k, 2)`` integer (row, column) of points given in metres, in the last frame."""
        display = self._ax.transData.transform(np.asarray(points, dtype=np.float64).reshape(-1, 2))
        height = self._canvas.get_width_height()[1]
        rows = np.floor(height - display[:, 1]).astype(np.int64)
        cols = np.floor(display[:, 0]).astype(np.int64)
        return np.stack([rows, cols], axis=1)

    def close(self) -> None:
        self._figure.clear()
        self._artists = []
        self._background = None

    # -- building ---------------------------------------------------------------------------

    def _build_static(self) -> None:
        from matplotlib.lines import Line2D

        ax = self._ax
        ax.set_facecolor("#fafafa")
        ax.set_xlabel("x (m)", fontsize=9)
        ax.set_ylabel("y (m)", fontsize=9)
        ax.tick_params(labelsize=8)
        ax.grid(True, color="#e6e6e6", linewidth=0.6)
        ax.set_axisbelow(True)
        ax.set_title(self.title, fontsize=11)
        handles = [
            Line2D(
                [],
                [],
                linestyle="none",
                marker="o",
                markersize=9,
                markerfacecolor=ACTION_COLOURS[a],
                markeredgecolor="black",
                label=_ACTION_LABELS[a],
            )
            for a in SCENARIO_ACTIONS[self.scenario]
        ]
        handles.append(
            Line2D(
                [],
                [],
                color="#555555",
                linewidth=2.2,
                marker=">",
                markersize=7,
                label="talks to (addresses / responds)",
            )
        )
        handles.append(
            Line2D(
                [],
                [],
                linestyle="none",
                marker="o",
                markersize=11,
                markerfacecolor=_PALETTE[0],
                markeredgecolor="#444444",
                label="body: group colour (grey: alone)",
            )
        )
        if self.scenario == "dynamic":
            handles.append(
                Line2D(
                    [], [], color="#555555", linewidth=1.2, linestyle="--", label="walks to group"
                )
            )
        self._legend = self._figure.legend(
            handles=handles,
            loc="lower center",
            ncol=3,
            fontsize=8.5,
            frameon=False,
            bbox_to_anchor=(0.5, 0.005),
            handlelength=1.6,
            handletextpad=0.5,
            columnspacing=1.0,
        )

    def _axes_aspect(self) -> float:
        width, height = self._figure.get_size_inches()
        return (_AXES_RECT[2] * width) / (_AXES_RECT[3] * height)

    def _update_bounds(self, positions: np.ndarray, bounds: Bounds | None) -> None:
        if bounds is not None:
            new = _fit_aspect(tuple(float(b) for b in bounds), self._axes_aspect())  # type: ignore[arg-type]
        elif self._bounds is None or not _inside(positions, self._bounds, BODY_RADIUS_M):
            wanted = episode_bounds(positions, self.margin_m)
            if self._bounds is not None:  # only ever grow: keep the view stable
                old = self._bounds
                wanted = (
                    min(old[0], wanted[0]),
                    max(old[1], wanted[1]),
                    min(old[2], wanted[2]),
                    max(old[3], wanted[3]),
                )
            new = _fit_aspect(wanted, self._axes_aspect())
        else:
            return
        if new != self._bounds:
            self._bounds = new
            self._ax.set_xlim(new[0], new[1])
            self._ax.set_ylim(new[2], new[3])
            self._ax.set_aspect("equal", adjustable="box")
            self._background = None
            self._set_shrink()

    def _points_per_metre(self) -> float:
        assert self._bounds is not None
        width_in = _AXES_RECT[2] * self._figure.get_size_inches()[0]
        return 72.0 * width_in / (self._bounds[1] - self._bounds[0])

    def _set_shrink(self) -> None:
        """Talk arrows start and end at the edge of the bodies (shrink is in points)."""
        if self._bounds is None:
            return
        shrink = BODY_RADIUS_M * self._points_per_metre()
        for arrow in getattr(self, "_talk", []):
            arrow.shrinkA = shrink * 0.9
            arrow.shrinkB = shrink * 1.05

    def _build_agents(self, n: int) -> None:
        from matplotlib.collections import EllipseCollection, LineCollection, PathCollection
        from matplotlib.transforms import Affine2D

        ax = self._ax
        for artist in self._artists:
            artist.remove()
        zeros = np.zeros((n, 2))
        self._bodies = EllipseCollection(
            np.full(n, 2 * BODY_RADIUS_M),
            np.full(n, 2 * BODY_RADIUS_M),
            np.zeros(n),
            units="xy",
            offsets=zeros,
            offset_transform=ax.transData,
            edgecolors="#444444",
            linewidths=1.0,
            zorder=2,
        )
        self._heads = EllipseCollection(
            np.full(n, 2 * HEAD_RADIUS_M),
            np.full(n, 2 * HEAD_RADIUS_M),
            np.zeros(n),
            units="xy",
            offsets=zeros,
            offset_transform=ax.transData,
            edgecolors="black",
            linewidths=0.8,
            zorder=4,
        )
        self._gaze = ax.quiver(
            zeros[:, 0],
            zeros[:, 1],
            np.ones(n),
            np.zeros(n),
            angles="xy",
            scale_units="xy",
            scale=1.0,
            color=_GAZE_COLOUR,
            width=0.004,
            headwidth=4.0,
            headlength=4.5,
            headaxislength=4.0,
            zorder=3,
        )
        self._walk = LineCollection([], colors="#555555", linewidths=1.2, linestyles="--", zorder=1)
        self._talk = [_talk_arrow() for _ in range(n)]
        # slot numbers as one collection of glyph outlines: far cheaper than n Text artists
        self._labels = PathCollection(
            [_centred_text_path(str(i), 7.0) for i in range(n)],
            offsets=zeros,
            offset_transform=ax.transData,
            facecolors="#222222",
            edgecolors="none",
            zorder=6,
        )
        self._labels.set_transform(Affine2D().scale(self._dpi / 72.0))  # points to pixels
        self._step = _step_text(ax)
        ax.add_collection(self._walk)
        ax.add_collection(self._bodies)
        ax.add_collection(self._heads)
        ax.add_collection(self._labels, autolim=False)
        for arrow in self._talk:
            ax.add_patch(arrow)
        self._artists = [
            self._walk,
            self._bodies,
            self._gaze,
            self._heads,
            *self._talk,
            self._labels,
            self._step,
        ]
        for artist in self._artists:
            artist.set_animated(True)  # left out of the background, drawn by hand each frame
        self._n = n
        self._set_shrink()
        self._background = None

    # -- per frame --------------------------------------------------------------------------

    def _update_agents(self, world: World, positions: np.ndarray) -> None:
        actions = np.asarray(world.actions, dtype=np.int64)
        group_ids = np.asarray(world.group_ids, dtype=np.int64)
        self._bodies.set_offsets(positions)
        self._bodies.set_facecolor(body_colours(group_ids, actions))
        self._heads.set_offsets(positions)
        self._heads.set_facecolor(head_colours(actions))
        gazes = np.asarray(world.gazes, dtype=np.float64) * GAZE_LENGTH_M
        self._gaze.set_offsets(positions)
        self._gaze.set_UVC(gazes[:, 0], gazes[:, 1])
        # the slot number sits just outside the body, opposite the gaze (clear of the arrows)
        label_at = positions - np.asarray(world.gazes, dtype=np.float64) * (BODY_RADIUS_M + 0.13)
        self._labels.set_offsets(label_at)
        partner = np.asarray(world.partner, dtype=np.int64)
        talking = (
            (actions == Action.STRONGLY_ADDRESSING)
            | (actions == Action.WEAKLY_ADDRESSING)
            | (actions == Action.RESPONDING)
        )
        for i, arrow in enumerate(self._talk):
            j = int(partner[i])
            if talking[i] and 0 <= j < len(positions) and j != i:
                arrow.set_positions(tuple(positions[i]), tuple(positions[j]))
                arrow.set_color(ACTION_COLOURS[Action(int(actions[i]))])
                arrow.set_visible(True)
            else:
                arrow.set_visible(False)
        segments = []
        targets = np.asarray(world.move_targets, dtype=np.int64)
        present = actions != Action.MOVING
        for i in np.flatnonzero((actions == Action.MOVING) & (targets >= 0)):
            members = present & (group_ids == targets[i])
            if members.any():
                segments.append([positions[i], positions[members].mean(axis=0)])
        self._walk.set_segments(segments)
        self._walk.set_visible(bool(segments))
        self._step.set_text(f"step {world.t}")


def _talk_arrow() -> Any:
    """An (initially hidden) arrow from an addresser or responder to its partner."""
    from matplotlib.patches import FancyArrowPatch

    return FancyArrowPatch(
        (0, 0),
        (1, 1),
        arrowstyle="-|>",
        mutation_scale=16,
        linewidth=2.4,
        connectionstyle="arc3,rad=0.18",
        zorder=5,
        visible=False,
    )


def _step_text(ax: Any) -> Any:
    """The boxed step counter in the top-left corner of the axes."""
    return ax.text(
        0.015,
        0.985,
        "",
        transform=ax.transAxes,
        ha="left",
        va="top",
        fontsize=10,
        fontweight="bold",
        zorder=7,
        bbox={"boxstyle": "round,pad=0.25", "facecolor": "white", "edgecolor": "#999999", "alpha": 0.9},
    )


_CACHE: dict[tuple[str, int], FrameRenderer] = {}


def render_frame(
    world: World,
    *,
    scenario: str,
    title: str | None = None,
    size_px: int = 640,
    bounds: Bounds | None = None,
) -> np.ndarray:
    """One frame of ``world`` as an ``(size_px, size_px, 3)`` uint8 array.

    A convenience over a :class:`FrameRenderer` cached per ``(scenario, size_px)``. Pass
    ``bounds`` (see :func:`episode_bounds`) to keep the view fixed over an episode; without,
    the view fits this world only (``margin_m`` = 1 m around its agents).
    """
    key = (scenario, int(size_px))
    renderer = _CACHE.get(key)
    if renderer is None:
        renderer = _CACHE[key] = FrameRenderer(scenario, size_px=size_px)
    renderer.set_title(title)
    if bounds is None:  # fit this world; unchanged bounds keep the cached background
        bounds = episode_bounds(world.positions, renderer.margin_m)
    return renderer.render(world, bounds=bounds).copy()


_NON_INTERACTIVE = {"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"}


def _display_problem() -> str | None:
    """Why a window cannot be opened here, or ``None`` when it probably can."""
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        return "no display (neither DISPLAY nor WAYLAND_DISPLAY is set)"
    return None


class HumanRenderer:
    """Shows frames in one matplotlib window, updated in place (``render_mode="human"``).

    Without a display (or with a non-interactive matplotlib backend) it warns once and does
    nothing: :meth:`show` still returns the frame, so ``rgb_array`` + :func:`save_video` is
    the way to look at episodes on a headless machine.

    Args:
        scenario: ``"static"`` or ``"dynamic"``.
        fps: frames per second of the display (each :meth:`show` pauses ``1 / fps`` s).
        size_px: size of the frames drawn.
        title: window/scene title.
    """

    def __init__(
        self,
        scenario: str = "static",
        *,
        fps: int = 5,
        size_px: int = 640,
        title: str | None = None,
    ) -> None:
        self.frames = FrameRenderer(scenario, size_px=size_px, title=title)
        self.fps = max(1, int(fps))
        self._plt: Any = None
        self._figure: Any = None
        self._image: Any = None
        self._disabled: str | None = None

    @property
    def available(self) -> bool:
        """Whether frames are shown in a window (``False`` after falling back)."""
        return self._disabled is None and self._open() is not None

    def _fallback(self, why: str) -> None:
        self._disabled = why
        warnings.warn(
            f"HumanRenderer: cannot show a window: {why}. Frames are not displayed; use "
            "render_mode='rgb_array' and social_party_env.rendering.save_video() instead.",
            RuntimeWarning,
            stacklevel=3,
        )

    def _open(self) -> Any:
        if self._disabled is not None:
            return None
        if self._figure is not None:
            if self._plt.fignum_exists(self._figure.number):
                return self._figure
            self._figure = self._image = None  # the user closed the window: open a new one
        problem = _display_problem()
        if problem is not None:
            self._fallback(problem)
            return None
        try:
            import matplotlib.pyplot as plt

            backend = str(plt.get_backend()).lower()
            if backend in _NON_INTERACTIVE or "inline" in backend:
                self._fallback(f"matplotlib backend {backend!r} is not interactive")
                return None
            plt.ion()
            size = self.frames.size_px / _DPI
            self._figure = plt.figure(figsize=(size, size), dpi=_DPI)
            self._figure.canvas.manager.set_window_title("social party")
            self._plt = plt
        except Exception as error:  # any GUI toolkit failure: fall back, never crash
            self._fallback(f"{type(error).__name__}: {error}")
            self._figure = None
        return self._figure

    def show(self, world: World, *, bounds: Bounds | None = None) -> np.ndarray:
        """Draw ``world``, show it, and return the frame."""
        frame = self.frames.render(world, bounds=bounds)
        self.show_frame(frame)
        return frame

    def show_frame(self, frame: np.ndarray) -> None:
        """Show an ``(H, W, 3)`` uint8 frame in the window."""
        figure = self._open()
        if figure is None:
            return
        try:
            if self._image is None or self._image.get_array().shape[:2] != frame.shape[:2]:
                figure.clear()
                ax = figure.add_axes((0, 0, 1, 1))
                ax.set_axis_off()
                self._image = ax.imshow(frame, interpolation="nearest")
            else:
                self._image.set_data(frame)
            figure.canvas.draw_idle()
            self._plt.pause(1.0 / self.fps)
        except Exception as error:
            self._fallback(f"{type(error).__name__}: {error}")

    def reset_bounds(self) -> None:
        self.frames.reset_bounds()

    def close(self) -> None:
        if self._figure is not None and self._plt is not None:
            self._plt.close(self._figure)
        self._figure = self._image = None
        self.frames.close()


def _check_frames(frames: Sequence[np.ndarray]) -> np.ndarray:
    if len(frames) == 0:
        raise ValueError("save_video: no frames")
    shapes = {np.asarray(f).shape for f in frames}
    if len(shapes) != 1:
        raise ValueError(f"save_video: all frames must have the same shape, got {sorted(shapes)}")
    stack = np.stack([np.asarray(f) for f in frames])
    if stack.ndim != 4 or stack.shape[-1] not in (3, 4):
        raise ValueError(
            f"save_video: frames must be (H, W, 3) or (H, W, 4), got {stack.shape[1:]}"
        )
    if stack.dtype != np.uint8:
        stack = np.clip(stack, 0, 255).astype(np.uint8)
    return stack[..., :3]


def save_video(frames: Sequence[np.ndarray], path: str | os.PathLike[str], fps: int = 5) -> Path:
    """Write ``frames`` to ``path`` as a GIF (``.gif``) or MP4 (``.mp4``), atomically.

    The video is written to a temporary file in the same folder and moved into place with
    :func:`os.replace`, so that ``path`` never holds a half-written video. MP4 needs the
    ``imageio-ffmpeg`` package (the ``video`` extra: ``pip install 'social-party[video]'``);
    without it a ``.mp4`` path raises ``ModuleNotFoundError`` before anything is written. Note that GIF writers merge identical consecutive frames.

    Returns:
        The path written.
    """
    import imageio.v2 as imageio

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(
            f"save_video: unsupported video type {path.suffix!r} for {path}: use .gif or .mp4"
        )
    if fps < 1:
        raise ValueError(f"save_video: fps must be at least 1, got {fps}")
    if suffix == ".mp4" and importlib.util.find_spec("imageio_ffmpeg") is None:
        raise ModuleNotFoundError(
            f"save_video: writing {path.name} needs the imageio-ffmpeg package, which is not installed: "
            "`pip install 'social-party[video]'` (or `pip install imageio-ffmpeg`), or save a .gif instead",
            name="imageio_ffmpeg",
        )
    stack = _check_frames(frames)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temp = tempfile.mkstemp(
        dir=path.parent, prefix=f".{path.stem}.", suffix=f".tmp{suffix}"
    )
    os.close(handle)
    try:
        if suffix == ".gif":
            import imageio.v3 as iio

            iio.imwrite(temp, stack, extension=".gif", duration=round(1000 / fps), loop=0)
        else:
            imageio.mimwrite(
                temp,
                list(stack),
                format="FFMPEG",
                fps=fps,
                codec="libx264",
                quality=8,
                macro_block_size=2,
                pixelformat="yuv420p",
            )
        os.replace(temp, path)
    except BaseException:
        if os.path.exists(temp):
            os.remove(temp)
        raise
    return path


def _label_band(width: int, label: str, height: int) -> np.ndarray:
    from PIL import Image, ImageDraw, ImageFont

    band = Image.new("RGB", (width, height), (255, 255, 255))
    draw = ImageDraw.Draw(band)
    try:
        font: Any = ImageFont.load_default(size=max(10, int(height * 0.6)))
    except TypeError:  # Pillow < 10.1 has one bitmap size only
        font = ImageFont.load_default()
    box = draw.textbbox((0, 0), label, font=font)
    x = (width - (box[2] - box[0])) // 2 - box[0]
    y = (height - (box[3] - box[1])) // 2 - box[1]
    draw.text((x, y), label, fill=(0, 0, 0), font=font)
    return np.asarray(band, dtype=np.uint8)


def side_by_side(
    frames_a: Sequence[np.ndarray],
    frames_b: Sequence[np.ndarray],
    labels: tuple[str, str] | None = ("expert", "learned"),
    *,
    gap_px: int = 4,
) -> list[np.ndarray]:
    """Frames of two videos next to each other (``a`` left, ``b`` right), e.g. expert vs learned.

    The shorter video holds its last frame; frames of different heights are padded with
    white at the bottom; ``labels`` (``None`` for none) are written in a band above each.
    """
    if len(frames_a) == 0 or len(frames_b) == 0:
        raise ValueError("side_by_side: both videos need at least one frame")
    length = max(len(frames_a), len(frames_b))
    height = max(np.asarray(f).shape[0] for f in (*frames_a, *frames_b))
    band_px = max(16, height // 20)
    gap = np.full((height + (band_px if labels else 0), gap_px, 3), 200, dtype=np.uint8)
    bands: list[np.ndarray] = []
    if labels is not None:
        bands = [
            _label_band(np.asarray(frames[0]).shape[1], str(label), band_px)
            for frames, label in zip((frames_a, frames_b), labels, strict=True)
        ]
    out = []
    for k in range(length):
        parts = []
        for side, frames in enumerate((frames_a, frames_b)):
            frame = np.asarray(frames[min(k, len(frames) - 1)])[..., :3].astype(
                np.uint8, copy=False
            )
            if frame.shape[0] < height:
                pad = np.full((height - frame.shape[0], frame.shape[1], 3), 255, dtype=np.uint8)
                frame = np.concatenate([frame, pad])
            if bands:
                band = bands[side]
                if band.shape[1] != frame.shape[1]:
                    band = _label_band(frame.shape[1], str(labels[side]), band_px)  # type: ignore[index]
                frame = np.concatenate([band, frame])
            parts.append(frame)
            if side == 0:
                parts.append(gap)
        out.append(np.concatenate(parts, axis=1))
    return out
