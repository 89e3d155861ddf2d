# @package _global_
# A2C on Acrobot-v1: 32 envs (the zoo's 16 otherwise, with none of its normalization). An
# envpool step costs about the same for 16 envs as for 32, so 32 train 1.7x as fast (44,000 vs
# 25,000 steps/s here) and learn as well: final deterministic return at 500k steps, 5 seeds,
# -82.7 +- 5.6 (seeds 0-4) and -78.8 +- 3.6 (seeds 10-14), against -81.7 +- 5.7 and -81.3 +- 5.4
# with 16 envs. Measured for A2C's n_steps 5 only; nstep and da2c keep their own env counts.
env:
  num_envs: 32
