# @package _global_
# rl-baselines3-zoo's hyperparams/ppo.yml Pendulum-v1, as is: 4 envs x 1024 steps, minibatches of
# 64, 10 epochs, GAE 0.95, gamma 0.9, lr 1e-3, clip 0.2, gSDE with new noise every 4 steps, 100k steps.
model:
  sde: true
  sde_sample_freq: 4
algo:
  n_steps: 1024
  gae_lambda: 0.95
  gamma: 0.9
  n_epochs: 10
  entropy_coef: 0.0
  lr: 0.001
  clip_range: 0.2
env:
  num_envs: 4
total_steps: 100000
