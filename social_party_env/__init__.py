"""social_party_env: the MGpi conversational-group simulator as a PettingZoo env."""

from __future__ import annotations

from social_party_env.core import (
    RULE_SETS,
    TALKING_ACTIONS,
    Action,
    Observation,
    ObservationLayout,
    World,
    WorldParams,
)
from social_party_env.layouts.layout import Layout

__version__ = "0.1.0"
__all__ = [
    "Action", "Layout", "Observation", "ObservationLayout", "RULE_SETS", "TALKING_ACTIONS", "World", "WorldParams",
    "social_party_v0",
]


def _register() -> None:
    from pettingzoo import aec_registry, parallel_registry, register

    if "SocialParty-v0" not in parallel_registry:
        register("parallel", "SocialParty-v0", "social_party_env.social_party_v0:parallel_env")
    if "SocialParty-v0" not in aec_registry:
        register("aec", "SocialParty-v0", "social_party_env.social_party_v0:env")


_register()


from social_party_env import social_party_v0  # noqa: E402  (after registration helpers)
