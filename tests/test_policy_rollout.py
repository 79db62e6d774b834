"""The closed-loop policy, rollouts and their statistics, the KPM map and the main job."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from mgpi_agent.cli import main
from mgpi_agent.demonstrations import DemoConfig, load_demonstrations, simulate
from mgpi_agent.models import ModelConfig, build_model, load_checkpoint, save_checkpoint
from mgpi_agent.policy import MGpiPolicy
from mgpi_agent.rollout import (
    EXPERT,
    closed_loop,
    closed_loop_lines,
    rollout,
    stats_distance,
    trajectory_stats,
)
from mgpi_agent.run import RunSpec
from mgpi_agent.train import TrainConfig, train
from social_party_env import Action, social_party_v0
from social_party_env.core.observation import ObservationLayout


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An MGpi checkpoint trained for one short epoch on the static scenario."""
    root = tmp_path_factory.mktemp("tiny")
    demos = simulate(DemoConfig(layouts=(("procedural", 2),), scenarios=("static",), steps=30), root / "demos",
                     progress=False)
    config = TrainConfig(epochs=1, batch_size=256, hidden_size=16, samples_per_epoch=500, device="cpu",
                         out_dir=str(root / "run"), progress=False)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # tiny batches: one thread is faster, and much faster on a busy machine
    try:
        result = train(config, demos)
    finally:
        torch.set_num_threads(threads)
    return Path(result.checkpoint)


def _observations(steps: int = 5, seed: int = 1) -> tuple[object, dict]:
    env = social_party_v0.parallel_env(scenario="static", max_cycles=50)
    observations, infos = env.reset(seed=seed, options={"layout": 3})
    for _ in range(steps):
        observations, _, _, _, infos = env.step({a: infos[a]["expert_action"] for a in env.agents})
    return env, observations


def _model_logits(policy: MGpiPolicy, env: object, observations: dict) -> torch.Tensor:
    flat = torch.from_numpy(np.stack(list(observations.values())))
    with torch.no_grad():
        return policy.model(env.observation_layout.split(flat))


def test_policy_matches_the_model_greedy_and_sampled(tiny_checkpoint: Path) -> None:
    env, observations = _observations()
    greedy = MGpiPolicy.from_checkpoint(tiny_checkpoint, env=env, sample=False)
    logits = _model_logits(greedy, env, observations)
    assert greedy(observations) == dict(zip(observations, logits.argmax(dim=-1).tolist()))

    sampler = MGpiPolicy.from_checkpoint(tiny_checkpoint, env=env, sample=True, seed=7)
    generator = torch.Generator().manual_seed(7)
    for _ in range(3):  # successive calls keep drawing from the same generator
        expected = torch.multinomial(torch.softmax(logits, dim=-1), 1, generator=generator)[:, 0]
        assert sampler(observations) == dict(zip(observations, expected.tolist()))
    sampler.reset()
    first = sampler(observations)
    sampler.reset(7)
    assert sampler(observations) == first


def test_sampling_temperature_divides_the_logits(tiny_checkpoint: Path) -> None:
    env, observations = _observations()
    logits = _model_logits(MGpiPolicy.from_checkpoint(tiny_checkpoint, env=env), env, observations)
    sharp = MGpiPolicy.from_checkpoint(tiny_checkpoint, env=env, seed=3, temperature=0.5)
    generator = torch.Generator().manual_seed(3)
    expected = torch.multinomial(torch.softmax(logits / 0.5, dim=-1), 1, generator=generator)[:, 0]
    assert sharp(observations) == dict(zip(observations, expected.tolist()))
    assert "temperature 0.5" in repr(sharp)
    for bad in (0.0, -1.0):
        with pytest.raises(ValueError, match="temperature must be > 0"):
            MGpiPolicy.from_checkpoint(tiny_checkpoint, env=env, temperature=bad)


def test_policy_is_decentralised(tiny_checkpoint: Path) -> None:
    env, observations = _observations()
    policy = MGpiPolicy.from_checkpoint(tiny_checkpoint, env=env)
    before = policy.action_probs(observations)
    agents = list(observations)
    changed = dict(observations)
    target = agents[1]
    own = env.observation_layout.slices["own_actions"]
    obs = observations[target].copy()
    history = obs[own].reshape(env.observation_layout.history, env.n_actions)
    history[:] = 0.0
    history[:, Action.RESPONDING] = 1.0
    obs[own] = history.reshape(-1)
    changed[target] = obs
    after = policy.action_probs(changed)
    assert not np.allclose(before[target], after[target])
    for agent in agents:
        if agent != target:
            np.testing.assert_allclose(before[agent], after[agent], rtol=1e-5, atol=1e-6)


def test_rollout_with_a_trained_checkpoint_runs_600_steps(tiny_checkpoint: Path) -> None:
    env_kwargs = {"scenario": "static", "max_cycles": 600}
    env = social_party_v0.parallel_env(**env_kwargs)
    policy = MGpiPolicy.from_checkpoint(tiny_checkpoint, env=env, seed=0)
    stats = rollout(policy, env_kwargs, episodes=1, seed=0)
    assert stats["steps_per_episode"] == 600
    assert stats["samples"] % 600 == 0 and stats["samples"] > 0
    assert abs(sum(stats["action_frequencies"]) - 1.0) < 1e-9
    assert 0.0 <= stats["mean_expert_reward"] <= 1.0


def test_expert_vs_expert_is_distance_zero() -> None:
    env_kwargs = {"scenario": "dynamic", "max_cycles": 120}
    a = rollout(EXPERT, env_kwargs, episodes=2, seed=3)
    b = rollout(EXPERT, env_kwargs, episodes=2, seed=3)
    distance = stats_distance(a, b)
    assert distance["action_tv"] == 0.0 and distance["transition_tv"] == 0.0
    for key in ("action_counts", "one_talker_fraction", "mean_turn_length", "mean_response_delay",
                "moves_per_episode", "joins_per_episode", "mean_expert_reward"):
        assert a[key] == b[key]
    parts = a["one_talker_fraction"] + a["no_talker_fraction"] + a["many_talkers_fraction"]
    assert abs(parts - 1.0) < 1e-9
    rows = np.asarray(a["transitions"]).sum(axis=1)
    assert np.allclose(rows[rows > 0], 1.0)
    assert a["mean_expert_reward"] > 0.5  # the expert's own actions are likely under itself
    other = rollout(EXPERT, env_kwargs, episodes=2, seed=4)
    assert other["layouts"] == a["layouts"] and other["seeds"] != a["seeds"]


def test_expert_statistics_are_the_demonstrations(tmp_path: Path) -> None:
    """The rollout statistics of the expert are those of its demonstrations (same layouts, seeds)."""
    config = DemoConfig(layouts=(("procedural", 3),), scenarios=("dynamic",), steps=60, seed=5)
    demos = load_demonstrations(simulate(config, tmp_path / "demos", progress=False))
    stats = rollout(EXPERT, {"scenario": "dynamic", "max_cycles": 60}, episodes=3, seed=5,
                    layouts=[e.layout_index for e in demos.episodes])
    recorded = trajectory_stats([{"actions": e.actions, "group_ids": e.group_ids} for e in demos.episodes], 7)
    for key in ("action_counts", "one_talker_fraction", "several_talkers_fraction", "no_talker_fraction",
                "turn_length_counts", "response_delay_counts", "group_size_distribution", "moves_per_episode",
                "joins_per_episode", "transition_counts"):
        assert stats[key] == recorded[key], key
    distance = stats_distance(stats, recorded)
    assert all(distance[k] == 0.0 for k in ("action_tv", "turn_length_tv", "response_delay_tv", "group_size_tv"))
    sizes = np.asarray(stats["group_size_distribution"])
    assert sizes.shape[0] == 4 and np.allclose(sizes.sum(axis=1), 1.0)


def test_closed_loop_table_has_mean_and_std_over_seeds(tiny_checkpoint: Path) -> None:
    result = closed_loop({"bc": tiny_checkpoint}, {"scenario": "static", "max_cycles": 20}, episodes=1, seeds=(0, 1))
    assert list(result["policies"]) == ["expert", "bc"]
    for row in result["policies"].values():
        assert len(row["per_seed"]) == 2 and row["std"]["one_talker_fraction"] >= 0.0
        values = [r["action_frequency_tv"] for r in row["per_seed"]]
        assert row["action_frequency_tv"] == pytest.approx(np.mean(values))
        by_size, std = row["one_talker_fraction_by_group_size"], row["std"]["one_talker_fraction_by_group_size"]
        assert by_size and set(by_size) == set(std) and all(int(size) >= 2 for size in by_size)
        assert all(0.0 <= v <= 1.0 for v in by_size.values()) and all(v >= 0.0 for v in std.values())
    lines = "\n".join(closed_loop_lines(result))
    assert "| one-talker fraction |" in lines
    assert all(f"| one-talker fraction, groups of {size} |" in lines
               for size in result["policies"]["expert"]["one_talker_fraction_by_group_size"])


def test_closed_loop_compares_with_the_expert_of_the_rules_the_policy_imitated(tiny_checkpoint: Path) -> None:
    """A policy of the attentive rules acts under them (its run's spec), so the expert it is
    compared with runs under them too; policies of different rule sets are refused."""
    attentive = MGpiPolicy.from_checkpoint(tiny_checkpoint, sample=True)
    attentive.rules = "attentive"
    env = {"scenario": "static", "max_cycles": 20}
    result = closed_loop({"learned": attentive}, env, episodes=1, seeds=(0,))
    expert_of = {rules: closed_loop({}, {**env, "rules": rules}, episodes=1, seeds=(0,))["policies"]["expert"]
                 for rules in ("attentive", "paper")}
    assert result["policies"]["expert"] == expert_of["attentive"] != expert_of["paper"]
    paper = MGpiPolicy.from_checkpoint(tiny_checkpoint, sample=True)
    with pytest.raises(ValueError, match="different rule sets"):
        closed_loop({"a": attentive, "p": paper}, env, episodes=1, seeds=(0,))
    with pytest.raises(ValueError, match="env: paper"):
        closed_loop({"a": attentive}, {**env, "rules": "paper"}, episodes=1, seeds=(0,))


def test_compare_runs_both_sides_under_the_policys_rules_and_reports_its_sampling(tiny_checkpoint: Path) -> None:
    """``compare`` with an attentive-rules policy rolls the expert out under those rules too; a
    path's policy brings its run's rules (paper here), so asking for others is refused; and an
    MGpiPolicy given keeps (and reports) its own sampling."""
    from mgpi_agent.rollout import compare, rollout

    env = {"scenario": "static", "max_cycles": 20}
    attentive = MGpiPolicy.from_checkpoint(tiny_checkpoint, sample=False)
    attentive.rules = "attentive"
    result = compare(attentive, env, episodes=1)

    def untimed(stats: dict) -> dict:
        return {k: v for k, v in stats.items() if k != "seconds"}

    assert untimed(result["expert"]) == untimed(rollout(EXPERT, {**env, "rules": "attentive"}, episodes=1))
    assert untimed(result["expert"]) != untimed(rollout(EXPERT, env, episodes=1))
    assert result["sample"] is False and result["temperature"] is None
    with pytest.raises(ValueError, match="env: attentive"):
        compare(tiny_checkpoint, {**env, "rules": "attentive"}, episodes=1)


def test_a_policy_in_an_env_of_another_j_or_h_warns(tiny_checkpoint: Path) -> None:
    run_j = MGpiPolicy.from_checkpoint(tiny_checkpoint).layout.n_neighbours
    with pytest.warns(UserWarning, match=f"trained with J = {run_j} neighbours.*make the env with n_neighbours={run_j}"):
        MGpiPolicy.from_checkpoint(tiny_checkpoint, env=social_party_v0.parallel_env(n_neighbours=run_j + 1))


def test_trajectory_stats_on_a_hand_made_conversation() -> None:
    # agent 0 speaks 3 steps, weakly addresses agent 1 for 2 steps, who responds then speaks
    actions = np.array([[1, 0, 0, 0, 4, 4, 1, 1],
                        [1, 1, 1, 1, 1, 1, 5, 0]]).T
    groups = np.zeros_like(actions)
    stats = trajectory_stats([{"actions": actions, "group_ids": groups}], n_actions=6)
    assert stats["mean_turn_length"] == 3.0 and stats["turns"] == 1
    assert stats["mean_response_delay"] == 2.0
    assert stats["one_talker_fraction"] == 1.0
    assert stats["action_counts"] == [4, 7, 0, 0, 2, 1]
    assert stats["turn_length_counts"][3] == 1 and sum(stats["turn_length_counts"]) == 1
    assert stats["response_delay_counts"][2] == 1


def test_kpm_map_command_writes_a_png(tiny_checkpoint: Path, tmp_path: Path) -> None:
    out = tmp_path / "kpm.png"
    assert main(["kpm-map", "--checkpoint", str(tiny_checkpoint), "--out", str(out), "--resolution", "0.1",
                 "--json", str(tmp_path / "kpm.json")]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads((tmp_path / "kpm.json").read_text())
    assert 0.0 <= summary["k_min"] <= summary["k_max"] <= 1.0


def test_wrong_scenario_checkpoint_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    spec = RunSpec(ObservationLayout(12, 15, 7), "dynamic", "attentive")
    extra = {"spec": spec.to_dict(), "train_config": TrainConfig(scenario="dynamic", hidden_size=8).to_dict()}
    path = save_checkpoint(tmp_path / "dynamic.pt", build_model(ModelConfig(n_actions=7, hidden_size=8)),
                           ModelConfig(n_actions=7, hidden_size=8), extra)
    env = social_party_v0.parallel_env(scenario="static")
    with pytest.raises(ValueError, match=r"A=7 actions.*static scenario with A=6"):
        MGpiPolicy.from_checkpoint(path, env=env)
    code = main(["rollout", "--checkpoint", str(path), "--scenario", "static", "--episodes", "1",
                 "--steps", "5", "--no-progress"])
    assert code == 2
    assert "imitated the dynamic scenario, not static" in capsys.readouterr().err  # before any rollout


def test_run_tiny_writes_the_report(tmp_path: Path) -> None:
    out = tmp_path / "quick"
    assert main(["run", "--tiny", "--out", str(out), "--no-progress"]) == 0
    report = (out / "report.md").read_text()
    payload = json.loads((out / "report.json").read_text())
    assert "# MGpi quick start report" in report and "rollout.gif" in report
    for name in ("kpm_map.png", "rollout.gif", "confusion.png"):
        assert (out / name).is_file()
    assert set(payload["baselines"]) >= {"sso", "eqpool"}
    for name in ("expert", "bc", "dagger"):
        row = payload["closed_loop"][name]
        for key in ("one_talker_fraction", "several_talkers_fraction", "no_talker_fraction", "action_frequency_tv"):
            assert 0.0 <= row[key] <= 1.0, (name, key)
    assert len(payload["dagger"]["rounds"]) == 2  # BC and one DAgger round
    assert "| statistic | expert | BC | DAgger |" in report
    sizes = payload["closed_loop"]["expert"]["one_talker_fraction_by_group_size"]
    assert sizes and all(f"| one-talker fraction, groups of {size} |" in report for size in sizes)
    assert 0.0 <= payload["groups"]["kpm_gate"]["f1_t1"] <= 1.0
    # groups and the KPM map use the final policy's gate (DAgger's last round), not BC's
    final = payload["dagger"]["checkpoint"]
    assert final != payload["mgpi"]["checkpoint"]
    assert json.loads((out / "kpm_gate.json").read_text())["metadata"]["checkpoint"] == final
    # a second run reuses every finished step
    assert main(["run", "--tiny", "--out", str(out), "--no-progress"]) == 0
    assert json.loads((out / "report.json").read_text())["mgpi"] == payload["mgpi"]
    # a copied job folder reuses its own steps and names its own files, not the original's
    import shutil

    copy = tmp_path / "copied"
    shutil.copytree(out, copy)
    shutil.rmtree(out)
    assert main(["run", "--tiny", "--out", str(copy), "--no-progress"]) == 0
    moved = (copy / "report.json").read_text()
    assert str(out) not in moved and json.loads(moved)["closed_loop"] == payload["closed_loop"]
    assert Path(json.loads(moved)["dagger"]["checkpoint"]).is_file()


def test_run_with_other_rollout_options_rolls_out_again_and_nothing_else(tmp_path: Path,
                                                                        capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "quick"
    assert main(["run", "--tiny", "--out", str(out), "--no-progress"]) == 0
    first = json.loads((out / "report.json").read_text())
    capsys.readouterr()
    # by default one episode per held-out layout, each of them once
    assert first["closed_loop"]["episodes"] == len(first["mgpi"]["test_layouts"]) == 2
    assert sorted(first["closed_loop"]["layouts"]) == first["mgpi"]["test_layouts"]
    assert main(["run", "--tiny", "--out", str(out), "--no-progress", "--rollout-episodes", "1"]) == 0
    printed = capsys.readouterr().out
    from mgpi_agent.quickstart import _STEP_LABELS

    for step in ("demos", "train_early", "train", "baselines", "dagger", "kpm_map", "groups"):
        assert f"] {_STEP_LABELS.get(step, step)}: done before, reused" in printed, step
    assert "] rollout: done before" not in printed
    second = json.loads((out / "report.json").read_text())
    assert second["closed_loop"]["episodes"] == 1
    assert second["dagger"] == first["dagger"] and second["mgpi"] == first["mgpi"]
    # another training option: the job names the step and the options that moved, not only the
    # run folder's own refusal, and the folder stays as it was for its own options
    capsys.readouterr()
    assert main(["run", "--tiny", "--out", str(out), "--no-progress", "--rollout-episodes", "1", "--lr", "0.002"]) == 2
    error = capsys.readouterr().err
    assert f"{out} holds the step 'train_early' made with other options" in error
    assert "train.learning_rate: 0.005 there, 0.002 now" in error and "Traceback" not in error
    assert main(["run", "--tiny", "--out", str(out), "--no-progress", "--rollout-episodes", "1"]) == 0
    assert json.loads((out / "report.json").read_text())["closed_loop"] == second["closed_loop"]
    # more DAgger rounds continue DAgger and rerun what follows it, never the training before it
    more_rounds = ["run", "--tiny", "--out", str(out), "--no-progress", "--rollout-episodes", "1", "--dagger-rounds", "2"]
    capsys.readouterr()
    assert main(more_rounds) == 0
    printed = capsys.readouterr().out
    for step in ("demos", "train_early", "train", "baselines"):
        assert f"] {_STEP_LABELS.get(step, step)}: done before, reused" in printed, step
    assert "] dagger ..." in printed
    third = json.loads((out / "report.json").read_text())
    assert third["mgpi"] == first["mgpi"] and len(third["dagger"]["rounds"]) == 3
    # the rounds before are reused, and, as in a run of two rounds, only the last is tested
    assert [r["checkpoint"] for r in third["dagger"]["rounds"][:2]] == [r["checkpoint"] for r in first["dagger"]["rounds"]]
    assert first["dagger"]["rounds"][1]["test"] is not None and third["dagger"]["rounds"][1]["test"] is None
    # a figure that went missing is drawn again, by its step alone
    (out / "kpm_map.png").unlink()
    assert main(more_rounds) == 0
    printed = capsys.readouterr().out
    assert f"kpm_map: done before, but {out / 'kpm_map.png'} is missing" in printed and "] dagger: done before" in printed
    assert (out / "kpm_map.png").is_file()
    # the groups' gate file and a baseline's checkpoint are watched too; an emptied checkpoint is trained again
    (out / "kpm_gate.json").unlink()
    (out / "runs" / "sso" / "checkpoint.pt").write_bytes(b"")
    assert main(more_rounds) == 0
    printed = capsys.readouterr().out
    assert "groups: done before, but" in printed and "baselines: done before, but" in printed
    assert "] dagger: done before" in printed and "rollout: done before" in printed
    assert json.loads((out / "report.json").read_text())["baselines"] == third["baselines"]
    # more MGpi epochs make DAgger another run: the job says which folder to remove
    assert main(["run", "--tiny", "--out", str(out), "--no-progress", "--dagger-rounds", "2", "--epochs", "2"]) == 2
    assert f"or remove {out}/dagger to run DAgger again with these options" in capsys.readouterr().err


def test_run_with_a_decaying_step_size_trains_the_early_mgpi_apart(tmp_path: Path) -> None:
    # a cosine run's epochs define it: the 1-epoch MGpi cannot be continued to 2 epochs
    out = tmp_path / "cosine"
    assert main(["run", "--tiny", "--epochs", "2", "--lr-schedule", "cosine", "--out", str(out),
                 "--no-progress"]) == 0
    assert (out / "runs" / "mgpi-epochs-1" / "checkpoint.pt").is_file()
    assert len(json.loads((out / "report.json").read_text())["mgpi"]["epoch_log"]) == 2


def test_a_rerun_step_names_moved_options_only_for_a_folder_refusal(tmp_path: Path) -> None:
    from dataclasses import replace

    from mgpi_agent.errors import OtherRunError
    from mgpi_agent.quickstart import QuickstartConfig, _Steps

    config = QuickstartConfig()
    assert _Steps(tmp_path, config).run(1, "demos", lambda: {"done": 1}) == {"done": 1}
    moved = _Steps(tmp_path, replace(config, steps=config.steps + 1))

    def refuses() -> dict:
        raise OtherRunError("the folder holds another run")

    def breaks() -> dict:
        raise ValueError("a bad value, nothing to do with the folder")

    with pytest.raises(OtherRunError, match=r"made with other options \(steps: "):
        moved.run(1, "demos", refuses)
    with pytest.raises(ValueError, match="^a bad value, nothing to do with the folder$"):
        moved.run(1, "demos", breaks)


@pytest.mark.parametrize("extra, message", [
    (["--greedy"], "--greedy: not read with --policy (a table)"),
    (["--video", "v.gif", "--fps", "5"], "--video, --fps: not read with --policy (a table); leave them out"),
    (["--layout-indices", "0,1,2", "--episodes", "2"], "--layout-indices gives 3 layouts but --episodes 2"),
    (["--json", "FILE/x.json"], "is a file, not a folder"),
    (["--scenario", "dynamic"], "policies of another scenario than the table's 'dynamic' (--policy bc: static)"),
    (["--steps", "20000000"], "--steps must be <= 100,000"),
])
def test_rollout_table_refuses_options_it_would_ignore(tiny_checkpoint: Path, tmp_path: Path, capsys, extra,
                                                       message) -> None:
    """Before any rollout: an option of the other mode, layouts that --episodes would cut, a
    seed given twice, an output path under a file."""
    (tmp_path / "FILE").write_text("a file")
    extra = [e.replace("FILE", str(tmp_path / "FILE")) for e in extra]
    steps = [] if "--steps" in extra else ["--steps", "5"]
    assert main(["rollout", "--policy", f"bc={tiny_checkpoint}", *steps, "--no-progress", *extra]) == 2
    assert message in capsys.readouterr().err


def test_rollout_refuses_a_seed_given_twice(tiny_checkpoint: Path, capsys) -> None:
    """The std over seeds would count it twice: refused when the options are read, as the grids' axes."""
    with pytest.raises(SystemExit):
        main(["rollout", "--policy", f"bc={tiny_checkpoint}", "--steps", "5", "--seeds", "0,0"])
    assert "argument --seeds: 0 given more than once in '0,0'" in capsys.readouterr().err


@pytest.mark.parametrize("extra, message", [
    (["--seeds", "0,1"], "--seeds: not read with --checkpoint (one policy)"),
    (["--figure", "f.png"], "--figure: not read with --checkpoint"),
    (["--video", "v.gif", "--fps", "0"], "--fps must be >= 1, got 0"),
    (["--video", "FILE/v.gif"], "is a file, not a folder"),
])
def test_rollout_of_one_checkpoint_refuses_options_it_would_ignore(tiny_checkpoint: Path, tmp_path: Path, capsys,
                                                                  extra, message) -> None:
    (tmp_path / "FILE").write_text("a file")
    extra = [e.replace("FILE", str(tmp_path / "FILE")) for e in extra]
    assert main(["rollout", "--checkpoint", str(tiny_checkpoint), "--steps", "5", "--no-progress", *extra]) == 2
    assert message in capsys.readouterr().err


def test_rollout_layout_indices_set_the_episodes(tiny_checkpoint: Path, tmp_path: Path) -> None:
    out = tmp_path / "r.json"
    assert main(["rollout", "--checkpoint", str(tiny_checkpoint), "--steps", "5", "--no-progress",
                 "--layout-indices", "0,7,9", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["learned"]["layouts"] == [0, 7, 9]


def test_the_report_labels_mgpi_by_the_epochs_it_had_and_a_job_without_dagger(tmp_path: Path) -> None:
    out = tmp_path / "nodagger"
    assert main(["run", "--tiny", "--dagger-rounds", "0", "--epochs", "1", "--baseline-epochs", "2", "--out", str(out),
                 "--no-progress"]) == 0
    report = (out / "report.md").read_text()
    assert report.count("| MGpi | 1 |") == 2 and "| MGpi | 2 |" not in report  # part 1 is min(2, 1) epochs
    assert "no DAgger round ran (--dagger-rounds 0): the DAgger column is BC again" in report


def test_a_second_job_in_a_folder_in_use_is_refused(tmp_path: Path, capsys) -> None:
    import filelock

    from mgpi_agent.quickstart import JOB_LOCK

    out = tmp_path / "busy"
    out.mkdir()
    held = filelock.FileLock(out / JOB_LOCK)
    with held:  # another `mgpi run` in the same folder
        assert main(["run", "--tiny", "--out", str(out), "--no-progress"]) == 2
    assert f"another `mgpi run` is writing into {out}" in capsys.readouterr().err
    assert not (out / "steps").exists()


def test_a_policy_of_bad_threads_or_device_is_refused_when_built(tiny_checkpoint: Path) -> None:
    from mgpi_agent.devices import DeviceError

    with pytest.raises(ValueError, match="num_threads must be None or an integer >= 1, got 0"):
        MGpiPolicy.from_checkpoint(tiny_checkpoint, num_threads=0)
    with pytest.raises(DeviceError, match="'cdua' is not a torch device name"):
        MGpiPolicy.from_checkpoint(tiny_checkpoint, device="cdua")


def test_rollout_writes_its_json_before_it_prints(tiny_checkpoint: Path, tmp_path: Path, monkeypatch) -> None:
    """``mgpi rollout ... | head`` closes stdout early: the --json file must be written by then,
    with one policy and with a table."""
    import builtins

    printed, expected = builtins.print, []

    def closed_pipe(*args: object, **kwargs: object) -> None:
        if kwargs.get("file") is None:
            assert expected[-1].is_file(), "printed before the --json file was written"
        printed(*args, **kwargs)

    monkeypatch.setattr(builtins, "print", closed_pipe)
    for mode in (["--checkpoint", str(tiny_checkpoint)], ["--policy", f"bc={tiny_checkpoint}"]):
        expected.append(tmp_path / f"{len(expected)}.json")
        assert main(["rollout", *mode, "--steps", "5", "--episodes", "1", "--no-progress",
                     "--json", str(expected[-1])]) == 0


def test_more_baseline_epochs_rerun_the_training_steps_but_not_dagger(tmp_path: Path, capsys) -> None:
    """Part 1's epochs are in the training steps' keys, not in DAgger's (its rounds start from
    MGpi's BC policy, which they do not change); part 1 then trains apart, as the shared
    run is past its epochs, and reports what a fresh job reports."""
    out, fresh = tmp_path / "job", tmp_path / "fresh"
    assert main(["run", "--tiny", "--epochs", "3", "--out", str(out), "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["run", "--tiny", "--epochs", "3", "--baseline-epochs", "2", "--out", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "train, part 1 (MGpi after --baseline-epochs, as the baselines) ..." in printed
    for step in ("dagger", "rollout", "kpm_map", "groups"):
        assert f"] {step}: done before, reused" in printed, step
    assert (out / "runs" / "mgpi-epochs-2" / "checkpoint.pt").is_file()
    assert main(["run", "--tiny", "--epochs", "3", "--baseline-epochs", "2", "--out", str(fresh), "--no-progress"]) == 0
    early = [json.loads((folder / "report.json").read_text())["mgpi"]["test_at_baseline_epochs"] for folder in (out, fresh)]
    assert early[0] == early[1]


def test_run_refuses_tiny_with_another_preset(capsys) -> None:
    assert main(["run", "--tiny", "--preset", "small", "--out", "never-made"]) == 2
    assert "--tiny is --preset tiny: give it or --preset small, not both" in capsys.readouterr().err
    assert not Path("never-made").exists()


def test_a_job_with_a_pretrained_gate_records_its_scenes_and_dagger_visits_them(tmp_path: Path) -> None:
    """--gate-pretraining-layouts: the job records the gate's scenes (none of its own layouts reach
    the gate), MGpi's gate is pretrained and frozen through DAgger, whose round visits those scenes."""
    out = tmp_path / "gated"
    assert main(["run", "--tiny", "--out", str(out), "--no-progress", "--gate-pretraining-layouts", "8",
                 "--gate-pretraining-updates", "10", "--context-gate-steps", "3", "--dagger-visits-gate-layouts"]) == 0
    payload = json.loads((out / "report.json").read_text())
    scenes = load_demonstrations(out / "gate_demos")
    assert payload["demos"]["gate_pretraining"]["folder"] == str(out / "gate_demos") and len(scenes) == 8
    own = {index for index in payload["mgpi"]["train_layouts"] + payload["mgpi"]["test_layouts"]}
    visited = {e.layout_index for e in load_demonstrations(out / "dagger" / "round_01" / "data").episodes}
    assert visited and visited <= {e.layout_index for e in scenes.episodes} - own
    bc, final = (load_checkpoint(path)[0].state_dict() for path in (payload["mgpi"]["checkpoint"],
                                                                      payload["dagger"]["checkpoint"]))
    assert all(torch.equal(bc[name], final[name]) for name in bc if "gate" in name)  # frozen
    assert not torch.equal(bc["policy.0.weight"], final["policy.0.weight"])
    assert load_checkpoint(payload["dagger"]["checkpoint"])[1].context_gate_steps == 3
