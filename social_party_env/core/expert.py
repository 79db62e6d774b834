"""The scripted expert: the turn-taking rules of ``params.rules``, as a stateless function.

:func:`action_probs` maps a :class:`~social_party_env.core.state.World` to a
distribution over each slot's next action, and :func:`sample_actions` draws from it
with a caller's generator. All the memory the rules need (turn lengths, counters,
addressees) lives in the world. The rules, first match wins, are listed in
:mod:`social_party_env.core.paper` (``rules="paper"``, the default: the authors'
simulator) and :mod:`social_party_env.core.attentive` (``rules="attentive"``).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from social_party_env.core.params import WorldParams
from social_party_env.core.state import World
from social_party_env.core.world import RULES


class ScriptedPolicy(Protocol):
    """What a scripted policy offers the env: probabilities from the world state."""

    def action_probs(self, world: World, params: WorldParams) -> np.ndarray: ...


def action_probs(world: World, params: WorldParams) -> np.ndarray:
    """``(n_agents, n_actions)`` probability of each next action under ``params.rules``
    (``(B, n_agents, n_actions)`` for a batch of parties)."""
    return RULES[params.rules].action_probs(world, params)


def sample_actions(probs: np.ndarray, rng) -> np.ndarray:
    """One action per row of ``probs`` by inverse-CDF sampling (one uniform per agent).

    ``probs (n, A)`` with a generator, or ``(B, n, A)`` with a :class:`PartyRandom`: party
    b draws one uniform per slot of its own, as it would alone (padding slots get 0)."""
    if probs.ndim == 2:
        u = rng.random(probs.shape[0])
    else:
        u = np.zeros(probs.shape[:2])
        for b, (generator, slots) in enumerate(zip(rng.generators, rng.slots.tolist())):
            generator.random(out=u[b, :slots])  # the draws of random(slots), without a copy
    cdf = np.cumsum(probs, axis=-1)
    u = u[..., None] * cdf[..., -1:]
    return np.minimum((u >= cdf).sum(axis=-1), probs.shape[-1] - 1)


class Expert:
    """The scripted expert behind the :class:`ScriptedPolicy` interface."""

    def action_probs(self, world: World, params: WorldParams) -> np.ndarray:
        return action_probs(world, params)

    def act(self, world: World, params: WorldParams, rng: np.random.Generator) -> np.ndarray:
        return sample_actions(action_probs(world, params), rng)
