"""Random agents in social_party_v0: the plain PettingZoo loop.

    python examples/random_agents.py --scenario dynamic --episodes 2

Prints each episode's mean expert reward (the probability the scripted expert
gives to the random action taken): what an untrained policy scores.
"""

from __future__ import annotations

import argparse

import numpy as np

from social_party_env import social_party_v0
from social_party_env.scoring import positive_int


def main(argv: list[str] | None = None) -> float:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default="static", choices=["static", "dynamic"])
    parser.add_argument("--layouts", default="procedural", help="layout source (name or folder)")
    parser.add_argument("--episodes", type=positive_int, default=2)
    parser.add_argument("--max-cycles", type=positive_int, default=600, help="steps per episode")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    env = social_party_v0.parallel_env(scenario=args.scenario, layouts=args.layouts, max_cycles=args.max_cycles)
    means = []
    for episode in range(args.episodes):
        observations, infos = env.reset(seed=args.seed + episode)
        for slot, agent in enumerate(env.agents):  # every agent its own stream, per seed and episode
            env.action_space(agent).seed(int(np.random.SeedSequence([args.seed, episode, slot]).generate_state(1)[0]))
        total, count = 0.0, 0
        while env.agents:
            actions = {agent: env.action_space(agent).sample() for agent in env.agents}
            observations, rewards, terminations, truncations, infos = env.step(actions)
            total += sum(rewards.values())
            count += len(rewards)
        means.append(total / count)
        print(f"episode {episode}: {len(infos)} guests, mean expert reward {means[-1]:.3f}")
    env.close()
    return float(np.mean(means))


if __name__ == "__main__":
    try:
        main()
    except (ValueError, TypeError, OSError) as error:  # a bad --layouts: one line, not a traceback
        raise SystemExit(f"error: {error}") from None
