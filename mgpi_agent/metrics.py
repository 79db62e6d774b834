"""Action-prediction metrics of a model on demonstrations (used by training and by the experiments).

Metrics on a test set of ``(episode, t, agent)`` samples (Sec. 5):

- ``map``: mean over actions of the one-vs-rest average precision of the predicted
  probability of that action (``sklearn.metrics.average_precision_score``), over the
  actions that occur in the test targets;
- ``cross_entropy``: mean negative log-likelihood of the demonstrated next action (nats);
- ``accuracy``: the arg-max action is the demonstrated one;
- ``confusion``: ``[true, predicted]`` counts (rows: demonstrated action);
- ``expert_cross_entropy``: the same cross-entropy for the expert's own distribution
  (stored ``expert_probs``): the floor no model can beat in expectation, since the
  expert's rules see the full world state and the model only an observation of it;
  ``gap_to_expert`` is the model's excess over it.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from sklearn.metrics import average_precision_score
from torch import nn

from mgpi_agent.data import WindowDataset
from mgpi_agent.demonstrations import DemoSet
from social_party_env._io import save_figure
from social_party_env.core.actions import Action

__all__ = ["SCALARS", "action_names", "classification_metrics", "evaluate", "mean_recall", "predict", "save_confusion_png"]

_EPS = 1e-12
SCALARS = ("map", "mean_recall", "cross_entropy", "accuracy", "expert_cross_entropy", "gap_to_expert")


def mean_recall(confusion: np.ndarray) -> float:
    """Mean over the demonstrated actions of the share predicted right (arg-max)."""
    confusion = np.asarray(confusion)
    totals = confusion.sum(axis=1)
    return float((np.diag(confusion)[totals > 0] / totals[totals > 0]).mean()) if (totals > 0).any() else float("nan")


def classification_metrics(
    probs: np.ndarray, targets: np.ndarray, n_actions: int, expert_probs: np.ndarray | None = None
) -> dict[str, Any]:
    """Metrics of predicted ``probs (S, A)`` against demonstrated ``targets (S,)``."""
    targets = np.asarray(targets, dtype=np.int64)
    per_action: list[float | None] = []
    for action in range(n_actions):
        positive = targets == action
        if positive.any():
            per_action.append(float(average_precision_score(positive, probs[:, action])))
        else:
            per_action.append(None)
    present = [ap for ap in per_action if ap is not None]
    rows = np.arange(targets.size)
    confusion = np.zeros((n_actions, n_actions), dtype=np.int64)
    np.add.at(confusion, (targets, probs.argmax(axis=1)), 1)
    metrics: dict[str, Any] = {
        "map": float(np.mean(present)) if present else float("nan"),
        # what the authors' test.py prints as "Mean Average Precision": the mean per-class
        # recall of the arg-max prediction (a different metric; both are reported)
        "mean_recall": mean_recall(confusion),
        "cross_entropy": float(-np.log(np.maximum(probs[rows, targets], _EPS)).mean()),
        "accuracy": float((probs.argmax(axis=1) == targets).mean()),
        "average_precision": per_action,
        "confusion": confusion.tolist(),
        "n_samples": int(targets.size),
    }
    if expert_probs is not None:
        expert = float(-np.log(np.maximum(expert_probs[rows, targets], _EPS)).mean())
        metrics["expert_cross_entropy"] = expert
        metrics["gap_to_expert"] = metrics["cross_entropy"] - expert
    return metrics


@torch.no_grad()
def predict(model: nn.Module, dataset: WindowDataset, batch_size: int = 4096,
            progress: bool = False) -> dict[str, np.ndarray]:
    """Predicted probabilities, targets and expert probabilities of every sample
    (window by window, in order; see :meth:`WindowDataset.window_batches`); ``progress``
    shows a bar of the samples done."""
    from tqdm.auto import tqdm

    was_training = model.training
    model.eval()
    probs, targets, expert = [], [], []
    bar = tqdm(total=len(dataset), desc="evaluate", unit="sample", unit_scale=True, disable=not progress)
    for batch in dataset.window_batches(batch_size):
        bar.update(int(batch.real_target.shape[0]))
        probs.append(torch.softmax(batch.logits(model), dim=-1).float().cpu())
        targets.append(batch.real_target.cpu())
        expert.append(batch.real_expert_probs.cpu())
    bar.close()
    model.train(was_training)
    return {
        "probs": torch.cat(probs).numpy(),
        "targets": torch.cat(targets).numpy(),
        "expert_probs": torch.cat(expert).numpy(),
    }


def evaluate(
    model: nn.Module,
    demos: DemoSet | WindowDataset,
    n_neighbours: int,
    history: int,
    batch_size: int = 4096,
    device: str | torch.device | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """Every metric of ``model`` on ``demos`` (one scenario), expert floor included
    (``progress``: a bar of the samples done)."""
    if device is None:
        device = next(model.parameters()).device
    dataset = (
        demos if isinstance(demos, WindowDataset) else WindowDataset(demos, n_neighbours, history, device)
    )
    model_actions = getattr(getattr(model, "config", None), "n_actions", dataset.n_actions)
    if model_actions != dataset.n_actions:
        raise ValueError(
            f"the model predicts A={model_actions} actions but the {dataset.scenario!r} "
            f"demonstrations have A={dataset.n_actions}: evaluate it on its own scenario"
        )
    out = predict(model, dataset, batch_size, progress)
    metrics = classification_metrics(out["probs"], out["targets"], dataset.n_actions, out["expert_probs"])
    metrics["scenario"] = dataset.scenario
    metrics["n_neighbours"], metrics["history"] = n_neighbours, history
    return metrics


def action_names(n_actions: int) -> list[str]:
    """Names of actions ``0 .. n_actions-1`` (the static scenario's six are the dynamic one's first six)."""
    return [a.name.lower().replace("_", " ") for a in list(Action)[:n_actions]]


def save_confusion_png(confusion: Sequence[Sequence[int]], path: str | os.PathLike[str], title: str = "") -> Path:
    """Row-normalised confusion matrix as a PNG (matplotlib Agg), written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    counts = np.asarray(confusion, dtype=np.float64)
    rates = counts / np.maximum(counts.sum(axis=1, keepdims=True), 1.0)
    names = action_names(counts.shape[0])
    figure, axes = plt.subplots(figsize=(1.1 * len(names) + 2, 1.0 * len(names) + 1.5))
    image = axes.imshow(rates, vmin=0.0, vmax=1.0, cmap="Blues")
    axes.set_xticks(range(len(names)), names, rotation=45, ha="right")
    axes.set_yticks(range(len(names)), names)
    axes.set_xlabel("predicted action")
    axes.set_ylabel("demonstrated action")
    for i, j in itertools.product(range(len(names)), repeat=2):
        axes.text(j, i, f"{rates[i, j]:.2f}", ha="center", va="center",
                  color="white" if rates[i, j] > 0.5 else "black", fontsize=8)
    figure.colorbar(image, ax=axes, fraction=0.046)
    axes.set_title(title)
    figure.tight_layout()
    try:
        return save_figure(figure, path, dpi=120, what="the confusion matrix's file")
    finally:
        plt.close(figure)
