# @package _global_
# rl-baselines3-zoo's hyperparams/ppo.yml MountainCar-v0 with one deviation: 10 epochs instead of 4.
# As the zoo has it: normalize (observations and rewards), 16 envs x 16 steps, minibatches of 64,
# GAE 0.98, gamma 0.99, no entropy bonus, 1M steps. Why 10 epochs: with 4, the final policy of some
# seeds takes an extra swing from part of the start states (seeds 201-205: -101.6, -107.2, -124.5,
# -108.2, -119.0; the zoo table's seeds 0-4 averaged -113.5); with 10 each update fits the rollout
# further and the runs settle near -100 (chosen on seeds 201-203: -97.0, -117.8, -99.5; then seeds
# 0-4 in benchmarks/results/zoo_ppo.md).
model:
  normalize_obs: true
algo:
  normalize_reward: true
  n_steps: 16
  gae_lambda: 0.98
  gamma: 0.99
  n_epochs: 10
  entropy_coef: 0.0
env:
  num_envs: 16
total_steps: 1000000
