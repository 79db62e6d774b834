"""A recording's units, read from how far its people stand apart.

Conversation partners stand 0.45 to 1.2 m apart (Hall's personal distance), so the distance
from each tracked person to their nearest neighbour says, within a factor of two or so, how
many of a recording's units make a metre. The group detector (``mgpi groups score``) and the
env's data-set layouts (``DatasetLayouts(path, scale="auto")``) read units this way; one
definition serves both.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

__all__ = [
    "PLAUSIBLE_SPACING_M",
    "SPACING_QUANTILE",
    "TYPICAL_SPACING_M",
    "guessed_scale",
    "is_power_of_ten",
    "nearest_distances",
    "spacing_scale",
    "suggested_scale",
    "typical_spacing",
]

#: The typical spacing (:func:`typical_spacing`) of people in metres outside of which a
#: recording is unlikely to be in the units it was read in: conversation partners stand 0.45
#: to 1.2 m apart (Hall's personal distance). Measured (tools/typical_spacing.py): the public
#: sets 0.66 to 0.74 m, procedural scenes 0.61 to 0.62 m; so feet read as metres give about 2.2,
#: inches read as centimetres about 0.26.
PLAUSIBLE_SPACING_M = (0.3, 1.5)
#: The spacing (metres) a guessed power of ten of units puts nearest, and ``scale="auto"``
#: puts a recording's typical spacing at: within Hall's personal distance (its geometric middle
#: is 0.73 m), a proxemic prior rather than a value measured on any one recording.
TYPICAL_SPACING_M = 0.7
#: The quantile of the nearest-neighbour distances that :func:`typical_spacing` reads: low
#: enough to be a conversation partner's whenever a quarter of the people stand in groups,
#: however many others stand apart.
SPACING_QUANTILE = 0.25


def nearest_distances(positions: np.ndarray) -> np.ndarray:
    """``(N,)`` distance from each of ``positions`` ``(N, 2)`` to its nearest other one (N >= 2)."""
    diff = positions[:, None, :] - positions[None, :, :]
    distance = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
    np.fill_diagonal(distance, np.inf)
    return distance.min(axis=1)


def typical_spacing(positions: Iterable[np.ndarray]) -> float | None:
    """How far conversation partners stand apart in frames of ``positions`` (each ``(N, 2)``,
    in their units): the :data:`SPACING_QUANTILE` quantile of every person's distance to their
    nearest neighbour, pooled over the frames (``None`` when no frame has two people)."""
    nearest = [nearest_distances(np.asarray(p, dtype=np.float64)) for p in positions if len(p) >= 2]
    return float(np.quantile(np.concatenate(nearest), SPACING_QUANTILE)) if nearest else None


def suggested_scale(spacing: float, scale: float = 1.0) -> float:
    """The power of ten of units per metre that puts a typical spacing (read at ``scale``)
    nearest :data:`TYPICAL_SPACING_M`."""
    suggested = scale * spacing / TYPICAL_SPACING_M
    return float(10.0 ** round(np.log10(suggested))) if suggested > 0 else scale


def spacing_scale(spacing: float, scale: float = 1.0) -> float:
    """The units per metre, to three significant figures, that put a typical spacing (read at
    ``scale``) at :data:`TYPICAL_SPACING_M`: a recording's scale read from how far its
    conversation partners stand apart, for units that are no power of ten of a metre (pixels
    of an overhead camera, feet, inches); ``scale="auto"``."""
    suggested = scale * spacing / TYPICAL_SPACING_M
    return float(f"{suggested:.3g}") if suggested > 0 else scale


def guessed_scale(spacing: float, scale: float = 1.0) -> float:
    """The units per metre a typical spacing (read at ``scale``) suggests: the power of ten
    nearest :data:`TYPICAL_SPACING_M` when it makes the spacing plausible
    (:data:`PLAUSIBLE_SPACING_M`: metres, centimetres, millimetres), else, since no metric
    unit fits (pixels, feet, inches), :func:`spacing_scale`."""
    power = suggested_scale(spacing, scale)
    low, high = PLAUSIBLE_SPACING_M
    return power if low <= spacing * scale / power <= high else spacing_scale(spacing, scale)


def is_power_of_ten(scale: float) -> bool:
    """Whether ``scale`` units per metre is a metric unit (a power of ten of a metre)."""
    return scale > 0 and float(10.0 ** round(np.log10(scale))) == scale
