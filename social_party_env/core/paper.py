"""The ``"paper"`` rule set: the authors' public simulator, rule for rule (the default).

The paper (Section 5) states its rules in words; the authors' code (github
``navysanghvi/MGpi``: ``sim_interact.py`` static, ``sim_interact_dyn.py`` dynamic) states
them precisely, and this module follows it, written as a world (:func:`initial`,
:func:`transition`: what follows from any joint action) and a stateless expert
(:func:`action_probs`: what the rules would do next). Where the two scenarios differ,
the rule says so. Departures, each small and measured, are listed in
``docs/fidelity.md``.

**The world.**

- A person alone converses with an **invisible partner** (a slot after all people,
  ``visible`` False, standing within ``look_ahead_m`` of them): it speaks, listens and is
  addressed like anyone, and nothing outside the core sees it.
- **Addressing** picks the next speaker uniformly among the other participants of the
  group (a pending one is kept); it starts the addressee's wait (``waiting_since``) with a
  drawn ``response_delay`` ``max(ceil(N(4, 0.1)), 1)``; the addresser looks at the
  addressee and the addressee at the addresser.
- A **hand-over** (a responder starts speaking) ends the group's address links, releases
  any other waiting addressee, records the change of speaker (``floor_changed_at``) and
  resets where the group looks: static, back along the layout's gazes with probability
  ``p_keep_home_gaze`` (0.5), else along one shared random direction; dynamic, everyone's
  look-at point moves by one shared offset, uniform in ``+-look_offset_m``, with
  probability ``p_look_offset`` (0.9).
- A speaking stretch draws its length ``max(ceil(N(10, 0.1)), 1)`` when a turn starts
  (dynamic: also when the speaker resumes after addressing).
- **Walking** (dynamic): a new mover picks another group uniformly and looks at its
  centre; each step it moves ``walk_speed`` toward the centre, pushed away from every
  person within ``personal_space``; within ``join_distance_m`` of the centre it joins, and
  is **welcomed**: it waits its drawn response delay from the next step, then responds.
- Gazes turn toward each agent's look-at point by ``shift`` (0.5 static, 0.2 dynamic).

**The expert**, for each agent, first match wins:

1. **Mover** (MOVING): keeps MOVING while walking; LISTENS once it has joined.
2. **Responder** (RESPONDING): SPEAKS (responding lasts one step; a new turn).
3. **Talker during a hand-over** (someone else in its group RESPONDS): LISTENS.
4. **Speaker** (the group's floor holder, SPEAKING): SPEAKS until the stretch reaches its
   drawn length, then STRONGLY ADDRESSES if a member is DISTRACTED, else WEAKLY ADDRESSES.
5. **Addresser**: addressing lasts one step; then it SPEAKS again while the addressee
   waits.
6. **Other talkers** (several in one group, possible under other policies): LISTEN. The
   floor stays with the talker longest in its current action, time counted up to
   ``observable_steps``; talkers tied there each keep it (rules 4-5) with probability
   1/(number tied), else LISTEN. This project's completion: the authors' code lets
   several talkers each run their own turn; v0.1 gave ties to the lowest slot, which no
   agent observes. The expert meets a tie only in the dynamic scenario, when a welcomed
   newcomer and an addressee respond in the same step.
7. **Addressee whose wait is over** (listening or distracted): RESPONDS -- within
   ``observable_steps`` (15) steps of being addressed; later (never under these rules,
   whose waits are 4-5 steps; possible under other policies) the address has lapsed and
   the rules below apply.
8. **Nobody talks** in the group (never under these rules; possible under other
   policies): whoever has been in its current action longest takes the floor, time
   counted up to ``observable_steps``, ties broken at random. This project's completion
   of the rules, like the lapse of rule 7: they depend only on what an agent observes in
   an H = 15 window of its own and its neighbours' history, so a decentralised policy can
   follow them.
9. **Distracted member**: stays DISTRACTED until it is addressed (rule 7). Dynamic: a
   visible member of a group of at least ``min_group_to_leave`` participants that nobody
   else is leaving, not waiting, with another group in the room, starts MOVING with
   probability ``p_move``.
10. **Listener**: becomes DISTRACTED with probability ``p_distract`` once, static, the
    speaker's current stretch of speaking is longer than ``distraction_onset_steps``;
    dynamic, ``distraction_onset_steps`` steps have passed since the group's last change
    of speaker (a waiting addressee stays attentive there). Otherwise LISTENS.
"""

from __future__ import annotations

import numpy as np

from social_party_env.core.params import WorldParams
from social_party_env.core.state import (
    DISTRACTED,
    IS_ADDRESSING,
    IS_TALKING,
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
    draw_whole_steps,
    member_centres,
    one_or_batch,
    one_per_group,
    pick_target_groups,
    transition_one_or_batch,
    turn_gazes,
    unit,
)
from social_party_env.layouts.layout import Layout

# --- the world ------------------------------------------------------------------------------


def initial(layout: Layout, params: WorldParams, rng: np.random.Generator) -> World:
    """World at step 0: the layout's people and an invisible partner for each person alone;
    one speaker per group, drawn uniformly; everyone else LISTENS."""
    positions, gazes, groups, visible = _with_invisible_partners(layout, params, rng)
    n = groups.size
    speaker = one_per_group(groups, rng)
    steps = np.ones(n, dtype=np.int64)
    if params.scenario == "static":  # the authors' static speaker starts 0 .. speak/2 - 1 steps in
        steps[speaker] += rng.integers(0, max(1, int(params.speak_steps // 2)), size=int(speaker.sum()))
    return World(
        positions=positions,
        gazes=gazes,
        actions=np.where(speaker, SPEAKING, LISTENING).astype(np.int64),
        group_ids=groups,
        steps_in_action=steps,
        turn_length=draw_whole_steps(params.speak_steps, params.duration_noise, rng, n),
        response_delay=draw_whole_steps(params.response_delay_steps, params.duration_noise, rng, n),
        respond_length=np.ones(n, dtype=np.int64),
        partner=np.full(n, -1, dtype=np.int64),
        distraction_targets=positions + params.look_ahead_m * gazes,
        move_targets=np.full(n, -1, dtype=np.int64),
        newcomer=np.zeros(n, dtype=bool),
        t=0,
        visible=visible,
        home_gazes=gazes.copy(),
    )


def _with_invisible_partners(layout: Layout, params: WorldParams, rng: np.random.Generator):
    groups = layout.group_ids.astype(np.int64)
    alone = np.flatnonzero(np.bincount(groups)[groups] == 1)
    gazes = layout.gazes
    # the authors' partner stands a random fraction of a unit away, its gaze perturbed by up to a unit
    partner_positions = layout.positions[alone] + params.look_ahead_m * rng.random((alone.size, 2))
    partner_gazes = unit(gazes[alone] + rng.random((alone.size, 2)), gazes[alone])
    return (
        np.concatenate([layout.positions, partner_positions]),
        np.concatenate([gazes, partner_gazes]),
        np.concatenate([groups, groups[alone]]),
        np.arange(layout.n_agents + alone.size) < layout.n_agents,
    )


def transition(world: World, actions: np.ndarray, params: WorldParams, rng) -> World:
    """Apply a joint action (one valid action index per slot) and advance one step: one
    party (``rng`` a generator) or a batch (``(B, n)`` actions, one generator per party)."""
    return transition_one_or_batch(_transition, world, actions, params, rng)


def _transition(world: World, actions: np.ndarray, params: WorldParams, rng: PartyRandom) -> World:
    """:func:`transition` of a batch of parties."""
    new = np.asarray(actions, dtype=np.int64)
    started, steps = advance_steps(world, new)
    t = world.t + 1
    memory = {
        "turn_length": world.turn_length.copy(),
        "response_delay": world.response_delay.copy(),
        "partner": world.partner.copy(),
        "waiting_since": world.waiting_since.copy(),
        "floor_changed_at": world.floor_changed_at.copy(),
        "distraction_targets": world.distraction_targets.copy(),
    }
    _draw_stretches(world, new, started, params, rng, memory)
    _start_addressing(world, new, t, params, rng, memory)
    _hand_over(world, new, t, params, rng, memory)
    positions, group_ids, move_targets = _walk(world, new, started, t, params, rng, memory)
    _drop_broken_links(group_ids, new, memory)
    return World(
        positions=positions,
        gazes=turn_gazes(world.gazes, positions, memory["distraction_targets"], params.shift),
        actions=new,
        group_ids=group_ids,
        steps_in_action=steps,
        respond_length=world.respond_length,
        move_targets=move_targets,
        newcomer=world.newcomer,
        t=t,
        visible=world.visible,
        home_gazes=world.home_gazes,
        in_party=world.in_party,
        **memory,
    )


def _draw_stretches(world, new, started, params, rng, memory) -> None:
    # static: one length per turn (the speaker resumes its count after addressing);
    # dynamic: a fresh length for every stretch of speaking
    starts = started & (new == SPEAKING)
    if params.scenario == "static":
        starts &= ~IS_ADDRESSING[world.actions]
    if starts.any():
        rows = np.nonzero(starts)
        memory["turn_length"][rows] = draw_whole_steps(params.speak_steps, params.duration_noise, rng.rows(rows[0]), rows[0].size)


def _start_addressing(world, new, t, params, rng, memory) -> None:
    parties, rows = np.nonzero(IS_ADDRESSING[new] & ~IS_ADDRESSING[world.actions])
    if rows.size == 0:
        return
    others = world.view.others[parties, rows]
    pending = memory["partner"][parties, rows]
    keep = (pending >= 0) & np.take_along_axis(others, np.maximum(pending, 0)[:, None], axis=1)[:, 0]
    chosen = np.where(keep, pending, choose_among(others, rng.rows(parties)))
    found = chosen >= 0
    parties, rows, chosen = parties[found], rows[found], chosen[found]
    memory["partner"][parties, rows], memory["partner"][parties, chosen] = chosen, rows
    memory["waiting_since"][parties, chosen] = t[parties]
    memory["response_delay"][parties, chosen] = draw_whole_steps(
        params.response_delay_steps, params.duration_noise, rng.rows(parties), chosen.size)
    look = memory["distraction_targets"]
    look[parties, rows], look[parties, chosen] = world.positions[parties, chosen], world.positions[parties, rows]


def _hand_over(world, new, t, params, rng, memory) -> None:
    parties, rows = np.nonzero((world.actions == RESPONDING) & (new == SPEAKING))
    look, partner, waiting = memory["distraction_targets"], memory["partner"], memory["waiting_since"]
    for b, row in zip(parties.tolist(), rows.tolist()):  # one per group at most, under the rules
        group = world.view.same_group[b, row]
        waiting[b, group & (partner[b] >= 0)] = -1  # other addressees are released; newcomers keep waiting
        waiting[b, row] = -1
        partner[b, group] = -1
        memory["floor_changed_at"][b, group] = t[b]
        generator = rng.party(b)
        if params.scenario == "static":
            if generator.random() < params.p_keep_home_gaze:
                look[b, group] = world.positions[b, group] + params.look_ahead_m * world.home_gazes[b, group]
            else:
                look[b, group] = world.positions[b, group] + params.look_ahead_m * generator.uniform(-1.0, 1.0, 2)
        elif generator.random() < params.p_look_offset:
            look[b, group] += generator.uniform(-params.look_offset_m, params.look_offset_m, 2)


def _walk(world, new, started, t, params, rng, memory):
    positions, group_ids = world.positions.copy(), world.group_ids.copy()
    move_targets = np.where(new == MOVING, world.move_targets, -1)
    starting = started & (new == MOVING)
    if starting.any():
        rows = np.nonzero(starting)
        move_targets[rows] = pick_target_groups(world, rows, rng.rows(rows[0]))
    parties, rows = np.nonzero(move_targets >= 0)
    if rows.size == 0:
        return positions, group_ids, move_targets
    members = (group_ids[parties] == move_targets[parties, rows][:, None]) & (new[parties] != MOVING)
    count = members.sum(axis=1)
    gone = count == 0
    move_targets[parties[gone], rows[gone]] = -1  # the target group is gone: stop walking
    parties, rows, members, count = parties[~gone], rows[~gone], members[~gone], count[~gone]
    slots = world.in_party.sum(axis=-1)
    centre = member_centres(members, positions, parties, slots) / count[:, None]
    fresh = starting[parties, rows]
    memory["distraction_targets"][parties[fresh], rows[fresh]] = centre[fresh]  # a new mover looks at its target
    to_centre = centre - positions[parties, rows]
    arrived = np.linalg.norm(to_centre, axis=1) <= params.join_distance_m
    walkers = ~arrived
    offsets = positions[parties, rows][:, None, :] - positions[parties]
    near = (np.linalg.norm(offsets, axis=2) < params.personal_space) & world.visible[parties]
    near[np.arange(rows.size), rows] = False
    push = (near[:, :, None] * unit(offsets, np.zeros_like(offsets))).sum(axis=1)
    heading = unit(unit(to_centre, np.zeros_like(to_centre)) + push, np.zeros_like(to_centre))
    positions[parties[walkers], rows[walkers]] += params.walk_speed * heading[walkers]
    _join(world, (parties[arrived], rows[arrived]), members[arrived], move_targets, group_ids, t, params, rng, memory)
    return positions, group_ids, move_targets


def _join(world, joined, members, move_targets, group_ids, t, params, rng, memory) -> None:
    parties, rows = joined
    if rows.size == 0:
        return
    group_ids[joined] = move_targets[joined]
    move_targets[joined] = -1
    # welcomed: the newcomer waits its response delay from the next step, looking at the speaker
    memory["waiting_since"][joined] = t[parties] + 1
    memory["response_delay"][joined] = draw_whole_steps(
        params.response_delay_steps, params.duration_noise, rng.rows(parties), rows.size)
    memory["partner"][joined] = -1
    speaker = world.view.holder[parties, members.argmax(axis=1)]
    has_speaker = speaker >= 0
    memory["distraction_targets"][parties[has_speaker], rows[has_speaker]] = world.positions[
        parties[has_speaker], speaker[has_speaker]]


def _drop_broken_links(group_ids, new, memory) -> None:
    partner = memory["partner"]
    parties, linked = np.nonzero(partner >= 0)
    other = partner[parties, linked]
    broken = ((group_ids[parties, other] != group_ids[parties, linked]) | (new[parties, other] == MOVING)
              | (new[parties, linked] == MOVING))
    partner[parties[broken], linked[broken]] = -1


# --- the expert -----------------------------------------------------------------------------


def action_probs(world: World, params: WorldParams) -> np.ndarray:
    """``(n, n_actions)`` probability of each next action under the paper's rules
    (``(B, n, n_actions)`` for a batch of parties)."""
    return one_or_batch(_action_probs, world, params)


def _action_probs(world: World, params: WorldParams) -> np.ndarray:
    rules = FirstMatch(world.actions.shape)
    view, actions, steps = world.view, world.actions, world.steps_in_action
    now = world.t[:, None]
    dynamic = params.scenario == "dynamic"
    moving = actions == MOVING
    rules.deterministic(moving & (world.move_targets >= 0), MOVING)
    rules.deterministic(moving, LISTENING)
    responding = actions == RESPONDING
    rules.deterministic(responding, SPEAKING)
    talking = IS_TALKING[actions]
    rules.deterministic(talking & (view.others & responding[:, None, :]).any(axis=-1), LISTENING)
    holder = view.holder
    keeps, shares, p_share = floor_claims(world, params.observable_steps)
    others_distracted = (view.others & (actions == DISTRACTED)[:, None, :]).any(axis=-1)
    speaking = actions == SPEAKING
    turn_over = speaking & (steps >= world.turn_length)
    rules.deterministic(keeps & turn_over, np.where(others_distracted, STRONGLY_ADDRESSING, WEAKLY_ADDRESSING))
    rules.deterministic(keeps & (speaking | IS_ADDRESSING[actions]), SPEAKING)
    # several talkers tied for the floor (possible only under other policies): each keeps it w.p. 1/tied
    rules.alternative(shares & turn_over & others_distracted, STRONGLY_ADDRESSING, p_share)
    rules.alternative(shares & turn_over & ~others_distracted, WEAKLY_ADDRESSING, p_share)
    rules.alternative(shares & (speaking | IS_ADDRESSING[actions]), SPEAKING, p_share)
    rules.deterministic(talking, LISTENING)
    waiting = (world.waiting_since >= 0) & view.participant
    waited = now + 1 - world.waiting_since
    rules.deterministic(waiting & (waited >= world.response_delay) & (waited <= params.observable_steps), RESPONDING)
    _nobody_talks(world, rules, params.observable_steps)
    distracted = actions == DISTRACTED
    if dynamic:
        rules.alternative(_may_leave(world, params) & distracted & ~waiting, MOVING, params.p_move)
    rules.deterministic(distracted, DISTRACTED)
    if dynamic:
        onset = ~waiting & (now + 1 - world.floor_changed_at >= params.distraction_onset_steps)
    else:
        holder_safe = np.maximum(holder, 0)
        onset = ((holder >= 0) & (np.take_along_axis(actions, holder_safe, axis=-1) == SPEAKING)
                 & (np.take_along_axis(steps, holder_safe, axis=-1) > params.distraction_onset_steps))
    rules.alternative(onset & (actions == LISTENING), DISTRACTED, params.p_distract)
    rules.deterministic(np.ones(actions.shape, dtype=bool), LISTENING)
    return rules.probabilities(params.n_actions)


def floor_claims(world: World, observable_steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Who keeps the floor among a group's talkers (rules 4-6): the talker longest in its
    current action, time counted up to ``observable_steps``; ``(keeps, shares, p_share)``:
    the sole longest, the longest tied with others, and 1 / (number tied) for those.

    Under these rules a group has one talker (and a responder during a hand-over, which
    rules 2-3 decide first), who keeps the floor; several talkers arise under other
    policies, or for a step after a newcomer and an addressee respond together (dynamic),
    and then nothing beyond what every member observes in its window decides."""
    view, steps = world.view, np.minimum(world.steps_in_action, observable_steps)
    talker = IS_TALKING[world.actions] & view.participant
    talkers = view.same_group & talker[..., None, :]
    longest = np.where(talkers, steps[..., None, :], 0).max(axis=-1)
    claims = talker & (steps == longest)
    tied = (talkers & (steps[..., None, :] == longest[..., None])).sum(axis=-1)
    return claims & (tied == 1), claims & (tied > 1), 1.0 / np.maximum(tied, 1)


def _nobody_talks(world: World, rules: FirstMatch, observable_steps: int) -> None:
    view, steps = world.view, np.minimum(world.steps_in_action, observable_steps)
    silent = (view.holder < 0) & view.participant & (view.n_others > 0)
    longest = np.where(view.same_group, steps[:, None, :], -1).max(axis=-1)
    candidate = silent & (steps == longest)
    tied = (view.same_group & (steps[:, None, :] == longest[:, :, None])).sum(axis=-1)
    rules.alternative(candidate & (tied > 1), SPEAKING, 1.0 / np.maximum(tied, 1))
    rules.deterministic(candidate & (tied == 1), SPEAKING)
    rules.deterministic(candidate, np.where(world.actions == DISTRACTED, DISTRACTED, LISTENING))


def _may_leave(world: World, params: WorldParams) -> np.ndarray:
    view, groups = world.view, world.group_ids
    same_id = groups[:, None, :] == groups[:, :, None]
    someone_leaving = (same_id & (world.actions == MOVING)[:, None, :]).any(axis=-1)
    other_group = (~same_id & view.participant[:, None, :]).any(axis=-1)
    big_enough = view.n_others + 1 >= params.min_group_to_leave
    return world.visible & big_enough & ~someone_leaving & other_group
