"""The experiment grids as independent tasks of :mod:`mgpi_agent.launch`.

Each grid is run in two passes, so the code that assembles its table stays as it was:

1. every cell that is not cached yet is submitted through the launcher; each task
   writes its run folder exactly where the sequential grid would have;
2. the grid's own function (:func:`mgpi_agent.experiments.tables`,
   :func:`mgpi_agent.groups.protocols.run_protocols`) then runs as before and finds
   every finished cell in its cache.

So caching and resuming are the grids' own: a killed grid restarts only its
unfinished cells. A cell that fails is left out of the table (``tables``) and
reported, with its error, in one :class:`~mgpi_agent.launch.GridError` after the
others have finished.

The tables' cells are :func:`mgpi_agent.experiments.table_cells`, the list ``tables``
itself runs; the group gates' list below mirrors the loops of ``run_protocols`` (same
run folders, same configs); ``tests/test_launch.py`` checks that the second pass trains
nothing.
"""

from __future__ import annotations

import dataclasses
import itertools
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mgpi_agent.demonstrations import (
    DemoConfig,
    DemoSet,
    demo_folder,
    folder_lock,
    load_demonstrations,
    planned_todo,
    record_planned,
    simulate,
)
from mgpi_agent.errors import OtherRunError
from mgpi_agent.experiments import TableCell, check_table_sources, table_cells, tables
from mgpi_agent.launch import GridError, LaunchConfig, Task, run_tasks, stderr_log
from mgpi_agent.train import check_resumable, finished_result

Log = Callable[[str], None]
EPISODES_PER_RAY_TASK = 10  # a paper-size episode (T=600) records in about a second

# --------------------------------------------------------------------------- demonstrations


def _record_episodes(config: DemoConfig, out: str, items: tuple[dict[str, Any], ...]) -> int:
    record_planned(config, Path(out), items)
    return len(items)


def simulate_spread(
    config: DemoConfig, out_dir: str | os.PathLike[str], launch: LaunchConfig,
    progress: bool = True, log: Log = stderr_log,
) -> Path:
    """:func:`~mgpi_agent.demonstrations.simulate` with the episodes spread over ``launch``.

    Episodes are independent (each is seeded from ``SeedSequence([seed, i])`` alone), so
    the files are byte for byte those of a sequential run. This process holds the folder's
    lock while the tasks write; tasks are runs of consecutive episodes of one (scenario,
    layout source), so each task builds its layout source once.
    """
    if launch.in_process:
        return simulate(config, out_dir, progress=progress)
    out = demo_folder(out_dir).resolve()
    with folder_lock(out):
        todo = planned_todo(config, out)
        _record_spread(config, out, todo, launch, log if progress else None)
    return out


def _record_spread(config: DemoConfig, out: Path, todo: list[dict[str, Any]], launch: LaunchConfig,
                   log: Log | None) -> None:
    if launch.launcher == "ray":  # the cluster's size is unknown here: small tasks spread on any
        per_task = EPISODES_PER_RAY_TASK
    else:  # about 4 tasks per worker: the pool stays busy to the end
        per_task = max(1, -(-len(todo) // (4 * launch.workers)))
    tasks = []
    for _, group in itertools.groupby(todo, key=lambda item: (item["scenario"], item["layout_source"])):
        items = list(group)
        for start in range(0, len(items), per_task):
            chunk = tuple(items[start : start + per_task])
            name = f"episodes {chunk[0]['episode']}-{chunk[-1]['episode']}"
            tasks.append(Task(name, _record_episodes, (config, str(out), chunk)))
    failures = {k: o.error for k, o in run_tasks(tasks, launch, log).items() if not o.ok}
    if failures:
        raise GridError("demonstration chunks", failures)


# --------------------------------------------------------------------------- mgpi tables


def _cell_cached(cell: TableCell, demos: DemoSet) -> bool:
    """Both folds finished as this cell asks (what ``two_fold_evaluate`` would reuse)."""
    subset = cell.subset(demos)
    return all(
        finished_result(dataclasses.replace(cell.train, out_dir=str(Path(cell.train.out_dir) / f"fold{fold}")),
                        subset, fold) is not None
        for fold in (0, 1)
    )


def _refuse_other_runs(todo: list[TableCell], total: int, demos: DemoSet) -> None:
    """One :class:`OtherRunError` before anything runs when cells' folders hold other runs (the
    grid rerun with another option): every cell would fail, and the tables be rewritten empty."""
    refused = {}
    for cell in todo:
        subset = cell.subset(demos)
        for fold in (0, 1):
            try:
                check_resumable(dataclasses.replace(cell.train, out_dir=str(Path(cell.train.out_dir) / f"fold{fold}")),
                                subset, fold)
            except OtherRunError as error:
                refused[cell.key] = str(error)
                break
    if refused:
        first = next(iter(refused.values()))
        raise OtherRunError(f"{len(refused)} of the grid's {total} cells hold runs of other options, so nothing was "
                            f"run and the tables are as they were; the first: {first}")


def run_tables(
    demos: DemoSet | str | os.PathLike[str], config: Any, out_dir: str | os.PathLike[str],
    launch: LaunchConfig, log: Log = stderr_log,
) -> dict[str, Any]:
    """:func:`mgpi_agent.experiments.tables` with its cells run through ``launch``.

    The payload gains ``"launch"``: the cells submitted and the cells found cached.

    Raises:
        GridError: some cells failed; the tables are written without them.
    """
    out = Path(out_dir).resolve()
    if isinstance(demos, DemoSet):
        demo_set: DemoSet = demos
    else:
        demo_set = load_demonstrations(demos)
    # a folder travels to the workers as its path (each loads it), an in-memory set as itself
    shipped: DemoSet | str = str(Path(demos).resolve()) if not isinstance(demos, DemoSet) else demo_set
    check_table_sources(config, demo_set)
    cells = table_cells(config, out)
    todo = [cell for cell in cells if not _cell_cached(cell, demo_set)]
    _refuse_other_runs(todo, len(cells), demo_set)
    log(f"{len(cells)} cells, {len(cells) - len(todo)} cached, {len(todo)} to run {launch.describe()}")
    if launch.in_process:  # the set is already loaded here
        shipped = demo_set
    outcomes = run_tasks([Task(c.key, TableCell.run, (c, shipped)) for c in todo], launch, log)
    failures = {key: o.error for key, o in outcomes.items() if not o.ok}
    payload = tables(demo_set, config, out, skip_cells=frozenset(failures))
    payload["launch"] = {"launcher": launch.describe(), "submitted": [c.key for c in todo],
                         "cached": len(cells) - len(todo),
                         "seconds": {key: o.seconds for key, o in outcomes.items()}}
    if failures:
        error = GridError("cells of the grid", failures)
        error.payload = payload  # the finished cells' tables, for the command to print and save
        raise error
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
    from mgpi_agent.groups.protocols import demo_plan  # the groups' stack, only for this command

    work = Path(work).resolve()
    cells = gate_cells(config)
    for source, count in sorted({tuple(s) for cell in cells for s in cell[1]}):
        folder, demo = demo_plan(work, source, count, config)  # those the gates' tasks read
        simulate_spread(demo, folder, launch, progress=False, log=log)
    tasks = [Task(f"{c[0]}/{c[2]}/seed{c[3]}", _train_gate_cell, (str(work), c, config)) for c in cells]
    log(f"{len(tasks)} gates to train or reuse {launch.describe()}")
    failures = {key: o.error for key, o in run_tasks(tasks, launch, log).items() if not o.ok}
    if failures:
        raise GridError("gates of the table", failures)
