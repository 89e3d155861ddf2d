# @package _global_
# A2C: synchronous advantage actor-critic over env.num_envs envs, an update every n_steps.
# Tuned for time-to-solve on CartPole-v1 (benchmarks/time_to_solve.py; README "Benchmarks").
algo:
  name: a2c
  lr: 0.002
  gamma: 0.99
  optimizer: rmsprop
  max_grad_norm: 0.5
  n_steps: 5
  gae_lambda: 0.95
  value_coef: 0.5
  entropy_coef: 0.0
  normalize_advantages: false
  reward_scale: 0.1   # keeps V(s) near 1: the shared trunk learns far faster than with raw returns

env:
  num_envs: 16
