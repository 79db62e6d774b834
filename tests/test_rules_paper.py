"""The ``"paper"`` rule set (the default): each rule on a hand-built world, then the
statistics of whole episodes against the authors' simulator."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hand_worlds import hand_world

from social_party_env import Action, Layout, WorldParams, social_party_v0
from social_party_env.core import expert
from social_party_env.core import world as world_rules
from social_party_env.core.state import World

SP, LI, DI, SA, WA, RE, MO = (int(a) for a in Action)
STATIC = WorldParams(scenario="static", rules="paper")
DYNAMIC = WorldParams(scenario="dynamic", rules="paper")


def probs(world: World, params: WorldParams = STATIC) -> np.ndarray:
    result = expert.action_probs(world, params)
    np.testing.assert_allclose(result.sum(axis=1), 1.0)
    return result


# --- the expert, rule by rule ---------------------------------------------------------------


def test_speaker_speaks_its_drawn_turn_then_addresses_weakly_or_strongly() -> None:
    speaking = hand_world([SP, LI, LI], steps_in_action=[9, 3, 3])
    assert probs(speaking)[0, SP] == 1.0
    done = hand_world([SP, LI, LI], steps_in_action=[10, 3, 3])
    assert probs(done)[0, WA] == 1.0  # nobody distracted: weakly
    someone_away = hand_world([SP, LI, DI], steps_in_action=[10, 3, 3])
    assert probs(someone_away)[0, SA] == 1.0  # a distracted member: strongly


def test_addressing_lasts_one_step_then_the_speaker_speaks_again() -> None:
    for address in (SA, WA):
        world = hand_world([address, LI, LI], steps_in_action=[1, 3, 3], partner=[1, 0, -1], waiting_since=[-1, 10, -1])
        p = probs(world)
        assert p[0, SP] == 1.0
        assert p[1, LI] == 1.0  # the addressee waits (0 of 4 steps)


@pytest.mark.parametrize("waiting_action", [LI, DI])
def test_addressee_responds_when_its_delay_is_over(waiting_action: int) -> None:
    # addressed at step 7 with a delay of 4: waits steps 8..10, responds at step 11
    waiting = dict(partner=[1, 0, -1], waiting_since=[-1, 7, -1], response_delay=[4, 4, 4])
    not_yet = hand_world([SP, waiting_action, LI], t=9, **waiting)
    assert probs(not_yet)[1, RE] == 0.0
    due = hand_world([SP, waiting_action, LI], t=10, **waiting)
    assert probs(due)[1, RE] == 1.0
    assert probs(due)[0, SP] == 1.0  # the speaker keeps speaking through the wait


def test_an_address_lapses_once_it_has_left_the_observation_window() -> None:
    """Only under other policies: an addressee 15 steps (observable_steps) after being addressed
    still responds; one step later the address is out of an H = 15 window and it listens."""
    waiting = dict(partner=[1, 0, -1], waiting_since=[-1, 7, -1], response_delay=[4, 4, 4])
    assert probs(hand_world([SP, LI, LI], t=21, **waiting))[1, RE] == 1.0  # waited 15 steps
    lapsed = probs(hand_world([SP, LI, LI], t=22, **waiting))
    assert lapsed[1, RE] == 0.0 and lapsed[1, LI] == 1.0
    wider = replace(STATIC, observable_steps=30)
    assert probs(hand_world([SP, LI, LI], t=22, **waiting), wider)[1, RE] == 1.0
    with pytest.raises(ValueError, match="observable_steps"):
        WorldParams(observable_steps=0)


def test_responding_lasts_one_step_and_the_old_speaker_listens() -> None:
    world = hand_world([SP, RE, LI], steps_in_action=[4, 1, 3])
    p = probs(world)
    assert p[1, SP] == 1.0
    assert p[0, LI] == 1.0


def test_other_talkers_listen_and_the_longest_talker_keeps_the_floor() -> None:
    world = hand_world([SP, SP, LI], steps_in_action=[5, 2, 3])
    p = probs(world)
    assert p[0, SP] == 1.0 and p[1, LI] == 1.0


def test_talkers_tied_for_the_floor_each_keep_it_at_random() -> None:
    """Rule 6's completion: the longest talker keeps the floor only if nobody ties with it,
    time counted up to observable_steps; tied talkers act as the floor holder w.p. 1/tied."""
    tied = hand_world([SP, SP, LI, SP], steps_in_action=[4, 4, 9, 2])
    p = probs(tied)
    np.testing.assert_allclose(p[:, SP], [0.5, 0.5, 0.0, 0.0])
    np.testing.assert_allclose(p[:, LI], [0.5, 0.5, 1.0, 1.0])
    beyond_window = hand_world([SP, WA, SP, LI], steps_in_action=[40, 16, 3, 1], turn_length=[99, 99, 99, 99])
    np.testing.assert_allclose(probs(beyond_window)[:, SP], [0.5, 0.5, 0.0, 0.0])  # 40 and 16 both count 15
    over = hand_world([SP, SP, DI], steps_in_action=[11, 11, 3], turn_length=[10, 10, 10])
    p = probs(over)  # a turn that is over: address (strongly: a member is distracted) w.p. 1/2
    np.testing.assert_allclose(p[:2, SA], [0.5, 0.5])
    np.testing.assert_allclose(p[:2, LI], [0.5, 0.5])
    assert p[2, DI] == 1.0


def test_static_distraction_onset_counts_the_speakers_current_stretch() -> None:
    early = hand_world([SP, LI, LI], steps_in_action=[5, 40, 40])
    assert probs(early)[1, DI] == 0.0  # however long the listener has listened
    late = hand_world([SP, LI, LI], steps_in_action=[6, 1, 1])
    np.testing.assert_allclose(probs(late)[1:, DI], STATIC.p_distract)
    # the speaker addressing (or nobody speaking): no onset
    addressing = hand_world([WA, LI, LI], steps_in_action=[8, 1, 1], partner=[1, 0, -1], waiting_since=[-1, 10, -1])
    assert probs(addressing)[2, DI] == 0.0


def test_dynamic_distraction_onset_counts_from_the_last_change_of_speaker() -> None:
    # change of speaker at step 6; onset 5: eligible from step 11 on, i.e. when t + 1 - 6 >= 5
    before = hand_world([SP, LI, LI], t=9, floor_changed_at=[6, 6, 6], steps_in_action=[9, 30, 30])
    assert probs(before, DYNAMIC)[1, DI] == 0.0
    after = hand_world([SP, LI, LI], t=10, floor_changed_at=[6, 6, 6])
    np.testing.assert_allclose(probs(after, DYNAMIC)[1:, DI], DYNAMIC.p_distract)
    # a waiting addressee stays attentive in the dynamic scenario
    waiting = hand_world([SP, LI, LI], t=10, floor_changed_at=[6, 6, 6], partner=[1, 0, -1], waiting_since=[-1, 9, -1])
    assert probs(waiting, DYNAMIC)[1, DI] == 0.0


def test_a_distracted_member_stays_distracted_until_addressed() -> None:
    strongly = hand_world([SA, DI, LI], steps_in_action=[1, 6, 3], partner=[2, -1, 0], waiting_since=[-1, -1, 10])
    assert probs(strongly)[1, DI] == 1.0  # not drawn back by strong addressing (that is "attentive")
    addressed = hand_world([SP, DI, LI], t=10, partner=[1, 0, -1], waiting_since=[-1, 6, -1])
    assert probs(addressed)[1, RE] == 1.0


def test_nobody_talks_the_longest_in_its_action_takes_the_floor_ties_at_random() -> None:
    world = hand_world([LI, LI, DI], steps_in_action=[3, 7, 7])
    p = probs(world)
    np.testing.assert_allclose(p[:, SP], [0.0, 0.5, 0.5])
    assert p[0, LI] == 1.0 and p[2, DI] == 0.5
    alone_longest = hand_world([LI, LI, LI], steps_in_action=[3, 9, 7])
    np.testing.assert_allclose(probs(alone_longest)[:, SP], [0.0, 1.0, 0.0])
    # time in action counts up to observable_steps (15): longer stretches tie
    beyond_window = hand_world([LI, LI, LI], steps_in_action=[3, 40, 15])
    np.testing.assert_allclose(probs(beyond_window)[:, SP], [0.0, 0.5, 0.5])


def test_dynamic_who_may_walk_away() -> None:
    # group 0 of three (a speaker, a listener, a distracted member) and group 1 of two
    positions = [[0, 0], [1, 0], [0.5, 1], [6, 0], [7, 0]]
    groups = [0, 0, 0, 1, 1]
    world = hand_world([SP, LI, DI, SP, LI], groups=groups, positions=positions)
    np.testing.assert_allclose(probs(world, DYNAMIC)[2, MO], DYNAMIC.p_move)
    assert probs(world, WorldParams(scenario="static"))[2].max() == 1.0  # static: nobody walks
    pair = hand_world([SP, DI, SP, LI], groups=[0, 0, 1, 1], positions=positions[:2] + positions[3:])
    assert probs(pair, DYNAMIC)[1, MO] == 0.0  # a group of two cannot lose a member
    leaving = hand_world([SP, LI, DI, MO, SP, LI], groups=[0, 0, 0, 0, 1, 1], positions=positions[:3] + [[3, 0]] + positions[3:],
                         move_targets=[-1, -1, -1, 1, -1, -1])
    assert probs(leaving, DYNAMIC)[2, MO] == 0.0  # one member leaves a group at a time
    waiting = hand_world([SP, LI, DI, SP, LI], groups=groups, positions=positions, partner=[2, -1, 0, -1, -1],
                         waiting_since=[-1, -1, 9, -1, -1])
    assert probs(waiting, DYNAMIC)[2, MO] == 0.0


def test_movers_walk_and_listen_once_joined() -> None:
    walking = hand_world([MO, SP, LI], groups=[1, 0, 0], move_targets=[0, -1, -1])
    assert probs(walking, DYNAMIC)[0, MO] == 1.0
    joined = hand_world([MO, SP, LI], groups=[0, 0, 0], move_targets=[-1, -1, -1])
    assert probs(joined, DYNAMIC)[0, LI] == 1.0


# --- the world, rule by rule ----------------------------------------------------------------


def test_addressing_picks_a_member_uniformly_and_starts_its_wait() -> None:
    world = hand_world([SP, LI, LI, LI], steps_in_action=[10, 3, 3, 3])
    chosen = []
    for seed in range(400):
        after = world_rules.transition(world, np.array([WA, LI, LI, LI]), STATIC, np.random.default_rng(seed))
        addressee = int(after.partner[0])
        chosen.append(addressee)
        assert after.partner[addressee] == 0 and after.waiting_since[addressee] == 11
        assert after.response_delay[addressee] in (4, 5)  # max(ceil(N(4, 0.1)), 1)
        np.testing.assert_allclose(after.distraction_targets[0], world.positions[addressee])
        np.testing.assert_allclose(after.distraction_targets[addressee], world.positions[0])
    counts = np.bincount(chosen, minlength=4)
    assert counts[0] == 0 and counts[1:].min() > 100  # uniform among the three others


def test_the_authors_duration_draws() -> None:
    rng = np.random.default_rng(0)
    from social_party_env.core.state import draw_whole_steps

    turns = draw_whole_steps(10.0, 0.1, rng, 20_000)
    assert set(np.unique(turns)) == {10, 11}  # ceil(N(10, 0.1)): an absolute sd of 0.1 step
    assert 0.45 < (turns == 10).mean() < 0.55


def test_hand_over_resets_where_the_group_looks_static() -> None:
    handing = hand_world([SP, RE, LI], steps_in_action=[4, 1, 3], partner=[1, 0, -1], waiting_since=[-1, 6, -1])
    keep = WorldParams(scenario="static", p_keep_home_gaze=1.0)
    after = world_rules.transition(handing, np.array([LI, SP, LI]), keep, np.random.default_rng(0))
    np.testing.assert_allclose(after.distraction_targets, handing.positions + keep.look_ahead_m * handing.home_gazes)
    assert (after.partner == -1).all() and (after.waiting_since == -1).all()
    assert (after.floor_changed_at == 11).all()
    shared = WorldParams(scenario="static", p_keep_home_gaze=0.0)
    after = world_rules.transition(handing, np.array([LI, SP, LI]), shared, np.random.default_rng(0))
    directions = after.distraction_targets - handing.positions
    np.testing.assert_allclose(directions, np.broadcast_to(directions[0], directions.shape))  # one direction


def test_hand_over_moves_the_groups_look_points_by_one_offset_dynamic() -> None:
    handing = hand_world([SP, RE, LI], steps_in_action=[4, 1, 3])
    params = WorldParams(scenario="dynamic", p_look_offset=1.0)
    after = world_rules.transition(handing, np.array([LI, SP, LI]), params, np.random.default_rng(3))
    offset = after.distraction_targets - handing.distraction_targets
    np.testing.assert_allclose(offset, np.broadcast_to(offset[0], offset.shape))
    assert 0 < np.abs(offset[0]).max() <= params.look_offset_m


@pytest.mark.parametrize("params", [STATIC, DYNAMIC])
def test_gaze_turns_toward_the_look_point_by_the_scenarios_shift(params: WorldParams) -> None:
    world = hand_world([SP, LI, LI], steps_in_action=[2, 3, 3])
    target = world.positions + np.array([[0.0, 1.0]] * 3)  # everyone looks toward +y
    world = replace(world, distraction_targets=target)
    after = world_rules.transition(world, np.array([SP, LI, LI]), params, np.random.default_rng(0))
    blend = params.shift * np.array([0.0, 1.0]) + (1 - params.shift) * world.gazes
    np.testing.assert_allclose(after.gazes, blend / np.linalg.norm(blend, axis=1, keepdims=True), atol=1e-12)


def test_a_mover_walks_toward_the_centre_and_is_welcomed_on_arrival() -> None:
    params = DYNAMIC
    positions = [[3.0, 0.0], [0.0, 0.3], [0.0, -0.3]]
    world = hand_world([MO, SP, LI], groups=[1, 0, 0], positions=positions, move_targets=[0, -1, -1], t=20)
    after = world_rules.transition(world, np.array([MO, SP, LI]), params, np.random.default_rng(0))
    np.testing.assert_allclose(after.positions[0], [3.0 - params.walk_speed, 0.0])  # straight to the centre (0, 0)
    assert after.group_ids[0] == 1
    close = hand_world([MO, SP, LI], groups=[1, 0, 0], positions=[[0.45, 0.0]] + positions[1:], move_targets=[0, -1, -1], t=20)
    joined = world_rules.transition(close, np.array([MO, SP, LI]), params, np.random.default_rng(0))
    assert joined.group_ids[0] == 0 and joined.move_targets[0] == -1
    assert joined.waiting_since[0] == 22  # counts its delay from the step after arriving
    np.testing.assert_allclose(joined.positions[0], [0.45, 0.0])  # no step on the joining step
    # then: listens, waits its delay, responds, whatever the speaker does
    rng = np.random.default_rng(1)
    w, seen = joined, []
    for _ in range(12):
        p = expert.action_probs(w, params)
        act = expert.sample_actions(p, rng)
        act[1:] = [SP, LI]
        seen.append(int(act[0]))
        w = world_rules.transition(w, act, params, rng)
    assert seen[0] == LI
    first_response = seen.index(RE)
    assert first_response == joined.response_delay[0]


def test_movers_are_pushed_away_from_people_in_their_way() -> None:
    params = DYNAMIC
    positions = [[3.0, 0.0], [2.9, 0.05], [0.0, 0.3], [0.0, -0.3]]
    world = hand_world([MO, LI, SP, LI], groups=[1, 1, 0, 0], positions=positions, move_targets=[0, -1, -1, -1])
    after = world_rules.transition(world, np.array([MO, LI, SP, LI]), params, np.random.default_rng(0))
    step = after.positions[0] - world.positions[0]
    assert np.linalg.norm(step) == pytest.approx(params.walk_speed)
    assert step[1] < 0  # deflected away from the person just ahead and above


def test_a_person_alone_talks_with_an_invisible_partner() -> None:
    layout = Layout([[0, 0], [1.2, 0], [0.6, 1.0], [8, 8]], [0.0, np.pi, -np.pi / 2, 0.0], [0, 0, 0, 1])
    world = world_rules.initial(layout, STATIC, np.random.default_rng(0))
    assert world.n_agents == 5 and world.n_people == 4
    assert world.group_ids[4] == world.group_ids[3] and not world.visible[4]
    assert np.linalg.norm(world.positions[4] - world.positions[3]) <= STATIC.look_ahead_m * np.sqrt(2)
    env = social_party_v0.parallel_env(layouts=[layout], max_cycles=300)
    _, infos = env.reset(seed=0)
    assert env.agents == ["guest_0", "guest_1", "guest_2", "guest_3"]
    seen = set()
    while env.agents:
        observations, _, _, _, infos = env.step({a: infos[a]["expert_action"] for a in env.agents})
        if env.agents:
            seen.add(int(env.people.actions[3]))
            assert len(infos) == 4 and env.state().shape[0] == 4 * (5 + 6)
    assert {SP, LI, WA, RE} <= seen  # speaks, listens, addresses and is addressed


def test_any_joint_action_is_well_defined_no_nan() -> None:
    layout = Layout([[0, 0], [0, 0], [0, 0], [1, 0], [5, 5], [5, 5]], [0.0, 0.0, np.pi, np.pi / 2, 0.0, np.pi], [0, 0, 0, 0, 1, 2])
    for params in (STATIC, DYNAMIC):
        rng = np.random.default_rng(0)
        world = world_rules.initial(layout, params, rng)
        for _ in range(400):
            p = expert.action_probs(world, params)
            assert np.all(p >= 0) and np.allclose(p.sum(axis=1), 1.0)
            world = world_rules.transition(world, rng.integers(0, params.n_actions, world.n_agents), params, rng)
            assert np.isfinite(world.positions).all() and np.isfinite(world.gazes).all()
            np.testing.assert_allclose(np.linalg.norm(world.gazes, axis=1), 1.0, atol=1e-9)


def test_transition_names_the_invisible_partners_when_given_people_actions_only() -> None:
    layout = Layout([[0, 0], [1, 0], [8, 8]], [0.0, np.pi, 0.0], [0, 0, 1])
    world = world_rules.initial(layout, STATIC, np.random.default_rng(0))
    with pytest.raises(ValueError, match="complete_actions"):
        world_rules.transition(world, np.array([SP, LI, LI]), STATIC, np.random.default_rng(0))


# --- whole episodes against the authors' simulator --------------------------------------------

# Measured with the authors' code (github navysanghvi/MGpi) on procedural layouts 0..39,
# 600 steps: `python benchmarks/compare_rules.py --authors PATH --scenario S --layouts 40`.
AUTHORS = {
    "static": ([0.385, 0.434, 0.130, 0.009, 0.017, 0.025], [7.4, 16.4, 19.0, 1.0, 1.0, 1.0]),
    "dynamic": ([0.382, 0.386, 0.104, 0.009, 0.016, 0.025, 0.078], [7.7, 13.9, 10.8, 1.0, 1.0, 1.0, 41.1]),
}


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["static", "dynamic"])
def test_action_shares_and_run_lengths_match_the_authors_simulator(scenario: str) -> None:
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location("compare_rules", Path(__file__).parents[1] / "benchmarks" / "compare_rules.py")
    compare = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(compare)
    params = WorldParams(scenario=scenario, rules="paper")
    source = social_party_v0.parallel_env().layout_source
    episodes = [compare.env_actions(source[k], params, 600, k) for k in range(16)]
    shares, runs = compare.shares_and_runs(episodes, params.n_actions)
    authors_shares, authors_runs = map(np.array, AUTHORS[scenario])
    assert 0.5 * np.abs(shares - authors_shares).sum() < 0.05
    assert np.all(np.abs(runs - authors_runs) <= np.maximum(1.0, 0.25 * authors_runs)), runs


def test_paper_is_the_default_and_episodes_are_bit_identical_per_seed() -> None:
    env = social_party_v0.parallel_env(scenario="dynamic", max_cycles=80)
    assert env.params.rules == "paper"
    trajectories = []
    for _ in range(2):
        _, infos = env.reset(seed=5)
        while env.agents:
            _, _, _, _, infos = env.step({a: infos[a]["expert_action"] for a in env.agents})
        trajectories.append(env.trajectory())
    for key in trajectories[0]:
        np.testing.assert_array_equal(trajectories[0][key], trajectories[1][key])
    other = social_party_v0.parallel_env(scenario="dynamic", max_cycles=80)
    _, infos = other.reset(seed=6)
    while other.agents:
        _, _, _, _, infos = other.step({a: infos[a]["expert_action"] for a in other.agents})
    assert not np.array_equal(other.trajectory()["actions"], trajectories[0]["actions"])


def test_rules_argument_is_checked() -> None:
    with pytest.raises(ValueError, match="unknown rules"):
        social_party_v0.parallel_env(rules="authors")
    with pytest.raises(ValueError, match="params.rules"):
        social_party_v0.parallel_env(params=WorldParams(rules="attentive"), rules="paper")


# --- the world's start and bookkeeping, on small hand-made layouts ---------------------------


def test_initial_world_under_the_paper_rules() -> None:
    layout = Layout([[0, 0], [1, 0], [0.5, 1], [6, 0], [7, 0], [12, 12]], [0.0, np.pi, -np.pi / 2, 0.0, np.pi, 1.0],
                    [0, 0, 0, 1, 1, 2])
    for params in (STATIC, DYNAMIC):
        for seed in range(20):
            world = world_rules.initial(layout, params, np.random.default_rng(seed))
            assert world.n_agents == 7 and world.n_people == 6 and world.t == 0
            np.testing.assert_array_equal(world.visible, [True] * 6 + [False])
            np.testing.assert_array_equal(world.group_ids, [0, 0, 0, 1, 1, 2, 2])
            for group in (0, 1, 2):  # exactly one speaker per group, the invisible partner's included
                members = world.group_ids == group
                assert (world.actions[members] == SP).sum() == 1
                assert set(world.actions[members]) <= {SP, LI}
            speaker = world.actions == SP
            if params.scenario == "static":  # 0 .. 4 steps into the turn, as the authors' randint(0, 5)
                assert set(world.steps_in_action[speaker]) <= {1, 2, 3, 4, 5}
            else:
                assert set(world.steps_in_action[speaker]) == {1}
            assert (world.steps_in_action[~speaker] == 1).all()
            assert set(world.turn_length) <= {10, 11} and set(world.response_delay) <= {4, 5}
            assert (world.partner == -1).all() and (world.move_targets == -1).all() and (world.waiting_since == -1).all()
            assert (world.respond_length == 1).all() and not world.newcomer.any() and (world.floor_changed_at == 0).all()
            gazes = world.gazes
            np.testing.assert_allclose(np.linalg.norm(gazes, axis=1), 1.0)
            np.testing.assert_allclose(gazes[:6], layout.gazes)
            np.testing.assert_allclose(world.home_gazes, gazes)
            np.testing.assert_allclose(world.distraction_targets, world.positions + params.look_ahead_m * gazes)
            offset = world.positions[6] - world.positions[5]  # the partner stands within one unit
            assert (offset >= 0).all() and (offset <= params.look_ahead_m).all()
    static_steps = {int(world_rules.initial(layout, STATIC, np.random.default_rng(s)).steps_in_action[0]) for s in range(60)}
    assert len(static_steps) > 1  # drawn, not fixed


def test_speaking_stretches_keep_their_length_static_and_redraw_it_dynamic() -> None:
    after_address = dict(steps_in_action=[1, 3, 3], partner=[1, 0, -1], waiting_since=[-1, 9, -1],
                         turn_length=[7, 7, 7])
    world = hand_world([WA, LI, LI], **after_address)
    static = world_rules.transition(world, np.array([SP, LI, LI]), STATIC, np.random.default_rng(0))
    assert static.turn_length[0] == 7  # the same turn goes on
    dynamic = world_rules.transition(world, np.array([SP, LI, LI]), DYNAMIC, np.random.default_rng(0))
    assert dynamic.turn_length[0] in (10, 11)  # a fresh stretch
    new_turn = hand_world([RE, SP, LI], steps_in_action=[1, 4, 3], turn_length=[7, 7, 7])
    for params in (STATIC, DYNAMIC):
        after = world_rules.transition(new_turn, np.array([SP, LI, LI]), params, np.random.default_rng(0))
        assert after.turn_length[0] in (10, 11) and after.turn_length[1] == 7


def test_a_hand_over_touches_only_its_own_group_and_keeps_newcomers_waiting() -> None:
    positions = [[0, 0], [1, 0], [0.5, 1], [6, 0], [7, 0]]
    world = hand_world([SP, RE, LI, WA, LI], groups=[0, 0, 0, 1, 1], positions=positions,
                       partner=[1, 0, -1, 4, 3], waiting_since=[-1, 6, 8, -1, 9], floor_changed_at=[2] * 5)
    after = world_rules.transition(world, np.array([LI, SP, LI, SP, LI]), STATIC, np.random.default_rng(0))
    np.testing.assert_array_equal(after.partner, [-1, -1, -1, 4, 3])  # group 1's address goes on
    np.testing.assert_array_equal(after.waiting_since, [-1, -1, 8, -1, 9])  # a newcomer (no partner) keeps waiting
    np.testing.assert_array_equal(after.floor_changed_at, [11, 11, 11, 2, 2])
    np.testing.assert_allclose(after.distraction_targets[3:], world.distraction_targets[3:])


def test_links_to_someone_who_walked_off_are_dropped() -> None:
    positions = [[0, 0], [1, 0], [0.5, 1], [6, 0], [7, 0]]
    world = hand_world([SP, LI, LI, SP, LI], groups=[0, 0, 0, 1, 1], positions=positions,
                       partner=[1, 0, -1, -1, -1], waiting_since=[-1, 9, -1, -1, -1])
    after = world_rules.transition(world, np.array([SP, MO, LI, SP, LI]), DYNAMIC, np.random.default_rng(0))
    assert after.partner[0] == -1 and after.partner[1] == -1
    assert after.move_targets[1] == 1  # the only other group
    np.testing.assert_allclose(after.distraction_targets[1], [6.5, 0.0])  # it looks at that group's centre


def test_a_walk_stops_when_its_target_group_is_gone_and_ignores_invisible_partners() -> None:
    positions = [[3.0, 0.0], [0.0, 0.3], [0.0, -0.3], [2.9, 0.0]]
    gone = hand_world([MO, SP, LI, LI], groups=[1, 0, 0, 2], positions=positions, move_targets=[5, -1, -1, -1])
    after = world_rules.transition(gone, np.array([MO, SP, LI, LI]), DYNAMIC, np.random.default_rng(0))
    assert after.move_targets[0] == -1
    np.testing.assert_allclose(after.positions[0], positions[0])
    hidden = hand_world([MO, SP, LI, LI], groups=[1, 0, 0, 2], positions=positions, move_targets=[0, -1, -1, -1],
                        visible=[True, True, True, False])
    after = world_rules.transition(hidden, np.array([MO, SP, LI, LI]), DYNAMIC, np.random.default_rng(0))
    np.testing.assert_allclose(after.positions[0], [3.0 - DYNAMIC.walk_speed, 0.0])  # no push from the partner


def test_nobody_talks_applies_to_groups_of_two_or_more_only() -> None:
    world = hand_world([LI, LI, LI], groups=[0, 0, 1], steps_in_action=[4, 2, 9])
    p = probs(world)
    np.testing.assert_allclose(p[:, SP], [1.0, 0.0, 0.0])  # the one alone (no partner here) does not


class _FixedUniforms:
    def __init__(self, values) -> None:
        self.values = np.asarray(values, dtype=float)

    def random(self, size: int) -> np.ndarray:
        assert size == self.values.size
        return self.values


def test_sample_actions_is_the_inverse_cdf_of_each_row() -> None:
    rows = np.array([[0.0, 1.0, 0.0], [0.5, 0.5, 0.0], [0.0, 0.0, 1.0], [0.5, 0.5, 0.0], [2.0, 2.0, 0.0]])
    got = expert.sample_actions(rows, _FixedUniforms([0.0, 0.49, 0.999, 0.5, 0.6]))
    np.testing.assert_array_equal(got, [1, 0, 2, 1, 1])  # the last row is unnormalised: 0.6 * 4 = 2.4
    np.testing.assert_array_equal(expert.sample_actions(rows[:1], _FixedUniforms([1.0])), [2])  # clamped to A - 1


def test_the_expert_object_gives_the_functions_answers() -> None:
    world = hand_world([SP, LI, DI], steps_in_action=[10, 3, 3])
    np.testing.assert_array_equal(expert.Expert().action_probs(world, STATIC), expert.action_probs(world, STATIC))
    np.testing.assert_array_equal(expert.Expert().act(world, STATIC, np.random.default_rng(3)),
                                  expert.sample_actions(expert.action_probs(world, STATIC), np.random.default_rng(3)))


# --- the shared state helpers (social_party_env.core.state) --------------------------------


def test_group_view_the_holder_is_the_longest_talker_ties_to_the_lowest_slot() -> None:
    from social_party_env.core.state import group_view

    tie = group_view(hand_world([LI, SP, SP, LI], steps_in_action=[9, 4, 4, 9]))
    np.testing.assert_array_equal(tie.holder, [1, 1, 1, 1])
    longest = group_view(hand_world([LI, SP, WA, LI], steps_in_action=[9, 2, 7, 9]))
    np.testing.assert_array_equal(longest.holder, [2, 2, 2, 2])
    two_groups = group_view(hand_world([SP, LI, LI, RE], groups=[0, 0, 1, 1], steps_in_action=[1, 30, 30, 1]))
    np.testing.assert_array_equal(two_groups.holder, [0, 0, 3, 3])
    silent = group_view(hand_world([LI, LI, MO], groups=[0, 0, 0], steps_in_action=[3, 3, 50]))
    np.testing.assert_array_equal(silent.holder, [-1, -1, -1])  # a mover is no participant, and no talker
    np.testing.assert_array_equal(silent.participant, [True, True, False])
    np.testing.assert_array_equal(silent.n_others, [1, 1, 0])
    np.testing.assert_allclose(silent.centre_of_others[0], hand_world([LI, LI, MO]).positions[1])
    np.testing.assert_allclose(silent.centre_of_others[2], hand_world([LI, LI, MO]).positions[2])  # alone: itself


def test_duration_draws_by_hand() -> None:
    from social_party_env.core.state import draw_duration, draw_whole_steps

    class Normal:
        def __init__(self, values) -> None:
            self.values = np.asarray(values, dtype=float)

        def standard_normal(self, size: int) -> np.ndarray:
            assert size == self.values.size
            return self.values

    # relative (attentive): round(mean * (1 + noise * z)), at least 1
    np.testing.assert_array_equal(draw_duration(10.0, 0.1, Normal([0.0, 1.0, -1.0, -20.0, 0.44]), 5), [10, 11, 9, 1, 10])
    # absolute (paper): max(ceil(mean + sd * z), 1)
    np.testing.assert_array_equal(draw_whole_steps(4.0, 0.1, Normal([0.0, 0.5, -0.5, -80.0]), 4), [4, 5, 4, 1])
    assert draw_duration(10.0, 0.1, Normal([0.0]), 1).dtype == np.int64 == draw_whole_steps(4.0, 0.1, Normal([0.0]), 1).dtype


def test_choose_among_and_pick_target_groups() -> None:
    from social_party_env.core.state import choose_among, pick_target_groups

    candidates = np.array([[True, False, True], [False, False, False], [False, True, False]])
    picks = np.array([choose_among(candidates, np.random.default_rng(s)) for s in range(300)])
    assert set(picks[:, 0]) == {0, 2} and set(picks[:, 1]) == {-1} and set(picks[:, 2]) == {1}
    assert 100 < (picks[:, 0] == 0).sum() < 200  # uniform
    # a mover of group 0 picks group 1 (four people) or group 2 (one) equally often
    world = hand_world([MO, SP, LI, LI, LI, LI, SP], groups=[0, 0, 1, 1, 1, 1, 2])
    targets = np.array([pick_target_groups(world, np.array([0]), np.random.default_rng(s))[0] for s in range(400)])
    assert set(targets) == {1, 2} and 140 < (targets == 2).sum() < 260
    alone = hand_world([MO, SP], groups=[0, 0])
    assert pick_target_groups(alone, np.array([0]), np.random.default_rng(0)).tolist() == [-1]


def test_unit_advance_steps_and_turn_gazes() -> None:
    from social_party_env.core.state import advance_steps, turn_gazes, unit

    fallback = np.array([[0.0, 1.0], [1.0, 0.0]])
    np.testing.assert_allclose(unit(np.array([[3.0, 4.0], [0.0, 0.0]]), fallback), [[0.6, 0.8], [1.0, 0.0]])
    world = hand_world([SP, LI, LI], steps_in_action=[4, 2, 7])
    started, steps = advance_steps(world, np.array([SP, DI, LI]))
    np.testing.assert_array_equal(started, [False, True, False])
    np.testing.assert_array_equal(steps, [5, 1, 8])
    gazes = np.array([[1.0, 0.0], [1.0, 0.0]])
    positions = np.zeros((2, 2))
    turned = turn_gazes(gazes, positions, np.array([[0.0, 1.0], [-1.0, 0.0]]), 0.5)
    np.testing.assert_allclose(turned[0], np.array([0.5, 0.5]) / np.hypot(0.5, 0.5))
    np.testing.assert_allclose(turned[1], [0.0, 1.0], atol=1e-12)  # exactly behind: a quarter turn


def test_world_defaults_of_the_paper_fields() -> None:
    world = hand_world([SP, LI])
    assert world.visible.dtype == bool and world.visible.all() and world.n_people == 2
    assert world.waiting_since.dtype == np.int64 and (world.waiting_since == -1).all()
    assert world.floor_changed_at.dtype == np.int64 and (world.floor_changed_at == 0).all()
    assert world.home_gazes.dtype == np.float64 and world.home_gazes is not world.gazes
    np.testing.assert_array_equal(world.home_gazes, world.gazes)


# --- details the mutation run found untested (tools/mutation.py paper state) -------------------


def test_initial_world_types_speaker_offsets_and_the_invisible_partners_draws() -> None:
    layout = Layout([[0, 0], [1, 0], [0.5, 1], [6, 0], [7, 0], [12, 12]], [0.0, np.pi, -np.pi / 2, 0.0, np.pi, 1.0],
                    [0, 0, 0, 1, 1, 2])
    offsets, offsets_vary = set(), False
    for seed in range(40):
        world = world_rules.initial(layout, STATIC, np.random.default_rng(seed))
        for name in ("actions", "steps_in_action", "respond_length", "partner", "move_targets", "group_ids"):
            assert getattr(world, name).dtype == np.int64, name
        assert world.newcomer.dtype == bool
        # the partner's draws come first: its offset within a unit square, then its gaze's perturbation
        draws = np.random.default_rng(seed)
        offset, perturbation = draws.random(2), draws.random(2)
        np.testing.assert_allclose(world.positions[6], layout.positions[5] + STATIC.look_ahead_m * offset, atol=1e-15)
        gaze = layout.gazes[5] + perturbation
        np.testing.assert_allclose(world.gazes[6], gaze / np.hypot(*gaze), atol=1e-12)
        speaker_steps = world.steps_in_action[world.actions == SP]
        offsets |= set(speaker_steps)
        offsets_vary |= len(set(speaker_steps)) > 1
    assert offsets == {1, 2, 3, 4, 5} and offsets_vary  # 0 .. 4 steps in, one draw per speaker
    short = WorldParams(scenario="static", speak_steps=2.0)  # 2 // 2 = 1: no offset
    for seed in range(20):
        world = world_rules.initial(layout, short, np.random.default_rng(seed))
        assert (world.steps_in_action == 1).all()


def test_a_step_keeps_the_home_gazes_and_stores_int64_actions() -> None:
    world = hand_world([SP, LI, LI], steps_in_action=[2, 3, 3], home_gazes=[[0.0, 1.0]] * 3)
    world = replace(world, distraction_targets=world.positions + np.array([[0.0, 1.0]] * 3))
    after = world_rules.transition(world, np.array([SP, LI, LI], dtype=np.int32), STATIC, np.random.default_rng(0))
    assert not np.allclose(after.gazes, world.gazes)  # the gazes turned ...
    np.testing.assert_array_equal(after.home_gazes, [[0.0, 1.0]] * 3)  # ... the home gazes did not
    assert after.actions.dtype == np.int64


def test_durations_drawn_in_one_step_are_one_draw_each() -> None:
    noisy = WorldParams(scenario="dynamic", duration_noise=1.0)
    two_hand_overs = hand_world([SP, RE, SP, RE], groups=[0, 0, 1, 1], steps_in_action=[4, 1, 4, 1])
    two_addresses = hand_world([SP, LI, SP, LI], groups=[0, 0, 1, 1], steps_in_action=[10, 3, 10, 3])
    positions = [[0, 0.3], [0, -0.3], [10, 0.3], [10, -0.3], [0.4, 0], [10.4, 0]]
    two_arrivals = hand_world([SP, LI, SP, LI, MO, MO], groups=[0, 0, 1, 1, 2, 3], positions=positions,
                              move_targets=[-1, -1, -1, -1, 0, 1])
    turns, delays, welcomes = [], [], []
    for seed in range(10):
        after = world_rules.transition(two_hand_overs, np.array([LI, SP, LI, SP]), noisy, np.random.default_rng(seed))
        turns.append(after.turn_length[1] != after.turn_length[3])
        after = world_rules.transition(two_addresses, np.array([WA, LI, WA, LI]), noisy, np.random.default_rng(seed))
        delays.append(after.response_delay[1] != after.response_delay[3])
        after = world_rules.transition(two_arrivals, np.array([SP, LI, SP, LI, MO, MO]), noisy, np.random.default_rng(seed))
        welcomes.append(after.response_delay[4] != after.response_delay[5])
    assert any(turns) and any(delays) and any(welcomes)


def test_addressing_keeps_a_pending_addressee_else_picks_one() -> None:
    # the holder (slot 1) addresses again while slot 0 still waits for its turn
    pending = hand_world([LI, SP, LI, LI], steps_in_action=[3, 10, 3, 3], partner=[1, 0, -1, -1],
                         waiting_since=[9, -1, -1, -1])
    fresh = hand_world([LI, SP, LI, LI], steps_in_action=[3, 10, 3, 3])
    picked = set()
    for seed in range(30):
        after = world_rules.transition(pending, np.array([LI, WA, LI, LI]), STATIC, np.random.default_rng(seed))
        assert after.partner[1] == 0 and after.partner[0] == 1
        after = world_rules.transition(fresh, np.array([LI, WA, LI, LI]), STATIC, np.random.default_rng(seed))
        picked.add(int(after.partner[1]))
    assert picked == {0, 2, 3}


def test_a_hand_over_releases_every_addressee_of_the_group() -> None:
    # slot 1 takes the turn while slot 2, addressed by slot 0, still waits
    world = hand_world([LI, RE, LI], steps_in_action=[3, 1, 3], partner=[2, -1, 0], waiting_since=[-1, -1, 8])
    after = world_rules.transition(world, np.array([LI, SP, LI]), STATIC, np.random.default_rng(0))
    assert (after.waiting_since == -1).all() and (after.partner == -1).all()


def test_hand_over_look_points_follow_the_generator_stream() -> None:
    handing = hand_world([SP, RE, LI], steps_in_action=[4, 1, 3])
    for seed in range(5):
        # static, a shared random direction: the stream is the new turn's length, the coin, the direction
        draws = np.random.default_rng(seed)
        draws.standard_normal(1), draws.random()
        direction = draws.uniform(-1.0, 1.0, 2)
        shared = WorldParams(scenario="static", p_keep_home_gaze=0.0)
        after = world_rules.transition(handing, np.array([LI, SP, LI]), shared, np.random.default_rng(seed))
        np.testing.assert_allclose(after.distraction_targets, handing.positions + shared.look_ahead_m * direction, atol=1e-15)
        # dynamic, one shared offset: the new stretch's length, the coin, the offset
        draws = np.random.default_rng(seed)
        draws.standard_normal(1), draws.random()
        offset = draws.uniform(-0.5, 0.5, 2)
        moved = WorldParams(scenario="dynamic", p_look_offset=1.0)
        after = world_rules.transition(handing, np.array([LI, SP, LI]), moved, np.random.default_rng(seed))
        np.testing.assert_allclose(after.distraction_targets, handing.distraction_targets + offset, atol=1e-15)


def test_walking_bookkeeping_stops_targets_boundaries_and_look_points() -> None:
    # slot 0's target group is gone, slot 3 walks on (listed after it); non-movers have no target
    positions = [[3.0, 0.0], [0.0, 0.3], [0.0, -0.3], [-3.0, 0.0]]
    world = hand_world([MO, SP, LI, MO], groups=[1, 0, 0, 2], positions=positions, move_targets=[5, -1, -1, 0],
                       distraction_targets=[[0, 0], [0, 0], [0, 0], [9.0, 9.0]])
    after = world_rules.transition(world, np.array([MO, SP, LI, MO]), DYNAMIC, np.random.default_rng(0))
    np.testing.assert_array_equal(after.move_targets, [-1, -1, -1, 0])
    np.testing.assert_allclose(after.positions[3], [-3.0 + DYNAMIC.walk_speed, 0.0])
    np.testing.assert_array_equal(after.distraction_targets[3], [9.0, 9.0])  # set when it set off, not each step
    # joins at exactly join_distance_m (0.5 m) from the centre
    edge = hand_world([MO, SP, LI], groups=[1, 0, 0], positions=[[0.5, 0.0], [0.0, 0.25], [0.0, -0.25]],
                      move_targets=[0, -1, -1])
    after = world_rules.transition(edge, np.array([MO, SP, LI]), DYNAMIC, np.random.default_rng(0))
    assert after.group_ids[0] == 0
    # someone exactly personal_space away does not push
    spaced = WorldParams(scenario="dynamic", personal_space_m=0.25)
    passing = hand_world([MO, SP, LI, LI], groups=[1, 0, 0, 2], positions=positions[:3] + [[3.0, 0.25]],
                         move_targets=[0, -1, -1, -1])
    after = world_rules.transition(passing, np.array([MO, SP, LI, LI]), spaced, np.random.default_rng(0))
    np.testing.assert_allclose(after.positions[0], [3.0 - spaced.walk_speed, 0.0])


def test_arrivals_are_welcomed_by_their_own_groups_speaker() -> None:
    # two movers arrive at once: at group 0 (speaker: slot 0) and at group 1 (nobody talks)
    positions = [[0, 0.3], [0, -0.3], [10, 0.3], [10, -0.3], [0.4, 0], [10.4, 0]]
    world = hand_world([SP, LI, LI, LI, MO, MO], groups=[0, 0, 1, 1, 2, 3], positions=positions,
                       move_targets=[-1, -1, -1, -1, 0, 1])
    after = world_rules.transition(world, np.array([SP, LI, LI, LI, MO, MO]), DYNAMIC, np.random.default_rng(0))
    np.testing.assert_array_equal(after.group_ids[4:], [0, 1])
    np.testing.assert_array_equal(after.partner, -1)
    np.testing.assert_array_equal(after.waiting_since[4:], [12, 12])
    np.testing.assert_allclose(after.distraction_targets[4], positions[0])  # looks at the speaker
    np.testing.assert_allclose(after.distraction_targets[5], world.distraction_targets[5])  # nobody to look at


def test_the_expert_looks_at_each_group_on_its_own() -> None:
    # a hand-over in group 0 does not silence group 1's speaker
    world = hand_world([SP, RE, LI, SP, LI], groups=[0, 0, 0, 1, 1])
    p = probs(world)
    assert p[0, LI] == 1.0 and p[3, SP] == 1.0
    # someone walking off from group 1 does not stop group 0's distracted member from leaving
    positions = [[0, 0], [1, 0], [0.5, 1], [6, 0], [7, 0], [6.5, 1]]
    leaving = hand_world([SP, LI, DI, SP, LI, MO], groups=[0, 0, 0, 1, 1, 1], positions=positions,
                         move_targets=[-1] * 5 + [0])
    np.testing.assert_allclose(probs(leaving, DYNAMIC)[2, MO], DYNAMIC.p_move)
    # ... but with nobody else in the room but a walker, there is nowhere to go
    nowhere = hand_world([SP, LI, DI, MO], groups=[0, 0, 0, 1], positions=positions[:4], move_targets=[-1, -1, -1, 0])
    assert probs(nowhere, DYNAMIC)[2, MO] == 0.0


def test_group_view_holder_centre_and_silent_groups() -> None:
    from social_party_env.core.state import group_view

    # the longest talker holds the floor even from the last slot against slot 0 one step behind
    view = group_view(hand_world([SP, LI, LI, SP], steps_in_action=[5, 3, 3, 6]))
    np.testing.assert_array_equal(view.holder, [3, 3, 3, 3])
    view = group_view(hand_world([SP, LI, LI, LI], groups=[0, 0, 1, 1]))
    np.testing.assert_array_equal(view.holder, [0, 0, -1, -1])  # group 1 is silent
    view = group_view(hand_world([SP, LI, LI], positions=[[0, 0], [1, 0], [0, 1]]))
    np.testing.assert_allclose(view.centre_of_others, [[0.5, 0.5], [0.0, 0.5], [0.5, 0.0]])


def test_state_helpers_edge_cases() -> None:
    from social_party_env.core.state import pick_target_groups, turn_gazes, unit

    # unit over the last axis of a 3-D array; a length of exactly the threshold counts as zero
    vectors = np.array([[[3.0, 4.0], [0.0, 0.0]], [[0.0, 2.0], [1e-9, 0.0]]])
    fallback = np.broadcast_to([0.0, 1.0], vectors.shape)
    np.testing.assert_allclose(unit(vectors, fallback), [[[0.6, 0.8], [0.0, 1.0]], [[0.0, 1.0], [0.0, 1.0]]])
    # exactly behind: a quarter turn counter-clockwise, whatever the gaze
    turned = turn_gazes(np.array([[0.0, 1.0]]), np.zeros((1, 2)), np.array([[0.0, -1.0]]), 0.5)
    np.testing.assert_allclose(turned, [[-1.0, 0.0]], atol=1e-12)
    # slot 0's group is a target like any other
    world = hand_world([SP, SP, MO, LI, LI], groups=[0, 1, 2, 0, 1])
    targets = {int(pick_target_groups(world, np.array([2]), np.random.default_rng(s))[0]) for s in range(40)}
    assert targets == {0, 1}
    # a World built from float32 gazes stores float64 home gazes
    world = hand_world([SP, LI], gazes=np.array([[1.0, 0.0], [-1.0, 0.0]], dtype=np.float32))
    assert world.home_gazes.dtype == np.float64


@pytest.mark.parametrize("field, value, error, message", [
    ("look_offset_m", -1.0, ValueError, "must be in [0, inf), got -1.0"),
    ("distraction_onset_steps", 0, ValueError, "must be in [1, inf), got 0"),
    ("distraction_onset_steps", 2.5, TypeError, "must be a whole number, got 2.5 (float)"),
    ("min_group_to_leave", -3, ValueError, "must be in [1, inf), got -3"),
    ("join_distance_m", 0.0, ValueError, "must be in (0, inf), got 0.0"),
    ("look_ahead_m", -1.0, ValueError, "must be in (0, inf)"),
    ("arrive_distance_m", -1.0, ValueError, "must be in (0, inf)"),
    ("min_join_radius_m", -1.0, ValueError, "must be in [0, inf)"),
    ("lone_join_distance_m", 0.0, ValueError, "must be in (0, inf)"),
    ("distraction_distance_m", 0.0, ValueError, "must be in (0, inf)"),
    ("walk_speed_m", 100.0, ValueError, "must be in (0, 1], got 100.0"),
    ("speak_steps", "10", TypeError, "must be a number, got '10' (str)"),
    ("p_move", float("nan"), ValueError, "must be a finite number, got nan"),
    ("speak_steps", float("inf"), ValueError, "must be a finite number, got inf"),
    ("look_offset_m", float("inf"), ValueError, "must be a finite number, got inf"),
    ("p_move", 1.5, ValueError, "must be in [0, 1], got 1.5"),
    ("gaze_shift", 0.0, ValueError, "must be in (0, 1], got 0.0"),
    ("rules", 3, TypeError, "must be a string"),
])
def test_world_params_refuse_values_the_rules_cannot_run(field: str, value: object, error: type, message: str) -> None:
    """A value no rule can use is refused when WorldParams is built, naming the field and the
    range (not deep in NumPy at the first hand-over); whole-number fields take NumPy integers,
    numbers take NumPy floats, and the bounds themselves are in range where the range says so."""
    import re

    with pytest.raises(error, match=re.escape(f"WorldParams.{field} {message}")):
        WorldParams(**{field: value})
    WorldParams(p_move=0.0, p_distract=1.0, look_offset_m=0.0, min_join_radius_m=0.0, walk_speed_m=1.0,
                gaze_shift=1.0, distraction_onset_steps=1, min_group_to_leave=1, observable_steps=1)
    WorldParams(distraction_onset_steps=np.int64(3), look_offset_m=np.float32(0.25), walk_speed_m=None)
