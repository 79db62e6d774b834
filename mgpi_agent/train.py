"""Behaviour cloning of the scripted expert (the paper's Sec. 4 "Imitation Learning").

One plain loop: Adam on the categorical cross-entropy between the network's action
distribution and the expert's demonstrated next action (or, with ``soft_labels``, the
expert's whole distribution at that state), over shuffled mini-batches of observation
windows built on the device (:class:`mgpi_agent.data.WindowDataset`). A run may start
from another run's weights (``warm_start``: DAgger's rounds, :mod:`mgpi_agent.dagger`).

With an ``out_dir`` every epoch ends with an atomic checkpoint (weights, model config,
the run's spec and identity -- see :mod:`mgpi_agent.run` --, this config, optimizer
state, epoch, shuffling generator state and the epoch log so far) and a JSONL log line;
running :func:`train` again with the same ``out_dir`` resumes from the last checkpoint
and ends exactly where an uninterrupted run would have. A folder of another run (other
demonstrations, fold, model, J, H, seed, rule set or budget) is refused, naming what
differs, and so is a finished run asked for fewer epochs than it has (its
``result.json`` is left as it is).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn
from tqdm.auto import tqdm

from mgpi_agent import augment, distributed
from mgpi_agent.config import HOW_IT_RAN, TrainConfig, resolve_device
from mgpi_agent.data import Batch, WindowDataset, two_fold_split
from mgpi_agent.demonstrations import DemoSet, load_demonstrations
from mgpi_agent.errors import OtherRunError
from mgpi_agent.gate_pretraining import freeze_gate, gate_pretraining_set, pretrain_gate, real_pairs
from mgpi_agent.metrics import classification_metrics, evaluate
from mgpi_agent.models import ModelConfig, build_model, load_checkpoint, save_checkpoint
from mgpi_agent.run import (
    RunSpec,
    check_resume,
    checkpoint_fingerprint,
    identity_differences,
    run_identity,
)
from social_party_env._io import write_json, write_text
from social_party_env.core.observation import ObservationLayout

__all__ = ["CHECKPOINT_NAME", "LOG_NAME", "RESULT_NAME", "TrainConfig", "TrainResult", "check_resumable", "epochs_done",
           "final_weights",
           "finished_result", "model_config_of", "result_summary", "saved_checkpoint", "seeded_model", "set_learning_rate", "train"]

CHECKPOINT_NAME = "checkpoint.pt"
LOG_NAME = "log.jsonl"
RESULT_NAME = "result.json"
#: Epoch-log fields of wall time: in ``log.jsonl`` and ``result.json``, not in the checkpoint.
TIMING_FIELDS = ("seconds", "samples_per_s")


@dataclass
class TrainResult:
    """What :func:`train` returns."""

    model: nn.Module
    model_config: ModelConfig
    config: TrainConfig
    epoch_log: list[dict[str, float]]
    """One row per epoch: loss, accuracy, mAP, samples, seconds, samples/s."""
    identity: dict[str, Any]
    test_metrics: dict[str, Any] | None = None
    checkpoint: str | None = None
    resumed_from_epoch: int = 0
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def history(self) -> list[dict[str, float]]:
        """The old name of :attr:`epoch_log` (``groups/protocols.py`` still reads it)."""
        return self.epoch_log


@dataclass
class _State:
    """What an epoch changes: the model, its optimizer and the shuffling generator."""

    model: nn.Module
    model_config: ModelConfig
    optimizer: torch.optim.Optimizer
    generator: torch.Generator
    class_weights: torch.Tensor | None = None
    trained: nn.Module | None = None
    """What the optimizer steps through: the model, or its DistributedDataParallel wrapper."""
    averaged: AveragedModel | None = None
    """The moving average of the weights (``TrainConfig.weight_average``), or ``None``."""

    @property
    def result_model(self) -> nn.Module:
        """What the run tests, saves and returns: the averaged weights, or the last step's."""
        return self.model if self.averaged is None else self.averaged.module

    def after_step(self) -> None:
        if self.averaged is not None:
            self.averaged.update_parameters(self.model)


def seeded_model(config: ModelConfig, seed: int) -> nn.Module:
    """``build_model(config)`` with weights drawn from ``seed``.

    ``build_model`` initialises from torch's global generator; ``fork_rng`` saves it,
    we seed it, and the caller's global state is restored on exit (nothing leaks).
    """
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return build_model(config)


def check_windows(config: TrainConfig, demo_set: DemoSet) -> None:
    """Clear errors when ``J``/``H``/the scenario do not fit the demonstrations."""
    scenarios = {e.scenario for e in demo_set.episodes}
    if scenarios != {config.scenario}:
        raise ValueError(
            f"the config trains on the {config.scenario!r} scenario but the demonstrations "
            f"hold {sorted(scenarios)}"
        )
    shortest = min(e.steps for e in demo_set.episodes)
    if config.history > shortest:
        raise ValueError(
            f"history H={config.history} exceeds the shortest episode (T={shortest} steps): "
            "simulate longer episodes or lower H"
        )


def _load_demos(demos: DemoSet | str | os.PathLike[str], scenario: str) -> DemoSet:
    if isinstance(demos, DemoSet):
        return demos.select(scenario=scenario)
    return load_demonstrations(demos, scenario=scenario)


def _split(config: TrainConfig, demo_set: DemoSet, fold: int | None) -> tuple[DemoSet, DemoSet | None]:
    """(training set, test set or ``None``) of ``fold``."""
    if fold is None:
        return demo_set, None
    if fold not in (0, 1):
        raise ValueError(f"fold must be None, 0 or 1, got {fold!r}")
    folds = two_fold_split(demo_set, config.split_seed)
    return folds[fold], folds[1 - fold]


def model_config_of(config: TrainConfig, n_actions: int) -> ModelConfig:
    """The network a run of ``config`` trains (for ``n_actions`` actions)."""
    return ModelConfig(architecture=config.architecture, n_actions=n_actions, hidden_size=config.hidden_size,
                       gaze_alignment=config.gaze_alignment, action_durations=config.action_durations,
                       two_hop_gate=config.two_hop_gate, history_gate=config.history_gate,
                       context_gate_steps=config.context_gate_steps, context_gate_actions=config.context_gate_actions)


def _new_state(config: TrainConfig, n_actions: int, device: torch.device) -> _State:
    model_config = model_config_of(config, n_actions)
    model = seeded_model(model_config, config.seed).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.learning_rate)
    return _State(model, model_config, optimizer, torch.Generator().manual_seed(config.seed))  # shuffles on the CPU


def _resume(path: Path, config: TrainConfig, identity: dict[str, Any], state: _State) -> tuple[int, list]:
    """Load ``path`` into ``state`` after checking it is this run; return (epoch, epoch log)."""
    saved_model, _, extra = load_checkpoint(path)  # clear errors on corrupt files
    check_resume(path, extra.get("identity"), identity)
    done = int(extra["epoch"])
    _check_epochs(path, done, config)
    state.model.load_state_dict(extra.get("trained_weights", saved_model.state_dict()))
    if state.averaged is not None:  # the checkpoint's model is the average; its step count in extra
        state.averaged.module.load_state_dict(saved_model.state_dict())
        state.averaged.n_averaged.fill_(int(extra["averaged_steps"]))
    state.optimizer.load_state_dict(extra["optimizer"])
    state.generator.set_state(extra["generator_state"])
    return done, _with_timings([dict(row) for row in extra["epoch_log"]], path.parent / LOG_NAME)


def _with_timings(rows: list[dict[str, Any]], log: Path) -> list[dict[str, Any]]:
    """The checkpoint's epoch rows with their wall times from ``log`` (``log.jsonl``), where
    its lines are those epochs; rows without a matching line keep no timing."""
    try:
        logged = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
    except (OSError, ValueError):
        logged = []
    for row, line in zip(rows, logged):
        if isinstance(line, dict) and line.get("epoch") == row.get("epoch") and line.get("loss") == row.get("loss"):
            row.update({k: line[k] for k in TIMING_FIELDS if k in line})
    return rows


def _check_epochs(path: Path, done: int, config: TrainConfig) -> None:
    """:class:`OtherRunError` when the run saved at ``path`` is past ``config.epochs``."""
    if done > config.epochs:
        raise OtherRunError(
            f"{path} holds this run trained for {done} epochs; --epochs {config.epochs} is fewer, and "
            f"its result.json stays the {done}-epoch one: ask for --epochs {done} (or more) to report "
            "or extend it, or use another --out"
        )


def saved_checkpoint(out_dir: str | os.PathLike[str] | None) -> Path | None:
    """``out_dir``'s checkpoint, ``None`` when there is none. An empty file counts as none:
    writes are atomic, so it was emptied by hand, and the run trains again from the start."""
    if out_dir is None:
        return None
    path = Path(out_dir) / CHECKPOINT_NAME
    return path if path.is_file() and path.stat().st_size > 0 else None


def epochs_done(config: TrainConfig, demos: DemoSet, fold: int | None) -> int:
    """Epochs of this run saved in ``config.out_dir`` (0: none there), without training;
    :class:`OtherRunError` when the folder holds another run."""
    path = saved_checkpoint(config.out_dir)
    if path is None:
        return 0
    _, _, extra = load_checkpoint(path)
    check_resume(path, extra.get("identity"), run_identity(config, demos.select(scenario=config.scenario), fold))
    return int(extra["epoch"])


def check_resumable(config: TrainConfig, demos: DemoSet, fold: int | None) -> None:
    """The :class:`OtherRunError` that :func:`train` would raise in ``config.out_dir`` (another
    run there, or one past ``config.epochs``), without training: grids check every cell's
    folder before they run any."""
    done = epochs_done(config, demos, fold)
    if done:
        _check_epochs(Path(config.out_dir) / CHECKPOINT_NAME, done, config)


def _load_weights(path: Path, state: _State) -> None:
    """Start ``state.model`` from the weights of the checkpoint at ``path`` (same network)."""
    saved_model, saved_config, _ = load_checkpoint(path)
    if saved_config.to_dict() != state.model_config.to_dict():
        raise ValueError(f"warm start {path}: its model {saved_config.to_dict()} is not this run's "
                         f"{state.model_config.to_dict()}")
    state.model.load_state_dict(saved_model.state_dict())


def _windows_per_epoch(config: TrainConfig, dataset: WindowDataset) -> int:
    """Windows drawn per epoch: ``samples_per_epoch`` of them (one sample per person of a
    window), at most every window once (DAgger's rounds ask for "up to" so many of a growing
    set); the epoch log's ``samples`` is what ran."""
    n_windows = dataset.windows.shape[0]
    if config.samples_per_epoch is None:
        return n_windows
    return min(n_windows, max(1, round(config.samples_per_epoch / dataset.mean_people)))


def _decision_weights(batch: Batch, config: TrainConfig) -> torch.Tensor | None:
    """Per-sample weights ``1 + decision_weight * (1 - p_keep)`` (None when off), ``p_keep`` the
    expert's probability that the agent keeps the action it takes now (its last own action)."""
    if not config.decision_weight:
        return None
    current = batch.observation.own_actions[..., -1, :]
    if batch.valid is not None:
        current = current[batch.valid]
    keep = (batch.real_expert_probs * current).sum(dim=-1)
    return 1.0 + config.decision_weight * (1.0 - keep)


def _objective(model: nn.Module, batch: Batch, config: TrainConfig, class_weights: torch.Tensor | None,
               reduction: str) -> tuple[torch.Tensor, torch.Tensor]:
    """``(logits, loss)``: the (class- and decision-weighted) cross-entropy, plus the gate's
    supervision when asked, averaged with the mirrored scene's; ``reduction`` "mean" divides by
    the summed weights, "sum" does not."""
    # soft labels: F.cross_entropy against the expert's whole distribution
    label = batch.real_expert_probs if config.soft_labels else batch.real_target
    weights = _decision_weights(batch, config)
    if config.gate_supervision and batch.same_group is None:
        raise ValueError("TrainConfig.gate_supervision needs window batches (WindowDataset.window_batches), "
                         "which know each neighbour's group")

    def reduced(part: Batch) -> tuple[torch.Tensor, torch.Tensor]:  # the batch or its mirrored copy
        logits, gate_logits = part.logits_and_gate_logits(model) if config.gate_supervision else (part.logits(model), None)
        if weights is None and not config.gate_supervision:
            return logits, F.cross_entropy(logits, label, weight=class_weights, reduction=reduction)
        losses = F.cross_entropy(logits, label, weight=class_weights, reduction="none")
        if weights is not None:
            losses = losses * weights
        if config.gate_supervision:  # weighed per sample as its cross-entropy is
            losses = losses + config.gate_supervision * _gate_losses(gate_logits, part) * (
                _sample_weights(batch, config, class_weights, weights))
        if reduction == "sum":
            return logits, losses.sum()
        return logits, losses.sum() / _normaliser(batch, config, class_weights, weights)

    logits, loss = reduced(batch)
    if config.mirror:  # the mirrored copy of every sample, in the same step
        mirrored = dataclasses.replace(batch, observation=augment.mirrored(batch.observation))
        loss = 0.5 * (loss + reduced(mirrored)[1])
    return logits, loss


def _gate_losses(gate_logits: torch.Tensor | None, batch: Batch) -> torch.Tensor:
    """Per real sample, the mean over its real neighbours of the logistic loss of the KPM gate's
    logits (its value before the hard sigmoid) against "the neighbour is in my group", the
    simulator's group at the window's last step (``TrainConfig.gate_supervision``)."""
    if gate_logits is None:
        raise ValueError("TrainConfig.gate_supervision needs a KPM-gated architecture")
    real = real_pairs(batch)  # (K, Nmax, J)
    losses = F.binary_cross_entropy_with_logits(gate_logits, batch.same_group.to(gate_logits.dtype), reduction="none")
    per_sample = torch.where(real, losses, 0.0).sum(dim=-1) / real.sum(dim=-1).clamp(min=1)
    return per_sample[batch.valid]


def _sample_weights(batch: Batch, config: TrainConfig, class_weights: torch.Tensor | None,
                    decision_weights: torch.Tensor | None) -> torch.Tensor:
    """Each real sample's weight in the loss: its target's class weight with hard labels, times
    its decision weight (ones when neither is on)."""
    target = batch.real_target
    weights = torch.ones(target.shape, dtype=torch.float32, device=target.device)
    if class_weights is not None and not config.soft_labels:
        weights = class_weights[target]
    if decision_weights is not None:
        weights = weights * decision_weights
    return weights


def _normaliser(batch: Batch, config: TrainConfig, class_weights: torch.Tensor | None,
                decision_weights: torch.Tensor | None) -> torch.Tensor:
    """What the weighted mean divides by, as F.cross_entropy's mean does: the samples' summed
    weights (the targets' class weights with hard labels, times the decision weights)."""
    return _sample_weights(batch, config, class_weights, decision_weights).sum()


def _summed_objective(model: nn.Module, batch: Batch, config: TrainConfig,
                      class_weights: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor, float]:
    """``(logits, summed loss, its normaliser)`` for a share of a global batch (DDP)."""
    logits, summed = _objective(model, batch, config, class_weights, "sum")
    norm = float(_normaliser(batch, config, class_weights, _decision_weights(batch, config)))
    return logits, summed, norm


def set_learning_rate(optimizer: torch.optim.Optimizer, config: TrainConfig, step: int, total_steps: int) -> None:
    """Set the step size of optimizer step ``step`` (0-based) of ``total_steps``: ``--lr``
    throughout, or its cosine decay to 0 at the last step (a function of the step alone, so
    a resumed run takes the same steps)."""
    rate = config.learning_rate
    if config.lr_schedule == "cosine":
        rate *= 0.5 * (1.0 + math.cos(math.pi * step / max(1, total_steps)))
    for group in optimizer.param_groups:
        group["lr"] = rate


def _train_epoch(state: _State, dataset: WindowDataset, config: TrainConfig, epoch: int,
                 windows_per_epoch: int) -> dict[str, float]:
    """One pass over ``windows_per_epoch`` shuffled windows; returns the epoch's log row."""
    state.model.train()
    order = torch.randperm(dataset.windows.shape[0], generator=state.generator)[:windows_per_epoch]
    steps_per_epoch = math.ceil(windows_per_epoch / dataset.windows_per_batch(config.batch_size))

    def schedule(step: int) -> None:  # the step size of the epoch's step-th optimizer step
        set_learning_rate(state.optimizer, config, epoch * steps_per_epoch + step, config.epochs * steps_per_epoch)

    total_loss, correct, seen = 0.0, 0, 0
    all_probs, all_targets = [], []
    bar = tqdm(total=round(windows_per_epoch * dataset.mean_people), desc=f"epoch {epoch + 1}/{config.epochs}",
               unit="sample", unit_scale=True, leave=False, disable=not config.progress)
    started = time.perf_counter()
    if distributed.is_active():  # this process's share of every global batch, totals over all
        total_loss, correct, seen, all_probs, all_targets = distributed.train_epoch(
            state.trained, state.optimizer, dataset, order, config.batch_size,
            lambda model, batch: _summed_objective(model, batch, config, state.class_weights), schedule,
            state.after_step)
        batches = iter(())
    else:
        batches = dataset.window_batches(config.batch_size, windows=order)
    for step, batch in enumerate(batches):
        logits, loss = _objective(state.model, batch, config, state.class_weights, "mean")
        target = batch.real_target
        state.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        schedule(step)
        state.optimizer.step()
        state.after_step()
        size = target.numel()
        total_loss += float(loss.detach()) * size
        correct += int((logits.detach().argmax(dim=-1) == target).sum())
        seen += size
        all_probs.append(torch.softmax(logits.detach(), dim=-1).cpu())
        all_targets.append(target.cpu())
        bar.update(size)
    if dataset.device.type == "cuda":
        torch.cuda.synchronize(dataset.device)
    seconds = time.perf_counter() - started
    bar.close()
    metrics = classification_metrics(torch.cat(all_probs).numpy(), torch.cat(all_targets).numpy(), dataset.n_actions)
    return {"epoch": epoch + 1, "loss": total_loss / seen, "accuracy": correct / seen, "map": metrics["map"],
            "samples": seen, "seconds": seconds, "samples_per_s": seen / seconds}


def _save(out: Path, config: TrainConfig, state: _State, identity: dict[str, Any], epoch_log: list) -> None:
    spec = RunSpec(ObservationLayout(config.n_neighbours, config.history, state.model_config.n_actions),
                   config.scenario, identity["rules"])
    # the same run saves the same values: no wall times (log.jsonl has them), no folder, device or progress
    extra = {"spec": spec.to_dict(), "identity": identity,
             "train_config": {k: v for k, v in config.to_dict().items() if k not in HOW_IT_RAN},
             "optimizer": state.optimizer.state_dict(), "epoch": len(epoch_log),
             "generator_state": state.generator.get_state(),
             "epoch_log": [{k: v for k, v in row.items() if k not in TIMING_FIELDS} for row in epoch_log]}
    if state.averaged is not None:  # the saved model is the average; resuming needs the trained weights too
        extra["trained_weights"] = dict(state.model.state_dict())
        extra["averaged_steps"] = int(state.averaged.n_averaged)
    save_checkpoint(out / CHECKPOINT_NAME, state.result_model, state.model_config, extra)
    write_text(out / LOG_NAME, "".join(_json_line(row) for row in epoch_log))


def _json_line(row: dict[str, Any]) -> str:
    return json.dumps(row, sort_keys=True) + "\n"


def _log_line(row: dict[str, float]) -> str:
    return (
        f"epoch {int(row['epoch']):3d}  loss {row['loss']:.4f}  acc {row['accuracy']:.4f}  "
        f"mAP {row['map']:.4f}  {row['samples_per_s']:,.0f} samples/s"
    )


def _run_folder(config: TrainConfig) -> Path | None:
    if config.out_dir is None:
        return None
    out = Path(config.out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file, not a folder")
    out.mkdir(parents=True, exist_ok=True)
    probe = out / ".write-test"
    try:  # now, not after the first epoch's minutes: a folder the run cannot write its checkpoint to
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as error:
        raise PermissionError(error.errno, f"--out {out} is not writable ({error.strerror}): choose another --out",
                              str(out)) from None
    return out


def train(
    config: TrainConfig,
    demos: DemoSet | str | os.PathLike[str],
    fold: int | None = None,
    on_epoch_end: Callable[[dict[str, float]], None] | None = None,
    warm_start: str | os.PathLike[str] | None = None,
) -> TrainResult:
    """Train ``config.architecture`` on the demonstrations of ``config.scenario``.

    Args:
        config: the run.
        demos: a :class:`DemoSet` or a demonstration folder.
        fold: ``None`` trains on every episode; ``0``/``1`` trains on that fold of
            :func:`~mgpi_agent.data.two_fold_split` (seed ``config.split_seed``) and
            tests on the other (``TrainResult.test_metrics``).
        on_epoch_end: called with each epoch's log row, after its checkpoint is written.
        warm_start: a checkpoint of the same architecture whose weights the run starts
            from (its weights' fingerprint is part of the run's identity; the optimizer
            starts fresh).

    Raises:
        ValueError: bad config, J/H/scenario that do not fit the demonstrations, an
            ``out_dir`` holding another run (or this run trained longer), or a corrupt checkpoint.
    """
    whole = _load_demos(demos, config.scenario)
    train_set, test_set = _split(config, whole, fold)
    check_windows(config, train_set)
    gate_set = gate_pretraining_set(config, whole)
    identity = run_identity(config, whole, fold, gate_set)
    if warm_start is not None:  # its weights, not its path: a copied folder resumes as the same run
        identity["warm_start"] = checkpoint_fingerprint(warm_start)
    device = resolve_device(config.device)
    train_set = augment.with_input_noise(train_set, config.position_noise_m, config.gaze_noise, config.seed)
    dataset = WindowDataset(train_set, config.n_neighbours, config.history, device)
    state = _new_state(config, dataset.n_actions, device)
    state.model.pooling_trains_gate = not config.gate_learns_groups_only
    if config.class_balanced:
        weights = augment.balanced_class_weights(augment.training_targets(train_set), dataset.n_actions)
        state.class_weights = torch.from_numpy(weights).to(device)
    if warm_start is not None:
        _load_weights(Path(warm_start), state)
    out = _run_folder(config)
    saved = saved_checkpoint(out)
    if gate_set is not None:  # pretrained once, at the run's start; a resumed or warm run has its gate already
        if saved is None and warm_start is None:
            pretrained = pretrain_gate(state.model, WindowDataset(gate_set, config.n_neighbours, config.history, device),
                                       config.gate_pretraining_updates, config.seed, config.progress,
                                       config.gate_pretraining_scope)
            if config.progress:
                tqdm.write(f"gate pretrained on {len(gate_set)} episodes: loss {pretrained['loss']:.4f}, "
                           f"accuracy {pretrained['accuracy']:.3f} over its last steps")
        if not config.gate_supervision:  # else the supervision goes on teaching it, on the run's own states
            freeze_gate(state.model, config.gate_pretraining_scope)
    if config.weight_average > 0:  # torch's average starts at the weights after the first step
        state.averaged = AveragedModel(state.model, multi_avg_fn=get_ema_multi_avg_fn(config.weight_average))
    start_epoch, epoch_log = 0, []
    if saved is not None:
        start_epoch, epoch_log = _resume(saved, config, identity, state)
        if config.progress and start_epoch < config.epochs:
            tqdm.write(f"resuming {out / CHECKPOINT_NAME} after epoch {start_epoch}")
    state.trained = distributed.wrap_model(state.model, device)  # DDP under `torchrun ... --distributed`
    windows_per_epoch = _windows_per_epoch(config, dataset)
    for epoch in range(start_epoch, config.epochs):
        epoch_log.append(_train_epoch(state, dataset, config, epoch, windows_per_epoch))
        if out is not None and ((epoch + 1) % config.checkpoint_every == 0 or epoch + 1 == config.epochs):
            if distributed.is_main():  # one writer: rank 0
                _save(out, config, state, identity, epoch_log)
        if config.progress:
            tqdm.write(_log_line(epoch_log[-1]))
        if on_epoch_end is not None:
            on_epoch_end(epoch_log[-1])
    test_metrics = None
    if test_set is not None:
        test_metrics = evaluate(state.result_model, test_set, config.n_neighbours, config.history,
                                batch_size=config.batch_size, device=device, progress=config.progress)
    result = TrainResult(state.result_model, state.model_config, config, epoch_log, identity, test_metrics,
                         str(out / CHECKPOINT_NAME) if out is not None else None, start_epoch)
    if out is not None:
        if distributed.is_main():
            write_json(out / RESULT_NAME, result_summary(result))
    return result


def result_summary(result: TrainResult) -> dict[str, Any]:
    """The JSON-able part of a :class:`TrainResult` (``result.json``)."""
    return {
        "config": result.config.to_dict(),
        "identity": result.identity,
        "model_config": result.model_config.to_dict(),
        "epoch_log": result.epoch_log,
        "test_metrics": result.test_metrics,
        "checkpoint": result.checkpoint,
    }


def finished_result(config: TrainConfig, demos: DemoSet, fold: int | None) -> dict[str, Any] | None:
    """``result.json`` of ``config.out_dir`` if it is this run, finished at ``config.epochs``; else ``None``."""
    if config.out_dir is None or not (path := Path(config.out_dir) / RESULT_NAME).is_file():
        return None
    try:
        saved = json.loads(path.read_text())
    except json.JSONDecodeError:
        return None
    identity = saved.get("identity")
    same = isinstance(identity, dict) and not identity_differences(
        identity, run_identity(config, demos.select(scenario=config.scenario), fold))
    if same and len(saved.get("epoch_log", [])) == config.epochs and saved.get("test_metrics") is not None:
        return saved
    return None


def final_weights(result: TrainResult) -> dict[str, np.ndarray]:
    """The trained weights as NumPy arrays (for comparisons)."""
    return {k: v.detach().cpu().numpy() for k, v in result.model.state_dict().items()}
