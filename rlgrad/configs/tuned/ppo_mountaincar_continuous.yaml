# @package _global_
# rl-baselines3-zoo's hyperparams/ppo.yml MountainCarContinuous-v0, as is: normalize, 1 env x 8
# steps (SB3 takes the whole 8-row rollout when batch_size 256 exceeds it: so does this), 10 epochs,
# gamma 0.9999, lr 7.77e-5, entropy 0.00429, clip 0.1, GAE 0.9, max_grad_norm 5, vf_coef 0.19, gSDE
# with log_std_init -3.29 and no orthogonal init, 20k steps.
model:
  normalize_obs: true
  sde: true
  log_std_init: -3.29
  init: default
algo:
  normalize_reward: true
  n_steps: 8
  batch_size: ${rlgrad.product:${algo.n_steps},${env.num_envs},${parallel.workers}}
  gamma: 0.9999
  lr: 7.77e-5
  entropy_coef: 0.00429
  clip_range: 0.1
  n_epochs: 10
  gae_lambda: 0.9
  max_grad_norm: 5.0
  value_coef: 0.19
env:
  num_envs: 1
total_steps: 20000
