"""Group detection over a recording: the steadied distances, the API, ``mgpi groups score
--temporal-window`` and ``choose-window``."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from mgpi_agent.cli import main
from mgpi_agent.groups import detect_groups, detect_groups_over_time
from mgpi_agent.groups import evaluation as ev
from mgpi_agent.groups.frames import Frame
from mgpi_agent.groups.temporal import STILL_TOLERANCE_M, TEMPORAL_WINDOW, steadied_distances

DATA = os.environ.get("SOCIAL_PARTY_DATA")
needs_data = pytest.mark.skipif(not (DATA and Path(DATA, "CocktailParty").is_dir()),
                                reason="needs SOCIAL_PARTY_DATA (the public data sets)")


def frame(positions, ids) -> Frame:
    positions = np.asarray(positions, dtype=float)
    return Frame(positions, np.zeros(len(positions)), np.asarray(ids), [])


def pair_matrix(value: float, n: int = 2) -> np.ndarray:
    d = np.full((n, n), value)
    np.fill_diagonal(d, 0.0)
    return d


STILL = [[0.0, 0.0], [1.0, 0.0]]


def test_a_one_frame_flip_is_outvoted_and_a_lasting_change_wins() -> None:
    frames = [frame(STILL, [1, 2])] * 5
    flip = [pair_matrix(v) for v in (0.2, 0.2, 0.9, 0.2, 0.2)]
    assert [m[0, 1] for m in steadied_distances(frames, flip, 1)] == [0.2] * 5
    lasting = [pair_matrix(v) for v in (0.2, 0.2, 0.9, 0.9, 0.9)]
    # the first changed frame is outvoted by its past, the next ones follow the change
    assert [m[0, 1] for m in steadied_distances(frames, lasting, 1)] == [0.2, 0.2, 0.9, 0.9, 0.9]
    # an end frame has two values: their mean
    assert steadied_distances(frames[:2], [pair_matrix(0.2), pair_matrix(0.6)], 1)[0][0, 1] == pytest.approx(0.4)


def test_window_zero_is_the_frames_own_distances() -> None:
    rng = np.random.default_rng(0)
    frames = [frame(rng.uniform(0, 3, (4, 2)), [1, 2, 3, 4]) for _ in range(4)]
    matrices = [rng.random((4, 4)) for _ in frames]
    out = steadied_distances(frames, matrices, 0)
    assert all(np.array_equal(a, b) and a is not b for a, b in zip(out, matrices))


def test_people_who_walked_or_are_absent_are_not_read() -> None:
    moved = [[0.0, 0.0], [1.0 + 2 * STILL_TOLERANCE_M, 0.0]]
    frames = [frame(STILL, [1, 2]), frame(moved, [1, 2]), frame(STILL, [1, 2])]
    out = steadied_distances(frames, [pair_matrix(v) for v in (0.9, 0.1, 0.9)], 1)
    assert out[1][0, 1] == 0.1  # person 2 walked: frame 1 is judged on its own
    assert out[0][0, 1] == 0.9 and out[2][0, 1] == 0.9
    # ids matched by value, not row: person 2 is row 0 of the middle frame; person 3 absent elsewhere
    frames = [frame(STILL, [1, 2]), frame([[1.0, 0.0], [0.0, 0.0], [5.0, 5.0]], [2, 1, 3]), frame(STILL, [1, 2])]
    middle = pair_matrix(0.9, 3)
    middle[0, 1] = middle[1, 0] = 0.1
    out = steadied_distances(frames, [pair_matrix(0.1), middle, pair_matrix(0.1)], 1)
    assert out[1][0, 1] == 0.1 and out[1][0, 2] == 0.9  # person 3's pairs: the frame's own
    assert out[0][0, 1] == 0.1


def test_bad_input_names_the_problem() -> None:
    frames = [frame(STILL, [1, 2])]
    with pytest.raises(ValueError, match="whole number of frames"):
        steadied_distances(frames, [pair_matrix(0.5)], -1)
    with pytest.raises(ValueError, match="1 frames but 2 distance matrices"):
        steadied_distances(frames, [pair_matrix(0.5)] * 2, 1)
    with pytest.raises(ValueError, match="frame 1: person_ids"):
        detect_groups_over_time([STILL, STILL], [[0.0, 0.0]] * 2, [[1, 2], [1, 1]])
    with pytest.raises(ValueError, match="one entry per frame"):
        detect_groups_over_time([STILL], [[0.0, 0.0]] * 2, [[1, 2]])


def test_over_time_at_window_zero_is_detect_groups_and_steadies_a_flip() -> None:
    rng = np.random.default_rng(3)
    positions = [rng.uniform(0, 4, (7, 2)) for _ in range(3)]
    orientations = [rng.uniform(-np.pi, np.pi, 7) for _ in range(3)]
    ids = [np.arange(7)] * 3
    alone = detect_groups_over_time(positions, orientations, ids, window=0)
    assert all(np.array_equal(a, detect_groups(p, o)) for a, p, o in zip(alone, positions, orientations))
    # two people facing each other in every frame but one, where both look away
    facing = [np.array([0.0, np.pi])] * 5
    facing[2] = np.array([np.pi, 0.0])
    still = [np.array(STILL)] * 5
    per_frame = detect_groups_over_time(still, facing, [[1, 2]] * 5, window=0)
    assert per_frame[2].tolist() == [0, 1] and per_frame[1].tolist() == [0, 0]
    assert [labels.tolist() for labels in detect_groups_over_time(still, facing, [[1, 2]] * 5)] == [[0, 0]] * 5


def test_simulated_recordings_are_seeded_and_frame_rate_varied() -> None:
    a = ev.simulated_recordings(n_episodes=1, steps=40, seed=5, strides=(5, 20))
    b = ev.simulated_recordings(n_episodes=1, steps=40, seed=5, strides=(5, 20))
    assert [len(r) for r in a] == [9, 3]
    assert all(np.array_equal(x.orientations, y.orientations) and np.array_equal(x.positions, y.positions)
               for ra, rb in zip(a, b) for x, y in zip(ra, rb))


def test_choose_window_prints_every_window(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "w.json"
    assert main(["groups", "choose-window", "--episodes", "1", "--steps", "60", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "| every 80 steps |" in text and f"TEMPORAL_WINDOW = {TEMPORAL_WINDOW}" in text
    report = json.loads(out.read_text())
    assert set(report["f1"]["all"]) == {"0", "1", "2", "3", "5", "8"}


@needs_data
def test_score_steadies_by_default_and_window_zero_is_frame_by_frame(capsys: pytest.CaptureFixture[str],
                                                                     tmp_path: Path) -> None:
    per_frame, steadied = tmp_path / "0.json", tmp_path / "1.json"
    assert main(["groups", "score", "--temporal-window", "0", "--json", str(per_frame)]) == 0
    assert main(["groups", "score", "--json", str(steadied)]) == 0
    capsys.readouterr()
    f1 = {name: json.loads(path.read_text())["scores"]["T=1"] for name, path in
          (("frame", per_frame), ("steadied", steadied))}
    assert json.loads(steadied.read_text())["temporal_window"] == TEMPORAL_WINDOW == 1
    # docs/groups.md, "Over a recording": the default detector, frame by frame and over the recordings
    assert [round(f1["frame"][k]["f1"], 3) for k in ("synthetic", "coffee_break", "cocktail_party", "mean")] == \
        [0.921, 0.644, 0.628, 0.731]
    assert [round(f1["steadied"][k]["f1"], 3) for k in ("synthetic", "coffee_break", "cocktail_party", "mean")] == \
        [0.909, 0.648, 0.654, 0.737]


def test_a_recording_in_centimetres_is_warned_about() -> None:
    centimetres = [np.array([[0.0, 0.0], [80.0, 0.0], [500.0, 500.0], [580.0, 500.0]])] * 2
    facing = [np.array([0.0, np.pi, 0.0, np.pi])] * 2
    with pytest.warns(UserWarning, match=r"stand about 80 apart.*dividing them by 100"):
        detect_groups_over_time(centimetres, facing, [[1, 2, 3, 4]] * 2)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # metres: no warning
        labels = detect_groups_over_time([c / 100 for c in centimetres], facing, [[1, 2, 3, 4]] * 2)
    assert [x.tolist() for x in labels] == [[0, 0, 1, 1]] * 2


def test_frames_of_another_sequence_are_not_neighbours_in_time() -> None:
    def at(sequence: str) -> Frame:
        return Frame(np.array(STILL), np.zeros(2), np.array([1, 2]), [], sequence)

    values = [pair_matrix(v) for v in (0.2, 0.2, 0.9)]
    two = steadied_distances([at("seq1"), at("seq1"), at("seq2")], values, 1)
    assert [m[0, 1] for m in two] == [0.2, 0.2, 0.9]  # the last frame is a sequence of its own
    one = steadied_distances([at("")] * 3, values, 1)
    assert [m[0, 1] for m in one] == [0.2, 0.2, pytest.approx(0.55)]  # one recording: its neighbour counts


def test_ids_are_matched_by_value_when_a_frame_lists_them_in_another_order() -> None:
    # same people, same count, other row order: the row of each id must be looked up
    frames = [frame(STILL, [1, 2]), frame(STILL[::-1], [2, 1]), frame(STILL, [1, 2])]
    middle = pair_matrix(0.9)
    out = steadied_distances(frames, [pair_matrix(0.1), middle, pair_matrix(0.1)], 1)
    assert out[1][0, 1] == 0.1
    # rows matched by position, not by id, would read person 1 at person 2's place: moved, unread
    three = [frame([[0, 0], [1, 0], [2, 0]], [1, 2, 3]), frame([[2, 0], [0, 0], [1, 0]], [3, 1, 2])]
    first = np.array([[0, 0.1, 0.9], [0.1, 0, 0.9], [0.9, 0.9, 0]])
    second = np.array([[0, 0.9, 0.9], [0.9, 0, 0.5], [0.9, 0.5, 0]])  # rows: 3, 1, 2
    out = steadied_distances(three, [first, second], 1)
    assert out[0][0, 1] == pytest.approx(0.3)  # persons 1 and 2: (0.1 + 0.5) / 2
    assert out[0][0, 2] == pytest.approx(0.9)


def test_one_walker_leaves_the_others_steadied() -> None:
    still = [[0.0, 0.0], [1.0, 0.0], [3.0, 0.0]]
    walked = [[0.0, 0.0], [1.0, 0.0], [3.0 + 2 * STILL_TOLERANCE_M, 0.0]]
    frames = [frame(still, [1, 2, 3]), frame(walked, [1, 2, 3]), frame(still, [1, 2, 3])]
    matrices = [np.full((3, 3), 0.2), np.full((3, 3), 0.8), np.full((3, 3), 0.2)]
    out = steadied_distances(frames, matrices, 1)
    assert out[1][0, 1] == 0.2  # 1 and 2 stood still: outvoted
    assert out[1][0, 2] == 0.8 and out[1][1, 2] == 0.8  # 3 walked: its pairs are the frame's own
    with pytest.raises(ValueError, match="tolerance_m must be a distance >= 0"):
        steadied_distances(frames, matrices, 1, tolerance_m=-0.5)


def test_over_time_keeps_the_asked_method() -> None:
    rng = np.random.default_rng(4)
    positions = [rng.uniform(0, 3, (8, 2)) for _ in range(2)]
    orientations = [rng.uniform(-np.pi, np.pi, 8) for _ in range(2)]
    got = detect_groups_over_time(positions, orientations, [np.arange(8)] * 2, method="dbscan", window=0)
    assert all(np.array_equal(a, detect_groups(p, o, method="dbscan")) for a, p, o in zip(got, positions, orientations))


def test_the_window_the_tolerance_and_eps_are_what_is_asked() -> None:
    frames = [frame(STILL, [1, 2])] * 3
    matrices = [pair_matrix(v) for v in (0.2, 0.8, 0.2)]
    for bad in (1.5, True, "1"):
        with pytest.raises(ValueError, match="whole number of frames"):
            steadied_distances(frames, matrices, bad)  # type: ignore[arg-type]
    # a tolerance of 0 reads only people who did not move at all; exactly the tolerance still counts
    assert steadied_distances(frames, matrices, 1, tolerance_m=0.0)[1][0, 1] == 0.2
    moved = [frame([[0.0, 0.0], [1.5, 0.0]], [1, 2]), frame(STILL, [1, 2])]
    assert steadied_distances(moved, [pair_matrix(0.2), pair_matrix(0.8)], 1, tolerance_m=0.5)[1][0, 1] == \
        pytest.approx(0.5)
    # eps is used, not only the stored one
    positions, facing = [np.array(STILL)] * 2, [np.array([0.0, np.pi])] * 2
    assert detect_groups_over_time(positions, facing, [[1, 2]] * 2)[0].tolist() == [0, 0]
    assert detect_groups_over_time(positions, facing, [[1, 2]] * 2, eps=0.01)[0].tolist() == [0, 1]


def test_over_time_with_the_fformation_detector_and_its_errors_name_the_frame() -> None:
    rng = np.random.default_rng(5)  # 4-direction frames: the F-formation's quantisation-aware distances matter
    positions, orientations = [], []
    for _ in range(20):
        positions.append(rng.uniform(0, 4, (10, 2)))
        orientations.append(np.round(rng.uniform(-np.pi, np.pi, 10) / (np.pi / 2)) * (np.pi / 2))
    got = detect_groups_over_time(positions, orientations, [np.arange(10)] * 20, method="fformation", window=0)
    assert all(np.array_equal(a, detect_groups(p, o, method="fformation"))
               for a, p, o in zip(got, positions, orientations))
    with pytest.raises(ValueError, match="^frame 1: "):
        detect_groups_over_time([STILL, [[0.0, np.nan], [1.0, 0.0]]], [[0.0, 0.0]] * 2, [[1, 2]] * 2)
    with pytest.raises(ValueError, match="person_ids must be 3 distinct ids"):
        detect_groups_over_time([STILL + [[2.0, 0.0]]], [[0.0, 0.0, 0.0]], [[1, 2]])


def test_a_newcomer_in_someone_s_place_is_not_read_as_them() -> None:
    # person 3 arrives where person 2 stood: a different person, not a still one
    frames = [frame(STILL, [1, 2]), frame(STILL, [1, 3]), frame(STILL, [1, 2])]
    out = steadied_distances(frames, [pair_matrix(0.1), pair_matrix(0.9), pair_matrix(0.1)], 1)
    assert out[1][0, 1] == 0.9  # the pair (1, 3) exists in no other frame
    assert out[0][0, 1] == 0.1 and out[2][0, 1] == 0.1


def test_frames_of_one_person_or_nobody_are_frames_too() -> None:
    positions = [np.array(STILL), np.array([[0.0, 0.0]]), np.zeros((0, 2)), np.array(STILL)]
    orientations = [np.array([0.0, np.pi]), np.array([0.0]), np.zeros(0), np.array([0.0, np.pi])]
    ids = [[1, 2], [1], [], [1, 2]]
    assert [x.tolist() for x in detect_groups_over_time(positions, orientations, ids)] == [[0, 0], [0], [], [0, 0]]



def test_detect_a_recording_folder_writes_its_groups(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "party"
    folder.mkdir()
    rows = ["frame,id,x,y,orientation"]
    for t in range(3):  # two facing pairs in centimetres; in frame 1, c and d turn back to back for a moment
        rows += [f"{t},a,0,0,0", f"{t},b,80,0,3.14159", f"{t},c,900,900,{3.14159 if t == 1 else 0}",
                 f"{t},d,1050,900,{0 if t == 1 else 3.14159}"]
    (folder / "people.csv").write_text("\n".join(rows) + "\n")
    assert main(["groups", "detect", str(folder), "--scale", "100"]) == 0
    written = (folder / "detected_groups.csv").read_text().splitlines()
    assert written[0] == "frame,group,id" and len(written) == 1 + 3 * 4  # both pairs in every frame
    assert "3 frames, 12 person-frames: 6 groups" in capsys.readouterr().out
    out = tmp_path / "frame_by_frame.csv"
    assert main(["groups", "detect", str(folder), "--scale", "100", "--temporal-window", "0", "--out", str(out)]) == 0
    assert len(out.read_text().splitlines()) == 1 + 4 + 2 + 4  # frame 1: only the pair a, b
    assert main(["groups", "detect", str(folder), "--gate", "pose-only"]) == 2
    assert "needs a gate" in capsys.readouterr().err
    scene = tmp_path / "scene.csv"
    scene.write_text("x,y,orientation\n0,0,0\n0.8,0,3.14159\n")
    assert main(["groups", "detect", str(scene), "--out", str(out)]) == 2
    assert "--out applies to a recording" in capsys.readouterr().err
    assert main(["groups", "detect", str(tmp_path)]) == 2  # a folder without people.csv
    assert "no people.csv" in capsys.readouterr().err


def test_a_detected_recording_reads_back_as_an_annotation_of_every_frame(tmp_path: Path,
                                                                        capsys: pytest.CaptureFixture[str]) -> None:
    """A frame where everyone stands alone is written as 'frame,,', so that the detected
    groups, read back as groups.csv, annotate every frame and score 1 against themselves."""
    import json

    folder = tmp_path / "party"
    folder.mkdir()
    rows = ["frame,id,x,y,orientation"]
    for t in range(3):  # frame 1: everyone far apart
        far = 400 if t == 1 else 0
        rows += [f"{t},a,0,0,0", f"{t},b,{80 + far},0,3.14159", f"{t},c,900,{900 + far},0", f"{t},d,980,900,3.14159"]
    (folder / "people.csv").write_text("\n".join(rows) + "\n")
    assert main(["groups", "detect", str(folder), "--scale", "100", "--temporal-window", "0"]) == 0
    written = (folder / "detected_groups.csv").read_text().splitlines()
    assert "1,," in written and len(written) == 1 + 4 + 1 + 4
    (folder / "detected_groups.csv").rename(folder / "groups.csv")
    out = tmp_path / "score.json"
    assert main(["groups", "score", str(folder), "--scale", "100", "--temporal-window", "0", "--json", str(out)]) == 0
    assert "not annotated" not in capsys.readouterr().err
    score = json.loads(out.read_text())["scores"]["T=1"]["party"]
    assert score["n_frames"] == 3 and score["f1"] == 1.0
