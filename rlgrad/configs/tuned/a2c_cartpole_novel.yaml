# @package _global_
# Recurrent A2C on CartPole without velocities: A2C's CartPole settings (16 envs x 5 steps,
# RMSprop 2e-3 decaying linearly, GAE 0.95, the shared 64-64 tanh trunk) with a GRU of 64 units
# before the trunk and normalized observations (the pole's angle moves by hundredths of a radian a
# step: the velocity the GRU must infer). Each update backpropagates through its 5-step rollout,
# from the state every env had at the rollout's start. Seed 100: 80 at 20k steps, 500 from 40k to
# 200k (deterministic, 10 episodes every 20k; docs/recurrent.md).
model:
  recurrent: gru
  recurrent_hidden: 64
  normalize_obs: true
algo:
  lr_schedule: linear
total_steps: 200000
