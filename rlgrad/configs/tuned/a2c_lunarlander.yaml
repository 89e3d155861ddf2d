# @package _global_
# A2C on LunarLander-v3, 200k steps (the zoo's budget). From the zoo: a linear learning rate. From
# own tuning (tuning seeds 100-114, 200-229, 300-314 and 400-429, apart from the benchmark's; see
# README "Benchmarks"): observation and reward normalization, rlgrad's 16 envs x 5 steps with GAE
# 0.95 at lr 1e-3, advantages standardized over each update's batch, gamma 0.99 (the zoo: 0.995)
# and entropy 0.01 (the zoo: 1e-5). The last two together: 148.1 against 110.1 over 45 seeds (7
# below 50 against 13), of which +91 on the 15 they were picked on and +11.5 on the 30 after; A2C's
# final return at 200k steps varies by about 100 from seed to seed. The CartPole defaults peak
# near 220 at 80k steps and then fall apart.
model:
  normalize_obs: true
algo:
  gamma: 0.99
  lr: 0.001
  lr_schedule: linear
  entropy_coef: 0.01
  normalize_advantages: true
  normalize_reward: true
  reward_scale: 1.0
total_steps: 200000
