"""Group detection over a recording: each frame's gate distances steadied by the frames around it.

A frame is one noisy measurement of a scene that changes slowly: Coffee Break's head
orientations flip between their four directions from one annotated frame to the next, and
Cocktail Party's head tracker jitters, while the groups stay. :func:`steadied_distances`
replaces each pair's gate distance in frame ``t`` by its **median** over the frames
``t - window .. t + window`` in which both people are tracked and stand within
:data:`STILL_TOLERANCE_M` of where they stand in frame ``t``. A median, not a mean: a
one-frame flip of an orientation is outvoted, while a turn that lasts (someone joins
another group without walking) wins after ``window + 1`` frames. The tolerance stops the
median at anyone who walks, so a person who changes place is judged on the new place
alone, and frames of another sequence pooled next to this one (other places) are not read.

The detector is then the frame's own (clustering and threshold unchanged): over time only
the distances change. With ``window = 0`` it is the per-frame detector exactly.
The window is chosen label-free (:func:`choose_window` on simulated dynamic episodes,
``docs/groups.md``); nothing here reads an annotation.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Protocol

import numpy as np

from mgpi_agent.groups.detector import (
    GateFunction,
    Method,
    cluster,
    distance_function,
    resolve_default_gate,
    stored_detector,
    validate_frame,
)
from mgpi_agent.groups.frames import (
    PLAUSIBLE_SPACING_M,
    Frame,
    guessed_scale,
    implausible_spacing,
)

__all__ = [
    "detect_groups_over_time",
    "STILL_TOLERANCE_M",
    "TEMPORAL_WINDOW",
    "WINDOW_CANDIDATES",
    "TrackedFrame",
    "steadied_distances",
]

STILL_TOLERANCE_M = 0.5
"""Metres a person may have moved between two frames and still count as standing in the
same place: half a conversational spacing (people in groups stand 0.6 to 1.3 m apart in the
public sets), above a tracker's jitter (Cocktail Party: median 0.1 m between frames), below
a step to another group. A physical assumption, not a fitted parameter."""

WINDOW_CANDIDATES = (0, 1, 2, 3, 5, 8)
"""Windows (frames on each side) the label-free protocol compares."""

TEMPORAL_WINDOW = 1
"""Frames on each side of a frame that steady its distances in the default detector of a
recording (``mgpi groups score``, :func:`detect_groups_over_time`; ``0``: frame by frame):
a median of three, the smallest that outvotes a one-frame error. The label-free protocol
(``mgpi groups choose-window``: simulated recordings, ``docs/groups.md``) finds every window
of 1 to 8 better than frame by frame at every frame rate, and larger ones better still,
but its people change groups only by walking, which :data:`STILL_TOLERANCE_M` already
stops at; real people also regroup by turning, which a long window follows late. So the
protocol decides *whether* to steady, and the window is the smallest by construction."""


class TrackedFrame(Protocol):
    """What a frame of a recording needs here: ``positions (N, 2)`` metres and
    ``person_ids (N,)`` (the same person keeps their id from frame to frame); a frame with
    a ``sequence`` attribute is read with the frames of its own sequence only."""

    positions: np.ndarray
    person_ids: np.ndarray


def _validate_window(window: int) -> int:
    if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 0:
        raise ValueError(f"the temporal window must be a whole number of frames >= 0, got {window!r}")
    return int(window)


def _matched_rows(frame: TrackedFrame, other: TrackedFrame, tolerance_m: float) -> np.ndarray:
    """Row in ``other`` of each person of ``frame``, -1 where they are absent there or have
    moved more than ``tolerance_m``."""
    ids, other_ids = np.asarray(frame.person_ids), np.asarray(other.person_ids)
    if ids.shape == other_ids.shape and np.array_equal(ids, other_ids):  # the usual case: no lookup
        rows = np.arange(ids.size)
    else:
        index = {person: row for row, person in enumerate(other_ids.tolist())}
        rows = np.array([index.get(person, -1) for person in ids.tolist()], dtype=np.int64)
    present = rows >= 0
    moved = np.full(rows.shape, np.inf)
    moved[present] = np.linalg.norm(np.asarray(other.positions)[rows[present]] - np.asarray(frame.positions)[present],
                                    axis=1)
    return np.where(moved <= tolerance_m, rows, -1)


def steadied_distances(
    frames: Sequence[TrackedFrame],
    matrices: Sequence[np.ndarray],
    window: int,
    tolerance_m: float = STILL_TOLERANCE_M,
) -> list[np.ndarray]:
    """Each frame's distance matrix, every pair's entry the median over the frames of the
    window (of its own ``sequence``, where frames have one) in which both people stand
    still (the module's docstring).

    Args:
        frames: the recording in time order (positions in metres, person ids).
        matrices: ``matrices[t]`` the ``(N_t, N_t)`` distances of ``frames[t]``.
        window: frames on each side (0: the matrices unchanged).
        tolerance_m: how far a person may have moved and still be in the same place.

    Returns:
        One ``(N_t, N_t)`` matrix per frame (new arrays; the diagonal keeps frame ``t``'s).
    """
    window = _validate_window(window)
    if len(frames) != len(matrices):
        raise ValueError(f"{len(frames)} frames but {len(matrices)} distance matrices")
    if not (np.isfinite(tolerance_m) and tolerance_m >= 0):
        raise ValueError(f"tolerance_m must be a distance >= 0 in metres, got {tolerance_m!r}")
    out = []
    for t, frame in enumerate(frames):
        own = np.asarray(matrices[t], dtype=np.float64)
        n = own.shape[0]
        if window == 0 or n < 2:
            out.append(own.copy())
            continue
        stack = np.full((2 * window + 1, n, n), np.nan)
        stack[window] = own
        sequence = getattr(frame, "sequence", None)
        for s in range(max(0, t - window), min(len(frames), t + window + 1)):
            if s == t or getattr(frames[s], "sequence", None) != sequence:
                continue
            rows = _matched_rows(frame, frames[s], tolerance_m)
            still = np.flatnonzero(rows >= 0)
            if still.size >= 2:
                stack[s - t + window][np.ix_(still, still)] = np.asarray(matrices[s])[np.ix_(rows[still], rows[still])]
        out.append(_median_of_present(stack))
    return out


def _median_of_present(stack: np.ndarray) -> np.ndarray:
    """``np.nanmedian(stack, axis=0)`` where every entry has a value in at least one layer
    (frame t's own): the mean of the middle two of the sorted values (NaN sorts last), a
    tenth of ``nanmedian``'s time on the small stacks here."""
    ordered = np.sort(stack, axis=0)
    count = np.count_nonzero(~np.isnan(stack), axis=0)
    low = np.take_along_axis(ordered, ((count - 1) // 2)[None], axis=0)[0]
    high = np.take_along_axis(ordered, (count // 2)[None], axis=0)[0]
    return (low + high) / 2


def _recording(positions: Sequence[object], orientations: Sequence[object],
               person_ids: Sequence[object], sequences: Sequence[str] | None = None) -> list[Frame]:
    if not (len(positions) == len(orientations) == len(person_ids)):
        raise ValueError(f"positions, orientations and person_ids must have one entry per frame, got "
                         f"{len(positions)}, {len(orientations)} and {len(person_ids)} frames")
    if sequences is not None and len(sequences) != len(positions):
        raise ValueError(f"sequences must have one entry per frame: {len(sequences)} for {len(positions)} frames")
    frames = []
    for t, (pos, ori, ids) in enumerate(zip(positions, orientations, person_ids)):
        try:
            pos, ori = validate_frame(pos, ori)
        except ValueError as error:
            raise ValueError(f"frame {t}: {error}") from None
        ids = np.asarray(ids)
        if ids.shape != (pos.shape[0],) or len(set(ids.tolist())) != ids.size:
            raise ValueError(f"frame {t}: person_ids must be {pos.shape[0]} distinct ids (one per person), "
                             f"got shape {ids.shape}")
        frames.append(Frame(pos, ori, ids, [], "" if sequences is None else str(sequences[t])))
    return frames


def detect_groups_over_time(
    positions: Sequence[object],
    orientations: Sequence[object],
    person_ids: Sequence[object],
    gate: GateFunction | None = None,
    eps: float | None = None,
    *,
    method: Method | None = None,
    window: int = TEMPORAL_WINDOW,
    sequences: Sequence[str] | None = None,
) -> list[np.ndarray]:
    """Group labels of every frame of a recording: the gate's distances of each frame,
    steadied over ``window`` frames on each side (:func:`steadied_distances`), then the
    frame's clustering, as :func:`~mgpi_agent.groups.detector.detect_groups` does.

    Args:
        positions: per frame, in time order, ``(N_t, 2)`` metres. A recording whose people
            stand implausibly for metres (conversation partners under 0.3 or over 1.5 m
            apart, as centimetres would) gets a ``UserWarning`` saying so.
        orientations: per frame, ``(N_t,)`` radians.
        person_ids: per frame, ``(N_t,)`` ids (a person keeps their id from frame to frame).
        gate: as :func:`~mgpi_agent.groups.detector.detect_groups`.
        eps: as :func:`~mgpi_agent.groups.detector.detect_groups`.
        method: as :func:`~mgpi_agent.groups.detector.detect_groups`.
        window: frames on each side (0: each frame alone, the same labels as
            ``detect_groups``).
        sequences: per frame, the sequence (recording) it belongs to, when several are
            pooled: a frame is steadied by frames of its own sequence only (default: one).

    Returns:
        One ``(N_t,)`` int64 label array per frame.
    """
    frames = _recording(positions, orientations, person_ids, sequences)
    window = _validate_window(window)
    spacing = implausible_spacing(frames)
    if spacing is not None:  # centimetres read as metres would come out as everyone alone, with no other sign
        low, high = PLAUSIBLE_SPACING_M
        warnings.warn(f"detect_groups_over_time: conversation partners stand about {spacing:.3g} apart (the "
                      f"quarter of people nearest to someone), implausible in metres ({low} to {high} m): "
                      f"positions must be in metres (this spacing suggests dividing them by "
                      f"{guessed_scale(spacing):g})",
                      UserWarning, stacklevel=2)
    if gate is None:
        gate = resolve_default_gate(method)
    method, stored = stored_detector(gate, method)
    eps = stored if eps is None else eps
    distances = distance_function(gate, method)
    matrices = [distances(f.positions, f.orientations) if f.positions.shape[0] > 1
                else np.zeros((f.positions.shape[0],) * 2) for f in frames]
    return [cluster(d, eps, method=method, positions=f.positions, orientations=f.orientations)
            for d, f in zip(steadied_distances(frames, matrices, window), frames)]
