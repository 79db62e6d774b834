"""The KPM gate pretrained as a same-group classifier of simulated scenes, then frozen
(``TrainConfig.gate_pretraining``, ``--gate-pretraining-layouts``)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from mgpi_agent.data import WindowDataset, episode_layouts
from mgpi_agent.demonstrations import DemoConfig, load_demonstrations, simulate
from mgpi_agent.gate_pretraining import (
    freeze_gate,
    gate_parameters,
    gate_pretraining_set,
    pair_losses,
    pretrain_gate,
)
from mgpi_agent.models import load_checkpoint
from mgpi_agent.quickstart import QuickstartConfig
from mgpi_agent.train import TrainConfig, epochs_done, final_weights, seeded_model, train

RUN = DemoConfig(layouts=(("procedural", 4),), scenarios=("static",), steps=30, seed=3)
#: The gate's scenes: twelve layouts evenly spaced, two of which (0 and 9999) are also RUN's.
SCENES = DemoConfig(layouts=(("procedural", 12),), scenarios=("static",), steps=25, seed=4)


class Killed(Exception):
    pass


@pytest.fixture(scope="module")
def folders(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("gate")
    return simulate(RUN, root / "run", progress=False), simulate(SCENES, root / "scenes", progress=False)


def config_of(scenes: Path, **changes: object) -> TrainConfig:
    values: dict[str, object] = dict(n_neighbours=3, history=4, hidden_size=8, batch_size=256, epochs=2,
                                     samples_per_epoch=512, learning_rate=3e-3, progress=False,
                                     gate_pretraining=str(scenes), gate_pretraining_updates=40, context_gate_steps=3)
    values.update(changes)
    return TrainConfig(**values)  # type: ignore[arg-type]


def test_the_gates_scenes_leave_out_the_runs_own_layouts(folders: tuple[Path, Path]) -> None:
    run, scenes = folders
    run_set = load_demonstrations(run)
    kept = gate_pretraining_set(config_of(scenes), run_set)
    every = load_demonstrations(scenes)
    own = episode_layouts(run_set.episodes)
    assert own & episode_layouts(every.episodes)  # the two folders share layouts ...
    assert not own & episode_layouts(kept.episodes)  # ... which the gate never sees
    assert len(kept) == len(every) - len(own & episode_layouts(every.episodes))
    with pytest.raises(ValueError, match="none of its 4 static episodes is on a layout other than the run's own"):
        gate_pretraining_set(config_of(run), run_set)


def test_pretraining_teaches_the_gate_alone_the_groups(folders: tuple[Path, Path]) -> None:
    _, scenes = folders
    config = config_of(scenes)
    dataset = WindowDataset(load_demonstrations(scenes), config.n_neighbours, config.history)
    model = seeded_model(dataset_model_config(config, dataset), seed=0)
    before = {name: p.detach().clone() for name, p in model.named_parameters()}
    batch = next(dataset.window_batches(4096, generator=torch.Generator().manual_seed(0)))

    def loss() -> float:
        with torch.no_grad():
            return float(pair_losses(model(batch.observation, neighbour_index=batch.neighbour_index,
                                           with_gate_logits=True)[1], batch).mean())

    initial = loss()
    result = pretrain_gate(model, dataset, updates=150, seed=0)
    assert loss() < 0.7 * initial and result["accuracy"] > 0.8
    gate = {id(p) for p in gate_parameters(model)}
    assert {name.split(".")[0] for name, p in model.named_parameters() if id(p) in gate} == {"gate", "context_gate"}
    for name, p in model.named_parameters():  # the gate alone trained
        assert id(p) in gate or torch.equal(p, before[name]), name
    freeze_gate(model)
    assert [name for name, p in model.named_parameters() if not p.requires_grad] == [
        name for name, p in model.named_parameters() if id(p) in gate]
    assert any(not torch.equal(p, before[name]) for name, p in model.named_parameters() if id(p) in gate)


def dataset_model_config(config: TrainConfig, dataset: WindowDataset):
    from mgpi_agent.train import model_config_of

    return model_config_of(config, dataset.n_actions)


def test_the_pretrained_gate_stays_frozen_through_training_and_a_resumed_run_is_the_same_run(
        folders: tuple[Path, Path], tmp_path: Path) -> None:
    run, scenes = folders
    config = config_of(scenes, out_dir=str(tmp_path / "whole"))
    whole = train(config, run, fold=0)
    # the gate is what the pretraining alone makes
    dataset = WindowDataset(gate_pretraining_set(config, load_demonstrations(run)), 3, 4)
    alone = seeded_model(dataset_model_config(config, dataset), seed=config.seed)
    pretrain_gate(alone, dataset, config.gate_pretraining_updates, config.seed)
    weights = final_weights(whole)
    for name, p in alone.named_parameters():
        if "gate" in name:
            np.testing.assert_array_equal(weights[name], p.detach().numpy(), err_msg=name)
        else:  # behaviour cloning trained the rest
            assert not np.array_equal(weights[name], p.detach().numpy()), name

    def kill(row: dict[str, float]) -> None:
        if row["epoch"] == 1:
            raise Killed

    killed = dataclasses.replace(config, out_dir=str(tmp_path / "killed"))
    with pytest.raises(Killed):
        train(killed, run, fold=0, on_epoch_end=kill)
    assert epochs_done(killed, load_demonstrations(run), 0) == 1  # the job's check of a folder: the same run
    resumed = final_weights(train(killed, run, fold=0))
    for name in weights:
        np.testing.assert_array_equal(resumed[name], weights[name], err_msg=name)
    # a warm start (a DAgger round) keeps the gate as it is, frozen
    warm = train(dataclasses.replace(config, out_dir=str(tmp_path / "warm"), epochs=1), run, fold=0,
                 warm_start=tmp_path / "whole" / "checkpoint.pt")
    warm_weights = final_weights(warm)
    for name in weights:
        if "gate" in name:
            np.testing.assert_array_equal(warm_weights[name], weights[name], err_msg=name)
    # with the supervision the gate goes on learning the groups, on the run's own states
    supervised = final_weights(train(dataclasses.replace(config, out_dir=None, gate_supervision=1.0), run, fold=0))
    assert not np.array_equal(supervised["gate.0.weight"], weights["gate.0.weight"])
    # other scenes are another run
    other = simulate(dataclasses.replace(RUN, seed=9, layouts=(("procedural", 5),)), tmp_path / "other", progress=False)
    with pytest.raises(ValueError, match="gate_pretraining"):
        train(dataclasses.replace(config, gate_pretraining=str(other)), run, fold=0)
    assert load_checkpoint(tmp_path / "whole" / "checkpoint.pt")[1].context_gate_steps == 3


def test_gate_options_are_refused_where_they_cannot_apply(folders: tuple[Path, Path]) -> None:
    _, scenes = folders
    with pytest.raises(ValueError, match="--context-gate-steps must be an int from 0 .off. to H=4, got 5"):
        TrainConfig(history=4, context_gate_steps=5)
    with pytest.raises(ValueError, match="--gate-pretraining changes the KPM gate, and sso has no KPM gate"):
        TrainConfig(architecture="sso", gate_pretraining=str(scenes))
    with pytest.raises(ValueError, match="--context-gate-actions needs a context gate: give --context-gate-steps"):
        TrainConfig(context_gate_actions=True)
    with pytest.raises(ValueError, match="--gate-pretraining-updates must be a positive int"):
        TrainConfig(gate_pretraining_updates=0)
    config = TrainConfig(context_gate_steps=5, context_gate_actions=True, gate_pretraining=str(scenes))
    assert config.for_architecture("eqpool").context_gate_steps == 0
    assert not config.for_architecture("eqpool").context_gate_actions
    assert config.for_architecture("eqpool").gate_pretraining is None
    assert config.for_architecture("nso") == dataclasses.replace(config, architecture="nso")
    with pytest.raises(ValueError, match="either --gate-pretraining-layouts .* or --gate-pretraining DEMOS"):
        QuickstartConfig(gate_pretraining_layouts=8, train=dataclasses.replace(QuickstartConfig().train,
                                                                               gate_pretraining=str(scenes)))
    with pytest.raises(ValueError, match="--dagger-visits-gate-layouts needs .* --gate-pretraining-layouts N"):
        QuickstartConfig(dagger_visits_gate_layouts=True)
    with pytest.raises(ValueError, match="--gate-pretraining-layouts must be >= 0"):
        QuickstartConfig(gate_pretraining_layouts=-1)


def test_a_gate_that_learns_the_groups_only_gets_no_gradient_from_the_imitation(folders: tuple[Path, Path]) -> None:
    from mgpi_agent.train import _objective, model_config_of

    run, _ = folders
    dataset = WindowDataset(load_demonstrations(run), 3, 4)
    batch = next(dataset.window_batches(512, generator=torch.Generator().manual_seed(0)))
    grads = {}
    for supervision, groups_only in ((0.0, False), (1.0, False), (1.0, True)):
        config = TrainConfig(n_neighbours=3, history=4, hidden_size=8, context_gate_steps=2,
                             gate_supervision=supervision, gate_learns_groups_only=groups_only)
        model = seeded_model(model_config_of(config, dataset.n_actions), seed=0)
        model.pooling_trains_gate = not groups_only
        _objective(model, batch, config, None, "mean")[1].backward()
        grads[supervision, groups_only] = {name: p.grad.clone() for name, p in model.named_parameters()}
    plain, supervised, only = grads[0.0, False], grads[1.0, False], grads[1.0, True]
    for name in plain:
        if name.startswith(("gate.", "context_gate.")):  # the supervision's gradient alone
            torch.testing.assert_close(only[name], supervised[name] - plain[name], rtol=1e-4, atol=1e-6)
        else:  # the rest learns as before
            torch.testing.assert_close(only[name], supervised[name], rtol=0, atol=0)
    assert any(float(plain[name].abs().max()) > 0 for name in plain if name.startswith("gate."))
    with pytest.raises(ValueError, match="--gate-learns-groups-only leaves the gate nothing to learn from"):
        TrainConfig(gate_learns_groups_only=True)


def test_the_context_scope_pretrains_the_context_term_alone_and_leaves_the_pairwise_gate_to_imitation(
        folders: tuple[Path, Path], tmp_path: Path) -> None:
    run, scenes = folders
    config = config_of(scenes, gate_pretraining_scope="context")
    dataset = WindowDataset(gate_pretraining_set(config, load_demonstrations(run)), 3, 4)
    alone = seeded_model(dataset_model_config(config, dataset), seed=config.seed)
    initial = {name: p.detach().clone() for name, p in alone.named_parameters()}
    pretrain_gate(alone, dataset, config.gate_pretraining_updates, config.seed, scope="context")
    for name, p in alone.named_parameters():  # the context term alone trained
        assert name.startswith("context_gate.") or torch.equal(p, initial[name]), name
    weights = final_weights(train(config, run, fold=0))
    for name, p in alone.named_parameters():
        if name.startswith("context_gate."):  # frozen from its pretraining on
            np.testing.assert_array_equal(weights[name], p.detach().numpy(), err_msg=name)
        elif name.startswith("gate."):  # the paper's gate, learned by imitation
            assert not np.array_equal(weights[name], initial[name].numpy()), name
    with pytest.raises(ValueError, match="--gate-pretraining-scope context pretrains the context term"):
        config_of(scenes, gate_pretraining_scope="context", context_gate_steps=0)
    with pytest.raises(ValueError, match="--gate-pretraining-scope must be gate or context"):
        config_of(scenes, gate_pretraining_scope="pairwise")
    assert TrainConfig(context_gate_steps=3, gate_pretraining_scope="context").for_architecture(
        "sso").gate_pretraining_scope == "gate"
