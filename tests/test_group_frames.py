"""A user's own annotated data: the .mat loader's tolerance, the plain-text format, the
converter, ``mgpi groups score PATH`` / ``convert`` / ``detect`` / ``train-default``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from mgpi_agent.cli import build_parser, main
from mgpi_agent.groups import evaluation as ev
from mgpi_agent.groups.commands import read_scene, train_default_out
from mgpi_agent.groups.frames import (
    load_annotated,
    mat_to_csv,
    read_csv_folder,
    read_mat_folder,
    units_warning,
)
from mgpi_agent.groups.gate import DEFAULT_GATE_PATH
from social_party_env.layouts import DatasetLayouts


def _cells(items: list) -> np.ndarray:
    out = np.empty((1, len(items)), dtype=object)
    for k, item in enumerate(items):
        out[0, k] = item
    return out


def write_mat(folder: Path, frames: list[np.ndarray], groups: list[list[list[int]]]) -> Path:
    """A .mat sequence: ``frames[k]`` rows ``[id, x, y, theta(, body)]``, ``groups[k]`` id lists."""
    folder.mkdir(parents=True, exist_ok=True)
    ts = np.arange(1, len(frames) + 1, dtype=np.float64)
    scipy.io.savemat(folder / "features.mat", {"features": _cells([np.asarray(f, float) for f in frames]),
                                               "timestamp": ts})
    gt = _cells([_cells([np.asarray(g, float) for g in frame]) for frame in groups])
    scipy.io.savemat(folder / "groundtruth.mat", {"GTgroups": gt, "GTtimestamp": ts})
    return folder


# frame 0: two facing pairs (cm); frame 1: nobody tracked, one group annotated;
# frame 2: one person, the annotation names an absent id 9
FRAMES = [
    np.array([[1, 0, 0, 0.0], [2, 80, 0, np.pi], [3, 800, 500, 0.0], [4, 880, 500, np.pi]]),
    np.zeros((0, 0)),
    np.array([[1, 0, 0, 0.0]]),
]
GROUPS = [[[1, 2], [3, 4]], [[5, 6]], [[1, 9]]]


def test_mat_loader_keeps_small_frames_for_scoring_not_as_layouts(tmp_path: Path) -> None:
    folder = write_mat(tmp_path / "seq", FRAMES, GROUPS)
    source = DatasetLayouts(folder, scale=100.0)
    assert len(source) == 1 and len(source.all_frames) == 3 and source.skipped == 2
    assert "2 of 3 annotated frames" in source.describe_skipped()
    assert source[0].n_agents == 4
    frames, note = read_mat_folder(folder, 100.0)
    assert "2 of 3" in note
    assert [f.positions.shape[0] for f in frames] == [4, 0, 1]
    assert frames[1].truth == [[5, 6]] and frames[2].truth == [[1, 9]]  # verbatim, absent ids kept
    np.testing.assert_allclose(frames[0].positions[1], [0.8, 0.0])


def test_small_frames_count_with_gcff_conventions(tmp_path: Path) -> None:
    frames, _ = read_mat_folder(write_mat(tmp_path / "seq", FRAMES, GROUPS), 100.0)
    scores = ev.score_real(ev.pose_distances, {"mine": frames}, 0.2)
    # frame 0 right (P = R = 1); frames 1 and 2: no detection, one true group (P = 1, R = 0)
    s = scores.scores["T=1"]["mine"]
    assert (s.n_frames, s.precision, s.recall) == (3, 1.0, pytest.approx(1 / 3))


def test_five_column_rows_read_head_or_body(tmp_path: Path) -> None:
    rows = np.array([[1, 0, 0, 0.5, 1.5], [2, 1, 0, 2.5, 3.0]])
    folder = write_mat(tmp_path / "hb", [rows], [[[1, 2]]])
    head, _ = read_mat_folder(folder)
    body, _ = read_mat_folder(folder, orientation="body")
    np.testing.assert_allclose(head[0].orientations, [0.5, 2.5])
    np.testing.assert_allclose(body[0].orientations, [1.5, 3.0])
    with pytest.raises(ValueError, match="head' or 'body"):
        read_mat_folder(folder, orientation="feet")


def test_converter_round_trips_and_units_do_not_change_scores(tmp_path: Path) -> None:
    mat = write_mat(tmp_path / "seq", FRAMES, GROUPS)
    mat_to_csv(mat, tmp_path / "csv")
    from_csv = read_csv_folder(tmp_path / "csv", scale=100.0)
    from_mat, _ = read_mat_folder(mat, 100.0)
    assert len(from_csv) == len(from_mat) == 3
    for a, b in zip(from_csv, from_mat, strict=True):
        np.testing.assert_allclose(a.positions, b.positions)
        assert [[str(i) for i in g] for g in b.truth] == a.truth
    metres = tmp_path / "m"
    metres.mkdir()
    text = (tmp_path / "csv" / "people.csv").read_text().splitlines()
    rows = [text[0]] + [",".join([r.split(",")[0], r.split(",")[1], str(float(r.split(",")[2]) / 100),
                                  str(float(r.split(",")[3]) / 100), r.split(",")[4]]) for r in text[1:]]
    (metres / "people.csv").write_text("\n".join(rows) + "\n")
    (metres / "groups.csv").write_text((tmp_path / "csv" / "groups.csv").read_text())
    cm = ev.score_real(ev.pose_distances, {"x": from_csv}, 0.2).f1("x")
    m = ev.score_real(ev.pose_distances, {"x": read_csv_folder(metres)}, 0.2).f1("x")
    assert cm == m


def test_csv_format_errors_name_file_and_line(tmp_path: Path) -> None:
    folder = tmp_path / "bad"
    folder.mkdir()
    (folder / "groups.csv").write_text("frame,group,id\n0,a,1\n0,a,2\n")
    (folder / "people.csv").write_text("frame,id,x,y,orientation\n0,1,0,0,0\n0,1,1,0,3\n")
    with pytest.raises(ValueError, match=r"people\.csv, line 3: person '1' appears twice"):
        read_csv_folder(folder)
    (folder / "people.csv").write_text("frame,id,x,y,orientation\n0,1,0,zero,0\n")
    with pytest.raises(ValueError, match=r"line 2: y = 'zero' is not a number"):
        read_csv_folder(folder)
    (folder / "people.csv").write_text("frame,id,x,y\n0,1,0,0\n")
    with pytest.raises(ValueError, match="orientation"):
        read_csv_folder(folder)
    (folder / "people.csv").write_text("frame,id,x,y,orientation\n0,1,0,0,0\n")
    (folder / "groups.csv").write_text("frame,group,id\n0,a,1\n0,b,1\n")
    with pytest.raises(ValueError, match="in two groups"):
        read_csv_folder(folder)
    with pytest.raises(FileNotFoundError, match="not a folder"):
        load_annotated(folder / "people.csv")


def test_people_a_tracker_lost_are_not_tracked_there(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "lost"
    folder.mkdir()
    (folder / "people.csv").write_text("frame,id,x,y,orientation\n"
                                       "0,a,0,0,0\n0,b,0.8,0,3.14\n0,c,,,\n"
                                       "1,a,0,0,NaN\n1,b,0.8,0,3.14\n1,c,5,5,inf\n")
    (folder / "groups.csv").write_text("frame,group,id\n0,g,a\n0,g,b\n1,g,a\n1,g,b\n")
    frames, note = load_annotated(folder)
    assert [f.person_ids.tolist() for f in frames] == [["a", "b"], ["b"]]
    assert frames[1].truth == [["a", "b"]]  # the annotation verbatim: a is annotated, not tracked
    assert "3 rows in 2 frames have no position or orientation" in note and "frame '0', id 'c'" in note
    assert main(["groups", "score", str(folder), "--gate", "pose-only", "--eps", "0.2"]) == 0
    assert "3 rows in 2 frames" in capsys.readouterr().err
    (folder / "people.csv").write_text("frame,id,x,y,orientation\n0,a,0,0,north\n")
    with pytest.raises(ValueError, match=r"line 2: orientation = 'north' is not a number"):
        load_annotated(folder)


def test_csv_with_bom_head_and_body_columns(tmp_path: Path) -> None:
    folder = tmp_path / "hb"
    folder.mkdir()
    (folder / "people.csv").write_text("\ufeff" "frame,id,x,y,head,body\n0,a,0,0,0.1,0.2\n0,b,1,0,3,3.1\n",
                                       encoding="utf-8")
    (folder / "groups.csv").write_text("\ufeff" "frame,group,id\n0,g,a\n0,g,b\n", encoding="utf-8")
    body = read_csv_folder(folder, orientation="body")
    assert body[0].person_ids.tolist() == ["a", "b"] and body[0].truth == [["a", "b"]]
    np.testing.assert_allclose(body[0].orientations, [0.2, 3.1])
    np.testing.assert_allclose(read_csv_folder(folder)[0].orientations, [0.1, 3.0])  # both: head unless asked
    # a body-only recording needs no --orientation; asking for the head names the missing column
    (folder / "people.csv").write_text("frame,id,x,y,body\n0,a,0,0,0.2\n0,b,1,0,3.1\n")
    np.testing.assert_allclose(read_csv_folder(folder)[0].orientations, [0.2, 3.1])
    with pytest.raises(ValueError, match="nor a 'head' one"):
        read_csv_folder(folder, orientation="head")


def test_groups_score_path_and_convert(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    mat = write_mat(tmp_path / "party", FRAMES, GROUPS)
    assert main(["groups", "score", str(mat), "--scale", "100", "--gate", "pose-only", "--eps", "0.2"]) == 0
    captured = capsys.readouterr()
    assert "| party | 3 | 1.000 | 0.333 | 0.500 |" in captured.out
    assert "2 of 3 annotated frames" in captured.err
    assert main(["groups", "convert", str(mat), str(tmp_path / "csv")]) == 0
    capsys.readouterr()
    assert main(["groups", "score", str(tmp_path / "csv"), "--scale", "100", "--gate", "pose-only",
                 "--eps", "0.2"]) == 0
    assert "| csv | 3 | 1.000 | 0.333 | 0.500 |" in capsys.readouterr().out
    assert main(["groups", "score", str(tmp_path / "nothing")]) == 2
    assert "not a folder" in capsys.readouterr().err
    assert main(["groups", "score", str(mat), "--protocol-eps", "cv", "--gate", "pose-only"]) == 2
    assert "several data sets" in capsys.readouterr().err


def test_a_folder_read_in_the_wrong_units_is_named_with_the_scale_to_pass(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Frame 0 stands 80 cm apart. With no --scale the scorer reads it in centimetres and says
    so; with --scale 1 (metres: 80 m) it scores what it is told and suggests --scale 100; at
    --scale 100 it says nothing."""
    mat = write_mat(tmp_path / "party", FRAMES, GROUPS)
    out = tmp_path / "auto.json"
    assert main(["groups", "score", str(mat), "--gate", "pose-only", "--eps", "0.2", "--json", str(out)]) == 0
    err = capsys.readouterr().err
    assert "stand about 80 units apart, implausible in metres: read at --scale 100" in err
    assert json.loads(out.read_text())["scale"] == 100.0
    assert main(["groups", "score", str(mat), "--scale", "1", "--gate", "pose-only", "--eps", "0.2"]) == 0
    err = capsys.readouterr().err
    assert "stand about 80 m apart at --scale 1" in err and "suggests --scale 100)" in err
    assert main(["groups", "score", str(mat), "--scale", "100", "--gate", "pose-only", "--eps", "0.2"]) == 0
    assert "apart" not in capsys.readouterr().err
    frames, _ = read_mat_folder(mat, 10_000.0)  # read as if in 0.1 mm: 8 mm apart
    assert "suggests --scale 100" in units_warning(frames, 10_000.0, "x")
    assert units_warning(frames[1:], 1.0, "x") is None  # no frame of two people: nothing to say


def test_detect_rejects_duplicates_reads_bom_and_names_a_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scene = tmp_path / "scene.csv"
    scene.write_text("\ufeffid,x,y,orientation\na,0,0,0\nb,0.8,0,3.14159\n", encoding="utf-8")
    positions, _, ids = read_scene(scene)
    assert ids == ["a", "b"] and positions.shape == (2, 2)
    scene.write_text("id,x,y,orientation\na,0,0,0\na,0.8,0,3.14159\n")
    assert main(["groups", "detect", str(scene)]) == 2
    assert "repeats the id 'a'" in capsys.readouterr().err
    assert main(["groups", "detect", str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err


def test_train_default_writes_a_user_file_unless_told(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["groups", "train-default", "--help"])
    text = capsys.readouterr().out
    for foreign in ("--protocols", "--real-layouts", "--loo-procedural", "--over-time", "--data-dir"):
        assert foreign not in text
    assert "--replace-shipped" in text

    def out(*argv: str) -> Path:
        return train_default_out(build_parser().parse_args(["groups", "train-default", *argv]))

    assert out("--work", "W") == Path("W") / "gate.json"
    assert out("--replace-shipped") == DEFAULT_GATE_PATH
    assert out("--out", "g.json") == Path("g.json")


# --------------------------------------------------------------------------- a user's mistakes


def _csv_folder(folder: Path, people: str, groups: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "people.csv").write_text(people)
    (folder / "groups.csv").write_text(groups)
    return folder


PAIRS = "".join(f"{t},{i},{x},0,{th}\n" for t in range(4)
                for i, x, th in ((1, 0.0, 0.0), (2, 0.8, 3.14159), (3, 5.0, 0.0), (4, 5.8, 3.14159)))


def test_only_the_frames_groups_csv_names_are_annotated(tmp_path: Path) -> None:
    """people.csv tracks 4 frames, groups.csv annotates 2: the other 2 are not scored (they
    would score as 'annotated, nobody in a group'), and the note says so; numbers match by value."""
    folder = _csv_folder(tmp_path / "sparse", "frame,id,x,y,orientation\n" + PAIRS,
                         "frame,group,id\n0.0,a,1\n0.0,a,2\n2,a,1\n2,a,2\n2,b,3\n2,b,4\n")
    frames, note = load_annotated(folder)
    assert len(frames) == 2 and [len(f.truth) for f in frames] == [1, 2]
    assert len(frames[0].person_ids) == 4  # "0.0" in groups.csv is frame "0" of people.csv
    assert "2 of 4 frames of people.csv have no row in groups.csv" in note


def test_an_annotation_that_matches_nothing_is_refused(tmp_path: Path) -> None:
    header = "frame,id,x,y,orientation\n" + PAIRS
    with pytest.raises(ValueError, match="no rows, so no frame is annotated"):
        load_annotated(_csv_folder(tmp_path / "empty", header, "frame,group,id\n"))
    with pytest.raises(ValueError, match="ids are matched as text, so 'p0' is not '0'"):
        load_annotated(_csv_folder(tmp_path / "ids", header, "frame,group,id\n0,a,p1\n0,a,p2\n"))
    with pytest.raises(ValueError, match="none of the 1 frames of groups.csv is a frame of people.csv"):
        load_annotated(_csv_folder(tmp_path / "frames", header, "frame,group,id\ncam_0,a,1\n"))
    _, note = load_annotated(_csv_folder(tmp_path / "some", header, "frame,group,id\n0,a,1\n0,a,9\n"))
    assert "1 annotated ids have no row in their frame of people.csv (first: frame '0', id '9')" in note


def test_csv_dialects_and_malformed_rows(tmp_path: Path) -> None:
    semicolons = _csv_folder(tmp_path / "semi", "Frame;ID;X;Y;Orientation\n" + PAIRS.replace(",", ";"),
                             "FRAME;GROUP;ID\n0;a;1\n0;a;2\n")
    assert len(load_annotated(semicolons)[0][0].person_ids) == 4
    short = _csv_folder(tmp_path / "short", "frame,id,x,y,orientation\n0,1,0,0,0\n0,2,1.0\n", "frame,group,id\n0,a,1\n")
    with pytest.raises(ValueError, match="people.csv, line 3: 3 values, but the header names 5 columns"):
        load_annotated(short)
    with pytest.raises(ValueError, match="--orientation body asks for a 'body' column"):
        load_annotated(semicolons, orientation="body")
    latin = tmp_path / "latin"
    _csv_folder(latin, "frame,id,x,y,orientation\n", "frame,group,id\n0,a,1\n")
    (latin / "people.csv").write_bytes("frame,id,x,y,orientation\n0,Jos\xe9,0,0,0\n".encode("latin-1"))
    with pytest.raises(ValueError, match="people.csv: not UTF-8 text"):
        load_annotated(latin)
    scipy.io.savemat(semicolons / "features.mat", {"features": _cells([np.zeros((1, 4))])})
    with pytest.raises(ValueError, match="holds both people.csv/groups.csv and features.mat"):
        load_annotated(semicolons)


def test_frames_named_by_text_come_in_natural_order(tmp_path: Path) -> None:
    rows = "".join(f"t{t},{i},{x},0,{th}\n" for t in (10, 9, 100) for i, x, th in ((1, 0.0, 0.0), (2, 0.8, 3.1)))
    folder = _csv_folder(tmp_path / "named", "frame,id,x,y,orientation\n" + rows,
                         "".join(["frame,group,id\n"] + [f"t{t},a,1\nt{t},a,2\n" for t in (100, 10, 9)]))
    frames = read_csv_folder(folder)
    assert len(frames) == 3
    from mgpi_agent.groups.frames import _frame_order

    assert _frame_order(["t10", "t9", "t100"]) == ["t9", "t10", "t100"]
    assert _frame_order(["2024-01-01T10:00:50", "2024-01-01T10:00:05"])[0].endswith("05")


def test_mat_to_csv_keeps_every_annotated_frame(tmp_path: Path) -> None:
    """A .mat frame with nobody tracked and no group, and people alone, survive the conversion:
    the CSV names every annotated frame (singletons as groups of one, 'frame,,' for an empty one)."""
    mat = write_mat(tmp_path / "seq", [FRAMES[0], np.zeros((0, 0)), FRAMES[2]], [[[1, 2]], [], []])
    people, groups = mat_to_csv(mat, tmp_path / "csv")
    assert "1,," in groups.read_text().splitlines()
    before, after = read_mat_folder(mat, 100.0)[0], read_csv_folder(tmp_path / "csv", 100.0)
    assert len(before) == len(after) == 3
    assert [sorted(sorted(map(str, map(int, g))) for g in f.truth) for f in before] == [
        sorted(sorted(g) for g in f.truth if len(g) > 1) for f in after]  # CSV ids are text


def test_units_and_angles_that_look_wrong_are_said(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    feet = _csv_folder(tmp_path / "feet", "frame,id,x,y,orientation\n" + "".join(  # 24 people-frames: enough
        f"{t},{i},{x * 3.28084},0,{th}\n" for t in range(6)
        for i, x, th in ((1, 0.0, 0.0), (2, 0.8, 3.1), (3, 5.0, 0.0), (4, 5.8, 3.1))),
        "frame,group,id\n" + "".join(f"{t},a,1\n{t},a,2\n" for t in range(6)))
    assert main(["groups", "score", str(feet), "--gate", "pose-only", "--eps", "0.2"]) == 0
    said = capsys.readouterr().err
    assert "read at --scale 3.75 (no power of ten of metres fits" in said and "pixels, feet or inches?" in said
    few = _csv_folder(tmp_path / "few", "frame,id,x,y,orientation\na,1,0,0,0\na,2,2,0,3.1\n",
                      "frame,group,id\na,g,1\na,g,2\n")  # two people 2 m apart: too few to call it another unit
    assert main(["groups", "score", str(few), "--gate", "pose-only", "--eps", "0.2"]) == 0
    said = capsys.readouterr().err
    assert "read at" not in said and "this spacing suggests --scale 2.86" in said
    degrees = _csv_folder(tmp_path / "deg", "frame,id,x,y,orientation\n" + PAIRS.replace("3.14159", "180"),
                          "frame,group,id\n0,a,1\n0,a,2\n")
    assert main(["groups", "score", str(degrees), "--gate", "pose-only", "--eps", "0.2"]) == 0
    assert "look like degrees" in capsys.readouterr().err
    out_deg, out_rad = tmp_path / "deg.json", tmp_path / "rad.json"
    radians = _csv_folder(tmp_path / "rad", "frame,id,x,y,orientation\n" + PAIRS.replace("3.14159", "3.141592653589793"),
                          "frame,group,id\n0,a,1\n0,a,2\n")
    assert main(["groups", "score", str(degrees), "--degrees", "--json", str(out_deg)]) == 0
    assert main(["groups", "score", str(radians), "--json", str(out_rad)]) == 0
    assert "look like degrees" not in capsys.readouterr().err
    f1 = [json.loads(p.read_text())["scores"]["T=1"] for p in (out_deg, out_rad)]
    assert f1[0]["deg"] == f1[1]["rad"]
    mixed = _csv_folder(tmp_path / "mixed", "frame,id,x,y,orientation\n" + "".join(
        f"{t},{i},{x * (100 if t % 2 else 1)},{y * (100 if t % 2 else 1)},0\n" for t in range(6)
        for i, x, y in ((1, 0.0, 0.0), (2, 0.8, 0.0), (3, 0.0, 0.9))), "frame,group,id\n"
        + "".join(f"{t},a,1\n{t},a,2\n{t},a,3\n" for t in range(6)))
    assert main(["groups", "score", str(mixed), "--gate", "pose-only", "--eps", "0.2"]) == 0
    assert "farther apart in some frames than in others (3 of 6 frames)" in capsys.readouterr().err
    few = _csv_folder(tmp_path / "few", "frame,id,x,y,orientation\n" + "".join(  # 3 of 60 frames in metres
        f"{t},{i},{x * (1 if t in (7, 30, 40) else 100)},{y * (1 if t in (7, 30, 40) else 100)},0\n" for t in range(60)
        for i, x, y in ((1, 0.0, 0.0), (2, 0.8, 0.0), (3, 0.0, 0.9))), "frame,group,id\n"
        + "".join(f"{t},a,1\n{t},a,2\n{t},a,3\n" for t in range(60)))
    assert main(["groups", "score", str(few), "--gate", "pose-only", "--eps", "0.2"]) == 0
    assert "farther apart in some frames than in others (57 of 60 frames)" in capsys.readouterr().err


def test_sequences_in_different_units_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    write_mat(tmp_path / "two" / "Seq1", [FRAMES[0]], [GROUPS[0]])  # centimetres
    write_mat(tmp_path / "two" / "Seq2", [FRAMES[0][:, :] / np.array([1, 100, 100, 1])], [GROUPS[0]])  # metres
    assert main(["groups", "score", str(tmp_path / "two"), "--gate", "pose-only", "--eps", "0.2"]) == 2
    assert "its sequences look like different units" in capsys.readouterr().err
    # one CSV is read at one scale: convert refuses to pool them too, and writes nothing
    assert main(["groups", "convert", str(tmp_path / "two"), str(tmp_path / "csv")]) == 2
    assert "its sequences look like different units" in capsys.readouterr().err
    assert not (tmp_path / "csv").exists()


def test_detect_scene_options_and_thresholds(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scene = tmp_path / "scene_cm.csv"
    scene.write_text("x,y,orientation\n0,0,0\n80,0,3.14159\n500,500,0\n580,500,3.14159\n")
    assert main(["groups", "detect", str(scene), "--scale", "100"]) == 0
    assert capsys.readouterr().out.count("group") == 2  # two pairs, read in metres
    assert main(["groups", "detect", str(scene)]) == 0  # no --scale: guessed, and said
    captured = capsys.readouterr()
    assert "read at --scale 100" in captured.err and captured.out.count("group") == 2
    people = _csv_folder(tmp_path / "rec", "frame,id,x,y,orientation\n" + PAIRS, "frame,group,id\n0,a,1\n")
    assert main(["groups", "detect", str(people / "people.csv")]) == 2
    assert "pass its folder" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        build_parser().parse_args(["groups", "score", "--eps", "2"])
    from mgpi_agent.groups.gcff import GCFF

    with pytest.warns(UserWarning, match="is 7 m, implausible"):
        GCFF(700, 3_000_000)


def test_groups_commands_start_without_torch_or_sklearn(tmp_path: Path) -> None:
    """`mgpi groups detect` builds only its own parser and the default detector needs neither
    torch nor scikit-learn: a user's first command answers in a fraction of a second."""
    import subprocess
    import sys

    scene = tmp_path / "scene.csv"
    scene.write_text("x,y,orientation\n0,0,0\n0.8,0,3.14159\n")
    code = ("import sys; from mgpi_agent.cli import main; assert main(['groups', 'detect', sys.argv[1]]) == 0; "
            "print(sorted(m for m in ('torch', 'sklearn') if m in sys.modules))")
    result = subprocess.run([sys.executable, "-c", code, str(scene)], capture_output=True, text=True, check=True)
    assert result.stdout.strip().splitlines()[-1] == "[]"


def test_reader_messages_and_blank_lines(tmp_path: Path) -> None:
    """The CSV reader's refusals name the file, what is missing and what was found; a blank line
    in the middle of a file is skipped, not the end of it."""
    from mgpi_agent.groups.frames import read_csv_rows

    path = tmp_path / "people.csv"
    path.write_text("frame,id,y\n0,1,0\n")
    with pytest.raises(ValueError, match=r"people\.csv: the header must name frame, id, x, y \(missing x; found "
                                         r"\['frame', 'id', 'y'\]\)"):
        read_csv_rows(path, ("frame", "id", "x", "y"))
    path.write_text("")
    with pytest.raises(ValueError, match=r"missing frame, id; found no header"):
        read_csv_rows(path, ("frame", "id"))
    path.write_text("\ufeffFRAME,Id\n0,1\n\n1,2\n")
    assert [row for _, row in read_csv_rows(path, ("frame", "id"))] == [{"frame": "0", "id": "1"},
                                                                     {"frame": "1", "id": "2"}]
    with pytest.raises(FileNotFoundError, match="nothing.csv: file not found"):
        read_csv_rows(tmp_path / "nothing.csv", ("frame",))
    groups = tmp_path / "groups.csv"
    groups.write_text("frame,group,id\n0,a,\n")
    from mgpi_agent.groups.frames import _groups

    with pytest.raises(ValueError, match=r"groups\.csv, line 2: frame, group and id must not be empty"):
        _groups(groups)
    groups.write_text("frame,group,id\n0,,1\n")
    with pytest.raises(ValueError, match="line 2: frame, group and id must not be empty"):
        _groups(groups)
    groups.write_text("frame,group,id\n3,,\n")
    assert _groups(groups) == {"3": {}}


def test_one_annotated_frame_of_four(tmp_path: Path) -> None:
    folder = _csv_folder(tmp_path / "one", "frame,id,x,y,orientation\n" + PAIRS, "frame,group,id\n2,a,1\n2,a,2\n")
    frames, note = load_annotated(folder)
    assert len(frames) == 1 and frames[0].truth == [["1", "2"]]
    assert "3 of 4 frames of people.csv have no row in groups.csv (first: '0')" in note
    assert frames[0].positions.dtype == np.float64 and frames[0].positions.shape == (4, 2)


def test_notes_on_angles_and_mixed_units_at_their_bounds() -> None:
    from mgpi_agent.groups.frames import Frame, degrees_note, mixed_units_note

    turn = 2 * np.pi
    assert degrees_note([np.array([turn + 0.01, 0.0, 0.0, 0.0])]) != ""  # a quarter beyond one turn
    assert degrees_note([np.array([turn + 0.01, 0.0, 0.0, 0.0, 0.0])]) == ""  # a fifth
    assert degrees_note([np.array([turn, turn, turn, turn])]) == ""  # exactly one turn is radians
    assert degrees_note([np.array([])]) == "" and degrees_note([]) == ""
    assert "reach 200" in degrees_note([np.array([200.0, 10.0])])
    pair = np.array([[0.0, 0.0], [0.8, 0.0], [0.0, 0.9]])

    def frame(scale: float) -> Frame:
        return Frame(pair * scale, np.zeros(3), np.arange(3), [])

    assert mixed_units_note([frame(1.0), frame(1.0), frame(20.0)]) == ""  # 20 times: not yet other units
    note = mixed_units_note([frame(1.0), frame(1.0), frame(100.0), frame(100.0)])
    assert "people stand 100 times farther apart in some frames than in others" in note
    assert "(2 of 4 frames)" in note
    assert mixed_units_note([frame(1.0)]) == ""


def test_read_recording_orders_names_and_reads_units(tmp_path: Path) -> None:
    from mgpi_agent.groups.frames import read_recording

    folder = tmp_path / "rec"
    folder.mkdir()
    (folder / "people.csv").write_text("frame,id,x,y,orientation\nt10,1,80,0,0\nt10,2,,0,0\nt9,1,0,0,0\n"
                                       "t9,2,80,0,3.1\n")
    keys, frames, note = read_recording(folder, scale=100.0)
    assert keys == ["t9", "t10"] and [len(f.person_ids) for f in frames] == [2, 1]
    assert np.allclose(frames[0].positions, [[0.0, 0.0], [0.8, 0.0]]) and frames[1].truth == []
    assert note.startswith("rec: 1 rows in 1 frames have no position or orientation")
    with pytest.raises(FileNotFoundError, match="no people.csv"):
        read_recording(tmp_path)


def test_defaults_read_metres_and_orientation_reaches_every_reader(tmp_path: Path) -> None:
    """With no scale the files are metres (load_annotated, read_recording); --orientation reaches
    the .mat reader through load_annotated and the converter; a CSV frame of one person is counted."""
    from mgpi_agent.groups.frames import read_recording

    rows = np.array([[1, 0, 0, 0.5, 1.5], [2, 1, 0, 2.5, 3.0]])
    mat = write_mat(tmp_path / "hb", [rows], [[[1, 2]]])
    assert np.allclose(load_annotated(mat, orientation="body")[0][0].orientations, [1.5, 3.0])
    _, groups = mat_to_csv(mat, tmp_path / "csv", orientation="body")
    converted = read_csv_folder(tmp_path / "csv")
    assert np.allclose(converted[0].orientations, [1.5, 3.0])
    assert np.allclose(converted[0].positions, [[0.0, 0.0], [1.0, 0.0]])  # metres: the values as written
    frames, note = load_annotated(_csv_folder(tmp_path / "single", "frame,id,x,y,orientation\n0,1,2.5,0,0\n"
                                              "1,1,0,0,0\n1,2,0.8,0,3.1\n", "frame,group,id\n0,a,1\n1,a,1\n1,a,2\n"))
    assert np.allclose(frames[0].positions, [[2.5, 0.0]]) and "1 of 2 frames have fewer than 2 people" in note
    keys, recorded, _ = read_recording(tmp_path / "single")
    assert keys == ["0", "1"] and np.allclose(recorded[1].positions, [[0.0, 0.0], [0.8, 0.0]])


def test_body_orientation_of_rows_that_hold_one_is_refused(tmp_path: Path) -> None:
    mat = write_mat(tmp_path / "four", [FRAMES[0]], [GROUPS[0]])
    with pytest.raises(ValueError, match="orientation 'body' asked for, but the rows"):
        read_mat_folder(mat, 100.0, orientation="body")
    assert len(read_mat_folder(mat, 100.0, orientation="head")[0]) == 1


def test_scales_empty_ids_and_spacing_helpers(tmp_path: Path) -> None:
    from mgpi_agent.groups.frames import median_nearest_neighbour, suggested_scale

    folder = _csv_folder(tmp_path / "f", "frame,id,x,y,orientation\n" + PAIRS, "frame,group,id\n0,a,1\n0,a,2\n")
    for bad in (0.0, -100.0, float("nan")):
        with pytest.raises(ValueError, match="scale \\(units per metre\\) must be a positive number"):
            load_annotated(folder, bad)
    blank = _csv_folder(tmp_path / "blank", "frame,id,x,y,orientation\n0,,0,0,0\n", "frame,group,id\n0,a,1\n")
    with pytest.raises(ValueError, match="line 2: frame and id must not be empty"):
        load_annotated(blank)
    assert median_nearest_neighbour(np.array([[1.0, 1.0], [1.6, 1.8]])) == pytest.approx(1.0)  # 0.6, 0.8 apart
    assert median_nearest_neighbour(np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 4.5]])) == pytest.approx(0.5)
    assert median_nearest_neighbour(np.zeros((1, 2))) == 1.0
    assert suggested_scale(80.0) == 100.0 and suggested_scale(0.0007) == 0.001 and suggested_scale(0.0, 5.0) == 5.0


def _pixel_recording(folder: Path, pixels_per_metre: float, n_frames: int = 40) -> Path:
    """Procedural scenes (their groups as the annotation) written in an overhead camera's pixels."""
    from social_party_env.layouts import ProceduralLayouts

    source = ProceduralLayouts(n_layouts=n_frames, seed=3)
    people, groups = ["frame,id,x,y,orientation"], ["frame,group,id"]
    for t in range(n_frames):
        layout = source[t]
        for i, ((x, y), theta, g) in enumerate(zip(layout.positions, layout.orientations, layout.group_ids)):
            people.append(f"{t},p{i},{x * pixels_per_metre + 900:.2f},{y * pixels_per_metre + 500:.2f},{theta:.5f}")
            groups.append(f"{t},{g if g >= 0 else f'alone{i}'},p{i}")
    return _csv_folder(folder, "\n".join(people) + "\n", "\n".join(groups) + "\n")


def test_scale_auto_reads_pixels_at_a_conversations_spacing(tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    """Pixels are no power of ten of a metre: read at one (100 per metre here) a recording
    scores far below the same scenes in metres, and the message names the scale that fits;
    unread (no --scale) or with --scale auto, it is read at the scale that puts its typical
    spacing at 0.7 m and scores as the metric recording does."""
    import json

    from mgpi_agent.groups.frames import TYPICAL_SPACING_M, spacing_scale, typical_spacing

    metres, pixels = _pixel_recording(tmp_path / "m", 1.0), _pixel_recording(tmp_path / "px", 340.0)

    def f1(folder: Path, *scale: str) -> tuple[float, float, str]:
        out = tmp_path / f"{folder.name}{''.join(scale)}.json"
        assert main(["groups", "score", str(folder), *scale, "--temporal-window", "0", "--json", str(out)]) == 0
        report = json.loads(out.read_text())
        return report["scores"]["T=1"][folder.name]["f1"], report["scale"], capsys.readouterr().err

    in_metres, _, _ = f1(metres, "--scale", "1")
    spacing = typical_spacing(load_annotated(pixels)[0])
    expected = spacing_scale(spacing)
    assert expected == pytest.approx(spacing / TYPICAL_SPACING_M, rel=1e-2) and 200 < expected < 400
    at_power, _, said = f1(pixels, "--scale", "100")
    assert f"no power of ten of metres fits; this spacing suggests --scale {expected:g}" in said
    guessed, guessed_scale, said = f1(pixels)
    assert guessed_scale == expected and f"read at --scale {expected:g} (no power of ten" in said
    auto, auto_scale, said = f1(pixels, "--scale", "auto")
    assert auto_scale == expected and f"read at --scale {expected:g}" in said and auto == guessed
    assert in_metres > 0.5 and auto > at_power + 0.2 and auto == pytest.approx(in_metres, abs=0.1)
    with pytest.raises(SystemExit):
        main(["groups", "score", str(pixels), "--scale", "pixels"])
    assert "or 'auto'" in capsys.readouterr().err
    centimetres = _pixel_recording(tmp_path / "cm", 100.0)  # a metric unit stays a power of ten
    assert f1(centimetres)[1] == 100.0


def test_a_mat_folder_with_other_file_names_is_told_what_to_rename(tmp_path: Path) -> None:
    """GCFF's own examples name the tracks filtered_features.mat: the refusal lists the .mat
    files the folder holds and the names it needs."""
    mat = write_mat(tmp_path / "seq", FRAMES, [[[1, 2]], [[1, 2]], [[1, 2]]])
    (mat / "features.mat").rename(mat / "filtered_features.mat")
    with pytest.raises(FileNotFoundError, match="holds filtered_features.mat, groundtruth.mat: .* features.mat"):
        load_annotated(mat)


def test_sequences_of_one_camera_are_read_at_one_pooled_scale(tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    """Two pixel sequences whose spacings guess scales a little apart (one camera, other
    scenes) are read together at the pooled frames' scale; centimetres beside millimetres are
    still refused."""
    import json

    from social_party_env.layouts import ProceduralLayouts

    source = ProceduralLayouts(n_layouts=20, seed=4)

    def sequence(folder: Path, units_per_metre: float, first: int) -> None:
        layouts = [source[first + k] for k in range(10)]
        frames = [np.column_stack([np.arange(1, lay.n_agents + 1), lay.positions * units_per_metre,
                                   lay.orientations]) for lay in layouts]
        truth = [[list(np.flatnonzero(lay.group_ids == g) + 1) for g in np.unique(lay.group_ids)] for lay in layouts]
        write_mat(folder, frames, truth)

    sequence(tmp_path / "cam" / "a", 300.0, 0)
    sequence(tmp_path / "cam" / "b", 360.0, 10)
    out = tmp_path / "cam.json"
    assert main(["groups", "score", str(tmp_path / "cam"), "--temporal-window", "0", "--json", str(out)]) == 0
    assert "read at --scale" in capsys.readouterr().err
    from mgpi_agent.groups.frames import spacing_scale, typical_spacing

    guesses = [spacing_scale(typical_spacing(load_annotated(tmp_path / "cam" / k)[0])) for k in "ab"]
    assert guesses[0] < guesses[1] < 2 * guesses[0]  # a little apart: not refused
    pooled = spacing_scale(typical_spacing(load_annotated(tmp_path / "cam")[0]))
    assert json.loads(out.read_text())["scale"] == pooled and guesses[0] < pooled < guesses[1]
    sequence(tmp_path / "mixed" / "a", 100.0, 0)
    sequence(tmp_path / "mixed" / "b", 1000.0, 10)
    assert main(["groups", "score", str(tmp_path / "mixed")]) == 2
    assert "its sequences look like different units" in capsys.readouterr().err


def test_sequences_at_any_depth_are_read_and_plain_text_below_is_never_dropped(tmp_path: Path) -> None:
    """A folder of data sets of sequences is read whole; plain-text recordings below a folder
    are refused with what to do, beside .mat sequences or alone."""
    for name in ("sets/A/s1", "sets/A/s2", "sets/B"):
        write_mat(tmp_path / name, FRAMES, GROUPS)
    frames, _ = load_annotated(tmp_path / "sets", 100.0)
    assert len(frames) == 3 * len(FRAMES)
    assert [Path(f.sequence).relative_to(tmp_path / "sets").as_posix() for f in frames[:: len(FRAMES)]] == [
        "A/s1", "A/s2", "B"]
    _csv_folder(tmp_path / "sets" / "C", "frame,id,x,y,orientation\n" + PAIRS, "frame,group,id\n0,a,1\n0,a,2\n")
    with pytest.raises(ValueError, match="holds .mat sequences and plain-text recordings \\(C\\)"):
        load_annotated(tmp_path / "sets")
    for k in "xy":
        _csv_folder(tmp_path / "texts" / k, "frame,id,x,y,orientation\n" + PAIRS, "frame,group,id\n0,a,1\n0,a,2\n")
    with pytest.raises(FileNotFoundError, match="only in folders below it \\(x, y\\)"):
        load_annotated(tmp_path / "texts")


def test_ids_written_otherwise_in_the_two_files_are_refused(tmp_path: Path) -> None:
    """'01' in groups.csv against '1' in people.csv would read every annotated person as
    untracked and score near 0: refused, naming an example; a few untracked ids are fine."""
    people = "frame,id,x,y,orientation\n" + PAIRS
    padded = _csv_folder(tmp_path / "padded", people, "frame,group,id\n0,a,01\n0,a,02\n0,b,3\n0,b,4\n")
    with pytest.raises(ValueError, match="'01' in groups.csv, '1' in people.csv"):
        load_annotated(padded)
    missed = _csv_folder(tmp_path / "missed", people, "frame,group,id\n0,a,1\n0,a,2\n0,a,9\n0,b,3\n0,b,4\n")
    frames, note = load_annotated(missed)
    assert "1 annotated ids have no row" in note


def test_the_audit_s_smaller_cases(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Options that would be ignored or misread are refused or said; convert keeps both
    orientations of 5-column rows; a recording's detect --json records its scale."""
    import json

    people = "frame,id,x,y,orientation\n" + PAIRS
    folder = _csv_folder(tmp_path / "f", people, "frame,group,id\n" + "".join(
        f"{t},a,1\n{t},a,2\n{t},b,3\n{t},b,4\n" for t in range(4)))
    for method in ("average", "adaptive", "fformation"):
        assert main(["groups", "score", str(folder), "--gate", "pose-only", "--method", method]) == 2
        assert "needs a gate: the pose-only baseline" in capsys.readouterr().err
    assert main(["groups", "score", str(folder), "--degrees", "--gate", "pose-only", "--eps", "0.2"]) == 0
    assert "look like radians already" in capsys.readouterr().err
    for bad in ("1.5", "0"):
        with pytest.raises(SystemExit):
            main(["groups", "score", str(folder), "--method", "adaptive", "--lower", bad])
        assert "expected a threshold in (0, 1)" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["groups", "score", str(folder), "--method", "adaptive", "--guard", "2"])
    assert "silhouette score in [-1, 1]" in capsys.readouterr().err
    assert main(["groups", "score", str(folder), "--method", "adaptive", "--lower", "0.95"]) == 2
    assert "--lower 0.95 is at or above the cut's threshold" in capsys.readouterr().err
    recording = tmp_path / "rec"
    recording.mkdir()
    (recording / "people.csv").write_text("frame,id,x,y,orientation\n" + PAIRS.replace(",0.8,", ",80,")
                                          .replace(",5.0,", ",500,").replace(",5.8,", ",580,"))
    assert main(["groups", "detect", str(recording), "--out", str(tmp_path)]) == 2
    assert f"--out {tmp_path} names a folder; give a file name" in capsys.readouterr().err
    out = tmp_path / "detect.json"
    assert main(["groups", "detect", str(recording), "--json", str(out)]) == 0
    capsys.readouterr()
    assert json.loads(out.read_text())["scale"] == 100.0
    five = write_mat(tmp_path / "five", [np.array([[1, 0, 0, 0.0, 0.3], [2, 80, 0, np.pi, np.nan]])], [[[1, 2]]])
    people_csv, _ = mat_to_csv(five, tmp_path / "five_csv")
    assert people_csv.read_text().splitlines()[:3] == [
        "frame,id,x,y,head,body", "0,1,0.0,0.0,0.0,0.3", f"0,2,80.0,0.0,{np.pi!r},"]
    head, body = (load_annotated(tmp_path / "five_csv", 100.0, o)[0][0] for o in ("head", "body"))
    assert head.person_ids.tolist() == ["1", "2"] and body.person_ids.tolist() == ["1"]  # 2 has no body orientation
    assert body.orientations.tolist() == [0.3]


def test_scale_auto_on_scenes_with_no_spacing_to_read(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """One person: nothing to read, nothing to detect, so --scale auto just answers; people on
    top of one another: refused, and the hint never suggests a scale from a spacing of 0."""
    one = tmp_path / "one.csv"
    one.write_text("id,x,y,orientation\na,120,40,0\n")
    assert main(["groups", "detect", str(one), "--scale", "auto"]) == 0
    assert capsys.readouterr().out == "group 0: a\n"
    stacked = tmp_path / "stacked.csv"
    stacked.write_text("id,x,y,orientation\na,1,1,0\nb,1,1,3\n")
    assert main(["groups", "detect", str(stacked), "--scale", "auto"]) == 2
    assert "they stand on one another" in capsys.readouterr().err
    assert main(["groups", "detect", str(stacked)]) == 0
    said = capsys.readouterr().err
    assert "suggests no scale" in said and "--scale auto reads" not in said


def test_train_default_says_when_its_gate_learned_next_to_nothing(tmp_path: Path, monkeypatch,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    """A gate that finds no group of the simulated frames at any threshold (here one that
    gives every pair affinity 0) is written, with a warning that its threshold means nothing."""
    import mgpi_agent.groups.protocols as protocols
    from mgpi_agent.groups.gate import NumpyKPMGate

    silent = NumpyKPMGate(np.zeros((2, 4)), np.zeros(2), np.zeros((1, 2)), np.array([-3.0]))  # K = 0 everywhere
    monkeypatch.setattr(protocols, "train_gate", lambda *args, **kwargs: silent)
    out = tmp_path / "gate.json"
    assert main(["groups", "train-default", "--work", str(tmp_path / "w"), "--out", str(out),
                 "--eps-episodes", "1", "--eps-steps", "50"]) == 0
    said = capsys.readouterr()
    assert out.is_file() and "simulated F1 0.000" in said.out
    assert "finds almost no group of the simulated frames" in said.err
