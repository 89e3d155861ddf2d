# @package _global_
# Distributed A2C (the book's chapter 5 name): algo=a2c run by parallel.workers processes, each
# stepping its own env.num_envs envs. It is a preset: the algorithm is A2C (same keys and
# defaults), the layout is parallel=sync (parallel=async: Hogwild). algo.workers / algo.mode are
# kept as aliases of parallel.workers / parallel.mode.
defaults:
  - /schema/algo/da2c@algo
  - override /parallel: sync
  - _self_

algo:
  name: da2c

env:
  num_envs: 8           # per worker: 2 workers step as many envs as algo=a2c's 16
