# @package _global_
# REINFORCE with the book's CartPole settings (Adam, lr 0.0009, gamma 0.99, one episode per update).
defaults:
  - override /model: mlp

algo:
  name: reinforce
  lr: 0.0009
  gamma: 0.99
  optimizer: adam
  max_grad_norm: null
  episodes_per_update: 1
  returns: reward_to_go     # reward_to_go | book
  normalize_returns: false

env:
  num_envs: 1
