# @package _global_
# A2C: synchronous advantage actor-critic over env.num_envs envs, an update every n_steps.
# Its keys and defaults are the schema's (rlgrad/algos/a2c.py ActorCriticConfig), tuned for
# time-to-solve on CartPole-v1 (benchmarks/time_to_solve.py; docs/algorithms/a2c.md):
# RMSprop 2e-3, n_steps 5, GAE 0.95, reward_scale 0.1, 16 envs.
defaults:
  - /schema/algo/a2c@algo
  - _self_

algo:
  name: a2c
