"""Stable-Baselines3 PPO on padded parties: PPO(seed=...), get_attr, and scores of present slots only."""

from stable_baselines3 import PPO
from stable_baselines3.common.logger import Logger

from social_party_env import social_party_v0
from social_party_env.sb3_tools import evaluate_present, supersuit_vec_env

if __name__ == "__main__":
    max_cycles = 20
    env = social_party_v0.parallel_env(max_cycles=max_cycles, pad_agents=True)
    vec = supersuit_vec_env(env, n_copies=2)  # 2 parties x 14 slots = 28 SB3 envs
    model = PPO("MlpPolicy", vec, n_steps=64, batch_size=448, gamma=0.8, seed=0)  # seeds the env too
    model.set_logger(Logger(folder=None, output_formats=[]))  # SB3 would leave an empty log folder in /tmp
    model.learn(total_timesteps=1_792)
    print(vec.get_attr("n_actions", indices=[0, 14]))  # one value per slot: [6, 6]
    # SB3's evaluate_policy would average padded slots (reward 0) in; this skips them
    mean, std = evaluate_present(model, vec, n_eval_episodes=20, seed=100)
    print(f"mean expert reward per present agent-step: {mean / max_cycles:.3f}")
