# @package _global_
# A2C on LunarLander-v3, 200k steps (the zoo's budget). From the zoo: gamma 0.995, a linear
# learning rate, a small entropy bonus. From own tuning (about 30 settings, 5 to 15 seeds each,
# tuning seeds 100-114, apart from the benchmark's; see README "Benchmarks"): observation and
# reward normalization, rlgrad's 16 envs x 5 steps with GAE 0.95 at lr 1e-3, and advantages
# standardized over each update's batch (mean 137.6 on the 15 tuning seeds against 89.0 without:
# the final return of A2C at 200k steps varies by about 100 from seed to seed). The CartPole
# defaults peak near 220 at 80k steps and then fall apart.
model:
  normalize_obs: true
algo:
  gamma: 0.995
  lr: 0.001
  lr_schedule: linear
  entropy_coef: 0.001
  normalize_advantages: true
  normalize_reward: true
  reward_scale: 1.0
total_steps: 200000
