"""The scripted expert: the paper's per-group turn-taking rules.

The expert is a stateless function of the world: :func:`action_probs` maps a
:class:`~social_party_env.core.world.World` to a distribution over each agent's
next action, and :func:`sample_actions` draws from it with a caller's generator.
All the memory the rules need (turn lengths, counters, addressees) lives in the
world. Rules, for each agent, first match wins:

1. **Mover** (MOVING): keeps MOVING while walking; once arrived (or if its target
   group is gone) it LISTENS, or is DISTRACTED if nobody else is in its group.
2. **Alone** (no other participant in its group): DISTRACTED. A lone person does
   not start walking (only distracted members of groups of at least
   ``min_group_to_leave`` do), and no invisible partner is invented.
3. **Floor holder** (the group's talker; see ``group_view``):
   SPEAKING until its drawn turn length, then STRONGLY_ADDRESSING if a group member
   is DISTRACTED, else WEAKLY_ADDRESSING (the world picks the addressee, a newcomer
   first); addressing lasts its drawn response delay, then the holder LISTENS while
   the addressee RESPONDS; a holder whose addressee has left resumes SPEAKING; a
   responder RESPONDS for its drawn time, then SPEAKS (a new turn).
4. **Other talkers** (more than one talker in a group, possible under other
   policies): LISTENING.
5. **Addressee at hand-over** (the holder addresses it and its delay is over):
   RESPONDING.
6. **Nobody talks** in the group: its lowest slot takes the floor (SPEAKING).
7. **Distracted member**: LISTENS again when the holder STRONGLY_ADDRESSES;
   otherwise stays DISTRACTED, except in the dynamic scenario, where a member of a
   group of at least ``min_group_to_leave`` participants, with another group in the
   room, starts MOVING with probability ``p_move``.
8. **Listener**: after ``distraction_onset_steps`` of listening becomes DISTRACTED
   with probability ``p_distract``; the current addressee stays attentive.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from social_party_env.core.params import WorldParams
from social_party_env.core.world import (
    _TALKING,
    DISTRACTED,
    IS_ADDRESSING,
    LISTENING,
    MOVING,
    RESPONDING,
    SPEAKING,
    STRONGLY_ADDRESSING,
    WEAKLY_ADDRESSING,
    World,
)


class ScriptedPolicy(Protocol):
    """What a scripted policy offers the env: probabilities from the world state."""

    def action_probs(self, world: World, params: WorldParams) -> np.ndarray: ...


def action_probs(world: World, params: WorldParams) -> np.ndarray:
    """``(n_agents, n_actions)`` probability of each next action under the expert's rules."""
    n, n_actions = world.n_agents, params.n_actions
    view = world.view
    actions, steps, index = world.actions, world.steps_in_action, np.arange(n)
    # primary (deterministic) choice; stochastic rules set an alternative and its probability
    choice = np.full(n, LISTENING)
    alternative = np.full(n, LISTENING)
    p_alternative = np.zeros(n)
    decided = np.zeros(n, dtype=bool)

    def rule(where: np.ndarray, action: np.ndarray | int) -> None:
        nonlocal decided
        where = where & ~decided
        choice[where] = action if np.isscalar(action) else np.asarray(action)[where]
        decided |= where

    moving = actions == MOVING
    alone = view.n_others == 0
    rule(moving & (world.move_targets >= 0), MOVING)
    rule(moving, np.where(alone, DISTRACTED, LISTENING))
    rule(alone, DISTRACTED)

    holder = view.holder
    is_holder = holder == index
    holder_action = np.where(holder >= 0, actions[np.maximum(holder, 0)], -1)
    others_distracted = (view.others & (actions == DISTRACTED)[None, :]).any(axis=1)
    address = np.where(others_distracted, STRONGLY_ADDRESSING, WEAKLY_ADDRESSING)
    speaking = actions == SPEAKING
    rule(is_holder & speaking & (steps < world.turn_length), SPEAKING)
    rule(is_holder & speaking, address)
    addressing = IS_ADDRESSING[actions]
    partner = world.partner
    partner_ok = (partner >= 0) & view.others[index, np.maximum(partner, 0)]
    rule(is_holder & addressing & ~partner_ok, SPEAKING)
    rule(is_holder & addressing & (steps < world.response_delay), actions)
    rule(is_holder & addressing, LISTENING)
    responding = actions == RESPONDING
    rule(is_holder & responding & (steps < world.respond_length), RESPONDING)
    rule(is_holder & responding, SPEAKING)
    rule(_TALKING[actions], LISTENING)  # talkers that do not hold the floor

    holder_safe = np.maximum(holder, 0)
    handing_over = (
        (holder >= 0)
        & IS_ADDRESSING[np.maximum(holder_action, 0)] & (holder_action >= 0)
        & (partner[holder_safe] == index)
        & (steps[holder_safe] >= world.response_delay[holder_safe])
        & partner_ok[holder_safe]
    )
    rule(handing_over, RESPONDING)
    # nobody talks: the lowest slot of the group takes the floor
    lowest = np.where(view.same_group, index[None, :], n).min(axis=1)
    rule((holder < 0) & (lowest == index), SPEAKING)

    distracted = actions == DISTRACTED
    rule(distracted & (holder_action == STRONGLY_ADDRESSING), LISTENING)
    can_leave = np.zeros(n, dtype=bool)
    if params.scenario == "dynamic":
        other_group_exists = (
            (world.group_ids[None, :] != world.group_ids[:, None]) & view.participant[None, :]
        ).any(axis=1)
        can_leave = distracted & (view.n_others + 1 >= params.min_group_to_leave) & other_group_exists & ~decided
        alternative[can_leave] = MOVING
        p_alternative[can_leave] = params.p_move
    rule(distracted, DISTRACTED)

    addressee = (holder >= 0) & IS_ADDRESSING[np.maximum(holder_action, 0)] & (holder_action >= 0) & (partner[holder_safe] == index)
    may_drift = ~decided & (actions == LISTENING) & (steps >= params.distraction_onset_steps) & ~addressee
    alternative[may_drift] = DISTRACTED
    p_alternative[may_drift] = params.p_distract
    rule(np.ones(n, dtype=bool), LISTENING)

    probs = np.zeros((n, n_actions))
    probs[index, choice] += 1.0 - p_alternative
    probs[index, alternative] += p_alternative
    return probs


def sample_actions(probs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One action per row of ``probs`` by inverse-CDF sampling (one uniform per agent)."""
    cdf = np.cumsum(probs, axis=1)
    u = rng.random(probs.shape[0])[:, None] * cdf[:, -1:]
    return np.minimum((u >= cdf).sum(axis=1), probs.shape[1] - 1)


class Expert:
    """The scripted expert behind the :class:`ScriptedPolicy` interface."""

    def action_probs(self, world: World, params: WorldParams) -> np.ndarray:
        return action_probs(world, params)

    def act(self, world: World, params: WorldParams, rng: np.random.Generator) -> np.ndarray:
        return sample_actions(action_probs(world, params), rng)
