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


def test_padding_slots_stay_inert_and_a_wrong_number_of_generators_is_refused() -> None:
    params = WorldParams(scenario="dynamic")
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
    assert not batch.view.same_group[pad].any() and not batch.view.participant[pad].any()
    with pytest.raises(ValueError, match="needs as many generators"):
        world.transition(batch, batch.actions, params, rngs[:1])
