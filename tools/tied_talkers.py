"""How often the expert itself meets talkers tied for the floor (rule 6's completion).

    PYTHONPATH=. python tools/tied_talkers.py [--episodes 30] [--steps 300]

Runs the paper rules' expert on procedural layouts, both scenarios, and prints the steps
at which some group has several talkers tied for the floor, and the expert's action
shares (of the visible people's actions): the numbers of ``docs/fidelity.md``'s row
"several talkers".
"""

from __future__ import annotations

import argparse

import numpy as np

from social_party_env.core import expert, paper
from social_party_env.core import world as world_rules
from social_party_env.core.actions import Action
from social_party_env.core.params import WorldParams
from social_party_env.layouts import ProceduralLayouts


def count(scenario: str, episodes: int, steps: int) -> tuple[int, int, np.ndarray]:
    params = WorldParams(scenario=scenario, rules="paper")
    layouts = ProceduralLayouts(n_layouts=episodes, seed=3)
    tied_steps, counts = 0, np.zeros(params.n_actions, dtype=np.int64)
    for k in range(episodes):
        world_rng, expert_rng = np.random.default_rng([k, 1]), np.random.default_rng([k, 2])
        world = world_rules.initial(layouts[k], params, world_rng)
        for _ in range(steps):
            tied_steps += bool(paper.floor_claims(world, params.observable_steps)[1].any())
            actions = expert.sample_actions(expert.action_probs(world, params), expert_rng)
            counts += np.bincount(actions[world.visible], minlength=params.n_actions)
            world = world_rules.transition(world, actions, params, world_rng)
    shares = np.zeros(len(Action))
    shares[: params.n_actions] = counts / counts.sum()  # static has no MOVING
    return tied_steps, episodes * steps, shares


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--steps", type=int, default=300)
    args = parser.parse_args()
    print("| scenario | steps with tied talkers | " + " | ".join(a.name.lower() for a in Action) + " |")
    print("|---" * (2 + len(Action)) + "|")
    for scenario in ("static", "dynamic"):
        tied, total, shares = count(scenario, args.episodes, args.steps)
        print(f"| {scenario} | {tied} / {total} | " + " | ".join(f"{s:.4f}" for s in shares) + " |")


if __name__ == "__main__":
    main()
