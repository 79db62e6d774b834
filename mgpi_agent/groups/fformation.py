"""An F-formation detector over the gate's affinities (beyond pairs).

A conversational group stands in an **F-formation**: its members face a common point, the
centre of an empty *o-space* that nobody else stands in. This module adds that model to
the gate's pairwise distances, in two parts that need no label and no unit:

* :class:`QuantisationAwareGate` -- recordings whose orientations are quantised to 4 or 8
  directions (Coffee Break's are) carry an orientation error of up to half a step. The
  frame's own orientations tell (``|mean exp(i k theta)|`` is 1 on a ``k``-direction grid,
  whatever its offset, :func:`quantisation_step`), and the gate is then averaged over the
  error, uniform within half a step for observer and neighbour alike. Continuous frames
  get the plain gate distances. Nothing is told and no parameter is set.
* :func:`fformation_cluster` -- agglomeration over the gate distances (each round merges
  every two clusters that are each other's closest by mean distance, as average linkage
  does) that accepts a merge only if the merged group is an **F-formation with an empty
  o-space**: its o-space centre ``c`` and radius ``r`` are fitted in closed form
  (:func:`fit_ospace`: the point each member's gaze ray reaches at a common distance
  ``r``, least squares), and nobody (member or not) may stand within
  ``OSPACE_FRACTION * r`` of ``c``. ``r`` is bounded relative to the frame's own scale
  (its median nearest-neighbour distance), so the o-space test is scale-free: the same
  frame in centimetres or metres gives the same answer (the gate's distances are not:
  they need metres).

``detect_groups(..., method="fformation")`` chains them: :data:`OSPACE_FRACTION` and the merge threshold
(:data:`FFORMATION_THRESHOLD`) were chosen together as the best F1 (T=1) on the 400
held-out wide simulated scenes of the label-free protocol (``docs/groups.md``,
:func:`~mgpi_agent.groups.evaluation.choose_fformation`); no real frame was read to set them.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mgpi_agent.groups.frames import median_nearest_neighbour
from social_party_env.core.observation import pairwise_relative

__all__ = [
    "FFORMATION_THRESHOLD",
    "OSPACE_FRACTION",
    "OSPACE_FRACTIONS",
    "QuantisationAwareGate",
    "fformation_cluster",
    "fit_ospace",
    "frame_scale",
    "quantisation_step",
]

QUANTISATION_HARMONICS: tuple[int, ...] = (4, 8)
"""Direction grids recognised (a 4-direction grid is also an 8-direction one: 4 first)."""
QUANTISED_ABOVE = 0.98
"""``|mean exp(i k theta)|`` above which a frame's orientations lie on a ``k``-direction grid
(1 exactly on it; about ``1 / sqrt(N)`` for continuous orientations)."""
QUANTISATION_SAMPLES = 3
"""Orientation errors averaged over, per person: a grid over the half-step either side
(3: -h/3, 0, h/3; on Coffee Break, 5 give the same F1 at 3 times the cost)."""

RADIUS_BOUNDS: tuple[float, float] = (0.3, 1.6)
"""An o-space radius between these multiples of the frame's median nearest-neighbour
distance: a pair facing each other has ``r`` about half their distance (0.5), a circle of
six about the spacing (1)."""
OSPACE_FRACTIONS: tuple[float, ...] = (0.0, 0.2, 0.3, 0.4, 0.5)
"""Sizes of the empty o-space tried (fractions of its radius; 0: no test, average linkage)."""
OSPACE_FRACTION = 0.5
"""The o-space radius fraction chosen on the wide simulated scenes (:func:`~mgpi_agent.groups.evaluation.choose_fformation`)."""
FFORMATION_THRESHOLD = 0.76
"""The merge threshold (mean gate distance) chosen with it, on the same scenes."""


def frame_scale(positions: np.ndarray) -> float:
    """The frame's median distance from a person to their nearest neighbour (its units);
    1 for fewer than two people or everyone on one spot."""
    scale = median_nearest_neighbour(positions)
    return scale if scale > 0.0 else 1.0


def quantisation_step(orientations: np.ndarray) -> float:
    """The angular step (radians) of the direction grid a frame's orientations lie on:
    ``pi / 2`` (4 directions), ``pi / 4`` (8), or 0 when they are continuous."""
    theta = np.asarray(orientations, dtype=np.float64).reshape(-1)
    if theta.shape[0] < 2:
        return 0.0
    for k in QUANTISATION_HARMONICS:
        if abs(np.exp(1j * k * theta).mean()) > QUANTISED_ABOVE:
            return 2.0 * np.pi / k
    return 0.0


def _rotate(vectors: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotate ``(..., 2)`` vectors by ``angle`` (broadcast against ``vectors[..., 0]``)."""
    c, s = np.cos(angle), np.sin(angle)
    x, y = vectors[..., 0], vectors[..., 1]
    return np.stack([c * x - s * y, s * x + c * y], axis=-1)


class QuantisationAwareGate:
    """A gate's distances averaged over the orientation error of a quantised frame.

    A frame scorer (:func:`~mgpi_agent.groups.detector.distance_function`):
    ``distance_matrix(positions, orientations)`` is the gate's
    ``D = 1 - (W + W.T) / 2`` when orientations are continuous, and when they lie on a
    grid of step ``h`` (:func:`quantisation_step`) the mean of ``D`` over observer and
    neighbour orientation errors on a grid within ``(-h/2, h/2)`` (the true orientation is
    anywhere within half a step of the recorded one). One gate call either way.
    """

    def __init__(self, gate: Any, samples: int = QUANTISATION_SAMPLES) -> None:
        if int(samples) < 1:
            raise ValueError(f"samples must be a positive integer, got {samples!r}")
        self.gate = gate
        self.samples = int(samples)

    @property
    def metadata(self) -> dict[str, Any]:
        return dict(getattr(self.gate, "metadata", None) or {})

    def distance_matrix(self, positions: np.ndarray, orientations: np.ndarray) -> np.ndarray:
        pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
        ori = np.asarray(orientations, dtype=np.float64).reshape(-1)
        n = pos.shape[0]
        if n < 2:
            return np.zeros((n, n), dtype=np.float64)
        step = quantisation_step(ori)
        samples = self.samples if step > 0.0 else 1
        errors = ((np.arange(samples) + 0.5) / samples - 0.5) * step  # [0.] when continuous
        views = [pairwise_relative(pos, np.stack([np.cos(ori + e), np.sin(ori + e)], axis=-1))
                 for e in errors]  # observer's orientation error e: its frame turns
        rel_pos = np.stack([v[1] for v in views])                       # (K, N, N, 2)
        rel_gaze = np.stack([v[0] for v in views])
        turn = errors[None, :] - errors[:, None]                        # neighbour's error - observer's
        gaze = _rotate(rel_gaze[:, None], turn[:, :, None, None])      # (K, K, N, N, 2)
        place = np.broadcast_to(rel_pos[:, None], gaze.shape)
        weights = np.asarray(self.gate(gaze, place), dtype=np.float64)
        if weights.shape != gaze.shape[:-1] or not np.isfinite(weights).all():
            raise ValueError(f"gate returned {weights.shape} values (or NaN/inf) for inputs of shape "
                             f"{gaze.shape}")
        weights = weights.reshape(samples * samples, n, n)
        distance = 1.0 - 0.5 * (weights + weights.transpose(0, 2, 1)).mean(axis=0)
        np.clip(distance, 0.0, 1.0, out=distance)
        np.fill_diagonal(distance, 0.0)
        return distance

    def __repr__(self) -> str:
        return f"QuantisationAwareGate({self.gate!r}, samples={self.samples})"


def fit_ospace(members: np.ndarray, positions: np.ndarray, gazes: np.ndarray,
               scale: float) -> tuple[np.ndarray, np.ndarray]:
    """O-space centres ``(..., 2)`` and radii ``(...)`` of groups given as membership
    weights ``members (..., N)`` (0/1): the ``c, r`` minimising
    ``sum_i |x_i + r u_i - c|^2`` over members (``x`` positions, ``u`` unit gazes), i.e.
    the point the members' gaze rays reach at one common distance. Closed form, from sums
    that add over members: ``c = mean x + r mean u`` and ``r = -cov(x, u) / var(u)``,
    bounded to :data:`RADIUS_BOUNDS` times ``scale`` (members all facing one way leave
    ``r`` undetermined: it goes to a bound)."""
    count = members.sum(axis=-1)
    sum_x, sum_u = members @ positions, members @ gazes
    cross = members @ np.einsum("ik,ik->i", positions, gazes)
    cov = cross - np.einsum("...k,...k->...", sum_x, sum_u) / count
    var = count - np.einsum("...k,...k->...", sum_u, sum_u) / count
    low, high = RADIUS_BOUNDS
    radius = np.clip(-cov / np.maximum(var, 1e-9), low * scale, high * scale)
    centre = (sum_x + radius[..., None] * sum_u) / count[..., None]
    return centre, radius


def _occupied(members: np.ndarray, positions: np.ndarray, gazes: np.ndarray, scale: float,
              fraction: float) -> np.ndarray:
    """For each candidate group (rows of ``members``), whether someone stands inside its
    o-space (within ``fraction * r`` of its centre)."""
    centre, radius = fit_ospace(members, positions, gazes, scale)
    gap = centre[..., None, :] - positions
    return (np.einsum("...nk,...nk->...n", gap, gap) < (fraction * radius[..., None]) ** 2).any(axis=-1)


def fformation_cluster(distance: np.ndarray, positions: np.ndarray, orientations: np.ndarray,
                       threshold: float, fraction: float | None = None) -> np.ndarray:
    """Agglomerate by mean distance, merging only into F-formations with an empty o-space.

    Each round, every two clusters that are each other's closest (by the mean distance
    between their members, over the merges allowed) merge when that distance is at most
    ``threshold``; a merge is allowed when nobody (member or not) stands within
    ``fraction * r`` of the merged group's o-space centre (:func:`fit_ospace`). Rounds
    repeat until none merges. With ``fraction = 0`` it is average linkage cut at
    ``threshold`` (mutual closest pairs are the merges average linkage makes).
    ``fraction`` defaults to :data:`OSPACE_FRACTION`. Returns ``(N,)`` labels ``0..k-1``
    by first appearance.
    """
    fraction = OSPACE_FRACTION if fraction is None else float(fraction)
    n = distance.shape[0]
    if n < 2:
        return np.zeros(n, dtype=np.int64)
    gazes = np.stack([np.cos(orientations), np.sin(orientations)], axis=-1)
    scale = frame_scale(positions)
    members = np.eye(n)                      # cluster x person, 0/1
    for _ in range(n - 1):
        sizes = members.sum(axis=1)
        cost = (members @ distance @ members.T) / np.outer(sizes, sizes)
        np.fill_diagonal(cost, np.inf)
        cost[cost > threshold] = np.inf      # a pair above the threshold never merges first
        left, right = np.nonzero(np.triu(np.isfinite(cost), 1))
        if left.size == 0:
            break
        if fraction > 0.0:                   # test only the pairs that could merge
            blocked = _occupied(members[left] + members[right], positions, gazes, scale, fraction)
            cost[left[blocked], right[blocked]] = cost[right[blocked], left[blocked]] = np.inf
        partner = np.argmin(cost, axis=1)
        rows = np.arange(members.shape[0])
        merge = (partner[partner] == rows) & (rows < partner) & np.isfinite(cost[rows, partner])
        if not merge.any():
            break
        members[rows[merge]] += members[partner[merge]]
        members = np.delete(members, partner[merge], axis=0)
    return _first_appearance(np.argmax(members, axis=0))


def _first_appearance(labels: np.ndarray) -> np.ndarray:
    _, first, inverse = np.unique(labels, return_index=True, return_inverse=True)
    rank = np.empty_like(first)
    rank[np.argsort(first, kind="stable")] = np.arange(first.shape[0])
    return rank[inverse].astype(np.int64).reshape(-1)
