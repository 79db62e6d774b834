"""GCFF in NumPy (``mgpi_agent.groups.gcff``): its published detections reproduced, its
units, its settings checked, and its use as a frame scorer."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from mgpi_agent.groups import detect_groups
from mgpi_agent.groups.detector import labels_to_groups
from mgpi_agent.groups.gcff import GCFF, PUBLISHED_SETTINGS, SettingsFileGCFF, gcff_labels
from mgpi_agent.groups.gcff_reference import DATASET_FILES, read_gcff_file
from mgpi_agent.groups.metric import TOLERANCE_ALL, TOLERANCE_TWO_THIRDS, score_frames
from tests.test_group_metric import REFERENCE, needs_reference

TWO_PAIRS = (np.array([[0.0, 0.0], [0.8, 0.0], [9.0, 9.0], [9.8, 9.0]]), np.array([0.0, np.pi, 0.0, np.pi]))


def test_two_facing_pairs_and_a_person_looking_away() -> None:
    positions, orientations = TWO_PAIRS
    assert gcff_labels(positions, orientations, 0.4, 1.0).tolist() == [0, 0, 1, 1]
    # the second pair turns back to back: each votes for a centre of their own
    assert gcff_labels(positions, np.array([0.0, np.pi, np.pi, 0.0]), 0.4, 1.0).tolist() == [0, 0, 1, 2]


def test_it_runs_in_the_recording_s_units() -> None:
    # the visibility penalty is a pure number added to squared distances: units matter, and the
    # detector runs in the recording's own units, as the authors ran it
    rng = np.random.default_rng(0)
    changed = 0
    for _ in range(30):
        metres, orientations = rng.uniform(0, 4, (9, 2)), rng.uniform(-np.pi, np.pi, 9)
        centimetres = gcff_labels(100 * metres, orientations, 50, 15000)
        assert np.array_equal(GCFF(50, 15000, 100).labels(metres, orientations), centimetres)
        changed += not np.array_equal(gcff_labels(metres, orientations, 0.5, 1.5), centimetres)
    assert changed > 0


def test_bad_settings_and_frames_are_named() -> None:
    positions, orientations = TWO_PAIRS
    with pytest.raises(ValueError, match="stride must be a positive number"):
        gcff_labels(positions, orientations, 0.0, 1.0)
    with pytest.raises(ValueError, match="3 people but orientations has 4"):
        gcff_labels(positions[:3], orientations, 0.5, 1.0)
    with pytest.raises(ValueError, match=r"^positions and orientations must be finite \(no NaN or inf\)$"):
        gcff_labels(positions, np.array([0.0, np.nan, 0.0, 0.0]), 0.5, 1.0)
    with pytest.raises(ValueError, match="^mdl must be a positive number, got -1"):
        gcff_labels(positions, orientations, 0.5, -1)
    with pytest.raises(ValueError, match="GCFF.mdl must be a positive number"):
        GCFF(50, -1.0)
    assert gcff_labels(np.zeros((0, 2)), np.zeros(0), 0.5, 1.0).tolist() == []


def test_as_a_frame_scorer_detect_groups_gives_its_partition() -> None:
    rng = np.random.default_rng(1)
    detector = GCFF(40, 20000)
    for _ in range(20):
        positions, orientations = rng.uniform(0, 5, (12, 2)), rng.uniform(-np.pi, np.pi, 12)
        assert np.array_equal(detect_groups(positions, orientations, gate=detector), detector.labels(positions, orientations))


@needs_reference
def test_the_published_detections_are_reproduced() -> None:
    identical, frames = 0, 0
    for key, files in DATASET_FILES.items():
        mine, published, truth = [], [], []
        for name in files:
            sequence = read_gcff_file(REFERENCE / name)
            stride, mdl = sequence.stride, sequence.mdl
            assert PUBLISHED_SETTINGS[sequence.name][:2] == (stride, mdl)  # the headers' settings
            for frame in sequence.frames:
                groups = labels_to_groups(gcff_labels(frame.positions, frame.orientations, stride, mdl), frame.person_ids)
                identical += sorted(map(sorted, groups)) == sorted(map(sorted, frame.detected))
                frames += 1
                mine.append(groups)
                published.append(frame.detected)
                truth.append(frame.truth)
        for tolerance in (TOLERANCE_ALL, TOLERANCE_TWO_THIRDS):
            assert score_frames(mine, truth, tolerance).f1 == pytest.approx(
                score_frames(published, truth, tolerance).f1, abs=1e-3), key
    # one Coffee Break frame (Seq1, frame 27) ends in another local optimum of the same energy search
    assert (identical, frames) == (538, 539)


def test_the_label_free_choice_and_the_command_line(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from mgpi_agent.cli import main
    from mgpi_agent.groups import evaluation as ev
    from mgpi_agent.groups.commands import _gcff
    from mgpi_agent.groups.transfer import threshold_frames

    frames = threshold_frames(6)
    stride, mdl, f1 = ev.choose_gcff(frames, strides=(40, 70), mdls=(10000, 30000))
    assert f1.shape == (2, 2) and f1[(40, 70).index(stride), (10000, 30000).index(mdl)] == f1.max()
    assert _gcff("gcff") == GCFF() and _gcff("gcff:50,8000") == GCFF(50, 8000, 100)
    assert _gcff("gcff:30,6000,60") == GCFF(*PUBLISHED_SETTINGS["Synth"])
    for bad in ("gcff:70", "gcff:a,b", "gcff:70,0"):
        with pytest.raises(ValueError, match="gcff:STRIDE,MDL|must be a positive number"):
            _gcff(bad)
    out = tmp_path / "gcff.json"
    assert main(["groups", "choose-gcff", "--threshold-scenes", "4", "--json", str(out)]) == 0
    assert "best: stride" in capsys.readouterr().out
    assert np.array(json.loads(out.read_text())["f1"]).shape == (len(ev.GCFF_STRIDES_CM), len(ev.GCFF_MDLS_CM2))


def test_an_expansion_move_switches_a_group_whole_only_when_its_cost_is_worth_it() -> None:
    from mgpi_agent.groups.gcff import _expand

    # label 1's two people: one is 5 cheaper at label 0, the other 0.8 dearer
    cost = np.array([[0.0, 9.0], [0.0, 5.0], [0.8, 0.0]])
    labels = np.array([0, 1, 1])
    # one by one saves 5; all together saves 4.2 plus the group's cost mdl
    assert _expand(cost, labels, 0, mdl=0.5).tolist() == [0, 0, 1]  # 4.7 < 5: one by one
    assert _expand(cost, labels, 0, mdl=1.0).tolist() == [0, 0, 0]  # 5.2 > 5: the whole group
    assert _expand(cost, labels, 1, mdl=5.0).tolist() == [0, 1, 1]  # 9 dearer at label 1, saving 5: stays
    assert _expand(cost, labels, 1, mdl=10.0).tolist() == [1, 1, 1]  # saving 10 is worth 9


def test_one_person_is_a_group_of_one_and_small_settings_are_settings() -> None:
    assert gcff_labels(np.array([[1.0, 2.0]]), np.array([0.3]), 0.5, 1.0).tolist() == [0]
    assert GCFF(0.5, 0.5, 1.0).labels(*TWO_PAIRS).tolist() == [0, 0, 1, 1]


DATA = os.environ.get("SOCIAL_PARTY_DATA")


@pytest.mark.skipif(not (DATA and Path(DATA, "CocktailParty").is_dir()),
                    reason="needs SOCIAL_PARTY_DATA (the public data sets)")
def test_gcff_held_to_the_label_free_rule_scores_the_documented_row(tmp_path, capsys) -> None:
    import json

    from mgpi_agent.cli import main

    out = tmp_path / "gcff.json"
    assert main(["groups", "score", "--gate", "gcff", "--temporal-window", "0", "--json", str(out)]) == 0
    capsys.readouterr()
    scores = json.loads(out.read_text())["scores"]
    # docs/groups.md, "GCFF, label-free and as published"
    assert [round(scores["T=1"][k]["f1"], 3) for k in ("synthetic", "coffee_break", "cocktail_party", "mean")] == \
        [0.717, 0.435, 0.640, 0.598]
    assert round(scores["T=2/3"]["mean"]["f1"], 3) == 0.814


@pytest.mark.skipif(not (DATA and Path(DATA, "CocktailParty").is_dir()),
                    reason="needs SOCIAL_PARTY_DATA (the public data sets)")
def test_gcff_with_each_sequence_s_settings_file_scores_the_published_numbers(tmp_path, capsys) -> None:
    """`--gate gcff:settings` reads every sequence's settings_gc.mat (Coffee Break's two
    differ): GCFF's published F1 (docs/groups.md; one Coffee Break frame ends elsewhere)."""
    import json

    from mgpi_agent.cli import main

    out = tmp_path / "settings.json"
    assert main(["groups", "score", "--gate", "gcff:settings", "--temporal-window", "0", "--json", str(out)]) == 0
    capsys.readouterr()
    scores = json.loads(out.read_text())["scores"]["T=1"]
    assert [round(scores[k]["f1"], 3) for k in ("synthetic", "coffee_break", "cocktail_party", "mean")] == \
        [0.909, 0.626, 0.640, 0.725]


def test_gcff_settings_files_of_a_user_s_sequences(tmp_path, capsys) -> None:
    """Each sequence folder's own setting, in the files' units (here centimetres), equals GCFF
    given that setting by hand; a missing or malformed settings file and options that would
    change GCFF's groups are refused with what to do."""
    import json

    import scipy.io

    from mgpi_agent.cli import main
    from tests.test_group_frames import write_mat

    frames = [np.array([[1, 0, 0, 0.0], [2, 90, 0, np.pi], [3, 160, 40, np.pi], [4, 700, 0, 0.0]]),
              np.array([[1, 0, 0, 0.0], [2, 60, 0, np.pi], [3, 400, 0, 0.0], [4, 480, 0, np.pi]])]
    truth = [[[1, 2, 3]], [[1, 2], [3, 4]]]
    for name, (stride, mdl) in (("a", (70, 30000)), ("b", (20, 700))):
        write_mat(tmp_path / "rec" / name, frames, truth)
        scipy.io.savemat(tmp_path / "rec" / name / "settings_gc.mat", {"stride": stride, "mdl": mdl})

    def f1(path: Path, gate: str) -> float:
        out = tmp_path / "out.json"
        assert main(["groups", "score", str(path), "--scale", "100", "--temporal-window", "0", "--gate", gate,
                     "--json", str(out)]) == 0
        capsys.readouterr()
        return json.loads(out.read_text())["scores"]["T=1"][path.name]["f1"]

    by_file = {name: f1(tmp_path / "rec" / name, "gcff:settings") for name in "ab"}
    assert by_file == {"a": f1(tmp_path / "rec" / "a", "gcff:70,30000"), "b": f1(tmp_path / "rec" / "b", "gcff:20,700")}
    assert by_file["a"] != by_file["b"]  # the two settings give other groups: each file was read
    pooled = f1(tmp_path / "rec", "gcff:settings")
    assert min(by_file.values()) <= pooled <= max(by_file.values())
    (tmp_path / "rec" / "b" / "settings_gc.mat").unlink()
    assert main(["groups", "score", str(tmp_path / "rec"), "--scale", "100", "--gate", "gcff:settings"]) == 2
    assert "settings_gc.mat: file not found" in capsys.readouterr().err
    scipy.io.savemat(tmp_path / "rec" / "b" / "settings_gc.mat", {"stride": -1.0, "mdl": 700})
    assert main(["groups", "score", str(tmp_path / "rec"), "--scale", "100", "--gate", "gcff:settings"]) == 2
    assert "expected a positive number stride" in capsys.readouterr().err
    assert main(["groups", "score", str(tmp_path / "rec" / "a"), "--gate", "gcff:settings", "--eps", "0.3"]) == 2
    assert "give it no --eps" in capsys.readouterr().err
    with pytest.raises(ValueError, match="not a frame alone"):
        detect_groups(frames[0][:, 1:3] / 100, frames[0][:, 3], gate=SettingsFileGCFF())
