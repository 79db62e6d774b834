"""Wrappers for MARL libraries that need a fixed set of agents.

Scenes differ in size, so an episode's ``agents`` are the people of its layout,
a prefix of ``possible_agents``. SuperSuit's ``black_death_v3`` only covers
agents that leave during an episode (it copies ``agents`` at reset), so vector
wrappers such as ``pettingzoo_env_to_vec_env_v1`` would fail on a smaller scene.
:func:`pad_agents_v0` applies the same black-death convention from the start:
every possible agent is always listed; a slot with nobody in the scene receives
zero observations and zero reward, its actions are ignored, and its ``infos`` say
``present = 0`` (``group_id = -1``). Its done flags follow the episode's.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils.wrappers import BaseParallelWrapper


def zeros_like_space(space: spaces.Space) -> Any:
    """An all-zero observation of ``space`` (a ``Box`` or a ``Dict`` of them)."""
    if isinstance(space, spaces.Dict):
        return {name: zeros_like_space(sub) for name, sub in space.spaces.items()}
    if isinstance(space, spaces.Box):
        return np.zeros(space.shape, dtype=space.dtype)
    raise TypeError(f"pad_agents_v0: cannot zero-fill an observation space of type {type(space).__name__}")


class PadAgents(BaseParallelWrapper):
    """Always expose ``possible_agents``; absent slots are zero-filled (see module docs)."""

    def __init__(self, env: Any) -> None:
        if not isinstance(env, ParallelEnv):
            raise TypeError(
                f"pad_agents_v0 wraps a parallel env (social_party_v0.parallel_env()), got "
                f"{type(env).__name__}, an AEC env or something else: use "
                "social_party_v0.parallel_env(pad_agents=True)"
            )
        super().__init__(env)
        zeros_like_space(env.observation_space(env.possible_agents[0]))  # a clear error up front

    def reset(self, seed: int | None = None, options: dict | None = None):
        observations, infos = self.env.reset(seed=seed, options=options)
        self.agents = list(self.env.possible_agents)
        return self._pad(observations, infos)

    def step(self, actions: dict[str, Any]):
        if not isinstance(actions, dict):
            raise TypeError(f"step() expects a dict {{agent name: action}}, got {type(actions).__name__}")
        unknown = sorted(set(actions) - set(self.possible_agents))
        if unknown:
            raise KeyError(f"unknown agent name(s) {unknown}: the agents are {self.possible_agents[0]!r} .. "
                           f"{self.possible_agents[-1]!r}")
        live = self.env.agents
        missing = [a for a in live if a not in actions]
        if missing:
            raise KeyError(f"missing action(s) for agent(s) {missing}: every present agent must act")
        observations, rewards, terms, truncs, infos = self.env.step({a: actions[a] for a in live})
        observations, infos = self._pad(observations, infos)
        done_term = bool(terms) and all(terms.values())
        done_trunc = bool(truncs) and all(truncs.values())
        rewards = {a: float(rewards.get(a, 0.0)) for a in self.agents}
        terminations = {a: terms.get(a, done_term) for a in self.agents}
        truncations = {a: truncs.get(a, done_trunc) for a in self.agents}
        if not self.env.agents:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def _pad(self, observations: dict, infos: dict):
        space = self.observation_space(self.possible_agents[0])
        # a fresh zero array per absent slot: a caller writing into one never changes another
        observations = {
            a: observations[a] if a in observations else zeros_like_space(space) for a in self.possible_agents
        }
        infos = {
            a: {**infos[a], "present": 1} if a in infos else {"group_id": -1, "expert_action": 0, "present": 0}
            for a in self.possible_agents
        }
        return observations, infos


def pad_agents_v0(env) -> PadAgents:
    """Wrap a ``social_party_v0`` parallel env so that every possible agent is always listed."""
    return PadAgents(env)
