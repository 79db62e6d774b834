"""The functional core: actions, parameters, the world's rules, the expert, observations."""

from social_party_env.core.actions import SCENARIO_ACTIONS, TALKING_ACTIONS, Action, n_actions
from social_party_env.core.expert import Expert, action_probs, sample_actions
from social_party_env.core.observation import (
    Observation,
    ObservationLayout,
    observe,
    pairwise_relative,
    rotate_into_frame,
    window_times,
)
from social_party_env.core.params import RULE_SETS, WorldParams
from social_party_env.core.world import World, group_view, initial, transition

__all__ = [
    "Action", "SCENARIO_ACTIONS", "TALKING_ACTIONS", "n_actions", "Expert", "action_probs",
    "sample_actions", "Observation", "ObservationLayout", "observe", "pairwise_relative",
    "rotate_into_frame", "window_times", "RULE_SETS", "WorldParams", "World", "group_view", "initial", "transition",
]
