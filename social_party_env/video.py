"""Frames to videos: :func:`save_video` (GIF or MP4, atomically) and :func:`side_by_side`.

imageio and Pillow are imported inside functions only.
"""

from __future__ import annotations

import importlib.util
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from social_party_env._io import atomic_path, check_writable_file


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
    return _as_uint8(stack)[..., :3]


def _as_uint8(stack: np.ndarray) -> np.ndarray:
    """Frames as uint8: floats are read as matplotlib reads them, 0 to 1, and whole numbers as
    0 to 255; anything else is refused (clipping floats in [0, 1] to 0..255 wrote black videos)."""
    if stack.dtype == np.uint8:
        return stack
    if stack.dtype.kind in "iu":
        low, high = int(stack.min()), int(stack.max())
        if low < 0 or high > 255:
            raise ValueError(f"save_video: integer frames must lie in 0..255, got values {low}..{high}")
        return stack.astype(np.uint8)
    if stack.dtype.kind == "f":
        if not np.isfinite(stack).all():
            raise ValueError("save_video: frames hold NaN or inf")
        low, high = float(stack.min()), float(stack.max())
        if low < 0.0 or high > 1.0:
            raise ValueError(f"save_video: float frames are read as 0 to 1 (as matplotlib draws them), got "
                             f"values {low:g} to {high:g}: divide by 255, or pass uint8 frames")
        return np.round(stack * 255.0).astype(np.uint8)
    raise TypeError(f"save_video: frames must be uint8, whole numbers or floats in [0, 1], got dtype {stack.dtype}")


def check_video_path(path: str | os.PathLike[str]) -> Path:
    """``path`` if :func:`save_video` can write it (``.gif``, or ``.mp4`` with imageio-ffmpeg), else
    the error it would raise: callers check before the minutes of rendering, not after."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(
            f"save_video: unsupported video type {path.suffix!r} for {path}: use .gif or .mp4"
        )
    if suffix == ".mp4" and importlib.util.find_spec("imageio_ffmpeg") is None:
        raise ModuleNotFoundError(
            f"save_video: writing {path.name} needs the imageio-ffmpeg package, which is not installed: "
            "`pip install 'social-party[video]'` (or `pip install imageio-ffmpeg`), or save a .gif instead",
            name="imageio_ffmpeg",
        )
    return check_writable_file(path, "save_video: the video")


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

    path = check_video_path(path)
    suffix = path.suffix.lower()
    if fps < 1:
        raise ValueError(f"save_video: fps must be at least 1, got {fps}")
    stack = _check_frames(frames)
    with atomic_path(path) as temp:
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
