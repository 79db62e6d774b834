"""Stable-Baselines3 on the native vector env (docs/integrations.md, "The native adapters")."""

from stable_baselines3 import PPO
from stable_baselines3.common.logger import Logger

from social_party_env.sb3_vec_env import PresentSlotsRolloutBuffer, evaluate_present, sb3_vec_env

if __name__ == "__main__":
    max_cycles = 20
    vec = sb3_vec_env(num_parties=2, max_cycles=max_cycles)  # 2 parties x 14 slots = 28 SB3 envs
    model = PPO(
        "MlpPolicy", vec, n_steps=64, batch_size=448, gamma=0.8, seed=0,  # seed: party b gets 0 + b
        rollout_buffer_class=PresentSlotsRolloutBuffer,  # empty slots out of the losses
        rollout_buffer_kwargs={"vec_env": vec},
    )
    model.set_logger(Logger(folder=None, output_formats=[]))  # SB3 would leave an empty log folder in /tmp
    model.learn(total_timesteps=1_792)
    print(vec.get_attr("n_actions", indices=[0, 14]))  # one value per slot: [6, 6]
    # SB3's evaluate_policy would average empty slots (reward 0) in; this skips them
    mean, std = evaluate_present(model, vec, n_eval_episodes=20, seed=100)
    print(f"mean expert reward per present agent-step: {mean / max_cycles:.3f}")
