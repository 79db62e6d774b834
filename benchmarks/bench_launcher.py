"""Wall time of one `mgpi tables` grid through each launcher, and the time of a paper-size cell.

    python benchmarks/bench_launcher.py [--grid tiny|medium] [--no-ray] [--paper-cell]

Launchers: ``local --workers 1`` (today's default: cells one after another, in one
process, torch's default threads), the same with one torch thread (``--cpus-per-task 1``:
separates the gain of running cells side by side from that of one thread per
process on a busy machine), ``local --workers 2`` (a spawned pool, one torch
thread per worker), ``ray`` (a local Ray instance started by the command, one CPU per
task). Each runs the SAME grid, from nothing, as a separate ``mgpi tables`` process
(interpreter start and imports included, as a user would see it); the table gives
the wall time, the ratio to ``--workers 1`` and the sum of the cells' own times.

``--paper-cell`` also times one epoch of a reduced cell per architecture (J=12,
H=15, ``--cell-samples`` samples, one torch thread as a Ray task with one CPU has)
and the evaluation of a test set, and extrapolates to a paper-size cell:
``epochs x S / train rate + S / eval rate`` (two folds: each trains on one half of
the scenario's ``S`` samples for ``epochs`` epochs and is tested on the other half,
so together they train ``epochs x S`` samples and test ``S``). ``S`` is counted from
the paper's layouts (100 of each data set, T=600) when ``SOCIAL_PARTY_DATA`` is set.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

from mgpi_agent.demonstrations import (
    PRESETS,
    DemoConfig,
    layout_indices,
    load_demonstrations,
    simulate,
)

GRIDS = {  # (architectures, samples per epoch, epochs, procedural layouts, steps of the demonstrations)
    "tiny": ("sso,mgpi", 512, 1, 4, 40),  # the grid and demonstrations of tests/test_launch.py
    "medium": ("nso,sso,eqpool,mgpi", 8192, 3, 8, 150),  # cells of tens of seconds
}


def grid_command(demos: Path, out: Path, grid: str, launcher: list[str]) -> list[str]:
    architectures, samples, epochs, _, _ = GRIDS[grid]
    return [sys.executable, "-m", "mgpi_agent.cli", "tables", "--demos", str(demos), "--out", str(out),
            "--scenarios", "static", "--architectures", architectures, "--neighbours", "2",
            "--history", "4", "--appendix-histories", "", "--epochs", str(epochs), "--batch-size", "256",
            "--samples-per-epoch", str(samples), "--device", "cpu", "--json", str(out / "payload.json"),
            *launcher]


def time_launchers(demos: Path, work: Path, grid: str, with_ray: bool) -> list[tuple[str, float, float]]:
    variants = [("local --workers 1", ["--launcher", "local", "--workers", "1"]),
                ("local --workers 1 --cpus-per-task 1", ["--launcher", "local", "--workers", "1",
                                                         "--cpus-per-task", "1"]),
                ("local --workers 2", ["--launcher", "local", "--workers", "2"])]
    if with_ray:
        variants.append(("ray (local instance, 1 CPU per task)", ["--launcher", "ray"]))
    rows = []
    for k, (name, launcher) in enumerate(variants):
        out = work / f"grid{k}"
        out.mkdir(parents=True)
        started = time.perf_counter()
        subprocess.run(grid_command(demos, out, grid, launcher), check=True, capture_output=True, text=True)
        wall = time.perf_counter() - started
        cells = json.loads((out / "payload.json").read_text())["launch"]["seconds"]
        rows.append((name, wall, sum(cells.values())))
    return rows


def time_startup(with_ray: bool) -> list[tuple[str, float]]:
    """Seconds of two trivial tasks (``len``) on a pool of two and on a local Ray instance."""
    from mgpi_agent.launch import LaunchConfig, Task, run_tasks

    tasks = [Task("a", len, ("x",)), Task("b", len, ("yy",))]
    launches = [("pool of 2", LaunchConfig(workers=2))]
    if with_ray:
        launches.append(("local Ray instance", LaunchConfig(launcher="ray")))
    rows = []
    for name, launch in launches:
        started = time.perf_counter()
        run_tasks(tasks, launch)
        rows.append((name, time.perf_counter() - started))
    return rows


def paper_samples(data_dir: str | None) -> int | None:
    """Samples per scenario of the paper's demonstrations (None: the data sets are not here)."""
    from social_party_env.layouts import make_layout_source

    if not (data_dir or os.environ.get("SOCIAL_PARTY_DATA")):
        return None
    config = PRESETS["paper"]
    total = 0
    for source_name, count in config.layouts:
        source = make_layout_source(source_name, data_dir=data_dir)
        total += sum(source[i].n_agents for i in layout_indices(len(source), count)) * config.steps
    return total


def time_cell(demos: Path, architecture: str, samples: int) -> tuple[float, float]:
    """(training samples/s, evaluation samples/s) of ``architecture`` at J=12, H=15, one thread."""
    from mgpi_agent.evaluate import evaluate

    from mgpi_agent.train import TrainConfig, train

    config = TrainConfig(architecture=architecture, n_neighbours=12, history=15, epochs=1,
                         samples_per_epoch=samples, device="cpu", progress=False)
    result = train(config, str(demos))
    row = result.history[-1]
    started = time.perf_counter()
    metrics = evaluate(result.model, load_demonstrations(demos, scenario="static"), 12, 15)
    return row["samples"] / row["seconds"], metrics["n_samples"] / (time.perf_counter() - started)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--grid", choices=sorted(GRIDS), default="tiny")
    parser.add_argument("--no-ray", action="store_true", help="skip the Ray launcher")
    parser.add_argument("--paper-cell", action="store_true", help="also extrapolate a paper-size cell")
    parser.add_argument("--cell-samples", type=int, default=8192, help="samples of the timed epoch")
    parser.add_argument("--data-dir", default=None, help="data sets (default: $SOCIAL_PARTY_DATA)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        architectures, samples, epochs, layouts, steps = GRIDS[args.grid]
        demos = simulate(DemoConfig(layouts=(("procedural", layouts),), scenarios=("static",), steps=steps,
                                    seed=5), work / "demos", progress=False)
        rows = time_launchers(demos, work, args.grid, with_ray=not args.no_ray)
        cells = len(architectures.split(","))
        print(f"`mgpi tables` grid '{args.grid}': {cells} cells (static, J=2, H=4, {epochs} epoch(s) of "
              f"up to {samples} samples, two folds each, {layouts} procedural layouts x {steps} steps), "
              f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at the end\n")
        print("| launcher | wall time | x workers 1 | sum of cell times |\n|---|---|---|---|")
        for name, wall, cell_sum in rows:
            print(f"| {name} | {wall:.1f} s | {rows[0][1] / wall:.2f} | {cell_sum:.1f} s |")
        startup = ", ".join(f"{name} {seconds:.1f} s" for name, seconds in time_startup(not args.no_ray))
        print(f"\nStart-up cost, two trivial tasks: {startup}")
        if args.paper_cell:
            paper_cell(work, args)


def paper_cell(work: Path, args: argparse.Namespace) -> None:
    torch.set_num_threads(1)
    demos = simulate(DemoConfig(layouts=(("procedural", 8),), scenarios=("static",), steps=150, seed=0),
                     work / "cell_demos", progress=False)
    counted = paper_samples(args.data_dir)
    S = counted or 1_400_000
    where = "counted from the paper's layouts" if counted else "about (no data sets found)"
    print(f"\nPaper-size cell: S = {S:,} samples per scenario ({where}), 30 epochs, one torch thread\n")
    print("| architecture | train samples/s | eval samples/s | one epoch of S | one cell (2 folds x 30 epochs) |")
    print("|---|---|---|---|---|")
    for architecture in ("nso", "sso", "eqpool", "socpool", "mgpi"):
        train_rate, eval_rate = time_cell(demos, architecture, args.cell_samples)
        cell = 30 * S / train_rate + S / eval_rate
        print(f"| {architecture} | {train_rate:,.0f} | {eval_rate:,.0f} | {S / train_rate / 60:.1f} min | "
              f"{cell / 3600:.1f} h |")


if __name__ == "__main__":
    main()
