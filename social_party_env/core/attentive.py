"""The ``"attentive"`` rule set: this project's alternative to the paper's rules.

Its world dynamics (:func:`initial`, :func:`transition`) and its expert
(:func:`action_probs`). Differences from the paper's rules (``docs/fidelity.md``):
addressing lasts the whole response delay, responding two steps, durations carry
relative noise, a distracted member is preferred as the next speaker and comes back
when strongly addressed, listeners look at the floor holder, people alone stay
DISTRACTED, and movers walk to a spot on the group's ring. Expert rules, for each
agent, first match wins:

1. **Mover** (MOVING): keeps MOVING while walking; once arrived (or if its target
   group is gone) it is DISTRACTED. (v0.1's rule meant it to LISTEN when others are in
   its group, but a mover is nobody's group member in ``group_view``, so it always
   counts as alone; kept as it is, as changing it would change every dynamic
   demonstration. A newcomer is then addressed first, and responds.)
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

from dataclasses import replace

import numpy as np

from social_party_env.core.params import WorldParams
from social_party_env.core.state import (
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
    FirstMatch,
    PartyRandom,
    World,
    advance_steps,
    choose_among,
    draw_duration,
    member_centres,
    one_or_batch,
    one_per_group,
    party_row_sums,
    pick_target_groups,
    transition_one_or_batch,
    turn_gazes,
    unit,
)
from social_party_env.layouts.layout import Layout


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
    speaker = one_per_group(groups, rng)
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


def transition(world: World, actions: np.ndarray, params: WorldParams, rng) -> World:
    """Apply a joint action (one valid action index per slot) and advance one step: one
    party (``rng`` a generator) or a batch (``(B, n)`` actions, one generator per party)."""
    return transition_one_or_batch(_transition, world, actions, params, rng)


def _transition(world: World, actions: np.ndarray, params: WorldParams, rng: PartyRandom) -> World:
    """:func:`transition` of a batch of parties."""
    new = np.asarray(actions, dtype=np.int64)
    started, steps = advance_steps(world, new)
    start_speaking = started & (new == SPEAKING)
    memory = {
        "turn_length": world.turn_length.copy(),
        "response_delay": world.response_delay.copy(),
        "respond_length": world.respond_length.copy(),
        "partner": world.partner.copy(),
        "newcomer": world.newcomer & ~start_speaking,
        "distraction_targets": world.distraction_targets.copy(),
    }
    # the generator is drawn from in this order: turns, addressees, responses, distraction, moves
    if start_speaking.any():
        rows = np.nonzero(start_speaking)
        memory["turn_length"][rows] = draw_duration(
            params.speak_steps, params.duration_noise, rng.rows(rows[0]), rows[0].size)
    _address(world, new, params, rng, memory)
    _respond(world, new, started, params, rng, memory)
    _distract(world, new, started, params, rng, memory)
    move_targets = np.where(new == MOVING, world.move_targets, -1)
    start_moving = started & (new == MOVING)
    if start_moving.any():
        rows = np.nonzero(start_moving)
        move_targets[rows] = pick_target_groups(world, rows, rng.rows(rows[0]))
    positions, group_ids, join_points = _walk(world, new, move_targets, params, memory["newcomer"])
    after = World(positions=positions, gazes=world.gazes, actions=new, group_ids=group_ids, steps_in_action=steps,
                  move_targets=move_targets, t=world.t + 1, visible=world.visible, in_party=world.in_party, **memory)
    turned = replace(after, gazes=_turn_gazes(after, join_points, params))
    turned.__dict__["view"] = after.view  # the view does not depend on gazes: keep it
    return turned


def _address(world: World, new: np.ndarray, params: WorldParams, rng: PartyRandom, memory: dict) -> None:
    parties, rows = np.nonzero(IS_ADDRESSING[new] & ~IS_ADDRESSING[world.actions])
    if rows.size == 0:
        return
    candidates = world.view.others[parties, rows]
    # whom to address: a newcomer first (it is welcomed as the next speaker), else for strong
    # addressing a distracted member (to draw them back), else anyone in the group
    distracted = candidates & (world.actions == DISTRACTED)[parties]
    strong = (new[parties, rows] == STRONGLY_ADDRESSING)[:, None]
    preferred = np.where(strong & distracted.any(axis=1, keepdims=True), distracted, candidates)
    fresh = candidates & memory["newcomer"][parties]
    preferred = np.where(fresh.any(axis=1, keepdims=True), fresh, preferred)
    partner = memory["partner"]
    chosen = choose_among(preferred, rng.rows(parties))
    partner[parties, rows] = chosen
    memory["response_delay"][parties, rows] = draw_duration(
        params.response_delay_steps, params.duration_noise, rng.rows(parties), rows.size)
    memory["newcomer"][parties[chosen >= 0], chosen[chosen >= 0]] = False


def _respond(world: World, new: np.ndarray, started: np.ndarray, params: WorldParams, rng: PartyRandom,
             memory: dict) -> None:
    partner = memory["partner"]
    parties, rows = np.nonzero(started & (new == RESPONDING))
    if rows.size:
        # the responder answers whoever in its group is addressing it
        addresser = (world.view.others[parties, rows] & IS_ADDRESSING[world.actions][parties]
                     & (world.partner[parties] == rows[:, None]))
        partner[parties, rows] = np.where(addresser.any(axis=1), addresser.argmax(axis=1), -1)
        memory["respond_length"][parties, rows] = draw_duration(
            params.respond_steps, params.duration_noise, rng.rows(parties), rows.size)
    partner[~(IS_ADDRESSING[new] | (new == RESPONDING))] = -1


def _distract(world: World, new: np.ndarray, started: np.ndarray, params: WorldParams, rng: PartyRandom,
              memory: dict) -> None:
    rows = np.nonzero(started & (new == DISTRACTED))
    if rows[0].size == 0:
        return
    away = unit(world.positions[rows] - world.view.centre_of_others[rows], world.gazes[rows])
    angle = np.arctan2(away[:, 1], away[:, 0]) + rng.rows(rows[0]).uniform(-np.pi / 2, np.pi / 2, rows[0].size)
    memory["distraction_targets"][rows] = world.positions[rows] + params.distraction_distance_m * np.stack(
        [np.cos(angle), np.sin(angle)], axis=1)


def _walk(world: World, new: np.ndarray, move_targets: np.ndarray, params: WorldParams, newcomer: np.ndarray):
    """Movers step toward their joining spots and join on arrival; ``(positions, group_ids, join_points)``."""
    positions, group_ids = world.positions.copy(), world.group_ids.copy()
    join_points = positions.copy()
    parties, rows = np.nonzero(move_targets >= 0)
    if rows.size == 0:
        return positions, group_ids, join_points
    members = (group_ids[parties] == move_targets[parties, rows][:, None]) & (new[parties] != MOVING)
    count = members.sum(axis=1)
    gone = count == 0
    move_targets[parties[gone], rows[gone]] = -1  # the target group walked away entirely: stop walking
    parties, rows, members, count = parties[~gone], rows[~gone], members[~gone], count[~gone]
    if rows.size == 0:
        return positions, group_ids, join_points
    around = positions[parties]  # (k, n, 2): each mover's room
    slots = world.in_party.sum(axis=-1)
    centre = member_centres(members, positions, parties, slots) / count[:, None]
    squares = members * ((around[:, :, 0] - centre[:, :1]) ** 2 + (around[:, :, 1] - centre[:, 1:]) ** 2)
    spread = np.sqrt(party_row_sums(squares, parties, slots) / count)
    radius = np.where(count == 1, params.lone_join_distance_m, np.maximum(spread, params.min_join_radius_m))
    here = positions[parties, rows]
    target = centre + radius[:, None] * unit(here - centre, world.gazes[parties, rows])
    to_target = target - here
    distance = np.linalg.norm(to_target, axis=1)
    step = unit(to_target, np.zeros_like(to_target)) * np.minimum(distance, params.walk_speed)[:, None]
    # keep personal space: push away from anyone too close (the target's members included)
    offsets = here[:, None, :] - around
    gaps = np.linalg.norm(offsets, axis=2)
    near = (gaps < params.personal_space) & (np.arange(world.n_agents)[None, :] != rows[:, None]) & world.in_party[parties]
    push = (near * (params.personal_space - gaps))[:, :, None] * unit(offsets, np.zeros_like(offsets))
    positions[parties, rows] = here + step + 0.5 * push.sum(axis=1)
    join_points[parties, rows] = target
    arrived = np.linalg.norm(target - positions[parties, rows], axis=1) < params.arrive_distance_m
    joined = (parties[arrived], rows[arrived])
    group_ids[joined] = move_targets[joined]
    move_targets[joined] = -1
    newcomer[joined] = True
    return positions, group_ids, join_points


def gaze_targets(world: World, join_points: np.ndarray | None = None) -> np.ndarray:
    """The point each agent looks toward under its current action (metres), ``(n, 2)``
    (``(B, n, 2)`` for a batch).

    Listener: its group's floor holder (the group's centre when nobody talks).
    Speaker: the centre of the other members. Addresser / responder: its partner.
    Distracted: its distraction point. Mover: its joining spot. Alone: straight ahead.
    """
    return one_or_batch(_gaze_targets, world, join_points)


def _gaze_targets(world: World, join_points: np.ndarray | None) -> np.ndarray:
    view = world.view
    ahead = world.positions + world.gazes
    actions = world.actions
    has_others = view.n_others > 0
    centre = np.where(has_others[..., None], view.centre_of_others, ahead)

    def position_of(slots: np.ndarray) -> np.ndarray:
        return np.take_along_axis(world.positions, np.maximum(slots, 0)[..., None], axis=-2)

    holder_pos = np.where((view.holder >= 0)[..., None], position_of(view.holder), centre)
    partner_ok = world.partner >= 0
    partner_pos = np.where(partner_ok[..., None], position_of(world.partner), centre)
    targets = centre.copy()
    targets = np.where((actions == LISTENING)[..., None], holder_pos, targets)
    listening_self = (actions == LISTENING) & (view.holder == np.arange(world.n_agents))
    targets = np.where(listening_self[..., None], centre, targets)
    talking_to = IS_TALKING_TO_PARTNER[actions]
    targets = np.where(talking_to[..., None], partner_pos, targets)
    targets = np.where((actions == DISTRACTED)[..., None], world.distraction_targets, targets)
    moving = actions == MOVING
    if join_points is not None:
        walking = moving & (world.move_targets >= 0)
        targets = np.where(walking[..., None], join_points, targets)
    return targets


def _turn_gazes(world: World, join_points: np.ndarray, params: WorldParams) -> np.ndarray:
    return turn_gazes(world.gazes, world.positions, _gaze_targets(world, join_points), params.shift)


def action_probs(world: World, params: WorldParams) -> np.ndarray:
    """``(n, n_actions)`` probability of each next action under the attentive rules
    (``(B, n, n_actions)`` for a batch of parties)."""
    return one_or_batch(_action_probs, world, params)


def _action_probs(world: World, params: WorldParams) -> np.ndarray:
    n = world.n_agents
    view = world.view
    actions, steps, index = world.actions, world.steps_in_action, np.arange(n)
    rules = FirstMatch(actions.shape)
    rule = rules.deterministic

    moving = actions == MOVING
    alone = view.n_others == 0
    rule(moving & (world.move_targets >= 0), MOVING)
    rule(moving, np.where(alone, DISTRACTED, LISTENING))
    rule(alone, DISTRACTED)

    holder = view.holder
    is_holder = holder == index
    holder_safe = np.maximum(holder, 0)

    def of_holder(values: np.ndarray) -> np.ndarray:
        return np.take_along_axis(values, holder_safe, axis=-1)

    holder_action = np.where(holder >= 0, of_holder(actions), -1)
    others_distracted = (view.others & (actions == DISTRACTED)[:, None, :]).any(axis=-1)
    address = np.where(others_distracted, STRONGLY_ADDRESSING, WEAKLY_ADDRESSING)
    speaking = actions == SPEAKING
    rule(is_holder & speaking & (steps < world.turn_length), SPEAKING)
    rule(is_holder & speaking, address)
    addressing = IS_ADDRESSING[actions]
    partner = world.partner
    partner_ok = (partner >= 0) & np.take_along_axis(view.others, np.maximum(partner, 0)[..., None], axis=-1)[..., 0]
    rule(is_holder & addressing & ~partner_ok, SPEAKING)
    rule(is_holder & addressing & (steps < world.response_delay), actions)
    rule(is_holder & addressing, LISTENING)
    responding = actions == RESPONDING
    rule(is_holder & responding & (steps < world.respond_length), RESPONDING)
    rule(is_holder & responding, SPEAKING)
    rule(IS_TALKING[actions], LISTENING)  # talkers that do not hold the floor

    holder_addresses_me = (
        (holder >= 0)
        & IS_ADDRESSING[np.maximum(holder_action, 0)] & (holder_action >= 0)
        & (of_holder(partner) == index)
    )
    handing_over = holder_addresses_me & (of_holder(steps) >= of_holder(world.response_delay)) & of_holder(partner_ok)
    rule(handing_over, RESPONDING)
    # nobody talks: the lowest slot of the group takes the floor
    lowest = np.where(view.same_group, index, n).min(axis=-1)
    rule((holder < 0) & (lowest == index), SPEAKING)

    distracted = actions == DISTRACTED
    rule(distracted & (holder_action == STRONGLY_ADDRESSING), LISTENING)
    if params.scenario == "dynamic":
        other_group_exists = (
            (world.group_ids[:, None, :] != world.group_ids[:, :, None]) & view.participant[:, None, :]
        ).any(axis=-1)
        rules.alternative(distracted & (view.n_others + 1 >= params.min_group_to_leave) & other_group_exists,
                          MOVING, params.p_move)
    rule(distracted, DISTRACTED)

    may_drift = (actions == LISTENING) & (steps >= params.distraction_onset_steps) & ~holder_addresses_me
    rules.alternative(may_drift, DISTRACTED, params.p_distract)
    rule(np.ones(actions.shape, dtype=bool), LISTENING)
    return rules.probabilities(params.n_actions)
