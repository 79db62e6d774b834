"""Experiments that train: the paper's two-fold scheme, its Tables 1, 2, A1, A2, and checkpoint evaluation.

:func:`two_fold_evaluate` trains on each fold of the split by layout and tests on the
other; :func:`tables` runs it over the grid of models x J (x H) and writes Markdown.
:func:`evaluate_checkpoint` scores a saved run (through :func:`mgpi_agent.run.load_run`).
The metrics themselves are :mod:`mgpi_agent.metrics`.
"""

from __future__ import annotations

import dataclasses
import itertools
import os
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mgpi_agent._cli import cli
from mgpi_agent.config import PAPER, TrainConfig, check_window, resolve_device
from mgpi_agent.data import two_fold_split
from mgpi_agent.demonstrations import DemoSet, load_demonstrations
from mgpi_agent.metrics import SCALARS, evaluate, save_confusion_png
from mgpi_agent.paper import paper_value
from mgpi_agent.run import demo_fingerprint, load_run
from mgpi_agent.train import finished_result, train
from social_party_env._io import write_json, write_text

__all__ = ["TABLE_ARCHITECTURES", "TablesConfig", "evaluate_checkpoint", "tables", "two_fold_evaluate"]


def evaluate_checkpoint(
    checkpoint: str | os.PathLike[str],
    demos: DemoSet | str | os.PathLike[str],
    fold: int | None = None,
    n_neighbours: int | None = None,
    history: int | None = None,
    batch_size: int = 4096,
    device: str = "auto",
    confusion_png: str | os.PathLike[str] | None = None,
    progress: bool = False,
    layout_source: str | None = None,
) -> dict[str, Any]:
    """Evaluate a training checkpoint on demonstrations of its scenario (``progress``: a bar).

    J and H are the run's unless given (the networks accept any; within the env's limits).
    With a ``fold`` the test set is the OTHER fold of the run's split (the one the run
    did not see when it was trained with ``fold``). ``layout_source`` keeps the episodes of
    that source only (a table cell of ``--layout-source``/``--appendix-source`` trained on them).
    """
    target = resolve_device(device)
    run = load_run(checkpoint, map_location=target)
    J = run.n_neighbours if n_neighbours is None else n_neighbours
    H = run.history if history is None else history
    check_window(J, H)
    scenario = run.spec.scenario
    demo_set = demos.select(scenario=scenario) if isinstance(demos, DemoSet) else load_demonstrations(demos, scenario=scenario)
    if layout_source is not None:
        demo_set = demo_set.select(layout_sources=[layout_source])
    if fold is not None:
        _check_fold(checkpoint, run.identity, fold, demo_set)
        demo_set = two_fold_split(demo_set, run.train_config.split_seed)[1 - fold]
    metrics = evaluate(run.model, demo_set, J, H, batch_size=batch_size, device=target, progress=progress)
    metrics["architecture"] = run.model_config.architecture
    if confusion_png is not None:
        save_confusion_png(metrics["confusion"], confusion_png, f"{run.model_config.architecture} ({scenario})")
        metrics["confusion_png"] = str(confusion_png)
    return metrics


def _check_fold(checkpoint: Any, identity: dict[str, Any], fold: int, demo_set: DemoSet) -> None:
    """``--fold`` tests on the other fold of the run's own split: refuse a fold the run did not
    train on, or demonstrations it was not trained on (the held-out layouts would be others')."""
    trained_fold = identity.get("fold")
    if trained_fold is not None and trained_fold != fold:
        raise ValueError(f"{checkpoint} was trained on fold {trained_fold}: --fold {fold} would test it on its own "
                         f"training layouts; give --fold {trained_fold}")
    if trained_fold is None and "fold" in identity:
        raise ValueError(f"{checkpoint} was trained on every layout: no fold of these demonstrations is held out "
                         "from it; leave --fold out (and read the scores as training scores)")
    fingerprint = identity.get("demonstrations")
    if fingerprint is not None and fingerprint != demo_fingerprint(demo_set):
        sources = ", ".join(demo_set.layout_sources)
        raise ValueError(f"{checkpoint} was trained on other demonstrations than these ({len(demo_set)} episodes from "
                         f"{sources}): its fold split does not apply to them. A table cell trained on one layout "
                         "source needs it: --layout-source NAME; else leave --fold out to evaluate on all of them")


def _mean_metrics(per_fold: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {key: float(np.mean([m[key] for m in per_fold])) for key in SCALARS}
    out["confusion"] = np.sum([np.asarray(m["confusion"]) for m in per_fold], axis=0).tolist()
    out["n_samples"] = int(sum(m["n_samples"] for m in per_fold))
    return out


def two_fold_evaluate(config: TrainConfig, demos: DemoSet | str | os.PathLike[str]) -> dict[str, Any]:
    """Train ``config`` on each fold, test on the other, average the metrics (the paper's scheme).

    With ``config.out_dir`` the folds live in ``out_dir/fold0`` and ``out_dir/fold1``
    (each resumable); a fold finished with the same identity and epochs is not retrained.
    """
    demo_set = demos if isinstance(demos, DemoSet) else load_demonstrations(demos)
    per_fold = []
    for fold in (0, 1):
        out_dir = None if config.out_dir is None else str(Path(config.out_dir) / f"fold{fold}")
        run = dataclasses.replace(config, out_dir=out_dir)
        cached = finished_result(run, demo_set, fold)
        per_fold.append(cached["test_metrics"] if cached else train(run, demo_set, fold=fold).test_metrics)
    result = _mean_metrics(per_fold)
    result["folds"] = per_fold
    result["architecture"] = config.architecture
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
#: Options of a table run that each cell sets itself.
PER_CELL = ("train.architecture", "train.scenario", "train.n_neighbours", "train.seed", "train.out_dir",
            "train.checkpoint_every")


@dataclass(frozen=True)
class TablesConfig:
    """The grid of :func:`tables` (defaults: the paper's full grid; reduce it on a CPU)."""

    train: TrainConfig = dataclasses.replace(PAPER, progress=False)
    """Options of every run; its H is the main tables' (each cell sets the model, scenario, J and seed)."""

    scenarios: tuple[str, ...] = ("static", "dynamic")
    """Table 1 is static, Table 2 dynamic."""

    architectures: tuple[str, ...] = TABLE_ARCHITECTURES
    """Rows of every table."""

    n_neighbours: tuple[int, ...] = field(default=(2, 4, 8, 12), metadata=cli("--neighbours"))
    """J values, the columns."""

    appendix_histories: tuple[int, ...] = (10, 5, 1)
    """H values of the appendix tables A1/A2 ('' for none)."""

    appendix_source: str = "synthetic"
    """Layout source of the appendix runs (paper: synthetic); all: every layout."""

    layout_source: str = "all"
    """Layout source of the main tables: synthetic for the paper's Tables 1 and 2; all: every
    layout of the demonstrations (a mix, labelled as such)."""

    seeds: tuple[int, ...] = (0,)
    """Training seeds; each cell reports mean +- std over them."""


@dataclass(frozen=True)
class TableCell:
    """One (scenario, table, architecture, J, H, seed) run of :func:`tables`: its two folds."""

    scenario: str
    kind: str
    """``main`` or ``appendix``."""
    layout_source: str | None
    """The layouts it trains and tests on (``None``: every layout of the demonstrations)."""
    train: TrainConfig
    """Its run (``out_dir``: the cell's folder, which names it)."""

    @property
    def key(self) -> str:
        return Path(self.train.out_dir).name

    def subset(self, demos: DemoSet | str | os.PathLike[str]) -> DemoSet:
        demo_set = demos if isinstance(demos, DemoSet) else load_demonstrations(demos, scenario=self.scenario)
        demo_set = demo_set.select(scenario=self.scenario)
        return demo_set if self.layout_source is None else demo_set.select(layout_sources=[self.layout_source])

    def run(self, demos: DemoSet | str | os.PathLike[str]) -> dict[str, float]:
        """Train (or reuse) both folds; the cell's scalars."""
        result = two_fold_evaluate(self.train, self.subset(demos))
        return {key: result[key] for key in SCALARS}


def table_grids(config: TablesConfig) -> list[tuple[str, int, str | None]]:
    """``(kind, H, layout source)`` of each table of a scenario: the main one, then the appendix's."""
    main_source = None if config.layout_source == "all" else config.layout_source
    appendix_source = None if config.appendix_source == "all" else config.appendix_source
    return [("main", config.train.history, main_source)] + [("appendix", h, appendix_source) for h in config.appendix_histories]


def check_table_sources(config: TablesConfig, demos: DemoSet) -> None:
    """A clear error, naming the option, for tables whose layouts the demonstrations lack
    (the appendix's default is Synthetic, which procedural demonstrations do not hold)."""
    wanted = [("--layout-source", config.layout_source, True),
              ("--appendix-source", config.appendix_source, bool(config.appendix_histories))]
    for flag, source, used in wanted:
        if used and source != "all" and source not in demos.layout_sources:
            extra = " or --appendix-histories '' (no appendix tables)" if flag == "--appendix-source" else ""
            raise ValueError(f"{flag} {source}: the demonstrations hold no episodes from it (they hold "
                             f"{', '.join(demos.layout_sources)}): give {flag} all or one of those{extra}")


def table_cells(config: TablesConfig, out: Path) -> list[TableCell]:
    """Every cell of the grid, in the order :func:`tables` runs them (the launcher's tasks too)."""
    cells = []
    for scenario in config.scenarios:
        for kind, history, source in table_grids(config):
            for arch, J, seed in itertools.product(config.architectures, config.n_neighbours, config.seeds):
                run_dir = out / "runs" / f"{scenario}_{kind}_{arch}_J{J}_H{history}_seed{seed}"
                run = dataclasses.replace(config.train.for_architecture(arch), scenario=scenario, n_neighbours=J,
                                          history=history, seed=seed, out_dir=str(run_dir))
                cells.append(TableCell(scenario, kind, source, run))
    return cells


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


def _table_sections(config: TablesConfig, runs: dict, scenario: str, label: str, history: int,
                    source: str | None) -> list[str]:
    where = "" if source is None else f", {source} layouts"
    sections = [f"## {label}: {scenario} scenario, H={history}{where}"]
    if not label.startswith("Table A"):
        sections.append("Cells: ours (the paper's in parentheses).")
    grid = (runs, config.architectures, config.n_neighbours, history)
    sections.append(_markdown_table("Model (mAP: mean average precision)", "map", *grid, False))
    sections.append(_markdown_table("Model (mean per-class recall: the paper's \"mAP\")", "mean_recall", *grid,
                                    False, scenario))
    sections.append(_markdown_table("Model (cross-entropy)", "cross_entropy", *grid, True, scenario))
    sections.append(_markdown_table("Model (gap to expert CE)", "gap_to_expert", *grid, False))
    return sections


def _appendix_side_by_side(config: TablesConfig, tables_of: dict, scenario: str, label: str,
                           source: str | None) -> list[str]:
    """The appendix's H values next to each other, as the paper prints them: a column per
    (J, H), each cell ``mAP / cross-entropy``."""
    columns = [(j, h) for j in config.n_neighbours for h in config.appendix_histories]
    where = "" if source is None else f", {source} layouts"
    lines = ["| model | " + " | ".join(f"J={j}, H={h}" for j, h in columns) + " |",
             "|" + "---|" * (len(columns) + 1)]
    for arch in config.architectures:
        cells = []
        for j, h in columns:
            rows = tables_of.get((scenario, "appendix", h, source), {}).get((arch, j, h), [])
            cells.append(f"{_cell([r['map'] for r in rows])} / {_cell([r['cross_entropy'] for r in rows])}"
                         if rows else "–")
        lines.append(f"| {TABLE_NAMES.get(arch, arch)} | " + " | ".join(cells) + " |")
    return [f"## {label}, side by side: {scenario} scenario{where} (mAP / cross-entropy)", "\n".join(lines)]


def tables(
    demos: DemoSet | str | os.PathLike[str], config: TablesConfig, out_dir: str | os.PathLike[str],
    skip_cells: Collection[str] = frozenset(),
) -> dict[str, Any]:
    """Regenerate Tables 1 and 2 (and the appendix tables) as Markdown.

    Every (scenario, architecture, J, H, seed) cell (:func:`table_cells`) is a
    :func:`two_fold_evaluate` run stored under ``out_dir/runs/...``: killed runs resume and
    finished ones are reused, so a large grid can be run (and extended) in pieces, or its
    cells run elsewhere first (``mgpi_agent.grids.run_tables``). Cells named in
    ``skip_cells`` (the launcher's failed ones) are left out of the tables.

    Returns:
        ``{"markdown": str, "runs": [...]}``; the Markdown is also written to
        ``out_dir/tables.md`` and the numbers to ``out_dir/tables.json``.
    """
    demo_set = demos if isinstance(demos, DemoSet) else load_demonstrations(demos)
    check_table_sources(config, demo_set)
    out = Path(out_dir)
    base = config.train
    sections: list[str] = [
        "# Action prediction (two-fold cross-validation by layout)",
        f"Seeds {list(config.seeds)}; {base.epochs} epochs, batch {base.batch_size}, "
        f"Adam step {base.learning_rate:g}, "
        f"samples/epoch {base.samples_per_epoch or 'all'}; {len(demo_set)} episodes from "
        f"{', '.join(demo_set.layout_sources)}. Cells: mean ± std over seeds.",
    ]
    records: list[dict[str, Any]] = []
    tables_of: dict[tuple[str, str, int, str | None], dict[tuple[str, int, int], list[dict[str, Any]]]] = {}
    for cell in table_cells(config, out):
        runs = tables_of.setdefault((cell.scenario, cell.kind, cell.train.history, cell.layout_source), {})
        if cell.key in skip_cells:
            continue
        summary = cell.run(demo_set)
        runs.setdefault((cell.train.architecture, cell.train.n_neighbours, cell.train.history), []).append(summary)
        records.append({"scenario": cell.scenario, "table": cell.kind, "architecture": cell.train.architecture,
                        "n_neighbours": cell.train.n_neighbours, "history": cell.train.history,
                        "seed": cell.train.seed, "layout_source": cell.layout_source or "all", **summary})
    for (scenario, kind, history, source), runs in tables_of.items():
        number = ("static", "dynamic").index(scenario) + 1  # the paper's: Table 1 static, Table 2 dynamic
        label = f"Table {number}" if kind == "main" else f"Table A{number}"
        sections += _table_sections(config, runs, scenario, label, history, source)
        if kind == "appendix" and history == config.appendix_histories[-1]:
            sections += _appendix_side_by_side(config, tables_of, scenario, f"Table A{number}", source)
    markdown = "\n\n".join(sections) + "\n"
    write_text(out / "tables.md", markdown)
    payload = {"markdown": markdown, "runs": records, "config": dataclasses.asdict(config)}
    write_json(out / "tables.json", payload)
    return payload