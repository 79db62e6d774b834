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
            person: whole numbers (or names); a singleton has a group id no one else has,
            and a negative id (``-1``, the common "in no group") makes its person a group
            of one. Ids are relabelled to ``0..n_groups-1`` in order of first appearance.
        source: name of the layout source (``"procedural"``, ``"synthetic"``, ...).
        index: index of the layout within its source (frame number for data sets).
        person_ids: ``(n,)`` distinct whole-number ids of the people in the original data
            (or ``0..n-1``).

    The arrays are the layout's own copies, read-only: a layout never changes after it is
    built, whatever happens to the arrays it was built from.
    """

    positions: np.ndarray
    orientations: np.ndarray
    group_ids: np.ndarray
    source: str = "custom"
    index: int = 0
    person_ids: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        where = f"layout {self.source}[{self.index}]"
        # copies: a layout must not change when the caller reuses its buffers
        positions = np.array(self.positions, dtype=np.float64)
        orientations = np.array(self.orientations, dtype=np.float64).reshape(-1)
        group_ids = np.array(self.group_ids).reshape(-1)
        if group_ids.dtype.kind in "USO":  # names ("A", "B"): relabelled as they are
            group_ids = np.unique(group_ids.astype(str), return_inverse=True)[1].reshape(-1)
        else:
            group_ids = _whole_numbers(group_ids, "group_ids", where)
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
        # "in no group" (a negative id): each such person gets an id of its own, above the rest
        alone = group_ids < 0  # never for names, relabelled from 0
        group_ids[alone] = group_ids.max(initial=0) + 1 + np.arange(int(alone.sum()))
        # relabel to 0..k-1 in order of first appearance, so that ids are stable and small
        _, first_index, inverse = np.unique(group_ids, return_index=True, return_inverse=True)
        relabelled = np.argsort(np.argsort(first_index))[inverse.reshape(-1)].astype(np.int64)
        person_ids = (
            np.arange(n, dtype=np.int64)
            if self.person_ids is None
            else _whole_numbers(self.person_ids, "person_ids", where)
        )
        if person_ids.shape != (n,):
            raise ValueError(f"{where}: person_ids must have length {n}, got {person_ids.shape[0]}")
        values, counts = np.unique(person_ids, return_counts=True)
        if (counts > 1).any():
            raise ValueError(f"{where}: person_ids must be distinct; repeated: {values[counts > 1].tolist()[:5]}")
        for name, array in (("positions", positions), ("orientations", orientations),
                            ("group_ids", relabelled), ("person_ids", person_ids)):
            array.flags.writeable = False
            object.__setattr__(self, name, array)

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


def _whole_numbers(values: object, name: str, where: str) -> np.ndarray:
    """``values`` as a flat int64 copy; NaN, inf and fractions are refused (a float id 1.7
    would otherwise be cut to 1, and NaN ids would all become one group)."""
    array = np.array(values).reshape(-1)
    if array.dtype.kind in "iu":
        return array.astype(np.int64)
    if array.dtype.kind != "f":  # bools, strings, objects
        raise TypeError(f"{where}: {name} must be whole numbers, got dtype {array.dtype}")
    bad = ~np.isfinite(array) | (array != np.round(array))
    if bad.any():
        raise ValueError(f"{where}: {name} must be whole numbers; got {array[bad][:5].tolist()} "
                         f"at rows {np.flatnonzero(bad)[:5].tolist()} (mark a person in no group with -1)")
    return array.astype(np.int64)
