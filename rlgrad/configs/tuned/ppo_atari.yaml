# @package _global_
# PPO on the ALE games, rl-zoo's hyperparams/ppo.yml atari entry as is: 8 envs x 128 steps, 4
# epochs of 256-row minibatches, lr 2.5e-4 and clip 0.1 annealed linearly to 0, entropy 0.01,
# value 0.5, 10M steps; the Nature CNN (model.encoder=cnn picks it for 84 x 84 frames) shared by
# linear actor and critic heads (SB3's CnnPolicy). env=atari brings the preprocessing.
model:
  encoder: cnn
  shared: true
  precision: bfloat16   # the Nature CNN in bfloat16 (AVX512-BF16 here): about 2x the steps/s of float32
  hidden: []
  critic_hidden: []
algo:
  n_steps: 128
  batch_size: 256
  n_epochs: 4
  lr: 2.5e-4
  lr_schedule: linear
  clip_range: 0.1
  clip_range_schedule: linear
  entropy_coef: 0.01
  value_coef: 0.5
env:
  num_envs: 8
total_steps: 10000000
# The convolutions gain from every core (MinAtar PPO on 2 cores: 3,006 steps/s on one thread, 4,443 on two).
torch_threads: 0
