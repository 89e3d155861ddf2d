# @package _global_
# Recurrent PPO on CartPole without velocities: rl-zoo's hyperparams/ppo_lstm.yml CartPoleNoVel-v1,
# as is. 8 envs x 32 steps, the whole 256-row rollout as one minibatch (8 whole env sequences),
# 20 epochs, gamma 0.98, GAE 0.8, lr lin_0.001, clip_range lin_0.2, no entropy bonus, 100k steps.
# The policy of the zoo's published CartPoleNoVel-v1 agent: an LSTM of 64 units for the actor and
# another for the critic (enable_critic_lstm), then one ReLU layer of 64 each (net_arch pi=[64],
# vf=[64]), torch's default initialization (ortho_init False), observations normalized (norm_obs,
# not norm_reward). On tuning seeds 101-108 these settings ended at a mean of 468.5 (worst 384.1);
# the earlier preset's GRU and 16 envs (picked on seeds 101-102) at 392.5 (worst 143.0), with
# gamma 0.99 beside them 445.2, the zoo's with gamma 0.99 449.2 (docs/recurrent.md).
model:
  recurrent: lstm
  recurrent_hidden: 64
  hidden: [64]
  activation: relu
  init: default
  normalize_obs: true
algo:
  n_steps: 32
  batch_size: ${rlgrad.product:${algo.n_steps},${env.num_envs},${parallel.workers}}
  gae_lambda: 0.8
  gamma: 0.98
  n_epochs: 20
  entropy_coef: 0.0
  lr: 0.001
  lr_schedule: linear
  clip_range: 0.2
  clip_range_schedule: linear
env:
  num_envs: 8
total_steps: 100000
