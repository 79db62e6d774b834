"""The experiment grids as independent tasks of :mod:`mgpi_agent.launch`.

Each grid is run in two passes, so the code that assembles its table stays as it was:

1. every cell that is not cached yet is submitted through the launcher; each task
   writes its run folder exactly where the sequential grid would have;
2. the grid's own function (:func:`mgpi_agent.evaluate.tables`,
   :func:`mgpi_agent.groups.protocols.run_protocols`) then runs as before and finds
   every finished cell in its cache.

So caching and resuming are the grids' own: a killed grid restarts only its
unfinished cells. A cell that fails is left out of the table (``tables``) and
reported, with its error, in one :class:`~mgpi_agent.launch.GridError` after the
others have finished.

The cell lists below mirror the loops of those functions (same run folders, same
configs); ``tests/test_launch.py`` checks that the second pass trains nothing.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mgpi_agent.demonstrations import (
    DemoConfig,
    DemoSet,
    load_demonstrations,
    plan_episodes,
    simulate,
)
from mgpi_agent.launch import GridError, LaunchConfig, Task, run_tasks, stderr_log

Log = Callable[[str], None]
EPISODES_PER_RAY_TASK = 10  # a paper-size episode (T=600) records in about a second

# --------------------------------------------------------------------------- demonstrations


def _record_episodes(config: DemoConfig, out: str, episodes: tuple[int, ...]) -> int:
    simulate(config, out, progress=False, episodes=frozenset(episodes))
    return len(episodes)


def simulate_spread(
    config: DemoConfig, out_dir: str | os.PathLike[str], launch: LaunchConfig,
    progress: bool = True, log: Log = stderr_log,
) -> Path:
    """:func:`~mgpi_agent.demonstrations.simulate` with the episodes spread over ``launch``.

    Episodes are independent (each is seeded from ``SeedSequence([seed, i])`` alone), so
    the files are byte for byte those of a sequential run. Tasks are runs of consecutive
    episodes of one (scenario, layout source), so each task builds its env once.
    """
    out = Path(out_dir).resolve()
    if launch.in_process:
        return simulate(config, out, progress=progress)
    simulate(config, out, progress=False, episodes=frozenset())  # checks the folder, writes the manifest
    todo = [item for item in plan_episodes(config) if not (out / item["file"]).exists()]
    if launch.launcher == "ray":  # the cluster's size is unknown here: small tasks spread on any
        per_task = EPISODES_PER_RAY_TASK
    else:  # about 4 tasks per worker: the pool stays busy to the end
        per_task = max(1, -(-len(todo) // (4 * launch.workers)))
    tasks = []
    for _, items in itertools.groupby(todo, key=lambda item: (item["scenario"], item["layout_source"])):
        items = [item["episode"] for item in items]
        for start in range(0, len(items), per_task):
            chunk = tuple(items[start : start + per_task])
            tasks.append(Task(f"episodes {chunk[0]}-{chunk[-1]}", _record_episodes, (config, str(out), chunk)))
    failures = {k: o.error for k, o in run_tasks(tasks, launch, log if progress else None).items() if not o.ok}
    if failures:
        raise GridError("demonstration chunks", failures)
    return simulate(config, out, progress=False)  # records nothing: every episode is there


# --------------------------------------------------------------------------- mgpi tables


@dataclasses.dataclass(frozen=True)
class TableCell:
    """One (scenario, table, architecture, J, H, seed) cell of :func:`mgpi_agent.evaluate.tables`."""

    run_dir: Path
    scenario: str
    layout_source: str | None
    train_config: Any  # mgpi_agent.train.TrainConfig

    @property
    def key(self) -> str:
        return self.run_dir.name


def table_cells(config: Any, out: Path) -> list[TableCell]:
    """Every cell of the ``TablesConfig`` grid (the loop of ``evaluate.tables``)."""
    from mgpi_agent.train import TrainConfig

    grids = [("main", config.history, None)]
    grids += [("appendix", h, config.appendix_layout_source) for h in config.appendix_histories]
    cells = []
    for scenario in config.scenarios:
        for kind, history, source in grids:
            for arch, J, seed in itertools.product(config.architectures, config.neighbours, config.seeds):
                run_dir = out / "runs" / f"{scenario}_{kind}_{arch}_J{J}_H{history}_seed{seed}"
                train_config = TrainConfig(
                    architecture=arch, scenario=scenario, n_neighbours=J, history=history,
                    batch_size=config.batch_size, epochs=config.epochs, seed=seed,
                    samples_per_epoch=config.samples_per_epoch, device=config.device,
                    learning_rate=config.learning_rate, out_dir=str(run_dir), progress=config.progress,
                )
                cells.append(TableCell(run_dir, scenario, source, train_config))
    return cells


def _cell_cached(cell: TableCell) -> bool:
    """Both folds finished with this config (what ``two_fold_evaluate`` would reuse)."""
    from mgpi_agent.train import RESULT_NAME

    for fold in (0, 1):
        path = cell.run_dir / f"fold{fold}" / RESULT_NAME
        if not path.is_file():
            return False
        cached = json.loads(path.read_text())
        expected = dataclasses.replace(cell.train_config, out_dir=str(cell.run_dir / f"fold{fold}"))
        if cached.get("config") != expected.to_dict() or not cached.get("test_metrics"):
            return False
    return True


def _subset(demos: DemoSet | str, scenario: str, source: str | None) -> DemoSet:
    demo_set = load_demonstrations(demos, scenario=scenario) if isinstance(demos, str) else demos
    demo_set = demo_set.select(scenario=scenario)
    return demo_set if source is None else demo_set.select(layout_sources=[source])


def _train_table_cell(cell: TableCell, demos: DemoSet | str) -> dict[str, float]:
    from mgpi_agent.evaluate import SCALARS, two_fold_evaluate

    result = two_fold_evaluate(cell.train_config.architecture, cell.train_config,
                               _subset(demos, cell.scenario, cell.layout_source))
    return {key: result[key] for key in SCALARS}


def run_tables(
    demos: DemoSet | str | os.PathLike[str], config: Any, out_dir: str | os.PathLike[str],
    launch: LaunchConfig, log: Log = stderr_log,
) -> dict[str, Any]:
    """:func:`mgpi_agent.evaluate.tables` with its cells run through ``launch``.

    The payload gains ``"launch"``: the cells submitted and the cells found cached.

    Raises:
        GridError: some cells failed; the tables are written without them.
    """
    from mgpi_agent.evaluate import tables

    out = Path(out_dir).resolve()
    if isinstance(demos, DemoSet):
        demo_set: DemoSet = demos
    else:
        demo_set = load_demonstrations(demos)
    # a folder travels to the workers as its path (each loads it), an in-memory set as itself
    shipped: DemoSet | str = str(Path(demos).resolve()) if not isinstance(demos, DemoSet) else demo_set
    cells = table_cells(config, out)
    todo = [cell for cell in cells if not _cell_cached(cell)]
    log(f"{len(cells)} cells, {len(cells) - len(todo)} cached, {len(todo)} to run {launch.describe()}")
    if launch.in_process:  # the set is already loaded here
        shipped = demo_set
    outcomes = run_tasks([Task(c.key, _train_table_cell, (c, shipped)) for c in todo], launch, log)
    failures = {key: o.error for key, o in outcomes.items() if not o.ok}
    payload = tables(demo_set, config, out, skip_cells=frozenset(failures))
    payload["launch"] = {"launcher": launch.describe(), "submitted": [c.key for c in todo],
                         "cached": len(cells) - len(todo),
                         "seconds": {key: o.seconds for key, o in outcomes.items()}}
    if failures:
        raise GridError("cells of the grid", failures)
    return payload


# --------------------------------------------------------------------------- mgpi groups table


def gate_cells(config: Any) -> list[tuple[str, list[tuple[str, int]], str, int, dict[str, Any]]]:
    """Every gate ``run_protocols`` trains: ``(run, sources, scenario, seed, metadata)``."""
    from mgpi_agent.groups.protocols import DATASETS

    cells = []
    for scenario in config.scenarios:
        if "label-free" in config.protocols:
            for seed in config.seeds:
                cells.append(("label-free", [("procedural", config.procedural_layouts)], scenario, seed,
                              {"protocol": "label-free"}))
        if "leave-one-out" in config.protocols:
            for seed, held in itertools.product(config.reference_seeds, DATASETS):
                sources = [(n, config.real_layouts) for n in DATASETS if n != held]
                if config.loo_procedural:
                    sources.append(("procedural", config.procedural_layouts))
                cells.append((f"leave-out-{held}", sources, scenario, seed,
                              {"protocol": "leave-one-out", "held_out": held}))
        if "paper" in config.protocols:
            for seed in config.reference_seeds:
                cells.append(("paper", [(n, config.real_layouts) for n in DATASETS], scenario, seed,
                              {"protocol": "paper"}))
    return cells


def _train_gate_cell(work: str, cell: tuple[Any, ...], config: Any) -> str:
    from mgpi_agent.groups.protocols import train_gate

    run, sources, scenario, seed, metadata = cell
    train_gate(Path(work), run, sources, scenario, seed, config, metadata)
    return f"{run}/{scenario}/seed{seed}"


def train_gates(config: Any, work: str | os.PathLike[str], launch: LaunchConfig, log: Log = stderr_log) -> None:
    """Train (or find cached) every gate of ``mgpi groups table`` through ``launch``.

    The demonstration folders are recorded first (their episodes spread the same way),
    so no two tasks record the same folder.

    Raises:
        GridError: some gates failed; the others are cached in ``work``.
    """
    work = Path(work).resolve()
    cells = gate_cells(config)
    for source, count in sorted({tuple(s) for cell in cells for s in cell[1]}):
        # the folder and config of groups.protocols.demo_folder (which records sequentially)
        folder = work / "demos" / f"{source}_{count}x{config.steps}_seed{config.demo_seed}"
        demo = DemoConfig(layouts=((source, count),), scenarios=("static", "dynamic"), steps=config.steps,
                          seed=config.demo_seed, data_dir=config.data_dir)
        simulate_spread(demo, folder, launch, progress=False, log=log)
    tasks = [Task(f"{c[0]}/{c[2]}/seed{c[3]}", _train_gate_cell, (str(work), c, config)) for c in cells]
    log(f"{len(tasks)} gates to train or reuse {launch.describe()}")
    failures = {key: o.error for key, o in run_tasks(tasks, launch, log).items() if not o.ok}
    if failures:
        raise GridError("gates of the table", failures)
