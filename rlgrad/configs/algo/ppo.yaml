# @package _global_
# PPO (Schulman et al. 2017): its keys and defaults are the schema's (rlgrad/algos/ppo.py PPOConfig,
# Stable-Baselines3's PPO defaults: Adam 3e-4 with eps 1e-5, 10 epochs, minibatches of 64, clip 0.2,
# GAE 0.95, advantages normalized per minibatch). 8 envs x 256 steps: SB3's 2048-row rollout.
# The network is SB3's MlpPolicy for PPO, which the zoo's settings were tuned with: separate 64-64
# tanh actor and critic networks, each with its own linear head.
defaults:
  - /schema/algo/ppo@algo
  - _self_

model:
  shared: false
  critic_hidden: []

algo:
  name: ppo

env:
  num_envs: 8
