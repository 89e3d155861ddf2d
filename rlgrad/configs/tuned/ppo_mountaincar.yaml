# @package _global_
# rl-baselines3-zoo's hyperparams/ppo.yml MountainCar-v0, as is: normalize (observations and
# rewards), 16 envs x 16 steps, minibatches of 64, 4 epochs, GAE 0.98, gamma 0.99, 1M steps.
model:
  normalize_obs: true
algo:
  normalize_reward: true
  n_steps: 16
  gae_lambda: 0.98
  gamma: 0.99
  n_epochs: 4
  entropy_coef: 0.0
env:
  num_envs: 16
total_steps: 1000000
