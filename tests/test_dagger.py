"""DAgger: the mixture rollouts, the expert's labels of the visited states, resuming, and
that it beats behaviour cloning in closed loop on a small case."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from mgpi_agent.config import TrainConfig
from mgpi_agent.dagger import DaggerConfig, dagger, plan_round, record_round
from mgpi_agent.demonstrations import DemoConfig, load_demonstrations, simulate
from mgpi_agent.policy import MGpiPolicy
from mgpi_agent.recorder import episode_generators, record_episode
from mgpi_agent.rollout import rollout
from mgpi_agent.train import train
from social_party_env.core import expert as expert_rules
from social_party_env.core import world as world_rules
from social_party_env.core.params import WorldParams
from social_party_env.layouts import make_layout_source

TINY = TrainConfig(epochs=1, batch_size=256, hidden_size=16, samples_per_epoch=600, device="cpu", progress=False)


@pytest.fixture(autouse=True)
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # tiny batches: one thread is faster, and deterministic
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def tiny_demos(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("dagger")
    return simulate(DemoConfig(layouts=(("procedural", 4),), scenarios=("static",), steps=30), root / "demos",
                    progress=False)


@pytest.fixture(scope="module")
def bc_checkpoint(tiny_demos: Path, tmp_path_factory: pytest.TempPathFactory) -> str:
    config = dataclasses.replace(TINY, out_dir=str(tmp_path_factory.mktemp("bc") / "run"))
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return train(config, tiny_demos, fold=0).checkpoint
    finally:
        torch.set_num_threads(threads)


def _check_labels(episode) -> int:
    """Replay ``episode``'s world from its recorded actions (consuming the env's generators as the
    env does) and check its labels are the expert's at every state; return how often the action
    taken was not the expert's."""
    params = WorldParams(scenario=episode.scenario, rules=episode.rules)
    _, world_rng, expert_rng = episode_generators(episode.seed)
    world = world_rules.initial(make_layout_source("procedural")[episode.layout_index], params, world_rng)
    for t in range(episode.steps):
        np.testing.assert_allclose(world.positions[: episode.n_agents], episode.positions[t], atol=1e-5)
        probs = expert_rules.action_probs(world, params)
        expert_actions = expert_rules.sample_actions(probs, expert_rng)
        np.testing.assert_allclose(episode.expert_probs[t], probs[: episode.n_agents], atol=1e-6)
        np.testing.assert_array_equal(episode.labels[t], expert_actions[: episode.n_agents])
        joint = world_rules.complete_actions(world, episode.actions[t + 1], expert_actions)
        world = world_rules.transition(world, joint, params, world_rng)
    return int((episode.actions[1:] != episode.labels).sum())


def test_labels_of_a_round_are_the_expert_action_probs_of_the_recorded_worlds(
        tiny_demos: Path, bc_checkpoint: str, tmp_path: Path) -> None:
    config = DaggerConfig(train=TINY, rounds=1, steps=25)
    demo_set = load_demonstrations(tiny_demos)
    data = record_round(config, demo_set, 1, bc_checkpoint, tmp_path / "round")
    assert len(data) == len(plan_round(config, demo_set, 1)) == 2  # one per training layout
    assert sum(_check_labels(episode) for episode in data.episodes) > 0  # the policy acted: labels differ


def test_visited_layouts_come_in_turn_round_after_round_and_never_the_demonstrations_own(
        tiny_demos: Path, bc_checkpoint: str, tmp_path: Path) -> None:
    demo_set = load_demonstrations(tiny_demos)  # layouts 0, 3333, 6666, 9999
    scenes = simulate(DemoConfig(layouts=(("procedural", 8),), scenarios=("static",), steps=20, seed=5),
                      tmp_path / "scenes", progress=False)  # 0, 1428, ..., 9999
    config = DaggerConfig(train=TINY, rounds=3, steps=20, visit_layouts=str(scenes))
    own = {e.layout_index for e in demo_set.episodes}
    visited = [[item["layout_index"] for item in plan_round(config, demo_set, k)] for k in (1, 2, 3, 4)]
    assert visited == [[1428, 2857], [4285, 5714], [7142, 8571], [1428, 2857]]  # 2 a round, 6 not the demos'
    assert not own & {index for row in visited for index in row}
    data = record_round(config, demo_set, 2, bc_checkpoint, tmp_path / "round")
    assert sorted(e.layout_index for e in data.episodes) == [4285, 5714]
    assert sum(_check_labels(episode) for episode in data.episodes) > 0  # its labels are the expert's there
    with pytest.raises(ValueError, match="holds no layout that the demonstrations do not"):
        plan_round(dataclasses.replace(config, visit_layouts=str(tiny_demos)), demo_set, 1)


def test_full_expert_share_is_the_expert_episode(bc_checkpoint: str) -> None:
    layout = make_layout_source("procedural")[2]
    params = WorldParams(scenario="static")
    policy = MGpiPolicy.from_checkpoint(bc_checkpoint)
    mixed = record_episode(layout, params, 11, 20, policy, policy.layout, expert_share=1.0)
    expert = record_episode(layout, params, 11, 20)
    np.testing.assert_array_equal(mixed.actions, expert.actions)
    np.testing.assert_array_equal(mixed.positions, expert.positions)
    np.testing.assert_array_equal(expert.expert_actions, expert.actions[1:])
    with pytest.raises(ValueError, match="expert_share"):
        record_episode(layout, params, 11, 5, policy, policy.layout, expert_share=1.5)


def test_a_round_resumes(tiny_demos: Path, bc_checkpoint: str, tmp_path: Path) -> None:
    config = DaggerConfig(train=TINY, rounds=1, steps=25, round_epochs=1)
    whole = dagger(config, tiny_demos, tmp_path / "whole", initial_checkpoint=bc_checkpoint)
    # interrupted: one episode file truncated, the other missing, the round's training not done
    cut = tmp_path / "cut"
    dagger(config, tiny_demos, cut, initial_checkpoint=bc_checkpoint)
    files = sorted((cut / "round_01" / "data").glob("*.npz"))
    files[0].write_bytes(files[0].read_bytes()[:100])
    files[1].unlink()
    (cut / "round_01" / "round.json").unlink()
    for name in ("checkpoint.pt", "result.json"):
        (cut / "round_01" / "run" / name).unlink()
    resumed = dagger(config, tiny_demos, cut, initial_checkpoint=bc_checkpoint)
    for a, b in zip(sorted((tmp_path / "whole" / "round_01" / "data").glob("*.npz")), files):
        assert a.read_bytes() == b.read_bytes()
    assert [r["test"] for r in resumed] == [r["test"] for r in whole]
    a = torch.load(whole[1]["checkpoint"], weights_only=False)["state_dict"]
    b = torch.load(resumed[1]["checkpoint"], weights_only=False)["state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    # a finished round is reused, and another config is refused
    assert dagger(config, tiny_demos, cut, initial_checkpoint=bc_checkpoint) == resumed
    with pytest.raises(ValueError, match="another DAgger run"):
        dagger(dataclasses.replace(config, beta_decay=0.3), tiny_demos, cut, initial_checkpoint=bc_checkpoint)


def test_more_rounds_extend_a_finished_run_and_fewer_reuse_it(
        tiny_demos: Path, bc_checkpoint: str, tmp_path: Path) -> None:
    """Round k never depends on K: --rounds 2 after --rounds 1 reuses round 1 (its files
    untouched) and adds round 2; the last round of either is tested on the held-out fold."""
    one = DaggerConfig(train=TINY, rounds=1, steps=25, round_epochs=1)
    two = dataclasses.replace(one, rounds=2)
    folder = tmp_path / "grow"
    first = dagger(one, tiny_demos, folder, initial_checkpoint=bc_checkpoint)
    round_one = Path(first[1]["checkpoint"]).read_bytes()
    grown = dagger(two, tiny_demos, folder, initial_checkpoint=bc_checkpoint)
    assert Path(grown[1]["checkpoint"]).read_bytes() == round_one
    assert [r["round"] for r in grown] == [0, 1, 2] and grown[2]["test"] is not None
    fresh = dagger(two, tiny_demos, tmp_path / "fresh", initial_checkpoint=bc_checkpoint)
    assert [r["test"] for r in fresh][1:] == [None, grown[2]["test"]]  # the same run as one of 2 rounds
    again = dagger(one, tiny_demos, folder, initial_checkpoint=bc_checkpoint)  # round 1 is last again: tested
    assert again[1]["test"] == first[1]["test"]
    # a folder written before an option existed ran at its default: it extends as the same run
    record = json.loads((folder / "dagger.json").read_text())
    del record["config"]["train"]["weight_average"]
    (folder / "dagger.json").write_text(json.dumps(record))
    assert dagger(two, tiny_demos, folder, initial_checkpoint=bc_checkpoint)[2]["test"] == grown[2]["test"]
    with pytest.raises(ValueError, match="weight_average"):  # but not as a run of another value
        dagger(dataclasses.replace(two, train=dataclasses.replace(TINY, weight_average=0.5)), tiny_demos, folder,
               initial_checkpoint=bc_checkpoint)


def test_soft_labels_train_on_the_expert_distribution(tiny_demos: Path) -> None:
    hard = train(TINY, tiny_demos)
    soft = train(dataclasses.replace(TINY, soft_labels=True), tiny_demos)
    assert hard.identity["soft_labels"] is False and soft.identity["soft_labels"] is True
    assert soft.epoch_log[0]["loss"] != hard.epoch_log[0]["loss"]


def test_dagger_beats_behaviour_cloning_in_closed_loop(tmp_path: Path) -> None:
    """A small case (fixed seeds, not timed): after two rounds DAgger's one-talker fraction on the
    held-out layouts beats that of behaviour cloning trained for as many epochs on the demonstrations."""
    demos = simulate(DemoConfig(layouts=(("procedural", 4),), scenarios=("static",), steps=60), tmp_path / "demos",
                     progress=False)
    small = TrainConfig(epochs=2, batch_size=256, hidden_size=16, learning_rate=5e-3, samples_per_epoch=3000,
                        device="cpu", progress=False)
    config = DaggerConfig(train=small, rounds=2, round_epochs=2, steps=60)
    rounds = dagger(config, demos, tmp_path / "dagger")
    epochs = small.epochs + config.rounds * config.round_epochs
    bc = train(dataclasses.replace(small, epochs=epochs, out_dir=str(tmp_path / "bc")), demos, fold=0)
    held_out = [3333, 9999]  # fold 1 of the split of these four layouts
    assert not {e.layout_index for e in load_demonstrations(tmp_path / "dagger" / "round_02" / "data")} & set(held_out)
    env = {"scenario": "static", "max_cycles": 100}
    one_talker = {name: rollout(MGpiPolicy.from_checkpoint(path), env, episodes=2, seed=0,
                                layouts=held_out)["one_talker_fraction"]
                  for name, path in (("bc", bc.checkpoint), ("dagger", rounds[-1]["checkpoint"]))}
    assert one_talker["dagger"] > one_talker["bc"] + 0.05, one_talker


def test_an_initial_checkpoint_of_another_model_is_refused(tiny_demos: Path, bc_checkpoint: str,
                                                           tmp_path: Path) -> None:
    config = DaggerConfig(train=dataclasses.replace(TINY, n_neighbours=4), rounds=1)
    with pytest.raises(ValueError, match=r"J 12 \(this DAgger run: 4\)"):
        dagger(config, tiny_demos, tmp_path / "d", initial_checkpoint=bc_checkpoint)
    # inputs that change the network's shape are checked too (a warm start could not load it)
    config = DaggerConfig(train=dataclasses.replace(TINY, action_durations=True), rounds=1)
    with pytest.raises(ValueError, match=r"action_durations False \(this DAgger run: True\)"):
        dagger(config, tiny_demos, tmp_path / "e", initial_checkpoint=bc_checkpoint)


def test_dagger_and_table_commands(tiny_demos: Path, bc_checkpoint: str, tmp_path: Path,
                                   capsys: pytest.CaptureFixture) -> None:
    from mgpi_agent.cli import main

    out = tmp_path / "dagger"
    assert main(["dagger", "--demos", str(tiny_demos), "--out", str(out), "--initial-checkpoint", bc_checkpoint,
                 "--rounds", "1", "--round-epochs", "1", "--hidden-size", "16", "--batch-size", "256",
                 "--samples-per-epoch", "600", "--steps", "20", "--no-progress", "--json",
                 str(tmp_path / "d.json")]) == 0
    assert (out / "round_01" / "round.json").is_file()
    figure = tmp_path / "rounds.png"
    assert main(["rollout", "--policy", f"round0={bc_checkpoint}", "--policy",
                 f"round1={out / 'round_01' / 'run' / 'checkpoint.pt'}", "--seeds", "0,1", "--episodes", "1",
                 "--steps", "15", "--layout-indices", "3333", "--figure", str(figure), "--no-progress"]) == 0
    assert "| statistic | expert | round0 | round1 |" in capsys.readouterr().out
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["rollout", "--policy", "nonsense", "--no-progress"]) == 2
    assert "NAME=CHECKPOINT" in capsys.readouterr().err


def test_a_baseline_in_the_dynamic_scenario(tmp_path: Path) -> None:
    """DAgger for another architecture (SSO) and the dynamic scenario, round 0 trained here."""
    demos = simulate(DemoConfig(layouts=(("procedural", 4),), scenarios=("dynamic",), steps=30), tmp_path / "demos",
                     progress=False)
    config = DaggerConfig(train=dataclasses.replace(TINY, architecture="sso", scenario="dynamic"), rounds=1,
                          round_epochs=1)
    rounds = dagger(config, demos, tmp_path / "dagger")
    assert [r["round"] for r in rounds] == [0, 1] and rounds[1]["test"] is not None
    data = load_demonstrations(tmp_path / "dagger" / "round_01" / "data")
    assert {e.scenario for e in data.episodes} == {"dynamic"}
    for episode in data.episodes:
        assert episode.expert_actions is not None and episode.expert_probs.shape[-1] == 7
        _check_labels(episode)


def test_a_seed_sweep_runs_each_seed_as_its_own_task(tiny_demos: Path, bc_checkpoint: str, tmp_path: Path) -> None:
    """`mgpi dagger --seeds` through the launcher's pool: each seed's rounds equal a single run of that seed."""
    from mgpi_agent.cli import main

    options = ["--demos", str(tiny_demos), "--initial-checkpoint", bc_checkpoint, "--rounds", "1",
               "--round-epochs", "1", "--hidden-size", "16", "--batch-size", "256", "--samples-per-epoch", "600",
               "--steps", "20", "--no-progress"]
    sweep = tmp_path / "sweep"
    assert main(["dagger", *options, "--out", str(sweep), "--seeds", "0,1", "--workers", "2",
                 "--json", str(tmp_path / "sweep.json")]) == 0
    report = json.loads((tmp_path / "sweep.json").read_text())["seeds"]
    assert sorted(report) == ["seed0", "seed1"]
    assert main(["dagger", *options, "--out", str(tmp_path / "one"), "--seed", "1"]) == 0
    single = json.loads((tmp_path / "one" / "round_01" / "round.json").read_text())
    swept = json.loads((sweep / "seed1" / "round_01" / "round.json").read_text())
    assert swept["test"] == single["test"] and swept["recorded_episodes"] == single["recorded_episodes"]
    assert report["seed0"][1]["test"] != report["seed1"][1]["test"]  # the seeds differ


def test_a_copied_folder_is_the_same_run_and_trains_from_its_own_rounds(
        tiny_demos: Path, bc_checkpoint: str, tmp_path: Path) -> None:
    """DAgger's identity is its data's and weights' fingerprints, not the paths as typed, and
    round.json keeps round checkpoints relative to the folder: a copy extended by a round trains
    from the copy's last round (not the original's), and bit for bit as the original would."""
    import shutil

    one = DaggerConfig(train=TINY, rounds=1, steps=25, round_epochs=1)
    two = dataclasses.replace(one, rounds=2)
    original = tmp_path / "original"
    dagger(one, tiny_demos, original, initial_checkpoint=bc_checkpoint)
    assert json.loads((original / "round_01" / "round.json").read_text())["checkpoint"] == \
        "round_01/run/checkpoint.pt"
    copy = tmp_path / "copy"
    shutil.copytree(original, copy)
    shutil.copytree(tiny_demos, tmp_path / "demos_copy")
    reference = dagger(two, tiny_demos, original, initial_checkpoint=bc_checkpoint)
    # the original's round 1 now holds other weights: a copy that still read the original's
    # files would train its round 2 from them, and differ from the reference
    shutil.copyfile(bc_checkpoint, original / "round_01" / "run" / "checkpoint.pt")
    round_one = copy / "round_01" / "run" / "checkpoint.pt"
    written = round_one.stat().st_mtime_ns
    grown = dagger(two, tmp_path / "demos_copy", copy, initial_checkpoint=bc_checkpoint)  # other paths, same data
    assert round_one.stat().st_mtime_ns == written  # the copy's round 1 reused, not trained again
    assert Path(grown[2]["checkpoint"]).resolve().is_relative_to(copy.resolve())
    assert grown[2]["test"] == reference[2]["test"]


def test_a_refusal_names_what_differs_and_a_corrupt_record_its_file(
        tiny_demos: Path, bc_checkpoint: str, tmp_path: Path) -> None:
    config = DaggerConfig(train=TINY, rounds=1, steps=25, round_epochs=1)
    folder = tmp_path / "run"
    dagger(dataclasses.replace(config, rounds=0), tiny_demos, folder, initial_checkpoint=bc_checkpoint)
    other = dataclasses.replace(config, train=dataclasses.replace(TINY, learning_rate=0.01))
    with pytest.raises(ValueError, match=r"config\.train\.learning_rate: 0\.001 there, 0\.01 now"):
        dagger(other, tiny_demos, folder, initial_checkpoint=bc_checkpoint)
    (folder / "dagger.json").write_text("{x")
    with pytest.raises(ValueError, match="dagger.json is not readable JSON"):
        dagger(config, tiny_demos, folder, initial_checkpoint=bc_checkpoint)
