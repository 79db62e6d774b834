"""Score any policy by the expert's judgement: its mean expert reward per agent-step.

The env's default reward is the probability the scripted expert gives to the
action an agent took, so the mean reward over the people of a scene says how well
a policy follows the social protocol: the expert itself scores highest, a uniform
random policy about ``1 / n_actions`` or less.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from social_party_env import social_party_v0

#: ``(observations (n, D) of the live agents, their infos) -> actions (n,)``.
Policy = Callable[[np.ndarray, Sequence[dict]], np.ndarray]


def mean_expert_reward(policy: Policy, seeds: Sequence[int], **env_kwargs: Any) -> float:
    """Mean expert reward per present agent-step of ``policy``, one episode per seed.

    ``env_kwargs`` go to :func:`social_party_v0.parallel_env` (``reward`` must stay
    ``"expert"``). Only the people of each scene count (no padded slots).
    """
    if env_kwargs.get("reward", "expert") != "expert":
        raise ValueError("mean_expert_reward needs reward='expert'")
    env = social_party_v0.parallel_env(**env_kwargs)
    total, count = 0.0, 0
    for seed in seeds:
        observations, infos = env.reset(seed=int(seed))
        while env.agents:
            agents = list(env.agents)
            obs = np.stack([observations[a] for a in agents])
            actions = np.asarray(policy(obs, [infos[a] for a in agents])).reshape(-1)
            observations, rewards, _, _, infos = env.step(dict(zip(agents, actions.tolist(), strict=True)))
            total += sum(rewards.values())
            count += len(rewards)
    env.close()
    return total / max(count, 1)


def positive_int(text: str) -> int:
    """An ``argparse`` type for the examples' counts (steps, episodes, parties): an integer >= 1."""
    import argparse

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return value


def random_policy(n_actions: int, seed: int) -> Policy:
    """Uniformly random actions from a seeded generator."""
    rng = np.random.default_rng(seed)
    return lambda obs, infos: rng.integers(n_actions, size=len(obs))


def expert_policy(obs: np.ndarray, infos: Sequence[dict]) -> np.ndarray:
    """The scripted expert, read from ``infos[agent]["expert_action"]``."""
    return np.array([info["expert_action"] for info in infos])


def plot_reward_curve(curve: Sequence[tuple[int, float]], results: dict[str, float], learner: str, title: str,
                      path: Any) -> None:
    """A figure (``.png``, ``.pdf`` or ``.svg``, by ``path``'s suffix) of a learner's training curve (``(agent-steps, mean expert reward)`` pairs)
    against the expert's and a random policy's scores and the learner's final greedy one
    (``results["expert"]``, ``["random"]``, ``["ppo"]``), written atomically to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from social_party_env._io import save_figure

    steps, values = zip(*curve, strict=True) if curve else ((), ())
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(steps, values, label=f"{learner} (training)")
    ax.axhline(results["expert"], color="tab:green", ls="--", label=f"expert {results['expert']:.3f}")
    ax.axhline(results["random"], color="tab:red", ls="--", label=f"random {results['random']:.3f}")
    ax.axhline(results["ppo"], color="tab:blue", ls=":", label=f"{learner} final, greedy {results['ppo']:.3f}")
    ax.set_xlabel("agent-steps (padded slots included)")
    ax.set_ylabel("mean expert reward per agent-step")
    ax.set_title(title)
    ax.set_ylim(0, 1.05)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    try:
        save_figure(fig, path, dpi=100)  # atomically: never half a figure
    finally:
        plt.close(fig)
