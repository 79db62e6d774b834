"""Reader of GCFF's reference detections (``shared/reference/gcff/out_*.txt``).

GCFF (graph-cuts F-formation detection, Setti et al. 2015) was run with its
authors' code on every annotated frame of the public data sets; its detections
serve as a fixture for the group metric (:mod:`mgpi_agent.groups.metric`) and
as a state-of-the-art row to compare the KPM gate against.

File format, one record per annotated frame::

    DATASET name stride S mdl M nframes N      (first line)
    FRAME k timestamp n_people seconds
    P id x y theta                             (one per person; data-set units, radians)
    G id id ...                                (one per ground-truth group)
    D id id ...                                (one per GCFF group, singletons included)

The files are read in place from a folder given by the caller (nothing is
copied into the repository). Data set keys follow
``social_party_env.layouts.make_layout_source``: ``synthetic`` (``out_Synth``),
``coffee_break`` (``out_CB1`` then ``out_CB2``, pooled frame by frame: 119
frames) and ``cocktail_party`` (``out_CP``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = [
    "DATASET_FILES",
    "REFERENCE_ENV_VAR",
    "GcffFrame",
    "GcffSequence",
    "read_gcff_file",
    "load_gcff_reference",
    "find_reference_dir",
]

REFERENCE_ENV_VAR = "SOCIAL_PARTY_REFERENCE"
"""Environment variable naming the ``reference/gcff`` folder (or its parent)."""

DATASET_FILES: dict[str, tuple[str, ...]] = {
    "synthetic": ("out_Synth.txt",),
    "coffee_break": ("out_CB1.txt", "out_CB2.txt"),
    "cocktail_party": ("out_CP.txt",),
}
"""Data set key -> the files pooled (in order) into it."""


@dataclass(frozen=True)
class GcffFrame:
    """One annotated frame with GCFF's detections.

    Attributes:
        sequence: the ``DATASET`` name of the file (e.g. ``CoffeeBreak/Seq1``).
        frame: the frame number ``k`` within its sequence (1-based).
        timestamp: the data set's timestamp of the frame.
        person_ids: ``(n,)`` int64 ids of the people present.
        positions: ``(n, 2)`` float64, in the data set's own units.
        orientations: ``(n,)`` float64 radians.
        truth: annotated groups, lists of person ids (as in the file).
        detected: GCFF's groups, lists of person ids (singletons included).
        seconds: GCFF's running time on this frame.
    """

    sequence: str
    frame: int
    timestamp: int
    person_ids: np.ndarray
    positions: np.ndarray
    orientations: np.ndarray
    truth: list[list[int]]
    detected: list[list[int]]
    seconds: float


@dataclass(frozen=True)
class GcffSequence:
    """The records of one ``out_*.txt`` file."""

    name: str
    stride: float
    mdl: float
    frames: list[GcffFrame]


def _ids(fields: list[str]) -> list[int]:
    return [int(v) for v in fields]


def read_gcff_file(path: str | os.PathLike[str]) -> GcffSequence:
    """Parse one ``out_*.txt`` file.

    Raises:
        ValueError: malformed content (with the file and line number), or a
            ``nframes`` / ``n_people`` count that disagrees with the records.
    """
    path = Path(path)
    name, stride, mdl, declared = "", float("nan"), float("nan"), -1
    frames: list[GcffFrame] = []
    current: dict | None = None
    lineno = 0

    def close(lineno: int) -> None:
        if current is None:
            return
        people = current["people"]
        if len(people) != current["n_people"]:
            raise ValueError(
                f"{path}:{lineno}: frame {current['frame']} declares {current['n_people']} "
                f"people but lists {len(people)}"
            )
        arr = np.array([p[1:] for p in people], dtype=np.float64).reshape(-1, 3)
        frames.append(
            GcffFrame(
                sequence=name,
                frame=current["frame"],
                timestamp=current["timestamp"],
                person_ids=np.array([p[0] for p in people], dtype=np.int64),
                positions=arr[:, :2].copy(),
                orientations=arr[:, 2].copy(),
                truth=current["G"],
                detected=current["D"],
                seconds=current["seconds"],
            )
        )

    with path.open(encoding="utf-8") as handle:
        for lineno, line in enumerate(handle, start=1):
            fields = line.split()
            if not fields:
                continue
            tag, rest = fields[0], fields[1:]
            try:
                if tag == "DATASET":
                    name = rest[0]
                    options = dict(zip(rest[1::2], rest[2::2], strict=False))
                    stride = float(options.get("stride", "nan"))
                    mdl = float(options.get("mdl", "nan"))
                    declared = int(options.get("nframes", "-1"))
                elif tag == "FRAME":
                    close(lineno)
                    current = {
                        "frame": int(rest[0]),
                        "timestamp": int(rest[1]),
                        "n_people": int(rest[2]),
                        "seconds": float(rest[3]),
                        "people": [],
                        "G": [],
                        "D": [],
                    }
                elif tag in ("P", "G", "D"):
                    if current is None:
                        raise ValueError(f"{tag} line before any FRAME line")
                    if tag == "P":
                        current["people"].append(
                            (int(rest[0]), float(rest[1]), float(rest[2]), float(rest[3]))
                        )
                    else:
                        current[tag].append(_ids(rest))
                else:
                    raise ValueError(f"unknown record {tag!r}")
            except (IndexError, ValueError) as err:
                raise ValueError(f"{path}:{lineno}: cannot parse {line.strip()!r}: {err}") from err
        close(lineno)
    if declared >= 0 and declared != len(frames):
        raise ValueError(f"{path}: declares nframes {declared} but holds {len(frames)} frames")
    return GcffSequence(name, stride, mdl, frames)


def load_gcff_reference(
    reference_dir: str | os.PathLike[str],
    datasets: tuple[str, ...] = tuple(DATASET_FILES),
) -> dict[str, list[GcffFrame]]:
    """Frames of each data set, Coffee Break's two sequences pooled.

    Args:
        reference_dir: the folder holding ``out_*.txt``.
        datasets: keys of :data:`DATASET_FILES` to load.

    Returns:
        Data set key -> its frames in file order.

    Raises:
        FileNotFoundError: a file is missing (the message names it).
        KeyError: an unknown data set key.
    """
    root = Path(reference_dir)
    out: dict[str, list[GcffFrame]] = {}
    for key in datasets:
        if key not in DATASET_FILES:
            raise KeyError(f"unknown data set {key!r}; known: {sorted(DATASET_FILES)}")
        frames: list[GcffFrame] = []
        for filename in DATASET_FILES[key]:
            path = root / filename
            if not path.is_file():
                raise FileNotFoundError(f"GCFF reference file not found: {path}")
            frames.extend(read_gcff_file(path).frames)
        out[key] = frames
    return out


def find_reference_dir(*candidates: str | os.PathLike[str]) -> Path | None:
    """The first folder holding the GCFF files, or ``None``.

    Looks at ``$SOCIAL_PARTY_REFERENCE`` first (the ``gcff`` folder itself or
    its parent), then each candidate (same rule).
    """
    options: list[Path] = []
    env = os.environ.get(REFERENCE_ENV_VAR)
    if env:
        options.append(Path(env))
    options.extend(Path(c) for c in candidates)
    for base in options:
        for folder in (base, base / "gcff"):
            if (folder / DATASET_FILES["synthetic"][0]).is_file():
                return folder
    return None
