"""MAPPO with TorchRL on ``social_party_v0``: shared actor, centralised critic on ``state()``.

The env goes through TorchRL's ``PettingZooWrapper`` (``return_state=True``), which puts
every guest in one group ``"guest"`` of 14 agents and the global state at the root key
``"state"``. The actor is one policy network shared by all guests (a ``MultiAgentMLP``
with ``share_params=True`` on each guest's own observation); the critic is centralised:
it reads ``state()`` (positions, gazes, one-hot actions and a presence flag of everyone)
plus the guest's one-hot slot, and gives every guest its value. Loss: ``ClipPPOLoss``
with GAE, trained on the default expert reward.

``PettingZooWrapper`` needs a fixed agent set: on a scene with fewer people than
``possible_agents`` it fails while building its specs (``KeyError: 'guest_13'`` on the
infos), even with ``use_mask=True``. So the env is wrapped in
``social_party_env.wrappers.pad_agents_v0`` first: absent slots get zero observations,
reward 0 and ``info/present = 0``; the training curve and :func:`evaluate` count present
agents only.

Measured on the 2-core CPU development machine (torch 2.13 CPU, TorchRL 0.15, tensordict 0.15),
static scenario, procedural layouts, ``history=15``, ``max_cycles=200``::

    python examples/torchrl_ppo.py --timesteps 200000 --out outputs/torchrl_ppo

took 3 min 26 s wall clock (197 s of training: 23 batches of 600 env steps = 193 200
agent-steps) with the machine shared with other jobs, and reached a mean expert reward per
present agent-step of **0.642** for the trained greedy policy, against **0.170** for the
random policy and **0.978** for the expert (8 evaluation episodes, seeds 10000-10007);
the training batches' mean rose from 0.16 to about 0.72-0.75.

``--tiny`` runs a few dozen env steps on a reduced env (for the test suite only).
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from social_party_env import social_party_v0
from social_party_env.files import atomic_path, write_text
from social_party_env.scoring import Policy, expert_policy, mean_expert_reward, random_policy
from social_party_env.wrappers import pad_agents_v0

GROUP = "guest"


def make_env(scenario: str, history: int, max_cycles: int, layouts: object = "procedural"):
    """The raw parallel env with the settings this example uses."""
    return social_party_v0.parallel_env(
        scenario=scenario, layouts=layouts, history=history, max_cycles=max_cycles
    )


def make_torchrl_env(scenario: str, history: int, max_cycles: int, seed: int):
    from torchrl.envs import PettingZooWrapper

    env = PettingZooWrapper(
        pad_agents_v0(make_env(scenario, history, max_cycles)),
        return_state=True,
        categorical_actions=True,
        device="cpu",
    )
    env.set_seed(seed)
    return env


def evaluate(policy: Policy, scenario: str, seeds: Sequence[int], history: int, max_cycles: int) -> float:
    """Mean expert reward per present agent-step of ``policy``, one episode per seed."""
    return mean_expert_reward(policy, seeds, scenario=scenario, history=history, max_cycles=max_cycles)


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--timesteps", type=int, default=200_000,
                        help="agent-steps of training (env steps x 14 slots, padded ones included)")
    parser.add_argument("--scenario", choices=("static", "dynamic"), default="static")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("outputs/torchrl_ppo"))
    parser.add_argument("--history", type=int, default=15, help="H, steps of history observed")
    parser.add_argument("--max-cycles", type=int, default=200, help="steps per episode")
    parser.add_argument("--frames-per-batch", type=int, default=600, help="env steps per PPO batch")
    parser.add_argument("--eval-episodes", type=int, default=8)
    parser.add_argument("--tiny", action="store_true", help="a handful of steps (tests)")
    args = parser.parse_args(argv)
    if args.tiny:
        args.history, args.max_cycles, args.frames_per_batch, args.eval_episodes = 3, 20, 16, 1
        args.timesteps = 2 * args.frames_per_batch * 14
    return args


def main(argv: Sequence[str] | None = None) -> dict[str, float]:
    """Train, evaluate, plot; returns the numbers it prints."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import torch
    from tensordict.nn import TensorDictModule
    from torch import nn
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, ReplayBuffer, SamplerWithoutReplacement
    from torchrl.modules import MultiAgentMLP, ProbabilisticActor
    from torchrl.objectives import ClipPPOLoss, ValueEstimators

    args = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(args.seed)
    start = time.perf_counter()

    env = make_torchrl_env(args.scenario, args.history, args.max_cycles, args.seed)
    n_agents = len(env.group_map[GROUP])
    obs_dim = env.observation_spec[GROUP, "observation"].shape[-1]
    state_dim = env.observation_spec["state"].shape[-1]
    n_actions = int(env.full_action_spec[GROUP, "action"].space.n)

    actor_net = TensorDictModule(
        MultiAgentMLP(obs_dim, n_actions, n_agents, centralized=False, share_params=True,
                      depth=2, num_cells=128, activation_class=nn.Tanh),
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

    class StateCritic(nn.Module):
        """``state (*B, S) -> value (*B, n_agents, 1)``: one MLP on state + the slot's one-hot."""

        def __init__(self) -> None:
            super().__init__()
            self.register_buffer("slots", torch.eye(n_agents))
            self.net = nn.Sequential(
                nn.Linear(state_dim + n_agents, 128), nn.Tanh(),
                nn.Linear(128, 128), nn.Tanh(), nn.Linear(128, 1),
            )

        def forward(self, state: torch.Tensor) -> torch.Tensor:
            batch = state.shape[:-1]
            expanded = state.unsqueeze(-2).expand(*batch, n_agents, state_dim)
            slots = self.slots.expand(*batch, n_agents, n_agents)
            return self.net(torch.cat([expanded, slots], dim=-1))

    critic = TensorDictModule(StateCritic(), in_keys=["state"], out_keys=[(GROUP, "state_value")])

    frames_per_batch = args.frames_per_batch
    total_frames = max(frames_per_batch, args.timesteps // n_agents // frames_per_batch * frames_per_batch)
    collector = Collector(
        env, policy, frames_per_batch=frames_per_batch, total_frames=total_frames, device="cpu",
        auto_register_policy_transforms=False,
    )
    loss = ClipPPOLoss(actor_network=policy, critic_network=critic, clip_epsilon=0.2,
                       entropy_coeff=0.0, normalize_advantage=True)
    loss.set_keys(
        reward=(GROUP, "reward"), action=(GROUP, "action"),
        sample_log_prob=(GROUP, "action_log_prob"), value=(GROUP, "state_value"),
        done=(GROUP, "done"), terminated=(GROUP, "terminated"),
    )
    loss.make_value_estimator(ValueEstimators.GAE, gamma=0.8, lmbda=0.9)
    optimiser = torch.optim.Adam(loss.parameters(), lr=5e-4)
    buffer = ReplayBuffer(storage=LazyTensorStorage(frames_per_batch),
                          sampler=SamplerWithoutReplacement(), batch_size=max(8, frames_per_batch // 4))
    n_epochs = 1 if args.tiny else 4

    curve: list[tuple[int, float]] = []
    done_frames = 0
    for batch in collector:
        present = batch["next", GROUP, "info", "present"].bool()
        rewards = batch["next", GROUP, "reward"].squeeze(-1)
        done_frames += batch.numel()
        curve.append((done_frames * n_agents, float(rewards[present].mean())))
        print(f"agent-steps {curve[-1][0]:>9d}  training reward {curve[-1][1]:.3f}"
              f"  ({time.perf_counter() - start:.0f} s)", flush=True)
        with torch.no_grad():
            loss.value_estimator(batch, params=loss.critic_network_params,
                                 target_params=loss.target_critic_network_params)
        buffer.extend(batch.reshape(-1))
        for _ in range(n_epochs):
            for _ in range(frames_per_batch // buffer.batch_size):
                terms = loss(buffer.sample())
                total = terms["loss_objective"] + terms["loss_critic"] + terms["loss_entropy"]
                optimiser.zero_grad()
                total.backward()
                nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
                optimiser.step()
        collector.update_policy_weights_()
    collector.shutdown()
    env.close()
    train_s = time.perf_counter() - start

    seeds = [10_000 + args.seed * 1000 + k for k in range(args.eval_episodes)]
    mlp = actor_net.module

    def ppo_policy(obs: np.ndarray, infos: Sequence[dict]) -> np.ndarray:
        padded = np.zeros((n_agents, obs.shape[1]), dtype=np.float32)
        padded[: len(obs)] = obs
        with torch.no_grad():
            logits = mlp(torch.from_numpy(padded))
        return logits.argmax(-1).numpy()[: len(obs)]

    kwargs = {"scenario": args.scenario, "seeds": seeds, "history": args.history,
              "max_cycles": args.max_cycles}
    results = {
        "random": evaluate(random_policy(n_actions, args.seed), **kwargs),
        "expert": evaluate(expert_policy, **kwargs),
        "ppo": evaluate(ppo_policy, **kwargs),
        "train_last_batch": curve[-1][1] if curve else float("nan"),
        "train_seconds": train_s,
        "total_seconds": time.perf_counter() - start,
    }

    steps, values = zip(*curve, strict=True) if curve else ((), ())
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(steps, values, label="MAPPO (training batches)")
    ax.axhline(results["expert"], color="tab:green", ls="--", label=f"expert {results['expert']:.3f}")
    ax.axhline(results["random"], color="tab:red", ls="--", label=f"random {results['random']:.3f}")
    ax.axhline(results["ppo"], color="tab:blue", ls=":", label=f"MAPPO final, greedy {results['ppo']:.3f}")
    ax.set_xlabel("agent-steps (padded slots included)")
    ax.set_ylabel("mean expert reward per agent-step")
    ax.set_title(f"TorchRL MAPPO, {args.scenario} scenario")
    ax.set_ylim(0, 1.05)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    with atomic_path(args.out / "torchrl_ppo_reward.png") as temporary:  # never half a figure
        fig.savefig(temporary, dpi=100, format="png")
    plt.close(fig)
    write_text(
        args.out / "torchrl_ppo_results.json",
        json.dumps({**results, "curve": curve, "args": {k: str(v) for k, v in vars(args).items()}}, indent=1)
    )

    print(
        f"mean expert reward per agent-step: random {results['random']:.3f}, "
        f"MAPPO {results['ppo']:.3f}, expert {results['expert']:.3f} "
        f"({len(seeds)} episodes; trained in {train_s:.0f} s)"
    )
    return results


if __name__ == "__main__":
    main()
