"""SB3's two paths to the env, side by side: SuperSuit's vector env vs the native adapter.

Run as ``python benchmarks/bench_sb3_adapters.py`` (``--help`` for options). For the same
parties (``--parties`` of 14 slots, ``history``, ``max_cycles``) it measures, alternating
the two paths ``--repeats`` times and keeping each one's best:

- ``step``: ``VecEnv.step`` with random actions (SB3 slots per second, padding included);
- ``ppo``: ``PPO.learn`` as ``examples/sb3_ppo.py`` sets it up (``n_steps=16``, one epoch,
  [128, 128] networks), in agent-steps per second, env and learning together.

The SuperSuit path is :func:`social_party_env.sb3_tools.supersuit_vec_env`
(``pad_agents_v0`` -> ``pettingzoo_env_to_vec_env_v1`` -> ``concat_vec_envs_v1``), the native
one :func:`social_party_env.sb3_vec_env.sb3_vec_env`. Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.logger import Logger

from social_party_env import social_party_v0
from social_party_env.sb3_tools import supersuit_vec_env
from social_party_env.sb3_vec_env import PresentSlotsRolloutBuffer, sb3_vec_env


def make_paths(parties: int, env_kwargs: dict) -> dict[str, Callable]:
    return {
        "SuperSuit (supersuit_vec_env)": lambda: supersuit_vec_env(
            social_party_v0.parallel_env(pad_agents=True, **env_kwargs), n_copies=parties
        ),
        "native (sb3_vec_env)": lambda: sb3_vec_env(parties, **env_kwargs),
    }


def time_steps(vec, steps: int) -> float:
    rng = np.random.default_rng(0)
    vec.seed(0)
    vec.reset()
    actions = [rng.integers(vec.action_space.n, size=vec.num_envs) for _ in range(steps)]
    start = time.perf_counter()
    for a in actions:
        vec.step(a)
    return steps * vec.num_envs / (time.perf_counter() - start)


def time_ppo(vec, timesteps: int) -> float:
    kwargs = {}
    if hasattr(vec, "last_step_present"):  # the native adapter: absent slots out of the losses
        kwargs = {"rollout_buffer_class": PresentSlotsRolloutBuffer, "rollout_buffer_kwargs": {"vec_env": vec}}
    model = PPO("MlpPolicy", vec, n_steps=16, batch_size=16 * vec.num_envs // 4, n_epochs=1, seed=0,
                policy_kwargs={"net_arch": [128, 128]}, device="cpu", **kwargs)
    model.set_logger(Logger(folder=None, output_formats=[]))  # no empty SB3 log folder in /tmp
    start = time.perf_counter()  # learning only: building PPO (and its first imports) is not timed
    model.learn(total_timesteps=timesteps)
    return model.num_timesteps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--parties", type=int, default=4)
    parser.add_argument("--history", type=int, default=15)
    parser.add_argument("--max-cycles", type=int, default=200)
    parser.add_argument("--steps", type=int, default=200, help="VecEnv.step calls per timing")
    parser.add_argument("--timesteps", type=int, default=20_000, help="agent-steps of PPO.learn per timing")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    paths = make_paths(args.parties, {"history": args.history, "max_cycles": args.max_cycles})
    best: dict[tuple[str, str], float] = {}
    time_ppo(next(iter(paths.values()))(), 1_000)  # warm-up: torch's and SB3's lazy imports
    for _ in range(args.repeats):
        for name, make in paths.items():
            for what, timer, amount in (("step", time_steps, args.steps), ("ppo", time_ppo, args.timesteps)):
                rate = timer(make(), amount)
                best[name, what] = max(best.get((name, what), 0.0), rate)
    print(f"{args.parties} parties x 14 slots, history={args.history}, max_cycles={args.max_cycles}, "
          f"torch threads 1, best of {args.repeats}\n")
    print("| path | VecEnv.step, slot-steps/s | PPO.learn, agent-steps/s |\n|---|---|---|")
    for name in paths:
        print(f"| {name} | {best[name, 'step']:,.0f} | {best[name, 'ppo']:,.0f} |")
    base = next(iter(paths))
    for name in list(paths)[1:]:
        print(f"\n{name} / {base}: step x{best[name, 'step'] / best[base, 'step']:.1f}, "
              f"PPO x{best[name, 'ppo'] / best[base, 'ppo']:.1f}")


if __name__ == "__main__":
    main()
