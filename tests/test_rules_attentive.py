"""The ``"attentive"`` rule set, rule by rule, on worlds built by hand: each expert rule of
``social_party_env/core/attentive.py``'s docstring, then each mechanism of its world (the
start, the bookkeeping of a step, addressing, responding, distraction, walking and joining,
where people look). Exact probabilities and next states; the episode statistics of these
rules are in ``test_rules.py``.

Where the world draws at random, the test either pins the generator stream (``transition``
draws in a documented order: turns, addressees, responses, distraction, moves) or checks
the set of outcomes over a fixed list of seeds.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hand_worlds import hand_world

from social_party_env import Action, Layout, WorldParams
from social_party_env.core import attentive
from social_party_env.core.state import World

SP, LI, DI, SA, WA, RE, MO = (int(a) for a in Action)
STATIC = WorldParams(scenario="static", rules="attentive")
DYNAMIC = WorldParams(scenario="dynamic", rules="attentive")
# durations drawn with a wide spread: two draws of one step are then all but surely different
WIDE = dict(duration_noise=1.0, speak_steps=1000.0, response_delay_steps=1000.0, respond_steps=1000.0)


def probs(world: World, params: WorldParams = STATIC) -> np.ndarray:
    result = attentive.action_probs(world, params)
    np.testing.assert_allclose(result.sum(axis=1), 1.0)
    return result


def step(world: World, actions, params: WorldParams = STATIC, seed: int = 0) -> World:
    return attentive.transition(world, np.asarray(actions), params, np.random.default_rng(seed))


# --- the expert, rule by rule (the module docstring's numbering) ----------------------------


def test_rule_1_a_mover_walks_to_its_target_group_then_is_distracted() -> None:
    walking = hand_world([MO, SP, LI, LI], groups=[1, 0, 0, 0], move_targets=[0, -1, -1, -1])
    assert probs(walking, DYNAMIC)[0, MO] == 1.0  # group 0 is a target like any other
    # arrived (its group is now the target's, no target left): a mover is nobody's group
    # member (group_view leaves movers out), so it always counts as alone on arrival and
    # becomes DISTRACTED; a newcomer is then addressed first (test_addressing_welcomes_...)
    arrived = hand_world([MO, SP, LI, LI], groups=[0, 0, 0, 0])
    np.testing.assert_array_equal(probs(arrived, DYNAMIC)[0], [0, 0, 1, 0, 0, 0, 0])
    gone = hand_world([MO, SP, LI], groups=[2, 0, 0])  # its target group walked away
    assert probs(gone, DYNAMIC)[0, DI] == 1.0


def test_rule_2_a_person_alone_is_distracted_and_does_not_walk_off() -> None:
    lone_talker = hand_world([SP, LI, LI, SP], groups=[0, 0, 0, 1])
    assert probs(lone_talker)[3, DI] == 1.0
    lone_listener = hand_world([SP, LI, LI], groups=[0, 0, 1], steps_in_action=[3, 3, 30])
    assert probs(lone_listener)[2, DI] == 1.0
    lone_distracted = hand_world([SP, LI, LI, DI], groups=[0, 0, 0, 1])
    assert probs(lone_distracted, DYNAMIC)[3, DI] == 1.0  # another group exists, yet it stays


def test_rule_3_the_holder_speaks_its_turn_then_addresses_strongly_only_if_a_member_is_away() -> None:
    speaking = hand_world([SP, LI, LI, DI], groups=[0, 0, 0, 1], steps_in_action=[9, 3, 3, 3])
    assert probs(speaking)[0, SP] == 1.0
    # the only distracted person is in another group: weakly
    done = hand_world([SP, LI, LI, DI], groups=[0, 0, 0, 1], steps_in_action=[10, 3, 3, 3])
    assert probs(done)[0, WA] == 1.0
    member_away = hand_world([SP, LI, DI, LI], groups=[0, 0, 0, 1], steps_in_action=[10, 3, 3, 3])
    assert probs(member_away)[0, SA] == 1.0


@pytest.mark.parametrize("address", [SA, WA])
def test_rule_3_addressing_lasts_the_drawn_delay_then_the_holder_listens(address: int) -> None:
    # the holder (slot 1) addresses slot 0: slot 0 as a partner is no "none" (-1)
    during = hand_world([LI, address, LI], steps_in_action=[9, 3, 9], partner=[-1, 0, -1], response_delay=[9, 4, 9])
    p = probs(during)
    assert p[1, address] == 1.0
    assert p[0, LI] == 1.0  # the addressee waits, attentive however long it has listened
    np.testing.assert_allclose(p[2, [LI, DI]], [1 - STATIC.p_distract, STATIC.p_distract])
    over = hand_world([LI, address, LI], steps_in_action=[9, 4, 9], partner=[-1, 0, -1], response_delay=[9, 4, 9])
    p = probs(over)
    assert p[1, LI] == 1.0 and p[0, RE] == 1.0


def test_rule_3_a_holder_without_its_addressee_resumes_speaking() -> None:
    left = hand_world([LI, WA, LI, MO], partner=[-1, 3, -1, -1], move_targets=[-1, -1, -1, 1])
    assert probs(left, DYNAMIC)[1, SP] == 1.0  # the addressee walks off
    nobody = hand_world([LI, WA, LI], partner=[-1, -1, -1])  # nobody was there to address
    assert probs(nobody)[1, SP] == 1.0


def test_rule_3_the_responder_responds_its_drawn_time_then_speaks() -> None:
    responding = hand_world([RE, LI, LI], steps_in_action=[1, 3, 3], partner=[1, -1, -1], respond_length=[2, 9, 9])
    assert probs(responding)[0, RE] == 1.0
    done = hand_world([RE, LI, LI], steps_in_action=[2, 3, 3], partner=[1, -1, -1], respond_length=[2, 9, 9])
    assert probs(done)[0, SP] == 1.0


def test_rule_4_talkers_that_do_not_hold_the_floor_listen() -> None:
    two_speakers = hand_world([SP, SP, LI], steps_in_action=[5, 2, 3])
    p = probs(two_speakers)
    assert p[0, SP] == 1.0 and p[1, LI] == 1.0  # the longest talker holds the floor
    tie = hand_world([LI, SP, SP], steps_in_action=[3, 4, 4])
    assert probs(tie)[1, SP] == 1.0 and probs(tie)[2, LI] == 1.0  # ties: the lowest slot
    two_responders = hand_world([RE, RE, LI], steps_in_action=[1, 2, 3], respond_length=[2, 2, 2])
    p = probs(two_responders)
    assert p[1, SP] == 1.0 and p[0, LI] == 1.0


def test_rule_5_the_addressee_responds_when_the_delay_is_over() -> None:
    # the holder in slot 0 addresses slot 1; slot 2 listens
    for waiting in (LI, DI):
        before = hand_world([WA, waiting, LI], steps_in_action=[3, 9, 9], partner=[1, -1, -1], response_delay=[4, 9, 9])
        p = probs(before)
        assert p[1, waiting] == 1.0  # no drift while addressed; a distracted one is not drawn back by WA
        np.testing.assert_allclose(p[2, DI], STATIC.p_distract)
        due = hand_world([WA, waiting, LI], steps_in_action=[4, 9, 9], partner=[1, -1, -1], response_delay=[4, 9, 9])
        p = probs(due)
        assert p[1, RE] == 1.0 and p[0, LI] == 1.0


def test_rule_6_nobody_talks_the_lowest_slot_takes_the_floor() -> None:
    silent = hand_world([LI, LI, DI], steps_in_action=[9, 9, 9])
    p = probs(silent)
    assert p[0, SP] == 1.0  # taking the floor is certain, however long it listened
    np.testing.assert_allclose(p[1, [LI, DI]], [1 - STATIC.p_distract, STATIC.p_distract])
    assert p[2, DI] == 1.0
    second_group = hand_world([SP, LI, LI, LI], groups=[0, 0, 1, 1])
    p = probs(second_group)
    assert p[2, SP] == 1.0 and p[3, LI] == 1.0


def test_rule_7_a_distracted_member_comes_back_when_strongly_addressed() -> None:
    strongly = hand_world([SA, DI, LI], partner=[2, -1, -1])
    assert probs(strongly)[1, LI] == 1.0  # even when another member is the addressee
    weakly = hand_world([WA, DI, LI], partner=[2, -1, -1])
    assert probs(weakly)[1, DI] == 1.0


def test_rule_7_dynamic_who_may_walk_away() -> None:
    positions = [[0, 0], [1, 0], [0.5, 1], [6, 0], [7, 0]]
    three = hand_world([SP, LI, DI, SP, LI], groups=[0, 0, 0, 1, 1], positions=positions)
    p = probs(three, DYNAMIC)
    np.testing.assert_allclose(p[2, [DI, MO]], [1 - DYNAMIC.p_move, DYNAMIC.p_move])  # a group of exactly 3
    assert p[1, LI] == 1.0  # a listener before its onset does not walk
    assert probs(three, STATIC)[2, DI] == 1.0  # static: nobody walks
    called_back = hand_world([SA, LI, DI, SP, LI], groups=[0, 0, 0, 1, 1], positions=positions, partner=[1, -1, -1, -1, -1])
    assert probs(called_back, DYNAMIC)[2, LI] == 1.0
    pair = hand_world([SP, DI, SP, LI], groups=[0, 0, 1, 1], positions=positions[:2] + positions[3:])
    assert probs(pair, DYNAMIC)[1, DI] == 1.0
    # the only person of another group is walking (no participant there): nowhere to go
    no_other_group = hand_world([SP, LI, DI, MO], groups=[0, 0, 0, 1], positions=positions[:4], move_targets=[-1, -1, -1, 0])
    assert probs(no_other_group, DYNAMIC)[2, DI] == 1.0


def test_rule_8_a_listener_may_drift_from_its_onset_on_except_the_addressee() -> None:
    onset = STATIC.distraction_onset_steps
    listening = hand_world([SP, LI, LI], steps_in_action=[3, onset - 1, onset])
    p = probs(listening)
    assert p[1, LI] == 1.0
    np.testing.assert_allclose(p[2, [LI, DI]], [1 - STATIC.p_distract, STATIC.p_distract])
    # a responding holder's partner (its former addresser) is no addressee: it may drift
    answered = hand_world([RE, LI, LI], steps_in_action=[1, 9, 9], partner=[1, -1, -1], respond_length=[2, 9, 9])
    np.testing.assert_allclose(probs(answered)[1:, DI], STATIC.p_distract)


# --- the world: the start -------------------------------------------------------------------


def test_initial_world_one_speaker_per_group_part_way_into_its_turn() -> None:
    layout = Layout([[0, 0], [1, 0], [0.5, 1], [6, 0], [7, 0], [12, 12]], [0.3, 2.0, -1.2, 0.7, 2.5, 1.0],
                    [0, 0, 0, 1, 1, 2])
    onset = STATIC.distraction_onset_steps
    speaker_steps, speaker_left, other_steps, speakers, other_steps_vary = [], [], [], set(), False
    for seed in range(60):
        world = attentive.initial(layout, STATIC, np.random.default_rng(seed))
        for group in (0, 1):
            members = np.flatnonzero(world.group_ids == group)
            assert (world.actions[members] == SP).sum() == 1
            assert set(world.actions[members]) == {SP, LI}
        assert world.actions[5] == DI  # alone
        speaker = world.actions == SP
        speakers |= set(np.flatnonzero(speaker))
        assert (world.steps_in_action[speaker] >= 1).all()
        assert (world.steps_in_action[speaker] <= world.turn_length[speaker]).all()
        speaker_steps += list(world.steps_in_action[speaker])
        speaker_left += list(world.turn_length[speaker] - world.steps_in_action[speaker])
        others = world.steps_in_action[~speaker]
        assert ((others >= 1) & (others <= onset)).all()
        other_steps += list(others)
        other_steps_vary |= len(set(others)) > 1
        for name in ("actions", "group_ids", "steps_in_action", "partner", "move_targets"):
            assert getattr(world, name).dtype == np.int64, name
        np.testing.assert_array_equal(world.group_ids, layout.group_ids)
        assert (world.partner == -1).all() and (world.move_targets == -1).all()
        assert not world.newcomer.any() and world.t == 0
        np.testing.assert_allclose(world.gazes, layout.gazes)
        np.testing.assert_allclose(world.distraction_targets, layout.positions + 2.0 * layout.gazes)
        assert set(world.turn_length) <= set(range(7, 14)) and len(set(world.turn_length)) > 1
        assert set(world.response_delay) <= {3, 4, 5} and set(world.respond_length) <= {1, 2, 3}
    assert speakers == {0, 1, 2, 3, 4}  # drawn, not fixed
    assert 1 in speaker_steps and 0 in speaker_left  # from the turn's first step to its last
    assert max(speaker_steps) > onset
    assert set(other_steps) == set(range(1, onset + 1)) and other_steps_vary


# --- the world: one step's bookkeeping -------------------------------------------------------


def test_a_step_redraws_the_turn_of_new_speakers_only_and_welcomes_newcomers_who_speak() -> None:
    world = hand_world([SP, LI, LI, LI, RE], groups=[0, 0, 0, 1, 1], steps_in_action=[4, 3, 3, 3, 2],
                       turn_length=[3] * 5, newcomer=[False, False, True, False, True])
    after = step(world, np.array([SP, LI, LI, LI, SP], dtype=np.int32))
    assert after.actions.dtype == np.int64 and after.t == 11
    np.testing.assert_array_equal(after.actions, [SP, LI, LI, LI, SP])
    np.testing.assert_array_equal(after.steps_in_action, [5, 4, 4, 4, 1])
    np.testing.assert_array_equal(after.turn_length[:4], [3, 3, 3, 3])  # the speaking turn goes on
    assert 8 <= after.turn_length[4] <= 12  # round(10 (1 + 0.1 z))
    np.testing.assert_array_equal(after.newcomer, [False, False, True, False, False])
    assert (after.move_targets == -1).all() and (after.partner == -1).all()
    wide = replace(STATIC, **WIDE)
    two_turns = hand_world([RE, LI, RE, LI], groups=[0, 0, 1, 1], respond_length=[1] * 4)
    after = step(two_turns, [SP, LI, SP, LI], wide)
    assert after.turn_length[0] != after.turn_length[2]  # one draw each


# --- the world: addressing -------------------------------------------------------------------


def test_addressing_strongly_picks_the_distracted_member_weakly_anyone_of_the_group() -> None:
    # group 0: the holder, two listeners, one distracted member; group 1: a distracted person and a listener
    world = hand_world([SP, LI, LI, DI, DI, LI], groups=[0, 0, 0, 0, 1, 1], steps_in_action=[10, 3, 3, 3, 3, 3],
                       response_delay=[9] * 6)
    weak = []
    for seed in range(300):
        strong = step(world, [SA, LI, LI, DI, DI, LI], seed=seed)
        assert strong.partner[0] == 3
        after = step(world, [WA, LI, LI, DI, DI, LI], seed=seed)
        weak.append(int(after.partner[0]))
        assert 2 <= after.response_delay[0] <= 6  # round(4 (1 + 0.1 z)): how long it addresses
        np.testing.assert_array_equal(after.response_delay[1:], 9)
        np.testing.assert_array_equal(after.partner[1:], -1)
    counts = np.bincount(weak, minlength=6)
    assert counts[[0, 4, 5]].sum() == 0 and counts[1:4].min() > 70  # uniform within the group


def test_addressing_welcomes_a_newcomer_of_the_group_first() -> None:
    world = hand_world([SP, LI, LI, DI, LI, SP], groups=[0, 0, 0, 0, 1, 1], steps_in_action=[10, 3, 3, 3, 3, 3],
                       newcomer=[False, False, True, False, True, False])
    for address in (SA, WA):
        for seed in range(20):
            after = step(world, [address, LI, LI, DI, LI, SP], seed=seed)
            assert after.partner[0] == 2  # before the distracted member; never group 1's newcomer
            np.testing.assert_array_equal(after.newcomer, [False, False, False, False, True, False])
    slot_zero = hand_world([LI, SP, LI], steps_in_action=[3, 10, 3], newcomer=[True, False, False])
    after = step(slot_zero, [LI, WA, LI])
    assert after.partner[1] == 0 and not after.newcomer.any()


def test_two_groups_addressing_at_once_each_pick_in_their_own_group() -> None:
    wide = replace(STATIC, **WIDE)
    # strongly, with a distracted member in group 0 only
    world = hand_world([SP, LI, DI, SP, LI, LI], groups=[0, 0, 0, 1, 1, 1], steps_in_action=[10, 3, 3, 10, 3, 3])
    for seed in range(20):
        after = step(world, [SA, LI, DI, SA, LI, LI], seed=seed)
        assert after.partner[0] == 2 and after.partner[3] in (4, 5)
    after = step(world, [SA, LI, DI, SA, LI, LI], wide)
    assert after.response_delay[0] != after.response_delay[3]  # one draw each
    # weakly, with a newcomer in group 1 only
    world = replace(world, newcomer=np.array([False, False, False, False, False, True]))
    for seed in range(20):
        after = step(world, [WA, LI, DI, WA, LI, LI], seed=seed)
        assert after.partner[0] in (1, 2) and after.partner[3] == 5


# --- the world: responding -------------------------------------------------------------------


def test_the_responder_answers_its_addresser_in_its_group_and_draws_its_time() -> None:
    # slot 0 (group 1) still addresses slot 2, which has since joined group 0, where the
    # holder (slot 1) addresses it; slot 7 (group 2) responds without being addressed
    groups = [1, 0, 0, 0, 0, 1, 2, 2]
    world = hand_world([WA, WA, LI, LI, LI, LI, LI, LI], groups=groups, steps_in_action=[3, 4, 3, 3, 3, 3, 3, 3],
                       partner=[2, 2, -1, -1, -1, -1, -1, -1], respond_length=[9] * 8)
    joint = [WA, LI, RE, LI, LI, LI, LI, RE]
    after = step(world, joint)
    np.testing.assert_array_equal(after.partner, [2, -1, 1, -1, -1, -1, -1, -1])
    assert after.respond_length[2] == 2 and after.respond_length[7] == 2  # round(2 (1 + 0.1 z))
    np.testing.assert_array_equal(after.respond_length[[0, 1, 3, 4, 5, 6]], 9)
    again = step(after, joint)  # responding goes on: the link stays
    assert again.partner[2] == 1 and again.respond_length[2] == 2
    wide = step(world, joint, replace(STATIC, **WIDE))
    assert wide.respond_length[2] != wide.respond_length[7]  # one draw each


# --- the world: distraction ------------------------------------------------------------------


def test_a_new_distraction_point_lies_2_m_away_within_90_degrees_of_away_from_the_group() -> None:
    positions = [[0, 0], [1, 0], [0, 1], [1, 1], [0.5, -1]]
    world = hand_world([SP, DI, LI, LI, DI], positions=positions)
    for seed in range(5):
        after = step(world, [SP, LI, DI, DI, DI], seed=seed)
        # nothing else is drawn this step: the generator's first draws are the two angles
        spread = np.random.default_rng(seed).uniform(-np.pi / 2, np.pi / 2, 2)
        # away from the centre of the others: (0.625, 0) for slot 2, (0.375, 0) for slot 3
        angles = [math.atan2(1.0, -0.625) + spread[0], math.atan2(1.0, 0.625) + spread[1]]
        expected = [[0 + 2 * math.cos(angles[0]), 1 + 2 * math.sin(angles[0])],
                    [1 + 2 * math.cos(angles[1]), 1 + 2 * math.sin(angles[1])]]
        np.testing.assert_allclose(after.distraction_targets[2:4], expected, atol=1e-12)
        # kept: the speaker's, the one who comes back, the one who stays distracted
        np.testing.assert_array_equal(after.distraction_targets[[0, 1, 4]], world.distraction_targets[[0, 1, 4]])
        alone = step(world, [SP, LI, DI, LI, DI], seed=seed)  # one new distraction only
        angle = math.atan2(1.0, -0.625) + np.random.default_rng(seed).uniform(-np.pi / 2, np.pi / 2)
        np.testing.assert_allclose(alone.distraction_targets[2], [2 * math.cos(angle), 1 + 2 * math.sin(angle)], atol=1e-12)


# --- the world: walking and joining ----------------------------------------------------------


def test_movers_walk_to_the_groups_ring_and_join_on_arrival() -> None:
    # group 0: four members 0.8 m around (2, 1) (spread 0.8 m); two movers come along the
    # direction u = (0.6, 0.8) from the centre, one 0.9 m out (0.1 m from its spot), one 3 m
    # out on the other side; a lone person of group 2 stands far away
    positions = [[2.8, 1.0], [1.2, 1.0], [2.0, 1.8], [2.0, 0.2], [2.54, 1.72], [0.2, -1.4], [9.0, -5.0]]
    gazes = [[1.0, 0.0]] * 7
    world = hand_world([LI, SP, LI, LI, MO, MO, DI], groups=[0, 0, 0, 0, 1, 1, 2], positions=positions,
                       gazes=gazes, move_targets=[-1, -1, -1, -1, 0, 0, -1])
    after = step(world, [LI, SP, LI, LI, MO, MO, DI], DYNAMIC)
    # the near one lands on its spot (2, 1) + 0.8 u and joins
    np.testing.assert_allclose(after.positions[4], [2.48, 1.64], atol=1e-12)
    # the far one walks 0.15 m toward its spot (2, 1) - 0.8 u and walks on
    np.testing.assert_allclose(after.positions[5], [0.29, -1.28], atol=1e-12)
    np.testing.assert_array_equal(after.positions[[0, 1, 2, 3, 6]], world.positions[[0, 1, 2, 3, 6]])
    np.testing.assert_array_equal(after.group_ids, [0, 0, 0, 0, 0, 1, 2])
    np.testing.assert_array_equal(after.move_targets, [-1, -1, -1, -1, -1, 0, -1])
    np.testing.assert_array_equal(after.newcomer, [False, False, False, False, True, False, False])
    # the walker turns toward its spot (direction u) by the dynamic shift 0.2; the one
    # that just joined has no spot left and looks straight ahead
    blend = np.array([0.2 * 0.6 + 0.8, 0.2 * 0.8])
    np.testing.assert_allclose(after.gazes[5], blend / np.hypot(*blend), atol=1e-12)
    np.testing.assert_allclose(after.gazes[4], [1.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("spot", ["lone", "pair"])
def test_a_mover_stands_0_8_m_from_a_lone_person_and_at_least_0_4_m_from_a_pairs_centre(spot: str) -> None:
    # a lone person at the origin (spot at 0.8 m), or a pair 0.5 m apart (spread 0.25: spot at 0.4 m)
    people = [[0.0, 0.0]] if spot == "lone" else [[0.0, 0.25], [0.0, -0.25]]
    distance = 0.8 if spot == "lone" else 0.4
    # 0.1 m from the spot (less than a step), and on it (a pair's members, 0.47 m from it,
    # would push the mover off: personal space 0.5 m)
    for start in (distance + 0.1, distance) if spot == "lone" else (distance + 0.1,):
        positions = people + [[start, 0.0]]
        n = len(positions)
        world = hand_world([LI] * (n - 1) + [MO], groups=[0] * (n - 1) + [1], positions=positions,
                           move_targets=[-1] * (n - 1) + [0])
        after = step(world, [LI] * (n - 1) + [MO], DYNAMIC)
        np.testing.assert_allclose(after.positions[-1], [distance, 0.0], atol=1e-12)
        assert after.group_ids[-1] == 0 and after.move_targets[-1] == -1 and after.newcomer[-1]


def test_a_mover_joins_only_when_closer_than_the_arrival_distance() -> None:
    # exact binary numbers: 1.5 m out, spot at 1 m, steps of 0.25 m, arrival within 0.25 m
    params = replace(DYNAMIC, lone_join_distance_m=1.0, walk_speed_m=0.25, arrive_distance_m=0.25)
    world = hand_world([LI, MO], groups=[0, 1], positions=[[0.0, 0.0], [1.5, 0.0]], move_targets=[-1, 0])
    first = step(world, [LI, MO], params)
    np.testing.assert_array_equal(first.positions[1], [1.25, 0.0])
    assert first.group_ids[1] == 1 and first.move_targets[1] == 0  # exactly 0.25 m away: not yet
    second = step(first, [LI, MO], params)
    np.testing.assert_array_equal(second.positions[1], [1.0, 0.0])
    assert second.group_ids[1] == 0 and second.move_targets[1] == -1


def test_a_mover_is_pushed_away_from_anyone_closer_than_its_personal_space() -> None:
    # walking from (3, 0) to a pair at (0, +-0.3) (its spot: (0.4, 0)), past a listener at (2.9, 0.3)
    positions = [[3.0, 0.0], [0.0, 0.3], [0.0, -0.3], [2.9, 0.3], [3.5, 1.2]]
    world = hand_world([MO, SP, LI, SP, LI], groups=[2, 0, 0, 1, 1], positions=positions, move_targets=[0, -1, -1, -1, -1])
    after = step(world, [MO, SP, LI, SP, LI], DYNAMIC)
    gap = math.sqrt(0.1 ** 2 + 0.3 ** 2)  # offset (0.1, -0.3) from the listener
    push = 0.5 * (0.5 - gap) / gap  # half of (personal space - gap), along the offset
    np.testing.assert_allclose(after.positions[0], [3.0 - 0.15 + push * 0.1, push * -0.3], atol=1e-12)
    assert after.move_targets[0] == 0


def test_a_walk_stops_when_nobody_is_left_in_its_target_group() -> None:
    positions = [[3.0, 0.0], [0.0, 0.3], [0.0, -0.3], [6.0, 0.0], [-4.0, 0.0]]
    # slot 0 walks to group 5 (nobody), slot 3 to group 0, slot 4 to group 3, whose only member walks
    world = hand_world([MO, SP, LI, MO, MO], groups=[1, 0, 0, 3, 4], positions=positions, move_targets=[5, -1, -1, 0, 3])
    after = step(world, [MO, SP, LI, MO, MO], DYNAMIC)
    np.testing.assert_array_equal(after.move_targets, [-1, -1, -1, 0, -1])
    np.testing.assert_array_equal(after.positions[[0, 4]], world.positions[[0, 4]])
    np.testing.assert_allclose(after.positions[3], [6.0 - 0.15, 0.0], atol=1e-12)
    stopped = step(world, [LI, SP, LI, LI, LI], DYNAMIC)  # movers that stop walking lose their target
    assert (stopped.move_targets == -1).all()


# --- the world: where people look -------------------------------------------------------------


def test_gaze_targets_for_every_action() -> None:
    positions = [[0.0, 0.0], [1.0, 0.2], [0.4, 1.1], [-0.5, 0.6], [6.0, 6.0], [10.0, 0.0], [11.0, 0.5],
                 [20.0, 0.0], [20.5, 1.0], [4.0, -4.0], [6.0, -6.0]]
    gazes = np.array([[1.0, 0.0]] * 11)
    gazes[4], gazes[10] = [0.6, 0.8], [0.0, 1.0]
    targets_of_distraction = np.array(positions) + 2.0
    targets_of_distraction[3] = [-3.0, 2.0]
    world = hand_world(
        # group 0: an addressee, the holder addressing it, a listener, a distracted member;
        # a lone listener; a responder and its listener; a speaker and its listener;
        # a walker and a mover that stopped walking
        [LI, WA, LI, DI, LI, RE, LI, SP, LI, MO, MO], groups=[0, 0, 0, 0, 1, 2, 2, 3, 3, 4, 5],
        positions=positions, gazes=gazes, partner=[-1, 0, -1, -1, -1, 6, -1, -1, -1, -1, -1],
        distraction_targets=targets_of_distraction, move_targets=[-1] * 9 + [0, -1],
    )
    join_points = np.array(positions)
    join_points[9], join_points[10] = [1.5, -0.5], [7.0, -7.0]
    expected = np.array([
        positions[1], positions[0], positions[1], [-3.0, 2.0], [6.6, 6.8], positions[6], positions[5],
        positions[8], positions[7], [1.5, -0.5], [6.0, -5.0],
    ])
    np.testing.assert_allclose(attentive.gaze_targets(world, join_points), expected, atol=1e-12)
    expected[9] = [5.0, -4.0]  # no joining spots given: straight ahead
    np.testing.assert_allclose(attentive.gaze_targets(world), expected, atol=1e-12)


@pytest.mark.parametrize("params", [STATIC, DYNAMIC])
def test_listeners_turn_toward_the_speaker_by_the_scenarios_shift(params: WorldParams) -> None:
    world = hand_world([SP, LI, LI])  # on the unit circle, facing its centre
    after = step(world, [SP, LI, LI], params)
    for listener in (1, 2):
        to_speaker = world.positions[0] - world.positions[listener]
        blend = params.shift * to_speaker / np.linalg.norm(to_speaker) + (1 - params.shift) * world.gazes[listener]
        np.testing.assert_allclose(after.gazes[listener], blend / np.linalg.norm(blend), atol=1e-12)
    np.testing.assert_allclose(after.gazes[0], [-1.0, 0.0], atol=1e-12)  # already toward the others' centre
