# Pendulum-v1 without its angular velocity (rl-zoo's PendulumNoVel-v1): MaskVelocity sets
# observation 2 to 0; cos and sin of the angle remain. algo=ppo brings a recurrent policy for it
# (tuned/ppo_pendulum_novel.yaml; docs/recurrent.md). Solved: -200, as Pendulum-v1.
id: Pendulum-v1
name: pendulum_novel
wrappers: [MaskVelocity]
