"""PettingZoo conformance, determinism, pickling, vector wrappers and bad input."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    seed_test,
    state_test,
)

from social_party_env import Layout, social_party_v0
from tests.conftest import data_dir, with_dataset_sources

SCENARIOS = ["static", "dynamic"]


def small_layouts() -> list[Layout]:
    """Two hand-made scenes of different sizes (5 and 8 people)."""
    a = Layout([[0, 0], [1, 0], [0.5, 0.8], [4, 4], [5, 4]], [0.5, 2.6, -1.6, 0.0, np.pi], [0, 0, 0, 1, 1])
    b = Layout(
        [[0, 0], [0.9, 0], [0, 0.9], [0.9, 0.9], [3, 0], [3.8, 0], [6, 6], [6, 6]],
        [0.8, 2.4, -0.8, -2.4, 0.0, np.pi, 1.0, 1.0],
        [0, 0, 0, 0, 1, 1, 2, 3],
    )
    return [a, b]


LAYOUT_SOURCES = with_dataset_sources(["procedural", "custom"])  # data-set cases skip without the data


def make(source: str, **kwargs):
    layouts = small_layouts() if source == "custom" else source
    return social_party_v0.parallel_env(layouts=layouts, data_dir=data_dir(), **kwargs)


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("source", LAYOUT_SOURCES)
def test_pettingzoo_api(scenario: str, source: str) -> None:
    parallel_api_test(make(source, scenario=scenario, max_cycles=40), num_cycles=60)
    aec = social_party_v0.env(
        scenario=scenario, layouts=small_layouts() if source == "custom" else source, data_dir=data_dir(), max_cycles=40
    )
    api_test(aec, num_cycles=60)


@pytest.mark.parametrize("observation_format", ["flat", "dict"])
def test_pettingzoo_api_fixed_slots(observation_format: str) -> None:
    """parallel_env(pad_agents=True) passes PettingZoo's test too, in both observation formats."""
    env = make("custom", max_cycles=25, pad_agents=True, observation_format=observation_format)
    parallel_api_test(env, num_cycles=40)
    observations, infos = env.reset(seed=3)
    assert sorted(observations) == sorted(env.possible_agents) == sorted(infos)


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_seed_tests(scenario: str) -> None:
    seed_test(lambda **kw: social_party_v0.env(scenario=scenario, max_cycles=30, **kw), num_cycles=20)
    parallel_seed_test(lambda **kw: social_party_v0.parallel_env(scenario=scenario, max_cycles=30, **kw), num_cycles=20)


def test_max_cycles_and_state() -> None:
    class FixedSize:  # max_cycles_test compares per-agent counts: use one fixed-size layout
        @staticmethod
        def parallel_env(**kw):
            return social_party_v0.parallel_env(layouts=small_layouts()[:1], **kw)

        @staticmethod
        def env(**kw):
            return social_party_v0.env(layouts=small_layouts()[:1], **kw)

    max_cycles_test(FixedSize)
    state_test(social_party_v0.env(max_cycles=30), social_party_v0.parallel_env(max_cycles=30), num_cycles=20)


def test_metadata_and_registration() -> None:
    import pettingzoo

    meta = social_party_v0.metadata
    assert meta["name"] == "social_party_v0" and meta["is_parallelizable"]
    assert set(meta["render_modes"]) == {"human", "rgb_array"} and meta["render_fps"] > 0
    env = pettingzoo.make("parallel", "SocialParty-v0", scenario="dynamic")
    assert env.scenario == "dynamic"
    assert social_party_v0.parallel_env().render_mode is None


def run_episode(env, seed: int, policy: str = "expert") -> list:
    obs, infos = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    record = [{a: o.copy() for a, o in obs.items()}]
    while env.agents:
        if policy == "expert":
            actions = {a: infos[a]["expert_action"] for a in env.agents}
        else:
            actions = {a: int(rng.integers(env.n_actions)) for a in env.agents}
        obs, rewards, _, _, infos = env.step(actions)
        record.append(({a: o.copy() for a, o in obs.items()}, dict(rewards), {a: dict(i) for a, i in infos.items()}))
    return record


def assert_same_episode(first: list, second: list) -> None:
    assert len(first) == len(second)
    for x, y in zip(first, second):
        x_obs, y_obs = (x, y) if isinstance(x, dict) else (x[0], y[0])
        assert x_obs.keys() == y_obs.keys()
        for a in x_obs:
            np.testing.assert_array_equal(x_obs[a], y_obs[a])
        if not isinstance(x, dict):
            assert x[1] == y[1] and x[2] == y[2]


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_whole_episode_determinism(scenario: str) -> None:
    env_a = social_party_v0.parallel_env(scenario=scenario, max_cycles=120)
    env_b = social_party_v0.parallel_env(scenario=scenario, max_cycles=120)
    for policy in ("expert", "random"):
        assert_same_episode(run_episode(env_a, 7, policy), run_episode(env_b, 7, policy))
    # a different seed gives a different episode
    other = run_episode(env_b, 8)
    same = run_episode(env_a, 7)
    assert any(
        not np.array_equal(same[-1][0][a], other[-1][0][a]) for a in set(same[-1][0]) & set(other[-1][0])
    ) or set(same[-1][0]) != set(other[-1][0])


def test_pickle_round_trip_continues_identically() -> None:
    env = social_party_v0.parallel_env(scenario="dynamic", max_cycles=60)
    obs, infos = env.reset(seed=3)
    for _ in range(10):
        obs, _, _, _, infos = env.step({a: infos[a]["expert_action"] for a in env.agents})
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(20):
        actions = {a: infos[a]["expert_action"] for a in env.agents}
        obs, rewards, _, _, infos = env.step(actions)
        obs_c, rewards_c, _, _, infos_c = clone.step(actions)
        assert rewards == rewards_c and infos == infos_c
        for a in obs:
            np.testing.assert_array_equal(obs[a], obs_c[a])


def test_spaces_cached_and_observations_in_space() -> None:
    env = social_party_v0.parallel_env(scenario="dynamic")
    assert env.observation_space("guest_0") is env.observation_space("guest_0")
    assert env.action_space("guest_3") is env.action_space("guest_3")
    assert env.observation_space("guest_0").shape == (12 * 15 * (4 + 7) + 15 * 7 + 12,)
    obs, infos = env.reset(seed=0)
    for a in env.agents:
        assert env.observation_space(a).contains(obs[a])
        assert set(infos[a]) == {"group_id", "expert_action"}
        assert all(isinstance(v, int) for v in infos[a].values())
    assert env.state_space.contains(env.state())


def test_dict_observation_format() -> None:
    env = social_party_v0.parallel_env(observation_format="dict")
    obs, _ = env.reset(seed=0)
    flat_env = social_party_v0.parallel_env()
    flat, _ = flat_env.reset(seed=0)
    for a in env.agents:
        assert env.observation_space(a).contains(obs[a])
        split = flat_env.observation_layout.split(flat[a])
        for name, value in split._asdict().items():
            np.testing.assert_array_equal(obs[a][name], value)


def test_layout_option_and_mixed_sizes() -> None:
    env = social_party_v0.parallel_env(layouts=small_layouts())
    assert env.possible_agents == [f"guest_{i}" for i in range(8)]
    env.reset(seed=0, options={"layout": 0})
    assert env.agents == env.possible_agents[:5]
    env.reset(options={"layout": 1})
    assert len(env.agents) == 8 and env.layout_index == 1


def test_supersuit_vector_env_mixed_sizes() -> None:
    ss = pytest.importorskip("supersuit", reason="supersuit not installed")
    from social_party_env.wrappers import pad_agents_v0

    env = social_party_v0.parallel_env(layouts=small_layouts(), max_cycles=20)
    # pad_agents_v0, not black_death_v3: people are absent from reset on, and SuperSuit 3.11's
    # black death ends an episode only when terminated AND truncated (ours truncate)
    env = pad_agents_v0(env)
    vec = ss.pettingzoo_env_to_vec_env_v1(env)
    vec = ss.concat_vec_envs_v1(vec, 2, num_cpus=0, base_class="gymnasium")
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (2 * 8, env.observation_space(env.possible_agents[0]).shape[0])
    rng = np.random.default_rng(0)
    for _ in range(45):  # crosses episode ends: the vector env resets itself
        obs, rewards, terms, truncs, infos = vec.step(rng.integers(0, 6, size=obs.shape[0]))
        assert np.isfinite(obs).all() and rewards.shape == (16,)
        assert len(infos) == 16 and all("present" in i for i in infos)
    vec.close()


def test_bad_input_is_a_clear_error_and_env_stays_usable() -> None:
    env = social_party_v0.parallel_env(max_cycles=5)
    obs, infos = env.reset(seed=0)
    good = {a: infos[a]["expert_action"] for a in env.agents}
    first = env.agents[0]
    with pytest.raises(ValueError, match="out of range"):
        env.step({**good, first: 6})
    with pytest.raises(TypeError, match="must be an integer"):
        env.step({**good, first: 1.5})
    with pytest.raises(TypeError, match="must be an integer"):
        env.step({**good, first: "speak"})
    with pytest.raises(KeyError, match="unknown agent"):
        env.step({**good, "bob": 0})
    with pytest.raises(KeyError, match="missing action"):
        env.step({a: v for a, v in good.items() if a != first})
    with pytest.raises(TypeError, match="dict"):
        env.step([0, 1])
    assert env.world.t == 0  # nothing was applied
    env.step({**good, first: np.int64(1)})  # numpy integers are fine
    while env.agents:
        env.step({a: 1 for a in env.agents})
    with pytest.raises(RuntimeError, match="episode is over"):
        env.step(good)
    env.reset(seed=1)  # usable again
    with pytest.raises(ValueError, match="unknown scenario"):
        social_party_v0.parallel_env(scenario="chaotic")
    with pytest.raises(ValueError, match="unknown layout|layout"):
        social_party_v0.parallel_env(layouts="no_such_source")
    with pytest.raises(ValueError, match="n_neighbours"):
        social_party_v0.parallel_env(n_neighbours=0)
    with pytest.raises(ValueError, match="history"):
        social_party_v0.parallel_env(history=0)
    with pytest.raises(ValueError, match="reward"):
        social_party_v0.parallel_env(reward="money")
    with pytest.raises(ValueError, match="layout"):
        env.reset(options={"layout": 10**9})


def test_render_modes() -> None:
    import warnings

    from pettingzoo.test import render_test

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # no display here: human mode warns once
        render_test(lambda **kw: social_party_v0.env(max_cycles=10, **kw))
    env = social_party_v0.parallel_env(render_mode="rgb_array", max_cycles=5)
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    pickle.loads(pickle.dumps(env))  # a rendering env still pickles


# --------------------------------------------------------------------------- user mistakes


def test_reset_options_and_params_of_the_wrong_kind_say_so() -> None:
    env = social_party_v0.parallel_env()
    with pytest.raises(TypeError, match="reset\\(options=...\\) takes a dict"):
        env.reset(seed=0, options=3)
    with pytest.warns(UserWarning, match="unknown key\\(s\\) \\['layot'\\]"):
        env.reset(seed=0, options={"layot": 3})  # ignored, but not silently
    with pytest.raises(TypeError, match="params must be a WorldParams"):
        social_party_v0.parallel_env(params={"p_move": 0.2})
    with pytest.raises(TypeError, match="pad_agents must be True or False"):
        social_party_v0.parallel_env(pad_agents="yes")
    vector = social_party_v0.vector_env(num_envs=2)
    with pytest.raises(TypeError, match="reset\\(options=...\\) takes a dict"):
        vector.reset(options=5)


def test_each_agent_has_its_own_spaces() -> None:
    """Seeding one agent's action space leaves the others' streams alone (as in PettingZoo's envs)."""
    env = social_party_v0.parallel_env()
    env.reset(seed=0)
    assert env.action_space("guest_0") is not env.action_space("guest_1")
    assert env.action_space("guest_0") == env.action_space("guest_1")
    env.action_space("guest_0").seed(1)
    env.action_space("guest_1").seed(2)
    first = [env.action_space("guest_0").sample() for _ in range(20)]
    env.action_space("guest_0").seed(1)
    assert [env.action_space("guest_0").sample() for _ in range(20)] == first


def test_padded_env_refuses_unknown_agents_and_non_dicts() -> None:
    env = social_party_v0.parallel_env(pad_agents=True)
    env.reset(seed=0)
    with pytest.raises(KeyError, match="unknown agent name\\(s\\) \\['gest_0'\\]"):
        env.step({**{a: 0 for a in env.agents}, "gest_0": 1})
    with pytest.raises(TypeError, match="expects a dict"):
        env.step([0] * len(env.agents))


def test_dict_observations_flatten_to_the_flat_ones() -> None:
    flat_env, dict_env = social_party_v0.parallel_env(), social_party_v0.parallel_env(observation_format="dict")
    flat, _ = flat_env.reset(seed=3)
    named, _ = dict_env.reset(seed=3)
    assert np.array_equal(dict_env.observation_layout.flatten(named["guest_0"]), flat["guest_0"])
    with pytest.raises(ValueError, match="lacks \\['mask'\\]"):
        dict_env.observation_layout.flatten({k: v for k, v in named["guest_0"].items() if k != "mask"})


def test_vector_env_flags_cover_absent_slots_and_mistakes_are_named() -> None:
    vector = social_party_v0.vector_env(num_envs=2, max_cycles=2)
    _, info = vector.reset(seed=0)
    assert not info["present"].all()  # a party smaller than max_agents: absent slots exist
    for _ in range(2):
        _, _, terminations, truncations, info = vector.step(info["expert_action"])
    assert truncations.all() and not terminations.any()  # both parties ended, on every slot
    assert np.array_equal(info["final_obs"], info["final_observation"])
    huge = np.full((2, vector.max_agents), 2**63, dtype=np.uint64)
    with pytest.raises(ValueError, match="action 9223372036854775808 of party 0, slot 0"):
        vector.step(huge)
    with pytest.raises(ValueError, match="needs backend='torch'"):
        social_party_v0.vector_env(num_envs=2, device="cuda")
    vector.close()
    with pytest.raises(RuntimeError, match="after close"):
        vector.step(info["expert_action"])


def test_the_dict_space_flattens_to_the_flat_observation() -> None:
    """The Dict space keeps the flat layout's field order (Gymnasium sorts a plain dict's
    keys, which put ``mask`` first), so ``spaces.flatten`` of a dict observation is the flat
    observation and ``observation_layout.split`` labels its fields right."""
    from gymnasium import spaces

    dict_env = social_party_v0.parallel_env(observation_format="dict")
    flat_env = social_party_v0.parallel_env()
    dict_obs, _ = dict_env.reset(seed=3)
    flat_obs, _ = flat_env.reset(seed=3)
    agent = dict_env.agents[0]
    assert list(dict_env.observation_space(agent).spaces) == list(dict_env.observation_layout.slices)
    assert np.array_equal(spaces.flatten(dict_env.observation_space(agent), dict_obs[agent]), flat_obs[agent])
