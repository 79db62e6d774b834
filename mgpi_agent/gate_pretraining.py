"""The KPM gate learned first as a same-group classifier of simulated scenes
(``TrainConfig.gate_pretraining``).

The paper's gate learns whom to attend to from imitation alone, and on a main job's eight
training layouts it learns it poorly: in closed loop the policy does not know who is in its
group, and behaviour cloning with the simulator's groups in place of the gate keeps one talker
per group nearly as the expert does ([closed loop](../docs/closed_loop.md), "What the policy
does not know"). Here the gate's parameters (the pairwise term and, where the model has them,
the history and context terms) are trained on their own, before behaviour cloning, with the
logistic loss of each (agent, neighbour) gate value against whether the simulator has the two
in one group, on windows of a separate demonstration set of many layouts; then they are
frozen, so that the policy learns to use a gate it cannot unlearn. The groups are the
simulator's: no real recording, and none of the run's own layouts, is used.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import torch
import torch.nn.functional as F
from torch import nn
from tqdm.auto import tqdm

from mgpi_agent.config import TrainConfig
from mgpi_agent.data import Batch, WindowDataset, episode_layouts
from mgpi_agent.demonstrations import DemoSet, load_demonstrations

#: Adam's step size of the pretraining.
PRETRAINING_LEARNING_RATE = 2e-3
#: Samples (agents) per pretraining batch, about: whole windows of the demonstrations.
PRETRAINING_BATCH_SAMPLES = 256
#: Names of the modules that make the KPM gate's value (those the model has are trained and frozen).
GATE_MODULES = ("gate", "history_gate", "context_gate")


def gate_pretraining_set(config: TrainConfig, run_demos: DemoSet) -> DemoSet | None:
    """The episodes of ``config.gate_pretraining`` the gate learns from: those of the run's
    scenario on none of the run's own layouts (``None`` when unset)."""
    if config.gate_pretraining is None:
        return None
    every = load_demonstrations(config.gate_pretraining, scenario=config.scenario)
    own = episode_layouts(run_demos.episodes)
    kept = tuple(e for e in every.episodes if (e.layout_source, e.layout_index) not in own)
    if not kept:
        raise ValueError(f"--gate-pretraining {config.gate_pretraining}: none of its {len(every)} {config.scenario} "
                         "episodes is on a layout other than the run's own: record other layouts for it")
    return dataclasses.replace(every, episodes=kept)


#: What ``TrainConfig.gate_pretraining_scope`` may name: the modules each pretrains and freezes.
PRETRAINING_SCOPES = {"gate": GATE_MODULES, "context": ("context_gate",)}


def gate_parameters(model: nn.Module, scope: str = "gate") -> list[nn.Parameter]:
    """Every parameter of the model's KPM gate terms in ``scope`` (``ValueError`` for a model
    without the gate, or without a context term for scope ``"context"``)."""
    if getattr(model, "gate", None) is None:
        raise ValueError(f"gate pretraining needs a KPM-gated architecture, not {model.config.architecture!r}")
    modules = [getattr(model, name, None) for name in PRETRAINING_SCOPES[scope]]
    if not any(module is not None for module in modules):
        raise ValueError(f"gate pretraining of scope {scope!r} needs a context term: give --context-gate-steps S")
    return [p for module in modules if module is not None for p in module.parameters()]


def freeze_gate(model: nn.Module, scope: str = "gate") -> None:
    """Stop the gate parameters of ``scope`` from training (the optimizer skips parameters
    without gradients)."""
    for parameter in gate_parameters(model, scope):
        parameter.requires_grad_(False)


def real_pairs(batch: Batch) -> torch.Tensor:
    """``(K, Nmax, J)`` bool: the (agent, neighbour) slots of a window batch that are two real people."""
    assert batch.same_group is not None and batch.valid is not None
    return (batch.observation.mask > 0.5) & batch.valid[..., None]


def pair_losses(gate_logits: torch.Tensor, batch: Batch) -> torch.Tensor:
    """The logistic loss of every real (agent, neighbour) pair's gate value ``(P,)`` against
    whether the simulator has them in one group."""
    real = real_pairs(batch)
    return F.binary_cross_entropy_with_logits(gate_logits[real], batch.same_group[real].to(gate_logits.dtype),
                                              reduction="none")


def _endless_batches(dataset: WindowDataset, generator: torch.Generator) -> Iterator[Batch]:
    while True:
        yield from dataset.window_batches(PRETRAINING_BATCH_SAMPLES, generator=generator)


def pretrain_gate(model: nn.Module, dataset: WindowDataset, updates: int, seed: int,
                  progress: bool = False, scope: str = "gate") -> dict[str, float]:
    """Train ``model``'s gate parameters of ``scope`` alone for ``updates`` Adam steps on
    ``dataset``'s windows (shuffled from ``seed``). Returns the mean loss and the accuracy (gate value
    > 0 against same group) over the last tenth of the steps' pairs."""
    parameters = gate_parameters(model, scope)
    optimizer = torch.optim.Adam(parameters, lr=PRETRAINING_LEARNING_RATE)
    generator = torch.Generator().manual_seed(seed)
    batches = _endless_batches(dataset, generator)
    tail = max(1, updates // 10)
    loss_sum = correct = pairs = 0.0
    for step in tqdm(range(updates), desc="gate pretraining", unit="step", leave=False, disable=not progress):
        batch = next(batches)
        gate_logits = model.gate_logits(batch.observation, neighbour_index=batch.neighbour_index)
        losses = pair_losses(gate_logits, batch)
        optimizer.zero_grad()
        losses.mean().backward()
        optimizer.step()
        if step >= updates - tail:
            with torch.no_grad():
                real = real_pairs(batch)
                loss_sum += float(losses.sum())
                correct += float(((gate_logits[real] > 0) == batch.same_group[real]).sum())
                pairs += losses.numel()
    model.zero_grad(set_to_none=True)
    return {"updates": updates, "loss": loss_sum / max(pairs, 1.0), "accuracy": correct / max(pairs, 1.0)}
