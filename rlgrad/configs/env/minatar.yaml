# MinAtar (Young & Tian 2019): Atari-like games on 10 x 10 x C bool frames, cheap enough to learn from
# pixels on a CPU in minutes. Any of the five: env.id=MinAtar/{Asterix,Breakout,Freeway,Seaquest,
# SpaceInvaders}-v1 (the minimal action sets). The minatar extra installs them; rlgrad.envs.minatar
# registers them. The frames are read by the small CNN (model.encoder=auto picks it for 10 x 10).
id: MinAtar/Breakout-v1
imports: [rlgrad.envs.minatar]
name: minatar
