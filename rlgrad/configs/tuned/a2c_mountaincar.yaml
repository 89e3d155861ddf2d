# @package _global_
# A2C on MountainCar-v0: the zoo's recipe (normalize: observations and rewards, 16 envs, 1M steps).
# Own check, 2 seeds: -100.7 and -100.0 (deterministic, 20 episodes) at 1M steps; without the
# normalization the car never learns to swing up (every episode -200).
model:
  normalize_obs: true
algo:
  normalize_reward: true
  reward_scale: 1.0   # the normalization scales the rewards already
total_steps: 1000000
