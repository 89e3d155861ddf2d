# @package _global_
# Recurrent PPO on Pendulum without its angular velocity, from rl-zoo's hyperparams/ppo_lstm.yml
# PendulumNoVel-v1: 4 envs x 1024 steps, 10 epochs, GAE 0.95, gamma 0.9, lr 1e-3, clip 0.2, gSDE
# with new noise every 4 steps, 100k steps. The zoo's minibatches of 64 rows cut its sequences;
# rlgrad's hold whole env sequences, so 1024 rows (one env's sequence: 4 steps an epoch). An LSTM
# of 64 units for the actor and one for the critic, then the 64-64 tanh trunks of algo=ppo.
# Not yet a preset that learns: seed 100 ended at -935 after 100k steps (docs/recurrent.md).
model:
  recurrent: lstm
  recurrent_hidden: 64
  sde: true
  sde_sample_freq: 4
algo:
  n_steps: 1024
  batch_size: 1024
  gae_lambda: 0.95
  gamma: 0.9
  n_epochs: 10
  entropy_coef: 0.0
  lr: 0.001
  clip_range: 0.2
env:
  num_envs: 4
total_steps: 100000
