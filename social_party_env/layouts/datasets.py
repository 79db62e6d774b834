"""Initial layouts from the public F-formation data sets, read from their ``.mat`` files.

Three data sets are known by name (the paper's initial layouts, Sec. 5):

================  ==================================  ======  ===================
name              folders under the data directory    frames  units -> metres
================  ==================================  ======  ===================
``synthetic``     ``Synth/``                          100     60 pixels per metre
``coffee_break``  ``CoffeeBreak/Seq1/``, ``Seq2/``    45+74   100 pixels per metre
``cocktail_party`` ``CocktailParty/``                 320     100 cm per metre
================  ==================================  ======  ===================

Each folder holds ``features.mat`` and ``groundtruth.mat`` (``settings*.mat`` are not
needed). ``features.mat`` has a cell array ``features`` (one cell per tracked frame,
rows ``[id, x, y, orientation_rad]``) and a ``timestamp`` array of the same length;
``groundtruth.mat`` has ``GTgroups`` (one cell per annotated frame, each a cell of
person-id vectors, one per group) and ``GTtimestamp``. Annotated frames are matched
to tracked frames by timestamp (Cocktail Party tracks 25052 frames and annotates 320),
and one :class:`~social_party_env.layouts.layout.Layout` is made per annotated frame.

Conventions:

* People (rows) are in the order of the frame's ``features`` rows; ``person_ids`` are
  the data set's ids. ``positions = [x, y] / scale`` (metres), ``orientations`` are the
  data set's radians unchanged (not wrapped).
* Everyone in no annotated group is a singleton (a group id of their own).
* A frame with no one or one person tracked (common in real recordings) is read and
  kept for scoring (:attr:`DatasetLayouts.all_frames`), but is no layout
  (:attr:`DatasetLayouts.skipped` counts them).
* An annotated id with no row in the frame's features has no position, so it is
  dropped from its group (a group left with one member makes that person a
  singleton). This happens only in Cocktail Party: id 202 in 9 of the 320 frames.
  The annotation itself is kept verbatim in :attr:`AnnotatedFrame.groups`, with the
  dropped ids in :attr:`AnnotatedFrame.missing_ids`; the GCFF reference outputs list
  the same people (``P`` lines) and the verbatim annotation (``G`` lines).

Scales (data-set units per metre), chosen so that within-group distances look like
real F-formations (Hall's personal distance, 0.45-1.2 m; typical conversing pairs stand
0.7-1.0 m apart):

* Cocktail Party is tracked in centimetres: 100 cm per metre is exact. Its median
  distance between the two members of a pair is 0.81 m, its median distance from a
  group member to the nearest fellow member 0.71 m.
* Coffee Break positions are pixels of a ground-plane projection with no published
  metric scale. Its pooled median pair distance is 86 px and median within-group
  nearest-member distance 81 px, so 100 px per metre gives 0.86 m and 0.81 m: the same
  proxemics as the centimetre-calibrated Cocktail Party (within 10 %), with a round
  number (107 px/m would match the pair median exactly).
* Synthetic positions are pixels of a 450 x 400 toy scene whose group members stand
  20-134 px apart (median 60 px). 60 px per metre puts the median at 1.0 m and the
  inter-quartile range at 0.66-1.42 m, inside the 0.6-1.5 m F-formation range; a
  larger scale would squeeze its closest pairs (20 px) below 0.3 m, a smaller one
  stretch its median pair beyond 1.2 m.

Bring your own scenes: any folder with ``features.mat`` + ``groundtruth.mat`` in this
format (or a folder holding such folders, at any depth, pooled in sorted order) is read by
``DatasetLayouts(path, scale=units_per_metre)``; ``scale`` defaults to 1.0 (already
metres).
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.io

from social_party_env.layouts import units
from social_party_env.layouts.layout import Layout
from social_party_env.layouts.source import LayoutSource

__all__ = [
    "DATA_ENV_VAR",
    "DATASET_NAMES",
    "DATASET_SCALES",
    "DATASET_SEQUENCES",
    "EXPECTED_FRAMES",
    "AnnotatedFrame",
    "OneOrientationError",
    "ConcatLayouts",
    "DatasetLayouts",
    "read_sequence",
    "resolve_data_dir",
]

DATA_ENV_VAR = "SOCIAL_PARTY_DATA"
"""Environment variable naming the folder that holds ``Synth/``, ``CoffeeBreak/``, ..."""

DATASET_NAMES: tuple[str, ...] = ("synthetic", "coffee_break", "cocktail_party")

DATASET_SEQUENCES: dict[str, tuple[str, ...]] = {
    "synthetic": ("Synth",),
    "coffee_break": ("CoffeeBreak/Seq1", "CoffeeBreak/Seq2"),
    "cocktail_party": ("CocktailParty",),
}
"""Sub-folders of the data directory, pooled in this order."""

DATASET_SCALES: dict[str, float] = {
    "synthetic": 60.0,  # pixels per metre (see the module docstring)
    "coffee_break": 100.0,  # pixels per metre
    "cocktail_party": 100.0,  # centimetres per metre
}
"""Data-set units per metre: ``metres = raw / scale``."""

EXPECTED_FRAMES: dict[str, int] = {"synthetic": 100, "coffee_break": 119, "cocktail_party": 320}
"""Annotated frames of each data set (the paper's 100, 119 and 320 layouts)."""

MIN_LAYOUT_PEOPLE = 2
"""Fewest tracked people that make an annotated frame a layout."""

FEATURES_FILE = "features.mat"
GROUNDTRUTH_FILE = "groundtruth.mat"


def resolve_data_dir(data_dir: str | os.PathLike[str] | None = None) -> Path:
    """The data sets folder: ``data_dir`` if given, else ``$SOCIAL_PARTY_DATA``.

    Raises:
        ValueError: neither is set.
        FileNotFoundError: the folder does not exist.
    """
    if data_dir is None:
        env = os.environ.get(DATA_ENV_VAR, "").strip()
        if not env:
            raise ValueError(
                "no data folder for the public data sets: pass data_dir=... (on the command line "
                "--data-dir) or set the "
                f"environment variable {DATA_ENV_VAR} to the folder holding Synth/, "
                f"CoffeeBreak/Seq1/, CoffeeBreak/Seq2/ and CocktailParty/ "
                f"(e.g. export {DATA_ENV_VAR}=/path/to/datasets)"
            )
        data_dir = env
        origin = f"${DATA_ENV_VAR}"
    else:
        origin = "data_dir"
    path = Path(data_dir).expanduser()
    if not path.is_dir():
        raise FileNotFoundError(f"{origin} = {str(path)!r} is not a folder")
    return path


@dataclass(frozen=True)
class AnnotatedFrame:
    """One annotated frame of a sequence, in the data set's own units.

    Attributes:
        folder: the sequence folder it was read from.
        frame: 0-based index of the annotation in ``groundtruth.mat``.
        feature_frame: 0-based index of the matching cell of ``features``.
        timestamp: the shared timestamp of both.
        person_ids: ``(n,)`` int64 ids of the tracked people, in ``features`` row order.
        raw: ``(n, 3)`` float64 ``[x, y, orientation_rad]``, data-set units.
        groups: the annotated groups verbatim (ids, annotation order), including ids
            that have no row in this frame's features.
        missing_ids: annotated ids with no row in the features (dropped from the layout).
        untracked_ids: ids whose row has no position or orientation (NaN or inf, as trackers
            write for a lost person): read as not tracked in this frame (not in
            ``person_ids``; in ``missing_ids`` when annotated).
    """

    folder: Path
    frame: int
    feature_frame: int
    timestamp: int | float
    person_ids: np.ndarray
    raw: np.ndarray
    groups: tuple[tuple[int, ...], ...]
    missing_ids: tuple[int, ...]
    untracked_ids: tuple[int, ...] = ()

    def group_ids(self) -> np.ndarray:
        """``(n,)`` group of each tracked person; people in no group get ids of their own."""
        n = self.person_ids.shape[0]
        out = np.full(n, -1, dtype=np.int64)
        for g, members in enumerate(self.groups):
            out[np.isin(self.person_ids, members)] = g
        alone = out < 0
        out[alone] = len(self.groups) + np.arange(int(alone.sum()))
        return out


def _load_mat(path: Path, variables: Sequence[str]) -> dict[str, np.ndarray]:
    if not path.is_file():
        others = sorted(f.name for f in path.parent.glob("*.mat")) if path.parent.is_dir() else []
        held = (f" (the folder holds {', '.join(others)}: a data-set folder names its files features.mat and "
                "groundtruth.mat, as GCFF's data sets do; rename or link them)") if others else ""
        raise FileNotFoundError(f"{path}: file not found{held}")
    try:
        data = scipy.io.loadmat(str(path), variable_names=list(variables))
    except Exception as exc:  # scipy raises assorted errors for non-MAT content
        raise ValueError(f"{path}: not a readable MATLAB .mat file ({exc})") from exc
    missing = [v for v in variables if v not in data]
    if missing:
        present = sorted(w[0] for w in scipy.io.whosmat(str(path)))
        raise ValueError(
            f"{path}: missing variable(s) {', '.join(missing)} (the file holds: "
            f"{', '.join(present) or 'nothing'})"
        )
    return data


def _cells(value: np.ndarray, path: Path, name: str) -> list[np.ndarray]:
    if value.dtype != object:
        raise ValueError(f"{path}: {name} must be a cell array, got a {value.dtype} array")
    return [np.asarray(c) for c in value.reshape(-1, order="F")]


def _timestamps(value: np.ndarray, path: Path, name: str) -> np.ndarray:
    flat = np.asarray(value).reshape(-1)
    if flat.dtype.kind in "iub":
        return flat.astype(np.int64)
    if flat.dtype.kind == "f":
        if not np.isfinite(flat).all():
            raise ValueError(f"{path}: {name} has non-finite values")
        return flat.astype(np.float64)
    raise ValueError(f"{path}: {name} must be numeric, got dtype {flat.dtype}")


def _group_members(cell: np.ndarray, path: Path, frame: int) -> tuple[tuple[int, ...], ...]:
    where = f"{path}: GTgroups{{{frame + 1}}}"
    if cell.size == 0:
        return ()
    parts = cell.reshape(-1, order="F") if cell.dtype == object else [cell]
    groups = []
    for part in parts:
        ids = np.asarray(part, dtype=np.float64).reshape(-1)
        if ids.size == 0:
            continue
        if not np.isfinite(ids).all() or not np.array_equal(ids, np.round(ids)):
            raise ValueError(f"{where}: person ids must be integers, got {ids.tolist()}")
        groups.append(tuple(int(i) for i in ids))
    flat = [i for g in groups for i in g]
    if len(flat) != len(set(flat)):
        dup = sorted({i for i in flat if flat.count(i) > 1})
        raise ValueError(f"{where}: person id(s) {dup} are in more than one group")
    return tuple(groups)


ORIENTATION_COLUMNS: dict[str, int] = {"head": 3, "body": 4}
"""Column of each orientation in a 5-column features row ``[id, x, y, head, body]``."""


def _feature_rows(
    rows: np.ndarray, where: str, orientation: str | None
) -> tuple[np.ndarray, np.ndarray, tuple[int, ...]]:
    """``(ids (n,), raw (n, 3) [x, y, orientation], untracked ids)`` of one features cell.

    A frame may hold no one (an empty cell) or one person (a 1-D row of 4 or 5 values):
    such frames are read, kept for scoring, and are no layouts (see :class:`DatasetLayouts`).
    Rows are ``[id, x, y, orientation_rad]`` or ``[id, x, y, head_rad, body_rad]``, the
    latter read with the orientation named by ``orientation`` (default ``"head"``). A row
    whose position or (chosen) orientation is NaN or inf is a person the tracker lost: it
    is left out of the frame and its id returned as untracked.
    """
    if rows.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 3)), ()
    if rows.ndim == 1 and rows.shape[0] in (4, 5):
        rows = rows.reshape(1, -1)
    if rows.ndim != 2 or rows.shape[1] not in (4, 5):
        raise ValueError(
            f"{where}: rows must be [id, x, y, orientation_rad] (4 columns) or "
            f"[id, x, y, head_rad, body_rad] (5 columns), got shape {rows.shape}"
        )
    if rows.dtype.kind not in "iuf":
        raise ValueError(f"{where}: must be numeric, got dtype {rows.dtype}")
    rows = rows.astype(np.float64)
    ids_f = rows[:, 0]
    if not (np.isfinite(ids_f).all() and np.array_equal(ids_f, np.round(ids_f))):
        raise ValueError(f"{where}: person ids (column 1) must be integers")
    ids = ids_f.astype(np.int64)
    if np.unique(ids).size != ids.size:
        raise ValueError(f"{where}: repeated person ids {ids.tolist()}")
    if rows.shape[1] == 4 and orientation == "body":
        raise OneOrientationError(f"{where}: orientation 'body' asked for, but the rows [id, x, y, orientation] hold one "
                         "orientation (5-column rows [id, x, y, head, body] hold both): leave --orientation out")
    column = 3 if rows.shape[1] == 4 else ORIENTATION_COLUMNS[orientation or "head"]
    raw = rows[:, [1, 2, column]]
    tracked = np.isfinite(raw).all(axis=1)  # the other orientation column may be NaN: it is not read
    return ids[tracked], raw[tracked], tuple(int(i) for i in ids[~tracked])


def read_sequence(
    folder: str | os.PathLike[str], orientation: str | None = None
) -> tuple[AnnotatedFrame, ...]:
    """Parse one sequence folder (``features.mat`` + ``groundtruth.mat``).

    Every annotated frame is returned, also those with no one or one person tracked
    (their ``person_ids`` are empty or of length 1). ``orientation`` (``"head"`` or
    ``"body"``) picks the column of 5-column features rows; 4-column rows have one.

    Raises:
        FileNotFoundError: a file is missing.
        ValueError: a variable is missing, a features row is not ``[id, x, y, theta]``,
            values are non-finite, ids are not integers or repeat, or an annotated
            timestamp has no tracked frame. The message names the file.
    """
    folder = Path(folder)
    if orientation is not None and orientation not in ORIENTATION_COLUMNS:
        raise ValueError(f"orientation must be 'head' or 'body', got {orientation!r}")
    feat_path = folder / FEATURES_FILE
    gt_path = folder / GROUNDTRUTH_FILE
    feat = _load_mat(feat_path, ["features", "timestamp"])
    gt = _load_mat(gt_path, ["GTgroups", "GTtimestamp"])

    features = _cells(feat["features"], feat_path, "features")
    ts = _timestamps(feat["timestamp"], feat_path, "timestamp")
    if ts.shape[0] != len(features):
        raise ValueError(
            f"{feat_path}: timestamp has {ts.shape[0]} entries but features has "
            f"{len(features)} frames"
        )
    gt_groups = _cells(gt["GTgroups"], gt_path, "GTgroups")
    gt_ts = _timestamps(gt["GTtimestamp"], gt_path, "GTtimestamp")
    if gt_ts.shape[0] != len(gt_groups):
        raise ValueError(
            f"{gt_path}: GTtimestamp has {gt_ts.shape[0]} entries but GTgroups has "
            f"{len(gt_groups)} frames"
        )
    if len(gt_groups) == 0:
        raise ValueError(f"{gt_path}: GTgroups has no annotated frame")

    # match annotated frames to tracked frames by timestamp (vectorised)
    if ts.dtype != gt_ts.dtype:
        ts, gt_ts = ts.astype(np.float64), gt_ts.astype(np.float64)
    order = np.argsort(ts, kind="stable")
    pos = np.searchsorted(ts[order], gt_ts)
    pos_clipped = np.minimum(pos, ts.shape[0] - 1)
    found = (pos < ts.shape[0]) & (ts[order][pos_clipped] == gt_ts)
    if not found.all():
        bad = np.flatnonzero(~found)
        raise ValueError(
            f"{gt_path}: {bad.size} annotated timestamp(s) have no frame in {feat_path} "
            f"(first: GTtimestamp({bad[0] + 1}) = {gt_ts[bad[0]]})"
        )
    match = order[pos_clipped]

    frames = []
    for k, (fi, cell) in enumerate(zip(match.tolist(), gt_groups, strict=True)):
        where = f"{feat_path}: features{{{fi + 1}}} (annotated frame {k + 1})"
        ids, raw, untracked = _feature_rows(features[fi], where, orientation)
        groups = _group_members(cell, gt_path, k)
        annotated = np.array([i for g in groups for i in g], dtype=np.int64)
        missing = tuple(int(i) for i in annotated[~np.isin(annotated, ids)])
        ids.flags.writeable = False
        raw.flags.writeable = False
        frames.append(
            AnnotatedFrame(
                folder=folder,
                frame=k,
                feature_frame=fi,
                timestamp=gt_ts[k].item(),
                person_ids=ids,
                raw=raw,
                groups=groups,
                missing_ids=missing,
                untracked_ids=untracked,
            )
        )
    return tuple(frames)


class OneOrientationError(ValueError):
    """A body orientation asked of rows ``[id, x, y, orientation]``, which hold one orientation."""


AUTO_SCALE = "auto"
"""``DatasetLayouts(path, scale="auto")``: units per metre read from how far people stand
apart (:func:`~social_party_env.layouts.units.spacing_scale`)."""


def _positive_number(value: object) -> bool:
    return (isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool)
            and bool(np.isfinite(value)) and value > 0)


def _sequence_folders(path: Path) -> list[Path]:
    """Every folder at or below ``path`` that holds ``features.mat`` or ``groundtruth.mat``
    (a sequence), in sorted order of their paths: a folder of data sets of sequences
    (``GDet/S1``, ...) is read whole, at any depth."""
    found = sorted({p.parent for name in (FEATURES_FILE, GROUNDTRUTH_FILE) for p in path.rglob(name) if p.is_file()},
                   key=lambda folder: folder.relative_to(path).parts)
    if not found:
        csv_hint = (" (it holds a people.csv: plain-text recordings are read by `mgpi groups score/detect`; the env "
                    "reads layouts from GCFF's .mat format only)") if (Path(path) / "people.csv").is_file() else ""
        raise FileNotFoundError(f"{path}: no {FEATURES_FILE} + {GROUNDTRUTH_FILE} in this folder or below it{csv_hint}")
    return found


class DatasetLayouts:
    """A :class:`LayoutSource` of annotated frames read from ``.mat`` files.

    ``DatasetLayouts("coffee_break")`` reads a public data set from ``data_dir`` (else
    ``$SOCIAL_PARTY_DATA``) with its documented scale; ``DatasetLayouts(path, scale=s)``
    reads any folder in the same format (``scale`` = data units per metre, default 1.0).
    Layout ``k`` is the ``k``-th annotated frame in pooled order (sequences in order,
    frames in annotation order) with ``source = name`` and ``index = k``.

    Args:
        dataset: a name in :data:`DATASET_NAMES`, or a folder (``str``/``os.PathLike``).
        data_dir: folder of the public data sets (only for a name).
        scale: data units per metre; defaults to :data:`DATASET_SCALES` for a name and
            1.0 for a folder; ``"auto"`` reads it from how far people stand apart.
        name: the source name; defaults to the data set name or the folder's name.
        orientation: ``"head"`` (default) or ``"body"``: which orientation of 5-column
            features rows ``[id, x, y, head, body]`` is read (4-column rows have one:
            ``"body"`` of them raises :class:`OneOrientationError`).
        check_units: warn when the people's spacing at ``scale`` is implausible in metres
            (off for readers that choose the units themselves, as ``mgpi groups`` does).

    Frames with fewer than two people tracked are no layouts: :attr:`frames` and the
    layouts skip them, :attr:`all_frames` keeps every annotated frame for scoring and
    :attr:`skipped` counts the difference (:meth:`describe_skipped` says it in words).
    """

    def __init__(
        self,
        dataset: str | os.PathLike[str],
        data_dir: str | os.PathLike[str] | None = None,
        *,
        scale: float | None = None,
        name: str | None = None,
        orientation: str | None = None,
        check_units: bool = True,
    ) -> None:
        if isinstance(dataset, str) and dataset in DATASET_NAMES:
            root = resolve_data_dir(data_dir)
            folders = [root / seq for seq in DATASET_SEQUENCES[dataset]]
            for f in folders:
                if not f.is_dir():
                    raise FileNotFoundError(
                        f"{f}: folder of data set {dataset!r} not found (the data folder "
                        f"{root} must hold {', '.join(DATASET_SEQUENCES[dataset])})"
                    )
            default_scale, default_name = DATASET_SCALES[dataset], dataset
        elif isinstance(dataset, str | os.PathLike):
            path = Path(dataset).expanduser()
            if not path.is_dir():
                raise FileNotFoundError(
                    f"{str(path)!r} is neither a data set name ({', '.join(DATASET_NAMES)}) "
                    "nor a folder holding features.mat + groundtruth.mat"
                )
            folders = _sequence_folders(path)
            default_scale, default_name = 1.0, path.resolve().name or "custom"
        else:
            raise TypeError(
                f"dataset must be a name or a folder path, got {type(dataset).__name__}"
            )
        if not (scale is None or scale == AUTO_SCALE or _positive_number(scale)):
            raise ValueError(f"scale must be the data's units per metre (a positive number) or 'auto', got {scale!r}")
        self.name: str = default_name if name is None else name
        self.folders: tuple[Path, ...] = tuple(folders)
        # parse once per folder and keep it in the instance
        self._parsed: dict[Path, tuple[AnnotatedFrame, ...]] = {}
        for f in self.folders:
            key = f.resolve()
            if key not in self._parsed:
                self._parsed[key] = read_sequence(f, orientation)
        self.all_frames: tuple[AnnotatedFrame, ...] = tuple(
            fr for f in self.folders for fr in self._parsed[f.resolve()]
        )
        """Every annotated frame in pooled order, for scoring (GCFF's convention: a frame
        with fewer than two people tracked still counts, with its annotation verbatim)."""
        self.frames: tuple[AnnotatedFrame, ...] = tuple(
            fr for fr in self.all_frames if fr.person_ids.shape[0] >= MIN_LAYOUT_PEOPLE
        )
        """The annotated frames that are layouts (``frames[k]`` is layout ``k``)."""
        self.skipped: int = len(self.all_frames) - len(self.frames)
        """Annotated frames with fewer than :data:`MIN_LAYOUT_PEOPLE` people: no layouts."""
        self._layouts: list[Layout | None] = [None] * len(self.frames)
        self._max_agents = max((fr.person_ids.shape[0] for fr in self.frames), default=0)
        self.raw_spacing: float | None = units.typical_spacing(fr.raw[:, :2] for fr in self.all_frames)
        """How far conversation partners stand apart, in the files' units
        (:func:`~social_party_env.layouts.units.typical_spacing`; ``None`` with no two people)."""
        self.scale: float = self._resolve_scale(default_scale if scale is None else scale, check_units)
        """Data units per metre: ``metres = raw / scale``."""

    def _resolve_scale(self, scale: float | str, check_units: bool) -> float:
        """``scale`` as a number (``"auto"``: read from the spacing), warning (``check_units``)
        when the spacing it gives is implausible for people in metres (a folder read in the
        wrong units)."""
        if scale == AUTO_SCALE:
            if not self.raw_spacing:
                raise ValueError(f"{self.name}: scale='auto' reads the units from how far people stand apart, but "
                                 "no frame has two people at distinct places: give scale=units_per_metre")
            return units.spacing_scale(self.raw_spacing)
        scale = float(scale)
        low, high = units.PLAUSIBLE_SPACING_M
        if check_units and self.raw_spacing and not low <= self.raw_spacing / scale <= high:
            warnings.warn(f"{self.name}: people stand about {self.raw_spacing / scale:.3g} m from their nearest "
                          f"neighbour at scale={scale:g} (plausible: {low} to {high} m); {self.units_hint()}",
                          UserWarning, stacklevel=3)
        return scale

    def units_hint(self) -> str:
        """What scale this folder's spacing suggests, said as an instruction."""
        if not self.raw_spacing:
            return ("give DatasetLayouts(path, scale=units_per_metre), e.g. scale=100 for centimetres (as a layout "
                    "source string: 'FOLDER@100')")
        guess = units.guessed_scale(self.raw_spacing)
        unit = ("centimetres" if guess == 100 else "millimetres" if guess == 1000 else
                "metres" if guess == 1 else f"{guess:g} units per metre")
        auto = "" if units.is_power_of_ten(guess) else " (scale='auto' reads it from the spacing: pixels?)"
        return (f"its spacing suggests {unit}: DatasetLayouts(path, scale={guess:g}), or the layout source "
                f"'FOLDER@{guess:g}'{auto}")

    def __repr__(self) -> str:
        return f"DatasetLayouts({self.name!r}, {len(self)} layouts, scale={self.scale:g})"

    def describe_skipped(self) -> str:
        """One sentence on the frames that are no layouts and on people read as untracked
        (empty when there are none)."""
        untracked = sum(len(f.untracked_ids) for f in self.all_frames)
        parts = []
        if self.skipped:
            parts.append(f"{self.skipped} of {len(self.all_frames)} annotated frames have fewer "
                         f"than {MIN_LAYOUT_PEOPLE} people tracked: no layouts (kept for scoring)")
        if untracked:
            frames = sum(bool(f.untracked_ids) for f in self.all_frames)
            parts.append(f"{untracked} rows in {frames} frames have a NaN or infinite position or "
                         "orientation: read as people not tracked there")
        return f"{self.name}: " + "; ".join(parts) if parts else ""

    def __len__(self) -> int:
        return len(self.frames)

    def _check_index(self, index: int) -> int:
        index = int(index)
        if not 0 <= index < len(self.frames):
            raise IndexError(
                f"layout index {index} out of range for {self.name!r} ({len(self)} layouts)"
            )
        return index

    def __getitem__(self, index: int) -> Layout:
        index = self._check_index(index)
        layout = self._layouts[index]
        if layout is None:
            fr = self.frames[index]
            layout = Layout(
                positions=fr.raw[:, :2] / self.scale,
                orientations=fr.raw[:, 2].copy(),
                group_ids=fr.group_ids(),
                source=self.name,
                index=index,
                person_ids=fr.person_ids.copy(),
            )
            for arr in (layout.positions, layout.orientations, layout.group_ids):
                arr.flags.writeable = False
            layout.person_ids.flags.writeable = False
            self._layouts[index] = layout
        return layout

    def annotation(self, index: int) -> tuple[tuple[int, ...], ...]:
        """The annotated groups of layout ``index`` verbatim (ids, incl. missing ones)."""
        return self.frames[self._check_index(index)].groups

    @property
    def max_agents(self) -> int:
        return self._max_agents


class ConcatLayouts:
    """Several layout sources one after the other; each layout keeps its own ``source``
    name and ``index`` (``"real"`` pools the three public data sets this way)."""

    def __init__(self, sources: Sequence[LayoutSource], name: str = "concat") -> None:
        self.sources: tuple[LayoutSource, ...] = tuple(sources)
        if not self.sources or any(len(s) == 0 for s in self.sources):
            raise ValueError("ConcatLayouts needs at least one non-empty source")
        self.name = name
        self._offsets = np.cumsum([0] + [len(s) for s in self.sources])

    def __repr__(self) -> str:
        parts = ", ".join(f"{s.name}: {len(s)}" for s in self.sources)
        return f"ConcatLayouts({self.name!r}, {parts})"

    def __len__(self) -> int:
        return int(self._offsets[-1])

    def locate(self, index: int) -> tuple[int, int]:
        """``(which source, index within it)`` of pooled layout ``index``."""
        index = int(index)
        if not 0 <= index < len(self):
            raise IndexError(
                f"layout index {index} out of range for {self.name!r} ({len(self)} layouts)"
            )
        part = int(np.searchsorted(self._offsets, index, side="right")) - 1
        return part, index - int(self._offsets[part])

    def __getitem__(self, index: int) -> Layout:
        part, local = self.locate(index)
        return self.sources[part][local]

    @property
    def max_agents(self) -> int:
        return max(s.max_agents for s in self.sources)
