# @package _global_
# PPO on MinAtar's 10 x 10 frames. rl-zoo has no MinAtar entry; this starts from its Atari settings
# (hyperparams/ppo.yml atari: 4 epochs, value 0.5, clip annealed linearly) and was tuned on
# Breakout seeds 201-203: 64 envs x 128 steps in 8 minibatches of 1024 rows, lr 5e-4 held
# constant, clip 0.2, entropy 0.02, and MinAtar's CNN widened to 32 channels and 256 units, shared
# by linear actor and critic heads (SB3's CnnPolicy layout). The earlier 16 envs, annealed lr,
# entropy 0.01 and 16-channel CNN stayed near 6 from 200k to 2M steps on every seed; so did each
# change alone. The annealed lr also stalled the wide network on one seed of two (docs/images.md).
model:
  encoder: cnn
  encoder_kwargs:
    channels: [32]
    features: 256
  shared: true
  precision: bfloat16   # the CNN in bfloat16 (AVX512-BF16 here): about 2x the steps/s of float32
  hidden: []
  critic_hidden: []
algo:
  n_steps: 128
  batch_size: 1024
  n_epochs: 4
  lr: 5e-4
  lr_schedule: constant
  clip_range: 0.2
  clip_range_schedule: linear
  entropy_coef: 0.02
  value_coef: 0.5
  gamma: 0.99
  gae_lambda: 0.95
env:
  num_envs: 64
total_steps: 2000000
# The convolutions gain from every core (MinAtar PPO on 2 cores: 3,006 steps/s on one thread, 4,443 on two).
torch_threads: 0
