# @package _global_
# Distributed A2C: algo.workers processes, each stepping its own env.num_envs envs (so a run steps
# workers * num_envs envs). sync: every update all-reduces the gradients, the replicas stay
# identical (torch.distributed; also under torchrun, whose world size replaces algo.workers).
# async: Hogwild updates of one model in shared memory (one machine). The A2C keys are algo=a2c's.
algo:
  name: da2c
  workers: 2
  mode: sync            # sync | async
  lr: 0.002
  gamma: 0.99
  optimizer: rmsprop
  max_grad_norm: 0.5
  n_steps: 5
  gae_lambda: 0.95
  value_coef: 0.5
  entropy_coef: 0.0
  normalize_advantages: false   # true normalizes within each worker's batch
  reward_scale: 0.1

env:
  num_envs: 8           # per worker: 2 workers step as many envs as algo=a2c's 16
