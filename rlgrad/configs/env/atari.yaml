# ALE games with the standard preprocessing (rlgrad/envs/atari.py; env.atari.* has each step):
# no-op starts, frame skip 4 with max-pooling, 84 x 84 grayscale, 4 frames stacked channels first,
# FIRE on reset where the game needs it; learning sees reward signs and a lost life as an episode
# end while the logged returns are the game's scores. Any ALE id: env.id=ALE/Pong-v5 or
# PongNoFrameskip-v4. The atari extra installs ale-py (its ROMs included). env.vectorization=auto
# uses envpool's C++ preprocessing when the fast extra is installed, gymnasium's wrappers otherwise.
id: ALE/Breakout-v5
imports: [rlgrad.envs.atari]
name: atari
num_envs: 8
atari:
  preprocess: true
