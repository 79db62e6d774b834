"""The F-formation group metric, by hand and against GCFF's published scores."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from mgpi_agent.groups.gcff_reference import (
    DATASET_FILES,
    find_reference_dir,
    load_gcff_reference,
    read_gcff_file,
)
from mgpi_agent.groups.metric import (
    TOLERANCE_ALL,
    TOLERANCE_TWO_THIRDS,
    GroupScores,
    frame_precision_recall,
    normalise_groups,
    score_datasets,
    score_frames,
)

REPO = Path(__file__).resolve().parents[1]
REFERENCE = find_reference_dir(REPO.parent / "shared" / "reference" / "gcff")
needs_reference = pytest.mark.skipif(
    REFERENCE is None,
    reason="GCFF reference files not found: set SOCIAL_PARTY_REFERENCE or provide "
    "<repo>/../shared/reference/gcff",
)

BOTH = (TOLERANCE_ALL, TOLERANCE_TWO_THIRDS)


# --------------------------------------------------------------------------- one frame


@pytest.mark.parametrize("tolerance", BOTH)
def test_exact_match_is_perfect(tolerance: float) -> None:
    truth = [[1, 2, 3], [4, 5]]
    assert frame_precision_recall([[5, 4], [3, 1, 2]], truth, tolerance) == (1.0, 1.0)


def test_two_of_three_matches_only_at_two_thirds() -> None:
    truth = [[1, 2, 3]]
    detected = [[1, 2]]  # 2 shared / max(2, 3) = 2/3 exactly
    assert frame_precision_recall(detected, truth, TOLERANCE_TWO_THIRDS) == (1.0, 1.0)
    assert frame_precision_recall(detected, truth, TOLERANCE_ALL) == (0.0, 0.0)
    # a superset is penalised the same way: 3 shared / max(4, 3) = 3/4
    assert frame_precision_recall([[1, 2, 3, 4]], truth, TOLERANCE_TWO_THIRDS) == (1.0, 1.0)
    assert frame_precision_recall([[1, 2, 3, 4]], truth, TOLERANCE_ALL) == (0.0, 0.0)


def test_below_two_thirds_does_not_match() -> None:
    # 2 shared / max(2, 4) = 1/2 < 2/3
    assert frame_precision_recall([[1, 2]], [[1, 2, 3, 4]], TOLERANCE_TWO_THIRDS) == (0.0, 0.0)
    # 4 of 6 is exactly 2/3: matches
    assert frame_precision_recall([[1, 2, 3, 4]], [[1, 2, 3, 4, 5, 6]], TOLERANCE_TWO_THIRDS) == (
        1.0,
        1.0,
    )


def test_partial_frame_counts_each_side() -> None:
    truth = [[1, 2], [3, 4], [5, 6, 7]]
    detected = [[1, 2], [3, 4, 5], [6, 7]]  # one exact; {6,7} is 2/3 of {5,6,7}
    assert frame_precision_recall(detected, truth, TOLERANCE_ALL) == pytest.approx((1 / 3, 1 / 3))
    p, r = frame_precision_recall(detected, truth, TOLERANCE_TWO_THIRDS)
    # {3,4,5} vs {3,4}: 2/3 -> matches too; every detected and true group matched
    assert (p, r) == pytest.approx((1.0, 1.0))


@pytest.mark.parametrize("tolerance", BOTH)
def test_singletons_are_ignored_on_both_sides(tolerance: float) -> None:
    truth = [[1, 2], [3], [4]]
    detected = [[1, 2], [3], [5], [6]]
    assert frame_precision_recall(detected, truth, tolerance) == (1.0, 1.0)
    # singletons alone are "no groups"
    assert frame_precision_recall([[1], [2]], [[3], [4]], tolerance) == (1.0, 1.0)


@pytest.mark.parametrize("tolerance", BOTH)
def test_empty_frame_conventions(tolerance: float) -> None:
    assert frame_precision_recall([], [], tolerance) == (1.0, 1.0)
    assert frame_precision_recall([], [[1, 2]], tolerance) == (1.0, 0.0)
    assert frame_precision_recall([[1], [2]], [[1, 2]], tolerance) == (1.0, 0.0)
    assert frame_precision_recall([[1, 2]], [], tolerance) == (0.0, 1.0)
    assert frame_precision_recall([[1, 2]], [[1], [2]], tolerance) == (0.0, 1.0)


@pytest.mark.parametrize("tolerance", BOTH)
def test_duplicates_count_once(tolerance: float) -> None:
    # an id repeated inside a group counts once
    assert frame_precision_recall([[1, 1, 2]], [[1, 2]], tolerance) == (1.0, 1.0)
    # a group listed twice counts once (no inflated precision)
    assert frame_precision_recall([[1, 2], [2, 1], [3, 4]], [[1, 2], [5, 6]], tolerance) == (
        0.5,
        0.5,
    )
    # a repeated id does not make a singleton a pair
    assert normalise_groups([[7, 7], [1, 2], [2, 1]]) == [frozenset({1, 2})]


def test_ids_may_be_any_hashable() -> None:
    assert frame_precision_recall([("a", "b")], [{"b", "a"}], TOLERANCE_ALL) == (1.0, 1.0)


@pytest.mark.parametrize("bad", [0.0, -0.5, 1.5, math.nan])
def test_tolerance_is_checked(bad: float) -> None:
    with pytest.raises(ValueError, match="tolerance"):
        frame_precision_recall([[1, 2]], [[1, 2]], bad)


# --------------------------------------------------------------------------- many frames


def test_f1_comes_from_averaged_precision_and_recall() -> None:
    detected = [[[1, 2]], [[1, 2]]]
    truth = [[[1, 2]], []]  # frame 2: no true group -> P=0, R=1
    s = score_frames(detected, truth, TOLERANCE_ALL)
    assert s == GroupScores(0.5, 1.0, 2 * 0.5 * 1.0 / 1.5, 2)
    # not the mean of per-frame F1 (which would be (1 + 0) / 2)
    assert s.f1 != pytest.approx(0.5)


def test_score_frames_checks_lengths() -> None:
    with pytest.raises(ValueError, match="frames"):
        score_frames([[]], [[], []])
    with pytest.raises(ValueError, match="at least one frame"):
        score_frames([], [])


def test_score_datasets_means_over_datasets() -> None:
    detected = {"a": [[[1, 2]]], "b": [[[1, 2]], [[3, 4]]]}
    truth = {"a": [[[1, 2]]], "b": [[[1, 3]], [[3, 4]]]}
    s = score_datasets(detected, truth)
    assert s.per_dataset["a"].f1 == 1.0
    assert s.per_dataset["b"].precision == 0.5
    assert s.mean.f1 == pytest.approx((1.0 + 0.5) / 2)
    assert s.mean.n_frames == 3
    with pytest.raises(ValueError, match="different data sets"):
        score_datasets({"a": []}, {"b": []})


# --------------------------------------------------------------------------- GCFF fixture

EXPECTED_F1 = {
    TOLERANCE_ALL: {
        "synthetic": 0.909,
        "coffee_break": 0.625,
        "cocktail_party": 0.640,
        "mean": 0.725,
    },
    TOLERANCE_TWO_THIRDS: {
        "synthetic": 0.973,
        "coffee_break": 0.879,
        "cocktail_party": 0.848,
        "mean": 0.900,
    },
}


@pytest.fixture(scope="module")
def gcff() -> dict:
    assert REFERENCE is not None
    return load_gcff_reference(REFERENCE)


@needs_reference
def test_reference_reader(gcff: dict) -> None:
    assert {k: len(v) for k, v in gcff.items()} == {
        "synthetic": 100,
        "coffee_break": 45 + 74,
        "cocktail_party": 320,
    }
    first = gcff["coffee_break"][0]
    assert first.sequence == "CoffeeBreak/Seq1" and first.frame == 1
    assert first.person_ids.tolist() == [1, 2, 4, 5, 6, 7, 8]
    assert first.positions.shape == (7, 2) and first.orientations.shape == (7,)
    assert first.truth == [[4, 5], [1, 2]]
    assert first.detected == [[1], [2, 4], [5, 6], [7, 8]]
    assert first.seconds == pytest.approx(0.009334)
    assert gcff["coffee_break"][45].sequence == "CoffeeBreak/Seq2"
    seq = read_gcff_file(REFERENCE / DATASET_FILES["cocktail_party"][0])
    assert seq.name == "CocktailParty" and seq.stride == 70 and seq.mdl == 30000
    assert seq.frames[0].timestamp == 1275403283290866
    for frames in gcff.values():
        for f in frames:  # GCFF partitions exactly the people present
            assert set().union(*f.detected) == set(f.person_ids.tolist())
    # Cocktail Party's annotation names, in 9 frames, a person with no P line
    absent = [
        f for f in gcff["cocktail_party"] if not set().union(*f.truth) <= set(f.person_ids.tolist())
    ]
    assert len(absent) == 9


@needs_reference
@pytest.mark.parametrize("tolerance", BOTH)
def test_gcff_reproduces_published_f1(gcff: dict, tolerance: float) -> None:
    scores = score_datasets(
        {k: [f.detected for f in v] for k, v in gcff.items()},
        {k: [f.truth for f in v] for k, v in gcff.items()},
        tolerance,
    )
    got = {k: round(s.f1, 3) for k, s in scores.per_dataset.items()}
    got["mean"] = round(scores.mean.f1, 3)
    assert got == EXPECTED_F1[tolerance]
    for s in [*scores.per_dataset.values(), scores.mean]:
        assert 0.5 < s.precision <= 1.0 and 0.5 < s.recall <= 1.0
        assert min(s.precision, s.recall) <= s.f1 <= max(s.precision, s.recall)
    # a looser tolerance can only help
    if tolerance == TOLERANCE_TWO_THIRDS:
        strict = EXPECTED_F1[TOLERANCE_ALL]
        assert all(got[k] >= strict[k] for k in got)


def test_missing_reference_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="out_Synth.txt"):
        load_gcff_reference(tmp_path, ("synthetic",))


def test_malformed_reference_names_line(tmp_path: Path) -> None:
    path = tmp_path / "out_X.txt"
    path.write_text("DATASET X stride 1 mdl 1 nframes 1\nFRAME 1 1 1 0.1\nP 1 2.0\n")
    with pytest.raises(ValueError, match=r"out_X.txt:3"):
        read_gcff_file(path)
    path.write_text("DATASET X stride 1 mdl 1 nframes 2\nFRAME 1 1 1 0.1\nP 1 2.0 3.0 0.0\n")
    with pytest.raises(ValueError, match="nframes 2"):
        read_gcff_file(path)
