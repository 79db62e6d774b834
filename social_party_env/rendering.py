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

The code lives in three places, all importable from here: :mod:`social_party_env.drawing`
(frames: :class:`FrameRenderer`, colours, bounds), :mod:`social_party_env.video` (files:
:func:`save_video`, :func:`side_by_side`) and this module (the window: :class:`HumanRenderer`).
"""

from __future__ import annotations

import os
import sys
import warnings
from typing import TYPE_CHECKING, Any

import numpy as np

from social_party_env.drawing import (
    _DPI,
    ACTION_COLOURS,
    BODY_RADIUS_M,
    GAZE_LENGTH_M,
    HEAD_RADIUS_M,
    READABLE_SIZE_PX,
    SINGLETON_COLOUR,
    Bounds,
    FrameRenderer,
    body_colours,
    episode_bounds,
    group_palette,
    head_colours,
    render_frame,
)
from social_party_env.video import save_video, side_by_side

if TYPE_CHECKING:
    from social_party_env.core.world import World

__all__ = [
    "ACTION_COLOURS", "BODY_RADIUS_M", "GAZE_LENGTH_M", "HEAD_RADIUS_M", "READABLE_SIZE_PX",
    "SINGLETON_COLOUR", "Bounds", "FrameRenderer", "HumanRenderer", "body_colours", "episode_bounds",
    "group_palette", "head_colours", "render_frame", "save_video", "side_by_side",
]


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


