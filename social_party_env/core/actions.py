"""Conversational actions of the MGpi simulator.

The indices match the paper's confusion matrices: the static scenario uses the
first six, the dynamic scenario adds ``MOVING``.
"""

from __future__ import annotations

from enum import IntEnum


class Action(IntEnum):
    """One agent's conversational action (its whole decision at a step)."""

    SPEAKING = 0
    LISTENING = 1
    DISTRACTED = 2
    STRONGLY_ADDRESSING = 3
    WEAKLY_ADDRESSING = 4
    RESPONDING = 5
    MOVING = 6


#: Actions available in each scenario, in index order.
SCENARIO_ACTIONS: dict[str, tuple[Action, ...]] = {
    "static": tuple(Action)[:6],
    "dynamic": tuple(Action),
}

#: Actions during which an agent holds the floor of its group.
TALKING_ACTIONS: tuple[Action, ...] = (
    Action.SPEAKING,
    Action.STRONGLY_ADDRESSING,
    Action.WEAKLY_ADDRESSING,
    Action.RESPONDING,
)


def n_actions(scenario: str) -> int:
    """Number of actions of ``scenario`` (6 static, 7 dynamic)."""
    if scenario not in SCENARIO_ACTIONS:
        raise ValueError(
            f"unknown scenario {scenario!r}: expected one of {sorted(SCENARIO_ACTIONS)}"
        )
    return len(SCENARIO_ACTIONS[scenario])
