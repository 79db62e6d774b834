"""The adaptive cut: the average-linkage dendrogram cut per frame where its silhouette is highest."""

from __future__ import annotations

import json

import numpy as np
import pytest
from sklearn.metrics import silhouette_score

from mgpi_agent.cli import main
from mgpi_agent.groups import GroupDetector, detect_groups
from mgpi_agent.groups.detector import (
    ADAPTIVE_GUARD,
    ADAPTIVE_LOWER,
    ADAPTIVE_THRESHOLD,
    METHODS,
    adaptive_cuts,
    cluster,
    labels_to_groups,
    silhouettes,
    stored_detector,
)
from mgpi_agent.groups.evaluation import GATE_EPS_GRID, choose_adaptive
from mgpi_agent.groups.frames import Frame
from mgpi_agent.groups.gate import default_gate


def groups_of(labels: np.ndarray) -> list[list[int]]:
    return sorted(labels_to_groups(labels, min_size=2))


def blocks(sizes: list[int], within: list[float], between: float) -> np.ndarray:
    """A distance matrix of consecutive blocks: ``within[b]`` inside block ``b``, ``between`` across."""
    n = sum(sizes)
    d = np.full((n, n), between)
    start = 0
    for size, w in zip(sizes, within, strict=True):
        d[start:start + size, start:start + size] = w
        start += size
    np.fill_diagonal(d, 0.0)
    return d


def random_frame(rng: np.random.Generator, n: int) -> np.ndarray:
    points = rng.uniform(0.0, 1.0, (n, 2))
    d = np.sqrt(((points[:, None] - points[None]) ** 2).sum(-1))
    return d / d.max()


def test_silhouettes_are_scikit_learns():
    rng = np.random.default_rng(0)
    for n in (3, 5, 8, 20):
        d = random_frame(rng, n)
        labels = rng.integers(0, rng.integers(2, n + 1), size=(6, n))
        values = silhouettes(d, labels)
        for row, value in zip(labels, values, strict=True):
            k = np.unique(row).shape[0]
            if 2 <= k <= n - 1:
                assert value == pytest.approx(silhouette_score(d, row, metric="precomputed"), abs=1e-12)
            else:
                assert np.isnan(value)
    d = random_frame(rng, 4)
    assert np.isnan(silhouettes(d, np.zeros((1, 4), dtype=int))).all()
    assert np.isnan(silhouettes(d, np.arange(4)[None])).all()


def test_groups_of_different_spacing_need_a_cut_per_frame():
    # frame 1: a tight group and a loose one (mean distance 0.77) far apart; frame 2: two
    # tight groups 0.75 apart. No one threshold cuts both right; the per-frame cut does.
    loose = blocks([3, 3], [0.1, 0.77], 0.98)
    close = blocks([3, 3], [0.3, 0.3], 0.75)
    truth = [[0, 1, 2], [3, 4, 5]]
    for t in GATE_EPS_GRID:
        right = [groups_of(cluster(d, t, method="average")) == truth for d in (loose, close)]
        assert not all(right), t
    assert groups_of(cluster(loose, 0.74, method="average")) == [[0, 1, 2]]  # the default splits the loose one
    for d in (loose, close):
        assert groups_of(cluster(d, ADAPTIVE_THRESHOLD, method="adaptive")) == truth


def test_the_cut_stays_between_its_bounds():
    d = blocks([3, 3], [0.1, 0.77], 0.98)
    # no merge above the threshold: with 0.7 the loose group stays apart
    assert groups_of(cluster(d, 0.7, method="adaptive")) == [[0, 1, 2]]
    # merges up to the lower bound are always made, whatever the silhouette says
    assert groups_of(cluster(d, 0.99, method="adaptive", lower=0.99)) == [[0, 1, 2, 3, 4, 5]]
    # a threshold at or below the lower bound is average linkage at that threshold
    rng = np.random.default_rng(1)
    for _ in range(20):
        m = random_frame(rng, 9)
        for t in (0.2, 0.4, 0.5):
            np.testing.assert_array_equal(cluster(m, t, method="adaptive", lower=0.5),
                                          cluster(m, t, method="average"))


def test_the_guard_decides_between_one_group_and_a_split():
    # one group of 6 with a weak seam (mean distance 0.6 across it, 0.2 inside each half)
    d = blocks([3, 3], [0.2, 0.2], 0.6)
    split = silhouettes(d, np.array([[0, 0, 0, 1, 1, 1]]))[0]
    assert 0.3 < split < 0.9
    # cuts tried: 0.3 (the two halves) and 0.6 (everyone together, scored by the guard)
    assert groups_of(cluster(d, 0.8, method="adaptive", lower=0.3, guard=split - 0.01)) == [[0, 1, 2], [3, 4, 5]]
    assert groups_of(cluster(d, 0.8, method="adaptive", lower=0.3, guard=split + 0.01)) == [[0, 1, 2, 3, 4, 5]]
    # with everyone alone also in the window, a guard win goes to the lowest cut
    assert groups_of(cluster(d, 0.8, method="adaptive", lower=0.1, guard=split + 0.01)) == []


def test_cuts_are_the_merge_heights_in_the_window():
    d = blocks([3, 3], [0.1, 0.77], 0.98)
    cuts, labels = adaptive_cuts(d, 0.5, 0.8)
    np.testing.assert_allclose(cuts, [0.5, 0.77])
    assert labels.shape == (2, 6)
    assert [len(set(row)) for row in labels] == [4, 2]


def test_choice_on_frames_agrees_with_cluster():
    rng = np.random.default_rng(2)
    frames, matrices = [], {}
    for k in range(12):
        n = int(rng.integers(2, 10))
        d = random_frame(rng, n)
        positions = np.full((n, 2), float(k))
        matrices[k] = d
        truth = [list(range(n // 2)), list(range(n // 2, n))]
        frames.append(Frame(positions=positions, orientations=np.zeros(n), person_ids=list(range(n)),
                            truth=truth))

    def fn(positions: np.ndarray, orientations: np.ndarray) -> np.ndarray:
        return matrices[int(positions[0, 0])]

    from mgpi_agent.groups.metric import TOLERANCE_ALL, score_frames

    lowers, guards, cands = (0.2, 0.5), (0.1, 0.4), (0.3, 0.6, 0.9)
    lower, guard, threshold, f1 = choose_adaptive(fn, frames, cands, lowers, guards)
    assert f1.shape == (2, 2, 3)
    for i, lo in enumerate(lowers):
        for j, g in enumerate(guards):
            for k, t in enumerate(cands):
                detected = [labels_to_groups(cluster(matrices[n], t, method="adaptive", lower=lo, guard=g))
                            for n in range(12)]
                assert f1[i, j, k] == score_frames(detected, [f.truth for f in frames], TOLERANCE_ALL).f1
    assert f1[lowers.index(lower), guards.index(guard), cands.index(threshold)] == f1.max()


@pytest.mark.parametrize("bad", [{"lower": -0.1}, {"lower": float("nan")}, {"guard": 1.5},
                                 {"guard": float("inf")}])
def test_bad_parameters_raise(bad):
    d = blocks([2, 2], [0.1, 0.1], 0.9)
    with pytest.raises(ValueError):
        cluster(d, 0.8, method="adaptive", **bad)


def test_bad_input_raises():
    with pytest.raises(ValueError, match="square"):
        cluster(np.zeros((2, 3)), 0.8, method="adaptive")
    with pytest.raises(ValueError, match="finite"):
        cluster(np.array([[0.0, np.nan], [np.nan, 0.0]]), 0.8, method="adaptive")
    with pytest.raises(ValueError, match="eps"):
        cluster(np.zeros((3, 3)), 0.0, method="adaptive")
    with pytest.raises(ValueError, match="method"):
        cluster(np.zeros((3, 3)), 0.8, method="silhouette")  # type: ignore[arg-type]
    assert cluster(np.zeros((0, 0)), 0.8, method="adaptive").shape == (0,)
    np.testing.assert_array_equal(cluster(np.zeros((1, 1)), 0.8, method="adaptive"), [0])


def test_wired_through_detector_and_cli(tmp_path, capsys):
    gate = default_gate()
    if gate is None:
        pytest.skip("no shipped gate installed")
    assert "adaptive" in METHODS
    assert stored_detector(gate, "adaptive") == ("adaptive", ADAPTIVE_THRESHOLD)
    pair = np.array([[0.0, 0.0], [0.8, 0.0], [9.0, 9.0], [9.8, 9.0]])
    facing = np.array([0.0, np.pi, 0.0, np.pi])
    labels = detect_groups(pair, facing, gate, method="adaptive")
    assert groups_of(labels) == [[0, 1], [2, 3]]
    np.testing.assert_array_equal(GroupDetector(gate, method="adaptive")(pair, facing), labels)
    scene = tmp_path / "scene.csv"
    scene.write_text("id,x,y,orientation\na,0,0,0\nb,0.8,0,3.14159\nc,9,9,0\nd,9.8,9,3.14159\n")
    assert main(["groups", "detect", str(scene), "--method", "adaptive"]) == 0
    assert capsys.readouterr().out.splitlines() == ["group 0: a b", "group 1: c d"]
    out = tmp_path / "gate.json"
    assert main(["groups", "choose-threshold", "--gate", "default", "--method", "adaptive",
                 "--threshold-scenes", "4", "--out", str(out)]) == 0
    assert "lower 0.5: best simulated F1 guard 0.2:" in capsys.readouterr().out
    stored = json.loads(out.read_text())["metadata"]["default_detector"]
    assert stored["method"] == "adaptive" and 0.0 < stored["threshold"] < 1.0
    assert {"lower", "guard"} <= set(stored) and "f1" not in stored
    assert (ADAPTIVE_LOWER, ADAPTIVE_GUARD) == (0.5, 0.3)


def test_silhouettes_of_people_at_one_place_are_scikit_learns_zero():
    """a = b = 0 (everyone at one place, in two clusters): scikit-learn's silhouette is 0."""
    d = np.zeros((4, 4))
    labels = np.array([[0, 0, 1, 1], [0, 1, 1, 1]])
    assert silhouettes(d, labels).tolist() == [silhouette_score(d, row, metric="precomputed") for row in labels]
    assert silhouettes(d, labels).tolist() == [0.0, 0.0]
