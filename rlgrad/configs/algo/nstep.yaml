# @package _global_
# N-step actor-critic: A2C's update every N steps, bootstrapping from V(s_N) where the episode
# did not end (N=1 fully online; large N approaches Monte Carlo). What differs from algo=a2c:
# longer rollouts, plain n-step returns (gae_lambda 1), a lower lr and fewer envs.
defaults:
  - /schema/algo/nstep@algo
  - _self_

algo:
  name: nstep
  lr: 0.0015
  n_steps: 10
  gae_lambda: 1.0

env:
  num_envs: 8
