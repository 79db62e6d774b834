"""The F-formation detector: quantisation-aware gate distances and the o-space test."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mgpi_agent.cli import main
from mgpi_agent.groups import GroupDetector, detect_groups
from mgpi_agent.groups.detector import cluster, gate_distance_matrix, labels_to_groups
from mgpi_agent.groups.fformation import (
    FFORMATION_THRESHOLD,
    QuantisationAwareGate,
    fformation_cluster,
    fit_ospace,
    frame_scale,
    quantisation_step,
)
from mgpi_agent.groups.gate import default_gate


def circle(n: int, radius: float, centre: tuple[float, float], phase: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """``n`` people on a circle, each facing its centre."""
    angles = phase + 2.0 * np.pi * np.arange(n) / n
    positions = np.asarray(centre) + radius * np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    return positions, angles + np.pi


def groups_of(labels: np.ndarray) -> list[list[int]]:
    return sorted(labels_to_groups(labels, min_size=2))


@pytest.fixture(scope="module")
def gate():
    shipped = default_gate()
    if shipped is None:
        pytest.skip("no shipped gate installed")
    return shipped


# --------------------------------------------------------------------------- quantisation


def test_quantisation_step_tells_grids_from_continuous_orientations():
    rng = np.random.default_rng(0)
    assert quantisation_step(rng.uniform(-np.pi, np.pi, 12)) == 0.0
    four = 0.3 + rng.integers(0, 4, 12) * np.pi / 2       # any offset of the grid
    assert quantisation_step(four) == pytest.approx(np.pi / 2)
    eight = np.array([0, 1, 3, 5, 2, 7, 6, 1]) * np.pi / 4  # odd multiples of 45 degrees
    assert quantisation_step(eight) == pytest.approx(np.pi / 4)
    assert quantisation_step(np.array([0.0])) == 0.0


def test_quantisation_aware_distances_are_the_gates_on_continuous_frames(gate):
    rng = np.random.default_rng(1)
    positions, orientations = rng.uniform(0, 4, (7, 2)), rng.uniform(-np.pi, np.pi, 7)
    aware = QuantisationAwareGate(gate).distance_matrix(positions, orientations)
    np.testing.assert_allclose(aware, gate_distance_matrix(positions, orientations, gate), atol=1e-12)


def test_quantisation_aware_distances_average_the_gate_over_the_grid_error(gate):
    positions = np.array([[0.0, 0.0], [0.9, 0.2], [0.4, 1.0]])
    orientations = np.array([0.0, np.pi, -np.pi / 2])       # on a 4-direction grid
    errors = np.array([-1.0, 0.0, 1.0]) * (np.pi / 2) / 3   # 3 samples within half a step
    naive = np.zeros((3, 3))
    for e0 in errors:                                       # every person's error, one at a time
        for e1 in errors:
            for e2 in errors:
                naive += gate_distance_matrix(positions, orientations + np.array([e0, e1, e2]), gate)
    naive /= errors.size ** 3
    aware = QuantisationAwareGate(gate, samples=3).distance_matrix(positions, orientations)
    np.testing.assert_allclose(aware, naive, atol=1e-12)
    assert not np.allclose(aware, gate_distance_matrix(positions, orientations, gate))


def test_quantisation_aware_gate_refuses_a_bad_sample_count(gate):
    with pytest.raises(ValueError, match="samples"):
        QuantisationAwareGate(gate, samples=0)


# --------------------------------------------------------------------------- the o-space


def test_fit_ospace_finds_the_centre_and_radius_of_a_circle():
    positions, orientations = circle(5, 1.0, (2.0, 3.0), phase=0.4)
    gazes = np.stack([np.cos(orientations), np.sin(orientations)], axis=-1)
    centre, radius = fit_ospace(np.ones(5), positions, gazes, frame_scale(positions))
    np.testing.assert_allclose(centre, [2.0, 3.0], atol=1e-9)
    assert radius == pytest.approx(1.0)


def test_without_the_ospace_test_it_is_average_linkage():
    rng = np.random.default_rng(2)
    for _ in range(30):
        n = int(rng.integers(2, 10))
        values = rng.uniform(0, 1, (n, n))
        distance = (values + values.T) / 2
        np.fill_diagonal(distance, 0.0)
        positions, orientations = rng.uniform(0, 5, (n, 2)), rng.uniform(-np.pi, np.pi, n)
        for threshold in (0.3, 0.5, 0.7):
            np.testing.assert_array_equal(
                fformation_cluster(distance, positions, orientations, threshold, fraction=0.0),
                cluster(distance, threshold, method="average"))


def test_someone_standing_in_the_ospace_breaks_the_group_average_linkage_makes():
    # a pair facing each other 1.2 m apart and someone standing between them, looking aside:
    # the gate-like distances say all three belong together
    positions = np.array([[0.0, 0.0], [1.2, 0.0], [0.6, 0.05]])
    orientations = np.array([0.0, np.pi, np.pi / 2])
    distance = np.full((3, 3), 0.3)
    np.fill_diagonal(distance, 0.0)
    assert groups_of(cluster(distance, 0.7, method="average")) == [[0, 1, 2]]
    found = groups_of(fformation_cluster(distance, positions, orientations, 0.7, fraction=0.5))
    assert [0, 1, 2] not in found and [0, 1] not in found  # their o-space is not empty


def test_two_fformations_side_by_side(gate):
    left, left_gaze = circle(3, 0.6, (0.0, 0.0))
    right, right_gaze = circle(3, 0.6, (2.2, 0.0), phase=0.3)
    labels = detect_groups(np.vstack([left, right]), np.concatenate([left_gaze, right_gaze]), gate,
                           method="fformation")
    assert groups_of(labels) == [[0, 1, 2], [3, 4, 5]]


def test_a_person_alone_next_to_a_group_stays_alone(gate):
    members, gazes = circle(3, 0.6, (0.0, 0.0))
    positions = np.vstack([members, [[1.2, 0.3]]])          # half a metre behind a member, facing out
    orientations = np.concatenate([gazes, [0.0]])
    assert groups_of(detect_groups(positions, orientations, gate, method="fformation")) == [[0, 1, 2]]


def test_quantised_orientations_still_give_the_fformations(gate):
    triangle, triangle_gaze = circle(3, 0.6, (0.0, 0.0), phase=0.2)
    pair, pair_gaze = circle(2, 0.45, (2.0, 0.5), phase=0.7)
    orientations = np.concatenate([triangle_gaze, pair_gaze])
    snapped = np.round(orientations / (np.pi / 2)) * (np.pi / 2)  # recorded in 4 directions
    assert quantisation_step(snapped) == pytest.approx(np.pi / 2)
    labels = detect_groups(np.vstack([triangle, pair]), snapped, gate, method="fformation")
    assert groups_of(labels) == [[0, 1, 2], [3, 4]]


# --------------------------------------------------------------------------- invariances


def random_scene(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    parts = [circle(int(rng.integers(1, 5)), rng.uniform(0.4, 0.9), rng.uniform(0, 6, 2), rng.uniform(0, 6))
             for _ in range(4)]
    positions = np.vstack([p for p, _ in parts])
    orientations = np.concatenate([o for _, o in parts]) + rng.normal(0.0, 0.3, positions.shape[0])
    return positions, orientations


def test_the_ospace_test_is_scale_free():
    rng = np.random.default_rng(3)
    for _ in range(20):
        positions, orientations = random_scene(rng)
        n = positions.shape[0]
        values = rng.uniform(0, 1, (n, n))
        distance = (values + values.T) / 2
        np.fill_diagonal(distance, 0.0)
        metres = fformation_cluster(distance, positions, orientations, 0.6, fraction=0.5)
        centimetres = fformation_cluster(distance, 100.0 * positions, orientations, 0.6, fraction=0.5)
        np.testing.assert_array_equal(metres, centimetres)


def test_deterministic_and_the_same_groups_whatever_the_order_of_people(gate):
    rng = np.random.default_rng(4)
    for _ in range(10):
        positions, orientations = random_scene(rng)
        labels = detect_groups(positions, orientations, gate, method="fformation")
        np.testing.assert_array_equal(labels, detect_groups(positions, orientations, gate, method="fformation"))
        order = rng.permutation(positions.shape[0])
        shuffled = detect_groups(positions[order], orientations[order], gate, method="fformation")
        assert sorted(map(sorted, labels_to_groups(shuffled, order))) == sorted(map(sorted, labels_to_groups(labels)))


# --------------------------------------------------------------------------- the API


def test_group_detector_uses_the_fformation_threshold_chosen_on_simulated_scenes(gate):
    detector = GroupDetector(gate, method="fformation")
    assert detector.eps == FFORMATION_THRESHOLD
    positions, orientations = circle(3, 0.6, (0.0, 0.0))
    assert detector.groups(positions, orientations, ["a", "b", "c"]) == [["a", "b", "c"]]


def test_cluster_fformation_needs_the_frame():
    distance = np.zeros((2, 2))
    with pytest.raises(ValueError, match="positions and orientations"):
        cluster(distance, 0.5, method="fformation")
    with pytest.raises(ValueError, match="3 people but distance_matrix is 2 x 2"):
        cluster(distance, 0.5, method="fformation", positions=np.zeros((3, 2)), orientations=np.zeros(3))


def test_groups_detect_with_the_fformation_detector(tmp_path, capsys, gate):
    scene = tmp_path / "scene.csv"
    scene.write_text("id,x,y,orientation\na,0,0,0\nb,0.8,0,3.14159\nc,9,9,0\nd,9.8,9,3.14159\n")
    assert main(["groups", "detect", str(scene), "--method", "fformation", "--json", str(tmp_path / "out.json")]) == 0
    assert capsys.readouterr().out.splitlines() == ["group 0: a b", "group 1: c d"]
    written = json.loads((tmp_path / "out.json").read_text())
    assert written["method"] == "fformation" and written["eps"] == FFORMATION_THRESHOLD
    assert main(["groups", "detect", str(scene), "--quantisation-aware", "--method", "average"]) == 0
    assert capsys.readouterr().out.splitlines() == ["group 0: a b", "group 1: c d"]
    assert main(["groups", "detect", str(scene), "--gate", "pose-only", "--quantisation-aware"]) == 2
    assert "--quantisation-aware needs a gate" in capsys.readouterr().err


def test_choose_threshold_stores_the_fformation_detector(tmp_path, capsys, gate):
    out = tmp_path / "gate.json"
    assert main(["groups", "choose-threshold", "--gate", "default", "--method", "fformation",
                 "--threshold-scenes", "4", "--out", str(out)]) == 0
    assert "o-space fraction: best simulated F1 0:" in capsys.readouterr().out
    stored = json.loads(out.read_text())["metadata"]["default_detector"]
    assert stored["method"] == "fformation" and 0.0 < stored["threshold"] < 1.0
    assert "ospace_fraction" in stored and "f1" not in stored
