"""Action-prediction metrics, the paper's two-fold scheme, and its Tables 1, 2, A1, A2.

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

import dataclasses
import itertools
import os
from collections.abc import Collection, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from sklearn.metrics import average_precision_score
from torch import nn

from mgpi_agent.data import WindowDataset, two_fold_split
from mgpi_agent.demonstrations import DemoSet, load_demonstrations, write_json_atomic
from social_party_env.core.actions import SCENARIO_ACTIONS

if TYPE_CHECKING:
    from mgpi_agent.train import TrainConfig

_EPS = 1e-12
SCALARS = ("map", "cross_entropy", "accuracy", "expert_cross_entropy", "gap_to_expert")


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
def predict(model: nn.Module, dataset: WindowDataset, batch_size: int = 4096) -> dict[str, np.ndarray]:
    """Predicted probabilities, targets and expert probabilities of every sample
    (window by window, in order; see :meth:`WindowDataset.window_batches`)."""
    was_training = model.training
    model.eval()
    probs, targets, expert = [], [], []
    for batch in dataset.window_batches(batch_size):
        probs.append(torch.softmax(batch.logits(model), dim=-1).float().cpu())
        targets.append(batch.real_target.cpu())
        expert.append(batch.real_expert_probs.cpu())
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
) -> dict[str, Any]:
    """Every metric of ``model`` on ``demos`` (one scenario), expert floor included."""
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
    out = predict(model, dataset, batch_size)
    metrics = classification_metrics(out["probs"], out["targets"], dataset.n_actions, out["expert_probs"])
    metrics["scenario"] = dataset.scenario
    metrics["n_neighbours"], metrics["history"] = n_neighbours, history
    return metrics


def action_names(n_actions: int) -> list[str]:
    scenario = "static" if n_actions == len(SCENARIO_ACTIONS["static"]) else "dynamic"
    return [a.name.lower().replace("_", " ") for a in SCENARIO_ACTIONS[scenario]][:n_actions]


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
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.stem}.tmp.png")
    figure.savefig(temporary, dpi=120)
    plt.close(figure)
    os.replace(temporary, path)
    return path


def evaluate_checkpoint(
    checkpoint: str | os.PathLike[str],
    demos: DemoSet | str | os.PathLike[str],
    fold: int | None = None,
    n_neighbours: int | None = None,
    history: int | None = None,
    batch_size: int = 4096,
    device: str = "auto",
    confusion_png: str | os.PathLike[str] | None = None,
) -> dict[str, Any]:
    """Evaluate a training checkpoint on a demonstration set.

    ``J``/``H``/scenario/split seed default to the checkpoint's training config; with a
    ``fold`` the test set is the OTHER fold of that split (the one the run did not see
    when it was trained with ``fold``).
    """
    from mgpi_agent.models import load_checkpoint
    from mgpi_agent.train import resolve_device

    target = resolve_device(device)
    model, model_config, extra = load_checkpoint(checkpoint, map_location=target)
    saved = extra.get("train_config", {})
    scenario = saved.get("scenario", "static" if model_config.n_actions == 6 else "dynamic")
    J = int(n_neighbours if n_neighbours is not None else saved.get("n_neighbours", 12))
    H = int(history if history is not None else saved.get("history", 15))
    demo_set = demos.select(scenario=scenario) if isinstance(demos, DemoSet) else load_demonstrations(demos, scenario=scenario)
    if fold is not None:
        demo_set = two_fold_split(demo_set, int(saved.get("split_seed", 0)))[1 - fold]
    metrics = evaluate(model, demo_set, J, H, batch_size=batch_size, device=target)
    metrics["architecture"] = model_config.architecture
    if confusion_png is not None:
        save_confusion_png(metrics["confusion"], confusion_png, f"{model_config.architecture} ({scenario})")
        metrics["confusion_png"] = str(confusion_png)
    return metrics


def _mean_metrics(per_fold: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {key: float(np.mean([m[key] for m in per_fold])) for key in SCALARS}
    out["confusion"] = np.sum([np.asarray(m["confusion"]) for m in per_fold], axis=0).tolist()
    out["n_samples"] = int(sum(m["n_samples"] for m in per_fold))
    return out


def two_fold_evaluate(architecture: str, config: TrainConfig, demo_set: DemoSet | str) -> dict[str, Any]:
    """Train on each fold, test on the other, average the metrics (the paper's scheme).

    With ``config.out_dir`` the folds live in ``out_dir/fold0`` and ``out_dir/fold1``
    (each resumable); a finished fold is not retrained.
    """
    import json

    from mgpi_agent.train import RESULT_NAME, train

    per_fold = []
    for fold in (0, 1):
        out_dir = None if config.out_dir is None else str(Path(config.out_dir) / f"fold{fold}")
        run = dataclasses.replace(config, architecture=architecture, out_dir=out_dir)
        done = None if out_dir is None else Path(out_dir) / RESULT_NAME
        if done is not None and done.is_file():
            cached = json.loads(done.read_text())
            if cached.get("config") == run.to_dict() and cached.get("test_metrics"):
                per_fold.append(cached["test_metrics"])
                continue
        per_fold.append(train(run, demo_set, fold=fold).test_metrics)
    result = _mean_metrics(per_fold)
    result["folds"] = per_fold
    result["architecture"] = architecture
    return result


# --------------------------------------------------------------------------- tables

TABLE_ARCHITECTURES = ("nso", "sso", "eqpool", "socpool", "mgpi")
TABLE_NAMES = {
    "nso": "Neighbor States Only (`NSO`)",
    "sso": "Self State Only (`SSO`)",
    "eqpool": "Equal Pooling (`EQPOOL`)",
    "socpool": "Social Pooling (`SOCPOOL`)",
    "mgpi": "**MGpi Network**",
}


@dataclass(frozen=True)
class TablesConfig:
    """The grid of :func:`tables` (defaults: the paper's full grid; reduce it on a CPU)."""

    scenarios: tuple[str, ...] = ("static", "dynamic")
    """Table 1 is ``static``, Table 2 ``dynamic``."""

    architectures: tuple[str, ...] = TABLE_ARCHITECTURES
    """Rows of every table."""

    neighbours: tuple[int, ...] = (2, 4, 8, 12)
    """``J`` values, the columns."""

    history: int = 15
    """``H`` of the main tables (paper: 15)."""

    appendix_histories: tuple[int, ...] = (10, 5, 1)
    """``H`` values of the appendix tables A1/A2; empty: no appendix tables."""

    appendix_layout_source: str | None = "synthetic"
    """Layout source of the appendix runs (paper: Synthetic); ``None``: every layout."""

    seeds: tuple[int, ...] = (0,)
    """Training seeds; each cell reports mean ± std over them."""

    epochs: int = 30
    """Epochs per run (paper: 30)."""

    batch_size: int = 4096
    """Mini-batch size (paper: 4096)."""

    samples_per_epoch: int | None = None
    """``None``: all samples per epoch (paper); an int subsamples each epoch."""

    device: str = "auto"
    """Torch device of every run."""

    learning_rate: float = 1e-3
    """Adam step size of every run."""

    progress: bool = False
    """Per-run progress bars and epoch lines."""


def _cell(values: list[float]) -> str:
    if not values:
        return "–"
    if len(values) == 1:
        return f"{values[0]:.2f}"
    return f"{np.mean(values):.2f} ± {np.std(values, ddof=1):.2f}"


def _markdown_table(
    title: str, metric: str, runs: dict[tuple[str, int, int], list[dict[str, Any]]],
    architectures: Sequence[str], neighbours: Sequence[int], history: int, floor_row: bool,
    scenario: str | None = None,
) -> str:
    """One table; with ``scenario``, cells the paper reports show it in parentheses."""
    from mgpi_agent.paper import paper_value

    header = f"| {title} | " + " | ".join(f"J={j}" for j in neighbours) + " |"
    lines = [header, "|" + "---|" * (len(neighbours) + 1)]
    for arch in architectures:
        cells = []
        for j in neighbours:
            cell = _cell([r[metric] for r in runs.get((arch, j, history), [])])
            paper = None if scenario is None else paper_value(scenario, metric, arch, j, history)
            cells.append(cell if paper is None else f"{cell} ({paper:.2f})")
        lines.append(f"| {TABLE_NAMES.get(arch, arch)} | " + " | ".join(cells) + " |")
    if floor_row:
        cells = []
        for j in neighbours:
            floors = [r["expert_cross_entropy"] for a in architectures for r in runs.get((a, j, history), [])]
            cells.append(f"{np.mean(floors):.2f}" if floors else "–")
        lines.append("| Expert (floor) | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def tables(
    demos: DemoSet | str | os.PathLike[str], config: TablesConfig, out_dir: str | os.PathLike[str],
    skip_cells: Collection[str] = frozenset(),
) -> dict[str, Any]:
    """Regenerate Tables 1 and 2 (and the appendix tables) as Markdown.

    Every (scenario, architecture, J, H, seed) cell is a :func:`two_fold_evaluate` run
    stored under ``out_dir/runs/...``: killed runs resume and finished ones are reused,
    so a large grid can be run (and extended) in pieces. Cells named (by run folder) in
    ``skip_cells`` are left out (``mgpi_agent.grids.run_tables``: the cells that failed).

    Returns:
        ``{"markdown": str, "runs": [...]}``; the Markdown is also written to
        ``out_dir/tables.md`` and the numbers to ``out_dir/tables.json``.
    """
    from mgpi_agent.train import TrainConfig

    demo_set = demos if isinstance(demos, DemoSet) else load_demonstrations(demos)
    out = Path(out_dir)
    records: list[dict[str, Any]] = []
    sections: list[str] = [
        "# Action prediction (two-fold cross-validation by layout)",
        f"Seeds {list(config.seeds)}; {config.epochs} epochs, batch {config.batch_size}, "
        f"Adam step {config.learning_rate:g}, "
        f"samples/epoch {config.samples_per_epoch or 'all'}; {len(demo_set)} episodes from "
        f"{', '.join(demo_set.layout_sources)}. Cells: mean ± std over seeds.",
    ]
    grids = [("main", config.history, None)]
    grids += [("appendix", h, config.appendix_layout_source) for h in config.appendix_histories]
    for number, scenario in enumerate(config.scenarios, start=1):
        scenario_set = demo_set.select(scenario=scenario)
        for kind, history, source in grids:
            subset = scenario_set if source is None else scenario_set.select(layout_sources=[source])
            runs: dict[tuple[str, int, int], list[dict[str, Any]]] = {}
            for arch, J, seed in itertools.product(config.architectures, config.neighbours, config.seeds):
                run_dir = out / "runs" / f"{scenario}_{kind}_{arch}_J{J}_H{history}_seed{seed}"
                if run_dir.name in skip_cells:  # issue 12 hook: a failed cell of a launched grid
                    continue
                train_config = TrainConfig(
                    architecture=arch, scenario=scenario, n_neighbours=J, history=history,
                    batch_size=config.batch_size, epochs=config.epochs, seed=seed,
                    samples_per_epoch=config.samples_per_epoch, device=config.device,
                    learning_rate=config.learning_rate, out_dir=str(run_dir), progress=config.progress,
                )
                result = two_fold_evaluate(arch, train_config, subset)
                summary = {key: result[key] for key in SCALARS}
                runs.setdefault((arch, J, history), []).append(summary)
                records.append({"scenario": scenario, "table": kind, "architecture": arch,
                                "n_neighbours": J, "history": history, "seed": seed, **summary})
            label = f"Table {number}" if kind == "main" else f"Table A{number}"
            where = "" if source is None else f", {source} layouts"
            sections.append(f"## {label}: {scenario} scenario, H={history}{where}")
            if kind == "main":
                sections.append("Cells: ours (the paper's in parentheses).")
            sections.append(_markdown_table("Model (mAP)", "map", runs, config.architectures,
                                            config.neighbours, history, False, scenario))
            sections.append(_markdown_table("Model (cross-entropy)", "cross_entropy", runs,
                                            config.architectures, config.neighbours, history, True,
                                            scenario))
            sections.append(_markdown_table("Model (gap to expert CE)", "gap_to_expert", runs,
                                            config.architectures, config.neighbours, history, False))
    markdown = "\n\n".join(sections) + "\n"
    out.mkdir(parents=True, exist_ok=True)
    temporary = out / ".tables.md.tmp"
    temporary.write_text(markdown)
    os.replace(temporary, out / "tables.md")
    payload = {"markdown": markdown, "runs": records, "config": dataclasses.asdict(config)}
    write_json_atomic(out / "tables.json", payload)
    return payload
