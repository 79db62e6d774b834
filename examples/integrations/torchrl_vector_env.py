"""TorchRL on the native vector env (docs/integrations.md, "The native adapters")."""

from torchrl.envs.utils import check_env_specs

from social_party_env.torchrl_env import SocialPartyTorchRLEnv

env = SocialPartyTorchRLEnv(num_envs=4, max_cycles=50, device="cpu")  # or device="cuda"
check_env_specs(env)
env.set_seed(0)  # party b: seed 0 + b, as parallel_env(seed=0 + b)
rollout = env.rollout(60, break_when_any_done=False)  # random actions; parties restart after 50 steps
print(rollout["agents", "observation"].shape)  # (4 parties, 60 steps, 14 slots, 1902)
mask = rollout["agents", "mask"]  # the presence mask: False on empty slots
print(f"{int(mask[:, 0].sum())} people in 4 parties, {int(rollout['next', 'done'].sum())} episode ends")
assert not rollout["next", "agents", "reward"][~mask].any()  # empty slots earn nothing
