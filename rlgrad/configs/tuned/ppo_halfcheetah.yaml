# @package _global_
# rl-baselines3-zoo's hyperparams/ppo.yml HalfCheetah-v3 (rlgrad runs v5), as is: normalize
# (observations and rewards), 1 env x 512 steps, minibatches of 64, 20 epochs, lr 2.0633e-5, clip
# 0.1, GAE 0.92, gamma 0.98, entropy 4.01762e-4, value 0.58096, max_grad_norm 0.8; separate
# 256-256 ReLU actor and critic networks with torch's initialization (ortho_init False) and an
# initial log-std of -2; 1M steps.
model:
  normalize_obs: true
  hidden: [256, 256]
  activation: relu
  init: default
  log_std_init: -2
algo:
  normalize_reward: true
  n_steps: 512
  batch_size: 64
  n_epochs: 20
  lr: 2.0633e-5
  clip_range: 0.1
  gae_lambda: 0.92
  gamma: 0.98
  entropy_coef: 0.000401762
  value_coef: 0.58096
  max_grad_norm: 0.8
env:
  num_envs: 1
total_steps: 1000000
