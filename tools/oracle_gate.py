"""Behaviour cloning with an oracle KPM gate: how much of the closed loop's failure is not knowing
who is in one's group.

Trains MGpi by behaviour cloning on a main job's training fold, with the main job's BC settings
(its batch size, Adam step, weight average, hard or soft labels, J, H and width; 4 epochs unless
``--epochs``), its KPM gate either learned (the paper's, optionally
supervised by the simulator's groups, optionally reading the neighbour's history) or replaced by
the **oracle**: K = 1 for the simulator's group mates, 0 for everyone else. Then every guest of
the job's held-out layouts is driven by the policy, decentrally and sampling, as ``mgpi rollout``
does, and the fractions of group-steps with one, no and several talkers are printed:

    PYTHONPATH=. python tools/oracle_gate.py JOB [--gate oracle|learned|pretrained] [--history-gate]
        [--gate-supervision W] [--epochs 4] [--seeds 0,1] [--steps 150]
    PYTHONPATH=. python tools/oracle_gate.py JOB --gate-accuracy CHECKPOINT

(The second trains nothing: it tells how often a policy's gate, K > 1/2, says "mate" exactly when
the simulator's groups do, over every (agent, neighbour) pair of the job's held-out layouts, with
the expert acting and with the policy acting: what the gate knows on the expert's states and on
its own.)

The oracle is no policy a guest could run (it reads the simulator's groups): it bounds what a
gate that knew the groups would give. ``pretrained`` is one a guest could run: the pairwise
gate trained first as a same-group classifier of one frame (every ordered pair within 3 m of
every third procedural layout but the job's held-out ones, the simulator's groups; 6 000
Adam steps of 2 048 pairs), then frozen through the behaviour cloning. A diagnosis tool (docs/closed_loop.md, "What the policy
does not know: who is in its group"), not part of the package.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

from mgpi_agent.config import TrainConfig
from mgpi_agent.data import WindowDataset, episode_layouts, two_fold_split
from mgpi_agent.demonstrations import episode_seed, load_demonstrations
from mgpi_agent.models import build_model
from mgpi_agent.recorder import _Buffers, episode_generators
from mgpi_agent.rollout import trajectory_stats
from mgpi_agent.train import _objective, model_config_of
from social_party_env.core import expert as expert_rules
from social_party_env.core import world as world_rules
from social_party_env.core.observation import Observation, observe_with_neighbours
from social_party_env.core.params import WorldParams
from social_party_env.layouts import make_layout_source


class OracleGate:
    """A forward hook on the gate's hard sigmoid that replaces its output by ``same_group``
    (set before each forward): the pooling then weighs mates 1 and everyone else 0."""

    def __init__(self, model: torch.nn.Module) -> None:
        self.same_group: torch.Tensor | None = None
        model.gate[-1].register_forward_hook(self._replace)

    def _replace(self, module, inputs, output: torch.Tensor) -> torch.Tensor:
        assert self.same_group is not None, "set OracleGate.same_group before the forward pass"
        return self.same_group.reshape(output.shape).to(output.dtype)


PRETRAIN_STEPS = 6000
PRETRAIN_BATCH = 2048
PRETRAIN_RADIUS_M = 3.0


def pretrained_pair_gate(held_out: list[int], hidden: int, seed: int = 0, every: int = 3) -> torch.nn.Sequential:
    """The KPM gate's ``Linear -> ELU -> Linear`` trained as a same-group classifier (logistic loss)
    on the ordered pairs within ``PRETRAIN_RADIUS_M`` of every ``every``-th procedural layout but
    ``held_out``, from their initial positions and gazes and the simulator's groups."""
    from mgpi_agent.groups.frames import Frame
    from mgpi_agent.groups.transfer import _pair_dataset

    source = make_layout_source("procedural")
    frames = [Frame(source[k].positions, source[k].orientations, np.arange(source[k].n_agents), source[k].groups())
              for k in range(1, len(source), every) if k not in held_out]
    features, same = _pair_dataset(frames)
    near = np.linalg.norm(features[:, 2:4], axis=1) < PRETRAIN_RADIUS_M
    x, y = torch.from_numpy(features[near]).float(), torch.from_numpy(same[near]).float()
    torch.manual_seed(seed)
    net = torch.nn.Sequential(torch.nn.Linear(4, hidden), torch.nn.ELU(), torch.nn.Linear(hidden, 1))
    optimizer = torch.optim.Adam(net.parameters(), lr=5e-3)
    rng = np.random.default_rng(seed)
    for _ in range(PRETRAIN_STEPS):
        pick = torch.from_numpy(rng.integers(0, len(y), PRETRAIN_BATCH))
        loss = torch.nn.functional.binary_cross_entropy_with_logits(net(x[pick])[:, 0], y[pick])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        accuracy = float(((net(x)[:, 0] > 0).float() == y).float().mean())
    print(f"pretrained gate: {len(y)} ordered pairs of {len(frames)} layouts, accuracy {accuracy:.3f} on them")
    return net


def train_bc(dataset: WindowDataset, config: TrainConfig, oracle: bool, seed: int = 0,
             frozen_gate: torch.nn.Sequential | None = None) -> tuple[torch.nn.Module, OracleGate | None]:
    """The weight-averaged policy after ``config.epochs`` epochs over ``dataset``'s windows
    (with ``frozen_gate``, the gate's first layers are its weights and do not train)."""
    torch.manual_seed(seed)
    model = build_model(model_config_of(config, dataset.n_actions))
    if frozen_gate is not None:
        model.gate[:-1].load_state_dict(frozen_gate.state_dict())
        model.gate.requires_grad_(False)
    average = AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(config.weight_average))  # before the hook:
    hook = OracleGate(model) if oracle else None  # a copy would carry it
    optimizer = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=config.learning_rate)
    generator = torch.Generator().manual_seed(seed)
    for _ in range(config.epochs):
        for batch in dataset.window_batches(config.batch_size, generator=generator):
            if hook is not None:
                hook.same_group = batch.same_group
            loss = _objective(model, batch, config, None, "mean")[1]
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            average.update_parameters(model)
    policy = average.module.eval()
    return policy, (OracleGate(policy) if oracle else None)


class GateAccuracy:
    """Counts of the policy's KPM gate (its value > 0, i.e. K > 1/2) against the simulator's
    groups over every (agent, real neighbour) pair of every step: all pairs, mates, others."""

    def __init__(self) -> None:
        self.counts = {kind: [0, 0] for kind in ("all", "mates", "others")}

    def add(self, policy: torch.nn.Module, observation: Observation, same_group: np.ndarray) -> None:
        with torch.no_grad():
            says_mate = policy.gate_logits(observation)[0].numpy() > 0
        real = observation.mask[0].numpy() > 0.5
        for kind, pairs in (("all", real), ("mates", real & same_group), ("others", real & ~same_group)):
            self.counts[kind][0] += int((says_mate == same_group)[pairs].sum())
            self.counts[kind][1] += int(pairs.sum())

    def fractions(self) -> dict[str, float]:
        return {kind: right / max(total, 1) for kind, (right, total) in self.counts.items()}


def closed_loop(policy: torch.nn.Module, hook: OracleGate | None, layouts: list[int], seeds: list[int], steps: int,
                n_neighbours: int, history: int, expert_drives: bool = False,
                gate_accuracy: GateAccuracy | None = None) -> dict[str, float]:
    """Fractions of (step, group of two or more) with one, no and several talkers, as ``mgpi
    rollout`` counts them (:func:`~mgpi_agent.rollout.trajectory_stats`). ``expert_drives``: the
    expert acts instead (the policy still observes); ``gate_accuracy`` counts the policy's gate
    at every step."""
    params = WorldParams(scenario="static", rules="paper")
    source = make_layout_source("procedural")
    episodes = []
    for seed in seeds:
        for i, index in enumerate(layouts):
            env_seed = episode_seed(seed, i)
            _, world_rng, expert_rng = episode_generators(env_seed)
            sampler = torch.Generator().manual_seed(env_seed % (2**63))
            world = world_rules.initial(source[index], params, world_rng)
            n = world.n_people
            buffers = _Buffers(steps, n, params.n_actions)
            buffers.record(world)
            for t in range(steps):
                observation, neighbours = observe_with_neighbours(*buffers.window(t, history), n_neighbours=n_neighbours,
                                                                  n_actions=params.n_actions)
                groups = world.group_ids[:n]
                same_group = (neighbours[0] >= 0) & (groups[neighbours[0].clip(min=0)] == groups[:, None])
                if hook is not None:
                    hook.same_group = torch.as_tensor(same_group)
                observed = Observation(*(torch.as_tensor(f) for f in observation))
                if gate_accuracy is not None:
                    gate_accuracy.add(policy, observed, same_group)
                with torch.no_grad():
                    probs = torch.softmax(policy(observed)[0], dim=-1)
                chosen = torch.multinomial(probs, 1, generator=sampler)[:, 0].numpy()
                expert = expert_rules.sample_actions(expert_rules.action_probs(world, params), expert_rng)
                if expert_drives:
                    chosen = expert[:n]
                world = world_rules.transition(world, world_rules.complete_actions(world, chosen, expert), params,
                                               world_rng)
                buffers.record(world)
            episodes.append({"actions": buffers.actions, "group_ids": buffers.group_ids})
    stats = trajectory_stats(episodes, params.n_actions)
    return {"one": stats["one_talker_fraction"], "none": stats["no_talker_fraction"],
            "several": stats["several_talkers_fraction"]}


def print_gate_accuracy(checkpoint: str, report: dict, seeds: list[int] | None, steps: int) -> None:
    """The table of ``--gate-accuracy``: the fraction of (agent, neighbour) pairs whose gate says
    mate (K > 1/2) exactly when the simulator does, with the expert and with the policy acting."""
    from mgpi_agent.models import load_checkpoint

    policy = load_checkpoint(checkpoint)[0].eval()
    run = report["config"]["train"]
    layouts, seeds = report["mgpi"]["test_layouts"], seeds if seeds is not None else report["closed_loop"]["seeds"]
    print("| who acts | all pairs | mates | others | one talker |\n|---|---|---|---|---|")
    for expert_drives in (True, False):
        accuracy = GateAccuracy()
        fractions = closed_loop(policy, None, layouts, seeds, steps, run["n_neighbours"], run["history"],
                                expert_drives=expert_drives, gate_accuracy=accuracy)
        right = accuracy.fractions()
        print(f"| {'the expert' if expert_drives else 'the policy'} | {right['all']:.3f} | {right['mates']:.3f} | "
              f"{right['others']:.3f} | {fractions['one']:.3f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("job", help="a main job's folder (mgpi run --out JOB): its demos/ and report.json")
    parser.add_argument("--gate", choices=("oracle", "learned", "pretrained"), default="oracle")
    parser.add_argument("--history-gate", action="store_true", help="the learned gate reads the history too")
    parser.add_argument("--gate-supervision", type=float, default=0.0, help="weight of the gate's supervision")
    parser.add_argument("--epochs", type=int, default=4)
    parser.add_argument("--seeds", type=lambda s: [int(x) for x in s.split(",")], default=None,
                        help="env seeds (default: the job's)")
    parser.add_argument("--steps", type=int, default=150)
    parser.add_argument("--gate-accuracy", metavar="CHECKPOINT",
                        help="train nothing: the checkpoint's gate against the simulator's groups on the job's "
                             "held-out layouts, the expert driving and the policy driving")
    args = parser.parse_args()
    torch.set_num_threads(1)
    job = Path(args.job)
    report = json.loads((job / "report.json").read_text())
    run = report["config"]["train"]
    if args.gate_accuracy:
        print_gate_accuracy(args.gate_accuracy, report, args.seeds, args.steps)
        return
    config = TrainConfig(n_neighbours=run["n_neighbours"], history=run["history"], hidden_size=run["hidden_size"],
                         learning_rate=run["learning_rate"], weight_average=run["weight_average"],
                         batch_size=run["batch_size"], epochs=args.epochs, soft_labels=run["soft_labels"],
                         history_gate=args.history_gate, gate_supervision=args.gate_supervision, progress=False)
    train_fold, test_fold = two_fold_split(load_demonstrations(job / "demos", scenario="static"), run["split_seed"])
    layouts = sorted(index for _, index in episode_layouts(test_fold.episodes))
    dataset = WindowDataset(train_fold, config.n_neighbours, config.history)
    gate_hidden = model_config_of(config, dataset.n_actions).gate_hidden_size
    frozen = pretrained_pair_gate(layouts, gate_hidden, run["seed"]) if args.gate == "pretrained" else None
    policy, hook = train_bc(dataset, config, oracle=args.gate == "oracle", seed=run["seed"], frozen_gate=frozen)
    seeds = args.seeds if args.seeds is not None else report["closed_loop"]["seeds"]
    fractions = closed_loop(policy, hook, layouts, seeds, args.steps, config.n_neighbours, config.history)
    name = args.gate + (" + history" if args.history_gate else "") + (
        f" + supervision {args.gate_supervision:g}" if args.gate_supervision else "")
    print(f"| {name} | {fractions['one']:.3f} | {fractions['none']:.3f} | {fractions['several']:.3f} |")


if __name__ == "__main__":
    main()
