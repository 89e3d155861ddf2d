# @package _global_
# A2C on LunarLander-v3, 200k steps (the zoo's budget). From the zoo: gamma 0.995, a linear
# learning rate, a small entropy bonus. From own tuning (5 seeds each, about 20 settings, see
# README "Benchmarks"): observation and reward normalization and rlgrad's 16 envs x 5 steps with
# GAE 0.95 at lr 1e-3 ended highest on average; the CartPole defaults peak near 220 at 80k steps
# and then fall apart.
model:
  normalize_obs: true
algo:
  gamma: 0.995
  lr: 0.001
  lr_schedule: linear
  entropy_coef: 0.001
  normalize_reward: true
  reward_scale: 1.0
total_steps: 200000
