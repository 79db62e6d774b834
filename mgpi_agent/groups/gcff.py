"""GCFF, the classic F-formation detector (Setti, Russell, Bassetti and Cristani, PLoS ONE
2015), in NumPy: the baseline this project's detectors are measured against, to run on a
user's own recordings with the authors' settings.

Written from the method as its paper and its authors' MATLAB code (``franzsetti/GCFF``,
``gc.m``) define it; no code is taken from there. Every person votes for an o-space centre
``stride`` ahead of them along their orientation; people are assigned to candidate centres
by minimising

    E = sum_i cost(i, l_i) + mdl * (number of centres in use)

where ``cost(i, g)`` is the squared distance from person i's vote to centre g, plus a
visibility penalty when someone nearer to the centre, in nearly the same direction, stands
between i and it (``100 ** (cos * |d_i| / |d_j|)`` for every such j, ``cos > 0.75``, among
the people whose vote lies within ``sqrt(mdl)`` of the centre). The centres start as the
votes themselves; the assignment is improved by alpha-expansion moves (each solved exactly
here: with no pairwise terms a move decides, label by label, which of its people switch
to alpha, and a label's cost is saved only when all of them do), then every centre is
moved to the mean of its members' votes, until the assignment stops changing (at most
ten rounds). ``stride`` is in the positions' units and ``mdl`` in their square, and the
result depends on the units (the visibility penalty is a pure number): the authors' settings
per data set are in the headers of their published detections, in each set's own units
(e.g. Cocktail Party in centimetres: stride 70, mdl 30 000).

``tests/test_group_gcff.py`` compares it with those published detections, frame by frame:
538 of the 539 annotated frames of the three public sets come out identical, and the F1
scores are the published ones to three places.

:class:`GCFF` is the detector in this package's terms (positions in metres, a frame scorer
for ``detect_groups``, ``mgpi groups score --gate gcff``).
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["GCFF", "MAX_ROUNDS", "PUBLISHED_SETTINGS", "SETTINGS_FILE", "SettingsFileGCFF", "gcff_labels", "read_settings"]

MAX_ROUNDS = 10
"""Rounds of (assignment, centre update) at most: the authors' ``MAX_ITER``."""

PUBLISHED_SETTINGS: dict[str, tuple[float, float, float]] = {
    "Synth": (30.0, 6000.0, 60.0),
    "CoffeeBreak/Seq1": (50.0, 8000.0, 100.0),
    "CoffeeBreak/Seq2": (20.0, 7000.0, 100.0),
    "CocktailParty": (70.0, 30000.0, 100.0),
}
"""``(stride, mdl, units per metre)`` the authors ran GCFF with on each public sequence (the
headers of their published detections), in the data's own units: 60 per metre for
Synthetic, centimetres for the others. They were set per sequence, by looking at its
annotation."""

_VISIBILITY_COSINE = 0.75
_MAX_EXPONENT = 15.0  # 100^15 = 1e30: far above any cost a frame can otherwise reach
_MAX_COST = 1e30
_VISIBILITY_BASE = 100.0


def _votes(positions: np.ndarray, orientations: np.ndarray, stride: float) -> np.ndarray:
    """Each person's o-space centre: ``stride`` ahead along their orientation."""
    return positions + stride * np.stack([np.cos(orientations), np.sin(orientations)], axis=1)


def _costs(votes: np.ndarray, positions: np.ndarray, labels: np.ndarray, mdl: float) -> tuple[np.ndarray, np.ndarray]:
    """``(cost (N, G), labels 0..G-1)``: each person's cost at the mean vote of each current
    group (groups numbered in ascending order of their old labels), visibility included."""
    groups, labels = np.unique(labels, return_inverse=True)
    cost = np.empty((votes.shape[0], groups.size))
    for g in range(groups.size):
        centre = votes[labels == g].mean(axis=0)
        cost[:, g] = ((votes - centre) ** 2).sum(axis=1)
        near = np.flatnonzero(cost[:, g] < mdl)
        offset = positions[near] - centre
        reach = np.sqrt((offset**2).sum(axis=1))
        with np.errstate(invalid="ignore", divide="ignore"):
            cosine = (offset @ offset.T) / np.outer(reach, reach)  # [k, j]: k behind j when reach_k > reach_j
            blocked = (reach[:, None] > reach[None, :]) & (cosine > _VISIBILITY_COSINE)
            exponent = np.where(blocked, cosine * reach[:, None] / np.maximum(reach[None, :], 1e-300), 0.0)
        # capped where 100^x overflows: such a person is never put behind the one blocking it
        penalty = np.where(blocked, _VISIBILITY_BASE ** np.minimum(exponent, _MAX_EXPONENT), 0.0)
        cost[near, g] += penalty.sum(axis=1)
    return np.minimum(cost, _MAX_COST), labels


def _energy(cost: np.ndarray, labels: np.ndarray, mdl: float) -> float:
    return float(cost[np.arange(labels.size), labels].sum() + mdl * np.unique(labels).size)


def _expand(cost: np.ndarray, labels: np.ndarray, alpha: int, mdl: float) -> np.ndarray:
    """The best alpha-expansion move: which people switch to ``alpha``. For each other label
    in use, either its people switch one by one where that lowers their cost, or all of them
    switch and its cost ``mdl`` is saved, whichever is lower (the authors' label-cost move:
    no cost is charged for taking up ``alpha``)."""
    gain = cost[np.arange(labels.size), alpha] - cost[np.arange(labels.size), labels]  # < 0: cheaper at alpha
    new = labels.copy()
    for label in np.unique(labels):
        if label == alpha:
            continue
        members = labels == label
        one_by_one = np.minimum(gain[members], 0.0).sum()
        together = gain[members].sum() - mdl
        if together < one_by_one:
            new[members] = alpha
        else:
            new[members & (gain < 0)] = alpha
    return new


def _assign(cost: np.ndarray, labels: np.ndarray, mdl: float) -> np.ndarray:
    """Expansion moves over the labels in order, kept when they lower the energy, until a
    whole pass over every label lowers nothing (the authors' ``fast_solve``)."""
    energy, unchanged, alpha = _energy(cost, labels, mdl), 0, 0
    n_labels = cost.shape[1]
    while unchanged < n_labels:
        moved = _expand(cost, labels, alpha, mdl)
        moved_energy = _energy(cost, moved, mdl)
        if moved_energy < energy:
            labels, energy, unchanged = moved, moved_energy, 0
        unchanged += 1
        alpha = (alpha + 1) % n_labels
    return labels


def gcff_labels(positions: np.ndarray, orientations: np.ndarray, stride: float, mdl: float,
                max_rounds: int = MAX_ROUNDS) -> np.ndarray:
    """GCFF's groups of one frame: ``(N,)`` int64 labels, ``0..k-1`` by first appearance.

    Args:
        positions: ``(N, 2)``, in any unit (``stride`` and ``mdl`` in the same).
        orientations: ``(N,)`` radians.
        stride: distance from a person to the o-space centre they vote for.
        mdl: the cost of a group, in squared units (more: fewer, larger groups).
        max_rounds: rounds of assignment and centre update at most.

    Raises:
        ValueError: shapes that do not match, non-finite values, or settings that are not
            positive numbers.
    """
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2) if np.size(positions) else np.zeros((0, 2))
    ori = np.asarray(orientations, dtype=np.float64).reshape(-1)
    if pos.shape[0] != ori.shape[0]:
        raise ValueError(f"positions has {pos.shape[0]} people but orientations has {ori.shape[0]}")
    if not (np.isfinite(pos).all() and np.isfinite(ori).all()):
        raise ValueError("positions and orientations must be finite (no NaN or inf)")
    for name, value in (("stride", stride), ("mdl", mdl)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive number, got {value!r}")
    n = pos.shape[0]
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    votes = _votes(pos, ori, float(stride))
    cost, labels = _costs(votes, pos, np.arange(n), float(mdl))
    for _ in range(max_rounds):
        before = labels
        cost, labels = _costs(votes, pos, _assign(cost, labels, float(mdl)), float(mdl))
        if np.array_equal(labels, before):
            break
    _, first = np.unique(labels, return_index=True)
    order = np.argsort(first)
    renumber = np.empty(order.size, dtype=np.int64)
    renumber[order] = np.arange(order.size)
    return renumber[labels]


@dataclass(frozen=True)
class GCFF:
    """GCFF with one setting, as a frame scorer: ``distance_matrix`` is 0 between people of
    one GCFF group and 1 otherwise, so that the package's stored detector (average linkage
    cut at 0.5) gives GCFF's partition back exactly, and every command that takes a gate
    (``mgpi groups score --gate gcff``, ``detect_groups(..., gate=GCFF(...))``) runs it.

    GCFF is not free of units: its visibility penalty is a pure number added to squared
    distances, so the same scene in metres and in centimetres gives other groups. It runs
    here, as its authors ran it, in a recording's own units: positions (metres, as
    everywhere in this package) are multiplied by ``units_per_metre`` first, and ``stride``
    and ``mdl`` are in those units (:data:`PUBLISHED_SETTINGS` are such triples).

    Attributes:
        stride: distance from a person to the o-space centre they vote for, in the units.
        mdl: the cost of a group, in the units squared.
        units_per_metre: the units GCFF runs in (100: centimetres).
    """

    stride: float = 70.0
    """Default: the best of :data:`~mgpi_agent.groups.evaluation.GCFF_STRIDES_CM` on the
    400 held-out wide simulated scenes (``mgpi groups choose-gcff``; label-free)."""
    mdl: float = 30000.0
    """Default: chosen with ``stride`` (the same grid search)."""
    units_per_metre: float = 100.0
    metadata: dict[str, Any] = field(default_factory=lambda: {"default_detector": {"method": "average",
                                                                                   "threshold": 0.5}})

    def __post_init__(self) -> None:
        for name in ("stride", "mdl", "units_per_metre"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise ValueError(f"GCFF.{name} must be a positive number, got {value!r}")
        stride_m = self.stride / self.units_per_metre
        if not 0.1 <= stride_m <= 3.0:  # an o-space centre lies 0.2 to 1.5 m in front of a person
            warnings.warn(f"GCFF stride {self.stride:g} at {self.units_per_metre:g} units per metre is {stride_m:g} m, "
                          "implausible for the distance to an o-space centre (0.1 to 3 m): stride and mdl are in "
                          "units of units_per_metre (default 100: centimetres), whatever the recording's units",
                          UserWarning, stacklevel=3)

    def labels(self, positions: np.ndarray, orientations: np.ndarray) -> np.ndarray:
        """GCFF's groups of a frame (positions in metres)."""
        return gcff_labels(np.asarray(positions, dtype=np.float64) * self.units_per_metre, orientations,
                           self.stride, self.mdl)

    def distance_matrix(self, positions: np.ndarray, orientations: np.ndarray) -> np.ndarray:
        labels = self.labels(positions, orientations)
        return (labels[:, None] != labels[None, :]).astype(np.float64)

    def __repr__(self) -> str:
        return f"GCFF(stride={self.stride:g}, mdl={self.mdl:g}, units_per_metre={self.units_per_metre:g})"


SETTINGS_FILE = "settings_gc.mat"
"""The file of a GCFF-format sequence folder that holds the setting its authors ran GCFF
with: ``stride`` and ``mdl``, in the sequence's own units."""


def read_settings(folder: str | os.PathLike[str]) -> tuple[float, float]:
    """``(stride, mdl)`` of a sequence folder's :data:`SETTINGS_FILE`, in the files' units.

    Raises:
        FileNotFoundError: the folder has no settings file.
        ValueError: it is unreadable, or lacks a positive ``stride`` or ``mdl``.
    """
    import scipy.io

    path = Path(folder) / SETTINGS_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path}: file not found (--gate gcff:settings runs GCFF with each sequence's own "
                                f"setting, its {SETTINGS_FILE}: stride and mdl in the files' units; give "
                                "gcff:STRIDE,MDL instead)")
    try:
        data = scipy.io.loadmat(str(path), variable_names=["stride", "mdl"])
    except Exception as exc:  # scipy raises assorted errors for non-MAT content
        raise ValueError(f"{path}: not a readable MATLAB .mat file ({exc})") from exc
    values = []
    for name in ("stride", "mdl"):
        value = np.asarray(data.get(name, []), dtype=float).ravel()
        if value.size != 1 or not (np.isfinite(value[0]) and value[0] > 0):
            raise ValueError(f"{path}: expected a positive number {name}, found {value.tolist()}")
        values.append(float(value[0]))
    return values[0], values[1]


@dataclass(frozen=True)
class SettingsFileGCFF:
    """GCFF on each sequence with the setting stored beside it (:data:`SETTINGS_FILE`), as
    its authors ran it on every GCFF-format data set: ``mgpi groups score PATH --gate
    gcff:settings``. On the public sets these are :data:`PUBLISHED_SETTINGS`, tuned per
    sequence on its annotation (so not label-free); it is the comparison "GCFF with its
    authors' settings" on any recording that ships them.

    A frame alone has no sequence: :meth:`distance_matrix` refuses, and :meth:`for_sequence`
    gives the :class:`GCFF` of one sequence folder read at ``units_per_metre``.
    """

    metadata: dict[str, Any] = field(default_factory=lambda: {"default_detector": {"method": "average",
                                                                                   "threshold": 0.5}})

    def for_sequence(self, folder: str | os.PathLike[str], units_per_metre: float) -> GCFF:
        """The GCFF of the sequence in ``folder``, whose files hold ``units_per_metre`` units per metre."""
        stride, mdl = read_settings(folder)
        return GCFF(stride, mdl, units_per_metre)

    def distance_matrix(self, positions: np.ndarray, orientations: np.ndarray) -> np.ndarray:
        raise ValueError("gcff:settings reads each sequence's settings_gc.mat, so it scores recordings "
                         "(mgpi groups score PATH --gate gcff:settings), not a frame alone: give a GCFF "
                         "setting (gcff:STRIDE,MDL) for a frame")
