# @package _global_
# N-step actor-critic: A2C's update every N steps, bootstrapping from V(s_N) where the episode
# did not end (N=1 fully online; large N approaches Monte Carlo). gae_lambda 1: plain n-step returns.
algo:
  name: nstep
  lr: 0.0015
  gamma: 0.99
  optimizer: rmsprop
  max_grad_norm: 0.5
  n_steps: 10
  gae_lambda: 1.0
  value_coef: 0.5
  entropy_coef: 0.0
  normalize_advantages: false
  reward_scale: 0.1

env:
  num_envs: 8
