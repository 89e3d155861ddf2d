# @package _global_
# CleanRL's ppo_continuous_action.py defaults (the source of the 2,382.9 reference on Hopper-v4),
# not rl-baselines3-zoo's Hopper-v3 settings: those (1 env x 512 steps, minibatches of 32, lr
# 9.8e-5, gamma 0.999, 256-256 ReLU, log-std -2) stood near 1,000 and then fell, ending at 569 on
# seeds 0-2 (docs/algorithms/ppo.md). So: normalize (observations and rewards, clipped at 10), 1
# env x 2048 steps, minibatches of 64, 10 epochs, lr 3e-4 annealed linearly, clip 0.2 with the
# value prediction clipped at 0.2 too, gamma 0.99, GAE 0.95, no entropy bonus, max_grad_norm 0.5;
# separate 64-64 tanh actor and critic networks, orthogonal initialization, initial log-std 0;
# 1M steps. Where it differs from CleanRL: the value loss is SB3's (G - V_clipped)^2 at
# value_coef 0.5, not CleanRL's 0.5 * max of the clipped and unclipped squares, and the
# normalization statistics are updated once per rollout. Checked on seed 201 (3,516.7 at 1M), then
# seeds 0-2: 2,766.4, 3,529.9, 3,607.8; on the current code 3,273.1, 3,212.6, 3,567.4
# (docs/algorithms/ppo.md).
model:
  normalize_obs: true
  hidden: [64, 64]
  activation: tanh
  init: orthogonal
  log_std_init: 0.0
algo:
  normalize_reward: true
  reward_stats_first: true
  n_steps: 2048
  batch_size: 64
  n_epochs: 10
  lr: 3.0e-4
  lr_schedule: linear
  clip_range: 0.2
  clip_range_vf: 0.2
  gae_lambda: 0.95
  gamma: 0.99
  entropy_coef: 0.0
  value_coef: 0.5
  max_grad_norm: 0.5
env:
  num_envs: 1
total_steps: 1000000
