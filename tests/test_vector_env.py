"""``social_party_v0.vector_env``: many parties as one batch, each equal to its own parallel_env."""

from __future__ import annotations

import numpy as np
import pytest

from social_party_env import social_party_v0

BACKENDS = ["numpy", pytest.param("torch", marks=pytest.mark.filterwarnings("ignore"))]


def _as_numpy(value):
    return value.cpu().numpy() if hasattr(value, "cpu") else np.asarray(value)


def _mixed_actions(rng, info, shape, n_actions):
    random = rng.integers(0, n_actions, shape)
    return np.where(rng.random(shape) < 0.7, _as_numpy(info["expert_action"]), random)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("rules,scenario", [("paper", "static"), ("paper", "dynamic"), ("attentive", "dynamic")])
def test_party_b_is_parallel_env_seeded_s_plus_b_bit_for_bit(backend, rules, scenario) -> None:
    if backend == "torch":
        pytest.importorskip("torch")
    B, seed, cycles = 3, 21, 25
    vector = social_party_v0.vector_env(B, scenario=scenario, rules=rules, max_cycles=cycles, backend=backend)
    observations, info = vector.reset(seed=seed)
    singles = [social_party_v0.parallel_env(scenario=scenario, rules=rules, max_cycles=cycles) for _ in range(B)]
    alone = [env.reset(seed=seed + b) for b, env in enumerate(singles)]
    rng = np.random.default_rng(0)
    finals = 0
    for _ in range(2 * cycles + 5):  # across two auto-resets
        for b, env in enumerate(singles):
            obs_b, info_b = alone[b]
            for k, agent in enumerate(env.agents):
                np.testing.assert_array_equal(_as_numpy(observations[b, k]), obs_b[agent])
                assert int(info["expert_action"][b, k]) == info_b[agent]["expert_action"]
                assert int(info["group_id"][b, k]) == info_b[agent]["group_id"]
            assert not _as_numpy(info["present"][b, len(env.agents):]).any()
        actions = _mixed_actions(rng, info, (B, vector.max_agents), vector.n_actions)
        observations, rewards, terminations, truncations, info = vector.step(actions)
        for b, env in enumerate(singles):
            obs_b, rew_b, _, trunc_b, info_b = env.step({a: int(actions[b, k]) for k, a in enumerate(env.agents)})
            expected = np.array([rew_b[a] for a in rew_b])
            got = _as_numpy(rewards[b, : expected.size])
            np.testing.assert_array_equal(got, expected.astype(got.dtype))
            assert _as_numpy(truncations[b, : expected.size]).tolist() == [trunc_b[a] for a in trunc_b]
            if not env.agents:  # the party restarted in the batch; its final observation is kept
                finals += 1
                assert bool(info["_final_observation"][b])
                for k, agent in enumerate(obs_b):
                    np.testing.assert_array_equal(_as_numpy(info["final_observation"][b, k]), obs_b[agent])
                obs_b, info_b = env.reset()
            alone[b] = (obs_b, info_b)
    assert finals == 2 * B


def test_a_party_does_not_depend_on_the_batch_size_or_on_absent_slots() -> None:
    small, large = social_party_v0.vector_env(2, max_cycles=30), social_party_v0.vector_env(5, max_cycles=30)
    (obs_s, info_s), (obs_l, info_l) = small.reset(seed=4), large.reset(seed=4)
    rng = np.random.default_rng(1)
    for _ in range(40):
        np.testing.assert_array_equal(obs_s, obs_l[:2])
        actions = np.zeros((5, large.max_agents), dtype=np.int64)
        actions[:2] = _mixed_actions(rng, info_s, (2, small.max_agents), small.n_actions)
        # whatever absent slots are given changes nothing
        absent = ~info_l["present"]
        actions[absent] = rng.integers(0, large.n_actions, int(absent.sum()))
        obs_s, rew_s, _, _, info_s = small.step(actions[:2])
        obs_l, rew_l, _, _, info_l = large.step(actions)
        np.testing.assert_array_equal(rew_s, rew_l[:2])
        # rewards are the step's (the episode that acted); observations the coming step's
        assert (rew_l[absent] == 0).all() and (obs_l[~info_l["present"]] == 0).all()


def test_bad_actions_and_arguments_get_clear_errors() -> None:
    vector = social_party_v0.vector_env(2)
    with pytest.raises(RuntimeError, match="before reset"):
        vector.step(np.zeros((2, vector.max_agents), dtype=np.int64))
    vector.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(num_envs, max_agents\)"):
        vector.step(np.zeros((2, 3), dtype=np.int64))
    with pytest.raises(TypeError, match="integers"):
        vector.step(np.zeros((2, vector.max_agents)))
    bad = np.zeros((2, vector.max_agents), dtype=np.int64)
    bad[1, 0] = 9
    with pytest.raises(ValueError, match="party 1, slot 0 is out of range"):
        vector.step(bad)
    bad[1, 0] = vector.n_actions  # one past the last action
    with pytest.raises(ValueError, match=rf"out of range.*actions 0 \.\. {vector.n_actions - 1}\b"):
        vector.step(bad)
    with pytest.raises(TypeError, match=rf"integers in \[0, {vector.n_actions - 1}\]"):
        vector.step(np.zeros((2, vector.max_agents)))
    present = np.asarray(vector.reset(seed=1)[1]["present"])
    absent = ~present
    bad[absent] = 99  # what absent slots are given is ignored
    bad[present] = 0
    _, _, _, _, info = vector.step(bad)
    assert absent.any() and (info["group_id"][absent] == -1).all() and (info["expert_action"][absent] == 0).all()
    with pytest.raises(ValueError, match="bool mask of shape"):
        vector.reset(options={"parties": np.array([True])})  # a bool mask of the wrong shape
    vector.step(np.zeros((2, vector.max_agents), dtype=np.int64))  # still usable
    vector.close()
    with pytest.raises(RuntimeError, match=r"after close\(\)"):
        vector.step(np.zeros((2, vector.max_agents), dtype=np.int64))
    social_party_v0.vector_env(2, backend="numpy", device="cpu")  # the one device NumPy has
    with pytest.raises(ValueError, match="backend='torch'"):
        social_party_v0.vector_env(2, backend="numpy", device="cuda")
    with pytest.raises(ValueError, match="num_envs"):
        social_party_v0.vector_env(0)
    with pytest.raises(ValueError, match="backend"):
        social_party_v0.vector_env(2, backend="jax")
    with pytest.raises(TypeError, match="render_mode"):
        social_party_v0.vector_env(2, render_mode="rgb_array")


def test_spaces_follow_gymnasium_vector_conventions() -> None:
    vector = social_party_v0.vector_env(3, scenario="dynamic")
    observations, info = vector.reset(seed=0)
    assert vector.observation_space.shape == observations.shape == (3, vector.max_agents, vector.observation_layout.size)
    assert vector.action_space.shape == (3, vector.max_agents) and vector.single_action_space.n == 7
    assert observations.dtype == np.float32 and vector.observation_space.contains(observations)
    assert set(info) == {"present", "group_id", "expert_action"}
    assert info["present"].dtype == bool and info["present"].shape == (3, vector.max_agents)


def test_torch_cuda_backend_equals_numpy() -> None:
    torch = pytest.importorskip("torch")
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device on this machine")
    numpy_env = social_party_v0.vector_env(4, scenario="dynamic", max_cycles=20)
    cuda_env = social_party_v0.vector_env(4, scenario="dynamic", max_cycles=20, backend="torch", device="cuda")
    (obs_n, info_n), (obs_c, info_c) = numpy_env.reset(seed=2), cuda_env.reset(seed=2)
    for _ in range(30):
        assert obs_c.device.type == "cuda"
        np.testing.assert_array_equal(_as_numpy(obs_c), obs_n)
        obs_n, _, _, _, info_n = numpy_env.step(info_n["expert_action"])
        obs_c, _, _, _, info_c = cuda_env.step(info_c["expert_action"])


def test_a_device_torch_cannot_use_is_a_clear_error() -> None:
    torch = pytest.importorskip("torch")
    with pytest.raises(ValueError, match="not a torch device"):
        social_party_v0.vector_env(2, backend="torch", device="tpu")
    if not torch.cuda.is_available():  # at construction, naming the fix, not torch's assertion at reset
        with pytest.raises(ValueError, match=r"sees no CUDA device .* use device='cpu'"):
            social_party_v0.vector_env(2, backend="torch", device="cuda")


def test_resetting_some_parties_restarts_them_as_parallel_env_reset_does() -> None:
    vector = social_party_v0.vector_env(3, max_cycles=50)
    observations, info = vector.reset(seed=8)
    singles = [social_party_v0.parallel_env(max_cycles=50) for _ in range(3)]
    alone = [env.reset(seed=8 + b) for b, env in enumerate(singles)]
    for _ in range(7):
        actions = _as_numpy(info["expert_action"])
        observations, _, _, _, info = vector.step(actions)
        alone = [env.step({a: int(actions[b, k]) for k, a in enumerate(env.agents)})[::4] for b, env in enumerate(singles)]
    final_groups = info["group_id"].copy()
    observations, info = vector.reset(options={"parties": np.array([False, True, False])})
    alone[1] = singles[1].reset()  # party 1 restarts, continuing its generators
    for _ in range(5):
        for b, env in enumerate(singles):
            for k, agent in enumerate(env.agents):
                np.testing.assert_array_equal(observations[b, k], alone[b][0][agent])
        actions = _as_numpy(info["expert_action"])
        observations, _, _, _, info = vector.step(actions)
        alone = [env.step({a: int(actions[b, k]) for k, a in enumerate(env.agents)})[::4] for b, env in enumerate(singles)]
    assert final_groups.shape == info["group_id"].shape
    with pytest.raises(ValueError, match="bool mask of shape"):
        vector.reset(options={"parties": [1, 0]})


def test_the_final_info_is_the_ended_episodes() -> None:
    vector = social_party_v0.vector_env(2, max_cycles=5)
    _, info = vector.reset(seed=3)
    for _ in range(5):
        before = info
        _, _, _, truncations, info = vector.step(info["expert_action"])
    assert truncations[before["present"]].all() and info["_final_info"].all()
    np.testing.assert_array_equal(info["final_info"]["present"], before["present"])


@pytest.mark.parametrize("backend", BACKENDS)
def test_seeded_and_layout_resets_of_some_or_all_parties_are_parallel_env_resets(backend) -> None:
    """``reset(seed=s, options={"parties": mask, "layout": k})`` restarts party b (masked) as
    ``parallel_env().reset(seed=s + b, options={"layout": k})``; the others go on. The layout
    option alone applies to every party."""
    if backend == "torch":
        pytest.importorskip("torch")
    vector = social_party_v0.vector_env(3, max_cycles=50, backend=backend)
    _, info = vector.reset(seed=2, options={"layout": 11})
    assert vector.layout_indices.tolist() == [11, 11, 11]
    for _ in range(3):
        _, _, _, _, info = vector.step(info["expert_action"])
    observations, info = vector.reset(seed=40, options={"parties": np.array([True, False, True]), "layout": 5})
    assert vector.layout_indices.tolist() == [5, 11, 5]
    for b in (0, 2):
        env = social_party_v0.parallel_env(max_cycles=50)
        alone, alone_info = env.reset(seed=40 + b, options={"layout": 5})
        for step in range(3):
            for k, agent in enumerate(env.agents):
                np.testing.assert_array_equal(_as_numpy(observations[b, k]), alone[agent])
                assert int(info["expert_action"][b, k]) == alone_info[agent]["expert_action"]
            if step < 2:
                actions = _as_numpy(info["expert_action"])
                observations, _, _, _, info = vector.step(actions)
                alone, _, _, _, alone_info = env.step({a: int(actions[b, k]) for k, a in enumerate(env.agents)})
        observations, info = vector.reset(seed=40, options={"parties": np.array([True, False, True]), "layout": 5})


@pytest.mark.parametrize("backend", BACKENDS)
def test_the_step_arrays_types_rewards_and_gymnasium_names(backend) -> None:
    """Rewards are floats (zeros with ``reward="none"``), terminations and truncations bools,
    and the ended episodes' observations are under Gymnasium 1.1's name ``final_obs`` as well."""
    if backend == "torch":
        torch = pytest.importorskip("torch")
    for reward in ("expert", "none"):
        vector = social_party_v0.vector_env(2, max_cycles=3, reward=reward, backend=backend)
        _, info = vector.reset(seed=1)
        for _ in range(3):
            _, rewards, terminations, truncations, info = vector.step(info["expert_action"])
        kinds = [_as_numpy(x).dtype.kind for x in (rewards, terminations, truncations)]
        assert kinds == ["f", "b", "b"]
        if backend == "torch":
            assert rewards.dtype == torch.float32
        assert (_as_numpy(rewards) == 0).all() == (reward == "none")
        assert info["final_obs"] is info["final_observation"] and info["_final_obs"] is info["_final_observation"]
        assert _as_numpy(info["_final_obs"]).all()
