# @package _global_
# A2C on CartPole-v1: the learning rate decays linearly to 0 at total_steps. It solves as fast as
# with a constant rate (the rate is still 97% of itself at 15,000 steps) and stays solved: with a
# constant 2e-3, 1 of 3 seeds had collapsed to 9.3 by 500,000 steps; with the decay, 3 of 3 ended
# at 500 (own check, deterministic 20-episode evaluation).
algo:
  lr_schedule: linear
