"""MAPPO with TorchRL on ``social_party_v0``'s native vector env: shared actor, centralised critic.

The env is :class:`social_party_env.torchrl_env.SocialPartyTorchRLEnv`: ``--n-envs`` parties
stepped as one batch (``batch_size=[B]``, ``vector_env(backend="torch")`` underneath), every
guest slot in one group ``"agents"`` of 14, and ``("agents", "mask")`` the presence mask
(False on empty slots, whose observations and rewards are zeros). The actor is one policy
network shared by all guests (a ``MultiAgentMLP`` with ``share_params=True`` on each guest's
own observation); the critic is centralised: one shared MLP on every slot's observation
(``MultiAgentMLP(centralized=True)``) gives each guest its value. Loss: ``ClipPPOLoss`` with
GAE, trained on the default expert reward. Empty slots are masked out of everything: the
training curve (reward of present slots only), the advantage normalisation, and the policy
and value losses (``ClipPPOLoss.loss_mask_key = ("agents", "mask")``).

Measured on the 2-core CPU development machine (torch 2.13 CPU, TorchRL 0.15, tensordict 0.15),
static scenario, procedural layouts, the default (paper) rules, ``history=15``,
``max_cycles=200``, 4 parties::

    python examples/torchrl_ppo.py --timesteps 200000 --out outputs/torchrl_ppo

took 8 min 19 s wall clock (466 s of training: 23 batches of 600 party steps = 193 200
agent-steps) under ``nice -n 10`` with the machine shared with other jobs (load average
7-11), and reached a mean expert reward per present agent-step of **0.522** for the trained
greedy policy, against **0.169** for the random policy and **0.984** for the expert
(8 evaluation episodes, seeds 10000-10007); the training batches' mean rose from 0.17 to
a peak of 0.70.

``--tiny`` runs a few dozen env steps on a reduced env (for the test suite only).
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from social_party_env.files import write_text
from social_party_env.scoring import (
    expert_policy,
    mean_expert_reward,
    plot_reward_curve,
    positive_int,
    random_policy,
)

GROUP = "agents"


def make_torchrl_env(scenario: str, n_envs: int, history: int, max_cycles: int, seed: int, device: str = "cpu"):
    """``n_envs`` parties as one TorchRL env; party b's first episode is seeded with ``seed + b``."""
    from social_party_env.torchrl_env import SocialPartyTorchRLEnv

    env = SocialPartyTorchRLEnv(num_envs=n_envs, device=device, scenario=scenario, history=history,
                                max_cycles=max_cycles)
    env.set_seed(seed)
    return env


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--timesteps", type=positive_int, default=200_000,
                        help="agent-steps of training (party steps x 14 slots, padded ones included)")
    parser.add_argument("--scenario", choices=("static", "dynamic"), default="static")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("outputs/torchrl_ppo"))
    parser.add_argument("--n-envs", type=positive_int, default=4, help="parties stepped as one batch")
    parser.add_argument("--history", type=positive_int, default=15, help="H, steps of history observed")
    parser.add_argument("--max-cycles", type=positive_int, default=200, help="steps per episode")
    parser.add_argument("--frames-per-batch", type=positive_int, default=600,
                        help="party steps per PPO batch (all parties together; a multiple of --n-envs)")
    parser.add_argument("--eval-episodes", type=positive_int, default=8)
    parser.add_argument("--device", default="cpu", help="where the env's observations and the networks live")
    parser.add_argument("--tiny", action="store_true", help="a handful of steps (tests)")
    args = parser.parse_args(argv)
    if args.tiny:
        args.history, args.max_cycles, args.frames_per_batch, args.eval_episodes = 3, 20, 16, 1
        args.n_envs = 2
        args.timesteps = 2 * args.frames_per_batch * 14
    if args.frames_per_batch % args.n_envs:
        parser.error(f"--frames-per-batch ({args.frames_per_batch}) must be a multiple of --n-envs ({args.n_envs})")
    return args


def build_agents(env, device: str):
    """The shared actor (a policy on each slot's observation) and the centralised critic."""
    import torch
    from tensordict.nn import TensorDictModule
    from torch import nn
    from torchrl.modules import MultiAgentMLP, ProbabilisticActor

    n_agents = env.max_agents
    obs_dim = env.observation_spec[GROUP, "observation"].shape[-1]
    n_actions = env.n_actions
    actor_net = TensorDictModule(
        MultiAgentMLP(obs_dim, n_actions, n_agents, centralized=False, share_params=True,
                      depth=2, num_cells=128, activation_class=nn.Tanh, device=device),
        in_keys=[(GROUP, "observation")],
        out_keys=[(GROUP, "logits")],
    )
    policy = ProbabilisticActor(
        actor_net,
        in_keys=[(GROUP, "logits")],
        out_keys=[(GROUP, "action")],
        distribution_class=torch.distributions.Categorical,
        return_log_prob=True,
        log_prob_key=(GROUP, "action_log_prob"),
        spec=env.full_action_spec[GROUP, "action"],
    )
    critic = TensorDictModule(
        MultiAgentMLP(obs_dim, 1, n_agents, centralized=True, share_params=True,
                      depth=2, num_cells=128, activation_class=nn.Tanh, device=device),
        in_keys=[(GROUP, "observation")],
        out_keys=[(GROUP, "state_value")],
    )
    return actor_net, policy, critic


def masked_advantage(batch) -> None:
    """Standardise the advantage over present slots only; empty slots' advantage is set to 0."""
    import torch

    advantage = batch.get("advantage")
    present = batch.get((GROUP, "mask")).unsqueeze(-1).expand_as(advantage)
    values = advantage[present]
    standard = (advantage - values.mean()) / values.std().clamp_min(1e-6)
    batch.set("advantage", torch.where(present, standard, torch.zeros_like(advantage)))


def train(args: argparse.Namespace, start: float):
    """MAPPO on the collector's batches; returns the actor network and the training curve."""
    import torch
    from torch import nn
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, ReplayBuffer, SamplerWithoutReplacement
    from torchrl.objectives import ClipPPOLoss, ValueEstimators

    env = make_torchrl_env(args.scenario, args.n_envs, args.history, args.max_cycles, args.seed, args.device)
    actor_net, policy, critic = build_agents(env, args.device)
    n_agents, frames_per_batch = env.max_agents, args.frames_per_batch
    total_frames = max(frames_per_batch, args.timesteps // n_agents // frames_per_batch * frames_per_batch)
    collector = Collector(env, policy, frames_per_batch=frames_per_batch, total_frames=total_frames,
                          device=args.device, auto_register_policy_transforms=False)
    # advantage already standardised over present slots (masked_advantage), so not again here
    loss = ClipPPOLoss(actor_network=policy, critic_network=critic, clip_epsilon=0.2,
                       entropy_coeff=0.0, normalize_advantage=False)
    loss.set_keys(reward=(GROUP, "reward"), action=(GROUP, "action"), sample_log_prob=(GROUP, "action_log_prob"),
                  value=(GROUP, "state_value"), done=(GROUP, "done"), terminated=(GROUP, "terminated"))
    loss.loss_mask_key = (GROUP, "mask")  # empty slots out of the policy and value losses
    loss.make_value_estimator(ValueEstimators.GAE, gamma=0.8, lmbda=0.9)
    optimiser = torch.optim.Adam(loss.parameters(), lr=5e-4)
    buffer = ReplayBuffer(storage=LazyTensorStorage(frames_per_batch, device=args.device),
                          sampler=SamplerWithoutReplacement(), batch_size=max(8, frames_per_batch // 4))
    curve: list[tuple[int, float]] = []
    done_frames = 0
    for batch in collector:  # (n_envs, steps) party steps
        present = batch.get((GROUP, "mask"))  # who acted: the presence of the observation acted on
        done_frames += batch.numel()
        curve.append((done_frames * n_agents, float(batch["next", GROUP, "reward"].squeeze(-1)[present].mean())))
        print(f"agent-steps {curve[-1][0]:>9d}  training reward {curve[-1][1]:.3f}"
              f"  ({time.perf_counter() - start:.0f} s)", flush=True)
        for flag in ("done", "terminated"):  # a party's end is every slot's: GAE reads them per agent
            batch.set(("next", GROUP, flag), batch["next", flag].unsqueeze(-1).expand(*present.shape, 1))
        with torch.no_grad():
            loss.value_estimator(batch, params=loss.critic_network_params,
                                 target_params=loss.target_critic_network_params)
        masked_advantage(batch)
        buffer.extend(batch.reshape(-1))
        for _ in range((1 if args.tiny else 4) * (frames_per_batch // buffer.batch_size)):
            terms = loss(buffer.sample())
            optimiser.zero_grad()
            (terms["loss_objective"] + terms["loss_critic"] + terms["loss_entropy"]).backward()
            nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
            optimiser.step()
        collector.update_policy_weights_()
    collector.shutdown()
    env.close()
    return actor_net.module, curve, env.n_actions, n_agents


def main(argv: Sequence[str] | None = None) -> dict[str, float]:
    """Train, evaluate, plot; returns the numbers it prints."""
    import torch

    args = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(args.seed)
    start = time.perf_counter()
    mlp, curve, n_actions, n_agents = train(args, start)
    train_s = time.perf_counter() - start

    seeds = [10_000 + args.seed * 1000 + k for k in range(args.eval_episodes)]

    def ppo_policy(obs: np.ndarray, infos: Sequence[dict]) -> np.ndarray:
        padded = np.zeros((n_agents, obs.shape[1]), dtype=np.float32)
        padded[: len(obs)] = obs
        with torch.no_grad():
            logits = mlp(torch.from_numpy(padded).to(args.device))
        return logits.argmax(-1).cpu().numpy()[: len(obs)]

    kwargs = {"scenario": args.scenario, "seeds": seeds, "history": args.history,
              "max_cycles": args.max_cycles}
    results = {
        "random": mean_expert_reward(random_policy(n_actions, args.seed), **kwargs),
        "expert": mean_expert_reward(expert_policy, **kwargs),
        "ppo": mean_expert_reward(ppo_policy, **kwargs),
        "train_last_batch": curve[-1][1] if curve else float("nan"),
        "train_seconds": train_s,
        "total_seconds": time.perf_counter() - start,
    }
    plot_reward_curve(curve, results, "MAPPO", f"TorchRL MAPPO, {args.scenario} scenario",
                      args.out / "torchrl_ppo_reward.png")
    write_text(
        args.out / "torchrl_ppo_results.json",
        json.dumps({**results, "curve": curve, "args": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()}}, indent=1)
    )
    print(
        f"mean expert reward per agent-step: random {results['random']:.3f}, "
        f"MAPPO {results['ppo']:.3f}, expert {results['expert']:.3f} "
        f"({len(seeds)} episodes; trained in {train_s:.0f} s)"
    )
    return results


if __name__ == "__main__":
    main()
