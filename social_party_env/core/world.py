"""The world's rules, as pure NumPy functions (the functional core).

``initial(layout, params, rng)`` and ``transition(world, actions, params, rng)``
return new :class:`World` values and never mutate their inputs. The joint action
is the only thing agents decide; everything else (whom an addresser addresses, where
people look, where a mover walks and when it joins) is done here, and is well defined
for ANY joint action. ``params.rules`` picks the rule set:
:mod:`social_party_env.core.paper` (the authors' simulator, the default) or
:mod:`social_party_env.core.attentive`.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from social_party_env.core import attentive, paper
from social_party_env.core.params import WorldParams
from social_party_env.core.state import (  # noqa: F401  (re-exported: the world's public names)
    DISTRACTED,
    IS_ADDRESSING,
    IS_TALKING,
    IS_TALKING_TO_PARTNER,
    LISTENING,
    MOVING,
    RESPONDING,
    SPEAKING,
    STRONGLY_ADDRESSING,
    WEAKLY_ADDRESSING,
    GroupView,
    PartyRandom,
    World,
    as_batch,
    draw_duration,
    draw_whole_steps,
    group_view,
    pad_worlds,
    party,
    unit,
)
from social_party_env.layouts.layout import Layout

RULES = {"paper": paper, "attentive": attentive}
"""Each rule set's module: its ``initial``, ``transition`` and ``action_probs``."""


def initial(layout: Layout, params: WorldParams, rng: np.random.Generator) -> World:
    """World of one party at step 0 from ``layout`` under ``params.rules``."""
    return RULES[params.rules].initial(layout, params, rng)


def initial_batch(layouts, params: WorldParams, rngs, slots: int) -> World:
    """A batch of parties at step 0, party b from ``layouts[b]`` with generator ``rngs[b]``,
    each padded to ``slots`` slots: party b is exactly ``initial(layouts[b], params, rngs[b])``."""
    return pad_worlds([initial(layout, params, rng) for layout, rng in zip(layouts, rngs)], slots)


def transition(world: World, actions: np.ndarray, params: WorldParams, rng) -> World:
    """Apply a joint action (one valid action index per slot, invisible partners included:
    see :func:`complete_actions`) and advance one step under ``params.rules``.

    One party (``rng`` a generator) or a batch (``(B, n)`` actions, one generator per
    party): the same code, a party alone being a batch of one."""
    actions = np.asarray(actions)
    if actions.shape != world.actions.shape:
        raise ValueError(
            f"transition() needs one action per world slot: shape {world.actions.shape}, got {actions.shape}"
            + (" (use complete_actions() to add the invisible partners' actions)"
               if np.any(world.n_agents > world.n_people) else "")
        )
    return RULES[params.rules].transition(world, actions, params, rng)


def complete_actions(world: World, people_actions: np.ndarray, expert_actions: np.ndarray) -> np.ndarray:
    """The joint action of every slot: the people's own, the expert's for invisible partners.

    A batch: ``people_actions (B, k)`` for the first ``k`` slots of each party (a person's
    slot takes its action; a slot that is no person, the expert's); padding slots keep
    their action."""
    full = np.asarray(expert_actions, dtype=np.int64).copy()
    if not world.batched:
        full[: world.n_people] = people_actions
        return full
    k = min(np.shape(people_actions)[1], world.n_agents)
    full[:, :k] = np.where(world.visible[:, :k], people_actions[:, :k], full[:, :k])
    return np.where(world.in_party, full, world.actions)


def visible_world(world: World) -> World:
    """The same world restricted to the layout's people (for drawing and recording);
    links to invisible partners read -1."""
    people = world.n_people
    if people == world.n_agents:
        return world
    cut = {
        name: getattr(world, name)[:people]
        for name in (
            "positions", "gazes", "actions", "group_ids", "steps_in_action", "turn_length", "response_delay",
            "respond_length", "distraction_targets", "move_targets", "newcomer", "visible", "waiting_since",
            "floor_changed_at", "home_gazes",
        )
    }
    partner = world.partner[:people]
    return replace(world, partner=np.where(partner < people, partner, -1), **cut)
