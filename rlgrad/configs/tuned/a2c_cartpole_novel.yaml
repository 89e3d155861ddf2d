# @package _global_
# Recurrent A2C on CartPole without velocities: A2C's CartPole settings (16 envs x 5 steps,
# RMSprop 2e-3 decaying linearly, GAE 0.95) with a GRU of 64 units before the shared trunk. Each
# update backpropagates through its 5-step rollout, from the state every env had at its start.
model:
  recurrent: gru
  recurrent_hidden: 64
algo:
  lr_schedule: linear
