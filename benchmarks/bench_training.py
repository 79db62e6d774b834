"""Training and inference speed of MGpi (J=12, H=15), against torch.matmul on the same machine.

    python benchmarks/bench_training.py [--device cpu|cuda] [--batches 4] [--threads N]
    python benchmarks/bench_training.py --main-job --batches 60 --threads 1 --scenario static

Prints a Markdown table: training samples/s (window building + forward + backward +
Adam) with the conversational encoder shared per person (the default path) and per
(observer, neighbour) pair; the model's FLOPs per sample and the achieved FLOP/s as a
fraction of a plain ``torch.matmul`` of the GRUs' hidden-projection shape
``(rows, 64) @ (64, 192)``; inference agent-steps/s of a closed-loop policy call
(12 agents' flat observations in one forward pass).
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from mgpi_agent.data import WindowDataset
from mgpi_agent.demonstrations import DemoConfig, load_demonstrations, simulate
from mgpi_agent.models import ModelConfig, build_model, count_flops_per_sample
from social_party_env import social_party_v0


def demo_set(folder: Path, scenario: str):
    config = DemoConfig(layouts=(("procedural", 8),), scenarios=(scenario,), steps=150, seed=0)
    simulate(config, folder, progress=False)
    return load_demonstrations(folder, scenario=scenario)


def synchronize(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def time_training(model, dataset: WindowDataset, batch_size: int, batches: int, shared: bool, device,
                  weight_average: float = 0.0) -> tuple[float, float]:
    """(samples/s, mean real neighbours per sample) over ``batches`` after one warm-up batch;
    with ``weight_average`` every step also updates the weights' moving average, as
    ``TrainConfig.weight_average`` does (torch's ``AveragedModel``)."""
    from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    averaged = AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(weight_average)) if weight_average else None
    generator = torch.Generator().manual_seed(0)
    iterator = dataset.window_batches(batch_size, generator=generator)
    samples, neighbours, elapsed = 0, 0.0, 0.0
    for k in range(batches + 1):
        synchronize(device)
        start = time.perf_counter()
        batch = next(iterator)
        if shared:
            logits = batch.logits(model)
        else:  # same samples, C encoded once per (observer, neighbour) pair
            logits = model(batch.observation)[batch.valid]
        loss = F.cross_entropy(logits, batch.real_target)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        if averaged is not None:
            averaged.update_parameters(model)
        synchronize(device)
        if k:  # the first batch warms up allocators and kernels
            elapsed += time.perf_counter() - start
            samples += batch.size
            neighbours += float(batch.observation.mask[batch.valid].sum())
    return samples / elapsed, neighbours / samples


def time_matmul(rows: int, device, repeats: int = 20) -> float:
    """FLOP/s of ``(rows, 64) @ (64, 192)``, the GRU hidden projection of a batch."""
    a = torch.randn(rows, 64, device=device)
    b = torch.randn(64, 192, device=device)
    torch.matmul(a, b)
    synchronize(device)
    start = time.perf_counter()
    for _ in range(repeats):
        torch.matmul(a, b)
    synchronize(device)
    return 2 * rows * 64 * 192 * repeats / (time.perf_counter() - start)


def time_inference(model, device, calls: int = 200) -> float:
    """Agent-steps/s of one batched forward pass over 12 agents' flat observations."""
    from social_party_env.layouts import ProceduralLayouts

    bank = ProceduralLayouts(n_layouts=2000, seed=0)
    layout = next(bank[k] for k in range(len(bank)) if bank[k].n_agents == 12)
    env = social_party_v0.parallel_env(scenario="dynamic", layouts=[layout])
    observations, _ = env.reset(seed=0)
    flat = torch.as_tensor(np.stack(list(observations.values())), device=device)
    with torch.no_grad():
        model(env.observation_layout.split(flat))
        synchronize(device)
        start = time.perf_counter()
        for _ in range(calls):
            model(env.observation_layout.split(flat))
        synchronize(device)
    return calls * flat.shape[0] / (time.perf_counter() - start)


def main_job_shapes(demos, device, batches: int) -> None:
    """Training samples/s at the main job's shape (batch 128, ``mgpi run``) for J = 4 and the
    job's J, at 64 and 32 GRU units, against J = 4 with 64 units in the same run: why the main
    job's 32 units buy its J and its DAgger samples in the five minutes (docs/closed_loop.md,
    "The main job's J, width and rounds")."""
    from mgpi_agent.quickstart import MAIN_JOB_TRAINING

    shapes = [(4, 64), (4, 32)]
    if MAIN_JOB_TRAINING.n_neighbours != 4:
        shapes += [(MAIN_JOB_TRAINING.n_neighbours, 64), (MAIN_JOB_TRAINING.n_neighbours, 32)]
    rates = {}
    for n_neighbours, hidden in shapes:
        dataset = WindowDataset(demos, n_neighbours=n_neighbours, history=15, device=device)
        torch.manual_seed(0)
        model = build_model(ModelConfig(architecture="mgpi", n_actions=dataset.n_actions, hidden_size=hidden)).to(device)
        rates[n_neighbours, hidden], _ = time_training(model, dataset, 128, batches, True, device)
    job = (MAIN_JOB_TRAINING.n_neighbours, MAIN_JOB_TRAINING.hidden_size)
    if MAIN_JOB_TRAINING.weight_average:  # the job's own training: the average updated every step
        dataset = WindowDataset(demos, n_neighbours=job[0], history=15, device=device)
        torch.manual_seed(0)
        model = build_model(ModelConfig(architecture="mgpi", n_actions=dataset.n_actions, hidden_size=job[1])).to(device)
        rates["average"], _ = time_training(model, dataset, 128, batches, True, device, MAIN_JOB_TRAINING.weight_average)
    print(f"MGpi at the main job's shape: H=15, batch 128 (the job: J={job[0]}, {job[1]} units, weights "
          f"averaged with decay {MAIN_JOB_TRAINING.weight_average:g})\n")
    print("| J | GRU units | training samples/s | against J=4, 64 units |")
    print("|---|---|---|---|")
    for key, rate in rates.items():
        n_neighbours, hidden = job if key == "average" else key
        units = f"{hidden}, weights averaged" if key == "average" else hidden
        print(f"| {n_neighbours} | {units} | {rate:,.0f} | {rate / rates[4, 64]:.2f}x |")
    if "average" in rates:
        print(f"\nthe average's cost: {rates[job] / rates['average']:.2f}x the time of a step without it")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--batch-size", type=int, default=4096, help="samples per training batch")
    parser.add_argument("--batches", type=int, default=4, help="timed batches per row")
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    parser.add_argument("--scenario", default="dynamic", choices=["static", "dynamic"])
    parser.add_argument("--main-job", action="store_true",
                        help="only the main job's shape (batch 128): J=4 and the job's J at 64 and 32 GRU units")
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    with tempfile.TemporaryDirectory() as folder:
        demos = demo_set(Path(folder), args.scenario)
    if args.main_job:
        main_job_shapes(demos, device, args.batches)
        return
    dataset = WindowDataset(demos, n_neighbours=12, history=15, device=device)
    config = ModelConfig(architecture="mgpi", n_actions=dataset.n_actions)
    torch.manual_seed(0)
    model = build_model(config).to(device)

    shared_rate, real_neighbours = time_training(model, dataset, args.batch_size, args.batches, True, device)
    pair_rate, _ = time_training(model, dataset, args.batch_size, args.batches, False, device)
    model_flops = count_flops_per_sample(config, round(real_neighbours), 15)
    rows = round(args.batch_size * real_neighbours)
    matmul = time_matmul(rows, device)
    achieved = 3 * model_flops * shared_rate  # forward + backward ~ 3x forward
    achieved_pairs = 3 * model_flops * pair_rate
    inference = time_inference(model.eval(), device)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # small batches: one thread avoids oversubscription
    inference_one_thread = time_inference(model, device) if device.type == "cpu" else inference
    torch.set_num_threads(threads)

    name = torch.cuda.get_device_name(device) if device.type == "cuda" else (platform.processor() or platform.machine())
    print(f"device: {device} ({name}), torch {torch.__version__}, threads {torch.get_num_threads()}")
    print(f"MGpi, J=12 (mean {real_neighbours:.1f} real neighbours), H=15, A={dataset.n_actions}, batch {args.batch_size}\n")
    print("| measure | value |")
    print("|---|---|")
    print(f"| training samples/s, C shared per person (default) | {shared_rate:,.0f} |")
    print(f"| training samples/s, C per (observer, neighbour) pair | {pair_rate:,.0f} |")
    print(f"| speed-up of sharing | {shared_rate / pair_rate:.2f}x |")
    print(f"| model FLOPs per sample (forward, per-pair count) | {model_flops / 1e6:.2f} M |")
    print(f"| torch.matmul ({rows}, 64) @ (64, 192) | {matmul / 1e9:.1f} GFLOP/s |")
    print(f"| achieved model FLOP/s, shared / per pair | {achieved / 1e9:.1f} / {achieved_pairs / 1e9:.1f} GFLOP/s |")
    print(f"| fraction of matmul, shared / per pair | {achieved / matmul:.0%} / {achieved_pairs / matmul:.0%} |")
    print(f"| inference agent-steps/s (12 agents per forward) | {inference:,.0f} |")
    print(f"| inference agent-steps/s, one CPU thread | {inference_one_thread:,.0f} |")
    print(f"| one epoch of 1.4 M samples (paper-size, one scenario) | {1.4e6 / shared_rate / 60:.0f} min |")


if __name__ == "__main__":
    main()
