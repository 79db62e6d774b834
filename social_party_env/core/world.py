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
    World,
    draw_duration,
    draw_whole_steps,
    group_view,
    unit,
)
from social_party_env.layouts.layout import Layout

RULES = {"paper": paper, "attentive": attentive}
"""Each rule set's module: its ``initial``, ``transition`` and ``action_probs``."""


def initial(layout: Layout, params: WorldParams, rng: np.random.Generator) -> World:
    """World at step 0 from ``layout`` under ``params.rules``."""
    return RULES[params.rules].initial(layout, params, rng)


def transition(world: World, actions: np.ndarray, params: WorldParams, rng: np.random.Generator) -> World:
    """Apply a joint action (one valid action index per slot, invisible partners included:
    see :func:`complete_actions`) and advance one step under ``params.rules``."""
    actions = np.asarray(actions)
    if actions.shape != (world.n_agents,):
        raise ValueError(
            f"transition() needs one action per world slot: shape ({world.n_agents},), got {actions.shape}"
            + (" (use complete_actions() to add the invisible partners' actions)" if world.n_agents > world.n_people else "")
        )
    return RULES[params.rules].transition(world, actions, params, rng)


def complete_actions(world: World, people_actions: np.ndarray, expert_actions: np.ndarray) -> np.ndarray:
    """The joint action of every slot: the people's own, the expert's for invisible partners."""
    full = np.asarray(expert_actions, dtype=np.int64).copy()
    full[: world.n_people] = people_actions
    return full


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
