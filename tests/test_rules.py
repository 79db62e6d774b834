"""The ``"attentive"`` rule set (the alternative to the paper's), measured on simulated episodes.

Each of its rules on a hand-built world: ``test_rules_attentive.py``. The paper's rules
(the default) are tested in ``test_rules_paper.py``."""

from __future__ import annotations

import numpy as np
import pytest

from social_party_env import Action, Layout, WorldParams, social_party_v0
from social_party_env.core import expert
from social_party_env.core import world as world_rules
from social_party_env.core.actions import TALKING_ACTIONS

TALKING = np.array([a in TALKING_ACTIONS for a in Action])


RULES = "attentive"


def expert_episodes(scenario: str, episodes: int = 6, steps: int = 600, seed: int = 0):
    """Yield (world before, world after) pairs from the env driven by the expert."""
    env = social_party_v0.parallel_env(scenario=scenario, max_cycles=steps, rules=RULES)
    for e in range(episodes):
        _, infos = env.reset(seed=seed + e)
        while env.agents:
            before = env.world
            env.step({a: infos[a]["expert_action"] for a in env.agents})
            infos = env._infos() if env.agents else {}
            yield e, before, env.world


def runs(sequence: np.ndarray):
    """(value, length, next value) of each maximal run in a 1-D sequence; the last run has next=-1."""
    change = np.flatnonzero(np.diff(sequence)) + 1
    starts = np.r_[0, change]
    ends = np.r_[change, sequence.size]
    return [(sequence[s], e - s, sequence[e] if e < sequence.size else -1, s) for s, e in zip(starts, ends)]


@pytest.mark.parametrize("scenario,minimum", [("static", 0.995), ("dynamic", 0.97)])
def test_one_talker_per_group(scenario: str, minimum: float) -> None:
    ok = total = 0
    for _, _, after in expert_episodes(scenario, episodes=4):
        view = world_rules.group_view(after)
        for g in np.unique(after.group_ids):
            members = (after.group_ids == g) & view.participant
            if members.sum() >= 2:
                total += 1
                ok += TALKING[after.actions[members]].sum() == 1
    assert total > 1000
    assert ok / total >= minimum


def test_turn_lengths_response_delays_and_distraction_rate() -> None:
    params = WorldParams(scenario="static", rules=RULES)
    actions_by_episode: dict[int, list[np.ndarray]] = {}
    eligible = distracted = 0
    for e, before, after in expert_episodes("static", episodes=8):
        actions_by_episode.setdefault(e, [before.actions]).append(after.actions)
        view = world_rules.group_view(before)
        holder = view.holder
        addressee = np.zeros(before.n_agents, bool)
        addressing = (holder >= 0) & np.isin(before.actions[np.maximum(holder, 0)], (3, 4))
        addressee[before.partner[holder[addressing]]] = True
        can = (
            (before.actions == Action.LISTENING)
            & (before.steps_in_action >= params.distraction_onset_steps)
            & (view.n_others > 0)
            & ~addressee
            & (holder != np.arange(before.n_agents))
        )
        eligible += can.sum()
        distracted += (can & (after.actions == Action.DISTRACTED)).sum()
    turns, delays, responses = [], [], []
    for seq in actions_by_episode.values():
        history = np.array(seq)
        for agent in range(history.shape[1]):
            for value, length, nxt, start in runs(history[:, agent]):
                if start == 0 or nxt == -1:
                    continue  # runs cut by the episode's start or end
                if value == Action.SPEAKING and nxt in (3, 4):
                    turns.append(length)
                elif value in (3, 4) and nxt == Action.LISTENING:
                    delays.append(length)
                elif value == Action.RESPONDING and nxt == Action.SPEAKING:
                    responses.append(length)
    # durations are round(mean * (1 + 0.1 N(0, 1))): mean ~ mean, sd ~ 0.1 mean
    assert abs(np.mean(turns) - params.speak_steps) < 0.3 and 0.6 < np.std(turns) < 1.4
    assert abs(np.mean(delays) - params.response_delay_steps) < 0.3
    assert abs(np.mean(responses) - params.respond_steps) < 0.3
    rate = distracted / eligible
    assert eligible > 2000 and abs(rate - params.p_distract) < 0.015


def test_dynamic_agents_move_join_and_change_group_only_on_arrival() -> None:
    joins = moves = 0
    for _, before, after in expert_episodes("dynamic", episodes=4):
        changed = after.group_ids != before.group_ids
        moves += (after.actions == Action.MOVING).sum()
        # a group id changes only for a mover that just arrived at its target group
        assert np.all(after.actions[changed] == Action.MOVING)
        # ... its target (or it set off this very step, already at the joining spot)
        set_off_now = before.actions[changed] != Action.MOVING
        assert np.all((before.move_targets[changed] == after.group_ids[changed]) | set_off_now)
        assert np.all(after.move_targets[changed] == -1)
        joins += changed.sum()
        # nobody walks in the static sense: non-movers keep their place
        still = (after.actions != Action.MOVING)
        np.testing.assert_array_equal(after.positions[still], before.positions[still])
    assert moves > 50 and joins >= 5


def test_static_scenario_nobody_moves() -> None:
    for _, before, after in expert_episodes("static", episodes=2, steps=200):
        np.testing.assert_array_equal(after.positions, before.positions)
        np.testing.assert_array_equal(after.group_ids, before.group_ids)


def test_any_joint_action_is_well_defined_no_nan() -> None:
    # people on the same spot, a lone person, and random actions: never NaN
    layout = Layout(
        [[0, 0], [0, 0], [0, 0], [1, 0], [5, 5], [5, 5]],
        [0.0, 0.0, np.pi, np.pi / 2, 0.0, np.pi],
        [0, 0, 0, 0, 1, 2],
    )
    for scenario in ("static", "dynamic"):
        params = WorldParams(scenario=scenario, rules=RULES)
        rng = np.random.default_rng(0)
        world = world_rules.initial(layout, params, rng)
        for _ in range(400):
            probs = expert.action_probs(world, params)
            assert np.all(probs >= 0) and np.allclose(probs.sum(axis=1), 1.0)
            world = world_rules.transition(world, rng.integers(0, params.n_actions, layout.n_agents), params, rng)
            assert np.isfinite(world.positions).all() and np.isfinite(world.gazes).all()
            np.testing.assert_allclose(np.linalg.norm(world.gazes, axis=1), 1.0, atol=1e-9)


def test_lone_person_is_distracted_and_listeners_look_at_the_speaker() -> None:
    layout = Layout([[0, 0], [1.2, 0], [0.6, 1.0], [8, 8]], [0.0, np.pi, -np.pi / 2, 0.0], [0, 0, 0, 1])
    params = WorldParams(scenario="static", rules=RULES, p_distract=0.0)
    rng = np.random.default_rng(1)
    world = world_rules.initial(layout, params, rng)
    for _ in range(30):
        world = world_rules.transition(world, expert.Expert().act(world, params, rng), params, rng)
    # then wait until the current speaker has held the floor for a few steps
    for _ in range(100):  # bounded: a broken rule fails here instead of hanging
        if ((world.actions[:3] == Action.SPEAKING) & (world.steps_in_action[:3] >= 4)).any():
            break
        world = world_rules.transition(world, expert.Expert().act(world, params, rng), params, rng)
    else:
        pytest.fail("no speaker held the floor for 4 steps within 100 steps")
    assert world.actions[3] == Action.DISTRACTED
    speaker = int(np.flatnonzero(world.actions[:3] == Action.SPEAKING)[0])
    for listener in np.flatnonzero(world.actions[:3] == Action.LISTENING):
        to_speaker = world.positions[speaker] - world.positions[listener]
        cos = world.gazes[listener] @ to_speaker / np.linalg.norm(to_speaker)
        assert cos > 0.9  # gaze has turned toward the talker


def test_expert_reward_is_probability_of_taken_action() -> None:
    env = social_party_v0.parallel_env(max_cycles=20, rules=RULES)
    _, infos = env.reset(seed=0)
    probs = env.expert_action_probs()
    actions = {a: infos[a]["expert_action"] for a in env.agents}
    _, rewards, _, _, _ = env.step(actions)
    for i, a in enumerate(rewards):
        assert rewards[a] == pytest.approx(probs[i, actions[a]])
        assert rewards[a] > 0
    none = social_party_v0.parallel_env(max_cycles=5, reward="none")
    _, infos = none.reset(seed=0)
    _, rewards, _, _, _ = none.step({a: 2 for a in none.agents})
    assert set(rewards.values()) == {0.0}
