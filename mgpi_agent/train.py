"""Behaviour cloning of the scripted expert (the paper's Sec. 4 "Imitation Learning").

One plain loop: Adam on the categorical cross-entropy between the network's action
distribution and the expert's demonstrated next action, over shuffled mini-batches of
observation windows built on the device (:class:`mgpi_agent.data.WindowDataset`).

With an ``out_dir`` every epoch ends with an atomic checkpoint (weights, model config,
this config, optimizer state, epoch, shuffling generator state and the log so far) and
a JSONL log line; running :func:`train` again with the same ``out_dir`` resumes from the
last checkpoint and ends exactly where an uninterrupted run would have.
"""

from __future__ import annotations

import dataclasses
import json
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
from tqdm.auto import tqdm

from mgpi_agent import distributed
from mgpi_agent.data import WindowDataset, two_fold_split
from mgpi_agent.demonstrations import DemoSet, load_demonstrations, write_json_atomic
from mgpi_agent.evaluate import classification_metrics, evaluate
from mgpi_agent.models import (
    ARCHITECTURES,
    ModelConfig,
    build_model,
    load_checkpoint,
    save_checkpoint,
)

CHECKPOINT_NAME = "checkpoint.pt"
LOG_NAME = "log.jsonl"
RESULT_NAME = "result.json"
MAX_NEIGHBOURS = 64

#: Fields that may differ between a run and the run it resumes.
RESUMABLE_CHANGES = ("epochs", "device", "out_dir", "checkpoint_every", "progress")


@dataclass(frozen=True)
class TrainConfig:
    """Hyper-parameters of one training run (defaults: the paper's Sec. 5 values)."""

    architecture: str = "mgpi"
    """Network: ``mgpi``, ``nso``, ``sso``, ``eqpool`` or ``socpool`` (see ``mgpi_agent.models``)."""

    scenario: str = "static"
    """Which demonstrations to learn from: ``static`` (A=6) or ``dynamic`` (A=7)."""

    n_neighbours: int = 12
    """``J``, neighbour slots per observation (paper: 2, 4, 8, 12; 12 for group identification)."""

    history: int = 15
    """``H``, steps of history per observation (paper: 15; appendix 10, 5, 1)."""

    batch_size: int = 4096
    """Samples per mini-batch (paper: 4096)."""

    epochs: int = 30
    """Passes over the training samples (paper: 30; 20 for group identification)."""

    learning_rate: float = 1e-3
    """Adam step size (the paper does not state it; Adam's usual default)."""

    hidden_size: int = 64
    """Units of every GRU (paper: 64)."""

    seed: int = 0
    """Seeds the weight initialisation and the shuffling generator."""

    split_seed: int = 0
    """Seed of the two-fold split by layout, used when :func:`train` gets a ``fold``."""

    samples_per_epoch: int | None = None
    """``None``: every training sample once per epoch (paper). An int: that many samples,
    drawn without replacement each epoch (for quick CPU runs)."""

    device: str = "auto"
    """Torch device; ``auto`` is ``cuda`` when available, else ``cpu``."""

    out_dir: str | None = None
    """Folder for the checkpoint, the JSONL log and the result; ``None``: keep nothing
    (no resume)."""

    checkpoint_every: int = 1
    """Write the checkpoint every this many epochs (and always after the last)."""

    progress: bool = True
    """Show a tqdm progress bar and print one line per epoch."""

    def __post_init__(self) -> None:
        if self.architecture not in ARCHITECTURES:
            raise ValueError(
                f"unknown architecture {self.architecture!r}: expected one of {sorted(ARCHITECTURES)}"
            )
        if self.scenario not in ("static", "dynamic"):
            raise ValueError(f"unknown scenario {self.scenario!r}: expected 'static' or 'dynamic'")
        positive = ("n_neighbours", "history", "batch_size", "epochs", "hidden_size", "checkpoint_every")
        for name in positive:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"TrainConfig.{name} must be a positive int, got {value!r}")
        if self.n_neighbours > MAX_NEIGHBOURS:
            raise ValueError(f"TrainConfig.n_neighbours must be <= {MAX_NEIGHBOURS}, got {self.n_neighbours}")
        if not self.learning_rate > 0:
            raise ValueError(f"TrainConfig.learning_rate must be > 0, got {self.learning_rate}")
        if self.samples_per_epoch is not None and self.samples_per_epoch < 1:
            raise ValueError(f"TrainConfig.samples_per_epoch must be None or >= 1, got {self.samples_per_epoch}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass
class TrainResult:
    """What :func:`train` returns."""

    model: nn.Module
    model_config: ModelConfig
    config: TrainConfig
    history: list[dict[str, float]]
    test_metrics: dict[str, Any] | None = None
    checkpoint: str | None = None
    resumed_from_epoch: int = 0
    extra: dict[str, Any] = field(default_factory=dict)


def resolve_device(device: str) -> torch.device:
    """``auto`` -> ``cuda`` if available else ``cpu``; anything else as given."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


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


def _log_line(row: dict[str, float]) -> str:
    return (
        f"epoch {int(row['epoch']):3d}  loss {row['loss']:.4f}  acc {row['accuracy']:.4f}  "
        f"mAP {row['map']:.4f}  {row['samples_per_s']:,.0f} samples/s"
    )


def _write_log(path: Path, history: list[dict[str, float]]) -> None:
    temporary = path.with_name(f".{path.name}.tmp")
    temporary.write_text("".join(json.dumps(row, sort_keys=True) + "\n" for row in history))
    os.replace(temporary, path)


def _resume(
    path: Path, config: TrainConfig, model: nn.Module, optimizer: torch.optim.Optimizer, generator: torch.Generator
) -> tuple[int, list[dict[str, float]]]:
    """Load ``path`` into ``model``/``optimizer``/``generator``; return (epoch, history)."""
    saved_model, saved_model_config, extra = load_checkpoint(path)  # clear errors on corrupt files
    saved = extra.get("train_config")
    if not isinstance(saved, dict):
        raise ValueError(f"{path} is a model checkpoint but not a training checkpoint (no train_config)")
    if saved_model_config.architecture != config.architecture:
        raise ValueError(
            f"{path} holds a {saved_model_config.architecture!r} run, this config trains "
            f"{config.architecture!r}: use another out_dir"
        )
    current = config.to_dict()
    changed = sorted(k for k in current if k not in RESUMABLE_CHANGES and saved.get(k) != current[k])
    if changed:
        detail = ", ".join(f"{k}: {saved.get(k)!r} -> {current[k]!r}" for k in changed)
        raise ValueError(f"cannot resume {path}: the config changed ({detail}); use another out_dir")
    model.load_state_dict(saved_model.state_dict())
    optimizer.load_state_dict(extra["optimizer"])
    generator.set_state(extra["generator_state"])
    return int(extra["epoch"]), [dict(row) for row in extra["history"]]


def train(
    config: TrainConfig,
    demos: DemoSet | str | os.PathLike[str],
    fold: int | None = None,
    on_epoch_end: Callable[[dict[str, float]], None] | None = None,
) -> TrainResult:
    """Train ``config.architecture`` on the demonstrations of ``config.scenario``.

    Args:
        config: the run.
        demos: a :class:`DemoSet` or a demonstration folder.
        fold: ``None`` trains on every episode; ``0``/``1`` trains on that fold of
            :func:`~mgpi_agent.data.two_fold_split` (seed ``config.split_seed``) and
            tests on the other (``TrainResult.test_metrics``).
        on_epoch_end: called with each epoch's log row, after its checkpoint is written.

    Raises:
        ValueError: bad config, J/H/scenario that do not fit the demonstrations, an
            ``out_dir`` holding another run or a corrupt checkpoint.
    """
    demo_set = _load_demos(demos, config.scenario)
    test_set: DemoSet | None = None
    if fold is not None:
        if fold not in (0, 1):
            raise ValueError(f"fold must be None, 0 or 1, got {fold!r}")
        folds = two_fold_split(demo_set, config.split_seed)
        demo_set, test_set = folds[fold], folds[1 - fold]
    check_windows(config, demo_set)
    device = resolve_device(config.device)
    dataset = WindowDataset(demo_set, config.n_neighbours, config.history, device)

    model_config = ModelConfig(
        architecture=config.architecture, n_actions=dataset.n_actions, hidden_size=config.hidden_size
    )
    model = seeded_model(model_config, config.seed).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.learning_rate)
    generator = torch.Generator().manual_seed(config.seed)  # shuffling, on the CPU

    out = Path(config.out_dir) if config.out_dir is not None else None
    checkpoint = out / CHECKPOINT_NAME if out is not None else None
    start_epoch, history = 0, []
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        if checkpoint.exists():
            start_epoch, history = _resume(checkpoint, config, model, optimizer, generator)
            if config.progress and start_epoch < config.epochs:
                tqdm.write(f"resuming {checkpoint} after epoch {start_epoch}")
    trained = distributed.wrap_model(model, device)  # issue 12 hook: DDP under `torchrun ... --distributed`

    n_windows = dataset.windows.shape[0]
    if config.samples_per_epoch is None:
        windows_per_epoch = n_windows
    else:
        windows_per_epoch = min(n_windows, max(1, round(config.samples_per_epoch / dataset.mean_people)))
    n_per_epoch = round(windows_per_epoch * dataset.mean_people)
    for epoch in range(start_epoch, config.epochs):
        model.train()
        order = torch.randperm(n_windows, generator=generator)[:windows_per_epoch]
        total_loss, correct, seen = 0.0, 0, 0
        all_probs, all_targets = [], []
        bar = tqdm(total=n_per_epoch, desc=f"epoch {epoch + 1}/{config.epochs}", unit="sample",
                   unit_scale=True, leave=False, disable=not config.progress)
        started = time.perf_counter()
        batches = dataset.window_batches(config.batch_size, windows=order)
        if distributed.is_active():  # issue 12 hook: this rank's share of each global batch, reduced
            total_loss, correct, seen, all_probs, all_targets = distributed.train_epoch(
                trained, optimizer, dataset, order, config.batch_size)
            batches = iter(())
        for batch in batches:
            logits = batch.logits(model)
            target = batch.real_target
            loss = F.cross_entropy(logits, target)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()

            size = target.numel()
            total_loss += float(loss.detach()) * size
            correct += int((logits.detach().argmax(dim=-1) == target).sum())
            seen += size
            all_probs.append(torch.softmax(logits.detach(), dim=-1).cpu())
            all_targets.append(target.cpu())
            bar.update(size)
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        seconds = time.perf_counter() - started
        bar.close()
        probs = torch.cat(all_probs).numpy()
        targets = torch.cat(all_targets).numpy()
        metrics = classification_metrics(probs, targets, dataset.n_actions)
        row = {
            "epoch": epoch + 1,
            "loss": total_loss / seen,
            "accuracy": correct / seen,
            "map": metrics["map"],
            "samples": seen,
            "seconds": seconds,
            "samples_per_s": seen / seconds,
        }
        history.append(row)
        due = (epoch + 1) % config.checkpoint_every == 0 or epoch + 1 == config.epochs
        if out is not None and due and distributed.is_main():  # issue 12 hook: rank 0 writes
            extra = {
                "train_config": config.to_dict(),
                "optimizer": optimizer.state_dict(),
                "epoch": epoch + 1,
                "generator_state": generator.get_state(),
                "history": history,
            }
            save_checkpoint(checkpoint, model, model_config, extra)
            _write_log(out / LOG_NAME, history)
        if config.progress:
            tqdm.write(_log_line(row))
        if on_epoch_end is not None:
            on_epoch_end(row)

    test_metrics = None
    if test_set is not None:
        test_metrics = evaluate(model, test_set, config.n_neighbours, config.history,
                                batch_size=config.batch_size, device=device)
    result = TrainResult(
        model=model,
        model_config=model_config,
        config=config,
        history=history,
        test_metrics=test_metrics,
        checkpoint=str(checkpoint) if checkpoint is not None else None,
        resumed_from_epoch=start_epoch,
    )
    if out is not None and distributed.is_main():
        write_json_atomic(out / RESULT_NAME, result_summary(result))
    return result


def result_summary(result: TrainResult) -> dict[str, Any]:
    """The JSON-able part of a :class:`TrainResult`."""
    return {
        "config": result.config.to_dict(),
        "model_config": result.model_config.to_dict(),
        "history": result.history,
        "test_metrics": result.test_metrics,
        "checkpoint": result.checkpoint,
    }


def final_weights(result: TrainResult) -> dict[str, np.ndarray]:
    """The trained weights as NumPy arrays (for comparisons)."""
    return {k: v.detach().cpu().numpy() for k, v in result.model.state_dict().items()}
