"""Tianshou 2.1: one DQN shared by every guest slot, through Tianshou's PettingZoo wrapper."""

import torch
from pettingzoo.utils import parallel_to_aec
from tianshou.algorithm import DQN, MultiAgentOffPolicyAlgorithm
from tianshou.algorithm.modelfree.dqn import DiscreteQLearningPolicy
from tianshou.algorithm.optim import AdamOptimizerFactory
from tianshou.data import Collector, VectorReplayBuffer
from tianshou.env import DummyVectorEnv, PettingZooEnv
from tianshou.utils.net.common import Net
from tianshou.utils.torch_utils import policy_within_training_step

from social_party_env import social_party_v0


def make_env() -> PettingZooEnv:
    # Tianshou steps AEC envs with a fixed agent list: pad the party's slots
    return PettingZooEnv(parallel_to_aec(social_party_v0.parallel_env(max_cycles=20, pad_agents=True)))


if __name__ == "__main__":
    env = make_env()
    torch.manual_seed(0)
    net = Net(state_shape=env.observation_space.shape, action_shape=env.action_space.n, hidden_sizes=[64])
    policy = DiscreteQLearningPolicy(model=net, action_space=env.action_space, eps_training=0.1)
    dqn = DQN(policy=policy, optim=AdamOptimizerFactory(lr=1e-3), gamma=0.8, target_update_freq=100)
    # several agent ids may share one algorithm: parameter sharing over all slots
    algorithm = MultiAgentOffPolicyAlgorithm(algorithms=[dqn] * len(env.agents), env=env)
    envs = DummyVectorEnv([make_env for _ in range(2)])
    collector = Collector(algorithm, envs, VectorReplayBuffer(20_000, len(envs)), exploration_noise=True)
    envs.seed(0)  # copy k is seeded with 0 + k
    collector.reset()
    for _round in range(2):  # collect, then a few gradient steps on the shared Q-network
        stats = collector.collect(n_step=560)  # one episode of each copy: 2 x 14 slots x 20 steps
        with policy_within_training_step(algorithm.policy):  # what Tianshou's trainers do
            for _ in range(5):
                algorithm.update(buffer=collector.buffer, sample_size=256)
    print(f"{len(collector.buffer)} agent turns in the buffer, last round {stats.n_collected_episodes} episode(s)")
