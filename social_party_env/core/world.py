"""The world's state and its rules, as pure NumPy functions (the functional core).

``initial(layout, params, rng)`` and ``transition(world, actions, params, rng)``
return new :class:`World` values and never mutate their inputs. The joint action
is the only thing agents decide; everything else (whom a listener looks at, whom
an addresser addresses, where a distracted agent looks, where a mover walks and
when it joins) is done here, and is well defined for ANY joint action.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property
from typing import NamedTuple

import numpy as np

from social_party_env.core.actions import TALKING_ACTIONS, Action
from social_party_env.core.params import WorldParams
from social_party_env.layouts.layout import Layout

# plain ints and lookup tables: IntEnum attribute access and np.isin are slow in the step loop
SPEAKING, LISTENING, DISTRACTED, STRONGLY_ADDRESSING, WEAKLY_ADDRESSING, RESPONDING, MOVING = (int(a) for a in Action)
_TALKING = np.array([a in TALKING_ACTIONS for a in Action])
_ADDRESSING = (STRONGLY_ADDRESSING, WEAKLY_ADDRESSING)
IS_ADDRESSING = np.isin(np.arange(len(Action)), _ADDRESSING)
IS_TALKING_TO_PARTNER = np.isin(np.arange(len(Action)), (*_ADDRESSING, RESPONDING))
_EPS = 1e-9


@dataclass(frozen=True)
class World:
    """State of every agent at one step. Arrays are indexed by agent slot.

    Attributes:
        positions: ``(n, 2)`` metres.
        gazes: ``(n, 2)`` unit gaze vectors.
        actions: ``(n,)`` current action (the one taken at the last step).
        group_ids: ``(n,)`` ground-truth group; changes only when a mover arrives.
        steps_in_action: ``(n,)`` steps spent in the current action (1 on its first step).
        turn_length: ``(n,)`` drawn length of the current speaking turn (steps).
        response_delay: ``(n,)`` drawn addressing time before the addressee responds (steps).
        respond_length: ``(n,)`` drawn RESPONDING time before taking the turn (steps).
        partner: ``(n,)`` addressee of an addresser, addresser of a responder, else -1.
        distraction_targets: ``(n, 2)`` point a distracted agent looks at (metres).
        move_targets: ``(n,)`` group a mover walks to, -1 when not walking.
        newcomer: ``(n,)`` joined its group and not yet welcomed (addressed or speaking).
        t: step counter (0 at reset).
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

    @property
    def n_agents(self) -> int:
        return int(self.actions.shape[0])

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
    talking = _TALKING[world.actions] & participant
    # The floor holder is the group's talker who has talked longest (ties: lowest slot); the
    # expert sends every other talker back to listening, so with the expert it is unique.
    index = np.arange(n)
    score = np.where(same & talking[None, :], world.steps_in_action[None, :] * (n + 1) + (n - index)[None, :], -1)
    holder = np.where(score.max(axis=1) >= 0, score.argmax(axis=1), -1)
    counts = np.maximum(n_others, 1)[:, None]
    centre = np.where(n_others[:, None] > 0, (others.astype(float) @ world.positions) / counts, world.positions)
    return GroupView(participant, same, others, n_others, holder, centre)


def draw_duration(mean: float, noise: float, rng: np.random.Generator, size: int) -> np.ndarray:
    """``round(mean * (1 + noise * N(0, 1)))``, at least one step."""
    return np.maximum(1, np.rint(mean * (1.0 + noise * rng.standard_normal(size)))).astype(np.int64)


def unit(vectors: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Row-normalise ``vectors``; rows of (near) zero length take ``fallback`` instead: no NaN."""
    norm = np.sqrt((vectors * vectors).sum(axis=-1, keepdims=True))
    return np.where(norm > _EPS, vectors / np.maximum(norm, _EPS), fallback)


def initial(layout: Layout, params: WorldParams, rng: np.random.Generator) -> World:
    """World at step 0: the layout's people, one speaker in every group of two or more.

    Each group's speaker is drawn uniformly and starts part-way into its turn (so that
    groups do not all hand over at the same step); listeners start part-way into
    listening; lone people start DISTRACTED.
    """
    n = layout.n_agents
    groups = layout.group_ids
    sizes = np.bincount(groups)[groups]
    # one speaker per multi-person group: the member with the smallest random key
    key = rng.random(n)
    order = np.lexsort((key, groups))
    first = np.ones(n, dtype=bool)
    first[1:] = groups[order][1:] != groups[order][:-1]
    speaker = np.zeros(n, dtype=bool)
    speaker[order[first]] = True
    speaker &= sizes > 1
    actions = np.where(sizes > 1, np.where(speaker, SPEAKING, LISTENING), DISTRACTED)
    turn_length = draw_duration(params.speak_steps, params.duration_noise, rng, n)
    steps = np.where(
        speaker,
        rng.integers(1, turn_length + 1),
        rng.integers(1, params.distraction_onset_steps + 1, size=n),
    ).astype(np.int64)
    gazes = layout.gazes
    world = World(
        positions=layout.positions.copy(),
        gazes=gazes,
        actions=actions.astype(np.int64),
        group_ids=groups.astype(np.int64).copy(),
        steps_in_action=steps,
        turn_length=turn_length,
        response_delay=draw_duration(params.response_delay_steps, params.duration_noise, rng, n),
        respond_length=draw_duration(params.respond_steps, params.duration_noise, rng, n),
        partner=np.full(n, -1, dtype=np.int64),
        distraction_targets=layout.positions + params.distraction_distance_m * gazes,
        move_targets=np.full(n, -1, dtype=np.int64),
        newcomer=np.zeros(n, dtype=bool),
        t=0,
    )
    return world


def _choose_among(candidates: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """For each row of boolean ``candidates (k, n)`` one column uniformly, -1 for an empty row."""
    keys = np.where(candidates, rng.random(candidates.shape), -1.0)
    return np.where(candidates.any(axis=1), keys.argmax(axis=1), -1)


def transition(world: World, actions: np.ndarray, params: WorldParams, rng: np.random.Generator) -> World:
    """Apply a joint action (one valid action index per agent) and advance one step."""
    n = world.n_agents
    new = np.asarray(actions, dtype=np.int64)
    old = world.actions
    started = new != old
    steps = np.where(started, 1, world.steps_in_action + 1)
    view_before = world.view
    index = np.arange(n)

    turn_length = world.turn_length.copy()
    start_speaking = started & (new == SPEAKING)
    if start_speaking.any():
        turn_length[start_speaking] = draw_duration(params.speak_steps, params.duration_noise, rng, int(start_speaking.sum()))

    response_delay = world.response_delay.copy()
    respond_length = world.respond_length.copy()
    partner = world.partner.copy()
    newcomer = world.newcomer & ~start_speaking

    addressing = (new == STRONGLY_ADDRESSING) | (new == WEAKLY_ADDRESSING)
    start_addressing = addressing & ~IS_ADDRESSING[old]
    if start_addressing.any():
        rows = np.flatnonzero(start_addressing)
        candidates = view_before.others[rows]
        # whom to address: a newcomer first (it is welcomed as the next speaker), else for strong
        # addressing a distracted member (to draw them back), else anyone in the group
        distracted = candidates & (old == DISTRACTED)[None, :]
        strong = (new[rows] == STRONGLY_ADDRESSING)[:, None]
        preferred = np.where(strong & distracted.any(axis=1, keepdims=True), distracted, candidates)
        fresh = candidates & newcomer[None, :]
        preferred = np.where(fresh.any(axis=1, keepdims=True), fresh, preferred)
        partner[rows] = _choose_among(preferred, rng)
        response_delay[rows] = draw_duration(params.response_delay_steps, params.duration_noise, rng, rows.size)
        addressed = partner[rows][partner[rows] >= 0]
        newcomer[addressed] = False

    start_responding = started & (new == RESPONDING)
    if start_responding.any():
        rows = np.flatnonzero(start_responding)
        # the responder answers whoever in its group is addressing it
        addresser = view_before.others[rows] & IS_ADDRESSING[old][None, :] & (world.partner[None, :] == rows[:, None])
        partner[rows] = np.where(addresser.any(axis=1), addresser.argmax(axis=1), -1)
        respond_length[rows] = draw_duration(params.respond_steps, params.duration_noise, rng, rows.size)
    partner[~(addressing | (new == RESPONDING))] = -1

    distraction_targets = world.distraction_targets.copy()
    start_distracted = started & (new == DISTRACTED)
    if start_distracted.any():
        rows = np.flatnonzero(start_distracted)
        away = unit(world.positions[rows] - view_before.centre_of_others[rows], world.gazes[rows])
        angle = np.arctan2(away[:, 1], away[:, 0]) + rng.uniform(-np.pi / 2, np.pi / 2, rows.size)
        distraction_targets[rows] = world.positions[rows] + params.distraction_distance_m * np.stack([np.cos(angle), np.sin(angle)], axis=1)

    move_targets = np.where(new == MOVING, world.move_targets, -1)
    start_moving = started & (new == MOVING)
    if start_moving.any():
        rows = np.flatnonzero(start_moving)
        # walk to another group, chosen uniformly among the groups of the other participants
        other_groups = (world.group_ids[None, :] != world.group_ids[rows][:, None]) & view_before.participant[None, :]
        # one candidate column per group (its first participant) so that big groups are not favoured
        first_of_group = np.zeros(n, dtype=bool)
        ids = world.group_ids[view_before.participant]
        _, first_index = np.unique(ids, return_index=True)
        first_of_group[np.flatnonzero(view_before.participant)[first_index]] = True
        chosen = _choose_among(other_groups & first_of_group[None, :], rng)
        move_targets[rows] = np.where(chosen >= 0, world.group_ids[np.maximum(chosen, 0)], -1)

    positions = world.positions.copy()
    group_ids = world.group_ids.copy()
    walking = move_targets >= 0
    join_points = positions.copy()
    if walking.any():
        participant_after = new != MOVING
        rows = np.flatnonzero(walking)
        members = (group_ids[None, :] == move_targets[rows][:, None]) & participant_after[None, :]
        count = members.sum(axis=1)
        gone = count == 0  # the target group walked away entirely: stop walking
        move_targets[rows[gone]] = -1
        keep = ~gone
        rows, members, count = rows[keep], members[keep], count[keep]
        if rows.size:
            centre = (members.astype(float) @ positions) / count[:, None]
            spread = np.sqrt((members * ((positions[None, :, 0] - centre[:, :1]) ** 2 + (positions[None, :, 1] - centre[:, 1:]) ** 2)).sum(axis=1) / count)
            radius = np.where(count == 1, params.lone_join_distance_m, np.maximum(spread, params.min_join_radius_m))
            outward = unit(positions[rows] - centre, world.gazes[rows])
            target = centre + radius[:, None] * outward
            to_target = target - positions[rows]
            distance = np.linalg.norm(to_target, axis=1)
            step = unit(to_target, np.zeros_like(to_target)) * np.minimum(distance, params.walk_speed_m)[:, None]
            # keep personal space: push away from anyone too close (the target's members included)
            offsets = positions[rows][:, None, :] - positions[None, :, :]
            gaps = np.linalg.norm(offsets, axis=2)
            near = (gaps < params.personal_space_m) & (index[None, :] != rows[:, None])
            push = (near * (params.personal_space_m - gaps))[:, :, None] * unit(offsets, np.zeros_like(offsets))
            step = step + 0.5 * push.sum(axis=1)
            positions[rows] = positions[rows] + step
            join_points[rows] = target
            arrived = np.linalg.norm(target - positions[rows], axis=1) < params.arrive_distance_m
            joined = rows[arrived]
            group_ids[joined] = move_targets[joined]
            move_targets[joined] = -1
            newcomer[joined] = True

    after = World(
        positions=positions,
        gazes=world.gazes,
        actions=new,
        group_ids=group_ids,
        steps_in_action=steps,
        turn_length=turn_length,
        response_delay=response_delay,
        respond_length=respond_length,
        partner=partner,
        distraction_targets=distraction_targets,
        move_targets=move_targets,
        newcomer=newcomer,
        t=world.t + 1,
    )
    turned = replace(after, gazes=_turn_gazes(after, join_points, params))
    turned.__dict__["view"] = after.view  # the view does not depend on gazes: keep it
    return turned


def gaze_targets(world: World, join_points: np.ndarray | None = None) -> np.ndarray:
    """The point each agent looks toward under its current action (metres).

    Listener: its group's floor holder (the group's centre when nobody talks).
    Speaker: the centre of the other members. Addresser / responder: its partner.
    Distracted: its distraction point. Mover: its joining spot. Alone: straight ahead.
    """
    view = world.view
    ahead = world.positions + world.gazes
    actions = world.actions
    has_others = view.n_others > 0
    centre = np.where(has_others[:, None], view.centre_of_others, ahead)
    holder_pos = np.where((view.holder >= 0)[:, None], world.positions[np.maximum(view.holder, 0)], centre)
    partner_ok = world.partner >= 0
    partner_pos = np.where(partner_ok[:, None], world.positions[np.maximum(world.partner, 0)], centre)
    targets = centre.copy()
    targets = np.where((actions == LISTENING)[:, None], holder_pos, targets)
    listening_self = (actions == LISTENING) & (view.holder == np.arange(world.n_agents))
    targets = np.where(listening_self[:, None], centre, targets)
    talking_to = IS_TALKING_TO_PARTNER[actions]
    targets = np.where(talking_to[:, None], partner_pos, targets)
    targets = np.where((actions == DISTRACTED)[:, None], world.distraction_targets, targets)
    moving = actions == MOVING
    if join_points is not None:
        walking = moving & (world.move_targets >= 0)
        targets = np.where(walking[:, None], join_points, targets)
    return targets


def _turn_gazes(world: World, join_points: np.ndarray, params: WorldParams) -> np.ndarray:
    """``gaze <- normalize(shift * unit(target - pos) + (1 - shift) * gaze)``, NaN-free."""
    gazes = world.gazes
    direction = unit(gaze_targets(world, join_points) - world.positions, gazes)
    blended = params.shift * direction + (1.0 - params.shift) * gazes
    # exactly opposite target with shift 0.5: turn a quarter instead of dividing by zero
    perpendicular = np.stack([-gazes[:, 1], gazes[:, 0]], axis=1)
    return unit(blended, perpendicular)
