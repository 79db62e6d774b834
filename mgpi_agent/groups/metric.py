"""The group-detection metric of the F-formation literature.

This is the precision / recall / F1 used to compare conversational-group
detectors (DS, HVFF, GCFF, GRUPO, ... and the KPM gate of MGpi, Table 3 of the
paper) on Synthetic, Coffee Break and Cocktail Party.

A frame's groups are given as lists of person ids (any hashable ids, ints in
practice). The score of one frame is computed as follows:

1. **Groups of one person are dropped** on both sides (detected and true):
   singletons are not conversational groups and are never scored. Each group is
   treated as a *set* of ids (an id repeated inside a group counts once) and a
   group listed twice in the same frame counts once.
2. A detected group ``p`` **matches** a true group ``g`` under tolerance ``T``
   when ``|p ∩ g| / max(|p|, |g|) >= T``. With ``T = 1``
   (:data:`TOLERANCE_ALL`, the paper's "|G|" condition) the two groups must be
   identical; with ``T = 2/3`` (:data:`TOLERANCE_TWO_THIRDS`) two of three, or
   four of six, people suffice. The comparison has a small epsilon
   (:data:`MATCH_EPSILON`) so that ``2/3`` behaves exactly with 2 of 3 despite
   floating point.
3. Per frame, ``P = (detected groups matching some true group) / (detected
   groups)`` and ``R = (true groups matched by some detected group) / (true
   groups)``.
4. Empty frames (after step 1):

   ============================  =====  =====
   case                           P      R
   ============================  =====  =====
   no detected and no true group  1      1
   no detected group              1      0
   no true group                  0      1
   ============================  =====  =====

5. P and R are **averaged over frames**, and F1 is computed from the averages:
   ``F1 = 2 P R / (P + R)`` (0 when both are 0). It is *not* the mean of
   per-frame F1 scores.

Across data sets (:func:`score_datasets`), each data set is scored on its own
frames and the "mean" row is the plain mean of the data sets' P, R and F1
(every data set weighs the same, whatever its number of frames). Coffee Break's
two sequences are pooled frame by frame into one data set before scoring.

With these conventions, scoring GCFF's published detections against the
annotations reproduces the reference table
(``shared/reference/gcff/README.md``): F1 at ``T = 1`` of 0.909 / 0.625 /
0.640 (mean 0.725) and at ``T = 2/3`` of 0.973 / 0.879 / 0.848 (mean 0.900)
on Synthetic / Coffee Break / Cocktail Party; the test suite checks it.
"""

from __future__ import annotations

from collections.abc import Hashable, Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

__all__ = [
    "MATCH_EPSILON",
    "TOLERANCE_ALL",
    "TOLERANCE_TWO_THIRDS",
    "GroupScores",
    "DatasetScores",
    "normalise_groups",
    "match_matrix",
    "frame_precision_recall",
    "score_frames",
    "score_datasets",
]

TOLERANCE_ALL: float = 1.0
"""Every member must be right: the detected group equals the true group."""

TOLERANCE_TWO_THIRDS: float = 2.0 / 3.0
"""At least two thirds of the larger of the two groups must be shared."""

MATCH_EPSILON: float = 1e-9
"""Slack on the ``>= T`` comparison so that ``T = 2/3`` accepts 2 of 3."""

Group = Iterable[Hashable]
Frame = Iterable[Group]


@dataclass(frozen=True)
class GroupScores:
    """Precision and recall averaged over frames, and F1 from those averages."""

    precision: float
    recall: float
    f1: float
    n_frames: int

    def as_row(self, digits: int = 3) -> tuple[str, str, str]:
        """``(P, R, F1)`` formatted with ``digits`` decimals, for tables."""
        return tuple(f"{v:.{digits}f}" for v in (self.precision, self.recall, self.f1))  # type: ignore[return-value]


@dataclass(frozen=True)
class DatasetScores:
    """Scores per data set and their plain (unweighted) mean over data sets."""

    per_dataset: dict[str, GroupScores]
    mean: GroupScores


def _f1(precision: float, recall: float) -> float:
    total = precision + recall
    return 0.0 if total <= 0.0 else 2.0 * precision * recall / total


def _check_tolerance(tolerance: float) -> float:
    t = float(tolerance)
    if not (np.isfinite(t) and 0.0 < t <= 1.0):
        raise ValueError(f"tolerance must be in (0, 1], got {tolerance!r}")
    return t


def normalise_groups(groups: Frame) -> list[frozenset[Hashable]]:
    """Groups of one frame as distinct sets of at least two people.

    Ids repeated within a group count once, groups of one person are dropped and
    a group listed twice counts once. Order of first appearance is kept.
    """
    out: list[frozenset[Hashable]] = []
    seen: set[frozenset[Hashable]] = set()
    for group in groups:
        members = frozenset(group)
        if len(members) >= 2 and members not in seen:
            seen.add(members)
            out.append(members)
    return out


def match_matrix(
    detected: Sequence[frozenset[Hashable]],
    truth: Sequence[frozenset[Hashable]],
    tolerance: float,
) -> np.ndarray:
    """``(len(detected), len(truth))`` bool: does detected ``p`` match true ``g``."""
    if not detected or not truth:
        return np.zeros((len(detected), len(truth)), dtype=bool)
    ids = {pid: k for k, pid in enumerate(set().union(*detected, *truth))}
    d = np.zeros((len(detected), len(ids)), dtype=np.int64)
    g = np.zeros((len(truth), len(ids)), dtype=np.int64)
    for row, group in enumerate(detected):
        d[row, [ids[pid] for pid in group]] = 1
    for row, group in enumerate(truth):
        g[row, [ids[pid] for pid in group]] = 1
    shared = d @ g.T
    larger = np.maximum(d.sum(axis=1)[:, None], g.sum(axis=1)[None, :])
    return shared / larger >= tolerance - MATCH_EPSILON


def frame_precision_recall(
    detected: Frame, truth: Frame, tolerance: float = TOLERANCE_ALL
) -> tuple[float, float]:
    """Precision and recall of one frame (see the module docstring).

    Args:
        detected: the detector's groups, each an iterable of person ids
            (singletons allowed, they are ignored).
        truth: the annotated groups, same form.
        tolerance: ``T`` in ``(0, 1]``; a detected group matches a true group
            when they share at least ``T * max(|p|, |g|)`` people.

    Returns:
        ``(P, R)``; with no detected and no true group ``(1, 1)``, with no
        detected group ``(1, 0)``, with no true group ``(0, 1)``.
    """
    t = _check_tolerance(tolerance)
    det = normalise_groups(detected)
    tru = normalise_groups(truth)
    if not det and not tru:
        return 1.0, 1.0
    if not det:
        return 1.0, 0.0
    if not tru:
        return 0.0, 1.0
    matches = match_matrix(det, tru, t)
    precision = float(matches.any(axis=1).mean())
    recall = float(matches.any(axis=0).mean())
    return precision, recall


def score_frames(
    detected_frames: Sequence[Frame],
    truth_frames: Sequence[Frame],
    tolerance: float = TOLERANCE_ALL,
) -> GroupScores:
    """P and R averaged over frames, F1 from the averaged P and R.

    Args:
        detected_frames: per frame, the detected groups.
        truth_frames: per frame, the true groups (same number of frames).
        tolerance: see :func:`frame_precision_recall`.

    Raises:
        ValueError: different numbers of frames, or no frame at all.
    """
    detected_frames = list(detected_frames)
    truth_frames = list(truth_frames)
    if len(detected_frames) != len(truth_frames):
        raise ValueError(
            f"detected_frames has {len(detected_frames)} frames but truth_frames has "
            f"{len(truth_frames)}"
        )
    if not detected_frames:
        raise ValueError("score_frames needs at least one frame")
    pr = np.array(
        [
            frame_precision_recall(d, g, tolerance)
            for d, g in zip(detected_frames, truth_frames, strict=True)
        ],
        dtype=np.float64,
    )
    precision, recall = (float(v) for v in pr.mean(axis=0))
    return GroupScores(precision, recall, _f1(precision, recall), len(detected_frames))


def score_datasets(
    detected: Mapping[str, Sequence[Frame]],
    truth: Mapping[str, Sequence[Frame]],
    tolerance: float = TOLERANCE_ALL,
) -> DatasetScores:
    """Score each data set on its own frames, plus the mean over data sets.

    Args:
        detected: data set name -> per-frame detected groups.
        truth: data set name -> per-frame true groups (same names).
        tolerance: see :func:`frame_precision_recall`.

    Returns:
        :class:`DatasetScores`; ``mean`` holds the unweighted means of the data
        sets' P, R and F1 (as in the literature's "mean of three" column; F1
        there is the mean of the data sets' F1, not F1 of the mean P and R) and
        ``n_frames`` summed over data sets.
    """
    if set(detected) != set(truth):
        raise ValueError(
            f"detected and truth name different data sets: {sorted(detected)} vs {sorted(truth)}"
        )
    if not truth:
        raise ValueError("score_datasets needs at least one data set")
    per = {name: score_frames(detected[name], truth[name], tolerance) for name in truth}
    values = np.array([[s.precision, s.recall, s.f1] for s in per.values()], dtype=np.float64)
    p, r, f = (float(v) for v in values.mean(axis=0))
    return DatasetScores(per, GroupScores(p, r, f, sum(s.n_frames for s in per.values())))
