# CartPole-v1 without its velocities (rl-zoo's CartPoleNoVel-v1): MaskVelocity sets the cart's
# velocity and the pole's angular velocity (observation 1 and 3) to 0, so a policy must infer
# them from the positions it has seen. algo=ppo and a2c bring a recurrent policy for it
# (tuned/<algo>_cartpole_novel.yaml; docs/recurrent.md). Solved: 475, as CartPole-v1.
id: CartPole-v1
name: cartpole_novel
wrappers: [MaskVelocity]
