# @package _global_
# A2C with a Gaussian policy on Pendulum-v1: a shorter horizon (gamma 0.9) and longer rollouts
# than CartPole's defaults. 200k steps take about 20 s on 2 cores (README "Benchmarks").
defaults:
  - override /env: pendulum
  - override /algo: a2c

algo:
  gamma: 0.9
  n_steps: 8

env:
  num_envs: 8

total_steps: 200000
eval:
  every_steps: 20000
  episodes: 10
