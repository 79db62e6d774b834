"""One way through the learner: the recorder, the run's spec and identity, folder checks, atomic files."""

from __future__ import annotations

import dataclasses
import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mgpi_agent import _cli
from mgpi_agent.config import PAPER, TrainConfig
from mgpi_agent.demonstrations import (
    DemoConfig,
    _episode_metadata,
    _write_npz,
    folder_lock,
    load_demonstrations,
    plan_episodes,
    simulate,
)
from mgpi_agent.experiments import evaluate_checkpoint
from mgpi_agent.policy import MGpiPolicy
from mgpi_agent.run import load_run
from mgpi_agent.train import RESULT_NAME, train
from social_party_env import social_party_v0
from social_party_env._io import FILE_MODE, atomic_write, write_text

DEMOS = DemoConfig(layouts=(("procedural", 3),), scenarios=("static", "dynamic"), steps=25, seed=5)


def tiny(**changes) -> TrainConfig:
    values = {"n_neighbours": 2, "history": 4, "hidden_size": 8, "batch_size": 256, "epochs": 2,
              "samples_per_epoch": 256, "device": "cpu", "progress": False}
    return TrainConfig(**{**values, **changes})


@pytest.fixture(scope="module")
def demos(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulate(DEMOS, tmp_path_factory.mktemp("demos"), progress=False)


def env_loop_arrays(item: dict, steps: int) -> dict[str, np.ndarray]:
    """An episode recorded the way demonstrations were before the recorder: the env's step loop."""
    env = social_party_v0.parallel_env(scenario=item["scenario"], layouts=item["layout_source"],
                                       n_neighbours=1, history=1, max_cycles=steps, reward="none")
    _, infos = env.reset(seed=item["seed"], options={"layout": item["layout_index"]})
    n = env.people.n_agents
    arrays = {"positions": np.empty((steps + 1, n, 2), np.float32), "gazes": np.empty((steps + 1, n, 2), np.float32),
              "actions": np.empty((steps + 1, n), np.int8), "group_ids": np.empty((steps + 1, n), np.int16),
              "expert_probs": np.empty((steps, n, env.n_actions), np.float32)}

    def record(t: int) -> None:
        arrays["positions"][t], arrays["gazes"][t] = env.people.positions, env.people.gazes
        arrays["actions"][t], arrays["group_ids"][t] = env.people.actions, env.people.group_ids

    record(0)
    for t in range(steps):
        arrays["expert_probs"][t] = env.expert_action_probs()
        _, _, _, _, infos = env.step({a: infos[a]["expert_action"] for a in env.agents})
        record(t + 1)
    return arrays


def test_demonstrations_are_byte_identical_to_the_env_step_loop(demos: Path, tmp_path: Path) -> None:
    # simulate() steps each scenario's three episodes as one batch of parties
    for item in plan_episodes(DEMOS):
        reference = tmp_path / item["file"]
        _write_npz(reference, {**env_loop_arrays(item, DEMOS.steps), **_episode_metadata(item, 7 - (item["scenario"] == "static"))})
        assert (demos / item["file"]).read_bytes() == reference.read_bytes(), item["file"]


def test_truncated_empty_and_foreign_episodes_are_simulated_again(demos: Path, tmp_path: Path) -> None:
    folder = simulate(DEMOS, tmp_path / "again", progress=False)
    files = sorted(folder.glob("*.npz"))
    files[3].write_bytes(files[4].read_bytes())  # another episode under this name
    with pytest.raises(ValueError, match=rf"{files[3].name} is not the episode the manifest plans"):
        load_demonstrations(folder)
    files[0].write_bytes(files[0].read_bytes()[:100])  # truncated
    files[1].write_bytes(b"")  # 0 bytes
    with pytest.raises(ValueError, match=rf"{files[0].name} is not a readable demonstration episode"):
        load_demonstrations(folder)
    simulate(DEMOS, folder, progress=False)
    for path in files:
        assert path.read_bytes() == (demos / path.name).read_bytes(), path.name


def test_manifest_deleted_and_other_options_do_not_keep_old_episodes(tmp_path: Path) -> None:
    folder = simulate(DEMOS, tmp_path / "demos", progress=False)
    (folder / "manifest.json").unlink()
    other = dataclasses.replace(DEMOS, seed=6)
    simulate(other, folder, progress=False)
    fresh = simulate(other, tmp_path / "fresh", progress=False)
    for path in sorted(fresh.glob("*.npz")):
        assert (folder / path.name).read_bytes() == path.read_bytes(), path.name
    assert {e.seed for e in load_demonstrations(folder)} == {item["seed"] for item in plan_episodes(other)}


def test_a_second_simulation_into_a_locked_folder_is_refused(tmp_path: Path) -> None:
    folder = tmp_path / "demos"
    folder.mkdir()
    with folder_lock(folder):
        code = ("import sys; from mgpi_agent.demonstrations import simulate, DemoConfig\n"
                f"simulate(DemoConfig(layouts=(('procedural', 1),), steps=5), {str(folder)!r}, progress=False)")
        done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                              env={**os.environ, "PYTHONPATH": str(Path(__file__).parents[1])})
    assert done.returncode != 0 and "another `mgpi simulate` is writing into" in done.stderr
    assert not list(folder.glob("*.npz"))


def test_checkpoint_carries_the_spec_and_every_reader_uses_it(demos: Path, tmp_path: Path) -> None:
    result = train(tiny(scenario="dynamic", n_neighbours=3, history=5, out_dir=str(tmp_path / "run")), demos, fold=0)
    run = load_run(result.checkpoint)
    assert (run.n_neighbours, run.history, run.spec.observation.n_actions) == (3, 5, 7)
    assert (run.spec.scenario, run.spec.rules) == ("dynamic", "paper")
    assert run.identity["fold"] == 0 and run.identity["demonstrations"] == result.identity["demonstrations"]
    policy = MGpiPolicy.from_checkpoint(result.checkpoint)
    assert (policy.layout.n_neighbours, policy.layout.history, policy.scenario) == (3, 5, "dynamic")
    metrics = evaluate_checkpoint(result.checkpoint, demos, fold=0)
    assert (metrics["n_neighbours"], metrics["history"], metrics["scenario"]) == (3, 5, "dynamic")
    assert metrics["map"] == pytest.approx(result.test_metrics["map"])
    with pytest.raises(ValueError, match=r"n_neighbours \(J\) must be an integer in \[1, 64\]"):
        evaluate_checkpoint(result.checkpoint, demos, n_neighbours=65)


def test_resuming_another_run_is_refused_naming_the_option(demos: Path, tmp_path: Path) -> None:
    out = str(tmp_path / "run")
    train(tiny(out_dir=out), demos, fold=0)
    with pytest.raises(ValueError, match=r"fold \(--fold\): 0 there, 1 now"):
        train(tiny(out_dir=out, epochs=3), demos, fold=1)
    with pytest.raises(ValueError, match=r"demonstrations \(--demos\)"):
        other = simulate(dataclasses.replace(DEMOS, seed=9), tmp_path / "other", progress=False)
        train(tiny(out_dir=out, epochs=3), other, fold=0)
    with pytest.raises(ValueError, match=r"learning_rate \(--lr\)"):
        train(tiny(out_dir=out, epochs=3, learning_rate=0.5), demos, fold=0)


def test_fewer_epochs_than_a_finished_run_leaves_its_result(demos: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    train(tiny(out_dir=str(out), epochs=2), demos, fold=0)
    before = (out / RESULT_NAME).read_bytes()
    with pytest.raises(ValueError, match="trained for 2 epochs; --epochs 1 is fewer"):
        train(tiny(out_dir=str(out), epochs=1), demos, fold=0)
    assert (out / RESULT_NAME).read_bytes() == before
    assert len(json.loads(before)["epoch_log"]) == 2


def test_atomic_write_permissions_failure_and_stale_temporaries(tmp_path: Path) -> None:
    path = write_text(tmp_path / "a.txt", "one")
    assert stat.S_IMODE(path.stat().st_mode) == FILE_MODE
    with pytest.raises(RuntimeError), atomic_write(path, "w") as handle:
        handle.write("half")
        raise RuntimeError
    assert path.read_text() == "one" and sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    stale = tmp_path / f".a.txt.{dead.stdout.strip()}.abc123.tmp"  # left by a killed run
    stale.write_text("x")
    write_text(path, "two")
    assert not stale.exists() and path.read_text() == "two"


def test_help_and_docs_come_from_the_same_declarations() -> None:
    table = _cli.options_markdown(TrainConfig, PAPER)
    assert table in Path(__file__).parents[1].joinpath("docs", "learner.md").read_text()
    assert "`-J`, `--neighbours` | `12` | J, neighbour slots per observation" in table
