"""Worlds built by hand for the rule-by-rule tests of both rule sets."""

from __future__ import annotations

import numpy as np

from social_party_env.core.state import World


def hand_world(actions, groups=None, positions=None, t=10, **fields) -> World:
    """A world built by hand: people on a circle of radius 1 m facing its centre (or at
    ``positions``), every counter neutral unless given."""
    actions = np.asarray(actions, dtype=np.int64)
    n = actions.size
    angle = 2 * np.pi * np.arange(n) / n
    if positions is None:
        positions = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    positions = np.asarray(positions, dtype=np.float64)
    gazes = -positions / np.maximum(np.linalg.norm(positions, axis=1, keepdims=True), 1e-9)
    base = dict(
        positions=positions,
        gazes=gazes,
        actions=actions,
        group_ids=np.zeros(n, dtype=np.int64) if groups is None else np.asarray(groups, dtype=np.int64),
        steps_in_action=np.full(n, 3, dtype=np.int64),
        turn_length=np.full(n, 10, dtype=np.int64),
        response_delay=np.full(n, 4, dtype=np.int64),
        respond_length=np.ones(n, dtype=np.int64),
        partner=np.full(n, -1, dtype=np.int64),
        distraction_targets=positions + 0.01 * gazes,
        move_targets=np.full(n, -1, dtype=np.int64),
        newcomer=np.zeros(n, dtype=bool),
        t=t,
    )
    for name, value in fields.items():
        base[name] = np.asarray(value) if not np.isscalar(value) else value
    return World(**base)
