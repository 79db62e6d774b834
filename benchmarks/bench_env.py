"""Env speed: agent-steps/s of parallel_env and vector_env, against MPE's simple_spread_v3 in the same run.

    python benchmarks/bench_env.py [--steps 2000] [--batch 256] [--device cuda]
    python benchmarks/bench_env.py --scaling --figure docs/figures/env_scaling.png
    python benchmarks/bench_env.py --demonstrations

Prints Markdown tables. The reference (mpe2's simple_spread_v3, 10 agents, random
actions, the best of three runs) runs in the same process so that the ratio is meaningful
on a noisy machine;
it comes with the ``bench`` extra (``pip install -e ".[bench]"``), and without it the
benchmark stops with that command instead of printing a table without its reference.
Everything runs on one CPU thread (torch's and BLAS's thread pools are pinned to one),
so "per core" figures are per core; ``--device cuda`` adds the torch rows on the GPU.

The observation columns: bytes of observations produced per second, against a plain
streaming copy of an array of the same size measured in the same run (the memory
bandwidth the observation can at best reach).
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_name, "1")  # one core, before NumPy and torch start their pools

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from social_party_env import Layout, social_party_v0  # noqa: E402
from social_party_env.layouts import ProceduralLayouts  # noqa: E402


def fixed_size_layouts(n_people: int, count: int = 20) -> list[Layout]:
    """Procedural scenes with exactly ``n_people`` people (kept from the generator's bank)."""
    bank = ProceduralLayouts(n_layouts=5000, seed=0)
    chosen = [bank[k] for k in range(len(bank)) if bank[k].n_agents == n_people][:count]
    if not chosen:
        raise RuntimeError(f"no procedural layout with {n_people} people")
    return chosen


def time_social_party(n_people: int, policy: str, steps: int, scenario: str) -> float:
    """Agent-steps/s of ``parallel_env``."""
    env = social_party_v0.parallel_env(scenario=scenario, layouts=fixed_size_layouts(n_people), max_cycles=600)
    rng = np.random.default_rng(0)
    _, infos = env.reset(seed=0)
    start = time.perf_counter()
    for _ in range(steps):
        if not env.agents:
            _, infos = env.reset()
        if policy == "expert":
            actions = {a: infos[a]["expert_action"] for a in env.agents}
        else:
            actions = dict(zip(env.agents, rng.integers(0, env.n_actions, len(env.agents)).tolist()))
        _, _, _, _, infos = env.step(actions)
    return steps * n_people / (time.perf_counter() - start)


def time_vector(n_people: int, policy: str, batch: int, steps: int, scenario: str, backend: str = "numpy",
                device: str | None = None) -> tuple[float, float, int]:
    """(agent-steps/s, observation bytes/s, bytes of one step's observations) of ``vector_env``."""
    env = social_party_v0.vector_env(batch, scenario=scenario, layouts=fixed_size_layouts(n_people),
                                     max_cycles=600, backend=backend, device=device)
    rng = np.random.default_rng(0)
    observations, infos = env.reset(seed=0)
    step_bytes = observations.numel() * 4 if backend == "torch" else observations.nbytes
    random = rng.integers(0, env.n_actions, (steps, batch, env.max_agents))
    env.step(infos["expert_action"])  # warm-up (allocations, CUDA kernels)
    _synchronise(device)
    start = time.perf_counter()
    for t in range(steps):
        actions = infos["expert_action"] if policy == "expert" else random[t]
        observations, _, _, _, infos = env.step(actions)
    _synchronise(device)
    elapsed = time.perf_counter() - start
    return steps * batch * n_people / elapsed, steps * step_bytes / elapsed, step_bytes


def _synchronise(device: str | None) -> None:
    if device is not None and str(device).startswith("cuda"):
        import torch

        torch.cuda.synchronize()


def copy_bandwidth(n_bytes: int, repeats: int = 20) -> float:
    """Bytes/s of a plain streaming copy of an ``n_bytes`` float32 array (the ceiling)."""
    source = np.ones(n_bytes // 4, dtype=np.float32)
    target = np.empty_like(source)
    np.copyto(target, source)
    start = time.perf_counter()
    for _ in range(repeats):
        np.copyto(target, source)
    return repeats * n_bytes / (time.perf_counter() - start)


class MissingReference(RuntimeError):
    """The reference env of the ratio column is not installed."""


def time_simple_spread(steps: int) -> float:
    """Agent-steps/s of mpe2's simple_spread_v3 with 10 agents and random actions."""
    try:
        from mpe2 import simple_spread_v3
    except ImportError as error:
        raise MissingReference(
            "bench_env.py compares against mpe2's simple_spread_v3, and mpe2 is not installed: "
            "pip install -e '.[bench]'"
        ) from error
    env = simple_spread_v3.parallel_env(N=10, max_cycles=25)
    env.reset(seed=0)
    for agent in env.possible_agents:
        env.action_space(agent).seed(0)
    start = time.perf_counter()
    for _ in range(steps):
        if not env.agents:
            env.reset()
        env.step({a: env.action_space(a).sample() for a in env.agents})
    return steps * 10 / (time.perf_counter() - start)


def _torch_available() -> bool:
    try:
        import torch

        torch.set_num_threads(1)
        return True
    except ImportError:
        return False


def speed_table(args: argparse.Namespace, reference: float) -> None:
    print("| env | parties | agents | actions | agent-steps/s | x simple_spread | observations GB/s | x copy bandwidth |")
    print("|---|---|---|---|---|---|---|---|")
    print(f"| mpe2 simple_spread_v3 | 1 | 10 | random | {reference:,.0f} | 1.00 | | |")
    for policy in ("expert", "random"):
        rate = time_social_party(12, policy, args.steps, args.scenario)
        print(f"| parallel_env | 1 | 12 | {policy} | {rate:,.0f} | {rate / reference:.2f} | | |")
    rows = [("numpy", None, args.batch)]
    if _torch_available():
        rows.append(("torch", "cpu", args.batch))
        if args.device and args.device.startswith("cuda"):
            rows.append(("torch", args.device, args.cuda_batch))
    steps = max(5, args.steps // 50)
    for backend, device, batch in rows:
        for policy in ("expert", "random"):
            rate, obs_bytes, step_bytes = time_vector(12, policy, batch, steps, args.scenario, backend, device)
            ceiling = copy_bandwidth(step_bytes) if device in (None, "cpu") else None
            name = f"vector_env {backend}" + (f" {device}" if device else "")
            ratio = f"{obs_bytes / ceiling:.2f}" if ceiling else "n/a (GPU)"
            print(f"| {name} | {batch} | 12 | {policy} | {rate:,.0f} | {rate / reference:.2f} | "
                  f"{obs_bytes / 1e9:.2f} | {ratio} |")


def scaling(args: argparse.Namespace, reference: float) -> None:
    batches = [1, 4, 16, 64, 256, 1024, 4096][: args.max_batch_power + 1]
    backends = [("numpy", None)] + ([("torch", "cpu")] if _torch_available() else [])
    if args.device and args.device.startswith("cuda") and _torch_available():
        backends.append(("torch", args.device))
    curves: dict[str, list[float]] = {}
    print(f"mpe2 simple_spread_v3 (N=10, random actions), same run: {reference:,.0f} agent-steps/s\n")
    print("| parties B | " + " | ".join(f"{b} {d or ''} agent-steps/s" for b, d in backends) + " |")
    print("|---|" + "---|" * len(backends))
    for batch in batches:
        steps = max(3, min(200, 20_000 // (batch * 12)))
        row = []
        for backend, device in backends:
            rate, _, _ = time_vector(12, "expert", batch, steps, args.scenario, backend, device)
            curves.setdefault(f"{backend} {device or 'cpu'}", []).append(rate)
            row.append(f"{rate:,.0f}")
        print(f"| {batch} | " + " | ".join(row) + " |")
    if args.figure:
        _scaling_figure(args.figure, batches, curves, reference)


def _scaling_figure(path: str, batches: list[int], curves: dict[str, list[float]], reference: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(6.4, 4.2), dpi=120)
    for name, rates in curves.items():
        axes.plot(batches[: len(rates)], rates, marker="o", label=f"vector_env, {name}")
    axes.axhline(reference, color="grey", linestyle="--", label="mpe2 simple_spread_v3 (N=10), same run")
    axes.axhline(100 * reference, color="grey", linestyle=":", label="100x simple_spread")
    axes.set_xscale("log", base=2)
    axes.set_yscale("log")
    axes.set_xlabel("parties stepped as one batch (B)")
    axes.set_ylabel("agent-steps per second, one CPU core")
    axes.set_title("social_party_v0.vector_env, 12 people per party, expert actions")
    axes.grid(True, which="both", alpha=0.3)
    axes.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path)
    print(f"\nfigure: {path}")


def demonstrations(args: argparse.Namespace) -> None:
    """Seconds to record the paper-size set of one layout source: 100 layouts x 600 steps per
    scenario, batched (as ``mgpi simulate`` does) against one episode at a time."""
    from mgpi_agent.demonstrations import SIMULATE_BATCH
    from mgpi_agent.recorder import record_expert_episodes
    from social_party_env import WorldParams

    layouts = ProceduralLayouts(n_layouts=100, seed=0)
    print("| scenario | episodes x steps | batched (s) | one at a time (s) | speed-up |")
    print("|---|---|---|---|---|")
    for scenario in ("static", "dynamic"):
        params = WorldParams(scenario=scenario)
        count = args.demo_layouts
        start = time.perf_counter()
        for first in range(0, count, SIMULATE_BATCH):
            chunk = range(first, min(count, first + SIMULATE_BATCH))
            record_expert_episodes([layouts[k] for k in chunk], params, list(chunk), 600)
        batched = time.perf_counter() - start
        start = time.perf_counter()
        for k in range(args.demo_single):
            record_expert_episodes([layouts[k]], params, [k], 600)
        single = (time.perf_counter() - start) * count / args.demo_single
        print(f"| {scenario} | {count} x 600 | {batched:.1f} | {single:.1f} (from {args.demo_single}) | {single / batched:.1f} |")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=2000, help="parallel_env steps timed per row (vector rows: steps/50)")
    parser.add_argument("--scenario", default="dynamic", choices=["static", "dynamic"])
    parser.add_argument("--batch", type=int, default=256, help="parties of the vector_env rows")
    parser.add_argument("--device", default=None, help="also time torch on this device (e.g. cuda)")
    parser.add_argument("--cuda-batch", type=int, default=4096, help="parties of the CUDA row")
    parser.add_argument("--scaling", action="store_true", help="agent-steps/s against B = 1 .. 4096 instead")
    parser.add_argument("--max-batch-power", type=int, default=6, help="--scaling: B up to 4 ** this (6: 4096)")
    parser.add_argument("--figure", default=None, help="--scaling: write the curve to this PNG")
    parser.add_argument("--demonstrations", action="store_true", help="time the paper-size demonstration set instead")
    parser.add_argument("--demo-layouts", type=int, default=100)
    parser.add_argument("--demo-single", type=int, default=10, help="episodes timed one at a time (extrapolated)")
    args = parser.parse_args(argv)
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}, one thread")
    print(f"social_party_v0 {args.scenario}, rules paper, J=12, H=15\n")
    if args.demonstrations:
        demonstrations(args)
        return
    try:
        # the best of three runs: a reference slowed by another job's burst would inflate every ratio
        reference = max(time_simple_spread(max(args.steps // 5, 200)) for _ in range(3))
    except MissingReference as error:
        raise SystemExit(f"error: {error}") from None
    if args.scaling:
        scaling(args, reference)
    else:
        speed_table(args, reference)


if __name__ == "__main__":
    main()
