"""Env speed: parallel steps/s and agent-steps/s, against MPE's simple_spread_v3 in the same run.

    python benchmarks/bench_env.py [--steps 3000]

Prints a Markdown table. The reference (mpe2's simple_spread_v3, 10 agents, random
actions) runs in the same process so that the ratio is meaningful on a noisy machine;
it comes with the ``bench`` extra (``pip install -e ".[bench]"``), and without it the
benchmark stops with that command instead of printing a table without its reference.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from social_party_env import Layout, social_party_v0
from social_party_env.layouts import ProceduralLayouts


def fixed_size_layouts(n_people: int, count: int = 20) -> list[Layout]:
    """Procedural scenes with exactly ``n_people`` people (kept from the generator's bank)."""
    bank = ProceduralLayouts(n_layouts=5000, seed=0)
    chosen = [bank[k] for k in range(len(bank)) if bank[k].n_agents == n_people][:count]
    if not chosen:
        raise RuntimeError(f"no procedural layout with {n_people} people")
    return chosen


def time_social_party(n_people: int, policy: str, steps: int, scenario: str) -> tuple[float, float]:
    env = social_party_v0.parallel_env(
        scenario=scenario, layouts=fixed_size_layouts(n_people), n_neighbours=12, history=15, max_cycles=600
    )
    rng = np.random.default_rng(0)
    _, infos = env.reset(seed=0)
    done = 0
    start = time.perf_counter()
    while done < steps:
        if not env.agents:
            _, infos = env.reset()
        if policy == "expert":
            actions = {a: infos[a]["expert_action"] for a in env.agents}
        else:
            actions = dict(zip(env.agents, rng.integers(0, env.n_actions, len(env.agents)).tolist()))
        _, _, _, _, infos = env.step(actions)
        done += 1
    elapsed = time.perf_counter() - start
    return steps / elapsed, steps * n_people / elapsed


class MissingReference(RuntimeError):
    """The reference env of the ratio column is not installed."""


def time_simple_spread(steps: int) -> tuple[float, float]:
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
    done = 0
    start = time.perf_counter()
    while done < steps:
        if not env.agents:
            env.reset()
        env.step({a: env.action_space(a).sample() for a in env.agents})
        done += 1
    elapsed = time.perf_counter() - start
    return steps / elapsed, steps * 10 / elapsed


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=3000, help="parallel steps timed per row")
    parser.add_argument("--scenario", default="dynamic", choices=["static", "dynamic"])
    args = parser.parse_args(argv)
    try:
        reference = time_simple_spread(max(args.steps // 5, 200))
    except MissingReference as error:
        raise SystemExit(f"error: {error}") from None
    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}, one process")
    print(f"social_party_v0 {args.scenario}, J=12, H=15\n")
    print("| env | agents | actions | parallel steps/s | agent-steps/s | x simple_spread (agent-steps) |")
    print("|---|---|---|---|---|---|")
    print(f"| mpe2 simple_spread_v3 | 10 | random | {reference[0]:,.0f} | {reference[1]:,.0f} | 1.00 |")
    for n_people in (6, 12):
        for policy in ("expert", "random"):
            steps_s, agent_steps_s = time_social_party(n_people, policy, args.steps, args.scenario)
            ratio = f"{agent_steps_s / reference[1]:.2f}"
            print(f"| social_party_v0 | {n_people} | {policy} | {steps_s:,.0f} | {agent_steps_s:,.0f} | {ratio} |")


if __name__ == "__main__":
    main()
