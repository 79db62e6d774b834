"""``mgpi groups``: detect, score, regenerate the group-identification table, train the default gate.

Actions:

- ``mgpi groups detect SCENE``: groups of one scene file (format below).
- ``mgpi groups score [PATH]``: a detector on an annotated folder (plain text or
  ``.mat``, :mod:`mgpi_agent.groups.frames`) or the three public data sets, with the
  threshold stored, chosen on simulated frames, cross-validated, or best on the scored
  frames (upper bounds).
- ``mgpi groups convert MAT OUT``: a ``.mat`` folder as ``people.csv`` + ``groups.csv``.
- ``mgpi groups choose-threshold``: store a gate's default detector (label-free).
- ``mgpi groups ensemble GATE GATE ... --out FILE``: one gate file averaging several gates.
- ``mgpi groups levers --work DIR``: each lever of a transferring detector, measured.
- ``mgpi groups table --work DIR``: the three training protocols x scenarios x seeds,
  cached in DIR (a rerun resumes), written as Markdown.
- ``mgpi groups train-default``: a default gate, label-free protocol (``WORK/gate.json``;
  ``--replace-shipped`` writes ``mgpi_agent/weights/kpm_gate_default.json``).

Scene files (``detect``): a CSV with a header naming the columns ``x``, ``y``,
``orientation`` (metres, metres, radians; 0 = +x, counter-clockwise) and optionally
``id``; or a JSON list of objects with those keys, or an object ``{"people": [...]}``.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from mgpi_agent._cli import Formatter, add_options, from_args
from mgpi_agent._cli import add_json_option as _add_json
from mgpi_agent._cli import report_json as _report
from mgpi_agent.launch import add_launch_options, launch_config
from social_party_env._io import write_text

__all__ = ["add_groups", "read_scene", "train_default_out"]

CLUSTERINGS = ("dbscan", "average", "fformation", "adaptive")
"""``--method`` choices (:data:`mgpi_agent.groups.detector.METHODS`, not imported here: the
parser stays light)."""


# --------------------------------------------------------------------------- scene files


def read_scene(path: str | Path, orientation: str | None = None) -> tuple[np.ndarray, np.ndarray, list[Any]]:
    """``(positions (N, 2), orientations (N,), ids)`` of a scene file (CSV or JSON), read as a
    recording's ``people.csv`` is: names case-blind, ``,``, ``;`` or tab separators, an
    ``orientation`` column or ``head`` / ``body`` ones (``orientation`` picks one).

    Raises:
        FileNotFoundError: no such file.
        ValueError: a missing column/key, a value that is not a finite number, or a repeated
            id (the message names the row).
    """
    from mgpi_agent.groups.frames import orientation_column, read_csv_rows

    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path}: is a folder; a scene is one .csv or .json file "
                         "(to score an annotated folder use `mgpi groups score PATH`)")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: file not found")
    try:
        text = path.read_text(encoding="utf-8-sig")  # a BOM (spreadsheet exports) is skipped
    except UnicodeDecodeError as error:
        raise ValueError(f"{path}: not a UTF-8 text file ({error})") from error
    if path.suffix.lower() == ".json" or text.lstrip().startswith(("[", "{")):
        rows = _json_people(path, text)
        where = [f"person {k}" for k in range(len(rows))]
    else:
        numbered = read_csv_rows(path, ("x", "y"))
        rows = [row for _, row in numbered]
        where = [f"line {line}" for line, _ in numbered]
    fields = sorted({key for row in rows for key in row})
    if "frame" in fields:
        raise ValueError(f"{path}: has a frame column, so it is a recording's people.csv, not one scene: "
                         f"pass its folder ({path.parent}) to detect every frame")
    column = orientation_column(fields, orientation, path) if rows else "orientation"
    positions, orientations, ids = [], [], []
    for k, (row, at) in enumerate(zip(rows, where, strict=True)):
        values = []
        for key in ("x", "y", column):
            if key not in row:
                raise ValueError(f"{path}, {at}: no {key!r} (a scene names x, y and an orientation per person)")
            values.append(_finite(row[key], f"{path}, {at}: {key}"))
        positions.append(values[:2])
        orientations.append(values[2])
        ids.append(row.get("id", k))
    named = [("id" in row) for row in rows]
    if any(named) and not all(named):
        k = named.index(False)
        raise ValueError(f"{path}, {where[k]}: no id, while other people have one: give every person an id, "
                         "or none (then they are numbered 0, 1, ...)")
    _check_unique_ids(ids, path)
    return np.asarray(positions, dtype=np.float64).reshape(-1, 2), np.asarray(orientations, dtype=np.float64), ids


def _json_people(path: Path, text: str) -> list[dict[str, Any]]:
    """The people of a JSON scene, keys lower-cased."""
    try:
        payload = json.loads(text)
    except json.JSONDecodeError as error:
        raise ValueError(f"{path}: not valid JSON ({error})") from error
    if isinstance(payload, dict):
        payload = {str(k).lower(): v for k, v in payload.items()}.get("people")
    if not isinstance(payload, list) or not all(isinstance(r, dict) for r in payload):
        raise ValueError(f"{path}: expected a JSON list of {{x, y, orientation}} objects or "
                         "{\"people\": [...]}")
    return [{str(k).strip().lower(): v for k, v in person.items()} for person in payload]


def _finite(value: Any, where: str) -> float:
    """A scene's number, or a ``ValueError`` naming where it is (a scene has no untracked people)."""
    if isinstance(value, bool):  # JSON's true is no coordinate, though float(True) is 1.0
        raise ValueError(f"{where}: expected a number, got {json.dumps(value)}")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: expected a number, got {value!r}") from None
    if not np.isfinite(number):
        raise ValueError(f"{where}: expected a finite number, got {value!r} (leave out a person who is not tracked)")
    return number


def _check_unique_ids(ids: list[Any], path: Path) -> None:
    """Ids are matched as text (``1`` and ``"1"`` are one id)."""
    seen: dict[str, int] = {}
    for k, person in enumerate(ids):
        if isinstance(person, bool) or not isinstance(person, str | int | float):
            raise ValueError(f"{path}: person {k}: an id must be a string or a number, got {person!r}")
        text = str(person).strip()
        if text in seen:
            raise ValueError(f"{path}: person {k} repeats the id {person!r} of person {seen[text]} (ids are "
                             "matched as text)")
        seen[text] = k


# --------------------------------------------------------------------------- gates


def _load_gate(spec: str, quantisation_aware: bool = False, method: str | None = None,
               single: bool = False) -> Any:
    """``default`` -> the shipped gate for ``method`` (:func:`~mgpi_agent.groups.detector.resolve_default_gate`:
    the default detector's ensemble, or the single shipped gate for another method),
    ``pose-only`` -> None, else a gate, gate ensemble or context JSON file; ``quantisation_aware``
    wraps a gate in :class:`~mgpi_agent.groups.fformation.QuantisationAwareGate`; ``single``:
    ``default`` is the shipped single gate whatever the method (the file ``--replace-shipped``
    rewrites, and an ensemble's possible member)."""
    from mgpi_agent.groups.detector import resolve_default_gate, resolve_shipped_gate
    from mgpi_agent.groups.fformation import QuantisationAwareGate
    from mgpi_agent.groups.gate import load_gate
    from mgpi_agent.groups.transfer import CONTEXT_FILE_FORMAT, ContextScorer

    if spec == "pose-only":
        if quantisation_aware:
            raise ValueError("--quantisation-aware needs a gate (the pose-only baseline has no orientations)")
        if method not in (None, "dbscan"):
            raise ValueError(f"--method {method} needs a gate: the pose-only baseline is the paper's, DBSCAN on "
                             "distances (leave --method out)")
        return None
    if spec == "gcff" or spec.startswith("gcff:"):
        if quantisation_aware:
            raise ValueError("--quantisation-aware applies to a KPM gate, not GCFF")
        return _gcff(spec)
    path = Path(spec)
    if spec != "default" and path.is_file() and f'"{CONTEXT_FILE_FORMAT}"' in path.read_text()[:200]:
        if quantisation_aware:
            raise ValueError(f"{spec}: --quantisation-aware applies to a KPM gate, not a context scorer")
        return ContextScorer.load(path)
    if spec == "default":
        gate = resolve_shipped_gate() if single else resolve_default_gate(method)
    else:
        gate = load_gate(path)
    return QuantisationAwareGate(gate) if quantisation_aware else gate


def _gcff(spec: str) -> Any:
    """``gcff`` (its label-free setting), ``gcff:settings`` (each sequence's own
    settings_gc.mat) or ``gcff:STRIDE,MDL[,UNITS_PER_METRE]``."""
    from mgpi_agent.groups.gcff import GCFF, SettingsFileGCFF

    if spec == "gcff":
        return GCFF()
    if spec == "gcff:settings":
        return SettingsFileGCFF()
    try:
        values = [float(v) for v in spec.removeprefix("gcff:").split(",")]
    except ValueError:
        values = []
    if len(values) not in (2, 3):
        raise ValueError(f"--gate {spec}: expected gcff:STRIDE,MDL or gcff:STRIDE,MDL,UNITS_PER_METRE "
                         "(e.g. gcff:70,30000 for Cocktail Party's published setting, in centimetres)")
    return GCFF(*values)


def _add_gate_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--gate", default="default",
                        help="'default' (the default detector's gate ensemble; with --method dbscan, fformation or "
                        "adaptive the single shipped gate), 'pose-only', 'gcff' (GCFF, its label-free setting), "
                        "'gcff:settings' (score: GCFF with each .mat sequence's own settings_gc.mat, its "
                        "authors' setting) or 'gcff:STRIDE,MDL[,UNITS_PER_METRE]' (GCFF with its stride and group cost in units of "
                        "UNITS_PER_METRE per metre, default 100: centimetres, whatever the files' own units, "
                        "which --scale gives), or a gate (a gate ensemble, or a context scorer) JSON file")
    parser.add_argument("--method", choices=CLUSTERINGS, default=None,
                        help="clustering: DBSCAN (the paper's), average linkage, or fformation (average "
                        "distances merging only into groups with an empty o-space, quantisation-aware "
                        "gate distances), or adaptive (the average-linkage dendrogram cut per frame where "
                        "the frame's silhouette is highest, up to the threshold); default: the gate's "
                        "stored default detector (the shipped gate: average linkage), pose-only: dbscan")
    parser.add_argument("--quantisation-aware", action="store_true",
                        help="average the gate over the orientation error of frames whose orientations lie "
                        "on a 4- or 8-direction grid (detected per frame; --method fformation always does)")


# --------------------------------------------------------------------------- detect


def _check_outputs(args: argparse.Namespace, read: str | None) -> None:
    """Refuse an output (``--out``, ``--json``) that is the input ``read`` or an existing
    recording's own file (``people.csv``, ``groups.csv``, the ``.mat`` files, in a folder that
    holds a ``people.csv`` or a ``features.mat``): writing there would replace the user's data,
    not add to it. A ``groups.csv`` this command wrote before, in a folder of results, is
    written again."""
    from mgpi_agent.groups.frames import FEATURES_FILE, GROUPS_CSV, MAT_FILES, PEOPLE_CSV

    for flag in ("--out", "--json"):
        value = getattr(args, flag[2:], None)
        if not value:
            continue
        path = Path(value).expanduser()
        if read is not None and path.exists() and path.resolve() == Path(read).expanduser().resolve():
            raise ValueError(f"{flag} {value} is the file this command reads: give another file to write")
        folder = path.parent
        a_recording = (folder / PEOPLE_CSV).is_file() or (folder / FEATURES_FILE).is_file()
        if path.is_file() and path.name.lower() in (PEOPLE_CSV, GROUPS_CSV, *MAT_FILES) and a_recording:
            raise ValueError(f"{flag} {value}: that is a recording's own {path.name}, which writing would replace: "
                             "give another file (e.g. detected_groups.csv, or a .json)")


def run_detect(args: argparse.Namespace) -> int:
    from mgpi_agent.groups.detector import DEFAULT_POSE_EPS, GroupDetector, stored_detector
    from mgpi_agent.groups.frames import Frame

    _check_outputs(args, args.scene)
    if Path(args.scene).is_dir():
        return _detect_recording(args)
    for option in ("out", "temporal_window"):
        if getattr(args, option) is not None:
            raise ValueError(f"--{option.replace('_', '-')} applies to a recording (a folder with people.csv), "
                             f"not to the scene file {args.scene}")
    positions, orientations, ids = read_scene(args.scene, args.orientation)
    if args.scale not in (None, AUTO_SCALE):
        from mgpi_agent.groups.frames import check_scale

        positions = positions / check_scale(args.scale)
    (scene,), args.scale = _in_metres([Frame(positions, orientations, np.asarray(ids, dtype=object), [])],
                                      args.scale, args.scene)
    (scene,) = _in_radians([scene], args.degrees, args.scene)
    positions, orientations = scene.positions, scene.orientations
    gate = _load_gate(args.gate, args.quantisation_aware, args.method)
    if gate is None:
        detector = GroupDetector.from_pose_only(args.eps if args.eps is not None else DEFAULT_POSE_EPS)
    else:
        if args.eps is None:
            _check_stored(gate, stored_detector(gate, args.method)[0], args.gate)
        detector = GroupDetector(gate, args.eps, method=args.method)
    groups = detector.groups(positions, orientations, ids) if len(ids) else []
    if not groups:
        print(f"{args.scene}: no people in the scene, so no group")
    for k, group in enumerate(groups):
        print(f"group {k}: {' '.join(map(str, group))}")
    _report(args, {"scene": str(args.scene), "gate": args.gate, "method": detector.method,
                   "eps": detector.eps, "groups": groups})
    return 0


def _detect_recording(args: argparse.Namespace) -> int:
    """``mgpi groups detect FOLDER``: every frame of a recording, written as a groups.csv."""
    from mgpi_agent.groups.detector import labels_to_groups
    from mgpi_agent.groups.frames import GROUPS_CSV, read_recording
    from mgpi_agent.groups.temporal import TEMPORAL_WINDOW, detect_groups_over_time

    keys, frames, note = read_recording(args.scene, _read_scale(args.scale), args.orientation)
    if note:
        print(note, file=sys.stderr)
    frames, args.scale = _in_metres(frames, args.scale, args.scene)
    frames = _in_radians(frames, args.degrees, args.scene)
    gate = _load_gate(args.gate, args.quantisation_aware, args.method)
    if gate is None:
        raise ValueError("detecting over a recording needs a gate (the pose-only baseline is per frame: "
                         "give it a scene file)")
    window = TEMPORAL_WINDOW if args.temporal_window is None else args.temporal_window
    labels = detect_groups_over_time([f.positions for f in frames], [f.orientations for f in frames],
                                     [f.person_ids for f in frames], gate, args.eps, method=args.method,
                                     window=window, sequences=[f.sequence for f in frames])
    rows, sizes = [], []
    for key, frame, frame_labels in zip(keys, frames, labels, strict=True):
        groups = labels_to_groups(frame_labels, frame.person_ids, min_size=2)
        if not groups:  # everyone alone: "frame,," keeps the frame in the file, as an annotation would
            rows.append((key, "", ""))
        for group, members in enumerate(groups):
            sizes.append(len(members))
            rows.extend((key, group, person) for person in members)
    out = Path(args.out) if args.out else Path(args.scene) / f"detected_{GROUPS_CSV}"
    text = io.StringIO()
    writer = csv.writer(text)
    writer.writerow(["frame", "group", "id"])
    writer.writerows(rows)
    write_text(out, text.getvalue())
    mean = f", {np.mean(sizes):.2f} people on average" if sizes else ""
    print(f"{len(frames)} frames, {sum(len(f.person_ids) for f in frames)} person-frames: {len(sizes)} groups "
          f"of two or more{mean} (temporal window {window}); wrote {out}")
    _report(args, {"recording": str(args.scene), "gate": args.gate, "scale": args.scale, "temporal_window": window,
                   "out": str(out),
                   "frames": len(frames), "groups": len(sizes)})
    return 0


# --------------------------------------------------------------------------- score


def _scored_sets(args: argparse.Namespace) -> tuple[dict[str, list[Any]], dict[str, str]]:
    """The frames to score: a user's annotated folder, else the three public data sets."""
    from mgpi_agent.groups import evaluation as ev
    from mgpi_agent.groups.frames import load_annotated

    if args.path is None:
        if args.scale is not None:
            raise ValueError("--scale applies to an annotated folder PATH (the public data sets "
                             "have their own scales)")
        return ev.load_real_frames(args.data_dir), dict(ev.DATASET_LABELS)
    frames, note = load_annotated(args.path, _read_scale(args.scale), args.orientation)
    if note:
        print(note, file=sys.stderr)
    frames, args.scale = _in_metres(frames, args.scale, args.path)
    frames = _in_radians(frames, args.degrees, args.path)
    if not frames:
        raise ValueError(f"{args.path}: no annotated frame")
    name = Path(args.path).expanduser().resolve().name or "frames"
    return {name: frames}, {name: name}


#: ``--scale auto``: read a recording at the scale its own spacing suggests (``frames.spacing_scale``).
AUTO_SCALE = "auto"


def _scale_option(text: str) -> float | str:
    """``--scale``: a positive number of units per metre, or ``auto``."""
    if text.strip().lower() == AUTO_SCALE:
        return AUTO_SCALE
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected units per metre (1 = metres, 100 = centimetres) or "
                                         f"'auto', got {text!r}") from None
    if not (np.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"units per metre must be a positive number, got {text!r}")
    return value


def _read_scale(scale: float | str | None) -> float:
    """The scale the files are read at before :func:`_in_metres` (which applies a guessed one)."""
    return 1.0 if scale in (None, AUTO_SCALE) else float(scale)


def _in_metres(frames: list[Any], scale: float | str | None, where: str) -> tuple[list[Any], float]:
    """``frames`` read at ``scale`` units per metre; with no ``--scale`` given, a folder whose
    spacing is implausible in metres is read in the power of ten of units that makes it
    plausible (centimetres read as metres would score as if everyone stood alone), or, when
    none does (pixels, feet), at the scale that puts its typical spacing at a conversation's,
    and says so; ``--scale auto`` reads it at that scale in any case. Sequences that look like different units are refused (one scale
    reads them all). Returns the frames and the scale they were read at."""
    import dataclasses

    from mgpi_agent.groups.frames import (
        TYPICAL_SPACING_M,
        is_power_of_ten,
        mixed_units_note,
        one_units_guess,
        spacing_scale,
        typical_spacing,
        units_warning,
    )

    said = None
    if scale == AUTO_SCALE:
        spacing = typical_spacing(frames)
        if spacing is None:  # nobody has a neighbour: no distance to read, and none to detect with
            return frames, 1.0
        if spacing <= 0:
            raise ValueError(f"{where}: --scale auto reads the units from how far people stand apart, but they "
                             "stand on one another; pass --scale UNITS_PER_METRE")
        scale = spacing_scale(spacing)
        said = (f"{where}: conversation partners stand about {spacing:.3g} units apart: read at --scale {scale:g} "
                f"(--scale auto: {TYPICAL_SPACING_M} m apart)")
    elif scale is None:
        scale = one_units_guess(frames, where)
        if scale != 1.0:
            how = (f"{scale:g} units per metre" if is_power_of_ten(scale) else
                   f"no power of ten of metres fits: the scale at which they stand {TYPICAL_SPACING_M} m apart; "
                   "pixels, feet or inches?")
            said = (f"{where}: conversation partners stand about {typical_spacing(frames):.3g} units apart, "
                    f"implausible in metres: read at --scale {scale:g} ({how}); pass --scale UNITS_PER_METRE "
                    "to read other units (--scale 1: metres)")
    if said:  # the files were read at 1 unit per metre: read them at the scale chosen from them
        print(said, file=sys.stderr)
        frames = [dataclasses.replace(f, positions=f.positions / scale) for f in frames]
    message = units_warning(frames, scale, where)  # given, or guessed: still implausible (feet, inches)
    if message:
        print(message, file=sys.stderr)
    mixed = mixed_units_note(frames)
    if mixed:
        print(f"{where}: {mixed}", file=sys.stderr)
    return frames, scale


def _in_radians(frames: list[Any], degrees: bool, where: str) -> list[Any]:
    """``frames`` with orientations in radians: converted from degrees with ``--degrees``, else
    as read, with a note when they look like degrees."""
    import dataclasses

    from mgpi_agent.groups.frames import degrees_note

    if degrees:
        values = np.abs(np.concatenate([np.ravel(f.orientations) for f in frames])) if frames else np.zeros(0)
        if values.size >= 10 and values.max() <= 2 * np.pi + 1e-6:  # degrees would pass one turn somewhere
            print(f"{where}: --degrees, but every orientation lies within 2 pi ({values.max():.3g} at most): these "
                  "look like radians already; leave --degrees out if they are", file=sys.stderr)
        return [dataclasses.replace(f, orientations=np.deg2rad(f.orientations)) for f in frames]
    note = degrees_note([f.orientations for f in frames])
    if note:
        print(f"{where}: {note}", file=sys.stderr)
    return frames


def _choose_eps(args: argparse.Namespace, gate: Any, real: dict[str, list[Any]],
                info: dict[str, Any], matrices: dict[str, list[Any]] | None = None,
                ) -> tuple[float | dict[str, float], str]:
    """eps by ``--eps`` or ``--protocol-eps``; returns it and the choice's name. The choices
    that read the scored frames (``cv``, ``best``, ``best-per-set``) read them through
    ``matrices`` (steadied over the temporal window) when given."""
    from mgpi_agent.groups import evaluation as ev
    from mgpi_agent.groups.detector import stored_detector
    from mgpi_agent.groups.transfer import threshold_frames

    fn = ev.pose_distances if gate is None else ev.gate_distances(gate, args.method)
    grid = ev.POSE_EPS_GRID if gate is None else ev.GATE_EPS_GRID
    method = args.method
    choice = args.protocol_eps
    if args.eps is not None:
        return args.eps, "given"
    if choice in ("simulated", "wide"):
        config = _protocol_config(args)
        frames = (threshold_frames(args.threshold_scenes) if choice == "wide" else
                  ev.simulate_group_frames(config.eps_scenarios, config.eps_episodes, config.eps_steps,
                                           config.eps_stride, layout_seed=1))
        eps, curve = ev.eps_on_simulated(fn, frames, grid, method=method)
        info["simulated_frames"] = len(frames)
        info["simulated_f1_curve"] = dict(zip(map(float, grid), map(float, curve), strict=True))
        return eps, choice
    if choice == "cv":
        if len(real) < 2:
            raise ValueError("--protocol-eps cv needs several data sets (it chooses each set's eps "
                             "on the others); use simulated, stored, best or --eps for one folder")
        return ev.eps_cross_validated(fn, real, grid, matrices=matrices, method=method), choice
    if choice == "best":
        return ev.eps_best_on_scored(fn, real, grid, matrices=matrices, method=method), choice
    if choice == "best-per-set":
        return ev.eps_best_per_set(fn, real, grid, matrices=matrices, method=method), choice
    if gate is None:
        raise ValueError("--protocol-eps stored needs a gate (pose-only stores no eps)")
    _check_stored(gate, method, args.gate)
    return stored_detector(gate, method)[1], choice


def _check_stored(gate: Any, method: str | None, spec: str) -> None:
    """Refuse a gate that stores no threshold for ``method`` (a fresh ensemble): the fallback
    was chosen for no gate, and scoring it as 'stored' would say otherwise."""
    from mgpi_agent.groups.detector import stores_threshold

    if not stores_threshold(gate, method):
        raise ValueError(f"{spec} stores no threshold for {method} clustering: choose one with `mgpi groups "
                         f"choose-threshold --gate {spec} --out FILE` (label-free), or give --eps or "
                         "--protocol-eps wide")


def _units_per_metre(args: argparse.Namespace, real: dict[str, list[Any]]) -> dict[str, float]:
    """The units per metre each scored set's files hold: the folder's scale, or the public sets' own."""
    from social_party_env.layouts.datasets import DATASET_SCALES

    if args.path is not None:
        return {name: float(args.scale) for name in real}
    return {name: DATASET_SCALES[name] for name in real}


def _sequence_gcffs(gate: Any, real: dict[str, list[Any]],
                    units_per_metre: dict[str, float]) -> dict[str, Any]:
    """``--gate gcff:settings``: each scored sequence's GCFF, read from its settings file once."""
    gcffs = {}
    for name, frames in real.items():
        for sequence in dict.fromkeys(f.sequence for f in frames):
            if not sequence:
                raise ValueError(f"{name}: --gate gcff:settings needs .mat sequence folders (their "
                                 "settings_gc.mat); a CSV folder has none: give gcff:STRIDE,MDL")
            gcffs[sequence] = gate.for_sequence(sequence, units_per_metre[name])
    return gcffs


def _settings_matrices(gcffs: dict[str, Any], real: dict[str, list[Any]],
                       window: int) -> tuple[dict[str, list[Any]], float]:
    """:func:`evaluation.recording_matrices` with each sequence's own GCFF (sequences are
    steadied apart anyway: frames of two sequences are never neighbours)."""
    import time

    from mgpi_agent.groups import evaluation as ev

    started = time.perf_counter()
    matrices: dict[str, list[Any]] = {}
    for name, frames in real.items():
        out: list[Any] = [None] * len(frames)
        for sequence, gcff in gcffs.items():
            ks = [k for k, frame in enumerate(frames) if frame.sequence == sequence]
            if ks:
                part, _ = ev.recording_matrices(gcff.distance_matrix, {sequence: [frames[k] for k in ks]}, window)
                for k, matrix in zip(ks, part[sequence], strict=True):
                    out[k] = matrix
        matrices[name] = out
    return matrices, (time.perf_counter() - started) / max(1, sum(len(f) for f in real.values()))


def _adaptive_options(args: argparse.Namespace) -> dict[str, float] | None:
    """``--lower`` / ``--guard`` of the adaptive cut (``None``: the module's, chosen on wide scenes)."""
    given = {k: v for k, v in (("lower", args.lower), ("guard", args.guard)) if v is not None}
    if not given:
        return None
    if args.method != "adaptive":
        raise ValueError("--lower and --guard apply to --method adaptive")
    if args.eps is None and args.protocol_eps != "stored":
        raise ValueError("--lower and --guard score one setting: use them with --eps or --protocol-eps stored")
    return given


def run_score(args: argparse.Namespace) -> int:
    from mgpi_agent.groups import evaluation as ev
    from mgpi_agent.groups.detector import stored_detector
    from mgpi_agent.groups.gcff import SettingsFileGCFF

    _check_outputs(args, args.path)
    gate = _load_gate(args.gate, args.quantisation_aware, args.method)
    args.method = "dbscan" if gate is None else stored_detector(gate, args.method)[0]
    if args.protocol_eps is None:  # the detector as shipped: the gate's stored threshold
        args.protocol_eps = "simulated" if gate is None else "stored"
    if isinstance(gate, SettingsFileGCFF) and (args.protocol_eps != "stored" or args.eps is not None
                                               or args.method != "average"):
        raise ValueError("--gate gcff:settings is GCFF as its authors ran it (its groups, cut as stored): "
                         "give it no --eps, --method or --protocol-eps")
    if args.temporal_window is None:
        from mgpi_agent.groups.temporal import TEMPORAL_WINDOW

        args.temporal_window = TEMPORAL_WINDOW
    real, labels = _scored_sets(args)
    info: dict[str, Any] = {"gate": args.gate, "method": args.method, "protocol_eps": args.protocol_eps,
                            "quantisation_aware": args.quantisation_aware or args.method == "fformation",
                            "path": args.path, "scale": args.scale, "orientation": args.orientation}
    options = _adaptive_options(args)
    info["adaptive"] = options
    fn = ev.pose_distances if gate is None else ev.gate_distances(gate, args.method)
    if isinstance(gate, SettingsFileGCFF):
        gcffs = _sequence_gcffs(gate, real, _units_per_metre(args, real))
        matrices, seconds = _settings_matrices(gcffs, real, args.temporal_window)
        info["gcff_settings"] = {sequence: {"stride": g.stride, "mdl": g.mdl, "units_per_metre": g.units_per_metre}
                                 for sequence, g in gcffs.items()}
    else:
        matrices, seconds = ev.recording_matrices(fn, real, args.temporal_window)
    info["temporal_window"] = args.temporal_window
    eps, choice = _choose_eps(args, gate, real, info, matrices)
    if options and options.get("lower", 0.0) >= min(eps.values() if isinstance(eps, dict) else [eps]):
        raise ValueError(f"--lower {options['lower']:g} is at or above the cut's threshold ({eps}): the adaptive cut "
                         "chooses among the cuts between the two; give a lower one")
    result = ev.score_real(fn, real, eps, matrices=matrices, method=args.method, options=options)
    result.seconds_per_frame = seconds
    label = " (UPPER BOUND: eps chosen on the scored frames)" if choice.startswith("best") else ""
    over = f", distances steadied over {args.temporal_window} frame(s) each side" if args.temporal_window else ""
    print(f"{args.gate}, {args.method}{over}, threshold {choice}{label}: {json.dumps(result.eps)}")
    print("| data set | frames | P (T=1) | R (T=1) | F1 (T=1) | F1 (T=2/3) |\n|---|---|---|---|---|---|")
    names = [*labels, "mean"] if len(real) > 1 else list(labels)
    for name in names:
        s, s2 = result.scores["T=1"][name], result.scores["T=2/3"][name]
        print(f"| {labels.get(name, 'mean')} | {s.n_frames} | {s.precision:.3f} | {s.recall:.3f} | "
              f"{s.f1:.3f} | {s2.f1:.3f} |")
    print(f"{result.seconds_per_frame * 1e3:.3f} ms per frame (distances{' and steadying' if over else ''})")
    _report(args, {**info, "eps_choice": choice, **result.to_dict()})
    return 0


def run_convert(args: argparse.Namespace) -> int:
    from mgpi_agent.groups.frames import mat_to_csv

    people, groups = mat_to_csv(args.mat_folder, args.out, args.orientation)
    print(f"wrote {people} and {groups}")
    return 0


# --------------------------------------------------------------------------- table


def _protocol_config(args: argparse.Namespace) -> Any:
    """The :class:`ProtocolConfig` of a command's options (those not given keep their defaults)."""
    from mgpi_agent.groups.protocols import ProtocolConfig

    return from_args(args, ProtocolConfig())


def run_table(args: argparse.Namespace) -> int:
    from mgpi_agent.grids import train_gates
    from mgpi_agent.groups.protocols import run_protocols

    config = _protocol_config(args)
    train_gates(config, args.work, launch_config(args))  # issue 12 hook: every gate through the launcher
    results = run_protocols(config, args.work, figure=args.figure,
                            log=lambda m: print(m, file=sys.stderr, flush=True))
    results["command"] = "mgpi " + shlex.join(sys.argv[1:]) if sys.argv else ""
    print(results["markdown"])
    if args.markdown:
        write_text(args.markdown, results["markdown"])
    _report(args, results)
    return 0


# --------------------------------------------------------------------------- train-default


def train_default_out(args: argparse.Namespace) -> Path:
    """Where ``train-default`` writes: ``--out``, the shipped file with
    ``--replace-shipped``, else ``WORK/gate.json`` (the shipped weights stay untouched)."""
    from mgpi_agent.groups.gate import DEFAULT_GATE_PATH

    if args.replace_shipped:
        if args.out is not None:
            raise ValueError("give either --out or --replace-shipped, not both")
        return DEFAULT_GATE_PATH
    return Path(args.out) if args.out is not None else Path(args.work) / "gate.json"


def run_train_default(args: argparse.Namespace) -> int:
    from mgpi_agent.groups import evaluation as ev
    from mgpi_agent.groups.protocols import train_gate

    config = _protocol_config(args)
    started = time.perf_counter()
    work = Path(args.work)
    gate = train_gate(work, "default", [("procedural", config.procedural_layouts)], args.scenario,
                      args.seed, config, {"protocol": "label-free"})
    frames = ev.simulate_group_frames(config.eps_scenarios, config.eps_episodes, config.eps_steps,
                                      config.eps_stride, layout_seed=1, seed=config.demo_seed, rules=config.rules)
    fn = ev.gate_distances(gate)
    eps, curve = ev.eps_on_simulated(fn, frames, ev.GATE_EPS_GRID)
    command = "mgpi " + shlex.join(sys.argv[1:]) if sys.argv[1:2] == ["groups"] else args.command_text
    metadata = {
        **{k: v for k, v in gate.metadata.items() if k != "identity"},
        "training": gate.metadata.get("identity"),
        "command": command,
        "seed": args.seed,
        "scenario": args.scenario,
        "protocol": "label-free: demonstrations on procedural scenes only; eps by best F1 (T=1) on "
                    "simulated procedural episodes (layout seed 1); no real annotation used",
        "eps": eps,
        "eps_simulated_f1": float(curve.max()),
        "eps_frames": len(frames),
        "eps_scenarios": list(config.eps_scenarios),
        "seconds": round(time.perf_counter() - started, 1),
    }
    out = gate.with_metadata(**metadata).save(train_default_out(args))
    print(f"wrote {out}: eps {eps:g} (simulated F1 {curve.max():.3f} on {len(frames)} frames)")
    if curve.max() < USEFUL_GATE_F1:
        print(f"warning: at every threshold this gate finds almost no group of the simulated frames (best F1 "
              f"{curve.max():.3f}), so its eps {eps:g} means nothing: it learned too little; train it longer "
              "(more --epochs, --samples-per-epoch or --procedural-layouts; docs/groups.md, 'How the shipped gate "
              "was trained', gives the shipped gate's budget)", file=sys.stderr)
    _report(args, {"out": str(out), **metadata})
    return 0


#: A gate whose best F1 on the simulated frames is below this has learned next to nothing (the
#: shipped gates reach 0.5 to 0.9 there): said, since its threshold is then arbitrary.
USEFUL_GATE_F1 = 0.1


# --------------------------------------------------------------------------- parser


def _add_data_dir(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data-dir", default=None,
                        help="folder of the public data sets (default: $SOCIAL_PARTY_DATA)")


#: the ProtocolConfig fields of the simulated episodes a label-free eps is chosen on
_EPS_FRAMES = ("eps_scenarios", "eps_episodes", "eps_steps", "eps_stride")
#: ProtocolConfig fields `train-default` has no use for (it trains one gate, label-free)
_NOT_FOR_TRAIN_DEFAULT = ("protocols", "scenarios", "seeds", "other_seeds", "real_layouts", "loo_procedural",
                          "over_time_episodes", "over_time_steps", "include_default_gate", "data_dir")


def _add_protocol_fields(parser: argparse.ArgumentParser, only: tuple[str, ...] | None = None,
                         exclude: tuple[str, ...] = ()) -> None:
    """Options of :class:`ProtocolConfig`'s fields (``only`` those, or all but ``exclude``), declared
    once there; :func:`_protocol_config` reads them back."""
    import dataclasses

    from mgpi_agent.groups.protocols import ProtocolConfig

    if only is not None:
        exclude = tuple(f.name for f in dataclasses.fields(ProtocolConfig) if f.name not in only)
    add_options(parser, ProtocolConfig, ProtocolConfig(), exclude=exclude)


def _number_within(low: float, high: float, closed: bool, what: str, note: str = "") -> Any:
    """An ``argparse`` type: a number in ``(low, high)`` (``closed``: ``[low, high]``), refused
    as ``what`` otherwise."""
    shown = f"[{low:g}, {high:g}]" if closed else f"({low:g}, {high:g})"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number in {shown}, got {text!r}") from None
        if not (low <= value <= high if closed else low < value < high):
            raise argparse.ArgumentTypeError(f"expected {what} in {shown}{note}, got {value:g}")
        return value

    return parse


#: ``--eps``, ``--lower``: the detectors' distances lie in [0, 1] (the gate's 1 - affinity,
#: pose-only's fraction of the frame's largest distance), so a threshold is in (0, 1).
_distance_threshold = _number_within(0.0, 1.0, False, "a threshold", " (distances lie in [0, 1])")
#: ``--guard``: a silhouette score.
_silhouette = _number_within(-1.0, 1.0, True, "a silhouette score")


def _add_degrees(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--degrees", action="store_true",
                        help="the files' orientations are in degrees (default: radians; a recording whose "
                        "orientations look like degrees is said so on stderr)")


def _frames_each_side(text: str) -> int:
    """``--temporal-window``: a whole number of frames >= 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number of frames, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected 0 or more frames, got {value}")
    return value


def _add_detect(actions: argparse._SubParsersAction) -> None:
    detect = actions.add_parser(
        "detect", formatter_class=Formatter, help="the groups of a scene file, or of every frame of a recording",
        description="Groups of one scene, or of a recording. SCENE is a CSV with header x,y,orientation[,id] "
        "(metres, metres, radians, 0 = +x, counter-clockwise) or a JSON list of {x, y, orientation[, id]} "
        "objects (or {\"people\": [...]}): prints one line per group, singletons included. Or SCENE is a "
        "folder with people.csv (frame,id,x,y,orientation; no annotation needed): every frame, steadied by "
        "its neighbours (--temporal-window), written as frame,group,id rows (groups of two or more) to --out.",
    )
    detect.add_argument("scene", help="scene file (.csv or .json), or a recording folder with people.csv")
    detect.add_argument("--out", default=None,
                        help="a recording's groups CSV to write (default: FOLDER/detected_groups.csv)")
    detect.set_defaults(out_is_file=True)  # checked before the work (mgpi_agent.cli)
    detect.add_argument("--scale", type=_scale_option, default=None, metavar="UNITS_PER_METRE",
                        help="the file's units per metre (1 = metres, 100 = centimetres), or 'auto': the scale at "
                        "which people stand a conversation's distance apart, 0.7 m; default: metres, and for an "
                        "implausible spacing the power of ten that makes it plausible, else (pixels, feet) "
                        "'auto' (said on stderr)")
    _add_degrees(detect)
    detect.add_argument("--orientation", choices=("head", "body"), default=None,
                        help="the orientation column to read where the file has head and body ones (default head)")
    detect.add_argument("--temporal-window", type=_frames_each_side, default=None, metavar="FRAMES",
                        help="a recording: frames on each side that steady each frame's distances "
                        "(default: the shipped detector's; 0: frame by frame)")
    _add_gate_options(detect)
    detect.add_argument("--eps", type=_distance_threshold, default=None,
                        help="clustering threshold (unitless distance); default: the gate's stored one "
                        "(pose-only: 0.2 of the frame's largest distance)")
    _add_json(detect)
    detect.set_defaults(func=run_detect)


def _add_score(actions: argparse._SubParsersAction) -> None:
    score = actions.add_parser(
        "score", formatter_class=Formatter, help="score a detector on annotated frames",
        description="P/R/F1 at T=1 and T=2/3 on an annotated folder PATH (plain text: people.csv + "
        "groups.csv; or features.mat + groundtruth.mat, see docs/groups.md), or without PATH on "
        "Synthetic, Coffee Break (119 frames pooled) and Cocktail Party and their mean. eps: "
        "'simulated' = best F1 on simulated procedural episodes (label-free), 'wide' = best F1 on "
        "held-out wide procedural scenes (label-free), 'stored' = the gate's stored threshold, 'cv' = per data set, best on the others, 'best' = one eps best on the scored "
        "frames, 'best-per-set' = per data set, best on its scored frames (the paper's protocol); "
        "both 'best' choices are UPPER BOUNDS, not results.",
    )
    score.add_argument("path", nargs="?", default=None,
                       help="annotated folder to score (default: the three public data sets)")
    score.add_argument("--scale", type=_scale_option, default=None, metavar="UNITS_PER_METRE",
                       help="the folder's units per metre (1 = metres, 100 = centimetres), or 'auto': the scale "
                       "at which people stand a conversation's distance apart, 0.7 m; default: metres, and for "
                       "an implausible spacing the power of ten that makes it plausible, else (pixels, feet) "
                       "'auto' (said on stderr)")
    _add_degrees(score)
    score.add_argument("--orientation", choices=("head", "body"), default=None,
                       help="which orientation to read where the files hold both (5-column .mat "
                       "rows [id, x, y, head, body], or head and body CSV columns; default head)")
    _add_gate_options(score)
    score.add_argument("--threshold-scenes", type=int, default=400,
                       help="--protocol-eps wide: held-out wide procedural scenes the threshold is chosen on")
    score.add_argument("--protocol-eps", choices=("simulated", "wide", "stored", "cv", "best", "best-per-set"),
                       default=None, help="how eps is chosen (default: stored, the detector as shipped; "
                       "simulated for --gate pose-only, which stores none)")
    score.add_argument("--temporal-window", type=_frames_each_side, default=None, metavar="FRAMES",
                       help="steady each frame's distances by their median over this many frames on each "
                       "side in which both people stand still (the folder's frames in time order; 0: frame "
                       "by frame; default: the shipped detector's, mgpi_agent.groups.temporal.TEMPORAL_WINDOW; "
                       "docs/groups.md, 'Over a recording')")
    score.add_argument("--eps", type=_distance_threshold, default=None,
                       help="use this eps, in (0, 1) like the distances (overrides --protocol-eps)")
    score.add_argument("--lower", type=_distance_threshold, default=None,
                       help="--method adaptive: the lowest cut tried (default: ADAPTIVE_LOWER, chosen on wide "
                       "simulated scenes)")
    score.add_argument("--guard", type=_silhouette, default=None,
                       help="--method adaptive: the score of everyone alone / everyone together (default: "
                       "ADAPTIVE_GUARD)")
    _add_protocol_fields(score, only=_EPS_FRAMES)
    _add_data_dir(score)
    _add_json(score)
    score.set_defaults(func=run_score)


def _add_convert(actions: argparse._SubParsersAction) -> None:
    convert = actions.add_parser(
        "convert", formatter_class=Formatter, help="write a .mat folder as people.csv + groups.csv",
        description="Convert an annotated folder in the .mat format (features.mat + groundtruth.mat, "
        "or sub-folders of them, pooled) to the plain-text format: OUT/people.csv "
        "(frame,id,x,y,orientation, in the data's own units) and OUT/groups.csv (frame,group,id).",
    )
    convert.add_argument("mat_folder", help="folder holding features.mat + groundtruth.mat")
    convert.add_argument("out", help="folder to write people.csv and groups.csv to")
    convert.add_argument("--orientation", choices=("head", "body"), default=None,
                         help="for 5-column rows [id, x, y, head, body]: which orientation (default head)")
    convert.set_defaults(func=run_convert)


def _add_table(actions: argparse._SubParsersAction) -> None:
    table = actions.add_parser(
        "table", formatter_class=Formatter, help="the three protocols x scenarios x seeds, as Markdown",
        description="Train the gates of the label-free, leave-one-data-set-out and paper protocols "
        "(static and dynamic, several seeds), score them on the real data sets and write the table. "
        "Demonstrations, training runs and gates are cached in --work: a rerun resumes. Defaults are "
        "the full paper-sized version (days on a laptop CPU).",
    )
    table.add_argument("--work", required=True, help="cache folder (demos/, runs/, results.json, table.md)")
    table.add_argument("--markdown", default=None, help="also write the table to this Markdown file")
    table.add_argument("--figure", default=None,
                       help="PNG of F1 vs step over dynamic episodes (default: WORK/over_time.png)")
    _add_protocol_fields(table)
    add_launch_options(table)  # gates and demonstrations through the launcher
    _add_json(table)
    table.set_defaults(func=run_table)


def _add_train_default(actions: argparse._SubParsersAction) -> None:
    default = actions.add_parser(
        "train-default", formatter_class=Formatter, help="train a default gate (label-free)",
        description="Train MGpi on procedural demonstrations only, copy its KPM gate, choose eps on "
        "simulated episodes, and write the gate JSON with its metadata (command, seed, protocol, eps) "
        "to --out (default WORK/gate.json). Use it with `--gate FILE`; --replace-shipped overwrites "
        "the package's shipped default gate instead.",
    )
    from mgpi_agent.groups.gate import DEFAULT_GATE_PATH

    default.add_argument("--work", default="runs/groups_default",
                         help="cache folder of the demonstrations and the training run (a rerun resumes)")
    default.add_argument("--out", default=None, help="gate JSON file to write (default: WORK/gate.json)")
    default.set_defaults(out_is_file=True)  # checked before the work (mgpi_agent.cli)
    default.add_argument("--replace-shipped", action="store_true",
                         help=f"write the package's shipped default gate ({DEFAULT_GATE_PATH.name})")
    default.add_argument("--seed", type=int, default=0, help="training seed")
    default.add_argument("--scenario", choices=("static", "dynamic"), default="static",
                         help="scenario of the demonstrations")
    _add_protocol_fields(default, exclude=_NOT_FOR_TRAIN_DEFAULT)
    _add_json(default)
    default.set_defaults(func=run_train_default, command_text="")


def run_choose_threshold(args: argparse.Namespace) -> int:
    from mgpi_agent.groups import evaluation as ev
    from mgpi_agent.groups.gate import DEFAULT_GATE_PATH, GateEnsemble, NumpyKPMGate
    from mgpi_agent.groups.transfer import THRESHOLD_SEED, threshold_frames

    if args.replace_shipped == (args.out is not None):
        raise ValueError("give exactly one of --out FILE or --replace-shipped")
    gate = _load_gate(args.gate, single=True)
    if args.replace_shipped and not isinstance(gate, NumpyKPMGate):
        raise ValueError("--replace-shipped rewrites the shipped single gate: give it a KPM gate, not an ensemble "
                         "(store an ensemble's detector with --out FILE)")
    if not isinstance(gate, NumpyKPMGate | GateEnsemble):
        raise ValueError("choose-threshold stores the detector in a KPM gate file: --gate default, a gate or a "
                         "gate ensemble JSON")
    frames = threshold_frames(args.threshold_scenes)
    extra: dict[str, Any] = {}
    if args.method == "fformation":
        threshold, extra = _choose_fformation(gate, frames)
        curve = np.asarray(extra.pop("f1"))
    elif args.method == "adaptive":
        threshold, extra = _choose_adaptive(gate, frames)
        curve = np.asarray(extra.pop("f1"))
    else:
        threshold, curve = ev.eps_on_simulated(ev.gate_distances(gate, args.method), frames, ev.GATE_EPS_GRID,
                                               method=args.method)
    command = "mgpi " + shlex.join(sys.argv[1:]) if sys.argv[1:2] == ["groups"] else ""
    detector = {"method": args.method, "threshold": threshold, "simulated_f1": float(curve.max()), **extra,
                "chosen_on": f"best F1 (T=1) on {len(frames)} held-out wide procedural scenes "
                             f"(layout seed {THRESHOLD_SEED}); no real annotation or layout used",
                "command": command}
    out = gate.with_metadata(default_detector=detector).save(
        DEFAULT_GATE_PATH if args.replace_shipped else args.out)
    print(f"wrote {out}: {args.method}, threshold {threshold:g} (simulated F1 {curve.max():.3f})")
    _report(args, {"out": str(out), **detector})
    return 0


def _choose_fformation(gate: Any, frames: list[Any]) -> tuple[float, dict[str, Any]]:
    """The F-formation detector's o-space fraction and threshold, both on ``frames``; the
    detector uses the module's fraction, so a different choice is reported, not stored."""
    from mgpi_agent.groups import evaluation as ev
    from mgpi_agent.groups import fformation

    fraction, threshold, f1 = ev.choose_fformation(ev.gate_distances(gate, "fformation"), frames)
    print("o-space fraction: best simulated F1 " + ", ".join(
        f"{r:g}: {v:.3f}" for r, v in zip(fformation.OSPACE_FRACTIONS, f1.max(axis=1), strict=True)))
    if fraction != fformation.OSPACE_FRACTION:
        print(f"note: the best o-space fraction here is {fraction:g}; the detector uses "
              f"mgpi_agent.groups.fformation.OSPACE_FRACTION = {fformation.OSPACE_FRACTION:g}", file=sys.stderr)
    return threshold, {"ospace_fraction": fraction, "f1": f1.max(axis=0)}


def _choose_adaptive(gate: Any, frames: list[Any]) -> tuple[float, dict[str, Any]]:
    """The adaptive cut's lower bound, guard and threshold, all on ``frames``; the detector
    uses the module's lower bound and guard, so a different choice is reported, not stored."""
    from mgpi_agent.groups import detector as dt
    from mgpi_agent.groups import evaluation as ev

    lower, guard, threshold, f1 = ev.choose_adaptive(ev.gate_distances(gate, "adaptive"), frames)
    for k, low in enumerate(dt.ADAPTIVE_LOWERS):
        print(f"lower {low:g}: best simulated F1 " + ", ".join(
            f"guard {g:g}: {v:.3f}" for g, v in zip(dt.ADAPTIVE_GUARDS, f1[k].max(axis=1), strict=True)))
    if (lower, guard) != (dt.ADAPTIVE_LOWER, dt.ADAPTIVE_GUARD):
        print(f"note: the best lower bound and guard here are {lower:g} and {guard:g}; the detector uses "
              f"mgpi_agent.groups.detector.ADAPTIVE_LOWER = {dt.ADAPTIVE_LOWER:g} and ADAPTIVE_GUARD = "
              f"{dt.ADAPTIVE_GUARD:g}", file=sys.stderr)
    row, col = dt.ADAPTIVE_LOWERS.index(lower), dt.ADAPTIVE_GUARDS.index(guard)
    return threshold, {"lower": lower, "guard": guard, "f1": f1[row, col]}


def run_ensemble(args: argparse.Namespace) -> int:
    from mgpi_agent.groups.gate import GateEnsemble, NumpyKPMGate

    files = [_member_file(spec) for spec in args.gates]
    repeated = [spec for spec, file in zip(args.gates, files, strict=True) if files.count(file) > 1]
    if repeated:
        raise ValueError(f"an ensemble's members must differ: {', '.join(repeated)} name the same gate file "
                         "(the mean of a gate with itself is that gate)")
    members = [_load_gate(spec, single=True) for spec in args.gates]
    for spec, gate in zip(args.gates, members, strict=True):
        if not isinstance(gate, NumpyKPMGate):
            raise ValueError(f"{spec}: an ensemble's members are KPM gate files (not an ensemble or a context scorer)")
    if len(members) < 2:
        raise ValueError(f"an ensemble needs two or more gates, got {len(members)}")
    command = "mgpi groups ensemble " + shlex.join([*args.gates, "--out", str(args.out)])
    metadata = {"members": list(args.gates), "command": command,
                "protocol": "the mean of label-free gates; choose its detector with `mgpi groups choose-threshold`"}
    out = GateEnsemble(tuple(members), metadata).save(args.out)
    print(f"wrote {out}: the mean of {len(members)} gates (no default detector yet: "
          f"mgpi groups choose-threshold --gate {out} --out FILE)")
    return 0


def _member_file(spec: str) -> Path:
    """The gate file an ensemble member names (``default``: the shipped single gate)."""
    from mgpi_agent.groups.gate import DEFAULT_GATE_PATH

    return Path(DEFAULT_GATE_PATH if spec == "default" else spec).expanduser().resolve()


def run_choose_window(args: argparse.Namespace) -> int:
    from mgpi_agent.groups import evaluation as ev
    from mgpi_agent.groups.detector import stored_detector
    from mgpi_agent.groups.temporal import TEMPORAL_WINDOW, WINDOW_CANDIDATES

    gate = _load_gate(args.gate)
    if gate is None:
        raise ValueError("choose-window needs a gate (pose-only has no stored detector)")
    method, threshold = stored_detector(gate)
    fn = ev.gate_distances(gate, method)
    recordings = ev.simulated_recordings(args.episodes, args.steps, seed=args.seed)
    matrices = [[fn(f.positions, f.orientations) for f in recording] for recording in recordings]
    strides = ev.SIMULATED_STRIDES
    rows = {"all": ev.window_f1(recordings, matrices, threshold, method)}
    for k, stride in enumerate(strides):  # the recordings cycle through the strides
        rows[f"every {stride} steps"] = ev.window_f1(recordings[k::len(strides)], matrices[k::len(strides)],
                                                     threshold, method)
    print(f"{args.gate}: {method} at {threshold:g}; F1 (T=1) on {sum(map(len, recordings))} frames of "
          f"{len(recordings)} simulated recordings, per temporal window (frames each side)")
    print("| recordings | " + " | ".join(map(str, WINDOW_CANDIDATES)) + " |\n|---|" + "---|" * len(WINDOW_CANDIDATES))
    for name, f1 in rows.items():
        print(f"| {name} | " + " | ".join(f"{f1[w]:.3f}" for w in WINDOW_CANDIDATES) + " |")
    print(f"the detector's window: mgpi_agent.groups.temporal.TEMPORAL_WINDOW = {TEMPORAL_WINDOW}")
    _report(args, {"gate": args.gate, "method": method, "threshold": threshold, "episodes": args.episodes,
                   "steps": args.steps, "seed": args.seed, "f1": {n: {str(w): v for w, v in r.items()}
                                                                     for n, r in rows.items()}})
    return 0


def run_choose_gcff(args: argparse.Namespace) -> int:
    from mgpi_agent.groups import evaluation as ev
    from mgpi_agent.groups.gcff import GCFF
    from mgpi_agent.groups.transfer import threshold_frames

    frames = threshold_frames(args.threshold_scenes)
    stride, mdl, f1 = ev.choose_gcff(frames)
    print(f"GCFF F1 (T=1) on {len(frames)} held-out wide simulated scenes, in centimetres: stride (rows) x mdl")
    print("| stride \\ mdl | " + " | ".join(f"{m:g}" for m in ev.GCFF_MDLS_CM2) + " |\n|---|"
          + "---|" * len(ev.GCFF_MDLS_CM2))
    for s, row in zip(ev.GCFF_STRIDES_CM, f1, strict=True):
        print(f"| {s:g} | " + " | ".join(f"{v:.3f}" for v in row) + " |")
    default = GCFF()
    print(f"best: stride {stride:g} cm, mdl {mdl:g} cm^2 (F1 {f1.max():.3f}); `--gate gcff` runs "
          f"stride {default.stride:g}, mdl {default.mdl:g}")
    _report(args, {"threshold_scenes": len(frames), "stride_cm": stride, "mdl_cm2": mdl,
                   "strides_cm": list(ev.GCFF_STRIDES_CM), "mdls_cm2": list(ev.GCFF_MDLS_CM2), "f1": f1.tolist()})
    return 0


def _add_choose_gcff(actions: argparse._SubParsersAction) -> None:
    choose = actions.add_parser(
        "choose-gcff", formatter_class=Formatter, help="GCFF's setting chosen on simulated scenes (label-free)",
        description="Score GCFF (mgpi_agent/groups/gcff.py) over a grid of strides and group costs on held-out "
        "wide procedural scenes, in centimetres (nothing real is read): the label-free setting of "
        "`--gate gcff`, against which the published, per-sequence settings were tuned on annotations.",
    )
    choose.add_argument("--threshold-scenes", type=int, default=400, help="held-out wide procedural scenes")
    _add_json(choose)
    choose.set_defaults(func=run_choose_gcff)


def _add_choose_window(actions: argparse._SubParsersAction) -> None:
    choose = actions.add_parser(
        "choose-window", formatter_class=Formatter, help="F1 of each temporal window on simulated recordings",
        description="Score the gate's detector over simulated recordings (the expert's dynamic episodes read "
        "every 5, 20 and 80 steps, with a tracker's orientation noise, quantisation and jitter; label-free: "
        "nothing real is read) for each temporal window of `mgpi groups score --temporal-window`.",
    )
    choose.add_argument("--gate", default="default",
                        help="gate file, or 'default' (the package's default detector's gate)")
    choose.add_argument("--episodes", type=int, default=8, help="simulated dynamic episodes")
    choose.add_argument("--steps", type=int, default=600, help="steps per episode")
    choose.add_argument("--seed", type=int, default=0, help="seed of the episodes and the tracker's errors")
    _add_json(choose)
    choose.set_defaults(func=run_choose_window)


def _add_ensemble(actions: argparse._SubParsersAction) -> None:
    ensemble = actions.add_parser(
        "ensemble", formatter_class=Formatter, help="one gate file that averages several gates",
        description="Write a gate ensemble: K(g, l) is the mean of the gates' outputs, so its distances are the "
        "mean of theirs. Use it as any gate (--gate FILE); store its detector with choose-threshold.",
    )
    ensemble.add_argument("gates", nargs="+", help="KPM gate JSON files, or 'default' (the shipped single gate)")
    ensemble.add_argument("--out", required=True, help="ensemble JSON file to write")
    ensemble.set_defaults(out_is_file=True)  # checked before the work (mgpi_agent.cli)
    ensemble.set_defaults(func=run_ensemble)


def _add_choose_threshold(actions: argparse._SubParsersAction) -> None:
    choose = actions.add_parser(
        "choose-threshold", formatter_class=Formatter, help="store a gate's default detector (label-free)",
        description="Choose a clustering threshold for a gate on held-out wide procedural scenes "
        "(label-free: nothing real is read) and store it, with the method, as the gate's default "
        "detector (used by detect_groups and `groups detect` when no --eps/--method is given).",
    )
    choose.add_argument("--gate", default="default", help="'default' (the shipped single gate, which "
                        "--replace-shipped rewrites), or a gate or gate-ensemble JSON file")
    choose.add_argument("--method", choices=CLUSTERINGS, default="average",
                        help="clustering (fformation: chooses its o-space fraction with the threshold; "
                        "adaptive: its lower bound and guard)")
    choose.add_argument("--threshold-scenes", type=int, default=400, help="held-out wide scenes")
    choose.add_argument("--out", default=None, help="gate JSON file to write")
    choose.set_defaults(out_is_file=True)  # checked before the work (mgpi_agent.cli)
    choose.add_argument("--replace-shipped", action="store_true", help="rewrite the shipped default gate")
    _add_json(choose)
    choose.set_defaults(func=run_choose_threshold)


def run_levers_command(args: argparse.Namespace) -> int:
    from mgpi_agent.groups.levers import LeversConfig, run_levers

    results = run_levers(from_args(args, LeversConfig()), args.work,
                         log=lambda m: print(m, file=sys.stderr, flush=True))
    print(results["markdown"])
    _report(args, {k: v for k, v in results.items() if k != "markdown"})
    return 0


def _add_levers(actions: argparse._SubParsersAction) -> None:
    from mgpi_agent.groups.levers import LeversConfig

    levers = actions.add_parser(
        "levers", formatter_class=Formatter, help="measure each lever of a transferring detector",
        description="Train the reference gates (default and wide procedural scenes, two budgets) and the "
        "context scorer on simulated scenes only, choose every threshold on held-out wide simulated "
        "scenes, and score each with DBSCAN and average linkage on the three public data sets (with "
        "the labelled upper bounds beside). Trained models are cached in --work (training resumes).",
    )
    levers.add_argument("--work", required=True, help="cache folder (models, runs/, results.json, levers.md)")
    add_options(levers, LeversConfig, LeversConfig())
    _add_json(levers)
    levers.set_defaults(func=run_levers_command)


def add_groups(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "groups", formatter_class=Formatter, help="conversational-group detection with the KPM gate",
        description="Detect conversational groups (KPM gate distances, then average linkage; the paper's "
        "DBSCAN and GCFF as options) in a scene or a recording, score detectors on annotated recordings "
        "(the public data sets by default), regenerate the group-identification table, train the default gate.",
    )
    actions = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    _add_detect(actions)
    _add_score(actions)
    _add_convert(actions)
    _add_table(actions)
    _add_train_default(actions)
    _add_levers(actions)
    _add_choose_threshold(actions)
    _add_ensemble(actions)
    _add_choose_window(actions)
    _add_choose_gcff(actions)
