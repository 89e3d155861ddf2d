# @package _global_
# A2C on Pendulum-v1 (a Gaussian policy), 1M steps (the zoo's budget). From the zoo: gSDE with an
# initial noise log-std of -2, normalized observations and rewards, a linear learning rate. From
# own tuning (tuning seeds 100-104, each run's last policy evaluated over 500 episodes,
# docs/environments.md): gamma 0.98 instead of the zoo's 0.9, which looks too few steps ahead to plan the
# swing-up (-154.7 against -174.1, every seed within -153 to -158), and rlgrad's 16 envs x 5 steps
# with GAE 0.95. Without gSDE the same gamma gave -171.8 with one seed at -218.
model:
  normalize_obs: true
  sde: true
  log_std_init: -2.0
algo:
  gamma: 0.98
  lr_schedule: linear
  normalize_reward: true
  reward_scale: 1.0
total_steps: 1000000
