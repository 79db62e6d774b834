"""TorchRL: several padded parties stepped in worker processes by ``ParallelEnv``."""

from torchrl.envs import ParallelEnv, PettingZooWrapper

from social_party_env import social_party_v0


def make_env() -> PettingZooWrapper:
    return PettingZooWrapper(
        social_party_v0.parallel_env(max_cycles=50, pad_agents=True),
        return_state=True,
        categorical_actions=True,
    )


# ParallelEnv starts worker processes that import this file again: without the guard
# each worker would start workers of its own (RuntimeError from multiprocessing)
if __name__ == "__main__":
    envs = ParallelEnv(2, make_env)
    envs.set_seed(0)
    rollout = envs.rollout(10)  # random actions
    print(rollout["guest", "observation"].shape)  # (2 copies, 10 steps, 14 slots, 1902)
    present = rollout["guest", "info", "present"]
    print(f"{int(present[:, 0].sum())} people in {present.shape[0]} parties")
    envs.close()
