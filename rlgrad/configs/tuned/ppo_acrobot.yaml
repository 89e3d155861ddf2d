# @package _global_
# rl-baselines3-zoo's hyperparams/ppo.yml Acrobot-v1, as is: normalize (observations and rewards),
# 16 envs x 256 steps, minibatches of 64 (SB3's default), 4 epochs, GAE 0.94, gamma 0.99, 1M steps.
model:
  normalize_obs: true
algo:
  normalize_reward: true
  n_steps: 256
  gae_lambda: 0.94
  gamma: 0.99
  n_epochs: 4
  entropy_coef: 0.0
env:
  num_envs: 16
total_steps: 1000000
