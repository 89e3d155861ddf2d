# @package _global_
# Tiny budgets for CI smoke runs: every algorithm finishes in seconds.
total_steps: 1500
log_every_steps: 250
progress: log

env:
  num_envs: 2
  max_episode_steps: 100

eval:
  every_steps: 500
  episodes: 3

checkpoint:
  every_steps: 500
  keep: 2
