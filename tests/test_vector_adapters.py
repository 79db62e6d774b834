"""The library adapters over ``vector_env``: SB3's ``PartySlotsVecEnv`` and TorchRL's ``SocialPartyTorchRLEnv``.

Each is checked against the vector env itself (stepped with the same actions), whose
parties ``test_batch_core`` / the vector env tests check against ``parallel_env``.
"""

from __future__ import annotations

import numpy as np
import pytest

from social_party_env import social_party_v0

SMALL = {"history": 2, "max_cycles": 4}


def _random_actions(rng: np.random.Generator, shape: tuple[int, ...], n_actions: int) -> np.ndarray:
    return rng.integers(n_actions, size=shape)


# --- Stable-Baselines3 ----------------------------------------------------------------------


@pytest.fixture
def sb3_vec_env():
    pytest.importorskip("stable_baselines3", reason="SB3 is not installed (pip install -e '.[sb3]')")
    from social_party_env.sb3_vec_env import sb3_vec_env

    return sb3_vec_env


def test_sb3_spaces_shapes_and_dtypes(sb3_vec_env) -> None:
    vec = sb3_vec_env(3, **SMALL)
    M = vec.max_agents
    assert vec.num_envs == 3 * M
    vec.seed(0)
    observations = vec.reset()
    assert observations.shape == (3 * M, *vec.observation_space.shape) and observations.dtype == np.float32
    assert len(vec.reset_infos) == vec.num_envs
    rng = np.random.default_rng(0)
    for _ in range(2 * SMALL["max_cycles"]):
        actions = _random_actions(rng, (vec.num_envs,), vec.action_space.n)
        observations, rewards, dones, infos = vec.step(actions)
        assert observations.shape == (vec.num_envs, *vec.observation_space.shape)
        assert observations.dtype == np.float32 and rewards.dtype == np.float32 and dones.dtype == bool
        assert rewards.shape == dones.shape == (vec.num_envs,) and len(infos) == vec.num_envs
        assert all(vec.observation_space.contains(row) for row in observations)
        assert all(isinstance(info["present"], bool) for info in infos)


def test_sb3_slots_follow_the_vector_env(sb3_vec_env) -> None:
    """Slot b * M + i is slot i of party b, bit for bit, across an episode's end."""
    from social_party_env.sb3_vec_env import PartySlotsVecEnv

    vec = PartySlotsVecEnv(social_party_v0.vector_env(num_envs=2, **SMALL))
    reference = social_party_v0.vector_env(num_envs=2, **SMALL)
    assert vec.seed(7) == [7 + index // vec.max_agents for index in range(vec.num_envs)]
    observations = vec.reset()
    expected, infos = reference.reset(seed=7)
    np.testing.assert_array_equal(observations, expected.reshape(vec.num_envs, -1))
    assert [info["present"] for info in vec.reset_infos] == infos["present"].reshape(-1).tolist()
    rng = np.random.default_rng(1)
    ended_once = False
    for _ in range(SMALL["max_cycles"] + 2):
        acted_present = infos["present"].reshape(-1)
        actions = _random_actions(rng, (2, vec.max_agents), vec.action_space.n)
        observations, rewards, dones, slot_infos = vec.step(actions.reshape(-1))
        expected, expected_rewards, _, _, infos = reference.step(actions)
        np.testing.assert_array_equal(observations, expected.reshape(vec.num_envs, -1))
        np.testing.assert_array_equal(rewards, expected_rewards.reshape(-1).astype(np.float32))
        np.testing.assert_array_equal(vec.last_step_present, acted_present)
        present = np.array([info["present"] for info in slot_infos])
        np.testing.assert_array_equal(present, infos["present"].reshape(-1))
        assert not observations[~present].any()  # absent slots: zero observations ...
        assert not rewards[~acted_present].any()  # ... and reward 0
        if dones.any():
            ended_once = True
            final = infos["final_observation"].reshape(vec.num_envs, -1)
            assert dones.tolist() == np.repeat(infos["_final_observation"], vec.max_agents).tolist()
            for index in np.flatnonzero(dones):
                if acted_present[index]:
                    np.testing.assert_array_equal(slot_infos[index]["terminal_observation"], final[index])
                    assert slot_infos[index]["TimeLimit.truncated"] is True
                else:
                    assert "terminal_observation" not in slot_infos[index]  # nobody to bootstrap
    assert ended_once


def test_sb3_attributes_methods_and_bad_input(sb3_vec_env) -> None:
    from social_party_env.sb3_vec_env import PartySlotsVecEnv

    vec = sb3_vec_env(2, **SMALL)
    assert vec.get_attr("max_cycles") == [SMALL["max_cycles"]] * vec.num_envs
    assert vec.get_attr("n_actions", indices=[0, vec.max_agents]) == [6, 6]
    assert vec.env_is_wrapped(object) == [False] * vec.num_envs
    vec.set_attr("max_cycles", 3)
    assert vec.vector_env.max_cycles == 3
    with pytest.raises(ValueError, match="share one vector env"):
        vec.set_attr("max_cycles", 5, indices=[0])
    with pytest.raises(ValueError, match="max_cycles must be an integer"):
        vec.set_attr("max_cycles", 0)
    for fixed in ("num_envs", "history", "layouts"):  # fixed when built: set, they would do nothing or break it
        with pytest.raises(AttributeError, match=f"{fixed} is fixed when it is built"):
            vec.set_attr(fixed, 3)
    vec.set_attr("my_tag", "run-7")  # a name of the user's own, set and set again
    vec.set_attr("my_tag", "run-8")
    assert vec.get_attr("my_tag") == ["run-8"] * vec.num_envs and vec.vector_env.max_cycles == 3
    vec.set_attr("reward_mode", "none")  # read at every step
    with pytest.raises(ValueError, match="reward_mode must be one of"):
        vec.set_attr("reward_mode", "dense")
    vec.set_attr("reward_mode", "expert")
    vec.reset()
    with pytest.raises(ValueError, match="one action per slot"):
        vec.step(np.zeros(5, dtype=np.int64))
    with pytest.raises(TypeError, match="integers"):
        vec.step(np.zeros(vec.num_envs))  # float actions: the vector env's own message
    assert vec.env_method("close", indices=[1, 2]) == [None, None]
    with pytest.raises(ValueError, match="backend='numpy'"):
        PartySlotsVecEnv(social_party_v0.vector_env(num_envs=1, backend="torch", **SMALL))
    with pytest.raises(TypeError, match="vector_env"):
        PartySlotsVecEnv(social_party_v0.parallel_env(pad_agents=True))


def test_sb3_ppo_trains_on_present_slots_only(sb3_vec_env) -> None:
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import Logger

    from social_party_env.sb3_vec_env import PresentSlotsRolloutBuffer, evaluate_present

    vec = sb3_vec_env(2, **SMALL)
    model = PPO("MlpPolicy", vec, n_steps=6, batch_size=42, n_epochs=1, seed=0, device="cpu",
                rollout_buffer_class=PresentSlotsRolloutBuffer, rollout_buffer_kwargs={"vec_env": vec},
                policy_kwargs={"net_arch": [16]})
    model.set_logger(Logger(folder=None, output_formats=[]))  # no empty SB3 log folder in /tmp
    model.learn(total_timesteps=2 * 6 * vec.num_envs)
    buffer = model.rollout_buffer
    present = buffer.swap_and_flatten(buffer.present)[:, 0]
    assert 0 < present.sum() < present.size  # procedural parties leave some of the 14 slots empty
    # an observation is all zeros exactly where nobody acted (own actions are one-hot otherwise)
    np.testing.assert_array_equal(buffer.observations.any(axis=-1), present)
    sampled = [samples.observations.numpy() for samples in buffer.get(batch_size=10)]
    assert sum(len(batch) for batch in sampled) == present.sum()
    assert all(batch.any(axis=-1).all() for batch in sampled)  # minibatches of present slots only
    scores = [evaluate_present(model, vec, n_eval_episodes=10, seed=3) for _ in range(2)]
    assert scores[0] == scores[1] and 0.0 < scores[0][0] <= SMALL["max_cycles"]


def test_sb3_rollout_buffer_needs_the_adapter(sb3_vec_env) -> None:
    from gymnasium import spaces

    from social_party_env.sb3_vec_env import PresentSlotsRolloutBuffer

    with pytest.raises(TypeError, match="PartySlotsVecEnv"):
        PresentSlotsRolloutBuffer(4, spaces.Box(0, 1, (2,)), spaces.Discrete(2), vec_env=object())


# --- TorchRL ------------------------------------------------------------------------------


@pytest.fixture
def torchrl_env():
    pytest.importorskip("torchrl", reason="TorchRL is not installed (pip install -e '.[torchrl]')")
    from social_party_env.torchrl_env import SocialPartyTorchRLEnv

    return SocialPartyTorchRLEnv


@pytest.mark.parametrize("categorical", [True, False])
def test_torchrl_check_env_specs(torchrl_env, categorical: bool) -> None:
    from torchrl.envs.utils import check_env_specs

    env = torchrl_env(num_envs=3, categorical_actions=categorical, **SMALL)
    check_env_specs(env, seed=0)
    assert env.vector_env.backend == "numpy"  # the default on a CPU
    assert env.batch_size == (3,)
    assert env.observation_spec["agents", "observation"].shape == (3, env.max_agents, env.vector_env.observation_layout.size)
    assert env.observation_spec["agents", "mask"].shape == (3, env.max_agents)
    assert env.full_reward_spec["agents", "reward"].shape == (3, env.max_agents, 1)
    assert env.full_done_spec["done"].shape == (3, 1)


def _expert(td):
    """Deterministic actions: the expert's, from the infos."""
    td.set(("agents", "action"), td.get(("agents", "info", "expert_action")).clone())
    return td


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_torchrl_rollout_masks_empty_slots_and_follows_the_vector_env(torchrl_env, backend: str) -> None:
    env = torchrl_env(num_envs=2, backend=backend, **SMALL)
    assert env.vector_env.backend == backend
    env.set_seed(11)
    steps = 2 * SMALL["max_cycles"] + 1
    rollout = env.rollout(steps, policy=_expert, break_when_any_done=False)
    assert rollout.batch_size == (2, steps)

    reference = social_party_v0.vector_env(num_envs=2, **SMALL)
    observations, infos = reference.reset(seed=11)
    for t in range(steps):
        step = rollout[:, t]
        np.testing.assert_array_equal(step["agents", "observation"].numpy(), observations)
        np.testing.assert_array_equal(step["agents", "mask"].numpy(), infos["present"])
        np.testing.assert_array_equal(step["agents", "action"].numpy(), infos["expert_action"])
        mask = infos["present"]
        observations, rewards, _, _, infos = reference.step(step["agents", "action"].numpy())
        nxt = step["next"]
        np.testing.assert_array_equal(nxt["agents", "reward"][..., 0].numpy(), rewards.astype(np.float32))
        ended = infos.get("_final_observation", np.zeros(2, dtype=bool))
        np.testing.assert_array_equal(nxt["done"][:, 0].numpy(), ended)
        expected_next = np.where(ended[:, None, None], infos.get("final_observation", observations), observations)
        np.testing.assert_array_equal(nxt["agents", "observation"].numpy(), expected_next)
        np.testing.assert_array_equal(nxt["agents", "mask"].numpy(), np.where(ended[:, None], mask, infos["present"]))
    mask = rollout["agents", "mask"]
    assert (~mask).any() and mask.any()  # empty slots really are False, not all ones
    assert not rollout["agents", "observation"][~mask].any()
    assert not rollout["next", "agents", "reward"][~mask].any()
    assert rollout["next", "done"].sum() == 4  # both parties ended twice, and went on
    assert rollout["next", "agents", "reward"][mask].mean() > 0.8  # the expert earns its own reward


def test_torchrl_seeding_repeats_and_partial_reset_mid_episode_restarts_that_party(torchrl_env) -> None:
    import torch

    first, second = torchrl_env(num_envs=2, **SMALL), torchrl_env(num_envs=2, **SMALL)
    first.set_seed(4)
    second.set_seed(4)
    a = first.rollout(6, policy=_expert, break_when_any_done=False)
    b = second.rollout(6, policy=_expert, break_when_any_done=False)
    assert torch.equal(a["next", "agents", "observation"], b["next", "agents", "observation"])
    td = first.reset()
    first.rollout(3, policy=_expert, break_when_any_done=False, auto_reset=False, tensordict=td)
    kept = first.vector_env.world.t.copy()
    first.reset(td.set("_reset", torch.tensor([[True], [False]])))
    assert first.vector_env.world.t.tolist() == [0, kept[1]]  # party 0 restarted, party 1 went on
    with pytest.raises(ValueError, match="backend='torch'"):
        torchrl_env(num_envs=1, device="meta", backend="numpy")


def test_torchrl_collector(torchrl_env) -> None:
    from torchrl.collectors import Collector

    env = torchrl_env(num_envs=2, **SMALL)
    env.set_seed(0)
    collector = Collector(env, None, frames_per_batch=12, total_frames=24, auto_register_policy_transforms=False)
    batches = list(collector)
    collector.shutdown()
    assert len(batches) == 2 and batches[0].batch_size == (2, 6)
    for batch in batches:
        mask = batch["agents", "mask"]
        assert not batch["next", "agents", "reward"][~mask].any()
    assert sum(int(batch["next", "done"].sum()) for batch in batches) == 6  # 12 steps a party, 4 per episode


def test_sb3_seed_and_size_mistakes_are_named() -> None:
    pytest.importorskip("stable_baselines3")
    from social_party_env.sb3_vec_env import sb3_vec_env

    vec = sb3_vec_env(num_parties=2)
    for bad in (1.5, "3", -1, True):
        with pytest.raises(ValueError, match="non-negative integer"):
            vec.seed(bad)
    with pytest.raises(ValueError, match="num_parties must be an integer >= 1"):
        sb3_vec_env(num_parties=0)
    with pytest.raises(TypeError, match="give num_parties"):
        sb3_vec_env(num_envs=4)


def test_torchrl_env_names_a_device_torch_does_not_know() -> None:
    pytest.importorskip("torchrl")
    from social_party_env.torchrl_env import SocialPartyTorchRLEnv

    with pytest.raises(ValueError, match="device='gpu' is not a torch device"):
        SocialPartyTorchRLEnv(device="gpu")
