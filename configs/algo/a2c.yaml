# @package _global_
# A2C: synchronous advantage actor-critic over env.num_envs envs, an update every n_steps.
algo:
  name: a2c
  lr: 0.001
  gamma: 0.99
  optimizer: adam
  max_grad_norm: 0.5
  n_steps: 5
  gae_lambda: 1.0
  value_coef: 0.5
  entropy_coef: 0.0
  normalize_advantages: false
  reward_scale: 1.0

env:
  num_envs: 16
