# @package _global_
# A2C on Pendulum-v1 (a Gaussian policy), 1M steps (the zoo's budget). From the zoo: gamma 0.9,
# normalized observations and rewards, a linear learning rate. From own tuning (2 seeds x 12
# settings): rlgrad's 16 envs x 5 steps with GAE 0.95 and an initial log-std of -1 (std 0.37)
# ended at -182 on average and ran fastest; a log-std of -2, separate networks or a constant rate
# ended far lower (-450 to -1,000 after peaking near -130).
model:
  normalize_obs: true
  log_std_init: -1.0
algo:
  gamma: 0.9
  lr_schedule: linear
  normalize_reward: true
  reward_scale: 1.0
total_steps: 1000000
