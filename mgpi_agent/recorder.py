"""The one episode recorder: :func:`record_episode`, on the env's functional core.

Demonstrations (:mod:`mgpi_agent.demonstrations`), closed-loop rollouts
(:mod:`mgpi_agent.rollout`) and the simulated group-identification frames
(:mod:`mgpi_agent.groups.evaluation`) all record episodes here. It runs exactly what
``social_party_v0`` runs -- ``initial`` / ``transition`` of
:mod:`social_party_env.core.world`, the expert's ``action_probs`` / ``sample_actions``,
the env's seed split (``SeedSequence(seed).spawn(3)`` -> layout, world, expert
generators) and, for a learned policy, the env's observation function on float32
history -- so an episode recorded here equals ``env.reset(seed=seed,
options={"layout": k})`` followed by ``env.step`` bit for bit, without building an env
(and its observations) only to record.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from social_party_env.core import expert as expert_rules
from social_party_env.core import world as world_rules
from social_party_env.core.observation import ObservationLayout, observe, window_times
from social_party_env.core.params import WorldParams
from social_party_env.core.state import PartyRandom, pad_worlds
from social_party_env.core.world import World
from social_party_env.env import party_generators
from social_party_env.layouts.layout import Layout

__all__ = ["Recording", "agent_names", "episode_generators", "mixture_generator", "record_episode",
           "record_expert_episodes"]

#: ``{agent: observation} -> {agent: action}``, as ``env.step`` takes them.
Policy = Callable[[Mapping[str, Any]], Mapping[str, int]]


def episode_generators(seed: int) -> tuple[np.random.Generator, np.random.Generator, np.random.Generator]:
    """The env's seed split: (layout, world, expert) generators of ``reset(seed=seed)``."""
    return party_generators(seed)


def mixture_generator(seed: int) -> np.random.Generator:
    """The generator of the beta-mixture's coin flips: a fourth child of the episode's seed,
    so the env's three streams (and hence the expert's episode) are unchanged by it."""
    return np.random.default_rng(np.random.SeedSequence(seed).spawn(4)[3])


def agent_names(n: int) -> list[str]:
    """The env's agent names of an ``n``-person episode."""
    return [f"guest_{i}" for i in range(n)]


@dataclass
class Recording:
    """One episode, step 0 (the layout) .. T; arrays as the world holds them."""

    positions: np.ndarray
    """``(T+1, n, 2)`` float64 metres."""
    gazes: np.ndarray
    """``(T+1, n, 2)`` float64 unit vectors."""
    actions: np.ndarray
    """``(T+1, n)`` int64, the action taken at the last step (row 0: the layout's)."""
    group_ids: np.ndarray
    """``(T+1, n)`` int64 ground-truth groups."""
    expert_probs: np.ndarray
    """``(T, n, A)`` float64, the expert's distribution of ``actions[t+1]`` at step ``t``."""
    rewards: np.ndarray
    """``(T, n)`` float64, the env's ``reward="expert"``: the expert's probability of the action taken."""
    expert_actions: np.ndarray
    """``(T, n)`` int64, the expert's sampled action at step ``t`` (``infos[a]["expert_action"]``):
    the hard label of the state, whoever acted (equal to ``actions[1:]`` when the expert acts)."""


class _Buffers:
    """The episode so far, and the float32 history the env's observations are cut from."""

    def __init__(self, steps: int, n: int, n_actions: int) -> None:
        self.positions = np.empty((steps + 1, n, 2))
        self.gazes = np.empty((steps + 1, n, 2))
        self.actions = np.empty((steps + 1, n), dtype=np.int64)
        self.group_ids = np.empty((steps + 1, n), dtype=np.int64)
        self.expert_probs = np.empty((steps, n, n_actions))
        self.rewards = np.empty((steps, n))
        self.expert_actions = np.empty((steps, n), dtype=np.int64)
        # float32, as the env stores its history (observations equal bit for bit)
        self.positions32 = np.zeros((steps + 1, n, 2), dtype=np.float32)
        self.gazes32 = np.zeros((steps + 1, n, 2), dtype=np.float32)

    def record(self, world: World) -> None:
        t, n = world.t, self.actions.shape[1]  # the people: invisible partners are not recorded
        self.positions[t], self.gazes[t] = world.positions[:n], world.gazes[:n]
        self.positions32[t], self.gazes32[t] = world.positions[:n], world.gazes[:n]
        self.actions[t], self.group_ids[t] = world.actions[:n], world.group_ids[:n]

    def window(self, t: int, history: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``observe``'s inputs at step ``t``: float32 positions and gazes ``(1, H, n, 2)``,
        actions ``(1, H, n)`` and presence ``(1, n)``, the window padded with step 0 as the env's."""
        times = window_times(np.array([t]), history)[0]
        n = self.actions.shape[1]
        return (self.positions32[times][None], self.gazes32[times][None], self.actions[times][None],
                np.ones((1, n), dtype=bool))

    def observations(self, t: int, layout: ObservationLayout) -> dict[str, np.ndarray]:
        """The env's flat observations at step ``t`` (``observation_format="flat"``)."""
        observation = observe(*self.window(t, layout.history), n_neighbours=layout.n_neighbours,
                              n_actions=layout.n_actions)
        return dict(zip(agent_names(self.actions.shape[1]), layout.flatten(observation)[0]))


def _joint(chosen: Mapping[str, Any], n: int, n_actions: int) -> np.ndarray:
    names = agent_names(n)
    missing = [a for a in names if a not in chosen]
    if missing:
        raise ValueError(f"the policy gave no action for {missing}")
    joint = np.array([int(chosen[a]) for a in names], dtype=np.int64)
    bad = [(a, int(v)) for a, v in zip(names, joint) if not 0 <= v < n_actions]
    if bad:
        raise ValueError(f"the policy chose actions out of range 0 .. {n_actions - 1}: {bad}")
    return joint


def record_episode(
    layout: Layout,
    params: WorldParams,
    seed: int,
    steps: int,
    policy: Policy | None = None,
    observation_layout: ObservationLayout | None = None,
    on_step: Callable[[World], None] | None = None,
    expert_share: float = 0.0,
) -> Recording:
    """Run one episode of ``steps`` steps from ``layout`` and record it.

    Args:
        layout: the initial layout (``layout_source[k]``).
        params: the world's and the expert's parameters (scenario included).
        seed: the env's ``reset(seed=...)``.
        steps: ``T``, transitions (the env's ``max_cycles``).
        policy: who acts: ``None`` the expert (its sampled action, as
            ``infos[a]["expert_action"]``), else a callable on the env's flat observations.
        observation_layout: J/H/A of the observations given to ``policy``.
        on_step: called with the world at step 0 and after every step (e.g. to draw frames).
        expert_share: DAgger's beta: with a ``policy``, each person at each step takes the
            expert's sampled action with this probability and the policy's otherwise (coin
            flips from :func:`mixture_generator`; 0: the policy alone, 1: the expert alone).
    """
    if policy is not None and observation_layout is None:
        raise ValueError("a policy needs the observation_layout (J, H, A) of its observations")
    if not 0.0 <= float(expert_share) <= 1.0:
        raise ValueError(f"expert_share (beta) must be in [0, 1], got {expert_share!r}")
    if policy is None and on_step is None:
        return record_expert_episodes([layout], params, [seed], steps)[0]
    _, world_rng, expert_rng = episode_generators(seed)
    coin_rng = mixture_generator(seed)
    world = world_rules.initial(layout, params, world_rng)
    people = world.n_people
    buffers = _Buffers(steps, people, params.n_actions)
    buffers.record(world)
    if on_step is not None:
        on_step(world_rules.visible_world(world))
    for t in range(steps):
        probs = expert_rules.action_probs(world, params)
        expert_actions = expert_rules.sample_actions(probs, expert_rng)
        if policy is None:
            joint = expert_actions
        else:
            chosen = _joint(policy(buffers.observations(t, observation_layout)), people, params.n_actions)
            if expert_share > 0:
                chosen = np.where(coin_rng.random(people) < expert_share, expert_actions[:people], chosen)
            joint = world_rules.complete_actions(world, chosen, expert_actions)
        buffers.expert_actions[t] = expert_actions[:people]
        buffers.expert_probs[t] = probs[:people]
        buffers.rewards[t] = probs[np.arange(people), joint[:people]]
        world = world_rules.transition(world, joint, params, world_rng)
        buffers.record(world)
        if on_step is not None:
            on_step(world_rules.visible_world(world))
    return Recording(buffers.positions, buffers.gazes, buffers.actions, buffers.group_ids,
                     buffers.expert_probs, buffers.rewards, buffers.expert_actions)


def record_expert_episodes(layouts: list[Layout], params: WorldParams, seeds: list[int], steps: int) -> list[Recording]:
    """The expert's episodes from ``layouts[i]`` with ``reset(seed=seeds[i])``, all stepped as
    one batch of parties (the core's batch axis); episode i is exactly what
    ``record_episode(layouts[i], params, seeds[i], steps)`` records alone."""
    if len(layouts) != len(seeds):
        raise ValueError(f"{len(layouts)} layouts but {len(seeds)} seeds: one seed per episode")
    generators = [episode_generators(seed) for seed in seeds]
    worlds = [world_rules.initial(layout, params, g[1]) for layout, g in zip(layouts, generators)]
    people = [w.n_people for w in worlds]
    batch = pad_worlds(worlds, max(w.n_agents for w in worlds))
    world_rngs = [g[1] for g in generators]
    expert_draws = PartyRandom([g[2] for g in generators], batch.in_party.sum(axis=1))
    P, B = max(people), len(worlds)
    buffers = _BatchBuffers(steps, B, P, params.n_actions)
    buffers.record(batch)
    rows = np.arange(B)[:, None]
    for t in range(steps):
        probs = expert_rules.action_probs(batch, params)
        actions = expert_rules.sample_actions(probs, expert_draws)
        buffers.expert_actions[:, t] = actions[:, :P]
        buffers.expert_probs[:, t] = probs[:, :P]
        buffers.rewards[:, t] = probs[rows, np.arange(P), actions[:, :P]]
        batch = world_rules.transition(batch, actions, params, world_rngs)
        buffers.record(batch)
    return [buffers.recording(b, n) for b, n in enumerate(people)]


class _BatchBuffers:
    """A batch's episodes so far, people only (``(B, T+1, P, ...)``)."""

    def __init__(self, steps: int, B: int, P: int, n_actions: int) -> None:
        self.positions = np.empty((B, steps + 1, P, 2))
        self.gazes = np.empty((B, steps + 1, P, 2))
        self.actions = np.empty((B, steps + 1, P), dtype=np.int64)
        self.group_ids = np.empty((B, steps + 1, P), dtype=np.int64)
        self.expert_probs = np.empty((B, steps, P, n_actions))
        self.rewards = np.empty((B, steps, P))
        self.expert_actions = np.empty((B, steps, P), dtype=np.int64)

    def record(self, batch: World) -> None:
        P = self.actions.shape[2]
        t = int(batch.t[0])  # one episode length for all: they started together
        self.positions[:, t], self.gazes[:, t] = batch.positions[:, :P], batch.gazes[:, :P]
        self.actions[:, t], self.group_ids[:, t] = batch.actions[:, :P], batch.group_ids[:, :P]

    def recording(self, b: int, n: int) -> Recording:
        return Recording(*(np.ascontiguousarray(getattr(self, name)[b, :, :n]) for name in (
            "positions", "gazes", "actions", "group_ids", "expert_probs", "rewards", "expert_actions")))
