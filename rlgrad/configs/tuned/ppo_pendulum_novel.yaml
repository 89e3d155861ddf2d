# @package _global_
# Recurrent PPO on Pendulum without its angular velocity, from rl-zoo's hyperparams/ppo_lstm.yml
# PendulumNoVel-v1: 4 envs, 10 epochs, GAE 0.95, gamma 0.9, lr 1e-3, clip 0.2, gSDE with new noise
# every 4 steps, no entropy bonus, 100k steps; the zoo's policy (an LSTM of 64 units for the actor
# and one for the critic, then a ReLU layer of 64 each, torch's default initialization) and its
# normalize=True (observations and rewards). Deviation, tuned on seeds 100-104: rollouts of 256
# steps for the zoo's 1024, each env's 256-step sequence one minibatch (4 per epoch). With the
# zoo's 1024 steps and 64-row minibatches (algo.sequence_length=64) seeds 101 and 103 ended at
# -576 and -673, with these -461 and -495 (docs/recurrent.md).
model:
  recurrent: lstm
  recurrent_hidden: 64
  hidden: [64]
  activation: relu
  init: default
  normalize_obs: true
  sde: true
  sde_sample_freq: 4
algo:
  n_steps: 256
  batch_size: 256
  gae_lambda: 0.95
  gamma: 0.9
  n_epochs: 10
  entropy_coef: 0.0
  lr: 0.001
  clip_range: 0.2
  normalize_reward: true
env:
  num_envs: 4
total_steps: 100000
