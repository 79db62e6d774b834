"""Annotated frames to score a group detector on: the public sets, or a user's own folder.

A :class:`Frame` is one scene (positions in metres, orientations in radians, the person
ids the groups are written with) and its true groups. Two folder formats are read:

* **MATLAB** (the public data sets' format, :mod:`social_party_env.layouts.datasets`):
  ``features.mat`` + ``groundtruth.mat``, or a folder of such sequence folders (pooled in
  sorted order).
* **plain text**: ``people.csv`` with the header ``frame,id,x,y,orientation`` (one row per
  person and frame; instead of ``orientation`` the columns ``head`` and ``body`` may be
  given, read as ``--orientation`` says; an optional ``sequence`` column names the
  recording each frame belongs to, when several are pooled) and ``groups.csv`` with the header
  ``frame,group,id`` (one row per member of an annotated group; the frames it names are the
  annotated ones; a person alone may be listed as a group of one, and ``frame,,`` annotates a
  frame with nobody in it).
  :func:`mat_to_csv` writes a ``.mat`` folder in this format.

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
import re
from collections.abc import Sequence
from dataclasses import dataclass
from decimal import Decimal, InvalidOperation
from pathlib import Path
from typing import Any

import numpy as np

from mgpi_agent.groups.gcff import SETTINGS_FILE
from social_party_env._io import write_text
from social_party_env.layouts import units
from social_party_env.layouts.datasets import FEATURES_FILE, GROUNDTRUTH_FILE
from social_party_env.layouts.units import (  # noqa: F401  (re-exported: the units of a user's recordings)
    PLAUSIBLE_SPACING_M,
    SPACING_QUANTILE,
    TYPICAL_SPACING_M,
    guessed_scale,
    is_power_of_ten,
    nearest_distances,
    spacing_scale,
    suggested_scale,
)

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
#: A ``.mat`` recording's files (GCFF's format; ``settings_gc.mat`` holds its settings).
MAT_FILES = (FEATURES_FILE, GROUNDTRUTH_FILE, SETTINGS_FILE)
ORIENTATIONS = ("head", "body")


def median_nearest_neighbour(positions: np.ndarray) -> float:
    """The median distance from a person to their nearest neighbour, in the positions'
    units: how far apart people stand (1.0 for fewer than two people)."""
    if positions.shape[0] < 2:
        return 1.0
    return float(np.median(nearest_distances(positions)))


def typical_spacing(frames: Sequence[Frame]) -> float | None:
    """How far conversation partners stand apart in ``frames``, in their units
    (:func:`social_party_env.layouts.units.typical_spacing` of their positions)."""
    return units.typical_spacing(f.positions for f in frames)


def implausible_spacing(frames: Sequence[Frame]) -> float | None:
    """The frames' :func:`typical_spacing` (in the units they hold) when it is implausible for
    people in metres (outside :data:`PLAUSIBLE_SPACING_M`), else ``None`` (also when no frame
    has two people)."""
    spacing = typical_spacing(frames)
    if spacing is None:
        return None
    low, high = PLAUSIBLE_SPACING_M
    return None if low <= spacing <= high else spacing


def units_warning(frames: Sequence[Frame], scale: float, where: str) -> str | None:
    """A message when ``frames`` (read at ``scale`` units per metre) look like another
    unit: their people's typical spacing is implausible in metres."""
    spacing = implausible_spacing(frames)
    if spacing is None:
        return None
    low, high = PLAUSIBLE_SPACING_M
    return (f"{where}: conversation partners stand about {spacing:.3g} m apart at --scale {scale:g} "
            f"(the {SPACING_QUANTILE:.0%} quantile of the nearest-neighbour distances; plausible: {low} to "
            f"{high} m); if the files are not in the units you meant, pass --scale UNITS_PER_METRE "
            f"({_scale_hint(spacing, scale)})")


#: Sequences of one folder whose guessed scales differ by more than this factor look like
#: different units (100 against 1 000: centimetres and millimetres) and are refused; within it
#: (one camera's pixels, guessed a little apart) the pooled frames' guess reads them all.
SAME_UNITS_RATIO = 2.0


def one_units_guess(frames: Sequence[Frame], where: str) -> float:
    """The units per metre ``frames`` suggest (:func:`guessed_units`), refusing sequences
    whose own guesses look like different units (one scale must read them all)."""
    sequences: dict[str, list[Frame]] = {}
    for frame in frames:
        sequences.setdefault(frame.sequence, []).append(frame)
    guesses = {name: guessed_units(part) for name, part in sequences.items()}
    if max(guesses.values(), default=1.0) > SAME_UNITS_RATIO * min(guesses.values(), default=1.0):
        listed = ", ".join(f"{Path(name).name or name!r}: {value:g}" for name, value in guesses.items())
        raise ValueError(f"{where}: its sequences look like different units (units per metre guessed from "
                         f"how far people stand apart: {listed}); convert them to one unit, or score each "
                         "sequence folder with its own --scale")
    # one camera's sequences guess a little apart in pixels: their pooled frames decide
    return guessed_units(frames) if len(set(guesses.values())) > 1 else next(iter(guesses.values()), 1.0)


#: People-frames with a neighbour needed before a spacing that no power of ten makes plausible
#: is read as a unit of its own (pixels): a scene of a few people standing far apart is more
#: likely a scene in metres of people far apart.
MIN_SPACING_EVIDENCE = 20


def guessed_units(frames: Sequence[Frame]) -> float:
    """The units per metre a recording's spacing suggests: 1 when it is plausible in metres,
    else :func:`guessed_scale` (a power of ten that makes it plausible, or, with enough
    people to read it from, the scale that puts it at a conversation's spacing)."""
    spacing = implausible_spacing(frames)
    if spacing is None:
        return 1.0
    evidence = sum(len(f.positions) for f in frames if len(f.positions) >= 2)
    return guessed_scale(spacing) if evidence >= MIN_SPACING_EVIDENCE else suggested_scale(spacing)


#: Frames whose people stand this many times farther apart than in other frames of the same
#: recording (the :data:`MIXED_UNITS_QUANTILES` of the frames' median spacings) are in other units.
MIXED_UNITS_RATIO = 20.0
#: Low enough that a few frames in other units among hundreds (one sequence in metres among
#: centimetres) are seen, high enough that a frame or two of people far apart are not.
MIXED_UNITS_QUANTILES = (0.02, 0.98)


def mixed_units_note(frames: Sequence[Frame]) -> str:
    """A note when some frames of one recording look like another unit than the others (the
    frames' median nearest-neighbour distances spread by over :data:`MIXED_UNITS_RATIO`), else ``""``."""
    spacings = np.array([median_nearest_neighbour(f.positions) for f in frames if len(f.positions) >= 3])
    if spacings.size < 2:
        return ""
    low, high = np.quantile(spacings, MIXED_UNITS_QUANTILES)
    if low <= 0 or high / low <= MIXED_UNITS_RATIO:
        return ""
    far = int((spacings > np.sqrt(low * high)).sum())
    return (f"people stand {high / low:.0f} times farther apart in some frames than in others ({far} of "
            f"{spacings.size} frames): are some frames in other units (centimetres among metres)? One scale "
            "reads them all: convert them to one unit")


def degrees_note(orientations: Sequence[np.ndarray]) -> str:
    """A note when orientations look like degrees (a quarter of them beyond one turn in
    radians, 2 pi), else ``""``: radians may be unwrapped, but rarely by whole turns."""
    values = np.abs(np.concatenate([np.ravel(o) for o in orientations])) if len(orientations) else np.zeros(0)
    values = values[np.isfinite(values)]
    if values.size == 0 or np.mean(values > 2 * np.pi + 1e-6) < 0.25:
        return ""
    return (f"orientations reach {values.max():.4g} (a quarter or more beyond 2 pi): these look like degrees, "
            "but orientations are read in radians; pass --degrees to convert them")


def _scale_hint(spacing: float, scale: float) -> str:
    if not spacing > 0:
        return "they stand on one another, so their spacing suggests no scale"
    suggested = guessed_scale(spacing, scale)
    if is_power_of_ten(suggested):
        return f"this spacing suggests --scale {suggested:g}"
    return (f"no power of ten of metres fits; this spacing suggests --scale {suggested:g}, where they stand "
            f"{TYPICAL_SPACING_M} m apart (pixels?); feet are --scale 3.28084, inches --scale 39.3701")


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


def check_scale(scale: float) -> float:
    """``scale`` (units per metre) as a float, or a ``ValueError`` unless it is finite and > 0."""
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

    # the commands choose the units themselves (one_units_guess), and say what they chose
    source = DatasetLayouts(Path(path), scale=check_scale(scale), orientation=orientation, check_units=False)
    frames = _frames_of_source(source, source.scale)
    skipped, absent = source.describe_skipped(), _absent_ids_note(frames)  # the first names the folder
    if not absent:
        return frames, skipped
    return frames, f"{skipped}; {absent}" if skipped else f"{_folder_name(Path(path))}: {absent}"


def _absent_ids_note(frames: Sequence[Frame]) -> str:
    """How many annotated ids have no tracked row in their frame (kept in the truth, as the
    plain-text reader says too), or ``""``."""
    tracked = [set(frame.person_ids.tolist()) for frame in frames]  # once per frame, not once per id
    missing = [(k, pid) for k, frame in enumerate(frames) for group in frame.truth for pid in group
               if pid not in tracked[k]]
    if not missing:
        return ""
    return (f"{len(missing)} annotated ids have no tracked row in their frame (first: annotated frame {missing[0][0] + 1}, id "
            f"{missing[0][1]!r}): people the tracker missed, kept in the truth (GCFF's convention)")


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


def read_csv_rows(path: Path, required: Sequence[str]) -> list[tuple[int, dict[str, str]]]:
    """``(line number, row)`` of a CSV with a header (names matched case-blind; a UTF-8 BOM is
    accepted, and ``;`` or tab separators are recognised from the header line)."""
    if not path.is_file():
        raise FileNotFoundError(f"{path}: file not found")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as error:
        raise ValueError(f"{path}: not UTF-8 text ({error}): save it as UTF-8") from None
    header = next((line for line in text.splitlines() if line.strip()), "")
    delimiter = max(",;\t", key=header.count) if header else ","
    reader = csv.reader(io.StringIO(text), delimiter=delimiter)
    fields = [f.strip().lower() for f in next(reader, [])]
    repeated = sorted({f for f in fields if f and fields.count(f) > 1})
    if repeated:
        raise ValueError(f"{path}: the header names {', '.join(repeated)} more than once ({', '.join(fields)}): "
                         "keep one column of each name")
    missing = [k for k in required if k not in fields]
    if missing:
        raise ValueError(f"{path}: the header must name {', '.join(required)} (missing {', '.join(missing)}; "
                         f"found {fields or 'no header'})")
    rows = []
    for values in reader:
        if not any(v.strip() for v in values):
            continue
        if len(values) != len(fields):
            raise ValueError(f"{path}, line {reader.line_num}: {len(values)} values, but the header names "
                             f"{len(fields)} columns ({', '.join(fields)})")
        rows.append((reader.line_num, {k: v.strip() for k, v in zip(fields, values, strict=True)}))
    return rows


def orientation_column(fields: Sequence[str], orientation: str | None, path: Path) -> str:
    if orientation is not None and orientation not in ORIENTATIONS:
        raise ValueError(f"orientation must be 'head' or 'body', got {orientation!r}")
    if orientation is not None and orientation in fields:  # asked for and there: read it, whatever else is
        return orientation
    if "orientation" in fields:
        if orientation is not None:
            raise ValueError(f"{path}: --orientation {orientation} asks for a '{orientation}' column, but the file "
                             "has one 'orientation' column: leave --orientation out")
        return "orientation"
    present = [name for name in ORIENTATIONS if name in fields]
    # unasked, head where both are given; the one there is when only one is (a body-only recording)
    wanted = orientation or (present[0] if present else "head")
    if wanted in fields:
        return wanted
    raise ValueError(f"{path}: no 'orientation' column (nor a '{wanted}' one): the header must name x, y, "
                     "orientation (or head and body columns)")


def _people(path: Path, scale: float, orientation: str | None, untracked: list[tuple[str, str]],
            sequences: dict[str, str] | None = None) -> dict[str, list[tuple[str, float, float, float]]]:
    """Tracked people per frame; ``(frame, id)`` of rows with no position or orientation
    are appended to ``untracked`` (people the tracker lost: not in that frame). A frame
    written two ways (``1`` and ``1.0``) is one frame, under the name it first has. With an
    optional ``sequence`` column, each frame's sequence goes into ``sequences``."""
    rows = read_csv_rows(path, ("frame", "id", "x", "y"))
    column = orientation_column(list(rows[0][1]) if rows else ["orientation"], orientation, path)
    frames: dict[str, list[tuple[str, float, float, float]]] = {}
    names: dict[str, str] = {}  # a frame's key -> the name it is first written with
    seen: set[tuple[str, str]] = set()
    for line, row in rows:
        where = f"{path}, line {line}"
        key, person = row["frame"], row["id"]
        if not key or not person:
            raise ValueError(f"{where}: frame and id must not be empty")
        key = names.setdefault(_frame_key(key), key)
        if (key, person) in seen:
            raise ValueError(f"{where}: person {person!r} appears twice in frame {key!r}")
        seen.add((key, person))
        if sequences is not None and "sequence" in row:
            if sequences.setdefault(key, row["sequence"]) != row["sequence"]:
                raise ValueError(f"{where}: frame {key!r} is in sequence {sequences[key]!r} on an earlier line and "
                                 f"{row['sequence']!r} here: a frame belongs to one sequence")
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
    names: dict[str, str] = {}  # a frame written two ways is one frame, as in people.csv
    for line, row in read_csv_rows(path, ("frame", "group", "id")):
        key, group, person = row["frame"], row["group"], row["id"]
        key = names.setdefault(_frame_key(key), key) if key else key
        if key and not group and not person:  # "frame,,": an annotated frame with nobody in it
            frames.setdefault(key, {})
            continue
        if not key or not group or not person:
            raise ValueError(f"{path}, line {line}: frame, group and id must not be empty (a frame annotated "
                             "with nobody in it is one row 'frame,,')")
        if owner.setdefault((key, person), group) != group:
            raise ValueError(f"{path}, line {line}: person {person!r} is in two groups of frame {key!r}")
        members = frames.setdefault(key, {}).setdefault(group, [])
        if person not in members:
            members.append(person)
    return frames


def _frame_order(keys: Sequence[str]) -> list[str]:
    """Numeric order when every frame key is a number (exactly: nanosecond timestamps keep
    their order), else natural order (runs of digits compared as numbers: ``t9`` before
    ``t10``; ISO timestamps in time order)."""
    values = [_exact_number(key) for key in keys]
    if all(value is not None for value in values):
        return [key for _, key in sorted(zip(values, keys, strict=True), key=lambda pair: pair[0])]
    return sorted(keys, key=lambda key: [(0, int(part), "") if part.isdigit() else (1, 0, part)
                                         for part in re.split(r"(\d+)", key) if part])


def _exact_number(name: str) -> Decimal | None:
    """A frame name's exact value when it is a finite number (``Decimal``: no rounding, so
    ``1700000000000000001`` is not ``1700000000000000002``), else ``None``."""
    try:
        value = Decimal(name.strip())
    except (InvalidOperation, ValueError):
        return None
    return value if value.is_finite() else None


def _frame_key(name: str) -> str:
    """The name two files' frames are matched by: a number's exact value (``0.0``, ``00`` and
    ``0`` alike), else the text."""
    value = _exact_number(name)
    return name if value is None else format(value.normalize(), "f")


def read_csv_folder(
    path: str | os.PathLike[str], scale: float = 1.0, orientation: str | None = None
) -> list[Frame]:
    """Frames of a plain-text folder (``people.csv`` + ``groups.csv``, see the module doc).

    The frames named in ``groups.csv`` are the annotated ones, and every one of them is
    scored (GCFF's convention): one named only there has no one tracked, its groups still
    count; a frame of ``people.csv`` with no row in ``groups.csv`` is not annotated and not
    read (a frame in which everyone stands alone lists each person as a group of one). Frames
    are matched by name (numbers by value: ``0.0`` is ``0``), ids as text. A row whose x, y
    or orientation is empty, NaN or inf is a person the tracker lost: not in that frame
    (:func:`load_annotated` counts them and notes what matches nothing).
    """
    return _read_csv(Path(path), scale, orientation, [])


def _read_csv(folder: Path, scale: float, orientation: str | None,
              untracked: list[tuple[str, str]], notes: list[str] | None = None) -> list[Frame]:
    scale = check_scale(scale)
    sequences: dict[str, str] = {}
    people = _people(folder / PEOPLE_CSV, scale, orientation, untracked, sequences)
    groups = _groups(folder / GROUPS_CSV)
    notes = [] if notes is None else notes
    _check_annotation(folder, people, groups, notes)
    tracked = {_frame_key(k): rows for k, rows in people.items()}
    sequence_of = {_frame_key(k): name for k, name in sequences.items()}
    keys = _frame_order(list(groups))  # the annotated frames: every one is scored (GCFF's convention)
    return [_frame(tracked.get(_frame_key(key), []), groups[key], sequence_of.get(_frame_key(key), ""))
            for key in keys]


def _check_annotation(folder: Path, people: dict[str, list[tuple[str, float, float, float]]],
                      groups: dict[str, dict[str, list[str]]], notes: list[str]) -> None:
    """Errors for an annotation that matches nothing tracked; notes (appended to ``notes``) for
    tracked frames with no annotation and annotated ids or frames with no tracked row."""
    if not groups:
        raise ValueError(f"{folder / GROUPS_CSV}: no rows, so no frame is annotated (one row per member of "
                         "each group, frame,group,id; a frame where everyone stands alone lists each person "
                         "as a group of one)")
    tracked = {_frame_key(k): {r[0] for r in rows} for k, rows in people.items()}
    frames_without = [k for k in groups if _frame_key(k) not in tracked]
    if len(frames_without) == len(groups) and people:
        raise ValueError(f"{folder}: none of the {len(groups)} frames of {GROUPS_CSV} is a frame of {PEOPLE_CSV} "
                         f"(e.g. {frames_without[0]!r} against {next(iter(people))!r}): frames are matched by name")
    ids = [(k, pid) for k, members in groups.items() for g in members.values() for pid in g]
    missing = [(k, pid) for k, pid in ids if pid not in tracked.get(_frame_key(k), set())]
    if ids and len(missing) == len(ids) and people:
        raise ValueError(f"{folder}: none of the {len(ids)} annotated ids of {GROUPS_CSV} has a row in the same "
                         f"frame of {PEOPLE_CSV} (e.g. frame {missing[0][0]!r}, id {missing[0][1]!r}): ids are "
                         "matched as text, so 'p0' is not '0'")
    _check_id_spelling(folder, missing, tracked)
    if frames_without:
        notes.append(f"{len(frames_without)} annotated frames have no row in {PEOPLE_CSV} (first: "
                     f"{frames_without[0]!r}): scored with no one tracked")
    if missing:
        notes.append(f"{len(missing)} annotated ids have no row in their frame of {PEOPLE_CSV} (first: frame "
                     f"{missing[0][0]!r}, id {missing[0][1]!r}): people the tracker missed, kept in the truth "
                     "(GCFF's convention)")
    annotated = {_frame_key(k) for k in groups}
    unannotated = [k for k in people if _frame_key(k) not in annotated]
    if unannotated:
        notes.append(f"{len(unannotated)} of {len(people)} frames of {PEOPLE_CSV} have no row in {GROUPS_CSV} "
                     f"(first: {unannotated[0]!r}): not annotated, not scored")


def _loose_id(text: str) -> str:
    """An id as a person would read it: case and surrounding blanks ignored, numbers by value
    (``01``, ``1.0`` and ``1`` alike)."""
    text = text.strip().lower()
    try:
        value = float(text)
    except ValueError:
        return text
    return f"{value:g}" if np.isfinite(value) else text


def _check_id_spelling(folder: Path, missing: list[tuple[str, str]], tracked: dict[str, set[str]]) -> None:
    """Refuse an annotation whose unmatched ids mostly match tracked ones once read loosely
    (``01`` against ``1``): ids are matched as text, and reading them as people the tracker
    missed would score wrong without a word."""
    loose = {k: {_loose_id(t) for t in ids} for k, ids in tracked.items()}
    rescued = [(k, pid) for k, pid in missing if _loose_id(pid) in loose.get(_frame_key(k), set())]
    if rescued and 2 * len(rescued) >= len(missing):
        k, pid = rescued[0]
        match = next(t for t in sorted(tracked[_frame_key(k)]) if _loose_id(t) == _loose_id(pid))
        raise ValueError(f"{folder}: {len(rescued)} of the {len(missing)} annotated ids with no row in their frame of "
                         f"{PEOPLE_CSV} are written otherwise there (e.g. frame {k!r}: {pid!r} in {GROUPS_CSV}, "
                         f"{match!r} in {PEOPLE_CSV}); ids are matched as text: write them alike in both files")


def _frame(rows: list[tuple[str, float, float, float]], groups: dict[str, list[str]], sequence: str = "") -> Frame:
    return Frame(
        np.array([[r[1], r[2]] for r in rows], dtype=np.float64).reshape(-1, 2),
        np.array([r[3] for r in rows], dtype=np.float64),
        np.array([r[0] for r in rows], dtype=object),
        [list(g) for g in groups.values()],
        sequence,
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
    _check_file_name_case(folder)
    if not (folder / PEOPLE_CSV).is_file():
        mat = (" It holds a .mat recording: `mgpi groups convert FOLDER OUT` writes it as people.csv + groups.csv, "
               "and `mgpi groups score FOLDER` scores it as it is.") if (folder / FEATURES_FILE).is_file() else ""
        raise FileNotFoundError(f"{folder}: no {PEOPLE_CSV} (a recording is a folder with {PEOPLE_CSV}: "
                                f"frame,id,x,y,orientation).{mat}")
    untracked: list[tuple[str, str]] = []
    sequences: dict[str, str] = {}
    people = _people(folder / PEOPLE_CSV, check_scale(scale), orientation, untracked, sequences)
    keys = _frame_order(list(people))
    note = _untracked_note(untracked)
    frames = [_frame(people[key], {}, sequences.get(key, "")) for key in keys]
    return keys, frames, f"{_folder_name(folder)}: {note}" if note else ""


def mat_to_csv(
    path: str | os.PathLike[str], out: str | os.PathLike[str], orientation: str | None = None
) -> tuple[Path, Path]:
    """Write a ``.mat`` folder as ``out/people.csv`` + ``out/groups.csv`` (its own units).

    Frames are numbered ``0..`` in pooled order (sequences in sorted order); a folder of
    several sequences gets a ``sequence`` column, so that the CSV scores as the ``.mat``
    does (frames of two sequences are never steadied by each other). Returns the two paths.

    Raises:
        FileExistsError: ``out`` already holds a recording (``people.csv``, ``groups.csv``,
            or the ``.mat`` files): nothing is overwritten.
    """
    out = Path(out)
    taken = [name for name in (PEOPLE_CSV, GROUPS_CSV, *MAT_FILES) if (out / name).exists()]
    if taken:
        raise FileExistsError(f"{out} already holds {', '.join(taken)}: converting there would overwrite or mix "
                              "recordings; give an empty or new folder")
    frames, _ = read_mat_folder(path, 1.0, orientation)
    one_units_guess(frames, str(path))  # one CSV holds one unit: sequences in different units are refused
    body = _body_frames(path) if orientation is None else None  # 5-column rows: keep both orientations
    people, groups = io.StringIO(), io.StringIO()
    people_writer, groups_writer = csv.writer(people), csv.writer(groups)
    several = len({frame.sequence for frame in frames}) > 1
    people_writer.writerow(["frame", *(("sequence",) if several else ()), "id", "x", "y",
                            *(("head", "body") if body else ("orientation",))])
    groups_writer.writerow(["frame", "group", "id"])
    for k, frame in enumerate(frames):
        for row in _people_rows(frame, body[k] if body else None):
            people_writer.writerow([k, *((frame.sequence,) if several else ()), *row])
        grouped = {pid for members in frame.truth for pid in members}
        alone = [[pid] for pid in frame.person_ids if pid not in grouped]  # so that the frame reads as annotated
        for g, members in enumerate([*frame.truth, *alone]):
            for pid in members:
                groups_writer.writerow([k, g, pid])
        if not frame.truth and not alone:
            groups_writer.writerow([k, "", ""])  # annotated, and nobody in it
    write_text(out / PEOPLE_CSV, people.getvalue())
    write_text(out / GROUPS_CSV, groups.getvalue())
    return out / PEOPLE_CSV, out / GROUPS_CSV


def _body_frames(path: str | os.PathLike[str]) -> list[Frame] | None:
    """The frames read with their body orientations, or ``None`` for 4-column rows (one orientation)."""
    from social_party_env.layouts.datasets import OneOrientationError

    try:
        return read_mat_folder(path, 1.0, "body")[0]
    except OneOrientationError:
        return None


def _people_rows(frame: Frame, body: Frame | None) -> list[list[Any]]:
    """``[id, x, y, orientation]`` rows of a frame, or ``[id, x, y, head, body]`` with its body
    orientations (a person tracked in one of them only has the other empty: untracked there)."""
    def number(value: float) -> str:
        return repr(float(value))

    if body is None:
        return [[pid, number(x), number(y), number(theta)]
                for pid, (x, y), theta in zip(frame.person_ids, frame.positions, frame.orientations, strict=True)]
    heads = {str(p): (p, xy, theta) for p, xy, theta in zip(frame.person_ids, frame.positions, frame.orientations,
                                                            strict=True)}
    bodies = {str(p): (p, xy, theta) for p, xy, theta in zip(body.person_ids, body.positions, body.orientations,
                                                             strict=True)}
    rows = []
    for key in [*heads, *(k for k in bodies if k not in heads)]:
        pid, (x, y), _ = heads.get(key) or bodies[key]
        head = number(heads[key][2]) if key in heads else ""
        turned = number(bodies[key][2]) if key in bodies else ""
        rows.append([pid, number(x), number(y), head, turned])
    return rows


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
    _check_file_name_case(folder)
    has_csv = (folder / PEOPLE_CSV).is_file() or (folder / GROUPS_CSV).is_file()
    if has_csv and ((folder / "features.mat").is_file() or (folder / "groundtruth.mat").is_file()):
        raise ValueError(f"{folder}: holds both {PEOPLE_CSV}/{GROUPS_CSV} and features.mat/groundtruth.mat; "
                         "move one of the two recordings to its own folder")
    if has_csv:
        untracked: list[tuple[str, str]] = []
        parts: list[str] = []
        frames = _read_csv(folder, scale, orientation, untracked, parts)
        small = sum(f.positions.shape[0] < 2 for f in frames)
        if small:
            parts.append(f"{small} of {len(frames)} frames have fewer than 2 people")
        if untracked:
            parts.append(_untracked_note(untracked))
        return frames, f"{_folder_name(folder)}: " + "; ".join(parts) if parts else ""
    _check_no_csv_below(folder)
    return read_mat_folder(folder, scale, orientation)


def _check_file_name_case(folder: Path) -> None:
    """Refuse ``People.csv`` or ``GROUPS.CSV`` where ``people.csv`` / ``groups.csv`` is read: on
    most file systems the names differ, and the folder would be read as holding neither."""
    if not folder.is_dir():
        return
    for wanted in (PEOPLE_CSV, GROUPS_CSV):
        if (folder / wanted).is_file():
            continue
        near = [p.name for p in folder.iterdir() if p.name.lower() == wanted and p.is_file()]
        if near:
            raise FileNotFoundError(f"{folder}: found {near[0]}, but the file is read as {wanted}: rename it "
                                    f"{wanted} (names are lower case)")


def _folder_name(folder: Path) -> str:
    """A folder's name for a note (``.`` read as the folder it is)."""
    return folder.resolve().name or str(folder)


def _check_no_csv_below(folder: Path) -> None:
    """A folder read as ``.mat`` sequences must not hide plain-text recordings below it (they
    would be left out without a word)."""
    below = sorted({p.parent for name in (PEOPLE_CSV, GROUPS_CSV) for p in folder.rglob(name)})
    if not below:
        return
    listed = ", ".join(str(p.relative_to(folder)) for p in below[:3]) + (", ..." if len(below) > 3 else "")
    if any(folder.rglob("features.mat")) or any(folder.rglob("groundtruth.mat")):
        raise ValueError(f"{folder}: holds .mat sequences and plain-text recordings ({listed}); one score reads "
                         "one kind: score them apart")
    raise FileNotFoundError(f"{folder}: no {PEOPLE_CSV} + {GROUPS_CSV} here, only in folders below it ({listed}): "
                            "a plain-text recording is one folder; score each, or merge them into one "
                            f"{PEOPLE_CSV} + {GROUPS_CSV}")
