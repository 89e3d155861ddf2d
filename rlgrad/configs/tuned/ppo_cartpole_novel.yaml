# @package _global_
# Recurrent PPO on CartPole without velocities: rl-zoo's hyperparams/ppo_lstm.yml CartPoleNoVel-v1
# with four deviations: 16 envs instead of 8, gamma 0.99 instead of 0.98, rewards normalized
# (norm_reward; the zoo normalizes only observations) and advantages not standardized. So 16 envs x
# 32 steps, minibatches of the zoo's 256 rows (8 whole env sequences, two per epoch), 20 epochs,
# GAE 0.8, lr lin_0.001, clip_range lin_0.2, no entropy bonus, 100k steps. The policy of the zoo's
# published CartPoleNoVel-v1 agent: an LSTM of 64 units for the actor and another for the critic
# (enable_critic_lstm), then one ReLU layer of 64 each (net_arch pi=[64], vf=[64]), torch's default
# initialization (ortho_init False), observations normalized.
# Why 16 envs and gamma 0.99: the runs that miss 475 drive the cart off the track (|x| > 2.4) with
# the pole upright; a longer horizon and twice the data per update fix more of them.
# Why the rewards and advantages: with raw rewards the critic's gradient is 20-460 times the global
# clip (max_grad_norm 0.5), so every step is a clipped one; with standardized advantages a solved
# rollout's near-zero advantages are scaled up to unit noise. Either way a policy that reaches 500
# keeps taking full-size steps, and most runs that missed 475 had reached 500 and fallen back.
# Normalized rewards leave the clip mostly idle and raw advantages shrink as the policy is solved.
# Chosen on seeds 2, 12, 13 and 214 (4 of 4 >= 475, the previous settings 2 of 4). On the other 24
# of seeds 0-4, 10-14, 209-216 and 400-409 it ends >= 475 on 23 (all 28: 27, the previous settings
# 19), on fresh seeds 500-519, 600-611 and 700-719 on 47 of 52: 70 of the 76 seeds it was not
# chosen on, so about 1 run in 12 misses (docs/recurrent.md). With fewer than 8 envs, name a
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
  normalize_reward: true
  normalize_advantages: false
env:
  num_envs: 16
total_steps: 100000
