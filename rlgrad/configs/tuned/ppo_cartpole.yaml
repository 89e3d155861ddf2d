# @package _global_
# rl-baselines3-zoo's hyperparams/ppo.yml CartPole-v1, as is: 8 envs x 32 steps, the whole 256-row
# rollout as one minibatch (written as the product, so it follows env.num_envs), 20 epochs,
# gamma 0.98, GAE 0.8, lr lin_0.001, clip_range lin_0.2, 100k steps.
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
