"""The world's rules over a batch of parties equal each party stepped alone, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from social_party_env.core import expert, world
from social_party_env.core.params import WorldParams
from social_party_env.core.state import ARRAY_FIELDS, PartyRandom, party
from social_party_env.layouts import ProceduralLayouts

LAYOUTS = ProceduralLayouts(n_layouts=12, seed=5)


def _single_runs(params, indices, steps, seed):
    runs = []
    for b, k in enumerate(indices):
        rng, expert_rng, noise = (np.random.default_rng([seed, b, i]) for i in range(3))
        one = world.initial(LAYOUTS[k], params, rng)
        trace = []
        for _ in range(steps):
            probs = expert.action_probs(one, params)
            actions = expert.sample_actions(probs, expert_rng)
            flip = noise.random(actions.size) < 0.25  # off the expert's path too
            actions = np.where(flip, noise.integers(0, params.n_actions, actions.size), actions)
            trace.append((one, probs))
            one = world.transition(one, actions, params, rng)
        runs.append(trace)
    return runs


@pytest.mark.parametrize("rules", ["paper", "attentive"])
@pytest.mark.parametrize("scenario", ["static", "dynamic"])
def test_a_batch_steps_every_party_as_it_steps_alone(rules: str, scenario: str) -> None:
    params = WorldParams(scenario=scenario, rules=rules)
    indices, steps, seed = [0, 3, 7, 1, 9], 120, 11
    alone = _single_runs(params, indices, steps, seed)
    generators = [[np.random.default_rng([seed, b, i]) for i in range(3)] for b in range(len(indices))]
    slots = max(run[0][0].n_agents for run in alone) + 3  # extra padding must not matter
    batch = world.initial_batch([LAYOUTS[k] for k in indices], params, [g[0] for g in generators], slots)
    expert_draws = PartyRandom([g[1] for g in generators], batch.in_party.sum(axis=1))
    for t in range(steps):
        probs = expert.action_probs(batch, params)
        actions = expert.sample_actions(probs, expert_draws)
        for b, run in enumerate(alone):
            one, one_probs = run[t]
            n = one.n_agents
            mine = party(batch, b)
            for name in ARRAY_FIELDS:
                np.testing.assert_array_equal(getattr(mine, name), getattr(one, name), err_msg=f"party {b} step {t} {name}")
            assert mine.t == one.t
            np.testing.assert_array_equal(probs[b, :n], one_probs, err_msg=f"party {b} step {t} probs")
            noise = generators[b][2]
            flip = noise.random(n) < 0.25
            actions[b, :n] = np.where(flip, noise.integers(0, params.n_actions, n), actions[b, :n])
        batch = world.transition(batch, actions, params, [g[0] for g in generators])


@pytest.mark.parametrize("rules", ["paper", "attentive"])
def test_padding_slots_stay_inert_and_a_wrong_number_of_generators_is_refused(rules: str) -> None:
    params = WorldParams(scenario="dynamic", rules=rules)
    rngs = [np.random.default_rng(s) for s in range(2)]
    batch = world.initial_batch([LAYOUTS[0], LAYOUTS[1]], params, rngs, 40)
    pad = ~batch.in_party
    assert pad.any() and not batch.visible[pad].any()
    draws = PartyRandom([np.random.default_rng(9), np.random.default_rng(10)], batch.in_party.sum(axis=1))
    for _ in range(60):
        actions = expert.sample_actions(expert.action_probs(batch, params), draws)
        batch = world.transition(batch, actions, params, rngs)
    np.testing.assert_array_equal(batch.positions[pad], 0.0)
    np.testing.assert_array_equal(batch.group_ids[pad], -1)
    assert not batch.visible[pad].any() and not batch.in_party[pad].any()
    assert (batch.n_people == [w.n_people for w in (party(batch, 0), party(batch, 1))]).all()
    assert not batch.view.same_group[pad].any() and not batch.view.participant[pad].any()
    with pytest.raises(ValueError, match="needs as many generators"):
        world.transition(batch, batch.actions, params, rngs[:1])


# --- the batch helpers, by hand ----------------------------------------------------------


def test_row_draws_give_each_party_its_own_generators_draws_in_order() -> None:
    from social_party_env.core.state import RowDraws

    parties = np.array([0, 0, 2, 2, 2])
    draws = RowDraws([np.random.default_rng(s) for s in range(3)], np.array([3, 9, 4]), parties)
    normal, mine0, mine2 = draws.standard_normal(5), np.random.default_rng(0), np.random.default_rng(2)
    np.testing.assert_array_equal(normal, np.r_[mine0.standard_normal(2), mine2.standard_normal(3)])
    uniform = draws.uniform(-1.0, 2.0, 5)
    np.testing.assert_array_equal(uniform, np.r_[mine0.uniform(-1.0, 2.0, 2), mine2.uniform(-1.0, 2.0, 3)])
    keys = draws.random((5, 6))  # each party draws over its own slots; padding columns are 0
    np.testing.assert_array_equal(keys[:2, :3], mine0.random((2, 3)))
    np.testing.assert_array_equal(keys[2:, :4], mine2.random((3, 4)))
    assert (keys[:2, 3:] == 0).all() and (keys[2:, 4:] == 0).all()
    np.testing.assert_array_equal(draws.random(5), np.r_[mine0.random(2), mine2.random(3)])
    with pytest.raises(ValueError, match="a draw of 4 rows from RowDraws of 5 rows"):
        draws.standard_normal(4)
    assert RowDraws([], np.array([]), np.array([], dtype=int)).standard_normal(0).shape == (0,)


def test_party_random_of_one_generator_or_one_per_party() -> None:
    batch = world.initial_batch([LAYOUTS[0], LAYOUTS[1]], WorldParams(), [np.random.default_rng(0)] * 2, 30)
    generators = [np.random.default_rng(1), np.random.default_rng(2)]
    draws = PartyRandom.of(batch, generators)
    assert draws.generators == generators and draws.party(1) is generators[1]
    np.testing.assert_array_equal(draws.slots, batch.in_party.sum(axis=1))
    one = party(batch, 0)
    alone = PartyRandom.of(one, generators[0])
    assert alone.slots.tolist() == [one.n_agents] and PartyRandom.of(one, alone) is alone


def test_pad_worlds_party_and_as_batch_round_trip() -> None:
    from social_party_env.core.state import LISTENING, as_batch, pad_worlds

    params = WorldParams(scenario="dynamic")
    worlds = [world.initial(LAYOUTS[k], params, np.random.default_rng(k)) for k in (0, 1)]
    batch = pad_worlds(worlds, 40)
    assert batch.batched and batch.actions.shape == (2, 40) and batch.t.tolist() == [0, 0]
    for b, one in enumerate(worlds):
        back = party(batch, b)
        for name in ARRAY_FIELDS:
            np.testing.assert_array_equal(getattr(back, name), getattr(one, name))
        pad = slice(one.n_agents, None)
        assert (batch.actions[b, pad] == LISTENING).all() and (batch.group_ids[b, pad] == -1).all()
        assert (batch.partner[b, pad] == -1).all() and (batch.move_targets[b, pad] == -1).all()
        assert (batch.waiting_since[b, pad] == -1).all() and (batch.steps_in_action[b, pad] == 1).all()
        np.testing.assert_array_equal(batch.gazes[b, pad], [[1.0, 0.0]] * (40 - one.n_agents))
        assert not batch.in_party[b, pad].any() and not batch.visible[b, pad].any()
    with pytest.raises(ValueError, match="more than the batch's"):
        pad_worlds(worlds, 3)
    one = worlds[0]
    assert one.view.holder.shape == (one.n_agents,)  # computed: a batch of one keeps it, and a party cut back out
    lifted = as_batch(one)
    assert lifted.t.tolist() == [0] and "view" in lifted.__dict__ and as_batch(lifted) is lifted
    assert "view" in party(lifted, 0, one.n_agents).__dict__


def test_sums_over_each_partys_own_slots() -> None:
    from social_party_env.core.state import member_centres, party_row_sums

    rng = np.random.default_rng(4)
    positions = rng.normal(size=(3, 20, 2))
    slots = np.array([20, 9, 14])
    parties = np.array([0, 1, 1, 2])
    members = rng.random((4, 20)) < 0.6
    sums = member_centres(members, positions, parties, slots)
    for r, b in enumerate(parties):
        np.testing.assert_array_equal(sums[r], members[r, : slots[b]].astype(float) @ positions[b, : slots[b]])
    values = rng.normal(size=(4, 20))
    totals = party_row_sums(values, parties, slots)
    for r, b in enumerate(parties):
        assert totals[r] == values[r, : slots[b]].sum()


def test_one_party_and_a_batch_of_one_give_the_same_world() -> None:
    from social_party_env.core import paper
    from social_party_env.core.state import as_batch

    params = WorldParams(scenario="dynamic")
    one = world.initial(LAYOUTS[2], params, np.random.default_rng(0))
    actions = expert.sample_actions(expert.action_probs(one, params), np.random.default_rng(1))
    alone = paper.transition(one, actions, params, np.random.default_rng(2))
    batched = paper.transition(as_batch(one), actions[None], params, [np.random.default_rng(2)])
    assert not alone.batched and alone.t == 1 and batched.t.tolist() == [1]
    for name in ARRAY_FIELDS:
        np.testing.assert_array_equal(getattr(alone, name), getattr(batched, name)[0])
    np.testing.assert_array_equal(paper.action_probs(one, params), paper.action_probs(as_batch(one), params)[0])


def test_a_new_mover_draws_its_target_over_the_first_member_of_each_other_group() -> None:
    from hand_worlds import hand_world

    from social_party_env.core.state import LISTENING, MOVING, SPEAKING, pick_target_groups

    # groups 1 (slots 2-5, consecutive) and 2 (slot 6): one key column each, slots 2 and 6
    one = hand_world([MOVING, SPEAKING, LISTENING, LISTENING, LISTENING, LISTENING, SPEAKING],
                     groups=[0, 0, 1, 1, 1, 1, 2])
    for seed in range(40):
        keys = np.random.default_rng(seed).random((1, 7))[0]
        expected = 1 if keys[2] > keys[6] else 2
        assert pick_target_groups(one, np.array([0]), np.random.default_rng(seed)).tolist() == [expected]


def test_errors_of_the_batch_name_the_numbers() -> None:
    from social_party_env.core.state import pad_worlds

    params = WorldParams()
    worlds = [world.initial(LAYOUTS[k], params, np.random.default_rng(k)) for k in (0, 1)]
    sizes = [w.n_agents for w in worlds]
    exact = pad_worlds(worlds, max(sizes))  # exactly the largest party's slots: no padding needed
    assert exact.actions.shape == (2, max(sizes))
    single = world.initial_batch([LAYOUTS[3]], params, [np.random.default_rng(0)], 30)
    assert single.actions.shape == (1, 30)
    small = min(sizes) - 1
    with pytest.raises(ValueError, match=rf"party 0 has {sizes[0]} slots, more than the batch's {small}"):
        pad_worlds(worlds, small)
    with pytest.raises(ValueError, match="a batch of 2 parties needs as many generators, got 1"):
        PartyRandom.of(exact, [np.random.default_rng(0)])


def test_a_party_cut_from_a_padded_batch_computes_its_own_view() -> None:
    from social_party_env.core import attentive
    from social_party_env.core.state import as_batch

    params = WorldParams(scenario="dynamic", rules="attentive")
    batch = world.initial_batch([LAYOUTS[0], LAYOUTS[1]], params, [np.random.default_rng(0)] * 2, 40)
    assert batch.view.holder.shape == (2, 40)  # the batch's view is computed ...
    cut = party(batch, 1)  # ... but a party of fewer slots gets its own
    assert cut.view.holder.shape == (cut.n_agents,)
    np.testing.assert_array_equal(cut.view.holder, batch.view.holder[1, : cut.n_agents])
    join_points = np.random.default_rng(3).normal(size=(cut.n_agents, 2))
    walking = np.zeros(cut.n_agents, dtype=np.int64)
    walking[0] = 6  # MOVING, with a target: it looks at its join point
    mover = party(as_batch(cut), 0)
    mover = world.World(**{**{n: getattr(mover, n) for n in ARRAY_FIELDS}, "t": mover.t,
                           "actions": np.where(walking == 6, 6, cut.actions),
                           "move_targets": np.where(walking == 6, 0, cut.move_targets)})
    targets = attentive.gaze_targets(mover, join_points)
    np.testing.assert_array_equal(targets[0], join_points[0])
    np.testing.assert_array_equal(targets, attentive.gaze_targets(as_batch(mover), join_points[None])[0])
