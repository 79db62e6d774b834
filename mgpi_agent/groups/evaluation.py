"""Scoring group detectors on the real data sets and in the simulator.

What this module measures:

* **Real data** (:func:`load_real_frames`, :func:`score_real`): the annotated frames
  of Synthetic (100), Coffee Break (45 + 74 pooled, 119) and Cocktail Party (320),
  precision / recall / F1 per data set and their plain mean, at ``T = 1`` and
  ``T = 2/3`` (:mod:`mgpi_agent.groups.metric`). Detected groups are lists of the data
  set's person ids; the truth is the annotation **verbatim**
  (:meth:`~social_party_env.layouts.DatasetLayouts.annotation`, ids with no position
  included), exactly the convention under which GCFF's published detections score
  0.909 / 0.625 / 0.640 (T = 1), see ``tests/test_group_metric.py``.
* **Simulated frames** (:func:`simulate_group_frames`, :func:`episode_frames`,
  :func:`recorded_frames`): procedural episodes run by the scripted expert, static
  and/or dynamic, with the simulator's ground truth ``group_ids`` at every step, a
  walker alone (:func:`truth_of_step`); frames are sampled every ``stride`` steps. The
  main job (``mgpi run``) reads its demonstrations through the same functions. No real
  annotation is read.
* **The clustering threshold** ``eps`` (DBSCAN's radius or average linkage's cut), by
  one search (:func:`~mgpi_agent.groups.detector.sweep_thresholds`), always on
  precomputed distance matrices so that a sweep clusters but never recomputes distances:

  - :func:`eps_on_simulated` -- the **label-free** choice: best F1 on simulated frames
    (expert episodes, or the wide scenes of :func:`~mgpi_agent.groups.transfer.threshold_frames`);
  - :func:`eps_cross_validated` -- per real data set, the best mean F1 on the *other
    two* real data sets;
  - :func:`eps_best_on_scored` -- one eps, best mean F1 on the scored frames themselves:
    an **upper bound** (it looks at the test labels), never a result;
  - :func:`eps_best_per_set` -- the paper's protocol, per data set the best on its scored
    frames: an **upper bound** too.

* **Over time** (:func:`f1_over_time`): in dynamic episodes, F1 at each step over the
  episodes (people leave and join groups, the truth changes); :func:`plot_over_time`
  draws it.

Detectors are given as a *distance function* ``(positions, orientations) -> (N, N)``:
:func:`gate_distances` for a gate (or a frame scorer), :func:`pose_distances` for the
pose-only baseline; every scoring function takes the clustering ``method``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mgpi_agent.groups import fformation
from mgpi_agent.groups.detector import (
    ADAPTIVE_GUARDS,
    ADAPTIVE_LOWERS,
    GateFunction,
    Method,
    adaptive_cuts,
    cluster,
    distance_function,
    labels_to_groups,
    pick_adaptive_cut,
    pick_threshold,
    pose_distance_matrix,
    silhouettes,
    sweep_thresholds,
)
from mgpi_agent.groups.frames import Frame, load_public_frames
from mgpi_agent.groups.metric import (
    TOLERANCE_ALL,
    TOLERANCE_TWO_THIRDS,
    GroupScores,
    score_frames,
)
from mgpi_agent.groups.temporal import WINDOW_CANDIDATES, steadied_distances
from social_party_env._io import atomic_path

__all__ = [
    "DATASET_LABELS",
    "GATE_EPS_GRID",
    "POSE_EPS_GRID",
    "TOLERANCES",
    "DistanceFn",
    "Frame",
    "OverTime",
    "RealScores",
    "choose_adaptive",
    "choose_gcff",
    "choose_fformation",
    "eps_best_on_scored",
    "eps_best_per_set",
    "eps_cross_validated",
    "eps_on_simulated",
    "f1_over_time",
    "gate_distances",
    "load_real_frames",
    "plot_over_time",
    "recorded_frames",
    "recording_matrices",
    "pose_distances",
    "score_real",
    "simulate_group_episodes",
    "simulate_group_frames",
    "simulated_recordings",
    "sweep",
    "window_f1",
]

DATASET_LABELS: dict[str, str] = {
    "synthetic": "Synthetic",
    "coffee_break": "Coffee Break",
    "cocktail_party": "Cocktail Party",
}
"""Data set key -> name in tables."""

TOLERANCES: dict[str, float] = {"T=1": TOLERANCE_ALL, "T=2/3": TOLERANCE_TWO_THIRDS}
"""The two tolerances reported."""

GATE_EPS_GRID: np.ndarray = np.round(np.arange(0.02, 0.99, 0.02), 4)
"""Candidate DBSCAN radii on gate distances (unitless, in (0, 1))."""

POSE_EPS_GRID: np.ndarray = np.round(np.arange(0.01, 0.81, 0.01), 4)
"""Candidate DBSCAN radii on pose distances (fraction of the frame's largest distance);
up to 0.8, since the best radius on Cocktail Party's small frames lies above 0.6."""

DistanceFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


def gate_distances(gate: GateFunction, method: str | None = None) -> DistanceFn:
    """The distance function of a gate or frame scorer for a clustering ``method``
    (:func:`~mgpi_agent.groups.detector.distance_function`)."""
    return distance_function(gate, method)


def pose_distances(positions: np.ndarray, orientations: np.ndarray) -> np.ndarray:
    """The pose-only baseline's distances (orientations ignored)."""
    del orientations
    return pose_distance_matrix(positions)


# --------------------------------------------------------------------------- frames


def load_real_frames(
    data_dir: str | os.PathLike[str] | None = None,
    datasets: Sequence[str] = tuple(DATASET_LABELS),
) -> dict[str, list[Frame]]:
    """The annotated frames of the public data sets (positions in metres).

    Args:
        data_dir: folder of the data sets; default ``$SOCIAL_PARTY_DATA``.
        datasets: which data sets (keys of :data:`DATASET_LABELS`).

    Returns:
        data set -> frames in pooled order; ``truth`` is the verbatim annotation
        (the GCFF fixture's convention).
    """
    for name in datasets:
        if name not in DATASET_LABELS:
            raise ValueError(f"unknown data set {name!r}: expected one of {sorted(DATASET_LABELS)}")
    return load_public_frames(data_dir, datasets)


def simulate_group_episodes(
    scenario: str,
    n_episodes: int,
    steps: int,
    layout_seed: int = 1,
    seed: int = 0,
    first_layout: int = 0,
    params: Any = None,
    rules: str = "paper",
) -> list[dict[str, np.ndarray]]:
    """Run the expert on procedural scenes; per episode ``positions (T+1, N, 2)``,
    ``orientations (T+1, N)`` and ``group_ids (T+1, N)`` (the simulator's truth).

    Args:
        scenario: ``static`` or ``dynamic``.
        n_episodes: episodes, on procedural layouts ``first_layout ..``.
        steps: steps per episode.
        layout_seed: seed of :class:`~social_party_env.layouts.ProceduralLayouts`
            (default 1, so the layouts differ from the demonstrations', drawn with 0).
        seed: root seed of the episodes (episode ``i`` resets with ``[seed, i]``).
        params: :class:`~social_party_env.layouts.ProceduralParams` or ``None``.
        rules: the expert's rule set (``"paper"`` or ``"attentive"``).
    """
    from mgpi_agent.demonstrations import episode_seed
    from mgpi_agent.recorder import record_episode
    from social_party_env.core.params import WorldParams
    from social_party_env.layouts import ProceduralLayouts

    layouts = ProceduralLayouts(n_layouts=first_layout + n_episodes, seed=layout_seed, params=params)
    world_params = WorldParams(scenario=scenario, rules=rules)
    episodes = []
    for i in range(n_episodes):
        recording = record_episode(layouts[first_layout + i], world_params, episode_seed(seed, i), steps)
        orientations = np.arctan2(recording.gazes[..., 1], recording.gazes[..., 0])
        episodes.append({"positions": recording.positions, "orientations": orientations,
                         "group_ids": recording.group_ids})
    return episodes


def walking(positions: np.ndarray) -> np.ndarray:
    """``(T+1, N)`` bool: who moves into or out of their position at each step.

    In this simulator a person's position changes only while they walk (the static
    scenario never moves anyone), so walking is read from the recorded positions alone.
    """
    step = np.any(np.diff(positions, axis=0) != 0.0, axis=-1)
    none = np.zeros((1, positions.shape[1]), dtype=bool)
    return np.concatenate([step, none]) | np.concatenate([none, step])


def truth_of_step(group_ids: np.ndarray, walkers: np.ndarray) -> list[list[int]]:
    """True groups of one simulated step (row indices): a walker is alone.

    The simulator keeps a walker's old group id until they arrive; an annotator of a
    still frame would put someone walking between groups in none of them.
    """
    ids = np.asarray(group_ids, dtype=np.int64).copy()
    ids[walkers] = ids.max(initial=0) + 1 + np.arange(int(walkers.sum()))
    return [np.flatnonzero(ids == g).tolist() for g in np.unique(ids)]


def episode_frames(episode: dict[str, np.ndarray], stride: int, start: int = 0) -> list[Frame]:
    """Frames ``start, start + stride, ...`` of an episode (row indices as person ids),
    walkers alone (:func:`truth_of_step`). The one reading of simulated frames: the eps
    choices here and the main job (``mgpi run``) use it."""
    positions = np.asarray(episode["positions"], dtype=np.float64)
    walkers = walking(positions)
    ids = np.arange(positions.shape[1])
    return [
        Frame(positions[t], np.asarray(episode["orientations"][t], dtype=np.float64), ids,
              truth_of_step(episode["group_ids"][t], walkers[t]))
        for t in range(start, positions.shape[0], stride)
    ]


def recorded_frames(episodes: Iterable[Any], stride: int) -> list[Frame]:
    """Frames every ``stride`` steps of recorded episodes (objects with ``positions``,
    ``gazes`` and ``group_ids`` arrays, e.g. :class:`~mgpi_agent.demonstrations.Episode`),
    read as :func:`episode_frames` reads simulated ones."""
    frames: list[Frame] = []
    for episode in episodes:
        gazes = np.asarray(episode.gazes, dtype=np.float64)
        frames.extend(episode_frames({
            "positions": episode.positions, "group_ids": episode.group_ids,
            "orientations": np.arctan2(gazes[..., 1], gazes[..., 0])}, stride))
    return frames


def simulate_group_frames(
    scenarios: Sequence[str] = ("static",),
    n_episodes: int = 12,
    steps: int = 300,
    stride: int = 25,
    layout_seed: int = 1,
    seed: int = 0,
    params: Any = None,
    rules: str = "paper",
) -> list[Frame]:
    """Frames sampled every ``stride`` steps from simulated procedural episodes.

    The label-free protocol chooses eps on these: the truth is the simulator's own
    ``group_ids``; nothing from the real data sets is read.
    """
    frames: list[Frame] = []
    for scenario in scenarios:
        for episode in simulate_group_episodes(scenario, n_episodes, steps, layout_seed, seed, params=params,
                                               rules=rules):
            frames.extend(episode_frames(episode, stride))
    return frames


# --------------------------------------------------------------------------- recordings (the temporal window)

SIMULATED_STRIDES = (5, 20, 80)
"""Steps between the frames of the simulated recordings: a frame every few seconds to every
minute or so (a turn of speech is 10-11 steps), since a user's recording may be annotated at
any rate."""


def simulated_recordings(n_episodes: int = 8, steps: int = 600, seed: int = 0, layout_seed: int = 2,
                         strides: Sequence[int] = SIMULATED_STRIDES) -> list[list[Frame]]:
    """Recordings to choose the window on, with no real data: the expert's dynamic
    episodes (people walk between groups; paper rules) on procedural scenes, read every
    ``stride`` steps, with a tracker's errors drawn per recording from a generator seeded
    by ``seed``: orientation noise of 0 to 0.5 rad per frame (independent from frame to
    frame), in a third of them orientations quantised to 4 and in a third to 8 directions,
    and position jitter of 0 to 0.1 m.

    Returns:
        One list of :class:`~mgpi_agent.groups.frames.Frame` per (episode, stride), in time
        order, with the simulator's groups as truth (walkers alone).
    """
    rng = np.random.default_rng(seed)
    recordings = []
    for episode in simulate_group_episodes("dynamic", n_episodes, steps, layout_seed=layout_seed, seed=seed):
        for stride in strides:
            noise, jitter, grid = rng.uniform(0.0, 0.5), rng.uniform(0.0, 0.1), rng.choice([0, 4, 8])
            frames = []
            for frame in episode_frames(episode, stride):
                n = frame.positions.shape[0]
                orientations = frame.orientations + noise * rng.standard_normal(n)
                if grid:
                    orientations = np.round(orientations / (2 * np.pi / grid)) * (2 * np.pi / grid)
                positions = frame.positions + jitter * rng.standard_normal((n, 2))
                frames.append(Frame(positions, orientations, frame.person_ids, frame.truth))
            recordings.append(frames)
    return recordings


def window_f1(recordings: Sequence[Sequence[Frame]], matrices: Sequence[Sequence[np.ndarray]], threshold: float,
              method: Method, windows: Sequence[int] = WINDOW_CANDIDATES) -> dict[int, float]:
    """F1 (T=1) over every frame of ``recordings`` for each window."""
    truths = [frame.truth for recording in recordings for frame in recording]
    scores = {}
    for window in windows:
        detected = []
        for recording, mats in zip(recordings, matrices):
            for frame, distance in zip(recording, steadied_distances(recording, mats, window)):
                labels = cluster(distance, threshold, method=method, positions=frame.positions,
                                 orientations=frame.orientations)
                detected.append(labels_to_groups(labels, frame.person_ids))
        scores[int(window)] = score_frames(detected, truths, TOLERANCE_ALL).f1
    return scores


# --------------------------------------------------------------------------- scoring


def _matrices(distance_fn: DistanceFn, frames: Iterable[Frame]) -> list[np.ndarray]:
    return [distance_fn(f.positions, f.orientations) for f in frames]


def recording_matrices(
    distance_fn: DistanceFn, real: dict[str, list[Frame]], window: int = 0
) -> tuple[dict[str, list[np.ndarray]], float]:
    """Each data set's distance matrices, steadied over ``window`` frames on each side
    (:func:`~mgpi_agent.groups.temporal.steadied_distances`; 0: frame by frame), and the
    seconds per frame they took (distances and steadying)."""
    started = time.perf_counter()
    matrices = {n: steadied_distances(fr, _matrices(distance_fn, fr), window) for n, fr in real.items()}
    return matrices, (time.perf_counter() - started) / max(1, sum(len(f) for f in real.values()))


def _detected(matrices: Sequence[np.ndarray], frames: Sequence[Frame], eps: float,
              method: Method = "dbscan", options: dict[str, float] | None = None) -> list[list[list]]:
    return [
        labels_to_groups(cluster(d, eps, backend="numpy", method=method, positions=f.positions,
                                 orientations=f.orientations, **(options or {})), f.person_ids)
        for d, f in zip(matrices, frames, strict=True)
    ]


def sweep(
    matrices: Sequence[np.ndarray],
    frames: Sequence[Frame],
    candidates: Sequence[float],
    tolerance: float = TOLERANCE_ALL,
    method: Method = "dbscan",
) -> np.ndarray:
    """F1 of each candidate eps on the frames (precomputed matrices), by
    :func:`~mgpi_agent.groups.detector.sweep_thresholds`."""
    return sweep_thresholds(matrices, [f.truth for f in frames], candidates, tolerance,
                            person_ids=[f.person_ids for f in frames], method=method,
                            geometry=[(f.positions, f.orientations) for f in frames])


def eps_on_simulated(
    distance_fn: DistanceFn,
    frames: Sequence[Frame],
    candidates: Sequence[float] = GATE_EPS_GRID,
    tolerance: float = TOLERANCE_ALL,
    method: Method = "dbscan",
) -> tuple[float, np.ndarray]:
    """Label-free eps: best F1 (at ``tolerance``) on simulated frames.

    Returns ``(eps, f1 per candidate)``.
    """
    cands = np.asarray(candidates, dtype=np.float64)
    f1 = sweep(_matrices(distance_fn, frames), list(frames), cands, tolerance, method)
    return pick_threshold(cands, f1), f1


def choose_fformation(
    distance_fn: DistanceFn,
    frames: Sequence[Frame],
    candidates: Sequence[float] = GATE_EPS_GRID,
    fractions: Sequence[float] | None = None,
) -> tuple[float, float, np.ndarray]:
    """The F-formation detector's two parameters, label-free: ``(fraction, threshold, f1)``,
    the o-space fraction and merge threshold with the best F1 (T=1) on simulated
    ``frames``; ``f1`` has shape ``(fractions, candidates)``. Ties go to the smaller
    fraction, then to :func:`~mgpi_agent.groups.detector.pick_threshold`."""
    fractions = fformation.OSPACE_FRACTIONS if fractions is None else tuple(fractions)
    cands = np.asarray(candidates, dtype=np.float64)
    matrices = _matrices(distance_fn, frames)
    truth = [f.truth for f in frames]

    def f1_of(fraction: float, threshold: float) -> float:
        detected = [labels_to_groups(fformation.fformation_cluster(d, f.positions, f.orientations, threshold,
                                                                   fraction), f.person_ids)
                    for d, f in zip(matrices, frames, strict=True)]
        return score_frames(detected, truth, TOLERANCE_ALL).f1

    f1 = np.array([[f1_of(r, t) for t in cands] for r in fractions])
    row = int(np.flatnonzero(np.isclose(f1.max(axis=1), f1.max(), rtol=0.0, atol=1e-12))[0])
    return float(fractions[row]), pick_threshold(cands, f1[row]), f1


GCFF_STRIDES_CM = (20, 30, 40, 50, 60, 70, 80, 100)
"""GCFF strides (centimetres) the label-free choice compares (:func:`choose_gcff`)."""

GCFF_MDLS_CM2 = (2500, 5000, 7500, 10000, 15000, 20000, 30000, 45000)
"""GCFF group costs (square centimetres) the label-free choice compares."""


def choose_gcff(
    frames: Sequence[Frame],
    strides: Sequence[float] = GCFF_STRIDES_CM,
    mdls: Sequence[float] = GCFF_MDLS_CM2,
    units_per_metre: float = 100.0,
) -> tuple[float, float, np.ndarray]:
    """GCFF's setting chosen label-free: ``(stride, mdl, f1)``, the pair with the best F1
    (T=1) on simulated ``frames`` (positions in metres; GCFF run in ``units_per_metre``);
    ``f1`` has shape ``(strides, mdls)``; ties go to the first in the grids' order."""
    from mgpi_agent.groups.gcff import gcff_labels

    truth = [f.truth for f in frames]

    def f1_of(stride: float, mdl: float) -> float:
        detected = [labels_to_groups(gcff_labels(f.positions * units_per_metre, f.orientations, stride, mdl),
                                     f.person_ids) for f in frames]
        return score_frames(detected, truth, TOLERANCE_ALL).f1

    f1 = np.array([[f1_of(s, m) for m in mdls] for s in strides])
    row, col = np.unravel_index(int(np.argmax(f1)), f1.shape)
    return float(strides[row]), float(mdls[col]), f1


def choose_adaptive(
    distance_fn: DistanceFn,
    frames: Sequence[Frame],
    candidates: Sequence[float] = GATE_EPS_GRID,
    lowers: Sequence[float] = ADAPTIVE_LOWERS,
    guards: Sequence[float] = ADAPTIVE_GUARDS,
) -> tuple[float, float, float, np.ndarray]:
    """The adaptive cut's three parameters, label-free: ``(lower, guard, threshold, f1)``,
    the best F1 (T=1) on simulated ``frames`` over every combination; ``f1`` has shape
    ``(lowers, guards, candidates)``. Ties go to the first ``(lower, guard)`` in the given
    order, then to :func:`~mgpi_agent.groups.detector.pick_threshold`.

    Each frame's dendrogram cuts and their silhouettes are computed once; each combination
    then picks among them exactly as :func:`~mgpi_agent.groups.detector.cluster` does
    (``tests/test_group_adaptive.py`` checks the two agree).
    """
    cands = np.asarray(candidates, dtype=np.float64)
    tables = []
    for f in frames:
        d = distance_fn(f.positions, f.orientations)
        if d.shape[0] < 2:
            tables.append(None)
            continue
        cuts, labels = adaptive_cuts(d, 0.0, np.inf)
        tables.append((cuts, labels, silhouettes(d, labels)))
    truth = [f.truth for f in frames]

    def f1_of(lower: float, guard: float, upper: float) -> float:
        detected = []
        for f, table in zip(frames, tables, strict=True):
            if table is None:
                detected.append(labels_to_groups(np.zeros(len(f.person_ids), dtype=np.int64), f.person_ids))
                continue
            cuts, labels, scores = table
            first = int(np.searchsorted(cuts, min(lower, upper), side="right")) - 1
            last = int(np.searchsorted(cuts, upper, side="right"))
            best = first + pick_adaptive_cut(scores[first:last], guard) if last - first > 1 else first
            detected.append(labels_to_groups(labels[best], f.person_ids))
        return score_frames(detected, truth, TOLERANCE_ALL).f1

    f1 = np.array([[[f1_of(lo, g, t) for t in cands] for g in guards] for lo in lowers])
    best = f1.max(axis=2)
    row, col = np.argwhere(np.isclose(best, f1.max(), rtol=0.0, atol=1e-12))[0]
    return float(lowers[row]), float(guards[col]), pick_threshold(cands, f1[row, col]), f1


def _curves(
    distance_fn: DistanceFn,
    real: dict[str, list[Frame]],
    candidates: np.ndarray,
    tolerance: float,
    matrices: dict[str, list[np.ndarray]] | None,
    method: Method,
) -> dict[str, np.ndarray]:
    """Per data set, F1 of each candidate on its frames."""
    if matrices is None:
        matrices = {n: _matrices(distance_fn, fr) for n, fr in real.items()}
    return {n: sweep(matrices[n], real[n], candidates, tolerance, method) for n in real}


def eps_cross_validated(
    distance_fn: DistanceFn,
    real: dict[str, list[Frame]],
    candidates: Sequence[float] = GATE_EPS_GRID,
    tolerance: float = TOLERANCE_ALL,
    matrices: dict[str, list[np.ndarray]] | None = None,
    method: Method = "dbscan",
) -> dict[str, float]:
    """Per data set, the eps with the best mean F1 on the other data sets."""
    cands = np.asarray(candidates, dtype=np.float64)
    if len(real) < 2:
        raise ValueError("cross-validated eps needs at least two data sets")
    curves = _curves(distance_fn, real, cands, tolerance, matrices, method)
    return {held: pick_threshold(cands, np.mean([c for n, c in curves.items() if n != held], axis=0))
            for held in real}


def eps_best_on_scored(
    distance_fn: DistanceFn,
    real: dict[str, list[Frame]],
    candidates: Sequence[float] = GATE_EPS_GRID,
    tolerance: float = TOLERANCE_ALL,
    matrices: dict[str, list[np.ndarray]] | None = None,
    method: Method = "dbscan",
) -> float:
    """UPPER BOUND ONLY: the one eps with the best mean F1 on the scored frames themselves."""
    cands = np.asarray(candidates, dtype=np.float64)
    curves = _curves(distance_fn, real, cands, tolerance, matrices, method)
    return pick_threshold(cands, np.mean(list(curves.values()), axis=0))


def eps_best_per_set(
    distance_fn: DistanceFn,
    real: dict[str, list[Frame]],
    candidates: Sequence[float] = GATE_EPS_GRID,
    tolerance: float = TOLERANCE_ALL,
    matrices: dict[str, list[np.ndarray]] | None = None,
    method: Method = "dbscan",
) -> dict[str, float]:
    """UPPER BOUND ONLY, the paper's protocol (the authors' ``test_group.py``): per data
    set, the eps with the best F1 on that set's scored frames."""
    cands = np.asarray(candidates, dtype=np.float64)
    curves = _curves(distance_fn, real, cands, tolerance, matrices, method)
    return {n: pick_threshold(cands, c) for n, c in curves.items()}


@dataclass
class RealScores:
    """Scores on the real data sets at both tolerances.

    ``scores[tolerance_key][data set or "mean"]`` is a :class:`GroupScores`;
    ``eps`` the radius used per data set.
    """

    scores: dict[str, dict[str, GroupScores]]
    eps: dict[str, float]
    seconds_per_frame: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    def f1(self, dataset: str, tolerance: str = "T=1") -> float:
        return self.scores[tolerance][dataset].f1

    def to_dict(self) -> dict[str, Any]:
        return {
            "eps": self.eps,
            "seconds_per_frame": self.seconds_per_frame,
            "scores": {
                t: {n: {"precision": s.precision, "recall": s.recall, "f1": s.f1, "n_frames": s.n_frames}
                    for n, s in per.items()}
                for t, per in self.scores.items()
            },
            **self.extra,
        }


def score_real(
    distance_fn: DistanceFn,
    real: dict[str, list[Frame]],
    eps: float | dict[str, float],
    matrices: dict[str, list[np.ndarray]] | None = None,
    method: Method = "dbscan",
    options: dict[str, float] | None = None,
) -> RealScores:
    """P/R/F1 per data set and mean of data sets, at T=1 and T=2/3.

    Args:
        distance_fn: the detector's distances.
        real: data set -> frames (:func:`load_real_frames`).
        eps: one radius, or one per data set.
        matrices: precomputed distance matrices (else computed and timed here).
        method: the clustering (:func:`~mgpi_agent.groups.detector.cluster`).
        options: more keywords of :func:`~mgpi_agent.groups.detector.cluster` (the
            adaptive cut's ``lower`` and ``guard``).
    """
    eps_per = {n: float(eps[n] if isinstance(eps, dict) else eps) for n in real}
    seconds = 0.0
    if matrices is None:
        matrices, seconds = recording_matrices(distance_fn, real)
    detected = {n: _detected(matrices[n], real[n], eps_per[n], method, options) for n in real}
    scores: dict[str, dict[str, GroupScores]] = {}
    for key, tol in TOLERANCES.items():
        per = {n: score_frames(detected[n], [f.truth for f in real[n]], tol) for n in real}
        values = np.array([[s.precision, s.recall, s.f1] for s in per.values()])
        p, r, f = (float(v) for v in values.mean(axis=0))
        per["mean"] = GroupScores(p, r, f, sum(s.n_frames for s in per.values()))
        scores[key] = per
    return RealScores(scores, eps_per, seconds)


# --------------------------------------------------------------------------- over time


@dataclass
class OverTime:
    """F1 per step over dynamic episodes, per detector.

    ``f1[name]`` is ``(T+1,)``: at step ``t``, P and R averaged over the episodes'
    frames ``t`` and F1 from them (the metric's convention, per step).
    """

    steps: np.ndarray
    f1: dict[str, np.ndarray]
    eps: dict[str, float]
    n_episodes: int

    def summary(self) -> dict[str, dict[str, float]]:
        return {n: {"mean": float(v.mean()), "first": float(v[0]), "last_100": float(v[-100:].mean())}
                for n, v in self.f1.items()}

    def to_dict(self) -> dict[str, Any]:
        return {"steps": self.steps.tolist(), "eps": self.eps, "n_episodes": self.n_episodes,
                "f1": {n: v.round(4).tolist() for n, v in self.f1.items()}, "summary": self.summary()}


def f1_over_time(
    episodes: Sequence[dict[str, np.ndarray]],
    detectors: dict[str, tuple[DistanceFn, float]],
    tolerance: float = TOLERANCE_ALL,
    stride: int = 1,
) -> OverTime:
    """F1 at every ``stride``-th step of the episodes, for each ``name -> (distances, eps)``."""
    if not episodes:
        raise ValueError("f1_over_time needs at least one episode")
    n_steps = min(e["positions"].shape[0] for e in episodes)
    steps = np.arange(0, n_steps, stride)
    f1 = {}
    for name, (distance_fn, eps) in detectors.items():
        values = np.empty(steps.shape[0])
        for k, t in enumerate(steps):
            frames = [episode_frames(e, n_steps, start=int(t))[0] for e in episodes]
            det = _detected(_matrices(distance_fn, frames), frames, eps)
            values[k] = score_frames(det, [f.truth for f in frames], tolerance).f1
        f1[name] = values
    return OverTime(steps, f1, {n: float(e) for n, (_, e) in detectors.items()}, len(episodes))


def plot_over_time(over_time: OverTime, path: str | os.PathLike[str], title: str = "") -> Path:
    """Save F1 vs step as a PNG (matplotlib, Agg backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.5), dpi=120)
    for name, values in over_time.f1.items():
        ax.plot(over_time.steps, values, label=f"{name} (eps={over_time.eps[name]:g}, mean {values.mean():.3f})")
    ax.set_xlabel("step")
    ax.set_ylabel("F1 (T=1)")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(title or f"Group identification over time, {over_time.n_episodes} dynamic episodes")
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as temporary:
        fig.savefig(temporary)
    plt.close(fig)
    return path
