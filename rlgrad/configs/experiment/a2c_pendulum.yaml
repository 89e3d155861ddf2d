# @package _global_
# A shorter A2C run on Pendulum-v1: env=pendulum's preset (gSDE, gamma 0.98, normalization, linear
# lr) with the first version's 8 envs x 8 steps and 200k steps, about 16 s on 2 cores (docs/environments.md).
defaults:
  - override /env: pendulum
  - override /algo: a2c

algo:
  n_steps: 8

env:
  num_envs: 8

total_steps: 200000
eval:
  every_steps: 20000
  episodes: 10
