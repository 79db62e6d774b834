"""Detectors that transfer: wide procedural scenes, average linkage, the reference gate and
the context scorer (NumPy equals torch), resumable training, the stored default detector."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mgpi_agent.cli import main
from mgpi_agent.groups import default_gate, detect_groups
from mgpi_agent.groups import transfer as tr
from mgpi_agent.groups.detector import GroupDetector, cluster, stored_detector, sweep_thresholds
from mgpi_agent.groups.gate import NumpyKPMGate
from social_party_env.layouts import ProceduralLayouts, make_layout_source

# --------------------------------------------------------------------------- wide scenes


def test_wide_scenes_vary_and_are_deterministic() -> None:
    source = make_layout_source("procedural-wide", seed=4)
    assert source.name == "procedural-wide" and source.max_agents == 20
    layouts = [source[k] for k in range(120)]
    again = ProceduralLayouts(seed=4, variety="wide")[7]
    np.testing.assert_array_equal(layouts[7].positions, again.positions)
    sizes = [layout.n_agents for layout in layouts]
    assert min(sizes) >= 3 and max(sizes) <= 20 and len(set(sizes)) > 10
    biggest = max(len(g) for layout in layouts for g in layout.groups())
    assert biggest >= 6
    quantised = [np.allclose(np.mod(layout.orientations, np.pi / 2), 0.0) for layout in layouts]
    assert 0 < sum(quantised) < len(layouts)  # some scenes on 4 directions, most not


def test_default_scenes_ignore_the_wide_option() -> None:
    with pytest.raises(ValueError, match="variety"):
        ProceduralLayouts(variety="narrow")
    assert ProceduralLayouts(seed=0).name == "procedural"
    np.testing.assert_array_equal(ProceduralLayouts(seed=0)[3].positions,
                                  make_layout_source("procedural", seed=0)[3].positions)


# --------------------------------------------------------------------------- clustering


def test_average_linkage_splits_two_far_pairs_and_keeps_chains_apart() -> None:
    d = np.array([[0, 0.1, 0.9, 0.9], [0.1, 0, 0.9, 0.9], [0.9, 0.9, 0, 0.2], [0.9, 0.9, 0.2, 0]])
    assert cluster(d, 0.5, method="average").tolist() == [0, 0, 1, 1]
    # a chain a-b-c with a far from c: DBSCAN joins all three, average linkage does not
    chain = np.array([[0, 0.3, 0.9], [0.3, 0, 0.3], [0.9, 0.3, 0]])
    assert cluster(chain, 0.35).tolist() == [0, 0, 0]
    assert len(set(cluster(chain, 0.35, method="average").tolist())) == 2
    with pytest.raises(ValueError, match="method"):
        cluster(d, 0.5, method="ward")  # type: ignore[arg-type]
    f1 = sweep_thresholds([d], [[[0, 1], [2, 3]]], [0.05, 0.5, 0.95], method="average")
    assert f1.tolist() == [0.0, 1.0, 0.0]


def test_the_shipped_gate_stores_a_label_free_default_detector() -> None:
    gate = default_gate()
    stored = gate.metadata["default_detector"]
    assert stored["method"] == "average" and 0 < stored["threshold"] < 1
    assert "no real annotation" in stored["chosen_on"]
    assert stored["command"].startswith("mgpi groups choose-threshold")
    assert stored_detector(gate) == ("average", stored["threshold"])
    assert stored_detector(gate, "dbscan") == ("dbscan", gate.metadata["eps"])
    paper = GroupDetector.paper()
    assert (paper.method, paper.eps) == ("dbscan", gate.metadata["eps"])


def test_choose_threshold_writes_a_gate_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "gate.json"
    assert main(["groups", "choose-threshold", "--gate", "default", "--method", "dbscan",
                 "--threshold-scenes", "20", "--out", str(out)]) == 0
    gate = NumpyKPMGate.load(out)
    assert gate.metadata["default_detector"]["method"] == "dbscan"
    assert main(["groups", "choose-threshold", "--threshold-scenes", "5"]) == 2
    assert "exactly one of" in capsys.readouterr().err


# --------------------------------------------------------------------------- learned from scenes


@pytest.fixture(scope="module")
def scenes() -> list:
    return tr.wide_frames(24, seed=9)


def test_reference_gate_learns_and_resumes(scenes: list, tmp_path: Path) -> None:
    lines: list[str] = []
    kwargs = {"samples_per_epoch": 4000, "batch_size": 500, "hidden": 8, "seed": 1, "log": lines.append}
    gate = tr.train_pair_gate(scenes, tmp_path / "a", epochs=2, **kwargs)
    assert (tmp_path / "a" / "checkpoint.pt").is_file()
    assert len((tmp_path / "a" / "train.log").read_text().splitlines()) == 2
    resumed = tr.train_pair_gate(scenes, tmp_path / "a", epochs=3, **kwargs)
    assert any("resumed" in line for line in lines)
    straight = tr.train_pair_gate(scenes, tmp_path / "b", epochs=3, **kwargs)
    np.testing.assert_allclose(resumed.hidden_weight, straight.hidden_weight, atol=1e-6)
    assert not np.allclose(gate.hidden_weight, straight.hidden_weight)
    # facing each other at 0.8 m vs 6 m apart
    near = gate(np.array([-1.0, 0.0]), np.array([0.8, 0.0]))
    far = gate(np.array([-1.0, 0.0]), np.array([6.0, 0.0]))
    assert near > far


def test_context_scorer_numpy_equals_torch_and_round_trips(scenes: list, tmp_path: Path) -> None:
    import torch

    scorer = tr.train_context_scorer(scenes, tmp_path / "ctx", epochs=1, hidden=6, hidden2=5, seed=0,
                                     log=lambda _m: None)
    frame = scenes[3]
    distance = scorer.distance_matrix(frame.positions, frame.orientations)
    n = frame.positions.shape[0]
    assert distance.shape == (n, n) and np.allclose(distance, distance.T)
    assert np.all(np.diag(distance) == 0) and distance.min() >= 0 and distance.max() <= 1
    net = tr._torch_context(6, 5).double()
    w = scorer.weights
    with torch.no_grad():
        net.first.weight.copy_(torch.from_numpy(w["w1"].T))
        net.first.bias.copy_(torch.from_numpy(w["b1"]))
        net.affinity.weight.copy_(torch.from_numpy(w["wa"][None]))
        net.affinity.bias.copy_(torch.tensor([float(w["ba"])]))
        net.second.weight.copy_(torch.from_numpy(w["w2"].T))
        net.second.bias.copy_(torch.from_numpy(w["b2"]))
        net.out.weight.copy_(torch.from_numpy(w["wo"][None]))
        net.out.bias.copy_(torch.tensor([float(w["bo"])]))
        feats = torch.from_numpy(tr.frame_features(frame.positions, frame.orientations))
        _, logits = net(feats, torch.ones(n, dtype=torch.bool))
    expected = 1.0 - torch.sigmoid(logits).numpy()
    np.fill_diagonal(expected, 0.0)
    np.testing.assert_allclose(distance, expected, atol=1e-9)
    path = scorer.save(tmp_path / "ctx.json")
    again = tr.ContextScorer.load(path)
    np.testing.assert_allclose(again.distance_matrix(frame.positions, frame.orientations), distance)
    labels = detect_groups(frame.positions, frame.orientations, again, 0.5, method="average")
    assert labels.shape == (n,)
    (tmp_path / "bad.json").write_text('{"format": "something else"}')
    with pytest.raises(ValueError, match="not a group-context file"):
        tr.ContextScorer.load(tmp_path / "bad.json")


def test_frame_features_tell_quantised_orientations() -> None:
    rng = np.random.default_rng(0)
    positions = rng.uniform(0, 5, size=(12, 2))
    quantised = tr.frame_features(positions, rng.integers(0, 4, 12) * np.pi / 2 + 0.3)
    continuous = tr.frame_features(positions, rng.uniform(0, 2 * np.pi, 12))
    assert quantised[0, 1, 8] == pytest.approx(1.0) and continuous[0, 1, 8] < 0.7


def test_fformation_linkage_is_average_linkage_plus_a_facing_term() -> None:
    rng = np.random.default_rng(3)
    for _ in range(50):
        n = int(rng.integers(2, 12))
        x = rng.uniform(size=(n, n))
        d = (x + x.T) / 2
        np.fill_diagonal(d, 0.0)
        t = float(rng.uniform(0.2, 0.8))
        labels = tr.fformation_linkage(d, rng.normal(size=(n, 2)), rng.normal(size=n), t, 0.0)
        assert labels.tolist() == cluster(d, t, method="average").tolist()
    # two conversing pairs back to back, all four close in distance: only the facing term splits them
    positions = np.array([[-0.8, 0.0], [0.0, 0.0], [0.7, 0.0], [1.5, 0.0]])
    orientations = np.array([0.0, np.pi, 0.0, np.pi])
    d = np.full((4, 4), 0.5)
    d[0, 1] = d[1, 0] = d[2, 3] = d[3, 2] = 0.1
    np.fill_diagonal(d, 0.0)
    assert tr.fformation_linkage(d, positions, orientations, 0.6, 0.0).tolist() == [0, 0, 0, 0]
    assert tr.fformation_linkage(d, positions, orientations, 0.6, 0.4).tolist() == [0, 0, 1, 1]
