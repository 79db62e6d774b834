"""Plant a bug in the learner, train the pair experiment of tests/test_learner.py, print its checks.

    python tools/plant_bugs.py [none|gate|own ...]

``gate``: the forward pass ignores the KPM gate's output (every real neighbour weighs
1); ``own``: the shared conversational encoder reads the observer's own action
history instead of each neighbour's. The bugs are monkeypatched in this process
only. For each case the script prints what ``test_mgpi_beats_sso_when_neighbours_matter``
and ``test_the_trained_gate_picks_the_partner_over_the_stranger`` assert: the share
of SSO's gap to the expert that MGpi closes (must be > 25 %) and the trained gate's
partner-minus-stranger weight (must be > 0.5). docs/testing.md records a run.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

from mgpi_agent.evaluate import evaluate  # noqa: E402
from test_learner import PAIR_H, PAIR_J, pair_layouts  # noqa: E402

from mgpi_agent.data import WindowDataset  # noqa: E402
from mgpi_agent.demonstrations import DemoSet, Episode, run_episode  # noqa: E402
from mgpi_agent.models import networks  # noqa: E402
from mgpi_agent.train import TrainConfig, train  # noqa: E402
from social_party_env import social_party_v0  # noqa: E402

Policy = networks.ConversationPolicy
REAL_GATE = Policy.kpm_gate
REAL_SHARED = Policy._shared_conversational_messages


def gate_ignored(self, rel_gaze, rel_pos):
    return torch.ones_like(REAL_GATE(self, rel_gaze, rel_pos))


def own_history(self, own_actions, neighbour_index):
    windows, slots, history, n_actions = own_actions.shape
    per_person = networks.last_hidden_state(
        self.conversational_encoder, own_actions.reshape(windows * slots, history, n_actions)
    ).reshape(windows, slots, -1)
    J = neighbour_index.shape[-1]
    return per_person[:, :, None].expand(-1, -1, J, -1).reshape(-1, per_person.shape[-1])


def pairs() -> tuple[DemoSet, DemoSet]:
    """The same demonstrations as the ``pairs`` fixture."""
    env = social_party_v0.parallel_env(scenario="static", layouts=pair_layouts(8, 3, np.random.default_rng(0)), max_cycles=120)
    episodes = [
        Episode(**run_episode(env, k, 100 + k, 120), scenario="static", layout_source="pairs",
                layout_index=k, seed=100 + k, n_actions=6, episode=k)
        for k in range(8)
    ]
    return DemoSet(tuple(episodes[:6])), DemoSet(tuple(episodes[6:]))


def run(bug: str, train_set: DemoSet, test_set: DemoSet, J: int = PAIR_J) -> str:
    Policy.kpm_gate = gate_ignored if bug == "gate" else REAL_GATE
    Policy._shared_conversational_messages = own_history if bug == "own" else REAL_SHARED
    results = {}
    for arch in ("mgpi", "sso"):
        config = TrainConfig(architecture=arch, n_neighbours=J, history=PAIR_H, hidden_size=16,
                             batch_size=512, epochs=5, learning_rate=1e-2, progress=False)
        model = train(config, train_set).model
        results[arch] = (evaluate(model, test_set, J, PAIR_H), model)
    (mgpi, model), (sso, _) = results["mgpi"], results["sso"]
    closed = (sso["cross_entropy"] - mgpi["cross_entropy"]) / (sso["cross_entropy"] - sso["expert_cross_entropy"])
    if J < 2:  # no stranger among the neighbours
        return (f"| {bug} | {mgpi['cross_entropy']:.4f} | {sso['cross_entropy']:.4f} | "
                f"{sso['expert_cross_entropy']:.4f} | {closed:.1%} | – |")
    dataset = WindowDataset(test_set, J, PAIR_H)
    batch = dataset.window_batch(torch.arange(len(dataset.windows)))
    with torch.no_grad():  # the gate as trained, whatever the forward pass did with it
        gate = REAL_GATE(model, batch.observation.rel_gaze[..., -1, :], batch.observation.rel_pos[..., -1, :])[batch.valid]
    difference = float(gate[:, 0].mean() - gate[:, 1].mean())
    return (f"| {bug} | {mgpi['cross_entropy']:.4f} | {sso['cross_entropy']:.4f} | "
            f"{sso['expert_cross_entropy']:.4f} | {closed:.1%} | {difference:.3f} |")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("bugs", nargs="*", help="none, gate and/or own (default: all three)")
    parser.add_argument("--neighbours", type=int, default=PAIR_J, help=f"J (the tests: {PAIR_J})")
    args = parser.parse_args(argv)
    args.bugs = args.bugs or ["none", "gate", "own"]
    unknown = sorted(set(args.bugs) - {"none", "gate", "own"})
    if unknown:
        parser.error(f"unknown bug(s) {unknown}: choose from none, gate, own")
    train_set, test_set = pairs()
    print("| bug | MGpi CE | SSO CE | expert CE | gap closed (> 25 %) | gate partner - stranger (> 0.5) |")
    print("|---|---|---|---|---|---|")
    for bug in args.bugs:
        print(run(bug, train_set, test_set, args.neighbours), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
