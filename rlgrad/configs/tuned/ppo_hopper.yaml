# @package _global_
# rl-baselines3-zoo's hyperparams/ppo.yml Hopper-v3 (rlgrad runs v5), as is: normalize
# (observations and rewards), 1 env x 512 steps, minibatches of 32, 5 epochs, lr 9.80828e-5, clip
# 0.2, GAE 0.99, gamma 0.999, entropy 2.29519e-3, value 0.835671, max_grad_norm 0.7; separate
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
  batch_size: 32
  n_epochs: 5
  lr: 9.80828e-5
  clip_range: 0.2
  gae_lambda: 0.99
  gamma: 0.999
  entropy_coef: 0.00229519
  value_coef: 0.835671
  max_grad_norm: 0.7
env:
  num_envs: 1
total_steps: 1000000
