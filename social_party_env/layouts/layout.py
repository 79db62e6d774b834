"""The initial arrangement of people in a scene."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Layout:
    """People standing in a room at the start of an episode.

    Attributes:
        positions: ``(n, 2)`` float64, metres.
        orientations: ``(n,)`` float64, radians (body/head orientation, 0 = +x,
            counter-clockwise).
        group_ids: ``(n,)`` int64 ground-truth conversational group of each
            person; a singleton has a group id no one else has. Ids are
            relabelled to ``0..n_groups-1`` in order of first appearance.
        source: name of the layout source (``"procedural"``, ``"synthetic"``, ...).
        index: index of the layout within its source (frame number for data sets).
        person_ids: ``(n,)`` ids of the people in the original data (or ``0..n-1``).
    """

    positions: np.ndarray
    orientations: np.ndarray
    group_ids: np.ndarray
    source: str = "custom"
    index: int = 0
    person_ids: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        positions = np.asarray(self.positions, dtype=np.float64)
        orientations = np.asarray(self.orientations, dtype=np.float64).reshape(-1)
        group_ids = np.asarray(self.group_ids).reshape(-1)
        where = f"layout {self.source}[{self.index}]"
        if positions.ndim != 2 or positions.shape[1] != 2:
            raise ValueError(f"{where}: positions must have shape (n, 2), got {positions.shape}")
        n = positions.shape[0]
        if n < 1:
            raise ValueError(f"{where}: a layout needs at least one person")
        if orientations.shape != (n,) or group_ids.shape != (n,):
            raise ValueError(
                f"{where}: positions ({n} people), orientations {orientations.shape} and "
                f"group_ids {group_ids.shape} must have the same length"
            )
        if not (np.isfinite(positions).all() and np.isfinite(orientations).all()):
            raise ValueError(f"{where}: positions and orientations must be finite (no NaN/inf)")
        # relabel to 0..k-1 in order of first appearance, so that ids are stable and small
        _, first_index, inverse = np.unique(group_ids, return_index=True, return_inverse=True)
        relabelled = np.argsort(np.argsort(first_index))[inverse.reshape(-1)].astype(np.int64)
        person_ids = (
            np.arange(n, dtype=np.int64)
            if self.person_ids is None
            else np.asarray(self.person_ids, dtype=np.int64).reshape(-1)
        )
        if person_ids.shape != (n,):
            raise ValueError(f"{where}: person_ids must have length {n}")
        object.__setattr__(self, "positions", positions)
        object.__setattr__(self, "orientations", orientations)
        object.__setattr__(self, "group_ids", relabelled)
        object.__setattr__(self, "person_ids", person_ids)

    @property
    def n_agents(self) -> int:
        return int(self.positions.shape[0])

    @property
    def gazes(self) -> np.ndarray:
        """``(n, 2)`` unit gaze vectors from the orientations."""
        return np.stack([np.cos(self.orientations), np.sin(self.orientations)], axis=1)

    def groups(self, min_size: int = 1) -> list[list[int]]:
        """Members (row indices) of each group with at least ``min_size`` people."""
        out = [np.flatnonzero(self.group_ids == g).tolist() for g in np.unique(self.group_ids)]
        return [g for g in out if len(g) >= min_size]
