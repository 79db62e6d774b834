"""Gate ensembles: the mean of several KPM gates, their file, the CLI that builds one, and the
default detector that uses the shipped one (the options keep the shipped single gate)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mgpi_agent.cli import main
from mgpi_agent.groups import GateEnsemble, GroupDetector, NumpyKPMGate, detect_groups, load_gate
from mgpi_agent.groups.detector import gate_distance_matrix, resolve_default_gate
from mgpi_agent.groups.gate import (
    ATTENTIVE_GATE_PATH,
    DEFAULT_GATE_PATH,
    ENSEMBLE_GATE_PATH,
    default_detector_gate,
    default_gate,
)


def random_gate(seed: int, hidden: int = 6) -> NumpyKPMGate:
    rng = np.random.default_rng(seed)
    return NumpyKPMGate(rng.normal(size=(hidden, 4)), rng.normal(size=hidden), rng.normal(size=(1, hidden)),
                        rng.normal(size=1), {"seed": seed})


def frame(seed: int, n: int = 7) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.uniform(0, 4, size=(n, 2)), rng.uniform(-np.pi, np.pi, size=n)


def test_the_ensemble_is_the_mean_of_its_gates_and_of_their_distances() -> None:
    a, b, c = random_gate(0), random_gate(1), random_gate(2)
    positions, orientations = frame(3)
    ensemble = GateEnsemble((a, b, c))
    gaze, pos = np.random.default_rng(4).normal(size=(2, 50, 2))
    np.testing.assert_allclose(ensemble(gaze, pos), (a(gaze, pos) + b(gaze, pos) + c(gaze, pos)) / 3, atol=1e-15)
    mean_distances = sum(gate_distance_matrix(positions, orientations, g) for g in (a, b, c)) / 3
    np.testing.assert_allclose(gate_distance_matrix(positions, orientations, ensemble), mean_distances, atol=1e-12)
    # a gate averaged with itself is that gate, bit for bit
    twice = GateEnsemble((a, a))
    assert gate_distance_matrix(positions, orientations, twice).tobytes() == \
        gate_distance_matrix(positions, orientations, a).tobytes()


def test_an_ensemble_file_round_trips_and_load_gate_reads_both_kinds(tmp_path: Path) -> None:
    ensemble = GateEnsemble((random_gate(0), random_gate(1)), {"default_detector": {"method": "average",
                                                                                    "threshold": 0.6}})
    path = ensemble.save(tmp_path / "ensemble.json")
    again = load_gate(path)
    assert isinstance(again, GateEnsemble) and again.metadata == ensemble.metadata
    assert [m.metadata for m in again.members] == [{"seed": 0}, {"seed": 1}]
    positions, orientations = frame(5)
    assert detect_groups(positions, orientations, gate=again).tolist() == \
        detect_groups(positions, orientations, gate=ensemble).tolist()
    single = random_gate(2).save(tmp_path / "gate.json")
    assert isinstance(load_gate(single), NumpyKPMGate)


def test_bad_ensembles_are_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="two or more"):
        GateEnsemble((random_gate(0),))
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "social-party-kpm-gate-ensemble", "version": 1, "members": [{"x": 1}]}))
    with pytest.raises(ValueError, match="member 0: not a KPM gate file"):
        load_gate(bad)
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="not a readable KPM gate file"):
        load_gate(bad)
    # a single gate's loader refuses an ensemble file, naming the format it expected
    ensemble = GateEnsemble((random_gate(0), random_gate(1))).save(tmp_path / "e.json")
    with pytest.raises(ValueError, match="format 'social-party-kpm-gate' expected"):
        NumpyKPMGate.load(ensemble)


def test_the_default_detector_is_the_shipped_ensemble_and_the_options_keep_the_single_gate() -> None:
    assert ENSEMBLE_GATE_PATH.is_file()
    ensemble = default_detector_gate()
    assert isinstance(ensemble, GateEnsemble) and len(ensemble.members) == 3
    # two gates trained under the attentive rules (seeds 1, 2) and the shipped gate, each with
    # the label-free command that trained it
    assert ensemble.members[2].to_payload() == NumpyKPMGate.load(DEFAULT_GATE_PATH).to_payload()
    for member, seed in zip(ensemble.members[:2], (1, 2), strict=True):
        assert member.metadata["command"].startswith("mgpi groups train-default")
        assert "--rules attentive" in member.metadata["command"] and member.metadata["seed"] == seed
        assert member.metadata["protocol"].startswith("label-free")
    stored = ensemble.metadata["default_detector"]
    assert stored["method"] == "average" and "no real annotation" in stored["chosen_on"]
    assert ensemble.metadata["command"].startswith("mgpi groups ensemble")
    detector = GroupDetector()
    assert detector.gate is ensemble and (detector.method, detector.eps) == ("average", stored["threshold"])
    # a short repr, not the weights
    assert repr(detector) == (f"GroupDetector(gate=GateEnsemble(3 gates, average {stored['threshold']:g}), "
                              f"method='average', eps={stored['threshold']}, min_samples=2)")
    assert repr(ensemble.members[0]) == "NumpyKPMGate(4 -> 32 -> 1)"
    paper = GroupDetector.paper()
    assert paper.gate is default_gate() and paper.eps == default_gate().metadata["eps"]
    for method in ("dbscan", "fformation", "adaptive"):
        assert resolve_default_gate(method) is default_gate()
    positions, orientations = frame(6, n=9)
    assert detect_groups(positions, orientations).tolist() == detector(positions, orientations).tolist()


def test_groups_ensemble_command_builds_a_gate_every_command_reads(tmp_path: Path,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ensemble.json"
    assert main(["groups", "ensemble", "default", str(ATTENTIVE_GATE_PATH), "--out", str(out)]) == 0
    built = load_gate(out)
    assert isinstance(built, GateEnsemble) and built.metadata["command"].startswith("mgpi groups ensemble default")
    chosen = tmp_path / "chosen.json"
    assert main(["groups", "choose-threshold", "--gate", str(out), "--method", "average", "--threshold-scenes", "4",
                 "--out", str(chosen)]) == 0
    assert load_gate(chosen).metadata["default_detector"]["method"] == "average"
    scene = tmp_path / "scene.csv"
    scene.write_text("id,x,y,orientation\na,0,0,0\nb,0.8,0,3.14159\nc,9,9,0\nd,9.8,9,3.14159\n")
    capsys.readouterr()
    assert main(["groups", "detect", str(scene), "--gate", str(chosen)]) == 0
    assert capsys.readouterr().out.splitlines() == ["group 0: a b", "group 1: c d"]
    # errors name what is wrong: one member, an ensemble as a member, an ensemble as the shipped gate
    assert main(["groups", "ensemble", "default", "--out", str(tmp_path / "one.json")]) == 2
    assert "two or more gates" in capsys.readouterr().err
    assert main(["groups", "ensemble", str(out), "default", "--out", str(tmp_path / "two.json")]) == 2
    assert "members are KPM gate files" in capsys.readouterr().err
    shipped = DEFAULT_GATE_PATH.read_bytes()
    assert main(["groups", "choose-threshold", "--gate", str(out), "--threshold-scenes", "4",
                 "--replace-shipped"]) == 2
    assert "not an ensemble" in capsys.readouterr().err and DEFAULT_GATE_PATH.read_bytes() == shipped


def test_shipped_weights_name_no_path_of_the_machine_they_were_made_on() -> None:
    # the provenance commands are read by users elsewhere: repo-relative paths or a work folder W
    import re

    weights = Path(__file__).resolve().parents[1] / "mgpi_agent" / "weights"
    for path in sorted(weights.glob("*.json")):
        text = path.read_text()
        assert not re.search(r'"(?:/|[A-Za-z]:\\\\)[^"]*"|[ =](?:/(?:work|tmp|home|root|Users)/)', text), path.name


def test_an_ensemble_of_one_gate_twice_and_a_threshold_it_never_stored_are_refused(tmp_path, capsys) -> None:
    """The mean of a gate with itself is that gate; a fresh ensemble stores no threshold, so
    scoring or detecting with it as 'stored' is refused with the command that chooses one; an
    --out that is a folder is refused before any work."""
    from mgpi_agent.cli import main
    from mgpi_agent.groups.gate import DEFAULT_GATE_PATH

    assert main(["groups", "ensemble", "default", str(DEFAULT_GATE_PATH), "--out", str(tmp_path / "e.json")]) == 2
    assert "members must differ" in capsys.readouterr().err
    attentive = DEFAULT_GATE_PATH.parent / "kpm_gate_attentive.json"
    assert main(["groups", "ensemble", "default", str(attentive), "--out", str(tmp_path)]) == 2
    assert "names a folder" in capsys.readouterr().err
    assert main(["groups", "ensemble", "default", str(attentive), "--out", str(tmp_path / "e.json")]) == 0
    capsys.readouterr()
    scene = tmp_path / "scene.csv"
    scene.write_text("x,y,orientation\n0,0,0\n0.8,0,3.14159\n")
    assert main(["groups", "detect", str(scene), "--gate", str(tmp_path / "e.json")]) == 2
    said = capsys.readouterr().err
    assert "stores no threshold" in said and "mgpi groups choose-threshold --gate" in said
    assert main(["groups", "detect", str(scene), "--gate", str(tmp_path / "e.json"), "--eps", "0.5"]) == 0
    assert "group 0: 0 1" in capsys.readouterr().out
