# @package _global_
# Recurrent PPO on CartPole without velocities: rl-zoo's hyperparams/ppo_lstm.yml CartPoleNoVel-v1
# with two deviations, 16 envs instead of 8 and gamma 0.99 instead of 0.98. So 16 envs x 32 steps,
# minibatches of the zoo's 256 rows (8 whole env sequences, two per epoch), 20 epochs, GAE 0.8,
# lr lin_0.001, clip_range lin_0.2, no entropy bonus, 100k steps. The policy of the zoo's published
# CartPoleNoVel-v1 agent: an LSTM of 64 units for the actor and another for the critic
# (enable_critic_lstm), then one ReLU layer of 64 each (net_arch pi=[64], vf=[64]), torch's default
# initialization (ortho_init False), observations normalized (norm_obs, not norm_reward).
# Why: the runs that miss 475 drive the cart off the track (|x| > 2.4) with the pole upright; a
# longer horizon and twice the data per update fix more of them. On seeds 201-216 (chosen on
# 201-208) these settings ended >= 475 on 14 of 16, the zoo's as they are on 7; on seeds 0-4 and
# 10-14 on 7 of 10, the zoo's also on 7. Re-measured on the current code (Adam's fused kernel rounds
# differently), seeds 0-4, 10-14 and 209-216: 11 of 18 (docs/recurrent.md). With fewer than 8 envs, name a
# batch_size that divides the rollout: algo.batch_size=128 with env.num_envs=4.
model:
  recurrent: lstm
  recurrent_hidden: 64
  hidden: [64]
  activation: relu
  init: default
  normalize_obs: true
algo:
  n_steps: 32
  batch_size: 256
  gae_lambda: 0.8
  gamma: 0.99
  n_epochs: 20
  entropy_coef: 0.0
  lr: 0.001
  lr_schedule: linear
  clip_range: 0.2
  clip_range_schedule: linear
env:
  num_envs: 16
total_steps: 100000
