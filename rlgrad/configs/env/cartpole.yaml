name: cartpole
id: CartPole-v1
vectorization: vector   # gymnasium's numpy-vectorized CartPole: one call steps every copy
solved: 475
