"""The shipped default gate, the label-free eps choice, the protocols and ``mgpi groups``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mgpi_agent.cli import main
from mgpi_agent.groups import default_gate
from mgpi_agent.groups import evaluation as ev
from mgpi_agent.groups.commands import read_scene
from mgpi_agent.groups.detector import GroupDetector, detect_groups
from mgpi_agent.groups.gate import DEFAULT_GATE_PATH, NumpyKPMGate
from mgpi_agent.groups.protocols import ProtocolConfig, run_protocols

# --------------------------------------------------------------------------- scenes


def facing_pair(x: float, y: float, d: float = 0.8) -> tuple[np.ndarray, np.ndarray]:
    return np.array([[x, y], [x + d, y]]), np.array([0.0, np.pi])


def ring(n: int, spacing: float = 0.75) -> tuple[np.ndarray, np.ndarray]:
    radius = spacing / (2 * np.sin(np.pi / n))
    angles = 2 * np.pi * np.arange(n) / n
    return radius * np.stack([np.cos(angles), np.sin(angles)], 1), angles + np.pi


def same_group(labels: np.ndarray) -> bool:
    return len(set(labels.tolist())) == 1


# --------------------------------------------------------------------------- the shipped gate


def test_default_gate_is_shipped_with_its_provenance() -> None:
    assert DEFAULT_GATE_PATH.is_file(), "run `mgpi groups train-default` to create it"
    gate = default_gate()
    assert isinstance(gate, NumpyKPMGate)
    meta = gate.metadata
    assert meta["protocol"].startswith("label-free")
    assert meta["command"].startswith("mgpi groups train-default")
    assert isinstance(meta["seed"], int) and 0.0 < meta["eps"] < 1.0
    assert gate.hidden_weight.size + gate.hidden_bias.size + gate.output_weight.size < 300


def test_two_facing_pairs_far_apart_are_two_groups() -> None:
    (p1, o1), (p2, o2) = facing_pair(0.0, 0.0), facing_pair(8.0, 5.0)
    labels = detect_groups(np.concatenate([p1, p2]), np.concatenate([o1, o2]))
    assert labels.tolist() == [0, 0, 1, 1]


def test_ring_of_six_facing_the_centre_is_one_group() -> None:
    positions, orientations = ring(6)
    assert same_group(detect_groups(positions, orientations))


def test_back_to_back_is_not_a_group() -> None:
    positions = np.array([[0.0, 0.0], [0.7, 0.0]])
    orientations = np.array([np.pi, 0.0])  # facing away from each other
    paper = GroupDetector.paper()
    assert paper(positions, orientations).tolist() == [0, 1]
    # the same two people turned to face each other are a group
    assert paper(positions, orientations + np.pi).tolist() == [0, 0]
    assert detect_groups(positions, orientations + np.pi).tolist() == [0, 0]
    assert detect_groups(positions + [[0.0, 0.0], [1.5, 0.0]], orientations).tolist() == [0, 1]


BACK_TO_BACK_PAIRS = np.array([[-0.8, 0.0], [0.0, 0.0], [0.7, 0.0], [1.5, 0.0]]), np.array([0.0, np.pi, 0.0, np.pi])


def test_the_attentive_gate_keeps_back_to_back_pairs_apart() -> None:
    from mgpi_agent.groups.gate import ATTENTIVE_GATE_PATH, NumpyKPMGate

    # average linkage with a lenient threshold (it suits noisy real orientations) keeps two
    # conversing pairs standing back to back apart, with v0.1's gate
    gate = NumpyKPMGate.load(ATTENTIVE_GATE_PATH)
    assert detect_groups(*BACK_TO_BACK_PAIRS, gate=gate).tolist() == [0, 0, 1, 1]


@pytest.mark.xfail(strict=True, reason="the gate trained under the paper's rules merges two conversing pairs "
                   "standing back to back (docs/groups.md: its gaze cue is weaker); v0.1's gate does not")
def test_the_default_gate_keeps_back_to_back_pairs_apart() -> None:
    assert detect_groups(*BACK_TO_BACK_PAIRS).tolist() == [0, 0, 1, 1]


# --------------------------------------------------------------------------- bad input


def test_bad_frames_give_clear_errors_or_the_obvious_answer() -> None:
    with pytest.raises(ValueError, match="orientations has 3"):
        detect_groups(np.zeros((2, 2)), np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        detect_groups(np.array([[0.0, np.nan], [1.0, 0.0]]), np.zeros(2))
    with pytest.raises(ValueError, match="finite"):
        detect_groups(np.zeros((2, 2)), np.array([0.0, np.inf]))
    assert detect_groups(np.zeros((0, 2)), np.zeros(0)).tolist() == []
    assert detect_groups([], []).tolist() == []
    assert detect_groups(np.array([[1.0, 2.0]]), np.array([0.3])).tolist() == [0]
    assert GroupDetector().groups(np.array([[1.0, 2.0]]), np.array([0.3]), ["solo"]) == [["solo"]]


# --------------------------------------------------------------------------- label-free eps


def test_label_free_eps_reads_no_real_annotation(monkeypatch: pytest.MonkeyPatch) -> None:
    import social_party_env.layouts.datasets as datasets

    monkeypatch.delenv("SOCIAL_PARTY_DATA", raising=False)

    def forbidden(*args: object, **kwargs: object) -> None:
        raise AssertionError("the label-free eps must not read a real data set")

    monkeypatch.setattr(datasets.DatasetLayouts, "__init__", forbidden)
    monkeypatch.setattr(datasets, "read_sequence", forbidden)
    frames = ev.simulate_group_frames(("static", "dynamic"), n_episodes=2, steps=20, stride=10)
    assert len(frames) == 2 * 2 * 3
    assert all(len(f.truth) >= 1 for f in frames)
    eps, f1 = ev.eps_on_simulated(ev.gate_distances(default_gate()), frames)
    assert eps in ev.GATE_EPS_GRID and f1.shape == ev.GATE_EPS_GRID.shape
    assert f1.max() > 0.3  # the shipped gate finds the simulator's groups


def test_f1_over_time_and_figure(tmp_path: Path) -> None:
    episodes = ev.simulate_group_episodes("dynamic", n_episodes=1, steps=6)
    over = ev.f1_over_time(episodes, {"pose": (ev.pose_distances, 0.2)}, stride=2)
    assert over.steps.tolist() == [0, 2, 4, 6] and over.f1["pose"].shape == (4,)
    assert ev.plot_over_time(over, tmp_path / "f.png").stat().st_size > 1000


# --------------------------------------------------------------------------- the protocols


def test_tiny_protocol_run_writes_a_table(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, datasets_dir: str
) -> None:
    monkeypatch.setattr(ev, "GATE_EPS_GRID", np.array([0.3, 0.5, 0.7]))
    monkeypatch.setattr(ev, "POSE_EPS_GRID", np.array([0.1, 0.2]))
    config = ProtocolConfig(
        protocols=("label-free",), scenarios=("static",), seeds=(0,), epochs=1, samples_per_epoch=64,
        batch_size=64, steps=16, procedural_layouts=2, eps_episodes=1, eps_steps=10, eps_stride=5,
        over_time_episodes=1, over_time_steps=4, data_dir=datasets_dir,
    )
    results = run_protocols(config, tmp_path, log=lambda _: None)
    table = (tmp_path / "table.md").read_text()
    assert "KPM gate, label-free, static, eps on simulated episodes" in table
    assert "UPPER BOUND" in table and "GCFF" in table and "0.98" in table
    row = results["rows"]["KPM gate, label-free, static, eps on simulated episodes"]
    assert 0.0 <= row["T=1"]["mean"]["f1"]["mean"] <= 1.0
    assert (tmp_path / "runs" / "label-free" / "static" / "seed0" / "gate.json").is_file()
    assert Path(results["over_time"]["figure"]).is_file()
    # a rerun reuses the cached gate; other training settings are refused
    gate_file = tmp_path / "runs" / "label-free" / "static" / "seed0" / "gate.json"
    before = gate_file.stat().st_mtime_ns
    run_protocols(config, tmp_path, log=lambda _: None)
    assert gate_file.stat().st_mtime_ns == before
    import dataclasses

    with pytest.raises(ValueError, match="other settings"):
        run_protocols(dataclasses.replace(config, batch_size=32), tmp_path, log=lambda _: None)


def test_protocol_config_is_checked() -> None:
    with pytest.raises(ValueError, match="protocol"):
        ProtocolConfig(protocols=("nope",))
    with pytest.raises(ValueError, match="scenario"):
        ProtocolConfig(scenarios=("moving",))
    with pytest.raises(ValueError, match="unknown rules 'polite'"):
        ProtocolConfig(rules="polite")
    # the rules are part of a gate's identity only when not the default, so that gates cached
    # before the option (all under the paper's rules) are still recognised
    assert "rules" not in ProtocolConfig().training()
    assert ProtocolConfig(rules="attentive").training()["rules"] == "attentive"


def test_the_eps_episodes_follow_the_rules() -> None:
    from mgpi_agent.groups.evaluation import simulate_group_episodes

    paper, attentive = (simulate_group_episodes("static", 1, 30, rules=r)[0] for r in ("paper", "attentive"))
    np.testing.assert_array_equal(paper["positions"][0], attentive["positions"][0])  # the same layout
    assert not np.array_equal(paper["orientations"], attentive["orientations"])  # attentive listeners turn


# --------------------------------------------------------------------------- the command


def test_groups_detect_on_scene_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scene = tmp_path / "scene.csv"
    scene.write_text("id,x,y,orientation\na,0,0,0\nb,0.8,0,3.14159\nc,9,9,0\nd,9.8,9,3.14159\n")
    assert main(["groups", "detect", str(scene), "--json", str(tmp_path / "out.json")]) == 0
    assert capsys.readouterr().out.splitlines() == ["group 0: a b", "group 1: c d"]
    assert json.loads((tmp_path / "out.json").read_text())["groups"] == [["a", "b"], ["c", "d"]]

    as_json = tmp_path / "scene.json"
    as_json.write_text(json.dumps({"people": [{"x": 0, "y": 0, "orientation": 0},
                                              {"x": 0.8, "y": 0, "orientation": 3.14159}]}))
    assert main(["groups", "detect", str(as_json)]) == 0
    assert capsys.readouterr().out.strip() == "group 0: 0 1"
    # the pose-only baseline: distances relative to the frame's largest one
    assert main(["groups", "detect", str(scene), "--gate", "pose-only"]) == 0
    assert capsys.readouterr().out.splitlines() == ["group 0: a b", "group 1: c d"]


def test_groups_detect_bad_scene_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y\n0,0\n")
    assert main(["groups", "detect", str(bad)]) == 2
    assert "x, y, orientation" in capsys.readouterr().err
    bad.write_text("x,y,orientation\n0,0,nan\n1,0,0\n")
    assert main(["groups", "detect", str(bad)]) == 2
    assert "finite" in capsys.readouterr().err
    bad.write_text("x,y,orientation\n0,zero,1\n")
    with pytest.raises(ValueError, match="line 2: y: expected a number, got 'zero'"):
        read_scene(bad)
    # read as a recording's people.csv is: case-blind names, ';' separators, head and body columns
    bad.write_text("ID;X;Y;Head;Body\na;0;0;0;0.1\nb;0.8;0;3.14159;3.0\n")
    positions, orientations, ids = read_scene(bad)
    assert ids == ["a", "b"] and orientations.tolist() == [0.0, 3.14159]
    assert read_scene(bad, "body")[1].tolist() == [0.1, 3.0]
    bad.write_text("x,y,orientation\n0,,0\n")
    with pytest.raises(ValueError, match="line 2: y: expected a number, got ''"):
        read_scene(bad)
    repeated = tmp_path / "repeated.json"
    repeated.write_text('[{"id": 1, "X": 0, "y": 0, "orientation": 0}, {"id": "1", "x": 1, "y": 0, "orientation": 3}]')
    with pytest.raises(ValueError, match="repeats the id '1' of person 0 \\(ids are matched as text\\)"):
        read_scene(repeated)
    empty = tmp_path / "empty.csv"
    empty.write_text("x,y,orientation\n")
    assert main(["groups", "detect", str(empty)]) == 0
    assert capsys.readouterr().out == f"{empty}: no people in the scene, so no group\n"  # said, not silence
    one = tmp_path / "one.json"
    one.write_text('[{"x": 1, "y": 2, "orientation": 0}]')
    assert main(["groups", "detect", str(one)]) == 0
    assert capsys.readouterr().out.strip() == "group 0: 0"
    assert main(["groups", "detect", str(tmp_path / "missing.csv")]) == 2


def test_groups_help_documents_every_option(capsys: pytest.CaptureFixture[str]) -> None:
    for action in ("detect", "score", "table", "train-default"):
        with pytest.raises(SystemExit):
            main(["groups", action, "--help"])
        text = capsys.readouterr().out
        assert "--json" in text and "default" in text
    with pytest.raises(SystemExit):
        main(["groups", "table", "--help"])
    text = capsys.readouterr().out
    assert "(default: 20)" in text and "--samples-per-epoch" in text


# --------------------------------------------------------------------------- options declared once


def test_protocol_commands_read_their_options_from_protocol_config() -> None:
    """`table`, `train-default` and `score` build their options from ProtocolConfig's fields:
    the defaults are the dataclass's, `--seeds N` means seeds 0..N-1, `--lr` sets learning_rate."""
    from mgpi_agent.cli import build_parser
    from mgpi_agent.groups.commands import _protocol_config
    from mgpi_agent.groups.levers import LeversConfig

    parser = build_parser()
    args = parser.parse_args(["groups", "table", "--work", "W"])
    assert _protocol_config(args) == ProtocolConfig()
    args = parser.parse_args(["groups", "table", "--work", "W", "--seeds", "3", "--other-seeds", "4,7",
                              "--lr", "0.01", "--loo-procedural", "--eps-scenarios", "static,dynamic"])
    config = _protocol_config(args)
    assert config.seeds == (0, 1, 2) and config.other_seeds == (4, 7)
    assert config.learning_rate == 0.01 and config.loo_procedural
    assert config.eps_scenarios == ("static", "dynamic")
    args = parser.parse_args(["groups", "train-default", "--rules", "attentive", "--epochs", "3"])
    config = _protocol_config(args)
    assert (config.rules, config.epochs, config.procedural_layouts) == ("attentive", 3, 300)
    with pytest.raises(SystemExit):  # train-default trains one gate: no protocol list
        parser.parse_args(["groups", "train-default", "--protocols", "paper"])
    args = parser.parse_args(["groups", "score", "--eps-episodes", "5"])
    assert _protocol_config(args).eps_episodes == 5
    args = parser.parse_args(["groups", "levers", "--work", "W", "--gate-epochs", "2"])
    from mgpi_agent._cli import from_args

    assert from_args(args, LeversConfig()) == LeversConfig(gate_epochs=2)


def test_seed_option_refuses_what_is_not_seeds() -> None:
    from mgpi_agent.cli import build_parser

    for bad in ("0", "x", "-2"):
        with pytest.raises(SystemExit):
            build_parser().parse_args(["groups", "table", "--work", "W", "--seeds", bad])
