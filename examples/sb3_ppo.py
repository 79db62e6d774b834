"""Parameter-shared PPO (Stable-Baselines3) on ``social_party_v0``'s native vector env.

Every guest slot is one "environment" of an SB3 ``VecEnv`` and all guests share one
policy network, trained on the env's default expert reward (the probability the
scripted expert gives to the action taken). The pipeline is::

    social_party_env.sb3_vec_env.sb3_vec_env(num_parties, ...)
      # social_party_v0.vector_env: the parties stepped as one batch, 14 slots each;
      # SB3 env b * 14 + i is slot i of party b; absent slots get zero obs, reward 0
      # and infos["present"] = False
    PPO(..., rollout_buffer_class=PresentSlotsRolloutBuffer)
      # absent slots' samples are left out of the losses and the advantage normalisation

The script prints and plots (``<out>/sb3_ppo_reward.png``) the mean expert reward per
present agent-step of the training rollouts, next to the random policy's and the
expert's own mean reward, and the trained (deterministic) policy's, all measured by
:func:`~social_party_env.scoring.mean_expert_reward` on the same layouts and seeds.

Measured on the 2-core CPU development machine (torch 2.13 CPU, SB3 2.9.2), static
scenario, procedural layouts, the default (paper) rules, ``history=15``, ``max_cycles=200``::

    python examples/sb3_ppo.py --timesteps 200000 --out outputs/sb3_ppo

took 11 min 14 s wall clock (640 s of training) under ``nice -n 10`` with the machine shared
with other jobs (load average 7-11), and reached a mean expert reward per present agent-step
of **0.542** for the trained greedy policy, against **0.169** for the random policy and
**0.984** for the expert (8 evaluation episodes, seeds 10000-10007); the training rollouts'
mean rose from 0.17 to a peak of 0.64. ``python benchmarks/bench_sb3_adapters.py`` times
this path against the SuperSuit one it replaced.

``--tiny`` runs a few hundred steps on a reduced env (for the test suite only).
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from social_party_env import social_party_v0
from social_party_env.files import write_text
from social_party_env.scoring import (
    expert_policy,
    mean_expert_reward,
    plot_reward_curve,
    positive_int,
    random_policy,
)


def make_vec_env(scenario: str, n_envs: int, history: int, max_cycles: int):
    """``n_envs`` parties as one SB3 ``VecEnv`` of ``n_envs * max_agents`` slots (no SuperSuit)."""
    from social_party_env.sb3_vec_env import PartySlotsVecEnv

    return PartySlotsVecEnv(
        social_party_v0.vector_env(num_envs=n_envs, scenario=scenario, history=history, max_cycles=max_cycles)
    )


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--timesteps", type=positive_int, default=200_000,
                        help="agent-steps of training (padded slots included)")
    parser.add_argument("--scenario", choices=("static", "dynamic"), default="static")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("outputs/sb3_ppo"))
    parser.add_argument("--n-envs", type=positive_int, default=4, help="parties stepped side by side (14 slots each)")
    parser.add_argument("--history", type=positive_int, default=15, help="H, steps of history observed")
    parser.add_argument("--max-cycles", type=positive_int, default=200, help="steps per episode")
    parser.add_argument("--eval-episodes", type=positive_int, default=8)
    parser.add_argument("--tiny", action="store_true", help="a handful of steps (tests)")
    args = parser.parse_args(argv)
    if args.tiny:
        args.timesteps, args.n_envs, args.history = 448, 1, 3
        args.max_cycles, args.eval_episodes = 20, 1
    return args


def main(argv: Sequence[str] | None = None) -> dict[str, float]:
    """Train, evaluate, plot; returns the numbers it prints."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import Logger

    from social_party_env.sb3_vec_env import PresentSlotsRolloutBuffer

    args = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()

    vec = make_vec_env(args.scenario, args.n_envs, args.history, args.max_cycles)
    n_actions = int(vec.action_space.n)

    class PresentReward(BaseCallback):
        """Mean reward over present (non-padding) agent-steps of each rollout."""

        def __init__(self) -> None:
            super().__init__()
            self.curve: list[tuple[int, float]] = []
            self._sum, self._count = 0.0, 0

        def _on_step(self) -> bool:
            present = vec.last_step_present  # the slots that had a person in the step just taken
            self._sum += float(np.asarray(self.locals["rewards"])[present].sum())
            self._count += int(present.sum())
            return True

        def _on_rollout_end(self) -> None:
            if self._count:
                self.curve.append((self.num_timesteps, self._sum / self._count))
                print(f"agent-steps {self.num_timesteps:>9d}  training reward {self.curve[-1][1]:.3f}"
                      f"  ({time.perf_counter() - start:.0f} s)", flush=True)
            self._sum, self._count = 0.0, 0

    n_steps = 16 if args.tiny else 128
    model = PPO(
        "MlpPolicy",
        vec,
        n_steps=n_steps,
        batch_size=n_steps * vec.num_envs // 4,
        n_epochs=1 if args.tiny else 4,
        learning_rate=5e-4,
        gamma=0.8,
        gae_lambda=0.9,
        ent_coef=0.0,
        policy_kwargs={"net_arch": [128, 128]},
        rollout_buffer_class=PresentSlotsRolloutBuffer,  # absent slots out of the losses
        rollout_buffer_kwargs={"vec_env": vec},
        seed=args.seed,  # seeds torch, NumPy and the env (party b: seed + b at the first reset)
        device="cpu",
        verbose=0,
    )
    model.set_logger(Logger(folder=None, output_formats=[]))  # this script prints its own progress; no empty log folder in /tmp
    callback = PresentReward()
    model.learn(total_timesteps=args.timesteps, callback=callback)
    train_s = time.perf_counter() - start
    vec.close()

    seeds = [10_000 + args.seed * 1000 + k for k in range(args.eval_episodes)]

    def ppo_policy(obs: np.ndarray, infos: Sequence[dict]) -> np.ndarray:
        return model.predict(obs, deterministic=True)[0]

    kwargs = {"scenario": args.scenario, "seeds": seeds, "history": args.history,
              "max_cycles": args.max_cycles}
    results = {
        "random": mean_expert_reward(random_policy(n_actions, args.seed), **kwargs),
        "expert": mean_expert_reward(expert_policy, **kwargs),
        "ppo": mean_expert_reward(ppo_policy, **kwargs),
        "train_last_rollout": callback.curve[-1][1] if callback.curve else float("nan"),
        "train_seconds": train_s,
        "total_seconds": time.perf_counter() - start,
    }

    plot_reward_curve(callback.curve, results, "PPO", f"SB3 PPO, parameter-shared, {args.scenario} scenario",
                      args.out / "sb3_ppo_reward.png")
    write_text(
        args.out / "sb3_ppo_results.json",
        json.dumps({**results, "curve": callback.curve, "args": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()}}, indent=1)
    )

    print(
        f"mean expert reward per agent-step: random {results['random']:.3f}, "
        f"PPO {results['ppo']:.3f}, expert {results['expert']:.3f} "
        f"({len(seeds)} episodes; trained in {train_s:.0f} s)"
    )
    return results


if __name__ == "__main__":
    main()
