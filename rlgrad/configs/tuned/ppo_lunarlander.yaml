# @package _global_
# rl-baselines3-zoo's hyperparams/ppo.yml LunarLander-v2 (rlgrad runs v3), as is: 16 envs x 1024
# steps, minibatches of 64, 4 epochs, GAE 0.98, gamma 0.999, entropy 0.01, 1M steps.
algo:
  n_steps: 1024
  batch_size: 64
  gae_lambda: 0.98
  gamma: 0.999
  n_epochs: 4
  entropy_coef: 0.01
env:
  num_envs: 16
total_steps: 1000000
