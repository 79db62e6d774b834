"""A user's own files, as a second reviewer tried them: outputs never replace inputs, a
converted recording scores as the original, columns and frame names are read as written,
a file that is no checkpoint or an unknown figure type gets a clear error."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mgpi_agent.cli import main
from mgpi_agent.groups.commands import read_scene
from mgpi_agent.groups.frames import load_annotated, mat_to_csv, read_csv_folder, read_recording
from mgpi_agent.run import checkpoint_fingerprint
from tests.test_group_frames import _csv_folder, write_mat

PAIR = "frame,id,x,y,orientation\n1,a,0,0,0\n1,b,0.8,0,3.14159\n"


def _two_sequences(root: Path) -> Path:
    """Sequence A: three frames of 1 and 2 facing each other; sequence B: one frame of the
    same ids at the same spots, facing away. Steadied across the boundary, B's frame would
    borrow A's distances and pair them."""
    facing = np.array([[1, 0, 0, 0.0], [2, 1.1, 0, np.pi]])
    away = np.array([[1, 0, 0, np.pi], [2, 1.1, 0, 0.0]])
    write_mat(root / "A", [facing] * 3, [[[1, 2]]] * 3)
    write_mat(root / "B", [away], [[]])
    return root


def _f1(path: Path, tmp_path: Path, *options: str) -> float:
    out = tmp_path / f"{path.name}.json"
    assert main(["groups", "score", str(path), "--scale", "1", "--json", str(out), *options]) == 0
    return json.loads(out.read_text())["scores"]["T=1"][path.name]["f1"]


def test_a_converted_recording_of_several_sequences_scores_as_the_mat(tmp_path: Path) -> None:
    mat = _two_sequences(tmp_path / "seqs")
    mat_to_csv(mat, tmp_path / "seqs_csv")
    assert (tmp_path / "seqs_csv" / "people.csv").read_text().splitlines()[0].startswith("frame,sequence,id")
    frames = read_csv_folder(tmp_path / "seqs_csv")
    assert [f.sequence for f in frames] == [frames[0].sequence] * 3 + [frames[3].sequence]
    assert frames[0].sequence != frames[3].sequence
    assert _f1(tmp_path / "seqs_csv", tmp_path) == _f1(mat, tmp_path) == 1.0
    # detect over the CSV recording keeps the sequences apart too: B's pair stays apart
    keys, recording, _ = read_recording(tmp_path / "seqs_csv")
    assert main(["groups", "detect", str(tmp_path / "seqs_csv"), "--scale", "1",
                 "--out", str(tmp_path / "detected.csv")]) == 0
    rows = (tmp_path / "detected.csv").read_text().splitlines()
    assert rows[-1] == f"{keys[-1]},," and len(recording) == 4


def test_a_frame_in_two_sequences_is_refused(tmp_path: Path) -> None:
    folder = _csv_folder(tmp_path / "r", "frame,sequence,id,x,y,orientation\n1,A,a,0,0,0\n1,B,b,0.8,0,3.14\n",
                         "frame,group,id\n1,g,a\n1,g,b\n")
    with pytest.raises(ValueError, match=r"frame '1' is in sequence 'A' on an earlier line and 'B' here"):
        load_annotated(folder)


def test_outputs_never_replace_a_recording(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = _csv_folder(tmp_path / "rec", PAIR, "frame,group,id\n1,g,a\n1,g,b\n")
    before = {name: (folder / name).read_text() for name in ("people.csv", "groups.csv")}
    assert main(["groups", "detect", str(folder), "--out", str(folder / "people.csv")]) == 2
    assert "a recording's own people.csv" in capsys.readouterr().err
    assert main(["groups", "score", str(folder), "--json", str(folder / "groups.csv")]) == 2
    assert "a recording's own groups.csv" in capsys.readouterr().err
    scene = tmp_path / "scene.csv"
    scene.write_text("id,x,y,orientation\na,0,0,0\nb,0.8,0,3.14\n")
    assert main(["groups", "detect", str(scene), "--json", str(scene)]) == 2
    assert "is the file this command reads" in capsys.readouterr().err
    assert {name: (folder / name).read_text() for name in before} == before
    results = tmp_path / "results" / "groups.csv"  # a folder of results, no recording: written, and again
    for _ in range(2):
        assert main(["groups", "detect", str(folder), "--out", str(results)]) == 0
    assert results.read_text().startswith("frame,group,id")
    # convert: into a folder that holds a recording (a CSV one, or the .mat folder itself)
    mat = write_mat(tmp_path / "mat", [np.array([[1, 0, 0, 0.0], [2, 0.8, 0, np.pi]])], [[[1, 2]]])
    with pytest.raises(FileExistsError, match="already holds people.csv, groups.csv"):
        mat_to_csv(mat, folder)
    assert main(["groups", "convert", str(mat), str(mat)]) == 2
    assert "already holds features.mat, groundtruth.mat" in capsys.readouterr().err
    assert not (mat / "people.csv").exists() and load_annotated(mat)[0][0].truth == [[1, 2]]


def test_the_orientation_asked_for_is_read_where_both_columns_are(tmp_path: Path) -> None:
    # 'orientation' has them face each other, 'head' back to back
    scene = tmp_path / "both.csv"
    scene.write_text("id,x,y,orientation,head\na,0,0,0,3.14159\nb,1.3,0,3.14159,0\n")
    _, orientations, _ = read_scene(scene, "head")
    np.testing.assert_allclose(orientations, [3.14159, 0.0])
    np.testing.assert_allclose(read_scene(scene)[1], [0.0, 3.14159])  # unasked: the orientation column
    folder = _csv_folder(tmp_path / "rec", "frame,id,x,y,orientation,head\n1,a,0,0,0,3.14159\n1,b,1.3,0,3.14159,0\n",
                         "frame,group,id\n1,g,a\n1,g,b\n")
    np.testing.assert_allclose(read_csv_folder(folder, orientation="head")[0].orientations, [3.14159, 0.0])
    with pytest.raises(ValueError, match="--orientation body asks for a 'body' column"):
        read_csv_folder(folder, orientation="body")


def test_a_frame_written_two_ways_is_one_frame(tmp_path: Path) -> None:
    people = "frame,id,x,y,orientation\n1,a,0,0,0\n1.0,b,0.8,0,3.14159\n"
    folder = _csv_folder(tmp_path / "r", people, "frame,group,id\n1,g,a\n1.0,g,b\n")
    (frame,) = read_csv_folder(folder)
    assert sorted(frame.person_ids) == ["a", "b"] and frame.truth == [["a", "b"]]
    twice = _csv_folder(tmp_path / "t", "frame,id,x,y,orientation\n1,a,0,0,0\n01,a,0.8,0,3.14159\n",
                        "frame,group,id\n1,g,a\n")
    with pytest.raises(ValueError, match="person 'a' appears twice in frame '1'"):
        read_csv_folder(twice)


def test_frames_named_by_nanosecond_timestamps_stay_apart_and_in_order(tmp_path: Path) -> None:
    """Numbers are matched by their exact value: two timestamps 1 ns apart are two frames
    (as floats they would be one), in time order."""
    later, earlier = "1700000000000000002", "1700000000000000001"
    people = (f"frame,id,x,y,orientation\n{later},c,5,0,0\n{later},d,5.8,0,3.14159\n"
              f"{earlier},a,0,0,0\n{earlier},b,0.8,0,3.14159\n")
    folder = _csv_folder(tmp_path / "ns", people, f"frame,group,id\n{earlier},g,a\n{earlier},g,b\n{later},g,c\n"
                                                  f"{later},g,d\n")
    frames = read_csv_folder(folder)
    assert [sorted(f.person_ids) for f in frames] == [["a", "b"], ["c", "d"]]
    assert [f.truth for f in frames] == [[["a", "b"]], [["c", "d"]]]
    keys, recording, _ = read_recording(folder)
    assert keys == [earlier, later] and [sorted(f.person_ids) for f in recording] == [["a", "b"], ["c", "d"]]


def test_a_file_named_in_capitals_is_told_its_name(tmp_path: Path) -> None:
    folder = tmp_path / "caps"
    folder.mkdir()
    (folder / "People.csv").write_text(PAIR)
    (folder / "groups.csv").write_text("frame,group,id\n1,g,a\n1,g,b\n")
    for read in (load_annotated, read_recording):
        with pytest.raises(FileNotFoundError, match="found People.csv, but the file is read as people.csv"):
            read(folder)


def test_a_header_naming_a_column_twice_is_refused(tmp_path: Path) -> None:
    scene = tmp_path / "dup.csv"
    scene.write_text("id,x,y,orientation,x\na,0,0,0,0\nb,0.8,0,3.14,50\n")
    with pytest.raises(ValueError, match="the header names x more than once"):
        read_scene(scene)


def test_scene_ids_are_kept_as_written(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scene = tmp_path / "ids.json"
    scene.write_text(json.dumps([{"id": 7, "x": 0, "y": 0, "orientation": 0},
                                 {"id": 2.5, "x": 0.8, "y": 0, "orientation": 3.14159}]))
    assert main(["groups", "detect", str(scene)]) == 0
    assert capsys.readouterr().out.strip() == "group 0: 7 2.5"
    scene.write_text(json.dumps([{"x": 0, "y": 0, "orientation": 0}, {"id": 1, "x": 0.8, "y": 0, "orientation": 3}]))
    with pytest.raises(ValueError, match="person 0: no id, while other people have one"):
        read_scene(scene)
    scene.write_text(json.dumps([{"x": True, "y": 0, "orientation": 0}]))
    with pytest.raises(ValueError, match="x: expected a number, got true"):
        read_scene(scene)
    scene.write_text("[]")
    assert main(["groups", "detect", str(scene)]) == 0
    assert "no people in the scene" in capsys.readouterr().out


def test_a_file_that_is_no_checkpoint_is_named_so(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    script = tmp_path / "gen.py"
    script.write_text("print('hello')\n")
    with pytest.raises(ValueError, match="gen.py is not a checkpoint: it does not begin as the files of torch.save"):
        checkpoint_fingerprint(script)
    # a torch file that is no MGpi checkpoint: tests/test_models.py (foreign.pt)
    # DAgger checks its initial checkpoint before it makes its folder: a wrong file leaves nothing
    demos = tmp_path / "demos"
    assert main(["simulate", "--out", str(demos), "--scenarios", "static", "--layouts-per-source", "2",
                 "--steps", "20", "--no-progress"]) == 0
    out = tmp_path / "dagger"
    assert main(["dagger", "--demos", str(demos), "--out", str(out), "--rounds", "1", "--epochs", "1",
                 "--initial-checkpoint", str(script)]) == 2
    assert "not a checkpoint" in capsys.readouterr().err and not out.exists()


def test_a_figure_is_written_in_the_format_its_suffix_names(tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    gate = "mgpi_agent/weights/kpm_gate_default.json"
    assert main(["kpm-map", "--gate", gate, "--out", str(tmp_path / "map.pdf"), "--resolution", "0.5"]) == 0
    assert (tmp_path / "map.pdf").read_bytes()[:5] == b"%PDF-"
    assert main(["kpm-map", "--gate", gate, "--out", str(tmp_path / "map.svg"), "--resolution", "0.5"]) == 0
    assert b"<svg" in (tmp_path / "map.svg").read_bytes()[:500]
    assert main(["kpm-map", "--gate", gate, "--out", str(tmp_path / "map.gif"), "--resolution", "0.5"]) == 2
    assert "a figure is written as .png, .pdf, .svg" in capsys.readouterr().err
    assert not (tmp_path / "map.gif").exists()
