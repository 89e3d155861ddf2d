# @package _global_
# PPO on MinAtar's 10 x 10 frames. rl-zoo has no MinAtar entry; these are its Atari settings
# (hyperparams/ppo.yml atari: 8 envs x 128 steps, 4 epochs, minibatches of 256, lr and clip
# annealed linearly from 2.5e-4 and 0.1, entropy 0.01, value 0.5) with 16 envs and lr 5e-4 for
# the smaller network, which learns faster: MinAtar's CNN (one 16-channel 3x3 convolution,
# 128 units), shared by the actor and critic heads (SB3's CnnPolicy layout), each head linear.
model:
  encoder: cnn
  shared: true
  hidden: []
  critic_hidden: []
algo:
  n_steps: 128
  batch_size: 512
  n_epochs: 4
  lr: 5e-4
  lr_schedule: linear
  clip_range: 0.2
  clip_range_schedule: linear
  entropy_coef: 0.01
  value_coef: 0.5
  gamma: 0.99
  gae_lambda: 0.95
env:
  num_envs: 16
total_steps: 2000000
# The convolutions gain from every core (MinAtar PPO on 2 cores: 3,006 steps/s on one thread, 4,443 on two).
torch_threads: 0
