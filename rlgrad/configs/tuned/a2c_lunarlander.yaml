# @package _global_
# A2C on LunarLander-v3, 200k steps (the zoo's budget). From the zoo: a linear learning rate. From
# own tuning (tuning seeds 100-114, 200-229, 300-314, 400-429, 500-514 and 600-629, apart from the
# benchmark's; see docs/environments.md): observation and reward normalization, rlgrad's 16 envs x
# 5 steps with GAE 0.95 at lr 1e-3, advantages standardized over each update's batch, gamma 0.99
# (the zoo: 0.995) and entropy 0.01 (the zoo: 1e-5). The last two were picked on seeds 300-314
# (187.1 against 96.0) and checked on 400-429 (128.7 against 117.2). Over 90 seeds (300-314,
# 400-429, 500-514, 600-629) the preset ends at 156.5 on average, 150.4 on the 75 after the pick;
# A2C's final return at 200k steps varies by about 90 from seed to seed. The CartPole defaults
# peak near 220 at 80k steps and then fall apart.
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
