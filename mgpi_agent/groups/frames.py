"""Annotated frames to score a group detector on: the public sets, or a user's own folder.

A :class:`Frame` is one scene (positions in metres, orientations in radians, the person
ids the groups are written with) and its true groups. Two folder formats are read:

* **MATLAB** (the public data sets' format, :mod:`social_party_env.layouts.datasets`):
  ``features.mat`` + ``groundtruth.mat``, or a folder of such sequence folders (pooled in
  sorted order).
* **plain text**: ``people.csv`` with the header ``frame,id,x,y,orientation`` (one row per
  person and frame; instead of ``orientation`` the columns ``head`` and ``body`` may be
  given, read as ``--orientation`` says) and ``groups.csv`` with the header
  ``frame,group,id`` (one row per member of an annotated group). :func:`mat_to_csv`
  writes a ``.mat`` folder in this format.

Conventions (GCFF's, under which its published detections score their published
numbers): every annotated frame is scored, also one with no one or one person tracked;
the truth is the annotation **verbatim**, ids with no position included (such a group
can never be found exactly); people in no annotated group are singletons, which the
metric ignores. ``scale`` is the data's units per metre (``metres = value / scale``):
1 for metres, 100 for centimetres.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from social_party_env._io import write_text

__all__ = [
    "GROUPS_CSV",
    "PEOPLE_CSV",
    "Frame",
    "load_annotated",
    "load_public_frames",
    "mat_to_csv",
    "read_csv_folder",
    "read_mat_folder",
    "read_recording",
]

PEOPLE_CSV = "people.csv"
GROUPS_CSV = "groups.csv"
ORIENTATIONS = ("head", "body")


#: Median distances from a person to their nearest neighbour, metres, outside of which a
#: recording is unlikely to be in the units it was read in (people in real recordings
#: stand 0.3 to 2 m from their nearest neighbour; the public sets: 0.6 to 1.3 m).
PLAUSIBLE_NEAREST_NEIGHBOUR_M = (0.15, 5.0)


def median_nearest_neighbour(positions: np.ndarray) -> float:
    """The median distance from a person to their nearest neighbour, in the positions'
    units: how far apart people stand (1.0 for fewer than two people)."""
    if positions.shape[0] < 2:
        return 1.0
    diff = positions[:, None, :] - positions[None, :, :]
    distance = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
    np.fill_diagonal(distance, np.inf)
    return float(np.median(distance.min(axis=1)))


def implausible_spacing(frames: Sequence[Frame]) -> float | None:
    """The frames' median nearest-neighbour distance (in the units they hold) when it is
    implausible for people in metres (outside :data:`PLAUSIBLE_NEAREST_NEIGHBOUR_M`), else
    ``None`` (also when no frame has two people)."""
    spacings = [median_nearest_neighbour(f.positions) for f in frames if len(f.positions) >= 2]
    if not spacings:
        return None
    spacing = float(np.median(spacings))
    low, high = PLAUSIBLE_NEAREST_NEIGHBOUR_M
    return None if low <= spacing <= high else spacing


def suggested_scale(spacing: float, scale: float = 1.0) -> float:
    """The power of ten of units per metre that puts a median spacing (read at ``scale``)
    near a typical conversational 0.8 m."""
    suggested = scale * spacing / 0.8
    return float(10.0 ** round(np.log10(suggested))) if suggested > 0 else scale


def units_warning(frames: Sequence[Frame], scale: float, where: str) -> str | None:
    """A message when ``frames`` (read at ``scale`` units per metre) look like another
    unit: their people's median nearest-neighbour distance is implausible in metres."""
    spacing = implausible_spacing(frames)
    if spacing is None:
        return None
    low, high = PLAUSIBLE_NEAREST_NEIGHBOUR_M
    return (f"{where}: people stand a median {spacing:.3g} m from their nearest neighbour at "
            f"--scale {scale:g} (plausible: {low} to {high} m); if the files are not in the units "
            f"you meant, pass --scale UNITS_PER_METRE (this spacing suggests --scale "
            f"{suggested_scale(spacing, scale):g})")


@dataclass(frozen=True)
class Frame:
    """One scene to detect groups in, with its true groups.

    Attributes:
        positions: ``(N, 2)`` metres.
        orientations: ``(N,)`` radians.
        person_ids: ``(N,)`` ids the groups are written with.
        truth: true groups, lists of person ids (singletons may be listed or not).
        sequence: the recording the frame belongs to (a ``.mat`` sequence folder;
            ``""`` for one recording): frames of two sequences are never read as neighbours
            in time (:mod:`~mgpi_agent.groups.temporal`).
    """

    positions: np.ndarray
    orientations: np.ndarray
    person_ids: np.ndarray
    truth: list[list]
    sequence: str = ""


# --------------------------------------------------------------------------- MATLAB


def _check_scale(scale: float) -> float:
    value = float(scale)
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"scale (units per metre) must be a positive number, got {scale!r}")
    return value


def _frames_of_source(source: object, scale: float) -> list[Frame]:
    """Every annotated frame of a :class:`~social_party_env.layouts.DatasetLayouts`."""
    return [
        Frame(fr.raw[:, :2] / scale, fr.raw[:, 2].copy(), fr.person_ids.copy(),
              [list(g) for g in fr.groups], str(fr.folder))
        for fr in source.all_frames  # type: ignore[attr-defined]
    ]


def read_mat_folder(
    path: str | os.PathLike[str], scale: float = 1.0, orientation: str | None = None
) -> tuple[list[Frame], str]:
    """Frames of a ``.mat`` folder and a note on frames that are no layouts (or ``""``)."""
    from social_party_env.layouts import DatasetLayouts

    source = DatasetLayouts(Path(path), scale=_check_scale(scale), orientation=orientation)
    return _frames_of_source(source, source.scale), source.describe_skipped()


def load_public_frames(
    data_dir: str | os.PathLike[str] | None, datasets: Sequence[str]
) -> dict[str, list[Frame]]:
    """The annotated frames of public data sets by name, in metres (their scales)."""
    from social_party_env.layouts import DatasetLayouts

    out = {}
    for name in datasets:
        source = DatasetLayouts(name, data_dir)
        out[name] = _frames_of_source(source, source.scale)
    return out


# --------------------------------------------------------------------------- plain text


def _read_rows(path: Path, required: Sequence[str]) -> list[tuple[int, dict[str, str]]]:
    """``(line number, row)`` of a CSV with a header; a UTF-8 BOM is accepted."""
    if not path.is_file():
        raise FileNotFoundError(f"{path}: file not found")
    text = path.read_text(encoding="utf-8-sig")
    reader = csv.DictReader(io.StringIO(text))
    fields = [f.strip() for f in (reader.fieldnames or [])]
    missing = [k for k in required if k not in fields]
    if missing:
        raise ValueError(f"{path}: the header must name {', '.join(required)} (missing {', '.join(missing)})")
    rows = []
    for row in reader:
        clean = {(k or "").strip(): (v or "").strip() for k, v in row.items()}
        if any(clean.values()):
            rows.append((reader.line_num, clean))
    return rows


def _orientation_column(fields: Sequence[str], orientation: str | None, path: Path) -> str:
    if orientation is not None and orientation not in ORIENTATIONS:
        raise ValueError(f"orientation must be 'head' or 'body', got {orientation!r}")
    if "orientation" in fields:
        return "orientation"
    present = [name for name in ORIENTATIONS if name in fields]
    # unasked, head where both are given; the one there is when only one is (a body-only recording)
    wanted = orientation or (present[0] if present else "head")
    if wanted in fields:
        return wanted
    raise ValueError(f"{path}: no 'orientation' column (nor a '{wanted}' one)")


def _people(path: Path, scale: float, orientation: str | None,
            untracked: list[tuple[str, str]]) -> dict[str, list[tuple[str, float, float, float]]]:
    """Tracked people per frame; ``(frame, id)`` of rows with no position or orientation
    are appended to ``untracked`` (people the tracker lost: not in that frame)."""
    rows = _read_rows(path, ("frame", "id", "x", "y"))
    column = _orientation_column(list(rows[0][1]) if rows else ["orientation"], orientation, path)
    frames: dict[str, list[tuple[str, float, float, float]]] = {}
    seen: set[tuple[str, str]] = set()
    for line, row in rows:
        where = f"{path}, line {line}"
        key, person = row["frame"], row["id"]
        if not key or not person:
            raise ValueError(f"{where}: frame and id must not be empty")
        if (key, person) in seen:
            raise ValueError(f"{where}: person {person!r} appears twice in frame {key!r}")
        seen.add((key, person))
        values = [_measured(row, name, where) for name in ("x", "y", column)]
        people = frames.setdefault(key, [])  # the frame exists even if nobody in it is tracked
        if None in values:
            untracked.append((key, person))
            continue
        x, y, theta = values
        people.append((person, x / scale, y / scale, theta))
    return frames


def _measured(row: dict[str, str], key: str, where: str) -> float | None:
    """A tracker's value: a finite number, or ``None`` where it wrote none (empty, NaN or
    inf, as for a person it lost); any other text is an error naming the line."""
    if row[key] == "":
        return None
    try:
        value = float(row[key])
    except ValueError:
        raise ValueError(f"{where}: {key} = {row[key]!r} is not a number") from None
    return value if np.isfinite(value) else None


def _groups(path: Path) -> dict[str, dict[str, list[str]]]:
    frames: dict[str, dict[str, list[str]]] = {}
    owner: dict[tuple[str, str], str] = {}
    for line, row in _read_rows(path, ("frame", "group", "id")):
        key, group, person = row["frame"], row["group"], row["id"]
        if not key or not group or not person:
            raise ValueError(f"{path}, line {line}: frame, group and id must not be empty")
        if owner.setdefault((key, person), group) != group:
            raise ValueError(f"{path}, line {line}: person {person!r} is in two groups of frame {key!r}")
        members = frames.setdefault(key, {}).setdefault(group, [])
        if person not in members:
            members.append(person)
    return frames


def _frame_order(keys: Sequence[str]) -> list[str]:
    """Numeric order when every frame key is a number, else order of first appearance."""
    try:
        return sorted(keys, key=float)
    except ValueError:
        return list(keys)


def read_csv_folder(
    path: str | os.PathLike[str], scale: float = 1.0, orientation: str | None = None
) -> list[Frame]:
    """Frames of a plain-text folder (``people.csv`` + ``groups.csv``, see the module doc).

    A frame named only in ``groups.csv`` is an annotated frame with no one tracked; its
    groups still count (GCFF's convention). A row whose x, y or orientation is empty, NaN or
    inf is a person the tracker lost: not in that frame (:func:`load_annotated` counts them).
    """
    return _read_csv(Path(path), scale, orientation, [])


def _read_csv(folder: Path, scale: float, orientation: str | None,
              untracked: list[tuple[str, str]]) -> list[Frame]:
    scale = _check_scale(scale)
    people = _people(folder / PEOPLE_CSV, scale, orientation, untracked)
    groups = _groups(folder / GROUPS_CSV)
    keys = _frame_order(list(dict.fromkeys([*people, *groups])))
    return [_frame(people.get(key, []), groups.get(key, {})) for key in keys]


def _frame(rows: list[tuple[str, float, float, float]], groups: dict[str, list[str]]) -> Frame:
    return Frame(
        np.array([[r[1], r[2]] for r in rows], dtype=np.float64).reshape(-1, 2),
        np.array([r[3] for r in rows], dtype=np.float64),
        np.array([r[0] for r in rows], dtype=object),
        [list(g) for g in groups.values()],
    )


def _untracked_note(untracked: list[tuple[str, str]]) -> str:
    return (f"{len(untracked)} rows in {len({k for k, _ in untracked})} frames have no position or orientation "
            f"(empty, NaN or inf; first: frame {untracked[0][0]!r}, id {untracked[0][1]!r}): read as people not "
            "tracked there") if untracked else ""


def read_recording(
    path: str | os.PathLike[str], scale: float = 1.0, orientation: str | None = None
) -> tuple[list[str], list[Frame], str]:
    """A recording to detect groups in: ``PATH/people.csv`` alone (no annotation needed;
    a ``groups.csv`` there is not read). Returns the frame names in time order (numeric
    when every name is a number, else as they first appear), the frames (empty truth), and
    a note on rows read as untracked (or ``""``)."""
    folder = Path(path).expanduser()
    if not (folder / PEOPLE_CSV).is_file():
        raise FileNotFoundError(f"{folder}: no {PEOPLE_CSV} (a recording is a folder with {PEOPLE_CSV}: "
                                "frame,id,x,y,orientation)")
    untracked: list[tuple[str, str]] = []
    people = _people(folder / PEOPLE_CSV, _check_scale(scale), orientation, untracked)
    keys = _frame_order(list(people))
    note = _untracked_note(untracked)
    return keys, [_frame(people[key], {}) for key in keys], f"{folder.name}: {note}" if note else ""


def mat_to_csv(
    path: str | os.PathLike[str], out: str | os.PathLike[str], orientation: str | None = None
) -> tuple[Path, Path]:
    """Write a ``.mat`` folder as ``out/people.csv`` + ``out/groups.csv`` (its own units).

    Frames are numbered ``0..`` in pooled order (sequences in sorted order). Returns the
    two paths.
    """
    frames, _ = read_mat_folder(path, 1.0, orientation)
    people, groups = io.StringIO(), io.StringIO()
    people_writer, groups_writer = csv.writer(people), csv.writer(groups)
    people_writer.writerow(["frame", "id", "x", "y", "orientation"])
    groups_writer.writerow(["frame", "group", "id"])
    for k, frame in enumerate(frames):
        for pid, (x, y), theta in zip(frame.person_ids, frame.positions, frame.orientations, strict=True):
            people_writer.writerow([k, pid, repr(float(x)), repr(float(y)), repr(float(theta))])
        for g, members in enumerate(frame.truth):
            for pid in members:
                groups_writer.writerow([k, g, pid])
    out = Path(out)
    write_text(out / PEOPLE_CSV, people.getvalue())
    write_text(out / GROUPS_CSV, groups.getvalue())
    return out / PEOPLE_CSV, out / GROUPS_CSV


def load_annotated(
    path: str | os.PathLike[str], scale: float = 1.0, orientation: str | None = None
) -> tuple[list[Frame], str]:
    """Frames of a user's annotated folder, plain text or ``.mat``, and a note (or ``""``).

    Raises:
        FileNotFoundError: no such folder, or it holds neither format.
        ValueError: a malformed file (the message names file and line or frame).
    """
    folder = Path(path).expanduser()
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: not a folder (expected {PEOPLE_CSV} + {GROUPS_CSV}, "
                                "or features.mat + groundtruth.mat)")
    if (folder / PEOPLE_CSV).is_file() or (folder / GROUPS_CSV).is_file():
        untracked: list[tuple[str, str]] = []
        frames = _read_csv(folder, scale, orientation, untracked)
        small = sum(f.positions.shape[0] < 2 for f in frames)
        parts = [f"{small} of {len(frames)} frames have fewer than 2 people"] if small else []
        if untracked:
            parts.append(_untracked_note(untracked))
        return frames, f"{folder.name}: " + "; ".join(parts) if parts else ""
    return read_mat_folder(folder, scale, orientation)
