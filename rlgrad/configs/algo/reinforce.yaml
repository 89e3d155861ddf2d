# @package _global_
# REINFORCE with the book's CartPole settings (rlgrad/algos/reinforce.py ReinforceConfig: Adam, lr 0.0009,
# gamma 0.99, one episode per update), on the book's policy-only network and one env.
defaults:
  - /schema/algo/reinforce@algo
  - override /model: mlp
  - _self_

algo:
  name: reinforce

env:
  num_envs: 1
