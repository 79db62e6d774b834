"""Drawing a :class:`~social_party_env.core.world.World` as an RGB frame (see :mod:`social_party_env.rendering`).

matplotlib is imported inside functions only, so that importing this module stays cheap.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from social_party_env.core.actions import SCENARIO_ACTIONS, Action
from social_party_env.core.world import visible_world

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
        """The frame of ``world`` as an ``(size_px, size_px, 3)`` uint8 array (its people: the
        invisible partners of the paper's rules are never drawn, whichever world is given)."""
        world = visible_world(world)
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
        from matplotlib.collections import LineCollection, PathCollection
        from matplotlib.transforms import Affine2D

        ax = self._ax
        for artist in self._artists:
            artist.remove()
        zeros = np.zeros((n, 2))
        self._bodies = _discs(ax, n, BODY_RADIUS_M, edge="#444444", width=1.0, zorder=2)
        self._heads = _discs(ax, n, HEAD_RADIUS_M, edge="black", width=0.8, zorder=4)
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
    world = visible_world(world)  # the view fits the people, not the invisible partners
    if bounds is None:  # fit this world; unchanged bounds keep the cached background
        bounds = episode_bounds(world.positions, renderer.margin_m)
    return renderer.render(world, bounds=bounds).copy()


def _discs(ax: Any, n: int, radius_m: float, edge: str, width: float, zorder: int) -> Any:
    """``n`` discs of ``radius_m`` metres in data coordinates, placed later by ``set_offsets``."""
    from matplotlib.collections import EllipseCollection  # matplotlib stays a lazy import

    return EllipseCollection(np.full(n, 2 * radius_m), np.full(n, 2 * radius_m), np.zeros(n), units="xy",
                             offsets=np.zeros((n, 2)), offset_transform=ax.transData, edgecolors=edge,
                             linewidths=width, zorder=zorder)
