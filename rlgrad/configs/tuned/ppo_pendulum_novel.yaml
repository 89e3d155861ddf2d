# @package _global_
# Recurrent PPO on Pendulum without its angular velocity, from rl-zoo's hyperparams/ppo_lstm.yml
# PendulumNoVel-v1: 4 envs x 1024 steps, minibatches of 128 rows (sb3-contrib's default), 10 epochs,
# GAE 0.95, gamma 0.9, lr 1e-3, clip 0.2, gSDE with new noise every 4 steps, no entropy bonus,
# 100k steps; the zoo's policy (an LSTM of 64 units for the actor and one for the critic, then a
# ReLU layer of 64 each, torch's default initialization) and its reward normalization, with
# VecNormalize's order: each rollout's rewards scaled by statistics that include its own returns
# (algo.reward_stats_first). The minibatch is one 128-step piece of one env's sequence, replayed
# from the state the env held before it (algo.sequence_length). Two deviations, tuned on seeds
# 100-104 (docs/recurrent.md): a linear learning rate (with the constant one the evaluations still
# swing at the end: seed 101 at -183, -453, -233 at 60k, 80k, 100k) and raw observations (cos and
# sin are within [-1, 1] already; with the zoo's normalized ones the mean was -191, worst -234,
# with raw ones -176, worst -196).
model:
  recurrent: lstm
  recurrent_hidden: 64
  hidden: [64]
  activation: relu
  init: default
  sde: true
  sde_sample_freq: 4
algo:
  n_steps: 1024
  batch_size: 128
  sequence_length: 128
  gae_lambda: 0.95
  gamma: 0.9
  n_epochs: 10
  entropy_coef: 0.0
  lr: 0.001
  lr_schedule: linear
  clip_range: 0.2
  normalize_reward: true
  reward_stats_first: true
env:
  num_envs: 4
total_steps: 100000
