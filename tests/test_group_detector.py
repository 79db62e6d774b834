"""Group detection from a gate function, with a hand-made NumPy gate."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import mgpi_agent.groups as groups_pkg
import mgpi_agent.groups.gate as gate_module
from mgpi_agent.groups.detector import (
    GateFunction,
    GroupDetector,
    NoDefaultGateError,
    choose_eps,
    cluster,
    detect_groups,
    gate_distance_matrix,
    labels_to_groups,
    pose_distance_matrix,
)
from mgpi_agent.groups.gate import NumpyKPMGate
from mgpi_agent.groups.gcff_reference import find_reference_dir, load_gcff_reference
from mgpi_agent.groups.metric import TOLERANCE_ALL, TOLERANCE_TWO_THIRDS, score_frames

REPO = Path(__file__).resolve().parents[1]


def toy_gate(rel_gaze: np.ndarray, rel_pos: np.ndarray) -> np.ndarray:
    """High when the neighbour is in front within ~1.5 m and faces back at the observer."""
    dist = np.linalg.norm(rel_pos, axis=-1)
    unit = rel_pos / np.maximum(dist, 1e-9)[..., None]
    in_front = unit[..., 0]  # cosine of the bearing off the observer's gaze
    facing_back = -np.sum(rel_gaze * unit, axis=-1)  # neighbour's gaze toward the observer

    def soft(x: np.ndarray, at: float, width: float) -> np.ndarray:
        return 1.0 / (1.0 + np.exp(-(x - at) / width))

    return soft(in_front, 0.2, 0.05) * soft(facing_back, 0.2, 0.05) * soft(-dist, -1.5, 0.05)


def facing(a: tuple[float, float], b: tuple[float, float]) -> tuple[float, float]:
    """Orientations of two people at ``a`` and ``b`` facing each other."""
    angle = float(np.arctan2(b[1] - a[1], b[0] - a[0]))
    return angle, angle + np.pi


def ring(n: int, radius: float, centre: tuple[float, float] = (0.0, 0.0)):
    theta = 2 * np.pi * np.arange(n) / n
    pos = np.stack([np.cos(theta), np.sin(theta)], axis=1) * radius + np.asarray(centre)
    return pos, theta + np.pi  # everyone faces the centre


def test_toy_gate_is_a_gate_function() -> None:
    assert isinstance(toy_gate, GateFunction)
    w = toy_gate(np.array([[-1.0, 0.0], [1.0, 0.0]]), np.array([[1.0, 0.0], [1.0, 0.0]]))
    assert w[0] > 0.99 and w[1] < 0.01


# --------------------------------------------------------------------------- distances


def test_gate_distance_matrix_is_symmetric_with_zero_diagonal() -> None:
    rng = np.random.default_rng(0)
    pos, ori = rng.uniform(0, 3, (9, 2)), rng.uniform(-np.pi, np.pi, 9)
    d = gate_distance_matrix(pos, ori, toy_gate)
    assert d.shape == (9, 9)
    np.testing.assert_array_equal(d, d.T)
    np.testing.assert_array_equal(np.diag(d), 0.0)
    assert d.min() >= 0.0 and d.max() <= 1.0


def test_gate_distance_matrix_averages_both_directions() -> None:
    # person 0 looks at person 1; person 1 looks away: one gate ~1, the other ~0
    pos = np.array([[0.0, 0.0], [1.0, 0.0]])
    ori = np.array([0.0, 0.0])
    d = gate_distance_matrix(pos, ori, lambda g, p: (p[..., 0] > 0).astype(float))
    assert d[0, 1] == d[1, 0] == pytest.approx(0.5)


def test_gate_is_called_once_on_all_pairs() -> None:
    shapes: list[tuple[int, ...]] = []

    def spy(rel_gaze: np.ndarray, rel_pos: np.ndarray) -> np.ndarray:
        shapes.append(rel_pos.shape)
        return toy_gate(rel_gaze, rel_pos)

    pos, ori = ring(7, 1.0)
    gate_distance_matrix(pos, ori, spy)
    assert shapes == [(7, 7, 2)]


def test_bad_gate_outputs_are_rejected() -> None:
    pos, ori = ring(4, 0.6)
    with pytest.raises(ValueError, match="shape"):
        gate_distance_matrix(pos, ori, lambda g, p: np.ones(3))
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        gate_distance_matrix(pos, ori, lambda g, p: 2.0 * np.ones(p.shape[:-1]))
    with pytest.raises(ValueError, match="NaN"):
        gate_distance_matrix(pos, ori, lambda g, p: np.full(p.shape[:-1], np.nan))


def test_pose_distance_matrix_is_scaled_by_largest_distance() -> None:
    d = pose_distance_matrix(np.array([[0.0, 0.0], [3.0, 4.0], [6.0, 8.0]]))
    np.testing.assert_allclose(d, [[0, 0.5, 1], [0.5, 0, 0.5], [1, 0.5, 0]])
    np.testing.assert_array_equal(pose_distance_matrix(np.zeros((3, 2))), np.zeros((3, 3)))
    assert pose_distance_matrix(np.zeros((0, 2))).shape == (0, 0)


# --------------------------------------------------------------------------- detection


def test_two_facing_pairs_far_apart_are_two_groups() -> None:
    a, b, c, e = (0.0, 0.0), (1.0, 0.2), (8.0, 5.0), (8.5, 5.8)
    pos = np.array([a, c, b, e])
    ori = np.array([facing(a, b)[0], facing(c, e)[0], facing(a, b)[1], facing(c, e)[1]])
    labels = detect_groups(pos, ori, toy_gate)
    assert labels.tolist() == [0, 1, 0, 1]
    assert labels_to_groups(labels) == [[0, 2], [1, 3]]


def test_ring_of_six_facing_the_centre_is_one_group() -> None:
    pos, ori = ring(6, 0.7)
    assert detect_groups(pos, ori, toy_gate).tolist() == [0] * 6
    # the same ring facing outwards is six singletons
    assert sorted(detect_groups(pos, ori + np.pi, toy_gate).tolist()) == list(range(6))


def test_back_to_back_is_not_a_group() -> None:
    pos = np.array([[0.0, 0.0], [0.5, 0.0]])
    ori = np.array([np.pi, 0.0])
    assert detect_groups(pos, ori, toy_gate).tolist() == [0, 1]
    # facing each other at the same spot is a group
    assert detect_groups(pos, np.array([0.0, np.pi]), toy_gate).tolist() == [0, 0]


def test_two_rings_and_a_bystander() -> None:
    p1, o1 = ring(4, 0.6)
    p2, o2 = ring(3, 0.5, centre=(5.0, 0.0))
    pos = np.concatenate([p1, p2, [[2.5, 3.0]]])
    ori = np.concatenate([o1, o2, [0.0]])
    labels = GroupDetector(toy_gate, eps=0.5)(pos, ori)
    assert labels.tolist() == [0, 0, 0, 0, 1, 1, 1, 2]
    ids = np.arange(100, 108)
    det = GroupDetector(toy_gate, eps=0.5)
    assert det.groups(pos, ori, ids) == [[100, 101, 102, 103], [104, 105, 106], [107]]


def test_pose_only_baseline_ignores_orientation() -> None:
    pos = np.array([[0.0, 0.0], [0.5, 0.0], [10.0, 0.0], [10.4, 0.3]])
    det = GroupDetector.from_pose_only(eps=0.2)
    for ori in (np.zeros(4), np.array([np.pi, 0.0, 1.0, -2.0])):
        assert det(pos, ori).tolist() == [0, 0, 1, 1]
    assert det.pose_only and det.gate is None
    # far apart relative to the frame's extent: singletons
    assert det(np.array([[0.0, 0.0], [5.0, 0.0], [10.0, 0.0]]), np.zeros(3)).tolist() == [0, 1, 2]


@pytest.mark.parametrize("backend", ["sklearn", "numpy"])
def test_cluster_labels_and_noise(backend: str) -> None:
    d = pose_distance_matrix(np.array([[5.0, 5.0], [0.0, 0.0], [0.1, 0.0], [9.0, 9.0], [9.1, 9.0]]))
    labels = cluster(d, 0.05, backend=backend)  # type: ignore[arg-type]
    assert labels.tolist() == [0, 1, 1, 2, 2]  # first appearance order, noise as singleton
    assert labels.dtype == np.int64


def test_numpy_backend_matches_sklearn() -> None:
    rng = np.random.default_rng(1)
    for _ in range(300):
        n = int(rng.integers(2, 40))
        d = pose_distance_matrix(rng.random((n, 2)))
        eps, ms = float(rng.uniform(0.02, 0.4)), int(rng.integers(1, 5))
        np.testing.assert_array_equal(
            cluster(d, eps, ms, backend="sklearn"), cluster(d, eps, ms, backend="numpy")
        )


def test_empty_and_single_person_frames() -> None:
    assert detect_groups(np.zeros((0, 2)), np.zeros(0), toy_gate).shape == (0,)
    assert detect_groups([], [], toy_gate).tolist() == []
    assert detect_groups([[1.0, 2.0]], [0.3], toy_gate).tolist() == [0]
    assert GroupDetector.from_pose_only()([[1.0, 2.0]], [0.3]).tolist() == [0]
    assert labels_to_groups(np.zeros(0, dtype=np.int64)) == []
    # no gate needed (nor resolved) for frames without pairs
    assert detect_groups([[1.0, 2.0]], [0.3]).tolist() == [0]


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("positions", "orientations", "name"),
    [
        (np.zeros((3, 2)), np.zeros(2), "orientations has 2"),
        (np.zeros((3, 3)), np.zeros(3), "positions must have shape"),
        (np.zeros(6), np.zeros(3), "positions must have shape"),
        (np.zeros((3, 2)), np.zeros((3, 1)), "orientations must have shape"),
        (np.array([[0.0, np.nan], [1.0, 1.0]]), np.zeros(2), "positions must be finite"),
        (np.zeros((2, 2)), np.array([0.0, np.inf]), "orientations must be finite"),
        ([["a", "b"]], [0.0], "positions must be numeric"),
    ],
)
def test_invalid_frames_raise_value_error(positions, orientations, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        detect_groups(positions, orientations, toy_gate)
    with pytest.raises(ValueError, match=name):
        GroupDetector.from_pose_only()(positions, orientations)


def test_invalid_cluster_arguments() -> None:
    with pytest.raises(ValueError, match="eps"):
        cluster(np.zeros((2, 2)), 0.0)
    with pytest.raises(ValueError, match="min_samples"):
        cluster(np.zeros((2, 2)), 0.5, min_samples=0)
    with pytest.raises(ValueError, match="distance_matrix must be square \\(N, N\\), got \\(2, 3\\)"):
        cluster(np.zeros((2, 3)), 0.5)
    with pytest.raises(ValueError, match="non-negative"):
        cluster(-np.ones((2, 2)), 0.5)
    with pytest.raises(ValueError, match="distance_matrix must be finite"):
        cluster(np.full((2, 2), np.nan), 0.5)
    with pytest.raises(ValueError, match="backend"):
        cluster(np.zeros((2, 2)), 0.5, backend="cuda")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="person_ids"):
        labels_to_groups(np.zeros(3, dtype=np.int64), [1, 2])


# --------------------------------------------------------------------------- default gate


def test_no_default_gate_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(gate_module, "default_gate", lambda: None)
    monkeypatch.setattr(gate_module, "default_detector_gate", lambda: None)
    pos, ori = ring(3, 0.5)
    with pytest.raises(NoDefaultGateError, match="no default gate weights are installed"):
        detect_groups(pos, ori)
    with pytest.raises(NoDefaultGateError):
        GroupDetector()


def test_default_gate_hooks_are_used(monkeypatch: pytest.MonkeyPatch) -> None:
    # the default detector's gate when no method is asked for, the shipped single gate otherwise
    other = NumpyKPMGate(np.zeros((2, 4)), np.zeros(2), np.zeros((1, 2)), np.zeros(1))
    monkeypatch.setattr(gate_module, "default_detector_gate", lambda: toy_gate)
    monkeypatch.setattr(gate_module, "default_gate", lambda: other)
    pos, ori = ring(3, 0.5)
    assert detect_groups(pos, ori).tolist() == [0, 0, 0]
    assert GroupDetector().gate is toy_gate
    assert GroupDetector(method="average").gate is other  # toy_gate stores no average-linkage detector
    assert GroupDetector.paper().gate is other


def test_detect_groups_is_importable_from_the_package() -> None:
    assert groups_pkg.detect_groups is detect_groups
    assert groups_pkg.GroupDetector is GroupDetector


# --------------------------------------------------------------------------- choose_eps


def _toy_frames(n_frames: int, seed: int) -> tuple[list[np.ndarray], list[list[list[int]]]]:
    """Pose distances of frames with pairs ~0.5 m apart, groups ~4 m apart."""
    rng = np.random.default_rng(seed)
    matrices, truth = [], []
    for _ in range(n_frames):
        k = int(rng.integers(2, 5))
        centres = np.stack([np.arange(k) * 4.0, rng.uniform(-1, 1, k)], axis=1)
        offsets = rng.normal(0.0, 0.05, (k, 2, 2)) + np.array([[-0.25, 0.0], [0.25, 0.0]])
        pos = (centres[:, None, :] + offsets).reshape(-1, 2)
        matrices.append(pose_distance_matrix(pos))
        truth.append([[2 * g, 2 * g + 1] for g in range(k)])
    return matrices, truth


@pytest.mark.parametrize("tolerance", [TOLERANCE_ALL, TOLERANCE_TWO_THIRDS])
def test_choose_eps_picks_a_sensible_radius(tolerance: float) -> None:
    matrices, truth = _toy_frames(20, seed=2)
    candidates = np.linspace(0.005, 0.95, 60)
    best, f1 = choose_eps(matrices, truth, candidates, tolerance)
    assert f1.shape == candidates.shape
    assert f1.max() == pytest.approx(1.0)
    assert f1[0] < 0.5 and f1[-1] < 0.5  # all singletons / one big group
    assert 0.03 < best < 0.3
    # and the chosen radius generalises to fresh frames
    m2, t2 = _toy_frames(20, seed=3)
    detected = [labels_to_groups(cluster(d, best)) for d in m2]
    assert score_frames(detected, t2, tolerance).f1 == pytest.approx(1.0)


def test_choose_eps_checks_arguments() -> None:
    with pytest.raises(ValueError, match="candidates"):
        choose_eps([np.zeros((2, 2))], [[[0, 1]]], [])
    with pytest.raises(ValueError, match="frames"):
        choose_eps([np.zeros((2, 2))], [], [0.5])


# --------------------------------------------------------------------------- real frames

REFERENCE = find_reference_dir(REPO.parent / "shared" / "reference" / "gcff")


@pytest.mark.skipif(REFERENCE is None, reason="GCFF reference files not found")
def test_pose_only_baseline_on_reference_frames() -> None:
    """Pose-only DBSCAN runs on every real frame and scores between trivial and GCFF."""
    assert REFERENCE is not None
    data = load_gcff_reference(REFERENCE)
    det = GroupDetector.from_pose_only(eps=0.2)
    for name, frames in data.items():
        detected = [det.groups(f.positions, f.orientations, f.person_ids) for f in frames]
        s = score_frames(detected, [f.truth for f in frames], TOLERANCE_TWO_THIRDS)
        assert s.n_frames == len(frames) and 0.0 < s.f1 < 1.0, name


def test_layout_source_if_available() -> None:
    layouts = pytest.importorskip("social_party_env.layouts")
    make = getattr(layouts, "make_layout_source", None)
    if make is None:
        pytest.skip("social_party_env.layouts.make_layout_source not available yet")
    try:
        source = make("coffee_break")
    except (FileNotFoundError, OSError, ValueError, KeyError) as err:
        pytest.skip(f"coffee_break layouts unavailable: {err}")
    layout = source[0]
    labels = detect_groups(layout.positions, layout.orientations, toy_gate)
    assert labels.shape == (layout.n_agents,)


def test_api_mistakes_are_named() -> None:
    """None, complex numbers, a gate given by its command-line name and repeated ids are
    refused with what to do, not read as NaN, cast, or called."""
    from mgpi_agent.groups import GroupDetector, detect_groups

    with pytest.raises(ValueError, match="positions must be an array of numbers, got None"):
        detect_groups(None, None)
    with pytest.raises(ValueError, match="positions must be real numbers"):
        detect_groups(np.array([[0, 0], [1j, 0]]), [0.0, 0.0])
    with pytest.raises(TypeError, match="not the string 'pose-only'.*from_pose_only"):
        detect_groups(np.zeros((2, 2)), [0.0, 1.0], gate="pose-only")
    pairs = np.array([[0, 0], [0.8, 0], [5, 5], [5.8, 5]]), np.array([0, np.pi, 0, np.pi])
    with pytest.raises(ValueError, match="repeats the id 'a'"):
        GroupDetector().groups(*pairs, ["a", "a", "c", "d"])
    with pytest.raises(ValueError, match="repeats the id '1'"):
        GroupDetector().groups(*pairs, [1, "1", 2, 3])
    assert sorted(map(sorted, GroupDetector().groups(*pairs, ["a", "b", "c", "d"]))) == [["a", "b"], ["c", "d"]]


def test_pick_threshold_takes_the_lower_median_of_the_best_plateau_in_candidate_order() -> None:
    """Ties are ordered by candidate value, not by position (the candidates need not be
    sorted); the lower median of the tied ones is taken; values that differ only in the
    seventh place are not ties."""
    from mgpi_agent.groups.detector import pick_threshold

    shuffled = [0.5, 0.1, 0.3, 0.2, 0.4]
    assert pick_threshold(shuffled, np.ones(5)) == 0.3
    assert pick_threshold(shuffled, np.array([1.0, 1.0, 0.0, 1.0, 1.0])) == 0.2  # 0.1, 0.2 | 0.4, 0.5
    assert pick_threshold([0.1, 0.2, 0.3, 0.4, 0.5, 0.6], np.array([0, 1, 1, 1, 1, 0.0])) == 0.3
    assert pick_threshold([0.1, 0.2, 0.3], np.array([0.8, 0.8 - 1e-7, 0.8 - 1e-7])) == 0.1
    assert pick_threshold([0.7], np.array([0.0])) == 0.7


def _random_frames(seed: int, n_frames: int = 12):
    """Frames of pose-derived distances with their people, ids that are not row indices, and
    truth groups written with those ids."""
    from social_party_env.layouts import ProceduralLayouts

    source = ProceduralLayouts(n_layouts=n_frames, seed=seed)
    frames = []
    for k in range(n_frames):
        layout = source[k]
        ids = [f"p{k}-{i}" for i in range(layout.n_agents)]
        truth = [[ids[i] for i in np.flatnonzero(layout.group_ids == g)] for g in np.unique(layout.group_ids)]
        frames.append((layout.positions, layout.orientations, ids, truth))
    return frames


def test_sweep_thresholds_is_the_loop_it_stands_for() -> None:
    """Every option of the one search reaches the clustering and the metric: ids, min_samples,
    the tolerance, the geometry of the F-formation detector; frames and ids must pair up."""
    from mgpi_agent.groups.detector import cluster, pose_distance_matrix, sweep_thresholds

    gate = NumpyKPMGate.load(Path(groups_pkg.__file__).parent.parent / "weights" / "kpm_gate_default.json")
    frames = _random_frames(3)
    matrices = [gate_distance_matrix(p, o, gate) for p, o, _, _ in frames]
    truth = [t for _, _, _, t in frames]
    ids = [i for _, _, i, _ in frames]
    geometry = [(p, o) for p, o, _, _ in frames]
    grid = np.array([0.3, 0.5, 0.7, 0.9])

    def loop(method: str, tolerance: float, min_samples: int = 2, ds=matrices) -> np.ndarray:
        return np.array([score_frames([labels_to_groups(cluster(d, eps, min_samples, method=method,
                                                                positions=g[0], orientations=g[1]), i)
                                       for d, i, g in zip(ds, ids, geometry)], truth, tolerance).f1
                         for eps in grid])

    for method, tolerance, min_samples in (("dbscan", TOLERANCE_ALL, 2), ("dbscan", TOLERANCE_TWO_THIRDS, 3),
                                           ("average", TOLERANCE_TWO_THIRDS, 2), ("fformation", TOLERANCE_ALL, 2)):
        swept = sweep_thresholds(matrices, truth, grid, tolerance, person_ids=ids, min_samples=min_samples,
                                 method=method, geometry=geometry if method == "fformation" else None)
        assert swept.tolist() == loop(method, tolerance, min_samples).tolist(), (method, tolerance, min_samples)
        assert swept.max() > 0.3
    # the options make a difference here, so the comparison above can fail
    assert loop("dbscan", TOLERANCE_ALL, 3).tolist() != loop("dbscan", TOLERANCE_ALL, 2).tolist()
    assert loop("dbscan", TOLERANCE_TWO_THIRDS).tolist() != loop("dbscan", TOLERANCE_ALL).tolist()
    with pytest.raises(ValueError):  # F-formation without the frames' geometry
        sweep_thresholds(matrices, truth, grid, person_ids=ids, method="fformation")
    assert sweep_thresholds(matrices, truth, grid, person_ids=ids).tolist() != \
        sweep_thresholds(matrices, [[[0, 1]]] * len(truth), grid).tolist()  # ids are read
    with pytest.raises(ValueError):
        sweep_thresholds(matrices, truth, grid, person_ids=ids[:-1])
    with pytest.raises(ValueError, match="candidates must not be empty"):
        sweep_thresholds(matrices, truth, [])
    pose = [pose_distance_matrix(p) for p, _, _, _ in frames]
    assert sweep_thresholds(pose, truth, grid, person_ids=ids, backend="sklearn").tolist() == \
        sweep_thresholds(pose, truth, grid, person_ids=ids, backend="numpy").tolist()


def test_dbscan_backends_agree_at_a_distance_equal_to_eps() -> None:
    """Neighbours are within eps inclusive, in NumPy as in scikit-learn."""
    from mgpi_agent.groups.detector import cluster

    d = np.array([[0.0, 0.5, 0.9], [0.5, 0.0, 0.9], [0.9, 0.9, 0.0]])
    for backend in ("numpy", "sklearn"):
        assert cluster(d, 0.5, backend=backend).tolist() == [0, 0, 1], backend
        assert cluster(d, 0.49, backend=backend).tolist() == [0, 1, 2], backend


def test_distances_stay_in_zero_one_and_frames_are_checked_to_the_shape() -> None:
    """A gate a hair outside [0, 1] (within its rounding slack) still gives distances in
    [0, 1]; pose distances are divided by the frame's largest, however small; frames of the
    wrong shape are refused even when empty."""
    from mgpi_agent.groups.detector import _GATE_RANGE_SLACK, pose_distance_matrix, validate_frame

    positions, orientations = np.array([[0.0, 0.0], [0.5, 0.0], [0.0, 0.3]]), np.zeros(3)
    for value, expected in ((1.0 + _GATE_RANGE_SLACK / 2, 0.0), (-_GATE_RANGE_SLACK / 2, 1.0)):
        d = gate_distance_matrix(positions, orientations, lambda g, p, v=value: np.full(g.shape[:-1], v))
        off = d[~np.eye(3, dtype=bool)]
        assert (d >= 0).all() and (d <= 1).all() and np.allclose(off, expected, atol=0) and (np.diag(d) == 0).all()
    pose = pose_distance_matrix(positions)  # the largest distance is 0.58 m
    assert pose.max() == 1.0 and pose[0, 1] == pytest.approx(0.5 / np.hypot(0.5, 0.3))
    with pytest.raises(ValueError, match="shape \\(N, 2\\)"):
        pose_distance_matrix(np.zeros((3, 3)))
    for empty in (np.zeros((0, 2)), np.zeros(0), []):
        assert validate_frame(empty, [])[0].shape == (0, 2)
    for wrong in (np.zeros((0, 3)), np.zeros((1, 0, 2))):
        with pytest.raises(ValueError, match="positions must have shape \\(N, 2\\)"):
            validate_frame(wrong, [])
    with pytest.raises(ValueError, match="positions has 3 people but orientations has 2"):
        validate_frame(positions, [0.0, 0.0])


def test_cluster_refuses_what_it_cannot_cluster_and_takes_its_bounds_inclusive() -> None:
    """A non-square matrix, the F-formation detector with half its geometry, and adaptive
    bounds outside theirs are refused; the bounds themselves (guard -1 and 1, lower 0) are
    taken; the default gate of average linkage is the ensemble, of any other method the
    shipped single gate."""
    from mgpi_agent.groups.detector import cluster, resolve_default_gate, resolve_shipped_gate
    from mgpi_agent.groups.gate import GateEnsemble

    with pytest.raises(ValueError, match="distance_matrix must be square \\(N, N\\), got \\(2, 3\\)"):
        cluster(np.zeros((2, 3)), 0.5)
    d = np.array([[0.0, 0.2, 0.9], [0.2, 0.0, 0.9], [0.9, 0.9, 0.0]])
    positions, orientations = np.array([[0.0, 0.0], [0.8, 0.0], [5.0, 5.0]]), np.array([0.0, np.pi, 0.0])
    for given in ({"positions": positions}, {"orientations": orientations}):
        with pytest.raises(ValueError):
            cluster(d, 0.5, method="fformation", **given)
    assert cluster(d, 0.5, method="fformation", positions=positions, orientations=orientations).tolist() == [0, 0, 1]
    for guard in (-1.0, 1.0):
        assert cluster(d, 0.5, method="adaptive", guard=guard, lower=0.0).shape == (3,)
    for bad in ({"guard": -1.01}, {"guard": 1.01}, {"lower": -0.01}):
        with pytest.raises(ValueError):
            cluster(d, 0.5, method="adaptive", **bad)
    assert isinstance(resolve_default_gate(), GateEnsemble) and isinstance(resolve_default_gate("average"), GateEnsemble)
    for method in ("dbscan", "fformation", "adaptive"):
        assert resolve_default_gate(method) is resolve_shipped_gate() or \
            resolve_default_gate(method).metadata == resolve_shipped_gate().metadata


def test_the_detector_s_constructors_pass_their_settings_on() -> None:
    """GroupDetector.paper() is DBSCAN at the given gate and eps (else the shipped gate's stored
    eps), from_pose_only keeps its eps, min_samples and backend, a given gate is used, and
    stores_threshold tells a stored threshold from a fallback."""
    from mgpi_agent.groups.detector import (
        DEFAULT_GATE_EPS,
        GroupDetector,
        pose_distance_matrix,
        resolve_shipped_gate,
        stores_threshold,
    )

    shipped = resolve_shipped_gate()
    paper = GroupDetector.paper()
    assert (paper.method, paper.eps) == ("dbscan", shipped.metadata["eps"]) and paper.gate is not None
    other = NumpyKPMGate(shipped.hidden_weight, shipped.hidden_bias, shipped.output_weight, shipped.output_bias)
    mine = GroupDetector.paper(other, 0.3)
    assert mine.gate is other and (mine.method, mine.eps) == ("dbscan", 0.3)
    pose = GroupDetector.from_pose_only(0.25, 3, backend="numpy")
    assert (pose.eps, pose.min_samples, pose.backend, pose.pose_only, pose.gate) == (0.25, 3, "numpy", True, None)
    frames = _random_frames(5, 4)
    for p, o, _, _ in frames:  # what it computes is DBSCAN on pose distances with those settings
        from mgpi_agent.groups.detector import cluster

        assert pose(p, o).tolist() == cluster(pose_distance_matrix(p), 0.25, 3, backend="numpy").tolist()
        assert (pose.distance_matrix(p, o) == pose_distance_matrix(p)).all()
    assert stores_threshold(shipped) and stores_threshold(shipped, "dbscan") and stores_threshold(other, "fformation")
    assert not stores_threshold(other) and not stores_threshold(other, "average")
    stored_average = NumpyKPMGate(other.hidden_weight, other.hidden_bias, other.output_weight, other.output_bias,
                                  metadata={"default_detector": {"method": "average", "threshold": 0.6}})
    assert stores_threshold(stored_average) and stores_threshold(stored_average, "average")
    assert not stores_threshold(stored_average, "dbscan")  # no eps stored for DBSCAN
    assert GroupDetector(stored_average).eps == 0.6 and GroupDetector(other, method="average").eps == DEFAULT_GATE_EPS
