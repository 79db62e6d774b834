"""The world's state (:class:`World`), who is with whom (:class:`GroupView`), and helpers
shared by every rule set. Pure NumPy; nothing here mutates its inputs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import NamedTuple

import numpy as np

from social_party_env.core.actions import TALKING_ACTIONS, Action

# Plain ints and lookup tables indexed by action: IntEnum attribute access and np.isin are
# slow in the step loop. Public, so that the expert, rollouts and rendering share them.
SPEAKING, LISTENING, DISTRACTED, STRONGLY_ADDRESSING, WEAKLY_ADDRESSING, RESPONDING, MOVING = (int(a) for a in Action)
IS_TALKING = np.array([a in TALKING_ACTIONS for a in Action])
"""``IS_TALKING[action]``: the action holds the floor (speaking, addressing, responding)."""
IS_ADDRESSING = np.isin(np.arange(len(Action)), (STRONGLY_ADDRESSING, WEAKLY_ADDRESSING))
"""``IS_ADDRESSING[action]``: strong or weak addressing."""
IS_TALKING_TO_PARTNER = np.isin(np.arange(len(Action)), (STRONGLY_ADDRESSING, WEAKLY_ADDRESSING, RESPONDING))
"""``IS_TALKING_TO_PARTNER[action]``: addressing or responding (an action aimed at one person)."""
_EPS = 1e-9


@dataclass(frozen=True)
class World:
    """State of every agent at one step. Arrays are indexed by agent slot.

    Slots ``0 .. n_people - 1`` are the layout's people, in layout order. Under
    ``rules="paper"`` every person alone gets an invisible partner (the authors' simulator
    talks with them): its slot comes after all people, ``visible`` is False, and nothing
    outside the core sees it (the env observes, rewards and records people only).

    Attributes:
        positions: ``(n, 2)`` metres.
        gazes: ``(n, 2)`` unit gaze vectors.
        actions: ``(n,)`` current action (the one taken at the last step).
        group_ids: ``(n,)`` ground-truth group; changes only when a mover arrives.
        steps_in_action: ``(n,)`` steps spent in the current action (1 on its first step).
        turn_length: ``(n,)`` drawn length of the current speaking turn (steps).
        response_delay: ``(n,)`` drawn time an addressee waits before it responds (steps;
            under ``"attentive"``: how long the addresser addresses).
        respond_length: ``(n,)`` drawn RESPONDING time (steps; ``"attentive"`` only).
        partner: ``(n,)`` the other end of an address: for the addresser its addressee, for
            the addressee its addresser, else -1 (``"paper"``: kept from the address until the
            hand-over; ``"attentive"``: while addressing or responding).
        distraction_targets: ``(n, 2)`` the point the agent looks toward when it looks at no
            one in particular (metres): ``"attentive"``: where a distracted agent looks;
            ``"paper"``: every agent's look-at point (the authors' ``look_at``).
        move_targets: ``(n,)`` group a mover walks to, -1 when not walking.
        newcomer: ``(n,)`` joined its group and not yet welcomed (``"attentive"``).
        t: step counter (0 at reset).
        visible: ``(n,)`` a person of the layout (False: an invisible partner). Default: all.
        waiting_since: ``(n,)`` ``"paper"``: the step from which an addressee (or a welcomed
            newcomer) counts its response delay, -1 when not waiting. Default: all -1.
        floor_changed_at: ``(n,)`` ``"paper"``: the last step at which the agent's group
            changed speaker (the dynamic scenario's distraction onset counts from it).
            Default: all 0.
        home_gazes: ``(n, 2)`` the layout's gazes, which the static ``"paper"`` listeners
            look back along at a turn change. Default: ``gazes``.
    """

    positions: np.ndarray
    gazes: np.ndarray
    actions: np.ndarray
    group_ids: np.ndarray
    steps_in_action: np.ndarray
    turn_length: np.ndarray
    response_delay: np.ndarray
    respond_length: np.ndarray
    partner: np.ndarray
    distraction_targets: np.ndarray
    move_targets: np.ndarray
    newcomer: np.ndarray
    t: int = 0
    visible: np.ndarray = field(default=None)  # type: ignore[assignment]
    waiting_since: np.ndarray = field(default=None)  # type: ignore[assignment]
    floor_changed_at: np.ndarray = field(default=None)  # type: ignore[assignment]
    home_gazes: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        n = int(self.actions.shape[0])
        defaults = {
            "visible": lambda: np.ones(n, dtype=bool),
            "waiting_since": lambda: np.full(n, -1, dtype=np.int64),
            "floor_changed_at": lambda: np.zeros(n, dtype=np.int64),
            "home_gazes": lambda: np.asarray(self.gazes, dtype=np.float64).copy(),
        }
        for name, make in defaults.items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, make())

    @property
    def n_agents(self) -> int:
        """Slots in the world, invisible partners included."""
        return int(self.actions.shape[0])

    @cached_property
    def n_people(self) -> int:
        """The layout's people (the visible slots, which come first)."""
        return int(np.count_nonzero(self.visible))

    @cached_property
    def view(self) -> GroupView:
        """Who is with whom (computed once per world, shared by the rules and the expert)."""
        return group_view(self)


class GroupView(NamedTuple):
    """Who is with whom right now (derived from a :class:`World`, never stored)."""

    participant: np.ndarray  # (n,) not MOVING
    same_group: np.ndarray  # (n, n) both participants of the same group (diagonal included)
    others: np.ndarray  # (n, n) same_group without the diagonal
    n_others: np.ndarray  # (n,) other participants in my group
    holder: np.ndarray  # (n,) floor holder of my group, -1 if nobody talks
    centre_of_others: np.ndarray  # (n, 2) mean position of the other participants (own position if none)


def group_view(world: World) -> GroupView:
    n = world.n_agents
    participant = world.actions != MOVING
    same = (world.group_ids[:, None] == world.group_ids[None, :]) & participant[:, None] & participant[None, :]
    others = same & ~np.eye(n, dtype=bool)
    n_others = others.sum(axis=1)
    talking = IS_TALKING[world.actions] & participant
    # The floor holder is the group's talker who has talked longest (ties: lowest slot); the
    # expert sends every other talker back to listening, so with the expert it is unique.
    index = np.arange(n)
    score = np.where(same & talking[None, :], world.steps_in_action[None, :] * (n + 1) + (n - index)[None, :], -1)
    holder = np.where(score.max(axis=1) >= 0, score.argmax(axis=1), -1)
    counts = np.maximum(n_others, 1)[:, None]
    centre = np.where(n_others[:, None] > 0, (others.astype(float) @ world.positions) / counts, world.positions)
    return GroupView(participant, same, others, n_others, holder, centre)


def draw_duration(mean: float, noise: float, rng: np.random.Generator, size: int) -> np.ndarray:
    """``round(mean * (1 + noise * N(0, 1)))``, at least one step (relative noise)."""
    return np.maximum(1, np.rint(mean * (1.0 + noise * rng.standard_normal(size)))).astype(np.int64)


def draw_whole_steps(mean: float, sd: float, rng: np.random.Generator, size: int) -> np.ndarray:
    """``max(ceil(N(mean, sd)), 1)`` whole steps (absolute noise, the authors' draw)."""
    return np.maximum(1, np.ceil(mean + sd * rng.standard_normal(size))).astype(np.int64)


def unit(vectors: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Row-normalise ``vectors``; rows of (near) zero length take ``fallback`` instead: no NaN."""
    norm = np.sqrt((vectors * vectors).sum(axis=-1, keepdims=True))
    return np.where(norm > _EPS, vectors / np.maximum(norm, _EPS), fallback)


def choose_among(candidates: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """For each row of boolean ``candidates (k, n)`` one column uniformly, -1 for an empty row."""
    keys = np.where(candidates, rng.random(candidates.shape), -1.0)
    return np.where(candidates.any(axis=1), keys.argmax(axis=1), -1)


def pick_target_groups(world: World, rows: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A group for each new mover in ``rows`` to walk to, uniformly among the other groups
    with participants (-1 if there is none): one candidate column per group, so that big
    groups are not favoured."""
    view = world.view
    other_groups = (world.group_ids[None, :] != world.group_ids[rows][:, None]) & view.participant[None, :]
    first_of_group = np.zeros(world.n_agents, dtype=bool)
    _, first_index = np.unique(world.group_ids[view.participant], return_index=True)
    first_of_group[np.flatnonzero(view.participant)[first_index]] = True
    chosen = choose_among(other_groups & first_of_group[None, :], rng)
    return np.where(chosen >= 0, world.group_ids[np.maximum(chosen, 0)], -1)


def advance_steps(world: World, new: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(started, steps_in_action)`` after the joint action ``new``."""
    started = new != world.actions
    return started, np.where(started, 1, world.steps_in_action + 1)


def turn_gazes(gazes: np.ndarray, positions: np.ndarray, targets: np.ndarray, shift: float) -> np.ndarray:
    """``gaze <- normalize(shift * unit(target - pos) + (1 - shift) * gaze)``, NaN-free."""
    direction = unit(targets - positions, gazes)
    blended = shift * direction + (1.0 - shift) * gazes
    # exactly opposite target with shift 0.5: turn a quarter instead of dividing by zero
    perpendicular = np.stack([-gazes[:, 1], gazes[:, 0]], axis=1)
    return unit(blended, perpendicular)
